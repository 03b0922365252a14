"""models/error_analysis.py: the per-dimension diagnostics and single-dimension substitution."""

import importlib.util
from pathlib import Path

import numpy as np

from sc_ros.data.kitti_label import KittiLabel, write_label_file

_SPEC = importlib.util.spec_from_file_location(
    "error_analysis", Path(__file__).resolve().parents[1] / "models" / "error_analysis.py")
ea = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(ea)


def _frames(n_frames=12, seed=0):
    """GT cars with varied dims; detections: h exact, w close, l stuck near the prior."""
    rng = np.random.default_rng(seed)
    gt, dt = [], []
    for _ in range(n_frames):
        g, d = [], []
        for k in range(3):
            dims = np.array([1.53, 1.63, 3.88]) + rng.normal(0, [0.14, 0.10, 0.43])
            loc = np.array([-4.0 + 4.0 * k, 1.6, 10.0 + 5.0 * k])
            box = np.array([100.0 + 300 * k, 150.0, 200.0 + 300 * k, 230.0])
            g.append(KittiLabel("Car", bbox=box, dims=dims, location=loc, rotation_y=0.1, alpha=0.1))
            est = np.array([dims[0], dims[1] + rng.normal(0, 0.02), 3.88 + rng.normal(0, 0.02)])
            d.append(KittiLabel("Car", bbox=box + 1.0, dims=est, location=loc * 1.01, rotation_y=0.1,
                                alpha=0.1, score=0.9))
        gt.append(g)
        dt.append(d)
    return gt, dt


def test_dimension_stats_separate_resolved_from_unresolved_dimensions():
    gt, dt = _frames()
    st = ea.dimension_stats(gt, dt)
    assert st["h"]["n"] == 36
    assert st["h"]["correlation"] > 0.999 and st["h"]["median_abs_error"] < 1e-9
    assert st["w"]["correlation"] > 0.9
    # l predicted at the prior: small spread, no correlation, error of the GT spread's order
    assert st["l"]["pred_std"] < 0.05 < 0.3 < st["l"]["gt_std"]
    assert abs(st["l"]["correlation"]) < 0.5
    assert st["l"]["median_abs_error"] > 0.1


def test_single_dimension_substitution_replaces_only_that_dimension():
    gt, dt = _frames(n_frames=2)
    sub = ea._substitute(gt, dt, ("l",))
    for g, d, s in zip(gt, dt, sub):
        for gl, dl, sl in zip(g, d, s):
            assert sl.dims[2] == gl.dims[2]
            assert sl.dims[0] == dl.dims[0] and sl.dims[1] == dl.dims[1]
            assert np.array_equal(sl.location, dl.location)
    assert dt[0][0].dims[2] != gt[0][0].dims[2]  # the input is left as it was


def test_report_lists_the_dimension_table(tmp_path, capsys):
    gt, dt = _frames(n_frames=4)
    (tmp_path / "gt").mkdir()
    (tmp_path / "pred").mkdir()
    for i, (g, d) in enumerate(zip(gt, dt)):
        write_label_file(tmp_path / "gt" / f"{i:06d}.txt", g)
        write_label_file(tmp_path / "pred" / f"{i:06d}.txt", d)
    ea.main(str(tmp_path / "gt"), str(tmp_path / "pred"))
    lines = capsys.readouterr().out.splitlines()
    # the substitution table has one row per dimension too
    assert any(line.startswith("| l | ") and line.count("|") == 4 for line in lines)
    head = next(i for i, line in enumerate(lines) if line.startswith("| dimension |"))
    rows = [line.split("|")[1:-1] for line in lines[head + 2:head + 5]]
    assert [r[0].strip() for r in rows] == ["h", "w", "l"]
    assert all(r[1].strip() == "12" for r in rows)
    assert float(rows[0][5]) > 0.99 and float(rows[2][4]) < 0.05  # h resolved; l at the prior
