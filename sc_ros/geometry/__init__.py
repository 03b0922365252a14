"""Stereo geometry (numpy only): camera, 3D boxes, keypoints, solver, occlusion, alignment, IoU.

A StereoCamera from a CameraInfo pair is built (with rectification checks) by
``msg_adapters.camera_info.stereo_camera_from_infos``; from KITTI calib files by
``StereoCamera.from_kitti_calib``.
"""

from sc_ros.geometry.align import AlignResult, align_boxes
from sc_ros.geometry.box3d import (
    alpha_to_ry,
    bottom_vertices,
    box2d_from_box3d,
    box2d_from_corners,
    corners,
    ry_to_alpha,
    truncation,
    wrap_angle,
)
from sc_ros.geometry.camera import CameraError, StereoCamera, kitti_like_camera, parse_kitti_calib, write_kitti_calib
from sc_ros.geometry.keypoints import keypoint_roles, perspective_keypoint_index
from sc_ros.geometry.object3d import Object3D
from sc_ros.geometry.occlusion import screen_occlusion
from sc_ros.geometry.solver import SolveResult, solve_boxes

__all__ = [
    "AlignResult", "CameraError", "Object3D", "SolveResult", "StereoCamera", "align_boxes", "alpha_to_ry",
    "bottom_vertices", "box2d_from_box3d", "box2d_from_corners", "corners", "keypoint_roles", "kitti_like_camera",
    "parse_kitti_calib", "perspective_keypoint_index", "ry_to_alpha", "screen_occlusion", "solve_boxes", "truncation",
    "wrap_angle", "write_kitti_calib",
]
