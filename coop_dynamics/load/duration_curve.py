"""Minimal duration against payload: the time-optimal timing beside uniform time scaling (beyond the paper).

Uniform time scaling slows a whole timed move by one factor k: ``t -> k t``, ``dq -> dq / k``,
``ddq -> ddq / k^2``; the shortest k whose DLCC (the closed form of
:func:`coop_dynamics.load.capacity.load_capacity`, eq. 36) reaches the payload is found by
bisection (:func:`uniform_scaling_duration`). The time-optimal timing
(:func:`coop_dynamics.load.time_optimal.time_optimal_timing`) slows only where a motor binds; the
curve (:func:`payload_duration_curve`) gives both per payload and method.

A timing of the path is needed to scale: a trajectory's own, or for a path without one (an
object path) the quintic rest-to-rest timing ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` that the
capacity studies and reference_node use (:func:`quintic_timing`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.load.joint_path import JointPath
from coop_dynamics.model.system import System


def quintic_timing(path: JointPath, duration: float = 1.0, samples: int = 1001) -> Trajectory:
    """The path timed by the quintic rest-to-rest s(t) over ``duration`` (dq = q' ds, ddq = q' dds + q'' ds^2)."""
    t = np.linspace(0.0, duration, samples)
    tau = t / duration
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration
    dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2
    q, q1, q2 = path(s)
    return Trajectory(t, q, q1 * ds[:, None], q1 * dds[:, None] + q2 * (ds * ds)[:, None], path.joint_names)


def scaled(traj: Trajectory, k: float) -> Trajectory:
    """``traj`` slowed uniformly by the factor ``k`` (duration x k)."""
    return Trajectory(traj.t * k, traj.q, traj.dq / k, traj.ddq / (k * k), traj.joint_names)


def _capacity(
    system: System, traj: Trajectory, method: str, weights, payload: str, split, force_bound, moment_bound
) -> float:
    """The DLCC of ``traj`` (eq. 36 closed form; ``best``: the LP of any distribution), nan when none."""
    from coop_dynamics.load.capacity import load_capacity

    if method == "best":
        from coop_dynamics.load.capacity import best_capacity

        res = best_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, payload, force_bound, moment_bound)
    else:
        res = load_capacity(
            system,
            traj.t,
            traj.q,
            traj.dq,
            traj.ddq,
            method,
            weights,
            payload,
            internal_force_bound=force_bound,
            internal_moment_bound=moment_bound,
            split=split,
        )
    return res.capacity_kg if res.feasible else float("nan")


def uniform_scaling_duration(
    system: System,
    traj: Trajectory,
    mass: float,
    method: str = "zero_internal",
    weights=None,
    payload: str | None = None,
    split: str | None = None,
    force_bound: float | None = None,
    moment_bound: float | None = None,
    tolerance: float = 1e-5,
    max_factor: float = 1e4,
) -> float:
    """The shortest duration ``k T`` of ``traj`` slowed uniformly whose DLCC is >= ``mass`` (bisection on k).

    Returns inf when even ``max_factor`` times slower does not carry it (e.g. it cannot be held
    at rest). The DLCC is the closed form (eq. 36), evaluated ~40 times.
    """
    payload = payload or system.payload
    duration = float(traj.t[-1] - traj.t[0])

    def carries(k: float) -> bool:
        cap = _capacity(system, scaled(traj, k), method, weights, payload, split, force_bound, moment_bound)
        return bool(cap >= mass)

    lo, hi = 1.0, 1.0
    if carries(1.0):
        while carries(lo / 2) and lo > 1e-6:
            lo /= 2
        hi, lo = lo, lo / 2
    else:
        while not carries(hi):
            lo, hi = hi, hi * 2
            if hi > max_factor:
                return float("inf")
    while hi - lo > tolerance * hi:
        mid = 0.5 * (lo + hi)
        if carries(mid):
            hi = mid
        else:
            lo = mid
    return hi * duration


@dataclass
class CurvePoint:
    """One payload and method of the curve."""

    mass_kg: float
    method: str
    time_optimal_s: float
    uniform_s: float
    feasible: bool
    reason: str = ""

    @property
    def ratio(self) -> float:
        """time-optimal / uniform duration (nan when either is missing)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return float(self.time_optimal_s / self.uniform_s) if self.uniform_s > 0 else float("nan")

    def to_dict(self) -> dict:
        out = dict(self.__dict__, ratio=self.ratio)
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}


def payload_duration_curve(
    system: System,
    path: JointPath,
    masses: Sequence[float],
    methods: Sequence[str],
    base: Trajectory | None = None,
    payload: str | None = None,
    weights=None,
    grid: int = 100,
    dt: float = 0.001,
    start_speed=0.0,
    end_speed=0.0,
    force_bound: float | None = None,
    moment_bound: float | None = None,
) -> list[CurvePoint]:
    """Minimal duration per payload and method, time-optimal and by uniform scaling of ``base``
    (default: :func:`quintic_timing` of the path)."""
    from coop_dynamics.load.time_optimal import time_optimal_timing

    base = base if base is not None else quintic_timing(path)
    out = []
    for method in methods:
        w = weights if method == "optimal" else None
        for m in masses:
            res = time_optimal_timing(
                system,
                path,
                float(m),
                payload,
                method,
                w,
                grid,
                dt,
                True,
                start_speed,
                end_speed,
                force_bound=force_bound,
                moment_bound=moment_bound,
            )
            uni = uniform_scaling_duration(system, base, float(m), method, w, payload, None, force_bound, moment_bound)
            out.append(
                CurvePoint(
                    float(m), method, res.duration_s if res.feasible else float("nan"), uni, res.feasible, res.reason
                )
            )
    return out


def plot_duration_curve(points: Sequence[CurvePoint], out_png: str | Path, title: str = "") -> Path:
    """Minimal duration against payload: one colour per method, solid time-optimal, dashed uniform scaling.

    matplotlib is imported here (Agg canvas, as :func:`coop_dynamics.load.capacity_curve.plot_capacity_curve`).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.5), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for i, method in enumerate(dict.fromkeys(p.method for p in points)):
        sel = sorted((p for p in points if p.method == method), key=lambda p: p.mass_kg)
        m = np.array([p.mass_kg for p in sel])
        ax.plot(m, [p.time_optimal_s for p in sel], "o-", color=f"C{i}", label=f"{method}: time-optimal")
        ax.plot(m, [p.uniform_s for p in sel], "s--", color=f"C{i}", alpha=0.7, label=f"{method}: uniform scaling")
    ax.set_xlabel("payload (kg)")
    ax.set_ylabel("minimal duration (s)")
    ax.set_title(title or "Fastest move against payload")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out
