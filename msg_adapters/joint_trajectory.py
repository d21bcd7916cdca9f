"""``trajectory_msgs/JointTrajectory`` ⇄ numpy arrays of a joint trajectory (t, q, dq, ddq).

The typed capacity service of id_node takes a joint trajectory in its request. Joints are
matched by name (any order; names of other joints are ignored, as for joint states); every
point must give positions, velocities and accelerations for every name. Fields are named in
errors without indices (``points.velocities``), the point in ``.index``.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from msg_adapters.errors import InvalidJointTrajectory
from msg_adapters.time import from_duration_msg, to_duration_msg

#: most points taken (the CLI reads at most this many CSV rows)
MAX_JOINT_TRAJECTORY_POINTS = 100_000
_FIELDS = ("positions", "velocities", "accelerations")


def joint_trajectory_from_msg(
    msg: JointTrajectory, joint_names: Sequence[str], max_points: int = MAX_JOINT_TRAJECTORY_POINTS
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t, q, dq, ddq)`` of ``msg`` in the order of ``joint_names``: ``(T,)``, ``(T, N)`` x 3.

    Raises:
        InvalidJointTrajectory: ``joint_names`` (a configured joint missing, a duplicate or
            non-string name), ``points`` (fewer than 2, more than ``max_points``),
            ``points.positions`` / ``points.velocities`` / ``points.accelerations`` (a length
            other than ``len(msg.joint_names)``: ragged, or a value not finite; ``.index`` is
            the point), ``points.time_from_start`` (not increasing).
    """
    names = list(msg.joint_names)
    if not all(isinstance(n, str) for n in names):
        raise InvalidJointTrajectory("joint_names", "every name must be a string")
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen:
            raise InvalidJointTrajectory("joint_names", f"{name!r} appears twice", joint=name, index=i)
        seen[name] = i
    missing = [n for n in joint_names if n not in seen]
    if missing:
        raise InvalidJointTrajectory("joint_names", f"missing configured joints {missing} (got {names})")
    points = msg.points
    n_points = len(points)
    if n_points < 2:
        raise InvalidJointTrajectory("points", f"{n_points} points: a trajectory needs two or more")
    if n_points > max_points:
        raise InvalidJointTrajectory("points", f"{n_points} points: more than {max_points}")
    width = len(names)
    columns = [seen[n] for n in joint_names]
    t = np.empty(n_points)
    out = [np.empty((n_points, width)) for _ in _FIELDS]
    for k, point in enumerate(points):
        for field, rows in zip(_FIELDS, out):
            values = getattr(point, field)
            if len(values) != width:
                raise InvalidJointTrajectory(
                    f"points.{field}",
                    f"{len(values)} values for {width} joint names "
                    f"(point {k}; every point needs all three of {', '.join(_FIELDS)})",
                    index=k,
                )
            rows[k] = values
        t[k] = from_duration_msg(point.time_from_start)
    for field, rows in zip(_FIELDS, out):
        bad = ~np.isfinite(rows)
        if bad.any():
            k, j = (int(x) for x in np.argwhere(bad)[0])
            raise InvalidJointTrajectory(f"points.{field}", f"not finite ({rows[k, j]!r})", joint=names[j], index=k)
    steps = np.diff(t)
    if not np.all(steps > 0):
        k = int(np.argmax(~(steps > 0))) + 1
        raise InvalidJointTrajectory(
            "points.time_from_start",
            f"{t[k]!r} s is not after the previous point's {t[k - 1]!r} s (times must increase)",
            index=k,
        )
    q, dq, ddq = (rows[:, columns] for rows in out)
    return t, q, dq, ddq


def joint_trajectory_msg(
    joint_names: Sequence[str], t: Sequence[float], q: np.ndarray, dq: np.ndarray, ddq: np.ndarray
) -> JointTrajectory:
    """A ``trajectory_msgs/JointTrajectory`` of ``(T,)`` times and ``(T, N)`` positions, rates and
    accelerations (``time_from_start`` rounded to the nanosecond)."""
    msg = JointTrajectory()
    msg.joint_names = list(joint_names)
    for k, tk in enumerate(t):
        if not math.isfinite(float(tk)):
            raise InvalidJointTrajectory("points.time_from_start", f"not finite ({tk!r})", index=k)
        msg.points.append(
            JointTrajectoryPoint(
                positions=[float(x) for x in q[k]],
                velocities=[float(x) for x in dq[k]],
                accelerations=[float(x) for x in ddq[k]],
                time_from_start=to_duration_msg(float(tk)),
            )
        )
    return msg
