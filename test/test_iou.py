"""Overlap measures of sc_ros.geometry.iou against hand values and Monte Carlo estimates."""

import numpy as np
import pytest

from sc_ros.geometry import box3d
from sc_ros.geometry.iou import (
    bev_corners,
    footprint_intersection_area,
    iou_2d,
    iou_2d_pairs,
    iou_3d,
    iou_3d_pairs,
    iou_bev,
    iou_bev_pairs,
)


def box(x=0.0, y=0.0, z=0.0, h=1.0, w=2.0, l=2.0, ry=0.0):
    return np.array([[x, y, z, h, w, l, ry]], dtype=np.float64)


def test_2d_hand_values_and_criteria():
    a = np.array([[0.0, 0.0, 10.0, 10.0]])
    b = np.array([[5.0, 0.0, 15.0, 10.0], [10.0, 0.0, 20.0, 10.0], [2.0, 2.0, 4.0, 4.0]])
    np.testing.assert_allclose(iou_2d(a, b), [[50 / 150, 0.0, 4 / 100]])
    np.testing.assert_allclose(iou_2d(a, b, criterion=0), [[0.5, 0.0, 0.04]])   # over a's area
    np.testing.assert_allclose(iou_2d(a, b, criterion=1), [[0.5, 0.0, 1.0]])    # over b's area
    np.testing.assert_allclose(iou_2d_pairs(np.repeat(a, 3, 0), b), iou_2d(a, b)[0])
    assert iou_2d(a, a)[0, 0] == 1.0
    # Inverted (empty) boxes and touching boxes overlap 0, as in the devkit.
    assert iou_2d(a, np.array([[10.0, 10.0, 5.0, 5.0]]))[0, 0] == 0.0
    assert iou_2d(a, np.array([[10.0, 0.0, 12.0, 10.0]]))[0, 0] == 0.0
    with pytest.raises(ValueError, match="criterion"):
        iou_2d(a, b, criterion=2)


def test_identical_boxes_overlap_one():
    rng = np.random.default_rng(1)
    for _ in range(20):
        b = box(*rng.uniform(-30, 30, 3), *rng.uniform(0.5, 4, 3), rng.uniform(-np.pi, np.pi))
        assert iou_bev(b, b)[0, 0] == pytest.approx(1.0, abs=1e-12)
        assert iou_3d(b, b)[0, 0] == pytest.approx(1.0, abs=1e-12)


def test_rotated_squares():
    sq = box(x=3.0, z=20.0)
    for ang, expect in [(np.pi / 2, 1.0), (np.pi, 1.0), (-np.pi / 2, 1.0)]:
        r = sq.copy()
        r[0, 6] = ang
        assert iou_bev(sq, r)[0, 0] == pytest.approx(expect, abs=1e-12)
        assert iou_3d(sq, r)[0, 0] == pytest.approx(expect, abs=1e-12)
    # 45 degrees: a regular octagon of area 8 (sqrt 2 - 1) for 2 x 2 squares.
    r = sq.copy()
    r[0, 6] = np.pi / 4
    inter = 8 * (np.sqrt(2) - 1)
    assert iou_bev(sq, r)[0, 0] == pytest.approx(inter / (8 - inter), abs=1e-12)
    # A 2 x 4 box and the same box turned 90 degrees about the same centre: a 2 x 2 overlap.
    a = box(w=2.0, l=4.0)
    b = box(w=2.0, l=4.0, ry=np.pi / 2)
    assert iou_bev(a, b)[0, 0] == pytest.approx(4 / 12, abs=1e-12)


def test_disjoint_touching_and_height():
    a = box()
    assert iou_bev(a, box(x=5.0))[0, 0] == 0.0
    assert iou_bev(a, box(x=2.0))[0, 0] == pytest.approx(0.0, abs=1e-12)        # touching edges
    assert iou_3d(a, box(y=-1.0))[0, 0] == 0.0     # stacked: a spans y in [-1, 0], b in [-2, -1]
    # Same footprint, half the height range shared (y down, bottom-centre convention).
    b = box(y=-0.5)
    assert iou_bev(a, b)[0, 0] == pytest.approx(1.0)
    assert iou_3d(a, b)[0, 0] == pytest.approx(2.0 / 6.0)
    # Shifted by half the length: footprint IoU 1/3, and criteria over a / b volume.
    c = box(x=1.0, h=2.0)
    assert iou_3d(a, c)[0, 0] == pytest.approx(2.0 / (4 + 8 - 2))
    assert iou_3d(a, c, criterion=0)[0, 0] == pytest.approx(0.5)
    assert iou_3d(a, c, criterion=1)[0, 0] == pytest.approx(0.25)
    assert iou_bev(a, c, criterion=0)[0, 0] == pytest.approx(0.5)


def test_degenerate_boxes_overlap_zero():
    z = box(w=0.0, l=0.0)
    assert iou_bev(z, z)[0, 0] == 0.0
    assert iou_3d(box(h=0.0), box(h=0.0))[0, 0] == 0.0
    assert iou_bev(np.zeros((0, 7)), box()).shape == (0, 1)
    assert iou_3d(box(), np.zeros((0, 7))).shape == (1, 0)


def test_footprint_matches_box3d_corners():
    """The footprint uses the same rotation as geometry.box3d (KITTI's R_y)."""
    rng = np.random.default_rng(2)
    b = np.c_[rng.uniform(-10, 10, (5, 3)), rng.uniform(1, 3, (5, 3)), rng.uniform(-3, 3, 5)]
    c = box3d.corners(b[:, 3:6], b[:, 0:3], b[:, 6])[:, :4][:, :, [0, 2]]
    np.testing.assert_allclose(bev_corners(b), c, atol=1e-12)


def _inside(points, b):
    # (S,) mask: x-z points inside the footprint of one box (7,).
    c, s = np.cos(b[6]), np.sin(b[6])
    dx, dz = points[:, 0] - b[0], points[:, 1] - b[2]
    u = c * dx - s * dz
    v = s * dx + c * dz
    return (np.abs(u) <= b[5] / 2) & (np.abs(v) <= b[4] / 2)


def test_random_pairs_agree_with_monte_carlo():
    rng = np.random.default_rng(3)
    n_pairs, n_samples = 60, 200_000
    a = np.c_[rng.uniform(-1, 1, n_pairs), rng.uniform(1, 2, n_pairs), rng.uniform(9, 11, n_pairs),
              rng.uniform(1, 2, n_pairs), rng.uniform(1, 3, n_pairs), rng.uniform(1, 5, n_pairs),
              rng.uniform(-np.pi, np.pi, n_pairs)]
    b = a.copy()
    b[:, [0, 1, 2]] += rng.uniform(-1.5, 1.5, (n_pairs, 3)) * [1, 0.5, 1]
    b[:, 3:6] *= rng.uniform(0.6, 1.4, (n_pairs, 3))
    b[:, 6] = rng.uniform(-np.pi, np.pi, n_pairs)
    bev = iou_bev_pairs(a, b)
    d3 = iou_3d_pairs(a, b)
    np.testing.assert_allclose(np.diag(iou_bev(a, b)), bev)
    assert (bev > 0.05).sum() > 30          # the sample really exercises partial overlaps
    for i in range(n_pairs):
        corners = np.concatenate([bev_corners(a[i]), bev_corners(b[i])], axis=1)[0]
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        pts = rng.uniform(lo, hi, (n_samples, 2))
        ina, inb = _inside(pts, a[i]), _inside(pts, b[i])
        cell = np.prod(hi - lo) / n_samples
        inter = np.sum(ina & inb) * cell
        est = inter / (a[i, 4] * a[i, 5] + b[i, 4] * b[i, 5] - inter)
        assert abs(est - bev[i]) < 0.01, (i, est, bev[i])
        dy = max(0.0, min(a[i, 1], b[i, 1]) - max(a[i, 1] - a[i, 3], b[i, 1] - b[i, 3]))
        vi = inter * dy
        est3 = vi / (np.prod(a[i, 3:6]) + np.prod(b[i, 3:6]) - vi)
        assert abs(est3 - d3[i]) < 0.01, (i, est3, d3[i])


def test_rotation_sign_matters():
    """A rotation must not be ignored or mirrored: two long thin boxes crossing at an angle."""
    a = box(w=0.5, l=6.0, ry=0.4)
    b = box(x=1.0, z=-0.4, w=0.5, l=6.0, ry=0.4)
    mirrored = box(x=1.0, z=-0.4, w=0.5, l=6.0, ry=-0.4)
    assert iou_bev(a, b)[0, 0] > 0.5
    assert iou_bev(a, mirrored)[0, 0] < 0.2


def _clip_area(subject, clipper):
    """Sutherland-Hodgman intersection area of two counter-clockwise convex polygons (scalar)."""
    def left_of(p, a, b):
        return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0

    def cut(p, q, a, b):
        den = (p[0] - q[0]) * (a[1] - b[1]) - (p[1] - q[1]) * (a[0] - b[0])
        t = ((p[0] - a[0]) * (a[1] - b[1]) - (p[1] - a[1]) * (a[0] - b[0])) / den
        return (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]))

    poly = list(subject)
    for k in range(len(clipper)):
        a, b = clipper[k], clipper[(k + 1) % len(clipper)]
        src, poly = poly, []
        for i, e in enumerate(src):
            s = src[i - 1]
            if left_of(e, a, b):
                if not left_of(s, a, b):
                    poly.append(cut(s, e, a, b))
                poly.append(e)
            elif left_of(s, a, b):
                poly.append(cut(s, e, a, b))
        if not poly:
            return 0.0
    return 0.5 * abs(sum(poly[i][0] * poly[i - 1][1] - poly[i - 1][0] * poly[i][1] for i in range(len(poly))))


def test_footprint_area_matches_polygon_clipping():
    rng = np.random.default_rng(4)
    n = 300
    a = np.c_[rng.uniform(-2, 2, (n, 3)), rng.uniform(0.3, 5, (n, 3)), rng.uniform(-4, 4, n)]
    b = np.c_[rng.uniform(-2, 2, (n, 3)), rng.uniform(0.3, 5, (n, 3)), rng.uniform(-4, 4, n)]
    got = footprint_intersection_area(a, b)
    # bev_corners are clockwise in (x, z); reverse for the counter-clockwise reference.
    ca, cb = bev_corners(a)[:, ::-1], bev_corners(b)[:, ::-1]
    ref = np.array([_clip_area([tuple(p) for p in ca[i]], [tuple(p) for p in cb[i]]) for i in range(n)])
    assert (ref > 0).sum() > 100
    np.testing.assert_allclose(got, ref, atol=1e-9)
