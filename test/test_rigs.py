"""Stereo rigs (sc_ros.data.rigs) and camera-normalised preprocessing (sc_ros.pipeline.camera_input)."""

import math
import re

import cv2
import numpy as np
import pytest

from sc_ros.data import rigs
from sc_ros.data import scene as S
from sc_ros.data.kitti import KittiObjectDataset, write_sample
from sc_ros.data.kitti_label import format_label_line
from sc_ros.data.render import render_scene
from sc_ros.data.synth import SynthConfig, frame_from_scene, generate_frame, resources
from sc_ros.geometry.box3d import corners
from sc_ros.pipeline.camera_input import InputPlan, plan_input, resample
from sc_ros.pipeline.detector import _unscale

FOCAL = 360.76885  # the shipped model's training focal (KITTI's fx at half size)


def _one_car_scene(rig: rigs.Rig, res, x=1.0, z=14.0, ry=0.4):
    """A single car on the flat ground below ``rig``'s camera (left camera frame)."""
    rng = np.random.default_rng(3)
    h = rig.camera_height or 1.65
    car = S.make_object(rng, "Car", (1.5, 1.7, 4.0), (x, h, z), ry, res.templates, res.bank, 1)
    return S.object_scene(rig.camera(), [car], camera_height=h), rng


def _silhouette_box(ids: np.ndarray, obj_id: int = 1) -> np.ndarray:
    """The pixels' outer edges (pixel-centre convention: pixel i spans i - 0.5 .. i + 0.5)."""
    ys, xs = np.nonzero(ids == obj_id)
    return np.array([xs.min() - 0.5, ys.min() - 0.5, xs.max() + 0.5, ys.max() + 0.5], float)


def test_random_rigs_stay_inside_their_documented_ranges():
    draws = [rigs.frame_rig("random", 5, i) for i in range(2000)]
    sizes = {(r.width, r.height) for r in draws}
    assert sizes == set(rigs.RANDOM_SIZES)
    for r in draws:
        lo, hi = rigs.fx_range(r.width)
        assert rigs.FX_RANGE[0] <= lo <= r.fx <= hi <= rigs.FX_RANGE[1]
        hfov = math.degrees(2 * math.atan(r.width / (2 * r.fx)))
        assert rigs.HFOV_RANGE_DEG[0] - 1e-6 <= hfov <= rigs.HFOV_RANGE_DEG[1] + 1e-6
        assert rigs.BASELINE_RANGE[0] <= r.baseline <= rigs.BASELINE_RANGE[1]
        assert rigs.HEIGHT_RANGE[0] <= r.camera_height <= rigs.HEIGHT_RANGE[1]
        assert abs(r.pitch_deg) <= rigs.PITCH_MAX_DEG
        assert abs(r.cx - (r.width - 1) / 2) <= rigs.PP_MAX * r.width + 1e-9
        assert abs(r.cy - (r.height - 1) / 2) <= rigs.PP_MAX * r.height + 1e-9
        cam = r.camera()
        assert cam.baseline == pytest.approx(r.baseline) and cam.fx == pytest.approx(r.fx)
    # the whole ranges are used, not a corner of them
    fxs, bs = np.array([r.fx for r in draws]), np.array([r.baseline for r in draws])
    assert fxs.min() < 400 and fxs.max() > 1400 and bs.min() < 0.07 and bs.max() > 0.5
    # a pure function of (seed, index)
    assert rigs.frame_rig("random", 5, 17) == draws[17] and rigs.frame_rig("random", 6, 17) != draws[17]
    with pytest.raises(ValueError, match="unknown rig"):
        rigs.frame_rig("stereolabs", 0, 0)


def test_mixed_rigs_are_half_kitti_half_random():
    draws = [rigs.frame_rig("mixed", 5, i) for i in range(600)]
    kitti = [r for r in draws if r == rigs.PRESETS["kitti"]]
    assert 0.44 < len(kitti) / len(draws) < 0.56
    others = [r for r in draws if r.name == "random"]
    assert len(others) + len(kitti) == len(draws) and len({(r.width, r.height) for r in others}) == 6
    assert rigs.frame_rig("mixed", 5, 17) == draws[17]
    frame = generate_frame(5, next(i for i, r in enumerate(draws) if r.name == "kitti"),
                           SynthConfig(rig="mixed", sensor_effects=False))
    assert frame.sample.camera.size == (1242, 375) and frame.sample.camera.fx == pytest.approx(721.5377)


SPEC = "1000x700:fx=640:b=0.2:cx=470.5:cy=362:height=1.9:pitch=2"   # a user's rig: no preset's size


def test_a_rig_spec_is_the_camera_it_names():
    r = rigs.parse_rig(SPEC)
    assert (r.name, r.width, r.height, r.fx, r.baseline, r.cx, r.cy) == (SPEC, 1000, 700, 640.0, 0.2, 470.5, 362.0)
    assert r.mount() == pytest.approx((1.9, math.radians(2.0)))
    cam = r.camera()
    assert cam.size == (1000, 700) and cam.fx == 640.0 and cam.baseline == pytest.approx(0.2)
    assert cam.P_left[0, 2] == 470.5 and cam.P_left[1, 2] == 362.0 and cam.P_right[0, 3] == pytest.approx(-128.0)
    # without a mount the scene draws it; defaults: principal point at the centre
    plain = rigs.parse_rig("640x400:fx=420:b=0.09")
    assert plain.mount() is None and plain.camera().P_left[0, 2] == pytest.approx(319.5)
    assert rigs.parse_rig("hd720_b012") is rigs.PRESETS["hd720_b012"]
    assert rigs.frame_rig(SPEC, 3, 7) == r and rigs.check_rig_name("random") == "random"
    # frames rendered through it follow its size, focal length and mount
    fr = generate_frame(4, 1, SynthConfig(rig=SPEC))
    assert (fr.sample.width, fr.sample.height) == (1000, 700) and fr.sample.camera.fx == pytest.approx(640.0)
    assert fr.scene.ground.height == pytest.approx(1.9)
    up = fr.scene.ground.up                     # camera pitched 2 deg down: "up" leans towards -z
    assert math.degrees(math.atan2(-up[2], -up[1])) == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize("spec, field", [
    ("1280x960:fx=900", "b= missing"), ("1280x960:b=0.2", "fx= missing"),
    ("32x960:fx=900:b=0.2", "size 32x960 outside"), ("1280by960:fx=900:b=0.2", "unknown rig"),
    ("1280x960.5:fx=900:b=0.2", "not WxH in whole pixels"), ("1280x960:fx=20:b=0.2", "focal length fx=20 outside"),
    ("1280x960:fx=900:b=9", "baseline b=9 outside"), ("1280x960:fx=900:b=0.2:height=9:pitch=1", "camera height"),
    ("1280x960:fx=900:b=0.2:height=1:pitch=40", "pitch=40 deg outside"),
    ("1280x960:fx=900:b=0.2:pitch=2", "pitch= needs height="), ("1280x960:fx=900:b=0.2:cy=960", "cy=960 outside"),
    ("1280x960:fx=900:b=0.2:k1=0.1", "field 'k1=0.1' is not one of"), ("1280x960:fx=nan:b=0.2", "not finite"),
    ("1280x960:fx=900:b=x", "b='x' is not a number"), ("1280x960:fx=900:b=0.2:fx=800", "fx= given twice"),
])
def test_a_bad_rig_spec_names_its_field(spec, field):
    with pytest.raises(ValueError, match=re.escape(field)) as e:
        rigs.parse_rig(spec)
    assert f"rig {spec!r}" in str(e.value)          # the message quotes the spec it rejects


@pytest.mark.parametrize("name", sorted(rigs.PRESETS) + [SPEC])
def test_every_preset_writes_calib_files_that_reproduce_the_rendered_projection(name, tmp_path):
    """Frames of every preset rig (and of a rig spec, principal point off centre) written in the
    KITTI layout: the calib file's P2/P3, read back, project the labelled 3D box onto the
    object's rendered silhouette in both images."""
    rig = rigs.parse_rig(name)
    cfg = SynthConfig(rig=name, sensor_effects=False)
    res = resources(2, SynthConfig(width=rig.width, height=rig.height))
    scene, rng = _one_car_scene(rig, res)
    fr = frame_from_scene(scene, rng, res, "000000", cfg)
    assert (fr.sample.width, fr.sample.height) == (rig.width, rig.height)
    write_sample(tmp_path, fr.sample)
    back = KittiObjectDataset(tmp_path, split=None)[0]
    cam = back.camera
    assert np.allclose(cam.P_left, rig.camera().P_left) and np.allclose(cam.P_right, rig.camera().P_right)
    if name != "kitti":
        assert cam.fx == pytest.approx(rig.fx) and cam.baseline == pytest.approx(rig.baseline)
    (lab,) = [lab for lab in back.labels if lab.type == "Car"]
    c = corners(lab.dims[None], lab.location[None], np.array([lab.rotation_y]))[0]
    for side, ids in (("left", fr.left_ids), ("right", fr.right_ids)):
        P = cam.P(side)
        h = c @ P[:, :3].T + P[:, 3]
        uv = h[:, :2] / h[:, 2:3]
        proj = np.concatenate([uv.min(0), uv.max(0)])
        sil = _silhouette_box(ids)
        # the car model fills most of its 3D box: its silhouette lies inside the projected box
        # and touches it within a few pixels at the bottom and the sides
        assert np.all(sil[:2] >= proj[:2] - 1.0) and np.all(sil[2:] <= proj[2:] + 1.0), (side, sil, proj)
        assert abs(sil[3] - proj[3]) < 0.06 * (proj[3] - proj[1]) + 1.5, (side, sil, proj)


def test_preset_frames_follow_the_rig_and_its_mount():
    for name, rig in rigs.PRESETS.items():
        fr = generate_frame(4, 1, SynthConfig(rig=name))
        assert (fr.sample.width, fr.sample.height) == (rig.width, rig.height)
        assert fr.sample.camera.fx == pytest.approx(rig.fx, rel=1e-6)
        if rig.camera_height is not None:
            assert fr.scene.ground.height == pytest.approx(rig.camera_height)
    # random rigs: a rig per frame, each frame's camera and mount its own
    a, b = generate_frame(4, 1, SynthConfig(rig="random")), generate_frame(4, 2, SynthConfig(rig="random"))
    ra, rb = rigs.frame_rig("random", 4, 1), rigs.frame_rig("random", 4, 2)
    assert a.sample.camera.fx == pytest.approx(ra.fx) and b.sample.camera.fx == pytest.approx(rb.fx)
    assert a.scene.ground.height == pytest.approx(ra.camera_height)
    # the KITTI-like default is untouched by the rig option
    assert np.array_equal(generate_frame(4, 1).sample.left, generate_frame(4, 1, SynthConfig()).sample.left)


def test_the_same_scene_through_two_rigs_gives_objects_of_one_network_size():
    """One car seen by two cameras that differ in image size and focal length (1242x375 at
    fx 721.5 and 1920x1080 at fx 1250, the same 14 m away): after camera normalisation the car
    covers the same network pixels (within a pixel)."""
    small = rigs.Rig("a", 1242, 375, 721.5377, 0.54, camera_height=1.65, pitch_deg=0.0)
    large = rigs.Rig("b", 1920, 1080, 1250.0, 0.12, camera_height=1.65, pitch_deg=0.0)
    sizes = []
    for rig in (small, large):
        res = resources(2, SynthConfig(width=rig.width, height=rig.height))
        scene, _ = _one_car_scene(rig, res, x=0.5, z=14.0, ry=0.3)
        ids = render_scene(scene, res.bank).left.ids
        cam = rig.camera()
        plan = plan_input(cam.width, cam.height, cam.fx, cam.fy, FOCAL)
        net_ids = cv2.resize((ids == 1).astype(np.uint8) * 255, plan.content, interpolation=cv2.INTER_AREA)
        box = _silhouette_box((net_ids >= 128).astype(np.int16))
        sizes.append(box[2:] - box[:2])
        assert plan.size[0] % 32 == 0 and plan.size[1] % 32 == 0 and not plan.budget_limited
        # the whole field of view is kept
        assert plan.content == (round(cam.width * FOCAL / cam.fx), round(cam.height * FOCAL / cam.fy))
    assert np.abs(sizes[0] - sizes[1]).max() <= 1.0, sizes


def test_results_map_back_to_native_pixels_exactly():
    """A box drawn in camera pixels, taken to network pixels with the plan's exact scales and
    back with the detector's mapping, is the same box (pixel-centre convention)."""
    for w, h, fx in ((1242, 375, 721.5377), (1280, 720, 700.0), (1920, 1080, 1400.0), (640, 480, 380.0),
                     (640, 480, 300.0)):
        plan = plan_input(w, h, fx, fx, FOCAL)
        box = np.array([[100.25, 40.5, 300.75, 200.0]])
        sx, sy = plan.scale
        net = (box + 0.5) * np.array([sx, sy, sx, sy]) - 0.5
        assert np.allclose(_unscale(net, plan.scale), box, atol=1e-9)
        # the exact factors are those of the resize actually made
        assert plan.content == (round(w * sx), round(h * sy))
        img = np.zeros((h, w, 3), np.uint8)
        img[int(box[0, 1]):int(box[0, 3]), int(box[0, 0]):int(box[0, 2])] = 255
        out = resample(img, plan)
        assert out.shape == (plan.size[1], plan.size[0], 3)
        ys, xs = np.nonzero(out[..., 0] > 127)
        got = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
        want = np.array([int(box[0, 0]) * sx, int(box[0, 1]) * sy, int(box[0, 2]) * sx, int(box[0, 3]) * sy])
        assert np.abs(got - want).max() <= 1.0


def test_the_pixel_budget_scales_large_images_further():
    plan = plan_input(3840, 2160, 1000.0, 1000.0, FOCAL, max_input_pixels=200_000)
    free = plan_input(3840, 2160, 1000.0, 1000.0, FOCAL, max_input_pixels=0)
    assert isinstance(plan, InputPlan) and plan.budget_limited and not free.budget_limited
    assert plan.content[0] * plan.content[1] <= 200_000 < free.content[0] * free.content[1]
    # one factor for both axes: square pixels stay square
    assert plan.scale[0] == pytest.approx(plan.scale[1], rel=5e-3)
    with pytest.raises(ValueError, match="focal"):
        plan_input(640, 480, 0.0, 380.0, FOCAL)


def test_heatmap_peaks_in_the_padding_are_not_detections():
    """Centre-heatmap cells over the black padding are zeroed before the top-K (their boxes would
    map outside the camera image); cells over the image keep their values."""
    import torch

    from sc_ros.pipeline.detector import Preprocessed, _mask_padding

    plan = plan_input(320, 96, 186.0, 186.0, 144.0)  # 248x74 in 256x96
    assert plan.content == (248, 74) and plan.size == (256, 96)
    img = np.zeros((96, 256, 3), np.uint8)
    out = {"hm": torch.ones(2, 3, 24, 64), "wh": torch.ones(2, 2, 24, 64)}
    _mask_padding(out, [Preprocessed(img, img, plan.scale, plan), Preprocessed(img, img, (1.0, 1.0), None)])
    hm = out["hm"].numpy()
    assert hm[0, :, :19, :62].min() == 1.0 and hm[0, :, 19:].max() == 0.0 and hm[0, :, :, 62:].max() == 0.0
    assert hm[1].min() == 1.0 and out["wh"].min() == 1.0  # a fixed-input image and other heads untouched


def test_a_mono_rig_renders_the_luma_of_the_colour_rigs_scenes():
    """``NAME:mono`` / ``SPEC:mono``: the same camera with grey sensors. Its frames are the colour
    rig's frames (same scene, labels, calib) with every pixel's BT.601 luma in all three channels."""
    spec = "800x600:fx=500:b=0.1:height=1.2"
    for base in ("kitti", spec):
        mono = rigs.parse_rig(base + ":mono")
        assert mono.mono and not rigs.parse_rig(base).mono and mono.name == base + ":mono"
        assert np.array_equal(mono.camera().P_right, rigs.parse_rig(base).camera().P_right)
        colour = generate_frame(6, 2, SynthConfig(rig=base)).sample
        grey = generate_frame(6, 2, SynthConfig(rig=base + ":mono")).sample
        assert [format_label_line(lab) for lab in grey.labels] == [format_label_line(lab) for lab in colour.labels]
        for c, g in ((colour.left, grey.left), (colour.right, grey.right)):
            assert np.array_equal(g[..., 0], g[..., 1]) and np.array_equal(g[..., 0], g[..., 2])
            luma = 0.299 * c[..., 0] + 0.587 * c[..., 1] + 0.114 * c[..., 2]
            assert np.abs(g[..., 0] - luma).max() <= 1.0
            assert c.std(axis=2).mean() > 1.0     # the colour view was not grey already
    for bad, msg in (("kitti:mono:mono", "mono given twice"), ("random:mono", "not the draw"),
                     ("800x600:fx=500:mono:b=0.1", "mono must be the last field"), ("mono", "unknown rig")):
        with pytest.raises(ValueError, match=msg):
            rigs.parse_rig(bad)
