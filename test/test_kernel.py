"""The compiled closed-chain kernel (coop_dynamics/dynamics/_chain_kernel.c, csrc/) equals the numpy reference.

The C code is a second writing of the equations of gibbs_appell, kinematics, object_dynamics,
closed_chain, distribution, bounded and control; these tests hold every output of it equal to
those modules (and so, through their own tests, to Pinocchio and MuJoCo) to ~1e-12 on planar,
spatial, three-arm, redundant (4R planar, 7R spatial), under-actuated (2R planar) and URDF
systems (a 6R URDF arm pair, two Franka Pandas, two UR5s), and check the model/data split: two threads with different payloads give exactly the
serial results. The extension is optional in a build, but not in CI: there it must be compiled.
"""
from __future__ import annotations

import dataclasses
import os
import threading

import numpy as np
import pytest

from core_fixtures import (REPO_ROOT, gravity_plane_system, paper_system, spatial_pair_dict, spatial_pair_system,
                           three_arm_dict, three_arm_system)
from coop_dynamics.dynamics import kernel, kernel_batches
from coop_dynamics.dynamics.closed_chain import chain_terms, forward_dynamics, project_velocity
from coop_dynamics.control.controller import Controller, control_step
from coop_dynamics.load.distribution import internal_wrench_map
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.errors import SingularConfigurationError
from coop_dynamics.dynamics.gibbs_appell import arm_dynamics
from coop_dynamics.model.kinematics import grasp_matrix, grasp_null_space, loop_closure_error, object_pose
from coop_dynamics.model.config import load_system, system_from_dict
from coop_dynamics.model.rotations import rotation_exp
from coop_dynamics.dynamics.simulation import Integrator, SimulationDiverged, simulate

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def test_built():
    """A silently skipped extension would hide the fast path: CI must have compiled it."""
    if kernel._ck is None and not IN_CI:
        pytest.skip("the C extension is not built here (no C compiler)")
    assert kernel._ck is not None, "coop_dynamics._chain_kernel was not compiled"


pytestmark = pytest.mark.skipif(kernel._ck is None and not IN_CI, reason="the C extension is not built here")


def _planar_pair(lengths):
    d = three_arm_dict()
    d["arms"] = d["arms"][:2]
    n = len(lengths)
    for arm in d["arms"]:
        arm["links"] = [{"length": length, "box": [length, 0.04, 0.04]} for length in lengths]
        arm["motors"] = (arm["motors"] * 2)[:n]
        arm["initial_positions_deg"] = (arm["initial_positions_deg"] + [10.0])[:n]
        arm["constant_torques"] = (arm["constant_torques"] + [0.0])[:n]
    return system_from_dict(d)


def _spatial_7r_pair():
    """Two random spatial 7R arms (redundant: 7 joints for 6 task coordinates)."""
    d = spatial_pair_dict(seed=5)
    rng = np.random.default_rng(3)
    for arm in d["arms"]:
        last = dict(arm["links"][-1])
        axis = rng.normal(size=3)
        last["axis"] = [float(x) for x in axis / np.linalg.norm(axis)]
        arm["links"] = arm["links"] + [last]
        arm["motors"] = arm["motors"] + [arm["motors"][-1]]
        arm["initial_positions"] = arm["initial_positions"] + [0.3]
        arm["constant_torques"] = arm["constant_torques"] + [0.0]
    return system_from_dict(d)


SYSTEMS = {
    "paper": paper_system,
    "gravity_plane": gravity_plane_system,
    "three_arms": three_arm_system,
    "planar_4r": lambda: _planar_pair((0.4, 0.35, 0.3, 0.08)),
    "planar_2r": lambda: _planar_pair((0.5, 0.45)),
    "spatial_pair": spatial_pair_system,
    "spatial_7r": _spatial_7r_pair,
    "spatial_box": lambda: load_system(REPO_ROOT / "config" / "spatial_box.yaml"),
    "urdf_two_arms": lambda: load_system(REPO_ROOT / "config" / "urdf_two_arms.yaml"),
    "two_pandas": lambda: load_system(REPO_ROOT / "config" / "two_pandas.yaml"),
    "two_ur5": lambda: load_system(REPO_ROOT / "config" / "two_ur5.yaml"),
}
_CACHE: dict = {}


@pytest.fixture(params=sorted(SYSTEMS))
def system(request):
    if request.param not in _CACHE:
        _CACHE[request.param] = SYSTEMS[request.param]()
    return _CACHE[request.param]


def _states(system, seed, count=3):
    """States near the initial one (rates consistent with the grasps), random accelerations and torques."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = system.initial_positions + rng.normal(size=system.dof) * 0.05
        dq = rng.normal(size=system.dof)
        yield q, dq, rng.normal(size=system.dof) * 3.0, rng.normal(size=system.dof)


def _close(a, b, tol, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    err = float(np.max(np.abs(a - b))) if b.size else 0.0
    assert a.shape == b.shape, f"{what}: shape {a.shape} vs {b.shape}"
    assert err <= tol * scale, f"{what}: {err:.3g} > {tol:g} x {scale:.3g}"


def _reference(monkeypatch):
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    assert kernel.model_for(paper_system()) is None


def test_arm_terms_equal_gibbs_appell(system):
    """FK, Jacobian, J-dot q-dot, I_m, Re_m of every arm (the O(n) / O(n^2) recursions vs the einsum reference)."""
    ws = kernel.workspace_for(system)
    for q, dq, _, _ in _states(system, 1):
        for k, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
            ref = arm_dynamics(arm, q[sl], dq[sl], system.gravity)
            got = ws.arm_terms(k, q[sl], dq[sl])
            _close(got["inertia"], ref.inertia, 1e-13, "I_m")
            _close(got["remaining"], ref.remaining, 1e-13, "Re_m")
            _close(got["jacobian"], ref.jacobian, 1e-14, "J")
            _close(got["jdot_qdot"], ref.jdot_qdot, 1e-13, "Jdot qdot")
            _close(got["ee_position"], ref.frames.ee_position, 1e-14, "p_e")
            _close(got["ee_rotation"], ref.frames.ee_rotation, 1e-14, "R_e")
            _close(got["ee_velocity"], ref.ee_velocity, 1e-14, "twist")


def test_forward_dynamics_equals_reference(system):
    ws = kernel.workspace_for(system)
    for q, dq, _, tau in _states(system, 2):
        dq = project_velocity(system, q, dq)
        ref = forward_dynamics(system, q, dq, tau, chain_terms(system, q, dq))
        ddq, wr = ws.forward_dynamics(q, dq, tau)
        _close(ddq, ref.ddq, 1e-12, "ddq")
        _close(wr, ref.grasp_wrenches, 1e-12, "grasp wrenches")


@pytest.mark.parametrize("method", ["zero_internal", "optimal", "zero_internal_inertial"])
def test_inverse_dynamics_equals_reference(system, method):
    """One sample and a batch through the kernel, against the reference with explicit chain terms."""
    ws = kernel.workspace_for(system)
    rng = np.random.default_rng(3)
    w = rng.uniform(0.3, 3.0, system.dof)
    states = list(_states(system, 4, 4))
    q, dq, ddq = (np.array([s[i] for s in states]) for i in range(3))
    ref = inverse_dynamics(system, q, dq, ddq, method, w, terms=chain_terms(system, q, dq))
    batch = ws.inverse_dynamics(q, dq, ddq, method, w)
    for got, want, what in zip(batch, (ref.tau, ref.grasp_wrenches, ref.internal_wrench, ref.object_wrench,
                                       ref.object_acceleration), ("tau", "F", "F_I", "Y", "acc")):
        _close(got, want, 1e-12, what)
    single = inverse_dynamics(system, q[1], dq[1], ddq[1], method, w)  # the public function takes the kernel
    _close(single.tau, ref.tau[1], 1e-12, "tau (one sample)")
    _close(single.internal_wrench, ref.internal_wrench[1], 1e-12, "F_I (one sample)")


def test_inverse_dynamics_parts_equal_reference(system):
    """tau_0, f_0, G = J^T V, V, Y and the object's acceleration (what the bounded QP is built on)."""
    ws = kernel.workspace_for(system)
    for q, dq, ddq, _ in _states(system, 5, 2):
        terms = chain_terms(system, q, dq)
        ref = inverse_dynamics(system, q, dq, ddq, "zero_internal", terms=terms)
        tau0, f0, g, v, y, acc = ws.id_parts(q, dq, ddq)
        _close(tau0, ref.tau, 1e-12, "tau_0")
        _close(f0, ref.grasp_wrenches.reshape(-1), 1e-12, "f_0")
        _close(g, internal_wrench_map(system, terms), 1e-13, "G")
        _close(v, grasp_null_space(system, terms.s), 1e-14, "V")
        _close(y, ref.object_wrench, 1e-12, "Y")
        _close(acc, ref.object_acceleration, 1e-12, "acc")
        assert np.max(np.abs(grasp_matrix(system, terms.s) @ v)) < 1e-13  # W V = 0: internal


def test_capacity_terms_equal_reference(system, monkeypatch):
    """The closed-form DLCC's affine payload terms from the kernel (two payloads per sample) and the reference."""
    from coop_dynamics.load.capacity import payload_torque_terms

    states = list(_states(system, 6, 3))
    q, dq, ddq = (np.array([s[i] for s in states]) for i in range(3))
    for method in ("zero_internal", "optimal", "zero_internal_inertial"):
        for payload in ("object", "point") if method != "zero_internal_inertial" else ("object",):
            a, b = payload_torque_terms(system, q, dq, ddq, method, None, payload)
            with monkeypatch.context() as m:
                _reference(m)
                a_ref, b_ref = payload_torque_terms(system, q, dq, ddq, method, None, payload)
            _close(a, a_ref, 1e-11, f"{method}/{payload} tau(0)")
            _close(b, b_ref, 1e-11, f"{method}/{payload} dtau/dm")


def _scan_case(system, seed, samples=40):
    """Torques at 1 and 2 kg (kernel layout, zero_internal) and rates that put every branch of the closed form in
    play: rising, falling and flat torques (equal at both masses), some flat ones outside the envelope."""
    from coop_dynamics.dynamics.kernel import model_for

    rng = np.random.default_rng(seed)
    n, layout = system.dof, model_for(system).layout("zero_internal").size
    taus = rng.normal(size=(samples, 2, layout))
    ts = system.stall_torques
    taus[:, 0, :n] = rng.uniform(-0.9, 0.9, size=(samples, n)) * ts
    taus[:, 1, :n] = taus[:, 0, :n] + rng.normal(size=(samples, n)) * 0.02 * ts
    flat = rng.random(size=(samples, n)) < 0.15
    taus[:, 1, :n][flat] = taus[:, 0, :n][flat]
    dq = rng.normal(size=(samples, n)) * 0.2 * system.no_load_speeds
    return taus, dq


def _scan_reference(system, taus, dq):
    from coop_dynamics.load.capacity import affine_bounds
    from coop_dynamics.load.envelope import torque_envelope

    n = system.dof
    b = (taus[:, 1, :n] - taus[:, 0, :n]) / (2.0 - 1.0)
    a = taus[:, 0, :n] - 1.0 * b
    lo, hi = torque_envelope(system, dq)
    return affine_bounds(a, b, lo, hi)


@pytest.mark.parametrize("seed", range(6))
def test_capacity_scan_equals_affine_bounds(system, seed):
    """The kernel's one-pass closed form (capacity, where and which side binds, minimum, first flat violation)
    is the numpy reference's, exactly: the same arithmetic in the same order."""
    ws = kernel.workspace_for(system)
    taus, dq = _scan_case(system, seed)
    n, ts = system.dof, system.stall_torques
    if seed % 2 == 0:  # feasible: rising torques, two samples below the envelope that the payload lifts inside
        taus[:, 0, :n] *= 0.5
        taus[:, 1, :n] = taus[:, 0, :n] + np.abs(taus[:, 1, :n] - taus[:, 0, :n]) * 0.05 + 1e-4 * ts
        dq *= 0.1
        taus[[3, 17], 0, [0, n - 1]] = -1.2 * ts[[0, n - 1]]
        taus[[3, 17], 1, [0, n - 1]] = -1.15 * ts[[0, n - 1]]
    got = ws.capacity_scan(taus, "zero_internal", dq, (1.0, 2.0), 1e-12)
    want = _scan_reference(system, taus, dq)
    assert np.array_equal(got, want), f"{got} vs {want}"
    if seed % 2 == 0:
        assert 0.0 < want[4] < want[0] < np.inf and want[5] == -1, want  # a minimum > 0 below a finite capacity
    got = ws.capacity_scan(taus[:1], "zero_internal", dq[:1], (1.0, 2.0), 1e-12)
    assert np.array_equal(got, _scan_reference(system, taus[:1], dq[:1]))


@pytest.mark.parametrize("method", ["zero_internal", "optimal", "zero_internal_inertial"])
def test_capacity_in_one_pass_equals_the_scan_of_the_torques(system, method, monkeypatch):
    """Workspace.capacity (the torques at two payloads and their bounds, sample by sample, in runs on threads)
    gives exactly capacity_scan of inverse_dynamics_raw's torques, in one thread and cut into 2 or 3 runs."""
    from coop_dynamics.dynamics.kernel import pack_payload

    ws = kernel.workspace_for(system)
    rng = np.random.default_rng(11)
    count = 300
    q = system.initial_positions + 0.05 * rng.normal(size=(count, system.dof))
    dq, ddq = 0.3 * rng.normal(size=(count, system.dof)), rng.normal(size=(count, system.dof))
    payloads = np.stack([pack_payload(system.obj.with_mass(m, "object")) for m in (1.0, 2.0)])
    w = np.linspace(1.0, 2.0, system.dof)
    want = ws.capacity_scan(ws.inverse_dynamics_raw(q, dq, ddq, method, w, payloads), method, dq, (1.0, 2.0), 1e-12)
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("COOP_DYNAMICS_THREADS", threads)
        got = ws.capacity(q, dq, ddq, method, w, payloads, (1.0, 2.0), 1e-12)
        assert np.array_equal(got, want), f"{threads} threads: {got} vs {want}"
        # the binding sample moved into the last run: still found, with its trajectory sample number
        sl = slice(count - 40, count)
        got = ws.capacity(np.concatenate([q[sl], q]), np.concatenate([dq[sl], dq]), np.concatenate([ddq[sl], ddq]),
                          method, w, payloads, (1.0, 2.0), 1e-12)
        assert got[0] == want[0] and got[1] == (want[1] - (count - 40) if want[1] >= count - 40 else want[1] + 40)


def test_capacity_scan_flags_the_first_non_finite_sample():
    system = paper_system()
    ws = kernel.workspace_for(system)
    taus, dq = _scan_case(system, 1)
    taus[7, 1, 2] = np.inf
    taus[9, 0, 0] = np.nan
    assert ws.capacity_scan(taus, "zero_internal", dq, (1.0, 2.0), 1e-12)[7] == 7
    with pytest.raises(ValueError):
        ws.capacity_scan(taus, "zero_internal", dq, (1.0, 1.0), 1e-12)


def test_compiled_capacity_equals_the_reference_path(system, monkeypatch):
    """load_capacity through the kernel's scan and through numpy give the same result, field by field."""
    from coop_dynamics.load.capacity import load_capacity

    states = list(_states(system, 9, 4))
    q, dq, ddq = (np.array([s[i] for s in states]) for i in range(3))
    t = np.arange(len(states)) * 0.01
    for method in ("zero_internal", "optimal"):
        for payload in ("object", "point"):
            got = dataclasses.asdict(load_capacity(system, t, q, dq * 0.01, ddq * 0.01, method, None, payload))
            with monkeypatch.context() as m:
                _reference(m)
                want = dataclasses.asdict(load_capacity(system, t, q, dq * 0.01, ddq * 0.01, method, None, payload))
            cap, cap_ref = got.pop("capacity_kg"), want.pop("capacity_kg")
            assert cap == pytest.approx(cap_ref, rel=1e-9, abs=1e-12) or (np.isnan(cap) and np.isnan(cap_ref))
            mini, mini_ref = got.pop("minimum_kg"), want.pop("minimum_kg")
            assert mini == pytest.approx(mini_ref, rel=1e-9, abs=1e-9) or (np.isnan(mini) and np.isnan(mini_ref))
            assert got == want, f"{method}/{payload}"


@pytest.mark.parametrize("method", ["zero_internal", "optimal", "zero_internal_inertial", "bounded"])
def test_control_step_equals_reference(system, method, monkeypatch):
    """id_node's per-message step, compiled, against control.control_step (numpy), rotation log included."""
    rng = np.random.default_rng(8)
    settings = dict(weights=rng.uniform(0.3, 3.0, system.dof), kp=rng.uniform(0, 200, 6), kd=rng.uniform(0, 40, 6),
                    max_condition=1e9)
    ctl = Controller(system, method, **settings)
    assert ctl.compiled
    with monkeypatch.context() as m:
        _reference(m)
        ref_ctl = Controller(system, method, **settings)
        assert not ref_ctl.compiled
    bounds = (0.5, 0.05) if method == "bounded" else (None, None)
    ctl.configure(internal_force_bound=bounds[0], internal_moment_bound=bounds[1])
    ref_ctl.configure(internal_force_bound=bounds[0], internal_moment_bound=bounds[1])
    angles = [0.3, 2.5, 3.1]  # small, beyond 2 pi / 3 (the log's other branch), near pi
    for k, angle in enumerate(angles):
        q = system.initial_positions + rng.normal(size=system.dof) * 0.02
        dq = rng.normal(size=system.dof)
        p, rot = object_pose(system, q)
        axis = np.array([0.0, 0.0, 1.0]) if system.workspace == "planar" else rng.normal(size=3)
        rot_ref = rotation_exp(axis / np.linalg.norm(axis) * angle) @ rot
        args = (q, dq, p + 0.02 * rng.normal(size=3), rot_ref, rng.normal(size=6), rng.normal(size=6))
        got, ref = ctl.step(*args), ref_ctl.step(*args)
        for a, b, what in ((got.result.tau, ref.result.tau, "tau"),
                           (got.result.grasp_wrenches, ref.result.grasp_wrenches, "F"),
                           (got.result.internal_wrench, ref.result.internal_wrench, "F_I"),
                           (got.result.object_wrench, ref.result.object_wrench, "Y"),
                           (got.result.object_acceleration, ref.result.object_acceleration, "acc_obj"),
                           (got.ddq, ref.ddq, "ddq"), (got.object_acceleration, ref.object_acceleration, "a_cmd"),
                           (got.error, ref.error, "pose error"), (got.object.position, ref.object.position, "p"),
                           (got.object.rotation, ref.object.rotation, "R"), (got.object.velocity, ref.object.velocity, "v")):
            _close(a, b, 1e-7 if method == "bounded" else 1e-11, what)  # bounded: the NNLS solution to ~1e-8
        assert got.jacobian_condition == pytest.approx(ref.jacobian_condition, rel=1e-9)
        if method == "bounded":
            assert np.all(np.abs(got.result.internal_wrench) <= 0.5 + 1e-7)


def test_rk4_step_equals_reference_step(system, monkeypatch):
    """One compiled RK4 step against the numpy Integrator's step from the same state, and the violation."""
    ws = kernel.workspace_for(system)
    with monkeypatch.context() as m:
        _reference(m)
        for q, dq, _, tau in _states(system, 9, 2):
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
    for q, dq, _, tau in _states(system, 10, 2):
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
    system = _CACHE.get("two_pandas") or SYSTEMS["two_pandas"]()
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
        singular[:system.arms[0].dof] = 0.0  # arm1 stretched out straight: its Jacobian loses rank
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
        results[threads] = [ws.inverse_dynamics_raw(q, dq, ddq, meth, np.ones(system.dof), payloads)
                            for meth in ("zero_internal", "optimal")]
    for a, b in zip(results["1"], results["3"]):
        assert np.array_equal(a, b)
    ref = inverse_dynamics(system, q[::97], dq[::97], ddq[::97], "optimal")  # the kernel's one-sample path
    _close(results["3"][1][::97, 0, :system.dof], inverse_dynamics(system.with_object(system.obj.with_mass(0.5)),
           q[::97], dq[::97], ddq[::97], "optimal").tau, 1e-12, "tau, payload 0.5 kg")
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
        serial.append([ws.inverse_dynamics(q, dq, ddq, "optimal", np.ones(system.dof))[0]
                       for q, dq, ddq in zip(run.q, run.dq, run.ddq)])
    assert not np.allclose(serial[0], serial[1])
    results: list = [None, None]
    barrier = threading.Barrier(2)

    def work(i):
        ws = kernel.workspace_for(system, payloads[i])
        barrier.wait()
        out = []
        for _ in range(5):
            out = [ws.inverse_dynamics(q, dq, ddq, "optimal", np.ones(system.dof))[0]
                   for q, dq, ddq in zip(run.q, run.dq, run.ddq)]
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


def test_errors_are_named():
    system = paper_system()
    ws = kernel.workspace_for(system)
    q, dq, _, tau = next(_states(system, 5))
    consts = ws.model.consts
    with pytest.raises(ValueError, match="q: expected 6 values"):
        ws.forward_dynamics(q[:5], dq, tau)
    with pytest.raises(ValueError, match="constants and sizes disagree"):
        kernel._ck.forward_dynamics(consts[:-1], ws.payload, q, dq, tau, np.empty(6), np.empty(6))
    with pytest.raises(TypeError, match="float64"):
        kernel._ck.rk4_step(consts, ws.payload, q.astype(np.float32), dq, tau, 1e-3, np.empty(6), np.empty(6))
    with pytest.raises(FloatingPointError):
        ws.rk4_step(q, dq, np.full(6, np.inf), 1e-3)
    massless = consts.copy()
    arm = 11 + 37  # the first link of arm 1 (header, then the arm block)
    for j in range(3):
        massless[arm + 28 * j + 15] = 0.0                              # mass
        massless[arm + 28 * j + 19: arm + 28 * j + 28] = 0.0           # inertia
    with pytest.raises(ArithmeticError, match="merged inertia"):
        kernel._ck.forward_dynamics(massless, np.zeros(10), q, dq, tau, np.empty(6), np.empty(6))
    with pytest.raises(SimulationDiverged, match="non-finite"):
        Integrator(system, system.initial_positions, system.initial_velocities, 1e-3).step(np.full(6, 1e308))


def test_singular_jacobian_is_refused_like_the_reference(monkeypatch):
    system = paper_system()
    q = system.initial_positions.copy()
    q[1] = q[2] = 0.0  # arm1 stretched out: its Jacobian loses rank
    p, rot = object_pose(system, system.initial_positions)
    with pytest.raises(SingularConfigurationError) as info:
        Controller(system, "zero_internal", max_condition=1e6).step(q, np.zeros(6), p, rot, np.zeros(6), np.zeros(6))
    with pytest.raises(SingularConfigurationError) as info_ref:
        control_step(system, q, np.zeros(6), p, rot, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6),
                     max_condition=1e6)
    assert info.value.what == info_ref.value.what == "J[arm1]"


@pytest.mark.parametrize("bounds", [(0.5, 0.05, True), (None, None, True), (0.0, 0.0, True), (2.0, None, False),
                                    (None, 0.01, True)])
def test_bounded_equals_reference(system, bounds, monkeypatch):
    """The QP in C (Lawson-Hanson NNLS) against bounded.py's numpy/scipy solution, sample by sample."""
    from coop_dynamics.load.bounded import bounded_distribution

    fb, mb, env = bounds
    rng = np.random.default_rng(12)
    states = list(_states(system, 13, 6))
    q, dq, ddq = (np.array([s[i] for s in states]) for i in range(3))
    dq = dq * 0.5
    w = rng.uniform(0.5, 2.0, system.dof)
    got = bounded_distribution(system, q, dq, ddq, w, fb, mb, env)
    with monkeypatch.context() as m:
        _reference(m)
        ref = bounded_distribution(system, q, dq, ddq, w, fb, mb, env)
    np.testing.assert_array_equal(got.feasible, ref.feasible)
    for a, b, what in ((got.tau, ref.tau, "tau"), (got.internal_wrench, ref.internal_wrench, "F_I"),
                       (got.grasp_wrenches, ref.grasp_wrenches, "F"), (got.object_wrench, ref.object_wrench, "Y")):
        _close(a, b, 1e-7, what)  # the NNLS solutions agree to ~1e-8
    one = bounded_distribution(system, q[2], dq[2], ddq[2], w, fb, mb, env)
    _close(one.tau, got.tau[2], 1e-12, "one sample = the batch's")
    from coop_dynamics.load.bounded import internal_bounds

    assert np.all(np.abs(got.internal_wrench) <= internal_bounds(system, fb, mb) + 1e-7)


def test_projection_equals_reference(system):
    """Gauss-Newton onto the loop and the I~-metric rate projection, compiled vs closed_chain.project_*."""
    from coop_dynamics.dynamics.closed_chain import project_position

    ws = kernel.workspace_for(system)
    rng = np.random.default_rng(21)
    for _ in range(2):
        q = system.initial_positions + rng.normal(size=system.dof) * 1e-3
        dq = rng.normal(size=system.dof)
        got = ws.project(q, dq)
        assert got is not None
        q_ref = project_position(system, q)
        dq_ref = project_velocity(system, q_ref, dq)
        _close(got[0], q_ref, 1e-12, "q")
        _close(got[1], dq_ref, 1e-10, "dq")
        assert loop_closure_error(system, got[0]) <= 1e-12
        assert ws.violation(got[0], got[1]) <= 1e-10
    far = system.initial_positions + 3.0  # no nearby closed configuration: reported, not returned
    assert ws.project(far, np.zeros(system.dof), 1e-12) is None or loop_closure_error(system, ws.project(far, np.zeros(system.dof))[0]) <= 1e-9


@pytest.mark.parametrize("method", ["zero_internal", "optimal", "zero_internal_inertial", "bounded", "parts"])
def test_the_kernels_layouts_tile_its_outputs(system, method):
    """The kernel tells where each output value is (csrc/model.c): the fields of one sample's inverse dynamics
    and of the control step cover their buffer exactly, no gap and no overlap, with the documented lengths."""
    model = kernel.model_for(system)
    n, r, d = system.dof, len(system.arms), system.task_dim
    nc = (r - 1) * d
    lay = model.layout(method)
    want = {"Y": d, "acc": d}
    want.update({"tau0": n, "f0": r * d, "G": n * nc, "V": r * d * nc} if method == "parts" else
                {"tau": n, "wrenches": r * d, "internal": nc})
    if method == "bounded":
        want["feasible"] = 1
    assert {k: s.stop - s.start for k, s in lay.slices.items()} == want
    cover = sorted((s.start, s.stop) for s in lay.slices.values())
    assert cover[0][0] == 0 and cover[-1][1] == lay.size
    assert all(a[1] == b[0] for a, b in zip(cover, cover[1:])), cover
    if method == "parts":
        with pytest.raises(ValueError, match="no parts output"):
            model.control_layout(method)
        return
    ctl = model.control_layout(method)
    assert ctl.inner == lay
    widths = {k: s.stop - s.start for k, s in ctl.slices.items()}
    assert widths == {"ddq": n, "acc": 6, "err": 6, "pos": 3, "rot": 9, "vel": 6, "cond": 2}
    cover = sorted([(0, lay.size)] + [(s.start, s.stop) for s in ctl.slices.values()])
    assert cover[-1][1] == ctl.size and all(a[1] == b[0] for a, b in zip(cover, cover[1:])), cover


def test_the_packed_constants_put_each_field_where_the_kernel_reads_it(system):
    """pack_constants writes by the kernel's own offsets (HEAD_*, ARM_*, LINK_*): read back by those names."""
    k = kernel.KERNEL_CONSTANTS
    consts = kernel.pack_constants(system)
    assert consts[k["HEAD_ARMS"]] == len(system.arms) and consts[k["HEAD_TASK_DIM"]] == system.task_dim
    np.testing.assert_array_equal(consts[k["HEAD_GRAVITY"]:k["HEAD_GRAVITY"] + 3], system.gravity)
    at = k["HEADER"]
    for arm in system.arms:
        assert consts[at + k["ARM_DOF"]] == arm.dof
        np.testing.assert_array_equal(consts[at + k["ARM_GRASP_P"]:at + k["ARM_GRASP_P"] + 3], arm.grasp_position)
        np.testing.assert_array_equal(consts[at + k["ARM_GRASP_R"]:at + k["ARM_GRASP_R"] + 9], arm.grasp_rotation.ravel())
        at += k["ARM_HEAD"]
        for link, motor in zip(arm.links, arm.motors):
            assert consts[at + k["LINK_MASS"]] == link.mass
            assert consts[at + k["LINK_STALL"]] == motor.stall_torque
            assert consts[at + k["LINK_NO_LOAD"]] == motor.no_load_speed
            np.testing.assert_array_equal(consts[at + k["LINK_AXIS"]:at + k["LINK_AXIS"] + 3], link.axis)
            at += k["LINK"]
    assert at == consts.size
