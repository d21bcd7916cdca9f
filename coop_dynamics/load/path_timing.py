"""The parts of a path's timing shared by its solvers (beyond the paper): the torques along the path,
the motors' envelope on it, the output samples of a timing, its binding joints and the result.

Along a joint path q(s) (:mod:`coop_dynamics.load.joint_path`) timed by s(t):
``dq = q' ds``, ``ddq = q' dds + q'' ds^2``; the closed chain's torques are affine in
(dds, ds^2) for a fixed distribution rule (eqs. 28-35), the envelope is eq. 36 at dq.
Used by :mod:`coop_dynamics.load.time_optimal` (zero_internal, optimal) and
:mod:`coop_dynamics.load.time_optimal_lp` (best, bounded).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.load.envelope import envelope_slopes
from coop_dynamics.load.joint_path import JointPath
from coop_dynamics.load.reachability import Envelope, exact_slack, points
from coop_dynamics.model.system import System

#: rounds of narrowing the envelope where an output sample is outside it
REPAIR_ROUNDS = 8
#: relative margin kept inside the envelope (absorbs rounding, so the DLCC of the result is >= M)
MARGIN = 1e-9


@dataclass
class Segment:
    """A run of grid intervals over which one joint's limit binds."""

    s_from: float
    s_to: float
    t_from: float
    t_to: float
    joint: str | None
    bound: str  # "max" | "min" torque, "speed" (no-load speed)
    phase: str  # "accelerating" | "braking" | "cruising"

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class TimeOptimalResult:
    """The fastest timing of a path (see :func:`time_optimal_timing`).

    Attributes:
        duration_s: the timed move's duration (nan when infeasible).
        feasible: whether a timing exists; reason: why not.
        s, speed, acceleration: the grid, ds/dt and d2s/dt2 there (acceleration per interval).
        t_grid: the time at each grid point.
        trajectory: the output samples (t, q, dq, ddq) at ``dt`` (None when infeasible).
        segments: binding joint per run of intervals.
        max_violation: largest exact envelope excess over output samples and grid points (N m, <= 0 inside).
        grid_duration_s: the grid solution's duration before any repair between grid points.
        iterations, repair_rounds: linearisation passes of the last solve; repairs done.
    """

    method: str
    payload: str
    mass_kg: float
    feasible: bool
    duration_s: float
    reason: str = ""
    s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(0))
    t_grid: np.ndarray = field(default_factory=lambda: np.zeros(0))
    trajectory: Trajectory | None = None
    segments: list[Segment] = field(default_factory=list)
    max_violation: float = float("nan")
    grid_duration_s: float = float("nan")
    iterations: int = 0
    repair_rounds: int = 0


def torque_coefficients(
    system: System,
    q: np.ndarray,
    dq_ds: np.ndarray,
    ddq_ds: np.ndarray,
    method: str,
    weights=None,
    split: str | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(a, b, c)`` ``(P, N)`` with ``tau = a dds + b ds^2 + c`` along the path (the system's payload).

    One batched inverse dynamics of ``3 P`` samples: ``c = ID(q, 0, 0)``, ``a = ID(q, 0, q') - c``,
    ``b = ID(q, q', q'') - c`` (eqs. 28-35 with dq = q' ds, ddq = q' dds + q'' ds^2).
    """
    from coop_dynamics.load.inverse import inverse_dynamics

    q = np.asarray(q, dtype=float)
    zero = np.zeros_like(q)
    tau = inverse_dynamics(
        system,
        np.concatenate([q, q, q]),
        np.concatenate([zero, zero, dq_ds]),
        np.concatenate([zero, dq_ds, ddq_ds]),
        method,
        weights,
        split=split,
    ).tau
    n = len(q)
    c = tau[:n]
    return tau[n : 2 * n] - c, tau[2 * n :] - c, c


def envelope_on_path(
    system: System,
    a,
    b,
    c,
    dq_ds: np.ndarray,
    speed_term: bool = True,
    margin: np.ndarray | None = None,
    x_scale: np.ndarray | None = None,
    dq_bound: np.ndarray | None = None,
) -> Envelope:
    """The :class:`~coop_dynamics.load.reachability.Envelope` of the motors along the path.

    ``speed_term`` False: constant limits +-tau_s and no speed bound (the envelope without its
    speed term, as toppra's ``JointTorqueConstraint`` states it). ``margin`` ``(P, N)``: narrowing, N m;
    ``x_scale`` ``(P,)``: factors (<= 1) on the speed bounds (the repair between grid points);
    ``dq_bound`` ``(P, N)``: the largest |q'| the no-load speeds are held against (default |q'|).
    """
    ts = system.stall_torques[None, :] * np.ones_like(a)
    limit = ts * (1.0 - MARGIN) - (0.0 if margin is None else margin)
    if not speed_term:
        return Envelope(a, b, c, limit, np.zeros_like(a), np.full(len(a), np.inf))
    ws = system.no_load_speeds
    kappa = envelope_slopes(system)[None, :] * dq_ds
    with np.errstate(divide="ignore"):
        top = np.abs(dq_ds) if dq_bound is None else dq_bound
        x_max = np.min(np.where(top > 0, (ws[None, :] / top) ** 2, np.inf), 1)
    return Envelope(a, b, c, limit, kappa, x_max * (1.0 if x_scale is None else x_scale))


def sample_timing(s: np.ndarray, x: np.ndarray, u: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
    """Output samples of the timing: ``(t, s, ds, dds, interval)`` every ``dt`` from 0, and the end.

    On interval j (s'' = u_j constant, speed v_j = sqrt(x_j) at its start):
    ``s = s_j + v_j tau + u_j tau^2 / 2``, ``ds = v_j + u_j tau``.
    """
    v = np.sqrt(np.maximum(x, 0.0))
    dur = 2 * np.diff(s) / (v[:-1] + v[1:])
    t_grid = np.concatenate([[0.0], np.cumsum(dur)])
    total = t_grid[-1]
    count = int(np.floor(total / dt * (1 + 1e-12))) + 1
    t = np.arange(count) * dt
    if total - t[-1] > 1e-9 * dt:
        t = np.append(t, total)
    else:
        t[-1] = total
    j = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(u) - 1)
    tau = t - t_grid[j]
    ds = np.maximum(v[j] + u[j] * tau, 0.0)
    s_t = np.minimum(s[j] + v[j] * tau + 0.5 * u[j] * tau * tau, s[j + 1])
    s_t[-1] = s[-1]
    return t, s_t, ds, u[j], j, t_grid


def segments(system: System, env: Envelope, s, x, u, t_grid, extra=None) -> list[Segment]:
    """Binding joint of each interval (smallest exact slack at either end), merged into runs.

    ``extra``: torques ``(S, N)`` added at each interval's start and end (the internal wrench's G z)."""
    ea, eb = points(env, slice(0, -1)), points(env, slice(1, None))
    if extra is not None:
        ea.c, eb.c = ea.c + extra[0], eb.c + extra[1]
    slack_a = exact_slack(ea, u, x[:-1])  # at s_j with u_j
    slack_b = exact_slack(eb, u, x[1:])
    both = np.minimum(slack_a, slack_b) / system.stall_torques[None, :, None]
    flat = both.reshape(len(u), -1)
    k = np.argmin(flat, 1)
    speed_slack = 1.0 - np.sqrt(np.maximum(x[1:], 0) / np.where(np.isfinite(env.x_max[1:]), env.x_max[1:], np.inf))
    out: list[Segment] = []
    for j in range(len(u)):
        jn, side = divmod(int(k[j]), 2)
        joint, bound = system.joint_names[jn], ("max" if side == 0 else "min")
        if speed_slack[j] < 1e-6 and speed_slack[j] < flat[j, k[j]]:
            bound = "speed"
        phase = "accelerating" if u[j] > 1e-12 else "braking" if u[j] < -1e-12 else "cruising"
        if out and out[-1].joint == joint and out[-1].bound == bound and out[-1].phase == phase:
            out[-1].s_to, out[-1].t_to = float(s[j + 1]), float(t_grid[j + 1])
        else:
            out.append(
                Segment(float(s[j]), float(s[j + 1]), float(t_grid[j]), float(t_grid[j + 1]), joint, bound, phase)
            )
    return out


def rate_bound(path: JointPath, s: np.ndarray, sub: int = 8) -> np.ndarray:
    """Per grid point and joint the largest |q'| on the intervals beside it (``sub`` samples each).

    With x_j below the no-load speeds held against it, x(s) on an interval (linear in s between
    x_j and x_j+1) keeps |q'(s)| sqrt(x(s)) within them between the grid points too.
    """
    fine = (s[:-1, None] + np.diff(s)[:, None] * np.linspace(0.0, 1.0, sub + 1)[None, :]).reshape(-1)
    per = np.abs(path.rate(fine)).reshape(len(s) - 1, sub + 1, -1).max(1)
    out = np.empty((len(s), per.shape[1]))
    out[0], out[-1] = per[0], per[-1]
    out[1:-1] = np.maximum(per[:-1], per[1:])
    return out


def timed_trajectory(path: JointPath, samples, joint_names) -> Trajectory:
    """(t, q, dq = q' ds, ddq = q' dds + q'' ds^2) at the output samples."""
    t, s_t, ds, dds = samples[:4]
    q, q1, q2 = path(s_t)
    return Trajectory(t, q, q1 * ds[:, None], q1 * dds[:, None] + q2 * (ds * ds)[:, None], tuple(joint_names))
