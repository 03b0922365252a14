"""Overlap of 2D boxes, bird's-eye-view boxes and 3D boxes, as the KITTI object devkit defines it.

Everything is numpy, float64, vectorised. Each measure comes in two shapes:

- ``*_pairs(a, b)``: element-wise over P pairs (``a[i]`` with ``b[i]``) -> (P,);
- the matrix form ``iou_2d(a, b)`` etc.: every row of ``a`` (N) with every row of ``b`` (M) -> (N, M).

Box formats:

- 2D box (..., 4): ``(x1, y1, x2, y2)`` in pixels. As in the devkit (``imageBoxOverlap``) the
  width is ``x2 - x1`` (no "+1" pixel) and a pair whose intersection has width or height
  ``<= 0`` overlaps 0.
- 3D box (..., 7): ``(x, y, z, h, w, l, ry)``: the KITTI label's location of the **bottom
  centre** (left rectified camera frame, metres: x right, y down, z forward), its dimensions
  (h, w, l) in metres and ``rotation_y`` (radians, about the camera y axis).

Bird's-eye view (``groundBoxOverlap`` / ``toPolygon`` in the devkit) is the camera x-z plane:
the footprint of a box is the rectangle of length ``l`` and width ``w`` centred at (x, z),
with corners ``(x, z) + M (+-l/2, +-w/2)`` where ``M = [[cos ry, sin ry], [-sin ry, cos ry]]``
(the x-z block of KITTI's ``R_y``, the same rotation ``geometry.box3d.corners`` uses).
The intersection of two footprints is computed exactly by convex polygon intersection.
3D (``box3DOverlap``): intersection volume = footprint intersection area x overlap of the
height ranges ``[y - h, y]`` (y points down; the box spans from the bottom y up by h).

``criterion`` (the devkit's flag, the same for every measure):
``-1`` intersection over union, ``0`` intersection over the area/volume of ``a``,
``1`` intersection over the area/volume of ``b``. Evaluation calls these with the detection
as ``a``: the devkit removes detections inside DontCare regions with ``criterion=0``.

The devkit computes these in double precision (Boost polygons); the Python port's rotated
IoU runs in float32 (``rotate_iou_gpu_eval``), so its values can differ by ~1e-7.

A pair whose denominator is 0 (degenerate boxes) overlaps 0 here; the devkit divides 0 by 0
(NaN), which no threshold test passes either, so matching is the same.
"""

from __future__ import annotations

import numpy as np

# Points within this distance (metres, or pixels) of a polygon edge count as on it; keeps
# shared corners and touching edges (e.g. identical boxes) in the intersection polygon.
_EPS = 1e-9


def _denominator(inter: np.ndarray, area_a: np.ndarray, area_b: np.ndarray, criterion: int) -> np.ndarray:
    if criterion == -1:
        return area_a + area_b - inter
    if criterion == 0:
        return np.broadcast_to(area_a, inter.shape)
    if criterion == 1:
        return np.broadcast_to(area_b, inter.shape)
    raise ValueError(f"criterion: expected -1, 0 or 1, got {criterion}")


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    out = np.zeros(np.broadcast(num, den).shape, dtype=np.float64)
    np.divide(num, den, out=out, where=den > 0)
    return out


# ---------------------------------------------------------------------------------------- 2D


def _iou_2d(a: np.ndarray, b: np.ndarray, criterion: int) -> np.ndarray:
    # Same operation order as the devkit's imageBoxOverlap (results equal to the last bit).
    w = np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0])
    h = np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1])
    ok = (w > 0) & (h > 0)
    inter = np.where(ok, w * h, 0.0)
    area_a = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    area_b = (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    return np.where(ok, _ratio(inter, _denominator(inter, area_a, area_b, criterion)), 0.0)


def iou_2d_pairs(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """Overlap (P,) of 2D boxes ``a[i]`` and ``b[i]`` (P, 4) in pixels (module doc)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    return _iou_2d(a, b, criterion)


def iou_2d(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """Overlap (N, M) of every 2D box of ``a`` (N, 4) with every box of ``b`` (M, 4), pixels."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    return _iou_2d(a[:, None, :], b[None, :, :], criterion)


# ------------------------------------------------------------------------------ bird's eye


def bev_corners(boxes: np.ndarray) -> np.ndarray:
    """Footprint corners (N, 4, 2) in the camera (x, z) plane of 3D boxes (N, 7), metres.

    Corner order as the devkit's ``toPolygon``: (+l/2, +w/2), (+l/2, -w/2), (-l/2, -w/2),
    (-l/2, +w/2) rotated by ``M`` (module doc) and shifted to (x, z).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    c, s = np.cos(boxes[:, 6])[:, None], np.sin(boxes[:, 6])[:, None]
    dl = boxes[:, 5:6] / 2.0 * np.array([1.0, 1.0, -1.0, -1.0])
    dw = boxes[:, 4:5] / 2.0 * np.array([1.0, -1.0, -1.0, 1.0])
    x = boxes[:, 0:1] + c * dl + s * dw
    z = boxes[:, 2:3] - s * dl + c * dw
    return np.stack([x, z], axis=-1)


def _pseudo_angle(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    # A monotone stand-in for atan2 (range (-2, 2]), enough to sort points by angle.
    r = np.abs(dx) + np.abs(dy)
    p = 1.0 - dx / np.where(r > 0, r, 1.0)
    return np.where(dy < 0, -p, p)


def _rect_frame(boxes: np.ndarray):
    # Centre (x, z), half length, half width, cos, sin of the footprint (devkit's M).
    return (boxes[:, 0], boxes[:, 2], boxes[:, 5] / 2.0, boxes[:, 4] / 2.0,
            np.cos(boxes[:, 6]), np.sin(boxes[:, 6]))


# Corner signs (along l, along w) in the devkit's order, as (4, 1) columns: the work below is
# laid out (corners, pairs) so that numpy's inner loops run over the long pair axis.
_SL = np.array([1.0, 1.0, -1.0, -1.0])[:, None]
_SW = np.array([1.0, -1.0, -1.0, 1.0])[:, None]
_DSL = np.roll(_SL, -1, axis=0) - _SL          # corner k -> k+1 steps
_DSW = np.roll(_SW, -1, axis=0) - _SW


def footprint_intersection_area(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact area (P,) in square metres of the intersection of the footprints (rectangles in the
    camera x-z plane) of 3D boxes ``a[i]`` and ``b[i]`` (P, 7).

    The intersection is a convex polygon whose vertices are the end points of the parts of
    a's edges that lie inside b (each edge clipped to b's rectangle, Liang-Barsky, in b's own
    frame) plus the corners of b inside a. They are sorted by angle about their mean and
    summed with the shoelace formula. Points within 1e-9 m of an edge count as on it, so
    shared corners and touching edges are kept (identical boxes give exactly their area).
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    n_pairs = a.shape[0]
    if n_pairs == 0:
        return np.zeros(0)
    ax, az, al, aw, ac, as_ = _rect_frame(a)
    bx, bz, bl, bw, bc, bs = _rect_frame(b)
    # Work relative to a's centre: keeps the cross products well conditioned far from 0.
    ox, oz = bx - ax, bz - az
    # a's corners (4, P) relative to a's centre and its edge vectors k -> k+1; b's corners.
    lx, lz, wx, wz = ac * al, -as_ * al, as_ * aw, ac * aw
    pax = _SL * lx + _SW * wx
    paz = _SL * lz + _SW * wz
    ex = _DSL * lx + _DSW * wx
    ez = _DSL * lz + _DSW * wz
    pbx = ox + _SL * (bc * bl) + _SW * (bs * bw)
    pbz = oz - _SL * (bs * bl) + _SW * (bc * bw)
    # a's edges in b's frame (u along b's length, v along its width): M^T (p - c_b); clip each
    # to |u| <= bl, |v| <= bw (Liang-Barsky).
    qx, qz = pax - ox, paz - oz
    t_in = np.zeros_like(qx)
    t_out = np.ones_like(qx)
    for p0, d, half in ((bc * qx - bs * qz, bc * ex - bs * ez, bl), (bs * qx + bc * qz, bs * ex + bc * ez, bw)):
        # An edge parallel to this slab is kept whole if it lies within (or on) the slab.
        moving = d != 0
        inv = 1.0 / np.where(moving, d, 1.0)
        t1 = (-half - p0) * inv
        t2 = (half - p0) * inv
        fixed = np.where(np.abs(p0) <= half + _EPS, np.inf, -np.inf)
        t_in = np.maximum(t_in, np.where(moving, np.minimum(t1, t2), -fixed))
        t_out = np.minimum(t_out, np.where(moving, np.maximum(t1, t2), fixed))
    seg = t_in <= t_out
    t_in = np.where(seg, t_in, 0.0)
    t_out = np.where(seg, t_out, 0.0)
    # b's corners in a's frame, inside a?
    b_in = (np.abs(ac * pbx - as_ * pbz) <= al + _EPS) & (np.abs(as_ * pbx + ac * pbz) <= aw + _EPS)
    mask = np.concatenate([seg, seg, b_in], axis=0)                       # (12, P)
    xs = np.where(mask, np.concatenate([pax + t_in * ex, pax + t_out * ex, pbx], axis=0), 0.0)
    zs = np.where(mask, np.concatenate([paz + t_in * ez, paz + t_out * ez, pbz], axis=0), 0.0)

    count = np.count_nonzero(mask, axis=0)
    n = np.maximum(count, 1)
    xs -= xs.sum(axis=0) / n
    zs -= zs.sum(axis=0) / n
    key = np.where(mask, _pseudo_angle(xs, zs), np.inf)
    # Sort each pair's points by angle: argsort along rows of the (P, 12) transpose.
    order = np.argsort(key.T, axis=1) + (np.arange(n_pairs) * 12)[:, None]
    xs = xs.T.ravel()[order]
    zs = zs.T.ravel()[order]
    msk = mask.T.ravel()[order]
    # Unused slots repeat the first vertex: their shoelace terms vanish and the ring closes.
    xs = np.where(msk, xs, xs[:, :1])
    zs = np.where(msk, zs, zs[:, :1])
    area = 0.5 * np.abs(np.einsum("ij->i", xs * np.roll(zs, -1, axis=1) - zs * np.roll(xs, -1, axis=1)))
    return np.where(count >= 3, area, 0.0)


def _candidates(ba: np.ndarray, bb: np.ndarray) -> np.ndarray:
    # Footprints can only meet when their centres are closer than the sum of half diagonals.
    ra = 0.5 * np.hypot(ba[:, 4], ba[:, 5])
    rb = 0.5 * np.hypot(bb[:, 4], bb[:, 5])
    d = np.hypot(ba[:, 0] - bb[:, 0], ba[:, 2] - bb[:, 2])
    return d <= (ra + rb) * (1 + 1e-9) + _EPS


def bev_intersection_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Footprint intersection area (P,) in square metres of 3D boxes ``a[i]``, ``b[i]`` (P, 7)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    out = np.zeros(a.shape[0])
    idx = np.flatnonzero(_candidates(a, b))
    if idx.size:
        out[idx] = footprint_intersection_area(a[idx], b[idx])
    return out


def iou_bev_pairs(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """Bird's-eye-view overlap (P,) of 3D boxes ``a[i]`` and ``b[i]`` (P, 7) (module doc)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    inter = bev_intersection_pairs(a, b)
    area_a = a[:, 5] * a[:, 4]
    area_b = b[:, 5] * b[:, 4]
    return _ratio(inter, _denominator(inter, area_a, area_b, criterion))


def iou_3d_pairs(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """3D overlap (P,) of boxes ``a[i]`` and ``b[i]`` (P, 7): footprint intersection x overlap of the
    height ranges ``[y - h, y]`` along the camera y axis (bottom-centre convention)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    ymax = np.minimum(a[:, 1], b[:, 1])
    ymin = np.maximum(a[:, 1] - a[:, 3], b[:, 1] - b[:, 3])
    dy = np.maximum(0.0, ymax - ymin)
    out = np.zeros(a.shape[0])
    idx = np.flatnonzero((dy > 0) & _candidates(a, b))
    if idx.size == 0:
        return out
    a, b = a[idx], b[idx]
    inter = footprint_intersection_area(a, b) * dy[idx]
    vol_a = a[:, 3] * a[:, 5] * a[:, 4]      # h * l * w, the devkit's order
    vol_b = b[:, 3] * b[:, 5] * b[:, 4]
    out[idx] = _ratio(inter, _denominator(inter, vol_a, vol_b, criterion))
    return out


def _matrix(fn, a: np.ndarray, b: np.ndarray, criterion: int) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    n, m = a.shape[0], b.shape[0]
    ia = np.repeat(np.arange(n), m)
    ib = np.tile(np.arange(m), n)
    return fn(a[ia], b[ib], criterion).reshape(n, m)


def iou_bev(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """Bird's-eye-view overlap (N, M) of every 3D box of ``a`` (N, 7) with every box of ``b`` (M, 7)."""
    return _matrix(iou_bev_pairs, a, b, criterion)


def iou_3d(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """3D overlap (N, M) of every 3D box of ``a`` (N, 7) with every box of ``b`` (M, 7)."""
    return _matrix(iou_3d_pairs, a, b, criterion)
