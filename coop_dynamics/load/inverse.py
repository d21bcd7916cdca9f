"""Inverse dynamics of the closed chain by any distribution method: the one entry point (paper eqs. 28-35).

Dispatches to :mod:`coop_dynamics.load.distribution` (zero_internal, zero_internal_inertial, optimal) or
:mod:`coop_dynamics.load.bounded`; one sample or a trajectory through the compiled kernel when possible.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from coop_dynamics.dynamics.backend import backend_for
from coop_dynamics.dynamics.closed_chain import ChainTerms, chain_terms
from coop_dynamics.load.bounded import bounded_distribution
from coop_dynamics.load.distribution import (
    METHODS,
    InverseDynamicsResult,
    arm_torques,
    distribute,
    internal_wrench_of,
    object_motion_wrench,
    validate_shares,
    validate_split,
    validate_weights,
)
from coop_dynamics.model.system import System

_LINEAR_METHODS = frozenset(("zero_internal", "optimal", "zero_internal_inertial"))


def inverse_dynamics(
    system: System,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    method: str = "zero_internal",
    weights: Sequence[float] | np.ndarray | None = None,
    shares: Sequence[float] | None = None,
    terms: ChainTerms | None = None,
    internal_force_bound: float | None = None,
    internal_moment_bound: float | None = None,
    envelope: bool = True,
    split: str | None = None,
) -> InverseDynamicsResult:
    """Joint torques that produce the motion ``(q, dq, ddq)`` of the closed chain.

    Args:
        system: the system.
        q, dq, ddq: joint angles, rates, accelerations ``(..., N)``; the motion must keep the loop closed.
        method: ``"zero_internal"`` (eq. 30) or ``"optimal"`` (eqs. 31-35).
        weights: diagonal of Q for ``optimal`` (N positive numbers; default ones).
        shares: per-arm load shares for ``zero_internal`` (default: equal, the paper's W^+).
        split: the right inverse of W for ``zero_internal``: ``"equal"`` (default, eq. 8) or
            ``"pseudo_inverse"`` (Moore-Penrose; the numpy reference path computes it).
        terms: precomputed :func:`~coop_dynamics.dynamics.closed_chain.chain_terms` at ``(q, dq)``.
        internal_force_bound, internal_moment_bound, envelope: for ``bounded``
            (:func:`coop_dynamics.load.bounded.bounded_distribution`).

    Raises:
        ValueError: unknown method, bad weights or shares.
        SingularConfigurationError: G^T Q G is singular (arms at a singularity).
    """
    if method in _LINEAR_METHODS and shares is None and split is None:
        w = validate_weights(system, weights)  # the common case: nothing else to validate
        a, sp = None, "equal"
    else:
        if method not in METHODS:
            raise ValueError(f"unknown distribution method {method!r}; expected one of {', '.join(METHODS)}")
        w = validate_weights(system, weights)
        a = validate_shares(system, shares)
        sp = validate_split(split, a) if method == "zero_internal" else "equal"  # the others do not depend on it
        if method == "bounded":
            return bounded_distribution(
                system, q, dq, ddq, w, internal_force_bound, internal_moment_bound, envelope, terms
            )
    # one sample or a trajectory through the compiled kernel (same equations, tested equal); None: the
    # reference below (the numpy backend; shares, the pseudo-inverse split, given terms; non-finite input,
    # which the reference carries through as numpy does)
    done = backend_for(system).inverse_dynamics(q, dq, ddq, method, w, sp, a, terms)
    if done is not None:
        tau, f, f_i, y, acc = done
        return InverseDynamicsResult(tau, f, f_i, y, acc, method)
    if terms is None:
        terms = chain_terms(system, q, dq)
    ddq = np.asarray(ddq, dtype=float)
    d, r = system.task_dim, len(system.arms)
    acc, y = object_motion_wrench(system, terms, ddq)
    tau_arm = arm_torques(system, terms, ddq)
    tau, f = distribute(system, terms, tau_arm, y, method, w, a, sp)
    f = f.reshape(f.shape[:-1] + (r, d))
    return InverseDynamicsResult(tau, f, internal_wrench_of(system, terms, f), y, acc, method)
