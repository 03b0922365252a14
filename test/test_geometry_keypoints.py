"""Perspective keypoint and boundary vertices: logic vs brute force at every viewing angle (1 degree)."""

import numpy as np

from sc_ros.geometry.box3d import EDGES, alpha_to_ry, bottom_vertices
from sc_ros.geometry.camera import kitti_like_camera
from sc_ros.geometry.keypoints import (
    boundary_vertex_indices,
    keypoint_roles,
    perspective_keypoint_index,
    perspective_keypoint_index_from_ry,
)

SIZES = {"Car": (1.53, 1.63, 3.88), "Pedestrian": (1.76, 0.66, 0.84), "Cyclist": (1.74, 0.6, 1.76)}
POSITIONS = [(0.0, 8.0), (-6.0, 10.0), (8.0, 25.0), (-15.0, 40.0), (3.0, 60.0), (4.0, 5.0)]


def _scene(size):
    alpha = np.deg2rad(np.arange(-180, 180, 1.0))
    x, z = (np.repeat(np.array(p)[None], alpha.size, 0).ravel() for p in zip(*POSITIONS))
    alpha = np.tile(alpha, len(POSITIONS))
    loc = np.stack([x, np.full_like(x, 1.65), z], axis=-1)
    ry = alpha_to_ry(alpha, x, z)
    dims = np.tile(np.array(size), (alpha.size, 1))
    return alpha, loc, ry, dims


def test_perspective_keypoint_is_nearest_vertex_3d():
    for size in SIZES.values():
        alpha, loc, ry, dims = _scene(size)
        k = perspective_keypoint_index(alpha)
        np.testing.assert_array_equal(k, perspective_keypoint_index_from_ry(ry, loc))
        d = np.linalg.norm(bottom_vertices(dims, loc, ry), axis=-1)  # from the reference origin
        chosen = d[np.arange(len(k)), k]
        assert np.all(chosen <= d.min(axis=1) + 1e-9)
        # Away from the quadrant boundaries the nearest vertex is unique and the rule finds it.
        off_tie = np.abs(np.sin(2 * alpha)) > 1e-6
        np.testing.assert_array_equal(k[off_tie], np.argmin(d, axis=1)[off_tie])


def test_perspective_keypoint_against_projected_boxes():
    cam = kitti_like_camera()
    n_middle = n_single_face = 0
    for size in SIZES.values():
        alpha, loc, ry, dims = _scene(size)
        roles = keypoint_roles(cam, dims, loc, ry)
        uv = cam.project_left(bottom_vertices(dims, loc, ry))
        # Brute force on the projected bottom rectangle: densely sample its 4 edges; the extreme
        # columns are reached at vertices (projection of a convex polygon in front of the camera).
        t = np.linspace(0.0, 1.0, 201)
        bv = bottom_vertices(dims, loc, ry)
        e = EDGES[:4]
        pts = bv[:, e[:, 0], None] + t[None, None, :, None] * (bv[:, e[:, 1], None] - bv[:, e[:, 0], None])
        puv = cam.project_left(pts.reshape(len(ry), -1, 3))
        for i in range(len(ry)):
            lo, hi = puv[i, np.argmin(puv[i, :, 0])], puv[i, np.argmax(puv[i, :, 0])]
            assert np.allclose(uv[i, roles.left[i]], lo) and np.allclose(uv[i, roles.right[i]], hi)
            left, right = roles.left[i], roles.right[i]
            middle = [m for m in range(4) if m not in (left, right)]
            # A middle vertex below the segment left-right (image v grows downwards) is on the near
            # side of the bottom rectangle: it is the visible keypoint projecting inside the box.
            (ul, vl), (ur, vr) = uv[i, left], uv[i, right]
            below = [m for m in middle if uv[i, m, 1] > vl + (vr - vl) * (uv[i, m, 0] - ul) / (ur - ul) + 1e-9]
            assert len(below) <= 1
            k = roles.perspective[i]
            tie = abs(np.sin(2 * alpha[i])) < 1e-6
            if below:
                n_middle += 1
                if not tie:
                    assert k == below[0], (i, np.rad2deg(alpha[i]), k, below)
            else:
                # Only one face visible: the nearest vertex is a boundary vertex.
                n_single_face += 1
                assert k in (left, right)
    # Both cases were exercised, the usual one mostly.
    assert n_middle > 10 * n_single_face > 0


def test_boundary_vertices_match_extreme_columns():
    cam = kitti_like_camera()
    alpha, loc, ry, dims = _scene(SIZES["Car"])
    left, right = boundary_vertex_indices(cam, dims, loc, ry)
    uv = cam.project_left(bottom_vertices(dims, loc, ry))
    rows = np.arange(len(ry))
    assert np.all(uv[rows, left, 0] <= uv[..., 0].min(axis=1) + 1e-12)
    assert np.all(uv[rows, right, 0] >= uv[..., 0].max(axis=1) - 1e-12)
    assert np.all(left != right)
