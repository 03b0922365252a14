"""DLA-34 with deformable up-path aggregation (CenterNet's "DLA-34 + DCN"), 64 ch at stride 4.

Structure as in Yu et al. (Deep Layer Aggregation) and CenterNet's ``pose_dla_dcn``:
levels [1, 1, 1, 2, 2, 1], channels [16, 32, 64, 128, 256, 512], BasicBlock trees with
root aggregation nodes; the up path (DLAUp + IDAUp over levels 2..5) replaces every
aggregation (projection and node) conv by a 3x3 modulated deformable conv (DCNv2, see
:mod:`sc_ros.model.dcn`) + BN + ReLU, with learnable depthwise transposed convs
initialised to bilinear upsampling. Trunk parameter names follow the public DLA-34
ImageNet weights (``base_layer``, ``level0`` .. ``level5``, ``fc`` excluded), so a local
copy loads strictly through ``--pretrained``.

The paper's DLA-34 variant outputs 256 channels: the 64-channel stride-4 map of each image
is concatenated over left/right (128) and the network's 1x1 fusion conv maps it to 256.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .dcn import ModulatedDeformConv2d
from .resnet import load_pretrained

DLA34_LEVELS = (1, 1, 1, 2, 2, 1)
DLA34_CHANNELS = (16, 32, 64, 128, 256, 512)


class BasicBlock(nn.Module):
    def __init__(self, inplanes: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)

    def forward(self, x: torch.Tensor, residual: torch.Tensor | None = None) -> torch.Tensor:
        residual = x if residual is None else residual
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + residual)


class Root(nn.Module):
    """Aggregation node: 1x1 conv over the concatenated children + BN + ReLU."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 1, 1, 0, bias=False)
        self.bn = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        return self.relu(self.bn(self.conv(torch.cat(xs, 1))))


class Tree(nn.Module):
    def __init__(self, levels: int, in_channels: int, out_channels: int, stride: int = 1,
                 level_root: bool = False, root_dim: int = 0) -> None:
        super().__init__()
        if root_dim == 0:
            root_dim = 2 * out_channels
        if level_root:
            root_dim += in_channels
        if levels == 1:
            self.tree1 = BasicBlock(in_channels, out_channels, stride)
            self.tree2 = BasicBlock(out_channels, out_channels, 1)
            self.root = Root(root_dim, out_channels)
        else:
            self.tree1 = Tree(levels - 1, in_channels, out_channels, stride, root_dim=0)
            self.tree2 = Tree(levels - 1, out_channels, out_channels, root_dim=root_dim + out_channels)
        self.level_root = level_root
        self.levels = levels
        self.downsample = nn.MaxPool2d(stride, stride=stride) if stride > 1 else None
        self.project = None
        if in_channels != out_channels:
            self.project = nn.Sequential(nn.Conv2d(in_channels, out_channels, 1, 1, bias=False),
                                         nn.BatchNorm2d(out_channels))

    def forward(self, x: torch.Tensor, residual: torch.Tensor | None = None,
                children: list[torch.Tensor] | None = None) -> torch.Tensor:
        children = [] if children is None else children
        bottom = self.downsample(x) if self.downsample is not None else x
        residual = self.project(bottom) if self.project is not None else bottom
        if self.level_root:
            children.append(bottom)
        x1 = self.tree1(x, residual)
        if self.levels == 1:
            x2 = self.tree2(x1)
            return self.root(x2, x1, *children)
        children.append(x1)
        return self.tree2(x1, children=children)


def _conv_level(cin: int, cout: int, convs: int, stride: int = 1) -> nn.Sequential:
    mods = []
    for i in range(convs):
        mods += [nn.Conv2d(cin, cout, 3, stride if i == 0 else 1, 1, bias=False), nn.BatchNorm2d(cout),
                 nn.ReLU(inplace=True)]
        cin = cout
    return nn.Sequential(*mods)


class DLA34(nn.Module):
    """The DLA-34 trunk; returns the 6 level outputs (strides 1, 2, 4, 8, 16, 32)."""

    def __init__(self) -> None:
        super().__init__()
        lv, ch = DLA34_LEVELS, DLA34_CHANNELS
        self.channels = ch
        self.base_layer = nn.Sequential(nn.Conv2d(3, ch[0], 7, 1, 3, bias=False), nn.BatchNorm2d(ch[0]),
                                        nn.ReLU(inplace=True))
        self.level0 = _conv_level(ch[0], ch[0], lv[0])
        self.level1 = _conv_level(ch[0], ch[1], lv[1], stride=2)
        self.level2 = Tree(lv[2], ch[1], ch[2], 2, level_root=False)
        self.level3 = Tree(lv[3], ch[2], ch[3], 2, level_root=True)
        self.level4 = Tree(lv[4], ch[3], ch[4], 2, level_root=True)
        self.level5 = Tree(lv[5], ch[4], ch[5], 2, level_root=True)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.normal_(m.weight, 0, math.sqrt(2.0 / (m.kernel_size[0] * m.kernel_size[1] * m.out_channels)))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.base_layer(x)
        out = []
        for i in range(6):
            x = getattr(self, f"level{i}")(x)
            out.append(x)
        return out


class DeformConvBlock(nn.Module):
    """3x3 DCNv2 + BN + ReLU (CenterNet's ``DeformConv``)."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv = ModulatedDeformConv2d(cin, cout, 3, 1, 1)
        self.actf = nn.Sequential(nn.BatchNorm2d(cout), nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.actf(self.conv(x))


def _bilinear_up(channels: int, f: int) -> nn.ConvTranspose2d:
    up = nn.ConvTranspose2d(channels, channels, f * 2, stride=f, padding=f // 2, output_padding=0,
                            groups=channels, bias=False)
    k = f * 2
    c = (2 * f - 1 - f % 2) / (2.0 * f)
    w = torch.zeros(k, k)
    for i in range(k):
        for j in range(k):
            w[i, j] = (1 - abs(i / f - c)) * (1 - abs(j / f - c))
    with torch.no_grad():
        up.weight.copy_(w.expand(channels, 1, k, k))
    return up


class IDAUp(nn.Module):
    """Iterative deep aggregation: project + upsample each finer-to-be level, merge with a DCN node."""

    def __init__(self, out_ch: int, channels: list[int], up_f: list[int]) -> None:
        super().__init__()
        self.n = len(channels)
        for i in range(1, len(channels)):
            setattr(self, f"proj_{i}", DeformConvBlock(channels[i], out_ch))
            setattr(self, f"up_{i}", _bilinear_up(out_ch, int(up_f[i])))
            setattr(self, f"node_{i}", DeformConvBlock(out_ch, out_ch))

    def forward(self, layers: list[torch.Tensor], startp: int, endp: int) -> None:
        for i in range(startp + 1, endp):
            up = getattr(self, f"up_{i - startp}")
            proj = getattr(self, f"proj_{i - startp}")
            layers[i] = up(proj(layers[i]))
            layers[i] = getattr(self, f"node_{i - startp}")(layers[i] + layers[i - 1])


class DLAUp(nn.Module):
    def __init__(self, startp: int, channels: list[int], scales: list[int]) -> None:
        super().__init__()
        self.startp = startp
        in_channels = list(channels)
        scales = list(scales)
        for i in range(len(channels) - 1):
            j = -i - 2
            setattr(self, f"ida_{i}", IDAUp(channels[j], in_channels[j:], [s // scales[j] for s in scales[j:]]))
            scales[j + 1:] = [scales[j]] * len(scales[j + 1:])
            in_channels[j + 1:] = [channels[j]] * len(in_channels[j + 1:])
        self.n = len(channels)

    def forward(self, layers: list[torch.Tensor]) -> list[torch.Tensor]:
        out = [layers[-1]]
        for i in range(len(layers) - self.startp - 1):
            getattr(self, f"ida_{i}")(layers, len(layers) - i - 2, len(layers))
            out.insert(0, layers[-1])
        return out


class DLASeg(nn.Module):
    """DLA-34 trunk + DCN up path -> 64 channels at stride 4."""

    out_channels = 64
    first_level = 2  # log2(R)
    last_level = 5

    def __init__(self) -> None:
        super().__init__()
        self.base = DLA34()
        ch = list(DLA34_CHANNELS[self.first_level:])
        scales = [2 ** i for i in range(len(ch))]
        self.dla_up = DLAUp(self.first_level, ch, scales)
        self.ida_up = IDAUp(ch[0], ch[: self.last_level - self.first_level],
                            [2 ** i for i in range(self.last_level - self.first_level)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        layers = self.base(x)
        x = self.dla_up(layers)
        y = [x[i].clone() for i in range(self.last_level - self.first_level)]
        self.ida_up(y, 0, len(y))
        return y[-1]

    def load_pretrained(self, path: str) -> None:
        load_pretrained(self.base, path)
