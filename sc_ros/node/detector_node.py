"""The Stereo CenterNet ROS 2 node (rclpy), plain and managed (lifecycle).

Inputs (relative, remappable): ``left/image_rect``, ``left/camera_info``,
``right/image_rect``, ``right/camera_info``. Outputs: ``detections_3d``
(vision_msgs/Detection3DArray), ``~/markers`` (MarkerArray), ``~/detections_2d``
(Detection2DArray, left boxes), ``label_info`` (LabelInfo, transient local),
``~/debug_image`` (only rendered while subscribed) and ``/diagnostics``.

Threading: subscription callbacks only feed the synchroniser; a worker thread runs the
detector on the newest synchronised set. A set that arrives while the worker is busy
replaces the waiting one (the replaced set is counted as dropped), so latency stays
bounded when input outpaces the model. Bad input never kills the node: each problem is
logged (throttled), counted by kind in diagnostics, and the frame is skipped.
"""

from __future__ import annotations

import argparse
import collections
import sys
import threading
import time
import traceback
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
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
from msg_adapters.image import array_to_image, image_to_rgb
from msg_adapters.odometry import camera_pose_from_odometry
from sc_ros.pipeline.params import BY_NAME, DETECTOR_OPTIONS, PARAMS, validate
from sc_ros.pipeline.sync import StereoSynchronizer, SyncedSet
from sc_ros.pipeline.tracking import TrackingStage, tracker_config_from_params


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
        self._lock = threading.Condition()
        self._pending: SyncedSet | None = None
        self._worker: threading.Thread | None = None
        self._running = False
        self.subs: list = []
        self.pubs: dict[str, Any] = {}
        self._diag_timer = None
        self._started = time.monotonic()
        self._reset_stats()
        self.tracking = TrackingStage(tracker_config_from_params(self.p))

    # ---- statistics -------------------------------------------------------------------
    def _reset_stats(self) -> None:
        self.in_rate, self.out_rate = _Rate(), _Rate()
        self.proc_ms: collections.deque[float] = collections.deque(maxlen=200)
        self.pipe_ms: collections.deque[float] = collections.deque(maxlen=200)
        self.bad: collections.Counter[str] = collections.Counter()
        self.worker_dropped = 0
        self.frames_out = 0
        self.last_error = ""
        self.last_image_time = {"left": 0.0, "right": 0.0}
        self.last_info_time = {"left": 0.0, "right": 0.0}
        self._cameras = StereoCameraCache()

    def _bad_input(self, kind: str, message: str) -> None:
        self.bad[kind] += 1
        self.last_error = f"{kind}: {message}"
        self.log.warning(f"skipping frame: {kind}: {message}", throttle_duration_sec=5.0)

    # ---- parameters -------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        for prm in params:
            reason = validate(prm.name, prm.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        for prm in params:
            if prm.name in BY_NAME:
                self.p[prm.name] = prm.value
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
            self.detector = StereoDetector(path, device=self.p["device"],
                                           input_size=size if all(size) else None,
                                           **{k: self.p[k] for k in DETECTOR_OPTIONS})
        else:
            self.detector = self._detector_factory(self.p)
        self.log.info(f"model loaded: classes {', '.join(self.detector.class_names)}")

    def free_model(self) -> None:
        if self.detector is not None:
            self.detector = None
            self.log.info("model freed")

    # ---- start / stop -----------------------------------------------------------------
    def start(self) -> None:
        n = self.node
        self._reset_stats()
        self._started = time.monotonic()
        qos = QoSProfile(depth=self.p["queue_size"]) if self.p["use_system_default_qos"] else qos_profile_sensor_data
        self.sync = StereoSynchronizer(self.p["queue_size"], self.p["approximate_sync"],
                                       self.p["approximate_sync_tolerance_seconds"])
        self.subs = [
            n.create_subscription(Image, "left/image_rect", lambda m: self._on_image("left", m), qos),
            n.create_subscription(Image, "right/image_rect", lambda m: self._on_image("right", m), qos),
            n.create_subscription(CameraInfo, "left/camera_info", lambda m: self._on_info("left", m), qos),
            n.create_subscription(CameraInfo, "right/camera_info", lambda m: self._on_info("right", m), qos),
        ]
        if self.p["odom_topic"]:
            from nav_msgs.msg import Odometry

            self.subs.append(n.create_subscription(Odometry, self.p["odom_topic"], self._on_odometry, 50))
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
        }
        hdr = Image().header
        hdr.stamp = n.get_clock().now().to_msg()
        self.pubs["label_info"].publish(label_info(list(self.detector.class_names), self.p["score_threshold"], hdr))
        self._diag_timer = n.create_timer(self.p["diagnostics_period"], self._publish_diagnostics)
        self._running = True
        self._worker = threading.Thread(target=self._work, name="stereo_centernet_worker", daemon=True)
        self._worker.start()

    def stop(self) -> None:
        with self._lock:
            self._running = False
            self._pending = None
            self._lock.notify_all()
        if self._worker is not None:
            self._worker.join(timeout=30.0)
            self._worker = None
        n = self.node
        for s in self.subs:
            n.destroy_subscription(s)
        self.subs = []
        if self._diag_timer is not None:
            n.destroy_timer(self._diag_timer)
            self._diag_timer = None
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
        self._offer(f"{side}_image", msg)

    def _on_info(self, side: str, msg: CameraInfo) -> None:
        self.last_info_time[side] = time.monotonic()
        self._offer(f"{side}_info", msg)

    def _on_odometry(self, msg: Any) -> None:
        try:
            self.tracking.add_pose(_stamp_ns(msg.header), camera_pose_from_odometry(msg, self.p["odom_child_axes"]))
        except AdapterError as exc:
            self._bad_input("odometry", str(exc))

    def _offer(self, slot: str, msg: Any) -> None:
        for s in self.sync.add(slot, _stamp_ns(msg.header), msg):
            with self._lock:
                if self._pending is not None:
                    self.worker_dropped += 1  # superseded before the worker got to it
                self._pending = s
                self._lock.notify()

    # ---- worker -----------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._lock:
                while self._running and self._pending is None:
                    self._lock.wait(timeout=0.5)
                if not self._running:
                    return
                s, self._pending = self._pending, None
            try:
                self.process(s)
            except Exception as exc:  # never let one frame kill the worker
                self._bad_input("pipeline_exception", f"{type(exc).__name__}: {exc}")
                self.log.debug(traceback.format_exc())

    def process(self, s: SyncedSet) -> None:
        t0 = time.perf_counter()
        li_img, ri_img = s.msgs["left_image"], s.msgs["right_image"]
        li, ri = s.msgs["left_info"], s.msgs["right_info"]
        for side, img, info in (("left", li_img, li), ("right", ri_img, ri)):
            if img.header.frame_id and info.header.frame_id and img.header.frame_id != info.header.frame_id:
                self._bad_input("frame_id_mismatch", f"{side} image frame_id {img.header.frame_id!r} != "
                                                     f"{side} camera_info frame_id {info.header.frame_id!r}")
                return
        try:
            left, right = image_to_rgb(li_img), image_to_rgb(ri_img)
        except AdapterError as exc:
            self._bad_input("image", str(exc))
            return
        if left.shape != right.shape:
            self._bad_input("size_mismatch", f"left image {left.shape[1]}x{left.shape[0]} != right "
                                             f"{right.shape[1]}x{right.shape[0]}")
            return
        try:
            camera = self._cameras.get(li, ri)
        except AdapterError as exc:
            self._bad_input("camera_info", str(exc))
            return
        if camera.size != (left.shape[1], left.shape[0]):
            self._bad_input("size_mismatch", f"camera_info size {camera.width}x{camera.height} != image "
                                             f"{left.shape[1]}x{left.shape[0]}")
            return
        det = self.detector
        if det is None:
            return
        t1 = time.perf_counter()
        objects = det.detect(left, right, camera)
        t2 = time.perf_counter()
        wanted = set(self.p["class_names"])
        objects = [o for o in objects if o.cls in wanted]
        header = li_img.header
        ids = marks = None
        if self.p["tracking"]:
            ids, marks, tracks = self.tracking.step(objects, _stamp_ns(header), bool(self.p["odom_topic"]))
            self.pubs["tracks"].publish(to_track_markers(tracks, header, self.p["marker_lifetime"]))
        self.pubs["det3d"].publish(to_detection3d_array(objects, header, ids=ids))
        self.pubs["det2d"].publish(to_detection2d_array(objects, header))
        self.pubs["markers"].publish(to_marker_array(objects, header, self.p["marker_lifetime"], tracks=marks))
        if self.p["publish_debug_image"] and self.pubs["debug"].get_subscription_count() > 0:
            from sc_ros.node.debug_view import render_debug_image

            self.pubs["debug"].publish(array_to_image(render_debug_image(left, objects, camera), "rgb8", header))
        self.frames_out += 1
        self.out_rate.tick(time.monotonic())
        self.pipe_ms.append((t2 - t1) * 1e3)
        self.proc_ms.append((time.perf_counter() - t0) * 1e3)

    # ---- diagnostics ------------------------------------------------------------------
    def _check_camera_info(self, now: float) -> None:
        timeout = self.p["camera_info_timeout"]
        for side in ("left", "right"):
            img_t, info_t = self.last_image_time[side], self.last_info_time[side]
            if img_t and now - img_t < timeout and now - (info_t or self._started) > timeout:
                self._bad_input("camera_info_missing", f"no {side}/camera_info for {timeout:.1f} s while "
                                                       f"{side} images arrive")

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        self._check_camera_info(now)
        proc = sorted(self.proc_ms)
        pipe = sorted(self.pipe_ms)

        def pct(v, q):
            return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))] if v else 0.0

        p95 = pct(proc, 0.95)
        dropped = self.worker_dropped + self.sync.stats.dropped_total
        level, msg = DiagnosticStatus.OK, "ok"
        if p95 > self.p["diag_warn_processing_ms"]:
            level, msg = DiagnosticStatus.WARN, f"slow: p95 processing {p95:.0f} ms"
        if sum(self.bad.values()):
            level, msg = DiagnosticStatus.WARN, f"bad inputs: {dict(self.bad)}"
        if p95 > self.p["diag_error_processing_ms"] or self.bad.get("camera_info_missing"):
            level, msg = DiagnosticStatus.ERROR, self.last_error or f"p95 processing {p95:.0f} ms"
        values = {
            "input_rate_hz": f"{self.in_rate.rate(now):.2f}",
            "output_rate_hz": f"{self.out_rate.rate(now):.2f}",
            "processing_ms_mean": f"{(sum(proc) / len(proc)) if proc else 0.0:.2f}",
            "processing_ms_p95": f"{p95:.2f}",
            "pipeline_ms_median": f"{pct(pipe, 0.5):.2f}",
            "frames_out": str(self.frames_out),
            "frames_dropped": str(dropped),
            "frames_dropped_busy": str(self.worker_dropped),
            "frames_dropped_sync": str(self.sync.stats.dropped_total),
            "last_error": self.last_error,
        }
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
