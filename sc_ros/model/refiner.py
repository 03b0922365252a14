"""The refiner: a small second-stage CNN that corrects the network's box edges and box
dimensions from stereo crops around each detection (not in the paper; models/README.md).

Why: the one-stage head regresses (h, w, l) from the features of the centre cell only, and
on CPU-sized training it stays close to the class prior (error analysis in models/README.md).
The refiner looks at the whole object instead: left and right image crops around the
detected left / right boxes, at the camera image's full resolution, plus the box's metric
size at the depth its disparity gives, the observation angle and the network's dims. It
predicts corrections of the network's dims (and, with ``boxes``, of its box edges, whose
errors of 2-2.5 px limited the solve); which of h, w, l the detector applies is a
property of the trained refiner (``apply``), chosen on a tuning set, because a dimension
the crops do not determine (the length of a car seen from behind) is better left at the
network's value.

Encoding (``encode`` / ``decode``, side by side; round-trip tested): target = GT dims -
network dims (metres, h, w, l); decoded dims = network dims + correction x apply mask.
With ``boxes`` on, six more outputs correct the detected box edges (left x1, y1, x2, y2,
right x1, x2; the right box keeps the left box's rows, as the decode does), each as
(GT edge - detected edge) / the box's own width (columns) or height (rows): a second-stage
box regression at full resolution (``encode_boxes`` / ``decode_boxes``).

With ``classify`` (refiners of several classes, e.g. Pedestrian + Cyclist), one logit per class
of ``classes`` follows: which of its classes the object is, learnt from the full-resolution crops
(a cyclist's bicycle, its metric width) where the one-stage network's class scores barely tell a
pedestrian from a cyclist (models/README.md "A people refiner that tells cyclists from
pedestrians"). ``class_probabilities`` decodes them (softmax); the detector multiplies a
detection's score by the probability of its own class, so the twin of a person under the wrong
class ranks below the right one (``StereoDetector`` step 7).

Inputs (crops and scalars): :mod:`sc_ros.data.crops`.

Mirror symmetry (augmentation and the averaged second pass at inference): mirroring the
stereo pair left-right and swapping the images is another valid stereo pair; its crops are
the swapped, mirrored crops, the observation angle becomes pi - alpha (cos alpha changes
sign, sin alpha stays) and the dims do not change; the box corrections trade places (the
mirrored left box is the mirrored right box) with the column ones negated
(``mirror_output``), which per-box normalisation makes exact.
"""

from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn as nn

from sc_ros.data.crops import CROP_H, CROP_W, N_SCALARS, inputs

DIM_NAMES = ("h", "w", "l")
N_BOX = 6           # left x1, y1, x2, y2, right x1, x2


@dataclass(frozen=True)
class RefinerConfig:
    """What a trained refiner needs to be rebuilt and applied (stored in the checkpoint)."""

    apply: tuple[str, ...] = ("h",)   # dims the detector replaces with the refined ones
    width: int = 32                   # channels of the first stage (x1, x1.5, x2, x3)
    boxes: bool = False               # also predict (and apply) box-edge corrections
    # classes it was trained on and is applied to: a refiner that saw only cars would pull a
    # pedestrian's dims and edges toward a car's. Refiners stored before the field existed were
    # all trained on the Car-only model, hence the default.
    classes: tuple[str, ...] = ("Car",)
    classify: bool = False            # also predict which of ``classes`` the object is (module doc)

    def to_dict(self) -> dict:
        return {**asdict(self), "apply": list(self.apply), "classes": list(self.classes)}

    @classmethod
    def from_dict(cls, d: dict) -> RefinerConfig:
        apply = tuple(d.get("apply", ("h",)))
        bad = [a for a in apply if a not in DIM_NAMES]
        if bad:
            raise ValueError(f"refiner apply: unknown dimension(s) {bad} (choose from {DIM_NAMES})")
        classes = tuple(str(c) for c in d.get("classes", ("Car",)))
        if not classes:
            raise ValueError("refiner classes: empty (name the classes it was trained on)")
        classify = bool(d.get("classify", False))
        if classify and len(classes) < 2:
            raise ValueError(f"refiner classify: needs two classes or more to choose between, got {list(classes)}")
        return cls(apply=apply, width=int(d.get("width", 32)), boxes=bool(d.get("boxes", False)), classes=classes,
                   classify=classify)

    @property
    def box_slice(self) -> slice:
        """The box corrections' columns of the output (empty without ``boxes``)."""
        return slice(3, 3 + (N_BOX if self.boxes else 0))

    @property
    def class_slice(self) -> slice:
        """The class logits' columns of the output (empty without ``classify``)."""
        start = self.box_slice.stop
        return slice(start, start + (len(self.classes) if self.classify else 0))

    @property
    def n_out(self) -> int:
        return self.class_slice.stop

    def mask(self) -> np.ndarray:
        return np.array([n in self.apply for n in DIM_NAMES], np.float64)


class DimsRefiner(nn.Module):
    """(crops (N, 6, CROP_H, CROP_W) float in [-1, 1], scalars (N, N_SCALARS)) -> (N, n_out):
    dims corrections (m), then the box corrections (fractions of the box size) if configured."""

    def __init__(self, cfg: RefinerConfig | None = None):
        super().__init__()
        self.cfg = cfg or RefinerConfig()
        c = self.cfg.width
        chans = [6, c, c * 3 // 2, c * 2, c * 3]
        layers: list[nn.Module] = []
        for a, b in zip(chans[:-1], chans[1:]):  # four stride-2 stages: 48x128 -> 3x8
            layers += [nn.Conv2d(a, b, 3, 2, 1, bias=False), nn.BatchNorm2d(b), nn.ReLU(inplace=True),
                       nn.Conv2d(b, b, 3, 1, 1, bias=False), nn.BatchNorm2d(b), nn.ReLU(inplace=True)]
        self.conv = nn.Sequential(*layers)
        # Flattened, not pooled: where the object's ends lie in the crop is the information.
        self.fc = nn.Sequential(nn.Linear(chans[-1] * (CROP_H // 16) * (CROP_W // 16) + N_SCALARS, 256),
                                nn.ReLU(inplace=True), nn.Linear(256, self.cfg.n_out))
        # Zero output at start: an untrained refiner leaves the network's dims unchanged.
        nn.init.zeros_(self.fc[-1].weight)
        nn.init.zeros_(self.fc[-1].bias)

    def forward(self, crops: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
        return self.fc(torch.cat([self.conv(crops).flatten(1), scalars], 1))


def to_float(crops: torch.Tensor) -> torch.Tensor:
    """uint8 crops -> float in [-1, 1]."""
    return crops.float() / 127.5 - 1.0


def mirror(crops: torch.Tensor, scalars: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The inputs of the mirrored, swapped stereo pair (module doc)."""
    m = torch.cat([crops[:, 3:], crops[:, :3]], 1).flip(3)
    s = scalars.clone()
    s[:, 3] = -s[:, 3]
    return m, s


def mirror_output(out: torch.Tensor | np.ndarray, boxes: bool):
    """Outputs of the mirrored pair -> outputs of the original (an involution; module doc).
    ``boxes``: whether columns 3-8 are box corrections (``RefinerConfig.boxes``); dims and class
    logits do not change under mirroring."""
    if not boxes:
        return out
    m = out.clone() if isinstance(out, torch.Tensor) else out.copy()
    m[:, 3], m[:, 5] = -out[:, 8], -out[:, 7]     # left x1, x2 <- mirrored right x2, x1
    m[:, 7], m[:, 8] = -out[:, 5], -out[:, 3]     # right x1, x2 <- mirrored left x2, x1
    return m


# ---- encode / decode ------------------------------------------------------------------------
def encode(gt_dims: np.ndarray, net_dims: np.ndarray) -> np.ndarray:
    """Training target: GT dims - network dims (N, 3) metres."""
    return (np.asarray(gt_dims, np.float64) - np.asarray(net_dims, np.float64)).astype(np.float32)


def decode(net_dims: np.ndarray, correction: np.ndarray, cfg: RefinerConfig) -> np.ndarray:
    """Refined dims: the network's plus the correction on the dims ``cfg.apply`` names."""
    return np.asarray(net_dims, np.float64) + np.asarray(correction, np.float64) * cfg.mask()


def _box_sizes(box_left: np.ndarray, box_right: np.ndarray) -> np.ndarray:
    """Normalisers (N, 6) of the box corrections: each box's width (columns) or height (rows), >= 2 px."""
    wl = np.maximum(box_left[:, 2] - box_left[:, 0], 2.0)
    hl = np.maximum(box_left[:, 3] - box_left[:, 1], 2.0)
    wr = np.maximum(box_right[:, 2] - box_right[:, 0], 2.0)
    return np.stack([wl, hl, wl, hl, wr, wr], 1)


def box_edges(box_left: np.ndarray, box_right: np.ndarray) -> np.ndarray:
    """The six corrected edges (N, 6) px in output order: left x1, y1, x2, y2, right x1, x2."""
    return np.concatenate([np.asarray(box_left, np.float64), np.asarray(box_right, np.float64)[:, [0, 2]]], 1)


def encode_boxes(gt_left: np.ndarray, gt_right: np.ndarray, box_left: np.ndarray,
                 box_right: np.ndarray) -> np.ndarray:
    """Box target (N, 6): (GT edge - detected edge) / box size; boxes (N, 4) px."""
    bl, br = np.asarray(box_left, np.float64), np.asarray(box_right, np.float64)
    return ((box_edges(gt_left, gt_right) - box_edges(bl, br)) / _box_sizes(bl, br)).astype(np.float32)


def decode_boxes(box_left: np.ndarray, box_right: np.ndarray, correction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Refined (left, right) boxes; the right box takes the refined left rows."""
    bl, br = np.asarray(box_left, np.float64), np.asarray(box_right, np.float64)
    e = box_edges(bl, br) + np.asarray(correction, np.float64) * _box_sizes(bl, br)
    left = e[:, :4]
    right = np.stack([e[:, 4], e[:, 1], e[:, 5], e[:, 3]], 1)
    return left, right


@torch.no_grad()
def predict(model: DimsRefiner, crops: np.ndarray, scalars: np.ndarray, batch: int = 256, plan=None,
            run=None) -> np.ndarray:
    """Corrections (N, n_out): the mean of the direct and the mirrored pass.

    ``plan``: an :class:`~sc_ros.model.infer.ExecutionPlan` (bf16 + channels_last where the
    network runs so); None: fp32 on the model's device, as in training. ``run``: instead of
    ``model`` itself, a callable ``(float crops, scalars) -> outputs`` (the detector passes
    :meth:`~sc_ros.model.infer.Predictor.refiner_runner`, so the refiner runs on the network's
    backend).
    """
    model.eval()
    device = plan.device if plan is not None else next(model.parameters()).device
    fmt = torch.channels_last if plan is not None and plan.channels_last else torch.contiguous_format
    ctx = plan.autocast if plan is not None else contextlib.nullcontext
    if run is not None:
        device = "cpu"
    out = []
    for i in range(0, len(crops), batch):
        c = to_float(torch.from_numpy(crops[i:i + batch]).to(device))
        s = torch.from_numpy(scalars[i:i + batch]).to(device)
        mc, ms = mirror(c, s)
        n = len(c)
        if run is not None:
            o = run(torch.cat([c, mc]), torch.cat([s, ms])).float().cpu()
        else:
            with ctx():  # both passes in one forward
                o = model(torch.cat([c, mc]).contiguous(memory_format=fmt), torch.cat([s, ms])).float()
        out.append(((o[:n] + mirror_output(o[n:], model.cfg.boxes)) / 2).cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, model.cfg.n_out), np.float32)


def class_probabilities(out: np.ndarray, cfg: RefinerConfig) -> np.ndarray | None:
    """(N, len(cfg.classes)) probabilities of each of the refiner's classes (softmax of its class
    logits), or None for a refiner without ``classify``."""
    if not cfg.classify:
        return None
    z = np.asarray(out, np.float64)[:, cfg.class_slice]
    e = np.exp(z - z.max(1, keepdims=True))
    return e / e.sum(1, keepdims=True)


def encode_classes(gt_classes, cfg: RefinerConfig) -> np.ndarray:
    """Class target (N,) int64: the index of each ground-truth class name in ``cfg.classes``."""
    index = {c: k for k, c in enumerate(cfg.classes)}
    bad = sorted({str(c) for c in gt_classes if c not in index})
    if bad:
        raise ValueError(f"refiner class targets: {bad} not among its classes {list(cfg.classes)}")
    return np.array([index[c] for c in gt_classes], np.int64)


@dataclass
class Refined:
    """The refiner stage's output for N detections: dims (N, 3) m, left / right boxes (N, 4) px
    (not clipped) and, with ``classify``, the class probabilities (N, len(classes))."""

    dims: np.ndarray
    box_left: np.ndarray
    box_right: np.ndarray
    class_probs: np.ndarray | None = None


def refine(model: DimsRefiner, left: np.ndarray, right: np.ndarray, fx: float, fy: float,
           baseline: float, box_left: np.ndarray, box_right: np.ndarray, alpha: np.ndarray,
           dims: np.ndarray, plan=None, run=None) -> Refined:
    """The detector's stage for N detections (arguments as :func:`~sc_ros.data.crops.inputs`;
    ``plan``, ``run`` as :func:`predict`); boxes unchanged unless ``cfg.boxes``. The refined
    boxes are not clipped: the caller clips them to its image."""
    box_left = np.asarray(box_left, np.float64).reshape(-1, 4)
    box_right = np.asarray(box_right, np.float64).reshape(-1, 4)
    if len(box_left) == 0:
        empty = np.zeros((0, len(model.cfg.classes))) if model.cfg.classify else None
        return Refined(np.asarray(dims, np.float64).reshape(0, 3), box_left, box_right, empty)
    crops, scal = inputs(left, right, fx, fy, baseline, box_left, box_right, alpha, dims)
    corr = predict(model, crops, scal, plan=plan, run=run)
    out_dims = decode(dims, corr[:, :3], model.cfg)
    if model.cfg.boxes:
        box_left, box_right = decode_boxes(box_left, box_right, corr[:, model.cfg.box_slice])
    return Refined(out_dims, box_left, box_right, class_probabilities(corr, model.cfg))
