"""The id_node's slow tasks: accepting a reference (its closed-chain IK) and answering the capacity service.

They run as executor tasks one after the other in arrival order (:meth:`IdNodeTasks._serialized`),
each handing its job to :class:`coop_dynamics.control.jobs.JobRunner` and awaiting it, so the
executor keeps serving joint states, parameters and timers meanwhile. A capacity query that
arrives while a new reference's IK runs is answered once it is done, for the reference accepted
then. Mixed into :class:`coop_dynamics.nodes.id_node.IdNode`; their state is one :class:`TaskState`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.serialization import deserialize_message
from rclpy.task import Future, Task
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from coop_dynamics.control import status as st
from coop_dynamics.control.capacity_query import CapacityQuery
from coop_dynamics.control.jobs import JobError, ik_job
from coop_dynamics.control.reference_schedule import (
    MAX_REFERENCE_POINTS,
    ReferenceRefused,
    accepted_reference,
    checked_reference,
    object_path_of,
)
from coop_dynamics.errors import CoopDynamicsError
from msg_adapters import InvalidReference, diagnostic_array, diagnostic_status, reference_from_cdr, reference_from_msg

NODE_NAME = "id_node"
#: capacity queries waiting at most; beyond it a query is answered "busy" at once
MAX_PENDING_CAPACITY = 64
#: bytes of a serialized reference of MAX_REFERENCE_POINTS points with every field (and a margin)
MAX_REFERENCE_BYTES = 200 * MAX_REFERENCE_POINTS + 4096


def reference_job(
    raw: bytes, system: Any, q_start: np.ndarray, max_condition: float, world_frame: str = "world"
) -> tuple[Any, ...]:
    """In the worker: a serialized reference -> ``('ok', reference, joint trajectory)`` or
    ``('refused', field, reason)`` or ``('ik_failed', what, reason)`` (counted ``reference.ik``).

    A setpoint's pose, like every point of a trajectory, must be reachable, so an unreachable
    reference is refused up front."""
    try:  # the common layout read as arrays (10 001 points: 36 ms, not 0.9 s of message objects)
        fast = reference_from_cdr(raw, MAX_REFERENCE_POINTS)
    except InvalidReference as exc:
        return "refused", exc.field, str(exc)
    if fast is None:
        msg = deserialize_message(raw, MultiDOFJointTrajectory)
        frame = msg.header.frame_id
        if len(msg.points) > MAX_REFERENCE_POINTS:
            return "refused", "points", f"{len(msg.points)} points: more than {MAX_REFERENCE_POINTS}"
    else:
        frame = fast.frame_id
    if frame != world_frame:
        return (
            "refused",
            "header.frame_id",
            (f"frame {frame!r}: references are given in the world frame {world_frame!r} (parameter world_frame)"),
        )
    try:
        ref = checked_reference(fast if fast is not None else reference_from_msg(msg), system)
    except (InvalidReference, ReferenceRefused) as exc:
        return "refused", exc.field, str(exc)
    try:
        return "ok", ref, ik_job(system, object_path_of(ref), q_start, max_condition)
    except (CoopDynamicsError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        what = "setpoint" if len(ref) == 1 else f"trajectory of {len(ref)} points"
        return "ik_failed", what, str(exc)


@dataclass
class TaskState:
    """What the reference and capacity tasks keep between them (the node holds one, ``IdNode._tasks``):
    their counters and last outcomes, read by the node's diagnostics, and the tail of the task queue."""

    received: int = 0  #: references received
    rejected: dict[str, int] = field(default_factory=dict)  #: references refused, per ``reference.<field>``
    ik_running: bool = False  #: a reference's IK is in the worker now
    ik_error: str = ""  #: why the last trajectory's IK failed ("" once one is accepted)
    capacity_pending: int = 0  #: capacity queries queued (at most MAX_PENDING_CAPACITY)
    capacity_busy: int = 0  #: queries answered "busy" at once
    capacity_status: DiagnosticStatus | None = None  #: the last capacity answer's /diagnostics status
    capacity_cache: tuple[Any, tuple[Any, ...], str] | None = None  #: (reference, query key, JSON report)
    serial_tail: Future | None = None  #: done when the last started task has finished

    def reject(self, key: str) -> None:
        self.rejected[key] = self.rejected.get(key, 0) + 1


class IdNodeTasks:
    """Reference and capacity tasks of the id_node (a mixin of :class:`rclpy.node.Node`; its state is
    :class:`TaskState`, ``self._tasks``)."""

    system: Any
    _tasks: TaskState
    _schedule: Any
    _settings: Any
    _jobs: Any
    _kick: Any
    world_frame: str

    async def _on_reference(self, raw: bytes) -> None:
        """A reference, as the serialized message: parsed, checked and solved (IK) in the worker, so a
        large one never holds this process (a 20,000-point message takes ~0.4 s to parse in Python)."""
        self._tasks.received += 1
        if len(raw) > MAX_REFERENCE_BYTES:
            self._refuse_reference(
                "points", f"{len(raw)} bytes: larger than any reference of at most {MAX_REFERENCE_POINTS} points"
            )
            return
        # a setpoint's pose, like every point of a trajectory, must be reachable: closed-chain IK
        # (in the worker) before it is accepted, so an unreachable reference is refused up front
        q_start = self._q_last if self._q_last is not None else self.system.initial_positions
        self._tasks.ik_running = True
        t = time.perf_counter()
        try:
            outcome = await self._job(
                reference_job, raw, self.system, np.array(q_start), self._settings.max_condition, self.world_frame
            )
        except JobError as exc:
            if self._jobs.closed:
                return
            outcome = ("ik_failed", "reference", str(exc))
        finally:
            self._tasks.ik_running = False
        if outcome[0] == "refused":
            self._refuse_reference(outcome[1], outcome[2])
            return
        if outcome[0] == "ik_failed":
            self._tasks.ik_error = outcome[2]
            self._tasks.reject("reference.ik")
            self.get_logger().error(
                f"reference {outcome[1]} rejected, closed-chain IK failed: {outcome[2]}; keeping the previous reference"
            )
            self._diag_pub.publish(diagnostic_array([self._reference_status()], self.get_clock().now()))
            return
        _, ref, traj = outcome
        self._tasks.ik_error = ""
        accepted = self._schedule.accepted = accepted_reference(ref, traj, time.perf_counter() - t)
        if accepted.kind == "setpoint":
            self.get_logger().info(f"setpoint reference: position {accepted.fixed[0].tolist()}")
        else:
            self.get_logger().info(
                f"trajectory reference: {len(ref)} points over {ref.duration:.3f} s (t0 = "
                f"{'header stamp ' + format(ref.stamp, '.9f') if ref.stamp else 'first joint-state set'}), "
                f"IK in {accepted.ik_seconds:.2f} s"
            )

    def _refuse_reference(self, field: str, text: str) -> None:
        key = "reference." + field
        self._tasks.reject(key)
        self._warn(key, f"rejected reference: {text}; keeping the previous reference")

    def _queue_capacity(self, request: Trigger.Request, reply: Any) -> None:
        """A Trigger capacity query (``~/query_capacity``)."""
        self._queue_capacity_task(
            self._answer_capacity, request, reply, lambda text: Trigger.Response(success=False, message=text)
        )

    def _queue_capacity_task(self, answer: Any, request: Any, reply: Any, refusal: Any) -> None:
        """A capacity query of either service: ``answer(request)`` (a coroutine giving the response)
        queued behind the tasks before it, or ``refusal(text)`` "busy" when MAX_PENDING_CAPACITY wait."""
        if self._tasks.capacity_pending >= MAX_PENDING_CAPACITY:
            self._tasks.capacity_busy += 1
            reply(refusal(f"busy: {self._tasks.capacity_pending} capacity queries are waiting; ask again later"))
            return
        self._tasks.capacity_pending += 1
        self._serialized(self._answer_query, answer, request, reply, refusal)

    async def _answer_query(self, answer: Any, request: Any, reply: Any, refusal: Any) -> None:
        """A capacity query's task: compute (or take from the cache), then send the response."""
        self._tasks.capacity_pending -= 1
        try:
            response = await answer(request)
        except Exception as exc:  # noqa: BLE001 - the client still gets an answer
            text = f"capacity computation failed: {type(exc).__name__}: {exc}"
            self.get_logger().error(text)
            response = refusal(text)
        try:
            reply(response)
        except Exception as exc:  # noqa: BLE001 - the client is gone, or the node is shutting down
            if self.context.ok():
                self.get_logger().warn(f"capacity response not sent: {exc}")

    async def _answer_capacity(self, request: Trigger.Request) -> Trigger.Response:
        """The Trigger service's answer: the node's settings, the reference's IK trajectory."""
        s = self._settings
        ok, text = await self._reference_capacity(CapacityQuery(s.method, s.weights, s.payload))
        return Trigger.Response(success=ok, message=text)

    async def _reference_capacity(self, query: CapacityQuery) -> tuple[bool, str]:
        """``(True, JSON report)`` of ``query`` along the IK joint trajectory of the current reference
        (cached per reference and query), or ``(False, why not)``."""
        ref = self._schedule.accepted
        if ref is None or ref.trajectory is None:
            what = "no reference has arrived" if ref is None else "the current reference is a one-point setpoint"
            return False, (
                f"no whole-trajectory reference yet ({what}): publish a trajectory of two or more "
                "points on the reference topic"
            )
        key = query.key
        cached = self._tasks.capacity_cache
        if cached is not None and cached[0] is ref and cached[1] == key:
            return True, cached[2]
        try:
            report = await self._job(
                "capacity", self.system, ref.trajectory, query.method, query.weights, query.payload
            )
        except JobError as exc:
            return False, f"capacity computation failed: {exc}"
        message = json.dumps(report, sort_keys=True)
        self._tasks.capacity_cache = (ref, key, message)
        level, text = st.capacity_status(report, query.method, query.payload)
        self._tasks.capacity_status = self._status("capacity", level, text, {"json": message})
        self._diag_pub.publish(diagnostic_array([self._tasks.capacity_status], self.get_clock().now()))
        return True, message

    def _job(self, name: str, *args: Any) -> Future:
        """A job of the worker as an rclpy Future to await (the executor is kicked when it is done)."""
        future, done = Future(), self._jobs.submit(name, *args)

        def finish(f: Any) -> None:
            exc = f.exception()
            future.set_exception(exc) if exc is not None else future.set_result(f.result())
            self._kick(self.executor)

        done.add_done_callback(finish)
        return future

    def _serialized(self, coroutine_function: Any, *args: Any) -> Task | None:
        """Run ``coroutine_function(*args)`` as an executor task after every task started before: a
        capacity query that arrives while a new reference's IK runs is answered once it is done. The
        task never raises (an exception would stop the executor): a bug is logged."""
        executor = self.executor
        if executor is None:
            return None
        previous, mine = self._tasks.serial_tail, Future()
        self._tasks.serial_tail = mine

        async def run() -> None:
            try:
                if previous is not None:
                    await previous
                await coroutine_function(*args)
            except Exception as exc:  # noqa: BLE001 - a bug must not end the node
                self.get_logger().error(
                    f"{getattr(coroutine_function, '__name__', 'task')} failed: {type(exc).__name__}: {exc}"
                )
            finally:
                mine.set_result(None)
                self._kick(executor)  # the next task may go on

        return executor.create_task(run)

    def _reference_status(self) -> DiagnosticStatus:
        values = self._schedule.status_values()
        values["received"] = self._tasks.received
        values["ik_running"] = self._tasks.ik_running
        for key, count in sorted(dict(self._tasks.rejected).items()):
            values[f"rejected.{key}"] = count
        if self._tasks.ik_error:
            values["ik_error"] = self._tasks.ik_error
            return self._status("reference", "ERROR", f"last trajectory rejected: {self._tasks.ik_error}", values)
        active = self._schedule.active
        return self._status(
            "reference", "OK", active.kind if active is not None else "waiting for joint states", values
        )

    def _status(self, task: str, level: Any, message: str, values: Any = None) -> DiagnosticStatus:
        """A /diagnostics status named ``<the node's fully qualified name>: <task>`` (diagnostic_updater's
        ``use_fqn``: two teams in different namespaces never clash), ``hardware_id`` the system's name."""
        return diagnostic_status(
            f"{self.get_fully_qualified_name()}: {task}", level, message, values, hardware_id=self.system.name
        )
