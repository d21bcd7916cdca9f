"""Studies that search instead of sweeping: Sobol goals and the fastest move per goal (ROS-free).

* ``goals: {sobol: {n: 256, seed: 0, dx: {from: -0.04, to: 0.04}, dy: {...}}}``: ``n`` goals of a
  scrambled Sobol sequence (``scipy.stats.qmc``) in the box of the axes given (the others 0),
  deterministic for a seed; far more distinct values per axis than a grid of the same size.
* ``search: {fastest: {payload_kg: [2, 5], durations: {from: 0.3, to: 3.0}, tolerance_s: 0.01}}``:
  for every goal and payload level the shortest move duration at which each method still carries
  that payload. One IK at the longest duration; a shorter move is the same path in uniformly
  scaled time (q the same, dq / s, ddq / s^2 for T = s T_max), so each bisection step is one
  capacity evaluation. The row's ``duration_s`` is the duration found, ``target_kg`` the level.
  ``timing: uniform`` (default) bisects over uniform time scaling; ``timing: time_optimal`` retimes the
  task's path for the payload (:func:`coop_dynamics.load.time_optimal.time_optimal_timing`, at rest at
  both ends, 100 grid intervals, output at the spec's ``dt``): one retiming per task and method, the
  row's ``capacity_kg`` the exact DLCC of the timed trajectory (>= the level).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from coop_dynamics.model.reader import Reader

if TYPE_CHECKING:
    from coop_dynamics.model.system import System


#: most Sobol points (2^20)
MAX_SOBOL = 1 << 20


def sobol_goals(r: Reader, goal_axes: tuple[str, ...]) -> list[tuple[float, ...]]:
    """The goals of ``{sobol: {n, seed, <axis>: {from, to}, ...}}`` (axes of ``goal_axes``; the others 0)."""
    from scipy.stats import qmc

    GOAL_AXES = goal_axes
    r.check_keys(("n", "seed") + GOAL_AXES)
    n, seed = r.get("n"), r.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_SOBOL:
        raise r.error(f"must be an integer from 1 to {MAX_SOBOL}, got {n!r}", "n")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise r.error(f"must be an integer, got {seed!r}", "seed")
    axes = [a for a in GOAL_AXES if r.has(a)]
    if not axes:
        raise r.error("must give the box of at least one goal axis (e.g. dx: {from: -0.04, to: 0.04})")
    lo, hi = [], []
    for a in axes:
        c = r.child(a)
        c.check_keys(("from", "to"))
        lo.append(c.number("from"))
        hi.append(c.number("to"))
        if hi[-1] <= lo[-1]:
            raise c.error(f"must be > from ({lo[-1]:g})", "to")
    pts = qmc.scale(qmc.Sobol(len(axes), scramble=True, seed=seed).random(n), lo, hi)
    out = []
    for p in pts:
        g = dict(zip(axes, (round(float(x), 12) for x in p)))
        out.append(tuple(g.get(a, 0.0) for a in GOAL_AXES))
    return out


#: retimings for ``search: fastest`` (``timing:``): name -> how the shortest duration is found
TIMINGS: dict[str, str] = {
    "uniform": "bisection over a uniform scaling of time",
    "time_optimal": "the time-optimal retiming of the path for the payload",
}


def read_search(r: Reader) -> dict[str, Any]:
    """``{fastest: {payload_kg, durations: {from, to}, tolerance_s, timing}}`` as a flat dict (``kind``...)."""
    r.require_mapping()
    if list(r.data) != ["fastest"]:
        raise r.error("must be {fastest: {payload_kg: [...], durations: {from: ..., to: ...}}}")
    f = r.child("fastest")
    f.check_keys(("payload_kg", "durations", "tolerance_s", "timing"))
    kg = [float(x) for x in f.vector("payload_kg", None)]
    if not kg or min(kg) < 0:
        raise f.error("must be a non-empty list of masses >= 0 (kg)", "payload_kg")
    d = f.child("durations")
    d.check_keys(("from", "to"))
    lo, hi = d.number("from", positive=True), d.number("to", positive=True)
    if hi <= lo:
        raise d.error(f"must be > from ({lo:g} s)", "to")
    timing = f.string("timing", "uniform", tuple(TIMINGS))
    return {
        "kind": "fastest",
        "payload_kg": kg,
        "min_duration_s": lo,
        "max_duration_s": hi,
        "tolerance_s": f.number("tolerance_s", 0.01, positive=True),
        "timing": timing,
    }


def scaled(t: np.ndarray, dq: np.ndarray, ddq: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same path in time scaled by ``s`` (T' = s T): t s, dq / s, ddq / s^2."""
    return t * s, dq / s, ddq / (s * s)


def fastest_duration(carries: Callable[[float], bool], lo: float, hi: float, tol: float) -> float:
    """The shortest duration in ``[lo, hi]`` whose move ``carries`` the payload, by bisection to ``tol``.

    ``carries(hi)`` must hold (the caller checks); assumes that a slower move carries at least
    as much (true of the uniform scaling for every method here: inertial and velocity torques
    shrink as 1/s^2 and 1/s). Returns ``lo`` when even the fastest move carries it.
    """
    if carries(lo):
        return lo
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if carries(mid) else (mid, hi)
    return hi


def run_fastest(system: System, spec: Any, task: Any, traj: Any, method: str, split: str, row: dict[str, Any]) -> None:
    """Fill ``row`` with the fastest duration of ``method`` for ``task.target_kg`` along ``traj`` (at T_max)."""
    from coop_dynamics.load.capacity import best_capacity, load_capacity

    s_cfg = spec.search
    t_max = s_cfg["max_duration_s"]
    if s_cfg["timing"] == "time_optimal":
        _run_time_optimal(system, spec, task, traj, method, split, row)
        return

    def capacity(duration: float):
        t, dq, ddq = scaled(traj.t, traj.dq, traj.ddq, duration / t_max)
        if method == "best":
            return best_capacity(system, t, traj.q, dq, ddq, task.payload, spec.force_bound, spec.moment_bound)
        return load_capacity(
            system,
            t,
            traj.q,
            dq,
            ddq,
            method,
            task.weights,
            task.payload,
            internal_force_bound=spec.force_bound,
            internal_moment_bound=spec.moment_bound,
            split=split or None,
        )

    def carries(duration: float) -> bool:
        res = capacity(duration)
        return bool(res.feasible) and res.capacity_kg >= task.target_kg

    if not carries(t_max):
        row.update(
            duration_s=t_max,
            capacity_kg=float(capacity(t_max).capacity_kg),
            feasible=False,
            limiting_joint="",
            limiting_time_s=math.nan,
            limiting_bound="",
            minimum_kg=math.nan,
            reason=f"fastest: {task.target_kg:g} kg is not carried even in {t_max:g} s",
        )
        return
    best = fastest_duration(carries, s_cfg["min_duration_s"], t_max, s_cfg["tolerance_s"])
    res = capacity(best)
    row.update(
        duration_s=best,
        capacity_kg=float(res.capacity_kg),
        feasible=True,
        limiting_joint=res.limiting_joint or "",
        limiting_time_s=math.nan if res.limiting_time_s is None else float(res.limiting_time_s),
        limiting_bound=res.limiting_bound or "",
        minimum_kg=float(res.minimum_kg),
        reason=f"fastest: {task.target_kg:g} kg ({s_cfg['timing']})",
    )


#: grid intervals of a study's time-optimal retiming
TIME_OPTIMAL_GRID = 100


def _run_time_optimal(
    system: System, spec: Any, task: Any, traj: Any, method: str, split: str, row: dict[str, Any]
) -> None:
    """``timing: time_optimal``: the fastest timing of the task's path carrying ``task.target_kg``, and its DLCC."""
    from coop_dynamics.load.capacity import best_capacity, load_capacity
    from coop_dynamics.load.joint_path import path_from_trajectory
    from coop_dynamics.load.time_optimal import time_optimal_timing

    path = path_from_trajectory(traj.t, traj.q, traj.dq, traj.ddq, tuple(system.joint_names))
    res = time_optimal_timing(
        system,
        path,
        task.target_kg,
        task.payload,
        method,
        task.weights,
        TIME_OPTIMAL_GRID,
        spec.dt,
        split=split or None,
        force_bound=spec.force_bound,
        moment_bound=spec.moment_bound,
    )
    timed = res.trajectory
    if not res.feasible or timed is None:
        row.update(
            duration_s=math.nan,
            capacity_kg=math.nan,
            feasible=False,
            limiting_joint="",
            limiting_time_s=math.nan,
            limiting_bound="",
            minimum_kg=math.nan,
            reason=f"fastest: {task.target_kg:g} kg: {res.reason or 'no timing'} (time_optimal)",
        )
        return
    if method == "best":
        cap = best_capacity(
            system, timed.t, timed.q, timed.dq, timed.ddq, task.payload, spec.force_bound, spec.moment_bound
        )
    else:
        cap = load_capacity(
            system,
            timed.t,
            timed.q,
            timed.dq,
            timed.ddq,
            method,
            task.weights,
            task.payload,
            internal_force_bound=spec.force_bound,
            internal_moment_bound=spec.moment_bound,
            split=split or None,
        )
    row.update(
        duration_s=float(res.duration_s),
        capacity_kg=float(cap.capacity_kg),
        feasible=bool(cap.feasible),
        limiting_joint=cap.limiting_joint or "",
        limiting_time_s=math.nan if cap.limiting_time_s is None else float(cap.limiting_time_s),
        limiting_bound=cap.limiting_bound or "",
        minimum_kg=float(cap.minimum_kg),
        reason=f"fastest: {task.target_kg:g} kg (time_optimal)",
    )
