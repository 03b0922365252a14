"""Constant-velocity Kalman filter on the ground plane, batched over tracks (numpy only).

State per track (6,): ``(x, z, yaw, vx, vz, yaw_rate)`` in metres, radians, m/s and rad/s,
in the tracking frame (the camera frame, or the first camera frame of an odometry-compensated
run; ``x`` right, ``z`` forward, ``yaw`` = KITTI ``rotation_y`` about the vertical axis).
Measurement (3,): ``(x, z, yaw)``.

Motion model: each of the three coordinates moves at constant velocity, disturbed by white
acceleration noise of spectral density ``q`` (m^2/s^3 for x and z, rad^2/s^3 for yaw), which
gives the usual discretisation over ``dt`` seconds::

    F = [[I, dt I], [0, I]]      Q_axis = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]

Every function takes stacked arrays (``N`` tracks) so that a frame costs a handful of numpy
calls whatever the number of tracks.
"""

from __future__ import annotations

import functools

import numpy as np

STATE_DIM, MEAS_DIM = 6, 3
H = np.concatenate([np.eye(3), np.zeros((3, 3))], axis=1)  # measurement matrix (3, 6)


def transition(dt: float) -> np.ndarray:
    """State transition matrix F (6, 6) over ``dt`` seconds."""
    F = np.eye(STATE_DIM)
    F[0, 3] = F[1, 4] = F[2, 5] = dt
    return F


@functools.lru_cache(maxsize=8)
def _unit_noise(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Q over ``dt`` of unit density for x and z, and for yaw (6, 6) each (read-only)."""
    a, b, c = dt ** 3 / 3.0, dt ** 2 / 2.0, dt
    tpos = np.zeros((STATE_DIM, STATE_DIM))
    tpos[[0, 1, 3, 4], [0, 1, 3, 4]] = a, a, c, c
    tpos[[0, 3, 1, 4], [3, 0, 4, 1]] = b
    tyaw = np.zeros((STATE_DIM, STATE_DIM))
    tyaw[[2, 5], [2, 5]] = a, c
    tyaw[[2, 5], [5, 2]] = b
    tpos.flags.writeable = tyaw.flags.writeable = False
    return tpos, tyaw


@functools.lru_cache(maxsize=8)
def _predict_maps(dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear maps of one prediction over ``dt`` (read-only): ``F^T`` (6, 6) for row states,
    ``(F kron F)^T`` (36, 36) so that a flattened ``P`` row times it is ``F P F^T`` flattened, and
    the unit noises stacked (2, 36) so that ``(q_pos, q_yaw)`` rows times it is ``Q`` flattened.
    One matrix product each over every track: a frame's prediction is three BLAS calls instead
    of a dozen block operations on strided (N, 3, 3) views."""
    F = transition(dt)
    tpos, tyaw = _unit_noise(dt)
    maps = F.T.copy(), np.kron(F, F).T.copy(), np.stack([tpos.reshape(-1), tyaw.reshape(-1)])
    for m in maps:
        m.flags.writeable = False
    return maps


def process_noise(dt: float, q_pos: np.ndarray, q_yaw: np.ndarray) -> np.ndarray:
    """Process noise Q (N, 6, 6) over ``dt`` seconds for per-track densities ``q_pos`` (N,)
    (m^2/s^3, shared by x and z) and ``q_yaw`` (N,) (rad^2/s^3)."""
    q_pos, q_yaw = np.atleast_1d(q_pos).astype(np.float64), np.atleast_1d(q_yaw).astype(np.float64)
    tpos, tyaw = _unit_noise(round(float(dt), 9))          # cached per dt (to the ns)
    return q_pos[:, None, None] * tpos + q_yaw[:, None, None] * tyaw


def predict(x: np.ndarray, P: np.ndarray, dt: float, q_pos: np.ndarray, q_yaw: np.ndarray):
    """Predicted (x, P) after ``dt`` seconds: ``x' = F x``, ``P' = F P F^T + Q``.
    ``x`` (N, 6), ``P`` (N, 6, 6); ``q_pos``, ``q_yaw`` (N,) as in ``process_noise``."""
    n = len(x)
    Ft, FFt, units = _predict_maps(round(float(dt), 9))    # cached per dt (to the ns)
    q = np.empty((n, 2))
    q[:, 0], q[:, 1] = q_pos, q_yaw
    # Q has no entry where both densities do: the product adds exact zeros, so it is the same Q
    P_new = P.reshape(n, STATE_DIM * STATE_DIM) @ FFt + q @ units
    return x @ Ft, P_new.reshape(n, STATE_DIM, STATE_DIM)


def innovation_cov(P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Innovation covariance S = H P H^T + R (N, 3, 3) for measurement noise ``R`` (N, 3, 3)."""
    return P[:, :3, :3] + R


# Cofactor C[r, c] of a 3x3 matrix M flattened row-major (entry 3 r + c) as the difference of two
# products of entries, C = M[i0] M[i1] - M[i2] M[i3]: the rows of _CO are (i0, i1, i2, i3) for
# each of the nine cofactors, flattened so that one gather fetches every factor.
_CO = np.array([[4, 5, 3, 2, 0, 1, 1, 2, 0],
                [8, 6, 7, 7, 8, 6, 5, 3, 4],
                [5, 3, 4, 1, 2, 0, 2, 0, 1],
                [7, 8, 6, 8, 6, 7, 4, 5, 3]]).reshape(-1)


def inv3(S: np.ndarray) -> np.ndarray:
    """Inverses of the 3x3 matrices ``S`` (N, 3, 3), in closed form (the adjugate = the
    transposed cofactors, over the determinant): a batched LAPACK solve costs several times more
    at these sizes, and one gather of the flattened matrices gives every cofactor's factors."""
    n = len(S)
    m = S.reshape(n, 9)
    g = m.take(_CO, axis=1).reshape(n, 4, 9)
    cof = g[:, 0] * g[:, 1] - g[:, 2] * g[:, 3]                             # (N, 9), row-major
    det = m[:, 0] * cof[:, 0] + m[:, 1] * cof[:, 1] + m[:, 2] * cof[:, 2]     # along the first row
    return (cof / det[:, None]).reshape(n, 3, 3).transpose(0, 2, 1)


def update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray):
    """Kalman update of (x (N, 6), P (N, 6, 6)) with measurements ``z`` (N, 3) of noise ``R``
    (N, 3, 3). The yaw residual is taken as given (the caller unwraps the measured yaw to the
    predicted one first). ``P' = P - K H P`` (equal to the Joseph form for the optimal gain K),
    symmetrised."""
    S = innovation_cov(P, R)
    PHt = P[:, :, :3]                                            # P H^T (N, 6, 3)
    K = PHt @ inv3(S)                                            # (N, 6, 3)
    y = z - x[:, :3]
    x_new = x + (K @ y[:, :, None])[:, :, 0]
    P_new = P - K @ PHt.transpose(0, 2, 1)
    P_new = 0.5 * (P_new + P_new.transpose(0, 2, 1))
    return x_new, P_new


def initial_state(z: np.ndarray, R: np.ndarray, vel_sigma: np.ndarray, yaw_rate_sigma: np.ndarray):
    """State and covariance of new tracks from their first measurement ``z`` (N, 3): zero
    velocity with std ``vel_sigma`` (N,) m/s and ``yaw_rate_sigma`` (N,) rad/s."""
    n = len(z)
    x = np.zeros((n, STATE_DIM))
    x[:, :3] = z
    P = np.zeros((n, STATE_DIM, STATE_DIM))
    P[:, :3, :3] = R
    P[:, 3, 3] = P[:, 4, 4] = np.asarray(vel_sigma, np.float64) ** 2
    P[:, 5, 5] = np.asarray(yaw_rate_sigma, np.float64) ** 2
    return x, P
