"""7-constraint Gauss-Newton solver: exact recovery, noise vs the stereo bound, truncation,
keypoint strategies, fixed depth, degenerate input."""

import numpy as np
import pytest

from sc_ros.geometry.box3d import bottom_vertices, box2d_from_corners, corners, ry_to_alpha, wrap_angle
from sc_ros.geometry.camera import kitti_like_camera
from sc_ros.geometry.keypoints import perspective_keypoint_index
from sc_ros.geometry.solver import _Model, build_measurements, solve_boxes

CAM = kitti_like_camera()
SIZES = np.array([(1.53, 1.63, 3.88), (1.76, 0.66, 0.84), (1.74, 0.6, 1.76)])  # Car, Pedestrian, Cyclist


def _scene(n, seed, inside=True):
    """Random boxes (z 5..80, x -20..20, any yaw, the three classes) and their exact measurements.
    ``inside``: keep only boxes wholly inside both images (no truncation)."""
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o[0]) for o in out) < n:
        k = 6 * n
        z = rng.uniform(5, 80, k)
        if inside:
            # Half anywhere in x, half within the view cone, so near boxes fit in the image too.
            x = np.where(rng.random(k) < 0.5, rng.uniform(-20, 20, k), rng.uniform(-0.7, 0.7, k) * np.minimum(z, 28))
        else:
            # Straddling the left or right image border.
            z = rng.uniform(6, 40, k)
            side = np.where(rng.random(k) < 0.5, -CAM.cx, CAM.width - CAM.cx) / CAM.fx
            x = side * z + rng.uniform(-1.0, 1.0, k)
        loc = np.stack([x, rng.uniform(1.2, 2.0, k), z], axis=-1)
        ry = rng.uniform(-np.pi, np.pi, k)
        dims = SIZES[rng.integers(0, 3, k)]
        c = corners(dims, loc, ry)
        bl = box2d_from_corners(CAM.project_left(c), CAM.width, CAM.height, clip=False)
        br = box2d_from_corners(CAM.project_right(c), CAM.width, CAM.height, clip=False)
        if inside:
            keep = (bl[:, 0] > 2) & (bl[:, 2] < CAM.width - 3) & (bl[:, 1] > 2) & (bl[:, 3] < CAM.height - 3) \
                & (br[:, 0] > 2) & (br[:, 2] < CAM.width - 3)
        else:
            keep = (bl[:, 2] > 40) & (bl[:, 0] < CAM.width - 40) & (br[:, 2] > 40) & (br[:, 0] < CAM.width - 40) \
                & (bl[:, 1] > 2) & (bl[:, 3] < CAM.height - 3) & (c[..., 2].min(axis=1) > 1.0)
        out.append((loc[keep], ry[keep], dims[keep], bl[keep], br[keep]))
    loc, ry, dims, bl, br = (np.concatenate(a)[:n] for a in zip(*out))
    alpha = ry_to_alpha(ry, loc[:, 0], loc[:, 2])
    kp = perspective_keypoint_index(alpha)
    verts = CAM.project_left(bottom_vertices(dims, loc, ry))
    up = verts[np.arange(n), kp, 0]
    return loc, ry, dims, bl, br, alpha, up, verts


def _check_exact(res, loc, ry):
    assert res.valid.all() and res.converged.all()
    assert np.abs(res.location - loc).max() < 1e-3
    assert np.abs(wrap_angle(res.rotation_y - ry)).max() < 1e-4
    assert np.all(np.isfinite(res.residual)) and res.residual.max() < 1e-4


def test_noiseless_exact_recovery():
    loc, ry, dims, bl, br, alpha, up, _ = _scene(1500, seed=0)
    # The scene spans the required ranges.
    assert loc[:, 2].min() < 7 and loc[:, 2].max() > 75 and np.abs(loc[:, 0]).max() > 15
    res = solve_boxes(CAM, bl, br, up, dims, alpha)
    _check_exact(res, loc, ry)
    assert np.all(res.n_constraints == 7)
    np.testing.assert_allclose(np.abs(wrap_angle(res.alpha - alpha)).max(), 0.0, atol=1e-4)


def test_noiseless_truncated_boxes_drop_border_constraints():
    loc, ry, dims, bl, br, alpha, up, _ = _scene(600, seed=1, inside=False)
    blc = np.clip(bl, 0, [CAM.width - 1, CAM.height - 1] * 2)
    brc = np.clip(br, 0, [CAM.width - 1, CAM.height - 1] * 2)
    truncated = np.any(blc != bl, axis=1) | np.any(brc != br, axis=1)
    assert truncated.mean() > 0.3
    res = solve_boxes(CAM, blc, brc, up, dims, alpha)
    # Border edges were dropped, never used.
    assert np.all(res.used[blc[:, 0] == 0, 0] == 0) and np.all(res.used[blc[:, 2] == CAM.width - 1, 2] == 0)
    assert np.all(res.n_constraints[truncated] < 7)
    ok = res.valid
    assert ok.mean() > 0.9
    big = ok & (res.n_constraints >= 5)
    assert np.abs(res.location[big] - loc[big]).max() < 1e-3
    assert np.abs(wrap_angle(res.rotation_y[big] - ry[big])).max() < 1e-4


def test_keypoint_strategies():
    loc, ry, dims, bl, br, alpha, up, verts = _scene(300, seed=2)
    none = solve_boxes(CAM, bl, br, None, dims, alpha)
    assert np.all(none.n_constraints == 6)
    four = solve_boxes(CAM, bl, br, None, dims, alpha, vertices=verts)
    assert np.all(four.n_constraints == 14)
    _check_exact(four, loc, ry)
    # Some vertices hidden (mask): still exact.
    mask = np.ones((300, 4), dtype=bool)
    mask[:, 3] = False
    part = solve_boxes(CAM, bl, br, up, dims, alpha, vertices=verts, vertex_mask=mask)
    assert np.all(part.n_constraints == 7 + 6)
    _check_exact(part, loc, ry)
    # Without a keypoint, the boxes alone still fix most objects exactly.
    good = np.abs(none.location - loc).max(axis=1) < 1e-3
    assert good.mean() > 0.9


def test_noise_depth_rmse_within_twice_the_stereo_bound():
    """sigma_d: the solver's depth is driven by the disparity of the two box-edge pairs,
    d = ((u_l - u'_l) + (u_r - u'_r)) / 2; with independent noise sigma on each edge this has
    variance (4 sigma^2) / 4, so sigma_d = sigma = 0.5 px and sigma_z = z^2 sigma / (f b).
    (Known dims add a size cue, so the solver does better than this bound; it must also be
    close to the linearised optimum of all 7 constraints.)"""
    sigma = 0.5
    n = 2500
    loc, ry, dims, bl, br, alpha, up, _ = _scene(n, seed=3)
    rng = np.random.default_rng(4)
    e = rng.normal(0.0, sigma, (n, 7))
    bln = bl + e[:, :4]
    brn = br.copy()
    brn[:, 0] += e[:, 4]
    brn[:, 2] += e[:, 5]
    res = solve_boxes(CAM, bln, brn, up + e[:, 6], dims, alpha)
    assert res.valid.all() and res.converged.mean() > 0.9
    assert np.all(np.isfinite(res.location))
    fb = CAM.fx * CAM.baseline
    # Linearised (Cramer-Rao) depth spread of the 7-constraint least squares at the truth.
    kp = perspective_keypoint_index(alpha)
    m, w = build_measurements(CAM, bl, br, up)
    _, J, _, _ = _Model(CAM, dims, kp).evaluate(np.c_[loc, ry])
    J = np.where(w[..., None], J[:, :15], 0.0)
    cov = np.linalg.inv(np.einsum("nki,nkj->nij", J, J)) * sigma**2
    for lo in (5, 20, 35, 50, 65):
        sel = (loc[:, 2] >= lo) & (loc[:, 2] < lo + 15)
        assert sel.sum() > 200
        rmse = np.sqrt(np.mean((res.location[sel, 2] - loc[sel, 2]) ** 2))
        bound = np.sqrt(np.mean(loc[sel, 2] ** 4)) * sigma / fb
        assert rmse <= 2.0 * bound, (lo, rmse, bound)
        crlb = np.sqrt(np.mean(cov[sel, 2, 2]))
        assert 0.75 * crlb < rmse < 1.35 * crlb, (lo, rmse, crlb)


def test_fixed_depth():
    loc, ry, dims, bl, br, alpha, up, _ = _scene(100, seed=5)
    res = solve_boxes(CAM, bl, br, up, dims, alpha, fixed_z=loc[:, 2])
    _check_exact(res, loc, ry)
    # A wrong depth stays where it was put; x follows the viewing ray.
    zf = loc[:, 2] + 1.0
    res = solve_boxes(CAM, bl, br, up, dims, alpha, fixed_z=zf)
    assert res.valid.all()
    np.testing.assert_array_equal(res.location[:, 2], zf)
    assert np.all(res.residual > 1e-3)


def test_fixed_rotation():
    """A held theta (the network's orientation) is kept exactly; x, y, z are solved. With the
    true theta the solution is exact; NaN entries leave theta free."""
    loc, ry, dims, bl, br, alpha, up, _ = _scene(100, seed=6)
    res = solve_boxes(CAM, bl, br, up, dims, alpha, fixed_rotation_y=ry)
    _check_exact(res, loc, ry)
    held = wrap_angle(ry + 0.1)
    res = solve_boxes(CAM, bl, br, up, dims, alpha, fixed_rotation_y=held)
    assert res.valid.all()
    np.testing.assert_allclose(wrap_angle(res.rotation_y - held), 0.0, atol=1e-12)
    assert np.all(res.residual > 1e-3)
    free = np.where(np.arange(100) % 2 == 0, held, np.nan)
    res = solve_boxes(CAM, bl, br, up, dims, alpha, fixed_rotation_y=free)
    np.testing.assert_allclose(wrap_angle(res.rotation_y[0::2] - held[0::2]), 0.0, atol=1e-12)
    np.testing.assert_allclose(wrap_angle(res.rotation_y[1::2] - ry[1::2]), 0.0, atol=1e-6)


def test_fixed_alpha():
    """A held observation angle: theta follows the solved position (alpha exactly the given
    one), exact with the true alpha; NaN entries leave theta free."""
    loc, ry, dims, bl, br, alpha, up, _ = _scene(100, seed=6)
    res = solve_boxes(CAM, bl, br, up, dims, alpha, fixed_alpha=alpha)
    _check_exact(res, loc, ry)
    held = wrap_angle(alpha + 0.1)
    res = solve_boxes(CAM, bl, br, up, dims, alpha, fixed_alpha=held)
    assert res.valid.all() and np.all(res.residual > 1e-3)
    np.testing.assert_allclose(wrap_angle(res.alpha - held), 0.0, atol=1e-9)
    np.testing.assert_allclose(wrap_angle(res.rotation_y - held - np.arctan2(res.location[:, 0],
                                                                            res.location[:, 2])), 0.0, atol=1e-9)
    free = np.where(np.arange(100) % 2 == 0, held, np.nan)
    res = solve_boxes(CAM, bl, br, up, dims, alpha, fixed_alpha=free)
    np.testing.assert_allclose(wrap_angle(res.alpha[0::2] - held[0::2]), 0.0, atol=1e-9)
    np.testing.assert_allclose(wrap_angle(res.rotation_y[1::2] - ry[1::2]), 0.0, atol=1e-6)


def test_degenerate_inputs_flag_failure_without_nan():
    loc, ry, dims, bl, br, alpha, up, _ = _scene(8, seed=6)
    bl, br, dims, alpha, up = bl.copy(), br.copy(), dims.copy(), alpha.copy(), up.copy()
    dims[0] = 0.0                                  # zero size
    dims[1, 2] = np.nan                            # NaN length
    br[2] = bl[2] + [30, 0, 30, 0]                 # right box right of the left box: negative disparity
    bl[3] = [0, 0, CAM.width - 1, CAM.height - 1]  # everything on the border
    br[3] = [0, 0, CAM.width - 1, CAM.height - 1]
    alpha[4] = np.inf
    bl[5] = np.nan
    res = solve_boxes(CAM, bl, br, up, dims, alpha)
    assert res.valid.tolist() == [False] * 6 + [True] * 2
    assert not res.converged[:6].any()
    for a in (res.location, res.rotation_y, res.alpha):
        assert not np.any(np.isnan(a))
    assert not np.any(np.isnan(res.residual))
    # The healthy objects of the same batch are unaffected.
    assert np.abs(res.location[6:] - loc[6:]).max() < 1e-3
    # Empty batch.
    empty = solve_boxes(CAM, np.zeros((0, 4)), np.zeros((0, 4)), None, np.zeros((0, 3)), np.zeros(0))
    assert empty.location.shape == (0, 3)


@pytest.mark.parametrize("deg", [0.0, 90.0, 180.0, -90.0, 0.5, 89.5])
def test_axis_aligned_views(deg):
    """Views along the box axes put the solution on a crease of the cost (corners tie)."""
    n = 5
    alpha = np.full(n, np.deg2rad(deg))
    loc = np.stack([np.linspace(-4, 4, n), np.full(n, 1.6), np.linspace(8, 60, n)], axis=-1)
    ry = wrap_angle(alpha + np.arctan2(loc[:, 0], loc[:, 2]))
    dims = np.tile(SIZES[0], (n, 1))
    c = corners(dims, loc, ry)
    bl = box2d_from_corners(CAM.project_left(c), CAM.width, CAM.height, clip=False)
    br = box2d_from_corners(CAM.project_right(c), CAM.width, CAM.height, clip=False)
    kp = perspective_keypoint_index(alpha)
    up = CAM.project_left(bottom_vertices(dims, loc, ry))[np.arange(n), kp, 0]
    res = solve_boxes(CAM, bl, br, up, dims, alpha)
    assert res.valid.all()
    assert np.abs(res.location - loc).max() < 1e-3
    assert np.abs(wrap_angle(res.rotation_y - ry)).max() < 1e-4


def test_degenerate_boxes_are_invalid():
    """Zero-width, zero-height, point and inverted left boxes, a zero-width right box and a right
    box right of the left box: all invalid (they used to come back valid with 12-32 px residuals)."""
    loc, ry, dims, bl, br, alpha, up, _ = _scene(8, seed=16)
    bl, br = bl.copy(), br.copy()
    bl[0, 2] = bl[0, 0]                            # zero width
    bl[1, 3] = bl[1, 1]                            # zero height
    bl[2] = [bl[2, 0], bl[2, 1], bl[2, 0], bl[2, 1]]   # a point
    bl[3, [0, 2]] = bl[3, [2, 0]]                  # inverted (x2 < x1)
    br[4, 2] = br[4, 0]                            # zero-width right box
    br[5, [0, 2]] = bl[5, [0, 2]] + 3.0            # right box 3 px right of the left box
    res = solve_boxes(CAM, bl, br, up, dims, alpha)
    assert res.valid.tolist() == [False] * 6 + [True] * 2
    assert res.valid_measurements.tolist() == [False] * 6 + [True] * 2
    for fixed in ({"fixed_alpha": alpha}, {"fixed_rotation_y": ry}):
        assert solve_boxes(CAM, bl, br, up, dims, alpha, **fixed).valid.tolist() == [False] * 6 + [True] * 2
    assert np.abs(res.location[6:] - loc[6:]).max() < 1e-3


def test_residual_gate():
    """A solve whose RMS residual exceeds ``max_residual_px`` is invalid; its measurements were valid."""
    loc, ry, dims, bl, br, alpha, up, _ = _scene(6, seed=17)
    bl = bl.copy()
    bl[0, 3] += 25.0                               # bottom edge 25 px off: no box of these dims fits
    free = solve_boxes(CAM, bl, br, up, dims, alpha)
    assert free.valid.all() and free.residual[0] > 3.0 and free.residual[1:].max() < 1e-4
    gated = solve_boxes(CAM, bl, br, up, dims, alpha, max_residual_px=3.0)
    assert gated.valid.tolist() == [False] + [True] * 5
    assert gated.valid_measurements.all() and not gated.converged[0]
    assert gated.residual[0] == pytest.approx(free.residual[0])


def test_solved_yaw_has_no_false_minima_near_quadrant_boundaries():
    """orientation="solve" on 10,000 noiseless random boxes: every one within 1 mm and 1e-4 rad.
    (One start alone fell into false minima next to the creases at alpha = k * 90 deg: 6 of
    these 10,000, up to 6 cm and 0.03 rad off.)"""
    loc, ry, dims, bl, br, alpha, up, _ = _scene(10000, seed=5)
    near = np.abs(wrap_angle(alpha - np.round(alpha / (np.pi / 2)) * (np.pi / 2))) < np.radians(5)
    assert near.sum() > 800                         # the boundary neighbourhoods are well sampled
    res = solve_boxes(CAM, bl, br, up, dims, alpha)
    assert res.valid.all()
    assert np.abs(res.location - loc).max() < 1e-3
    assert np.abs(wrap_angle(res.rotation_y - ry)).max() < 1e-4
    # Without the second start the same boxes do land in false minima (the test has teeth).
    single = solve_boxes(CAM, bl, br, up, dims, alpha, multistart_deg=0.0)
    assert np.sum(np.abs(single.location - loc).max(axis=1) > 1e-3) > 0
