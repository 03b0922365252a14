"""Rectified stereo camera model.

Frames: the left rectified camera optical frame (x right, y down, z forward, metres)
is the reference frame of every 3D quantity in the project. For KITTI that frame is
the rectified camera-0 frame, and ``P_left``/``P_right`` are ``P2``/``P3`` which carry
a translation (``P[0, 3] = -fx * t_x``); keep the full matrices, never just a baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class CameraError(ValueError):
    """A camera model that cannot be a rectified stereo pair (names the problem)."""


@dataclass(frozen=True)
class StereoCamera:
    """A rectified stereo pair.

    ``P_left`` and ``P_right`` are 3x4 projection matrices (pixels) mapping homogeneous
    points in the reference frame to the left/right rectified image. ``width`` and
    ``height`` are the image size in pixels (both images share it).
    """

    P_left: np.ndarray
    P_right: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        pl = np.asarray(self.P_left, dtype=np.float64).reshape(3, 4)
        pr = np.asarray(self.P_right, dtype=np.float64).reshape(3, 4)
        object.__setattr__(self, "P_left", pl)
        object.__setattr__(self, "P_right", pr)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        if not (np.all(np.isfinite(pl)) and np.all(np.isfinite(pr))):
            raise CameraError("P: projection matrix contains NaN or inf")
        if self.width <= 0 or self.height <= 0:
            raise CameraError(f"size: image size must be positive, got {self.width}x{self.height}")
        if pl[0, 0] <= 0 or pl[1, 1] <= 0:
            raise CameraError(f"P: focal lengths must be positive, got fx={pl[0, 0]} fy={pl[1, 1]}")

    # Intrinsics of the left rectified image (pixels).
    @property
    def fx(self) -> float:
        return float(self.P_left[0, 0])

    @property
    def fy(self) -> float:
        return float(self.P_left[1, 1])

    @property
    def cx(self) -> float:
        return float(self.P_left[0, 2])

    @property
    def cy(self) -> float:
        return float(self.P_left[1, 2])

    @property
    def baseline(self) -> float:
        """Stereo baseline in metres: ``(P_left[0,3] - P_right[0,3]) / fx``."""
        return float((self.P_left[0, 3] - self.P_right[0, 3]) / self.P_left[0, 0])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.width, self.height
