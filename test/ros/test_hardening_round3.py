"""Hardening round 3 (issue 25), each case against the INSTALLED nodes: no request stalls control, no stamp
pattern freezes it, no parameter reads or writes files.

Timing is judged by ratios only (the machine is shared): the control round trips while a large message
is handled against the same run's baseline, never against a number of milliseconds.
"""

from __future__ import annotations

import os
import signal
import statistics
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState  # noqa: E402
from test_hardening_id_node import Stamps, count, raw_js  # noqa: F401
from test_id_node import RELIABLE_STATES, UNGUARDED, IdNodeClient, consistent_rates
from trajectory_msgs.msg import JointTrajectoryPoint  # noqa: E402

from coop_dynamics.model.kinematics import object_pose  # noqa: E402
from coop_dynamics.model.rotations import matrix_to_quaternion  # noqa: E402
from msg_adapters import ObjectReference  # noqa: E402

TIMEOUT = 15.0
#: a control round trip while a large message is handled may take this many times the baseline median
#: (the old code: ~650 for a 10**6-name joint state, ~1500 for a 2*10**5-point typed request)
PAUSE_RATIO = 100.0
#: large messages sent, one after the other, until one is handled within PAUSE_RATIO: 100 baseline medians
#: are ~0.2 s, and one scheduling stall of id_node on a loaded 2-core machine alone is that long (a ratio of
#: 270 was seen once, 0.54 s); the old code's pause is its own work, in every trial, so it fails all three
PAUSE_TRIALS = 3


@pytest.fixture
def other():
    """A second rclpy context (its own DDS participant) that sends the large messages: a large reliable sample
    can hold up its participant's other writers (a lost fragment waits for a heartbeat: 2 s seen here),
    which would pause the test's own control stream, not the node's. ``(node, executor)``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("large_sender", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    context.try_shutdown()


@pytest.fixture
def start_id(start_node, ros_node, system, paths):
    def start(*ros_args: str, **parameters) -> IdNodeClient:
        proc = start_node(
            "id_node",
            ros_args=[
                "--params-file",
                str(paths["params"]),
                "-p",
                f"config:={paths['paper']}",
                *RELIABLE_STATES,
                *ros_args,
            ],
            parameters=parameters,
        )
        client = IdNodeClient(ros_node, system, proc)
        client.wait_connected()
        return client

    return start


def round_trip(node: IdNodeClient, q, dq, stamp: float) -> float:
    before = node.command_counts()
    t = time.perf_counter()
    node.publish_set(q, dq, stamp)
    node.wait_commands(before, timeout=60.0)
    dt = time.perf_counter() - t
    assert node.command_counts() == [n + 1 for n in before]
    return dt


def rejected(node: IdNodeClient, key: str) -> int:
    """The newest count of ``rejected.<key>`` on /diagnostics (0 before any), without waiting."""
    for arr in reversed(node.diagnostics):
        for st in arr.status:
            if st.name == "/id_node: inputs":
                return next((int(v.value) for v in st.values if v.key == f"rejected.{key}"), 0)
    return 0


def trips_until(node: IdNodeClient, q, dq, stamps: Stamps, done, after: int = 20) -> list[float]:
    """Control round trips until ``done()``, then ``after`` more."""
    out, end = [], time.monotonic() + 120.0
    while not done() and time.monotonic() < end:
        out.append(round_trip(node, q, dq, stamps()))
    assert done(), node.proc.describe()
    return out + [round_trip(node, q, dq, stamps()) for _ in range(after)]


# ------------------------------------------------------------------------------ item 1: size checks
def vm_rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS")) / 1024


def test_a_million_name_joint_state_is_refused_by_its_size_unconverted(start_id, other, system):
    """It cost 1-1.4 s of control and 430 MB (RSS 82 -> 508 MB, still 347 MB after): rclpy converted it,
    then the mapper indexed its names. Now its bytes are refused by their size, unread."""
    import launch_utils

    node = start_id(*UNGUARDED, input_timeout=30.0)
    q, dq, stamps = system.initial_positions, consistent_rates(system, seed=31), Stamps(1.0)
    baseline = [round_trip(node, q, dq, stamps()) for _ in range(40)]
    rss = vm_rss_mb(node.proc.pid)
    big = JointState(name=[f"j{i}" for i in range(10**6)], position=[0.0] * 10**6, velocity=[0.0] * 10**6)
    sender, executor = other
    big_pub = sender.create_publisher(JointState, "/arm1/joint_states", 1)
    assert launch_utils.wait_for_subscriber(big_pub, 1, TIMEOUT, executor=executor)
    ratios = []
    for k in range(1, PAUSE_TRIALS + 1):
        big_pub.publish(big)
        trips = trips_until(node, q, dq, stamps, lambda k=k: rejected(node, "joint_state.size") >= k)  # all answered
        ratios.append(max(trips) / statistics.median(baseline))  # (the 28 MB take itself: ~30 ms)
        if k == 1:
            grown = vm_rss_mb(node.proc.pid) - rss
            assert grown < 150.0, f"RSS grew by {grown:.0f} MB (the 28 MB message and its copies: well under 150)"
        if ratios[-1] < PAUSE_RATIO:
            break
    assert min(ratios) < PAUSE_RATIO, (ratios, statistics.median(baseline))
    assert "more than 65536: refused unread" in node.proc.stderr()
    assert rejected(node, "joint_state.name") == 0
    node.proc.assert_running()


def test_an_oversized_typed_capacity_request_is_refused_before_conversion(start_id, ros_node, other, system):
    """A 10**6-point joint_trajectory stopped control for ~20 s (rclpy converted it on the executor thread);
    now the sizes are read in the C message by a thread of its own and the request is refused by field."""
    import launch_utils

    from coop_dynamics_interfaces.srv import QueryCapacity

    node = start_id(*UNGUARDED, input_timeout=30.0)
    q, dq, stamps = system.initial_positions, consistent_rates(system, seed=32), Stamps(1.0)
    sender, executor = other
    client = sender.create_client(QueryCapacity, "/id_node/query_capacity_typed")
    assert launch_utils.wait_for_service(client, TIMEOUT, executor=executor), node.proc.describe()
    baseline = [round_trip(node, q, dq, stamps()) for _ in range(40)]
    request = QueryCapacity.Request(method="zero_internal")
    request.joint_trajectory.joint_names = list(system.joint_names)
    point = JointTrajectoryPoint()
    request.joint_trajectory.points = [point] * 200_001
    ratios = []
    for _ in range(PAUSE_TRIALS):
        future = client.call_async(request)
        trips = trips_until(node, q, dq, stamps, lambda f=future: executor.spin_once(timeout_sec=0) or f.done())
        response = future.result()
        assert not response.success and response.reason.startswith("joint_trajectory.points: 200001 points"), response
        assert "refused before conversion" in response.reason
        ratios.append(max(trips) / statistics.median(baseline))
        if ratios[-1] < PAUSE_RATIO:
            break
    assert min(ratios) < PAUSE_RATIO, (ratios, statistics.median(baseline))  # the old code: ~1500
    node.proc.assert_running()


# ------------------------------------------------------------------------------ item 2: stamps
def test_a_burst_of_stamps_far_ahead_never_captures_the_stream(start_id, system):
    """Sim-time stamps from 1 s on a wall-time id_node (the default), then 50 states 1000 s ahead: they
    used to be followed after 5 (then every valid state was 'backwards'); each is refused by itself."""
    node = start_id(*UNGUARDED, on_invalid_input="stop", input_timeout=30.0)
    q, dq, stamps = system.initial_positions, consistent_rates(system, seed=33), Stamps(1.0)
    round_trip(node, q, dq, stamps())
    arm1 = list(system.arms[0].joint_names)
    for k in range(50):  # (a burst: IdNodeClient's writers keep 100, JS_DEPTH)
        node.js_pubs[0].publish(raw_js(arm1, q[:3], dq[:3], stamps.t + 1000.0 + 1e-3 * k))
    for _ in range(100):  # every valid set answered, exactly once
        round_trip(node, q, dq, stamps())
    inputs = node.status("inputs", lambda v: count(v, "commands") == 101)
    assert count(inputs, "rejected") == 50 == count(inputs, "rejected.joint_state.header.stamp"), inputs
    clock = node.status("clock", lambda v: v["_level"] == 2)
    assert "use_sim_time" in clock["_message"] and int(clock["refused.jump"]) == 50, clock
    assert "never followed" in node.proc.stderr()


def test_a_stamp_just_ahead_of_the_clock_is_refused_and_the_stream_goes_on(start_id, system):
    """Wall-time stamps on a wall-time node: one state 0.9 s ahead (within the old 1 s bound, then the
    floor: about 0.9 s of valid states refused) is refused against the clock read at the check."""
    node = start_id(*UNGUARDED, on_invalid_input="stop", input_timeout=30.0)
    q, dq = system.initial_positions, consistent_rates(system, seed=34)
    arm1 = list(system.arms[0].joint_names)
    for k in range(300):
        if k == 50:
            node.js_pubs[0].publish(raw_js(arm1, q[:3], dq[:3], time.time() + 0.9))
        round_trip(node, q, dq, round(time.time(), 6))
    inputs = node.status("inputs", lambda v: count(v, "commands") == 300)
    assert count(inputs, "rejected") == 1 and count(inputs, "rejected.joint_state.header.stamp") == 1, inputs
    assert node.status("clock")["_level"] == 0  # on the clock: no mismatch
    assert "in the future" in node.proc.stderr() and "read at this check" in node.proc.stderr()


def test_after_a_stall_valid_states_are_not_future(start_id, system):
    """The bound came from a clock read by a 50 ms timer: after a stall (here the node is stopped for
    1.5 s while the arms go on publishing wall-time stamps) hundreds of valid states were 'in the future'."""
    node = start_id(*UNGUARDED, on_invalid_input="stop", input_timeout=30.0)
    q, dq = system.initial_positions, consistent_rates(system, seed=35)
    round_trip(node, q, dq, round(time.time(), 6))
    os.killpg(node.proc.pid, signal.SIGSTOP)
    try:
        end = time.monotonic() + 1.5
        while time.monotonic() < end:  # the last ones the writers keep are stamped > 1 s after the last clock read
            node.publish_set(q, dq, round(time.time(), 6))
            node.ros.wait_for(lambda: False, 0.005)  # pacing the publisher (nothing asserted on it)
    finally:
        os.killpg(node.proc.pid, signal.SIGCONT)

    # After the backlog, fresh sets until id_node reports 52 received on arm 1 (counted, not timed: the
    # backlog's size is the writers', and a KEEP_LAST writer overwrites sets a busy reader has not
    # acknowledged, so a fixed number of sends may arrive as fewer on a loaded machine).
    def enough(values: dict) -> bool:
        return count(values, "arm1.received") >= 52

    end = time.monotonic() + 30.0
    while time.monotonic() < end and not node.ros.wait_for(
        lambda: node.newest_status("inputs", enough) is not None, 0.005
    ):
        node.publish_set(q, dq, round(time.time(), 6))
    inputs = node.status("inputs", enough)
    assert count(inputs, "rejected.joint_state.header.stamp") == 0, inputs


def test_every_input_refused_is_an_error_and_hold_last_gives_up(start_id, system):
    """States that keep going backwards: nothing is re-sent (commands <= computed sets), control is ERROR,
    and after hold_timeout hold_last gives up with one zero set."""
    node = start_id(*UNGUARDED, hold_timeout=0.3, input_timeout=30.0)
    q, dq, stamps = system.initial_positions, consistent_rates(system, seed=36), Stamps(50.0)
    round_trip(node, q, dq, stamps())
    before = node.command_counts()

    def in_flight() -> int:  # sets sent (one before the loop) that id_node has not reported received on both arms
        v = node.newest_status("inputs") or {}
        return 1 + k - min(count(v, "arm1.received"), count(v, "arm2.received"))

    # a clock that went back 40 s, for longer than a diagnostics period. Every set must reach the node (each is
    # counted below), so at most 50 are sent ahead of what it reported received: neither the writers' histories
    # (JS_DEPTH) nor its reader's (100) overflow while it is starved (unbounded, ~750 sets went out in the 1.5 s)
    k, end = 0, time.monotonic() + 1.5
    while time.monotonic() < end:
        if in_flight() >= 50:
            assert node.ros.wait_for(lambda: in_flight() < 50, TIMEOUT), node.proc.describe()
            continue
        node.publish_set(q, dq, 10.0 + 1e-3 * k)
        node.ros.wait_for(lambda: False, 0.002)  # pacing the publisher (nothing asserted on it)
        k += 1
    assert node.ros.wait_for(lambda: node.command_counts() == [n + 1 for n in before], TIMEOUT), node.proc.describe()
    assert all(not any(c[-1].data) for c in node.commands)  # the one set after the give-up: zeros
    control = node.status("control", lambda v: "gave up" in v.get("hold", ""))
    inputs = node.status("inputs", lambda v: count(v, "rejected") >= 2 * k)
    assert count(inputs, "commands") == count(inputs, "sets_computed") == 1 and count(inputs, "policy_publishes") == 1
    control = node.status("control", lambda v: v["_level"] == 2 and "every input refused" in v["_message"])
    assert "joint_state.header.stamp" in control["_message"], control
    assert "hold_last gave up" in node.proc.stderr()


# ------------------------------------------------------------------------------ item 4: torque guard
def test_the_default_guard_never_publishes_beyond_the_motors(start_id, system):
    """A setpoint 3.5 cm off asks ~40x stall under kp 100: published under envelope_policy report with
    the old default max_torque_ratio 100; the default 2 refuses it, and nothing is repeated."""
    node = start_id(input_timeout=30.0)
    q = system.initial_positions
    dq = np.zeros(system.dof)
    stamps = Stamps(1.0)
    round_trip(node, q, dq, stamps())  # the hold at rest: inside the envelope
    p0, r0 = object_pose(system, q)
    node.publish_reference(ObjectReference.setpoint(p0 + np.array([0.035, 0.0, 0.0]), matrix_to_quaternion(r0)))
    node.status("reference", lambda v: v.get("accepted") == "setpoint", timeout=30.0)
    before = node.command_counts()
    for _ in range(5):
        node.publish_set(q, dq, stamps())
    inputs = node.status("inputs", lambda v: count(v, "rejected.non_physical_torque") == 5)
    assert count(inputs, "commands") == 1, inputs
    # nothing repeated; at most the one zero set of hold_last giving up (hold_timeout 0.5 s)
    assert node.command_counts() in (before, [n + 1 for n in before]), node.command_counts()
    assert all(not any(m.data) for got, n in zip(node.commands, before) for m in got[n:])
    for got in node.commands:
        for msg in got:
            assert np.all(np.abs(msg.data) <= 2.0 * system.stall_torques[:3] + 1e-12)
    assert "beyond max_torque_ratio 2 x its stall torque" in node.proc.stderr()


# ------------------------------------------------------------------------------ item 3: files
def test_file_and_mode_parameters_are_read_only_on_every_node(start_node, ros_node, paper, tmp_path):
    """reference_node created any folder tree (cache_dir) and wrote a cache file into it at run time, and a
    refusal quoted a file's first line. Every node's file and mode parameters now refuse a change, the
    reason quotes no file, and the file system is unchanged."""
    import launch_utils
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.srv import SetParameters

    secret = tmp_path / "secret.yaml"
    secret.write_text("SECRET_FIRST_LINE: {not: [valid\n")
    evil = tmp_path / "evil"
    procs = {
        "id_node": start_node("id_node", parameters={"config": str(paper)}),
        "plant_node": start_node("plant_node", parameters={"config": str(paper), "lockstep": True}),
        "reference_node": start_node(
            "reference_node", parameters={"config": str(paper), "cache_dir": str(tmp_path / "cache")}
        ),
        "recorder_node": start_node("recorder_node", parameters={"output": str(tmp_path / "rec" / "run")}),
    }
    attempts = {
        "id_node": {"config": str(secret)},
        "plant_node": {"config": str(secret), "lockstep": False},
        "reference_node": {"config": str(secret), "mode": "paper_forward", "cache_dir": str(evil / "a" / "b")},
        "recorder_node": {"output": str(evil / "bag"), "config": str(secret)},
    }
    clients = {}
    for name, proc in procs.items():
        clients[name] = ros_node.create_client(SetParameters, f"/{name}/set_parameters")
        assert ros_node.wait_for_service(clients[name], timeout=30.0), proc.describe()

    def snapshot() -> set:
        skip = ("processes", "rec")
        return {p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.relative_to(tmp_path).parts[0] not in skip}

    files = snapshot()
    for name, values in attempts.items():
        for param, value in values.items():
            req = SetParameters.Request()
            req.parameters = [ParameterMsg(name=param, value=launch_utils.parameter_value(value))]
            result = ros_node.call_service(clients[name], req, timeout=TIMEOUT).results[0]
            assert not result.successful and "read-only" in result.reason, (name, param, result.reason)
            assert "SECRET" not in result.reason
    assert snapshot() == files and not evil.exists()
    for proc in procs.values():
        proc.assert_running()


# ------------------------------------------------------------------------------ item 8: one exit code
@pytest.mark.parametrize("problem", ["not_yaml", "duplicate_key"])
def test_a_bad_config_is_one_line_and_exit_2_on_every_node(start_node, tmp_path, problem):
    """id_node exited 1 where the other nodes and the CLI exit 2; a key given twice was taken silently."""
    import launch_utils

    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: broken\narms: [\n"
        if problem == "not_yaml"
        else launch_utils.share_path("config", "paper.yaml").read_text() + "\nname: again\n"
    )
    procs = {
        exe: start_node(exe, parameters={"config": str(bad)}, name=f"{exe}_{problem}")
        for exe in ("id_node", "plant_node", "reference_node", "recorder_node")
    }
    for exe, proc in procs.items():
        assert launch_utils.wait_for(lambda: not proc.is_running(), 60.0), proc.describe()
        assert proc.returncode == 2, (exe, proc.describe())
        err = [line for line in proc.stderr().splitlines() if line.strip()]
        assert "bad.yaml" in err[-1] and "Traceback" not in proc.stderr(), (exe, proc.describe())
        if problem == "duplicate_key":
            assert "repeats the key 'name'" in err[-1], (exe, err[-1])
