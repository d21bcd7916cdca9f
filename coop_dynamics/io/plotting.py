"""Figures like the paper's Figs. 4-8 from a joint trajectory, a trajectory CSV or a rosbag2 MCAP bag.

Five PNGs (:data:`FIGURES`), each from arrays computed once by :func:`figure_data`:

* ``joints.png`` - joint angles (deg) and rates (rad/s) over time (Fig. 4);
* ``object.png`` - the object's position (m), orientation (deg), linear (m/s) and angular
  (rad/s) velocity through arm 1 (:func:`~coop_dynamics.dynamics.trajectory.object_path_from_joints`, Fig. 5);
* ``torques.png`` - one panel per joint: the torques of both distributions
  (``zero_internal``, eq. 30; ``optimal``, eqs. 31-35) beside the applied (forward-run) torques
  (Figs. 6-7);
* ``torque_norm_cost.png`` - ``||tau||`` (N m) and the running cost ``int 1/2 tau^T Q tau dt``
  of each, the totals in the legend (the paper's "about 40 % more energy");
* ``envelopes.png`` - for each method at its dynamic load carrying capacity (eq. 36), every
  motor's torque inside its torque-speed envelope; the joint that saturates first is framed in
  red with a marker at the limiting time (Fig. 8).

Matplotlib is used through its object-oriented API on the Agg canvas (no ``pyplot``, no
display, no global state), so figures can be made from worker threads and in tests.
Nothing here imports ROS: bags are read with :mod:`coop_dynamics.io.bag_reader` (``mcap`` +
rosbags' typestore).

Sources (:func:`load_source` / :func:`load_recording`): a trajectory CSV
(``t, q.*, dq.*, ddq.*`` and optionally ``tau.*``), or a rosbag2 MCAP bag (a folder with
``metadata.yaml``, a folder of ``.mcap`` files, or a bare ``.mcap``) holding
``/<arm>/joint_states`` (sensor_msgs/JointState) for every arm and optionally
``/<arm>/effort_commands`` (std_msgs/Float64MultiArray) - see :func:`read_bag_recording`.
"""
from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from coop_dynamics.load.capacity import CapacityResult, load_capacity, payload_torque_terms
from coop_dynamics.load.envelope import torque_envelope
from coop_dynamics.load.distribution import energy_cost, validate_weights
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.errors import CoopDynamicsError, TrajectoryError
from coop_dynamics.model.system import System
from coop_dynamics.dynamics.simulation import Trajectory

__all__ = [
    "FIGURES",
    "METHODS",
    "FigureData",
    "MethodData",
    "Recording",
    "build_figures",
    "figure_data",
    "figure_lines",
    "load_recording",
    "load_source",
    "plot_main",
    "plot_trajectory_figures",
    "read_bag_recording",
    "read_csv_recording",
    "save_figures",
]

#: the figures written, in order (file name = key + ".png")
FIGURES = ("joints", "object", "torques", "torque_norm_cost", "envelopes")
#: the distributions compared
METHODS = ("zero_internal", "optimal")
METHOD_LABELS = {"zero_internal": "zero internal force (eq. 30)", "optimal": "optimal (eqs. 31-35)"}
METHOD_COLORS = {"zero_internal": "tab:blue", "optimal": "tab:orange"}
APPLIED_COLOR = "black"
ARM_STYLES = ("-", "--", ":", "-.")
JOINT_STATES = "sensor_msgs/msg/JointState"
FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"
_MCAP_MAGIC = b"\x89MCAP"


# =========================================================================== data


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
    """Every array the figures plot (the same numbers; see :func:`figure_lines` for the drawn lines).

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
    out.norm = np.linalg.norm(out.tau, axis=-1)
    out.cumulative_cost = _cumulative_cost(out.tau, t, weights)
    out.energy = energy_cost(out.tau, t, weights)
    try:
        cap = load_capacity(system, t, traj.q, traj.dq, traj.ddq, method, weights)
        tau0, dtau = payload_torque_terms(system, traj.q, traj.dq, traj.ddq, method, weights, cap.payload)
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


def figure_data(system: System, traj: Trajectory, *, forward_torques: Any = None,
                weights: Sequence[float] | np.ndarray | None = None, title: str | None = None) -> FigureData:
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
        ValueError: bad weights.
    """
    from coop_dynamics.dynamics.trajectory import object_path_from_joints

    if tuple(traj.joint_names) != tuple(system.joint_names):
        raise TrajectoryError(f"trajectory joints {list(traj.joint_names)} do not match the system's "
                              f"{list(system.joint_names)}")
    t = np.asarray(traj.t, dtype=float)
    if t.ndim != 1 or len(t) == 0 or np.shape(traj.q) != (len(t), system.dof):
        raise TrajectoryError(f"trajectory: expected t of shape (T,) and q of shape (T, {system.dof}), "
                              f"got {np.shape(t)} and {np.shape(traj.q)}")
    w = validate_weights(system, weights)
    planar = system.workspace == "planar"
    path = object_path_from_joints(system, traj)
    lin = [0, 1] if planar else [0, 1, 2]
    ang = [2] if planar else [0, 1, 2]
    angle_deg, angle_labels = _orientation(path.rotation, planar)
    lo, hi = torque_envelope(system, traj.dq)
    data = FigureData(
        t=t, joint_names=tuple(system.joint_names), arm_names=tuple(a.name for a in system.arms),
        arm_slices=tuple(system.arm_slices), q_deg=np.degrees(np.asarray(traj.q, dtype=float)),
        dq=np.asarray(traj.dq, dtype=float), position=path.position[:, lin],
        position_labels=("x", "y", "z")[: len(lin)], angle_deg=angle_deg, angle_labels=angle_labels,
        velocity=path.velocity[:, lin], angular_velocity=path.velocity[:, 3:][:, ang],
        envelope_min=lo, envelope_max=hi, weights=w, title=title if title is not None else system.name,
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
    for method in METHODS:
        data.methods[method] = _method_data(system, traj, method, w)
    return data


# =========================================================================== drawing


def _new_figure(width: float, height: float) -> Figure:
    # no layout engine: constrained layout doubles the drawing time of a many-panel figure,
    # and these grids are regular enough for fixed margins (see _margins)
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _margins(fig: Figure, *, left: float = 0.85, right: float = 0.25, top: float = 0.75, bottom: float = 0.6,
             hgap: float = 0.55, wgap: float = 0.85, rows: int = 1, cols: int = 1) -> None:
    """Place the subplot grid with margins and gaps given in inches."""
    w, h = fig.get_size_inches()
    axes_h = (h - top - bottom - hgap * (rows - 1)) / rows
    axes_w = (w - left - right - wgap * (cols - 1)) / cols
    fig.subplots_adjust(left=left / w, right=1 - right / w, top=1 - top / h, bottom=bottom / h,
                        hspace=hgap / axes_h if rows > 1 else 0.2, wspace=wgap / axes_w if cols > 1 else 0.2)


def _suptitle(fig: Figure, text: str) -> None:
    """The figure's title, a fixed 0.15 in below its top edge."""
    fig.suptitle(text, y=1 - 0.15 / fig.get_size_inches()[1], va="top")


def _joint_style(data: FigureData, j: int) -> dict[str, Any]:
    """Colour by joint index within its arm, line style by arm."""
    for k, sl in enumerate(data.arm_slices):
        if sl.start <= j < sl.stop:
            return {"color": f"C{(j - sl.start) % 10}", "linestyle": ARM_STYLES[k % len(ARM_STYLES)]}
    return {"color": f"C{j % 10}"}


def _joint_grid(fig: Figure, data: FigureData) -> list[Axes]:
    """One axes per joint: a column per arm, a row per joint of the arm; unused cells hidden."""
    rows = max(sl.stop - sl.start for sl in data.arm_slices)
    cols = len(data.arm_slices)
    grid = fig.subplots(rows, cols, sharex=True, squeeze=False)
    axes: list[Axes] = []
    for k, sl in enumerate(data.arm_slices):
        n = sl.stop - sl.start
        for i in range(rows):
            if i < n:
                axes.append(grid[i, k])
            else:
                grid[i, k].set_visible(False)
        grid[n - 1, k].set_xlabel("time (s)")
    return axes


def _joints_figure(data: FigureData) -> Figure:
    fig = _new_figure(10, 7)
    ax_q, ax_dq = fig.subplots(2, 1, sharex=True)
    for j, name in enumerate(data.joint_names):
        style = _joint_style(data, j)
        ax_q.plot(data.t, data.q_deg[:, j], label=name, gid=f"q:{name}", **style)
        ax_dq.plot(data.t, data.dq[:, j], label=name, gid=f"dq:{name}", **style)
    ax_q.set_ylabel("joint angle (deg)")
    ax_q.set_title("Joint angles (relative)")
    ax_dq.set_ylabel("joint rate (rad/s)")
    ax_dq.set_title("Joint rates")
    ax_dq.set_xlabel("time (s)")
    for ax in (ax_q, ax_dq):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small", ncol=len(data.arm_slices))
    _margins(fig, rows=2, hgap=0.6)
    _suptitle(fig, f"{data.title}: joint motion")
    return fig


def _object_figure(data: FigureData) -> Figure:
    fig = _new_figure(11, 7)
    (ax_p, ax_a), (ax_v, ax_w) = fig.subplots(2, 2, sharex=True)
    for i, lab in enumerate(data.position_labels):
        ax_p.plot(data.t, data.position[:, i], label=lab, gid=f"position:{lab}", color=f"C{i}")
        ax_v.plot(data.t, data.velocity[:, i], label=f"v_{lab}", gid=f"velocity:{lab}", color=f"C{i}")
    for i, lab in enumerate(data.angle_labels):
        ax_a.plot(data.t, data.angle_deg[:, i], label=lab, gid=f"angle:{lab}", color=f"C{i + 3}")
        axis = "xyz"[i] if len(data.angle_labels) == 3 else "z"
        ax_w.plot(data.t, data.angular_velocity[:, i], label=f"omega_{axis}", gid=f"omega:{axis}", color=f"C{i + 3}")
    ax_p.set(title="Object centre position", ylabel="position (m)")
    ax_a.set(title="Object orientation", ylabel="angle (deg)")
    ax_v.set(title="Object centre velocity", ylabel="velocity (m/s)", xlabel="time (s)")
    ax_w.set(title="Object angular velocity", ylabel="angular velocity (rad/s)", xlabel="time (s)")
    for ax in (ax_p, ax_a, ax_v, ax_w):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    _margins(fig, rows=2, cols=2, hgap=0.6, wgap=1.0)
    _suptitle(fig, f"{data.title}: object motion (through arm 1's grasp)")
    return fig


def _torques_figure(data: FigureData) -> Figure:
    rows = max(sl.stop - sl.start for sl in data.arm_slices)
    fig = _new_figure(5.5 * len(data.arm_slices), 2.4 * rows + 1.7)
    axes = _joint_grid(fig, data)
    for j, (ax, name) in enumerate(zip(axes, data.joint_names)):
        if data.applied is not None:
            ax.plot(data.t, data.applied[:, j], color=APPLIED_COLOR, linestyle="--", linewidth=1.4,
                    label=data.applied_label, gid=f"tau:applied:{name}")
        if data.recorded_effort is not None:
            ax.plot(data.t, data.recorded_effort[:, j], color="gray", linewidth=0.9, alpha=0.8,
                    label="recorded effort", gid=f"tau:effort:{name}")
        for method, md in data.methods.items():
            if md.tau is not None:
                ax.plot(data.t, md.tau[:, j], color=METHOD_COLORS[method], label=METHOD_LABELS[method],
                        gid=f"tau:{method}:{name}")
        ax.set_title(name)
        ax.set_ylabel("torque (N m)")
        ax.grid(True, alpha=0.3)
    missing = [f"{m}: {md.error}" for m, md in data.methods.items() if md.tau is None]
    if missing:
        axes[0].text(0.02, 0.02, "\n".join(missing), transform=axes[0].transAxes, fontsize="small", color="red")
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=len(handles), fontsize="small", frameon=False)
    _margins(fig, rows=rows, cols=len(data.arm_slices), bottom=0.95, hgap=0.5, wgap=0.95)
    _suptitle(fig, f"{data.title}: joint torques, both distributions and the applied torques")
    return fig


def _norm_cost_figure(data: FigureData) -> Figure:
    fig = _new_figure(10, 7)
    ax_n, ax_c = fig.subplots(2, 1, sharex=True)
    if data.applied_norm is not None:
        ax_n.plot(data.t, data.applied_norm, color=APPLIED_COLOR, linestyle="--", label=data.applied_label,
                  gid="norm:applied")
        ax_c.plot(data.t, data.applied_cumulative_cost, color=APPLIED_COLOR, linestyle="--",
                  label=f"{data.applied_label}: total {data.applied_energy:.4g}", gid="cost:applied")
    for method, md in data.methods.items():
        if md.tau is None:
            continue
        ax_n.plot(data.t, md.norm, color=METHOD_COLORS[method], label=METHOD_LABELS[method], gid=f"norm:{method}")
        ax_c.plot(data.t, md.cumulative_cost, color=METHOD_COLORS[method],
                  label=f"{METHOD_LABELS[method]}: total {md.energy:.4g}", gid=f"cost:{method}")
    ax_n.set(title="Torque norm", ylabel="||tau|| (N m)")
    title = "Cumulative cost int 1/2 tau^T Q tau dt"
    zi, op = data.methods.get("zero_internal"), data.methods.get("optimal")
    if zi and op and zi.tau is not None and op.tau is not None and op.energy > 0:
        title += f" (zero internal / optimal = {zi.energy / op.energy:.3f})"
    if not np.allclose(data.weights, 1.0):
        title += f"\nQ = diag({', '.join(f'{x:g}' for x in data.weights)})"
    ax_c.set(title=title, ylabel="cost (N^2 m^2 s)", xlabel="time (s)")
    for ax in (ax_n, ax_c):
        ax.grid(True, alpha=0.3)
        if ax.get_lines():
            ax.legend(loc="best", fontsize="small")
    _margins(fig, rows=2, hgap=0.7 + (0.2 if not np.allclose(data.weights, 1.0) else 0.0))
    _suptitle(fig, f"{data.title}: torque norm and energy")
    return fig


def _capacity_header(md: MethodData) -> str:
    head = METHOD_LABELS[md.method]
    cap = md.capacity
    if cap is None:
        return f"{head}\nnot available"
    if not cap.feasible:
        return f"{head}\nINFEASIBLE: no payload keeps the motors inside"
    if not np.isfinite(cap.capacity_kg):
        return f"{head}\ncapacity unbounded (shown at {md.payload_kg:.4g} kg)"
    return (f"{head}\ncapacity {cap.capacity_kg:.4g} kg ({cap.payload}); "
            f"{cap.limiting_joint} saturates first at t = {cap.limiting_time_s:.3f} s")


def _envelopes_figure(data: FigureData) -> Figure:
    n = len(data.joint_names)
    methods = list(data.methods.values())
    fig = _new_figure(6.0 * len(methods), 1.9 * n + 1.6)
    grid = fig.subplots(n, len(methods), sharex=True, squeeze=False)
    for c, md in enumerate(methods):
        cap = md.capacity
        for j, name in enumerate(data.joint_names):
            ax = grid[j, c]
            ax.fill_between(data.t, data.envelope_min[:, j], data.envelope_max[:, j], color="0.9", linewidth=0)
            ax.plot(data.t, data.envelope_max[:, j], color="0.35", linestyle="--", linewidth=1.0,
                    label="envelope tau_max", gid=f"envelope:{md.method}:max:{name}")
            ax.plot(data.t, data.envelope_min[:, j], color="0.35", linestyle=":", linewidth=1.0,
                    label="envelope tau_min", gid=f"envelope:{md.method}:min:{name}")
            if md.tau_at_capacity is not None:
                ax.plot(data.t, md.tau_at_capacity[:, j], color=METHOD_COLORS[md.method],
                        label=f"tau at {md.payload_kg:.4g} kg", gid=f"envelope:{md.method}:tau:{name}")
            title = name
            if cap is not None and cap.feasible and cap.limiting_joint == name and md.limiting_sample is not None:
                k = md.limiting_sample
                ax.plot([data.t[k]], [md.tau_at_capacity[k, j]], marker="o", markersize=9, color="red",
                        markerfacecolor="none", markeredgewidth=2, linestyle="none",
                        label="saturates first", gid=f"envelope:{md.method}:limit")
                ax.axvline(data.t[k], color="red", linewidth=0.8, alpha=0.6)
                for spine in ax.spines.values():
                    spine.set_edgecolor("red")
                    spine.set_linewidth(2.0)
                title = f"{name}: saturates first ({cap.limiting_bound}) at t = {cap.limiting_time_s:.3f} s"
                ax.set_title(title, color="red", fontsize="medium", fontweight="bold")
            elif (cap is not None and not cap.feasible and md.tau_at_capacity is not None
                  and np.any((md.tau_at_capacity[:, j] > data.envelope_max[:, j])
                             | (md.tau_at_capacity[:, j] < data.envelope_min[:, j]))):
                ax.set_title(f"{name}: outside its envelope at {md.payload_kg:.4g} kg", color="red",
                             fontsize="medium")
            else:
                ax.set_title(title, fontsize="medium")
            if j == 0 and (cap is None or not cap.feasible):
                reason = md.error or (cap.reason if cap is not None else "") or "infeasible"
                msg = "infeasible: " + reason if cap is not None and not cap.feasible else reason
                ax.text(0.5, 0.5, _wrap(msg, 60), transform=ax.transAxes, ha="center", va="center",
                        fontsize="small", color="red", bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "red"})
            ax.set_ylabel("N m")
            ax.grid(True, alpha=0.3)
        grid[0, c].annotate(_capacity_header(md), xy=(0.5, 1.0), xytext=(0, 22), xycoords="axes fraction",
                            textcoords="offset points", ha="center", va="bottom", fontsize="medium",
                            fontweight="bold")
        grid[n - 1, c].set_xlabel("time (s)")
        grid[0, c].legend(loc="lower left", fontsize="x-small", ncol=2)
    _margins(fig, rows=n, cols=len(methods), top=1.25, hgap=0.5, wgap=0.9)
    _suptitle(fig, f"{data.title}: motor torques at the dynamic load carrying capacity (eq. 36)")
    return fig


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width)) or text


_BUILDERS = {
    "joints": _joints_figure,
    "object": _object_figure,
    "torques": _torques_figure,
    "torque_norm_cost": _norm_cost_figure,
    "envelopes": _envelopes_figure,
}


def build_figures(data: FigureData, names: Iterable[str] = FIGURES) -> dict[str, Figure]:
    """Draw the figures (matplotlib ``Figure`` objects on an Agg canvas, not saved).

    Every data line carries a ``gid`` naming what it shows (see :func:`figure_lines`).
    """
    out = {}
    for name in names:
        if name not in _BUILDERS:
            raise ValueError(f"unknown figure {name!r}; expected one of {', '.join(FIGURES)}")
        out[name] = _BUILDERS[name](data)
    return out


def figure_lines(fig: Figure) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The data lines drawn in a figure, ``gid -> (x, y)``.

    gids: ``q:<joint>`` (deg), ``dq:<joint>``; ``position:<x|y|z>``, ``angle:<theta_z|roll|...>``,
    ``velocity:<x|y|z>``, ``omega:<x|y|z>``; ``tau:<applied|effort|zero_internal|optimal>:<joint>``;
    ``norm:<...>``, ``cost:<...>``; ``envelope:<method>:<max|min|tau>:<joint>``, ``envelope:<method>:limit``.
    """
    out = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            gid = line.get_gid()
            if gid:
                out[gid] = (np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float))
    return out


def plot_trajectory_figures(system: System, traj: Trajectory, out_dir: str | os.PathLike[str], *,
                            forward_torques: Any = None, weights: Sequence[float] | np.ndarray | None = None,
                            title: str | None = None, dpi: int = 100) -> list[Path]:
    """Write the paper-style figures of a joint trajectory as PNGs.

    Args:
        system: the system.
        traj: the joint trajectory; ``traj.tau`` (if set) is shown as the applied torques.
        out_dir: folder for the PNGs (created).
        forward_torques: ``(T, N)`` applied torques, N m, to show instead of ``traj.tau``
            (e.g. the effort commands of a closed-loop run; ``traj.tau`` is then drawn as
            "recorded effort").
        weights: Q's diagonal for ``optimal`` and the costs (default ones).
        title: text above each figure (default: the system's name).
        dpi: resolution of the PNGs.

    Returns:
        The paths written, in the order of :data:`FIGURES`.

    Raises:
        TrajectoryError: bad trajectory or torque shapes; CoopDynamicsError: the folder cannot be made.
    """
    data = figure_data(system, traj, forward_torques=forward_torques, weights=weights, title=title)
    return save_figures(data, out_dir, dpi=dpi)


def save_figures(data: FigureData, out_dir: str | os.PathLike[str], *, dpi: int = 100) -> list[Path]:
    """Draw and write every figure of ``data`` to ``out_dir/<name>.png``; returns the paths."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise CoopDynamicsError(f"{out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CoopDynamicsError(f"{out}: cannot create the output folder ({exc.strerror or exc})") from None
    paths = []
    for name in FIGURES:
        fig = build_figures(data, [name])[name]
        path = out / f"{name}.png"
        try:
            fig.savefig(path, dpi=dpi)
        except OSError as exc:
            raise CoopDynamicsError(f"{path}: cannot write ({exc.strerror or exc})") from None
        paths.append(path)
    return paths


# =========================================================================== sources


@dataclass
class Recording:
    """A trajectory loaded from a file, with the applied torques if the file has them.

    Attributes:
        trajectory: the joint trajectory (``tau`` = the JointState effort, or a CSV's ``tau.*``).
        commands: ``(T, N)`` effort commands in effect at each sample (zero-order hold; NaN
            before the first command of an arm), or None.
        source: the path read.
        start_stamp_ns: stamp of the first sample (bags; 0 for CSVs): ``t = (stamp - start) 1e-9``.
    """

    trajectory: Trajectory
    commands: np.ndarray | None
    source: Path
    start_stamp_ns: int = 0


def _is_mcap_file(path: Path) -> bool:
    if path.suffix.lower() == ".mcap":
        return True
    try:
        with path.open("rb") as fh:
            return fh.read(5) == _MCAP_MAGIC
    except OSError:
        return False


def load_recording(path: str | os.PathLike[str], system: System) -> Recording:
    """Load a trajectory CSV or a rosbag2 MCAP bag (folder or ``.mcap``) for ``system``.

    Raises:
        TrajectoryError: the path does not exist, is not a CSV/MCAP bag, or lacks the joint states.
        RecordingError: the bag is unreadable or corrupt.
    """
    p = Path(path)
    if not p.exists():
        raise TrajectoryError(f"{p}: no such file or folder (expected a bag folder, an .mcap or a trajectory .csv)")
    if p.is_dir():
        if any(p.glob("*.db3")) and not any(p.glob("*.mcap")):
            raise TrajectoryError(f"{p}: a SQLite (.db3) bag; only MCAP bags are supported")
        return read_bag_recording(p, system)
    if _is_mcap_file(p):
        return read_bag_recording(p, system)
    if p.suffix.lower() == ".db3":
        raise TrajectoryError(f"{p}: a SQLite (.db3) bag; only MCAP bags are supported")
    return read_csv_recording(p, system)


def load_source(path: str | os.PathLike[str], system: System) -> Trajectory:
    """The joint trajectory of a CSV or an MCAP bag (see :func:`load_recording`)."""
    return load_recording(path, system).trajectory


def read_csv_recording(path: str | os.PathLike[str], system: System) -> Recording:
    """A trajectory CSV (``t, q.*, dq.*, ddq.*``); ``tau.*`` columns, if all present, become ``tau``."""
    from coop_dynamics.io.csvio import read_torques, read_trajectory, torque_header

    p = Path(path)
    traj = read_trajectory(p, system.joint_names)
    try:
        with p.open(encoding="utf-8") as fh:
            header = {h.strip() for h in fh.readline().strip().split(",")}
    except (OSError, UnicodeDecodeError):
        header = set()
    if set(torque_header(system.joint_names)) <= header:
        _, traj.tau = read_torques(p, system.joint_names)
    return Recording(traj, None, p, 0)


def _stamp_ns(msg: Any) -> int:
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _field(msg: Any, name: str) -> np.ndarray:
    return np.asarray(getattr(msg, name), dtype=float).reshape(-1)


def _find_topic(topics: Mapping[str, str], wanted: str) -> str | None:
    """``wanted`` itself, or the one topic that ends with it (a namespaced recording)."""
    if wanted in topics:
        return wanted
    matches = [t for t in topics if t.endswith(wanted)]
    return matches[0] if len(matches) == 1 else None


@dataclass
class _ArmSeries:
    stamp: np.ndarray  # (K,) int ns
    log: np.ndarray  # (K,) int ns
    q: np.ndarray  # (K, n)
    dq: np.ndarray | None
    effort: np.ndarray | None


def _arm_series(bag: Path, topic: str, arm_name: str, joint_names: Sequence[str], messages: list) -> _ArmSeries:
    n = len(joint_names)
    stamps, logs, qs, dqs, efs = [], [], [], [], []
    has_v, has_e = True, True
    for log, msg in messages:
        names = list(msg.name)
        if names:
            index = {nm: i for i, nm in enumerate(names)}
            missing = [j for j in joint_names if j not in index]
            if missing:
                raise TrajectoryError(f"{bag}: {topic} at log time {log} ns: joint {missing[0]!r} of {arm_name} "
                                      f"is not in name {names}")
            order = [index[j] for j in joint_names]
            size = len(names)
        else:
            order = list(range(n))
            size = n
        pos = _field(msg, "position")
        if len(pos) != size:
            raise TrajectoryError(f"{bag}: {topic} at log time {log} ns: {len(pos)} positions for {size} joints")
        vel, eff = _field(msg, "velocity"), _field(msg, "effort")
        has_v = has_v and len(vel) == size
        has_e = has_e and len(eff) == size
        stamps.append(_stamp_ns(msg))
        logs.append(int(log))
        qs.append(pos[order])
        dqs.append(vel[order] if len(vel) == size else np.full(n, np.nan))
        efs.append(eff[order] if len(eff) == size else np.full(n, np.nan))
    stamp = np.array(stamps, dtype=np.int64)
    log_arr = np.array(logs, dtype=np.int64)
    if not np.any(stamp):  # unstamped publisher: fall back to the receive time
        stamp = log_arr.copy()
    order = np.argsort(stamp, kind="stable")
    stamp, log_arr = stamp[order], log_arr[order]
    keep = np.append(stamp[1:] != stamp[:-1], True)  # a repeated stamp: keep the last message
    sel = order[keep]
    q = np.array(qs)[sel]
    bad = ~np.isfinite(q)
    if bad.any():
        k = int(np.argwhere(bad)[0][0])
        raise TrajectoryError(f"{bag}: {topic}: non-finite position at stamp {stamp[keep][k]} ns")
    return _ArmSeries(stamp[keep], log_arr[keep], q, np.array(dqs)[sel] if has_v else None,
                      np.array(efs)[sel] if has_e else None)


def _resample(x_src: np.ndarray, y_src: np.ndarray, x_dst: np.ndarray) -> np.ndarray:
    """Linear interpolation of the columns of ``y_src`` (identity where the stamps coincide)."""
    if len(x_src) == len(x_dst) and np.array_equal(x_src, x_dst):
        return y_src.copy()
    xs = (x_src - x_dst[0]).astype(float)
    xd = (x_dst - x_dst[0]).astype(float)
    return np.column_stack([np.interp(xd, xs, y_src[:, c]) for c in range(y_src.shape[1])])


def read_bag_recording(path: str | os.PathLike[str], system: System) -> Recording:
    """Read ``/<arm>/joint_states`` (and ``/<arm>/effort_commands``) of every arm from an MCAP bag.

    * Joints are matched by name (any order; a message without names must list the arm's
      joints in config order). Times are the header stamps (the receive times if a publisher
      leaves them zero); a repeated stamp keeps the last message.
    * The arms are aligned on arm 1's stamps inside the interval every arm covers (the other
      arms are interpolated linearly onto them; equal stamps are taken as they are), and
      ``t`` starts at 0 at the first common stamp.
    * ``dq`` from the velocity field (from ``np.gradient`` of the positions if it is empty);
      ``ddq = np.gradient(dq, t)``; ``tau`` from the effort field (None if empty).
    * Effort commands (Float64MultiArray, the arm's joints in config order) carry no stamp, so
      they are placed by receive time: the command of sample k is the last one received
      before arm 1's next joint state (in a lockstep loop: the command computed from state k,
      applied over ``[t_k, t_k+1)``), held while no newer one arrives, NaN before the first.

    Raises:
        TrajectoryError: a joint-state topic is missing or empty, a joint is missing, fewer than 2 samples.
        RecordingError: unreadable bag.
    """
    from coop_dynamics.io.bag_reader import bag_info, read_messages

    bag = Path(path)
    info = bag_info(bag)
    topics = {name: entry.get("type", "") for name, entry in info["topics"].items()}
    js_topics, cmd_topics = [], []
    for arm in system.arms:
        topic = _find_topic(topics, f"/{arm.name}/joint_states")
        if topic is None:
            present = ", ".join(sorted(t for t, ty in topics.items() if ty == JOINT_STATES)) or "none"
            raise TrajectoryError(f"{bag}: no joint states of {arm.name}: topic /{arm.name}/joint_states "
                                  f"({JOINT_STATES}) not in the bag (joint-state topics present: {present})")
        if topics[topic] != JOINT_STATES:
            raise TrajectoryError(f"{bag}: {topic} has type {topics[topic]}, expected {JOINT_STATES}")
        js_topics.append(topic)
        ct = _find_topic(topics, f"/{arm.name}/effort_commands")
        cmd_topics.append(ct if ct is not None and topics[ct] == FLOAT64_ARRAY else None)
    wanted = js_topics + [c for c in cmd_topics if c]
    by_topic: dict[str, list] = {t: [] for t in wanted}
    for m in read_messages(bag, wanted):
        by_topic[m.topic].append((m.log_time_ns, m.data))
    series = []
    for arm, topic in zip(system.arms, js_topics):
        if not by_topic[topic]:
            raise TrajectoryError(f"{bag}: no joint states of {arm.name}: {topic} holds no messages")
        series.append(_arm_series(bag, topic, arm.name, arm.joint_names, by_topic[topic]))
    lo = max(s.stamp[0] for s in series)
    hi = min(s.stamp[-1] for s in series)
    base = series[0].stamp[(series[0].stamp >= lo) & (series[0].stamp <= hi)]
    if len(base) < 2:
        raise TrajectoryError(f"{bag}: the arms' joint states share fewer than 2 samples in time "
                              f"(common interval {lo}..{hi} ns); cannot differentiate")
    t = (base - base[0]).astype(float) * 1e-9
    n = system.dof
    q, dq, effort = np.empty((len(base), n)), np.empty((len(base), n)), np.empty((len(base), n))
    has_effort = all(s.effort is not None for s in series)
    for s, sl in zip(series, system.arm_slices):
        q[:, sl] = _resample(s.stamp, s.q, base)
        if s.dq is not None:
            dq[:, sl] = _resample(s.stamp, s.dq, base)
        else:
            dq[:, sl] = np.gradient(q[:, sl], t, axis=0)
        if has_effort:
            effort[:, sl] = _resample(s.stamp, s.effort, base)
    ddq = np.gradient(dq, t, axis=0)
    traj = Trajectory(t, q, dq, ddq, tuple(system.joint_names), tau=effort if has_effort else None)

    commands = None
    if any(cmd_topics):
        # the command of sample k: the last one received before arm 1's next joint state
        in_base = (series[0].stamp >= lo) & (series[0].stamp <= hi)
        base_log = series[0].log[in_base]
        window_end = np.append(base_log[1:], np.iinfo(np.int64).max)
        commands = np.full((len(base), n), np.nan)
        for arm, sl, topic in zip(system.arms, system.arm_slices, cmd_topics):
            if topic is None or not by_topic[topic]:
                continue
            logs = np.array([lg for lg, _ in by_topic[topic]], dtype=np.int64)
            values = []
            for lg, msg in by_topic[topic]:
                v = _field(msg, "data")
                if len(v) != arm.dof:
                    raise TrajectoryError(f"{bag}: {topic} at log time {lg} ns: {len(v)} values for "
                                          f"{arm.dof} joints of {arm.name}")
                values.append(v)
            order = np.argsort(logs, kind="stable")
            logs, vals = logs[order], np.array(values)[order]
            idx = np.searchsorted(logs, window_end, side="left") - 1
            ok = idx >= 0
            commands[ok, sl] = vals[idx[ok]]
    return Recording(traj, commands, bag, int(base[0]))


# =========================================================================== CLI


def plot_main(args: argparse.Namespace) -> int:
    """``coop-dynamics plot SOURCE --out DIR [--config FILE]``: write the figures, print their paths.

    Returns 0. Raises CoopDynamicsError subclasses (TrajectoryError, ConfigError,
    RecordingError) for bad input; the CLI prints them as one line and exits 2.
    """
    from coop_dynamics.model.config import default_config_path, load_system

    system = load_system(getattr(args, "config", None) or default_config_path())
    rec = load_recording(args.source, system)
    weights = getattr(args, "weights", None)
    if isinstance(weights, str):
        weights = [float(x) for x in weights.split(",") if x.strip()]
    data = figure_data(system, rec.trajectory, forward_torques=rec.commands, weights=weights,
                       title=f"{system.name} ({rec.source.name})")
    paths = save_figures(data, args.out)
    for md in data.methods.values():
        cap = md.capacity
        if cap is None:
            print(f"{md.method}: {md.error}")
        elif cap.feasible:
            where = f", {cap.limiting_joint} saturates first at t = {cap.limiting_time_s:.4f} s" if cap.limiting_joint else ""
            print(f"{md.method}: energy {md.energy:.6g}, capacity {cap.capacity_kg:.4f} kg{where}")
        else:
            print(f"{md.method}: energy {md.energy:.6g}, capacity infeasible: {cap.reason}")
    print(f"wrote {len(paths)} figures from {len(rec.trajectory)} samples:")
    for p in paths:
        print(p)
    return 0
