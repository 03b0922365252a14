"""Camera normalisation: any rectified rig's images -> the network input (numpy + OpenCV only).

Policy (one code path for the node, the bag tools and the CLI):

1. **Focal normalisation.** Both images are resampled by ``sx = f_train / fx`` (columns) and
   ``sy = f_train / fy`` (rows), so that an object of a given size and depth covers as many
   network pixels as it did in training, whatever the camera's focal length (``f_train``: the
   model's training focal length, :func:`training_focal`). Reductions use INTER_AREA (what the
   training frames saw), enlargements INTER_LINEAR.
2. **Whole field of view.** Nothing is cropped: the resampled image is padded with black at the
   right and bottom to the next multiple of the network stride (32). The network input size
   therefore follows the camera (KITTI 1242x375 -> 621x188 in 640x192; 1280x720 at fx 700 ->
   660x371 in 672x384).
3. **Pixel budget.** If the resampled image has more than ``max_input_pixels`` pixels, both
   scales shrink by the same factor until it fits (objects then look smaller than in training;
   :attr:`InputPlan.budget_limited` says so, and the node logs it once and reports it in
   diagnostics). ``max_input_pixels <= 0`` means no budget.
4. **Back to native pixels.** Network coordinates map back with the resize's pixel-centre
   convention, ``u_cam = (u_net + 0.5) / sx - 0.5``, using the exact factors of the resize
   (``round`` makes them differ slightly from the requested ones; ``detector._unscale``). The box solve and the
   alignment then run on the native images with the native P matrices.

Units: pixels; focal lengths in pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

KITTI_FX = 721.5377         # px, KITTI camera 2 (geometry.camera.KITTI_P2)
KITTI_WIDTH = 1242
NETWORK_STRIDE = 32         # the backbone's total downsampling: inputs are padded to a multiple of it
DEFAULT_MAX_INPUT_PIXELS = 300_000  # ~2.4x KITTI's 621x188; every preset rig (sc_ros.data.rigs) fits


def training_focal(meta: dict) -> float:
    """The focal length (px) the network's training images had, from checkpoint ``meta``:

    1. ``train_config.data.focal_px`` (models trained with focal normalisation);
    2. synthetic frames of the KITTI-like camera at ``render_width`` (also when reduced from a
       larger ``render_from`` render): KITTI's fx x render_width / 1242 (360.77 px for the
       621x188 renders of the stage-6 model);
    3. KITTI frames (``source: kitti``): KITTI's fx (native images, padded);
    4. otherwise (no training config): KITTI images fitted to the input width,
       KITTI's fx x input_width / 1280 (the paper pads 1242 -> 1280).
    """
    data = (meta.get("train_config") or {}).get("data") or {}
    if data.get("focal_px"):
        return float(data["focal_px"])
    if data.get("source") == "synth" and int(data.get("render_width") or 0) > 0:
        return KITTI_FX * int(data["render_width"]) / KITTI_WIDTH
    if data.get("source") == "kitti":
        return KITTI_FX
    cfg = meta.get("config")
    width = int(getattr(cfg, "input_width", 1280) or 1280)
    return KITTI_FX * width / 1280.0


@dataclass(frozen=True)
class InputPlan:
    """How one camera's images become network input.

    ``scale`` (sx, sy): exact factors camera px -> network px; ``content`` (w, h): the resampled
    image; ``size`` (W, H): the padded network input; ``budget_limited``: the pixel budget shrank
    the image below the focal-normalised size."""

    scale: tuple[float, float]
    content: tuple[int, int]
    size: tuple[int, int]
    budget_limited: bool


def _ceil_to(n: int, k: int) -> int:
    return int(math.ceil(n / k) * k)


def plan_input(width: int, height: int, fx: float, fy: float, focal: float,
               max_input_pixels: int = DEFAULT_MAX_INPUT_PIXELS, stride: int = NETWORK_STRIDE) -> InputPlan:
    """The :class:`InputPlan` of a ``width`` x ``height`` camera with focal lengths ``fx``, ``fy``
    (px) for a network trained at ``focal`` px (module docstring)."""
    if width < 1 or height < 1:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    if not (fx > 0 and fy > 0 and focal > 0):
        raise ValueError(f"focal lengths must be > 0 px, got fx {fx}, fy {fy}, training focal {focal}")
    sx, sy = focal / fx, focal / fy
    nw, nh = max(1, round(width * sx)), max(1, round(height * sy))
    limited = False
    if max_input_pixels > 0 and nw * nh > max_input_pixels:
        k = math.sqrt(max_input_pixels / (nw * nh))
        nw, nh = max(1, int(width * sx * k)), max(1, int(height * sy * k))
        limited = True
    return InputPlan((nw / width, nh / height), (nw, nh), (_ceil_to(nw, stride), _ceil_to(nh, stride)), limited)


def resample(img: np.ndarray, plan: InputPlan, size: tuple[int, int] | None = None) -> np.ndarray:
    """``img`` resampled to ``plan.content`` and padded with black to ``size`` (default
    ``plan.size``; a batch pads every image to its largest input)."""
    w, h = plan.content
    if (img.shape[1], img.shape[0]) != (w, h):
        interp = cv2.INTER_AREA if w < img.shape[1] else cv2.INTER_LINEAR
        img = cv2.resize(img, (w, h), interpolation=interp)
    W, H = size or plan.size
    out = np.zeros((H, W, 3), np.uint8)
    out[:h, :w] = img
    return out
