"""The id_node's /diagnostics: the statuses ``/id_node: inputs``, ``control``, ``clock``, ``reference`` and
``capacity`` (named after the node's fully qualified name, ``hardware_id`` the system: IdNodeTasks._status) assembled from the node's counters (the levels and lines are :mod:`coop_dynamics.control.status`).

Mixed into :class:`coop_dynamics.nodes.id_node.IdNode` (whose ``_setup`` creates the state).
"""

from __future__ import annotations

import time
from typing import Any

from coop_dynamics.control import status as st
from coop_dynamics.control.command_guard import refusing_status
from msg_adapters import diagnostic_array


class IdNodeDiagnostics:
    """The diagnostics timer's callback (a mixin of :class:`rclpy.node.Node`)."""

    system: Any
    _settings: Any
    _status: Any  # IdNodeTasks._status

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        s, c, sets, stamps = self._settings, self._counters, self._sets, self._stamps
        prev_t, prev_rx, prev_cmds, prev_rejected = self._diag_prev
        dt = max(now - prev_t, 1e-9)
        rejected = sum(c.rejected.values())
        self._diag_prev = (now, list(sets.received), c.commands, rejected)
        rates = [(sets.received[k] - prev_rx[k]) / dt for k in range(self._r)]
        inputs = st.inputs_status(
            [a.name for a in self.system.arms], sets, c, s, now, rates, (c.commands - prev_cmds) / dt, stamps.streak
        )
        values: dict[str, Any] = {
            "distribution": s.method,
            "kp": s.kp,
            "kd": s.kd,
            "on_invalid_input": s.on_invalid_input,
            "envelope_policy": s.envelope_policy,
            "loop_tolerance": s.loop_tolerance,
            "loop_closure_error": self._last_loop_error,
            "commands": c.commands,
            "executor": self.executor_kind,
            "hold": self._refusals.status(now, s.on_invalid_input, s.hold_timeout) or "none",
            "hold_give_ups": self._refusals.give_ups,
        }
        if self._last_singular is not None:
            values["singular.last_matrix"] = self._last_singular.what
            values["singular.last_condition"] = self._last_singular.condition_number
        values.update(self._timing.values())
        values["capacity_busy"] = self._tasks.capacity_busy
        values["capacity_refused"] = self._refused_queries
        values["capacity_typed_service"] = self._typed_capacity is not None
        refusing = refusing_status(rejected - prev_rejected, c.commands - prev_cmds, self._counters.recent())
        if refusing and values["hold"] != "none":
            refusing += f"; {values['hold']}"
        control = st.control_status(
            s,
            values,
            self._last_out,
            self._last_tau,
            self._last_saturated,
            self.system.joint_names,
            self.system.stall_torques,
            c.saturated_sets,
            c.saturated_window,
            refusing,
        )
        c.saturated_window = 0
        mismatch = stamps.mismatch
        if mismatch and mismatch != self._mismatch_logged:
            self.get_logger().error(f"clock: {mismatch}")
        self._mismatch_logged = mismatch
        clock = st.clock_status(
            mismatch,
            {f"refused.{k}": n for k, n in stamps.refused.items()}
            | {
                "future_tolerance_s": stamps.tolerance,
                "clock_reads_at_checks": stamps.clock_reads,
                "use_sim_time": bool(self.get_parameter("use_sim_time").value),
            },
        )
        statuses = [
            self._status("inputs", *inputs),
            self._status("control", *control),
            self._status("clock", *clock),
            self._reference_status(),
        ]
        if self._tasks.capacity_status is not None:
            statuses.append(self._tasks.capacity_status)
        self._diag_pub.publish(diagnostic_array(statuses, self.get_clock().now()))
