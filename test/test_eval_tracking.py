"""`sc-ros eval-tracking` (sc_ros/eval/tracking.py): TrackEval on hand-made tracks, velocities."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sc_ros.data.kitti_label import KittiLabel
from sc_ros.data.kitti_tracking import format_tracking_line, pose_text, read_track_file, rows_by_frame
from sc_ros.eval.tracking import evaluate_tracking, gt_velocities, oracle_ids, velocity_pairs


def _line(frame, tid, cls, box, z=20.0, score=None, vel=()):
    lab = KittiLabel(cls, 0.0, 0, 0.0, np.array(box, float), np.array([1.5, 1.6, 3.9]), np.array([0.0, 1.6, z]),
                     0.0, score)
    return format_tracking_line(frame, tid, lab, vel)


A, B, C = (100, 100, 200, 200), (400, 100, 500, 200), (600, 100, 700, 200)   # 100 px tall boxes


@pytest.fixture
def pair(tmp_path):
    gt = tmp_path / "gt" / "training" / "label_02"
    pred = tmp_path / "pred"
    gt.mkdir(parents=True)
    pred.mkdir()
    g = [_line(f, 1, "Car", A) for f in range(4)]                      # one car, frames 0-3
    g += [_line(0, 2, "Van", C)]                                         # a van: Car's distractor
    g += [_line(f, 3, "Cyclist", B) for f in (5, 6)]                     # a cyclist, frames 5-6
    g += [_line(f, 4, "Pedestrian", A) for f in (5, 6)]                  # a pedestrian nobody tracks
    (gt / "0000.txt").write_text("\n".join(g) + "\n")
    p = [_line(f, 10, "Car", A, score=0.9) for f in (0, 1)]             # the car, id 10 ...
    p += [_line(f, 11, "Car", A, score=0.9) for f in (2, 3)]            # ... then id 11 (one switch)
    p += [_line(0, 12, "Car", B, score=0.9)]                            # a false positive
    p += [_line(0, 13, "Car", C, score=0.9)]                            # on the van: ignored
    p += [_line(f, 20, "Cyclist", B, score=0.8) for f in (5, 6)]        # the cyclist, exactly
    (pred / "0000.txt").write_text("\n".join(p) + "\n")
    return tmp_path / "gt", pred


def test_trackeval_hota_of_a_hand_made_pair(pair):
    """Car: every result box equals its GT box (IoU 1), so at every localisation threshold alpha
    the 4 GT car detections are TPs, the box on the van is removed (distractor class) and the
    box at B is the only FP: DetA = TP / (TP + FN + FP) = 4 / 5. Association, per TP c with GT id
    g and result id r: A(c) = TPA / (TPA + FNA + FPA); frames 0-1 (g=1, r=10): TPA 2, FNA 2
    (g's other TPs, matched to r=11), FPA 0 -> 1/2; frames 2-3 the same -> AssA = 1/2.
    HOTA = mean over alpha of sqrt(DetA * AssA) = sqrt(0.4) = 63.246 %. CLEAR: one ID switch,
    MOTA = 1 - (FN + FP + IDSW) / GT = 1 - (0 + 1 + 1) / 4 = 50 %.
    Cyclist (no distractors, the pedestrian is another class): one exact track -> HOTA 100;
    Pedestrian: one GT track, no result -> HOTA 0."""
    gt, pred = pair
    r = evaluate_tracking(gt, pred)
    assert r["Car"]["HOTA"] == pytest.approx(100 * np.sqrt(0.4), abs=1e-6)
    assert r["Car"]["DetA"] == pytest.approx(80.0) and r["Car"]["AssA"] == pytest.approx(50.0)
    assert r["Car"]["MOTA"] == pytest.approx(50.0)
    assert r["Car"]["IDSW"] == 1 and r["Car"]["GT_IDs"] == 1 and r["Car"]["CLR_FP"] == 1
    assert r["Car"]["IDSW_per_100_gt_tracks"] == pytest.approx(100.0)
    assert r["Cyclist"]["HOTA"] == pytest.approx(100.0) and r["Cyclist"]["GT_IDs"] == 1
    assert r["Pedestrian"]["HOTA"] == pytest.approx(0.0) and r["Pedestrian"]["GT_IDs"] == 1


def test_oracle_ids_give_each_detection_its_ground_truths_id(pair, tmp_path):
    """The association bound on the hand-made pair: the car's four boxes (ids 10, 10, 11, 11) all
    take GT id 1 (AssA 1, no switch; the FP at B stays: DetA 4/5, HOTA sqrt(0.8)); the box on the
    van takes the van's id (a distractor, still removed); of a pedestrian reported twice in frame 5
    (as a pedestrian and as a cyclist, same box) the pedestrian takes the GT id: Pedestrian DetA
    1/2, AssA 1/2 (frame 6 is missed) -> HOTA 50 %."""
    gt, pred = pair
    extra = [_line(5, 30, "Pedestrian", A, score=0.7), _line(5, 31, "Cyclist", A, score=0.6)]
    (pred / "0000.txt").write_text((pred / "0000.txt").read_text() + "\n".join(extra) + "\n")
    out = oracle_ids(gt, pred, tmp_path / "oracle")
    rows = rows_by_frame(read_track_file(out / "0000.txt"))
    ids = {(f, r.label.type, tuple(r.label.bbox)): r.track_id for f, rs in rows.items() for r in rs}
    assert [ids[(f, "Car", A)] for f in range(4)] == [1, 1, 1, 1] and ids[(0, "Car", C)] == 2
    assert ids[(5, "Pedestrian", A)] == 4 and ids[(5, "Cyclist", B)] == 3
    fresh = [ids[(0, "Car", B)], ids[(5, "Cyclist", A)]]
    assert min(fresh) > 4 and len(set(fresh)) == 2                # above every GT id, unique
    r = evaluate_tracking(gt, out)
    assert r["Car"]["IDSW"] == 0 and r["Car"]["AssA"] == pytest.approx(100.0)
    assert r["Car"]["HOTA"] == pytest.approx(100 * np.sqrt(0.8), abs=1e-6)
    assert r["Pedestrian"]["HOTA"] == pytest.approx(50.0, abs=1e-6)
    # the cyclist-class twin of the pedestrian is a Cyclist FP: DetA 2/3, AssA 1
    assert r["Cyclist"]["HOTA"] == pytest.approx(100 * np.sqrt(2 / 3), abs=1e-6)
    # the CLI's --oracle-ids prints the same
    res = subprocess.run([sys.executable, "-m", "sc_ros.cli", "eval-tracking", "--gt", str(gt), "--pred", str(pred),
                          "--oracle-ids", "--classes", "Car"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert f"{100 * np.sqrt(0.8):.2f}" in res.stdout


def test_eval_tracking_cli_prints_and_writes_json(pair, tmp_path):
    gt, pred = pair
    out = tmp_path / "m.json"
    r = subprocess.run([sys.executable, "-m", "sc_ros.cli", "eval-tracking", "--gt", str(gt), "--pred", str(pred),
                        "--json", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "HOTA" in r.stdout and "63.25" in r.stdout
    assert json.loads(out.read_text())["Cyclist"]["HOTA"] == pytest.approx(100.0)
    (pred / "0000.txt").write_text("0 1 Car 0 0 0.0 1 2 3\n")
    r = subprocess.run([sys.executable, "-m", "sc_ros.cli", "eval-tracking", "--gt", str(gt), "--pred", str(pred)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "0000.txt:1" in r.stderr


def test_velocities_over_ground_and_relative(tmp_path):
    """A parked car seen from a rig driving 10 m/s: zero velocity over ground (with the poses),
    -10 m/s relative to the camera; a result reporting 0.3 m/s has a 0.3 m/s error."""
    root = tmp_path / "gt" / "training"
    (root / "label_02").mkdir(parents=True)
    (root / "pose").mkdir()
    poses = np.stack([np.eye(4)] * 5)
    poses[:, 2, 3] = np.arange(5) * 1.0                                  # 1 m per frame at 10 Hz
    (root / "pose" / "0000.txt").write_text(pose_text(poses))
    (root / "label_02" / "0000.txt").write_text("\n".join(_line(f, 1, "Car", A, z=30.0 - f) for f in range(5)) + "\n")
    rows = rows_by_frame(read_track_file(root / "label_02" / "0000.txt"))
    times = np.arange(5) / 10.0
    v = gt_velocities(rows, poses, times)
    assert all(np.allclose(x, 0.0) for x in v.values()) and len(v) == 5
    v_rel = gt_velocities(rows, None, times)
    assert all(np.allclose(x, [0.0, -10.0]) for x in v_rel.values())
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "0000.txt").write_text("\n".join(_line(f, 7, "Car", A, z=30.0 - f, score=0.9, vel=(0.0, 0.3))
                                             for f in range(5)) + "\n")
    pr = velocity_pairs(tmp_path / "gt", pred)
    np.testing.assert_allclose(pr["error"], 0.3, atol=1e-6)
    np.testing.assert_allclose(pr["gt_speed"], 0.0, atol=1e-9)
    pr = velocity_pairs(tmp_path / "gt", pred, relative=True)
    np.testing.assert_allclose(pr["error"], 10.3, atol=1e-6)
