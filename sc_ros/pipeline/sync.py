"""Stereo message synchroniser: exact-time and approximate-time policies.

message_filters has no wheel on PyPI, so this is the project's own, framework-free
(stamps are integer nanoseconds, messages are opaque), shared by the live node and the
offline bag tools so both form exactly the same stereo sets.

Slots: ``left_image``, ``left_info``, ``right_image``, ``right_info`` (any fixed tuple of
names may be given). Parameter names follow ``stereo_image_proc``: ``queue_size``,
``approximate_sync``, ``approximate_sync_tolerance_seconds``.

- Exact: a set is emitted when every slot holds a message with the same stamp.
- Approximate: the pivot is the oldest message of the first slot; every other slot
  contributes its message nearest in time to the pivot. The choice is final once every
  slot also holds a message at or after the pivot (assuming each topic is in order
  after sorting its queue, nothing better can arrive). The set is emitted if its
  stamps span at most the tolerance; a tolerance of 0 means no limit. Reading choice:
  stereo_image_proc passes the tolerance to message_filters' ApproximateTime as the
  maximum interval; we keep 0 = "no limit" so the default parameter value is usable.

When a set is emitted, every queued message older than the set's member in its slot is
dropped and counted (per slot). A message older than the last emitted set is counted
as late and dropped. Each slot keeps at most ``queue_size`` messages (oldest dropped).

Jumps back in time: a message whose stamp is older than the newest stamp seen by more
than the sync window (:meth:`StereoSynchronizer.window_ns`: ``queue_size`` frame periods
plus the tolerance; 1 s until a period is known) cannot be late traffic: the stream restarted (a
recording looped or replayed again, a simulation reset). The synchroniser then resets:
its queues are emptied (those messages counted as dropped), the last-set stamp forgotten,
and ``stats.time_jumps`` counts it, as ROS time-jump handling clears time-indexed buffers.
Without it every set older than the newest one ever formed is dropped for good.
``reset`` does the same on request (a ``/clock`` jump back).

Counts (``stats``) are in one unit each: ``sets`` in stereo sets, ``received``,
``dropped`` and :meth:`SyncStats.unpaired` in messages per slot.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

STEREO_SLOTS = ("left_image", "left_info", "right_image", "right_info")


UNKNOWN_PERIOD_WINDOW_NS = 1_000_000_000


@dataclass
class SyncStats:
    """``sets``: stereo sets formed; ``received`` / ``dropped``: messages per slot; ``late``:
    messages older than the last set; ``time_jumps``: resets after a jump back in time."""

    sets: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    received: dict[str, int] = field(default_factory=dict)
    late: int = 0
    time_jumps: int = 0

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def unpaired(self) -> dict[str, int]:
        """Messages per slot that are in no set: dropped, or still queued (never completed)."""
        return {s: n - self.sets for s, n in self.received.items()}

    def sets_lost(self) -> int:
        """Sets that could not form, in sets: the most messages dropped on any one slot (a set
        missing one message leaves one unpaired message on each of the other slots)."""
        return max(self.dropped.values(), default=0)


@dataclass
class SyncedSet:
    """One synchronised set: ``msgs[slot]`` and ``stamps[slot]`` (ns); ``stamp`` = first slot's."""

    msgs: dict[str, Any]
    stamps: dict[str, int]

    @property
    def stamp(self) -> int:
        return next(iter(self.stamps.values()))


class StereoSynchronizer:
    def __init__(self, queue_size: int = 5, approximate: bool = False, tolerance_s: float = 0.0,
                 slots: Sequence[str] = STEREO_SLOTS):
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        if tolerance_s < 0:
            raise ValueError(f"approximate_sync_tolerance_seconds must be >= 0, got {tolerance_s}")
        self.queue_size = int(queue_size)
        self.approximate = bool(approximate)
        self.tolerance_ns = int(round(tolerance_s * 1e9))
        self.slots = tuple(slots)
        self._q: dict[str, list[tuple[int, int, Any]]] = {s: [] for s in self.slots}
        self._seq = 0  # tie-breaker keeps insertion order for equal stamps
        self._last = None  # stamp of the first slot in the last emitted set
        self._newest = None  # newest stamp seen on any slot
        self._period: dict[str, int] = {}  # last stamp interval per slot (ns), for the jump window
        self._prev: dict[str, int] = {}
        self.stats = SyncStats(dropped={s: 0 for s in self.slots}, received={s: 0 for s in self.slots})

    def window_ns(self) -> int:
        """How far back a stamp may lie behind the newest one and still be late traffic:
        ``queue_size`` periods of the slowest slot plus the tolerance (older messages could
        not pair anyway: their partners have left the queues); 1 s before any period is known.
        A recording shorter than the window replays without a reset (its first sets are late)."""
        period = max(self._period.values(), default=0)
        if period == 0:
            return UNKNOWN_PERIOD_WINDOW_NS + self.tolerance_ns
        return self.queue_size * period + self.tolerance_ns

    def reset(self) -> int:
        """Forget everything queued and the last set (counted as a time jump); returns the
        number of queued messages discarded."""
        n = 0
        for slot, q in self._q.items():
            self.stats.dropped[slot] += len(q)
            n += len(q)
            q.clear()
        self._last = self._newest = None
        self._prev.clear()
        self.stats.time_jumps += 1
        return n

    def reset_if_ahead_of(self, now_ns: int) -> bool:
        """Reset if the newest stamp lies more than the window after ``now_ns`` (a clock that
        jumped back); False if the stream already restarted near ``now_ns``."""
        if self._newest is None or self._newest <= int(now_ns) + self.window_ns():
            return False
        self.reset()
        return True

    def add(self, slot: str, stamp_ns: int, msg: Any) -> list[SyncedSet]:
        """Queue one message; return the sets it completes (oldest first)."""
        if slot not in self._q:
            raise KeyError(f"unknown slot {slot!r} (slots: {', '.join(self.slots)})")
        stamp_ns = int(stamp_ns)
        if self._newest is not None and stamp_ns < self._newest - self.window_ns():
            self.reset()
        self.stats.received[slot] += 1
        prev = self._prev.get(slot)
        if prev is not None and stamp_ns > prev:
            self._period[slot] = stamp_ns - prev
        self._prev[slot] = stamp_ns if prev is None else max(prev, stamp_ns)
        self._newest = stamp_ns if self._newest is None else max(self._newest, stamp_ns)
        if self._last is not None and stamp_ns < self._last - (self.tolerance_ns if self.approximate else 0):
            self.stats.late += 1
            self.stats.dropped[slot] += 1
            return []
        q = self._q[slot]
        self._seq += 1
        bisect.insort(q, (stamp_ns, self._seq, msg))
        while len(q) > self.queue_size:
            q.pop(0)
            self.stats.dropped[slot] += 1
        out = []
        while True:
            s = self._approx_set() if self.approximate else self._exact_set()
            if s is None:
                return out
            out.append(s)

    def pending(self) -> dict[str, int]:
        return {s: len(q) for s, q in self._q.items()}

    def _emit(self, picks: dict[str, int]) -> SyncedSet:
        msgs, stamps = {}, {}
        for slot, idx in picks.items():
            q = self._q[slot]
            stamp, _, msg = q[idx]
            msgs[slot], stamps[slot] = msg, stamp
            self.stats.dropped[slot] += idx  # older ones in this slot never made a set
            del q[: idx + 1]
        self.stats.sets += 1
        self._last = stamps[self.slots[0]]
        return SyncedSet(msgs=msgs, stamps=stamps)

    def _exact_set(self) -> SyncedSet | None:
        common = None
        for q in self._q.values():
            stamps = {e[0] for e in q}
            common = stamps if common is None else common & stamps
            if not common:
                return None
        stamp = min(common)
        picks = {slot: next(i for i, e in enumerate(q) if e[0] == stamp) for slot, q in self._q.items()}
        return self._emit(picks)

    def _approx_set(self) -> SyncedSet | None:
        first = self.slots[0]
        while self._q[first]:
            pivot = self._q[first][0][0]
            picks = {first: 0}
            for slot in self.slots[1:]:
                q = self._q[slot]
                if not q or q[-1][0] < pivot:
                    return None  # the nearest match may still arrive
                picks[slot] = min(range(len(q)), key=lambda i: (abs(q[i][0] - pivot), i))
            stamps = [self._q[s][i][0] for s, i in picks.items()]
            if self.tolerance_ns == 0 or max(stamps) - min(stamps) <= self.tolerance_ns:
                return self._emit(picks)
            # No partner close enough for this pivot: drop it and try the next one.
            self._q[first].pop(0)
            self.stats.dropped[first] += 1
        return None
