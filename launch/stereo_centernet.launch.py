"""Launch Stereo CenterNet on a system ROS 2 install.

  ros2 launch sc_ros stereo_centernet.launch.py namespace:=stereo \
      left_image:=/camera/left/image_rect right_image:=/camera/right/image_rect \
      left_info:=/camera/left/camera_info right_info:=/camera/right/camera_info \
      params_file:=/path/to/stereo_centernet.yaml lifecycle:=false \
      image_transport:=raw dds_profile:=<share>/config/fastdds_shm.xml

``dds_profile`` (default: the package's config/fastdds_shm.xml, 64 MiB shared memory plus UDP
on every interface) is exported as FASTRTPS_DEFAULT_PROFILES_FILE for the node unless the
environment already names a profile; ``dds_profile:=none`` keeps Fast DDS's built-in transports.
Processes that publish large images to the node on the same host should use the same profile.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

from launch import LaunchDescription


def _dds_profile(context):
    """Export the DDS profile unless the user set one (or asked for none)."""
    profile = LaunchConfiguration("dds_profile").perform(context)
    if profile.lower() == "none" or any(os.environ.get(k) for k in PROFILE_VARS):
        return []
    return [SetEnvironmentVariable(k, profile) for k in PROFILE_VARS]


PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def generate_launch_description():
    share = get_package_share_directory("sc_ros")
    default_params = os.path.join(share, "config", "stereo_centernet.yaml")
    args = [
        DeclareLaunchArgument("namespace", default_value=""),
        DeclareLaunchArgument("params_file", default_value=default_params),
        DeclareLaunchArgument("lifecycle", default_value="false"),
        DeclareLaunchArgument("left_image", default_value="left/image_rect"),
        DeclareLaunchArgument("right_image", default_value="right/image_rect"),
        DeclareLaunchArgument("left_info", default_value="left/camera_info"),
        DeclareLaunchArgument("right_info", default_value="right/camera_info"),
        DeclareLaunchArgument("image_transport", default_value="raw", description="raw or compressed"),
        DeclareLaunchArgument("dds_profile", default_value=os.path.join(share, "config", "fastdds_shm.xml"),
                              description="Fast DDS profile for the node ('none': built-in transports)"),
    ]
    remaps = [
        ("left/image_rect", LaunchConfiguration("left_image")),
        ("right/image_rect", LaunchConfiguration("right_image")),
        ("left/camera_info", LaunchConfiguration("left_info")),
        ("right/camera_info", LaunchConfiguration("right_info")),
    ]
    common = dict(package="sc_ros", name="stereo_centernet", namespace=LaunchConfiguration("namespace"),
                  parameters=[LaunchConfiguration("params_file"),
                              {"image_transport": LaunchConfiguration("image_transport")}],
                  remappings=remaps, output="screen")
    plain = Node(executable="stereo_centernet_node", condition=UnlessCondition(LaunchConfiguration("lifecycle")),
                 **common)
    managed = LifecycleNode(executable="stereo_centernet_lifecycle_node",
                            condition=IfCondition(LaunchConfiguration("lifecycle")), **common)
    return LaunchDescription(args + [OpaqueFunction(function=_dds_profile), plain, managed])
