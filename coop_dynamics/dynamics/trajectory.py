"""Object reference paths and the closed-chain inverse kinematics that turns them into joint motion.

An :class:`ObjectPath` is the pose, twist and acceleration of the object's centre C over time
(world frame; twists ``[v_C; w]``, accelerations ``[a_C; dw]``). :func:`closed_chain_ik` finds,
for every sample, each arm's joint angles that put its end effector on its grasp of the object
(damped least squares, continuing from the previous sample), then the rates and accelerations
from the grasp kinematics (eqs. 13-16): ``J_m dq_m = W_m^T v`` and
``J_m ddq_m = W_m^T a - beta_m - Jdot_m dq_m``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coop_dynamics.errors import SingularConfigurationError, TrajectoryError
from coop_dynamics.model.kinematics import arm_frames, end_effector_jacobian, grasp_matrix_6d, jacobian_dot_qdot
from coop_dynamics.model.system import System
from coop_dynamics.model.rotations import cross, rotation_exp, rotation_log
from coop_dynamics.dynamics.simulation import Trajectory


@dataclass
class ObjectPath:
    """Motion of the object's centre C, world frame.

    Attributes:
        t: ``(T,)`` s.
        position: ``(T, 3)`` m.
        rotation: ``(T, 3, 3)``.
        velocity: ``(T, 6)`` ``[v_C; w]``.
        acceleration: ``(T, 6)`` ``[a_C; dw]``.
    """

    t: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def quintic_path(p0: np.ndarray, r0: np.ndarray, p1: np.ndarray, r1: np.ndarray, duration: float, dt: float,
                 start_time: float = 0.0, hold: float = 0.0) -> ObjectPath:
    """Point-to-point move, quintic in pose: zero velocity and acceleration at both ends.

    Position ``p0 + s(tau) (p1 - p0)`` and orientation ``R0 exp(s(tau) log(R0^T R1))`` with
    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``, ``tau = t / duration``; then ``hold`` seconds at rest.
    """
    if not duration > 0 or not dt > 0:
        raise TrajectoryError("duration and dt must be > 0")
    n = int(round((duration + hold) / dt)) + 1
    t = np.arange(n) * dt
    tau = np.clip(t / duration, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = np.where(t <= duration, (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration, 0.0)
    dds = np.where(t <= duration, (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2, 0.0)
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    r0, r1 = np.asarray(r0, float), np.asarray(r1, float)
    dp = p1 - p0
    rel = rotation_log(r0.T @ r1)  # body-fixed axis * angle
    axis_world = r0 @ rel
    pos = p0 + s[:, None] * dp
    rot = r0 @ rotation_exp(s[:, None] * rel)
    vel = np.concatenate([ds[:, None] * dp, ds[:, None] * axis_world], -1)
    acc = np.concatenate([dds[:, None] * dp, dds[:, None] * axis_world], -1)
    return ObjectPath(t + start_time, pos, rot, vel, acc)


def object_path_from_joints(system: System, traj: Trajectory) -> ObjectPath:
    """The object's motion implied by a joint trajectory (through arm 1, eq. 13)."""
    from coop_dynamics.dynamics.closed_chain import chain_terms

    terms = chain_terms(system, traj.q, traj.dq)
    a1 = terms.arms[0]
    arm = system.arms[0]
    s1 = terms.s[..., 0, :]
    pos = a1.frames.ee_position + s1
    rot = a1.frames.ee_rotation @ arm.grasp_rotation
    sl = system.arm_slices[0]
    v_e = a1.ee_velocity
    w = v_e[..., 3:]
    v_c = np.concatenate([v_e[..., :3] + cross(w, s1), w], -1)
    a_e = np.einsum("...ij,...j->...i", a1.jacobian, traj.ddq[..., sl]) + a1.jdot_qdot
    dw = a_e[..., 3:]
    a_c = np.concatenate([a_e[..., :3] + cross(dw, s1) + cross(w, cross(w, s1)), dw], -1)
    return ObjectPath(np.asarray(traj.t, float), pos, rot, v_c, a_c)


def _arm_ik(system: System, k: int, p_target: np.ndarray, r_target: np.ndarray, q_start: np.ndarray,
            tolerance: float, max_iterations: int, damping: float) -> np.ndarray:
    arm = system.arms[k]
    rows = list(system.task_rows)
    q = np.array(q_start, dtype=float)
    err_norm = np.inf
    for _ in range(max_iterations):
        f = arm_frames(arm, q)
        err = np.concatenate([p_target - f.ee_position, rotation_log(r_target @ f.ee_rotation.T)])[rows]
        err_norm = float(np.max(np.abs(err)))
        if err_norm <= tolerance:
            return q
        jac = end_effector_jacobian(f)[rows]
        jjt = jac @ jac.T
        lam2 = damping**2 * (1.0 if err_norm > 1e-6 else 0.0)
        q = q + jac.T @ np.linalg.solve(jjt + lam2 * np.eye(len(rows)), err)
    raise TrajectoryError(
        f"inverse kinematics of {arm.name} did not converge (pose error {err_norm:.3g}); "
        "the object path leaves the arm's reach or passes a singularity"
    )


def closed_chain_ik(system: System, path: ObjectPath, q_start: np.ndarray | None = None, tolerance: float = 1e-12,
                    max_iterations: int = 50, damping: float = 1e-3, max_condition: float = 1e8) -> Trajectory:
    """Joint trajectory of every arm that follows the object path with the loop closed.

    Args:
        system: the system.
        path: the object's motion.
        q_start: where to start the first sample's search (default: the config's initial positions).
        tolerance: pose error accepted, m / rad.
        max_condition: a Jacobian more ill-conditioned than this raises
            :class:`~coop_dynamics.errors.SingularConfigurationError`.

    Raises:
        TrajectoryError: a pose is out of reach. SingularConfigurationError: singular Jacobian.
    """
    n_t = len(path.t)
    rows = list(system.task_rows)
    q = np.empty((n_t, system.dof))
    q_prev = np.array(system.initial_positions if q_start is None else q_start, dtype=float)
    for i in range(n_t):
        for k, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
            r_e = path.rotation[i] @ arm.grasp_rotation.T
            p_e = path.position[i] - r_e @ arm.grasp_position
            try:
                q[i, sl] = _arm_ik(system, k, p_e, r_e, q_prev[sl], tolerance, max_iterations, damping)
            except TrajectoryError as exc:
                raise TrajectoryError(f"sample {i} (t = {path.t[i]:.4f} s): {exc}") from None
        q_prev = q[i]
    dq = np.empty_like(q)
    ddq = np.empty_like(q)
    for k, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
        f = arm_frames(arm, q[:, sl])
        jac = end_effector_jacobian(f)[:, rows, :]
        cond = np.linalg.cond(jac)
        worst = int(np.argmax(cond))
        if not cond[worst] < max_condition:
            raise SingularConfigurationError(f"J[{arm.name}]", float(cond[worst]), worst)
        s = f.ee_rotation @ arm.grasp_position
        wt = np.swapaxes(grasp_matrix_6d(s), -1, -2)
        v_e = np.einsum("...ij,...j->...i", wt, path.velocity)[:, rows]
        dq[:, sl] = _solve_rows(jac, v_e)
        w = path.velocity[:, 3:]
        beta = np.concatenate([cross(w, cross(w, s)), np.zeros_like(s)], -1)
        jdq = jacobian_dot_qdot(f, dq[:, sl])
        a_e = (np.einsum("...ij,...j->...i", wt, path.acceleration) - beta - jdq)[:, rows]
        ddq[:, sl] = _solve_rows(jac, a_e)
    return Trajectory(np.asarray(path.t, float), q, dq, ddq, system.joint_names)


def _solve_rows(jac: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Minimum-norm solution of ``jac x = rhs`` for each sample (square: exact)."""
    if jac.shape[-1] == jac.shape[-2]:
        return np.linalg.solve(jac, rhs[..., None])[..., 0]
    return np.einsum("...ij,...j->...i", np.linalg.pinv(jac), rhs)


def path_rates(t: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twist and acceleration ``(T, 6)`` ``[v_C; w]``, ``[a_C; dw]`` of a pose sequence, by differences.

    For a reference that carries poses only: second-order differences on the (possibly uneven)
    time axis, one-sided at the ends (``numpy.gradient``); the angular rate from the rotation
    vectors of neighbouring relative rotations, ``w_k ~ log(R_{k+1} R_{k-1}^T) / (t_{k+1} - t_{k-1})``
    (world axes). Exact for poses linear in time; O(dt^2) inside otherwise.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        raise TrajectoryError("path_rates needs at least two poses")
    position = np.asarray(position, dtype=float)
    rotation = np.asarray(rotation, dtype=float)
    lin = np.gradient(position, t, axis=0, edge_order=1)
    ang = np.empty_like(lin)
    if t.size == 2:
        ang[:] = rotation_log(rotation[1] @ rotation[0].T) / (t[1] - t[0])
    else:
        ang[1:-1] = rotation_log(rotation[2:] @ np.swapaxes(rotation[:-2], -1, -2)) / (t[2:] - t[:-2])[:, None]
        ang[0] = rotation_log(rotation[1] @ rotation[0].T) / (t[1] - t[0])
        ang[-1] = rotation_log(rotation[-1] @ rotation[-2].T) / (t[-1] - t[-2])
    vel = np.concatenate([lin, ang], axis=1)
    return vel, np.gradient(vel, t, axis=0, edge_order=1)
