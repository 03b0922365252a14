"""A frame pipeline on threads: stage i of frame n+1 runs while stage i+1 runs on frame n.

The node's three stages are: conversion + camera normalisation (numpy/OpenCV), the network
(the backend computes with the GIL released: torch's and OpenVINO's and onnxruntime's kernels
run in C++ threads), and the geometry + publishing (numpy, partly Python). Run one after the
other, the network's cores idle while Python works on the geometry and the other way round;
overlapped, a frame's stages still run in order and every frame still passes through every
stage, but the next frame does not wait for the previous one's geometry.

Queueing rules (why):

- The input slot holds one item. ``submit`` replaces a waiting item (newest wins, the
  replaced one is counted in ``dropped``): a live node must never build a backlog.
  ``submit(block=True)`` waits for the slot instead (a recording replay that must not drop).
- Between stages the hand-off waits (back-pressure): work a stage has done is never thrown
  away, and a slow last stage slows the network instead of piling up frames. Stages named in
  ``newest_wins`` take the newest hand-off instead (a waiting item is replaced and counted in
  ``dropped``): the live node's network input, so that a set prepared while the network was
  busy does not go stale while newer ones arrive (cheap work is thrown away, latency stays one
  network period).
- A stage returns its result for the next stage, or ``None`` to end the frame there (a bad
  input was reported and skipped). An exception in a stage goes to ``on_error`` and ends that
  frame only; the stage's thread goes on.

No ROS and no torch here: the stages are plain callables.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any


class StagedRunner:
    """``stages``: callables, each taking the previous stage's result (the first takes the
    submitted item). ``names`` label them in ``busy_s`` and in the threads' names.
    ``on_error(stage_name, exc)`` is called on the stage's thread when a stage raises."""

    def __init__(self, stages: Sequence[Callable[[Any], Any]], names: Sequence[str] | None = None,
                 on_error: Callable[[str, BaseException], None] | None = None, thread_prefix: str = "stage",
                 newest_wins: Sequence[int] = ()):
        if not stages:
            raise ValueError("StagedRunner needs at least one stage")
        self.stages = list(stages)
        self.names = list(names) if names is not None else [f"stage{i}" for i in range(len(stages))]
        if len(self.names) != len(self.stages):
            raise ValueError(f"{len(self.stages)} stages but {len(self.names)} names")
        self.on_error = on_error
        self.newest_wins = {int(i) for i in newest_wins}  # stage indices whose input replaces a waiting item
        if any(not 0 < i < len(self.stages) for i in self.newest_wins):
            raise ValueError(f"newest_wins: stage indices 1..{len(self.stages) - 1}, got {sorted(self.newest_wins)}")
        self._prefix = thread_prefix
        self._cv = threading.Condition()
        self._slots: list[list[Any]] = [[] for _ in self.stages]  # slot i feeds stage i (at most one item)
        self._active = [0] * len(self.stages)  # items a stage is working on (0 or 1)
        self._threads: list[threading.Thread] = []
        self._running = False
        self.submitted = 0
        self.dropped = 0      # input items replaced by a newer one before stage 0 took them
        self.completed = 0    # items that left the last stage (or ended with None / an error)
        self.busy_s = dict.fromkeys(self.names, 0.0)  # time spent inside each stage

    # ---- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        with self._cv:
            if self._running:
                return
            self._running = True
        self._threads = [threading.Thread(target=self._loop, args=(i,), name=f"{self._prefix}_{n}", daemon=True)
                         for i, n in enumerate(self.names)]
        for t in self._threads:
            t.start()

    def stop(self, timeout: float = 30.0) -> None:
        """Discard waiting items and join the threads (a stage in progress finishes first)."""
        with self._cv:
            self._running = False
            for s in self._slots:
                s.clear()
            self._cv.notify_all()
        deadline = time.monotonic() + timeout
        for t in self._threads:
            t.join(timeout=max(0.0, deadline - time.monotonic()))
        self._threads = []

    @property
    def running(self) -> bool:
        return self._running

    # ---- input -----------------------------------------------------------------------------
    def submit(self, item: Any, block: bool = False, timeout: float | None = None) -> bool:
        """Offer one item to the first stage. Without ``block`` a waiting item is replaced
        (counted in ``dropped``); with it, wait until the slot is free. Returns False when the
        runner is stopped (or the wait timed out), True otherwise."""
        with self._cv:
            if not self._running:
                return False
            slot = self._slots[0]
            if block:
                ok = self._cv.wait_for(lambda: not self._running or not slot, timeout)
                if not ok or not self._running:
                    return False
            elif slot:
                slot.clear()
                self.dropped += 1
            slot.append(item)
            self.submitted += 1
            self._cv.notify_all()
            return True

    def idle(self) -> bool:
        with self._cv:
            return not any(self._slots) and not any(self._active)

    def drain(self, timeout: float | None = None) -> bool:
        """Wait until every submitted item has left the pipeline; False on timeout."""
        with self._cv:
            return self._cv.wait_for(lambda: not any(self._slots) and not any(self._active), timeout)

    # ---- threads ---------------------------------------------------------------------------
    def _loop(self, i: int) -> None:
        fn, name = self.stages[i], self.names[i]
        last = i == len(self.stages) - 1
        while True:
            with self._cv:
                self._cv.wait_for(lambda: not self._running or bool(self._slots[i]))
                if not self._running:
                    return
                item = self._slots[i].pop()
                self._active[i] = 1
                self._cv.notify_all()  # the slot is free: a blocked submit / hand-off may go on
            t = time.perf_counter()
            try:
                result = fn(item)
            except Exception as exc:  # one frame's failure never stops the pipeline
                result = None
                if self.on_error is not None:
                    try:
                        self.on_error(name, exc)
                    except Exception:  # noqa: S110 - a broken error handler must not kill the thread
                        pass
            dt = time.perf_counter() - t
            with self._cv:
                self.busy_s[name] += dt
                if result is None or last:
                    self._active[i] = 0
                    self.completed += 1
                    self._cv.notify_all()
                    continue
                nxt = self._slots[i + 1]
                if i + 1 in self.newest_wins and nxt:
                    nxt.clear()  # the newer item replaces the waiting one
                    self.dropped += 1
                    self.completed += 1
                # back-pressure: hand over only when the next stage has taken its previous item
                self._cv.wait_for(lambda nxt=nxt: not self._running or not nxt)
                if not self._running:
                    self._active[i] = 0
                    self._cv.notify_all()
                    return
                nxt.append(result)
                self._active[i] = 0
                self._cv.notify_all()
