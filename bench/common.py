"""Benchmark record helpers: every bench script writes ``bench/results/<area>.json``.

A record is ``{"name", "value", "unit", "goal", "better", "baseline", "detail"}``; values
are medians over repeats, and a named baseline is measured in the same run.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def record(name: str, value: float, unit: str, goal: float | None = None, better: str = "lower",
           baseline: str | None = None, **detail) -> dict:
    assert better in ("lower", "higher")
    return {"name": name, "value": float(value), "unit": unit, "goal": goal, "better": better,
            "baseline": baseline, "detail": detail}


def median_time(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def write_results(area: str, records: list[dict]) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / f"{area}.json"
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(records, indent=2) + "\n")
    os.replace(tmp, out)
    for r in records:
        goal = "" if r["goal"] is None else f" (goal {'<=' if r['better'] == 'lower' else '>='} {r['goal']})"
        print(f"{r['name']}: {r['value']:.4g} {r['unit']}{goal}")
    return out


def bench_checkpoint(tmp_dir: str | os.PathLike, width: int = 1280, height: int = 384) -> tuple[Path, bool]:
    """The shipped model if present (True), else a random-initialised one at ``width`` x ``height``
    (False; timings then use a score threshold of 0 and top-K objects, see each record's detail)."""
    from sc_ros.pipeline.resources import ModelNotFoundError, default_model_path

    try:
        return default_model_path(), True
    except ModelNotFoundError:
        pass
    import torch

    from sc_ros.model.checkpoint import save_checkpoint
    from sc_ros.model.config import ModelConfig
    from sc_ros.model.network import StereoCenterNet

    torch.manual_seed(0)
    cfg = ModelConfig(class_names=("Car", "Pedestrian", "Cyclist"), input_width=width, input_height=height)
    return save_checkpoint(Path(tmp_dir) / "bench_random.pt", StereoCenterNet(cfg), cfg), False
