"""coop_dynamics.load.capacity: dynamic load carrying capacity with the motors' torque-speed envelopes (eq. 36).

The closed form (torque affine in the payload) is checked against re-solving the inverse
dynamics with growing loads (bisection), and against the envelope itself at and just above the
capacity, for both distributions and both meanings of "payload".
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from core_fixtures import paper_dict, paper_run, paper_system

from coop_dynamics.load.capacity import load_capacity, load_capacity_bisection, payload_torque_terms
from coop_dynamics.load.envelope import envelope_violation, torque_envelope
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.config import system_from_dict

CASES = [(m, p) for m in ("zero_internal", "optimal") for p in ("object", "point")]
IDS = [f"{m}-{p}" for m, p in CASES]
# with 3x the weight on arm1_joint1 the optimal capacity is set by the *lower* side of arm1_joint2's envelope
HEAVY_J1 = (3.0, 1.0, 1.0, 1.0, 1.0, 1.0)
ALL_CASES = [(m, p, None) for m, p in CASES] + [("optimal", "object", HEAVY_J1)]
ALL_IDS = IDS + ["optimal-object-weighted"]


def _violation_by_hand(system, tau, dq):
    """max(tau - tau_max, tau_min - tau) with eq. (36) written out joint by joint."""
    out = np.empty_like(tau)
    for j, motor in enumerate(system.motors):
        ts, ws = motor.stall_torque, motor.no_load_speed
        hi = ts - ts / ws * dq[..., j]
        lo = -ts - ts / ws * dq[..., j]
        out[..., j] = np.maximum(tau[..., j] - hi, lo - tau[..., j])
    return out


def _tau_with_payload(system, traj, method, payload, mass, weights=None):
    loaded = system.with_object(system.obj.with_mass(mass, payload))
    return inverse_dynamics(loaded, traj.q, traj.dq, traj.ddq, method, weights).tau


@pytest.fixture(scope="module")
def run():
    return paper_system(), paper_run()


@pytest.fixture(scope="module")
def results(run):
    system, traj = run
    return {(m, p, w): load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, m, w, p) for m, p, w in ALL_CASES}


def test_torque_envelope_is_eq_36():
    system = paper_system()
    dq = np.array([[0.0, 1.0, -1.0, 2.5, -3.0, 0.3], [5.85, -5.85, 3.0, -3.0, 0.0, 1.0]])
    lo, hi = torque_envelope(system, dq)
    for k in range(2):
        for j, motor in enumerate(system.motors):
            ts, ws = motor.stall_torque, motor.no_load_speed
            assert hi[k, j] == pytest.approx(ts - ts / ws * dq[k, j], abs=1e-15)
            assert lo[k, j] == pytest.approx(-ts - ts / ws * dq[k, j], abs=1e-15)
    # the paper's motor 1 at its no-load speed can give no more torque forwards, and 2 tau_s backwards
    assert hi[1, 0] == pytest.approx(0.0, abs=1e-15) and lo[1, 0] == pytest.approx(-1.1, abs=1e-15)
    tau = np.random.default_rng(50).normal(size=dq.shape)
    np.testing.assert_allclose(envelope_violation(system, tau, dq), _violation_by_hand(system, tau, dq), atol=1e-15)


@pytest.mark.parametrize("method,payload", CASES, ids=IDS)
def test_torque_is_affine_in_the_payload(run, method, payload):
    system, traj = run
    a, b = payload_torque_terms(system, traj.q, traj.dq, traj.ddq, method, None, payload)
    for mass in (0.0, 3.7, 41.0):
        np.testing.assert_allclose(
            a + mass * b, _tau_with_payload(system, traj, method, payload, mass), rtol=0, atol=1e-12 * max(1.0, mass)
        )


@pytest.mark.parametrize("method,payload,weights", ALL_CASES, ids=ALL_IDS)
def test_closed_form_equals_bisection(run, results, method, payload, weights):
    system, traj = run
    res = results[(method, payload, weights)]
    assert res.feasible and np.isfinite(res.capacity_kg) and res.capacity_kg > 0
    assert res.method == method and res.payload == payload
    bis = load_capacity_bisection(system, traj.t, traj.q, traj.dq, traj.ddq, method, weights, payload, tolerance=1e-8)
    assert abs(res.capacity_kg - bis) <= 1e-6


@pytest.mark.parametrize("method,payload,weights", ALL_CASES, ids=ALL_IDS)
def test_at_capacity_inside_just_above_outside_at_the_reported_joint_and_time(run, results, method, payload, weights):
    system, traj = run
    res = results[(method, payload, weights)]
    cap = res.capacity_kg
    inside = _violation_by_hand(system, _tau_with_payload(system, traj, method, payload, cap, weights), traj.dq)
    assert np.max(inside) <= 1e-9
    above = _violation_by_hand(
        system, _tau_with_payload(system, traj, method, payload, cap * (1 + 1e-6) + 1e-6, weights), traj.dq
    )
    assert np.max(above) > 0
    k = int(np.argmin(np.abs(traj.t - res.limiting_time_s)))
    assert traj.t[k] == res.limiting_time_s
    j = system.joint_names.index(res.limiting_joint)
    assert above[k, j] > 0 and above[k, j] == pytest.approx(np.max(above), rel=1e-6)
    # the reported side of the envelope
    tau = _tau_with_payload(system, traj, method, payload, cap, weights)
    lo, hi = torque_envelope(system, traj.dq)
    assert res.limiting_bound == ("min" if weights == HEAVY_J1 else "max")
    if res.limiting_bound == "max":
        assert tau[k, j] == pytest.approx(hi[k, j], abs=1e-9)
    else:
        assert res.limiting_bound == "min" and tau[k, j] == pytest.approx(lo[k, j], abs=1e-9)
    assert res.minimum_kg == 0.0  # the unloaded chain is within its envelope on this run


def test_optimal_carries_more_than_zero_internal(results):
    """Paper: about four times more with the optimal distribution (98.81 vs 24.21 kg on its run)."""
    for payload in ("object", "point"):
        assert (
            results[("optimal", payload, None)].capacity_kg > 2 * results[("zero_internal", payload, None)].capacity_kg
        )


def test_weights_change_the_optimal_capacity(run, results):
    """Paper: raising the limiting joint's weight could raise the capacity further.

    A slightly larger weight moves some load off the binding joint (continuously), so unless
    another joint binds at the same payload the capacity rises; too large a weight makes another
    joint the limit instead (3x does here: arm1_joint2 then binds below the equal-weight capacity).
    """
    system, traj = run
    res = results[("optimal", "object", None)]
    j = system.joint_names.index(res.limiting_joint)
    w = np.ones(system.dof)
    w[j] = 1.1
    better = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, "optimal", w)
    assert better.capacity_kg > res.capacity_kg
    assert better.weights == list(w)
    bis = load_capacity_bisection(system, traj.t, traj.q, traj.dq, traj.ddq, "optimal", w, tolerance=1e-8)
    assert abs(better.capacity_kg - bis) <= 1e-6


def test_result_is_json_serialisable(results):
    for res in results.values():
        doc = json.loads(json.dumps(res.to_dict(), allow_nan=False))
        assert doc["capacity_kg"] == res.capacity_kg and doc["limiting_joint"] == res.limiting_joint
        assert set(doc) >= {
            "capacity_kg",
            "method",
            "payload",
            "feasible",
            "limiting_joint",
            "limiting_time_s",
            "limiting_bound",
            "minimum_kg",
            "reason",
        }


def _check_infeasible(res):
    assert res.feasible is False
    assert res.reason and isinstance(res.reason, str)
    assert np.isnan(res.capacity_kg)
    doc = json.loads(json.dumps(res.to_dict(), allow_nan=False))  # nan -> null, still valid JSON
    assert doc["capacity_kg"] is None and doc["feasible"] is False and doc["reason"] == res.reason


def test_tiny_motors_are_infeasible_without_an_exception(run):
    system, traj = run
    d = paper_dict()
    for arm in d["arms"]:
        for motor in arm["motors"]:
            motor["stall_torque"] = 1e-4
    weak = system_from_dict(d)
    for method in ("zero_internal", "optimal"):
        res = load_capacity(weak, traj.t, traj.q, traj.dq, traj.ddq, method)
        _check_infeasible(res)
        assert res.limiting_joint in weak.joint_names
        assert np.isnan(load_capacity_bisection(weak, traj.t, traj.q, traj.dq, traj.ddq, method))


def test_a_violent_motion_is_infeasible():
    """The object pushed 5 cm in 50 ms (about 100 m/s^2): the 0.55 N m motors cannot follow even unloaded."""
    from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik
    from coop_dynamics.dynamics.trajectory import quintic_path
    from coop_dynamics.model.kinematics import object_pose

    system = paper_system()
    p0, r0 = object_pose(system, system.initial_positions)
    path = quintic_path(p0, r0, p0 + np.array([0.05, 0.0, 0.0]), r0, 0.05, 0.005)
    traj = closed_chain_ik(system, path)
    for method in ("zero_internal", "optimal"):
        res = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, method)
        _check_infeasible(res)
    # the same path done slowly is feasible: infeasibility came from the acceleration
    slow = closed_chain_ik(system, quintic_path(p0, r0, p0 + np.array([0.05, 0.0, 0.0]), r0, 5.0, 0.25))
    assert load_capacity(system, slow.t, slow.q, slow.dq, slow.ddq, "optimal").feasible


def _affine_case(rows):
    """Capacity from synthetic affine torques tau = a + m b on the paper's six joints, envelope [-1, 1]."""
    from coop_dynamics.load.capacity import _capacity_result, affine_bounds

    system = paper_system()
    a = np.zeros((2, 6))
    b = np.full((2, 6), 0.001)
    for (k, j), (ak, bk) in rows.items():
        a[k, j], b[k, j] = ak, bk
    ones = np.ones((2, 6))
    return _capacity_result(system, np.array([0.0, 0.1]), affine_bounds(a, b, -ones, ones), "optimal", "object", None)


def test_closed_form_logic_lower_and_upper_bounds():
    """The decision logic of the closed form on synthetic torques: lower bounds, upper bounds, flat samples."""
    # joint 0 needs m >= 10 (tau = -2 + 0.1 m >= -1) and allows m <= 30; the others allow m <= 1000
    res = _affine_case({(1, 0): (-2.0, 0.1)})
    assert res.feasible and res.capacity_kg == pytest.approx(30.0) and res.minimum_kg == pytest.approx(10.0)
    assert res.limiting_joint == "arm1_joint1" and res.limiting_time_s == 0.1 and res.limiting_bound == "max"
    # ... and joint 3 allows only m <= 5 < 10: no payload works
    res = _affine_case({(1, 0): (-2.0, 0.1), (0, 3): (0.0, 0.2)})
    assert not res.feasible and np.isnan(res.capacity_kg) and res.reason
    # a decreasing torque bounds m from the min side: tau = 0.5 - 0.05 m >= -1 -> m <= 30
    res = _affine_case({(0, 2): (0.5, -0.05)})
    assert (
        res.capacity_kg == pytest.approx(30.0) and res.limiting_bound == "min" and res.limiting_joint == "arm1_joint3"
    )
    # a sample outside its envelope whatever the payload
    res = _affine_case({(1, 4): (1.5, 0.0)})
    assert not res.feasible and "arm2_joint2" in res.reason and res.limiting_time_s == 0.1
