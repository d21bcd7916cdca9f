"""Fast kernel of the closed-chain terms for planar systems (all joint axes along world z).

The same recursive Gibbs-Appell formulation as :mod:`coop_dynamics.gibbs_appell`, written out
for motion in the x-y plane, where every rotation is about z and the recursions collapse:

* absolute link angles ``phi_i = psi + sum_{j<=i} (gamma_j + sigma_j q_j)`` (sigma_j = +-1 the
  axis direction, gamma_j the fixed yaw of the joint origin), angular rates
  ``w_i = sum_{j<=i} sigma_j dq_j`` and accelerations ``alpha_i = sum_{j<=i} sigma_j ddq_j``
  (w_{i-1} x z_i = 0 in the plane);
* the acceleration of a point P of link i with ddq = 0 is the running sum of centripetal terms
  ``-w_k^2 (segment on link k)`` from the base to P, plus the base's upward -g;
* the Gibbs function's rotational part contributes ``I_zz`` only, and ``alpha . (w x I w)``
  vanishes in the plane, so ``I = sum m Jv^T Jv + sum I_zz Jw^T Jw`` and
  ``Re = -sum m Jv^T a_c|_(ddq=0)``.

All arms with the same number of joints are evaluated together as one batch, and any leading
batch dimensions (a trajectory) are carried through, so a sample costs a few dozen numpy calls.
It fills the same :class:`~coop_dynamics.closed_chain.ChainTerms` as the general kernel, and the
tests hold the two equal to 1e-12.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import System

_CACHE: dict[int, tuple[System, "PlanarConstants | None"]] = {}


def _yaw(rot: np.ndarray) -> float | None:
    """Yaw of a rotation about z, or None if it is not one."""
    if abs(rot[2, 2] - 1.0) > 1e-12 or abs(rot[0, 2]) > 1e-12 or abs(rot[1, 2]) > 1e-12:
        return None
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


@dataclass(frozen=True)
class PlanarConstants:
    """Per-arm constants stacked over the r arms (all with n joints): shapes ``(r, n)`` or ``(r,)``."""

    n: int
    psi: np.ndarray       # base yaw (r,)
    base: np.ndarray      # base xy (r, 2)
    gamma: np.ndarray     # origin yaw (r, n)
    sigma: np.ndarray     # axis sign (r, n)
    origin: np.ndarray    # origin xy in previous frame (r, n, 2)
    com: np.ndarray       # com xy in link frame (r, n, 2)
    mass: np.ndarray      # (r, n)
    izz_matrix: np.ndarray  # rotational part of I: sigma_j sigma_k sum_{i>=max(j,k)} Izz_i, (r, n, n)
    tool: np.ndarray      # tool xy (r, 2)
    tool_yaw: np.ndarray  # (r,)
    grasp: np.ndarray     # grasp xy (C in EE frame) (r, 2)
    grasp_yaw: np.ndarray  # (r,)
    lower: np.ndarray     # (n, n) mask j <= i
    ee_z: np.ndarray      # end-effector height (constant in the plane) (r,)
    grasp_z: np.ndarray   # (r,)


def planar_constants(system: System) -> PlanarConstants | None:
    """The stacked constants, or None when the fast kernel does not apply (falls back to the general one)."""
    hit = _CACHE.get(id(system.arms))
    if hit is not None and hit[0].arms is system.arms and hit[0].workspace == system.workspace:
        return hit[1]
    consts = _build(system)
    _CACHE[id(system.arms)] = (system, consts)
    return consts


def _build(system: System) -> PlanarConstants | None:
    if system.workspace != "planar":
        return None
    ns = {arm.dof for arm in system.arms}
    if len(ns) != 1:
        return None
    n = ns.pop()
    psi, base, gamma, sigma, origin, com, mass, izz, tool, tool_yaw, grasp, grasp_yaw = ([] for _ in range(12))
    ee_z, grasp_z = [], []
    for arm in system.arms:
        y = _yaw(arm.base_rotation)
        ty = _yaw(arm.tool_rotation)
        gy = _yaw(arm.grasp_rotation)
        if y is None or ty is None or gy is None:
            return None
        psi.append(y)
        base.append(arm.base_position[:2])
        tool.append(arm.tool_position[:2])
        tool_yaw.append(ty)
        grasp.append(arm.grasp_position[:2])
        grasp_yaw.append(gy)
        ee_z.append(arm.base_position[2] + sum(link.origin_position[2] for link in arm.links) + arm.tool_position[2])
        grasp_z.append(arm.grasp_position[2])
        g_row, s_row, o_row, c_row, m_row, i_row = [], [], [], [], [], []
        for link in arm.links:
            oy = _yaw(link.origin_rotation)
            if oy is None or abs(abs(link.axis[2]) - 1.0) > 1e-12:
                return None
            g_row.append(oy)
            s_row.append(float(np.sign(link.axis[2])))
            o_row.append(link.origin_position[:2])
            c_row.append(link.com[:2])
            m_row.append(link.mass)
            i_row.append(link.inertia[2, 2])
        gamma.append(g_row)
        sigma.append(s_row)
        origin.append(o_row)
        com.append(c_row)
        mass.append(m_row)
        izz.append(i_row)
    sigma_a = np.array(sigma)
    izz_a = np.array(izz)
    lower = np.tril(np.ones((n, n)))
    # sum_{i >= max(j,k)} Izz_i
    tail = np.cumsum(izz_a[:, ::-1], axis=1)[:, ::-1]  # tail[j] = sum_{i>=j}
    idx = np.maximum.outer(np.arange(n), np.arange(n))
    izz_matrix = sigma_a[:, :, None] * sigma_a[:, None, :] * tail[:, idx]
    return PlanarConstants(n, np.array(psi), np.array(base), np.array(gamma), sigma_a, np.array(origin),
                           np.array(com), np.array(mass), izz_matrix, np.array(tool), np.array(tool_yaw),
                           np.array(grasp), np.array(grasp_yaw), lower, np.array(ee_z), np.array(grasp_z))


@dataclass
class _Frames:
    """The part of :class:`~coop_dynamics.kinematics.ArmFrames` the closed-chain code reads."""

    ee_position: np.ndarray
    ee_rotation: np.ndarray


def _rot_z(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(np.shape(angle) + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def planar_chain_terms(system: System, consts: PlanarConstants, q: np.ndarray, dq: np.ndarray):
    """:class:`~coop_dynamics.closed_chain.ChainTerms` of a planar system at ``(q, dq)`` ``(..., N)``."""
    from .closed_chain import ChainTerms
    from .gibbs_appell import ArmDynamics

    c = consts
    r, n = len(system.arms), c.n
    batch = q.shape[:-1]
    qa = q.reshape(batch + (r, n))
    dqa = dq.reshape(batch + (r, n))
    # --- link angles and positions (forward kinematics)
    phi = c.psi[:, None] + np.cumsum(c.gamma + c.sigma * qa, axis=-1)  # (..., r, n)
    cp, sp = np.cos(phi), np.sin(phi)
    phi_prev = np.concatenate([np.broadcast_to(c.psi[:, None], batch + (r, 1)), phi[..., :-1]], -1)
    cpp, spp = np.cos(phi_prev), np.sin(phi_prev)
    ox, oy = c.origin[..., 0], c.origin[..., 1]
    px = c.base[:, 0:1] + np.cumsum(cpp * ox - spp * oy, axis=-1)
    py = c.base[:, 1:2] + np.cumsum(spp * ox + cpp * oy, axis=-1)
    cx = px + cp * c.com[..., 0] - sp * c.com[..., 1]
    cy = py + sp * c.com[..., 0] + cp * c.com[..., 1]
    cn, sn = cp[..., -1], sp[..., -1]
    ex = px[..., -1] + cn * c.tool[:, 0] - sn * c.tool[:, 1]
    ey = py[..., -1] + sn * c.tool[:, 0] + cn * c.tool[:, 1]
    phi_e = phi[..., -1] + c.tool_yaw
    # --- rates and the Jacobians
    w = np.cumsum(c.sigma * dqa, axis=-1)  # (..., r, n)
    jx = -c.sigma * (ey[..., None] - py)
    jy = c.sigma * (ex[..., None] - px)
    jw = np.broadcast_to(c.sigma, jx.shape)
    # COM partials d a_ci / d ddq_j, (..., r, i, j)
    jvx = -c.sigma[:, None, :] * (cy[..., :, None] - py[..., None, :]) * c.lower
    jvy = c.sigma[:, None, :] * (cx[..., :, None] - px[..., None, :]) * c.lower
    mjvx = c.mass[..., None] * jvx
    mjvy = c.mass[..., None] * jvy
    inertia = np.swapaxes(mjvx, -1, -2) @ jvx + np.swapaxes(mjvy, -1, -2) @ jvy + c.izz_matrix
    # --- bias accelerations (ddq = 0): running sum of centripetal terms
    w2 = w * w
    incx = -w2[..., :-1] * (px[..., 1:] - px[..., :-1])
    incy = -w2[..., :-1] * (py[..., 1:] - py[..., :-1])
    apx = np.concatenate([np.zeros(batch + (r, 1)), np.cumsum(incx, axis=-1)], -1)
    apy = np.concatenate([np.zeros(batch + (r, 1)), np.cumsum(incy, axis=-1)], -1)
    g = system.gravity
    acx = apx - w2 * (cx - px) - g[0]
    acy = apy - w2 * (cy - py) - g[1]
    remaining = -(np.swapaxes(mjvx, -1, -2) @ acx[..., None] + np.swapaxes(mjvy, -1, -2) @ acy[..., None])[..., 0]
    aex = apx[..., -1] - w2[..., -1] * (ex - px[..., -1])
    aey = apy[..., -1] - w2[..., -1] * (ey - py[..., -1])
    # --- reduced task-space quantities, (..., r, 3, n) and (..., r, 3)
    jac3 = np.stack([jx, jy, jw], -2)
    jdq3 = np.stack([aex, aey, np.zeros_like(aex)], -1)
    vx = np.sum(jx * dqa, -1)
    vy = np.sum(jy * dqa, -1)
    we = w[..., -1]
    # grasp vectors s_m (EE -> C) and grasp matrices
    ce, se = np.cos(phi_e), np.sin(phi_e)
    sx = ce * c.grasp[:, 0] - se * c.grasp[:, 1]
    sy = se * c.grasp[:, 0] + ce * c.grasp[:, 1]
    s3 = np.stack([sx, sy, np.broadcast_to(c.grasp_z, sx.shape)], -1)
    grasp = np.zeros(batch + (r, 3, 3))
    grasp[..., 0, 0] = grasp[..., 1, 1] = grasp[..., 2, 2] = 1.0
    grasp_inv = grasp.copy()
    grasp[..., 2, 0] = sy
    grasp[..., 2, 1] = -sx
    grasp_inv[..., 2, 0] = -sy
    grasp_inv[..., 2, 1] = sx
    omega_c = we[..., 0]
    om2 = omega_c * omega_c
    beta = np.stack([-om2[..., None] * sx, -om2[..., None] * sy, np.zeros_like(sx)], -1)
    # object: merged into arm 1
    sx1, sy1 = sx[..., 0], sy[..., 0]
    j1 = jac3[..., 0, :, :]
    jc = np.stack([j1[..., 0, :] - sy1[..., None] * j1[..., 2, :], j1[..., 1, :] + sx1[..., None] * j1[..., 2, :],
                   j1[..., 2, :]], -2)
    b1 = jdq3[..., 0, :] + beta[..., 0, :]
    c1 = np.stack([b1[..., 0] - sy1 * b1[..., 2], b1[..., 1] + sx1 * b1[..., 2], b1[..., 2]], -1)
    m_obj = system.obj.mass
    object_mass = np.zeros(batch + (3, 3))
    object_mass[..., 0, 0] = object_mass[..., 1, 1] = m_obj
    object_mass[..., 2, 2] = system.obj.inertia[2, 2]
    object_bias = np.zeros(batch + (3,))
    object_bias[..., 0] = -m_obj * g[0]
    object_bias[..., 1] = -m_obj * g[1]
    phi_c = phi_e[..., 0] + c.grasp_yaw[0]
    rot_c = _rot_z(phi_c)
    omega3 = np.zeros(batch + (3,))
    omega3[..., 2] = omega_c
    v_c = np.einsum("...ij,...j->...i", jc, dqa[..., 0, :])
    # per-arm records with 6-D kinematics (zeros out of the plane)
    rot_e = _rot_z(phi_e)
    arms = []
    for k in range(r):
        jac6 = np.zeros(batch + (6, n))
        jac6[..., 0, :] = jx[..., k, :]
        jac6[..., 1, :] = jy[..., k, :]
        jac6[..., 5, :] = jw[..., k, :]
        jdq6 = np.zeros(batch + (6,))
        jdq6[..., 0] = aex[..., k]
        jdq6[..., 1] = aey[..., k]
        vel6 = np.zeros(batch + (6,))
        vel6[..., 0] = vx[..., k]
        vel6[..., 1] = vy[..., k]
        vel6[..., 5] = we[..., k]
        pos = np.zeros(batch + (3,))
        pos[..., 0] = ex[..., k]
        pos[..., 1] = ey[..., k]
        pos[..., 2] = c.ee_z[k]
        arms.append(ArmDynamics(inertia[..., k, :, :], remaining[..., k, :], _Frames(pos, rot_e[..., k, :, :]),
                                jac6, jdq6, vel6))
    return ChainTerms(arms, s3, grasp, grasp_inv, [jac3[..., k, :, :] for k in range(r)],
                      [jdq3[..., k, :] for k in range(r)], beta, rot_c, omega3, v_c, object_mass, object_bias, jc, c1)
