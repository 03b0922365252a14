"""Training losses and their weighting.

- heatmaps (centre, vertex, right centre): CenterNet's penalty-reduced focal loss with
  alpha = 2, beta = 4, normalised by the number of peaks; computed from logits through
  log-sigmoid, which is exact where CenterNet's clamped sigmoid saturates;
- regressions: L1 over the objects' cells, normalised by the number of valid entries
  (the dimensions optionally squared error, ``dim_loss="l2"``: an L1-trained head that
  cannot resolve a dimension settles at the median, the class prior, and its sign-only
  gradient gives the shared features little to learn from);
  ``wr`` (and ``depth``) compare the TRANSFORMED output 1/sigmoid(x) - 1 with the target;
- orientation: multibin = cross-entropy per bin on the two logits + L1 on (sin, cos) of
  the residual for the bins that contain the angle;
- weighting: "uncertainty" (Kendall et al., the paper's choice): total = sum_i exp(-s_i)
  L_i + s_i with learned log-variances s_i (init 0), or "fixed" weights.

All terms are computed in float32 whatever the autocast dtype of the network.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .decode import gather
from .heads import inverse_sigmoid_transform

FOCAL_ALPHA = 2.0
FOCAL_BETA = 4.0
DEFAULT_FIXED_WEIGHTS = {
    "hm": 1.0, "reg": 1.0, "wh": 0.1, "lr": 1.0, "wr": 0.1, "rot": 1.0, "dim": 1.0,
    "vhm": 1.0, "vreg": 1.0, "c2v": 0.1, "depth": 0.1, "hm_r": 1.0, "reg_r": 1.0,
}


def focal_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Penalty-reduced focal loss; positives are the cells where ``target == 1``."""
    x = logits.float()
    logp = F.logsigmoid(x)
    log1mp = F.logsigmoid(-x)
    p = logp.exp()
    pos = target.eq(1).float()
    pos_term = (1 - p).pow(FOCAL_ALPHA) * logp * pos
    neg_term = (1 - target).pow(FOCAL_BETA) * p.pow(FOCAL_ALPHA) * log1mp * (1 - pos)
    num_pos = pos.sum()
    return -(pos_term.sum() + neg_term.sum()) / num_pos.clamp(min=1.0)


def _masked_mean(err: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``err`` over entries where ``mask`` (broadcast to err) is 1."""
    m = mask.float()
    if m.dim() < err.dim():
        m = m.unsqueeze(-1)
    m = m.expand_as(err)
    return (err * m).sum() / (m.sum() + 1e-4)


def masked_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean |pred - target| over entries where ``mask`` (broadcast to pred) is 1."""
    return _masked_mean(torch.abs(pred - target), mask)


def masked_l2(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean (pred - target)^2 over entries where ``mask`` (broadcast to pred) is 1."""
    return _masked_mean(torch.square(pred - target), mask)


DIM_LOSSES = {"l1": masked_l1, "l2": masked_l2}


def rot_loss(pred: torch.Tensor, rotbin: torch.Tensor, rotres: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Multibin loss; pred (B, K, 8), rotbin (B, K, 2) {0, 1}, rotres (B, K, 2) radians, mask (B, K)."""
    m = mask.float()
    n = m.sum() + 1e-4
    loss = pred.new_zeros(())
    for k in range(2):
        logits = pred[..., 4 * k : 4 * k + 2].reshape(-1, 2)
        ce = F.cross_entropy(logits, rotbin[..., k].reshape(-1), reduction="none").reshape(m.shape)
        loss = loss + (ce * m).sum() / n
        valid = m * rotbin[..., k].float()
        nv = valid.sum() + 1e-4
        res = (torch.abs(pred[..., 4 * k + 2] - torch.sin(rotres[..., k]))
               + torch.abs(pred[..., 4 * k + 3] - torch.cos(rotres[..., k])))
        loss = loss + (res * valid).sum() / nv
    return loss


def loss_terms(raw: dict[str, torch.Tensor], t: dict[str, torch.Tensor],
               dim_loss: str = "l1") -> dict[str, torch.Tensor]:
    """Unweighted loss per head. ``raw``: network outputs; ``t``: batched targets (torch);
    ``dim_loss``: "l1" (the paper) or "l2" for the dimension head."""
    g = {n: gather(raw[n].float(), t["ind"]) for n in raw if n not in ("hm", "vhm", "hm_r", "vreg", "reg_r")}
    mask = t["mask"]
    terms = {
        "hm": focal_loss(raw["hm"], t["hm"]),
        "reg": masked_l1(g["reg"], t["reg"], mask),
        "wh": masked_l1(g["wh"], t["wh"], mask),
        "lr": masked_l1(g["lr"], t["lr"], mask * t["mask_r"]),
        "wr": masked_l1(inverse_sigmoid_transform(g["wr"]), t["wr"], mask * t["mask_r"]),
        "rot": rot_loss(g["rot"], t["rotbin"], t["rotres"], mask),
        "dim": DIM_LOSSES[dim_loss](g["dim"], t["dim"], mask),
    }
    if "vhm" in raw:
        terms["vhm"] = focal_loss(raw["vhm"], t["vhm"])
        terms["vreg"] = masked_l1(gather(raw["vreg"].float(), t["vind"]), t["vreg"], t["vmask"])
        terms["c2v"] = masked_l1(g["c2v"], t["c2v"], t["c2v_mask"] * mask.unsqueeze(-1))
    if "depth" in raw:
        terms["depth"] = masked_l1(inverse_sigmoid_transform(g["depth"]), t["depth"], mask)
    if "hm_r" in raw:
        terms["hm_r"] = focal_loss(raw["hm_r"], t["hm_r"])
        terms["reg_r"] = masked_l1(gather(raw["reg_r"].float(), t["ind_r"]), t["reg_r"], t["mask_hr"])
    return terms


class StereoLoss(nn.Module):
    """Weighted total of :func:`loss_terms`; holds the learned log-variances when uncertain.

    ``weighting``: "uncertainty" or "fixed"; ``fixed_weights`` overrides defaults per term;
    ``dim_loss``: "l1" or "l2" (:func:`loss_terms`).
    ``forward`` returns (total, terms) where terms also has ``raw_sum`` (unweighted sum).
    """

    def __init__(self, term_names: tuple[str, ...], weighting: str = "uncertainty",
                 fixed_weights: dict[str, float] | None = None, dim_loss: str = "l1") -> None:
        super().__init__()
        if weighting not in ("uncertainty", "fixed"):
            raise ValueError(f"loss weighting: expected 'uncertainty' or 'fixed', got {weighting!r}")
        if dim_loss not in DIM_LOSSES:
            raise ValueError(f"dimension loss: expected one of {sorted(DIM_LOSSES)}, got {dim_loss!r}")
        self.dim_loss = dim_loss
        self.term_names = tuple(term_names)
        self.weighting = weighting
        w = dict(DEFAULT_FIXED_WEIGHTS)
        w.update(fixed_weights or {})
        self.fixed = {n: float(w[n]) for n in self.term_names}
        self.log_vars = nn.Parameter(torch.zeros(len(self.term_names)), requires_grad=weighting == "uncertainty")

    def forward(self, raw: dict[str, torch.Tensor], t: dict[str, torch.Tensor]):
        terms = loss_terms(raw, t, self.dim_loss)
        total = raw["hm"].new_zeros((), dtype=torch.float32)
        for i, n in enumerate(self.term_names):
            if self.weighting == "uncertainty":
                s = self.log_vars[i]
                total = total + torch.exp(-s) * terms[n] + s
            else:
                total = total + self.fixed[n] * terms[n]
        terms["raw_sum"] = sum(terms[n] for n in self.term_names).detach()
        return total, terms


def term_names(head_names) -> tuple[str, ...]:
    """Loss terms for a head set: one per head (every head has exactly one loss term)."""
    return tuple(head_names)
