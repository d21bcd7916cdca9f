"""coop_dynamics.control.clock_policy.StampPolicy and coop_dynamics.control.command_guard (issue 25): no
stamp pattern captures the id_node's stamp checks, and a refusal never repeats a command.

Each test is one of the issue's findings in the ROS-free classes the node runs: 5-50 states stamped
1000 s ahead are refused without moving anything (they used to be followed as a jumped clock); a
+0.9 s stamp does not make the valid stream "go backwards"; a stale cached clock reading never refuses
a valid state (the bound is read at the check); a sim/wall mismatch is named; hold_last sends nothing
on a refusal and gives up after hold_timeout.
"""

from __future__ import annotations

import numpy as np
import pytest

from coop_dynamics.control.clock_policy import FUTURE_TOLERANCE, MISMATCH_STREAK, StampPolicy
from coop_dynamics.control.command_guard import PUBLISH, REFUSE, CommandGuard, RefusalPolicy, refusing_status
from coop_dynamics.model.config import default_config_path, load_system


class Clock:
    """A clock the test moves; counts its readings."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t
        self.reads = 0

    def __call__(self) -> float:
        self.reads += 1
        return self.t


def stream(policy: StampPolicy, stamps, arms=(0, 1)) -> list[list[str | None]]:
    """Feed each stamp to every arm, pairing the set when all were accepted (as the node does)."""
    out = []
    for s in stamps:
        got = [policy.check(k, s) for k in arms]
        if all(g is None for g in got):
            policy.paired([s] * len(arms))
        out.append(got)
    return out


@pytest.mark.parametrize("burst", [5, 50])
def test_a_burst_of_stamps_far_ahead_is_refused_and_never_followed(burst):
    """Sim-time stamps from 0 on a wall-clock node (the issue's case): a burst 1000 s ahead of the stream
    used to be followed after 5; then every valid state was 'backwards'."""
    clock = Clock(1.8e9)
    policy = StampPolicy(2, clock, max_jump=1.0)
    assert stream(policy, [1.0 + 1e-3 * i for i in range(10)]) == [[None, None]] * 10
    for i in range(burst):
        assert "jumped ahead" in policy.check(0, 1001.0 + 1e-3 * i)
    valid = stream(policy, [1.01 + 1e-3 * i for i in range(100)])
    assert valid == [[None, None]] * 100, "every valid state after the burst is accepted"
    assert policy.refused["jump"] == burst and policy.floor == [pytest.approx(1.109)] * 2
    assert "behind the node's clock" in policy.mismatch and "use_sim_time" in policy.mismatch


@pytest.mark.parametrize("back", [40.0, 1e4])
def test_one_stamp_far_back_before_the_first_set_freezes_nothing(back):
    """Found by test_fuzz_round3: before any set was paired, one state of arm 1 stamped 40 s back was accepted
    (no floor yet) and became the anchor of the jump rule; every valid state after it was 'jumped ahead', for
    ever. The jump is measured from the floor (the last paired set), which that state never moves."""
    policy = StampPolicy(2, Clock(1.8e9), max_jump=1.0)
    assert policy.check(0, 1.0 - back) is None  # accepted: nothing to compare it with yet
    valid = stream(policy, [1.0 + 1e-3 * i for i in range(50)])
    assert valid == [[None, None]] * 50
    assert policy.refused["jump"] == 0 and policy.floor == [pytest.approx(1.049)] * 2
    assert "jumped ahead" in policy.check(0, 1001.0)  # and the rule still holds once a set is paired


def test_a_stamp_within_the_tolerance_ahead_does_not_refuse_the_valid_stream():
    """+0.9 s (within max_stamp_jump) used to become the floor: 0.9 s of valid states refused."""
    policy = StampPolicy(2, Clock(1.8e9), max_jump=1.0)
    stream(policy, [5.0])
    assert policy.check(0, 5.9) is None  # accepted by itself, never paired
    assert stream(policy, [5.001 + 1e-3 * i for i in range(50)]) == [[None, None]] * 50
    assert policy.floor == [pytest.approx(5.05)] * 2


def test_a_stale_cached_clock_never_refuses_a_valid_state():
    """The bound is a clock reading; after a stall (the timer that refreshes it starved) the clock is
    read again at the check before anything is refused."""
    clock = Clock(100.0)
    policy = StampPolicy(2, clock)
    clock.t = 117.0  # 17 s stall: the cached reading is 16.8 s stale, no refresh happened
    reads = clock.reads
    assert stream(policy, [116.9, 116.901]) == [[None, None]] * 2
    assert clock.reads == reads + 1 and policy.clock_reads == 1  # read once, at the first check beyond it
    assert policy.check(0, 117.0 + FUTURE_TOLERANCE + 0.01).startswith("in the future")
    assert policy.refused["future"] == 1


def test_a_future_stamp_changes_nothing():
    clock = Clock(50.0)
    policy = StampPolicy(2, clock)
    stream(policy, [49.0])
    state = (list(policy.floor), list(policy.last))
    for s in (51.0, 1e6, 2147483647.0):
        assert "in the future" in policy.check(1, s)
    assert (list(policy.floor), list(policy.last)) == state
    assert policy.check(1, 49.001) is None and policy.streak == [0, 0]


def test_on_the_clock_a_real_jump_is_vouched_for_by_the_clock():
    """Sim time that jumps forward (the node's clock jumps with it): no max_stamp_jump refusal."""
    clock = Clock(10.0)
    policy = StampPolicy(2, clock, max_jump=1.0)
    stream(policy, [10.0])
    clock.t = 500.0
    assert stream(policy, [500.0]) == [[None, None]]


def test_backwards_after_a_paired_set_and_restart_after_a_silence():
    policy = StampPolicy(2, Clock(0.0))  # sim time before /clock: no clock bound
    stream(policy, [3.0])
    assert "went backwards" in policy.check(0, 2.5)
    assert policy.check(0, 3.0) is None  # equal: a lockstep plant republishing its state
    policy.restart(0)  # arm 0 was silent: its clock may restart
    assert policy.check(0, 0.001) is None


def test_wall_time_stamps_on_a_sim_time_node_are_named_after_a_streak():
    clock = Clock(12.0)  # sim time
    policy = StampPolicy(1, clock)
    for i in range(MISMATCH_STREAK - 1):
        assert policy.check(0, 1.8e9 + i) is not None
    assert policy.mismatch == ""
    assert policy.check(0, 1.8e9 + 99) is not None
    assert "ahead of the node's clock" in policy.mismatch
    assert policy.check(0, 12.0) is None and policy.mismatch == ""  # on the clock again


# ------------------------------------------------------------------------------ command guard
@pytest.fixture(scope="module")
def paper():
    return load_system(str(default_config_path()))


def test_the_default_guard_is_tied_to_the_envelope(paper):
    """44x and 82x the stall torque were published under report; the default 2 is the envelope's extreme."""
    guard = CommandGuard(paper)
    assert guard.max_torque_ratio == 2.0
    dq = np.zeros(paper.dof)
    for ratio, verdict in ((44.0, REFUSE), (82.0, REFUSE), (2.01, REFUSE), (1.5, PUBLISH)):
        tau = ratio * paper.stall_torques * np.where(np.arange(paper.dof) == 1, 1.0, 0.0)
        got = guard.check(tau, tau.tolist(), dq, "report")
        assert got[0] == verdict, (ratio, got)
    tau = 1.5 * paper.stall_torques
    assert guard.check(tau, tau.tolist(), dq, "refuse")[:2] == (REFUSE, "envelope")
    verdict, clipped, sat, _ = guard.check(tau, tau.tolist(), dq, "saturate")
    assert verdict == PUBLISH and sat.all() and np.allclose(clipped, paper.stall_torques)
    lo = -paper.stall_torques - paper.stall_torques / paper.no_load_speeds * paper.no_load_speeds
    assert np.allclose(lo, -2.0 * paper.stall_torques)  # the envelope's extreme: braking at no-load speed


def test_hold_last_never_repeats_and_gives_up_after_hold_timeout():
    policy = RefusalPolicy()
    assert not policy.refused(0.0, "hold_last", 0.5, "zero")  # no command yet: nothing to hold
    policy.commanded(1.0)
    assert [policy.refused(1.0 + 0.01 * i, "hold_last", 0.5, "zero") for i in range(40)] == [False] * 40
    assert "holding the last command" in policy.status(1.4, "hold_last", 0.5)
    assert policy.refused(1.5, "hold_last", 0.5, "zero")  # gives up: one zero set
    assert not policy.refused(1.6, "hold_last", 0.5, "zero") and not policy.expired(9.0, "hold_last", 0.5, "zero")
    assert "gave up" in policy.status(1.6, "hold_last", 0.5) and policy.give_ups == 1
    policy.commanded(2.0)
    assert not policy.expired(3.0, "hold_last", 0.5, "zero")  # no refusal: a silence alone is not held
    policy.refused(3.0, "hold_last", 0.5, "stop")
    assert not policy.expired(3.6, "hold_last", 0.5, "stop") and policy.gave_up  # stop: gives up silently


def test_zero_and_stop_send_at_most_one_set_per_stretch():
    policy = RefusalPolicy()
    policy.commanded(0.0)
    assert [policy.refused(0.1 * i, "zero", 0.5, "zero") for i in range(10)] == [True] + [False] * 9
    policy.commanded(2.0)
    assert policy.refused(2.1, "zero", 0.5, "zero")
    assert not any(policy.refused(3.0 + i, "stop", 0.5, "zero") for i in range(3))


def test_refusing_status_only_when_nothing_was_computed():
    assert refusing_status(0, 0, []) == ""
    assert refusing_status(10, 1, ["stale"]) == ""
    assert "every input refused" in refusing_status(10, 0, ["joint_state.header.stamp"])
