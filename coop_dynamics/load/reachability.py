"""Time-optimal path parameterisation by reachability analysis (TOPP-RA) under motor envelopes.

On a grid ``0 = s_0 < ... < s_N = 1`` the unknowns are the squared path speeds ``x_j = ds^2`` at
the grid points; the path acceleration ``u_j = (x_j+1 - x_j) / (2 Delta_j)`` is constant on each
interval (Pham & Pham, "A new approach to time-optimal path parameterization based on
reachability analysis", IEEE T-RO 2018, eqs. 5-8). The torque of joint k at grid point j is
affine in (u, x): ``tau = a u + b x + c`` (from the inverse dynamics, :mod:`.time_optimal`), and
must lie in the motor's torque-speed envelope (paper eq. 36) at ``dq = q' sqrt(x)``:

    -tau_s - kappa sqrt(x) <= a u + b x + c <= tau_s - kappa sqrt(x),    kappa = (tau_s / w_s) q'

with ``|q'| sqrt(x) <= w_s`` (no-load speeds: ``x <= X_j``). The interpolation scheme checks
every interval's u at both its ends, each with its own speed: ``(u_j, x_j)`` at s_j and
``(u_j, x_j+1)`` at s_j+1 (toppra's ``Interpolation``).

The speed term: per joint one side of the envelope shrinks with speed (``w sqrt(x)``, w > 0 in
the row ``sigma tau + w sqrt(x) <= tau_s``: a concave term, a non-convex set) and the other grows.
Both are replaced by *conservative* linear bounds that are exact at a linearisation profile
x_bar: the shrinking side by the tangent ``sqrt(x) <= (x + x_bar) / (2 sqrt(x_bar))`` (valid for
every x), the growing side by the chords of sqrt on the nodes ``0, x_bar, rho x_bar, X`` (their
minimum is the piecewise-linear interpolant, below sqrt on [0, X]). So every (u, x) the linear
rows admit is inside the exact envelope; :func:`solve` iterates x_bar <- the solution (each
iterate is feasible for the next linearisation, so the duration never grows) until the
profile stops moving; at the fixed point the rows are exact at the solution (the tangent also in
slope). With constant limits (kappa = 0) the rows are exact and one pass suffices.

Per interval the rows are linear in (x_j, x_j+1): ``A x + B x' <= C``. The backward pass computes
the controllable sets K_j = [lo_j, hi_j] (from K_j+1, eliminating x' from the rows: each row
with B != 0 is a line x' <= or >= alpha + beta x); the forward pass takes the largest x_j+1 in
K_j+1 reachable from x_j (the greedy choice, time-optimal: Pham & Pham, Theorem 2).

One linearisation pass (the rows, the lines, the passes) runs in the compiled kernel when it is
there (:func:`compiled_pass`, ``csrc/reachability.c``: the same arithmetic in the same order;
``test/test_reachability_kernel.py`` holds them to 1e-12, and they agree to the bit), else in numpy
(:func:`numpy_pass`, the reference: :func:`point_rows`, :func:`stage_lines`, :func:`reach`);
:func:`coop_dynamics.dynamics.kernel.available` decides (``COOP_DYNAMICS_PURE_PYTHON=1``: numpy).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from coop_dynamics.dynamics import kernel

#: chord node above the linearisation point, as a factor of it (the growing side's rows)
CHORD_RATIO = 1.02
#: initial linearisation points, as fractions of each point's speed bound X_j: the first that is
#: feasible (a high tangent point is conservative at low speed by up to sqrt(fraction)/2 of stall)
INITIAL_FRACTIONS = (0.1, 1e-3, 1e-6)
#: |B| / (|A| + |B|) below which a row constrains x alone
FLAT = 1e-12
#: largest x taken when nothing bounds it (no speed limit, no row)
X_CAP = 1e12
#: the tangent's point is at least this fraction of the speed bound (sqrt(0) has no tangent)
TANGENT_FLOOR = 1e-12
#: a controllable set emptier than this (relative) is the rounding of a profile on its boundary: a point
EMPTY_TOLERANCE = 1e-12
#: the forward pass takes the upper end where the reachable range is inverted by more than this (relative)
FORWARD_TOLERANCE = 1e-9
#: a line the profile breaks by more than this (relative) joins the active set
ROW_TOLERANCE = 1e-12
#: rounds of growing the active set per pass, at most
ACTIVE_ROUNDS = 50


@dataclass
class Envelope:
    """Per grid point and joint: ``tau = a u + b x + c`` must satisfy the envelope rows.

    Attributes:
        a, b, c: ``(P, n)`` torque coefficients (N m per unit s-acceleration, per unit x, N m).
        limit: ``(P, n)`` the half-width of the envelope, tau_s minus any margin (N m).
        kappa: ``(P, n)`` the speed term's coefficient ``(tau_s / w_s) q'`` (0: constant limits).
        x_max: ``(P,)`` the speed bound X_j (no-load speeds; ``inf`` when none).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    limit: np.ndarray
    kappa: np.ndarray
    x_max: np.ndarray


def point_rows(env: Envelope, x_bar: np.ndarray, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear rows ``P u + Q x <= R`` of every grid point, ``(P, 4 n)`` each (see the module docstring).

    Per joint: the shrinking side's tangent at x_bar, then the growing side's three chords; with
    kappa = 0 the upper row, then the lower one three times. ``fixed`` ``(P,)`` bool: x is known
    there (a prescribed end speed, x = x_bar): the speed term is then the exact constant.
    """
    kap = env.kappa
    sig_h = np.where(kap < 0, -1.0, 1.0)  # the side whose limit shrinks with speed: w = sig kappa >= 0
    w = np.abs(kap)
    xm = np.minimum(env.x_max, X_CAP)[:, None]
    xb = np.clip(np.asarray(x_bar, dtype=float)[:, None], 0.0, xm)
    fx = np.asarray(fixed, dtype=bool)[:, None]
    # shrinking side: sig (a u + b x + c) + w sqrt(x) <= limit, sqrt(x) <= x / (2 sqrt(xt)) + sqrt(xt) / 2
    xt = np.maximum(xb, TANGENT_FLOOR * xm + 1e-300)
    rt = np.sqrt(xt)
    slope_t = np.where(fx, 0.0, 0.5 / rt)
    icpt_t = np.where(fx, np.sqrt(xb), 0.5 * rt)
    p_h = sig_h * env.a
    q_h = sig_h * env.b + w * slope_t
    r_h = env.limit - sig_h * env.c - w * icpt_t
    # growing side: -sig (a u + b x + c) - w sqrt(x) <= limit, sqrt(x) >= chord_i(x) on [0, X]
    n1 = np.minimum(xt, xm / CHORD_RATIO**2)
    n2 = n1 * CHORD_RATIO
    nodes = [(np.zeros_like(n1), n1), (n1, n2), (n2, xm * np.ones_like(n1))]
    ps, qs, rs = [p_h], [q_h], [r_h]
    for lo, hi in nodes:
        rl, rh = np.sqrt(lo), np.sqrt(hi)
        g = 1.0 / (rl + rh)
        h = rl * rh * g
        g = np.where(fx, 0.0, g)
        h = np.where(fx, np.sqrt(xb), h)
        ps.append(-p_h)
        qs.append(-sig_h * env.b - w * g)
        rs.append(env.limit + sig_h * env.c + w * h)
    return np.concatenate(ps, 1), np.concatenate(qs, 1), np.concatenate(rs, 1)


@dataclass
class StageLines:
    """The rows of every interval as lines in (x, x'), padded so that each reduction is one numpy call."""

    up_a: np.ndarray  # x' <= up_a + up_b x   (B > 0), pad +inf, 0
    up_b: np.ndarray
    lo_a: np.ndarray  # x' >= lo_a + lo_b x   (B < 0), pad -inf, 0
    lo_b: np.ndarray
    x_lo: np.ndarray  # (S,) x-only rows and pairs of lines: x in [x_lo, x_hi]
    x_hi: np.ndarray


def stage_lines(p: np.ndarray, q: np.ndarray, r: np.ndarray, delta: np.ndarray, x_max: np.ndarray) -> StageLines:
    """Interval j's rows ``A x_j + B x_j+1 <= C`` from the rows of points j and j+1 (u = (x' - x)/(2 Delta)),
    as lines, and the x-range its x-only rows allow (with the speed bound X_j)."""
    h = (0.5 / delta)[:, None]
    a_ = np.concatenate([q[:-1] - p[:-1] * h, -p[1:] * h], 1)
    b_ = np.concatenate([p[:-1] * h, q[1:] + p[1:] * h], 1)
    c_ = np.concatenate([r[:-1], r[1:]], 1)
    scale = np.abs(a_) + np.abs(b_)
    up, dn = b_ > FLAT * scale, b_ < -FLAT * scale
    flat = ~(up | dn)
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha, beta = c_ / b_, -a_ / b_
    up_a, up_b = np.where(up, alpha, np.inf), np.where(up, beta, 0.0)
    lo_a, lo_b = np.where(dn, alpha, -np.inf), np.where(dn, beta, 0.0)
    # x-only rows A x <= C
    with np.errstate(divide="ignore", invalid="ignore"):
        bnd = c_ / a_
    x_hi = np.minimum(np.min(np.where(flat & (a_ > 0), bnd, np.inf), 1), np.minimum(x_max[:-1], X_CAP))
    x_lo = np.max(np.where(flat & (a_ < 0), bnd, 0.0), 1)
    x_lo = np.where(np.any(flat & (a_ == 0) & (c_ < 0), 1), np.inf, x_lo)  # 0 <= C broken: empty
    return StageLines(up_a, up_b, lo_a, lo_b, x_lo, x_hi)


def _active_lists(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> list[list[tuple[float, float]]]:
    """Per interval, the (alpha, beta) of the lines in ``mask`` as Python floats (the passes' loops)."""
    rows, cols = np.nonzero(mask)
    pairs = list(zip(a[rows, cols].tolist(), b[rows, cols].tolist()))
    cuts = np.searchsorted(rows, np.arange(mask.shape[0] + 1)).tolist()
    return [pairs[cuts[j] : cuts[j + 1]] for j in range(mask.shape[0])]


def backward(
    up, dn, x_lo: list, x_hi: list, end: tuple[float, float], start: tuple[float, float]
) -> tuple[list[float], list[float], int]:
    """Controllable sets ``[lo_j, hi_j]`` from K_N = ``end``; ``start`` bounds x_0. Returns (lo, hi,
    the interval where a set is empty or -1). ``up[j]``/``dn[j]``: interval j's lines ``x' <= a + b x``
    and ``x' >= a + b x``; ``[x_lo, x_hi]``: the x its x-only rows allow. K_j is the x in it with
    some x' in K_j+1 between every lower and every upper line: each line against L or H, and each
    pair of lines against each other (Fourier-Motzkin elimination of x')."""
    n_st = len(x_lo)
    lo, hi = [0.0] * (n_st + 1), [0.0] * (n_st + 1)
    lo[-1], hi[-1] = end
    for j in range(n_st - 1, -1, -1):  # (plain comparisons: min()/max() calls cost more than the arithmetic)
        big_l, big_h = lo[j + 1], hi[j + 1]
        low, h = x_lo[j], x_hi[j]
        if low < 0.0:
            low = 0.0
        ups = up[j]
        for a, b in ups:  # some x' >= L under x' <= a + b x
            if b > 0.0:
                v = (big_l - a) / b
                if v > low:
                    low = v
            elif b < 0.0:
                v = (big_l - a) / b
                if v < h:
                    h = v
            elif a < big_l:
                return lo, hi, j
        for a, b in dn[j]:  # some x' <= H over x' >= a + b x
            if b > 0.0:
                v = (big_h - a) / b
                if v < h:
                    h = v
            elif b < 0.0:
                v = (big_h - a) / b
                if v > low:
                    low = v
            elif a > big_h:
                return lo, hi, j
            for au, bu in ups:  # and below every upper line: (b - bu) x <= au - a
                d = b - bu
                if d > 0.0:
                    v = (au - a) / d
                    if v < h:
                        h = v
                elif d < 0.0:
                    v = (au - a) / d
                    if v > low:
                        low = v
                elif au < a:
                    return lo, hi, j
        if j == 0:
            low, h = max(low, start[0]), min(h, start[1])
        if not low <= h:
            if not low - h <= EMPTY_TOLERANCE * (1.0 + abs(h)):  # (rounding of a profile on its boundary: a point)
                return lo, hi, j
            low = h
        lo[j], hi[j] = low, h
    return lo, hi, -1


def forward(up, dn, lo: list, hi: list) -> list[float]:
    """The greedy profile: x_0 = hi_0, then the largest x_j+1 in K_j+1 reachable from x_j."""
    x = [hi[0]]
    xj = hi[0]
    for j in range(len(up)):
        top, bottom = hi[j + 1], lo[j + 1]
        for a, b in up[j]:
            v = a + b * xj
            if v < top:
                top = v
        for a, b in dn[j]:
            v = a + b * xj
            if v > bottom:
                bottom = v
        if top < bottom and top < bottom - FORWARD_TOLERANCE * (1.0 + abs(bottom)):
            xj = top
        else:
            xj = top if top > bottom else bottom
        x.append(xj)
    return x


def reach(
    lines: StageLines, end: tuple[float, float], start: tuple[float, float], hint: np.ndarray | None = None, active=None
) -> tuple[np.ndarray | None, int, tuple, tuple]:
    """Backward and forward passes on an active set of lines, grown until the profile meets every row.

    The passes loop over intervals in Python on the few lines that matter (those on the envelopes
    at x = 0, at the largest x and at ``hint``, then every line the profile breaks): a relaxation,
    so an empty set is empty for all the rows too, and a relaxed optimum that meets every row is
    the optimum. ``active``: the masks of a previous call on the same rows' layout (a warm start).
    Returns (x ``(P,)`` or None, the interval where a set is empty or -1, the active masks, the
    controllable sets (lo, hi) ``(P,)`` each: those from the failed interval down left at 0).
    """
    up_a, up_b, lo_a, lo_b = lines.up_a, lines.up_b, lines.lo_a, lines.lo_b
    act_u, act_l = (
        (np.zeros(up_a.shape, dtype=bool), np.zeros(lo_a.shape, dtype=bool))
        if active is None
        else (active[0].copy(), active[1].copy())
    )
    rows = np.arange(len(up_a))
    probes = [np.zeros(len(up_a)), np.where(np.isfinite(lines.x_hi), lines.x_hi, 0.0)]
    if hint is not None:
        probes.append(hint[:-1])
    for xp in probes:
        xp = np.clip(xp, 0.0, X_CAP)[:, None]
        act_u[rows, np.argmin(up_a + up_b * xp, 1)] = True
        act_l[rows, np.argmax(lo_a + lo_b * xp, 1)] = True
    act_u &= np.isfinite(up_a)
    act_l &= np.isfinite(lo_a)
    x_lo, x_hi = lines.x_lo.tolist(), lines.x_hi.tolist()
    for _ in range(ACTIVE_ROUNDS):
        up, dn = _active_lists(up_a, up_b, act_u), _active_lists(lo_a, lo_b, act_l)
        lo, hi, failed = backward(up, dn, x_lo, x_hi, end, start)
        if failed >= 0:
            return None, failed, (act_u, act_l), (np.array(lo), np.array(hi))
        x = np.maximum(np.array(forward(up, dn, lo, hi)), 0.0)
        x0, x1 = x[:-1, None], x[1:, None]
        tol = ROW_TOLERANCE * (1.0 + x1)
        bad_u = (up_a + up_b * x0 < x1 - tol) & ~act_u
        bad_l = (lo_a + lo_b * x0 > x1 + tol) & ~act_l
        if not (bad_u.any() or bad_l.any()):
            return x, -1, (act_u, act_l), (np.array(lo), np.array(hi))
        act_u |= bad_u
        act_l |= bad_l
    return x, -1, (act_u, act_l), (np.array(lo), np.array(hi))


def numpy_pass(
    env: Envelope,
    x_bar: np.ndarray,
    fixed: np.ndarray,
    delta: np.ndarray,
    end: tuple[float, float],
    start: tuple[float, float],
    hint: np.ndarray | None = None,
    active=None,
) -> tuple[np.ndarray | None, int, tuple, tuple]:
    """One linearisation pass in numpy (the reference): :func:`reach` on the :func:`stage_lines` of the
    :func:`point_rows` at ``x_bar``. ``end``/``start``: K_N and the range of x_0; returns as :func:`reach`."""
    p, q, r = point_rows(env, x_bar, fixed)
    return reach(stage_lines(p, q, r, delta, np.minimum(env.x_max, X_CAP)), end, start, hint, active)


def _kernel_settings(end: tuple[float, float], start: tuple[float, float]) -> np.ndarray:
    """reach_pass's settings buffer (``REACH_*`` in ``csrc/kernel.h``): the ends, then this module's constants."""
    k = kernel.KERNEL_CONSTANTS
    out = np.empty(k["REACH_SETTINGS"])
    out[k["REACH_END"] : k["REACH_END"] + 2] = end
    out[k["REACH_START"] : k["REACH_START"] + 2] = start
    for name, value in (
        ("CHORD_RATIO", CHORD_RATIO),
        ("FLAT", FLAT),
        ("X_CAP", X_CAP),
        ("TANGENT_FLOOR", TANGENT_FLOOR),
        ("EMPTY_TOLERANCE", EMPTY_TOLERANCE),
        ("FORWARD_TOLERANCE", FORWARD_TOLERANCE),
        ("ROW_TOLERANCE", ROW_TOLERANCE),
        ("MAX_ROUNDS", ACTIVE_ROUNDS),
    ):
        out[k["REACH_" + name]] = value
    return out


_NO_HINT = np.zeros(0)


def compiled_pass(
    env: Envelope,
    x_bar: np.ndarray,
    fixed: np.ndarray,
    delta: np.ndarray,
    end: tuple[float, float],
    start: tuple[float, float],
    hint: np.ndarray | None = None,
    active=None,
) -> tuple[np.ndarray | None, int, np.ndarray, tuple]:
    """:func:`numpy_pass` in the compiled kernel (``csrc/reachability.c``, Pham & Pham 2018's passes over the
    intervals in C, the GIL released from 16 intervals): the same rows, lines, probes, active sets and passes
    in the same order, so the same x and sets. The active lines are one float64 ``(S, 8 n)`` table of sides
    (1: upper, -1: lower, 0: not; numpy_pass's two masks in one), ``active`` updated in place and returned
    (None: a fresh one), so a solve's passes share one table.

    Raises:
        MemoryError: the pass's tables (~21 bytes per line and interval; up to 256 KB on the stack) could not
            be allocated.
    """
    f64 = np.ascontiguousarray
    n_pts, n = env.a.shape
    packed = np.stack([f64(v, dtype=float) for v in (env.a, env.b, env.c, env.limit, env.kappa)])
    if active is None:
        active = np.zeros((n_pts - 1, 8 * n))
    x, sets, info = np.empty(n_pts), np.empty(2 * n_pts), np.empty(kernel.KERNEL_CONSTANTS["REACH_INFO"])
    kernel._ck.reach_pass(
        packed,
        f64(env.x_max, dtype=float),
        f64(x_bar, dtype=float),
        f64(fixed, dtype=float),
        f64(delta, dtype=float),
        _NO_HINT if hint is None else f64(hint, dtype=float),
        _kernel_settings(end, start),
        active,
        x,
        sets,
        info,
    )
    failed = int(info[kernel.KERNEL_CONSTANTS["REACH_FAILED"]])
    return (None if failed >= 0 else x), failed, active, (sets[:n_pts], sets[n_pts:])


def points(env: Envelope, sl: slice) -> Envelope:
    """The envelope at a slice of the grid points."""
    return Envelope(env.a[sl], env.b[sl], env.c[sl], env.limit[sl], env.kappa[sl], env.x_max[sl])


def exact_slack(env: Envelope, u: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Envelope slack ``(P, n, 2)`` (N m; < 0 outside) of ``tau = a u + b x + c`` at speeds sqrt(x), [max side, min side]."""
    u = np.asarray(u, dtype=float)[:, None]
    x = np.maximum(np.asarray(x, dtype=float), 0.0)[:, None]
    tau = env.a * u + env.b * x + env.c
    v = env.kappa * np.sqrt(x)
    return np.stack([env.limit - v - tau, tau + env.limit + v], -1)


def duration_of(s: np.ndarray, x: np.ndarray) -> float:
    """Sum over intervals of ``2 Delta / (sqrt(x_j) + sqrt(x_j+1))`` (s'' constant per interval), s."""
    rx = np.sqrt(np.maximum(x, 0.0))
    den = rx[:-1] + rx[1:]
    with np.errstate(divide="ignore"):
        return float(np.sum(np.where(den > 0, 2 * np.diff(s) / np.where(den > 0, den, 1.0), np.inf)))


@dataclass
class Profile:
    """A solution of :func:`solve`: x ``(P,)`` and u ``(P-1,)``, or ``feasible`` False and the stage it failed at."""

    x: np.ndarray
    u: np.ndarray
    duration: float
    feasible: bool
    failed_at: int
    iterations: int


def solve(
    s: np.ndarray,
    env: Envelope,
    start: float | None = 0.0,
    end: float | None = 0.0,
    tolerance: float = 1e-8,
    max_iterations: int = 60,
    x_init: np.ndarray | None = None,
) -> Profile:
    """The time-optimal profile on the grid ``s`` (see the module docstring). ``start``/``end``: the
    prescribed x at s = 0 / 1 (None: free, within the speed bound). Iterates the linearisation until
    the duration changes by less than ``tolerance`` (relative), or the next change is predicted
    below it (the convergence is quadratic near the fixed point, measured: 1e-4 -> 1e-9 in one
    pass: next ~ change^2 / previous change), from ``x_init`` or the first feasible of
    :data:`INITIAL_FRACTIONS`. Every iterate is feasible: stopping early only leaves the timing
    slower by the remaining change."""
    s = np.asarray(s, dtype=float)
    xm = np.minimum(env.x_max, X_CAP)
    starts = [x_init] if x_init is not None else []
    starts += [f * xm for f in INITIAL_FRACTIONS]
    out = None
    for x0 in starts:
        out = _solve_from(s, env, start, end, tolerance, max_iterations, np.minimum(np.asarray(x0, dtype=float), xm))
        if out.feasible or not np.any(env.kappa != 0):
            return out
    assert out is not None
    return out


def _solve_from(s, env, start, end, tolerance, max_iterations, x_bar) -> Profile:
    """:func:`solve` from one initial linearisation profile."""
    delta = np.diff(s)
    xm = np.minimum(env.x_max, X_CAP)
    fixed = np.zeros(len(s), dtype=bool)
    x_bar = x_bar.copy()
    if start is not None:
        fixed[0], x_bar[0] = True, start
    if end is not None:
        fixed[-1], x_bar[-1] = True, end
    speed_term = bool(np.any(env.kappa != 0))
    best: Profile | None = None
    active: Any = None  # (numpy_pass's two masks or compiled_pass's table of sides: each pass's own kind)
    last_change = float("inf")
    k_end = (end, end) if end is not None else (0.0, float(xm[-1]))
    k_start = (start, start) if start is not None else (0.0, float(xm[0]))
    one_pass = compiled_pass if kernel.available() else numpy_pass
    for it in range(1, max_iterations + 1):
        x, failed, active, _ = one_pass(
            env, x_bar, fixed, delta, k_end, k_start, None if best is None else best.x, active
        )
        if x is None:
            if best is not None:
                return best
            return Profile(x_bar, np.zeros(len(s) - 1), float("inf"), False, failed, it)
        dur = duration_of(s, x)
        prof = Profile(x, np.diff(x) / (2 * delta), dur, bool(np.isfinite(dur)), -1, it)
        change = float("inf") if best is None else (best.duration - dur) / dur
        # quadratic convergence: the next change is about change^2 / the previous one
        done = (
            not speed_term
            or change <= tolerance
            or (np.isfinite(last_change) and change * change <= tolerance * last_change)
        )
        last_change = change
        if best is None or dur <= best.duration:
            best = prof
        if done:
            break
        x_bar = np.where(fixed, x_bar, x)
    assert best is not None
    return best
