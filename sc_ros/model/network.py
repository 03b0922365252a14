"""Stereo CenterNet: weight-shared backbone over both images, stereo fusion, 10 heads.

Forward contract (what the pipeline and the exporter rely on):

- inputs ``left``, ``right``: float tensors (B, 3, H, W), RGB, values 0..255 (uint8 images
  converted to float; the ImageNet normalisation is done inside the network), H and W the
  configured input size (multiples of 32);
- one backbone pass over the 2B batch ``cat([left, right])`` (shared weights, shared
  BatchNorm statistics), output stride R = 4;
- left and right feature maps concatenated along channels, then 1x1 conv + BN + ReLU back
  to the backbone width (128 for ResNet-18 + KFPN, 256 for DLA-34);
- heads on the fused map; returns a dict of RAW head maps (B, C_head, H/4, W/4). Apply
  :func:`sc_ros.model.heads.activate` before decoding.

The right image reaches every head only through the fusion conv; a test checks that the
L-R distance and right-width outputs really depend on the right image.
"""

from __future__ import annotations

import torch
from torch import nn

from .config import ModelConfig
from .heads import Heads
from .kfpn import KFPN
from .resnet import ResNet18, load_pretrained

IMAGENET_MEAN = (0.485 * 255, 0.456 * 255, 0.406 * 255)
IMAGENET_STD = (0.229 * 255, 0.224 * 255, 0.225 * 255)


class ResNetKFPN(nn.Module):
    """ResNet-18 trunk + KFPN neck -> 128 channels at stride 4."""

    out_channels = 128

    def __init__(self) -> None:
        super().__init__()
        self.trunk = ResNet18()
        self.neck = KFPN(ResNet18.channels, self.out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.neck(self.trunk(x))

    def load_pretrained(self, path: str) -> None:
        load_pretrained(self.trunk, path)


def build_backbone(name: str) -> nn.Module:
    if name == "resnet18":
        return ResNetKFPN()
    if name == "dla34":
        from .dla import DLASeg

        return DLASeg()
    raise ValueError(f"backbone: unknown {name!r}")


def _check_inputs(left: torch.Tensor, right: torch.Tensor) -> None:
    if left.shape != right.shape:
        raise ValueError(f"left and right inputs differ in shape: {tuple(left.shape)} vs {tuple(right.shape)}")
    if left.dim() != 4 or left.shape[1] != 3:
        raise ValueError(f"inputs must be (B, 3, H, W), got {tuple(left.shape)}")
    h, w = left.shape[-2:]
    if h % 32 or w % 32:
        raise ValueError(f"input size {w}x{h} must be a multiple of 32 in both directions")


class StereoCenterNet(nn.Module):
    """The whole network; see the module docstring for the forward contract."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = build_backbone(cfg.backbone)
        ch = cfg.backbone_channels
        self.fuse = nn.Sequential(
            nn.Conv2d(2 * self.backbone.out_channels, ch, 1, bias=False), nn.BatchNorm2d(ch), nn.ReLU(inplace=True)
        )
        self.heads = Heads(ch, cfg.head_width, cfg.head_spec())
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def features(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """The fused stereo feature map (B, C, H/4, W/4)."""
        if not torch.jit.is_tracing():  # shape checks would be baked into an exported graph
            _check_inputs(left, right)
        b = left.shape[0]
        x = torch.cat([left, right], dim=0)
        x = (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)
        f = self.backbone(x)
        return self.fuse(torch.cat([f[:b], f[b:]], dim=1))

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.heads(self.features(left, right))

    def load_pretrained(self, path: str) -> None:
        """ImageNet initialisation of the trunk from a local file (strict, see resnet.py)."""
        self.backbone.load_pretrained(path)


def images_to_tensor(images, device: torch.device | str = "cpu") -> torch.Tensor:
    """uint8 HxWx3 RGB numpy images (a list, or an (N, H, W, 3) array) -> float (N, 3, H, W) 0..255."""
    import numpy as np

    arr = np.ascontiguousarray(np.stack(list(images)) if not isinstance(images, np.ndarray) else images)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[-1] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"images must be uint8 (N,) H x W x 3 RGB, got {arr.dtype} {arr.shape}")
    return torch.from_numpy(arr).to(device).permute(0, 3, 1, 2).float()
