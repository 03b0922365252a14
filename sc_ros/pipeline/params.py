"""The node's parameters: one table with defaults, ranges, read-only flags and descriptions.

No ROS import here, so the table can be checked against config/stereo_centernet.yaml and
rendered into the README by plain tests/tools. ``node.py`` turns it into descriptors.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sc_ros.model.engines import BACKENDS, PRECISIONS
from sc_ros.pipeline.detector import (
    ALIGN_MODES,
    ALIGN_PIXEL_BUDGET,
    KEYPOINT_STRATEGIES,
    OCCLUSION_MIN_ROW_OVERLAP,
    ORIENTATION_MODES,
    SOLVE_MAX_RESIDUAL_PX,
    parse_class_scores,
)
from sc_ros.pipeline.tracking import tracking_params
from sc_ros.track import parse_class_groups

INPUT_RELIABILITY = ("auto", "best_effort", "reliable")
IMAGE_TRANSPORTS = ("raw", "compressed")


@dataclass(frozen=True)
class Param:
    name: str
    default: Any
    description: str
    read_only: bool = False
    range: tuple[float, float] | None = None  # inclusive, for int and float
    choices: tuple[str, ...] | None = None


PARAMS: tuple[Param, ...] = (
    Param("model_path", "", "Checkpoint file (.pt). Empty: the model shipped in models/.", read_only=True),
    Param("device", "cpu", "Inference device: cpu, cuda or cuda:N.", read_only=True),
    Param("backend", "auto", "Inference engine: auto (the fastest installed here, logged at start), torch, "
          "openvino or onnxruntime; a missing engine falls back to torch.", read_only=True, choices=BACKENDS),
    Param("precision", "auto", "Inference precision: auto (bf16 where the CPU has bf16 units, else fp32), fp32, "
          "bf16, or int8 (OpenVINO only: post-training quantised network, about 2x faster on AVX2, "
          "Car AP_3D@0.7 -0.9; calibrated once, cached).", read_only=True, choices=PRECISIONS),
    Param("input_width", 0, "Fixed network input width in pixels (multiple of 32); 0 = camera-normalised "
          "input (the default: focal length resampled to the model's training focal).",
          read_only=True, range=(0, 4096)),
    Param("input_height", 0, "Fixed network input height in pixels (multiple of 32); 0 = camera-normalised.",
          read_only=True, range=(0, 4096)),
    Param("max_input_pixels", 300000, "Pixel budget of the camera-normalised network input; larger images are "
          "scaled further (logged once, reported in diagnostics). 0 = no budget.", range=(0, 16777216)),
    Param("score_threshold", 0.25, "Minimum centre-heatmap score of a published detection.", range=(0.0, 1.0)),
    Param("class_score_thresholds", "", "Per-class score thresholds replacing score_threshold for those classes, "
          "as CLASS=SCORE,... (e.g. Pedestrian=0.15,Cyclist=0.15); empty = the model's own (models/README.md)."),
    Param("occluder_min_score", 0.25, "Only detections of this centre score or more hide others (occlusion "
          "screening, alignment pixel mask and pixel budget), so a lower score_threshold only adds detections.",
          range=(0.0, 1.0)),
    Param("occlusion_min_row_overlap", OCCLUSION_MIN_ROW_OVERLAP, "Occlusion screening: a nearer detection hides "
          "another only if its box covers this fraction of the other's box height in rows (0 = the paper: columns "
          "only).", range=(0.0, 1.0)),
    Param("unrefined_score_factor", 0.7, "Published score of a detection the dense alignment did not refine "
          "(occluded, window-edge minimum): its centre score times this (1 = plain centre score).", range=(0.0, 1.0)),
    Param("depth_confidence", 0.5, "Weight of the depth term of the published score: times (1 - w) + w * P, P the "
          "chance that the rig resolves the box's depth to a quarter of its length (0 = off).", range=(0.0, 1.0)),
    Param("keypoint_threshold", 0.1, "Minimum vertex-heatmap score for a keypoint to be used.", range=(0.0, 1.0)),
    Param("max_detections", 50, "Maximum detections per frame (top-K of the heatmap).", range=(1, 500)),
    Param("dense_alignment", "screened", "Dense photometric alignment: none, all, or screened (visible only).",
          choices=ALIGN_MODES),
    Param("keypoint_strategy", "four", "Keypoint constraints of the box solve (four = the paper).",
          choices=KEYPOINT_STRATEGIES),
    Param("orientation", "network", "Box yaw: network (held at the network's angle) or solve (the paper).",
          choices=ORIENTATION_MODES),
    Param("dims_refiner", True, "Apply the checkpoint's refiners (if it has any) before the box solve: dims, box "
          "edges and, for a classifying one, its class probability in the score."),
    Param("align_window_fraction", 0.15,
          "Alignment depth window half-width as a fraction of the solved depth (widened on an edge minimum).",
          range=(0.0, 1.0)),
    Param("align_window_min_m", 1.0, "Smallest alignment depth window half-width in metres.", range=(0.1, 50.0)),
    Param("align_search_step_px", 0.75, "Alignment coarse disparity step in pixels.", range=(0.05, 5.0)),
    Param("align_pixel_budget", ALIGN_PIXEL_BUDGET, "Alignment pixels of all objects of a frame together (each "
          "object at most 2000; over the budget each keeps its pixels of strongest gradient).",
          range=(100, 1000000)),
    Param("solve_max_residual_px", SOLVE_MAX_RESIDUAL_PX,
          "Drop objects whose box solve leaves an RMS reprojection residual above this (pixels; scaled up for "
          "boxes taller than 100 px).",
          range=(0.1, 1000.0)),
    Param("class_names", ["Car", "Pedestrian", "Cyclist"],
          "Classes to publish; names the model does not have are ignored (with a warning unless default)."),
    Param("max_depth", 0.0,
          "Farthest published detection in metres (camera z); 0 = the depth range of the model's training data.",
          range=(0.0, 1000.0)),
    Param("marker_lifetime", 0.5, "Lifetime of published markers in seconds (0 = forever).", range=(0.0, 60.0)),
    Param("publish_debug_image", True, "Render ~/debug_image while someone subscribes."),
    Param("pipelined", False, "Run conversion, network and geometry on three threads, so frame n+1 is prepared and "
          "frame n-1 finished while the network runs on frame n (false: one worker does all three in turn; "
          "on 2 cores the network uses both and pipelining gains nothing).", read_only=True),
    Param("queue_size", 5, "Synchroniser queue length per input topic.", read_only=True, range=(1, 100)),
    Param("approximate_sync", False, "Approximate-time stereo synchronisation instead of exact.", read_only=True),
    Param("approximate_sync_tolerance_seconds", 0.0,
          "Largest stamp spread in an approximate set (0 = no limit).", read_only=True, range=(0.0, 10.0)),
    Param("use_system_default_qos", False, "Subscribe with the system default QoS instead of sensor-data QoS.",
          read_only=True),
    Param("input_reliability", "auto",
          "Input QoS reliability: auto (match the publishers: reliable if they all are), best_effort, reliable.",
          read_only=True, choices=INPUT_RELIABILITY),
    Param("image_transport", "raw",
          "Image input: raw (sensor_msgs/Image) or compressed (CompressedImage on <image topic>/compressed).",
          read_only=True, choices=IMAGE_TRANSPORTS),
    Param("camera_info_timeout", 2.0, "Seconds without CameraInfo (while images arrive) before it is reported.",
          range=(0.1, 600.0)),
    Param("diagnostics_period", 1.0, "Seconds between /diagnostics messages.", read_only=True, range=(0.1, 60.0)),
    Param("diag_warn_processing_ms", 500.0, "WARN when p95 processing time exceeds this (ms).",
          range=(1.0, 1e6)),
    Param("diag_error_processing_ms", 5000.0, "ERROR when p95 processing time exceeds this (ms).",
          range=(1.0, 1e6)),
)
PARAMS += tracking_params(Param)

BY_NAME = {p.name: p for p in PARAMS}


def validate(name: str, value: Any) -> str | None:
    """None if ``value`` is acceptable for parameter ``name``, else the reason."""
    p = BY_NAME.get(name)
    if p is None:
        return None  # not ours (e.g. use_sim_time)
    if p.choices is not None and value not in p.choices:
        return f"{name} must be one of {', '.join(p.choices)}, got {value!r}"
    if p.range is not None and not (p.range[0] <= value <= p.range[1]):
        return f"{name} must be in [{p.range[0]}, {p.range[1]}], got {value}"
    if name == "class_names" and (not value or any(not isinstance(v, str) or not v for v in value)):
        return "class_names must be a non-empty list of class names"
    if name == "class_score_thresholds":
        if not isinstance(value, str):
            return f"class_score_thresholds must be a string CLASS=SCORE,..., got {value!r}"
        try:
            parse_class_scores(value)
        except ValueError as e:
            return f"class_score_thresholds: {e}"
    if name == "track_class_groups":
        if not isinstance(value, str):
            return f"track_class_groups must be a string CLASS+CLASS,..., got {value!r}"
        try:
            parse_class_groups(value)
        except (ValueError, TypeError) as e:
            return f"track_class_groups: {e}"
    if name in ("input_width", "input_height") and value % 32:
        return f"{name} must be a multiple of 32 (or 0), got {value}"
    if name == "device" and not (value == "cpu" or value == "cuda" or
                                 (value.startswith("cuda:") and value[5:].isdigit())):
        return f"device must be cpu, cuda or cuda:N, got {value!r}"
    return None


# Model-load parameters (read-only) that go to the StereoDetector constructor as they are.
DETECTOR_LOAD_OPTIONS = ("device", "backend", "precision")

# Parameters that go straight to the detector's live options.
DETECTOR_OPTIONS = ("score_threshold", "class_score_thresholds", "occluder_min_score", "occlusion_min_row_overlap",
                    "unrefined_score_factor",
                    "depth_confidence",
                    "keypoint_threshold", "max_detections", "dense_alignment", "max_input_pixels", "keypoint_strategy",
                    "orientation", "dims_refiner", "align_window_fraction", "align_window_min_m",
                    "align_search_step_px", "align_pixel_budget", "solve_max_residual_px")
