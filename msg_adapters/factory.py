"""Build messages of either flavour (rclpy or rosbags) from keyword fields.

rclpy message classes default-construct and take attribute assignment; rosbags message
classes are dataclasses whose every field is required. A factory hides the difference:
``factory.new("vision_msgs/msg/Detection3D", header=h, results=[...])`` fills any field
not given with its default, recursively, for rosbags.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import os
import sys
from functools import cache, lru_cache
from pathlib import Path
from typing import Any, Protocol

import numpy as np

_BASE_DEFAULTS = {"bool": False, "string": "", "wstring": ""}
_NP_DTYPES = {
    "uint8": np.uint8, "int8": np.int8, "byte": np.uint8, "char": np.uint8, "uint16": np.uint16,
    "int16": np.int16, "uint32": np.uint32, "int32": np.int32, "uint64": np.uint64, "int64": np.int64,
    "float32": np.float32, "float64": np.float64, "bool": np.bool_,
}


class MessageFactory(Protocol):
    def new(self, typename: str, **fields: Any) -> Any: ...

    def bytes_field(self, data: bytes | np.ndarray) -> Any: ...

    def points(self, xyz: np.ndarray) -> list: ...

    def derive(self, base: Any, **fields: Any) -> Any: ...


def _points(point: type, xyz: np.ndarray) -> list:
    """``point(x=, y=, z=)`` per row of an N x 3 array (either flavour's Point class)."""
    return [point(x=x, y=y, z=z) for x, y, z in np.asarray(xyz, dtype=np.float64).reshape(-1, 3).tolist()]


def is_rosbags_msg(msg: Any) -> bool:
    """rosbags messages carry ``__msgtype__``; rclpy ones carry ``_TYPE_SUPPORT`` on the class."""
    return hasattr(msg, "__msgtype__")


class RclpyFactory:
    """Messages from the rclpy-generated Python classes (e.g. ``sensor_msgs.msg.Image``)."""

    @staticmethod
    @cache
    def cls(typename: str) -> type:
        pkg, kind, name = typename.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)

    @staticmethod
    @cache
    def field_names(typename: str) -> frozenset[str]:
        return frozenset(RclpyFactory.cls(typename).get_fields_and_field_types())

    def new(self, typename: str, **fields: Any) -> Any:
        # The constructor takes the fields (one pass of the setters instead of defaults, then
        # assignments: 1.5-2x faster on the per-frame marker path). With ROS_PYTHON_CHECK_FIELDS
        # unset it silently drops unknown keywords, so they are checked here.
        if not self.field_names(typename).issuperset(fields):
            unknown = sorted(set(fields) - self.field_names(typename))
            raise AttributeError(f"{typename} has no field(s) {unknown}")
        return self.cls(typename)(**fields)

    def derive(self, base: Any, **fields: Any) -> Any:
        """A shallow copy of message ``base`` with ``fields`` replaced. Fields not given are the
        same objects as ``base``'s: assign them, never mutate them in place. Much cheaper than
        ``new`` for messages with many nested defaults (a Marker builds ~20 sub-messages)."""
        msg = copy.copy(base)
        for k, v in fields.items():
            setattr(msg, k, v)  # __slots__: an unknown name raises AttributeError
        return msg

    def points(self, xyz: np.ndarray) -> list:
        """geometry_msgs/Point per row of an N x 3 array (metres)."""
        return _points(self.cls("geometry_msgs/msg/Point"), xyz)

    def bytes_field(self, data: bytes | np.ndarray) -> Any:
        return data if isinstance(data, bytes) else np.ascontiguousarray(data, dtype=np.uint8).tobytes()


def _vision_msgs_dir() -> Path:
    """Where the vision_msgs .msg definitions are: an installed share dir, else this repo's."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    for prefix in prefixes:
        d = Path(prefix) / "share" / "vision_msgs" / "msg"
        if (d / "Detection3DArray.msg").is_file():
            return d
    d = Path(__file__).resolve().parent.parent / "interfaces" / "vision_msgs" / "msg"
    if (d / "Detection3DArray.msg").is_file():
        return d
    raise FileNotFoundError("vision_msgs .msg definitions not found (no share/vision_msgs/msg and no interfaces/)")


@lru_cache(maxsize=1)
def jazzy_typestore():
    """A rosbags typestore for ROS 2 Jazzy plus vision_msgs (which rosbags does not ship)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if "vision_msgs/msg/Detection3DArray" not in store.types:
        add: dict = {}
        for f in sorted(_vision_msgs_dir().glob("*.msg")):
            add.update(get_types_from_msg(f.read_text(), f"vision_msgs/msg/{f.stem}"))
        store.register(add)
    return store


class RosbagsFactory:
    """Messages from a rosbags typestore (default: Jazzy + vision_msgs)."""

    def __init__(self, typestore: Any | None = None):
        self.store = typestore if typestore is not None else jazzy_typestore()

    def _default(self, node: tuple) -> Any:
        kind, arg = node
        kind = int(kind)
        if kind == 1:  # BASE
            t = arg[0]
            return _BASE_DEFAULTS.get(t, 0.0 if t.startswith("float") else 0)
        if kind == 2:  # NAME
            return self.new(arg)
        sub, count = arg
        if int(sub[0]) == 1 and sub[1][0] in _NP_DTYPES:
            return np.zeros(count if kind == 3 else 0, dtype=_NP_DTYPES[sub[1][0]])
        return [self._default(sub) for _ in range(count)] if kind == 3 else []

    def new(self, typename: str, **fields: Any) -> Any:
        _, defs = self.store.fielddefs[typename]
        values = {}
        for name, node in defs:
            if name in fields:
                v = fields.pop(name)
                if int(node[0]) in (3, 4) and int(node[1][0][0]) == 1 and node[1][0][1][0] in _NP_DTYPES:
                    v = np.asarray(v, dtype=_NP_DTYPES[node[1][0][1][0]])
                values[name] = v
            else:
                values[name] = self._default(node)
        if fields:
            raise TypeError(f"{typename} has no field(s) {sorted(fields)}")
        return self.store.types[typename](**values)

    def bytes_field(self, data: bytes | np.ndarray) -> Any:
        return np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else np.asarray(data, np.uint8)

    def derive(self, base: Any, **fields: Any) -> Any:
        """A copy of message ``base`` with ``fields`` replaced (fields not given are shared)."""
        return dataclasses.replace(base, **fields)

    def points(self, xyz: np.ndarray) -> list:
        """geometry_msgs/Point per row of an N x 3 array (metres)."""
        return _points(self.store.types["geometry_msgs/msg/Point"], xyz)
