"""Outgoing messages built once and refilled: the per-step publishing path of plant_node.

Building a ``sensor_msgs/JointState`` or ``nav_msgs/Odometry`` from scratch costs 100-250 µs in
rclpy (field setters, nested defaults, the 36-element covariances); refilling the numbers of
one message kept per topic costs a few µs. rclpy converts a message to its C form inside
``publish()``, so a refilled message can be changed again as soon as ``publish()`` returns.

The values are not validated here (the caller publishes states it has checked: the plant stops
on non-finite values before it publishes); the one-shot builders
:func:`msg_adapters.joint_state_msg` and :func:`msg_adapters.odometry_msg` validate, and the
tests hold both paths to the same messages.
"""

from __future__ import annotations

import math
from array import array
from typing import Sequence

from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

_NS = 1_000_000_000


def set_time(stamp: Time, t_ns: int) -> None:
    """Write integer nanoseconds ``t_ns`` (>= 0) into a ``builtin_interfaces/Time`` in place."""
    stamp.sec = t_ns // _NS
    stamp.nanosec = t_ns % _NS


class JointStateBuffer:
    """One ``sensor_msgs/JointState`` with fixed joint names, refilled by :meth:`fill`."""

    __slots__ = ("msg",)

    def __init__(self, names: Sequence[str], frame_id: str = "") -> None:
        self.msg = JointState()
        self.msg.name = list(names)
        self.msg.header.frame_id = frame_id

    def fill(self, t_ns: int, q: Sequence[float], dq: Sequence[float], effort: Sequence[float]) -> JointState:
        """Stamp ``t_ns`` (integer ns), positions, velocities and efforts; returns the message."""
        msg = self.msg
        set_time(msg.header.stamp, t_ns)
        msg.position = array("d", q)
        msg.velocity = array("d", dq)
        msg.effort = array("d", effort)
        return msg


class OdometryBuffer:
    """One ``nav_msgs/Odometry`` of a rigid body, refilled by :meth:`fill`.

    Same convention as :func:`msg_adapters.odometry_msg`: pose in ``frame_id``, twist rotated into
    ``child_frame_id`` (the body frame), orientation a unit quaternion with ``w >= 0`` (the
    branches of :func:`coop_dynamics.model.rotations.matrix_to_quaternion`, on Python floats).
    """

    __slots__ = ("msg", "_pose", "_orientation", "_linear", "_angular")

    def __init__(self, frame_id: str = "world", child_frame_id: str = "object") -> None:
        msg = Odometry()
        msg.header.frame_id = frame_id
        msg.child_frame_id = child_frame_id
        self.msg = msg
        self._pose = msg.pose.pose.position
        self._orientation = msg.pose.pose.orientation
        self._linear = msg.twist.twist.linear
        self._angular = msg.twist.twist.angular

    def fill(self, t_ns: int, position: Sequence[float], rotation: Sequence[float], twist: Sequence[float]) -> Odometry:
        """Stamp, position (m), rotation matrix (9 values, row-major) and world twist ``[v; w]``; returns the message."""
        set_time(self.msg.header.stamp, t_ns)
        p = self._pose
        p.x, p.y, p.z = position
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
        tr = r00 + r11 + r22
        if tr > 0.0:
            s = 2.0 * math.sqrt(tr + 1.0)
            x, y, z, w = (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s
        elif r00 > r11 and r00 > r22:
            s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
            x, y, z, w = 0.25 * s, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s
        elif r11 > r22:
            s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
            x, y, z, w = (r01 + r10) / s, 0.25 * s, (r12 + r21) / s, (r02 - r20) / s
        else:
            s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
            x, y, z, w = (r02 + r20) / s, (r12 + r21) / s, 0.25 * s, (r10 - r01) / s
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if w < 0.0:
            norm = -norm
        o = self._orientation
        o.x, o.y, o.z, o.w = x / norm, y / norm, z / norm, w / norm
        vx, vy, vz, wx, wy, wz = twist
        lin, ang = self._linear, self._angular  # R^T v, R^T w
        lin.x = r00 * vx + r10 * vy + r20 * vz
        lin.y = r01 * vx + r11 * vy + r21 * vz
        lin.z = r02 * vx + r12 * vy + r22 * vz
        ang.x = r00 * wx + r10 * wy + r20 * wz
        ang.y = r01 * wx + r11 * wy + r21 * wz
        ang.z = r02 * wx + r12 * wy + r22 * wz
        return self.msg


class ClockBuffer:
    """One ``rosgraph_msgs/Clock``, refilled by :meth:`fill`."""

    __slots__ = ("msg",)

    def __init__(self) -> None:
        self.msg = Clock()

    def fill(self, t_ns: int) -> Clock:
        set_time(self.msg.clock, t_ns)
        return self.msg
