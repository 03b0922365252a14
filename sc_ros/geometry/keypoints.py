"""Which bottom vertex plays which role: the perspective keypoint and the two boundary vertices.

Bottom vertices are numbered 0..3 as in ``sc_ros.geometry.box3d`` (0 front-left, 1 front-right,
2 rear-right, 3 rear-left in the object frame).

**Perspective keypoint** (paper, "Stereo 3D Box Estimation"): the bottom vertex nearest the
camera, found by logic from the orientation instead of a classifier. Derivation: rotate the
scene about the camera's y axis so that the object's centre lies on the optical axis at
distance r; its yaw in that frame is the observation angle ``alpha``. The squared distance of
vertex k (object-frame offset (ox, oz), all with the same |o| and height) from the camera is
``const + 2 r (-sin(alpha) ox + cos(alpha) oz)``, so the nearest vertex minimises
``-sin(alpha) ox + cos(alpha) oz``: ``ox = +l/2`` iff ``sin(alpha) > 0`` and ``oz = -w/2``
iff ``cos(alpha) > 0``. The answer depends only on the quadrant of ``alpha`` (not on l, w,
or the distance); "the camera" is the reference-frame origin, the point ``alpha`` is
measured from. On quadrant boundaries two vertices are equally near; the rule then picks
one of them deterministically.

**Why straight-line distance, not depth** (the paper says "the bottom vertex closest to the
camera"; both readings occur). The 7th constraint adds information only when its vertex
projects *between* the box's extreme columns: a boundary vertex's column repeats the u_l or
u_r row. Whenever two faces are visible, the camera lies in a corner region of the box's
footprint, and the nearest point of the footprint in straight-line distance is exactly the
corner the two visible faces share, which projects inside the box. The smallest-depth (z)
vertex ignores the viewing ray's direction: for an object off the optical axis it is often a
boundary vertex. Measured on 20,000 random boxes (``kitti_like_camera``, z 5-80 m): the rules
differ for 14.5 % of boxes; the nearest vertex is a boundary vertex for 2.8 % of them, the
smallest-depth vertex for 16.0 %; with 1 px noise and the yaw solved, the nearest vertex
gives the lower errors (median yaw 0.035 vs 0.037 rad, 90th percentile 0.150 vs 0.164). One
definition serves the training targets of a ``keypoints="one"`` model
(``model.targets.perspective_vertex_index``), the pick among four predicted vertices, the
solver and the alignment's visible faces.

When only one face of the box is visible (the object seen almost exactly side-on or
head-on, ``|sin|`` or ``|cos|`` of ``alpha`` below about ``l/(2r)``), the nearest vertex is
one of the boundary vertices rather than one projecting inside the 2D box; its column is
still a valid constraint, so the solver uses it as is.

**Boundary vertices**: the bottom vertices projecting to the leftmost and rightmost image
columns of the left image; they bound the region that dense alignment samples. They depend
on the position as well as the angle (perspective), so they are found by projecting the
bottom vertices with the full ``P_left``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sc_ros.geometry.box3d import bottom_vertices, ry_to_alpha
from sc_ros.geometry.camera import StereoCamera

# Nearest vertex by (sin(alpha) > 0, cos(alpha) > 0): (+l/2, -w/2) = 1, (+l/2, +w/2) = 0,
# (-l/2, -w/2) = 2, (-l/2, +w/2) = 3.
_NEAREST = np.array([[3, 2], [0, 1]], dtype=np.int64)  # [front?][right side?]


def perspective_keypoint_index(alpha: np.ndarray) -> np.ndarray:
    """Index (N,) in 0..3 of the bottom vertex nearest the camera for observation angles
    ``alpha`` (N,) in radians (module docstring)."""
    a = np.asarray(alpha, dtype=np.float64)
    return _NEAREST[(np.sin(a) > 0).astype(np.int64), (np.cos(a) > 0).astype(np.int64)]


def perspective_keypoint_index_from_ry(rotation_y: np.ndarray, location: np.ndarray) -> np.ndarray:
    """``perspective_keypoint_index`` from yaw (N,) and bottom-centre location (N, 3)."""
    loc = np.asarray(location, dtype=np.float64).reshape(-1, 3)
    return perspective_keypoint_index(ry_to_alpha(rotation_y, loc[:, 0], loc[:, 2]))


def boundary_vertex_indices(camera: StereoCamera, dims: np.ndarray, location: np.ndarray,
                            rotation_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (N,), (N,) of the bottom vertices projecting to the leftmost and rightmost
    columns of the left image (boxes must be in front of the camera)."""
    uv = camera.project_left(bottom_vertices(dims, location, rotation_y))
    return np.argmin(uv[..., 0], axis=1), np.argmax(uv[..., 0], axis=1)


@dataclass(frozen=True)
class KeypointRoles:
    """Vertex indices (N,) for each role and the projected bottom vertices (N, 4, 2) in pixels."""

    perspective: np.ndarray
    left: np.ndarray
    right: np.ndarray
    vertices_uv: np.ndarray


def keypoint_roles(camera: StereoCamera, dims: np.ndarray, location: np.ndarray,
                   rotation_y: np.ndarray) -> KeypointRoles:
    """All three roles for boxes with ``dims`` (N, 3), ``location`` (N, 3), ``rotation_y`` (N,)."""
    loc = np.asarray(location, dtype=np.float64).reshape(-1, 3)
    uv = camera.project_left(bottom_vertices(dims, loc, rotation_y))
    return KeypointRoles(perspective=perspective_keypoint_index_from_ry(rotation_y, loc),
                         left=np.argmin(uv[..., 0], axis=1), right=np.argmax(uv[..., 0], axis=1),
                         vertices_uv=uv)
