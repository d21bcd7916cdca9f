"""coop_dynamics.dynamics.closed_chain: the forward dynamics (eqs. 14-27) satisfies every equation it eliminates.

The merged-object formulation (object folded into arm 1, the other grasp wrenches as Lagrange
multipliers) is checked against the un-merged equations, each evaluated independently:

* every arm's eq. (10), ``I_m ddq_m = Re_m + tau_m - J_m^T F_m``, with :func:`arm_dynamics` alone;
* the object's Newton-Euler equation (11), ``Y = [m (a_C - g); K alpha + w x K w] = sum_m W_m F_m``,
  with the object's acceleration from second finite differences of its pose along the motion;
* the grasp constraints: the loop residual stays zero to second order along
  ``q(t) = q + t dq + t^2/2 ddq`` (velocity and acceleration constraints, eqs. 16, 23-24);
* energy: ``E(t) - E(0) = integral of tau . dq`` in simulations; the result does not depend on
  which arm is "arm 1".
"""

from __future__ import annotations

import numpy as np
import pytest
from core_fixtures import (
    assert_close,
    assert_small,
    consistent_state,
    derivatives_fd,
    gravity_plane_system,
    paper_dict,
    paper_system,
    rotation_derivatives_fd,
    spatial_pair_dict,
    spatial_pair_system,
    three_arm_dict,
    three_arm_system,
)

from coop_dynamics.dynamics.closed_chain import (
    chain_terms,
    constraint_jacobian,
    forward_dynamics,
    kinetic_energy,
    potential_energy,
    project_velocity,
)
from coop_dynamics.dynamics.gibbs_appell import arm_dynamics
from coop_dynamics.dynamics.simulation import simulate
from coop_dynamics.model.config import system_from_dict
from coop_dynamics.model.kinematics import (
    end_effector_poses,
    loop_closure_error,
    loop_closure_residual,
    object_poses_from_arms,
)

SYSTEMS = [
    ("paper, gravity in the plane", gravity_plane_system),
    ("paper, horizontal", paper_system),
    ("three arms", three_arm_system),
    ("spatial pair", spatial_pair_system),
]
IDS = [s[0] for s in SYSTEMS]


def _state(system, seed):
    q, dq = consistent_state(system, seed)
    tau = np.random.default_rng(seed + 100).normal(size=system.dof) * 2.0
    return q, dq, tau


def _grasp_vectors(system, q):
    p_c, _ = object_poses_from_arms(system, q)
    return p_c - np.array([p for p, _ in end_effector_poses(system, q)])


def _w_block(sv, rows):
    """W_m [f; n] = [f; n - s x f], reduced to the task rows (built here from the definition)."""
    w = np.eye(6)
    w[3:, :3] = -np.array([np.cross(sv, e) for e in np.eye(3)]).T
    return w[np.ix_(rows, rows)]


def _object_motion_fd(system, q, dq, ddq, arm_index=0, h=1e-3):
    """Object motion along q(t) = q + t dq + t^2/2 ddq through arm ``arm_index``: (v, w, a, alpha), 5-point FD."""
    path = lambda t: q + t * dq + 0.5 * t * t * ddq  # noqa: E731
    v, a = derivatives_fd(lambda t: object_poses_from_arms(system, path(t))[0][arm_index], h)
    w, alpha = rotation_derivatives_fd(lambda t: object_poses_from_arms(system, path(t))[1][arm_index], h)
    return v, w, a, alpha


def _residual_derivatives(system, q, dq, ddq, h=1e-3):
    """First and second time derivatives of the loop residual along q + t dq + t^2/2 ddq (task rows)."""
    path = lambda t: q + t * dq + 0.5 * t * t * ddq  # noqa: E731
    first, second = derivatives_fd(lambda t: loop_closure_residual(system, path(t))[..., list(system.task_rows)], h)
    return first, second


@pytest.mark.parametrize("name,make", SYSTEMS, ids=IDS)
def test_arm_equations_hold_with_the_returned_grasp_wrenches(name, make):
    system = make()
    q, dq, tau = _state(system, 1)
    st = forward_dynamics(system, q, dq, tau)
    rows = list(system.task_rows)
    assert st.ddq.shape == (system.dof,) and st.grasp_wrenches.shape == (len(system.arms), system.task_dim)
    for m, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
        dyn = arm_dynamics(arm, q[sl], dq[sl], system.gravity)
        lhs = dyn.inertia @ st.ddq[sl]
        rhs = dyn.remaining + tau[sl] - dyn.jacobian[rows].T @ st.grasp_wrenches[m]
        assert_close(lhs, rhs, 1e-10, f"{name}: eq. (10) of arm {m + 1}", scale=max(1.0, np.max(np.abs(tau))))


@pytest.mark.parametrize("name,make", SYSTEMS, ids=IDS)
def test_object_equation_and_acceleration_constraint(name, make):
    system = make()
    q, dq, tau = _state(system, 2)
    st = forward_dynamics(system, q, dq, tau)
    rows = list(system.task_rows)
    # the object's motion through every arm: they agree (the grasps are welds), and match the model's
    v0, w0, a0, al0 = _object_motion_fd(system, q, dq, st.ddq, 0)
    acc6 = np.r_[a0, al0]
    scale = max(1.0, np.max(np.abs(acc6)))
    assert_close(st.object_acceleration, acc6[rows], 1e-8, f"{name}: object acceleration", scale=scale)
    for m in range(1, len(system.arms)):
        vm, wm, am, alm = _object_motion_fd(system, q, dq, st.ddq, m)
        assert_close(np.r_[vm, wm][rows], np.r_[v0, w0][rows], 1e-8, f"{name}: twist through arm {m + 1}")
        assert_close(np.r_[am, alm][rows], acc6[rows], 1e-8, f"{name}: acceleration through arm {m + 1}", scale=scale)
    # Newton-Euler of the object (eq. 11), written out here
    _, r_c = object_poses_from_arms(system, q)
    k = r_c[0] @ system.obj.inertia @ r_c[0].T
    y6 = np.r_[system.obj.mass * (a0 - system.gravity), k @ al0 + np.cross(w0, k @ w0)]
    assert_close(st.object_wrench, y6[rows], 1e-8, f"{name}: Y", scale=max(1.0, np.max(np.abs(y6))))
    # ... equals the sum of the grasp wrenches moved to C: Y = W F (eq. 12)
    sv = _grasp_vectors(system, q)
    wf = sum(_w_block(sv[m], rows) @ st.grasp_wrenches[m] for m in range(len(system.arms)))
    assert_close(wf, st.object_wrench, 1e-10, f"{name}: W F = Y", scale=max(1.0, np.max(np.abs(y6))))
    # the acceleration constraint, in the model's form and as the second derivative of the loop residual
    terms = chain_terms(system, q, dq)
    lam, gam = constraint_jacobian(system, terms, dq)
    assert_close(lam @ st.ddq, gam, 1e-10, f"{name}: Lambda ddq = gamma", scale=max(1.0, np.max(np.abs(gam))))
    first, second = _residual_derivatives(system, q, dq, st.ddq)
    assert_small(first, 1e-8, f"{name}: d/dt loop residual")
    assert_small(second, 1e-7 * scale, f"{name}: d2/dt2 loop residual")


def test_the_constraint_is_not_trivially_satisfied():
    """Guard for the test above: a wrong ddq (the unconstrained arms' accelerations) violates it clearly."""
    system = paper_system()
    q, dq, tau = _state(system, 3)
    free = np.concatenate(
        [
            np.linalg.solve(d.inertia, d.remaining + tau[sl])
            for d, sl in (
                (arm_dynamics(a, q[sl], dq[sl], system.gravity), sl) for a, sl in zip(system.arms, system.arm_slices)
            )
        ]
    )
    _, second = _residual_derivatives(system, q, dq, free)
    assert np.max(np.abs(second)) > 1e-2


@pytest.mark.parametrize("name,make", SYSTEMS, ids=IDS)
def test_velocity_projection(name, make):
    system = make()
    q, _ = consistent_state(system, 4)
    raw = np.random.default_rng(5).normal(size=system.dof)
    dq = project_velocity(system, q, raw)
    lam, _ = constraint_jacobian(system, chain_terms(system, q, dq), dq)
    assert_small(lam @ dq, 1e-12, f"{name}: Lambda dq")
    first, _ = _residual_derivatives(system, q, dq, np.zeros(system.dof))
    assert_small(first, 1e-8, f"{name}: d/dt loop residual")
    assert_close(project_velocity(system, q, dq), dq, 1e-12, "idempotent")
    assert np.max(np.abs(lam @ raw)) > 1e-2  # the raw rates were not consistent: the test means something


@pytest.mark.parametrize("name,make", SYSTEMS, ids=IDS)
def test_kinetic_and_potential_energy(name, make):
    """kinetic_energy = arms' 1/2 dq^T I dq + the object's 1/2 (m v^2 + w^T K w) from FD of its pose."""
    system = make()
    q, dq = consistent_state(system, 6)
    arms = sum(
        0.5 * dq[sl] @ arm_dynamics(a, q[sl], dq[sl], system.gravity).inertia @ dq[sl]
        for a, sl in zip(system.arms, system.arm_slices)
    )
    v, w, _, _ = _object_motion_fd(system, q, dq, np.zeros(system.dof))
    _, r_c = object_poses_from_arms(system, q)
    k = r_c[0] @ system.obj.inertia @ r_c[0].T
    if system.workspace == "planar":
        w = np.array([0.0, 0.0, w[2]])
        v = np.array([v[0], v[1], 0.0])
    obj = 0.5 * system.obj.mass * v @ v + 0.5 * w @ k @ w
    assert float(kinetic_energy(system, q, dq)) == pytest.approx(arms + obj, rel=1e-8)
    # potential: - sum m g . c over the links and the object
    from coop_dynamics.model.kinematics import arm_frames

    pe = -sum(
        link.mass * arm_frames(a, q[sl]).com[i] @ system.gravity
        for a, sl in zip(system.arms, system.arm_slices)
        for i, link in enumerate(a.links)
    )
    p_c, _ = object_poses_from_arms(system, q)
    pe -= system.obj.mass * p_c[0] @ system.gravity
    assert float(potential_energy(system, q)) == pytest.approx(pe, rel=1e-12, abs=1e-12)


def _energy(system, traj):
    return kinetic_energy(system, traj.q, traj.dq) + potential_energy(system, traj.q)


@pytest.fixture(scope="module")
def falling_run():
    """Constant torques (Table 1) with gravity in the plane: the chain falls, gravity does work."""
    system = gravity_plane_system()
    return system, simulate(system, None, 0.2, 1e-3)


def test_loop_stays_closed_in_simulation(falling_run):
    system, traj = falling_run
    assert loop_closure_error(system, traj.q) <= 1e-9
    assert np.max(np.abs(traj.q[-1] - traj.q[0])) > 0.05  # it really moved


def test_energy_balance_with_constant_torques_and_gravity(falling_run):
    """E(t) - E(0) = integral tau . dq dt = tau . (q(t) - q(0)) for constant torques."""
    system, traj = falling_run
    e = _energy(system, traj)
    work = (traj.q - traj.q[0]) @ system.constant_torques
    scale = max(np.max(kinetic_energy(system, traj.q, traj.dq)), np.ptp(potential_energy(system, traj.q)))
    assert scale > 10.0  # tens of joules exchanged between potential and kinetic energy
    assert np.max(np.abs(e - e[0] - work)) <= 1e-8 * scale
    assert np.max(np.abs(work)) > 1e-2  # the torques did measurable work


def test_energy_is_conserved_without_torques_and_in_plane_gravity():
    """Horizontal plane (gravity along -z does no work), no torques, a loop-consistent initial velocity."""
    system = paper_system()
    dq0 = project_velocity(system, system.initial_positions, np.random.default_rng(7).normal(size=system.dof))
    traj = simulate(system, np.zeros(system.dof), 0.5, 1e-3, dq0=dq0)
    e = _energy(system, traj)
    assert e[0] > 0.1
    assert np.max(np.abs(e - e[0])) <= 1e-8 * e[0]
    assert loop_closure_error(system, traj.q) <= 1e-9
    assert np.max(np.abs(traj.dq[-1] - traj.dq[0])) > 1e-2  # the motion is not trivial (rates change)


@pytest.mark.parametrize(
    "make,duration", [(three_arm_system, 0.1), (spatial_pair_system, 0.04)], ids=["three arms", "spatial"]
)
def test_energy_balance_other_systems(make, duration):
    system = make()
    q0, dq0 = consistent_state(system, 8, dq_scale=0.5)
    traj = simulate(system, system.constant_torques, duration, 1e-3, q0=q0, dq0=dq0)
    e = _energy(system, traj)
    work = (traj.q - traj.q[0]) @ system.constant_torques
    scale = max(np.max(kinetic_energy(system, traj.q, traj.dq)), np.ptp(potential_energy(system, traj.q)), 1e-3)
    assert np.max(np.abs(e - e[0] - work)) <= 1e-8 * scale
    assert loop_closure_error(system, traj.q) <= 1e-9


def _reordered(dict_fn, order):
    d = dict_fn()
    d["arms"] = [d["arms"][k] for k in order]
    return system_from_dict(d)


@pytest.mark.parametrize(
    "name,make,dict_fn,order",
    [
        ("paper", gravity_plane_system, lambda: {**paper_dict(), "gravity": [0.0, -9.81, 0.0]}, [1, 0]),
        ("three arms", three_arm_system, three_arm_dict, [2, 0, 1]),
        ("spatial", spatial_pair_system, spatial_pair_dict, [1, 0]),
    ],
    ids=["paper", "three arms", "spatial"],
)
def test_forward_dynamics_does_not_depend_on_which_arm_is_arm_one(name, make, dict_fn, order):
    system = make()
    other = _reordered(dict_fn, order)
    q, dq, tau = _state(system, 9)
    perm = np.concatenate([np.arange(system.dof)[system.arm_slices[k]] for k in order])
    assert other.joint_names == tuple(system.joint_names[i] for i in perm)
    a = forward_dynamics(system, q, dq, tau)
    b = forward_dynamics(other, q[perm], dq[perm], tau[perm])
    assert_close(b.ddq, a.ddq[perm], 1e-9, f"{name}: ddq permuted")
    assert_close(
        b.grasp_wrenches,
        a.grasp_wrenches[order],
        1e-9,
        f"{name}: grasp wrenches permuted",
        scale=max(1.0, np.max(np.abs(a.grasp_wrenches))),
    )
    assert_close(b.object_wrench, a.object_wrench, 1e-9, f"{name}: Y", scale=max(1.0, np.max(np.abs(a.object_wrench))))


def test_batched_forward_dynamics_equals_single():
    system = three_arm_system()
    states = [_state(system, s) for s in range(4)]
    q, dq, tau = (np.array(x) for x in zip(*states))
    batch = forward_dynamics(system, q, dq, tau)
    for k in range(4):
        one = forward_dynamics(system, q[k], dq[k], tau[k])
        assert_close(batch.ddq[k], one.ddq, 1e-12, "ddq")
        assert_close(batch.grasp_wrenches[k], one.grasp_wrenches, 1e-11, "F")
