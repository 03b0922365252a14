"""``sc-ros average``: the weighted mean of several checkpoints of one network (a "model soup").

Two fine-tunes of one network from the same starting weights usually lie in one basin of the
loss, so the mean of their weights is itself a good network and often better than either
(Wortsman et al. 2022, "Model soups"). Here it combined stage 5 (Car-strong) and stage 6 (a
class mix that helped pedestrians and cyclists, but cost cars), scored and not shipped
(models/README.md, "Stage 6 + stage 5 average").

Every floating-point tensor of the state dict (weights and batch-norm running statistics) is
averaged with the given weights (normalised to sum 1); integer tensors (batch-norm counters)
are taken from the first checkpoint. Inputs may be training checkpoints or int8 release files
(expanded to float first). The output is a float checkpoint with the first input's metadata
(model config, classes, priors, refiners if any), no optimiser state, and the sources and
weights under ``averaged_from``; release it with ``save_release`` as any training checkpoint.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from sc_ros.model.checkpoint import CheckpointError, read_checkpoint, write_checkpoint
from sc_ros.model.config import ModelConfig

# metadata carried from the first input; training state (optimiser, RNG, loss) is not
_KEEP = ("format", "model_config", "class_names", "class_priors", "step", "epoch", "train_config", "revision",
         "dims_refiner")


def average_checkpoints(srcs: list[str | os.PathLike], weights: list[float] | None, dst: str | os.PathLike) -> Path:
    """Write the weighted mean of the networks in ``srcs`` to ``dst`` (atomically). Raises
    CheckpointError naming the file and tensor for a different model config, a missing or extra
    tensor or a shape mismatch, and ValueError for weights that do not fit."""
    if len(srcs) < 2:
        raise ValueError("average needs at least two checkpoints")
    weights = [1.0] * len(srcs) if weights is None else [float(w) for w in weights]
    if len(weights) != len(srcs):
        raise ValueError(f"{len(weights)} weights for {len(srcs)} checkpoints")
    if any(w < 0 for w in weights) or sum(weights) <= 0:
        raise ValueError(f"weights must be >= 0 with a positive sum, got {weights}")
    total = sum(weights)
    weights = [w / total for w in weights]
    cks = [read_checkpoint(s) for s in srcs]
    first = cks[0]
    # compared as parsed configs: a file written before a field existed stores no entry for it,
    # which means the field's default (e.g. no ``class_thresholds`` = {})
    cfg0 = ModelConfig.from_dict(first["model_config"]).to_dict()
    for src, ck in zip(srcs[1:], cks[1:]):
        cfg = ModelConfig.from_dict(ck["model_config"]).to_dict()
        if cfg != cfg0:
            diff = sorted(k for k in set(cfg) | set(cfg0) if cfg.get(k) != cfg0.get(k))
            raise CheckpointError(f"{src}: model config differs from {srcs[0]}'s in {', '.join(diff)}")
        missing = sorted(set(first["model"]) ^ set(ck["model"]))
        if missing:
            raise CheckpointError(f"{src}: tensor {missing[0]!r} is in only one of it and {srcs[0]}")
        for k, v in first["model"].items():
            if ck["model"][k].shape != v.shape:
                raise CheckpointError(f"{src}: tensor {k!r} has shape {tuple(ck['model'][k].shape)}, "
                                      f"{srcs[0]} {tuple(v.shape)}")
    state = {}
    for k, v in first["model"].items():
        if v.is_floating_point():
            acc = sum(w * ck["model"][k].double() for w, ck in zip(weights, cks))
            state[k] = acc.to(v.dtype)
        else:
            state[k] = v.clone()
    out = {k: first[k] for k in _KEEP if k in first}
    out["model"] = state
    out["averaged_from"] = [{"path": str(s), "weight": w} for s, w in zip(srcs, weights)]
    return write_checkpoint(dst, out)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Weighted mean of the weights of several checkpoints of one network (training checkpoints "
                     "or int8 releases); metadata from the first.")
    p.add_argument("checkpoints", nargs="+", metavar="CKPT")
    p.add_argument("--weights", default=None, metavar="W,W,...", help="one weight per checkpoint (default equal)")
    p.add_argument("--out", required=True, metavar="FILE", help="the averaged (float) checkpoint")


def run(args: argparse.Namespace) -> int:
    try:
        weights = [float(w) for w in args.weights.split(",")] if args.weights else None
        path = average_checkpoints(args.checkpoints, weights, args.out)
    except (ValueError, CheckpointError) as e:
        print(f"sc-ros average: error: {e}", file=sys.stderr)
        return 2
    print(f"averaged {len(args.checkpoints)} checkpoints -> {path}")
    return 0
