"""The output heads: each a 3x3 conv + ReLU + 1x1 conv on the fused stereo feature map.

All heads read the same input, so their ten 3x3 convs are computed as ONE conv with
``len(heads) * width`` output channels (mathematically the same as separate convs: the
output channels of a conv are independent) followed by a ReLU, and each head's 1x1 conv
reads its own slice. One large matrix multiply keeps the CPU's matrix units busier than
ten small ones. Raw outputs are returned; :func:`activate` applies the output transforms.
"""

from __future__ import annotations

import math

import torch
from torch import nn

HEATMAP_HEADS = ("hm", "vhm", "hm_r")
HEATMAP_PRIOR = 0.1  # initial heatmap probability: bias = -log((1 - p) / p) = -log(9)
SIGMOID_EPS = 1e-4


class Heads(nn.Module):
    """``spec`` maps head name -> output channels; ``width`` is each head's hidden width."""

    def __init__(self, in_channels: int, width: int, spec: dict[str, int]) -> None:
        super().__init__()
        self.names = tuple(spec)
        self.width = width
        self.hidden = nn.Conv2d(in_channels, width * len(spec), 3, 1, 1)
        self.relu = nn.ReLU(inplace=True)
        self.out = nn.ModuleDict({n: nn.Conv2d(width, c, 1) for n, c in spec.items()})
        for name, conv in self.out.items():
            if name in HEATMAP_HEADS:
                nn.init.constant_(conv.bias, -math.log((1 - HEATMAP_PRIOR) / HEATMAP_PRIOR))
            else:
                nn.init.zeros_(conv.bias)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        h = self.relu(self.hidden(x))
        # split (not per-head slicing): its backward is one concatenation, where ten slice
        # backwards would each zero-fill and add a full-size gradient (measured 35 % of a step).
        parts = torch.split(h, self.width, dim=1)
        return {n: self.out[n](p) for n, p in zip(self.names, parts)}


def inverse_sigmoid_transform(x: torch.Tensor) -> torch.Tensor:
    """``1 / sigmoid(x) - 1`` (= exp(-x)), with sigmoid clamped to >= 1e-4 for stability."""
    return 1.0 / torch.sigmoid(x).clamp(min=SIGMOID_EPS) - 1.0


def activate(raw: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Apply the output transforms in float32.

    Heatmaps -> sigmoid probabilities (clamped to [1e-4, 1 - 1e-4] as CenterNet);
    ``wr`` (right width, output-map pixels) and ``depth`` (metres) -> ``1/sigmoid(x) - 1``;
    the rest unchanged.
    """
    out = {}
    for name, t in raw.items():
        t = t.float()
        if name in HEATMAP_HEADS:
            t = torch.sigmoid(t).clamp(SIGMOID_EPS, 1 - SIGMOID_EPS)
        elif name in ("wr", "depth"):
            t = inverse_sigmoid_transform(t)
        out[name] = t
    return out
