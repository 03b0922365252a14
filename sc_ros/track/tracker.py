"""Multi-object 3D tracker: per class, a constant-velocity Kalman filter on the ground plane and
Hungarian association on bird's-eye-view centre distance and left-image box overlap (numpy +
scipy, no ROS, no torch).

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
  track that misses more than ``tentative_max_misses`` consecutive frames (default 0: its first
  miss) is deleted (one false detection makes no track). A *contested* birth, one whose left box
  overlaps a live track's last box by ``contested_iou`` or more (a detection that jumped to the
  car behind or beside a tracked one, or a second detection of it), is confirmed on its
  ``contested_min_hits``-th matched frame instead.
- death: a confirmed track is kept, coasting on its prediction, through up to ``max_misses``
  consecutive frames without a match and deleted at the next miss.
- duplicates: a track left unmatched whose last left-image box overlaps a matched detection's box
  by ``merge_iou`` or more (within the widened gates of the recovery stage) follows the same
  object as that detection's track: of the two, the one with more hits keeps the detection (and
  its id), the other is deleted.
- re-identification: a confirmed track deleted after ``max_misses`` is remembered for
  ``reid_max_s`` seconds, its filter predicted on (its position uncertainty growing with the
  process noise). A track confirmed on this frame takes the id (and the hit count and class
  scores) of a remembered track, or of a *coasting* confirmed one (alive, not matched this
  frame), of its association class whose predicted ground-plane position lies within
  ``reid_sigma`` standard deviations of its own (Mahalanobis, ``S`` = the two position
  covariances) and within the recovery reach (the metric gate times ``recover_gate_scale``);
  the Hungarian method pairs them on that distance, and a coasting track whose id is taken is
  deleted. So an object that the detector loses for longer than ``max_misses`` frames (a car
  hidden behind another, a run of missed detections) and one that the association gave up on
  (its box jumped, its depth wandered) keeps its id, without keeping coasting tracks alive that
  would compete for other objects' detections. Not in AB3DMOT; measured on the tuning drives
  (seed 2120, 10 x 100 frames, stored detections): Car ID switches 55 -> 50, Pedestrian 16 -> 13,
  result tracks 222 -> 192, HOTA within 0.1; ``reid_sigma`` 3 / 5 / 8 and ``reid_max_s`` 1 / 3 /
  6 all within 3 switches of each other.
- ids are positive integers, unique over the tracker's life (a reset does not reuse them).

Association, all classes at once (a pair of different classes, other than two of one group, is never
allowed), in three stages:

1. gates: pairs are gated on the ground-plane distance (metres) between a track's predicted
   centre and a detection's centre, at ``gate_m + gate_per_m * depth`` (depth = the detection's
   camera z, because stereo depth error grows with it), and (``gate_sigma`` > 0) on the
   Mahalanobis distance, at ``gate_sigma`` innovation standard deviations (``S = P_xz + R_xz``: a
   young or coasting track, whose velocity is uncertain, gets a wide gate, a settled one a tight
   gate), and (``min_iou`` > 0, cars by default: 0.3) on the overlap of the two left-image boxes
   (a detection whose box overlaps a car track's by less is another car, however close its
   stereo position: cars one behind the other in a lane or a parked row). The cost of a gated
   pair is that Mahalanobis distance over ``gate_sigma`` (the metric
   distance over the gate where ``gate_sigma`` = 0) plus ``iou_weight * (1 - IoU)`` of the
   detection's left-image box with the track's last matched box (the image plane separates
   neighbours that stereo depth noise, mostly along the viewing ray, does not: parked rows); the
   Hungarian method (``scipy.optimize.linear_sum_assignment``) picks the assignment of least
   total cost.
2. recovery: the detections and tracks left over, with both gates widened by
   ``recover_gate_scale``, and only pairs whose boxes overlap by ``recover_iou`` or more (a track
   whose prediction drifted, e.g. a velocity thrown off by depth noise, is found again by its
   image box instead of being re-born under a new id). Only tracks missed for at most
   ``box_max_misses`` consecutive frames take part here and in stage 3: an older last box no
   longer shows where the object is.
3. depth outliers: a detection still left over whose box overlaps a *confirmed* track's last box
   by ``outlier_iou`` or more, at any 3D distance, is that track seen with a wrong depth (the
   stereo depth of small, far or occluded cars fails by 10-30 m now and then while its image box
   stays right): it is matched (the track keeps its id and counts a hit) but its 3D position is
   not used in the filter.

Boxes. With the left camera's projection matrix (``update(..., camera=P)``) every box-overlap
term (association cost, recovery, depth outliers, duplicates, contested births) compares a
detection with the track's *predicted* box once the track has missed ``predict_box_misses``
frames (default 2): the last matched box's corners back-projected at the track's filtered
depth, moved with the track's predicted ground-plane displacement and projected from the
current camera (``_predicted_boxes``). Otherwise, and without the camera matrix, the last box
as it was seen: on a moving rig a near parked car's box slides by tens of pixels over a few
missed frames.

Measurement noise (stereo): the position error of a detection is an ellipse aligned with the
viewing ray: ``sigma_depth_m + sigma_depth_per_m2 * z^2`` in range (the stereo law
``sigma_z = z^2 sigma_d / (f b)``, scaled from depth to range along the ray) and
``sigma_lateral_m`` across it.

Velocity output: a track's velocity that lies within ``still_sigma`` standard deviations of zero
(Mahalanobis distance with its covariance ``P_v``) is published as zero: the data do not show the
object moving (parked cars, whose apparent motion is stereo depth noise). The filter state keeps
the estimate.

Yaw: a flip of the measured yaw by pi (front/back confusion) is not motion: each measured yaw
is unwrapped to the nearest of ``theta + k pi`` around the predicted yaw before the update, so
it neither breaks association nor spins the filter. The track's heading follows the majority
of its measurements: when more of the recent measurements point the other way
(``flip_vote_decay``), the track's yaw turns by pi.

Class groups (``TrackerConfig.class_groups``, default Pedestrian + Cyclist): the classes of a
group are tracked as one kind of object, because the detector's class between them is unsure
(its box regression is class-agnostic: a person is often reported twice, as a pedestrian and as
a cyclist, with the same box, and the higher score changes class from frame to frame). In a
frame, detections of one group whose left boxes overlap by ``same_object_iou`` or more are one
object: the highest-scored one is kept. Association pairs any classes of a group, with the
group's first class's thresholds. A track's published class is the one with the largest sum of
detection scores over its matched frames (each frame's merged detections add their own class's
score), so a pedestrian the detector now and then calls a cyclist keeps one track and one class.

Scores: a detection scored below its class's ``detection_min_score`` (or the config's
``min_score``, whichever is higher) is not tracked (judged on ``detection_score``, the detector's
score before its depth confidence, where a detection has one); the detector still publishes it, without an
id. Default 0 for cars and 0.25 for pedestrians and cyclists: under the detector's defaults
(score threshold 0.25, ``unrefined_score_factor`` 0.7) that leaves out the people the dense
alignment did not refine whose raw score is below 0.36, which on the tuning drives (seeds 2120
and 2122, 10 x 100 frames each) were mostly false detections that made short tracks: Pedestrian
HOTA 32.3 -> 34.9 and 35.3 -> 36.6, Cyclist 14.6 -> 24.9 and 30.3 -> 34.3, Car unchanged
(README.md, "Tracking").

Time: ``stamp`` is in seconds. A stamp earlier than the previous one (a bag looped, a replay
restarted) resets every track; so does a change between posed and unposed frames.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field, fields

import numpy as np

from sc_ros.track import kalman as kf

TRACKED_CLASSES = ("Car", "Pedestrian", "Cyclist")


def linear_sum_assignment(cost: np.ndarray):
    """``scipy.optimize.linear_sum_assignment``, imported on first use: importing scipy.optimize
    takes about 0.5 s (scipy.linalg, scipy.special, linprog), half of the node module's import
    time, and the first frame has no track to associate."""
    from scipy.optimize import linear_sum_assignment as lsa

    return lsa(cost)


def preload_in_background() -> threading.Thread:
    """Import scipy.optimize on a daemon thread (started by the node once it is subscribed, while
    the first frame runs in the inference engine, which releases the GIL), so that the second
    frame does not pay the import. An import running on this thread when ``linear_sum_assignment``
    is first called is waited for by Python's import lock, not repeated."""
    def _load() -> None:
        import scipy.optimize  # noqa: F401

    t = threading.Thread(target=_load, name="sc_ros-preload-scipy", daemon=True)
    t.start()
    return t


@dataclass
class ClassParams:
    """Tracker thresholds of one class (units in the names; frames = detector frames)."""

    q_pos: float = 0.5                   # white-acceleration density of x and z, m^2/s^3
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
    min_iou: float = 0.0                 # 1st stage: pairs whose two boxes overlap less are not allowed (0 = off)
    dims_alpha: float = 0.25             # weight of a new measurement in the dims / height average
    flip_vote_decay: float = 0.8         # memory of the yaw-direction vote (0 = last frame only)
    tentative_max_misses: int = 0        # consecutive missed frames a tentative track survives
    recover_iou: float = 0.3             # 2nd stage (recovery): min 2D IoU with the track's last box (0 = off) ...
    recover_gate_scale: float = 2.0      # ... with both gates widened by this factor
    outlier_iou: float = 0.5             # 3rd stage (depth outlier): min IoU with a confirmed track's box (0 = off)
    merge_iou: float = 0.5               # min IoU of a coasting track's last box with a matched detection (0 = off)
    still_sigma: float = 2.0             # a velocity within this many stds of 0 is published as 0 (0 = off)
    contested_iou: float = 0.3           # a birth whose box overlaps a live track's last box this much (0 = off) ...
    contested_min_hits: int = 3          # ... is confirmed on this many matched frames instead of min_hits
    box_max_misses: int = 5              # stages 2 and 3 (box overlap) take tracks missed at most this many frames
    detection_min_score: float = 0.0     # detections of this class scored lower are not tracked (0..1)
    predict_box_misses: int = 2          # with the camera matrix: predicted boxes for tracks missed this many frames
    reid_max_s: float = 3.0              # a deleted confirmed track is remembered this long (re-identification), s
    reid_sigma: float = 5.0              # re-identification gate, in innovation stds of the two positions

DEFAULT_CLASS_PARAMS = {
    "Car": ClassParams(min_iou=0.3),
    "Pedestrian": ClassParams(q_pos=0.5, q_yaw=4.0, sigma_lateral_m=0.15, sigma_yaw_rad=0.5, init_vel_sigma_mps=2.0,
                              init_yaw_rate_sigma=1.0, gate_m=1.5, gate_per_m=0.05, detection_min_score=0.25),
    "Cyclist": ClassParams(q_pos=0.8, q_yaw=2.0, sigma_lateral_m=0.2, sigma_yaw_rad=0.3, init_vel_sigma_mps=5.0,
                           init_yaw_rate_sigma=0.8, gate_m=2.5, gate_per_m=0.08, detection_min_score=0.25),
}


@dataclass
class TrackerConfig:
    """Per-class parameters (``classes``; a class not named uses ``default``) and the lowest
    detection score the tracker takes for any class (``min_score``, 0..1; each class's own floor
    is its ``detection_min_score``)."""

    classes: dict[str, ClassParams] = field(default_factory=lambda: {k: ClassParams(**v.__dict__)
                                                                     for k, v in DEFAULT_CLASS_PARAMS.items()})
    default: ClassParams = field(default_factory=ClassParams)
    min_score: float = 0.0
    # Classes tracked as one kind of object (module doc, "Class groups"); a group's tracks use
    # its first class's thresholds. () = every class on its own.
    class_groups: tuple[tuple[str, ...], ...] = (("Pedestrian", "Cyclist"),)
    same_object_iou: float = 0.7         # detections of one group whose left boxes overlap this much are one (0 = off)

    def params(self, cls: str) -> ClassParams:
        return self.classes.get(cls, self.default)

    def group_of(self, cls: str) -> str:
        """The association class of ``cls``: its group's first class, or itself."""
        for g in self.class_groups:
            if cls in g:
                return g[0]
        return cls

    def set(self, cls: str, name: str, value) -> None:
        """Set one threshold of one class (``cls`` = '*' for every class); checks the name."""
        if name not in CLASS_PARAM_NAMES:
            raise KeyError(f"unknown tracker parameter {name!r} (known: {', '.join(CLASS_PARAM_NAMES)})")
        targets = list(self.classes.values()) + [self.default] if cls == "*" else [self.classes.setdefault(
            cls, ClassParams(**self.default.__dict__))]
        for p in targets:
            setattr(p, name, type(getattr(p, name))(value))


def parse_class_groups(text: str) -> tuple[tuple[str, ...], ...]:
    """Class groups from ``"Pedestrian+Cyclist,A+B"`` (groups separated by ',', classes by '+';
    empty: none). Raises ValueError naming the entry for an empty class name or a class in two
    groups."""
    groups, seen = [], set()
    for entry in (e.strip() for e in str(text).split(",")):
        if not entry:
            continue
        names = tuple(c.strip() for c in entry.split("+"))
        if any(not c for c in names):
            raise ValueError(f"class group {entry!r}: empty class name (expected CLASS+CLASS)")
        twice = seen.intersection(names) or {c for c in names if names.count(c) > 1}
        if twice:
            raise ValueError(f"class group {entry!r}: {', '.join(sorted(twice))} in more than one place")
        seen.update(names)
        groups.append(names)
    return tuple(groups)


def format_class_groups(groups: tuple[tuple[str, ...], ...]) -> str:
    return ",".join("+".join(g) for g in groups)


CLASS_PARAM_NAMES = tuple(f.name for f in fields(ClassParams))
_F = {name: k for k, name in enumerate(CLASS_PARAM_NAMES)}     # column of each field in a parameter table
_NO_BOX = np.zeros(4)
_XZ3, _XZ6 = np.array([0, 1, 4]), np.array([0, 1, 7])   # (0,0), (0,1), (1,1) of flattened 3x3 / 6x6
_V6 = np.array([21, 22, 28])                            # (3,3), (3,4), (4,4) of a flattened 6x6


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
    c, s = np.cos(ry), np.sin(ry)                     # heading (c, 0, -s); rotated: R @ heading
    return np.arctan2(R[2, 2] * s - R[2, 0] * c, R[0, 0] * c - R[0, 2] * s)


def _box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2D IoU (len(a), len(b)) of boxes (x1, y1, x2, y2); 0 where a union is empty."""
    w = np.minimum(a[:, 2][:, None], b[:, 2]) - np.maximum(a[:, 0][:, None], b[:, 0])
    h = np.minimum(a[:, 3][:, None], b[:, 3]) - np.maximum(a[:, 1][:, None], b[:, 1])
    inter = np.maximum(w, 0.0) * np.maximum(h, 0.0)
    union = ((a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]))[:, None] + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]) - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def _pair_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2D IoU (K,) of boxes ``a[k]`` and ``b[k]`` (K, 4) (x1, y1, x2, y2), pair by pair: the same
    expressions as ``_box_iou``'s entries; 0 where a union is empty."""
    a0, a1, a2, a3 = a.T
    b0, b1, b2, b3 = b.T
    w = np.minimum(a2, b2) - np.maximum(a0, b0)
    h = np.minimum(a3, b3) - np.maximum(a1, b1)
    inter = np.maximum(w, 0.0) * np.maximum(h, 0.0)
    union = (a2 - a0) * (a3 - a1) + (b2 - b0) * (b3 - b1) - inter
    pos = union > 0
    if pos.all():
        return inter / union
    return np.where(pos, inter / np.where(pos, union, 1.0), 0.0)


def _mahalanobis2(r0, r1, S00, S01, S11):
    """Squared Mahalanobis distance of offsets (r0, r1) under 2x2 covariances [[S00, S01], [S01,
    S11]] (arrays broadcast): r^T S^-1 r in closed form."""
    return (S11 * r0 * r0 - 2 * S01 * r0 * r1 + S00 * r1 * r1) / (S00 * S11 - S01 * S01)


def _wrap(a):
    return (np.asarray(a, np.float64) + np.pi) % (2 * np.pi) - np.pi


@dataclass
class _Detections:
    """One frame's detections (those of ``min_score`` or more), each row one detection: class
    row in the parameter table ``cls`` (D,) and its parameters ``par`` (D, F); location ``loc``
    (D, 3) m and measurement ``z`` (D, 3) (x m, z m, yaw rad) in the tracking frame; left box
    ``box`` (D, 4) px; ``score``; ``dims`` (D, 3) m; measurement noise ``R`` (D, 3, 3); metric
    association gate ``gate`` (D,) m."""

    objs: list
    names: list[str]
    cls: np.ndarray
    par: np.ndarray
    loc: np.ndarray
    z: np.ndarray
    box: np.ndarray
    score: np.ndarray
    dims: np.ndarray
    R: np.ndarray
    gate: np.ndarray
    votes: list[dict[str, float] | None] | None = None   # class -> score of each grouped detection


@dataclass
class _LostTracks:
    """Deleted confirmed tracks remembered for re-identification (module doc): per row the id,
    association class ``cls``, filter state ``x`` (L, 6) and covariance ``P`` (L, 6, 6) in the
    tracking frame (predicted on every frame), ``hits``, summed class scores ``class_score`` and the
    ``stamp`` (s) of the deletion."""

    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    cls: list[str] = field(default_factory=list)
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, kf.STATE_DIM)))
    P: np.ndarray = field(default_factory=lambda: np.zeros((0, kf.STATE_DIM, kf.STATE_DIM)))
    hits: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    class_score: list[dict[str, float]] = field(default_factory=list)
    stamp: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return len(self.ids)

    def keep(self, m: np.ndarray) -> None:
        self.ids, self.x, self.P, self.hits, self.stamp = self.ids[m], self.x[m], self.P[m], self.hits[m], self.stamp[m]
        self.cls = [c for c, k in zip(self.cls, m) if k]
        self.class_score = [c for c, k in zip(self.class_score, m) if k]

    def add(self, ids, cls, x, P, hits, class_score, stamp: float) -> None:
        self.ids = np.concatenate([self.ids, ids])
        self.cls += list(cls)
        self.x = np.concatenate([self.x, x])
        self.P = np.concatenate([self.P, P])
        self.hits = np.concatenate([self.hits, hits])
        self.class_score += [dict(c) for c in class_score]
        self.stamp = np.concatenate([self.stamp, np.full(len(ids), stamp)])


@dataclass
class _Pairs:
    """Candidate (detection ``d``, track ``t``) pairs of a frame, (K,) each, in (d, t) order:
    the detection's parameters ``par`` (K, F); ground-plane distance over the metric gate
    ``d_gate``; Mahalanobis distance over ``gate_sigma`` ``m`` (0 where gate_sigma = 0); 2D IoU of
    the detection's box with the track's last box ``iou`` and its cost ``box_cost`` =
    ``iou_weight * (1 - iou)``."""

    d: np.ndarray
    t: np.ndarray
    par: np.ndarray
    d_gate: np.ndarray
    m: np.ndarray
    iou: np.ndarray
    box_cost: np.ndarray
    mahalanobis: bool = False               # every pair's class has gate_sigma > 0
    boxed: np.ndarray | None = None         # both boxes of the pair are known (else min_iou does not apply)
    _widened: np.ndarray | None = None

    def cost(self, widen: bool) -> np.ndarray:
        """Association cost (K,) (inf: not allowed): the Mahalanobis distance in gate units (or
        the metric distance where gate_sigma = 0) plus ``iou_weight * (1 - IoU)``; ``widen``: both
        gates times ``recover_gate_scale`` (stage 2 and the duplicates, which share it)."""
        if widen and self._widened is not None:
            return self._widened
        m, dg = self.m, self.d_gate
        if widen:
            sc = self.par[:, _F["recover_gate_scale"]]
            m, dg = m / sc, dg / sc
        ok = (dg <= 1.0) & (m <= 1.0)
        if not widen and self.boxed is not None:
            ok &= (self.iou >= self.par[:, _F["min_iou"]]) | ~self.boxed
        dist = m if self.mahalanobis else np.where(self.par[:, _F["gate_sigma"]] > 0, m, dg)
        cost = np.where(ok, dist + self.box_cost, np.inf)
        if widen:
            self._widened = cost
        return cost


def _floor_score(o) -> float:
    """The score the class floor judges: the detector's score before its depth confidence
    (``Object3D.detection_score``) where the detection has one, else its score."""
    ds = getattr(o, "detection_score", None)
    return float(o.score if ds is None else ds)


class Tracker:
    """Call ``update(objects, stamp, pose)`` once per frame; it returns the confirmed tracks
    matched in that frame (the ones to publish). ``objects`` are duck-typed detections with
    ``cls``, ``score``, ``location`` (3,), ``rotation_y``, ``dims`` (3,) (e.g. ``Object3D``)."""

    def __init__(self, config: TrackerConfig | None = None):
        self.config = config or TrackerConfig()
        self._next_id = 1
        self._ptab = None
        self._plain_gates = False
        self._p_inv = None               # (camera matrix bytes, inverse of its 3x3 part)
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
        # With a camera matrix: the last box's corners (top-left, bottom-right) back-projected to
        # the track's depth, tracking frame (T, 2, 3) m (NaN: none), and the track's (x, z) then,
        # so that the box can be carried to where the filter predicts the object (_predicted_boxes)
        self.box_pts = np.zeros((0, 2, 3))
        self.box_ref = np.zeros((0, 2))
        self._abox = self.box            # the boxes association compares with (this frame's)
        self.contested = np.zeros(0, bool)  # born overlapping a live track (contested_iou)
        self.vote = np.zeros(0)          # yaw-direction vote: > 0 agrees with the track's yaw
        self.class_score: list[dict[str, float]] = []   # summed detection score per class (published class)
        self._cls_idx = np.zeros(0, np.int64)    # row of each track's class in the parameter table
        # Lost tracks (module doc, "Re-identification"): deleted confirmed tracks, predicted on
        self.lost = _LostTracks()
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
        mh = np.array([pm[c].contested_min_hits if k else pm[c].min_hits for c, k in zip(self.cls, self.contested)],
                      np.int64).reshape(len(self.cls))
        return self.hits >= mh

    def _min_hits(self, par: np.ndarray) -> np.ndarray:
        """Matched frames each track needs to be confirmed (``par``: its parameter rows)."""
        return np.where(self.contested, par[:, _F["contested_min_hits"]], par[:, _F["min_hits"]])

    def _keep(self, m: np.ndarray) -> None:
        self.x, self.P, self.ids, self.hits = self.x[m], self.P[m], self.ids[m], self.hits[m]
        self._cls_idx = self._cls_idx[m]
        self.misses, self.y, self.dims, self.score, self.vote = (self.misses[m], self.y[m], self.dims[m],
                                                                 self.score[m], self.vote[m])
        self.box, self.contested = self.box[m], self.contested[m]
        self.box_pts, self.box_ref, self._abox = self.box_pts[m], self.box_ref[m], self._abox[m]
        self.cls = [c for c, k in zip(self.cls, m) if k]
        self.class_score = [c for c, k in zip(self.class_score, m) if k]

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

    def _param_table(self, classes: list[str]) -> tuple[dict[str, int], np.ndarray]:
        """(class -> row, (C, F) float table of every ``ClassParams`` field) for ``classes``;
        cached while the config's values do not change."""
        cfg = self.config
        key = tuple(classes)
        vals = tuple(tuple(cfg.params(c).__dict__.values()) for c in classes)     # the fields, in order
        if self._ptab is None or self._ptab[0] != key or self._ptab[1] != vals:
            self._ptab = (key, vals, {c: k for k, c in enumerate(classes)}, np.array(vals, np.float64).reshape(
                len(classes), len(CLASS_PARAM_NAMES)))
            tab = self._ptab[3]
            # every class gates on the Mahalanobis distance, with metric gates > 0 at any depth
            # and a widening > 0: then _pairs skips the per-pair cases for the other settings
            self._plain_gates = bool(np.all(tab[:, _F["gate_sigma"]] > 0) and np.all(tab[:, _F["gate_m"]] > 0)
                                     and np.all(tab[:, _F["gate_per_m"]] >= 0)
                                     and np.all(tab[:, _F["recover_gate_scale"]] > 0))
        return self._ptab[2], self._ptab[3]

    @staticmethod
    def _meas_noise(par: np.ndarray, loc_cam: np.ndarray, R2: np.ndarray) -> np.ndarray:
        """Measurement covariances (N, 3, 3) in the tracking frame. In the camera's x-z plane the
        position error is an ellipse aligned with the viewing ray (stereo: depth error along the
        ray, ``sigma_depth_m + sigma_depth_per_m2 * z^2`` in range, ``sigma_lateral_m`` across it),
        then rotated by the x-z block ``R2`` of the camera-to-tracking rotation. ``par``: (N, F)
        parameter rows (``_param_table``); ``loc_cam`` (N, 3) camera-frame locations."""
        x, z = loc_cam[:, 0], np.maximum(loc_cam[:, 2], 1e-3)
        rng = np.sqrt(x * x + z * z)
        c, s = z / rng, x / rng                               # the ray's direction cosines (z, x)
        # range std: the depth std (a function of z) scaled from depth to range along the ray
        sd = (par[:, _F["sigma_depth_m"]] + par[:, _F["sigma_depth_per_m2"]] * z * z) / np.maximum(c, 0.2)
        sl = par[:, _F["sigma_lateral_m"]]
        # ray direction in camera (x, z): (s, c), across it: (c, -s); u, v: both in tracking (x, z)
        u0, u1 = R2[0, 0] * s + R2[0, 1] * c, R2[1, 0] * s + R2[1, 1] * c
        v0, v1 = R2[0, 0] * c - R2[0, 1] * s, R2[1, 0] * c - R2[1, 1] * s
        sd2, sl2 = sd * sd, sl * sl
        R = np.zeros((len(par), 3, 3))
        R[:, 0, 0] = sd2 * u0 * u0 + sl2 * v0 * v0
        R[:, 0, 1] = R[:, 1, 0] = sd2 * u0 * u1 + sl2 * v0 * v1
        R[:, 1, 1] = sd2 * u1 * u1 + sl2 * v1 * v1
        R[:, 2, 2] = par[:, _F["sigma_yaw_rad"]] ** 2
        return R

    def _detections(self, objs: list, names: list[str], cidx: dict[str, int], tab: np.ndarray, Rc: np.ndarray,
                    tc: np.ndarray) -> _Detections:
        """This frame's detections ``objs`` (of classes ``names``) in the tracking frame of the
        camera-to-tracking rotation ``Rc`` and translation ``tc`` (m)."""
        n = len(objs)
        cls = np.array([cidx[c] for c in names], np.int64)
        par = tab[cls]
        loc_cam = np.array([o.location for o in objs], np.float64).reshape(n, 3)
        loc = loc_cam @ Rc.T + tc
        yaw = _yaw_to_frame(Rc, np.array([float(o.rotation_y) for o in objs])) if n else np.zeros(0)
        z = np.empty((n, 3))
        z[:, 0], z[:, 1], z[:, 2] = loc[:, 0], loc[:, 2], yaw
        box = np.array([getattr(o, "box_left", _NO_BOX) for o in objs], np.float64).reshape(n, 4)
        score = np.array([float(o.score) for o in objs], np.float64)
        dims = np.array([o.dims for o in objs], np.float64).reshape(n, 3)
        R = self._meas_noise(par, loc_cam, Rc[::2, ::2])                  # x-z block of the rotation
        gate = par[:, _F["gate_m"]] + par[:, _F["gate_per_m"]] * np.maximum(loc_cam[:, 2], 0.0)
        return _Detections(objs, names, cls, par, loc, z, box, score, dims, R, gate)

    def _pairs(self, det: _Detections, predicted: bool = False) -> _Pairs:
        """The detection-track pairs that some stage's gates may let through (same class, within
        the metric gate widened by ``recover_gate_scale`` where that widens it) and their terms:
        every other pair is forbidden in every gated stage, so the costs are computed for a few
        pairs per detection instead of all D x T (the terms of a pair are the same expressions).
        ``min_iou`` holds for pairs whose two boxes are known and whose track box is current: the
        previous frame's, or any with the camera matrix (``predicted``: boxes carried forward); a
        box left behind by missed frames without it no longer shows where the object is."""
        r0 = det.z[:, 0][:, None] - self.x[:, 0]
        r1 = det.z[:, 1][:, None] - self.x[:, 1]
        d2 = r0 * r0 + r1 * r1
        sc = det.par[:, _F["recover_gate_scale"]]
        reach = det.gate * np.maximum(sc, 1.0)
        # a pair within a gate in floating point is within this squared reach (a margin far above
        # the rounding); a gate or scale <= 0 lets any distance through (see _Pairs.cost)
        reach2 = reach * reach * (1.0 + 1e-9)
        if not self._plain_gates:
            reach2 = np.where((det.gate > 0) & (sc > 0), reach2, np.inf)
        d, t = np.nonzero((d2 <= reach2[:, None]) & (det.cls[:, None] == self._cls_idx))
        r0, r1 = r0[d, t], r1[d, t]
        Sd = det.R.reshape(len(det.R), 9)[d[:, None], _XZ3]               # R (x, z): 00, 01, 11
        St = self.P.reshape(len(self.P), 36)[t[:, None], _XZ6]            # P (x, z): 00, 01, 11
        S00 = St[:, 0] + Sd[:, 0]                                         # S = P + R (x, z)
        S01 = St[:, 1] + Sd[:, 1]
        S11 = St[:, 2] + Sd[:, 2]
        m2 = _mahalanobis2(r0, r1, S00, S01, S11)
        par = det.par[d]
        gs = par[:, _F["gate_sigma"]]
        if self._plain_gates:
            m = np.sqrt(m2) / gs
        else:
            m = np.where(gs > 0, np.sqrt(m2) / np.where(gs > 0, gs, 1.0), 0.0)
        db, tb = det.box[d], self._abox[t]
        iou = _pair_iou(db, tb)
        boxed = None
        if (par[:, _F["min_iou"]] > 0).any():
            boxed = ((db[:, 2] > db[:, 0]) & (db[:, 3] > db[:, 1]) & (tb[:, 2] > tb[:, 0]) & (tb[:, 3] > tb[:, 1]))
            if not predicted:
                boxed &= self.misses[t] == 0
        return _Pairs(d, t, par, np.sqrt(d2[d, t]) / det.gate[d], m, iou, par[:, _F["iou_weight"]] * (1.0 - iou),
                      self._plain_gates, boxed)

    @staticmethod
    def _assign_pairs(shape: tuple[int, int], r: np.ndarray, k: np.ndarray, cost: np.ndarray):
        """``_assign`` of the cost matrix of ``shape`` that holds ``cost`` at (``r``, ``k``) and inf
        (not allowed) elsewhere, from the pairs: the matrix is filled once, with the cost of a
        forbidden pair, instead of being scanned for allowed pairs several times."""
        fin = np.isfinite(cost)
        r, k, cost = r[fin], k[fin], cost[fin]
        if len(r) == 0:
            return r, k
        # as in _assign: a forbidden pair costs more than any set of allowed ones
        big = (max(float(cost.max()), 0.0) + 1.0) * (min(shape) + 1)
        full = np.full(shape, big)
        full[r, k] = cost
        r, k = linear_sum_assignment(full)
        ok = full[r, k] < big                       # every allowed cost is below big
        return r[ok], k[ok]

    @staticmethod
    def _assign(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Least-cost assignment of the allowed (finite) pairs of ``cost``: (rows, cols)."""
        if cost.size == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        fin = np.isfinite(cost)
        if not fin.any():
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        # a forbidden pair costs more than any set of allowed ones: the assignment keeps as many
        # allowed pairs as there can be, then the least total cost; forbidden ones are dropped
        big = (float(np.max(cost, where=fin, initial=0.0)) + 1.0) * (min(cost.shape) + 1)
        r, k = linear_sum_assignment(np.where(fin, cost, big))
        ok = fin[r, k]
        return r[ok], k[ok]

    def _associate(self, det: _Detections, pairs: _Pairs, tpar: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """(track of each detection or -1 (D,), matched on the image box alone (D,), number of
        matches). All classes
        at once (pairs of different classes are not allowed). First stage: the gates; second
        stage (track recovery): the detections and tracks left over, with both gates widened by
        recover_gate_scale, pairs whose left boxes overlap the track's last box by recover_iou or
        more; third stage: depth outliers."""
        n, nt = len(det.objs), len(self)
        det_track = np.full(n, -1, np.int64)
        box_only = np.zeros(n, bool)
        r, k = self._assign_pairs((n, nt), pairs.d, pairs.t, pairs.cost(False))
        det_track[r] = k
        matches = len(r)
        if matches == min(n, nt):                   # no detection or no track left over
            return det_track, box_only, matches
        fd = (det_track < 0) & (det.par[:, _F["recover_iou"]] > 0)
        if fd.any():
            ft = self._untaken(det_track) & (self.misses <= tpar[:, _F["box_max_misses"]])
            if ft.any():
                free_d, free_t = np.nonzero(fd)[0], np.nonzero(ft)[0]
                sel = fd[pairs.d] & ft[pairs.t]
                c2 = np.where(pairs.iou[sel] >= pairs.par[sel, _F["recover_iou"]], pairs.cost(True)[sel], np.inf)
                d, t = pairs.d[sel], pairs.t[sel]
                r, k = self._assign_pairs((len(free_d), len(free_t)), np.searchsorted(free_d, d),
                                          np.searchsorted(free_t, t), c2)
                det_track[free_d[r]] = free_t[k]
                matches += len(r)
        # Third stage (depth outliers): a detection left over whose left box overlaps a
        # confirmed track's last box by outlier_iou or more, at any 3D distance, is that
        # track seen with a wrong depth: matched, but its 3D position is not used.
        free_d = np.nonzero((det_track < 0) & (det.par[:, _F["outlier_iou"]] > 0))[0]
        if len(free_d):
            free_t = np.nonzero(self._untaken(det_track) & (self.hits >= self._min_hits(tpar))
                                & (self.misses <= tpar[:, _F["box_max_misses"]]))[0]
            if len(free_t):
                io = _box_iou(det.box[free_d], self._abox[free_t])
                ok = (io >= det.par[free_d, _F["outlier_iou"]][:, None]) & (
                    det.cls[free_d][:, None] == self._cls_idx[free_t][None])
                r, k = self._assign(np.where(ok, 1.0 - io, np.inf))
                det_track[free_d[r]] = free_t[k]
                box_only[free_d[r]] = True
                matches += len(r)
        return det_track, box_only, matches

    def _untaken(self, det_track: np.ndarray) -> np.ndarray:
        """Tracks matched to no detection in ``det_track`` (T,) bool."""
        taken = np.zeros(len(self), bool)
        taken[det_track[det_track >= 0]] = True
        return ~taken

    def _duplicates(self, det: _Detections, pairs: _Pairs, det_track: np.ndarray) -> np.ndarray:
        """Duplicates: an unmatched track whose last box overlaps a matched detection's box by
        merge_iou or more, within the widened gates, is the same object as that detection's
        track; the one with more hits keeps the detection (``det_track`` is changed in place)
        and the other is marked (T,) to be deleted."""
        dup = np.zeros(len(self), bool)
        md = (det_track >= 0) & (det.par[:, _F["merge_iou"]] > 0)
        un = self._untaken(det_track)
        if not (md.any() and un.any()):
            return dup
        cand = md[pairs.d] & un[pairs.t] & (pairs.iou >= pairs.par[:, _F["merge_iou"]])
        if not cand.any():
            return dup
        cand[cand] = np.isfinite(pairs.cost(True)[cand])
        a, b, io = pairs.d[cand], pairs.t[cand], pairs.iou[cand]        # (d, t) ascending, as np.nonzero
        used_d, used_u = set(), set()
        for k in np.argsort(-io, kind="stable").tolist():
            d, u = int(a[k]), int(b[k])
            if d in used_d or u in used_u:
                continue
            used_d.add(d)
            used_u.add(u)
            t = det_track[d]
            if self.hits[u] > self.hits[t]:
                det_track[d], dup[t] = u, True
            else:
                dup[u] = True
        return dup

    def _correct(self, det: _Detections, det_track: np.ndarray, box_only: np.ndarray) -> None:
        """Kalman update of the matched tracks (but with a depth outlier's position), the yaw
        vote, dims, height, score, box and counts."""
        d_all = np.nonzero(det_track >= 0)[0]
        t_all = det_track[d_all]
        di, ti = d_all, t_all
        if box_only.any():
            keep = ~box_only[d_all]
            di, ti = d_all[keep], t_all[keep]
        zm = det.z[di]
        x = self.x[ti]
        pred_yaw = x[:, 2]
        # Unwrap the measured yaw to the nearest of yaw + k pi around the prediction.
        diff = zm[:, 2] - pred_yaw
        half = (diff + np.pi / 2) % np.pi - np.pi / 2
        agrees = np.abs(_wrap(diff)) <= np.pi / 2
        zm[:, 2] = pred_yaw + half
        x, self.P[ti] = kf.update(x, self.P[ti], zm, det.R[di])
        par = det.par[di]
        decay = par[:, _F["flip_vote_decay"]]
        a = par[:, _F["dims_alpha"]]
        vote = decay * self.vote[ti] + np.where(agrees, 1.0, -1.0)
        flip = vote < 0                             # the measurements point the other way
        if flip.any():
            x[flip, 2] += np.pi
        self.x[ti] = x
        self.vote[ti] = np.abs(vote)
        b = 1 - a
        self.dims[ti] = b[:, None] * self.dims[ti] + a[:, None] * det.dims[di]
        self.y[ti] = b * self.y[ti] + a * det.loc[di, 1]
        self.score[t_all] = det.score[d_all]
        self.box[t_all] = det.box[d_all]
        if self._abox is not self.box:
            self._abox[t_all] = det.box[d_all]          # a track matched now is where its box is
        if det.votes is not None:
            for d, t in zip(d_all.tolist(), t_all.tolist()):
                if det.votes[d] is not None:
                    cs = self.class_score[t]
                    for c, v in det.votes[d].items():
                        cs[c] = cs.get(c, 0.0) + v
        self.hits[t_all] += 1
        self.misses[t_all] = 0

    def _reidentify(self, fresh: np.ndarray, det: _Detections, track_det: np.ndarray, conf: np.ndarray,
                    tab: np.ndarray, cidx: dict[str, int]) -> tuple[np.ndarray, np.ndarray]:
        """Re-identification (module doc): tracks ``fresh``, confirmed on this frame, take the id
        of a lost track or of a coasting confirmed one of their class whose predicted position is
        within ``reid_sigma`` innovation stds (``S = P_a + P_b``, x-z) and within the recovery
        reach (the metric gate times ``recover_gate_scale``); the Hungarian method pairs them on
        that distance. A coasting track whose id is taken is deleted, a lost one forgotten.
        Returns ``track_det`` and ``conf`` with the deleted tracks' rows removed."""
        coast = np.nonzero(conf & (track_det < 0))[0]
        lost = self.lost
        nl = len(lost)
        if not (nl or len(coast)):
            return track_det, conf
        cand_cls = np.concatenate([np.array([cidx[c] for c in lost.cls], np.int64), self._cls_idx[coast]])
        cx = np.concatenate([lost.x[:, :2], self.x[coast, :2]])
        cP = np.concatenate([lost.P[:, :2, :2], self.P[coast, :2, :2]])
        fx, fP = self.x[fresh, :2], self.P[fresh, :2, :2]
        par = tab[self._cls_idx[fresh]]
        r = fx[:, None, :] - cx[None, :, :]                               # (F, C, 2)
        S = fP[:, None] + cP[None]
        m2 = _mahalanobis2(r[..., 0], r[..., 1], S[..., 0, 0], S[..., 0, 1], S[..., 1, 1])
        reach = det.gate[track_det[fresh]] * np.maximum(par[:, _F["recover_gate_scale"]], 1.0)
        ok = ((self._cls_idx[fresh][:, None] == cand_cls[None]) & (m2 <= par[:, _F["reid_sigma"], None] ** 2)
              & (np.hypot(r[..., 0], r[..., 1]) <= reach[:, None]) & (par[:, _F["reid_max_s"], None] > 0))
        if not ok.any():
            return track_det, conf
        a, b = self._assign(np.where(ok, np.sqrt(m2), np.inf))
        drop_lost = np.zeros(nl, bool)
        drop = np.zeros(len(self), bool)
        for f, c in zip(fresh[a].tolist(), b.tolist()):
            if c < nl:
                old_id, old_hits, old_cs = lost.ids[c], lost.hits[c], lost.class_score[c]
                drop_lost[c] = True
            else:
                j = coast[c - nl]
                old_id, old_hits, old_cs = self.ids[j], self.hits[j], self.class_score[j]
                drop[j] = True
            self.ids[f] = old_id
            self.hits[f] += old_hits
            cs = self.class_score[f]
            for k, v in old_cs.items():
                cs[k] = cs.get(k, 0.0) + v
        if drop_lost.any():
            lost.keep(~drop_lost)
        if drop.any():
            self._keep(~drop)
            track_det, conf = track_det[~drop], conf[~drop]
        return track_det, conf

    def _birth(self, det: _Detections, new: np.ndarray) -> None:
        """Tentative tracks from detections ``new``; contested where a box overlaps a live
        track's last box by contested_iou."""
        par = det.par[new]
        x0, P0 = kf.initial_state(det.z[new], det.R[new], par[:, _F["init_vel_sigma_mps"]],
                                  par[:, _F["init_yaw_rate_sigma"]])
        self.x = np.concatenate([self.x, x0])
        self.P = np.concatenate([self.P, P0])
        self.ids = np.concatenate([self.ids, np.arange(self._next_id, self._next_id + len(new))])
        self._next_id += len(new)
        self.cls += [det.names[k] for k in new]
        self.class_score += [dict(det.votes[k] or {}) if det.votes is not None else {} for k in new]
        self._cls_idx = np.concatenate([self._cls_idx, det.cls[new]])
        self.hits = np.concatenate([self.hits, np.ones(len(new), np.int64)])
        self.misses = np.concatenate([self.misses, np.zeros(len(new), np.int64)])
        self.y = np.concatenate([self.y, det.loc[new, 1]])
        self.dims = np.concatenate([self.dims, det.dims[new]])
        self.score = np.concatenate([self.score, det.score[new]])
        self.vote = np.concatenate([self.vote, np.ones(len(new))])
        ci = par[:, _F["contested_iou"]]
        nl = len(self.box)                                  # the live tracks, before the births
        if nl and np.any(ci > 0):
            io = np.where(det.cls[new][:, None] == self._cls_idx[None, :nl], _box_iou(det.box[new], self._abox),
                          0.0)
            cont = (ci > 0) & (io.max(axis=1) >= ci)
        else:
            cont = np.zeros(len(new), bool)
        self.contested = np.concatenate([self.contested, cont])
        self.box = np.concatenate([self.box, det.box[new]])
        self.box_pts = np.concatenate([self.box_pts, np.full((len(new), 2, 3), np.nan)])
        self.box_ref = np.concatenate([self.box_ref, np.zeros((len(new), 2))])
        self._abox = np.concatenate([self._abox, det.box[new]])

    def _anchor_boxes(self, idx: np.ndarray, Rc: np.ndarray, tc: np.ndarray, P: np.ndarray) -> None:
        """Back-project the last boxes of tracks ``idx`` (matched this frame) at their filtered
        depth: corners in the tracking frame and the track's (x, z) then (``box_pts``,
        ``box_ref``). ``P`` (3, 4): the left camera's projection of camera-frame points (a
        rectified camera: its third row is (0, 0, 1, t))."""
        b = self.box[idx]
        x = self.x[idx]
        n = len(idx)
        # camera depth of each track now: row 2 of R^T (p - t)
        zc = (x[:, 0] - tc[0]) * Rc[0, 2] + (self.y[idx] - tc[1]) * Rc[1, 2] + (x[:, 1] - tc[2]) * Rc[2, 2]
        w = (zc + P[2, 3])[:, None]
        # P p + p4 = (u w, v w, w): p = P3^-1 ((u w, v w, w) - p4), then to the tracking frame
        H = np.empty((n, 2, 3))
        H[:, :, 0] = b[:, 0::2] * w                               # corners (x1, y1) and (x2, y2)
        H[:, :, 1] = b[:, 1::2] * w
        H[:, :, 2] = w
        H -= P[:, 3]
        key = P.tobytes()
        if self._p_inv is None or self._p_inv[0] != key:
            self._p_inv = (key, np.linalg.inv(P[:, :3]))
        pts = (H.reshape(2 * n, 3) @ (Rc @ self._p_inv[1]).T + tc).reshape(n, 2, 3)
        bad = (zc <= 0.5) | (b[:, 2] <= b[:, 0])
        if bad.any():
            pts[bad] = np.nan
        self.box_pts[idx] = pts
        self.box_ref[idx] = x[:, :2]

    def _predicted_boxes(self, Rc: np.ndarray, tc: np.ndarray, P: np.ndarray, tpar: np.ndarray | None = None
                         ) -> np.ndarray:
        """(T, 4) left-image boxes of the tracks where the filter predicts them now: each last box's
        back-projected corners moved with the track's predicted ground-plane displacement since
        that box, seen from this frame's camera (ego motion and the object's own motion both
        move a box between frames, most of all near the camera and over a gap of missed frames),
        for tracks missed ``predict_box_misses`` frames or more (``tpar``: their parameter rows;
        None: every track).
        The others keep their last box: one or two frames old it is closer to the object than a
        prediction whose scale carries the stereo depth noise (Car HOTA the same, pedestrian ID
        switches -20 % on the two tuning seeds against predicting every box). So do tracks
        without an anchor or predicted behind the camera."""
        n = len(self.box)
        if not n:
            return self.box.copy()
        shift = self.x[:, :2] - self.box_ref                      # ground-plane (x, z) since the box
        # P (R^T (p + s - t)) in one product: M = P3 R^T; M s adds M's x and z columns
        M = P[:, :3] @ Rc.T
        h = (self.box_pts.reshape(2 * n, 3) @ M.T).reshape(n, 2, 3)
        h += (np.outer(shift[:, 0], M[:, 0]) + np.outer(shift[:, 1], M[:, 2]) + (P[:, 3] - M @ tc))[:, None, :]
        uv = h[:, :, :2] / h[:, :, 2:3]
        ok = (h[:, :, 2] > 0.5 + P[2, 3]).all(axis=1)            # NaN anchors compare False
        if tpar is not None:
            ok &= self.misses >= tpar[:, _F["predict_box_misses"]]
        if ok.all():
            return np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)
        out = self.box.copy()
        if ok.any():
            uv = uv[ok]
            out[ok] = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)
        return out

    def _same_objects(self, objs: list) -> tuple[list, list[dict[str, float] | None] | None]:
        """Class groups (module doc): ``objs`` less the lower-scored of any two detections of one
        group whose left boxes overlap by ``same_object_iou`` or more, and per kept detection of a
        group its class scores (the highest of each class merged into it; None for the others);
        (objs, None) when no detection belongs to a group of two or more classes."""
        cfg = self.config
        gmap = {c: g[0] for g in cfg.class_groups if len(g) > 1 for c in g}
        gi = [k for k, o in enumerate(objs) if o.cls in gmap]
        if not gi:
            return objs, None
        votes: list[dict[str, float] | None] = [None] * len(objs)
        for k in gi:
            votes[k] = {objs[k].cls: float(objs[k].score)}
        if cfg.same_object_iou <= 0 or len(gi) < 2:
            return objs, votes
        box = np.array([getattr(objs[k], "box_left", _NO_BOX) for k in gi], np.float64).reshape(len(gi), 4)
        grp = np.array([gmap[objs[k].cls] for k in gi])
        close = (_box_iou(box, box) >= cfg.same_object_iou) & (grp[:, None] == grp[None, :])
        np.fill_diagonal(close, False)
        if not close.any():
            return objs, votes
        keep = np.ones(len(objs), bool)
        for a in sorted(np.nonzero(close.any(axis=1))[0].tolist(), key=lambda j: -float(objs[gi[j]].score)):
            if not keep[gi[a]]:
                continue                                   # merged into a higher-scored one already
            for b in np.nonzero(close[a])[0].tolist():
                if keep[gi[b]]:
                    keep[gi[b]] = False
                    o, v = objs[gi[b]], votes[gi[a]]
                    v[o.cls] = max(v.get(o.cls, 0.0), float(o.score))
        idx = np.nonzero(keep)[0].tolist()
        return [objs[k] for k in idx], [votes[k] for k in idx]

    def _published_class(self, k: int) -> str:
        """Track ``k``'s class: the one of the largest summed score (its association class on a tie
        or without scores)."""
        cs = self.class_score[k]
        if len(cs) < 2:
            return next(iter(cs)) if cs else self.cls[k]
        return max(cs, key=lambda c: (cs[c], c == self.cls[k]))

    # ----------------------------------------------------------------- the step
    def update(self, objects, stamp: float, pose: np.ndarray | None = None, camera: np.ndarray | None = None
               ) -> list[Track]:
        """Track one frame of detections at ``stamp`` seconds (``pose``: camera-to-world 4x4 or
        None); returns the confirmed tracks matched in this frame. ``camera``: the left camera's
        3x4 projection matrix P (pixels of the detections' ``box_left``; KITTI's P2), if known:
        then the box-overlap terms compare a detection with the track's box carried to where the
        filter predicts it (``_predicted_boxes``), not with its last box as it was seen."""
        stamp = float(stamp)
        posed = pose is not None
        if self.last_stamp is not None and (stamp < self.last_stamp or posed != self._posed):
            self.reset()
        dt = 0.0 if self.last_stamp is None else stamp - self.last_stamp
        self.last_stamp, self._posed = stamp, posed
        T = self._frame(pose)
        Rc, tc = T[:3, :3], T[:3, 3]
        cfg = self.config
        floor = {c: max(cfg.min_score, p.detection_min_score) for c, p in cfg.classes.items()}
        base = max(cfg.min_score, cfg.default.detection_min_score)
        objs = [o for o in objects if _floor_score(o) >= floor.get(o.cls, base)]
        objs, votes = self._same_objects(objs)
        names = [o.cls for o in objs]
        if votes is not None:
            names = [self.config.group_of(c) for c in names]
        classes = sorted(set(self.cls) | set(names) | set(self.lost.cls))
        ptab = self._ptab
        cidx, tab = self._param_table(classes)
        if self._ptab is not ptab:                  # the rows moved: the tracks' rows too
            self._cls_idx = np.array([cidx[c] for c in self.cls], np.int64)
        tpar = tab[self._cls_idx]                                     # (T, F) rows of the tracks

        # Predict every track to this stamp.
        if len(self) and dt > 0:
            self.x, self.P = kf.predict(self.x, self.P, dt, tpar[:, _F["q_pos"]], tpar[:, _F["q_yaw"]])
        if len(self.lost):
            lost = self.lost
            lpar = tab[[cidx[c] for c in lost.cls]]
            if dt > 0:
                lost.x, lost.P = kf.predict(lost.x, lost.P, dt, lpar[:, _F["q_pos"]], lpar[:, _F["q_yaw"]])
            lost.keep(stamp - lost.stamp <= lpar[:, _F["reid_max_s"]])
        Pcam = None
        if camera is not None:
            Pcam = np.asarray(camera, np.float64).reshape(3, 4)
            if not (np.isfinite(Pcam).all() and Pcam[0, 0] > 0 and Pcam[1, 1] > 0):
                raise ValueError("camera must be a finite 3x4 projection matrix with fx, fy > 0")
        self._abox = self._predicted_boxes(Rc, tc, Pcam, tpar) if Pcam is not None else self.box
        det = self._detections(objs, names, cidx, tab, Rc, tc)
        det.votes = votes
        n, nt = len(det.objs), len(self)
        det_track = np.full(n, -1, np.int64)
        dup = np.zeros(nt, bool)
        n_matched = 0                               # tracks matched to a detection
        if n and nt:
            pairs = self._pairs(det, Pcam is not None)
            det_track, box_only, n_matched = self._associate(det, pairs, tpar)
            if n_matched < nt:                      # else no track is left to be a duplicate
                dup = self._duplicates(det, pairs, det_track)
            if n_matched:
                self._correct(det, det_track, box_only)
        matched = det_track >= 0
        track_det = np.full(nt, -1, np.int64)
        track_det[det_track[matched]] = np.nonzero(matched)[0]
        conf = self.hits >= self._min_hits(tpar)

        # Misses: a tentative track survives tentative_max_misses consecutive misses, a
        # confirmed one max_misses (nothing to do where every track was matched).
        if n_matched < nt:
            unmatched = track_det < 0
            self.misses[unmatched] += 1
            maxm = np.where(conf, tpar[:, _F["max_misses"]], tpar[:, _F["tentative_max_misses"]])
            dead = unmatched & ((self.misses > maxm) | dup)
            if dead.any():
                # confirmed tracks that ran out of misses are remembered (a duplicate's object
                # lives on in the track it merged into)
                gone = np.nonzero(dead & conf & ~dup & (tpar[:, _F["reid_max_s"]] > 0))[0]
                if len(gone):
                    self.lost.add(self.ids[gone], [self.cls[k] for k in gone], self.x[gone], self.P[gone],
                                  self.hits[gone], [self.class_score[k] for k in gone], stamp)
                keep = ~dead
                track_det = track_det[keep]
                self._keep(keep)

        new = np.nonzero(~matched)[0] if n_matched < n else ()
        if len(new):
            self._birth(det, new)
            track_det = np.concatenate([track_det, new])
        mh = self._min_hits(tab[self._cls_idx])
        conf = self.hits >= mh
        fresh = np.nonzero(conf & (track_det >= 0) & (self.hits == mh))[0]    # confirmed on this frame
        if len(fresh):
            track_det, conf = self._reidentify(fresh, det, track_det, conf, tab, cidx)
        if Pcam is not None:
            self._anchor_boxes(np.nonzero(track_det >= 0)[0], Rc, tc, Pcam)
        idx = np.nonzero(conf & (track_det >= 0))[0]
        return self._tracks(idx, Rc, tc, conf, [det.objs[j] for j in track_det[idx].tolist()], matched=True)

    # ----------------------------------------------------------------- outputs
    def _tracks(self, idx: np.ndarray, Rc: np.ndarray, tc: np.ndarray, conf: np.ndarray, dets=None,
                matched: bool = False) -> list[Track]:
        """Tracks ``idx`` in the camera frame of (Rc, tc) (camera-to-tracking rotation, translation);
        ``matched``: every one is confirmed and matched in this frame (``dets``), so has no miss."""
        x = self.x[idx]
        p_trk = np.empty((len(idx), 3))
        p_trk[:, 0], p_trk[:, 1], p_trk[:, 2] = x[:, 0], self.y[idx], x[:, 1]
        loc = (p_trk - tc) @ Rc                                   # R^T (p - t)
        v_trk = np.zeros((len(idx), 3))
        v_trk[:, 0], v_trk[:, 2] = x[:, 3], x[:, 4]
        if self._ptab is not None and len(idx):
            # a velocity within still_sigma stds of zero (its covariance P_v) is published as 0
            ks = self._ptab[3][self._cls_idx[idx], _F["still_sigma"]]
            if (ks > 0).any():
                Pv = self.P.reshape(len(self.P), 36)[idx[:, None], _V6]           # P_v: 00, 01, 11
                vx, vz = x[:, 3], x[:, 4]
                mv = _mahalanobis2(vx, vz, Pv[:, 0], Pv[:, 1], Pv[:, 2])
                v_trk[mv < ks * ks] = 0.0
        vel = v_trk @ Rc
        ry = _wrap(_yaw_to_frame(Rc.T, x[:, 2]))
        dets = dets if dets is not None else [None] * len(idx)
        names = [self._published_class(k) for k in idx.tolist()]
        # one Track per row: map() over the columns is the cheapest way to call it 50 times
        n = len(idx)
        misses, conf = ([0] * n, [True] * n) if matched else (self.misses[idx].tolist(), conf[idx].tolist())
        return list(map(Track, self.ids[idx].tolist(), names, self.score[idx].tolist(), loc, ry.tolist(),
                        self.dims[idx], vel, x[:, 5].tolist(), self.hits[idx].tolist(), misses, conf, dets))

    def tracks(self, pose: np.ndarray | None = None, confirmed_only: bool = True) -> list[Track]:
        """Every live track (coasting ones too) in the camera frame of ``pose`` (the last
        frame's pose when tracking with odometry; None: the camera frame)."""
        T = np.eye(4) if pose is None or self._T0_inv is None else self._T0_inv @ np.asarray(pose, np.float64)
        conf = self._confirmed_mask()
        m = conf if confirmed_only else np.ones(len(self), bool)
        return self._tracks(np.nonzero(m)[0], T[:3, :3], T[:3, 3], conf)
