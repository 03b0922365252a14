"""Evaluation speed: the KITTI metrics of a 3769-image split (the 3DOP val size) with KITTI-like
object counts, and the 3D IoU of 100 x 100 boxes.

- ``eval.kitti_val_split_s``: ``sc-ros eval``'s work on folders written here (read 3769 label and
  result files, right-box files and calibs; evaluate every metric incl. stereo AP; format the
  table), median of 3. Single process; numpy's element-wise work is single-threaded.
- ``geometry.iou3d_100x100_ms``: ``iou_3d`` of 100 boxes against 100 boxes all packed into a
  6 m x 4 m patch (every pair passes the bounding-circle pre-filter: the worst case), median of
  5; baseline: the same matrix from a scalar Sutherland-Hodgman loop in pure Python, same run.
"""

from __future__ import annotations

import tempfile
import time

import numpy as np

from bench.common import median_time, record, write_results


def _scalar_iou3d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from sc_ros.geometry.iou import bev_corners

    def clip_area(subject, clipper):
        poly = subject
        for k in range(4):
            (ax, ay), (bx, by) = clipper[k], clipper[(k + 1) % 4]
            src, poly = poly, []
            for i, e in enumerate(src):
                s = src[i - 1]
                ein = (bx - ax) * (e[1] - ay) - (by - ay) * (e[0] - ax) >= 0
                sin = (bx - ax) * (s[1] - ay) - (by - ay) * (s[0] - ax) >= 0
                if ein != sin:
                    den = (s[0] - e[0]) * (ay - by) - (s[1] - e[1]) * (ax - bx)
                    t = ((s[0] - ax) * (ay - by) - (s[1] - ay) * (ax - bx)) / den
                    poly.append((s[0] + t * (e[0] - s[0]), s[1] + t * (e[1] - s[1])))
                if ein:
                    poly.append(e)
            if not poly:
                return 0.0
        return 0.5 * abs(sum(poly[i][0] * poly[i - 1][1] - poly[i - 1][0] * poly[i][1] for i in range(len(poly))))

    ca = [[tuple(p) for p in c[::-1]] for c in bev_corners(a)]
    cb = [[tuple(p) for p in c[::-1]] for c in bev_corners(b)]
    out = np.zeros((len(a), len(b)))
    for i in range(len(a)):
        for j in range(len(b)):
            dy = min(a[i, 1], b[j, 1]) - max(a[i, 1] - a[i, 3], b[j, 1] - b[j, 3])
            if dy <= 0:
                continue
            inter = clip_area(ca[i], cb[j]) * dy
            out[i, j] = inter / (np.prod(a[i, 3:6]) + np.prod(b[j, 3:6]) - inter)
    return out


def bench_iou() -> list[dict]:
    from sc_ros.geometry.iou import iou_3d

    rng = np.random.default_rng(0)

    def boxes(n):
        return np.c_[rng.uniform(-3, 3, n), rng.normal(1.65, 0.1, n), rng.uniform(10, 14, n),
                     rng.uniform(1.4, 1.7, n), rng.uniform(1.5, 1.9, n), rng.uniform(3.5, 4.5, n),
                     rng.uniform(-np.pi, np.pi, n)]

    a, b = boxes(100), boxes(100)
    t = median_time(lambda: iou_3d(a, b), repeats=5) * 1e3
    t0 = time.perf_counter()
    ref = _scalar_iou3d(a, b)
    t_ref = (time.perf_counter() - t0) * 1e3
    err = float(np.abs(iou_3d(a, b) - ref).max())
    return [
        record("geometry.iou3d_100x100_ms", t, "ms", goal=20, better="lower",
               baseline="geometry.iou3d_100x100_ms_scalar_python", pairs=10000,
               overlapping_pairs=int((ref > 0).sum()), speedup_vs_baseline=t_ref / t, max_abs_diff_vs_baseline=err),
        record("geometry.iou3d_100x100_ms_scalar_python", t_ref, "ms", better="lower", repeats=1),
    ]


def bench_eval(n_images: int = 3769) -> list[dict]:
    from sc_ros.eval import report
    from sc_ros.eval.kitti import evaluate
    from sc_ros.eval.loader import load_kitti_dirs
    from sc_ros.eval.synthetic import make_split, write_split

    split = make_split(n_images, seed=0)
    n_gt = sum(len(f) for f in split.gt)
    n_det = sum(len(f) for f in split.pred)
    with tempfile.TemporaryDirectory() as root:
        p = write_split(root, split)
        parts = {}

        def full():
            t0 = time.perf_counter()
            inp = load_kitti_dirs(p["label_2"], p["results"], p["split"], pred_right_dir=p["results_right"],
                                  progress=False)
            t1 = time.perf_counter()
            res = evaluate(inp.gt, inp.pred, gt_right=inp.gt_right, dt_right=inp.pred_right)
            t2 = time.perf_counter()
            report.format_table(res)
            parts.setdefault("load_s", []).append(t1 - t0)
            parts.setdefault("evaluate_s", []).append(t2 - t1)
            parts["car_moderate_bbox_r40"] = res.ap["official"]["Car"]["bbox"]["R40"]["moderate"]

        t = median_time(full, repeats=3, warmup=0)
    return [record("eval.kitti_val_split_s", t, "s", goal=30, better="lower", images=n_images,
                   gt_objects=n_gt, detections=n_det, metrics="bbox aos bev 3d stereo_left stereo_right stereo",
                   overlap_sets=2, load_s_median=float(np.median(parts["load_s"])),
                   evaluate_s_median=float(np.median(parts["evaluate_s"])),
                   car_moderate_bbox_r40=parts["car_moderate_bbox_r40"])]


def main() -> None:
    write_results("eval", bench_iou() + bench_eval())


if __name__ == "__main__":
    main()
