"""Modulated deformable convolution (DCNv2), written in plain torch.

Why not torchvision's ``deform_conv2d``: torchvision does not import on this machine kind,
and its CPU kernel is single-threaded, fp32-only and 20-70x slower than a 3x3 conv of the
same shape. This version is built from ops that are multi-threaded, autocast/bf16 capable
and ONNX-exportable (GridSample, opset >= 16):

1. a plain conv predicts, per output pixel, 2 offsets and 1 mask logit for each of the
   k*k taps (CenterNet's DCN layout: channels [dy-part | dx-part | mask] chunked in three;
   here explicitly ``offset_y`` (k*k), ``offset_x`` (k*k), ``mask`` (k*k));
2. the input is sampled bilinearly at p0 + p_k + delta_p_k for every tap k (one
   ``grid_sample`` over all taps, zeros outside the image, matching DCNv2 which treats
   samples outside as 0), multiplied by sigmoid(mask);
3. one matrix multiply with the (out, in * k * k) weight gives the output.

With zero offsets and unit mask it equals a plain conv of the same weight (tested). The
offset conv starts at zero (offsets 0, mask 0.5) as in DCNv2.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def deform_conv2d(x: torch.Tensor, offset_y: torch.Tensor, offset_x: torch.Tensor, mask: torch.Tensor,
                  weight: torch.Tensor, bias: torch.Tensor | None = None, stride: int = 1, padding: int = 1,
                  dilation: int = 1) -> torch.Tensor:
    """Modulated deformable conv.

    x (N, C, H, W); offset_y, offset_x, mask (N, K, Ho, Wo) with K = kh * kw taps in
    row-major order (tap k = (i, j) -> k = i * kw + j), offsets in input pixels, mask
    already in [0, 1]; weight (O, C, kh, kw). Returns (N, O, Ho, Wo).
    """
    n, c, h, w = x.shape
    o, _, kh, kw = weight.shape
    k = kh * kw
    ho, wo = offset_y.shape[-2:]
    dt = x.dtype
    dev = x.device
    # Regular sampling positions p0 + p_k (input pixel coordinates), shape (K, Ho, Wo).
    ky = torch.arange(kh, device=dev, dtype=dt).repeat_interleave(kw) * dilation
    kx = torch.arange(kw, device=dev, dtype=dt).repeat(kh) * dilation
    oy = torch.arange(ho, device=dev, dtype=dt) * stride - padding
    ox = torch.arange(wo, device=dev, dtype=dt) * stride - padding
    py = ky.view(k, 1, 1) + oy.view(1, ho, 1) + offset_y.to(dt)  # (N, K, Ho, Wo)
    px = kx.view(k, 1, 1) + ox.view(1, 1, wo) + offset_x.to(dt)
    # grid_sample with align_corners=False maps pixel u to (2u + 1) / W - 1.
    gx = (2 * px + 1) / w - 1
    gy = (2 * py + 1) / h - 1
    grid = torch.stack([gx, gy], dim=-1).reshape(n, k * ho, wo, 2)
    cols = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    cols = cols.reshape(n, c, k, ho, wo) * mask.to(cols.dtype).unsqueeze(1)
    # (N, C*K, Ho*Wo) with index c * K + k, matching weight.reshape(O, C * K).
    cols = cols.reshape(n, c * k, ho * wo)
    out = torch.matmul(weight.reshape(o, c * k).to(cols.dtype), cols).reshape(n, o, ho, wo)
    if bias is not None:
        out = out + bias.to(out.dtype).view(1, o, 1, 1)
    return out


class ModulatedDeformConv2d(nn.Module):
    """DCNv2 layer: offsets and mask from a 3x3 conv on the input, then :func:`deform_conv2d`."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1,
                 padding: int = 1, dilation: int = 1, bias: bool = True) -> None:
        super().__init__()
        self.stride, self.padding, self.dilation = stride, padding, dilation
        self.kernel_size = kernel_size
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, kernel_size, kernel_size))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        k = kernel_size * kernel_size
        self.conv_offset_mask = nn.Conv2d(in_channels, 3 * k, kernel_size, stride, padding, dilation, bias=True)
        nn.init.kaiming_uniform_(self.weight, a=5 ** 0.5)
        nn.init.zeros_(self.conv_offset_mask.weight)
        nn.init.zeros_(self.conv_offset_mask.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        om = self.conv_offset_mask(x)
        oy, ox, m = torch.chunk(om, 3, dim=1)
        return deform_conv2d(x, oy, ox, torch.sigmoid(m), self.weight, self.bias, self.stride, self.padding,
                             self.dilation)

