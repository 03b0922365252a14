"""The stereo synchroniser on its own: exact, approximate, jitter, drops, out-of-order arrival."""

import random

import pytest

from sc_ros.pipeline.sync import STEREO_SLOTS, StereoSynchronizer

MS = 1_000_000


def _feed(sync, events):
    out = []
    for slot, stamp in events:
        out += sync.add(slot, stamp, (slot, stamp))
    return out


def _frames(stamps_by_slot):
    return [(slot, t) for i in range(len(stamps_by_slot[STEREO_SLOTS[0]]))
            for slot in STEREO_SLOTS for t in [stamps_by_slot[slot][i]]]


def test_exact_pairs_equal_stamps_and_rejects_jitter():
    base = [i * 100 * MS for i in range(10)]
    exact = {s: base for s in STEREO_SLOTS}
    sets = _feed(StereoSynchronizer(), _frames(exact))
    assert [s.stamp for s in sets] == base
    assert all(len(set(s.stamps.values())) == 1 for s in sets)
    jittered = dict(exact, right_image=[t + 3 * MS for t in base], right_info=[t + 3 * MS for t in base])
    sync = StereoSynchronizer()
    assert _feed(sync, _frames(jittered)) == []
    assert sync.stats.dropped_total > 0  # bounded queues drop what can never pair


def test_approximate_pairs_jittered_stamps_within_tolerance():
    rng = random.Random(0)
    base = [i * 100 * MS for i in range(20)]
    jit = {s: [t + (0 if s.startswith("left") else rng.randint(-4, 4) * MS) for t in base] for s in STEREO_SLOTS}
    jit["right_info"] = jit["right_image"]
    sync = StereoSynchronizer(approximate=True, tolerance_s=0.005)
    sets = _feed(sync, _frames(jit))
    # The last set waits for a later message that never comes: all but it are emitted.
    assert [s.stamp for s in sets] == base[:-1] or [s.stamp for s in sets] == base
    for s in sets:
        i = base.index(s.stamp)
        assert s.stamps["right_image"] == jit["right_image"][i]
    tight = StereoSynchronizer(approximate=True, tolerance_s=0.001)
    got = _feed(tight, _frames(jit))
    assert all(max(s.stamps.values()) - min(s.stamps.values()) <= MS for s in got)
    assert len(got) < len(sets)


def test_drops_are_counted_and_newer_sets_still_form():
    base = [i * 100 * MS for i in range(6)]
    events = [(s, t) for t in base for s in STEREO_SLOTS if not (s == "right_image" and t == base[2])]
    sync = StereoSynchronizer()
    sets = _feed(sync, events)
    assert [s.stamp for s in sets] == [b for b in base if b != base[2]]
    assert sync.stats.dropped["left_image"] == 1 and sync.stats.dropped["right_image"] == 0


@pytest.mark.parametrize("approximate", [False, True])
def test_out_of_order_arrival(approximate):
    base = [i * 100 * MS for i in range(8)]
    events = [(s, t) for t in base for s in STEREO_SLOTS]
    rng = random.Random(3)
    # Shuffle within windows of 4 messages: arrival order differs from stamp order.
    shuffled = []
    for i in range(0, len(events), 4):
        chunk = events[i:i + 4]
        rng.shuffle(chunk)
        shuffled += chunk
    # Swap two whole frames' right images to arrive late.
    sync = StereoSynchronizer(queue_size=5, approximate=approximate, tolerance_s=0.001)
    sets = _feed(sync, shuffled)
    got = [s.stamp for s in sets]
    assert got == sorted(got)
    assert len(got) >= len(base) - 1
    for s in sets:
        assert len(set(s.stamps.values())) == 1


def test_late_message_after_emitted_set_is_dropped():
    sync = StereoSynchronizer()
    _feed(sync, [(s, 10 * MS) for s in STEREO_SLOTS])
    assert sync.add("left_image", 5 * MS, None) == []
    assert sync.stats.late == 1


def test_queue_size_bounds_memory():
    sync = StereoSynchronizer(queue_size=3)
    for i in range(50):
        sync.add("left_image", i * MS, None)
    assert sync.pending()["left_image"] == 3 and sync.stats.dropped["left_image"] == 47


def test_bad_parameters():
    with pytest.raises(ValueError, match="queue_size"):
        StereoSynchronizer(queue_size=0)
    with pytest.raises(ValueError, match="tolerance"):
        StereoSynchronizer(approximate=True, tolerance_s=-1)
    with pytest.raises(KeyError, match="unknown slot"):
        StereoSynchronizer().add("depth", 0, None)


def test_a_replayed_stream_resets_the_synchroniser_and_pairs_again():
    """The same 8 stamps twice (a recording replayed or looped): every set of both passes forms,
    the jump back is counted once; before the reset the second pass formed 1 set of 8."""
    base = [5_000 * MS + i * 100 * MS for i in range(8)]
    sync = StereoSynchronizer(queue_size=5)
    sets = _feed(sync, _frames({s: base for s in STEREO_SLOTS}) * 2)
    assert [s.stamp for s in sets] == base + base
    assert sync.stats.time_jumps == 1 and sync.stats.sets == 16
    assert sync.stats.unpaired() == {s: 0 for s in STEREO_SLOTS}


def test_late_messages_inside_the_window_do_not_reset():
    sync = StereoSynchronizer(queue_size=5)
    base = [i * 100 * MS for i in range(10)]
    _feed(sync, _frames({s: base for s in STEREO_SLOTS}))
    assert sync.add("left_image", base[6], None) == [] and sync.stats.late == 1  # 0.3 s old: late
    assert sync.stats.time_jumps == 0
    sync.add("left_image", base[9] - 2_000 * MS, None)  # 2 s back: more than 5 periods and 1 s
    assert sync.stats.time_jumps == 1


def test_unpaired_counts_every_message_in_no_set():
    """Left/right 50 us apart under exact sync: all 24 messages are unpaired, in messages, per
    slot (dropped or still queued), and no set is lost twice in the set count."""
    base = [i * 100 * MS for i in range(6)]
    right = [t + 50_000 for t in base]
    sync = StereoSynchronizer()
    assert _feed(sync, _frames({"left_image": base, "left_info": base, "right_image": right,
                                "right_info": right})) == []
    assert sync.stats.unpaired() == {s: 6 for s in STEREO_SLOTS}
    assert sum(sync.stats.unpaired().values()) == 24


def test_a_clock_jump_resets_only_when_the_stamps_have_not():
    sync = StereoSynchronizer(queue_size=5)
    base = [10_000 * MS + i * 100 * MS for i in range(8)]
    _feed(sync, _frames({s: base for s in STEREO_SLOTS}))
    assert not sync.reset_if_ahead_of(base[-1] - 100 * MS)  # within the window: late traffic, no reset
    assert sync.reset_if_ahead_of(base[0] - 5_000 * MS) and sync.stats.time_jumps == 1
    sync.add("left_image", base[0], None)  # the replayed pass's first message, queued
    assert not sync.reset_if_ahead_of(base[0]) and sync.pending()["left_image"] == 1
