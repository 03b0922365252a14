"""A picture for people: projected 3D boxes on the left image plus a bird's-eye inset.

Used by the node's ``~/debug_image`` and by offline tools. numpy + OpenCV only.
"""

from __future__ import annotations

import cv2
import numpy as np

from sc_ros.geometry import box3d
from sc_ros.geometry.camera import StereoCamera
from sc_ros.geometry.object3d import Object3D

COLOURS = {"Car": (40, 230, 60), "Pedestrian": (255, 80, 30), "Cyclist": (50, 130, 255)}
_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]


def render_debug_image(left: np.ndarray, objects: list[Object3D], camera: StereoCamera,
                       bev_range_m: float = 60.0, bev_size: int | None = None) -> np.ndarray:
    """H x W x 3 RGB copy of ``left`` with each object's 3D box (front face marked by a cross)
    and a bird's-eye inset (x right, z up, ``bev_range_m`` metres ahead) in the top-right corner."""
    img = np.ascontiguousarray(left).copy()
    h, w = img.shape[:2]
    size = bev_size or max(64, min(h, w) // 2)
    bev = np.full((size, size, 3), 30, np.uint8)
    scale = size / bev_range_m
    for d in range(10, int(bev_range_m) + 1, 10):  # range rings every 10 m
        cv2.circle(bev, (size // 2, size - 1), int(d * scale), (70, 70, 70), 1)
    for obj in objects:
        colour = COLOURS.get(obj.cls, (230, 230, 40))
        c3 = box3d.corners(obj.dims[None], obj.location[None], np.array([obj.rotation_y]))[0]
        if np.all(camera.camera_depth(c3) > 0.1):
            uv = camera.project_left(c3)
            if np.all(np.isfinite(uv)) and np.abs(uv).max() < 1e5:
                p = np.round(uv).astype(np.int32)
                for a, b in _EDGES:
                    cv2.line(img, tuple(p[a]), tuple(p[b]), colour, 2, cv2.LINE_AA)
                cv2.line(img, tuple(p[0]), tuple(p[5]), colour, 1, cv2.LINE_AA)
                cv2.line(img, tuple(p[1]), tuple(p[4]), colour, 1, cv2.LINE_AA)
                x1, y1 = p.min(axis=0)
                cv2.putText(img, f"{obj.cls} {obj.score:.2f} {obj.location[2]:.1f}m", (int(x1), max(10, int(y1) - 4)),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
        foot = c3[:4][:, [0, 2]]
        q = np.stack([size / 2 + foot[:, 0] * scale, size - 1 - foot[:, 1] * scale], axis=1)
        cv2.polylines(bev, [np.round(q).astype(np.int32)], True, colour, 1, cv2.LINE_AA)
        front = np.round((q[0] + q[1]) / 2).astype(np.int32)
        centre = np.round(q.mean(axis=0)).astype(np.int32)
        cv2.line(bev, tuple(centre), tuple(front), colour, 1, cv2.LINE_AA)
    if size < w and size < h:
        img[:size, w - size:] = bev
    return img
