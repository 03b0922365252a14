"""The tracker (sc_ros/track): Kalman filter, association, lifecycle, yaw flips, odometry."""

from __future__ import annotations

import numpy as np
import pytest

from sc_ros.geometry.object3d import Object3D
from sc_ros.track import ClassParams, Tracker, TrackerConfig
from sc_ros.track import kalman as kf


def car(x, z, ry=0.0, score=0.9, cls="Car", y=1.6):
    return Object3D(cls=cls, score=score, dims=(1.5, 1.6, 3.9), location=(x, y, z), rotation_y=ry)


def test_predict_matches_closed_form_constant_velocity():
    """x' = F x, P' = F P F^T + Q with Q the white-acceleration discretisation, entry by entry."""
    x = np.array([[1.0, 20.0, 0.3, 2.0, -1.0, 0.1]])
    P = np.diag([0.5, 0.6, 0.1, 4.0, 3.0, 0.2])[None]
    dt, q, qy = 0.1, 2.0, 0.5
    xp, Pp = kf.predict(x, P, dt, np.array([q]), np.array([qy]))
    np.testing.assert_allclose(xp[0], [1.2, 19.9, 0.31, 2.0, -1.0, 0.1])
    # x axis: [[p + dt^2 v + q dt^3/3, dt v + q dt^2/2], [., v + q dt]] with p = 0.5, v = 4
    assert Pp[0, 0, 0] == pytest.approx(0.5 + dt * dt * 4.0 + q * dt ** 3 / 3)
    assert Pp[0, 0, 3] == pytest.approx(dt * 4.0 + q * dt ** 2 / 2)
    assert Pp[0, 3, 3] == pytest.approx(4.0 + q * dt)
    assert Pp[0, 2, 2] == pytest.approx(0.1 + dt * dt * 0.2 + qy * dt ** 3 / 3)
    assert Pp[0, 0, 1] == 0.0                       # axes stay independent
    np.testing.assert_allclose(Pp, Pp.transpose(0, 2, 1))


def test_update_equals_least_squares_line_without_process_noise():
    """With q = 0 and a diffuse prior, filtering n noisy positions of a constant-velocity
    target gives exactly the weighted least-squares line fit: the state at the last time is the
    fit's value there and the velocity its slope (closed form)."""
    rng = np.random.default_rng(3)
    t = np.arange(12) * 0.1
    truth = np.stack([2.0 + 1.5 * t, 30.0 - 8.0 * t, 0.2 + 0.05 * t], axis=1)
    meas = truth + rng.normal(0, [0.2, 0.5, 0.05], truth.shape)
    Rm = np.diag([0.2, 0.5, 0.05]) ** 2
    x, P = kf.initial_state(meas[:1], Rm[None], np.array([1e4]), np.array([1e4]))
    for k in range(1, len(t)):
        x, P = kf.predict(x, P, t[k] - t[k - 1], np.zeros(1), np.zeros(1))
        x, P = kf.update(x, P, meas[k:k + 1], Rm[None])
    A = np.stack([np.ones_like(t), t - t[-1]], axis=1)          # value at t_n, slope
    for axis in range(3):
        coef, *_ = np.linalg.lstsq(A, meas[:, axis], rcond=None)
        assert x[0, axis] == pytest.approx(coef[0], abs=1e-5)
        assert x[0, axis + 3] == pytest.approx(coef[1], abs=1e-4)


def test_crossing_tracks_keep_their_ids():
    """Two cars swapping lanes (their paths cross at frame 10) keep their ids throughout."""
    tr = Tracker()
    ids_a, ids_b = [], []
    for k in range(21):
        t = 0.1 * k
        xa, xb = -2.0 + 0.2 * k, 2.0 - 0.2 * k       # 2 m/s towards each other, across the lanes
        za, zb = 20.0 + 1.0 * k, 22.0 + 1.0 * k       # 10 m/s along the road, 2 m apart
        out = tr.update([car(xa, za), car(xb, zb)], t)
        by_z = {round(o.location[2] - 20.0 - k) for o in out}
        assert by_z <= {0, 2}
        for o in out:
            (ids_a if abs(o.location[2] - za) < 1.0 else ids_b).append(o.track_id)
    assert len(set(ids_a)) == 1 and len(set(ids_b)) == 1 and ids_a[0] != ids_b[0]
    assert len(ids_a) == len(ids_b) == 20                        # confirmed from the 2nd frame


def test_birth_and_death_counts():
    """Birth on the min_hits-th matched frame; a confirmed track survives max_misses missed
    frames and dies at the next; a tentative track dies at its first miss."""
    cfg = TrackerConfig()
    cfg.set("Car", "min_hits", 3)
    cfg.set("Car", "max_misses", 2)
    tr = Tracker(cfg)
    published = [len(tr.update([car(0.0, 20.0)], 0.1 * k)) for k in range(4)]
    assert published == [0, 0, 1, 1]
    assert len(tr) == 1 and tr.n_confirmed == 1
    for k in range(4, 6):                                        # two misses: still alive, coasting
        assert tr.update([], 0.1 * k) == []
        assert len(tr) == 1
    tr.update([], 0.6)                                           # third miss: dead
    assert len(tr) == 0
    tr.update([car(5.0, 30.0)], 0.7)                             # tentative ...
    tr.update([], 0.8)                                           # ... dies at its first miss
    assert len(tr) == 0
    # a spurious detection among real ones makes no published track
    tr = Tracker(cfg)
    n_ids = set()
    for k in range(10):
        dets = [car(0.0, 20.0)] + ([car(8.0, 40.0)] if k == 4 else [])
        n_ids |= {o.track_id for o in tr.update(dets, 0.1 * k)}
    assert len(n_ids) == 1


def test_yaw_flip_by_pi_spawns_no_new_track():
    tr = Tracker()
    ids, yaws = set(), []
    for k in range(20):
        ry = 0.3 + (np.pi if k in (7, 8, 13) else 0.0)          # the detector flips front and back
        out = tr.update([car(1.0, 15.0 + 0.5 * k, ry)], 0.1 * k)
        ids |= {o.track_id for o in out}
        yaws += [o.rotation_y for o in out]
    assert len(ids) == 1 and len(tr) == 1
    np.testing.assert_allclose(yaws, 0.3, atol=0.05)             # heading held through the flips
    assert abs(out[0].yaw_rate) < 0.2


def _pose(yaw: float, tx: float, tz: float) -> np.ndarray:
    """Camera-to-world transform: the camera at (tx, 0, tz), turned by ``yaw`` about y."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    T[:3, 3] = [tx, 0.0, tz]
    return T


def test_static_scene_from_moving_rig_has_zero_velocity():
    """Parked cars seen from a rig driving 10 m/s and turning: with the poses every track has
    zero velocity over ground; without them the cars appear to move at the rig's speed."""
    world = np.array([[-3.0, 1.6, 45.0], [3.5, 1.6, 40.0], [-3.0, 1.6, 52.0], [4.0, 1.6, 65.0]])
    world_ry = np.array([0.1, 1.5, -0.2, 3.0])
    rng = np.random.default_rng(0)
    with_odom, without = Tracker(), Tracker()
    for k in range(30):
        T = _pose(0.01 * k, 0.05 * k, 1.0 * k)                   # 10 m/s at 10 Hz, yaw rate 0.1 rad/s
        Tinv = np.linalg.inv(T)
        dets = []
        for p, ry in zip(world, world_ry):
            pc = Tinv[:3, :3] @ p + Tinv[:3, 3]
            dets.append(car(pc[0] + rng.normal(0, 0.05), pc[2] + rng.normal(0, 0.1), ry - 0.01 * k, y=pc[1]))
        out = with_odom.update(dets, 0.1 * k, T)
        out_rel = without.update(dets, 0.1 * k)
    assert len(out) == 4 and len({o.track_id for o in out}) == 4
    for o in out:
        assert o.speed < 0.2
        assert abs(o.yaw_rate) < 0.05
        assert abs(o.rotation_y - (world_ry - 0.29)).min() < 0.05
    # outputs are in the current camera frame
    Tinv = np.linalg.inv(_pose(0.29, 1.45, 29.0))
    cam = world @ Tinv[:3, :3].T + Tinv[:3, 3]
    for o in out:
        assert np.min(np.linalg.norm(cam[:, [0, 2]] - o.location[[0, 2]], axis=1)) < 0.3
    assert np.median([o.speed for o in out_rel]) > 8.0


def test_time_jump_back_resets_and_classes_are_separate():
    tr = Tracker()
    for k in range(5):
        out = tr.update([car(0.0, 20.0), car(0.2, 20.0, cls="Pedestrian")], 1.0 + 0.1 * k)
    assert {o.cls for o in out} == {"Car", "Pedestrian"} and len(tr) == 2   # no cross-class match
    old = {o.track_id for o in out}
    tr.update([car(0.0, 20.0)], 0.5)                              # back in time: all tracks reset
    assert len(tr) == 1 and tr.n_confirmed == 0
    out = tr.update([car(0.0, 20.0)], 0.6)
    assert out and out[0].track_id not in old


def test_velocity_estimate_of_a_moving_car():
    rng = np.random.default_rng(1)
    tr = Tracker()
    for k in range(40):
        out = tr.update([car(-2.0 + 0.3 * k * 0.1 + rng.normal(0, 0.1), 15.0 + 8.0 * k * 0.1 + rng.normal(0, 0.3),
                             -np.pi / 2)], 0.1 * k)
    assert out[0].velocity[2] == pytest.approx(8.0, abs=0.5)
    assert out[0].velocity[0] == pytest.approx(0.3, abs=0.5)


def test_config_set_checks_names():
    cfg = TrackerConfig()
    with pytest.raises(KeyError, match="gate_mm"):
        cfg.set("Car", "gate_mm", 1.0)
    cfg.set("*", "gate_m", 1.0)
    assert cfg.params("Car").gate_m == 1.0 and cfg.params("Van").gate_m == 1.0
    assert isinstance(ClassParams().min_hits, int)


# ------------------------------------------------------------------- issue 21: identity and velocity
def boxed(x, z, ry=0.0, f=721.5, cx=609.6, cy=172.9, h=1.5, y=1.65):
    """A car with a left-image box from a pinhole camera (KITTI's intrinsics): width 1.7 m."""
    u0, u1 = cx + f * (x - 0.85) / z, cx + f * (x + 0.85) / z
    v0, v1 = cy + f * (y - h) / z, cy + f * y / z
    o = car(x, z, ry, y=y)
    o.box_left = np.array([u0, v0, u1, v1])
    return o


def _ids(tr, frames, t0=0.0):
    out = []
    for k, dets in enumerate(frames):
        out.append([o.track_id for o in tr.update(dets, t0 + 0.1 * k)])
    return out


def test_car_missed_for_three_frames_keeps_its_id():
    frames = [[boxed(1.0, 20.0 + 0.5 * k)] if k not in (8, 9, 10) else [] for k in range(20)]
    ids = _ids(Tracker(), frames)
    assert [len(i) for i in ids[8:11]] == [0, 0, 0]
    assert len({i for f in ids for i in f}) == 1


def test_depth_outliers_keep_the_id():
    """A far car whose stereo depth fails by 20 m for three frames while its image box stays
    right: the box-only (third) stage keeps its id, and the outliers do not move the track.
    Without that stage a new track is born on the outliers and published."""
    frames = [[boxed(-2.0, 50.0)] for _ in range(25)]
    for k in (10, 11, 12):
        o = frames[k][0]
        frames[k] = [car(-2.0 * 30.0 / 50.0, 30.0)]              # on the same ray, 20 m short
        frames[k][0].box_left = o.box_left
    tr = Tracker()
    ids = _ids(tr, frames)
    assert len({i for f in ids for i in f}) == 1 and all(len(f) == 1 for f in ids[1:])
    assert len(tr) == 1 and tr.tracks()[0].location[2] == pytest.approx(50.0, abs=1.0)
    cfg = TrackerConfig()
    cfg.set("Car", "outlier_iou", 0.0)
    assert len({i for f in _ids(Tracker(cfg), frames) for i in f}) == 2


def test_recovery_stage_finds_a_track_whose_depth_jumps():
    """The measured depth of a far parked car jumps by 9 m and stays there (the stereo bias
    changes): outside both first-stage gates, the recovery stage (image box overlap, widened
    gates) keeps the id and the track follows the new depth."""
    frames = [[boxed(1.5, 45.0 if k < 12 else 36.0)] for k in range(30)]
    for k in range(12, 30):                                      # the box stays where it was
        frames[k][0].box_left = frames[0][0].box_left
    cfg = TrackerConfig()
    cfg.set("Car", "outlier_iou", 0.0)                           # the recovery stage alone
    cfg.set("Car", "merge_iou", 0.0)
    tr = Tracker(cfg)
    ids = _ids(tr, frames)
    assert len({i for f in ids for i in f}) == 1
    assert tr.tracks()[0].location[2] == pytest.approx(36.0, abs=3.0)          # follows the new depth
    cfg.set("Car", "recover_iou", 0.0)
    assert len({i for f in _ids(Tracker(cfg), frames) for i in f}) == 2


def _outlier_frames(n_out: int, then_z: float):
    """A car at 50 m whose depth fails to 30 m (same ray, same box) on frames 10 .. 9 + n_out,
    measured at ``then_z`` afterwards (its box unchanged throughout)."""
    frames = [[boxed(-2.0, 50.0)] for _ in range(25)]
    box = frames[0][0].box_left
    for k in range(10, 25):
        z = 30.0 if k < 10 + n_out else then_z
        frames[k] = [car(-2.0 * z / 50.0, z)]
        frames[k][0].box_left = box
    return frames


def test_duplicate_track_is_merged_into_the_older_one():
    """Depth outliers on two frames (the box-only stage off) start a second track on the car,
    confirmed; once the depth is right again the first track takes the detection and the second,
    left coasting with its box on the car, is a duplicate: deleted."""
    cfg = TrackerConfig()
    cfg.set("Car", "outlier_iou", 0.0)
    cfg.set("Car", "contested_iou", 0.0)                         # confirmed on its 2nd hit like any birth
    tr = Tracker(cfg)
    ids = _ids(tr, _outlier_frames(2, 50.0))
    assert ids[11] == [2] and all(f == [1] for f in ids[12:]) and len(tr) == 1
    cfg.set("Car", "merge_iou", 0.0)                             # without the merge: two tracks live on
    tr = Tracker(cfg)
    _ids(tr, _outlier_frames(2, 50.0)[:16])
    assert len(tr) == 2


def _parked_and_moving(cfg=None):
    """Published speeds (frames 20-39) of a car parked 75 m ahead of a rig driving 8 m/s (its
    depth noisy by 1.5 m, correlated 0.7 from frame to frame, as the detector's is) and of a
    car driving with the rig 20 m ahead (8 m/s over ground)."""
    rng = np.random.default_rng(5)
    tr = Tracker(cfg)
    bias = 0.0
    parked, moving = [], []
    for k in range(40):
        T = np.eye(4)
        T[2, 3] = 0.8 * k
        bias = 0.7 * bias + rng.normal(0, 1.5 * np.sqrt(1 - 0.49))
        dets = [boxed(3.0, 75.0 - 0.8 * k + bias), boxed(-3.0, 20.0 + rng.normal(0, 0.2))]
        for o in tr.update(dets, 0.1 * k, T):
            if k >= 20:
                (parked if o.location[0] > 0 else moving).append(o.speed)
    return np.array(parked), np.array(moving)


def test_parked_car_far_away_reports_zero_speed():
    """The parked car's velocity stays within still_sigma (2) standard deviations of zero: it
    is published as 0 in most frames, median under 0.2 m/s; the moving car keeps its velocity.
    Without the test (still_sigma 0) the depth noise shows as speed."""
    parked, moving = _parked_and_moving()
    assert len(parked) == 20 and np.median(parked) < 0.2 and np.mean(parked == 0.0) > 0.5
    assert np.median(moving) == pytest.approx(8.0, abs=0.5) and np.all(moving > 0)
    cfg = TrackerConfig()
    cfg.set("Car", "still_sigma", 0.0)
    parked, _ = _parked_and_moving(cfg)
    assert np.median(parked) > 0.2 and np.all(parked > 0)


def test_measurement_noise_lies_along_the_viewing_ray():
    """R's position block: range std sigma_depth_m + sigma_depth_per_m2 z^2 (over cos of the ray
    angle) along the ray through the detection, sigma_lateral_m across it."""
    tr = Tracker()
    _, tab = tr._param_table(["Car"])
    p = ClassParams()
    loc = np.array([[10.0, 1.6, 10.0]])                           # 45 degrees right
    R = tr._meas_noise(tab[[0]], loc, np.eye(2))[0, :2, :2]
    ray = np.array([1.0, 1.0]) / np.sqrt(2)
    across = np.array([1.0, -1.0]) / np.sqrt(2)
    sd = (p.sigma_depth_m + p.sigma_depth_per_m2 * 100.0) * np.sqrt(2)
    assert ray @ R @ ray == pytest.approx(sd ** 2)
    assert across @ R @ across == pytest.approx(p.sigma_lateral_m ** 2)
    assert ray @ R @ across == pytest.approx(0.0, abs=1e-12)


def test_tentative_track_survives_a_miss_when_allowed():
    frames = [[boxed(0.0, 20.0)], [], [boxed(0.0, 20.0)], [boxed(0.0, 20.0)]]
    assert [len(f) for f in _ids(Tracker(), frames)] == [0, 0, 0, 1]      # dies at its miss, re-born
    cfg = TrackerConfig()
    cfg.set("Car", "tentative_max_misses", 1)
    assert [len(f) for f in _ids(Tracker(cfg), frames)] == [0, 0, 1, 1]  # 2nd hit after the miss


def test_neighbours_in_a_parked_row_keep_their_ids():
    """A row of parked cars 8 m apart on the right, passed by the rig at 5 m/s, depth noise as
    stereo (0.0008 z^2 m), each car missed now and then (15 %): every car keeps one id."""
    rng = np.random.default_rng(2)
    world_z = np.array([14.0, 22.0, 30.0, 38.0, 46.0])
    tr = Tracker()
    seen: dict[int, set] = {}
    for k in range(30):
        T = np.eye(4)
        T[2, 3] = 0.5 * k
        dets = []
        for j, wz in enumerate(world_z):
            z = wz - T[2, 3]
            if rng.random() < 0.15 or z < 5:
                continue
            o = boxed(3.5, z)
            o.location = np.array([3.5 + rng.normal(0, 0.1), 1.65, z + rng.normal(0, 0.2 + 0.0008 * z * z)])
            o.gt = j
            dets.append(o)
        for o in tr.update(dets, 0.1 * k, T):
            seen.setdefault(o.detection.gt, set()).add(o.track_id)
    assert len(seen) == 5 and all(len(v) == 1 for v in seen.values()), seen


def test_contested_birth_is_confirmed_later():
    """Depth outliers on two frames (the box-only stage off) start a second track whose box is
    the tracked car's: a contested birth (contested_iou), it needs contested_min_hits (3) hits, so
    it is never published under its own id and dies at its first miss; an uncontested birth (a
    car alone) is still confirmed on its 2nd hit."""
    cfg = TrackerConfig()
    cfg.set("Car", "outlier_iou", 0.0)
    tr = Tracker(cfg)
    ids = _ids(tr, _outlier_frames(2, 50.0))
    assert ids[10] == ids[11] == [] and all(f == [1] for f in ids[12:]) and len(tr) == 1
    assert [len(f) for f in _ids(Tracker(), [[boxed(1.0, 20.0)]] * 3)] == [0, 1, 1]
    cfg.set("Car", "contested_iou", 0.0)
    assert _ids(Tracker(cfg), _outlier_frames(2, 50.0))[11] == [2]


def test_long_coasting_track_takes_no_box_only_match():
    """A parked car 50 m ahead is missed for 8 frames; then a car 30 m ahead appears on its last
    image box (a car that drove into the line of sight). Its depth is far outside the gates, so
    only the box stages could give it the coasting track's id; the track's box is 8 frames old
    (> box_max_misses = 5): the new car gets a new id. With box_max_misses 10 it takes the
    parked car's id (the depth-outlier stage)."""
    frames = [[boxed(-2.0, 50.0)] for _ in range(10)] + [[] for _ in range(8)]
    box = frames[0][0].box_left
    for _ in range(4):
        o = car(-2.0 * 30.0 / 50.0, 30.0)
        o.box_left = box
        frames.append([o])
    ids = _ids(Tracker(), frames)
    assert ids[9] == [1] and ids[-1] and 1 not in ids[-1]
    cfg = TrackerConfig()
    cfg.set("Car", "box_max_misses", 10)
    assert _ids(Tracker(cfg), frames)[-1] == [1]


def test_scipy_optimize_is_loaded_on_first_use_or_by_the_preload():
    """The node module does not import scipy.optimize (0.5 s of its start-up); the tracker's
    first association and ``preload_in_background`` do."""
    import subprocess
    import sys

    code = ("import sys\n"
            "import sc_ros.node.detector_node\n"
            "assert 'scipy.optimize' not in sys.modules, 'imported at module level'\n"
            "from sc_ros.track.tracker import preload_in_background\n"
            "preload_in_background().join(120)\n"
            "print('scipy.optimize' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


def person(x, z, cls, score, f=721.5, cx=609.6, cy=172.9, y=1.65):
    """A pedestrian or cyclist with the left-image box of a 0.7 m x 1.75 m figure (KITTI's intrinsics)."""
    o = car(x, z, cls=cls, score=score, y=y)
    o.dims = np.array([1.75, 0.66, 0.84 if cls == "Pedestrian" else 1.76])
    o.box_left = np.array([cx + f * (x - 0.35) / z, cy + f * (y - 1.75) / z, cx + f * (x + 0.35) / z, cy + f * y / z])
    return o


def test_a_person_called_pedestrian_and_cyclist_in_turn_is_one_track_of_the_likelier_class():
    # The detector reports one walker twice (same box) each frame, the higher score alternating
    # between the classes; the pedestrian scores more over all (6.3 against 6.0). A cyclist 4 m to
    # the side is another object (no box overlap) and keeps its own track.
    frames = []
    for k in range(12):
        ped, cyc = (0.6, 0.5) if k % 2 == 0 else (0.45, 0.5)
        z = 15.0 + 0.1 * k
        frames.append([person(0.0, z, "Pedestrian", ped), person(0.0, z, "Cyclist", cyc),
                       person(4.0, 12.0 - 0.4 * k, "Cyclist", 0.7)])
    tr = Tracker()
    outs = [tr.update(f, 0.1 * k) for k, f in enumerate(frames)]
    walker = [[t for t in out if abs(t.location[0]) < 1.0] for out in outs]
    assert all(len(w) == 1 for w in walker[2:])                          # one track, never two
    assert len({w[0].track_id for w in walker[2:]}) == 1                 # one id
    assert {w[0].cls for w in walker[2:]} == {"Pedestrian"}
    rider = [[t for t in out if t.location[0] > 2.0] for out in outs]
    assert all(len(r) == 1 and r[0].cls == "Cyclist" for r in rider[2:])
    assert len({r[0].track_id for r in rider[2:]}) == 1
    # Without class groups each class keeps a track of its own: two published tracks of one walker.
    tr = Tracker(TrackerConfig(class_groups=()))
    out = [tr.update(f, 0.1 * k) for k, f in enumerate(frames)][-1]
    assert sorted(t.cls for t in out if abs(t.location[0]) < 1.0) == ["Cyclist", "Pedestrian"]


def test_class_score_sum_decides_the_published_class():
    tr = Tracker()
    for k in range(6):                          # the cyclist score wins every frame but the first
        out = tr.update([person(0.0, 10.0, "Pedestrian", 0.9 if k == 0 else 0.3),
                         person(0.0, 10.0, "Cyclist", 0.2 if k == 0 else 0.5)], 0.1 * k)
    assert len(out) == 1 and out[0].cls == "Cyclist"        # sums: Cyclist 2.7, Pedestrian 2.4


def test_detections_below_their_class_floor_are_not_tracked():
    """``detection_min_score`` per class (default 0.25 for people, 0 for cars): a walker scored
    0.2 makes no track while a car scored 0.2 does; at 0.3, or with the floor set to 0, the
    walker is tracked too."""
    def run(cfg, score):
        tr = Tracker(cfg)
        for k in range(6):
            out = tr.update([car(-3.0, 20.0, score=score), car(3.0, 12.0, cls="Pedestrian", score=score)], 0.1 * k)
        return sorted(o.cls for o in out)

    assert TrackerConfig().params("Cyclist").detection_min_score == 0.25
    assert run(TrackerConfig(), 0.2) == ["Car"]
    assert run(TrackerConfig(), 0.3) == ["Car", "Pedestrian"]
    cfg = TrackerConfig()
    cfg.set("Pedestrian", "detection_min_score", 0.0)
    assert run(cfg, 0.2) == ["Car", "Pedestrian"]
    cfg.min_score = 0.25                       # the config's floor holds for every class
    assert run(cfg, 0.2) == []


def test_the_class_floor_judges_the_score_before_the_depth_confidence():
    """A far walker whose published score the depth confidence lowered below the floor (0.2)
    is still tracked when its detection score (0.4) clears it; one whose detection score is
    below the floor is not, whatever its published score."""
    def run(score, detection_score):
        tr = Tracker(TrackerConfig())
        for k in range(6):
            o = car(3.0, 30.0, cls="Pedestrian", score=score)
            o.detection_score = detection_score
            out = tr.update([o], 0.1 * k)
        return len(out)

    assert run(0.2, 0.4) == 1 and run(0.2, None) == 0
    assert run(0.3, 0.2) == 0


def _kitti_P(f=721.5, cx=609.6, cy=172.9):
    return np.array([[f, 0.0, cx, 0.0], [0.0, f, cy, 0.0], [0.0, 0.0, 1.0, 0.0]])


def _forward(k: float) -> np.ndarray:
    """Camera-to-world pose of a rig driven k metres forward (camera z)."""
    pose = np.eye(4)
    pose[2, 3] = k
    return pose


def test_a_coasting_tracks_box_is_carried_to_its_predicted_position():
    """With the camera matrix, a parked car's box after four missed frames of a rig driving past
    is where the car is now (within a pixel), not where it was last seen."""
    tr = Tracker()
    P = _kitti_P()
    for k in range(6):
        tr.update([boxed(-3.0, 20.0 - k)], 0.1 * k, _forward(k), P)
    for k in range(6, 10):
        tr.update([], 0.1 * k, _forward(k), P)
    T = tr._T0_inv @ _forward(9)
    pred = tr._predicted_boxes(T[:3, :3], T[:3, 3], P)
    assert len(tr) == 1
    np.testing.assert_allclose(pred[0], boxed(-3.0, 11.0).box_left, atol=1.0)
    np.testing.assert_allclose(tr.box[0], boxed(-3.0, 15.0).box_left)      # the last box as seen ...
    assert np.abs(tr.box[0] - boxed(-3.0, 11.0).box_left).max() > 20       # ... is far from the car now


def test_a_depth_outlier_after_a_gap_keeps_the_id_with_the_camera_matrix():
    """A parked car passed by the rig is missed for four frames and comes back with a stereo
    depth 20 m too far: its image box matches the box carried to the track's predicted
    position (depth-outlier stage), so that frame is published under the car's id; without the
    camera matrix the last box seen, 5 m farther, overlaps too little and the frame is lost."""
    def run(P):
        tr, out = Tracker(), []
        for k in range(16):
            z = 30.0 - k
            if 10 <= k <= 13:
                dets = []
            elif k == 14:
                o = boxed(-3.0, z)
                dets = [car(-3.0 * (z + 20.0) / z, z + 20.0)]             # same ray, 20 m too far
                dets[0].box_left = o.box_left
            else:
                dets = [boxed(-3.0, z)]
            out.append([(t.track_id, round(float(t.location[2]), 1)) for t in tr.update(dets, 0.1 * k, _forward(k), P)])
        return out

    with_cam, without = run(_kitti_P()), run(None)
    assert with_cam[14] and with_cam[14][0][0] == with_cam[9][0][0]
    assert abs(with_cam[14][0][1] - 16.0) < 1.5                              # the outlier's depth unused
    assert without[14] == []
    assert with_cam[15][0][0] == without[15][0][0] == with_cam[1][0][0]


def test_a_car_detection_whose_box_misses_the_tracks_box_is_another_car():
    """``min_iou`` (cars 0.3): a detection at the tracked car's stereo position whose left box
    lies beside the track's (IoU 0) is not matched to it, so the track is not published that
    frame; with ``min_iou`` 0 the 3D gate alone lets it through. Detections without boxes are
    not held to it."""
    def run(cfg, with_boxes=True):
        tr, out = Tracker(cfg), []
        for k in range(8):
            o = boxed(0.0, 20.0) if with_boxes else car(0.0, 20.0)
            if k == 6 and with_boxes:
                o = boxed(0.1, 20.2)
                o.box_left = o.box_left + np.array([90.0, 0.0, 90.0, 0.0])     # one box width beside
            out.append([t.track_id for t in tr.update([o], 0.1 * k)])
        return out

    assert run(TrackerConfig())[6] == [] and run(TrackerConfig())[7] == run(TrackerConfig())[5]
    off = TrackerConfig()
    off.set("Car", "min_iou", 0.0)
    assert run(off)[6] == run(off)[5] != []
    assert all(f == [1] for f in run(TrackerConfig(), with_boxes=False)[1:])


def _hidden(gap: int, x_back: float = 0.0, frames_after: int = 5):
    """A car driving at 5 m/s away from the camera, seen for 10 frames (10 Hz), hidden for
    ``gap`` frames, then seen again where it drove to (``x_back`` metres to the side)."""
    out = []
    for k in range(10 + gap + frames_after):
        z = 15.0 + 0.5 * k
        out.append([] if 10 <= k < 10 + gap else [car(x_back if k >= 10 else 0.0, z)])
    return out


def test_a_car_hidden_longer_than_max_misses_gets_its_id_back():
    """Re-identification: a confirmed track deleted after max_misses (10) missed frames is
    remembered for reid_max_s (3 s) after its deletion, predicted on; a track confirmed near its
    prediction takes its id. Off (reid_max_s 0), or hidden beyond reid_max_s, or back 8 m to the side (another
    car), it is a new track."""
    ids = _ids(Tracker(), _hidden(15))
    assert ids[9] == [1] and all(f == [] for f in ids[10:26])      # the new track's 1st hit: tentative
    assert ids[-1] == [1]
    off = TrackerConfig()
    off.set("*", "reid_max_s", 0.0)
    assert _ids(Tracker(off), _hidden(15))[-1] == [2]
    assert _ids(Tracker(), _hidden(45))[-1] == [2]      # deleted at 2.0 s, back at 5.5 s: forgotten
    assert _ids(Tracker(), _hidden(15, x_back=8.0))[-1] == [2]
    tr = Tracker()
    _ids(tr, _hidden(15)[:21])                                      # the 11th miss: deleted
    assert len(tr) == 0 and tr.lost.ids.tolist() == [1]
    tr.reset()
    assert len(tr.lost) == 0                                        # a reset forgets lost tracks


def test_a_new_track_on_a_coasting_tracks_prediction_takes_its_id():
    """The detector's box of a tracked car jumps one box width aside while its stereo position
    holds (the box stages and min_iou refuse the pair): the detection starts a new track. Confirmed
    within reid_sigma of the coasting track's prediction, it takes that track's id and the coasting
    one is deleted; without re-identification the car changes id."""
    frames = []
    for k in range(16):
        o = boxed(0.0, 20.0)
        if k >= 8:
            o.box_left = o.box_left + np.array([90.0, 0.0, 90.0, 0.0])
        frames.append([o])
    tr = Tracker()
    ids = _ids(tr, frames)
    assert ids[7] == [1] and ids[8] == [] and ids[9] == ids[-1] == [1]
    assert len(tr) == 1 and tr.tracks()[0].hits == 16                # the two tracks' hits together
    off = TrackerConfig()
    off.set("*", "reid_max_s", 0.0)
    assert _ids(Tracker(off), frames)[-1] == [2]
