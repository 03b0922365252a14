"""``sc-ros bag process`` / ``replay`` end to end: real bag files, real decoders, real signals, real DDS."""

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from executables import find_executable
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from node_harness import Client, NodeProcess, make_checkpoint, node_env
from test_bag_io import write_stereo_bag

from sc_ros.bag.io import BagReader
from sc_ros.bag.tools import BagSettings, process
from sc_ros.bag.topics import OUT_DET3D, OUT_MARKERS, PRESETS
from sc_ros.pipeline.detector import StereoDetector

SC_ROS = find_executable("sc-ros")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return make_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.pt")


@pytest.fixture(scope="module")
def detector(checkpoint):
    return StereoDetector(checkpoint, precision="fp32", score_threshold=0.0, max_detections=4)


def _read_independently(bag_dir: Path) -> dict[str, list]:
    """Decode every message of the output with mcap + mcap-ros2-support (not rosbags)."""
    out: dict[str, list] = {}
    with open(next(bag_dir.glob("*.mcap")), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def test_process_writes_detections_readable_by_independent_decoders(tmp_path, detector):
    bag = write_stereo_bag(tmp_path / "in", frames=5, w=96, h=32)
    summary = process(str(bag), str(tmp_path / "out"), detector, BagSettings(dict(PRESETS["default"])))
    assert summary["frames"] == 5 and summary["detections"] > 0 and not summary["interrupted"]
    got = _read_independently(tmp_path / "out")
    assert len(got[OUT_DET3D]) == 5 and len(got[OUT_MARKERS]) == 5
    inputs = [m for _, m in got["/left/image_rect"]]
    assert len(inputs) == 5 and len(got["/right/camera_info"]) == 5  # inputs copied
    for (_, det), img in zip(got[OUT_DET3D], inputs):
        assert (det.header.stamp.sec, det.header.stamp.nanosec) == (img.header.stamp.sec, img.header.stamp.nanosec)
        assert det.header.frame_id == img.header.frame_id == "left_optical"
        # (random weights: a frame's garbage boxes may all fail the solve's validity checks)
        assert len(det.detections) <= 4 and all(d.results[0].hypothesis.class_id for d in det.detections)
    assert sum(len(d.detections) for _, d in got[OUT_DET3D]) == summary["detections"]
    assert got[OUT_MARKERS][0][1].markers[0].action == 3
    with BagReader(tmp_path / "out") as r:  # and rosbags agrees
        assert r.topics[OUT_DET3D].count == 5


def test_no_copy_inputs_and_existing_output(tmp_path, detector):
    bag = write_stereo_bag(tmp_path / "in", frames=2, w=96, h=32)
    process(str(bag), str(tmp_path / "out"), detector, BagSettings(dict(PRESETS["default"])), copy_inputs=False)
    assert set(_read_independently(tmp_path / "out")) == {OUT_DET3D, OUT_MARKERS, "/stereo_centernet/detections_2d"}
    res = subprocess.run([SC_ROS, "bag", "process", str(bag), str(tmp_path / "out")], capture_output=True, text=True)
    assert res.returncode == 2 and "exists already" in res.stderr


def test_unreadable_input_writes_nothing(tmp_path, checkpoint):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00" * 1000)
    res = subprocess.run([SC_ROS, "bag", "process", str(junk), str(tmp_path / "out"), "--checkpoint",
                          str(checkpoint)], capture_output=True, text=True)
    assert res.returncode == 2 and "not a readable rosbag2" in res.stderr
    assert not (tmp_path / "out").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["junk.mcap"]


def test_truncated_input_is_processed_as_far_as_it_goes(tmp_path, detector):
    bag = write_stereo_bag(tmp_path / "in", frames=8, w=96, h=32)
    data = next(bag.glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    s = process(str(cut), str(tmp_path / "out"), detector, BagSettings(dict(PRESETS["default"])))
    assert 1 <= s["frames"] < 8 and s["recovered"] and any("cut off" in x for x in s["skipped"])
    assert len(_read_independently(tmp_path / "out")[OUT_DET3D]) == s["frames"]


def test_sigint_leaves_a_finalised_bag(tmp_path, checkpoint):
    bag = write_stereo_bag(tmp_path / "in", frames=150, w=320, h=96)
    out = tmp_path / "out"
    proc = subprocess.Popen([SC_ROS, "bag", "process", str(bag), str(out), "--checkpoint", str(checkpoint),
                             "--json", str(tmp_path / "s.json")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    # Wait until it is really processing (the temporary output exists), then interrupt.
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(p.name.startswith(".out.") for p in tmp_path.iterdir()):
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    summary = json.loads((tmp_path / "s.json").read_text())
    assert proc.returncode == 130 and "interrupted" in err
    assert 0 < summary["frames"] < 150
    got = _read_independently(out)
    assert len(got[OUT_DET3D]) == summary["frames"]
    assert not any(p.name.startswith(".out.") for p in tmp_path.iterdir())  # no temporary left behind


@pytest.mark.parametrize("rate", [1.0, 4.0])
def test_replay_into_a_running_node(tmp_path, checkpoint, rate):
    """Every stereo set of the bag reaches the node: each is either detected on or, when it
    arrives while the worker is busy, superseded and counted as dropped (the node's latency
    policy; how often depends on the CPU's load, so it is not asserted); none is lost by the
    synchroniser, and the bag side publishes everything."""
    frames = 8
    bag = write_stereo_bag(tmp_path / "in", frames=frames, w=320, h=96)
    env = node_env()
    node = NodeProcess(env, dict(model_path=str(checkpoint), score_threshold=0.0, max_detections=3,
                                 dense_alignment="none", diagnostics_period=0.3))
    client = Client(env)
    try:
        assert client.spin_until(lambda: "stereo_centernet" in client.node.get_node_names(), 60)
        res = subprocess.run([SC_ROS, "bag", "replay", str(bag), "--rate", str(rate), "--wait-subscribers", "30"],
                             env=env, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        assert "/left/image_rect=8" in res.stdout and "/right/camera_info=8" in res.stdout
        client.spin_until(lambda: len(client.det3d) >= frames, 20)
        client.spin(1.0)
        diag = client.last_diag_values()
        got = len(client.det3d)
        dropped = int(diag.get("frames_dropped", 0))
        assert got >= 1 and got + dropped >= frames, (got, diag)
        assert int(diag.get("frames_dropped_sync", -1)) == 0, diag
    finally:
        client.close()
        node.stop()


def test_process_takes_sync_and_detector_parameters_from_a_params_file(tmp_path, checkpoint):
    """``--params``: the node's params file drives the bag tool (model path, thresholds); a value
    the node would reject is rejected here too, naming the file, before anything is written."""
    bag = write_stereo_bag(tmp_path / "in", frames=3, w=96, h=32)

    def run(name: str, params: dict):
        pf = tmp_path / f"{name}.yaml"
        pf.write_text(json.dumps({"stereo_centernet": {"ros__parameters": params}}))  # JSON is YAML
        res = subprocess.run([SC_ROS, "bag", "process", str(bag), str(tmp_path / name), "--params", str(pf),
                              "--json", str(tmp_path / f"{name}.json")], capture_output=True, text=True, timeout=120)
        return res, pf

    common = dict(model_path=str(checkpoint), max_detections=2, dense_alignment="none")
    res, _ = run("open", dict(common, score_threshold=0.0))
    assert res.returncode == 0, res.stderr
    open_summary = json.loads((tmp_path / "open.json").read_text())
    # max_detections=2 per frame (random peaks in the padding give degenerate boxes, dropped)
    assert open_summary["frames"] == 3 and 0 < open_summary["detections"] <= 6
    res, _ = run("closed", dict(common, score_threshold=1.0))
    assert res.returncode == 0, res.stderr
    closed = _read_independently(tmp_path / "closed")
    assert len(closed[OUT_DET3D]) == 3 and all(len(m.detections) == 0 for _, m in closed[OUT_DET3D])
    res, pf = run("bad", dict(common, score_threshold=2.0))
    assert res.returncode == 2 and str(pf) in res.stderr and "score_threshold" in res.stderr
    assert not (tmp_path / "bad").exists()


def test_replay_publishes_clock_from_the_recording(tmp_path):
    """``--clock``: /clock carries the recording's log times, in order, one per message."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock

    frames = 4
    bag = write_stereo_bag(tmp_path / "in", frames=frames, w=64, h=24)
    with BagReader(bag) as r:
        log_times = [m.log_time for m in r.messages()]
    env = node_env()
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION"):
        if k in env:
            os.environ[k] = env[k]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("sc_ros_clock_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got = []
    node.create_subscription(Clock, "/clock", lambda m: got.append(m.clock.sec * 10**9 + m.clock.nanosec), 100)
    try:
        proc = subprocess.Popen([SC_ROS, "bag", "replay", str(bag), "--clock", "--rate", "2",
                                 "--wait-subscribers", "30"], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 90
        while proc.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert len(log_times) == 4 * frames and log_times[0] == 1_700_000_000_000_000_000
    assert got == log_times, (len(got), len(log_times), out)
