"""Helpers for the node tests: a node process, a client node in the test process, frames.

The node always runs in its own process (real DDS on localhost, unique domain). The
``fault`` flavour runs the real node with the real StereoDetector, which additionally
raises inside ``detect`` for frames carrying a marker pixel, to test that a frame that
throws inside the pipeline is survived (fault injection, not a stand-in detector).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from executables import find_executable

from sc_ros.node.ros_env import localhost_env

ROOT = Path(__file__).resolve().parent.parent
MARKER = (13, 37, 42)  # top-left pixel value that makes the fault-injecting detector raise


def make_checkpoint(path: Path, width: int = 256, height: int = 96, seed: int = 0) -> Path:
    """A random-initialised checkpoint (3 classes) at a small input size. Its box heads are
    constant (12 x 12 px left boxes, the right box 4 px to the left), so every top-K detection
    passes the solver's measurement checks (random box heads give degenerate boxes, which
    the detector drops)."""
    import math

    import torch

    from sc_ros.model.checkpoint import save_checkpoint
    from sc_ros.model.config import ModelConfig
    from sc_ros.model.network import StereoCenterNet

    torch.manual_seed(seed)
    cfg = ModelConfig(class_names=("Car", "Pedestrian", "Cyclist"), input_width=width, input_height=height)
    net = StereoCenterNet(cfg)
    with torch.no_grad():
        for name, bias in (("wh", (3.0, 3.0)), ("lr", (-1.0, 0.0)), ("wr", (-math.log(3.0),))):  # cells
            conv = net.heads.out[name]
            conv.weight.zero_()
            conv.bias.copy_(torch.tensor(bias))
    return save_checkpoint(path, net, cfg)


class NodeProcess:
    """``stereo_centernet_node`` (or the lifecycle / fault flavour) in a child process."""

    def __init__(self, env: dict, params: dict, flavour: str = "plain", extra_args: list[str] | None = None):
        if flavour == "plain":
            cmd = [find_executable("stereo_centernet_node", env)]
        elif flavour == "lifecycle":
            cmd = [find_executable("stereo_centernet_lifecycle_node", env)]
        else:
            cmd = [sys.executable, str(Path(__file__).resolve().parent / "node_fault_injection.py")]
        cmd += ["--ros-args"] + [a for k, v in params.items() for a in ("-p", f"{k}:={_ros_value(v)}")]
        cmd += extra_args or []
        # Output goes to a file, not a pipe: a full pipe would block the node.
        self.out = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.out, stderr=subprocess.STDOUT, text=True, cwd=ROOT)

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.output()

    def output(self) -> str:
        self.out.flush()
        self.out.seek(0)
        return self.out.read()


def _ros_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ",".join(str(x) for x in v) + "]"
    return str(v)


def node_env() -> dict:
    env = localhost_env()
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


class Client:
    """A test-side rclpy node: publishes stereo frames, collects outputs, calls services."""

    def __init__(self, env: dict, ns: str = "", visual: bool = True):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image
        from vision_msgs.msg import Detection3DArray, LabelInfo

        for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE",
                  "FASTDDS_DEFAULT_PROFILES_FILE", "RMW_IMPLEMENTATION"):
            if k in env:
                os.environ[k] = env[k]
            elif k.endswith("PROFILES_FILE"):
                os.environ.pop(k, None)  # a profile left by an earlier client would not match this env
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("sc_ros_test_client", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = {
            "left_image": self.node.create_publisher(Image, "left/image_rect", qos),
            "right_image": self.node.create_publisher(Image, "right/image_rect", qos),
            "left_info": self.node.create_publisher(CameraInfo, "left/camera_info", qos),
            "right_info": self.node.create_publisher(CameraInfo, "right/camera_info", qos),
        }
        self.det3d, self.det2d, self.markers, self.diags, self.label_info = [], [], [], [], []
        self.det3d_times = []
        self.tracks = []
        self.node.create_subscription(Detection3DArray, "detections_3d", self._on_det3d, 50)
        if visual:
            self.subscribe_visual(tracks=False)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: self.diags.append(m), 50)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(LabelInfo, "label_info", lambda m: self.label_info.append(m), latched)

    def subscribe_visual(self, tracks: bool = True) -> None:
        """Subscribe to the outputs the node builds only while subscribed: ``~/detections_2d``,
        ``~/markers`` and (``tracks``) ``~/tracks``."""
        from vision_msgs.msg import Detection2DArray
        from visualization_msgs.msg import MarkerArray

        self.node.create_subscription(Detection2DArray, "stereo_centernet/detections_2d",
                                      lambda m: self.det2d.append(m), 50)
        self.node.create_subscription(MarkerArray, "stereo_centernet/markers", lambda m: self.markers.append(m), 50)
        if tracks:
            self.node.create_subscription(MarkerArray, "stereo_centernet/tracks", lambda m: self.tracks.append(m), 50)

    def _on_det3d(self, m) -> None:
        self.det3d.append(m)
        self.det3d_times.append(time.time_ns())

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)

    def spin_until(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.ex.spin_once(timeout_sec=0.02)
        return cond()

    def wait_connected(self, timeout: float = 30.0) -> bool:
        """Every input topic has a subscriber, a reliable publisher's subscriber is reliable too
        (the node, input_reliability auto, re-subscribes reliable once it sees reliable
        publishers, and a one-shot message sent before that swap would be lost), and each of
        the client's writers has matched every reader the graph shows."""
        from rclpy.qos import ReliabilityPolicy

        def ready() -> bool:
            for p in self.pub.values():
                subs = self.node.get_subscriptions_info_by_topic(p.topic_name)
                if not subs:
                    return False
                if p.qos_profile.reliability == ReliabilityPolicy.RELIABLE and any(
                        s.qos_profile.reliability != ReliabilityPolicy.RELIABLE for s in subs):
                    return False
                # The graph shows a reader before this writer has matched it (discovery lags under
                # load): a message published in between never reaches it.
                if p.get_subscription_count() < len(subs):
                    return False
            return True

        return self.spin_until(ready, timeout)

    def publish(self, frame: dict) -> None:
        for slot in ("left_info", "right_info", "left_image", "right_image"):
            if frame.get(slot) is not None:
                self.pub[slot].publish(frame[slot])

    def last_diag_values(self) -> dict:
        for arr in reversed(self.diags):
            for st in arr.status:
                if "stereo detector" in st.name:
                    return {kv.key: kv.value for kv in st.values} | {"_level": st.level, "_message": st.message}
        return {}

    def set_params(self, node_name: str, **params):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        cli = self.node.create_client(SetParameters, f"{node_name}/set_parameters")
        assert cli.wait_for_service(timeout_sec=10.0)
        req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in params.items()])
        fut = cli.call_async(req)
        self.spin_until(fut.done, 10.0)
        return fut.result().results

    def lifecycle(self, node_name: str, transition_id: int) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        cli = self.node.create_client(ChangeState, f"{node_name}/change_state")
        assert cli.wait_for_service(timeout_sec=10.0)
        fut = cli.call_async(ChangeState.Request(transition=Transition(id=transition_id)))
        self.spin_until(fut.done, 30.0)
        return bool(fut.result().success)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def stereo_frame(seq: int, width: int = 320, height: int = 96, jitter_ns: int = 0, *, encoding: str = "rgb8",
                 right_size: tuple[int, int] | None = None, camera=None, left_frame: str = "left_optical",
                 info_frame: str | None = None, marker: bool = False, stamp_ns: int | None = None) -> dict:
    """One stereo set of rclpy messages (textured random images, KITTI-like camera scaled)."""
    from sensor_msgs.msg import Image
    from std_msgs.msg import Header

    from msg_adapters.camera_info import camera_infos_from_stereo
    from msg_adapters.image import array_to_image
    from sc_ros.geometry.camera import kitti_like_camera

    cam = camera or kitti_like_camera().scaled(width / 1242, height / 375, width, height)
    rng = np.random.default_rng(seq)
    left = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    rw, rh = right_size or (width, height)
    right = rng.integers(0, 255, (rh, rw, 3), dtype=np.uint8)
    if marker:
        left[0, 0] = MARKER
    t = stamp_ns if stamp_ns is not None else 1_700_000_000_000_000_000 + seq * 100_000_000
    hl, hr = Header(frame_id=left_frame), Header(frame_id="right_optical")
    hl.stamp.sec, hl.stamp.nanosec = divmod(t, 1_000_000_000)
    hr.stamp.sec, hr.stamp.nanosec = divmod(t + jitter_ns, 1_000_000_000)
    li, ri = camera_infos_from_stereo(cam, hl, hr)
    if info_frame is not None:  # a header of its own: the image shares ``hl``
        li.header = Header(stamp=hl.stamp, frame_id=info_frame)
    if encoding == "rgb8":
        limg = array_to_image(left, "rgb8", hl)
    else:
        limg = Image(header=hl, height=height, width=width, encoding=encoding, step=width * 3,
                     data=left.tobytes())
    return {"left_image": limg, "right_image": array_to_image(right, "rgb8", hr), "left_info": li, "right_info": ri}
