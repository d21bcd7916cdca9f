"""coop_dynamics.model.kinematics: Jacobians and J-dot q-dot by finite differences; the grasp matrices (eqs. 1-8).

Finite differences are central (error O(h^2)); rotations are differenced as
``log(R(q + h) R(q - h)^T) / 2h``, which is the angular velocity in world axes.
"""

from __future__ import annotations

import numpy as np
import pytest
from core_fixtures import (
    angular_velocity_fd,
    assert_close,
    assert_small,
    consistent_state,
    paper_system,
    random_spatial_arm,
    spatial_pair_system,
    three_arm_system,
)

from coop_dynamics.dynamics.closed_chain import chain_terms, closure_jacobian, project_position
from coop_dynamics.errors import LoopClosureError
from coop_dynamics.model.kinematics import (
    arm_frames,
    check_loop_closure,
    end_effector_jacobian,
    end_effector_poses,
    grasp_matrix,
    grasp_matrix_6d,
    grasp_matrix_inverse_6d,
    grasp_null_space,
    grasp_pseudo_inverse,
    grasp_vector,
    internal_wrench,
    jacobian_dot_qdot,
    loop_closure_error,
    loop_closure_residual,
    object_pose,
    object_poses_from_arms,
    point_jacobian,
)
from coop_dynamics.model.rotations import skew

H = 1e-6


def _arms():
    rng = np.random.default_rng(20)
    paper_arm = paper_system().arms[1]
    out = [("paper arm 2", paper_arm, paper_system().initial_positions[3:] + rng.normal(size=3) * 0.3)]
    for seed in (1, 2):
        arm = random_spatial_arm(np.random.default_rng(seed), 6, f"rand{seed}")
        out.append((f"random 6R #{seed}", arm, np.random.default_rng(seed + 10).uniform(-np.pi, np.pi, 6)))
    return out


ARMS = _arms()
IDS = [a[0] for a in ARMS]


def _fd_twist_columns(arm, q, point_fn, rot_fn, h=H):
    """Columns [dp/dq_j; w_j] by central differences of a point and a frame of arm_frames."""
    cols = []
    for j in range(arm.dof):
        e = np.zeros(arm.dof)
        e[j] = h
        fp, fm = arm_frames(arm, q + e), arm_frames(arm, q - e)
        v = (point_fn(fp) - point_fn(fm)) / (2 * h)
        w = angular_velocity_fd(lambda s: rot_fn(fp if s > 0 else fm), h)
        cols.append(np.r_[v, w])
    return np.array(cols).T


@pytest.mark.parametrize("name,arm,q", ARMS, ids=IDS)
def test_end_effector_jacobian_by_finite_differences(name, arm, q):
    jac = end_effector_jacobian(arm_frames(arm, q))
    fd = _fd_twist_columns(arm, q, lambda f: f.ee_position, lambda f: f.ee_rotation)
    assert_close(jac, fd, 1e-6, f"{name}: J")
    # and every link: the Jacobian of its COM (used for Jv_i) and of its frame
    frames = arm_frames(arm, q)
    for i in range(arm.dof):
        ji = point_jacobian(frames, frames.com[i], i)
        fdi = _fd_twist_columns(arm, q, lambda f: f.com[i], lambda f: f.rotation[i])
        assert_close(ji, fdi, 1e-6, f"{name}: COM Jacobian of link {i}")
        assert_small(ji[:, i + 1 :], 0, "links after i do not move link i")


def test_jacobian_is_batched():
    arm = ARMS[1][1]
    qs = np.random.default_rng(3).uniform(-2, 2, (4, 2, 6))
    jac = end_effector_jacobian(arm_frames(arm, qs))
    assert jac.shape == (4, 2, 6, 6)
    assert_close(jac[2, 1], end_effector_jacobian(arm_frames(arm, qs[2, 1])), 1e-15, "batch = single")


@pytest.mark.parametrize("name,arm,q", ARMS, ids=IDS)
def test_jdot_qdot_by_finite_differences(name, arm, q):
    """J-dot q-dot = d/dt (J(q(t)) dq) along q(t) = q + t dq: central difference of J(q +- h dq) dq."""
    dq = np.random.default_rng(7).normal(size=arm.dof) * 1.5
    h = 1e-5
    fd = (
        (end_effector_jacobian(arm_frames(arm, q + h * dq)) - end_effector_jacobian(arm_frames(arm, q - h * dq)))
        @ dq
        / (2 * h)
    )
    assert_close(jacobian_dot_qdot(arm_frames(arm, q), dq), fd, 1e-6, f"{name}: Jdot dq")
    # the same through the Gibbs-Appell terms, where gravity (base acceleration -g) must be removed
    from coop_dynamics.dynamics.gibbs_appell import arm_dynamics

    dyn = arm_dynamics(arm, q, dq, np.array([1.0, -2.0, -9.81]))
    assert_close(dyn.jdot_qdot, fd, 1e-6, f"{name}: arm_dynamics.jdot_qdot")
    assert_close(dyn.ee_velocity, end_effector_jacobian(arm_frames(arm, q)) @ dq, 1e-12, "EE twist = J dq")


def test_paper_arm_forward_kinematics_by_hand():
    """Planar 3R: tip = sum L_i (cos phi_i, sin phi_i) with absolute angles phi_i = q_1 + ... + q_i."""
    arm = paper_system().arms[0]
    rng = np.random.default_rng(8)
    for q in rng.uniform(-np.pi, np.pi, (5, 3)):
        phi = np.cumsum(q)
        tip = sum(L * np.array([np.cos(p), np.sin(p), 0]) for L, p in zip((0.6, 0.6, 0.05), phi))
        f = arm_frames(arm, q)
        assert_close(f.ee_position, tip, 1e-15, "tip")
        assert_close(
            f.com[1],
            0.6 * np.array([np.cos(phi[0]), np.sin(phi[0]), 0]) + 0.3 * np.array([np.cos(phi[1]), np.sin(phi[1]), 0]),
            1e-15,
            "COM of link 2",
        )
        assert np.arctan2(f.ee_rotation[1, 0], f.ee_rotation[0, 0]) == pytest.approx(np.angle(np.exp(1j * phi[2])))


# --------------------------------------------------------------------------- grasp matrices


def _grasp_vectors(system, q):
    p_c, _ = object_poses_from_arms(system, q)
    tips = np.array([p for p, _ in end_effector_poses(system, q)])
    return p_c - tips  # s_m: from end effector m to C


def test_grasp_vector_is_from_the_end_effector_to_c():
    s = paper_system()
    q = s.initial_positions
    sv = np.array([grasp_vector(arm, arm_frames(arm, q[sl])) for arm, sl in zip(s.arms, s.arm_slices)])
    assert_close(sv, _grasp_vectors(s, q), 1e-14, "s_m")
    assert_close(sv, [[0.2, 0, 0], [-0.2, 0, 0]], 1e-12, "paper: C midway between the tips")


def test_grasp_matrix_maps_the_wrench_at_the_grasp_to_c():
    """W_m [f; n] = [f; n + (p_m - C) x f] = [f; n - s_m x f] (a force moved from the grasp point to C)."""
    rng = np.random.default_rng(9)
    for _ in range(10):
        sv, f, n = rng.normal(size=(3, 3))
        assert_close(grasp_matrix_6d(sv) @ np.r_[f, n], np.r_[f, n - np.cross(sv, f)], 1e-14, "W_m")
        assert_close(grasp_matrix_inverse_6d(sv) @ grasp_matrix_6d(sv), np.eye(6), 1e-14, "W_m^-1 W_m")
    # the paper's planar form [[1, 0, 0], [0, 1, 0], [s_y, -s_x, 1]]
    s = paper_system()
    sv = _grasp_vectors(s, s.initial_positions) + rng.normal(size=(2, 3)) * 0.1
    w = grasp_matrix(s, sv)
    assert w.shape == (3, 6)
    for m in range(2):
        sx, sy = sv[m, 0], sv[m, 1]
        assert_close(w[:, 3 * m : 3 * m + 3], [[1, 0, 0], [0, 1, 0], [sy, -sx, 1]], 1e-15, f"planar W_{m + 1}")


def _paper_w_plus(system, sv):
    """The paper's eq. (8) by hand: W^+ = 1/r [W_1^-1; ...], planar W_m^-1 = [[1,0,0],[0,1,0],[-s_y, s_x, 1]]."""
    blocks = []
    for m in range(len(sv)):
        if system.workspace == "planar":
            blocks.append(np.array([[1, 0, 0], [0, 1, 0], [-sv[m, 1], sv[m, 0], 1]]))
        else:
            blocks.append(np.block([[np.eye(3), np.zeros((3, 3))], [skew(sv[m]), np.eye(3)]]))
    return np.vstack(blocks) / len(sv)


SYSTEMS = [("paper r=2", paper_system), ("three arms r=3", three_arm_system), ("spatial r=2", spatial_pair_system)]


@pytest.mark.parametrize("name,make", SYSTEMS, ids=[s[0] for s in SYSTEMS])
def test_pseudo_inverse_and_null_space(name, make):
    system = make()
    q, _ = consistent_state(system, seed=12)
    sv = _grasp_vectors(system, q)
    r, d = len(system.arms), system.task_dim
    w = grasp_matrix(system, sv)
    w_plus = grasp_pseudo_inverse(system, sv)
    v = grasp_null_space(system, sv)
    assert w.shape == (d, r * d) and w_plus.shape == (r * d, d) and v.shape == (r * d, (r - 1) * d)
    assert_close(w @ w_plus, np.eye(d), 1e-14, f"{name}: W W+")
    assert_small(w @ v, 1e-14, f"{name}: W V")
    assert np.linalg.matrix_rank(np.hstack([w_plus, v])) == r * d
    assert_close(w_plus, _paper_w_plus(system, sv), 1e-15, f"{name}: W+ = (1/r)[W_m^-1] (eq. 8)")
    # internal_wrench: zero for W+ F_C, the coordinates x for V x, and the sum of the two
    rng = np.random.default_rng(13)
    f_c = rng.normal(size=d)
    x = rng.normal(size=(r - 1) * d)
    assert_small(internal_wrench(system, sv, w_plus @ f_c), 1e-13, f"{name}: F_I(W+ F_C)")
    assert_close(internal_wrench(system, sv, v @ x), x, 1e-13, f"{name}: F_I(V x)")
    assert_close(internal_wrench(system, sv, w_plus @ f_c + v @ x), x, 1e-13, f"{name}: F_I of a sum")


def test_paper_internal_wrench_two_arms():
    """For two arms F_I = (W_2 F_2 - W_1 F_1) / 2 (kinematics.internal_wrench's docstring; eq. 8)."""
    s = paper_system()
    sv = _grasp_vectors(s, s.initial_positions)
    f = np.random.default_rng(14).normal(size=6)
    w = grasp_matrix(s, sv)
    assert_close(internal_wrench(s, sv, f), (w[:, 3:] @ f[3:] - w[:, :3] @ f[:3]) / 2, 1e-14, "F_I")
    # a pure squeeze: equal and opposite forces along the object's axis give F_C = 0 and F_I != 0
    squeeze = np.array([5.0, 0, 0, -5.0, 0, 0])
    assert_small(w @ squeeze, 1e-14, "a squeeze does not move the object")
    assert_close(internal_wrench(s, sv, squeeze), [-5.0, 0, 0], 1e-14, "squeeze")


@pytest.mark.parametrize("name,make", SYSTEMS, ids=[s[0] for s in SYSTEMS])
def test_velocity_transfer_v_m_equals_w_m_transpose_v_c(name, make):
    """Along a loop-consistent motion, each end effector's twist is W_m^T v_C (eqs. 4-5), v_C by FD of the object pose."""
    system = make()
    q, dq = consistent_state(system, seed=15)
    h = 1e-6
    p_plus, r_plus = object_poses_from_arms(system, q + h * dq)
    p_minus, r_minus = object_poses_from_arms(system, q - h * dq)
    sv = _grasp_vectors(system, q)
    rows = list(system.task_rows)
    for m, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
        # the object's twist implied by arm m (all arms agree on a loop-consistent motion)
        v_c = np.r_[
            (p_plus[m] - p_minus[m]) / (2 * h), angular_velocity_fd(lambda t: r_plus[m] if t > 0 else r_minus[m], h)
        ]
        v_c0 = np.r_[
            (p_plus[0] - p_minus[0]) / (2 * h), angular_velocity_fd(lambda t: r_plus[0] if t > 0 else r_minus[0], h)
        ]
        assert_close(v_c, v_c0, 1e-7, f"{name}: object twist through arm {m + 1} = through arm 1")
        v_m = end_effector_jacobian(arm_frames(arm, q[sl])) @ dq[sl]
        assert_close(v_m[rows], (grasp_matrix_6d(sv[m]).T @ v_c)[rows], 1e-7, f"{name}: v_{m + 1} = W^T v_C")


def test_loop_closure_residual_and_its_jacobian():
    system = spatial_pair_system()
    q, _ = consistent_state(system, seed=16)
    assert_small(loop_closure_residual(system, q), 1e-12, "closed")
    dq = np.random.default_rng(17).normal(size=system.dof)
    h = 1e-6
    fd = (loop_closure_residual(system, q + h * dq) - loop_closure_residual(system, q - h * dq)).reshape(-1) / (2 * h)
    g = closure_jacobian(system, chain_terms(system, q, np.zeros(system.dof)))
    assert_close(g @ dq, fd, 1e-7, "d(residual)/dq")
    # project_position closes a perturbed loop, and check_loop_closure tells open from closed
    q_open = q + 0.01 * dq
    assert loop_closure_error(system, q_open) > 1e-4
    with pytest.raises(LoopClosureError):
        check_loop_closure(system, q_open, 1e-6)
    q_closed = project_position(system, q_open)
    assert loop_closure_error(system, q_closed) <= 1e-12
    check_loop_closure(system, q_closed, 1e-9)


def test_object_pose_is_arm_ones():
    s = three_arm_system()
    q = s.initial_positions
    p, r = object_pose(s, q)
    ps, rs = object_poses_from_arms(s, q)
    assert_close(p, ps[0], 0, "C")
    assert_close(r, rs[0], 0, "R_C")


@pytest.mark.parametrize("config", ["paper.yaml", "spatial_box.yaml"])
def test_object_pose_and_twist_by_finite_differences(config):
    """The plant's /object/state: pose as object_pose, twist = d/dt of the pose along q + h dq."""
    from pathlib import Path

    from coop_dynamics.model.config import load_system
    from coop_dynamics.model.kinematics import object_pose, object_pose_and_twist
    from coop_dynamics.model.rotations import rotation_log

    system = load_system(Path(__file__).resolve().parents[1] / "config" / config)
    q = system.initial_positions
    dq = np.random.default_rng(3).normal(size=system.dof)
    p, r, v, w = object_pose_and_twist(system, q, dq)
    p0, r0 = object_pose(system, q)
    np.testing.assert_allclose(p, p0, atol=1e-15)
    np.testing.assert_allclose(r, r0, atol=1e-15)
    h = 1e-6
    (pp, rp), (pm, rm) = object_pose(system, q + h * dq), object_pose(system, q - h * dq)
    np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(w, rotation_log(rp @ rm.T) / (2 * h), atol=1e-8)
