"""``sc-ros train-refiner``: train the dimension refiner (:mod:`sc_ros.model.refiner`) of a
detector checkpoint and write the checkpoint with the refiner added.

The training examples are the detector's own detections: every image of ``--data`` goes
through the network (decode only), each detection whose left box overlaps a ground-truth
object of its class (2D IoU >= ``--match-iou``) becomes one example (stereo crops around the
*detected* boxes, so the refiner learns on the box errors it will see), with target GT dims -
network dims and, with ``--boxes``, the box-edge corrections to the GT left box and the GT 3D
box projected into the right image (as the stereo AP_2D defines right boxes). Smooth-L1
loss, AdamW with a one-cycle schedule, the mirrored-swapped pair as augmentation (p = 0.5)
and a small brightness / contrast jitter; seeded, so a run repeats.

``--classify`` (several classes): a detection matches a ground-truth object of *any* of the
refiner's classes (the network often reports a person under both Pedestrian and Cyclist, and
the refiner must learn which is right), and a cross-entropy term (weight ``--class-weight``)
trains one logit per class on the matched object's class.

``--cache FILE.npz`` keeps the collected examples: a second run with the same detector (its SHA-256),
folders, classes and matching loads them instead of running the network again (a run with
other settings recollects and overwrites it).

``--val DIR`` (optional) reports the median absolute error of h, w, l before and after the
refiner on another folder's matched detections; the numbers are stored under
``dims_refiner.trained`` in the output checkpoint.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from sc_ros.model.refiner import DIM_NAMES, RefinerConfig
from sc_ros.train.optim import adamw


def collect(det, root: str, split: str | None = None, limit: int | None = None, match_iou: float = 0.5,
            log=None, classes: tuple[str, ...] | None = None, any_class: bool = False) -> dict[str, np.ndarray]:
    """Examples of one KITTI-layout folder: crops (N, 6, h, w) uint8, scalars, net / GT dims,
    detected / GT boxes (left (N, 4), right (N, 4), px), the matched GT class (``cls``) and the
    detected one (``det_cls``); ``classes``: only detections and ground truth of these classes
    (None: every class of the model); ``any_class``: a detection may match ground truth of
    another of these classes (else only its own)."""
    from sc_ros.data.crops import inputs
    from sc_ros.data.kitti import KittiObjectDataset
    from sc_ros.eval.loader import gt_right_boxes
    from sc_ros.geometry.iou import iou_2d

    ds = KittiObjectDataset(root, split=split, classes=None)
    n_img = min(limit, len(ds)) if limit else len(ds)
    names = det.class_names
    wanted = set(names) if classes is None else set(names) & set(classes)
    parts: dict[str, list] = {k: [] for k in ("crops", "scalars", "net", "gt", "box_left", "box_right",
                                              "gt_left", "gt_right", "cls", "det_cls")}
    for i in range(n_img):
        s = ds[i]
        d, bl, br = det.network_detections(s.left, s.right, s.camera)
        d_on = np.array([names[c] in wanted for c in d.class_ids], bool)
        d, bl, br = d.select(d_on), bl[d_on], br[d_on]
        gts = [g for g in s.labels if g.type in wanted]
        if len(d.scores) == 0 or not gts:
            continue
        ov = iou_2d(bl, np.array([g.bbox for g in gts]))
        if not any_class:
            same = np.array([[names[c] == g.type for g in gts] for c in d.class_ids])
            ov = np.where(same, ov, 0.0)
        j = ov.argmax(1)
        keep = ov[np.arange(len(j)), j] >= match_iou
        if not keep.any():
            continue
        cam = s.camera
        crops, scal = inputs(s.left, s.right, cam.fx, cam.fy, cam.baseline, bl[keep], br[keep], d.alpha[keep],
                             d.dims[keep])
        parts["crops"].append(crops)
        parts["scalars"].append(scal)
        parts["net"].append(d.dims[keep].astype(np.float32))
        parts["gt"].append(np.array([gts[k].dims for k in j[keep]], np.float32))
        parts["box_left"].append(bl[keep])
        parts["box_right"].append(br[keep])
        parts["gt_left"].append(np.array([gts[k].bbox for k in j[keep]], np.float64))
        parts["gt_right"].append(gt_right_boxes([gts[k] for k in j[keep]], cam))
        parts["cls"].append(np.array([gts[k].type for k in j[keep]]))
        parts["det_cls"].append(np.array([names[c] for c in d.class_ids[keep]]))
        if log and (i + 1) % 200 == 0:
            log(f"  {root}: {i + 1}/{n_img} images, {sum(len(c) for c in parts['crops'])} examples")
    if not parts["crops"]:
        raise ValueError(f"{root}: no detection matched a ground-truth object (IoU >= {match_iou})")
    return {k: np.concatenate(v) for k, v in parts.items()}


def median_errors(before: np.ndarray, after: np.ndarray, gt: np.ndarray, names) -> dict[str, list[float]]:
    """Median |error| of each column, before -> after."""
    return {n: [float(np.median(np.abs(before[:, k] - gt[:, k]))), float(np.median(np.abs(after[:, k] - gt[:, k])))]
            for k, n in enumerate(names)}


def per_class_errors(classes: np.ndarray, before: np.ndarray, after: np.ndarray, gt: np.ndarray) -> dict[str, dict]:
    """:func:`median_errors` of the dims (h, w, l metres) per class name: ``{cls: {"examples": n,
    "median_abs_error_m": {dim: [before, after]}}}``."""
    classes = np.asarray(classes)
    return {str(c): {"examples": int((classes == c).sum()),
                     "median_abs_error_m": median_errors(before[classes == c], after[classes == c],
                                                         gt[classes == c], DIM_NAMES)}
            for c in sorted(set(classes.tolist()))}


BOX_EDGES = ("left x1", "left y1", "left x2", "left y2", "right x1", "right x2")


def targets(data: dict[str, np.ndarray], cfg: RefinerConfig) -> np.ndarray:
    """Regression targets (N, 3 [+ 6 with boxes]) of :func:`collect` output (the class target,
    with ``classify``, is :func:`~sc_ros.model.refiner.encode_classes` of ``data["cls"]``)."""
    from sc_ros.model.refiner import encode, encode_boxes

    t = encode(data["gt"], data["net"])
    if cfg.boxes:
        t = np.concatenate([t, encode_boxes(data["gt_left"], data["gt_right"], data["box_left"],
                                            data["box_right"])], 1)
    return t


def class_accuracy(probs: np.ndarray, det_cls: np.ndarray, gt_cls: np.ndarray, cfg: RefinerConfig) -> dict:
    """How often the refiner's most probable class is the matched object's, against how often
    the detection's own class is (fractions of the examples)."""
    pick = np.asarray(cfg.classes)[np.argmax(probs, 1)]
    return {"examples": int(len(gt_cls)), "refiner": float(np.mean(pick == gt_cls)),
            "network": float(np.mean(np.asarray(det_cls) == gt_cls))}


def train(data: dict[str, np.ndarray], cfg: RefinerConfig, steps: int = 3000, batch: int = 128, lr: float = 2e-3,
          seed: int = 0, log=None, class_weight: float = 0.05):
    """Train a :class:`DimsRefiner` on :func:`collect` output; returns it in eval mode.
    ``class_weight``: weight of the class cross-entropy beside the smooth-L1 regression (with
    ``cfg.classify``; the regression's loss is ~0.001-0.01 when trained, so a small weight keeps
    the class term from taking over the shared layers)."""
    import torch
    import torch.nn.functional as F

    from sc_ros.model.refiner import DimsRefiner, encode_classes, mirror, mirror_output, to_float

    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    model = DimsRefiner(cfg)
    crops = torch.from_numpy(data["crops"])
    scal = torch.from_numpy(data["scalars"])
    target = torch.from_numpy(targets(data, cfg))
    labels = torch.from_numpy(encode_classes(data["cls"], cfg)) if cfg.classify else None
    n_reg = target.shape[1]
    opt = adamw(model.parameters(), lr=lr / 2, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    model.train()
    t0 = time.perf_counter()
    for it in range(steps):
        idx = torch.randint(0, len(crops), (batch,), generator=gen)
        x, s, y = to_float(crops[idx]), scal[idx], target[idx]
        flip = torch.rand(batch, generator=gen) < 0.5
        if flip.any():
            x[flip], s[flip] = mirror(x[flip], s[flip])
            y[flip] = mirror_output(y[flip], cfg.boxes)
        gain = 1 + 0.2 * (torch.rand(batch, 1, 1, 1, generator=gen) - 0.5)
        bias = 0.2 * (torch.rand(batch, 1, 1, 1, generator=gen) - 0.5)
        out = model(x * gain + bias, s)
        loss = F.smooth_l1_loss(out[:, :n_reg], y, beta=0.05)
        if labels is not None:
            loss = loss + class_weight * F.cross_entropy(out[:, cfg.class_slice], labels[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if log and (it % 250 == 0 or it == steps - 1):
            log(f"  step {it}/{steps} loss {loss.item():.4f} ({time.perf_counter() - t0:.0f} s)")
    return model.eval()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", help="detector checkpoint (default: the shipped model)")
    p.add_argument("--data", required=True, action="append",
                   help="KITTI-layout training folder (e.g. from sc-ros synth); give it again for more folders, "
                        "whose examples are pooled")
    p.add_argument("--split", default=None, help="split file or name of each --data (default: every image)")
    p.add_argument("--val", default=None, help="folder to report the dims' errors on (every image)")
    p.add_argument("--out", required=True, help="output checkpoint (the input plus the refiner)")
    p.add_argument("--apply", default="h", help="comma list of the dims the detector replaces (h,w,l)")
    p.add_argument("--boxes", action="store_true", help="also learn and apply box-edge corrections")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--lr", type=float, default=2e-3, help="peak learning rate")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--match-iou", type=float, default=0.5)
    p.add_argument("--limit", type=int, default=None, help="only the first N images of each --data")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--classify", action="store_true",
                   help="also learn which of its classes each object is (a logit per class; detections match "
                        "ground truth of any of the classes); the detector scales scores by it")
    p.add_argument("--class-weight", type=float, default=0.05, help="weight of the class loss (with --classify)")
    p.add_argument("--cache", default=None, metavar="FILE.npz",
                   help="keep the collected examples here and reuse them on a run with the same inputs")
    p.add_argument("--classes", default=None,
                   help="comma list of the model's classes to train on and apply to (default: all of them); "
                        "a checkpoint may carry one refiner per group of classes")


def _load_cache(path: str, key: dict) -> dict[str, np.ndarray] | None:
    """The examples saved by :func:`_save_cache` under the same ``key``, else None."""
    import json

    p = Path(path)
    if not p.exists():
        return None
    with np.load(p, allow_pickle=False) as z:
        if json.loads(str(z["__key__"])) != key:
            return None
        return {k: z[k] for k in z.files if k != "__key__"}


def _save_cache(path: str, key: dict, data: dict[str, np.ndarray]) -> None:
    """Write the examples and their key atomically (a temporary file renamed into place)."""
    import json
    import os

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".part.npz")
    np.savez(tmp, __key__=np.array(json.dumps(key)), **data)
    os.replace(tmp, p)


def _comma_list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def run(args: argparse.Namespace) -> int:
    import torch

    from sc_ros.model.checkpoint import CheckpointError, write_checkpoint
    from sc_ros.model.refiner import predict
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    def log(msg: str) -> None:
        print(msg, flush=True)

    if args.threads:
        torch.set_num_threads(args.threads)
    src = Path(args.checkpoint or default_model_path())
    try:
        det = StereoDetector(src, dims_refiner=False)
        # trained on (and applied to) the chosen classes of the model (all by default)
        classes = list(det.class_names)
        if args.classes:
            classes = _comma_list(args.classes)
            unknown = [c for c in classes if c not in det.class_names]
            if unknown or not classes:
                raise ValueError(f"--classes {args.classes!r}: {', '.join(unknown) or 'no class'} not among the "
                                 f"model's classes ({', '.join(det.class_names)})")
        cfg = RefinerConfig.from_dict({"apply": _comma_list(args.apply), "boxes": args.boxes, "classes": classes,
                                       "classify": args.classify})
        t0 = time.perf_counter()
        key, data = None, None
        if args.cache:  # what produced the examples (hashing the detector only when it is asked for)
            from sc_ros.model.engines import file_sha256

            key = {"detector_sha256": file_sha256(src),
                   "data": [str(Path(d).resolve()) for d in args.data], "split": args.split, "limit": args.limit,
                   "match_iou": args.match_iou, "classes": classes, "any_class": args.classify}
            data = _load_cache(args.cache, key)
        if data is None:
            parts = [collect(det, root, args.split, args.limit, args.match_iou, log, tuple(classes), args.classify)
                     for root in args.data]
            data = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            if args.cache:
                _save_cache(args.cache, key, data)
        else:
            log(f"examples loaded from {args.cache}")
        log(f"{len(data['crops'])} training examples from {', '.join(args.data)} ({time.perf_counter() - t0:.0f} s)")
        t1 = time.perf_counter()
        model = train(data, cfg, steps=args.steps, batch=args.batch_size, lr=args.lr, seed=args.seed, log=log,
                      class_weight=args.class_weight)
        wall = time.perf_counter() - t1
        record = {"data": [str(d) for d in args.data], "split": args.split, "examples": int(len(data["crops"])),
                  "class_weight": args.class_weight if args.classify else None,
                  "steps": args.steps, "batch_size": args.batch_size, "lr": args.lr, "seed": args.seed,
                  "train_seconds": round(wall, 1), "detector": src.name}
        if args.val:
            v = collect(det, args.val, None, None, args.match_iou, log, tuple(classes), args.classify)
            from sc_ros.model.refiner import box_edges, class_probabilities, decode, decode_boxes

            corr = predict(model, v["crops"], v["scalars"])
            refined = decode(v["net"], corr[:, :3], RefinerConfig(apply=DIM_NAMES, width=cfg.width))
            err = median_errors(v["net"], refined, v["gt"], DIM_NAMES)
            record["val"] = {"data": str(args.val), "examples": int(len(v["crops"])), "median_abs_error_m": err}
            for n, (a, b) in err.items():
                log(f"val {n}: median |error| {a:.3f} -> {b:.3f} m{'' if n in cfg.apply else ' (not applied)'}")
            if len(set(v["cls"])) > 1:  # per class too: one class's gain can hide another's loss
                per = per_class_errors(v["cls"], v["net"], refined, v["gt"])
                record["val"]["per_class"] = per
                for c, r in per.items():
                    log(f"val {c} ({r['examples']}): "
                        + ", ".join(f"{n} {a:.3f} -> {b:.3f} m" for n, (a, b) in r["median_abs_error_m"].items()))
            if cfg.classify:
                acc = class_accuracy(class_probabilities(corr, cfg), v["det_cls"], v["cls"], cfg)
                record["val"]["class_accuracy"] = acc
                log(f"val class: the refiner's most probable class is right for {acc['refiner']:.3f} of "
                    f"{acc['examples']} detections (the detected class: {acc['network']:.3f})")
            if cfg.boxes:
                bl, br = decode_boxes(v["box_left"], v["box_right"], corr[:, cfg.box_slice])
                e = median_errors(box_edges(v["box_left"], v["box_right"]), box_edges(bl, br),
                                  box_edges(v["gt_left"], v["gt_right"]), BOX_EDGES)
                record["val"]["median_abs_box_error_px"] = e
                log("val box edges, median |error| px: "
                    + ", ".join(f"{n} {a:.2f} -> {b:.2f}" for n, (a, b) in e.items()))
    except (CheckpointError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ckpt = torch.load(src, map_location="cpu", weights_only=False)
    ckpt["dims_refiner"] = {"config": cfg.to_dict(), "trained": record,
                            "state": {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}}
    out = write_checkpoint(args.out, ckpt)
    log(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB; refiner applies {', '.join(cfg.apply)}"
        f"{' and box edges' if cfg.boxes else ''})")
    return 0
