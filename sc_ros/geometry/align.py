"""Dense photometric alignment (after Stereo R-CNN): refine each visible object's depth by
matching its left-image pixels into the right image.

For every object the occlusion screening marks visible:

1. **Pixels**: a grid (at most ``max_pixels``, integer pixel centres) over the lower half of
   the left 2D box, between the columns of the two boundary keypoints (the bottom vertices
   projecting leftmost and rightmost). The lower half shows the body, not glass or sky.
   The boundary columns are those of the current 3D box projected, unless ``columns`` gives
   measured ones (the network's boundary-vertex predictions, the paper's "four" strategy).
   Measured columns that span less than ``min_column_span`` (0.5) of the projected box's
   columns are a failed prediction (both boundary vertices put on one spot: seen on small
   pedestrians, whose grid then had 0-3 pixels and was left unrefined) and give way to the
   projected ones. Not in the paper; measured on the tuning sets (300 KITTI-rig frames each of
   seeds 559 / 561, stage-10 model, session 23), against no such rule: Pedestrian AP_3D@0.5
   22.36 -> 23.65 / 19.51 -> 20.99, Cyclist 19.49 -> 21.19 / 16.05 -> 19.94, Car AP_3D@0.7 55.29
   -> 55.30 / 51.73 -> 51.78 (0.7: 23.78 / 20.83, 21.07 / 20.18; the projected columns always:
   Car 54.96 / 52.03, Cyclist 17.85 / 20.07).
   Pixels inside the left box of another object nearer the camera are dropped
   (``mask_occluders``): they may show the occluder, which pulls the match towards its depth.
   So are pixels whose right-image position (at the object's current depth) lies inside a
   nearer object's right box: the band beside an occluder that the left camera sees and the
   right one does not (the nearer object's larger disparity moves it over their match), as
   wide as the two disparities' difference. Not in the paper; measured on 300 tuning frames
   (seed 559, session 18) Car AP_3D@0.7 50.14 -> 51.50, and GT boxes aligned from a 4 % depth
   error came back with a 90th-percentile error at 30-40 m of 1.0 m instead of 3.8 m.
   The grid is dense (at most ``max_pixels`` = 2000 per object: on the synthetic val set a
   300-pixel grid loses 6 AP_3D, ``models/README.md``); a frame whose objects together exceed
   ``pixel_budget`` keeps each object's pixels of strongest horizontal gradient, so the
   frame's time stays bounded (default 12000: 6 objects keep all 2000, 20 objects 600 each;
   the former 5000 cost Car AP_3D@0.7 on a 300-frame tuning set, models/README.md, session 17).
2. **Per-pixel depth offsets**: each pixel's ray is intersected with the two vertical faces
   of the current 3D box that meet at the vertex nearest the camera (the visible faces); the
   entry point is the farther of the two plane hits (slab rule for a convex box). A pixel
   whose ray misses both faces (background between the keypoints) is dropped. The offset
   ``dz_i = Z_i - z`` is relative to the box's location depth z.
3. **Cost** of a hypothesis z: the mean absolute difference (``cost='sad'``) or one minus the
   zero-mean normalised cross-correlation (``cost='ncc'``) between the left pixels and the
   right image sampled bilinearly where the point at depth ``z + dz_i`` on each pixel's ray
   projects (the full P matrices; for a rectified pair this is the column ``u - d`` with
   ``d = f*b / (z + dz_i)``).
4. **Search** over a metric depth window: ``z0 +- dz`` with ``dz = max(window_fraction * z0,
   window_min_m)`` metres (at most ``z0``; never nearer than 1 m), converted per object to
   disparity pixels with the rig's ``f*b`` (``d = f*b / z``). Coarse hypotheses are spaced
   uniformly in disparity over that range, ``coarse_step_px`` apart (image sampling is a
   pixel matter; at most ``max_coarse`` of them, at least 3), then ``fine_steps`` hypotheses
   spanning one coarse step either side of the best with the offsets recomputed there, then
   a parabola through the best fine cost and its neighbours for sub-step precision.
   Why a fraction of the depth: the solve's depth error comes from box-edge errors that are
   a fraction of the box's size, and a box edge off by a fraction ``e`` of a box ``W``
   metres wide moves the depth by ``e * W * z / b``: proportional to the depth and
   independent of the focal length. A fixed disparity range (the former +-4 px) is the same
   window on every rig in pixels: on a rig of f*b 800 px*m it spans +-0.5 m at 10 m, on one
   of 20 px*m it spans everything from 1 m to 2 z0. ``window_min_m`` keeps near objects
   from a window narrower than the box's own depth extent.
   **Edge rule**: a coarse best on the first or last hypothesis is an edge minimum (the cost
   still falls beyond the window). The window of such an object is doubled and searched
   again, at most ``max_widenings`` times; an object whose best is still on an edge (or whose
   window cannot grow: clipped at 1 m and 2 z0) is left unrefined with the solve's depth
   (``refined=False``, ``edge=True``). An edge minimum is never reported as refined.
**Surface model per class** (``SurfaceModel``, ``surface_for``): steps 1-2 as written are a
car's -- a solid box whose faces are what the camera sees. A person or a rider is not: the
KITTI box encloses swinging arms, a stride or two wheels, the visible body lies well inside
it, and the lower half of the box is mostly background between legs. Matched against the
box's front faces, such pixels put the object too far by up to half the box length
(measured: pedestrians +0.4 m median at 10-30 m, stage-2 model, seed 555). So each class names
a *core* box (fractions of the box width and length, same height and centre) whose visible
faces give the depth offsets, and the part of the 2D box its pixels come from (row range as
fractions of the box height from the top, and the central fraction of the column span):
Car the whole box and its lower half (as above); Pedestrian head, torso and legs down to the
shins (rows 0-0.75, central 80 %, a core 0.7 w x 0.2 l in a box of about 0.66 x 0.84 m: the
shoulders' width, and the depth of the surface the rows see, whose mix of torso, arms and
swinging legs lies nearer the box centre than a torso's 0.25 m depth suggests; the feet rows are
left out, they hold the shadow on the ground; the core's faces drop the background rays that miss
the body's extent. Measured against the former torso-only rows 0.1-0.55, central 60 %: matched
pedestrians with 3D IoU >= 0.5 rose from 0.17 to 0.24 (60 frames, seed 557) and 0.19 to 0.30 (80
frames, seed 777), stage-4 model; the torso alone is often one flat colour, the legs' and head's
edges fix the disparity); Cyclist the rider's upper body and the wheel tops (rows 0.1-0.6,
central 60 %, core 0.5 w x 0.15 l: the rider's back and the bike's sides, near the box's centre
line; the wheels' ends are not in those rows). The cores are fitted on area-integrated tuning
frames (session 20, the shipped stage-5 model, 300 KITTI-rig frames each of seeds 559 and 561;
seed 559 chose, 561 checked). Pedestrian 0.5 x 0.3 -> 0.7 x 0.2: AP_3D@0.25 39.2 -> 44.4 and
39.0 -> 41.6, AP_3D@0.5 16.0 -> 20.4 and 13.1 -> 11.8 (one way, then the other: a few hundred
matched people), median |dz| beyond 30 m 0.82 -> 0.70 and 0.70 -> 0.57 m. Cyclist 0.5 x 0.4 ->
0.5 x 0.15: the median depth error within 15 m +0.20 -> +0.07 and +0.28 -> +0.07 m (too far, by
the difference of the cores' half lengths), AP_3D@0.5 4.9 -> 7.4 and 4.3 -> 4.4. (Earlier cores,
0.5 x 0.3 and 0.5 x 0.4, were set by the anatomy alone.) Classes not listed (Van, Truck, ...)
use the car's.
5. **Re-solve**: with the new z held, x, y and theta are re-solved from the 2D measurements
   (``solver.solve_boxes(fixed_z=...)``) when they are given; otherwise the box slides along
   the viewing ray of its bottom centre (its left-image position kept) with alpha unchanged.

Everything is vectorised across objects, pixels and hypotheses (arrays padded to the largest
object). Images are uint8 (or float) HxWx3 RGB or HxW grey; only the rows in use are
converted to grey.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sc_ros.geometry.box3d import alpha_to_ry, bottom_vertices, box2d_from_box3d, corners, ry_to_alpha
from sc_ros.geometry.camera import StereoCamera
from sc_ros.geometry.keypoints import perspective_keypoint_index_from_ry
from sc_ros.geometry.occlusion import screen_occlusion
from sc_ros.geometry.solver import solve_boxes

_SX = np.array([1.0, 1.0, -1.0, -1.0])   # bottom vertex k sits at (SX*l/2, 0, SZ*w/2)
_SZ = np.array([1.0, -1.0, -1.0, 1.0])
_GREY = np.array([0.299, 0.587, 0.114], dtype=np.float32)
# step 1's frame budget (pixels of all objects together); the detector's ``align_pixel_budget`` default
PIXEL_BUDGET = 12000


@dataclass(frozen=True)
class SurfaceModel:
    """What the alignment matches of one class's box (module doc, "Surface model").

    ``core_w``, ``core_l``: fractions of the box width and length of the core box whose visible
    vertical faces model the seen surface (same centre, height and yaw); ``rows``: (top,
    bottom) fractions of the left 2D box height, from its top, that the pixels come from;
    ``cols``: the central fraction of the column span (boundary keypoints) that is kept.
    """

    core_w: float = 1.0
    core_l: float = 1.0
    rows: tuple[float, float] = (0.5, 1.0)
    cols: float = 1.0

    def __post_init__(self) -> None:
        if not (0 < self.core_w <= 1 and 0 < self.core_l <= 1 and 0 < self.cols <= 1
                and 0 <= self.rows[0] < self.rows[1] <= 1):
            raise ValueError(f"SurfaceModel: fractions out of range: {self}")


BOX_SURFACE = SurfaceModel()
CLASS_SURFACES = {
    "Pedestrian": SurfaceModel(core_w=0.7, core_l=0.2, rows=(0.0, 0.75), cols=0.8),
    "Cyclist": SurfaceModel(core_w=0.5, core_l=0.15, rows=(0.1, 0.6), cols=0.6),
}


def surface_for(class_name: str) -> SurfaceModel:
    """The class's surface model; the solid box (a car's) for classes without one."""
    return CLASS_SURFACES.get(class_name, BOX_SURFACE)


@dataclass(frozen=True)
class AlignResult:
    """Per object (N): ``location`` (N, 3) bottom centre (metres), ``rotation_y`` (N,) radians,
    ``refined`` (N,) alignment ran and moved the box, ``occluded`` (N,) the screening result,
    ``depth_shift`` (N,) metres added to z, ``cost`` (N,) final matching cost (inf if not run),
    ``n_pixels`` (N,) pixels used, ``edge`` (N,) the search ended on a window edge (module doc,
    step 4; such objects are not refined), ``widenings`` (N,) times the window was doubled."""

    location: np.ndarray
    rotation_y: np.ndarray
    refined: np.ndarray
    occluded: np.ndarray
    depth_shift: np.ndarray
    cost: np.ndarray
    n_pixels: np.ndarray
    edge: np.ndarray
    widenings: np.ndarray


def align_boxes(camera: StereoCamera, left: np.ndarray, right: np.ndarray, dims: np.ndarray,
                location: np.ndarray, rotation_y: np.ndarray, *, box_left: np.ndarray | None = None,
                box_right: np.ndarray | None = None, u_p: np.ndarray | None = None,
                occluded: np.ndarray | None = None, columns: np.ndarray | None = None,
                screen: bool = True, solve_rotation: bool = True, cost: str = "sad",
                window_fraction: float = 0.15, window_min_m: float = 1.0, max_widenings: int = 2,
                coarse_step_px: float = 0.75, max_coarse: int = 12,
                fine_steps: int = 7, max_pixels: int = 2000, min_pixels: int = 30,
                mask_occluders: bool = True, pixel_budget: int = PIXEL_BUDGET,
                surfaces: list[SurfaceModel] | tuple[SurfaceModel, ...] | None = None,
                occluders: np.ndarray | None = None, twins: np.ndarray | None = None,
                min_column_span: float = 0.5) -> AlignResult:
    """Refine the depth of N objects by dense alignment (module docstring).

    ``dims`` (N, 3) h, w, l metres; ``location`` (N, 3) bottom centres; ``rotation_y`` (N,);
    ``box_left`` (N, 4) the measured left 2D boxes (default: the projected 3D boxes);
    ``box_right``/``u_p`` the other solver measurements, enabling the re-solve of x, y, theta;
    ``occluded`` (N,) precomputed screening flags (else ``screen`` runs Algorithm 1, or no
    screening when False); ``columns`` (N, 2) measured boundary-keypoint columns (pixels, left
    image; a row with a non-finite entry, or spanning less than ``min_column_span`` of the
    projected box's columns, falls back to the projected box); ``solve_rotation``
    False holds the observation angle in the re-solve (x, y from the measurements, theta from
    alpha at the new position). ``mask_occluders`` drops pixels inside the ``box_left`` of a
    nearer object (by > 0.5 m) and those whose right-image position lies inside its right box
    (``box_right``, else the projected 3D box's). ``occluders`` (N,) bool: the objects whose
    boxes mask others' pixels and paint the screening's depth line (default all; the detector passes its confident
    detections, so that a low-score box on or near a car does not strip the car of the pixels it
    needs and leave it unrefined). ``pixel_budget``: pixels of all objects together (step 1).
    ``window_fraction`` (of the depth), ``window_min_m`` (metres), ``max_widenings``: the depth
    window and its edge rule (step 4). ``surfaces`` (N) the per-object surface models (module
    doc; default the solid box for all). ``twins`` (N, N) bool: ``twins[i, j]`` = detection ``j``
    is another detection of object ``i`` (``screen_occlusion``): it neither screens ``i`` nor masks
    its pixels. Occluded objects are returned unchanged.
    """
    if not (window_fraction >= 0 and window_min_m >= 0 and window_fraction + window_min_m > 0):
        raise ValueError(f"alignment window: window_fraction {window_fraction} and window_min_m {window_min_m} "
                         "must be >= 0, not both 0")
    if cost not in ("sad", "ncc"):
        raise ValueError(f"cost: expected 'sad' or 'ncc', got {cost!r}")
    loc0 = np.asarray(location, dtype=np.float64).reshape(-1, 3)
    n = len(loc0)
    dims = np.asarray(dims, dtype=np.float64).reshape(n, 3)
    ry0 = np.asarray(rotation_y, dtype=np.float64).reshape(n)
    surf_all = [BOX_SURFACE] * n if surfaces is None else list(surfaces)
    if len(surf_all) != n:
        raise ValueError(f"surfaces: {len(surf_all)} models for {n} objects")
    _check_image(left, camera, "left")
    _check_image(right, camera, "right")
    c3 = corners(dims, loc0, ry0)
    if box_left is None:
        bl, _ = box2d_from_box3d(camera, c3, "left", clip=True)
    else:
        bl = np.asarray(box_left, dtype=np.float64).reshape(n, 4)
    if occluded is not None:
        occ = np.asarray(occluded, dtype=bool).reshape(n)
    elif screen:
        occ = screen_occlusion(bl, loc0[:, 2], camera.width, occluders=occluders, twins=twins)
    else:
        occ = np.zeros(n, dtype=bool)
    unchanged = AlignResult(loc0.copy(), ry0.copy(), np.zeros(n, bool), occ, np.zeros(n), np.full(n, np.inf),
                            np.zeros(n, np.int64), np.zeros(n, bool), np.zeros(n, np.int64))
    ok = ~occ & np.all(np.isfinite(loc0), axis=1) & np.isfinite(ry0) & (loc0[:, 2] > 1.0) & \
        np.all(np.isfinite(bl), axis=1) & np.all(dims > 0, axis=1) & (camera.camera_depth(c3).min(axis=1) > 0.5)
    idx = np.where(ok)[0]
    if len(idx) == 0:
        return unchanged
    d, L, P, R = dims[idx], loc0[idx], ry0[idx], bl[idx]
    surf = [surf_all[i] for i in idx]
    # The core box (h, w, l scaled) stands in for the box in the depth offsets.
    core = d * np.array([[1.0, s.core_w, s.core_l] for s in surf]).reshape(-1, 3)
    region = np.array([[s.rows[0], s.rows[1], s.cols] for s in surf]).reshape(-1, 3)
    cols = None
    if columns is not None:
        cols = np.asarray(columns, dtype=np.float64).reshape(n, 2)[idx]

    # 1. pixel grids, padded to M.
    W = camera.width
    fb = camera.fx * camera.baseline
    br_meas = None if box_right is None else np.asarray(box_right, dtype=np.float64).reshape(n, 4)
    us, vs, valid = _sample_pixels(camera, d, L, P, R, max_pixels, cols, region, min_column_span)
    masks = np.ones(n, bool) if occluders is None else np.asarray(occluders, dtype=bool).reshape(n)
    if mask_occluders:
        # Covered in either view: a pixel the left image shows may be hidden in the right one by
        # a nearer object (whose larger disparity moves it over the pixel's match), the
        # half-occluded band beside every occluder, as wide as the two disparities' difference.
        br_all = br_meas if br_meas is not None else box2d_from_box3d(camera, c3, "right", clip=True)[0]
        skip = None if twins is None else np.asarray(twins, dtype=bool).reshape(n, n)[idx][:, masks]
        valid &= ~_covered(us, vs, L[:, 2], bl[masks], loc0[masks, 2], skip)
        valid &= ~_covered(us - fb / L[:, 2:3], vs, L[:, 2], br_all[masks], loc0[masks, 2], skip)
    rows_lo = max(int(vs[valid].min()) - 2, 0) if valid.any() else 0
    rows_hi = min(int(vs[valid].max()) + 3, camera.height - 1) if valid.any() else 0
    gl = _grey_rows(left, rows_lo, rows_hi)
    gr = _grey_rows(right, rows_lo, rows_hi)
    vi, ui = np.where(valid, vs - rows_lo, 0).astype(np.int64), us.astype(np.int64)
    lv = gl[vi, ui]                                                               # (K, M)
    # the budget is shared by the objects that can occlude (the confident ones, see ``occluders``):
    # low-score detections get the same share on top, so they never thin out a confident one's pixels
    n_share = len(idx) if occluders is None else max(int(np.count_nonzero(masks[idx])), 1)
    keep = max(int(pixel_budget) // n_share, min_pixels)
    if valid.shape[1] > keep:
        # Over the frame's budget: each object keeps its pixels of strongest horizontal
        # gradient (the ones that fix disparity; flat paint matches at any shift).
        gx = np.abs(gl[vi, np.minimum(ui + 1, W - 1)] - gl[vi, np.maximum(ui - 1, 0)])
        top = np.argsort(-np.where(valid, gx, -1.0), axis=1, kind="stable")[:, :keep]
        us, vs, valid, lv = (np.take_along_axis(a, top, axis=1) for a in (us, vs, valid, lv))
    A, B = camera._ray_affine(us, vs)                                             # (K, M, 3)
    h0 = A @ camera.P_right[:, :3].T + camera.P_right[:, 3]
    h1 = B @ camera.P_right[:, :3].T

    # 2.-4. coarse search with offsets from the initial box over the metric window, widened
    # for objects whose best lies on an edge; fine search with offsets from the coarse best.
    z0 = L[:, 2]
    dz, hit = _depth_offsets(camera, core, L, P, A, B, valid)
    K = len(idx)

    def coarse_cost(zh, sel):
        return _costs(zh, dz[sel], hit[sel], lv[sel], h0[sel], h1[sel], gr, rows_lo, W, cost, min_pixels)

    q_best, dq, edge, widen, npx = window_search(coarse_cost, z0, fb, window_fraction, window_min_m,
                                                 max_widenings, coarse_step_px, max_coarse)
    kk = np.arange(K)
    z_c = 1.0 / q_best
    # Offsets again at the coarse best (box slid along its viewing ray to that depth); the fine
    # grid spans one coarse step either side, the parabola refines between its samples.
    Lc = _slide(camera, L, z_c)
    dz, hit = _depth_offsets(camera, core, Lc, P, A, B, valid)
    nf = max(int(fine_steps) // 2, 1)
    f = np.arange(-nf, nf + 1) / nf                                               # (F,)
    qf = q_best[:, None] + f[None, :] * dq[:, None]
    qf = np.maximum(qf, 1e-3)
    c_fine, npx = _costs(1.0 / qf, dz, hit, lv, h0, h1, gr, rows_lo, W, cost, min_pixels)
    j = np.argmin(c_fine, axis=1)
    jm, jp = np.maximum(j - 1, 0), np.minimum(j + 1, 2 * nf)
    cm, c0, cp = c_fine[kk, jm], c_fine[kk, j], c_fine[kk, jp]
    with np.errstate(invalid="ignore"):  # objects without a finite cost (inf - inf) are masked below
        denom = cm - 2.0 * c0 + cp
        inner = (j > 0) & (j < 2 * nf) & np.isfinite(denom) & (denom > 0)
        off = np.where(inner, 0.5 * (cm - cp) / np.where(inner, denom, 1.0), 0.0)
    q_best = qf[kk, j] + np.clip(off, -0.5, 0.5) * (dq / nf)
    z_new = 1.0 / q_best
    good = np.isfinite(c0) & (npx >= min_pixels) & (z_new > 1.0) & np.isfinite(z_new) & ~edge

    # 5. re-solve x, y, theta with z held.
    loc_new = _slide(camera, L, z_new)
    alpha0 = ry_to_alpha(P, L[:, 0], L[:, 2])
    ry_new = alpha_to_ry(alpha0, loc_new[:, 0], loc_new[:, 2])
    if br_meas is not None:
        br = br_meas[idx]
        up = None if u_p is None else np.asarray(u_p, dtype=np.float64).reshape(n)[idx]
        sol = solve_boxes(camera, R, br, up, d, alpha0,
                          keypoint_index=None, fixed_z=z_new, init_location=loc_new, init_rotation_y=ry_new,
                          fixed_alpha=None if solve_rotation else alpha0)
        use = sol.valid & good
        loc_new = np.where(use[:, None], sol.location, loc_new)
        ry_new = np.where(use, sol.rotation_y, ry_new)

    out_loc = loc0.copy()
    out_ry = ry0.copy()
    refined = np.zeros(n, dtype=bool)
    out_cost = np.full(n, np.inf)
    shift = np.zeros(n)
    npix = np.zeros(n, dtype=np.int64)
    gi = idx[good]
    out_loc[gi] = loc_new[good]
    out_ry[gi] = ry_new[good]
    refined[gi] = True
    shift[gi] = z_new[good] - z0[good]
    out_cost[idx] = np.where(good, c0, np.inf)
    npix[idx] = npx
    out_edge = np.zeros(n, bool)
    out_edge[idx] = edge
    out_widen = np.zeros(n, np.int64)
    out_widen[idx] = widen
    return AlignResult(out_loc, out_ry, refined, occ, shift, out_cost, npix, out_edge, out_widen)


def window_search(cost_of, z0: np.ndarray, fb: float, window_fraction: float, window_min_m: float,
                  max_widenings: int, step_px: float, max_coarse: int):
    """The coarse search of step 4 with its edge rule (module docstring).

    ``cost_of(zh, sel)`` returns the costs (k, H) of depth hypotheses ``zh`` (k, H) metres for
    the objects ``sel`` (indices into ``z0``) and their pixel counts (k,); ``z0`` (K,) start
    depths in metres; ``fb`` the rig's f*b (px*m). Returns the best inverse depth (K,), the
    coarse spacing in inverse depth (K,), ``edge`` (K,) the best is still on a window edge
    after the last widening, ``widenings`` (K,) and the pixel counts (K,).
    """
    K = len(z0)
    half = np.minimum(np.maximum(window_fraction * z0, window_min_m), z0)
    q_best, dq = np.zeros(K), np.zeros(K)
    edge, widen = np.zeros(K, bool), np.zeros(K, np.int64)
    npx = np.zeros(K, dtype=np.int64)
    sel = np.arange(K)
    for attempt in range(int(max_widenings) + 1):
        zmin, zmax = np.maximum(z0[sel] - half[sel], 1.0), z0[sel] + half[sel]
        span_px = fb / zmin - fb / zmax
        hc = np.clip(np.ceil(span_px / step_px).astype(np.int64) + 1, 3, max_coarse)
        H = int(hc.max()) if len(hc) else 3
        t = np.minimum(np.arange(H)[None, :], hc[:, None] - 1) / (hc[:, None] - 1)   # (k, H) in [0, 1]
        q = 1.0 / zmax[:, None] + t * (1.0 / zmin[:, None] - 1.0 / zmax[:, None])   # inverse depth
        # Objects with few coarse hypotheses (far ones) are costed apart from the near ones, so
        # they do not pay for the padding to the largest count.
        c = np.full(q.shape, np.inf)
        for part in (hc <= 8, hc > 8):
            if part.any():
                hs = int(hc[part].max())
                c[part, :hs], npx[sel[part]] = cost_of(1.0 / q[part, :hs], sel[part])
        b = np.argmin(c, axis=1)
        kk = np.arange(len(sel))
        # -1: best on the far edge (zmax), +1: on the near edge (zmin), 0: inside (or no cost).
        side = np.where(~np.isfinite(c[kk, b]), 0, np.where(b == 0, -1, np.where(b == hc - 1, 1, 0)))
        q_best[sel], dq[sel], edge[sel] = q[kk, b], (1.0 / zmin - 1.0 / zmax) / (hc - 1), side != 0
        # Widen only where that edge can still move (the far edge stops at 2 z0, the near one at 1 m).
        grow = ((side < 0) & (half[sel] < z0[sel])) | ((side > 0) & (z0[sel] - half[sel] > 1.0))
        if attempt == int(max_widenings) or not grow.any():
            break
        sel = sel[grow]
        half[sel] = np.minimum(2.0 * half[sel], z0[sel])
        widen[sel] += 1
    return q_best, dq, edge, widen, npx


def _check_image(img: np.ndarray, camera: StereoCamera, name: str) -> None:
    shape = np.shape(img)
    if len(shape) not in (2, 3) or shape[0] != camera.height or shape[1] != camera.width:
        raise ValueError(f"{name} image: expected {camera.height}x{camera.width}(x3), got shape {shape}")


def _grey_rows(img: np.ndarray, r0: int, r1: int) -> np.ndarray:
    """Rows r0..r1 (inclusive) of an image as float32 grey (0..255 for uint8 input)."""
    band = np.asarray(img)[r0:r1 + 1]
    if band.ndim == 3:
        return band.astype(np.float32) @ _GREY
    return band.astype(np.float32)


def _slide(camera: StereoCamera, loc: np.ndarray, z_new: np.ndarray) -> np.ndarray:
    """Move bottom centres along their left-image viewing rays to reference depth ``z_new``."""
    uv = camera.project_left(loc)
    return camera.backproject_left(uv[:, 0], uv[:, 1], z_new)


def _sample_pixels(camera: StereoCamera, dims, loc, ry, box, max_pixels, columns=None, region=None,
                   min_column_span: float = 0.0):
    """Integer pixel grids (K, M) u, v and validity over rows ``region[:, 0:2]`` (fractions of
    each left box's height from its top; default its lower half) and the central
    ``region[:, 2]`` of the columns between the boundary keypoints (measured ``columns`` (K, 2)
    where finite and spanning at least ``min_column_span`` of the projected box's columns, else
    the projected box's), at most ``max_pixels`` per object."""
    uvb = camera.project_left(bottom_vertices(dims, loc, ry))                  # (K, 4, 2)
    lo, hi = uvb[..., 0].min(axis=1), uvb[..., 0].max(axis=1)
    if columns is not None:
        use = (np.all(np.isfinite(columns), axis=1) & (columns[:, 1] > columns[:, 0])
               & (columns[:, 1] - columns[:, 0] >= min_column_span * (hi - lo)))
        lo, hi = np.where(use, columns[:, 0], lo), np.where(use, columns[:, 1], hi)
    if region is None:
        region = np.tile([0.5, 1.0, 1.0], (len(loc), 1))
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * region[:, 2]
    part = region[:, 2] < 1.0            # the whole span stays bit-exact (no round trip via mid)
    lo, hi = np.where(part, mid - half, lo), np.where(part, mid + half, hi)
    c1 = np.maximum(np.maximum(lo, box[:, 0]), 0.0)
    c2 = np.minimum(np.minimum(hi, box[:, 2]), camera.width - 2.0)
    bh = box[:, 3] - box[:, 1]
    r1 = np.maximum(box[:, 1] + region[:, 0] * bh, 0.0)
    r2 = np.minimum(box[:, 1] + region[:, 1] * bh, camera.height - 1.0)
    u0, u1 = np.ceil(c1), np.floor(c2)
    v0, v1 = np.ceil(r1), np.floor(r2)
    nu = np.maximum(u1 - u0 + 1, 0)
    nv = np.maximum(v1 - v0 + 1, 0)
    stride = np.maximum(np.ceil(np.sqrt(nu * nv / max_pixels)), 1.0)
    ku = np.ceil(nu / stride).astype(np.int64)
    kv = np.ceil(nv / stride).astype(np.int64)
    M = max(int((ku * kv).max()), 1)
    K = len(loc)
    us = np.zeros((K, M))
    vs = np.zeros((K, M))
    valid = np.zeros((K, M), dtype=bool)
    for k in range(K):
        cnt = ku[k] * kv[k]
        if cnt == 0:
            continue
        gu = u0[k] + stride[k] * np.arange(ku[k])
        gv = v0[k] + stride[k] * np.arange(kv[k])
        us[k, :cnt] = np.tile(gu, kv[k])
        vs[k, :cnt] = np.repeat(gv, ku[k])
        valid[k, :cnt] = True
    return us, vs, valid


def _covered(us, vs, z, boxes_all, z_all, skip=None):
    """(K, M): pixel (us, vs) of object k lies inside the box of another object nearer the
    camera (z smaller by more than 0.5 m) -- it may show the occluder, not object k. Left boxes
    with left-image pixels, right boxes with the pixels' right-image positions. ``skip`` (K, J)
    bool: box j does not cover object k (its twin)."""
    out = np.zeros(us.shape, dtype=bool)
    lo_u, hi_u = us.min(axis=1), us.max(axis=1)
    lo_v, hi_v = vs.min(axis=1), vs.max(axis=1)
    for j in np.where(np.all(np.isfinite(boxes_all), axis=1) & np.isfinite(z_all))[0]:
        b = boxes_all[j]
        # Only the farther objects whose pixel range meets box j (few pairs per frame).
        near = (z > z_all[j] + 0.5) & (hi_u >= b[0]) & (lo_u <= b[2]) & (hi_v >= b[1]) & (lo_v <= b[3])
        if skip is not None:
            near &= ~skip[:, j]
        for k in np.where(near)[0]:
            out[k] |= (us[k] >= b[0]) & (us[k] <= b[2]) & (vs[k] >= b[1]) & (vs[k] <= b[3])
    return out


def _depth_offsets(camera: StereoCamera, dims, loc, ry, A, B, valid):
    """Per pixel (K, M): offset dz = Z_surface - z of the ray's entry into the two visible
    vertical faces (those at the vertex nearest the camera), and whether the ray hits them."""
    k = perspective_keypoint_index_from_ry(ry, loc)
    c, s = np.cos(ry)[:, None], np.sin(ry)[:, None]
    h, w, l = dims[:, 0:1], dims[:, 1:2], dims[:, 2:3]
    # Object-frame coordinates of the ray point at depth Z: o(Z) = R^T (A + B Z - loc).
    ax, ay, az = A[..., 0] - loc[:, 0:1], A[..., 1] - loc[:, 1:2], A[..., 2] - loc[:, 2:3]
    bx, by, bz = B[..., 0], B[..., 1], B[..., 2]
    oxa, oxb = c * ax - s * az, c * bx - s * bz          # object x = c*X - s*Z
    oza, ozb = s * ax + c * az, s * bx + c * bz          # object z = s*X + c*Z
    fx_ = (_SX[k] * 0.5)[:, None] * l                    # the visible front/rear face plane
    fz_ = (_SZ[k] * 0.5)[:, None] * w                    # the visible side face plane
    with np.errstate(divide="ignore", invalid="ignore"):
        z1 = (fx_ - oxa) / oxb
        z2 = (fz_ - oza) / ozb
    # Only faces turned towards the camera can be entered (the slab rule needs front faces):
    # with the camera centre C in the object frame, face x = fx_ faces it iff SX*Cx > l/2.
    P = camera.P_left
    C = -np.linalg.solve(P[:, :3], P[:, 3])
    cxo = c[:, 0] * (C[0] - loc[:, 0]) - s[:, 0] * (C[2] - loc[:, 2])
    czo = s[:, 0] * (C[0] - loc[:, 0]) + c[:, 0] * (C[2] - loc[:, 2])
    front_x = (_SX[k] * cxo > 0.5 * l[:, 0])[:, None]
    front_z = (_SZ[k] * czo > 0.5 * w[:, 0])[:, None]
    z1 = np.where(np.isfinite(z1) & front_x, z1, -np.inf)
    z2 = np.where(np.isfinite(z2) & front_z, z2, -np.inf)
    Z = np.maximum(z1, z2)
    ox, oy, oz = oxa + oxb * Z, ay + by * Z, oza + ozb * Z
    tol = 1e-6
    hit = valid & np.isfinite(Z) & (Z > 0.5) & (np.abs(ox) <= 0.5 * l + tol) & (np.abs(oz) <= 0.5 * w + tol) \
        & (oy <= tol) & (oy >= -h - tol)
    dz = np.where(hit, Z - loc[:, 2:3], 0.0)
    return dz, hit


def _costs(zh, dz, hit, lv, h0, h1, gr, row0, W, cost, min_pixels):
    """Matching cost (K, H) of depth hypotheses ``zh`` (K, H) and the pixel count (K,)."""
    # Keep only columns some object uses (pixels hit first per object), in float32: the
    # (objects x hypotheses x pixels) arrays are the bulk of the work.
    order = np.argsort(~hit, axis=1, kind="stable")
    m = max(int(hit.sum(axis=1).max()), 1)
    order = order[:, :m]
    take = lambda a: np.take_along_axis(a, order, axis=1)  # noqa: E731
    hit, dz, lv = take(hit), take(dz).astype(np.float32), take(lv)
    hx0, hy0, hz0 = (take(h0[..., i]).astype(np.float32) for i in range(3))
    hx1, hy1, hz1 = (take(h1[..., i]).astype(np.float32) for i in range(3))
    Z = zh.astype(np.float32)[:, :, None] + dz[:, None, :]                     # (K, H, M)
    ur = (hx0[:, None] + hx1[:, None] * Z) / (hz0[:, None] + hz1[:, None] * Z)
    # The row barely depends on the hypothesis (rectified pair): evaluated once per pixel.
    z_mid = zh[:, zh.shape[1] // 2][:, None].astype(np.float32) + dz
    vr = (hy0 + hy1 * z_mid) / (hz0 + hz1 * z_mid) - row0                     # (K, M)
    nrows = gr.shape[0]
    ok_v = hit & (vr >= 0) & (vr <= nrows - 1.0001)
    r0 = np.clip(np.floor(vr), 0, nrows - 2).astype(np.int64)
    wv = np.clip(vr - r0, 0.0, 1.0)[:, None, :]
    inside = (ur >= 0) & (ur <= W - 1.0001) & ok_v[:, None, :]
    u0 = np.clip(np.floor(ur), 0, W - 2)
    wu = ur - u0
    flat = gr.reshape(-1)
    base = (r0 * W)[:, None, :] + u0.astype(np.int64)
    g00 = flat[base]
    g01 = flat[base + 1]
    top = g00 + wu * (g01 - g00)
    g10 = flat[base + W]
    g11 = flat[base + (W + 1)]
    rv = top + wv * (g10 + wu * (g11 - g10) - top)                                # (K, H, M)
    fin = inside.astype(np.float32)
    cnt = fin.sum(axis=2)
    lvb = lv[:, None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        if cost == "sad":
            c = (np.abs(rv - lvb) * fin).sum(axis=2) / cnt
        else:
            lm = (lvb * fin).sum(axis=2) / cnt
            rm = (rv * fin).sum(axis=2) / cnt
            a = (lvb - lm[..., None]) * fin
            bb = (rv - rm[..., None]) * fin
            ncc = (a * bb).sum(axis=2) / np.sqrt((a * a).sum(axis=2) * (bb * bb).sum(axis=2))
            c = 1.0 - ncc
    c = np.where((cnt >= min_pixels) & np.isfinite(c), c, np.inf).astype(np.float64)
    return c, hit.sum(axis=1)
