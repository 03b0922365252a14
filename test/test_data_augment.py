"""Augmentation: flip-swap, random scaling, padding keep labels, camera and images consistent."""

import cv2
import numpy as np
import pytest

from sc_ros.data import augment
from sc_ros.data import scene as S
from sc_ros.data.kitti_label import KittiLabel
from sc_ros.data.sample import StereoSample
from sc_ros.data.synth import SynthConfig, frame_from_scene, resources
from sc_ros.geometry.box3d import corners, ry_to_alpha
from sc_ros.geometry.camera import kitti_like_camera

CFG = SynthConfig(width=621, height=188, sensor_effects=False)


@pytest.fixture(scope="module")
def frame():
    res = resources(21, CFG)
    rng = np.random.default_rng(4)
    specs = [("Box", (1.5, 1.6, 3.9), (-4.5, 12.0), 0.5), ("Box", (1.7, 0.7, 0.9), (3.4, 7.0), -1.0),
             ("Car", (1.5, 1.7, 4.2), (4.0, 20.0), 2.4), ("Car", (1.45, 1.6, 3.9), (-2.0, 33.0), -0.4),
             ("Box", (1.5, 1.6, 3.0), (6.0, 6.0), 0.0)]                  # the last one is truncated
    objs = [S.make_object(rng, c, d, (x, 1.65, z), r, res.templates, res.bank, k + 1)
            for k, (c, d, (x, z), r) in enumerate(specs)]
    fr = frame_from_scene(S.object_scene(res.camera, objs), rng, res, "000007", CFG)
    assert len(fr.sample.labels) == 5
    return fr


def _corners_uv(cam, lab, side):
    c = corners(lab.dims[None], lab.location[None], np.array([lab.rotation_y]))[0]
    return cam.project(c, side)


def _box(uv):
    return np.concatenate([uv.min(0), uv.max(0)])


def _extent(mask):
    ys, xs = np.nonzero(mask)
    return np.array([xs.min(), ys.min(), xs.max(), ys.max()], np.float64)


def _edge_errors(sample, ids, label_obj):
    """Per label: largest |silhouette edge - projected 3D box edge| (px); Box objects: all four
    edges, cars: left/right edges (their bodies fill the box's vertical edges)."""
    errs = []
    for lab, oid in zip(sample.labels, label_obj):
        if lab.truncated > 0 or lab.occluded > 0:
            continue
        proj = _box(_corners_uv(sample.camera, lab, "left"))
        ext = _extent(ids == oid)
        d = np.abs(ext - proj)
        errs.append(d.max() if lab.type == "Misc" else d[[0, 2]].max())
    return np.array(errs)


def test_flip_swap_labels_project_onto_the_new_images(frame):
    s = frame.sample
    f = augment.flip_swap(s)
    W = s.width
    np.testing.assert_array_equal(f.left, s.right[:, ::-1])
    np.testing.assert_array_equal(f.right, s.left[:, ::-1])
    # the new images' object masks are the mirrored old masks, swapped
    new_left_ids, new_right_ids = frame.right_ids[:, ::-1], frame.left_ids[:, ::-1]
    before = _edge_errors(s, frame.left_ids, frame.label_obj)
    after = _edge_errors(f, new_left_ids, frame.label_obj)
    assert len(after) == len(before) == 4
    assert before.max() <= 1.0 and after.max() <= 1.0
    for old, new, oid in zip(s.labels, f.labels, frame.label_obj):
        # exact geometry: the new 3D box seen by the new left (right) camera is the old box seen
        # by the old right (left) camera, mirrored (the mirror reorders the corners)
        for new_side, old_side in (("left", "right"), ("right", "left")):
            a = _corners_uv(f.camera, new, new_side)
            b = _corners_uv(s.camera, old, old_side) * [-1, 1] + [W - 1, 0]
            a, b = a[np.lexsort(a.T[::-1])], b[np.lexsort(b.T[::-1])]
            np.testing.assert_allclose(a, b, atol=1e-6)
        np.testing.assert_allclose(new.bbox, np.clip(_box(_corners_uv(f.camera, new, "left")), 0,
                                                     [W - 1, s.height - 1] * 2), atol=1e-6)
        assert new.alpha == pytest.approx(float(ry_to_alpha(new.rotation_y, new.location[0], new.location[2])),
                                          abs=1e-9)
        np.testing.assert_array_equal(new.dims, old.dims)
        if new.truncated == 0 and new.type == "Misc":
            np.testing.assert_allclose(_extent(new_right_ids == oid), _box(_corners_uv(f.camera, new, "right")),
                                       atol=1.0)
    # the box truncated at the right border is truncated at the left border after the flip
    assert s.labels[4].truncated > 0 and s.labels[4].bbox[2] == W - 1
    assert f.labels[4].truncated > 0 and f.labels[4].bbox[0] == 0


def test_flip_swap_camera_and_involution(frame):
    s = frame.sample
    f = augment.flip_swap(s)
    cam, fc = s.camera, f.camera
    # the physical baseline (distance of the camera centres) is unchanged
    from sc_ros.data.raster import camera_centre
    dist = np.linalg.norm(camera_centre(cam.P_left) - camera_centre(cam.P_right))
    assert np.linalg.norm(camera_centre(fc.P_left) - camera_centre(fc.P_right)) == pytest.approx(dist, rel=1e-12)
    assert fc.baseline == pytest.approx(cam.baseline, rel=1e-3)
    assert fc.fx == cam.fx and fc.cx == pytest.approx(cam.width - 1 - cam.cx)
    assert fc.P_left[0, 3] == pytest.approx(cam.P_left[0, 3])       # re-centred reference frame
    raw = augment.flip_swap(s, recenter=False)
    np.testing.assert_allclose(raw.camera.P_left, cam.flipped_swapped().P_left, atol=1e-9)
    np.testing.assert_allclose([lab.location[0] for lab in raw.labels], [-lab.location[0] for lab in s.labels])
    back = augment.flip_swap(f)
    np.testing.assert_array_equal(back.left, s.left)
    np.testing.assert_allclose(back.camera.P_left, cam.P_left, atol=1e-9)
    np.testing.assert_allclose(back.camera.P_right, cam.P_right, atol=1e-9)
    for a, b in zip(back.labels, s.labels):
        np.testing.assert_allclose(a.location, b.location, atol=1e-9)
        np.testing.assert_allclose(a.bbox, b.bbox, atol=1e-9)
        assert a.rotation_y == pytest.approx(b.rotation_y, abs=1e-9)
        assert a.alpha == pytest.approx(b.alpha, abs=1e-9)
        assert a.truncated == pytest.approx(b.truncated, abs=1e-9)


def test_flip_swap_dontcare_is_mirrored_and_widened():
    cam = kitti_like_camera()
    img = np.zeros((cam.height, cam.width, 3), np.uint8)
    dc = KittiLabel("DontCare", -1, -1, -10, np.array([100.0, 170.0, 120.0, 185.0]), -np.ones(3),
                    np.full(3, -1000.0), -10)
    (out,) = augment.flip_swap(StereoSample("0", img, img, cam, [dc])).labels
    d = cam.fx * cam.baseline / augment.DONTCARE_DEPTH
    np.testing.assert_allclose(out.bbox, [1241 - 120, 170, 1241 - 100 + d, 185])


def test_scaling_keeps_3d_and_moves_boxes_with_the_image(frame):
    s = frame.sample
    out = augment.scale(s, 1.3, offset=(-60, -20))
    assert (out.width, out.height) == (s.width, s.height)
    ids = cv2.resize(frame.left_ids, (round(s.width * 1.3), round(s.height * 1.3)), interpolation=cv2.INTER_NEAREST)
    canvas = np.zeros_like(frame.left_ids)
    canvas[:, :] = ids[20:20 + s.height, 60:60 + s.width]
    kept = {lab.type + str(np.round(lab.location, 3)) for lab in out.labels}
    assert len(out.labels) >= 3
    for lab, oid in zip(s.labels, frame.label_obj):
        key = lab.type + str(np.round(lab.location, 3))
        if key not in kept:
            continue
        new = next(x for x in out.labels if x.type + str(np.round(x.location, 3)) == key)
        np.testing.assert_array_equal(new.dims, lab.dims)            # 3D untouched
        np.testing.assert_array_equal(new.location, lab.location)
        assert new.rotation_y == lab.rotation_y and new.alpha == lab.alpha
        proj = _box(_corners_uv(out.camera, new, "left"))
        np.testing.assert_allclose(new.bbox, np.clip(proj, 0, [s.width - 1, s.height - 1] * 2), atol=1e-6)
        if new.type == "Misc" and new.truncated == 0:
            np.testing.assert_allclose(_extent(canvas == oid), proj, atol=1.5)
    # shrinking with an offset keeps every object
    small = augment.scale(s, 0.7, offset=(30, 10))
    assert len(small.labels) == len(s.labels)
    assert all(lab.truncated <= old.truncated + 1e-9 for lab, old in zip(small.labels, s.labels))
    # objects pushed out of the image lose their labels
    far = augment.scale(s, 2.0, offset=(-s.width, 0))
    assert len(far.labels) < len(s.labels)


def test_random_scale_probability_and_size():
    cam = kitti_like_camera().scaled(0.1, 0.1)
    img = np.full((cam.height, cam.width, 3), 7, np.uint8)
    s = StereoSample("0", img, img, cam, [])
    rng = np.random.default_rng(0)
    scaled = 0
    for _ in range(400):
        out = augment.random_scale(s, rng, prob=0.5, scale_range=(0.8, 1.2))
        assert (out.width, out.height) == (s.width, s.height)
        scaled += out is not s
    assert 0.42 < scaled / 400 < 0.58


def test_pad_to_input_and_training_chain(frame):
    cam = kitti_like_camera()
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (375, 1242, 3), dtype=np.uint8)
    lab = KittiLabel("Car", 0.0, 0, 0.1, np.array([10.0, 150.0, 90.0, 200.0]), np.array([1.5, 1.6, 3.9]),
                     np.array([-10.0, 1.7, 20.0]), 0.3)
    s = StereoSample("1", img, img[:, ::-1].copy(), cam, [lab])
    p = augment.pad_to(s)
    assert p.left.shape == (384, 1280, 3) and p.camera.size == (1280, 384)
    np.testing.assert_array_equal(p.left[:375, :1242], img)
    assert p.left[375:].max() == 0 and p.left[:, 1242:].max() == 0
    np.testing.assert_array_equal(p.camera.P_left, cam.P_left)
    np.testing.assert_array_equal(p.labels[0].bbox, lab.bbox)
    c = augment.pad_to(s, 640, 300)                                  # larger: cropped
    assert c.left.shape == (300, 640, 3) and len(c.labels) == 1
    for seed in range(6):
        out = augment.augment_train(frame.sample, np.random.default_rng(seed), size=(640, 192))
        again = augment.augment_train(frame.sample, np.random.default_rng(seed), size=(640, 192))
        assert out.left.shape == (192, 640, 3) and out.camera.size == (640, 192)
        np.testing.assert_array_equal(out.left, again.left)


def test_resized_source_reduces_frames_like_the_pipeline():
    """A frame rendered at the full camera size and area-reduced: the images are cv2.resize's,
    the camera is ``scaled`` by the exact factors, the 2D boxes follow the pixel-centre map."""
    from sc_ros.data.synth import SynthStereoSource
    from sc_ros.pipeline.detector import fit_to_input

    full = SynthStereoSource(seed=777, n_frames=2)
    small = augment.ResizedSource(full, 621, 188)
    assert len(small) == 2
    a, b = full[0], small[0]
    assert (b.width, b.height) == (621, 188) and b.left.shape == (188, 621, 3)
    sx, sy = 621 / 1242, 188 / 375
    np.testing.assert_array_equal(b.left, cv2.resize(a.left, (621, 188), interpolation=cv2.INTER_AREA))
    np.testing.assert_array_equal(b.right, cv2.resize(a.right, (621, 188), interpolation=cv2.INTER_AREA))
    # the same reduction as the detector's preprocessing with a 621x188 content size
    padded, s = fit_to_input(a.left, 640, 192, (621, 188))
    np.testing.assert_array_equal(padded[:188, :621], b.left)
    assert s == (sx, sy) and not padded[188:].any() and not padded[:, 621:].any()
    np.testing.assert_allclose(b.camera.P_left, a.camera.scaled(sx, sy).P_left, atol=1e-9)
    assert [lab.type for lab in b.labels] == [lab.type for lab in a.labels] and b.labels
    for la, lb in zip(a.labels, b.labels):
        want = (np.array(la.bbox) + 0.5) * np.array([sx, sy, sx, sy]) - 0.5
        np.testing.assert_allclose(lb.bbox, np.clip(want, 0, [620, 187, 620, 187]), atol=1e-6)
        np.testing.assert_allclose(lb.location, la.location)
    with pytest.raises(ValueError, match="not larger"):
        augment.ResizedSource(full, 1242, 375)[0]


def test_training_config_render_from():
    from sc_ros.model.config import ModelConfig
    from sc_ros.train.loop import ConfigError, build_source

    cfg = ModelConfig(input_width=640, input_height=192)
    data = {"source": "synth", "seed": 9, "frames": 2, "val_frames": 1, "render_width": 621, "render_height": 188,
            "render_from": [1242, 375], "synth": {}}
    s = build_source(data, cfg)[1]
    assert (s.width, s.height) == (621, 188)
    with pytest.raises(ConfigError, match="data.render_from"):
        build_source({**data, "render_from": [1242]}, cfg)


def test_a_window_over_a_tall_frame_holds_a_labelled_object():
    """A 640x480 frame cut to 640x192 windows: every window keeps one of the two labelled boxes
    whole (a uniform offset would often show neither), both boxes are picked, and a frame
    without labels still gets windows at many offsets."""
    cam = kitti_like_camera().scaled(640 / 1242, 480 / 375)
    img = np.zeros((480, 640, 3), np.uint8)
    labs = [KittiLabel("Pedestrian", 0.0, 0, 0.1, np.array([100.0, y, 130.0, y + 70.0]), np.array([1.7, 0.6, 0.8]),
                       np.array([0.0, 1.7, 10.0]), 0.0) for y in (20.0, 380.0)]
    s = StereoSample("2", img, img, cam, labs)
    rng = np.random.default_rng(3)
    kept = set()
    for _ in range(60):
        out = augment.crop_or_pad(s, rng, 640, 192)
        assert out.left.shape == (192, 640, 3)
        whole = [lab for lab in out.labels if lab.bbox[3] - lab.bbox[1] >= 69.9]
        assert whole, [lab.bbox for lab in out.labels]
        kept.update(round(float(lab.bbox[1] - out.camera.cy + s.camera.cy)) for lab in whole)
    assert kept == {20, 380}
    empty = StereoSample("3", img, img, cam, [])
    offsets = {round(float(s.camera.cy - augment.crop_or_pad(empty, rng, 640, 192).camera.cy)) for _ in range(40)}
    assert len(offsets) > 20 and min(offsets) >= 0 and max(offsets) <= 480 - 192


def test_grey_views_are_what_the_pipeline_makes_of_a_mono8_camera(frame):
    from types import SimpleNamespace

    from msg_adapters.image import image_to_rgb

    s = frame.sample
    g = augment.grey(s)
    assert g.left.shape == s.left.shape and g.left.dtype == np.uint8
    for view, src in ((g.left, s.left), (g.right, s.right)):
        np.testing.assert_array_equal(view[..., 0], view[..., 1])
        np.testing.assert_array_equal(view[..., 0], view[..., 2])
        mono = cv2.cvtColor(src, cv2.COLOR_RGB2GRAY)        # a mono8 camera's image of the scene
        msg = SimpleNamespace(encoding="mono8", height=mono.shape[0], width=mono.shape[1],
                              step=mono.shape[1], is_bigendian=0, data=mono.tobytes())
        np.testing.assert_array_equal(view, image_to_rgb(msg))
    assert np.abs(s.left.astype(int)[..., 0] - s.left[..., 2]).max() > 20   # the source had colour
    assert g.labels == s.labels and g.camera is s.camera


def test_grey_probability_in_the_training_chain(frame):
    def is_grey(out):
        return bool(np.array_equal(out.left[..., 0], out.left[..., 1])
                    and np.array_equal(out.right[..., 0], out.right[..., 2]))

    greys = [is_grey(augment.augment_train(frame.sample, np.random.default_rng(k), size=(640, 192),
                                           grey_prob=0.5)) for k in range(40)]
    assert 8 <= sum(greys) <= 32
    assert all(is_grey(augment.augment_train(frame.sample, np.random.default_rng(k), size=(640, 192),
                                             grey_prob=1.0)) for k in range(3))
    for k in range(4):                 # off: the random stream of the chain before the option
        a = augment.augment_train(frame.sample, np.random.default_rng(k), size=(640, 192))
        b = augment.augment_train(frame.sample, np.random.default_rng(k), size=(640, 192), grey_prob=0.0)
        assert not is_grey(a)
        np.testing.assert_array_equal(a.left, b.left)
