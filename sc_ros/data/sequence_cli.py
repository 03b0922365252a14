"""``sc-ros synth --sequence N``: write N synthetic drives in the KITTI tracking layout.

``--frames`` is the number of frames per sequence, ``--fps`` their rate; the layout is described
in ``sc_ros/data/sequence.py``. ``DIR/synth.json`` records the settings and label statistics.
The same ``--seed`` gives bit-identical files, whatever ``--workers``.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import tempfile
from pathlib import Path

_WORKER: dict = {}


def _init(seed, cfg, out, compression) -> None:
    import cv2

    cv2.setNumThreads(1)
    _WORKER.update(seed=seed, cfg=cfg, out=out, compression=compression)


def _make(k: int):
    from sc_ros.data.sequence import simulate, write_sequence

    w = _WORKER
    drive = simulate(w["seed"], k, w["cfg"])
    labels = write_sequence(w["out"], drive, w["compression"])
    return k, labels, float(drive.ego_b[-1] - drive.ego_b[0])


def run_sequences(args, synth_config) -> int:
    """Write ``args.sequence`` sequences of ``args.frames`` frames (arguments of ``sc-ros synth``)."""
    from tqdm import tqdm

    from sc_ros.data.preview import label_stats
    from sc_ros.data.sequence import SequenceConfig

    if args.fps <= 0:
        print(f"sc-ros synth: error: --fps must be > 0, got {args.fps}", file=sys.stderr)
        return 2
    out = Path(args.out)
    lab02 = out / "training" / "label_02"
    if lab02.is_dir() and any(lab02.iterdir()) and not args.force:
        print(f"sc-ros synth: error: {args.out}: already holds sequences (use --force to write into it)",
              file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    cfg = SequenceConfig(frames=args.frames, fps=args.fps, synth=synth_config)
    n = args.sequence
    labels: list = [None] * n
    travel = [0.0] * n
    bar = tqdm(total=n, unit="seq", desc="synth", disable=not sys.stderr.isatty())
    init = (args.seed, cfg, str(out), args.png_compression)
    if args.workers == 1:
        _init(*init)
        results = map(_make, range(n))
    else:
        pool = mp.get_context("fork").Pool(min(args.workers, n), initializer=_init, initargs=init)
        results = pool.imap_unordered(_make, range(n))
    for k, labs, dist in results:
        labels[k], travel[k] = labs, dist
        bar.update()
    if args.workers != 1:
        pool.close()
        pool.join()
    bar.close()
    # The KITTI tracking devkit's sequence map ("seq empty first last+1"), as TrackEval reads it.
    seqmap = "".join(f"{k:04d} empty 000000 {args.frames:06d}\n" for k in range(n))
    (out / "training" / "evaluate_tracking.seqmap.training").write_text(seqmap)
    stats = label_stats([lab for seq in labels for lab in seq])
    info = {"generator": "sc_ros.data.sequence", "seed": args.seed, "sequences": n, "frames": args.frames,
            "fps": args.fps, "width": synth_config.width, "height": synth_config.height,
            "ego_travel_m": [round(t, 3) for t in travel], "labels": stats}
    fd, tmp = tempfile.mkstemp(prefix=".synth.", suffix=".tmp", dir=out)
    with os.fdopen(fd, "w") as fh:
        json.dump(info, fh, indent=2)
        fh.write("\n")
    os.replace(tmp, out / "synth.json")
    cls = stats["classes"]
    summary = ", ".join(f"{t} {c['per_image']:.2f}/frame" for t, c in cls.items())
    print(f"wrote {n} sequences x {args.frames} frames to {out}: {summary}")
    return 0
