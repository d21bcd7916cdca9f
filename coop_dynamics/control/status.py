"""What the id_node reports: compute-time percentiles, throttled warnings, and its /diagnostics statuses.

Each status is ``(level, text, values)`` (``OK``/``WARN``/``ERROR``, one line, key-value pairs);
the node turns them into ``diagnostic_msgs/DiagnosticStatus``. No ROS here.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import numpy as np

from coop_dynamics.control.pairing import JointStateSets
from coop_dynamics.control.settings import Settings

Status = tuple[str, str, dict[str, Any]]

#: compute times kept for the p50/p99 on /diagnostics
TIMING_WINDOW = 2000
#: joint states of one arm refused in a row for their stamps that put ``inputs`` at ERROR
STAMP_STREAK_ERROR = 10


class TimingWindow:
    """The last :data:`TIMING_WINDOW` compute times of the control path (whole callback and the step)."""

    def __init__(self, size: int = TIMING_WINDOW) -> None:
        self.size = size
        self.total = np.zeros(size)
        self.step = np.zeros(size)
        self.count = 0

    def add(self, total_s: float, step_s: float) -> None:
        i = self.count % self.size
        self.total[i] = total_s
        self.step[i] = step_s
        self.count += 1

    def values(self) -> dict[str, float]:
        """``compute_us.*`` (whole callback) and ``step_us.*`` (the controller step), microseconds."""
        n = min(self.count, self.size)
        if not n:
            return {}
        last = (self.count - 1) % self.size
        times, steps = self.total[:n] * 1e6, self.step[:n] * 1e6
        return {
            "compute_us.last": float(times[last]),
            "compute_us.p50": float(np.percentile(times, 50)),
            "compute_us.p99": float(np.percentile(times, 99)),
            "compute_us.max": float(times.max()),
            "step_us.p50": float(np.percentile(steps, 50)),
            "step_us.p99": float(np.percentile(steps, 99)),
            "timing_window": n,
        }


class WarnThrottle:
    """At most one line per second per key; the lines held back are counted into the next one."""

    def __init__(self, log: Callable[[str], None], period: float = 1.0) -> None:
        self._log, self._period = log, period
        self._last: dict[str, tuple[float, int]] = {}  # key -> (time of the last line, lines held back)

    def __call__(self, key: str, text: str) -> bool:
        """Log ``text`` unless ``key`` logged within the period; True if it was logged."""
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last[0] < self._period:
            self._last[key] = (last[0], last[1] + 1)
            return False
        self._last[key] = (now, 0)
        more = f" [{last[1]} more since the last such line]" if last is not None and last[1] else ""
        self._log(text + more)
        return True


class InputCounters:
    """Counts of the control path: sets, commands, rejections by reason."""

    def __init__(self) -> None:
        self.sets = 0  # sets computed
        self.waiting = 0  # sets that arrived before a reference (wait_for_reference)
        self.commands = 0  # command sets published
        self.policy_publishes = 0  # sets published by on_invalid_input
        self.saturated_sets = 0  # computed sets outside the motor envelope (any policy)
        self.saturated_window = 0  # ... since the last /diagnostics report
        self.rejected: dict[str, int] = {}
        self._recent: dict[str, None] = {}

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self._recent[reason] = None

    def recent(self) -> list[str]:
        """The reasons of the rejections since the last call (in first-seen order)."""
        out, self._recent = list(self._recent), {}
        return out


def inputs_status(
    names: Sequence[str],
    sets: JointStateSets,
    counters: InputCounters,
    settings: Settings,
    now: float,
    rates: Sequence[float],
    command_rate: float,
    stamp_streak: Sequence[int],
) -> Status:
    """``id_node: inputs``: per-arm rates, ages, timeouts, unpaired states; rejections by reason
    (``stamp_streak``: per arm, states refused in a row for their stamps)."""
    values: dict[str, Any] = {}
    stale = []
    for k, (name, age) in enumerate(zip(names, sets.ages(now))):
        values[f"{name}.rate_hz"] = rates[k]
        values[f"{name}.received"] = sets.received[k]
        values[f"{name}.age_s"] = age
        values[f"{name}.input_timeouts"] = sets.timeouts[k]
        values[f"{name}.unpaired"] = sets.unpaired[k]
        values[f"{name}.stamp_interval_s"] = sets.interval[k]  # the pairing's lower bound of its interval
        values[f"{name}.stamp_refusals_in_a_row"] = stamp_streak[k]
        if age > settings.input_timeout:
            stale.append(name)
    values["sets_computed"] = counters.sets
    values["sets_shifted"] = sets.shifted_sets  # paired states moved to the newest stamp (q + dq dt)
    values["max_shift_s"] = sets.max_shift
    values["sets_waiting_for_reference"] = counters.waiting
    values["command_rate_hz"] = command_rate
    values["commands"] = counters.commands
    values["policy_publishes"] = counters.policy_publishes
    rejected = dict(counters.rejected)
    values["rejected"] = sum(rejected.values())
    for key, count in sorted(rejected.items()):
        values[f"rejected.{key}"] = count
    streaks = [f"{name} ({n})" for name, n in zip(names, stamp_streak) if n >= STAMP_STREAK_ERROR]
    if streaks:
        return (
            "ERROR",
            f"joint states refused in a row for their stamps: {', '.join(streaks)}; no command "
            "from them (a clock that went backwards or jumped?)",
            values,
        )
    if stale:
        return (
            "WARN",
            f"stale input from {', '.join(stale)} (older than input_timeout {settings.input_timeout:g} s)",
            values,
        )
    if rejected:
        return "OK", f"{sum(rejected.values())} inputs rejected so far", values
    return "OK", "all inputs fresh", values


def control_status(
    settings: Settings,
    values: dict[str, Any],
    out: Any,
    last_tau: np.ndarray,
    saturated: np.ndarray,
    joint_names: Sequence[str],
    stall: np.ndarray,
    saturated_sets: int,
    saturated_window: int = 0,
    refusing: str = "",
) -> Status:
    """``id_node: control``: the last step's errors, conditioning, torques and envelope.

    ``values`` holds what the node adds (settings, counters, timing); ``out`` is the last
    :meth:`Controller.step` output (None before the first). While any set since the last report
    (``saturated_window``) was outside the motor envelope, not only the last one: ERROR under
    ``envelope_policy: report`` (such a command went to the motors as computed), WARN under
    ``saturate`` and ``refuse`` (it was clipped or not sent). ERROR while every input since the last
    report was refused (``refusing``: the line saying so, :func:`~coop_dynamics.control.command_guard.refusing_status`).
    """
    values["refusing"] = refusing or "no"
    if out is None:
        return ("ERROR", refusing, values) if refusing else ("OK", "no command computed yet", values)
    err = out.error
    values["jacobian_condition"] = out.jacobian_condition
    values["tracking_error"] = err
    values["position_error_m"] = float(np.linalg.norm(err[:3]))
    values["rotation_error_rad"] = float(np.linalg.norm(err[3:]))
    values["tau"] = last_tau
    values["internal_wrench"] = out.result.internal_wrench
    names = [j for j, flag in zip(joint_names, saturated) if flag]
    values["saturated_joints"] = ", ".join(names) if names else "none"
    values["saturated_commands"] = saturated_sets
    values["saturated_commands_since_last_report"] = saturated_window
    values["max_torque_ratio"] = float(np.max(np.abs(last_tau) / stall))
    if refusing:
        return "ERROR", refusing, values
    done = {"report": " (published as computed)", "saturate": " (saturated)", "refuse": " (refused)"}[
        settings.envelope_policy
    ]
    level = "ERROR" if settings.envelope_policy == "report" else "WARN"
    if names:
        return level, f"torque outside the motor envelope at {', '.join(names)}{done}", values
    if saturated_window:
        return level, f"{saturated_window} command sets outside the motor envelope since the last report{done}", values
    if out.jacobian_condition > settings.max_condition / 100.0:
        return "WARN", f"near a singularity (Jacobian condition {out.jacobian_condition:.3g})", values
    return "OK", f"{settings.method}, position error {values['position_error_m']:.3g} m", values


def clock_status(mismatch: str, values: dict[str, Any]) -> Status:
    """``id_node: clock``: ERROR while the joint-state stamps and the node's clock have different time
    bases (:attr:`~coop_dynamics.control.clock_policy.StampPolicy.mismatch`)."""
    if mismatch:
        return "ERROR", mismatch, values
    return "OK", "joint-state stamps on the node's clock (or none yet)", values


def capacity_status(report: dict[str, Any], method: str, payload: str) -> tuple[str, str]:
    """Level and line of ``id_node: capacity`` for a capacity report."""
    cap = report.get("capacity_kg")
    if report.get("feasible") and cap is not None:
        return "OK", (
            f"{cap:.6g} kg ({method}, payload {payload}), limited by "
            f"{report.get('limiting_joint')} at t = {report.get('limiting_time_s')} s"
        )
    if report.get("feasible"):
        return "OK", f"unbounded ({method}): {report.get('reason', '')}"
    return "WARN", f"no feasible payload ({method}): {report.get('reason', '')}"
