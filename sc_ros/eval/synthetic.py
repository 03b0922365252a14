"""KITTI-like ground truth and detections (labels only, no images) for evaluation tests and the
evaluation benchmark.

Object counts per image follow the KITTI object training set (7481 images: 28742 Car,
2914 Van, 1094 Truck, 4487 Pedestrian, 222 Person_sitting, 1627 Cyclist, 511 Tram, 973 Misc,
11295 DontCare); 3D boxes are placed in front of a KITTI-calibrated stereo pair and their 2D
boxes, truncation and alpha are computed from the projection, so difficulty levels come out
mixed as in KITTI. Detections are noisy copies of most objects, some duplicates and class
confusions, and false positives, with scores; their right boxes are the noisy 3D boxes
projected with P3.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sc_ros.data.kitti_label import KittiLabel, write_label_file
from sc_ros.geometry import box3d
from sc_ros.geometry.camera import StereoCamera, write_kitti_calib

# A KITTI object calib (P2, P3 of a 2011_09_26 drive) and image size.
KITTI_P2 = np.array([[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791],
                     [0.0, 0.0, 1.0, 0.002745884]])
KITTI_P3 = np.array([[721.5377, 0.0, 609.5593, -339.5242], [0.0, 721.5377, 172.854, 2.199936],
                     [0.0, 0.0, 1.0, 0.002729905]])
KITTI_SIZE = (1242, 375)

# class -> (objects per image, mean dims h, w, l in metres)
CLASS_STATS = {
    "Car": (3.84, (1.53, 1.63, 3.88)), "Van": (0.39, (2.21, 1.90, 5.08)), "Truck": (0.146, (3.25, 2.59, 10.1)),
    "Pedestrian": (0.60, (1.76, 0.66, 0.84)), "Person_sitting": (0.03, (1.27, 0.59, 0.80)),
    "Cyclist": (0.217, (1.74, 0.60, 1.76)), "Tram": (0.068, (3.53, 2.54, 16.1)), "Misc": (0.13, (1.91, 1.51, 3.58)),
}
DONTCARE_PER_IMAGE = 1.51


@dataclass
class SyntheticSplit:
    ids: list[str]
    gt: list[list[KittiLabel]]
    pred: list[list[KittiLabel]]
    gt_right: list[np.ndarray]
    pred_right: list[np.ndarray]
    camera: StereoCamera


def kitti_camera() -> StereoCamera:
    return StereoCamera(KITTI_P2, KITTI_P3, *KITTI_SIZE)


def _boxes2d(cam: StereoCamera, dims: np.ndarray, loc: np.ndarray, ry: np.ndarray, side: str, clip: bool):
    return box3d.box2d_from_box3d(cam, box3d.corners(dims, loc, ry), side, clip=clip)


def _objects(rng: np.random.Generator, cam: StereoCamera) -> list[KittiLabel]:
    names, dims = [], []
    for cls, (rate, mean) in CLASS_STATS.items():
        k = rng.poisson(rate)
        names += [cls] * k
        dims += [np.asarray(mean) * rng.uniform(0.9, 1.1, 3) for _ in range(k)]
    n = len(names)
    labels = []
    if n:
        d = np.array(dims)
        z = rng.uniform(4.0, 60.0, n)
        loc = np.stack([rng.uniform(-0.6, 0.6, n) * z, rng.normal(1.65, 0.1, n), z], axis=1)
        ry = rng.uniform(-np.pi, np.pi, n)
        raw, ok = _boxes2d(cam, d, loc, ry, "left", clip=False)
        trunc = box3d.truncation(raw, cam.width, cam.height)
        box = box3d.clip_boxes(raw, cam.width, cam.height)
        occ = rng.choice([0, 1, 2, 3], p=[0.5, 0.3, 0.17, 0.03], size=n)
        alpha = box3d.ry_to_alpha(ry, loc[:, 0], loc[:, 2])
        for k in np.flatnonzero(ok & (trunc <= 0.8)):
            labels.append(KittiLabel(names[k], truncated=round(float(trunc[k]), 2), occluded=int(occ[k]),
                                     alpha=float(alpha[k]), bbox=box[k], dims=d[k], location=loc[k],
                                     rotation_y=float(box3d.wrap_angle(ry[k]))))
    for _ in range(rng.poisson(DONTCARE_PER_IMAGE)):
        x1, y1 = rng.uniform(0, cam.width - 60), rng.uniform(120, 220)
        w, h = rng.uniform(10, 120), rng.uniform(8, 40)
        labels.append(KittiLabel("DontCare", truncated=-1, occluded=-1, alpha=-10,
                                 bbox=[x1, y1, min(x1 + w, cam.width - 1), y1 + h], dims=[-1, -1, -1],
                                 location=[-1000, -1000, -1000], rotation_y=-10))
    order = rng.permutation(len(labels))
    return [labels[k] for k in order]


def _detections(rng: np.random.Generator, cam: StereoCamera, gt: list[KittiLabel],
                n_false: float) -> tuple[list[KittiLabel], np.ndarray]:
    classes = ("Car", "Pedestrian", "Cyclist")
    sources = []
    for g in gt:
        if g.type == "DontCare" or rng.uniform() > 0.85:
            continue
        sources.append(g)
        if rng.uniform() < 0.1:
            sources.append(g)                        # a duplicate
    names, dims, locs, rys, scores = [], [], [], [], []
    for g in sources:
        z = g.location[2]
        locs.append(g.location + rng.normal(0, 1, 3) * [0.005 * z, 0.02, 0.015 * z])
        dims.append(g.dims * rng.normal(1.0, 0.04, 3))
        rys.append(g.rotation_y + rng.normal(0, 0.15))
        names.append(g.type if g.type in classes or rng.uniform() < 0.7 else classes[rng.integers(3)])
        scores.append(np.clip(rng.normal(0.7, 0.2), 0.01, 1.0))
    for _ in range(rng.poisson(n_false)):
        cls = classes[int(rng.choice(3, p=[0.7, 0.2, 0.1]))]
        z = rng.uniform(4.0, 60.0)
        names.append(cls)
        dims.append(np.asarray(CLASS_STATS[cls][1]) * rng.uniform(0.9, 1.1, 3))
        locs.append(np.array([rng.uniform(-0.6, 0.6) * z, rng.normal(1.65, 0.1), z]))
        rys.append(rng.uniform(-np.pi, np.pi))
        scores.append(rng.uniform(0.01, 0.6))
    if not names:
        return [], np.zeros((0, 4))
    d, loc, ry = np.array(dims), np.array(locs), box3d.wrap_angle(np.array(rys))
    lb, ok = _boxes2d(cam, d, loc, ry, "left", clip=True)
    rb, _ = _boxes2d(cam, d, loc, ry, "right", clip=True)
    alpha = box3d.ry_to_alpha(ry, loc[:, 0], loc[:, 2])
    keep = np.flatnonzero(ok)
    labels = [KittiLabel(names[k], alpha=float(alpha[k]), bbox=lb[k], dims=d[k], location=loc[k],
                         rotation_y=float(ry[k]), score=round(float(scores[k]), 4)) for k in keep]
    order = rng.permutation(len(labels))
    return [labels[k] for k in order], rb[keep][order].reshape(-1, 4)


def make_split(n_images: int, seed: int = 0, false_per_image: float = 8.0) -> SyntheticSplit:
    """A KITTI-like split of ``n_images`` images (ids ``000000``...) with detections."""
    from sc_ros.eval.loader import gt_right_boxes

    rng = np.random.default_rng(seed)
    cam = kitti_camera()
    ids, gts, preds, gtr, prr = [], [], [], [], []
    for i in range(n_images):
        gt = _objects(rng, cam)
        det, right = _detections(rng, cam, gt, false_per_image)
        ids.append(f"{i:06d}")
        gts.append(gt)
        preds.append(det)
        gtr.append(gt_right_boxes(gt, cam))
        prr.append(right)
    return SyntheticSplit(ids, gts, preds, gtr, prr, cam)


def write_split(root: str | os.PathLike, split: SyntheticSplit) -> dict[str, Path]:
    """Write the KITTI layout under ``root``: ``label_2``, ``calib``, ``results``, ``results_right``
    and ``val.txt``; returns those paths by name."""
    root = Path(root)
    paths = {k: root / k for k in ("label_2", "calib", "results", "results_right")}
    for p in paths.values():
        p.mkdir(parents=True, exist_ok=True)
    calib = {"P0": KITTI_P2, "P1": KITTI_P3, "P2": KITTI_P2, "P3": KITTI_P3, "R0_rect": np.eye(3),
             "Tr_velo_to_cam": np.eye(3, 4), "Tr_imu_to_velo": np.eye(3, 4)}
    for img_id, gt, det, right in zip(split.ids, split.gt, split.pred, split.pred_right):
        write_label_file(paths["label_2"] / f"{img_id}.txt", gt)
        write_label_file(paths["results"] / f"{img_id}.txt", det)
        rlabels = [KittiLabel(d.type, alpha=d.alpha, bbox=r, dims=d.dims, location=d.location,
                              rotation_y=d.rotation_y, score=d.score) for d, r in zip(det, right)]
        write_label_file(paths["results_right"] / f"{img_id}.txt", rlabels)
        write_kitti_calib(paths["calib"] / f"{img_id}.txt", calib)
    paths["split"] = root / "val.txt"
    paths["split"].write_text("".join(f"{i}\n" for i in split.ids))
    return paths
