"""sc_ros: Stereo CenterNet 3D object detection for ROS 2 Jazzy."""

__version__ = "0.1.0"
