"""Per-stage pipeline timing at 1280x384 on CPU (area "pipeline").

Synthetic KITTI-size frames (1242x375, padded to the 1280x384 network input), 2 threads,
the automatically selected precision. With the shipped model the detections are real; the
model's own input size is overridden to 1280x384 (the network is fully convolutional).
Records the median of every stage over the frames, objects per frame, and
``pipeline.postprocess_fraction`` = (everything after the network) / network time.
"""

from __future__ import annotations

import statistics
import tempfile

import torch

from bench.common import bench_checkpoint, record, write_results
from sc_ros.data.synth import SynthStereoSource
from sc_ros.pipeline import StereoDetector

FRAMES = 8
STAGES = ("preprocess", "network", "decode", "keypoints_solve", "screening", "alignment", "postprocess", "total")


def main() -> None:
    torch.set_num_threads(2)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt, trained = bench_checkpoint(tmp)
        opts = {} if trained else {"score_threshold": 0.0, "max_detections": 20}
        det = StereoDetector(ckpt, input_size=(1280, 384), **opts)
        src = SynthStereoSource(seed=123, n_frames=FRAMES)
        frames = [src[i] for i in range(FRAMES)]
        det.detect(frames[0].left, frames[0].right, frames[0].camera)  # warm-up
        rows = []
        for s in frames:
            det.detect(s.left, s.right, s.camera)
            rows.append(dict(det.last_timing))
    med = {k: statistics.median(r[k] for r in rows) for k in STAGES}
    objs = statistics.median(r["objects"] for r in rows)
    detail = dict(objects_per_frame=objs, trained_model=trained, frames=FRAMES, precision=det.predictor.plan.name
                  if hasattr(det.predictor.plan, "name") else str(det.predictor.plan))
    recs = [record(f"pipeline.{k}_ms_1280x384", med[k], "ms", None, "lower", None, **detail) for k in STAGES]
    recs.append(record("pipeline.total_ms_1280x384", med["total"], "ms", None, "lower", None, **detail))
    recs.append(record("pipeline.postprocess_fraction", (med["total"] - med["network"] - med["preprocess"])
                       / med["network"], "fraction", 0.10, "lower", "pipeline.network_ms_1280x384", **detail))
    write_results("pipeline", recs)


if __name__ == "__main__":
    main()
