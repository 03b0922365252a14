"""``sc-ros detect`` end to end: a KITTI-layout folder in, one result file per image of the split
out (empty files included), parallel right-box files, readable by ``sc-ros eval``."""

import json
import subprocess

import pytest
from executables import find_executable

from sc_ros.data.kitti_label import read_label_file

SC_ROS = find_executable("sc-ros")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    subprocess.run([SC_ROS, "synth", "--out", str(root), "--frames", "4", "--seed", "99", "--val-fraction", "0.5"],
                   check=True, capture_output=True, timeout=300)
    return root


def _detect(dataset, out, *extra):
    return subprocess.run([SC_ROS, "detect", "--data", str(dataset), "--split", "val", "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=300)


def test_detect_writes_one_result_file_per_split_image_and_eval_reads_them(dataset, tmp_path):
    ids = (dataset / "ImageSets" / "val.txt").read_text().split()
    assert len(ids) == 2
    out = tmp_path / "res"
    res = _detect(dataset, out, "--orientation", "network", "--keypoints", "one")
    assert res.returncode == 0, res.stderr
    assert sorted(p.stem for p in out.glob("*.txt")) == sorted(ids)  # only the split, every image
    assert sorted(p.stem for p in (out / "right").glob("*.txt")) == sorted(ids)
    n = 0
    for i in ids:
        left = read_label_file(out / f"{i}.txt")
        right = read_label_file(out / "right" / f"{i}.txt")
        assert len(left) == len(right)
        assert all(lab.score is not None and 0.0 <= lab.score <= 1.0 for lab in left)
        assert all(a.type == b.type and a.score == b.score for a, b in zip(left, right))
        n += len(left)
    assert n > 0 and f"{len(ids)} images, {n} detections" in res.stdout
    ev = subprocess.run([SC_ROS, "eval", "--gt", str(dataset / "training" / "label_2"), "--pred", str(out),
                         "--split", str(dataset / "ImageSets" / "val.txt"), "--pred-right", str(out / "right"),
                         "--classes", "Car", "--json", str(tmp_path / "ap.json")],
                        capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr
    ap = json.loads((tmp_path / "ap.json").read_text())
    assert ap["official"]["Car"]["bbox"]["R40"]["moderate"] > 0.0  # the shipped model finds cars


def test_images_without_detections_get_empty_files(dataset, tmp_path):
    out = tmp_path / "empty"
    res = _detect(dataset, out, "--score-threshold", "1.0", "--align", "none")
    assert res.returncode == 0, res.stderr
    files = sorted(out.glob("*.txt"))
    assert len(files) == 2 and all(f.read_text() == "" for f in files)
    assert all(f.read_text() == "" for f in (out / "right").glob("*.txt"))


def test_bad_arguments_are_rejected(dataset, tmp_path):
    res = _detect(dataset, tmp_path / "x", "--orientation", "sideways")
    assert res.returncode == 2 and "--orientation" in res.stderr
    res = _detect(tmp_path / "missing", tmp_path / "y")
    assert res.returncode == 2 and "missing: no image_2 folder" in res.stderr and "Traceback" not in res.stderr
    res = subprocess.run([SC_ROS, "detect", "--data", str(dataset), "--out", str(tmp_path / "z"), "--checkpoint",
                          str(tmp_path / "nope.pt")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "nope.pt" in res.stderr and "Traceback" not in res.stderr
    # detector options reach the detector under their parameter names, and are checked there
    res = _detect(dataset, tmp_path / "w", "--occlusion-min-row-overlap", "1.5")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "occlusion_min_row_overlap must be a fraction of the box's rows in 0..1, got 1.5" in res.stderr
    assert not (tmp_path / "y").exists() and not (tmp_path / "z").exists() and not (tmp_path / "w").exists()
