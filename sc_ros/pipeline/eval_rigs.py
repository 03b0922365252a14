"""``sc-ros eval-rigs``: one model, many stereo rigs — accuracy and depth error per rig.

For every rig (the presets of :mod:`sc_ros.data.rigs` by default, or any preset or rig spec
``WxH:fx=F:b=B[...]`` of :func:`sc_ros.data.rigs.parse_rig`, so users score their own camera) it
renders ``--frames`` frames of ``--seed`` with the synthetic generator (KITTI object layout,
under ``OUT/<rig>/data``, a spec's folder named by ``rig_folder``; reused when the folder holds
the same rig, seed and frame count), runs the detector over them (result files under
``OUT/<rig>/pred``, as ``sc-ros detect`` writes them), evaluates with the KITTI metrics
(:func:`sc_ros.eval.kitti.evaluate`) and prints one table:

- Car: AP_2D (IoU 0.7), AP_3D at IoU 0.7 and at 0.5; Pedestrian and Cyclist: AP_3D at 0.5;
  all Moderate, R40;
- the median depth error of matched cars (2D IoU >= 0.5 with a Car ground truth, greedy by
  score) per depth bin, beside the rig's stereo limit ``sigma_z = z^2 * 0.5 px / (f b)``
  (a half-pixel disparity error at the ground-truth depth; median over the bin's cars);
- frames/s of the detector (median per-frame time, end to end on the loaded images).

``--json`` writes everything (also the goal ratios against the ``kitti`` rig).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sc_ros.geometry.camera import depth_sigma

DEPTH_BINS = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 70.0)  # metres
DISPARITY_SIGMA_PX = 0.5
DEFAULT_SEED = 9001  # no training or tuning run used it (models/README.md lists the seeds used)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from sc_ros.data.rigs import PRESETS
    from sc_ros.model.engines import PRECISIONS

    p.add_argument("--checkpoint", help="model checkpoint (default: the shipped model)")
    p.add_argument("--rigs", default=",".join(PRESETS),
                   help="comma-separated rig presets or specs WxH:fx=F:b=B[:cx=X][:cy=Y][:height=M][:pitch=DEG][:mono] "
                        "(px, m, deg) (default: %(default)s)")
    p.add_argument("--frames", type=int, default=40, help="frames per rig (default: 40)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="scene seed, the same for every rig")
    p.add_argument("--out", default="out/eval_rigs", help="work folder (rendered data, result files)")
    p.add_argument("--json", metavar="FILE", help="write the table and details as JSON")
    p.add_argument("--max-input-pixels", type=int, default=None, help="detector pixel budget (default: its own)")
    p.add_argument("--workers", type=int, default=2, help="processes that render frames (default: 2)")
    p.add_argument("--supersample", type=int, default=3, metavar="K",
                   help="render each pixel from K x K samples (sc-ros synth --supersample; default: 3; 1 = the "
                        "hard-edged generator of the figures before 2026-12-23)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", choices=PRECISIONS, default="auto", help="int8: OpenVINO only")


def sigma_z(z: np.ndarray, fb: float, disparity_sigma: float = DISPARITY_SIGMA_PX) -> np.ndarray:
    """Stereo depth standard deviation (m) at depth ``z`` (m) for a rig with ``fb`` = f * b (px m)."""
    return depth_sigma(z, fb, disparity_sigma)


def match_depth_errors(gt, dt, cls: str = "Car", min_iou: float = 0.5) -> list[tuple[float, float]]:
    """(ground-truth depth, |depth error|) of every ``cls`` ground truth matched by a detection
    of the class (2D IoU >= ``min_iou``, detections taken by falling score, each used once)."""
    from sc_ros.geometry.iou import iou_2d

    g = [lab for lab in gt if lab.type == cls]
    d = sorted((lab for lab in dt if lab.type == cls), key=lambda lab: -(lab.score or 0.0))
    if not g or not d:
        return []
    ious = iou_2d(np.array([lab.bbox for lab in d]), np.array([lab.bbox for lab in g]))
    taken, out = set(), []
    for i in range(len(d)):
        order = [j for j in np.argsort(-ious[i]) if j not in taken and ious[i, j] >= min_iou]
        if order:
            j = int(order[0])
            taken.add(j)
            out.append((float(g[j].location[2]), abs(float(d[i].location[2]) - float(g[j].location[2]))))
    return out


def depth_table(pairs: list[tuple[float, float]], fb: float, bins=DEPTH_BINS) -> list[dict]:
    """Per depth bin: matched cars, median |dz| (m), median sigma_z (m) and their ratio."""
    z = np.array([p[0] for p in pairs]) if pairs else np.zeros(0)
    e = np.array([p[1] for p in pairs]) if pairs else np.zeros(0)
    rows = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        sel = (z >= lo) & (z < hi)
        n = int(sel.sum())
        med = float(np.median(e[sel])) if n else None
        sig = float(np.median(sigma_z(z[sel], fb))) if n else float(sigma_z((lo + hi) / 2, fb))
        rows.append({"bin_m": [lo, hi], "n": n, "median_abs_dz_m": med, "sigma_z_m": sig,
                     "ratio": (med / sig) if n else None})
    return rows


def rig_folder(name: str) -> str:
    """The work-folder name of rig ``name``: a preset's name; a spec's with ':' -> '_' and '=' dropped
    (``1280x960:fx=900:b=0.25`` -> ``1280x960_fx900_b0.25``)."""
    return name.replace(":", "_").replace("=", "")


def render_rig(folder: Path, rig: str, frames: int, seed: int, workers: int, supersample: int = 3) -> None:
    """Render the rig's frames into ``folder`` unless it already holds exactly these."""
    info = folder / "synth.json"
    if info.is_file():
        old = json.loads(info.read_text())
        if (old.get("seed") == seed and old.get("frames") == frames and (old.get("rig") or {}).get("name") == rig
                and old.get("supersample", 1) == supersample):
            return
    from sc_ros.data import synth_cli

    p = argparse.ArgumentParser()
    synth_cli.add_arguments(p)
    args = p.parse_args(["--out", str(folder), "--frames", str(frames), "--seed", str(seed), "--rig", rig,
                         "--val-fraction", "1.0", "--workers", str(workers), "--supersample", str(supersample),
                         "--force"])
    if synth_cli.run(args) != 0:
        raise RuntimeError(f"rendering rig {rig} failed")


def _ap(result, cls: str, metric: str, overlap_set: str) -> float:
    return float(result.ap[overlap_set][cls][metric]["R40"]["moderate"])


def evaluate_rig(detector, rig_name: str, data: Path, pred: Path, quiet: bool = True) -> dict:
    """Detect over one rig's rendered folder and score it (module docstring)."""
    from tqdm import tqdm

    from sc_ros.data.kitti import KittiObjectDataset
    from sc_ros.data.rigs import parse_rig
    from sc_ros.eval.kitti import evaluate
    from sc_ros.pipeline.detect_cli import write_results

    ds = KittiObjectDataset(data, split=None, classes=None)
    (pred / "right").mkdir(parents=True, exist_ok=True)
    gts, dts, times, pairs = [], [], [], []
    for i in tqdm(range(len(ds)), unit="img", desc=rig_name, disable=quiet or not sys.stderr.isatty()):
        s = ds[i]
        t0 = time.perf_counter()
        objects = detector.detect(s.left, s.right, s.camera)
        times.append(time.perf_counter() - t0)
        labs = write_results(pred, s.image_id, objects)
        gts.append(s.labels)
        dts.append(labs)
        pairs += match_depth_errors(s.labels, labs)
    res = evaluate(gts, dts, ("Car", "Pedestrian", "Cyclist"))
    cam = ds[0].camera
    fb = cam.fx * cam.baseline
    rig = parse_rig(rig_name)
    plan = detector.last_input
    return {
        "rig": rig.to_dict(), "frames": len(ds), "focal_baseline_px_m": fb,
        "network_input": list(plan.size) if plan else None,
        "budget_limited": bool(plan.budget_limited) if plan else False,
        "car_ap2d": _ap(res, "Car", "bbox", "official"), "car_ap3d_07": _ap(res, "Car", "3d", "official"),
        "car_ap3d_05": _ap(res, "Car", "3d", "loose"), "ped_ap3d_05": _ap(res, "Pedestrian", "3d", "official"),
        "cyc_ap3d_05": _ap(res, "Cyclist", "3d", "official"),
        "frames_per_s": 1.0 / float(np.median(times)) if times else 0.0,
        "depth": depth_table(pairs, fb),
    }


def goals(rows: dict[str, dict]) -> dict:
    """The issue's goal ratios against the ``kitti`` rig (None where it was not evaluated)."""
    base = rows.get("kitti")
    out = {}
    for name, r in rows.items():
        depth_ok = all(b["ratio"] is None or b["ratio"] <= 2.0 for b in r["depth"])
        g = {"depth_within_2_sigma": depth_ok}
        if base:
            g["ap2d_ratio"] = r["car_ap2d"] / base["car_ap2d"] if base["car_ap2d"] > 0 else None
            g["ap3d_05_ratio"] = r["car_ap3d_05"] / base["car_ap3d_05"] if base["car_ap3d_05"] > 0 else None
        out[name] = g
    return out


def format_table(rows: dict[str, dict]) -> str:
    wn = max([12] + [len(n) for n in rows])       # a spec is longer than a preset's name
    head = (f"{'rig':<{wn}} {'f*b':>6} {'input':>9} {'Car 2D':>7} {'3D@.7':>6} {'3D@.5':>6} {'Ped.5':>6} "
            f"{'Cyc.5':>6} {'fps':>5}  median |dz| / sigma_z per depth bin (m)")
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        inp = "x".join(str(v) for v in r["network_input"]) if r["network_input"] else "-"
        bins = "  ".join(
            f"{int(b['bin_m'][0])}-{int(b['bin_m'][1])}:" + (f"{b['median_abs_dz_m']:.2f}/{b['sigma_z_m']:.2f}"
                                                           if b["n"] else "-") for b in r["depth"])
        lines.append(f"{name:<{wn}} {r['focal_baseline_px_m']:6.0f} {inp:>9} {r['car_ap2d']:7.2f} "
                     f"{r['car_ap3d_07']:6.2f} {r['car_ap3d_05']:6.2f} {r['ped_ap3d_05']:6.2f} "
                     f"{r['cyc_ap3d_05']:6.2f} {r['frames_per_s']:5.2f}  {bins}")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from sc_ros.data.rigs import parse_rig
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    names = [n.strip() for n in args.rigs.split(",") if n.strip()]
    if not names:
        print("error: --rigs: no rig given", file=sys.stderr)
        return 2
    for n in names:
        try:
            parse_rig(n)
        except ValueError as e:
            print(f"error: --rigs: {e}", file=sys.stderr)
            return 2
    if args.frames < 1:
        print(f"error: --frames must be >= 1, got {args.frames}", file=sys.stderr)
        return 2
    from sc_ros.data.synth_cli import check_supersample

    bad = check_supersample(args.supersample)
    if bad:
        print(f"error: {bad}", file=sys.stderr)
        return 2
    opts = {} if args.max_input_pixels is None else {"max_input_pixels": int(args.max_input_pixels)}
    ckpt = Path(args.checkpoint or default_model_path())
    if not ckpt.is_file():
        print(f"error: checkpoint {ckpt} not found", file=sys.stderr)
        return 2
    out = Path(args.out)
    # Every rig is rendered before the detector exists: the render workers are forked, and a fork
    # taken after the inference engine has started its thread pools can deadlock in the child
    # (seen: the second rig's workers hung forever after the first rig's detection).
    for name in names:
        render_rig(out / rig_folder(name) / "data", name, args.frames, args.seed, args.workers, args.supersample)
    try:
        det = StereoDetector(ckpt, device=args.device, precision=args.precision, **opts)
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rows = {}
    for name in names:
        work = out / rig_folder(name)
        rows[name] = evaluate_rig(det, name, work / "data", work / "pred", quiet=False)
    sys.stdout.write(format_table(rows))
    g = goals(rows)
    for name, v in g.items():
        extra = "".join(f", {k} {v[k]:.2f}" for k in ("ap2d_ratio", "ap3d_05_ratio") if v.get(k) is not None)
        print(f"{name}: depth within 2 sigma_z in every bin: {v['depth_within_2_sigma']}{extra}")
    if args.json:
        doc = {"checkpoint": str(args.checkpoint or default_model_path()), "seed": args.seed, "frames": args.frames,
               "supersample": args.supersample, "rigs": rows, "goals": g}
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w") as fh:
            json.dump(doc, fh, indent=2)
        os.replace(tmp, path)
        print(f"wrote {path}")
    return 0
