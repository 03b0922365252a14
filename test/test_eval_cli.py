"""``sc-ros eval`` end to end on KITTI-layout folders, and the loader's file rules."""

import json

import numpy as np
import pytest

from sc_ros.cli import main
from sc_ros.data.kitti_label import KittiFormatError
from sc_ros.eval import report
from sc_ros.eval.kitti import DIFFICULTIES, evaluate
from sc_ros.eval.loader import gt_right_boxes, load_kitti_dirs, png_size
from sc_ros.eval.synthetic import make_split, write_split
from sc_ros.geometry import box3d


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    split = make_split(60, seed=11)
    paths = write_split(root, split)
    return split, paths


def _copy_tree(paths, tmp_path):
    import shutil

    out = {}
    for k in ("label_2", "calib", "results", "results_right"):
        out[k] = tmp_path / k
        shutil.copytree(paths[k], out[k])
    out["split"] = tmp_path / "val.txt"
    shutil.copy(paths["split"], out["split"])
    return out


def test_cli_json_table_and_plots(dataset, tmp_path, capsys):
    split, p = dataset
    out = tmp_path / "res.json"
    plots = tmp_path / "plots"
    rc = main(["eval", "--gt", str(p["label_2"]), "--pred", str(p["results"]), "--split", str(p["split"]),
               "--json", str(out), "--plots", str(plots), "--pred-right", str(p["results_right"])])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "Car AP_R40@0.70, 0.70, 0.70 (official):" in cap.out
    assert "Pedestrian AP_R11@0.50, 0.25, 0.25 (loose):" in cap.out
    assert "stereo_right AP:" in cap.out
    data = json.loads(out.read_text())
    assert set(data) == {"official", "loose"}
    assert set(data["official"]) == {"Car", "Pedestrian", "Cyclist"}
    assert set(data["official"]["Car"]) == {"bbox", "aos", "bev", "3d", "stereo_left", "stereo_right", "stereo"}
    assert set(data["loose"]["Cyclist"]["3d"]) == {"R11", "R40"}
    assert set(data["loose"]["Cyclist"]["3d"]["R40"]) == set(DIFFICULTIES)
    # Same numbers as the pure function on the same files.
    inp = load_kitti_dirs(p["label_2"], p["results"], p["split"], pred_right_dir=p["results_right"])
    res = evaluate(inp.gt, inp.pred, gt_right=inp.gt_right, dt_right=inp.pred_right)
    assert data == report.to_json(res)
    assert 20 < data["official"]["Car"]["bbox"]["R40"]["moderate"] < 100
    pngs = sorted(plots.glob("*.png"))
    assert len(pngs) == 2 * 3 * 7
    assert all(x.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for x in pngs)
    assert not list(tmp_path.glob(".*tmp")) and not list(plots.glob(".*"))


def test_cli_defaults_and_classes(dataset, capsys, tmp_path):
    _, p = dataset
    out = tmp_path / "r.json"
    # No split: every GT file; no --pred-right: no stereo metrics.
    assert main(["eval", "--gt", str(p["label_2"]), "--pred", str(p["results"]), "--classes", "car,Van",
                 "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data["official"]) == {"Car", "Van"}
    assert set(data["official"]["Car"]) == {"bbox", "aos", "bev", "3d"}
    capsys.readouterr()
    assert main(["eval", "--gt", str(p["label_2"]), "--pred", str(p["results"]), "--classes", "Tram"]) == 1
    assert "Tram" in capsys.readouterr().err


def test_missing_and_extra_prediction_files(dataset, tmp_path, capsys):
    split, p0 = dataset
    p = _copy_tree(p0, tmp_path)
    for img_id in split.ids[:3]:
        (p["results"] / f"{img_id}.txt").unlink()
        (p["results_right"] / f"{img_id}.txt").unlink()
    (p["results"] / "999999.txt").write_text("Car 0 0 0 1 1 50 50 1.5 1.6 3.9 0 1.6 10 0 0.99\n")
    # An empty file (and its empty right-box file) is simply an image without detections.
    (p["results"] / f"{split.ids[3]}.txt").write_text("\n")
    (p["results_right"] / f"{split.ids[3]}.txt").write_text("")
    inp = load_kitti_dirs(p["label_2"], p["results"], p["split"], pred_right_dir=p["results_right"])
    assert len(inp.warnings) == 3          # missing files, the extra file, nominal image size
    assert any("3 of 60 prediction file(s) missing" in w for w in inp.warnings)
    assert any("1 prediction file(s)" in w and "999999" in w for w in inp.warnings)
    assert inp.ids == split.ids and all(inp.pred[k] == [] for k in range(4))
    assert inp.pred_right[3].shape == (0, 4)
    # Missing = empty: same as evaluating with those detections removed in memory.
    ref = load_kitti_dirs(p0["label_2"], p0["results"], p0["split"])
    for k in range(4):
        ref.pred[k] = []
    assert report.to_json(evaluate(inp.gt, inp.pred)) == report.to_json(evaluate(ref.gt, ref.pred))
    rc = main(["eval", "--gt", str(p["label_2"]), "--pred", str(p["results"]), "--split", str(p["split"])])
    err = capsys.readouterr().err
    assert rc == 0 and err.count("warning:") == 2


def test_no_prediction_file_for_any_id_is_an_error(dataset, tmp_path, capsys):
    """A wrong --pred folder (no file for any GT id) must not score 0 AP and exit 0."""
    _, p = dataset
    wrong = tmp_path / "wrong"
    wrong.mkdir()
    (wrong / "notes.txt").write_text("")
    with pytest.raises(FileNotFoundError, match="no prediction file for any") as exc:
        load_kitti_dirs(p["label_2"], wrong, p["split"])
    assert str(wrong) in str(exc.value) and str(p["label_2"]) in str(exc.value)
    assert main(["eval", "--gt", str(p["label_2"]), "--pred", str(wrong), "--split", str(p["split"])]) == 1
    err = capsys.readouterr().err
    assert str(wrong) in err and str(p["label_2"]) in err


def test_malformed_lines_name_file_and_line(dataset, tmp_path, capsys):
    split, p0 = dataset
    p = _copy_tree(p0, tmp_path)
    f = p["results"] / f"{split.ids[4]}.txt"
    lines = f.read_text().splitlines()
    lines.insert(1, "Car 0 0 0.1 10 10 x 50 1.5 1.6 3.9 0 1.6 10 0 0.9")
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(KittiFormatError, match=rf"{f.name}:2:"):
        load_kitti_dirs(p["label_2"], p["results"], p["split"])
    assert main(["eval", "--gt", str(p["label_2"]), "--pred", str(p["results"])]) == 1
    assert f"{f}:2:" in capsys.readouterr().err
    # A result line without a score.
    lines[1] = "Car 0 0 0.1 10 10 40 50 1.5 1.6 3.9 0 1.6 10 0"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(KittiFormatError, match=rf"{f.name}:2: result line has no score"):
        load_kitti_dirs(p["label_2"], p["results"], p["split"])
    # Missing ground truth for an id of the split.
    (p["label_2"] / f"{split.ids[0]}.txt").unlink()
    with pytest.raises(FileNotFoundError, match="ground truth file missing"):
        load_kitti_dirs(p["label_2"], p["results"], p["split"])


def test_right_box_file_rules(dataset, tmp_path):
    split, p0 = dataset
    p = _copy_tree(p0, tmp_path)
    img = next(i for i, d in zip(split.ids, split.pred) if len(d) >= 2)
    r = p["results_right"] / f"{img}.txt"
    lines = r.read_text().splitlines()
    r.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(KittiFormatError, match="right boxes for"):
        load_kitti_dirs(p["label_2"], p["results"], p["split"], pred_right_dir=p["results_right"])
    other = "Pedestrian" if not lines[1].startswith("Pedestrian") else "Cyclist"
    lines[1] = other + lines[1][lines[1].index(" "):]
    r.write_text("\n".join(lines) + "\n")
    with pytest.raises(KittiFormatError, match=rf"{r.name}:2: type {other} differs"):
        load_kitti_dirs(p["label_2"], p["results"], p["split"], pred_right_dir=p["results_right"])
    # Without a calib folder next to label_2 (and no --calib) the GT right boxes cannot be made.
    (p["calib"]).rename(tmp_path / "elsewhere")
    with pytest.raises(FileNotFoundError, match="calib"):
        load_kitti_dirs(p["label_2"], p["results"], p["split"], pred_right_dir=p0["results_right"])
    inp = load_kitti_dirs(p["label_2"], p["results"], p["split"], calib_dir=tmp_path / "elsewhere",
                          pred_right_dir=p0["results_right"])
    assert inp.gt_right is not None and len(inp.gt_right) == len(split.ids)


def test_gt_right_boxes_are_p3_projections(dataset, tmp_path):
    """GT right boxes: the labelled 3D box through P3, clipped to the image (size from image_3)."""
    import cv2

    split, p0 = dataset
    p = _copy_tree(p0, tmp_path)
    (tmp_path / "image_3").mkdir()
    img = split.ids[7]
    cv2.imwrite(str(tmp_path / "image_3" / f"{img}.png"), np.zeros((300, 1000, 3), np.uint8))
    assert png_size(tmp_path / "image_3" / f"{img}.png") == (1000, 300)
    inp = load_kitti_dirs(p["label_2"], p["results"], p["split"], pred_right_dir=p["results_right"])
    k = split.ids.index(img)
    labels = inp.gt[k]
    cam = split.camera
    for lab, rb in zip(labels, inp.gt_right[k]):
        if lab.type == "DontCare":
            assert np.all(rb == 0)
            continue
        uv = cam.project(box3d.corners(lab.dims[None], lab.location[None], np.array([lab.rotation_y]))[0], "right")
        if np.all(rb == 0):
            continue                       # not visible in the right image
        want = np.clip([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()], 0, [999, 299, 999, 299])
        np.testing.assert_allclose(rb, want, atol=1e-6)
    # The same image at KITTI size differs only by the clip limits.
    big = type(cam)(cam.P_left, cam.P_right, 1242, 375)
    assert gt_right_boxes(labels, big).shape == (len(labels), 4)
    assert sum("nominal" in w for w in inp.warnings) == 1


def test_devkit_data_subfolder(dataset, tmp_path):
    """``--pred results/<name>`` with the files in ``data/`` (the devkit's layout) works too."""
    import shutil

    split, p = dataset
    shutil.copytree(p["results"], tmp_path / "mine" / "data")
    a = load_kitti_dirs(p["label_2"], tmp_path / "mine", p["split"])
    b = load_kitti_dirs(p["label_2"], p["results"], p["split"])
    from sc_ros.data.kitti_label import format_label_line

    lines = [[format_label_line(x) for x in f] for f in a.pred]
    assert lines == [[format_label_line(x) for x in f] for f in b.pred]
    assert sum(map(len, lines)) > 100 and not a.warnings


def test_output_into_a_closed_pipe_is_not_an_error(dataset):
    """``sc-ros eval ... | head -1``: the reader is gone before the table is printed; the command
    ends quietly with rc 0 (no BrokenPipeError traceback)."""
    import os
    import subprocess

    from executables import find_executable

    split, p = dataset
    exe = find_executable("sc-ros")
    r, w = os.pipe()
    os.close(r)  # the reader has already exited: every write fails with EPIPE
    try:
        res = subprocess.run([exe, "eval", "--gt", str(p["label_2"]), "--pred", str(p["results"]),
                              "--split", str(p["split"])], stdout=w, stderr=subprocess.PIPE, timeout=120)
    finally:
        os.close(w)
    err = res.stderr.decode()
    assert res.returncode == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err
