"""coop_dynamics.control.controller: the object-level computed-torque step.

With zero gains and the motion's own object path as reference, the step must return exactly the
motion's joint accelerations and the inverse-dynamics torques; with gains, a pose or velocity
error must produce an object acceleration that corrects it (checked on the joint accelerations
returned, through the arms' kinematics, not on the commanded value alone).
"""

from __future__ import annotations

import numpy as np
import pytest
from core_fixtures import (
    assert_close,
    assert_small,
    consistent_state,
    paper_dict,
    paper_run,
    paper_system,
    rot_z,
    spatial_pair_system,
)

from coop_dynamics.control.controller import Controller, control_step, joint_accelerations, pose_error
from coop_dynamics.dynamics.closed_chain import chain_terms, constraint_jacobian
from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.dynamics.trajectory import object_path_from_joints
from coop_dynamics.errors import SingularConfigurationError
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.config import system_from_dict

ZERO = np.zeros(6)


@pytest.fixture(scope="module")
def run():
    system, traj = paper_system(), paper_run()
    return system, traj, object_path_from_joints(system, traj)


@pytest.mark.parametrize("method", ["zero_internal", "optimal"])
def test_zero_gains_on_the_motions_own_path_give_its_accelerations_and_torques(run, method):
    system, traj, path = run
    weights = np.array([1.0, 2.0, 1.0, 0.5, 1.0, 3.0]) if method == "optimal" else None
    scale = max(1e-3, np.max(np.abs(traj.ddq)))
    for k in range(0, len(traj.t), 10):
        out = control_step(
            system,
            traj.q[k],
            traj.dq[k],
            path.position[k],
            path.rotation[k],
            path.velocity[k],
            path.acceleration[k],
            ZERO,
            ZERO,
            method,
            weights,
        )
        assert_close(out.ddq, traj.ddq[k], 1e-8, f"sample {k}: ddq", scale=scale)
        ref = inverse_dynamics(system, traj.q[k], traj.dq[k], traj.ddq[k], method, weights)
        assert_close(
            out.result.tau,
            ref.tau,
            1e-8,
            f"sample {k}: tau = inverse_dynamics'",
            scale=max(1e-3, np.max(np.abs(ref.tau))),
        )
        assert_small(out.error, 1e-12, "no pose error on the own path")
        assert_close(out.object.position, path.position[k], 1e-14, "object position")
        assert_close(out.object.velocity, path.velocity[k], 1e-12, "object twist")
        assert out.jacobian_condition >= 1.0


def _object_acceleration(system, q, dq, ddq):
    """The object's 6-D acceleration produced by joint accelerations (through arm 1, eq. 13)."""
    one = Trajectory(np.zeros(1), q[None], dq[None], ddq[None], system.joint_names)
    return object_path_from_joints(system, one).acceleration[0]


@pytest.mark.parametrize("axis,delta", [(0, 0.01), (1, -0.02), (5, 0.03)], ids=["+x", "-y", "+theta"])
def test_a_pose_error_produces_a_corrective_acceleration(axis, delta):
    system = paper_system()
    q, dq = system.initial_positions, np.zeros(system.dof)
    terms = chain_terms(system, q, dq)
    p = terms.arms[0].frames.ee_position + terms.s[0]
    r = terms.object_rotation
    p_ref, r_ref = p.copy(), r.copy()
    if axis < 3:
        p_ref[axis] += delta
    else:
        r_ref = rot_z(delta) @ r
    kp = np.full(6, 25.0)
    out = control_step(system, q, dq, p_ref, r_ref, ZERO, ZERO, kp, ZERO)
    e = np.zeros(6)
    e[axis] = delta
    assert_close(out.error, e, 1e-12, "pose error [p_ref - p; log(R_ref R^T)]")
    achieved = _object_acceleration(system, q, dq, out.ddq)
    rows = [0, 1, 5]
    assert_close(achieved[rows], (kp * e)[rows], 1e-9, "a = K_p e, through the arms")
    assert achieved[axis] * delta > 0  # towards the reference
    lam, gam = constraint_jacobian(system, terms, dq)
    assert_close(lam @ out.ddq, gam, 1e-10, "both arms stay on the object")


def test_a_velocity_error_is_damped():
    system = paper_system()
    q, dq = consistent_state(system, 70, q_noise=0.0, dq_scale=0.5)
    terms = chain_terms(system, q, dq)
    p = terms.arms[0].frames.ee_position + terms.s[0]
    out = control_step(system, q, dq, p, terms.object_rotation, ZERO, ZERO, ZERO, np.full(6, 8.0))
    v = out.object.velocity
    achieved = _object_acceleration(system, q, dq, out.ddq)
    rows = [0, 1, 5]
    assert np.linalg.norm(v[rows]) > 1e-3
    assert_close(achieved[rows], -8.0 * v[rows], 1e-9, "a = -K_d v")
    assert achieved[rows] @ v[rows] < 0


def test_pose_error_sign_convention_in_space():
    rng = np.random.default_rng(71)
    p, p_ref = rng.normal(size=(2, 3))
    r = rot_z(0.3)
    k = np.array([0.36, 0.48, 0.8])
    from coop_dynamics.model.rotations import axis_angle_matrix

    r_ref = axis_angle_matrix(k, 0.2) @ r
    e = pose_error(p_ref, r_ref, p, r)
    assert_close(e, np.r_[p_ref - p, 0.2 * k], 1e-14, "e")


def test_spatial_control_step_tracks_its_own_motion():
    system = spatial_pair_system()
    q, dq = consistent_state(system, 72, dq_scale=0.5)
    from coop_dynamics.dynamics.closed_chain import forward_dynamics

    ddq = forward_dynamics(system, q, dq, np.random.default_rng(73).normal(size=system.dof)).ddq
    path = object_path_from_joints(system, Trajectory(np.zeros(1), q[None], dq[None], ddq[None], system.joint_names))
    out = control_step(
        system,
        q,
        dq,
        path.position[0],
        path.rotation[0],
        path.velocity[0],
        path.acceleration[0],
        np.full(6, 10.0),
        np.full(6, 3.0),
        "optimal",
    )
    assert_close(out.ddq, ddq, 1e-8, "ddq", scale=max(1.0, np.max(np.abs(ddq))))
    assert_close(out.result.tau, inverse_dynamics(system, q, dq, ddq, "optimal").tau, 1e-8, "tau")


def test_singular_arm_raises():
    d = paper_dict()
    d["arms"][0]["initial_positions_deg"] = [60.0, 0.0, -60.0]  # arm 1's elbow straight: det J = 0
    for arm in d["arms"]:
        del arm["grasp"]
    d["grasps"] = "midpoint"
    d["arms"][1]["base"]["xyz"] = [1.5, 0.0, 0.0]
    system = system_from_dict(d)
    q, dq = system.initial_positions, np.zeros(system.dof)
    with pytest.raises(SingularConfigurationError, match=r"J\[arm1\]"):
        joint_accelerations(system, chain_terms(system, q, dq), dq, np.zeros(6))


def test_controller_settings_are_validated_atomically():
    system = paper_system()
    ctl = Controller(system, method="optimal", weights=np.full(6, 2.0), kp=5.0, kd=1.0)
    with pytest.raises(ValueError, match="bogus"):
        ctl.configure(method="bogus", kp=99.0)
    with pytest.raises(ValueError, match="joint_weights"):
        ctl.configure(weights=[1.0, 2.0], kd=99.0)
    assert ctl.method == "optimal"
    assert_close(ctl.weights, np.full(6, 2.0), 0, "weights kept")
    assert_close(ctl.kp, np.full(6, 5.0), 0, "kp kept")
    assert_close(ctl.kd, np.full(6, 1.0), 0, "kd kept")
