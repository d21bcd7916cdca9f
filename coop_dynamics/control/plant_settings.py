"""The plant node's parameters: one table (name, default, description, range), its check and the settings of a
run it gives (:class:`PlantSettings`: the step in whole nanoseconds, the last step, the initial positions).

No ROS: the node declares every entry (read-only: read once at start; a range becomes the descriptor's
FloatingPointRange / IntegerRange, :mod:`coop_dynamics.nodes.descriptors`) and hands the values here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from coop_dynamics.control.plant_rules import TIMEOUT_ACTIONS
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.model.ranges import Range
from coop_dynamics.model.system import System

_NS = 1_000_000_000


class PlantSetupError(CoopDynamicsError):
    """A parameter or the initial state is unusable (the message names it)."""


@dataclass(frozen=True)
class PlantParameter:
    name: str
    default: Any
    description: str
    range: Range | None = None  # numbers: the descriptor's FloatingPointRange / IntegerRange


#: s: the longest period or timeout a plant parameter takes (an hour)
MAX_PERIOD = 3600.0

PLANT_PARAMETERS: tuple[PlantParameter, ...] = (
    PlantParameter("config", "", "system YAML ('' = the installed config/paper.yaml)"),
    PlantParameter("dt", 1e-3, "integration step, s (a whole number of nanoseconds)", Range(1e-9, 1.0)),
    PlantParameter("rate_factor", 1.0, "free-running: sim s per wall s; 0 = as fast as possible", Range(0.0, 1e6)),
    PlantParameter("lockstep", False, "step only when every arm sent a new command"),
    PlantParameter("saturate", False, "clip torques to the motor torque-speed envelope"),
    PlantParameter("start_time", 0.0, "sim time of the initial state, s", Range(0.0, 1e9)),
    PlantParameter("duration", 0.0, "sim s after which the node exits 0; 0 = forever", Range(0.0, 1e9)),
    PlantParameter(
        "republish_period",
        0.2,
        "lockstep: wall s between republications of state 0 until every arm answered it; 0 = never",
        Range(0.0, MAX_PERIOD),
    ),
    PlantParameter(
        "wait_for_subscribers",
        0,
        "lockstep: hold state 0 back until every joint-state topic has this many subscriptions (0 = publish at once)",
        Range(0, 1000, 1, integer=True),
    ),
    PlantParameter(
        "diagnostics_period", 0.5, "wall s between diagnostics (and energy checks)", Range(1e-3, MAX_PERIOD)
    ),
    PlantParameter("max_joint_speed", 1000.0, "rad/s beyond which the run diverged", Range(1e-3, 1e15)),
    PlantParameter(
        "energy_tolerance", 1.0, "J, energy balance tolerance (plus 1e-3 of the energy turnover)", Range(1e-9, 1e15)
    ),
    PlantParameter(
        "command_timeout",
        0.5,
        "wall s without a command from an arm after which on_command_timeout "
        "applies (free-running) or the missing arm is reported and an unanswered state 0 sent again "
        "(lockstep); 0 = off",
        Range(0.0, MAX_PERIOD),
    ),
    PlantParameter(
        "on_command_timeout",
        "brake",
        "free-running: torque of an arm whose commands stopped: brake "
        "(its motors shorted: -(stall/no_load_speed) dq) | zero",
    ),
)


def plant_parameter_problem(values: dict[str, Any]) -> str | None:
    """The first out-of-range value as one line naming it, or None."""
    for p in PLANT_PARAMETERS:
        value = values[p.name]
        if p.range is not None and not p.range.contains(value):
            return f"parameter {p.name}: {value!r} is out of range ({p.range.text()})"
    if values["on_command_timeout"] not in TIMEOUT_ACTIONS:
        return (
            f"parameter on_command_timeout: {values['on_command_timeout']!r}: use one of {', '.join(TIMEOUT_ACTIONS)}"
        )
    return None


@dataclass(frozen=True)
class PlantSettings:
    """The run a plant's parameter values give (read once at configure)."""

    config: str
    dt: float
    dt_ns: int  # the step, whole nanoseconds
    start_ns: int  # sim time of state 0
    final_step: int | None  # the step after which the run ends (None: forever)
    rate_factor: float
    lockstep: bool
    saturate: bool
    republish_period: float
    diagnostics_period: float
    wait_for_subscribers: int
    max_joint_speed: float
    energy_tolerance: float
    command_timeout: float
    on_command_timeout: str

    @property
    def step_period(self) -> float:
        """Free-running: wall s between stepping ticks (as fast as the executor allows for rate_factor 0)."""
        return 1e-4 if self.rate_factor == 0 else max(min(self.dt / self.rate_factor, 0.05), 1e-4)

    def describe(self) -> str:
        """``dt = 0.001 s, lockstep[, saturating torques][, stopping at t = ... s]`` (the start-up line)."""
        mode = (
            "lockstep"
            if self.lockstep
            else (
                "free-running as fast as possible"
                if self.rate_factor == 0
                else f"free-running at {self.rate_factor:g}x real time"
            )
        )
        return (
            f"dt = {self.dt:g} s, {mode}"
            + (", saturating torques" if self.saturate else "")
            + (f", stopping at t = {self.end_time:g} s" if self.end_time is not None else "")
        )

    @property
    def end_time(self) -> float | None:
        """Sim time of the last state, s (None: forever)."""
        return None if self.final_step is None else (self.start_ns + self.final_step * self.dt_ns) / _NS


def plant_settings(values: dict[str, Any]) -> PlantSettings:
    """The settings of the table's ``values``.

    Raises:
        PlantSetupError: a value out of range, or a ``dt`` that is not a whole number of nanoseconds.
    """
    problem = plant_parameter_problem(values)
    if problem:
        raise PlantSetupError(problem)
    dt, duration = float(values["dt"]), float(values["duration"])
    dt_ns = int(round(dt * _NS))
    if dt_ns <= 0 or abs(dt_ns - dt * _NS) > 1e-3:
        raise PlantSetupError(f"parameter dt: {dt!r} s is not a whole number of nanoseconds")
    return PlantSettings(
        config=str(values["config"]),
        dt=dt,
        dt_ns=dt_ns,
        start_ns=int(round(float(values["start_time"]) * _NS)),
        final_step=int(round(duration / dt)) if duration > 0 else None,
        rate_factor=float(values["rate_factor"]),
        lockstep=bool(values["lockstep"]),
        saturate=bool(values["saturate"]),
        republish_period=float(values["republish_period"]),
        diagnostics_period=float(values["diagnostics_period"]),
        wait_for_subscribers=int(values["wait_for_subscribers"]),
        max_joint_speed=float(values["max_joint_speed"]),
        energy_tolerance=float(values["energy_tolerance"]),
        command_timeout=float(values["command_timeout"]),
        on_command_timeout=str(values["on_command_timeout"]),
    )


def initial_positions(system: System, q0: Any) -> np.ndarray:
    """The ``initial_positions`` parameter (unset or empty: the config's), checked."""
    q = np.array(system.initial_positions if q0 is None or len(q0) == 0 else q0, dtype=float)
    if q.shape != (system.dof,) or not np.all(np.isfinite(q)):
        raise PlantSetupError(
            f"parameter initial_positions: expected {system.dof} finite joint angles (rad), got {q.tolist()}"
        )
    return q
