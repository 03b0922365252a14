"""The locally built vision_msgs must be wire-identical to upstream Jazzy's."""

import json
from pathlib import Path

from ament_index_python.packages import get_package_share_directory

UPSTREAM_DETECTION3DARRAY = "RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018"


def _hash(name: str) -> str:
    share = Path(get_package_share_directory("vision_msgs"))
    desc = json.loads((share / "msg" / f"{name}.json").read_text())
    return next(h["hash_string"] for h in desc["type_hashes"] if h["type_name"] == f"vision_msgs/msg/{name}")


def test_detection3darray_hash_equals_upstream():
    assert _hash("Detection3DArray") == UPSTREAM_DETECTION3DARRAY


def test_required_messages_import():
    from vision_msgs.msg import (  # noqa: F401
        BoundingBox2D,
        BoundingBox3D,
        Detection2D,
        Detection2DArray,
        Detection3D,
        Detection3DArray,
        LabelInfo,
        ObjectHypothesis,
        ObjectHypothesisWithPose,
        Point2D,
        Pose2D,
        VisionClass,
    )

    d = Detection3D()
    assert [f for f in d.get_fields_and_field_types()] == ["header", "results", "bbox", "id"]
