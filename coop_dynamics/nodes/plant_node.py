"""plant_node: the simulated robot team — integrates the closed-chain forward model.

Subscribes ``/<arm>/effort_commands`` (``std_msgs/Float64MultiArray``, one effort per joint in
the configured order, N m) for every arm of the config, steps
:class:`coop_dynamics.dynamics.simulation.Integrator` (fixed-step RK4 + loop-closure projection) with the
torques held over each step, and publishes after every step:

* ``/<arm>/joint_states`` (``sensor_msgs/JointState``): position (rad), velocity (rad/s) and
  effort = the torque applied over the step that ended at ``header.stamp`` (N m, after
  saturation; zeros in the initial state); ``header.stamp`` = sim time;
* ``/object/state`` (``nav_msgs/Odometry``): pose of the object's centre C in ``world``
  (through arm 1, :func:`coop_dynamics.model.kinematics.object_pose`), twist in ``object``
  (msg_adapters convention: the message holds the body-frame twist);
* ``/clock`` (``rosgraph_msgs/Clock``): sim time ``start_time + k dt``, exact in integer
  nanoseconds;

and ``/diagnostics`` (loop-closure error, energies, energy balance, step time, real-time factor,
rejected commands, saturation) every ``diagnostics_period`` wall seconds and on every event.

Parameters (read once at start; all read-only):
    config (string, ``""`` = the installed paper.yaml): system YAML.
    dt (double, 1e-3): integration step, s (a whole number of nanoseconds).
    rate_factor (double, 1.0): free-running only: sim seconds per wall second; 0 = as fast as
        possible.
    lockstep (bool, false): deterministic mode (see below).
    saturate (bool, false): clip every torque to the motor envelope
        :func:`coop_dynamics.load.envelope.torque_envelope` at the current joint rates.
    initial_positions (double[], unset = the config's): joint angles, rad, config order
        (projected onto the loop closure).
    start_time (double, 0.0): sim time of the initial state, s (stamps are ``start_time + k dt``).
    duration (double, 0.0): sim seconds (from ``start_time``) after which the node stops and
        exits 0; 0 = forever.
    republish_period (double, 0.2): lockstep: wall period at which the initial state is
        published again until the first valid command arrives; 0 = never.
    wait_for_subscribers (int, 0): lockstep: state 0 is held back until every
        ``/<arm>/joint_states`` has at least this many subscriptions and ``/object/state`` and
        ``/clock`` at least one (e.g. 2 = controller + recorder: nobody misses the start of a
        run); 0 = publish at once.
    diagnostics_period (double, 0.5): wall seconds between diagnostics (and energy checks).
    max_joint_speed (double, 1000.0): rad/s; a faster joint means the integration diverged.
    energy_tolerance (double, 1.0): J; divergence when the energy balance error
        ``|E(t) - E(0) - W(t)|`` (W = work of the applied torques, ``sum tau . dq_step``) exceeds
        ``energy_tolerance + 1e-3 (|E(t) - E(0)| + sum |tau . dq_step|)``.

Lockstep protocol (``lockstep: true``):
    1. State k (k = 0, 1, ...) is published: every ``/<arm>/joint_states`` (arms in config
       order), then ``/object/state``, ``/clock`` — all stamped ``t_k = start_time + k dt``.
       Before it is published, every arm's "fresh" flag is cleared.
    2. Each valid ``/<arm>/effort_commands`` received afterwards stores that arm's command and
       sets its flag (a second command for the same arm before the step replaces the first). A
       bad command (wrong length, NaN/Inf) is rejected, counted, logged (throttled) and does
       not set the flag.
    3. When every arm's flag is set, the plant steps once with those commands (held over
       ``[t_k, t_k + dt]``) and goes to 1 with k + 1. Nothing else advances it: with a
       controller that answers each state exactly once per arm the run is deterministic.
    4. Until the first valid command arrives, state 0 is published again every
       ``republish_period`` s, so a controller that starts (or is discovered) late still gets
       a state to answer. Later states are published once. With ``wait_for_subscribers`` > 0
       state 0 is instead held back until the subscribers are there, and published once.
    When ``duration`` is reached the final state is published and the node exits 0.

Free-running (``lockstep: false``): a wall timer steps the integrator so that sim time follows
``rate_factor`` x wall time (each tick catches up for at most 5 ms of wall time, then lets the
commands in) with the last valid command of each arm held (zeros before the first); with
``rate_factor: 0`` it steps as fast as it can.

Executor: rclpy's EventsExecutor (spun in bounded waits), or the SingleThreadedExecutor with
``COOP_PLANT_EXECUTOR=single`` (see :mod:`coop_dynamics.nodes._executors`); /diagnostics
reports which, and whether the compiled kernel runs.

Speed: every system steps in the compiled kernel when it is built (:mod:`coop_dynamics.dynamics.kernel`,
~15 µs per RK4 step of the paper's team, ~60 µs of two 7-joint arms); the messages are built once and refilled (:mod:`msg_adapters.reusable`),
and a topic without subscribers is not published at all.

Divergence (:class:`~coop_dynamics.dynamics.simulation.SimulationDiverged`, a failed loop-closure
projection, a singular mass matrix, a joint faster than ``max_joint_speed``, or the energy
balance check) stops the integration: the invalid state is never published, an error is logged
and ``/diagnostics`` reports ERROR (repeated each period); the node then exits 1 (at once when
``duration`` > 0, else on shutdown).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from coop_dynamics.load.envelope import torque_envelope
from coop_dynamics.dynamics.closed_chain import kinetic_energy, potential_energy
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.model.kinematics import arm_frames, end_effector_jacobian, loop_closure_error
from coop_dynamics.model.system import System
from coop_dynamics.model.config import default_config_path, load_system
from coop_dynamics.nodes._executors import executor_choice, make_executor, shutdown_executor
from coop_dynamics.nodes._startup import run_node, set_up_or_destroy
from coop_dynamics.model.rotations import matrix_to_quaternion
from coop_dynamics.dynamics.simulation import Integrator, SimulationDiverged
from msg_adapters import (
    AdapterError,
    diagnostic_array,
    diagnostic_status,
    effort_from_msg,
    odometry_msg,
)
from msg_adapters.reusable import ClockBuffer, JointStateBuffer, OdometryBuffer

NODE_NAME = "plant_node"
#: environment variable choosing the executor: ``events`` (default) or ``single``
EXECUTOR_ENV = "COOP_PLANT_EXECUTOR"
#: Reliable, volatile, keep-last 10: joint states, commands, object state, clock, diagnostics.
STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
#: The same with a writer history of 1000: a reliable KEEP_LAST writer drops its oldest sample
#: when the history is full, acknowledged or not, so with depth 10 a subscriber whose middleware
#: thread fell 10 steps behind (a recorder or test process on a loaded machine; the plant runs
#: ~1 kHz in lockstep) lost states. Depth is not part of QoS matching: subscribers are unaffected.
PUBLISH_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1000,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
_NS = 1_000_000_000
#: wall seconds a free-running tick may spend stepping before it yields to the executor
_TICK_BUDGET_S = 0.005


class PlantSetupError(CoopDynamicsError):
    """A parameter or the initial state is unusable (the message names it)."""



def sim_time_msg(t_ns: int) -> Time:
    """``builtin_interfaces/Time`` of a sim time given in integer nanoseconds."""
    return Time(sec=int(t_ns // _NS), nanosec=int(t_ns % _NS))


def object_pose_and_twist(system: System, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pose and world-frame twist of the object's centre C through arm 1 (eq. 13).

    The pose is computed exactly as :func:`coop_dynamics.model.kinematics.object_pose`
    (``p_C = p_e + R_e s``, ``R_C = R_e R_grasp``); the twist is ``v_C = v_e + w x s_1`` with
    ``[v_e; w] = J_1 dq_1``. Only arm 1's kinematics are evaluated (no dynamics terms).

    Returns:
        ``(p_C (3,) m, R_C (3, 3), v_C (3,) m/s, w (3,) rad/s)``.
    """
    arm = system.arms[0]
    sl = system.arm_slices[0]
    frames = arm_frames(arm, q[sl])
    s1 = frames.ee_rotation @ arm.grasp_position
    p_c = frames.ee_position + s1
    r_c = frames.ee_rotation @ arm.grasp_rotation
    twist = end_effector_jacobian(frames) @ dq[sl]
    w = twist[3:]
    return p_c, r_c, twist[:3] + np.cross(w, s1), w


@dataclass
class PlantStats:
    """Counters and timing of a run (what /diagnostics reports)."""

    steps: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    saturated_steps: int = 0
    saturated_joints: int = 0  # in the last step
    step_time_sum: float = 0.0  # wall s spent in Integrator.step since the last report
    step_time_max: float = 0.0
    window_steps: int = 0
    window_wall_start: float = 0.0
    work: float = 0.0  # J, sum tau . (q_{k+1} - q_k)
    abs_work: float = 0.0  # J, sum |tau . (q_{k+1} - q_k)|


class PlantNode(Node):
    """``plant_node``: parameters, the integrator, the command subscriptions and the publishers.

    Args:
        keep_history: keep ``(t, q, dq, tau)`` of every published state in :attr:`history`
            (the in-process demo uses it; the executable does not).
        hold_start: lockstep: publish nothing until :meth:`release` is called (in-process
            users that check their own subscriptions first).
        **kwargs: passed to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``, ``context``).

    Raises:
        PlantSetupError / ConfigError / LoopClosureError: bad parameters or initial state.
    """

    def __init__(self, *, keep_history: bool = False, hold_start: bool = False, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        set_up_or_destroy(self, self._setup, keep_history, hold_start)

    def _setup(self, keep_history: bool, hold_start: bool) -> None:
        ro = {"read_only": True}
        config = self._param("config", "", "system YAML ('' = the installed config/paper.yaml)", **ro)
        dt = float(self._param("dt", 1e-3, "integration step, s", **ro))
        rate_factor = float(self._param("rate_factor", 1.0, "free-running: sim s per wall s; 0 = as fast as possible", **ro))
        self.lockstep = bool(self._param("lockstep", False, "step only when every arm sent a new command", **ro))
        self.saturate = bool(self._param("saturate", False, "clip torques to the motor torque-speed envelope", **ro))
        try:
            q0 = self.declare_parameter(
                "initial_positions", Parameter.Type.DOUBLE_ARRAY,
                ParameterDescriptor(description="joint angles at t = 0, rad, config order (unset = the config's)",
                                    read_only=True)).value
        except Exception as exc:  # e.g. integers given: [1, 2, ...]
            raise PlantSetupError(f"parameter initial_positions: {exc} (give floats, e.g. [1.0, 0.5, ...])") from None
        start_time = float(self._param("start_time", 0.0, "sim time of the initial state, s", **ro))
        duration = float(self._param("duration", 0.0, "sim s after which the node exits 0; 0 = forever", **ro))
        republish = float(self._param("republish_period", 0.2, "lockstep: wall s between republications of state 0", **ro))
        self.wait_for_subscribers = int(self._param(
            "wait_for_subscribers", 0, "lockstep: hold state 0 back until every joint-state topic has this many "
            "subscriptions", **ro))
        diag_period = float(self._param("diagnostics_period", 0.5, "wall s between diagnostics", **ro))
        self.max_joint_speed = float(self._param("max_joint_speed", 1000.0, "rad/s beyond which the run diverged", **ro))
        self.energy_tolerance = float(self._param("energy_tolerance", 1.0, "J, energy balance tolerance", **ro))

        for name, value, ok in (("dt", dt, dt > 0), ("rate_factor", rate_factor, rate_factor >= 0),
                                ("duration", duration, duration >= 0), ("start_time", start_time, start_time >= 0),
                                ("republish_period", republish, republish >= 0),
                                ("wait_for_subscribers", self.wait_for_subscribers, self.wait_for_subscribers >= 0),
                                ("diagnostics_period", diag_period, diag_period > 0),
                                ("max_joint_speed", self.max_joint_speed, self.max_joint_speed > 0),
                                ("energy_tolerance", self.energy_tolerance, self.energy_tolerance > 0)):
            if not (math.isfinite(value) and ok):
                raise PlantSetupError(f"parameter {name}: {value!r} is out of range")
        self.dt_ns = int(round(dt * _NS))
        if self.dt_ns <= 0 or abs(self.dt_ns - dt * _NS) > 1e-3:
            raise PlantSetupError(f"parameter dt: {dt!r} s is not a whole number of nanoseconds")
        self.start_ns = int(round(start_time * _NS))
        self.dt = dt
        self.rate_factor = rate_factor
        self.final_step = int(round(duration / dt)) if duration > 0 else None

        self.system = load_system(config or default_config_path())
        system = self.system
        if q0 is None or len(q0) == 0:
            q0 = system.initial_positions
        q0 = np.array(q0, dtype=float)
        if q0.shape != (system.dof,) or not np.all(np.isfinite(q0)):
            raise PlantSetupError(
                f"parameter initial_positions: expected {system.dof} finite joint angles (rad), got {q0.tolist()}")
        self.integrator = Integrator(system, q0, system.initial_velocities, dt)

        self.arm_names = [arm.name for arm in system.arms]
        self.arm_dofs = [arm.dof for arm in system.arms]
        self.arm_joint_names = [list(arm.joint_names) for arm in system.arms]
        self.commands = [np.zeros(n) for n in self.arm_dofs]  # last valid command per arm
        self._torque: np.ndarray | None = None  # their concatenation, see _commanded_torque
        self._arm_slices = system.arm_slices
        self.fresh = [False] * len(system.arms)
        self.got_first_command = False
        self.applied = np.zeros(system.dof)  # torque held over the step that ended at the current state
        self.k = 0
        self.finished = False
        self.diverged: str | None = None
        self.exit_code = 0
        self.history: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] | None = [] if keep_history else None
        self.stats = PlantStats(rejected={a: 0 for a in self.arm_names}, window_wall_start=time.monotonic())
        self._energy0 = self._energy(self.integrator.q, self.integrator.dq)
        self._last_energy: tuple[float, float] = self._energy0
        self._wall_start: float | None = None
        self.executor_kind = "single"  # set by main(): "events" or "single"
        self._sim_ns_at_wall_start = 0

        group = MutuallyExclusiveCallbackGroup()  # every callback of the plant runs alone
        self.group = group
        self.joint_pubs = [self.create_publisher(JointState, f"/{a}/joint_states", PUBLISH_QOS) for a in self.arm_names]
        self.object_pub = self.create_publisher(Odometry, "/object/state", PUBLISH_QOS)
        self.clock_pub = self.create_publisher(Clock, "/clock", PUBLISH_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STREAM_QOS)
        # messages built once and refilled per step (msg_adapters.reusable); subscription counts
        # read from the rcl handles directly (rclpy's wrapper adds ~3 µs of locking per call,
        # not needed here: the publishers live as long as the node and one thread publishes)
        self._subscription_counts = [pub.handle.get_subscription_count
                                     for pub in (*self.joint_pubs, self.object_pub, self.clock_pub)]
        self._joint_out = [JointStateBuffer(names) for names in self.arm_joint_names]
        self._clock_out = ClockBuffer()
        self._odometry_out = OdometryBuffer("world", "object") if self.integrator.kernel is not None else None
        self.command_subs = [
            self.create_subscription(Float64MultiArray, f"/{a}/effort_commands",
                                     self._command_callback(i), STREAM_QOS, callback_group=group)
            for i, a in enumerate(self.arm_names)
        ]
        self.create_timer(diag_period, self._diagnostics_tick, callback_group=group)
        self._republish_timer = None
        self._step_timer = None
        self._wait_timer = None
        self.released = not (self.lockstep and (self.wait_for_subscribers > 0 or hold_start))  # state 0 may go out
        if self.lockstep:
            # republishing state 0 is for controllers that join late; with a start that waits
            # for the subscribers it could only make a slow controller answer state 0 twice
            if republish > 0 and self.released:
                self._republish_timer = self.create_timer(republish, self._republish, callback_group=group)
            if not self.released and not hold_start:
                self._wait_timer = self.create_timer(0.02, self._check_subscribers, callback_group=group)
        else:
            period = 1e-4 if rate_factor == 0 else max(min(dt / rate_factor, 0.05), 1e-4)
            self._step_timer = self.create_timer(period, self._free_run_tick, callback_group=group)

        self._remember()
        if self.released:
            self._publish_state()
        mode = "lockstep" if self.lockstep else (
            "free-running as fast as possible" if rate_factor == 0 else f"free-running at {rate_factor:g}x real time")
        self.get_logger().info(
            f"{system.name}: {len(system.arms)} arms, {system.dof} joints, dt = {dt:g} s, {mode}"
            + (", saturating torques" if self.saturate else "")
            + (f", waiting for {self.wait_for_subscribers} subscribers per joint-state topic" if not self.released else "")
            + (f", stopping at t = {(self.start_ns + self.final_step * self.dt_ns) / _NS:g} s"
               if self.final_step is not None else ""))
        if self.final_step == 0:
            self._finish()

    # ------------------------------------------------------------------ parameters
    def _param(self, name: str, default: Any, description: str, read_only: bool = False) -> Any:
        """Declare a parameter; a number parameter takes ints and floats alike (1 or 1.0)."""
        number = isinstance(default, (int, float)) and not isinstance(default, bool)
        try:
            value = self.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=read_only, dynamic_typing=number)).value
        except Exception as exc:  # rclpy's InvalidParameterTypeException and friends
            raise PlantSetupError(f"parameter {name}: {exc}") from None
        if number:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise PlantSetupError(f"parameter {name}: expected a number, got {value!r}")
            if isinstance(default, int) and (not float(value).is_integer()):
                raise PlantSetupError(f"parameter {name}: expected a whole number, got {value!r}")
        return value

    # ------------------------------------------------------------------ state
    @property
    def sim_time_ns(self) -> int:
        """Sim time of the current state, ns (``start_time + k * dt``)."""
        return self.start_ns + self.k * self.dt_ns

    @property
    def sim_time(self) -> float:
        return self.sim_time_ns / _NS

    def _energy(self, q: np.ndarray, dq: np.ndarray) -> tuple[float, float]:
        """(kinetic, potential) energy, J."""
        return float(kinetic_energy(self.system, q, dq)), float(potential_energy(self.system, q))

    def _publish_state(self) -> None:
        """Publish the current state k on every topic (joint states first, then object, clock).

        A topic nobody subscribes to is skipped (the topics are volatile: the middleware would
        drop the message anyway), so a plant with no listeners only integrates.
        """
        integ = self.integrator
        q, dq = integ.q, integ.dq
        t_ns = self.sim_time_ns
        applied = self.applied
        counts = self._subscription_counts
        for i, sl in enumerate(self._arm_slices):
            if counts[i]():
                self.joint_pubs[i].publish(
                    self._joint_out[i].fill(t_ns, q[sl].tolist(), dq[sl].tolist(), applied[sl].tolist()))
        if counts[-2]():
            if self._odometry_out is not None:
                pos, rot, twist = integ.kernel.object_state(q, dq)  # the compiled kernel, as object_pose_and_twist
                msg = self._odometry_out.fill(t_ns, pos.tolist(), rot.ravel().tolist(), twist.tolist())
            else:
                p, r, v, w = object_pose_and_twist(self.system, q, dq)
                msg = odometry_msg(p, matrix_to_quaternion(r), v, w, "world", "object", stamp=sim_time_msg(t_ns))
            self.object_pub.publish(msg)
        if counts[-1]():
            self.clock_pub.publish(self._clock_out.fill(t_ns))

    def _remember(self) -> None:
        if self.history is not None:
            integ = self.integrator
            self.history.append((self.sim_time, integ.q.copy(), integ.dq.copy(), self.applied.copy()))

    def _step(self, tau: np.ndarray) -> bool:
        """Advance one step with ``tau`` held; publish the new state. False when it diverged."""
        integ = self.integrator
        if self.saturate:
            lo, hi = torque_envelope(self.system, integ.dq)
            clipped = np.clip(tau, lo, hi)
            n_sat = int(np.count_nonzero(clipped != tau))
            self.stats.saturated_joints = n_sat
            if n_sat:
                self.stats.saturated_steps += 1
            tau = clipped
        q_before = integ.q
        t0 = time.perf_counter()
        try:
            integ.step(tau)
        except (SimulationDiverged, CoopDynamicsError, np.linalg.LinAlgError, FloatingPointError) as exc:
            self._diverge(f"integration failed at t = {self.sim_time + self.dt:.6f} s: {exc}")
            return False
        elapsed = time.perf_counter() - t0
        speed = max(abs(v) for v in integ.dq.tolist())
        if not speed <= self.max_joint_speed:
            self._diverge(f"joint speed {speed:.4g} rad/s exceeds max_joint_speed at t = {self.sim_time + self.dt:.6f} s")
            return False
        st = self.stats
        dw = float(tau @ (integ.q - q_before))
        st.work += dw
        st.abs_work += abs(dw)
        st.steps += 1
        st.window_steps += 1
        st.step_time_sum += elapsed
        st.step_time_max = max(st.step_time_max, elapsed)
        self.k += 1
        self.applied = tau if tau is self._torque else np.array(tau, dtype=float)  # never changed in place
        self.fresh = [False] * len(self.fresh)
        self._remember()
        self._publish_state()
        if self.final_step is not None and self.k >= self.final_step:
            self._finish()
        return True

    def _commanded_torque(self) -> np.ndarray:
        """The last valid command of every arm, stacked (rebuilt only after a new command)."""
        if self._torque is None:
            self._torque = np.concatenate(self.commands)
        return self._torque

    # ------------------------------------------------------------------ callbacks
    def _command_callback(self, i: int):
        arm = self.arm_names[i]
        n = self.arm_dofs[i]
        logger = self.get_logger().get_child(arm)  # throttled per arm

        def callback(msg: Float64MultiArray) -> None:
            try:
                cmd = effort_from_msg(msg, n)
            except AdapterError as exc:
                self.stats.rejected[arm] += 1
                logger.warning(
                    f"rejected effort command for {arm} ({self.stats.rejected[arm]} so far): {exc}; "
                    "holding the last valid command", throttle_duration_sec=1.0)
                return
            self.commands[i] = cmd
            self._torque = None
            self.got_first_command = True
            if not self.lockstep or self.finished or self.diverged or not self.released:
                return
            self.fresh[i] = True
            if all(self.fresh):
                self._step(self._commanded_torque())

        return callback

    def subscribers_ready(self, n: int) -> bool:
        """Every ``/<arm>/joint_states`` has ``n`` subscriptions, ``/object/state`` and ``/clock`` one."""
        return (all(pub.get_subscription_count() >= n for pub in self.joint_pubs)
                and self.object_pub.get_subscription_count() >= min(n, 1)
                and self.clock_pub.get_subscription_count() >= min(n, 1))

    def release(self) -> None:
        """Publish state 0 now and start the lockstep protocol (if it was held back)."""
        if self.released:
            return
        self.released = True
        if self._wait_timer is not None:
            self._wait_timer.cancel()
        self._publish_state()

    def _check_subscribers(self) -> None:
        if self.subscribers_ready(self.wait_for_subscribers):
            self.release()

    def _republish(self) -> None:
        if not self.released:
            return
        if self.got_first_command or self.finished or self.diverged:
            if self._republish_timer is not None:
                self._republish_timer.cancel()
            return
        self._publish_state()

    def _free_run_tick(self) -> None:
        if self.finished or self.diverged:
            return
        now = time.monotonic()
        if self._wall_start is None:
            self._wall_start = now
            self._sim_ns_at_wall_start = self.sim_time_ns
        # step until sim time has caught up (rate_factor 0: without end), for at most
        # _TICK_BUDGET_S of wall time, then let the executor deliver commands and timers
        deadline = now + _TICK_BUDGET_S
        target_ns = (math.inf if self.rate_factor == 0 else
                     self._sim_ns_at_wall_start + (now - self._wall_start) * self.rate_factor * _NS)
        while not (self.finished or self.diverged) and self.sim_time_ns + self.dt_ns <= target_ns:
            if not self._step(self._commanded_torque()):
                break
            if time.monotonic() >= deadline:
                break

    def _diagnostics_tick(self) -> None:
        if not self.diverged and not self.finished:
            self._check_energy()
        self.publish_diagnostics()

    # ------------------------------------------------------------------ health
    def _check_energy(self) -> None:
        integ = self.integrator
        try:
            ke, pe = self._energy(integ.q, integ.dq)
        except (CoopDynamicsError, np.linalg.LinAlgError) as exc:
            self._diverge(f"energy evaluation failed at t = {self.sim_time:.6f} s: {exc}")
            return
        self._last_energy = (ke, pe)
        e0 = sum(self._energy0)
        change = ke + pe - e0
        balance = change - self.stats.work
        bound = self.energy_tolerance + 1e-3 * (abs(change) + self.stats.abs_work)
        if not (math.isfinite(balance) and abs(balance) <= bound):
            self._diverge(f"energy balance error {balance:.4g} J exceeds {bound:.4g} J at t = {self.sim_time:.6f} s "
                          f"(energy change {change:.4g} J, work of the torques {self.stats.work:.4g} J)")

    def _diverge(self, reason: str) -> None:
        self.diverged = reason
        self.exit_code = 1
        self.get_logger().error(f"simulation stopped: {reason}")
        if self._step_timer is not None:
            self._step_timer.cancel()
        self.publish_diagnostics()
        if self.final_step is not None:
            self.finished = True

    def _finish(self) -> None:
        self.finished = True
        if self._step_timer is not None:
            self._step_timer.cancel()
        self._check_energy()
        self.publish_diagnostics()
        self.get_logger().info(
            f"reached t = {self.sim_time:g} s after {self.stats.steps} steps"
            + (f"; diverged: {self.diverged}" if self.diverged else ""))

    def diagnostic_values(self) -> dict[str, Any]:
        """The values reported on /diagnostics (also handy in-process)."""
        st = self.stats
        now = time.monotonic()
        wall = max(now - st.window_wall_start, 1e-9)
        ke, pe = self._last_energy
        e0 = sum(self._energy0)
        values: dict[str, Any] = {
            "sim_time_s": self.sim_time,
            "steps": st.steps,
            "dt_s": self.dt,
            "mode": "lockstep" if self.lockstep else "free_running",
            "executor": self.executor_kind,
            "compiled_kernel": self.integrator.compiled,
            "waiting_for_commands": bool(self.lockstep and not all(self.fresh)),
            "loop_closure_error": loop_closure_error(self.system, self.integrator.q),
            "kinetic_energy_J": ke,
            "potential_energy_J": pe,
            "energy_change_J": ke + pe - e0,
            "work_J": st.work,
            "energy_balance_error_J": ke + pe - e0 - st.work,
            "step_time_mean_ms": 1e3 * st.step_time_sum / st.window_steps if st.window_steps else 0.0,
            "step_time_max_ms": 1e3 * st.step_time_max,
            "real_time_factor": st.window_steps * self.dt / wall,
            "saturate": self.saturate,
            "saturated_steps": st.saturated_steps,
            "saturated_joints_last_step": st.saturated_joints,
        }
        for arm, n in st.rejected.items():
            values[f"rejected_commands.{arm}"] = n
        return values

    def publish_diagnostics(self) -> None:
        """Publish one DiagnosticArray (stamp = sim time) and start a new timing window."""
        values = self.diagnostic_values()
        st = self.stats
        if self.diverged:
            level, message = "ERROR", f"diverged: {self.diverged}"
        elif any(st.rejected.values()) or st.saturated_joints:
            level, message = "WARN", (
                f"t = {self.sim_time:.3f} s; rejected commands: {sum(st.rejected.values())}; "
                f"saturated steps: {st.saturated_steps}")
        else:
            level, message = "OK", f"t = {self.sim_time:.3f} s" + (", finished" if self.finished else "")
        status = diagnostic_status(f"{NODE_NAME}: simulation", level, message, values, hardware_id=self.system.name)
        self.diag_pub.publish(diagnostic_array([status], stamp=sim_time_msg(self.sim_time_ns)))
        st.step_time_sum = 0.0
        st.step_time_max = 0.0
        st.window_steps = 0
        st.window_wall_start = time.monotonic()

    def flush(self, timeout_s: float = 2.0) -> None:
        """Wait (bounded) until reliable subscribers acknowledged everything published."""
        for pub in (*self.joint_pubs, self.object_pub, self.clock_pub, self.diag_pub):
            if pub.get_subscription_count():
                pub.wait_for_all_acked(Duration(seconds=timeout_s))


def main(args: list[str] | None = None) -> int:
    """Run the plant until ``duration`` (exit 0), divergence (exit 1) or SIGINT/SIGTERM.

    Exit codes: 0 done or interrupted, 1 diverged, 2 bad parameters, config or ROS arguments (one
    line on stderr).
    """
    choice: list[str] = []

    def make() -> PlantNode:
        choice.append(executor_choice(EXECUTOR_ENV))
        return PlantNode()

    def spin(node: PlantNode) -> int:
        executor, node.executor_kind = make_executor(node, choice[0])
        try:
            # bounded waits (the EventsExecutor's spin() busy-waits in rclpy 7.1.6)
            while not node.finished:
                executor.spin_once(timeout_sec=0.1)
            node.flush()
            return node.exit_code
        finally:
            shutdown_executor(executor)

    return run_node(NODE_NAME, make, spin, setup_errors=(CoopDynamicsError, ValueError, FileNotFoundError), args=args)


if __name__ == "__main__":
    sys.exit(main())
