"""`sc-ros detect --track` and `sc-ros track` (sc_ros/track/files.py) on a synthetic drive."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sc_ros.data.kitti_tracking import read_track_file, rows_by_frame

SC_ROS = str(Path(sys.executable).parent / "sc-ros")


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    root = tmp_path_factory.mktemp("drive")
    subprocess.run([SC_ROS, "synth", "--out", str(root), "--sequence", "1", "--frames", "5", "--seed", "31",
                    "--width", "621", "--height", "188"], check=True, capture_output=True, timeout=300)
    return root


def test_detect_track_writes_tracks_and_detections_eval_reads_them(drive, tmp_path):
    out = tmp_path / "res"
    r = subprocess.run([SC_ROS, "detect", "--track", "--data", str(drive), "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    dets = read_track_file(out / "detections" / "0000.txt")
    tracks = read_track_file(out / "0000.txt")
    assert dets and tracks
    assert len({d.track_id for d in dets}) == len(dets)                 # a fresh id per detection
    assert all(t.velocity is not None and t.label.score is not None for t in tracks)
    assert {t.frame for t in tracks} <= set(range(1, 5))                # confirmed from the 2nd hit
    by_f = rows_by_frame(tracks)
    ids = [{t.track_id for t in by_f.get(f, [])} for f in range(1, 5)]
    assert ids[0] & ids[-1]                                             # the same cars, the same ids
    ev = subprocess.run([SC_ROS, "eval-tracking", "--gt", str(drive), "--pred", str(out), "--classes", "Car"],
                        capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr
    hota_tracks = float(next(ln for ln in ev.stdout.splitlines() if ln.startswith("HOTA")).split()[1])
    assert hota_tracks > 0.0
    # `sc-ros track` on the stored detections gives the same tracks (to the files' 6 decimals)
    r2 = subprocess.run([SC_ROS, "track", "--detections", str(out / "detections"), "--data", str(drive),
                         "--out", str(tmp_path / "again")], capture_output=True, text=True, timeout=120)
    assert r2.returncode == 0, r2.stderr
    again = read_track_file(tmp_path / "again" / "0000.txt")
    assert [(t.frame, t.track_id) for t in again] == [(t.frame, t.track_id) for t in tracks]
    np.testing.assert_allclose([t.label.location for t in again], [t.label.location for t in tracks], atol=1e-4)
    # thresholds from the command line: a track needs 4 hits, so fewer rows
    r3 = subprocess.run([SC_ROS, "track", "--detections", str(out / "detections"), "--data", str(drive),
                         "--out", str(tmp_path / "strict"), "--set", "min_hits=4"], capture_output=True, text=True,
                        timeout=120)
    assert r3.returncode == 0, r3.stderr
    assert {t.frame for t in read_track_file(tmp_path / "strict" / "0000.txt")} <= {3, 4}
    bad = subprocess.run([SC_ROS, "track", "--detections", str(out / "detections"), "--data", str(drive),
                          "--out", str(tmp_path / "x"), "--set", "Car.gate=3"], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "unknown parameter 'gate'" in bad.stderr
