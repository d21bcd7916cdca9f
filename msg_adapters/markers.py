"""Markers: shapes -> ``visualization_msgs/MarkerArray``; an object pose -> ``geometry_msgs/TransformStamped``.

A shape is anything with the attributes of ``coop_dynamics.control.markers.Shape`` (``ns``, ``id``,
``kind`` ``cube``|``sphere``|``arrow``|``line_list``, ``position``, ``quaternion`` (x, y, z, w), ``scale``,
``color`` (r, g, b, a), ``points``): no physics here. Every marker is ADD with a zero lifetime (it stays
until replaced: the same ``ns``/``id`` every frame), ``frame_locked`` false.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from geometry_msgs.msg import Point, TransformStamped
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from msg_adapters.time import StampLike, to_time_msg

KINDS = {"cube": Marker.CUBE, "sphere": Marker.SPHERE, "arrow": Marker.ARROW, "line_list": Marker.LINE_LIST}


def _point(v: Any) -> Point:
    x, y, z = (float(c) for c in v)
    return Point(x=x, y=y, z=z)


def marker_msg(shape: Any, frame_id: str = "world", stamp: StampLike = None) -> Marker:
    """One ``Marker`` of ``shape`` (module docstring)."""
    m = Marker()
    m.header.frame_id = str(frame_id)
    m.header.stamp = to_time_msg(stamp)
    m.ns, m.id = str(shape.ns), int(shape.id)
    try:
        m.type = KINDS[shape.kind]
    except KeyError:
        raise ValueError(f"marker kind {shape.kind!r}: use one of {', '.join(KINDS)}") from None
    m.action = Marker.ADD
    p, q = m.pose.position, m.pose.orientation
    p.x, p.y, p.z = (float(c) for c in shape.position)
    q.x, q.y, q.z, q.w = (float(c) for c in shape.quaternion)
    m.scale.x, m.scale.y, m.scale.z = (float(c) for c in shape.scale)
    r, g, b, a = (float(c) for c in shape.color)
    m.color = ColorRGBA(r=r, g=g, b=b, a=a)
    m.points = [_point(v) for v in shape.points]
    return m


def marker_array(shapes: Iterable[Any], frame_id: str = "world", stamp: StampLike = None) -> MarkerArray:
    """A ``MarkerArray`` of ``shapes``, every marker in ``frame_id`` at ``stamp`` (float s, Time, None -> 0)."""
    out = MarkerArray()
    out.markers = [marker_msg(s, frame_id, stamp) for s in shapes]
    return out


def transform_msg(
    position: Any, quaternion: Any, frame_id: str, child_frame_id: str, stamp: StampLike = None
) -> TransformStamped:
    """The pose of ``child_frame_id`` in ``frame_id`` (a ``/tf`` entry): ``position`` (3,), ``quaternion`` x, y, z, w."""
    t = TransformStamped()
    t.header.frame_id, t.child_frame_id = str(frame_id), str(child_frame_id)
    t.header.stamp = to_time_msg(stamp)
    tr, rot = t.transform.translation, t.transform.rotation
    tr.x, tr.y, tr.z = (float(c) for c in position)
    rot.x, rot.y, rot.z, rot.w = (float(c) for c in quaternion)
    return t
