"""The node with the shipped model on a non-KITTI rig (1280x720, fx 700 px, baseline 0.12 m), over
real DDS: boxes in the pair's own frame on its cars; the pixel budget is logged once and reported."""

import numpy as np
from node_harness import Client, NodeProcess, node_env


def _pair(sample, stamp_s: int):
    from std_msgs.msg import Header

    from msg_adapters.camera_info import camera_infos_from_stereo
    from msg_adapters.image import array_to_image

    h = Header(frame_id="zed_left_optical")
    h.stamp.sec = stamp_s
    hr = Header(frame_id="zed_right_optical", stamp=h.stamp)
    li, ri = camera_infos_from_stereo(sample.camera, h, hr)
    return {"left_info": li, "right_info": ri, "left_image": array_to_image(sample.left, "rgb8", h),
            "right_image": array_to_image(sample.right, "rgb8", hr)}


def test_node_accepts_a_1280x720_pair_and_reports_the_pixel_budget():
    from msg_adapters.detections import from_detection3d_array
    from sc_ros.data.synth import SynthConfig, generate_frame
    from sc_ros.geometry.iou import iou_bev

    s = generate_frame(31, 0, SynthConfig(rig="hd720_b012")).sample
    assert (s.width, s.height) == (1280, 720)
    gt = [lab for lab in s.labels if lab.type == "Car" and lab.occluded <= 1 and lab.location[2] < 30]
    assert gt
    env = node_env()
    node = NodeProcess(env, {"diagnostics_period": 0.3, "tracking": False})  # the shipped model
    client = Client(env)
    try:
        assert client.wait_connected(60), node.output()[-2000:]
        client.publish(_pair(s, 100))
        assert client.spin_until(lambda: client.det3d, 90), node.output()[-2000:]
        msg = client.det3d[-1]
        assert msg.header.frame_id == "zed_left_optical" and msg.header.stamp.sec == 100
        cars = [o for o in from_detection3d_array(msg) if o.cls == "Car"]
        assert cars
        ov = iou_bev(np.array([[*g.location, *g.dims, g.rotation_y] for g in gt]),
                     np.array([[*o.location, *o.dims, o.rotation_y] for o in cars]))
        assert ov.max() >= 0.3, ov
        assert client.spin_until(lambda: client.last_diag_values().get("network_input"), 10)
        d = client.last_diag_values()
        assert d["network_input"].startswith("672x384") and d["input_budget_limited"] == "false"
        assert d.get("engine_fallback_frames", "0") == "0"  # one camera size: its engine runs every frame
        # a budget below the focal-normalised 660x371: scaled further, said once in the log
        assert client.set_params("/stereo_centernet", max_input_pixels=100000)[0].successful
        for k in range(2):
            n = len(client.det3d)
            client.publish(_pair(s, 101 + k))
            assert client.spin_until(lambda n=n: len(client.det3d) > n, 90), node.output()[-2000:]
        assert client.spin_until(lambda: client.last_diag_values().get("input_budget_limited") == "true", 10)
    finally:
        client.close()
        out = node.stop()
    assert out.count("to fit max_input_pixels 100000") == 1, out[-3000:]
