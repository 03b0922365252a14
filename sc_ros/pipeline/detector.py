"""StereoDetector: (left, right, StereoCamera) -> list[Object3D]. One code path for the CLI,
the node and the bag tools.

Stages (timed in ``last_timing``, milliseconds):

1. preprocess: camera normalisation (:mod:`sc_ros.pipeline.camera_input`): both images are
   resampled so that the camera's focal length becomes the model's training focal length
   (stored with the checkpoint's training config; 360.77 px for the shipped model, KITTI's at
   half size), padded at the right and bottom to the network stride (the whole field of view,
   nothing cropped), within a pixel budget (``max_input_pixels``); results are mapped back to
   native pixels with the resize's pixel-centre convention, columns and rows each with their
   own scale. KITTI's 1242x375 becomes 621x188 in a 640x192 input, as the stage-6 model was
   trained; a 1280x720 camera with fx 700 becomes 660x371 in 672x384. An explicit
   ``input_size`` instead fits every image into that fixed input (benchmarks, export).
2. network: one forward over the stereo pair on the chosen backend (``backend``: auto | torch |
   openvino | onnxruntime; :mod:`sc_ros.model.engines`), fastest precision the CPU offers.
3. decode: centre peaks, left/right boxes, dims, alpha, vertices (network-input pixels),
   mapped back to camera pixels.
4. keypoints + solve: perspective keypoint from alpha (nearest bottom vertex, no classifier);
   Gauss-Newton on the 7 constraints (box, right box columns, keypoint column) with the
   camera's full P matrices, at the camera image's native resolution. Keypoint strategies
   (``keypoint_strategy``; default the checkpoint's head set):

   - ``four`` (the paper): the perspective vertex, picked among the four predicted bottom
     vertices by the angle logic, is the 7th constraint; the two predicted boundary
     vertices bound the dense-alignment region.
   - ``one``: the perspective keypoint as the 7th constraint only; alignment bounds from
     the projected 3D box.
   - ``none``: the 6 box constraints (a centre-depth network's depth starts the solve).
   - ``all_vertices`` (not in the paper, kept for comparison): all four vertices' u and v
     as 8 more rows. Reading of the paper: its "four" means four vertices *detected*, with
     the 7-constraint solve; feeding every vertex row into the solve carries the vertex
     regression error (the v rows especially: a bottom vertex's row fixes depth through
     the ground plane) into x, z and theta, and measured worse (models/README.md).
   Orientation (``orientation``): ``network`` (default: theta held at the network's alpha
   plus the ray angle; x, y, z solved) or ``solve`` (the paper: theta is a fourth unknown
   of the solve, started from the network's alpha). A departure from the paper, chosen on
   a tuning set and confirmed on the val set: the network's angle is closer to the truth
   than the solved one, and holding it nearly doubles AP_3D (models/README.md).
   Objects with degenerate boxes or a solve residual above ``solve_max_residual_px`` are
   dropped and counted in ``last_timing`` (``dropped_invalid_measurements``,
   ``dropped_invalid_solves``).
5. screening: Algorithm 1 (column depth line) flags heavily occluded objects. Only confident
   detections (``occluder_min_score``) hide others, and *twins* never hide each other: two
   detections of two classes of one ``TWIN_CLASSES`` group (Pedestrian + Cyclist) whose left
   boxes overlap by ``TWIN_IOU`` (0.7) or more report one object (the model often gives a person
   both classes with one box; the two depths differ by the classes' box lengths), so neither
   screens the other nor masks the other's alignment pixels. Not in the paper (one class per
   object there). Before this rule the nearer report screened the farther one or took all its
   pixels, and the farther one kept the solve's depth: on two tuning sets (seeds 559 and 561,
   300 KITTI-rig frames each) Cyclist AP_3D@0.5 7.37 -> 12.97 and 4.44 -> 12.88, Pedestrian
   20.37 -> 20.45 and 11.77 -> 13.08, cars unchanged (models/README.md). Two detections of one
   class are never twins: a car right behind another has about the same box and does hide it.
6. alignment: dense photometric alignment on the full-resolution images, for ``screened``
   (visible objects only, the paper's method), ``all`` or ``none``, over a metric depth window
   (``align_window_fraction`` of the depth, at least ``align_window_min_m``) widened on an edge
   minimum; objects still on an edge stay unrefined (``align_edge_unrefined`` counts them).
   ``align_pixel_budget`` bounds the pixels of all objects of a frame together (each object at
   most 2000, ``geometry.align`` step 1), so a crowded frame's alignment time stays bounded.
7. score: with alignment on, a detection it did not refine (screened as occluded, its best on a
   window edge, too few pixels) keeps the solve's coarser 3D box, so its published score is the
   centre score times ``unrefined_score_factor`` (default 0.7; 1 = the plain centre score). Not
   in the paper: its score is the 2D heatmap's, which ranks a well-placed and a badly placed 3D
   box alike. On two tuning sets (seeds 557 and 558, KITTI rig) it raised Car AP_3D@0.7 by 1.2
   and 0.5 and AP_3D@0.5 by 1.4 and 1.5 (models/README.md). Thresholds (``score_threshold``,
   per class, ``occluder_min_score``) judge the centre score before this factor.
   A refiner trained with ``classify`` (``sc_ros.model.refiner``) multiplies the score by its
   probability of the detection's own class: of a Pedestrian / Cyclist twin pair the wrong
   class drops in rank (the network's class scores barely tell the two apart). Not in the paper.
   Then the depth confidence (``depth_confidence`` w, default 0.5; 0 = off): the score is
   multiplied by ``(1 - w) + w * P``, ``P = erf(t / (sqrt(2) * s))`` the chance that the box's
   depth error stays within ``t`` = a quarter of its length (metres) when it has a standard
   deviation ``s = z^2 * 0.15 px / (f * b)`` (the rig's stereo depth noise for 0.15 px of
   disparity, about what the alignment reaches on cars). So a box whose depth the rig cannot
   resolve to its own size ranks below an equally scored one it can: a pedestrian's 0.8 m box
   at 30 m on the KITTI rig (``P`` 0.44), any object beyond a few metres on a 0.06 m baseline.
   ``Object3D.detection_score`` keeps the score before this factor: the tracker's score floor
   judges it (the floor was set on that scale; judged on the published score, far people fell
   below it and Pedestrian HOTA lost 7 points on held-out drives). Not in the paper (its score
   is the heatmap's). Chosen on two 300-frame tuning sets (seeds
   559 and 561, KITTI rig): every AP moved up on both (Car AP_3D@0.7 +0.2 / +0.3, Pedestrian
   AP_3D@0.5 +1.1 / +1.6, Cyclist +1.7 / +1.6, Pedestrian AP_2D +0.7 / +3.8; models/README.md).

Between decode and the solve, a checkpoint that carries a refiner (:mod:`sc_ros.model.refiner`,
not in the paper) corrects the box edges and the dims it was trained to correct from
full-resolution stereo crops of each detection (``dims_refiner`` option, on by default; timed
as ``dims_refiner``). The solve and the alignment then use the refined boxes and dims.
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from sc_ros.geometry import box3d
from sc_ros.geometry.align import PIXEL_BUDGET, align_boxes, surface_for
from sc_ros.geometry.camera import StereoCamera, depth_sigma
from sc_ros.geometry.iou import iou_2d
from sc_ros.geometry.keypoints import boundary_vertex_indices, perspective_keypoint_index
from sc_ros.geometry.object3d import Object3D
from sc_ros.geometry.occlusion import screen_occlusion
from sc_ros.geometry.solver import solve_boxes
from sc_ros.pipeline.camera_input import DEFAULT_MAX_INPUT_PIXELS, InputPlan, plan_input, resample, training_focal
from sc_ros.pipeline.resources import default_model_path as default_model_path  # the shipped model

ALIGN_MODES = ("none", "all", "screened")
KEYPOINT_STRATEGIES = ("four", "one", "none", "all_vertices")
ORIENTATION_MODES = ("solve", "network")
_CHOICES = {"dense_alignment": ALIGN_MODES, "keypoint_strategy": KEYPOINT_STRATEGIES,
            "orientation": ORIENTATION_MODES}
# Residual gate of the box solve (RMS px for boxes up to 100 px tall, scaled with taller ones;
# chosen from the shipped model's residuals, geometry.solver).
SOLVE_MAX_RESIDUAL_PX = 20.0
UNREFINED_SCORE_FACTOR = 0.7      # module doc, step 7
DEPTH_CONFIDENCE = 0.5            # module doc, step 7: weight of the depth term
OCCLUSION_MIN_ROW_OVERLAP = 0.3   # geometry.occlusion, "Rows": a nearer box hides another only over 30 % of its rows
# module doc, step 5: classes whose detections on one box report one object (twins)
TWIN_CLASSES = (("Pedestrian", "Cyclist"),)
TWIN_IOU = 0.7
DEPTH_TOLERANCE_FRACTION = 0.25   # of the box length (m)
DEPTH_DISPARITY_SIGMA_PX = 0.15   # the alignment's disparity noise (px) behind s
ALIGN_PIXEL_BUDGET = PIXEL_BUDGET  # module doc, step 6 (12000 since session 17, models/README.md)


def parse_class_scores(value) -> dict[str, float]:
    """Per-class score thresholds from a mapping or the text ``"Pedestrian=0.15,Cyclist=0.2"``
    (the form a ROS string parameter and a command line carry; empty = none). Raises
    ValueError naming the bad entry."""
    if isinstance(value, dict):
        items = list(value.items())
    elif isinstance(value, str):
        items = []
        for part in (p.strip() for p in value.split(",")):
            if not part:
                continue
            name, eq, num = part.partition("=")
            if not eq or not name.strip():
                raise ValueError(f"class score threshold {part!r}: expected CLASS=SCORE")
            items.append((name.strip(), num.strip()))
    else:
        raise ValueError(f"class score thresholds: expected CLASS=SCORE,... or a mapping, got {value!r}")
    out = {}
    for name, v in items:
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"class score threshold {name}={v!r}: not a number") from None
        if isinstance(v, bool) or not 0.0 <= f <= 1.0:
            raise ValueError(f"class score threshold {name}={v!r}: must be a score in 0..1")
        out[str(name)] = f
    return out


@dataclasses.dataclass
class Preprocessed:
    """Network-input images (H_in x W_in x 3 uint8) and the scales (sx, sy) that map camera
    pixels to them."""

    left: np.ndarray
    right: np.ndarray
    scale: tuple[float, float]
    plan: InputPlan | None = None


@dataclasses.dataclass
class FrameWork:
    """One batch of stereo pairs between the detector's stages (:meth:`StereoDetector.prepare`,
    ``infer``, ``finish``): the camera images, their network inputs, the decoded detections and
    the frame's own stage times (ms, ``StereoDetector.last_timing``'s keys)."""

    lefts: list
    rights: list
    cameras: list
    pre: list[Preprocessed]
    tensors: tuple | None
    dets: list | None = None
    results: list | None = None
    timing: dict = dataclasses.field(default_factory=dict)

    @property
    def input_plan(self) -> InputPlan | None:
        """The first pair's camera normalisation (None with a fixed input size)."""
        return self.pre[0].plan if self.pre else None


def fit_to_input(img: np.ndarray, width: int, height: int,
                 content: tuple[int, int] | None = None) -> tuple[np.ndarray, tuple[float, float]]:
    """Scale down (never up) to fit ``content`` (width, height; default the input size), then
    pad right/bottom with black to ``width`` x ``height``. Returns the padded image and the
    scales (sx, sy) actually applied (``round`` makes them differ slightly: 1242x375 -> 621x188
    is sx 0.5, sy 0.50133)."""
    cw, ch = content if content is not None else (width, height)
    cw, ch = min(int(cw), width), min(int(ch), height)
    h, w = img.shape[:2]
    s = min(1.0, cw / w, ch / h)
    nw, nh = (min(cw, max(1, round(w * s))), min(ch, max(1, round(h * s)))) if s < 1.0 else (w, h)
    plan = InputPlan((nw / w, nh / h), (nw, nh), (width, height), False)
    return resample(img, plan), plan.scale


class StereoDetector:
    """Stereo CenterNet detector.

    ``checkpoint``: path of a checkpoint written by ``sc-ros train``. Options (all live via
    :meth:`set_options`, except ``precision``/``input_size``/``backend``): ``score_threshold`` (centre
    heatmap, default from the checkpoint, 0.25), ``keypoint_threshold`` (vertex heatmap,
    0.1), ``max_detections`` (top-K), ``dense_alignment`` (none | all | screened),
    ``align_window_fraction`` / ``align_window_min_m`` (the alignment's depth window: the solved
    depth +- max(fraction * z, min) metres, widened on an edge minimum; ``geometry.align`` step 4),
    ``align_search_step_px`` (the coarse disparity step, pixels), ``align_pixel_budget`` (pixels of
    all aligned objects of a frame together, module doc step 6), ``solve_max_residual_px`` (the
    solve's residual gate, RMS pixels: objects above it are dropped), ``keypoint_strategy`` (four | one | none |
    all_vertices, module doc; default the checkpoint's), ``orientation`` (solve | network,
    module doc), ``dims_refiner`` (bool: apply the checkpoint's dimension refiner, if it has
    one), ``max_input_pixels`` (pixel budget of the camera-normalised input, 0 = none),
    ``occluder_min_score`` (only detections of this centre score or more hide others: they paint
    the occlusion screening, mask farther objects' alignment pixels and share the alignment's
    pixel budget; default the checkpoint's centre threshold, so that a lower
    ``score_threshold`` only adds detections and leaves the confident ones as they were),
    ``class_priors`` (name -> (L, W, H) m) overriding the checkpoint's, ``class_score_thresholds``
    (name -> score, or the text ``"Pedestrian=0.15,Cyclist=0.2"``; default the checkpoint's
    ``class_thresholds``): per class, the centre score a detection needs instead of
    ``score_threshold`` (names the model lacks have no effect; ``""`` = the checkpoint's),
    ``unrefined_score_factor`` (0..1: the published score of a detection the alignment did not
    refine is its centre score times this; module doc, step 7), ``depth_confidence`` (0..1: the
    weight of the depth term of the published score, 0 = off; module doc, step 7),
    ``occlusion_min_row_overlap`` (0..1: a nearer confident box hides another in the occlusion
    screening only where it covers this fraction of the other's rows; 0 = the paper's columns
    only; ``geometry.occlusion``, "Rows").
    """

    def __init__(self, checkpoint: str | os.PathLike, device: str = "cpu", precision: str = "auto",
                 input_size: tuple[int, int] | None = None, backend: str = "auto", log=None, **options):
        from sc_ros.model.checkpoint import load_model
        from sc_ros.model.infer import Predictor

        self.device = device
        if device.startswith("cuda"):
            import torch

            if not torch.cuda.is_available():
                raise RuntimeError(f"device {device!r} requested but CUDA is not available")
        model, meta = load_model(checkpoint, device=device)
        self.meta = meta
        cfg = meta["config"]
        if input_size is not None:
            cfg = dataclasses.replace(cfg, input_width=int(input_size[0]), input_height=int(input_size[1]))
        self.cfg = cfg
        # An explicit input_size means "fit that fixed input" (no camera normalisation).
        self.fixed_input = input_size is not None
        self.train_focal = training_focal(meta)
        self.last_input: InputPlan | None = None
        # backend, precision and the conversion cache: the Predictor's business (sc_ros.model.engines)
        self.predictor = Predictor(model, cfg, precision=precision, device=device, backend=backend,
                                   checkpoint=checkpoint, log=log)
        # one refiner per group of classes (RefinerConfig.classes, disjoint); each runs like the
        # network: same backend, device and precision
        self.refiners = list(meta.get("dims_refiners") or [])
        self._refiner_runs = [self.predictor.refiner_runner(r, "refiner" if i == 0 else f"refiner{i}")
                              for i, r in enumerate(self.refiners)]
        self.options = {
            "score_threshold": cfg.center_threshold, "keypoint_threshold": cfg.vertex_threshold,
            "max_detections": cfg.max_objects, "dense_alignment": "screened", "align_window_fraction": 0.15,
            "align_window_min_m": 1.0, "align_search_step_px": 0.75, "align_pixel_budget": ALIGN_PIXEL_BUDGET,
            "keypoint_strategy": cfg.keypoints,
            "orientation": "network", "dims_refiner": True, "solve_max_residual_px": SOLVE_MAX_RESIDUAL_PX,
            "max_input_pixels": DEFAULT_MAX_INPUT_PIXELS,
            # only detections this confident hide others (screening, alignment mask and budget)
            "occluder_min_score": cfg.center_threshold,
            "class_score_thresholds": dict(cfg.class_thresholds),
            "unrefined_score_factor": UNREFINED_SCORE_FACTOR,
            "depth_confidence": DEPTH_CONFIDENCE,
            "occlusion_min_row_overlap": OCCLUSION_MIN_ROW_OVERLAP,
        }
        self.last_timing: dict[str, float] = {}
        self.set_options(**options)

    @property
    def refiner(self):
        """The checkpoint's first refiner (the only one of most checkpoints), or None."""
        return self.refiners[0] if self.refiners else None

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.cfg.class_names

    def set_options(self, **options) -> None:
        """Change thresholds / alignment settings; effective on the next call."""
        for k, v in options.items():
            if k == "class_priors":
                self.cfg = dataclasses.replace(self.cfg, class_priors={**self.cfg.class_priors, **v})
                self.predictor.cfg = self.cfg
                continue
            if k not in self.options:
                raise ValueError(f"unknown detector option {k!r} (options: {', '.join(self.options)})")
            if k == "class_score_thresholds":
                v = parse_class_scores(v) if v != "" else dict(self.cfg.class_thresholds)
            if k == "max_input_pixels" and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
                raise ValueError(f"max_input_pixels must be an integer >= 0 (0 = no budget), got {v!r}")
            if k == "align_pixel_budget" and (isinstance(v, bool) or not isinstance(v, int) or v < 100):
                raise ValueError(f"align_pixel_budget must be an integer >= 100 (pixels), got {v!r}")
            if k in ("score_threshold", "occluder_min_score", "unrefined_score_factor", "depth_confidence",
                     "occlusion_min_row_overlap") and (
                    isinstance(v, bool) or not 0.0 <= float(v) <= 1.0):
                what = "a fraction of the box's rows" if k == "occlusion_min_row_overlap" else "a score"
                raise ValueError(f"{k} must be {what} in 0..1, got {v!r}")
            if k == "dims_refiner" and not isinstance(v, bool):
                raise ValueError(f"dims_refiner must be true or false, got {v!r}")
            if k in _CHOICES and v not in _CHOICES[k]:
                raise ValueError(f"{k} must be one of {_CHOICES[k]}, got {v!r}")
            self.options[k] = v

    # ---- public entries ---------------------------------------------------------------------
    def detect(self, left: np.ndarray, right: np.ndarray, camera: StereoCamera) -> list[Object3D]:
        """Detect objects in one rectified stereo pair (uint8 HxWx3 RGB, camera at that size)."""
        return self.detect_batch([left], [right], [camera])[0]

    def detect_batch(self, lefts, rights, cameras) -> list[list[Object3D]]:
        """Several stereo pairs in one network forward (each pair may have its own size/camera)."""
        work = self.finish(self.infer(self.prepare(lefts, rights, cameras)))
        self.last_timing = work.timing
        return work.results

    # ---- the three stages, for callers that run them on separate threads (a pipelined node):
    # prepare (numpy/OpenCV), infer (the backend; torch, OpenVINO and onnxruntime release the
    # GIL while they compute), finish (the geometry). Each touches only its FrameWork, so frame
    # n+1 may be in prepare while frame n is in infer and frame n-1 in finish; ``set_options``
    # between them takes effect at the next stage that reads the option.
    def prepare(self, lefts, rights, cameras) -> FrameWork:
        """Stage 1: check the pairs, camera-normalise them, build the input tensors."""
        t0 = time.perf_counter()
        pre = []
        for left, right, cam in zip(lefts, rights, cameras):
            _check_pair(left, right, cam)
            pre.append(self.preprocess(left, right, cam))
        pre = _common_size(pre)
        tensors = (self._tensor([p.left for p in pre]), self._tensor([p.right for p in pre]))
        work = FrameWork(list(lefts), list(rights), list(cameras), pre, tensors)
        work.timing["preprocess"] = (time.perf_counter() - t0) * 1e3
        return work

    def infer(self, work: FrameWork) -> FrameWork:
        """Stage 2: the network forward on the backend and the decode of its head maps."""
        t1 = time.perf_counter()
        out = self.predictor.forward(*work.tensors)
        work.tensors = None  # the input is no longer needed; do not hold it across the queue
        _mask_padding(out, work.pre)
        t2 = time.perf_counter()
        work.dets = self._decode(out, [c.baseline for c in work.cameras])
        t3 = time.perf_counter()
        work.timing["network"] = (t2 - t1) * 1e3
        work.timing["decode"] = (t3 - t2) * 1e3
        return work

    def finish(self, work: FrameWork) -> FrameWork:
        """Stage 3: refiner, keypoints, solve, screening and alignment at native resolution;
        fills ``work.results`` (one list of objects per pair) and ``work.timing``."""
        t2 = time.perf_counter()
        timing = {"dims_refiner": 0.0, "solve": 0.0, "screening": 0.0, "alignment": 0.0,
                  "invalid_measurements": 0, "invalid_solves": 0, "align_edge": 0}
        results = []
        for d, p, left, right, cam in zip(work.dets, work.pre, work.lefts, work.rights, work.cameras):
            results.append(self._geometry(d, p.scale, left, right, cam, timing))
        t4 = time.perf_counter()
        geometry_ms = (t4 - t2) * 1e3
        tm = work.timing
        tm.update({
            "dims_refiner": timing["dims_refiner"] * 1e3, "keypoints_solve": timing["solve"] * 1e3,
            "screening": timing["screening"] * 1e3, "alignment": timing["alignment"] * 1e3,
            "postprocess": tm["decode"] + geometry_ms,
            # the frame's own processing: the sum of its stages (waits between threads excluded)
            "total": tm["preprocess"] + tm["network"] + tm["decode"] + geometry_ms,
            "objects": float(sum(len(r) for r in results)),
            # counts: objects dropped for invalid boxes / an invalid solve (residual gate, no
            # depth), and aligned objects left unrefined on an alignment-window edge
            "dropped_invalid_measurements": float(timing["invalid_measurements"]),
            "dropped_invalid_solves": float(timing["invalid_solves"]),
            "align_edge_unrefined": float(timing["align_edge"]),
        })
        work.results = results
        return work

    def network_detections(self, left: np.ndarray, right: np.ndarray, camera: StereoCamera):
        """The decoded network output of one pair before any geometry: ``(d, box_left,
        box_right)`` with ``d`` the raw :class:`Detections2D3D` (network-input pixels) and the
        boxes in camera pixels, clipped to the image (what the later stages use)."""
        _check_pair(left, right, camera)
        p = self.preprocess(left, right, camera)
        d = self._decode(self.predictor.forward(self._tensor([p.left]), self._tensor([p.right])), [camera.baseline])[0]
        return (d, *_camera_boxes(d, p.scale, camera))

    def preprocess(self, left: np.ndarray, right: np.ndarray, camera: StereoCamera) -> Preprocessed:
        """Both images camera-normalised and padded to the network stride (stage 1; module doc)."""
        if self.fixed_input:
            size = (self.cfg.input_width, self.cfg.input_height)
            lp, s = fit_to_input(left, *size)
            rp, _ = fit_to_input(right, *size)
            return Preprocessed(lp, rp, s)
        plan = plan_input(left.shape[1], left.shape[0], camera.fx, camera.fy, self.train_focal,
                          int(self.options["max_input_pixels"]))
        self.last_input = plan
        return Preprocessed(resample(left, plan), resample(right, plan), plan.scale, plan)

    # ---- internals ---------------------------------------------------------------------------
    def _decode(self, out, baselines: list[float]):
        """Head maps -> per-image detections with the current thresholds (stage 3); right boxes
        at each rig's baseline (``ModelConfig.disparity_baseline_m``)."""
        from sc_ros.model.decode import decode

        # decoded at the lowest threshold in use, then each class held to its own
        base = float(self.options["score_threshold"])
        per_class = np.array([self.options["class_score_thresholds"].get(n, base) for n in self.cfg.class_names])
        dets = decode(out, self.cfg, center_threshold=float(per_class.min()),
                      vertex_threshold=float(self.options["keypoint_threshold"]),
                      k=int(self.options["max_detections"]), baseline_m=baselines)
        if np.all(per_class == base):
            return dets
        return [d.select(d.scores >= per_class[d.class_ids]) for d in dets]

    def _tensor(self, images):
        from sc_ros.model.network import images_to_tensor

        return images_to_tensor(images)

    def _geometry(self, d, s: tuple[float, float], left, right, cam: StereoCamera, timing: dict) -> list[Object3D]:
        n = len(d.scores)
        if n == 0:
            return []
        t0 = time.perf_counter()
        W = cam.width
        bl, br = _camera_boxes(d, s, cam)
        dims = d.dims
        # a classifying refiner's probability of each detection's own class (step 7)
        class_factor = np.ones(n)
        if self.refiners and self.options["dims_refiner"]:
            from sc_ros.model.refiner import refine

            # each refiner on the classes it was trained on (RefinerConfig.classes; disjoint, checked
            # at load, so no detection is refined twice)
            names = self.cfg.class_names
            dims = np.array(dims, np.float64)
            for refiner, run in zip(self.refiners, self._refiner_runs):
                on = np.array([names[int(c)] in refiner.cfg.classes for c in d.class_ids], bool)
                if on.any():
                    r = refine(refiner, left, right, cam.fx, cam.fy, cam.baseline, bl[on], br[on], d.alpha[on],
                               d.dims[on], run=run)
                    dims[on], bl[on], br[on] = r.dims, r.box_left, r.box_right
                    if r.class_probs is not None:
                        own = [refiner.cfg.classes.index(names[int(c)]) for c in d.class_ids[on]]
                        class_factor[on] = r.class_probs[np.arange(len(own)), own]
            bl, br = box3d.clip_boxes(bl, W, cam.height), box3d.clip_boxes(br, W, cam.height)
        ta = time.perf_counter()
        verts = _unscale(d.vertices, s)
        thr = float(self.options["keypoint_threshold"])
        strategy = self.options["keypoint_strategy"]
        if d.vertices.shape[1] == 0:
            strategy = "none"  # the network has no keypoint heads
        u_p_all, kp = perspective_keypoint(verts, d.vertex_scores, d.alpha, thr)
        four = verts.shape[1] == 4
        u_p, vertices, vmask = None, None, None
        if strategy != "none":
            u_p = u_p_all
        if strategy == "all_vertices" and four:
            vertices, vmask = verts, d.vertex_scores >= thr
        init = None
        if np.all(np.isfinite(d.depth)) and len(d.depth) == n:  # "none" model: centre depth head
            cx, cy = (bl[:, 0] + bl[:, 2]) / 2, bl[:, 3]
            z = d.depth
            init = cam.backproject_left(cx, cy, z)
        # orientation "network" holds the network's observation angle: theta = alpha + the
        # ray angle follows the solved position (one solve of x, y, z); "solve" frees theta.
        hold = self.options["orientation"] == "network"
        sol = solve_boxes(cam, bl, br, u_p, dims, d.alpha, kp, vertices=vertices, vertex_mask=vmask,
                          init_location=init, fixed_alpha=d.alpha if hold else None,
                          max_residual_px=float(self.options["solve_max_residual_px"]))
        loc, ry = sol.location, sol.rotation_y
        tb = time.perf_counter()
        good = sol.valid & np.all(np.isfinite(loc), axis=1) & (loc[:, 2] > 0.5) & np.isfinite(ry)
        # Invalid solves are dropped, and counted (``last_timing``): bad boxes vs residual gate.
        timing["invalid_measurements"] += int(np.sum(~sol.valid_measurements))
        timing["invalid_solves"] += int(np.sum(~good & sol.valid_measurements))
        # only confident detections hide others, in the screening and in the alignment's pixel mask
        confident = d.scores >= float(self.options["occluder_min_score"])
        twins = _twins(bl, [self.cfg.class_names[int(c)] for c in d.class_ids])
        occ = screen_occlusion(bl, np.where(good, loc[:, 2], np.inf), W, occluders=confident, twins=twins,
                               min_row_overlap=float(self.options["occlusion_min_row_overlap"]))
        tc = time.perf_counter()
        refined = np.zeros(n, bool)
        mode = self.options["dense_alignment"]
        if mode != "none" and good.any():
            idx = np.where(good)[0]
            columns = None
            if four and strategy in ("four", "all_vertices"):
                # The paper's "four": the predicted boundary vertices (those the solved box puts
                # leftmost and rightmost) bound the aligned region; undetected ones fall back.
                ends = np.stack(boundary_vertex_indices(cam, dims[idx], loc[idx], ry[idx]), axis=1)
                cok = d.vertex_scores[idx[:, None], ends] >= thr
                columns = np.where(cok, verts[idx[:, None], ends, 0], np.nan)
            res = align_boxes(cam, left, right, dims[idx], loc[idx], ry[idx], box_left=bl[idx],
                              box_right=br[idx], u_p=None if u_p is None else u_p[idx], columns=columns,
                              solve_rotation=not hold,
                              occluded=occ[idx] if mode == "screened" else np.zeros(len(idx), bool),
                              window_fraction=float(self.options["align_window_fraction"]),
                              window_min_m=float(self.options["align_window_min_m"]),
                              coarse_step_px=float(self.options["align_search_step_px"]), max_coarse=64,
                              pixel_budget=int(self.options["align_pixel_budget"]),
                              surfaces=[surface_for(self.cfg.class_names[int(c)]) for c in d.class_ids[idx]],
                              occluders=confident[idx], twins=None if twins is None else twins[np.ix_(idx, idx)])
            loc = loc.copy()
            ry = ry.copy()
            loc[idx], ry[idx], refined[idx] = res.location, res.rotation_y, res.refined
            timing["align_edge"] += int(res.edge.sum())
        td = time.perf_counter()
        timing["dims_refiner"] += ta - t0
        timing["solve"] += tb - ta
        timing["screening"] += tc - tb
        timing["alignment"] += td - tc
        out = []
        names = self.cfg.class_names
        kps = cam.project_left(box3d.bottom_vertices(dims, loc, ry))
        # step 7: an unrefined 3D box is less sure than a refined one (after every threshold)
        score = d.scores if mode == "none" else np.where(refined, d.scores, d.scores * float(
            self.options["unrefined_score_factor"]))
        score = score * class_factor
        det_score = score
        score = score * depth_confidence(loc[:, 2], dims[:, 2], cam.fx * cam.baseline,
                                         float(self.options["depth_confidence"]))
        for i in np.where(good)[0]:
            alpha = float(box3d.ry_to_alpha(ry[i], loc[i, 0], loc[i, 2]))
            out.append(Object3D(cls=names[int(d.class_ids[i])], score=float(score[i]), box_left=bl[i],
                                box_right=br[i], dims=dims[i], location=loc[i], rotation_y=float(ry[i]),
                                alpha=alpha, keypoints=kps[i], occluded=bool(occ[i]), refined=bool(refined[i]),
                                detection_score=float(det_score[i])))
        return out


def _twins(box_left: np.ndarray, names: list[str]) -> np.ndarray | None:
    """(N, N) bool: detections ``i`` and ``j`` of two classes of one ``TWIN_CLASSES`` group whose
    left boxes overlap by ``TWIN_IOU`` or more report one object (module doc, step 5); None when
    there are none. Two detections of one class are never twins: a car right behind another has
    much the same box and does hide it."""
    grp = np.array([next((g for g, cls in enumerate(TWIN_CLASSES) if c in cls), -1) for c in names])
    if len(names) < 2 or np.count_nonzero(grp >= 0) < 2:
        return None
    io = iou_2d(box_left, box_left)
    same = (grp[:, None] == grp[None, :]) & (grp[:, None] >= 0) & (np.array(names)[:, None] != np.array(names)[None])
    tw = same & (io >= TWIN_IOU)
    return tw if tw.any() else None


def _mask_padding(out: dict, pre: list[Preprocessed]) -> None:
    """Zero the centre heatmaps over each image's black padding (in place): a peak there is no
    object of the camera image (its box maps outside the image and would only be dropped as an
    invalid measurement), and the top-K should go to the image itself."""
    from sc_ros.model.config import DOWN_RATIO

    for key in ("hm", "hm_r"):
        if key not in out or all(p.plan is None for p in pre):
            continue
        hm = out[key].clone()  # inference tensors cannot be changed in place
        for i, p in enumerate(pre):
            if p.plan is not None:
                w, h = -(-p.plan.content[0] // DOWN_RATIO), -(-p.plan.content[1] // DOWN_RATIO)
                hm[i, :, h:, :] = 0
                hm[i, :, :, w:] = 0
        out[key] = hm


def _common_size(pre: list[Preprocessed]) -> list[Preprocessed]:
    """Pad a batch's inputs to its largest input (pairs of different cameras in one forward)."""
    W = max(p.left.shape[1] for p in pre)
    H = max(p.left.shape[0] for p in pre)
    out = []
    for p in pre:
        if p.left.shape[:2] != (H, W):
            pad = ((0, H - p.left.shape[0]), (0, W - p.left.shape[1]), (0, 0))
            p = dataclasses.replace(p, left=np.pad(p.left, pad), right=np.pad(p.right, pad))
        out.append(p)
    return out


def depth_confidence(z: np.ndarray, length: np.ndarray, fb: float, weight: float = DEPTH_CONFIDENCE) -> np.ndarray:
    """Score factor (N,) of boxes at depth ``z`` (m) with length ``length`` (m) on a rig of
    ``fb`` = f * b (px m): ``(1 - weight) + weight * erf(t / (sqrt(2) * s))`` with ``t`` a quarter
    of the length and ``s = z^2 * 0.15 px / fb`` (module doc, step 7). Non-finite depths get the
    floor ``1 - weight``."""
    import math

    z = np.asarray(z, np.float64).reshape(-1)
    if weight <= 0.0:
        return np.ones(len(z))
    sigma = depth_sigma(z, max(float(fb), 1e-9), DEPTH_DISPARITY_SIGMA_PX)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = DEPTH_TOLERANCE_FRACTION * np.asarray(length, np.float64).reshape(-1) / (np.sqrt(2.0) * sigma)
    p = np.array([math.erf(v) if np.isfinite(v) else 0.0 for v in x])  # a few dozen boxes a frame
    return (1.0 - weight) + weight * p


def perspective_keypoint(vertices: np.ndarray, vertex_scores: np.ndarray, alpha: np.ndarray,
                         threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """The 7th constraint of each detection: the perspective keypoint's column (N,) in camera
    pixels (NaN where its vertex score is below ``threshold``) and its bottom-vertex index (N,)
    for the solver. The index comes from the network's ``alpha`` by the one rule of
    :mod:`sc_ros.geometry.keypoints` (nearest vertex), the rule the training targets use: a
    "four" model's vertex of that index is taken, a "one" model's single vertex is that one.
    ``vertices`` (N, V, 2) camera pixels, ``vertex_scores`` (N, V), V = 4 or 1 (V = 0: all NaN)."""
    n = len(alpha)
    kp = perspective_keypoint_index(alpha)
    if vertices.shape[1] == 0:
        return np.full(n, np.nan), kp
    j = kp if vertices.shape[1] == 4 else np.zeros(n, np.int64)
    ar = np.arange(n)
    return np.where(vertex_scores[ar, j] >= threshold, vertices[ar, j, 0], np.nan), kp


def _camera_boxes(d, s: tuple[float, float], cam: StereoCamera) -> tuple[np.ndarray, np.ndarray]:
    """Left and right boxes of a decode in camera pixels, clipped to the image.

    Network-input pixels go back to camera pixels with the resize's pixel-centre convention
    (u_in + 0.5 = s (u + 0.5), as StereoCamera.scaled and cv2.resize): dividing by s alone
    puts every coordinate 0.5/s - 0.5 px (0.5 px at half size) up and left.
    """
    return (box3d.clip_boxes(_unscale(d.box_left, s), cam.width, cam.height),
            box3d.clip_boxes(_unscale(d.box_right, s), cam.width, cam.height))


def _unscale(coords: np.ndarray, s: tuple[float, float]) -> np.ndarray:
    """Pixel coordinates (..., 2k) alternating u, v in the network input (scales ``s`` = (sx, sy))
    -> camera pixels."""
    c = np.asarray(coords, dtype=np.float64)
    return (c + 0.5) / np.tile(np.asarray(s, dtype=np.float64), c.shape[-1] // 2) - 0.5


def _check_pair(left: np.ndarray, right: np.ndarray, cam: StereoCamera) -> None:
    for name, img in (("left", left), ("right", right)):
        if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"{name} image must be uint8 HxWx3 RGB, got "
                             f"{getattr(img, 'dtype', type(img))} {getattr(img, 'shape', '')}")
    if left.shape != right.shape:
        raise ValueError(f"left {left.shape} and right {right.shape} images differ in size")
    if (left.shape[1], left.shape[0]) != cam.size:
        raise ValueError(f"camera is {cam.width}x{cam.height} but images are {left.shape[1]}x{left.shape[0]}")
