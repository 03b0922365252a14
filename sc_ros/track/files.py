"""Tracking over KITTI tracking-layout files: detections per frame -> track result files.

``sc-ros detect --track`` writes, per sequence ``SSSS``:

- ``OUT/detections/SSSS.txt``: every detection of every frame, one fresh id per detection (the
  detector's own frame-by-frame ids: the baseline a tracker is compared against), scored with
  ``Object3D.detection_score`` (before the depth confidence: the tracker's input);
- ``OUT/SSSS.txt``: the confirmed tracks matched in each frame (KITTI tracking result format +
  score + ``vx vz``, ``data/kitti_tracking.py``): the track id, the detection's left box, the
  track's filtered 3D box and its ground-plane velocity.

``sc-ros track`` re-runs only the tracker on stored detection files (other thresholds, with or
without odometry) without running the detector again.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from sc_ros.data.kitti_label import KittiLabel
from sc_ros.data.kitti_tracking import format_tracking_line, read_poses, read_track_file, rows_by_frame, write_text_file
from sc_ros.geometry.box3d import ry_to_alpha
from sc_ros.geometry.camera import parse_kitti_calib
from sc_ros.track.tracker import (
    CLASS_PARAM_NAMES,
    Track,
    Tracker,
    TrackerConfig,
    format_class_groups,
    parse_class_groups,
)


def track_label(t: Track) -> KittiLabel:
    """Result label of a published track: the matched detection's left box, the track's 3D box."""
    x, z = float(t.location[0]), float(t.location[2])
    box = np.asarray(t.detection.box_left, float) if t.detection is not None else np.zeros(4)
    return KittiLabel(t.cls, 0.0, 0, float(ry_to_alpha(t.rotation_y, x, z)), box, t.dims, t.location,
                      float(t.rotation_y), t.score)


def track_lines(frame: int, tracks: list[Track]) -> list[str]:
    return [format_tracking_line(frame, t.track_id, track_label(t), (t.velocity[0], t.velocity[2])) for t in tracks]


def track_frames(frames: list[tuple[int, float, np.ndarray | None, list]], config: TrackerConfig | None = None,
                 camera: np.ndarray | None = None) -> list[str]:
    """Run a fresh tracker over ``(frame index, stamp s, pose or None, detections)`` in order
    (``camera``: the left 3x4 projection matrix of the sequence, or None); returns the result
    lines."""
    tr = Tracker(config)
    lines: list[str] = []
    for f, stamp, pose, dets in frames:
        lines += track_lines(f, tr.update(dets, stamp, pose, camera))
    return lines


def write_lines(path: Path, lines: list[str]) -> None:
    write_text_file(path, "".join(ln + "\n" for ln in lines))


def parse_overrides(items: list[str], config: TrackerConfig) -> TrackerConfig:
    """Apply ``CLASS.name=value`` (or ``name=value`` for every class) settings to ``config``."""
    for it in items:
        key, eq, val = it.partition("=")
        if not eq:
            raise ValueError(f"--set {it!r}: expected CLASS.name=value or name=value")
        cls, _, name = key.rpartition(".")
        if name not in CLASS_PARAM_NAMES:
            raise ValueError(f"--set {it!r}: unknown parameter {name!r} (known: {', '.join(CLASS_PARAM_NAMES)})")
        config.set(cls or "*", name, float(val))
    return config


def _detections_from_file(path: Path):
    from sc_ros.data.kitti_label import object_from_label

    return {f: [object_from_label(r.label) for r in rows] for f, rows in rows_by_frame(read_track_file(path)).items()}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = "Track stored detection files (OUT/detections/SSSS.txt of `sc-ros detect --track`)."
    p.add_argument("--detections", required=True, metavar="DIR", help="SSSS.txt detection files")
    p.add_argument("--data", required=True, metavar="DIR", help="the KITTI tracking root they came from (times, poses)")
    p.add_argument("--out", required=True, metavar="DIR", help="where SSSS.txt track results are written")
    p.add_argument("--no-odometry", action="store_true", help="ignore the ego poses (track in the camera frame)")
    p.add_argument("--no-camera", action="store_true",
                   help="do not give the tracker the calib's P2 (box overlaps then use each track's last box "
                        "as seen, not carried to its predicted position)")
    p.add_argument("--set", action="append", default=[], metavar="CLASS.name=value",
                   help="tracker threshold, e.g. Car.gate_m=3 or min_hits=3 (all classes); repeatable")
    p.add_argument("--class-groups", default=None, metavar="A+B,...",
                   help="classes tracked as one kind of object (default: the tracker's, "
                        f"{format_class_groups(TrackerConfig().class_groups)!r}; '' = none)")
    p.add_argument("--same-object-iou", type=float, default=None, metavar="IOU",
                   help="2D IoU at which detections of one group are one object "
                        f"(default {TrackerConfig().same_object_iou})")


def run(args: argparse.Namespace) -> int:
    from sc_ros.data.kitti import KittiDataError
    from sc_ros.data.kitti_tracking import DEFAULT_FPS, tracking_root

    try:
        cfg = parse_overrides(args.set, TrackerConfig())
        if args.class_groups is not None:
            cfg.class_groups = parse_class_groups(args.class_groups)
        if args.same_object_iou is not None:
            cfg.same_object_iou = args.same_object_iou
        root = tracking_root(args.data)
        files = sorted(Path(args.detections).glob("*.txt"))
        if not files:
            raise KittiDataError(f"{args.detections}: no SSSS.txt detection files")
        n_tracks = 0
        for fp in files:
            seq = fp.stem
            dets = _detections_from_file(fp)
            n = max(list(dets) + [len(list((root / "image_02" / seq).glob("*.png"))) - 1, 0]) + 1
            tf = root / "times" / f"{seq}.txt"
            times = np.loadtxt(tf, ndmin=1) if tf.is_file() else np.arange(n) / DEFAULT_FPS
            pf = root / "pose" / f"{seq}.txt"
            poses = read_poses(pf) if pf.is_file() and not args.no_odometry else None
            cf = root / "calib" / f"{seq}.txt"
            cam = None if args.no_camera or not cf.is_file() else np.asarray(parse_kitti_calib(cf)["P2"]).reshape(3, 4)
            lines = track_frames([(f, float(times[f]), None if poses is None else poses[f], dets.get(f, []))
                                  for f in range(n)], cfg, cam)
            n_tracks += len({ln.split()[1] for ln in lines})
            write_lines(Path(args.out) / f"{seq}.txt", lines)
    except (ValueError, KittiDataError, OSError) as e:
        print(f"sc-ros track: error: {e}", file=sys.stderr)
        return 2
    print(f"{len(files)} sequences, {n_tracks} tracks -> {args.out}")
    return 0


def detect_and_track(args: argparse.Namespace, detector_options: dict) -> int:
    """``sc-ros detect --track``: detect every frame of every sequence of ``args.data`` (or
    ``--split``: comma-separated sequence ids), then track (module docstring)."""
    from tqdm import tqdm

    from sc_ros.data.kitti import KittiDataError
    from sc_ros.data.kitti_label import label_from_object
    from sc_ros.data.kitti_tracking import TrackingSequence, sequence_ids
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    try:
        seqs = args.split.split(",") if args.split else sequence_ids(args.data)
        data = [TrackingSequence(args.data, s) for s in seqs]
        det = StereoDetector(args.checkpoint or default_model_path(), device=args.device, precision=args.precision,
                             **detector_options)
    except (ValueError, FileNotFoundError, RuntimeError, KittiDataError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    total = sum(min(len(s), args.limit or len(s)) for s in data)
    bar = tqdm(total=total, unit="frame", disable=not sys.stderr.isatty())
    n_det = n_trk = 0
    for s in data:
        frames, det_lines, next_id = [], [], 1
        for k in range(min(len(s), args.limit or len(s))):
            left, right = s[k]
            objects = det.detect(left, right, s.camera)
            f = s.frame_index(k)
            for o in objects:
                # the tracker's input score (before the depth confidence), so that `sc-ros track`
                # on these files floors detections as the tracker here does
                lab = label_from_object(o)
                if o.detection_score is not None:
                    lab.score = o.detection_score
                det_lines.append(format_tracking_line(f, next_id, lab))
                next_id += 1
            pose = None if (s.poses is None or args.no_odometry) else s.poses[k]
            frames.append((f, float(s.times[k]), pose, objects))
            bar.update()
        lines = track_frames(frames, camera=s.camera.P_left)
        write_lines(out / "detections" / f"{s.seq}.txt", det_lines)
        write_lines(out / f"{s.seq}.txt", lines)
        n_det += next_id - 1
        n_trk += len({ln.split()[1] for ln in lines})
    bar.close()
    print(f"{len(data)} sequences, {total} frames, {n_det} detections, {n_trk} tracks -> {out} "
          f"(detections in {out / 'detections'})")
    return 0
