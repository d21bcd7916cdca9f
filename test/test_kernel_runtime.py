"""The compiled closed-chain kernel's integration and runtime equal the numpy reference: one RK4 step, the plant's
step (RK4, projection, object state), the integrator's fallbacks and reuse, a whole simulation, condition numbers
(warm-started too), batches cut across threads, workspaces independent across threads (the model/data split), one
model per system. The dynamics, distribution, capacity and control outputs: test_kernel.py; the systems:
kernel_fixtures.py. The extension is optional in a build, but not in CI: there it must be compiled.
"""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest
from core_fixtures import paper_system, spatial_pair_system, three_arm_system
from kernel_fixtures import SYSTEMS, _close, _reference, _states, kernel_system

from coop_dynamics.control.controller import Controller
from coop_dynamics.dynamics import kernel, kernel_batches
from coop_dynamics.dynamics.closed_chain import chain_terms
from coop_dynamics.dynamics.simulation import Integrator, simulate
from coop_dynamics.errors import SingularConfigurationError
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.kinematics import loop_closure_error, object_pose

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
pytestmark = pytest.mark.skipif(kernel._ck is None and not IN_CI, reason="the C extension is not built here")


@pytest.fixture(params=sorted(SYSTEMS))
def system(request):
    return kernel_system(request.param)


def test_rk4_step_equals_reference_step(system, monkeypatch):
    """One compiled RK4 step against the numpy Integrator's step from the same state, and the violation."""
    ws = kernel.workspace_for(system)
    with monkeypatch.context() as m:
        _reference(m)
        for _q, dq, _, tau in _states(system, 9, 2):
            q0 = system.initial_positions
            py = Integrator(system, q0, dq * 0.3, 1e-3, project=False)
            assert not py.compiled
            qc, dqc = py.q.copy(), py.dq.copy()
            py.step(tau)
            q1, dq1, viol = ws.rk4_step(qc, dqc, tau, 1e-3)
            _close(q1, py.q, 1e-14, "q")
            _close(dq1, py.dq, 1e-12, "dq")
            assert viol == pytest.approx(py._violation(chain_terms(system, q1, dq1)), rel=1e-9, abs=1e-15)
    # an open loop is seen as one, the same as kinematics.loop_closure_error
    q_open = system.initial_positions + 0.01
    assert ws.loop_error(q_open) == pytest.approx(loop_closure_error(system, q_open), rel=1e-12)
    assert ws.loop_error(system.initial_positions) < 1e-9


def test_plant_step_is_rk4_then_projection_then_object_state(system):
    """The plant's one-call step: bit-identical to rk4_step, then project when the violation exceeds the trigger,
    then object_state and the largest |dq| of the new state; never projects with an infinite trigger; reports -1
    (and leaves the RK4 state) when Gauss-Newton cannot close the loop to the tolerance asked."""
    ws = kernel.workspace_for(system)
    for _q, dq, _, tau in _states(system, 10, 2):
        q0 = system.initial_positions
        q1, dq1, viol = ws.rk4_step(q0, dq * 0.3, tau, 1e-3)
        qp, dqp = ws.project(q1, dq1)
        for trigger, want_q, want_dq, flag in ((0.0, qp, dqp, 1.0), (np.inf, q1, dq1, 0.0)):
            qs, dqs, info = ws.plant_step(q0, dq * 0.3, tau, 1e-3, trigger)
            assert np.array_equal(qs, want_q) and np.array_equal(dqs, want_dq)
            assert info[0] == viol and info[1] == flag and info[2] == np.max(np.abs(want_dq))
            pos, rot, twist = ws.object_state(want_q, want_dq)
            assert np.array_equal(info[3:6], pos) and np.array_equal(info[6:15], rot.ravel())
            assert np.array_equal(info[15:21], twist)


def test_integrator_falls_back_to_numpy_when_the_compiled_projection_does_not_close(monkeypatch):
    """plant_step's -1 (Gauss-Newton did not close the loop in C): the Integrator projects with the reference."""
    system = paper_system()
    integ = Integrator(system, system.initial_positions, system.initial_velocities, 1e-3)
    ws = integ.kernel
    real = ws.plant_step

    def not_closed(q, dq, tau, h, trigger, tolerance=1e-12):
        q1, dq1, info = real(q, dq, tau, h, np.inf)
        q1 = q1 + 1e-6  # off the manifold, as an unconverged projection would leave it
        info[1] = -1.0
        return q1, dq1, info

    monkeypatch.setattr(ws, "plant_step", not_closed)
    integ.step(system.constant_torques)
    assert integ.projections == 1 and loop_closure_error(system, integ.q) < 1e-10
    assert integ.max_speed() == np.max(np.abs(integ.dq))


def test_integrator_reuses_the_steps_rates_and_object_state(monkeypatch):
    """Integrator.max_speed / object_state after a compiled step are the step's, and equal to recomputing them;
    after the state is replaced, they are recomputed (never a stale value)."""
    system = kernel_system("two_pandas")
    integ = Integrator(system, system.initial_positions, system.initial_velocities, 1e-3)
    for _ in range(30):
        integ.step(system.constant_torques)
    pos, rot, twist = integ.object_state()
    p_ref, r_ref, t_ref = integ.kernel.object_state(integ.q, integ.dq)
    assert np.array_equal(pos, p_ref) and np.array_equal(rot, r_ref) and np.array_equal(twist, t_ref)
    assert integ.max_speed() == np.max(np.abs(integ.dq)) > 0
    integ.dq = integ.dq * 2.0  # replaced from outside: recomputed
    assert integ.max_speed() == np.max(np.abs(integ.dq))
    assert np.array_equal(integ.object_state()[2], integ.kernel.object_state(integ.q, integ.dq)[2])
    with monkeypatch.context() as m:  # the numpy reference: no kernel, no object state, the same largest rate
        _reference(m)
        py = Integrator(system, system.initial_positions, system.initial_velocities, 1e-3)
        py.step(system.constant_torques)
        assert py.object_state() is None and py.max_speed() == np.max(np.abs(py.dq))


def test_simulation_equals_reference_run(monkeypatch):
    """A 0.3 s run of the paper's team and of two spatial arms: compiled and reference integrators agree."""
    for system in (paper_system(), spatial_pair_system()):
        fast = simulate(system, duration=0.3, dt=1e-3)
        with monkeypatch.context() as m:
            _reference(m)
            slow = simulate(system, duration=0.3, dt=1e-3)
        np.testing.assert_allclose(fast.q, slow.q, atol=1e-11, rtol=0)
        np.testing.assert_allclose(fast.dq, slow.dq, atol=1e-9, rtol=0)
        assert max(loop_closure_error(system, q) for q in fast.q[::50]) < 1e-10
        assert np.max(np.abs(fast.q[-1] - fast.q[0])) > 1e-3  # it moved


def test_condition_number_equals_numpy():
    rng = np.random.default_rng(9)
    for rows, cols in ((3, 3), (6, 6), (6, 7), (3, 4), (6, 4), (3, 2)):
        for target in (1.0, 10.0, 1e4, 1e8):
            k = min(rows, cols)
            u, _ = np.linalg.qr(rng.normal(size=(rows, rows)))
            v, _ = np.linalg.qr(rng.normal(size=(cols, cols)))
            s = np.zeros((rows, cols))
            s[range(k), range(k)] = np.geomspace(1.0, target, k)
            a = u @ s @ v.T
            got = kernel._ck.condition_number(np.ascontiguousarray(a), rows, cols)
            assert got == pytest.approx(np.linalg.cond(a), rel=1e-9 * max(1.0, target))
    assert kernel._ck.condition_number(np.diag([1.0, 2.0, 0.0]).ravel(), 3, 3) == np.inf


def test_warm_started_condition_numbers_equal_numpy_along_a_motion():
    """The control step's Jacobian SVD starts from the last call's singular vectors: along a motion, after a
    jump across the workspace and after a singular state, every condition number equals numpy's and every
    torque a cold controller's (a new one per sample)."""
    for system in (SYSTEMS["two_pandas"](), paper_system()):
        warm = Controller(system, "optimal", kp=50.0, kd=10.0, max_condition=1e6)
        rng = np.random.default_rng(12)
        q0 = system.initial_positions
        states = [q0 + 1e-3 * k * np.sin(np.arange(system.dof) + k) for k in range(12)]
        states.append(q0 + rng.normal(size=system.dof) * 0.3)  # a jump: the warm start is far off
        singular = q0.copy()
        singular[: system.arms[0].dof] = 0.0  # arm1 stretched out straight: its Jacobian loses rank
        states += [singular, q0, q0 + 1e-3]
        conds = []
        for q in states:
            dq = rng.normal(size=system.dof) * 0.1
            p, rot = object_pose(system, q)
            args = (q, dq, p, rot, np.zeros(6), np.zeros(6))
            cold = Controller(system, "optimal", kp=50.0, kd=10.0, max_condition=1e6)
            jac = [chain_terms(system, q, dq).jacobians[k] for k in range(len(system.arms))]
            expected = max(float(np.linalg.cond(j)) for j in jac)
            if expected >= 1e6:
                with pytest.raises(SingularConfigurationError):
                    warm.step(*args)
                continue
            got, ref = warm.step(*args), cold.step(*args)
            assert got.jacobian_condition == pytest.approx(expected, rel=1e-9)
            assert got.jacobian_condition == pytest.approx(ref.jacobian_condition, rel=1e-12)
            _close(got.result.tau, ref.result.tau, 1e-12, "tau")
            conds.append(got.jacobian_condition)
        assert len(conds) == len(states) - 1 and len(set(conds)) > 5  # the singular state refused, the rest moved


def test_batches_in_threads_equal_one_thread(monkeypatch):
    """A trajectory cut into chunks for several threads gives exactly the one-thread result, and a
    non-finite sample fails the same way."""
    system = SYSTEMS["two_pandas"]()
    rng = np.random.default_rng(21)
    t = 700
    q = system.initial_positions + 0.02 * rng.normal(size=(t, system.dof))
    dq, ddq = rng.normal(size=(t, system.dof)), rng.normal(size=(t, system.dof))
    ws = kernel.workspace_for(system)
    payloads = np.stack([kernel.pack_payload(system.obj.with_mass(m)) for m in (0.5, 2.0)])
    results = {}
    for threads in ("1", "3"):
        monkeypatch.setenv("COOP_DYNAMICS_THREADS", threads)
        assert kernel_batches.batch_threads() == int(threads)
        results[threads] = [
            ws.inverse_dynamics_raw(q, dq, ddq, meth, np.ones(system.dof), payloads)
            for meth in ("zero_internal", "optimal")
        ]
    for a, b in zip(results["1"], results["3"]):
        assert np.array_equal(a, b)
    ref = inverse_dynamics(system, q[::97], dq[::97], ddq[::97], "optimal")  # the kernel's one-sample path
    _close(
        results["3"][1][::97, 0, : system.dof],
        inverse_dynamics(system.with_object(system.obj.with_mass(0.5)), q[::97], dq[::97], ddq[::97], "optimal").tau,
        1e-12,
        "tau, payload 0.5 kg",
    )
    assert ref.tau.shape == (len(q[::97]), system.dof)
    bad = ddq.copy()
    bad[650, 3] = np.nan
    with pytest.raises(FloatingPointError):
        ws.inverse_dynamics_raw(q, dq, bad, "optimal", np.ones(system.dof))
    monkeypatch.setenv("COOP_DYNAMICS_THREADS", "two")
    with pytest.raises(ValueError, match="COOP_DYNAMICS_THREADS"):
        kernel_batches.batch_threads()


def test_workspaces_are_independent_across_threads():
    """Pinocchio's model/data split: two threads with payloads 18.84 kg and 50 kg give exactly the serial results."""
    system = paper_system()
    run = simulate(system, duration=0.2, dt=1e-3)
    payloads = (system.obj.with_mass(18.84), system.obj.with_mass(50.0))
    serial = []
    for obj in payloads:
        ws = kernel.workspace_for(system, obj)
        serial.append(
            [
                ws.inverse_dynamics(q, dq, ddq, "optimal", np.ones(system.dof))[0]
                for q, dq, ddq in zip(run.q, run.dq, run.ddq)
            ]
        )
    assert not np.allclose(serial[0], serial[1])
    results: list = [None, None]
    barrier = threading.Barrier(2)

    def work(i):
        ws = kernel.workspace_for(system, payloads[i])
        barrier.wait()
        out = []
        for _ in range(5):
            out = [
                ws.inverse_dynamics(q, dq, ddq, "optimal", np.ones(system.dof))[0]
                for q, dq, ddq in zip(run.q, run.dq, run.ddq)
            ]
        results[i] = out

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(2):
        assert np.array_equal(np.array(results[i]), np.array(serial[i]))


def test_one_model_per_system_and_the_fallback(monkeypatch):
    system = three_arm_system()
    assert kernel.model_for(system) is kernel.model_for(system)  # kept on the system, built once
    assert not kernel.model_for(system).consts.flags.writeable
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    assert kernel.model_for(system) is None and not Controller(system).compiled
