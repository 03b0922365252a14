"""``sc-ros synth``: write a synthetic stereo dataset in the KITTI object layout.

Output (``--out DIR``)::

    DIR/training/image_2/000000.png ...   left images (PNG, lossless)
    DIR/training/image_3/000000.png ...   right images
    DIR/training/label_2/000000.txt ...   KITTI labels
    DIR/training/calib/000000.txt ...     KITTI calib (P0..P3, R0_rect, Tr_velo_to_cam, Tr_imu_to_velo)
    DIR/ImageSets/train.txt, val.txt, trainval.txt
    DIR/synth.json                        generator settings and label statistics

The same ``--seed`` gives bit-identical files, whatever ``--workers``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

SPLIT_STREAM = 0x5B11  # SeedSequence entropy word of the train/val split draw


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output directory (the KITTI object layout is written under it)")
    p.add_argument("--frames", type=int, default=100, help="number of stereo frames (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="dataset seed: frame i of seed S is always the same")
    p.add_argument("--val-fraction", type=float, default=0.2,
                   help="share of frames listed in ImageSets/val.txt (default: 0.2)")
    p.add_argument("--width", type=int, default=None, help="image width in pixels (default: 1242, KITTI)")
    p.add_argument("--height", type=int, default=None, help="image height in pixels (default: 375, KITTI)")
    p.add_argument("--rig", default=None, metavar="NAME",
                   help="camera rig: a preset (kitti, hd720_b012, fhd_b030, vga_b006), 'random' (a rig per "
                        "frame: size, focal length, baseline, principal point, camera height, pitch; "
                        "sc_ros.data.rigs), 'mixed' (half the frames kitti, half random) or your own rig "
                        "as WxH:fx=F:b=B[:cx=X][:cy=Y][:height=M][:pitch=DEG][:mono] (px, m, deg); sets the image "
                        "size, so not with --width/--height")
    p.add_argument("--supersample", type=int, default=3, metavar="K",
                   help="samples per pixel side: K x K samples averaged per pixel (area integration, as a camera "
                        "does: sub-pixel edges; about K^2 the raster time); 1 = the polygon at each pixel "
                        "centre, the generator until 2026-12-23 (default: 3)")
    p.add_argument("--preview", metavar="PNG", help="also write a PNG grid of frames with their labels drawn")
    p.add_argument("--preview-frames", type=int, default=6, help="frames in the preview grid (default: 6)")
    p.add_argument("--calib-jitter", type=float, default=0.0,
                   help="relative std of focal length, baseline and principal point, drawn once per dataset "
                        "(default: 0, KITTI's values)")
    p.add_argument("--calib-per-frame", action="store_true", help="draw the calibration jitter per frame instead")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default: 1)")
    p.add_argument("--png-compression", type=int, default=1, choices=range(10), metavar="0-9",
                   help="PNG compression level (default: 1)")
    p.add_argument("--force", action="store_true", help="write into a directory that already holds a dataset")
    p.add_argument("--scene", action="append", default=[], metavar="KEY=VALUE",
                   help="scene sampling knob of sc_ros.data.scene.SceneConfig, e.g. pedestrian_rate=3 "
                        "(repeatable; the training recipes' frames, models/README.md)")
    p.add_argument("--sequence", type=int, default=0, metavar="N",
                   help="write N temporally coherent drives of --frames frames each in the KITTI tracking layout "
                        "(sc_ros/data/sequence.py) instead of independent frames")
    p.add_argument("--fps", type=float, default=10.0, help="frame rate of --sequence drives (default: 10)")


def scene_config(items: list[str]):
    """``SceneConfig`` from ``KEY=VALUE`` strings (numbers); ValueError naming the bad item."""
    from dataclasses import fields

    from sc_ros.data.scene import SceneConfig

    known = {f.name for f in fields(SceneConfig)}
    values = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or key not in known:
            raise ValueError(f"--scene {item!r}: expected KEY=VALUE with KEY one of {', '.join(sorted(known))}")
        try:
            values[key] = float(text)
        except ValueError:
            raise ValueError(f"--scene {item!r}: {text!r} is not a number") from None
        if values[key] < 0:
            raise ValueError(f"--scene {item!r}: must be >= 0")
    return SceneConfig(**values)


def _config(args):
    from sc_ros.data.synth import SynthConfig

    return SynthConfig(width=args.width or 1242, height=args.height or 375, calib_jitter=args.calib_jitter,
                       calib_per_frame=args.calib_per_frame, rig=args.rig, scene=scene_config(args.scene),
                       supersample=args.supersample)


_WORKER: dict = {}


def _init_worker(seed, cfg, out, compression) -> None:
    import cv2

    cv2.setNumThreads(1)  # one core per worker; also avoids OpenCV thread pools across fork
    _WORKER.update(seed=seed, cfg=cfg, out=out, compression=compression)


def _make(i: int):
    from sc_ros.data.kitti import write_sample
    from sc_ros.data.synth import generate_frame

    w = _WORKER
    s = generate_frame(w["seed"], i, w["cfg"]).sample
    write_sample(w["out"], s, png_compression=w["compression"])
    return i, s.labels


def _rig_info(name: str | None) -> dict | None:
    """synth.json's record of the rig: the preset's values, or the random rig's ranges."""
    if name is None:
        return None
    from sc_ros.data import rigs

    if name not in ("random", "mixed"):
        return rigs.parse_rig(name).to_dict()
    share = {"kitti_share": rigs.MIXED_KITTI_SHARE} if name == "mixed" else {}
    return {"name": name, **share, "sizes": [list(s) for s in rigs.RANDOM_SIZES], "fx_px": list(rigs.FX_RANGE),
            "hfov_deg": list(rigs.HFOV_RANGE_DEG), "baseline_m": list(rigs.BASELINE_RANGE),
            "camera_height_m": list(rigs.HEIGHT_RANGE), "pitch_sd_deg": rigs.PITCH_SD_DEG,
            "pitch_max_deg": rigs.PITCH_MAX_DEG, "principal_point_sd": rigs.PP_SD, "principal_point_max": rigs.PP_MAX}


def split_ids(n: int, val_fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """(train ids, val ids): ``round(n * val_fraction)`` frames drawn for val from the seed."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, SPLIT_STREAM]))
    n_val = int(round(n * val_fraction))
    val = set(rng.permutation(n)[:n_val].tolist())
    ids = [f"{i:06d}" for i in range(n)]
    return [x for i, x in enumerate(ids) if i not in val], [x for i, x in enumerate(ids) if i in val]


MAX_SUPERSAMPLE = 4     # 16 x 16 the raster work of one sample per pixel


def check_supersample(k: int) -> str | None:
    """The error message for a ``--supersample`` outside 1..MAX_SUPERSAMPLE, else None."""
    if not 1 <= k <= MAX_SUPERSAMPLE:
        return f"--supersample must be in 1..{MAX_SUPERSAMPLE}, got {k}"
    return None


def _validate(args) -> str | None:
    if args.frames < 1:
        return f"--frames must be >= 1, got {args.frames}"
    if not 0.0 <= args.val_fraction <= 1.0:
        return f"--val-fraction must be in [0, 1], got {args.val_fraction}"
    if args.rig is not None:
        from sc_ros.data.rigs import check_rig_name

        try:
            check_rig_name(args.rig)
        except ValueError as e:
            return f"--rig: {e}"
        if args.width is not None or args.height is not None:
            return "--rig sets the image size: leave out --width/--height"
        if args.calib_jitter:
            return "--rig sets the calibration: leave out --calib-jitter"
    w, h = args.width or 1242, args.height or 375
    if w < 64 or h < 32:
        return f"--width/--height too small ({w}x{h}, need at least 64x32)"
    if args.workers < 1:
        return f"--workers must be >= 1, got {args.workers}"
    bad = check_supersample(args.supersample)
    if bad:
        return bad
    if not 0.0 <= args.calib_jitter < 0.2:
        return f"--calib-jitter must be in [0, 0.2), got {args.calib_jitter}"
    if args.sequence < 0:
        return f"--sequence must be >= 0, got {args.sequence}"
    if args.preview_frames < 1:
        return f"--preview-frames must be >= 1, got {args.preview_frames}"
    try:
        scene_config(args.scene)
    except ValueError as e:
        return str(e)
    if args.scene and args.sequence:
        return "--scene sets the knobs of independent frames; --sequence drives have their own (data/sequence.py)"
    img2 = Path(args.out) / "training" / "image_2"
    if img2.is_dir() and any(img2.iterdir()) and not args.force:
        return f"{args.out}: already holds a dataset (use --force to write into it)"
    return None


def run(args) -> int:
    from tqdm import tqdm

    from sc_ros.data.kitti import write_image, write_split
    from sc_ros.data.preview import label_stats, preview_grid
    from sc_ros.data.synth import generate_frame

    err = _validate(args)
    if err:
        print(f"sc-ros synth: error: {err}", file=sys.stderr)
        return 2
    if args.sequence:
        from sc_ros.data.sequence_cli import run_sequences

        return run_sequences(args, _config(args))
    out = Path(args.out)
    (out / "ImageSets").mkdir(parents=True, exist_ok=True)
    cfg = _config(args)
    labels: list = [None] * args.frames
    bar = tqdm(total=args.frames, unit="frame", desc="synth", disable=not sys.stderr.isatty())
    init = (args.seed, cfg, str(out), args.png_compression)
    if args.workers == 1:
        _init_worker(*init)
        for i in range(args.frames):
            labels[i] = _make(i)[1]
            bar.update()
    else:
        with mp.get_context("fork").Pool(args.workers, initializer=_init_worker, initargs=init) as pool:
            for i, labs in pool.imap_unordered(_make, range(args.frames), chunksize=4):
                labels[i] = labs
                bar.update()
    bar.close()
    train, val = split_ids(args.frames, args.val_fraction, args.seed)
    write_split(out / "ImageSets" / "train.txt", train)
    write_split(out / "ImageSets" / "val.txt", val)
    write_split(out / "ImageSets" / "trainval.txt", [f"{i:06d}" for i in range(args.frames)])
    stats = label_stats(labels)
    rig = _rig_info(args.rig)
    # the image size of every frame (None for random rigs: each frame has its own)
    size = (rig["width"], rig["height"]) if rig and "width" in rig else (None, None) if rig else (cfg.width, cfg.height)
    info = {"generator": "sc_ros.data.synth", "seed": args.seed, "frames": args.frames, "width": size[0],
            "height": size[1], "rig": rig, "val_fraction": args.val_fraction,
            "calib_jitter": args.calib_jitter,
            "calib_per_frame": bool(args.calib_per_frame), "scene": dataclasses.asdict(cfg.scene),
            "supersample": cfg.supersample,
            "train": len(train), "val": len(val), "labels": stats}
    fd, tmp = tempfile.mkstemp(prefix=".synth.", suffix=".tmp", dir=out)
    with os.fdopen(fd, "w") as fh:
        json.dump(info, fh, indent=2)
        fh.write("\n")
    os.replace(tmp, out / "synth.json")
    if args.preview:
        k = min(args.preview_frames, args.frames)
        grid = preview_grid([generate_frame(args.seed, i, cfg).sample for i in range(k)])
        write_image(args.preview, grid)
    cls = stats["classes"]
    summary = ", ".join(f"{t} {c['per_image']:.2f}/image" for t, c in cls.items())
    print(f"wrote {args.frames} frames to {out} (train {len(train)}, val {len(val)}): {summary}")
    return 0
