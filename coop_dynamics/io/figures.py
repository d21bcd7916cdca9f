"""Figures like the paper's Figs. 4-8 from the arrays of :func:`~coop_dynamics.io.figure_arrays.figure_data`.

Five PNGs (:data:`FIGURES`):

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
display, no global state), so figures can be made from worker threads and in tests. Recordings
(trajectory CSVs, rosbag2 MCAP bags) become trajectories in :mod:`coop_dynamics.io.recorded_trajectory`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.io.atomic import atomic_write
from coop_dynamics.io.figure_arrays import FigureData, MethodData, figure_data
from coop_dynamics.model.system import System

__all__ = ["FIGURES", "build_figures", "figure_lines", "plot_trajectory_figures", "save_figures"]

#: the figures written, in order (file name = key + ".png")
FIGURES = ("joints", "object", "torques", "torque_norm_cost", "envelopes")
METHOD_LABELS = {"zero_internal": "zero internal force (eq. 30)", "optimal": "optimal (eqs. 31-35)"}
METHOD_COLORS = {"zero_internal": "tab:blue", "optimal": "tab:orange"}
APPLIED_COLOR = "black"
ARM_STYLES = ("-", "--", ":", "-.")


def _new_figure(width: float, height: float) -> Figure:
    # no layout engine: constrained layout doubles the drawing time of a many-panel figure,
    # and these grids are regular enough for fixed margins (see _margins)
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _margins(
    fig: Figure,
    *,
    left: float = 0.85,
    right: float = 0.25,
    top: float = 0.75,
    bottom: float = 0.6,
    hgap: float = 0.55,
    wgap: float = 0.85,
    rows: int = 1,
    cols: int = 1,
) -> None:
    """Place the subplot grid with margins and gaps given in inches."""
    w, h = fig.get_size_inches()
    axes_h = (h - top - bottom - hgap * (rows - 1)) / rows
    axes_w = (w - left - right - wgap * (cols - 1)) / cols
    fig.subplots_adjust(
        left=left / w,
        right=1 - right / w,
        top=1 - top / h,
        bottom=bottom / h,
        hspace=hgap / axes_h if rows > 1 else 0.2,
        wspace=wgap / axes_w if cols > 1 else 0.2,
    )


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
            ax.plot(
                data.t,
                data.applied[:, j],
                color=APPLIED_COLOR,
                linestyle="--",
                linewidth=1.4,
                label=data.applied_label,
                gid=f"tau:applied:{name}",
            )
        if data.recorded_effort is not None:
            ax.plot(
                data.t,
                data.recorded_effort[:, j],
                color="gray",
                linewidth=0.9,
                alpha=0.8,
                label="recorded effort",
                gid=f"tau:effort:{name}",
            )
        for method, md in data.methods.items():
            if md.tau is not None:
                ax.plot(
                    data.t,
                    md.tau[:, j],
                    color=METHOD_COLORS[method],
                    label=METHOD_LABELS[method],
                    gid=f"tau:{method}:{name}",
                )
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
        ax_n.plot(
            data.t, data.applied_norm, color=APPLIED_COLOR, linestyle="--", label=data.applied_label, gid="norm:applied"
        )
        ax_c.plot(
            data.t,
            data.applied_cumulative_cost,
            color=APPLIED_COLOR,
            linestyle="--",
            label=f"{data.applied_label}: total {data.applied_energy:.4g}",
            gid="cost:applied",
        )
    for method, md in data.methods.items():
        if md.tau is None:
            continue
        ax_n.plot(data.t, md.norm, color=METHOD_COLORS[method], label=METHOD_LABELS[method], gid=f"norm:{method}")
        ax_c.plot(
            data.t,
            md.cumulative_cost,
            color=METHOD_COLORS[method],
            label=f"{METHOD_LABELS[method]}: total {md.energy:.4g}",
            gid=f"cost:{method}",
        )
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
    return (
        f"{head}\ncapacity {cap.capacity_kg:.4g} kg ({cap.payload}); "
        f"{cap.limiting_joint} saturates first at t = {cap.limiting_time_s:.3f} s"
    )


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
            ax.plot(
                data.t,
                data.envelope_max[:, j],
                color="0.35",
                linestyle="--",
                linewidth=1.0,
                label="envelope tau_max",
                gid=f"envelope:{md.method}:max:{name}",
            )
            ax.plot(
                data.t,
                data.envelope_min[:, j],
                color="0.35",
                linestyle=":",
                linewidth=1.0,
                label="envelope tau_min",
                gid=f"envelope:{md.method}:min:{name}",
            )
            if md.tau_at_capacity is not None:
                ax.plot(
                    data.t,
                    md.tau_at_capacity[:, j],
                    color=METHOD_COLORS[md.method],
                    label=f"tau at {md.payload_kg:.4g} kg",
                    gid=f"envelope:{md.method}:tau:{name}",
                )
            title = name
            if (
                cap is not None
                and cap.feasible
                and cap.limiting_joint == name
                and md.limiting_sample is not None
                and md.tau_at_capacity is not None
            ):
                k = md.limiting_sample
                ax.plot(
                    [data.t[k]],
                    [md.tau_at_capacity[k, j]],
                    marker="o",
                    markersize=9,
                    color="red",
                    markerfacecolor="none",
                    markeredgewidth=2,
                    linestyle="none",
                    label="saturates first",
                    gid=f"envelope:{md.method}:limit",
                )
                ax.axvline(data.t[k], color="red", linewidth=0.8, alpha=0.6)
                for spine in ax.spines.values():
                    spine.set_edgecolor("red")
                    spine.set_linewidth(2.0)
                title = f"{name}: saturates first ({cap.limiting_bound}) at t = {cap.limiting_time_s:.3f} s"
                ax.set_title(title, color="red", fontsize="medium", fontweight="bold")
            elif (
                cap is not None
                and not cap.feasible
                and md.tau_at_capacity is not None
                and np.any(
                    (md.tau_at_capacity[:, j] > data.envelope_max[:, j])
                    | (md.tau_at_capacity[:, j] < data.envelope_min[:, j])
                )
            ):
                ax.set_title(f"{name}: outside its envelope at {md.payload_kg:.4g} kg", color="red", fontsize="medium")
            else:
                ax.set_title(title, fontsize="medium")
            if j == 0 and (cap is None or not cap.feasible):
                reason = md.error or (cap.reason if cap is not None else "") or "infeasible"
                msg = "infeasible: " + reason if cap is not None and not cap.feasible else reason
                ax.text(
                    0.5,
                    0.5,
                    _wrap(msg, 60),
                    transform=ax.transAxes,
                    ha="center",
                    va="center",
                    fontsize="small",
                    color="red",
                    bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "red"},
                )
            ax.set_ylabel("N m")
            ax.grid(True, alpha=0.3)
        grid[0, c].annotate(
            _capacity_header(md),
            xy=(0.5, 1.0),
            xytext=(0, 22),
            xycoords="axes fraction",
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize="medium",
            fontweight="bold",
        )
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


def plot_trajectory_figures(
    system: System,
    traj: Trajectory,
    out_dir: str | os.PathLike[str],
    *,
    forward_torques: Any = None,
    weights: Sequence[float] | np.ndarray | None = None,
    title: str | None = None,
    dpi: int = 100,
) -> list[Path]:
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
        with atomic_write(path, "wb") as fh:  # OutputFileError (names the file) on a write error
            fig.savefig(fh, dpi=dpi, format="png")
        paths.append(path)
    return paths
