"""The network's per-image result: 2D stereo boxes and 3D components, before geometry.

Every pixel quantity is in pixels of the NETWORK INPUT image (the padded/resized image
the network saw; the pipeline maps them back to the camera image). Dimensions are
metres in KITTI order (h, w, l); ``alpha`` is the observation angle in radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Detections2D3D:
    """N detections of one image (ground truth uses the same type with score 1).

    - ``scores`` (N,): centre heatmap peak score.
    - ``class_ids`` (N,): index into ``class_names``.
    - ``box_left`` / ``box_right`` (N, 4): x1, y1, x2, y2 px of the left / right image.
    - ``dims`` (N, 3): h, w, l metres.
    - ``alpha`` (N,): observation angle, radians, wrapped to [-pi, pi).
    - ``vertices`` (N, V, 2): bottom vertices (x, y) px in the left image, V = 4 (the
      paper's vertex numbering from ``sc_ros.geometry.box3d``), 1 (perspective keypoint
      only) or 0 (no keypoints).
    - ``vertex_scores`` (N, V): vertex-heatmap score of the peak each vertex was snapped
      to, or the heatmap value at the regressed position where no peak was near (low
      values mean "regressed, not detected").
    - ``depth`` (N,): centre depth z metres, only from the "no keypoints" ablation
      (NaN otherwise).
    """

    scores: np.ndarray
    class_ids: np.ndarray
    box_left: np.ndarray
    box_right: np.ndarray
    dims: np.ndarray
    alpha: np.ndarray
    vertices: np.ndarray
    vertex_scores: np.ndarray
    depth: np.ndarray = field(default_factory=lambda: np.zeros(0))
    class_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(np.asarray(self.scores).reshape(-1))
        self.scores = np.asarray(self.scores, dtype=np.float64).reshape(n)
        self.class_ids = np.asarray(self.class_ids, dtype=np.int64).reshape(n)
        self.box_left = np.asarray(self.box_left, dtype=np.float64).reshape(n, 4)
        self.box_right = np.asarray(self.box_right, dtype=np.float64).reshape(n, 4)
        self.dims = np.asarray(self.dims, dtype=np.float64).reshape(n, 3)
        self.alpha = np.asarray(self.alpha, dtype=np.float64).reshape(n)
        v = np.asarray(self.vertices, dtype=np.float64)
        nv = v.shape[1] if v.ndim == 3 else 0
        self.vertices = v.reshape(n, nv, 2)
        self.vertex_scores = np.asarray(self.vertex_scores, dtype=np.float64).reshape(n, nv)
        d = np.asarray(self.depth, dtype=np.float64).reshape(-1)
        self.depth = d if len(d) == n else np.full(n, np.nan)
        self.class_names = tuple(self.class_names)

    def __len__(self) -> int:
        return len(self.scores)

    def select(self, keep) -> Detections2D3D:
        """A subset by boolean mask or index array."""
        return Detections2D3D(
            self.scores[keep], self.class_ids[keep], self.box_left[keep], self.box_right[keep],
            self.dims[keep], self.alpha[keep], self.vertices[keep], self.vertex_scores[keep],
            self.depth[keep], self.class_names,
        )

    def class_name(self, i: int) -> str:
        return self.class_names[int(self.class_ids[i])]
