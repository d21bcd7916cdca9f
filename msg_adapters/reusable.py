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


class PlanarOdometryBuffer:
    """One ``nav_msgs/Odometry`` of a body moving in the world x-y plane, refilled by :meth:`fill`.

    Same convention as :func:`msg_adapters.odometry_msg`: pose in ``frame_id``, twist rotated into
    ``child_frame_id`` (the body frame), orientation a yaw quaternion with ``w >= 0``.
    """

    __slots__ = ("msg", "_pose", "_orientation", "_linear", "_angular")

    def __init__(self, height: float, frame_id: str = "world", child_frame_id: str = "object") -> None:
        msg = Odometry()
        msg.header.frame_id = frame_id
        msg.child_frame_id = child_frame_id
        msg.pose.pose.position.z = float(height)
        self.msg = msg
        self._pose = msg.pose.pose.position
        self._orientation = msg.pose.pose.orientation
        self._linear = msg.twist.twist.linear
        self._angular = msg.twist.twist.angular

    def fill(self, t_ns: int, x: float, y: float, yaw: float, vx: float, vy: float, wz: float) -> Odometry:
        """Stamp, planar pose (m, rad) and world-frame planar twist (m/s, rad/s); returns the message."""
        set_time(self.msg.header.stamp, t_ns)
        p = self._pose
        p.x = x
        p.y = y
        half = 0.5 * math.remainder(yaw, 2.0 * math.pi)  # in [-pi/2, pi/2]: w = cos(half) >= 0
        o = self._orientation
        o.z = math.sin(half)
        o.w = math.cos(half)
        c, s = math.cos(yaw), math.sin(yaw)
        lin = self._linear
        lin.x = c * vx + s * vy
        lin.y = -s * vx + c * vy
        self._angular.z = wz
        return self.msg


class ClockBuffer:
    """One ``rosgraph_msgs/Clock``, refilled by :meth:`fill`."""

    __slots__ = ("msg",)

    def __init__(self) -> None:
        self.msg = Clock()

    def fill(self, t_ns: int) -> Clock:
        set_time(self.msg.clock, t_ns)
        return self.msg
