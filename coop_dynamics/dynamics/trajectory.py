"""Object reference paths: the pose, twist and acceleration of the object's centre C over time.

An :class:`ObjectPath` is world frame, twists ``[v_C; w]``, accelerations ``[a_C; dw]``: a quintic
point-to-point move (:func:`quintic_path`), the path of a joint trajectory (:func:`object_path_from_joints`),
or the rates of a pose sequence (:func:`path_rates`). The joint motion that carries the object along it is
:func:`coop_dynamics.dynamics.inverse_kinematics.closed_chain_ik`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.errors import TrajectoryError
from coop_dynamics.model.rotations import cross, rotation_exp, rotation_log
from coop_dynamics.model.system import System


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


def quintic_path(
    p0: np.ndarray,
    r0: np.ndarray,
    p1: np.ndarray,
    r1: np.ndarray,
    duration: float,
    dt: float,
    start_time: float = 0.0,
    hold: float = 0.0,
) -> ObjectPath:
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


def object_move(
    system: System,
    displacement,
    rotation,
    duration: float,
    dt: float,
    hold: float = 0.0,
    start_pose: tuple[np.ndarray, np.ndarray] | None = None,
) -> ObjectPath:
    """A quintic move of the object by ``displacement`` (m, world) and ``rotation`` (rotation vector, rad, world:
    ``R1 = exp(rotation) R0``) over ``duration`` s, sampled every ``dt``, then ``hold`` s at rest; from
    ``start_pose`` (position, rotation of C) or the object's pose at the system's initial joint positions.

    Raises:
        TrajectoryError: a non-finite value, ``duration`` or ``dt`` not > 0, ``hold`` < 0, or motion out of a
            planar system's plane (z, rotation about x or y).
    """
    from coop_dynamics.model.kinematics import object_pose

    d, rot = np.asarray(displacement, dtype=float).reshape(3), np.asarray(rotation, dtype=float).reshape(3)
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(rot))):
        raise TrajectoryError(f"the move must be finite, got displacement {d.tolist()}, rotation {rot.tolist()}")
    if not (np.isfinite(hold) and hold >= 0.0):
        raise TrajectoryError(f"hold must be a finite number >= 0 s, got {hold!r}")
    if not (np.isfinite(duration) and np.isfinite(dt)):
        raise TrajectoryError("duration and dt must be finite")
    if system.workspace == "planar" and (d[2] != 0.0 or rot[0] != 0.0 or rot[1] != 0.0):
        raise TrajectoryError(
            f"{system.name} moves in a plane (x, y, rotation about z): the z displacement and the "
            f"rotation about x and y must be 0, got {d.tolist()}, {rot.tolist()}"
        )
    p0, r0 = object_pose(system, system.initial_positions) if start_pose is None else start_pose
    return quintic_path(p0, r0, p0 + d, rotation_exp(rot) @ r0, float(duration), float(dt), hold=float(hold))


def pose_path(t: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> ObjectPath:
    """The :class:`ObjectPath` of poses only (e.g. a pose CSV): twists and accelerations by :func:`path_rates`."""
    vel, acc = path_rates(t, position, rotation)
    return ObjectPath(
        np.asarray(t, dtype=float), np.asarray(position, dtype=float), np.asarray(rotation, dtype=float), vel, acc
    )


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
