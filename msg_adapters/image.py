"""sensor_msgs/Image and CompressedImage <-> numpy.

``image_to_array`` returns the message's own layout (H x W x C, uint8 or uint16) as a
zero-copy view where the layout allows (native byte order; row padding in ``step`` is
skipped by strides). ``image_to_rgb`` gives the project's working format, H x W x 3 uint8
RGB (mono16 scaled to 8 bit by its top byte).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from msg_adapters.errors import AdapterError
from msg_adapters.factory import MessageFactory, RclpyFactory

# encoding -> (channels, dtype)
ENCODINGS: dict[str, tuple[int, type]] = {
    "rgb8": (3, np.uint8),
    "bgr8": (3, np.uint8),
    "rgba8": (4, np.uint8),
    "bgra8": (4, np.uint8),
    "mono8": (1, np.uint8),
    "mono16": (1, np.uint16),
}


def _buffer(data: Any) -> np.ndarray:
    """The message's byte payload as a uint8 array without copying (bytes, array.array, ndarray)."""
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8)
    return np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)


def image_to_array(msg: Any) -> np.ndarray:
    """H x W x C array in the message's encoding (channel order untouched)."""
    enc = msg.encoding
    if enc not in ENCODINGS:
        raise AdapterError("encoding", f"unsupported image encoding {enc!r} (supported: {', '.join(ENCODINGS)})")
    ch, dtype = ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h == 0 or w == 0:
        raise AdapterError("height/width", f"zero-size image {w}x{h}")
    row = w * ch * np.dtype(dtype).itemsize
    if step < row:
        raise AdapterError("step", f"step {step} < width*channels*bytes = {row}")
    buf = _buffer(msg.data)
    if buf.size != step * h:
        raise AdapterError("data", f"data length {buf.size} != step*height = {step}*{h} = {step * h}")
    rows = buf.reshape(h, step)[:, :row]
    if dtype is np.uint8:
        return rows.reshape(h, w, ch)
    big = bool(msg.is_bigendian)
    wire = np.dtype(dtype).newbyteorder(">" if big else "<")
    arr = np.ascontiguousarray(rows).view(wire).reshape(h, w, ch)
    return arr if wire.isnative else arr.astype(dtype)


def image_to_rgb(msg: Any) -> np.ndarray:
    """H x W x 3 uint8 RGB from any supported encoding."""
    arr = image_to_array(msg)
    enc = msg.encoding
    if enc == "rgb8":
        return arr
    if enc == "bgr8":
        return arr[..., ::-1]
    if enc == "rgba8":
        return arr[..., :3]
    if enc == "bgra8":
        return arr[..., 2::-1]
    if enc == "mono16":
        arr = (arr >> 8).astype(np.uint8)
    return np.repeat(arr, 3, axis=2)


def array_to_image(arr: np.ndarray, encoding: str, header: Any = None,
                   factory: MessageFactory | None = None) -> Any:
    """An Image message holding ``arr`` (H x W x C or H x W) in ``encoding``, native byte order."""
    factory = factory or RclpyFactory()
    if encoding not in ENCODINGS:
        raise AdapterError("encoding", f"unsupported image encoding {encoding!r}")
    ch, dtype = ENCODINGS[encoding]
    a = np.asarray(arr)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] != ch or a.dtype != dtype:
        raise AdapterError("data", f"array {a.shape} {a.dtype} does not fit {encoding} ({ch} x {np.dtype(dtype)})")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise AdapterError("height/width", f"zero-size image {a.shape[1]}x{a.shape[0]}")
    fields = dict(
        height=a.shape[0], width=a.shape[1], encoding=encoding,
        is_bigendian=int(np.little_endian is False and a.dtype.itemsize > 1),
        step=a.shape[1] * ch * a.dtype.itemsize,
        data=factory.bytes_field(np.ascontiguousarray(a).reshape(-1).view(np.uint8)),
    )
    if header is not None:
        fields["header"] = header
    return factory.new("sensor_msgs/msg/Image", **fields)


def compressed_to_rgb(msg: Any) -> np.ndarray:
    """Decode a sensor_msgs/CompressedImage (jpeg or png) to H x W x 3 uint8 RGB."""
    buf = _buffer(msg.data)
    if buf.size == 0:
        raise AdapterError("data", "empty compressed image")
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if img is None:
        raise AdapterError("data", f"could not decode compressed image (format {msg.format!r})")
    return img[..., ::-1]


def rgb_to_compressed(rgb: np.ndarray, fmt: str = "jpeg", header: Any = None, quality: int = 90,
                      factory: MessageFactory | None = None) -> Any:
    """Encode H x W x 3 RGB as a CompressedImage (``format`` 'rgb8; jpeg compressed bgr8' style)."""
    factory = factory or RclpyFactory()
    ext = {"jpeg": ".jpg", "jpg": ".jpg", "png": ".png"}.get(fmt)
    if ext is None:
        raise AdapterError("format", f"unsupported compression {fmt!r} (jpeg, png)")
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if ext == ".jpg" else []
    ok, enc = cv2.imencode(ext, np.ascontiguousarray(rgb[..., ::-1]), params)
    if not ok:
        raise AdapterError("data", "image encoding failed")
    fields = dict(format=f"rgb8; {'jpeg' if ext == '.jpg' else 'png'} compressed bgr8",
                  data=factory.bytes_field(enc.tobytes()))
    if header is not None:
        fields["header"] = header
    return factory.new("sensor_msgs/msg/CompressedImage", **fields)
