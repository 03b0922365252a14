"""``sc-ros eval``: KITTI metrics of a result folder against ``label_2`` ground truth.

Thin wrapper: ``loader.load_kitti_dirs`` reads the folders, ``kitti.evaluate`` computes, and
``report`` prints the devkit-style table and writes the JSON and plots.
"""

from __future__ import annotations

import argparse
import sys

from sc_ros.data.kitti_label import KittiFormatError
from sc_ros.eval.kitti import DEFAULT_CLASSES, evaluate
from sc_ros.geometry.camera import CameraError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "KITTI object metrics (official devkit rules): AP_2D (bbox), AOS, AP_BEV, AP_3D as R11 and R40 "
        "for Easy/Moderate/Hard at the official and the loose minimum overlaps; with --pred-right also "
        "Stereo R-CNN's stereo AP_2D (left, right, stereo).")
    parser.add_argument("--gt", required=True, metavar="DIR", help="ground truth label_2 folder (<id>.txt)")
    parser.add_argument("--pred", required=True, metavar="DIR",
                        help="result folder: <id>.txt in the KITTI result format (label fields + score); "
                             "a missing file counts as no detections")
    parser.add_argument("--split", metavar="FILE",
                        help="image ids to evaluate, one per line (default: every file in --gt)")
    parser.add_argument("--calib", metavar="DIR",
                        help="calib folder for ground-truth right boxes (default: the sibling 'calib' of --gt)")
    parser.add_argument("--classes", default=",".join(DEFAULT_CLASSES),
                        help="comma-separated classes (default %(default)s; also Van, Person_sitting)")
    parser.add_argument("--pred-right", metavar="DIR",
                        help="right-image boxes parallel to --pred: line k of <id>.txt is detection k's right "
                             "box, same line format (type must match); adds stereo_left/right/stereo AP")
    parser.add_argument("--json", metavar="OUT", help="write json[overlap_set][class][metric][recall][difficulty]")
    parser.add_argument("--plots", metavar="DIR", help="write precision-recall PNGs into DIR")


def run(args: argparse.Namespace) -> int:
    from sc_ros.eval import report
    from sc_ros.eval.loader import load_kitti_dirs

    classes = [c for c in (s.strip() for s in args.classes.split(",")) if c]
    try:
        if not classes:
            raise ValueError("--classes: no class given")
        inputs = load_kitti_dirs(args.gt, args.pred, split=args.split, calib_dir=args.calib,
                                 pred_right_dir=args.pred_right)
        for w in inputs.warnings:
            print(f"warning: {w}", file=sys.stderr)
        result = evaluate(inputs.gt, inputs.pred, classes, gt_right=inputs.gt_right, dt_right=inputs.pred_right)
    except (KittiFormatError, CameraError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    sys.stdout.write(report.format_table(result))
    if args.json:
        print(f"wrote {report.write_json(args.json, result)}")
    if args.plots:
        paths = report.save_pr_plots(result, args.plots)
        print(f"wrote {len(paths)} plots to {args.plots}")
    return 0
