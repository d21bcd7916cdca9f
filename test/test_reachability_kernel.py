"""The compiled TOPP-RA pass (csrc/reachability.c) equals its numpy twin (coop_dynamics/load/reachability.py).

One linearisation pass (Pham & Pham 2018: the envelope's rows at a linearisation profile, the
intervals' lines, the backward pass of controllable sets and the greedy forward pass on an active
set of lines) in C and in numpy from the same inputs: the same profile (to 1e-12 relative; the C
is written to the same arithmetic in the same order, and gives the same bits here), the same
controllable sets, the same active lines and the same feasibility decision (the interval of an
empty set). On the test paths of test/test_time_optimal.py (both systems, both methods, with and
without the speed term) and on random stages with the edge cases planted: x-only rows, flat rows,
constant-limit joints, no speed bound, prescribed (fixed) ends, warm starts, empty controllable sets.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from coop_dynamics.dynamics import kernel
from coop_dynamics.load import reachability as ra
from coop_dynamics.load.path_timing import envelope_on_path, rate_bound, torque_coefficients

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
pytestmark = pytest.mark.skipif(kernel._ck is None and not IN_CI, reason="the C extension is not built here")

#: relative agreement of the compiled pass with numpy's (the same bits in practice)
RTOL = 1e-12


def _close(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all((a == b) | (np.abs(a - b) <= RTOL * np.maximum(np.abs(a), np.abs(b)))))


def _both(env, x_bar, fixed, delta, end, start, hint=None, warm=None):
    """(numpy's, compiled's) pass; ``warm``: their previous results (each its own active lines; the compiled
    pass updates its table in place)."""
    ref = ra.numpy_pass(env, x_bar, fixed, delta, end, start, hint, None if warm is None else warm[0][2])
    out = ra.compiled_pass(env, x_bar, fixed, delta, end, start, hint, None if warm is None else warm[1][2])
    return ref, out


def _assert_same(ref, out):
    (x_r, f_r, (u_r, l_r), (lo_r, hi_r)), (x_c, f_c, act, (lo_c, hi_c)) = ref, out
    assert f_r == f_c, (f_r, f_c)
    assert (x_r is None) == (x_c is None)
    if x_r is not None:
        assert _close(x_r, x_c), np.max(np.abs(x_r - x_c))
    keep = slice(f_r + 1, None)  # the sets the backward pass reached
    assert _close(lo_r[keep], lo_c[keep]) and _close(hi_r[keep], hi_c[keep])
    assert (
        np.array_equal(u_r, act == 1)
        and np.array_equal(l_r, act == -1)
        and np.all((act == 1) | (act == -1) | (act == 0))
    )


_PATHS: dict = {}


def _path_envelope(name, method, speed_term):
    from test_time_optimal import _move

    if name not in _PATHS:
        _PATHS[name] = _move(name)
    system, path, mass = _PATHS[name]
    s = np.linspace(0.0, 1.0, 101)
    sm = system.with_object(system.obj.with_mass(mass, system.payload))
    q, d1, d2 = path(s)
    a, b, c = torque_coefficients(sm, q, d1, d2, method)
    return s, envelope_on_path(sm, a, b, c, d1, speed_term, dq_bound=rate_bound(path, s) if speed_term else None)


@pytest.mark.parametrize("name", ["paper", "two_pandas"])
@pytest.mark.parametrize("method", ["zero_internal", "optimal"])
@pytest.mark.parametrize("speed_term", [True, False])
def test_solve_on_the_test_paths_is_the_same_compiled_and_in_numpy(name, method, speed_term, monkeypatch):
    """The whole iterated solve (every linearisation pass, warm starts, the stop) from the same envelope."""
    s, env = _path_envelope(name, method, speed_term)
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    ref = ra.solve(s, env, 0.0, 0.0)
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "0")
    out = ra.solve(s, env, 0.0, 0.0)
    assert ref.feasible and out.feasible
    assert (ref.iterations, ref.failed_at) == (out.iterations, out.failed_at)
    assert _close(ref.x, out.x) and _close(ref.u, out.u)
    assert out.duration == pytest.approx(ref.duration, rel=RTOL, abs=0)


@pytest.mark.parametrize("name", ["paper", "two_pandas"])
def test_each_pass_on_a_test_path(name):
    """Pass by pass from the first linearisation profile, each warm-started from its own previous one."""
    s, env = _path_envelope(name, "optimal", True)
    delta, xm = np.diff(s), np.minimum(env.x_max, ra.X_CAP)
    fixed = np.zeros(len(s), dtype=bool)
    fixed[[0, -1]] = True
    x_bar = np.where(fixed, 0.0, 0.1 * xm)
    ref, out = _both(env, x_bar, fixed, delta, (0.0, 0.0), (0.0, 0.0))
    for _ in range(3):
        _assert_same(ref, out)
        x_bar = np.where(fixed, x_bar, ref[0])
        ref, out = _both(env, x_bar, fixed, delta, (0.0, 0.0), (0.0, 0.0), hint=ref[0], warm=(ref, out))
    _assert_same(ref, out)


def _random_envelope(rng, points, joints):
    """An envelope with the edge cases planted: a = 0 (x-only rows at s_j, B = 0 lines at s_j+1), a tiny against
    b (flat rows), kappa = 0 (constant limits: three equal rows), no speed bound at some points."""
    a = rng.normal(size=(points, joints))
    a[rng.random((points, joints)) < 0.15] = 0.0
    tiny = rng.random((points, joints)) < 0.1
    a[tiny] = 1e-16 * rng.normal(size=int(tiny.sum()))
    b = rng.normal(size=(points, joints))
    c = rng.normal(scale=0.3, size=(points, joints))
    limit = 1.0 + rng.random((points, joints))
    kappa = rng.normal(scale=0.5, size=(points, joints)) * (rng.random((points, joints)) < 0.7)
    x_max = np.where(rng.random(points) < 0.8, rng.uniform(0.2, 20.0, points), np.inf)
    return ra.Envelope(a, b, c, limit, kappa, x_max)


def _random_case(seed):
    """(envelope, x_bar, fixed, delta, K_N, x_0's range, hint) of a random stage (seed % 5 == 4: a point that
    cannot be held at rest); prescribed ends at rest, moving or far too fast (an empty set) at random."""
    rng = np.random.default_rng(seed)
    points, joints = int(rng.integers(2, 40)), int(rng.integers(1, 7))
    env = _random_envelope(rng, points, joints)
    if seed % 5 == 4:  # a = b = kappa = 0 and |c| > limit: 0 <= C broken
        j = int(rng.integers(0, points))
        env.a[j, 0] = env.b[j, 0] = env.kappa[j, 0] = 0.0
        env.c[j, 0] = env.limit[j, 0] * (1.0 + 0.1 * rng.random())
    if seed % 5 == 3:  # points held only in motion (|c| > limit, b x and a u against it): K_j bounded below
        for j in rng.integers(0, points, 3):
            sig = 1.0 if env.kappa[j, 0] >= 0 else -1.0
            env.c[j, 0] = sig * env.limit[j, 0] * (1.0 + 0.2 * rng.random())
            env.b[j, 0] = -sig * (10.0 + 20.0 * rng.random())
            env.a[j, 0] = -sig * (0.05 + 0.2 * rng.random())
    s = np.concatenate([[0.0], np.sort(rng.random(points - 2)), [1.0]])
    xm = np.minimum(env.x_max, ra.X_CAP)
    fixed = np.zeros(points, dtype=bool)
    x_bar = 0.2 * rng.random(points) * np.where(np.isfinite(env.x_max), env.x_max, 5.0)
    ends = [(0.0, float(xm[-1])), (0.0, float(xm[0]))]
    for k, idx in enumerate((-1, 0)):
        kind = rng.integers(0, 4) if seed % 5 != 3 else 0
        if kind:
            v = [0.0, 0.3, 1e6][kind - 1]
            fixed[idx], x_bar[idx], ends[k] = True, v, (v, v)
    hint = rng.random(points) * 3.0 if seed % 2 else None
    return env, x_bar, fixed, np.diff(s), ends[0], ends[1], hint


SEEDS = range(60)


@pytest.mark.parametrize("seed", SEEDS)
def test_random_stages(seed, monkeypatch):
    """Each random stage: one pass, then (feasible) a second from its profile, warm; every 3rd seed with one
    round of the active set only (the profile of a relaxation that still breaks lines: returned as it is)."""
    if seed % 3 == 2:
        monkeypatch.setattr(ra, "ACTIVE_ROUNDS", 1)
    env, x_bar, fixed, delta, end, start, hint = _random_case(seed)
    ref, out = _both(env, x_bar, fixed, delta, end, start, hint)
    _assert_same(ref, out)
    if ref[0] is not None:
        x_bar = np.where(fixed, x_bar, ref[0])
        ref, out = _both(env, x_bar, fixed, delta, end, start, ref[0], warm=(ref, out))
        _assert_same(ref, out)


def test_the_random_stages_cover_the_cases():
    """Among the random stages: feasible ones, empty sets inside and at the first interval, x-only and flat
    rows, lines joining the active set after the probes."""
    failed, grown, flat, x_only = [], 0, 0, 0
    for seed in SEEDS:
        env, x_bar, fixed, delta, end, start, hint = _random_case(seed)
        x, f, _, _ = ra.compiled_pass(env, x_bar, fixed, delta, end, start, hint)
        failed.append(f)
        p, q, r = ra.point_rows(env, x_bar, fixed)
        lines = ra.stage_lines(p, q, r, delta, np.minimum(env.x_max, ra.X_CAP))
        flat += int(np.sum(~np.isfinite(lines.up_a) & ~np.isfinite(lines.lo_a)))
        x_only += int(np.sum(np.isfinite(lines.up_a) & (lines.up_b == 0)))
        if x is not None:
            one = ra.reach(lines, end, start, hint)[2]
            base = _probed(lines, hint)
            grown += int(np.sum(one[0] & ~base[0]) + np.sum(one[1] & ~base[1])) > 0
    assert any(f < 0 for f in failed) and any(f > 0 for f in failed) and any(f == 0 for f in failed), failed
    assert grown and flat and x_only, (grown, flat, x_only)


def _probed(lines, hint):
    """reach's active masks after its probes (before any pass)."""
    up_a, up_b, lo_a, lo_b = lines.up_a, lines.up_b, lines.lo_a, lines.lo_b
    act_u, act_l = np.zeros(up_a.shape, dtype=bool), np.zeros(lo_a.shape, dtype=bool)
    rows = np.arange(len(up_a))
    probes = [np.zeros(len(up_a)), np.where(np.isfinite(lines.x_hi), lines.x_hi, 0.0)]
    if hint is not None:
        probes.append(hint[:-1])
    for xp in probes:
        xp = np.clip(xp, 0.0, ra.X_CAP)[:, None]
        act_u[rows, np.argmin(up_a + up_b * xp, 1)] = True
        act_l[rows, np.argmax(lo_a + lo_b * xp, 1)] = True
    return act_u & np.isfinite(up_a), act_l & np.isfinite(lo_a)


def test_a_solve_beyond_the_stack_scratch(monkeypatch):
    """Two Pandas on 400 intervals: 44 800 lines, ~940 KB of tables a pass (above REACH_STACK_BYTES: malloc'd)."""
    from test_time_optimal import _move

    system, path, mass = _move("two_pandas")
    s = np.linspace(0.0, 1.0, 401)
    sm = system.with_object(system.obj.with_mass(mass, system.payload))
    q, d1, d2 = path(s)
    env = envelope_on_path(
        sm, *torque_coefficients(sm, q, d1, d2, "zero_internal"), d1, True, dq_bound=rate_bound(path, s)
    )
    assert 21 * 400 * 8 * system.dof > 256 * 1024
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    ref = ra.solve(s, env, 0.0, 0.0)
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "0")
    out = ra.solve(s, env, 0.0, 0.0)
    assert ref.feasible and out.feasible and ref.iterations == out.iterations
    assert _close(ref.x, out.x)


def test_an_empty_controllable_set_is_found_at_the_same_interval():
    rng = np.random.default_rng(7)
    env = _random_envelope(rng, 12, 3)
    env.a[5, 1] = env.b[5, 1] = env.kappa[5, 1] = 0.0
    env.c[5, 1] = 1.001 * env.limit[5, 1]  # (0 <= C by 1e-3 of the limit)
    s = np.linspace(0.0, 1.0, 12)
    fixed = np.zeros(12, dtype=bool)
    ref, out = _both(env, np.full(12, 0.5), fixed, np.diff(s), (0.0, 0.0), (0.0, 0.0))
    _assert_same(ref, out)
    assert out[0] is None and out[1] == 5


def test_the_solver_takes_the_compiled_pass_unless_told_not_to(monkeypatch):
    s, env = _path_envelope("paper", "zero_internal", True)
    calls = []

    def spy(name, fn):
        def wrapped(*args, **kwargs):
            calls.append(name)
            return fn(*args, **kwargs)

        return wrapped

    monkeypatch.setattr(ra, "compiled_pass", spy("compiled", ra.compiled_pass))
    monkeypatch.setattr(ra, "numpy_pass", spy("numpy", ra.numpy_pass))
    monkeypatch.delenv("COOP_DYNAMICS_PURE_PYTHON", raising=False)
    ra.solve(s, env, 0.0, 0.0)
    assert calls and set(calls) == {"compiled"}
    calls.clear()
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    ra.solve(s, env, 0.0, 0.0)
    assert calls and set(calls) == {"numpy"}


def test_reach_pass_checks_its_arguments():
    ck, k = kernel._ck, kernel.KERNEL_CONSTANTS
    p, n = 5, 2
    good = dict(
        envelope=np.zeros(k["REACH_BLOCKS"] * p * n),
        x_max=np.ones(p),
        x_bar=np.zeros(p),
        fixed=np.zeros(p),
        delta=np.full(p - 1, 0.25),
        hint=np.zeros(0),
        settings=ra._kernel_settings((0, 0), (0, 0)),
        active=np.zeros((p - 1) * 8 * n),
        x_out=np.empty(p),
        sets_out=np.empty(2 * p),
        info=np.empty(k["REACH_INFO"]),
    )
    ck.reach_pass(*good.values())
    for name, bad in (
        ("envelope", np.zeros(7)),
        ("delta", np.zeros(p)),
        ("hint", np.zeros(3)),
        ("active", np.zeros(4)),
        ("settings", np.zeros(3)),
        ("x_max", np.ones(1)),
    ):
        with pytest.raises(ValueError):
            ck.reach_pass(*{**good, name: bad}.values())
    with pytest.raises(TypeError):
        ck.reach_pass(*{**good, "x_bar": np.zeros(p, dtype=np.float32)}.values())
    with pytest.raises(TypeError):
        ck.reach_pass(*list(good.values())[:-1])


def test_passes_on_two_threads_equal_the_serial_ones():
    """No state outside the call (the GIL is let go from 16 intervals): two threads, each its own stages."""
    import threading

    cases = [_random_case(seed) for seed in SEEDS if len(_random_case(seed)[3]) >= 16]
    serial = [ra.compiled_pass(*c) for c in cases]
    results: dict = {}

    def run(k):
        results[k] = [ra.compiled_pass(*c) for c in cases[k::2] for _ in range(20)][::20]

    threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k in range(2):
        for got, want in zip(results[k], serial[k::2]):
            assert got[1] == want[1] and (got[0] is None) == (want[0] is None)
            if want[0] is not None:
                assert np.array_equal(got[0], want[0])
