"""The pipelined detector against the serial one, and where the GIL is held (area "pipelined").

The shipped model at its default (camera-normalised) input on rendered KITTI-size frames
(1242x375), the node's default backend (``auto``). Two ways to run the same frames:

- serial: ``detect`` frame after frame (the node with ``pipelined: false``, and ``bag process``
  before issue 17);
- pipelined: ``prepare`` / ``infer`` / ``finish`` on three threads (:mod:`sc_ros.pipeline.staged`,
  the node's default), every frame submitted with back-pressure (none dropped).

They alternate A B A B over ``ROUNDS`` rounds (a shared machine drifts; a ratio of runs minutes
apart is not a measurement) and ``pipelined.speedup`` is the median of the per-round ratios.

GIL: a probe thread sleeps 0.5 ms in a loop and records how much later than asked it wakes;
on an idle interpreter that is the scheduler's latency, while another thread holds the GIL it
grows by the time the probe waits for it. The probe runs while each stage alone runs in a loop
(``gil.<stage>.probe_late_ms_p50/p99``), and idle for the baseline: a stage whose figure stays
near the idle one does not hold the GIL while it works (the network's kernels release it),
one that grows holds it (Python and small numpy calls in the geometry).
"""

from __future__ import annotations

import statistics
import threading
import time

import numpy as np

from bench.common import record, write_results
from sc_ros.data.synth import SynthStereoSource
from sc_ros.pipeline.detector import StereoDetector, default_model_path
from sc_ros.pipeline.staged import StagedRunner

FRAMES = 6
ROUNDS = 3
PROBE_SLEEP_S = 0.0005


def _serial(det: StereoDetector, frames) -> float:
    t = time.perf_counter()
    for s in frames:
        det.detect(s.left, s.right, s.camera)
    return len(frames) / (time.perf_counter() - t)


def _pipelined(det: StereoDetector, frames) -> float:
    done = []
    r = StagedRunner([lambda s: det.prepare([s.left], [s.right], [s.camera]), det.infer,
                      lambda w: done.append(det.finish(w))], ["prepare", "network", "finish"])
    r.start()
    t = time.perf_counter()
    for s in frames:
        r.submit(s, block=True)
    r.drain()
    dt = time.perf_counter() - t
    r.stop()
    assert len(done) == len(frames)
    return len(frames) / dt


class _Probe:
    """Wake-up lateness of a thread that sleeps PROBE_SLEEP_S in a loop (ms)."""

    def __init__(self) -> None:
        self.late: list[float] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            t = time.perf_counter()
            time.sleep(PROBE_SLEEP_S)
            self.late.append((time.perf_counter() - t - PROBE_SLEEP_S) * 1e3)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join()


def _probe_during(fn, seconds: float) -> list[float]:
    with _Probe() as p:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            fn()
    return p.late


def main() -> None:
    det = StereoDetector(default_model_path())
    src = SynthStereoSource(seed=123, n_frames=FRAMES)
    frames = [src[i] for i in range(FRAMES)]
    det.detect(frames[0].left, frames[0].right, frames[0].camera)  # warm-up (engine conversion)
    serial, piped = [], []
    for _ in range(ROUNDS):
        serial.append(_serial(det, frames))
        piped.append(_pipelined(det, frames))
    ratios = [p / s for p, s in zip(piped, serial)]
    detail = dict(frames=FRAMES, rounds=ROUNDS, backend=det.predictor.name, serial_fps=serial, pipelined_fps=piped)
    recs = [
        record("pipelined.serial_frames_per_s", statistics.median(serial), "frames/s", None, "higher", **detail),
        record("pipelined.frames_per_s", statistics.median(piped), "frames/s", 20, "higher", **detail),
        record("pipelined.speedup", statistics.median(ratios), "ratio", None, "higher",
               "pipelined.serial_frames_per_s", per_round=ratios),
    ]
    s = frames[1]
    tensors = det.prepare([s.left], [s.right], [s.camera]).tensors  # the network alone, not its input's preparation
    work = det.infer(det.prepare([s.left], [s.right], [s.camera]))
    stage_fns = {
        "idle": lambda: time.sleep(0.05),
        "prepare": lambda: det.prepare([s.left], [s.right], [s.camera]),
        "network": lambda: det.predictor.forward(*tensors),
        "finish": lambda: det.finish(work),
    }
    for name, fn in stage_fns.items():
        late = np.asarray(_probe_during(fn, 3.0))
        recs.append(record(f"gil.{name}.probe_late_ms_p50", float(np.percentile(late, 50)), "ms", None, "lower",
                           "gil.idle.probe_late_ms_p50", samples=len(late)))
        recs.append(record(f"gil.{name}.probe_late_ms_p99", float(np.percentile(late, 99)), "ms", None, "lower",
                           "gil.idle.probe_late_ms_p99", samples=len(late)))
    write_results("pipelined", recs)


if __name__ == "__main__":
    main()
