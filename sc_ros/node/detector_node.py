"""The Stereo CenterNet ROS 2 node (rclpy), plain and managed (lifecycle).

Inputs (relative, remappable): ``left/image_rect``, ``left/camera_info``,
``right/image_rect``, ``right/camera_info``. Outputs: ``detections_3d``
(vision_msgs/Detection3DArray), ``~/markers`` (MarkerArray), ``~/detections_2d``
(Detection2DArray, left boxes), ``label_info`` (LabelInfo, transient local),
``~/tracks`` (MarkerArray, the tracker's state), ``~/debug_image``, ``/diagnostics`` and ``~/timing``
(diagnostic_msgs/DiagnosticArray per processed frame, header = the frame's: its own
pipeline and stage times, for per-frame latency accounting). ``~/detections_2d``,
``~/markers``, ``~/tracks`` and ``~/debug_image`` are built only while they have a subscriber.

Threading: subscription callbacks only feed the synchroniser; the newest synchronised set
goes to a frame pipeline (:mod:`sc_ros.pipeline.staged`). By default one worker runs
conversion, network and geometry in turn; with ``pipelined`` they run on three threads, so
frame n+1 is prepared and frame n-1 finished while the network runs on frame n (the network
takes the newest prepared set). Off by default: on 2 cores the engine uses both and the
overlap gains nothing (README, bench_pipelined). A set that arrives while the first stage is busy replaces the
waiting one (the replaced set is counted as dropped), so latency stays bounded when input
outpaces the model; frames leave in order. Bad input never kills the node: each problem is
logged (throttled per kind), counted by kind in diagnostics, and the frame is skipped.

Input robustness (subscription side): ``image_transport`` raw | compressed (CompressedImage
on ``<image topic>/compressed``, image_transport's naming); ``input_reliability`` auto
subscribes best effort and switches a topic to reliable once every publisher on it is
reliable (a best-effort reader of a reliable writer gets no retransmission, and Fast DDS's
default transport loses fragments of large images); a jump back in time (message stamps
or ``/clock``) resets the synchroniser; input loss the node can see (DDS lost-sample
events, images missing while CameraInfo arrives) and publishers of the wrong type are
reported in diagnostics with a hint.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import sys
import time
import traceback
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from vision_msgs.msg import Detection2DArray, Detection3DArray, LabelInfo
from visualization_msgs.msg import MarkerArray

from msg_adapters import AdapterError
from msg_adapters.camera_info import StereoCameraCache
from msg_adapters.detections import (
    label_info,
    to_detection2d_array,
    to_detection3d_array,
    to_marker_array,
    to_track_markers,
)
from msg_adapters.image import array_to_image, compressed_to_rgb, image_to_rgb
from msg_adapters.odometry import camera_pose_from_odometry
from sc_ros.pipeline.output_filter import effective_max_depth, keep, published_classes
from sc_ros.pipeline.params import BY_NAME, DETECTOR_OPTIONS, PARAMS, validate
from sc_ros.pipeline.staged import StagedRunner
from sc_ros.pipeline.sync import StereoSynchronizer, SyncedSet
from sc_ros.pipeline.tracking import TrackingStage, tracker_config_from_params
from sc_ros.track.tracker import preload_in_background

INPUTS = (("left_image", "left/image_rect"), ("right_image", "right/image_rect"),
          ("left_info", "left/camera_info"), ("right_info", "right/camera_info"))
LOG_THROTTLE_S = 5.0  # per kind of problem
LOSS_HINT = ("large images over Fast DDS's built-in transports lose fragments under best-effort QoS: publish "
             "reliable (input_reliability auto follows) or give the publisher config/fastdds_shm.xml too "
             "(FASTRTPS_DEFAULT_PROFILES_FILE; README, 'DDS on one machine')")


@dataclasses.dataclass
class _Frame:
    """One synchronised set between the node's pipeline stages."""

    header: Any
    left: Any
    camera: Any
    det: Any
    t0: float                      # perf_counter when stage 1 took the set
    work: Any                      # the detector's FrameWork (its stage times in work.timing)
    busy_s: float = 0.0            # time in the node's stages
    t_set: float = 0.0             # perf_counter when the set was completed (before the worker took it)
    t_out: float = 0.0             # perf_counter when detections_3d was published


def _stamp_ns(header: Any) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


class _Rate:
    """Events per second over a sliding window."""

    def __init__(self, window_s: float = 5.0):
        self.window = window_s
        self.t: collections.deque[float] = collections.deque()

    def tick(self, now: float) -> None:
        self.t.append(now)

    def rate(self, now: float) -> float:
        while self.t and now - self.t[0] > self.window:
            self.t.popleft()
        return len(self.t) / self.window


def _to_rgb(msg: Any):
    """Image or CompressedImage -> H x W x 3 uint8 RGB."""
    return compressed_to_rgb(msg) if isinstance(msg, CompressedImage) else image_to_rgb(msg)


def _type_name(cls: type) -> str:
    """'sensor_msgs/msg/Image' for a message class (the graph's spelling)."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def _descriptor(p) -> ParameterDescriptor:
    d = ParameterDescriptor(description=p.description, read_only=p.read_only)
    if p.choices:
        d.additional_constraints = "one of: " + ", ".join(p.choices)
    if p.range is not None:
        if isinstance(p.default, int) and not isinstance(p.default, bool):
            d.integer_range = [IntegerRange(from_value=int(p.range[0]), to_value=int(p.range[1]), step=0)]
        elif isinstance(p.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(p.range[0]),
                                                         to_value=float(p.range[1]), step=0.0)]
    return d


class StereoCenterNetCore:
    """Everything the node does, shared by the plain and the lifecycle node."""

    def __init__(self, node: Node, detector_factory=None):
        self.node = node
        self.log = node.get_logger()
        self._detector_factory = detector_factory
        self.detector = None
        for p in PARAMS:
            node.declare_parameter(p.name, p.default, _descriptor(p))
        node.add_on_set_parameters_callback(self._on_set_parameters)
        self.p = {p.name: node.get_parameter(p.name).value for p in PARAMS}
        bad = [r for r in (validate(k, v) for k, v in self.p.items()) if r]
        if bad:
            raise ValueError("; ".join(bad))
        self.runner: StagedRunner | None = None
        self._running = False
        self.subs: list = []
        self.pubs: dict[str, Any] = {}
        self._diag_timer = None
        self._qos_timer = None
        self._jump_cb = None
        self._started = time.monotonic()
        self._log_t: dict[str, float] = {}
        self._log_skipped: collections.Counter[str] = collections.Counter()
        self.classes: list[str] = []
        self.max_depth = float("inf")
        self._reset_stats()
        self.tracking = TrackingStage(tracker_config_from_params(self.p))

    # ---- statistics -------------------------------------------------------------------
    def _reset_stats(self) -> None:
        self.in_rate, self.out_rate = _Rate(), _Rate()
        self.proc_ms: collections.deque[float] = collections.deque(maxlen=200)
        self.pipe_ms: collections.deque[float] = collections.deque(maxlen=200)
        self.bad: collections.Counter[str] = collections.Counter()
        self._dropped_before = 0            # drops of runners of earlier activations
        self.frames_out = 0
        self.last_error = ""
        self.input_plan = None              # the camera normalisation of the last frame (InputPlan)
        self._budget_logged: set = set()    # camera sizes whose pixel-budget reduction was logged
        self.last_image_time = {"left": 0.0, "right": 0.0}
        self.last_info_time = {"left": 0.0, "right": 0.0}
        self._cameras = StereoCameraCache()
        self.lost: collections.Counter[str] = collections.Counter()  # DDS lost-sample events, messages
        self.images_missing = {"left": 0, "right": 0}
        self._info_stamps = {"left": collections.deque(maxlen=64), "right": collections.deque(maxlen=64)}
        self._image_stamps = {"left": collections.deque(maxlen=64), "right": collections.deque(maxlen=64)}
        self._paired_once = {"left": False, "right": False}
        self._topic_problems: set[tuple[str, str]] = set()
        self._jumps_logged = 0

    def _log_throttled(self, kind: str, text: str) -> None:
        """A warning at most every LOG_THROTTLE_S per kind, saying how many were held back
        (rclpy's throttle is per call site, so different problems would hide each other)."""
        now = time.monotonic()
        if now - self._log_t.get(kind, -1e9) < LOG_THROTTLE_S:
            self._log_skipped[kind] += 1
            return
        held = self._log_skipped.pop(kind, 0)
        self._log_t[kind] = now
        self.log.warning(text + (f" ({held} more since the last {kind} message)" if held else ""))

    def _bad_input(self, kind: str, message: str, verb: str = "skipping frame") -> None:
        self.bad[kind] += 1
        self.last_error = f"{kind}: {message}"
        self._log_throttled(kind, f"{verb}: {kind}: {message}")

    # ---- parameters -------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        for prm in params:
            reason = validate(prm.name, prm.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        for prm in params:
            if prm.name in BY_NAME:
                self.p[prm.name] = prm.value
        if self.detector is not None and any(prm.name in ("class_names", "max_depth") for prm in params):
            self._resolve_outputs()
        opts = {k: self.p[k] for k in DETECTOR_OPTIONS}
        self.tracking.set_config(tracker_config_from_params(self.p))
        det = self.detector
        if det is not None:
            det.set_options(**opts)  # takes effect on the next frame
        return SetParametersResult(successful=True)

    # ---- model ------------------------------------------------------------------------
    def load_model(self) -> None:
        """Load the detector (raises with a clear message on a bad path or device)."""
        if self._detector_factory is None:
            from sc_ros.pipeline.detector import StereoDetector, default_model_path

            path = self.p["model_path"] or str(default_model_path())
            size = (self.p["input_width"], self.p["input_height"])
            self.detector = StereoDetector(path, device=self.p["device"], backend=self.p["backend"],
                                           precision=self.p["precision"],
                                           log=self.log.info, input_size=size if all(size) else None,
                                           **{k: self.p[k] for k in DETECTOR_OPTIONS})
        else:
            self.detector = self._detector_factory(self.p)
        self.log.info(f"model loaded: classes {', '.join(self.detector.class_names)}; "
                      f"inference {getattr(getattr(self.detector, 'predictor', None), 'name', '?')}")
        self._resolve_outputs()

    def _resolve_outputs(self) -> None:
        """Published classes (class_names limited to the model's) and the depth limit."""
        det = self.detector
        self.classes, unknown = published_classes(self.p["class_names"], det.class_names)
        if unknown and list(self.p["class_names"]) != list(BY_NAME["class_names"].default):
            self.log.warning(f"class_names: {', '.join(unknown)} not among the model's classes "
                             f"({', '.join(det.class_names)}); ignored")
        if not self.classes:
            self.log.warning(f"class_names {list(self.p['class_names'])} names none of the model's classes "
                             f"({', '.join(det.class_names)}): nothing will be published")
        self.max_depth, source = effective_max_depth(self.p["max_depth"], getattr(det, "meta", {}) or {})
        self.log.info(f"publishing {', '.join(self.classes) or 'no classes'} up to "
                      f"{self.max_depth:.1f} m ({source})")

    def free_model(self) -> None:
        if self.detector is not None:
            self.detector = None
            self.log.info("model freed")

    # ---- start / stop -----------------------------------------------------------------
    def start(self) -> None:
        n = self.node
        self._reset_stats()
        self._started = time.monotonic()
        self.sync = StereoSynchronizer(self.p["queue_size"], self.p["approximate_sync"],
                                       self.p["approximate_sync_tolerance_seconds"])
        compressed = self.p["image_transport"] == "compressed"
        self.topics: dict[str, tuple[str, type]] = {}
        for slot, name in INPUTS:
            topic = n.resolve_topic_name(name)
            if slot.endswith("image") and compressed:
                topic, cls = topic + "/compressed", CompressedImage  # image_transport's naming
            else:
                cls = Image if slot.endswith("image") else CameraInfo
            self.topics[slot] = (topic, cls)
        rel = self.p["input_reliability"]
        start_reliable = rel == "reliable" or (rel == "auto" and self.p["use_system_default_qos"])
        self.sub_by_slot: dict[str, Any] = {}
        self.reliable: dict[str, bool] = {}
        for slot in self.topics:
            self._subscribe(slot, start_reliable)
        if rel == "auto":
            self._qos_timer = n.create_timer(0.25, self._match_publishers_qos)
        self._jump_cb = n.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=False),
            post_callback=self._on_clock_jump)
        self.odom_sub = None
        if self.p["odom_topic"]:
            from nav_msgs.msg import Odometry

            self.odom_sub = n.create_subscription(Odometry, self.p["odom_topic"], self._on_odometry, 50)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = {
            "det3d": n.create_publisher(Detection3DArray, "detections_3d", 10),
            "det2d": n.create_publisher(Detection2DArray, "~/detections_2d", 10),
            "markers": n.create_publisher(MarkerArray, "~/markers", 10),
            "tracks": n.create_publisher(MarkerArray, "~/tracks", 10),
            "debug": n.create_publisher(Image, "~/debug_image", 2),
            "label_info": n.create_publisher(LabelInfo, "label_info", latched),
            "diag": n.create_publisher(DiagnosticArray, "/diagnostics", 10),
            "timing": n.create_publisher(DiagnosticArray, "~/timing", 50),
        }
        hdr = Image().header
        hdr.stamp = n.get_clock().now().to_msg()
        self.pubs["label_info"].publish(label_info(list(self.detector.class_names), self.p["score_threshold"], hdr))
        self._diag_timer = n.create_timer(self.p["diagnostics_period"], self._publish_diagnostics)
        self._running = True
        if self.p["pipelined"]:
            stages = (self._stage_prepare, self._stage_infer, self._stage_finish)
            names: tuple[str, ...] = ("prepare", "network", "finish")
        else:
            stages, names = (self._stage_all,), ("worker",)
        # newest wins at the network's input too: a set prepared while the network was busy is
        # replaced by a newer one instead of going stale (latency stays one network period)
        self.runner = StagedRunner(stages, names, on_error=self._stage_error, thread_prefix="stereo_centernet",
                                   newest_wins=(1,) if len(stages) == 3 else ())
        self.runner.start()
        if self.p["tracking"]:
            preload_in_background()  # scipy.optimize, while the first sets arrive (time to first detection)

    def _subscribe(self, slot: str, reliable: bool) -> None:
        """(Re)create the subscription of one input slot with the given reliability."""
        n = self.node
        old = self.sub_by_slot.pop(slot, None)
        if old is not None:
            n.destroy_subscription(old)
            self.subs.remove(old)
        topic, cls = self.topics[slot]
        if reliable:
            qos = QoSProfile(depth=max(self.p["queue_size"], 10), reliability=ReliabilityPolicy.RELIABLE)
        elif self.p["use_system_default_qos"]:
            qos = QoSProfile(depth=self.p["queue_size"])
        else:
            qos = qos_profile_sensor_data
        side = slot.split("_")[0]
        cb = (lambda m: self._on_image(side, m)) if slot.endswith("image") else (lambda m: self._on_info(side, m))
        events = SubscriptionEventCallbacks(
            message_lost=lambda st: self._on_lost(slot, st.total_count_change),
            incompatible_type=lambda st: self._topic_problem(
                slot, "topic_type", f"{topic}: a publisher offers a type other than {_type_name(cls)}"))
        sub = n.create_subscription(cls, topic, cb, qos, event_callbacks=events)
        self.sub_by_slot[slot] = sub
        self.subs.append(sub)
        self.reliable[slot] = reliable

    def _match_publishers_qos(self) -> None:
        """input_reliability auto: reliable once every publisher of a topic is reliable."""
        for slot, (topic, _) in self.topics.items():
            pubs = self.node.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            want = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            if want != self.reliable[slot]:
                self.log.info(f"{topic}: {len(pubs)} publisher(s), {'all' if want else 'not all'} reliable: "
                              f"subscribing {'reliable' if want else 'best effort'} (input_reliability auto)")
                self._subscribe(slot, want)

    def _on_lost(self, slot: str, count: int) -> None:
        self.lost[slot] += int(count)
        self._log_throttled(f"input_lost.{slot}", f"DDS reports {self.lost[slot]} {self.topics[slot][0]} "
                                                  f"message(s) lost: {LOSS_HINT}")

    def _topic_problem(self, slot: str, kind: str, message: str) -> None:
        if (slot, message) in self._topic_problems:
            return
        self._topic_problems.add((slot, message))
        self._bad_input(kind, message, verb="input problem")

    def _on_clock_jump(self, jump) -> None:
        # Reset unless the stamps already did (the first message of a replayed pass may
        # arrive before its /clock): the queues then hold the new pass.
        now = self.node.get_clock().now().nanoseconds
        if jump.delta.nanoseconds < 0 and self.sync.reset_if_ahead_of(now):
            self._time_jump(f"/clock jumped back by {-jump.delta.nanoseconds / 1e9:.3f} s", now + self.sync.window_ns())

    def _time_jump(self, why: str, until_ns: int) -> None:
        """Log a synchroniser reset (counted by the synchroniser); forget the loss monitor's
        stamps after ``until_ns`` (the old timeline), so they are not taken for missing images."""
        for dq in (*self._image_stamps.values(), *self._info_stamps.values()):
            kept = [t for t in dq if t <= until_ns]
            dq.clear()
            dq.extend(kept)
        self._jumps_logged = self.sync.stats.time_jumps
        self.log.warning(f"time jump: {why}; synchroniser reset (recording replayed or restarted, or a "
                         f"simulation reset), {self.sync.stats.time_jumps} so far")

    def stop(self) -> None:
        self._running = False
        if self.runner is not None:
            self.runner.stop(timeout=30.0)
            self.runner = None
        n = self.node
        for s in self.subs:
            n.destroy_subscription(s)
        self.subs = []
        if getattr(self, "odom_sub", None) is not None:
            n.destroy_subscription(self.odom_sub)
            self.odom_sub = None
        self.sub_by_slot = {}
        for attr in ("_diag_timer", "_qos_timer"):
            if getattr(self, attr) is not None:
                n.destroy_timer(getattr(self, attr))
                setattr(self, attr, None)
        if self._jump_cb is not None:
            self._jump_cb.unregister()
            self._jump_cb = None
        for p in self.pubs.values():
            n.destroy_publisher(p)
        self.pubs = {}
        self.tracking.reset()  # deactivation forgets every track

    # ---- input ------------------------------------------------------------------------
    def _on_image(self, side: str, msg: Image) -> None:
        now = time.monotonic()
        self.last_image_time[side] = now
        if side == "left":
            self.in_rate.tick(now)
        self._image_stamps[side].append(_stamp_ns(msg.header))
        self._offer(f"{side}_image", msg)

    def _on_info(self, side: str, msg: CameraInfo) -> None:
        self.last_info_time[side] = time.monotonic()
        self._info_stamps[side].append(_stamp_ns(msg.header))
        self._offer(f"{side}_info", msg)

    def _on_odometry(self, msg: Any) -> None:
        try:
            self.tracking.add_pose(_stamp_ns(msg.header), camera_pose_from_odometry(msg, self.p["odom_child_axes"]))
        except AdapterError as exc:
            self._bad_input("odometry", str(exc))

    def _offer(self, slot: str, msg: Any) -> None:
        stamp = _stamp_ns(msg.header)
        sets = self.sync.add(slot, stamp, msg)
        if self.sync.stats.time_jumps != self._jumps_logged:
            self._time_jump(f"{self.topics[slot][0]} stamp {stamp / 1e9:.3f} s is older than the newest by more "
                            f"than the sync window", stamp)
        runner = self.runner
        for s in sets:
            if runner is not None:
                runner.submit((time.perf_counter(), s))  # newest wins: a waiting set is replaced (dropped)

    # ---- frame pipeline (sc_ros.pipeline.staged) ---------------------------------------
    @property
    def worker_dropped(self) -> int:
        """Synchronised sets replaced by a newer one before processing started."""
        r = self.runner
        return self._dropped_before + (r.dropped if r is not None else 0)

    def _stage_error(self, stage: str, exc: BaseException) -> None:
        self._bad_input("pipeline_exception", f"{type(exc).__name__} in {stage}: {exc}")
        self.log.debug("".join(traceback.format_exception(exc)))

    def _stage_all(self, item: tuple[float, SyncedSet]) -> None:
        """``pipelined: false``: the three stages in turn on one worker."""
        f = self._stage_prepare(item)
        if f is not None:
            self._stage_finish(self._stage_infer(f))

    def _stage_prepare(self, item: tuple[float, SyncedSet]) -> _Frame | None:
        """Stage 1: checks, image conversion, the detector's camera normalisation. ``item``: the
        perf_counter time the set was completed (its last message's callback) and the set."""
        t0 = time.perf_counter()
        t_set, s = item
        li_img, ri_img = s.msgs["left_image"], s.msgs["right_image"]
        li, ri = s.msgs["left_info"], s.msgs["right_info"]
        for side, img, info in (("left", li_img, li), ("right", ri_img, ri)):
            if img.header.frame_id and info.header.frame_id and img.header.frame_id != info.header.frame_id:
                self._bad_input("frame_id_mismatch", f"{side} image frame_id {img.header.frame_id!r} != "
                                                     f"{side} camera_info frame_id {info.header.frame_id!r}")
                return None
        try:
            left, right = _to_rgb(li_img), _to_rgb(ri_img)
        except AdapterError as exc:
            self._bad_input("image", str(exc))
            return None
        if left.shape != right.shape:
            self._bad_input("size_mismatch", f"left image {left.shape[1]}x{left.shape[0]} != right "
                                             f"{right.shape[1]}x{right.shape[0]}")
            return None
        try:
            camera = self._cameras.get(li, ri)
        except AdapterError as exc:
            self._bad_input("camera_info", str(exc))
            return None
        if camera.size != (left.shape[1], left.shape[0]):
            self._bad_input("size_mismatch", f"camera_info size {camera.width}x{camera.height} != image "
                                             f"{left.shape[1]}x{left.shape[0]}")
            return None
        det = self.detector
        if det is None:
            return None
        f = _Frame(li_img.header, left, camera, det, t0, det.prepare([left], [right], [camera]), t_set=t_set)
        f.busy_s += time.perf_counter() - t0
        return f

    def _stage_infer(self, f: _Frame) -> _Frame:
        """Stage 2: the network and the decode (the backend releases the GIL)."""
        t = time.perf_counter()
        f.det.infer(f.work)
        f.busy_s += time.perf_counter() - t
        return f

    def _stage_finish(self, f: _Frame) -> None:
        """Stage 3: geometry, filtering, tracking and publishing (frames arrive in order)."""
        t = time.perf_counter()
        camera, header = f.camera, f.header
        f.det.finish(f.work)
        self._note_input_plan(f.work.input_plan, camera)
        objects = keep(f.work.results[0], self.classes, self.max_depth)
        ids = marks = None
        pubs = self.pubs
        # detections_3d is the product: it goes out first, always. The track state, the 2D boxes
        # and the markers follow, built only while something subscribes (RViz, ros2 bag record):
        # the markers are most of the node's own per-frame cost (~200 Point messages at 6 objects).
        tracks = None
        if self.p["tracking"]:
            ids, marks, tracks, objects = self.tracking.step(objects, _stamp_ns(header), bool(self.p["odom_topic"]),
                                                             all_tracks=pubs["tracks"].get_subscription_count() > 0,
                                                             camera=camera.P_left)
        pubs["det3d"].publish(to_detection3d_array(objects, header, ids=ids))
        f.t_out = time.perf_counter()
        if tracks is not None:
            pubs["tracks"].publish(to_track_markers(tracks, header, self.p["marker_lifetime"]))
        if pubs["det2d"].get_subscription_count() > 0:
            pubs["det2d"].publish(to_detection2d_array(objects, header))
        if pubs["markers"].get_subscription_count() > 0:
            pubs["markers"].publish(to_marker_array(objects, header, self.p["marker_lifetime"], tracks=marks))
        if self.p["publish_debug_image"] and pubs["debug"].get_subscription_count() > 0:
            from sc_ros.node.debug_view import render_debug_image

            self.pubs["debug"].publish(array_to_image(render_debug_image(f.left, objects, camera), "rgb8", header))
        self.frames_out += 1
        self.out_rate.tick(time.monotonic())
        f.busy_s += time.perf_counter() - t
        self.pipe_ms.append(f.work.timing["total"])
        self.proc_ms.append(f.busy_s * 1e3)
        self._publish_timing(f)

    def _publish_timing(self, f: _Frame) -> None:
        """``~/timing``: this frame's own times (ms), header = the frame's left image header, so a
        client pairs each output with its frame by stamp. ``pipeline_ms``: the detector's stages
        for this frame (``FrameWork.timing["total"]``); ``processing_ms``: this frame's work in
        the node's stages (conversion, detector, publishing), waits between the pipeline's
        threads excluded; ``latency_ms``:
        from the set's start of processing to its publication, waits included; ``queue_ms``: from
        the set's completion (the callback of its last message) to its start of processing;
        ``publish_ms``: from the start of processing to the publication of ``detections_3d``
        (which goes out before the visual outputs, so it can be below ``processing_ms``);
        ``<stage>_ms``: the detector's stages (``StereoDetector.last_timing``)."""
        values = {"pipeline_ms": f.work.timing["total"], "processing_ms": f.busy_s * 1e3,
                  "latency_ms": (time.perf_counter() - f.t0) * 1e3, "queue_ms": (f.t0 - f.t_set) * 1e3,
                  "publish_ms": (f.t_out - f.t0) * 1e3}
        for k, v in f.work.timing.items():
            if k != "objects" and not k.startswith(("dropped_", "align_edge")):
                values[f"{k}_ms"] = v
        kv = [KeyValue(key=k, value=f"{v:.3f}") for k, v in values.items()]
        kv.append(KeyValue(key="backend", value=str(getattr(getattr(f.det, "predictor", None), "name", "?"))))
        kv.append(KeyValue(key="pipelined", value="true" if self.p["pipelined"] else "false"))
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name=f"{self.node.get_fully_qualified_name()}: frame timing",
                              hardware_id=self.p["device"], values=kv)
        self.pubs["timing"].publish(DiagnosticArray(header=f.header, status=[st]))

    # ---- diagnostics ------------------------------------------------------------------
    def _check_camera_info(self, now: float) -> None:
        timeout = self.p["camera_info_timeout"]
        for side in ("left", "right"):
            img_t, info_t = self.last_image_time[side], self.last_info_time[side]
            if img_t and now - img_t < timeout and now - (info_t or self._started) > timeout:
                self._bad_input("camera_info_missing", f"no {side}/camera_info for {timeout:.1f} s while "
                                                       f"{side} images arrive")

    def _check_images_missing(self) -> None:
        """Images missing while CameraInfo arrives: a CameraInfo stamp older than the newest image
        of its side that no image had (counted once the side's images and infos have shared a
        stamp, so rigs whose infos carry other stamps are not misjudged)."""
        for side in ("left", "right"):
            imgs, infos = self._image_stamps[side], self._info_stamps[side]
            if not imgs:
                continue
            seen, newest = set(imgs), max(imgs)
            keep_, missing = [], 0
            for t in infos:
                if t in seen:
                    self._paired_once[side] = True
                elif t < newest and self._paired_once[side]:
                    missing += 1
                    continue
                if t >= newest:
                    keep_.append(t)
            infos.clear()
            infos.extend(keep_)
            if missing:
                self.images_missing[side] += missing
                self._log_throttled(f"images_missing.{side}", f"{self.images_missing[side]} {side} image(s) "
                                    f"missing while {side} camera_info arrived: {LOSS_HINT}")

    def _check_topics(self) -> None:
        """Publishers of an unexpected type on an input topic, or images only on the other
        transport (no image for ``camera_info_timeout`` while ``<image>/compressed`` or the raw
        topic has publishers)."""
        n = self.node
        for slot, (topic, cls) in self.topics.items():
            want = _type_name(cls)
            for info in n.get_publishers_info_by_topic(topic):
                if info.topic_type != want:
                    self._topic_problem(slot, "topic_type", f"{topic} has a publisher of {info.topic_type} "
                                                            f"({info.node_name}), expected {want}")
            side = slot.split("_")[0]
            idle = time.monotonic() - (self.last_image_time[side] or self._started) > self.p["camera_info_timeout"]
            if slot.endswith("image") and idle:
                raw = n.resolve_topic_name(dict(INPUTS)[slot])
                other = raw if self.p["image_transport"] == "compressed" else raw + "/compressed"
                if n.get_publishers_info_by_topic(other):
                    mode = "raw" if self.p["image_transport"] == "compressed" else "compressed"
                    self._topic_problem(slot, "image_transport", f"nothing arrives on {topic} but {other} has "
                                                                 f"publishers: set image_transport: {mode}")

    def _note_input_plan(self, plan, camera) -> None:
        """Keep the last camera normalisation for diagnostics; log once per camera size when the
        pixel budget (max_input_pixels) shrank the input below the focal-normalised size."""
        if plan is None:
            return
        self.input_plan = plan
        if plan.budget_limited and camera.size not in self._budget_logged:
            self._budget_logged.add(camera.size)
            self.log.warning(
                f"{camera.width}x{camera.height} camera (fx {camera.fx:.0f} px): network input {plan.content[0]}x"
                f"{plan.content[1]} is scaled {plan.scale[0]:.3f}, below the model's training focal length, to fit "
                f"max_input_pixels {self.p['max_input_pixels']}; objects look smaller than in training (raise "
                f"max_input_pixels, at a higher cost per frame)")

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        self._check_camera_info(now)
        self._check_images_missing()
        self._check_topics()
        proc = sorted(self.proc_ms)
        pipe = sorted(self.pipe_ms)

        def pct(v, q):
            return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))] if v else 0.0

        p95 = pct(proc, 0.95)
        st_sync = self.sync.stats
        sync_lost = st_sync.sets_lost()
        level, parts = DiagnosticStatus.OK, []  # every problem in the message, most severe first
        if p95 > self.p["diag_error_processing_ms"] or self.bad.get("camera_info_missing"):
            level = DiagnosticStatus.ERROR
            parts.append(self.last_error if self.bad.get("camera_info_missing") else f"p95 processing {p95:.0f} ms")
        if sum(self.bad.values()):
            level = max(level, DiagnosticStatus.WARN)
            parts.append(f"bad inputs: {dict(self.bad)}")
        loss = {f"lost {k}": v for k, v in self.lost.items() if v}
        loss.update({f"{s} images missing": v for s, v in self.images_missing.items() if v})
        if loss:
            level = max(level, DiagnosticStatus.WARN)
            parts.append(f"input loss ({', '.join(f'{k}: {v}' for k, v in loss.items())}): {LOSS_HINT}")
        if p95 > self.p["diag_warn_processing_ms"]:
            level = max(level, DiagnosticStatus.WARN)
            parts.append(f"slow: p95 processing {p95:.0f} ms")
        msg = "; ".join(parts) or "ok"
        values = {
            "input_rate_hz": f"{self.in_rate.rate(now):.2f}",
            "output_rate_hz": f"{self.out_rate.rate(now):.2f}",
            "processing_ms_mean": f"{(sum(proc) / len(proc)) if proc else 0.0:.2f}",
            "processing_ms_p95": f"{p95:.2f}",
            "pipeline_ms_median": f"{pct(pipe, 0.5):.2f}",
            "frames_out": str(self.frames_out),
            "frames_dropped": str(self.worker_dropped + sync_lost),
            "frames_dropped_busy": str(self.worker_dropped),
            "frames_dropped_sync": str(sync_lost),
            "time_jumps": str(st_sync.time_jumps),
            "last_error": self.last_error,
        }
        if self.input_plan is not None:
            ip = self.input_plan
            values["network_input"] = f"{ip.size[0]}x{ip.size[1]} ({ip.content[0]}x{ip.content[1]} image)"
            values["input_scale"] = f"{ip.scale[0]:.4f}"
            values["input_budget_limited"] = "true" if ip.budget_limited else "false"
        pred = getattr(self.detector, "predictor", None)
        if pred is not None and getattr(pred, "backend", "torch") != "torch":
            # frames of input sizes beyond the engines' (sc_ros.model.infer.MAX_ENGINE_SIZES) run on torch
            values["engine_fallback_frames"] = str(pred.fallback_frames)
        for slot, count in st_sync.unpaired().items():
            values[f"messages_unpaired.{slot}"] = str(count)
        for slot in self.topics:
            values[f"messages_lost.{slot}"] = str(self.lost.get(slot, 0))
        for side, count in self.images_missing.items():
            values[f"images_missing.{side}"] = str(count)
        for slot, rel in self.reliable.items():
            values[f"qos.{slot}"] = "reliable" if rel else "best_effort"
        for kind, count in sorted(self.bad.items()):
            values[f"bad_input.{kind}"] = str(count)
        st = DiagnosticStatus(level=level, name=f"{self.node.get_fully_qualified_name()}: stereo detector",
                              message=msg, hardware_id=self.p["device"],
                              values=[KeyValue(key=k, value=v) for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pubs["diag"].publish(arr)


class StereoCenterNetNode(Node):
    """The plain node: loads the model and starts processing at construction."""

    def __init__(self, detector_factory=None, **kwargs):
        super().__init__("stereo_centernet", **kwargs)
        self.core = StereoCenterNetCore(self, detector_factory)
        self.core.load_model()
        self.core.start()

    def destroy_node(self):
        self.core.stop()
        return super().destroy_node()


class StereoCenterNetLifecycleNode(LifecycleNode):
    """Managed node: configure loads the model, activate starts processing, deactivate stops it,
    cleanup frees the model."""

    def __init__(self, detector_factory=None, **kwargs):
        super().__init__("stereo_centernet", **kwargs)
        self.core = StereoCenterNetCore(self, detector_factory)

    def on_configure(self, state) -> TransitionCallbackReturn:
        try:
            self.core.load_model()
        except Exception as exc:
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self.core.start()
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.core.stop()
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self.core.free_model()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self.core.stop()
        self.core.free_model()
        return TransitionCallbackReturn.SUCCESS


def _spin(make_node, argv: list[str] | None) -> int:
    argv = sys.argv if argv is None else argv
    from sc_ros.pipeline.dds_profile import apply_default_dds_profile

    profile = apply_default_dds_profile()
    rclpy.init(args=argv)
    prog = argv[0] if argv else "stereo_centernet_node"
    argparse.ArgumentParser(prog=prog, description=__doc__.split("\n")[0]).parse_args(
        rclpy.utilities.remove_ros_args(argv)[1:])
    node = None
    try:
        node = make_node()
    except Exception as exc:
        print(f"{prog}: fatal: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    if profile:
        node.get_logger().info(f"DDS: Fast DDS profile {profile} (shared memory for large images; "
                               f"SC_ROS_DDS_PROFILE=none or your own FASTRTPS_DEFAULT_PROFILES_FILE to change)")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``stereo_centernet_node``: the plain node (default executable)."""
    return _spin(StereoCenterNetNode, argv)


def lifecycle_main(argv: list[str] | None = None) -> int:
    """``stereo_centernet_lifecycle_node``: the managed node, starts unconfigured."""
    return _spin(StereoCenterNetLifecycleNode, argv)


if __name__ == "__main__":
    sys.exit(main())
