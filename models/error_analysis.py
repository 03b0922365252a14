"""Where AP_3D is lost: oracle substitution and depth error on `sc-ros detect` results.

    .venv/bin/python models/error_analysis.py GT_LABEL_DIR PRED_DIR

For each detection matched to a ground-truth car (left 2D IoU >= 0.5), one group of its 3D
parameters at a time is replaced by the ground truth's and Car Moderate AP_3D / AP_BEV
(IoU 0.7, R40) recomputed: the gain says how much that group costs. Then the relative depth
error z_pred / z_gt - 1 of the matched cars (2D IoU >= 0.7, occlusion <= 1, truncation < 0.3)
by distance, and how well each box dimension is estimated: the median |error| of h, w, l, the
spread of the estimates against the ground truth's, and their correlation (a dimension the
network does not resolve is predicted near the class prior: small spread, correlation ~0).
Results files are read as written (2 decimals, like the devkit).
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import numpy as np

from sc_ros.data.kitti_label import KittiLabel, read_label_file
from sc_ros.eval.kitti import evaluate
from sc_ros.geometry.iou import iou_2d

GROUPS = (("x",), ("z",), ("ry",), ("h",), ("w",), ("l",), ("dims",), ("x", "z"), ("x", "y", "z"),
          ("x", "y", "z", "ry"))
DIMS = ("h", "w", "l")  # KITTI label order of ``dims``


def _match(gt: list[KittiLabel], dt: list[KittiLabel], min_iou: float) -> list[int]:
    """Index of the best-overlapping GT car per detection (-1 when below ``min_iou``)."""
    cars = [i for i, g in enumerate(gt) if g.type == "Car"]
    if not cars or not dt:
        return [-1] * len(dt)
    ov = iou_2d(np.array([d.bbox for d in dt]), np.array([gt[i].bbox for i in cars]))
    best = ov.argmax(axis=1)
    return [cars[b] if ov[k, b] >= min_iou else -1 for k, b in enumerate(best)]


def _substitute(gt, dt, fields) -> list[list[KittiLabel]]:
    out = []
    for g, d in zip(gt, dt):
        frame = []
        for lab, j in zip(d, _match(g, d, 0.5)):
            lab = copy.deepcopy(lab)
            if j >= 0:
                for f in fields:
                    if f == "dims":
                        lab.dims = g[j].dims.copy()
                    elif f in DIMS:
                        lab.dims = lab.dims.copy()
                        lab.dims[DIMS.index(f)] = g[j].dims[DIMS.index(f)]
                    elif f == "ry":
                        lab.rotation_y = g[j].rotation_y
                    else:
                        lab.location["xyz".index(f)] = g[j].location["xyz".index(f)]
            frame.append(lab)
        out.append(frame)
    return out


def _matched(gt, dt):
    """(detection, ground truth) label pairs of the matched, clearly visible cars (2D IoU >= 0.7)."""
    pairs = []
    for g, d in zip(gt, dt):
        for lab, j in zip(d, _match(g, d, 0.7)):
            if j >= 0 and g[j].occluded <= 1 and g[j].truncated < 0.3:
                pairs.append((lab, g[j]))
    return pairs


def dimension_stats(gt: list[list[KittiLabel]], dt: list[list[KittiLabel]]) -> dict[str, dict[str, float]]:
    """Per dimension (h, w, l; metres) over the matched cars: ``median_abs_error``, ``gt_std``,
    ``pred_std`` and ``correlation`` (Pearson, NaN when either side is constant); ``n`` pairs."""
    pairs = _matched(gt, dt)
    pred = np.array([p.dims for p, _ in pairs], dtype=np.float64).reshape(-1, 3)
    true = np.array([t.dims for _, t in pairs], dtype=np.float64).reshape(-1, 3)
    out = {}
    for k, name in enumerate(DIMS):
        p, t = pred[:, k], true[:, k]
        corr = float(np.corrcoef(p, t)[0, 1]) if len(p) > 1 and p.std() > 0 and t.std() > 0 else float("nan")
        out[name] = {"n": len(p), "median_abs_error": float(np.median(np.abs(p - t))) if len(p) else float("nan"),
                     "gt_std": float(t.std()) if len(t) else float("nan"),
                     "pred_std": float(p.std()) if len(p) else float("nan"), "correlation": corr}
    return out


def _ap(gt, dt) -> tuple[float, float]:
    c = evaluate(gt, dt, ["Car"]).ap["official"]["Car"]
    return c["3d"]["R40"]["moderate"], c["bev"]["R40"]["moderate"]


def main(gt_dir: str, pred_dir: str) -> None:
    files = sorted(Path(pred_dir).glob("*.txt"))
    gt = [read_label_file(Path(gt_dir) / f.name) for f in files]
    dt = [read_label_file(f) for f in files]
    base = _ap(gt, dt)
    print("| ground truth substituted | AP_3D@0.7 Mod | AP_BEV@0.7 Mod |")
    print("|---|---|---|")
    print(f"| (none) | {base[0]:.2f} | {base[1]:.2f} |")
    for fields in GROUPS:
        a3, ab = _ap(gt, _substitute(gt, dt, fields))
        print(f"| {', '.join(fields)} | {a3:.2f} | {ab:.2f} |")
    pairs = _matched(gt, dt)
    rel = np.array([p.location[2] / t.location[2] - 1.0 for p, t in pairs])
    z = np.array([t.location[2] for _, t in pairs])
    print()
    print("| GT depth | cars | median z/z_gt - 1 | median abs |")
    print("|---|---|---|---|")
    for lo, hi in ((0, 15), (15, 30), (30, 80), (0, 80)):
        m = (z >= lo) & (z < hi)
        if m.any():
            print(f"| {lo}-{hi} m | {m.sum()} | {np.median(rel[m]):+.3f} | {np.median(np.abs(rel[m])):.3f} |")
    print()
    print("| dimension | cars | median abs error (m) | GT std (m) | estimate std (m) | correlation |")
    print("|---|---|---|---|---|---|")
    for name, st in dimension_stats(gt, dt).items():
        print(f"| {name} | {st['n']} | {st['median_abs_error']:.3f} | {st['gt_std']:.3f} | {st['pred_std']:.3f} "
              f"| {st['correlation']:.2f} |")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
