"""The closed-chain inverse kinematics: the joint motion of every arm that carries the object along a path.

For every sample of an :class:`~coop_dynamics.dynamics.trajectory.ObjectPath` and every arm, the joint
angles that put the end effector on its grasp of the object pose, then the rates and accelerations from
the grasp kinematics (eqs. 13-16), ``J_m dq_m = W_m^T v`` and ``J_m ddq_m = W_m^T a - beta_m - Jdot_m dq_m``:
``dq`` the minimum-norm rate and ``ddq`` its time derivative. For a redundant arm (7 joints, 6 task rows)
that derivative is not the minimum-norm acceleration: differentiating ``dq = J^T y`` adds
``(I - J^+ J) Jdot^T y``, without which ``ddq`` would not be the derivative of ``dq`` (3 % of the
accelerations on two Pandas) and the inverse dynamics of the path would be that of another motion.
Per sample and arm:

* target: ``R_e = R_C R_g^T``, ``p_e = p_C - R_e p_g`` (the grasp ``p_g, R_g`` in the end-effector frame);
* predictor: ``q = q_{i-1} + dq_{i-1} h + ddq_{i-1} h^2 / 2``, ``h = t_i - t_{i-1}`` (the first sample starts
  from ``q_start``): second order, so a redundant arm's null-space motion follows the resolved rates
  ``dq = J^+ v`` to O(h^2) and ``q``, ``dq``, ``ddq`` stay each other's derivatives;
* corrector: damped least squares on ``e = [p_e - p(q); log(R_e R(q)^T)]`` over the task rows,
  ``q += J^T (J J^T + lambda^2 I)^-1 e``, Levenberg-Marquardt style: a step that does not lower ``|e|`` is
  refused and ``lambda`` grows tenfold, a kept one shrinks it tenfold (from ``damping``); plain Newton once
  ``max|e| <= 1e-6``; until ``max|e| <= tolerance``;
* failures, named with the sample, its time and the arm: the pose is out of reach (the error stops where
  ``J^T e`` vanishes: the arm stretched toward it), no convergence within ``max_iterations``, or a Jacobian
  at least ``max_condition`` ill-conditioned (:class:`~coop_dynamics.errors.SingularConfigurationError`);
* joint position limits (the URDF's, a YAML arm's ``limits``): a joint that leaves them is refused, naming
  the joint, time and value (:class:`JointLimitError`).

:func:`closed_chain_ik` runs the whole loop over samples in the compiled kernel (``csrc/ik.c``, the GIL
released) when it is built; :func:`closed_chain_ik_reference` is the readable numpy twin, the same steps in
the same order (``test/test_inverse_kinematics.py`` holds them equal).
"""

from __future__ import annotations

import numpy as np

from coop_dynamics.dynamics.backend import CompiledBackend, backend_for
from coop_dynamics.dynamics.kernel import KERNEL_CONSTANTS, _ck
from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.dynamics.trajectory import ObjectPath
from coop_dynamics.errors import NonFiniteError, SingularConfigurationError, TrajectoryError
from coop_dynamics.model.kinematics import arm_frames, end_effector_jacobian, grasp_matrix_6d, jacobian_dot_qdot
from coop_dynamics.model.rotations import cross, rotation_log
from coop_dynamics.model.system import System

#: the corrector's constants (``csrc/ik.c``): the pose error below which it takes plain Newton steps, lambda
#: after a refused Newton step, lambda beyond which it gives up, and |J^T e| <= STATIONARY |J|_F |e| (stopped
#: at the closest pose: out of reach)
NEWTON_FROM, MIN_DAMPING, MAX_DAMPING, STATIONARY = 1e-6, 1e-6, 1e6, 1e-6


class InverseKinematicsError(TrajectoryError):
    """An object pose of the path has no joint solution for an arm.

    Attributes:
        sample, time: the path sample and its time, s.
        arm: the arm's name.
        reason: ``"unreachable"`` (out of the arm's reach) or ``"no_convergence"``.
        pose_error: the last pose error, m / rad.
    """

    def __init__(self, sample: int, time: float, arm: str, reason: str, pose_error: float, iterations: int) -> None:
        self.sample, self.time, self.arm, self.reason, self.pose_error = sample, float(time), arm, reason, pose_error
        what = (
            f"the object pose is out of reach of arm {arm!r} (closest pose error {pose_error:.3g})"
            if reason == "unreachable"
            else f"inverse kinematics of arm {arm!r} did not converge in {iterations} iterations "
            f"(pose error {pose_error:.3g}; the path passes a singularity or jumps)"
        )
        super().__init__(f"sample {sample} (t = {self.time:.4f} s): {what}")


class JointLimitError(TrajectoryError):
    """A joint of the trajectory leaves its position limits.

    Attributes:
        joint: the joint's name. sample, time: where it first does (s). value, lower, upper: rad.
    """

    def __init__(self, joint: str, sample: int, time: float, value: float, lower: float, upper: float) -> None:
        self.joint, self.sample, self.time, self.value, self.lower, self.upper = (
            joint,
            sample,
            time,
            value,
            lower,
            upper,
        )
        side = (
            f"above its upper limit {np.degrees(upper):.2f} deg"
            if value > upper
            else f"below its lower limit {np.degrees(lower):.2f} deg"
        )
        super().__init__(
            f"joint {joint!r} at t = {time:.4f} s (sample {sample}) is at {np.degrees(value):.2f} deg, {side}"
        )


def check_joint_limits(system: System, traj: Trajectory) -> None:
    """Refuse a trajectory that leaves a joint position limit: the first sample (then the first joint) named.

    Raises:
        JointLimitError: with the joint, time and value.
    """
    lo, hi = system.lower_limits, system.upper_limits
    if not (np.any(np.isfinite(lo)) or np.any(np.isfinite(hi))):
        return
    q = np.asarray(traj.q, dtype=float).reshape(-1, system.dof)
    bad = (q < lo) | (q > hi)
    if not bad.any():
        return
    i, j = np.unravel_index(int(np.argmax(bad.reshape(-1))), bad.shape)
    raise JointLimitError(system.joint_names[j], int(i), float(traj.t[i]), float(q[i, j]), float(lo[j]), float(hi[j]))


def closed_chain_ik(
    system: System,
    path: ObjectPath,
    q_start: np.ndarray | None = None,
    tolerance: float = 1e-12,
    max_iterations: int = 50,
    damping: float = 1e-3,
    max_condition: float = 1e8,
    check_limits: bool = True,
) -> Trajectory:
    """Joint trajectory of every arm that follows the object path with the loop closed (module docstring).

    Args:
        system: the system.
        path: the object's motion (world frame, at C).
        q_start: where the first sample's search starts (default: the config's initial positions).
        tolerance: pose error accepted, m / rad.
        max_iterations: corrector steps per sample and arm.
        damping: lambda of the damped least squares far from the solution.
        max_condition: a task-row Jacobian at least this ill-conditioned is refused.
        check_limits: refuse joint motion outside the arms' position limits.

    Raises:
        InverseKinematicsError: a pose is out of reach, or the corrector does not converge.
        SingularConfigurationError: a singular Jacobian (``what`` the arm's, ``sample`` where).
        JointLimitError: a joint leaves its limits (``check_limits``).
        NonFiniteError: a non-finite path value.
    """
    backend = backend_for(system)
    if not isinstance(backend, CompiledBackend):  # the numpy reference (a numpy backend: no kernel model)
        return closed_chain_ik_reference(
            system, path, q_start, tolerance, max_iterations, damping, max_condition, check_limits
        )
    model = backend.model
    k = KERNEL_CONSTANTS
    n_t, n = len(path.t), system.dof
    t = np.ascontiguousarray(path.t, dtype=float)
    q0 = np.ascontiguousarray(system.initial_positions if q_start is None else q_start, dtype=float)
    if q0.shape != (n,):
        raise TrajectoryError(f"q_start must hold {n} joint positions, got {q0.size}")
    settings = np.empty(k["IK_SETTINGS"])
    settings[[k["IK_TOLERANCE"], k["IK_MAX_ITERATIONS"], k["IK_DAMPING"], k["IK_MAX_COND"]]] = (
        tolerance,
        max_iterations,
        damping,
        max_condition,
    )
    q, dq, ddq, info = np.empty((n_t, n)), np.empty((n_t, n)), np.empty((n_t, n)), np.empty(k["IK_INFO"])
    status = _ck.closed_chain_ik(
        model.consts,
        t,
        _f64(path.position),
        _f64(path.rotation),
        _f64(path.velocity),
        _f64(path.acceleration),
        q0,
        settings,
        q,
        dq,
        ddq,
        info,
    )
    if status:
        i, a = int(info[k["IK_SAMPLE"]]), int(info[k["IK_ARM"]])
        _raise(system, path, status, i, a, float(info[k["IK_VALUE"]]), max_iterations)
    traj = Trajectory(t, q, dq, ddq, system.joint_names)
    if check_limits:
        check_joint_limits(system, traj)
    return traj


def _f64(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)


def _raise(system: System, path: ObjectPath, status: int, i: int, a: int, value: float, max_iterations: int) -> None:
    """The named error of a kernel status (the reference raises the same)."""
    k = KERNEL_CONSTANTS
    arm = system.arms[a].name if a >= 0 else "?"
    if status == k["SINGULAR_JACOBIAN"]:
        raise SingularConfigurationError(f"J[{arm}]", value, i)
    if status in (k["IK_UNREACHABLE"], k["IK_NO_CONVERGENCE"]):
        reason = "unreachable" if status == k["IK_UNREACHABLE"] else "no_convergence"
        raise InverseKinematicsError(i, float(path.t[i]), arm, reason, value, max_iterations)
    raise NonFiniteError(f"closed-chain IK: a non-finite value at sample {i} of the object path or its joint motion")


# ---------------------------------------------------------------------------------------------- numpy reference
def _pose_error(system: System, k: int, p_target: np.ndarray, r_target: np.ndarray, q: np.ndarray):
    """(frames, task-row error e, max|e|, |e|^2) of arm k at q."""
    f = arm_frames(system.arms[k], q)
    err = np.concatenate([p_target - f.ee_position, rotation_log(r_target @ f.ee_rotation.T)])[list(system.task_rows)]
    return f, err, float(np.max(np.abs(err))), float(err @ err)


def _arm_ik(
    system: System,
    k: int,
    p_target: np.ndarray,
    r_target: np.ndarray,
    q: np.ndarray,
    tolerance: float,
    max_iterations: int,
    damping: float,
) -> tuple[np.ndarray, str, float]:
    """Damped least squares of arm k onto the end-effector pose, Levenberg-Marquardt style (module docstring):
    (q, status, last max|e|), status ``"ok"``, ``"unreachable"`` or ``"no_convergence"``."""
    rows = list(system.task_rows)
    lam, rejected = damping, False
    f, err, worst, sq = _pose_error(system, k, p_target, r_target, q)
    it = 0
    while it < max_iterations and worst > tolerance and np.isfinite(worst) and lam <= MAX_DAMPING:
        it += 1
        jac = end_effector_jacobian(f)[rows]
        lam2 = lam * lam if worst > NEWTON_FROM or rejected else 0.0
        try:
            q_try = q + jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(len(rows)), err)
        except np.linalg.LinAlgError:
            lam, rejected = (10.0 * lam if lam > MIN_DAMPING else MIN_DAMPING), True
            continue
        f_try, err_try, worst_try, sq_try = _pose_error(system, k, p_target, r_target, q_try)
        if sq_try < sq or worst_try <= tolerance:  # kept
            q, f, err, worst, sq, lam, rejected = q_try, f_try, err_try, worst_try, sq_try, 0.1 * lam, False
        else:
            lam, rejected = (10.0 * lam if lam > MIN_DAMPING else MIN_DAMPING), True
    if worst <= tolerance:
        return q, "ok", worst
    jac = end_effector_jacobian(f)[rows]
    g = jac.T @ err
    stuck = np.isfinite(worst) and float(g @ g) <= STATIONARY**2 * float(np.sum(jac * jac)) * sq
    return q, "unreachable" if stuck else "no_convergence", worst


def jacobian_dot(frames, dq: np.ndarray) -> np.ndarray:
    """J-dot (6 x n, world frame) of one arm at its frames and rates: column j is
    ``[zdot_j x (p_e - p_j) + z_j x (pdot_e - pdot_j); zdot_j]`` with ``zdot_j = w_{j-1} x z_j`` (``w_{j-1}`` the
    angular velocity of the link before joint j) and the joint origins' velocities ``pdot_j``; ``J-dot dq`` is
    :func:`~coop_dynamics.model.kinematics.jacobian_dot_qdot`."""
    z, p, pe = frames.axis, frames.origin, frames.ee_position
    n = z.shape[0]
    w = np.cumsum(z * dq[:, None], axis=0)
    w_prev = np.vstack([np.zeros(3), w[:-1]])
    pdot = np.zeros((n, 3))
    for j in range(1, n):
        pdot[j] = pdot[j - 1] + cross(w[j - 1], p[j] - p[j - 1])
    pedot = pdot[-1] + cross(w[-1], pe - p[-1])
    zdot = cross(w_prev, z)
    return np.concatenate([(cross(zdot, pe - p) + cross(z, pedot - pdot)).T, zdot.T])


def _arm_rates(
    system: System, k: int, f, jac: np.ndarray, v: np.ndarray, a: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(dq, ddq) of arm k at its solved frames f (task-row Jacobian jac) for the object's twist v and acceleration a:
    the minimum-norm rate and its time derivative (for a redundant arm the minimum-norm acceleration plus
    ``(I - J^+ J) Jdot^T y`` with ``dq = J^T y``, eqs. 13-16)."""
    arm = system.arms[k]
    rows = list(system.task_rows)
    s = f.ee_rotation @ arm.grasp_position
    wt = grasp_matrix_6d(s).T
    v_e = (wt @ v)[rows]
    dq = _solve_rows(jac, v_e)
    beta = np.concatenate([cross(v[3:], cross(v[3:], s)), np.zeros(3)])
    ddq = _solve_rows(jac, (wt @ a - beta - jacobian_dot_qdot(f, dq))[rows])
    if jac.shape[1] > jac.shape[0]:
        u = jacobian_dot(f, dq)[rows].T @ np.linalg.solve(jac @ jac.T, v_e)
        ddq = ddq + u - _solve_rows(jac, jac @ u)
    return dq, ddq


def _solve_rows(jac: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Minimum-norm solution of ``jac x = rhs`` (square: exact; more rows than joints: least squares)."""
    rows, cols = jac.shape
    if rows == cols:
        return np.linalg.solve(jac, rhs)
    if cols > rows:
        return jac.T @ np.linalg.solve(jac @ jac.T, rhs)
    return np.linalg.solve(jac.T @ jac, jac.T @ rhs)


def closed_chain_ik_reference(
    system: System,
    path: ObjectPath,
    q_start: np.ndarray | None = None,
    tolerance: float = 1e-12,
    max_iterations: int = 50,
    damping: float = 1e-3,
    max_condition: float = 1e8,
    check_limits: bool = True,
) -> Trajectory:
    """:func:`closed_chain_ik` in numpy, sample by sample (the reference; the same arguments and errors)."""
    n_t, n = len(path.t), system.dof
    t = np.asarray(path.t, dtype=float)
    q, dq, ddq = np.empty((n_t, n)), np.empty((n_t, n)), np.empty((n_t, n))
    start = np.array(system.initial_positions if q_start is None else q_start, dtype=float)
    if start.shape != (n,):
        raise TrajectoryError(f"q_start must hold {n} joint positions, got {start.size}")
    for i in range(n_t):
        values = (path.position[i], path.rotation[i], path.velocity[i], path.acceleration[i], t[i])
        if not all(np.all(np.isfinite(x)) for x in values):
            raise NonFiniteError(
                f"closed-chain IK: a non-finite value at sample {i} of the object path or its joint motion"
            )
        h = t[i] - t[i - 1] if i else 0.0
        guess = start if i == 0 else q[i - 1] + h * (dq[i - 1] + 0.5 * h * ddq[i - 1])
        for k, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
            r_e = path.rotation[i] @ arm.grasp_rotation.T
            p_e = path.position[i] - r_e @ arm.grasp_position
            q[i, sl], status, err = _arm_ik(system, k, p_e, r_e, guess[sl].copy(), tolerance, max_iterations, damping)
            if status != "ok":
                raise InverseKinematicsError(i, float(t[i]), arm.name, status, err, max_iterations)
            f = arm_frames(arm, q[i, sl])
            jac = end_effector_jacobian(f)[list(system.task_rows)]
            cond = float(np.linalg.cond(jac))
            if not cond < max_condition:
                raise SingularConfigurationError(f"J[{arm.name}]", cond, i)
            dq[i, sl], ddq[i, sl] = _arm_rates(system, k, f, jac, path.velocity[i], path.acceleration[i])
    traj = Trajectory(t, q, dq, ddq, system.joint_names)
    if check_limits:
        check_joint_limits(system, traj)
    return traj
