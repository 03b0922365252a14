"""Per-stage pipeline timing at 1280x384 on CPU (area "pipeline").

Synthetic KITTI-size frames (1242x375, padded to the 1280x384 network input), 2 threads,
the automatically selected precision. With the shipped model the detections are real; the
model's own input size is overridden to 1280x384 (the network is fully convolutional).
Records the median of every stage over the frames, objects per frame, and
``pipeline.postprocess_fraction`` = (everything after the network) / network time, and
``pipeline.geometry_fraction``, the same without the dimension refiner (a second, small
network; its own stage ``dims_refiner``).

The same frames run a second time with 20 objects per frame (score threshold 0, top 20: the
scenes hold about 6 cars, the rest are low-score detections that go through the solve,
screening and alignment like any other): ``pipeline20.*``, the load the goal is stated at.
"""

from __future__ import annotations

import statistics
import tempfile

import torch

from bench.common import bench_checkpoint, record, write_results
from sc_ros.data.synth import SynthStereoSource
from sc_ros.pipeline.detector import StereoDetector

FRAMES = 8
STAGES = ("preprocess", "network", "decode", "dims_refiner", "keypoints_solve", "screening", "alignment",
          "postprocess", "total")


def main() -> None:
    torch.set_num_threads(2)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt, trained = bench_checkpoint(tmp)
        opts = {} if trained else {"score_threshold": 0.0, "max_detections": 20}
        det = StereoDetector(ckpt, input_size=(1280, 384), **opts)
        src = SynthStereoSource(seed=123, n_frames=FRAMES)
        frames = [src[i] for i in range(FRAMES)]
        det.detect(frames[0].left, frames[0].right, frames[0].camera)  # warm-up
        recs = _stage_records("pipeline", det, frames, trained)
        det.set_options(score_threshold=0.0, max_detections=20)
        recs += _stage_records("pipeline20", det, frames, trained)
    write_results("pipeline", recs)


def _stage_records(prefix: str, det: StereoDetector, frames, trained: bool) -> list[dict]:
    rows = []
    for s in frames:
        det.detect(s.left, s.right, s.camera)
        rows.append(dict(det.last_timing))
    med = {k: statistics.median(r[k] for r in rows) for k in STAGES}
    objs = statistics.median(r["objects"] for r in rows)
    detail = dict(objects_per_frame=objs, trained_model=trained, frames=FRAMES, precision=det.predictor.name)
    recs = [record(f"{prefix}.{k}_ms_1280x384", med[k], "ms", None, "lower", None, **detail) for k in STAGES]
    recs.append(record(f"{prefix}.postprocess_fraction", (med["total"] - med["network"] - med["preprocess"])
                       / med["network"], "fraction", 0.10, "lower", f"{prefix}.network_ms_1280x384", **detail))
    geometry = ("decode", "keypoints_solve", "screening", "alignment")
    recs.append(record(f"{prefix}.geometry_fraction", sum(med[k] for k in geometry) / med["network"], "fraction",
                       0.10, "lower", f"{prefix}.network_ms_1280x384", **detail))
    return recs


if __name__ == "__main__":
    main()
