"""Tracker cost per frame (sc_ros/track), one thread.

- ``track.ms_per_frame_50_objects``: ``Tracker.update`` on a steady scene of 50 objects (30 cars,
  15 pedestrians, 5 cyclists, 15-70 m ahead, traffic moving with the rig at its 10 m/s within
  +-0.4 m/s, so every object stays in front of the camera for the whole run; 0.1-0.3 m position
  noise, 10 Hz,
  with ego poses and the camera matrix, each detection with its left-image box: the node's path),
  median over 200 frames after 20 frames of warm-up (all tracks confirmed, every detection
  matched). Baseline: the same frames at 10 objects (how the
  cost grows with the number of objects).
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

from bench.common import record, write_results
from sc_ros.geometry.object3d import Object3D
from sc_ros.track import Tracker

CLASSES = ["Car"] * 30 + ["Pedestrian"] * 15 + ["Cyclist"] * 5
DIMS = {"Car": (1.5, 1.6, 3.9), "Pedestrian": (1.7, 0.6, 0.8), "Cyclist": (1.7, 0.6, 1.8)}
P_LEFT = np.array([[721.5, 0.0, 609.6, 0.0], [0.0, 721.5, 172.9, 0.0], [0.0, 0.0, 1.0, 0.0]])   # KITTI's P2


def _box(c: str, x: float, z: float) -> np.ndarray:
    """Left-image box (x1, y1, x2, y2) px of an object of class ``c`` standing at (x, 1.6, z) m."""
    h, w, _ = DIMS[c]
    f, cx, cy = P_LEFT[0, 0], P_LEFT[0, 2], P_LEFT[1, 2]
    return np.array([cx + f * (x - w / 2) / z, cy + f * (1.6 - h) / z, cx + f * (x + w / 2) / z, cy + f * 1.6 / z])


def _scene(n: int, rng: np.random.Generator):
    cls = CLASSES[:n] if n <= len(CLASSES) else CLASSES * (n // len(CLASSES) + 1)
    cls = cls[:n]
    # objects on a 5 m grid (no two within the gate of each other), 15-70 m ahead, moving with the
    # rig (10 m/s along z) within +-0.4 m/s: over 22 s none comes closer than 6 m or passes it
    # (before 2026-12-22 they stood still and were all behind the camera after 6 s, which only a
    # tracker without image boxes did not notice)
    cells = rng.choice(12 * 12, size=n, replace=False)
    pos = np.stack([(cells % 12) * 5.0 - 27.5, (cells // 12) * 5.0 + 15.0], axis=1)
    vel = rng.uniform(-0.4, 0.4, (n, 2)) + np.array([0.0, 10.0])
    return cls, pos, vel


def _frames(n: int, n_frames: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    cls, pos, vel = _scene(n, rng)
    out = []
    for k in range(n_frames):
        t = 0.1 * k
        T = np.eye(4)
        T[2, 3] = 1.0 * k                                   # the rig drives 10 m/s
        p = pos + vel * t
        dets = [Object3D(cls=c, score=0.8, dims=DIMS[c], location=(x + rng.normal(0, 0.1), 1.6,
                                                                     z - T[2, 3] + rng.normal(0, 0.3)),
                         rotation_y=0.3, box_left=_box(c, x, z - T[2, 3])) for c, (x, z) in zip(cls, p)]
        out.append((t, T, dets))
    return out


def _per_frame_ms(n: int, warmup: int = 20, frames: int = 200) -> tuple[float, int]:
    data = _frames(n, warmup + frames)
    tr = Tracker()
    times = []
    published = 0
    for k, (t, T, dets) in enumerate(data):
        t0 = time.perf_counter()
        out = tr.update(dets, t, T, P_LEFT)
        dt = time.perf_counter() - t0
        if k >= warmup:
            times.append(dt)
            published = len(out)
    return statistics.median(times) * 1e3, published


def main() -> None:
    try:
        import threadpoolctl

        threadpoolctl.threadpool_limits(1)
    except ImportError:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
    ms50, pub50 = _per_frame_ms(50)
    ms10, pub10 = _per_frame_ms(10)
    write_results("track", [
        record("track.ms_per_frame_50_objects", ms50, "ms", goal=1.0, baseline="track.ms_per_frame_10_objects",
               published_tracks=pub50, frames=200, classes="30 Car, 15 Pedestrian, 5 Cyclist", odometry=True,
               camera_matrix=True),
        record("track.ms_per_frame_10_objects", ms10, "ms", published_tracks=pub10, frames=200),
    ])


if __name__ == "__main__":
    main()
