"""Procedural 1-channel texture tiles for the synthetic scenes, built once per dataset seed.

Every tile is seamless (periodic), so faces can map it with wrap-around tiling. Tiles carry
only brightness structure (uint8, 0..255); colour comes from a per-face two-colour ramp at
render time, which keeps the bank small and the colours free per object and per frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from sc_ros.data import meshes as M

MIP_LEVELS = 6
MIP_SIZE = 640


def periodic_noise(rng: np.random.Generator, size: tuple[int, int], beta: float, lo_cut: float = 1.0,
                   hi_cut: float | None = None) -> np.ndarray:
    """Seamless noise (float32, zero mean, unit std) with power spectrum ~ 1/f^beta, band-limited
    to ``lo_cut <= f <= hi_cut`` cycles per tile. Built in the Fourier domain, hence periodic."""
    h, w = size
    fy = np.fft.fftfreq(h)[:, None] * h
    fx = np.fft.rfftfreq(w)[None, :] * w
    f = np.sqrt(fx * fx + fy * fy)
    amp = np.where(f >= lo_cut, np.maximum(f, 1e-6) ** (-beta / 2.0), 0.0)
    if hi_cut is not None:
        amp = np.where(f <= hi_cut, amp, 0.0)
    spec = (rng.standard_normal(amp.shape) + 1j * rng.standard_normal(amp.shape)) * amp
    out = np.fft.irfft2(spec, s=(h, w)).astype(np.float32)
    out -= out.mean()
    sd = out.std()
    return out / sd if sd > 0 else out


def _u8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.round(x), 0, 255).astype(np.uint8)


@dataclass
class RoadTexture:
    """A road surface tile: lateral axis = texture x (``texel`` metres per texel), along-road =
    texture y. ``lane_width`` metres, ``n_lanes``; the tile spans exactly the road width."""

    tile: int
    n_lanes: int
    lane_width: float
    texel: float


@dataclass
class TextureBank:
    """All tiles (``tiles``) and the indices of each family.

    Large surfaces (ground, facades) use mip-mapped tiles: ``mip[base]`` lists the tile index
    of each level (level k is the tile downsampled 2^k times, repeated to at least ``MIP_SIZE``
    texels so that a face's texel coordinates usually stay inside it), and ``scale[idx]`` the
    texel-size factor (x, y) of that level relative to the base tile; ``period[idx]`` is the
    (x, y) repeat period in texels.
    """

    tiles: list[np.ndarray] = field(default_factory=list)
    families: dict[str, list[int]] = field(default_factory=dict)
    roads: list[RoadTexture] = field(default_factory=list)
    mip: dict[int, list[int]] = field(default_factory=dict)
    scale: dict[int, tuple[float, float]] = field(default_factory=dict)
    period: dict[int, tuple[int, int]] = field(default_factory=dict)
    means: list[int] = field(default_factory=list)   # mean value of each tile

    def _append(self, tile: np.ndarray) -> int:
        self.tiles.append(np.ascontiguousarray(tile))
        self.means.append(int(round(float(tile.mean()))))
        return len(self.tiles) - 1

    def add(self, family: str, tile: np.ndarray) -> int:
        idx = self._append(tile)
        h, w = tile.shape
        self.period[idx] = (w, h)
        self.scale[idx] = (1.0, 1.0)
        self.families.setdefault(family, []).append(idx)
        return idx

    def add_mip(self, family: str | None, tile: np.ndarray, levels: int = MIP_LEVELS) -> int:
        h, w = tile.shape
        ids = []
        for k in range(levels):
            wk, hk = max(w >> k, 1), max(h >> k, 1)
            t = tile if k == 0 else cv2.resize(tile, (wk, hk), interpolation=cv2.INTER_AREA)
            big = np.tile(t, (-(-MIP_SIZE // hk), -(-MIP_SIZE // wk)))
            idx = self._append(big)
            self.period[idx] = (wk, hk)
            self.scale[idx] = (w / wk, h / hk)
            ids.append(idx)
        self.mip[ids[0]] = ids
        if family is not None:
            self.families.setdefault(family, []).append(ids[0])
        return ids[0]

    def pick(self, rng: np.random.Generator, family: str) -> int:
        fam = self.families[family]
        return fam[int(rng.integers(0, len(fam)))]

    def object_tex_map(self, rng: np.random.Generator) -> np.ndarray:
        """Bank indices for the model texture slots (``meshes.TEX_*``), one draw per object."""
        names = ["paint", "glass", "tire", "cloth", "foliage", "bark", "metal"]
        return np.array([self.pick(rng, n) for n in names], np.int32)


def _asphalt(rng, size, base=85.0, contrast=14.0):
    fine = periodic_noise(rng, size, 0.5, lo_cut=size[0] / 16)
    blotch = periodic_noise(rng, size, 3.0, lo_cut=1, hi_cut=12)
    return base + contrast * fine + 0.8 * contrast * blotch


def _road(rng, n_lanes: int, lane_w: float, texel: float, period: float, dash: float,
          centre_solid: bool, edge_lines: bool) -> np.ndarray:
    w = int(round(n_lanes * lane_w / texel))
    h = int(round(period / texel))
    img = _asphalt(rng, (h, w))
    lw = max(2, int(round(0.12 / texel)))
    wear = periodic_noise(rng, (h, w), 1.5, lo_cut=2)

    def line(x_m: float, dashed: bool):
        c = int(round(x_m / texel))
        x0, x1 = max(c - lw // 2, 0), min(c + (lw + 1) // 2, w)
        rows = slice(0, int(round(dash / texel))) if dashed else slice(0, h)
        img[rows, x0:x1] = 225 + 12 * wear[rows, x0:x1]

    for k in range(1, n_lanes):
        centre = k == n_lanes // 2 and n_lanes % 2 == 0
        line(k * lane_w, dashed=not (centre and centre_solid))
    if edge_lines:
        line(0.3, dashed=False)
        line(n_lanes * lane_w - 0.3, dashed=False)
    # tyre tracks: slightly darker bands in each lane
    for k in range(n_lanes):
        for off in (0.25, 0.75):
            c = int(round((k + off) * lane_w / texel))
            half = int(round(0.3 / texel))
            img[:, max(c - half, 0):c + half] -= 6
    return _u8(img)


def _pavement(rng, size, slab_px: int):
    img = 170 + 12 * periodic_noise(rng, size, 1.0, lo_cut=4)
    img[::slab_px, :] -= 45
    img[:, ::slab_px] -= 45
    return _u8(img)


def _facade(rng, texel: float) -> np.ndarray:
    """Building front: wall with a window grid (windows dark), seamless."""
    sx = rng.uniform(2.2, 4.0)            # window spacing (m)
    sy = rng.uniform(2.8, 3.6)            # floor height (m)
    nx, ny = int(rng.integers(2, 5)), int(rng.integers(2, 4))
    w, h = int(round(nx * sx / texel)), int(round(ny * sy / texel))
    img = 205 + 10 * periodic_noise(rng, (h, w), 2.0, lo_cut=1)
    if rng.random() < 0.4:  # brick / panel texture
        img += 8 * periodic_noise(rng, (h, w), 0.3, lo_cut=h / 8)
    ww, wh = rng.uniform(0.35, 0.7) * sx, rng.uniform(0.35, 0.6) * sy
    for i in range(nx):
        for j in range(ny):
            x0 = int(round((i * sx + (sx - ww) / 2) / texel))
            y0 = int(round((j * sy + (sy - wh) / 2) / texel))
            x1, y1 = x0 + int(round(ww / texel)), y0 + int(round(wh / texel))
            fr = max(1, int(round(0.06 / texel)))
            img[y0 - fr:y1 + fr, x0 - fr:x1 + fr] = 235
            g = np.linspace(0, 1, y1 - y0)[:, None]
            img[y0:y1, x0:x1] = rng.uniform(20, 70) + rng.uniform(0, 60) * g
    return _u8(img)


def build_bank(rng: np.random.Generator) -> TextureBank:
    """The texture bank of one dataset (deterministic for a given generator state)."""
    bank = TextureBank()
    n = 512
    for _ in range(3):  # car paint: near-uniform with faint dirt
        bank.add("paint", _u8(205 + 5 * periodic_noise(rng, (n, n), 2.5, lo_cut=1)
                              + 3 * periodic_noise(rng, (n, n), 0.0, lo_cut=40)))
    for _ in range(3):  # glass: a soft vertical reflection band + cloudy reflections (periodic)
        g = 20 + 150 * np.sin(np.linspace(0, np.pi, n, endpoint=False))[:, None] ** 2 * np.ones((1, n))
        g = np.roll(g, int(rng.integers(0, n)), axis=0)
        bank.add("glass", _u8(g + 25 * periodic_noise(rng, (n, n), 3.0, lo_cut=1, hi_cut=6)))
    bank.add("tire", _u8(110 + 40 * periodic_noise(rng, (64, 64), 0.5, lo_cut=4)))
    for _ in range(4):  # cloth
        t = 180 + 18 * periodic_noise(rng, (128, 128), 1.0, lo_cut=3)
        if rng.random() < 0.5:
            t += 30 * np.sign(np.sin(np.arange(128)[:, None] * 2 * np.pi / int(rng.choice([8, 16, 32]))))
        bank.add("cloth", _u8(t))
    for _ in range(3):  # foliage: blotchy, high contrast
        bank.add("foliage", _u8(130 + 55 * periodic_noise(rng, (256, 256), 1.6, lo_cut=3)))
    bank.add("bark", _u8(140 + 40 * periodic_noise(rng, (128, 32), 1.0, lo_cut=2)))
    bank.add("metal", _u8(190 + 12 * periodic_noise(rng, (64, 64), 1.0, lo_cut=2)))
    for _ in range(2):  # plain asphalt (parking strips, far roads)
        bank.add_mip("asphalt", _u8(_asphalt(rng, (512, 512))))
    for _ in range(2):
        bank.add_mip("pavement", _pavement(rng, (480, 480), int(rng.choice([16, 24, 32, 40]))))
    for _ in range(2):
        bank.add_mip("grass", _u8(140 + 40 * periodic_noise(rng, (512, 512), 1.2, lo_cut=6)))
    for _ in range(2):
        bank.add_mip("gravel", _u8(150 + 35 * periodic_noise(rng, (512, 512), 0.4, lo_cut=20)))
    for _ in range(6):
        bank.add_mip("facade", _facade(rng, 0.04))
    for _ in range(2):
        bank.add_mip("hedge", _u8(120 + 60 * periodic_noise(rng, (256, 256), 1.3, lo_cut=4)))
    for n_lanes in (2, 2, 3, 4):
        lane_w = float(rng.uniform(3.0, 3.7))
        texel = 0.025
        tile = bank.add_mip("road", _road(rng, n_lanes, lane_w, texel, period=float(rng.choice([9.0, 12.0])),
                                      dash=float(rng.choice([3.0, 4.0])), centre_solid=bool(rng.random() < 0.5),
                                      edge_lines=bool(rng.random() < 0.6)))
        bank.roads.append(RoadTexture(tile, n_lanes, lane_w, texel))
    assert M.TEX_METAL == 6  # object_tex_map order follows meshes.TEX_*
    return bank
