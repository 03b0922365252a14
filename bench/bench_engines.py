"""Inference backends side by side (area "engine"; also ``pipeline.<backend>.*`` records).

Every figure is a median over repeats that run interleaved (A B A B ... in one loop), so a
shared, noisy machine slows every contestant alike. 2 threads. Records, for every backend
installed here (``torch``, ``openvino``, ``onnxruntime``), precision ``auto`` (this machine's:
fp32 where the CPU has no bf16 units, detail ``precision``), and ``openvino_int8`` (OpenVINO at
the opt-in precision int8; no matmul fraction, no DLA-34):

- ``engine.<backend>.r18_ms_640x192``, ``engine.<backend>.r18_ms_1280x384``: the ResNet-18
  network (random weights, stereo pair, B = 1) through ``Predictor.forward``;
- ``engine.<backend>.r18_fraction_of_matmul_ceiling``: the network's conv FLOP rate at 1280x384
  over a 4096x4096 torch matmul's in the same precision, the matmul timed interleaved with the
  network (matmul, network, matmul, network, ...);
- ``engine.<backend>.dla34_ms_1280x384``: DLA-34 + the project's modulated deformable
  convolution (random weights, B = 1), one warm-up and ``DLA_REPEATS`` interleaved repeats
  (torch's eager DCN takes minutes a pair on 2 AVX2 cores; ``SC_BENCH_QUICK=1`` skips it);
- ``pipeline.<backend>.frames_per_s``: the shipped model end to end (``StereoDetector.detect``,
  default settings, its default 640x192 input) on KITTI-size synthetic frames (1242x375);
  ``pipeline.<backend>.network_ms`` its network stage;
- ``engine.<backend>.first_detection_s_cold`` / ``..._cached``: construct the detector for the
  shipped model and run the first frame, with an empty conversion cache and again with the
  cache filled (the node's time to first detection, less ROS start-up).

Run: ``.venv/bin/python -m bench.run engines`` (about 5-10 minutes on 2 busy cores).
"""

from __future__ import annotations

import contextlib
import os
import statistics
import tempfile
import time

import torch

from bench.bench_network import count_macs
from bench.common import bench_checkpoint, record, write_results
from sc_ros.model.config import ModelConfig
from sc_ros.model.engines import engine_installed
from sc_ros.model.infer import Predictor
from sc_ros.model.network import StereoCenterNet

THREADS = 2
SIZES = ((640, 192), (1280, 384))


@contextlib.contextmanager
def engine_cache(path: str):
    """``SC_ROS_ENGINE_CACHE`` set to ``path`` inside the block, restored after."""
    old = os.environ.get("SC_ROS_ENGINE_CACHE")
    os.environ["SC_ROS_ENGINE_CACHE"] = path
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("SC_ROS_ENGINE_CACHE", None)
        else:
            os.environ["SC_ROS_ENGINE_CACHE"] = old


def backends() -> list[str]:
    """Contestants: every installed backend at precision auto, and ``openvino_int8`` (OpenVINO at
    precision int8, opt-in) where OpenVINO and NNCF are installed."""
    names = ["torch", *[b for b in ("openvino", "onnxruntime") if engine_installed(b)]]
    if "openvino" in names and engine_installed("nncf"):
        names.append("openvino_int8")
    return names


def _spec(name: str) -> tuple[str, str]:
    """(backend, precision) of a contestant name."""
    return ("openvino", "int8") if name == "openvino_int8" else (name, "auto")


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def interleaved(fns: dict[str, object], repeats: int, warmup: int = 1) -> dict[str, float]:
    """Median seconds of each callable, timed in turn within every round."""
    for _ in range(warmup):
        for f in fns.values():
            f()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            times[k].append(_timed(f))
    return {k: statistics.median(v) for k, v in times.items()}


def network_records(names: list[str], quick: bool) -> list[dict]:
    torch.manual_seed(0)
    cfg = ModelConfig(backbone="resnet18")
    model = StereoCenterNet(cfg).eval()
    preds = {b: Predictor(model, cfg, backend=be, precision=pr, log=lambda m: print(m))
             for b in names for be, pr in [_spec(b)]}
    recs = []
    n = 4096
    for w, h in SIZES:
        left, right = torch.rand(1, 3, h, w) * 255, torch.rand(1, 3, h, w) * 255
        fns = {b: (lambda p=p, x=left, y=right: p.forward(x, y)) for b, p in preds.items()}
        mm = {}
        if w == 1280:  # one matmul per precision in use, interleaved with the networks
            for b, p in preds.items():
                if p.engine_precision == "int8":
                    continue  # no int8 matmul to compare with
                bf16 = (p.plan.dtype == torch.bfloat16) if b == "torch" else p.engine_precision == "bf16"
                dt = torch.bfloat16 if bf16 else torch.float32
                key = f"matmul_{dt}"
                if key not in fns:
                    a, c = torch.randn(n, n).to(dt), torch.randn(n, n).to(dt)
                    fns[key] = lambda a=a, c=c: torch.mm(a, c)
                mm[b] = key
        med = interleaved(fns, repeats=2 if quick else 5)
        for b, p in preds.items():
            ms = med[b] * 1e3
            recs.append(record(f"engine.{b}.r18_ms_{w}x{h}", ms, "ms", precision=p.name, threads=THREADS,
                               baseline="engine.torch." + f"r18_ms_{w}x{h}" if b != "torch" else None,
                               speedup_vs_torch=med["torch"] / med[b]))
            if b in mm:
                macs = count_macs(model, left, right)
                achieved = 2 * macs / med[b] / 1e9
                ceiling = 2 * n ** 3 / med[mm[b]] / 1e9
                recs.append(record(f"engine.{b}.r18_fraction_of_matmul_ceiling", achieved / ceiling, "fraction",
                                   goal=0.8, better="higher", baseline=f"torch.mm {n}x{n} {mm[b][7:]}, interleaved",
                                   gmac=macs / 1e9, achieved_gflops=achieved, ceiling_gflops=ceiling,
                                   precision=p.name, input="1280x384"))
    return recs


DLA_REPEATS = 2


def dla34_records(names: list[str]) -> list[dict]:
    torch.manual_seed(0)
    w, h = 1280, 384
    cfg = ModelConfig(backbone="dla34", input_width=w, input_height=h)
    model = StereoCenterNet(cfg).eval()
    preds = {b: Predictor(model, cfg, precision="auto", backend=b, log=lambda m: print(m)) for b in names}
    left, right = torch.rand(1, 3, h, w) * 255, torch.rand(1, 3, h, w) * 255
    med = interleaved({b: (lambda p=p: p.forward(left, right)) for b, p in preds.items()}, repeats=DLA_REPEATS)
    return [record(f"engine.{b}.dla34_ms_{w}x{h}", med[b] * 1e3, "ms", goal=1000, precision=p.name,
                   threads=THREADS, repeats=DLA_REPEATS, speedup_vs_torch=med["torch"] / med[b],
                   baseline=f"engine.torch.dla34_ms_{w}x{h}" if b != "torch" else None)
            for b, p in preds.items()]


def pipeline_records(names: list[str], quick: bool) -> list[dict]:
    from sc_ros.data.synth import SynthStereoSource
    from sc_ros.pipeline.detector import StereoDetector

    recs = []
    frames_n = 3 if quick else 8
    with tempfile.TemporaryDirectory() as tmp:
        ckpt, trained = bench_checkpoint(tmp, 640, 192)
        opts = {} if trained else {"score_threshold": 0.0, "max_detections": 20}
        src = SynthStereoSource(seed=123, n_frames=frames_n)
        frames = [src[i] for i in range(frames_n)]
        first: dict[str, dict[str, float]] = {}
        with engine_cache(os.path.join(tmp, "engine_cache")):  # starts empty: cold, then cached
            for b in names:
                for kind in ("cold", "cached"):
                    t0 = time.perf_counter()
                    be, pr = _spec(b)
                    det = StereoDetector(ckpt, backend=be, precision=pr, log=lambda m: None, **opts)
                    det.detect(frames[0].left, frames[0].right, frames[0].camera)
                    first.setdefault(b, {})[kind] = time.perf_counter() - t0
            dets = {b: StereoDetector(ckpt, backend=be, precision=pr, log=lambda m: None, **opts)
                    for b in names for be, pr in [_spec(b)]}
        rows: dict[str, list[dict]] = {b: [] for b in names}
        wall: dict[str, list[float]] = {b: [] for b in names}
        for d in dets.values():  # warm-up
            d.detect(frames[0].left, frames[0].right, frames[0].camera)
        for f in frames:  # interleaved: every backend on frame i before frame i + 1
            for b, d in dets.items():
                wall[b].append(_timed(lambda d=d, f=f: d.detect(f.left, f.right, f.camera)))
                rows[b].append(dict(d.last_timing))
        for b, d in dets.items():
            med = statistics.median(wall[b])
            detail = dict(precision=d.predictor.name, trained_model=trained, frames=frames_n, images="1242x375",
                          input=f"{d.cfg.input_width}x{d.cfg.input_height}", threads=THREADS,
                          objects_per_frame=statistics.median(r["objects"] for r in rows[b]),
                          stages_ms={k: statistics.median(r[k] for r in rows[b]) for k in rows[b][0] if k != "objects"})
            recs.append(record(f"pipeline.{b}.frames_per_s", 1.0 / med, "frames/s", goal=20, better="higher",
                               baseline="pipeline.torch.frames_per_s" if b != "torch" else None, **detail))
            recs.append(record(f"pipeline.{b}.network_ms", detail["stages_ms"]["network"], "ms",
                               precision=d.predictor.name))
            for kind in ("cold", "cached"):
                recs.append(record(f"engine.{b}.first_detection_s_{kind}", first[b][kind], "s",
                                   goal=5.0 if kind == "cached" else None, precision=d.predictor.name,
                                   note="construct StereoDetector for the shipped model + first frame"))
    return recs


def main() -> None:
    torch.set_num_threads(THREADS)
    quick = os.environ.get("SC_BENCH_QUICK") == "1"
    names = backends()
    with tempfile.TemporaryDirectory() as cache, engine_cache(cache):  # random-weight conversions: not in ~/.cache
        recs = network_records(names, quick)
        if not quick:
            recs += dla34_records([b for b in names if b != "openvino_int8"])
    recs += pipeline_records(names, quick)
    write_results("engine", recs)


if __name__ == "__main__":
    main()
