"""Fastest timing of a closed-chain joint path for a payload and a load distribution (TOPP-RA, beyond the paper).

Given a joint path q(s), s in [0, 1] (:mod:`coop_dynamics.load.joint_path`), a payload of mass M
and a distribution method, :func:`time_optimal_timing` finds the fastest s(t) with every motor
inside its torque-speed envelope (paper eq. 36) and every joint within its no-load speed, at rest
at both ends by default.

* **Torques affine in (s'', s'^2).** Along the path ``dq = q' ds``, ``ddq = q' dds + q'' ds^2``,
  and the closed chain's inverse dynamics (eqs. 28-30) is linear in ddq and quadratic in dq;
  ``optimal`` (eqs. 31-35) is a projection that depends on q only. So at every grid point
  ``tau = a dds + b ds^2 + c`` with ``c = ID(q, 0, 0)``, ``a = ID(q, 0, q') - c`` and
  ``b = ID(q, q', q'') - c``: three inverse dynamics per grid point, all of the grid in one
  batched call (:func:`torque_coefficients`, the compiled kernel when available).
* **Reachability** (:mod:`coop_dynamics.load.reachability`): the interpolation scheme (every
  interval's s'' checked at both its ends), the speed term of the envelope by conservative
  linear rows exact at the solution (iterated), the backward pass of controllable sets and the
  greedy forward pass.
* **Between grid points.** With s'' constant per interval the torques between grid points are
  not checked by the grid. The timed trajectory is sampled at ``dt`` and the exact envelope is
  checked at every output sample (the samples the DLCC sees); where a sample lies outside, the
  envelope of the joint at the two grid points around it is narrowed by 1.5x the excess and the
  timing solved again (at most :data:`REPAIR_ROUNDS` times). The result is feasible at every
  output sample and every grid point, or reported as not repaired.

``zero_internal`` (both splits) and ``optimal`` (weights) are affine in (s'', s'^2) as above;
``best`` and ``bounded`` (the internal wrench a decision variable per stage) are in
:mod:`coop_dynamics.load.time_optimal_lp`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.load.envelope import envelope_slopes
from coop_dynamics.load.joint_path import JointPath
from coop_dynamics.load.path_timing import (
    MARGIN,
    REPAIR_ROUNDS,
    TimeOptimalResult,
    envelope_on_path,
    rate_bound,
    sample_timing,
    segments,
    timed_trajectory,
    torque_coefficients,
)
from coop_dynamics.load.reachability import exact_slack, solve
from coop_dynamics.model.system import System

__all__ = ["AFFINE_METHODS", "TimeOptimalResult", "envelope_on_path", "time_optimal_timing", "torque_coefficients"]

#: methods whose torques are affine in (s'', s'^2) for a fixed internal-wrench rule
AFFINE_METHODS = ("zero_internal", "optimal", "zero_internal_inertial")


def _ends(path: JointPath, start_speed: float | str | None, end_speed: float | str | None) -> tuple:
    """x = ds^2 at both ends: a number (ds/dt), ``"input"`` (the source's), None (free)."""
    out = []
    for value, src in ((start_speed, path.start_speed), (end_speed, path.end_speed)):
        if value == "input":
            if not np.isfinite(src):
                raise ValueError("the path has no timing of its own: its end speeds cannot be kept")
            value = src
        out.append(None if value is None else float(value) ** 2)
    return tuple(out)


def time_optimal_timing(
    system: System,
    path: JointPath,
    mass: float,
    payload: str | None = None,
    method: str = "zero_internal",
    weights: Sequence[float] | None = None,
    grid: int = 100,
    dt: float = 0.001,
    speed_term: bool = True,
    start_speed: float | str | None = 0.0,
    end_speed: float | str | None = 0.0,
    split: str | None = None,
    force_bound: float | None = None,
    moment_bound: float | None = None,
    sample: bool = True,
) -> TimeOptimalResult:
    """The fastest timing of ``path`` carrying ``mass`` kg (see the module docstring).

    Args:
        payload: ``object`` (the object's own mass, geometry fixed) or ``point`` (added at C).
        method: ``zero_internal``, ``optimal`` (``weights``), ``zero_internal_inertial``, or
            ``best`` / ``bounded`` (``force_bound``, ``moment_bound``: the internal wrench free
            within them, an LP per stage).
        grid: number of grid intervals N (N + 1 points, even in s).
        dt: output step, s. speed_term: the envelope's speed term and the no-load speeds (False:
            constant limits +-tau_s, as toppra's torque constraint).
        start_speed, end_speed: ds/dt at s = 0 / 1 (0: at rest; ``"input"``: the source's; None: free).
        sample: build the output samples and check them (False: the grid solution only).

    Returns:
        :class:`TimeOptimalResult`; infeasible (``feasible`` False, ``reason``) when the payload
        cannot be held even at rest somewhere on the path, or no timing meets the end speeds.
    """
    payload = payload or system.payload
    if not (np.isfinite(mass) and mass >= 0):
        raise ValueError(f"payload mass must be a finite number >= 0 kg, got {mass}")
    if not isinstance(grid, (int, np.integer)) or not 2 <= grid <= 100_000:
        raise ValueError(f"grid must be an integer from 2 to 100000 intervals, got {grid}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 s, got {dt}")
    x_start, x_end = _ends(path, start_speed, end_speed)
    if path.stops:
        return _piecewise(
            system,
            path,
            float(mass),
            payload,
            method,
            weights,
            int(grid),
            dt,
            speed_term,
            x_start,
            x_end,
            split,
            force_bound,
            moment_bound,
            sample,
        )
    sys_m = system.with_object(system.obj.with_mass(float(mass), payload))
    s = np.linspace(0.0, 1.0, int(grid) + 1)
    q, dq_ds, ddq_ds = path(s)
    if method in ("best", "bounded"):
        from coop_dynamics.load.time_optimal_lp import time_optimal_lp

        return time_optimal_lp(
            sys_m,
            path,
            float(mass),
            payload,
            method,
            s,
            q,
            dq_ds,
            ddq_ds,
            x_start,
            x_end,
            dt,
            speed_term,
            force_bound,
            moment_bound,
            sample,
        )
    a, b, c = torque_coefficients(sys_m, q, dq_ds, ddq_ds, method, weights, split)
    base: dict[str, Any] = dict(method=method, payload=payload, mass_kg=float(mass))
    dq_bound = rate_bound(path, s) if speed_term else None
    env = envelope_on_path(sys_m, a, b, c, dq_ds, speed_term, dq_bound=dq_bound)
    static = np.abs(c) > env.limit
    if np.any(static):
        j, k = (int(v) for v in np.argwhere(static)[0])
        return TimeOptimalResult(
            **base,
            feasible=False,
            duration_s=float("nan"),
            reason=f"the payload cannot be held even at rest: {system.joint_names[k]} needs "
            f"{c[j, k]:.4g} N m at s = {s[j]:.4f} (stall torque {system.stall_torques[k]:g})",
        )
    margin = np.zeros_like(a)
    x_scale = np.ones(len(s))
    prof = solve(s, env, x_start, x_end)
    grid_duration = prof.duration
    rounds = 0
    samples, traj = None, None
    while True:
        if not prof.feasible:
            return TimeOptimalResult(
                **base,
                feasible=False,
                duration_s=float("nan"),
                s=s,
                iterations=prof.iterations,
                reason=f"no timing reaches the end speed{'s' if x_start is not None else ''} "
                f"within the envelopes (controllable set empty at s = "
                f"{s[max(prof.failed_at, 0)]:.4f})",
            )
        if not sample:
            break
        samples = sample_timing(s, prof.x, prof.u, dt)
        excess, speed_ratio, traj = _output_excess(sys_m, path, samples, method, weights, split, speed_term)
        worst = float(max(np.max(excess), np.max(speed_ratio - 1.0) * np.max(system.stall_torques)))
        if worst <= 0 or rounds >= REPAIR_ROUNDS:
            break
        rounds += 1
        iv = samples[4]
        over = np.maximum(excess, 0.0)
        fast = np.divide(1.0 - 1e-9, speed_ratio**2, out=np.ones_like(speed_ratio), where=speed_ratio > 1.0)
        for side in (iv, iv + 1):
            np.add.at(margin, side, 1.5 * over)
            np.minimum.at(x_scale, side, fast)
            x_scale[side] *= np.where(speed_ratio > 1.0, 1.0 - 1e-6, 1.0)
        env = envelope_on_path(sys_m, a, b, c, dq_ds, speed_term, margin, x_scale, dq_bound)
        prof = solve(s, env, x_start, x_end, x_init=prof.x)
    v = np.sqrt(np.maximum(prof.x, 0.0))
    t_grid = np.concatenate([[0.0], np.cumsum(2 * np.diff(s) / (v[:-1] + v[1:]))])
    slack = np.minimum(
        exact_slack(env, np.append(prof.u, prof.u[-1]), prof.x),
        exact_slack(env, np.insert(prof.u, 0, prof.u[0]), prof.x),
    )
    grid_excess = float(np.max(-slack - margin[..., None]))
    res = TimeOptimalResult(
        **base,
        feasible=True,
        duration_s=float(t_grid[-1]),
        s=s,
        speed=v,
        acceleration=prof.u,
        t_grid=t_grid,
        segments=segments(sys_m, env, s, prof.x, prof.u, t_grid),
        grid_duration_s=grid_duration,
        iterations=prof.iterations,
        repair_rounds=rounds,
    )
    if traj is not None:
        res.trajectory = traj  # (the last check's output samples)
        res.max_violation = max(worst, grid_excess)
        if worst > 0:
            res.reason = (
                f"after {rounds} repair rounds an output sample is still {worst:.3g} N m outside its "
                "envelope (a finer --grid helps)"
            )
    else:
        res.max_violation = grid_excess
    return res


def _piecewise(
    system: System,
    path: JointPath,
    mass: float,
    payload: str,
    method: str,
    weights,
    grid: int,
    dt: float,
    speed_term: bool,
    x_start,
    x_end,
    split,
    force_bound,
    moment_bound,
    sample: bool,
) -> TimeOptimalResult:
    """A path with stops inside (``path.stops``): each piece between them timed at rest at the stops
    (:meth:`~coop_dynamics.load.joint_path.JointPath.piece`, its share of the grid by its length in s),
    the results joined end to end (times and s offset; the timed trajectories' junction rows once)."""

    cuts = [0.0, *path.stops, 1.0]
    parts = []
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        span = b - a
        v0 = None if k == 0 and x_start is None else (np.sqrt(x_start) / span if k == 0 else 0.0)
        v1 = None if k == len(cuts) - 2 and x_end is None else (np.sqrt(x_end) / span if k == len(cuts) - 2 else 0.0)
        res = time_optimal_timing(
            system,
            path.piece(a, b),
            mass,
            payload,
            method,
            weights,
            max(2, int(round(grid * span))),
            dt,
            speed_term,
            v0,
            v1,
            split,
            force_bound,
            moment_bound,
            sample,
        )
        if not res.feasible:
            res.reason = f"between the stops at s = {a:.4f} and {b:.4f}: {res.reason}"
            return res
        parts.append((a, span, res))
    t0 = 0.0
    s_all, v_all, u_all, tg_all, segs, trajs = [], [], [], [], [], []
    for i, (a, span, res) in enumerate(parts):
        drop = slice(1, None) if i else slice(None)
        s_all.append(a + span * res.s[drop])
        v_all.append(res.speed[drop] * span)
        u_all.append(res.acceleration * span)
        tg_all.append(t0 + res.t_grid[drop])
        for sg in res.segments:
            segs.append(
                type(sg)(
                    a + span * sg.s_from, a + span * sg.s_to, t0 + sg.t_from, t0 + sg.t_to, sg.joint, sg.bound, sg.phase
                )
            )
        if res.trajectory is not None:
            tr = res.trajectory
            trajs.append(Trajectory(t0 + tr.t[drop], tr.q[drop], tr.dq[drop], tr.ddq[drop], tr.joint_names))
        t0 += res.duration_s
    results = [p[2] for p in parts]
    traj = None
    if trajs:
        t_, q_, dq_, ddq_ = (np.concatenate([getattr(tr, f) for tr in trajs]) for f in ("t", "q", "dq", "ddq"))
        traj = Trajectory(t_, q_, dq_, ddq_, trajs[0].joint_names)
    return TimeOptimalResult(
        method,
        payload,
        mass,
        True,
        t0,
        "; ".join(r.reason for r in results if r.reason),
        np.concatenate(s_all),
        np.concatenate(v_all),
        np.concatenate(u_all),
        np.concatenate(tg_all),
        traj,
        segs,
        max(r.max_violation for r in results),
        sum(r.grid_duration_s for r in results),
        max(r.iterations for r in results),
        sum(r.repair_rounds for r in results),
    )


def _output_excess(
    system: System, path: JointPath, samples, method, weights, split, speed_term
) -> tuple[np.ndarray, np.ndarray, Trajectory]:
    """The timed trajectory at the output samples: exact envelope excess ``(T, N)`` (N m, <= 0 inside),
    the largest ``|dq| / w_s`` per sample ``(T,)`` (<= 1: within the no-load speeds), and the trajectory."""
    from coop_dynamics.load.inverse import inverse_dynamics

    traj = timed_trajectory(path, samples, system.joint_names)
    tau = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, method, weights, split=split).tau
    ts = system.stall_torques * (1.0 - MARGIN)
    if not speed_term:
        return np.abs(tau) - ts, np.zeros(len(tau)), traj
    slope = envelope_slopes(system)
    over = np.maximum(tau - (ts - slope * traj.dq), (-ts - slope * traj.dq) - tau)
    return over, np.max(np.abs(traj.dq) / system.no_load_speeds, axis=1), traj


def fastest_object_path(
    system: System,
    p0: np.ndarray,
    r0: np.ndarray,
    p1: np.ndarray,
    r1: np.ndarray,
    mass: float,
    method: str = "zero_internal",
    sample_dt: float = 0.01,
    hold: float = 0.0,
    grid: int = 100,
    ik_samples: int = 501,
):
    """The straight object move from pose (p0, r0) to (p1, r1), at rest at both ends, timed fastest
    for ``mass`` kg: an :class:`~coop_dynamics.dynamics.trajectory.ObjectPath` every ``sample_dt``
    (and at the end), then ``hold`` s at rest (what reference_node publishes with ``fastest_payload``).

    The joint path through ``closed_chain_ik`` (``ik_samples`` poses), its :func:`time_optimal_timing`,
    and the object's motion of the timed joint trajectory through arm 1 (eq. 13).

    Raises:
        TrajectoryError: the payload cannot be carried (the reason named), or the IK fails.
    """
    from coop_dynamics.dynamics.trajectory import ObjectPath, object_path_from_joints
    from coop_dynamics.errors import TrajectoryError
    from coop_dynamics.load.joint_path import path_from_object_path, pose_waypoint_path

    pose = pose_waypoint_path(np.array([p0, p1], dtype=float), np.array([r0, r1], dtype=float))
    res = time_optimal_timing(
        system, path_from_object_path(system, pose, ik_samples), mass, method=method, grid=grid, dt=sample_dt
    )
    if not res.feasible or res.trajectory is None:
        raise TrajectoryError(f"no timing carries {mass:g} kg ({method}): {res.reason}")
    obj = object_path_from_joints(system, res.trajectory)
    extra = int(round(hold / sample_dt))
    if extra <= 0:
        return obj
    t_hold = obj.t[-1] + sample_dt * np.arange(1, extra + 1)
    rest = np.zeros((extra, 6))
    return ObjectPath(
        np.concatenate([obj.t, t_hold]),
        np.concatenate([obj.position, np.repeat(obj.position[-1:], extra, 0)]),
        np.concatenate([obj.rotation, np.repeat(obj.rotation[-1:], extra, 0)]),
        np.concatenate([obj.velocity, rest]),
        np.concatenate([obj.acceleration, rest]),
    )


def timing_report(
    system: System,
    res: TimeOptimalResult,
    weights=None,
    split: str | None = None,
    force_bound: float | None = None,
    moment_bound: float | None = None,
    check_capacity: bool = True,
) -> dict[str, Any]:
    """The JSON report of a timing (``coop-dynamics retime --json``; id_node's ~/minimal_duration).

    With ``check_capacity`` the DLCC of the timed trajectory (the closed form of
    :func:`coop_dynamics.load.capacity.load_capacity`; for ``best``/``bounded`` its LP) is computed:
    ``capacity_kg``, ``capacity_limiting_joint`` and ``capacity_ok`` (>= the payload).
    Non-finite numbers are None.
    """
    from coop_dynamics.load.capacity import load_capacity

    out: dict[str, Any] = {
        "feasible": res.feasible,
        "method": res.method,
        "payload": res.payload,
        "payload_mass_kg": res.mass_kg,
        "grid": len(res.s) - 1 if len(res.s) else None,
        "reason": res.reason,
        "duration_s": res.duration_s,
    }
    traj = res.trajectory
    if res.feasible and traj is not None:
        out.update(
            grid_duration_s=res.grid_duration_s,
            samples=len(traj.t),
            max_violation_nm=res.max_violation,
            repair_rounds=res.repair_rounds,
            iterations=res.iterations,
            segments=[sg.to_dict() for sg in res.segments],
        )
        if check_capacity:
            method = "bounded" if res.method == "best" else res.method
            c = load_capacity(
                system,
                traj.t,
                traj.q,
                traj.dq,
                traj.ddq,
                method,
                weights,
                res.payload,
                internal_force_bound=force_bound,
                internal_moment_bound=moment_bound,
                split=split,
            )
            cap = c.capacity_kg if c.feasible else float("nan")
            out.update(
                capacity_kg=cap,
                capacity_limiting_joint=c.limiting_joint,
                capacity_ok=bool(cap >= res.mass_kg * (1 - 1e-9)),
            )
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}
