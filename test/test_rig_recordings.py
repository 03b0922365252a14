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


def test_make_demo_records_a_rig_given_by_its_spec(tmp_path, capsys):
    """``bag make-demo --rig SPEC``: the recording's images and CameraInfo are the spec's camera
    (size, K, the right P's -fx*b); a bad spec is an argument error naming its field."""
    from sc_ros.cli import main

    spec = "800x600:fx=500:b=0.1:cx=390:cy=310:height=0.6"
    assert main(["bag", "make-demo", str(tmp_path / "own"), "--frames", "2", "--seed", "5", "--rig", spec]) == 0
    with open(next((tmp_path / "own").glob("*.mcap")), "rb") as fh:
        msgs = [(c.topic, d) for _s, c, _m, d in make_reader(fh, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages()]
    left = [d for t, d in msgs if t == PRESETS["default"]["left_info"]]
    right = [d for t, d in msgs if t == PRESETS["default"]["right_info"]]
    assert len(left) == len(right) == 2
    assert (left[0].width, left[0].height) == (800, 600)
    assert list(left[0].k) == [500.0, 0.0, 390.0, 0.0, 500.0, 310.0, 0.0, 0.0, 1.0]
    assert abs(right[0].p[3] - (-500.0 * 0.1)) < 1e-9 and right[0].p[2] == 390.0
    capsys.readouterr()
    assert main(["bag", "make-demo", str(tmp_path / "bad"), "--frames", "1", "--seed", "5",
                 "--rig", "800x600:fx=500:b=0.1:skew=1"]) == 2
    assert "field 'skew=1' is not one of" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_a_mono_rig_records_mono8_and_bag_process_finds_its_cars(tmp_path):
    """``bag make-demo --rig kitti:mono``: the images are mono8 (what a grey rig's driver
    publishes), and ``bag process`` with the shipped model finds the recording's cars in them."""
    bag = make_demo(str(tmp_path / "mono"), frames=3, seed=31, rig="kitti:mono")
    with open(next((tmp_path / "mono").glob("*.mcap")), "rb") as fh:
        imgs = [d for _s, c, _m, d in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
                if c.topic in (PRESETS["default"]["left_image"], PRESETS["default"]["right_image"])]
    assert len(imgs) == 6 and {m.encoding for m in imgs} == {"mono8"}
    assert {(m.width, m.height, m.step) for m in imgs} == {(1242, 375, 1242)}
    det = StereoDetector(default_model_path(), precision="fp32")
    summary = process(str(bag), str(tmp_path / "out"), det, BagSettings(dict(PRESETS["default"])))
    assert summary["frames"] == 3 and summary["detections"] > 0
    score = score_against_ground_truth(str(bag), str(tmp_path / "out"))
    assert score["matched_cars"] >= 2 and score["median_depth_error_m"] < 2.0, score
