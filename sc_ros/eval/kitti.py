"""KITTI object detection metrics as the official devkit computes them (a pure function).

``evaluate(gt, dt, classes)`` takes per-image lists of ``KittiLabel`` (ground truth in the
``label_2`` format, detections in the result format with a score) and returns average
precision in percent for every overlap set, class, metric, recall sampling and difficulty.
No file or terminal I/O happens here (see ``loader``, ``report``, ``cli``).

The rules are those of the official C++ devkit ``evaluate_object.cpp`` (2019 version, 41
recall points), rule for rule. Where the widely used Python port (kitti-object-eval-python,
as in second.pytorch and mmdetection3d ``eval.py``) differs, this module follows the C++
devkit unless stated; every difference is listed here:

1. Ground truth minimum height: the C++ devkit ignores a GT box when ``height < MIN_HEIGHT``;
   the port uses ``height <= MIN_HEIGHT``. **Followed: C++** (a 40.0 px car is Easy).
2. DontCare regions: the C++ devkit removes unassigned detections that overlap a DontCare row
   by more than ``MIN_OVERLAP`` (overlap over the detection's area, ``criterion 0``) computed
   with *each metric's own overlap function*: the 2D box overlap for 2D/AOS, the footprint
   overlap with the DontCare row's own 3D box for BEV, the 3D overlap for 3D. KITTI's DontCare
   rows carry no 3D box (location -1000, dims -1), so they never suppress a BEV/3D false
   positive; the port applies DontCare to the 2D metric only. **Followed: C++** (a DontCare
   row that does carry a 3D box suppresses BEV/3D detections inside that box). The stereo
   metrics use the left 2D box (DontCare regions exist only in the left image).
3. AOS: the C++ devkit skips AOS entirely when any detection has ``alpha == -10``;
   mmdetection3d computes it when some detection alpha is valid. **Followed: C++**
   (``KittiEvalResult.aos_computed`` says which; the ``aos`` metric is then absent).
4. A class with no detections: the C++ devkit prints nothing for it; the port reports 0.
   **Followed: the port** (0.0), so that every requested key exists.
5. Rotated BEV/3D overlap: the port computes it in float32 on the GPU; the C++ devkit (Boost
   polygons) and this module in float64. Results can differ for overlaps within ~1e-7 of a
   threshold. **Followed: C++ (float64).**
6. AP sums: the C++ devkit accumulates the AP sum in ``float``; the port and this module in
   float64 (differences ~1e-5 percent).
7. Missing detection files: the C++ devkit stops with an error; here (loader) they count as
   empty. Malformed lines: the C++ devkit's ``fscanf`` silently skips them; here they raise
   ``KittiFormatError`` with ``file:line``.
8. The loose overlap set: the C++ devkit has only the official set (0.7/0.5/0.5 for every
   metric). The loose set is the port's second set: 2D metrics keep 0.7/0.5/0.5 and BEV/3D
   use 0.5/0.25/0.25 (Car/Pedestrian/Cyclist). **Followed: the port** (``OVERLAP_SETS``);
   pass ``overlap_sets`` to use other thresholds.

The protocol (both implementations agree on all of this):

- Classes compare case-insensitively. Per difficulty (Easy, Moderate, Hard) a GT box of the
  evaluated class is *ignored* (neither TP nor FN; detections matched to it are not FP) when
  its box height is below 40/25/25 px, its occlusion above 0/1/2 or its truncation above
  0.15/0.30/0.50. GT of the neighbour class (Van for Car, Person_sitting for Pedestrian) is
  ignored the same way; GT of any other class takes no part.
- A detection whose 2D box is lower than the minimum height is ignored *whatever its class*
  (it can still absorb a GT, see below); a detection of another class of normal height takes
  no part.
- Overlap must be strictly greater than the class's minimum overlap.
- Score thresholds: a first pass assigns, for each GT in file order, the *highest-scoring*
  unassigned detection (ignored ones included; ties: the first in file order); each match of
  a valid GT with a valid detection contributes its score. ``get_thresholds`` then keeps the
  scores closest to recall steps of 1/40 (``N_SAMPLE_PTS = 41``).
- For each threshold, a second pass keeps detections with ``score >= threshold`` and assigns
  to each GT, in file order, the unassigned valid detection of *greatest overlap* (ties: the
  first in file order); only if none exists, the first ignored (too small) detection. A valid
  GT matched to a valid detection is a TP (AOS adds ``(1 + cos(alpha_gt - alpha_det)) / 2``);
  a valid GT matched to nothing is a FN; a valid GT matched to an ignored detection is
  neither. Unassigned valid detections are FP unless inside a DontCare region (rule 2: by
  the metric's own overlap).
- precision = TP / (TP + FP) at each threshold (0 where TP + FP = 0, where the devkit would
  divide 0 by 0), then ``precision[i] = max(precision[i:])`` over the 41-entry array (entries
  past the last threshold are 0); AOS likewise.
- AP R40 = mean of ``precision[1..40]`` (recall 1/40 .. 1); AP R11 = mean of
  ``precision[0, 4, ..., 40]`` (recall 0, 0.1, .., 1) of the *same* 41-point curve, as the
  devkit and the port both do (not a separate 11-threshold pass). Note the devkit's
  consequence: the curve's entry ``i`` is the i-th kept threshold, which is recall i/40 only
  when there are at least 40 valid GT; with fewer GT the AP is below 100 even for perfect
  detections (e.g. one GT, one perfect detection: R11 = 100/11, R40 = 0).

Stereo AP_2D (Stereo R-CNN): with right boxes for GT (the GT 3D box projected with P3) and
for detections (a parallel result folder, line i = detection i), three more metrics use the
2D minimum overlaps: ``stereo_left`` (the left box; equals ``bbox``), ``stereo_right`` (the
right box) and ``stereo`` (a TP needs both the left and the right overlap above the
threshold: the overlap is ``min(left IoU, right IoU)``). The GT difficulty always comes from
the label (left box). Detection minimum height: the right box's height for ``stereo_right``,
the left box's for ``stereo``. DontCare regions exist only in the left image: a detection is
inside one when its *left* box is, for all three.

Tie rules depend on file order, exactly as in the devkit; results are invariant to the
order of detections within a file except when scores (first pass) or overlaps (second pass)
tie exactly.

Speed: the greedy matching is sequential per image but independent between images, so each
pass runs GT slot by GT slot (the r-th GT with candidates of every image at once), vectorised
over images, candidate pairs and all 41 thresholds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sc_ros.data.kitti_label import KittiLabel
from sc_ros.geometry.iou import iou_2d_pairs, iou_3d_pairs, iou_bev_pairs

DIFFICULTIES = ("easy", "moderate", "hard")
MIN_HEIGHT = (40, 25, 25)            # px, per difficulty
MAX_OCCLUSION = (0, 1, 2)
MAX_TRUNCATION = (0.15, 0.30, 0.50)
N_SAMPLE_PTS = 41
NO_DETECTION = -10000000.0           # the devkit's sentinel: scores at or below it never match
RECALLS = ("R11", "R40")

# Evaluated class -> its neighbour class (ignored, not false), lower case as compared.
NEIGHBOURS = {"car": "van", "pedestrian": "person_sitting"}

_OFFICIAL = {"Car": 0.7, "Pedestrian": 0.5, "Cyclist": 0.5, "Van": 0.7, "Person_sitting": 0.5}
_LOOSE_3D = {"Car": 0.5, "Pedestrian": 0.25, "Cyclist": 0.25, "Van": 0.5, "Person_sitting": 0.25}
# overlap set -> overlap family ("2d" for bbox/aos/stereo_*, "bev", "3d") -> class -> min overlap.
OVERLAP_SETS: dict[str, dict[str, dict[str, float]]] = {
    "official": {"2d": dict(_OFFICIAL), "bev": dict(_OFFICIAL), "3d": dict(_OFFICIAL)},
    "loose": {"2d": dict(_OFFICIAL), "bev": dict(_LOOSE_3D), "3d": dict(_LOOSE_3D)},
}
DEFAULT_CLASSES = ("Car", "Pedestrian", "Cyclist")
BASE_METRICS = ("bbox", "aos", "bev", "3d")
STEREO_METRICS = ("stereo_left", "stereo_right", "stereo")
# metric -> (overlap family, overlap kind computed per pair)
_METRIC_KIND = {"bbox": ("2d", "left"), "aos": ("2d", "left"), "bev": ("bev", "bev"), "3d": ("3d", "3d"),
                "stereo_left": ("2d", "left"), "stereo_right": ("2d", "right"), "stereo": ("2d", "stereo")}
_BIG = np.iinfo(np.int64).max


@dataclass
class Curve:
    """The devkit's 41-point curves of one (overlap set, class, metric, difficulty)."""

    precision: np.ndarray            # (41,) interpolated precision (or AOS for the aos metric)
    recall: np.ndarray               # (41,) recall at each kept threshold (0 past the last)
    thresholds: np.ndarray           # (k,) score thresholds, k <= 41
    n_gt: int                        # valid ground truth boxes (recall denominator)
    min_overlap: float

    @property
    def ap_r11(self) -> float:
        return float(np.sum(self.precision[0::4]) / 11.0 * 100.0)

    @property
    def ap_r40(self) -> float:
        return float(np.sum(self.precision[1:]) / 40.0 * 100.0)


@dataclass
class KittiEvalResult:
    """``ap[overlap_set][class][metric][recall][difficulty]`` in percent, with the curves behind it."""

    ap: dict[str, dict[str, dict[str, dict[str, dict[str, float]]]]]
    curves: dict[str, dict[str, dict[str, dict[str, Curve]]]]
    classes: tuple[str, ...]
    metrics: tuple[str, ...]
    aos_computed: bool
    n_images: int
    overlap_sets: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)

    def min_overlap(self, overlap_set: str, cls: str, metric: str) -> float:
        return self.overlap_sets[overlap_set][_METRIC_KIND[metric][0]][cls]


# ------------------------------------------------------------------------------ input arrays


@dataclass
class _Objects:
    """All objects of all images, concatenated in image order then file order."""

    img: np.ndarray                  # (N,) image index
    name: np.ndarray                 # (N,) lower-case type
    truncated: np.ndarray
    occluded: np.ndarray
    alpha: np.ndarray
    score: np.ndarray
    bbox: np.ndarray                 # (N, 4) left box, px
    box3d: np.ndarray                # (N, 7) x, y, z, h, w, l, ry
    right: np.ndarray | None         # (N, 4) right box, px


def _flatten(frames: Sequence[Sequence[KittiLabel]], right: Sequence[np.ndarray] | None,
             what: str) -> _Objects:
    n = sum(len(f) for f in frames)
    img = np.repeat(np.arange(len(frames)), [len(f) for f in frames])
    name = np.empty(n, dtype=object)
    num = np.empty((n, 15), dtype=np.float64)
    k = 0
    for labels in frames:
        for lab in labels:
            name[k] = lab.type.lower()
            num[k, 0] = lab.truncated
            num[k, 1] = lab.occluded
            num[k, 2] = lab.alpha
            num[k, 3] = np.nan if lab.score is None else lab.score
            num[k, 4:8] = lab.bbox
            num[k, 8:11] = lab.location
            num[k, 11:14] = lab.dims
            num[k, 14] = lab.rotation_y
            k += 1
    rb = None
    if right is not None:
        if len(right) != len(frames):
            raise ValueError(f"{what} right boxes: {len(right)} images, expected {len(frames)}")
        parts = []
        for i, (labels, r) in enumerate(zip(frames, right)):
            r = np.asarray(r, dtype=np.float64).reshape(-1, 4)
            if r.shape[0] != len(labels):
                raise ValueError(f"{what} right boxes of image {i}: {r.shape[0]} boxes for {len(labels)} objects")
            parts.append(r)
        rb = np.concatenate(parts, axis=0) if parts else np.zeros((0, 4))
    return _Objects(img=img, name=name.astype(str) if n else np.zeros(0, dtype=str),
                    truncated=num[:, 0], occluded=num[:, 1], alpha=num[:, 2], score=num[:, 3],
                    bbox=num[:, 4:8], box3d=num[:, [8, 9, 10, 11, 12, 13, 14]], right=rb)


# overlap kind of a metric -> the overlap function its DontCare test uses (rule 2).
_DC_KIND = {"left": "2d", "right": "2d", "stereo": "2d", "bev": "bev", "3d": "3d"}


def _dontcare_overlaps(G: _Objects, D: _Objects, n_img: int) -> dict[str, np.ndarray]:
    """Each detection's largest overlap over its own area (``criterion 0``) with a DontCare row
    of its image, per overlap function ("2d": left boxes, "bev", "3d": the rows' 3D boxes;
    rule 2 of the module docstring). (D,) arrays, 0 where no DontCare row overlaps."""
    out = {k: np.zeros(D.img.size) for k in ("2d", "bev", "3d")}
    dc_idx = np.flatnonzero(G.name == "dontcare")
    if dc_idx.size == 0 or D.img.size == 0:
        return out
    gi, dj = _cross_pairs(G.img[dc_idx], D.img, n_img)
    g = dc_idx[gi]
    np.maximum.at(out["2d"], dj, iou_2d_pairs(D.bbox[dj], G.bbox[g], criterion=0))
    # The rows' own 3D boxes, whatever they hold (KITTI's: 1 m squares at -1000 m, far from
    # every real detection).
    np.maximum.at(out["bev"], dj, iou_bev_pairs(D.box3d[dj], G.box3d[g], criterion=0))
    np.maximum.at(out["3d"], dj, iou_3d_pairs(D.box3d[dj], G.box3d[g], criterion=0))
    return out


def _cross_pairs(g_img: np.ndarray, d_img: np.ndarray, n_img: int) -> tuple[np.ndarray, np.ndarray]:
    """Every (gt, det) pair within the same image, ordered by gt then det (both image-sorted)."""
    dcount = np.bincount(d_img, minlength=n_img)
    dstart = np.concatenate([[0], np.cumsum(dcount)[:-1]]).astype(np.int64)
    reps = dcount[g_img] if g_img.size else np.zeros(0, dtype=np.int64)
    gi = np.repeat(np.arange(g_img.size), reps)
    first = np.repeat(np.cumsum(reps) - reps, reps)
    dj = np.repeat(dstart[g_img], reps) + (np.arange(gi.size) - first)
    return gi, dj


# ---------------------------------------------------------------------------- devkit pieces


def get_thresholds(scores: np.ndarray, n_gt: int) -> np.ndarray:
    """The devkit's ``getThresholds``: TP scores kept for linearly spaced recall (1/40 steps).

    A literal transcription (same double arithmetic, including the accumulated
    ``current_recall += 1/40``) so that kept thresholds match the devkit bit for bit.
    """
    v = sorted((float(s) for s in scores), reverse=True)
    t = []
    current_recall = 0.0
    last = len(v) - 1
    for i, s in enumerate(v):
        l_recall = (i + 1) / n_gt
        r_recall = (i + 2) / n_gt if i < last else l_recall
        if (r_recall - current_recall) < (current_recall - l_recall) and i < last:
            continue
        t.append(s)
        current_recall += 1.0 / (N_SAMPLE_PTS - 1.0)
    return np.array(t, dtype=np.float64)


def _segments(keys: np.ndarray) -> np.ndarray:
    """Start indices of runs of equal values in ``keys``."""
    if keys.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])


@dataclass
class _Stats:
    tp: np.ndarray
    fp: np.ndarray
    fn: np.ndarray
    similarity: np.ndarray
    thresholds: np.ndarray
    n_gt: int


def _statistics(g_img: np.ndarray, ig_gt: np.ndarray, gt_alpha: np.ndarray,
                ig_det: np.ndarray, score: np.ndarray, det_alpha: np.ndarray, in_dc: np.ndarray,
                pg: np.ndarray, pd: np.ndarray, pov: np.ndarray, min_overlap: float) -> _Stats:
    """Both devkit passes for one class, difficulty and overlap measure.

    GT arrays (G,), detection arrays (D,) (only objects that may take part); candidate pairs
    ``pg``/``pd``/``pov`` within the same image, ordered by gt then detection (file order).
    ``ig_*``: 0 valid, 1 ignored, -1 not taking part. ``in_dc``: the detection lies inside a
    DontCare region for this minimum overlap.
    """
    n_gt = int(np.sum(ig_gt == 0))
    cand = (pov > min_overlap) & (ig_det[pd] != -1)
    cg, cd, cov = pg[cand], pd[cand], pov[cand]
    # Rank of each GT among its image's GTs that have candidates: GTs of equal rank in different
    # images are independent, so one vectorised step handles all of them.
    ug = np.unique(cg)
    urank = np.arange(ug.size) - np.maximum.accumulate(np.where(
        np.r_[True, g_img[ug][1:] != g_img[ug][:-1]] if ug.size else np.zeros(0, bool),
        np.arange(ug.size), 0))
    crank = urank[np.searchsorted(ug, cg)]

    # ---- pass 1 (compute_fp = false): highest score wins, ties -> first in file order.
    p1 = score[cd] > NO_DETECTION
    o1 = np.lexsort((cd, -score[cd], cg, crank))
    o1 = o1[p1[o1]]
    assigned1 = np.zeros(ig_det.size, dtype=bool)
    tp_scores = []
    r1 = crank[o1]
    for lo, hi in zip(_segments(r1), np.r_[_segments(r1)[1:], r1.size].astype(np.int64)):
        g, d = cg[o1[lo:hi]], cd[o1[lo:hi]]
        seg = _segments(g)
        pos = np.arange(g.size) - np.repeat(seg, np.diff(np.r_[seg, g.size]))
        masked = np.where(assigned1[d], _BIG, pos)
        smin = np.minimum.reduceat(masked, seg)
        has = smin != _BIG
        chosen = d[seg[has] + smin[has]]
        assigned1[chosen] = True
        ok = (ig_gt[g[seg[has]]] == 0) & (ig_det[chosen] == 0)
        tp_scores.append(score[chosen[ok]])
    thresholds = get_thresholds(np.concatenate(tp_scores) if tp_scores else np.zeros(0), n_gt)
    nt = thresholds.size
    tp = np.zeros(nt, dtype=np.int64)
    fp = np.zeros(nt, dtype=np.int64)
    fn = np.zeros(nt, dtype=np.int64)
    sim = np.zeros(nt, dtype=np.float64)
    if nt == 0:
        return _Stats(tp, fp, fn, sim, thresholds, n_gt)

    # ---- pass 2 (compute_fp = true), all thresholds at once.
    # Within a GT: valid detections by overlap (desc) then file order, then ignored ones in
    # file order -- the outcome of the devkit's sequential candidate loop.
    udet, ccd = np.unique(cd, return_inverse=True)
    valid_c = ig_det[cd] == 0
    o2 = np.lexsort((cd, np.where(valid_c, -cov, 0.0), ~valid_c, cg, crank))
    r2 = crank[o2]
    assigned = np.zeros((nt, udet.size), dtype=bool)
    avail_score = score[cd][None, :] >= thresholds[:, None]           # (T, C)
    starts = _segments(r2)
    for lo, hi in zip(starts, np.r_[starts[1:], r2.size].astype(np.int64)):
        idx = o2[lo:hi]
        g, cc = cg[idx], ccd[idx]
        seg = _segments(g)
        pos = np.arange(g.size) - np.repeat(seg, np.diff(np.r_[seg, g.size]))
        avail = avail_score[:, idx] & ~assigned[:, cc]
        smin = np.minimum.reduceat(np.where(avail, pos[None, :], _BIG), seg, axis=1)   # (T, S)
        has = smin != _BIG
        chosen = seg[None, :] + np.where(has, smin, 0)                  # pair index in block
        tt, ss = np.nonzero(has)
        assigned[tt, cc[chosen[tt, ss]]] = True
        gseg = g[seg]
        gvalid = ig_gt[gseg] == 0
        dsel = cd[idx][chosen]                                          # (T, S) detection
        is_tp = has & gvalid[None, :] & (ig_det[dsel] == 0)
        tp += is_tp.sum(axis=1)
        fn += (~has & gvalid[None, :]).sum(axis=1)
        sim += np.sum(np.where(is_tp, (1.0 + np.cos(gt_alpha[gseg][None, :] - det_alpha[dsel])) / 2.0, 0.0),
                      axis=1)
    # Valid GT without any candidate: FN at every threshold.
    has_cand = np.zeros(ig_gt.size, dtype=bool)
    has_cand[cg] = True
    fn += int(np.sum((ig_gt == 0) & ~has_cand))
    # FP: valid detections kept by the threshold, not assigned, not inside DontCare.
    counted = (ig_det == 0) & ~in_dc
    free = counted.copy()
    free[udet] = False
    fs = np.sort(score[free])
    fp += fs.size - np.searchsorted(fs, thresholds, side="left")
    cm = counted[udet]
    fp += np.sum((score[udet][None, :] >= thresholds[:, None]) & ~assigned & cm[None, :], axis=1)
    return _Stats(tp, fp, fn, sim, thresholds, n_gt)


def _curve(st: _Stats, min_overlap: float, use_aos: bool) -> Curve:
    nt = st.thresholds.size
    if nt > N_SAMPLE_PTS:        # cannot happen (see get_thresholds); the devkit would overflow
        raise AssertionError(f"{nt} thresholds")
    prec = np.zeros(N_SAMPLE_PTS)
    rec = np.zeros(N_SAMPLE_PTS)
    den = st.tp + st.fp
    num = st.similarity if use_aos else st.tp.astype(np.float64)
    prec[:nt] = np.divide(num, den, out=np.zeros(nt), where=den > 0)
    rden = st.tp + st.fn
    rec[:nt] = np.divide(st.tp.astype(np.float64), rden, out=np.zeros(nt), where=rden > 0)
    prec = np.maximum.accumulate(prec[::-1])[::-1]
    return Curve(precision=prec, recall=rec, thresholds=st.thresholds, n_gt=st.n_gt, min_overlap=min_overlap)


# ------------------------------------------------------------------------------ evaluation


def canonical_class(name: str, overlap_sets: dict | None = None) -> str:
    """The class name as spelled in the overlap tables (``car`` -> ``Car``); ValueError if unknown."""
    table = (overlap_sets or OVERLAP_SETS)
    known = {c.lower(): c for s in table.values() for fam in s.values() for c in fam}
    try:
        return known[name.strip().lower()]
    except KeyError:
        raise ValueError(f"class {name!r}: not evaluable; known classes: {', '.join(sorted(known.values()))}") \
            from None


def evaluate(gt: Sequence[Sequence[KittiLabel]], dt: Sequence[Sequence[KittiLabel]],
             classes: Sequence[str] = DEFAULT_CLASSES, *,
             gt_right: Sequence[np.ndarray] | None = None, dt_right: Sequence[np.ndarray] | None = None,
             overlap_sets: dict[str, dict[str, dict[str, float]]] | None = None) -> KittiEvalResult:
    """KITTI metrics of detections ``dt`` against ground truth ``gt`` (one list per image).

    ``dt`` labels need a ``score``. ``gt_right``/``dt_right``: optional per-image arrays (n, 4)
    of right-image boxes (px) parallel to ``gt[i]``/``dt[i]``; both given -> the stereo
    metrics are added. ``overlap_sets``: ``{set: {"2d"|"bev"|"3d": {class: min_overlap}}}``,
    default ``OVERLAP_SETS``. Returns ``ap[set][class][metric]["R11"|"R40"][difficulty]`` in
    percent (module docstring for the protocol).
    """
    if len(gt) != len(dt):
        raise ValueError(f"gt has {len(gt)} images, dt has {len(dt)}")
    if (gt_right is None) != (dt_right is None):
        raise ValueError("stereo metrics need right boxes for both ground truth and detections")
    sets = overlap_sets or OVERLAP_SETS
    classes = tuple(canonical_class(c, sets) for c in classes)
    for k, v in sets.items():
        for fam in ("2d", "bev", "3d"):
            missing = [c for c in classes if c not in v.get(fam, {})]
            if missing:
                raise ValueError(f"overlap set {k!r}: no {fam} minimum overlap for {', '.join(missing)}")
    for i, labels in enumerate(dt):
        for j, lab in enumerate(labels):
            if lab.score is None:
                raise ValueError(f"detection {j} of image {i} ({lab.type}) has no score")
    n_img = len(gt)
    G = _flatten(gt, gt_right, "gt")
    D = _flatten(dt, dt_right, "dt")
    stereo = G.right is not None
    aos_computed = not bool(np.any(D.alpha == -10))
    metrics = list(BASE_METRICS if aos_computed else [m for m in BASE_METRICS if m != "aos"])
    if stereo:
        metrics += list(STEREO_METRICS)

    dc_best = _dontcare_overlaps(G, D, n_img)
    h_left = np.abs(D.bbox[:, 1] - D.bbox[:, 3])
    h_right = np.abs(D.right[:, 1] - D.right[:, 3]) if stereo else h_left
    gt_h = G.bbox[:, 3] - G.bbox[:, 1]

    ap: dict = {s: {c: {} for c in classes} for s in sets}
    curves: dict = {s: {c: {} for c in classes} for s in sets}
    for cls in classes:
        cl = cls.lower()
        gsel = np.flatnonzero((G.name == cl) | (G.name == NEIGHBOURS.get(cl, "\0")))
        # Detections that can take part in some difficulty: the class, or too small (any class).
        dsel = np.flatnonzero((D.name == cl) | (h_left < max(MIN_HEIGHT)) | (h_right < max(MIN_HEIGHT)))
        gi, dj = _cross_pairs(G.img[gsel], D.img[dsel], n_img)
        ga, da = gsel[gi], dsel[dj]
        kinds = {"left": iou_2d_pairs(D.bbox[da], G.bbox[ga])}
        kinds["bev"] = iou_bev_pairs(D.box3d[da], G.box3d[ga])
        kinds["3d"] = iou_3d_pairs(D.box3d[da], G.box3d[ga])
        if stereo:
            kinds["right"] = iou_2d_pairs(D.right[da], G.right[ga])
            kinds["stereo"] = np.minimum(kinds["left"], kinds["right"])
        valid_class_gt = G.name[gsel] == cl
        is_cls_det = D.name[dsel] == cl
        cache: dict = {}
        for di, diff in enumerate(DIFFICULTIES):
            ignore = ((G.occluded[gsel] > MAX_OCCLUSION[di]) | (G.truncated[gsel] > MAX_TRUNCATION[di])
                      | (gt_h[gsel] < MIN_HEIGHT[di]))
            ig_gt = np.where(valid_class_gt & ~ignore, 0, 1)
            ig_det = {}
            for view, h in (("left", h_left), ("right", h_right)):
                ig_det[view] = np.where(h[dsel] < MIN_HEIGHT[di], 1, np.where(is_cls_det, 0, -1))
            for sname, table in sets.items():
                for metric in metrics:
                    fam, kind = _METRIC_KIND[metric]
                    mo = float(table[fam][cls])
                    view = "right" if kind == "right" else "left"
                    key = (kind, view, mo)
                    if key not in cache:
                        cache[key] = _statistics(
                            G.img[gsel], ig_gt, G.alpha[gsel], ig_det[view], D.score[dsel], D.alpha[dsel],
                            dc_best[_DC_KIND[kind]][dsel] > mo, gi, dj, kinds[kind], mo)
                    cv = _curve(cache[key], mo, use_aos=(metric == "aos"))
                    curves[sname][cls].setdefault(metric, {})[diff] = cv
                    rec = ap[sname][cls].setdefault(metric, {"R11": {}, "R40": {}})
                    rec["R11"][diff] = cv.ap_r11
                    rec["R40"][diff] = cv.ap_r40
            cache.clear()
    return KittiEvalResult(ap=ap, curves=curves, classes=classes, metrics=tuple(metrics),
                           aos_computed=aos_computed, n_images=n_img,
                           overlap_sets={k: {f: dict(v[f]) for f in ("2d", "bev", "3d")} for k, v in sets.items()})
