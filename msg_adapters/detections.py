"""list[Object3D] <-> vision_msgs / visualization_msgs messages.

Frame: the left rectified camera optical frame (x right, y down, z forward, metres);
every output header is the left image header. ``BoundingBox3D.center`` is the box's
**geometric** centre (``y = y_bottom - h/2``), its orientation the rotation ``rotation_y``
about the camera y axis, and ``size = (l, h, w)`` along the box's own x (heading), y
(down) and z axes. :func:`box_pose` / :func:`object_from_box_pose` are the one place this
conversion lives; markers use them too.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from msg_adapters.errors import AdapterError
from msg_adapters.factory import MessageFactory, RclpyFactory
from sc_ros.geometry import box3d
from sc_ros.geometry.object3d import Object3D

# Marker type / action constants of visualization_msgs/Marker.
ARROW, LINE_LIST, TEXT_VIEW_FACING = 0, 5, 9
ADD, DELETEALL = 0, 3

_COLOURS = {"Car": (0.1, 0.9, 0.2), "Pedestrian": (1.0, 0.3, 0.1), "Cyclist": (0.2, 0.5, 1.0)}
# Box edges over the corners of geometry.box3d.corners (bottom face 0-3, top face k+4 above k).
_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
_EDGE_INDEX = np.array(_EDGES).reshape(-1)  # LINE_LIST point order: both ends of each edge in turn


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def box_pose(obj: Object3D) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre xyz, quaternion xyzw, size (l, h, w)) of an object's 3D box, camera frame, metres."""
    h, w, l = obj.dims
    centre = obj.location - np.array([0.0, h / 2.0, 0.0])
    half = obj.rotation_y / 2.0
    quat = np.array([0.0, math.sin(half), 0.0, math.cos(half)])
    return centre, quat, np.array([l, h, w])


def _yaw_from_quaternion(q: np.ndarray) -> float:
    """rotation_y of a rotation about the camera y axis (heading = R @ x = (cos ry, 0, -sin ry))."""
    x, y, z, w = q / np.linalg.norm(q)
    r00 = 1 - 2 * (y * y + z * z)
    r20 = 2 * (x * z - w * y)
    return math.atan2(-r20, r00)


def object_from_box_pose(cls: str, score: float, centre: np.ndarray, quat: np.ndarray,
                         size: np.ndarray) -> Object3D:
    """Inverse of :func:`box_pose` (alpha recomputed from position and yaw)."""
    l, h, w = (float(v) for v in size)
    q = np.asarray(quat, dtype=np.float64)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise AdapterError("bbox.center.orientation", "quaternion is zero or not finite")
    ry = _wrap(_yaw_from_quaternion(q))
    loc = np.asarray(centre, dtype=np.float64) + np.array([0.0, h / 2.0, 0.0])
    alpha = _wrap(ry - math.atan2(loc[0], loc[2]))
    return Object3D(cls=cls, score=score, dims=np.array([h, w, l]), location=loc, rotation_y=ry, alpha=alpha)


def box_corners(obj: Object3D) -> np.ndarray:
    """8 x 3 corners of the object's box in the camera frame (geometry.box3d ordering: bottom 0-3)."""
    return box3d.corners(obj.dims[None], obj.location[None], np.array([obj.rotation_y]))[0]


def _pose(f: MessageFactory, centre: np.ndarray, quat: np.ndarray) -> Any:
    return f.new("geometry_msgs/msg/Pose",
                 position=f.new("geometry_msgs/msg/Point", x=float(centre[0]), y=float(centre[1]),
                                z=float(centre[2])),
                 orientation=f.new("geometry_msgs/msg/Quaternion", x=float(quat[0]), y=float(quat[1]),
                                   z=float(quat[2]), w=float(quat[3])))


def _hypothesis(f: MessageFactory, proto: Any, obj: Object3D, pose: Any | None = None) -> Any:
    """ObjectHypothesisWithPose of ``obj`` derived from the frame's default ``proto``
    (``MessageFactory.derive``: its all-zero covariance is shared); ``pose``: the object's
    Pose, or None to keep the default."""
    fields = {"hypothesis": f.new("vision_msgs/msg/ObjectHypothesis", class_id=obj.cls, score=float(obj.score))}
    if pose is not None:
        fields["pose"] = f.derive(proto.pose, pose=pose)
    return f.derive(proto, **fields)


def to_detection3d_array(objects: list[Object3D], header: Any, factory: MessageFactory | None = None,
                         ids: list[str] | None = None) -> Any:
    """Detection3DArray: one Detection3D per object; hypothesis pose = box centre pose;
    ``Detection3D.id`` = ``ids[i]`` (the track id of a confirmed track, else empty)."""
    f = factory or RclpyFactory()
    dets = []
    # Every detection is derived from one prototype per frame (the header and defaults built once).
    proto = f.new("vision_msgs/msg/Detection3D", header=header)
    proto_hyp = f.new("vision_msgs/msg/ObjectHypothesisWithPose")
    for i, obj in enumerate(objects):
        centre, quat, size = box_pose(obj)
        pose = _pose(f, centre, quat)  # one object in both places: serialised by value
        bbox = f.new("vision_msgs/msg/BoundingBox3D", center=pose,
                     size=f.new("geometry_msgs/msg/Vector3", x=float(size[0]), y=float(size[1]),
                                z=float(size[2])))
        dets.append(f.derive(proto, id=ids[i] if ids else "", results=[_hypothesis(f, proto_hyp, obj, pose)],
                             bbox=bbox))
    return f.new("vision_msgs/msg/Detection3DArray", header=header, detections=dets)


def from_detection3d_array(msg: Any) -> list[Object3D]:
    """list[Object3D] from a Detection3DArray (best hypothesis per detection)."""
    out = []
    for i, det in enumerate(msg.detections):
        if not det.results:
            raise AdapterError(f"detections[{i}].results", "no hypothesis")
        best = max(det.results, key=lambda r: r.hypothesis.score).hypothesis
        p, o, s = det.bbox.center.position, det.bbox.center.orientation, det.bbox.size
        out.append(object_from_box_pose(best.class_id, best.score, np.array([p.x, p.y, p.z]),
                                        np.array([o.x, o.y, o.z, o.w]), np.array([s.x, s.y, s.z])))
    return out


def to_detection2d_array(objects: list[Object3D], header: Any, factory: MessageFactory | None = None) -> Any:
    """Detection2DArray of the left-image boxes (pixels; centre + size, theta 0)."""
    f = factory or RclpyFactory()
    dets = []
    proto_hyp = f.new("vision_msgs/msg/ObjectHypothesisWithPose")
    for obj in objects:
        x1, y1, x2, y2 = obj.box_left
        centre = f.new("vision_msgs/msg/Pose2D",
                       position=f.new("vision_msgs/msg/Point2D", x=float((x1 + x2) / 2), y=float((y1 + y2) / 2)),
                       theta=0.0)
        bbox = f.new("vision_msgs/msg/BoundingBox2D", center=centre, size_x=float(x2 - x1), size_y=float(y2 - y1))
        dets.append(f.new("vision_msgs/msg/Detection2D", header=header, results=[_hypothesis(f, proto_hyp, obj)],
                          bbox=bbox))
    return f.new("vision_msgs/msg/Detection2DArray", header=header, detections=dets)


def label_info(class_names: list[str], threshold: float, header: Any,
               factory: MessageFactory | None = None) -> Any:
    """LabelInfo: class_map id i -> class_names[i]; threshold = the score threshold."""
    f = factory or RclpyFactory()
    cmap = [f.new("vision_msgs/msg/VisionClass", class_id=i, class_name=n) for i, n in enumerate(class_names)]
    return f.new("vision_msgs/msg/LabelInfo", header=header, class_map=cmap, threshold=float(threshold))


def _duration(f: MessageFactory, seconds: float) -> Any:
    sec = int(math.floor(seconds))
    return f.new("builtin_interfaces/msg/Duration", sec=sec, nanosec=int(round((seconds - sec) * 1e9)))


def _arrow(f: MessageFactory, proto: Any, ns: str, mid: int, start: np.ndarray, velocity: np.ndarray,
           colour: Any) -> Any:
    """ARROW from ``start`` to ``start + velocity * 1 s`` (shaft 0.1 m, head 0.25 m wide);
    ``proto``: the frame's marker prototype (header, identity pose, lifetime)."""
    start = np.asarray(start, float)
    pts = f.points(np.stack([start, start + np.asarray(velocity, float)]))
    scale = f.new("geometry_msgs/msg/Vector3", x=0.1, y=0.25, z=0.3)
    return f.derive(proto, ns=ns, id=mid, type=ARROW, points=pts, color=colour, scale=scale)


def _marker_prototype(f: MessageFactory, header: Any, lifetime_s: float) -> Any:
    """ADD marker with the frame's header, identity pose and lifetime: every marker of a frame is
    derived from it (``MessageFactory.derive``), so the ~20 nested defaults are built once."""
    ident = _pose(f, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
    return f.new("visualization_msgs/msg/Marker", header=header, action=ADD, pose=ident,
                 lifetime=_duration(f, lifetime_s))


def to_marker_array(objects: list[Object3D], header: Any, lifetime_s: float = 0.0,
                    factory: MessageFactory | None = None, line_width: float = 0.05,
                    tracks: list[tuple[str, np.ndarray] | None] | None = None) -> Any:
    """MarkerArray: DELETEALL first, then per object a LINE_LIST box with a heading tick (ns ``boxes``)
    and a TEXT label ``"<class> <score>"`` (ns ``labels``); marker id = object index. With
    ``tracks`` (per object ``(track id, velocity (3,) m/s)`` or None) a tracked object's label reads
    ``"<class> #<id> <score>"`` and an ARROW (ns ``velocity``) runs from its box centre along the
    distance it covers in 1 s."""
    f = factory or RclpyFactory()
    proto = _marker_prototype(f, header, lifetime_s)
    markers = [f.derive(proto, action=DELETEALL)]
    if not objects:
        return f.new("visualization_msgs/msg/MarkerArray", markers=markers)
    corners = box3d.corners(np.array([o.dims for o in objects]), np.array([o.location for o in objects]),
                            np.array([o.rotation_y for o in objects]))
    # Heading: from the bottom centre to the middle of the front (+x) bottom edge.
    fronts = (corners[:, 0] + corners[:, 1]) / 2.0
    tops = corners[:, 4:].mean(axis=1) - np.array([0.0, 0.3, 0.0])
    line_scale = f.new("geometry_msgs/msg/Vector3", x=line_width, y=0.0, z=0.0)
    text_scale = f.new("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.5)
    for i, obj in enumerate(objects):
        r, g, b = _COLOURS.get(obj.cls, (0.9, 0.9, 0.2))
        colour = f.new("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=1.0)
        points = f.points(np.concatenate([corners[i][_EDGE_INDEX], [obj.location, fronts[i]]]))
        markers.append(f.derive(proto, ns="boxes", id=i, type=LINE_LIST, points=points, color=colour,
                                scale=line_scale))
        tr = tracks[i] if tracks else None
        text = f"{obj.cls} #{tr[0]} {obj.score:.2f}" if tr else f"{obj.cls} {obj.score:.2f}"
        markers.append(f.derive(proto, ns="labels", id=i, type=TEXT_VIEW_FACING,
                                pose=_pose(f, tops[i], np.array([0, 0, 0, 1.0])), text=text, color=colour,
                                scale=text_scale))
        if tr:
            markers.append(_arrow(f, proto, "velocity", i, box_pose(obj)[0], tr[1], colour))
    return f.new("visualization_msgs/msg/MarkerArray", markers=markers)


def to_track_markers(tracks: list, header: Any, lifetime_s: float = 0.0, factory: MessageFactory | None = None) -> Any:
    """``~/tracks``: the tracker's state as a MarkerArray: DELETEALL first, then per confirmed
    track (``sc_ros.track.Track``, current camera frame) a LINE_LIST box (ns ``tracks``), a TEXT
    ``"<class> #<id> <speed> m/s"`` (ns ``track_ids``) and an ARROW (ns ``velocity``) whose two
    points are the box centre and the centre plus the velocity times 1 s (so ``points[1] -
    points[0]`` is the velocity in m/s); every marker id is the track id."""
    f = factory or RclpyFactory()
    proto = _marker_prototype(f, header, lifetime_s)
    boxes = [Object3D(cls=t.cls, score=t.score, dims=t.dims, location=t.location, rotation_y=t.rotation_y)
             for t in tracks]
    inner = to_marker_array(boxes, header, lifetime_s, f).markers[1:]
    markers = [f.derive(proto, action=DELETEALL)]
    for t, obj, box, label in zip(tracks, boxes, inner[0::2], inner[1::2]):
        tid = int(t.track_id)
        box.ns, box.id = "tracks", tid  # built above for this array alone: set in place
        label.ns, label.id, label.text = "track_ids", tid, f"{t.cls} #{t.track_id} {t.speed:.1f} m/s"
        markers += [box, label, _arrow(f, proto, "velocity", tid, box_pose(obj)[0], t.velocity, label.color)]
    return f.new("visualization_msgs/msg/MarkerArray", markers=markers)
