"""The plant's energy balance (dynamics/plant_health.py) against an exact closed form and a real run."""

from __future__ import annotations

import numpy as np
import pytest

from coop_dynamics.dynamics.closed_chain import kinetic_energy, potential_energy
from coop_dynamics.dynamics.plant_health import PlantStats, energy_balance
from coop_dynamics.dynamics.simulation import Integrator
from coop_dynamics.model.config import default_config_path, load_system


def test_energy_balance_bound_and_sign():
    ok, balance, bound, change = energy_balance(e0=10.0, energy=12.0, work=1.5, abs_work=3.0, tolerance=0.4)
    assert change == 2.0 and balance == pytest.approx(0.5) and bound == pytest.approx(0.4 + 1e-3 * 5.0)
    assert not ok  # 0.5 J unexplained > 0.405 J
    assert energy_balance(10.0, 12.0, 1.9, 3.0, 0.4)[0]
    assert not energy_balance(10.0, float("nan"), 0.0, 0.0, 1.0)[0]


def test_a_real_run_balances_and_a_wrong_work_does_not():
    """RK4 steps of the paper's team under constant torques: E(t) - E(0) = sum tau . dq_step to
    the integration error (much less than 1 mJ), and 10 % less work breaks the balance."""
    system = load_system(default_config_path())
    integ = Integrator(system, system.initial_positions, system.initial_velocities, 1e-3)
    stats = PlantStats()
    tau = np.full(system.dof, 2.0)
    e0 = float(kinetic_energy(system, integ.q, integ.dq) + potential_energy(system, integ.q))
    for _ in range(500):
        q_before = integ.q
        integ.step(tau)
        stats.record_step(tau, integ.q - q_before, 1e-5)
    energy = float(kinetic_energy(system, integ.q, integ.dq) + potential_energy(system, integ.q))
    ok, balance, _, change = energy_balance(e0, energy, stats.work, stats.abs_work, tolerance=1e-3)
    assert ok and abs(balance) < 1e-3 and abs(change) > 0.05, (balance, change)
    assert stats.steps == 500 and stats.window_steps == 500
    assert not energy_balance(e0, energy, 0.9 * stats.work, stats.abs_work, tolerance=1e-3)[0]
    values = stats.values((e0, 0.0), (energy, 0.0), 1e-3)
    assert values["energy_balance_error_J"] == pytest.approx(energy - e0 - stats.work)
    stats.new_window(0.0)
    assert stats.window_steps == 0 and stats.steps == 500


def test_the_watchdog_names_the_silent_arm_once_per_episode():
    from coop_dynamics.control.plant_rules import CommandWatchdog

    dog = CommandWatchdog(2, timeout=0.5)
    assert dog.overdue(100.0) == []  # before any command: a plant waits for its controller
    dog.commanded(0, 100.0)
    dog.commanded(1, 100.0)
    assert dog.overdue(100.4) == []
    dog.commanded(0, 100.4)
    assert dog.overdue(100.6) == [1] and dog.overdue(100.7) == [1]
    assert dog.timeouts == [0, 1]  # one episode
    dog.commanded(1, 100.8)
    assert dog.overdue(100.9) == []
    assert dog.overdue(101.5) == [0, 1] and dog.timeouts == [1, 2]
    assert CommandWatchdog(2, timeout=0.0).overdue(1e9) == []  # off


def test_brake_torque_is_the_envelope_slope_and_bounded():
    from coop_dynamics.control.plant_rules import brake_torque

    system = load_system(default_config_path())
    ts, ws = system.stall_torques, system.no_load_speeds
    dq = np.linspace(-1.0, 1.0, system.dof) * ws * 0.5
    tau = brake_torque(ts, ws, dq)
    np.testing.assert_allclose(tau, -ts / ws * dq)
    assert np.all(tau * dq <= 0)  # it only takes energy out
    np.testing.assert_allclose(brake_torque(ts, ws, 10 * ws), -ts)  # never beyond stall
