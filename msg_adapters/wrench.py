"""Wrenches: numpy (f; n) ⇄ ``geometry_msgs/WrenchStamped`` (e.g. ``/object/internal_wrench``).

A wrench is a 6-vector ``(fx, fy, fz, nx, ny, nz)``: force (N) then moment (N·m), expressed
in ``header.frame_id``; the frame and the reference point of the moment are the
publisher's documented choice (for ``/object/internal_wrench``: see the id_node docs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped

from msg_adapters._arrays import first_nonfinite
from msg_adapters.errors import InvalidTime, InvalidWrench
from msg_adapters.time import StampLike, from_time_msg, to_time_msg


@dataclass(frozen=True, slots=True)
class StampedWrench:
    """A wrench read from a message: ``wrench`` (6,) = (force N; moment N·m)."""

    wrench: np.ndarray
    frame_id: str
    stamp: float


def wrench_stamped_msg(wrench6: Any, frame_id: str = "world", stamp: StampLike = None) -> WrenchStamped:
    """A ``WrenchStamped`` of a 6-vector (f; n).

    Raises:
        InvalidWrench: not shape (6,) or a NaN/Inf (``.field == "wrench"``, ``.index`` = element).
    """
    w = np.asarray(wrench6, dtype=np.float64)
    if w.shape != (6,):
        raise InvalidWrench("wrench", f"expected shape (6,) = (force; moment), got {w.shape}")
    k = first_nonfinite(w)
    if k is not None:
        raise InvalidWrench("wrench", f"component {w[k]!r} is not finite", index=k)
    msg = WrenchStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = to_time_msg(stamp)
    f = msg.wrench.force
    n = msg.wrench.torque
    f.x, f.y, f.z, n.x, n.y, n.z = w.tolist()
    return msg


def wrench_from_msg(msg: WrenchStamped) -> StampedWrench:
    """The (6,) wrench (f; n), frame and stamp (float s) of a ``WrenchStamped``.

    Raises:
        InvalidWrench: a NaN/Inf (``.field`` ``"wrench.force"`` or ``"wrench.torque"``) or a
            bad ``header.stamp``.
    """
    f = msg.wrench.force
    n = msg.wrench.torque
    values = (f.x, f.y, f.z, n.x, n.y, n.z)
    if not all(map(math.isfinite, values)):
        w = np.array(values)
        k = first_nonfinite(w)
        assert k is not None
        raise InvalidWrench("wrench.force" if k < 3 else "wrench.torque", f"{w[k]!r} is not finite", index=k % 3)
    try:
        stamp = from_time_msg(msg.header.stamp)
    except InvalidTime as exc:
        raise InvalidWrench("header.stamp", exc.reason) from None
    return StampedWrench(np.array(values), msg.header.frame_id, stamp)
