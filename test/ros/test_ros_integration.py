"""Fitting into a ROS system (issue 11): relative names that a namespace moves, frames checked.

* ``--ros-args -r __ns:=/team1`` moves id_node's and plant_node's topics (joint states, commands,
  object state and internal wrench) under /team1; /clock and /diagnostics stay global, as ROS
  tools expect them;
* a reference whose header.frame_id is not the world frame is refused by name.
"""

from __future__ import annotations

import launch_utils
import numpy as np
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_hardening_id_node import Stamps, count, start_id_node  # noqa: F401 (a fixture)
from test_id_node import RELIABLE_STATES, consistent_rates, trajectory_reference

from coop_dynamics.model.config import load_system  # noqa: E402
from msg_adapters import reference_msg  # noqa: E402

TIMEOUT = 15.0


def test_a_namespace_moves_the_nodes_topics(start_node, ros_node, paths):
    system = load_system(paths["paper"])
    ns = "/team1"
    start_node(
        "id_node",
        # (reliable joint states, as coop_team and the demo give id_node beside a lockstep plant: one state lost on the
        # best-effort default stopped this loop in state 63 under load)
        ros_args=["--params-file", str(paths["params"]), "-p", f"config:={paths['paper']}", *RELIABLE_STATES]
        + ["-r", f"__ns:={ns}"],
    )
    start_node(
        "plant_node", parameters={"config": str(paths["paper"]), "lockstep": True}, ros_args=["-r", f"__ns:={ns}"]
    )
    arms = [a.name for a in system.arms]
    commands = {a: ros_node.collect(Float64MultiArray, f"{ns}/{a}/effort_commands", 100)[0] for a in arms}
    states = {a: ros_node.collect(JointState, f"{ns}/{a}/joint_states", 100)[0] for a in arms}
    # the plant's states reach the id_node under /team1 and its commands come back: the loop runs
    assert ros_node.wait_for(lambda: all(len(commands[a]) >= 5 for a in arms), TIMEOUT)
    assert ros_node.wait_for(lambda: all(len(states[a]) >= 5 for a in arms), TIMEOUT)
    names = dict(ros_node.get_topic_names_and_types())
    for topic in (
        f"{ns}/arm1/joint_states",
        f"{ns}/arm1/effort_commands",
        f"{ns}/object/state",
        f"{ns}/object/internal_wrench",
        f"{ns}/object/reference",
        "/clock",
        "/diagnostics",
    ):
        assert topic in names, (topic, sorted(names))
    assert "/arm1/joint_states" not in names and "/arm1/effort_commands" not in names


def test_a_reference_in_another_frame_is_refused(start_id_node, system):  # noqa: F811
    node = start_id_node()
    for n, frame in enumerate(("map", ""), start=1):  # one at a time: the topic keeps the last one only
        node.ref_pub.publish(reference_msg(trajectory_reference(system), frame_id=frame))
        status = node.status("reference", lambda v: count(v, "rejected.reference.header.frame_id") == n, timeout=30.0)
    assert status.get("accepted") == "none", status
    assert "frame 'map'" in node.proc.stderr() and "world frame 'world'" in node.proc.stderr()
    node.ref_pub.publish(reference_msg(trajectory_reference(system), frame_id="world"))
    node.status("reference", lambda v: v.get("accepted") == "trajectory", timeout=30.0)
    q = system.initial_positions
    before = node.command_counts()
    node.publish_set(q, consistent_rates(system, seed=1), Stamps()())
    assert np.all(np.isfinite(node.wait_commands(before)))


def test_sensor_data_qos_takes_a_best_effort_driver(start_id_node, ros_node, system):  # noqa: F811
    """A driver publishing with the sensor-data QoS (best effort) reaches id_node with
    joint_state_qos sensor_data; its commands come back."""
    from rclpy.qos import qos_profile_sensor_data

    node = start_id_node(joint_state_qos="sensor_data")
    pubs = [
        ros_node.create_publisher(JointState, f"/{a.name}/joint_states", qos_profile_sensor_data) for a in system.arms
    ]
    for pub in pubs:
        assert ros_node.wait_for_subscriber(pub, timeout=TIMEOUT)
    q, dq = system.initial_positions, consistent_rates(system, seed=4)
    stamp = Stamps()
    # best effort: a sample sent before the reader has matched this writer is dropped (nothing
    # resends it), so the first set is sent until it is answered
    t0 = stamp()
    warm = node.command_counts()

    def answered_first() -> bool:
        for k, pub in enumerate(pubs):
            pub.publish(node.joint_state(k, q, dq, t0))
        return node.ros.wait_for(lambda: all(c > n for c, n in zip(node.command_counts(), warm)), 0.2)

    assert launch_utils.wait_for(answered_first, TIMEOUT), node.proc.describe()
    got = 0
    for _ in range(20):
        before = node.command_counts()
        t = stamp()
        for k, pub in enumerate(pubs):
            pub.publish(node.joint_state(k, q, dq, t))
        node.wait_commands(before)
        got += 1
    assert got == 20


def test_one_joint_states_topic_in_and_ros2_control_commands_out(start_node, ros_node, system, defaults, paths):
    """ros2_control's shape: every joint in one /joint_states message (any order, other joints
    too), commands on each arm's effort forward_command_controller (<name>/commands), config
    joint order; the torques are the per-arm mode's."""
    from test_id_node import oracle

    from coop_dynamics.model.kinematics import object_pose

    controllers = ["left_effort_controller", "right_effort_controller"]
    proc = start_node(
        "id_node",
        ros_args=["--params-file", str(paths["params"]), "-p", f"config:={paths['paper']}"],
        parameters={
            "joint_states_topic": "joint_states",
            "effort_controllers": controllers,
            "max_torque_ratio": 100.0,
            "joint_state_qos": "reliable",
        },
    )
    # (the oracle's states ask 2-6 x stall: UNGUARDED; single sets: test_id_node.RELIABLE_STATES)
    pub = ros_node.create_publisher(JointState, "/joint_states", 100)
    collected = {c: ros_node.collect(Float64MultiArray, f"/{c}/commands", 100) for c in controllers}
    got = {c: v[0] for c, v in collected.items()}
    assert ros_node.wait_for_subscriber(pub, timeout=TIMEOUT), proc.describe()
    for _, sub in collected.values():
        assert ros_node.wait_for_publisher(sub, timeout=TIMEOUT), proc.describe()
    q, dq = system.initial_positions, consistent_rates(system, seed=6)
    names = list(system.joint_names)
    order = list(reversed(range(len(names))))  # any order, plus a joint of another device
    msg = JointState(
        name=[names[i] for i in order] + ["gripper_finger"],
        position=[float(q[i]) for i in order] + [0.01],
        velocity=[float(dq[i]) for i in order] + [0.0],
    )
    msg.header.stamp.sec = 3
    pub.publish(msg)
    assert ros_node.wait_for(lambda: all(got[c] for c in controllers), TIMEOUT), proc.describe()
    p0, r0 = object_pose(system, q)
    expected = oracle(system, defaults).step(q, dq, p0, r0, np.zeros(6), np.zeros(6)).result.tau
    tau = np.concatenate([np.asarray(got[c][-1].data) for c in controllers])
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-9)
    assert len(got[controllers[0]]) == 1 and len(got[controllers[1]]) == 1  # one set: one command per arm
