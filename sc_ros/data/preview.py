"""Label previews: projected 3D boxes and occlusion/truncation drawn on images, in a grid."""

from __future__ import annotations

import cv2
import numpy as np

from sc_ros.data.kitti_label import KittiLabel
from sc_ros.data.sample import StereoSample
from sc_ros.geometry.box3d import EDGES, box2d_from_box3d, corners

# RGB colours per class; occlusion level shown as "o<level>".
CLASS_COLOURS = {"Car": (255, 60, 40), "Van": (255, 170, 0), "Pedestrian": (40, 220, 60), "Cyclist": (40, 160, 255),
                 "Misc": (200, 80, 255), "DontCare": (150, 150, 150)}


def draw_labels(sample: StereoSample, side: str = "left", thickness: int = 1) -> np.ndarray:
    """The ``side`` image with each label's projected 3D box (the 12 edges; the 4 bottom edges
    brighter), its 2D box corners, and a tag ``Class o<occluded> t<truncated>``. DontCare
    regions are drawn as grey rectangles."""
    img = np.ascontiguousarray((sample.left if side == "left" else sample.right).copy())
    cam = sample.camera
    for lab in sample.labels:
        col = CLASS_COLOURS.get(lab.type, (255, 255, 255))
        if lab.type == "DontCare" or not np.all(lab.dims > 0):
            x1, y1, x2, y2 = np.round(lab.bbox).astype(int)
            cv2.rectangle(img, (x1, y1), (x2, y2), col, 1, cv2.LINE_AA)
            continue
        c = corners(lab.dims[None], lab.location[None], np.array([lab.rotation_y]))
        _, ok = box2d_from_box3d(cam, c, side, clip=False)
        if not ok[0] or np.any(cam.camera_depth(c[0], side) < 0.1):
            continue
        uv = cam.project(c[0], side)
        p = np.round(uv * 16).astype(np.int32)
        for k, (i, j) in enumerate(EDGES):
            shade = col if k < 4 else tuple(int(0.6 * v) for v in col)
            cv2.line(img, tuple(p[i]), tuple(p[j]), shade, thickness, cv2.LINE_AA, 4)
        if side == "left":
            x1, y1 = int(round(lab.bbox[0])), int(round(lab.bbox[1]))
            tag = f"{lab.type[:3]} o{lab.occluded} t{lab.truncated:.2f}"
            cv2.putText(img, tag, (x1, max(y1 - 3, 9)), cv2.FONT_HERSHEY_SIMPLEX, 0.35, col, 1, cv2.LINE_AA)
    return img


def preview_grid(samples: list[StereoSample], cols: int = 2, max_width: int = 2400) -> np.ndarray:
    """Left images with their labels drawn, tiled ``cols`` wide (downscaled to ``max_width``)."""
    if not samples:
        raise ValueError("preview: no samples")
    tiles = [draw_labels(s) for s in samples]
    h, w = tiles[0].shape[:2]
    tiles = [t if t.shape[:2] == (h, w) else cv2.resize(t, (w, h)) for t in tiles]
    rows = -(-len(tiles) // cols)
    grid = np.zeros((rows * (h + 4), cols * (w + 4), 3), np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        grid[r * (h + 4):r * (h + 4) + h, c * (w + 4):c * (w + 4) + w] = t
    if grid.shape[1] > max_width:
        f = max_width / grid.shape[1]
        grid = cv2.resize(grid, (max_width, int(round(grid.shape[0] * f))), interpolation=cv2.INTER_AREA)
    return grid


def label_stats(per_image: list[list[KittiLabel]]) -> dict:
    """Class / occlusion / truncation statistics of a dataset's labels (DontCare counted apart)."""
    n = len(per_image)
    out: dict = {"images": n, "classes": {}}
    types = sorted({lab.type for labs in per_image for lab in labs})
    for t in types:
        labs = [lab for labs_ in per_image for lab in labs_ if lab.type == t]
        entry = {"count": len(labs), "per_image": len(labs) / max(n, 1)}
        if t != "DontCare":
            occ = np.array([lab.occluded for lab in labs])
            tr = np.array([lab.truncated for lab in labs])
            entry["occlusion_share"] = [float(np.mean(occ == k)) for k in range(4)]
            entry["truncated_share"] = float(np.mean(tr > 0))
            entry["truncation_mean_of_truncated"] = float(tr[tr > 0].mean()) if np.any(tr > 0) else 0.0
            z = np.array([lab.location[2] for lab in labs])
            entry["depth_quartiles_m"] = [float(q) for q in np.percentile(z, [25, 50, 75])]
            h = np.array([lab.bbox[3] - lab.bbox[1] for lab in labs])
            entry["height_px_median"] = float(np.median(h))
        out["classes"][t] = entry
    return out
