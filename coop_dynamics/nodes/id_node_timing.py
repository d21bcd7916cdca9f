"""The id_node's minimal-duration service: ``~/minimal_duration`` (coop_dynamics_interfaces/srv/MinimalDuration).

The fastest timing of a joint path for a payload (``coop-dynamics retime``,
:func:`coop_dynamics.load.time_optimal.time_optimal_timing`): the request names the payload mass,
the method, weights and payload model (each empty = the node's setting, checked as the typed
capacity query's fields), the grid, the output step and optionally a joint trajectory (empty = the
IK joint trajectory of the current reference); the response gives the minimal duration, the DLCC
of the timed trajectory, the timed ``trajectory_msgs/JointTrajectory`` and the JSON of
``retime --json``. It shares the capacity services' job path (one worker process, the same queue
limit): the timing never runs on the control path. Bad fields are refused by name, at once.
"""

from __future__ import annotations

import json
import math
from typing import Any

from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory

from coop_dynamics.control.capacity_query import QUERY_LOOP_TOLERANCE, CapacityQueryRefused, checked_query
from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.errors import LoopClosureError
from coop_dynamics.model.kinematics import check_loop_closure
from coop_dynamics.model.system import System
from coop_dynamics.nodes.rclpy_compat import Deferred, defer_responses
from msg_adapters import InvalidJointTrajectory, joint_trajectory_from_msg, joint_trajectory_msg

SERVICE = "~/minimal_duration"
#: defaults of the request's 0 fields
DEFAULT_GRID, DEFAULT_DT = 100, 0.01
MAX_GRID, MIN_DT, MAX_OUTPUT_POINTS = 100_000, 1e-5, 20_000


def minimal_duration_job(
    raw: bytes | None,
    traj: Trajectory | None,
    system: System,
    method: str,
    weights: Any,
    payload: str,
    mass: float,
    grid: int,
    dt: float,
) -> tuple[Any, ...]:
    """In the worker: ``('ok', report, (t, q, dq, ddq) or None)`` or ``('refused', field, reason)``."""
    from coop_dynamics.load.joint_path import path_from_trajectory
    from coop_dynamics.load.time_optimal import time_optimal_timing, timing_report

    if raw is not None:
        msg = deserialize_message(raw, JointTrajectory)
        try:
            t, q, dq, ddq = joint_trajectory_from_msg(msg, system.joint_names)
        except InvalidJointTrajectory as exc:
            return "refused", f"joint_trajectory.{exc.field}", f"joint_trajectory.{exc}"
        try:
            check_loop_closure(system, q, QUERY_LOOP_TOLERANCE)
        except LoopClosureError as exc:
            return "refused", "joint_trajectory.points.positions", f"joint_trajectory.points.positions: {exc}"
        traj = Trajectory(t, q, dq, ddq, tuple(system.joint_names))
    assert traj is not None
    path = path_from_trajectory(traj.t, traj.q, traj.dq, traj.ddq, system.joint_names)
    res = time_optimal_timing(system, path, mass, payload, method, weights, grid, dt)
    report = timing_report(system, res, weights)
    if res.trajectory is not None and len(res.trajectory.t) > MAX_OUTPUT_POINTS:
        return "refused", "dt", f"dt: {dt:g} s gives {len(res.trajectory.t)} points, more than {MAX_OUTPUT_POINTS}"
    tr = res.trajectory
    return "ok", report, None if tr is None else (tr.t, tr.q, tr.dq, tr.ddq)


class MinimalDurationService:
    """The minimal-duration service of one id_node (``node``: an :class:`~coop_dynamics.nodes.id_node.IdNode`)."""

    def __init__(self, node: Any, srv_type: Any, qos: Any) -> None:
        self.node = node
        self.srv_type = srv_type
        self.service = node.create_service(srv_type, SERVICE, Deferred.marker, qos_profile=qos)
        defer_responses(self.service, self._start)

    def response(self, success: bool, reason: str, report: dict[str, Any] | None = None, arrays: Any = None) -> Any:
        res = self.srv_type.Response(success=success, reason=reason)
        res.duration_s = res.capacity_kg = float("nan")
        if report is not None:
            res.feasible = bool(report["feasible"])
            res.method, res.payload = report["method"], report["payload"]
            for name in ("duration_s", "capacity_kg"):
                if report.get(name) is not None:
                    setattr(res, name, float(report[name]))
            if not report["feasible"]:
                res.reason = report["reason"]
            res.json = json.dumps(report, sort_keys=True)
        if arrays is not None:
            res.timed_trajectory = joint_trajectory_msg(self.node.system.joint_names, *arrays)
        return res

    def _start(self, request: Any, reply: Any) -> None:
        try:
            self._check_and_queue(request, reply)
        except Exception as exc:  # noqa: BLE001 - a bug must not end the node: the client still gets an answer
            text = f"minimal-duration query failed: {type(exc).__name__}: {exc}"
            self.node.get_logger().error(text)
            reply(self.response(False, text))

    def _check_and_queue(self, request: Any, reply: Any) -> None:
        node = self.node
        s = node._settings
        try:
            query = checked_query(
                node.system, request.method, request.weights, request.payload, s.method, s.weights, s.payload
            )
            mass = float(request.payload_mass_kg)
            if not (math.isfinite(mass) and mass >= 0):
                raise CapacityQueryRefused("payload_mass_kg", f"must be a finite number >= 0 kg, got {mass}")
            grid = int(request.grid) or DEFAULT_GRID
            if not 2 <= grid <= MAX_GRID:
                raise CapacityQueryRefused("grid", f"must be from 2 to {MAX_GRID} (0 = {DEFAULT_GRID}), got {grid}")
            dt = float(request.dt) or DEFAULT_DT
            if not (math.isfinite(dt) and dt >= MIN_DT):
                raise CapacityQueryRefused(
                    "dt", f"must be a finite number >= {MIN_DT:g} s (0 = {DEFAULT_DT:g}), got {dt}"
                )
        except CapacityQueryRefused as exc:
            node._refused_queries += 1
            node._warn(f"query.{exc.field}", f"minimal-duration query refused: {exc}")
            reply(self.response(False, str(exc)))
            return
        raw = serialize_message(request.joint_trajectory) if request.joint_trajectory.points else None
        node._queue_capacity_task(
            self._answer, (query, raw, mass, grid, dt), reply, lambda text: self.response(False, text)
        )

    async def _answer(self, args: tuple[Any, ...]) -> Any:
        query, raw, mass, grid, dt = args
        node = self.node
        traj = None
        if raw is None:
            ref = node._schedule.accepted
            if ref is None or ref.trajectory is None:
                return self.response(
                    False,
                    "no whole-trajectory reference yet: publish a trajectory of two or more "
                    "points on the reference topic, or give joint_trajectory",
                )
            traj = ref.trajectory
        try:
            outcome = await node._job(
                minimal_duration_job, raw, traj, node.system, query.method, query.weights, query.payload, mass, grid, dt
            )
        except Exception as exc:  # noqa: BLE001 - JobError: the library's message
            return self.response(False, f"minimal-duration computation failed: {exc}")
        if outcome[0] == "refused":
            node._refused_queries += 1
            node._warn(f"query.{outcome[1]}", f"minimal-duration query refused: {outcome[2]}")
            return self.response(False, outcome[2])
        return self.response(True, "", outcome[1], outcome[2])


def serve_minimal_duration(node: Any, qos: Any) -> MinimalDurationService | None:
    """Create the service on ``node``, or log once why there is none (the interface not built)."""
    try:
        from coop_dynamics_interfaces.srv import MinimalDuration
    except ImportError as exc:
        node.get_logger().warn(
            f"no {SERVICE} service: coop_dynamics_interfaces.srv.MinimalDuration does not import "
            f"({type(exc).__name__}: {exc})"
        )
        return None
    return MinimalDurationService(node, MinimalDuration, qos)
