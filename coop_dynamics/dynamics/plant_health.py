"""Health of a running simulation: step statistics and the energy balance that detects divergence.

The energy balance of the closed chain over a run: the change of its energy ``E = T + V`` equals
the work of the applied torques, ``W = sum tau . (q_{k+1} - q_k)`` (torques held over each step),
up to the integration error. :func:`energy_balance` says whether that error stays within
``tolerance + 1e-3 (|E(t) - E(0)| + sum |tau . dq_step|)`` (the plant node's divergence check).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np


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

    def record_step(self, tau: np.ndarray, dq_step: np.ndarray, elapsed: float) -> None:
        """One step with torques ``tau`` held while the joints moved by ``dq_step`` (wall time ``elapsed``)."""
        dw = float(tau @ dq_step)
        self.work += dw
        self.abs_work += abs(dw)
        self.steps += 1
        self.window_steps += 1
        self.step_time_sum += elapsed
        self.step_time_max = max(self.step_time_max, elapsed)

    def new_window(self, now: float) -> None:
        """Start a new timing window (after each report)."""
        self.step_time_sum = self.step_time_max = 0.0
        self.window_steps = 0
        self.window_wall_start = now

    def values(self, energy0: tuple[float, float], energy: tuple[float, float], dt: float) -> dict[str, Any]:
        """Steps, energies, the energy balance, step times and the real-time factor of this window."""
        wall = max(time.monotonic() - self.window_wall_start, 1e-9)
        (ke, pe), e0 = energy, sum(energy0)
        values: dict[str, Any] = {
            "steps": self.steps,
            "kinetic_energy_J": ke,
            "potential_energy_J": pe,
            "energy_change_J": ke + pe - e0,
            "work_J": self.work,
            "energy_balance_error_J": ke + pe - e0 - self.work,
            "step_time_mean_ms": 1e3 * self.step_time_sum / self.window_steps if self.window_steps else 0.0,
            "step_time_max_ms": 1e3 * self.step_time_max,
            "real_time_factor": self.window_steps * dt / wall,
            "saturated_steps": self.saturated_steps,
            "saturated_joints_last_step": self.saturated_joints,
        }
        for arm, n in self.rejected.items():
            values[f"rejected_commands.{arm}"] = n
        return values


def energy_balance(
    e0: float, energy: float, work: float, abs_work: float, tolerance: float
) -> tuple[bool, float, float, float]:
    """``(ok, balance error, bound, energy change)`` of a run: error = E - E0 - W, J."""
    change = energy - e0
    balance = change - work
    bound = tolerance + 1e-3 * (abs(change) + abs_work)
    return math.isfinite(balance) and abs(balance) <= bound, balance, bound, change


def plant_status(
    stats: PlantStats, sim_time: float, diverged: str | None, overdue: str, finished: bool
) -> tuple[str, str]:
    """Level and line of the plant's /diagnostics: ERROR diverged; WARN commands overdue, rejected or
    saturated; else OK."""
    if diverged:
        return "ERROR", f"diverged: {diverged}"
    if overdue and not finished:
        return "WARN", f"t = {sim_time:.3f} s; {overdue}"
    if any(stats.rejected.values()) or stats.saturated_joints:
        return "WARN", (
            f"t = {sim_time:.3f} s; rejected commands: {sum(stats.rejected.values())}; "
            f"saturated steps: {stats.saturated_steps}"
        )
    return "OK", f"t = {sim_time:.3f} s" + (", finished" if finished else "")
