"""Model configuration: backbone, heads, ablation switches, class priors, decode thresholds.

One plain dataclass travels inside every checkpoint, so a checkpoint alone rebuilds the
network and its decoder. Sizes are in pixels of the network input (the padded image),
dimensions in metres.

Class priors are keyed by class NAME (a lesson others paid for: priors keyed by name but
looked up by id in a different order). ``ModelConfig.prior_array()`` returns them as an
array in ``class_names`` order, the same order as the heatmap channels, so index ``c`` of
the heatmap and row ``c`` of the priors always name the same class.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

# Mean 3D size per class as (L, W, H) metres. Car is the paper's [3.88, 1.63, 1.53];
# Pedestrian and Cyclist are the KITTI training-set means commonly used by CenterNet-style
# detectors (Simonelli et al.).
DEFAULT_PRIORS_LWH: dict[str, tuple[float, float, float]] = {
    "Car": (3.88, 1.63, 1.53),
    "Van": (5.08, 1.90, 2.21),
    "Truck": (10.11, 2.59, 3.25),
    "Pedestrian": (0.84, 0.66, 1.76),
    "Person_sitting": (0.80, 0.59, 1.27),
    "Cyclist": (1.76, 0.60, 1.73),
    "Tram": (16.09, 2.54, 3.53),
}

BACKBONES = ("resnet18", "dla34")
KERNELS = ("aspect", "radius")
KEYPOINT_MODES = ("four", "one", "none")
DOWN_RATIO = 4  # output stride R of every backbone


class ConfigError(ValueError):
    """An invalid model configuration (the message names the field)."""


@dataclass
class ModelConfig:
    """Everything needed to rebuild the network and decode its output.

    - ``backbone``: "resnet18" (ResNet-18 + KFPN, 128 channels) or "dla34" (DLA-34 with
      modulated deformable convolutions in the up path, 256 channels).
    - ``head_channels``: width of each head's 3x3 conv; 0 means "the backbone's channels"
      (128 / 256 as in the paper).
    - ``input_width``/``input_height``: network input size in pixels (multiples of 32).
    - ``right_heads``: the "w/ Right" ablation: separate right-centre heatmap and right
      offset heads (the default method regresses only the L-R distance and right width).
    - ``kernel``: "aspect" (sigma_x = 0.6 w / 6, sigma_y = 0.6 h / 6, the paper's) or
      "radius" (CenterNet's isotropic radius kernel).
    - ``keypoints``: "four" bottom vertices (the paper), "one" (only the perspective
      keypoint = the bottom vertex nearest the camera, in straight-line distance, picked
      from alpha as ``geometry.keypoints`` explains), "none" (no keypoints; a centre
      depth head is regressed instead).
    - ``class_priors``: class name -> (L, W, H) metres.
    - ``center_threshold`` / ``vertex_threshold``: decode score thresholds (0.25 / 0.1).
    - ``class_thresholds``: class name -> centre threshold replacing ``center_threshold`` for
      that class (a model whose pedestrian scores run lower than its cars' ships its own).
    - ``max_objects``: top-K of the centre heatmap at decode and the target capacity.
    - ``disparity_baseline_m``: None (the paper) or a reference baseline b_ref in metres: the
      L-R distance head then regresses the disparity a rig of baseline b_ref would see
      (``codec.scale_disparity``: the target's disparity x b_ref / b, the decode's x b / b_ref).
      Why: the L-R head reads depth mostly from monocular cues (its 3x3 convolutions on
      stride-4 features cannot match over tens of pixels); trained on rigs of many baselines it
      regresses towards their mean, measured -2.5 network px (-25 % depth at 20 m) on KITTI's
      0.54 m and +0.8 px on a 0.12 m rig. Normalised, the target is the same function of the
      (focal-normalised) image on every rig; the dense alignment does the metric stereo.
      With b_ref = 0.54 (KITTI) a KITTI-trained head is already in these units.
    """

    backbone: str = "resnet18"
    class_names: tuple[str, ...] = ("Car",)
    head_channels: int = 0
    input_width: int = 1280
    input_height: int = 384
    right_heads: bool = False
    kernel: str = "aspect"
    keypoints: str = "four"
    class_priors: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    center_threshold: float = 0.25
    class_thresholds: dict[str, float] = field(default_factory=dict)
    vertex_threshold: float = 0.1
    max_objects: int = 64
    disparity_baseline_m: float | None = None

    def __post_init__(self) -> None:
        self.class_names = tuple(str(c) for c in self.class_names)
        if self.backbone not in BACKBONES:
            raise ConfigError(f"backbone: expected one of {BACKBONES}, got {self.backbone!r}")
        if self.kernel not in KERNELS:
            raise ConfigError(f"kernel: expected one of {KERNELS}, got {self.kernel!r}")
        if self.keypoints not in KEYPOINT_MODES:
            raise ConfigError(f"keypoints: expected one of {KEYPOINT_MODES}, got {self.keypoints!r}")
        if not self.class_names:
            raise ConfigError("class_names: at least one class is needed")
        if len(set(self.class_names)) != len(self.class_names):
            raise ConfigError(f"class_names: duplicates in {self.class_names}")
        for name, size in (("input_width", self.input_width), ("input_height", self.input_height)):
            if int(size) <= 0 or int(size) % 32:
                raise ConfigError(f"{name}: must be a positive multiple of 32, got {size}")
        self.input_width = int(self.input_width)
        self.input_height = int(self.input_height)
        priors = {str(k): tuple(float(x) for x in v) for k, v in dict(self.class_priors).items()}
        for name in self.class_names:
            if name not in priors:
                if name not in DEFAULT_PRIORS_LWH:
                    raise ConfigError(f"class_priors: no (L, W, H) prior for class {name!r}")
                priors[name] = DEFAULT_PRIORS_LWH[name]
            if len(priors[name]) != 3 or min(priors[name]) <= 0:
                raise ConfigError(f"class_priors: {name!r} needs three positive sizes, got {priors[name]}")
        self.class_priors = {n: priors[n] for n in self.class_names}
        thr = {str(k): float(v) for k, v in dict(self.class_thresholds).items()}
        for name, v in thr.items():
            if name not in self.class_names:
                raise ConfigError(f"class_thresholds: {name!r} is not one of the classes {self.class_names}")
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"class_thresholds: {name!r} needs a score in 0..1, got {v}")
        self.class_thresholds = thr
        if self.disparity_baseline_m is not None:
            self.disparity_baseline_m = float(self.disparity_baseline_m)
            if not self.disparity_baseline_m > 0:
                raise ConfigError(f"disparity_baseline_m: must be > 0 metres, got {self.disparity_baseline_m}")
            if self.right_heads:
                raise ConfigError("disparity_baseline_m: not supported with right_heads (the right-centre "
                                  "heatmap lives at the true disparity)")

    def disparity_scale(self, baseline_m: float | None) -> float:
        """Factor from the L-R head's disparity to the rig's (b / b_ref; 1 without a reference
        baseline or a known rig baseline). The target's factor is its inverse."""
        if self.disparity_baseline_m is None or baseline_m is None:
            return 1.0
        b = abs(float(baseline_m))
        if not b > 0:
            raise ConfigError(f"baseline: a rig baseline must be > 0 metres, got {baseline_m}")
        return b / self.disparity_baseline_m

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    @property
    def backbone_channels(self) -> int:
        return 128 if self.backbone == "resnet18" else 256

    @property
    def head_width(self) -> int:
        return int(self.head_channels) or self.backbone_channels

    @property
    def output_size(self) -> tuple[int, int]:
        """(width, height) of the output maps: the input size over R = 4."""
        return self.input_width // DOWN_RATIO, self.input_height // DOWN_RATIO

    @property
    def num_vertices(self) -> int:
        return {"four": 4, "one": 1, "none": 0}[self.keypoints]

    def prior_array(self):
        """Priors as a (C, 3) float64 array of (L, W, H), rows in ``class_names`` order."""
        import numpy as np

        return np.array([self.class_priors[n] for n in self.class_names], dtype=np.float64)

    def head_spec(self) -> dict[str, int]:
        """Head name -> output channels, in a fixed order.

        hm: left-centre heatmap (C), reg: centre offset (2), wh: left box size (2),
        lr: left->right centre distance (2), wr: right box width (1), rot: multibin
        orientation (8), dim: dimension offset (3); then per keypoint mode vhm: vertex
        heatmap (V), vreg: vertex offset (2), c2v: centre-to-vertex distance (2V), or depth
        (1) for "none"; plus hm_r (C) and reg_r (2) for "w/ Right".
        """
        spec = {"hm": self.num_classes, "reg": 2, "wh": 2, "lr": 2, "wr": 1, "rot": 8, "dim": 3}
        if self.keypoints == "none":
            spec["depth"] = 1
        else:
            v = self.num_vertices
            spec.update({"vhm": v, "vreg": 2, "c2v": 2 * v})
        if self.right_heads:
            spec.update({"hm_r": self.num_classes, "reg_r": 2})
        return spec

    def to_dict(self) -> dict:
        d = asdict(self)
        d["class_names"] = list(self.class_names)
        d["class_priors"] = {k: list(v) for k, v in self.class_priors.items()}
        d["class_thresholds"] = dict(self.class_thresholds)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"model config: unknown fields {unknown}")
        return cls(**d)
