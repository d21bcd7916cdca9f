"""Object state: numpy ⇄ ``nav_msgs/Odometry`` (``/object/state``, published by plant_node).

``nav_msgs/Odometry`` puts the pose in ``header.frame_id`` but the **twist in
``child_frame_id``** (the object's own frame). Both functions here speak world-frame
velocities, like the object reference, and rotate the twist in and out of the object frame:
``v_body = Rᵀ v_world``, ``ω_body = Rᵀ ω_world`` with R the rotation of ``quaternion``.
Anyone reading the raw message (a bag, ``ros2 topic echo``) sees body-frame twists.
The linear twist is the velocity of the ``child_frame_id`` origin (the object's centre of
mass). Covariances are left zero (a simulated, exact state).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry

from msg_adapters._arrays import first_nonfinite
from msg_adapters.errors import InvalidOdometry, InvalidTime
from msg_adapters.time import StampLike, from_time_msg, to_time_msg

QUATERNION_NORM_TOLERANCE = 1e-3


@dataclass(frozen=True, slots=True)
class ObjectState:
    """An object state read from ``nav_msgs/Odometry``; all vectors in the world frame ``frame_id``.

    ``position`` (3,) m, ``quaternion`` (4,) x, y, z, w (unit), ``linear_velocity`` (3,) m/s,
    ``angular_velocity`` (3,) rad/s; ``stamp`` s.
    """

    position: np.ndarray
    quaternion: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    frame_id: str
    child_frame_id: str
    stamp: float


def _rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _unit_quaternion(q: np.ndarray, field: str) -> np.ndarray:
    norm = float(np.sqrt(q @ q))
    if not abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:
        raise InvalidOdometry(
            field, f"quaternion {q.tolist()} has norm {norm:.6g}, off 1 by more than {QUATERNION_NORM_TOLERANCE:g}"
        )
    return q if abs(norm - 1.0) <= 1e-12 else q / norm


def _vector(value: Any, width: int, field: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (width,):
        raise InvalidOdometry(field, f"expected shape ({width},), got {a.shape}")
    k = first_nonfinite(a)
    if k is not None:
        raise InvalidOdometry(field, f"component {a[k]!r} is not finite", index=k)
    return a


def odometry_msg(
    position: Any,
    quaternion: Any,
    linear_velocity: Any,
    angular_velocity: Any,
    frame_id: str = "world",
    child_frame_id: str = "object",
    stamp: StampLike = None,
) -> Odometry:
    """A ``nav_msgs/Odometry`` of the object's state; velocities given in the world frame.

    Args:
        position: (3,) m, object frame origin in ``frame_id``.
        quaternion: (4,) x, y, z, w, object orientation in ``frame_id`` (normalised if within 1e-3).
        linear_velocity: (3,) m/s, world frame (written rotated into ``child_frame_id``).
        angular_velocity: (3,) rad/s, world frame (written rotated into ``child_frame_id``).
        frame_id, child_frame_id, stamp: header fields.

    Raises:
        InvalidOdometry: a wrong shape, NaN/Inf, or non-unit quaternion; ``.field`` is the
            argument name.
    """
    p = _vector(position, 3, "position")
    q = _unit_quaternion(_vector(quaternion, 4, "quaternion"), "quaternion")
    v = _vector(linear_velocity, 3, "linear_velocity")
    w = _vector(angular_velocity, 3, "angular_velocity")
    rot_t = _rotation(q).T
    v_body = (rot_t @ v).tolist()
    w_body = (rot_t @ w).tolist()
    msg = Odometry()
    msg.header.frame_id = frame_id
    msg.header.stamp = to_time_msg(stamp)
    msg.child_frame_id = child_frame_id
    pose = msg.pose.pose
    pose.position.x, pose.position.y, pose.position.z = p.tolist()
    o = pose.orientation
    o.x, o.y, o.z, o.w = q.tolist()
    tw = msg.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = v_body
    tw.angular.x, tw.angular.y, tw.angular.z = w_body
    return msg


def odometry_from_msg(msg: Odometry) -> ObjectState:
    """The object state of a ``nav_msgs/Odometry``, velocities rotated into the world frame.

    Raises:
        InvalidOdometry: NaN/Inf (``.field`` ``"pose.pose.position"``,
            ``"pose.pose.orientation"``, ``"twist.twist.linear"``, ``"twist.twist.angular"``),
            a quaternion norm off 1 by more than 1e-3 (``"pose.pose.orientation"``), or a
            bad ``header.stamp``.
    """
    pose = msg.pose.pose
    tw = msg.twist.twist
    pp, o = pose.position, pose.orientation
    parts = {
        "pose.pose.position": np.array((pp.x, pp.y, pp.z)),
        "pose.pose.orientation": np.array((o.x, o.y, o.z, o.w)),
        "twist.twist.linear": np.array((tw.linear.x, tw.linear.y, tw.linear.z)),
        "twist.twist.angular": np.array((tw.angular.x, tw.angular.y, tw.angular.z)),
    }
    for field, a in parts.items():
        k = first_nonfinite(a)
        if k is not None:
            raise InvalidOdometry(field, f"component {a[k]!r} is not finite", index=k)
    q = _unit_quaternion(parts["pose.pose.orientation"], "pose.pose.orientation")
    try:
        stamp = from_time_msg(msg.header.stamp)
    except InvalidTime as exc:
        raise InvalidOdometry("header.stamp", exc.reason) from None
    rot = _rotation(q)
    return ObjectState(
        position=parts["pose.pose.position"],
        quaternion=q,
        linear_velocity=rot @ parts["twist.twist.linear"],
        angular_velocity=rot @ parts["twist.twist.angular"],
        frame_id=msg.header.frame_id,
        child_frame_id=msg.child_frame_id,
        stamp=stamp,
    )
