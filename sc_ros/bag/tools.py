"""``sc-ros bag``: inspect, process offline, replay and synthesise stereo recordings.

- ``info BAG``: topics, types, counts, duration, and the stereo sets the current topic
  and sync settings form, with pairing statistics (:func:`pairing_report`).
- ``process IN OUT``: detections for every stereo set, written to an MCAP rosbag2 (no ROS
  runtime: rosbags + mcap). Output topics mirror the live node in the root namespace:
  ``/detections_3d``, ``/stereo_centernet/markers``, ``/stereo_centernet/detections_2d``;
  input topics are copied unless ``--no-copy-inputs``, every other topic (``/tf_static``,
  ground truth, ...) unless ``--no-copy-other``, with their log times, types and recorded
  QoS profiles. The output is written under a temporary name and moved into place when
  finalised (also on Ctrl-C / SIGTERM).
- ``replay BAG``: publishes the recording (raw CDR) with its recorded timing through rclpy;
  Ctrl-C prints what was published and exits 130.
- ``make-demo OUT``: a synthetic stereo recording with ground truth.

Topic presets: ``default`` (``/left/image_rect`` ...) and ``kitti2bag`` (the layout of
the kitti2bag / kitti2mcap converters: ``/kitti/camera_color_left/image_raw`` ...). An
image topic missing from the bag falls back to ``<topic>/compressed`` when that exists.
"""

from __future__ import annotations

import argparse
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from msg_adapters import AdapterError, RosbagsFactory, jazzy_typestore
from msg_adapters.camera_info import StereoCameraCache
from msg_adapters.detections import to_detection2d_array, to_detection3d_array, to_marker_array, to_track_markers
from msg_adapters.image import compressed_to_rgb, image_to_rgb
from sc_ros.bag.io import AtomicBagWriter, BagError, BagReader
from sc_ros.bag.topics import (
    COMPRESSED,
    IMAGE,
    INFO,
    ODOM_TOPIC,
    OUT_DET2D,
    OUT_DET3D,
    OUT_MARKERS,
    OUT_TRACKS,
    PRESETS,
)
from sc_ros.model.engines import BACKENDS, PRECISIONS
from sc_ros.pipeline.staged import StagedRunner
from sc_ros.pipeline.sync import STEREO_SLOTS, StereoSynchronizer


def _abs(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


@dataclass
class BagSettings:
    """Which topics form a stereo set, and how they are synchronised (node parameter names)."""

    topics: dict[str, str]
    queue_size: int = 5
    approximate_sync: bool = False
    approximate_sync_tolerance_seconds: float = 0.0
    detector_options: dict | None = None
    tracker_config: object | None = None     # sc_ros.track.TrackerConfig (None: the defaults)
    tracking: bool = True                     # the node's `tracking` parameter

    def synchronizer(self) -> StereoSynchronizer:
        return StereoSynchronizer(self.queue_size, self.approximate_sync, self.approximate_sync_tolerance_seconds)

    def sync_name(self) -> str:
        if not self.approximate_sync:
            return "exact sync"
        tol = self.approximate_sync_tolerance_seconds
        return f"approximate sync, tolerance {tol:g} s" if tol else "approximate sync, no tolerance limit"


def settings_from_args(args: argparse.Namespace) -> BagSettings:
    topics = dict(PRESETS[args.preset])
    for slot in STEREO_SLOTS:
        v = getattr(args, slot, None)
        if v:
            topics[slot] = v
    s = BagSettings(topics={k: _abs(v) for k, v in topics.items()})
    if getattr(args, "params", None):
        s = apply_params_file(s, args.params)
    if getattr(args, "approximate_sync", False):
        s.approximate_sync = True
    if getattr(args, "sync_tolerance", None) is not None:
        s.approximate_sync_tolerance_seconds = float(args.sync_tolerance)
    return s


def apply_params_file(s: BagSettings, path: str) -> BagSettings:
    """Take sync and detector parameters from a node params file (``<node>: ros__parameters:``)."""
    from sc_ros.pipeline.params import DETECTOR_LOAD_OPTIONS, DETECTOR_OPTIONS, validate
    from sc_ros.pipeline.tracking import tracker_config_from_params

    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise BagError(f"{path}: cannot read params file: {exc}") from None
    params: dict[str, Any] = {}
    for node in (doc or {}).values():
        if isinstance(node, dict) and isinstance(node.get("ros__parameters"), dict):
            params.update(node["ros__parameters"])
    for k, v in params.items():
        reason = validate(k, v)
        if reason:
            raise BagError(f"{path}: {reason}")
    s.queue_size = int(params.get("queue_size", s.queue_size))
    s.approximate_sync = bool(params.get("approximate_sync", s.approximate_sync))
    s.approximate_sync_tolerance_seconds = float(params.get("approximate_sync_tolerance_seconds",
                                                            s.approximate_sync_tolerance_seconds))
    s.detector_options = {k: params[k] for k in DETECTOR_OPTIONS if k in params}
    s.tracking = bool(params.get("tracking", True))
    s.tracker_config = tracker_config_from_params(params)
    for extra in ("model_path", *DETECTOR_LOAD_OPTIONS, "class_names", "max_depth"):
        if extra in params:
            s.detector_options[extra] = params[extra]
    return s


def resolve_topics(reader: BagReader, topics: dict[str, str]) -> dict[str, str]:
    """slot -> topic actually in the bag (``<image>/compressed`` fallback); clear error if absent."""
    have = reader.topics
    out, missing = {}, []
    for slot in STEREO_SLOTS:
        t = topics[slot]
        if t not in have and slot.endswith("image") and t + "/compressed" in have:
            t = t + "/compressed"
        if t not in have:
            missing.append(f"{slot}={topics[slot]}")
            continue
        want = (IMAGE, COMPRESSED) if slot.endswith("image") else (INFO,)
        if have[t].msgtype not in want:
            raise BagError(f"{reader.path}: topic {t} has type {have[t].msgtype}, expected {' or '.join(want)}")
        out[slot] = t
    if missing:
        listing = ", ".join(f"{n} [{i.msgtype}]" for n, i in sorted(have.items())) or "(none)"
        raise BagError(f"{reader.path}: stereo topics not found: {', '.join(missing)}. Topics in the bag: {listing}. "
                       f"Set them with --left-image/--left-info/--right-image/--right-info or --preset.")
    return out


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def stereo_sets(reader: BagReader, settings: BagSettings, store=None, all_topics: bool = False,
                stamps: list | None = None):
    """Yield (raw message, SyncedSets it completes (of (msg, log_time) per slot), synchroniser) in
    recording order, deserialising the stereo topics with rosbags. ``all_topics``: other topics'
    messages too (with no sets). ``stamps``: appended (slot, header stamp ns) in arrival order."""
    store = store or jazzy_typestore()
    slot_of = {t: s for s, t in resolve_topics(reader, settings.topics).items()}
    sync = settings.synchronizer()
    for raw in reader.messages(topics=None if all_topics else list(slot_of)):
        slot = slot_of.get(raw.topic)
        if slot is None:
            yield raw, [], sync
            continue
        try:
            msg = store.deserialize_cdr(raw.data, raw.msgtype)
        except Exception as exc:
            reader.report.skipped.append(f"{raw.topic} @ {raw.log_time}: undecodable message ({exc})")
            continue
        if stamps is not None:
            stamps.append((slot, _stamp(msg)))
        yield raw, sync.add(slot, _stamp(msg), (msg, raw.log_time)), sync


def _median_offset_ns(ref: list[int], other: list[int]) -> float | None:
    """Median of (nearest stamp in ``other`` - stamp) over the stamps of ``ref`` (ns)."""
    if not ref or not other:
        return None
    o = np.sort(np.asarray(other, dtype=np.int64))
    r = np.asarray(ref, dtype=np.int64)
    i = np.clip(np.searchsorted(o, r), 1, len(o) - 1) if len(o) > 1 else np.zeros(len(r), int)
    lo, hi = o[np.maximum(i - 1, 0)], o[i]
    near = np.where(np.abs(lo - r) <= np.abs(hi - r), lo, hi)
    return float(np.median(near - r))


def pairing_report(stamps: list[tuple[str, int]], sync: StereoSynchronizer | None, settings: BagSettings) -> dict:
    """What pairing made of the stereo topics: sets formed, messages per slot in no set, the
    median stamp offset of each slot to ``left_image`` (ns), and, when exact sync pairs (almost)
    nothing, how many sets approximate sync would form and with which tolerance."""
    by_slot = {s: [t for sl, t in stamps if sl == s] for s in STEREO_SLOTS}
    sets = sync.stats.sets if sync else 0
    rep = {"sets": sets, "sync": settings.sync_name(), "received": {s: len(v) for s, v in by_slot.items()},
           "unpaired": {s: len(v) - sets for s, v in by_slot.items()},
           "median_offset_ns": {s: _median_offset_ns(by_slot["left_image"], by_slot[s]) for s in STEREO_SLOTS[1:]},
           "approximate": None}
    n_left = len(by_slot["left_image"])
    if not settings.approximate_sync and n_left and sets < n_left / 2:
        worst = max((abs(v) for v in rep["median_offset_ns"].values() if v is not None), default=0.0)
        lt = np.diff(np.sort(by_slot["left_image"]))
        period = float(np.median(lt)) if len(lt) else 1e9
        # A tolerance that covers the offset with room to spare, well inside half a frame period.
        tol_s = float(f"{min(max(2 * worst, 1e5), period / 2) / 1e9:.1g}")
        trial = StereoSynchronizer(settings.queue_size, True, tol_s)
        for slot, t in stamps:
            trial.add(slot, t, None)
        if trial.stats.sets > sets:
            rep["approximate"] = {"sets": trial.stats.sets, "tolerance_s": tol_s}
    return rep


def format_pairing(rep: dict) -> list[str]:
    """Lines for ``bag info`` / ``bag process``: counts, offsets and the approximate-sync hint."""
    un = ", ".join(f"{s}={n}/{rep['received'][s]}" for s, n in rep["unpaired"].items())
    off = ", ".join(f"{s} {v / 1e3:+.1f} us" for s, v in rep["median_offset_ns"].items() if v is not None)
    lines = [f"  messages in no set (unpaired/received): {un}"]
    if off:
        lines.append(f"  median stamp offset to left_image: {off}")
    a = rep["approximate"]
    if a:
        tol = a["tolerance_s"]
        lines.append(f"  hint: {rep['sync']} formed {rep['sets']} sets, approximate sync with tolerance {tol:g} s "
                     f"would form {a['sets']}: add --approximate-sync --sync-tolerance {tol:g} (params file / node: "
                     f"approximate_sync: true, approximate_sync_tolerance_seconds: {tol:g})")
    return lines


def decode_image(msg: Any) -> np.ndarray:
    return compressed_to_rgb(msg) if hasattr(msg, "format") and not hasattr(msg, "encoding") else image_to_rgb(msg)


# ---- info -------------------------------------------------------------------------------------
def info(path: str, settings: BagSettings) -> str:
    with BagReader(path) as reader:
        lines = [f"bag:      {path}", f"duration: {reader.duration_s:.3f} s", f"messages: {reader.message_count}"]
        if not reader.topics:
            lines.append("topics:   (none: the recording is empty)")
            return "\n".join(lines)
        lines.append("topics:")
        width = max(len(t) for t in reader.topics)
        for name, t in sorted(reader.topics.items()):
            lines.append(f"  {name:<{width}}  {t.count:>7}  {t.msgtype}")
        try:
            stamps: list = []
            last = None
            for _, _, sync in stereo_sets(reader, settings, stamps=stamps):
                last = sync
            rep = pairing_report(stamps, last, settings)
            lines.append(f"stereo sets: {rep['sets']} ({rep['sync']}) from "
                         + ", ".join(f"{k}={v}" for k, v in resolve_topics(reader, settings.topics).items()))
            lines += format_pairing(rep)
        except BagError as exc:
            lines.append(f"stereo sets: none ({exc})")
        if reader.report.skipped:
            lines.append("damaged: " + "; ".join(reader.report.skipped))
        return "\n".join(lines)


# ---- process ----------------------------------------------------------------------------------
class _StopFlag:
    """Ctrl-C / SIGTERM ask the loop to stop; the output is then finalised, not abandoned."""

    def __init__(self):
        self.stop = False
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        self.stop = True

    def __exit__(self, *exc):
        for sig, h in self._old.items():
            signal.signal(sig, h)


def _prepare_frames(reader: BagReader, settings: BagSettings, store, copy: tuple[bool, bool], out: queue.Queue,
                    stop: threading.Event, stamps: list, syncs: list) -> None:
    """Producer: read, deserialise, synchronise and decode, in recording order, into ``out``.

    ``copy``: (copy the input topics, copy the other topics). Items: ("raw", RawMessage) to
    copy, ("frame", SyncedSet, left, right, camera), ("bad", SyncedSet, reason), ("error",
    exception), ("end",). ``stamps`` and ``syncs`` collect the pairing statistics. Runs in a thread so that JPEG
    decoding and CDR work overlap the network (OpenCV and numpy release the GIL)."""
    cameras = StereoCameraCache()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                out.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    try:
        inputs = set(resolve_topics(reader, settings.topics).values())
        for raw, sets, sync in stereo_sets(reader, settings, store, all_topics=copy[1], stamps=stamps):
            if not syncs:
                syncs.append(sync)
            if copy[raw.topic not in inputs] and not put(("raw", raw)):
                return
            for st in sets:
                li, ri = st.msgs["left_image"][0], st.msgs["right_image"][0]
                linfo, rinfo = st.msgs["left_info"][0], st.msgs["right_info"][0]
                try:
                    left, right = decode_image(li), decode_image(ri)
                    camera = cameras.get(linfo, rinfo)
                    if left.shape != right.shape or camera.size != (left.shape[1], left.shape[0]):
                        raise AdapterError("size", f"left {left.shape[:2]}, right {right.shape[:2]}, "
                                                   f"camera_info {camera.height, camera.width}")
                except AdapterError as exc:
                    if not put(("bad", st, str(exc))):
                        return
                    continue
                if not put(("frame", st, left, right, camera)):
                    return
            if stop.is_set():
                return
    except Exception as exc:  # handed to the consumer, which re-raises it
        put(("error", exc))
        return
    put(("end",))


def odometry_poses(reader: BagReader, topic: str, store, stage) -> int:
    """Feed the nav_msgs/Odometry messages on ``topic`` to ``stage`` (``TrackingStage.add_pose``;
    child frame = a body frame at the left camera, ``msg_adapters/odometry.py``), in stamp order;
    returns how many."""
    from msg_adapters.odometry import camera_pose_from_odometry

    got = []
    for raw in reader.messages(topics=[topic]):
        msg = store.deserialize_cdr(raw.data, raw.msgtype)
        try:
            got.append((_stamp(msg), camera_pose_from_odometry(msg, "body")))
        except AdapterError as exc:
            reader.report.skipped.append(f"{topic} @ {raw.log_time}: {exc}")
    stage.history = max(stage.history, len(got))
    for stamp, pose in sorted(got, key=lambda x: x[0]):
        stage.add_pose(stamp, pose)
    return len(got)


def process(in_path: str, out_path: str, detector, settings: BagSettings, copy_inputs: bool = True,
            progress: bool | None = None, copy_other: bool = True, tracker=None,
            odom_topic: str | None = ODOM_TOPIC) -> dict:
    """Run ``detector`` on every stereo set of ``in_path`` and write ``out_path`` (MCAP rosbag2).

    Published detections are those of ``class_names`` (detector options; default every class
    of the model) up to ``max_depth`` m (0 / absent: the model's training depth range), as in
    the node (:mod:`sc_ros.pipeline.output_filter`). Copied topics keep their log times and
    recorded QoS profiles.

    With ``tracker`` (``pipeline.tracking.TrackingStage``) the detections are tracked: ``Detection3D.id``
    holds the track id of confirmed tracks, markers show it with a velocity arrow, and
    ``/stereo_centernet/tracks`` carries every confirmed track; poses come from ``odom_topic``
    (nav_msgs/Odometry) when the bag has it (the latest at or before each image, at most 0.2 s
    old; without one the tracker works in the camera frame).

    The detector's stages overlap on threads as in the node (``prepare`` / ``infer`` / ``finish``,
    :mod:`sc_ros.pipeline.staged`), every frame in order and none dropped.

    Returns a summary dict: frames, seconds, frames_per_s, pipeline_s, detections, bad_frames,
    skipped (damage report), recovered, interrupted, out, pairing (:func:`pairing_report`),
    max_depth, classes (and tracks, odometry with a tracker).
    """
    from tqdm import tqdm

    from sc_ros.pipeline.output_filter import effective_max_depth, keep, published_classes

    reader = BagReader(in_path)  # fails before anything is written
    if tracker is not None and odom_topic and odom_topic in reader.topics:
        odometry_poses(reader, odom_topic, jazzy_typestore(), tracker)
    slots = resolve_topics(reader, settings.topics)
    store = jazzy_typestore()
    f = RosbagsFactory(store)
    writer = AtomicBagWriter(out_path, store)
    expected = reader.topics[slots["left_image"]].count
    bar = tqdm(total=expected, unit="frame", disable=(not sys.stderr.isatty()) if progress is None else not progress)
    opts = settings.detector_options or {}
    model_classes = tuple(getattr(detector, "class_names", ()))
    classes, _unknown = published_classes(opts.get("class_names") or model_classes, model_classes)
    max_depth, depth_source = effective_max_depth(float(opts.get("max_depth") or 0.0),
                                                  getattr(detector, "meta", {}) or {})
    summary = {"frames": 0, "detections": 0, "bad_frames": 0, "pipeline_s": 0.0, "interrupted": False,
               "classes": classes, "max_depth": max_depth, "max_depth_source": depth_source}
    items: queue.Queue = queue.Queue(maxsize=8)
    stop = threading.Event()
    stamps: list = []
    syncs: list = []
    producer = threading.Thread(target=_prepare_frames, name="bag_reader", daemon=True,
                                args=(reader, settings, store, (copy_inputs, copy_other), items, stop, stamps, syncs))
    # The reader thread decodes; then three stages on their own threads, as in the node:
    # prepare (camera normalisation) -> network -> geometry + writing. Every item (raw copies
    # too) passes every stage in order, so the output is written in the input's order by one
    # thread; submits wait for a free slot, so no frame is dropped.
    # a frame ("frame", SyncedSet, left, right, camera) becomes ("frame", SyncedSet, FrameWork)
    def stage_prepare(item):
        return ("frame", item[1], detector.prepare([item[2]], [item[3]], [item[4]])) if item[0] == "frame" else item

    def stage_network(item):
        if item[0] == "frame":
            detector.infer(item[2])
        return item

    def stage_write(item):
        kind = item[0]
        if kind == "raw":
            raw = item[1]
            ti = reader.topics[raw.topic]
            writer.write_raw(raw.topic, raw.msgtype, raw.log_time, raw.data, ti.msgdef, ti.rihs01, ti.qos)
            return None
        st = item[1]
        if kind == "bad":
            summary["bad_frames"] += 1
            reader.report.skipped.append(f"frame @ {st.stamp}: {item[2]}")
            return None
        work = detector.finish(item[2])
        li, t_log = st.msgs["left_image"]
        objects = keep(work.results[0], classes, max_depth)
        summary["pipeline_s"] += work.timing["total"] / 1e3  # the frame's own stages, waits excluded
        header = li.header
        ids = tracks = None
        if tracker is not None:
            summary["odometry"] = summary.get("odometry", 0) + (tracker.pose_at(st.stamp) is not None)
            ids, tracks, state, objects = tracker.step(objects, st.stamp, camera=work.cameras[0].P_left)
            summary["tracks"] = summary.get("tracks", set()) | set(ids) - {""}
            writer.write(OUT_TRACKS, "visualization_msgs/msg/MarkerArray", t_log,
                         to_track_markers(state, header, 0.0, f))
        writer.write(OUT_DET3D, "vision_msgs/msg/Detection3DArray", t_log,
                     to_detection3d_array(objects, header, f, ids))
        writer.write(OUT_MARKERS, "visualization_msgs/msg/MarkerArray", t_log,
                     to_marker_array(objects, header, 0.0, f, tracks=tracks))
        writer.write(OUT_DET2D, "vision_msgs/msg/Detection2DArray", t_log,
                     to_detection2d_array(objects, header, f))
        summary["frames"] += 1
        summary["detections"] += len(objects)
        bar.update(1)
        bar.set_postfix(fps=f"{summary['frames'] / (time.perf_counter() - t0):.2f}")
        return None

    failures: list[BaseException] = []
    runner = StagedRunner([stage_prepare, stage_network, stage_write], ["prepare", "network", "write"],
                          on_error=lambda _stage, exc: failures.append(exc), thread_prefix="bag_process")
    t0 = time.perf_counter()
    try:
        with _StopFlag() as flag:
            producer.start()
            runner.start()
            while not failures:
                if flag.stop:
                    summary["interrupted"] = True
                    break
                try:
                    item = items.get(timeout=0.1)
                except queue.Empty:
                    continue
                if item[0] == "end":
                    break
                if item[0] == "error":
                    raise item[1]
                while not runner.submit(item, block=True, timeout=0.1):
                    if failures or flag.stop:
                        break
            while not runner.drain(timeout=0.1):  # what is in flight is finished and written
                if failures:
                    break
            runner.stop()
            if failures:
                raise failures[0]
    except BaseException:
        runner.stop()
        stop.set()
        producer.join(timeout=10)
        bar.close()
        writer.abort()
        reader.close()
        raise
    stop.set()
    producer.join(timeout=10)
    bar.close()
    out = writer.close()
    reader.close()
    el = time.perf_counter() - t0
    if "tracks" in summary:
        summary["tracks"] = len(summary["tracks"])
    summary.update(seconds=el, frames_per_s=summary["frames"] / el if el > 0 else 0.0, out=str(out),
                   skipped=list(reader.report.skipped), recovered=reader.report.recovered,
                   pairing=pairing_report(stamps, syncs[0] if syncs else None, settings))
    return summary


# ---- replay -----------------------------------------------------------------------------------
_NO_WAIT = {"/tf", "/tf_static", "/rosout", "/parameter_events"}  # topics nobody need subscribe to
def _subscriptions_settled(node, topics: list[str], deadline: float, quiet_s: float = 1.0) -> None:
    """Wait (until ``deadline``) for every topic to have a subscriber and for the subscriber
    endpoints to stay unchanged for ``quiet_s``: a node whose input_reliability is auto
    re-creates its subscriptions once it sees this publisher, and messages sent before the new
    ones match would be lost."""
    def snapshot():
        return tuple(sorted((t, str(i.endpoint_gid), int(i.qos_profile.reliability))
                            for t in topics for i in node.get_subscriptions_info_by_topic(t)))

    last, since = None, time.monotonic()
    while time.monotonic() < deadline:
        snap = snapshot()
        have = {t for t, _, _ in snap}
        if snap != last:
            last, since = snap, time.monotonic()
        elif have >= set(topics) and time.monotonic() - since >= quiet_s:
            return
        time.sleep(0.05)


def replay(path: str, rate: float = 1.0, loop: bool = False, start_s: float = 0.0, clock: bool = False,
           remap: dict[str, str] | None = None, topics: list[str] | None = None, wait_subscribers: float = 0.0,
           log=print, stop: threading.Event | None = None) -> dict[str, int]:
    """Publish the recording's messages (raw CDR) through rclpy with the recorded timing / ``rate``.
    Returns messages published per (output) topic; ``stop`` (set by SIGINT in the CLI) ends it
    early. ``remap`` renames topics (FROM -> TO, absolute names): the publishers are created
    under the new names, so no rcl remap rule (and no argv) is involved."""
    import importlib

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    if rate <= 0:
        raise BagError(f"--rate must be > 0, got {rate}")
    remap = remap or {}
    reader = BagReader(path)
    if not reader.topics:
        raise BagError(f"{path}: the recording is empty")
    chosen = [t for t in reader.topics if topics is None or t in topics]
    stop = stop or threading.Event()
    from sc_ros.pipeline.dds_profile import apply_default_dds_profile

    apply_default_dds_profile()  # the same transport as the node (large images over shared memory)
    # No argv: rcl would read a FROM:=TO argument as a deprecated remap rule; and no signal
    # handler: the CLI's own SIGINT handler stops the loop so the summary is still printed.
    rclpy.init(args=["sc-ros-bag-replay"], signal_handler_options=SignalHandlerOptions.NO)
    counts: dict[str, int] = {}
    try:
        node = rclpy.create_node("sc_ros_bag_replay")
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {}
        for t in chosen:
            pkg, kind, name = reader.topics[t].msgtype.split("/")
            cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
            pubs[t] = node.create_publisher(cls, remap.get(t, t), qos)
            counts[remap.get(t, t)] = 0
        clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock

            clock_pub = node.create_publisher(Clock, "/clock", 10)
        if wait_subscribers > 0:
            _subscriptions_settled(node, [remap.get(t, t) for t in chosen if t not in _NO_WAIT],
                                   time.monotonic() + wait_subscribers)
            time.sleep(0.3)  # let discovery settle on the subscriber side too
        first = None
        while not stop.is_set():
            wall0 = None
            for raw in reader.messages(topics=chosen):
                if stop.is_set():
                    break
                first = raw.log_time if first is None else first
                t_rel = (raw.log_time - first) / 1e9
                if t_rel < start_s:
                    continue
                if wall0 is None:
                    wall0 = time.monotonic() - (t_rel - start_s) / rate
                delay = wall0 + (t_rel - start_s) / rate - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
                if clock_pub is not None:
                    from rosgraph_msgs.msg import Clock

                    c = Clock()
                    c.clock.sec, c.clock.nanosec = divmod(raw.log_time, 1_000_000_000)
                    clock_pub.publish(c)
                pubs[raw.topic].publish(raw.data)
                counts[remap.get(raw.topic, raw.topic)] += 1
            if not loop:
                break
            reader.close()
            reader = BagReader(path)
        time.sleep(0.5)  # let the last messages leave before tearing down
        node.destroy_node()
    finally:
        reader.close()
        rclpy.try_shutdown()
    if reader.report.skipped:
        log("replay: damaged recording: " + "; ".join(reader.report.skipped))
    return counts


# ---- CLI --------------------------------------------------------------------------------------
def _topic_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=sorted(PRESETS), default="default", help="topic layout of the recording")
    for slot in STEREO_SLOTS:
        p.add_argument(f"--{slot.replace('_', '-')}", dest=slot, metavar="TOPIC",
                       help=f"{slot.replace('_', ' ')} topic (overrides the preset)")
    p.add_argument("--params", metavar="YAML", help="node params file: sync and detector parameters")
    p.add_argument("--approximate-sync", action="store_true", help="approximate-time sync (node: approximate_sync)")
    p.add_argument("--sync-tolerance", type=float, metavar="S",
                   help="largest stamp spread of an approximate set in seconds (0 = no limit)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    p = sub.add_parser("info", help="topics, counts, duration and stereo sets of a recording")
    p.add_argument("bag")
    _topic_args(p)
    p = sub.add_parser("process", help="detect on every stereo set and write an MCAP rosbag2")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--checkpoint", help="model checkpoint (default: the shipped model)")
    p.add_argument("--device", default=None)
    p.add_argument("--backend", choices=BACKENDS, default=None,
                   help="inference engine (default: the params file's, else auto = the fastest installed)")
    p.add_argument("--precision", choices=PRECISIONS, default=None,
                   help="inference precision (default: the params file's, else auto; int8: OpenVINO only)")
    p.add_argument("--no-copy-inputs", action="store_true", help="do not copy the input topics")
    p.add_argument("--no-copy-other", action="store_true",
                   help="do not copy the recording's other topics (tf, ground truth, ...)")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--max-input-pixels", type=int, default=None,
                   help="pixel budget of the camera-normalised network input (default: the detector's)")
    p.add_argument("--no-tracking", action="store_true", help="detect only (no track ids, no /stereo_centernet/tracks)")
    p.add_argument("--odom-topic", default=ODOM_TOPIC,
                   help="nav_msgs/Odometry topic of the rig's poses for tracking (default %(default)s, if present)")
    _topic_args(p)
    p = sub.add_parser("replay", help="publish a recording onto ROS topics with its timing")
    p.add_argument("bag")
    p.add_argument("--rate", type=float, default=1.0)
    p.add_argument("--loop", action="store_true")
    p.add_argument("--start", type=float, default=0.0, help="skip the first S seconds")
    p.add_argument("--clock", action="store_true", help="publish /clock (for use_sim_time)")
    p.add_argument("--remap", action="append", default=[], metavar="FROM:=TO")
    p.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds for every topic to have a subscriber")
    p = sub.add_parser("make-demo", help="write a synthetic stereo recording with ground truth")
    p.add_argument("output")
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--compressed", action="store_true", help="JPEG CompressedImage instead of bgr8 Image")
    p.add_argument("--width", type=int, default=1242)
    p.add_argument("--height", type=int, default=375)
    p.add_argument("--rig", default=None, metavar="NAME",
                   help="a camera rig preset (kitti, hd720_b012, fhd_b030, vga_b006) or spec "
                        "WxH:fx=F:b=B[:cx=X][:cy=Y][:height=M][:pitch=DEG][:mono] instead of --width/--height")
    p.add_argument("--rate", type=float, default=10.0, help="frames per second of the recording")
    p.add_argument("--sequence", action="store_true",
                   help="one temporally coherent drive (sc_ros/data/sequence.py) with /odom (nav_msgs/Odometry)")


def _detector(args, settings: BagSettings):
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    opts = dict(settings.detector_options or {})
    ckpt = args.checkpoint or opts.pop("model_path", "") or str(default_model_path())
    opts.pop("model_path", None)
    opts.pop("class_names", None)
    opts.pop("max_depth", None)
    device = args.device or opts.pop("device", "cpu")
    backend = getattr(args, "backend", None) or opts.pop("backend", "auto")
    precision = getattr(args, "precision", None) or opts.pop("precision", "auto")
    for k in ("device", "backend", "precision"):
        opts.pop(k, None)
    if getattr(args, "max_input_pixels", None) is not None:
        opts["max_input_pixels"] = int(args.max_input_pixels)
    return StereoDetector(ckpt, device=device, backend=backend, precision=precision, **opts)


def run(args: argparse.Namespace) -> int:
    import json

    try:
        if args.bag_command == "info":
            print(info(args.bag, settings_from_args(args)))
            return 0
        if args.bag_command == "process":
            settings = settings_from_args(args)
            # Unreadable input or an existing output: fail before loading the model.
            BagReader(args.input).close()
            if Path(args.output).exists():
                raise BagError(f"{args.output}: exists already, not overwriting")
            try:
                detector = _detector(args, settings)
            except (OSError, ValueError, RuntimeError) as exc:
                raise BagError(f"cannot load the model: {exc}") from None
            tracker = None
            if not args.no_tracking and settings.tracking:
                from sc_ros.pipeline.tracking import TrackingStage

                tracker = TrackingStage(settings.tracker_config)
            s = process(args.input, args.output, detector, settings, copy_inputs=not args.no_copy_inputs,
                        copy_other=not args.no_copy_other, tracker=tracker, odom_topic=args.odom_topic)
            print(f"processed {s['frames']} frames in {s['seconds']:.1f} s ({s['frames_per_s']:.2f} frames/s), "
                  f"{s['detections'] / max(1, s['frames']):.2f} detections per frame -> {s['out']}")
            pr = s["pairing"]
            print(f"stereo sets: {pr['sets']} ({pr['sync']}); published: {', '.join(s['classes'])} up to "
                  f"{s['max_depth']:.1f} m ({s['max_depth_source']})")
            print("\n".join(format_pairing(pr)), file=sys.stderr if pr["approximate"] else sys.stdout)
            if s["skipped"]:
                print("skipped: " + "; ".join(s["skipped"]), file=sys.stderr)
            if args.json:
                Path(args.json).write_text(json.dumps(s, indent=2) + "\n")
            if s["interrupted"]:
                print("interrupted: the output holds everything processed so far", file=sys.stderr)
                return 130
            if s["frames"] == 0 and pr["received"]["left_image"]:
                print("sc-ros bag: error: no stereo set formed from the recording's "
                      f"{pr['received']['left_image']} left images (see the pairing statistics above)", file=sys.stderr)
                return 1
            return 0
        if args.bag_command == "replay":
            remap = {}
            for r in args.remap:
                if ":=" not in r:
                    raise BagError(f"--remap {r!r}: expected FROM:=TO")
                a, b = r.split(":=", 1)
                remap[_abs(a)] = _abs(b)
            stop = threading.Event()
            old = signal.signal(signal.SIGINT, lambda *_: stop.set())
            try:
                counts = replay(args.bag, args.rate, args.loop, args.start, args.clock, remap,
                                wait_subscribers=args.wait_subscribers, stop=stop)
            finally:
                signal.signal(signal.SIGINT, old)
            print("published: " + ", ".join(f"{t}={n}" for t, n in sorted(counts.items())))
            if stop.is_set():
                print("interrupted", file=sys.stderr)
                return 130
            return 0
        if args.bag_command == "make-demo":
            from sc_ros.bag.demo_recording import make_demo

            try:
                out = make_demo(args.output, args.frames, args.seed, compressed=args.compressed,
                                width=args.width, height=args.height, rate_hz=args.rate, rig=args.rig,
                                sequence=args.sequence)
            except ValueError as exc:                 # a bad --rig, or --rig with --sequence
                print(f"sc-ros bag make-demo: error: {exc}", file=sys.stderr)
                return 2
            print(f"wrote {args.frames} stereo frames to {out}")
            return 0
    except BagError as exc:
        print(f"sc-ros bag: error: {exc}", file=sys.stderr)
        return 2
    return 2
