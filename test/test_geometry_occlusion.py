"""Occlusion screening (Algorithm 1, column depth line) on hand-built scenes."""

import numpy as np
import pytest

from sc_ros.geometry.box3d import box2d_from_corners, corners
from sc_ros.geometry.camera import kitti_like_camera
from sc_ros.geometry.occlusion import depth_line, screen_occlusion

CAM = kitti_like_camera()
CAR = (1.53, 1.63, 3.88)


def _boxes(locs, rys):
    locs = np.asarray(locs, dtype=float)
    dims = np.tile(CAR, (len(locs), 1))
    c = corners(dims, locs, np.asarray(rys, dtype=float))
    return box2d_from_corners(CAM.project_left(c), CAM.width, CAM.height, clip=True), locs[:, 2]


def _both_orders(boxes, z):
    a = screen_occlusion(boxes, z, CAM.width)
    rev = screen_occlusion(boxes[::-1], z[::-1], CAM.width)[::-1]
    np.testing.assert_array_equal(a, rev)
    return a.tolist()


def test_fully_visible_side_by_side():
    # Three cars in a row across the road at different depths, columns apart: rows overlap,
    # which a vertical reading of the algorithm would wrongly count as occlusion.
    boxes, z = _boxes([[-6.0, 1.65, 15.0], [0.0, 1.65, 25.0], [6.0, 1.65, 18.0]], [0.0, 0.3, -0.2])
    assert boxes[0, 2] < boxes[1, 0] and boxes[1, 2] < boxes[2, 0]
    assert _both_orders(boxes, z) == [False, False, False]


def test_one_car_behind_another():
    boxes, z = _boxes([[0.0, 1.65, 10.0], [0.3, 1.65, 25.0]], [np.pi / 2, np.pi / 2])
    assert boxes[0, 0] < boxes[1, 0] and boxes[0, 2] > boxes[1, 2]     # the far one is inside the near one
    assert _both_orders(boxes, z) == [False, True]


def test_car_between_two_nearer_cars():
    boxes, z = _boxes([[-2.2, 1.65, 12.0], [0.0, 1.65, 30.0], [2.4, 1.65, 11.0]], [0.0, 0.0, 0.0])
    # Each near car covers one end of the far car's columns.
    assert boxes[0, 2] > boxes[1, 0] and boxes[2, 0] < boxes[1, 2]
    assert _both_orders(boxes, z) == [False, True, False]
    # Only one of the neighbours: covered at one end only -> visible (alignment samples between).
    assert _both_orders(boxes[:2], z[:2]) == [False, False]


def test_depth_line_painting_rule():
    boxes = np.array([[100, 0, 200, 50], [150, 0, 250, 50]], dtype=float)
    # Far first, then near: overlap gets the mean; near first, then far: the near depth stays.
    line = depth_line(boxes, np.array([30.0, 10.0]), 400)
    assert line[120] == 30.0 and line[175] == 20.0 and line[230] == 10.0 and line[300] == 0.0
    line = depth_line(boxes[::-1], np.array([10.0, 30.0]), 400)
    assert line[175] == 10.0 and line[120] == 30.0
    # Inclusive columns, rounded.
    line = depth_line(np.array([[10.4, 0, 19.6, 1]]), np.array([5.0]), 40)
    assert line[10] == 5.0 and line[20] == 5.0 and line[9] == 0.0 and line[21] == 0.0


def test_edge_cases():
    boxes = np.array([[-50, 0, -10, 10], [10, 0, 20, 10], [0, 0, 30, 10]], dtype=float)
    z = np.array([5.0, np.nan, 8.0])
    occ = screen_occlusion(boxes, z, 100)
    assert occ.tolist() == [False, False, False]
    assert screen_occlusion(np.zeros((0, 4)), np.zeros(0), 100).shape == (0,)
    with pytest.raises(ValueError, match="depth"):
        screen_occlusion(boxes, z[:2], 100)


def test_only_occluders_paint_the_depth_line():
    """``occluders``: every object is judged, only the flagged ones can hide another."""
    boxes, z = _boxes([[0.0, 1.65, 10.0], [0.3, 1.65, 25.0]], [np.pi / 2, np.pi / 2])
    assert screen_occlusion(boxes, z, CAM.width, occluders=np.array([True, True])).tolist() == [False, True]
    assert screen_occlusion(boxes, z, CAM.width, occluders=np.array([False, True])).tolist() == [False, False]
    # the near one is judged although it paints nothing: nothing nearer covers it
    assert screen_occlusion(boxes, z, CAM.width, occluders=np.array([False, False])).tolist() == [False, False]
    with pytest.raises(ValueError, match="occluders"):
        screen_occlusion(boxes, z, CAM.width, occluders=np.array([True]))


def test_a_twin_detection_of_the_same_object_does_not_hide_it():
    """A person reported twice (pedestrian and cyclist, one box, depths 0.5 m apart): without
    ``twins`` the farther report is screened as occluded by the nearer one; as twins neither
    hides the other, while a real occluder in front of both still screens both."""
    boxes = np.array([[500, 150, 540, 230], [501, 150, 540, 231]], dtype=float)
    z = np.array([20.0, 20.5])
    tw = np.array([[False, True], [True, False]])
    assert screen_occlusion(boxes, z, CAM.width).tolist() == [False, True]
    assert screen_occlusion(boxes, z, CAM.width, twins=tw).tolist() == [False, False]
    wall = np.vstack([boxes, [[480, 100, 560, 240]]])            # a nearer object over both
    tw3 = np.zeros((3, 3), bool)
    tw3[:2, :2] = tw
    assert screen_occlusion(wall, np.append(z, 8.0), CAM.width, twins=tw3).tolist() == [True, True, False]
    # twins that do not paint (``occluders``) change nothing
    paint = np.array([False, False, True])
    assert screen_occlusion(wall, np.append(z, 8.0), CAM.width, occluders=paint, twins=tw3).tolist() == [
        True, True, False]


def _person_over_a_bonnet():
    """A pedestrian at 50 m seen over the bonnet of a car 4 m ahead in the same columns (KITTI
    camera 1.65 m above the ground): the car's box covers the person's feet rows only."""
    car, zc = _boxes([[0.0, 1.65, 4.0]], [0.0])
    ped_dims = np.array([[1.75, 0.66, 0.84]])
    c = corners(ped_dims, np.array([[0.0, 1.65, 50.0]]), np.array([0.0]))
    ped = box2d_from_corners(CAM.project_left(c), CAM.width, CAM.height, clip=True)
    boxes = np.concatenate([car, ped]).astype(float)
    z = np.array([zc[0], 50.0])
    rows = min(boxes[0, 3], boxes[1, 3]) - max(boxes[0, 1], boxes[1, 1])
    h = boxes[1, 3] - boxes[1, 1]
    assert boxes[0, 0] < boxes[1, 0] and boxes[1, 2] < boxes[0, 2]     # the car spans the person's columns
    assert 0 < rows < 0.3 * h                                          # ... and a few of its rows
    return boxes, z


def test_a_near_box_over_few_of_a_far_objects_rows_does_not_hide_it():
    """``min_row_overlap``: the paper's columns-only reading flags the person as occluded, the
    row rule (0.3, the detector's default) keeps it visible; the near car stays visible."""
    boxes, z = _person_over_a_bonnet()
    assert screen_occlusion(boxes, z, CAM.width).tolist() == [False, True]
    assert screen_occlusion(boxes, z, CAM.width, min_row_overlap=0.3).tolist() == [False, False]
    rev = screen_occlusion(boxes[::-1], z[::-1], CAM.width, min_row_overlap=0.3)[::-1]
    assert rev.tolist() == [False, False]
    with pytest.raises(ValueError, match="min_row_overlap"):
        screen_occlusion(boxes, z, CAM.width, min_row_overlap=1.5)


def test_a_near_box_over_most_rows_still_hides():
    """A car behind a car shares most of its rows with the near one: occluded under the row rule
    too, at any threshold up to the share of rows the two boxes have in common."""
    boxes, z = _boxes([[0.0, 1.65, 10.0], [0.3, 1.65, 25.0]], [np.pi / 2, np.pi / 2])
    share = (min(boxes[0, 3], boxes[1, 3]) - max(boxes[0, 1], boxes[1, 1])) / (boxes[1, 3] - boxes[1, 1])
    assert share > 0.9
    for r in (0.3, 0.9):
        assert screen_occlusion(boxes, z, CAM.width, min_row_overlap=r).tolist() == [False, True]
    # a threshold above the shared rows lets the far car through
    assert screen_occlusion(boxes, z, CAM.width, min_row_overlap=1.0).tolist() == [False, share >= 1.0]
