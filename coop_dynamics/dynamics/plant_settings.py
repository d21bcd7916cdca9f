"""The plant node's parameters: one table (name, default, description, range) and its check.

No ROS: the node declares every entry (read-only: read once at start) and hands the values here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from coop_dynamics.dynamics.plant_health import TIMEOUT_ACTIONS


@dataclass(frozen=True)
class PlantParameter:
    name: str
    default: Any
    description: str
    minimum: float | None = None  # numbers: the smallest value allowed
    strict: bool = False  # > minimum instead of >=


PLANT_PARAMETERS: tuple[PlantParameter, ...] = (
    PlantParameter("config", "", "system YAML ('' = the installed config/paper.yaml)"),
    PlantParameter("dt", 1e-3, "integration step, s", 0.0, True),
    PlantParameter("rate_factor", 1.0, "free-running: sim s per wall s; 0 = as fast as possible", 0.0),
    PlantParameter("lockstep", False, "step only when every arm sent a new command"),
    PlantParameter("saturate", False, "clip torques to the motor torque-speed envelope"),
    PlantParameter("start_time", 0.0, "sim time of the initial state, s", 0.0),
    PlantParameter("duration", 0.0, "sim s after which the node exits 0; 0 = forever", 0.0),
    PlantParameter("republish_period", 0.2, "lockstep: wall s between republications of state 0", 0.0),
    PlantParameter("wait_for_subscribers", 0, "lockstep: hold state 0 back until every joint-state topic has "
                   "this many subscriptions", 0.0),
    PlantParameter("diagnostics_period", 0.5, "wall s between diagnostics", 0.0, True),
    PlantParameter("max_joint_speed", 1000.0, "rad/s beyond which the run diverged", 0.0, True),
    PlantParameter("energy_tolerance", 1.0, "J, energy balance tolerance", 0.0, True),
    PlantParameter("command_timeout", 0.5, "wall s without a command from an arm after which on_command_timeout "
                   "applies (free-running) or the missing arm is reported (lockstep); 0 = off", 0.0),
    PlantParameter("on_command_timeout", "brake", "free-running: torque of an arm whose commands stopped: brake "
                   "(its motors shorted: -(stall/no_load_speed) dq) | zero"),
)


def plant_parameter_problem(values: dict[str, Any]) -> str | None:
    """The first out-of-range value as one line naming it, or None."""
    for p in PLANT_PARAMETERS:
        value = values[p.name]
        if p.minimum is not None:
            ok = math.isfinite(value) and (value > p.minimum if p.strict else value >= p.minimum)
            if not ok:
                return f"parameter {p.name}: {value!r} is out of range ({'>' if p.strict else '>='} {p.minimum:g})"
    if values["on_command_timeout"] not in TIMEOUT_ACTIONS:
        return (f"parameter on_command_timeout: {values['on_command_timeout']!r}: use one of "
                f"{', '.join(TIMEOUT_ACTIONS)}")
    return None
