"""``sc-ros synth``: KITTI layout, split files, preview, bit-identical output for the same seed."""

import json

import numpy as np

from sc_ros.cli import main
from sc_ros.data.kitti import KittiObjectDataset, read_image, read_split


def _files(root):
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_synth_writes_kitti_layout_deterministically(tmp_path, capsys):
    args = ["synth", "--frames", "4", "--seed", "9", "--width", "320", "--height", "96", "--val-fraction", "0.25"]
    assert main(args + ["--out", str(tmp_path / "a"), "--preview", str(tmp_path / "prev.png")]) == 0
    assert "wrote 4 frames" in capsys.readouterr().out
    assert main(args + ["--out", str(tmp_path / "b"), "--workers", "2"]) == 0
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a == b                                        # same seed: bit-identical files, any --workers
    for sub in ("image_2", "image_3", "label_2", "calib"):
        assert sorted(p.name for p in (tmp_path / "a" / "training" / sub).iterdir()) == \
            [f"00000{i}.{'png' if sub.startswith('image') else 'txt'}" for i in range(4)]
    train = read_split(tmp_path / "a" / "ImageSets" / "train.txt")
    val = read_split(tmp_path / "a" / "ImageSets" / "val.txt")
    assert len(train) == 3 and len(val) == 1 and sorted(train + val) == [f"00000{i}" for i in range(4)]
    ds = KittiObjectDataset(tmp_path / "a", split="train", classes=None)
    s = ds[0]
    assert s.left.shape == (96, 320, 3) and abs(s.camera.fx - 721.5377 * 320 / 1242) < 1e-9
    info = json.loads((tmp_path / "a" / "synth.json").read_text())
    assert info["seed"] == 9 and info["labels"]["images"] == 4
    prev = read_image(tmp_path / "prev.png")
    assert prev.shape[1] == 2 * (320 + 4) and prev.std() > 10
    # a different seed gives different images
    assert main(["synth", "--frames", "1", "--seed", "10", "--width", "320", "--height", "96",
                 "--out", str(tmp_path / "c")]) == 0
    img_a = read_image(tmp_path / "a" / "training" / "image_2" / "000000.png")
    assert not np.array_equal(img_a, read_image(tmp_path / "c" / "training" / "image_2" / "000000.png"))


def test_synth_argument_errors(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path / "x"), "--frames", "0"]) == 2
    assert "--frames must be >= 1" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path / "x"), "--val-fraction", "1.5"]) == 2
    assert main(["synth", "--frames", "1", "--width", "160", "--height", "48", "--out", str(tmp_path / "y")]) == 0
    assert main(["synth", "--frames", "1", "--width", "160", "--height", "48", "--out", str(tmp_path / "y")]) == 2
    assert "already holds a dataset" in capsys.readouterr().err
    assert main(["synth", "--frames", "1", "--width", "160", "--height", "48", "--out", str(tmp_path / "y"),
                 "--force"]) == 0


def test_synth_rig_presets_and_random_rigs(tmp_path, capsys):
    """``--rig``: a preset sets size and calibration; ``random`` gives each frame its own rig;
    ``--rig`` with an explicit size, or an unknown rig, is an argument error."""
    from sc_ros.data.rigs import PRESETS, frame_rig

    assert main(["synth", "--frames", "1", "--seed", "3", "--rig", "vga_b006", "--out", str(tmp_path / "v")]) == 0
    s = KittiObjectDataset(tmp_path / "v", split=None, classes=None)[0]
    assert s.left.shape == (480, 640, 3) and abs(s.camera.fx - 380.0) < 1e-9 and abs(s.camera.baseline - 0.06) < 1e-9
    info = json.loads((tmp_path / "v" / "synth.json").read_text())
    assert info["rig"] == PRESETS["vga_b006"].to_dict() and (info["width"], info["height"]) == (640, 480)
    assert main(["synth", "--frames", "3", "--seed", "3", "--rig", "random", "--out", str(tmp_path / "r")]) == 0
    ds = KittiObjectDataset(tmp_path / "r", split=None, classes=None)
    for i in range(3):
        rig, s = frame_rig("random", 3, i), ds[i]
        assert (s.width, s.height) == (rig.width, rig.height)
        assert abs(s.camera.fx - rig.fx) < 1e-6 and abs(s.camera.baseline - rig.baseline) < 1e-6
    assert json.loads((tmp_path / "r" / "synth.json").read_text())["rig"]["name"] == "random"
    capsys.readouterr()
    assert main(["synth", "--frames", "1", "--rig", "kitti", "--width", "640", "--out", str(tmp_path / "x")]) == 2
    assert "leave out --width/--height" in capsys.readouterr().err
    assert main(["synth", "--frames", "1", "--rig", "zed2", "--out", str(tmp_path / "x")]) == 2
    assert "unknown rig 'zed2'" in capsys.readouterr().err
    # a user's own rig by its spec: size, calibration and the record in synth.json
    spec = "800x600:fx=500:b=0.1:height=0.6"
    assert main(["synth", "--frames", "1", "--seed", "3", "--rig", spec, "--out", str(tmp_path / "s")]) == 0
    s = KittiObjectDataset(tmp_path / "s", split=None, classes=None)[0]
    assert s.left.shape == (600, 800, 3) and abs(s.camera.fx - 500.0) < 1e-9 and abs(s.camera.baseline - 0.1) < 1e-9
    rec = json.loads((tmp_path / "s" / "synth.json").read_text())["rig"]
    assert rec["name"] == spec and rec["camera_height"] == 0.6 and rec["pitch_deg"] == 0.0
    assert main(["synth", "--frames", "1", "--rig", "800x600:fx=500:b=0", "--out", str(tmp_path / "y")]) == 2
    assert "baseline b=0 outside" in capsys.readouterr().err
    # --supersample: recorded in synth.json (3 by default), 1 = one sample per pixel, out of range refused
    assert json.loads((tmp_path / "v" / "synth.json").read_text())["supersample"] == 3
    assert main(["synth", "--frames", "1", "--seed", "3", "--supersample", "1", "--out", str(tmp_path / "one")]) == 0
    one = KittiObjectDataset(tmp_path / "one", split=None, classes=None)[0]
    from sc_ros.data.synth import SynthConfig, generate_frame

    assert np.array_equal(one.left, generate_frame(3, 0, SynthConfig(supersample=1)).sample.left)
    assert json.loads((tmp_path / "one" / "synth.json").read_text())["supersample"] == 1
    assert main(["synth", "--frames", "1", "--supersample", "9", "--out", str(tmp_path / "z")]) == 2
    assert "--supersample must be in 1..4" in capsys.readouterr().err


def test_synth_scene_knobs(tmp_path, capsys):
    """``--scene KEY=VALUE`` reaches the scene sampler (more pedestrians and cyclists than the
    default scenes of the same seed), is recorded in synth.json, and a bad knob is an error."""
    base = ["synth", "--frames", "6", "--seed", "5"]
    assert main(base + ["--out", str(tmp_path / "d")]) == 0
    assert main(base + ["--out", str(tmp_path / "p"), "--scene", "pedestrian_rate=4", "--scene", "cyclist_prob=1",
                        "--scene", "cyclist_rate=3"]) == 0

    def count(root, cls):
        ds = KittiObjectDataset(root, split=None, classes=None)
        return sum(lab.type == cls for i in range(len(ds)) for lab in ds.labels(i))

    assert count(tmp_path / "p", "Pedestrian") > 2 * max(1, count(tmp_path / "d", "Pedestrian"))
    assert count(tmp_path / "p", "Cyclist") >= 6 > count(tmp_path / "d", "Cyclist")
    scene = json.loads((tmp_path / "p" / "synth.json").read_text())["scene"]
    assert scene["pedestrian_rate"] == 4.0 and scene["cyclist_prob"] == 1.0 and scene["cyclist_rate"] == 3.0
    capsys.readouterr()
    assert main(base + ["--out", str(tmp_path / "x"), "--scene", "pedestrians=4"]) == 2
    assert "--scene 'pedestrians=4'" in capsys.readouterr().err
    assert main(base + ["--out", str(tmp_path / "x"), "--scene", "cyclist_prob=lots"]) == 2
    assert "not a number" in capsys.readouterr().err
