"""The optimizer both trainers use."""

from __future__ import annotations

import torch


def adamw(params, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """AdamW, fused where torch has a fused kernel for the parameters' device (CPU, CUDA).

    Why: the per-tensor loop of the default implementation costs about 1 s per step for the
    ResNet-18 network on 2 CPU cores (measured 1040 ms vs 170-350 ms fused, 2026-12-19), a
    fifth of a small training step. The update rule is the same; the last bits may differ.
    """
    params = list(params)
    fusable = all(p.device.type in ("cpu", "cuda") and p.dtype in (torch.float32, torch.float64) for p in params)
    try:
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, fused=fusable or None)
    except (RuntimeError, TypeError):  # a torch without the fused kernel for this device
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)
