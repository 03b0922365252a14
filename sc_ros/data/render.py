"""Render a synthetic ``Scene`` into a rectified stereo pair (both views z-buffered).

Both views rasterise the same 3D polygons through their own full 3x4 ``P`` (``P_left`` /
``P_right``), so occlusion, texture and disparity are consistent between them by
construction. Lighting: Lambert (ambient + sun) per face, cast and contact shadows on the
ground; then per-view optics blur, exposure/gain and sensor noise (from a precomputed noise
pool, so the per-frame cost is one OpenCV call).

Pixels (``supersample``). With ``supersample`` = 1 each pixel shows the polygon that covers its
centre: an edge moves in whole pixels, in each view on its own. A camera integrates light over
the pixel's area, so an edge a quarter pixel further moves a quarter of its contrast into the
next pixel; with hard edges the disparity of an edge is rounded, and dense alignment, which
matches to a fraction of a pixel, stops there. Measured (session 19, 60 frames of seed 559,
ground-truth car boxes started 4 % off in depth and aligned): median depth error at 10-20 /
30-40 / 40-60 m 0.055 / 0.35 / 0.99 m with one sample per pixel, 0.031 / 0.13 / 0.42 m with
3 x 3 (2 x 2: 0.032 / 0.17 / 0.55). ``supersample`` = k renders both views at k times the size (each pixel a k x k
grid of samples, ``P`` scaled about pixel centres) and averages each k x k block (area
integration, ``cv2.INTER_AREA``); object ids and inverse depth are the sample nearest each
pixel's centre, silhouettes likewise, so the labels count pixels as a 1x render would. With an
odd k (the generator's default is 3) that sample *is* the pixel centre (a 1x render's polygon
fill also takes pixels an edge only grazes, up to half a pixel more); with an even k it sits
1/(2k) px off it. Level of detail is judged on the 1x camera (the same faces at every k). Cost:
k^2 the raster work (a KITTI-size frame in about 0.06 / 0.11 / 0.25 s at k = 1 / 2 / 3 on this
2-core EPYC, scene sampling included).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sc_ros.data import meshes as M
from sc_ros.data.raster import FaceSet, Silhouette, ViewBuffers, render_view
from sc_ros.data.scene import Scene
from sc_ros.data.textures import TextureBank
from sc_ros.geometry.box3d import corners
from sc_ros.geometry.camera import StereoCamera

_NOISE_SD = 20.0  # std of the precomputed noise pool (grey levels), centred on 128
LOD_PX = 30.0     # objects shorter than this (pixels) are drawn without detail faces


@dataclass
class StereoRender:
    """Both views of one scene, plus per-object silhouette masks of the left view."""

    left: ViewBuffers
    right: ViewBuffers
    left_silhouette: dict[int, Silhouette]   # obj_id -> own silhouette in the left view
    faces: FaceSet


def noise_pool(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """uint8 noise centred on 128 with std ``_NOISE_SD``, long enough for random offsets."""
    n = width * height * 3
    return np.clip(np.round(128 + _NOISE_SD * rng.standard_normal(n + n // 2 + 1)), 0, 255).astype(np.uint8)


def assemble(scene: Scene) -> tuple[FaceSet, np.ndarray]:
    """All faces of the scene (background first) and their colour ramps (n_mat, 2, 3)."""
    parts = [scene.background]
    ramps = [scene.bg_ramps]
    off = len(scene.bg_ramps)
    for obj in scene.objects:
        parts.append(M.place(obj.template, obj.dims, obj.location, obj.rotation_y, obj.obj_id, off, obj.tex_map))
        ramps.append(obj.ramps)
        off += obj.ramps.shape[0]
    return FaceSet.concat(parts), np.concatenate(ramps)


def _shade(faces: FaceSet, scene: Scene) -> np.ndarray:
    L = scene.light
    up_n = -(faces.normal @ np.array([0.0, 1.0, 0.0]))
    lam = np.maximum(faces.normal @ L.sun, 0.0)
    return L.ambient * (0.8 + 0.2 * up_n) + L.sun_k * lam


def _sky(scene: Scene, P: np.ndarray, width: int, height: int) -> np.ndarray:
    """Sky gradient by elevation above the horizon (identical for both rectified views)."""
    g = scene.ground
    # Image row of the horizon at the image centre: vanishing line of the ground plane.
    Minv = np.linalg.inv(P[:, :3])
    v = np.arange(height, dtype=np.float64)
    rays = np.stack([np.full(height, width / 2.0), v, np.ones(height)], axis=1) @ Minv.T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    elev = np.clip(rays @ g.up, 0.0, 1.0)          # sin(elevation)
    w = np.sqrt(elev / 0.5).clip(0, 1)[:, None]
    L = scene.light
    col = (L.sky_horizon * (1 - w) + L.sky_top * w) * L.white * L.exposure
    row = np.clip(col, 0, 255).astype(np.uint8)
    return cv2.resize(row[:, None, :], (width, height), interpolation=cv2.INTER_NEAREST)


def _shadow_polys(scene: Scene) -> list[tuple[np.ndarray, float]]:
    """Ground polygons (3D, reference frame) darkened under objects (contact shadow: the grown
    footprint) and, in sunshine, behind them (the box's shadow cast along the sun direction)."""
    g, L = scene.ground, scene.light
    if not scene.objects:
        return []
    objs = scene.objects
    C = corners(np.array([o.dims for o in objs]), np.array([o.location for o in objs]),
                np.array([o.rotation_y for o in objs]))                      # (N, 8, 3)
    lift = 0.01 * g.up
    foot = C[:, :4]
    centre = foot.mean(axis=1, keepdims=True)
    grow = np.array([0.12 if o.cls in ("Car", "Van") else 0.06 for o in objs])
    half_diag = np.maximum(np.linalg.norm(foot[:, 0] - centre[:, 0], axis=1), 1e-3)
    fp = centre + (foot - centre) * (1.0 + grow / half_diag)[:, None, None] + lift
    out = [(p, L.contact_k) for p in fp]
    if L.sunny:
        top = C[:, 4:]
        hgt = top @ g.up + g.height                                       # height above the ground
        s_up = max(float(L.sun @ g.up), 0.2)
        proj = top - (hgt / s_up)[..., None] * L.sun
        foot_pt = g.point(np.array(0.0), np.array(0.0))
        rel = np.concatenate([foot, proj], axis=1) - foot_pt
        ab = np.stack([rel @ g.e_a, rel @ g.e_b], axis=-1).astype(np.float32)
        for k in range(len(objs)):
            hull = cv2.convexHull(ab[k]).reshape(-1, 2).astype(np.float64)
            out.append((g.point(hull[:, 0], hull[:, 1]) + lift, L.shadow_k))
    return out


def _shadow_painter(polys, P: np.ndarray, width: int, height: int):
    """Darken the ground inside the shadow polygons (after the ground, before anything else)."""
    def paint(img: np.ndarray, ground: np.ndarray) -> None:
        if not polys:
            return
        sizes = [len(p) for p, _ in polys]
        h = np.concatenate([p for p, _ in polys]) @ P[:, :3].T + P[:, 3]
        ok_pt = h[:, 2] >= 0.3
        uv = np.round(h[:, :2] / np.where(ok_pt, h[:, 2], 1.0)[:, None] * 16).astype(np.int64)
        groups: dict[float, list[np.ndarray]] = {}
        start = 0
        for (_, k), n in zip(polys, sizes):
            if ok_pt[start:start + n].all():
                groups.setdefault(k, []).append(uv[start:start + n])
            start += n
        for k_val, pts in groups.items():
            allp = np.concatenate(pts) / 16.0
            x0, y0 = max(int(np.floor(allp[:, 0].min())), 0), max(int(np.floor(allp[:, 1].min())), 0)
            x1 = min(int(np.ceil(allp[:, 0].max())) + 1, width)
            y1 = min(int(np.ceil(allp[:, 1].max())) + 1, height)
            if x1 <= x0 or y1 <= y0:
                continue
            mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
            off = np.array([x0 * 16, y0 * 16])
            cv2.fillPoly(mask, [(p - off).astype(np.int32) for p in pts], 1, cv2.LINE_8, 4)
            cv2.bitwise_and(mask, ground[y0:y1, x0:x1], dst=mask)  # shadows fall on the ground only
            roi = img[y0:y1, x0:x1]
            table = np.round(np.arange(256) * k_val).astype(np.uint8)
            cv2.copyTo(cv2.LUT(roi, table), mask, roi)
    return paint


def _scaled_camera(cam: StereoCamera, k: int) -> StereoCamera:
    """``cam`` at k times the size, pixel centres kept: pixel u of ``cam`` spans samples
    k u .. k u + k - 1, whose centres average to k u + (k - 1) / 2."""
    S = np.array([[k, 0.0, (k - 1) / 2.0], [0.0, k, (k - 1) / 2.0], [0.0, 0.0, 1.0]])
    return StereoCamera(S @ cam.P_left, S @ cam.P_right, k * cam.width, k * cam.height)


def _downsample(v: ViewBuffers, k: int, width: int, height: int) -> ViewBuffers:
    """A k-times view as the 1x view: colour averaged over each k x k block, ids and inverse
    depth the sample nearest the pixel centre (offset k // 2)."""
    c = k // 2
    img = cv2.resize(v.image, (width, height), interpolation=cv2.INTER_AREA)
    return ViewBuffers(img, np.ascontiguousarray(v.inv_depth[c::k, c::k]), np.ascontiguousarray(v.ids[c::k, c::k]))


def _downsample_silhouette(sil: Silhouette, k: int) -> Silhouette:
    """The silhouette's samples at the pixel centres (offset k // 2), in 1x pixel coordinates."""
    c = k // 2
    sx, sy = (c - sil.x0) % k, (c - sil.y0) % k          # first local sample on the centre grid
    mask = np.ascontiguousarray(sil.mask[sy::k, sx::k])
    return Silhouette((sil.x0 + sx - c) // k, (sil.y0 + sy - c) // k, mask)


def render_scene(scene: Scene, bank: TextureBank, supersample: int = 1) -> StereoRender:
    """Rasterise both views of ``scene`` (no sensor effects; see ``finish_image``), each pixel
    from ``supersample`` x ``supersample`` samples (module docstring, "Pixels")."""
    k = int(supersample)
    if k < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    cam1 = scene.camera
    cam = cam1 if k == 1 else _scaled_camera(cam1, k)
    faces, ramps = assemble(scene)
    faces.shade = _shade(faces, scene)
    gain = np.asarray(scene.light.white, np.float64) * scene.light.exposure
    polys = _shadow_polys(scene)
    # Level of detail: decals and small parts only for objects taller than LOD_PX pixels.
    big = np.zeros(max([o.obj_id for o in scene.objects], default=0) + 1, bool)
    for o in scene.objects:
        big[o.obj_id] = cam1.fy * o.dims[0] / max(o.location[2], 0.1) >= LOD_PX
    draw = ~faces.detail | big[faces.obj]
    sky = _sky(scene, cam.P_left, cam.width, cam.height)  # rectified views share the sky
    sil: dict[int, Silhouette] = {}
    views = []
    for P, s in ((cam.P_left, sil), (cam.P_right, None)):
        views.append(render_view(faces, P, cam.width, cam.height, ramps, gain, bank.tiles, bank.means, sky,
                                 after_background=_shadow_painter(polys, P, cam.width, cam.height),
                                 silhouettes=s, draw=draw))
    if k > 1:
        views = [_downsample(v, k, cam1.width, cam1.height) for v in views]
        sil = {o: _downsample_silhouette(m, k) for o, m in sil.items()}
    return StereoRender(views[0], views[1], sil, faces)


def finish_image(img: np.ndarray, rng: np.random.Generator, pool: np.ndarray, noise_sd: float,
                 blur_sigma: float, gain: float) -> np.ndarray:
    """Optics blur, gain and additive Gaussian sensor noise (std ``noise_sd`` grey levels)."""
    if blur_sigma > 0.05:
        k = 3 if blur_sigma < 0.6 else 5        # the kernel OpenCV would pick is wider than needed
        img = cv2.GaussianBlur(img, (k, k), blur_sigma)
    n = img.size
    off = int(rng.integers(0, pool.size - n))
    noise = pool[off:off + n].reshape(img.shape)
    beta = noise_sd / _NOISE_SD
    return cv2.addWeighted(img, gain, noise, beta, -128.0 * beta)
