"""``sc-ros detect``: run the detector over a KITTI-layout folder and write KITTI result files.

For every image id of the split, ``OUT/<id>.txt`` holds one result line per detection
(label fields + score; empty file when nothing is found) and ``OUT/right/<id>.txt`` the
parallel right-image boxes, the format ``sc-ros eval --pred-right`` reads.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sc_ros.geometry.align import PIXEL_BUDGET
from sc_ros.model.engines import BACKENDS, PRECISIONS
from sc_ros.pipeline.detector import ALIGN_MODES, KEYPOINT_STRATEGIES, ORIENTATION_MODES
from sc_ros.pipeline.params import DETECTOR_OPTIONS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", help="model checkpoint (default: the shipped model)")
    p.add_argument("--data", required=True, help="KITTI object root (with training/ and ImageSets/) or a subset dir")
    p.add_argument("--split", default=None, help="split file or name (e.g. val); default: every image")
    p.add_argument("--out", required=True, help="result folder")
    p.add_argument("--align", choices=ALIGN_MODES, default="screened")
    p.add_argument("--keypoints", choices=KEYPOINT_STRATEGIES, default=None,
                   help="keypoint strategy at inference (default: the checkpoint's)")
    p.add_argument("--orientation", choices=ORIENTATION_MODES, default=None,
                   help="box yaw solved (the paper) or held at the network's (default: the detector's)")
    p.add_argument("--no-dims-refiner", action="store_true",
                   help="do not apply the checkpoint's dimension refiner (the one-stage network's dims)")
    p.add_argument("--score-threshold", type=float, default=None)
    p.add_argument("--class-score-thresholds", default=None, metavar="CLASS=S,...",
                   help="per-class score thresholds replacing --score-threshold for those classes "
                        "(default: the model's own; '' = none)")
    p.add_argument("--occluder-min-score", type=float, default=None, metavar="S",
                   help="only detections of this score or more hide others (default: the model's centre threshold)")
    p.add_argument("--occlusion-min-row-overlap", type=float, default=None, metavar="R",
                   help="a nearer box hides another in the occlusion screening only over this fraction of its "
                        "rows (default 0.3; 0 = the paper's columns only)")
    p.add_argument("--unrefined-score-factor", type=float, default=None, metavar="F",
                   help="score factor of detections the alignment did not refine (default 0.7; 1 = off)")
    p.add_argument("--depth-confidence", type=float, default=None, metavar="W",
                   help="weight of the depth term of the published score (default 0.5; 0 = off)")
    p.add_argument("--align-window-fraction", type=float, default=None, metavar="F",
                   help="alignment depth window half-width as a fraction of the solved depth (default 0.15)")
    p.add_argument("--align-window-min-m", type=float, default=None, metavar="M",
                   help="smallest alignment depth window half-width in metres (default 1.0)")
    p.add_argument("--align-pixel-budget", type=int, default=None, metavar="N",
                   help=f"alignment pixels of all objects of a frame together (default {PIXEL_BUDGET})")
    p.add_argument("--solve-max-residual-px", type=float, default=None, metavar="PX",
                   help="drop objects whose box solve leaves an RMS residual above PX pixels (default 20; "
                        "scaled up for boxes over 100 px tall)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="auto, fp32, bf16, or int8 (OpenVINO only, post-training quantised)")
    p.add_argument("--backend", choices=BACKENDS, default="auto",
                   help="inference engine; auto = the fastest installed on this machine (sc_ros.model.engines)")
    p.add_argument("--limit", type=int, default=None, help="only the first N images")
    p.add_argument("--max-input-pixels", type=int, default=None,
                   help="pixel budget of the camera-normalised network input (default: the detector's)")
    p.add_argument("--track", action="store_true",
                   help="--data is a KITTI tracking folder: track each sequence and write OUT/SSSS.txt track results "
                        "and OUT/detections/SSSS.txt (sc_ros/track/files.py)")
    p.add_argument("--no-odometry", action="store_true",
                   help="with --track: ignore the sequences' ego poses (track in the camera frame)")


def write_results(out: Path, image_id: str, objects) -> list:
    """``out/<id>.txt`` (KITTI result lines) and ``out/right/<id>.txt`` (the parallel right boxes,
    as ``sc-ros eval --pred-right`` reads them) of one image; returns the result labels.
    ``out/right`` must exist."""
    from sc_ros.data.kitti_label import KittiLabel, label_from_object, write_label_file

    labels = [label_from_object(o) for o in objects]
    write_label_file(out / f"{image_id}.txt", labels)
    write_label_file(out / "right" / f"{image_id}.txt",
                     [KittiLabel(type=o.cls, bbox=o.box_right, score=o.score) for o in objects])
    return labels


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sc_ros.data.kitti import KittiObjectDataset
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    opts = {"dense_alignment": args.align}
    if args.keypoints:
        opts["keypoint_strategy"] = args.keypoints
    if args.orientation:
        opts["orientation"] = args.orientation
    if args.no_dims_refiner:
        opts["dims_refiner"] = False
    for k in DETECTOR_OPTIONS:  # the options this CLI exposes under the parameter's own name
        if getattr(args, k, None) is not None:
            opts[k] = getattr(args, k)
    if args.track:
        from sc_ros.track.files import detect_and_track

        return detect_and_track(args, opts)
    try:  # a bad folder, split or model is reported, not raised (CheckpointError is a ValueError)
        ds = KittiObjectDataset(args.data, split=args.split, classes=None)
        ids = ds.ids[: args.limit] if args.limit else ds.ids
        det = StereoDetector(args.checkpoint or default_model_path(), device=args.device,
                             precision=args.precision, backend=args.backend, **opts)
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    (out / "right").mkdir(parents=True, exist_ok=True)
    n_obj = 0
    for i in tqdm(range(len(ids)), unit="img", disable=not sys.stderr.isatty()):
        s = ds[i]
        objects = det.detect(s.left, s.right, s.camera)
        n_obj += len(objects)
        write_results(out, s.image_id, objects)
    print(f"{len(ids)} images, {n_obj} detections -> {out} (right boxes in {out / 'right'})")
    return 0
