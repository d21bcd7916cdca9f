"""Time stamps: float seconds ⇄ ``builtin_interfaces/Time`` and ``Duration``.

Float seconds are exact to the nanosecond for simulated clocks (up to about 10^6 s);
for wall-clock stamps (about 1.7e9 s) a double resolves about 0.24 µs, so a
``Time -> float -> Time`` round trip may move a wall-clock stamp by up to that much.
"""

from __future__ import annotations

import math
from typing import Any, Union

from builtin_interfaces.msg import Duration, Time

from msg_adapters.errors import InvalidTime

_NS_PER_S = 1_000_000_000
_INT32_MIN = -(2**31)
_INT32_MAX = 2**31 - 1

#: What a ``stamp=`` argument of the message builders accepts: float seconds, a
#: ``builtin_interfaces/Time``, anything with ``to_msg()`` returning one (``rclpy.time.Time``),
#: or ``None`` for time zero.
StampLike = Union[float, int, Time, Any, None]


def _split_seconds(seconds: float, field: str) -> tuple[int, int]:
    """(sec, nanosec) of float seconds, nanosec in [0, 1e9), sec within int32."""
    s = float(seconds)
    if not math.isfinite(s):
        raise InvalidTime(field, f"time {s!r} s is not finite")
    sec = math.floor(s)
    nanosec = round((s - sec) * 1e9)  # s - floor(s) is exact in binary floating point
    if nanosec >= _NS_PER_S:
        sec += 1
        nanosec -= _NS_PER_S
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise InvalidTime(field, f"time {s!r} s does not fit an int32 'sec'")
    return int(sec), int(nanosec)


def to_time_msg(stamp: StampLike) -> Time:
    """A ``builtin_interfaces/Time`` for a stamp.

    Args:
        stamp: float (or int) seconds, a ``builtin_interfaces/Time`` (validated and
            copied), an object with ``to_msg()`` such as ``rclpy.time.Time``, or ``None``
            (time zero, i.e. "unset").

    Raises:
        InvalidTime: not finite, outside the int32 seconds range, or a ``Time`` whose
            ``nanosec`` is not in [0, 1e9). ``.field`` is ``"stamp"``.

    Example:
        ``to_time_msg(1.25)`` → ``Time(sec=1, nanosec=250000000)``;
        ``to_time_msg(-1.7)`` → ``Time(sec=-2, nanosec=300000000)``.
    """
    if stamp is None:
        return Time()
    if isinstance(stamp, Time):
        _check_sec_nanosec(stamp.sec, stamp.nanosec, "stamp")
        return Time(sec=int(stamp.sec), nanosec=int(stamp.nanosec))
    if isinstance(stamp, (str, bytes)):
        raise InvalidTime("stamp", f"cannot read {stamp!r} as seconds")
    to_msg = getattr(stamp, "to_msg", None)
    if to_msg is not None:
        return to_time_msg(to_msg())
    try:
        sec, nanosec = _split_seconds(stamp, "stamp")
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InvalidTime):
            raise
        raise InvalidTime("stamp", f"cannot read {stamp!r} as seconds") from None
    return Time(sec=sec, nanosec=nanosec)


def _check_sec_nanosec(sec: Any, nanosec: Any, field: str) -> None:
    if not isinstance(sec, int) or not _INT32_MIN <= sec <= _INT32_MAX:
        raise InvalidTime(field, f"sec {sec!r} is not an int32")
    if not isinstance(nanosec, int) or not 0 <= nanosec < _NS_PER_S:
        raise InvalidTime(field, f"nanosec {nanosec!r} is not in [0, 1e9)")


def from_time_msg(msg: Time | Duration) -> float:
    """Seconds of a ``builtin_interfaces/Time`` (or ``Duration``): ``sec + nanosec / 1e9``.

    Raises:
        InvalidTime: ``nanosec`` outside [0, 1e9) or ``sec`` not an int32
            (``.field == "stamp"``). Callers re-raise with their own field path.
    """
    sec = msg.sec
    nanosec = msg.nanosec
    # Fast path for the normal case; the full check only when something looks off.
    if (
        type(sec) is not int
        or type(nanosec) is not int
        or not 0 <= nanosec < _NS_PER_S
        or not _INT32_MIN <= sec <= _INT32_MAX
    ):
        _check_sec_nanosec(sec, nanosec, "stamp")
    return sec + nanosec / 1e9


def to_duration_msg(seconds: float) -> Duration:
    """A ``builtin_interfaces/Duration`` of float seconds (same rounding as ``to_time_msg``).

    Raises:
        InvalidTime: not finite or outside the int32 seconds range (``.field == "duration"``).
    """
    sec, nanosec = _split_seconds(seconds, "duration")
    return Duration(sec=sec, nanosec=nanosec)


def from_duration_msg(msg: Duration) -> float:
    """Seconds of a ``builtin_interfaces/Duration``; see ``from_time_msg``."""
    return from_time_msg(msg)
