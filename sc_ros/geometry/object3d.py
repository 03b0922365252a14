"""The framework-free detection result type."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _zeros(n: int) -> np.ndarray:
    return np.zeros(n, dtype=np.float64)


@dataclass
class Object3D:
    """One detected (or ground-truth) 3D object.

    - ``box_left`` / ``box_right``: 2D boxes (x1, y1, x2, y2) in pixels of the left /
      right rectified image.
    - ``dims``: (h, w, l) in metres, KITTI order.
    - ``location``: (x, y, z) of the **bottom centre** of the box in metres, left
      rectified camera frame (KITTI convention).
    - ``rotation_y``: yaw about the camera y axis in radians, KITTI convention.
    - ``alpha``: observation angle in radians.
    - ``keypoints``: the 4 bottom vertices projected into the left image (4x2 px).
    - ``occluded``: result of occlusion screening; ``refined``: dense alignment ran.
    - ``detection_score``: the detector's score before its depth confidence (the published
      ``score`` includes it); the tracker's score floor judges this one. None = ``score``.
    """

    cls: str
    score: float = 1.0
    box_left: np.ndarray = field(default_factory=lambda: _zeros(4))
    box_right: np.ndarray = field(default_factory=lambda: _zeros(4))
    dims: np.ndarray = field(default_factory=lambda: _zeros(3))
    location: np.ndarray = field(default_factory=lambda: _zeros(3))
    rotation_y: float = 0.0
    alpha: float = 0.0
    keypoints: np.ndarray = field(default_factory=lambda: np.zeros((4, 2)))
    occluded: bool = False
    refined: bool = False
    detection_score: float | None = None

    def __post_init__(self) -> None:
        self.box_left = np.asarray(self.box_left, dtype=np.float64).reshape(4)
        self.box_right = np.asarray(self.box_right, dtype=np.float64).reshape(4)
        self.dims = np.asarray(self.dims, dtype=np.float64).reshape(3)
        self.location = np.asarray(self.location, dtype=np.float64).reshape(3)
        self.keypoints = np.asarray(self.keypoints, dtype=np.float64).reshape(4, 2)
        self.score = float(self.score)
        if self.detection_score is not None:
            self.detection_score = float(self.detection_score)
        self.rotation_y = float(self.rotation_y)
        self.alpha = float(self.alpha)

    @property
    def center(self) -> np.ndarray:
        """Geometric centre (x, y - h/2, z) in metres, left camera frame."""
        return self.location - np.array([0.0, self.dims[0] / 2.0, 0.0])
