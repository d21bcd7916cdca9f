"""The capacity report: the JSON document of ``coop-dynamics capacity --json`` and the id_node's capacity service."""

from __future__ import annotations

from coop_dynamics.load.capacity import best_capacity, load_capacity
from coop_dynamics.model.system import System


def capacity_report(
    system: System,
    traj,
    method: str,
    weights,
    payload: str | None,
    force_bound: float | None = None,
    moment_bound: float | None = None,
    split: str | None = None,
) -> dict:
    """The JSON document of ``coop-dynamics capacity --json`` (also served by the id_node).

    ``method``: a distribution (closed form; ``bounded`` by bisection, its torques not being
    affine in the payload) or ``best`` (the largest payload any distribution could carry).
    ``split``: zero_internal's right inverse of W (``equal``, eq. 8, or ``pseudo_inverse``); the
    zero_internal report then has ``zero_internal_split``.
    """
    if method == "best":
        res = best_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, payload, force_bound, moment_bound)
    elif method == "bounded":
        res = load_capacity(
            system,
            traj.t,
            traj.q,
            traj.dq,
            traj.ddq,
            "bounded",
            weights,
            payload,
            internal_force_bound=force_bound,
            internal_moment_bound=moment_bound,
        )
    else:
        res = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, method, weights, payload, split=split)
    out = res.to_dict()
    if method == "zero_internal":
        out["zero_internal_split"] = split or "equal"
    out["object_mass_kg"] = system.obj.mass
    out["samples"] = int(len(traj.t))
    out["duration_s"] = float(traj.t[-1] - traj.t[0]) if len(traj.t) else 0.0
    out["config"] = system.source
    return out
