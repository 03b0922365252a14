"""The tracker (sc_ros/track) against recorded outputs: a fixed random scene (births, deaths,
misses, clutter, depth outliers, duplicates, yaw flips, a turning rig, unposed frames, a stamp
jump back) run through two configurations must give the ids, lifecycle counts and states that
the tracker gave when ``data/track_reference.npz`` was recorded (a refactor or speed-up must not
change behaviour). Re-record, only for an intended change of behaviour, with
``python test/test_track_reference.py --record``."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from sc_ros.geometry.object3d import Object3D
from sc_ros.track import Tracker, TrackerConfig

REFERENCE = Path(__file__).resolve().parent / "data" / "track_reference.npz"
DIMS = {"Car": (1.5, 1.6, 3.9), "Pedestrian": (1.7, 0.6, 0.8), "Cyclist": (1.7, 0.6, 1.8), "Van": (2.2, 1.9, 5.0)}
FOCAL, CX, CY = 720.0, 620.0, 190.0            # pinhole of the left boxes, px


def _configs() -> dict[str, TrackerConfig]:
    """The default configuration without class groups (as recorded before they existed), one with
    every optional stage switched for some class, and the default one (Pedestrian + Cyclist grouped)."""
    b = TrackerConfig(min_score=0.3, class_groups=())
    for cls, name, value in [("Pedestrian", "gate_sigma", 0.0), ("Cyclist", "still_sigma", 0.0),
                             ("Cyclist", "recover_iou", 0.0), ("Car", "tentative_max_misses", 1),
                             ("Van", "merge_iou", 0.0), ("Pedestrian", "contested_iou", 0.0),
                             ("Cyclist", "outlier_iou", 0.0), ("Car", "flip_vote_decay", 0.0),
                             ("Car", "min_hits", 3), ("*", "min_iou", 0.0)]:
        b.set(cls, name, value)
    # "default" and "grouped" track people of any score and pair boxes of any overlap, as recorded
    # before the per-class floors (detection_min_score) and min_iou (both tested in test_track.py);
    # "switched"'s min_score 0.3 is above the floors (and its min_iou is 0 too)
    default, grouped = TrackerConfig(class_groups=()), TrackerConfig()
    for cfg in (default, grouped):
        cfg.set("*", "detection_min_score", 0.0)
        cfg.set("*", "min_iou", 0.0)
    # the three above as recorded before re-identification of lost tracks; "shipped" is the
    # tracker's own default configuration, every stage as the node runs it
    for cfg in (default, b, grouped):
        cfg.set("*", "reid_max_s", 0.0)
    return {"default": default, "switched": b, "grouped": grouped, "shipped": TrackerConfig()}


def _box(cls: str, x: float, y: float, z: float) -> np.ndarray:
    """Left-image box (x1, y1, x2, y2) px of an object standing at camera (x, y, z) m."""
    h, w, _ = DIMS[cls]
    z = max(z, 1.0)
    u, v = FOCAL * x / z + CX, FOCAL * y / z + CY
    hw, hh = FOCAL * w / z, FOCAL * h / z
    return np.array([u - hw, v - hh, u + hw, v])


def _stamps_and_poses(rng: np.random.Generator):
    """(stamp s, pose 4x4 or None) per frame: a posed, turning rig with an uneven frame rate and a
    repeated stamp, then unposed frames, then a jump back in time (posed again)."""
    out, t, yaw = [], 0.0, 0.0
    for k in range(110):
        if k == 90:
            t = 1.0                                        # a replay restarted: resets every track
        elif k:
            t += 0.0 if k == 30 else (0.2 if k % 13 == 0 else 0.1)
        yaw += 0.01
        pose = None
        if not 60 <= k < 90:
            pose = np.eye(4)
            c, s = np.cos(yaw), np.sin(yaw)
            pose[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
            pose[:3, 3] = [0.5 * k, 0.0, 1.0 * k]
        out.append((t, pose))
    return out


def _scene(seed: int = 7):
    """Frames of (stamp, pose, detections): 30 objects with limited lives, moving at constant
    velocity in the world, seen with noise, misses, depth outliers, yaw flips, duplicates and
    clutter; some detections duck-typed without a left box."""
    rng = np.random.default_rng(seed)
    classes = list(rng.choice(["Car", "Car", "Pedestrian", "Cyclist", "Van"], size=30))
    pos = np.stack([rng.uniform(-20, 20, 30), rng.uniform(5, 60, 30)], axis=1)
    vel = rng.normal(0, 2.0, (30, 2))
    yaw = rng.uniform(-np.pi, np.pi, 30)
    life = np.sort(rng.integers(0, 110, (30, 2)), axis=1)
    life[:10, 0] = 0
    frames = []
    for k, (t, pose) in enumerate(_stamps_and_poses(rng)):
        T_cw = np.linalg.inv(pose) if pose is not None else np.eye(4)
        dets = []
        for i, c in enumerate(classes):
            if not life[i, 0] <= k < life[i, 1] or rng.random() < 0.1:
                continue
            pw = np.array([pos[i, 0] + vel[i, 0] * t, 1.6, pos[i, 1] + vel[i, 1] * t, 1.0])
            pc = T_cw @ pw
            if pc[2] < 2.0:
                continue
            loc = pc[:3] + rng.normal(0, [0.1, 0.02, 0.1 + 0.002 * pc[2] ** 2])
            box = _box(c, *pc[:3]) + rng.normal(0, 2.0, 4)
            if rng.random() < 0.05:
                loc[2] += 15.0                             # stereo depth outlier, box right
            ry = yaw[i] + rng.normal(0, 0.05) + (np.pi if rng.random() < 0.15 else 0.0)
            dets.append((c, loc, ry, box))
            if rng.random() < 0.05:                        # a second detection of the object
                dets.append((c, loc + rng.normal(0, 0.3, 3), ry, box + rng.normal(0, 4.0, 4)))
        for _ in range(rng.integers(0, 3)):                # clutter
            c = str(rng.choice(classes))
            loc = np.array([rng.uniform(-20, 20), 1.6, rng.uniform(3, 60)])
            dets.append((c, loc, rng.uniform(-np.pi, np.pi), _box(c, *loc)))
        objs = []
        for j, (c, loc, ry, box) in enumerate(dets):
            score = float(rng.uniform(0.2, 1.0))
            if j % 7 == 3:
                objs.append(SimpleNamespace(cls=c, score=score, location=loc, rotation_y=ry, dims=DIMS[c]))
            else:
                objs.append(Object3D(cls=c, score=score, dims=DIMS[c], location=loc, rotation_y=ry, box_left=box))
        order = rng.permutation(len(objs))
        frames.append((t, pose, [objs[j] for j in order]))
    return frames


def _flatten(tracks, objs) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(ints (N, 5): id, hits, misses, confirmed, index of the matched detection or -1;
    floats (N, 12): score, location, rotation_y, dims, velocity, yaw_rate; classes)."""
    ints = np.array([[t.track_id, t.hits, t.misses, t.confirmed,
                      -1 if t.detection is None else next(j for j, o in enumerate(objs) if o is t.detection)]
                     for t in tracks], np.int64).reshape(len(tracks), 5)
    floats = np.array([[t.score, *t.location, t.rotation_y, *t.dims, *t.velocity, t.yaw_rate] for t in tracks],
                      np.float64).reshape(len(tracks), 12)
    return ints, floats, [t.cls for t in tracks]


def run_reference() -> dict[str, np.ndarray]:
    """Every configuration over the scene: per frame, the published tracks and every live track
    (``tracks(confirmed_only=False)``), stacked with a frame column; and the final filter state."""
    out = {}
    frames = _scene()
    for name, cfg in _configs().items():
        tr = Tracker(cfg)
        for kind in ("published", "live"):
            out[f"{name}/{kind}/ints"], out[f"{name}/{kind}/floats"], out[f"{name}/{kind}/cls"] = [], [], []
        counts = []
        for k, (t, pose, objs) in enumerate(frames):
            for kind, trs in (("published", tr.update(objs, t, pose)),
                              ("live", tr.tracks(pose, confirmed_only=False))):
                ints, floats, cls = _flatten(trs, objs)
                out[f"{name}/{kind}/ints"].append(np.concatenate([np.full((len(ints), 1), k), ints], axis=1))
                out[f"{name}/{kind}/floats"].append(floats)
                out[f"{name}/{kind}/cls"] += cls
            counts.append((len(tr), tr.n_confirmed))
        for key in [k for k in out if k.startswith(name + "/")]:
            out[key] = np.array(out[key]) if key.endswith("/cls") else np.concatenate(out[key])
        out[f"{name}/counts"] = np.array(counts, np.int64)
        out[f"{name}/x"], out[f"{name}/P"], out[f"{name}/ids"] = tr.x, tr.P, tr.ids
    return out


def test_tracker_matches_recorded_reference():
    ref = np.load(REFERENCE)
    got = run_reference()
    assert sorted(got) == sorted(ref.files)
    for key in ref.files:
        if ref[key].dtype.kind in "iU":
            np.testing.assert_array_equal(got[key], ref[key], err_msg=key)
        else:
            np.testing.assert_allclose(got[key], ref[key], rtol=1e-9, atol=1e-9, err_msg=key)


def test_reference_scene_exercises_every_stage():
    """The scene is not trivial: tracks die and are born all along, some coast, some are
    confirmed late, and the switched configuration publishes a different set."""
    ref = np.load(REFERENCE)
    for name in ("default", "switched"):
        live = ref[f"{name}/live/ints"]
        assert len(np.unique(live[:, 1])) > 60                     # many distinct ids
        assert (live[:, 3] > 0).sum() > 100                        # coasting tracks
        assert (live[:, 4] == 0).sum() > 50                        # tentative tracks
    assert len(ref["default/published/ints"]) != len(ref["switched/published/ints"])
    # re-identification ("shipped"): an id published again after more missed frames than
    # max_misses (10), i.e. after its track was deleted
    pub = ref["shipped/published/ints"]
    assert max(np.diff(pub[pub[:, 1] == i, 0]).max(initial=0) for i in np.unique(pub[:, 1])) > 11


if __name__ == "__main__":
    if "--record" in sys.argv[1:]:
        REFERENCE.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(REFERENCE, **run_reference())
        print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size} bytes)")
