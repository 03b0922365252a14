"""State-dict comparison shared by strict checkpoint and pretrained-weight loading."""

from __future__ import annotations


def state_mismatch(own: dict, state: dict) -> str | None:
    """None if ``state`` has exactly ``own``'s keys and shapes, else a description listing the
    missing, unexpected and mis-shaped keys."""
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shape = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if not (missing or unexpected or shape):
        return None
    parts = []
    if missing:
        parts.append(f"missing keys {missing}")
    if unexpected:
        parts.append(f"unexpected keys {unexpected}")
    if shape:
        parts.append(f"shape mismatch {[(k, tuple(state[k].shape), tuple(own[k].shape)) for k in shape]}")
    return "; ".join(parts)
