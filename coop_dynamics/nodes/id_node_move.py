"""id_node's move action ``~/move`` (``coop_dynamics_interfaces/action/MoveObject``; issue 24, item 5): ROS glue.

Beside the reference topic: a goal's trajectory takes the topic's way (serialized, checked and solved by the
closed-chain IK in the worker, queued behind the reference and capacity tasks before it), then becomes the
schedule's accepted reference; its payload becomes the controller's object model (kept after the goal: the
object still carries it; the next goal sets it again, 0 = the config's object). A timer at
:data:`FEEDBACK_PERIOD` on the steady clock (off the control path: it reads the last step's output; it runs
while the simulation's clock stands, so a cancel is always answered) updates the goal and publishes its
feedback. What a goal is refused for, how it ends and its result: :mod:`coop_dynamics.control.move_goal`.
Without the generated interface, no action (logged once). ``docs/move_action.md``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.serialization import serialize_message
from rclpy.task import Future

from coop_dynamics.control.jobs import JobError
from coop_dynamics.control.move_goal import (
    ABORTED,
    CANCELED,
    CLEANED_UP,
    SUCCEEDED,
    MoveGoal,
    MoveUpdate,
    MoveView,
    goal_payload,
    goal_problem,
    hold_reference,
)
from coop_dynamics.control.reference_schedule import accepted_reference
from coop_dynamics.nodes.id_node_tasks import reference_job
from coop_dynamics.nodes.rclpy_compat import quiet_at_shutdown

#: s between feedback samples (and the updates that end a goal): about 10 Hz
FEEDBACK_PERIOD = 0.1


class MoveServer:
    """The action server of one configured id_node (made by its configure, closed by its cleanup)."""

    def __init__(self, node: Any, action_type: Any) -> None:
        from rclpy.action import ActionServer, CancelResponse, GoalResponse

        self.node, self.type = node, action_type
        self._accept, self._reject = GoalResponse.ACCEPT, GoalResponse.REJECT
        cancel_ok = CancelResponse.ACCEPT
        # the goal being served: (its handle, its MoveGoal, the future its execution awaits)
        self._current: tuple[Any, MoveGoal, Future] | None = None
        self.refused = 0
        self._feedback = action_type.Feedback()  # one message, refilled at each sample
        self.server = ActionServer(
            node,
            action_type,
            "~/move",
            self._execute,
            goal_callback=self._on_goal,
            handle_accepted_callback=self._on_accepted,
            cancel_callback=lambda goal_handle: cancel_ok,
        )
        self.timer = node.create_timer(
            FEEDBACK_PERIOD, quiet_at_shutdown(node, self._tick), clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    # ------------------------------------------------------------------ arrival
    def _on_goal(self, request: Any) -> Any:
        """Accept or refuse a goal as it arrives (the refusal's reason: one WARN line)."""
        node = self.node
        traj = request.trajectory
        problem = goal_problem(
            node.active,
            len(traj.points),
            traj.header.frame_id,
            node.world_frame,
            float(request.payload_mass_kg),
            str(request.payload),
        )
        if problem is not None:
            self.refused += 1
            node.get_logger().warn(f"move goal refused: {problem}")
            return self._reject
        return self._accept

    def _on_accepted(self, goal_handle: Any) -> None:
        """A new goal ends the one before (aborted: preempted), then runs."""
        if self._current is not None:
            self._finish(self._current[1].preempt())
        goal_handle.execute()

    async def _execute(self, goal_handle: Any) -> Any:
        request, node = goal_handle.request, self.node
        payload = goal_payload(
            node.system.obj, float(request.payload_mass_kg), str(request.payload), node._settings.payload
        )
        goal, done = MoveGoal(payload), Future()
        given = (
            "the config's"
            if payload is None
            else f"goal payload {request.payload_mass_kg:g} kg, {request.payload or node._settings.payload}"
        )
        self._current = (goal_handle, goal, done)
        node._serialized(
            self._solve, goal, request.trajectory, given
        )  # behind the reference and capacity tasks before it
        return await done

    async def _solve(self, goal: MoveGoal, trajectory: Any, given: str) -> None:
        """The goal's trajectory checked and its IK solved in the worker; then its reference and payload are the
        controller's (unless it ended meanwhile: preempted, canceled, the node deactivated)."""
        node = self.node
        if goal.ended:
            return
        q_start = node._q_last if node._q_last is not None else node.system.initial_positions
        raw = serialize_message(trajectory)
        t = time.perf_counter()
        try:
            outcome = await node._job(
                reference_job, raw, node.system, np.array(q_start), node._settings.max_condition, node.world_frame
            )
        except JobError as exc:
            outcome = ("ik_failed", "trajectory", str(exc))
        if goal.ended:
            return
        if outcome[0] != "ok":
            field = f"trajectory.{outcome[1]}" if outcome[0] == "refused" else f"{outcome[1]} (closed-chain IK)"
            self._finish(goal.refused(f"{field}: {outcome[2]}"))
            return
        _, ref, traj = outcome
        accepted = accepted_reference(ref, traj, time.perf_counter() - t)
        node._controller.set_payload(goal.payload)
        node._schedule.accepted = accepted
        goal.solved(accepted)
        mass = node._controller.payload_object.mass
        node.get_logger().info(
            f"move goal accepted: {len(ref)} points over {ref.duration:.3f} s; object model "
            f"{mass:g} kg ({given}); IK in {accepted.ik_seconds:.2f} s"
        )

    # ------------------------------------------------------------------ while it runs
    def _tick(self) -> None:
        """One feedback sample of the current goal (off the control path: reads what the last set left)."""
        current = self._current
        if current is None:
            return
        goal_handle, goal, _ = current
        node, schedule, out = self.node, self.node._schedule, self.node._last_out
        view = MoveView(
            node.active,
            goal_handle.is_cancel_requested,
            schedule.accepted,
            schedule.active,
            schedule.t_ref,
            None if out is None else out.error,
            None if out is None else out.result.internal_wrench,
            node._task_rows,
        )
        update = goal.update(view)
        sample = update.feedback
        if sample is not None:
            fb = self._feedback
            fb.progress, fb.time_from_start_s = sample.progress, sample.time_from_start
            fb.position_error_m, fb.orientation_error_rad = sample.position_error, sample.orientation_error
            w = fb.internal_wrench
            w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z = sample.internal_wrench
            goal_handle.publish_feedback(fb)
        if update.hold and out is not None:  # (nothing computed yet: nothing moved, nothing to hold)
            obj = out.object
            schedule.accepted = hold_reference(obj.position, obj.rotation)
            node.get_logger().info(f"move goal canceled: holding the object at {np.round(obj.position, 6).tolist()}")
        if update.status is not None:
            self._finish(update)

    def _finish(self, update: MoveUpdate) -> None:
        """End the current goal with ``update``'s status and its result; its execution returns the result."""
        current, self._current = self._current, None
        if current is None:
            return
        goal_handle, goal, done = current
        result = self.type.Result(**goal.result())
        try:
            if update.status == SUCCEEDED:
                goal_handle.succeed()
            elif update.status == CANCELED:
                goal_handle.canceled()
            else:
                goal_handle.abort()
        except Exception as exc:  # noqa: BLE001 - a goal rclpy already ended (its client gone): still answered
            self.node.get_logger().warn(f"move goal ended ({update.reason or 'succeeded'}): {exc}")
        if not done.done():
            done.set_result(result)
        self.node._kick(self.node.executor)
        r = result
        errors = (
            f"final errors {r.final_position_error_m:.3g} m, {r.final_orientation_error_rad:.3g} rad "
            f"(max {r.max_position_error_m:.3g} m, {r.max_orientation_error_rad:.3g} rad)"
        )
        if update.status == SUCCEEDED:
            self.node.get_logger().info(f"move goal succeeded after {r.time_from_start_s:.3f} s: {errors}")
        elif update.status == ABORTED and update.reason.startswith("preempted"):
            self.node.get_logger().info(f"move goal aborted: {update.reason}")
        elif update.status == ABORTED:
            self.node.get_logger().warn(f"move goal aborted: {update.reason}")
        else:
            self.node.get_logger().info(f"move goal {update.status}: {update.reason}; {errors}")

    def close(self) -> None:
        """Abort the current goal and destroy the server (cleanup; ManagedNode destroys the timer)."""
        if self._current is not None:
            self._finish(self._current[1].preempt(CLEANED_UP))
        self.server.destroy()


def serve_move(node: Any) -> MoveServer | None:
    """id_node's ``~/move`` action, or None (logged) where coop_dynamics_interfaces has no action."""
    try:
        from coop_dynamics_interfaces.action import MoveObject
    except ImportError as exc:
        node.get_logger().warn(f"no move action ~/move: coop_dynamics_interfaces.action does not import ({exc})")
        return None
    return MoveServer(node, MoveObject)
