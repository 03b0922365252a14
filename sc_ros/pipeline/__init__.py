"""Runtime-neutral detection: the StereoDetector and the tables both ROS runtimes share.

- :mod:`.detector`: ``StereoDetector`` (left, right, StereoCamera) -> list[Object3D];
- :mod:`.params`: the node's parameter table (names, types, ranges, defaults), also read by
  ``sc-ros bag process --params``;
- :mod:`.sync`: the stereo synchroniser (exact / approximate), used live and on recordings;
- :mod:`.detect_cli`: ``sc-ros detect`` over a KITTI-layout folder.

Nothing here imports rclpy or the bag tools.
"""
