"""plant_node: the simulated robot team — integrates the closed-chain forward model.

Subscribes ``/<arm>/effort_commands``, steps :class:`coop_dynamics.dynamics.simulation.Integrator`
(fixed-step RK4 + loop-closure projection) with the torques held over each step, and publishes
``/<arm>/joint_states``, ``/object/state``, ``/clock`` after every step and ``/diagnostics``.
Free-running or lockstep (one step per complete command set). Parameters, topics, the lockstep
protocol and divergence handling: ``docs/plant_node.md``. ROS glue only: step statistics and the
energy balance are :mod:`coop_dynamics.dynamics.plant_health`, the messages :mod:`msg_adapters`.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from coop_dynamics.load.envelope import torque_envelope
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.dynamics.plant_health import CommandWatchdog, PlantStats, brake_torque
from coop_dynamics.dynamics.plant_settings import PLANT_PARAMETERS, PlantParameter, plant_parameter_problem
from coop_dynamics.model.kinematics import object_pose_and_twist
from coop_dynamics.model.config import default_config_path
from coop_dynamics.nodes.listeners import Listeners
from coop_dynamics.nodes.managed import ManagedNode, ManagedStartupError
from coop_dynamics.nodes.plant_node_health import NODE_NAME, PlantNodeHealth, sim_time_msg
from coop_dynamics.nodes.rclpy_compat import executor_choice, make_executor, quiet_at_shutdown, shutdown_executor
from coop_dynamics.nodes._startup import run_node
from coop_dynamics.nodes.descriptors import descriptor
from coop_dynamics.nodes.qos import PUBLISH_QOS, STREAM_QOS, overridable
from coop_dynamics.nodes.robot_description import load_system_for
from coop_dynamics.model.rotations import matrix_to_quaternion
from coop_dynamics.dynamics.simulation import Integrator, SimulationDiverged
from msg_adapters import AdapterError, effort_from_msg, odometry_msg
from msg_adapters.reusable import ClockBuffer, JointStateBuffer, OdometryBuffer

#: environment variable choosing the executor: ``events`` (default) or ``single``
EXECUTOR_ENV = "COOP_PLANT_EXECUTOR"
_NS = 1_000_000_000
#: wall seconds a free-running tick may spend stepping before it yields to the executor
_TICK_BUDGET_S = 0.005


class PlantSetupError(CoopDynamicsError):
    """A parameter or the initial state is unusable (the message names it)."""


class PlantNode(PlantNodeHealth, ManagedNode):
    """``plant_node``, a managed node (``docs/lifecycle.md``): configure reads the parameters and builds the system
    and the integrator (compiled kernel), activate starts the simulation (state 0 goes out, or the stepping timer),
    deactivate pauses it where it is (no step, no state, no /clock), cleanup drops it (the next configure starts
    from the initial state). ``autostart`` (default): the constructor configures and activates.

    Args:
        keep_history: keep ``(t, q, dq, tau)`` of every published state in :attr:`history`
            (the in-process demo uses it; the executable does not).
        hold_start: lockstep: publish nothing until :meth:`release` (in-process users checking subscriptions first).
        **kwargs: passed to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``, ``context``).

    Raises:
        PlantSetupError / ConfigError / LoopClosureError: bad parameters or initial state.
    """

    def __init__(self, *, keep_history: bool = False, hold_start: bool = False, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._keep_history, self._hold_start = keep_history, hold_start
        self.executor_kind = "single"  # set by main(): "events" or "single"
        self.finished, self.exit_code = False, 0
        self._mode_timers: list[Any] = []
        self.start()

    def _configure(self) -> None:
        keep_history, hold_start = self._keep_history, self._hold_start
        values = {p.name: self._param(p) for p in PLANT_PARAMETERS}
        try:
            q0 = self.declare_parameter("initial_positions", Parameter.Type.DOUBLE_ARRAY, descriptor(
                "joint angles at t = 0, rad, config order (unset = the config's)", read_only=True)).value
        except Exception as exc:  # e.g. integers given: [1, 2, ...]
            raise PlantSetupError(f"parameter initial_positions: {exc} (give floats, e.g. [1.0, 0.5, ...])") from None
        problem = plant_parameter_problem(values)
        if problem:
            raise PlantSetupError(problem)
        config, dt, rate_factor = values["config"], float(values["dt"]), float(values["rate_factor"])
        self.lockstep, self.saturate = bool(values["lockstep"]), bool(values["saturate"])
        start_time, duration = float(values["start_time"]), float(values["duration"])
        republish, diag_period = float(values["republish_period"]), float(values["diagnostics_period"])
        self.wait_for_subscribers = int(values["wait_for_subscribers"])
        self.max_joint_speed, self.energy_tolerance = float(values["max_joint_speed"]), float(values["energy_tolerance"])
        command_timeout, self.on_command_timeout = float(values["command_timeout"]), str(values["on_command_timeout"])
        self.dt_ns = int(round(dt * _NS))
        if self.dt_ns <= 0 or abs(self.dt_ns - dt * _NS) > 1e-3:
            raise PlantSetupError(f"parameter dt: {dt!r} s is not a whole number of nanoseconds")
        self.start_ns = int(round(start_time * _NS))
        self.dt = dt
        self.rate_factor = rate_factor
        self.final_step = int(round(duration / dt)) if duration > 0 else None

        self.system = load_system_for(self, str(config or default_config_path()))  # or from robot_description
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
        self.watchdog = CommandWatchdog(len(system.arms), command_timeout)
        self.command_timeout_text = ""  # the last overdue report since the last /diagnostics
        self._last_step_wall = time.monotonic()
        self._released_wall = self._last_step_wall  # when state 0 went out (release)
        self.state0_republished = 0  # lockstep: state 0 sent again, no answer to it within command_timeout
        self._energy0 = self._energy(self.integrator.q, self.integrator.dq)
        self._last_energy: tuple[float, float] = self._energy0
        self._wall_start: float | None = None
        self._sim_ns_at_wall_start = 0

        group = MutuallyExclusiveCallbackGroup()  # every callback of the plant runs alone
        self.group = group
        self.joint_pubs = [overridable(self, "publisher", JointState, f"{a}/joint_states", PUBLISH_QOS)
                           for a in self.arm_names]
        self.object_pub = self.create_publisher(Odometry, "object/state", PUBLISH_QOS)
        self.clock_pub = self.create_publisher(Clock, "/clock", PUBLISH_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STREAM_QOS)
        # messages built once and refilled per step (msg_adapters.reusable); subscription counts
        # read from the rcl handles directly (rclpy's wrapper adds ~3 µs of locking per call,
        # not needed here: the publishers live as long as the node and one thread publishes)
        self._listeners = Listeners((*self.joint_pubs, self.object_pub, self.clock_pub), refresh=0.01)
        self._joint_out = [JointStateBuffer(names) for names in self.arm_joint_names]
        self._clock_out = ClockBuffer()
        self._odometry_out = OdometryBuffer("world", "object") if self.integrator.kernel is not None else None
        self.command_subs = [
            overridable(self, "subscription", Float64MultiArray, f"{a}/effort_commands", STREAM_QOS,
                        quiet_at_shutdown(self, self._command_callback(i)), callback_group=group)
            for i, a in enumerate(self.arm_names)
        ]
        self.create_timer(diag_period, quiet_at_shutdown(self, self._diagnostics_tick), callback_group=group)
        self._republish_timer = self._step_timer = self._wait_timer = None
        self._republish_period, self._step_period = republish, (1e-4 if rate_factor == 0 else max(min(dt / rate_factor, 0.05), 1e-4))
        self.released = not (self.lockstep and (self.wait_for_subscribers > 0 or hold_start))  # state 0 may go out
        self._remember()
        mode = "lockstep" if self.lockstep else (
            "free-running as fast as possible" if rate_factor == 0 else f"free-running at {rate_factor:g}x real time")
        self.get_logger().info(
            f"{system.name}: {len(system.arms)} arms, {system.dof} joints, dt = {dt:g} s, {mode}"
            + (", saturating torques" if self.saturate else "")
            + (f", waiting for {self.wait_for_subscribers} subscribers per joint-state topic" if not self.released else "")
            + (f", stopping at t = {(self.start_ns + self.final_step * self.dt_ns) / _NS:g} s"
               if self.final_step is not None else ""))

    def _activate(self) -> None:
        """Start (or resume) the run: the mode's timers; the current state goes out (state 0 once released)."""
        timer = lambda period, cb: self.create_timer(period, quiet_at_shutdown(self, cb), callback_group=self.group)  # noqa: E731
        if self.lockstep:
            # republishing state 0 is for controllers that join late; with a start that waits
            # for the subscribers it could only make a slow controller answer state 0 twice
            if self._republish_period > 0 and self.released and self.k == 0:
                self._republish_timer = timer(self._republish_period, self._republish_state0)
            if not self.released and not self._hold_start:
                self._wait_timer = timer(0.02, self._check_subscribers)
        else:
            self._wall_start = None  # sim time follows wall time from now on
            self._step_timer = timer(self._step_period, self._free_run_tick)
        self._mode_timers = [t for t in (self._republish_timer, self._wait_timer, self._step_timer) if t is not None]
        self.fresh = [False] * len(self.fresh)
        self._last_step_wall = self._released_wall = time.monotonic()
        if self.released and not self.finished and (self.lockstep or self.k == 0):  # (lockstep: state k answered again)
            self._publish_state()
        if self.final_step == 0 and not self.finished:
            self._finish()

    def _deactivate(self) -> None:
        """Pause: the mode's timers go (no step, no state); the state and the commands stay."""
        for t in self._mode_timers:
            self.destroy_timer(t)
        self._mode_timers = []
        self._republish_timer = self._step_timer = self._wait_timer = None

    # ------------------------------------------------------------------ parameters
    def _param(self, p: PlantParameter) -> Any:
        """Declare a table entry, read-only; a number parameter takes ints and floats alike (1 or 1.0)."""
        name, default = p.name, p.default
        number = isinstance(default, (int, float)) and not isinstance(default, bool)
        try:
            value = self.declare_parameter(name, default, descriptor(
                p.description, read_only=True, dynamic_typing=number, range=p.range)).value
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

    def _publish_state(self) -> None:
        """Publish the current state k on every topic (joint states first, then object, clock).

        A topic nobody subscribes to is skipped (volatile: it would be dropped), so a plant with
        no listeners only integrates; the counts are read every 10 ms (nodes.listeners)."""
        integ = self.integrator
        q, dq = integ.q, integ.dq
        t_ns = self.sim_time_ns
        applied = self.applied
        counts = self._listeners.current()
        for i, sl in enumerate(self._arm_slices):
            if counts[i]:
                self.joint_pubs[i].publish(
                    self._joint_out[i].fill(t_ns, q[sl].tolist(), dq[sl].tolist(), applied[sl].tolist()))
        if counts[-2]:
            if self._odometry_out is not None:
                pos, rot, twist = integ.object_state()  # the compiled kernel's, as object_pose_and_twist
                msg = self._odometry_out.fill(t_ns, pos.tolist(), rot.ravel().tolist(), twist.tolist())
            else:
                p, r, v, w = object_pose_and_twist(self.system, q, dq)
                msg = odometry_msg(p, matrix_to_quaternion(r), v, w, "world", "object", stamp=sim_time_msg(t_ns))
            self.object_pub.publish(msg)
        if counts[-1]:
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
        speed = integ.max_speed()  # from the compiled step when it ran
        if not speed <= self.max_joint_speed:
            self._diverge(f"joint speed {speed:.4g} rad/s exceeds max_joint_speed at t = {self.sim_time + self.dt:.6f} s")
            return False
        self.stats.record_step(tau, integ.q - q_before, elapsed)
        self._last_step_wall = time.monotonic()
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
            self.watchdog.commanded(i, time.monotonic())
            if not self.lockstep or self.finished or self.diverged or not self.released or not self.active:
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
        self._released_wall = time.monotonic()
        if self._wait_timer is not None:
            self._wait_timer.cancel()
        self._listeners.expire()  # the subscribers just counted get state 0
        self._publish_state()

    def _check_subscribers(self) -> None:
        if self.subscribers_ready(self.wait_for_subscribers):
            self.release()

    def _republish_state0(self) -> None:
        # state 0 again until every arm answered it (one arm's first command alone froze the team: issue 25)
        if self.released and (self.k > 0 or self.finished or self.diverged):
            self._republish_timer.cancel()  # type: ignore[union-attr]
        elif self.released:
            self.state0_republished += self.got_first_command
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
        overdue = self.watchdog.overdue(now)
        if overdue:
            self._report_overdue(overdue, now, "applying " + self.on_command_timeout)
        while not (self.finished or self.diverged) and self.sim_time_ns + self.dt_ns <= target_ns:
            tau = self._commanded_torque()
            if overdue:  # the silent arms' motors are shorted (brake) or off (zero)
                tau = tau.copy()
                system, dq = self.system, self.integrator.dq
                for k in overdue:
                    sl = self._arm_slices[k]
                    tau[sl] = 0.0 if self.on_command_timeout == "zero" else \
                        brake_torque(system.stall_torques[sl], system.no_load_speeds[sl], dq[sl])
            if not self._step(tau):
                break
            if time.monotonic() >= deadline:
                break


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
            while not node.finished and not node.finalized and node.context.ok():  # (SIGINT shuts the context)
                executor.spin_once(timeout_sec=0.1)
            if node.configured:  # (after the shutdown transition nothing is left to flush)
                node.flush()
            return node.exit_code
        finally:
            shutdown_executor(executor)

    return run_node(NODE_NAME, make, spin, setup_errors=(CoopDynamicsError, ValueError, FileNotFoundError,
                                                         ManagedStartupError), args=args)


if __name__ == "__main__":
    sys.exit(main())
