"""The real node with the real StereoDetector, which also raises inside ``detect`` for frames
whose left image carries the marker pixel (test/node_harness.MARKER)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from node_harness import MARKER  # noqa: E402

from sc_ros.node.detector_node import StereoCenterNetNode, _spin  # noqa: E402
from sc_ros.pipeline.detector import StereoDetector  # noqa: E402


class FaultInjectingDetector(StereoDetector):
    # prepare is the first stage the node runs (and detect's first step), so the fault is
    # raised inside the pipeline whichever way the node runs it
    def prepare(self, lefts, rights, cameras):
        if tuple(int(v) for v in lefts[0][0, 0]) == MARKER:
            raise RuntimeError("injected fault inside the pipeline")
        return super().prepare(lefts, rights, cameras)


def factory(p):
    keys = ("score_threshold", "keypoint_threshold", "max_detections", "dense_alignment", "align_window_fraction",
            "align_window_min_m", "align_search_step_px", "solve_max_residual_px")
    return FaultInjectingDetector(p["model_path"], device=p["device"], **{k: p[k] for k in keys})


if __name__ == "__main__":
    sys.exit(_spin(lambda: StereoCenterNetNode(detector_factory=factory), sys.argv))
