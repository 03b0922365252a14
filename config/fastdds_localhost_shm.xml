<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for sc_ros on one machine: a 64 MiB shared-memory segment, so that
  1.5 MB stereo images travel in one piece (the default segment fragments them and
  best-effort readers lose frames), and UDP restricted to 127.0.0.1 for discovery and
  anything SHM cannot carry. Use with
    export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/fastdds_localhost_shm.xml
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  For a multi-machine setup drop the interfaceWhiteList (or this file).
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
        <transport_id>sc_ros_udp_localhost</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sc_ros_localhost_shm" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>sc_ros_shm</transport_id>
          <transport_id>sc_ros_udp_localhost</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
