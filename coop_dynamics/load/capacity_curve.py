"""Load carrying capacity as a function of the internal wrench the object may take (beyond the paper).

The paper's two distributions are the ends of one family. ``zero_internal`` never loads the
object internally; the best any distribution can do (:func:`~coop_dynamics.load.capacity.best_capacity`)
may squeeze, stretch and twist it as hard as helps. In between, the object tolerates internal
forces up to ``F`` (N, per component) and internal moments up to ``F * moment_per_force``
(N m): the best capacity under that bound is one linear programme, and sweeping ``F`` from 0 to
unbounded gives a curve that starts at the ``zero_internal`` capacity and ends at the best
achievable one, non-decreasing in between (each larger bound only enlarges the feasible set).

    curve = capacity_curve(system, traj.t, traj.q, traj.dq, traj.ddq, [0, 1, 2, 5, 10, inf], 0.1)
    plot_capacity_curve(curve, {"zero_internal": 21.7, "optimal": 106.8}, "capacity_curve.png")
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from coop_dynamics.load.capacity import best_capacity
from coop_dynamics.model.system import System


def capacity_curve(
    system: System,
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    force_bounds: Sequence[float],
    moment_per_force: float,
    payload: str | None = None,
) -> list[tuple[float, float, float]]:
    """Best achievable capacity for each allowed internal force (and proportional moment).

    Args:
        system: the system.
        t: ``(T,)`` s; q, dq, ddq: ``(T, N)`` the joint trajectory (loop closed).
        force_bounds: largest |internal force| per component, N, each ``>= 0``; ``inf`` means
            unbounded (the best achievable capacity).
        moment_per_force: m; the moment bound is ``force_bound * moment_per_force`` N m
            (a length of the object, e.g. half its span, is a natural choice; 0 forbids
            internal moments altogether).
        payload: ``"object"`` or ``"point"`` (default: the system's).

    Returns:
        ``[(force_bound_N, moment_bound_Nm, capacity_kg), ...]`` in the order given
        (``capacity_kg`` is ``nan`` where no payload is feasible).

    Raises:
        ValueError: a negative or NaN bound, or a negative or non-finite ``moment_per_force``.
    """
    k = float(moment_per_force)
    if not (math.isfinite(k) and k >= 0):
        raise ValueError(f"moment_per_force must be finite and >= 0 (m), got {moment_per_force!r}")
    out = []
    for fb in force_bounds:
        fb = float(fb)
        if not fb >= 0:
            raise ValueError(f"force bounds must be >= 0 (N), got {fb!r}")
        if math.isinf(fb):
            mb = math.inf if k > 0 else 0.0
            res = best_capacity(system, t, q, dq, ddq, payload, None, None if k > 0 else 0.0)
        else:
            mb = fb * k
            res = best_capacity(system, t, q, dq, ddq, payload, fb, mb)
        out.append((fb, mb, float(res.capacity_kg)))
    return out


def plot_capacity_curve(
    curve: Sequence[tuple[float, float, float]], named: Mapping[str, float], out_png: str | Path
) -> Path:
    """Plot a :func:`capacity_curve` with the named methods' capacities as horizontal lines.

    The unbounded point (force bound ``inf``) cannot sit on the axis: it is drawn as a dashed
    horizontal line labelled "best achievable (unbounded)". A second axis on top gives the
    moment bound when the moments are bounded in proportion to the forces. matplotlib is
    imported here (Agg canvas, no display, no change of the global backend).

    Args:
        curve: ``[(force_bound_N, moment_bound_Nm, capacity_kg), ...]``.
        named: method name -> capacity, kg (e.g. ``{"zero_internal": 21.7, "optimal": 106.8}``).
        out_png: file to write.

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    pts = sorted((f, m, c) for f, m, c in curve if math.isfinite(f))
    unbounded = [c for f, _, c in curve if math.isinf(f)]
    fig = Figure(figsize=(7.0, 4.5), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if pts:
        f = np.array([p[0] for p in pts])
        c = np.array([p[2] for p in pts])
        ax.plot(f, c, "o-", color="C0", label="best achievable within the bound")
    if unbounded and math.isfinite(unbounded[0]):
        ax.axhline(
            unbounded[0], color="C0", ls="--", lw=1.0, label=f"best achievable, unbounded ({unbounded[0]:.2f} kg)"
        )
    for i, (name, cap) in enumerate(named.items()):
        if cap is not None and math.isfinite(cap):
            ax.axhline(cap, color=f"C{i + 1}", ls=":", lw=1.2, label=f"{name} ({cap:.2f} kg)")
    ax.set_xlabel("allowed internal force per component (N)")
    ax.set_ylabel("load carrying capacity (kg)")
    ax.set_title("Capacity against the internal wrench the object may take")
    ax.grid(True, alpha=0.3)
    ratios = [m / f for f, m, _ in pts if f > 0 and math.isfinite(m)]
    if ratios and ratios[0] > 0:
        k = ratios[0]
        top = ax.secondary_xaxis("top", functions=(lambda x: np.multiply(x, k), lambda x: np.divide(x, k)))
        top.set_xlabel("allowed internal moment (N m)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out
