<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile that sc_ros's own processes (stereo_centernet_node, sc-ros bag replay) apply
  when the user has set none (FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE
  unset, RMW Fast DDS): a 64 MiB shared-memory segment, so that 1.5 MB stereo images travel
  between processes on one host in one piece (the built-in 512 KiB segment cannot hold them, they
  fall back to fragmented UDP and best-effort readers lose frames), plus UDPv4 on every interface
  as usual, so other hosts still work. Opt out with SC_ROS_DDS_PROFILE=none, or point
  FASTRTPS_DEFAULT_PROFILES_FILE at your own profile. fastdds_localhost_shm.xml is the same with
  UDP restricted to 127.0.0.1.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>sc_ros_shm</transport_id>
        <type>SHM</type>
        <segment_size>67108864</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>sc_ros_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sc_ros_shm" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>sc_ros_shm</transport_id>
          <transport_id>sc_ros_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
