"""Inverse dynamics of the redundant closed chain: how the arms share the load (paper eqs. 28-35).

For a joint trajectory that keeps the loop closed, the stacked arm equations (eq. 28)

    I ddq = Re + tau - J^T F,      W F = Y      (Y: the object's Newton-Euler wrench, eq. 11)

leave the grasp wrenches F free in the null space of W: ``F = W^+ Y + V F_I`` (eq. 8), so

    tau = tau_0 + G F_I,   tau_0 = I ddq - Re + J^T W^+ Y,   G = J^T V.

Methods (the names used by the CLI, the nodes and the JSON):

* ``zero_internal`` (eq. 30): F_I = 0 - the arms only move the object, never squeeze,
  stretch or twist it. Optional per-arm load shares replace W^+ by ``[a_1 W_1^-1; ...; a_r W_r^-1]``
  (sum a_m = 1); with unequal shares the internal wrench (measured with the paper's equal-share
  W^+) is no longer zero. ``split`` chooses the right inverse of W itself (:data:`SPLITS`):
  ``equal`` (default) is the paper's eq. 8 ``W^+ = (1/r) [W_1^-1; ...; W_r^-1]``, each arm
  carrying 1/r of the wrench referred to C; ``pseudo_inverse`` is the Moore-Penrose inverse
  ``W^T (W W^T)^-1`` (least ||F|| with forces and moments in one norm: what a numerical
  ``pinv(W)`` gives, and unit-dependent). Both satisfy W F = Y and are orthogonal to the null
  space of W in their own metric (eq. 8: ``blockdiag(W_m^T W_m)``; Moore-Penrose: the identity);
  measured with eq. 8's F_I, the Moore-Penrose split has a non-zero internal wrench. The split
  only changes ``zero_internal``: ``optimal`` minimises over the whole family, whatever its origin.
* ``zero_internal_inertial`` (beyond the paper; Walker-Freeman-Marcus, Erhart-Hirche): the
  object's wrench is split by the inertia-weighted right inverse ``F = M* W^T (W M* W^T)^-1 Y``,
  ``M* = blockdiag(M_C / r)``: each grasp carries an equal part of the object's mass and inertia
  placed at its grasp point. The paper's W^+ makes every arm apply 1/r of the *moment* about C,
  whatever the lever arms; when a long object turns (e.g. a bar rotating about C) its ends
  accelerate sideways, and producing that motion with grasp moments alone bends the object.
  The inertial split produces the rotation largely with opposite tangential forces at the
  grasps (a couple): zero internal wrench in the Erhart-Hirche lumped-mass sense
  (:func:`inertial_internal_wrench`), though the paper's F_I is not zero, and for a real
  uniform bar the mid-section shear is about half of W^+'s rather than zero (tested). For a
  translation along the line of the grasps both splits coincide; across it, W^+ adds equal
  and opposite grasp moments s x f that the inertial split does not.
* ``optimal`` (eqs. 31-35): minimise 1/2 tau^T Q tau, Q = diag(weights) (a larger weight gives
  that joint a smaller share; a passive joint gets a very large weight). In the null-space form
  ``F_I = -(G^T Q G)^-1 G^T Q tau_0``, which equals the paper's Lagrange-multiplier form
  ``tau = Q^-1 A^T lambda`` (tested) and stays valid for redundant arms.

Every function takes arrays ``(..., N)`` so a whole trajectory is solved in one vectorised call;
The compiled kernel (:mod:`coop_dynamics.dynamics.kernel`) computes the same per sample; this module is
the readable reference and the fallback without it (``terms`` given = the reference path).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from coop_dynamics.dynamics.closed_chain import ChainTerms
from coop_dynamics.errors import SingularConfigurationError
from coop_dynamics.model.kinematics import grasp_moore_penrose, grasp_null_space, grasp_pseudo_inverse
from coop_dynamics.model.system import System

METHODS = ("zero_internal", "optimal", "zero_internal_inertial", "bounded")
#: right inverses of W for ``zero_internal``: the paper's eq. 8 (default) or the Moore-Penrose inverse
SPLITS = ("equal", "pseudo_inverse")


@dataclass
class InverseDynamicsResult:
    """Torques for a motion and the wrenches they put on the object (batched ``(...)``).

    Attributes:
        tau: joint torques ``(..., N)``, N m.
        grasp_wrenches: F_m on the object at each grasp point, world axes, ``(..., r, d)``.
        internal_wrench: F_I, ``(..., (r-1) d)`` (eq. 8; zero for ``zero_internal``).
        object_wrench: Y at C, ``(..., d)``.
        object_acceleration: ``[a_C; dw]`` reduced, ``(..., d)``.
        method: the method used.
    """

    tau: np.ndarray
    grasp_wrenches: np.ndarray
    internal_wrench: np.ndarray
    object_wrench: np.ndarray
    object_acceleration: np.ndarray
    method: str


def validate_weights(system: System, weights: Sequence[float] | np.ndarray | None) -> np.ndarray:
    """The diagonal of Q as an array of N positive finite numbers (default: all ones).

    Raises:
        ValueError: wrong length, non-finite or non-positive entries (message names the entry).
    """
    if weights is None:
        ones = system.__dict__.get("_unit_weights")  # read-only, kept on the (immutable) system
        if ones is None:
            ones = np.ones(system.dof)
            ones.setflags(write=False)
            ones = system.__dict__.setdefault("_unit_weights", ones)
        return ones
    w = np.asarray(weights, dtype=float).reshape(-1)
    if w.shape == (system.dof,) and w.min() > 0.0 and w.max() < np.inf:  # (NaN fails both)
        return w
    if w.shape != (system.dof,):
        raise ValueError(f"joint_weights: expected {system.dof} values (one per joint), got {w.size}")
    bad = np.flatnonzero(~np.isfinite(w) | (w <= 0))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"joint_weights[{k}] ({system.joint_names[k]}) must be finite and > 0, got {w[k]}")
    return w


#: named joint weights of the optimal distribution (beyond the paper): ``motor`` is Q = diag(1 / tau_s^2)
WEIGHT_PRESETS = ("motor",)


def preset_weights(system: System, name: str) -> np.ndarray:
    """The joint weights a preset names: ``motor``, Q = diag(1 / tau_s,i^2) (tau_s: each motor's stall torque).

    With it, ``optimal`` minimises the sum of squared torques measured in each motor's own stall
    torque, so a weak motor is spared as a strong one is used (equal weights load every joint
    alike: on arms with uneven motors, worse than zero_internal).

    Raises:
        ValueError: an unknown preset name.
    """
    if name != "motor":
        raise ValueError(f"joint weights preset {name!r} is unknown (presets: {', '.join(WEIGHT_PRESETS)})")
    return 1.0 / np.square(np.asarray(system.stall_torques, dtype=float))


def validate_shares(system: System, shares: Sequence[float] | None) -> np.ndarray | None:
    """Per-arm load shares (>= 0, summing to 1), or None for the paper's equal split."""
    if shares is None:
        return None
    a = np.asarray(shares, dtype=float).reshape(-1)
    r = len(system.arms)
    if a.shape != (r,) or not np.all(np.isfinite(a)) or np.any(a < 0) or abs(a.sum() - 1.0) > 1e-9:
        raise ValueError(f"load shares: expected {r} non-negative numbers summing to 1, got {list(a)}")
    return a


def validate_split(split: str | None, shares: Sequence[float] | np.ndarray | None = None) -> str:
    """The zero-internal split (:data:`SPLITS`; None = ``equal``).

    Raises:
        ValueError: an unknown split, or load shares with the Moore-Penrose split (shares weight
            the blocks of eq. 8's inverse; they have no meaning for the other).
    """
    split = "equal" if split is None else split
    if split not in SPLITS:
        raise ValueError(f"zero_internal_split: expected one of {', '.join(SPLITS)}, got {split!r}")
    if split != "equal" and shares is not None:
        raise ValueError("load shares apply to the equal split only (zero_internal_split: equal)")
    return split


def object_motion_wrench(system: System, terms: ChainTerms, ddq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object acceleration (from arm 1, eq. 13) and Y (eq. 11) for joint accelerations ``ddq``."""
    s1 = system.arm_slices[0]
    acc = np.einsum("...ij,...j->...i", terms.jc, np.asarray(ddq)[..., s1]) + terms.c1
    y = np.einsum("...ij,...j->...i", terms.object_mass, acc) + terms.object_bias
    return acc, y


def _stack_jt(system: System, terms: ChainTerms) -> np.ndarray:
    """J^T = blockdiag(J_m^T), ``(..., N, r d)``."""
    d = system.task_dim
    batch = terms.c1.shape[:-1]
    jt = np.zeros(batch + (system.dof, len(system.arms) * d))
    for k, sl in enumerate(system.arm_slices):
        jt[..., sl, k * d : (k + 1) * d] = np.swapaxes(terms.jacobians[k], -1, -2)
    return jt


def internal_wrench_map(system: System, terms: ChainTerms) -> np.ndarray:
    """G = J^T V ``(..., N, (r-1) d)``: the joint torques of a unit internal wrench (they do not move the object)."""
    return _stack_jt(system, terms) @ grasp_null_space(system, terms.s)


def arm_torques(system: System, terms: ChainTerms, ddq: np.ndarray) -> np.ndarray:
    """``I_m ddq_m - Re_m`` of every arm (eq. 28 without the grasp wrenches), ``(..., N)``."""
    tau_arm = np.empty(np.shape(ddq))
    for arm_terms, sl in zip(terms.arms, system.arm_slices):
        tau_arm[..., sl] = np.einsum("...ij,...j->...i", arm_terms.inertia, ddq[..., sl]) - arm_terms.remaining
    return tau_arm


def internal_wrench_of(system: System, terms: ChainTerms, grasp_wrenches: np.ndarray) -> np.ndarray:
    """F_I (eq. 8, equal-share W^+) of grasp wrenches ``(..., r, d)``: ``W_k F_k - F_C / r`` for k = 2..r.

    From ``F = W^+ F_C + V F_I``: block k >= 2 of ``V F_I`` is ``W_k^-1 F_I,k``, so
    ``W_k F_k = F_C / r + F_I,k``. Returns ``(..., (r-1) d)``.
    """
    wf = np.einsum("...kij,...kj->...ki", terms.grasp, grasp_wrenches)
    fc = wf.mean(axis=-2, keepdims=True)
    out = wf[..., 1:, :] - fc
    return out.reshape(out.shape[:-2] + (-1,))


def distribute(
    system: System,
    terms: ChainTerms,
    tau_arm: np.ndarray,
    y: np.ndarray,
    method: str,
    weights: np.ndarray,
    shares: np.ndarray | None = None,
    split: str = "equal",
) -> tuple[np.ndarray, np.ndarray]:
    """Torques and stacked grasp wrenches ``(..., N)``, ``(..., r d)`` for arm torques and object wrench Y.

    ``tau_arm`` and ``y`` may carry extra leading dimensions beyond the terms' (they broadcast),
    so several payloads are distributed at the cost of one. ``split`` (``zero_internal`` only):
    ``equal`` (eq. 8) or ``pseudo_inverse`` (Moore-Penrose), see the module docstring.
    """
    d, r = system.task_dim, len(system.arms)
    if method == "zero_internal" and validate_split(split, shares) == "pseudo_inverse":
        f_mp = _matvec(grasp_moore_penrose(system, terms.s), y)
        return tau_arm + _matvec(_stack_jt(system, terms), f_mp), f_mp
    w_plus = grasp_pseudo_inverse(system, terms.s)
    if shares is not None:
        w_plus = w_plus * np.repeat(shares * r, d)[:, None]  # (1/r) * (a_m r) = a_m on each block
    f0 = _matvec(w_plus, y)
    jt = _stack_jt(system, terms)
    if method == "zero_internal":
        return tau_arm + _matvec(jt, f0), f0
    if method == "zero_internal_inertial":
        f = inertial_split(system, terms, y, shares)
        return tau_arm + _matvec(jt, f), f
    tau0 = tau_arm + _matvec(jt, f0)
    v = grasp_null_space(system, terms.s)
    g = jt @ v  # (..., N, (r-1) d)
    gtq = np.swapaxes(g, -1, -2) * weights  # G^T Q
    gqg = gtq @ g
    try:
        f_i = -np.linalg.solve(gqg, _matvec(gtq, tau0)[..., None])[..., 0]
    except np.linalg.LinAlgError:
        raise SingularConfigurationError("G^T Q G (optimal distribution)", float("inf")) from None
    return tau0 + _matvec(g, f_i), f0 + _matvec(v, f_i)


def _matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``m v`` for matrices ``m`` ``(..., i, j)`` and vectors ``v`` ``(E..., ..., j)``.

    Leading dimensions of ``v`` beyond ``m``'s (several payloads distributed at once) are taken
    one entry at a time: numpy's einsum broadcasting them is ~2.4x slower than one call per
    entry for trajectory-long batches of small matrices.
    """
    extra = v.ndim - (m.ndim - 1)
    if extra <= 0:
        return np.einsum("...ij,...j->...i", m, v)
    lead = v.shape[:extra]
    flat = v.reshape((-1,) + v.shape[extra:])
    out = np.stack([np.einsum("...ij,...j->...i", m, x) for x in flat])
    return out.reshape(lead + out.shape[1:])


def _virtual_inertias(system: System, terms: ChainTerms, shares: np.ndarray | None) -> np.ndarray:
    """M*_m = delta_m M_C for each grasp, ``(..., r, d, d)`` (delta_m = 1/r or the load shares)."""
    r = len(system.arms)
    delta = np.full(r, 1.0 / r) if shares is None else np.asarray(shares, dtype=float)
    return terms.object_mass[..., None, :, :] * delta[:, None, None]


def inertial_split(system: System, terms: ChainTerms, y: np.ndarray, shares: np.ndarray | None = None) -> np.ndarray:
    """Grasp wrenches ``F = M* W^T (W M* W^T)^-1 Y`` (the non-squeezing inertial split), ``(..., r d)``.

    A massless object (payload 0) carries no wrench: F = 0.
    """
    if system.obj.mass <= 0.0:
        return np.zeros(np.shape(y)[:-1] + (len(system.arms) * system.task_dim,))
    mstar = _virtual_inertias(system, terms, shares)
    wt = np.swapaxes(terms.grasp, -1, -2)
    mwt = mstar @ wt  # (..., r, d, d)
    a = np.sum(terms.grasp @ mwt, axis=-3)
    x = np.linalg.solve(a, y[..., None])  # (..., d, 1)
    f = (mwt @ x[..., None, :, :])[..., 0]  # (..., r, d)
    return f.reshape(f.shape[:-2] + (-1,))


def inertial_internal_wrench(
    system: System, terms: ChainTerms, grasp_wrenches: np.ndarray, shares: np.ndarray | None = None
) -> np.ndarray:
    """Erhart-Hirche internal wrench ``(I - G_M W) F`` of grasp wrenches ``(..., r, d)``, same shape.

    ``G_M = M* W^T (W M* W^T)^-1`` is the non-squeezing inverse; the result is zero exactly when
    the wrenches move every part of the object rigidly (no squeezing or bending).
    """
    f = np.asarray(grasp_wrenches, dtype=float)
    flat = f.reshape(f.shape[:-2] + (-1,))
    total = np.einsum("...kij,...kj->...i", terms.grasp, f)
    return (flat - inertial_split(system, terms, total, shares)).reshape(f.shape)


def energy_cost(tau: np.ndarray, t: np.ndarray, weights: np.ndarray | None = None) -> float:
    """The paper's energy measure: the time integral of 1/2 tau^T Q tau (trapezoidal), J-like units."""
    tau = np.asarray(tau, dtype=float)
    q = np.ones(tau.shape[-1]) if weights is None else np.asarray(weights, dtype=float)
    integrand = 0.5 * np.sum(q * tau * tau, -1)
    return float(np.trapezoid(integrand, t)) if len(t) > 1 else 0.0
