"""Time-optimal timing of a closed-chain path (coop_dynamics.load.time_optimal) against toppra and the DLCC.

* toppra (the TOPP-RA reference implementation, a test oracle only) on the same joint path and
  grid, with Pinocchio's zero-internal inverse dynamics of the team (each arm carrying its share
  of the object, benchmarks/lean_pinocchio.py) and constant torque limits: the same minimal
  duration, on the paper's arms and on two Pandas; a 1 % wrong payload is far outside the
  agreement.
* With the speed-dependent envelope: the timed trajectory's exact DLCC is >= M (and not much
  more: the timing is tight), its duration <= the shortest uniform scaling that carries M.
* The maximal velocity profile touches a constraint at every grid point (bang-bang).
Under CI a missing toppra fails the tests; elsewhere they are skipped with the reason.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from coop_dynamics import load_system
from coop_dynamics.load.capacity import load_capacity
from coop_dynamics.load.duration_curve import quintic_timing, uniform_scaling_duration
from coop_dynamics.load.joint_path import Hermite5, path_from_object_path, path_from_trajectory, pose_waypoint_path
from coop_dynamics.load.reachability import exact_slack, points
from coop_dynamics.load.time_optimal import envelope_on_path, time_optimal_timing, torque_coefficients
from coop_dynamics.model.kinematics import object_pose
from coop_dynamics.model.rotations import rotation_exp

IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes", "on")
try:
    import toppra  # noqa: F401
except ImportError:  # pragma: no cover - depends on the venv
    if IN_CI:
        raise
    toppra = None
needs_toppra = pytest.mark.skipif(toppra is None, reason="toppra (requirements/test.txt) is not installed")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: the measured agreement with toppra is 1e-7 (paper) and 1e-8 (Pandas); toppra shrinks each step by 0.9999
TOPPRA_TOLERANCE = 2e-6
MOVES = {
    "paper": ("paper.yaml", [0.02, 0.02, 0.0], [0.0, 0.0, 0.0], 20.0),
    "two_pandas": ("two_pandas.yaml", [0.1, 0.0, 0.05], [0.0, 0.0, 0.2], 3.0),
}


def _system(name):
    return load_system(os.path.join(ROOT, "config", MOVES[name][0]))


_PATHS: dict = {}


def _move(name, samples=401):
    """(system, the rest-to-rest straight object move's joint path, payload) of MOVES[name]."""
    if name not in _PATHS:
        system = _system(name)
        _, disp, rot, mass = MOVES[name]
        p0, r0 = object_pose(system, np.asarray(system.initial_positions, dtype=float))
        pose = pose_waypoint_path(np.array([p0, p0 + disp]), np.array([r0, rotation_exp(np.array(rot)) @ r0]))
        _PATHS[name] = (system, path_from_object_path(system, pose, samples), mass)
    return _PATHS[name]


@needs_toppra
@pytest.mark.parametrize("name", sorted(MOVES))
def test_zero_internal_constant_limits_equals_toppra(name):
    from toppra_oracle import lean_inverse_dynamics, toppra_duration

    system, path, mass = _move(name)
    s = np.linspace(0.0, 1.0, 101)
    ref, sd = toppra_duration(lean_inverse_dynamics(system, mass), system.stall_torques, path, system.dof, s)
    ours = time_optimal_timing(system, path, mass, grid=100, speed_term=False, sample=False)
    assert ours.feasible and np.isfinite(ref)
    assert abs(ours.duration_s / ref - 1) < 0.005  # the bound
    assert abs(ours.duration_s / ref - 1) < TOPPRA_TOLERANCE
    assert np.max(np.abs(ours.speed - sd)) < 10 * TOPPRA_TOLERANCE * np.max(sd)
    # a 1 % wrong payload moves toppra's answer far beyond the agreement
    wrong, _ = toppra_duration(lean_inverse_dynamics(system, mass * 1.01), system.stall_torques, path, system.dof, s)
    assert abs(wrong / ref - 1) > 100 * TOPPRA_TOLERANCE


@needs_toppra
def test_optimal_constant_limits_equals_toppra():
    """toppra handed the lean optimal (equal weights) inverse dynamics of the paper's arms."""
    import sys

    from toppra_oracle import toppra_duration

    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    from lean_pinocchio import LeanPinocchio

    system, path, mass = _move("paper")
    lean = LeanPinocchio(system.with_object(system.obj.with_mass(mass, "object")), system.source)
    s = np.linspace(0.0, 1.0, 81)
    ref, _ = toppra_duration(
        lambda q, dq, ddq: lean.inverse_dynamics(q, dq, ddq, "optimal"), system.stall_torques, path, system.dof, s
    )
    ours = time_optimal_timing(system, path, mass, method="optimal", grid=80, speed_term=False, sample=False)
    assert abs(ours.duration_s / ref - 1) < TOPPRA_TOLERANCE


def _dlcc(system, traj, method, mass):
    return load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, method).capacity_kg


@pytest.mark.parametrize(
    "name,method",
    [("paper", "zero_internal"), ("paper", "optimal"), ("two_pandas", "zero_internal"), ("two_pandas", "optimal")],
)
def test_speed_envelope_dlcc_and_uniform_scaling(name, method):
    system, path, mass = _move(name)
    res = time_optimal_timing(system, path, mass, method=method, grid=100, dt=1e-3)
    assert res.feasible and not res.reason, res.reason
    assert res.max_violation <= 1e-9
    cap = _dlcc(system, res.trajectory, method, mass)
    assert cap >= mass * (1 - 1e-9)
    assert cap <= mass * 1.002  # tight: a motor binds
    uniform = uniform_scaling_duration(system, quintic_timing(path), mass, method)
    assert res.duration_s < 0.9 * uniform  # one segment binds: the rest need not slow down
    # the bisection's duration carries M, 1 % faster does not
    from coop_dynamics.load.duration_curve import scaled

    base = quintic_timing(path)
    assert _dlcc(system, scaled(base, uniform), method, mass) >= mass
    assert not _dlcc(system, scaled(base, 0.99 * uniform), method, mass) >= mass  # (nan: no payload fits)


def test_paper_forward_run_free_end_beats_its_uniform_scaling(tmp_path):
    """The paper's 2 s run ends moving: from rest with a free end, the fastest timing is at most its
    uniform scaling (which is one timing with a free end)."""
    from coop_dynamics.dynamics.simulation import simulate

    system = _system("paper")
    run = simulate(system, None, 2.0, 2e-3)
    path = path_from_trajectory(run.t, run.q, run.dq, run.ddq, system.joint_names)
    for method, mass in (("zero_internal", 20.0), ("optimal", 100.0)):
        res = time_optimal_timing(system, path, mass, method=method, grid=100, dt=2e-3, end_speed=None)
        uniform = uniform_scaling_duration(system, run, mass, method)
        assert res.feasible and res.duration_s < uniform
        assert _dlcc(system, res.trajectory, method, mass) >= mass * (1 - 1e-9)


@pytest.mark.parametrize("speed_term", [False, True])
def test_bang_bang(speed_term):
    """Every grid interval's s'' is extremal: a limit is active at one of its ends (zero slack), and
    making s'' larger (accelerating) or smaller (braking) by 1e-6 of it breaks a limit. The one
    exception is the interval where accelerating switches to braking: it ends on the boundary of
    the next controllable set (the braking curve), not on a limit of its own."""
    system, path, mass = _move("paper")
    res = time_optimal_timing(system, path, mass, method="optimal", grid=60, speed_term=speed_term, sample=False)
    s = res.s
    q, d1, d2 = path(s)
    sm = system.with_object(system.obj.with_mass(mass, "object"))
    env = envelope_on_path(sm, *torque_coefficients(sm, q, d1, d2, "optimal"), d1, speed_term)
    x, u = res.speed**2, res.acceleration

    def slack(u_, x0, x1):
        a = exact_slack(points(env, slice(0, -1)), u_, x0).reshape(len(u_), -1).min(1)
        b = exact_slack(points(env, slice(1, None)), u_, x1).reshape(len(u_), -1).min(1)
        return np.minimum(a, b) / np.max(system.stall_torques)

    sl = slack(u, x[:-1], x[1:])
    assert np.all(sl > -1e-9)
    switch = np.flatnonzero(np.diff(np.sign(u)) != 0)
    assert len(switch) == 1  # one acceleration, one braking phase on this move
    free = np.flatnonzero(sl >= 1e-7)
    assert set(free) <= {int(switch[0]), int(switch[0]) + 1}, (free, switch)
    touching = np.setdiff1d(np.arange(len(u)), free)
    # the extremal side: a larger |s''| (same start speed, the end speed it implies) is outside
    push = u + np.sign(u) * 1e-6 * np.max(np.abs(u))
    x1 = x[:-1] + 2 * np.diff(s) * push
    assert np.all(slack(push, x[:-1], x1)[touching] < 0)


def test_hermite_is_exact_for_a_quintic():
    x = np.array([0.0, 0.3, 1.0])
    coef = np.array([0.2, -1.0, 0.5, 2.0, -0.7, 0.3])
    poly = np.polynomial.Polynomial(coef)
    h = Hermite5(x, poly(x)[:, None], poly.deriv()(x)[:, None], poly.deriv(2)(x)[:, None])
    xs = np.linspace(0, 1, 37)
    y, d1, d2 = h(xs)
    assert np.allclose(y[:, 0], poly(xs), atol=1e-13)
    assert np.allclose(d1[:, 0], poly.deriv()(xs), atol=1e-12)
    assert np.allclose(d2[:, 0], poly.deriv(2)(xs), atol=1e-11)


def test_the_rate_alone_is_the_evaluations_second_item():
    """JointPath.rate (Hermite5.derivative for an object path; evaluate()[1] otherwise) gives the same bits."""
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.random(40) + 0.01)
    h = Hermite5(x, *rng.normal(size=(3, 40, 5)))
    pts = np.concatenate([rng.uniform(x[0] - 1, x[-1] + 1, 700), x])
    assert np.array_equal(h.derivative(pts), h(pts)[1])
    _, path, _ = _move("two_pandas")
    s = np.concatenate([np.linspace(0.0, 1.0, 901), [-0.1, 1.2]])
    assert path.evaluate_rate is not None and np.array_equal(path.rate(s), path(s)[1])
    piece = path.piece(0.25, 0.75)
    assert piece.evaluate_rate is None and np.array_equal(piece.rate(s[:50]), piece(s[:50])[1])


def test_arc_length_path_of_a_trajectory():
    """q(s) passes every sample; |q'| = L (arc length); the chain rule gives back the input's rates."""
    from coop_dynamics.dynamics.simulation import simulate

    system = _system("paper")
    run = simulate(system, None, 0.5, 1e-3)
    path = path_from_trajectory(run.t, run.q, run.dq, run.ddq)
    s = np.linspace(0, 1, 11)
    q, d1, d2 = path(s)
    norms = np.linalg.norm(d1, axis=1)
    assert np.allclose(norms, norms[5], rtol=1e-9)
    speed = np.linalg.norm(run.dq, axis=1)
    sigma = np.concatenate([[0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(run.t))]) / norms[5]
    k = 300
    qk, d1k, d2k = path(np.array([sigma[k]]))
    assert np.allclose(qk[0], run.q[k], atol=1e-8)
    sd = speed[k] / norms[5]
    sdd = run.dq[k] @ run.ddq[k] / (speed[k] * norms[5])
    assert np.allclose(d1k[0] * sd, run.dq[k], atol=1e-7)
    assert np.allclose(d1k[0] * sdd + d2k[0] * sd**2, run.ddq[k], atol=1e-5)
    assert path.start_speed == 0.0 and path.end_speed > 0


def test_infeasible_payload_is_named():
    system, path, _ = _move("two_pandas")
    res = time_optimal_timing(system, path, 400.0, grid=40, sample=False)
    assert not res.feasible and "cannot be held even at rest" in res.reason


def test_heavier_payload_is_slower_and_arguments_are_checked():
    system, path, mass = _move("paper")
    light = time_optimal_timing(system, path, mass, grid=40, sample=False).duration_s
    heavy = time_optimal_timing(system, path, 2 * mass, grid=40, sample=False).duration_s
    assert heavy > light
    for bad in ({"grid": 1}, {"dt": 0.0}, {"mass": -1.0}):
        kwargs = {"grid": 40, "mass": mass, **bad}
        with pytest.raises(ValueError):
            time_optimal_timing(system, path, kwargs.pop("mass"), **kwargs)


def test_best_and_bounded_internal_wrench_as_a_decision_variable():
    """best <= bounded <= zero_internal, bounded with zero bounds is zero_internal, optimal >= best;
    the timed trajectories carry M by the capacity LP (best_capacity with the same bounds)."""
    from coop_dynamics.load.capacity import best_capacity

    system, path, mass = _move("paper")
    kw = dict(grid=30, dt=4e-3)
    zi = time_optimal_timing(system, path, mass, **kw)
    opt = time_optimal_timing(system, path, mass, method="optimal", **kw)
    best = time_optimal_timing(system, path, mass, method="best", **kw)
    b0 = time_optimal_timing(system, path, mass, method="bounded", force_bound=0.0, moment_bound=0.0, **kw)
    b2 = time_optimal_timing(system, path, mass, method="bounded", force_bound=2.0, moment_bound=0.5, **kw)
    assert b0.duration_s == pytest.approx(zi.duration_s, rel=1e-7)
    assert best.duration_s < b2.duration_s < zi.duration_s
    assert best.duration_s < opt.duration_s
    for res, fb, mb in ((best, None, None), (b2, 2.0, 0.5)):
        tr = res.trajectory
        cap = best_capacity(system, tr.t, tr.q, tr.dq, tr.ddq, None, fb, mb).capacity_kg
        assert mass * (1 - 1e-7) <= cap <= mass * 1.01


def test_a_trajectory_that_stops_inside_times_as_its_two_halves():
    """There and back (a stop in the middle, q' reverses): twice the single move's fastest timing."""
    from coop_dynamics.dynamics.simulation import Trajectory

    system, path, mass = _move("paper")
    a = quintic_timing(path, 1.0, 201)
    back = Trajectory(1.0 + a.t[1:], a.q[::-1][1:], -a.dq[::-1][1:], a.ddq[::-1][1:], a.joint_names)
    joint = path_from_trajectory(
        np.concatenate([a.t, back.t]),
        np.concatenate([a.q, back.q]),
        np.concatenate([a.dq, back.dq]),
        np.concatenate([a.ddq, back.ddq]),
    )
    one = time_optimal_timing(system, path_from_trajectory(a.t, a.q, a.dq, a.ddq), mass, grid=50, sample=False)
    both = time_optimal_timing(system, joint, mass, grid=100, sample=False)
    assert both.feasible and both.duration_s == pytest.approx(2 * one.duration_s, rel=1e-3)
