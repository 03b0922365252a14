"""Training targets: heatmaps, regression targets and masks from ground-truth objects.

:class:`ObjectsGT` holds per-object ground truth in NETWORK-INPUT pixels (built from a
``StereoSample`` by :func:`gt_from_sample`, which projects the 3D boxes with
``sc_ros.geometry.box3d`` and the sample's camera); :func:`encode_targets` turns it into
fixed-size numpy arrays (capacity ``cfg.max_objects``), one dict per sample, using the
per-head encoders of :mod:`sc_ros.model.codec`.

Kernels (``cfg.kernel``):

- "aspect" (the paper, after TTFNet): sigma_x = 0.6 w / 6, sigma_y = 0.6 h / 6 with the
  left box size in cells, truncated at 3 sigma;
- "radius" (CenterNet): an isotropic Gaussian of sigma = (2r + 1) / 6 where r is
  CornerNet's radius for IoU 0.7.

Vertex heatmaps always use the isotropic CenterNet-radius Gaussian of the object's left
box (the paper: "the same as the main center point"; a vertex has no extent of its own).
The Gaussian is centred on the integer cell, so the peak is exactly 1 there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sc_ros.geometry import box3d
from sc_ros.geometry.keypoints import perspective_keypoint_index

from . import codec
from .config import DOWN_RATIO, ModelConfig

ASPECT_ALPHA = 0.6
MIN_SIGMA = 1.0 / 6.0
MIN_DEPTH_M = 0.5  # objects nearer (or behind the camera) are not encoded


@dataclass
class ObjectsGT:
    """Ground truth of one sample in network-input pixels.

    class_ids (N,), box_left (N, 4) and box_right (N, 4) as x1, y1, x2, y2 (clipped to the
    image), dims (N, 3) h, w, l metres, alpha (N,), vertices (N, 4, 2) the projected bottom
    vertices (not clipped) in the left image, vertex_depth (N, 4) their depth z metres,
    depth (N,) the z of the box centre, right_visible (N,) whether the right box has width.
    """

    class_ids: np.ndarray
    box_left: np.ndarray
    box_right: np.ndarray
    dims: np.ndarray
    alpha: np.ndarray
    vertices: np.ndarray
    vertex_depth: np.ndarray
    depth: np.ndarray
    right_visible: np.ndarray

    def __len__(self) -> int:
        return len(self.class_ids)

    @staticmethod
    def empty() -> ObjectsGT:
        z = np.zeros
        return ObjectsGT(z(0, np.int64), z((0, 4)), z((0, 4)), z((0, 3)), z(0), z((0, 4, 2)), z((0, 4)), z(0),
                         z(0, bool))


def gt_from_sample(sample, class_names: tuple[str, ...]) -> ObjectsGT:
    """Ground truth from a ``StereoSample`` (labels + camera already at network-input scale).

    Labels whose type is not in ``class_names`` are skipped (DontCare, Van for a Car-only
    model, ...). The left box is the label's bbox; the right box is the 3D box projected
    with the right camera and clipped to the image; vertices are the 4 bottom vertices
    projected into the left image.
    """
    cam = sample.camera
    index = {n: i for i, n in enumerate(class_names)}
    labs = [lab for lab in sample.labels if lab.type in index]
    if not labs:
        return ObjectsGT.empty()
    dims = np.array([lab.dims for lab in labs], dtype=np.float64)
    loc = np.array([lab.location for lab in labs], dtype=np.float64)
    ry = np.array([lab.rotation_y for lab in labs], dtype=np.float64)
    corners = box3d.corners(dims, loc, ry)  # (N, 8, 3)
    bottom = box3d.bottom_vertices(dims, loc, ry)  # (N, 4, 3), numbered as box3d documents
    box_right, right_ok = box3d.box2d_from_box3d(cam, corners, "right", clip=True)
    verts = cam.project_left(bottom)
    vdepth = cam.camera_depth(bottom, "left")
    box_left = np.array([lab.bbox for lab in labs], dtype=np.float64)
    alpha = np.array([lab.alpha for lab in labs], dtype=np.float64)
    return ObjectsGT(
        class_ids=np.array([index[lab.type] for lab in labs], dtype=np.int64),
        box_left=box_left,
        box_right=box_right,
        dims=dims,
        alpha=alpha,
        vertices=verts,
        vertex_depth=vdepth,
        depth=loc[:, 2].copy(),
        right_visible=right_ok & ((box_right[:, 2] - box_right[:, 0]) >= 1.0),
    )


# --- Gaussian kernels ---------------------------------------------------------------------

def gaussian_radius(h: float, w: float, min_overlap: float = 0.7) -> float:
    """CornerNet's radius (cells): corners within it keep IoU >= ``min_overlap`` with the box."""
    b1 = h + w
    c1 = w * h * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + math.sqrt(max(b1 * b1 - 4 * c1, 0.0))) / 2
    b2 = 2 * (h + w)
    c2 = (1 - min_overlap) * w * h
    r2 = (b2 + math.sqrt(max(b2 * b2 - 16 * c2, 0.0))) / 2
    a3 = 4 * min_overlap
    b3 = -2 * min_overlap * (h + w)
    c3 = (min_overlap - 1) * w * h
    r3 = (b3 + math.sqrt(max(b3 * b3 - 4 * a3 * c3, 0.0))) / 2
    return min(r1, r2, r3)


def radius_sigma(h: float, w: float) -> float:
    r = max(0, int(gaussian_radius(h, w)))
    return (2 * r + 1) / 6.0


def kernel_sigmas(w: float, h: float, kernel: str) -> tuple[float, float]:
    """(sigma_x, sigma_y) in cells for a box of w x h cells."""
    if kernel == "aspect":
        return max(ASPECT_ALPHA * w / 6.0, MIN_SIGMA), max(ASPECT_ALPHA * h / 6.0, MIN_SIGMA)
    s = radius_sigma(h, w)
    return s, s


def draw_gaussian(hm: np.ndarray, cx: int, cy: int, sx: float, sy: float) -> None:
    """Max-splat exp(-dx^2/2sx^2 - dy^2/2sy^2) centred on cell (cx, cy), truncated at 3 sigma."""
    H, W = hm.shape
    rx, ry = int(3 * sx), int(3 * sy)
    x0, x1 = max(0, cx - rx), min(W, cx + rx + 1)
    y0, y1 = max(0, cy - ry), min(H, cy + ry + 1)
    if x0 >= x1 or y0 >= y1:
        return
    dx = np.arange(x0, x1) - cx
    dy = np.arange(y0, y1) - cy
    g = np.exp(-(dy[:, None] ** 2) / (2 * sy * sy) - (dx[None, :] ** 2) / (2 * sx * sx))
    np.maximum(hm[y0:y1, x0:x1], g.astype(hm.dtype), out=hm[y0:y1, x0:x1])


# --- targets ------------------------------------------------------------------------------

def perspective_vertex_index(alpha: np.ndarray) -> np.ndarray:
    """The perspective keypoint a ``keypoints="one"`` model is trained on: the bottom vertex
    nearest the camera in straight-line distance, from the observation angle ``alpha`` (N,)
    radians -- the same rule (:func:`sc_ros.geometry.keypoints.perspective_keypoint_index`)
    that decode and the solver apply to the network's alpha, so the vertex the solver
    constrains is the vertex the target encoded. (The smallest-depth vertex differs for ~15 %
    of boxes and is a boundary vertex far more often; see the keypoints module.)"""
    return perspective_keypoint_index(alpha)


def encode_targets(gt: ObjectsGT, cfg: ModelConfig, baseline_m: float | None = None) -> dict[str, np.ndarray]:
    """All target maps of one sample (float32 / int64 numpy arrays of fixed shapes).

    ``baseline_m``: the sample's stereo baseline (metres); with ``cfg.disparity_baseline_m`` the
    L-R target is the disparity of the reference baseline (``ModelConfig``; required then).

    Keys: hm (C, Ho, Wo); ind (K,) flat cell index; mask (K,); reg, wh, lr (K, 2);
    wr (K, 1); mask_r (K,) (right box usable); rotbin (K, 2) int64; rotres (K, 2);
    dim (K, 3); cls (K,) int64. Keypoints "four"/"one": vhm (V, Ho, Wo), c2v (K, 2V),
    c2v_mask (K, 2V), vind (K*V,), vreg (K*V, 2), vmask (K*V,). "none": depth (K, 1).
    "w/ Right": hm_r (C, Ho, Wo), ind_r (K,), reg_r (K, 2), mask_hr (K,).
    """
    Wo, Ho = cfg.output_size
    K, C, V = cfg.max_objects, cfg.num_classes, cfg.num_vertices
    priors = cfg.prior_array()
    f32 = np.float32
    t: dict[str, np.ndarray] = {
        "hm": np.zeros((C, Ho, Wo), f32), "ind": np.zeros(K, np.int64), "mask": np.zeros(K, f32),
        "cls": np.zeros(K, np.int64), "reg": np.zeros((K, 2), f32), "wh": np.zeros((K, 2), f32),
        "lr": np.zeros((K, 2), f32), "wr": np.zeros((K, 1), f32), "mask_r": np.zeros(K, f32),
        "rotbin": np.zeros((K, 2), np.int64), "rotres": np.zeros((K, 2), f32), "dim": np.zeros((K, 3), f32),
    }
    if V:
        t.update({
            "vhm": np.zeros((V, Ho, Wo), f32), "c2v": np.zeros((K, 2 * V), f32),
            "c2v_mask": np.zeros((K, 2 * V), f32), "vind": np.zeros(K * V, np.int64),
            "vreg": np.zeros((K * V, 2), f32), "vmask": np.zeros(K * V, f32),
        })
    if cfg.keypoints == "none":
        t["depth"] = np.zeros((K, 1), f32)
    if cfg.right_heads:
        t.update({"hm_r": np.zeros((C, Ho, Wo), f32), "ind_r": np.zeros(K, np.int64),
                  "reg_r": np.zeros((K, 2), f32), "mask_hr": np.zeros(K, f32)})
    if len(gt) == 0:
        return t

    R = float(DOWN_RATIO)
    bl = gt.box_left / R
    ct, ct_int, reg = codec.encode_center(bl)
    wh = codec.encode_size(bl)
    keep = ((wh[:, 0] > 0) & (wh[:, 1] > 0) & (ct_int[:, 0] >= 0) & (ct_int[:, 0] < Wo)
            & (ct_int[:, 1] >= 0) & (ct_int[:, 1] < Ho) & (gt.depth > MIN_DEPTH_M))
    idx = np.flatnonzero(keep)[:K]
    if len(idx) == 0:
        return t
    n = len(idx)
    ct, ct_int, reg, wh, bl = ct[idx], ct_int[idx], reg[idx], wh[idx], bl[idx]
    cls = gt.class_ids[idx]
    br = gt.box_right[idx] / R
    if cfg.disparity_baseline_m is not None:
        if baseline_m is None:
            raise ValueError("encode_targets: the model regresses disparity at a reference baseline "
                             "(disparity_baseline_m), so the sample's baseline_m is needed")
        br = codec.scale_disparity(bl, br, 1.0 / cfg.disparity_scale(baseline_m))
    lr, wr = codec.encode_right(br, ct, ct_int)
    rotbin, rotres = codec.encode_alpha(gt.alpha[idx])
    t["ind"][:n] = ct_int[:, 1] * Wo + ct_int[:, 0]
    t["mask"][:n] = 1
    t["cls"][:n] = cls
    t["reg"][:n], t["wh"][:n], t["lr"][:n], t["wr"][:n] = reg, wh, lr, wr
    t["mask_r"][:n] = gt.right_visible[idx]
    t["rotbin"][:n], t["rotres"][:n] = rotbin, rotres
    t["dim"][:n] = codec.encode_dims(gt.dims[idx], priors[cls])
    for k in range(n):
        sx, sy = kernel_sigmas(wh[k, 0], wh[k, 1], cfg.kernel)
        draw_gaussian(t["hm"][cls[k]], ct_int[k, 0], ct_int[k, 1], sx, sy)

    if V:
        verts = gt.vertices[idx] / R  # (n, 4, 2)
        vdepth = gt.vertex_depth[idx]
        if V == 1:
            pick = perspective_vertex_index(gt.alpha[idx])
            verts = verts[np.arange(n), pick][:, None]
            vdepth = vdepth[np.arange(n), pick][:, None]
        valid = (vdepth > 0.1) & np.all(np.isfinite(verts), axis=-1)
        t["c2v"][:n] = codec.encode_c2v(np.where(valid[..., None], verts, 0.0), ct_int)
        t["c2v_mask"][:n] = np.repeat(valid, 2, axis=1)
        vi, voff = codec.encode_vertex_offset(np.where(valid[..., None], verts, -1.0))
        inmap = valid & (vi[..., 0] >= 0) & (vi[..., 0] < Wo) & (vi[..., 1] >= 0) & (vi[..., 1] < Ho)
        t["vind"][: n * V] = np.where(inmap, vi[..., 1] * Wo + vi[..., 0], 0).reshape(-1)
        t["vreg"][: n * V] = voff.reshape(-1, 2)
        t["vmask"][: n * V] = inmap.reshape(-1)
        for k in range(n):
            s = radius_sigma(wh[k, 1], wh[k, 0])
            for j in range(V):
                if inmap[k, j]:
                    draw_gaussian(t["vhm"][j], vi[k, j, 0], vi[k, j, 1], s, s)
    if cfg.keypoints == "none":
        t["depth"][:n] = codec.encode_depth(gt.depth[idx])
    if cfg.right_heads:
        ctr = np.stack([(br[:, 0] + br[:, 2]) / 2, ct[:, 1]], axis=1)
        ctr_int = np.floor(ctr).astype(np.int64)
        ok = gt.right_visible[idx] & (ctr_int[:, 0] >= 0) & (ctr_int[:, 0] < Wo)
        t["ind_r"][:n] = np.where(ok, ctr_int[:, 1] * Wo + np.clip(ctr_int[:, 0], 0, Wo - 1), 0)
        t["reg_r"][:n] = ctr - ctr_int
        t["mask_hr"][:n] = ok
        for k in np.flatnonzero(ok):
            sx, sy = kernel_sigmas(wr[k, 0], wh[k, 1], cfg.kernel)
            draw_gaussian(t["hm_r"][cls[k]], ctr_int[k, 0], ctr_int[k, 1], sx, sy)
    return t


def ideal_raw_outputs(t: dict[str, np.ndarray], cfg: ModelConfig, alpha: np.ndarray | None = None) -> dict:
    """Raw head maps (numpy, (C, Ho, Wo) each) that a perfect network would output for ``t``.

    Heatmaps become logits of the target heatmaps; every regression head holds its target
    at the object's cell. ``alpha`` (the encoded objects' angles, in target order) sets the
    orientation head through :func:`codec.ideal_rot`. Used by the per-head round trips.
    """
    Wo, Ho = cfg.output_size
    spec = cfg.head_spec()
    out = {k: np.zeros((c, Ho, Wo), np.float64) for k, c in spec.items()}
    eps = 1e-4

    def logit(p):
        p = np.clip(p, eps, 1 - eps)
        return np.log(p / (1 - p))

    out["hm"] = logit(t["hm"].astype(np.float64))
    n = int(t["mask"].sum())
    ys, xs = np.divmod(t["ind"][:n], Wo)
    out["reg"][:, ys, xs] = t["reg"][:n].T
    out["wh"][:, ys, xs] = t["wh"][:n].T
    out["lr"][:, ys, xs] = t["lr"][:n].T
    out["wr"][:, ys, xs] = codec.raw_from_positive(t["wr"][:n]).T
    out["dim"][:, ys, xs] = t["dim"][:n].T
    if alpha is not None:
        out["rot"][:, ys, xs] = codec.ideal_rot(alpha[:n]).T
    if "vhm" in spec:
        out["vhm"] = logit(t["vhm"].astype(np.float64))
        out["c2v"][:, ys, xs] = t["c2v"][:n].T
        m = t["vmask"] > 0
        vy, vx = np.divmod(t["vind"][m], Wo)
        out["vreg"][:, vy, vx] = t["vreg"][m].T
    if "depth" in spec:
        out["depth"][:, ys, xs] = codec.raw_from_positive(t["depth"][:n]).T
    if "hm_r" in spec:
        out["hm_r"] = logit(t["hm_r"].astype(np.float64))
        m = t["mask_hr"] > 0
        ry, rx = np.divmod(t["ind_r"][m], Wo)
        out["reg_r"][:, ry, rx] = t["reg_r"][m].T
    return out
