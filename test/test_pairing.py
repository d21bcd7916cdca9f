"""Pairing the states of independent drivers (issue 24, item 3): coop_dynamics.control.pairing.

Two drivers stamp their arms apart (two controller managers, two FCI connections) and their messages arrive in
any order; with the old rule (pair within 0.5 ms, never across; a state replaced by the same arm's next was
lost) 6 of 1 250 sets at 0.7 ms were answered. Here the streams of :func:`drive` (1 kHz, offsets up to one
period, both arrival orders, jitter, late and lost messages) are paired: at least 99 % of the sets, each state
once, time going forward; and the torques of a set brought to one stamp (q + dq dt) stay within the first-order
bound of ``docs/pairing.md`` of those of the synchronised states.
"""

from __future__ import annotations

import random

import numpy as np
import pytest

from coop_dynamics.control.controller import Controller
from coop_dynamics.control.pairing import PAIRED, JointStateSets
from coop_dynamics.control.settings import PARAMETERS
from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik
from coop_dynamics.dynamics.trajectory import object_move
from coop_dynamics.model.config import load_system

PERIOD = 1e-3
TOLERANCE = next(p for p in PARAMETERS if p.name == "pairing_tolerance").default(None)


def drive(
    offset: float,
    n: int = 1250,
    order: str = "stamp",
    jitter: float = 0.0,
    latency: float = 0.0,
    loss: float = 0.0,
    seed: int = 0,
    r: int = 2,
) -> tuple[int, list[tuple[float, list[float]]]]:
    """Arm k's state i stamped ``i PERIOD + k offset`` (+ jitter), paired in arrival order: ``stamp`` (by stamp),
    ``reverse`` (each period's later-stamped state processed first), ``latency`` (each message delayed by up to
    ``latency``; one arm's messages stay in order, as DDS keeps a writer's), and a fraction ``loss`` of messages
    lost. Returns (sets possible, [(set time, stamps)])."""
    rng = random.Random(seed)
    sets = JointStateSets([slice(3 * k, 3 * k + 3) for k in range(r)])
    msgs = []
    arrived = [0.0] * r
    for i in range(n):
        for k in range(r):
            stamp = 100.0 + i * PERIOD + k * offset + (rng.uniform(-jitter, jitter) if jitter else 0.0)
            arrival = arrived[k] = max(arrived[k], stamp + (rng.uniform(0.0, latency) if latency else 0.0))
            key = (i, -k) if order == "reverse" else (arrival, k)
            if rng.random() >= loss:
                msgs.append((key, k, stamp))
    msgs.sort()
    out = []
    for _, k, stamp in msgs:
        what = sets.store(k, np.full(3, stamp), np.ones(3), stamp, None, TOLERANCE)
        while what == PAIRED:
            out.append((sets.time, list(sets.stamps)))
            np.testing.assert_allclose(sets.q, [sets.time] * 3 * r, rtol=0, atol=1e-12)  # q + dq (T - t_k): at T
            what = sets.next_set(TOLERANCE)
    return n, out


def _check(n, out, answered=0.99):
    assert len(out) >= answered * n, f"{len(out)} of {n} sets"
    times = [t for t, _ in out]
    assert times == sorted(times) and len(set(times)) == len(times)  # forward, once
    for k in range(len(out[0][1])):  # each state used once: every arm's stamps strictly increase
        stamps = [s[k] for _, s in out]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert max(t - min(s) for t, s in out) <= TOLERANCE + 1e-9


def test_the_default_tolerance_lies_between_half_a_period_and_one():
    assert PERIOD / 2 < TOLERANCE < PERIOD


@pytest.mark.parametrize("offset_ms", [0.0, 0.1, 0.25, 0.5, 0.7, 0.9, 1.0])
@pytest.mark.parametrize("order", ["stamp", "reverse"])
def test_drivers_apart_by_up_to_one_period_are_answered(offset_ms, order):
    n, out = drive(offset_ms * 1e-3, order=order)
    _check(n, out)
    spreads = [t - min(s) for t, s in out[10:]]
    assert max(spreads) <= min(offset_ms, 1.0 - offset_ms) * 1e-3 + 1e-9  # the nearest states, not the first


def test_the_goal_two_drivers_0_7_ms_apart():
    """The issue's goal: 0.7 ms apart at 1 kHz, >= 99 % of the sets (the old rule: 0.5 %), with arrival jitter of
    0.5 ms and stamp jitter of 50 us."""
    n, out = drive(0.7e-3, latency=0.5e-3, jitter=50e-6, seed=3)
    _check(n, out)


def test_synchronised_streams_pair_exactly_with_late_and_lost_states():
    """A synchronised team (the lockstep plant, a replayed bag) never pairs across a period: with messages up
    to 3 ms late and 2 % lost, every set is of one stamp (no shift: the commands of the synchronised case)."""
    n, out = drive(0.0, latency=3e-3, loss=0.02, seed=7)
    assert len(out) >= 0.95 * n
    assert all(max(s) == min(s) for _, s in out)


def test_three_drivers_apart():
    n, out = drive(0.3e-3, r=3, latency=0.4e-3, seed=5)
    _check(n, out)


@pytest.fixture(scope="module")
def pandas_move():
    system = load_system("config/two_pandas.yaml") if False else None  # (resolved below from the source tree)
    from coop_dynamics.model.config import default_config_path

    system = load_system(default_config_path().parent / "two_pandas.yaml")
    path = object_move(system, [0.05, 0.0, 0.03], [0.0, 0.0, 0.1], 0.5, 1e-4, hold=0.05)
    return system, path, closed_chain_ik(system, path)


def _jacobians(controller, q, dq, ref, h=1e-6):
    """d tau / d q and d tau / d dq of the controller at (q, dq) (central differences)."""
    n = len(q)
    jq, jdq = np.zeros((n, n)), np.zeros((n, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        jq[:, i] = (controller.step(q + e, dq, *ref).result.tau - controller.step(q - e, dq, *ref).result.tau) / (2 * h)
        jdq[:, i] = (controller.step(q, dq + e, *ref).result.tau - controller.step(q, dq - e, *ref).result.tau) / (
            2 * h
        )
    return jq, jdq


@pytest.mark.parametrize("method", ["zero_internal", "optimal"])
def test_torques_of_a_shifted_set_within_the_bound(pandas_move, method):
    """Two Pandas moving 5 cm and 0.1 rad in 0.5 s (|ddq| up to 6.5 rad/s^2): the left arm's state 0.7 ms older,
    brought forward with its velocities. Each torque differs from the synchronised one by at most the bound of
    docs/pairing.md, |d tau/d dq| |ddq| dt + |d tau/d q| |ddq| dt^2 / 2 (ddq its largest over the shift), and
    by at most 2e-3 N m (2e-5 of a stall torque) over the move."""
    system, path, traj = pandas_move
    steps = 7  # 0.7 ms at 0.1 ms
    dt = steps * 1e-4
    left, right = system.arm_slices
    shifted, synced = Controller(system, method), Controller(system, method)
    sets = JointStateSets(system.arm_slices)
    worst, checked = 0.0, 0
    for j in range(steps, len(path.t), 25):
        t = path.t[j]
        sets.store(0, traj.q[j - steps, left], traj.dq[j - steps, left], t - dt, None, TOLERANCE)
        if sets.store(1, traj.q[j, right], traj.dq[j, right], t, None, TOLERANCE) != PAIRED:
            continue  # (the first: no interval measured yet)
        assert sets.shifts == pytest.approx([dt, 0.0])
        ref = (path.position[j], path.rotation[j], path.velocity[j], path.acceleration[j])
        got = shifted.step(sets.q, sets.dq, *ref).result.tau
        want = synced.step(traj.q[j], traj.dq[j], *ref).result.tau
        err = np.abs(got - want)
        worst = max(worst, float(err.max()))
        if checked % 4 == 0:
            jq, jdq = _jacobians(synced, traj.q[j], traj.dq[j], ref)
            ddq = np.abs(traj.ddq[j - steps : j + 1]).max(axis=0)
            moved = np.zeros(system.dof)
            moved[left] = 1.0
            bound = np.abs(jdq) @ (ddq * dt * moved) + np.abs(jq) @ (ddq * dt * dt / 2 * moved)
            assert np.all(err <= 1.1 * bound + 1e-9), (t, err, bound)
        checked += 1
    assert checked > 50 and worst <= 2e-3, (checked, worst)


def test_a_silent_arm_leaves_only_the_newest_state_of_the_others_waiting():
    sets = JointStateSets([slice(0, 3), slice(3, 6)])
    sets.arrived(0, 10.0, 0.1)
    sets.arrived(1, 10.0, 0.1)
    for i in range(5):
        sets.arrived(0, 10.11 + 0.01 * i, 0.1)
        sets.store(0, np.zeros(3), np.zeros(3), 1.0 + 0.001 * i, None, TOLERANCE, 0.1)
    assert sets.queued() == [5, 0]
    assert sets.newly_silent(10.2, 0.1) == [1]  # arm 1 silent: arm 0's older states can wait no more
    assert sets.queued() == [1, 0] and sets.unpaired == [4, 0]
    assert sets.store(0, np.zeros(3), np.zeros(3), 1.006, None, TOLERANCE, 0.1) == "lagging"
    assert sets.queued() == [1, 0] and sets.unpaired == [5, 0]
    assert sets.arrived(1, 10.3, 0.1)  # back: its clock may restart
    assert sets.store(1, np.zeros(3), np.zeros(3), 1.006, None, TOLERANCE, 0.1) == PAIRED


def test_a_state_older_than_the_input_timeout_is_dropped():
    sets = JointStateSets([slice(0, 3), slice(3, 6)])
    for i in range(30):  # arm 0 alone, stamps 10 ms apart: 0.3 s
        sets.store(0, np.zeros(3), np.zeros(3), 1.0 + 0.01 * i, None, TOLERANCE, 0.1)
    assert sets.queued()[0] == 11 and sets.unpaired[0] == 19  # 0.1 s of stamps wait, the older were dropped
