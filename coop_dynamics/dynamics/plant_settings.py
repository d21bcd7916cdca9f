"""The plant node's parameters: one table (name, default, description, range) and its check.

No ROS: the node declares every entry (read-only: read once at start; a range becomes the descriptor's
FloatingPointRange / IntegerRange, :mod:`coop_dynamics.nodes.descriptors`) and hands the values here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from coop_dynamics.dynamics.plant_health import TIMEOUT_ACTIONS
from coop_dynamics.model.ranges import Range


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
    PlantParameter("republish_period", 0.2, "lockstep: wall s between republications of state 0 until every arm "
                   "answered it; 0 = never", Range(0.0, MAX_PERIOD)),
    PlantParameter("wait_for_subscribers", 0, "lockstep: hold state 0 back until every joint-state topic has "
                   "this many subscriptions (0 = publish at once)", Range(0, 1000, 1, integer=True)),
    PlantParameter("diagnostics_period", 0.5, "wall s between diagnostics (and energy checks)", Range(1e-3, MAX_PERIOD)),
    PlantParameter("max_joint_speed", 1000.0, "rad/s beyond which the run diverged", Range(1e-3, 1e15)),
    PlantParameter("energy_tolerance", 1.0, "J, energy balance tolerance (plus 1e-3 of the energy turnover)",
                   Range(1e-9, 1e15)),
    PlantParameter("command_timeout", 0.5, "wall s without a command from an arm after which on_command_timeout "
                   "applies (free-running) or the missing arm is reported and an unanswered state 0 sent again "
                   "(lockstep); 0 = off", Range(0.0, MAX_PERIOD)),
    PlantParameter("on_command_timeout", "brake", "free-running: torque of an arm whose commands stopped: brake "
                   "(its motors shorted: -(stall/no_load_speed) dq) | zero"),
)


def plant_parameter_problem(values: dict[str, Any]) -> str | None:
    """The first out-of-range value as one line naming it, or None."""
    for p in PLANT_PARAMETERS:
        value = values[p.name]
        if p.range is not None and not p.range.contains(value):
            return f"parameter {p.name}: {value!r} is out of range ({p.range.text()})"
    if values["on_command_timeout"] not in TIMEOUT_ACTIONS:
        return (f"parameter on_command_timeout: {values['on_command_timeout']!r}: use one of "
                f"{', '.join(TIMEOUT_ACTIONS)}")
    return None
