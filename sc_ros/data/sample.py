"""One rectified stereo training/evaluation sample."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sc_ros.data.kitti_label import KittiLabel
from sc_ros.geometry.camera import StereoCamera


@dataclass
class StereoSample:
    """A stereo pair with its camera and KITTI labels.

    - ``image_id``: KITTI-style id (e.g. ``"000042"``).
    - ``left`` / ``right``: uint8 (H, W, 3) RGB rectified images (``image_2`` / ``image_3``).
    - ``camera``: ``P_left`` / ``P_right`` (KITTI ``P2`` / ``P3``) and the image size.
    - ``labels``: objects in the KITTI label convention (left image boxes; 3D in the camera's
      reference frame, i.e. KITTI's rectified camera-0 frame).
    """

    image_id: str
    left: np.ndarray
    right: np.ndarray
    camera: StereoCamera
    labels: list[KittiLabel] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name in ("left", "right"):
            img = getattr(self, name)
            if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
                raise ValueError(f"{self.image_id}: {name} must be a uint8 HxWx3 RGB array, got "
                                 f"{getattr(img, 'dtype', type(img))} {getattr(img, 'shape', '')}")
        if self.left.shape != self.right.shape:
            raise ValueError(f"{self.image_id}: left {self.left.shape} and right {self.right.shape} differ in size")
        h, w = self.left.shape[:2]
        if (w, h) != (self.camera.width, self.camera.height):
            raise ValueError(f"{self.image_id}: images are {w}x{h} but the camera says "
                             f"{self.camera.width}x{self.camera.height}")

    @property
    def width(self) -> int:
        return int(self.left.shape[1])

    @property
    def height(self) -> int:
        return int(self.left.shape[0])
