"""Tracking metrics on the KITTI tracking format: HOTA and CLEAR MOT from TrackEval, plus
velocity errors and ID switches per 100 ground-truth tracks.

HOTA, CLEAR MOT (MOTA, MOTP, IDSW, ...), IDF1 and the counts come from TrackEval (pinned
``trackeval==1.3.0``, the KITTI tracking benchmark's implementation) with its KITTI 2D-box
rules: similarity = 2D IoU of the left-image boxes; ``Van`` is a distractor of ``Car`` and
``Person_sitting`` of ``Pedestrian``; ground truth that is truncated (tracking level > 0) or
occluded beyond level 2 is a distractor too; unmatched results under 25 px tall or more than half
inside a DontCare region are ignored. TrackEval evaluates only car and pedestrian: ``Cyclist``
is evaluated here by the same rules with no distractor class (the dataset class below relabels
cyclists as the evaluated class and everything else as non-evaluated classes, then calls
TrackEval's own preprocessing). HOTA is TrackEval's: the mean over localisation thresholds
alpha = 0.05 .. 0.95 of sqrt(DetA * AssA).

Velocity (not in TrackEval): per frame and class, ground-truth objects (not DontCare) and
results with velocity columns are matched one to one by 2D IoU >= 0.5 (Hungarian). The ground
truth velocity of an object is the central difference of its positions over the neighbouring
frames (one-sided at the ends of its track) in the world frame of the ego poses
(``pose/SSSS.txt``), expressed in the frame's camera axes: velocity over ground; without poses,
or with ``relative=True``, the difference of its camera-frame positions (velocity relative to the
camera). Errors are ground-plane (x, z) vector differences in m/s.

Association bound (``oracle_ids``, ``sc-ros eval-tracking --oracle-ids``): per-frame detections
(e.g. the ``detections/`` files of ``sc-ros detect --track``) each given the id of the ground
truth it overlaps (2D IoU >= 0.5, classes of one ``ORACLE_GROUPS`` group, one detection per
ground truth per frame by the Hungarian method on IoU, a detection of the ground truth's own
class before one of another class of its group; the rest fresh ids) and scored like
results: the HOTA / AssA / ID switches of a tracker that associates perfectly and publishes
every detection, in every frame and from the first. No tracker that only links these detections
gets past it, so it separates what the detector limits from what the tracker does.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from sc_ros.data.kitti import KittiDataError
from sc_ros.data.kitti_tracking import (
    DEFAULT_FPS,
    format_tracking_line,
    read_poses,
    read_track_file,
    rows_by_frame,
    sequence_ids,
    tracking_root,
    write_text_file,
)
from sc_ros.geometry.iou import iou_2d

CLASSES = ("Car", "Pedestrian", "Cyclist")
# classes a detection may take a ground-truth id from (the detector confuses within a group)
ORACLE_GROUPS = (("Car", "Van", "Truck"), ("Pedestrian", "Person_sitting", "Cyclist"))
MOVING_MPS = 0.5        # ground truth faster than this is "moving"
STATIONARY_MPS = 0.05   # ... slower than this is "stationary"
NEAR_M = 30.0           # "within 30 m": camera depth z


def _trackeval():
    """Import TrackEval quietly (it prints a warning when pycocotools, needed only by its BURST
    dataset, is missing)."""
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        import trackeval
    return trackeval


def _dataset_class():
    trackeval = _trackeval()

    class KittiTracking3Class(trackeval.datasets.Kitti2DBox):
        """TrackEval's KITTI 2D-box dataset with Cyclist evaluable (module docstring)."""

        def __init__(self, config, classes):
            super().__init__({**config, "CLASSES_TO_EVAL": ["car"]})
            self.valid_classes = ["car", "pedestrian", "cyclist"]
            self.class_list = [c.lower() for c in classes]

        def get_preprocessed_seq_data(self, raw_data, cls):
            if cls != "cyclist":
                return super().get_preprocessed_seq_data(raw_data, cls)
            ids = self.class_name_to_class_id
            # cyclist -> the id evaluated as 'pedestrian'; pedestrians and persons -> misc
            remap = {ids["cyclist"]: ids["pedestrian"], ids["pedestrian"]: ids["misc"], ids["person"]: ids["misc"]}

            def relabel(a):
                return np.array([remap.get(int(c), int(c)) for c in a], dtype=int)

            data = dict(raw_data)
            data["gt_classes"] = [relabel(c) for c in raw_data["gt_classes"]]
            data["tracker_classes"] = [relabel(c) for c in raw_data["tracker_classes"]]
            return super().get_preprocessed_seq_data(data, "pedestrian")

    return KittiTracking3Class


def _seq_lengths(gt: Path, pred: Path, seqs: list[str]) -> dict[str, int]:
    n = {}
    for s in seqs:
        img = gt / "image_02" / s
        frames = [int(p.stem) for p in img.glob("*.png")] if img.is_dir() else []
        for f in (gt / "label_02" / f"{s}.txt", pred / f"{s}.txt"):
            if f.is_file():
                frames += [r.frame for r in read_track_file(f)]
        n[s] = max(frames) + 1 if frames else 1
    return n


def trackeval_metrics(gt_root: str | os.PathLike, pred_dir: str | os.PathLike, classes=CLASSES,
                      seqs: list[str] | None = None) -> dict:
    """HOTA / CLEAR / Identity / Count of TrackEval, combined over sequences, per class:
    ``{cls: {"HOTA": %, "DetA": %, "AssA": %, "LocA": %, "MOTA": %, "MOTP": %, "IDSW": n, "IDF1": %,
    "GT_IDs": n, "IDs": n, "IDSW_per_100_gt_tracks": n, "CLR_TP", "CLR_FN", "CLR_FP", "Frag", "MT", "ML"}}``.
    A missing result file counts as an empty one."""
    trackeval = _trackeval()
    gt = tracking_root(gt_root)
    pred = Path(pred_dir)
    seqs = seqs or sequence_ids(gt)
    for s in seqs:
        if not (gt / "label_02" / f"{s}.txt").is_file():
            raise KittiDataError(f"{gt / 'label_02' / (s + '.txt')}: ground truth missing")
    lengths = _seq_lengths(gt, pred, seqs)
    with tempfile.TemporaryDirectory(prefix="sc_ros_trackeval.") as tmp:
        g = Path(tmp) / "gt"
        (g / "label_02").mkdir(parents=True)
        t = Path(tmp) / "trackers" / "pred" / "data"
        t.mkdir(parents=True)
        for s in seqs:
            os.symlink((gt / "label_02" / f"{s}.txt").resolve(), g / "label_02" / f"{s}.txt")
            p = pred / f"{s}.txt"
            if p.is_file():
                read_track_file(p)                        # a malformed line fails here with file:line
                os.symlink(p.resolve(), t / f"{s}.txt")
            else:
                (t / f"{s}.txt").write_text("")
        (g / "evaluate_tracking.seqmap.training").write_text(
            "".join(f"{s} empty 000000 {lengths[s]:06d}\n" for s in seqs))
        cfg = {"GT_FOLDER": str(g), "TRACKERS_FOLDER": str(Path(tmp) / "trackers"), "OUTPUT_FOLDER": str(tmp),
               "TRACKERS_TO_EVAL": ["pred"], "PRINT_CONFIG": False, "SPLIT_TO_EVAL": "training"}
        ds = _dataset_class()(cfg, [c.lower() for c in classes])
        ev = trackeval.Evaluator({"USE_PARALLEL": False, "PRINT_RESULTS": False, "PRINT_CONFIG": False,
                                  "TIME_PROGRESS": False, "OUTPUT_SUMMARY": False, "OUTPUT_DETAILED": False,
                                  "PLOT_CURVES": False, "LOG_ON_ERROR": None, "BREAK_ON_ERROR": True,
                                  "OUTPUT_EMPTY_CLASSES": False})
        metrics = [trackeval.metrics.HOTA(), trackeval.metrics.CLEAR({"PRINT_CONFIG": False}),
                   trackeval.metrics.Identity({"PRINT_CONFIG": False})]   # the Evaluator adds Count
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):
            res, msg = ev.evaluate([ds], metrics)
    name = next(iter(res))
    if msg[name]["pred"] != "Success":
        raise RuntimeError(f"TrackEval failed: {msg[name]['pred']}")
    comb = res[name]["pred"]["COMBINED_SEQ"]
    out = {}
    for c in classes:
        r = comb[c.lower()]
        h, cl, idn, cnt = r["HOTA"], r["CLEAR"], r["Identity"], r["Count"]
        d = {k: 100.0 * float(np.mean(h[k])) for k in ("HOTA", "DetA", "AssA", "LocA")}
        d.update({k: 100.0 * float(cl[k]) for k in ("MOTA", "MOTP")})
        d.update({k: int(cl[k]) for k in ("IDSW", "CLR_TP", "CLR_FN", "CLR_FP", "Frag", "MT", "ML")})
        d["IDF1"] = 100.0 * float(idn["IDF1"])
        d.update({k: int(cnt[k]) for k in ("GT_IDs", "IDs", "GT_Dets", "Dets")})
        d["IDSW_per_100_gt_tracks"] = 100.0 * d["IDSW"] / d["GT_IDs"] if d["GT_IDs"] else float("nan")
        out[c] = d
    return out


# ----------------------------------------------------------------------------- velocity
def gt_velocities(rows_by_f: dict, poses: np.ndarray | None, times: np.ndarray) -> dict[tuple[int, int], np.ndarray]:
    """Ground-truth ground-plane velocity (vx, vz) m/s in the frame's camera axes, keyed by
    (frame, track id) (module docstring: central differences, world frame when ``poses``)."""
    pos: dict[int, dict[int, np.ndarray]] = {}
    for f, rows in rows_by_f.items():
        for r in rows:
            if r.track_id < 0 or r.label.type == "DontCare":
                continue
            p = r.label.location
            if poses is not None:
                p = poses[f, :3, :3] @ p + poses[f, :3, 3]
            pos.setdefault(r.track_id, {})[f] = p
    out = {}
    for tid, track in pos.items():
        for f, p in track.items():
            a, b = track.get(f - 1), track.get(f + 1)
            fa, fb = (f - 1 if a is not None else f), (f + 1 if b is not None else f)
            if fa == fb:
                continue
            v = ((b if b is not None else p) - (a if a is not None else p)) / (times[fb] - times[fa])
            if poses is not None:
                v = poses[f, :3, :3].T @ v
            out[(f, tid)] = v[[0, 2]]
    return out


def velocity_pairs(gt_root: str | os.PathLike, pred_dir: str | os.PathLike, cls: str = "Car",
                   seqs: list[str] | None = None, relative: bool = False, min_iou: float = 0.5) -> dict:
    """Matched (ground truth, result) pairs of class ``cls`` over all sequences, as arrays:
    ``gt_speed`` m/s, ``depth`` m (gt camera z), ``error`` m/s (|v_result - v_gt|), ``speed``
    (the result's), ``gt_id`` (sequence-qualified strings)."""
    gt = tracking_root(gt_root)
    seqs = seqs or sequence_ids(gt)
    acc = {k: [] for k in ("gt_speed", "depth", "error", "speed", "gt_id")}
    for s in seqs:
        pf = Path(pred_dir) / f"{s}.txt"
        if not pf.is_file():
            continue
        g_rows = rows_by_frame(read_track_file(gt / "label_02" / f"{s}.txt"))
        p_rows = rows_by_frame(read_track_file(pf))
        n = max(list(g_rows) + list(p_rows) + [0]) + 1
        pose_file = gt / "pose" / f"{s}.txt"
        poses = read_poses(pose_file) if (pose_file.is_file() and not relative) else None
        tf = gt / "times" / f"{s}.txt"
        times = np.loadtxt(tf, ndmin=1) if tf.is_file() else np.arange(n) / DEFAULT_FPS
        vel = gt_velocities(g_rows, poses, times)
        for f, prow in p_rows.items():
            prow = [r for r in prow if r.label.type == cls and r.velocity is not None]
            grow = [r for r in g_rows.get(f, []) if r.label.type == cls and (f, r.track_id) in vel]
            if not prow or not grow:
                continue
            iou = iou_2d(np.array([r.label.bbox for r in grow]), np.array([r.label.bbox for r in prow]))
            gi, pi = linear_sum_assignment(-iou)
            for a, b in zip(gi, pi):
                if iou[a, b] < min_iou:
                    continue
                vg, vp = vel[(f, grow[a].track_id)], prow[b].velocity
                acc["gt_speed"].append(float(np.hypot(*vg)))
                acc["depth"].append(float(grow[a].label.location[2]))
                acc["error"].append(float(np.hypot(*(vp - vg))))
                acc["speed"].append(float(np.hypot(*vp)))
                acc["gt_id"].append(f"{s}:{grow[a].track_id}")
    return {k: np.array(v) for k, v in acc.items()}


def velocity_summary(pairs: dict) -> dict:
    """Medians of ``velocity_pairs``: error of moving objects (all, within ``NEAR_M``), tracked
    speed of stationary ones (all, within ``NEAR_M``), with counts."""
    def med(x):
        return float(np.median(x)) if len(x) else float("nan")

    mv = pairs["gt_speed"] > MOVING_MPS
    st = pairs["gt_speed"] < STATIONARY_MPS
    near = pairs["depth"] <= NEAR_M
    return {"median_velocity_error_moving_mps": med(pairs["error"][mv]),
            "median_velocity_error_moving_within_30m_mps": med(pairs["error"][mv & near]),
            "median_velocity_error_all_mps": med(pairs["error"]),
            "median_speed_stationary_mps": med(pairs["speed"][st]),
            "median_speed_stationary_within_30m_mps": med(pairs["speed"][st & near]),
            "pairs_moving": int(mv.sum()), "pairs_moving_within_30m": int((mv & near).sum()),
            "pairs_stationary": int(st.sum()), "pairs": int(len(pairs["error"]))}


def oracle_ids(gt_root: str | os.PathLike, det_dir: str | os.PathLike, out_dir: str | os.PathLike,
               seqs: list[str] | None = None, min_iou: float = 0.5) -> Path:
    """Write ``out_dir/SSSS.txt``: the detections of ``det_dir/SSSS.txt`` with ground-truth ids
    (module docstring, "Association bound"); a detection that takes none gets an id above every
    ground-truth id, unique over the sequence. Returns ``out_dir``."""
    gt = tracking_root(gt_root)
    seqs = seqs or sequence_ids(gt)
    group = {c: k for k, g in enumerate(ORACLE_GROUPS) for c in g}
    out = Path(out_dir)
    for s in seqs:
        gt_rows = rows_by_frame(read_track_file(gt / "label_02" / f"{s}.txt"))
        dp = Path(det_dir) / f"{s}.txt"
        det_rows = rows_by_frame(read_track_file(dp)) if dp.is_file() else {}
        fresh = 1 + max([r.track_id for rows in gt_rows.values() for r in rows] + [0])
        lines = []
        for f in sorted(det_rows):
            d = det_rows[f]
            g = [r for r in gt_rows.get(f, []) if r.label.type in group]
            ids = [-1] * len(d)
            if g:
                iou = iou_2d(np.array([r.label.bbox for r in d]), np.array([r.label.bbox for r in g]))
                same = np.array([[group.get(a.label.type, -1) == group[b.label.type] for b in g] for a in d])
                exact = np.array([[a.label.type == b.label.type for b in g] for a in d])
                ok = same & (iou >= min_iou)
                # the detection of the ground truth's own class first (a person reported as a
                # pedestrian and as a cyclist: the pedestrian keeps the id), then the larger IoU
                for i, j in zip(*linear_sum_assignment(-np.where(ok, iou + exact, 0.0))):
                    if ok[i, j]:
                        ids[i] = g[j].track_id
            for r, k in zip(d, ids):
                if k < 0:
                    k, fresh = fresh, fresh + 1
                extra = () if r.velocity is None else tuple(r.velocity)
                lines.append(format_tracking_line(f, k, r.label, extra))
        write_text_file(out / f"{s}.txt", "".join(ln + "\n" for ln in lines))
    return out


def evaluate_tracking(gt_root, pred_dir, classes=CLASSES, seqs=None, relative: bool = False) -> dict:
    """Every metric, per class: TrackEval's plus the velocity summary."""
    out = trackeval_metrics(gt_root, pred_dir, classes, seqs)
    for c in classes:
        out[c].update(velocity_summary(velocity_pairs(gt_root, pred_dir, c, seqs, relative)))
    return out
