"""Keypoint feature pyramid (KFPN) neck in the manner of RTM3D.

A top-down FPN (1x1 laterals, upsample-and-add, 3x3 smoothing) gives 128-channel maps at
strides 4, 8, 16, 32. KFPN then brings every level to stride 4 (bilinear upsampling) and
fuses them with learned soft weights: a 1x1 conv per level scores each pixel, a softmax
over the levels turns the scores into per-pixel scale weights (RTM3D: "generate the soft
weight via softmax to get the importance of each scale"), and the output is the weighted
sum. The weights are learned per scale and per pixel; with constant scores the fusion is
the plain mean of the levels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def conv_bn_relu(cin: int, cout: int, k: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, 1, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


def upsample_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=False)


class KFPN(nn.Module):
    """Fuse ResNet levels (strides 4..32, channels ``in_channels``) into one stride-4 map."""

    def __init__(self, in_channels: tuple[int, ...] = (64, 128, 256, 512), out_channels: int = 128) -> None:
        super().__init__()
        self.lateral = nn.ModuleList(nn.Conv2d(c, out_channels, 1) for c in in_channels)
        self.smooth = nn.ModuleList(conv_bn_relu(out_channels, out_channels) for _ in in_channels)
        self.score = nn.ModuleList(nn.Conv2d(out_channels, 1, 1) for _ in in_channels)

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        # Top-down pathway, coarsest level first.
        tops: list[torch.Tensor] = []
        p = None
        for i in range(len(feats) - 1, -1, -1):
            lat = self.lateral[i](feats[i])
            p = lat if p is None else lat + upsample_to(p, lat)
            tops.append(p)
        tops.reverse()  # tops[0] is stride 4
        levels = [self.smooth[i](t) for i, t in enumerate(tops)]
        ref = levels[0]
        up = [levels[0]] + [upsample_to(lv, ref) for lv in levels[1:]]
        scores = torch.cat([self.score[i](u) for i, u in enumerate(up)], dim=1)  # (N, L, H, W)
        weights = torch.softmax(scores, dim=1)
        out = up[0] * weights[:, 0:1]
        for i in range(1, len(up)):  # fused multiply-add: 4 passes over the maps instead of 7
            out = torch.addcmul(out, up[i], weights[:, i : i + 1])
        return out
