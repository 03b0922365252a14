"""box3d: corner ordering, projection, 2D boxes (clipped, unclipped, near-plane cut), truncation, angles."""

import numpy as np
import pytest

from sc_ros.geometry.box3d import (
    alpha_to_ry,
    bottom_vertices,
    box2d_from_box3d,
    box2d_from_corners,
    corners,
    project_boxes,
    ry_to_alpha,
    truncation,
    wrap_angle,
)
from sc_ros.geometry.camera import kitti_like_camera

DIMS = np.array([[1.5, 1.6, 3.9]])  # h, w, l


def _surface_samples(dims, loc, ry, n=25):
    """Dense points on the box surface (and inside), reference frame, (N, M, 3)."""
    g = np.linspace(-0.5, 0.5, n)
    a, b, c = np.meshgrid(g, g, g, indexing="ij")
    o = np.stack([a.ravel(), b.ravel() - 0.5, c.ravel()], axis=-1)  # unit box, bottom at y=0
    out = []
    for d, p, t in zip(dims, loc, ry):
        h, w, l = d
        oo = o * [l, h, w]
        R = np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])
        out.append(oo @ R.T + p)
    return np.array(out)


def test_corner_ordering_at_zero_yaw():
    c = corners(DIMS, np.array([[1.0, 2.0, 10.0]]), np.array([0.0]))[0]
    h, w, l = DIMS[0]
    expect = np.array([[l / 2, 0, w / 2], [l / 2, 0, -w / 2], [-l / 2, 0, -w / 2], [-l / 2, 0, w / 2]])
    np.testing.assert_allclose(c[:4], expect + [1.0, 2.0, 10.0])
    np.testing.assert_allclose(c[4:], expect + [1.0, 2.0 - h, 10.0])
    np.testing.assert_array_equal(bottom_vertices(DIMS, [[1.0, 2.0, 10.0]], [0.0])[0], c[:4])


def test_rotation_convention_heading():
    # rotation_y = pi/2: heading along -z (towards the camera); front corners have the smaller z.
    c = corners(DIMS, np.zeros((1, 3)), np.array([np.pi / 2]))[0]
    front = c[[0, 1, 4, 5]]
    rear = c[[2, 3, 6, 7]]
    assert np.all(front[:, 2] < rear[:, 2])
    np.testing.assert_allclose(front[:, 2], -DIMS[0, 2] / 2, atol=1e-12)
    # Facing the camera, the object's left (+z of the object frame) is the camera's +x.
    np.testing.assert_allclose(c[0, 0], DIMS[0, 1] / 2, atol=1e-12)


def test_corners_vectorised_and_rigid():
    rng = np.random.default_rng(0)
    n = 100
    dims = rng.uniform(0.5, 5, (n, 3))
    loc = rng.uniform(-20, 20, (n, 3))
    ry = rng.uniform(-np.pi, np.pi, n)
    c = corners(dims, loc, ry)
    assert c.shape == (n, 8, 3) and c.dtype == np.float64
    np.testing.assert_allclose(c[:, :4].mean(axis=1), loc, atol=1e-12)  # bottom centre
    np.testing.assert_allclose(np.linalg.norm(c[:, 0] - c[:, 1], axis=1), dims[:, 1])  # width
    np.testing.assert_allclose(np.linalg.norm(c[:, 1] - c[:, 2], axis=1), dims[:, 2])  # length
    np.testing.assert_allclose(c[:, 0, 1] - c[:, 4, 1], dims[:, 0])  # height, up = -y
    for i in range(n):
        assert c[i].shape == corners(dims[i], loc[i], ry[i])[0].shape
        np.testing.assert_array_equal(corners(dims[i:i + 1], loc[i:i + 1], ry[i:i + 1])[0], c[i])


def test_box2d_matches_dense_projection():
    cam = kitti_like_camera()
    rng = np.random.default_rng(1)
    n = 20
    dims = np.tile(DIMS, (n, 1))
    loc = np.stack([rng.uniform(-8, 8, n), rng.uniform(1.2, 1.8, n), rng.uniform(6, 50, n)], axis=-1)
    ry = rng.uniform(-np.pi, np.pi, n)
    c = corners(dims, loc, ry)
    uv = project_boxes(cam, c, "left")
    assert uv.shape == (n, 8, 2)
    box_u = box2d_from_corners(uv, cam.width, cam.height, clip=False)
    dense = cam.project_left(_surface_samples(dims, loc, ry))
    np.testing.assert_allclose(box_u[:, :2], dense.min(axis=1), atol=1e-6)
    np.testing.assert_allclose(box_u[:, 2:], dense.max(axis=1), atol=1e-6)
    box_c = box2d_from_corners(uv, cam.width, cam.height, clip=True)
    assert np.all(box_c[:, [0, 2]] >= 0) and np.all(box_c[:, [0, 2]] <= cam.width - 1)
    assert np.all(box_c[:, [1, 3]] >= 0) and np.all(box_c[:, [1, 3]] <= cam.height - 1)
    b3, valid = box2d_from_box3d(cam, c, "left", clip=False)
    assert valid.all()
    np.testing.assert_allclose(b3, box_u, atol=1e-9)
    # The right image box is shifted left by the disparity.
    br, _ = box2d_from_box3d(cam, c, "right", clip=False)
    assert np.all(br[:, 0] < box_u[:, 0])


def test_near_plane_cut_for_boxes_behind_camera():
    cam = kitti_like_camera()
    # A box straddling the camera plane, and one wholly behind it.
    dims = np.array([[1.5, 1.6, 6.0], [1.5, 1.6, 3.9]])
    loc = np.array([[2.5, 1.6, 1.0], [0.0, 1.6, -10.0]])
    ry = np.array([np.pi / 2, 0.0])
    c = corners(dims, loc, ry)
    box, valid = box2d_from_box3d(cam, c, "left", clip=False, z_near=0.5)
    assert valid.tolist() == [True, False]
    np.testing.assert_array_equal(box[1], 0.0)
    pts = _surface_samples(dims[:1], loc[:1], ry[:1], n=41)[0]
    pts = pts[cam.camera_depth(pts) >= 0.5]
    # Add the exact cross-section of the (axis-aligned) box with the near plane.
    g = np.linspace(0, 1, 41)
    gx, gy = np.meshgrid(2.5 - 0.8 + 1.6 * g, 1.6 - 1.5 * g)
    zc = 0.5 - cam.P_left[2, 3]
    pts = np.concatenate([pts, np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, zc)], axis=-1)])
    uv = cam.project_left(pts)
    # Dense samples of the visible part lie inside the cut box and nearly reach its edges.
    assert np.all(uv.min(axis=0) >= box[0, :2] - 1e-6) and np.all(uv.max(axis=0) <= box[0, 2:] + 1e-6)
    np.testing.assert_allclose(uv.min(axis=0), box[0, :2], rtol=1e-9)
    np.testing.assert_allclose(uv.max(axis=0), box[0, 2:], rtol=1e-9)
    # Naive projection of all 8 corners would be wrong here (corners behind mirror through).
    naive = box2d_from_corners(cam.project_left(c[:1]), cam.width, cam.height, clip=False)[0]
    assert not np.allclose(naive, box[0], rtol=0.03)
    boxc, validc = box2d_from_box3d(cam, c, "left", clip=True, z_near=0.5)
    assert validc.tolist() == [True, False] and boxc[0, 2] == cam.width - 1


def test_box_outside_image_invalid_when_clipped():
    cam = kitti_like_camera()
    c = corners(DIMS, np.array([[60.0, 1.6, 10.0]]), np.array([0.0]))
    _, valid = box2d_from_box3d(cam, c, "left", clip=True)
    assert not valid[0]


def test_truncation():
    w, h = 101, 51  # image extent [0, 100] x [0, 50]
    boxes = np.array([[10, 10, 20, 20], [-10, 10, 10, 20], [90, 40, 110, 60], [200, 0, 210, 10],
                      [5, 5, 5, 5], [-5, 5, -5, 5]], dtype=float)
    np.testing.assert_allclose(truncation(boxes, w, h), [0.0, 0.5, 0.75, 1.0, 0.0, 1.0])


def test_alpha_rotation_round_trip_and_wrap():
    rng = np.random.default_rng(2)
    ry = rng.uniform(-np.pi, np.pi, 1000)
    x, z = rng.uniform(-30, 30, 1000), rng.uniform(0.5, 80, 1000)
    a = ry_to_alpha(ry, x, z)
    assert np.all(a >= -np.pi) and np.all(a < np.pi)
    np.testing.assert_allclose(wrap_angle(alpha_to_ry(a, x, z) - ry), 0.0, atol=1e-12)
    # An object straight ahead: alpha == rotation_y; at 45 degrees right, alpha = ry - pi/4.
    assert ry_to_alpha(0.3, 0.0, 10.0) == pytest.approx(0.3)
    assert ry_to_alpha(np.pi / 4, 5.0, 5.0) == pytest.approx(0.0)
    assert alpha_to_ry(3.0, 5.0, 5.0) == pytest.approx(3.0 + np.pi / 4 - 2 * np.pi)
    assert wrap_angle(np.pi) == pytest.approx(-np.pi)
