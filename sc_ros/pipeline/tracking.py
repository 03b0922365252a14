"""The tracking stage after the detector, shared by the node and ``bag process`` (no ROS import).

``TrackingStage.step(objects, stamp_ns)`` runs ``sc_ros.track.Tracker`` on one frame's
detections with the rig's pose at that stamp (from ``add_pose``, i.e. odometry; none: the
camera frame) and returns, per detection, its track id (confirmed tracks only, else "") and
velocity, plus every confirmed track for ``~/tracks``. Poses: the latest at or before the image
stamp, at most ``max_pose_age_s`` old; a pose stamp earlier than the previous one (a replay
restarted) clears the pose history, and an image stamp earlier than the previous frame's resets
the tracks (``Tracker``).

The tracker's thresholds are node parameters ``track_<class>_<name>``, ``track_class_groups`` and
``track_same_object_iou`` (``tracking_params``), live through ``set_config``.
"""

from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass, replace

import numpy as np

from sc_ros.track import (
    DEFAULT_CLASS_PARAMS,
    TRACKED_CLASSES,
    Track,
    Tracker,
    TrackerConfig,
    format_class_groups,
    parse_class_groups,
)


@dataclass(frozen=True)
class TrackParamSpec:
    field: str
    range: tuple[float, float]
    description: str


TRACK_PARAM_SPECS = (
    TrackParamSpec("min_hits", (1, 50), "matched frames before a {cls} track is confirmed and published (birth)"),
    TrackParamSpec("max_misses", (0, 100), "missed frames a confirmed {cls} track survives (death at the next)"),
    TrackParamSpec("gate_m", (0.1, 20.0), "{cls} association gate at depth 0 (m, ground-plane centre distance)"),
    TrackParamSpec("gate_per_m", (0.0, 0.5), "growth of the {cls} gate per metre of depth (m/m)"),
    TrackParamSpec("gate_sigma", (0.0, 50.0), "{cls} Mahalanobis gate in innovation standard deviations (0 = off)"),
    TrackParamSpec("q_pos", (0.001, 100.0), "{cls} white-acceleration noise density of x and z (m^2/s^3)"),
    TrackParamSpec("q_yaw", (0.001, 100.0), "{cls} white-acceleration noise density of yaw (rad^2/s^3)"),
    TrackParamSpec("tentative_max_misses", (0, 10), "missed frames a tentative {cls} track survives (0: dies at its "
                   "first miss)"),
    TrackParamSpec("recover_iou", (0.0, 1.0), "{cls} track recovery (2nd association stage): min 2D IoU of a "
                   "detection with a track's last box (0 = off)"),
    TrackParamSpec("recover_gate_scale", (1.0, 20.0), "factor on both {cls} gates in the recovery stage and the "
                   "duplicate test"),
    TrackParamSpec("outlier_iou", (0.0, 1.0), "{cls} depth outliers (3rd stage): min 2D IoU with a confirmed track's "
                   "last box to match at any 3D distance, depth not used (0 = off)"),
    TrackParamSpec("merge_iou", (0.0, 1.0), "min 2D IoU of an unmatched {cls} track's last box with a matched "
                   "detection for it to be a duplicate (deleted; 0 = off)"),
    TrackParamSpec("still_sigma", (0.0, 10.0), "a {cls} velocity within this many standard deviations of zero is "
                   "published as zero (0 = off)"),
    TrackParamSpec("contested_iou", (0.0, 1.0), "a new {cls} track whose box overlaps a live track's last box by this "
                   "2D IoU or more is contested (0 = off)"),
    TrackParamSpec("contested_min_hits", (1, 50), "matched frames before a contested {cls} track is confirmed"),
    TrackParamSpec("box_max_misses", (0, 100), "{cls} tracks missed for more frames take no box-overlap match "
                   "(recovery and depth-outlier stages)"),
    TrackParamSpec("detection_min_score", (0.0, 1.0), "{cls} detections scored lower are not tracked (published "
                   "without an id)"),
    TrackParamSpec("min_iou", (0.0, 1.0), "{cls} association (1st stage): pairs whose left boxes overlap by less "
                   "2D IoU are not allowed (0 = off)"),
    TrackParamSpec("predict_box_misses", (0, 100), "with the camera matrix, box overlaps use a {cls} track's box "
                   "carried to its predicted position once it has missed this many frames (0 = always)"),
    TrackParamSpec("reid_max_s", (0.0, 60.0), "a deleted confirmed {cls} track is remembered this long for "
                   "re-identification, its id taken by a new track confirmed near its prediction (s; 0 = off)"),
    TrackParamSpec("reid_sigma", (0.1, 50.0), "{cls} re-identification gate in innovation standard deviations of "
                   "the two predicted positions"),
)


def track_param_name(cls: str, field: str) -> str:
    return f"track_{cls.lower()}_{field}"


def tracking_params(param_type):
    """Node parameter rows (``param_type`` = ``pipeline.params.Param``) of the tracker."""
    rows = [param_type("tracking", True, "Track detections: Detection3D.id = id of confirmed tracks, ~/tracks state."),
            param_type("odom_topic", "", "nav_msgs/Odometry of the rig (child frame: a body frame at the left camera);"
                       " empty: track in the camera frame.", read_only=True),
            param_type("odom_child_axes", "body", "Axes of the odometry child frame: body (x fwd, z up) or optical.",
                       read_only=True, choices=("body", "optical")),
            param_type("track_class_groups", format_class_groups(TrackerConfig().class_groups),
                       "Classes tracked as one kind of object (one track, the likelier class published): groups "
                       "separated by ',', classes by '+'; empty: every class on its own."),
            param_type("track_same_object_iou", TrackerConfig().same_object_iou,
                       "Detections of one class group whose left boxes overlap by this 2D IoU are one object "
                       "(the highest-scored kept for tracking; 0 = off).", range=(0.0, 1.0))]
    for cls in TRACKED_CLASSES:
        for spec in TRACK_PARAM_SPECS:
            default = getattr(DEFAULT_CLASS_PARAMS[cls], spec.field)
            lo, hi = spec.range
            rows.append(param_type(track_param_name(cls, spec.field), default,
                                   spec.description.format(cls=cls)[0].upper() + spec.description.format(cls=cls)[1:]
                                   + ".", range=(type(default)(lo), type(default)(hi))))
    return tuple(rows)


def tracker_config_from_params(p: dict) -> TrackerConfig:
    """A TrackerConfig with the ``track_<class>_<name>``, ``track_class_groups`` and
    ``track_same_object_iou`` values of ``p`` (missing ones: defaults)."""
    cfg = TrackerConfig()
    if "track_class_groups" in p:
        cfg.class_groups = parse_class_groups(p["track_class_groups"])
    if "track_same_object_iou" in p:
        cfg.same_object_iou = float(p["track_same_object_iou"])
    for cls in TRACKED_CLASSES:
        for spec in TRACK_PARAM_SPECS:
            name = track_param_name(cls, spec.field)
            if name in p:
                cfg.set(cls, spec.field, p[name])
    return cfg


class TrackingStage:
    """Thread-safe: ``add_pose`` may run on another thread than ``step``."""

    def __init__(self, config: TrackerConfig | None = None, max_pose_age_s: float = 0.2, history: int = 400):
        self.tracker = Tracker(config)
        self.max_pose_age_ns = int(max_pose_age_s * 1e9)
        self.history = history
        self._stamps: list[int] = []
        self._poses: list[np.ndarray] = []
        self._lock = threading.Lock()

    def set_config(self, config: TrackerConfig) -> None:
        """New thresholds, from the next frame on (tracks are kept)."""
        with self._lock:
            self.tracker.config = config

    def reset(self) -> None:
        """Drop every track and pose (deactivation)."""
        with self._lock:
            self.tracker.reset()
            self._stamps, self._poses = [], []

    def add_pose(self, stamp_ns: int, pose: np.ndarray) -> None:
        with self._lock:
            if self._stamps and stamp_ns < self._stamps[-1]:
                self._stamps, self._poses = [], []
            self._stamps.append(int(stamp_ns))
            self._poses.append(np.asarray(pose, np.float64))
            if len(self._stamps) > self.history:
                del self._stamps[0], self._poses[0]

    def pose_at(self, stamp_ns: int) -> np.ndarray | None:
        with self._lock:
            k = bisect.bisect_right(self._stamps, int(stamp_ns)) - 1
            if k < 0 or stamp_ns - self._stamps[k] > self.max_pose_age_ns:
                return None
            return self._poses[k]

    def step(self, objects: list, stamp_ns: int, use_odometry: bool = True, all_tracks: bool = True,
             camera: np.ndarray | None = None):
        """(ids, per-object (id, velocity) or None, confirmed tracks, published objects) for one
        frame; the confirmed tracks (coasting ones included: the ``~/tracks`` state) are None unless
        ``all_tracks``. ``camera``: the left camera's 3x4 P of the frame (``Tracker.update``: box
        overlaps against each track's predicted box), or None. The published objects are
        ``objects`` with each confirmed-tracked one carrying its track's class: with class groups
        a person's class is the track's (the class of the largest summed score over its frames),
        not the one the detector happened to give it in this frame, so ``detections_3d`` and the
        track state agree."""
        pose = self.pose_at(stamp_ns) if use_odometry else None
        with self._lock:
            out = self.tracker.update(objects, stamp_ns * 1e-9, pose, camera)
            tracks: list[Track] | None = self.tracker.tracks(pose) if all_tracks else None
        by_obj = {id(t.detection): t for t in out}
        marks = [(str(by_obj[id(o)].track_id), by_obj[id(o)].velocity) if id(o) in by_obj else None for o in objects]
        published = [replace(o, cls=by_obj[id(o)].cls) if id(o) in by_obj and by_obj[id(o)].cls != o.cls else o
                     for o in objects]
        return [m[0] if m else "" for m in marks], marks, tracks, published
