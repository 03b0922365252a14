"""Dense alignment on rendered textured stereo pairs: depth recovery from 1-3 m errors, NCC,
re-solve with measurements, occluded objects left untouched."""

import numpy as np
import pytest

from sc_ros.geometry.align import BOX_SURFACE, SurfaceModel, _slide, align_boxes, surface_for, window_search
from sc_ros.geometry.box3d import (
    bottom_vertices,
    box2d_from_corners,
    corners,
    ry_to_alpha,
    wrap_angle,
)
from sc_ros.geometry.camera import kitti_like_camera
from sc_ros.geometry.keypoints import perspective_keypoint_index

CAM = kitti_like_camera()
CAR = (1.53, 1.63, 3.88)


def _noise(p, table, cell):
    """Trilinear value noise at points (K, 3) in metres; ``table`` (T, T, T) values in [0, 1]."""
    T = table.shape[0]
    g = p / cell
    i0 = np.floor(g).astype(np.int64)
    f = g - i0
    out = np.zeros(len(p))
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1 - f[:, 2]
                out += wx * wy * wz * table[(i0[:, 0] + dx) % T, (i0[:, 1] + dy) % T, (i0[:, 2] + dz) % T]
    return out


def render(camera, side, dims, locs, rys, seed=0, ground_y=1.65, cell=0.12, noise=1.0):
    """A small ray caster: boxes with a value-noise texture fixed to the object, on a textured
    ground plane before a textured wall at z = 150 m, seen by the ``side`` camera (its full P).
    One ray per pixel centre, plus Gaussian sensor noise; RGB uint8."""
    rng = np.random.default_rng(seed)
    table = rng.random((64, 64, 64))
    P = camera.P(side)
    Minv = np.linalg.inv(P[:, :3])
    C = -Minv @ P[:, 3]
    H, W = camera.height, camera.width
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    uu, vv = u.ravel(), v.ravel()
    d = np.stack([uu, vv, np.ones(uu.size)], axis=-1) @ Minv.T
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = (ground_y - C[1]) / d[:, 1]
    tg = np.where(tg > 0, tg, np.inf)
    tw = (150.0 - C[2]) / d[:, 2]
    t_best = np.minimum(tg, tw)
    what = np.where(tg < tw, -1, -2)
    objp = np.zeros((len(d), 3))
    for k in range(len(locs)):
        uvk = camera.project(corners(dims[k:k + 1], locs[k:k + 1], rys[k:k + 1]), side)[0]
        sel = np.where((uu >= uvk[:, 0].min() - 1) & (uu <= uvk[:, 0].max() + 1) &
                       (vv >= uvk[:, 1].min() - 1) & (vv <= uvk[:, 1].max() + 1))[0]
        h, w, l = dims[k]
        c, s = np.cos(rys[k]), np.sin(rys[k])
        Rt = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])   # reference -> object frame
        co = Rt @ (C - locs[k])
        do = d[sel] @ Rt.T
        lo, hi = np.array([-l / 2, -h, -w / 2]), np.array([l / 2, 0, w / 2])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - co) / do, (hi - co) / do
        tn = np.max(np.minimum(t1, t2), axis=-1)
        tf = np.min(np.maximum(t1, t2), axis=-1)
        m = (tn <= tf) & (tn > 0) & (tn < t_best[sel])
        ms = sel[m]
        t_best[ms] = tn[m]
        what[ms] = k
        objp[ms] = co + tn[m, None] * do[m] + 7.3 * (k + 1)
    val = np.zeros(len(d))
    g = what == -1
    val[g] = 60 + 120 * _noise((C + t_best[g, None] * d[g]) * [1, 0, 1], table, 0.3)
    wm = what == -2
    val[wm] = 40 + 100 * _noise((C + t_best[wm, None] * d[wm]) * [1, 1, 0], table, 0.5)
    b = what >= 0
    val[b] = 30 + 200 * _noise(objp[b], table, cell)
    img = val.reshape(H, W) + rng.normal(0, noise, (H, W))
    return np.repeat(np.clip(np.rint(img), 0, 255).astype(np.uint8)[..., None], 3, axis=-1)


def _measurements(dims, loc, ry):
    c = corners(dims, loc, ry)
    bl = box2d_from_corners(CAM.project_left(c), CAM.width, CAM.height)
    br = box2d_from_corners(CAM.project_right(c), CAM.width, CAM.height)
    kp = perspective_keypoint_index(ry_to_alpha(ry, loc[:, 0], loc[:, 2]))
    up = CAM.project_left(bottom_vertices(dims, loc, ry))[np.arange(len(ry)), kp, 0]
    return bl, br, up


@pytest.fixture(scope="module")
def scenes():
    """Four scenes of three cars each, 10..40 m, in separate image columns (no occlusion), with
    initial depths 1-3 m off along the viewing rays (the way stereo depth errs)."""
    rng = np.random.default_rng(7)
    out = []
    z_all = rng.permutation(np.linspace(10, 40, 12))
    for s in range(4):
        z = z_all[3 * s:3 * s + 3]
        ucol = np.array([230.0, 620.0, 1010.0]) + rng.uniform(-30, 30, 3)
        x = (ucol - CAM.cx) * z / CAM.fx
        loc = np.stack([x, rng.uniform(1.55, 1.75, 3), z], axis=-1)
        ry = rng.uniform(-np.pi, np.pi, 3)
        dims = np.tile(CAR, (3, 1))
        left = render(CAM, "left", dims, loc, ry, seed=s)
        right = render(CAM, "right", dims, loc, ry, seed=s)
        err = rng.uniform(1.0, 3.0, 3) * rng.choice([-1.0, 1.0], 3)
        out.append((left, right, dims, loc, ry, _slide(CAM, loc, z + err)))
    return out


@pytest.mark.parametrize("cost", ["sad", "ncc"])
def test_alignment_recovers_depth(scenes, cost):
    before, after, x_err = [], [], []
    for left, right, dims, loc, ry, loc0 in scenes:
        res = align_boxes(CAM, left, right, dims, loc0, ry, cost=cost)
        assert not res.occluded.any() and res.refined.all()
        assert np.all(res.n_pixels >= 50)
        before += list(np.abs(loc0[:, 2] - loc[:, 2]))
        after += list(np.abs(res.location[:, 2] - loc[:, 2]))
        x_err += list(np.abs(res.location[:, 0] - loc[:, 0]))
        np.testing.assert_allclose(res.depth_shift, res.location[:, 2] - loc0[:, 2])
    assert min(before) >= 1.0
    assert np.median(after) < 0.1, after
    assert np.percentile(after, 90) < 0.3, after
    assert np.median(x_err) < 0.05


def _quadratic_cost(z_true):
    """A synthetic matching cost with its minimum at depth ``z_true`` (per object), in inverse
    depth like a disparity match; records the hypotheses it was asked for."""
    seen = []

    def cost_of(zh, sel):
        seen.append((sel.copy(), zh.copy()))
        return (1.0 / zh - 1.0 / z_true[sel, None]) ** 2, np.full(len(sel), 100)
    return cost_of, seen


def test_window_edge_rule_on_a_synthetic_cost():
    """A cost whose minimum lies beyond the window: without widening it is an edge minimum (never
    refined); widening (the window doubled, at most twice) finds it when it lies within reach;
    beyond 2 z0 or nearer than 1 m it stays an edge."""
    z0 = np.array([20.0, 20.0, 20.0, 3.0, 20.0])
    zt = np.array([30.0, 16.0, 100.0, 0.5, 21.0])  # far beyond, near beyond, unreachable x2, inside
    fb = CAM.fx * CAM.baseline
    cost_of, _ = _quadratic_cost(zt)
    qb, dq, edge, widen, _ = window_search(cost_of, z0, fb, 0.15, 1.0, 0, 0.75, 64)
    assert edge.tolist() == [True, True, True, True, False]
    assert widen.tolist() == [0] * 5
    cost_of, _ = _quadratic_cost(zt)
    qb, dq, edge, widen, _ = window_search(cost_of, z0, fb, 0.15, 1.0, 2, 0.75, 64)
    assert edge.tolist() == [False, False, True, True, False]
    assert widen.tolist() == [2, 1, 2, 1, 0]       # the 3 m object's near edge stops at 1 m
    np.testing.assert_array_less(np.abs(qb[[0, 1, 4]] - 1.0 / zt[[0, 1, 4]]), dq[[0, 1, 4]] / 2 + 1e-12)


def test_window_is_metric_on_any_rig():
    """The window is z0 +- max(fraction * z0, min) metres whatever the rig's f*b: the hypotheses
    span the same depths for f*b = 20 and 800 px*m (in pixels the spans differ 40x)."""
    z0 = np.array([5.0, 20.0, 60.0])
    spans = []
    for fb in (20.0, 389.0, 800.0):
        cost_of, seen = _quadratic_cost(z0.copy())
        window_search(cost_of, z0, fb, 0.15, 1.0, 2, 0.75, 64)
        sel = np.concatenate([a for a, _ in seen])    # minimum inside: one pass, no widening
        lo_hi = np.concatenate([np.stack([zh.min(axis=1), zh.max(axis=1)], axis=1) for _, zh in seen])
        assert sorted(sel.tolist()) == [0, 1, 2]
        spans.append(lo_hi[np.argsort(sel)])
    for sp in spans:
        np.testing.assert_allclose(sp, [[4.0, 6.0], [17.0, 23.0], [51.0, 69.0]], rtol=1e-9)


def test_alignment_edge_minimum_is_not_refined(scenes):
    """Starts 30 % of the depth off (near cars: 3-12 m at 10-40 m) lie beyond the +-15 % window:
    with widening off they end on its edge and come back unrefined with the solve's depth
    (before the edge rule: refined=True, metres off); with the default widening they are found."""
    left, right, dims, loc, ry, _ = scenes[1]
    loc0 = _slide(CAM, loc, loc[:, 2] * 1.3)
    stuck = align_boxes(CAM, left, right, dims, loc0, ry, max_widenings=0)
    assert stuck.edge.all() and not stuck.refined.any()
    np.testing.assert_array_equal(stuck.location, loc0)
    res = align_boxes(CAM, left, right, dims, loc0, ry)
    assert res.refined.all() and not res.edge.any() and np.all(res.widenings >= 1)
    assert np.abs(res.location[:, 2] - loc[:, 2]).max() < 0.3


def test_pixel_budget_keeps_the_strongest_gradients(scenes):
    """Three objects under a 450-pixel frame budget keep at most 150 pixels each (their
    strongest horizontal gradients) and still find the depth; the default budget keeps more."""
    left, right, dims, loc, ry, loc0 = scenes[2]
    full = align_boxes(CAM, left, right, dims, loc0, ry)
    small = align_boxes(CAM, left, right, dims, loc0, ry, pixel_budget=450)
    assert small.refined.all() and np.all(small.n_pixels <= 150) and np.all(full.n_pixels > 150)
    assert np.all(np.abs(small.location[:, 2] - loc[:, 2]) < 0.3)


def test_alignment_then_resolve_with_measurements(scenes):
    errs, th = [], []
    for left, right, dims, loc, ry, loc0 in scenes[:2]:
        bl, br, up = _measurements(dims, loc, ry)
        res = align_boxes(CAM, left, right, dims, loc0, ry, box_left=bl, box_right=br, u_p=up)
        assert res.refined.all()
        errs += list(np.linalg.norm(res.location - loc, axis=1))
        th += list(np.abs(wrap_angle(res.rotation_y - ry)))
    assert np.median(errs) < 0.1 and np.median(th) < 0.02


def test_measured_boundary_columns_bound_the_region(scenes):
    """``columns`` (the predicted boundary vertices) replace the projected box's columns: true
    columns give the same recovery, a narrowed range uses fewer pixels, non-finite rows fall
    back to the projected box exactly."""
    left, right, dims, loc, ry, loc0 = scenes[0]
    base = align_boxes(CAM, left, right, dims, loc0, ry)
    uv = CAM.project_left(bottom_vertices(dims, loc, ry))[..., 0]
    true_cols = np.stack([uv.min(axis=1), uv.max(axis=1)], axis=1)
    res = align_boxes(CAM, left, right, dims, loc0, ry, columns=true_cols)
    assert res.refined.all() and np.all(np.abs(res.location[:, 2] - loc[:, 2]) < 0.15)
    mid = true_cols.mean(axis=1)
    narrow = np.stack([mid - 8.0, mid + 8.0], axis=1)
    # Every pixel of the region (no subsampling), so the counts compare the regions' areas.
    full = align_boxes(CAM, left, right, dims, loc0, ry, max_pixels=10**6)
    res_n = align_boxes(CAM, left, right, dims, loc0, ry, columns=narrow, max_pixels=10**6, min_column_span=0.0)
    assert np.all(res_n.n_pixels < full.n_pixels)
    res_nan = align_boxes(CAM, left, right, dims, loc0, ry, columns=np.full((3, 2), np.nan))
    np.testing.assert_array_equal(res_nan.location, base.location)
    np.testing.assert_array_equal(res_nan.n_pixels, base.n_pixels)


def test_collapsed_measured_columns_give_way_to_the_projected_box(scenes):
    """Measured boundary columns spanning less than ``min_column_span`` (default 0.5) of the
    projected box's columns (both vertices predicted on one spot, as on small pedestrians) are
    ignored: the result is the projected box's exactly; with the rule off the grid shrinks to a
    sliver, and a span above the fraction is still used."""
    left, right, dims, loc, ry, loc0 = scenes[0]
    base = align_boxes(CAM, left, right, dims, loc0, ry)
    uv = CAM.project_left(bottom_vertices(dims, loc0, ry))[..., 0]
    lo, hi = uv.min(axis=1), uv.max(axis=1)
    collapsed = np.stack([hi - 1.0, hi - 0.5], axis=1)            # half a pixel wide, at the right end
    res = align_boxes(CAM, left, right, dims, loc0, ry, columns=collapsed)
    np.testing.assert_array_equal(res.location, base.location)
    np.testing.assert_array_equal(res.n_pixels, base.n_pixels)
    off = align_boxes(CAM, left, right, dims, loc0, ry, columns=collapsed, min_column_span=0.0)
    assert np.all(off.n_pixels < 0.1 * base.n_pixels)
    mid, half = 0.5 * (lo + hi), 0.3 * (hi - lo)                  # 60 % of the span: measured, used
    sixty = np.stack([mid - half, mid + half], axis=1)
    kept = align_boxes(CAM, left, right, dims, loc0, ry, columns=sixty)
    np.testing.assert_array_equal(kept.n_pixels, align_boxes(CAM, left, right, dims, loc0, ry, columns=sixty,
                                                              min_column_span=0.0).n_pixels)
    assert np.any(kept.n_pixels != base.n_pixels)


def test_occluded_objects_left_untouched():
    # A car straight behind a nearer, wider-looking one (its columns covered at both ends),
    # plus a free-standing car.
    rng = np.random.default_rng(11)
    loc = np.array([[0.0, 1.65, 9.0], [0.2, 1.65, 24.0], [8.0, 1.65, 20.0]])
    ry = np.array([0.0, np.pi / 2, 0.4])
    dims = np.tile(CAR, (3, 1))
    left = render(CAM, "left", dims, loc, ry, seed=5)
    right = render(CAM, "right", dims, loc, ry, seed=5)
    loc0 = _slide(CAM, loc, loc[:, 2] + rng.uniform(1.5, 2.5, 3))
    # Starts 1.5-2.5 m off at 9 m (17-28 %, ~8 px of disparity): beyond the default window, found
    # by its widening.
    res = align_boxes(CAM, left, right, dims, loc0, ry, screen=True)
    assert res.occluded.tolist() == [False, True, False]
    np.testing.assert_array_equal(res.location[1], loc0[1])
    assert res.rotation_y[1] == ry[1] and not res.refined[1] and res.depth_shift[1] == 0.0
    assert res.refined[0] and res.refined[2]
    assert np.all(np.abs(res.location[[0, 2], 2] - loc[[0, 2], 2]) < 0.2)
    # Without screening and masking the hidden car is matched against its occluder's pixels: the
    # match runs to the window's edge towards the occluder's depth (9 m, far outside), so the edge
    # rule leaves it unrefined; with masking alone its pixels inside the nearer box are dropped,
    # too few remain.
    res2 = align_boxes(CAM, left, right, dims, loc0, ry, screen=False, mask_occluders=False)
    assert not res2.occluded.any() and res2.edge[1] and not res2.refined[1]
    res2m = align_boxes(CAM, left, right, dims, loc0, ry, screen=False)
    assert not res2m.refined[1] and res2m.n_pixels[1] < res2.n_pixels[1]
    # Precomputed flags are honoured.
    res3 = align_boxes(CAM, left, right, dims, loc0, ry, occluded=np.array([True, False, False]))
    np.testing.assert_array_equal(res3.location[0], loc0[0])


def test_pixels_behind_a_nearer_object_are_masked():
    """A car at 20 m half hidden behind one at 10 m (not screened: one end column is free).
    Dropping the pixels inside the nearer car's box leaves fewer pixels and a depth within
    3 cm; matching them too pulls the estimate off (their disparity is the occluder's)."""
    masked, unmasked = [], []
    for xfar in (3.0, 4.0):
        loc = np.array([[0.0, 1.65, 10.0], [xfar, 1.65, 20.0]])
        ry = np.array([0.3, 1.2])
        dims = np.tile(CAR, (2, 1))
        left = render(CAM, "left", dims, loc, ry, seed=3)
        right = render(CAM, "right", dims, loc, ry, seed=3)
        bl = box2d_from_corners(CAM.project_left(corners(dims, loc, ry)), CAM.width, CAM.height)
        for dz in (1.5, -1.5):
            loc0 = _slide(CAM, loc, loc[:, 2] + np.array([1.0, dz]))
            a = align_boxes(CAM, left, right, dims, loc0, ry, box_left=bl)
            b = align_boxes(CAM, left, right, dims, loc0, ry, box_left=bl, mask_occluders=False)
            assert not a.occluded.any() and a.refined.all() and b.refined.all()
            assert a.n_pixels[1] < b.n_pixels[1] and a.n_pixels[0] == b.n_pixels[0]
            masked.append(abs(a.location[1, 2] - loc[1, 2]))
            unmasked.append(abs(b.location[1, 2] - loc[1, 2]))
    assert max(masked) < 0.03, masked
    assert np.mean(unmasked) > 2 * np.mean(masked), (masked, unmasked)


def test_pedestrian_surface_model_removes_the_far_bias():
    """A person's visible body lies well inside the KITTI box (arms and stride widen it): here a
    textured core of the Pedestrian model's fractions of the box's width and length is rendered,
    the box labelled around it. Matched as a solid box (the car's model) the depth comes out too
    far -- the box's front faces are assumed where there is air; the Pedestrian model (core
    faces, torso rows, central columns) finds it."""
    rng = np.random.default_rng(21)
    dims = np.tile((1.75, 0.66, 0.84), (3, 1))
    ped = surface_for("Pedestrian")
    assert ped.core_l < 0.5                               # a body much shallower than its box
    core = dims * [1.0, ped.core_w, ped.core_l]
    box_err, ped_err = [], []
    for s in range(3):
        z = rng.uniform(8.0, 22.0, 3)
        ucol = np.array([300.0, 620.0, 940.0]) + rng.uniform(-30, 30, 3)
        loc = np.stack([(ucol - CAM.cx) * z / CAM.fx, np.full(3, 1.65), z], axis=-1)
        ry = rng.uniform(-np.pi, np.pi, 3)
        left = render(CAM, "left", core, loc, ry, seed=10 + s, cell=0.05)
        right = render(CAM, "right", core, loc, ry, seed=10 + s, cell=0.05)
        bl = box2d_from_corners(CAM.project_left(corners(dims, loc, ry)), CAM.width, CAM.height)
        loc0 = _slide(CAM, loc, z + rng.uniform(0.5, 1.0, 3) * rng.choice([-1.0, 1.0], 3))
        for surf, errs in ((BOX_SURFACE, box_err), (surface_for("Pedestrian"), ped_err)):
            res = align_boxes(CAM, left, right, dims, loc0, ry, box_left=bl, surfaces=[surf] * 3)
            assert res.refined.all()
            errs += list(res.location[:, 2] - loc[:, 2])
    assert np.median(np.abs(ped_err)) < 0.06, ped_err
    assert np.median(box_err) > 0.1 and np.median(box_err) > 3 * np.median(np.abs(ped_err)), box_err


def test_surface_models():
    assert surface_for("Car") == BOX_SURFACE and surface_for("Van") == BOX_SURFACE
    assert surface_for("Cyclist").core_w < 1 and surface_for("Pedestrian").rows[1] < 1
    with pytest.raises(ValueError, match="fractions"):
        SurfaceModel(core_w=0.0)
    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    with pytest.raises(ValueError, match="surfaces: 1 models for 2 objects"):
        align_boxes(CAM, img, img, np.array([CAR, CAR]), np.array([[0, 1.65, 20.0], [3, 1.65, 20.0]]),
                    np.zeros(2), surfaces=[BOX_SURFACE])


def test_bad_input():
    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    loc = np.array([[0.0, 1.65, 20.0]])
    with pytest.raises(ValueError, match="right image"):
        align_boxes(CAM, img, img[:100], np.array([CAR]), loc, np.zeros(1))
    with pytest.raises(ValueError, match="cost"):
        align_boxes(CAM, img, img, np.array([CAR]), loc, np.zeros(1), cost="ssd")
    # Behind the camera / NaN: returned unchanged, never NaN.
    locs = np.array([[0.0, 1.65, -5.0], [np.nan, 1.0, 10.0]])
    res = align_boxes(CAM, img, img, np.array([CAR, CAR]), locs, np.zeros(2))
    assert not res.refined.any()
    empty = align_boxes(CAM, img, img, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    assert empty.location.shape == (0, 3)


def _one_car_at_18m(seed: int):
    """One car at 18 m, yaw 0.4, rendered in both views: its location, yaw, dims, the two images
    and its projected left box."""
    loc = np.array([[0.5, 1.65, 18.0]])
    ry = np.array([0.4])
    dims = np.tile(CAR, (1, 1))
    left = render(CAM, "left", dims, loc, ry, seed=seed)
    right = render(CAM, "right", dims, loc, ry, seed=seed)
    bl = box2d_from_corners(CAM.project_left(corners(dims, loc, ry)), CAM.width, CAM.height)
    return loc, ry, dims, left, right, bl


def test_only_occluders_mask_pixels_and_share_the_budget():
    """A spurious nearer box (a low-score detection) over a car takes nothing from it when it is
    not among the ``occluders``: the car's result is the one it gets alone; as an occluder it
    masks the car's pixels and halves its share of the pixel budget."""
    loc, ry, dims, left, right, bl = _one_car_at_18m(seed=5)
    loc0 = _slide(CAM, loc, loc[:, 2] + 1.2)
    alone = align_boxes(CAM, left, right, dims, loc0, ry, box_left=bl, screen=False, pixel_budget=600)
    # the spurious one: a box over the car's left two thirds, 8 m nearer
    ghost_box = bl.copy()
    ghost_box[0, 2] = bl[0, 0] + (bl[0, 2] - bl[0, 0]) * 2 / 3
    ghost_loc = _slide(CAM, loc, loc[:, 2] - 8.0)
    both = dict(box_left=np.vstack([bl, ghost_box]), screen=False, pixel_budget=600)
    d2, l2, r2 = np.vstack([dims, dims]), np.vstack([loc0, ghost_loc]), np.concatenate([ry, ry])
    quiet = align_boxes(CAM, left, right, d2, l2, r2, occluders=np.array([True, False]), **both)
    loud = align_boxes(CAM, left, right, d2, l2, r2, **both)
    assert alone.refined[0] and quiet.refined[0]
    np.testing.assert_array_equal(quiet.location[0], alone.location[0])
    assert quiet.n_pixels[0] == alone.n_pixels[0]
    assert loud.n_pixels[0] <= alone.n_pixels[0] // 2, (loud.n_pixels, alone.n_pixels)
    assert not np.array_equal(loud.location[0], alone.location[0])


def test_pixels_hidden_in_the_right_image_are_masked():
    """A car at 25 m with a nearer one (7 m, side on) just beside it on its right: apart in the left
    image, but the near car's larger disparity moves it over the far car's right half in the
    right image (the half-occluded band). Those left pixels have no match; dropping them keeps
    the depth, matching them pulls it towards the occluder (a little on this rendered texture; by
    metres on the generator's flat paint, models/README.md, session 18)."""
    loc = np.array([[0.0, 1.65, 25.0], [2.25, 1.65, 7.0]])
    ry = np.array([np.pi / 2, 0.0])
    dims = np.tile(CAR, (2, 1))
    left = render(CAM, "left", dims, loc, ry, seed=7)
    right = render(CAM, "right", dims, loc, ry, seed=7)
    bl = box2d_from_corners(CAM.project_left(corners(dims, loc, ry)), CAM.width, CAM.height)
    br = box2d_from_corners(CAM.project_right(corners(dims, loc, ry)), CAM.width, CAM.height)
    assert bl[1, 0] > bl[0, 2] + 2 and br[1, 0] < br[0, 2] - 20   # apart left, overlapping right
    masked, unmasked = [], []
    for dz in (1.5, -1.5):
        loc0 = _slide(CAM, loc, loc[:, 2] + np.array([dz, 0.3]))
        a = align_boxes(CAM, left, right, dims, loc0, ry, box_left=bl, screen=False)
        b = align_boxes(CAM, left, right, dims, loc0, ry, box_left=bl, screen=False, mask_occluders=False)
        assert a.refined[0] and a.n_pixels[0] < 0.8 * b.n_pixels[0], (a.n_pixels, b.n_pixels)
        masked.append(abs(a.location[0, 2] - loc[0, 2]))
        unmasked.append(abs(b.location[0, 2] - loc[0, 2]) if b.refined[0] else np.inf)
    assert max(masked) < 0.1, masked
    assert np.mean(unmasked) > np.mean(masked), (masked, unmasked)


def test_a_twin_detection_neither_masks_pixels_nor_screens():
    """The same car reported twice, with one box, the second report 1 m nearer (a person's
    pedestrian and cyclist detections, here on a car's render): without ``twins`` the farther
    report loses every pixel to the nearer one's box (or is screened) and stays unrefined; as
    twins it is aligned as if alone."""
    loc, ry, dims, left, right, bl = _one_car_at_18m(seed=6)
    loc0 = _slide(CAM, loc, loc[:, 2] + 1.0)
    alone = align_boxes(CAM, left, right, dims, loc0, ry, box_left=bl)
    two = dict(box_left=np.vstack([bl, bl]))
    d2, l2, r2 = np.vstack([dims, dims]), np.vstack([loc0, _slide(CAM, loc, loc[:, 2] - 0.0)]), np.concatenate([ry, ry])
    tw = np.array([[False, True], [True, False]])
    plain = align_boxes(CAM, left, right, d2, l2, r2, **two)
    twins = align_boxes(CAM, left, right, d2, l2, r2, twins=tw, **two)
    assert alone.refined[0] and abs(alone.location[0, 2] - loc[0, 2]) < 0.05
    assert not plain.refined[0]                                   # hidden behind its own twin
    assert twins.refined[0] and not twins.occluded.any()
    np.testing.assert_allclose(twins.location[0], alone.location[0], atol=1e-9)
    assert twins.n_pixels[0] == alone.n_pixels[0]
