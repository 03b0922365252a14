"""pipeline/tracking.py: the node's tracking stage (poses by stamp, parameters, ids per detection)."""

from __future__ import annotations

import numpy as np

from sc_ros.geometry.object3d import Object3D
from sc_ros.pipeline.params import BY_NAME, validate
from sc_ros.pipeline.tracking import TrackingStage, track_param_name, tracker_config_from_params


def _pose(z):
    T = np.eye(4)
    T[2, 3] = z
    return T


def test_pose_lookup_by_stamp_and_restart():
    st = TrackingStage(max_pose_age_s=0.2)
    for k in range(5):
        st.add_pose(1_000_000_000 + k * 100_000_000, _pose(k))
    assert st.pose_at(999_999_999) is None                             # before the first pose
    assert st.pose_at(1_250_000_000)[2, 3] == 2.0                      # the latest at or before
    assert st.pose_at(1_400_000_000 + 200_000_000)[2, 3] == 4.0        # 0.2 s old: still used
    assert st.pose_at(1_400_000_000 + 200_000_001) is None             # older: not
    st.add_pose(500_000_000, _pose(9))                                 # a replay restarted
    assert st.pose_at(600_000_000)[2, 3] == 9.0 and st.pose_at(1_250_000_000) is None   # history cleared


def test_ids_per_detection_and_live_thresholds():
    st = TrackingStage()
    cars = [Object3D(cls="Car", score=0.9, dims=(1.5, 1.6, 3.9), location=(x, 1.6, 20.0)) for x in (-4.0, 4.0)]
    ids0, marks0, tracks0, pub0 = st.step(cars, 0)
    assert ids0 == ["", ""] and marks0 == [None, None] and tracks0 == [] and pub0 == cars
    ids1, marks1, tracks1, pub1 = st.step(cars, 100_000_000)
    assert all(ids1) and len(set(ids1)) == 2 and {t.track_id for t in tracks1} == {int(i) for i in ids1}
    assert all(m[0] == i and m[1].shape == (3,) for m, i in zip(marks1, ids1))
    st.set_config(tracker_config_from_params({track_param_name("Car", "min_hits"): 5}))
    st.reset()
    for k in range(4):
        ids, _, _, _ = st.step(cars, 200_000_000 + k * 100_000_000)
        assert ids == ["", ""]                                         # min_hits 5 now
    assert all(st.step(cars, 600_000_000)[0])


def test_tracker_parameters_have_ranges_and_defaults():
    for cls in ("Car", "Pedestrian", "Cyclist"):
        p = BY_NAME[track_param_name(cls, "gate_m")]
        assert not p.read_only and p.range[0] < p.default < p.range[1]
        assert "must be in" in validate(p.name, 1000.0)
    assert BY_NAME["tracking"].default is True and BY_NAME["odom_topic"].read_only
    assert "one of" in validate("odom_child_axes", "sideways")


def _person(cls, score):
    """One walker at 12 m, as the detector reports it in ``cls`` (a fixed left box, px)."""
    return Object3D(cls=cls, score=score, dims=(1.75, 0.66, 0.84), location=(0.0, 1.65, 12.0),
                    box_left=(588.0, 68.0, 630.0, 172.0))


def test_a_person_reported_in_two_classes_gets_one_id_and_groups_are_parameters():
    st = TrackingStage()
    for k in range(3):
        frame = [_person("Pedestrian", 0.6), _person("Cyclist", 0.4)]
        ids, _, tracks, _ = st.step(frame, k * 100_000_000)
    assert ids[0] and ids[1] == ""            # the duplicate was merged into the pedestrian's track
    assert [t.cls for t in tracks] == ["Pedestrian"]
    st = TrackingStage(tracker_config_from_params({"track_class_groups": "", "track_same_object_iou": 0.7}))
    for k in range(3):
        ids, _, tracks, _ = st.step([_person("Pedestrian", 0.6), _person("Cyclist", 0.4)], k * 100_000_000)
    assert all(ids) and sorted(t.cls for t in tracks) == ["Cyclist", "Pedestrian"]
    assert "track_class_groups" in BY_NAME and validate("track_same_object_iou", 0.7) is None


def test_a_tracked_person_is_published_with_its_tracks_class():
    """The detector calls a person a cyclist in one frame (higher cyclist score): detections_3d
    still says Pedestrian, the class of the track's summed scores, and the id stays."""
    st = TrackingStage()
    for k in range(4):
        ids, _, _, pub = st.step([_person("Pedestrian", 0.6), _person("Cyclist", 0.4)], k * 100_000_000)
    tid = ids[0]
    frame = [_person("Pedestrian", 0.35), _person("Cyclist", 0.5)]
    ids, _, tracks, pub = st.step(frame, 400_000_000)
    assert ids == ["", tid]                                   # the cyclist detection is the kept one
    assert [o.cls for o in pub] == ["Pedestrian", "Pedestrian"] and pub[1].score == 0.5
    assert frame[1].cls == "Cyclist"                          # the detector's object is not changed
    assert [t.cls for t in tracks] == ["Pedestrian"]
    st = TrackingStage(tracker_config_from_params({"track_class_groups": ""}))
    for k in range(3):
        _, _, _, pub = st.step([_person("Cyclist", 0.5)], k * 100_000_000)
    assert [o.cls for o in pub] == ["Cyclist"]                # without groups: the detector's class
