"""The whole pipeline with the shipped model on rendered synthetic frames (a seed never trained on)."""

import numpy as np
import pytest

from sc_ros.data.synth import SynthStereoSource
from sc_ros.geometry.camera import kitti_like_camera
from sc_ros.geometry.iou import iou_2d, iou_bev
from sc_ros.pipeline.detector import (
    ALIGN_PIXEL_BUDGET,
    DEPTH_CONFIDENCE,
    StereoDetector,
    default_model_path,
    depth_confidence,
)

SEED = 31337  # the shipped model was trained on seeds 0 and 2-5, validated on seeds 1 and 6
FRAMES = 6
# Thresholds the shipped model clears with margin (measured: see models/README.md).
MIN_RECALL, MIN_PRECISION = 0.5, 0.6


@pytest.fixture(scope="module")
def detector():
    return StereoDetector(default_model_path(), precision="fp32")


@pytest.fixture(scope="module")
def frames():
    src = SynthStereoSource(seed=SEED, n_frames=FRAMES)
    return [src[i] for i in range(FRAMES)]


def _box3d(objs):
    return np.array([[*o.location, *o.dims, o.rotation_y] for o in objs]).reshape(-1, 7)


def _easy_cars(labels):
    return [lab for lab in labels if lab.type == "Car" and lab.occluded <= 1 and lab.truncated <= 0.3
            and lab.bbox[3] - lab.bbox[1] >= 25]


def test_finds_the_cars(detector, frames):
    """Recall over unoccluded, untruncated cars >= 25 px tall (BEV IoU >= 0.5 and 2D IoU >= 0.7);
    precision = share of detections that lie on some labelled object (2D IoU >= 0.5)."""
    tp = n_gt = n_det = on_object = 0
    for s in frames:
        objs = [o for o in detector.detect(s.left, s.right, s.camera) if o.cls == "Car"]
        gt = _easy_cars(s.labels)
        n_gt += len(gt)
        n_det += len(objs)
        if objs and s.labels:
            any_ov = iou_2d(np.array([lab.bbox for lab in s.labels]), np.array([o.box_left for o in objs]))
            on_object += int((any_ov.max(axis=0) >= 0.5).sum())
        if not gt or not objs:
            continue
        g = np.array([[*lab.location, *lab.dims, lab.rotation_y] for lab in gt])
        ov = iou_bev(g, _box3d(objs))
        ov2 = iou_2d(np.array([lab.bbox for lab in gt]), np.array([o.box_left for o in objs]))
        used = set()
        for i in np.argsort(-ov.max(axis=1)):
            for j in np.argsort(-ov[i]):
                if j not in used and ov[i, j] >= 0.5 and ov2[i, j] >= 0.7:
                    used.add(j)
                    tp += 1
                    break
    assert n_gt >= 8
    recall, precision = tp / n_gt, on_object / max(n_det, 1)
    assert n_det > 0 and recall >= MIN_RECALL and precision >= MIN_PRECISION, (recall, precision, n_gt, n_det)


def test_results_are_identical_across_runs(detector, frames):
    s = frames[0]
    a = detector.detect(s.left, s.right, s.camera)
    b = detector.detect(s.left, s.right, s.camera)
    assert len(a) == len(b) > 0
    for x, y in zip(a, b):
        assert x.cls == y.cls and x.score == y.score
        np.testing.assert_array_equal(x.location, y.location)
        np.testing.assert_array_equal(x.box_left, y.box_left)
        assert x.rotation_y == y.rotation_y and x.refined == y.refined


def test_resized_and_padded_inputs_agree_with_the_native_run(detector, frames):
    import cv2

    s = frames[1]
    # cars: large enough to be refined at half size (far pedestrians at half size are a few pixels)
    cars = lambda objs: [o for o in objs if o.cls == "Car"]  # noqa: E731
    native = [o for o in cars(detector.detect(s.left, s.right, s.camera)) if o.score >= 0.4]
    assert native
    # Padded: the same image in a larger canvas (black right/bottom border), same camera matrices.
    # (The canvas is reduced to the 621x188 content size: 2.5% smaller than the native image.)
    H, W = s.left.shape[:2]
    pad = lambda img: np.pad(img, ((0, 10), (0, 30), (0, 0)))  # noqa: E731
    cam_pad = type(s.camera)(s.camera.P_left, s.camera.P_right, W + 30, H + 10)
    padded = cars(detector.detect(pad(s.left), pad(s.right), cam_pad))
    # Resized: half size, camera scaled to match.
    half = lambda img: cv2.resize(img, (W // 2, H // 2), interpolation=cv2.INTER_AREA)  # noqa: E731
    cam_half = s.camera.scaled((W // 2) / W, (H // 2) / H, W // 2, H // 2)
    resized = cars(detector.detect(half(s.left), half(s.right), cam_half))
    for other, scale in ((padded, 1.0), (resized, 0.5)):
        assert other
        ov2 = iou_2d(np.array([o.box_left for o in native]), np.array([o.box_left / scale for o in other]))
        ovb = iou_bev(_box3d(native), _box3d(other))
        matched = 0
        for i, o in enumerate(native):
            j = int(np.argmax(ov2[i]))
            if ov2[i, j] >= 0.7:
                matched += 1
                # Beyond 40 m a car's disparity is under 5 px at half size (0.1 px is 2 % of
                # depth, 1 m at 50 m): there the depths must agree, the BEV boxes need not.
                assert o.location[2] >= 40.0 or ovb[i, j] >= 0.3, (o.location, other[j].location)
                assert abs(other[j].location[2] - o.location[2]) <= 0.1 * o.location[2] + 0.5
        assert matched >= 0.8 * len(native), (matched, len(native))


def test_keypoint_strategies(detector, frames):
    """``four`` and ``one`` solve with the same 7th constraint (the perspective vertex) and differ
    only in the alignment region (predicted boundary vertices vs the projected box); without
    alignment they agree exactly. ``all_vertices`` adds rows and moves boxes; ``none`` drops one."""
    s = frames[2]
    out = {}
    differ = []
    try:
        for strategy in ("four", "one", "none", "all_vertices"):
            detector.set_options(keypoint_strategy=strategy, dense_alignment="none")
            out[strategy] = _box3d(detector.detect(s.left, s.right, s.camera))
        for f in frames:
            aligned = []
            for strategy in ("four", "one"):
                detector.set_options(keypoint_strategy=strategy, dense_alignment="screened")
                aligned.append(_box3d(detector.detect(f.left, f.right, f.camera)))
            assert aligned[0].shape == aligned[1].shape
            differ.append(not np.array_equal(*aligned))
            if differ[-1]:
                break  # one frame where the regions differ is the point; the rest cost time
        with pytest.raises(ValueError, match="keypoint_strategy"):
            detector.set_options(keypoint_strategy="two")
    finally:
        detector.set_options(keypoint_strategy="four", dense_alignment="screened")
    assert len(out["four"]) > 0
    np.testing.assert_array_equal(out["four"], out["one"])
    for other in ("none", "all_vertices"):
        assert out[other].shape == out["four"].shape
        assert not np.allclose(out[other][:, :3], out["four"][:, :3])
    assert any(differ)


def test_orientation_from_the_network_is_held(detector, frames):
    """``orientation=network``: the observation angle is the network's, unchanged by the solve
    and by alignment (which still moves the boxes); ``solve`` (the paper) re-estimates it."""
    s = frames[3]
    res = {}
    try:
        for orient in ("network", "solve"):
            for mode in ("none", "screened"):
                detector.set_options(orientation=orient, dense_alignment=mode)
                res[orient, mode] = detector.detect(s.left, s.right, s.camera)
        with pytest.raises(ValueError, match="orientation"):
            detector.set_options(orientation="guess")
    finally:
        detector.set_options(orientation="network", dense_alignment="screened")
    a, b = res["network", "none"], res["network", "screened"]
    assert len(a) == len(b) > 0
    np.testing.assert_allclose([o.alpha for o in a], [o.alpha for o in b], atol=1e-9)
    assert any(o.refined for o in b) and not np.allclose(_box3d(a)[:, 2], _box3d(b)[:, 2])
    c = res["solve", "none"]
    assert len(c) == len(a) and not np.allclose([o.alpha for o in a], [o.alpha for o in c], atol=1e-3)


def test_network_coordinates_map_back_with_the_resize_convention():
    """A point projected by the camera of the network input (``StereoCamera.scaled``, the
    convention of cv2.resize) maps back to its projection by the full-size camera."""
    from sc_ros.geometry.camera import kitti_like_camera
    from sc_ros.pipeline.detector import _unscale

    cam = kitti_like_camera()
    s = (621 / cam.width, 188 / cam.height)   # columns and rows scale apart (rounding)
    small = cam.scaled(*s)
    pts = np.array([[-5.0, 1.6, 12.0], [3.0, 0.2, 30.0], [0.0, 1.0, 60.0]])
    back = _unscale(small.project_left(pts), s)
    np.testing.assert_allclose(back, cam.project_left(pts), atol=1e-9)
    assert np.abs(small.project_left(pts)[:, 0] / s[0] - cam.project_left(pts)[:, 0]).min() > 0.4  # the old mapping
    one_scale = _unscale(small.project_left(pts), (s[0], s[0]))    # rows with the column scale
    assert np.abs(one_scale[:, 1] - cam.project_left(pts)[:, 1]).max() > 0.5


def test_preprocessing_reproduces_the_training_image_size(detector):
    """The shipped model was trained on 621x188 renders (KITTI's camera at half size) padded to
    640x192: its training focal length is KITTI's fx / 2, so camera normalisation reduces a
    1242x375 KITTI image to exactly that (not to 636x192, which fits the input), and a model
    loaded with an explicit input size fits that input instead."""
    from sc_ros.pipeline.camera_input import KITTI_FX, training_focal

    assert training_focal(detector.meta) == pytest.approx(KITTI_FX * 621 / 1242)
    assert training_focal({"train_config": {"data": {"source": "kitti"}}}) == KITTI_FX
    assert training_focal({"train_config": {"data": {"source": "synth", "focal_px": 500.0}}}) == 500.0
    img = np.full((375, 1242, 3), 200, np.uint8)
    cam = kitti_like_camera()
    p = detector.preprocess(img, img, cam)
    assert p.left.shape == (192, 640, 3) and p.scale == (0.5, 188 / 375)
    assert p.left[:188, :621].min() == 200 and not p.left[188:].any() and not p.left[:, 621:].any()
    fit = StereoDetector(default_model_path(), precision="fp32", input_size=(640, 192))
    q = fit.preprocess(img, img, cam)
    assert q.scale == (636 / 1242, 192 / 375) and q.left[:, :636].min() == 200


def test_invalid_solves_are_dropped_and_counted(detector, frames):
    """The residual gate drops objects whose solve does not fit their boxes, and ``last_timing``
    counts them; with the default gate the same frame keeps its objects."""
    s = frames[3]
    kept = detector.detect(s.left, s.right, s.camera)
    t = detector.last_timing
    assert len(kept) > 0 and t["objects"] == len(kept)
    assert t["dropped_invalid_measurements"] == 0 and t["dropped_invalid_solves"] == 0
    assert t["align_edge_unrefined"] >= 0
    try:
        detector.set_options(solve_max_residual_px=1e-3)      # no noisy solve fits this well
        gated = detector.detect(s.left, s.right, s.camera)
    finally:
        detector.set_options(solve_max_residual_px=20.0)
    assert gated == [] and detector.last_timing["dropped_invalid_solves"] >= len(kept)


def _detect_under(detector, f, *option_sets: dict) -> list:
    """The detections of frame ``f`` under each set of detector options, in turn."""
    out = []
    for opts in option_sets:
        detector.set_options(**opts)
        out.append(detector.detect(f.left, f.right, f.camera))
    return out


def test_a_lower_score_threshold_only_adds_detections(detector, frames):
    """Lowering ``score_threshold`` adds low-score detections and changes none of the others:
    they neither occlude the confident ones in the screening, nor mask their alignment pixels,
    nor thin out their pixel budget (``occluder_min_score``). Before, a threshold of 0.05 moved
    confident cars by up to 2 m on these frames."""
    extra = 0
    try:
        for f in frames[:4]:
            hi, lo = _detect_under(detector, f, dict(score_threshold=0.25), dict(score_threshold=0.05))
            extra += len(lo) - len(hi)
            # each detection of the higher threshold is in the lower one's output, unchanged (matched
            # by class and box: the published score is not the centre score the threshold judges;
            # the refiner's batch of crops grows, which moves its outputs by ~1e-7)
            for a in hi:
                same = [b for b in lo if b.cls == a.cls and np.allclose(b.box_left, a.box_left, atol=1e-4)]
                assert len(same) == 1, (a.cls, a.box_left)
                b = same[0]
                np.testing.assert_allclose(b.location, a.location, atol=1e-4)
                assert abs(b.rotation_y - a.rotation_y) < 1e-4 and b.refined == a.refined
                assert b.score == pytest.approx(a.score, abs=1e-5)
    finally:
        detector.set_options(score_threshold=0.25)
    assert extra > 0  # the lower threshold did add detections


def test_unrefined_detections_publish_a_lower_score(detector, frames):
    """Step 7 of the detector: the score of a detection the alignment did not refine is its centre
    score times ``unrefined_score_factor``; refined ones keep theirs; no alignment, no factor."""
    n_ref = n_unref = 0
    detector.set_options(depth_confidence=0.0)   # the factor alone
    try:
        for f in frames[:4]:
            plain, low = _detect_under(detector, f, dict(unrefined_score_factor=1.0), dict(unrefined_score_factor=0.5))
            assert len(plain) == len(low)
            for a, b in zip(plain, low):
                np.testing.assert_allclose(b.location, a.location, atol=1e-9)
                assert b.score == pytest.approx(a.score if a.refined else 0.5 * a.score)
                n_ref, n_unref = n_ref + a.refined, n_unref + (not a.refined)
            detector.set_options(dense_alignment="none")
            off = detector.detect(f.left, f.right, f.camera)
            assert not any(o.refined for o in off) and {round(o.score, 9) for o in off} <= {
                round(o.score, 9) for o in plain}
            detector.set_options(dense_alignment="screened")
    finally:
        detector.set_options(unrefined_score_factor=0.7, dense_alignment="screened", depth_confidence=DEPTH_CONFIDENCE)
    assert n_ref > 0 and n_unref > 0            # both kinds occur on these frames


def test_the_alignment_pixel_budget_reaches_the_alignment(detector, frames):
    """``align_pixel_budget`` is the alignment's frame budget: a budget of 100 pixels (each object
    keeps its strongest-gradient 30, the alignment's minimum) moves refined depths; bad values are
    refused with the option's name."""
    f = frames[3]
    try:
        full, thin = _detect_under(detector, f, dict(align_pixel_budget=ALIGN_PIXEL_BUDGET),
                                   dict(align_pixel_budget=100))
    finally:
        detector.set_options(align_pixel_budget=ALIGN_PIXEL_BUDGET)
    assert len(full) == len(thin) and any(o.refined for o in full)
    moved = [abs(a.location[2] - b.location[2]) for a, b in zip(full, thin) if a.refined and b.refined]
    assert max(moved) > 1e-3
    for bad in (50, 2.5, True):
        with pytest.raises(ValueError, match="align_pixel_budget"):
            detector.set_options(align_pixel_budget=bad)


def test_depth_confidence_follows_the_rigs_depth_noise():
    """The factor is (1 - w) + w * erf(t / (sqrt(2) s)), t = length / 4, s = z^2 * 0.15 / (f b):
    1 where the rig resolves the box's depth, falling with depth, lower for a short box and on
    a short baseline, the floor 1 - w where nothing is resolved; w = 0 is off."""
    fb = 721.5 * 0.54
    z = np.array([5.0, 20.0, 30.0, 60.0, 1e4, np.nan])
    car = depth_confidence(z, np.full(6, 3.9), fb, 0.5)
    ped = depth_confidence(z, np.full(6, 0.8), fb, 0.5)
    assert car[0] == pytest.approx(1.0) and np.all(np.diff(car[:5]) < 0) and np.all(ped[1:5] < car[1:5])
    # a pedestrian at 30 m: s = 900 * 0.15 / 389.6 = 0.3465 m, t = 0.2 m: erf(0.408) = 0.436
    assert ped[2] == pytest.approx(0.5 + 0.5 * 0.4362, abs=2e-3)
    assert car[4] == pytest.approx(0.5, abs=1e-4) and car[5] == 0.5   # unresolved, or no depth
    assert np.all(depth_confidence(z, np.full(6, 3.9), 0.06 * 380.0, 0.5)[1:4] < car[1:4])
    np.testing.assert_array_equal(depth_confidence(z, np.full(6, 3.9), fb, 0.0), np.ones(6))


def test_the_depth_confidence_scales_published_scores_only(detector, frames):
    """``depth_confidence`` changes scores, not boxes: each published score is the plain one
    times the factor of its own box; bad values are refused with the option's name."""
    f = frames[2]
    try:
        plain, weighted = _detect_under(detector, f, dict(depth_confidence=0.0),
                                        dict(depth_confidence=DEPTH_CONFIDENCE))
    finally:
        detector.set_options(depth_confidence=DEPTH_CONFIDENCE)
    assert len(plain) == len(weighted) > 0
    for a, b in zip(plain, weighted):
        np.testing.assert_array_equal(a.location, b.location)
    fac = depth_confidence(np.array([o.location[2] for o in plain]), np.array([o.dims[2] for o in plain]),
                           f.camera.fx * f.camera.baseline, DEPTH_CONFIDENCE)
    np.testing.assert_allclose([o.score for o in weighted], np.array([o.score for o in plain]) * fac, rtol=1e-9)
    # the score before the factor travels with each detection (the tracker's floor judges it)
    np.testing.assert_allclose([o.detection_score for o in weighted], [o.score for o in plain], rtol=1e-12)
    assert fac.min() < 0.95   # some box of the frame is far enough to be ranked down
    for bad in (-0.1, 1.5, True):
        with pytest.raises(ValueError, match="depth_confidence"):
            detector.set_options(depth_confidence=bad)


# Frames of SEED (KITTI rig) that hold easy pedestrians and cyclists (listed in models/README.md):
# 22 pedestrians and 10 cyclists, occlusion <= 1, truncation <= 0.3, >= 25 px tall.
VRU_FRAMES = (1, 3, 4, 14, 16, 17, 21, 26, 31, 32, 33, 37)
MIN_VRU_RECALL = 0.5
MIN_TOP_CLASS_RIGHT = 0.8


def test_the_shipped_model_finds_pedestrians_and_cyclists(detector):
    """Recall per class over easy pedestrians and cyclists: a detection of the same class with
    2D IoU >= 0.5 whose ground-plane centre lies within max(1 m, 0.1 z) of the label's. At the
    operating point Pedestrian=0.15,Cyclist=0.15 (``class_score_thresholds``; measured
    models/README.md: the stage-5 file 15/22 and 7/10; at the default 0.25, 15/22 and 6/10)."""
    src = SynthStereoSource(seed=SEED, n_frames=max(VRU_FRAMES) + 1)
    found = {"Pedestrian": [0, 0], "Cyclist": [0, 0]}
    detector.set_options(class_score_thresholds="Pedestrian=0.15,Cyclist=0.15")
    try:
        runs = [(src[i], detector.detect(src[i].left, src[i].right, src[i].camera)) for i in VRU_FRAMES]
    finally:
        detector.set_options(class_score_thresholds="")
    for s, objs in runs:
        for lab in s.labels:
            if lab.type not in found or lab.occluded > 1 or lab.truncated > 0.3 or lab.bbox[3] - lab.bbox[1] < 25:
                continue
            found[lab.type][1] += 1
            same = [o for o in objs if o.cls == lab.type]
            if not same:
                continue
            ov = iou_2d(np.array([lab.bbox]), np.array([o.box_left for o in same]))[0]
            gx, gz = lab.location[0], lab.location[2]
            near = [np.hypot(o.location[0] - gx, o.location[2] - gz) <= max(1.0, 0.1 * gz) for o in same]
            found[lab.type][0] += int(np.any((ov >= 0.5) & np.array(near)))
    assert found["Pedestrian"][1] >= 15 and found["Cyclist"][1] >= 6, found
    for cls, (hit, n) in found.items():
        assert hit / n >= MIN_VRU_RECALL, (cls, found)


def _top_class_right(detector, src, dims_refiner: bool) -> tuple[int, int]:
    """(people whose best-scored Pedestrian / Cyclist detection at 2D IoU >= 0.5 has the label's
    class, people with such a detection) over the easy people of ``VRU_FRAMES``."""
    detector.set_options(class_score_thresholds="Pedestrian=0.15,Cyclist=0.15", dims_refiner=dims_refiner)
    try:
        runs = [(src[i], detector.detect(src[i].left, src[i].right, src[i].camera)) for i in VRU_FRAMES]
    finally:
        detector.set_options(class_score_thresholds="", dims_refiner=True)
    right = seen = 0
    for s, objs in runs:
        people = [o for o in objs if o.cls in ("Pedestrian", "Cyclist")]
        for lab in s.labels:
            if lab.type not in ("Pedestrian", "Cyclist") or lab.occluded > 1 or lab.truncated > 0.3 \
                    or lab.bbox[3] - lab.bbox[1] < 25 or not people:
                continue
            ov = iou_2d(np.array([lab.bbox]), np.array([o.box_left for o in people]))[0]
            hits = [o for o, v in zip(people, ov) if v >= 0.5]
            if hits:
                seen += 1
                right += int(max(hits, key=lambda o: o.score).cls == lab.type)
    return right, seen


def test_the_shipped_people_refiner_tells_cyclists_from_pedestrians(detector):
    """The shipped Pedestrian + Cyclist refiner carries class logits (``--classify``): of the easy
    people of ``VRU_FRAMES`` the best-scored detection on each has the right class far more often
    with it than with the network's own class scores (refiner off; models/README.md "A people
    refiner that tells cyclists from pedestrians")."""
    assert detector.refiners[1].cfg.classify and detector.refiners[1].cfg.classes == ("Pedestrian", "Cyclist")
    src = SynthStereoSource(seed=SEED, n_frames=max(VRU_FRAMES) + 1)
    on, n_on = _top_class_right(detector, src, True)
    off, n_off = _top_class_right(detector, src, False)
    assert n_on >= 20 and n_off >= 20, (n_on, n_off)
    assert on / n_on >= MIN_TOP_CLASS_RIGHT and on / n_on >= off / n_off + 0.15, (on, n_on, off, n_off)


def test_per_class_score_thresholds_hold_each_class_to_its_own(detector, frames):
    """``class_score_thresholds`` replaces ``score_threshold`` for the classes it names: cars
    held to a threshold between two of the default run's car scores keep exactly the cars of
    the default run that score that much or more (the text form a ROS parameter carries), and
    "" restores the model's own thresholds."""
    s = frames[1]
    detector.set_options(unrefined_score_factor=1.0, depth_confidence=0.0)  # compare centre scores
    try:
        base = detector.detect(s.left, s.right, s.camera)
        cars = sorted(o.score for o in base if o.cls == "Car")
        assert len(cars) >= 2 and cars[-1] - cars[0] > 0.05, cars
        t = round(0.5 * (cars[-2] + cars[-1]) if cars[-1] - cars[-2] > 0.01 else 0.5 * (cars[0] + cars[-1]), 3)
        detector.set_options(class_score_thresholds=f"Car={t}")
        strict = detector.detect(s.left, s.right, s.camera)
        assert detector.options["class_score_thresholds"] == {"Car": t}
    finally:
        detector.set_options(class_score_thresholds="", unrefined_score_factor=0.7, depth_confidence=DEPTH_CONFIDENCE)
    assert detector.options["class_score_thresholds"] == dict(detector.cfg.class_thresholds)
    want = sorted((o.cls, o.score) for o in base if o.cls != "Car" or o.score >= t)
    assert sorted((o.cls, o.score) for o in strict) == want
    assert 0 < sum(o.cls == "Car" for o in strict) < sum(o.cls == "Car" for o in base)
    with pytest.raises(ValueError, match="CLASS=SCORE"):
        detector.set_options(class_score_thresholds="Car")


def test_twins_are_two_classes_of_one_group_on_one_box():
    from sc_ros.pipeline.detector import TWIN_IOU, _twins

    b = np.array([[100, 50, 130, 120], [101, 50, 130, 121], [100, 50, 130, 120], [300, 50, 330, 120]], float)
    tw = _twins(b, ["Pedestrian", "Cyclist", "Pedestrian", "Cyclist"])
    assert tw.tolist() == [[False, True, False, False], [True, False, True, False],
                           [False, True, False, False], [False, False, False, False]]
    assert _twins(b[:3], ["Car", "Car", "Pedestrian"]) is None           # one class: a real occluder
    shifted = b[:2].copy()
    shifted[1, [0, 2]] += 0.5 * (1 - TWIN_IOU) * 30 * 2                    # overlap below TWIN_IOU
    assert _twins(shifted, ["Pedestrian", "Cyclist"]) is None


def test_a_persons_pedestrian_and_cyclist_reports_do_not_occlude_each_other(detector, monkeypatch):
    """The shipped model often reports one person as a pedestrian and as a cyclist with one box;
    the nearer report used to screen the farther one as occluded (or mask all its pixels), so it
    kept the solve's depth. On fixed frames (the network run once, the geometry with and without
    the twin rule) more of those reports are refined (measured 37 of 46 against 21), and the other
    detections stay where they were (1 of 80 moved by more than 5 cm: a person it stands behind
    was re-aligned)."""
    import copy

    import sc_ros.pipeline.detector as D

    src = SynthStereoSource(seed=SEED, n_frames=max(VRU_FRAMES) + 1)
    works = [detector.infer(detector.prepare([s.left], [s.right], [s.camera])) for s in (src[i] for i in VRU_FRAMES)]

    def finish_all():
        out = []
        for w in works:
            ww = copy.copy(w)
            ww.timing = dict(w.timing)
            out.append(detector.finish(ww).results[0])
        return out

    with_rule = finish_all()
    pairs = [D._twins(np.array([o.box_left for o in a]).reshape(-1, 4), [o.cls for o in a]) for a in with_rule]
    monkeypatch.setattr(D, "TWIN_CLASSES", ())
    without = finish_all()
    n_twin = refined_with = refined_without = n_other = moved = 0
    for a, b, tw in zip(with_rule, without, pairs):
        assert [o.cls for o in a] == [o.cls for o in b]
        in_pair = np.zeros(len(a), bool) if tw is None else tw.any(axis=1)
        for k, (oa, ob) in enumerate(zip(a, b)):
            if in_pair[k]:
                n_twin += 1
                refined_with += oa.refined
                refined_without += ob.refined
            else:                       # moves only where a re-aligned person hides part of it
                n_other += 1
                moved += not np.allclose(oa.location, ob.location, atol=0.05)
    assert n_twin >= 20, n_twin
    assert refined_with >= refined_without + 8, (n_twin, refined_with, refined_without)
    assert moved <= 0.05 * n_other, (moved, n_other)
