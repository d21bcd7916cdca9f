"""Beyond the paper (issue 6): bounded QP distribution, best achievable capacity and its curve,
automatic joint weights, and the inertia-aware non-squeezing split ``zero_internal_inertial``.

Every claim is checked against something computed another way:

* the bounded QP against its limit cases (bound 0 -> ``zero_internal``, no bound ->
  ``optimal``), the KKT conditions (stationarity with non-negative multipliers on the active
  constraints, which for a convex QP is optimality), SLSQP from several starts, and a per-sample
  feasibility LP (HiGHS) for the samples it flags infeasible;
* the best capacity (one sparse LP over the whole trajectory) against the named methods'
  closed forms, per-sample LPs at and just above the capacity, the closed-chain forward
  dynamics with its torques, and a full simulation driven by them;
* the weight optimisation against the plain closed form and the bisection of re-solved
  inverse dynamics;
* the inertial split against its closed form for a bar turning about C, and against the
  forward dynamics (its torques must produce the motion *and* exactly its grasp wrenches).

Systems: the paper's (config/paper.yaml), simulated 0.5 s and 2 s at dt = 0.01 s under its
constant torques (module fixtures), and closed-chain IK of quintic object moves.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from core_fixtures import assert_close, paper_dict, paper_system, rot_z
from scipy.interpolate import CubicSpline
from scipy.optimize import linprog, minimize, nnls

from coop_dynamics.dynamics.closed_chain import chain_terms, forward_dynamics
from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik
from coop_dynamics.dynamics.simulation import simulate
from coop_dynamics.dynamics.trajectory import quintic_path
from coop_dynamics.load.bounded import bounded_distribution, internal_bounds
from coop_dynamics.load.capacity import best_capacity, load_capacity, load_capacity_bisection, payload_torque_terms
from coop_dynamics.load.capacity_curve import capacity_curve, plot_capacity_curve
from coop_dynamics.load.distribution import inertial_internal_wrench, internal_wrench_map
from coop_dynamics.load.envelope import envelope_violation, torque_envelope
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.load.weights import optimise_weights
from coop_dynamics.model.config import system_from_dict
from coop_dynamics.model.kinematics import object_pose

DT = 0.01
WEIGHTS = np.array([2.0, 0.7, 1.3, 0.5, 1.8, 1.1])


# --------------------------------------------------------------------------- fixtures and helpers


@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def run(system):
    """The paper's forward run under its constant torques, 0.5 s, 51 samples."""
    return simulate(system, None, 0.5, DT)


@pytest.fixture(scope="module")
def run2(system):
    """The paper's 2 s run (coarse grid, 201 samples)."""
    return simulate(system, None, 2.0, DT)


def _object_move(system, translation=(0.0, 0.0, 0.0), angle_deg=0.0, duration=0.5):
    p0, r0 = object_pose(system, system.initial_positions)
    path = quintic_path(p0, r0, p0 + np.asarray(translation, float), r0 @ rot_z(np.radians(angle_deg)), duration, DT)
    return path, closed_chain_ik(system, path)


@pytest.fixture(scope="module")
def rotation(system):
    """The bar turned 20 deg about C (its centre stays put) in 0.5 s: pure rotation."""
    return _object_move(system, angle_deg=20.0)


@pytest.fixture(scope="module")
def translation(system):
    """The bar moved 5 cm in x and -3 cm in y in 0.5 s without turning: pure translation."""
    return _object_move(system, translation=(0.05, -0.03, 0.0))


@pytest.fixture(scope="module")
def along(system):
    """The bar moved 6 cm along its own axis (x, the line through both grasps)."""
    return _object_move(system, translation=(0.06, 0.0, 0.0))


def scaled_motors(factor: float):
    """The paper's system with every motor's stall torque times ``factor`` (no-load speeds kept)."""
    d = paper_dict()
    for arm in d["arms"]:
        for motor in arm["motors"]:
            motor["stall_torque"] *= factor
    return system_from_dict(d)


def qp_data(system, traj):
    """(G, tau_0, tau_min, tau_max): every distribution is tau_0 + G z (eq. 8)."""
    terms = chain_terms(system, traj.q, traj.dq)
    g = internal_wrench_map(system, terms)
    tau0 = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "zero_internal", terms=terms).tau
    lo, hi = torque_envelope(system, traj.dq)
    return g, tau0, lo, hi


def cost(tau, w=None):
    """1/2 tau^T Q tau per sample."""
    w = np.ones(tau.shape[-1]) if w is None else w
    return 0.5 * np.sum(w * tau * tau, axis=-1)


def constraints(g_i, tau0_i, lo_i, hi_i, zb, envelope):
    """A z <= b of one sample (envelope rows first, then the internal-wrench box)."""
    nz = g_i.shape[1]
    rows, rhs = [], []
    if envelope:
        rows += [g_i, -g_i]
        rhs += [hi_i - tau0_i, tau0_i - lo_i]
    fin = np.isfinite(zb)
    rows += [np.eye(nz)[fin], -np.eye(nz)[fin]]
    rhs += [zb[fin], zb[fin]]
    return np.vstack(rows), np.concatenate(rhs)


def kkt_residual(g_i, tau0_i, w, z, a, b, active_tol=1e-9):
    """Largest violation of the KKT conditions of min 1/2 |tau_0 + G z|_Q^2 s.t. A z <= b at z.

    Returns (primal violation, stationarity residual relative to |grad|, number active):
    stationarity is ``G^T Q tau + A_act^T mu = 0`` with ``mu >= 0`` found by NNLS on the
    active rows (complementarity holds by construction: inactive rows get mu = 0).
    """
    tau = tau0_i + g_i @ z
    grad = g_i.T @ (w * tau)
    slack = b - a @ z
    primal = float(max(0.0, -slack.min())) if slack.size else 0.0
    act = slack <= active_tol * (1.0 + np.abs(b))
    scale = max(1.0, float(np.linalg.norm(g_i.T @ (w * tau0_i))))
    if not act.any():
        return primal, float(np.linalg.norm(grad)) / scale, 0
    _, res = nnls(a[act].T, -grad)
    return primal, res / scale, int(act.sum())


def min_envelope_excess(g_i, lo_i, hi_i, tau_i, zb):
    """min over z (inside the box) of the largest envelope excess of tau_i + G z: <= 0 iff feasible (an LP)."""
    n, nz = g_i.shape
    c = np.zeros(nz + 1)
    c[-1] = 1.0
    ones = np.ones((n, 1))
    a_ub = np.vstack([np.hstack([g_i, -ones]), np.hstack([-g_i, -ones])])
    b_ub = np.concatenate([hi_i - tau_i, tau_i - lo_i])
    bounds = [(-zb[k], zb[k]) if np.isfinite(zb[k]) else (None, None) for k in range(nz)] + [(None, None)]
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
    assert res.status == 0, res.message
    return float(res.x[-1])


# --------------------------------------------------------------------------- bounded distribution


def test_bounded_with_zero_bound_is_zero_internal(system, run):
    """Bound 0 leaves no internal wrench: the torques are zero_internal's (1e-8), for any weights."""
    zi = inverse_dynamics(system, run.q, run.dq, run.ddq, "zero_internal")
    for w in (None, WEIGHTS):
        b = bounded_distribution(system, run.q, run.dq, run.ddq, w, 0.0, 0.0)
        assert_close(b.tau, zi.tau, 1e-8, "bounded(0, 0) vs zero_internal")
        assert np.max(np.abs(b.internal_wrench)) <= 1e-12
        assert_close(b.grasp_wrenches, zi.grasp_wrenches, 1e-8, "grasp wrenches")
    via = inverse_dynamics(
        system, run.q, run.dq, run.ddq, "bounded", internal_force_bound=0.0, internal_moment_bound=0.0
    )
    assert_close(via.tau, zi.tau, 1e-8, "inverse_dynamics(method='bounded', 0, 0)")


@pytest.mark.parametrize("weights", [None, WEIGHTS], ids=["equal", "unequal"])
def test_bounded_without_bounds_is_optimal_when_the_envelope_is_inactive(system, run, weights):
    op = inverse_dynamics(system, run.q, run.dq, run.ddq, "optimal", weights)
    assert np.max(envelope_violation(system, op.tau, run.dq)) < -1e-3, "precondition: optimal stays inside"
    b = bounded_distribution(system, run.q, run.dq, run.ddq, weights)
    assert b.feasible.all()
    assert_close(b.tau, op.tau, 1e-8, "bounded(no bounds) vs optimal")
    assert_close(b.internal_wrench, op.internal_wrench, 1e-8, "internal wrench vs optimal's F_I")


@pytest.fixture(scope="module")
def intermediate(system, run):
    """Bounds at half the optimal internal wrench's peak force and moment (some samples bind)."""
    op = inverse_dynamics(system, run.q, run.dq, run.ddq, "optimal", WEIGHTS)
    fb = 0.5 * float(np.max(np.abs(op.internal_wrench[:, :2])))
    mb = 0.5 * float(np.max(np.abs(op.internal_wrench[:, 2])))
    b = bounded_distribution(system, run.q, run.dq, run.ddq, WEIGHTS, fb, mb)
    return fb, mb, op, b


def test_intermediate_bound_is_respected_and_costs_between_the_extremes(system, run, intermediate):
    fb, mb, op, b = intermediate
    zi = inverse_dynamics(system, run.q, run.dq, run.ddq, "zero_internal")
    z = b.internal_wrench
    assert np.all(np.abs(z[:, :2]) <= fb * (1 + 1e-12)) and np.all(np.abs(z[:, 2]) <= mb * (1 + 1e-12))
    binding = (np.abs(np.abs(z[:, :2]) - fb) < 1e-9 * fb).any(1) | (np.abs(np.abs(z[:, 2]) - mb) < 1e-9 * mb)
    assert binding.sum() >= 10, "the bound must bind somewhere for this test to mean anything"
    c_b, c_op, c_zi = cost(b.tau, WEIGHTS), cost(op.tau, WEIGHTS), cost(zi.tau, WEIGHTS)
    assert np.all(c_op <= c_b + 1e-12) and np.all(c_b <= c_zi + 1e-12)
    assert np.all(c_b[binding] > c_op[binding] + 1e-9), "where the bound binds it must cost more than optimal"
    # still a solution of the motion: the closed chain driven by these torques follows ddq
    fd = forward_dynamics(system, run.q, run.dq, b.tau)
    assert_close(fd.ddq, run.ddq, 1e-8, "forward dynamics with bounded torques", scale=max(1.0, np.abs(run.ddq).max()))
    assert_close(fd.grasp_wrenches, b.grasp_wrenches, 1e-8, "grasp wrenches realised by the torques")


def test_intermediate_bound_satisfies_kkt_and_beats_slsqp(system, run, intermediate):
    """Optimality proved two ways: KKT at every sample, and no SLSQP start finds a lower cost."""
    fb, mb, _, b = intermediate
    g, tau0, lo, hi = qp_data(system, run)
    zb = internal_bounds(system, fb, mb)
    worst = 0.0
    for i in range(len(run.t)):
        a, rhs = constraints(g[i], tau0[i], lo[i], hi[i], zb, envelope=True)
        primal, stat, _ = kkt_residual(g[i], tau0[i], WEIGHTS, b.internal_wrench[i], a, rhs)
        assert primal <= 1e-10 and stat <= 1e-8, (
            f"sample {i}: KKT violated (primal {primal:.3g}, stationarity {stat:.3g})"
        )
        worst = max(worst, stat)
    rng = np.random.default_rng(7)
    for i in range(0, len(run.t), 10):
        a, rhs = constraints(g[i], tau0[i], lo[i], hi[i], zb, envelope=True)

        def f(z, i=i):
            return float(cost(tau0[i] + g[i] @ z, WEIGHTS))

        ours = f(b.internal_wrench[i])
        starts = [np.zeros(3), b.internal_wrench[i] + rng.normal(0, 0.05, 3)] + [
            rng.uniform(-1, 1, 3) * [fb, fb, mb] for _ in range(3)
        ]
        for z0 in starts:
            res = minimize(
                f,
                z0,
                method="SLSQP",
                constraints=[{"type": "ineq", "fun": lambda z: rhs - a @ z, "jac": lambda z: -a}],
                options={"ftol": 1e-15, "maxiter": 500},
            )
            if np.all(a @ res.x <= rhs + 1e-9):
                assert res.fun >= ours - 1e-10 * max(1.0, ours), f"SLSQP beat the QP at sample {i}: {res.fun} < {ours}"
                assert_close(res.x, b.internal_wrench[i], 1e-5, f"SLSQP optimum at sample {i}", scale=max(fb, mb))
    print(f"\nbounded QP: worst KKT stationarity residual {worst:.2e}")


@pytest.fixture(scope="module")
def tight():
    """The paper's motors at a quarter of their stall torque: optimal leaves the envelope on the 0.5 s run."""
    return scaled_motors(0.25)


def test_tight_envelope_becomes_active_and_is_kept(tight, run):
    op = inverse_dynamics(tight, run.q, run.dq, run.ddq, "optimal")
    outside = np.max(envelope_violation(tight, op.tau, run.dq), axis=1) > 0
    assert 5 <= outside.sum() < len(run.t), "precondition: optimal leaves the tight envelope at some samples"
    b = bounded_distribution(tight, run.q, run.dq, run.ddq)
    assert b.feasible.all()
    viol = envelope_violation(tight, b.tau, run.dq)
    assert np.max(viol) <= 1e-9, "torques must stay inside the envelope"
    active = np.max(viol, axis=1) > -1e-9
    assert np.array_equal(active, outside), "the envelope binds exactly where optimal would leave it"
    assert_close(b.tau[~outside], op.tau[~outside], 1e-8, "optimal where the envelope does not bind")
    assert np.all(cost(b.tau[outside]) > cost(op.tau[outside]))
    g, tau0, lo, hi = qp_data(tight, run)
    zb = internal_bounds(tight, None, None)
    for i in np.flatnonzero(outside):
        a, rhs = constraints(g[i], tau0[i], lo[i], hi[i], zb, envelope=True)
        primal, stat, n_act = kkt_residual(g[i], tau0[i], np.ones(6), b.internal_wrench[i], a, rhs)
        assert n_act >= 1 and primal <= 1e-10 and stat <= 1e-8, f"sample {i}: KKT (envelope active) violated"
    fd = forward_dynamics(tight, run.q, run.dq, b.tau)
    assert_close(fd.ddq, run.ddq, 1e-8, "motion with envelope-limited torques", scale=max(1.0, np.abs(run.ddq).max()))


def test_infeasible_samples_are_flagged(system, rotation):
    """Turning the bar 20 deg in 0.5 s is beyond the paper's motors mid-move but not at rest.

    The flags must agree with an independent per-sample LP (smallest achievable envelope
    excess); where infeasible, the torques still make the motion with the internal wrench in
    its bound (the envelope is dropped there, as documented).
    """
    path, traj = rotation
    fb, mb = 2.0, 0.1
    b = bounded_distribution(system, traj.q, traj.dq, traj.ddq, None, fb, mb)
    assert 0 < (~b.feasible).sum() < len(traj.t), "precondition: a mix of feasible and infeasible samples"
    g, tau0, lo, hi = qp_data(system, traj)
    zb = internal_bounds(system, fb, mb)
    excess = np.array([min_envelope_excess(g[i], lo[i], hi[i], tau0[i], zb) for i in range(len(traj.t))])
    clear = np.abs(excess) > 1e-9
    assert np.array_equal(b.feasible[clear], excess[clear] <= 0)
    bad = ~b.feasible
    assert np.all(np.max(envelope_violation(system, b.tau[bad], traj.dq[bad]), axis=1) > 0)
    assert np.max(envelope_violation(system, b.tau[~bad], traj.dq[~bad])) <= 1e-9
    z = b.internal_wrench
    assert np.all(np.abs(z[:, :2]) <= fb * (1 + 1e-12)) and np.all(np.abs(z[:, 2]) <= mb * (1 + 1e-12))
    fd = forward_dynamics(system, traj.q, traj.dq, b.tau)
    assert_close(fd.ddq, traj.ddq, 1e-8, "motion at infeasible samples", scale=max(1.0, np.abs(traj.ddq).max()))


def test_bounded_capacity_equals_best_capacity_with_the_same_bounds(system, run):
    """With the envelope kept, a payload is feasible for ``bounded`` iff every sample's QP is: the
    bisection of that (using the solver's own feasibility flags) must land on the LP's capacity."""
    fb, mb = 2.0, 0.2
    best = best_capacity(system, run.t, run.q, run.dq, run.ddq, None, fb, mb)

    def feasible(m):
        sm = system.with_object(system.obj.with_mass(m, "object"))
        b = bounded_distribution(sm, run.q, run.dq, run.ddq, None, fb, mb)
        return bool(b.feasible.all() and np.max(envelope_violation(sm, b.tau, run.dq)) <= 1e-9)

    lo, hi = 0.0, 2.0 * best.capacity_kg
    assert feasible(lo) and not feasible(hi)
    while hi - lo > 1e-6 * best.capacity_kg:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    assert abs(lo - best.capacity_kg) <= 2e-6 * best.capacity_kg


def test_cli_bounded_capacity_equals_best_capacity(system, run):
    from coop_dynamics.load.report import capacity_report

    fb, mb = 2.0, 0.2
    best = best_capacity(system, run.t, run.q, run.dq, run.ddq, None, fb, mb)
    report = capacity_report(system, run, "bounded", None, None, fb, mb)
    assert report["capacity_kg"] == pytest.approx(best.capacity_kg, rel=1e-5)


# --------------------------------------------------------------------------- best achievable capacity


@pytest.fixture(scope="module")
def best(system, run):
    res, tau = best_capacity(system, run.t, run.q, run.dq, run.ddq, return_torques=True)
    return res, tau


@pytest.fixture(scope="module")
def auto_weights(system, run):
    return optimise_weights(system, run.t, run.q, run.dq, run.ddq)


def test_best_capacity_is_at_least_every_named_methods(system, run, best, auto_weights):
    res, _ = best
    caps = {
        m: load_capacity(system, run.t, run.q, run.dq, run.ddq, m).capacity_kg for m in ("zero_internal", "optimal")
    }
    caps["optimal_auto_weights"] = load_capacity(
        system, run.t, run.q, run.dq, run.ddq, "optimal", auto_weights.weights
    ).capacity_kg
    caps["optimal_unequal_weights"] = load_capacity(
        system, run.t, run.q, run.dq, run.ddq, "optimal", WEIGHTS
    ).capacity_kg
    print(
        "\ncapacities on the 0.5 s run: "
        + ", ".join(f"{k} {v:.4f} kg" for k, v in caps.items())
        + f", best {res.capacity_kg:.4f} kg (limited by {res.limiting_joint} at t = {res.limiting_time_s} s)"
    )
    assert res.feasible and res.method == "best"
    for name, cap in caps.items():
        assert res.capacity_kg >= cap - 1e-6, f"best {res.capacity_kg} < {name} {cap}"
    assert res.capacity_kg > caps["optimal_auto_weights"] + 1.0, "on this run the LP gains over every named method"


def test_best_capacity_with_zero_bounds_is_the_zero_internal_closed_form(system, run):
    zi = load_capacity(system, run.t, run.q, run.dq, run.ddq, "zero_internal")
    res = best_capacity(system, run.t, run.q, run.dq, run.ddq, None, 0.0, 0.0)
    assert res.capacity_kg == pytest.approx(zi.capacity_kg, rel=1e-6)


@pytest.mark.parametrize("payload", ["object", "point"])
def test_best_capacity_is_tight_sample_by_sample(system, run, payload):
    """Independent of the big LP's assembly: per-sample LPs are all feasible at the capacity, not all just above."""
    res = best_capacity(system, run.t, run.q, run.dq, run.ddq, payload)
    a, b = payload_torque_terms(system, run.q, run.dq, run.ddq, "zero_internal", None, payload)
    g = internal_wrench_map(system, chain_terms(system, run.q, run.dq))
    lo, hi = torque_envelope(system, run.dq)
    zb = internal_bounds(system, None, None)

    def worst(m):
        return max(min_envelope_excess(g[i], lo[i], hi[i], a[i] + m * b[i], zb) for i in range(len(run.t)))

    assert worst(res.capacity_kg) <= 1e-9
    assert worst(res.capacity_kg * (1 + 1e-5)) > 0


def test_best_torques_respect_the_envelope_and_produce_the_motion(system, run, best):
    res, tau = best
    loaded = system.with_object(system.obj.with_mass(res.capacity_kg, "object"))
    assert np.max(envelope_violation(loaded, tau, run.dq)) <= 1e-8
    assert np.max(envelope_violation(loaded, tau, run.dq)) > -1e-8, "at the capacity some motor is at its limit"
    fd = forward_dynamics(loaded, run.q, run.dq, tau)
    assert_close(fd.ddq, run.ddq, 1e-8, "forward dynamics with the LP torques", scale=max(1.0, np.abs(run.ddq).max()))


def test_simulation_with_the_best_torques_follows_the_trajectory(system, run, best):
    """The loaded chain, driven by the LP's torques from the same start, stays on the trajectory.

    Cubic-spline interpolation of the torques between samples: q within 1e-7 rad (measured
    ~1e-9); held constant over each 0.01 s step (zero-order hold, first order in dt): within
    1e-5 rad (measured ~3e-6). Along the way the torques stay in the (state-dependent) envelope.
    """
    res, tau = best
    loaded = system.with_object(system.obj.with_mass(res.capacity_kg, "object"))
    spline = CubicSpline(run.t, tau)
    smooth = simulate(loaded, lambda t, q, dq: spline(t), run.t[-1], DT, q0=run.q[0], dq0=run.dq[0])
    held = simulate(loaded, tau, run.t[-1], DT, q0=run.q[0], dq0=run.dq[0])
    err_smooth = float(np.max(np.abs(smooth.q - run.q)))
    err_held = float(np.max(np.abs(held.q - run.q)))
    print(
        f"\nbest-capacity torques re-simulated at {res.capacity_kg:.3f} kg: max |q - q_ref| = {err_smooth:.2e} rad "
        f"(spline), {err_held:.2e} rad (held per step)"
    )
    assert err_smooth <= 1e-7 and err_held <= 1e-5
    assert np.max(envelope_violation(loaded, smooth.tau, smooth.dq)) <= 1e-7


def test_capacity_curve_rises_from_zero_internal_to_best(system, run, best, tmp_path):
    zi = load_capacity(system, run.t, run.q, run.dq, run.ddq, "zero_internal").capacity_kg
    op = load_capacity(system, run.t, run.q, run.dq, run.ddq, "optimal").capacity_kg
    bounds = [0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, math.inf]
    curve = capacity_curve(system, run.t, run.q, run.dq, run.ddq, bounds, 0.1)
    assert [c[0] for c in curve] == bounds
    assert all(m == pytest.approx(0.1 * f) for f, m, _ in curve[:-1]) and math.isinf(curve[-1][1])
    caps = np.array([c[2] for c in curve])
    assert caps[0] == pytest.approx(zi, rel=1e-6)
    assert caps[-1] == pytest.approx(best[0].capacity_kg, rel=1e-9)
    assert np.all(np.diff(caps) >= -1e-9 * caps[-1]), f"not monotone: {caps}"
    assert caps[-2] > caps[0] + 1.0, "a finite bound already gains over zero_internal"
    print(
        "\ncapacity curve (force bound N, moment bound N m, kg): "
        + "; ".join(f"{f:g}, {m:g}: {c:.3f}" for f, m, c in curve)
    )
    out = plot_capacity_curve(curve, {"zero_internal": zi, "optimal": op}, tmp_path / "fig" / "curve.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
    # moments forbidden, forces free: the unbounded end of that curve is the LP with moment bound 0
    ((f_inf, m_zero, cap_no_moment),) = capacity_curve(system, run.t, run.q, run.dq, run.ddq, [math.inf], 0.0)
    assert math.isinf(f_inf) and m_zero == 0.0
    no_moment = best_capacity(system, run.t, run.q, run.dq, run.ddq, None, None, 0.0).capacity_kg
    assert cap_no_moment == pytest.approx(no_moment, rel=1e-12) and zi < no_moment < caps[-1] - 1.0
    with pytest.raises(ValueError, match="force bounds"):
        capacity_curve(system, run.t, run.q, run.dq, run.ddq, [-1.0], 0.1)


# --------------------------------------------------------------------------- automatic weights


@pytest.fixture(scope="module")
def weights2(system, run2):
    return optimise_weights(system, run2.t, run2.q, run2.dq, run2.ddq)


def test_optimised_weights_are_rechecked_by_the_plain_capacity(system, run2, weights2):
    res = weights2
    plain = load_capacity(system, run2.t, run2.q, run2.dq, run2.ddq, "optimal", res.weights)
    assert plain.capacity_kg == pytest.approx(res.capacity.capacity_kg, rel=1e-12)
    bis = load_capacity_bisection(
        system, run2.t, run2.q, run2.dq, run2.ddq, "optimal", res.weights, tolerance=1e-6, upper_start=100.0
    )
    assert bis == pytest.approx(res.capacity.capacity_kg, abs=2e-6)
    base = load_capacity(system, run2.t, run2.q, run2.dq, run2.ddq, "optimal")
    assert res.baseline.capacity_kg == pytest.approx(base.capacity_kg, rel=1e-12)
    assert res.capacity.capacity_kg >= res.baseline.capacity_kg
    assert res.gain_kg == pytest.approx(res.capacity.capacity_kg - res.baseline.capacity_kg)
    best2 = best_capacity(system, run2.t, run2.q, run2.dq, run2.ddq)
    assert best2.capacity_kg >= res.capacity.capacity_kg - 1e-6
    print(
        f"\nauto weights on the 2 s run: {np.round(res.weights, 4).tolist()}, optimal capacity "
        f"{res.baseline.capacity_kg:.4f} -> {res.capacity.capacity_kg:.4f} kg (+{res.gain_kg:.4f} kg, "
        f"{res.evaluations} evaluations); best achievable {best2.capacity_kg:.4f} kg"
    )


def test_the_first_saturating_joint_gets_a_larger_weight(system, run2, weights2):
    """The paper's remark: with equal weights joint 1 (arm 1) saturates first, so raising its
    weight should help. The optimiser does raise it above the geometric mean, and at the old
    capacity that joint then has torque to spare (the load moved onto other joints)."""
    res = weights2
    j = system.joint_names.index(res.baseline.limiting_joint)
    assert res.baseline.limiting_joint == "arm1_joint1"
    assert res.weights[j] > np.exp(np.mean(np.log(res.weights))) * 1.05
    assert res.capacity.limiting_joint != res.baseline.limiting_joint
    loaded = system.with_object(system.obj.with_mass(res.baseline.capacity_kg, "object"))
    margin = {}
    for label, w in (("equal", None), ("optimised", res.weights)):
        tau = inverse_dynamics(loaded, run2.q, run2.dq, run2.ddq, "optimal", w).tau
        margin[label] = float(np.max(envelope_violation(loaded, tau, run2.dq)[:, j]))
    assert margin["equal"] == pytest.approx(0.0, abs=1e-9)
    assert margin["optimised"] < -1e-2


# --------------------------------------------------------------------------- zero_internal_inertial


def _splits(system, traj):
    zi = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "zero_internal")
    zin = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "zero_internal_inertial")
    return zi, zin, chain_terms(system, traj.q, traj.dq)


def test_pure_rotation_w_plus_twists_the_bar_the_inertial_split_uses_a_couple(system, rotation):
    path, traj = rotation
    zi, zin, terms = _splits(system, traj)
    assert np.max(np.abs(path.acceleration[:, :2])) == 0.0  # C does not move
    alpha = zin.object_acceleration[:, 2]
    assert_close(alpha, path.acceleration[:, 5], 1e-9, "object angular acceleration")
    m, k = system.obj.mass, system.obj.inertia[2, 2]
    s = terms.s[..., :2]  # (T, 2, 2): grasp point -> C
    moving = np.abs(alpha) > 0.05 * np.abs(alpha).max()
    # W+: each arm applies half of K alpha about C as a pure moment, no force
    assert np.max(np.abs(zi.grasp_wrenches[..., :2])) <= 1e-9
    assert_close(zi.grasp_wrenches[..., 2], np.stack([k * alpha / 2] * 2, -1), 1e-9, "W+ moments")
    # inertial split, closed form: alpha' = K alpha / (K + (m/2) sum |s_m|^2),
    # f_m = (m/2) s_m x (alpha' z), n_m = (K/2) alpha'
    alpha_p = k * alpha / (k + 0.5 * m * np.sum(s * s, axis=(-1, -2)))
    f_expected = 0.5 * m * alpha_p[:, None, None] * np.stack([s[..., 1], -s[..., 0]], -1)
    assert_close(zin.grasp_wrenches[..., :2], f_expected, 1e-9, "inertial grasp forces")
    assert_close(zin.grasp_wrenches[..., 2], np.stack([k * alpha_p / 2] * 2, -1), 1e-9, "inertial grasp moments")
    f = zin.grasp_wrenches[moving][..., :2]
    assert_close(f[:, 0], -f[:, 1], 1e-9, "a couple: opposite forces")
    assert np.max(np.abs(np.sum(f * s[moving], -1))) <= 1e-9, "tangential: perpendicular to the grasp lever"
    assert np.all(np.abs(zin.grasp_wrenches[moving][..., 2]) < 0.5 * np.abs(zi.grasp_wrenches[moving][..., 2]))
    # Erhart-Hirche internal wrench: zero for the inertial split, not for W+
    assert np.max(np.abs(inertial_internal_wrench(system, terms, zin.grasp_wrenches))) <= 1e-9
    eh = np.abs(inertial_internal_wrench(system, terms, zi.grasp_wrenches)[moving])
    assert np.all(eh.max(axis=(-1, -2)) > 0.1 * np.abs(k * alpha[moving]))
    # what this means for the bar: the tangential force across its mid-section (Newton on one
    # half, mass m/2, centre at C - s_m / 2, tangential acceleration alpha |s_m| / 2) is smaller
    # with the couple - about half here, not zero: the split lumps each half's inertia at its
    # grasp point, which is exact only in the Erhart-Hirche virtual-linkage model
    tangent = np.stack([s[..., 1], -s[..., 0]], -1) / np.linalg.norm(s, axis=-1, keepdims=True)  # s x z, unit
    need = 0.5 * m * alpha[:, None] * 0.5 * np.linalg.norm(s, axis=-1)  # (T, 2)
    shear_wplus = np.abs(need - np.sum(zi.grasp_wrenches[..., :2] * tangent, -1))[moving]
    shear_inertial = np.abs(need - np.sum(zin.grasp_wrenches[..., :2] * tangent, -1))[moving]
    ratio = shear_inertial / shear_wplus
    assert np.all(ratio > 0.3) and np.all(ratio < 0.7), ratio


def test_pure_translation_forces_coincide_and_w_plus_adds_opposite_moments(system, translation):
    """Translating the bar, both splits give each grasp half of m a_C. W+ also makes each arm's
    force act through C, i.e. adds the moment s_m x f_m at its grasp; for the symmetric grasps
    these are equal and opposite (an internal moment pair that bends the bar), which the
    inertial split does not apply (Erhart-Hirche measure 0). So the two coincide only when
    a_C is along the grasp line (next test), not for every translation."""
    path, traj = translation
    zi, zin, terms = _splits(system, traj)
    assert np.max(np.abs(path.acceleration[:, 3:])) == 0.0
    m = system.obj.mass
    half = 0.5 * m * zi.object_acceleration[:, None, :2]
    scale = float(np.abs(half).max())
    assert scale > 1.0
    assert_close(zi.grasp_wrenches[..., :2], np.broadcast_to(half, (len(traj.t), 2, 2)), 1e-9, "W+ forces", scale=scale)
    assert_close(zin.grasp_wrenches[..., :2], zi.grasp_wrenches[..., :2], 1e-9, "forces coincide", scale=scale)
    s = terms.s[..., :2]
    lever = s[..., 0] * half[..., 1] - s[..., 1] * half[..., 0]  # (s_m x f_m)_z
    assert_close(zi.grasp_wrenches[..., 2], lever, 1e-9, "W+ moments = s_m x f_m", scale=scale)
    assert_close(zi.grasp_wrenches[:, 0, 2], -zi.grasp_wrenches[:, 1, 2], 1e-9, "opposite", scale=scale)
    assert np.max(np.abs(zin.grasp_wrenches[..., 2])) <= 1e-9 * scale, "the inertial split applies no grasp moment"
    assert np.max(np.abs(inertial_internal_wrench(system, terms, zin.grasp_wrenches))) <= 1e-9 * scale
    assert np.max(np.abs(inertial_internal_wrench(system, terms, zi.grasp_wrenches))) > 0.1 * scale


def test_translation_along_the_bar_the_two_splits_coincide(system, along):
    path, traj = along
    zi, zin, terms = _splits(system, traj)
    scale = float(np.abs(zi.grasp_wrenches).max())
    assert scale > 1.0
    assert_close(zin.grasp_wrenches, zi.grasp_wrenches, 1e-9, "inertial vs W+ along the bar", scale=scale)
    assert np.max(np.abs(inertial_internal_wrench(system, terms, zi.grasp_wrenches))) <= 1e-9 * scale


@pytest.mark.parametrize("move", ["rotation", "translation", "along"])
def test_both_splits_balance_the_object_and_produce_the_motion(system, move, request):
    path, traj = request.getfixturevalue(move)
    for res in _splits(system, traj)[:2]:
        terms = chain_terms(system, traj.q, traj.dq)
        total = np.einsum("...kij,...kj->...i", terms.grasp, res.grasp_wrenches)
        assert_close(total, res.object_wrench, 1e-9, f"{res.method}: W F = Y")
        fd = forward_dynamics(system, traj.q, traj.dq, res.tau)
        assert_close(fd.ddq, traj.ddq, 1e-8, f"{res.method}: forward dynamics", scale=max(1.0, np.abs(traj.ddq).max()))
        assert_close(
            fd.grasp_wrenches, res.grasp_wrenches, 1e-8, f"{res.method}: the torques realise its grasp wrenches"
        )


def test_zero_internal_inertial_has_a_capacity(system, run):
    """Closed form (affine in an object payload) = bisection re-solving the split; point payload by bisection."""
    from coop_dynamics.load.capacity import load_capacity_bisection

    res = load_capacity(system, run.t, run.q, run.dq, run.ddq, "zero_internal_inertial")
    assert res.feasible and res.capacity_kg > 0
    bis = load_capacity_bisection(system, run.t, run.q, run.dq, run.ddq, "zero_internal_inertial", tolerance=1e-8)
    assert abs(res.capacity_kg - bis) < 1e-6
    point = load_capacity(system, run.t, run.q, run.dq, run.ddq, "zero_internal_inertial", payload="point")
    bis_p = load_capacity_bisection(
        system, run.t, run.q, run.dq, run.ddq, "zero_internal_inertial", payload="point", tolerance=1e-8
    )
    assert point.feasible and abs(point.capacity_kg - bis_p) < 1e-6
