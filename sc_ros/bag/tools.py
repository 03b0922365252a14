"""``sc-ros bag``: inspect, process offline, replay and synthesise stereo recordings.

- ``info BAG``: topics, types, counts, duration, and the stereo sets the current topic
  and sync settings form.
- ``process IN OUT``: detections for every stereo set, written to an MCAP rosbag2 (no ROS
  runtime: rosbags + mcap). Output topics mirror the live node in the root namespace:
  ``/detections_3d``, ``/stereo_centernet/markers``, ``/stereo_centernet/detections_2d``;
  input topics are copied unless ``--no-copy-inputs``. The output is written under a
  temporary name and moved into place when finalised (also on Ctrl-C / SIGTERM).
- ``replay BAG``: publishes the recording (raw CDR) with its recorded timing through rclpy.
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


def settings_from_args(args: argparse.Namespace) -> BagSettings:
    topics = dict(PRESETS[args.preset])
    for slot in STEREO_SLOTS:
        v = getattr(args, slot, None)
        if v:
            topics[slot] = v
    s = BagSettings(topics={k: _abs(v) for k, v in topics.items()})
    if getattr(args, "params", None):
        s = apply_params_file(s, args.params)
    return s


def apply_params_file(s: BagSettings, path: str) -> BagSettings:
    """Take sync and detector parameters from a node params file (``<node>: ros__parameters:``)."""
    from sc_ros.pipeline.params import DETECTOR_OPTIONS, validate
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
    for extra in ("model_path", "device", "class_names"):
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


def stereo_sets(reader: BagReader, settings: BagSettings, store=None):
    """Yield (SyncedSet of (msg, log_time) per slot) in recording order, deserialising with rosbags."""
    store = store or jazzy_typestore()
    slot_of = {t: s for s, t in resolve_topics(reader, settings.topics).items()}
    sync = settings.synchronizer()
    for raw in reader.messages(topics=list(slot_of)):
        try:
            msg = store.deserialize_cdr(raw.data, raw.msgtype)
        except Exception as exc:
            reader.report.skipped.append(f"{raw.topic} @ {raw.log_time}: undecodable message ({exc})")
            continue
        yield raw, sync.add(slot_of[raw.topic], _stamp(msg), (msg, raw.log_time)), sync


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
            n, last = 0, None
            for _, sets, sync in stereo_sets(reader, settings):
                n, last = n + len(sets), sync
            dropped = last.stats.dropped_total if last else 0
            lines.append(f"stereo sets: {n} ({'approximate' if settings.approximate_sync else 'exact'} sync; "
                         f"{dropped} messages left unpaired) from "
                         + ", ".join(f"{k}={v}" for k, v in resolve_topics(reader, settings.topics).items()))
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


def _prepare_frames(reader: BagReader, settings: BagSettings, store, copy_inputs: bool, out: queue.Queue,
                    stop: threading.Event) -> None:
    """Producer: read, deserialise, synchronise and decode, in recording order, into ``out``.

    Items: ("raw", RawMessage) to copy, ("frame", SyncedSet, left, right, camera),
    ("bad", SyncedSet, reason), ("error", exception), ("end",). Runs in a thread so that JPEG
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
        for raw, sets, _ in stereo_sets(reader, settings, store):
            if copy_inputs and not put(("raw", raw)):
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
            progress: bool | None = None, tracker=None, odom_topic: str | None = ODOM_TOPIC) -> dict:
    """Run ``detector`` on every stereo set of ``in_path`` and write ``out_path`` (MCAP rosbag2).

    With ``tracker`` (``pipeline.tracking.TrackingStage``) the detections are tracked: ``Detection3D.id``
    holds the track id of confirmed tracks, markers show it with a velocity arrow, and
    ``/stereo_centernet/tracks`` carries every confirmed track; poses come from ``odom_topic``
    (nav_msgs/Odometry) when the bag has it (the latest at or before each image, at most 0.2 s
    old; without one the tracker works in the camera frame).

    Returns a summary dict: frames, seconds, frames_per_s, pipeline_s, detections, bad_frames,
    skipped (damage report), recovered, interrupted, out (and tracks, odometry with a tracker).
    """
    from tqdm import tqdm

    reader = BagReader(in_path)  # fails before anything is written
    if tracker is not None and odom_topic and odom_topic in reader.topics:
        odometry_poses(reader, odom_topic, jazzy_typestore(), tracker)
    slots = resolve_topics(reader, settings.topics)
    store = jazzy_typestore()
    f = RosbagsFactory(store)
    writer = AtomicBagWriter(out_path, store)
    expected = reader.topics[slots["left_image"]].count
    bar = tqdm(total=expected, unit="frame", disable=(not sys.stderr.isatty()) if progress is None else not progress)
    summary = {"frames": 0, "detections": 0, "bad_frames": 0, "pipeline_s": 0.0, "interrupted": False}
    items: queue.Queue = queue.Queue(maxsize=8)
    stop = threading.Event()
    producer = threading.Thread(target=_prepare_frames, args=(reader, settings, store, copy_inputs, items, stop),
                                name="bag_reader", daemon=True)
    t0 = time.perf_counter()
    try:
        with _StopFlag() as flag:
            producer.start()
            while True:
                if flag.stop:
                    summary["interrupted"] = True
                    break
                try:
                    item = items.get(timeout=0.1)
                except queue.Empty:
                    continue
                kind = item[0]
                if kind == "end":
                    break
                if kind == "error":
                    raise item[1]
                if kind == "raw":
                    raw = item[1]
                    ti = reader.topics[raw.topic]
                    writer.write_raw(raw.topic, raw.msgtype, raw.log_time, raw.data, ti.msgdef, ti.rihs01)
                    continue
                st = item[1]
                if kind == "bad":
                    summary["bad_frames"] += 1
                    reader.report.skipped.append(f"frame @ {st.stamp}: {item[2]}")
                    continue
                left, right, camera = item[2:]
                li, t_log = st.msgs["left_image"]
                tp = time.perf_counter()
                objects = detector.detect(left, right, camera)
                summary["pipeline_s"] += time.perf_counter() - tp
                header = li.header
                ids = tracks = None
                if tracker is not None:
                    summary["odometry"] = summary.get("odometry", 0) + (tracker.pose_at(st.stamp) is not None)
                    ids, tracks, state = tracker.step(objects, st.stamp)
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
    except BaseException:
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
                   skipped=list(reader.report.skipped), recovered=reader.report.recovered)
    return summary


# ---- replay -----------------------------------------------------------------------------------
def replay(path: str, rate: float = 1.0, loop: bool = False, start_s: float = 0.0, clock: bool = False,
           remap: dict[str, str] | None = None, topics: list[str] | None = None, wait_subscribers: float = 0.0,
           log=print) -> dict[str, int]:
    """Publish the recording's messages (raw CDR) through rclpy with the recorded timing / ``rate``.
    Returns messages published per (output) topic."""
    import importlib

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    if rate <= 0:
        raise BagError(f"--rate must be > 0, got {rate}")
    remap = remap or {}
    reader = BagReader(path)
    if not reader.topics:
        raise BagError(f"{path}: the recording is empty")
    chosen = [t for t in reader.topics if topics is None or t in topics]
    rclpy.init()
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
            deadline = time.monotonic() + wait_subscribers
            while time.monotonic() < deadline and not all(p.get_subscription_count() for p in pubs.values()):
                time.sleep(0.05)
            time.sleep(0.5)  # let discovery settle on the subscriber side too
        first = None
        while True:
            wall0 = None
            for raw in reader.messages(topics=chosen):
                first = raw.log_time if first is None else first
                t_rel = (raw.log_time - first) / 1e9
                if t_rel < start_s:
                    continue
                if wall0 is None:
                    wall0 = time.monotonic() - (t_rel - start_s) / rate
                delay = wall0 + (t_rel - start_s) / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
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
    p.add_argument("--no-copy-inputs", action="store_true", help="do not copy the input topics")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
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
    p.add_argument("--rate", type=float, default=10.0, help="frames per second of the recording")
    p.add_argument("--sequence", action="store_true",
                   help="one temporally coherent drive (sc_ros/data/sequence.py) with /odom (nav_msgs/Odometry)")


def _detector(args, settings: BagSettings):
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    opts = dict(settings.detector_options or {})
    ckpt = args.checkpoint or opts.pop("model_path", "") or str(default_model_path())
    opts.pop("model_path", None)
    opts.pop("class_names", None)
    device = args.device or opts.pop("device", "cpu")
    opts.pop("device", None)
    return StereoDetector(ckpt, device=device, **opts)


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
                        tracker=tracker, odom_topic=args.odom_topic)
            print(f"processed {s['frames']} frames in {s['seconds']:.1f} s ({s['frames_per_s']:.2f} frames/s), "
                  f"{s['detections'] / max(1, s['frames']):.2f} detections per frame -> {s['out']}")
            if s["skipped"]:
                print("skipped: " + "; ".join(s["skipped"]), file=sys.stderr)
            if args.json:
                Path(args.json).write_text(json.dumps(s, indent=2) + "\n")
            if s["interrupted"]:
                print("interrupted: the output holds everything processed so far", file=sys.stderr)
                return 130
            return 0
        if args.bag_command == "replay":
            remap = {}
            for r in args.remap:
                if ":=" not in r:
                    raise BagError(f"--remap {r!r}: expected FROM:=TO")
                a, b = r.split(":=", 1)
                remap[_abs(a)] = _abs(b)
            counts = replay(args.bag, args.rate, args.loop, args.start, args.clock, remap,
                            wait_subscribers=args.wait_subscribers)
            print("published: " + ", ".join(f"{t}={n}" for t, n in sorted(counts.items())))
            return 0
        if args.bag_command == "make-demo":
            from sc_ros.bag.demo_recording import make_demo

            out = make_demo(args.output, args.frames, args.seed, compressed=args.compressed,
                            width=args.width, height=args.height, rate_hz=args.rate, sequence=args.sequence)
            print(f"wrote {args.frames} stereo frames to {out}")
            return 0
    except BagError as exc:
        print(f"sc-ros bag: error: {exc}", file=sys.stderr)
        return 2
    return 2
