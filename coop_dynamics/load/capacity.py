"""Dynamic load carrying capacity (DLCC) with the motors' torque-speed envelopes (paper eq. 36).

Each motor's envelope at joint rate dq is

    tau_max = tau_s - (tau_s / w_s) dq,    tau_min = -tau_s - (tau_s / w_s) dq

The DLCC of a method is the largest payload for which every joint torque stays inside its
envelope along the whole (fixed) joint trajectory. For both linear distributions the torque is
affine in the payload mass m (Y is linear in m and K_c ~ m for an object of fixed geometry; a
point mass at C adds m [a_C - g; 0]), so with

    tau(m) = tau(0) + m (tau(1) - tau(0))

every sample and joint bounds m by a linear inequality, and the capacity is the smallest upper
bound: an exact closed form (:func:`load_capacity`). :func:`load_capacity_bisection` finds the
same number the usual way, re-solving the inverse dynamics for growing loads, as a cross-check.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from coop_dynamics.dynamics.backend import backend_for
from coop_dynamics.dynamics.closed_chain import chain_terms
from coop_dynamics.errors import NonFiniteError, TrajectoryError
from coop_dynamics.load.envelope import envelope_violation, torque_envelope
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.system import System


@dataclass
class CapacityResult:
    """The DLCC of one method along one trajectory.

    Attributes:
        capacity_kg: largest feasible payload, kg (``nan`` when none is feasible).
        method: distribution method.
        payload: ``"object"`` (object mass, geometry fixed) or ``"point"`` (added at C).
        feasible: whether any payload in ``[0, capacity]`` satisfies the envelopes.
        limiting_joint: the joint whose envelope binds at the capacity.
        limiting_time_s: when it binds.
        limiting_bound: ``"max"`` or ``"min"`` (which side of the envelope).
        minimum_kg: smallest feasible payload (> 0 when the arms need some load to stay inside).
        weights: joint weights used (optimal).
        reason: text when infeasible.
    """

    capacity_kg: float
    method: str
    payload: str
    feasible: bool
    limiting_joint: str | None
    limiting_time_s: float | None
    limiting_bound: str | None
    minimum_kg: float
    weights: list[float] | None = None
    reason: str = ""

    def to_dict(self) -> dict:
        out = asdict(self)
        for k, v in out.items():
            if isinstance(v, float) and not np.isfinite(v):
                out[k] = None
        return out


#: most samples ``best_capacity`` takes (its LP has one block of variables per sample: 10^6
#: samples took 9.4 GB; 5,001 take 12 s, 20,000 took 186 s here); ``load_capacity`` has no such limit
MAX_BEST_SAMPLES = 10_000


def _require_finite(system: System, t: np.ndarray, **arrays: np.ndarray) -> None:
    """Raise :class:`NonFiniteError` naming the first sample and joint where an array is inf/NaN."""
    for name, arr in arrays.items():
        bad = ~np.isfinite(arr)
        if np.any(bad):
            k, j = (int(x) for x in np.argwhere(bad)[0][:2]) if arr.ndim >= 2 else (int(np.argmax(bad)), 0)
            when = f" at t = {float(t[k]):.6g} s" if np.ndim(t) == 1 and k < len(t) else ""
            raise NonFiniteError(
                f"capacity: the {name} of {system.joint_names[j]} is not finite{when} (sample {k}): the "
                "trajectory's velocities or accelerations, or the weights, are beyond the range the arithmetic carries"
            )


#: |dtau/dm| (N m per kg) at or below which a joint's torque counts as independent of the payload
FLAT_SLOPE = 1e-12


def _payload_masses(system: System, payload: str):
    """The two payloads the affine terms are solved at: ``((m_a, obj_a), (m_b, obj_b))``.

    1 and 2 kg for ``object`` (the inertia-weighted split is undefined for a massless object);
    0 and 1 kg added for ``point``."""
    base = system.obj
    masses = (1.0, 2.0) if payload == "object" else (0.0, 1.0)
    return tuple((m, base.with_mass(m, payload)) for m in masses)


def _split_of(system: System, method: str, shares, split) -> tuple[np.ndarray | None, str]:
    """The validated (shares, split) of a request (the split only matters to ``zero_internal``)."""
    from coop_dynamics.load.distribution import validate_shares, validate_split

    sh = validate_shares(system, shares)
    return sh, (validate_split(split, sh) if method == "zero_internal" else "equal")


def payload_torque_terms(
    system: System,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    method: str,
    weights: Sequence[float] | np.ndarray | None = None,
    payload: str | None = None,
    shares: Sequence[float] | None = None,
    split: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(tau(0), dtau/dm)`` along a trajectory: ``tau(m) = tau(0) + m dtau/dm``, each ``(T, N)``.

    The torques are solved at two payloads (1 and 2 kg for ``object``: the inertia-weighted
    split is undefined for a massless object; 0 and 1 kg added for ``point``) and extrapolated,
    which is exact for every distribution that is affine in the payload (see the module
    docstring; both zero-internal splits are: W's right inverses depend on the geometry only).
    The kinematic and arm terms are computed once; only the object's change. ``split``
    ``"pseudo_inverse"`` (zero_internal) takes the numpy reference path, as shares do.

    Raises:
        ValueError: ``zero_internal_inertial`` with a point payload (not affine: use bisection).
    """
    from coop_dynamics.dynamics.closed_chain import ChainTerms
    from coop_dynamics.dynamics.object_dynamics import object_bias_wrench, object_mass_matrix

    payload = payload or system.payload
    if method == "zero_internal_inertial" and payload == "point":
        raise ValueError("zero_internal_inertial is not affine in a point payload; use load_capacity_bisection")
    from coop_dynamics.load.distribution import arm_torques, distribute, object_motion_wrench, validate_weights

    w = validate_weights(system, weights)
    sh, sp = _split_of(system, method, shares, split)
    (m_a, obj_a), (m_b, obj_b) = _payload_masses(system, payload)
    # the arm and kinematic terms once per sample, both payloads distributed, in one compiled call; None:
    # the reference below (the numpy backend; shares, the pseudo-inverse split; non-finite input, which it carries)
    out = backend_for(system).payload_torques(q, dq, ddq, method, w, (obj_a, obj_b), sp, sh)
    if out is not None:
        both = out[:, :, : system.dof]
        slope = (both[:, 1] - both[:, 0]) / (m_b - m_a)
        return both[:, 0] - m_a * slope, slope
    terms = chain_terms(system.with_object(obj_a), q, dq)
    rows = list(system.task_rows)
    ddq = np.asarray(ddq, dtype=float)
    acc = object_motion_wrench(system, terms, ddq)[0]  # the object's acceleration: payload-free
    ys = []
    for obj in (obj_a, obj_b):
        m6 = object_mass_matrix(obj, terms.object_rotation)
        h6 = object_bias_wrench(obj, terms.object_rotation, terms.omega, system.gravity)
        y = np.einsum("...ij,...j->...i", m6[..., rows, :][..., rows], acc) + h6[..., rows]
        ys.append(y)
    taus: list[np.ndarray] | np.ndarray  # (per payload: tau)
    if method == "zero_internal_inertial":
        taus = []
        for obj, y in zip((obj_a, obj_b), ys):
            sys_m = system.with_object(obj)
            m6 = object_mass_matrix(obj, terms.object_rotation)
            terms_m = ChainTerms(**{**terms.__dict__, "object_mass": m6[..., rows, :][..., rows]})
            taus.append(distribute(sys_m, terms_m, arm_torques(system, terms, ddq), y, method, w, sh)[0])
    else:
        # both payloads in one call: the distribution's matrices are shared
        taus = distribute(system, terms, arm_torques(system, terms, ddq), np.stack(ys), method, w, sh, sp)[0]
    slope = (taus[1] - taus[0]) / (m_b - m_a)
    return taus[0] - m_a * slope, slope


def load_capacity(
    system: System,
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    method: str = "zero_internal",
    weights: Sequence[float] | np.ndarray | None = None,
    payload: str | None = None,
    shares: Sequence[float] | None = None,
    internal_force_bound: float | None = None,
    internal_moment_bound: float | None = None,
    split: str | None = None,
) -> CapacityResult:
    """Exact DLCC of a method along a joint trajectory (eq. 36, closed form).

    Args:
        t: ``(T,)`` sample times; q, dq, ddq: ``(T, N)`` the joint trajectory (loop closed).
        method: ``"zero_internal"`` or ``"optimal"``; weights: Q's diagonal for ``optimal``.
        payload: ``"object"`` or ``"point"`` (default: the system's).
        split: ``zero_internal``'s right inverse of W: ``"equal"`` (eq. 8, default) or
            ``"pseudo_inverse"`` (Moore-Penrose); see :mod:`coop_dynamics.load.distribution`.

    With the compiled kernel the torques at both payloads and the bounds they put on the mass
    are one pass over the samples in C (``Workspace.capacity``, held equal to :func:`affine_bounds`
    of the same torques); otherwise, and for a non-finite term (named in the error), numpy.
    """
    payload = payload or system.payload
    if method == "bounded":
        # the bounded QP is feasible exactly when some internal wrench within the bounds keeps
        # every motor inside its envelope: its capacity is the LP's with the same bounds
        res = best_capacity(system, t, q, dq, ddq, payload, internal_force_bound, internal_moment_bound)
        res.method = "bounded"
        res.weights = None if weights is None else [float(x) for x in weights]
        return res
    if method == "zero_internal_inertial" and payload == "point":
        cap = load_capacity_bisection(system, t, q, dq, ddq, method, weights, payload, tolerance=1e-9)
        feasible = bool(np.isfinite(cap))
        return CapacityResult(
            cap,
            method,
            payload,
            feasible,
            None,
            None,
            None,
            0.0 if feasible else float("nan"),
            None if weights is None else [float(x) for x in weights],
            "" if feasible else "no payload keeps every motor inside its envelope",
        )
    from coop_dynamics.load.distribution import validate_weights

    t = np.asarray(t)
    w = validate_weights(system, weights)
    sh, sp = _split_of(system, method, shares, split)
    (m_a, obj_a), (m_b, obj_b) = _payload_masses(system, payload)
    # None: the reference below (the numpy backend; shares, the pseudo-inverse split; a non-finite term, which
    # the reference names)
    bounds = backend_for(system).capacity(q, dq, ddq, method, w, (obj_a, obj_b), (m_a, m_b), FLAT_SLOPE, sp, sh)
    if bounds is not None and bounds[7] < 0:  # every term finite
        return _capacity_result(system, t, bounds, method, payload, weights)
    a, b = payload_torque_terms(system, q, dq, ddq, method, weights, payload, shares, split)
    lo_env, hi_env = torque_envelope(system, dq)
    _require_finite(system, t, torque=a, payload_sensitivity=b, envelope=lo_env + hi_env)
    return _capacity_result(system, t, affine_bounds(a, b, lo_env, hi_env), method, payload, weights)


def affine_bounds(
    a: np.ndarray, b: np.ndarray, lo_env: np.ndarray, hi_env: np.ndarray, eps: float = FLAT_SLOPE
) -> np.ndarray:
    """The bounds ``tau(m) = a + m b`` inside ``[lo_env, hi_env]`` put on m, all ``(T, N)`` (eq. 36).

    Per sample and joint: ``b > eps`` gives ``m <= (hi - a) / b`` and ``m >= (lo - a) / b``,
    ``b < -eps`` the sides swapped; ``|b| <= eps``: ``a`` must already be inside. Returns
    ``[capacity (smallest upper bound, inf if none), its sample, its joint (the first in sample
    order), 1 if the max side binds there else 0, minimum (largest lower bound, >= 0), the first
    sample and joint of a flat torque outside its envelope (-1, -1: none), -1]`` (the layout of
    ``Workspace.capacity_scan``, whose last entry flags a non-finite term).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        up_hi = np.where(b > eps, (hi_env - a) / b, np.inf)  # tau <= max
        up_lo = np.where(b < -eps, (lo_env - a) / b, np.inf)  # tau >= min, b < 0
        low_hi = np.where(b < -eps, (hi_env - a) / b, -np.inf)
        low_lo = np.where(b > eps, (lo_env - a) / b, -np.inf)
    bad_flat = (np.abs(b) <= eps) & ((a > hi_env) | (a < lo_env))  # torques that do not depend on m must be inside
    upper = np.minimum(up_hi, up_lo)
    lower = np.maximum(np.maximum(low_hi, low_lo), 0.0)
    out = np.array([np.inf, 0, 0, 1, 0.0, -1, -1, -1], dtype=float)
    if upper.size:
        k, j = np.unravel_index(int(np.argmin(upper)), upper.shape)
        out[:5] = upper[k, j], k, j, float(up_hi[k, j] <= up_lo[k, j]), np.max(lower)
    if np.any(bad_flat):
        out[5:7] = np.argwhere(bad_flat)[0]
    return out


def _capacity_result(
    system: System, t: np.ndarray, bounds: np.ndarray, method: str, payload: str, weights
) -> CapacityResult:
    """The :class:`CapacityResult` of :func:`affine_bounds`' (or the kernel's) summary."""
    names = system.joint_names
    w_list = None if weights is None else [float(x) for x in weights]
    cap, minimum = float(bounds[0]), float(bounds[4])
    k, j = int(bounds[1]), int(bounds[2])
    if bounds[5] >= 0:
        kf, jf = int(bounds[5]), int(bounds[6])
        return CapacityResult(
            float("nan"),
            method,
            payload,
            False,
            names[jf],
            float(t[kf]),
            None,
            float("nan"),
            w_list,
            f"{names[jf]} leaves its envelope at t = {t[kf]:.4f} s whatever the payload",
        )
    if cap < minimum or cap < 0:
        return CapacityResult(
            float("nan"),
            method,
            payload,
            False,
            names[j],
            float(t[k]),
            None,
            float("nan"),
            w_list,
            f"no payload keeps every motor inside its envelope (first bound: {names[j]} at t = {t[k]:.4f} s)",
        )
    if not np.isfinite(cap):
        return CapacityResult(
            float("inf"),
            method,
            payload,
            True,
            None,
            None,
            None,
            minimum,
            w_list,
            "the torques do not grow with the payload",
        )
    return CapacityResult(
        cap, method, payload, True, names[j], float(t[k]), "max" if bounds[3] else "min", minimum, w_list
    )


def load_capacity_bisection(
    system: System,
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    method: str = "zero_internal",
    weights: Sequence[float] | np.ndarray | None = None,
    payload: str | None = None,
    tolerance: float = 1e-7,
    upper_start: float = 1.0,
    **method_options,
) -> float:
    """DLCC by re-solving the inverse dynamics with growing loads and bisecting (the usual method).

    Independent of the affine decomposition used by :func:`load_capacity`: each trial builds the
    system with that payload and solves the full inverse dynamics. Returns kg (nan if m = 0 is
    already infeasible).
    """
    payload = payload or system.payload

    def feasible(m: float) -> bool:
        obj = system.obj.with_mass(m, payload)
        sysm = system.with_object(obj)
        tau = inverse_dynamics(sysm, q, dq, ddq, method, weights, **method_options).tau
        # 1e-9 N m: the bounded QP puts torques exactly on the envelope, up to rounding
        return bool(np.all(envelope_violation(sysm, tau, dq) <= 1e-9))

    if not feasible(0.0):
        return float("nan")
    lo, hi = 0.0, upper_start
    while feasible(hi):
        lo, hi = hi, hi * 2.0
        if hi > 1e9:
            return float("inf")
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def best_capacity(
    system: System,
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    payload: str | None = None,
    force_bound: float | None = None,
    moment_bound: float | None = None,
    return_torques: bool = False,
):
    """The largest payload that *any* distribution could carry along the trajectory (beyond the paper).

    Every distribution is ``tau = tau_0(m) + G z_t`` with ``tau_0(m) = tau_0(0) + m dtau_0/dm`` (the
    zero-internal solution, affine in the payload m) and a free internal wrench z_t per sample
    (eq. 8). One sparse linear programme over ``(m, z_1, ..., z_T)``:

        maximise m   s.t.   tau_min(t) <= tau_0(t, m) + G_t z_t <= tau_max(t),   |z_t| <= bounds,  m >= 0

    solved by HiGHS (``scipy.optimize.linprog``). With both bounds 0 it equals the
    ``zero_internal`` capacity; it is never below any named method's capacity.

    Returns:
        :class:`CapacityResult` with ``method = "best"``; with ``return_torques`` also the
        ``(T, N)`` torques of a distribution achieving it (or None when infeasible).
    """
    from scipy import sparse
    from scipy.optimize import linprog

    from coop_dynamics.load.bounded import internal_bounds
    from coop_dynamics.load.distribution import internal_wrench_map

    payload = payload or system.payload
    t = np.asarray(t, dtype=float)
    if len(t) > MAX_BEST_SAMPLES:
        raise TrajectoryError(
            f"capacity (best, bounded): {len(t)} samples; its linear programme takes at most "
            f"{MAX_BEST_SAMPLES} (resample the trajectory more coarsely)"
        )
    a, b = payload_torque_terms(system, q, dq, ddq, "zero_internal", None, payload)
    g = internal_wrench_map(system, chain_terms(system, q, dq))  # (T, N, nz)
    lo, hi = torque_envelope(system, dq)
    _require_finite(
        system, t, torque=a, payload_sensitivity=b, envelope=lo + hi, internal_wrench_map=np.sum(np.abs(g), axis=-1)
    )
    n_t, n = a.shape
    nz = g.shape[-1]
    zb = internal_bounds(system, force_bound, moment_bound)
    # rows: (t, j) upper, then (t, j) lower; columns: m, then z_t blocks
    rows_t = np.repeat(np.arange(n_t), n)
    base_row = np.arange(n_t * n)
    m_col = sparse.csr_matrix(b.reshape(-1, 1))
    blocks = sparse.csr_matrix(
        (g.reshape(-1), (np.repeat(base_row, nz), (rows_t[:, None] * nz + np.arange(nz)).reshape(-1))),
        shape=(n_t * n, n_t * nz),
    )
    upper = sparse.hstack([m_col, blocks])
    a_ub = sparse.vstack([upper, -upper]).tocsr()
    b_ub = np.concatenate([(hi - a).reshape(-1), (a - lo).reshape(-1)])
    bounds = [(0.0, None)] + [(-zb[k], zb[k]) if np.isfinite(zb[k]) else (None, None) for k in range(nz)] * n_t
    cost = np.zeros(1 + n_t * nz)
    cost[0] = -1.0
    res = linprog(
        cost,
        A_ub=a_ub,
        b_ub=b_ub,
        bounds=bounds,
        method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    names = system.joint_names
    if res.status == 2:
        out = CapacityResult(
            float("nan"),
            "best",
            payload,
            False,
            None,
            None,
            None,
            float("nan"),
            None,
            "no distribution keeps every motor inside its envelope, whatever the payload",
        )
        return (out, None) if return_torques else out
    if res.status == 3:
        out = CapacityResult(float("inf"), "best", payload, True, None, None, None, 0.0, None, "unbounded")
        return (out, None) if return_torques else out
    if res.status != 0:
        raise RuntimeError(f"best capacity LP failed: {res.message}")
    cap = float(res.x[0])
    duals = np.abs(res.ineqlin.marginals)
    k = int(np.argmax(duals))
    side = "max" if k < n_t * n else "min"
    k %= n_t * n
    i, j = divmod(k, n)
    out = CapacityResult(cap, "best", payload, True, names[j], float(t[i]), side, 0.0, None)
    if not return_torques:
        return out
    z = res.x[1:].reshape(n_t, nz)
    return out, a + cap * b + np.einsum("tij,tj->ti", g, z)
