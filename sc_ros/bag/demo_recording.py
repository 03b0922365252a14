"""Synthetic stereo recordings with ground truth (``sc-ros bag make-demo``) and their scoring.

Recording layout (rosbag2, MCAP): ``/left/image_rect`` and ``/right/image_rect``
(sensor_msgs/Image bgr8, or with ``compressed`` sensor_msgs/CompressedImage JPEG on
``/left/image_rect/compressed`` ...), ``/left/camera_info``, ``/right/camera_info``, and
``/ground_truth/detections_3d`` (vision_msgs/Detection3DArray, header = the left image's).

Ground truth carries more than a Detection3DArray can say (KITTI's truncation, occlusion
level and 2D box decide the Easy/Moderate/Hard difficulty), so each GT ``Detection3D.id``
holds the object's full KITTI label line, prefixed ``kitti:``. The box fields of the
message itself are the same object in the usual conventions. DontCare regions are not
in the recording (they are no objects), so detections there count as false positives.

With ``sequence`` the frames are one synthetic drive (``data/sequence.py``, sequence 0 of the
seed) instead of independent frames, and ``/odom`` (nav_msgs/Odometry, ``header.frame_id``
``odom``, ``child_frame_id`` ``base_link``: a REP 103 body frame at the left camera, see
``msg_adapters/odometry.py``) carries the rig's pose at every image stamp; GT ids then read
``kitti:<track id>:<label line>``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from msg_adapters import RosbagsFactory, jazzy_typestore
from msg_adapters.camera_info import camera_infos_from_stereo
from msg_adapters.detections import from_detection3d_array, to_detection3d_array
from msg_adapters.image import array_to_image, rgb_to_compressed
from sc_ros.bag.io import AtomicBagWriter, BagReader
from sc_ros.bag.topics import GT_TOPIC, ODOM_TOPIC, OUT_DET2D, OUT_DET3D, PRESETS
from sc_ros.data.kitti_label import format_label_line, label_from_object, object_from_label, parse_label_line

T0_NS = 1_700_000_000_000_000_000
GT_PREFIX = "kitti:"


def _drive_frames(frames: int, seed: int, width: int, height: int, rate_hz: float):
    """(sample, camera pose, track ids) per frame of drive 0 of ``seed``."""
    from sc_ros.data.sequence import SequenceConfig, render_frame, simulate
    from sc_ros.data.synth import SynthConfig

    drive = simulate(seed, 0, SequenceConfig(frames=frames, fps=rate_hz, synth=SynthConfig(width=width, height=height)))
    for i in range(frames):
        fr = render_frame(drive, i)
        yield fr.sample, drive.pose(i), fr.label_obj


def make_demo(out: str, frames: int, seed: int, compressed: bool = False, width: int = 1242, height: int = 375,
              rate_hz: float = 10.0, rig: str | None = None, sequence: bool = False) -> Path:
    """Write ``frames`` synthetic stereo frames (generator seed ``seed``) as an MCAP rosbag2;
    ``rig`` (a preset or spec of :mod:`sc_ros.data.rigs`) replaces the KITTI-like ``width`` x ``height``
    camera (a ``:mono`` rig writes ``mono8`` images); ``sequence``: one drive with ``/odom`` (module
    docstring; KITTI-like camera only)."""
    from tqdm import tqdm

    from msg_adapters.odometry import to_odometry
    from sc_ros.data.synth import SynthConfig, SynthStereoSource

    if sequence and rig:
        raise ValueError("make_demo: a drive (sequence) uses the KITTI-like camera; leave out rig")
    mono = False
    if rig:
        from sc_ros.data.rigs import parse_rig

        mono = parse_rig(rig).mono          # a bad name or spec fails here, before the bag is opened
    store = jazzy_typestore()
    f = RosbagsFactory(store)
    if sequence:
        src = _drive_frames(frames, seed, width, height, rate_hz)
    else:
        src = ((s, None, None) for s in SynthStereoSource(seed=seed, n_frames=frames, width=width, height=height,
                                                          config=SynthConfig(width=width, height=height, rig=rig)))
    topics = dict(PRESETS["default"])
    wr = AtomicBagWriter(out, store)
    try:
        for i in tqdm(range(frames), unit="frame", disable=not sys.stderr.isatty()):
            s, pose, track_ids = next(src)
            t = T0_NS + int(round(i * 1e9 / rate_hz))
            stamp = f.new("builtin_interfaces/msg/Time", sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)
            hl = f.new("std_msgs/msg/Header", stamp=stamp, frame_id="stereo_left_optical")
            hr = f.new("std_msgs/msg/Header", stamp=stamp, frame_id="stereo_right_optical")
            li, ri = camera_infos_from_stereo(s.camera, hl, hr, factory=f)
            wr.write(topics["left_info"], "sensor_msgs/msg/CameraInfo", t, li)
            wr.write(topics["right_info"], "sensor_msgs/msg/CameraInfo", t, ri)
            for side, img, h in (("left", s.left, hl), ("right", s.right, hr)):
                if compressed:
                    wr.write(topics[f"{side}_image"] + "/compressed", "sensor_msgs/msg/CompressedImage", t,
                             rgb_to_compressed(img, "jpeg", h, quality=92, factory=f))
                elif mono:                  # a grey rig's driver publishes mono8
                    wr.write(topics[f"{side}_image"], "sensor_msgs/msg/Image", t,
                             array_to_image(np.ascontiguousarray(img[..., 0]), "mono8", h, f))
                else:
                    wr.write(topics[f"{side}_image"], "sensor_msgs/msg/Image", t,
                             array_to_image(np.ascontiguousarray(img[..., ::-1]), "bgr8", h, f))
            keep = [k for k, lab in enumerate(s.labels) if lab.type != "DontCare"]
            gt = [s.labels[k] for k in keep]
            msg = to_detection3d_array([object_from_label(lab) for lab in gt], hl, f)
            for det, lab, k in zip(msg.detections, gt, keep):
                det.id = GT_PREFIX + (f"{track_ids[k]}:" if track_ids else "") + format_label_line(lab)
            wr.write(GT_TOPIC, "vision_msgs/msg/Detection3DArray", t, msg)
            if pose is not None:
                ho = f.new("std_msgs/msg/Header", stamp=stamp, frame_id="odom")
                wr.write(ODOM_TOPIC, "nav_msgs/msg/Odometry", t, to_odometry(pose, ho, "base_link", "body", factory=f))
    except BaseException:
        wr.abort()
        raise
    return wr.close()


def gt_label_text(det_id: str) -> str:
    """The KITTI label line of a GT ``Detection3D.id`` (``kitti:[<track id>:]<line>``)."""
    body = det_id[len(GT_PREFIX):]
    head, sep, rest = body.partition(":")
    return rest if sep and head.lstrip("-").isdigit() else body


def gt_track_id(det_id: str) -> int | None:
    """The track id of a GT ``Detection3D.id`` of a drive recording (None for single frames)."""
    head, sep, _ = det_id[len(GT_PREFIX):].partition(":")
    return int(head) if sep and head.lstrip("-").isdigit() else None


def _by_stamp(path: str, topic: str, store) -> dict[int, object]:
    out = {}
    with BagReader(path) as r:
        if topic not in r.topics:
            return out
        for raw in r.messages(topics=[topic]):
            msg = store.deserialize_cdr(raw.data, raw.msgtype)
            out[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = msg
    return out


PR_IOU_3D = 0.5  # KITTI's loose Car threshold: a detection counts if its 3D box overlaps a GT box this much


def precision_recall(gt_frames, dt_frames, cls: str = "Car", iou_min: float = PR_IOU_3D, metric: str = "3d") -> dict:
    """Precision and recall of ``cls`` detections at the score threshold they were published with.

    Per frame, detections (highest score first) take the unmatched ground-truth object of the
    same class with the largest IoU (``metric``: "3d" boxes, or "2d" left-image boxes), if that
    is >= ``iou_min``; every other detection is a false positive. All ground-truth objects of
    the class count, whatever their difficulty (the recording holds no DontCare regions, so
    nothing is ignored). Returns tp, fp, fn,
    precision, recall, and the depth (m) of the farthest GT object and false positive."""
    from sc_ros.geometry.iou import iou_2d, iou_3d

    def overlap(d, g):
        if metric == "2d":
            return iou_2d(np.array([x.bbox for x in d]), np.array([x.bbox for x in g]))
        return iou_3d(np.array([[*x.location, *x.dims, x.rotation_y] for x in d]),
                      np.array([[*x.location, *x.dims, x.rotation_y] for x in g]))

    tp = fp = fn = 0
    far_gt, far_fp = 0.0, 0.0
    for g, d in zip(gt_frames, dt_frames):
        g = [x for x in g if x.type == cls]
        d = sorted((x for x in d if x.type == cls), key=lambda x: -x.score)
        far_gt = max([far_gt] + [float(x.location[2]) for x in g])
        taken = np.zeros(len(g), bool)
        iou = overlap(d, g) if g and d else None
        for j, x in enumerate(d):
            if iou is not None:
                cand = np.where(taken, -1.0, iou[j])
                i = int(np.argmax(cand))
                if cand[i] >= iou_min:
                    taken[i] = True
                    tp += 1
                    continue
            fp += 1
            far_fp = max(far_fp, float(x.location[2]))
        fn += int((~taken).sum())
    return {"class": cls, "metric": metric, "iou_min": iou_min, "tp": tp, "fp": fp, "fn": fn,
            "precision": tp / (tp + fp) if tp + fp else float("nan"),
            "recall": tp / (tp + fn) if tp + fn else float("nan"),
            "farthest_gt_m": far_gt, "farthest_false_positive_m": far_fp}


def score_against_ground_truth(gt_bag: str, det_bag: str, classes=("Car",)) -> dict:
    """AP (KITTI protocol) of the detections in ``det_bag`` against the GT topic of ``gt_bag``,
    frames matched by header stamp; the median depth error of matched Car detections; and
    precision/recall of the published Car detections (:func:`precision_recall`)."""
    from sc_ros.eval.kitti import evaluate
    from sc_ros.geometry.iou import iou_bev

    store = jazzy_typestore()
    gts = _by_stamp(gt_bag, GT_TOPIC, store)
    dets = _by_stamp(det_bag, OUT_DET3D, store)
    boxes = _by_stamp(det_bag, OUT_DET2D, store)  # left boxes, same order as the 3D detections
    stamps = sorted(gts)
    gt_labels, dt_labels, dz = [], [], []
    for st in stamps:
        g = [parse_label_line(gt_label_text(d.id), f"{gt_bag}:{st}") for d in gts[st].detections
             if d.id.startswith(GT_PREFIX)]
        objs = from_detection3d_array(dets[st]) if st in dets else []
        for o, d2 in zip(objs, boxes[st].detections if st in boxes else []):
            c, sx, sy = d2.bbox.center.position, d2.bbox.size_x, d2.bbox.size_y
            o.box_left = np.array([c.x - sx / 2, c.y - sy / 2, c.x + sx / 2, c.y + sy / 2])
        dl = [label_from_object(o) for o in objs]
        gt_labels.append(g)
        dt_labels.append(dl)
        cars_g = [x for x in g if x.type == "Car"]
        cars_d = [x for x in dl if x.type == "Car"]
        if cars_g and cars_d:
            a = np.array([[*x.location, *x.dims, x.rotation_y] for x in cars_g])
            b = np.array([[*x.location, *x.dims, x.rotation_y] for x in cars_d])
            iou = iou_bev(a, b)
            for i in range(len(cars_g)):
                j = int(np.argmax(iou[i]))
                if iou[i, j] > 0.1:
                    dz.append(abs(b[j, 2] - a[i, 2]))
    return {"frames": len(stamps), "frames_with_detections": sum(1 for s in stamps if s in dets),
            "gt_labels": gt_labels, "dt_labels": dt_labels,
            "median_depth_error_m": float(np.median(dz)) if dz else float("nan"), "matched_cars": len(dz),
            "pr": precision_recall(gt_labels, dt_labels),
            "pr_2d": precision_recall(gt_labels, dt_labels, metric="2d"),
            "result": evaluate(gt_labels, dt_labels, classes) if stamps else None}
