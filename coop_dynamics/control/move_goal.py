"""The id_node's move action without ROS (issue 24, item 5): which goals are refused, the payload a goal gives
the controller, and the life of an accepted goal (progress, errors, preemption, cancel, result).

A goal (``coop_dynamics_interfaces/action/MoveObject``) carries the object's trajectory (as a reference on
``object/reference``) and a payload. What can be checked without reading the points is checked when it
arrives (:func:`goal_problem`: the node active, the point count, the frame, the payload): the goal is then
refused (rclpy's action server carries no reason to the client: the node logs it). The points themselves are
checked (finite, within bounds, in the plane) and the closed-chain IK solved in the worker, as for a reference
on the topic; a goal whose points are refused there is aborted, the field named in the result's ``reason``
(:meth:`MoveGoal.refused`).

:class:`MoveGoal` follows an accepted goal at the feedback rate (:meth:`MoveGoal.update`, given what the node
knows at that moment: :class:`MoveView`). It ends, in this order of precedence:

* aborted when the node is no longer active (deactivated, cleaned up);
* canceled on request: the object is then held where it is (:func:`hold_reference`: a setpoint at the pose of
  the last computed set, zero twist and acceleration);
* aborted when another reference took over (one on the reference topic; a new goal: :meth:`MoveGoal.preempt`);
* succeeded once the trajectory's time axis is covered (a setpoint: at its first sample).

Progress is the trajectory time reached over its duration; the pose errors are those of the last control step
(reference minus actual, world axes), their maxima taken over the feedback samples. No ROS: numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from coop_dynamics.control.reference_schedule import MAX_REFERENCE_POINTS, ActiveReference
from coop_dynamics.model.system import RigidObject

#: kg: the largest payload a goal may give (beyond any arm team; keeps the arithmetic finite)
MAX_PAYLOAD_KG = 1e4
#: what a goal's ``payload`` may say ('' = the node's payload parameter)
PAYLOAD_CHOICES = ("object", "point")
#: how a goal ends (action_msgs/GoalStatus: SUCCEEDED, CANCELED, ABORTED)
SUCCEEDED, CANCELED, ABORTED = "succeeded", "canceled", "aborted"
#: the reasons of the ends that are not a refusal
DEACTIVATED = "the node was deactivated"
CLEANED_UP = "the node was cleaned up"
HELD = "canceled: the object is held where it is"
PREEMPTED_BY_GOAL = "preempted by a new goal"
PREEMPTED_BY_TOPIC = "preempted by a reference on the reference topic"


def goal_problem(
    active: bool, n_points: int, frame_id: str, world_frame: str, payload_mass: float, payload: str
) -> str | None:
    """Why a goal is refused when it arrives (one line starting with the field), or None."""
    if not active:
        return "node: not active (lifecycle state): activate it first"
    if n_points < 1:
        return "trajectory.points: no point (one = a setpoint, more = a trajectory)"
    if n_points > MAX_REFERENCE_POINTS:
        return f"trajectory.points: {n_points} points: more than {MAX_REFERENCE_POINTS}"
    if frame_id != world_frame:
        return (
            f"trajectory.header.frame_id: {frame_id!r}: goals are given in the world frame {world_frame!r} "
            "(parameter world_frame)"
        )
    if not (math.isfinite(payload_mass) and 0.0 <= payload_mass <= MAX_PAYLOAD_KG):
        return (
            f"payload_mass_kg: {payload_mass!r}: give 0 (the config's object) or a finite mass in "
            f"(0, {MAX_PAYLOAD_KG:g}] kg"
        )
    if payload not in ("", *PAYLOAD_CHOICES):
        return f"payload: {payload!r}: use object, point or '' (the node's payload parameter)"
    return None


def goal_payload(obj: RigidObject, payload_mass: float, payload: str, default_payload: str) -> RigidObject | None:
    """The object the controller computes the torques for during (and after) the goal, for the config's object
    ``obj``: None (the config's own) for a mass of 0; else :meth:`RigidObject.with_mass` with the goal's payload
    kind, ``default_payload`` (the node's ``payload`` parameter) when the goal gives ''."""
    if payload_mass == 0.0:
        return None
    return obj.with_mass(payload_mass, payload or default_payload)


def hold_reference(position: Any, rotation: Any) -> ActiveReference:
    """A setpoint at the object pose ``(position (3,), rotation (3, 3))`` with zero twist and acceleration: what
    a canceled goal leaves the control path (copies: the caller's arrays may be views of a step's output)."""
    fixed = (
        np.array(position, dtype=float).reshape(3),
        np.array(rotation, dtype=float).reshape(3, 3),
        np.zeros(6),
        np.zeros(6),
    )
    return ActiveReference("setpoint", fixed=fixed)


def pose_errors(error: Any) -> tuple[float, float]:
    """|position error| (m) and |orientation error| (rad) of a 6-D pose error ``[dp; log(R_ref R^T)]``."""
    e = np.asarray(error, dtype=float)
    return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:6]))


def wrench6(internal: Any, task_rows: Any) -> tuple[float, float, float, float, float, float]:
    """The first arm's internal wrench on the 6 world axes (a planar system's on x, y, rz), as
    ``/object/internal_wrench`` carries it; zeros where the system has no task row."""
    w = [0.0] * 6
    rows = list(task_rows)
    for row, value in zip(rows, np.asarray(internal, dtype=float).ravel()[: len(rows)]):
        w[row] = float(value)
    return w[0], w[1], w[2], w[3], w[4], w[5]


@dataclass
class MoveSample:
    """One feedback sample of a goal."""

    progress: float  # 0..1
    time_from_start: float  # s of the trajectory reached
    position_error: float  # m
    orientation_error: float  # rad
    internal_wrench: tuple[float, float, float, float, float, float]  # N, N m (world axes)


@dataclass
class MoveView:
    """What the node knows when a goal is updated (read off the control path, at the feedback rate).

    Attributes:
        active: the node is in the active lifecycle state.
        cancel_requested: the client asked to cancel the goal.
        accepted: the schedule's accepted reference (``ReferenceSchedule.accepted``: what the next set follows).
        following: the schedule's active reference (``ReferenceSchedule.active``: what the last set followed).
        t_ref: s, the trajectory time of the last set (``ReferenceSchedule.t_ref``).
        error: the last control step's 6-D pose error, or None (no step yet).
        internal: the last step's internal wrench (task space), or None.
        task_rows: the system's task rows (world axes of the task space).
    """

    active: bool
    cancel_requested: bool
    accepted: Any
    following: Any
    t_ref: float
    error: Any = None
    internal: Any = None
    task_rows: Any = (0, 1, 2, 3, 4, 5)


@dataclass
class MoveUpdate:
    """What :meth:`MoveGoal.update` asks of the node: publish ``feedback`` (if any); end the goal with
    ``status`` (if any) and ``reason``; before that, with ``hold``, make the control path hold the object."""

    feedback: MoveSample | None = None
    status: str | None = None
    reason: str = ""
    hold: bool = False


class MoveGoal:
    """An accepted goal: from arrival (its IK pending) through its reference being followed to its end.

    Args:
        payload: the object model the goal gives the controller (:func:`goal_payload`; None: the config's).
    """

    def __init__(self, payload: RigidObject | None = None) -> None:
        self.payload = payload
        self.reference: ActiveReference | None = None  # set once its IK succeeded (solved)
        self.max_position_error = 0.0
        self.max_orientation_error = 0.0
        self.last: MoveSample | None = None
        self.status: str | None = None  # set when it ends
        self.reason = ""
        self.samples = 0

    @property
    def ended(self) -> bool:
        return self.status is not None

    @property
    def duration(self) -> float:
        """s: the trajectory's duration (0 for a setpoint or before the IK)."""
        ref = None if self.reference is None else self.reference.ref
        return float(ref.duration) if ref is not None and len(ref) > 1 else 0.0

    def solved(self, reference: ActiveReference) -> None:
        """Its IK succeeded: ``reference`` (an :class:`ActiveReference`) is now the schedule's accepted one."""
        self.reference = reference

    def _end(self, status: str, reason: str) -> MoveUpdate:
        self.status, self.reason = status, reason
        return MoveUpdate(status=status, reason=reason)

    def refused(self, reason: str) -> MoveUpdate:
        """Its trajectory was refused in the worker (``reason`` names the field) or its IK failed: aborted."""
        return self._end(ABORTED, reason)

    def preempt(self, reason: str = PREEMPTED_BY_GOAL) -> MoveUpdate:
        """Another goal arrived (or the node is cleaned up: ``reason``): aborted."""
        return self._end(ABORTED, reason)

    def update(self, view: MoveView) -> MoveUpdate:
        """The goal at one feedback sample (module docstring: the order in which it ends)."""
        if self.ended:
            return MoveUpdate(status=self.status, reason=self.reason)
        if not view.active:
            return self._end(ABORTED, DEACTIVATED)
        if view.cancel_requested:
            if view.accepted is self.reference:
                self.sample(view)  # the errors of this moment (the result's)
            update = self._end(CANCELED, HELD)
            update.hold = True
            return update
        reference = self.reference
        if reference is None:  # its IK still runs
            return MoveUpdate()
        if view.accepted is not reference:
            return self._end(ABORTED, PREEMPTED_BY_TOPIC)
        sample = self.sample(view)
        if sample is not None and sample.progress >= 1.0:
            update = self._end(SUCCEEDED, "")
            update.feedback = sample
            return update
        return MoveUpdate(feedback=sample)

    def sample(self, view: MoveView) -> MoveSample | None:
        """The goal's feedback from the last set, or None until the control path follows its reference."""
        reference = self.reference
        if reference is None or view.following is not reference or view.error is None:
            return None
        duration = self.duration
        t = 0.0 if reference.kind == "setpoint" or not math.isfinite(view.t_ref) else max(0.0, float(view.t_ref))
        progress = 1.0 if duration <= 0.0 else min(1.0, t / duration)
        pos, ori = pose_errors(view.error)
        self.max_position_error = max(self.max_position_error, pos)
        self.max_orientation_error = max(self.max_orientation_error, ori)
        internal = np.zeros(len(view.task_rows)) if view.internal is None else view.internal
        self.last = MoveSample(progress, min(t, duration), pos, ori, wrench6(internal, view.task_rows))
        self.samples += 1
        return self.last

    def result(self) -> dict[str, Any]:
        """The result's fields (``MoveObject.Result``): the errors of the last sample (NaN: none was taken, the
        trajectory never followed), their maxima over the samples, the trajectory time covered."""
        last = self.last
        return {
            "success": self.status == SUCCEEDED,
            "reason": self.reason,
            "final_position_error_m": last.position_error if last else float("nan"),
            "final_orientation_error_rad": last.orientation_error if last else float("nan"),
            "max_position_error_m": self.max_position_error,
            "max_orientation_error_rad": self.max_orientation_error,
            "time_from_start_s": last.time_from_start if last else 0.0,
        }
