"""The id_node's move action without ROS (issue 24, item 5): which goals are refused at once, the payload a
goal gives the controller, and the progress, errors and result of a goal from the schedule and the last step.

A goal (``coop_dynamics_interfaces/action/MoveObject``) carries the object's trajectory (as a reference on
``object/reference``) and a payload. What can be checked without reading the points is checked when it
arrives (:func:`goal_problem`: the node active, the point count, the frame, the payload): the goal is then
refused (rclpy's action server carries no reason: the node logs it). The points themselves are checked and
the closed-chain IK solved in the worker, as for a reference on the topic; a goal refused there is aborted
with the reason. :class:`MoveProgress` follows an accepted goal at the feedback rate: progress along the
trajectory's time axis, the pose errors (their largest over the samples), and when it is done.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from coop_dynamics.control.reference_schedule import MAX_REFERENCE_POINTS
from coop_dynamics.model.system import RigidObject

#: kg: the largest payload a goal may give (beyond any two-arm team; keeps the arithmetic finite)
MAX_PAYLOAD_KG = 1e4
PAYLOAD_CHOICES = ('object', 'point')


def goal_problem(active: bool, n_points: int, frame_id: str, world_frame: str, payload_mass: float,
                 payload: str) -> str | None:
    """Why a goal is refused when it arrives (one line starting with the field), or None."""
    if not active:
        return 'node: not active (lifecycle): activate it first'
    if n_points < 1:
        return 'trajectory.points: no point (one = a setpoint, more = a trajectory)'
    if n_points > MAX_REFERENCE_POINTS:
        return f'trajectory.points: {n_points} points: more than {MAX_REFERENCE_POINTS}'
    if frame_id != world_frame:
        return (f'trajectory.header.frame_id: {frame_id!r}: goals are given in the world frame {world_frame!r} '
                '(parameter world_frame)')
    if not (math.isfinite(payload_mass) and 0.0 <= payload_mass <= MAX_PAYLOAD_KG):
        return f'payload_mass_kg: {payload_mass!r}: give 0 (the config\'s object) or a mass in (0, {MAX_PAYLOAD_KG:g}] kg'
    if payload not in ('', *PAYLOAD_CHOICES):
        return f'payload: {payload!r}: use object, point or \'\' (the payload parameter)'
    return None


def goal_payload(obj: RigidObject, payload_mass: float, payload: str, default_payload: str) -> RigidObject | None:
    """The object the controller computes for during the goal: None (the config's) for a mass of 0."""
    if payload_mass == 0.0:
        return None
    return obj.with_mass(payload_mass, payload or default_payload)


@dataclass
class MoveSample:
    """One feedback sample of a goal."""

    progress: float
    time_from_start: float
    position_error: float
    orientation_error: float
    internal_wrench: tuple[float, float, float, float, float, float]


def pose_errors(error: Any) -> tuple[float, float]:
    """|position error| (m) and |orientation error| (rad) of a 6-D pose error ``[dp; log(R_ref R^T)]``."""
    e = np.asarray(error, dtype=float)
    return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:6]))


def wrench6(internal: Any, task_rows: Any) -> tuple[float, float, float, float, float, float]:
    """The first arm's internal wrench on the 6 world axes (a planar system's on x, y, rz), as
    /object/internal_wrench carries it."""
    w = [0.0] * 6
    for row, value in zip(task_rows, np.asarray(internal, dtype=float).ravel()[:len(task_rows)]):
        w[row] = float(value)
    return w[0], w[1], w[2], w[3], w[4], w[5]


@dataclass
class MoveProgress:
    """An accepted goal: its reference (the schedule's ``ActiveReference``) and what was seen of it."""

    reference: Any
    max_position_error: float = 0.0
    max_orientation_error: float = 0.0
    last: MoveSample | None = None
    started: bool = False
    done: bool = False

    @property
    def duration(self) -> float:
        ref = self.reference.ref
        return float(ref.duration) if ref is not None and len(ref) > 1 else 0.0

    def sample(self, schedule: Any, last_error: Any, internal: Any, task_rows: Any) -> MoveSample | None:
        """The goal's state from the schedule (is its reference the active one, and where on it) and the last
        control step's error and internal wrench; None until the control path follows it. Marks it done once
        its time axis is covered (a setpoint: at once)."""
        if schedule.active is not self.reference or last_error is None:
            return None
        self.started = True
        duration = self.duration
        t = 0.0 if self.reference.kind == 'setpoint' else max(0.0, float(schedule.t_ref))
        progress = 1.0 if duration <= 0.0 else min(1.0, t / duration)
        pos, ori = pose_errors(last_error)
        self.max_position_error = max(self.max_position_error, pos)
        self.max_orientation_error = max(self.max_orientation_error, ori)
        self.last = MoveSample(progress, min(t, duration) if duration > 0 else 0.0, pos, ori,
                               wrench6(internal, task_rows))
        self.done = progress >= 1.0
        return self.last

    def result(self, success: bool, reason: str) -> dict[str, Any]:
        """The result's fields."""
        last = self.last
        return {'success': success, 'reason': reason,
                'final_position_error_m': last.position_error if last else float('nan'),
                'final_orientation_error_rad': last.orientation_error if last else float('nan'),
                'max_position_error_m': self.max_position_error, 'max_orientation_error_rad': self.max_orientation_error,
                'time_from_start_s': last.time_from_start if last else 0.0}
