"""Arm dynamics by the recursive Gibbs-Appell formulation (paper eqs. 9-10).

The Gibbs function (the "acceleration energy") of link i is

    S_i = 1/2 m_i a_ci . a_ci + 1/2 alpha_i . (I_i alpha_i) + alpha_i . (w_i x I_i w_i) + (terms free of ddq)

with the COM acceleration a_ci and angular acceleration alpha_i propagated recursively from the
base (:func:`coop_dynamics.model.kinematics.propagate_motion`; gravity enters as an upward base
acceleration -g). Both are affine in the quasi-accelerations ddq:

    a_ci = sum_j (da_ci/dddq_j) ddq_j + a_ci|_(ddq=0),   da_ci/dddq_j = z_j x (c_i - p_j)  (j <= i)
    alpha_i = sum_j z_j ddq_j + alpha_i|_(ddq=0)

Gibbs-Appell's equations dS/dddq = generalised forces then read

    sum_i [ m_i (da_ci/dddq)^T a_ci + (dalpha_i/dddq)^T (I_i alpha_i + w_i x I_i w_i) ] = tau - J^T F

and split into the second derivative of S (the inertia matrix) and the rest:

    I_m(q) = d^2 S / dddq^2 = sum_i m_i Jv_i^T Jv_i + Jw_i^T I_i Jw_i
    Re_m(q, dq) = - dS/dddq |_(ddq=0)

so that ``I_m ddq = Re_m + tau - J_m^T F_m`` (eq. 10), F_m the wrench of the end effector on the object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coop_dynamics.model.kinematics import ArmFrames, arm_frames, end_effector_jacobian, propagate_motion
from coop_dynamics.model.rotations import cross
from coop_dynamics.model.system import Arm


@dataclass
class ArmDynamics:
    """Terms of eq. (10) for one arm at a state, with the kinematics computed on the way.

    Attributes:
        inertia: I_m, ``(..., n, n)``, kg m^2.
        remaining: Re_m (gravity, Coriolis, centripetal, on the right-hand side), ``(..., n)``, N m.
        frames: link placements (:class:`ArmFrames`).
        jacobian: J_m, ``(..., 6, n)``.
        jdot_qdot: J-dot q-dot of the end effector, ``(..., 6)``.
        ee_velocity: end-effector twist ``(..., 6)``.
    """

    inertia: np.ndarray
    remaining: np.ndarray
    frames: ArmFrames
    jacobian: np.ndarray
    jdot_qdot: np.ndarray
    ee_velocity: np.ndarray


def _com_partials(frames: ArmFrames) -> np.ndarray:
    """d a_ci / d ddq_j = z_j x (c_i - p_j) for j <= i, else 0: ``(..., n_links, n_joints, 3)``."""
    z = frames.axis[..., None, :, :]  # (..., 1, n, 3) joint j
    r = frames.com[..., :, None, :] - frames.origin[..., None, :, :]  # (..., i, j, 3)
    partial = cross(z, r)
    n = frames.axis.shape[-2]
    mask = np.tril(np.ones((n, n)))  # j <= i
    return partial * mask[..., None]


def gibbs_function(arm: Arm, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, gravity: np.ndarray) -> np.ndarray:
    """The acceleration-dependent part of the Gibbs function S = sum_i S_i, ``(...)`` (J/s^2 per kg m^2...).

    Provided so tests can differentiate S numerically and check :func:`arm_dynamics`
    against the formulation itself.
    """
    frames = arm_frames(arm, q)
    motion = propagate_motion(frames, dq, ddq, -np.asarray(gravity, dtype=float))
    masses = np.array([link.mass for link in arm.links])
    a = motion.com_acceleration
    al = motion.alpha
    w = motion.omega
    iw = np.einsum("...ij,...j->...i", frames.inertia, w)
    ial = np.einsum("...ij,...j->...i", frames.inertia, al)
    s = 0.5 * masses * np.sum(a * a, -1) + 0.5 * np.sum(al * ial, -1) + np.sum(al * cross(w, iw), -1)
    return np.sum(s, -1)


def arm_dynamics(arm: Arm, q: np.ndarray, dq: np.ndarray, gravity: np.ndarray) -> ArmDynamics:
    """I_m(q) and Re_m(q, dq) of eq. (10) by recursive Gibbs-Appell, with J_m and J-dot q-dot.

    Args:
        arm: the arm.
        q, dq: joint angles (rad) and rates (rad/s), ``(..., n)``.
        gravity: gravity vector in the world (m/s^2), e.g. ``[0, 0, -9.81]``.
    """
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    frames = arm_frames(arm, q)
    masses = np.array([link.mass for link in arm.links])
    # accelerations with ddq = 0: velocity products and gravity (base accelerating upward by -g)
    bias = propagate_motion(frames, dq, None, -np.asarray(gravity, dtype=float))
    jv = _com_partials(frames)  # (..., i, j, 3) = d a_ci / d ddq_j
    n = arm.dof
    jw = np.swapaxes(frames.axis, -1, -2)[..., None, :, :] * np.tril(np.ones((n, n)))[:, None, :]  # (..., i, 3, j)
    # second derivative of S: the inertia matrix
    inertia = np.einsum("i,...ija,...ika->...jk", masses, jv, jv)
    inertia = inertia + np.einsum("...iaj,...iab,...ibk->...jk", jw, frames.inertia, jw)
    # first derivative at ddq = 0
    w = bias.omega
    iw = np.einsum("...iab,...ib->...ia", frames.inertia, w)
    rot_term = np.einsum("...iab,...ib->...ia", frames.inertia, bias.alpha) + cross(w, iw)
    ds = np.einsum("i,...ija,...ia->...j", masses, jv, bias.com_acceleration)
    ds = ds + np.einsum("...iaj,...ia->...j", jw, rot_term)
    jac = end_effector_jacobian(frames)
    # the base's upward acceleration -g translates every point alike: remove it for J-dot q-dot
    jdot_qdot = bias.ee_acceleration.copy()
    jdot_qdot[..., :3] += np.asarray(gravity, dtype=float)
    return ArmDynamics(inertia, -ds, frames, jac, jdot_qdot, bias.ee_velocity)
