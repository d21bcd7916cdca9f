"""The numbers behind the paper-style figures (Figs. 4-8) of a joint trajectory: :func:`figure_data`.

For one trajectory of a system: joint angles and rates; the object's pose and velocity through
arm 1 (:func:`~coop_dynamics.dynamics.trajectory.object_path_from_joints`); the applied torques
(forward run or effort commands); for each distribution of :data:`METHODS` (``zero_internal``,
eq. 30; ``optimal``, eqs. 31-35) its torques, ``||tau||``, running cost ``int 1/2 tau^T Q tau dt``
and dynamic load carrying capacity (eq. 36) with the torques at that payload; and the motors'
torque-speed envelopes. No drawing: :mod:`coop_dynamics.io.figures` draws these arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.errors import CoopDynamicsError, NonFiniteError, TrajectoryError
from coop_dynamics.load.capacity import CapacityResult, load_capacity, payload_torque_terms
from coop_dynamics.load.distribution import energy_cost, validate_weights
from coop_dynamics.load.envelope import torque_envelope
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.system import System

__all__ = ["METHODS", "FigureData", "MethodData", "figure_data"]

#: the distributions compared
METHODS = ("zero_internal", "optimal")


@dataclass
class MethodData:
    """What is plotted for one distribution method.

    Attributes:
        method: ``zero_internal`` or ``optimal``.
        tau: ``(T, N)`` its torques for the trajectory as it is (the system's own object), N m;
            ``None`` if the inverse dynamics failed (see ``error``).
        norm: ``(T,)`` ``||tau||``, N m.
        cumulative_cost: ``(T,)`` running ``int_0^t 1/2 tau^T Q tau dt`` (trapezoidal).
        energy: its total, :func:`~coop_dynamics.load.distribution.energy_cost`.
        capacity: the DLCC result (``None`` if it could not be computed).
        payload_kg: the payload the envelope panel shows: the capacity when it is finite, else
            the smallest payload (``capacity.minimum_kg``, 0 when infeasible).
        tau_at_capacity: ``(T, N)`` torques at ``payload_kg``: ``tau0 + payload_kg * dtau/dm``.
        limiting_sample: sample index where the limiting joint touches its envelope, or None.
        error: why a quantity is missing, '' when all is there.
    """

    method: str
    tau: np.ndarray | None = None
    norm: np.ndarray | None = None
    cumulative_cost: np.ndarray | None = None
    energy: float = float("nan")
    capacity: CapacityResult | None = None
    payload_kg: float = float("nan")
    tau_at_capacity: np.ndarray | None = None
    limiting_sample: int | None = None
    error: str = ""


@dataclass
class FigureData:
    """Every array the figures plot (the same numbers; see :func:`~coop_dynamics.io.figures.figure_lines` for the drawn lines).

    Attributes:
        t: ``(T,)`` s.
        joint_names: the N joints (config order); arm_names / arm_slices: the arms and their joints.
        q_deg: ``(T, N)`` joint angles, deg. dq: ``(T, N)`` rad/s.
        position: ``(T, k)`` object centre C, m; position_labels: ``("x", "y"[, "z"])``.
        angle_deg: ``(T, a)`` orientation (planar: ``theta_z``; spatial: roll, pitch, yaw, ZYX), deg, unwrapped.
        velocity: ``(T, k)`` velocity of C, m/s; angular_velocity: ``(T, a)`` rad/s.
        applied: ``(T, N)`` applied torques (forward run / effort commands), N m, or None.
        applied_label: legend text of ``applied``.
        recorded_effort: ``(T, N)`` the trajectory's own ``tau`` when ``applied`` came from elsewhere.
        applied_norm, applied_cumulative_cost, applied_energy: as in :class:`MethodData`.
        methods: method name -> :class:`MethodData`.
        envelope_min, envelope_max: ``(T, N)`` motor torque-speed envelope at ``dq`` (eq. 36), N m.
        weights: the diagonal of Q used for ``optimal`` and every cost.
        title: text put above every figure.
    """

    t: np.ndarray
    joint_names: tuple[str, ...]
    arm_names: tuple[str, ...]
    arm_slices: tuple[slice, ...]
    q_deg: np.ndarray
    dq: np.ndarray
    position: np.ndarray
    position_labels: tuple[str, ...]
    angle_deg: np.ndarray
    angle_labels: tuple[str, ...]
    velocity: np.ndarray
    angular_velocity: np.ndarray
    envelope_min: np.ndarray
    envelope_max: np.ndarray
    weights: np.ndarray
    applied: np.ndarray | None = None
    applied_label: str = "applied"
    recorded_effort: np.ndarray | None = None
    applied_norm: np.ndarray | None = None
    applied_cumulative_cost: np.ndarray | None = None
    applied_energy: float = float("nan")
    methods: dict[str, MethodData] = field(default_factory=dict)
    title: str = ""


def _cumulative_cost(tau: np.ndarray, t: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Running ``int_0^t 1/2 tau^T Q tau dt`` (trapezoidal, as ``energy_cost``); NaN torques count 0."""
    tau = np.nan_to_num(np.asarray(tau, dtype=float))
    f = 0.5 * np.sum(weights * tau * tau, -1)
    if len(t) < 2:
        return np.zeros(len(t))
    return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))])


def _orientation(rotation: np.ndarray, planar: bool) -> tuple[np.ndarray, tuple[str, ...]]:
    """Orientation angles of ``(T, 3, 3)`` rotations, deg, unwrapped over time."""
    yaw = np.unwrap(np.arctan2(rotation[:, 1, 0], rotation[:, 0, 0]))
    if planar:
        return np.degrees(yaw)[:, None], ("theta_z",)
    pitch = np.arcsin(np.clip(-rotation[:, 2, 0], -1.0, 1.0))
    roll = np.unwrap(np.arctan2(rotation[:, 2, 1], rotation[:, 2, 2]))
    return np.degrees(np.column_stack([roll, pitch, yaw])), ("roll", "pitch", "yaw")


def _torque_array(tau: Any, traj: Trajectory, what: str) -> np.ndarray:
    arr = np.asarray(tau, dtype=float)
    shape = (len(traj.t), len(traj.joint_names))
    if arr.shape != shape:
        raise TrajectoryError(f"{what}: expected an array of shape {shape} (samples x joints), got {arr.shape}")
    return arr


def _method_data(system: System, traj: Trajectory, method: str, weights: np.ndarray) -> MethodData:
    out = MethodData(method)
    t = np.asarray(traj.t, dtype=float)
    try:
        out.tau = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, method, weights).tau
    except (CoopDynamicsError, np.linalg.LinAlgError) as exc:
        out.error = f"inverse dynamics failed: {exc}"
        return out
    if not np.all(np.isfinite(out.tau)):
        raise NonFiniteError(
            f"inverse dynamics ({method}) of the recording gives torques that are not finite: its velocities "
            "or accelerations, or the weights, are beyond the range the arithmetic carries"
        )
    out.norm = np.linalg.norm(out.tau, axis=-1)
    out.cumulative_cost = _cumulative_cost(out.tau, t, weights)
    out.energy = energy_cost(out.tau, t, weights)
    try:
        cap = load_capacity(system, t, traj.q, traj.dq, traj.ddq, method, weights)
        tau0, dtau = payload_torque_terms(system, traj.q, traj.dq, traj.ddq, method, weights, cap.payload)
    except NonFiniteError:
        raise
    except (CoopDynamicsError, np.linalg.LinAlgError) as exc:
        out.error = f"capacity failed: {exc}"
        return out
    out.capacity = cap
    if cap.feasible and np.isfinite(cap.capacity_kg):
        out.payload_kg = float(cap.capacity_kg)
    elif cap.feasible:  # unbounded: show the smallest feasible payload
        out.payload_kg = float(cap.minimum_kg)
    else:
        out.payload_kg = 0.0
    out.tau_at_capacity = tau0 + out.payload_kg * dtau
    if cap.feasible and cap.limiting_time_s is not None:
        out.limiting_sample = int(np.argmin(np.abs(t - cap.limiting_time_s)))
    return out


def figure_data(
    system: System,
    traj: Trajectory,
    *,
    forward_torques: Any = None,
    weights: Sequence[float] | np.ndarray | None = None,
    title: str | None = None,
) -> FigureData:
    """Compute every array the figures show (no drawing).

    Args:
        system: the system the trajectory belongs to.
        traj: the joint trajectory (``t`` s, ``q`` rad, ``dq`` rad/s, ``ddq`` rad/s^2, ``(T, N)``).
        forward_torques: ``(T, N)`` applied torques, N m, e.g. a closed-loop run's effort
            commands; default ``traj.tau`` (the forward run's input), if any.
        weights: the diagonal of Q (N positive numbers, default ones) for ``optimal`` and the costs.
        title: text above each figure (default: the system's name).

    Raises:
        TrajectoryError: the trajectory does not match the system, or ``forward_torques`` has the wrong shape.
        NonFiniteError: the trajectory, the applied torques or a method's torques are not finite.
        ValueError: bad weights.
    """
    from coop_dynamics.dynamics.trajectory import object_path_from_joints

    if tuple(traj.joint_names) != tuple(system.joint_names):
        raise TrajectoryError(
            f"trajectory joints {list(traj.joint_names)} do not match the system's {list(system.joint_names)}"
        )
    t = np.asarray(traj.t, dtype=float)
    if t.ndim != 1 or len(t) == 0 or np.shape(traj.q) != (len(t), system.dof):
        raise TrajectoryError(
            f"trajectory: expected t of shape (T,) and q of shape (T, {system.dof}), "
            f"got {np.shape(t)} and {np.shape(traj.q)}"
        )
    w = validate_weights(system, weights)
    planar = system.workspace == "planar"
    path = object_path_from_joints(system, traj)
    lin = [0, 1] if planar else [0, 1, 2]
    ang = [2] if planar else [0, 1, 2]
    angle_deg, angle_labels = _orientation(path.rotation, planar)
    lo, hi = torque_envelope(system, traj.dq)
    data = FigureData(
        t=t,
        joint_names=tuple(system.joint_names),
        arm_names=tuple(a.name for a in system.arms),
        arm_slices=tuple(system.arm_slices),
        q_deg=np.degrees(np.asarray(traj.q, dtype=float)),
        dq=np.asarray(traj.dq, dtype=float),
        position=path.position[:, lin],
        position_labels=("x", "y", "z")[: len(lin)],
        angle_deg=angle_deg,
        angle_labels=angle_labels,
        velocity=path.velocity[:, lin],
        angular_velocity=path.velocity[:, 3:][:, ang],
        envelope_min=lo,
        envelope_max=hi,
        weights=w,
        title=title if title is not None else system.name,
    )
    if forward_torques is not None:
        data.applied = _torque_array(forward_torques, traj, "forward_torques")
        data.applied_label = "applied (commands)"
        if traj.tau is not None:
            data.recorded_effort = _torque_array(traj.tau, traj, "traj.tau")
    elif traj.tau is not None:
        data.applied = _torque_array(traj.tau, traj, "traj.tau")
        data.applied_label = "applied (forward run)"
    if data.applied is not None:
        data.applied_norm = np.linalg.norm(data.applied, axis=-1)
        data.applied_cumulative_cost = _cumulative_cost(data.applied, t, w)
        data.applied_energy = float(data.applied_cumulative_cost[-1])
    for name in ("q_deg", "dq", "position", "angle_deg", "velocity", "angular_velocity", "applied"):
        value = getattr(data, name)
        if value is not None and not np.all(np.isfinite(value)):
            raise NonFiniteError(
                f"the recording's {name} is not finite: its values are beyond the range the "
                "arithmetic carries; no figure was drawn"
            )
    for method in METHODS:
        data.methods[method] = _method_data(system, traj, method, w)
    return data
