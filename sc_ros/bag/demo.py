"""``make demo``: process the bundled demo recording with the shipped model and score it.

Runs ``sc-ros bag process`` on ``bags/demo`` (synthetic, with ground truth) into
``out/demo_detections`` and prints frames, frames/s, detections per frame, AP_3D
(Moderate, Car, IoU 0.7, R40) against the recording's ground-truth topic, the median depth
error of matched cars, precision and recall of the published cars (3D IoU >= 0.5, and left
2D box IoU >= 0.5; :func:`sc_ros.bag.demo_recording.precision_recall`), the depth limit
applied (``max_depth``: the model's training depth range) and where the output bag is.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="sc_ros.bag.demo", description=__doc__.split("\n")[0])
    p.add_argument("--bag", default=str(ROOT / "bags" / "demo"))
    p.add_argument("--out", default=str(ROOT / "out" / "demo_detections"))
    p.add_argument("--checkpoint", default=None)
    args = p.parse_args(argv)

    from sc_ros.bag.demo_recording import score_against_ground_truth
    from sc_ros.bag.io import BagError
    from sc_ros.bag.tools import BagSettings, process
    from sc_ros.bag.topics import PRESETS
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    ckpt = Path(args.checkpoint) if args.checkpoint else default_model_path()
    if not Path(args.bag).exists():
        print(f"make demo: the demo recording {args.bag} is missing", file=sys.stderr)
        return 1
    if not ckpt.is_file():
        print(f"make demo: the model {ckpt} is missing (see models/README.md)", file=sys.stderr)
        return 1
    out = Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    print(f"model:  {ckpt}\nbag:    {args.bag}")
    try:
        det = StereoDetector(ckpt)
        s = process(args.bag, str(out), det, BagSettings(dict(PRESETS["default"])))
    except (BagError, ValueError, OSError) as exc:
        print(f"make demo: {exc}", file=sys.stderr)
        return 1
    score = score_against_ground_truth(args.bag, str(out))
    res = score["result"]
    ap = res.ap["official"]["Car"]["3d"]["R40"]["moderate"] if res is not None else float("nan")
    ap_bev = res.ap["official"]["Car"]["bev"]["R40"]["moderate"] if res is not None else float("nan")
    print(f"frames:               {s['frames']}")
    pipe_fps = s["frames"] / max(s["pipeline_s"], 1e-9)
    print(f"frames/s:             {s['frames_per_s']:.2f} (pipeline alone {pipe_fps:.2f})")
    print(f"detections per frame: {s['detections'] / max(1, s['frames']):.2f}")
    print(f"AP_3D  Car Moderate (IoU 0.7, R40): {ap:.2f}")
    print(f"AP_BEV Car Moderate (IoU 0.7, R40): {ap_bev:.2f}")
    print(f"median depth error (matched cars):  {score['median_depth_error_m']:.3f} m over {score['matched_cars']}")
    for key, what in (("pr", "3D IoU >= 0.5"), ("pr_2d", "2D IoU >= 0.5")):
        pr = score[key]
        print(f"precision / recall Car ({what}): {pr['precision']:.3f} / {pr['recall']:.3f} "
              f"(tp {pr['tp']}, fp {pr['fp']}, fn {pr['fn']})")
    far = score["pr"]
    print(f"depth limit:          {s['max_depth']:.1f} m ({s['max_depth_source']}); farthest ground-truth car "
          f"{far['farthest_gt_m']:.1f} m, farthest false positive {far['farthest_false_positive_m']:.1f} m")
    print(f"output bag:           {s['out']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
