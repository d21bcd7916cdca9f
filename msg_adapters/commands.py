"""Effort commands: numpy ⇄ ``std_msgs/Float64MultiArray`` (``/<arm>/effort_commands``).

Convention of ros2_control's ``forward_command_controller``: ``data`` holds one effort per
joint (N·m, or N for prismatic joints) in the configured joint order. The builder fills the
layout with one dimension labelled ``"joints"`` (size = stride = n, ``data_offset`` 0); the
reader ignores the layout, as ``forward_command_controller`` does, and checks only ``data``.
"""

from __future__ import annotations

import sys
from math import hypot
from typing import Any

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from msg_adapters._arrays import as_f64, first_nonfinite, to_f64_array
from msg_adapters.errors import InvalidCommand


def effort_command_msg(values: Any) -> Float64MultiArray:
    """A ``Float64MultiArray`` carrying one effort per joint.

    Args:
        values: efforts (n,), N·m, in configured joint order.

    Raises:
        InvalidCommand: not a non-empty 1-D array (``.field == "data"``), or a NaN/Inf
            (``.field == "data"``, ``.index`` = element).
    """
    a = np.asarray(values, dtype=np.float64)
    if a.ndim != 1 or a.size == 0:
        raise InvalidCommand("data", f"expected a non-empty 1-D array of efforts, got shape {a.shape}")
    if not hypot(*a.tolist()) <= sys.float_info.max:
        k = first_nonfinite(a)
        if k is not None:
            raise InvalidCommand("data", f"effort {a[k]!r} is not finite", index=k)
    n = int(a.size)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="joints", size=n, stride=n)]
    msg.layout.data_offset = 0
    msg.data = to_f64_array(a)
    return msg


def effort_from_msg(msg: Float64MultiArray, expected_len: int, out: np.ndarray | None = None) -> np.ndarray:
    """The efforts (n,) of an effort command, N·m, in configured joint order.

    Args:
        msg: the command.
        expected_len: number of joints n the receiver drives.
        out: optional preallocated (n,) float64 array to write into (returned).

    Returns:
        A new array (or ``out``), never a view of the message.

    Raises:
        InvalidCommand: ``len(data) != expected_len`` or a NaN/Inf in ``data``
            (``.field == "data"``; ``.index`` = element for non-finite values).
    """
    data = msg.data
    if len(data) != expected_len:
        raise InvalidCommand("data", f"{len(data)} efforts, expected {expected_len}")
    # hypot is finite exactly when every element is (it neither overflows nor warns).
    if not hypot(*data) <= sys.float_info.max:
        values = as_f64(data)
        k = first_nonfinite(values)
        if k is not None:
            raise InvalidCommand("data", f"effort {values[k]!r} is not finite", index=k)
    if out is None:
        return np.array(data, dtype=np.float64)
    out[:] = data
    return out
