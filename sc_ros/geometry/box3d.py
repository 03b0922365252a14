"""3D boxes in the KITTI convention: corners, bottom vertices, projection, 2D boxes, angles.

Frames and units: the reference frame is the left rectified camera frame (for KITTI the
rectified camera-0 frame): x right, y down, z forward, metres. A box is given by

- ``dims`` (N, 3) = (h, w, l) in metres (KITTI order),
- ``location`` (N, 3) = (x, y, z) of the **bottom centre** (KITTI),
- ``rotation_y`` (N,) = yaw about the camera y axis in radians (KITTI).

The object frame has its origin at the bottom centre, x along the heading (length l),
y down (height h, the box spans y in [-h, 0]), z to the object's left (width w). A point
``o`` of the object frame maps to the reference frame as ``location + R_y(rotation_y) o``
with ``R_y(t) = [[cos t, 0, sin t], [0, 1, 0], [-sin t, 0, cos t]]``; at ``rotation_y = 0``
the object heads along the camera +x axis (to the right in the image).

Corner ordering (KITTI devkit), in the object frame (x, y, z):

    0 (+l/2, 0, +w/2)   1 (+l/2, 0, -w/2)   2 (-l/2, 0, -w/2)   3 (-l/2, 0, +w/2)   bottom
    4 (+l/2, -h, +w/2)  5 (+l/2, -h, -w/2)  6 (-l/2, -h, -w/2)  7 (-l/2, -h, +w/2)  top

Corner ``k + 4`` is straight above corner ``k``. The 4 **bottom vertices** numbered 0..3
(the paper's aerial-view numbering, whose figure is missing from the source) are corners
0..3. Aerial view of the object frame (looking down the -y axis, i.e. from above):

            object +z (object's left)
                  ^
       3 +--------|--------+ 0
         |        |        |
         |        o------> | ---> object +x (heading, front)
         |                 |
       2 +-----------------+ 1

    0 = front-left, 1 = front-right, 2 = rear-right, 3 = rear-left.

All functions are vectorised over N boxes and work in float64.
"""

from __future__ import annotations

import numpy as np

from sc_ros.geometry.camera import StereoCamera

# Object-frame corner signs: x = sx * l/2, y = sy * h (sy in {0, -1}), z = sz * w/2.
_SX = np.array([1, 1, -1, -1, 1, 1, -1, -1], dtype=np.float64)
_SY = np.array([0, 0, 0, 0, -1, -1, -1, -1], dtype=np.float64)
_SZ = np.array([1, -1, -1, 1, 1, -1, -1, 1], dtype=np.float64)

# The 12 edges of the box as corner index pairs (bottom ring, top ring, verticals).
EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                  [0, 4], [1, 5], [2, 6], [3, 7]], dtype=np.int64)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles (radians) to [-pi, pi)."""
    a = np.asarray(a, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def corner_offsets(dims: np.ndarray) -> np.ndarray:
    """Object-frame corners (N, 8, 3) of boxes with ``dims`` (N, 3) = (h, w, l), in KITTI order."""
    dims = np.asarray(dims, dtype=np.float64).reshape(-1, 3)
    h, w, l = dims[:, 0:1], dims[:, 1:2], dims[:, 2:3]
    return np.stack([_SX * (l / 2.0), _SY * h, _SZ * (w / 2.0)], axis=-1)


def corners(dims: np.ndarray, location: np.ndarray, rotation_y: np.ndarray) -> np.ndarray:
    """The 8 corners (N, 8, 3) in metres, reference frame, KITTI ordering (module docstring)."""
    off = corner_offsets(dims)
    loc = np.asarray(location, dtype=np.float64).reshape(-1, 3)
    ry = np.asarray(rotation_y, dtype=np.float64).reshape(-1)
    c, s = np.cos(ry)[:, None], np.sin(ry)[:, None]
    x = off[..., 0] * c + off[..., 2] * s
    z = -off[..., 0] * s + off[..., 2] * c
    return np.stack([x, off[..., 1], z], axis=-1) + loc[:, None, :]


def bottom_vertices(dims: np.ndarray, location: np.ndarray, rotation_y: np.ndarray) -> np.ndarray:
    """The 4 bottom vertices (N, 4, 3), numbered 0..3 as in the module docstring's aerial view."""
    return corners(dims, location, rotation_y)[:, :4]


def project_boxes(camera: StereoCamera, corners3d: np.ndarray, side: str = "left") -> np.ndarray:
    """Project corners (N, K, 3) to pixels (N, K, 2) of the ``side`` image (full P matrix)."""
    return camera.project(corners3d, side)


def box2d_from_corners(uv: np.ndarray, width: int, height: int, clip: bool = True) -> np.ndarray:
    """The 2D box (N, 4) = (x1, y1, x2, y2) in pixels enclosing projected points ``uv`` (N, K, 2).

    Assumes every point lies in front of the camera (use ``box2d_from_box3d`` when some may
    not). With ``clip`` the box is clipped to the image extent of pixel centres,
    [0, width-1] x [0, height-1] (KITTI's label convention); a box wholly outside the image
    collapses onto the border.
    """
    uv = np.asarray(uv, dtype=np.float64)
    box = np.concatenate([uv.min(axis=-2), uv.max(axis=-2)], axis=-1)
    return clip_boxes(box, width, height) if clip else box


def clip_boxes(box: np.ndarray, width: int, height: int) -> np.ndarray:
    """Clip boxes (..., 4) to [0, width-1] x [0, height-1]."""
    box = np.asarray(box, dtype=np.float64)
    lo = np.array([0.0, 0.0, 0.0, 0.0])
    hi = np.array([width - 1.0, height - 1.0, width - 1.0, height - 1.0])
    return np.clip(box, lo, hi)


def box2d_from_box3d(camera: StereoCamera, corners3d: np.ndarray, side: str = "left", clip: bool = True,
                     z_near: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """The 2D box (N, 4) of 3D boxes with corners (N, 8, 3) seen by the ``side`` camera, and a
    validity mask (N,).

    Points behind the camera: the box is first cut by the near plane (camera depth ``z_near``
    metres): the image of the visible part of the box is the image of its corners in front of
    the plane plus the points where its 12 edges cross the plane. A box wholly behind the
    plane is invalid (its returned box is zeros). With ``clip`` a box projecting wholly outside
    the image is also invalid.
    """
    c3 = np.asarray(corners3d, dtype=np.float64).reshape(-1, 8, 3)
    P = camera.P(side)
    depth = c3 @ P[2, :3] + P[2, 3]                                     # (N, 8)
    d0, d1 = depth[:, EDGES[:, 0]], depth[:, EDGES[:, 1]]               # (N, 12)
    p0, p1 = c3[:, EDGES[:, 0]], c3[:, EDGES[:, 1]]
    crosses = (d0 - z_near) * (d1 - z_near) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, (z_near - d0) / (d1 - d0), 0.0)
    cut = p0 + t[..., None] * (p1 - p0)
    pts = np.concatenate([c3, cut], axis=1)                             # (N, 20, 3)
    keep = np.concatenate([depth >= z_near, crosses], axis=1)           # (N, 20)
    uv = camera.project(np.where(keep[..., None], pts, c3[:, :1]), side)
    uv = np.where(keep[..., None], uv, np.nan)
    valid = keep.any(axis=1)
    with np.errstate(invalid="ignore"):
        box = np.concatenate([np.nanmin(np.where(valid[:, None, None], uv, 0.0), axis=1),
                              np.nanmax(np.where(valid[:, None, None], uv, 0.0), axis=1)], axis=1)
    box = np.where(valid[:, None], box, 0.0)
    if clip:
        inside = (box[:, 2] >= 0) & (box[:, 0] <= camera.width - 1) & (box[:, 3] >= 0) & \
                 (box[:, 1] <= camera.height - 1)
        valid = valid & inside
        box = np.where(valid[:, None], clip_boxes(box, camera.width, camera.height), 0.0)
    return box, valid


def box_area(box: np.ndarray) -> np.ndarray:
    """Area (...,) of boxes (..., 4) in square pixels (0 for inverted boxes)."""
    box = np.asarray(box, dtype=np.float64)
    return np.maximum(box[..., 2] - box[..., 0], 0.0) * np.maximum(box[..., 3] - box[..., 1], 0.0)


def truncation(box_unclipped: np.ndarray, width: int, height: int) -> np.ndarray:
    """Fraction (N,) in [0, 1] of the unclipped 2D box's area lying outside the image
    [0, width-1] x [0, height-1]. A zero-area box counts 0 if inside the image, else 1."""
    box = np.asarray(box_unclipped, dtype=np.float64).reshape(-1, 4)
    area = box_area(box)
    inside = box_area(clip_boxes(box, width, height))
    safe = np.where(area > 0, area, 1.0)
    frac = np.clip(1.0 - inside / safe, 0.0, 1.0)
    point_in = (box[:, 0] >= 0) & (box[:, 2] <= width - 1) & (box[:, 1] >= 0) & (box[:, 3] <= height - 1)
    return np.where(area > 0, frac, np.where(point_in, 0.0, 1.0))


def ry_to_alpha(rotation_y: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Observation angle ``alpha = rotation_y - arctan2(x, z)`` wrapped to [-pi, pi) (radians);
    (x, z) is the object's location in the reference frame (metres)."""
    return wrap_angle(np.asarray(rotation_y, np.float64) - np.arctan2(x, z))


def alpha_to_ry(alpha: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``rotation_y = alpha + arctan2(x, z)`` wrapped to [-pi, pi) (radians)."""
    return wrap_angle(np.asarray(alpha, np.float64) + np.arctan2(x, z))
