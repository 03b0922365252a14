"""The node on an engine backend: the same boxes as on torch for a fixed frame, and every output
paired with its own per-frame timing (``~/timing``, same stamp)."""

import numpy as np
from node_harness import Client, NodeProcess, node_env


def _run_frames(params: dict, frames: list[dict]) -> tuple[list[list], list[dict], str]:
    """Per frame (objects, timing values), and the node output, of frames published one at a
    time (each waits for its output) through a node with ``params``."""
    from diagnostic_msgs.msg import DiagnosticArray

    from msg_adapters.detections import from_detection3d_array

    env = node_env()
    node = NodeProcess(env, dict(diagnostics_period=0.5, **params))
    client = Client(env)
    timing = []
    client.node.create_subscription(DiagnosticArray, "stereo_centernet/timing", timing.append, 10)
    objects, values = [], []
    try:
        assert client.wait_connected(90), node.output()[-2000:]
        for i, frame in enumerate(frames):
            client.publish(frame)
            assert client.spin_until(lambda i=i: len(client.det3d) > i and len(timing) > i, 90), \
                node.output()[-2000:]
            det, tim = client.det3d[i], timing[i]
            assert (tim.header.stamp.sec, tim.header.stamp.nanosec) == (det.header.stamp.sec,
                                                                         det.header.stamp.nanosec)
            assert (det.header.stamp.sec, det.header.stamp.nanosec) == (frame["left_image"].header.stamp.sec,
                                                                         frame["left_image"].header.stamp.nanosec)
            assert tim.header.frame_id == det.header.frame_id
            objects.append(from_detection3d_array(det))
            values.append({kv.key: kv.value for kv in tim.status[0].values})
        return objects, values, node.output()
    finally:
        client.close()
        node.stop()


def _run_node(backend: str, frame: dict) -> tuple[list, dict, str]:
    """(objects, timing values, node output) of one frame through a node with ``backend``, in fp32:
    on a CPU with bf16 units ``auto`` means bf16, and the two engines round bf16 differently
    (centimetres apart after the alignment), so the same-boxes check compares fp32 runs."""
    objects, values, out = _run_frames(dict(backend=backend, precision="fp32"), [frame])
    return objects[0], values[0], out


def _frame(seed: int, index: int, sec: int) -> dict:
    from std_msgs.msg import Header

    from msg_adapters.camera_info import camera_infos_from_stereo
    from msg_adapters.image import array_to_image
    from sc_ros.data.synth import SynthStereoSource

    s = SynthStereoSource(seed=seed, n_frames=index + 1)[index]
    h = Header(frame_id="cam_left")
    h.stamp.sec, h.stamp.nanosec = sec, 8765
    hr = Header(frame_id="cam_right", stamp=h.stamp)
    li, ri = camera_infos_from_stereo(s.camera, h, hr)
    return {"left_info": li, "right_info": ri, "left_image": array_to_image(s.left, "rgb8", h),
            "right_image": array_to_image(s.right, "rgb8", hr)}


def _same_boxes(got: list, want: list) -> None:
    assert [o.cls for o in got] == [o.cls for o in want]
    for a, b in zip(got, want):
        np.testing.assert_allclose(a.location, b.location, atol=0.01)
        np.testing.assert_allclose(a.dims, b.dims, atol=1e-3)
        assert abs(a.rotation_y - b.rotation_y) <= 1e-3 and abs(a.score - b.score) <= 1e-4


def test_pipelined_node_publishes_the_serial_nodes_boxes_frame_by_frame():
    """``pipelined: true`` (three threads) and ``pipelined: false`` (one worker, the default) give the
    same boxes for each of three frames, each output stamped with its own frame; the per-frame
    timing says which ran, and a frame's latency holds its own processing."""
    frames = [_frame(4711, i, 5000 + i) for i in range(3)]
    want, t_serial, _ = _run_frames(dict(backend="torch", pipelined=False), frames)
    got, t_piped, _ = _run_frames(dict(backend="torch", pipelined=True), frames)
    assert sum(len(w) for w in want) >= 4
    for g, w in zip(got, want):
        _same_boxes(g, w)
    assert {t["pipelined"] for t in t_serial} == {"false"} and {t["pipelined"] for t in t_piped} == {"true"}
    for t in t_serial + t_piped:
        assert 0 < float(t["pipeline_ms"]) <= float(t["processing_ms"]) <= float(t["latency_ms"])
        # detections_3d goes out inside the frame's processing; the wait before it is its own key
        assert float(t["pipeline_ms"]) <= float(t["publish_ms"]) <= float(t["latency_ms"])
        assert float(t["queue_ms"]) >= 0


def test_openvino_node_publishes_the_torch_boxes_with_per_frame_timing():
    frame = _frame(4711, 0, 4321)
    want, t_torch, _ = _run_node("torch", frame)
    got, t_ov, out = _run_node("openvino", frame)
    assert "inference backend openvino" in out  # the choice is logged at start
    assert t_torch["backend"].startswith("torch") and t_ov["backend"].startswith("openvino")
    for t in (t_torch, t_ov):
        pipeline, processing = float(t["pipeline_ms"]), float(t["processing_ms"])
        assert 0 < float(t["network_ms"]) <= pipeline <= processing
    assert len(want) >= 2
    _same_boxes(got, want)
