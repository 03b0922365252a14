"""A recording from a non-KITTI rig (1280x720, fx 700 px, baseline 0.12 m) through ``sc-ros bag
process`` with the shipped model: detections carry the recording's image frame and stamps, and
they lie on the recording's cars (native pixels and metres, not the network's)."""

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from sc_ros.bag.demo_recording import make_demo, score_against_ground_truth
from sc_ros.bag.tools import BagSettings, process
from sc_ros.bag.topics import OUT_DET3D, PRESETS
from sc_ros.pipeline.detector import StereoDetector, default_model_path


def test_bag_process_accepts_a_1280x720_rig_and_publishes_in_its_frame(tmp_path):
    bag = make_demo(str(tmp_path / "hd720"), frames=3, seed=31, rig="hd720_b012")
    det = StereoDetector(default_model_path(), precision="fp32")
    summary = process(str(bag), str(tmp_path / "out"), det, BagSettings(dict(PRESETS["default"])))
    assert summary["frames"] == 3 and summary["detections"] > 0
    assert det.last_input.size == (672, 384) and not det.last_input.budget_limited
    with open(next((tmp_path / "out").glob("*.mcap")), "rb") as fh:
        msgs = [(c.topic, d) for _s, c, _m, d in make_reader(fh, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages()]
    dets = [d for t, d in msgs if t == OUT_DET3D]
    imgs = [d for t, d in msgs if t == PRESETS["default"]["left_image"]]
    assert len(dets) == 3 and (imgs[0].width, imgs[0].height) == (1280, 720)
    for d, img in zip(dets, imgs):
        assert d.header.frame_id == img.header.frame_id == "stereo_left_optical"
        assert (d.header.stamp.sec, d.header.stamp.nanosec) == (img.header.stamp.sec, img.header.stamp.nanosec)
    score = score_against_ground_truth(str(bag), str(tmp_path / "out"))
    # cars found where the recording's ground truth has them (BEV overlap), depth in metres
    assert score["matched_cars"] >= 2 and score["median_depth_error_m"] < 2.0, score
