"""Geometry post-processing speed on a KITTI-size frame (1242 x 375, KITTI P2/P3), 20 objects.

- ``geometry.solver_us_per_object``: ``solve_boxes`` on a frame of 20 objects (cars,
  pedestrians, cyclists at 5..60 m, measurements with 0.5 px noise, the 7 constraints),
  median over 40 frames of the frame time / 20. Baseline: the same objects solved one call
  per object, same run (what batching buys).
- ``geometry.align_ms_per_object``: ``align_boxes`` (SAD, default search: the depth window
  +-15 % of the depth (at least 1 m), widened on edge minima, at most 12 coarse and 7 fine
  hypotheses, the default pixel budget: 250 pixels per object at 20) on
  a 20-car frame, median over 15 runs of the frame time / 20, including the grey conversion
  of the rows in use. The work does not depend on the picture, so the frame is smooth random
  texture. The cars are piled at random, so occluder masking would empty half of them: it is
  off here, every car is aligned (the worst case). Baseline: one call per object.
- ``geometry.postprocess_ms_20_objects``: solver + screening + alignment for the 20-car frame.
"""

from __future__ import annotations

import time

import numpy as np

from bench.common import median_time, record, write_results
from sc_ros.geometry.align import align_boxes
from sc_ros.geometry.box3d import bottom_vertices, box2d_from_corners, corners, ry_to_alpha
from sc_ros.geometry.camera import kitti_like_camera
from sc_ros.geometry.keypoints import perspective_keypoint_index
from sc_ros.geometry.solver import solve_boxes

SIZES = np.array([(1.53, 1.63, 3.88), (1.76, 0.66, 0.84), (1.74, 0.6, 1.76)])


def _frame(cam, rng, n=20, cars_only=False, z_range=(5.0, 60.0)):
    """n boxes inside the image and their noisy measurements."""
    out = []
    while sum(len(o[0]) for o in out) < n:
        k = 10 * n
        z = rng.uniform(*z_range, k)
        x = rng.uniform(-0.6, 0.6, k) * z
        loc = np.stack([x, rng.uniform(1.4, 1.8, k), z], axis=-1)
        ry = rng.uniform(-np.pi, np.pi, k)
        dims = SIZES[np.zeros(k, int) if cars_only else rng.integers(0, 3, k)]
        c = corners(dims, loc, ry)
        bl = box2d_from_corners(cam.project_left(c), cam.width, cam.height, clip=False)
        br = box2d_from_corners(cam.project_right(c), cam.width, cam.height, clip=False)
        keep = (bl[:, 0] > 2) & (bl[:, 2] < cam.width - 3) & (bl[:, 1] > 2) & (bl[:, 3] < cam.height - 3) & \
            (br[:, 0] > 2) & (br[:, 2] < cam.width - 3)
        out.append((loc[keep], ry[keep], dims[keep], bl[keep], br[keep]))
    loc, ry, dims, bl, br = (np.concatenate(a)[:n] for a in zip(*out))
    alpha = ry_to_alpha(ry, loc[:, 0], loc[:, 2])
    kp = perspective_keypoint_index(alpha)
    up = cam.project_left(bottom_vertices(dims, loc, ry))[np.arange(n), kp, 0]
    e = rng.normal(0.0, 0.5, (n, 7))
    bl = bl + e[:, :4]
    br = br.copy()
    br[:, 0] += e[:, 4]
    br[:, 2] += e[:, 5]
    return loc, ry, dims, bl, br, up + e[:, 6], alpha


def _texture(rng, h, w):
    img = rng.random((h // 4 + 2, w // 4 + 2))
    img = np.kron(img, np.ones((4, 4)))[:h, :w]          # 4 px blobs, then a box blur
    img = (img + np.roll(img, 1, 0) + np.roll(img, 1, 1) + np.roll(img, (1, 1), (0, 1))) / 4
    return np.repeat((img * 255).astype(np.uint8)[..., None], 3, axis=-1)


def main() -> None:
    cam = kitti_like_camera()
    rng = np.random.default_rng(0)
    n = 20

    frames = [_frame(cam, rng, n) for _ in range(40)]
    times, iters = [], []
    for _loc, _ry, dims, bl, br, up, alpha in frames:
        solve_boxes(cam, bl, br, up, dims, alpha)            # warm-up
        t0 = time.perf_counter()
        res = solve_boxes(cam, bl, br, up, dims, alpha)
        times.append(time.perf_counter() - t0)
        iters.append(int(res.iterations.max()))
    solver_us = float(np.median(times)) / n * 1e6
    one = []
    for _loc, _ry, dims, bl, br, up, alpha in frames[:10]:
        t0 = time.perf_counter()
        for i in range(n):
            solve_boxes(cam, bl[i:i + 1], br[i:i + 1], up[i:i + 1], dims[i:i + 1], alpha[i:i + 1])
        one.append(time.perf_counter() - t0)
    solver_one_us = float(np.median(one)) / n * 1e6

    loc, ry, dims, bl, br, up, alpha = _frame(cam, rng, n, cars_only=True, z_range=(8.0, 50.0))
    left = _texture(rng, cam.height, cam.width)
    right = _texture(rng, cam.height, cam.width)
    loc0 = loc.copy()
    loc0[:, 2] += rng.uniform(-2, 2, n)
    kw = dict(screen=False, mask_occluders=False)
    align_s = median_time(lambda: align_boxes(cam, left, right, dims, loc0, ry, **kw), repeats=15)
    align_one_s = median_time(lambda: [align_boxes(cam, left, right, dims[i:i + 1], loc0[i:i + 1], ry[i:i + 1],
                                                   **kw) for i in range(n)], repeats=5)
    res = align_boxes(cam, left, right, dims, loc0, ry, **kw)

    def post():
        s = solve_boxes(cam, bl, br, up, dims, alpha)
        align_boxes(cam, left, right, dims, s.location, s.rotation_y, box_left=bl, box_right=br, u_p=up,
                    screen=True, mask_occluders=False)

    post_s = median_time(post, repeats=15)
    records = [
        record("geometry.solver_us_per_object", solver_us, "us", goal=100, better="lower",
               baseline="one solve_boxes call per object", baseline_us_per_object=solver_one_us,
               speedup=solver_one_us / solver_us, objects_per_frame=n, frames=len(frames),
               median_max_iterations=float(np.median(iters))),
        record("geometry.align_ms_per_object", align_s / n * 1e3, "ms", goal=0.5, better="lower",
               baseline="one align_boxes call per object", baseline_ms_per_object=align_one_s / n * 1e3,
               speedup=align_one_s / align_s, objects_per_frame=n, image="1242x375",
               median_pixels_per_object=float(np.median(res.n_pixels))),
        record("geometry.postprocess_ms_20_objects", post_s * 1e3, "ms", goal=10, better="lower",
               what="solve_boxes + screening + align_boxes (with re-solve) for 20 cars"),
    ]
    write_results("geometry", records)


if __name__ == "__main__":
    main()
