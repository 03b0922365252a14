"""Any rig (area "rigs"): ``sc-ros eval-rigs`` figures per preset rig, and end-to-end speed on a
1280x720 rig (``rigs.hd720_frames_per_s``, goal >= 5 frames/s on 2 cores).

Per preset: Car AP_2D / AP_3D@0.7 / AP_3D@0.5, Pedestrian and Cyclist AP_3D@0.5 (Moderate, R40)
and the worst ratio of the median depth error of matched cars to sigma_z over the depth bins,
on ``FRAMES`` frames of seed 9001 (no training or tuning run used it). The speed record times
``StereoDetector.detect`` on the hd720 frames (median over frames, after a warm-up); the same
run's KITTI-rig speed is its baseline; ``rigs.hd720_int8_frames_per_s`` the same frames with
``precision="int8"`` (baseline: the default precision's figure).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import torch

from bench.common import record, write_results
from sc_ros.data.rigs import PRESETS
from sc_ros.pipeline.eval_rigs import DEFAULT_SEED, evaluate_rig, render_rig

FRAMES = 20


def _speed(det, data: Path, n: int = 6) -> float:
    from sc_ros.data.kitti import KittiObjectDataset

    ds = KittiObjectDataset(data, split=None, classes=None)
    s0 = ds[0]
    det.detect(s0.left, s0.right, s0.camera)
    times = []
    for i in range(min(n, len(ds))):
        s = ds[i]
        t0 = time.perf_counter()
        det.detect(s.left, s.right, s.camera)
        times.append(time.perf_counter() - t0)
    return 1.0 / statistics.median(times)


def main() -> None:
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    torch.set_num_threads(2)
    recs = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rows = {}
        for name in PRESETS:  # all rendered (forked workers) before the detector starts its threads
            render_rig(root / name / "data", name, FRAMES, DEFAULT_SEED, 2)
        det = StereoDetector(default_model_path())
        for name in PRESETS:
            rows[name] = r = evaluate_rig(det, name, root / name / "data", root / name / "pred")
            worst = max((b["ratio"] for b in r["depth"] if b["ratio"] is not None), default=float("nan"))
            detail = {"frames": FRAMES, "seed": DEFAULT_SEED, "network_input": r["network_input"],
                      "focal_baseline_px_m": r["focal_baseline_px_m"]}
            recs += [record(f"rigs.{name}.car_ap2d", r["car_ap2d"], "AP", better="higher", **detail),
                     record(f"rigs.{name}.car_ap3d_07", r["car_ap3d_07"], "AP", better="higher", **detail),
                     record(f"rigs.{name}.car_ap3d_05", r["car_ap3d_05"], "AP", better="higher", **detail),
                     record(f"rigs.{name}.ped_ap3d_05", r["ped_ap3d_05"], "AP", better="higher", **detail),
                     record(f"rigs.{name}.cyc_ap3d_05", r["cyc_ap3d_05"], "AP", better="higher", **detail),
                     record(f"rigs.{name}.depth_error_over_sigma_z_max", worst, "ratio", goal=2.0,
                            depth=r["depth"], **detail)]
        base = rows["kitti"]
        for name, r in rows.items():
            if name == "kitti":
                continue
            if base["car_ap2d"] > 0:
                recs.append(record(f"rigs.{name}.car_ap2d_over_kitti", r["car_ap2d"] / base["car_ap2d"], "fraction",
                                   goal=0.9, better="higher", baseline="rigs.kitti.car_ap2d"))
            if r["focal_baseline_px_m"] >= 200 and base["car_ap3d_05"] > 0:
                recs.append(record(f"rigs.{name}.car_ap3d_05_over_kitti", r["car_ap3d_05"] / base["car_ap3d_05"],
                                   "fraction", goal=0.8, better="higher", baseline="rigs.kitti.car_ap3d_05"))
        kitti_fps = _speed(det, root / "kitti" / "data")
        hd_fps = _speed(det, root / "hd720_b012" / "data")
        recs.append(record("rigs.kitti_frames_per_s", kitti_fps, "frames/s", better="higher"))
        recs.append(record("rigs.hd720_frames_per_s", hd_fps, "frames/s", goal=5.0, better="higher",
                           baseline="rigs.kitti_frames_per_s", network_input=rows["hd720_b012"]["network_input"],
                           plan=det.predictor.plan.name))
        # the int8 plan (OpenVINO, per-channel weights; `precision: int8`), same frames and run
        try:
            det8 = StereoDetector(default_model_path(), precision="int8")
            fps8 = _speed(det8, root / "hd720_b012" / "data")
        except (ImportError, RuntimeError, ValueError) as exc:   # no OpenVINO/NNCF here: the record says so
            recs.append(record("rigs.hd720_int8_frames_per_s", float("nan"), "frames/s", goal=5.0,
                               better="higher", skipped=str(exc)))
        else:
            recs.append(record("rigs.hd720_int8_frames_per_s", fps8, "frames/s", goal=5.0, better="higher",
                               baseline="rigs.hd720_frames_per_s", plan=det8.predictor.plan.name))
    write_results("rigs", recs)


if __name__ == "__main__":
    main()
