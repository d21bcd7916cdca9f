"""The plant node's health: diagnostics, the energy balance check, divergence and the end of a run (a mixin of
PlantNode, whose configure creates the state; the statistics and balance are ROS-free:
:mod:`coop_dynamics.dynamics.plant_health`)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from rclpy.duration import Duration

from coop_dynamics.control.plant_rules import state0_unanswered
from coop_dynamics.dynamics.closed_chain import kinetic_energy, potential_energy
from coop_dynamics.dynamics.plant_health import energy_balance, plant_status
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.model.kinematics import loop_closure_error
from msg_adapters import diagnostic_array, diagnostic_status

NODE_NAME = "plant_node"
_NS = 1_000_000_000


def sim_time_msg(t_ns: int) -> Any:
    """``builtin_interfaces/Time`` of a sim time given in integer nanoseconds."""
    from builtin_interfaces.msg import Time

    return Time(sec=int(t_ns // _NS), nanosec=int(t_ns % _NS))


class PlantNodeHealth:
    """The diagnostics timer, energy checks, divergence and finish of :class:`~coop_dynamics.nodes.plant_node.PlantNode`."""

    system: Any
    integrator: Any
    stats: Any
    watchdog: Any

    def _energy(self, q: np.ndarray, dq: np.ndarray) -> tuple[float, float]:
        """(kinetic, potential) energy, J."""
        return float(kinetic_energy(self.system, q, dq)), float(potential_energy(self.system, q))

    def _diagnostics_tick(self) -> None:
        if not self.diverged and not self.finished:
            self._check_energy()
            now = time.monotonic()
            timeout = self.watchdog.timeout
            if (
                self.lockstep
                and self.released
                and self.got_first_command
                and timeout > 0
                and now - self._last_step_wall > timeout
            ):
                self._report_overdue(
                    self.gate.missing(), now, f"lockstep waits in state {self.k}", since=self._last_step_wall
                )
            if (
                self.lockstep
                and state0_unanswered(self.k, self.released, False)
                and self._republish_timer is None
                and timeout > 0
                and now - self._released_wall > timeout
            ):
                # an answer to state 0 can be lost (the controller's publisher not yet matched to this plant;
                # seen once in CI: the team froze in state 0). A controller slower than command_timeout would
                # answer state 0 twice, its later commands one state late: for a lost answer the only way on.
                missing = ", ".join(self.arm_names[k] for k in self.gate.missing())
                self.state0_republished += 1
                self.get_logger().warning(
                    f"lockstep: no command from {missing} {now - self._released_wall:.2f} s "
                    "after state 0 went out: publishing state 0 again",
                    throttle_duration_sec=5.0,
                )
                self._publish_state()
        self.publish_diagnostics()

    def _report_overdue(self, arms: list[int], now: float, doing: str, since: float | None = None) -> None:
        """Log (throttled) and remember for /diagnostics which arms' commands are overdue."""
        ages = self.watchdog.ages(now)
        text = ", ".join(f"{self.arm_names[k]} ({(now - since) if since is not None else ages[k]:.2f} s)" for k in arms)
        self.command_timeout_text = f"no command from {text}: {doing}"
        self.get_logger().warning(self.command_timeout_text, throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ health
    def _check_energy(self) -> None:
        integ = self.integrator
        try:
            ke, pe = self._energy(integ.q, integ.dq)
        except (CoopDynamicsError, np.linalg.LinAlgError) as exc:
            self._diverge(f"energy evaluation failed at t = {self.sim_time:.6f} s: {exc}")
            return
        self._last_energy = (ke, pe)
        ok, balance, bound, change = energy_balance(
            sum(self._energy0), ke + pe, self.stats.work, self.stats.abs_work, self.energy_tolerance
        )
        if not ok:
            self._diverge(
                f"energy balance error {balance:.4g} J exceeds {bound:.4g} J at t = {self.sim_time:.6f} s "
                f"(energy change {change:.4g} J, work of the torques {self.stats.work:.4g} J)"
            )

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
            + (f"; diverged: {self.diverged}" if self.diverged else "")
        )

    def diagnostic_values(self) -> dict[str, Any]:
        """The values reported on /diagnostics (also handy in-process)."""
        values = self.stats.values(self._energy0, self._last_energy, self.dt)
        values.update(
            {
                "sim_time_s": self.sim_time,
                "dt_s": self.dt,
                "mode": "lockstep" if self.lockstep else "free_running",
                "executor": self.executor_kind,
                "compiled_kernel": self.integrator.compiled,
                "waiting_for_commands": bool(self.lockstep and self.gate.waiting),
                "loop_closure_error": loop_closure_error(self.system, self.integrator.q),
                "saturate": self.saturate,
                "command_timeout_s": self.watchdog.timeout,
                "on_command_timeout": self.on_command_timeout,
                "state0_republished": self.state0_republished,
            }
        )
        values.update(self.watchdog.values(self.arm_names, time.monotonic()))
        return values

    def publish_diagnostics(self) -> None:
        """Publish one DiagnosticArray (stamp = sim time) and start a new timing window."""
        values = self.diagnostic_values()
        st = self.stats
        level, message = plant_status(st, self.sim_time, self.diverged, self.command_timeout_text, self.finished)
        self.command_timeout_text = ""
        # named after the node's fully qualified name (two teams never clash), hardware_id the system
        status = diagnostic_status(
            f"{self.get_fully_qualified_name()}: simulation", level, message, values, hardware_id=self.system.name
        )
        self.diag_pub.publish(diagnostic_array([status], stamp=sim_time_msg(self.sim_time_ns)))
        st.new_window(time.monotonic())

    def flush(self, timeout_s: float = 2.0) -> None:
        """Wait (bounded) until reliable subscribers acknowledged everything published."""
        for pub in (*self.joint_pubs, self.object_pub, self.clock_pub, self.diag_pub):
            if pub.get_subscription_count():
                pub.wait_for_all_acked(Duration(seconds=timeout_s))
