"""Read a KITTI ``label_2`` folder, a result folder and (optionally) right boxes for evaluation.

Layout (KITTI object benchmark): ``<gt_dir>/<id>.txt`` ground truth (15 fields per line),
``<pred_dir>/<id>.txt`` results (16 fields: the label fields plus ``score``). Image ids come
from ``--split`` (one id per line, e.g. ``ImageSets/val.txt``) or else from the ground truth
files. Rules: a missing result file counts as no detections (one warning gives the count), but
when *no* image has a result file the folder is wrong (a mistyped ``--pred``) and that is an
error naming both folders; a result file for an image outside the split is ignored (one
warning); a malformed line raises
``KittiFormatError`` naming ``file:line``; a missing ground truth file is an error.

As in the devkit's ``results/<name>/data/`` layout, a result folder holding no ``.txt`` file
but a ``data`` subfolder is read from ``data`` (the same for the right-box folder).

Right boxes (stereo AP_2D): ``<pred_right_dir>/<id>.txt`` is parallel to the result file:
the same 16-field format, line k (blank lines skipped) holding the right-image box of the
detection on line k of the result file. Only the type (which must equal the result line's)
and the 2D box are read. Ground-truth right boxes are the GT 3D boxes projected with ``P3``
of ``<calib_dir>/<id>.txt`` (``geometry.box3d.box2d_from_box3d``), clipped to the image; the
image size comes from the PNG header of ``image_3/<id>.png`` (else ``image_2``) next to the
label folder, else KITTI's nominal 1242 x 375 (with a warning).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sc_ros.data.kitti_label import KittiFormatError, KittiLabel, parse_label_line
from sc_ros.geometry import box3d
from sc_ros.geometry.camera import StereoCamera

KITTI_NOMINAL_SIZE = (1242, 375)     # width, height in pixels


@dataclass
class EvalInputs:
    """Per-image ground truth and detections, parallel lists in ``ids`` order."""

    ids: list[str]
    gt: list[list[KittiLabel]]
    pred: list[list[KittiLabel]]
    gt_right: list[np.ndarray] | None = None
    pred_right: list[np.ndarray] | None = None
    warnings: list[str] = field(default_factory=list)


def read_lines(path: Path, need_score: bool) -> list[tuple[int, KittiLabel]]:
    """(line number, label) of every non-blank line; errors name ``file:line``."""
    out = []
    with open(path, encoding="utf-8") as fh:
        for i, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            lab = parse_label_line(line, f"{path}:{i}")
            if need_score and lab.score is None:
                raise KittiFormatError(f"{path}:{i}: result line has no score (16th field)")
            out.append((i, lab))
    return out


def read_split(path: str | os.PathLike) -> list[str]:
    """Image ids, one per line (blank lines skipped; ``000123`` or ``000123.txt`` accepted)."""
    ids = []
    with open(path, encoding="utf-8") as fh:
        for i, line in enumerate(fh, start=1):
            s = line.strip()
            if not s:
                continue
            if len(s.split()) != 1:
                raise KittiFormatError(f"{path}:{i}: expected one image id per line, got {s!r}")
            ids.append(s[:-4] if s.endswith(".txt") else s)
    if len(set(ids)) != len(ids):
        raise KittiFormatError(f"{path}: duplicate image ids")
    return ids


def png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG file's IHDR chunk, or None if not a readable PNG."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def _short(ids: list[str], n: int = 5) -> str:
    return ", ".join(ids[:n]) + (", ..." if len(ids) > n else "")


def _devkit_data_dir(path: Path) -> Path:
    if path.is_dir() and (path / "data").is_dir() and not any(path.glob("*.txt")):
        return path / "data"
    return path


def gt_right_boxes(labels: list[KittiLabel], camera: StereoCamera) -> np.ndarray:
    """Right-image boxes (n, 4) in pixels of GT labels: the 3D box projected with ``P_right``,
    clipped to the image. DontCare lines, boxes with non-positive dimensions and boxes not
    visible in the right image get a zero box (which overlaps nothing)."""
    out = np.zeros((len(labels), 4))
    keep = [k for k, lab in enumerate(labels) if lab.type.lower() != "dontcare" and np.all(lab.dims > 0)]
    if not keep:
        return out
    dims = np.array([labels[k].dims for k in keep])
    loc = np.array([labels[k].location for k in keep])
    ry = np.array([labels[k].rotation_y for k in keep])
    boxes, valid = box3d.box2d_from_box3d(camera, box3d.corners(dims, loc, ry), side="right")
    out[np.array(keep)] = np.where(valid[:, None], boxes, 0.0)
    return out


def load_kitti_dirs(gt_dir: str | os.PathLike, pred_dir: str | os.PathLike, split: str | os.PathLike | None = None,
                    calib_dir: str | os.PathLike | None = None, pred_right_dir: str | os.PathLike | None = None,
                    progress: bool | None = None) -> EvalInputs:
    """Read everything ``evaluate`` needs (rules in the module docstring).

    ``calib_dir`` (needed only with ``pred_right_dir``) defaults to ``<gt_dir>/../calib``.
    ``progress``: tqdm bar (None: only on a terminal).
    """
    from tqdm import tqdm

    gt_dir, pred_dir = Path(gt_dir), Path(pred_dir)
    if not gt_dir.is_dir():
        raise FileNotFoundError(f"{gt_dir}: ground truth folder not found")
    if not pred_dir.is_dir():
        raise FileNotFoundError(f"{pred_dir}: prediction folder not found")
    pred_dir = _devkit_data_dir(pred_dir)
    warnings: list[str] = []
    ids = read_split(split) if split is not None else sorted(p.stem for p in gt_dir.glob("*.txt"))
    id_set = set(ids)
    extra = sorted(p.stem for p in pred_dir.glob("*.txt") if p.stem not in id_set)
    if extra:
        warnings.append(f"{len(extra)} prediction file(s) in {pred_dir} for images not in the "
                        f"{'split' if split is not None else 'ground truth'} ignored: {_short(extra)}")
    right_dir = _devkit_data_dir(Path(pred_right_dir)) if pred_right_dir is not None else None
    camera_dir = None
    image_dirs: list[Path] = []
    if right_dir is not None:
        if not right_dir.is_dir():
            raise FileNotFoundError(f"{right_dir}: right-box prediction folder not found")
        camera_dir = Path(calib_dir) if calib_dir is not None else gt_dir.parent / "calib"
        if not camera_dir.is_dir():
            raise FileNotFoundError(f"{camera_dir}: calib folder not found (needed for ground-truth right "
                                    "boxes with --pred-right; give --calib)")
        image_dirs = [gt_dir.parent / "image_3", gt_dir.parent / "image_2"]

    gt, pred, gtr, prr, missing, nominal = [], [], [], [], [], []
    for img_id in tqdm(ids, desc="reading", unit="img", disable=(None if progress is None else not progress),
                       leave=False):
        gpath = gt_dir / f"{img_id}.txt"
        if not gpath.is_file():
            raise FileNotFoundError(f"{gpath}: ground truth file missing for image {img_id}")
        labels = [lab for _, lab in read_lines(gpath, need_score=False)]
        gt.append(labels)
        ppath = pred_dir / f"{img_id}.txt"
        if ppath.is_file():
            det = read_lines(ppath, need_score=True)
        else:
            det = []
            missing.append(img_id)
        pred.append([lab for _, lab in det])
        if right_dir is None:
            continue
        rpath = right_dir / f"{img_id}.txt"
        right = read_lines(rpath, need_score=False) if rpath.is_file() else []
        if len(right) != len(det):
            raise KittiFormatError(f"{rpath}: {len(right)} right boxes for {len(det)} detections in {ppath} "
                                   "(line k of the right-box file belongs to line k of the result file)")
        for (li, lab), (ri, rlab) in zip(det, right):
            if lab.type.lower() != rlab.type.lower():
                raise KittiFormatError(f"{rpath}:{ri}: type {rlab.type} differs from {ppath}:{li} type {lab.type}")
        prr.append(np.array([rlab.bbox for _, rlab in right]).reshape(-1, 4))
        size = None
        for d in image_dirs:
            size = png_size(d / f"{img_id}.png")
            if size:
                break
        if size is None:
            size = KITTI_NOMINAL_SIZE
            nominal.append(img_id)
        cam = StereoCamera.from_kitti_calib(camera_dir / f"{img_id}.txt", *size)
        gtr.append(gt_right_boxes(labels, cam))
    if ids and len(missing) == len(ids):
        raise FileNotFoundError(f"{pred_dir}: no prediction file for any of the {len(ids)} image id(s) of "
                                f"{gt_dir} (e.g. {ids[0]}.txt); wrong prediction folder?")
    if missing:
        warnings.append(f"{len(missing)} of {len(ids)} prediction file(s) missing in {pred_dir}, counted as "
                        f"empty: {_short(missing)}")
    if nominal:
        warnings.append(f"{len(nominal)} image(s) without a readable image_3/image_2 PNG: ground-truth right "
                        f"boxes clipped to the nominal KITTI size {KITTI_NOMINAL_SIZE[0]}x{KITTI_NOMINAL_SIZE[1]}: "
                        f"{_short(nominal)}")
    return EvalInputs(ids=ids, gt=gt, pred=pred, gt_right=gtr if right_dir is not None else None,
                      pred_right=prr if right_dir is not None else None, warnings=warnings)
