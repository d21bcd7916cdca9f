"""The object reference: ``trajectory_msgs/MultiDOFJointTrajectory`` ⇄ ``ObjectReference``.

Message convention (``/object/reference``):

- ``joint_names`` holds exactly one name, the object's (``"object"`` by default; any
  single name is accepted and kept in ``ObjectReference.joint_name``).
- Every point holds exactly one ``geometry_msgs/Transform``: the pose of the object's
  frame in the world frame ``header.frame_id`` (translation in m, rotation a unit
  quaternion x, y, z, w).
- ``velocities[0]`` / ``accelerations[0]`` (``geometry_msgs/Twist``): velocity and
  acceleration of the object's centre of mass (``linear``, m/s and m/s²) and its angular
  velocity / acceleration (``angular``, rad/s and rad/s²), **in the world frame**
  ``header.frame_id`` — not in the object frame. Either list may be empty (→ zeros),
  at most one entry each.
- ``time_from_start`` strictly increasing; ``header.stamp`` is the time the trajectory
  starts (0 = unset: the receiver decides, e.g. "from arrival").

One point is a constant setpoint; many points are sampled by time with
``ObjectReference.sample(t)``, ``t`` on the ``time_from_start`` axis (seconds since
``header.stamp``).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from geometry_msgs.msg import Transform, Twist
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from msg_adapters.errors import InvalidReference, InvalidTime
from msg_adapters.time import StampLike, from_time_msg, to_duration_msg, to_time_msg

#: A quaternion whose norm is off 1 by more than this is rejected; closer ones are normalised.
QUATERNION_NORM_TOLERANCE = 1e-3
#: Below this quaternion-space angle (rad) slerp falls back to linear weights (exact to 1e-13).
_SLERP_LINEAR_BELOW = 1e-6
# Layout of the 19-vector a sample is computed in.
_POS, _QUAT, _LV, _AV, _LA, _AA = (slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13), slice(13, 16), slice(16, 19))
_LINEAR_COLUMNS = np.r_[0:3, 7:19]  # interpolated linearly
_WIDTH = 19


class ReferenceSample:
    """The object reference at one time (or, from ``sample(array)``, at many times).

    ``vector`` is ``(19,)`` (or ``(N, 19)``): position (3) m, quaternion x, y, z, w (4),
    linear velocity (3) m/s, angular velocity (3) rad/s, linear acceleration (3) m/s²,
    angular acceleration (3) rad/s², all in the reference's world frame. The named
    attributes are views of it (``(3,)`` / ``(4,)``, or ``(N, 3)`` / ``(N, 4)``); every
    ``sample`` call returns a fresh vector, so a sample may be kept or modified freely.
    """

    __slots__ = ("t", "vector")

    def __init__(self, t: float | np.ndarray, vector: np.ndarray) -> None:
        self.t = t
        self.vector = vector

    @property
    def position(self) -> np.ndarray:
        return self.vector[..., 0:3]

    @property
    def quaternion(self) -> np.ndarray:
        return self.vector[..., 3:7]

    @property
    def linear_velocity(self) -> np.ndarray:
        return self.vector[..., 7:10]

    @property
    def angular_velocity(self) -> np.ndarray:
        return self.vector[..., 10:13]

    @property
    def linear_acceleration(self) -> np.ndarray:
        return self.vector[..., 13:16]

    @property
    def angular_acceleration(self) -> np.ndarray:
        return self.vector[..., 16:19]

    def __repr__(self) -> str:
        return f"ReferenceSample(t={self.t!r}, vector={self.vector!r})"


def _check_rows_finite(values: np.ndarray, error_field: str) -> None:
    ok = np.isfinite(values).reshape(values.shape[0], -1).all(axis=1)
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        raise InvalidReference(error_field, f"non-finite value in {values[k].tolist()}", index=k)


def _normalise_quaternions(quat: np.ndarray, error_field: str) -> np.ndarray:
    """Unit quaternions of near-unit rows; rows already unit to rounding are kept bit-exact."""
    norm = np.sqrt(np.einsum("ij,ij->i", quat, quat))
    off = np.abs(norm - 1.0)
    bad = ~(off <= QUATERNION_NORM_TOLERANCE)  # also catches NaN
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InvalidReference(
            error_field,
            f"quaternion {quat[k].tolist()} has norm {norm[k]:.6g}, off 1 by more than {QUATERNION_NORM_TOLERANCE:g}",
            index=k,
        )
    fix = off > 1e-12
    if fix.any():
        quat = quat.copy()
        quat[fix] /= norm[fix, None]
    return quat


def _check_times(t: np.ndarray, error_field: str) -> None:
    if t.size > 1:
        step_ok = np.diff(t) > 0
        if not step_ok.all():
            k = int(np.flatnonzero(~step_ok)[0]) + 1
            raise InvalidReference(
                error_field,
                f"time {t[k]:.9g} s does not come after the previous point's {t[k - 1]:.9g} s",
                index=k,
            )


def _as_array(a: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        arr = np.array(a, dtype=np.float64)  # a copy: later changes by the caller cannot leak in
    except (TypeError, ValueError):
        raise InvalidReference(name, "not an array of numbers") from None
    if arr.shape != shape:
        raise InvalidReference(name, f"shape {arr.shape}, expected {shape}")
    return arr


@dataclass(frozen=True, eq=False)
class ObjectReference:
    """Reference trajectory of the grasped object: T time-stamped poses, twists, accelerations.

    All vectors are in the world frame ``frame_id``: ``position`` (T, 3) m of the object's
    frame origin (its centre of mass); ``quaternion`` (T, 4) x, y, z, w, the object's
    orientation; ``linear_velocity`` (T, 3) m/s and ``linear_acceleration`` (T, 3) m/s² of
    the centre of mass; ``angular_velocity`` (T, 3) rad/s and ``angular_acceleration``
    (T, 3) rad/s². ``t`` (T,) s is strictly increasing, on the ``time_from_start`` axis;
    ``stamp`` s is when the trajectory starts (0.0 = unset). Velocities and accelerations
    default to zeros; ``velocities_given`` / ``accelerations_given`` say whether the source
    carried them (a message without twists gives zeros and False, so a user of the reference
    can differentiate the poses instead of taking it for a trajectory at rest). A single point
    is a constant setpoint.

    The arrays are validated, copied and made read-only on construction (near-unit
    quaternions are normalised).

    Raises:
        InvalidReference: wrong shapes, no points, non-finite values, a quaternion norm off 1
            by more than 1e-3, or ``t`` not strictly increasing; ``.field`` names the
            attribute and ``.index`` the point.
    """

    t: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    linear_velocity: np.ndarray = None  # type: ignore[assignment]
    angular_velocity: np.ndarray = None  # type: ignore[assignment]
    linear_acceleration: np.ndarray = None  # type: ignore[assignment]
    angular_acceleration: np.ndarray = None  # type: ignore[assignment]
    stamp: float = 0.0
    frame_id: str = "world"
    joint_name: str = "object"
    velocities_given: bool = True
    accelerations_given: bool = True
    # Interpolation tables, built once (see sample()).
    _tl: list[float] = field(init=False, repr=False)
    _dt: list[float] = field(init=False, repr=False)
    _omega: list[float] = field(init=False, repr=False)
    _sin_omega: list[float] = field(init=False, repr=False)
    _basis: np.ndarray = field(init=False, repr=False)
    _first: np.ndarray = field(init=False, repr=False)
    _last: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        t = np.array(self.t, dtype=np.float64).reshape(-1) if np.ndim(self.t) <= 1 else None
        if t is None:
            raise InvalidReference("t", f"expected a 1-D array, got shape {np.shape(self.t)}")
        n = t.size
        if n == 0:
            raise InvalidReference("t", "no points")
        _check_rows_finite(t[:, None], "t")
        _check_times(t, "t")
        put(self, "t", t)
        for name, width in (
            ("position", 3),
            ("quaternion", 4),
            ("linear_velocity", 3),
            ("angular_velocity", 3),
            ("linear_acceleration", 3),
            ("angular_acceleration", 3),
        ):
            value = getattr(self, name)
            arr = np.zeros((n, width)) if value is None else _as_array(value, (n, width), name)
            _check_rows_finite(arr, name)
            if name == "quaternion":
                arr = _normalise_quaternions(arr, name)
            put(self, name, arr)
        stamp = float(self.stamp)
        if not math.isfinite(stamp):
            raise InvalidReference("stamp", f"{stamp!r} is not finite")
        put(self, "stamp", stamp)
        put(self, "frame_id", str(self.frame_id))
        put(self, "joint_name", str(self.joint_name))
        for name in (
            "t",
            "position",
            "quaternion",
            "linear_velocity",
            "angular_velocity",
            "linear_acceleration",
            "angular_acceleration",
        ):
            getattr(self, name).setflags(write=False)
        self._build_tables()

    def _build_tables(self) -> None:
        put = object.__setattr__
        n = self.t.size
        knots = np.empty((n, _WIDTH))
        knots[:, _POS] = self.position
        knots[:, _QUAT] = self.quaternion
        knots[:, _LV] = self.linear_velocity
        knots[:, _AV] = self.angular_velocity
        knots[:, _LA] = self.linear_acceleration
        knots[:, _AA] = self.angular_acceleration
        put(self, "_first", knots[0].copy())
        put(self, "_last", knots[-1].copy())
        put(self, "_tl", self.t.tolist())
        m = max(n - 1, 0)
        # sample = [1, s, c0, c1] @ basis[i]: rows are knot_i (linear part), knot_{i+1} - knot_i
        # (linear part), q_i and q_{i+1} (sign-aligned to q_i, so slerp takes the short way).
        basis = np.zeros((m, 4, _WIDTH))
        if m:
            q0 = self.quaternion[:-1]
            q1 = self.quaternion[1:].copy()
            dot = np.einsum("ij,ij->i", q0, q1)
            q1[dot < 0] *= -1.0
            omega = np.arccos(np.clip(np.abs(dot), -1.0, 1.0))
            basis[:, 0, _LINEAR_COLUMNS] = knots[:-1, _LINEAR_COLUMNS]
            basis[:, 1, _LINEAR_COLUMNS] = knots[1:, _LINEAR_COLUMNS] - knots[:-1, _LINEAR_COLUMNS]
            basis[:, 2, _QUAT] = q0
            basis[:, 3, _QUAT] = q1
            put(self, "_dt", np.diff(self.t).tolist())
            put(self, "_omega", omega.tolist())
            put(self, "_sin_omega", np.sin(omega).tolist())
        else:
            put(self, "_dt", [])
            put(self, "_omega", [])
            put(self, "_sin_omega", [])
        basis.setflags(write=False)
        put(self, "_basis", basis)

    # The sampling tables are Python lists (scalar access per control message); pickled as such a 10 001-point
    # reference is 11 MB and ~10 ms of GIL to unpickle where id_node's worker hands it back. As arrays: 2 MB,
    # ~1 ms, and tolist() restores the lists in well under a millisecond.
    _LISTS = ("_tl", "_dt", "_omega", "_sin_omega")

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        for name in self._LISTS:
            state[name] = np.asarray(state[name], dtype=np.float64)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value.tolist() if name in self._LISTS else value)

    # ------------------------------------------------------------------ queries
    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` in seconds (0 for a setpoint)."""
        return self._tl[-1] - self._tl[0]

    @classmethod
    def setpoint(
        cls,
        position: Any,
        quaternion: Any = (0.0, 0.0, 0.0, 1.0),
        linear_velocity: Any = (0.0, 0.0, 0.0),
        angular_velocity: Any = (0.0, 0.0, 0.0),
        linear_acceleration: Any = (0.0, 0.0, 0.0),
        angular_acceleration: Any = (0.0, 0.0, 0.0),
        *,
        stamp: float = 0.0,
        frame_id: str = "world",
        joint_name: str = "object",
    ) -> ObjectReference:
        """A one-point reference (constant setpoint) at ``t = 0``; vectors shaped (3,) / (4,)."""

        def row(v: Any, width: int, name: str) -> np.ndarray:
            return _as_array(v, (width,), name)[None, :]

        return cls(
            np.zeros(1),
            row(position, 3, "position"),
            row(quaternion, 4, "quaternion"),
            row(linear_velocity, 3, "linear_velocity"),
            row(angular_velocity, 3, "angular_velocity"),
            row(linear_acceleration, 3, "linear_acceleration"),
            row(angular_acceleration, 3, "angular_acceleration"),
            stamp=stamp,
            frame_id=frame_id,
            joint_name=joint_name,
        )

    def sample(self, t: float | Any) -> ReferenceSample:
        """The reference at time ``t`` (s, on the ``time_from_start`` axis).

        Position, velocities and accelerations are interpolated linearly between the two
        surrounding points, the orientation by slerp (shortest arc). Before the first point
        or after the last, the end point is returned unchanged (velocities included: a
        trajectory meant to stop should end with zero twist). A one-point reference returns
        its point for every ``t``.

        ``t`` may be a float (cost: one bisection and one 4×19 product) or an array of N
        times (vectorised with ``numpy.searchsorted``; arrays shaped (N, ·)).

        Raises:
            InvalidReference: ``t`` is NaN (``.field == "t"``).
        """
        if not isinstance(t, (float, int)):  # fast path for Python floats; np.float64 is one
            if np.ndim(t) != 0:
                return self._sample_many(np.asarray(t, dtype=np.float64))
        tq = float(t)
        tl = self._tl
        if tq > tl[0]:
            if tq < tl[-1]:
                i = bisect_right(tl, tq) - 1
                s = (tq - tl[i]) / self._dt[i]
                om = self._omega[i]
                if om < _SLERP_LINEAR_BELOW:
                    c0, c1 = 1.0 - s, s
                else:
                    so = self._sin_omega[i]
                    c0 = math.sin((1.0 - s) * om) / so
                    c1 = math.sin(s * om) / so
                return ReferenceSample(tq, np.array((1.0, s, c0, c1)).dot(self._basis[i]))
            return ReferenceSample(tq, self._last.copy())
        if tq != tq:
            raise InvalidReference("t", "sample time is NaN")
        return ReferenceSample(tq, self._first.copy())

    def _sample_many(self, ts: np.ndarray) -> ReferenceSample:
        if np.isnan(ts).any():
            raise InvalidReference("t", "sample time is NaN", index=int(np.flatnonzero(np.isnan(ts))[0]))
        shape = ts.shape
        ts = ts.reshape(-1)
        out = np.empty((ts.size, _WIDTH))
        if self.t.size == 1:
            out[:] = self._first
        else:
            knot_t = self.t
            i = np.clip(np.searchsorted(knot_t, ts, side="right") - 1, 0, knot_t.size - 2)
            s = np.clip((ts - knot_t[i]) / (knot_t[i + 1] - knot_t[i]), 0.0, 1.0)
            omega = np.asarray(self._omega)[i]
            slerp = omega >= _SLERP_LINEAR_BELOW
            safe_sin = np.where(slerp, np.sin(omega), 1.0)
            c0 = np.where(slerp, np.sin((1.0 - s) * omega) / safe_sin, 1.0 - s)
            c1 = np.where(slerp, np.sin(s * omega) / safe_sin, s)
            coeffs = np.stack([np.ones_like(s), s, c0, c1], axis=1)
            out[:] = np.einsum("nk,nkj->nj", coeffs, self._basis[i])
            out[ts <= knot_t[0]] = self._first
            out[ts >= knot_t[-1]] = self._last
        out = out.reshape(shape + (_WIDTH,))
        return ReferenceSample(ts.reshape(shape), out)


# ---------------------------------------------------------------------- messages
def reference_from_msg(msg: MultiDOFJointTrajectory) -> ObjectReference:
    """An ``ObjectReference`` of a ``MultiDOFJointTrajectory`` (see the module docstring).

    Raises:
        InvalidReference: ``.field`` is the message field path and ``.index`` the point:
          ``"joint_names"`` — not exactly one name;
          ``"points"`` — no points;
          ``"points.transforms"`` / ``"points.velocities"`` / ``"points.accelerations"`` —
          not exactly one transform, more than one twist;
          ``"points.transforms.translation"`` / ``".rotation"`` / ``"points.velocities"`` /
          ``"points.accelerations"`` — a NaN/Inf;
          ``"points.transforms.rotation"`` — quaternion norm off 1 by more than 1e-3 (or 0);
          ``"points.time_from_start"`` — not strictly increasing, or a bad Duration;
          ``"header.stamp"`` — a bad Time.
    """
    names = list(msg.joint_names)
    if len(names) != 1:
        raise InvalidReference("joint_names", f"expected exactly one name (the object's), got {names[:4]!r}")
    points = msg.points
    n = len(points)
    if n == 0:
        raise InvalidReference("points", "empty trajectory: no points")
    try:
        stamp = from_time_msg(msg.header.stamp)
    except InvalidTime as exc:
        raise InvalidReference("header.stamp", exc.reason) from None

    t = np.empty(n)
    pose = np.empty((n, 7))  # translation, rotation
    vel = np.zeros((n, 6))  # linear, angular
    acc = np.zeros((n, 6))
    given = {"velocities": False, "accelerations": False}
    for k, p in enumerate(points):
        tfs = p.transforms
        if len(tfs) != 1:
            raise InvalidReference("points.transforms", f"{len(tfs)} transforms, expected exactly one", index=k)
        tr = tfs[0].translation
        ro = tfs[0].rotation
        pose[k] = (tr.x, tr.y, tr.z, ro.x, ro.y, ro.z, ro.w)
        for name, twists, out in (("velocities", p.velocities, vel), ("accelerations", p.accelerations, acc)):
            if len(twists):
                if len(twists) > 1:
                    raise InvalidReference(f"points.{name}", f"{len(twists)} twists, expected at most one", index=k)
                lin = twists[0].linear
                ang = twists[0].angular
                out[k] = (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
                given[name] = True
        try:
            t[k] = from_time_msg(p.time_from_start)
        except InvalidTime as exc:
            raise InvalidReference("points.time_from_start", exc.reason, index=k) from None

    _check_rows_finite(pose[:, :3], "points.transforms.translation")
    _check_rows_finite(pose[:, 3:], "points.transforms.rotation")
    _check_rows_finite(vel, "points.velocities")
    _check_rows_finite(acc, "points.accelerations")
    quat = _normalise_quaternions(pose[:, 3:], "points.transforms.rotation")
    _check_times(t, "points.time_from_start")
    return ObjectReference(
        t,
        pose[:, :3],
        quat,
        vel[:, :3],
        vel[:, 3:],
        acc[:, :3],
        acc[:, 3:],
        stamp=stamp,
        frame_id=msg.header.frame_id,
        joint_name=names[0],
        velocities_given=given["velocities"],
        accelerations_given=given["accelerations"],
    )


def reference_msg(
    ref: ObjectReference, frame_id: str | None = None, stamp: StampLike = None
) -> MultiDOFJointTrajectory:
    """A ``MultiDOFJointTrajectory`` of an ``ObjectReference`` (the reverse of ``reference_from_msg``).

    Args:
        ref: the reference.
        frame_id: ``header.frame_id``; ``None`` → ``ref.frame_id`` (default ``"world"``).
        stamp: ``header.stamp`` (float s, Time, rclpy Time); ``None`` → ``ref.stamp``.

    Every point gets one transform, one velocity twist and one acceleration twist.
    ``time_from_start`` is rounded to the nanosecond.
    """
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = ref.frame_id if frame_id is None else frame_id
    msg.header.stamp = to_time_msg(ref.stamp if stamp is None else stamp)
    msg.joint_names = [ref.joint_name]
    pos = ref.position.tolist()
    quat = ref.quaternion.tolist()
    lv = ref.linear_velocity.tolist()
    av = ref.angular_velocity.tolist()
    la = ref.linear_acceleration.tolist()
    aa = ref.angular_acceleration.tolist()
    points = []
    for k, tk in enumerate(ref.t.tolist()):
        tf = Transform()
        tf.translation.x, tf.translation.y, tf.translation.z = pos[k]
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = quat[k]
        v = Twist()
        v.linear.x, v.linear.y, v.linear.z = lv[k]
        v.angular.x, v.angular.y, v.angular.z = av[k]
        a = Twist()
        a.linear.x, a.linear.y, a.linear.z = la[k]
        a.angular.x, a.angular.y, a.angular.z = aa[k]
        try:
            tfs = to_duration_msg(tk)
        except InvalidTime as exc:
            raise InvalidReference("t", exc.reason, index=k) from None
        points.append(
            MultiDOFJointTrajectoryPoint(transforms=[tf], velocities=[v], accelerations=[a], time_from_start=tfs)
        )
    msg.points = points
    return msg
