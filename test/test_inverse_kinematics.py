"""coop_dynamics.dynamics.inverse_kinematics: the closed-chain IK, compiled and numpy, against each other and
against Pinocchio's forward kinematics of the URDF arms; its failures and the joint position limits."""

from __future__ import annotations

import os

import numpy as np
import pytest
from core_fixtures import REPO_ROOT, assert_close, paper_system

from coop_dynamics.dynamics import kernel
from coop_dynamics.dynamics.inverse_kinematics import (
    InverseKinematicsError,
    JointLimitError,
    closed_chain_ik,
    closed_chain_ik_reference,
)
from coop_dynamics.dynamics.trajectory import ObjectPath, quintic_path
from coop_dynamics.errors import ConfigError, NonFiniteError, SingularConfigurationError
from coop_dynamics.model.config import load_system, system_from_dict
from coop_dynamics.model.kinematics import loop_closure_error, object_pose
from coop_dynamics.model.rotations import rotation_exp

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
pytestmark = pytest.mark.skipif(kernel._ck is None and not IN_CI, reason="the C extension is not built here")

SHIPPED = sorted(p.stem for p in (REPO_ROOT / "config").glob("*.yaml") if not p.stem.endswith("_node"))
#: a small move of each shipped system's object (m; the rotation below): within every arm's reach and limits
MOVES = {"paper": [0.02, 0.02, 0.0], "three_arm_planar": [0.01, 0.01, 0.0]}
_SYSTEMS: dict = {}


def shipped(name: str):
    if name not in _SYSTEMS:
        _SYSTEMS[name] = load_system(REPO_ROOT / "config" / f"{name}.yaml")
    return _SYSTEMS[name]


def move_path(system, duration=0.3, dt=0.005, move=None, turn=0.1, hold=0.0):
    """A quintic move of the object from its initial pose (world frame; the turn about z)."""
    p0, r0 = object_pose(system, system.initial_positions)
    d = np.array(MOVES.get(system.name, [0.03, -0.01, 0.02]) if move is None else move, dtype=float)
    return quintic_path(p0, r0, p0 + d, rotation_exp(np.array([0.0, 0.0, turn])) @ r0, duration, dt, hold=hold)


def test_every_shipped_config_is_covered():
    assert set(SHIPPED) >= {"paper", "spatial_box", "three_arm_planar", "two_pandas", "two_ur5", "urdf_two_arms"}


@pytest.mark.parametrize("name", SHIPPED)
def test_compiled_ik_equals_the_numpy_reference(name):
    """Joints to 1e-9 rad, rates and accelerations to 1e-9 relative, on every shipped system (a quintic move
    with a hold: predictor, corrector and the rates of eqs. 13-16 at rest and in motion)."""
    system = shipped(name)
    path = move_path(system, 0.3, 0.005, hold=0.05)
    got, ref = closed_chain_ik(system, path), closed_chain_ik_reference(system, path)
    assert_close(got.q, ref.q, 1e-9, "q", scale=1.0)
    assert_close(got.dq, ref.dq, 1e-9, "dq")
    assert_close(got.ddq, ref.ddq, 1e-9, "ddq")
    assert got.joint_names == system.joint_names
    assert loop_closure_error(system, got.q) <= 1e-11
    assert np.max(np.abs(got.dq)) > 1e-3  # it does move


@pytest.mark.parametrize("name", SHIPPED)
def test_rates_are_the_derivatives_of_the_joint_path(name):
    """dq and ddq of the grasp kinematics (eqs. 13-16) against central differences of the solved q and dq:
    the differences' error is O(dt^2), so it falls ~4x when dt halves and is small at 1 ms (an error in J,
    W^T, beta or J-dot q-dot leaves an O(1) gap that does not fall)."""
    system = shipped(name)
    errors = []
    for dt in (2e-3, 1e-3):
        traj = closed_chain_ik(system, move_path(system, 0.4, dt))
        dq_fd = (traj.q[2:] - traj.q[:-2]) / (2 * dt)
        ddq_fd = (traj.dq[2:] - traj.dq[:-2]) / (2 * dt)
        errors.append(
            (
                np.max(np.abs(traj.dq[1:-1] - dq_fd)) / np.max(np.abs(traj.dq)),
                np.max(np.abs(traj.ddq[1:-1] - ddq_fd)) / np.max(np.abs(traj.ddq)),
            )
        )
    (e_dq2, e_ddq2), (e_dq1, e_ddq1) = errors
    assert e_dq1 < 1e-4 and e_ddq1 < 1e-3, errors
    assert e_dq1 < 0.3 * e_dq2 and e_ddq1 < 0.3 * e_ddq2, errors


def _pinocchio_tips(system, q):
    """World poses (T, r, 4, 4) of every arm's TCP by Pinocchio's FK of the URDF file itself (no coop_dynamics
    kinematics): the arm's base placement from the config times the URDF's chain."""
    import pinocchio as pin

    from coop_dynamics.model.urdf import resolve_package_uri

    urdf = resolve_package_uri("package://example-robot-data/robots/panda_description/urdf/panda.urdf", "urdf", None)
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    tcp = model.getFrameId("panda_hand_tcp")
    out = np.empty((len(q), len(system.arms), 4, 4))
    for a, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
        base = np.eye(4)
        base[:3, :3], base[:3, 3] = arm.base_rotation, arm.base_position
        for i, qi in enumerate(q):
            pin.framesForwardKinematics(model, data, np.concatenate([qi[sl], np.zeros(model.nq - 7)]))
            out[i, a] = base @ data.oMf[tcp].homogeneous
    return out


def test_two_pandas_loop_and_path_by_pinocchio_fk_of_the_urdf():
    """Independent check on two 7-joint Pandas: Pinocchio's FK of panda.urdf at the solved joints keeps the
    two TCPs' relative pose constant (<= 1e-10: the loop is closed) and carries the object along the path
    (the grasp taken from Pinocchio's own FK at the first sample)."""
    system = shipped("two_pandas")
    path = move_path(system, 0.5, 0.01, move=[0.04, -0.02, 0.03], turn=0.15)
    traj = closed_chain_ik(system, path)
    tips = _pinocchio_tips(system, traj.q)
    rel = np.linalg.inv(tips[:, 0]) @ tips[:, 1]
    assert_close(rel, np.broadcast_to(rel[0], rel.shape), 1e-10, "TCP 2 in TCP 1")
    c = np.tile(np.eye(4), (len(path.t), 1, 1))
    c[:, :3, :3], c[:, :3, 3] = path.rotation, path.position
    grasp = np.linalg.inv(tips[0, 0]) @ c[0]
    obj = tips[:, 0] @ grasp
    assert_close(obj[:, :3, 3], path.position, 1e-10, "object position on the path")
    assert_close(obj[:, :3, :3], path.rotation, 1e-10, "object rotation on the path")
    assert np.ptp(path.position[:, 0]) > 0.03  # the path does go somewhere


def _bar_lifted(system, dy=1.5):
    p0, r0 = object_pose(system, system.initial_positions)
    return quintic_path(p0, r0, p0 + np.array([0.0, dy, 0.0]), r0, 1.0, 0.05)


@pytest.mark.parametrize("solve", [closed_chain_ik, closed_chain_ik_reference], ids=["compiled", "numpy"])
def test_an_unreachable_pose_is_named_with_its_sample_time_and_arm(solve):
    system = paper_system()
    path = _bar_lifted(system)
    with pytest.raises(InverseKinematicsError) as info:
        solve(system, path)
    err = info.value
    assert err.reason == "unreachable" and err.arm == "arm1" and err.sample == 6
    assert err.time == pytest.approx(path.t[6]) and f"sample 6 (t = {path.t[6]:.4f} s)" in str(err)
    assert "out of reach of arm 'arm1'" in str(err)
    # the pose is truly beyond reach: the grasp point of arm 1 farther from its base than its links reach
    arm = system.arms[0]
    tip = path.position[6] - path.rotation[6] @ arm.grasp_rotation.T @ arm.grasp_position
    assert np.linalg.norm(tip - arm.base_position) > 0.6 + 0.6 + 0.05 - 0.05
    ok = solve(
        system, ObjectPath(path.t[:6], path.position[:6], path.rotation[:6], path.velocity[:6], path.acceleration[:6])
    )
    assert len(ok) == 6


@pytest.mark.parametrize("solve", [closed_chain_ik, closed_chain_ik_reference], ids=["compiled", "numpy"])
def test_no_convergence_is_named_and_bounded(solve):
    """A jump the corrector cannot close in the steps allowed: named, and it ends (no hang)."""
    system = shipped("two_pandas")
    path = move_path(system, 0.2, 0.1, move=[0.1, 0.0, 0.05], turn=0.5)  # 3 samples: large jumps
    with pytest.raises(InverseKinematicsError) as info:
        solve(system, path, max_iterations=1)
    assert info.value.reason == "no_convergence" and info.value.sample == 1
    assert "did not converge in 1 iterations" in str(info.value)


@pytest.mark.parametrize("solve", [closed_chain_ik, closed_chain_ik_reference], ids=["compiled", "numpy"])
def test_a_singular_jacobian_is_named_with_its_sample(solve):
    from core_fixtures import paper_dict

    d = paper_dict()
    d["arms"][0]["initial_positions_deg"] = [60.0, 0.0, -60.0]  # arm 1's elbow straight: det J = 0
    for arm in d["arms"]:
        del arm["grasp"]
    d["grasps"] = "midpoint"
    d["arms"][1]["base"]["xyz"] = [1.5, 0.0, 0.0]
    system = system_from_dict(d)
    p, r = object_pose(system, system.initial_positions)
    path = ObjectPath(np.array([0.0, 0.1]), np.array([p, p]), np.array([r, r]), np.zeros((2, 6)), np.zeros((2, 6)))
    with pytest.raises(SingularConfigurationError) as info:
        solve(system, path, q_start=system.initial_positions)
    assert info.value.what == "J[arm1]" and info.value.sample == 0 and info.value.condition_number > 1e8


@pytest.mark.parametrize("solve", [closed_chain_ik, closed_chain_ik_reference], ids=["compiled", "numpy"])
@pytest.mark.parametrize("field", ["position", "rotation", "velocity", "acceleration", "t"])
def test_a_non_finite_path_value_is_refused_with_its_sample(solve, field):
    system = paper_system()
    path = move_path(system, 0.1, 0.01)
    values = {
        f: np.array(getattr(path, f), dtype=float) for f in ("t", "position", "rotation", "velocity", "acceleration")
    }
    values[field][4] = np.nan
    with pytest.raises(NonFiniteError, match="sample 4 of the object path"):
        solve(system, ObjectPath(**values))


def test_the_compiled_ik_refuses_bad_settings_and_sizes():
    system = paper_system()
    path = move_path(system, 0.1, 0.01)
    with pytest.raises(ValueError, match="settings out of range"):
        closed_chain_ik(system, path, tolerance=0.0)
    with pytest.raises(ValueError, match="q_start must hold 6"):
        closed_chain_ik(system, path, q_start=np.zeros(5))


def _panda_lowered(system, dz):
    return move_path(system, 1.0, 0.01, move=[0.0, 0.0, dz], turn=0.0)


@pytest.mark.parametrize("solve", [closed_chain_ik, closed_chain_ik_reference], ids=["compiled", "numpy"])
def test_a_panda_move_through_a_joint_stop_is_refused_naming_the_joint(solve):
    """Lowering the box 30 cm turns each Panda's wrist (joint 6) past its 215 deg stop (URDF <limit upper>):
    refused with the joint, time and value; without the check the same joints are computed (and are past it)."""
    system = shipped("two_pandas")
    path = _panda_lowered(system, -0.3)
    with pytest.raises(JointLimitError) as info:
        solve(system, path)
    err = info.value
    assert err.joint in ("left_panda_joint6", "right_panda_joint6")
    assert err.value > err.upper == pytest.approx(np.radians(215.0), abs=1e-3)
    assert f"t = {err.time:.4f} s" in str(err) and err.joint in str(err) and "upper limit" in str(err)
    free = solve(system, path, check_limits=False)
    j = system.joint_names.index(err.joint)
    first = int(np.argmax(free.q[:, j] > system.upper_limits[j]))
    assert err.sample == first and err.time == pytest.approx(free.t[first]) and err.value == free.q[first, j]
    assert np.all(free.q[:first] <= system.upper_limits + 1e-12) and np.all(free.q[:first] >= system.lower_limits)
    closed_chain_ik(system, _panda_lowered(system, -0.05))  # a smaller move stays inside: accepted


def test_limits_deg_of_a_yaml_arm():
    from core_fixtures import paper_dict

    d = paper_dict()
    d["arms"][0]["limits_deg"] = [[-90, 90], [None, 150], [-180, 180]]
    system = system_from_dict(d)
    np.testing.assert_array_equal(system.arms[0].position_limits, np.radians([[-90, 90], [-np.inf, 150], [-180, 180]]))
    assert np.all(np.isinf(system.arms[1].lower_limits))
    q2 = system.initial_positions[1]
    d["arms"][0]["limits_deg"] = [[-360, 360], [-360, np.degrees(q2) + 0.5], [-360, 360]]
    tight = system_from_dict(d)
    path = move_path(tight, 0.5, 0.01, move=[0.03, 0.03, 0.0], turn=0.0)
    free = closed_chain_ik(tight, path, check_limits=False)
    if np.max(free.q[:, 1]) > q2 + np.radians(0.5):
        with pytest.raises(JointLimitError, match="arm1_joint2"):
            closed_chain_ik(tight, path)
    else:  # the move lowers joint 2: the limit on the other side then binds
        d["arms"][0]["limits_deg"] = [[-360, 360], [np.degrees(q2) - 0.5, 360], [-360, 360]]
        with pytest.raises(JointLimitError, match="arm1_joint2"):
            closed_chain_ik(system_from_dict(d), path)


@pytest.mark.parametrize(
    "bad, match",
    [
        ([[0, 1]], "list of 3"),
        ([[0, 1], [0], [0, 1]], "entry 1 must be a"),
        ([[0, 1], [2, 1], [0, 1]], "lower 2 > upper 1"),
        ([[0, 1], ["a", 1], [0, 1]], "must hold numbers"),
        ("x", "list of 3"),
    ],
)
def test_bad_limits_are_named(bad, match):
    from core_fixtures import paper_dict

    d = paper_dict()
    d["arms"][0]["limits_deg"] = bad
    with pytest.raises(ConfigError, match=match) as info:
        system_from_dict(d)
    assert "limits_deg" in str(info.value)


def test_compiled_ik_in_two_threads_equals_one_thread():
    """Trajectory-sized IK calls in two threads at once give the one-thread answer (no shared state)."""
    from concurrent.futures import ThreadPoolExecutor

    system = shipped("two_ur5")
    paths = [move_path(system, 0.5, 0.002, move=[0.02 * k, 0.0, 0.01], turn=0.05 * k) for k in (1, 2)]
    alone = [closed_chain_ik(system, p).q for p in paths]
    with ThreadPoolExecutor(2) as pool:
        both = list(pool.map(lambda p: closed_chain_ik(system, p).q, paths))
    for a, b in zip(alone, both):
        np.testing.assert_array_equal(a, b)


def test_jacobian_dot_is_the_derivative_of_the_jacobian():
    """J-dot of a 7R Panda arm: central differences of J along q + dq t (1e-7 relative), and J-dot dq is the
    kinematics' J-dot q-dot (the two are computed by different recursions)."""
    from coop_dynamics.dynamics.inverse_kinematics import jacobian_dot
    from coop_dynamics.model.kinematics import arm_frames, end_effector_jacobian, jacobian_dot_qdot

    arm = shipped("two_pandas").arms[0]
    rng = np.random.default_rng(4)
    for _ in range(3):
        q, dq = rng.uniform(-1.5, 1.5, 7), rng.normal(size=7)
        h = 1e-6
        fd = (
            end_effector_jacobian(arm_frames(arm, q + h * dq)) - end_effector_jacobian(arm_frames(arm, q - h * dq))
        ) / (2 * h)
        jd = jacobian_dot(arm_frames(arm, q), dq)
        assert_close(jd, fd, 1e-7, "J-dot", scale=np.max(np.abs(fd)))
        assert_close(jd @ dq, jacobian_dot_qdot(arm_frames(arm, q), dq), 1e-13, "J-dot dq")
