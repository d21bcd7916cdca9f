"""The lifecycle rules of the managed nodes (id_node, plant_node), without ROS (issue 24, item 4).

States and what flows in each (the ROS 2 managed-node design; ``coop_dynamics.nodes.managed`` is the
glue): ``unconfigured`` nothing (only the parameter and lifecycle services); ``inactive`` (after
configure: system, kernel, IK built) inputs are taken (id_node: joint states are dropped unanswered,
references are accepted and their IK runs, capacity queries are answered) but nothing is commanded
or simulated; ``active`` commands flow (the plant steps and publishes its state and /clock);
``finalized`` the executable exits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: what id_node does on deactivate: one zero command set (no torque stays commanded by a controller
#: that stopped), or nothing (the drivers keep the last command, as on_invalid_input hold_last does)
ON_DEACTIVATE = ("zero", "hold_last")
#: per state: (inputs taken, outputs flow)
FLOWS = {"unconfigured": (False, False), "inactive": (True, False), "active": (True, True), "finalized": (False, False)}


@dataclass(frozen=True)
class LifecycleParameter:
    """A lifecycle parameter of both managed nodes: default, description, choices (None: a bool)."""

    default: Any
    description: str
    choices: tuple[str, ...] | None = None


LIFECYCLE_PARAMETERS = {
    "autostart": LifecycleParameter(
        True,
        "configure and activate at start-up (ros2 run works alone); false: stay unconfigured for a "
        "lifecycle manager (ros2 lifecycle set <node> configure, then activate)",
    ),
    "on_deactivate": LifecycleParameter(
        "zero",
        "id_node, on the deactivate transition: zero (one zero command set: no torque stays commanded) or "
        "hold_last (nothing: the drivers keep the last command)",
        ON_DEACTIVATE,
    ),
}


def deactivation_zero(policy: str) -> bool:
    """Whether deactivating publishes one zero command set under ``policy`` (one of :data:`ON_DEACTIVATE`).

    Raises:
        ValueError: another value, naming the parameter and the choices.
    """
    if policy not in ON_DEACTIVATE:
        raise ValueError(f"on_deactivate must be one of {', '.join(ON_DEACTIVATE)}, got {policy!r}")
    return policy == "zero"
