"""Image adapters: bit-exact round trips for every encoding, on rclpy and rosbags messages."""

import numpy as np
import pytest

from msg_adapters import AdapterError, RclpyFactory, RosbagsFactory
from msg_adapters.image import (
    ENCODINGS,
    array_to_image,
    compressed_to_rgb,
    image_to_array,
    image_to_rgb,
    rgb_to_compressed,
)

FACTORIES = {"rclpy": RclpyFactory(), "rosbags": RosbagsFactory()}


def _random(enc, h=7, w=5, seed=0):
    ch, dtype = ENCODINGS[enc]
    rng = np.random.default_rng(seed)
    return rng.integers(0, np.iinfo(dtype).max, size=(h, w, ch), endpoint=True).astype(dtype)


@pytest.mark.parametrize("flavour", FACTORIES)
@pytest.mark.parametrize("enc", list(ENCODINGS))
def test_round_trip_bit_exact(flavour, enc):
    arr = _random(enc)
    msg = array_to_image(arr, enc, factory=FACTORIES[flavour])
    back = image_to_array(msg)
    assert back.dtype == arr.dtype and np.array_equal(back, arr)


@pytest.mark.parametrize("flavour", FACTORIES)
def test_rgb_conversion_channel_order(flavour):
    f = FACTORIES[flavour]
    rgb = _random("rgb8")
    bgr = rgb[..., ::-1].copy()
    assert np.array_equal(image_to_rgb(array_to_image(bgr, "bgr8", factory=f)), rgb)
    rgba = np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 7, np.uint8)], axis=2)
    assert np.array_equal(image_to_rgb(array_to_image(rgba, "rgba8", factory=f)), rgb)
    bgra = np.concatenate([bgr, np.full(rgb.shape[:2] + (1,), 7, np.uint8)], axis=2)
    assert np.array_equal(image_to_rgb(array_to_image(bgra, "bgra8", factory=f)), rgb)
    m16 = _random("mono16")
    out = image_to_rgb(array_to_image(m16, "mono16", factory=f))
    assert out.shape == m16.shape[:2] + (3,) and np.array_equal(out[..., 1], (m16[..., 0] >> 8).astype(np.uint8))


def test_step_padding_is_honoured_and_zero_copy():
    f = RclpyFactory()
    rgb = _random("rgb8", h=4, w=3)
    step = 3 * 3 + 5
    raw = np.zeros((4, step), np.uint8)
    raw[:, :9] = rgb.reshape(4, 9)
    raw[:, 9:] = 255  # padding must be ignored
    msg = f.new("sensor_msgs/msg/Image", height=4, width=3, encoding="rgb8", step=step, data=raw.tobytes())
    out = image_to_array(msg)
    assert np.array_equal(out, rgb)
    assert not out.flags.owndata  # a view on the message buffer


def test_big_endian_mono16():
    f = RosbagsFactory()
    m16 = _random("mono16", h=3, w=4)
    data = m16.astype(">u2").tobytes()
    msg = f.new("sensor_msgs/msg/Image", height=3, width=4, encoding="mono16", is_bigendian=1, step=8,
                data=np.frombuffer(data, np.uint8))
    assert np.array_equal(image_to_array(msg), m16)


@pytest.mark.parametrize("fields, field", [
    (dict(encoding="yuv422"), "encoding"),
    (dict(step=5), "step"),
    (dict(height=0), "height/width"),
    (dict(data=bytes(10)), "data"),
])
def test_bad_images_name_the_field(fields, field):
    f = RclpyFactory()
    base = dict(height=4, width=3, encoding="rgb8", step=9, data=bytes(36))
    base.update(fields)
    with pytest.raises(AdapterError) as e:
        image_to_array(f.new("sensor_msgs/msg/Image", **base))
    assert e.value.field == field


@pytest.mark.parametrize("flavour", FACTORIES)
def test_compressed_png_is_lossless_and_jpeg_close(flavour):
    f = FACTORIES[flavour]
    rgb = _random("rgb8", h=32, w=48)
    assert np.array_equal(compressed_to_rgb(rgb_to_compressed(rgb, "png", factory=f)), rgb)
    smooth = np.zeros((32, 48, 3), np.uint8)
    smooth[..., 0] = np.linspace(0, 255, 48, dtype=np.uint8)[None]
    smooth[..., 2] = 200
    dec = compressed_to_rgb(rgb_to_compressed(smooth, "jpeg", quality=95, factory=f))
    assert np.abs(dec.astype(int) - smooth).mean() < 3.0


def test_undecodable_compressed_image():
    msg = RclpyFactory().new("sensor_msgs/msg/CompressedImage", format="jpeg", data=b"not an image")
    with pytest.raises(AdapterError, match="decode"):
        compressed_to_rgb(msg)
