"""The one backend choice per system (coop_dynamics/dynamics/backend.py): compiled and numpy give the same
results, the capability answer is what each backend really does, COOP_DYNAMICS_PURE_PYTHON forces numpy."""

from __future__ import annotations

import os

import numpy as np
import pytest
from core_fixtures import REPO_ROOT, consistent_state, paper_system, spatial_pair_system, three_arm_system

from coop_dynamics.control.controller import Controller
from coop_dynamics.dynamics import kernel
from coop_dynamics.dynamics.backend import KERNEL_METHODS, CompiledBackend, NumpyBackend, backend_for
from coop_dynamics.dynamics.closed_chain import chain_terms
from coop_dynamics.dynamics.simulation import Integrator
from coop_dynamics.load.capacity import payload_torque_terms
from coop_dynamics.load.distribution import METHODS
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.config import load_system
from coop_dynamics.model.kinematics import loop_closure_error

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
pytestmark = pytest.mark.skipif(kernel._ck is None and not IN_CI, reason="the C extension is not built here")

SYSTEMS = {
    "paper": paper_system,
    "three_arms": three_arm_system,
    "spatial_pair": spatial_pair_system,
    "two_pandas": lambda: load_system(REPO_ROOT / "config" / "two_pandas.yaml"),
}
_CACHE: dict = {}


@pytest.fixture(params=sorted(SYSTEMS))
def system(request):
    if request.param not in _CACHE:
        _CACHE[request.param] = SYSTEMS[request.param]()
    return _CACHE[request.param]


def _both(system, monkeypatch):
    """(the compiled backend, the numpy backend) of ``system``, the latter as backend_for gives it under the switch."""
    monkeypatch.delenv("COOP_DYNAMICS_PURE_PYTHON", raising=False)
    compiled = backend_for(system)
    with monkeypatch.context() as m:
        m.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
        numpy_backend = backend_for(system)
    return compiled, numpy_backend


def _motion(system, seed, count=4):
    """(T, N) states that close the loop, random accelerations."""
    rng = np.random.default_rng(seed)
    states = [consistent_state(system, seed + k, dq_scale=0.5) for k in range(count)]
    q = np.array([s[0] for s in states])
    dq = np.array([s[1] for s in states])
    return q, dq, rng.normal(size=q.shape)


def _close(a, b, tol, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, f"{what}: shape {a.shape} vs {b.shape}"
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    err = float(np.max(np.abs(a - b))) if b.size else 0.0
    assert err <= tol * scale, f"{what}: {err:.3g} > {tol:g} x {scale:.3g}"


def test_the_choice_is_made_once_per_system_and_the_switch_is_read_per_call(monkeypatch):
    system = paper_system()
    compiled, numpy_backend = _both(system, monkeypatch)
    assert (
        isinstance(compiled, CompiledBackend)
        and compiled.compiled
        and compiled.workspace is kernel.workspace_for(system)
    )
    assert isinstance(numpy_backend, NumpyBackend) and not numpy_backend.compiled
    assert numpy_backend.workspace is None and numpy_backend.system is system
    assert backend_for(system) is compiled  # cached on the system: the same object every call
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    assert backend_for(system) is numpy_backend and kernel.workspace_for(system) is None
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "0")
    assert backend_for(system) is compiled


def test_pure_python_forces_numpy_in_every_caller(monkeypatch):
    """With the switch every caller runs the numpy reference: the controller, the integrator, the inverse dynamics
    (equal to the numpy functions themselves)."""
    system = paper_system()
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    assert not Controller(system).compiled
    integ = Integrator(system, system.initial_positions, system.initial_velocities, 1e-3)
    assert not integ.compiled and integ.kernel is None and integ.object_state() is None
    q, dq, ddq = _motion(system, 3)
    got = inverse_dynamics(system, q, dq, ddq, "optimal")
    from coop_dynamics.load.distribution import arm_torques, distribute, object_motion_wrench

    terms = chain_terms(system, q, dq)
    _, y = object_motion_wrench(system, terms, ddq)
    tau, _ = distribute(system, terms, arm_torques(system, terms, ddq), y, "optimal", np.ones(system.dof), None)
    np.testing.assert_array_equal(got.tau, tau)
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "0")
    assert (
        Controller(system).compiled
        and Integrator(system, system.initial_positions, system.initial_velocities, 1e-3).compiled
    )


@pytest.mark.parametrize("method", METHODS)
def test_compiled_and_numpy_backends_give_the_same_inverse_dynamics(system, method, monkeypatch):
    """Every method, one sample and a trajectory: the compiled backend = the numpy reference (1e-12; bounded's
    QP to 1e-7, the two NNLS solutions' agreement as in test_kernel)."""
    compiled, _ = _both(system, monkeypatch)
    q, dq, ddq = _motion(system, 7)
    w = np.random.default_rng(1).uniform(0.5, 2.0, system.dof)
    extra = {"internal_force_bound": 0.5, "internal_moment_bound": 0.05} if method == "bounded" else {}
    tol = 1e-7 if method == "bounded" else 1e-12
    got = inverse_dynamics(system, q, dq, ddq, method, w, **extra)
    one = inverse_dynamics(system, q[1], dq[1], ddq[1], method, w, **extra)
    with monkeypatch.context() as m:
        m.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
        ref = inverse_dynamics(system, q, dq, ddq, method, w, **extra)
    for field in ("tau", "grasp_wrenches", "internal_wrench", "object_wrench", "object_acceleration"):
        _close(getattr(got, field), getattr(ref, field), tol, field)
        _close(getattr(one, field), getattr(ref, field)[1], tol, f"{field}, one sample")
    if method == "bounded":
        np.testing.assert_array_equal(got.feasible, ref.feasible)


def test_compiled_and_numpy_backends_give_the_same_plant_operations(system, monkeypatch):
    """This layer's operations, which both backends run: forward dynamics, violation, projection, loop error."""
    compiled, numpy_backend = _both(system, monkeypatch)
    rng = np.random.default_rng(5)
    for k in range(3):
        q, dq = consistent_state(system, 20 + k, dq_scale=0.5)
        tau = rng.normal(size=system.dof)
        for a, b, what in zip(
            compiled.forward_dynamics(q, dq, tau), numpy_backend.forward_dynamics(q, dq, tau), ("ddq", "grasp wrenches")
        ):
            _close(a, b, 1e-12 if system.task_dim == 3 else 1e-10, what)
        q_off, dq_off = q + 1e-4 * rng.normal(size=q.shape), dq + 1e-3 * rng.normal(size=dq.shape)
        assert compiled.violation(q_off, dq_off) == pytest.approx(numpy_backend.violation(q_off, dq_off), rel=1e-9)
        assert compiled.loop_error(q_off) == pytest.approx(numpy_backend.loop_error(q_off), rel=1e-12)
        assert numpy_backend.loop_error(q_off) == loop_closure_error(system, q_off)
        done = compiled.project(q_off, dq_off)
        assert done is not None
        for a, b, what in zip(done, numpy_backend.project(q_off, dq_off), ("q", "dq")):
            _close(a, b, 1e-9, f"projected {what}")


def test_the_capability_answer_is_what_each_backend_does(monkeypatch):
    """supports() is True exactly for the requests the compiled backend computes itself; the numpy backend
    computes none of the load-level operations (their reference runs in the caller) and says so."""
    system = paper_system()
    compiled, numpy_backend = _both(system, monkeypatch)
    q, dq, ddq = _motion(system, 11)
    w = np.ones(system.dof)
    terms = chain_terms(system, q, dq)
    shares = np.array([0.3, 0.7])
    requests = [(m, {}) for m in METHODS] + [
        ("zero_internal", {"split": "pseudo_inverse"}),
        ("zero_internal", {"shares": shares}),
        ("optimal", {"terms": terms}),
    ]
    assert set(METHODS) <= KERNEL_METHODS
    for backend in (compiled, numpy_backend):
        for method, features in requests:
            says = backend.supports(method, **features)
            done = backend.inverse_dynamics(q, dq, ddq, method, w, **features)
            assert says == (done is not None), (type(backend).__name__, method, features)
            assert says == (backend.compiled and not features), (type(backend).__name__, method, features)
    objs = (system.obj.with_mass(1.0, "object"), system.obj.with_mass(2.0, "object"))
    assert compiled.payload_torques(q, dq, ddq, "optimal", w, objs) is not None
    assert compiled.payload_torques(q, dq, ddq, "zero_internal", w, objs, shares=shares) is None
    assert compiled.capacity(q, dq, ddq, "zero_internal", w, objs, (1.0, 2.0), 1e-12, split="pseudo_inverse") is None
    for op in (
        numpy_backend.payload_torques(q, dq, ddq, "optimal", w, objs),
        numpy_backend.capacity(q, dq, ddq, "optimal", w, objs, (1.0, 2.0), 1e-12),
        numpy_backend.internal_map(q),
        numpy_backend.object_state(q[0], dq[0]),
        numpy_backend.plant_step(q[0], dq[0], w, 1e-3, np.inf),
    ):
        assert op is None
    assert compiled.internal_map(q).shape == (len(q), system.dof, (len(system.arms) - 1) * system.task_dim)
    # both payload-torque paths give the same affine terms
    got = payload_torque_terms(system, q, dq, ddq, "optimal")
    with monkeypatch.context() as m:
        m.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
        ref = payload_torque_terms(system, q, dq, ddq, "optimal")
    for a, b, what in zip(got, ref, ("tau(0)", "dtau/dm")):
        _close(a, b, 1e-12, what)


def test_non_finite_input_goes_to_the_reference_for_the_linear_methods(monkeypatch):
    """The compiled backend declines non-finite input of the linear distributions (None: the reference carries
    the NaN through, as numpy does); bounded raises, as the kernel does."""
    system = paper_system()
    compiled, _ = _both(system, monkeypatch)
    q, dq, ddq = _motion(system, 2)
    ddq[1, 0] = np.nan
    w = np.ones(system.dof)
    assert compiled.inverse_dynamics(q, dq, ddq, "optimal", w) is None
    assert np.isnan(inverse_dynamics(system, q, dq, ddq, "optimal").tau[1]).any()
    with pytest.raises(FloatingPointError):
        compiled.inverse_dynamics(q, dq, ddq, "bounded", w)


def test_a_controllers_backend_is_its_own(monkeypatch):
    """Controller.set_payload changes its own backend's payload, never the system's shared one (either backend)."""
    system = paper_system()
    for switch in ("0", "1"):
        monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", switch)
        shared = backend_for(system)
        ctl = Controller(system)
        heavy = system.obj.with_mass(system.obj.mass + 3.0, "object")
        ctl.set_payload(heavy)
        assert shared.system.obj is system.obj and ctl.payload_object is heavy
        with pytest.raises(ValueError):  # the shared backend carries the system's own object
            shared.set_payload(heavy)
        own = shared.own()
        own.set_payload(heavy)
        assert own is not shared and backend_for(system) is shared
