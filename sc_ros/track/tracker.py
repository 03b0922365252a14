"""Multi-object 3D tracker: per class, a constant-velocity Kalman filter on the ground plane and
Hungarian association on bird's-eye-view centre distance (numpy + scipy, no ROS, no torch).

Frames. Detections come in the left rectified camera frame (x right, y down, z forward,
metres; KITTI bottom-centre locations, ``rotation_y`` about the camera y axis). Without ego
poses the tracker works in that camera frame, so velocities are relative to the camera. With
ego poses (``pose`` = the camera-to-world 4x4 transform of the frame, from odometry) it works
in the *tracking frame* = the camera frame of the first posed frame after a reset, so that a
moving rig creates no apparent motion and velocities are over ground. The ground plane is
the tracking frame's x-z plane (the camera is assumed about level: a pitch of a few degrees
scales ground distances by cos(pitch)). Outputs are always in the current camera frame
(velocities in its axes).

Lifecycle (all counts in frames of the detector, see ``ClassParams``):

- birth: every detection that matches no track starts a *tentative* track; it becomes
  *confirmed* (published, and given its id) on its ``min_hits``-th matched frame. A tentative
  track that misses a frame is deleted (one false detection makes no track).
- death: a confirmed track is kept, coasting on its prediction, through up to ``max_misses``
  consecutive frames without a match and deleted at the next miss.
- ids are positive integers, unique over the tracker's life (a reset does not reuse them).

Association, per class: pairs are gated on the ground-plane distance (metres) between a track's
predicted centre and a detection's centre, at ``gate_m + gate_per_m * depth`` (depth = the
detection's camera z, because stereo depth error grows with it); the cost of a gated pair is
that distance over the gate (with ``gate_sigma`` > 0: the pair must also lie within ``gate_sigma``
innovation standard deviations, ``S = P_xz + R_xz``, and the cost is that Mahalanobis distance over
``gate_sigma``: a young or coasting track, whose velocity is uncertain, gets a wide gate, a settled
one a tight gate) plus ``iou_weight * (1 - IoU)`` of the detection's left-image box
with the track's last matched box (the image plane separates neighbours that stereo depth
noise, mostly along the viewing ray, does not: parked rows); the Hungarian method
(``scipy.optimize.linear_sum_assignment``) picks the assignment of least total cost.

Yaw: a flip of the measured yaw by pi (front/back confusion) is not motion: each measured yaw
is unwrapped to the nearest of ``theta + k pi`` around the predicted yaw before the update, so
it neither breaks association nor spins the filter. The track's heading follows the majority
of its measurements: when more of the recent measurements point the other way
(``flip_vote_decay``), the track's yaw turns by pi.

Time: ``stamp`` is in seconds. A stamp earlier than the previous one (a bag looped, a replay
restarted) resets every track; so does a change between posed and unposed frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
from scipy.optimize import linear_sum_assignment

from sc_ros.geometry.iou import iou_2d
from sc_ros.track import kalman as kf

TRACKED_CLASSES = ("Car", "Pedestrian", "Cyclist")


@dataclass
class ClassParams:
    """Tracker thresholds of one class (units in the names; frames = detector frames)."""

    q_pos: float = 0.25                  # white-acceleration density of x and z, m^2/s^3
    q_yaw: float = 1.0                   # ... of yaw, rad^2/s^3
    sigma_lateral_m: float = 0.25        # measurement std across the viewing direction (camera x), m
    sigma_depth_m: float = 0.2           # measurement std of depth at 0 m, m ...
    sigma_depth_per_m2: float = 0.0006   # ... growing by this times depth^2 (stereo), m / m^2
    sigma_yaw_rad: float = 0.2           # measurement std of yaw, rad
    init_vel_sigma_mps: float = 8.0      # prior std of a new track's speed, m/s
    init_yaw_rate_sigma: float = 0.5     # prior std of a new track's yaw rate, rad/s
    gate_m: float = 4.0                  # association gate at depth 0, m ...
    gate_per_m: float = 0.1              # ... growing by this many metres per metre of depth
    min_hits: int = 2                    # matched frames before a track is confirmed (birth)
    max_misses: int = 10                 # consecutive missed frames a confirmed track survives (death)
    gate_sigma: float = 5.0              # also gate on the Mahalanobis distance, in innovation stds (0 = off)
    iou_weight: float = 1.0              # weight of (1 - 2D IoU with the track's last left box) in the cost
    dims_alpha: float = 0.25             # weight of a new measurement in the dims / height average
    flip_vote_decay: float = 0.8         # memory of the yaw-direction vote (0 = last frame only)


DEFAULT_CLASS_PARAMS = {
    "Car": ClassParams(),
    "Pedestrian": ClassParams(q_pos=0.5, q_yaw=4.0, sigma_lateral_m=0.15, sigma_yaw_rad=0.5, init_vel_sigma_mps=2.0,
                              init_yaw_rate_sigma=1.0, gate_m=1.5, gate_per_m=0.05),
    "Cyclist": ClassParams(q_pos=0.8, q_yaw=2.0, sigma_lateral_m=0.2, sigma_yaw_rad=0.3, init_vel_sigma_mps=5.0,
                           init_yaw_rate_sigma=0.8, gate_m=2.5, gate_per_m=0.08),
}


@dataclass
class TrackerConfig:
    """Per-class parameters (``classes``; a class not named uses ``default``) and the lowest
    detection score the tracker takes (``min_score``, 0..1)."""

    classes: dict[str, ClassParams] = field(default_factory=lambda: {k: ClassParams(**v.__dict__)
                                                                     for k, v in DEFAULT_CLASS_PARAMS.items()})
    default: ClassParams = field(default_factory=ClassParams)
    min_score: float = 0.0

    def params(self, cls: str) -> ClassParams:
        return self.classes.get(cls, self.default)

    def set(self, cls: str, name: str, value) -> None:
        """Set one threshold of one class (``cls`` = '*' for every class); checks the name."""
        if name not in CLASS_PARAM_NAMES:
            raise KeyError(f"unknown tracker parameter {name!r} (known: {', '.join(CLASS_PARAM_NAMES)})")
        targets = list(self.classes.values()) + [self.default] if cls == "*" else [self.classes.setdefault(
            cls, ClassParams(**self.default.__dict__))]
        for p in targets:
            setattr(p, name, type(getattr(p, name))(value))


CLASS_PARAM_NAMES = tuple(f.name for f in fields(ClassParams))


@dataclass
class Track:
    """One track as published for a frame (current camera frame; see the module docstring).

    ``location``: bottom centre (x, y, z) m; ``rotation_y`` rad; ``dims`` (h, w, l) m (averaged);
    ``velocity``: (vx, vy, vz) m/s in the current camera axes (vy = 0 on the ground plane), over
    ground when poses were given, else relative to the camera; ``yaw_rate`` rad/s; ``hits`` /
    ``misses``: matched frames so far / consecutive misses; ``detection``: the input object
    matched this frame (None while coasting)."""

    track_id: int
    cls: str
    score: float
    location: np.ndarray
    rotation_y: float
    dims: np.ndarray
    velocity: np.ndarray
    yaw_rate: float
    hits: int
    misses: int
    confirmed: bool
    detection: object | None = None

    @property
    def speed(self) -> float:
        """Ground-plane speed, m/s."""
        return float(np.hypot(self.velocity[0], self.velocity[2]))


def _yaw_to_frame(R: np.ndarray, ry: np.ndarray) -> np.ndarray:
    """KITTI yaw (about y) of headings ``ry`` after rotating them by ``R`` (3, 3)."""
    h = np.stack([np.cos(ry), np.zeros_like(ry), -np.sin(ry)], axis=-1) @ R.T
    return np.arctan2(-h[..., 2], h[..., 0])


def _wrap(a):
    return (np.asarray(a, np.float64) + np.pi) % (2 * np.pi) - np.pi


class Tracker:
    """Call ``update(objects, stamp, pose)`` once per frame; it returns the confirmed tracks
    matched in that frame (the ones to publish). ``objects`` are duck-typed detections with
    ``cls``, ``score``, ``location`` (3,), ``rotation_y``, ``dims`` (3,) (e.g. ``Object3D``)."""

    def __init__(self, config: TrackerConfig | None = None):
        self.config = config or TrackerConfig()
        self._next_id = 1
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Drop every track (ids keep counting up)."""
        self.x = np.zeros((0, kf.STATE_DIM))
        self.P = np.zeros((0, kf.STATE_DIM, kf.STATE_DIM))
        self.cls: list[str] = []
        self.ids = np.zeros(0, np.int64)
        self.hits = np.zeros(0, np.int64)
        self.misses = np.zeros(0, np.int64)
        self.y = np.zeros(0)             # vertical coordinate of the bottom centre (tracking frame), m
        self.dims = np.zeros((0, 3))
        self.score = np.zeros(0)
        self.box = np.zeros((0, 4))      # left-image box of the last matched detection, px
        self.vote = np.zeros(0)          # yaw-direction vote: > 0 agrees with the track's yaw
        self.last_stamp: float | None = None
        self._T0_inv: np.ndarray | None = None
        self._posed: bool | None = None

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def n_confirmed(self) -> int:
        return int(np.count_nonzero(self._confirmed_mask()))

    def _confirmed_mask(self, pm: dict | None = None) -> np.ndarray:
        pm = pm if pm is not None else {c: self.config.params(c) for c in set(self.cls)}
        mh = np.array([pm[c].min_hits for c in self.cls], np.int64)
        return self.hits >= mh

    def _keep(self, m: np.ndarray) -> None:
        self.x, self.P, self.ids, self.hits = self.x[m], self.P[m], self.ids[m], self.hits[m]
        self.misses, self.y, self.dims, self.score, self.vote = (self.misses[m], self.y[m], self.dims[m],
                                                                 self.score[m], self.vote[m])
        self.box = self.box[m]
        self.cls = [c for c, k in zip(self.cls, m) if k]

    # ----------------------------------------------------------------- frames
    def _frame(self, pose: np.ndarray | None) -> np.ndarray:
        """Camera-to-tracking-frame transform (4, 4) of this frame."""
        if pose is None:
            return np.eye(4)
        pose = np.asarray(pose, np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise ValueError(f"pose must be a finite 4x4 camera-to-world transform, got shape {pose.shape}")
        if self._T0_inv is None:
            self._T0_inv = np.linalg.inv(pose)
        return self._T0_inv @ pose

    def _meas_noise(self, params: list[ClassParams], depth: np.ndarray, R2: np.ndarray) -> np.ndarray:
        """Measurement covariances (N, 3, 3) in the tracking frame: camera x and z stds rotated
        by the x-z block ``R2`` of the camera-to-tracking rotation."""
        lat = np.array([p.sigma_lateral_m for p in params])
        dep = np.array([p.sigma_depth_m + p.sigma_depth_per_m2 * d * d for p, d in zip(params, depth)])
        yaw = np.array([p.sigma_yaw_rad for p in params])
        C = np.zeros((len(params), 2, 2))
        C[:, 0, 0], C[:, 1, 1] = lat ** 2, dep ** 2
        R = np.zeros((len(params), 3, 3))
        R[:, :2, :2] = R2[None] @ C @ R2.T[None]
        R[:, 2, 2] = yaw ** 2
        return R

    # ----------------------------------------------------------------- the step
    def update(self, objects, stamp: float, pose: np.ndarray | None = None) -> list[Track]:
        """Track one frame of detections at ``stamp`` seconds (``pose``: camera-to-world 4x4 or
        None); returns the confirmed tracks matched in this frame."""
        stamp = float(stamp)
        posed = pose is not None
        if self.last_stamp is not None and (stamp < self.last_stamp or posed != self._posed):
            self.reset()
        dt = 0.0 if self.last_stamp is None else stamp - self.last_stamp
        self.last_stamp, self._posed = stamp, posed
        T = self._frame(pose)
        Rc, tc = T[:3, :3], T[:3, 3]
        R2 = Rc[np.ix_([0, 2], [0, 2])]
        cfg = self.config
        objs = [o for o in objects if float(o.score) >= cfg.min_score]
        pm = {c: cfg.params(c) for c in set(self.cls) | {o.cls for o in objs}}   # class -> params, this frame

        # Predict every track to this stamp.
        if len(self) and dt > 0:
            par = [pm[c] for c in self.cls]
            self.x, self.P = kf.predict(self.x, self.P, dt, np.array([p.q_pos for p in par]),
                                        np.array([p.q_yaw for p in par]))

        # Detections in the tracking frame.
        n = len(objs)
        loc_cam = np.array([o.location for o in objs], np.float64).reshape(n, 3)
        loc = loc_cam @ Rc.T + tc
        yaw = _yaw_to_frame(Rc, np.array([float(o.rotation_y) for o in objs])) if n else np.zeros(0)
        z = np.stack([loc[:, 0], loc[:, 2], yaw], axis=1) if n else np.zeros((0, 3))
        dpar = [pm[o.cls] for o in objs]
        box = np.array([getattr(o, "box_left", np.zeros(4)) for o in objs], np.float64).reshape(n, 4)
        Rm = self._meas_noise(dpar, loc_cam[:, 2], R2) if n else np.zeros((0, 3, 3))

        # Associate per class.
        det_track = np.full(n, -1, np.int64)
        for c in sorted({o.cls for o in objs}):
            di = np.array([k for k, o in enumerate(objs) if o.cls == c], np.int64)
            ti = np.array([k for k, tc_ in enumerate(self.cls) if tc_ == c], np.int64)
            if len(ti) == 0:
                continue
            p = pm[c]
            d = np.hypot(z[di, 0][:, None] - self.x[ti, 0][None], z[di, 1][:, None] - self.x[ti, 1][None])
            gate = (p.gate_m + p.gate_per_m * np.maximum(loc_cam[di, 2], 0.0))[:, None]
            ok_pair = d <= gate
            cost = d / gate
            if p.gate_sigma > 0:                        # Mahalanobis distance with S = P + R (x, z)
                S = self.P[ti][None, :, :2, :2] + Rm[di][:, None, :2, :2]          # (D, T, 2, 2)
                r = np.stack([z[di, 0][:, None] - self.x[ti, 0][None], z[di, 1][:, None] - self.x[ti, 1][None]], -1)
                det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
                m2 = (S[..., 1, 1] * r[..., 0] ** 2 - 2 * S[..., 0, 1] * r[..., 0] * r[..., 1]
                      + S[..., 0, 0] * r[..., 1] ** 2) / det
                ok_pair &= m2 <= p.gate_sigma ** 2
                cost = np.sqrt(m2) / p.gate_sigma
            if p.iou_weight > 0:                        # image-plane overlap with the track's last box
                cost = cost + p.iou_weight * (1.0 - iou_2d(box[di], self.box[ti]))
            cost = np.where(ok_pair, cost, 1e9)
            r, k = linear_sum_assignment(cost)
            ok = cost[r, k] < 1e9
            det_track[di[r[ok]]] = ti[k[ok]]

        # Update matched tracks.
        matched = det_track >= 0
        track_det = np.full(len(self), -1, np.int64)
        track_det[det_track[matched]] = np.nonzero(matched)[0]
        if matched.any():
            ti, di = det_track[matched], np.nonzero(matched)[0]
            zm = z[di].copy()
            pred_yaw = self.x[ti, 2]
            # Unwrap the measured yaw to the nearest of yaw + k pi around the prediction.
            diff = zm[:, 2] - pred_yaw
            half = (diff + np.pi / 2) % np.pi - np.pi / 2
            agrees = np.abs(_wrap(diff)) <= np.pi / 2
            zm[:, 2] = pred_yaw + half
            self.x[ti], self.P[ti] = kf.update(self.x[ti], self.P[ti], zm, Rm[di])
            decay = np.array([dpar[d].flip_vote_decay for d in di])
            a = np.array([dpar[d].dims_alpha for d in di])
            vote = decay * self.vote[ti] + np.where(agrees, 1.0, -1.0)
            flip = vote < 0                             # the measurements point the other way
            self.x[ti[flip], 2] += np.pi
            self.vote[ti] = np.abs(vote)
            dims = np.array([objs[d].dims for d in di], np.float64).reshape(-1, 3)
            self.dims[ti] = (1 - a)[:, None] * self.dims[ti] + a[:, None] * dims
            self.y[ti] = (1 - a) * self.y[ti] + a * loc[di, 1]
            self.score[ti] = [float(objs[d].score) for d in di]
            self.box[ti] = box[di]
            self.hits[ti] += 1
            self.misses[ti] = 0

        # Misses: tentative tracks die at once, confirmed ones after max_misses.
        if len(self):
            unmatched = track_det < 0
            self.misses[unmatched] += 1
            maxm = np.array([pm[c].max_misses for c in self.cls], np.int64)
            conf = self._confirmed_mask(pm)
            dead = unmatched & ((~conf) | (self.misses > maxm))
            if dead.any():
                keep = ~dead
                track_det = track_det[keep]
                self._keep(keep)

        # Births.
        new = np.nonzero(~matched)[0]
        if len(new):
            x0, P0 = kf.initial_state(z[new], Rm[new], np.array([dpar[k].init_vel_sigma_mps for k in new]),
                                      np.array([dpar[k].init_yaw_rate_sigma for k in new]))
            self.x = np.concatenate([self.x, x0])
            self.P = np.concatenate([self.P, P0])
            self.ids = np.concatenate([self.ids, np.arange(self._next_id, self._next_id + len(new))])
            self._next_id += len(new)
            self.cls += [objs[k].cls for k in new]
            self.hits = np.concatenate([self.hits, np.ones(len(new), np.int64)])
            self.misses = np.concatenate([self.misses, np.zeros(len(new), np.int64)])
            self.y = np.concatenate([self.y, loc[new, 1]])
            self.dims = np.concatenate([self.dims, np.array([objs[k].dims for k in new], np.float64).reshape(-1, 3)])
            self.score = np.concatenate([self.score, [float(objs[k].score) for k in new]])
            self.vote = np.concatenate([self.vote, np.ones(len(new))])
            self.box = np.concatenate([self.box, box[new]])
            track_det = np.concatenate([track_det, new])

        conf = self._confirmed_mask(pm)
        idx = np.nonzero(conf & (track_det >= 0))[0]
        return self._tracks(idx, Rc, tc, conf, [objs[track_det[i]] for i in idx])

    # ----------------------------------------------------------------- outputs
    def _tracks(self, idx: np.ndarray, Rc: np.ndarray, tc: np.ndarray, conf: np.ndarray, dets=None) -> list[Track]:
        """Tracks ``idx`` in the camera frame of (Rc, tc) (camera-to-tracking rotation, translation)."""
        x = self.x[idx]
        p_trk = np.stack([x[:, 0], self.y[idx], x[:, 1]], axis=1)
        loc = (p_trk - tc) @ Rc                                   # R^T (p - t)
        vel = np.stack([x[:, 3], np.zeros(len(idx)), x[:, 4]], axis=1) @ Rc
        ry = _wrap(_yaw_to_frame(Rc.T, x[:, 2]))
        dets = dets if dets is not None else [None] * len(idx)
        return [Track(int(self.ids[i]), self.cls[i], float(self.score[i]), loc[k], float(ry[k]), self.dims[i].copy(),
                      vel[k], float(x[k, 5]), int(self.hits[i]), int(self.misses[i]), bool(conf[i]), dets[k])
                for k, i in enumerate(idx)]

    def tracks(self, pose: np.ndarray | None = None, confirmed_only: bool = True) -> list[Track]:
        """Every live track (coasting ones too) in the camera frame of ``pose`` (the last
        frame's pose when tracking with odometry; None: the camera frame)."""
        T = np.eye(4) if pose is None or self._T0_inv is None else self._T0_inv @ np.asarray(pose, np.float64)
        conf = self._confirmed_mask()
        m = conf if confirmed_only else np.ones(len(self), bool)
        return self._tracks(np.nonzero(m)[0], T[:3, :3], T[:3, 3], conf)
