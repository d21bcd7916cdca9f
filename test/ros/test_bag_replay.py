"""Replay the committed closed-loop bag into a live (installed) id_node: it answers the recorded torques.

``bags/closed_loop`` holds the demo's run: the latched reference, every joint state of both
arms and every effort command id_node answered (lockstep: one command set per state set).
Publishing the reference and then the recorded joint states, set by set, into a fresh id_node
with the demo's parameters must give back the recorded commands.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

import launch_utils
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from coop_dynamics.io.bag_reader import read_bag
from msg_adapters import status_values

pytestmark = [pytest.mark.ros]

BAG = Path(__file__).resolve().parents[2] / "bags" / "closed_loop"
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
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
            if st.name == "id_node: reference" and status_values(st).get("accepted") == "trajectory":
                accepted.append(True)

    answers = {a: [] for a in ARMS}
    subs = [ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)]
    for a in ARMS:
        subs.append(ros_node.create_subscription(Float64MultiArray, f"/{a}/effort_commands",
                                                 lambda m, a=a: answers[a].append(np.array(m.data)), RELIABLE))
    ref_pub = ros_node.create_publisher(MultiDOFJointTrajectory, "/object/reference", LATCHED)
    js_pub = {a: ros_node.create_publisher(JointState, f"/{a}/joint_states", RELIABLE) for a in ARMS}
    ref_pub.publish(rec["/object/reference"][0])

    config = launch_utils.share_path("config", "paper.yaml")
    node = start_node("id_node", parameters={"config": str(config), "distribution": "zero_internal"})
    assert ros_node.wait_for(lambda: accepted, timeout=60), node.describe()
    for a in ARMS:
        assert ros_node.wait_for_subscriber(js_pub[a], timeout=15), node.describe()
        assert ros_node.wait_for_publisher(subs[1 + ARMS.index(a)], timeout=15), node.describe()

    for k in range(SETS):
        for a in ARMS:
            js_pub[a].publish(rec[f"/{a}/joint_states"][k])
        assert ros_node.wait_for(lambda: all(len(answers[a]) > k for a in ARMS), timeout=10), \
            f"no answer to state set {k}\n" + node.describe()
    for a in ARMS:
        got = np.array(answers[a][:SETS])
        want = np.array([np.array(m.data) for m in rec[f"/{a}/effort_commands"][:SETS]])
        np.testing.assert_allclose(got, want, atol=1e-12, rtol=0, err_msg=a)
    node.assert_running()
