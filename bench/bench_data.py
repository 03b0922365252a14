"""Benchmark of the data layer: synthetic stereo frames per second on one core at 1242x375.

Records (medians over frames; one core: OpenCV limited to one thread):
- ``data.synth_frames_per_s``: in-memory generation (scene, both views, labels, sensor
  effects), what on-the-fly training pays per frame; goal >= 20.
- ``data.synth_write_frames_per_s``: generation plus writing the KITTI files (2 PNGs, label,
  calib), the rate of ``sc-ros synth`` per worker process.
- ``data.kitti_read_frames_per_s``: reading a written sample back (2 PNGs, label, calib).
- ``data.synth_frames_per_s_supersample1``: in-memory generation with one sample per pixel (the
  generator before its 3 x 3 area integration of 2026-12-23, render.py "Pixels"), interleaved
  with the default frame by frame: the cost of the integration as a same-run ratio.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time

import cv2

from bench.common import record, write_results
from sc_ros.data.kitti import KittiObjectDataset, write_sample
from sc_ros.data.synth import SynthConfig, SynthStereoSource


def main(n_frames: int = 40) -> list[dict]:
    cv2.setNumThreads(1)
    src = SynthStereoSource(seed=0, n_frames=n_frames + 1, width=1242, height=375)
    src[n_frames]  # builds the dataset-wide texture / model bank (once per dataset)
    one = SynthStereoSource(seed=0, n_frames=n_frames + 1, width=1242, height=375,
                            config=SynthConfig(supersample=1))
    one[n_frames]
    gen = []
    gen1 = []
    cpu = []
    objs = []
    for i in range(n_frames):
        t0, c0 = time.perf_counter(), time.process_time()
        s = src[i]
        gen.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        objs.append(sum(lab.type != "DontCare" for lab in s.labels))
        t0 = time.perf_counter()
        one[i]
        gen1.append(time.perf_counter() - t0)
    with tempfile.TemporaryDirectory() as tmp:
        wr = []
        for i in range(n_frames // 2):
            t0 = time.perf_counter()
            write_sample(tmp, src[i])
            wr.append(time.perf_counter() - t0)
        ds = KittiObjectDataset(tmp, split=None, classes=None)
        rd = []
        for i in range(len(ds)):
            t0 = time.perf_counter()
            ds[i]
            rd.append(time.perf_counter() - t0)
    med = statistics.median(gen)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    recs = [
        record("data.synth_frames_per_s", 1.0 / med, "frames/s", goal=20.0, better="higher",
               median_ms=med * 1e3, p90_ms=sorted(gen)[int(0.9 * len(gen))] * 1e3, frames=n_frames,
               cpu_median_ms=statistics.median(cpu) * 1e3,
               width=1242, height=375, labelled_objects_per_frame=statistics.mean(objs), load_avg_1min=load),
        record("data.synth_frames_per_s_cpu", 1.0 / statistics.median(cpu), "frames/s", better="higher",
               baseline="data.synth_frames_per_s", cpu_median_ms=statistics.median(cpu) * 1e3,
               note="1 / median process CPU time per frame: the one-core rate without other load"),
        record("data.synth_frames_per_s_supersample1", 1.0 / statistics.median(gen1), "frames/s", better="higher",
               median_ms=statistics.median(gen1) * 1e3, ratio_default_to_this=statistics.median(gen1) / med,
               note="one sample per pixel (hard edges), interleaved with the default's frames"),
        record("data.synth_write_frames_per_s", 1.0 / statistics.median(wr), "frames/s", better="higher",
               median_ms=statistics.median(wr) * 1e3, png_compression=1),
        record("data.kitti_read_frames_per_s", 1.0 / statistics.median(rd), "frames/s", better="higher",
               median_ms=statistics.median(rd) * 1e3),
    ]
    write_results("data", recs)
    return recs


if __name__ == "__main__":
    main()
