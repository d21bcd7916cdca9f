"""The compiled planar kernel (C extension) equals the Python path, and the integrator uses it.

The C code (coop_dynamics/_planar_kernel.c) is a second writing of the equations of
coop_dynamics.planar_sample; these tests hold its forward dynamics, grasp wrenches, RK4 step
and loop violation equal to the Python modules (and so, through their own tests, to the
general kernel and to Pinocchio) for two, three and four-joint arms, two and three arms.
The extension is optional in a build, but not in CI: there it must have been compiled.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from core_fixtures import paper_system, three_arm_dict, three_arm_system
from coop_dynamics import compiled_kernel
from coop_dynamics.closed_chain import forward_dynamics, project_velocity
from coop_dynamics.kinematics import loop_closure_error
from coop_dynamics.compiled_kernel import CompiledPlanar
from coop_dynamics.errors import SingularConfigurationError
from coop_dynamics.model import system_from_dict
from coop_dynamics.planar_sample import PlanarSample, loop_violation_planar
from coop_dynamics.simulation import Integrator, SimulationDiverged, simulate


def _in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def test_built_in_ci():
    """CI builds with a C compiler: a silently skipped extension would hide the fast path."""
    if not _in_ci():
        pytest.skip("only checked in CI (CI=true)")
    assert compiled_kernel._kernel is not None, "coop_dynamics._planar_kernel was not compiled"


needs_kernel = pytest.mark.skipif(compiled_kernel._kernel is None and not _in_ci(),
                                  reason="the C extension is not built here (no C compiler)")


def _four_link_pair():
    """Two planar 4R arms (redundant: 4 joints for 3 task coordinates) holding a plate."""
    d = three_arm_dict()
    d["arms"] = d["arms"][:2]
    for arm in d["arms"]:
        arm["links"] = [{"length": length, "box": [length, 0.04, 0.04]} for length in (0.4, 0.35, 0.3, 0.08)]
        arm["motors"] = arm["motors"] + [arm["motors"][0]]
        arm["initial_positions_deg"] = arm["initial_positions_deg"] + [10.0]
        arm["constant_torques"] = arm["constant_torques"] + [0.0]
    return system_from_dict(d)


def _two_link_pair():
    """Two planar 2R arms: the object's rotation is then fixed by the grasps (Schur complement 3x3, blocks 2x2)."""
    d = three_arm_dict()
    d["arms"] = d["arms"][:2]
    for arm in d["arms"]:
        arm["links"] = [{"length": length, "box": [length, 0.04, 0.04]} for length in (0.5, 0.45)]
        arm["motors"] = arm["motors"][:2]
        arm["initial_positions_deg"] = arm["initial_positions_deg"][:2]
        arm["constant_torques"] = arm["constant_torques"][:2]
    return system_from_dict(d)


SYSTEMS = {"paper": paper_system, "three_arms": three_arm_system, "four_link_pair": _four_link_pair}


@pytest.fixture(scope="module", params=sorted(SYSTEMS))
def system(request):
    return SYSTEMS[request.param]()


def _states(system, seed, count=5):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = system.initial_positions + rng.normal(size=system.dof) * 0.2
        yield q, rng.normal(size=system.dof), rng.normal(size=system.dof) * 3.0


@needs_kernel
def test_forward_dynamics_equals_python_and_general(system):
    ck = CompiledPlanar(system)
    ps = PlanarSample(system)
    for q, dq, tau in _states(system, 0):
        ddq, wr = ck.forward_dynamics(q, dq, tau)
        ddq_py, wr_py = ps.forward_dynamics(list(q), list(dq), list(tau))
        ref = forward_dynamics(system, q, dq, tau)  # the general kernel (spatial formulas)
        scale = max(1.0, float(np.max(np.abs(ref.ddq))))
        np.testing.assert_allclose(ddq, ddq_py, atol=1e-10 * scale, rtol=0)  # adjugate vs elimination: ~1e-12
        np.testing.assert_allclose(ddq, ref.ddq, atol=1e-10 * scale, rtol=0)
        np.testing.assert_allclose(wr, np.array(wr_py), atol=1e-11 * max(1.0, np.max(np.abs(wr))), rtol=0)
        np.testing.assert_allclose(wr, ref.grasp_wrenches, atol=1e-9 * max(1.0, np.max(np.abs(wr))), rtol=0)


@needs_kernel
def test_rk4_step_equals_python_step(system, monkeypatch):
    """One compiled step against the Python Integrator's step from the same state (and its violation)."""
    ck = CompiledPlanar(system)
    ps = PlanarSample(system)
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    for q, dq, tau in _states(system, 1, 3):
        q0 = system.initial_positions
        dq0 = project_velocity(system, q0, dq)
        py = Integrator(system, q0, dq0, 1e-3, project=False)
        assert not py.compiled
        qc, dqc = py.q.copy(), py.dq.copy()
        q1, dq1, viol = ck.rk4_step(qc, dqc, tau, 1e-3)
        py.step(tau)
        np.testing.assert_allclose(q1, py.q, atol=1e-14, rtol=0)
        np.testing.assert_allclose(dq1, py.dq, atol=1e-12, rtol=0)
        assert viol == pytest.approx(loop_violation_planar(ps, ps.terms(list(q1), list(dq1))), abs=1e-15)
        # an off-manifold state is reported as such
        assert ck.loop_violation(q, dq) == pytest.approx(loop_violation_planar(ps, ps.terms(list(q), list(dq))),
                                                         abs=1e-15)
        assert ck.loop_violation(q, dq) > 1e-3


@needs_kernel
def test_integrator_uses_kernel_and_matches_python_run(monkeypatch):
    """A 0.5 s closed-chain run: compiled and Python integrators agree, the loop stays closed."""
    system = paper_system()
    fast = simulate(system, duration=0.5, dt=1e-3)
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    slow = simulate(system, duration=0.5, dt=1e-3)
    monkeypatch.delenv("COOP_DYNAMICS_PURE_PYTHON")
    assert Integrator(system, system.initial_positions, system.initial_velocities, 1e-3).compiled
    np.testing.assert_allclose(fast.q, slow.q, atol=1e-12, rtol=0)
    np.testing.assert_allclose(fast.dq, slow.dq, atol=1e-10, rtol=0)
    np.testing.assert_allclose(fast.ddq, slow.ddq, atol=1e-9, rtol=0)
    np.testing.assert_allclose(fast.grasp_wrenches, slow.grasp_wrenches, atol=1e-8, rtol=0)
    assert max(loop_closure_error(system, q) for q in fast.q[::50]) < 1e-10
    assert np.max(np.abs(fast.q[-1] - fast.q[0])) > 0.02  # it moved (0.027 rad)


@needs_kernel
def test_general_solver_sizes():
    """Blocks of 2 and 4 joints exercise the Gaussian elimination (the Python path uses an adjugate for 3)."""
    for system in (_two_link_pair(), _four_link_pair()):
        ck, ps = CompiledPlanar(system), PlanarSample(system)
        q, dq = system.initial_positions, project_velocity(system, system.initial_positions,
                                                           np.linspace(-1, 1, system.dof))
        tau = np.linspace(0.5, -0.5, system.dof)
        np.testing.assert_allclose(ck.forward_dynamics(q, dq, tau)[0],
                                   ps.forward_dynamics(list(q), list(dq), list(tau))[0], atol=1e-11, rtol=0)


@needs_kernel
def test_payload_change_follows_python():
    system = paper_system()
    ck, ps = CompiledPlanar(system), PlanarSample(system)
    ck.set_object(7.5, 0.3)
    ps.set_object(7.5, 0.3)
    q, dq, tau = next(_states(system, 4))
    np.testing.assert_allclose(ck.forward_dynamics(q, dq, tau)[0], ps.forward_dynamics(list(q), list(dq), list(tau))[0],
                               atol=1e-10, rtol=0)
    assert not np.allclose(ck.forward_dynamics(q, dq, tau)[0], CompiledPlanar(system).forward_dynamics(q, dq, tau)[0])


@needs_kernel
def test_errors_are_named():
    system = paper_system()
    ck = CompiledPlanar(system)
    q, dq, tau = next(_states(system, 5))
    with pytest.raises(ValueError, match="q: expected 6 values"):
        ck.forward_dynamics(q[:5], dq, tau)
    with pytest.raises(ValueError, match="bad sizes"):
        compiled_kernel._kernel.forward_dynamics(ck.consts[:-1], q, dq, tau, np.empty(6), np.empty((2, 3)))
    with pytest.raises(TypeError, match="float64"):
        compiled_kernel._kernel.rk4_step(ck.consts, q.astype(np.float32), dq, tau, 1e-3, np.empty(6), np.empty(6))
    with pytest.raises(FloatingPointError):
        ck.rk4_step(q, dq, np.full(6, np.inf), 1e-3)
    massless = CompiledPlanar(system)
    arm = 6  # arm 1's block starts after the header
    n = 3
    massless.consts[arm + 9 + 6 * n: arm + 9 + 7 * n] = 0.0      # link masses of arm 1
    massless.consts[arm + 9 + 7 * n: arm + 9 + 7 * n + n * n] = 0.0  # and their inertia
    massless.set_object(0.0, 0.0)
    with pytest.raises(SingularConfigurationError, match="merged inertia"):
        massless.forward_dynamics(q, dq, tau)


@needs_kernel
def test_integrator_divergence_is_simulation_diverged():
    system = paper_system()
    integ = Integrator(system, system.initial_positions, system.initial_velocities, 1e-3)
    assert integ.compiled
    with pytest.raises(SimulationDiverged, match="non-finite"):
        integ.step(np.full(system.dof, 1e308))


# ---------------------------------------------------------------- the id_node's control step

@needs_kernel
@pytest.mark.parametrize("method", ["zero_internal", "optimal"])
def test_control_step_equals_python(method):
    from coop_dynamics.control import Controller
    from coop_dynamics.kinematics import object_pose

    for system in (paper_system(), three_arm_system()):
        rng = np.random.default_rng(8)
        ctl = Controller(system, method, weights=rng.uniform(0.3, 3.0, system.dof), kp=rng.uniform(0, 200, 6),
                         kd=rng.uniform(0, 40, 6))
        assert ctl._compiled is not None
        for _ in range(4):
            q = system.initial_positions
            dq = project_velocity(system, q, rng.normal(size=system.dof))
            p, rot = object_pose(system, q)
            yaw = 0.3 * rng.normal()
            rot_ref = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]) @ rot
            args = (q, dq, p + 0.02 * rng.normal(size=3), rot_ref, rng.normal(size=6), rng.normal(size=6))
            got, ref = ctl.step(*args), ctl._step_planar(*args)
            scale = max(1.0, float(np.max(np.abs(ref.result.tau))))
            for a, b in ((got.result.tau, ref.result.tau), (got.result.grasp_wrenches, ref.result.grasp_wrenches),
                         (got.result.internal_wrench, ref.result.internal_wrench),
                         (got.result.object_wrench, ref.result.object_wrench),
                         (got.result.object_acceleration, ref.result.object_acceleration), (got.ddq, ref.ddq),
                         (got.object_acceleration, ref.object_acceleration), (got.error, ref.error),
                         (got.object.position, ref.object.position), (got.object.rotation, ref.object.rotation),
                         (got.object.velocity, ref.object.velocity)):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-11 * scale)
            assert got.jacobian_condition == pytest.approx(ref.jacobian_condition, rel=1e-12)
            if method == "zero_internal":
                assert np.max(np.abs(got.result.internal_wrench)) < 1e-9 * scale


@needs_kernel
def test_condition_number_equals_numpy():
    ck = CompiledPlanar(paper_system())
    rng = np.random.default_rng(9)
    for target in (1.0, 10.0, 1e4, 1e8, 1e12):
        u, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        v, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        a = u @ np.diag([1.0, np.sqrt(target), target]) @ v.T
        assert ck.condition_number(a) == pytest.approx(np.linalg.cond(a), rel=1e-12 * max(1.0, target) + 1e-13)
    assert ck.condition_number(np.diag([1.0, 2.0, 0.0])) == np.inf


@needs_kernel
def test_control_step_singular_jacobian_is_refused():
    from coop_dynamics.control import Controller
    from coop_dynamics.kinematics import object_pose

    system = paper_system()
    q = system.initial_positions.copy()
    q[1] = 0.0  # arm1 elbow straight (sigma z x along the same line): its position Jacobian loses rank
    q[2] = 0.0
    p, rot = object_pose(system, system.initial_positions)
    ctl = Controller(system, "zero_internal", max_condition=1e6)
    with pytest.raises(SingularConfigurationError) as info:
        ctl.step(q, np.zeros(6), p, rot, np.zeros(6), np.zeros(6))
    with pytest.raises(SingularConfigurationError) as info_py:
        ctl._step_planar(q, np.zeros(6), p, rot, np.zeros(6), np.zeros(6))
    assert info.value.what == info_py.value.what == "J[arm1]"


def test_controller_without_kernel_for_four_joint_arms():
    """The compiled control step covers three-joint arms; others take the Python path (same results)."""
    from coop_dynamics.control import Controller

    assert Controller(_four_link_pair())._compiled is None


# ---------------------------------------------------------------- bounded distribution, one sample

@needs_kernel
def test_inverse_dynamics_parts_equal_general():
    """tau0, grasp wrenches, G = J^T V and V of the kernel against the general modules."""
    from coop_dynamics.closed_chain import chain_terms
    from coop_dynamics.distribution import internal_wrench_map, inverse_dynamics
    from coop_dynamics.kinematics import grasp_null_space

    for system in (paper_system(), three_arm_system()):
        ck = CompiledPlanar(system)
        for q, dq, ddq in _states(system, 11, 3):
            terms = chain_terms(system, q, dq)
            ref = inverse_dynamics(system, q, dq, ddq, "zero_internal", terms=terms)
            tau0, f0, g, v, y, acc = ck.inverse_dynamics_parts(q, dq, ddq)
            scale = max(1.0, float(np.max(np.abs(ref.tau))))
            np.testing.assert_allclose(tau0, ref.tau, rtol=0, atol=1e-11 * scale)
            np.testing.assert_allclose(f0, ref.grasp_wrenches, rtol=0, atol=1e-11 * scale)
            np.testing.assert_allclose(y, ref.object_wrench, rtol=0, atol=1e-11 * scale)
            np.testing.assert_allclose(acc, ref.object_acceleration, rtol=0, atol=1e-11 * scale)
            np.testing.assert_allclose(g, internal_wrench_map(system, terms), rtol=0, atol=1e-12)
            np.testing.assert_allclose(v, grasp_null_space(system, terms.s), rtol=0, atol=1e-12)
            # a unit internal wrench through V is internal: it sums to zero on the object
            from coop_dynamics.kinematics import grasp_matrix
            w_all = grasp_matrix(system, terms.s)
            assert np.max(np.abs(w_all @ v)) < 1e-12


@needs_kernel
@pytest.mark.parametrize("bounds", [(0.5, 0.1, True), (None, None, True), (0.0, 0.0, True), (2.0, None, False)])
def test_bounded_single_sample_equals_batch(bounds):
    from coop_dynamics.bounded import bounded_distribution
    from coop_dynamics.closed_chain import chain_terms

    fb, mb, env = bounds
    for system in (paper_system(), three_arm_system()):
        run = simulate(system, duration=0.3, dt=1e-3)
        for i in range(0, len(run.q), 60):
            fast = bounded_distribution(system, run.q[i], run.dq[i], run.ddq[i], force_bound=fb, moment_bound=mb,
                                        envelope=env)
            batch = bounded_distribution(system, run.q[i], run.dq[i], run.ddq[i], force_bound=fb, moment_bound=mb,
                                         envelope=env, terms=chain_terms(system, run.q[i:i + 1], run.dq[i:i + 1]))
            assert fast.feasible[0] == batch.feasible[0]
            for a, b in ((fast.tau, batch.tau), (fast.grasp_wrenches, batch.grasp_wrenches),
                         (fast.internal_wrench, batch.internal_wrench), (fast.object_wrench, batch.object_wrench),
                         (fast.object_acceleration, batch.object_acceleration)):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
