"""Message helpers of the msg_adapters tests (test_msg_adapters.py, test_msg_adapters_reference.py)."""

from __future__ import annotations

import math

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState


def rot_z(angle: float) -> list[float]:
    """Quaternion (x, y, z, w) of a rotation by ``angle`` rad about z."""
    return [0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)]


def yaw_of(q: np.ndarray) -> float:
    """Rotation angle about z of a quaternion that is a pure z rotation."""
    return 2.0 * math.atan2(q[2], q[3])


def make_js(names, position, velocity=(), effort=(), sec=0, nanosec=0) -> JointState:
    msg = JointState()
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    msg.header.stamp.sec = sec
    msg.header.stamp.nanosec = nanosec
    return msg


def roundtrip_cdr(msg):
    """The message after CDR serialisation, as a subscriber would receive it."""
    return deserialize_message(serialize_message(msg), type(msg))
