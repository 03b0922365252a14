"""The node in its own process, driven over real DDS on localhost by a client in this process."""

import math
import time

import numpy as np
import pytest
from node_harness import Client, NodeProcess, make_checkpoint, node_env, stereo_frame

from sc_ros.geometry.camera import StereoCamera, kitti_like_camera

BASE = dict(score_threshold=0.0, max_detections=5, dense_alignment="screened", camera_info_timeout=0.5,
            diagnostics_period=0.3)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return make_checkpoint(tmp_path_factory.mktemp("ckpt") / "random.pt")


@pytest.fixture(scope="module")
def fault_node(checkpoint):
    """One real node (fault-injecting detector) shared by the tests of this module."""
    env = node_env()
    node = NodeProcess(env, dict(BASE, model_path=str(checkpoint)), flavour="fault")
    client = Client(env)
    assert client.wait_connected(60), node.stop()
    yield node, client
    client.close()
    node.stop()


def _send_and_wait(client, frame, n_before, timeout=15.0):
    client.publish(frame)
    return client.spin_until(lambda: len(client.det3d) > n_before, timeout)


def test_detections_carry_the_input_header_and_markers_start_with_deleteall(fault_node):
    node, client = fault_node
    f = stereo_frame(1)
    n = len(client.det3d)
    assert _send_and_wait(client, f, n), node.output()[-3000:]
    msg = client.det3d[-1]
    assert msg.header.stamp == f["left_image"].header.stamp and msg.header.frame_id == "left_optical"
    # score_threshold 0 -> top-K, less the random peaks whose boxes lie in the padding (outside
    # the image: degenerate boxes, dropped by the solve's measurement checks)
    assert 0 < len(msg.detections) <= 5
    for d in msg.detections:
        assert d.results[0].hypothesis.class_id in ("Car", "Pedestrian", "Cyclist")
        assert all(math.isfinite(v) for v in (d.bbox.center.position.x, d.bbox.center.position.z))
    assert client.spin_until(lambda: client.markers and client.det2d and client.label_info, 5)
    assert client.markers[-1].markers[0].action == 3  # DELETEALL
    assert client.markers[-1].markers[1].header.stamp == f["left_image"].header.stamp
    assert [c.class_name for c in client.label_info[-1].class_map] == ["Car", "Pedestrian", "Cyclist"]


def test_exact_sync_rejects_jittered_stamps(fault_node):
    node, client = fault_node
    n = len(client.det3d)
    for i in range(3):
        client.publish(stereo_frame(100 + i, jitter_ns=3_000_000))
    client.spin(2.0)
    assert len(client.det3d) == n
    assert _send_and_wait(client, stereo_frame(110), n)  # a good frame still goes through


def test_live_score_threshold_and_rejected_values(fault_node):
    node, client = fault_node
    res = client.set_params("/stereo_centernet", dense_alignment="sometimes")
    assert not res[0].successful and "one of" in res[0].reason
    res = client.set_params("/stereo_centernet", score_threshold=1.5)
    assert not res[0].successful
    res = client.set_params("/stereo_centernet", score_threshold=1.0)
    assert res[0].successful
    n = len(client.det3d)
    assert _send_and_wait(client, stereo_frame(200), n)
    assert len(client.det3d[-1].detections) == 0
    assert client.set_params("/stereo_centernet", score_threshold=0.0)[0].successful
    n = len(client.det3d)
    assert _send_and_wait(client, stereo_frame(201), n)
    assert 0 < len(client.det3d[-1].detections) <= 5


def _bad_frames():
    cam = kitti_like_camera().scaled(320 / 1242, 96 / 375, 320, 96)
    pr = cam.P_right.copy()
    pr[1, 1] *= 1.05
    not_rectified = StereoCamera(cam.P_left, pr, 320, 96)
    pr2 = cam.P_right.copy()
    pr2[0, 3] = cam.P_left[0, 3] + 10.0
    neg_baseline = StereoCamera(cam.P_left, pr2, 320, 96)
    nan = stereo_frame(308)
    nan["left_info"].p[0] = float("nan")
    return [
        ("image", stereo_frame(300, encoding="yuv422")),
        ("size_mismatch", stereo_frame(302, right_size=(300, 96))),
        ("camera_info", stereo_frame(304, camera=not_rectified)),
        ("camera_info", stereo_frame(306, camera=neg_baseline)),
        ("camera_info", nan),
        ("frame_id_mismatch", stereo_frame(310, info_frame="some_other_frame")),
        ("pipeline_exception", stereo_frame(312, marker=True)),
    ]


def test_every_bad_input_is_survived_and_counted(fault_node):
    node, client = fault_node
    expected = {}
    for i, (kind, frame) in enumerate(_bad_frames()):
        n = len(client.det3d)
        client.publish(frame)
        client.spin(0.3)
        assert len(client.det3d) == n, kind  # the bad frame produced nothing
        expected[kind] = expected.get(kind, 0) + 1
        # Stamps increase through the sequence: a good frame right after each bad one.
        assert _send_and_wait(client, stereo_frame(301 + 2 * i), n), f"node died after {kind}: {node.output()[-2000:]}"
    assert node.proc.poll() is None
    ok = client.spin_until(lambda: all(int(client.last_diag_values().get(f"bad_input.{k}", 0)) >= v
                                       for k, v in expected.items()), 5)
    diag = client.last_diag_values()
    got = {k: v for k, v in diag.items() if k.startswith("bad")}
    assert ok, f"{expected} vs {got}"
    assert diag["_level"] in (b"\x01", 1, b"\x02", 2) and diag["last_error"]
    assert "skipping frame" in node.output()


def test_camera_info_missing_is_reported(fault_node):
    node, client = fault_node
    for i in range(15):
        f = stereo_frame(500 + i)
        client.pub["left_image"].publish(f["left_image"])
        client.pub["right_image"].publish(f["right_image"])
        client.spin(0.1)
    assert client.spin_until(lambda: int(client.last_diag_values().get("bad_input.camera_info_missing", 0)) > 0, 5)
    assert node.proc.poll() is None


def test_bad_model_path_or_device_fails_fast(checkpoint):
    env = node_env()
    t0 = time.monotonic()
    node = NodeProcess(env, dict(model_path="/nonexistent/model.pt"))
    rc = node.proc.wait(timeout=60)
    out = node.output()
    assert rc != 0 and "/nonexistent/model.pt" in out and time.monotonic() - t0 < 60
    node = NodeProcess(env, dict(model_path=str(checkpoint), device="cuda:3"))
    rc = node.proc.wait(timeout=60)
    assert rc != 0 and "cuda:3" in node.output()


def test_debug_image_is_rendered_for_a_subscriber(fault_node):
    from sensor_msgs.msg import Image

    node, client = fault_node
    got = []
    sub = client.node.create_subscription(Image, "stereo_centernet/debug_image", got.append, 5)
    try:
        assert client.spin_until(lambda: client.node.count_subscribers("/stereo_centernet/debug_image") > 0, 10)
        client.spin(0.5)
        f = stereo_frame(900)
        client.publish(f)
        assert client.spin_until(lambda: got, 15), node.output()[-2000:]
        img = got[-1]
        assert img.header.stamp == f["left_image"].header.stamp and (img.width, img.height) == (320, 96)
        assert img.encoding == "rgb8" and bytes(img.data) != bytes(f["left_image"].data)  # boxes drawn on it
    finally:
        client.node.destroy_subscription(sub)


def test_approximate_sync_pairs_jittered_stamps(checkpoint):
    env = node_env()
    node = NodeProcess(env, dict(BASE, model_path=str(checkpoint), approximate_sync=True,
                                 approximate_sync_tolerance_seconds=0.01))
    client = Client(env)
    try:
        assert client.wait_connected(60)
        for i in range(4):  # one set at a time: a set sent while the node is busy would be dropped
            client.publish(stereo_frame(600 + i, jitter_ns=3_000_000))
            assert client.spin_until(lambda i=i: len(client.det3d) > i, 60), node.output()[-2000:]
        stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in client.det3d]
        # every set paired, each output stamped with its left image
        assert stamps == [divmod(1_700_000_000_000_000_000 + (600 + i) * 100_000_000, 1_000_000_000)
                          for i in range(4)]
    finally:
        client.close()
        node.stop()


def test_flooding_keeps_latency_bounded_and_counts_drops(tmp_path):
    """Input at ~30 Hz into a model that takes far longer per frame: the node processes the
    newest set, drops the rest, and latency does not grow over the run."""
    ckpt = make_checkpoint(tmp_path / "big.pt", width=1280, height=384)
    env = node_env()
    node = NodeProcess(env, dict(BASE, model_path=str(ckpt), dense_alignment="none"))
    client = Client(env)
    try:
        assert client.wait_connected(60)
        sent = {}
        # At least 6 s of input, and on until 4 outputs are out (a loaded machine takes longer per frame).
        t0 = time.monotonic()
        seq = 700
        while time.monotonic() < t0 + 6.0 or (len(client.det3d) < 4 and time.monotonic() < t0 + 120.0):
            now = time.time_ns()
            f = stereo_frame(seq, 1280, 384, stamp_ns=now)
            sent[now] = seq
            client.publish(f)
            client.spin(0.033)
            seq += 1
        client.spin_until(lambda: False, 3.0)
        lat = [(t - (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)) / 1e9
               for m, t in zip(client.det3d, client.det3d_times)]
        assert len(lat) >= 3, (client.last_diag_values(), node.output()[-2000:])
        diag = client.last_diag_values()
        proc_s = float(diag["processing_ms_mean"]) / 1e3
        assert int(diag["frames_dropped_busy"]) + int(diag["frames_dropped_sync"]) > 0
        assert len(sent) > 2 * len(lat)  # most input was dropped, not queued
        # Bounded: the last frames are no later than the first ones plus a couple of frame times.
        assert np.median(lat[-3:]) < np.median(lat[:3]) + 3 * proc_s + 0.5, (lat, proc_s)
        assert max(lat) < 4 * proc_s + 1.0, (lat, proc_s)
    finally:
        client.close()
        node.stop()


def test_lifecycle_transitions_load_and_free_the_model(checkpoint):
    from lifecycle_msgs.msg import Transition

    env = node_env()
    node = NodeProcess(env, dict(BASE, model_path=str(checkpoint)), flavour="lifecycle")
    client = Client(env)
    try:
        assert client.spin_until(lambda: client.node.count_publishers("/rosout") >= 0 and
                                 "stereo_centernet" in client.node.get_node_names(), 60)
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_CONFIGURE)
        assert client.spin_until(lambda: "model loaded" in node.output(), 10)
        client.spin(0.5)
        client.publish(stereo_frame(800))
        client.spin(1.0)
        assert not client.det3d  # configured but inactive: nothing processed
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_ACTIVATE)
        assert client.wait_connected(30)
        assert _send_and_wait(client, stereo_frame(801), 0)
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_DEACTIVATE)
        n = len(client.det3d)
        client.publish(stereo_frame(802))
        client.spin(1.0)
        assert len(client.det3d) == n
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_CLEANUP)
        assert client.spin_until(lambda: "model freed" in node.output(), 10)
    finally:
        client.close()
        node.stop()


def test_shipped_model_gives_sensible_boxes_through_the_node():
    """A rendered KITTI-size stereo frame through the node with the shipped model: the published
    3D boxes lie on the ground-truth cars (BEV overlap), in the left camera frame."""
    from std_msgs.msg import Header

    from msg_adapters.camera_info import camera_infos_from_stereo
    from msg_adapters.detections import from_detection3d_array
    from msg_adapters.image import array_to_image
    from sc_ros.data.synth import SynthStereoSource
    from sc_ros.geometry.iou import iou_bev

    s = SynthStereoSource(seed=4711, n_frames=1)[0]
    gt = [lab for lab in s.labels if lab.type == "Car" and lab.occluded <= 1 and lab.bbox[3] - lab.bbox[1] >= 25]
    assert len(gt) >= 2
    env = node_env()
    # The shipped params file as is (default model_path: the model in models/).
    node = NodeProcess(env, {}, extra_args=["--params-file", "config/stereo_centernet.yaml"])
    client = Client(env)
    try:
        assert client.wait_connected(60), node.output()[-2000:]
        h = Header(frame_id="cam_left")
        h.stamp.sec, h.stamp.nanosec = 1234, 5678
        hr = Header(frame_id="cam_right", stamp=h.stamp)
        li, ri = camera_infos_from_stereo(s.camera, h, hr)
        client.publish({"left_info": li, "right_info": ri, "left_image": array_to_image(s.left, "rgb8", h),
                        "right_image": array_to_image(s.right, "rgb8", hr)})
        assert client.spin_until(lambda: client.det3d, 60), node.output()[-2000:]
        msg = client.det3d[-1]
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (1234, 5678, "cam_left")
        objs = [o for o in from_detection3d_array(msg) if o.cls == "Car"]
        assert objs
        ov = iou_bev(np.array([[*g.location, *g.dims, g.rotation_y] for g in gt]),
                     np.array([[*o.location, *o.dims, o.rotation_y] for o in objs]))
        assert (ov.max(axis=1) >= 0.3).mean() >= 0.5, ov.max(axis=1)
        assert all(1.0 < o.dims[0] < 2.5 and 2.5 < o.dims[2] < 6.0 for o in objs)  # car-sized
    finally:
        client.close()
        node.stop()
