"""bench_core's anchor (benchmarks/lean_pinocchio.py) computes what coop_dynamics computes.

The speed ratios of ``benchmarks/bench_core.py`` only mean something if the Pinocchio side does
the same work: here :class:`LeanPinocchio` must give coop_dynamics' torques to 1e-9 (relative to
max(1, |tau|)) on the paper's planar system, two Pandas and two UR5s (arms from the URDF by
Pinocchio's parser), both methods, for

* ``inverse_dynamics`` at loop-closing states with velocity and acceleration: a 50 ms simulation
  from a loop-consistent random joint velocity, and a short closed-chain IK move (mid-move
  samples of a quintic object path, so dq and ddq are non-zero and the loop is closed exactly);
* ``Controller.step`` (the compiled step id_node runs) against the anchor's control step, with
  a reference off the current pose, twist and acceleration, and non-zero gains;
* the affine payload terms of the exact DLCC (``payload_torque_terms``) and the capacity itself;
* the alternative formulations the anchor's docstring measured (they must agree too, or the
  measured ``alternatives`` would not be alternatives).

Measured errors (``-s`` prints them): ~1e-13 relative at worst.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin  # noqa: F401  (the anchor needs it: without it this file fails, it does not skip)
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from lean_pinocchio import LeanPinocchio, _Alternatives  # noqa: E402

from coop_dynamics.control.controller import Controller  # noqa: E402
from coop_dynamics.dynamics.closed_chain import project_velocity  # noqa: E402
from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik  # noqa: E402
from coop_dynamics.dynamics.simulation import simulate  # noqa: E402
from coop_dynamics.dynamics.trajectory import quintic_path  # noqa: E402
from coop_dynamics.load.capacity import load_capacity, payload_torque_terms  # noqa: E402
from coop_dynamics.load.inverse import inverse_dynamics  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.kinematics import object_pose  # noqa: E402
from coop_dynamics.model.rotations import rotation_exp  # noqa: E402

pytestmark = pytest.mark.oracle

CONFIGS = ("paper", "two_pandas", "two_ur5")
METHODS = ("zero_internal", "optimal")
TOL = 1e-9


def rel_err(actual, expected) -> float:
    expected = np.asarray(expected, float)
    return float(np.max(np.abs(np.asarray(actual, float) - expected))) / max(1.0, float(np.max(np.abs(expected))))


@pytest.fixture(scope="module", params=CONFIGS)
def case(request):
    """(name, system, anchor, states): states are (q, dq, ddq) samples with motion, loop closed."""
    name = request.param
    system = load_system(ROOT / "config" / f"{name}.yaml")
    anchor = _Alternatives(system)  # a LeanPinocchio with the measured alternatives as extra methods
    rng = np.random.default_rng(7)
    q0 = system.initial_positions
    dq0 = project_velocity(system, q0, rng.normal(0.0, 0.3, system.dof))
    run = simulate(system, None, 0.05, 1e-3, q0=q0, dq0=dq0)
    states = [(run.q[k], run.dq[k], run.ddq[k]) for k in (0, 20, 50)]
    p0, r0 = object_pose(system, q0)
    planar = system.task_dim == 3
    move = np.array([0.03, -0.02, 0.0 if planar else 0.02])
    turn = np.array([0.0, 0.0, 0.1]) if planar else np.array([0.05, -0.05, 0.1])
    path = quintic_path(p0, r0, p0 + move, rotation_exp(turn) @ r0, 0.3, 0.01)
    ik = closed_chain_ik(system, path)
    states += [(ik.q[k], ik.dq[k], ik.ddq[k]) for k in (8, 15, 24)]
    assert all(np.max(np.abs(dq)) > 1e-3 and np.max(np.abs(ddq)) > 1e-3 for _, dq, ddq in states)
    return name, system, anchor, states


def test_anchor_is_a_lean_pinocchio_with_the_config_arms(case):
    name, system, anchor, _ = case
    assert isinstance(anchor, LeanPinocchio)
    assert tuple(anchor.model.names[1:]) == system.joint_names
    # one model for every arm; URDF arms come from Pinocchio's parser (the Panda's fingers locked)
    assert anchor.model.nq == anchor.model.nv == system.dof
    if name != "paper":
        assert anchor.model.nframes > 20  # the URDF's links and joints are frames of the model


@pytest.mark.parametrize("method", METHODS)
def test_inverse_dynamics_matches(case, method):
    name, system, anchor, states = case
    worst = 0.0
    for q, dq, ddq in states:
        ours = inverse_dynamics(system, q, dq, ddq, method).tau
        worst = max(worst, rel_err(anchor.inverse_dynamics(q, dq, ddq, method), ours))
    print(f"\n{name} {method}: anchor inverse dynamics vs coop_dynamics, largest relative error {worst:.2g}")
    assert worst <= TOL


@pytest.mark.parametrize("method", METHODS)
def test_control_step_matches_controller(case, method):
    name, system, anchor, states = case
    kp = np.array([80.0, 90.0, 100.0, 40.0, 50.0, 60.0])
    kd = np.array([15.0, 18.0, 20.0, 8.0, 9.0, 10.0])
    controller = Controller(system, method, kp=kp, kd=kd)
    planar = system.task_dim == 3
    worst = 0.0
    for i, (q, dq, _) in enumerate(states):
        p, rot = object_pose(system, q)
        ref_p = p + np.array([0.01, -0.008, 0.0 if planar else 0.005]) * (i + 1)
        ref_r = rotation_exp(np.array([0.0, 0.0, 0.02]) if planar else np.array([0.01, -0.02, 0.015]) * (i + 1)) @ rot
        ref_v = (
            np.array([0.05, -0.04, 0.0, 0.0, 0.0, 0.1]) if planar else np.array([0.05, -0.04, 0.03, 0.1, -0.05, 0.1])
        )
        ref_a = 3.0 * ref_v[::-1] if not planar else np.array([0.2, 0.1, 0.0, 0.0, 0.0, -0.3])
        ours = controller.step(q, dq, ref_p, ref_r, ref_v, ref_a).result.tau
        worst = max(worst, rel_err(anchor.control_step(q, dq, ref_p, ref_r, ref_v, ref_a, kp, kd, method), ours))
    print(f"\n{name} {method}: anchor control step vs Controller.step, largest relative error {worst:.2g}")
    assert worst <= TOL


@pytest.mark.parametrize("method", METHODS)
def test_payload_terms_and_capacity_match(case, method):
    name, system, anchor, states = case
    q, dq, ddq = (np.array(x) for x in zip(*states))
    tau0, slope = payload_torque_terms(system, q, dq, ddq, method)
    for k, (qk, dqk, ddqk) in enumerate(states):
        a, b = anchor.payload_terms(qk, dqk, ddqk, method)
        assert rel_err(a, tau0[k]) <= TOL and rel_err(b, slope[k]) <= TOL
    # the capacity itself; the paper's weak motors cannot follow these brisk test motions
    # (infeasible, nan), so it is also checked on the gentle first samples of the simulation
    for sel in (slice(None), slice(0, 2)):
        exact = load_capacity(system, np.arange(len(q[sel])) * 1e-3, q[sel], dq[sel], ddq[sel], method).capacity_kg
        mine = anchor.capacity(q[sel], dq[sel], ddq[sel], method)
        assert (np.isnan(mine) and np.isnan(exact)) or abs(mine - exact) <= 1e-9 * max(1.0, exact), (mine, exact)


def test_measured_alternatives_give_the_same_torques(case):
    name, system, anchor, states = case
    kp, kd = np.full(6, 50.0), np.full(6, 10.0)
    for q, dq, ddq in states:
        zi = anchor.inverse_dynamics(q, dq, ddq)
        opt = anchor.inverse_dynamics(q, dq, ddq, "optimal")
        assert rel_err(anchor.zero_internal_textbook(q, dq, ddq), zi) <= TOL
        assert rel_err(anchor.zero_internal_fext(q, dq, ddq), zi) <= TOL
        assert rel_err(anchor.optimal_frame_jacobians(q, dq, ddq), opt) <= TOL
        assert rel_err(anchor.optimal_numpy_solve(q, dq, ddq), opt) <= TOL
        p, rot = object_pose(system, q)
        ref = (p + 0.01, rot, np.full(6, 0.05), np.full(6, 0.1))
        if system.task_dim == 3:
            ref = (p + np.array([0.01, 0.01, 0.0]), rot, np.array([0.05, 0.05, 0, 0, 0, 0.05]), np.zeros(6))
        for method in METHODS:
            kept = anchor.control_step(q, dq, *ref, kp, kd, method)
            assert rel_err(anchor.control_twist_transform(q, dq, *ref, kp, kd, method), kept) <= TOL
            assert rel_err(anchor.control_numpy_linalg(q, dq, *ref, kp, kd, method), kept) <= TOL


def test_three_random_spatial_arms():
    """The r > 2 code paths (G^T of several blocks, the list of object frames), arms built from link data."""
    import oracles

    system = oracles.random_spatial_system(np.random.default_rng(11), r=3, n=6)
    anchor = LeanPinocchio(system)
    rng = np.random.default_rng(5)
    q0 = system.initial_positions
    run = simulate(
        system,
        rng.normal(0.0, 1.0, system.dof),
        0.03,
        1e-3,
        q0=q0,
        dq0=project_velocity(system, q0, rng.normal(0.0, 0.3, system.dof)),
    )
    kp, kd = np.full(6, 60.0), np.full(6, 12.0)
    worst = 0.0
    for k in (5, 30):
        q, dq, ddq = run.q[k], run.dq[k], run.ddq[k]
        p, rot = object_pose(system, q)
        ref = (p + 0.01, rotation_exp(np.array([0.01, 0.02, -0.01])) @ rot, np.full(6, 0.05), np.full(6, -0.1))
        for method in METHODS:
            worst = max(
                worst,
                rel_err(anchor.inverse_dynamics(q, dq, ddq, method), inverse_dynamics(system, q, dq, ddq, method).tau),
            )
            worst = max(
                worst,
                rel_err(
                    anchor.control_step(q, dq, *ref, kp, kd, method),
                    Controller(system, method, kp=kp, kd=kd).step(q, dq, *ref).result.tau,
                ),
            )
            a, b = anchor.payload_terms(q, dq, ddq, method)
            tau0, slope = payload_torque_terms(system, q[None], dq[None], ddq[None], method)
            worst = max(worst, rel_err(a, tau0[0]), rel_err(b, slope[0]))
    print(f"\nthree random arms: anchor vs coop_dynamics, largest relative error {worst:.2g}")
    assert worst <= TOL
