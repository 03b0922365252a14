"""The refiner (sc_ros.model.refiner) and its crops (sc_ros.data.crops): encode/decode, mirror,
training CLI and the detector stage."""

import dataclasses

import numpy as np
import pytest
import torch

from sc_ros.data import crops as C
from sc_ros.model import refiner as R
from sc_ros.model.checkpoint import load_model, save_release


def test_encode_decode_round_trip():
    rng = np.random.default_rng(0)
    net = rng.uniform([1.3, 1.5, 3.5], [1.8, 1.8, 4.5], (20, 3))
    gt = rng.uniform([1.3, 1.5, 3.5], [1.8, 1.8, 4.5], (20, 3))
    every = R.RefinerConfig(apply=R.DIM_NAMES)
    np.testing.assert_allclose(R.decode(net, R.encode(gt, net), every), gt, atol=1e-6)
    only_h = R.decode(net, R.encode(gt, net), R.RefinerConfig(apply=("h",)))
    np.testing.assert_allclose(only_h[:, 0], gt[:, 0], atol=1e-6)
    np.testing.assert_array_equal(only_h[:, 1:], net[:, 1:])


def test_box_encode_decode_round_trip_and_mirror():
    rng = np.random.default_rng(2)
    bl = np.sort(rng.uniform(0, 1000, (10, 2)), 1)[:, [0, 0, 1, 1]] * [1, 0.3, 1, 0.3] + [0, 0, 0, 60]
    br = bl - np.array([20.0, 0.0, 18.0, 0.0])
    gl = bl + rng.normal(0, 2, (10, 4))
    gr = br + rng.normal(0, 2, (10, 4))
    gr[:, [1, 3]] = gl[:, [1, 3]]  # right boxes share the left rows
    left, right = R.decode_boxes(bl, br, R.encode_boxes(gl, gr, bl, br))
    np.testing.assert_allclose(left, gl, atol=1e-3)
    np.testing.assert_allclose(right, gr, atol=1e-3)
    # mirror_output: an involution that leaves the dims and rows and trades the columns
    out = rng.normal(size=(10, 9)).astype(np.float32)
    m = R.mirror_output(out, True)
    np.testing.assert_array_equal(R.mirror_output(m, True), out)
    np.testing.assert_array_equal(m[:, [0, 1, 2, 4, 6]], out[:, [0, 1, 2, 4, 6]])
    np.testing.assert_array_equal(m[:, [3, 5, 7, 8]], -out[:, [8, 7, 5, 3]])
    assert R.mirror_output(out[:, :3], False) is not None and R.mirror_output(out[:, :3], False).shape == (10, 3)


def test_mirror_output_matches_the_mirrored_pair_targets():
    """The box target of the mirrored, swapped pair is mirror_output of the original's."""
    W = 1242.0
    mir = lambda b: np.stack([W - b[:, 2], b[:, 1], W - b[:, 0], b[:, 3]], 1)  # noqa: E731 - pixel edges
    bl = np.array([[400.0, 150.0, 520.0, 210.0]])
    br = np.array([[380.0, 150.0, 497.0, 210.0]])
    gl, gr = bl + [[1.5, -0.5, 2.0, 1.0]], br + [[-1.0, -0.5, 3.0, 1.0]]
    t = R.encode_boxes(gl, gr, bl, br)
    tm = R.encode_boxes(mir(gr), mir(gl), mir(br), mir(bl))
    full = np.concatenate([np.zeros((1, 3), np.float32), t], 1)
    np.testing.assert_allclose(R.mirror_output(np.concatenate([np.zeros((1, 3), np.float32), tm], 1), True), full,
                               atol=1e-6)


def test_config_rejects_unknown_dimensions():
    with pytest.raises(ValueError, match="unknown dimension"):
        R.RefinerConfig.from_dict({"apply": ["h", "depth"]})
    assert R.RefinerConfig.from_dict(R.RefinerConfig(apply=("h", "w")).to_dict()).apply == ("h", "w")


def test_crop_puts_the_box_inside_its_margins():
    img = np.zeros((375, 1242, 3), np.uint8)
    x1, y1, x2, y2 = 400, 150, 700, 250  # pixel columns 400..699, rows 150..249 white
    img[y1:y2, x1:x2] = 255
    c = C.crop(img, np.array([x1, y1, x2, y2], float))
    assert c.shape == (C.CROP_H, C.CROP_W, 3)
    cols = np.where(c[C.CROP_H // 2, :, 0] > 127)[0]
    rows = np.where(c[:, C.CROP_W // 2, 0] > 127)[0]
    fx = C.MARGIN_X / (1 + 2 * C.MARGIN_X)
    fy = C.MARGIN_Y / (1 + 2 * C.MARGIN_Y)
    assert abs(cols[0] - fx * C.CROP_W) <= 1 and abs(cols[-1] + 1 - (1 - fx) * C.CROP_W) <= 1
    assert abs(rows[0] - fy * C.CROP_H) <= 1 and abs(rows[-1] + 1 - (1 - fy) * C.CROP_H) <= 1
    # a box half outside the image: the outside is black, not an error
    edge = C.crop(img, np.array([-100, 150, 100, 250], float))
    assert edge[:, :10].max() == 0


def test_inputs_give_the_metric_box_size_at_the_disparity_depth():
    img = np.zeros((375, 1242, 3), np.uint8)
    bl = np.array([[500.0, 150.0, 600.0, 200.0]])
    br = bl - np.array([20.0, 0.0, 20.0, 0.0])          # disparity 20 px
    fx, fy, b = 720.0, 720.0, 0.54                      # z = 720 * 0.54 / 20 = 19.44 m
    crops, s = C.inputs(img, img, fx, fy, b, bl, br, np.array([0.3]), np.array([[1.5, 1.6, 3.9]]))
    assert crops.shape == (1, 6, C.CROP_H, C.CROP_W) and crops.dtype == np.uint8
    np.testing.assert_allclose(s[0], [100 * 19.44 / 720, 50 * 19.44 / 720, np.sin(0.3), np.cos(0.3),
                                      19.44 / C.DEPTH_SCALE, 1.5, 1.6, 3.9], rtol=1e-5)


def test_mirror_swaps_flips_and_negates_cos_alpha():
    x = torch.arange(2 * 6 * 4 * 8, dtype=torch.float32).reshape(2, 6, 4, 8)
    s = torch.randn(2, C.N_SCALARS)
    mx, ms = R.mirror(x, s)
    torch.testing.assert_close(mx[:, :3], x[:, 3:].flip(3))
    torch.testing.assert_close(mx[:, 3:], x[:, :3].flip(3))
    torch.testing.assert_close(ms[:, 3], -s[:, 3])
    torch.testing.assert_close(ms[:, [0, 1, 2, 4, 5, 6, 7]], s[:, [0, 1, 2, 4, 5, 6, 7]])
    bx, bs = R.mirror(mx, ms)
    torch.testing.assert_close(bx, x)
    torch.testing.assert_close(bs, s)


def test_mirrored_pair_crops_are_the_mirrored_crops():
    """The mirror used in training and at inference is what the mirrored, swapped stereo pair gives."""
    rng = np.random.default_rng(1)
    left = cv_smooth(rng.integers(0, 255, (120, 320, 3), dtype=np.uint8))
    right = cv_smooth(rng.integers(0, 255, (120, 320, 3), dtype=np.uint8))
    W = 320
    bl, br = np.array([[100.0, 30.0, 180.0, 90.0]]), np.array([[90.0, 30.0, 170.0, 90.0]])
    mir = lambda b: np.stack([W - b[:, 2], b[:, 1], W - b[:, 0], b[:, 3]], 1)  # noqa: E731 - pixel edges
    c, s = C.inputs(left, right, 300.0, 300.0, 0.5, bl, br, np.array([0.4]), np.array([[1.5, 1.6, 3.9]]))
    cm, sm = C.inputs(np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1]), 300.0, 300.0, 0.5,
                      mir(br), mir(bl), np.array([np.pi - 0.4]), np.array([[1.5, 1.6, 3.9]]))
    ex, es = R.mirror(torch.from_numpy(c).float(), torch.from_numpy(s))
    assert np.abs(ex.numpy() - cm.astype(np.float32)).mean() < 1.0
    np.testing.assert_allclose(es.numpy(), sm, atol=1e-5)


def cv_smooth(img):
    import cv2

    return cv2.GaussianBlur(img, (7, 7), 2.0)


def test_an_untrained_refiner_leaves_the_dims():
    model = R.DimsRefiner()
    img = np.full((375, 1242, 3), 90, np.uint8)
    bl = np.array([[500.0, 150.0, 600.0, 200.0], [100.0, 160.0, 180.0, 210.0]])
    dims = np.array([[1.5, 1.6, 3.9], [1.4, 1.7, 4.1]])
    r = R.refine(model, img, img, 720.0, 720.0, 0.54, bl, bl - [15, 0, 15, 0], np.zeros(2), dims)
    out, ol, orr = r.dims, r.box_left, r.box_right
    np.testing.assert_allclose(out, dims)
    np.testing.assert_allclose(ol, bl)
    boxes = R.DimsRefiner(R.RefinerConfig(boxes=True))
    r = R.refine(boxes, img, img, 720.0, 720.0, 0.54, bl, bl - [15, 0, 15, 0], np.zeros(2), dims)
    out, ol, orr = r.dims, r.box_left, r.box_right
    np.testing.assert_allclose(ol, bl)
    np.testing.assert_allclose(orr, bl - [15, 0, 15, 0])
    empty = R.refine(model, img, img, 720.0, 720.0, 0.54, np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0),
                     np.zeros((0, 3)))
    assert [e.shape for e in (empty.dims, empty.box_left, empty.box_right)] == [(0, 3), (0, 4), (0, 4)]


def test_training_fits_a_correction_the_crops_show():
    """A learnable toy: the target h correction is the brightness of the left crop."""
    g = torch.Generator().manual_seed(0)
    n = 128
    level = torch.randint(0, 255, (n,), generator=g)
    crops = level.view(n, 1, 1, 1).expand(n, 6, C.CROP_H, C.CROP_W).to(torch.uint8).numpy().copy()
    net = np.tile([1.5, 1.6, 3.9], (n, 1)).astype(np.float32)
    gt = net.copy()
    gt[:, 0] += (level.numpy() / 255.0 - 0.5) * 0.4
    data = {"crops": crops, "scalars": np.zeros((n, C.N_SCALARS), np.float32), "net": net, "gt": gt}
    from sc_ros.train.refiner import train

    # 60 steps of 32 reach about 0.12 x the error here (150 of 64 took 9x the time for 0.03)
    model = train(data, R.RefinerConfig(apply=("h",), width=8), steps=60, batch=32, lr=3e-3, seed=0)
    pred = R.predict(model, crops, data["scalars"])
    before = np.median(np.abs(gt[:, 0] - net[:, 0]))
    after = np.median(np.abs(gt[:, 0] - net[:, 0] - pred[:, 0]))
    assert after < 0.5 * before


@pytest.fixture(scope="module")
def tiny_folder(tmp_path_factory):
    from sc_ros.data.kitti import write_sample
    from sc_ros.data.synth import SynthStereoSource

    root = tmp_path_factory.mktemp("refiner_data")
    src = SynthStereoSource(seed=4711, n_frames=4)
    for i in range(4):
        write_sample(root, src[i])
    return root


def test_train_refiner_cli_writes_a_checkpoint_the_detector_uses(tiny_folder, tmp_path, capsys):
    from sc_ros.cli import main
    from sc_ros.data.kitti import KittiObjectDataset
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    out = tmp_path / "with_refiner.pt"
    rc = main(["train-refiner", "--data", str(tiny_folder), "--val", str(tiny_folder), "--out", str(out),
               "--steps", "5", "--batch-size", "8", "--apply", "h,w", "--boxes"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "training examples" in text and "val h: median |error|" in text and "val box edges" in text
    _, meta = load_model(out)
    ref = meta["dims_refiner"]
    assert isinstance(ref, R.DimsRefiner) and ref.cfg.apply == ("h", "w") and ref.cfg.boxes
    trained = torch.load(out, weights_only=False)["dims_refiner"]["trained"]
    assert trained["steps"] == 5 and trained["examples"] > 0 and "val" in trained
    # the release keeps the refiner
    rel = save_release(out, tmp_path / "release.pt")
    assert load_model(rel)[1]["dims_refiner"].cfg.apply == ("h", "w")
    # the detector applies it to h and w only, and not at all when switched off
    s = KittiObjectDataset(tiny_folder, split=None)[0]
    det = StereoDetector(out, precision="fp32", dense_alignment="none")
    d, bl, br = det.network_detections(s.left, s.right, s.camera)
    assert len(d.scores) > 0
    r = R.refine(det.refiner, s.left, s.right, s.camera.fx, s.camera.fy, s.camera.baseline, bl, br, d.alpha, d.dims)
    refined, rl, rr = r.dims, r.box_left, r.box_right
    np.testing.assert_array_equal(refined[:, 2], d.dims[:, 2])
    assert np.abs(refined[:, :2] - d.dims[:, :2]).max() > 0
    assert np.abs(rl - bl).max() > 0
    np.testing.assert_array_equal(rr[:, [1, 3]], rl[:, [1, 3]])
    on = det.detect(s.left, s.right, s.camera)
    det.set_options(dims_refiner=False)
    off = det.detect(s.left, s.right, s.camera)
    plain = StereoDetector(default_model_path(), precision="fp32", dense_alignment="none", dims_refiner=False)
    base = plain.detect(s.left, s.right, s.camera)
    assert [o.dims.tolist() for o in off] == [o.dims.tolist() for o in base]
    assert [o.box_left.tolist() for o in off] == [o.box_left.tolist() for o in base]
    assert any(not np.allclose(a.dims, b.dims) for a, b in zip(on, off))
    assert any(not np.allclose(a.box_left, b.box_left) for a, b in zip(on, off))
    assert "dims_refiner" in det.last_timing
    with pytest.raises(ValueError, match="dims_refiner must be"):
        det.set_options(dims_refiner="yes")
    # trained on the model's classes; applied to no class it was not trained on
    assert ref.cfg.classes == tuple(det.class_names)
    det.set_options(dims_refiner=True)
    det.refiner.cfg = dataclasses.replace(det.refiner.cfg, classes=("Tram",))  # none of the model's classes
    other = det.detect(s.left, s.right, s.camera)
    assert [o.dims.tolist() for o in other] == [o.dims.tolist() for o in off]
    assert [o.box_left.tolist() for o in other] == [o.box_left.tolist() for o in off]


def test_refiner_classes_round_trip_and_default_to_car():
    """Refiners stored before ``classes`` existed were trained on the Car-only model."""
    assert R.RefinerConfig.from_dict({"apply": ["h"]}).classes == ("Car",)
    cfg = R.RefinerConfig(classes=("Car", "Cyclist"))
    assert R.RefinerConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="classes"):
        R.RefinerConfig.from_dict({"classes": []})


def test_train_refiner_cli_reports_bad_input(tiny_folder, tmp_path, capsys):
    from sc_ros.cli import main

    assert main(["train-refiner", "--data", str(tiny_folder), "--out", str(tmp_path / "x.pt"),
                 "--apply", "h,depth"]) == 2
    assert "unknown dimension" in capsys.readouterr().err
    assert main(["train-refiner", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "x.pt")]) == 2
    assert not (tmp_path / "x.pt").exists()


def test_refiner_errors_are_reported_per_class():
    from sc_ros.train.refiner import per_class_errors

    cls = np.array(["Car", "Pedestrian", "Car", "Pedestrian", "Pedestrian"])
    gt = np.array([[1.5, 1.6, 3.9], [1.7, 0.6, 0.8], [1.5, 1.6, 3.9], [1.7, 0.6, 0.8], [1.7, 0.6, 0.8]])
    before = gt + np.array([[0.2, 0.0, 0.4], [0.1, 0.3, 0.0], [0.2, 0.0, 0.4], [0.1, 0.3, 0.0], [0.1, 0.3, 0.0]])
    after = gt + np.array([[0.05, 0.0, 0.4], [0.1, 0.1, 0.0], [0.05, 0.0, 0.4], [0.1, 0.1, 0.0], [0.1, 0.1, 0.0]])
    per = per_class_errors(cls, before, after, gt)
    assert list(per) == ["Car", "Pedestrian"]
    assert per["Car"]["examples"] == 2 and per["Pedestrian"]["examples"] == 3
    np.testing.assert_allclose(per["Car"]["median_abs_error_m"]["h"], [0.2, 0.05])
    np.testing.assert_allclose(per["Pedestrian"]["median_abs_error_m"]["w"], [0.3, 0.1])
    np.testing.assert_allclose(per["Pedestrian"]["median_abs_error_m"]["l"], [0.0, 0.0], atol=1e-12)


def test_a_checkpoint_carries_one_refiner_per_group_of_classes(tmp_path):
    """The shipped model holds two refiners (cars; pedestrians and cyclists): each refines only
    its own classes' detections, and a checkpoint whose refiners share a class is refused."""
    from sc_ros.data.synth import SynthStereoSource
    from sc_ros.model.checkpoint import CheckpointError, load_model, write_checkpoint
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    meta = load_model(default_model_path())[1]
    assert [r.cfg.classes for r in meta["dims_refiners"]] == [("Car",), ("Pedestrian", "Cyclist")]
    s = SynthStereoSource(seed=31337, n_frames=2)[1]  # cars, pedestrians and cyclists
    det = StereoDetector(default_model_path(), precision="fp32", dense_alignment="none")
    on = det.detect(s.left, s.right, s.camera)
    det.set_options(dims_refiner=False)
    off = det.detect(s.left, s.right, s.camera)
    det.set_options(dims_refiner=True)
    det.refiners[1].cfg = dataclasses.replace(det.refiners[1].cfg, classes=("Tram",))
    cars_only = det.detect(s.left, s.right, s.camera)
    assert len(on) == len(off) == len(cars_only) and {o.cls for o in on} >= {"Car", "Pedestrian"}
    for a, b, c in zip(on, off, cars_only):
        if a.cls == "Car":   # the car refiner ran in both
            assert np.allclose(c.dims, a.dims) and not np.allclose(c.dims, b.dims)
        else:                # the second refiner did not run
            assert c.dims.tolist() == b.dims.tolist() and c.box_left.tolist() == b.box_left.tolist()
    assert any(not np.allclose(a.dims, b.dims) for a, b in zip(on, off) if a.cls != "Car")
    ck = torch.load(default_model_path(), weights_only=False)
    ck["dims_refiner"][1]["config"] = dict(ck["dims_refiner"][1]["config"], classes=["Car", "Cyclist"])
    bad = write_checkpoint(tmp_path / "bad.pt", ck)
    with pytest.raises(CheckpointError, match=r"dims_refiner\[1\]: class 'Car' already has refiner \[0\]"):
        load_model(bad)


def test_train_refiner_classes_option_trains_on_those_classes_only(tiny_folder, tmp_path, capsys):
    """``--classes Car``: examples of cars only, and a refiner that says so (a checkpoint then
    carries it beside another class group's refiner); a class the model lacks is refused."""
    from sc_ros.cli import main
    from sc_ros.pipeline.detector import StereoDetector, default_model_path
    from sc_ros.train.refiner import collect

    det = StereoDetector(default_model_path(), dims_refiner=False, precision="fp32")
    every = collect(det, str(tiny_folder), match_iou=0.3)
    cars = collect(det, str(tiny_folder), match_iou=0.3, classes=("Car",))
    assert set(every["cls"].tolist()) > {"Car"}                    # these frames have cyclists too
    assert set(cars["cls"].tolist()) == {"Car"} and len(cars["cls"]) == int((every["cls"] == "Car").sum())
    out = tmp_path / "car_refiner.pt"
    assert main(["train-refiner", "--data", str(tiny_folder), "--out", str(out), "--steps", "3",
                 "--batch-size", "8", "--classes", "Car"]) == 0
    assert torch.load(out, weights_only=False)["dims_refiner"]["config"]["classes"] == ["Car"]
    assert main(["train-refiner", "--data", str(tiny_folder), "--out", str(tmp_path / "x.pt"),
                 "--classes", "Car,Tram"]) == 2
    assert "Tram not among the model's classes" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()


def test_train_refiner_pools_the_examples_of_every_data_folder(tiny_folder, tmp_path):
    """``--data`` given twice: the examples of both folders (``--limit`` per folder), and the
    record names both."""
    from sc_ros.cli import main

    def examples(*folders):
        out = tmp_path / f"r{len(folders)}.pt"
        args = ["train-refiner", "--out", str(out), "--steps", "1", "--batch-size", "4", "--limit", "2"]
        for f in folders:
            args += ["--data", str(f)]
        assert main(args) == 0
        return torch.load(out, weights_only=False)["dims_refiner"]["trained"]

    one, two = examples(tiny_folder), examples(tiny_folder, tiny_folder)
    assert one["examples"] > 0 and two["examples"] == 2 * one["examples"]
    assert two["data"] == [str(tiny_folder)] * 2


# ---- classifying refiners: which of its classes a detection is -----------------------------
def test_class_encode_decode_round_trip_and_config():
    cfg = R.RefinerConfig(classes=("Pedestrian", "Cyclist"), boxes=True, classify=True)
    assert cfg.n_out == 3 + R.N_BOX + 2 and cfg.class_slice == slice(9, 11)
    assert R.RefinerConfig.from_dict(cfg.to_dict()) == cfg
    assert R.RefinerConfig.from_dict({"classes": ["Car"]}).classify is False      # stored before classify
    with pytest.raises(ValueError, match="two classes or more"):
        R.RefinerConfig.from_dict({"classes": ["Car"], "classify": True})
    gt = np.array(["Cyclist", "Pedestrian", "Pedestrian", "Cyclist"])
    k = R.encode_classes(gt, cfg)
    np.testing.assert_array_equal(k, [1, 0, 0, 1])
    out = np.zeros((4, cfg.n_out))
    out[np.arange(4), 9 + k] = 3.0           # a logit of 3 for the encoded class
    p = R.class_probabilities(out, cfg)
    np.testing.assert_allclose(p.sum(1), 1.0)
    assert (np.asarray(cfg.classes)[p.argmax(1)] == gt).all()
    np.testing.assert_allclose(p.max(1), np.exp(3) / (np.exp(3) + 1))
    assert R.class_probabilities(out[:, :9], R.RefinerConfig(boxes=True)) is None
    with pytest.raises(ValueError, match="'Car'"):
        R.encode_classes(["Car"], cfg)
    # the logits do not change under mirroring, with or without box outputs
    rng = np.random.default_rng(3)
    full = rng.normal(size=(5, cfg.n_out))
    np.testing.assert_array_equal(R.mirror_output(full, True)[:, 9:], full[:, 9:])
    np.testing.assert_array_equal(R.mirror_output(full, True)[:, 3], -full[:, 8])
    no_boxes = rng.normal(size=(5, 3 + 6))     # 3 dims + 6 class logits: nothing to mirror
    np.testing.assert_array_equal(R.mirror_output(no_boxes, False), no_boxes)


def test_training_learns_the_class_the_crops_show():
    """A learnable toy: a bright right half of the crop means Cyclist; the dims target is zero.
    The regression outputs stay near zero while the class is learnt."""
    from sc_ros.train.refiner import class_accuracy, train

    g = torch.Generator().manual_seed(1)
    n = 128
    cyc = torch.rand(n, generator=g) < 0.5
    crops = np.full((n, 6, C.CROP_H, C.CROP_W), 60, np.uint8)
    crops[cyc.numpy(), :, :, C.CROP_W // 2:] = 200
    net = np.tile([1.7, 0.6, 0.9], (n, 1)).astype(np.float32)
    cls = np.where(cyc.numpy(), "Cyclist", "Pedestrian")
    data = {"crops": crops, "scalars": np.zeros((n, C.N_SCALARS), np.float32), "net": net, "gt": net.copy(),
            "cls": cls}
    cfg = R.RefinerConfig(apply=("h",), width=8, classes=("Pedestrian", "Cyclist"), classify=True)
    model = train(data, cfg, steps=60, batch=32, lr=3e-3, seed=0, class_weight=1.0)
    out = R.predict(model, crops, data["scalars"])
    acc = class_accuracy(R.class_probabilities(out, cfg), np.full(n, "Pedestrian"), cls, cfg)
    assert acc["refiner"] == 1.0 and acc["network"] == pytest.approx(float(np.mean(cls == "Pedestrian")))
    assert np.abs(out[:, :3]).max() < 0.05


def test_a_classifying_refiner_scales_each_detection_by_its_own_class(tmp_path):
    """A Pedestrian + Cyclist refiner whose class logits say 1 : 3 (and whose other outputs are
    zero) multiplies pedestrians' scores by 0.25 and cyclists' by 0.75, against the same refiner
    without classes; cars (another refiner) and every box stay as they were."""
    from sc_ros.data.synth import SynthStereoSource
    from sc_ros.model.checkpoint import write_checkpoint
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    ck = torch.load(default_model_path(), weights_only=False)
    plain = R.RefinerConfig(classes=("Pedestrian", "Cyclist"), boxes=True)
    classify = dataclasses.replace(plain, classify=True)

    def write(cfg, name):
        m = R.DimsRefiner(cfg)     # zero last layer: dims and boxes unchanged
        if cfg.classify:
            with torch.no_grad():
                m.fc[-1].bias[cfg.class_slice] = torch.tensor([0.0, float(np.log(3.0))])
        entry = {"config": cfg.to_dict(), "trained": {}, "state": m.state_dict()}
        return write_checkpoint(tmp_path / name, dict(ck, dims_refiner=[ck["dims_refiner"][0], entry]))

    s = SynthStereoSource(seed=31337, n_frames=2)[1]  # cars, pedestrians and cyclists
    runs = {}
    for name, cfg in (("plain.pt", plain), ("classify.pt", classify)):
        det = StereoDetector(write(cfg, name), precision="fp32", dense_alignment="none", backend="torch")
        runs[name] = det.detect(s.left, s.right, s.camera)
    a, b = runs["plain.pt"], runs["classify.pt"]
    assert len(a) == len(b) and {o.cls for o in a} >= {"Car", "Pedestrian"}
    factor = {"Car": 1.0, "Pedestrian": 0.25, "Cyclist": 0.75}
    for x, y in zip(a, b):
        assert x.cls == y.cls and x.box_left.tolist() == y.box_left.tolist()
        assert y.score == pytest.approx(x.score * factor[x.cls], rel=1e-5)
        assert y.detection_score == pytest.approx(x.detection_score * factor[x.cls], rel=1e-5)


def test_train_refiner_classify_cli_caches_its_examples(tiny_folder, tmp_path, capsys):
    """``--classify --cache``: a refiner with class logits, its accuracy reported on --val, and a
    second run with the same inputs loads the examples instead of collecting them."""
    from sc_ros.cli import main

    cache = tmp_path / "examples.npz"
    args = ["train-refiner", "--data", str(tiny_folder), "--val", str(tiny_folder), "--steps", "2",
            "--batch-size", "4", "--classes", "Pedestrian,Cyclist", "--classify", "--boxes", "--cache", str(cache)]
    assert main(args + ["--out", str(tmp_path / "a.pt")]) == 0
    first = capsys.readouterr().out
    assert cache.exists() and "examples loaded" not in first and "val class:" in first
    assert main(args + ["--out", str(tmp_path / "b.pt")]) == 0
    assert "examples loaded from" in capsys.readouterr().out
    a = torch.load(tmp_path / "a.pt", weights_only=False)["dims_refiner"]
    b = torch.load(tmp_path / "b.pt", weights_only=False)["dims_refiner"]
    assert a["config"]["classify"] and a["trained"]["examples"] == b["trained"]["examples"] > 0
    assert 0.0 <= a["trained"]["val"]["class_accuracy"]["refiner"] <= 1.0
    # other inputs: collected again (and the cache rewritten)
    assert main(args[:-2] + ["--cache", str(cache), "--limit", "1", "--out", str(tmp_path / "c.pt")]) == 0
    assert "examples loaded" not in capsys.readouterr().out
