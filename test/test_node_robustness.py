"""Live robustness (issue 20): the node in its own process fed by ``sc-ros bag replay`` over real
DDS: replayed recordings, stock transports, compressed input, diagnostics in one unit per key,
log throttling per kind, class names filtered by the model's classes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from node_harness import ROOT, Client, NodeProcess, make_checkpoint, node_env, stereo_frame
from test_bag_io import write_stereo_bag

from sc_ros.node.ros_env import localhost_env

SC_ROS = str(Path(sys.executable).parent / "sc-ros")
FAST = dict(score_threshold=0.0, max_detections=3, dense_alignment="none", diagnostics_period=0.3)
REMAPS = ["-r", "left/image_rect:=/camera/left/image_rect", "-r", "right/image_rect:=/camera/right/image_rect",
          "-r", "left/camera_info:=/camera/left/camera_info", "-r", "right/camera_info:=/camera/right/camera_info"]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return make_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.pt")


def _replay(env, bag, *extra) -> subprocess.CompletedProcess:
    res = subprocess.run([SC_ROS, "bag", "replay", str(bag), "--wait-subscribers", "30", *extra], env=env,
                         capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr[-2000:]
    return res


def _sets_formed(diag: dict) -> int:
    """Stereo sets the synchroniser handed to the worker: answered, or superseded while it was busy."""
    return int(diag.get("frames_out", 0)) + int(diag.get("frames_dropped_busy", 0))


def _settle(client, frames: int, timeout: float = 60.0) -> dict:
    client.spin_until(lambda: _sets_formed(client.last_diag_values()) >= frames, timeout)
    client.spin(1.0)
    return client.last_diag_values()


def test_a_recording_replayed_twice_is_answered_both_times(tmp_path, checkpoint):
    """Before: after the first pass every older stamp was dropped for good, the second pass formed
    1 set of 8. Now the jump back resets the synchroniser (logged, counted) and every set of both
    passes reaches the worker."""
    frames = 8
    bag = write_stereo_bag(tmp_path / "in", frames=frames, w=320, h=96)
    env = node_env()
    node = NodeProcess(env, dict(FAST, model_path=str(checkpoint)))
    client = Client(env)
    try:
        assert client.wait_connected(60)  # subscriptions exist once the model is loaded
        _replay(env, bag)
        first = _settle(client, frames)
        answered_first = len(client.det3d)
        _replay(env, bag)
        diag = _settle(client, 2 * frames)
        assert _sets_formed(first) == frames, first
        assert _sets_formed(diag) == 2 * frames, diag
        assert len(client.det3d) > answered_first  # the second pass is answered
        assert diag["time_jumps"] == "1" and diag["frames_dropped_sync"] == "0", diag
        assert all(diag[f"messages_unpaired.{s}"] == "0" for s in ("left_image", "right_info")), diag
    finally:
        client.close()
        out = node.stop()
    assert "time jump" in out and "synchroniser reset" in out, out[-2000:]


def test_stock_transports_with_the_documented_command_get_every_frame(tmp_path, checkpoint):
    """Fast DDS's built-in transports (no profile), 1280x384 images at 10 Hz, the node started as
    the README says (params file, remaps) and fed by ``sc-ros bag replay --remap``: every frame
    arrives (before: best-effort subscriptions received 4 of 8 left images, 2 sets formed):
    the node and the replay apply config/fastdds_shm.xml when no profile is set, and
    input_reliability auto subscribes reliably to the reliable replay."""
    frames = 8
    bag = write_stereo_bag(tmp_path / "in", frames=frames, w=1280, h=384)
    env = localhost_env(shm_profile=False)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in env
    node = NodeProcess(env, dict(FAST, model_path=str(checkpoint)),
                       extra_args=["--params-file", "config/stereo_centernet.yaml", "-p",
                                   f"model_path:={checkpoint}", "-p", "dense_alignment:=none", *REMAPS])
    # Observed from a fresh process: this test process may already use another DDS profile.
    probe = subprocess.Popen([sys.executable, str(ROOT / "test" / "diag_probe.py"), "--sets", str(frames),
                              "--timeout", "150"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        remaps = [a for t in ("left/image_rect", "right/image_rect", "left/camera_info", "right/camera_info")
                  for a in ("--remap", f"/{t}:=/camera/{t}")]
        res = _replay(env, bag, *remaps)  # waits for the node's subscriptions (loaded model)
        assert "deprecated" not in res.stderr.lower(), res.stderr  # current remap handling, no rcl warning
        assert "/camera/left/image_rect=8" in res.stdout
        out, err = probe.communicate(timeout=200)
        diag = json.loads(out.strip().splitlines()[-1])
        assert _sets_formed(diag) == frames, (diag, node.output()[-3000:])
        assert diag["qos.left_image"] == "reliable" and diag["messages_unpaired.right_image"] == "0", diag
        assert diag["images_missing.left"] == "0" and diag["images_missing.right"] == "0", diag
        assert "DDS: Fast DDS profile" in node.output()
    finally:
        if probe.poll() is None:
            probe.kill()
        node.stop()


def test_compressed_replay_is_detected_and_the_wrong_transport_explained(tmp_path, checkpoint):
    """A recording with CompressedImage only: a raw node says why it gets nothing (publishers on
    ``<image>/compressed``, set image_transport: compressed); a compressed node detects on it."""
    frames = 4
    bag = write_stereo_bag(tmp_path / "in", frames=frames, w=320, h=96, compressed=True)
    env = node_env()
    raw = NodeProcess(env, dict(FAST, model_path=str(checkpoint)))
    client = Client(env)
    try:
        assert client.wait_connected(60)  # subscriptions exist once the model is loaded
        subprocess.run([SC_ROS, "bag", "replay", str(bag), "--wait-subscribers", "3"], env=env,
                       capture_output=True, text=True, timeout=120)
        assert client.spin_until(lambda: "bad_input.image_transport" in client.last_diag_values(), 10)
        diag = client.last_diag_values()
        assert "image_transport: compressed" in diag["last_error"] and not client.det3d, diag
    finally:
        raw.stop()
    node = NodeProcess(env, dict(FAST, model_path=str(checkpoint), image_transport="compressed"))
    try:
        assert client.spin_until(lambda: client.node.count_subscribers("/left/image_rect/compressed") > 0, 60)
        _replay(env, bag)
        diag = _settle(client, frames)
        assert _sets_formed(diag) == frames and client.det3d, diag
        assert 0 < len(client.det3d[-1].detections) <= 3  # top-K; degenerate boxes are dropped
    finally:
        client.close()
        node.stop()


def test_diagnostics_count_sets_as_sets_and_each_problem_kind_is_logged(checkpoint):
    """Three jittered stereo sets under exact sync are 3 lost sets (before: 12, the messages), 3
    unpaired messages per topic; three different bad inputs within 1-2 s give three log lines
    (before: one, a shared throttle); a class the model lacks is warned about and ignored; images
    missing while CameraInfo arrives and a wrong-type publisher are reported."""
    env = node_env()
    node = NodeProcess(env, dict(FAST, model_path=str(checkpoint), class_names=["Car", "Truck"]))
    client = Client(env)
    try:
        assert client.wait_connected(60)
        client.spin(1.0)
        for i in range(3):
            client.publish(stereo_frame(100 + i, jitter_ns=3_000_000))
        client.spin(0.5)
        client.publish(stereo_frame(110))
        assert client.spin_until(lambda: client.det3d, 30)
        assert client.spin_until(lambda: client.last_diag_values().get("frames_dropped_sync") == "3", 5), \
            client.last_diag_values()
        diag = client.last_diag_values()
        assert all(diag[f"messages_unpaired.{s}"] == "3" for s in ("left_image", "left_info", "right_image",
                                                                    "right_info")), diag
        assert diag["frames_dropped"] == str(3 + int(diag["frames_dropped_busy"]))
        n = len(client.det3d)
        for frame in (stereo_frame(120, encoding="yuv422"), stereo_frame(121, right_size=(300, 96)),
                      stereo_frame(122, info_frame="elsewhere")):
            client.publish(frame)
            client.spin(0.3)  # the idle worker takes each (a set arriving while it is busy would replace it)
        client.publish(stereo_frame(123))
        assert client.spin_until(lambda: len(client.det3d) > n, 30)
        assert {d.results[0].hypothesis.class_id for m in client.det3d for d in m.detections} == {"Car"}
        # Two left images lost while their CameraInfo arrives, then a complete frame.
        for i in (130, 131):
            client.publish({k: v for k, v in stereo_frame(i).items() if k != "left_image"})
            client.spin(0.2)
        client.publish(stereo_frame(132))
        assert client.spin_until(lambda: client.last_diag_values().get("images_missing.left") == "2", 15), \
            client.last_diag_values()
        diag = client.last_diag_values()
        assert diag["images_missing.right"] == "0" and "fastdds_shm.xml" in diag["_message"], diag
        # A publisher of the wrong type on an input topic (its own participant: DDS refuses two
        # types for one topic name in one participant).
        import rclpy
        from sensor_msgs.msg import CameraInfo

        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        wrong = rclpy.create_node("wrong_type_publisher", context=ctx)
        try:
            wrong.create_publisher(CameraInfo, "left/image_rect", 1)
            assert client.spin_until(lambda: "bad_input.topic_type" in client.last_diag_values(), 15)
            assert "sensor_msgs/msg/CameraInfo" in client.last_diag_values()["last_error"]
        finally:
            wrong.destroy_node()
            rclpy.shutdown(context=ctx)
    finally:
        client.close()
        out = node.stop()
    for kind in ("image", "size_mismatch", "frame_id_mismatch"):
        assert f"skipping frame: {kind}:" in out, (kind, out[-3000:])
    assert "class_names: Truck not among the model's classes" in out, out[-2000:]
