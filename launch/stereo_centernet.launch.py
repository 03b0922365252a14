"""Launch Stereo CenterNet on a system ROS 2 install.

  ros2 launch sc_ros stereo_centernet.launch.py namespace:=stereo \
      left_image:=/camera/left/image_rect right_image:=/camera/right/image_rect \
      left_info:=/camera/left/camera_info right_info:=/camera/right/camera_info \
      params_file:=/path/to/stereo_centernet.yaml lifecycle:=false
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

from launch import LaunchDescription


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory("sc_ros"), "config", "stereo_centernet.yaml")
    args = [
        DeclareLaunchArgument("namespace", default_value=""),
        DeclareLaunchArgument("params_file", default_value=default_params),
        DeclareLaunchArgument("lifecycle", default_value="false"),
        DeclareLaunchArgument("left_image", default_value="left/image_rect"),
        DeclareLaunchArgument("right_image", default_value="right/image_rect"),
        DeclareLaunchArgument("left_info", default_value="left/camera_info"),
        DeclareLaunchArgument("right_info", default_value="right/camera_info"),
    ]
    remaps = [
        ("left/image_rect", LaunchConfiguration("left_image")),
        ("right/image_rect", LaunchConfiguration("right_image")),
        ("left/camera_info", LaunchConfiguration("left_info")),
        ("right/camera_info", LaunchConfiguration("right_info")),
    ]
    common = dict(package="sc_ros", name="stereo_centernet", namespace=LaunchConfiguration("namespace"),
                  parameters=[LaunchConfiguration("params_file")], remappings=remaps, output="screen")
    plain = Node(executable="stereo_centernet_node", condition=UnlessCondition(LaunchConfiguration("lifecycle")),
                 **common)
    managed = LifecycleNode(executable="stereo_centernet_lifecycle_node",
                            condition=IfCondition(LaunchConfiguration("lifecycle")), **common)
    return LaunchDescription(args + [plain, managed])
