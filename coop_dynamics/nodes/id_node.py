"""id_node: closed-chain inverse dynamics of the arm team, one command set per joint-state set.

ROS glue only: the joint-state pairing, reference schedule, settings, jobs and statuses are the
ROS-free classes of :mod:`coop_dynamics.control`, the physics :class:`~coop_dynamics.control.controller.Controller`,
the messages :mod:`msg_adapters`, the rclpy workarounds :mod:`coop_dynamics.nodes.rclpy_compat`.
Parameters, topics, the capacity service, bad-input handling, time base and lockstep behaviour:
``docs/id_node.md``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from coop_dynamics.control import status as st
from coop_dynamics.control.clock_policy import StampPolicy
from coop_dynamics.control.command_guard import CommandGuard, RefusalPolicy
from coop_dynamics.control.controller import Controller
from coop_dynamics.control.jobs import JobRunner
from coop_dynamics.control.pairing import JointStateSets
from coop_dynamics.control.reference_schedule import ReferenceSchedule
from coop_dynamics.control.settings import JOINT_STATE_QOS_CHOICES, PARAMETERS, READ_ONLY, in_range, validate_settings
from coop_dynamics.dynamics.backend import backend_for
from coop_dynamics.errors import CoopDynamicsError, SingularConfigurationError
from coop_dynamics.model.config import default_config_path
from coop_dynamics.nodes._startup import run_node
from coop_dynamics.nodes.descriptors import declare_once
from coop_dynamics.nodes.id_node_control import IdNodeControl
from coop_dynamics.nodes.id_node_diagnostics import IdNodeDiagnostics
from coop_dynamics.nodes.id_node_move import serve_move
from coop_dynamics.nodes.id_node_tasks import NODE_NAME, IdNodeTasks, TaskState
from coop_dynamics.nodes.id_node_timing import serve_minimal_duration
from coop_dynamics.nodes.id_node_typed import serve_typed_capacity
from coop_dynamics.nodes.listeners import Listeners
from coop_dynamics.nodes.managed import ManagedNode, ManagedStartupError
from coop_dynamics.nodes.qos import (
    COMMAND_QOS,
    JOINT_STATE_QOS,
    LATCHED_QOS,
    SENSOR_DATA_QOS,
    SERVICE_QOS,
    STREAM_QOS,
    overridable,
)
from coop_dynamics.nodes.rclpy_compat import (
    Deferred,
    Kick,
    defer_responses,
    executor_choice,
    make_executor,
    quiet_at_shutdown,
    shutdown_executor,
    spin_in_bounded_waits,
)
from coop_dynamics.nodes.robot_description import load_system_for
from msg_adapters import JointStateMapper, effort_command_msg

#: s between the checks for silent arms (input_timeout)
WATCHDOG_PERIOD = 0.05
#: environment variable choosing the executor: ``events`` (default) or ``single``
EXECUTOR_ENV = "COOP_ID_NODE_EXECUTOR"


class StartupError(CoopDynamicsError):
    """The node cannot start (bad config file or parameter); the message is one line."""


class IdNode(IdNodeControl, IdNodeTasks, IdNodeDiagnostics, ManagedNode):
    """The inverse-dynamics node, a managed node (``docs/id_node.md``, ``docs/lifecycle.md``): configure builds
    the system, controller and IK worker; activate lets commands flow; deactivate stops them (``on_deactivate``);
    cleanup releases everything. With ``autostart`` (default) the constructor configures and activates."""

    transition_errors = (CoopDynamicsError,)

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.executor_kind = "single"  # set by main()
        self._kick = Kick()
        self.start()

    def _declare(self, name: str, default: Any, description: str, **options: Any) -> Any:
        return declare_once(self, name, default, description, error=StartupError, **options)

    def _configure(self) -> None:
        """The configure transition: system (waits for robot_description under autostart), parameters, controller
        (every distribution warmed up), pairing, publishers, subscriptions, services and timers."""
        try:
            default_config = str(default_config_path())
        except FileNotFoundError:
            default_config = ""
        config = self._declare(
            "config", default_config, "system YAML file (arms, object, motors); read at start only", read_only=True
        )
        if not config:
            raise StartupError("no system config: set the 'config' parameter to a YAML file")
        try:
            self.system = system = load_system_for(self, config)  # (waits for robot_description if it says so)
        except CoopDynamicsError as exc:
            raise StartupError(f"config: {exc}") from None
        self.config_path = config
        values = {
            p.name: self._declare(
                p.name,
                p.default(system),
                p.description,
                constraints=p.constraints.replace("N ", f"{system.dof} "),
                read_only=p.read_only,
                dynamic=p.dynamic_typing,
                value_range=p.range,
            )
            for p in PARAMETERS
        }
        reference_topic = values.pop("reference_topic")
        self.world_frame = str(values.pop("world_frame"))
        js_topic = str(values.pop("joint_states_topic"))
        controllers = values.pop("effort_controllers")
        if controllers is not None and (len(controllers) != len(system.arms) or not all(controllers)):
            raise StartupError(
                f"parameter effort_controllers: {list(controllers)!r}: give one controller name per arm "
                f"({', '.join(a.name for a in system.arms)})"
            )
        js_qos = values.pop("joint_state_qos")
        if js_qos not in JOINT_STATE_QOS_CHOICES:
            raise StartupError(
                f"parameter joint_state_qos: {js_qos!r}: use one of {', '.join(JOINT_STATE_QOS_CHOICES)}"
            )
        try:
            diagnostics_period = in_range("diagnostics_period", values.pop("diagnostics_period"))
            self._controller = Controller(system)
            self._controller.warm_up()  # every method once now: switching at run time never stalls
            self._settings = validate_settings(self._controller, values)
        except ValueError as exc:
            raise StartupError(f"parameter {exc}") from None
        self._param_values = values

        arms = system.arms
        self._r = len(arms)
        self._mappers = [JointStateMapper(arm.joint_names) for arm in arms]  # the stamps: self._stamps
        self._sets = JointStateSets(system.arm_slices)
        self._schedule = ReferenceSchedule(system)
        self._counters = st.InputCounters()
        self._timing = st.TimingWindow()
        self._warn = st.WarnThrottle(lambda text: self.get_logger().warn(text))
        self._q_last: np.ndarray | None = None
        self._last_tau = np.zeros(system.dof)
        self._have_command = False
        self._guard = CommandGuard(system, self._settings.max_torque_ratio)
        self._refusals = RefusalPolicy()
        self._last_saturated = self._guard.no_saturation
        self._last_out: Any = None
        self._last_singular: SingularConfigurationError | None = None
        self._last_loop_error = float("nan")
        self._loop_error = backend_for(system).loop_error  # loop_closure_error, compiled when the kernel is built
        self._task_rows = list(system.task_rows)
        self._wrench6 = [0.0] * 6
        self._arm_bounds = [(sl.start, sl.stop) for sl in system.arm_slices]
        self._diag_prev = (time.monotonic(), [0] * self._r, 0, 0)
        # reference / capacity (tasks, one after the other)
        self._tasks = TaskState()
        self._refused_queries = 0  # typed capacity queries refused by field
        self._jobs = JobRunner(on_fallback=lambda text: self.get_logger().warn(text))
        clock = self._clock = self.get_clock()
        self._stamps = StampPolicy(self._r, lambda: clock.now().nanoseconds * 1e-9, self._settings.max_stamp_jump)
        self._mismatch_logged = ""

        self._cmd_msgs = [effort_command_msg(np.zeros(arm.dof)) for arm in arms]
        self._zero_msgs = [effort_command_msg(np.zeros(arm.dof)) for arm in arms]
        command_topics = (
            [f"{arm.name}/effort_commands" for arm in arms]
            if controllers is None
            else [f"{name}/commands" for name in controllers]
        )
        # (every command, joint-state and reference topic: the qos_overrides.<topic>.* parameters, nodes.qos)
        self._cmd_pubs = [
            overridable(self, "publisher", Float64MultiArray, topic, COMMAND_QOS) for topic in command_topics
        ]
        self._wrench_pub = self.create_publisher(WrenchStamped, "object/internal_wrench", COMMAND_QOS)
        # published while someone listens: a publish costs 50-80 us here, a third of a message's work,
        # for a volatile topic nobody may read (the count, ~2 us, is read every 10 ms: nodes.listeners)
        self._wrench_listeners = Listeners((self._wrench_pub,), refresh=0.01)
        self._wrench_msg = WrenchStamped()
        self._wrench_msg.header.frame_id = self.world_frame
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STREAM_QOS)
        js_profile = JOINT_STATE_QOS if js_qos == "reliable" else SENSOR_DATA_QOS
        # raw: a message's size is checked before it is converted (msg_adapters.joint_state_from_cdr)
        if js_topic:  # one message holds every arm's joints: each arm's mapper takes its own, in turn
            self._js_subs = [
                overridable(
                    self,
                    "subscription",
                    JointState,
                    js_topic,
                    js_profile,
                    quiet_at_shutdown(self, self._on_all_joint_states),
                    raw=True,
                )
            ]
        else:
            self._js_subs = [
                overridable(
                    self,
                    "subscription",
                    JointState,
                    f"{arm.name}/joint_states",
                    js_profile,
                    quiet_at_shutdown(self, lambda raw, k=k: self._on_joint_states(k, raw)),
                    raw=True,
                )
                for k, arm in enumerate(arms)
            ]
        self._drain = not js_topic  # False if there is one topic, or this rclpy's queues cannot be read directly
        overridable(
            self,
            "subscription",
            MultiDOFJointTrajectory,
            reference_topic,
            LATCHED_QOS,  # raw: parsed in the worker
            lambda raw: self._serialized(self._on_reference, raw),
            raw=True,
        )
        service = self.create_service(Trigger, "~/query_capacity", Deferred.marker, qos_profile=SERVICE_QOS)
        defer_responses(service, self._queue_capacity)
        self._typed_capacity = serve_typed_capacity(self, SERVICE_QOS)  # None: Trigger only (logged)
        self._minimal_duration = serve_minimal_duration(self, SERVICE_QOS)  # ~/minimal_duration (retime)
        self._move = serve_move(self)  # the ~/move action (None: logged)
        self.create_timer(diagnostics_period, quiet_at_shutdown(self, self._publish_diagnostics))
        self.create_timer(WATCHDOG_PERIOD, quiet_at_shutdown(self, self._watchdog))
        self.managed_parameter_callback(self._on_set_parameters)
        s = self._settings
        self.get_logger().info(
            f"ready: {system.name} ({self._r} arms, {system.dof} joints, {system.workspace}) from {config}; "
            f"distribution {s.method}, kp {s.kp.tolist()}, kd {s.kd.tolist()}; joint states on "
            f"{', '.join(s.topic_name for s in self._js_subs)}, reference on {reference_topic}; until a "
            f"reference arrives: {'no output' if s.wait_for_reference else 'holding the current object pose'}"
        )

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = dict(self._param_values)
        for p in params:
            if p.name in READ_ONLY:
                return SetParametersResult(
                    successful=False, reason=f"{p.name} is read-only at runtime: restart the node to change it"
                )
            if p.name in values:
                if p.type_ == Parameter.Type.NOT_SET:
                    return SetParametersResult(successful=False, reason=f"{p.name} cannot be undeclared")
                values[p.name] = p.value
        try:
            settings = validate_settings(self._controller, values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        old, self._settings, self._param_values = self._settings, settings, values
        self._stamps.max_jump = settings.max_stamp_jump or None
        self._guard.configure(settings.max_torque_ratio)
        if (
            settings.method != old.method
            or not np.array_equal(settings.kp, old.kp)
            or not np.array_equal(settings.kd, old.kd)
        ):
            self.get_logger().info(
                f"{', '.join(p.name for p in params)} set: distribution {settings.method}, "
                f"kp {settings.kp.tolist()}, kd {settings.kd.tolist()}"
            )
        return SetParametersResult(successful=True)

    @property
    def joint_states_received(self) -> tuple[int, ...]:
        """Joint-state messages taken so far, per arm (config order), valid or not."""
        return tuple(self._sets.received)

    @property
    def commands_published(self) -> int:
        """Command sets published so far (one ``effort_commands`` message per arm each)."""
        return self._counters.commands

    def _deactivate(self) -> None:
        """Commands stop; ``on_deactivate: zero`` publishes one zero set (if a command was sent), ``hold_last`` none."""
        if self._settings.deactivate_zero and self._have_command:
            self._publish_zero("on_deactivate zero")
        self._have_command = False

    def _cleanup(self) -> None:
        """The move action, the worker process and the typed capacity service's thread (ManagedNode destroys the
        ROS entities)."""
        for name in ("_move", "_jobs", "_typed_capacity"):
            part = getattr(self, name, None)
            if part is not None:
                part.close()
            setattr(self, name, None)

    def destroy_node(self) -> None:
        self._cleanup()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run id_node until SIGINT/SIGTERM; 0 on a clean stop, 2 (one error line) if it cannot start (a bad
    config or parameter: the exit code of every node and of the CLI; it was 1 here)."""
    choice: list[str] = []

    def make() -> IdNode:
        try:
            choice.append(executor_choice(EXECUTOR_ENV))
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        return IdNode()

    def spin(node: IdNode) -> int:
        executor, node.executor_kind = make_executor(node, choice[0])
        try:
            spin_in_bounded_waits(
                executor, node.executor_kind, node._kick, context=node.context, until=lambda: node.finalized
            )  # (the shutdown transition ends it)
        finally:
            shutdown_executor(executor)
        return 0

    return run_node(NODE_NAME, make, spin, setup_errors=(StartupError, ManagedStartupError), args=args)  # exit 2


if __name__ == "__main__":
    raise SystemExit(main())
