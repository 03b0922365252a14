"""The live ROS 2 runtime (rclpy): the detector node, its DDS environment helpers and debug view.

Only this package and the bag replay talk to rclpy.
"""
