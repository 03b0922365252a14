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

**Rows** (``min_row_overlap``, not in the paper). The column reading assumes that a nearer
object covering an object's columns covers its rows too. It does not for a far object seen over a
near one: a pedestrian at 50 m stands at the horizon, over the bonnet of a car at 9 m whose box
spans the same columns but only the pedestrian's feet rows. With ``min_row_overlap`` = r > 0 a
nearer object hides another only where its left box covers at least r of that object's box
height in rows; otherwise it neither paints the other's depth line nor flags it (the alignment's
pixel mask still drops the pixels it covers). 0 = the paper's columns only. The detector uses 0.3
(``occlusion_min_row_overlap``), measured on the tuning sets (300 KITTI-rig frames each of seeds
559 / 561, stage-10 model, session 23), against 0: Car AP_3D@0.7 55.22 -> 55.29 / 50.30 -> 51.73,
Pedestrian AP_3D@0.5 22.03 -> 22.36 / 19.11 -> 19.51, Cyclist 17.84 -> 19.49 / 16.06 -> 16.05 (0.5:
Car 55.28 / 52.06, Pedestrian 21.82 / 19.48; 0.7: 55.31 / 52.26, 21.63 / 19.35); on 100 of those
frames 9 of the 15 unrefined moderate pedestrians had been flagged by such a car.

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
    c1, c2 = _columns(boxes, width)
    painters = np.where(np.isfinite(z) & (c2 >= c1))[0]
    return _painted(c1, c2, z, painters, np.arange(int(width))[None, :])[0]


def _painted(c1: np.ndarray, c2: np.ndarray, z: np.ndarray, painters: np.ndarray, cols: np.ndarray,
             allowed: np.ndarray | None = None) -> np.ndarray:
    """The depth line (metres, 0 = nothing painted) at integer columns ``cols`` (Q, K), one row
    per query: the objects ``painters`` (indices, in painting order) of columns ``[c1, c2]`` and
    depth ``z`` paint it by the paper's rule (module doc, step 1). ``allowed`` (Q, N) bool: object
    ``j`` paints query row ``q`` (default: every painter paints every row)."""
    line = np.zeros(cols.shape)
    for j in painters:
        cov = (cols >= c1[j]) & (cols <= c2[j])
        if allowed is not None:
            cov &= allowed[:, j][:, None]
        empty = cov & (line == 0)
        nearer = cov & ~empty & (z[j] < line)
        line[nearer] = 0.5 * (z[j] + line[nearer])
        line[empty] = z[j]
    return line


def screen_occlusion(box_left: np.ndarray, depth: np.ndarray, width: int,
                     occluders: np.ndarray | None = None, twins: np.ndarray | None = None,
                     min_row_overlap: float = 0.0) -> np.ndarray:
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
    paper, whose detector gives one class per object).

    ``min_row_overlap`` (0..1): a painter ``j`` hides ``i`` only if their boxes share at least this
    fraction of ``i``'s box height in rows (module doc, "Rows"; 0 = the paper)."""
    boxes = np.asarray(box_left, dtype=np.float64).reshape(-1, 4)
    z = np.asarray(depth, dtype=np.float64).reshape(-1)
    n = len(z)
    if len(boxes) != n:
        raise ValueError(f"depth: expected {len(boxes)} values, got {n}")
    paint = np.ones(n, bool) if occluders is None else np.asarray(occluders, dtype=bool).reshape(-1)
    if len(paint) != n:
        raise ValueError(f"occluders: expected {n} flags, got {len(paint)}")
    if not 0.0 <= float(min_row_overlap) <= 1.0:
        raise ValueError(f"min_row_overlap must be in 0..1, got {min_row_overlap!r}")
    # allowed[i, j]: painter j takes part in object i's depth line
    allowed = np.repeat(paint[None, :], n, axis=0)
    if twins is not None:
        allowed &= ~np.asarray(twins, dtype=bool).reshape(n, n)
    if min_row_overlap > 0:
        with np.errstate(invalid="ignore"):
            rows = (np.minimum(boxes[:, None, 3], boxes[None, :, 3])
                    - np.maximum(boxes[:, None, 1], boxes[None, :, 1]))
            allowed &= rows >= min_row_overlap * np.abs(boxes[:, 3] - boxes[:, 1])[:, None]
    c1, c2 = _columns(boxes, width)
    ok = np.isfinite(z) & (c2 >= c1)
    ends = np.stack([np.clip(c1, 0, width - 1), np.clip(c2, 0, width - 1)], axis=1)
    # each object's own depth line at its two boundary columns (2N columns instead of N lines)
    lz = _painted(c1, c2, z, np.where(paint & ok)[0], ends, allowed)
    with np.errstate(invalid="ignore"):
        # 0 = nothing painted there: only possible at the columns of an object that does not
        # paint (``occluders``), or whose own line holds no painter there (twins, rows)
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
