"""The KITTI object layout: images, calibration, labels, split files, and a dataset over them.

Layout (KITTI object benchmark)::

    ROOT/training/image_2/000000.png   left colour image (camera 2)
    ROOT/training/image_3/000000.png   right colour image (camera 3)
    ROOT/training/label_2/000000.txt   labels (sc_ros.data.kitti_label)
    ROOT/training/calib/000000.txt     P0..P3, R0_rect, Tr_velo_to_cam, Tr_imu_to_velo
    ROOT/ImageSets/train.txt, val.txt  split files: one image id per line (e.g. the 3DOP
                                       3712 / 3769 split, supplied by the user)

Images are RGB uint8 in memory (converted from/to OpenCV's BGR only here, at the file
boundary). Every writer writes a temporary file and renames it, so no half-written file is
ever left behind.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from sc_ros.data.kitti_label import KittiFormatError, KittiLabel, read_label_file, write_label_file
from sc_ros.data.sample import StereoSample
from sc_ros.geometry.camera import StereoCamera, parse_kitti_calib, write_kitti_calib

# Classes a Stereo CenterNet is trained on, and those kept as well for evaluation.
TRAIN_CLASSES = ("Car", "Pedestrian", "Cyclist")
EVAL_CLASSES = ("Car", "Pedestrian", "Cyclist", "Van", "Person_sitting", "DontCare")

_ID_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")


class KittiDataError(ValueError):
    """A missing or malformed file of a KITTI-layout dataset (the message names it)."""


# ----------------------------------------------------------------------------- images
def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read a colour image as uint8 (H, W, 3) RGB."""
    img = cv2.imread(os.fspath(path), cv2.IMREAD_COLOR)
    if img is None:
        raise KittiDataError(f"{path}: cannot read image (missing or not an image file)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _atomic_bytes(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def encode_png(img: np.ndarray, compression: int = 1) -> bytes:
    """PNG bytes of an RGB uint8 image (``compression`` 0..9; 1 is fast and ~3x smaller than 0)."""
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image: expected uint8 HxWx3 RGB, got {img.dtype} {img.shape}")
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, compression])
    if not ok:
        raise KittiDataError("PNG encoding failed")
    return buf.tobytes()


def write_image(path: str | os.PathLike, img: np.ndarray, compression: int = 1) -> None:
    """Write an RGB uint8 image as PNG, atomically."""
    _atomic_bytes(Path(path), encode_png(img, compression))


# ----------------------------------------------------------------------------- calib
def read_calib(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Parse a KITTI calib file (errors name ``file:line``); see ``geometry.camera``."""
    return parse_kitti_calib(path)


def camera_from_calib(path_or_dict, width: int, height: int) -> StereoCamera:
    """The stereo camera (P2 left, P3 right) of a calib file or parsed dict."""
    return StereoCamera.from_kitti_calib(path_or_dict, width, height)


# Typical KITTI values of the matrices a stereo method does not use (metres, radians):
# velodyne -> camera-0 (axes: velodyne x forward, y left, z up) and IMU -> velodyne.
_TR_VELO_TO_CAM = np.array([[0.0, -1.0, 0.0, -0.00406977], [0.0, 0.0, -1.0, -0.07631618],
                            [1.0, 0.0, 0.0, -0.2717806]])
_TR_IMU_TO_VELO = np.array([[1.0, 0.0, 0.0, -0.8086759], [0.0, 1.0, 0.0, 0.3195559], [0.0, 0.0, 1.0, -0.7997231]])
_CAM1_OFFSET = 0.5372  # metres: KITTI's grey right camera (P1) sits this far right of camera 0


def calib_dict(camera: StereoCamera) -> dict[str, np.ndarray]:
    """A complete KITTI calib dict for ``camera``: P2/P3 are the camera's matrices, P0/P1 the
    grey cameras with the same intrinsics (camera 0 at the reference origin, camera 1 KITTI's
    0.537 m to its right, scaled with the colour baseline), R0_rect identity (the reference
    frame is already rectified), and KITTI's typical Tr_velo_to_cam / Tr_imu_to_velo."""
    K = camera.P_left[:, :3]
    baseline_ratio = camera.baseline / 0.5327
    P0 = np.concatenate([K, np.zeros((3, 1))], axis=1)
    P1 = P0.copy()
    P1[:, 3] = K @ np.array([-_CAM1_OFFSET * baseline_ratio, 0.0, 0.0])
    return {"P0": P0, "P1": P1, "P2": camera.P_left, "P3": camera.P_right, "R0_rect": np.eye(3),
            "Tr_velo_to_cam": _TR_VELO_TO_CAM.copy(), "Tr_imu_to_velo": _TR_IMU_TO_VELO.copy()}


# ----------------------------------------------------------------------------- split files
def read_split(path: str | os.PathLike) -> list[str]:
    """Image ids of an ImageSets split file (one per line; blank lines skipped)."""
    ids = []
    try:
        with open(path, encoding="utf-8") as fh:
            for i, line in enumerate(fh, start=1):
                tok = line.strip()
                if not tok:
                    continue
                if not _ID_RE.match(tok):
                    raise KittiDataError(f"{path}:{i}: malformed image id {tok!r} (expected one id per line)")
                ids.append(tok)
    except OSError as exc:
        raise KittiDataError(f"{path}: cannot read split file ({exc.strerror})") from None
    return ids


def write_split(path: str | os.PathLike, ids: Iterable[str]) -> None:
    """Write a split file atomically."""
    ids = list(ids)
    for i in ids:
        if not _ID_RE.match(i):
            raise ValueError(f"split: malformed image id {i!r}")
    _atomic_bytes(Path(path), "".join(f"{i}\n" for i in ids).encode())


# ----------------------------------------------------------------------------- writing samples
def write_sample(root: str | os.PathLike, sample: StereoSample, subset: str = "training",
                 png_compression: int = 1) -> None:
    """Write one sample into the KITTI layout under ``root/subset`` (directories created)."""
    base = Path(root) / subset
    for d in ("image_2", "image_3", "label_2", "calib"):
        (base / d).mkdir(parents=True, exist_ok=True)
    write_image(base / "image_2" / f"{sample.image_id}.png", sample.left, png_compression)
    write_image(base / "image_3" / f"{sample.image_id}.png", sample.right, png_compression)
    write_kitti_calib(base / "calib" / f"{sample.image_id}.txt", calib_dict(sample.camera))
    write_label_file(base / "label_2" / f"{sample.image_id}.txt", sample.labels)


# ----------------------------------------------------------------------------- dataset
class KittiObjectDataset:
    """Indexable KITTI object dataset: ``ds[i] -> StereoSample`` (left, right, camera, labels).

    - ``root``: the dataset root (holding ``training/`` and ``ImageSets/``), or directly the
      subset folder (holding ``image_2`` ...).
    - ``split``: a split name (``"train"`` -> ``ROOT/ImageSets/train.txt``), a path to a split
      file, a sequence of ids, or None for every image of the subset.
    - ``classes``: label types to keep (e.g. ``TRAIN_CLASSES``; ``EVAL_CLASSES`` keeps Van,
      Person_sitting and DontCare too); None keeps every label.
    - ``subset``: ``"training"`` or ``"testing"`` (no labels are read when ``label_2`` is absent).
    """

    def __init__(self, root: str | os.PathLike, split: str | os.PathLike | Sequence[str] | None = "train",
                 classes: Sequence[str] | None = TRAIN_CLASSES, subset: str = "training"):
        root = Path(root)
        self.root = root
        self.dir = root / subset if (root / subset).is_dir() else root
        if not (self.dir / "image_2").is_dir():
            raise KittiDataError(f"{self.dir}: no image_2 folder (not a KITTI object layout)")
        self.has_labels = (self.dir / "label_2").is_dir()
        self.classes = None if classes is None else tuple(classes)
        if split is None:
            self.ids = sorted(p.stem for p in (self.dir / "image_2").glob("*.png"))
        elif isinstance(split, (list, tuple)):
            self.ids = [str(s) for s in split]
        else:
            sp = Path(split)
            if not sp.is_file():
                cand = [root / "ImageSets" / f"{split}.txt", root.parent / "ImageSets" / f"{split}.txt"]
                found = [c for c in cand if c.is_file()]
                if not found:
                    raise KittiDataError(f"split {split!r}: no such file (looked for {cand[0]})")
                sp = found[0]
            self.ids = read_split(sp)
        self._size_cache: dict[str, tuple[int, int]] = {}

    def __len__(self) -> int:
        return len(self.ids)

    def path(self, kind: str, image_id: str) -> Path:
        ext = ".png" if kind.startswith("image") else ".txt"
        return self.dir / kind / f"{image_id}{ext}"

    def labels(self, index: int) -> list[KittiLabel]:
        """The (class-filtered) labels of sample ``index`` without reading images."""
        image_id = self.ids[index]
        if not self.has_labels:
            return []
        p = self.path("label_2", image_id)
        if not p.is_file():
            raise KittiDataError(f"{p}: missing label file")
        labs = read_label_file(p)
        if self.classes is not None:
            labs = [lab for lab in labs if lab.type in self.classes]
        return labs

    def camera(self, index: int, width: int | None = None, height: int | None = None) -> StereoCamera:
        """Camera of sample ``index``; the image size is read from image_2 if not given."""
        image_id = self.ids[index]
        if width is None or height is None:
            if image_id not in self._size_cache:
                img = cv2.imread(os.fspath(self.path("image_2", image_id)), cv2.IMREAD_UNCHANGED)
                if img is None:
                    raise KittiDataError(f"{self.path('image_2', image_id)}: cannot read image")
                self._size_cache[image_id] = (img.shape[1], img.shape[0])
            width, height = self._size_cache[image_id]
        p = self.path("calib", image_id)
        if not p.is_file():
            raise KittiDataError(f"{p}: missing calib file")
        return camera_from_calib(p, width, height)

    def __getitem__(self, index: int) -> StereoSample:
        if not -len(self.ids) <= index < len(self.ids):
            raise IndexError(f"index {index} out of range for {len(self.ids)} samples")
        image_id = self.ids[index]
        left = read_image(self.path("image_2", image_id))
        right = read_image(self.path("image_3", image_id))
        if left.shape != right.shape:
            raise KittiDataError(f"{image_id}: image_2 {left.shape} and image_3 {right.shape} differ in size")
        cam = self.camera(index, left.shape[1], left.shape[0])
        return StereoSample(image_id, left, right, cam, self.labels(index))


__all__ = [
    "TRAIN_CLASSES", "EVAL_CLASSES", "KittiDataError", "KittiFormatError", "KittiObjectDataset",
    "read_image", "write_image", "encode_png", "read_calib", "camera_from_calib", "calib_dict",
    "read_split", "write_split", "write_sample",
]
