"""``sc-ros eval-rigs``: depth-error bookkeeping and the command end to end on a few frames."""

import json

import numpy as np
import pytest

from sc_ros.cli import main
from sc_ros.data.kitti_label import KittiLabel
from sc_ros.pipeline.eval_rigs import depth_table, match_depth_errors, sigma_z


def _lab(cls, box, z, score=None):
    return KittiLabel(cls, 0.0, 0, 0.0, np.array(box, float), np.array([1.5, 1.6, 3.9]), np.array([0.0, 1.6, z]),
                      0.0, score=score)


def test_sigma_z_is_half_a_pixel_of_disparity():
    fb = 384.0
    z = np.array([10.0, 40.0])
    # disparity d = fb / z; half a pixel less moves the depth by about z^2 * 0.5 / fb
    exact = fb / (fb / z - 0.5) - z
    np.testing.assert_allclose(sigma_z(z, fb), z ** 2 * 0.5 / fb)
    np.testing.assert_allclose(sigma_z(z, fb), exact, rtol=0.06)


def test_matching_takes_each_ground_truth_once_by_score_and_class():
    gt = [_lab("Car", [100, 100, 200, 180], 12.0), _lab("Car", [400, 100, 480, 160], 31.0),
          _lab("Pedestrian", [300, 90, 320, 150], 9.0)]
    dt = [_lab("Car", [102, 101, 201, 181], 12.8, 0.9),   # matches car 1: error 0.8
          _lab("Car", [101, 100, 199, 179], 15.0, 0.5),   # same car, lower score: not used
          _lab("Car", [402, 101, 481, 161], 30.0, 0.7),   # car 2: error 1.0
          _lab("Car", [300, 90, 320, 150], 9.0, 0.8)]     # on the pedestrian: wrong class
    pairs = match_depth_errors(gt, dt)
    assert sorted(pairs) == [(12.0, pytest.approx(0.8)), (31.0, pytest.approx(1.0))]
    rows = depth_table(pairs, 384.0)
    by_bin = {tuple(r["bin_m"]): r for r in rows}
    assert by_bin[(10.0, 20.0)]["n"] == 1 and by_bin[(10.0, 20.0)]["median_abs_dz_m"] == pytest.approx(0.8)
    assert by_bin[(30.0, 40.0)]["ratio"] == pytest.approx(1.0 / (31.0 ** 2 * 0.5 / 384.0))
    assert by_bin[(0.0, 10.0)]["n"] == 0 and by_bin[(0.0, 10.0)]["ratio"] is None


def test_eval_rigs_end_to_end(tmp_path, capsys):
    out = tmp_path / "er"
    js = tmp_path / "rigs.json"
    assert main(["eval-rigs", "--rigs", "kitti,hd720_b012", "--frames", "2", "--seed", "4", "--out", str(out),
                 "--json", str(js), "--precision", "fp32", "--workers", "2"]) == 0
    text = capsys.readouterr().out
    assert "kitti" in text and "hd720_b012" in text and "sigma_z" in text
    doc = json.loads(js.read_text())
    hd = doc["rigs"]["hd720_b012"]
    assert hd["frames"] == 2 and hd["network_input"] == [672, 384] and not hd["budget_limited"]
    assert hd["focal_baseline_px_m"] == pytest.approx(700 * 0.12)
    assert doc["rigs"]["kitti"]["network_input"] == [640, 192]
    for r in doc["rigs"].values():
        assert 0.0 <= r["car_ap2d"] <= 100.0 and len(r["depth"]) == 6
    # result files as `sc-ros detect` writes them, rendered data reused on a second run
    assert len(list((out / "hd720_b012" / "pred").glob("*.txt"))) == 2
    stamp = (out / "kitti" / "data" / "synth.json").stat().st_mtime_ns
    assert main(["eval-rigs", "--rigs", "kitti", "--frames", "2", "--seed", "4", "--out", str(out),
                 "--precision", "fp32"]) == 0
    assert (out / "kitti" / "data" / "synth.json").stat().st_mtime_ns == stamp
    assert main(["eval-rigs", "--rigs", "kitti,phone", "--out", str(out)]) == 2
    assert "unknown rig 'phone'" in capsys.readouterr().err
    assert main(["eval-rigs", "--rigs", "640x480:fx=380", "--out", str(out)]) == 2
    assert "b= missing" in capsys.readouterr().err
