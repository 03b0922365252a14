"""Bag reading/writing without a ROS runtime: info, damaged and non-bag inputs, atomic output."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from msg_adapters import RosbagsFactory, jazzy_typestore
from msg_adapters.camera_info import camera_infos_from_stereo
from msg_adapters.image import array_to_image, rgb_to_compressed
from sc_ros.bag.io import AtomicBagWriter, BagError, BagReader
from sc_ros.bag.tools import BagSettings, info, resolve_topics, stereo_sets
from sc_ros.bag.topics import PRESETS
from sc_ros.geometry.camera import kitti_like_camera


def write_stereo_bag(path: Path, frames: int = 6, w: int = 96, h: int = 32, topics=None, skip_right=(),
                     right_offset_ns: int = 0, extra=None, compressed: bool = False):
    """A tiny stereo recording: random images, KITTI-like calibration scaled to w x h, 10 Hz.
    ``right_offset_ns`` shifts the right camera's stamps; ``extra(writer, factory, i, t)`` may
    write more topics per frame; ``compressed``: JPEG CompressedImage on ``<image>/compressed``."""
    topics = topics or PRESETS["default"]
    store = jazzy_typestore()
    f = RosbagsFactory(store)
    cam = kitti_like_camera().scaled(w / 1242, h / 375, w, h)
    rng = np.random.default_rng(0)
    wr = AtomicBagWriter(path, store)
    for i in range(frames):
        t = 1_700_000_000_000_000_000 + i * 100_000_000
        stamp = f.new("builtin_interfaces/msg/Time", sec=t // 10**9, nanosec=t % 10**9)
        hl = f.new("std_msgs/msg/Header", stamp=stamp, frame_id="left_optical")
        tr = t + right_offset_ns
        stamp_r = f.new("builtin_interfaces/msg/Time", sec=tr // 10**9, nanosec=tr % 10**9)
        hr = f.new("std_msgs/msg/Header", stamp=stamp_r, frame_id="right_optical")
        li, ri = camera_infos_from_stereo(cam, hl, hr, factory=f)
        wr.write(topics["left_info"], "sensor_msgs/msg/CameraInfo", t, li)
        wr.write(topics["right_info"], "sensor_msgs/msg/CameraInfo", t, ri)
        for side, hdr, dt in (("left", hl, 1000), ("right", hr, 2000)):
            img = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
            if side == "right" and i in skip_right:
                continue
            if compressed:
                wr.write(topics[f"{side}_image"] + "/compressed", "sensor_msgs/msg/CompressedImage", t + dt,
                         rgb_to_compressed(img, "jpeg", hdr, factory=f))
            else:
                wr.write(topics[f"{side}_image"], "sensor_msgs/msg/Image", t + dt, array_to_image(img, "bgr8", hdr, f))
        if extra is not None:
            extra(wr, f, i, t)
    return wr.close()


def test_info_lists_topics_and_stereo_sets(tmp_path):
    bag = write_stereo_bag(tmp_path / "b", frames=6, skip_right=(2,))
    text = info(str(bag), BagSettings(dict(PRESETS["default"])))
    assert "/left/image_rect" in text and "sensor_msgs/msg/Image" in text
    assert "stereo sets: 5" in text and "duration: 0.500" in text


def test_info_with_wrong_topics_names_what_is_there(tmp_path):
    bag = write_stereo_bag(tmp_path / "b", frames=2)
    text = info(str(bag), BagSettings(dict(PRESETS["kitti2bag"])))
    assert "stereo sets: none" in text and "/kitti/camera_color_left/image_raw" in text and "/left/image_rect [" in text


def test_kitti2bag_layout_and_bare_mcap(tmp_path):
    bag = write_stereo_bag(tmp_path / "k", frames=3, topics=PRESETS["kitti2bag"])
    bare = tmp_path / "bare.mcap"
    shutil.copy(next(bag.glob("*.mcap")), bare)  # an MCAP file without metadata.yaml
    with BagReader(bare) as r:
        assert resolve_topics(r, PRESETS["kitti2bag"])["left_image"] == "/kitti/camera_color_left/image_raw"
        assert sum(len(s) for _, s, _ in stereo_sets(r, BagSettings(dict(PRESETS["kitti2bag"])))) == 3


def test_empty_bag_and_non_bag(tmp_path):
    empty = AtomicBagWriter(tmp_path / "empty", jazzy_typestore()).close()
    assert "(none: the recording is empty)" in info(str(empty), BagSettings(dict(PRESETS["default"])))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not a bag at all" * 10)
    with pytest.raises(BagError, match="not a readable rosbag2"):
        BagReader(junk)
    with pytest.raises(BagError, match="no such file"):
        BagReader(tmp_path / "missing")


def test_truncated_mcap_is_read_as_far_as_possible(tmp_path):
    bag = write_stereo_bag(tmp_path / "b", frames=8)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with BagReader(cut) as r:
        assert r.report.recovered
        n = sum(len(s) for _, s, _ in stereo_sets(r, BagSettings(dict(PRESETS["default"]))))
        assert 1 <= n < 8
        assert any("cut off" in s for s in r.report.skipped)


def test_writer_is_atomic(tmp_path):
    wr = AtomicBagWriter(tmp_path / "out", jazzy_typestore())
    wr.write_raw("/x", "std_msgs/msg/String", 1, bytes(jazzy_typestore().serialize_cdr(
        RosbagsFactory().new("std_msgs/msg/String", data="hi"), "std_msgs/msg/String")))
    assert not (tmp_path / "out").exists()  # nothing at the final name until finalised
    wr.abort()
    assert not (tmp_path / "out").exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(BagError, match="exists already"):
        AtomicBagWriter(write_stereo_bag(tmp_path / "b", frames=1), jazzy_typestore())


def _msg_dict(msg):
    """A rosbags message as plain dicts/lists (what mcap_ros2's encoder takes)."""
    if hasattr(msg, "__dataclass_fields__"):
        return {k: _msg_dict(getattr(msg, k)) for k in msg.__dataclass_fields__ if k != "__msgtype__"}
    if isinstance(msg, np.ndarray):
        return msg.tobytes() if msg.dtype == np.uint8 else msg.tolist()
    if isinstance(msg, list):
        return [_msg_dict(m) for m in msg]
    return msg


def test_bags_from_other_writers_sqlite3_and_mcap_ros2(tmp_path):
    """A sqlite3 rosbag2 (rosbags writer) and a bare zstd-chunked MCAP written by the independent
    mcap_ros2 writer are read like our own recordings, also when the MCAP is cut off."""
    from mcap_ros2.writer import Writer as McapRos2Writer
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import StoragePlugin

    src = write_stereo_bag(tmp_path / "src", frames=30)
    store = jazzy_typestore()
    with BagReader(src) as r:
        msgs = list(r.messages())
    sq = Writer(tmp_path / "sqlite_bag", version=8, storage_plugin=StoragePlugin.SQLITE3)
    sq.open()
    conns = {}
    for m in msgs:
        if m.topic not in conns:
            conns[m.topic] = sq.add_connection(m.topic, m.msgtype, typestore=store)
        sq.write(conns[m.topic], m.log_time, m.data)
    sq.close()
    settings = BagSettings(dict(PRESETS["default"]))
    with BagReader(tmp_path / "sqlite_bag") as r:
        assert sum(len(s) for _, s, _ in stereo_sets(r, settings)) == 30

    path = tmp_path / "other.mcap"
    with open(path, "wb") as fh:
        w = McapRos2Writer(fh, chunk_size=200_000)
        schemas = {}
        for m in msgs:
            if m.msgtype not in schemas:
                schemas[m.msgtype] = w.register_msgdef(m.msgtype, store.generate_msgdef(m.msgtype, ros_version=2)[0])
            w.write_message(m.topic, schemas[m.msgtype], _msg_dict(store.deserialize_cdr(m.data, m.msgtype)),
                            log_time=m.log_time, publish_time=m.log_time)
        w.finish()
    with BagReader(path) as r:
        assert not r.report.recovered
        assert sum(len(s) for _, s, _ in stereo_sets(r, settings)) == 30
    cut = tmp_path / "other_cut.mcap"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.75)])
    with BagReader(cut) as r:
        n = sum(len(s) for _, s, _ in stereo_sets(r, settings))
        assert r.report.recovered and 1 <= n < 30  # whole zstd chunks before the cut survive
