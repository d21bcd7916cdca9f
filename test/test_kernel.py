"""The compiled closed-chain kernel (coop_dynamics/dynamics/_chain_kernel.c, csrc/) equals the numpy reference.

The C code is a second writing of the equations of gibbs_appell, kinematics, object_dynamics,
closed_chain, distribution, bounded and control; these tests hold every output of it equal to
those modules (and so, through their own tests, to Pinocchio and MuJoCo) to ~1e-12 on planar,
spatial, three-arm, redundant (4R planar, 7R spatial), under-actuated (2R planar) and URDF
systems (a 6R URDF arm pair, two Franka Pandas, two UR5s), and check the model/data split: two threads with different payloads give exactly the
serial results (the integration and the runtime: test_kernel_runtime.py). The extension is optional in a build,
but not in CI: there it must be compiled.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
from core_fixtures import paper_system
from kernel_fixtures import SYSTEMS, _close, _reference, _states, kernel_system

from coop_dynamics.control.controller import Controller, control_step
from coop_dynamics.dynamics import kernel
from coop_dynamics.dynamics.closed_chain import chain_terms, forward_dynamics, project_velocity
from coop_dynamics.dynamics.gibbs_appell import arm_dynamics
from coop_dynamics.dynamics.simulation import Integrator, SimulationDiverged
from coop_dynamics.errors import SingularConfigurationError
from coop_dynamics.load.distribution import internal_wrench_map
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.kinematics import grasp_matrix, grasp_null_space, loop_closure_error, object_pose
from coop_dynamics.model.rotations import rotation_exp

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def test_built():
    """A silently skipped extension would hide the fast path: CI must have compiled it."""
    if kernel._ck is None and not IN_CI:
        pytest.skip("the C extension is not built here (no C compiler)")
    assert kernel._ck is not None, "coop_dynamics._chain_kernel was not compiled"


pytestmark = pytest.mark.skipif(kernel._ck is None and not IN_CI, reason="the C extension is not built here")


@pytest.fixture(params=sorted(SYSTEMS))
def system(request):
    return kernel_system(request.param)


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
    for got, want, what in zip(
        batch,
        (ref.tau, ref.grasp_wrenches, ref.internal_wrench, ref.object_wrench, ref.object_acceleration),
        ("tau", "F", "F_I", "Y", "acc"),
    ):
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
        got = ws.capacity(
            np.concatenate([q[sl], q]),
            np.concatenate([dq[sl], dq]),
            np.concatenate([ddq[sl], ddq]),
            method,
            w,
            payloads,
            (1.0, 2.0),
            1e-12,
        )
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
    settings = dict(
        weights=rng.uniform(0.3, 3.0, system.dof),
        kp=rng.uniform(0, 200, 6),
        kd=rng.uniform(0, 40, 6),
        max_condition=1e9,
    )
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
    for angle in angles:
        q = system.initial_positions + rng.normal(size=system.dof) * 0.02
        dq = rng.normal(size=system.dof)
        p, rot = object_pose(system, q)
        axis = np.array([0.0, 0.0, 1.0]) if system.workspace == "planar" else rng.normal(size=3)
        rot_ref = rotation_exp(axis / np.linalg.norm(axis) * angle) @ rot
        args = (q, dq, p + 0.02 * rng.normal(size=3), rot_ref, rng.normal(size=6), rng.normal(size=6))
        got, ref = ctl.step(*args), ref_ctl.step(*args)
        for a, b, what in (
            (got.result.tau, ref.result.tau, "tau"),
            (got.result.grasp_wrenches, ref.result.grasp_wrenches, "F"),
            (got.result.internal_wrench, ref.result.internal_wrench, "F_I"),
            (got.result.object_wrench, ref.result.object_wrench, "Y"),
            (got.result.object_acceleration, ref.result.object_acceleration, "acc_obj"),
            (got.ddq, ref.ddq, "ddq"),
            (got.object_acceleration, ref.object_acceleration, "a_cmd"),
            (got.error, ref.error, "pose error"),
            (got.object.position, ref.object.position, "p"),
            (got.object.rotation, ref.object.rotation, "R"),
            (got.object.velocity, ref.object.velocity, "v"),
        ):
            _close(a, b, 1e-7 if method == "bounded" else 1e-11, what)  # bounded: the NNLS solution to ~1e-8
        assert got.jacobian_condition == pytest.approx(ref.jacobian_condition, rel=1e-9)
        if method == "bounded":
            assert np.all(np.abs(got.result.internal_wrench) <= 0.5 + 1e-7)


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
        massless[arm + 28 * j + 15] = 0.0  # mass
        massless[arm + 28 * j + 19 : arm + 28 * j + 28] = 0.0  # inertia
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
        control_step(
            system, q, np.zeros(6), p, rot, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), max_condition=1e6
        )
    assert info.value.what == info_ref.value.what == "J[arm1]"


@pytest.mark.parametrize(
    "bounds", [(0.5, 0.05, True), (None, None, True), (0.0, 0.0, True), (2.0, None, False), (None, 0.01, True)]
)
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
    for a, b, what in (
        (got.tau, ref.tau, "tau"),
        (got.internal_wrench, ref.internal_wrench, "F_I"),
        (got.grasp_wrenches, ref.grasp_wrenches, "F"),
        (got.object_wrench, ref.object_wrench, "Y"),
    ):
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
    assert (
        ws.project(far, np.zeros(system.dof), 1e-12) is None
        or loop_closure_error(system, ws.project(far, np.zeros(system.dof))[0]) <= 1e-9
    )


@pytest.mark.parametrize("method", ["zero_internal", "optimal", "zero_internal_inertial", "bounded", "parts"])
def test_the_kernels_layouts_tile_its_outputs(system, method):
    """The kernel tells where each output value is (csrc/model.c): the fields of one sample's inverse dynamics
    and of the control step cover their buffer exactly, no gap and no overlap, with the documented lengths."""
    model = kernel.model_for(system)
    n, r, d = system.dof, len(system.arms), system.task_dim
    nc = (r - 1) * d
    lay = model.layout(method)
    want = {"Y": d, "acc": d}
    want.update(
        {"tau0": n, "f0": r * d, "G": n * nc, "V": r * d * nc}
        if method == "parts"
        else {"tau": n, "wrenches": r * d, "internal": nc}
    )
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
    np.testing.assert_array_equal(consts[k["HEAD_GRAVITY"] : k["HEAD_GRAVITY"] + 3], system.gravity)
    at = k["HEADER"]
    for arm in system.arms:
        assert consts[at + k["ARM_DOF"]] == arm.dof
        np.testing.assert_array_equal(consts[at + k["ARM_GRASP_P"] : at + k["ARM_GRASP_P"] + 3], arm.grasp_position)
        np.testing.assert_array_equal(
            consts[at + k["ARM_GRASP_R"] : at + k["ARM_GRASP_R"] + 9], arm.grasp_rotation.ravel()
        )
        at += k["ARM_HEAD"]
        for link, motor in zip(arm.links, arm.motors):
            assert consts[at + k["LINK_MASS"]] == link.mass
            assert consts[at + k["LINK_STALL"]] == motor.stall_torque
            assert consts[at + k["LINK_NO_LOAD"]] == motor.no_load_speed
            np.testing.assert_array_equal(consts[at + k["LINK_AXIS"] : at + k["LINK_AXIS"] + 3], link.axis)
            at += k["LINK"]
    assert at == consts.size
