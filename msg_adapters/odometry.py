"""nav_msgs/Odometry <-> the rig's camera pose (4x4 camera-to-world) for the tracker.

The tracker needs the pose of the left rectified camera (optical axes: x right, y down, z
forward) in a fixed world frame. An Odometry message gives the pose of its ``child_frame_id`` in
``header.frame_id``. Without tf (no tf2 wheels here) the child frame is taken to be rigidly
aligned with the camera: either the camera's optical frame itself (``child_axes="optical"``) or a
REP 103 body frame (x forward, y left, z up) at the camera (``child_axes="body"``, the usual
``base_link``-style child), whose axes map to optical ones by ``OPTICAL_FROM_BODY``. A lever arm
between the child frame's origin and the camera is ignored (it only matters while turning).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from msg_adapters.errors import AdapterError
from msg_adapters.factory import MessageFactory, RclpyFactory

# p_optical = OPTICAL_FROM_BODY @ p_body (x_opt = -y_body, y_opt = -z_body, z_opt = x_body)
OPTICAL_FROM_BODY = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
CHILD_AXES = ("body", "optical")


def _quat_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    n = x * x + y * y + z * z + w * w
    if not np.isfinite(n) or n < 1e-12:
        raise AdapterError("pose.pose.orientation", f"not a rotation quaternion ({x}, {y}, {z}, {w})")
    s = 2.0 / n
    return np.array([[1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
                     [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
                     [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)]])


def _matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    return np.array(q)


def camera_pose_from_odometry(msg: Any, child_axes: str = "body") -> np.ndarray:
    """Camera-to-world 4x4 from an Odometry message (module docstring); the world frame is the
    odometry frame with optical axes (only poses relative to each other matter to the tracker)."""
    if child_axes not in CHILD_AXES:
        raise ValueError(f"child_axes must be one of {CHILD_AXES}, got {child_axes!r}")
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    t = np.array([p.x, p.y, p.z], np.float64)
    if not np.isfinite(t).all():
        raise AdapterError("pose.pose.position", "NaN or inf")
    R = _quat_to_matrix(o.x, o.y, o.z, o.w)
    T = np.eye(4)
    if child_axes == "body":
        C = OPTICAL_FROM_BODY
        T[:3, :3] = C @ R @ C.T
        T[:3, 3] = C @ t
    else:
        T[:3, :3], T[:3, 3] = R, t
    return T


def to_odometry(camera_pose: np.ndarray, header: Any, child_frame_id: str, child_axes: str = "body",
                velocity: np.ndarray | None = None, factory: MessageFactory | None = None) -> Any:
    """Odometry whose pose is ``camera_pose`` (camera-to-world 4x4, optical axes), written for a
    child frame with ``child_axes``; ``velocity`` (3,) m/s in the child frame's axes goes into
    the twist. The inverse of ``camera_pose_from_odometry``."""
    f = factory or RclpyFactory()
    T = np.asarray(camera_pose, np.float64)
    R, t = T[:3, :3], T[:3, 3]
    if child_axes == "body":
        C = OPTICAL_FROM_BODY
        R, t = C.T @ R @ C, C.T @ t
    q = _matrix_to_quat(R)
    pose = f.new("geometry_msgs/msg/Pose", position=f.new("geometry_msgs/msg/Point", x=float(t[0]), y=float(t[1]),
                                                          z=float(t[2])),
                 orientation=f.new("geometry_msgs/msg/Quaternion", x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                   w=float(q[3])))
    v = np.zeros(3) if velocity is None else np.asarray(velocity, float)
    twist = f.new("geometry_msgs/msg/Twist", linear=f.new("geometry_msgs/msg/Vector3", x=float(v[0]), y=float(v[1]),
                                                          z=float(v[2])))
    return f.new("nav_msgs/msg/Odometry", header=header, child_frame_id=child_frame_id,
                 pose=f.new("geometry_msgs/msg/PoseWithCovariance", pose=pose),
                 twist=f.new("geometry_msgs/msg/TwistWithCovariance", twist=twist))
