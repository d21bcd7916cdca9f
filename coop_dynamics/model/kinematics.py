"""Kinematics of the arms and the grasp (paper eqs. 1-8, 13-16, 23-24).

Frames and ordering:

* Twists are ``[v; w]`` (linear velocity of a point, then angular velocity) and wrenches
  ``[f; n]`` (force, then moment about that point), both in world coordinates.
* ``s_m`` is the vector from arm m's end-effector origin to the object's centre C (world).
* The planar workspace keeps rows ``(0, 1, 5)`` = ``(x, y, theta_z)`` of every 6-D quantity.

All functions take joint arrays shaped ``(..., n)`` and return arrays with the same leading
batch dimensions, so one call serves one sample or a whole trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coop_dynamics.errors import LoopClosureError
from coop_dynamics.model.rotations import axis_angle_matrix, cross, rotation_log, skew
from coop_dynamics.model.system import Arm, System


@dataclass
class ArmFrames:
    """World-frame placement of every link of one arm at joint angles ``q`` (shape ``(..., n)``).

    Attributes:
        rotation: ``(..., n, 3, 3)`` joint frame orientations.
        origin: ``(..., n, 3)`` joint frame origins (points on the joint axes), m.
        axis: ``(..., n, 3)`` joint axes, unit.
        com: ``(..., n, 3)`` link centres of mass, m.
        inertia: ``(..., n, 3, 3)`` link inertia tensors about their COM, world axes, kg m^2.
        ee_position: ``(..., 3)`` end-effector origin, m.
        ee_rotation: ``(..., 3, 3)`` end-effector orientation.
    """

    rotation: np.ndarray
    origin: np.ndarray
    axis: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    ee_position: np.ndarray
    ee_rotation: np.ndarray


def arm_frames(arm: Arm, q: np.ndarray) -> ArmFrames:
    """Forward kinematics of one arm: every joint frame, COM and the end effector.

    ``T_i = T_{i-1} * origin_i * Rot(axis_i, q_i)``, with ``T_0`` the base pose.
    """
    q = np.asarray(q, dtype=float)
    batch = q.shape[:-1]
    n = arm.dof
    if q.shape[-1] != n:
        raise ValueError(f"arm {arm.name}: expected {n} joint angles, got {q.shape[-1]}")
    rot = np.empty(batch + (n, 3, 3))
    org = np.empty(batch + (n, 3))
    axs = np.empty(batch + (n, 3))
    com = np.empty(batch + (n, 3))
    ine = np.empty(batch + (n, 3, 3))
    r_prev = np.broadcast_to(arm.base_rotation, batch + (3, 3))
    p_prev = np.broadcast_to(arm.base_position, batch + (3,))
    for i, link in enumerate(arm.links):
        p_i = p_prev + r_prev @ link.origin_position
        r_fixed = r_prev @ link.origin_rotation
        r_i = r_fixed @ axis_angle_matrix(link.axis, q[..., i])
        rot[..., i, :, :] = r_i
        org[..., i, :] = p_i
        axs[..., i, :] = r_fixed @ link.axis
        com[..., i, :] = p_i + r_i @ link.com
        ine[..., i, :, :] = r_i @ link.inertia @ np.swapaxes(r_i, -1, -2)
        r_prev, p_prev = r_i, p_i
    ee_p = p_prev + r_prev @ arm.tool_position
    ee_r = r_prev @ arm.tool_rotation
    return ArmFrames(rot, org, axs, com, ine, ee_p, ee_r)


def point_jacobian(frames: ArmFrames, point: np.ndarray, upto: int) -> np.ndarray:
    """6 x n geometric Jacobian ``[dv/dq; dw/dq]`` of a point moving with link ``upto`` (0-based).

    Column j is ``[z_j x (point - p_j); z_j]`` for j <= upto, zero after.
    """
    n = frames.axis.shape[-2]
    batch = frames.axis.shape[:-2]
    jac = np.zeros(batch + (6, n))
    z = frames.axis[..., : upto + 1, :]
    r = point[..., None, :] - frames.origin[..., : upto + 1, :]
    jac[..., :3, : upto + 1] = np.swapaxes(cross(z, r), -1, -2)
    jac[..., 3:, : upto + 1] = np.swapaxes(z, -1, -2)
    return jac


def end_effector_jacobian(frames: ArmFrames) -> np.ndarray:
    """J_m: 6 x n Jacobian of the end-effector twist (origin velocity, angular velocity), world frame."""
    n = frames.axis.shape[-2]
    return point_jacobian(frames, frames.ee_position, n - 1)


@dataclass
class ArmMotion:
    """Velocities and accelerations of one arm propagated base to tip (the recursion of eq. 9).

    Attributes:
        omega: ``(..., n, 3)`` link angular velocities.
        alpha: ``(..., n, 3)`` link angular accelerations.
        com_acceleration: ``(..., n, 3)`` link COM accelerations (include the base's -g).
        ee_velocity: ``(..., 6)`` end-effector twist.
        ee_acceleration: ``(..., 6)`` end-effector ``[a; alpha]`` (classical point acceleration).
    """

    omega: np.ndarray
    alpha: np.ndarray
    com_acceleration: np.ndarray
    ee_velocity: np.ndarray
    ee_acceleration: np.ndarray


def propagate_motion(
    frames: ArmFrames, dq: np.ndarray, ddq: np.ndarray | None, base_acceleration: np.ndarray
) -> ArmMotion:
    """Recursive propagation of angular velocity/acceleration and point accelerations.

    For link i with joint axis z_i at origin p_i (world frame):
        w_i = w_{i-1} + z_i dq_i
        alpha_i = alpha_{i-1} + z_i ddq_i + w_{i-1} x z_i dq_i
        a_{p_i} = a_{p_{i-1}} + alpha_{i-1} x (p_i - p_{i-1}) + w_{i-1} x (w_{i-1} x (p_i - p_{i-1}))
        a_{c_i} = a_{p_i} + alpha_i x (c_i - p_i) + w_i x (w_i x (c_i - p_i))
    Each recursion is a running sum of increments that depend only on the previous link's
    state, so it is evaluated for all links at once with ``cumsum`` (same numbers, fewer calls).
    The base moves with ``base_acceleration`` (gravity enters as an upward base acceleration -g).
    With ``ddq = None`` (zero) the result is the velocity-product ("bias") part used for J-dot q-dot.
    """
    dq = np.asarray(dq, dtype=float)
    z = frames.axis
    p = frames.origin
    zq = z * dq[..., None]
    w = np.cumsum(zq, axis=-2)
    w_prev = w - zq
    dal = cross(w_prev, zq)
    if ddq is not None:
        dal = dal + z * np.asarray(ddq, dtype=float)[..., None]
    al = np.cumsum(dal, axis=-2)
    al_prev = al - dal
    d = p[..., 1:, :] - p[..., :-1, :]
    wp = w_prev[..., 1:, :]
    inc = cross(al_prev[..., 1:, :], d) + cross(wp, cross(wp, d))
    a_p = np.empty(p.shape)
    a_p[..., 0, :] = base_acceleration
    a_p[..., 1:, :] = np.asarray(base_acceleration, dtype=float) + np.cumsum(inc, axis=-2)
    # COMs of every link, and the end effector as one more point of the last link
    n = p.shape[-2]
    pts = np.concatenate([frames.com, frames.ee_position[..., None, :]], -2) - np.concatenate([p, p[..., -1:, :]], -2)
    idx = np.r_[np.arange(n), n - 1]
    w_e, al_e = w[..., idx, :], al[..., idx, :]
    a_pts = a_p[..., idx, :] + cross(al_e, pts) + cross(w_e, cross(w_e, pts))
    v_ee = np.sum(cross(z, frames.ee_position[..., None, :] - p) * dq[..., None], axis=-2)
    return ArmMotion(
        w,
        al,
        a_pts[..., :n, :],
        np.concatenate([v_ee, w[..., -1, :]], -1),
        np.concatenate([a_pts[..., n, :], al[..., -1, :]], -1),
    )


def jacobian_dot_qdot(frames: ArmFrames, dq: np.ndarray) -> np.ndarray:
    """J-dot q-dot of the end effector: its acceleration when ddq = 0 and the base is still, ``(..., 6)``."""
    return propagate_motion(frames, dq, None, np.zeros(3)).ee_acceleration


# --------------------------------------------------------------------------- grasp


def grasp_vector(arm: Arm, frames: ArmFrames) -> np.ndarray:
    """s_m: from the end-effector origin to the object's centre C, world frame, ``(..., 3)``."""
    return frames.ee_rotation @ arm.grasp_position


def grasp_matrix_6d(s: np.ndarray) -> np.ndarray:
    """W_m = [[I, 0], [-[s_m]x, I]] (eq. 2): maps the grasp wrench ``[f; n]`` to the wrench at C."""
    s = np.asarray(s, dtype=float)
    w = np.zeros(s.shape[:-1] + (6, 6))
    w[..., :3, :3] = np.eye(3)
    w[..., 3:, 3:] = np.eye(3)
    w[..., 3:, :3] = -skew(s)
    return w


def grasp_matrix_inverse_6d(s: np.ndarray) -> np.ndarray:
    """W_m^-1 = [[I, 0], [[s_m]x, I]]."""
    return grasp_matrix_6d(-np.asarray(s, dtype=float))


def grasp_matrix(system: System, s: np.ndarray) -> np.ndarray:
    """W = [W_1 ... W_r] (eq. 3), ``(..., d, r d)``, from the grasp vectors ``s`` of shape ``(..., r, 3)``."""
    rows = list(system.task_rows)
    wm = grasp_matrix_6d(s)[..., rows, :][..., rows]  # (..., r, d, d)
    return np.concatenate([wm[..., k, :, :] for k in range(wm.shape[-3])], axis=-1)


def grasp_pseudo_inverse(system: System, s: np.ndarray) -> np.ndarray:
    """W^+ = (1/r) [W_1^-1; ...; W_r^-1] (eq. 8 generalised to r arms), ``(..., r d, d)``.

    Each arm carries an equal share of the object's wrench referred to C; W W^+ = I.
    """
    rows = list(system.task_rows)
    r = s.shape[-2]
    wi = grasp_matrix_inverse_6d(s)[..., rows, :][..., rows]
    return np.concatenate([wi[..., k, :, :] for k in range(r)], axis=-2) / r


def grasp_moore_penrose(system: System, s: np.ndarray) -> np.ndarray:
    """The Moore-Penrose inverse of W, ``W^T (W W^T)^-1``, ``(..., r d, d)``: another right inverse.

    ``F = W^T (W W^T)^-1 Y`` is the grasp wrench of least Euclidean norm ||F|| that gives Y, with
    forces (N) and moments (N m) added in one norm, so it depends on the length unit; it is what a
    numerical ``pinv(W)`` returns. It is orthogonal to the null space of W (``V^T F = 0``), unlike
    the paper's equal split :func:`grasp_pseudo_inverse` (which is orthogonal in the metric of
    ``blockdiag(W_m^T W_m)``). W W^T is ``sum_m W_m W_m^T``: positive definite for every grasp.
    """
    w = grasp_matrix(system, s)
    wt = np.swapaxes(w, -1, -2)
    return wt @ np.linalg.inv(w @ wt)


def grasp_null_space(system: System, s: np.ndarray) -> np.ndarray:
    """V: basis of the null space of W (eq. 8), ``(..., r d, (r-1) d)``.

    Column block k (k = 2..r) is ``[-W_1^-1; 0; ...; W_k^-1 (row block k); ...; 0]``; for two arms
    this is the paper's ``V = [-W_1^-1; W_2^-1]``. ``V F_I`` are the internal wrenches.
    """
    rows = list(system.task_rows)
    r = s.shape[-2]
    d = len(rows)
    wi = grasp_matrix_inverse_6d(s)[..., rows, :][..., rows]
    v = np.zeros(s.shape[:-2] + (r * d, (r - 1) * d))
    for k in range(1, r):
        v[..., 0:d, (k - 1) * d : k * d] = -wi[..., 0, :, :]
        v[..., k * d : (k + 1) * d, (k - 1) * d : k * d] = wi[..., k, :, :]
    return v


def internal_wrench(system: System, s: np.ndarray, grasp_wrenches: np.ndarray) -> np.ndarray:
    """F_I of a set of grasp wrenches F (eq. 8): the coordinates of F in V, ``(..., (r-1) d)``.

    Solves ``F = W^+ F_C + V F_I`` (``[W^+ V]`` is square and invertible). For two arms
    ``F_I = (W_2 F_2 - W_1 F_1) / 2``: zero exactly when the arms only move the object.

    Args:
        s: grasp vectors ``(..., r, 3)``.
        grasp_wrenches: F stacked ``(..., r d)``, wrench of each arm on the object at its grasp point.
    """
    basis = np.concatenate([grasp_pseudo_inverse(system, s), grasp_null_space(system, s)], axis=-1)
    coords = np.linalg.solve(basis, np.asarray(grasp_wrenches, dtype=float)[..., None])[..., 0]
    return coords[..., system.task_dim :]


# --------------------------------------------------------------------------- system level


def end_effector_poses(system: System, q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(position, rotation) of every arm's end effector at stacked joint angles ``q``."""
    return [
        (f.ee_position, f.ee_rotation)
        for f in (arm_frames(arm, q[..., sl]) for arm, sl in zip(system.arms, system.arm_slices))
    ]


def object_poses_from_arms(system: System, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The object's pose implied by each arm's grasp: positions ``(..., r, 3)``, rotations ``(..., r, 3, 3)``."""
    ps, rs = [], []
    for arm, sl in zip(system.arms, system.arm_slices):
        f = arm_frames(arm, np.asarray(q, dtype=float)[..., sl])
        ps.append(f.ee_position + f.ee_rotation @ arm.grasp_position)
        rs.append(f.ee_rotation @ arm.grasp_rotation)
    return np.stack(ps, -2), np.stack(rs, -3)


def object_pose(system: System, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object pose (C position, orientation) through arm 1 (the paper's reference arm)."""
    p, r = object_poses_from_arms(system, q)
    return p[..., 0, :], r[..., 0, :, :]


def loop_closure_residual(system: System, q: np.ndarray) -> np.ndarray:
    """Loop-closure residual ``(..., r-1, 6)``: object pose through arm m minus through arm 1.

    Rows ``[dp; dtheta]``: position difference (m) and rotation vector of ``R_1^T R_m`` in world
    axes (rad). Zero when the chain is closed.
    """
    p, r = object_poses_from_arms(system, q)
    dp = p[..., 1:, :] - p[..., :1, :]
    rel = r[..., 1:, :, :] @ np.swapaxes(r[..., :1, :, :], -1, -2)
    return np.concatenate([dp, rotation_log(rel)], -1)


def loop_closure_error(system: System, q: np.ndarray) -> float:
    """Largest loop-closure error over arms and samples (max of metres and radians)."""
    res = loop_closure_residual(system, q)[..., list(system.task_rows)]
    return float(np.max(np.abs(res))) if res.size else 0.0


def check_loop_closure(system: System, q: np.ndarray, tolerance: float) -> None:
    """Raise :class:`LoopClosureError` when the loop is open by more than ``tolerance``."""
    err = loop_closure_error(system, q)
    if not err <= tolerance:
        raise LoopClosureError(
            f"joint positions do not close the loop through the object: error {err:.3g} (tolerance {tolerance:g})"
        )


def object_pose_and_twist(
    system: System, q: np.ndarray, dq: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pose and world-frame twist of the object's centre C through arm 1 (eq. 13).

    The pose is computed exactly as :func:`coop_dynamics.model.kinematics.object_pose`
    (``p_C = p_e + R_e s``, ``R_C = R_e R_grasp``); the twist is ``v_C = v_e + w x s_1`` with
    ``[v_e; w] = J_1 dq_1``. Only arm 1's kinematics are evaluated (no dynamics terms).

    Returns:
        ``(p_C (3,) m, R_C (3, 3), v_C (3,) m/s, w (3,) rad/s)``.
    """
    arm = system.arms[0]
    sl = system.arm_slices[0]
    frames = arm_frames(arm, q[sl])
    s1 = frames.ee_rotation @ arm.grasp_position
    p_c = frames.ee_position + s1
    r_c = frames.ee_rotation @ arm.grasp_rotation
    twist = end_effector_jacobian(frames) @ dq[sl]
    w = twist[3:]
    return p_c, r_c, twist[:3] + cross(w, s1), w
