"""The scalar per-sample planar path equals the vectorised modules (same equations)."""
from pathlib import Path

import numpy as np
import pytest

from coop_dynamics.closed_chain import chain_terms, forward_dynamics, project_velocity
from coop_dynamics.control import Controller, control_step, joint_accelerations
from coop_dynamics.distribution import inverse_dynamics
from coop_dynamics.model import load_system
from coop_dynamics.planar_sample import PlanarSample, loop_violation_planar
from coop_dynamics.rotations import rpy_to_matrix

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.fixture(scope="module", params=["paper.yaml", "three_arm_planar.yaml"])
def system(request):
    return load_system(CONFIG / request.param)


def test_forward_dynamics_equal(system):
    ps = PlanarSample(system)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = system.initial_positions + rng.normal(size=system.dof) * 0.2
        dq, tau = rng.normal(size=system.dof), rng.normal(size=system.dof)
        ref = forward_dynamics(system, q, dq, tau)
        ddq, wrenches = ps.forward_dynamics(list(q), list(dq), list(tau))
        np.testing.assert_allclose(ddq, ref.ddq, atol=1e-10, rtol=1e-12)
        np.testing.assert_allclose(np.array(wrenches), ref.grasp_wrenches, atol=1e-10, rtol=1e-12)


@pytest.mark.parametrize("method", ["zero_internal", "optimal"])
def test_inverse_dynamics_equal(system, method):
    ps = PlanarSample(system)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = system.initial_positions + rng.normal(size=system.dof) * 0.2
        dq, ddq = rng.normal(size=system.dof), rng.normal(size=system.dof)
        weights = rng.uniform(0.2, 5.0, size=system.dof)
        # terms given: the vectorised modules (a bare single sample would take the scalar path itself)
        ref = inverse_dynamics(system, q, dq, ddq, method, weights, terms=chain_terms(system, q, dq))
        tau, forces, internal, y, acc = ps.inverse_dynamics(list(q), list(dq), list(ddq), method, weights)
        np.testing.assert_allclose(tau, ref.tau, atol=1e-10)
        np.testing.assert_allclose(np.array(forces), ref.grasp_wrenches, atol=1e-10)
        np.testing.assert_allclose(internal, ref.internal_wrench, atol=1e-10)
        np.testing.assert_allclose(y, ref.object_wrench, atol=1e-10)
        np.testing.assert_allclose(acc, ref.object_acceleration, atol=1e-10)


def test_joint_accelerations_and_control_equal(system):
    ps = PlanarSample(system)
    rng = np.random.default_rng(2)
    q = system.initial_positions
    dq = project_velocity(system, q, rng.normal(size=system.dof))
    a_obj = rng.normal(size=6)
    ref = joint_accelerations(system, chain_terms(system, q, dq), dq, a_obj)
    np.testing.assert_allclose(ps.joint_accelerations(ps.terms(list(q), list(dq)), list(dq), a_obj[[0, 1, 5]]), ref,
                               atol=1e-10)
    for method in ("zero_internal", "optimal"):
        ctl = Controller(system, method, kp=[50, 40, 0, 0, 0, 30], kd=[10, 12, 0, 0, 0, 9])
        args = (np.array([0.7, 0.9, 0.0]), rpy_to_matrix([0, 0, 0.1]), rng.normal(size=6), rng.normal(size=6))
        fast = ctl.step(q, dq, *args)
        slow = control_step(system, q, dq, *args, ctl.kp, ctl.kd, method, ctl.weights)
        np.testing.assert_allclose(fast.result.tau, slow.result.tau, atol=1e-9)
        np.testing.assert_allclose(fast.ddq, slow.ddq, atol=1e-9)
        np.testing.assert_allclose(fast.object.velocity, slow.object.velocity, atol=1e-12)
        np.testing.assert_allclose(fast.object.position, slow.object.position, atol=1e-12)
        np.testing.assert_allclose(fast.error[[0, 1, 5]], slow.error[[0, 1, 5]], atol=1e-12)


def test_loop_violation_detects_open_loop(system):
    ps = PlanarSample(system)
    q = system.initial_positions
    assert loop_violation_planar(ps, ps.terms(list(q), [0.0] * system.dof)) < 1e-9
    q_open = q.copy()
    q_open[0] += 1e-4
    assert loop_violation_planar(ps, ps.terms(list(q_open), [0.0] * system.dof)) > 1e-5
    dq = np.zeros(system.dof)
    dq[0] = 1e-3  # one arm moving alone breaks the velocity constraint
    assert loop_violation_planar(ps, ps.terms(list(q), list(dq))) > 1e-4


@pytest.mark.parametrize("method", ["zero_internal", "optimal"])
def test_single_sample_inverse_dynamics_takes_the_scalar_path_and_agrees(system, method):
    rng = np.random.default_rng(4)
    q = system.initial_positions + rng.normal(size=system.dof) * 0.1
    dq, ddq = rng.normal(size=system.dof), rng.normal(size=system.dof)
    fast = inverse_dynamics(system, q, dq, ddq, method)
    slow = inverse_dynamics(system, q, dq, ddq, method, terms=chain_terms(system, q, dq))
    np.testing.assert_allclose(fast.tau, slow.tau, atol=1e-10)
    np.testing.assert_allclose(fast.grasp_wrenches, slow.grasp_wrenches, atol=1e-10)
    heavy = system.with_object(system.obj.with_mass(50.0))  # the cached evaluator follows the object
    np.testing.assert_allclose(inverse_dynamics(heavy, q, dq, ddq, method).tau,
                               inverse_dynamics(heavy, q, dq, ddq, method, terms=chain_terms(heavy, q, dq)).tau,
                               atol=1e-9)


def test_spatial_system_has_no_scalar_path():
    assert PlanarSample.for_system(load_system(CONFIG / "spatial_box.yaml")) is None
