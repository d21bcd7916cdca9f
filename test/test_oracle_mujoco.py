"""coop_dynamics' closed-chain simulation against MuJoCo (a second, independent engine).

The MJCF (``oracles.mujoco_xml``) holds the same links (exact ``<inertial>``), the object as
a child of arm 1's last link and a ``<weld>`` from the object to arm 2's grasp frame. MuJoCo's
weld is a *soft* constraint: its reference acceleration ``-b J v - k r`` leaves out the
``Jdot v`` drift term and its force is regularised (R = (1 - d)/d * diagApprox), so the loop is
held by a stiff spring-damper (solref time constant 2 ms, damping ratio 1: k = 2.5e5 1/s^2,
b = 1e3 1/s). Its loop-closure error along the paper's run is ~1e-8 m, and joint angles follow
the exact (hard-constraint) solution to a few 1e-8 rad (constant torques) / 3e-7 rad
(zero torques, faster motion) over 2 s. The tolerances below are ~20x those measurements:
tight enough that a wrong sign or lever arm anywhere in the model (effects >= 1e-3 rad) fails.

The coop_dynamics runs use a 5 ms output/RK4 step to keep this file fast (the pure-Python
integrator costs ~10 ms per step); at 5 ms its RK4 truncation error is ~1e-11 rad, far below
the MuJoCo tolerance. The 1 ms run is compared with Pinocchio in test_oracle_pinocchio.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

import mujoco  # noqa: E402  (the oracle fails, never skips)
import numpy as np
import pinocchio as pin  # noqa: E402
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import oracles  # noqa: E402

from coop_dynamics.dynamics.closed_chain import kinetic_energy, potential_energy  # noqa: E402
from coop_dynamics.dynamics.simulation import simulate  # noqa: E402
from coop_dynamics.model.config import default_config_path, load_system  # noqa: E402

pytestmark = pytest.mark.oracle

DURATION = 2.0  # s
COOP_DT = 5e-3  # s, coop_dynamics output and RK4 step
MJ_DT = 5e-4  # s, MuJoCo RK4 step (the 2 ms weld time constant needs dt <= 1 ms)
Q_TOL_CONSTANT = 1e-6  # rad; measured 4e-8
Q_TOL_FREE = 5e-6  # rad; measured 3e-7
DQ_TOL_CONSTANT = 1e-4  # rad/s; measured 4e-6 (the weld's first-milliseconds transient)
ENERGY_TOL_MUJOCO = 1e-5  # relative; measured drift 1.4e-7 (the soft weld's damping)
ENERGY_TOL_COOP = 1e-9  # relative; measured 2e-11 (RK4 + projection)


@pytest.fixture(scope="module")
def paper():
    return load_system(default_config_path())


@pytest.fixture(scope="module")
def mj_model(paper):
    return mujoco.MjModel.from_xml_string(oracles.mujoco_xml(paper, timestep=MJ_DT))


def run_mujoco(model, q0: np.ndarray, dq0: np.ndarray, tau: np.ndarray, duration: float, every: float):
    """Step MuJoCo from (q0, dq0) under constant ``tau``; sample q, dq, energy and weld error every ``every`` s."""
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    data.qvel[:] = dq0
    data.ctrl[:] = tau
    mujoco.mj_forward(model, data)
    stride = int(round(every / model.opt.timestep))
    steps = int(round(duration / model.opt.timestep))
    qs, dqs, energy, weld = [data.qpos.copy()], [data.qvel.copy()], [float(np.sum(data.energy))], [0.0]
    for k in range(steps):
        mujoco.mj_step(model, data)
        if (k + 1) % stride == 0:
            qs.append(data.qpos.copy())
            dqs.append(data.qvel.copy())
            energy.append(float(np.sum(data.energy)))
            weld.append(float(np.max(np.abs(data.efc_pos[: data.nefc]))) if data.nefc else 0.0)
    return np.array(qs), np.array(dqs), np.array(energy), np.array(weld)


def test_mjcf_matches_pinocchio_model(paper, mj_model):
    """The generated MJCF has the same mass matrix and bias forces as the Pinocchio closed-chain model."""
    oracle = oracles.closed_chain_model(paper)
    data = mujoco.MjData(mj_model)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, paper.dof)
        dq = rng.uniform(-2.0, 2.0, paper.dof)
        data.qpos[:], data.qvel[:] = q, dq
        mujoco.mj_forward(mj_model, data)
        m = np.zeros((paper.dof, paper.dof))
        mujoco.mj_fullM(mj_model, data, m)
        m_ref = pin.crba(oracle.model, oracle.data, q)
        m_ref = np.triu(m_ref) + np.triu(m_ref, 1).T
        np.testing.assert_allclose(m, m_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(data.qfrc_bias, pin.nle(oracle.model, oracle.data, q, dq), rtol=0, atol=1e-10)
    # the weld is satisfied at the paper's initial configuration
    data.qpos[:], data.qvel[:] = paper.initial_positions, 0.0
    mujoco.mj_forward(mj_model, data)
    assert data.nefc == 6
    assert np.max(np.abs(data.efc_pos)) < 1e-12


@pytest.mark.slow
def test_paper_run_matches_mujoco(paper, mj_model):
    """2 s under the paper's constant torques: simulate() vs MuJoCo (RK4, 0.5 ms, stiff weld)."""
    traj = simulate(paper, None, DURATION, COOP_DT)
    qs, dqs, _, weld = run_mujoco(
        mj_model, paper.initial_positions, paper.initial_velocities, paper.constant_torques, DURATION, COOP_DT
    )
    assert qs.shape == traj.q.shape
    err = np.max(np.abs(traj.q - qs))
    assert err < Q_TOL_CONSTANT, f"q differs from MuJoCo by {err:.3g} rad"
    assert np.max(np.abs(traj.dq - dqs)) < DQ_TOL_CONSTANT
    assert np.max(weld) < 1e-6, "MuJoCo's weld opened: the comparison is not meaningful"
    assert np.max(np.abs(traj.q[-1] - traj.q[0])) > 0.1  # it moves


@pytest.mark.slow
def test_zero_torque_energy_conservation_matches_mujoco(paper, mj_model):
    """No torques, gravity -z (does no work), a loop-consistent initial velocity: energy is conserved.

    coop_dynamics conserves it to round-off (the projections remove no energy to 1e-9), MuJoCo
    to the soft weld's damping; both start from the same energy (same model) and follow the
    same motion.
    """
    oracle = oracles.closed_chain_model(paper)
    rng = np.random.default_rng(5)
    q0 = paper.initial_positions
    dq0 = oracles.loop_consistent_velocity(oracle, q0, rng)
    dq0 *= 0.5 / np.max(np.abs(dq0))  # up to 0.5 rad/s: joints travel up to ~1 rad in 2 s
    zero = np.zeros(paper.dof)
    traj = simulate(paper, zero, DURATION, COOP_DT, q0=q0, dq0=dq0)
    qs, _, e_mj, weld = run_mujoco(mj_model, q0, dq0, zero, DURATION, COOP_DT)
    e_coop = kinetic_energy(paper, traj.q, traj.dq) + potential_energy(paper, traj.q)
    e0 = e_coop[0]
    kin0 = oracles.kinetic_energy(oracle, q0, dq0)
    assert kin0 > 0.3
    # both models hold the same energy at t = 0 (MuJoCo's potential level differs: compare kinetic parts)
    assert abs((e_mj[0] - oracles.potential_energy(oracle, q0)) - kin0) < 1e-12 * max(1.0, kin0)
    assert abs((e0 - potential_energy(paper, q0)) - kin0) < 1e-12 * max(1.0, kin0)
    drift_coop = np.max(np.abs(e_coop - e0)) / kin0
    drift_mj = np.max(np.abs(e_mj - e_mj[0])) / kin0
    assert drift_coop < ENERGY_TOL_COOP, f"coop_dynamics energy drift {drift_coop:.3g} (relative)"
    assert drift_mj < ENERGY_TOL_MUJOCO, f"MuJoCo energy drift {drift_mj:.3g} (relative)"
    assert np.max(np.abs((e_coop - e0) - (e_mj - e_mj[0]))) / kin0 < ENERGY_TOL_MUJOCO
    err = np.max(np.abs(traj.q - qs))
    assert err < Q_TOL_FREE, f"zero-torque motion differs from MuJoCo by {err:.3g} rad"
    assert np.max(weld) < 1e-6
    assert np.max(np.abs(traj.q[-1] - q0)) > 0.3  # a real motion, not a standstill
