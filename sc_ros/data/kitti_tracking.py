"""KITTI tracking layout: reading sequences (images, calib, ego poses, times) and track files.

Layout (``ROOT`` = a folder holding ``training/`` or the ``training`` folder itself)::

    image_02/SSSS/FFFFFF.png  image_03/SSSS/FFFFFF.png  calib/SSSS.txt  label_02/SSSS.txt
    pose/SSSS.txt (optional: ego poses, ``data/sequence.py``)  times/SSSS.txt (optional, seconds)

Track files (``label_02`` and tracker results) hold one object per line::

    frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score [vx vz]]

(the KITTI tracking format; results add ``score``; this project's tracker adds the ground-plane
velocity ``vx vz`` in m/s in the frame's camera axes, over ground when the tracker had ego poses).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sc_ros.data.kitti import KittiDataError, _atomic_bytes, read_image
from sc_ros.data.kitti_label import KittiLabel
from sc_ros.geometry.camera import StereoCamera

DEFAULT_FPS = 10.0   # KITTI's rate, used when a sequence has no times file


@dataclass
class TrackRow:
    """One line of a track file (the object fields as a ``KittiLabel``)."""

    frame: int
    track_id: int
    label: KittiLabel
    velocity: np.ndarray | None = None     # (vx, vz) m/s, camera axes of the frame


def tracking_root(root: str | os.PathLike) -> Path:
    """The folder holding ``image_02`` / ``label_02`` (``root`` or ``root/training``)."""
    r = Path(root)
    if (r / "training").is_dir() and not (r / "label_02").is_dir() and not (r / "image_02").is_dir():
        r = r / "training"
    return r


def sequence_ids(root: str | os.PathLike) -> list[str]:
    """Sequence ids of a tracking folder (from ``image_02``, else ``label_02``)."""
    r = tracking_root(root)
    if (r / "image_02").is_dir():
        return sorted(p.name for p in (r / "image_02").iterdir() if p.is_dir())
    if (r / "label_02").is_dir():
        return sorted(p.stem for p in (r / "label_02").glob("*.txt"))
    raise KittiDataError(f"{root}: no image_02/ or label_02/ (not a KITTI tracking folder)")


def read_track_file(path: str | os.PathLike) -> list[TrackRow]:
    """Parse a track file (module docstring); a malformed line raises naming ``file:line``."""
    rows = []
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise KittiDataError(f"{path}: cannot read track file ({e.strerror})") from None
    for i, line in enumerate(text.splitlines(), start=1):
        tok = line.split()
        if not tok:
            continue
        if len(tok) not in (17, 18, 20):
            raise KittiDataError(f"{path}:{i}: expected 17, 18 or 20 fields (frame, id, label[, score[, vx vz]]), "
                                 f"got {len(tok)}")
        try:
            v = [float(tok[k]) for k in range(len(tok)) if k != 2]
        except ValueError as e:
            raise KittiDataError(f"{path}:{i}: non-numeric field ({e})") from None
        if not np.isfinite(v).all() or v[0] < 0 or v[0] != int(v[0]) or v[1] != int(v[1]):
            raise KittiDataError(f"{path}:{i}: frame and track id must be integers (frame >= 0), values finite")
        lab = KittiLabel(tok[2], v[2], int(v[3]), v[4], np.array(v[5:9]), np.array(v[9:12]), np.array(v[12:15]),
                         v[15], v[16] if len(tok) >= 18 else None)
        vel = np.array(v[17:19]) if len(tok) == 20 else None
        rows.append(TrackRow(int(v[0]), int(v[1]), lab, vel))
    return rows


def tracking_truncation(truncated: float) -> int:
    """KITTI tracking's integer truncation level from the object benchmark's share outside the
    image: 0 inside the image, 1 truncated (2, "out of image", is never labelled here)."""
    return 0 if truncated <= 0.0 else 1


def format_tracking_line(frame: int, track_id: int, lab: KittiLabel, extra: tuple[float, ...] = ()) -> str:
    """One KITTI tracking line: frame, track id, then the object label fields (truncation as
    the tracking benchmark's integer level), the score if set, then ``extra`` columns."""
    vals = [str(int(frame)), str(int(track_id)), lab.type, str(tracking_truncation(lab.truncated)),
            str(int(lab.occluded)), f"{lab.alpha:.6f}", *(f"{v:.6f}" for v in lab.bbox),
            *(f"{v:.6f}" for v in lab.dims), *(f"{v:.6f}" for v in lab.location), f"{lab.rotation_y:.6f}"]
    if lab.score is not None:
        vals.append(f"{lab.score:.6f}")
    vals += [f"{v:.6f}" for v in extra]
    return " ".join(vals)


def pose_text(poses: np.ndarray) -> str:
    """Ego poses (F, 4, 4) as the KITTI odometry poses format: per line the row-major 3x4."""
    return "".join(" ".join(f"{v:.9e}" for v in T[:3].reshape(-1)) + "\n" for T in poses)


def read_poses(path: str | os.PathLike) -> np.ndarray:
    """Read a poses file (``pose_text``) into (F, 4, 4); errors name ``file:line``."""
    out = []
    with open(path, encoding="utf-8") as fh:
        for i, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                v = np.array([float(t) for t in line.split()], np.float64)
            except ValueError as e:
                raise ValueError(f"{path}:{i}: non-numeric pose value ({e})") from None
            if v.size != 12 or not np.isfinite(v).all():
                raise ValueError(f"{path}:{i}: expected 12 finite numbers (row-major 3x4 [R|t]), got {v.size}")
            T = np.eye(4)
            T[:3] = v.reshape(3, 4)
            out.append(T)
    return np.array(out).reshape(-1, 4, 4)


def write_text_file(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` atomically (complete or not at all), creating the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_bytes(path, text.encode("utf-8"))


def rows_by_frame(rows: list[TrackRow]) -> dict[int, list[TrackRow]]:
    out: dict[int, list[TrackRow]] = {}
    for r in rows:
        out.setdefault(r.frame, []).append(r)
    return out


class TrackingSequence:
    """Frames of one sequence: ``seq[f] -> (left, right)`` uint8 RGB, with ``camera``, ``poses``
    ((F, 4, 4) camera-to-world, or None without a pose file) and ``times`` (s)."""

    def __init__(self, root: str | os.PathLike, seq: str):
        r = tracking_root(root)
        self.root, self.seq = r, seq
        self.frames = sorted(p.stem for p in (r / "image_02" / seq).glob("*.png"))
        if not self.frames:
            raise KittiDataError(f"{r / 'image_02' / seq}: no PNG frames")
        first = read_image(r / "image_02" / seq / f"{self.frames[0]}.png")
        self.camera = StereoCamera.from_kitti_calib(r / "calib" / f"{seq}.txt", first.shape[1], first.shape[0])
        pose_file = r / "pose" / f"{seq}.txt"
        self.poses = read_poses(pose_file) if pose_file.is_file() else None
        if self.poses is not None and len(self.poses) < len(self.frames):
            raise KittiDataError(f"{pose_file}: {len(self.poses)} poses for {len(self.frames)} frames")
        times_file = r / "times" / f"{seq}.txt"
        if times_file.is_file():
            self.times = np.loadtxt(times_file, ndmin=1)
            if len(self.times) < len(self.frames):
                raise KittiDataError(f"{times_file}: {len(self.times)} times for {len(self.frames)} frames")
        else:
            self.times = np.arange(len(self.frames)) / DEFAULT_FPS

    def __len__(self) -> int:
        return len(self.frames)

    def frame_index(self, k: int) -> int:
        return int(self.frames[k])

    def __getitem__(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        f = self.frames[k]
        return (read_image(self.root / "image_02" / self.seq / f"{f}.png"),
                read_image(self.root / "image_03" / self.seq / f"{f}.png"))
