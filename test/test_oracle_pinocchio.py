"""coop_dynamics against Pinocchio: arm terms (eq. 10), kinematics, closed chain (eqs. 26-27), a 2 s run.

Pinocchio is an independent implementation of rigid-body dynamics (CRBA, RNEA, frame
Jacobians, KKT constraint dynamics); the models are rebuilt from the bare link data in
``oracles.py``. Agreement is expected to round-off, so the tolerances are tight (1e-9): any
error in a sign, a frame or a lever arm shows up at the 1e-3 level or above.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin  # noqa: E402  (the oracle fails, never skips)
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import oracles  # noqa: E402

from coop_dynamics.dynamics.closed_chain import chain_terms, forward_dynamics, kinetic_energy  # noqa: E402
from coop_dynamics.dynamics.gibbs_appell import arm_dynamics  # noqa: E402
from coop_dynamics.dynamics.kernel import workspace_for  # noqa: E402
from coop_dynamics.dynamics.simulation import simulate  # noqa: E402
from coop_dynamics.model.config import default_config_path, load_system  # noqa: E402
from coop_dynamics.model.kinematics import arm_frames, loop_closure_error  # noqa: E402
from coop_dynamics.model.rotations import rotation_log  # noqa: E402

pytestmark = pytest.mark.oracle

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
N_STATES = 20
TOL = 1e-9  # relative to the quantity's scale (max(1, |oracle|))


def assert_close(actual: np.ndarray, expected: np.ndarray, tol: float, what: str) -> float:
    """assert |actual - expected| <= tol * max(1, |expected|_inf); return the error (for the log)."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != {expected.shape}"
    err = float(np.max(np.abs(actual - expected))) if actual.size else 0.0
    scale = max(1.0, float(np.max(np.abs(expected))) if expected.size else 1.0)
    assert err <= tol * scale, f"{what}: max error {err:.3g} > {tol:g} * {scale:.3g}"
    return err


@pytest.fixture(scope="module")
def paper():
    return load_system(default_config_path())


def _arms(paper):
    rng = np.random.default_rng(20240601)
    return {
        "paper_arm1": (paper.arms[0], paper.gravity),
        "paper_arm2": (paper.arms[1], paper.gravity),
        # the paper's arm in a vertical plane: gravity acts in the plane of motion
        "paper_arm1_inplane_g": (paper.arms[0], np.array([0.0, -9.81, 0.0])),
        "random_6dof": (oracles.random_spatial_arm(rng, 6), np.array([0.7, -1.3, -9.81])),
        "random_6dof_b": (oracles.random_spatial_arm(rng, 6), np.array([0.0, 0.0, -9.81])),
    }


ARM_CASES = ["paper_arm1", "paper_arm2", "paper_arm1_inplane_g", "random_6dof", "random_6dof_b"]


def _states(n: int, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (count, n)), rng.uniform(-3.0, 3.0, (count, n))


# --------------------------------------------------------------------------- one arm


@pytest.mark.parametrize("case", ARM_CASES)
def test_arm_inertia_and_remaining_match_crba_rnea(paper, case):
    """I_m == crba (symmetrised), -Re_m == rnea(q, dq, 0) (Coriolis + centrifugal + gravity)."""
    arm, g = _arms(paper)[case]
    model, ee = oracles.arm_model(arm, g)
    qs, dqs = _states(arm.dof, N_STATES, 1)
    for q, dq in zip(qs, dqs):
        ours = arm_dynamics(arm, q, dq, g)
        ref = oracles.arm_oracle(model, ee, q, dq)
        assert_close(ours.inertia, ref.inertia, TOL, f"{case}: I_m at q={q}")
        assert_close(ours.inertia, ours.inertia.T, 1e-13, f"{case}: I_m symmetry")
        assert_close(-ours.remaining, ref.bias, TOL, f"{case}: -Re_m at q={q}, dq={dq}")


@pytest.mark.parametrize("case", ARM_CASES)
def test_arm_kinematics_match_pinocchio(paper, case):
    """EE placement (1e-12), J_m (LOCAL_WORLD_ALIGNED frame Jacobian), Jdot dq (classical acc., ddq = 0)."""
    arm, g = _arms(paper)[case]
    model, ee = oracles.arm_model(arm, g)
    qs, dqs = _states(arm.dof, N_STATES, 2)
    for q, dq in zip(qs, dqs):
        ours = arm_dynamics(arm, q, dq, g)
        ref = oracles.arm_oracle(model, ee, q, dq)
        assert_close(ours.frames.ee_position, ref.ee_position, 1e-12, f"{case}: EE position")
        assert_close(ours.frames.ee_rotation, ref.ee_rotation, 1e-12, f"{case}: EE rotation")
        assert_close(ours.jacobian, ref.jacobian, TOL, f"{case}: J_m")
        assert_close(ours.jdot_qdot, ref.jdot_qdot, TOL, f"{case}: Jdot dq")
        assert_close(ours.ee_velocity, ref.jacobian @ dq, TOL, f"{case}: EE twist")


@pytest.mark.parametrize("case", ARM_CASES)
def test_arm_dynamics_batched_equals_per_sample(paper, case):
    """(T, n) and (A, B, n) inputs give the per-sample results."""
    arm, g = _arms(paper)[case]
    qs, dqs = _states(arm.dof, 12, 3)
    batch = arm_dynamics(arm, qs, dqs, g)
    batch2 = arm_dynamics(arm, qs.reshape(3, 4, -1), dqs.reshape(3, 4, -1), g)
    assert batch.inertia.shape == (12, arm.dof, arm.dof)
    assert batch2.inertia.shape == (3, 4, arm.dof, arm.dof)
    for k, (q, dq) in enumerate(zip(qs, dqs)):
        one = arm_dynamics(arm, q, dq, g)
        for name in ("inertia", "remaining", "jacobian", "jdot_qdot", "ee_velocity"):
            assert_close(getattr(batch, name)[k], getattr(one, name), 1e-13, f"{case}: batched {name}[{k}]")
            assert_close(
                getattr(batch2, name).reshape((12,) + getattr(one, name).shape)[k],
                getattr(one, name),
                1e-13,
                f"{case}: 2-D batched {name}[{k}]",
            )
        assert_close(batch.frames.ee_position[k], one.frames.ee_position, 1e-13, f"{case}: batched EE position")


@pytest.mark.parametrize("case", ARM_CASES)
def test_jacobian_and_jdot_match_finite_differences(paper, case):
    """J_m and Jdot dq against central differences of arm_frames (positions and rotation logs)."""
    arm, _ = _arms(paper)[case]
    qs, dqs = _states(arm.dof, 5, 4)
    h = 1e-6
    for q, dq in zip(qs, dqs):
        ours = arm_dynamics(arm, q, dq, np.zeros(3))
        fd = np.zeros((6, arm.dof))
        for j in range(arm.dof):
            e = np.zeros(arm.dof)
            e[j] = h
            fp, fm = arm_frames(arm, q + e), arm_frames(arm, q - e)
            fd[:3, j] = (fp.ee_position - fm.ee_position) / (2 * h)
            fd[3:, j] = rotation_log(fp.ee_rotation @ fm.ee_rotation.T) / (2 * h)
        assert_close(ours.jacobian, fd, 1e-6, f"{case}: J_m vs finite differences")
        # d/dt (J(q) dq) along the motion with ddq = 0
        hd = 1e-5
        jp = arm_dynamics(arm, q + hd * dq, dq, np.zeros(3)).jacobian
        jm = arm_dynamics(arm, q - hd * dq, dq, np.zeros(3)).jacobian
        assert_close(ours.jdot_qdot, (jp - jm) @ dq / (2 * hd), 1e-6, f"{case}: Jdot dq vs finite differences")


def test_gravity_enters_only_remaining(paper):
    """Re_m(g) - Re_m(0) == -rnea(q, 0, 0) gravity torques: and the paper's -z gravity has no in-plane effect."""
    arm = paper.arms[0]
    qs, dqs = _states(arm.dof, 5, 5)
    for q, dq in zip(qs, dqs):
        with_g = arm_dynamics(arm, q, dq, paper.gravity)
        without = arm_dynamics(arm, q, dq, np.zeros(3))
        assert_close(with_g.remaining, without.remaining, 1e-12, "paper arm: -z gravity must do nothing in the plane")
        assert_close(with_g.jdot_qdot, without.jdot_qdot, 1e-12, "Jdot dq must not contain gravity")


# --------------------------------------------------------------------------- closed chain


def _closed_states(system, oracle, count: int, seed: int, spread: float = 0.3):
    """Random loop-closing (q, dq, tau): q0 perturbed and projected, dq in the constraint null space."""
    return oracles.closed_states(system, oracle, count, seed, spread)


CHAIN_CASES = [
    "paper",
    "paper_inplane_g",
    "three_arm_planar",
    "spatial_box",
    "random_spatial_2arms",
    "random_spatial_3arms",
]


@pytest.fixture(scope="module")
def chains(paper):
    rng = np.random.default_rng(7)
    return {
        "paper": paper,
        # gravity with an in-plane component: the closed chain's gravity terms are exercised
        "paper_inplane_g": replace(paper, gravity=np.array([0.0, -9.81, -3.0])),
        "three_arm_planar": load_system(CONFIG_DIR / "three_arm_planar.yaml"),
        "spatial_box": load_system(CONFIG_DIR / "spatial_box.yaml"),
        "random_spatial_2arms": oracles.random_spatial_system(rng, 2),
        "random_spatial_3arms": oracles.random_spatial_system(rng, 3),
    }


def test_oracle_wrenches_are_consistent_with_each_arm(paper):
    """The oracle's own conventions: tau_m - rnea_m(q, dq, ddq) == J_m^T F_m for every arm (F_m on the object)."""
    oracle = oracles.closed_chain_model(paper)
    for q, dq, tau in _closed_states(paper, oracle, 5, 11):
        ref = oracles.closed_chain_dynamics(oracle, q, dq, tau)
        for k, (arm, sl) in enumerate(zip(paper.arms, paper.arm_slices)):
            model, ee = oracles.arm_model(arm, paper.gravity)
            data = model.createData()
            gen = tau[sl] - pin.rnea(model, data, q[sl], dq[sl], ref.ddq[sl])
            jac = oracles.arm_oracle(model, ee, q[sl], dq[sl]).jacobian
            assert_close(gen, jac.T @ ref.grasp_wrenches[k], 1e-10, f"oracle arm {k + 1}: J^T F")


@pytest.mark.parametrize("kernel", ["compiled", "reference"])
@pytest.mark.parametrize("case", CHAIN_CASES)
def test_closed_chain_matches_constraint_dynamics(chains, case, kernel):
    """ddq, grasp wrenches F_m and the object's acceleration equal pin.constraintDynamics' (KKT) answer.

    ``kernel``: the compiled kernel (coop_dynamics.dynamics.kernel) and the numpy reference, each against the oracle.
    """
    system = chains[case]
    oracle = oracles.closed_chain_model(system)
    rows = list(system.task_rows)
    ws = workspace_for(system) if kernel == "compiled" else None
    assert kernel == "reference" or ws is not None, "the compiled kernel is not built"
    for q, dq, tau in _closed_states(system, oracle, N_STATES, 12):
        ref = oracles.closed_chain_dynamics(oracle, q, dq, tau)
        if ws is not None:
            ddq, wrenches = ws.forward_dynamics(q, dq, tau)
            assert_close(ddq, ref.ddq, TOL, f"{case}: ddq at q={q}, dq={dq}, tau={tau}")
            assert_close(wrenches, ref.grasp_wrenches[:, rows], TOL, f"{case}: grasp wrenches at q={q}")
            continue
        ours = forward_dynamics(system, q, dq, tau, terms=chain_terms(system, q, dq))
        assert_close(ours.ddq, ref.ddq, TOL, f"{case}: ddq at q={q}, dq={dq}, tau={tau}")
        assert_close(ours.grasp_wrenches, ref.grasp_wrenches[:, rows], TOL, f"{case}: grasp wrenches at q={q}")
        assert_close(ours.object_acceleration, ref.object_acceleration[rows], TOL, f"{case}: object acceleration")
        assert_close(
            kinetic_energy(system, q, dq), oracles.kinetic_energy(oracle, q, dq), TOL, f"{case}: kinetic energy"
        )


def test_closed_chain_batched_equals_oracle(paper):
    """forward_dynamics on a (T, N) batch of loop-closing states equals the oracle sample by sample."""
    oracle = oracles.closed_chain_model(paper)
    states = _closed_states(paper, oracle, 8, 13)
    q, dq, tau = (np.array(x) for x in zip(*states))
    ours = forward_dynamics(paper, q, dq, tau)
    assert ours.ddq.shape == (8, paper.dof)
    assert ours.grasp_wrenches.shape == (8, 2, 3)
    for k in range(8):
        ref = oracles.closed_chain_dynamics(oracle, q[k], dq[k], tau[k])
        assert_close(ours.ddq[k], ref.ddq, TOL, f"batched ddq[{k}]")
        assert_close(ours.grasp_wrenches[k], ref.grasp_wrenches[:, [0, 1, 5]], TOL, f"batched wrenches[{k}]")


# --------------------------------------------------------------------------- the paper's 2 s run


@pytest.mark.slow
def test_paper_run_matches_pinocchio_rk4(paper):
    """2 s under the paper's constant torques, 1 ms steps: simulate() vs RK4 of pin.constraintDynamics.

    The oracle integrates the same ODE with classical RK4 and Baumgarte stabilisation
    (Kp = 400 1/s^2, Kd = 40 1/s); coop_dynamics uses RK4 plus projection. Positions must agree
    to 1e-6 rad (measured ~1e-14), rates to 1e-6 rad/s; the wrenches reported along the
    trajectory equal the oracle's at the same states.
    """
    traj = oracles.coop_paper_run()
    oracle = oracles.closed_chain_model(paper, baumgarte=(400.0, 40.0))
    tau = paper.constant_torques
    t, q, dq = oracles.simulate_rk4(
        oracle, paper.initial_positions, paper.initial_velocities, lambda t, q, v: tau, 2.0, 1e-3
    )
    assert traj.q.shape == q.shape
    np.testing.assert_allclose(traj.t, t, atol=1e-12)
    assert_close(traj.q, q, 1e-6, "2 s run: q (rad)")
    assert_close(traj.dq, dq, 1e-6, "2 s run: dq (rad/s)")
    # the run really moves (0.1-0.4 rad), so agreement is not trivial
    assert np.max(np.abs(q[-1] - q[0])) > 0.1
    assert loop_closure_error(paper, traj.q) < 1e-10
    exact = oracles.closed_chain_model(paper)
    for k in range(0, len(t), 100):
        ref = oracles.closed_chain_dynamics(exact, traj.q[k], traj.dq[k], tau)
        assert_close(traj.ddq[k], ref.ddq, TOL, f"2 s run: ddq at t={t[k]:.3f}")
        assert_close(
            traj.grasp_wrenches[k], ref.grasp_wrenches[:, [0, 1, 5]], TOL, f"2 s run: wrenches at t={t[k]:.3f}"
        )


SHORT_RUNS = {"paper_inplane_g": 0.2, "three_arm_planar": 0.2, "spatial_box": 0.05}


@pytest.mark.parametrize("case", list(SHORT_RUNS))
def test_short_runs_from_motion_match_pinocchio_rk4(chains, case):
    """simulate() from a moving state (|dq| up to 1 rad/s) under random constant torques vs RK4 of the oracle.

    Covers the integrator's kernels (planar per-sample, general) with velocity and in-plane
    gravity terms large from the first step; ddq and grasp wrenches are checked at every sample.
    """
    system = chains[case]
    duration, dt = SHORT_RUNS[case], 1e-3
    rng = np.random.default_rng(17)
    exact = oracles.closed_chain_model(system)
    q0 = system.initial_positions
    dq0 = oracles.loop_consistent_velocity(exact, q0, rng)
    dq0 *= 1.0 / np.max(np.abs(dq0))
    tau = rng.normal(0.0, 1.0, system.dof)
    traj = simulate(system, tau, duration, dt, q0=q0, dq0=dq0)
    oracle = oracles.closed_chain_model(system, baumgarte=(400.0, 40.0))
    t, q, dq = oracles.simulate_rk4(oracle, q0, dq0, lambda t, q, v: tau, duration, dt)
    # projection vs Baumgarte handle the RK4 drift off the loop differently: measured 1e-9 rad, 2e-8 rad/s
    assert_close(traj.q, q, 1e-7, f"{case}: q (rad)")
    assert_close(traj.dq, dq, 1e-6, f"{case}: dq (rad/s)")
    rows = list(system.task_rows)
    for k in range(len(t)):
        ref = oracles.closed_chain_dynamics(exact, traj.q[k], traj.dq[k], tau)
        assert_close(traj.ddq[k], ref.ddq, TOL, f"{case}: ddq at t={t[k]:.3f}")
        assert_close(traj.grasp_wrenches[k], ref.grasp_wrenches[:, rows], TOL, f"{case}: wrenches at t={t[k]:.3f}")
