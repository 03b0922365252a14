"""What the node and ``bag process`` publish of a detector's output: the classes asked for
(``class_names``, limited to the model's classes) up to ``max_depth`` metres.

``max_depth`` 0 means the depth range of the model's training data, read from the checkpoint:
a checkpoint may store it as ``train_config.data.max_depth``; a model trained on the
synthetic generator has its scene settings in ``train_config.data.synth.scene`` and the
generator labels objects only up to ``SceneConfig.max_depth`` (70 m by default; farther
ones become DontCare), so nothing it learned to detect lies beyond that. A detection
beyond the training range is extrapolation (on the demo recording such detections are
false positives). A KITTI-trained checkpoint without a stored range gets no limit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from sc_ros.geometry.object3d import Object3D


def training_depth_range(meta: dict) -> tuple[float, str]:
    """(metres, where it comes from) of the checkpoint's training data; ``inf`` if unknown."""
    data = (meta.get("train_config") or {}).get("data") or {}
    if data.get("max_depth"):
        return float(data["max_depth"]), "the checkpoint's training data (train_config.data.max_depth)"
    if data.get("source") == "synth":
        from sc_ros.data.scene import SceneConfig

        scene = (data.get("synth") or {}).get("scene") or {}
        if "max_depth" in scene:
            return float(scene["max_depth"]), "the checkpoint's synthetic scene settings (data.synth.scene.max_depth)"
        return float(SceneConfig().max_depth), ("the synthetic generator's labelled depth range (SceneConfig.max_depth;"
                                                " the checkpoint stores no depth range of its own)")
    return math.inf, "no limit (the checkpoint stores no training depth range)"


def effective_max_depth(value: float, meta: dict) -> tuple[float, str]:
    """The ``max_depth`` parameter resolved: ``value`` if > 0, else the training range."""
    if value and value > 0:
        return float(value), "the max_depth parameter"
    return training_depth_range(meta)


def published_classes(requested: Sequence[str], model_classes: Sequence[str]) -> tuple[list[str], list[str]]:
    """(``requested`` names the model has, in the model's order; names it does not have)."""
    known = [c for c in model_classes if c in requested]
    return known, [c for c in requested if c not in model_classes]


def keep(objects: list[Object3D], classes: Sequence[str], max_depth: float) -> list[Object3D]:
    """Objects of ``classes`` whose bottom centre lies at most ``max_depth`` m ahead (camera z)."""
    wanted = set(classes)
    return [o for o in objects if o.cls in wanted and float(o.location[2]) <= max_depth]
