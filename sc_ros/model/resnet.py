"""ResNet-18 trunk with torchvision-compatible parameter names.

torchvision is not available on this machine kind (PyPI's wheel is CUDA-linked and does
not import beside the CPU torch), so the trunk is written here. Parameter and buffer names
follow torchvision's ``resnet18`` exactly (``conv1``, ``bn1``, ``layer1.0.conv1``, ...,
``layer2.0.downsample.0``), without the classifier ``fc``, so a user's local ImageNet
``resnet18-*.pth`` loads strictly through :func:`load_pretrained`. Nothing is downloaded.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from .state import state_mismatch


class BasicBlock(nn.Module):
    """Two 3x3 convs with a residual connection (ResNet v1.5 layout as torchvision)."""

    def __init__(self, inplanes: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(inplanes, planes, 1, stride, bias=False), nn.BatchNorm2d(planes)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18(nn.Module):
    """ResNet-18 without the classifier; returns the stride 4, 8, 16, 32 feature maps.

    Channels 64, 128, 256, 512. Input: normalised RGB, (N, 3, H, W).
    """

    channels = (64, 128, 256, 512)

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        layers = []
        inplanes = 64
        for i, planes in enumerate(self.channels):
            stride = 1 if i == 0 else 2
            layers.append(nn.Sequential(BasicBlock(inplanes, planes, stride), BasicBlock(planes, planes)))
            inplanes = planes
        self.layer1, self.layer2, self.layer3, self.layer4 = layers
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        c2 = self.layer1(x)
        c3 = self.layer2(c2)
        c4 = self.layer3(c3)
        c5 = self.layer4(c4)
        return [c2, c3, c4, c5]


class PretrainedError(ValueError):
    """A pretrained weight file that does not match the trunk (lists the keys)."""


def load_pretrained(module: nn.Module, path: str | Path, ignore_prefixes: tuple[str, ...] = ("fc.",)) -> None:
    """Strictly load an ImageNet state dict from a local file into ``module``.

    Keys starting with one of ``ignore_prefixes`` (the classifier) are dropped first; any
    other missing or unexpected key, or a shape mismatch, raises :class:`PretrainedError`
    listing the offending keys. Accepts a bare state dict or one wrapped in
    ``{"state_dict": ...}``.
    """
    path = Path(path)
    if not path.is_file():
        raise PretrainedError(f"{path}: pretrained weight file not found")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    state = {k.removeprefix("module."): v for k, v in state.items()}
    state = {k: v for k, v in state.items() if not k.startswith(ignore_prefixes)}
    problem = state_mismatch(module.state_dict(), state)
    if problem:
        raise PretrainedError(f"{path}: does not match the {type(module).__name__} trunk: {problem}")
    module.load_state_dict(state, strict=True)
