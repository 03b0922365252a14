"""The frame pipeline on threads (sc_ros.pipeline.staged): order, overlap, the newest-wins
input rule, back-pressure between stages, errors, and the detector's stages giving detect's
result."""

import threading
import time

import numpy as np
import pytest

from sc_ros.pipeline.staged import StagedRunner


def test_every_frame_passes_every_stage_in_order():
    seen = []
    r = StagedRunner([lambda x: x + 1, lambda x: x * 10, seen.append], ["a", "b", "c"])
    r.start()
    for i in range(20):
        assert r.submit(i, block=True)
    assert r.drain(10)
    r.stop()
    assert seen == [(i + 1) * 10 for i in range(20)]
    assert r.dropped == 0 and r.submitted == 20 and r.completed == 20
    assert set(r.busy_s) == {"a", "b", "c"}


def test_stage_one_of_the_next_frame_runs_while_stage_two_works():
    """Frame 1 is in stage 2 (held there by an event) while frame 2 goes through stage 1."""
    in_stage2 = threading.Event()
    release = threading.Event()
    stage1_done = []
    out = []

    def s1(x):
        stage1_done.append(x)
        return x

    def s2(x):
        if x == 1:
            in_stage2.set()
            assert release.wait(10)
        return x

    r = StagedRunner([s1, s2, out.append])
    r.start()
    r.submit(1)
    assert in_stage2.wait(10)
    r.submit(2)
    deadline = time.monotonic() + 10
    while 2 not in stage1_done and time.monotonic() < deadline:
        time.sleep(0.005)
    assert stage1_done == [1, 2] and out == []  # frame 2 prepared while frame 1 is still in stage 2
    release.set()
    assert r.drain(10)
    r.stop()
    assert out == [1, 2]


def test_input_slot_keeps_the_newest_and_counts_the_replaced():
    gate = threading.Event()
    out = []

    def slow(x):
        gate.wait(10)
        return x

    r = StagedRunner([slow, out.append])
    r.start()
    r.submit(0)
    deadline = time.monotonic() + 10
    while r.idle() is False and not r._active[0] and time.monotonic() < deadline:
        time.sleep(0.005)
    for i in range(1, 6):  # stage 0 is busy with frame 0: 1..4 are replaced, 5 waits
        r.submit(i)
    gate.set()
    assert r.drain(10)
    r.stop()
    assert out == [0, 5] and r.dropped == 4 and r.submitted == 6


def test_hand_off_waits_for_the_next_stage_instead_of_dropping():
    """A slow last stage slows the earlier ones; nothing a stage finished is thrown away."""
    out = []

    def slow_last(x):
        time.sleep(0.01)
        out.append(x)

    r = StagedRunner([lambda x: x, lambda x: x, slow_last])
    r.start()
    for i in range(15):
        r.submit(i, block=True)
    assert r.drain(10)
    r.stop()
    assert out == list(range(15)) and r.dropped == 0


def test_an_exception_ends_only_its_frame_and_none_ends_a_frame_quietly():
    errors, out = [], []

    def s1(x):
        if x == 3:
            raise ValueError("bad frame 3")
        return None if x == 5 else x

    r = StagedRunner([s1, out.append], ["check", "publish"], on_error=lambda st, e: errors.append((st, str(e))))
    r.start()
    for i in range(8):
        r.submit(i, block=True)
    assert r.drain(10)
    r.stop()
    assert out == [0, 1, 2, 4, 6, 7]
    assert errors == [("check", "bad frame 3")]
    assert r.completed == 8


def test_stop_refuses_new_work_and_joins_the_threads():
    r = StagedRunner([lambda x: x, lambda x: None])
    r.start()
    threads = list(r._threads)
    r.stop(timeout=5)
    assert not any(t.is_alive() for t in threads)
    assert r.submit(1) is False and r.submit(1, block=True) is False
    with pytest.raises(ValueError, match="names"):
        StagedRunner([lambda x: x], ["a", "b"])


def test_detector_stages_on_threads_give_detect_result():
    """The node's pipelined path: prepare / infer / finish on three threads give, frame by
    frame and in order, what detect gives on one (the shipped model, rendered frames)."""
    from sc_ros.data.synth import SynthStereoSource
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    det = StereoDetector(default_model_path(), precision="fp32")
    src = SynthStereoSource(seed=4711, n_frames=3)
    frames = [src[i] for i in range(3)]
    serial = [det.detect(f.left, f.right, f.camera) for f in frames]
    assert sum(len(r) for r in serial) >= 3  # the frames hold cars the model finds
    got = []
    r = StagedRunner([lambda f: det.prepare([f.left], [f.right], [f.camera]), det.infer,
                      lambda w: got.append((w.results if det.finish(w) else None, w.timing))])
    r.start()
    for f in frames:
        r.submit(f, block=True)
    assert r.drain(120)
    r.stop()
    assert len(got) == len(serial)
    for (res, timing), ref in zip(got, serial):
        objs = res[0]
        assert len(objs) == len(ref)
        for a, b in zip(objs, ref):
            assert a.cls == b.cls
            np.testing.assert_allclose(a.location, b.location, atol=1e-4)
            np.testing.assert_allclose(a.box_left, b.box_left, atol=1e-3)
        stages = timing["preprocess"] + timing["network"] + timing["postprocess"]
        assert timing["total"] == pytest.approx(stages, rel=1e-6) and timing["network"] > 0


def test_newest_wins_at_a_stage_input_replaces_the_waiting_hand_off():
    """The node's network input: while stage 1 is busy, stage 0 keeps preparing and only the
    newest prepared item waits; the replaced ones are counted as dropped."""
    gate = threading.Event()
    out = []

    def net(x):
        if x == 0:
            assert gate.wait(10)
        return x

    r = StagedRunner([lambda x: x, net, out.append], newest_wins=(1,))
    r.start()
    r.submit(0, block=True)
    deadline = time.monotonic() + 10
    while not r._active[1] and time.monotonic() < deadline:
        time.sleep(0.005)
    for i in range(1, 5):  # each prepared while frame 0 holds the network; 1..3 are replaced
        r.submit(i, block=True)
        deadline = time.monotonic() + 10
        while r._slots[0] and time.monotonic() < deadline:
            time.sleep(0.005)
        while r._active[0] and time.monotonic() < deadline:
            time.sleep(0.005)
    gate.set()
    assert r.drain(10)
    r.stop()
    assert out == [0, 4] and r.dropped == 3 and r.completed == 5
    with pytest.raises(ValueError, match="newest_wins"):
        StagedRunner([lambda x: x], newest_wins=(0,))
