"""``sc-ros eval-tracking``: HOTA, CLEAR MOT (TrackEval) and velocity errors of tracking results
against KITTI tracking ground truth (``sc_ros/eval/tracking.py``)."""

from __future__ import annotations

import argparse
import json
import math
import sys

from sc_ros.eval.tracking import CLASSES

_ROWS = [("HOTA", "HOTA", "{:.2f}"), ("DetA", "DetA", "{:.2f}"), ("AssA", "AssA", "{:.2f}"),
         ("MOTA", "MOTA", "{:.2f}"), ("MOTP", "MOTP", "{:.2f}"), ("IDF1", "IDF1", "{:.2f}"),
         ("IDSW", "IDSW", "{}"), ("IDSW / 100 GT tracks", "IDSW_per_100_gt_tracks", "{:.2f}"),
         ("GT tracks", "GT_IDs", "{}"), ("result tracks", "IDs", "{}"), ("Frag", "Frag", "{}"),
         ("vel. err. moving (m/s)", "median_velocity_error_moving_mps", "{:.3f}"),
         ("vel. err. moving <= 30 m", "median_velocity_error_moving_within_30m_mps", "{:.3f}"),
         ("speed stationary (m/s)", "median_speed_stationary_mps", "{:.3f}"),
         ("speed stationary <= 30 m", "median_speed_stationary_within_30m_mps", "{:.3f}"),
         ("matched pairs moving", "pairs_moving", "{}"), ("matched pairs stationary", "pairs_stationary", "{}")]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("HOTA and CLEAR MOT (TrackEval, KITTI 2D-box rules) per class, the median velocity error "
                     "of matched moving objects and the median tracked speed of stationary ones (m/s).")
    p.add_argument("--gt", required=True, metavar="DIR",
                   help="KITTI tracking root (with training/label_02, optional pose/ and times/) or its training/")
    p.add_argument("--pred", required=True, metavar="DIR",
                   help="results: SSSS.txt per sequence in the KITTI tracking format + score [+ vx vz]")
    p.add_argument("--classes", default=",".join(CLASSES), help="comma-separated classes (default %(default)s)")
    p.add_argument("--seqs", default=None, help="comma-separated sequence ids (default: every GT sequence)")
    p.add_argument("--relative-velocity", action="store_true",
                   help="compare with velocities relative to the camera (results tracked without ego poses)")
    p.add_argument("--oracle-ids", action="store_true",
                   help="--pred holds per-frame detections (detect --track's detections/): score them with the "
                        "id of the ground truth each overlaps (2D IoU >= 0.5), the bound of a tracker that "
                        "associates perfectly")
    p.add_argument("--json", metavar="OUT", help="write the metrics as JSON")


def run(args: argparse.Namespace) -> int:
    import tempfile

    from sc_ros.data.kitti import KittiDataError
    from sc_ros.eval.tracking import evaluate_tracking, oracle_ids

    classes = [c.strip() for c in args.classes.split(",") if c.strip()]
    bad = [c for c in classes if c not in CLASSES]
    if bad:
        print(f"sc-ros eval-tracking: error: unknown class {bad[0]!r} (known: {', '.join(CLASSES)})", file=sys.stderr)
        return 2
    seqs = [s.strip() for s in args.seqs.split(",")] if args.seqs else None
    try:
        with tempfile.TemporaryDirectory(prefix="sc_ros_oracle.") as tmp:
            pred = oracle_ids(args.gt, args.pred, tmp, seqs) if args.oracle_ids else args.pred
            res = evaluate_tracking(args.gt, pred, classes, seqs, args.relative_velocity)
    except (KittiDataError, OSError) as e:
        print(f"sc-ros eval-tracking: error: {e}", file=sys.stderr)
        return 2
    w = max(len(r[0]) for r in _ROWS)
    print(" " * w + "".join(f"{c:>12}" for c in classes))
    for title, key, fmt in _ROWS:
        vals = [res[c][key] for c in classes]
        cells = ["-" if isinstance(v, float) and math.isnan(v) else fmt.format(v) for v in vals]
        print(f"{title:<{w}}" + "".join(f"{c:>12}" for c in cells))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
            fh.write("\n")
    return 0
