"""`sc-ros bag make-demo --sequence` (a drive with /odom) and tracking in `sc-ros bag process`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from msg_adapters import jazzy_typestore
from msg_adapters.odometry import camera_pose_from_odometry
from sc_ros.bag.demo_recording import gt_label_text, gt_track_id
from sc_ros.bag.io import BagReader
from sc_ros.bag.topics import GT_TOPIC, ODOM_TOPIC, OUT_DET3D, OUT_MARKERS, OUT_TRACKS
from sc_ros.data.kitti_label import parse_label_line

SC_ROS = str(Path(sys.executable).parent / "sc-ros")


def _messages(path, topic):
    store = jazzy_typestore()
    with BagReader(path) as r:
        return [store.deserialize_cdr(m.data, m.msgtype) for m in r.messages(topics=[topic])]


@pytest.fixture(scope="module")
def drive_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("bag") / "drive"
    subprocess.run([SC_ROS, "bag", "make-demo", str(out), "--frames", "4", "--seed", "4", "--sequence",
                    "--width", "621", "--height", "188"], check=True, capture_output=True, timeout=300)
    return out


def test_drive_recording_has_odometry_and_gt_track_ids(drive_bag):
    odom = _messages(drive_bag, ODOM_TOPIC)
    assert len(odom) == 4 and all(m.child_frame_id == "base_link" and m.header.frame_id == "odom" for m in odom)
    poses = [camera_pose_from_odometry(m) for m in odom]
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    steps = [np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in zip(poses, poses[1:])]
    assert max(steps) > 0.1                                               # the rig drives (m per frame)
    gt = _messages(drive_bag, GT_TOPIC)
    ids = [{gt_track_id(d.id) for d in m.detections} for m in gt]
    assert all(None not in s for s in ids) and ids[0] & ids[-1]          # GT track ids persist
    lab = parse_label_line(gt_label_text(gt[0].detections[0].id))
    assert lab.type in ("Car", "Van", "Pedestrian", "Cyclist", "Misc")
    assert gt_label_text("kitti:Car 0.00 0 0") == "Car 0.00 0 0" and gt_track_id("kitti:Car 0") is None


def test_bag_process_tracks_with_odometry(drive_bag, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([SC_ROS, "bag", "process", str(drive_bag), str(out), "--no-copy-inputs",
                        "--json", str(tmp_path / "s.json")], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["frames"] == 4 and s["odometry"] == 4 and s["tracks"] >= 1
    dets = _messages(out, OUT_DET3D)
    ids = [{d.id for d in m.detections} - {""} for m in dets]
    assert not ids[0]                                                     # nothing confirmed on its first frame
    assert ids[1] and ids[1] & ids[3]                                     # confirmed tracks keep their ids
    tracks = _messages(out, OUT_TRACKS)
    assert len(tracks) == 4 and {m.ns for m in tracks[-1].markers[1:]} == {"tracks", "track_ids", "velocity"}
    assert {str(m.id) for m in tracks[-1].markers[1:]} >= ids[3]
    assert any(m.ns == "velocity" for m in _messages(out, OUT_MARKERS)[-1].markers)
    # --no-tracking: no ids, no tracks topic
    out2 = tmp_path / "out2"
    r = subprocess.run([SC_ROS, "bag", "process", str(drive_bag), str(out2), "--no-copy-inputs", "--no-tracking"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert all(d.id == "" for m in _messages(out2, OUT_DET3D) for d in m.detections)
    with BagReader(out2) as rd:
        assert OUT_TRACKS not in rd.topics
