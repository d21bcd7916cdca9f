"""The id_node's ROS-free logic (coop_dynamics.control): pairing, reference schedule, settings, jobs, status.

Each class is driven here without rclpy, against what the node's contract says (docs/id_node.md);
the ROS tests then check the node glues them together.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from core_fixtures import FakeReference

from coop_dynamics.control.controller import Controller
from coop_dynamics.control.jobs import JobError, JobRunner, run_job
from coop_dynamics.control.pairing import LAGGING, PAIRED, PENDING, STALE, JointStateSets
from coop_dynamics.control.reference_schedule import ReferenceSchedule, accepted_reference, unit_quaternion_matrix
from coop_dynamics.control.settings import PARAMETERS, READ_ONLY, validate_settings
from coop_dynamics.control.status import TimingWindow, WarnThrottle, capacity_status
from coop_dynamics.dynamics.trajectory import quintic_path
from coop_dynamics.load.distribution import METHODS
from coop_dynamics.model.config import default_config_path, load_system
from coop_dynamics.model.kinematics import object_pose
from coop_dynamics.model.rotations import quaternion_to_matrix


@pytest.fixture(scope="module")
def paper():
    return load_system(default_config_path())


# ----------------------------------------------------------------------------------- pairing
# (the approximate-time pairing of independent drivers, its shift and its torque bound: test/test_pairing.py)
def _sets(r=2, n=3):
    return JointStateSets([slice(k * n, (k + 1) * n) for k in range(r)])


def test_a_set_completes_when_every_arm_has_sent_and_lands_in_place():
    sets = _sets()
    assert sets.store(0, [1, 2, 3], [4, 5, 6], 10.0, "s0", tolerance=0.005) == PENDING
    assert sets.waiting_for() == [1]
    assert sets.store(1, [7, 8, 9], [1, 1, 1], 10.0, "s1", tolerance=0.005) == PAIRED
    np.testing.assert_array_equal(sets.q, [1, 2, 3, 7, 8, 9])
    np.testing.assert_array_equal(sets.dq, [4, 5, 6, 1, 1, 1])
    assert sets.time == 10.0 and sets.stamps == [10.0, 10.0]
    assert sets.waiting_for() == [0, 1]  # the next set starts empty


def test_states_far_apart_never_pair_and_are_dropped():
    """Issue 11: states 5 ms apart were combined. Still never: beyond the tolerance nothing pairs, and a state
    no other arm can match any more (its next state is due later than that) is dropped, counted unpaired."""
    sets = _sets()
    for t in (2.000, 2.001):  # arm 0's stream: its interval is measured (1 ms)
        sets.store(0, [1, 1, 1], [0, 0, 0], t, tolerance=0.001)
    assert sets.store(1, [2, 2, 2], [0, 0, 0], 2.006, tolerance=0.001) == LAGGING  # 5 ms after arm 0's newest
    assert sets.unpaired == [2, 0] and sets.queued() == [0, 1]
    assert sets.store(0, [3, 3, 3], [0, 0, 0], 2.006, tolerance=0.001) == PAIRED  # its partner
    np.testing.assert_array_equal(sets.q, [3, 3, 3, 2, 2, 2])


def test_a_spread_beyond_the_input_timeout_is_stale():
    sets = _sets()
    for t in (1.0, 1.001):
        sets.store(0, [0, 0, 0], [0, 0, 0], t, tolerance=0.001, timeout=0.1)
    assert sets.store(1, [0, 0, 0], [0, 0, 0], 1.2, tolerance=0.001, timeout=0.1) == STALE  # 0.199 s apart


def test_synchronised_states_never_pair_across_a_period():
    """The 5x replay found arm 1's state of t paired with arm 2's of t - 1 ms (a lost or late state). With
    arm 2's state of t lost, arm 1's of t waits for arm 2's of t + 1 ms? No: arm 1's own next state can still
    match it exactly, so it waits for that one and pairs at spread 0."""
    sets = _sets()
    for t in (1.998, 1.999):  # both streams measured: 1 ms
        sets.store(0, [0, 0, 0], [0, 0, 0], t, tolerance=0.001)
        assert sets.store(1, [0, 0, 0], [0, 0, 0], t, tolerance=0.001) == PAIRED
    sets.store(0, [1, 1, 1], [0, 0, 0], 2.000, tolerance=0.001)  # arm 1's of 2.000 is lost
    assert sets.store(1, [2, 2, 2], [0, 0, 0], 2.001, tolerance=0.001) == PENDING  # one period apart: wait
    assert sets.store(0, [3, 3, 3], [0, 0, 0], 2.001, tolerance=0.001) == PAIRED
    np.testing.assert_array_equal(sets.q, [3, 3, 3, 2, 2, 2])  # the two states of 2.001, not 2.000's
    assert sets.unpaired == [1, 0] and sets.shifts == [0.0, 0.0]


def test_an_invalid_message_drops_its_arms_queue():
    sets = _sets()
    sets.store(0, [0, 0, 0], [0, 0, 0], 1.0)
    sets.discard(0)
    assert sets.store(1, [0, 0, 0], [0, 0, 0], 1.0) == PENDING  # arm 0 must send again
    assert sets.store(0, [0, 0, 0], [0, 0, 0], 1.0) == PAIRED


def test_silence_is_reported_once_and_lets_the_clock_restart():
    sets = _sets()
    assert not sets.arrived(0, now=100.0, timeout=0.1)  # the first message: no silence before it
    assert not sets.arrived(1, now=100.0, timeout=0.1)
    assert sets.newly_silent(now=100.05, timeout=0.1) == []
    assert sets.newly_silent(now=100.2, timeout=0.1) == [0, 1]
    assert sets.newly_silent(now=100.3, timeout=0.1) == []  # once per silence
    assert sets.timeouts == [1, 1]
    assert sets.arrived(0, now=100.4, timeout=0.1)  # back after a silence
    assert not sets.arrived(0, now=100.41, timeout=0.1)
    assert sets.quiet(now=100.45, timeout=0.1) == [False, True]
    assert sets.ages(now=100.45)[0] == pytest.approx(0.04)


# ------------------------------------------------------------------------ reference schedule


def _reference(path, stamp=0.0, points=None):
    from coop_dynamics.model.rotations import matrix_to_quaternion

    k = slice(None) if points is None else slice(0, points)
    return FakeReference(
        t=path.t[k],
        position=path.position[k],
        quaternion=matrix_to_quaternion(path.rotation)[k],
        linear_velocity=path.velocity[k, :3],
        angular_velocity=path.velocity[k, 3:],
        linear_acceleration=path.acceleration[k, :3],
        angular_acceleration=path.acceleration[k, 3:],
        stamp=stamp,
        duration=float(path.t[k][-1] - path.t[0]),
    )


def test_before_any_reference_the_first_pose_is_held(paper):
    schedule = ReferenceSchedule(paper)
    q = paper.initial_positions
    pos, rot, vel, acc = schedule.setpoint(q, t_js=3.0)
    p0, r0 = object_pose(paper, q)
    np.testing.assert_allclose(pos, p0, atol=1e-15)
    np.testing.assert_allclose(rot, r0, atol=1e-15)
    assert not vel.any() and not acc.any()
    assert schedule.active.kind == "hold"
    # the hold stays where it began, even if the arms move on
    pos2, *_ = schedule.setpoint(q + 0.01, t_js=3.1)
    np.testing.assert_array_equal(pos2, pos)


def test_an_unstamped_trajectory_starts_at_the_first_set_after_it_is_accepted(paper):
    p0, r0 = object_pose(paper, paper.initial_positions)
    path = quintic_path(p0, r0, p0 + np.array([0.05, 0.0, 0.0]), r0, 1.0, 0.01)
    ref = _reference(path)
    schedule = ReferenceSchedule(paper)
    schedule.setpoint(paper.initial_positions, 1.0)
    schedule.accepted = accepted_reference(ref, trajectory=None, ik_seconds=0.1)
    assert schedule.accepted.kind == "trajectory"
    pos, *_ = schedule.setpoint(paper.initial_positions, t_js=5.0)  # switches: t0 = 5.0
    assert schedule.t0 == 5.0 and schedule.t_ref == 0.0
    np.testing.assert_allclose(pos, path.position[0])
    pos, *_ = schedule.setpoint(paper.initial_positions, t_js=6.0)
    assert schedule.t_ref == 1.0
    np.testing.assert_allclose(pos, path.position[-1])
    stamped = _reference(path, stamp=4.5)
    schedule.accepted = accepted_reference(stamped, None, 0.0)
    schedule.setpoint(paper.initial_positions, t_js=6.0)
    assert schedule.t0 == 4.5 and schedule.t_ref == 1.5  # a stamped one runs from its stamp
    values = schedule.status_values()
    assert values["active"] == "trajectory" and values["points"] == len(path.t)


def test_a_one_point_reference_is_a_fixed_setpoint(paper):
    p0, r0 = object_pose(paper, paper.initial_positions)
    path = quintic_path(p0, r0, p0, r0, 1.0, 1.0)
    one = _reference(path, points=1)
    accepted = accepted_reference(one, None, 0.0)
    assert accepted.kind == "setpoint"
    np.testing.assert_allclose(accepted.fixed[0], p0)
    np.testing.assert_allclose(accepted.fixed[1], r0, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_unit_quaternion_matrix_equals_the_library_conversion(seed):
    quat = np.random.default_rng(seed).normal(size=4) * 3.0  # not unit: both normalise
    np.testing.assert_allclose(unit_quaternion_matrix(*quat.tolist()), quaternion_to_matrix(quat), atol=1e-15)
    with pytest.raises(ValueError):
        unit_quaternion_matrix(0.0, 0.0, 0.0, 0.0)


# ------------------------------------------------------------------------------------ settings
def _values(paper, **changes):
    values = {p.name: p.default(paper) for p in PARAMETERS if not p.read_only}
    values.update(changes)
    return values


def test_the_parameter_table_names_every_distribution_and_the_read_only_ones(paper):
    spec = {p.name: p for p in PARAMETERS}
    for method in METHODS:
        assert method in spec["distribution"].description and method in spec["distribution"].constraints
    assert set(READ_ONLY) == {
        "config",
        "reference_topic",
        "diagnostics_period",
        "world_frame",
        "joint_state_qos",
        "joint_states_topic",
        "effort_controllers",
        "autostart",
    }
    assert spec["joint_weights"].default(paper) == [1.0] * paper.dof


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("distribution", "fastest", "distribution"),
        ("joint_weights", [1.0, 2.0], "weights"),
        ("joint_weights", [1.0] * 5 + [-1.0], "weights"),
        ("kp", [1.0, float("nan")], "kp"),
        ("kd", -1.0, "kd"),
        ("input_timeout", 0.0, "input_timeout"),
        ("max_condition", 0.5, "max_condition"),
        ("payload", "feather", "payload"),
        ("on_invalid_input", "panic", "on_invalid_input"),
        ("wait_for_reference", "yes", "wait_for_reference"),
        ("loop_tolerance", -1e-3, "loop_tolerance"),
        ("envelope_policy", "ignore", "envelope_policy"),
    ],
)
def test_a_bad_value_is_refused_by_name_and_changes_nothing(paper, name, value, words):
    controller = Controller(paper)
    before = validate_settings(controller, _values(paper))
    with pytest.raises(ValueError, match=words):
        validate_settings(controller, _values(paper, **{name: value}))
    assert controller.method == before.method
    np.testing.assert_array_equal(controller.weights, before.weights)


def test_good_values_reach_the_controller(paper):
    controller = Controller(paper)
    weights = [float(k + 1) for k in range(paper.dof)]
    s = validate_settings(controller, _values(paper, distribution="optimal", joint_weights=weights, kp=[5.0] * 6))
    assert controller.method == s.method == "optimal"
    np.testing.assert_array_equal(controller.weights, weights)
    np.testing.assert_array_equal(s.kp, [5.0] * 6)


# ---------------------------------------------------------------------------------------- jobs
def test_a_job_runs_in_the_worker_process_and_equals_the_direct_call(paper):
    p0, r0 = object_pose(paper, paper.initial_positions)
    path = quintic_path(p0, r0, p0 + np.array([0.02, 0.01, 0.0]), r0, 0.5, 0.05)
    runner = JobRunner()
    try:
        traj = runner.submit("ik", paper, path, paper.initial_positions, 1e8).result(timeout=120)
        assert not runner.in_process  # it ran in the worker
        ok, direct = run_job("ik", paper, path, paper.initial_positions, 1e8)
        assert ok
        np.testing.assert_array_equal(traj.q, direct.q)
        with pytest.raises(JobError, match="capacity|method|unknown"):
            runner.submit("capacity", paper, traj, "no_such_method", None, "object").result(timeout=120)
    finally:
        runner.close()
    with pytest.raises(JobError, match="shutting down"):
        runner.submit("ik", paper, path, paper.initial_positions, 1e8).result(timeout=5)


def sleep_after_marker(marker: str, seconds: float) -> None:
    """A job that says it runs (the file), then runs long (the worker imports it from this module)."""
    open(marker, "w").close()
    time.sleep(seconds)


def test_the_worker_starts_warm_and_close_ends_a_running_job_at_once(tmp_path):
    runner = JobRunner()
    assert runner.warmed is not None and runner.warmed.result(timeout=120) == "warm"  # started with its imports
    assert not runner.in_process
    marker = tmp_path / "running"
    runner.submit(sleep_after_marker, str(marker), 60.0)
    deadline = time.monotonic() + 60
    while not marker.exists():  # the worker has started the job
        assert time.monotonic() < deadline, "the job did not start"
        time.sleep(0.01)
    t = time.monotonic()
    runner.close()
    assert time.monotonic() - t < 5.0


# -------------------------------------------------------------------------------------- status
def test_timing_window_percentiles_over_the_last_samples():
    w = TimingWindow(size=4)
    for k in range(6):
        w.add(total_s=(k + 1) * 1e-6, step_s=1e-6)
    v = w.values()
    assert v["timing_window"] == 4 and v["compute_us.last"] == pytest.approx(6.0)
    assert v["compute_us.max"] == pytest.approx(6.0) and v["compute_us.p50"] == pytest.approx(4.5)


def test_warn_throttle_holds_back_and_counts():
    lines = []
    warn = WarnThrottle(lines.append, period=60.0)
    assert warn("a", "one") and not warn("a", "two") and not warn("a", "three") and warn("b", "other")
    assert lines == ["one", "other"]
    warn._last["a"] = (warn._last["a"][0] - 61.0, warn._last["a"][1])
    assert warn("a", "four") and lines[-1] == "four [2 more since the last such line]"


def test_capacity_status_levels():
    assert (
        capacity_status(
            {"feasible": True, "capacity_kg": 21.5, "limiting_joint": "j1", "limiting_time_s": 0.4},
            "zero_internal",
            "object",
        )[0]
        == "OK"
    )
    assert capacity_status({"feasible": False, "reason": "x"}, "optimal", "object")[0] == "WARN"


def test_config_id_node_yaml_lists_every_parameter_at_its_default(paper):
    """config/id_node.yaml, the parameter table (descriptors) and docs/ros_interface.md agree: one source."""
    import re
    from pathlib import Path

    import yaml

    root = Path(__file__).resolve().parents[1]
    from coop_dynamics.io.params_file import node_parameters

    data = yaml.safe_load((root / "config" / "id_node.yaml").read_text())
    assert list(data) == ["/**"]  # every node that reads it, in any namespace (issue 24)
    values = node_parameters(data, "/team1/id_node")
    # None: unset, commented; per-system defaults (joint_weights, payload): from the config, commented
    assert set(values) == {p.name for p in PARAMETERS if p.default(paper) is not None and not p.per_system}
    assert {p.name for p in PARAMETERS if p.per_system} == {"joint_weights", "payload"}
    for p in PARAMETERS:
        assert values.get(p.name, p.default(paper)) == p.default(paper), p.name
    readme = (root / "docs" / "ros_interface.md").read_text()
    row = next(line for line in readme.splitlines() if line.startswith("| `id_node` |"))
    missing = [p.name for p in PARAMETERS if not re.search(rf"`{p.name}`", row)]
    assert not missing, f"docs/ros_interface.md's id_node row lacks {missing}"


def test_weights_and_gains_are_bounded(paper):
    controller = Controller(paper)
    with pytest.raises(ValueError, match="joint_weights must lie within"):
        validate_settings(controller, _values(paper, joint_weights=[1e308] + [1.0] * (paper.dof - 1)))
    with pytest.raises(ValueError, match="kp"):
        validate_settings(controller, _values(paper, kp=1e300))
    with pytest.raises(ValueError, match="max_torque_ratio"):
        validate_settings(controller, _values(paper, max_torque_ratio=0.5))


def test_control_status_warns_for_any_set_outside_the_envelope_since_the_last_report(paper):
    """Issue 14: 6 of 8 sets beyond the envelope, the last one inside, gave OK. Now ERROR under ``report``
    (published as computed: issue 11 asks ERROR every time), WARN under ``saturate`` (clipped)."""
    from coop_dynamics.control.status import control_status

    controller = Controller(paper)
    s = validate_settings(controller, _values(paper))
    q = paper.initial_positions
    p0, r0 = object_pose(paper, q)
    out = controller.step(q, np.zeros(paper.dof), p0, r0, np.zeros(6), np.zeros(6))
    inside = np.zeros(paper.dof, dtype=bool)
    level, _, _ = control_status(s, {}, out, out.result.tau, inside, paper.joint_names, paper.stall_torques, 6, 0)
    assert level == "OK"
    level, text, values = control_status(
        s, {}, out, out.result.tau, inside, paper.joint_names, paper.stall_torques, 6, 6
    )
    assert level == "ERROR" and "6 command sets outside the motor envelope" in text
    assert values["saturated_commands_since_last_report"] == 6
    clipped = validate_settings(controller, _values(paper, envelope_policy="saturate"))
    level, text, _ = control_status(
        clipped, {}, out, out.result.tau, inside, paper.joint_names, paper.stall_torques, 6, 6
    )
    assert level == "WARN" and "(saturated)" in text
