"""Z-buffered rasteriser of planar textured polygons (numpy + OpenCV), for the synthetic scenes.

Frames and units: polygon vertices are 3D points in metres in the reference frame (left
rectified camera frame, x right, y down, z forward); a view is a 3x4 projection matrix ``P``
(pixels). Pixel centres are at integer coordinates (KITTI / OpenCV convention).

Why this design (speed at 1242x375 on one core):

- every face is planar, so its inverse camera depth ``1/w`` is an *affine* function of the
  pixel (u, v) (``w = P[2] . (X, 1)``); the z-buffer compares ``1/w`` per pixel inside the
  face's bounding rectangle only, which costs two broadcast operations per face;
- the face's pixels come from ``cv2.fillConvexPoly`` (or ``fillPoly``) with sub-pixel vertices;
- textures are 1-channel tiles mapped by the exact plane homography with
  ``cv2.warpPerspective`` (wrap-around tiling) and coloured through a per-face 256-entry
  RGB lookup table (two-colour ramp x lighting), so surface detail is attached to the surface
  and therefore consistent between the two views.

Faces are single-sided (back faces are culled: their normal points away from the camera).
Background faces (``zbuf=False``, the ground) are painted in list order without a depth test
and write no depth; every other face is depth-tested and writes depth and its object id.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

_SHIFT = 4  # sub-pixel bits for cv2 polygon filling
_ONE = 1 << _SHIFT
NEAR = 0.3  # metres: faces are clipped at this camera depth


@dataclass
class FaceSet:
    """Polygons in the reference frame, concatenated (see module docstring).

    - ``verts`` (V, 3) metres; face ``f`` uses ``verts[start[f]:start[f+1]]`` (>= 3, in order
      around the polygon);
    - ``normal`` (F, 3) outward unit normals (the visible side);
    - ``obj`` (F,) int object id (0 = background/unlabelled, > 0 an object);
    - ``mat`` (F,) int index into the material LUT table given at render time;
    - ``tex`` (F,) int texture index, -1 for a flat colour (LUT entry 255);
    - ``tex_axes`` (F, 3, 3): columns e1, e2, o (metres); texel (s, t) sits at ``o + s e1 + t e2``;
    - ``shade`` (F,) brightness factor (lighting), applied to the face's LUT;
    - ``zbuf`` (F,) bool: depth-tested (True) or background paint (False);
    - ``convex`` (F,) bool: convex polygon (fast fill) or not;
    - ``detail`` (F,) bool: a detail face (decals, small parts), skipped for small objects.
    """

    verts: np.ndarray
    start: np.ndarray
    normal: np.ndarray
    obj: np.ndarray
    mat: np.ndarray
    tex: np.ndarray
    tex_axes: np.ndarray
    shade: np.ndarray
    zbuf: np.ndarray
    convex: np.ndarray
    detail: np.ndarray

    @property
    def n_faces(self) -> int:
        return int(self.start.size - 1)

    @staticmethod
    def concat(parts: list[FaceSet]) -> FaceSet:
        parts = [p for p in parts if p.n_faces > 0]
        if not parts:
            return FaceSet.empty()
        offs = np.cumsum([0] + [p.verts.shape[0] for p in parts])
        start = np.concatenate([p.start[:-1] + o for p, o in zip(parts, offs[:-1])] + [offs[-1:]])
        return FaceSet(
            verts=np.concatenate([p.verts for p in parts]),
            start=start.astype(np.int64),
            normal=np.concatenate([p.normal for p in parts]),
            obj=np.concatenate([p.obj for p in parts]),
            mat=np.concatenate([p.mat for p in parts]),
            tex=np.concatenate([p.tex for p in parts]),
            tex_axes=np.concatenate([p.tex_axes for p in parts]),
            shade=np.concatenate([p.shade for p in parts]),
            zbuf=np.concatenate([p.zbuf for p in parts]),
            convex=np.concatenate([p.convex for p in parts]),
            detail=np.concatenate([p.detail for p in parts]),
        )

    def subset(self, idx: np.ndarray) -> FaceSet:
        """The faces ``idx`` (in that order)."""
        idx = np.asarray(idx, np.int64)
        counts = self.start[idx + 1] - self.start[idx]
        new_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        vidx = np.repeat(self.start[idx] - new_start[:-1], counts) + np.arange(int(new_start[-1]))
        return FaceSet(self.verts[vidx], new_start, self.normal[idx], self.obj[idx], self.mat[idx], self.tex[idx],
                       self.tex_axes[idx], self.shade[idx], self.zbuf[idx], self.convex[idx], self.detail[idx])

    @staticmethod
    def empty() -> FaceSet:
        return FaceSet(np.zeros((0, 3)), np.zeros(1, np.int64), np.zeros((0, 3)), np.zeros(0, np.int32),
                       np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros((0, 3, 3)), np.zeros(0),
                       np.zeros(0, bool), np.zeros(0, bool), np.zeros(0, bool))


@dataclass
class ViewBuffers:
    """Output of one view: colour (H, W, 3) uint8 RGB, inverse depth (H, W) float32 (1/m,
    0 = nothing depth-tested there), object ids (H, W) int16 (0 = background)."""

    image: np.ndarray
    inv_depth: np.ndarray
    ids: np.ndarray


def camera_centre(P: np.ndarray) -> np.ndarray:
    """Centre (3,) in metres of the camera with 3x4 projection ``P``."""
    return -np.linalg.solve(P[:, :3], P[:, 3])


def _clip_near(poly: np.ndarray, P: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a 3D polygon (k, 3) to camera depth >= ``near``."""
    w = poly @ P[2, :3] + P[2, 3]
    out = []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        wa, wb = w[i], w[(i + 1) % k]
        if wa >= near:
            out.append(a)
        if (wa >= near) != (wb >= near):
            t = (near - wa) / (wb - wa)
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


class _FaceView:
    """Per-view projected face data (vectorised over faces)."""

    def __init__(self, faces: FaceSet, P: np.ndarray, width: int, height: int):
        M, p4 = P[:, :3], P[:, 3]
        self.P = P
        h = faces.verts @ M.T + p4
        self.w = h[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            self.uv = h[:, :2] / h[:, 2:3]
        s = faces.start[:-1]
        v0 = faces.verts[s]
        self.wmin = np.minimum.reduceat(self.w, s) if s.size else np.zeros(0)
        self.umin = np.minimum.reduceat(self.uv[:, 0], s) if s.size else np.zeros(0)
        self.umax = np.maximum.reduceat(self.uv[:, 0], s) if s.size else np.zeros(0)
        self.vmin = np.minimum.reduceat(self.uv[:, 1], s) if s.size else np.zeros(0)
        self.vmax = np.maximum.reduceat(self.uv[:, 1], s) if s.size else np.zeros(0)
        # 1/w = q . (u, v, 1) on the face plane n.X = d (module docstring).
        Minv = np.linalg.inv(M)
        nM = faces.normal @ Minv                                   # (F, 3) = (Minv^T n)^T
        d = np.einsum("ij,ij->i", faces.normal, v0)
        den = d + nM @ p4
        with np.errstate(divide="ignore", invalid="ignore"):
            self.q = nM / den[:, None]
        # Texture homographies image <- texel: [M e1, M e2, M o + p4].
        E = faces.tex_axes                                         # (F, 3, 3)
        Hm = np.einsum("ij,fjk->fik", M, E)
        Hm[:, :, 2] += p4
        self.H = Hm
        self.width, self.height = width, height


def _polygon_area(uv: np.ndarray) -> float:
    x, y = uv[:, 0], uv[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _bands(uv: np.ndarray, x0: int, x1: int, y0: int, y1: int) -> list[tuple[int, int, int, int]]:
    """Row bands (x0, x1, y0, y1) covering a convex polygon ``uv`` (k, 2) within the rectangle,
    each with the polygon's column range over its rows (+1 px margin for the rasteriser). Bands
    are ``_BAND`` rows or more: at most ``_MAX_BANDS`` per polygon (each costs a few calls)."""
    step = max(_BAND, -(-(y1 - y0) // _MAX_BANDS))
    edges_y = np.arange(y0, y1 + step, step, dtype=np.float64)
    edges_y[-1] = min(edges_y[-1], y1)
    ya, yb = edges_y[:-1] - 0.5, edges_y[1:] + 0.5
    p, q = uv, np.roll(uv, -1, axis=0)
    lo = np.full(len(ya), np.inf)
    hi = np.full(len(ya), -np.inf)
    for yy in (ya, yb):                      # polygon edges crossing the band boundaries
        t = (yy[:, None] - p[None, :, 1]) / np.where(q[:, 1] == p[:, 1], np.nan, q[:, 1] - p[:, 1])[None, :]
        ok = (t >= 0) & (t <= 1)
        xx = p[None, :, 0] + t * (q[None, :, 0] - p[None, :, 0])
        lo = np.minimum(lo, np.where(ok, xx, np.inf).min(axis=1))
        hi = np.maximum(hi, np.where(ok, xx, -np.inf).max(axis=1))
    inside = (uv[None, :, 1] >= ya[:, None]) & (uv[None, :, 1] <= yb[:, None])  # vertices in the band
    lo = np.minimum(lo, np.where(inside, uv[None, :, 0], np.inf).min(axis=1))
    hi = np.maximum(hi, np.where(inside, uv[None, :, 0], -np.inf).max(axis=1))
    out = []
    for i in range(len(ya)):
        if not np.isfinite(lo[i]):
            continue
        c0, c1 = max(int(np.floor(lo[i])) - 1, x0), min(int(np.ceil(hi[i])) + 2, x1)
        if c1 > c0:
            out.append((c0, c1, int(edges_y[i]), int(edges_y[i + 1])))
    return out


_RAMP_T = np.linspace(0.0, 1.0, 256)[:, None]
_BAND = 16          # rows per band when a large face's bounding box is mostly empty
_MAX_BANDS = 10
_BIG_ROI = 12000    # pixels: faces with a larger bounding box are considered for banding
_TINY = 400         # pixels: faces with a smaller bounding box are drawn in a flat colour
_NEAREST_BEYOND = 12.0  # metres: faces wholly beyond this depth sample textures with nearest neighbour
_STACK_LIMIT = 60000  # faces x bounding-box pixels: objects below are drawn in one vectorised pass


@dataclass
class Silhouette:
    """An object's own silhouette in one view: uint8 ``mask`` (1 = covered) whose top-left
    pixel is (x0, y0)."""

    x0: int
    y0: int
    mask: np.ndarray

    def count(self) -> int:
        return int(cv2.countNonZero(self.mask))


def render_view(faces: FaceSet, P: np.ndarray, width: int, height: int, ramps: np.ndarray, gain: np.ndarray,
                textures: list[np.ndarray], tile_means: list[int], background: np.ndarray,
                after_background=None, silhouettes: dict[int, Silhouette] | None = None,
                draw: np.ndarray | None = None) -> ViewBuffers:
    """Rasterise ``faces`` seen through ``P`` into a ``width`` x ``height`` view.

    - ``ramps`` (n_materials, 2, 3): two-colour ramps (RGB 0..255) indexed by ``faces.mat``;
      texel value t in 0..255 gets ``(A + (B - A) t/255) * gain * shade`` (flat faces: t = 255,
      faces too small to texture: t = the tile's mean ``tile_means``).
    - ``textures``: 1-channel uint8 tiles indexed by ``faces.tex``.
    - ``background`` (H, W, 3) uint8: initial image (the sky), copied.
    - ``after_background(image, ground)``: called once after the background faces are painted
      and before any depth-tested face, with a uint8 mask of the pixels showing horizontal
      background (the ground; used for ground shadows).
    - ``silhouettes``: if a dict is given, it receives for every object id > 0 its own
      silhouette (all its drawn front faces, ignoring every other object).
    - ``draw`` (F,) bool: faces to consider (level of detail); default all.
    """
    img = background.copy()
    zb = np.zeros((height, width), np.float32)
    ids = np.zeros((height, width), np.int16)
    nf = faces.n_faces
    keep = np.zeros(nf, bool)
    if nf:
        # Cull first (back faces, off-image, behind the cameras, level of detail), then set up
        # only the faces that remain.
        h = faces.verts @ P[:, :3].T + P[:, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = h[:, :2] / h[:, 2:3]
        s0 = faces.start[:-1]
        C = camera_centre(P)
        front = np.einsum("ij,ij->i", faces.normal, C[None, :] - faces.verts[s0]) > 1e-9
        wmax = np.maximum.reduceat(h[:, 2], s0)
        u, v = uv[:, 0], uv[:, 1]
        keep = front & (wmax > NEAR) & (np.maximum.reduceat(u, s0) >= -0.5) & \
            (np.minimum.reduceat(u, s0) <= width - 0.5) & (np.maximum.reduceat(v, s0) >= -0.5) & \
            (np.minimum.reduceat(v, s0) <= height - 0.5)
        if draw is not None:
            keep &= draw
    if not keep.any():
        if after_background is not None:
            after_background(img, np.ones((height, width), np.uint8))
        return ViewBuffers(img, zb, ids)
    faces = faces.subset(np.flatnonzero(keep))
    nf = faces.n_faces
    keep = np.ones(nf, bool)
    fv = _FaceView(faces, P, width, height)
    xs = np.arange(width, dtype=np.float32)
    ys = np.arange(height, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        X0 = np.clip(np.floor(fv.umin), 0, width).astype(np.int64)
        X1 = np.clip(np.ceil(fv.umax) + 1, 0, width).astype(np.int64)
        Y0 = np.clip(np.floor(fv.vmin), 0, height).astype(np.int64)
        Y1 = np.clip(np.ceil(fv.vmax) + 1, 0, height).astype(np.int64)
    # Flat colours of every face (texturing skipped for faces covering only a few pixels).
    textured = faces.tex >= 0
    tiny = textured & ((X1 - X0) * (Y1 - Y0) < _TINY)
    means = np.array(tile_means, np.float64)
    t_flat = np.where(textured, means[np.maximum(faces.tex, 0)], 255.0) / 255.0
    A, B = ramps[faces.mat, 0], ramps[faces.mat, 1]
    k_face = gain[None, :] * faces.shade[:, None]
    flat = np.minimum((A + (B - A) * t_flat[:, None]) * k_face, 255.0).astype(np.uint8)
    detH = np.abs(np.linalg.det(fv.H))
    P16 = np.round(np.nan_to_num(fv.uv, nan=0.0, posinf=0.0, neginf=0.0).clip(-1e6, 1e6) * _ONE).astype(np.int64)
    qx = fv.q[:, 0].astype(np.float32)
    qy = fv.q[:, 1].astype(np.float32)
    interp = np.where(fv.wmin < _NEAREST_BEYOND, cv2.INTER_LINEAR, cv2.INTER_NEAREST)
    tex_use = np.where(textured & ~tiny & (detH > 1e-12), faces.tex, -1)

    # Object silhouettes: one mask per object over its bounding rectangle in this view.
    objf = np.flatnonzero(keep & faces.zbuf & (faces.obj > 0))
    sil_roi: dict[int, tuple[int, int, int, int]] = {}
    if objf.size:
        objf = objf[np.argsort(faces.obj[objf], kind="stable")]
        co = faces.obj[objf]
        lo = np.concatenate([[0], np.flatnonzero(np.diff(co)) + 1])
        hi = np.concatenate([lo[1:], [objf.size]])
        gx0, gx1 = np.minimum.reduceat(X0[objf], lo), np.maximum.reduceat(X1[objf], lo)
        gy0, gy1 = np.minimum.reduceat(Y0[objf], lo), np.maximum.reduceat(Y1[objf], lo)
        clip_any = np.maximum.reduceat((fv.wmin[objf] < NEAR).astype(np.int64), lo) > 0
        cost = (gx1 - gx0) * (gy1 - gy0) * (hi - lo)
        stack_ok = (cost <= _STACK_LIMIT) & ~clip_any & (gx1 > gx0) & (gy1 > gy0)
        stacked = {int(co[lo[g]]): objf[lo[g]:hi[g]] for g in np.flatnonzero(stack_ok).tolist()}
        for g in range(lo.size):
            sil_roi[int(co[lo[g]])] = (int(gx0[g]), int(gx1[g]), int(gy0[g]), int(gy1[g]))
    else:
        stacked = {}
    if silhouettes is not None:
        for oid, (x0, x1, y0, y1) in sil_roi.items():
            if x1 > x0 and y1 > y0:
                silhouettes[oid] = Silhouette(x0, y0, np.zeros((y1 - y0, x1 - x0), np.uint8))
    in_stack = np.zeros(nf, bool)
    for fs in stacked.values():
        in_stack[fs] = True
    # Background faces are painted front to back (reverse list order) into the pixels not yet
    # covered: the same picture as painting them in list order, without drawing hidden pixels.
    order = np.concatenate([np.flatnonzero(~faces.zbuf & keep)[::-1], np.flatnonzero(faces.zbuf & keep & ~in_stack)])
    n_bg = int((~faces.zbuf & keep).sum())
    covered = np.zeros((height, width), np.uint8)       # background pixels painted so far
    walls = np.zeros((height, width), np.uint8)         # ... by vertical faces (no ground shadows there)

    # Python lists: scalar access to them is much cheaper than to numpy arrays.
    wmin_l, conv_l, obj_l, zb_l = fv.wmin.tolist(), faces.convex.tolist(), faces.obj.tolist(), faces.zbuf.tolist()
    x0_l, x1_l, y0_l, y1_l = X0.tolist(), X1.tolist(), Y0.tolist(), Y1.tolist()
    tex_l, interp_l, start_l, qf_l = tex_use.tolist(), interp.tolist(), faces.start.tolist(), fv.q.tolist()
    # Polygon areas (shoelace, vectorised over faces) for the banding decision.
    s0 = faces.start[:-1]
    nxt = np.arange(faces.verts.shape[0]) + 1
    nxt[faces.start[1:] - 1] = s0
    uvc = np.nan_to_num(fv.uv, nan=0.0, posinf=0.0, neginf=0.0)
    cross = uvc[:, 0] * uvc[nxt, 1] - uvc[nxt, 0] * uvc[:, 1]
    area_l = (0.5 * np.abs(np.add.reduceat(cross, s0))).tolist()
    qx_l, qy_l = qx.tolist(), qy.tolist()
    mat_l, shade_l = faces.mat.tolist(), faces.shade.tolist()
    vertical_l = (np.abs(faces.normal[:, 1]) < 0.3).tolist()
    lut_cache: dict[tuple[int, float], np.ndarray] = {}
    for rank, f in enumerate(order.tolist() + [-1]):
        if rank == n_bg and after_background is not None:
            after_background(img, 1 - walls)
        if f < 0:
            break
        a, b = start_l[f], start_l[f + 1]
        clipped = wmin_l[f] < NEAR
        if clipped:
            poly3 = _clip_near(faces.verts[a:b], P, NEAR)
            if len(poly3) < 3:
                continue
            hh = poly3 @ P[:, :3].T + P[:, 3]
            uv = hh[:, :2] / hh[:, 2:3]
            x0 = max(int(np.floor(uv[:, 0].min())), 0)
            x1 = min(int(np.ceil(uv[:, 0].max())) + 1, width)
            y0 = max(int(np.floor(uv[:, 1].min())), 0)
            y1 = min(int(np.ceil(uv[:, 1].max())) + 1, height)
            pts_abs = np.round(uv * _ONE).astype(np.int64)
        else:
            uv = fv.uv[a:b]
            x0, x1, y0, y1 = x0_l[f], x1_l[f], y0_l[f], y1_l[f]
            pts_abs = P16[a:b]
        if x1 <= x0 or y1 <= y0:
            continue
        oid, zbuf, tex = obj_l[f], zb_l[f], tex_l[f]
        if tex >= 0:
            key = (mat_l[f], shade_l[f])          # e.g. the distance pieces of one ground strip
            lut8 = lut_cache.get(key)
            if lut8 is None:
                lut8 = lut_cache[key] = np.minimum((A[f] + (B[f] - A[f]) * _RAMP_T) * k_face[f],
                                                   255.0).astype(np.uint8)[:, None, :]
            Hf = fv.H[f]
        # Large, mostly empty rectangles (long thin ground strips) are processed in row bands
        # whose column ranges come from the polygon itself.
        roi_px = (y1 - y0) * (x1 - x0)
        if roi_px > _BIG_ROI and (_polygon_area(uv) if clipped else area_l[f]) < 0.75 * roi_px:
            if vertical_l[f]:    # walls: column bands fit their vertical edges
                bands = [(a0, a1, b0, b1) for b0, b1, a0, a1 in _bands(uv[:, ::-1], y0, y1, x0, x1)]
            else:
                bands = _bands(uv, x0, x1, y0, y1)
        else:
            bands = [(x0, x1, y0, y1)]
        q0, q1, q2 = qf_l[f]
        own = silhouettes.get(oid) if (silhouettes is not None and oid > 0 and zbuf) else None
        for bx0, bx1, by0, by1 in bands:
            bh, bw = by1 - by0, bx1 - bx0
            pts = (pts_abs - (bx0 << _SHIFT, by0 << _SHIFT)).astype(np.int32)
            m = np.zeros((bh, bw), np.uint8)
            if conv_l[f]:
                cv2.fillConvexPoly(m, pts, 1, cv2.LINE_8, _SHIFT)
            else:
                cv2.fillPoly(m, [pts], 1, cv2.LINE_8, _SHIFT)
            if not zbuf:
                cov = covered[by0:by1, bx0:bx1]
                cv2.subtract(m, cov, dst=m)                 # only where nothing nearer is painted
                cx, cy, cw, ch = cv2.boundingRect(m)
                if cw == 0:
                    continue
                cv2.bitwise_or(cov, m, dst=cov)
                if vertical_l[f]:
                    wr = walls[by0:by1, bx0:bx1]
                    cv2.bitwise_or(wr, m, dst=wr)
                m = m[cy:cy + ch, cx:cx + cw]
                bx0, by0 = bx0 + cx, by0 + cy
                bx1, by1, bh, bw = bx0 + cw, by0 + ch, ch, cw
            sel = m.view(bool)
            if zbuf:
                if own is not None:
                    sub = own.mask[by0 - own.y0:by1 - own.y0, bx0 - own.x0:bx1 - own.x0]
                    np.bitwise_or(sub, m, out=sub)
                # 1/w relative to the band's corner (float64 constant): no cancellation in float32
                c0 = q2 + q0 * bx0 + q1 * by0
                inv = (xs[:bw] * qx_l[f])[None, :] + (ys[:bh] * qy_l[f] + np.float32(c0))[:, None]
                zr = zb[by0:by1, bx0:bx1]
                sel &= inv > zr
                np.copyto(zr, inv, where=sel)
                np.copyto(ids[by0:by1, bx0:bx1], oid, where=sel)
            imr = img[by0:by1, bx0:bx1]
            # cv2.copyTo with a uint8 mask is ~40x faster than numpy's masked 3-channel copy
            # on large areas; on small ones a boolean assignment is one call.
            if tex < 0:
                if bh * bw < 2000:
                    imr[sel] = flat[f]
                    continue
                src = np.empty((bh, bw, 3), np.uint8)
                src[:] = flat[f]
            else:
                Hr = Hf.copy()
                Hr[0] -= bx0 * Hr[2]
                Hr[1] -= by0 * Hr[2]
                tx = cv2.warpPerspective(textures[tex], Hr, (bw, bh), flags=interp_l[f], borderMode=cv2.BORDER_WRAP)
                src = cv2.applyColorMap(tx, lut8)  # a 256-entry RGB lookup, ~6x faster than np.take
            cv2.copyTo(src, sel.view(np.uint8), imr)
    for oid, fs in stacked.items():
        _draw_stacked(oid, fs, fv, X0, X1, Y0, Y1, P16, start_l, qx, qy, flat, xs, ys, img, zb, ids,
                      silhouettes.get(oid) if silhouettes is not None else None)
    return ViewBuffers(img, zb, ids)


def _draw_stacked(oid, fs, fv, X0, X1, Y0, Y1, P16, start_l, qx, qy, flat, xs, ys, img, zb, ids,
                  own: Silhouette | None) -> None:
    """Draw all faces ``fs`` of one small object at once, flat-coloured, with an exact per-pixel
    depth test (the nearest covering face wins)."""
    x0, x1 = int(X0[fs].min()), int(X1[fs].max())
    y0, y1 = int(Y0[fs].min()), int(Y1[fs].max())
    h, w, k = y1 - y0, x1 - x0, len(fs)
    masks = np.zeros((k, h, w), np.uint8)
    off = (x0 << _SHIFT, y0 << _SHIFT)
    for j, f in enumerate(fs.tolist()):
        cv2.fillConvexPoly(masks[j], (P16[start_l[f]:start_l[f + 1]] - off).astype(np.int32), 1, cv2.LINE_8, _SHIFT)
    q = fv.q[fs]
    c0 = (q[:, 2] + q[:, 0] * x0 + q[:, 1] * y0).astype(np.float32)
    inv = qx[fs][:, None, None] * xs[:w][None, None, :] + (qy[fs][:, None] * ys[:h][None, :] + c0[:, None])[:, :, None]
    inv = np.where(masks.view(bool), inv, np.float32(-1.0))
    best = inv.argmax(axis=0)
    binv = np.take_along_axis(inv, best[None], axis=0)[0]
    if own is not None:
        sub = own.mask[y0 - own.y0:y1 - own.y0, x0 - own.x0:x1 - own.x0]
        sub |= (binv > 0).view(np.uint8)
    zr = zb[y0:y1, x0:x1]
    sel = binv > zr
    np.copyto(zr, binv, where=sel)
    np.copyto(ids[y0:y1, x0:x1], oid, where=sel)
    if k <= 256:
        lut = np.zeros((256, 1, 3), np.uint8)
        lut[:k, 0] = flat[fs]
        col = cv2.applyColorMap(best.astype(np.uint8), lut)
    else:
        col = np.take(flat[fs], best, axis=0)
    cv2.copyTo(col, sel.view(np.uint8), img[y0:y1, x0:x1])
