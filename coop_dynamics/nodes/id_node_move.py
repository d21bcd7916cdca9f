"""id_node's move action ``~/move`` (``coop_dynamics_interfaces/action/MoveObject``; issue 24, item 5).

Beside the reference topic: a goal's trajectory takes the topic's way (serialized, checked and solved by the
closed-chain IK in the worker, queued behind the reference and capacity tasks), then becomes the schedule's
reference; its payload becomes the controller's object model (kept until the next goal: 0 = the config's
object). A timer at :data:`FEEDBACK_PERIOD` (off the control path: it reads the last step's output) publishes
the feedback (progress, pose errors, internal wrench) and ends the goal: succeeded when its time axis is
covered; canceled on request, the object then held where it is (a setpoint at its pose); aborted when
something else takes over (a new goal, a reference on the topic, deactivation) or its trajectory is refused
(the field named in ``reason``). What can be checked without the points is checked on arrival and refuses
the goal, logged (:func:`coop_dynamics.control.move_goal.goal_problem`). The ROS-free part is
:mod:`coop_dynamics.control.move_goal`. Without the generated interface, no action (logged once).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
from rclpy.serialization import serialize_message
from rclpy.task import Future

from coop_dynamics.control.jobs import JobError
from coop_dynamics.control.move_goal import MoveProgress, goal_payload, goal_problem
from coop_dynamics.control.reference_schedule import ActiveReference, accepted_reference
from coop_dynamics.nodes.id_node_tasks import reference_job
from coop_dynamics.nodes.rclpy_compat import quiet_at_shutdown

#: s between feedback samples (and the checks that end a goal)
FEEDBACK_PERIOD = 0.1


class MoveServer:
    """The action server of one configured id_node (made by its configure, closed by its cleanup)."""

    def __init__(self, node: Any, action_type: Any) -> None:
        from rclpy.action import ActionServer, CancelResponse, GoalResponse

        self.node, self.type = node, action_type
        self._accept, self._reject, self._cancel_ok = GoalResponse.ACCEPT, GoalResponse.REJECT, CancelResponse.ACCEPT
        self._goal: tuple[Any, Future] | None = None  # the goal handle and the future its execution awaits
        self.progress: MoveProgress | None = None
        self.refused = 0
        self.server = ActionServer(node, action_type, '~/move', self._execute, goal_callback=self._on_goal,
                                   handle_accepted_callback=self._on_accepted,
                                   cancel_callback=lambda goal_handle: self._cancel_ok)
        self.timer = node.create_timer(FEEDBACK_PERIOD, quiet_at_shutdown(node, self._tick))

    # ------------------------------------------------------------------ arrival
    def _on_goal(self, request: Any) -> Any:
        node = self.node
        traj = request.trajectory
        problem = goal_problem(node.active, len(traj.points), traj.header.frame_id, node.world_frame,
                               float(request.payload_mass_kg), str(request.payload))
        if problem is not None:
            self.refused += 1
            node.get_logger().warn(f'move goal refused: {problem}')
            return self._reject
        return self._accept

    def _on_accepted(self, goal_handle: Any) -> None:
        self._end('preempted by a new goal', aborted=True)
        goal_handle.execute()

    async def _execute(self, goal_handle: Any) -> Any:
        node = self.node
        done: Future = Future()
        self._goal = (goal_handle, done)
        node._serialized(self._solve, goal_handle, done)  # behind the reference and capacity tasks before it
        return await done

    async def _solve(self, goal_handle: Any, done: Future) -> None:
        """The goal's IK in the worker; then its reference and payload are the controller's."""
        node = self.node
        if done.done():  # preempted while waiting
            return
        goal = goal_handle.request
        q_start = node._q_last if node._q_last is not None else node.system.initial_positions
        t = time.perf_counter()
        try:
            outcome = await node._job(reference_job, serialize_message(goal.trajectory), node.system,
                                      np.array(q_start), node._settings.max_condition, node.world_frame)
        except JobError as exc:
            outcome = ('ik_failed', 'trajectory', str(exc))
        if done.done():
            return
        if outcome[0] != 'ok':
            field = f'trajectory.{outcome[1]}' if outcome[0] == 'refused' else 'trajectory (closed-chain IK)'
            self._end(f'{field}: {outcome[2]}', aborted=True)
            return
        _, ref, traj = outcome
        accepted = accepted_reference(ref, traj, time.perf_counter() - t)
        node._controller.set_payload(goal_payload(node.system.obj, float(goal.payload_mass_kg), str(goal.payload),
                                                  node._settings.payload))
        node._schedule.accepted = accepted
        self.progress = MoveProgress(accepted)
        node.get_logger().info(f'move goal accepted: {len(ref)} points over {ref.duration:.3f} s, payload '
                               f'{node._controller.payload_object.mass:g} kg; IK in {accepted.ik_seconds:.2f} s')

    # ------------------------------------------------------------------ while it runs
    def _tick(self) -> None:
        node, progress = self.node, self.progress
        if self._goal is None or progress is None:
            return
        goal_handle = self._goal[0]
        if not node.active:
            self._end('the node was deactivated', aborted=True)
        elif node._schedule.accepted is not progress.reference:
            self._end('preempted by a reference on the reference topic', aborted=True)
        elif goal_handle.is_cancel_requested:
            self._hold()
            self._end('canceled: the object is held where it is', canceled=True)
        else:
            out = node._last_out
            sample = progress.sample(node._schedule, None if out is None else out.error,
                                     None if out is None else out.result.internal_wrench, node._task_rows)
            if sample is not None:
                feedback = self.type.Feedback(progress=sample.progress, time_from_start_s=sample.time_from_start,
                                              position_error_m=sample.position_error,
                                              orientation_error_rad=sample.orientation_error)
                w = feedback.internal_wrench
                w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z = sample.internal_wrench
                goal_handle.publish_feedback(feedback)
            if progress.done:
                self._end('', succeeded=True)

    def _hold(self) -> None:
        """A setpoint at the object's pose of the last computed set (zero twist and acceleration)."""
        node = self.node
        out = node._last_out
        if out is None:
            return
        obj = out.object
        fixed = (np.array(obj.position, dtype=float), np.array(obj.rotation, dtype=float).reshape(3, 3),
                 np.zeros(6), np.zeros(6))
        node._schedule.accepted = ActiveReference('setpoint', fixed=fixed)

    def _end(self, reason: str, succeeded: bool = False, canceled: bool = False, aborted: bool = False) -> None:
        """End the current goal (if any) with its result; its execution returns it."""
        if self._goal is None:
            return
        goal_handle, done = self._goal
        self._goal = None
        progress, self.progress = self.progress, None
        fields = (progress or MoveProgress(None)).result(succeeded, reason)
        result = self.type.Result(**fields)
        try:
            if succeeded:
                goal_handle.succeed()
            elif canceled:
                goal_handle.canceled()
            elif aborted:
                goal_handle.abort()
        except Exception as exc:  # noqa: BLE001 - a goal already ended (its client gone): still answered
            self.node.get_logger().warn(f'move goal ended ({reason or "succeeded"}): {exc}')
        if not done.done():
            done.set_result(result)
        self.node._kick(self.node.executor)
        if reason and not succeeded:
            self.node.get_logger().info(f'move goal {"canceled" if canceled else "aborted"}: {reason}')

    def close(self) -> None:
        """Abort the current goal and destroy the server (cleanup)."""
        self._end('the node was cleaned up', aborted=True)
        self.server.destroy()


def serve_move(node: Any) -> MoveServer | None:
    """id_node's ``~/move`` action, or None (logged) where coop_dynamics_interfaces has no action."""
    try:
        from coop_dynamics_interfaces.action import MoveObject
    except ImportError as exc:
        node.get_logger().warn(f'no move action ~/move: coop_dynamics_interfaces.action does not import ({exc})')
        return None
    return MoveServer(node, MoveObject)
