"""Per-head encode (ground truth -> regression target) and decode (output -> quantity).

Each head's encoder (numpy, runs in data loading) sits next to its decoder (torch, runs
on gathered network outputs), so the two cannot drift apart; ``test_model_codec.py``
round-trips every pair. Map units: "cells" are pixels of the output map (input pixels
divided by R = 4); ``ct`` is the exact left-box centre in cells, ``ct_int`` = floor(ct)
the cell the object is encoded at.

Head conventions (paper, "Stereo CenterNet"):

- ``reg``  centre offset: ct - ct_int.
- ``wh``   left box size (w, h) in cells.
- ``lr``   left->right centre distance: ct_right - ct_int (cells, 2 values; the paper's
           D = (u_r, v_r) / R - ~(u_l, v_l)). Rectified images share rows, so the right
           centre's y is the left centre's y and the right box shares the left's y1, y2.
           With ``ModelConfig.disparity_baseline_m`` the right box is first moved by
           ``scale_disparity`` (encode: x b_ref / b; decode: x b / b_ref).
- ``wr``   right box width in cells, through the output transform w_r = 1/sigmoid(x) - 1.
- ``rot``  multibin orientation over alpha (Mousavian et al.; CenterNet ddd layout):
           two overlapping bins centred at -pi/2 and +pi/2, each [2 logits, sin, cos] of
           the residual angle to the bin centre. Bin 0 covers alpha outside (pi/6, 5pi/6),
           bin 1 alpha outside (-5pi/6, -pi/6); the decoder takes the bin with the higher
           "inside" probability.
- ``dim``  dimension offset off = 2 * ((L, W, H) - prior (L, W, H)), prior of the class.
- ``c2v``  centre-to-vertex distance: vertex / R - ct_int for each bottom vertex.
- ``vreg`` vertex offset: vertex / R - floor(vertex / R) at the vertex's own cell.
- ``depth`` ("no keypoints" ablation) centre depth z metres, transform 1/sigmoid(x) - 1.
"""

from __future__ import annotations

import math

import numpy as np
import torch

ROT_BIN_CENTRES = (-0.5 * math.pi, 0.5 * math.pi)
_BIG_LOGIT = 8.0  # used only to build ideal outputs for round-trip checks


def wrap_angle_np(a: np.ndarray) -> np.ndarray:
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


# --- centre, offset, size -----------------------------------------------------------------

def encode_center(box_left_cells: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Left boxes (N, 4) in cells -> (ct (N, 2) float, ct_int (N, 2) int, reg target (N, 2))."""
    b = np.asarray(box_left_cells, dtype=np.float64)
    ct = np.stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2], axis=1)
    ct_int = np.floor(ct).astype(np.int64)
    return ct, ct_int, ct - ct_int


def decode_center(ct_int: torch.Tensor, reg: torch.Tensor) -> torch.Tensor:
    """Cell (..., 2) + offset (..., 2) -> exact centre in cells."""
    return ct_int + reg


def encode_size(box_left_cells: np.ndarray) -> np.ndarray:
    b = np.asarray(box_left_cells, dtype=np.float64)
    return np.stack([b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]], axis=1)


def decode_box(ct: torch.Tensor, wh: torch.Tensor) -> torch.Tensor:
    """Centre (..., 2) and size (..., 2) in cells -> (x1, y1, x2, y2) in cells."""
    half = wh / 2
    return torch.cat([ct - half, ct + half], dim=-1)


# --- right box: L-R distance + right width ------------------------------------------------

def encode_right(box_right_cells: np.ndarray, ct: np.ndarray, ct_int: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right boxes (N, 4) in cells -> (lr target (N, 2), wr target (N, 1))."""
    b = np.asarray(box_right_cells, dtype=np.float64)
    ctr = np.stack([(b[:, 0] + b[:, 2]) / 2, ct[:, 1]], axis=1)
    return ctr - ct_int, (b[:, 2] - b[:, 0])[:, None]


def decode_right(ct_int: torch.Tensor, lr: torch.Tensor, wr: torch.Tensor, box_left: torch.Tensor) -> torch.Tensor:
    """Right box (x1, y1, x2, y2) in cells; y1, y2 come from the left box (shared rows).

    ``wr`` is the ACTIVATED right width (cells), i.e. after 1/sigmoid(x) - 1.
    """
    cx = ct_int[..., 0:1] + lr[..., 0:1]
    half = wr / 2
    return torch.cat([cx - half, box_left[..., 1:2], cx + half, box_left[..., 3:4]], dim=-1)


def scale_disparity(box_left, box_right, k):
    """Right boxes (N, 4) or (..., 4) moved so that their centre's disparity (left centre x minus
    right centre x) is ``k`` times what it was; width and rows kept. numpy or torch; ``k`` a
    scalar or broadcastable to (..., 1). Units are whatever the boxes are in (pixels, cells)."""
    cl = (box_left[..., 0:1] + box_left[..., 2:3]) / 2
    cr = (box_right[..., 0:1] + box_right[..., 2:3]) / 2
    shift = (cl - cr) * (1 - k)          # new centre = cl - k (cl - cr)
    return box_right + shift * _x_mask(box_right)


def _x_mask(like):
    m = [1.0, 0.0, 1.0, 0.0]
    return torch.tensor(m, dtype=like.dtype, device=like.device) if isinstance(like, torch.Tensor) else np.array(m)


def raw_from_positive(value: np.ndarray) -> np.ndarray:
    """Inverse of w = 1/sigmoid(x) - 1 (= exp(-x)): x = -log(w). For ideal outputs."""
    return -np.log(np.maximum(np.asarray(value, dtype=np.float64), 1e-4))


# --- orientation (multibin over alpha) ----------------------------------------------------

def encode_alpha(alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """alpha (N,) radians -> (bin membership (N, 2) int64, residual to bin centre (N, 2))."""
    a = wrap_angle_np(alpha)
    n = len(a)
    bins = np.zeros((n, 2), dtype=np.int64)
    res = np.zeros((n, 2), dtype=np.float64)
    in0 = (a < math.pi / 6) | (a > 5 * math.pi / 6)
    in1 = (a > -math.pi / 6) | (a < -5 * math.pi / 6)
    bins[in0, 0] = 1
    bins[in1, 1] = 1
    res[:, 0] = a - ROT_BIN_CENTRES[0]
    res[:, 1] = a - ROT_BIN_CENTRES[1]
    return bins, res


def decode_alpha(rot: torch.Tensor) -> torch.Tensor:
    """rot (..., 8) = [bin0 logits(2), sin, cos, bin1 logits(2), sin, cos] -> alpha in [-pi, pi)."""
    p0 = torch.softmax(rot[..., 0:2], dim=-1)[..., 1]
    p1 = torch.softmax(rot[..., 4:6], dim=-1)[..., 1]
    a0 = torch.atan2(rot[..., 2], rot[..., 3]) + ROT_BIN_CENTRES[0]
    a1 = torch.atan2(rot[..., 6], rot[..., 7]) + ROT_BIN_CENTRES[1]
    return wrap_angle(torch.where(p0 >= p1, a0, a1))


def ideal_rot(alpha: np.ndarray) -> np.ndarray:
    """The 8 raw outputs that decode exactly to ``alpha`` (for round-trip checks)."""
    bins, res = encode_alpha(alpha)
    out = np.zeros((len(bins), 8))
    for k in range(2):
        out[:, 4 * k + 1] = np.where(bins[:, k] == 1, _BIG_LOGIT, -_BIG_LOGIT)
        out[:, 4 * k + 2] = np.sin(res[:, k])
        out[:, 4 * k + 3] = np.cos(res[:, k])
    # Where both bins hold alpha, make bin 0 win so the check is deterministic.
    both = bins.sum(axis=1) == 2
    out[both, 5] = _BIG_LOGIT / 2
    return out


# --- dimensions ---------------------------------------------------------------------------

def encode_dims(dims_hwl: np.ndarray, prior_lwh: np.ndarray) -> np.ndarray:
    """dims (N, 3) as h, w, l metres and per-object priors (N, 3) as L, W, H -> off (N, 3) in L, W, H."""
    d = np.asarray(dims_hwl, dtype=np.float64)
    return 2.0 * (d[:, ::-1] - prior_lwh)


def decode_dims(off: torch.Tensor, prior_lwh: torch.Tensor) -> torch.Tensor:
    """off (..., 3) in L, W, H and priors (..., 3) -> dims (..., 3) as h, w, l metres."""
    lwh = prior_lwh + off / 2.0
    return lwh.flip(-1)


# --- vertices -----------------------------------------------------------------------------

def encode_c2v(vertices_cells: np.ndarray, ct_int: np.ndarray) -> np.ndarray:
    """Vertices (N, V, 2) in cells -> centre-to-vertex targets (N, 2V)."""
    v = np.asarray(vertices_cells, dtype=np.float64)
    return (v - ct_int[:, None, :]).reshape(len(v), -1)


def decode_c2v(ct_int: torch.Tensor, c2v: torch.Tensor) -> torch.Tensor:
    """Cell (..., 2) + c2v (..., 2V) -> regressed vertices (..., V, 2) in cells."""
    v = c2v.reshape(*c2v.shape[:-1], -1, 2)
    return ct_int.unsqueeze(-2) + v


def encode_vertex_offset(vertices_cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (..., 2) in cells -> (cell int, offset target)."""
    v = np.asarray(vertices_cells, dtype=np.float64)
    vi = np.floor(v).astype(np.int64)
    return vi, v - vi


def decode_vertex_offset(cell: torch.Tensor, vreg: torch.Tensor) -> torch.Tensor:
    return cell + vreg


# --- depth ("no keypoints" ablation) ------------------------------------------------------

def encode_depth(z: np.ndarray) -> np.ndarray:
    """Target is the depth itself (metres); the head's 1/sigmoid(x) - 1 transform makes it positive."""
    return np.asarray(z, dtype=np.float64)[:, None]


def decode_depth(depth_activated: torch.Tensor) -> torch.Tensor:
    return depth_activated[..., 0]
