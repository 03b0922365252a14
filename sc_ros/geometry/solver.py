"""3D box from 2D measurements: batched Gauss-Newton on the paper's 7 reprojection constraints.

Unknowns per object: the bottom-centre location (x, y, z) in metres (reference frame, KITTI)
and the yaw ``theta = rotation_y`` in radians; the dimensions (h, w, l) are fixed. The
constraints (pixels) are

    rows 0-3  u_l, v_t, u_r, v_b   the left 2D box (x1, y1, x2, y2)
    rows 4-5  u'_l, u'_r           the right 2D box's columns (x1, x2)
    row  6    u_p                  the column of the perspective keypoint (left image)
    rows 7-14 u_0..u_3, v_0..v_3   optional: all four bottom vertices (left image)

Each is the image coordinate of one box corner, projected with the **full** 3x4 matrices of
the camera (KITTI's P2/P3 carry translations; no baseline-only model). Which corner defines
which box edge depends on theta: at every evaluation all 8 corners are projected and the
extreme ones are taken (as Stereo R-CNN does), so the Jacobian row is that corner's.
The paper's closed-form equations are the special case of a pinhole camera at the origin
with corners chosen for one viewpoint quadrant.

Keypoint strategies (ablation): ``u_p=None`` and no ``vertices`` = box constraints only (6);
``u_p`` = the paper's single perspective keypoint (7); ``vertices`` (+ ``vertex_mask``) =
four bottom vertices (u and v each).

Truncation: a box edge within ``border_margin`` pixels of the image border is the border,
not the object, so its constraint is dropped. Non-finite measurements are dropped too.

Iteration: Gauss-Newton with an analytic Jacobian; a step that does not reduce the cost is
rejected and retried with Levenberg-Marquardt damping ``(J^T J + lambda diag(J^T J)) d = -J^T r``
(lambda x10 on failure, /10 on success). Initialisation: ``z0`` from the disparity of the box
edges (``f*b/d`` through the exact P matrices, ``StereoCamera.depth_from_disparity``), (x0, y0)
by back-projecting the left box centre at ``z0``, ``theta0 = alpha + arctan2(x0, z0)``.

Second start (yaw solved): near a quadrant boundary of alpha the perspective keypoint's
vertex and the box edges' corners switch, and the cost has a crease there; a start on the
crease can descend into a false minimum (about 1 in 2700 noiseless random boxes, up to 10 cm
and 0.06 rad off, all within 11 deg of a boundary). So an object whose yaw is free, started
from alpha (no ``init_rotation_y``) and whose alpha lies within ``multistart_deg`` of a
quadrant boundary is solved a second time from theta0 moved ``multistart_offset`` radians
towards the centre of its keypoint's quadrant (away from the crease); the solve of lower cost
is kept. Measured on 120,000 noiseless random boxes: 44 false minima with one start, none
with the second (starting across the boundary instead fixes only some).

Measurement validity (``valid = False``): the left box and the right box need a positive
width, the left box a positive height, and the right box must lie left of the left box: the
mean disparity of the usable (untruncated) edge pairs ``x_left - x_right`` must be positive
(no usable pair: no disparity test; depth then comes from the box height and keypoint).
Residual gate: a solve whose RMS reprojection residual exceeds ``max_residual_px`` (for a
left box up to ``RESIDUAL_REF_HEIGHT_PX`` = 100 px tall; proportionally more for taller
boxes, whose measured edges err by a proportionally larger number of pixels) is not valid
either: the measurements do not describe one box of these dims (a right box belonging to
another object, a garbage box). Measured with the shipped model on 40 frames of the tuning
set: good detections (within 1 m of a labelled car) reach 23.6 px RMS on a 186 px tall near
car and 11.7 px on a 95 px one, while detections 4-17 m off reach 30-44 px on 35-64 px tall
boxes. ``valid_measurements`` says which
objects passed the measurement test, so callers can tell the two apart.

Failure (``valid = False`` and ``converged = False``; location/angles stay finite, never
NaN): invalid measurements (above), fewer usable constraints than unknowns, no positive
disparity and no box height to start from, non-finite or non-positive dims or alpha, a
singular normal matrix at the estimate, or a residual above the gate. ``converged`` is False
as well when ``max_iterations`` ran out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sc_ros.geometry.box3d import alpha_to_ry, corner_offsets, ry_to_alpha, wrap_angle
from sc_ros.geometry.camera import StereoCamera
from sc_ros.geometry.keypoints import perspective_keypoint_index

N_ROWS = 15
ROW_NAMES = ("u_l", "v_t", "u_r", "v_b", "u'_l", "u'_r", "u_p",
             "u_0", "u_1", "u_2", "u_3", "v_0", "v_1", "v_2", "v_3")


@dataclass(frozen=True)
class SolveResult:
    """Per object (N): ``location`` (N, 3) bottom centre in metres (reference frame, KITTI),
    ``rotation_y`` and ``alpha`` (N,) radians in [-pi, pi);
    ``valid`` (N,) bool: the problem was solvable (enough usable constraints, positive
    disparity, finite inputs, non-singular at the estimate) -- use this to keep or drop;
    ``converged`` (N,) bool: valid and the iteration met its tolerance (a valid estimate that
    ran out of iterations, typically creeping along a crease of the cost, is still good to
    a fraction of the noise); ``residual`` (N,) RMS reprojection error in pixels over the
    constraints used (inf when no solve ran); ``iterations`` (N,); ``n_constraints`` (N,);
    ``used`` (N, 15) the constraints used; ``valid_measurements`` (N,) bool: the boxes passed
    the measurement test (module docstring), so ``valid_measurements & ~valid`` with a finite
    ``residual`` above the gate is a residual rejection."""

    location: np.ndarray
    rotation_y: np.ndarray
    alpha: np.ndarray
    valid: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    n_constraints: np.ndarray
    used: np.ndarray
    valid_measurements: np.ndarray


def _as(a, n: int, k: int | None = None) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return a.reshape(n) if k is None else a.reshape(n, k)


def build_measurements(camera: StereoCamera, box_left: np.ndarray, box_right: np.ndarray,
                       u_p: np.ndarray | None = None, vertices: np.ndarray | None = None,
                       vertex_mask: np.ndarray | None = None,
                       border_margin: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The measurement matrix (N, 15) and its usable-constraint mask (N, 15) (rows: module doc)."""
    bl = np.asarray(box_left, dtype=np.float64).reshape(-1, 4)
    n = bl.shape[0]
    br = _as(box_right, n, 4)
    m = np.zeros((n, N_ROWS))
    m[:, 0:4] = bl
    m[:, 4] = br[:, 0]
    m[:, 5] = br[:, 2]
    mask = np.zeros((n, N_ROWS), dtype=bool)
    w1, h1 = camera.width - 1.0 - border_margin, camera.height - 1.0 - border_margin
    mask[:, 0] = bl[:, 0] > border_margin
    mask[:, 1] = bl[:, 1] > border_margin
    mask[:, 2] = bl[:, 2] < w1
    mask[:, 3] = bl[:, 3] < h1
    mask[:, 4] = br[:, 0] > border_margin
    mask[:, 5] = br[:, 2] < w1
    if u_p is not None:
        m[:, 6] = _as(u_p, n)
        mask[:, 6] = True
    if vertices is not None:
        vv = np.asarray(vertices, dtype=np.float64).reshape(n, 4, 2)
        m[:, 7:11] = vv[..., 0]
        m[:, 11:15] = vv[..., 1]
        vm = np.ones((n, 4), dtype=bool) if vertex_mask is None else np.asarray(vertex_mask, bool).reshape(n, 4)
        mask[:, 7:11] = vm
        mask[:, 11:15] = vm
    finite = np.isfinite(m)
    mask &= finite
    m = np.where(finite, m, 0.0)
    return m, mask


def valid_measurements(box_left: np.ndarray, box_right: np.ndarray, mask: np.ndarray,
                       m: np.ndarray) -> np.ndarray:
    """(N,) bool: left box of positive width and height, right box of positive width, and a
    positive mean disparity over the usable edge pairs (``mask``/``m`` from
    :func:`build_measurements`); module docstring."""
    bl = np.asarray(box_left, dtype=np.float64).reshape(-1, 4)
    br = np.asarray(box_right, dtype=np.float64).reshape(-1, 4)
    with np.errstate(invalid="ignore"):
        ok = (bl[:, 2] > bl[:, 0]) & (bl[:, 3] > bl[:, 1]) & (br[:, 2] > br[:, 0])
    pair_l = mask[:, 0] & mask[:, 4]
    pair_r = mask[:, 2] & mask[:, 5]
    npair = pair_l.astype(float) + pair_r.astype(float)
    dsum = np.where(pair_l, m[:, 0] - m[:, 4], 0.0) + np.where(pair_r, m[:, 2] - m[:, 5], 0.0)
    return ok & ((npair == 0) | (dsum > 0))


def _initial_guess(camera: StereoCamera, m: np.ndarray, mask: np.ndarray, dims: np.ndarray,
                   alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(p0 (N, 4) = x, y, z, theta; ok (N,)) from box disparity and the left box centre."""
    pair_l = mask[:, 0] & mask[:, 4]
    pair_r = mask[:, 2] & mask[:, 5]
    npair = pair_l.astype(float) + pair_r.astype(float)
    d = (np.where(pair_l, m[:, 0] - m[:, 4], 0.0) + np.where(pair_r, m[:, 2] - m[:, 5], 0.0)) / np.maximum(npair, 1)
    # Box centre in the left image (fall back to the right box shifted by the disparity, then u_p).
    has_u = mask[:, 0] | mask[:, 2]
    u_left = np.where(mask[:, 0] & mask[:, 2], 0.5 * (m[:, 0] + m[:, 2]), np.where(mask[:, 0], m[:, 0], m[:, 2]))
    u_right = np.where(mask[:, 4] & mask[:, 5], 0.5 * (m[:, 4] + m[:, 5]),
                       np.where(mask[:, 4], m[:, 4], m[:, 5])) + d
    u_c = np.where(has_u, u_left, np.where(mask[:, 4] | mask[:, 5], u_right, m[:, 6]))
    v_c = np.where(mask[:, 1] & mask[:, 3], 0.5 * (m[:, 1] + m[:, 3]),
                   np.where(mask[:, 3], m[:, 3], np.where(mask[:, 1], m[:, 1], camera.cy)))
    # Depth from disparity through the exact P matrices (as StereoCamera.depth_from_disparity):
    # the point A + B z on the left pixel's ray projects to column u - d on the right.
    A, B = camera._ray_affine(u_c, v_c)
    Pr = camera.P_right
    ur = u_c - d
    c0 = A @ Pr[0, :3] + Pr[0, 3] - ur * (A @ Pr[2, :3] + Pr[2, 3])
    c1 = B @ Pr[0, :3] - ur * (B @ Pr[2, :3])
    height_px = m[:, 3] - m[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        z_disp = np.where((npair > 0) & (d > 0), -c0 / c1, np.inf)
        z_size = np.where(mask[:, 1] & mask[:, 3] & (height_px > 0), camera.fy * dims[:, 0] / height_px, np.inf)
    z0 = np.where(npair > 0, z_disp, z_size)
    ok = np.isfinite(z0) & (z0 > _MIN_DEPTH)
    z0 = np.where(ok, z0, 10.0)
    X = A + B * z0[:, None]
    ok &= np.all(np.isfinite(X), axis=1)
    X = np.where(np.isfinite(X), X, 0.0)
    p0 = np.stack([X[:, 0], X[:, 1] + 0.5 * dims[:, 0], z0, alpha_to_ry(alpha, X[:, 0], z0)], axis=1)
    return p0, ok


# Model rows: the 15 constraint rows, then the runner-up corner of each box edge (rows 0..5).
# Numerator / denominator component of the stacked homogeneous projection (left u, v, w,
# right u, v, w) for each of the 21 rows.
_COORD = np.array([0, 1, 0, 1, 2, 2, 0, 0, 0, 0, 0, 1, 1, 1, 1, 0, 1, 0, 1, 2, 2])  # 0 u, 1 v, 2 u'
_NUM = np.array([0, 1, 3])[_COORD]
_DEN = np.array([2, 2, 5])[_COORD]
_U_ROW = np.array([True, False, True, False, True, True])
_VAL_NUM = np.array([0, 1, 3])
_VAL_DEN = np.array([2, 2, 5])
# Rows taking the smallest / largest corner of a coordinate, and their runner-ups.
_LO_ROWS, _LO_COORD = np.array([0, 1, 4]), np.array([0, 1, 2])
_HI_ROWS, _HI_COORD = np.array([2, 3, 5]), np.array([0, 1, 2])
_ALT_LO_ROWS, _ALT_HI_ROWS = _LO_ROWS + 15, _HI_ROWS + 15
_MIN_DEPTH = 0.1  # metres; a step putting a corner closer than this to a camera is rejected
RESIDUAL_REF_HEIGHT_PX = 100.0  # the residual gate scales with left boxes taller than this
_EXACT_COST = 1e-12  # px^2; a sum of squared residuals below this is an exact fit


class _Model:
    """Predictions and Jacobians of the 15 constraint rows (plus the box edges' runner-up
    corners) for a batch of boxes with fixed dims."""

    def __init__(self, camera: StereoCamera, dims: np.ndarray, keypoint_index: np.ndarray,
                 tied_alpha: np.ndarray | None = None):
        off = corner_offsets(dims)                          # (N, 8, 3)
        # Objects with a finite tied alpha have theta = alpha + arctan2(x, z): theta follows
        # the position and its Jacobian column is folded into x and z (chain rule).
        self.tie = None if tied_alpha is None else np.isfinite(tied_alpha)
        self.tied_alpha = None if tied_alpha is None else np.where(self.tie, tied_alpha, 0.0)
        self.ox, self.oy, self.oz = off[..., 0], off[..., 1], off[..., 2]
        PP = np.vstack([camera.P_left, camera.P_right])     # (6, 4)
        self.PT = PP[:, :3].T.copy()
        self.pt = PP[:, 3].copy()
        self.num = PP[_NUM, :3]                             # (21, 3)
        self.den = PP[_DEN, :3]
        n = len(dims)
        self.corner = np.zeros((n, 21), dtype=np.int64)
        self.corner[:, 6] = np.asarray(keypoint_index, np.int64).reshape(n)
        self.corner[:, 7:11] = np.arange(4)
        self.corner[:, 11:15] = np.arange(4)
        self.base48 = (np.arange(n) * 48)[:, None]
        self.base8 = (np.arange(n) * 8)[:, None]

    def theta(self, p: np.ndarray) -> np.ndarray:
        """The yaw of each box at parameters ``p`` (N, 4): p[:, 3], or tied to alpha."""
        if self.tie is None:
            return p[:, 3]
        return np.where(self.tie, self.tied_alpha + np.arctan2(p[:, 0], p[:, 2]), p[:, 3])

    def evaluate(self, p: np.ndarray):
        """(pred (N, 21), J (N, 21, 4), min corner depth (N,), corner group of rows 0..5 (N, 6))."""
        n = len(p)
        theta = self.theta(p)
        c, s = np.cos(theta[:, None]), np.sin(theta[:, None])
        X = np.empty((n, 8, 3))
        rx = self.ox * c + self.oz * s                     # rotated corner offsets (N, 8)
        rz = self.oz * c - self.ox * s
        X[..., 0] = rx + p[:, 0:1]
        X[..., 1] = self.oy + p[:, 1:2]
        X[..., 2] = rz + p[:, 2:3]
        H = X @ self.PT + self.pt                           # (N, 8, 6): left u v w, right u v w
        vals = H[..., _VAL_NUM] / H[..., _VAL_DEN]          # (N, 8, 3): left u, left v, right u
        # Which corner gives each box edge: chosen by projecting at this estimate (Stereo R-CNN).
        # The runner-up is the next corner, skipping the extreme's vertical twin for columns
        # (corners k and k+4 share a column).
        order = np.argsort(vals, axis=1)
        lo, hi = order[:, 0], order[:, 7]
        alt_lo = np.where(order[:, 1] % 4 == lo % 4, order[:, 2], order[:, 1])
        alt_hi = np.where(order[:, 6] % 4 == hi % 4, order[:, 5], order[:, 6])
        alt_lo[:, 1], alt_hi[:, 1] = order[:, 1, 1], order[:, 6, 1]
        corner = self.corner
        corner[:, _LO_ROWS] = lo[:, _LO_COORD]
        corner[:, _HI_ROWS] = hi[:, _HI_COORD]
        corner[:, _ALT_LO_ROWS] = alt_lo[:, _LO_COORD]
        corner[:, _ALT_HI_ROWS] = alt_hi[:, _HI_COORD]
        flat = corner * 6 + self.base48                     # into H as (N * 48,)
        Hf = H.reshape(-1)
        den = Hf.take(flat + _DEN)
        pred = Hf.take(flat + _NUM) / den
        # d(num/den)/dX = (P_num - pred P_den) / den ; dX/dtheta = (rz, 0, -rx).
        J = np.empty((n, 21, 4))
        J[..., :3] = (self.num - pred[..., None] * self.den) / den[..., None]
        fc = corner + self.base8
        J[..., 3] = J[..., 0] * rz.take(fc) - J[..., 2] * rx.take(fc)
        if self.tie is not None and self.tie.any():
            r2 = p[:, 0] ** 2 + p[:, 2] ** 2
            t = self.tie[:, None]
            J[..., 0] += np.where(t, J[..., 3] * (p[:, 2] / r2)[:, None], 0.0)
            J[..., 2] -= np.where(t, J[..., 3] * (p[:, 0] / r2)[:, None], 0.0)
        group = np.where(_U_ROW, corner[:, :6] % 4, corner[:, :6])
        depth = H[..., _VAL_DEN[::2]].min(axis=(1, 2))
        return pred, J, depth, group


def solve_boxes(camera: StereoCamera, box_left: np.ndarray, box_right: np.ndarray,
                u_p: np.ndarray | None, dims: np.ndarray, alpha: np.ndarray,
                keypoint_index: np.ndarray | None = None, *, vertices: np.ndarray | None = None,
                vertex_mask: np.ndarray | None = None, fixed_z: np.ndarray | None = None,
                fixed_rotation_y: np.ndarray | None = None, fixed_alpha: np.ndarray | None = None,
                init_location: np.ndarray | None = None, init_rotation_y: np.ndarray | None = None,
                border_margin: float = 1.0, max_iterations: int = 12, step_tol: float = 1e-9,
                ftol: float = 1e-6, tie_px: float = 0.5, max_residual_px: float = np.inf,
                multistart_deg: float = 15.0, multistart_offset: float = 0.1) -> SolveResult:
    """Solve the 3D boxes of all N objects of a frame at once.

    Inputs (pixels, metres, radians): ``box_left``/``box_right`` (N, 4) = (x1, y1, x2, y2);
    ``u_p`` (N,) the perspective keypoint's column in the left image or None; ``dims`` (N, 3)
    = (h, w, l); ``alpha`` (N,) observation angle (initialises theta); ``keypoint_index`` (N,)
    which bottom vertex ``u_p`` belongs to (default ``perspective_keypoint_index(alpha)``);
    ``vertices`` (N, 4, 2) optional bottom vertices 0..3 with ``vertex_mask`` (N, 4);
    ``fixed_z`` (N,) solve only x, y, theta with z held (used after dense alignment);
    ``fixed_rotation_y`` (N,) hold theta (the network's orientation) and solve x, y, z; a
    non-finite entry leaves that object's theta free; ``fixed_alpha`` (N,) hold the observation
    angle instead (theta = alpha + arctan2(x, z) follows the solved position, so the returned
    alpha is exactly the given one), non-finite entries free;
    ``init_location`` (N, 3) / ``init_rotation_y`` (N,) override the initial guess.
    Iteration: at most ``max_iterations``; stops on an undamped step below ``step_tol``
    (metres / radians), a relative cost decrease below ``ftol``, or no descent left; edges whose
    runner-up corner is within ``tie_px`` pixels get one try of the other corner (see
    ``_gauss_newton``). ``border_margin``: pixels from the border within which an edge counts
    as truncated. ``max_residual_px``: the residual gate (RMS pixels for a box up to 100 px
    tall, scaled with taller boxes; module docstring; default none).
    ``multistart_deg`` / ``multistart_offset`` (degrees / radians): the second start near
    quadrant boundaries (module docstring; ``multistart_deg=0`` turns it off).
    """
    bl = np.asarray(box_left, dtype=np.float64).reshape(-1, 4)
    n = bl.shape[0]
    dims = _as(dims, n, 3)
    alpha = _as(alpha, n)
    m, mask = build_measurements(camera, bl, box_right, u_p, vertices, vertex_mask, border_margin)
    meas_ok = valid_measurements(bl, _as(box_right, n, 4), mask, m)
    kp = perspective_keypoint_index(np.where(np.isfinite(alpha), alpha, 0.0)) if keypoint_index is None \
        else np.asarray(keypoint_index, dtype=np.int64).reshape(n)
    ok = np.all(np.isfinite(dims) & (dims > 0), axis=1) & np.isfinite(alpha) & (kp >= 0) & (kp <= 3)
    dims = np.where(ok[:, None], dims, 1.0)
    alpha = np.where(ok, alpha, 0.0)
    kp = np.where(ok, kp, 0)
    p, ok_init = _initial_guess(camera, m, mask, dims, alpha)
    if init_location is not None:
        il = _as(init_location, n, 3)
        p[:, :3] = np.where(np.isfinite(il), il, p[:, :3])
        ok_init |= np.all(np.isfinite(il), axis=1) & (il[:, 2] > _MIN_DEPTH)
    if init_rotation_y is not None:
        ir = _as(init_rotation_y, n)
        p[:, 3] = np.where(np.isfinite(ir), ir, p[:, 3])
    free = np.ones((n, 4), dtype=bool)
    if fixed_z is not None:
        fz = _as(fixed_z, n)
        has = np.isfinite(fz) & (fz > _MIN_DEPTH)
        p[:, 2] = np.where(has, fz, p[:, 2])
        free[:, 2] = ~has
        ok_init |= has
    if fixed_rotation_y is not None:
        fr = _as(fixed_rotation_y, n)
        hold = np.isfinite(fr)
        p[:, 3] = np.where(hold, fr, p[:, 3])
        free[:, 3] = ~hold
    tied = None
    if fixed_alpha is not None:
        tied = np.where(ok, _as(fixed_alpha, n), np.nan)
        free[:, 3] &= ~np.isfinite(tied)
    n_used = mask.sum(axis=1)
    active = ok & meas_ok & ok_init & (n_used >= free.sum(axis=1))
    w = mask & active[:, None]

    model = _Model(camera, dims, kp, tied)
    p0 = p.copy()
    p, cost, J, converged, iters = _gauss_newton(model, p, m, w, free, active, max_iterations, step_tol,
                                                 ftol, tie_px)
    # Second start near a quadrant boundary (module docstring), on those objects only.
    # (An exact fit needs no second start: with 5 constraints, e.g. a truncated box, another
    # exact fit can exist, and a rounding-level cost difference must not pick it.)
    near = np.abs(wrap_angle(alpha - _nearest_boundary(alpha))) < np.radians(multistart_deg)
    retry = active & free[:, 3] & (cost > _EXACT_COST) & near
    if init_rotation_y is not None:
        retry &= ~np.isfinite(_as(init_rotation_y, n))
    if retry.any():
        r = np.flatnonzero(retry)
        p2 = p0[r].copy()
        p2[:, 3] += multistart_offset * np.sign(wrap_angle(_QUADRANT_CENTRE[kp[r]] - alpha[r]))
        m2 = _Model(camera, dims[r], kp[r], None if tied is None else tied[r])
        p2, cost2, J2, conv2, it2 = _gauss_newton(m2, p2, m[r], w[r], free[r], active[r], max_iterations,
                                                  step_tol, ftol, tie_px)
        better = cost2 < cost[r] * (1.0 - 1e-9) - _EXACT_COST
        b = r[better]
        p[b], cost[b], J[b], converged[b] = p2[better], cost2[better], J2[better], conv2[better]
        iters[r] += it2
    eye = np.eye(4)
    # A stationary point is a solution only if the normal matrix there is not singular.
    Jw = np.where(w[..., None] & free[:, None, :], J[:, :N_ROWS], 0.0)
    A = Jw.transpose(0, 2, 1) @ Jw + (~free)[:, :, None] * eye
    ev = np.linalg.eigvalsh(A)
    well = ev[:, 0] > 1e-9 * np.maximum(ev[:, -1], 1e-300)
    valid = active & well & np.all(np.isfinite(p), axis=1) & np.isfinite(cost)
    converged &= valid
    n_c = np.where(active, w.sum(axis=1), mask.sum(axis=1))
    rms = np.sqrt(np.where(np.isfinite(cost), cost, 0.0) / np.maximum(n_c, 1))
    rms = np.where(active & np.isfinite(cost), rms, np.inf)
    valid &= rms <= max_residual_px * np.maximum(1.0, (bl[:, 3] - bl[:, 1]) / RESIDUAL_REF_HEIGHT_PX)
    converged &= valid
    p[:, 3] = model.theta(p)
    p = np.where(np.isfinite(p), p, 0.0)
    ry = wrap_angle(p[:, 3])
    loc = p[:, :3].copy()
    return SolveResult(location=loc, rotation_y=ry, alpha=ry_to_alpha(ry, loc[:, 0], loc[:, 2]),
                       valid=valid, converged=converged, residual=rms, iterations=iters, n_constraints=n_c,
                       used=w, valid_measurements=meas_ok)


# Centre of the alpha quadrant in which each bottom vertex is the perspective keypoint
# (keypoints._NEAREST: vertex 1 for alpha in (0, 90) deg, 0 in (90, 180), 2 in (-90, 0), 3 in
# (-180, -90)).
_QUADRANT_CENTRE = np.radians([135.0, 45.0, -45.0, -135.0])


def _nearest_boundary(alpha: np.ndarray) -> np.ndarray:
    """The quadrant boundary (a multiple of pi/2, radians) nearest each alpha."""
    return np.round(np.asarray(alpha, dtype=np.float64) / (0.5 * np.pi)) * (0.5 * np.pi)


def _gauss_newton(model: _Model, p: np.ndarray, m: np.ndarray, w: np.ndarray, free: np.ndarray,
                  active: np.ndarray, max_iterations: int, step_tol: float, ftol: float, tie_px: float):
    """Damped Gauss-Newton from ``p`` (N, 4); returns (p, cost, J, converged, iterations).

    Convergence: a tiny undamped step, an exact fit, an accepted step lowering the cost by
    less than ``ftol`` of itself, or no descent even with heavy damping (the last two also
    end the iteration on a crease of the cost, where two corners tie for a box edge and
    Gauss-Newton alternates between the two sides).

    Spurious minima: a minimum next to a crease can be one of the piece on this side while the
    other side's piece fits better (seen on noiseless data). So before stopping, an edge whose
    runner-up corner is within ``tie_px`` pixels gets one undamped step with the runner-up's
    piece, kept (and iterated on) if it lowers the cost.
    """
    n = len(p)
    ar = np.arange(n)
    d4 = np.arange(4)
    w6 = w[:, :6]
    wfl = w.astype(np.float64)
    wjac = (w[..., None] & free[:, None, :]).astype(np.float64)       # (N, 15, 4)
    pinned = (~free).astype(np.float64)                               # fixed unknowns: unit diagonal

    def cost_of(pred, depth):
        r = (pred[:, :N_ROWS] - m) * wfl
        return r, np.where(depth > _MIN_DEPTH, (r * r).sum(axis=1), np.inf)

    pred, J, depth, _ = model.evaluate(p)
    r, cost = cost_of(pred, depth)
    active = active & np.isfinite(cost)
    lam = np.zeros(n)
    done = ~active
    converged = np.zeros(n, dtype=bool)
    iters = np.zeros(n, dtype=np.int64)
    tried = np.zeros((n, 6), dtype=bool)          # edges whose runner-up piece was tried
    flip = np.full(n, -1)                          # edge to try with its runner-up piece now
    flipping = np.zeros(n, dtype=bool)
    for _ in range(max_iterations):
        if done.all():
            break
        live = ~done
        Js, rs = J[:, :N_ROWS], r
        if flipping.any():
            fi = ar[flipping]
            Js, rs = Js.copy(), r.copy()
            Js[fi, flip[fi]] = J[fi, N_ROWS + flip[fi]]
            rs[fi, flip[fi]] = (pred[fi, N_ROWS + flip[fi]] - m[fi, flip[fi]]) * wfl[fi, flip[fi]]
        Jw = Js * wjac
        Jt = Jw.transpose(0, 2, 1)
        A = Jt @ Jw
        g = Jt @ rs[..., None]
        diag = A[:, d4, d4]
        A[:, d4, d4] = diag * (1.0 + 1e-12 + lam[:, None]) + 1e-12 + pinned + done[:, None]
        step = np.linalg.solve(A, -g)[..., 0] * (live[:, None] & free)
        pred_n, J_n, depth_n, _ = model.evaluate(p + step)
        r_n, cost_n = cost_of(pred_n, depth_n)
        # Rounding-level increases count as no change, so converged steps are not rejected.
        accept = live & (cost_n <= cost * (1.0 + 1e-12) + 1e-30)
        improved = accept & (cost_n < cost * (1.0 - ftol))
        accept &= ~flipping | improved                # a runner-up step is kept only if it helps
        if accept.any():
            ia = ar[accept]
            p[ia] += step[ia]
            pred[ia], J[ia], r[ia], cost[ia] = pred_n[ia], J_n[ia], r_n[ia], cost_n[ia]
        iters += live
        at_min = live & ((accept & (~improved | ((lam == 0) & (np.abs(step).max(axis=1) < step_tol))))
                         | (cost < 1e-20) | (lam > 1e6) | (flipping & ~accept))
        lam = np.where(accept, np.where(lam > 1e-7, lam * 0.1, 0.0),
                       np.where(flipping, lam, np.maximum(lam * 10.0, 1e-4)))
        flipping = np.zeros(n, dtype=bool)
        if at_min.any():
            # Before stopping, try the runner-up piece of the most nearly tied edge not tried yet.
            gap = np.where(w6 & ~tried, np.abs(pred[:, :6] - pred[:, N_ROWS:]), np.inf)
            best = np.argmin(gap, axis=1)
            flipping = at_min & (cost > 1e-20) & (gap[ar, best] < tie_px)
            flip = np.where(flipping, best, -1)
            tried[ar[flipping], best[flipping]] = True
            lam[flipping] = 0.0
            newly = at_min & ~flipping
            converged |= newly
            done |= newly
    cost = np.where(active, cost, np.inf)
    return p, cost, J, converged, iters
