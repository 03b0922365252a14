"""KITTI object ``label_2`` lines (ground truth and result format).

Line format (KITTI object devkit readme): 15 whitespace-separated fields, plus a 16th
``score`` in result files::

    type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score]

- truncated: float 0..1, fraction of the object leaving the image boundaries
- occluded: int 0 fully visible, 1 partly occluded, 2 largely occluded, 3 unknown
- alpha: observation angle [-pi, pi] (radians)
- bbox: left 2D box in pixels (0-based)
- dimensions: h, w, l in metres
- location: x, y, z of the bottom centre in the rectified camera-0 frame (metres)
- rotation_y: yaw around the camera y axis [-pi, pi] (radians)
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

KITTI_CLASSES = (
    "Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Cyclist", "Tram", "Misc", "DontCare",
)


class KittiFormatError(ValueError):
    """A malformed KITTI file; the message starts with ``file:line``."""


@dataclass
class KittiLabel:
    """One object line of a KITTI label or result file (units as in the module doc)."""

    type: str
    truncated: float = 0.0
    occluded: int = 0
    alpha: float = -10.0
    bbox: np.ndarray = field(default_factory=lambda: np.zeros(4))
    dims: np.ndarray = field(default_factory=lambda: np.zeros(3))  # h, w, l
    location: np.ndarray = field(default_factory=lambda: np.array([-1000.0, -1000.0, -1000.0]))
    rotation_y: float = -10.0
    score: float | None = None

    def __post_init__(self) -> None:
        self.bbox = np.asarray(self.bbox, dtype=np.float64).reshape(4)
        self.dims = np.asarray(self.dims, dtype=np.float64).reshape(3)
        self.location = np.asarray(self.location, dtype=np.float64).reshape(3)


def _fmt(v: float) -> str:
    return f"{v:.2f}"


def format_label_line(lab: KittiLabel) -> str:
    """One line in the devkit's own precision (2 decimals; score with 4)."""
    vals = [
        lab.type,
        _fmt(lab.truncated),
        str(int(lab.occluded)),
        _fmt(lab.alpha),
        *(_fmt(v) for v in lab.bbox),
        *(_fmt(v) for v in lab.dims),
        *(_fmt(v) for v in lab.location),
        _fmt(lab.rotation_y),
    ]
    if lab.score is not None:
        vals.append(f"{lab.score:.4f}")
    return " ".join(vals)


def parse_label_line(line: str, where: str = "<string>") -> KittiLabel:
    """Parse one label line; ``where`` (``file:line``) prefixes any error message."""
    parts = line.split()
    if len(parts) not in (15, 16):
        raise KittiFormatError(f"{where}: expected 15 or 16 fields, got {len(parts)}")
    try:
        nums = [float(p) for p in parts[1:]]
    except ValueError as exc:
        raise KittiFormatError(f"{where}: non-numeric field ({exc})") from None
    if not all(math.isfinite(v) for v in nums):
        raise KittiFormatError(f"{where}: NaN or inf field")
    occ = nums[1]
    if occ != int(occ):
        raise KittiFormatError(f"{where}: occluded must be an integer, got {parts[2]}")
    return KittiLabel(
        type=parts[0],
        truncated=nums[0],
        occluded=int(occ),
        alpha=nums[2],
        bbox=np.array(nums[3:7]),
        dims=np.array(nums[7:10]),
        location=np.array(nums[10:13]),
        rotation_y=nums[13],
        score=nums[14] if len(nums) == 15 else None,
    )


def read_label_file(path: str | os.PathLike) -> list[KittiLabel]:
    """Read a label/result file; blank lines are skipped, errors name file:line."""
    out = []
    with open(path, encoding="utf-8") as fh:
        for i, line in enumerate(fh, start=1):
            if line.strip():
                out.append(parse_label_line(line, f"{path}:{i}"))
    return out


def write_label_file(path: str | os.PathLike, labels: list[KittiLabel]) -> None:
    """Write atomically (temp file + rename): no half-written file is ever left."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        for lab in labels:
            fh.write(format_label_line(lab) + "\n")
    os.replace(tmp, path)


def label_from_object(obj, truncated: float = 0.0, occluded: int = 0) -> KittiLabel:
    """A KITTI result line (with score) from an :class:`~sc_ros.geometry.object3d.Object3D`."""
    return KittiLabel(type=obj.cls, truncated=truncated, occluded=occluded, alpha=obj.alpha, bbox=obj.box_left,
                      dims=obj.dims, location=obj.location, rotation_y=obj.rotation_y, score=obj.score)


def object_from_label(lab: KittiLabel):
    """An Object3D from a label line (score 1 for ground truth without one)."""
    from sc_ros.geometry.object3d import Object3D

    return Object3D(cls=lab.type, score=1.0 if lab.score is None else lab.score, box_left=lab.bbox, dims=lab.dims,
                    location=lab.location, rotation_y=lab.rotation_y, alpha=lab.alpha)
