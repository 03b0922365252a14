"""Object3D <-> Detection3DArray / MarkerArray / Detection2DArray / LabelInfo, both message flavours."""

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from msg_adapters import RclpyFactory, RosbagsFactory, jazzy_typestore
from msg_adapters.detections import (
    DELETEALL,
    LINE_LIST,
    box_corners,
    box_pose,
    from_detection3d_array,
    label_info,
    to_detection2d_array,
    to_detection3d_array,
    to_marker_array,
)
from sc_ros.geometry.object3d import Object3D


def _objects(n=73, seed=1):
    rng = np.random.default_rng(seed)
    out = []
    for i, ry in enumerate(np.linspace(-math.pi, math.pi, n, endpoint=False)):
        loc = np.array([rng.uniform(-20, 20), rng.uniform(1, 2), rng.uniform(5, 70)])
        dims = np.array([rng.uniform(1.3, 1.9), rng.uniform(0.5, 1.9), rng.uniform(0.6, 4.8)])
        out.append(Object3D(cls=["Car", "Pedestrian", "Cyclist"][i % 3], score=rng.uniform(0.2, 1.0),
                            box_left=np.array([10.0, 20.0, 110.0, 90.0]), dims=dims, location=loc,
                            rotation_y=float(ry), alpha=float(ry - math.atan2(loc[0], loc[2]))))
    return out


def _header(f):
    return f.new("std_msgs/msg/Header", frame_id="cam_left_optical",
                 stamp=f.new("builtin_interfaces/msg/Time", sec=12, nanosec=345))


def _wrapdiff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _cdr_round_trip(flavour, msg, typename):
    if flavour == "rclpy":
        return deserialize_message(serialize_message(msg), type(msg))
    store = jazzy_typestore()
    return store.deserialize_cdr(store.serialize_cdr(msg, typename), typename)


@pytest.mark.parametrize("flavour", ["rclpy", "rosbags"])
def test_detection3d_round_trip_exact(flavour):
    f = RclpyFactory() if flavour == "rclpy" else RosbagsFactory()
    objs = _objects()
    msg = to_detection3d_array(objs, _header(f), factory=f)
    msg = _cdr_round_trip(flavour, msg, "vision_msgs/msg/Detection3DArray")
    assert msg.header.frame_id == "cam_left_optical" and msg.header.stamp.nanosec == 345
    back = from_detection3d_array(msg)
    assert len(back) == len(objs)
    for a, b in zip(objs, back):
        assert b.cls == a.cls and b.score == pytest.approx(a.score)
        np.testing.assert_allclose(b.location, a.location, atol=1e-9)
        np.testing.assert_allclose(b.dims, a.dims, atol=1e-12)
        assert _wrapdiff(b.rotation_y, a.rotation_y) < 1e-9
        assert _wrapdiff(b.alpha, a.alpha) < 1e-9
    det = msg.detections[0]
    # Centre is the geometric centre; size is (l, h, w).
    h, w, l = objs[0].dims
    assert det.bbox.center.position.y == pytest.approx(objs[0].location[1] - h / 2)
    assert (det.bbox.size.x, det.bbox.size.y, det.bbox.size.z) == pytest.approx((l, h, w))
    assert det.results[0].pose.pose.position.z == pytest.approx(objs[0].location[2])
    assert det.results[0].hypothesis.class_id == "Car"


def test_quaternion_is_rotation_about_camera_y():
    obj = Object3D(cls="Car", dims=[1.5, 1.6, 4.0], location=[0, 1, 10], rotation_y=0.3)
    _, q, _ = box_pose(obj)
    assert q[0] == 0 and q[2] == 0 and q[1] == pytest.approx(math.sin(0.15))
    c = box_corners(obj)
    # Heading (+x of the box) in the camera frame is (cos ry, 0, -sin ry) (KITTI convention).
    heading = (c[0] + c[1]) / 2 - (c[2] + c[3]) / 2
    np.testing.assert_allclose(heading / np.linalg.norm(heading), [math.cos(0.3), 0, -math.sin(0.3)], atol=1e-12)
    assert c[:4, 1].max() == pytest.approx(1.0) and c[4:, 1].min() == pytest.approx(1.0 - 1.5)


@pytest.mark.parametrize("flavour", ["rclpy", "rosbags"])
def test_markers(flavour):
    f = RclpyFactory() if flavour == "rclpy" else RosbagsFactory()
    objs = _objects(5)
    msg = _cdr_round_trip(flavour, to_marker_array(objs, _header(f), lifetime_s=0.25, factory=f),
                          "visualization_msgs/msg/MarkerArray")
    assert msg.markers[0].action == DELETEALL
    boxes = [m for m in msg.markers if m.ns == "boxes"]
    labels = [m for m in msg.markers if m.ns == "labels"]
    assert [m.id for m in boxes] == list(range(5)) and [m.id for m in labels] == list(range(5))
    assert all(m.type == LINE_LIST and len(m.points) == 26 for m in boxes)
    assert boxes[0].lifetime.nanosec == 250_000_000
    assert labels[1].text == f"Pedestrian {objs[1].score:.2f}"
    pts = np.array([[p.x, p.y, p.z] for p in boxes[2].points[:24]])
    np.testing.assert_allclose(np.unique(pts.round(9), axis=0), np.unique(box_corners(objs[2]).round(9), axis=0))


@pytest.mark.parametrize("flavour", ["rclpy", "rosbags"])
def test_detection2d_and_label_info(flavour):
    f = RclpyFactory() if flavour == "rclpy" else RosbagsFactory()
    objs = _objects(3)
    d2 = _cdr_round_trip(flavour, to_detection2d_array(objs, _header(f), factory=f),
                         "vision_msgs/msg/Detection2DArray")
    b = d2.detections[0].bbox
    assert (b.center.position.x, b.center.position.y, b.size_x, b.size_y) == (60.0, 55.0, 100.0, 70.0)
    li = _cdr_round_trip(flavour, label_info(["Car", "Pedestrian", "Cyclist"], 0.25, _header(f), factory=f),
                         "vision_msgs/msg/LabelInfo")
    assert [(c.class_id, c.class_name) for c in li.class_map] == [(0, "Car"), (1, "Pedestrian"), (2, "Cyclist")]
    assert li.threshold == pytest.approx(0.25)


def test_rosbags_typestore_hash_matches_upstream():
    store = jazzy_typestore()
    assert store.hash_rihs01("vision_msgs/msg/Detection3DArray") == (
        "RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018")


@pytest.mark.parametrize("flavour", ["rclpy", "rosbags"])
def test_marker_edges_are_the_box_edges(flavour):
    """Each LINE_LIST pair is one of the box's 12 edges: 4 of each length l, h and w."""
    f = RclpyFactory() if flavour == "rclpy" else RosbagsFactory()
    obj = _objects(3)[2]
    box = to_marker_array([obj], _header(f), factory=f).markers[1]
    pts = np.array([[p.x, p.y, p.z] for p in box.points])
    lengths = np.sort(np.linalg.norm(pts[0:24:2] - pts[1:24:2], axis=1))
    h, w, l = obj.dims
    np.testing.assert_allclose(lengths, np.sort(np.repeat([l, h, w], 4)), atol=1e-9)
    # the heading tick: bottom centre to the middle of the front (+x) bottom edge
    np.testing.assert_allclose(pts[24], obj.location)
    heading = np.array([math.cos(obj.rotation_y), 0.0, -math.sin(obj.rotation_y)])
    np.testing.assert_allclose(pts[25] - pts[24], heading * l / 2, atol=1e-9)


@pytest.mark.parametrize("flavour", ["rclpy", "rosbags"])
def test_factory_derive_and_points(flavour):
    f = RclpyFactory() if flavour == "rclpy" else RosbagsFactory()
    base = f.new("visualization_msgs/msg/Marker", header=_header(f), ns="a", id=1)
    m = f.derive(base, ns="b", id=2)
    assert (m.ns, m.id, base.ns, base.id) == ("b", 2, "a", 1)  # the base is untouched
    assert m.header.frame_id == "cam_left_optical"
    with pytest.raises((AttributeError, TypeError)):
        f.derive(base, no_such_field=1)
    with pytest.raises((AttributeError, TypeError)):
        f.new("visualization_msgs/msg/Marker", no_such_field=1)
    xyz = np.arange(12, dtype=float).reshape(4, 3)
    assert [(p.x, p.y, p.z) for p in f.points(xyz)] == [tuple(r) for r in xyz.tolist()]
