"""The node on an engine backend: the same boxes as on torch for a fixed frame, and every output
paired with its own per-frame timing (``~/timing``, same stamp)."""

import numpy as np
from node_harness import Client, NodeProcess, node_env


def _run_node(backend: str, frame: dict) -> tuple[list, dict, str]:
    """(objects, timing values, node output) of one frame through a node with ``backend``."""
    from diagnostic_msgs.msg import DiagnosticArray

    from msg_adapters.detections import from_detection3d_array

    env = node_env()
    node = NodeProcess(env, dict(backend=backend, diagnostics_period=0.5))
    client = Client(env)
    timing = []
    client.node.create_subscription(DiagnosticArray, "stereo_centernet/timing", timing.append, 10)
    try:
        assert client.wait_connected(90), node.output()[-2000:]
        client.publish(frame)
        assert client.spin_until(lambda: client.det3d and timing, 90), node.output()[-2000:]
        det, tim = client.det3d[-1], timing[-1]
        assert (tim.header.stamp.sec, tim.header.stamp.nanosec) == (det.header.stamp.sec, det.header.stamp.nanosec)
        assert tim.header.frame_id == det.header.frame_id
        values = {kv.key: kv.value for kv in tim.status[0].values}
        return from_detection3d_array(det), values, node.output()
    finally:
        client.close()
        node.stop()


def test_openvino_node_publishes_the_torch_boxes_with_per_frame_timing():
    from std_msgs.msg import Header

    from msg_adapters.camera_info import camera_infos_from_stereo
    from msg_adapters.image import array_to_image
    from sc_ros.data.synth import SynthStereoSource

    s = SynthStereoSource(seed=4711, n_frames=1)[0]
    h = Header(frame_id="cam_left")
    h.stamp.sec, h.stamp.nanosec = 4321, 8765
    hr = Header(frame_id="cam_right", stamp=h.stamp)
    li, ri = camera_infos_from_stereo(s.camera, h, hr)
    frame = {"left_info": li, "right_info": ri, "left_image": array_to_image(s.left, "rgb8", h),
             "right_image": array_to_image(s.right, "rgb8", hr)}
    want, t_torch, _ = _run_node("torch", frame)
    got, t_ov, out = _run_node("openvino", frame)
    assert "inference backend openvino" in out  # the choice is logged at start
    assert t_torch["backend"].startswith("torch") and t_ov["backend"].startswith("openvino")
    for t in (t_torch, t_ov):
        pipeline, processing = float(t["pipeline_ms"]), float(t["processing_ms"])
        assert 0 < float(t["network_ms"]) <= pipeline <= processing
    assert len(want) >= 2 and [o.cls for o in got] == [o.cls for o in want]
    for a, b in zip(got, want):
        np.testing.assert_allclose(a.location, b.location, atol=0.01)
        np.testing.assert_allclose(a.dims, b.dims, atol=1e-3)
        assert abs(a.rotation_y - b.rotation_y) <= 1e-3 and abs(a.score - b.score) <= 1e-4
