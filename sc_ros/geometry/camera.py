"""Rectified stereo camera model.

Frames: the left rectified camera optical frame (x right, y down, z forward, metres)
is the reference frame of every 3D quantity in the project. For KITTI that frame is
the rectified camera-0 frame, and ``P_left``/``P_right`` are ``P2``/``P3`` which carry
a translation (``P[0, 3] = -fx * t_x``); keep the full matrices, never just a baseline.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import numpy as np


class CameraError(ValueError):
    """A camera model that cannot be a rectified stereo pair (names the problem)."""


@dataclass(frozen=True)
class StereoCamera:
    """A rectified stereo pair.

    ``P_left`` and ``P_right`` are 3x4 projection matrices (pixels) mapping homogeneous
    points in the reference frame to the left/right rectified image. ``width`` and
    ``height`` are the image size in pixels (both images share it).
    """

    P_left: np.ndarray
    P_right: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        pl = np.asarray(self.P_left, dtype=np.float64).reshape(3, 4)
        pr = np.asarray(self.P_right, dtype=np.float64).reshape(3, 4)
        object.__setattr__(self, "P_left", pl)
        object.__setattr__(self, "P_right", pr)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        if not (np.all(np.isfinite(pl)) and np.all(np.isfinite(pr))):
            raise CameraError("P: projection matrix contains NaN or inf")
        if self.width <= 0 or self.height <= 0:
            raise CameraError(f"size: image size must be positive, got {self.width}x{self.height}")
        if pl[0, 0] <= 0 or pl[1, 1] <= 0:
            raise CameraError(f"P: focal lengths must be positive, got fx={pl[0, 0]} fy={pl[1, 1]}")

    # Intrinsics of the left rectified image (pixels).
    @property
    def fx(self) -> float:
        return float(self.P_left[0, 0])

    @property
    def fy(self) -> float:
        return float(self.P_left[1, 1])

    @property
    def cx(self) -> float:
        return float(self.P_left[0, 2])

    @property
    def cy(self) -> float:
        return float(self.P_left[1, 2])

    @property
    def baseline(self) -> float:
        """Stereo baseline in metres: ``(P_left[0,3] - P_right[0,3]) / fx``."""
        return float((self.P_left[0, 3] - self.P_right[0, 3]) / self.P_left[0, 0])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.width, self.height

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_kitti_calib(cls, calib: str | os.PathLike | dict, width: int, height: int) -> StereoCamera:
        """Camera from a KITTI object ``calib`` file (or its parsed dict): ``P_left = P2``,
        ``P_right = P3``; the reference frame is KITTI's rectified camera-0 frame."""
        d = parse_kitti_calib(calib) if not isinstance(calib, dict) else calib
        where = "calib dict" if isinstance(calib, dict) else str(calib)
        for key in ("P2", "P3"):
            if key not in d:
                raise CameraError(f"{where}: missing {key}")
        return cls(np.asarray(d["P2"]).reshape(3, 4), np.asarray(d["P3"]).reshape(3, 4), width, height)

    # ------------------------------------------------------------------ projection
    def P(self, side: str) -> np.ndarray:
        """The 3x4 projection matrix of ``side`` ('left' or 'right')."""
        if side == "left":
            return self.P_left
        if side == "right":
            return self.P_right
        raise ValueError(f"side: expected 'left' or 'right', got {side!r}")

    def project(self, points: np.ndarray, side: str = "left") -> np.ndarray:
        """Project reference-frame points (..., 3) in metres to pixels (..., 2) of ``side``.

        Uses the full 3x4 matrix. Points on or behind the camera plane give meaningless (but
        finite, unless exactly on the plane) pixels; use ``camera_depth`` to test for them.
        """
        return _project(self.P(side), points)

    def project_left(self, points: np.ndarray) -> np.ndarray:
        return _project(self.P_left, points)

    def project_right(self, points: np.ndarray) -> np.ndarray:
        return _project(self.P_right, points)

    def camera_depth(self, points: np.ndarray, side: str = "left") -> np.ndarray:
        """Depth (...,) of reference-frame points in the ``side`` camera: the homogeneous third
        coordinate ``P[2] . (X, 1)`` (metres when ``P[2, :3] = (0, 0, 1)`` as for rectified P)."""
        P = self.P(side)
        pts = np.asarray(points, dtype=np.float64)
        return pts @ P[2, :3] + P[2, 3]

    def backproject_left(self, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """The reference-frame point (..., 3) at reference depth ``z`` (metres) that projects to
        left pixel (u, v). Exact for any 3x4 ``P_left`` (solves the 2x2 linear system in X, Y)."""
        a, b = self._ray_affine(u, v)
        z = np.asarray(z, dtype=np.float64)
        return a + b * z[..., None]

    def _ray_affine(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per left pixel, (A, B) with the ray point at reference depth Z equal to A + B*Z."""
        P = self.P_left
        u, v = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
        # Rows of the two linear constraints  (P0 - u P2).X = 0  and  (P1 - v P2).X = 0 .
        r0 = P[0][None, :] - u.reshape(-1)[:, None] * P[2][None, :]
        r1 = P[1][None, :] - v.reshape(-1)[:, None] * P[2][None, :]
        det = r0[:, 0] * r1[:, 1] - r0[:, 1] * r1[:, 0]
        # X, Y as affine functions of Z: [r0x r0y; r1x r1y][X Y] = -(rz Z + rw)
        ax = (-r0[:, 3] * r1[:, 1] + r1[:, 3] * r0[:, 1]) / det
        bx = (-r0[:, 2] * r1[:, 1] + r1[:, 2] * r0[:, 1]) / det
        ay = (-r1[:, 3] * r0[:, 0] + r0[:, 3] * r1[:, 0]) / det
        by = (-r1[:, 2] * r0[:, 0] + r0[:, 2] * r1[:, 0]) / det
        shape = u.shape
        A = np.stack([ax, ay, np.zeros_like(ax)], axis=-1).reshape(*shape, 3)
        B = np.stack([bx, by, np.ones_like(bx)], axis=-1).reshape(*shape, 3)
        return A, B

    # ------------------------------------------------------------------ disparity <-> depth
    def disparity_from_depth(self, z: np.ndarray, u: np.ndarray | None = None,
                             v: np.ndarray | None = None) -> np.ndarray:
        """Disparity ``u_left - u_right`` (pixels) of the point at reference depth ``z`` (metres)
        seen at left pixel (u, v) (default: the principal point).

        Derivation: the point is ``X = A + B z`` on the left pixel's ray (``backproject_left``);
        its right column is ``(P_right[0] . X) / (P_right[2] . X)``. For KITTI, where P2 and P3
        share K and differ in their 4th column, this is ``fx*b / (z + t_z)`` up to the tiny
        difference of the two ``t_z`` (~1.6e-5 m); in general it depends on (u, v) as well.
        """
        z = np.asarray(z, dtype=np.float64)
        u = np.full(z.shape, self.cx) if u is None else np.broadcast_to(np.asarray(u, np.float64), z.shape)
        v = np.full(z.shape, self.cy) if v is None else np.broadcast_to(np.asarray(v, np.float64), z.shape)
        X = self.backproject_left(u, v, z)
        return u - self.project_right(X)[..., 0]

    def depth_from_disparity(self, d: np.ndarray, u: np.ndarray | None = None,
                             v: np.ndarray | None = None) -> np.ndarray:
        """Reference depth ``z`` (metres) of the point seen at left pixel (u, v) (default: the
        principal point) with disparity ``d = u_left - u_right`` (pixels). Exact inverse of
        ``disparity_from_depth``: with ``X = A + B z`` the condition
        ``P_right[0].X - (u - d) P_right[2].X = 0`` is linear in z. Non-positive disparity (or a
        point at/behind the cameras) gives ``inf``."""
        d = np.asarray(d, dtype=np.float64)
        u = np.full(d.shape, self.cx) if u is None else np.broadcast_to(np.asarray(u, np.float64), d.shape)
        v = np.full(d.shape, self.cy) if v is None else np.broadcast_to(np.asarray(v, np.float64), d.shape)
        A, B = self._ray_affine(u, v)
        Pr = self.P_right
        ur = u - d
        # (Pr0 - ur Pr2) . (A + B z, 1) = 0  ->  z = -(c0) / c1
        r = Pr[0][None, :] - ur.reshape(-1)[:, None] * Pr[2][None, :]
        A2 = A.reshape(-1, 3)
        B2 = B.reshape(-1, 3)
        c0 = np.einsum("ij,ij->i", r[:, :3], A2) + r[:, 3]
        c1 = np.einsum("ij,ij->i", r[:, :3], B2)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = -c0 / c1
        z = z.reshape(d.shape)
        bad = ~(d > 0) | ~np.isfinite(z) | (z <= 0)
        return np.where(bad, np.inf, z)

    # ------------------------------------------------------------------ image transforms
    def scaled(self, sx: float, sy: float, width: int | None = None, height: int | None = None) -> StereoCamera:
        """Camera of both images resized by (sx, sy). Pixel centres map as
        ``u' + 0.5 = sx * (u + 0.5)`` (the convention of cv2.resize and most resamplers).
        ``width``/``height`` default to ``round(width*sx)``/``round(height*sy)``."""
        S = np.array([[sx, 0.0, 0.5 * (sx - 1.0)], [0.0, sy, 0.5 * (sy - 1.0)], [0.0, 0.0, 1.0]])
        w = int(round(self.width * sx)) if width is None else int(width)
        h = int(round(self.height * sy)) if height is None else int(height)
        return StereoCamera(S @ self.P_left, S @ self.P_right, w, h)

    def translated(self, dx: float, dy: float, width: int, height: int) -> StereoCamera:
        """Camera of both images padded/cropped so that pixel (u, v) becomes (u+dx, v+dy), with
        new image size ``width`` x ``height``."""
        T = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])
        return StereoCamera(T @ self.P_left, T @ self.P_right, width, height)

    def flipped_swapped(self) -> StereoCamera:
        """Camera for the horizontal-flip + left/right-swap augmentation: the new left image is
        the mirrored right image (``u' = width - 1 - u``) and the new right the mirrored left.

        The new reference frame is the old one mirrored (x -> -x); in it a label becomes
        ``x' = -x``, ``rotation_y' = wrap(pi - rotation_y)``, ``alpha' = wrap(pi - alpha)``.
        The baseline and focal lengths are unchanged.
        """
        F = np.array([[-1.0, 0.0, self.width - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        M = np.diag([-1.0, 1.0, 1.0, 1.0])
        return StereoCamera(F @ self.P_right @ M, F @ self.P_left @ M, self.width, self.height)


def _project(P: np.ndarray, points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[-1] != 3:
        raise ValueError(f"points: last axis must be 3 (x, y, z), got shape {pts.shape}")
    h = pts @ P[:, :3].T + P[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        return h[..., :2] / h[..., 2:3]


# ---------------------------------------------------------------------- KITTI calib files
_CALIB_SHAPES = {"P0": (3, 4), "P1": (3, 4), "P2": (3, 4), "P3": (3, 4), "R0_rect": (3, 3),
                 "Tr_velo_to_cam": (3, 4), "Tr_imu_to_velo": (3, 4)}
# Spellings used by the KITTI tracking benchmark's calib files.
_CALIB_ALIASES = {"R_rect": "R0_rect", "Tr_velo_cam": "Tr_velo_to_cam", "Tr_imu_velo": "Tr_imu_to_velo"}


def parse_kitti_calib(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a KITTI calib file: lines ``KEY: v1 v2 ...`` (or ``KEY v1 ...`` as in the tracking
    benchmark). Known keys get their matrix shape (P0..P3 and Tr_* 3x4, R0_rect 3x3); other keys
    are kept as 1-D arrays. Raises ``CameraError`` naming ``file:line`` on a malformed line."""
    path = os.fspath(path)
    out: dict[str, np.ndarray] = {}
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise CameraError(f"{path}: cannot read calib file ({e.strerror})") from e
    for i, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        if ":" in line:
            key, _, rest = line.partition(":")
        else:
            key, _, rest = line.strip().partition(" ")
        key = key.strip()
        key = _CALIB_ALIASES.get(key, key)
        if not key or " " in key:
            raise CameraError(f"{path}:{i}: malformed calib line (expected 'KEY: numbers'): {line!r}")
        try:
            vals = np.array([float(t) for t in rest.split()], dtype=np.float64)
        except ValueError as e:
            raise CameraError(f"{path}:{i}: {key}: non-numeric value ({e})") from e
        if key in out:
            raise CameraError(f"{path}:{i}: {key}: duplicate key")
        if not np.all(np.isfinite(vals)):
            raise CameraError(f"{path}:{i}: {key}: NaN or inf value")
        shape = _CALIB_SHAPES.get(key)
        if shape is not None:
            if vals.size != shape[0] * shape[1]:
                raise CameraError(f"{path}:{i}: {key}: expected {shape[0] * shape[1]} values, got {vals.size}")
            vals = vals.reshape(shape)
        out[key] = vals
    if not out:
        raise CameraError(f"{path}: empty calib file")
    return out


def write_kitti_calib(path: str | os.PathLike, calib: dict[str, np.ndarray]) -> None:
    """Write ``calib`` in the KITTI object format (known keys first, in KITTI's order), atomically
    (temp file + ``os.replace``)."""
    path = os.fspath(path)
    order = [k for k in _CALIB_SHAPES if k in calib] + [k for k in calib if k not in _CALIB_SHAPES]
    lines = []
    for key in order:
        vals = np.asarray(calib[key], dtype=np.float64).reshape(-1)
        shape = _CALIB_SHAPES.get(key)
        if shape is not None and vals.size != shape[0] * shape[1]:
            raise CameraError(f"calib {key}: expected {shape[0] * shape[1]} values, got {vals.size}")
        if not np.all(np.isfinite(vals)):
            raise CameraError(f"calib {key}: NaN or inf value")
        lines.append(f"{key}: " + " ".join(f"{x:.12e}" for x in vals))
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".calib.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write("\n".join(lines) + "\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# A typical KITTI rectified pair (P2, P3 of the 2011_09_26 recordings): fx = 721.5377 px,
# baseline 0.5327 m, both P carrying translations. For tests, benchmarks and synthetic data.
def depth_sigma(z: np.ndarray, fb: float, disparity_sigma_px: float) -> np.ndarray:
    """Stereo depth standard deviation (m) at depth ``z`` (m) for a rig with ``fb`` = f * b
    (px m) and a disparity error of ``disparity_sigma_px`` pixels: ``z^2 * sigma_d / (f b)``."""
    return np.asarray(z, np.float64) ** 2 * disparity_sigma_px / fb


KITTI_P2 = np.array([[721.5377, 0.0, 609.5593, 44.85728],
                     [0.0, 721.5377, 172.854, 0.2163791],
                     [0.0, 0.0, 1.0, 0.002745884]])
KITTI_P3 = np.array([[721.5377, 0.0, 609.5593, -339.5242],
                     [0.0, 721.5377, 172.854, 2.199936],
                     [0.0, 0.0, 1.0, 0.002729905]])


def kitti_like_camera(width: int = 1242, height: int = 375) -> StereoCamera:
    """The typical KITTI rectified stereo camera (``KITTI_P2``/``KITTI_P3``) at ``width`` x ``height``."""
    return StereoCamera(KITTI_P2.copy(), KITTI_P3.copy(), width, height)
