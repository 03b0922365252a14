"""The vectorised evaluator against a literal, loop-by-loop transcription of the devkit's
``cleanData`` / ``computeStatistics`` / ``getThresholds`` / ``eval_class`` on adversarial random
scenes: crowded overlapping objects (one detection a candidate of several GT), exact score ties,
duplicates, DontCare regions, too-small detections of other classes, neighbour classes."""

import copy
import math

import numpy as np
import pytest

from sc_ros.data.kitti_label import KittiLabel
from sc_ros.eval.kitti import OVERLAP_SETS, evaluate
from sc_ros.geometry.iou import iou_2d, iou_3d, iou_bev

MIN_HEIGHT = [40, 25, 25]
MAX_OCCLUSION = [0, 1, 2]
MAX_TRUNCATION = [0.15, 0.3, 0.5]
NO_DETECTION = -10000000


def ref_clean(cls, gt, det_h, det_names, d):
    ignored_gt, dc, ignored_det, n_gt = [], [], [], 0
    for g in gt:
        height = g.bbox[3] - g.bbox[1]
        name = g.type.lower()
        if name == cls:
            valid = 1
        elif cls == "pedestrian" and name == "person_sitting":
            valid = 0
        elif cls == "car" and name == "van":
            valid = 0
        else:
            valid = -1
        ignore = g.occluded > MAX_OCCLUSION[d] or g.truncated > MAX_TRUNCATION[d] or height < MIN_HEIGHT[d]
        if valid == 1 and not ignore:
            ignored_gt.append(0)
            n_gt += 1
        elif valid == 0 or (ignore and valid == 1):
            ignored_gt.append(1)
        else:
            ignored_gt.append(-1)
    for i, g in enumerate(gt):
        if g.type.lower() == "dontcare":
            dc.append(i)
    for name, h in zip(det_names, det_h):
        valid = 1 if name.lower() == cls else -1
        height = int(abs(h))               # int32_t height = fabs(...)
        if height < MIN_HEIGHT[d]:
            ignored_det.append(1)
        elif valid == 1:
            ignored_det.append(0)
        else:
            ignored_det.append(-1)
    return ignored_gt, dc, ignored_det, n_gt


def ref_stats(ov, dcov, gt_alpha, det_alpha, det_score, ignored_gt, ignored_det, compute_fp, min_ov,
              compute_aos=False, thresh=0.0):
    """ov[j][i]: overlap of detection j with gt i; dcov[j][k]: det j over DontCare k (criterion 0)."""
    nd = len(det_score)
    tp = fp = fn = 0
    v, delta = [], []
    similarity = 0.0
    assigned = [False] * nd
    ignored_threshold = [compute_fp and det_score[j] < thresh for j in range(nd)]
    for i in range(len(ignored_gt)):
        if ignored_gt[i] == -1:
            continue
        det_idx, valid_detection, max_iou, assigned_ignored_det = -1, NO_DETECTION, 0.0, False
        for j in range(nd):
            if ignored_det[j] == -1 or assigned[j] or ignored_threshold[j]:
                continue
            overlap = ov[j][i]
            if not compute_fp and overlap > min_ov and det_score[j] > valid_detection:
                det_idx, valid_detection = j, det_score[j]
            elif (compute_fp and overlap > min_ov and (overlap > max_iou or assigned_ignored_det)
                  and ignored_det[j] == 0):
                max_iou, det_idx, valid_detection, assigned_ignored_det = overlap, j, 1, False
            elif compute_fp and overlap > min_ov and valid_detection == NO_DETECTION and ignored_det[j] == 1:
                det_idx, valid_detection, assigned_ignored_det = j, 1, True
        if valid_detection == NO_DETECTION and ignored_gt[i] == 0:
            fn += 1
        elif valid_detection != NO_DETECTION and (ignored_gt[i] == 1 or ignored_det[det_idx] == 1):
            assigned[det_idx] = True
        elif valid_detection != NO_DETECTION:
            tp += 1
            v.append(det_score[det_idx])
            if compute_aos:
                delta.append(gt_alpha[i] - det_alpha[det_idx])
            assigned[det_idx] = True
    if compute_fp:
        for j in range(nd):
            if not (assigned[j] or ignored_det[j] == -1 or ignored_det[j] == 1 or ignored_threshold[j]):
                fp += 1
        nstuff = 0
        for k in range(len(dcov[0]) if nd else 0):
            for j in range(nd):
                if assigned[j] or ignored_det[j] in (-1, 1) or ignored_threshold[j]:
                    continue
                if dcov[j][k] > min_ov:
                    assigned[j] = True
                    nstuff += 1
        fp -= nstuff
        if compute_aos:
            tmp = [0.0] * fp + [(1.0 + math.cos(x)) / 2.0 for x in delta]
            similarity = sum(tmp) if (tp > 0 or fp > 0) else -1
    return tp, fp, fn, v, similarity


def ref_thresholds(v, n_gt):
    v = sorted(v, reverse=True)
    t, current = [], 0.0
    for i in range(len(v)):
        l_recall = (i + 1) / n_gt
        r_recall = (i + 2) / n_gt if i < len(v) - 1 else l_recall
        if (r_recall - current) < (current - l_recall) and i < len(v) - 1:
            continue
        t.append(v[i])
        current += 1.0 / 40.0
    return t


def ref_eval_class(frames, cls, d, min_ov, compute_aos):
    """frames: dicts with gt, det labels, ov (D x G), dcov (D x nDC), det_h. Returns precision (41)."""
    prep, v, n_gt = [], [], 0
    for f in frames:
        igt, dc, idet, n = ref_clean(cls, f["gt"], f["det_h"], [x.type for x in f["det"]], d)
        n_gt += n
        dcov = [[f["dcov"][j][k] for k in range(len(dc))] for j in range(len(f["det"]))]
        args = (f["ov"], dcov, [g.alpha for g in f["gt"]], [x.alpha for x in f["det"]],
                [x.score for x in f["det"]], igt, idet)
        prep.append(args)
        v += ref_stats(*args, False, min_ov)[3]
    thr = ref_thresholds(v, n_gt)
    pr = [[0, 0, 0, 0.0] for _ in thr]
    for args in prep:
        for t, th in enumerate(thr):
            tp, fp, fn, _, sim = ref_stats(*args, True, min_ov, compute_aos, th)
            pr[t][0] += tp
            pr[t][1] += fp
            pr[t][2] += fn
            if sim != -1:
                pr[t][3] += sim
    prec = [0.0] * 41
    aos = [0.0] * 41
    for i in range(len(thr)):
        den = pr[i][0] + pr[i][1]
        prec[i] = pr[i][0] / den if den else 0.0
        aos[i] = pr[i][3] / den if den else 0.0
    for i in range(len(thr)):
        prec[i] = max(prec[i:])
        aos[i] = max(aos[i:])
    return np.array(prec), np.array(aos)


def _box3d(labs):
    return np.array([[*x.location, *x.dims, x.rotation_y] for x in labs]).reshape(-1, 7)


def make_scene(rng, n_gt, n_det):
    """Objects packed in a small area so that boxes overlap each other a lot."""
    types = ["Car", "Car", "Van", "Pedestrian", "Person_sitting", "Cyclist", "DontCare", "Truck"]
    gt = []
    for _ in range(n_gt):
        t = types[rng.integers(len(types))]
        x1, y1 = rng.uniform(100, 300), rng.uniform(100, 160)
        h = rng.choice([rng.uniform(15, 90), 40.0, 25.0])
        w = h * rng.uniform(0.5, 1.8)
        gt.append(KittiLabel(t, truncated=float(rng.choice([0.0, 0.15, 0.3, 0.45, 0.6])),
                             occluded=int(rng.integers(0, 4)), alpha=float(rng.uniform(-3, 3)),
                             bbox=[x1, y1, x1 + w, y1 + h], dims=rng.uniform([1.4, 1.5, 3.5], [1.7, 1.9, 4.5]),
                             location=[rng.uniform(-3, 3), rng.uniform(1.4, 1.8), rng.uniform(15, 20)],
                             rotation_y=float(rng.uniform(-3, 3))))
        if t == "DontCare" and rng.uniform() < 0.5:     # as KITTI writes them: no 3D box
            gt[-1].dims, gt[-1].location = np.full(3, -1.0), np.full(3, -1000.0)
    det = []
    for _ in range(n_det):
        if gt and rng.uniform() < 0.7:
            src = gt[rng.integers(len(gt))]
            lab = copy.deepcopy(src)
            lab.bbox = lab.bbox + rng.normal(0, 4, 4)
            lab.location = lab.location + rng.normal(0, 0.4, 3)
            lab.rotation_y += rng.normal(0, 0.3)
            lab.alpha += rng.normal(0, 0.3)
            if rng.uniform() < 0.2:
                lab.type = ["Car", "Pedestrian", "Cyclist", "Van"][rng.integers(4)]
        else:
            x1, y1 = rng.uniform(80, 320), rng.uniform(90, 170)
            h = rng.uniform(10, 80)
            lab = KittiLabel(["Car", "Pedestrian", "Cyclist"][rng.integers(3)], alpha=float(rng.uniform(-3, 3)),
                             bbox=[x1, y1, x1 + h, y1 + h], dims=[1.5, 1.6, 3.9],
                             location=[rng.uniform(-3, 3), 1.6, rng.uniform(15, 20)],
                             rotation_y=float(rng.uniform(-3, 3)))
        lab.score = float(np.round(rng.uniform(), 1))        # many exact score ties
        det.append(lab)
    return gt, det


@pytest.mark.parametrize("seed,n_images", [(0, 25), (1, 40), (2, 40), (3, 150)])
def test_matches_literal_devkit(seed, n_images):
    """Every precision / AOS curve equal to the transcription's (n_images=150: over 40 valid GT
    per class, the regime where thresholds are really subsampled)."""
    rng = np.random.default_rng(seed)
    gts, dts, gtr, dtr = [], [], [], []
    for _ in range(n_images):
        g, d = make_scene(rng, int(rng.integers(0, 9)), int(rng.integers(0, 12)))
        gts.append(g)
        dts.append(d)
        # Right boxes: a disparity shift with noise (the evaluator takes any right boxes).
        gtr.append(np.array([x.bbox - [30, 0, 30, 0] for x in g]).reshape(-1, 4))
        dtr.append(np.array([x.bbox - [30, 0, 30, 0] + rng.normal(0, 6, 4) for x in d]).reshape(-1, 4))
    res = evaluate(gts, dts, ("Car", "Pedestrian", "Cyclist"), gt_right=gtr, dt_right=dtr)
    checked = 0
    for cls in ("Car", "Pedestrian", "Cyclist"):
        for metric in res.metrics:
            for sname in ("official", "loose"):
                fam = {"bev": "bev", "3d": "3d"}.get(metric, "2d")
                mo = OVERLAP_SETS[sname][fam][cls]
                frames = []
                for g, d, gr, dr in zip(gts, dts, gtr, dtr):
                    nd = len(d)
                    if metric == "bev":
                        ov = iou_bev(_box3d(d), _box3d(g))
                    elif metric == "3d":
                        ov = iou_3d(_box3d(d), _box3d(g))
                    else:
                        left = iou_2d(np.array([x.bbox for x in d]).reshape(-1, 4),
                                      np.array([x.bbox for x in g]).reshape(-1, 4))
                        right = iou_2d(dr, gr)
                        ov = {"stereo_right": right, "stereo": np.minimum(left, right)}.get(metric, left)
                    # The devkit's DontCare test uses the metric's own overlap function
                    # (boxoverlap(det, dc, 0)): the DontCare rows' 3D boxes for BEV/3D.
                    dcl = [x for x in g if x.type == "DontCare"]
                    if metric in ("bev", "3d"):
                        fn3 = iou_bev if metric == "bev" else iou_3d
                        dcov = fn3(_box3d(d), _box3d(dcl), criterion=0)
                    else:
                        dcb = np.array([x.bbox for x in dcl]).reshape(-1, 4)
                        dcov = iou_2d(np.array([x.bbox for x in d]).reshape(-1, 4), dcb, criterion=0)
                    hsrc = dr if metric == "stereo_right" else np.array([x.bbox for x in d]).reshape(-1, 4)
                    frames.append({"gt": g, "det": d, "ov": ov.reshape(nd, len(g)).tolist(),
                                   "dcov": dcov.reshape(nd, len(dcl)).tolist(), "det_h": list(hsrc[:, 3] - hsrc[:, 1])})
                for di, diff in enumerate(("easy", "moderate", "hard")):
                    prec, aos = ref_eval_class(frames, cls.lower(), di, mo, metric == "aos")
                    want = aos if metric == "aos" else prec
                    got = res.curves[sname][cls][metric][diff].precision
                    np.testing.assert_allclose(got, want, atol=1e-12, err_msg=f"{sname} {cls} {metric} {diff}")
                    assert res.ap[sname][cls][metric]["R40"][diff] == pytest.approx(np.sum(want[1:]) / 40 * 100)
                    assert res.ap[sname][cls][metric]["R11"][diff] == pytest.approx(np.sum(want[::4]) / 11 * 100)
                    checked += want[0] > 0
    assert checked > 40          # the scenes really produce detections that count
