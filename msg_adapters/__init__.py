"""Convert between ROS messages and the project's framework-free types.

Works on rclpy message classes and on rosbags message classes alike (duck typing: no
rclpy import here). Outgoing messages are built through a :class:`MessageFactory`:
:class:`RclpyFactory` for live ROS, :class:`RosbagsFactory` for bag files.
"""

from msg_adapters.errors import AdapterError
from msg_adapters.factory import MessageFactory, RclpyFactory, RosbagsFactory, jazzy_typestore

__all__ = ["AdapterError", "MessageFactory", "RclpyFactory", "RosbagsFactory", "jazzy_typestore"]
