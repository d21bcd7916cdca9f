"""A typed capacity query of the id_node, checked field by field, and the typed answer of a report.

The id_node's typed capacity service (``~/query_capacity_typed``, ``coop_dynamics_interfaces/srv/
QueryCapacity``; the ROS glue is :mod:`coop_dynamics.nodes.id_node_typed`) takes a method, joint
weights, a payload model and optionally a joint trajectory. Each field left empty takes the node's
parameter, so an empty request asks exactly what the Trigger service ``~/query_capacity`` answers.
A bad field is refused by name (:class:`CapacityQueryRefused`), never computed. No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from coop_dynamics.control.settings import MAX_WEIGHT, MIN_WEIGHT, PAYLOADS
from coop_dynamics.load.distribution import METHODS
from coop_dynamics.model.system import System

#: what a query may ask: every distribution, and ``best`` (the largest payload any distribution carries)
QUERY_METHODS = METHODS + ("best",)
#: loop-closure tolerance of a joint trajectory given in a query (m, rad): the CLI's default
#: (``coop-dynamics capacity --loop-tolerance``)
QUERY_LOOP_TOLERANCE = 1e-6


class CapacityQueryRefused(ValueError):
    """A request field is bad: ``field`` names it (``method``, ``weights``, ``payload``, ``joint_trajectory...``)."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason

    def __reduce__(self) -> Any:  # travels from the worker process
        return (type(self), (self.field, self.reason))


@dataclass(frozen=True)
class CapacityQuery:
    """What to compute: the method, one weight per joint, the payload model (defaults filled in)."""

    method: str
    weights: np.ndarray
    payload: str

    @property
    def key(self) -> tuple[Any, ...]:
        """The cache key of the answer for one trajectory."""
        return (self.method, tuple(self.weights.tolist()), self.payload)


def checked_query(
    system: System,
    method: str,
    weights: Sequence[float],
    payload: str,
    default_method: str,
    default_weights: np.ndarray,
    default_payload: str,
) -> CapacityQuery:
    """The query of the request's fields (``''`` / empty: the node's setting).

    Raises:
        CapacityQueryRefused: an unknown method or payload, a weight count other than the
            system's joints, a weight that is not finite or outside [MIN_WEIGHT, MAX_WEIGHT].
    """
    if not isinstance(method, str) or (method and method not in QUERY_METHODS):
        raise CapacityQueryRefused(
            "method", f"{method!r} is not one of {', '.join(QUERY_METHODS)} ('' = the node's distribution)"
        )
    if not isinstance(payload, str) or (payload and payload not in PAYLOADS):
        raise CapacityQueryRefused(
            "payload", f"{payload!r} is not one of {', '.join(PAYLOADS)} ('' = the node's payload)"
        )
    values = [float(w) for w in weights]
    if values:
        if len(values) != system.dof:
            raise CapacityQueryRefused(
                "weights",
                f"{len(values)} given, the system has {system.dof} joints "
                f"({', '.join(system.joint_names)}); give one per joint, or none for "
                "the node's joint_weights",
            )
        bad = [j for j, w in enumerate(values) if not (math.isfinite(w) and MIN_WEIGHT <= w <= MAX_WEIGHT)]
        if bad:
            j = bad[0]
            raise CapacityQueryRefused(
                "weights",
                f"{system.joint_names[j]}: {values[j]!r} is outside "
                f"[{MIN_WEIGHT:g}, {MAX_WEIGHT:g}] (only their ratios matter)",
            )
        chosen = np.array(values)
    else:
        chosen = np.array(default_weights, dtype=float)
    return CapacityQuery(method or default_method, chosen, payload or default_payload)


def _number(value: Any) -> float:
    """A report's number, NaN for None (JSON null: not feasible, or no limiting time)."""
    return float("nan") if value is None else float(value)


def typed_fields(report: dict[str, Any]) -> dict[str, Any]:
    """The typed response's fields of a capacity report (the JSON document of ``capacity --json``)."""
    return {
        "capacity_kg": _number(report.get("capacity_kg")),
        "feasible": bool(report.get("feasible")),
        "limiting_joint": report.get("limiting_joint") or "",
        "limiting_time_s": _number(report.get("limiting_time_s")),
        "limiting_bound": report.get("limiting_bound") or "",
        "minimum_kg": _number(report.get("minimum_kg")),
        "method": str(report.get("method", "")),
        "payload": str(report.get("payload", "")),
        "samples": int(report.get("samples", 0)),
        "reason": str(report.get("reason") or ""),
    }
