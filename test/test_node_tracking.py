"""Tracking in the node over real DDS: a recorded drive (`bag make-demo --sequence`) is replayed
frame by frame into the lifecycle node with its /odom; the node must keep a car's id."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from node_harness import Client, NodeProcess, node_env

from sc_ros.bag.io import BagReader
from sc_ros.bag.topics import ODOM_TOPIC, PRESETS

SC_ROS = str(Path(sys.executable).parent / "sc-ros")


def _frames(bag: Path) -> list[dict]:
    """The recording's messages grouped per stamp, as rclpy messages (CDR round trip)."""
    import importlib

    from rclpy.serialization import deserialize_message

    def get_message(name: str):
        pkg, _, cls = name.split("/")
        return getattr(importlib.import_module(f"{pkg}.msg"), cls)

    slots = {v: k for k, v in PRESETS["default"].items()} | {ODOM_TOPIC: "odom"}
    frames: dict[int, dict] = {}
    with BagReader(bag) as r:
        for raw in r.messages(topics=list(slots)):
            msg = deserialize_message(raw.data, get_message(raw.msgtype))
            frames.setdefault(raw.log_time, {})[slots[raw.topic]] = msg
    return [frames[t] for t in sorted(frames)]


def test_node_keeps_a_cars_id_across_a_replayed_drive(tmp_path):
    from lifecycle_msgs.msg import Transition
    from visualization_msgs.msg import MarkerArray

    bag = tmp_path / "drive"
    subprocess.run([SC_ROS, "bag", "make-demo", str(bag), "--frames", "5", "--seed", "4", "--sequence",
                    "--width", "621", "--height", "188"], check=True, capture_output=True, timeout=300)
    frames = _frames(bag)
    assert len(frames) == 5 and all(len(f) == 5 for f in frames)
    env = node_env()
    node = NodeProcess(env, dict(odom_topic=ODOM_TOPIC, dense_alignment="none", diagnostics_period=0.5),
                       flavour="lifecycle")
    client = Client(env)
    tracks: list = []
    client.node.create_subscription(MarkerArray, "stereo_centernet/tracks", tracks.append, 50)
    odom_pub = client.node.create_publisher(type(frames[0]["odom"]), ODOM_TOPIC, 50)

    def send(f: dict) -> list[set[str]]:
        n = len(client.det3d)
        odom_pub.publish(f["odom"])
        client.spin(0.2)                                             # odometry first, as a rig sends it
        client.publish(f)
        assert client.spin_until(lambda: len(client.det3d) > n, 180), (n, client.last_diag_values(),
                                                                        node.output()[-3000:])
        return [d.id for d in client.det3d[-1].detections]

    try:
        assert client.spin_until(lambda: "stereo_centernet" in client.node.get_node_names(), 60)
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_CONFIGURE)
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_ACTIVATE)
        assert client.wait_connected(60)
        ids = [send(f) for f in frames[:4]]
        assert all(i == "" for i in ids[0])                          # nothing confirmed on its first frame
        confirmed = [set(i) - {""} for i in ids]
        assert confirmed[1] and confirmed[1] & confirmed[2] & confirmed[3], confirmed
        cls = {d.id: d.results[0].hypothesis.class_id for d in client.det3d[-1].detections}
        assert "Car" in {cls[i] for i in confirmed[1] & confirmed[3]}  # the same car, the same id
        assert client.spin_until(lambda: len(tracks) >= 4, 10)
        assert {str(m.id) for m in tracks[-1].markers if m.ns == "track_ids"} >= confirmed[3]
        # deactivating forgets the tracks: the same frame again after reactivation has no ids, and
        # the tracks confirmed afterwards have new ids (a jump back in time resets the tracker
        # too: test_track.py; the synchroniser's handling of old stamps is the node's own)
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_DEACTIVATE)
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_ACTIVATE)
        assert client.wait_connected(60)
        assert all(i == "" for i in send(frames[3]))
        after = set(send(frames[4])) - {""}
        assert after and not after & set().union(*confirmed)
    finally:
        client.close()
        node.stop()
