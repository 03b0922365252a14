"""Decode activated head maps into per-image :class:`Detections2D3D`.

Steps (paper, "Stereo CenterNet" and "Implementation Details"):

1. centre peaks: a 3x3 max-pool keeps local maxima of the centre heatmap (instead of
   NMS), then the top-K over classes and cells;
2. left box from cell + offset + size; right box from the L-R distance (centre x) and
   the right width, sharing the left box's rows; dims from the class prior + offset (the
   prior is looked up by the peak's class index, i.e. ``class_names`` order); alpha from
   the multibin head;
3. vertices: each object's regressed vertices (centre cell + centre-to-vertex distance)
   are snapped to the nearest vertex-heatmap peak of the same vertex index (3x3 max-pool
   peaks above the vertex threshold, refined by the vertex offset) when that peak lies
   within ``SNAP_FRACTION`` x the larger box side (at least ``SNAP_MIN_CELLS``); otherwise
   the regressed position is kept (this is how truncated/occluded vertices survive);
4. "w/ Right" ablation: the right centre from the L-R distance is snapped the same way
   to the nearest right-heatmap peak of the same class on (about) the same row;
5. threshold the centre score (0.25 by default) and convert to input pixels (x R).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from . import codec
from .config import DOWN_RATIO, ModelConfig
from .detections import Detections2D3D

SNAP_FRACTION = 0.3
SNAP_MIN_CELLS = 1.5


def peaks(heat: torch.Tensor, kernel: int = 3) -> torch.Tensor:
    """Zero every value that is not the maximum of its 3x3 neighbourhood."""
    hmax = F.max_pool2d(heat, kernel, stride=1, padding=kernel // 2)
    return heat * (hmax == heat).to(heat.dtype)


def topk(heat: torch.Tensor, k: int) -> tuple[torch.Tensor, ...]:
    """Top-k over (C, H, W): scores, class ids, flat cell index, ys, xs; each (B, k)."""
    b, c, h, w = heat.shape
    k = min(k, c * h * w)
    scores, flat = torch.topk(heat.reshape(b, -1), k)
    cls = torch.div(flat, h * w, rounding_mode="floor")
    cell = flat - cls * h * w
    ys = torch.div(cell, w, rounding_mode="floor")
    xs = cell - ys * w
    return scores, cls, cell, ys, xs


def gather(feat: torch.Tensor, cell: torch.Tensor) -> torch.Tensor:
    """feat (B, C, H, W), cell (B, K) flat indices -> (B, K, C)."""
    b, c = feat.shape[:2]
    f = feat.reshape(b, c, -1)
    return torch.gather(f, 2, cell.unsqueeze(1).expand(b, c, cell.shape[1])).transpose(1, 2)


def _snap(points: torch.Tensor, peak_pos: torch.Tensor, peak_ok: torch.Tensor, radius: torch.Tensor,
          row_tol: float | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Snap points (B, K, 2) to the nearest valid peak (B, P, 2) within radius (B, K).

    Returns (snapped points, snapped mask (B, K), index of the peak (B, K)).
    """
    d = points.unsqueeze(2) - peak_pos.unsqueeze(1)  # (B, K, P, 2)
    dist = d.norm(dim=-1)
    if row_tol is not None:
        dist = torch.where(d[..., 1].abs() <= row_tol, dist, torch.full_like(dist, float("inf")))
    dist = torch.where(peak_ok.unsqueeze(1), dist, torch.full_like(dist, float("inf")))
    best, arg = dist.min(dim=2)
    ok = best <= radius
    near = torch.gather(peak_pos, 1, arg.unsqueeze(-1).expand(*arg.shape, 2))
    return torch.where(ok.unsqueeze(-1), near, points), ok, arg


@torch.no_grad()
def decode_batch(out: dict[str, torch.Tensor], cfg: ModelConfig, k: int | None = None,
                 vertex_threshold: float | None = None) -> dict[str, torch.Tensor]:
    """Decode ACTIVATED outputs of a batch into (B, K, ...) tensors in input pixels (no thresholding)."""
    k = k or cfg.max_objects
    vthr = cfg.vertex_threshold if vertex_threshold is None else vertex_threshold
    R = float(DOWN_RATIO)
    hm = out["hm"].float()
    b, _, h, w = hm.shape
    scores, cls, cell, ys, xs = topk(peaks(hm), k)
    ct_int = torch.stack([xs, ys], dim=-1).float()
    ct = codec.decode_center(ct_int, gather(out["reg"].float(), cell))
    wh = gather(out["wh"].float(), cell)
    box_left = codec.decode_box(ct, wh)
    lr = gather(out["lr"].float(), cell)
    wr = gather(out["wr"].float(), cell)
    box_right = codec.decode_right(ct_int, lr, wr, box_left)
    alpha = codec.decode_alpha(gather(out["rot"].float(), cell))
    priors = torch.as_tensor(cfg.prior_array(), dtype=torch.float32, device=hm.device)
    dims = codec.decode_dims(gather(out["dim"].float(), cell), priors[cls])
    res = {"scores": scores, "class_ids": cls, "dims": dims, "alpha": alpha}
    radius = torch.clamp(SNAP_FRACTION * wh.abs().max(dim=-1).values, min=SNAP_MIN_CELLS)

    if "hm_r" in out:
        hr = peaks(out["hm_r"].float())
        rs, rcls, rcell, rys, rxs = topk(hr, k)
        rpos = codec.decode_center(torch.stack([rxs, rys], -1).float(), gather(out["reg_r"].float(), rcell))
        ctr = torch.stack([ct_int[..., 0] + lr[..., 0], ct[..., 1]], dim=-1)
        rad_r = torch.clamp(SNAP_FRACTION * wr[..., 0].abs(), min=SNAP_MIN_CELLS)
        snapped = ctr
        for c in range(cfg.num_classes):  # an object snaps only to right peaks of its own class
            s, ok, _ = _snap(ctr, rpos, (rs >= cfg.center_threshold) & (rcls == c), rad_r, row_tol=2.0)
            snapped = torch.where((ok & (cls == c)).unsqueeze(-1), s, snapped)
        half = wr / 2
        box_right = torch.cat([snapped[..., 0:1] - half, box_left[..., 1:2], snapped[..., 0:1] + half,
                               box_left[..., 3:4]], dim=-1)

    if "vhm" in out:
        vhm = out["vhm"].float()
        V = vhm.shape[1]
        reg_v = codec.decode_c2v(ct_int, gather(out["c2v"].float(), cell))  # (B, K, V, 2)
        verts, vscores = [], []
        vreg = out["vreg"].float()
        vp = peaks(vhm)
        for j in range(V):
            ps, _, pcell, pys, pxs = topk(vp[:, j : j + 1], k)
            ppos = codec.decode_vertex_offset(torch.stack([pxs, pys], -1).float(), gather(vreg, pcell))
            s, ok, arg = _snap(reg_v[:, :, j], ppos, ps >= vthr, radius)
            # Score: the snapped peak's, else the heatmap at the regressed cell.
            ix = reg_v[:, :, j, 0].floor().long().clamp(0, w - 1)
            iy = reg_v[:, :, j, 1].floor().long().clamp(0, h - 1)
            at = torch.gather(vhm[:, j].reshape(b, -1), 1, iy * w + ix)
            verts.append(s)
            vscores.append(torch.where(ok, torch.gather(ps, 1, arg), at))
        res["vertices"] = torch.stack(verts, dim=2) * R
        res["vertex_scores"] = torch.stack(vscores, dim=2)
    else:
        res["vertices"] = torch.zeros(b, k, 0, 2, device=hm.device)
        res["vertex_scores"] = torch.zeros(b, k, 0, device=hm.device)
    if "depth" in out:
        res["depth"] = codec.decode_depth(gather(out["depth"].float(), cell))
    res["box_left"] = box_left * R
    res["box_right"] = box_right * R
    return res


def decode(out: dict[str, torch.Tensor], cfg: ModelConfig, center_threshold: float | None = None,
           vertex_threshold: float | None = None, k: int | None = None,
           baseline_m: float | list[float] | None = None) -> list[Detections2D3D]:
    """Activated outputs of a batch -> one :class:`Detections2D3D` per image (input pixels).

    ``center_threshold`` / ``vertex_threshold`` default to the config's (0.25 / 0.1).
    ``baseline_m``: the rig's stereo baseline (metres; one, or one per image): a model with
    ``cfg.disparity_baseline_m`` regresses the reference baseline's disparity, and its right
    boxes are moved to this rig's (``codec.scale_disparity``). Without it they stay in the
    reference baseline's units.
    """
    thr = cfg.center_threshold if center_threshold is None else center_threshold
    d = decode_batch(out, cfg, k=k, vertex_threshold=vertex_threshold)
    arrs = {n: v.detach().cpu().double().numpy() if v.is_floating_point() else v.detach().cpu().numpy()
            for n, v in d.items()}
    dets = []
    nb = len(arrs["scores"])
    bases = list(baseline_m) if isinstance(baseline_m, (list, tuple, np.ndarray)) else [baseline_m] * nb
    if len(bases) != nb:
        raise ValueError(f"decode: {len(bases)} baselines for {nb} images")
    for i in range(nb):
        keep = arrs["scores"][i] >= thr
        br = codec.scale_disparity(arrs["box_left"][i], arrs["box_right"][i], cfg.disparity_scale(bases[i]))
        dets.append(Detections2D3D(
            scores=arrs["scores"][i][keep], class_ids=arrs["class_ids"][i][keep],
            box_left=arrs["box_left"][i][keep], box_right=br[keep],
            dims=arrs["dims"][i][keep], alpha=arrs["alpha"][i][keep],
            vertices=arrs["vertices"][i][keep], vertex_scores=arrs["vertex_scores"][i][keep],
            depth=arrs["depth"][i][keep] if "depth" in arrs else np.zeros(0),
            class_names=cfg.class_names,
        ))
    return dets
