"""What a closed-loop run did: its joint trajectory, how well the object tracked the reference, the energy
``int 1/2 tau^T tau dt`` of both distributions along it and their dynamic load carrying capacity.

ROS-free: the ``demo`` (:mod:`coop_dynamics.nodes.demo`) hands in the plant's history and the reference
sampled at the plant's times, and prints :func:`closed_loop_report` of the result.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from coop_dynamics.dynamics.closed_chain import forward_dynamics
from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.load.capacity import load_capacity
from coop_dynamics.load.distribution import energy_cost
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.kinematics import object_pose
from coop_dynamics.model.rotations import rotation_log
from coop_dynamics.model.system import System

#: one plant state: ``(t, q, dq, tau applied over the step that ended at it)``
HistoryEntry = tuple[float, np.ndarray, np.ndarray, np.ndarray]
#: the distributions compared along the run
METHODS = ("zero_internal", "optimal")


class ClosedLoopError(CoopDynamicsError, ValueError):
    """The run is too short to analyse."""


def closed_loop_trajectory(system: System, history: Sequence[HistoryEntry], t0: float = 0.0) -> Trajectory:
    """The closed-loop joint trajectory from the plant's history.

    ``history[k] = (t_k, q_k, dq_k, tau applied over [t_{k-1}, t_k])``; ``ddq_k`` is the forward
    dynamics at state k under the torque held over ``[t_k, t_{k+1}]`` (the last one: held on).
    ``tau`` of the result is that same torque. Times are shifted by ``-t0``.
    """
    t = np.array([h[0] for h in history]) - t0
    q = np.array([h[1] for h in history])
    dq = np.array([h[2] for h in history])
    applied = np.array([h[3] for h in history])
    tau = np.vstack([applied[1:], applied[-1:]]) if len(history) > 1 else applied
    ddq = forward_dynamics(system, q, dq, tau).ddq
    return Trajectory(t, q, dq, ddq, system.joint_names, tau)


def closed_loop_summary(
    system: System, traj: Trajectory, ref_position: np.ndarray, ref_rotation: np.ndarray
) -> dict[str, Any]:
    """Tracking error of the object against the reference (``ref_position (N, 3)``, ``ref_rotation (N, 3, 3)``
    at ``traj.t``), the energy of the applied torques and of both distributions, their capacities.

    Raises:
        ClosedLoopError: fewer than two states.
    """
    if len(traj.t) < 2 or traj.tau is None:
        raise ClosedLoopError(
            "the plant produced fewer than two states" if len(traj.t) < 2 else "the trajectory has no applied torques"
        )
    p, r = object_pose(system, traj.q)
    pos_err = np.linalg.norm(p - ref_position, axis=-1)
    rot_err = np.linalg.norm(rotation_log(np.swapaxes(ref_rotation, -1, -2) @ r), axis=-1)
    summary: dict[str, Any] = {
        "samples": int(len(traj.t)),
        "sim_duration_s": float(traj.t[-1] - traj.t[0]),
        "tracking": {
            "position_max_m": float(pos_err.max()),
            "position_rms_m": float(np.sqrt(np.mean(pos_err**2))),
            "orientation_max_rad": float(rot_err.max()),
            "orientation_rms_rad": float(np.sqrt(np.mean(rot_err**2))),
        },
        "energy": {"applied": energy_cost(traj.tau, traj.t)},
        "capacity": {},
    }
    for method in METHODS:
        tau = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, method).tau
        summary["energy"][method] = energy_cost(tau, traj.t)
        summary["capacity"][method] = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, method).to_dict()
    return summary


def closed_loop_report(summary: dict[str, Any]) -> str:
    """The printed summary of a run (the summary of :func:`closed_loop_summary` with the run's wall times,
    ``distribution``, ``bag``, ``figures``, ``summary`` and ``wall_s``)."""
    tr = summary["tracking"]
    en = summary["energy"]
    lines = [
        f"closed loop: {summary['samples'] - 1} steps, {summary['sim_duration_s']:.3f} s sim in "
        f"{summary['sim_wall_s']:.1f} s wall (real-time factor {summary['real_time_factor']:.3f}), "
        f"id_node distribution {summary['distribution']}",
        f"object tracking error: position max {tr['position_max_m'] * 1e3:.4f} mm, "
        f"RMS {tr['position_rms_m'] * 1e3:.4f} mm; orientation max {tr['orientation_max_rad'] * 1e3:.4f} mrad, "
        f"RMS {tr['orientation_rms_rad'] * 1e3:.4f} mrad",
        "energy int 1/2 tau^T tau dt of the closed-loop joint trajectory:",
        f"  zero_internal {en['zero_internal']:.6g}, optimal {en['optimal']:.6g} "
        f"(zero_internal needs {100 * (en['zero_internal'] / en['optimal'] - 1):+.1f} %); "
        f"applied commands {en['applied']:.6g}",
        "dynamic load carrying capacity along it:",
    ]
    for method, cap in summary["capacity"].items():
        if cap.get("feasible"):
            lines.append(
                f"  {method:13s} {cap['capacity_kg']:.4f} kg (payload = {cap['payload']}; "
                f"{cap['limiting_joint']} reaches its {cap['limiting_bound']} torque at "
                f"t = {cap['limiting_time_s']:.3f} s)"
            )
        else:
            lines.append(f"  {method:13s} no feasible payload ({cap.get('reason', '')})")
    lines.append(
        f"left behind: bag {summary['bag'] or 'none (--no-record)'}; "
        f"figures {summary['figures'] or 'none'}; summary {summary['summary']}"
    )
    lines.append(f"total {summary['wall_s']:.1f} s")
    return "\n".join(lines)
