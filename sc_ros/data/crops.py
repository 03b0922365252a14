"""Stereo crops around detections: the inputs of the refiner (:mod:`sc_ros.model.refiner`).

Crops: ``CROP_H`` x ``CROP_W`` pixels, the box widened by ``MARGIN_X`` of its width on each
side and ``MARGIN_Y`` of its height above and below (so the object's true ends are inside
even where the box is short), resampled with the resize's pixel-centre convention; left
crop channels 0-2, right crop channels 3-5, RGB uint8. Scalars: the box's metric width and
height at the depth of its disparity (m), sin and cos of the observation angle, that depth /
``DEPTH_SCALE``, and the network's dims h, w, l (m).
"""

from __future__ import annotations

import cv2
import numpy as np

CROP_H, CROP_W = 48, 128
MARGIN_X, MARGIN_Y = 0.25, 0.15
DEPTH_SCALE = 40.0  # metres; scales the depth input to about 1
N_SCALARS = 8       # box width, box height (m), sin, cos alpha, depth / DEPTH_SCALE, h, w, l


def crop(image: np.ndarray, box: np.ndarray) -> np.ndarray:
    """The widened ``box`` (x1, y1, x2, y2 px) of ``image`` resampled to CROP_H x CROP_W;
    outside the image is black."""
    x1, y1, x2, y2 = (float(v) for v in box)
    w, h = max(x2 - x1, 2.0), max(y2 - y1, 2.0)
    X1, Y1 = x1 - MARGIN_X * w, y1 - MARGIN_Y * h
    sx, sy = CROP_W / (w * (1 + 2 * MARGIN_X)), CROP_H / (h * (1 + 2 * MARGIN_Y))
    # image column u -> crop column c with c + 0.5 = sx (u + 0.5 - X1), rows alike (bilinear;
    # warpAffine has no area filter, so small crops of big boxes alias a little)
    M = np.array([[sx, 0.0, sx * (0.5 - X1) - 0.5], [0.0, sy, sy * (0.5 - Y1) - 0.5]], np.float32)
    return cv2.warpAffine(image, M, (CROP_W, CROP_H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def inputs(left: np.ndarray, right: np.ndarray, fx: float, fy: float, baseline: float, box_left: np.ndarray,
           box_right: np.ndarray, alpha: np.ndarray, dims: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Crops (N, 6, CROP_H, CROP_W) uint8 and scalars (N, N_SCALARS) float32 of N detections.

    Boxes in camera pixels of the full-size images, ``fx``/``fy`` px and ``baseline`` m of
    that camera, ``alpha`` radians, ``dims`` (h, w, l) m. The depth comes from the boxes'
    centre disparity, only to give the crop a metric size.
    """
    box_left = np.asarray(box_left, np.float64).reshape(-1, 4)
    box_right = np.asarray(box_right, np.float64).reshape(-1, 4)
    n = len(box_left)
    # one copy of a strided view (a bgr8 message seen as RGB), not one per crop inside cv2
    left, right = np.ascontiguousarray(left), np.ascontiguousarray(right)
    crops = np.zeros((n, 6, CROP_H, CROP_W), np.uint8)
    for i in range(n):
        crops[i, :3] = crop(left, box_left[i]).transpose(2, 0, 1)
        crops[i, 3:] = crop(right, box_right[i]).transpose(2, 0, 1)
    disp = np.maximum((box_left[:, 0] + box_left[:, 2] - box_right[:, 0] - box_right[:, 2]) / 2, 0.5)
    z = fx * baseline / disp
    scal = np.stack([(box_left[:, 2] - box_left[:, 0]) * z / fx, (box_left[:, 3] - box_left[:, 1]) * z / fy,
                     np.sin(alpha), np.cos(alpha), z / DEPTH_SCALE, *np.asarray(dims, np.float64).reshape(n, 3).T], 1)
    return crops, scal.astype(np.float32)
