"""Offline bag processing against the pipeline alone, same frames, same run (area "bag").

A synthetic recording (compressed images, like the bundled demo) is processed with
``sc_ros.bag.process``; the baseline is ``StereoDetector.detect`` over the same decoded
frames in the same process. Ratio = bag frames/s / pipeline frames/s (goal >= 0.95), for the
default backend (``auto``: ``bag.*``) and for every backend installed (``bag.<backend>.*``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import torch

from bench.common import bench_checkpoint, record, write_results
from msg_adapters import jazzy_typestore
from msg_adapters.camera_info import stereo_camera_from_infos
from sc_ros.bag.demo_recording import make_demo
from sc_ros.bag.io import BagReader
from sc_ros.bag.tools import BagSettings, decode_image, process, stereo_sets
from sc_ros.bag.topics import PRESETS
from sc_ros.model.engines import choose_backend, engine_installed
from sc_ros.pipeline.detector import StereoDetector

FRAMES = 12


def main() -> None:
    torch.set_num_threads(2)
    recs = []
    with tempfile.TemporaryDirectory() as tmp:
        ckpt, trained = bench_checkpoint(tmp, 640, 192)
        opts = {} if trained else {"score_threshold": 0.0, "max_detections": 20}
        bag = make_demo(str(Path(tmp) / "in"), FRAMES, seed=99, compressed=True)
        settings = BagSettings(dict(PRESETS["default"]))
        frames = []
        with BagReader(bag) as r:
            for _, sets, _ in stereo_sets(r, settings, jazzy_typestore()):
                for s in sets:
                    cam = stereo_camera_from_infos(s.msgs["left_info"][0], s.msgs["right_info"][0])
                    frames.append((decode_image(s.msgs["left_image"][0]), decode_image(s.msgs["right_image"][0]),
                                   cam))
        default = choose_backend("auto")[0]
        for b in ["torch", *[e for e in ("openvino", "onnxruntime") if engine_installed(e)]]:
            det = StereoDetector(ckpt, backend=b, log=lambda m: None, **opts)
            det.detect(*frames[0])  # warm-up
            t0 = time.perf_counter()
            for f in frames:
                det.detect(*f)
            pipe_fps = len(frames) / (time.perf_counter() - t0)
            s = process(str(bag), str(Path(tmp) / f"out_{b}"), det, settings, progress=False)
            ratio = s["frames_per_s"] / pipe_fps
            detail = dict(frames=len(frames), bag_frames_per_s=s["frames_per_s"], pipeline_frames_per_s=pipe_fps,
                          trained_model=trained, images="1242x375 jpeg", backend=det.predictor.name)
            for prefix in (f"bag.{b}", *(["bag"] if b == default else [])):
                recs += [record(f"{prefix}.process_over_pipeline_ratio", ratio, "fraction", 0.95, "higher",
                                "pipeline frames/s", **detail),
                         record(f"{prefix}.process_frames_per_s", s["frames_per_s"], "frames/s", None, "higher", None,
                                **detail)]
    write_results("bag", recs)


if __name__ == "__main__":
    main()
