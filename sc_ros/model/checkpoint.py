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
    for key in ("model", "model_config"):
        if key not in ckpt:
            raise CheckpointError(f"{path}: field {key!r} missing")
    return ckpt


def load_state_strict(model: torch.nn.Module, state: dict, where: str = "checkpoint") -> None:
    """``load_state_dict(strict=True)`` with an error listing every missing/unexpected/mis-shaped key."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shape = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if missing or unexpected or shape:
        parts = []
        if missing:
            parts.append(f"missing keys {missing}")
        if unexpected:
            parts.append(f"unexpected keys {unexpected}")
        if shape:
            parts.append("shape mismatch " + str([(k, tuple(state[k].shape), tuple(own[k].shape)) for k in shape]))
        raise CheckpointError(f"{where}: does not match the network: " + "; ".join(parts))
    model.load_state_dict(state, strict=True)


def load_model(path: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[StereoCenterNet, dict]:
    """Rebuild the network from a checkpoint, load its weights strictly, eval mode.

    Returns ``(model, meta)`` with meta keys: ``config`` (:class:`ModelConfig`),
    ``class_names``, ``class_priors`` (name -> (L, W, H)), ``center_threshold``,
    ``vertex_threshold``, ``step``, ``epoch``, ``train_config``, ``revision``.
    """
    ckpt = read_checkpoint(path)
    try:
        cfg = ModelConfig.from_dict(dict(ckpt["model_config"]))
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: model_config: {e}") from e
    model = StereoCenterNet(cfg)
    load_state_strict(model, ckpt["model"], where=str(path))
    model.to(device).eval()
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
    }
    return model, meta
