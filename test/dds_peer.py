"""A publisher or subscriber process for the real-DDS tests and the DDS latency benchmark.

  python test/dds_peer.py pub --count N --period S
  python test/dds_peer.py sub --count N --timeout S   (prints one JSON line, exit 0 on success)

The publisher sends a deterministic 1280x384 rgb8 Image (stamp = send time) and a
Detection3DArray with the same header; the subscriber checks every byte and reports
per-image latency (receive time - stamp, same machine clock).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from vision_msgs.msg import Detection3DArray  # noqa: E402

from msg_adapters.detections import from_detection3d_array, to_detection3d_array  # noqa: E402
from msg_adapters.image import array_to_image, image_to_array  # noqa: E402
from sc_ros.geometry.object3d import Object3D  # noqa: E402

W, H = 1280, 384


def pattern(seq: int) -> np.ndarray:
    rng = np.random.default_rng(seq)
    return rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)


def objects(seq: int) -> list[Object3D]:
    return [Object3D(cls="Car", score=0.5 + 0.01 * (seq % 10), dims=[1.5, 1.6, 3.9],
                     location=[1.0, 1.6, 10.0 + seq], rotation_y=0.25)]


def _qos() -> QoSProfile:
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def run_pub(args) -> int:
    node = rclpy.create_node("dds_peer_pub")
    pub_img = node.create_publisher(Image, "peer/image", _qos())
    pub_det = node.create_publisher(Detection3DArray, "peer/detections", _qos())
    deadline = time.monotonic() + args.max_seconds
    while pub_img.get_subscription_count() == 0 or pub_det.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            return 3
        time.sleep(0.05)
    time.sleep(0.3)  # let discovery settle on both endpoints
    images = [pattern(i % 4) for i in range(4)]
    for seq in range(args.count):
        msg = array_to_image(images[seq % 4], "rgb8")
        msg.header.frame_id = f"seq{seq}"
        now = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
        pub_img.publish(msg)
        pub_det.publish(to_detection3d_array(objects(seq), msg.header))
        time.sleep(args.period)
    time.sleep(1.0)
    node.destroy_node()
    return 0


def run_sub(args) -> int:
    node = rclpy.create_node("dds_peer_sub")
    images = [pattern(i % 4) for i in range(4)]
    latencies, bad, dets = [], [], {}

    def on_image(msg: Image) -> None:
        recv = time.time_ns()
        seq = int(msg.header.frame_id[3:])
        if not np.array_equal(image_to_array(msg), images[seq % 4]):
            bad.append(seq)
        latencies.append((recv - (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)) / 1e6)

    def on_det(msg: Detection3DArray) -> None:
        seq = int(msg.header.frame_id[3:])
        obj = from_detection3d_array(msg)[0]
        dets[seq] = bool(np.allclose(obj.location, objects(seq)[0].location) and obj.cls == "Car")

    node.create_subscription(Image, "peer/image", on_image, _qos())
    node.create_subscription(Detection3DArray, "peer/detections", on_det, _qos())
    hashes = {}
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline and (len(latencies) < args.count or len(dets) < args.count):
        ex.spin_once(timeout_sec=0.05)
        if not hashes:
            for info in node.get_publishers_info_by_topic("peer/detections"):
                hashes["Detection3DArray"] = str(info.topic_type_hash)
    print(json.dumps({"received": len(latencies), "bad": bad, "detections_ok": sum(dets.values()),
                      "detections": len(dets), "latency_ms": latencies, "type_hashes": hashes}))
    node.destroy_node()
    return 0 if len(latencies) >= args.count and not bad and all(dets.values()) else 1


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("role", choices=["pub", "sub"])
    p.add_argument("--count", type=int, default=5)
    p.add_argument("--period", type=float, default=0.1)
    p.add_argument("--timeout", type=float, default=30.0)
    p.add_argument("--max-seconds", type=float, default=30.0)
    args = p.parse_args()
    rclpy.init()
    try:
        return run_pub(args) if args.role == "pub" else run_sub(args)
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
