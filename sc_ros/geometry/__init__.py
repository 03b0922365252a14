"""Stereo geometry (numpy only): camera, 3D boxes, keypoints, solver, occlusion, alignment, IoU."""

from sc_ros.geometry.camera import StereoCamera
from sc_ros.geometry.object3d import Object3D

__all__ = ["StereoCamera", "Object3D"]
