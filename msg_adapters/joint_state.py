"""``sensor_msgs/JointState`` ⇄ numpy, matched by joint name.

The id_node converts every joint state of every arm at up to 1 kHz, so the per-message
path is a cached name → slot look-up, one gather of all fields, one ``math.hypot`` range
check per field and one write into preallocated arrays; nothing is rebuilt while the
publisher keeps its name list.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from math import hypot
from operator import itemgetter
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from msg_adapters._arrays import to_f64_array
from msg_adapters.errors import InvalidJointState, InvalidTime
from msg_adapters.time import StampLike, from_time_msg, to_time_msg

#: Default plausibility bounds; a value beyond them is a corrupt message, not a robot state.
MAX_ABS_POSITION = 1e3  # rad (or m for prismatic joints)
MAX_ABS_VELOCITY = 1e4  # rad/s (or m/s)

_NAME_PREVIEW = 8  # how many message names an error message lists


def _preview(names: Sequence[Any]) -> str:
    shown = ", ".join(repr(n) for n in list(names)[:_NAME_PREVIEW])
    return f"[{shown}{', ...' if len(names) > _NAME_PREVIEW else ''}]"


#: bytes of the largest serialized joint state :func:`joint_state_from_cdr` converts: 64 KiB holds
#: well over a thousand joints with their names (a 10**6-name message took 1-1.4 s of the id_node's
#: control path to convert, and 400 MB; refused by its size it costs the copy of its bytes only)
MAX_JOINT_STATE_BYTES = 64 * 1024


class JointStateMapper:
    """Converts ``sensor_msgs/JointState`` messages into arrays over a fixed joint list.

    Build one per subscription (per arm) with the joint names in configured order; then
    ``convert(msg)`` per message. The message may list the joints in any order and may
    carry extra joints (ignored, and not validated). The name → index map is cached per
    distinct name tuple (the last one is compared first, then a small dictionary), so a
    publisher that keeps its name list pays no look-up cost.

    Arrays returned by ``convert`` are, by default, this mapper's own buffers (``q``,
    ``dq``, ``effort`` attributes): they are updated in place by the next *successful*
    ``convert`` and left untouched by a failing one, so they always hold the last valid
    state. Pass ``copy=True`` (or copy them) to keep a snapshot.

    With ``monotonic=True`` a message stamped earlier than the last accepted one is rejected
    (``.field == "header.stamp"``; an equal stamp is accepted, e.g. a lockstep plant
    republishing its state); :meth:`reset_stamp` forgets the last stamp (a stream that
    restarts its clock, e.g. a restarted simulator). ``last_stamp`` is the stamp of the
    last successful ``convert`` (``None`` before the first), tracked in either mode.

    A stamp that jumps ahead of the last accepted one by more than ``max_jump`` seconds, or lies
    beyond ``convert``'s ``not_after``, is refused by itself (``header.stamp``) and never becomes
    the floor: one message stamped far in the future cannot make the valid ones that follow "go
    backwards". It is never followed, however many agree (5-50 such messages used to capture a
    stream: issue 25); a stream that restarts its clock calls :meth:`reset_stamp`. (The id_node
    uses :class:`coop_dynamics.control.clock_policy.StampPolicy` instead, against its clock.)

    Args:
        joint_names: the joints to extract, in the order of the output arrays.
        max_abs_position: |position| above this (rad) is rejected as corrupt.
        max_abs_velocity: |velocity| above this (rad/s) is rejected as corrupt.
        cache_size: how many distinct message name lists to remember.
        monotonic: reject stamps that go backwards (see above).
        max_jump: refuse a stamp more than this ahead of the last accepted one, s (None: no limit).

    Raises:
        ValueError: empty or duplicate ``joint_names``; TypeError: a name is not a str.
    """

    __slots__ = (
        "joint_names",
        "max_abs_position",
        "max_abs_velocity",
        "monotonic",
        "max_jump",
        "last_stamp",
        "q",
        "dq",
        "effort",
        "_n",
        "_state2",
        "_state3",
        "_pos_fast_bound",
        "_vel_fast_bound",
        "_last_key",
        "_last_entry",
        "_cache",
        "_cache_size",
    )

    def __init__(
        self,
        joint_names: Sequence[str],
        *,
        max_abs_position: float = MAX_ABS_POSITION,
        max_abs_velocity: float = MAX_ABS_VELOCITY,
        cache_size: int = 8,
        monotonic: bool = False,
        max_jump: float | None = None,
    ) -> None:
        names = tuple(joint_names)
        if not names:
            raise ValueError("JointStateMapper needs at least one joint name")
        for name in names:
            if not isinstance(name, str):
                raise TypeError(f"joint name {name!r} is not a str")
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise ValueError(f"joint name {dup!r} is listed more than once")
        if not (max_abs_position > 0 and max_abs_velocity > 0):
            raise ValueError("max_abs_position and max_abs_velocity must be positive")
        n = len(names)
        self.joint_names: tuple[str, ...] = names
        self.max_abs_position = float(max_abs_position)
        self.max_abs_velocity = float(max_abs_velocity)
        self.monotonic = bool(monotonic)
        if max_jump is not None and not max_jump > 0:
            raise ValueError("max_jump must be > 0 (or None)")
        self.max_jump = None if max_jump is None else float(max_jump)
        #: header stamp (s) of the last successful convert, None before the first.
        self.last_stamp: float | None = None
        self._n = n
        # Output buffers: rows q, dq, effort of one (3, n) array, filled in one assignment.
        state = np.zeros((3, n))
        #: Last valid joint positions (rad), velocities (rad/s), efforts (N·m), config order.
        self.q: np.ndarray = state[0]
        self.dq: np.ndarray = state[1]
        self.effort: np.ndarray = state[2]
        self._state3 = state.reshape(-1)
        self._state2 = self._state3[: 2 * n]
        # Fast accept: hypot(x) <= b implies every |x| <= b and all finite (hypot is NaN
        # for NaN, inf for Inf, and never overflows or warns). Kept finite so that an
        # infinite bound still sends Inf to the exact check.
        self._pos_fast_bound = min(self.max_abs_position, sys.float_info.max)
        self._vel_fast_bound = min(self.max_abs_velocity, sys.float_info.max)
        self._last_key: tuple[Any, ...] | None = None
        self._last_entry: tuple[Callable[[Any], tuple[float, ...]], ...] | None = None
        self._cache: dict[tuple[str, ...], tuple[Callable[[Any], tuple[float, ...]], ...]] = {}
        self._cache_size = max(1, int(cache_size))

    def __repr__(self) -> str:
        return f"JointStateMapper({list(self.joint_names)!r})"

    def reset_stamp(self) -> None:
        """Forget the last accepted stamp: the next message may start a new time base."""
        self.last_stamp = None

    # ------------------------------------------------------------------ per message
    def convert(
        self, msg: JointState, copy: bool = False, not_after: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, float]:
        """Joint positions, velocities, efforts and stamp of a message, in configured order.

        Args:
            msg: the ``sensor_msgs/JointState``.
            copy: return fresh arrays instead of this mapper's buffers.
            not_after: refuse a stamp later than this (s; e.g. now + a tolerance), None: no limit.

        Returns:
            ``(q, dq, effort, stamp)``: ``q`` (n,) rad, ``dq`` (n,) rad/s, ``effort`` (n,)
            N·m or ``None`` when the message carries no efforts, ``stamp`` =
            ``header.stamp`` in float seconds (0.0 if unset).

        Raises:
            InvalidJointState: with ``.field`` one of
              ``"name"`` — empty message, non-string or duplicate names, or a configured
              joint missing (``.joint`` says which);
              ``"position"`` / ``"velocity"`` / ``"effort"`` — length differs from
              ``name`` (``velocity`` empty is an error too: this mapper needs velocities;
              ``effort`` may be empty), or a used value is NaN/Inf or beyond the bound
              (``.joint`` says which);
              ``"header.stamp"`` — nanosec outside [0, 1e9), later than ``not_after``,
              more than ``max_jump`` ahead of the last accepted stamp, or (``monotonic``)
              earlier than it; checked after the fields above.
        """
        names = msg.name
        if type(names) is not list and not isinstance(names, (list, tuple)):
            raise InvalidJointState("name", f"expected a list of joint names, got {type(names).__name__}")
        m = len(names)
        if m == 0:
            raise InvalidJointState("name", "empty message: no joint names")
        key = tuple(names)
        entry = self._last_entry if key == self._last_key else self._lookup(key)

        pos = msg.position
        vel = msg.velocity
        eff = msg.effort
        if len(pos) != m:
            raise InvalidJointState("position", f"{len(pos)} positions for {m} names")
        lv = len(vel)
        if lv != m:
            if lv == 0:
                raise InvalidJointState("velocity", "no velocities in the message; this mapper needs joint velocities")
            raise InvalidJointState("velocity", f"{lv} velocities for {m} names")
        le = len(eff)
        have_effort = le != 0
        if have_effort and le != m:
            raise InvalidJointState("effort", f"{le} efforts for {m} names (0 or {m} expected)")

        stamp_msg = msg.header.stamp
        sec = stamp_msg.sec
        nanosec = stamp_msg.nanosec
        if (
            type(sec) is not int
            or type(nanosec) is not int
            or not 0 <= nanosec < 1_000_000_000
            or not -2147483648 <= sec <= 2147483647
        ):
            try:
                from_time_msg(stamp_msg)
            except InvalidTime as exc:
                raise InvalidJointState("header.stamp", exc.reason) from None
        stamp = sec + nanosec / 1e9

        # One gather for all fields: the message's arrays laid end to end, picked by the
        # cached itemgetter (configured joint -> message slot, per field). For a handful
        # of joints this beats numpy's frombuffer + take by its per-call overhead.
        try:
            flat = pos + vel + eff if have_effort else pos + vel  # array.array concatenation
        except TypeError:  # mixed sequence types (only possible with field checks off)
            flat = list(pos) + list(vel) + (list(eff) if have_effort else [])
        values = entry[1](flat) if have_effort else entry[0](flat)

        # One hypot per field accepts every sane state; NaN, Inf and anything that might
        # exceed the bound fall through to the exact per-joint check. Outputs are written
        # only after every check passed.
        n = self._n
        if not hypot(*values[:n]) <= self._pos_fast_bound:
            self._check_values("position", values[:n], self.max_abs_position)
        if not hypot(*values[n : 2 * n]) <= self._vel_fast_bound:
            self._check_values("velocity", values[n : 2 * n], self.max_abs_velocity)
        if have_effort and not hypot(*values[2 * n :]) <= sys.float_info.max:
            self._check_values("effort", values[2 * n :], math.inf)
        if not_after is not None and stamp > not_after:
            raise InvalidJointState("header.stamp", f"in the future: {stamp:.9f} s, later than {not_after:.9f} s")
        last = self.last_stamp
        if last is not None:
            if self.monotonic and stamp < last:
                raise InvalidJointState(
                    "header.stamp", f"went backwards: {stamp:.9f} s, after a message stamped {last:.9f} s"
                )
            if self.max_jump is not None and stamp - last > self.max_jump:
                raise InvalidJointState(
                    "header.stamp",
                    f"jumped ahead: {stamp:.9f} s, {stamp - last:.6g} s after the last accepted "
                    f"stamp {last:.9f} s (more than {self.max_jump:g} s); refused, the last stamp stays",
                )
        self.last_stamp = stamp

        if copy:
            out = np.array(values)
            return out[:n], out[n : 2 * n], (out[2 * n :] if have_effort else None), stamp
        if have_effort:
            self._state3[:] = values
            return self.q, self.dq, self.effort, stamp
        self._state2[:] = values
        return self.q, self.dq, None, stamp

    # ------------------------------------------------------------------ slow paths
    def _lookup(self, key: tuple[Any, ...]) -> tuple[Callable[[Any], tuple[float, ...]], ...]:
        try:
            idx = self._cache.get(key)
        except TypeError:  # unhashable entries: not a list of strings
            raise InvalidJointState("name", "joint names must be strings") from None
        if idx is None:
            base = self._build_index(key)
            m = len(key)
            # Getters of [position | velocity (| effort)] laid end to end (>= 2 indices, so
            # itemgetter always returns a tuple).
            slots = base + [i + m for i in base]
            idx = (itemgetter(*slots), itemgetter(*(slots + [i + 2 * m for i in base])))
            if len(self._cache) >= self._cache_size:
                del self._cache[next(iter(self._cache))]  # drop the oldest
            self._cache[key] = idx
        self._last_key = key
        self._last_entry = idx
        return idx

    def _build_index(self, key: tuple[Any, ...]) -> list[int]:
        position_of: dict[str, int] = {}
        for i, name in enumerate(key):
            if not isinstance(name, str):
                raise InvalidJointState("name", f"joint name {name!r} at index {i} is not a string", index=i)
            if name in position_of:
                raise InvalidJointState("name", "joint listed more than once in the message", joint=name, index=i)
            position_of[name] = i
        idx: list[int] = []
        for joint in self.joint_names:
            i = position_of.get(joint)
            if i is None:
                raise InvalidJointState(
                    "name",
                    f"configured joint missing from the message, which names {_preview(key)}",
                    joint=joint,
                )
            idx.append(i)
        return idx

    def _check_values(self, field: str, values: Sequence[float], bound: float) -> None:
        for k, v in enumerate(values):
            if not math.isfinite(v):
                raise InvalidJointState(field, f"value {v!r} is not finite", joint=self.joint_names[k])
            if abs(v) > bound:
                unit = "rad" if field == "position" else "rad/s"
                raise InvalidJointState(
                    field,
                    f"|{v:g}| {unit} exceeds the plausibility bound {bound:g}",
                    joint=self.joint_names[k],
                )


def joint_state_from_cdr(raw: bytes) -> JointState:
    """A ``sensor_msgs/JointState`` from its serialized (CDR) bytes, e.g. a ``raw=True`` subscription's.

    Raises:
        InvalidJointState: ``.field == "size"``: more than :data:`MAX_JOINT_STATE_BYTES` bytes (checked
            before anything is converted), or bytes that do not decode as a JointState.
    """
    if len(raw) > MAX_JOINT_STATE_BYTES:
        raise InvalidJointState("size", f"{len(raw)} bytes, more than {MAX_JOINT_STATE_BYTES}: refused unread")
    try:
        return deserialize_message(raw, JointState)
    except Exception as exc:  # noqa: BLE001 - rclpy's deserialization errors have no common type
        raise InvalidJointState(
            "size", f"{len(raw)} bytes that do not decode as a JointState ({type(exc).__name__})"
        ) from None


def joint_state_msg(
    names: Sequence[str],
    q: Any,
    dq: Any = None,
    effort: Any = None,
    stamp: StampLike = None,
    frame_id: str = "",
) -> JointState:
    """A ``sensor_msgs/JointState`` (e.g. for plant_node).

    Args:
        names: joint names, in the order of the arrays.
        q: positions (n,) rad.
        dq: velocities (n,) rad/s, or ``None`` for none.
        effort: efforts (n,) N·m, or ``None`` for none.
        stamp: float seconds, ``builtin_interfaces/Time``, ``rclpy.time.Time``, or ``None`` (0).
        frame_id: ``header.frame_id`` (usually empty for joint states).

    Raises:
        InvalidJointState: an array is not 1-D of length n, or holds NaN/Inf (``.field`` is
            ``"position"``, ``"velocity"`` or ``"effort"``; ``.joint`` names the joint).
        InvalidTime: a bad stamp.
    """
    names = list(names)
    n = len(names)
    msg = JointState()
    msg.header.stamp = to_time_msg(stamp)
    msg.header.frame_id = frame_id
    msg.name = names
    for field, values in (("position", q), ("velocity", dq), ("effort", effort)):
        if values is None:
            continue
        a = np.asarray(values, dtype=np.float64)
        if a.shape != (n,):
            raise InvalidJointState(field, f"shape {a.shape} does not match {n} joint names")
        ok = np.isfinite(a)
        if not ok.all():
            k = int(np.flatnonzero(~ok)[0])
            raise InvalidJointState(field, f"value {a[k]!r} is not finite", joint=names[k])
        setattr(msg, field, to_f64_array(a))
    return msg
