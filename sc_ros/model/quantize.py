"""Post-training int8 quantisation of the OpenVINO network (NNCF), with calibration inputs
rendered by the project's own generator.

Why int8: on a CPU without bf16 units (AVX2 only) OpenVINO's int8 convolutions run the
ResNet-18 network about 2x faster than f32 (640x192: 146 vs 291 ms on a 2-core AMD EPYC,
README "Inference backends"), at a measured cost in accuracy (Car AP_3D@0.7 49.79 against 50.65
on the held-out val set, 150 frames). It is opt-in (``precision int8``), never chosen by ``auto``.

Calibration needs only representative activation ranges, not the user's rig: ``CALIBRATION_FRAMES``
frames of the synthetic generator (seed ``CALIBRATION_SEED``, which no training or evaluation
run uses) resized to the network input, as float 0..255 tensors like the detector's. A
deployment that wants its own images calibrates with ``quantize_ir(..., feeds)``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

CALIBRATION_SEED = 4242
CALIBRATION_FRAMES = 16
NNCF_PIP = "nncf==3.4.0"


def calibration_feeds(width: int, height: int, n: int = CALIBRATION_FRAMES,
                      seed: int = CALIBRATION_SEED) -> list[dict[str, np.ndarray]]:
    """``n`` network feeds {"left", "right": float32 (1, 3, height, width), 0..255} of synthetic
    KITTI-rig frames resized to the network input (area interpolation, both images alike)."""
    import cv2

    from sc_ros.data.synth import SynthStereoSource

    src = SynthStereoSource(seed=seed, n_frames=n)
    feeds = []
    for i in range(n):
        s = src[i]
        pair = {}
        for name, img in (("left", s.left), ("right", s.right)):
            r = cv2.resize(img, (int(width), int(height)), interpolation=cv2.INTER_AREA)
            pair[name] = np.ascontiguousarray(r.transpose(2, 0, 1)[None].astype(np.float32))
        feeds.append(pair)
    return feeds


def quantize_ir(xml_path: str | os.PathLike, feeds: list[dict[str, np.ndarray]],
                out_xml: str | os.PathLike) -> Path:
    """Quantise the f32 IR ``xml_path`` to int8 with NNCF's post-training quantisation over the
    calibration ``feeds``; writes ``out_xml`` (+ ``.bin``)."""
    try:
        import nncf
    except ImportError as e:
        raise ImportError(f"precision int8 needs the 'nncf' package, which is not installed "
                          f"(pip install {NNCF_PIP})") from e
    import openvino as ov

    if not feeds:
        raise ValueError("int8 calibration: no calibration inputs")
    model = ov.Core().read_model(str(xml_path))
    q = nncf.quantize(model, nncf.Dataset(feeds), subset_size=len(feeds))
    out_xml = Path(out_xml)
    ov.save_model(q, str(out_xml), compress_to_fp16=False)
    return out_xml


def int8_ir(xml_path: str | os.PathLike, out_xml: str | os.PathLike, width: int, height: int) -> Path:
    """The f32 IR ``xml_path`` (network input ``width`` x ``height``) quantised as ``precision int8``
    runs it and ``sc-ros export --int8`` writes it: calibrated on :func:`calibration_feeds`."""
    return quantize_ir(xml_path, calibration_feeds(width, height), out_xml)
