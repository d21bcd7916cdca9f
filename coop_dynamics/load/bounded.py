"""Torque-limit-aware distribution with a bound on the internal wrench (beyond the paper).

Between the paper's two extremes - no internal wrench at all (``zero_internal``) and the
unconstrained minimum of 1/2 tau^T Q tau (``optimal``) - this solves, per sample, the small QP

    minimise   1/2 tau^T Q tau,      tau = tau_0 + G z    (z = F_I, the internal wrench, eq. 8)
    subject to tau_min(dq) <= tau <= tau_max(dq)          (each motor's torque-speed envelope, eq. 36)
               |z_force| <= force_bound, |z_moment| <= moment_bound   (what the object tolerates)

With both bounds 0 it returns ``zero_internal``; with no bounds and the envelope inactive it
returns ``optimal`` (tested to 1e-8).

The QP has only (r-1) d unknowns, so it is solved exactly with no external solver (here in numpy
and scipy's NNLS; the compiled kernel runs the same algorithm per sample in C): with
``H = G^T Q G = R^T R`` (Cholesky) and ``w = R z + R^-T c`` it becomes the least-distance
problem ``min |w| s.t. E w >= h`` (Lawson and Hanson, *Solving Least Squares Problems*, ch. 23),
which is one non-negative least-squares problem (``scipy.optimize.nnls``, an exact active-set
method). An infeasible sample (no z keeps every motor inside its envelope within the bounds)
is reported, and the envelope is then dropped for that sample so the torques still produce
the motion with the internal wrench inside its bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coop_dynamics.dynamics.backend import backend_for
from coop_dynamics.dynamics.closed_chain import ChainTerms, chain_terms
from coop_dynamics.dynamics.kernel import bounded_settings
from coop_dynamics.load.distribution import (
    InverseDynamicsResult,
    arm_torques,
    distribute,
    internal_wrench_map,
    object_motion_wrench,
    validate_weights,
)
from coop_dynamics.load.envelope import torque_envelope
from coop_dynamics.model.kinematics import grasp_null_space
from coop_dynamics.model.system import System


def least_distance_qp(h_mat: np.ndarray, c: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """Exact solution of ``min 1/2 z^T H z + c^T z  s.t.  A z <= b`` for positive definite H.

    Returns:
        (z, feasible). When infeasible, z is the unconstrained minimiser.
    """
    from scipy.linalg.lapack import dpotrf, dtrtri  # here: the compiled kernel's path never loads scipy.optimize
    from scipy.optimize import nnls

    # H = R^T R (Cholesky, R upper); the matrices are tiny ((r-1) d square), so the explicit
    # inverse R^-1 is cheapest (LAPACK directly: numpy.linalg's wrappers cost 5x the work here)
    r_up, info = dpotrf(h_mat, lower=0, clean=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"G^T Q G is not positive definite (dpotrf info {info})")
    r_inv, info = dtrtri(r_up, lower=0)
    if info != 0:
        raise np.linalg.LinAlgError(f"G^T Q G is singular (dtrtri info {info})")
    rt_c = c @ r_inv  # R^-T c
    z_free = -(r_inv @ rt_c)
    if a.shape[0] == 0:
        return z_free, True
    az = a @ z_free
    if np.all(az <= b):
        return z_free, True
    # w = R z + R^-T c: min |w| s.t. E w >= h with E = -A R^-1, h = A z_free - b
    n = len(c)
    e_mat = np.empty((n + 1, a.shape[0]))
    e_mat[:n] = -(a @ r_inv).T
    e_mat[n] = az - b
    f = np.zeros(n + 1)
    f[-1] = 1.0
    u, _ = nnls(e_mat, f, maxiter=50 * e_mat.shape[1])
    res = e_mat @ u - f
    if abs(res[-1]) < 1e-12:
        return z_free, False
    z = r_inv @ (-res[:n] / res[-1] - rt_c)
    feasible = bool(np.all(a @ z <= b + 1e-9 * (1.0 + np.abs(b))))
    return z, feasible


def _sample_qp(
    g: np.ndarray,
    tau0: np.ndarray,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    a_box: np.ndarray,
    b_box: np.ndarray,
    envelope: bool,
) -> tuple[np.ndarray, bool]:
    """The internal wrench z of one sample: min 1/2 (tau0 + G z)^T Q (tau0 + G z) within the bounds."""
    wg = w[:, None] * g
    hq = g.T @ wg
    c = tau0 @ wg
    if envelope:
        a_mat = np.concatenate((g, -g, a_box))
        b_vec = np.concatenate((hi - tau0, tau0 - lo, b_box))
    else:
        a_mat, b_vec = a_box, b_box
    z, ok = least_distance_qp(hq, c, a_mat, b_vec)
    if not ok and envelope:
        z, _ = least_distance_qp(hq, c, a_box, b_box)
    return z, ok


def _box(zb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A z <= b`` of ``|z_i| <= zb_i`` (infinite bounds dropped)."""
    nz = len(zb)
    rows = np.isfinite(zb)
    return np.vstack([np.eye(nz)[rows], -np.eye(nz)[rows]]), np.concatenate([zb[rows], zb[rows]])


@dataclass
class BoundedResult(InverseDynamicsResult):
    """:class:`InverseDynamicsResult` plus, per sample, whether the envelope could be kept."""

    feasible: np.ndarray | None = None


def internal_bounds(system: System, force_bound: float | None, moment_bound: float | None) -> np.ndarray:
    """Bound on each internal-wrench coordinate ((r-1) d of them)."""
    rows = system.task_rows
    per = np.array([force_bound if k < 3 else moment_bound for k in rows], dtype=float)
    per = np.where(np.isnan(per), np.inf, per)
    return np.tile(per, len(system.arms) - 1)


def bounded_distribution(
    system: System,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    weights=None,
    force_bound: float | None = None,
    moment_bound: float | None = None,
    envelope: bool = True,
    terms: ChainTerms | None = None,
) -> BoundedResult:
    """Torques of minimum 1/2 tau^T Q tau within the motor envelopes and the internal-wrench bounds.

    Args:
        q, dq, ddq: ``(N,)`` or ``(T, N)``.
        weights: Q's diagonal (default ones).
        force_bound: largest |internal force| per component, N (None: unbounded).
        moment_bound: largest |internal moment| per component, N m (None: unbounded).
        envelope: keep every torque inside its torque-speed envelope.
    """
    fb = None if force_bound is None else float(force_bound)
    mb = None if moment_bound is None else float(moment_bound)
    for name, bound in (("force_bound", fb), ("moment_bound", mb)):
        if bound is not None and not (bound >= 0):
            raise ValueError(f"{name} must be >= 0, got {bound}")
    w = validate_weights(system, weights)
    q = np.asarray(q, dtype=float)
    single = q.ndim == 1
    backend = backend_for(system)
    if single and terms is None:  # one sample through the compiled kernel, QP included (None: not there)
        done = backend.inverse_dynamics(q, dq, ddq, "bounded", w, bounds=bounded_settings(fb, mb, envelope))
        if done is not None:
            tau, f, z, y, acc, ok = done
            return BoundedResult(tau, f, z, y, acc, "bounded", ok)
    q2, dq2, ddq2 = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, dq, ddq))
    d, r = system.task_dim, len(system.arms)
    batch_terms = terms is not None and terms.c1.ndim == 2  # the caller's batch of reference terms
    # every sample's QP in the compiled kernel (the same algorithm, tested equal); None: the reference below
    done = backend.inverse_dynamics(
        q2, dq2, ddq2, "bounded", w, terms=terms if batch_terms else None, bounds=bounded_settings(fb, mb, envelope)
    )
    if done is not None:
        tau, f, z_all, y, acc, feasible = done
        out = BoundedResult(tau, f, z_all, y, acc, "bounded", feasible)
    else:
        if terms is None or not batch_terms:  # the per-sample loop below works on a (T, ...) batch
            terms = chain_terms(system, q2, dq2)
        acc, y = object_motion_wrench(system, terms, ddq2)  # the zero-internal base solution
        tau0, f0 = distribute(system, terms, arm_torques(system, terms, ddq2), y, "zero_internal", w, None)
        v = grasp_null_space(system, terms.s)
        g = internal_wrench_map(system, terms)
        zb = internal_bounds(system, fb, mb)
        lo, hi = torque_envelope(system, dq2)
        n_t = q2.shape[0]
        nz = g.shape[-1]
        z_all = np.zeros((n_t, nz))
        feasible = np.ones(n_t, dtype=bool)
        a_box, b_box = _box(zb)
        for i in range(n_t):
            z_all[i], feasible[i] = _sample_qp(g[i], tau0[i], w, lo[i], hi[i], a_box, b_box, envelope)
        tau = tau0 + np.einsum("...ij,...j->...i", g, z_all)
        f = f0 + np.einsum("...ij,...j->...i", v, z_all)
        out = BoundedResult(tau, f.reshape(n_t, r, d), z_all, y, acc, "bounded", feasible)
    if single:
        out = BoundedResult(
            out.tau[0],
            out.grasp_wrenches[0],
            out.internal_wrench[0],
            out.object_wrench[0],
            out.object_acceleration[0],
            "bounded",
            feasible[:1],
        )
    return out
