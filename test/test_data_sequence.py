"""Synthetic drives (sc_ros/data/sequence.py) and `sc-ros synth --sequence`."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sc_ros.data import scene as S
from sc_ros.data import sequence as Q
from sc_ros.data.kitti import read_calib
from sc_ros.data.kitti_tracking import read_poses
from sc_ros.data.synth import SynthConfig

SMALL = SynthConfig(width=414, height=125)


@pytest.fixture(scope="module")
def drive():
    cfg = Q.SequenceConfig(frames=20, ego_stop_prob=0.0, synth=SMALL)
    return Q.simulate(11, 3, cfg)


def _world(drive, f, loc):
    T = drive.pose(f)
    return T[:3, :3] @ loc + T[:3, 3]


def test_drive_moves_the_rig_and_nothing_overlaps(drive):
    assert drive.ego_b[-1] - drive.ego_b[0] > 1.0                    # the rig drives
    assert np.all(np.diff(drive.ego_b) >= 0)
    kinds = {a.kind for a in drive.agents}
    assert {"lane", "parked"} <= kinds or {"lane", "walker"} <= kinds
    moved = [k for k, a in enumerate(drive.agents) if a.kind == "lane"
             and abs(drive.poses[-1, k, 1] - drive.poses[0, k, 1]) > 1.0]
    assert moved                                                     # traffic moves too
    for f in (0, len(drive.ego_b) - 1):
        fps = [S._footprint(a_, b_, th, ag.dims[2], ag.dims[1], 0.0) for ag, (a_, b_, th)
               in zip(drive.agents, drive.poses[f])]
        for k in range(len(fps)):
            others = np.array(fps[:k] + fps[k + 1:])
            assert not S._rects_overlap(fps[k], others), f"agent {drive.agents[k].obj_id} overlaps at frame {f}"


def test_labels_are_coherent_over_time(drive):
    """Track ids persist; parked cars stay put in the world frame (labels + poses); a moving
    lane car's labelled positions advance at its simulated speed."""
    frames = [Q.render_frame(drive, f) for f in (0, 5, 10)]
    parked = {a.obj_id for a in drive.agents if a.kind == "parked"}
    seen: dict[int, list] = {}
    for f, fr in zip((0, 5, 10), frames):
        assert len(fr.label_obj) == len(fr.sample.labels)
        for lab, oid in zip(fr.sample.labels, fr.label_obj):
            if lab.type != "DontCare":
                seen.setdefault(oid, []).append((f, _world(drive, f, lab.location)))
    multi = {k: v for k, v in seen.items() if len(v) > 1}
    assert multi                                                     # the same ids across frames
    still = [k for k in multi if k in parked]
    assert still and len(still) < len(multi)                        # parked and moving ones seen
    for k in still:
        pts = np.array([p for _, p in multi[k]])
        assert np.abs(pts - pts[0]).max() < 1e-6
    idx = {a.obj_id: i for i, a in enumerate(drive.agents)}
    for k, v in multi.items():
        ag = drive.agents[idx[k]]
        (f0, p0), (f1, p1) = v[0], v[-1]
        road = drive.poses[f1, idx[k], :2] - drive.poses[f0, idx[k], :2]
        assert np.linalg.norm(p1 - p0) == pytest.approx(np.linalg.norm(road), abs=1e-6), ag.kind


def test_render_is_deterministic(drive):
    a, b = Q.render_frame(drive, 7), Q.render_frame(drive, 7)
    assert np.array_equal(a.sample.left, b.sample.left) and np.array_equal(a.sample.right, b.sample.right)
    d2 = Q.simulate(11, 3, drive.config)
    assert np.array_equal(d2.poses, drive.poses) and np.array_equal(d2.ego_b, drive.ego_b)


def test_synth_sequence_cli_writes_kitti_tracking_layout(tmp_path):
    out = tmp_path / "seq"
    r = subprocess.run([sys.executable, "-m", "sc_ros.cli", "synth", "--out", str(out), "--sequence", "2",
                        "--frames", "4", "--seed", "5", "--width", "414", "--height", "125", "--workers", "2"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    tr = out / "training"
    for seq in ("0000", "0001"):
        assert sorted(p.name for p in (tr / "image_02" / seq).iterdir()) == [f"{i:06d}.png" for i in range(4)]
        assert len(list((tr / "image_03" / seq).iterdir())) == 4
        cal = read_calib(tr / "calib" / f"{seq}.txt")
        assert cal["P2"].shape == (3, 4) and "R0_rect" in cal
        poses = read_poses(tr / "pose" / f"{seq}.txt")
        assert poses.shape == (4, 4, 4) and np.allclose(poses[0], np.eye(4))
        times = np.loadtxt(tr / "times" / f"{seq}.txt")
        np.testing.assert_allclose(times, [0.0, 0.1, 0.2, 0.3])
        for line in (tr / "label_02" / f"{seq}.txt").read_text().splitlines():
            tok = line.split()
            assert len(tok) == 17
            assert 0 <= int(tok[0]) < 4 and tok[3] in ("0", "1")
            assert (int(tok[1]) == -1) == (tok[2] == "DontCare")
    assert (tr / "evaluate_tracking.seqmap.training").read_text().splitlines() == [
        "0000 empty 000000 000004", "0001 empty 000000 000004"]
    # the same seed again: identical files
    out2 = tmp_path / "seq2"
    subprocess.run([sys.executable, "-m", "sc_ros.cli", "synth", "--out", str(out2), "--sequence", "2",
                    "--frames", "4", "--seed", "5", "--width", "414", "--height", "125"], check=True,
                   capture_output=True, timeout=300)
    for rel in ("label_02/0001.txt", "pose/0001.txt", "image_02/0001/000003.png"):
        assert (tr / rel).read_bytes() == (out2 / "training" / rel).read_bytes()


def test_read_poses_names_the_bad_line(tmp_path):
    p = tmp_path / "pose.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0\n")
    with pytest.raises(ValueError, match=r"pose.txt:2: expected 12"):
        read_poses(p)


def test_rig_camera_and_height_are_inputs():
    """Another rig: its own camera (size, focal length) and mounting height drive the render and
    the ground plane (the labels' bottom centres lie that far below the camera)."""
    from sc_ros.geometry.camera import kitti_like_camera

    cam = kitti_like_camera().scaled(1 / 3, 1 / 3, 414, 125)
    d = Q.simulate(11, 3, Q.SequenceConfig(frames=2, camera_height=1.2, ego_stop_prob=0.0), camera=cam)
    fr = Q.render_frame(d, 1)
    assert fr.sample.left.shape == (125, 414, 3) and fr.sample.camera is cam
    g = d.ground
    for lab in fr.sample.labels:
        if lab.type != "DontCare":
            assert float(np.dot(lab.location, g.up)) == pytest.approx(-1.2, abs=1e-6)
