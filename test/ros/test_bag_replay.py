"""Replay the committed closed-loop bag into a live (installed) id_node: it answers the recorded torques.

``bags/closed_loop`` holds the demo's run: the latched reference, every joint state of both
arms and every effort command id_node answered (lockstep: one command set per state set).
Publishing the reference and then the recorded joint states, set by set, into a fresh id_node
with the demo's parameters must give back the recorded commands.
"""

from __future__ import annotations

import time
from pathlib import Path

import launch_utils
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from coop_dynamics.io.bag_reader import read_bag
from msg_adapters import status_values

pytestmark = [pytest.mark.ros]

BAG = Path(__file__).resolve().parents[2] / "bags" / "closed_loop"
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
ARMS = ("arm1", "arm2")
SETS = 400  # replayed state sets (of 1501): enough to cover the move's start, keeps the test short


def _load():
    types = {"/object/reference": MultiDOFJointTrajectory}
    for a in ARMS:
        types[f"/{a}/joint_states"] = JointState
        types[f"/{a}/effort_commands"] = Float64MultiArray
    out = {t: [] for t in types}
    for m in read_bag(BAG, list(types)):
        out[m.topic].append(deserialize_message(bytes(m.data), types[m.topic]))
    return out


@pytest.mark.timeout(240)
def test_replayed_joint_states_give_the_recorded_torques(start_node, ros_node):
    assert (BAG / "metadata.yaml").is_file(), "bags/closed_loop missing: run scripts/make_bags.py"
    rec = _load()
    assert len(rec["/object/reference"]) == 1
    n_states = len(rec["/arm1/joint_states"])
    assert n_states == len(rec["/arm2/joint_states"]) and n_states > SETS
    for a in ARMS:  # lockstep: a command per state set (the last state may have none)
        assert len(rec[f"/{a}/effort_commands"]) >= n_states - 1

    accepted = []

    def on_diag(msg):
        for st in msg.status:
            if st.name == "/id_node: reference" and status_values(st).get("accepted") == "trajectory":
                accepted.append(True)

    answers = {a: [] for a in ARMS}
    subs = [ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)]
    for a in ARMS:
        subs.append(
            ros_node.create_subscription(
                Float64MultiArray, f"/{a}/effort_commands", lambda m, a=a: answers[a].append(np.array(m.data)), RELIABLE
            )
        )
    ref_pub = ros_node.create_publisher(MultiDOFJointTrajectory, "/object/reference", LATCHED)
    js_pub = {a: ros_node.create_publisher(JointState, f"/{a}/joint_states", RELIABLE) for a in ARMS}
    ref_pub.publish(rec["/object/reference"][0])

    config = launch_utils.share_path("config", "paper.yaml")
    node = start_node(
        "id_node", parameters={"config": str(config), "distribution": "zero_internal", "joint_state_qos": "reliable"}
    )  # test_id_node.RELIABLE_STATES
    assert ros_node.wait_for(lambda: accepted, timeout=60), node.describe()
    for a in ARMS:
        assert ros_node.wait_for_subscriber(js_pub[a], timeout=15), node.describe()
        assert ros_node.wait_for_publisher(subs[1 + ARMS.index(a)], timeout=15), node.describe()

    for k in range(SETS):
        for a in ARMS:
            js_pub[a].publish(rec[f"/{a}/joint_states"][k])
        assert ros_node.wait_for(lambda: all(len(answers[a]) > k for a in ARMS), timeout=10), (
            f"no answer to state set {k}\n" + node.describe()
        )
    for a in ARMS:
        got = np.array(answers[a][:SETS])
        want = np.array([np.array(m.data) for m in rec[f"/{a}/effort_commands"][:SETS]])
        np.testing.assert_allclose(got, want, atol=1e-12, rtol=0, err_msg=a)
    node.assert_running()


RATE = 5.0  # as `ros2 bag play -r 5`


@pytest.mark.timeout(240)
def test_a_replay_at_five_times_with_its_clock_gives_the_recorded_torques(start_node, ros_node, tmp_path):
    """The bag played as ``ros2 bag play -r 5 --clock`` would: every input message, /clock included, at
    one fifth of its recorded spacing, into an id_node on ``use_sim_time``.

    Every command it answers is the recorded command of the same state set (matched by the stamp of
    the internal wrench it publishes with it): the node answers by the states' stamps and its /clock
    time, never its wall clock. Its diagnostics are stamped in the bag's time, and before /clock moves
    its timers wait. (A set the node has no CPU for is dropped by its reader history of 100, as under
    `ros2 bag play`; on a quiet machine it answers every set; the test asks for half.)"""
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock

    assert (BAG / "metadata.yaml").is_file(), "bags/closed_loop missing: run scripts/make_bags.py"
    types = {"/object/reference": MultiDOFJointTrajectory, "/clock": Clock}
    for a in ARMS:
        types[f"/{a}/joint_states"] = JointState
    played = [
        (m.log_time_ns, m.topic, deserialize_message(bytes(m.data), types[m.topic])) for m in read_bag(BAG, list(types))
    ]
    recorded = _load()
    clock_ns = [msg.clock.sec * 10**9 + msg.clock.nanosec for _, topic, msg in played if topic == "/clock"]
    assert len(clock_ns) > 1000 and clock_ns == sorted(clock_ns)
    stamp_ns = lambda st: st.sec * 10**9 + st.nanosec  # noqa: E731
    set_of_stamp = {stamp_ns(m.header.stamp): k for k, m in enumerate(recorded["/arm1/joint_states"])}
    n_sets = len(recorded["/arm1/effort_commands"])

    diag_stamps, inputs = [], []

    def on_diag(msg):
        diag_stamps.append(stamp_ns(msg.header.stamp))
        inputs.extend(status_values(st) for st in msg.status if st.name == "/id_node: inputs")

    # the answers are recorded by recorder_node (as `ros2 bag record` beside `ros2 bag play`): this
    # process only plays, and a Python subscriber here could not take ~1,800 messages/s on a busy machine
    outputs = [f"/{a}/effort_commands" for a in ARMS] + ["/object/internal_wrench"]
    out_bag = tmp_path / "answers"
    recorder = start_node("recorder_node", parameters={"output": str(out_bag), "topics": outputs})
    deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    sub = ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    # the player's writers keep every sample until the node has it (a KEEP_LAST 100 writer ahead of a
    # busy reader drops whole sets silently, as a player would not)
    pubs = {
        "/object/reference": ros_node.create_publisher(MultiDOFJointTrajectory, "/object/reference", LATCHED),
        "/clock": ros_node.create_publisher(Clock, "/clock", deep),
    }
    for a in ARMS:
        pubs[f"/{a}/joint_states"] = ros_node.create_publisher(JointState, f"/{a}/joint_states", deep)

    config = launch_utils.share_path("config", "paper.yaml")
    # on_invalid_input stop: a set refused on a starved machine (an input timeout) sends nothing, so the
    # k-th command of each arm is the k-th computed one, the one of the k-th internal wrench's stamp
    node = start_node(
        "id_node",
        parameters={
            "config": str(config),
            "distribution": "zero_internal",
            "use_sim_time": True,
            "on_invalid_input": "stop",
            "joint_state_qos": "reliable",
        },
    )
    for topic, pub in pubs.items():
        assert ros_node.wait_for_subscriber(pub, timeout=15), f"{topic}\n" + node.describe()
    assert ros_node.wait_for_publisher(sub, timeout=15), node.describe()
    # the recorder has subscribed to each of id_node's outputs
    assert ros_node.wait_for(
        lambda: all(ros_node.count_subscribers(t) >= 1 and ros_node.count_publishers(t) >= 1 for t in outputs),
        timeout=20,
    ), recorder.describe()
    # the bag's first message is the latched reference: the player waits for the node to take it
    # (its IK), as a user starts `ros2 bag play` once the node is up. (Its log line, not /diagnostics:
    # on use_sim_time the node's timers wait for /clock to move.)
    assert played[0][1] == "/object/reference"
    pubs["/object/reference"].publish(played[0][2])
    assert node.wait_for_output("trajectory reference:", timeout=60), node.describe()
    assert not diag_stamps, "diagnostics before /clock moved: the node's timers are not on sim time"

    first, start = played[1][0], time.monotonic()
    for log_ns, topic, msg in played[1:]:
        due = start + (log_ns - first) * 1e-9 / RATE
        while (wait := due - time.monotonic()) > 0:
            ros_node.executor.spin_once(timeout_sec=wait)
        pubs[topic].publish(msg)
    took = time.monotonic() - start
    # every state in the node's reader history (taken, or dropped there as the docstring says), then /clock ticks,
    # a diagnostics period on each, until the node's report stands still: its counts the same after two ticks. (The
    # first report after the replay came while a starved node was still taking its last sets: 1005 commands counted,
    # 1195 recorded. A tick or a timer event may come late on a busy machine: a tick without a report is no report.)
    for topic, pub in pubs.items():
        assert pub.wait_for_all_acked(Duration(seconds=30)), f"{topic} not acknowledged\n" + node.describe()
    counts = lambda v: (v["commands"], v["arm1.received"], v["arm2.received"])  # noqa: E731
    inputs.clear()
    reports: list = []
    for k in range(1, 21):
        n = len(inputs)
        tick = Clock()
        tick.clock.sec, tick.clock.nanosec = divmod(clock_ns[-1] + k * 10**9, 10**9)
        pubs["/clock"].publish(tick)
        if ros_node.wait_for(lambda: len(inputs) > n, timeout=1.0):
            reports.append(inputs[-1])
            if len(reports) >= 2 and counts(reports[-2]) == counts(reports[-1]):
                break
    assert len(reports) >= 2 and counts(reports[-2]) == counts(reports[-1]), (
        [counts(r) for r in reports],
        node.describe(),
    )
    commands = int(inputs[-1]["commands"])
    report = f"id_node: {inputs[-1]}\n" + node.describe() + recorder.describe()
    # every command the node sent is in the recorder's queues once it is acknowledged; SIGINT then drains them
    assert recorder.stop() == 0, recorder.describe()
    got = {t: [] for t in outputs}
    for m in read_bag(out_bag, outputs):
        got[m.topic].append(
            deserialize_message(bytes(m.data), WrenchStamped if "wrench" in m.topic else Float64MultiArray)
        )
    answers = {a: [np.array(m.data) for m in got[f"/{a}/effort_commands"]] for a in ARMS}
    wrench_stamps = [stamp_ns(m.header.stamp) for m in got["/object/internal_wrench"]]

    recorded_span = (played[-1][0] - first) * 1e-9
    assert took < recorded_span / RATE * 1.5 + 1.0, f"the replay took {took:.2f} s of {recorded_span:.2f} s at {RATE}x"
    count = len(wrench_stamps)
    assert all(len(answers[a]) == count for a in ARMS) and count == commands, (
        [len(answers[a]) for a in ARMS],
        count,
        commands,
        report,
    )
    assert count >= 0.5 * n_sets, f"{count} of {n_sets} sets answered at {RATE}x; {report}"
    sets = [set_of_stamp[s] for s in wrench_stamps]
    assert sets == sorted(set(sets)), "answers out of order or twice"
    for a in ARMS:
        want = np.array([np.array(recorded[f"/{a}/effort_commands"][k].data) for k in sets])
        # (1e-9 N m: the bag was made by an earlier build; its reference IK, solved to a tolerance, and
        # the kernel's rounding moved the torques by up to 7e-11 N m since)
        np.testing.assert_allclose(np.array(answers[a]), want, atol=1e-9, rtol=0, err_msg=a)
    # the node's clock followed /clock: its diagnostics are stamped in the bag's time or at the ticks
    # after it, never today's (on a busy machine the timer may first fire at a tick, not within the 1.5 s)
    last_tick = clock_ns[-1] + 20 * 10**9
    assert diag_stamps and all(clock_ns[0] <= s <= last_tick for s in diag_stamps), (
        diag_stamps[:3],
        clock_ns[0],
        clock_ns[-1],
    )
    node.assert_running()
