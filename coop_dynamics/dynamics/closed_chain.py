"""The closed chain: r arms and the object joined by welded grasps (paper eqs. 14-27).

Notation (all in the task space of dimension d: rows ``system.task_rows`` of 6-D quantities):

* ``J_m`` end-effector Jacobian of arm m, ``W_m`` its grasp matrix, ``s_m`` grasp vector.
* The object's twist follows from arm 1 (the paper's reference arm):
  ``v_C = J_c dq_1`` with ``J_c = W_1^-T J_1`` (eq. 13), and its acceleration
  ``a = J_c ddq_1 + c_1`` with ``c_1 = W_1^-T (Jdot_1 dq_1 + beta_1)``,
  ``beta_m = [w x (w x s_m); 0]`` the centripetal term of the grasp lever.
* Arm m >= 2 stays on the object: ``J_m ddq_m + Jdot_m dq_m = W_m^T a - beta_m`` (eq. 16, 24).
  Stacked over m: ``Lambda ddq = gamma`` with block row ``[-W_m^T J_c, ..., J_m, ...]`` (eq. 23)
  and ``gamma_m = W_m^T c_1 - beta_m - Jdot_m dq_m`` (``= -Lambda-dot dq``).
* Eliminating F_1 with the object equation (eq. 11) merges the object into arm 1 (eqs. 17-19):
  ``I~ = blockdiag(I_1 + J_c^T M_c J_c, I_2, ..., I_r)`` and
  ``Re~ = [Re_1 - J_c^T (M_c c_1 + h_c); Re_2; ...; Re_r]``, so that (eqs. 20-22)
  ``I~ ddq = Re~ + tau - Lambda^T F_rest``, ``F_rest = [F_2; ...; F_r]``.
* Solving with the constraint gives the joint-space closed-chain model (eqs. 26-27):
  ``F_rest = (Lambda I~^-1 Lambda^T)^-1 (Lambda I~^-1 (Re~ + tau) - gamma)``,
  ``ddq = I~^-1 (Re~ + tau - Lambda^T F_rest)``, and ``F_1 = W_1^-1 (Y - sum_m W_m F_m)``.

The two-arm text of the paper is the special case r = 2; here any r >= 2 is handled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coop_dynamics.dynamics.gibbs_appell import ArmDynamics, arm_dynamics
from coop_dynamics.dynamics.object_dynamics import object_bias_wrench, object_kinetic_energy, object_mass_matrix
from coop_dynamics.errors import SingularConfigurationError
from coop_dynamics.model.kinematics import grasp_matrix_6d, grasp_matrix_inverse_6d, loop_closure_residual
from coop_dynamics.model.rotations import cross
from coop_dynamics.model.system import System


@dataclass
class ChainTerms:
    """Everything the closed-chain equations need at a state ``(q, dq)`` (batched ``(...)``).

    Attributes:
        arms: per-arm Gibbs-Appell terms (6-D kinematics included).
        s: grasp vectors ``(..., r, 3)``.
        grasp: W_m reduced to the task space, ``(..., r, d, d)``.
        grasp_inv: W_m^-1, ``(..., r, d, d)``.
        jacobians: reduced J_m, list of ``(..., d, n_m)``.
        jdot_qdot: reduced Jdot_m dq_m, list of ``(..., d)``.
        beta: centripetal lever terms ``(..., r, d)``.
        object_rotation: ``(..., 3, 3)``; omega: object angular velocity ``(..., 3)``.
        object_velocity: reduced object twist at C, ``(..., d)``.
        object_mass: reduced ``diag(m I, K_c)``, ``(..., d, d)``; object_bias: reduced h_c, ``(..., d)``.
        jc: ``J_c = W_1^-T J_1`` ``(..., d, n_1)``; c1: ``(..., d)``.
    """

    arms: list[ArmDynamics]
    s: np.ndarray
    grasp: np.ndarray
    grasp_inv: np.ndarray
    jacobians: list[np.ndarray]
    jdot_qdot: list[np.ndarray]
    beta: np.ndarray
    object_rotation: np.ndarray
    omega: np.ndarray
    object_velocity: np.ndarray
    object_mass: np.ndarray
    object_bias: np.ndarray
    jc: np.ndarray
    c1: np.ndarray


def chain_terms(system: System, q: np.ndarray, dq: np.ndarray) -> ChainTerms:
    """Compute the kinematic and dynamic terms of the closed chain at ``(q, dq)``, ``(..., N)``.

    This is the readable numpy reference, vectorised over any leading batch dimensions; the
    compiled kernel (:mod:`coop_dynamics.dynamics.kernel`) computes the same terms one sample at a time.
    """
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    rows = list(system.task_rows)
    arms = [
        arm_dynamics(arm, q[..., sl], dq[..., sl], system.gravity) for arm, sl in zip(system.arms, system.arm_slices)
    ]
    s = np.stack([a.frames.ee_rotation @ arm.grasp_position for a, arm in zip(arms, system.arms)], -2)
    w6 = grasp_matrix_6d(s)
    wi6 = grasp_matrix_inverse_6d(s)
    grasp = w6[..., rows, :][..., rows]
    grasp_inv = wi6[..., rows, :][..., rows]
    jac = [a.jacobian[..., rows, :] for a in arms]
    jdq = [a.jdot_qdot[..., rows] for a in arms]
    omega = arms[0].ee_velocity[..., 3:]
    lever = cross(omega[..., None, :], cross(omega[..., None, :], s))  # (..., r, 3)
    beta6 = np.concatenate([lever, np.zeros_like(lever)], -1)
    beta = beta6[..., rows]
    rot_c = arms[0].frames.ee_rotation @ system.arms[0].grasp_rotation
    m6 = object_mass_matrix(system.obj, rot_c)
    h6 = object_bias_wrench(system.obj, rot_c, omega, system.gravity)
    w1_inv_t = np.swapaxes(grasp_inv[..., 0, :, :], -1, -2)
    jc = w1_inv_t @ jac[0]
    c1 = np.einsum("...ij,...j->...i", w1_inv_t, jdq[0] + beta[..., 0, :])
    v_c = np.einsum("...ij,...j->...i", jc, dq[..., system.arm_slices[0]])
    return ChainTerms(
        arms, s, grasp, grasp_inv, jac, jdq, beta, rot_c, omega, v_c, m6[..., rows, :][..., rows], h6[..., rows], jc, c1
    )


def constraint_jacobian(system: System, terms: ChainTerms, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lambda ``(..., (r-1) d, N)`` and gamma ``(..., (r-1) d)`` with ``Lambda ddq = gamma`` (eqs. 23-24)."""
    d, n_total = system.task_dim, system.dof
    batch = terms.c1.shape[:-1]
    r = len(system.arms)
    lam = np.zeros(batch + ((r - 1) * d, n_total))
    gam = np.zeros(batch + ((r - 1) * d,))
    sl = system.arm_slices
    for k in range(1, r):
        rows = slice((k - 1) * d, k * d)
        wt = np.swapaxes(terms.grasp[..., k, :, :], -1, -2)
        lam[..., rows, sl[0]] = -(wt @ terms.jc)
        lam[..., rows, sl[k]] = terms.jacobians[k]
        gam[..., rows] = np.einsum("...ij,...j->...i", wt, terms.c1) - terms.beta[..., k, :] - terms.jdot_qdot[k]
    return lam, gam


def constraint_violation(system: System, terms: ChainTerms, dq: np.ndarray) -> float:
    """Largest disagreement of the arms on the object's position (m) and rotation matrix, and of
    ``Lambda dq`` (eq. 23), of one sample's chain terms at ``(q, dq)``."""
    lam, _ = constraint_jacobian(system, terms, dq)
    worst = float(np.max(np.abs(lam @ dq))) if lam.size else 0.0
    a0 = terms.arms[0]
    p0 = a0.frames.ee_position + terms.s[0]
    r0 = a0.frames.ee_rotation @ system.arms[0].grasp_rotation
    for k in range(1, len(system.arms)):
        ak = terms.arms[k]
        worst = max(
            worst,
            float(np.max(np.abs(ak.frames.ee_position + terms.s[k] - p0))),
            float(np.max(np.abs(ak.frames.ee_rotation @ system.arms[k].grasp_rotation - r0))),
        )
    return worst


def merged_model(system: System, terms: ChainTerms) -> tuple[np.ndarray, np.ndarray]:
    """I~ ``(..., N, N)`` and Re~ ``(..., N)``: the arms with the object merged into arm 1 (eqs. 17-22)."""
    batch = terms.c1.shape[:-1]
    n_total = system.dof
    inertia = np.zeros(batch + (n_total, n_total))
    remaining = np.zeros(batch + (n_total,))
    for a, sl in zip(terms.arms, system.arm_slices):
        inertia[..., sl, sl] = a.inertia
        remaining[..., sl] = a.remaining
    jct = np.swapaxes(terms.jc, -1, -2)
    s1 = system.arm_slices[0]
    inertia[..., s1, s1] += jct @ terms.object_mass @ terms.jc
    remaining[..., s1] -= np.einsum(
        "...ij,...j->...i", jct, np.einsum("...ij,...j->...i", terms.object_mass, terms.c1) + terms.object_bias
    )
    return inertia, remaining


@dataclass
class ClosedChainState:
    """Result of the closed-chain forward dynamics at one state (batched ``(...)``).

    Attributes:
        ddq: joint accelerations ``(..., N)``, rad/s^2.
        grasp_wrenches: F_m, wrench of each end effector on the object at its grasp point,
            world axes, ``(..., r, d)`` (planar: f_x, f_y, n_z), N and N m.
        object_acceleration: ``[a_C; dw]`` reduced, ``(..., d)``.
        object_wrench: Y, ``(..., d)``.
        terms: the :class:`ChainTerms` used.
    """

    ddq: np.ndarray
    grasp_wrenches: np.ndarray
    object_acceleration: np.ndarray
    object_wrench: np.ndarray
    terms: ChainTerms


def _solve(a: np.ndarray, b: np.ndarray, what: str) -> np.ndarray:
    try:
        out = np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        raise SingularConfigurationError(what, float("inf")) from None
    if not np.all(np.isfinite(out)):
        raise SingularConfigurationError(what, float(np.max(np.linalg.cond(a))))
    return out


def forward_dynamics(
    system: System, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, terms: ChainTerms | None = None
) -> ClosedChainState:
    """Closed-chain forward dynamics (eqs. 26-27): joint torques in, accelerations and grasp wrenches out.

    Args:
        system: the system.
        q, dq: joint angles and rates, ``(..., N)`` (must close the loop).
        tau: joint torques ``(..., N)``, N m.
        terms: precomputed :func:`chain_terms` at ``(q, dq)`` (optional).
    """
    if terms is None:
        terms = chain_terms(system, q, dq)
    d = system.task_dim
    r = len(system.arms)
    lam, gam = constraint_jacobian(system, terms, dq)
    inertia, remaining = merged_model(system, terms)
    rhs = remaining + np.asarray(tau, dtype=float)
    # I~^-1 [rhs, Lambda^T] in one factorisation
    both = _solve(inertia, np.concatenate([rhs[..., None], np.swapaxes(lam, -1, -2)], -1), "I~ (merged inertia)")
    inv_rhs, inv_lt = both[..., 0], both[..., 1:]
    schur = lam @ inv_lt
    f_rest = _solve(
        schur,
        (np.einsum("...ij,...j->...i", lam, inv_rhs) - gam)[..., None],
        "Lambda I~^-1 Lambda^T (grasp constraint)",
    )[..., 0]
    ddq = inv_rhs - np.einsum("...ij,...j->...i", inv_lt, f_rest)
    s1 = system.arm_slices[0]
    acc = np.einsum("...ij,...j->...i", terms.jc, ddq[..., s1]) + terms.c1
    y = np.einsum("...ij,...j->...i", terms.object_mass, acc) + terms.object_bias
    f_rest = f_rest.reshape(f_rest.shape[:-1] + (r - 1, d))
    others = np.einsum("...kij,...kj->...i", terms.grasp[..., 1:, :, :], f_rest)
    f1 = np.einsum("...ij,...j->...i", terms.grasp_inv[..., 0, :, :], y - others)
    wrenches = np.concatenate([f1[..., None, :], f_rest], -2)
    return ClosedChainState(ddq, wrenches, acc, y, terms)


def kinetic_energy(system: System, q: np.ndarray, dq: np.ndarray, terms: ChainTerms | None = None) -> np.ndarray:
    """Kinetic energy of arms and object, J, ``(...)``."""
    if terms is None:
        terms = chain_terms(system, q, dq)
    dq = np.asarray(dq, dtype=float)
    e = 0.0
    for a, sl in zip(terms.arms, system.arm_slices):
        e = e + 0.5 * np.einsum("...i,...ij,...j->...", dq[..., sl], a.inertia, dq[..., sl])
    v6 = np.zeros(terms.c1.shape[:-1] + (6,))
    v6[..., list(system.task_rows)] = terms.object_velocity
    return e + object_kinetic_energy(system.obj, terms.object_rotation, v6)


def potential_energy(system: System, q: np.ndarray) -> np.ndarray:
    """Gravitational potential energy of the links and the object, J (zero level at the world origin)."""
    from coop_dynamics.model.kinematics import arm_frames, object_pose

    q = np.asarray(q, dtype=float)
    g = np.asarray(system.gravity, dtype=float)
    e = 0.0
    for arm, sl in zip(system.arms, system.arm_slices):
        f = arm_frames(arm, q[..., sl])
        masses = np.array([link.mass for link in arm.links])
        e = e - np.einsum("i,...ia,a->...", masses, f.com, g)
    p_c, _ = object_pose(system, q)
    return e - system.obj.mass * (p_c @ g)


def project_velocity(system: System, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """The joint rates closest to ``dq`` (in the metric of I~) that satisfy the velocity constraint.

    ``Lambda dq = 0`` is eq. (23); the projection is
    ``dq - I~^-1 Lambda^T (Lambda I~^-1 Lambda^T)^-1 Lambda dq``.
    """
    terms = chain_terms(system, q, dq)
    lam, _ = constraint_jacobian(system, terms, dq)
    inertia, _ = merged_model(system, terms)
    inv_lt = _solve(inertia, np.swapaxes(lam, -1, -2), "I~ (merged inertia)")
    viol = np.einsum("...ij,...j->...i", lam, dq)
    mult = _solve(lam @ inv_lt, viol[..., None], "Lambda I~^-1 Lambda^T")[..., 0]
    return dq - np.einsum("...ij,...j->...i", inv_lt, mult)


def closure_jacobian(system: System, terms: ChainTerms) -> np.ndarray:
    """d(loop residual)/dq ``(..., (r-1) d, N)``: rows ``W_m^-T J_m`` for arm m minus ``J_c`` for arm 1."""
    d = system.task_dim
    batch = terms.c1.shape[:-1]
    r = len(system.arms)
    g = np.zeros(batch + ((r - 1) * d, system.dof))
    sl = system.arm_slices
    for k in range(1, r):
        rows = slice((k - 1) * d, k * d)
        g[..., rows, sl[0]] = -terms.jc
        g[..., rows, sl[k]] = np.swapaxes(terms.grasp_inv[..., k, :, :], -1, -2) @ terms.jacobians[k]
    return g


def project_position(system: System, q: np.ndarray, tolerance: float = 1e-12, max_iterations: int = 20) -> np.ndarray:
    """Close the loop: Gauss-Newton on the loop residual with minimum-norm joint corrections.

    Works on a single sample ``(N,)``. Returns the corrected joint angles; raises
    :class:`~coop_dynamics.errors.LoopClosureError` when it does not converge.
    """
    from coop_dynamics.errors import LoopClosureError

    q = np.array(q, dtype=float)
    rows = list(system.task_rows)
    zeros = np.zeros_like(q)
    res_norm = np.inf
    for _ in range(max_iterations):
        res = loop_closure_residual(system, q)[..., rows].reshape(-1)
        res_norm = float(np.max(np.abs(res))) if res.size else 0.0
        if res_norm <= tolerance:
            return q
        g = closure_jacobian(system, chain_terms(system, q, zeros))
        q = q - np.linalg.lstsq(g, res, rcond=None)[0]
    if res_norm <= max(tolerance, 1e-9):
        return q
    raise LoopClosureError(f"could not close the loop: residual {res_norm:.3g} after {max_iterations} iterations")
