"""Hand-computed KITTI evaluation cases (sc_ros.eval.kitti.evaluate).

Most cases start from a *base* of 41 images, each with one Easy car and one exact detection
(score 0.9): with more than 40 valid GT the devkit keeps 41 thresholds and a perfect result is
100. Image 0 then gets the object under test, and the expected AP follows by hand from the
devkit's rules (precision at each kept threshold, then max over higher recall).
"""

import copy

import numpy as np
import pytest

from sc_ros.data.kitti_label import KittiLabel
from sc_ros.eval.kitti import DIFFICULTIES, canonical_class, evaluate, get_thresholds
from sc_ros.eval.synthetic import make_split

BASE_METRICS = ("bbox", "aos", "bev", "3d")


def obj(typ="Car", x1=100.0, y1=100.0, w=60.0, h=50.0, x=0.0, z=20.0, occ=0, trunc=0.0, score=None,
        alpha=0.3, dims=(1.5, 1.6, 3.9)):
    """A label whose 3D box sits at (x, 1.6, z): distinct 2D boxes get distinct 3D places too."""
    return KittiLabel(typ, truncated=trunc, occluded=occ, alpha=alpha, bbox=[x1, y1, x1 + w, y1 + h],
                      dims=list(dims), location=[x, 1.6, z], rotation_y=alpha, score=score)


def det_of(lab, score, **changes):
    d = copy.deepcopy(lab)
    d.score = score
    for k, v in changes.items():
        setattr(d, k, v)
    return d


def base(n=41, typ="Car", dims=(1.5, 1.6, 3.9)):
    gt = [[obj(typ, dims=dims)] for _ in range(n)]
    dt = [[det_of(g[0], 0.9)] for g in gt]
    return gt, dt


def ap(res, metric, recall="R40", cls="Car", diff="easy", sset="official"):
    return res.ap[sset][cls][metric][recall][diff]


def assert_all(res, value, metrics=BASE_METRICS, diffs=DIFFICULTIES, cls="Car", recalls=("R11", "R40")):
    for m in metrics:
        for d in diffs:
            for r in recalls:
                assert ap(res, m, r, cls, d) == pytest.approx(value, abs=1e-9), (m, d, r)


# ------------------------------------------------------------------------------ basics


def test_perfect_base_is_100():
    gt, dt = base()
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 100.0)
    assert set(res.ap) == {"official", "loose"}
    assert res.metrics == BASE_METRICS


def test_single_tp_follows_the_devkit_sampling():
    """One GT, one perfect detection: one threshold, precision [1, 0, ..., 0]:
    R11 = 1/11, R40 = 0 (curve entry i is the i-th kept threshold, as in the devkit)."""
    gt, dt = base(n=1)
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 100.0 / 11.0, recalls=("R11",))
    assert_all(res, 0.0, recalls=("R40",))


def test_r11_and_r40_differ_with_40_gt():
    """40 valid GT all found: 40 thresholds, precision 1 at entries 0..39 and 0 at entry 40.
    R40 = 39/40, R11 = 10/11 (entries 0, 4, .., 36 are 1, entry 40 is 0)."""
    gt, dt = base(n=40)
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 97.5, recalls=("R40",))
    assert_all(res, 1000.0 / 11.0, recalls=("R11",))


def test_get_thresholds_transcription():
    assert get_thresholds(np.array([0.5, 0.9, 0.7]), 3).tolist() == [0.9, 0.7, 0.5]
    assert get_thresholds(np.zeros(0), 0).size == 0
    # 80 TP of 80 GT: every second score is skipped, the last one is always kept.
    t = get_thresholds(np.linspace(1.0, 0.01, 80), 80)
    assert t.size == 41 and t[0] == 1.0 and t[-1] == pytest.approx(0.01)
    for n in (41, 57, 100, 1000, 4321):
        assert get_thresholds(np.linspace(1, 0, n), n).size == 41


# ------------------------------------------------------------------- false positives


def test_false_positive():
    gt, dt = base()
    dt[0].append(obj(x1=700, x=10.0, score=0.95))                  # far from everything
    res = evaluate(gt, dt, ("Car",))
    # All 41 thresholds are 0.9: 41 TP and 1 FP at each -> 41/42 everywhere.
    assert_all(res, 100.0 * 41 / 42)
    # The same FP below every threshold does not count.
    dt[0][-1].score = 0.5
    assert_all(evaluate(gt, dt, ("Car",)), 100.0)


def test_detection_matched_to_ignored_gt_is_not_false():
    gt, dt = base()
    hidden = obj(x1=700, x=10.0, occ=2)            # Easy/Moderate ignore occlusion 2; Hard counts it
    gt[0].append(hidden)
    dt[0].append(det_of(hidden, 0.95))
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 100.0)
    # Control: without the ignored GT the same detection is a FP.
    gt[0].pop()
    assert_all(evaluate(gt, dt, ("Car",)), 100.0 * 41 / 42)


def test_neighbour_class_is_ignored_other_classes_are_not():
    gt, dt = base()
    van = obj("Van", x1=700, x=10.0)
    gt[0].append(van)
    dt[0].append(det_of(van, 0.95, type="Car"))
    assert_all(evaluate(gt, dt, ("Car",)), 100.0)             # a Car detection on a Van: ignored
    gt[0][-1].type = "Truck"
    assert_all(evaluate(gt, dt, ("Car",)), 100.0 * 41 / 42)   # on a Truck: false positive
    # Person_sitting is the neighbour of Pedestrian (and only of it).
    pg, pd = base(typ="Pedestrian", dims=(1.7, 0.6, 0.8))
    sit = obj("Person_sitting", x1=700, x=10.0, dims=(1.2, 0.6, 0.8))
    pg[0].append(sit)
    pd[0].append(det_of(sit, 0.95, type="Pedestrian"))
    assert_all(evaluate(pg, pd, ("Pedestrian",)), 100.0, cls="Pedestrian")


def kitti_dontcare(bbox):
    """A DontCare row as KITTI writes it: a 2D region, no 3D box (location -1000, dims -1)."""
    return KittiLabel("DontCare", -1, -1, -10, bbox, [-1, -1, -1], [-1000, -1000, -1000], -10)


def test_detection_inside_dontcare_is_not_false_in_2d_only():
    """The devkit tests DontCare with each metric's own overlap function: a KITTI DontCare row
    (no 3D box) suppresses 2D/AOS false positives, never BEV/3D ones."""
    gt, dt = base()
    gt[0].append(kitti_dontcare([690, 90, 780, 160]))
    dt[0].append(obj(x1=700, x=10.0, score=0.95))             # wholly inside the region
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 100.0, metrics=("bbox", "aos"))
    assert_all(res, 100.0 * 41 / 42, metrics=("bev", "3d"))
    # 60% of the detection inside: above Pedestrian's 0.5, below Car's 0.7.
    gt[0][-1].bbox = np.array([664.0, 90, 736, 160])
    assert_all(evaluate(gt, dt, ("Car",)), 100.0 * 41 / 42)
    pg, pd = base(typ="Pedestrian", dims=(1.7, 0.6, 0.8))
    pg[0].append(gt[0][-1])
    pd[0].append(obj("Pedestrian", x1=700, x=10.0, score=0.95))
    res = evaluate(pg, pd, ("Pedestrian",))
    assert_all(res, 100.0, metrics=("bbox", "aos"), cls="Pedestrian")
    assert_all(res, 100.0 * 41 / 42, metrics=("bev", "3d"), cls="Pedestrian")


def test_dontcare_with_a_3d_box_suppresses_by_that_box():
    """A DontCare row that has a 3D box suppresses BEV/3D false positives inside it (criterion 0
    of the metric's own overlap), as the devkit's boxoverlap(det, dc, 0) does."""
    gt, dt = base()
    fp = obj(x1=700, x=10.0, score=0.95)
    dc = kitti_dontcare([690, 90, 780, 160])
    dc.dims, dc.location = np.array([2.0, 2.5, 5.0]), np.array([10.0, 1.7, 20.0])   # encloses the FP
    gt[0].append(dc)
    dt[0].append(fp)
    assert_all(evaluate(gt, dt, ("Car",)), 100.0)


def test_dontcare_minimal_case_matches_the_devkit():
    """Issue 18's minimal case: one Car GT, one KITTI DontCare row, and a false positive whose 2D
    box lies inside the DontCare box but 50 m away in 3D. The C++ devkit: BEV/3D R11 Easy
    4.5455 (precision 1/2 at the one threshold), 2D 9.0909 (the FP suppressed)."""
    g = obj()
    gt = [[g, kitti_dontcare([600, 80, 800, 220])]]
    dt = [[det_of(g, 0.9), obj(x1=650, y1=100, x=0.0, z=70.0, score=0.95)]]
    res = evaluate(gt, dt, ("Car",))
    for m in ("bbox", "aos"):
        assert ap(res, m, "R11") == pytest.approx(9.0909, abs=1e-4)
    for m in ("bev", "3d"):
        assert ap(res, m, "R11") == pytest.approx(4.5455, abs=1e-4)


def test_detection_below_min_height_is_ignored():
    gt, dt = base()
    dt[0].append(obj(x1=700, x=10.0, h=30.0, score=0.95))     # 30 px: below 40 (Easy), not 25
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 100.0, diffs=("easy",))
    assert_all(res, 100.0 * 41 / 42, diffs=("moderate", "hard"))


def test_gt_height_limit_is_strict_as_in_cpp():
    """A 40.0 px GT is Easy (C++: height < 40 ignores; the Python port uses <=)."""
    gt, dt = base()
    for g, d in zip(gt, dt):
        g[0].bbox[3] = g[0].bbox[1] + 40.0
        d[0].bbox[3] = d[0].bbox[1] + 40.0
    assert_all(evaluate(gt, dt, ("Car",)), 100.0, diffs=("easy",))


def test_small_detection_of_another_class_absorbs_gt_in_threshold_pass():
    """Devkit rule: a too-small detection is ignored whatever its class, yet may be assigned.
    Moderate (min 25 px): a 24.5 px Pedestrian detection with a higher score takes the 26 px car
    in the threshold pass, so that car adds no threshold: 40 thresholds for 41 GT. In the PR
    pass the valid car detection wins (valid before ignored) -> precision 1 at 40 entries."""
    gt, dt = base()
    small = obj(x1=700, x=10.0, h=26.0)
    gt[0][0] = small
    dt[0][0] = det_of(small, 0.9)
    assert_all(evaluate(gt, dt, ("Car",)), 100.0, diffs=("moderate",))
    dt[0].append(det_of(small, 0.95, type="Pedestrian", bbox=small.bbox - [0, 0, 0, 1.5]))
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 97.5, metrics=("bbox",), diffs=("moderate",), recalls=("R40",))
    assert_all(res, 1000.0 / 11.0, metrics=("bbox",), diffs=("moderate",), recalls=("R11",))


def test_duplicate_detections():
    """A second exact detection (0.95) of image 0's car. Thresholds [0.95, 0.9 x 40]: at 0.95
    TP 1, FP 0 (precision 1); at 0.9 TP 41, FP 1 (the duplicate). R40 = 41/42;
    R11 = (1 + 10 * 41/42) / 11."""
    gt, dt = base()
    dt[0].append(det_of(gt[0][0], 0.95))
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 100.0 * 41 / 42, metrics=("bbox", "bev", "3d"), recalls=("R40",))
    assert_all(res, 100.0 * (1 + 10 * 41 / 42) / 11, metrics=("bbox", "bev", "3d"), recalls=("R11",))


def test_aos_hand_value_and_invalid_alpha():
    gt, dt = base()
    dt[0][0].alpha = gt[0][0].alpha + np.pi / 2             # similarity (1 + cos(pi/2)) / 2 = 0.5
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 100.0 * 40.5 / 41, metrics=("aos",))
    assert_all(res, 100.0, metrics=("bbox", "bev", "3d"))
    dt[3][0].alpha = -10.0                                  # the devkit then skips AOS altogether
    res = evaluate(gt, dt, ("Car",))
    assert not res.aos_computed and "aos" not in res.metrics and "aos" not in res.ap["official"]["Car"]


def test_3d_and_bev_use_the_3d_boxes():
    """The 2D box is exact but the 3D box is 1.5 m too deep: 2D counts it, BEV/3D do not. For
    BEV/3D: 40 TP scores for 41 GT -> 40 thresholds, each with 40 TP and the bad detection as
    1 FP: precision 40/41 at entries 0..39."""
    gt, dt = base()
    dt[0][0].location = dt[0][0].location + [0.0, 0.0, 1.5]
    res = evaluate(gt, dt, ("Car",))
    assert_all(res, 100.0, metrics=("bbox", "aos"))
    assert_all(res, 100.0 * 39 / 40 * 40 / 41, metrics=("bev", "3d"), recalls=("R40",))
    assert_all(res, 100.0 * 10 / 11 * 40 / 41, metrics=("bev", "3d"), recalls=("R11",))
    assert ap(res, "bev", sset="loose") == pytest.approx(100.0 * 39 / 40 * 40 / 41)
    # 0.3 m (BEV IoU 0.67): fails the official 0.7, passes the loose 0.5; 2D untouched in both.
    dt[0][0].location = gt[0][0].location + [0.0, 0.0, 0.3]
    res = evaluate(gt, dt, ("Car",))
    assert ap(res, "bev") == pytest.approx(100.0 * 39 / 40 * 40 / 41)
    assert ap(res, "bev", sset="loose") == pytest.approx(100.0)
    assert ap(res, "3d", sset="loose") == pytest.approx(100.0)
    assert res.min_overlap("loose", "Car", "bbox") == 0.7 and res.min_overlap("loose", "Car", "3d") == 0.5


# -------------------------------------------------------------------------- stereo


def test_stereo_metrics_hand_values():
    gt, dt = base()
    gtr = [np.array([g[0].bbox - [40, 0, 40, 0]]) for g in gt]
    dtr = [r.copy() for r in gtr]
    res = evaluate(gt, dt, ("Car",), gt_right=gtr, dt_right=dtr)
    assert res.metrics == BASE_METRICS + ("stereo_left", "stereo_right", "stereo")
    assert_all(res, 100.0, metrics=("stereo_left", "stereo_right", "stereo"))
    dtr[0] = dtr[0] + [30, 0, 30, 0]                         # right IoU 30/90: fails
    res = evaluate(gt, dt, ("Car",), gt_right=gtr, dt_right=dtr)
    assert_all(res, 100.0, metrics=("bbox", "stereo_left"))
    # Right and stereo: 40 TP thresholds for 41 GT, and the bad detection a FP at each.
    for m in ("stereo_right", "stereo"):
        assert_all(res, 100.0 * 39 / 40 * 40 / 41, metrics=(m,), recalls=("R40",))
        assert_all(res, 100.0 * 10 / 11 * 40 / 41, metrics=(m,), recalls=("R11",))
    # Left box wrong, right box right: stereo fails, right passes.
    dtr[0] = gtr[0].copy()
    dt[0][0].bbox = dt[0][0].bbox + [30, 0, 30, 0]
    res = evaluate(gt, dt, ("Car",), gt_right=gtr, dt_right=dtr)
    assert_all(res, 100.0, metrics=("stereo_right",))
    assert ap(res, "stereo") == pytest.approx(100.0 * 39 / 40 * 40 / 41)
    assert ap(res, "stereo") == pytest.approx(ap(res, "bbox"))
    with pytest.raises(ValueError, match="both"):
        evaluate(gt, dt, ("Car",), gt_right=gtr)


# ----------------------------------------------------------------- whole-split properties


def _as_detections(gt, score=1.0):
    # A result file holds no DontCare lines (their alpha -10 would switch AOS off, as in the devkit).
    return [[det_of(g, score) for g in frame if g.type != "DontCare"] for frame in gt]


def test_eval_of_ground_truth_is_100_everywhere():
    split = make_split(900, seed=5)
    dt = _as_detections(split.gt)
    dr = [r[[k for k, g in enumerate(f) if g.type != "DontCare"]] for r, f in zip(split.gt_right, split.gt)]
    res = evaluate(split.gt, dt, gt_right=split.gt_right, dt_right=dr)
    for cls in res.classes:
        for d in DIFFICULTIES:
            assert res.curves["official"][cls]["bbox"][d].n_gt > 40, (cls, d)
    assert "stereo" in res.metrics and "aos" in res.metrics
    for sset in ("official", "loose"):
        for cls in ("Car", "Pedestrian", "Cyclist"):
            for m in res.metrics:
                for d in DIFFICULTIES:
                    for r in ("R11", "R40"):
                        assert res.ap[sset][cls][m][r][d] == pytest.approx(100.0), (sset, cls, m, r, d)


def test_invariant_to_detection_order_within_files():
    split = make_split(300, seed=6)
    rng = np.random.default_rng(0)
    dt = split.pred
    # Distinct scores: with exact ties the devkit's result depends on file order by design.
    scores = rng.permutation(sum(len(f) for f in dt)) / 1e5 + 1e-3
    k = 0
    for frame in dt:
        for d in frame:
            d.score = float(scores[k])
            k += 1
    res = evaluate(split.gt, dt, gt_right=split.gt_right, dt_right=split.pred_right)
    assert res.ap["official"]["Car"]["bbox"]["R40"]["moderate"] > 20       # a non-trivial result
    perm = [rng.permutation(len(f)) for f in dt]
    dt2 = [[f[i] for i in p] for f, p in zip(dt, perm)]
    dr2 = [r[p] for r, p in zip(split.pred_right, perm)]
    res2 = evaluate(split.gt, dt2, gt_right=split.gt_right, dt_right=dr2)
    assert res2.ap == res.ap


def test_empty_inputs():
    gt, dt = base()
    empty = [[] for _ in gt]
    res = evaluate(gt, empty, ("Car",))
    assert_all(res, 0.0)
    res = evaluate(empty, dt, ("Car",))                     # no GT at all: nothing to find
    assert_all(res, 0.0)
    res = evaluate([], [], ("Car", "Cyclist"))
    assert_all(res, 0.0, cls="Cyclist")
    # A class with no detections reports 0 (the port's choice; the C++ devkit prints nothing).
    assert_all(evaluate(gt, dt, ("Car", "Cyclist")), 0.0, cls="Cyclist")


def test_argument_errors():
    gt, dt = base(n=2)
    assert canonical_class("car") == "Car" and canonical_class("PERSON_SITTING") == "Person_sitting"
    with pytest.raises(ValueError, match="Tram"):
        evaluate(gt, dt, ("Tram",))
    with pytest.raises(ValueError, match="images"):
        evaluate(gt, dt[:1])
    dt[1][0].score = None
    with pytest.raises(ValueError, match="no score"):
        evaluate(gt, dt)
