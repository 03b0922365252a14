"""Recordings (issue 20): other topics copied through ``bag process`` with log times and QoS
metadata, pairing statistics and the approximate-sync hint, ``bag replay``'s remaps and Ctrl-C.
Real bag files, checked with the independent mcap / mcap-ros2 reader where output is read."""

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from node_harness import Client, make_checkpoint, node_env
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from test_bag import _read_independently
from test_bag_io import write_stereo_bag

from sc_ros.bag.io import BagReader
from sc_ros.bag.tools import BagSettings, process
from sc_ros.bag.topics import GT_TOPIC, OUT_DET3D, PRESETS
from sc_ros.pipeline.detector import StereoDetector

SC_ROS = str(Path(sys.executable).parent / "sc-ros")
LATCHED = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, QosTime(0, 0),
              QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return make_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.pt")


def _with_tf_and_ground_truth(wr, f, i, t):
    """Per frame: a ground-truth Detection3DArray; once: /tf_static (latched QoS recorded)."""
    from msg_adapters.detections import to_detection3d_array
    from sc_ros.geometry.object3d import Object3D

    if i == 0:
        wr.connection("/tf_static", "tf2_msgs/msg/TFMessage", qos=[LATCHED])
        stamp = f.new("builtin_interfaces/msg/Time", sec=t // 10**9, nanosec=t % 10**9)
        tf = f.new("geometry_msgs/msg/TransformStamped",
                   header=f.new("std_msgs/msg/Header", stamp=stamp, frame_id="base_link"),
                   child_frame_id="left_optical",
                   transform=f.new("geometry_msgs/msg/Transform",
                                   translation=f.new("geometry_msgs/msg/Vector3", x=0.1, y=0.2, z=1.5),
                                   rotation=f.new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0)))
        wr.write("/tf_static", "tf2_msgs/msg/TFMessage", t, f.new("tf2_msgs/msg/TFMessage", transforms=[tf]))
    stamp = f.new("builtin_interfaces/msg/Time", sec=t // 10**9, nanosec=t % 10**9)
    hdr = f.new("std_msgs/msg/Header", stamp=stamp, frame_id="left_optical")
    car = Object3D(cls="Car", score=1.0, dims=[1.5, 1.6, 3.9], location=[1.0, 1.6, 10.0 + i], rotation_y=0.1)
    wr.write(GT_TOPIC, "vision_msgs/msg/Detection3DArray", t + 500, to_detection3d_array([car], hdr, f))


def test_process_copies_every_other_topic_with_log_times_and_qos(tmp_path, checkpoint):
    """Before: the output held only the detections and the stereo topics."""
    frames = 3
    bag = write_stereo_bag(tmp_path / "in", frames=frames, w=96, h=32, extra=_with_tf_and_ground_truth)
    det = StereoDetector(checkpoint, precision="fp32", score_threshold=0.0, max_detections=2)
    s = process(str(bag), str(tmp_path / "out"), det, BagSettings(dict(PRESETS["default"])))
    assert s["frames"] == frames
    got = _read_independently(tmp_path / "out")
    with BagReader(bag) as r:
        want = {t: [m.log_time for m in r.messages(topics=[t])] for t in ("/tf_static", GT_TOPIC)}
    assert [t for t, _ in got["/tf_static"]] == want["/tf_static"]
    assert [t for t, _ in got[GT_TOPIC]] == want[GT_TOPIC] and len(want[GT_TOPIC]) == frames
    tf = got["/tf_static"][0][1].transforms[0]
    assert tf.child_frame_id == "left_optical" and tf.transform.translation.z == 1.5
    assert [round(m.detections[0].bbox.center.position.z, 3) for _, m in got[GT_TOPIC]] == [10.0, 11.0, 12.0]
    assert len(got[OUT_DET3D]) == frames and len(got["/left/image_rect"]) == frames
    with BagReader(tmp_path / "out") as r:
        assert r.topics["/tf_static"].qos == [LATCHED]
    s = process(str(bag), str(tmp_path / "lean"), det, BagSettings(dict(PRESETS["default"])), copy_other=False)
    assert not {"/tf_static", GT_TOPIC} & set(_read_independently(tmp_path / "lean"))


def test_a_50us_offset_recording_is_explained(tmp_path, checkpoint):
    """Exact sync, right stamps 50 us after the left: before, ``bag info`` said "4 messages left
    unpaired" (24 were) and ``bag process`` exited 0 with "processed 0 frames" and no hint."""
    bag = write_stereo_bag(tmp_path / "in", frames=6, w=96, h=32, right_offset_ns=50_000)
    res = subprocess.run([SC_ROS, "bag", "info", str(bag)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "stereo sets: 0 (exact sync)" in out
    assert "left_image=6/6, left_info=6/6, right_image=6/6, right_info=6/6" in out, out
    assert "right_image +50.0 us" in out and "--approximate-sync --sync-tolerance 0.0001" in out, out
    res = subprocess.run([SC_ROS, "bag", "process", str(bag), str(tmp_path / "out"), "--checkpoint", str(checkpoint)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and "no stereo set formed" in res.stderr, (res.stdout, res.stderr)
    assert "approximate sync with tolerance 0.0001 s would form 6" in res.stderr
    res = subprocess.run([SC_ROS, "bag", "process", str(bag), str(tmp_path / "out2"), "--checkpoint", str(checkpoint),
                          "--approximate-sync", "--sync-tolerance", "0.0001"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0 and "processed 6 frames" in res.stdout, res.stderr
    assert "left_image=0/6" in res.stdout


def test_replay_remaps_without_rcl_warnings_and_ctrl_c_prints_the_summary(tmp_path):
    """Before: every --remap drew rcl's "deprecated remap rule" warning, and Ctrl-C ended in a
    traceback with exit code 1 and no summary."""
    bag = write_stereo_bag(tmp_path / "in", frames=20, w=64, h=24)
    env = node_env()
    proc = subprocess.Popen([SC_ROS, "bag", "replay", str(bag), "--rate", "0.1", "--remap",
                             "/left/image_rect:=/cam/left/image_rect"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    client = Client(env)
    try:  # interrupt once it is publishing (20 s for the 2 s recording at rate 0.1)
        assert client.spin_until(lambda: client.node.count_publishers("/cam/left/image_rect") > 0, 60)
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        client.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (out, err)
    assert "published:" in out and "/cam/left/image_rect=" in out and "interrupted" in err
    assert "Traceback" not in err and "deprecated" not in err.lower(), err
