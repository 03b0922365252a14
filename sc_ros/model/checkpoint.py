"""Checkpoints: one dict holding everything needed to run or resume a model.

Layout (``torch.save`` of a plain dict, format ``FORMAT``):

- ``format``: "sc_ros.stereo_centernet/1"
- ``model``: the network's state dict; ``model_config``: :meth:`ModelConfig.to_dict`
  (backbone, heads switches, input size, class names, class priors BY NAME, decode
  thresholds)
- ``class_names``, ``class_priors``: copies of the above for readers that want only these
- ``loss``: the loss module's state (learned log-variances)
- ``optimizer``, ``scheduler``, ``step``, ``epoch``, ``rng`` (python, numpy, torch, cuda):
  for exact resume
- ``train_config``: the full training config as run; ``revision``: ``git rev-parse HEAD``
  of the source tree (plus "-dirty" when it had local changes), or "unknown"
- ``dims_refiner`` (optional, added by ``sc-ros train-refiner``): ``config``
  (:class:`~sc_ros.model.refiner.RefinerConfig` dict), ``state`` (its float32 state dict) and
  ``trained`` (how it was trained and what it measured); or a list of such entries on
  disjoint classes (``RefinerConfig.classes``), each applied to its own classes (the shipped
  model: the Car refiner trained on the KITTI camera for cars, a three-class one for the rest)

Release checkpoints (``save_release``, what ``models/`` ships) hold ``model_int8`` instead of
``model``: every conv/linear weight with at least ``min_numel`` elements stored as int8 with
one float32 scale per output channel (symmetric, scale = max|w| / 127), everything else
float32; no optimiser state. ``read_checkpoint`` expands them back to a float32 ``model``,
so the rest of the code sees one format. The shipped model's accuracy is measured on the
released (quantised) file itself.

Files are written to a temporary name and renamed, so no half-written checkpoint exists.
Loading is strict: a state dict that does not match the rebuilt network raises
:class:`CheckpointError` listing the missing and unexpected keys.
"""

from __future__ import annotations

import os
import random
import subprocess
from pathlib import Path

import numpy as np
import torch

from .config import ModelConfig
from .network import StereoCenterNet
from .state import state_mismatch

FORMAT = "sc_ros.stereo_centernet/1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used (the message names the file and the problem)."""


def source_revision() -> str:
    """``git rev-parse HEAD`` of the source tree, "-dirty" if it has local changes; else "unknown"."""
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def rng_state() -> dict:
    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _unwrap(model: torch.nn.Module) -> torch.nn.Module:
    return model.module if hasattr(model, "module") else model


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, cfg: ModelConfig, *, optimizer=None,
                    scheduler=None, loss=None, step: int = 0, epoch: int = 0, train_config: dict | None = None,
                    revision: str | None = None, extra: dict | None = None) -> Path:
    """Write a checkpoint atomically (temp file + rename); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in _unwrap(model).state_dict().items()}
    ckpt = {
        "format": FORMAT,
        "model": state,
        "model_config": cfg.to_dict(),
        "class_names": list(cfg.class_names),
        "class_priors": {k: list(v) for k, v in cfg.class_priors.items()},
        "loss": loss.state_dict() if loss is not None else None,
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "scheduler": scheduler.state_dict() if scheduler is not None else None,
        "step": int(step),
        "epoch": int(epoch),
        "rng": rng_state(),
        "train_config": train_config or {},
        "revision": revision if revision is not None else source_revision(),
    }
    if extra:
        ckpt.update(extra)
    return write_checkpoint(path, ckpt)


def write_checkpoint(path: str | os.PathLike, ckpt: dict) -> Path:
    """``torch.save`` of a checkpoint dict to a temporary name, then renamed: never half-written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    torch.save(ckpt, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | os.PathLike) -> dict:
    """Load the raw checkpoint dict (CPU tensors) and check its format."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        # Our own files hold numpy RNG state and plain containers; weights_only=False is
        # needed for them. Only load checkpoints you trust (as with any pickle).
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unpickling failure is "not a checkpoint"
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        got = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path}: not a Stereo CenterNet checkpoint (format {got!r}, expected {FORMAT!r})")
    if "model_int8" in ckpt and "model" not in ckpt:
        ckpt["model"] = expand_int8_state(ckpt.pop("model_int8"))
    for key in ("model", "model_config"):
        if key not in ckpt:
            raise CheckpointError(f"{path}: field {key!r} missing")
    return ckpt


def load_state_strict(model: torch.nn.Module, state: dict, where: str = "checkpoint") -> None:
    """``load_state_dict(strict=True)`` with an error listing every missing/unexpected/mis-shaped key."""
    problem = state_mismatch(model.state_dict(), state)
    if problem:
        raise CheckpointError(f"{where}: does not match the network: {problem}")
    model.load_state_dict(state, strict=True)


PER_CLASS_HEADS = ("hm", "hm_r")  # heads with one output channel per class (ModelConfig.head_spec)


def adapt_class_channels(state: dict, old_names, new_names) -> dict:
    """A copy of ``state`` for a network whose classes are ``new_names`` (fine-tuning a model
    onto more, fewer or reordered classes, ``train.init``).

    The per-class output layers (``heads.out.<hm|hm_r>.weight/bias``) are rebuilt channel by
    channel by class *name*: a class the old network has keeps its channel; a new class starts
    as a copy of the first old class's channel (a trained "object centre" detector that the
    fine-tuning then separates by class, rather than a blank channel that must first learn what
    an object is). Every other tensor is class-agnostic and kept as it is."""
    old_names, new_names = list(old_names), list(new_names)
    if not old_names:
        raise ValueError("adapt_class_channels: the old network has no classes")
    out = dict(state)
    src = [old_names.index(n) if n in old_names else 0 for n in new_names]
    for head in PER_CLASS_HEADS:
        for part in ("weight", "bias"):
            key = f"heads.out.{head}.{part}"
            if key in state:
                t = state[key]
                if t.shape[0] != len(old_names):
                    raise ValueError(f"{key}: {t.shape[0]} channels for {len(old_names)} classes {old_names}")
                out[key] = t[src].clone()
    return out


def load_model(path: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[StereoCenterNet, dict]:
    """Rebuild the network from a checkpoint, load its weights strictly, eval mode.

    Returns ``(model, meta)`` with meta keys: ``config`` (:class:`ModelConfig`),
    ``class_names``, ``class_priors`` (name -> (L, W, H)), ``center_threshold``,
    ``vertex_threshold``, ``step``, ``epoch``, ``train_config``, ``revision``,
    ``dims_refiner`` (the :class:`~sc_ros.model.refiner.DimsRefiner` in eval mode, or None),
    ``dims_refiners`` (all of them, a list: a checkpoint may carry one per group of classes).
    """
    ckpt = read_checkpoint(path)
    try:
        cfg = ModelConfig.from_dict(dict(ckpt["model_config"]))
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: model_config: {e}") from e
    model = StereoCenterNet(cfg)
    load_state_strict(model, ckpt["model"], where=str(path))
    model.to(device).eval()
    refiners = _load_refiners(ckpt.get("dims_refiner"), path)
    meta = {
        "config": cfg,
        "class_names": cfg.class_names,
        "class_priors": dict(cfg.class_priors),
        "center_threshold": cfg.center_threshold,
        "vertex_threshold": cfg.vertex_threshold,
        "step": ckpt.get("step", 0),
        "epoch": ckpt.get("epoch", 0),
        "train_config": ckpt.get("train_config", {}),
        "revision": ckpt.get("revision", "unknown"),
        "dims_refiner": refiners[0] if refiners else None,
        "dims_refiners": refiners,
    }
    return model, meta


def _load_refiners(entry, path) -> list:
    """The checkpoint's refiners (``dims_refiner``: one entry or a list), eval mode; their
    classes must not overlap (each detection gets at most one)."""
    if not entry:
        return []
    from .refiner import DimsRefiner, RefinerConfig

    out, seen = [], {}
    for i, r in enumerate(entry if isinstance(entry, (list, tuple)) else [entry]):
        where = f"{path}: dims_refiner" + (f"[{i}]" if isinstance(entry, (list, tuple)) else "")
        try:
            refiner = DimsRefiner(RefinerConfig.from_dict(dict(r["config"])))
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{where}: {e}") from e
        for c in refiner.cfg.classes:
            if c in seen:
                raise CheckpointError(f"{where}: class {c!r} already has refiner [{seen[c]}]")
            seen[c] = i
        load_state_strict(refiner, r["state"], where=where)
        out.append(refiner.eval())
    return out


def pack_int8_state(state: dict, min_numel: int = 4096) -> dict:
    """State dict -> {name: tensor | {"q": int8, "scale": float32 per output channel}}."""
    out = {}
    for k, v in state.items():
        if v.is_floating_point() and v.dim() >= 2 and v.numel() >= min_numel:
            w = v.detach().float()
            scale = w.abs().amax(dim=tuple(range(1, w.dim())), keepdim=True).clamp(min=1e-12) / 127.0
            out[k] = {"q": torch.round(w / scale).clamp(-127, 127).to(torch.int8), "scale": scale}
        else:
            out[k] = v.detach().clone()
    return out


def expand_int8_state(packed: dict) -> dict:
    """Inverse of :func:`pack_int8_state` (float32 weights)."""
    return {k: (v["q"].float() * v["scale"]) if isinstance(v, dict) else v for k, v in packed.items()}


def save_release(src: str | os.PathLike, dst: str | os.PathLike, min_numel: int = 4096) -> Path:
    """Write the small inference checkpoint of ``src``: int8 weights, no optimiser/RNG state."""
    ck = read_checkpoint(src)
    keep = {k: ck[k] for k in ("format", "model_config", "class_names", "class_priors", "step", "epoch",
                               "train_config", "revision", "dims_refiner") if k in ck}
    keep["model_int8"] = pack_int8_state(ck["model"], min_numel)
    keep["released_from"] = Path(src).name
    return write_checkpoint(dst, keep)
