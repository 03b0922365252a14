"""sensor_msgs/CameraInfo pair <-> StereoCamera.

A rectified stereo pair is described by the ``P`` (3x4) matrices, not ``K``: for the
right camera ``P[0,3] = -fx * baseline`` (ROS ``Tx``). Both images must share fx, fy and
cy (rectification makes rows correspond) and the image size.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from msg_adapters.errors import AdapterError
from msg_adapters.factory import MessageFactory, RclpyFactory
from sc_ros.geometry.camera import StereoCamera

_RTOL = 1e-6


def _p(msg: Any, side: str) -> np.ndarray:
    p = np.asarray(msg.p, dtype=np.float64)
    if p.size != 12:
        raise AdapterError(f"{side}.p", f"expected 12 values, got {p.size}")
    p = p.reshape(3, 4)
    if not np.all(np.isfinite(p)):
        raise AdapterError(f"{side}.p", "contains NaN or inf")
    if p[0, 0] <= 0 or p[1, 1] <= 0 or p[2, 2] == 0:
        raise AdapterError(f"{side}.p", "not set (fx, fy must be > 0): the pair must be rectified and P filled")
    return p


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= _RTOL * max(1.0, abs(a), abs(b))


def stereo_camera_from_infos(left: Any, right: Any) -> StereoCamera:
    """StereoCamera from a rectified left/right CameraInfo pair; raises AdapterError naming the field."""
    w, h = int(left.width), int(left.height)
    if w == 0 or h == 0:
        raise AdapterError("left.width/height", f"zero image size {w}x{h}")
    if (int(right.width), int(right.height)) != (w, h):
        raise AdapterError("right.width/height",
                           f"left/right size mismatch: {w}x{h} vs {int(right.width)}x{int(right.height)}")
    pl, pr = _p(left, "left"), _p(right, "right")
    for name, i, j in (("fx", 0, 0), ("fy", 1, 1), ("cy", 1, 2)):
        if not _close(pl[i, j], pr[i, j]):
            raise AdapterError(f"right.p[{name}]",
                               f"not rectified: left {name}={pl[i, j]} right {name}={pr[i, j]}")
    baseline = (pl[0, 3] - pr[0, 3]) / pl[0, 0]
    if not np.isfinite(baseline) or baseline <= 0:
        raise AdapterError("right.p[Tx]", f"baseline must be finite and > 0, got {baseline} m "
                                          f"(right P[0,3] should be -fx*baseline)")
    return StereoCamera(P_left=pl, P_right=pr, width=w, height=h)


def camera_infos_from_stereo(camera: StereoCamera, header_left: Any = None, header_right: Any = None,
                             factory: MessageFactory | None = None) -> tuple[Any, Any]:
    """The CameraInfo pair that describes ``camera`` (no distortion; K from P; R identity)."""
    factory = factory or RclpyFactory()
    out = []
    for p, header in ((camera.P_left, header_left), (camera.P_right, header_right)):
        k = p[:, :3].copy()
        fields = dict(width=camera.width, height=camera.height, distortion_model="plumb_bob",
                      d=[0.0] * 5, k=k.reshape(-1), r=np.eye(3).reshape(-1), p=p.reshape(-1).copy())
        if header is not None:
            fields["header"] = header
        out.append(factory.new("sensor_msgs/msg/CameraInfo", **fields))
    return out[0], out[1]


class StereoCameraCache:
    """``stereo_camera_from_infos`` for a stream of CameraInfo pairs: the (validated) camera is
    rebuilt only when the calibration or the image size changes. NaN in P never matches, so a
    bad pair is re-checked (and re-rejected) every time."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._camera: StereoCamera | None = None

    def get(self, left: Any, right: Any) -> StereoCamera:
        key = (tuple(left.p), tuple(right.p), left.width, left.height, right.width, right.height)
        if self._camera is None or self._key != key:
            self._camera, self._key = None, None
            self._camera = stereo_camera_from_infos(left, right)
            self._key = key
        return self._camera
