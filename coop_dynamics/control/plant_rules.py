"""The simulated plant's command and stepping rules, ROS-free (plant_node wires them to its topics and timers).

- the commands: the last valid one of every arm, stacked;
- the lockstep gate: a step is due once every arm has sent a command since the last step;
- the watchdog: which arms' commands are overdue, and what a silent arm then gets (its motors shorted,
  ``brake``, or ``zero``);
- the torque a step applies: the commands, saturated to the motors' torque-speed envelope when asked;
- one step: the torque held (saturated when asked), the integration, and when the run diverged (the step
  failed, or a joint is faster than ``max_joint_speed``);
- how far a free-running tick steps: sim time follows wall time times ``rate_factor`` (0: as fast as possible).

The parameters these rules read are :mod:`coop_dynamics.control.plant_settings`; the step statistics and the
energy balance :mod:`coop_dynamics.dynamics.plant_health`.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from coop_dynamics.dynamics.plant_health import PlantStats
from coop_dynamics.dynamics.simulation import Integrator, SimulationDiverged
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.load.envelope import torque_envelope
from coop_dynamics.model.system import System

_NS = 1_000_000_000


class CommandSet:
    """The last valid command of every arm (zeros before the first) and their stack, rebuilt only after a new
    command, so the stack a step holds is never changed in place (:meth:`holds` tells it from another torque)."""

    def __init__(self, dofs: list[int]) -> None:
        self.commands = [np.zeros(n) for n in dofs]
        self._torque: np.ndarray | None = None

    def set(self, arm: int, command: np.ndarray) -> None:
        self.commands[arm] = command
        self._torque = None

    def torque(self) -> np.ndarray:
        if self._torque is None:
            self._torque = np.concatenate(self.commands)
        return self._torque

    def holds(self, tau: np.ndarray) -> bool:
        """``tau`` is the current stack (not a copy or a clipped torque)."""
        return tau is self._torque


class LockstepGate:
    """Which arms sent a command since the last step; the step is due when all have."""

    def __init__(self, arms: int) -> None:
        self.fresh = [False] * arms

    def arrived(self, arm: int) -> bool:
        """Arm ``arm`` sent a command; True when every arm has (the step is due)."""
        self.fresh[arm] = True
        return all(self.fresh)

    def reset(self) -> None:
        """A step was taken (or the run resumed): wait for every arm again."""
        self.fresh = [False] * len(self.fresh)

    def missing(self) -> list[int]:
        """The arms the step waits for."""
        return [k for k, fresh in enumerate(self.fresh) if not fresh]

    @property
    def waiting(self) -> bool:
        return not all(self.fresh)


def state0_unanswered(k: int, released: bool, stopped: bool) -> bool:
    """Lockstep: state 0 is out and no step followed (an arm has not answered it), so it may go out again: the
    one rule of both republications (every ``republish_period``; once ``command_timeout`` passed without one)."""
    return released and k == 0 and not stopped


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


def timeout_torque(system: System, tau: np.ndarray, dq: np.ndarray, overdue: list[int], action: str) -> np.ndarray:
    """``tau`` with the overdue arms' torques replaced: ``zero``, or ``brake`` (:func:`brake_torque`)."""
    if not overdue:
        return tau
    tau = tau.copy()
    for k in overdue:
        sl = system.arm_slices[k]
        tau[sl] = 0.0 if action == "zero" else brake_torque(system.stall_torques[sl], system.no_load_speeds[sl], dq[sl])
    return tau


def saturated(system: System, tau: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, int]:
    """``tau`` clipped to the torque-speed envelope at ``dq``, and how many joints were clipped."""
    lo, hi = torque_envelope(system, dq)
    clipped = np.clip(tau, lo, hi)
    return clipped, int(np.count_nonzero(clipped != tau))


def catch_up_target_ns(rate_factor: float, sim_ns_at_start: int, wall_start: float, now: float) -> float:
    """Free-running: the sim time (ns) the plant may step up to at wall time ``now`` (inf for ``rate_factor`` 0)."""
    return math.inf if rate_factor == 0 else sim_ns_at_start + (now - wall_start) * rate_factor * _NS


def take_step(
    integ: Integrator,
    tau: np.ndarray,
    stats: PlantStats,
    max_joint_speed: float,
    saturate_to: System | None,
    t_next: float,
) -> tuple[np.ndarray, str | None]:
    """Advance ``integ`` one step with ``tau`` held (clipped to ``saturate_to``'s envelope if given), recording it
    in ``stats``. Returns the torque held and None, or the reason the run diverged (the state is then unusable)."""
    if saturate_to is not None:
        tau, n_sat = saturated(saturate_to, tau, integ.dq)
        stats.saturated_joints = n_sat
        stats.saturated_steps += bool(n_sat)
    q_before = integ.q
    t0 = time.perf_counter()
    try:
        integ.step(tau)
    except (SimulationDiverged, CoopDynamicsError, np.linalg.LinAlgError, FloatingPointError) as exc:
        return tau, f"integration failed at t = {t_next:.6f} s: {exc}"
    elapsed = time.perf_counter() - t0
    speed = integ.max_speed()  # from the compiled step when it ran
    if not speed <= max_joint_speed:
        return tau, f"joint speed {speed:.4g} rad/s exceeds max_joint_speed at t = {t_next:.6f} s"
    stats.record_step(tau, integ.q - q_before, elapsed)
    return tau, None
