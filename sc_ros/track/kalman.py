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


def process_noise(dt: float, q_pos: np.ndarray, q_yaw: np.ndarray) -> np.ndarray:
    """Process noise Q (N, 6, 6) over ``dt`` seconds for per-track densities ``q_pos`` (N,)
    (m^2/s^3, shared by x and z) and ``q_yaw`` (N,) (rad^2/s^3)."""
    q_pos, q_yaw = np.atleast_1d(q_pos).astype(np.float64), np.atleast_1d(q_yaw).astype(np.float64)
    tpos, tyaw = _unit_noise(round(float(dt), 9))          # cached per dt (to the ns)
    return q_pos[:, None, None] * tpos + q_yaw[:, None, None] * tyaw


def predict(x: np.ndarray, P: np.ndarray, dt: float, q_pos: np.ndarray, q_yaw: np.ndarray):
    """Predicted (x, P) after ``dt`` seconds: ``x' = F x``, ``P' = F P F^T + Q``.
    ``x`` (N, 6), ``P`` (N, 6, 6). F P F^T is written out by 3x3 blocks (F = [[I, dt I], [0, I]])."""
    x_new = x.copy()
    x_new[:, :3] += dt * x[:, 3:]
    P_new = P.copy()
    A, B, C, D = P[:, :3, :3], P[:, :3, 3:], P[:, 3:, :3], P[:, 3:, 3:]
    P_new[:, :3, :3] = A + dt * (B + C) + (dt * dt) * D
    P_new[:, :3, 3:] = B + dt * D
    P_new[:, 3:, :3] = C + dt * D
    P_new += process_noise(dt, q_pos, q_yaw)
    return x_new, P_new


def innovation_cov(P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Innovation covariance S = H P H^T + R (N, 3, 3) for measurement noise ``R`` (N, 3, 3)."""
    return P[:, :3, :3] + R


def inv3(S: np.ndarray) -> np.ndarray:
    """Inverses of the 3x3 matrices ``S`` (N, 3, 3), in closed form (the adjugate over the
    determinant): a batched LAPACK solve costs several times more at these sizes."""
    a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 0, 2]
    d, e, f = S[:, 1, 0], S[:, 1, 1], S[:, 1, 2]
    g, h, i = S[:, 2, 0], S[:, 2, 1], S[:, 2, 2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    inv = np.empty_like(S)
    det = a * A + b * B + c * C
    inv[:, 0, 0], inv[:, 1, 0], inv[:, 2, 0] = A, B, C
    inv[:, 0, 1], inv[:, 1, 1], inv[:, 2, 1] = c * h - b * i, a * i - c * g, b * g - a * h
    inv[:, 0, 2], inv[:, 1, 2], inv[:, 2, 2] = b * f - c * e, c * d - a * f, a * e - b * d
    return inv / det[:, None, None]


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
