"""coop_dynamics.dynamics.trajectory: object paths, and the closed-chain IK that turns them into joint motion."""

from __future__ import annotations

import re

import numpy as np
import pytest
from core_fixtures import (
    assert_close,
    derivatives_fd,
    paper_dict,
    paper_run,
    paper_system,
    rotation_derivatives_fd,
    spatial_pair_system,
    three_arm_system,
)

from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik
from coop_dynamics.dynamics.trajectory import ObjectPath, object_path_from_joints, quintic_path
from coop_dynamics.errors import SingularConfigurationError, TrajectoryError
from coop_dynamics.model.config import system_from_dict
from coop_dynamics.model.kinematics import loop_closure_error, object_pose, object_poses_from_arms
from coop_dynamics.model.rotations import axis_angle_matrix, rotation_log


def test_object_path_of_a_simulated_run_matches_the_object_pose():
    system, traj = paper_system(), paper_run()
    path = object_path_from_joints(system, traj)
    p, r = object_pose(system, traj.q)
    assert_close(path.position, p, 1e-14, "position")
    assert_close(path.rotation, r, 1e-14, "rotation")
    # velocity and acceleration: differences of the sampled pose (dt = 5 ms; the motion is slow and smooth)
    dt = traj.t[1] - traj.t[0]
    v_fd = (path.position[2:] - path.position[:-2]) / (2 * dt)
    a_fd = (path.position[2:] - 2 * path.position[1:-1] + path.position[:-2]) / dt**2
    assert_close(path.velocity[1:-1, :3], v_fd, 1e-5, "v_C", scale=np.max(np.abs(path.velocity[:, :3])))
    assert_close(path.acceleration[1:-1, :3], a_fd, 1e-4, "a_C", scale=np.max(np.abs(path.acceleration[:, :3])))
    yaw = np.unwrap(np.arctan2(path.rotation[:, 1, 0], path.rotation[:, 0, 0]))
    assert_close(
        path.velocity[1:-1, 5], (yaw[2:] - yaw[:-2]) / (2 * dt), 1e-5, "w_z", scale=np.max(np.abs(path.velocity[:, 5]))
    )


@pytest.mark.parametrize(
    "make", [paper_system, three_arm_system, spatial_pair_system], ids=["paper", "three", "spatial"]
)
def test_ik_of_the_object_path_reproduces_the_joint_motion(make):
    """object_path_from_joints -> closed_chain_ik gives back q, dq, ddq (to 1e-9) of a simulated run."""
    from core_fixtures import consistent_state

    from coop_dynamics.dynamics.simulation import simulate

    system = make()
    if make is paper_system:
        traj = paper_run()
    else:
        q0, dq0 = consistent_state(system, 60, dq_scale=0.5)
        traj = simulate(system, system.constant_torques, 0.02, 0.005, q0=q0, dq0=dq0)
    path = object_path_from_joints(system, traj)
    back = closed_chain_ik(system, path, q_start=traj.q[0])
    assert back.joint_names == system.joint_names
    assert_close(back.q, traj.q, 1e-9, "q")
    assert_close(back.dq, traj.dq, 1e-9, "dq")
    assert_close(back.ddq, traj.ddq, 1e-9, "ddq", scale=max(1.0, np.max(np.abs(traj.ddq))))
    assert loop_closure_error(system, back.q) <= 1e-11


def _spatial_move():
    p0, r0 = np.array([0.3, -0.2, 0.5]), axis_angle_matrix(np.array([0.0, 0.6, 0.8]), 0.4)
    p1, r1 = p0 + np.array([0.2, 0.1, -0.3]), axis_angle_matrix(np.array([1.0, 2.0, -2.0]) / 3.0, 2.0) @ r0
    return p0, r0, p1, r1


def test_quintic_path_endpoints():
    p0, r0, p1, r1 = _spatial_move()
    path = quintic_path(p0, r0, p1, r1, duration=1.2, dt=0.01, hold=0.3)
    assert len(path) == 151 and path.t[0] == 0.0 and path.t[-1] == pytest.approx(1.5)
    end = int(round(1.2 / 0.01))
    assert_close(path.position[0], p0, 1e-15, "start")
    assert_close(path.rotation[0], r0, 1e-15, "start rotation")
    for k in range(end, len(path)):  # at the end of the move and while holding
        assert_close(path.position[k], p1, 1e-14, "end pose")
        assert_close(path.rotation[k], r1, 1e-14, "end rotation")
        assert_close(path.velocity[k], np.zeros(6), 1e-13, "at rest")
        assert_close(path.acceleration[k], np.zeros(6), 1e-12, "no acceleration")
    assert_close(path.velocity[0], np.zeros(6), 0, "starts at rest")
    assert_close(path.acceleration[0], np.zeros(6), 0, "starts without acceleration")
    assert np.max(np.abs(path.velocity)) > 0.1  # it does move in between
    # rotations stay proper
    assert_close(
        path.rotation @ np.swapaxes(path.rotation, -1, -2),
        np.broadcast_to(np.eye(3), path.rotation.shape),
        1e-14,
        "orthonormal",
    )
    shifted = quintic_path(p0, r0, p1, r1, 1.2, 0.01, start_time=2.0)
    assert shifted.t[0] == 2.0


def test_quintic_velocity_and_acceleration_are_the_derivatives_of_the_pose():
    p0, r0, p1, r1 = _spatial_move()
    duration = 1.3  # not 1: a missing 1/duration must show
    for t in (0.1, 0.37, 0.65, 1.05):
        pose = lambda s, t=t: _sample(p0, r0, p1, r1, duration, t + s)  # noqa: E731
        v, a = derivatives_fd(lambda s: pose(s)[0], 1e-3)
        w, alpha = rotation_derivatives_fd(lambda s: pose(s)[1], 1e-3)
        _, _, vel, acc = pose(0.0)
        assert_close(vel, np.r_[v, w], 1e-9, f"t = {t}: twist = d/dt pose")
        assert_close(acc, np.r_[a, alpha], 1e-7, f"t = {t}: acceleration = d/dt twist")


def _sample(p0, r0, p1, r1, duration, t):
    """The quintic path's sample at time t (a grid whose step divides t)."""
    # a grid with dt = t / k for an integer k, so that t is its sample k
    k = 50
    path = quintic_path(p0, r0, p1, r1, duration, t / k)
    return path.position[k], path.rotation[k], path.velocity[k], path.acceleration[k]


def test_quintic_rotation_is_about_a_fixed_axis():
    p0, r0, p1, r1 = _spatial_move()
    path = quintic_path(p0, r0, p1, r1, 1.0, 0.05)
    axis = rotation_log(r1 @ r0.T)
    for k in range(1, len(path) - 1):
        rel = rotation_log(path.rotation[k] @ r0.T)
        assert np.linalg.norm(np.cross(rel, axis)) < 1e-12 * max(1.0, np.linalg.norm(rel))


def test_quintic_bad_arguments():
    p0, r0, p1, r1 = _spatial_move()
    for dur, dt in ((0.0, 0.01), (1.0, 0.0), (-1.0, 0.01)):
        with pytest.raises(TrajectoryError):
            quintic_path(p0, r0, p1, r1, dur, dt)


def test_ik_of_a_quintic_move_closes_the_loop_and_is_consistent():
    """A move planned for the object: the joint motion keeps the loop closed and moves the object as planned."""
    system = paper_system()
    p0, r0 = object_pose(system, system.initial_positions)
    path = quintic_path(
        p0, r0, p0 + np.array([0.05, -0.04, 0.0]), axis_angle_matrix(np.array([0, 0, 1.0]), 0.1) @ r0, 0.4, 0.02
    )
    traj = closed_chain_ik(system, path)
    assert loop_closure_error(system, traj.q) <= 1e-11
    back = object_path_from_joints(system, traj)
    assert_close(back.position, path.position, 1e-11, "position")
    assert_close(back.velocity[:, [0, 1, 5]], path.velocity[:, [0, 1, 5]], 1e-10, "twist")
    assert_close(back.acceleration[:, [0, 1, 5]], path.acceleration[:, [0, 1, 5]], 1e-9, "acceleration")
    # each arm's object pose follows the path (not only arm 1's)
    ps, _ = object_poses_from_arms(system, traj.q)
    assert_close(ps[:, 1], path.position, 1e-11, "through arm 2")


def test_unreachable_pose_raises_trajectory_error_naming_the_sample():
    system = paper_system()
    p0, r0 = object_pose(system, system.initial_positions)
    path = quintic_path(p0, r0, p0 + np.array([0.0, 1.5, 0.0]), r0, 1.0, 0.05)  # lifts the bar 1.5 m: out of reach
    with pytest.raises(TrajectoryError) as info:
        closed_chain_ik(system, path)
    msg = str(info.value)
    m = re.search(r"sample (\d+) \(t = ([0-9.]+) s\)", msg)
    assert m, msg
    i = int(m.group(1))
    assert float(m.group(2)) == pytest.approx(path.t[i], abs=1e-4)
    assert "arm" in msg
    # the named sample really is (nearly) beyond the reach of an arm: the tips must be within 1.25 m of a base
    reach = 0.6 + 0.6 + 0.05
    tip_targets = path.position[i] + np.array([[-0.2, 0, 0], [0.2, 0, 0]])
    bases = np.array([arm.base_position for arm in system.arms])
    assert np.max(np.linalg.norm(tip_targets - bases, axis=1)) > reach - 0.05
    # and the samples before it were solvable
    ok = closed_chain_ik(
        system, ObjectPath(path.t[:i], path.position[:i], path.rotation[:i], path.velocity[:i], path.acceleration[:i])
    )
    assert len(ok) == i


def test_singular_jacobian_raises_singular_configuration_error():
    """Arm 1 with its elbow straight (q2 = 0): det J = L1 L2 sin(q2) = 0."""
    d = paper_dict()
    d["arms"][0]["initial_positions_deg"] = [60.0, 0.0, -60.0]
    for arm in d["arms"]:
        del arm["grasp"]
    d["grasps"] = "midpoint"
    d["arms"][1]["base"]["xyz"] = [1.5, 0.0, 0.0]
    system = system_from_dict(d)
    q0 = system.initial_positions
    p, r = object_pose(system, q0)
    path = ObjectPath(np.array([0.0, 0.1]), np.array([p, p]), np.array([r, r]), np.zeros((2, 6)), np.zeros((2, 6)))
    with pytest.raises(SingularConfigurationError) as info:
        closed_chain_ik(system, path, q_start=q0)
    assert info.value.what == "J[arm1]" and info.value.sample in (0, 1)
    assert "arm1" in str(info.value) and "singular" in str(info.value)
    # the same request away from the singularity is fine
    d["arms"][0]["initial_positions_deg"] = [60.0, 20.0, -80.0]
    fine = system_from_dict(d)
    p, r = object_pose(fine, fine.initial_positions)
    ok = closed_chain_ik(fine, ObjectPath(np.array([0.0]), p[None], r[None], np.zeros((1, 6)), np.zeros((1, 6))))
    assert_close(ok.q[0], fine.initial_positions, 1e-9, "IK at the initial pose")


def test_path_rates_of_a_quintic_move_converge_to_its_twists():
    """Poses only -> twists and accelerations by differences: the quintic's own (closed form)
    to O(dt^2) inside, with the error falling ~4x when dt halves."""
    from coop_dynamics.dynamics.trajectory import path_rates, quintic_path
    from coop_dynamics.model.rotations import rotation_exp

    p0, r0 = np.array([0.3, 0.1, 0.2]), rotation_exp(np.array([0.1, -0.2, 0.3]))
    p1, r1 = p0 + np.array([0.05, -0.02, 0.03]), r0 @ rotation_exp(np.array([0.0, 0.2, -0.1]))
    errors = []
    for dt in (0.02, 0.01):
        path = quintic_path(p0, r0, p1, r1, 1.0, dt)
        vel, acc = path_rates(path.t, path.position, path.rotation)
        inner = slice(2, -2)
        errors.append(
            (np.max(np.abs(vel[inner] - path.velocity[inner])), np.max(np.abs(acc[inner] - path.acceleration[inner])))
        )
        assert errors[-1][0] < 5e-3 * np.max(np.abs(path.velocity))
    assert errors[1][0] < 0.35 * errors[0][0] and errors[1][1] < 0.35 * errors[0][1], errors


def test_path_rates_are_exact_for_a_constant_twist():
    from coop_dynamics.dynamics.trajectory import path_rates
    from coop_dynamics.model.rotations import rotation_exp

    t = np.array([0.0, 0.1, 0.25, 0.3])  # uneven
    v, w = np.array([0.1, -0.2, 0.05]), np.array([0.0, 0.3, -0.1])
    pos = t[:, None] * v
    rot = rotation_exp(t[:, None] * w)
    vel, acc = path_rates(t, pos, rot)
    np.testing.assert_allclose(vel, np.tile(np.concatenate([v, w]), (4, 1)), atol=1e-12)
    np.testing.assert_allclose(acc, 0.0, atol=1e-10)
