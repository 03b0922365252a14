"""Track ids, velocity arrows and ~/tracks markers (msg_adapters/detections.py), odometry poses
(msg_adapters/odometry.py), for rclpy and rosbags messages."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from msg_adapters import AdapterError, RclpyFactory, RosbagsFactory, jazzy_typestore
from msg_adapters.detections import ARROW, box_pose, to_detection3d_array, to_marker_array, to_track_markers
from msg_adapters.odometry import camera_pose_from_odometry, to_odometry
from sc_ros.geometry.object3d import Object3D
from sc_ros.track import Tracker


def _header(f):
    return f.new("std_msgs/msg/Header", frame_id="cam", stamp=f.new("builtin_interfaces/msg/Time", sec=3, nanosec=0))


@pytest.fixture(params=["rclpy", "rosbags"])
def factory(request):
    return RclpyFactory() if request.param == "rclpy" else RosbagsFactory(jazzy_typestore())


def _car(x, z):
    return Object3D(cls="Car", score=0.8, box_left=np.array([1.0, 2.0, 30.0, 40.0]), dims=np.array([1.5, 1.6, 3.9]),
                    location=np.array([x, 1.6, z]), rotation_y=0.2)


def test_ids_labels_and_velocity_arrows(factory):
    objs = [_car(0.0, 20.0), _car(3.0, 30.0)]
    msg = to_detection3d_array(objs, _header(factory), factory, ids=["7", ""])
    assert [d.id for d in msg.detections] == ["7", ""]
    vel = np.array([1.0, 0.0, 5.0])
    m = to_marker_array(objs, _header(factory), 0.5, factory, tracks=[("7", vel), None]).markers
    labels = [k for k in m if k.ns == "labels"]
    assert labels[0].text == "Car #7 0.80" and labels[1].text == "Car 0.80"
    arrows = [k for k in m if k.ns == "velocity"]
    assert len(arrows) == 1 and arrows[0].type == ARROW and arrows[0].id == 0
    p0, p1 = (np.array([p.x, p.y, p.z]) for p in arrows[0].points)
    np.testing.assert_allclose(p0, box_pose(objs[0])[0])
    np.testing.assert_allclose(p1 - p0, vel)


def test_track_markers_carry_ids_and_velocity(factory):
    tr = Tracker()
    for k in range(5):
        out = tr.update([_car(0.0, 20.0 + 0.5 * k), _car(4.0, 30.0)], 0.1 * k)
    msg = to_track_markers(tr.tracks(), _header(factory), 0.0, factory)
    assert msg.markers[0].action == 3                                    # DELETEALL
    by_ns = {}
    for mk in msg.markers[1:]:
        by_ns.setdefault(mk.ns, []).append(mk)
    assert sorted(by_ns) == ["track_ids", "tracks", "velocity"]
    ids = sorted(t.track_id for t in out)
    assert sorted(mk.id for mk in by_ns["velocity"]) == ids and sorted(mk.id for mk in by_ns["tracks"]) == ids
    for mk in by_ns["velocity"]:
        t = next(t for t in out if t.track_id == mk.id)
        p0, p1 = (np.array([p.x, p.y, p.z]) for p in mk.points)
        np.testing.assert_allclose(p1 - p0, t.velocity, atol=1e-9)
    assert any(f"#{ids[0]} " in mk.text and mk.text.endswith("m/s") for mk in by_ns["track_ids"])


@pytest.mark.parametrize("axes", ["body", "optical"])
def test_odometry_round_trip(factory, axes):
    c, s = np.cos(0.4), np.sin(0.4)
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]                       # a turn about the vertical
    T[:3, 3] = [1.0, -0.2, 12.0]
    msg = to_odometry(T, _header(factory), "base_link", axes, factory=factory)
    np.testing.assert_allclose(camera_pose_from_odometry(msg, axes), T, atol=1e-12)
    if axes == "body":                                                   # REP 103: forward is +x, left +y
        assert msg.pose.pose.position.x == pytest.approx(12.0) and msg.pose.pose.position.y == pytest.approx(-1.0)
        assert msg.pose.pose.position.z == pytest.approx(0.2)
    if isinstance(factory, RclpyFactory):                                # a real, serialisable message
        from nav_msgs.msg import Odometry

        back = deserialize_message(serialize_message(msg), Odometry)
        np.testing.assert_allclose(camera_pose_from_odometry(back, axes), T, atol=1e-12)
    msg.pose.pose.orientation.w = msg.pose.pose.orientation.x = 0.0
    msg.pose.pose.orientation.y = msg.pose.pose.orientation.z = 0.0
    with pytest.raises(AdapterError, match="orientation"):
        camera_pose_from_odometry(msg, axes)
