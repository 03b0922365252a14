"""Stereo rigs for the synthetic generator: named presets and a randomised rig for training.

A rig is a rectified stereo camera (image size, focal length, principal point, baseline) plus
its mount on the vehicle (height of the left camera above the ground, pitch). Units: pixels
for image quantities, metres for the baseline and the height, degrees for the pitch.

Frames: for every rig except ``kitti`` the reference frame of the labels is the left camera's
(``P_left = K [I | 0]``, ``P_right = K [I | (-b, 0, 0)]``, so ``P_right[0, 3] = -fx b``: the
CameraInfo convention). The ``kitti`` preset is exactly the generator's KITTI camera
(:func:`sc_ros.data.synth.synth_camera`: labels in the rectified camera-0 frame, P2 with its
own translation), so KITTI-rig datasets are unchanged.

Random rigs (``--rig random``, :func:`random_rig`), each frame its own, drawn from the frame's
seed stream (``--rig mixed``: half the frames through the ``kitti`` preset, the rest random):

- image size: one of :data:`RANDOM_SIZES` (KITTI 1242x375, 1280x720, 1920x1080, 640x480,
  1280x960, 1024x512) with equal probability;
- focal length fx = fy: log-uniform in [350, 1500] px, intersected with the horizontal fields
  of view 35-110 deg of that image width (a 640-px wide camera with fx 1500 would see 24 deg);
- baseline: log-uniform in [0.06, 0.60] m;
- principal point: the image centre moved by N(0, 2 %) of the image size, clipped at +-5 %;
- mount: camera height uniform in [0.8, 2.2] m (small robot to truck), pitch N(0, 1.5) deg
  clipped at +-3 deg (positive = looking down).

A user's own rig (``parse_rig``, everywhere a rig name is taken: ``synth --rig``, ``eval-rigs
--rigs``, ``bag make-demo --rig``, ``data.rig``): ``WxH:fx=F:b=B`` with optional ``:cx=``,
``:cy=`` (px; default the image centre), ``:height=`` (m above the ground; default the scene's
KITTI-like draw) and ``:pitch=`` (deg, positive = looking down; default 0), e.g.
``1280x960:fx=900:b=0.25:height=2.0:pitch=2`` (a pitch needs a height). The spec is the rig's name. Its values are
checked against ``SPEC_LIMITS`` (wider than the random rigs': a spec is a real camera someone
owns, not a training draw), each error naming the field.

Monochrome rigs: a trailing ``:mono`` on a preset or a spec (``kitti:mono``,
``1280x720:fx=700:b=0.12:mono``) is the same camera with grey sensors: the generator writes the
luma of its colour render in all three channels (:func:`sc_ros.data.augment.grey`, what the
pipeline makes of a ``mono8`` image), so one seed scores a model on the same scenes in colour and
in grey.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from sc_ros.geometry.camera import StereoCamera

RIG_STREAM = 0x416  # SeedSequence entropy word of a frame's rig draw (not a frame index)
RANDOM_SIZES = ((1242, 375), (1280, 720), (1920, 1080), (640, 480), (1280, 960), (1024, 512))
FX_RANGE = (350.0, 1500.0)
HFOV_RANGE_DEG = (35.0, 110.0)
BASELINE_RANGE = (0.06, 0.60)
HEIGHT_RANGE = (0.8, 2.2)
PITCH_SD_DEG, PITCH_MAX_DEG = 1.5, 3.0
PP_SD, PP_MAX = 0.02, 0.05


@dataclass(frozen=True)
class Rig:
    """A rectified stereo rig and its mount (pixels, metres, degrees; module docstring).

    ``camera_height`` / ``pitch_deg`` of None leave the mount to the scene sampler's KITTI-like
    draw (height N(1.65, 0.03) m, pitch N(0, 0.3) deg)."""

    name: str
    width: int
    height: int
    fx: float
    baseline: float
    cx: float | None = None          # principal point (px); None = image centre
    cy: float | None = None
    camera_height: float | None = None
    pitch_deg: float | None = None
    mono: bool = False               # grey sensors (module docstring, "Monochrome rigs")

    @property
    def focal_baseline(self) -> float:
        """f * b in px * m: disparity (px) = f b / z."""
        return self.fx * self.baseline

    def camera(self) -> StereoCamera:
        """The rig's rectified pair (``kitti``: the generator's KITTI camera, exactly)."""
        if self.name.split(":")[0] == "kitti":   # the preset, or its mono variant
            from sc_ros.data.synth import synth_camera

            return synth_camera(self.width, self.height)
        cx = (self.width - 1) / 2.0 if self.cx is None else self.cx
        cy = (self.height - 1) / 2.0 if self.cy is None else self.cy
        K = np.array([[self.fx, 0.0, cx], [0.0, self.fx, cy], [0.0, 0.0, 1.0]])
        P_left = np.concatenate([K, np.zeros((3, 1))], axis=1)
        P_right = P_left.copy()
        P_right[0, 3] = -self.fx * self.baseline
        return StereoCamera(P_left, P_right, self.width, self.height)

    def mount(self) -> tuple[float, float] | None:
        """(camera height m, pitch rad), or None for the scene's default draw."""
        if self.camera_height is None:
            return None
        return float(self.camera_height), math.radians(self.pitch_deg or 0.0)

    def to_dict(self) -> dict:
        return asdict(self)


# KITTI's camera 2 (fx 721.54 px, b 0.532 m, 1.65 m high); the others: a 720p robot stereo
# camera, a 1080p automotive rig, a small VGA module low on a small robot.
PRESETS: dict[str, Rig] = {
    "kitti": Rig("kitti", 1242, 375, 721.5377, 0.5323, camera_height=None),
    "hd720_b012": Rig("hd720_b012", 1280, 720, 700.0, 0.12, camera_height=1.2, pitch_deg=0.0),
    "fhd_b030": Rig("fhd_b030", 1920, 1080, 1400.0, 0.30, camera_height=1.6, pitch_deg=0.0),
    "vga_b006": Rig("vga_b006", 640, 480, 380.0, 0.06, camera_height=0.8, pitch_deg=0.0),
}
RIG_NAMES = (*PRESETS, "random", "mixed")
# what a rig spec (parse_rig) may hold: image side px, fx px, baseline m, camera height m, |pitch| deg
SPEC_LIMITS = {"size": (64, 8192), "fx": (50.0, 20000.0), "b": (0.01, 5.0), "height": (0.2, 6.0), "pitch": 15.0}
_SPEC_KEYS = ("fx", "b", "cx", "cy", "height", "pitch")
SPEC_FORMAT = "WxH:fx=F:b=B[:cx=X][:cy=Y][:height=M][:pitch=DEG][:mono]"
# ``mixed``: a frame is the ``kitti`` preset with this probability, else a random rig: training that
# keeps the benchmark camera in view while it learns the others (the KITTI rig's accuracy is a goal).
MIXED_KITTI_SHARE = 0.5


def fx_range(width: int) -> tuple[float, float]:
    """The focal lengths (px) a random rig of this image width may have (module docstring)."""
    lo_fov, hi_fov = (math.radians(d) for d in HFOV_RANGE_DEG)
    f_min = width / (2.0 * math.tan(hi_fov / 2.0))
    f_max = width / (2.0 * math.tan(lo_fov / 2.0))
    return max(FX_RANGE[0], f_min), min(FX_RANGE[1], f_max)


def random_rig(rng: np.random.Generator) -> Rig:
    """One random rig (module docstring), all randomness from ``rng``."""
    w, h = RANDOM_SIZES[int(rng.integers(len(RANDOM_SIZES)))]
    lo, hi = fx_range(w)
    fx = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    b = float(math.exp(rng.uniform(*(math.log(v) for v in BASELINE_RANGE))))
    dx, dy = np.clip(rng.normal(0.0, PP_SD, 2), -PP_MAX, PP_MAX)
    cx, cy = (w - 1) / 2.0 + dx * w, (h - 1) / 2.0 + dy * h
    height = float(rng.uniform(*HEIGHT_RANGE))
    pitch = float(np.clip(rng.normal(0.0, PITCH_SD_DEG), -PITCH_MAX_DEG, PITCH_MAX_DEG))
    return Rig("random", w, h, fx, b, float(cx), float(cy), height, pitch)


def parse_rig(text: str) -> Rig:
    """The preset called ``text``, or the rig a spec ``WxH:fx=F:b=B[...]`` describes (module
    docstring; the spec is its name). Raises ValueError naming the field for a malformed spec, a
    value out of ``SPEC_LIMITS`` or an unknown name (``random`` / ``mixed`` are draws, not one
    rig: :func:`frame_rig` takes them)."""
    text = str(text).strip()
    if text in PRESETS:
        return PRESETS[text]
    base, sep, last = text.rpartition(":")
    if sep and last == "mono":
        if base in ("random", "mixed"):
            raise ValueError(f"rig {text!r}: mono takes a preset or a spec, not the draw {base!r}")
        rig = parse_rig(base)
        if rig.mono:
            raise ValueError(f"rig {text!r}: mono given twice")
        return replace(rig, name=text, mono=True)
    size, *fields = text.split(":")
    if "x" not in size:
        raise ValueError(f"unknown rig {text!r} (presets: {', '.join(PRESETS)}; or a spec {SPEC_FORMAT})")
    try:
        w, h = (int(v) for v in size.split("x"))
    except ValueError:
        raise ValueError(f"rig {text!r}: size {size!r} is not WxH in whole pixels") from None
    lo, hi = SPEC_LIMITS["size"]
    if not (lo <= w <= hi and lo <= h <= hi):
        raise ValueError(f"rig {text!r}: size {w}x{h} outside {lo}..{hi} px per side")
    vals: dict[str, float] = {}
    for f in fields:
        key, eq, val = f.partition("=")
        if f == "mono":
            raise ValueError(f"rig {text!r}: mono must be the last field")
        if not eq or key not in _SPEC_KEYS:
            raise ValueError(f"rig {text!r}: field {f!r} is not one of {', '.join(k + '=' for k in _SPEC_KEYS)}"
                             " or a last :mono")
        if key in vals:
            raise ValueError(f"rig {text!r}: {key}= given twice")
        try:
            vals[key] = float(val)
        except ValueError:
            raise ValueError(f"rig {text!r}: {key}={val!r} is not a number") from None
        if not math.isfinite(vals[key]):
            raise ValueError(f"rig {text!r}: {key}={val!r} is not finite")
    for key in ("fx", "b"):
        if key not in vals:
            raise ValueError(f"rig {text!r}: {key}= missing (a spec is {SPEC_FORMAT})")
    for key, name, unit in (("fx", "focal length", "px"), ("b", "baseline", "m"), ("height", "camera height", "m")):
        if key in vals and not SPEC_LIMITS[key][0] <= vals[key] <= SPEC_LIMITS[key][1]:
            raise ValueError(f"rig {text!r}: {name} {key}={vals[key]:g} outside "
                             f"{SPEC_LIMITS[key][0]:g}..{SPEC_LIMITS[key][1]:g} {unit}")
    if abs(vals.get("pitch", 0.0)) > SPEC_LIMITS["pitch"]:
        raise ValueError(f"rig {text!r}: pitch={vals['pitch']:g} deg outside +-{SPEC_LIMITS['pitch']:g} deg")
    if "pitch" in vals and "height" not in vals:
        raise ValueError(f"rig {text!r}: pitch= needs height= (without a height the scene draws the mount)")
    for key, n in (("cx", w), ("cy", h)):
        if key in vals and not 0.0 <= vals[key] <= n - 1:
            raise ValueError(f"rig {text!r}: principal point {key}={vals[key]:g} outside the image (0..{n - 1} px)")
    height = vals.get("height")
    return Rig(text, w, h, vals["fx"], vals["b"], vals.get("cx"), vals.get("cy"), height,
               None if height is None else vals.get("pitch", 0.0))


def check_rig_name(name: str) -> str:
    """``name`` if it names a rig or a draw (a preset, ``random``, ``mixed`` or a spec); else
    ValueError: :func:`parse_rig`'s message, with the draws among the names of an unknown one."""
    if name in ("random", "mixed"):
        return name
    try:
        parse_rig(name)
    except ValueError as e:
        if str(e).startswith("unknown rig"):
            raise ValueError(f"unknown rig {name!r} (choose from {', '.join(RIG_NAMES)}; or a spec {SPEC_FORMAT})"
                             ) from None
        raise
    return name


def frame_rig(name: str, seed: int, index: int) -> Rig:
    """The rig of frame ``index`` of dataset ``seed``: the preset or spec ``name``, or for ``random``
    the frame's own draw (a pure function of (seed, index)); for ``mixed`` the ``kitti`` preset with
    probability :data:`MIXED_KITTI_SHARE`, else a random rig (another draw than ``random``'s)."""
    if name in ("random", "mixed"):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), RIG_STREAM]))
        if name == "mixed" and rng.random() < MIXED_KITTI_SHARE:
            return PRESETS["kitti"]
        return random_rig(rng)
    return parse_rig(name)
