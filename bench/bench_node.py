"""Node overhead at 1280x384 (area "node").

The node runs in its own process; a client publishes one stereo set at a time (1280x384,
so no queueing) and measures end-to-end latency from the publish of the right image to the
receipt of the Detection3DArray. Overhead = end-to-end latency - the pipeline's own time
**for that frame**, paired by stamp from the node's ``~/timing`` message of the frame (a
median taken over other frames is not a measurement: it gave -63.9 ms once). The pipeline
interval lies inside the client's publish-to-receipt interval, so each difference is >= 0 by
construction (``overhead_ms_min`` checks it). Medians and p95 over the run; real DDS on
localhost with the SHM profile; the node's default backend (``auto``) and threading (one worker).

Frames: rendered KITTI-size scenes (1242x375, cars in view, so the geometry and the tracker have
objects), a new stamp each. Tracking is switched on and off by parameter on alternate frames
(A B A B; a parameter set between frames, not timed): ``node.tracking_added_ms_median`` is the
median overhead of the tracked frames minus that of the untracked ones (issue 21: <= 2 ms).

Two phases on one node: ``node.*`` with a client that subscribes to ``detections_3d`` and
``~/timing`` only (a planner: the node then does not build ``~/markers``, ``~/detections_2d``
and ``~/tracks``), then ``node.visual.*`` after the client also subscribes to those (RViz).
``*.own_ms_median``: the node's own work per frame outside the detector, from ``~/timing``
(``processing_ms - pipeline_ms``), which counts the visual outputs that follow ``detections_3d``.

``node.time_to_first_detection_s_cold`` / ``_cached``: a node started as a user starts it (the
shipped params file), from process start to the first detections received (issue 17: <= 5 s cached).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench.common import bench_checkpoint, record, write_results

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "test"))

FRAMES = 16


def _frames(n: int, first_sec: int = 10_000) -> list[dict]:
    from std_msgs.msg import Header

    from msg_adapters.camera_info import camera_infos_from_stereo
    from msg_adapters.image import array_to_image
    from sc_ros.data.synth import SynthStereoSource

    src = SynthStereoSource(seed=123, n_frames=4)
    scenes = [src[i] for i in range(4)]
    out = []
    for i in range(n):
        s = scenes[i % len(scenes)]
        h = Header(frame_id="cam_left")
        h.stamp.sec, h.stamp.nanosec = first_sec + i, 0
        hr = Header(frame_id="cam_right", stamp=h.stamp)
        li, ri = camera_infos_from_stereo(s.camera, h, hr)
        out.append({"left_info": li, "right_info": ri, "left_image": array_to_image(s.left, "rgb8", h),
                    "right_image": array_to_image(s.right, "rgb8", hr)})
    return out


def main() -> None:
    from node_harness import Client, NodeProcess, node_env

    # Phase 2 continues the stamps (a stamp going back would reset the node's synchroniser and tracks).
    phases = {False: _frames(FRAMES + 2), True: _frames(FRAMES + 2, 10_000 + FRAMES + 2)}
    with tempfile.TemporaryDirectory() as tmp:
        ckpt, trained = bench_checkpoint(tmp)
        params = dict(model_path=str(ckpt), input_width=1280, input_height=384, diagnostics_period=0.5)
        if not trained:
            params.update(score_threshold=0.0, max_detections=20)
        env = node_env()
        env.pop("SC_ROS_BACKEND", None)  # the product default: auto
        node = NodeProcess(env, params)
        client = Client(env, visual=False)
        from diagnostic_msgs.msg import DiagnosticArray

        timing: dict[int, dict[str, str]] = {}

        def on_timing(m) -> None:
            timing[m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec] = {
                kv.key: kv.value for kv in m.status[0].values}

        client.node.create_subscription(DiagnosticArray, "stereo_centernet/timing", on_timing, 50)
        rows = []  # one dict per measured frame (ms, ~/timing's keys where they come from there)
        backend = "?"
        try:
            assert client.wait_connected(300), node.output()  # a cold engine conversion comes first
            for visual in (False, True):
                if visual:  # phase 2: a visualising client (RViz-like) makes the node build the markers
                    client.subscribe_visual(tracks=True)
                    client.spin(2.0)  # discovery: the node's publishers see the new readers
                for i, f in enumerate(phases[visual]):
                    tracking = i % 2 == 0
                    client.set_params("stereo_centernet", tracking=tracking)
                    n = len(client.det3d)
                    for slot in ("left_info", "right_info", "left_image"):
                        client.pub[slot].publish(f[slot])
                    t_pub = time.time_ns()
                    client.pub["right_image"].publish(f["right_image"])
                    if not client.spin_until(lambda n=n: len(client.det3d) > n, 60):
                        raise RuntimeError("no detections from the node: " + node.output()[-2000:])
                    h = f["left_image"].header
                    stamp = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
                    if not client.spin_until(lambda s=stamp: s in timing, 10):
                        raise RuntimeError(f"no ~/timing for frame {stamp}: " + node.output()[-2000:])
                    if i >= 2:  # the first frames warm up the model (and, in phase 2, the new readers)
                        tm = timing[stamp]
                        row = {k: float(tm[k]) for k in ("pipeline_ms", "processing_ms", "queue_ms", "publish_ms")}
                        rows.append(dict(row, visual=visual, tracking=tracking,
                                         e2e_ms=(client.det3d_times[-1] - t_pub) / 1e6,
                                         objects=len(client.det3d[-1].detections)))
                        backend = tm.get("backend", "?")
                    client.spin(0.2)
            client.spin(1.0)
            diag = client.last_diag_values()
            if not client.markers or not client.tracks:
                raise RuntimeError("phase 2 received no markers or no ~/tracks: the visual outputs were not built")
        finally:
            client.close()
            node.stop()
    records = []
    for visual in (False, True):
        rs = [r for r in rows if r["visual"] == visual]
        records += _overhead_records("node.visual" if visual else "node", rs, backend, trained, diag, visual)
    records += _first_detection_records(phases[False][0])
    write_results("node", records)


def _first_detection_records(frame: dict) -> list:
    """Time to first detection: from starting ``stereo_centernet_node`` with the shipped params
    file (a user's ``ros2 run``) to the receipt of the first Detection3DArray for a KITTI-size
    set sent as soon as the node subscribes; process start, imports, model load, engine
    conversion, the first frame and DDS included. Twice on one fresh engine cache folder:
    cold (the conversion runs), then cached."""
    from node_harness import Client, NodeProcess, node_env

    out = {}
    with tempfile.TemporaryDirectory() as cache:
        for kind in ("cold", "cached"):
            env = node_env()
            env.pop("SC_ROS_BACKEND", None)
            env["SC_ROS_ENGINE_CACHE"] = cache
            t0 = time.perf_counter()
            node = NodeProcess(env, {}, extra_args=["--params-file", "config/stereo_centernet.yaml"])
            client = Client(env, visual=False)
            try:
                if not client.wait_connected(300):
                    raise RuntimeError("node did not subscribe: " + node.output()[-2000:])
                t_sub = time.perf_counter() - t0
                client.publish(frame)
                if not client.spin_until(lambda c=client: c.det3d, 120):
                    raise RuntimeError("no first detection: " + node.output()[-2000:])
                out[kind] = (time.perf_counter() - t0, t_sub)
            finally:
                client.close()
                node.stop()
    return [record(f"node.time_to_first_detection_s_{kind}", v[0], "s", 5.0 if kind == "cached" else None,
                   "lower", None, subscribed_after_s=v[1], params="config/stereo_centernet.yaml",
                   note="node process start to the first detections_3d received")
            for kind, v in out.items()]


def _overhead_records(prefix: str, rows: list[dict], backend: str, trained: bool, diag: dict, visual: bool) -> list:
    """Median / p95 / min overhead of the frames ``rows``, paired per frame: each frame's
    end-to-end latency minus its own pipeline time."""
    def over_of(r: dict) -> float:
        return r["e2e_ms"] - r["pipeline_ms"]

    def own_of(r: dict) -> float:
        return r["processing_ms"] - r["pipeline_ms"]

    over = sorted(over_of(r) for r in rows)
    on = [over_of(r) for r in rows if r["tracking"]]
    off = [over_of(r) for r in rows if not r["tracking"]]
    own_on = [own_of(r) for r in rows if r["tracking"]]
    own_off = [own_of(r) for r in rows if not r["tracking"]]
    # Outside the node's processing (e2e - queue_ms - publish_ms): both DDS legs, (de)serialisation
    # and the callbacks up to the synchroniser.
    outside = [r["e2e_ms"] - r["queue_ms"] - r["publish_ms"] for r in rows]
    med = statistics.median(over)
    p95 = over[int(0.95 * (len(over) - 1))]
    detail = dict(frames=len(rows), e2e_ms_median=statistics.median(r["e2e_ms"] for r in rows),
                  pipeline_ms_median=statistics.median(r["pipeline_ms"] for r in rows),
                  objects_per_frame=statistics.median(r["objects"] for r in rows),
                  transport_ms_median=statistics.median(outside),
                  queue_ms_median=statistics.median(r["queue_ms"] for r in rows),
                  diag_pipeline_ms_median=float(diag.get("pipeline_ms_median", "nan")), backend=backend,
                  trained_model=trained, size="1280x384", paired="per frame, by stamp (~/timing)",
                  subscribed="detections_3d, ~/timing, ~/markers, ~/detections_2d, ~/tracks" if visual
                  else "detections_3d, ~/timing (the markers, 2D boxes and tracks are then not built)")
    goal = None if visual else 5.0
    return [
        record(f"{prefix}.overhead_ms_median", med, "ms", goal, "lower", None, **detail),
        record(f"{prefix}.overhead_ms_p95", p95, "ms", None if visual else 15.0, "lower", None, **detail),
        record(f"{prefix}.overhead_ms_min", over[0], "ms", None, "lower", None, **detail),
        record(f"{prefix}.tracking_on.overhead_ms_median", statistics.median(on), "ms", None, "lower", None,
               frames=len(on)),
        record(f"{prefix}.tracking_off.overhead_ms_median", statistics.median(off), "ms", None, "lower", None,
               frames=len(off)),
        record(f"{prefix}.tracking_added_ms_median", statistics.median(on) - statistics.median(off), "ms",
               None if visual else 2.0, "lower", f"{prefix}.tracking_off.overhead_ms_median",
               note="tracked minus untracked frames, alternating"),
        # The node's own work per frame outside the detector (conversion, tracking, building and
        # publishing every output, markers included), from ~/timing: processing_ms - pipeline_ms.
        # The latency above ends at detections_3d, which goes out before the visual outputs.
        record(f"{prefix}.own_ms_median", statistics.median(own_on + own_off), "ms", None, "lower", None,
               frames=len(rows)),
        record(f"{prefix}.tracking_on.own_ms_median", statistics.median(own_on), "ms", None, "lower", None),
        record(f"{prefix}.tracking_off.own_ms_median", statistics.median(own_off), "ms", None, "lower", None),
    ]


if __name__ == "__main__":
    main()
