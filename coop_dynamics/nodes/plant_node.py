"""plant_node: the simulated robot team — integrates the closed-chain forward model.

Subscribes ``/<arm>/effort_commands``, steps :class:`coop_dynamics.dynamics.simulation.Integrator`
(fixed-step RK4 + loop-closure projection) with the torques held over each step, and publishes
``/<arm>/joint_states``, ``/object/state``, ``/clock`` after every step and ``/diagnostics``.
Free-running or lockstep (one step per complete command set). Parameters, topics, the lockstep
protocol and divergence handling: ``docs/plant_node.md``. ROS glue only: the settings are
:mod:`coop_dynamics.control.plant_settings`, the step, lockstep, watchdog and state-0 rules
:mod:`coop_dynamics.control.plant_rules`, the step statistics and the energy balance
:mod:`coop_dynamics.dynamics.plant_health`, the messages :mod:`msg_adapters`.
"""

from __future__ import annotations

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

from coop_dynamics.control import plant_rules as rules
from coop_dynamics.control.plant_settings import PLANT_PARAMETERS, PlantSetupError, initial_positions, plant_settings
from coop_dynamics.dynamics.plant_health import PlantStats
from coop_dynamics.dynamics.simulation import Integrator
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.model.config import default_config_path
from coop_dynamics.nodes._startup import run_node
from coop_dynamics.nodes.descriptors import declare_table, descriptor
from coop_dynamics.nodes.managed import ManagedNode, ManagedStartupError
from coop_dynamics.nodes.plant_node_health import NODE_NAME, PlantNodeHealth
from coop_dynamics.nodes.plant_state_output import PlantStateOutput
from coop_dynamics.nodes.qos import PUBLISH_QOS, STREAM_QOS, overridable
from coop_dynamics.nodes.rclpy_compat import (
    Kick,
    executor_choice,
    make_executor,
    quiet_at_shutdown,
    shutdown_executor,
    spin_in_bounded_waits,
)
from coop_dynamics.nodes.robot_description import load_system_for
from msg_adapters import AdapterError, effort_from_msg

#: environment variable choosing the executor: ``events`` (default) or ``single``
EXECUTOR_ENV = "COOP_PLANT_EXECUTOR"
_NS = 1_000_000_000
#: wall seconds a free-running tick may spend stepping before it yields to the executor
_TICK_BUDGET_S = 0.005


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
        values = declare_table(self, PLANT_PARAMETERS, error=PlantSetupError, any_number=True)
        try:
            q0 = self.declare_parameter(
                "initial_positions",
                Parameter.Type.DOUBLE_ARRAY,
                descriptor("joint angles at t = 0, rad, config order (unset = the config's)", read_only=True),
            ).value
        except Exception as exc:  # e.g. integers given: [1, 2, ...]
            raise PlantSetupError(f"parameter initial_positions: {exc} (give floats, e.g. [1.0, 0.5, ...])") from None
        self.settings = st = plant_settings(values)
        config, dt, rate_factor = st.config, st.dt, st.rate_factor
        self.lockstep, self.saturate, self.wait_for_subscribers = st.lockstep, st.saturate, st.wait_for_subscribers
        self.max_joint_speed, self.energy_tolerance = st.max_joint_speed, st.energy_tolerance
        self.on_command_timeout = st.on_command_timeout
        self.dt_ns, self.start_ns, self.dt, self.rate_factor = st.dt_ns, st.start_ns, dt, rate_factor
        self.final_step = st.final_step

        self.system = load_system_for(self, str(config or default_config_path()))  # or from robot_description
        system = self.system
        self.integrator = Integrator(system, initial_positions(system, q0), system.initial_velocities, dt)

        self.arm_names = [arm.name for arm in system.arms]
        self.arm_dofs = [arm.dof for arm in system.arms]
        self.commands = rules.CommandSet(self.arm_dofs)  # the last valid command per arm
        self.gate = rules.LockstepGate(len(system.arms))  # which arms answered the current state
        self.got_first_command = False
        self.applied = np.zeros(system.dof)  # torque held over the step that ended at the current state
        self.k = 0
        self.finished = False
        self.diverged: str | None = None
        self.exit_code = 0
        self.history: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] | None = [] if keep_history else None
        self.stats = PlantStats(rejected={a: 0 for a in self.arm_names}, window_wall_start=time.monotonic())
        self.watchdog = rules.CommandWatchdog(len(system.arms), st.command_timeout)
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
        self.joint_pubs = [
            overridable(self, "publisher", JointState, f"{a}/joint_states", PUBLISH_QOS) for a in self.arm_names
        ]
        self.object_pub = self.create_publisher(Odometry, "object/state", PUBLISH_QOS)
        self.clock_pub = self.create_publisher(Clock, "/clock", PUBLISH_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STREAM_QOS)
        # messages built once and refilled per step; subscription counts read from the rcl handles directly
        self._output = PlantStateOutput(system, self.integrator, self.joint_pubs, self.object_pub, self.clock_pub)
        self.command_subs = [
            overridable(
                self,
                "subscription",
                Float64MultiArray,
                f"{a}/effort_commands",
                STREAM_QOS,
                quiet_at_shutdown(self, self._command_callback(i)),
                callback_group=group,
            )
            for i, a in enumerate(self.arm_names)
        ]
        self.create_timer(st.diagnostics_period, quiet_at_shutdown(self, self._diagnostics_tick), callback_group=group)
        self._republish_timer = self._step_timer = self._wait_timer = None
        self._republish_period, self._step_period = st.republish_period, st.step_period
        self.released = not (self.lockstep and (self.wait_for_subscribers > 0 or hold_start))  # state 0 may go out
        self._remember()
        self.get_logger().info(
            f"{system.name}: {len(system.arms)} arms, {system.dof} joints, {st.describe()}"
            + (
                f"; waiting for {self.wait_for_subscribers} subscribers per joint-state topic"
                if not self.released
                else ""
            )
        )

    def _activate(self) -> None:
        """Start (or resume) the run: the mode's timers; the current state goes out (state 0 once released)."""
        timer = lambda period, cb: self.mode_timer(period, cb, callback_group=self.group)  # noqa: E731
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
        self.gate.reset()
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

    # ------------------------------------------------------------------ state
    @property
    def sim_time_ns(self) -> int:
        """Sim time of the current state, ns (``start_time + k * dt``)."""
        return self.start_ns + self.k * self.dt_ns

    @property
    def sim_time(self) -> float:
        return self.sim_time_ns / _NS

    def _publish_state(self) -> None:
        """Publish the current state k on every topic someone listens to (:class:`PlantStateOutput`)."""
        self._output.publish(self.sim_time_ns, self.applied)

    def _remember(self) -> None:
        if self.history is not None:
            integ = self.integrator
            self.history.append((self.sim_time, integ.q.copy(), integ.dq.copy(), self.applied.copy()))

    def _step(self, tau: np.ndarray) -> bool:
        """Advance one step with ``tau`` held; publish the new state. False when it diverged."""
        saturate_to, t_next = (self.system if self.saturate else None), self.sim_time + self.dt
        tau, diverged = rules.take_step(self.integrator, tau, self.stats, self.max_joint_speed, saturate_to, t_next)
        if diverged:
            self._diverge(diverged)
            return False
        self._last_step_wall = time.monotonic()
        self.k += 1
        self.applied = tau if self.commands.holds(tau) else np.array(tau, dtype=float)  # never changed in place
        self.gate.reset()
        self._remember()
        self._publish_state()
        if self.final_step is not None and self.k >= self.final_step:
            self._finish()
        return True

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
                    "holding the last valid command",
                    throttle_duration_sec=1.0,
                )
                return
            self.commands.set(i, cmd)
            self.got_first_command = True
            self.watchdog.commanded(i, time.monotonic())
            if not self.lockstep or self.finished or self.diverged or not self.released or not self.active:
                return
            if self.gate.arrived(i):
                self._step(self.commands.torque())

        return callback

    def subscribers_ready(self, n: int) -> bool:
        """Every ``/<arm>/joint_states`` has ``n`` subscriptions, ``/object/state`` and ``/clock`` one."""
        return (
            all(pub.get_subscription_count() >= n for pub in self.joint_pubs)
            and self.object_pub.get_subscription_count() >= min(n, 1)
            and self.clock_pub.get_subscription_count() >= min(n, 1)
        )

    def release(self) -> None:
        """Publish state 0 now and start the lockstep protocol (if it was held back)."""
        if self.released:
            return
        self.released = True
        self._released_wall = time.monotonic()
        if self._wait_timer is not None:
            self._wait_timer.cancel()
        self._output.listeners.expire()  # the subscribers just counted get state 0
        self._publish_state()

    def _check_subscribers(self) -> None:
        if self.subscribers_ready(self.wait_for_subscribers):
            self.release()

    def _republish_state0(self) -> None:
        # state 0 again until every arm answered it (one arm's first command alone froze the team: issue 25)
        if self.released and not rules.state0_unanswered(self.k, self.released, self.finished or bool(self.diverged)):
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
        target_ns = rules.catch_up_target_ns(self.rate_factor, self._sim_ns_at_wall_start, self._wall_start, now)
        overdue = self.watchdog.overdue(now)
        if overdue:
            self._report_overdue(overdue, now, "applying " + self.on_command_timeout)
        while not (self.finished or self.diverged) and self.sim_time_ns + self.dt_ns <= target_ns:
            # the silent arms' motors are shorted (brake) or off (zero)
            tau = rules.timeout_torque(
                self.system, self.commands.torque(), self.integrator.dq, overdue, self.on_command_timeout
            )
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
            # bounded waits (the EventsExecutor's spin() busy-waits in rclpy 7.1.6); SIGINT shuts the context
            spin_in_bounded_waits(
                executor,
                node.executor_kind,
                Kick(),
                period=0.1,
                context=node.context,
                until=lambda: node.finished or node.finalized,
            )
            if node.configured:  # (after the shutdown transition nothing is left to flush)
                node.flush()
            return node.exit_code
        finally:
            shutdown_executor(executor)

    return run_node(
        NODE_NAME,
        make,
        spin,
        setup_errors=(CoopDynamicsError, ValueError, FileNotFoundError, ManagedStartupError),
        args=args,
    )


if __name__ == "__main__":
    sys.exit(main())
