"""Recordings: rosbag2 / MCAP reading and writing, offline processing, replay, demo recordings.

Reading and writing use rosbags (no ROS runtime); only ``replay`` publishes through rclpy.
Never imports :mod:`sc_ros.node`.
"""
