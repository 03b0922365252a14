"""Occlusion screening: the paper's Algorithm 1 ("3D Object Classification Strategy").

Objects found heavily occluded keep their geometric estimate; the others go on to dense
alignment (which goes wrong on occluded objects: it would match the occluder's pixels).

Reading of the algorithm. The paper's text calls ``y1``/``y2`` "the vertical coordinate of the
upper left corner and the lower right corner of the box", yet sizes ``depth_line`` by the
image width (1280 = the padded input width) and walks it from ``y1`` to ``y2``. Only the
horizontal reading is consistent and does the job: an occluder in a driving scene hides an
object by covering its image *columns* (cars stand on the same ground, so their rows
overlap anyway), and a vertical line of 1280 entries would not even fit the 384-row image.
So here ``depth_line`` has one entry per image column, and each object spans the columns
``[x1, x2]`` of its left 2D box:

1. Painting, objects in the given order: for each column ``j`` of the object, an empty entry
   takes the object's depth ``z``; an entry holding a larger depth (a farther object) is
   replaced by ``(z + entry) / 2``, the paper's rule (it keeps the entry above ``z``, so the
   nearer object is never flagged by it, while a farther one still sees a nearer value).
2. Judging: an object whose **both** boundary columns ``x1`` and ``x2`` hold a depth smaller
   than its own is occluded (something nearer covers it at both ends); otherwise it is
   visible (fully visible or occluded on one side only, which dense alignment tolerates
   because it samples between the boundary keypoints).

Columns are integer pixel indices: ``x1``/``x2`` are rounded and clipped to the image.
``z`` is the object's depth in metres (its location z). The paper writes ``depth_line[j] = z``
for an empty entry and compares with ``<``; ties (equal depths) are therefore visible.
"""

from __future__ import annotations

import numpy as np


def depth_line(box_left: np.ndarray, depth: np.ndarray, width: int) -> np.ndarray:
    """The painted column depth line (width,) in metres (0 = no object) for boxes (N, 4) in
    left-image pixels and depths (N,) in metres, painted in the given order."""
    boxes = np.asarray(box_left, dtype=np.float64).reshape(-1, 4)
    z = np.asarray(depth, dtype=np.float64).reshape(-1)
    if len(z) != len(boxes):
        raise ValueError(f"depth: expected {len(boxes)} values, got {len(z)}")
    line = np.zeros(int(width))
    c1, c2 = _columns(boxes, width)
    for i in range(len(z)):
        if not np.isfinite(z[i]) or c2[i] < c1[i]:
            continue
        seg = line[c1[i]:c2[i] + 1]                       # a view: painted in place
        empty = seg == 0
        nearer = ~empty & (z[i] < seg)
        seg[nearer] = 0.5 * (z[i] + seg[nearer])
        seg[empty] = z[i]
    return line


def screen_occlusion(box_left: np.ndarray, depth: np.ndarray, width: int,
                     occluders: np.ndarray | None = None, twins: np.ndarray | None = None) -> np.ndarray:
    """Occluded flags (N,) bool for boxes (N, 4) (x1, y1, x2, y2 left-image pixels) at depths
    (N,) metres in an image ``width`` pixels wide (module docstring). Objects with a
    non-finite depth or a box outside the image are reported visible (nothing to judge).

    ``occluders`` (N,) bool: the objects that paint the depth line (default: all). Every object
    is judged, but only these can hide another. The detector paints only its confident
    detections: a low-score detection (often a second, displaced box on the same car) would
    otherwise flag the real object behind it as occluded and keep it from alignment, so a lower
    score threshold, which should only add detections, would degrade the confident ones.

    ``twins`` (N, N) bool: ``twins[i, j]`` = detection ``j`` is another detection of object
    ``i`` (a person reported both as a pedestrian and as a cyclist, with one box): ``j`` does not
    hide ``i`` (object ``i`` is judged on a depth line painted without its twins; not in the
    paper, whose detector gives one class per object)."""
    boxes = np.asarray(box_left, dtype=np.float64).reshape(-1, 4)
    z = np.asarray(depth, dtype=np.float64).reshape(-1)
    if len(z) != len(boxes):
        raise ValueError(f"depth: expected {len(boxes)} values, got {len(z)}")
    paint = np.ones(len(z), bool) if occluders is None else np.asarray(occluders, dtype=bool).reshape(-1)
    if len(paint) != len(z):
        raise ValueError(f"occluders: expected {len(z)} flags, got {len(paint)}")
    line = depth_line(boxes[paint], z[paint], width)
    c1, c2 = _columns(boxes, width)
    ok = np.isfinite(z) & (c2 >= c1)
    c1s, c2s = np.clip(c1, 0, width - 1), np.clip(c2, 0, width - 1)
    lz = np.stack([line[c1s], line[c2s]], 1)                         # the depth line at both ends
    if twins is not None:
        tw = np.asarray(twins, dtype=bool).reshape(len(z), len(z)) & paint[None, :]
        for i in np.where(tw.any(axis=1))[0]:
            own = paint & ~tw[i]
            li = depth_line(boxes[own], z[own], width)
            lz[i] = li[c1s[i]], li[c2s[i]]
    with np.errstate(invalid="ignore"):
        # 0 = nothing painted there: only possible at the columns of an object that does not
        # paint (``occluders``, or whose twins alone painted there); a painting object's own
        # columns always hold a depth
        hidden = (lz > 0) & (lz < z[:, None])
    return ok & hidden[:, 0] & hidden[:, 1]


def _columns(boxes: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    x1 = np.where(np.isfinite(boxes[:, 0]), boxes[:, 0], -1.0)
    x2 = np.where(np.isfinite(boxes[:, 2]), boxes[:, 2], -2.0)
    lo = np.maximum(np.rint(np.minimum(x1, x2)), 0)
    hi = np.minimum(np.rint(np.maximum(x1, x2)), width - 1)
    bad = ~(np.isfinite(boxes[:, 0]) & np.isfinite(boxes[:, 2]))
    lo = np.where(bad, 1, lo).astype(np.int64)
    hi = np.where(bad, 0, hi).astype(np.int64)
    return lo, hi
