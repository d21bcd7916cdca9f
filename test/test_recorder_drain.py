"""The recorder's drain before a bag is closed: every expected message, and what follows it.

A stand-in executor whose ``spin_once`` runs one ready callback (as rclpy's does): the other
nodes' callbacks come first, the recorder's messages after them. Counting idle executor turns
closed the demo's bag before the final state arrived (a CI run recorded 400 of 401 states); the
drain waits for the counts, then for a quiet period in wall time.
"""

from __future__ import annotations

import time

from coop_dynamics.nodes import bag_recorder  # noqa: E402  (needs rclpy: fails without it)

TOPICS = ["/arm1/joint_states", "/arm2/joint_states", "/object/state", "/clock"]


class _Recorder:
    def __init__(self, n: int) -> None:
        self.counts = {t: n - 1 for t in TOPICS}
        self.counts["/arm1/effort_commands"] = n - 1


class _Executor:
    """``busy`` turns of other nodes' callbacks, then the final state, then (later) its answer."""

    def __init__(self, recorder: _Recorder, busy: int, answer_after_s: float) -> None:
        self.recorder, self.busy, self.answer_after_s = recorder, busy, answer_after_s
        self.turns = 0
        self.state_time: float | None = None

    def spin_once(self, timeout_sec: float) -> None:
        self.turns += 1
        if self.turns <= self.busy:
            return  # an id_node or diagnostics callback: nothing for the recorder
        if self.state_time is None:
            for t in TOPICS:
                self.recorder.counts[t] += 1
            self.state_time = time.monotonic()
            return
        if (
            self.recorder.counts["/arm1/effort_commands"] < self.recorder.counts["/clock"]
            and time.monotonic() - self.state_time >= self.answer_after_s
        ):
            self.recorder.counts["/arm1/effort_commands"] += 1
            return
        time.sleep(min(timeout_sec, 0.005))


def test_drain_waits_past_other_callbacks_for_the_final_state():
    rec = _Recorder(401)
    ex = _Executor(rec, busy=20, answer_after_s=0.0)
    bag_recorder.drain(ex, rec.counts, dict.fromkeys(TOPICS, 401), ok=lambda: True, quiet_s=0.05, limit_s=5.0)
    assert all(rec.counts[t] == 401 for t in TOPICS)
    assert rec.counts["/arm1/effort_commands"] == 401


def test_drain_takes_an_answer_that_comes_within_the_quiet_period():
    rec = _Recorder(401)
    ex = _Executor(rec, busy=0, answer_after_s=0.1)
    bag_recorder.drain(ex, rec.counts, dict.fromkeys(TOPICS, 401), ok=lambda: True, quiet_s=0.25, limit_s=5.0)
    assert rec.counts["/arm1/effort_commands"] == 401


def test_drain_is_bounded_when_a_state_never_comes():
    rec = _Recorder(401)
    ex = _Executor(rec, busy=10**9, answer_after_s=0.0)
    t0 = time.monotonic()
    bag_recorder.drain(ex, rec.counts, dict.fromkeys(TOPICS, 401), ok=lambda: True, quiet_s=0.05, limit_s=0.3)
    assert time.monotonic() - t0 < 2.0
    assert rec.counts["/clock"] == 400


def test_drain_without_expected_counts_waits_for_quiet():
    rec = _Recorder(401)
    ex = _Executor(rec, busy=5, answer_after_s=0.0)
    bag_recorder.drain(ex, rec.counts, quiet_s=0.2, ok=lambda: True)
    assert rec.counts["/clock"] == 401 and rec.counts["/arm1/effort_commands"] == 401


def test_drain_stops_when_ros_shuts_down():
    rec = _Recorder(401)
    ex = _Executor(rec, busy=10**9, answer_after_s=0.0)
    t0 = time.monotonic()
    bag_recorder.drain(ex, rec.counts, dict.fromkeys(TOPICS, 401), limit_s=30.0, ok=lambda: ex.turns < 3)
    assert time.monotonic() - t0 < 2.0
