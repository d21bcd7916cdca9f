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
            "steps": self.steps, "kinetic_energy_J": ke, "potential_energy_J": pe, "energy_change_J": ke + pe - e0,
            "work_J": self.work, "energy_balance_error_J": ke + pe - e0 - self.work,
            "step_time_mean_ms": 1e3 * self.step_time_sum / self.window_steps if self.window_steps else 0.0,
            "step_time_max_ms": 1e3 * self.step_time_max, "real_time_factor": self.window_steps * dt / wall,
            "saturated_steps": self.saturated_steps, "saturated_joints_last_step": self.saturated_joints,
        }
        for arm, n in self.rejected.items():
            values[f"rejected_commands.{arm}"] = n
        return values


def energy_balance(e0: float, energy: float, work: float, abs_work: float,
                   tolerance: float) -> tuple[bool, float, float, float]:
    """``(ok, balance error, bound, energy change)`` of a run: error = E - E0 - W, J."""
    change = energy - e0
    balance = change - work
    bound = tolerance + 1e-3 * (abs(change) + abs_work)
    return math.isfinite(balance) and abs(balance) <= bound, balance, bound, change


#: what a plant applies to an arm whose commands stopped
TIMEOUT_ACTIONS = ("brake", "zero")


def brake_torque(stall_torques: np.ndarray, no_load_speeds: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """The torque of a short-circuited motor: pure back-EMF damping ``-(tau_s / w_s) dq`` (the slope of
    the torque-speed envelope, eq. 36), never more than the stall torque."""
    return np.clip(-(stall_torques / no_load_speeds) * dq, -stall_torques, stall_torques)


class CommandWatchdog:
    """When each arm's last valid command arrived (wall clock), and which arms are overdue.

    Nothing is overdue before the first command of any arm (a plant waits for its controller);
    ``timeout`` 0 switches the watchdog off.
    """

    def __init__(self, arms: int, timeout: float) -> None:
        self.timeout = float(timeout)
        self.last = [None] * arms  # type: list[float | None]
        self.started: float | None = None
        self.timeouts = [0] * arms  # overdue episodes per arm
        self._overdue = [False] * arms

    def commanded(self, arm: int, now: float) -> None:
        self.last[arm] = now
        self._overdue[arm] = False
        if self.started is None:
            self.started = now

    def overdue(self, now: float) -> list[int]:
        """Arms without a command for more than ``timeout`` (counting each episode once)."""
        if self.timeout <= 0 or self.started is None:
            return []
        out = []
        for k, t in enumerate(self.last):
            if now - (self.started if t is None else t) > self.timeout:
                if not self._overdue[k]:
                    self._overdue[k] = True
                    self.timeouts[k] += 1
                out.append(k)
        return out

    def ages(self, now: float) -> list[float]:
        """Seconds since each arm's last command (inf before its first)."""
        return [float("inf") if t is None else now - t for t in self.last]

    def values(self, names: list[str], now: float) -> dict[str, Any]:
        """``<arm>.command_age_s`` and ``<arm>.command_timeouts`` for /diagnostics."""
        out: dict[str, Any] = {}
        for name, age, n in zip(names, self.ages(now), self.timeouts):
            out[f"{name}.command_age_s"] = age
            out[f"{name}.command_timeouts"] = n
        return out


def plant_status(stats: PlantStats, sim_time: float, diverged: str | None, overdue: str,
                 finished: bool) -> tuple[str, str]:
    """Level and line of the plant's /diagnostics: ERROR diverged; WARN commands overdue, rejected or
    saturated; else OK."""
    if diverged:
        return "ERROR", f"diverged: {diverged}"
    if overdue and not finished:
        return "WARN", f"t = {sim_time:.3f} s; {overdue}"
    if any(stats.rejected.values()) or stats.saturated_joints:
        return "WARN", (f"t = {sim_time:.3f} s; rejected commands: {sum(stats.rejected.values())}; "
                        f"saturated steps: {stats.saturated_steps}")
    return "OK", f"t = {sim_time:.3f} s" + (", finished" if finished else "")
