"""id_node: closed-chain inverse dynamics of the arm team, one command set per joint-state set.

ROS glue only: the joint-state pairing, reference schedule, settings, jobs and statuses are the
ROS-free classes of :mod:`coop_dynamics.control`, the physics :class:`~coop_dynamics.control.controller.Controller`,
the messages :mod:`msg_adapters`, the rclpy workarounds :mod:`coop_dynamics.nodes.rclpy_compat`.
Parameters, topics, the capacity service, bad-input handling, time base and lockstep behaviour:
``docs/id_node.md``.
"""
from __future__ import annotations

import math
import time
from array import array
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from coop_dynamics.control import status as st
from coop_dynamics.control.clock_policy import StampPolicy
from coop_dynamics.control.command_guard import PUBLISH, CommandGuard, RefusalPolicy
from coop_dynamics.control.controller import Controller
from coop_dynamics.control.jobs import JobRunner
from coop_dynamics.control.pairing import PAIRED, PENDING, STALE, JointStateSets
from coop_dynamics.control.reference_schedule import ReferenceSchedule
from coop_dynamics.control.settings import (JOINT_STATE_QOS_CHOICES, PARAMETERS, READ_ONLY, in_range,
                                           validate_settings)
from coop_dynamics.dynamics.kernel import workspace_for
from coop_dynamics.errors import CoopDynamicsError, SingularConfigurationError
from coop_dynamics.model.config import default_config_path
from coop_dynamics.model.kinematics import loop_closure_error
from coop_dynamics.nodes._startup import run_node, set_up_or_destroy
from coop_dynamics.nodes.descriptors import descriptor
from coop_dynamics.nodes.qos import PUBLISH_QOS, reliable_qos as _qos
from coop_dynamics.nodes.id_node_diagnostics import IdNodeDiagnostics
from coop_dynamics.nodes.id_node_tasks import NODE_NAME, IdNodeTasks
from coop_dynamics.nodes.id_node_timing import serve_minimal_duration
from coop_dynamics.nodes.id_node_typed import serve_typed_capacity
from coop_dynamics.nodes.listeners import Listeners
from coop_dynamics.nodes.robot_description import load_system_for
from coop_dynamics.nodes.rclpy_compat import (Deferred, Kick, defer_responses, executor_choice, make_executor,
                                              quiet_at_shutdown, shutdown_executor, spin_in_bounded_waits,
                                              take_queued)
from msg_adapters import (InvalidJointState, JointStateMapper, effort_command_msg, joint_state_from_cdr)

#: s between the checks for silent arms (input_timeout)
WATCHDOG_PERIOD = 0.05
#: environment variable choosing the executor: ``events`` (default) or ``single``
EXECUTOR_ENV = 'COOP_ID_NODE_EXECUTOR'
#: joint-state messages one callback takes from the arms' queues (besides its own) before it
#: returns to the executor (timers, parameters, the reference)
DRAIN_LIMIT = 40


#: joint states: a reader history of 100 sets (0.1 s at 1 kHz): a 10-20 ms hiccup of this process
#: (seen under load on two cores) lost 10-16 sets at 1 kHz with 10; now they are answered late
JOINT_STATE_QOS = _qos(100)
#: joint_state_qos sensor_data: best effort (matches reliable and best-effort publishers), same depth
SENSOR_DATA_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                             durability=DurabilityPolicy.VOLATILE)
#: publishers: a writer history of 1000 (nodes.qos: with 10, a recorder 10 sets behind lost commands)
COMMAND_QOS = PUBLISH_QOS
#: like reference_node's publisher (and /robot_description): a late joiner still gets it
LATCHED = _qos(1, latched=True)
#: the capacity service: a burst of queries waits in the queue instead of being dropped (beyond
#: MAX_PENDING_CAPACITY they are answered "busy"; with 100, 200 callers at once left ~100 unanswered)
SERVICE_QOS = _qos(1000)


class StartupError(CoopDynamicsError):
    """The node cannot start (bad config file or parameter); the message is one line."""


class IdNode(IdNodeTasks, IdNodeDiagnostics, Node):
    """The inverse-dynamics node (see ``docs/id_node.md``)."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        set_up_or_destroy(self, self._setup)

    def _declare(self, name: str, default: Any, description: str, constraints: str = '',
                 read_only: bool = False, dynamic: bool = False, value_range: Any = None) -> Any:
        desc = descriptor(description, read_only=read_only, dynamic_typing=dynamic, constraints=constraints,
                          range=value_range)
        try:
            if default is None:  # a string array, unset by default
                return self.declare_parameter(name, Parameter.Type.STRING_ARRAY, desc).value
            return self.declare_parameter(name, default, desc).value
        except Exception as exc:  # rclpy's InvalidParameterTypeException and friends
            raise StartupError(f'parameter {name}: {exc}') from None

    def _setup(self) -> None:
        try:
            default_config = str(default_config_path())
        except FileNotFoundError:
            default_config = ''
        config = self._declare('config', default_config, 'system YAML file (arms, object, motors); read at start only',
                               read_only=True)
        if not config:
            raise StartupError("no system config: set the 'config' parameter to a YAML file")
        try:
            self.system = system = load_system_for(self, config)  # (waits for robot_description if it says so)
        except CoopDynamicsError as exc:
            raise StartupError(f'config: {exc}') from None
        self.config_path = config
        values = {p.name: self._declare(p.name, p.default(system), p.description, p.constraints.replace('N ', f'{system.dof} '),
                                        p.read_only, p.dynamic_typing, p.range) for p in PARAMETERS}
        reference_topic = values.pop('reference_topic')
        self.world_frame = str(values.pop('world_frame'))
        js_topic = str(values.pop('joint_states_topic'))
        controllers = values.pop('effort_controllers')
        if controllers is not None and (len(controllers) != len(system.arms) or not all(controllers)):
            raise StartupError(f'parameter effort_controllers: {list(controllers)!r}: give one controller name per arm '
                               f'({", ".join(a.name for a in system.arms)})')
        js_qos = values.pop('joint_state_qos')
        if js_qos not in JOINT_STATE_QOS_CHOICES:
            raise StartupError(f'parameter joint_state_qos: {js_qos!r}: use one of {", ".join(JOINT_STATE_QOS_CHOICES)}')
        try:
            diagnostics_period = in_range('diagnostics_period', values.pop('diagnostics_period'))
            self._controller = Controller(system)
            self._controller.warm_up()  # every method once now: switching at run time never stalls
            self._settings = validate_settings(self._controller, values)
        except ValueError as exc:
            raise StartupError(f'parameter {exc}') from None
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
        self._last_loop_error = float('nan')
        loop_ws = workspace_for(system)  # the compiled kernel's loop_closure_error, if built
        self._loop_error = loop_ws.loop_error if loop_ws is not None else (lambda q: loop_closure_error(system, q))
        self._task_rows = list(system.task_rows)
        self._wrench6 = [0.0] * 6
        self._arm_bounds = [(sl.start, sl.stop) for sl in system.arm_slices]
        self._diag_prev = (time.monotonic(), [0] * self._r, 0, 0)
        # reference / capacity (tasks, one after the other)
        self._ref_rejected: dict[str, int] = {}
        self._ref_received = 0
        self._ik_running = False
        self._ik_error = ''
        self._capacity_status: DiagnosticStatus | None = None
        self._capacity_cache: tuple[Any, tuple[Any, ...], str] | None = None  # (reference, settings, JSON)
        self._capacity_pending = 0
        self._capacity_busy = 0
        self._refused_queries = 0  # typed capacity queries refused by field
        self._jobs = JobRunner(on_fallback=lambda text: self.get_logger().warn(text))
        clock = self._clock = self.get_clock()
        self._stamps = StampPolicy(self._r, lambda: clock.now().nanoseconds * 1e-9, self._settings.max_stamp_jump)
        self._mismatch_logged = ''

        self.executor_kind = 'single'  # set by main()
        self._kick = Kick()
        self._serial_tail: Future | None = None  # done when the last started task has finished
        self._cmd_msgs = [effort_command_msg(np.zeros(arm.dof)) for arm in arms]
        self._zero_msgs = [effort_command_msg(np.zeros(arm.dof)) for arm in arms]
        command_topics = ([f'{arm.name}/effort_commands' for arm in arms] if controllers is None
                          else [f'{name}/commands' for name in controllers])
        self._cmd_pubs = [self.create_publisher(Float64MultiArray, topic, COMMAND_QOS) for topic in command_topics]
        self._wrench_pub = self.create_publisher(WrenchStamped, 'object/internal_wrench', COMMAND_QOS)
        # published while someone listens: a publish costs 50-80 us here, a third of a message's work,
        # for a volatile topic nobody may read (the count, ~2 us, is read every 10 ms: nodes.listeners)
        self._wrench_listeners = Listeners((self._wrench_pub,), refresh=0.01)
        self._wrench_msg = WrenchStamped()
        self._wrench_msg.header.frame_id = self.world_frame
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', _qos(10))
        js_profile = JOINT_STATE_QOS if js_qos == 'reliable' else SENSOR_DATA_QOS
        # raw: a message's size is checked before it is converted (msg_adapters.joint_state_from_cdr)
        if js_topic:  # one message holds every arm's joints: each arm's mapper takes its own, in turn
            self._js_subs = [self.create_subscription(
                JointState, js_topic, quiet_at_shutdown(self, self._on_all_joint_states), js_profile, raw=True)]
        else:
            self._js_subs = [self.create_subscription(
                JointState, f'{arm.name}/joint_states',
                quiet_at_shutdown(self, lambda raw, k=k: self._on_joint_states(k, raw)), js_profile, raw=True)
                for k, arm in enumerate(arms)]
        self._drain = not js_topic  # False if there is one topic, or this rclpy's queues cannot be read directly
        self.create_subscription(MultiDOFJointTrajectory, reference_topic,  # raw: parsed in the worker
                                 lambda raw: self._serialized(self._on_reference, raw), LATCHED, raw=True)
        service = self.create_service(Trigger, '~/query_capacity', Deferred.marker, qos_profile=SERVICE_QOS)
        defer_responses(service, self._queue_capacity)
        self._typed_capacity = serve_typed_capacity(self, SERVICE_QOS)  # None: Trigger only (logged)
        self._minimal_duration = serve_minimal_duration(self, SERVICE_QOS)  # ~/minimal_duration (retime)
        self.create_timer(diagnostics_period, quiet_at_shutdown(self, self._publish_diagnostics))
        self.create_timer(WATCHDOG_PERIOD, quiet_at_shutdown(self, self._watchdog))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        s = self._settings
        self.get_logger().info(
            f'ready: {system.name} ({self._r} arms, {system.dof} joints, {system.workspace}) from {config}; '
            f'distribution {s.method}, kp {s.kp.tolist()}, kd {s.kd.tolist()}; joint states on '
            f'{", ".join(s.topic_name for s in self._js_subs)}, reference on {reference_topic}; until a '
            f'reference arrives: {"no output" if s.wait_for_reference else "holding the current object pose"}')

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = dict(self._param_values)
        for p in params:
            if p.name in READ_ONLY:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} is read-only at runtime: restart the node to change it')
            if p.name in values:
                if p.type_ == Parameter.Type.NOT_SET:
                    return SetParametersResult(successful=False, reason=f'{p.name} cannot be undeclared')
                values[p.name] = p.value
        try:
            settings = validate_settings(self._controller, values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        old, self._settings, self._param_values = self._settings, settings, values
        self._stamps.max_jump = settings.max_stamp_jump or None
        self._guard.configure(settings.max_torque_ratio)
        if settings.method != old.method or not np.array_equal(settings.kp, old.kp) \
                or not np.array_equal(settings.kd, old.kd):
            self.get_logger().info(f'{", ".join(p.name for p in params)} set: distribution {settings.method}, '
                                   f'kp {settings.kp.tolist()}, kd {settings.kd.tolist()}')
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ control path
    def _on_joint_states(self, k: int, msg: bytes) -> None:
        """Arm ``k``'s message, then what the arms' queues already hold, one per arm in turn (at most
        DRAIN_LIMIT): the EventsExecutor hands over a whole burst of one arm's messages before the
        other's, which would leave most of them unpaired (rclpy_compat.take_queued)."""
        self._on_joint_state(k, msg)
        j, empty, budget = k, 0, DRAIN_LIMIT
        while self._drain and budget > 0 and empty < self._r:
            j = j + 1 if j + 1 < self._r else 0
            try:
                ok, taken = take_queued(self._js_subs[j])
            except InvalidHandle:  # destroyed: shutting down
                return
            if not ok:
                self._drain = False
                self.get_logger().warn(f'joint-state queues cannot be read directly ({taken}); '
                                       'one message per executor callback')
                return
            if taken is None:
                empty += 1
                continue
            empty, budget = 0, budget - 1
            self._on_joint_state(j, taken)

    def _on_all_joint_states(self, raw: bytes) -> None:
        """One message with every arm's joints (joint_states_topic): the set is complete after it."""
        try:
            msg = joint_state_from_cdr(raw)
        except InvalidJointState as exc:
            for k in range(self._r):
                self._sets.arrived(k, time.monotonic(), self._settings.input_timeout)
            self._reject('joint_state.' + exc.field, f'{self._js_subs[0].topic_name}: {exc}')
            return
        for k in range(self._r):
            self._on_joint_state(k, msg)

    def _on_joint_state(self, k: int, msg: bytes | JointState) -> None:
        """Arm ``k``'s joint state (its CDR bytes, or the message of all arms): converted, its stamp checked
        (:class:`~coop_dynamics.control.clock_policy.StampPolicy`: a refused stamp changes nothing), stored."""
        t_start = time.perf_counter()
        sets = self._sets
        if sets.arrived(k, time.monotonic(), self._settings.input_timeout):
            self._stamps.restart(k)  # after a silence the stream may restart its clock
        try:
            if type(msg) is bytes:
                msg = joint_state_from_cdr(msg)
            q, dq, _, stamp = self._mappers[k].convert(msg)
        except InvalidJointState as exc:
            sets.discard(k)
            self._reject('joint_state.' + exc.field, f'{self.system.arms[k].name}: {exc}')
            return
        why = self._stamps.check(k, stamp)
        if why is not None:  # the arm's pending state, its floor and its last stamp stay as they were
            self._reject('joint_state.header.stamp', f'{self.system.arms[k].name}: header.stamp: {why}')
            return
        s = self._settings
        what = sets.store(k, q, dq, stamp, msg.header.stamp, s.pairing_tolerance, s.input_timeout)
        while what == PAIRED:  # (a set taken can leave the next one complete in the queues)
            self._compute(t_start)
            what = sets.next_set(s.pairing_tolerance, s.input_timeout)
        if what != PENDING:
            self._unpaired(what)

    def _unpaired(self, what: str) -> None:
        """States dropped without a set (lagging: no partner within pairing_tolerance can come; stale: more than
        input_timeout apart, refused as such)."""
        sets = self._sets
        if what == STALE:
            self._reject('stale', 'joint states of the arms are more than input_timeout apart (the last set at '
                         f'{sets.time:.9f} s); states dropped, waiting for a consistent set')
        else:
            arms = self.system.arms
            waiting = ', '.join(arms[j].name for j in sets.waiting_for()) or 'the other arms'
            self._warn('pairing', f'joint states dropped unpaired ({", ".join(f"{a.name}: {n}" for a, n in zip(arms, sets.unpaired))} '
                       f'so far) before {waiting} sent one within pairing_tolerance {self._settings.pairing_tolerance:g} s; '
                       'one command per set')

    def _compute(self, t_start: float) -> None:
        """One control step on the paired set (brought to its newest stamp: control.pairing)."""
        sets, s, counters = self._sets, self._settings, self._counters
        t_js = sets.time
        self._stamps.paired(sets.stamps)  # the arms' floors (a single message never moves them)
        q, dq = sets.q, sets.dq
        if self._schedule.accepted is None and s.wait_for_reference:
            counters.waiting += 1
            return
        if s.loop_tolerance > 0.0:
            err = self._last_loop_error = self._loop_error(q)
            if not err <= s.loop_tolerance:
                self._reject('loop_closure', f'the joint states do not close the loop through the object: error '
                             f'{err:.3g} (m, rad) > loop_tolerance {s.loop_tolerance:g} (stamp {t_js:.9f} s)')
                return
        counters.sets += 1
        pos, rot, vel, acc = self._schedule.setpoint(q, t_js)
        t_step = time.perf_counter()
        try:
            out = self._controller.step(q, dq, pos, rot, vel, acc)
        except (CoopDynamicsError, ArithmeticError, np.linalg.LinAlgError) as exc:
            if isinstance(exc, SingularConfigurationError):
                self._last_singular = exc
            self._reject('singular' if isinstance(exc, ArithmeticError) else 'core_error', str(exc))
            return
        t_step = time.perf_counter() - t_step
        tau = out.result.tau
        taul = tau.tolist()  # the checks and messages on Python floats (cheaper than numpy for N ~ 6)
        if not all(map(math.isfinite, taul)):
            self._reject('non_finite_torque', f'the step gave non-finite torques {taul}')
            return
        verdict, out_tau, sat, text = self._guard.check(tau, taul, dq, s.envelope_policy)
        if sat is not self._guard.no_saturation:
            counters.saturated_sets += 1
            counters.saturated_window += 1
        if verdict != PUBLISH:
            if out_tau == 'envelope':
                self._last_saturated = sat
            self._reject(out_tau, text)
            return
        if out_tau is not taul:  # saturated
            tau = np.array(out_tau)
        taul = out_tau
        for msg, pub, (a, b) in zip(self._cmd_msgs, self._cmd_pubs, self._arm_bounds):
            msg.data = array('d', taul[a:b])  # an array('d') is taken as is (a list is checked per item)
            pub.publish(msg)
        iw = out.result.internal_wrench.tolist() if self._wrench_listeners.current()[0] else None
        if iw and all(map(math.isfinite, iw)):
            w6 = self._wrench6
            for row, value in zip(self._task_rows, iw[:self.system.task_dim]):
                w6[row] = value
            wm = self._wrench_msg
            wm.header.stamp = sets.newest_stamp_object()  # the newest state's own stamp
            f, m = wm.wrench.force, wm.wrench.torque
            f.x, f.y, f.z, m.x, m.y, m.z = w6
            self._wrench_pub.publish(wm)
        counters.commands += 1
        self._have_command = True
        self._refusals.commanded(time.monotonic())
        np.copyto(self._last_tau, tau)
        self._q_last = q.copy()
        self._last_out = out
        self._last_saturated = sat
        self._timing.add(time.perf_counter() - t_start, t_step)

    def _reject(self, reason: str, text: str) -> None:
        """Count, warn (throttled) and apply the on_invalid_input policy: never a repeat of a command
        (command_guard.RefusalPolicy: at most one zero set per stretch without a computed command)."""
        self._counters.reject(reason)
        self._warn(reason, f'rejected input ({reason}): {text}')
        s = self._settings
        if self._refusals.refused(time.monotonic(), s.on_invalid_input, s.hold_timeout, s.on_hold_timeout):
            self._publish_zero('hold_last gave up' if s.on_invalid_input == 'hold_last' else 'on_invalid_input zero')

    def _publish_zero(self, why: str) -> None:
        for msg, pub in zip(self._zero_msgs, self._cmd_pubs):
            pub.publish(msg)
        self._counters.policy_publishes += 1
        self._warn('zero.' + why, f'publishing zero torques ({why})')

    def _watchdog(self) -> None:
        """Refresh the stamp bound's clock reading; give up a held command after hold_timeout; report every
        arm silent for more than input_timeout (once per silence)."""
        self._stamps.refresh()
        s = self._settings
        now, timeout, arms = time.monotonic(), s.input_timeout, self.system.arms
        if self._refusals.expired(now, s.on_invalid_input, s.hold_timeout, s.on_hold_timeout):
            self._publish_zero('hold_last gave up')
        for k in self._sets.newly_silent(now, timeout):
            quiet = self._sets.quiet(now, timeout)
            alive = [arms[j].name for j in range(self._r) if not quiet[j]]
            zero = s.on_invalid_input == 'zero' and self._refusals.refused(now, 'zero', s.hold_timeout, s.on_hold_timeout)
            self._warn(f'timeout.{k}', f'{arms[k].name}: no joint state for {now - self._sets.last_arrival[k]:.3f} s '
                       f'(input_timeout {timeout:g} s)' + (f' while {", ".join(alive)} still send' if alive else '')
                       + '; no command until it resumes' + ('; publishing zero torques (on_invalid_input zero)'
                                                            if zero else ''))
            if zero:
                self._publish_zero('on_invalid_input zero')

    @property
    def joint_states_received(self) -> tuple[int, ...]:
        """Joint-state messages taken so far, per arm (config order), valid or not."""
        return tuple(self._sets.received)

    @property
    def commands_published(self) -> int:
        """Command sets published so far (one ``effort_commands`` message per arm each)."""
        return self._counters.commands

    def destroy_node(self) -> None:
        for part in (getattr(self, '_jobs', None), getattr(self, '_typed_capacity', None)):
            if part is not None:
                part.close()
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
            spin_in_bounded_waits(executor, node.executor_kind, node._kick, context=node.context)
        finally:
            shutdown_executor(executor)
        return 0

    return run_node(NODE_NAME, make, spin, setup_errors=(StartupError,), args=args)  # exit 2, as every node


if __name__ == '__main__':
    raise SystemExit(main())
