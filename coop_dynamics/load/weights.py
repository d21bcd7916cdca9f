"""Automatic joint weights: raise the optimal distribution's load carrying capacity (beyond the paper).

The paper observes that in the optimal case joint 1's motor saturates first and suggests raising
its weight. This does it as an optimisation: maximise the ``optimal`` method's DLCC over the
weights Q (a scale-free problem, so over log-weights with their mean fixed at 0).

For fixed kinematics every optimal solution is ``tau = P_Q tau_0(m)`` with
``P_Q = I - G (G^T Q G)^-1 G^T Q`` and ``tau_0(m) = tau_0(0) + m dtau_0/dm`` (zero-internal part,
affine in the payload m), so one evaluation is a few batched small solves plus the closed-form
capacity; the final weights are re-checked by the plain :func:`~coop_dynamics.load.capacity.load_capacity`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from coop_dynamics.dynamics.closed_chain import chain_terms
from coop_dynamics.load.capacity import (
    CapacityResult,
    _capacity_result,
    affine_bounds,
    load_capacity,
    payload_torque_terms,
)
from coop_dynamics.load.distribution import internal_wrench_map
from coop_dynamics.load.envelope import torque_envelope
from coop_dynamics.model.system import System


@dataclass
class WeightResult:
    """Weights found and what they gain."""

    weights: np.ndarray
    capacity: CapacityResult
    baseline: CapacityResult
    evaluations: int

    @property
    def gain_kg(self) -> float:
        return self.capacity.capacity_kg - self.baseline.capacity_kg


def optimise_weights(
    system: System,
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    payload: str | None = None,
    initial: np.ndarray | None = None,
    max_evaluations: int = 600,
    log_range: float = 6.0,
) -> WeightResult:
    """Joint weights that maximise the ``optimal`` method's capacity along the trajectory.

    Args:
        initial: starting weights (default ones).
        log_range: each log-weight is kept within ``+-log_range`` of the mean (weights within e^6).
    """
    payload = payload or system.payload
    a, b = payload_torque_terms(system, q, dq, ddq, "zero_internal", None, payload)
    g = internal_wrench_map(system, chain_terms(system, q, dq))
    lo, hi = torque_envelope(system, dq)
    t = np.asarray(t, dtype=float)
    gt = np.swapaxes(g, -1, -2)
    ab = np.stack([a, b], -1)  # (T, N, 2)

    def capacity_of(w: np.ndarray) -> CapacityResult:
        gtq = gt * w
        z = -np.linalg.solve(gtq @ g, gtq @ ab)  # (T, nz, 2)
        proj = ab + g @ z
        return _capacity_result(
            system, t, affine_bounds(proj[..., 0], proj[..., 1], lo, hi), "optimal", payload, list(w)
        )

    def weights_of(u: np.ndarray) -> np.ndarray:
        u = np.clip(u - u.mean(), -log_range, log_range)
        return np.exp(u)

    count = [0]

    def objective(u: np.ndarray) -> float:
        count[0] += 1
        res = capacity_of(weights_of(u))
        return -res.capacity_kg if res.feasible and np.isfinite(res.capacity_kg) else 1e6

    u0 = np.log(np.ones(system.dof) if initial is None else np.asarray(initial, dtype=float))
    best = minimize(
        objective,
        u0,
        method="Nelder-Mead",
        options={"maxfev": max_evaluations, "xatol": 1e-4, "fatol": 1e-6, "adaptive": True},
    )
    w = weights_of(best.x)
    baseline = load_capacity(system, t, q, dq, ddq, "optimal", None, payload)
    checked = load_capacity(system, t, q, dq, ddq, "optimal", w, payload)  # the plain computation
    if not checked.feasible or checked.capacity_kg < baseline.capacity_kg:
        w, checked = np.ones(system.dof), baseline
    return WeightResult(w, checked, baseline, count[0])
