"""coop_dynamics.load.distribution: inverse dynamics and load sharing (paper eqs. 28-35).

The paper's forward run (constant torques of Table 1) is inverted with both distributions. The
inverse dynamics returns *other* torques than the ones applied (the closed chain is redundant),
yet every one of them must produce the recorded motion; the members of the family differ only by
internal wrenches. The optimal member is checked against the paper's Lagrange-multiplier form
and against random members of the family, all built here from the definitions.
"""

from __future__ import annotations

import numpy as np
import pytest
from core_fixtures import (
    assert_close,
    assert_small,
    consistent_state,
    paper_run,
    paper_system,
    spatial_pair_system,
    three_arm_system,
)

from coop_dynamics.dynamics.closed_chain import chain_terms, forward_dynamics
from coop_dynamics.dynamics.gibbs_appell import arm_dynamics
from coop_dynamics.dynamics.simulation import simulate
from coop_dynamics.load.distribution import energy_cost, validate_shares, validate_weights
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.kinematics import end_effector_poses, object_poses_from_arms

METHODS = ("zero_internal", "optimal")
WEIGHTS = np.array([1.0, 3.0, 0.5, 2.0, 1.5, 0.7])


def _blocks(system, q):
    """Per sample, built from the definitions (planar, two arms): W_m, W_m^-1, J_m, I_m, Re_m."""
    out = []
    for k in range(len(q)):
        p_c, _ = object_poses_from_arms(system, q[k])
        tips = [p for p, _ in end_effector_poses(system, q[k])]
        w, w_inv = [], []
        for m in range(2):
            sx, sy = (p_c[m] - tips[m])[:2]
            w.append(np.array([[1, 0, 0], [0, 1, 0], [sy, -sx, 1.0]]))
            w_inv.append(np.array([[1, 0, 0], [0, 1, 0], [-sy, sx, 1.0]]))
        out.append((w, w_inv))
    return out


def _arm_terms(system, q, dq):
    """Stacked I = blockdiag(I_m), Re, J = blockdiag(J_m) (reduced) at one sample."""
    n = system.dof
    rows = list(system.task_rows)
    d = system.task_dim
    big_i, re, jac = np.zeros((n, n)), np.zeros(n), np.zeros((d * len(system.arms), n))
    for m, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
        dyn = arm_dynamics(arm, q[sl], dq[sl], system.gravity)
        big_i[sl, sl] = dyn.inertia
        re[sl] = dyn.remaining
        jac[m * d : (m + 1) * d, sl] = dyn.jacobian[rows]
    return big_i, re, jac


@pytest.fixture(scope="module")
def run():
    return paper_system(), paper_run()


@pytest.fixture(scope="module")
def solutions(run):
    system, traj = run
    return {m: inverse_dynamics(system, traj.q, traj.dq, traj.ddq, m) for m in METHODS}


@pytest.mark.parametrize("method", METHODS)
def test_inverse_dynamics_torques_reproduce_the_recorded_accelerations(run, solutions, method):
    system, traj = run
    res = solutions[method]
    assert res.tau.shape == traj.q.shape and res.method == method
    ddq = forward_dynamics(system, traj.q, traj.dq, res.tau).ddq
    assert_close(ddq, traj.ddq, 1e-8, f"{method}: FD(ID(traj)) = traj", scale=max(1e-3, np.max(np.abs(traj.ddq))))
    # ... and they are not the torques that were applied: the chain is redundant
    assert np.max(np.abs(res.tau - traj.tau)) > 1e-3


def test_the_applied_torques_are_a_member_of_the_family(run, solutions):
    """tau_applied = tau_0 + G z for some z: the redundancy is exactly the internal wrenches."""
    system, traj = run
    tau0 = solutions["zero_internal"].tau
    for k in range(0, len(traj.t), 10):
        w, w_inv = _blocks(system, traj.q[k : k + 1])[0]
        _, _, jac = _arm_terms(system, traj.q[k], traj.dq[k])
        v = np.vstack([-w_inv[0], w_inv[1]])
        g = jac.T @ v
        z, *_ = np.linalg.lstsq(g, traj.tau[k] - tau0[k], rcond=None)
        assert_small(g @ z - (traj.tau[k] - tau0[k]), 1e-9, f"sample {k}: tau_applied - tau_0 in range(G)")


@pytest.mark.parametrize("method", METHODS)
def test_simulation_driven_by_the_id_torques_follows_the_trajectory(run, solutions, method):
    system, traj = run
    tau = solutions[method].tau

    def interpolated(t, q, dq):
        return np.array([np.interp(t, traj.t, tau[:, j]) for j in range(system.dof)])

    again = simulate(system, interpolated, float(traj.t[-1]), float(traj.t[1] - traj.t[0]))
    assert np.max(np.abs(traj.q[-1] - traj.q[0])) > 1e-3  # the arms did move
    assert_small(again.q - traj.q, 1e-6, f"{method}: q follows")
    assert_small(again.dq - traj.dq, 1e-6, f"{method}: dq follows")


def test_zero_internal_force_distribution(run, solutions):
    """F = W^+ Y with the paper's W^+ = 1/2 [W_1^-1; W_2^-1]; F_I = 0; W F = Y; eq. (10) per arm."""
    system, traj = run
    res = solutions["zero_internal"]
    assert_small(res.internal_wrench, 1e-9, "F_I")
    assert res.grasp_wrenches.shape == (len(traj.t), 2, 3)
    for k, (w, w_inv) in enumerate(_blocks(system, traj.q)):
        y = res.object_wrench[k]
        f = res.grasp_wrenches[k]
        assert_close(f[0], 0.5 * w_inv[0] @ y, 1e-12, f"sample {k}: F_1 = W_1^-1 Y / 2")
        assert_close(f[1], 0.5 * w_inv[1] @ y, 1e-12, f"sample {k}: F_2 = W_2^-1 Y / 2")
        assert_close(w[0] @ f[0] + w[1] @ f[1], y, 1e-12, f"sample {k}: W F = Y")
        big_i, re, jac = _arm_terms(system, traj.q[k], traj.dq[k])
        assert_close(big_i @ traj.ddq[k], re + res.tau[k] - jac.T @ f.reshape(-1), 1e-11, f"sample {k}: eq. (28)")


def test_object_wrench_is_newton_euler_of_the_recorded_motion(run, solutions):
    """Y = m_c a_C (planar: no gravity in the plane) and K_zz alpha, a_C, alpha from differences of the object path."""
    system, traj = run
    y = solutions["optimal"].object_wrench
    p_c = object_poses_from_arms(system, traj.q)[0][:, 0]
    dt = traj.t[1] - traj.t[0]
    a = (p_c[2:] - 2 * p_c[1:-1] + p_c[:-2]) / dt**2  # O(dt^2) accurate on this slow motion
    assert_close(y[1:-1, :2], system.obj.mass * a[:, :2], 1e-4, "f = m a", scale=np.max(np.abs(y[:, :2])))
    assert_close(solutions["zero_internal"].object_wrench, y, 1e-12, "Y does not depend on the method")


def test_optimal_is_cheaper_than_any_member_of_the_family(run):
    system, traj = run
    q_w = WEIGHTS
    opt = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "optimal", q_w)
    zero = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "zero_internal")
    rng = np.random.default_rng(40)
    for k in (0, 37, 100):
        w, w_inv = _blocks(system, traj.q[k : k + 1])[0]
        _, _, jac = _arm_terms(system, traj.q[k], traj.dq[k])
        g = jac.T @ np.vstack([-w_inv[0], w_inv[1]])
        cost = lambda tau: 0.5 * tau @ (q_w * tau)  # noqa: E731
        c_opt = cost(opt.tau[k])
        assert_small(g.T @ (q_w * opt.tau[k]), 1e-12, f"sample {k}: optimality G^T Q tau = 0")
        members = zero.tau[k] + (g @ rng.normal(size=(3, 100)) * rng.uniform(1e-4, 1.0, 100)).T
        assert all(cost(m) > c_opt for m in members)
        assert cost(zero.tau[k]) > c_opt
        # every member produces the same accelerations
        ddq = forward_dynamics(
            system, np.repeat(traj.q[k : k + 1], 5, 0), np.repeat(traj.dq[k : k + 1], 5, 0), members[:5]
        ).ddq
        assert_close(
            ddq, np.repeat(traj.ddq[k : k + 1], 5, 0), 1e-8, "members move alike", scale=1e-3 + np.max(np.abs(traj.ddq))
        )


def test_optimal_equals_the_papers_lagrange_form(run):
    """tau = Q^-1 A^T lambda, A = W [J^T]^+ = W J^-T, lambda = (A Q^-1 A^T)^-1 (A (I ddq - Re) + Y).

    From eq. (28), F = J^-T (tau - (I ddq - Re)), and W F = Y: the motion constrains tau by
    A tau = A (I ddq - Re) + Y; minimising 1/2 tau^T Q tau under it gives the form above.
    (paper_notes.md writes "- Y": with F the wrench of the arm *on* the object, as in eqs. 10-12,
    the sign is "+"; the check below fails with "-".)
    """
    system, traj = run
    opt = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "optimal", WEIGHTS)
    q_inv = np.diag(1.0 / WEIGHTS)
    for k, (w, _) in enumerate(_blocks(system, traj.q)):
        big_i, re, jac = _arm_terms(system, traj.q[k], traj.dq[k])
        a = np.hstack(w) @ np.linalg.inv(jac.T)
        y = opt.object_wrench[k]
        lam = np.linalg.solve(a @ q_inv @ a.T, a @ (big_i @ traj.ddq[k] - re) + y)
        assert_close(opt.tau[k], q_inv @ a.T @ lam, 1e-10, f"sample {k}: Lagrange form")
        f = opt.grasp_wrenches[k]
        assert_close(big_i @ traj.ddq[k], re + opt.tau[k] - jac.T @ f.reshape(-1), 1e-11, f"sample {k}: eq. (28)")
        assert_close(w[0] @ f[0] + w[1] @ f[1], y, 1e-12, f"sample {k}: W F = Y")
        if k == 50:
            wrong = np.linalg.solve(a @ q_inv @ a.T, a @ (big_i @ traj.ddq[k] - re) - y)
            assert np.max(np.abs(q_inv @ a.T @ wrong - opt.tau[k])) > 1e-3


def test_optimal_loads_the_object_internally(run, solutions):
    assert np.max(np.abs(solutions["optimal"].internal_wrench)) > 1e-3


@pytest.mark.parametrize("joint", range(6))
def test_raising_a_weight_lowers_that_joints_torque(run, joint):
    """Paper: a larger weight gives the joint a smaller share (|tau_j| is non-increasing in w_j)."""
    system, traj = run
    base = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "optimal").tau
    w = np.ones(6)
    w[joint] = 10.0
    heavier = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "optimal", w).tau
    a, b = np.abs(base[:, joint]), np.abs(heavier[:, joint])
    assert np.all(b <= a + 1e-12)
    assert np.mean(b < a - 1e-9) > 0.9


def test_a_passive_joint_gets_no_torque(run):
    system, traj = run
    w = np.ones(6)
    w[1] = 1e9  # arm 1, joint 2 made passive
    res = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "optimal", w)
    assert np.max(np.abs(res.tau[:, 1])) <= 1e-6 * np.max(np.abs(res.tau))
    ddq = forward_dynamics(system, traj.q, traj.dq, res.tau).ddq
    assert_close(ddq, traj.ddq, 1e-8, "still the same motion", scale=max(1e-3, np.max(np.abs(traj.ddq))))


def test_zero_internal_with_load_shares(run):
    system, traj = run
    res = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "zero_internal", shares=[0.7, 0.3])
    for k, (w, w_inv) in enumerate(_blocks(system, traj.q)):
        y, f = res.object_wrench[k], res.grasp_wrenches[k]
        assert_close(f[0], 0.7 * w_inv[0] @ y, 1e-12, f"sample {k}: arm 1 carries 70 %")
        assert_close(f[1], 0.3 * w_inv[1] @ y, 1e-12, f"sample {k}: arm 2 carries 30 %")
        assert_close(w[0] @ f[0] + w[1] @ f[1], y, 1e-12, f"sample {k}: W F = Y")
        big_i, re, jac = _arm_terms(system, traj.q[k], traj.dq[k])
        assert_close(big_i @ traj.ddq[k], re + res.tau[k] - jac.T @ f.reshape(-1), 1e-11, f"sample {k}: eq. (28)")
    ddq = forward_dynamics(system, traj.q, traj.dq, res.tau).ddq
    assert_close(ddq, traj.ddq, 1e-8, "shares: same motion", scale=max(1e-3, np.max(np.abs(traj.ddq))))
    assert np.max(np.abs(res.internal_wrench)) > 1e-6  # unequal shares stress the object (paper's F_I)
    equal = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "zero_internal", shares=[0.5, 0.5])
    assert_close(equal.tau, inverse_dynamics(system, traj.q, traj.dq, traj.ddq).tau, 1e-13, "equal shares = default")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"method": "zero_internal"},
        {"method": "optimal", "weights": WEIGHTS},
        {"method": "zero_internal", "shares": [0.2, 0.8]},
    ],
)
def test_per_sample_equals_vectorised(run, kwargs):
    system, traj = run
    whole = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, **kwargs)
    for k in range(0, len(traj.t), 7):
        one = inverse_dynamics(system, traj.q[k], traj.dq[k], traj.ddq[k], **kwargs)
        assert_close(one.tau, whole.tau[k], 1e-12, "tau")
        assert_close(one.grasp_wrenches, whole.grasp_wrenches[k], 1e-12, "F")
        assert_close(one.internal_wrench, whole.internal_wrench[k], 1e-12, "F_I")


@pytest.mark.parametrize("make", [three_arm_system, spatial_pair_system], ids=["three arms", "spatial"])
@pytest.mark.parametrize("method", METHODS)
def test_round_trip_on_other_systems(make, method):
    """ID of a forward-dynamics state gives torques whose forward dynamics is that state (r = 3, d = 6)."""
    system = make()
    q, dq = consistent_state(system, 41)
    tau = np.random.default_rng(42).normal(size=system.dof)
    ddq = forward_dynamics(system, q, dq, tau).ddq
    weights = np.linspace(0.5, 2.0, system.dof)
    res = inverse_dynamics(system, q, dq, ddq, method, weights if method == "optimal" else None)
    assert_close(
        forward_dynamics(system, q, dq, res.tau).ddq, ddq, 1e-8, "round trip", scale=max(1.0, np.max(np.abs(ddq)))
    )
    rows = list(system.task_rows)
    for m, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
        dyn = arm_dynamics(arm, q[sl], dq[sl], system.gravity)
        assert_close(
            dyn.inertia @ ddq[sl],
            dyn.remaining + res.tau[sl] - dyn.jacobian[rows].T @ res.grasp_wrenches[m],
            1e-10,
            f"arm {m + 1}: eq. (10)",
            scale=max(1.0, np.max(np.abs(res.tau))),
        )
    if method == "zero_internal":
        assert_small(res.internal_wrench, 1e-9, "F_I")
    else:
        terms = chain_terms(system, q, dq)
        zero = inverse_dynamics(system, q, dq, ddq, "zero_internal", terms=terms)
        assert 0.5 * res.tau @ (weights * res.tau) < 0.5 * zero.tau @ (weights * zero.tau)


def test_bad_method_weights_and_shares_raise_value_errors_naming_them(run):
    system, traj = run
    q, dq, ddq = traj.q[0], traj.dq[0], traj.ddq[0]
    with pytest.raises(ValueError, match="fastest"):
        inverse_dynamics(system, q, dq, ddq, "fastest")
    with pytest.raises(ValueError, match=r"joint_weights.*6.*5"):
        inverse_dynamics(system, q, dq, ddq, "optimal", [1, 1, 1, 1, 1])
    with pytest.raises(ValueError, match=r"joint_weights\[2\] \(arm1_joint3\)"):
        inverse_dynamics(system, q, dq, ddq, "optimal", [1, 1, -1, 1, 1, 1])
    for bad in (0.0, np.nan, np.inf):
        with pytest.raises(ValueError, match=r"joint_weights\[4\] \(arm2_joint2\)"):
            validate_weights(system, [1, 1, 1, 1, bad, 1])
    assert_close(validate_weights(system, None), np.ones(6), 0, "default weights")
    for bad in ([0.7, 0.2], [1.2, -0.2], [0.5, 0.25, 0.25], [np.nan, 1.0]):
        with pytest.raises(ValueError, match="shares"):
            inverse_dynamics(system, q, dq, ddq, "zero_internal", shares=bad)
    assert validate_shares(system, None) is None


def test_energy_cost_formula():
    t = np.linspace(0.0, 2.0, 21)
    tau = np.column_stack([np.full_like(t, 0.5), t, np.zeros_like(t)])
    # 1/2 (0.25 + t^2) integrated by the trapezoid rule, by hand
    f = 0.5 * (0.25 + t**2)
    by_hand = float(np.sum((f[1:] + f[:-1]) / 2 * np.diff(t)))
    assert energy_cost(tau, t) == pytest.approx(by_hand, rel=1e-14)
    weighted = 0.5 * (2.0 * 0.25 + 3.0 * t**2)
    assert energy_cost(tau, t, np.array([2.0, 3.0, 1.0])) == pytest.approx(
        float(np.sum((weighted[1:] + weighted[:-1]) / 2 * np.diff(t))), rel=1e-14
    )
    assert energy_cost(tau[:1], t[:1]) == 0.0


def test_zero_internal_costs_more_energy_than_optimal(run, solutions):
    """Paper: the zero-internal-force solution needs about 40 % more energy than the optimal one."""
    system, traj = run
    e_zero = energy_cost(solutions["zero_internal"].tau, traj.t)
    e_opt = energy_cost(solutions["optimal"].tau, traj.t)
    assert e_zero > e_opt > 0
    # and pointwise: the optimum is the minimum at every sample, not only on average
    c = lambda tau: 0.5 * np.sum(tau * tau, -1)  # noqa: E731
    assert np.all(c(solutions["zero_internal"].tau) >= c(solutions["optimal"].tau) - 1e-15)


def test_stacked_payload_helpers_equal_numpy_broadcasting():
    """distribute's several-payloads-at-once product gives numpy's broadcast einsum."""
    from coop_dynamics.load.distribution import _matvec

    rng = np.random.default_rng(3)
    m = rng.normal(size=(40, 5, 4))
    for lead in ((), (2,), (3, 2)):
        v = rng.normal(size=lead + (40, 4))
        assert _matvec(m, v).shape == lead + (40, 5)
        assert np.allclose(_matvec(m, v), np.einsum("...ij,...j->...i", m, v), rtol=0, atol=1e-13)
    # a single sample (no batch) with two payloads
    v1 = rng.normal(size=(2, 4))
    assert np.allclose(_matvec(m[0], v1), v1 @ m[0].T, rtol=0, atol=1e-13)
