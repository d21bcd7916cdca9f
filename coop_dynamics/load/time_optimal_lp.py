"""Time-optimal timing with the internal wrench free (``best``) or bounded (``bounded``): an LP per stage.

Every distribution is ``tau = tau_0 + G z`` (eq. 8: tau_0 the zero-internal torques, G = J^T V,
z the internal wrench). Along the path ``tau_0 = a dds + b ds^2 + c`` (as in
:mod:`coop_dynamics.load.time_optimal`) and G depends on q alone, so at a grid point the envelope
rows of :func:`coop_dynamics.load.reachability.point_rows` gain the term ``sigma G_k z``. The
internal wrench is a decision variable at each end of each interval (the torques jump where s''
does), within ``|z| <= bounds`` for ``bounded`` and free for ``best``. The stage problems of the
reachability analysis are then small linear programmes in ``(x_j, x_j+1, z at s_j, z at s_j+1)``,
solved by HiGHS (``scipy.optimize.linprog``): per interval the largest and smallest x_j with some
x_j+1 in K_j+1 (backward), then the largest x_j+1 from x_j (forward). The speed term is linearised
and iterated as for the other methods. Between grid points the output samples are checked with the
envelope-aware distribution (:func:`coop_dynamics.load.bounded.bounded_distribution`: a sample is
feasible when some internal wrench within the bounds keeps every motor inside its envelope) and
repaired as in :mod:`coop_dynamics.load.time_optimal`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coop_dynamics.load.reachability import X_CAP, Envelope, duration_of, point_rows
from coop_dynamics.model.system import System

#: linearisation passes at most (each one LP per stage and pass direction)
MAX_PASSES = 30


def _internal_map(system: System, q: np.ndarray) -> np.ndarray:
    """G ``(P, N, nz)`` at the grid points (the kernel's id_parts, else the numpy reference)."""
    from coop_dynamics.dynamics.backend import backend_for

    g = backend_for(system).internal_map(q)
    if g is not None:
        return g
    zero = np.zeros_like(q)
    from coop_dynamics.dynamics.closed_chain import chain_terms
    from coop_dynamics.load.distribution import internal_wrench_map

    return internal_wrench_map(system, chain_terms(system, q, zero))


def _rows_with_z(env: Envelope, g: np.ndarray, x_bar, fixed):
    """point_rows plus their z coefficients ``(P, 4n, nz)`` (slot order: shrinking side, then 3 chords)."""
    p, q, r = point_rows(env, x_bar, fixed)
    sig = np.where(env.kappa < 0, -1.0, 1.0)[..., None]
    gz = np.concatenate([sig * g] + [-sig * g] * 3, axis=1)
    return p, q, r, gz


class _Stage:
    """The LP data of interval j: ``A_ub [x, x', z_a, z_b] <= b_ub``."""

    def __init__(self, j, p, q, r, gz, delta, nz):
        h = 0.5 / delta
        m = p.shape[1]
        a = np.zeros((2 * m, 2 + 2 * nz))
        a[:m, 0] = q[j] - p[j] * h
        a[:m, 1] = p[j] * h
        a[:m, 2 : 2 + nz] = gz[j]
        a[m:, 0] = -p[j + 1] * h
        a[m:, 1] = q[j + 1] + p[j + 1] * h
        a[m:, 2 + nz :] = gz[j + 1]
        self.a, self.b = a, np.concatenate([r[j], r[j + 1]])


def _lp(cost, stage: _Stage, bounds):
    """The solution of one stage LP (HiGHS, feasibility tolerances 1e-10), or None when it has none."""
    from scipy.optimize import linprog

    res = linprog(
        cost,
        A_ub=stage.a,
        b_ub=stage.b,
        bounds=bounds,
        method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    return res.x if res.status == 0 else None


def solve_lp(
    s: np.ndarray, env: Envelope, g: np.ndarray, zb: np.ndarray, start, end, x_init=None, tolerance: float = 1e-9
):
    """The profile (x, u, duration, feasible, failed stage, passes, z) of the stage LPs (module docstring);
    z ``(S, 2 nz)``: the internal wrench at each interval's start and end."""
    delta = np.diff(s)
    xm = np.minimum(env.x_max, X_CAP)
    nz = g.shape[-1]
    zbounds = [(-b, b) if np.isfinite(b) else (None, None) for b in zb] * 2
    fixed = np.zeros(len(s), dtype=bool)
    x_bar = 1e-3 * xm if x_init is None else np.minimum(np.asarray(x_init, dtype=float), xm)
    if start is not None:
        fixed[0], x_bar[0] = True, start
    if end is not None:
        fixed[-1], x_bar[-1] = True, end
    best = None
    speed_term = bool(np.any(env.kappa != 0))
    for it in range(1, MAX_PASSES + 1):
        p, q, r, gz = _rows_with_z(env, g, x_bar, fixed)
        stages = [_Stage(j, p, q, r, gz, delta[j], nz) for j in range(len(delta))]
        lo, hi = np.zeros(len(s)), np.zeros(len(s))
        lo[-1], hi[-1] = (end, end) if end is not None else (0.0, xm[-1])
        failed = -1
        for j in range(len(delta) - 1, -1, -1):
            xb = (start, start) if j == 0 and start is not None else (0.0, xm[j])
            bnds = [xb, (lo[j + 1], hi[j + 1])] + zbounds
            top = _lp(np.r_[-1.0, 0.0, np.zeros(2 * nz)], stages[j], bnds)
            bot = _lp(np.r_[1.0, 0.0, np.zeros(2 * nz)], stages[j], bnds)
            if top is None or bot is None:
                failed = j
                break
            lo[j], hi[j] = max(bot[0], 0.0), top[0]
        if failed >= 0:
            if best is not None:
                return best
            return x_bar, np.zeros(len(delta)), float("inf"), False, failed, it, None
        x = np.empty(len(s))
        x[0] = hi[0]
        z = np.zeros((len(delta), 2 * nz))
        for j in range(len(delta)):
            sol = _lp(np.r_[0.0, -1.0, np.zeros(2 * nz)], stages[j], [(x[j], x[j]), (lo[j + 1], hi[j + 1])] + zbounds)
            x[j + 1] = lo[j + 1] if sol is None else sol[1]
            if sol is not None:
                z[j] = sol[2:]
        x = np.maximum(x, 0.0)
        dur = duration_of(s, x)
        prof = (x, np.diff(x) / (2 * delta), dur, bool(np.isfinite(dur)), -1, it, z)
        done = not speed_term or (best is not None and best[2] - dur <= tolerance * dur)
        if best is None or dur <= best[2]:
            best = prof
        if done:
            break
        x_bar = np.where(fixed, x_bar, x)
    return best


def _least_excess(system: System, traj, samples: np.ndarray, zb: np.ndarray) -> np.ndarray:
    """Per sample and joint ``(T, N)``, how far outside its envelope the best internal wrench leaves a torque:
    at the samples given, the LP ``min e s.t. tau_min - e <= tau_0 + G z <= tau_max + e, |z| <= zb`` (0 elsewhere,
    and where e <= 0), its torques' excess by joint."""
    from scipy.optimize import linprog

    from coop_dynamics.load.envelope import torque_envelope

    out = np.zeros(traj.q.shape)
    if samples.size == 0:
        return out
    from coop_dynamics.dynamics.closed_chain import chain_terms
    from coop_dynamics.load.distribution import arm_torques, distribute, internal_wrench_map, object_motion_wrench

    q, dq, ddq = traj.q[samples], traj.dq[samples], traj.ddq[samples]
    terms = chain_terms(system, q, dq)
    _, y = object_motion_wrench(system, terms, ddq)
    tau0 = distribute(system, terms, arm_torques(system, terms, ddq), y, "zero_internal", np.ones(system.dof))[0]
    g = internal_wrench_map(system, terms)
    lo, hi = torque_envelope(system, dq)
    n, nz = g.shape[1], g.shape[2]
    for i, k in enumerate(samples):
        a_ub = np.block([[g[i], -np.ones((n, 1))], [-g[i], -np.ones((n, 1))]])
        b_ub = np.concatenate([hi[i] - tau0[i], tau0[i] - lo[i]])
        bnds = [(-b, b) if np.isfinite(b) else (None, None) for b in zb] + [(None, None)]
        res = linprog(np.r_[np.zeros(nz), 1.0], A_ub=a_ub, b_ub=b_ub, bounds=bnds, method="highs")
        if res.status == 0 and res.x[-1] > 0:
            tau = tau0[i] + g[i] @ res.x[:nz]
            out[k] = np.maximum(np.maximum(tau - hi[i], lo[i] - tau), 0.0)
    return out


def time_optimal_lp(
    system: System,
    path,
    mass: float,
    payload: str,
    method: str,
    s,
    q,
    dq_ds,
    ddq_ds,
    x_start,
    x_end,
    dt: float,
    speed_term: bool,
    force_bound,
    moment_bound,
    sample: bool,
):
    """``coop_dynamics.load.time_optimal.time_optimal_timing`` for ``best`` / ``bounded`` (``system``
    carries the payload)."""
    from coop_dynamics.load.bounded import bounded_distribution, internal_bounds
    from coop_dynamics.load.path_timing import (
        REPAIR_ROUNDS,
        TimeOptimalResult,
        envelope_on_path,
        rate_bound,
        sample_timing,
        segments,
        timed_trajectory,
        torque_coefficients,
    )

    fb, mb = (None, None) if method == "best" else (force_bound, moment_bound)
    zb = internal_bounds(system, fb, mb)
    a, b, c = torque_coefficients(system, q, dq_ds, ddq_ds, "zero_internal")
    g = _internal_map(system, q)
    dq_bound = rate_bound(path, s) if speed_term else None
    margin = np.zeros_like(a)
    x_scale = np.ones(len(s))
    env = envelope_on_path(system, a, b, c, dq_ds, speed_term, margin, x_scale, dq_bound)
    base: dict[str, Any] = dict(method=method, payload=payload, mass_kg=mass)
    x, u, dur, ok, failed, passes, z = solve_lp(s, env, g, zb, x_start, x_end)
    grid_duration, rounds, worst, samples = dur, 0, 0.0, None
    while ok and sample:
        samples = sample_timing(s, x, u, dt)
        traj = timed_trajectory(path, samples, system.joint_names)
        res = bounded_distribution(system, traj.q, traj.dq, traj.ddq, None, fb, mb, True)
        over = _least_excess(system, traj, np.flatnonzero(~np.asarray(res.feasible)), zb)
        ratio = np.max(np.abs(traj.dq) / system.no_load_speeds, axis=1) if speed_term else np.zeros(len(traj.t))
        worst = float(max(np.max(over), np.max(ratio - 1.0) * np.max(system.stall_torques)))
        if worst <= 0 or rounds >= REPAIR_ROUNDS:
            break
        rounds += 1
        iv = samples[4]
        fast = np.divide(1.0 - 1e-9, ratio**2, out=np.ones_like(ratio), where=ratio > 1.0)
        for side in (iv, iv + 1):
            np.add.at(margin, side, 1.5 * over + 1e-9 * system.stall_torques * (over > 0))
            np.minimum.at(x_scale, side, fast)
        env = envelope_on_path(system, a, b, c, dq_ds, speed_term, margin, x_scale, dq_bound)
        x, u, dur, ok, failed, passes, z = solve_lp(s, env, g, zb, x_start, x_end, x_init=x)
    if not ok:
        return TimeOptimalResult(
            **base,
            feasible=False,
            duration_s=float("nan"),
            s=s,
            iterations=passes,
            reason=f"no distribution{' within the bounds' if method == 'bounded' else ''} "
            f"times the path within the envelopes (stage LP infeasible at "
            f"s = {s[max(failed, 0)]:.4f})",
        )
    v = np.sqrt(np.maximum(x, 0.0))
    t_grid = np.concatenate([[0.0], np.cumsum(2 * np.diff(s) / (v[:-1] + v[1:]))])
    out = TimeOptimalResult(
        **base,
        feasible=True,
        duration_s=float(t_grid[-1]),
        s=s,
        speed=v,
        acceleration=u,
        grid_duration_s=grid_duration,
        iterations=passes,
        repair_rounds=rounds,
    )
    nz = g.shape[-1]
    out.segments = segments(
        system,
        env,
        s,
        x,
        u,
        t_grid,
        (np.einsum("jkz,jz->jk", g[:-1], z[:, :nz]), np.einsum("jkz,jz->jk", g[1:], z[:, nz:])),
    )
    if samples is not None:
        out.trajectory = timed_trajectory(path, samples, system.joint_names)
        out.max_violation = worst
        if worst > 0:
            out.reason = (
                f"after {rounds} repair rounds an output sample is still {worst:.3g} N m outside its "
                "envelope (a finer --grid helps)"
            )
    return out
