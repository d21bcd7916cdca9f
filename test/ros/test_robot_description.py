"""Arms from the ``robot_description`` topic (issue 11, item 3), through the INSTALLED nodes.

The config is config/two_pandas.yaml with every arm's ``urdf: {file: package://...}`` replaced by
``urdf: {source: robot_description}``; the URDF text is example-robot-data's Panda (resolved
through the installed package), published here latched (std_msgs/String, reliable, transient
local) as robot_state_publisher does. The torques of that id_node are compared with those of a
second id_node reading the file-based config (in its own namespace) on the same joint states.
A bad URDF is refused with an error naming what is wrong, the node keeps running and takes the
corrected URDF when it comes.
"""

from __future__ import annotations

import time

import launch_utils
import numpy as np
import pytest
import yaml
from rcl_interfaces.srv import ListParameters  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402

from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.urdf import resolve_package_uri  # noqa: E402
from msg_adapters import joint_state_msg  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
TIMEOUT = 20.0
PANDA = "package://example-robot-data/robots/panda_description/urdf/panda.urdf"
LATCHED = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
DEPTH = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def configs(tmp_path):
    """(file-based config, the same with source: robot_description, the file-based system)."""
    file_config = launch_utils.share_path("config", "two_pandas.yaml")
    data = yaml.safe_load(file_config.read_text())
    for arm in data["arms"]:
        assert arm["urdf"].pop("file") == PANDA
        arm["urdf"]["source"] = "robot_description"
    topic_config = tmp_path / "two_pandas_from_topic.yaml"
    topic_config.write_text(yaml.safe_dump(data))
    return file_config, topic_config, load_system(str(file_config))


def _latched_description(ros_node, text: str):
    pub = ros_node.create_publisher(String, "/robot_description", LATCHED)
    pub.publish(String(data=text))
    return pub


class Team:
    """Joint-state publishers and effort-command collectors of one namespace."""

    def __init__(self, ros_node, system, ns: str = "") -> None:
        self.ros, self.system = ros_node, system
        self.pubs = [ros_node.create_publisher(JointState, f"{ns}/{a.name}/joint_states", DEPTH) for a in system.arms]
        self.commands = [[] for _ in system.arms]
        self.subs = [
            ros_node.create_subscription(
                Float64MultiArray,
                f"{ns}/{a.name}/effort_commands",
                lambda m, k=k: self.commands[k].append(np.array(m.data)),
                DEPTH,
            )
            for k, a in enumerate(system.arms)
        ]

    def wait_connected(self, proc) -> None:
        for pub in self.pubs:
            assert self.ros.wait_for_subscriber(pub, timeout=TIMEOUT), proc.describe()
        for sub in self.subs:
            assert self.ros.wait_for_publisher(sub, timeout=TIMEOUT), proc.describe()

    def send_until_answered(self, q, stamp: float, timeout: float) -> float:
        """Send sets at rest (``q``, zero rates; stamps from ``stamp``, 1 ms apart) until every arm has a command;
        the next free stamp. A reader that sees the node's command publisher (wait_connected) does not mean the
        publisher has matched the reader yet: a command published before that is lost (discovery runs on both
        sides; a single set went unanswered that way once in a full run)."""
        dq = np.zeros(self.system.dof)
        deadline = time.monotonic() + timeout
        while not all(self.commands) and time.monotonic() < deadline:
            self.send(q, dq, stamp)
            stamp = round(stamp + 0.001, 9)
            self.ros.wait_for(lambda: all(self.commands), 0.05)
        assert all(self.commands), f"no command for sets at rest within {timeout} s"
        return stamp

    def send(self, q, dq, stamp: float) -> None:
        for arm, sl, pub in zip(self.system.arms, self.system.arm_slices, self.pubs):
            pub.publish(joint_state_msg(list(arm.joint_names), q[sl].tolist(), dq[sl].tolist(), stamp=stamp))

    def sets(self, n: int) -> list[np.ndarray]:
        return [np.concatenate([c[k] for c in self.commands]) for k in range(n)]


#: single sets (test_id_node.RELIABLE_STATES), answered one by one: input_timeout 30 s, since a stall of
#: the test process longer than the default 0.1 s (0.13 s seen under load) timed both arms out between two
#: sets and the next set restarted the streams unanswered
PARAMS = {"distribution": "optimal", "joint_state_qos": "reliable", "input_timeout": 30.0}


@pytest.mark.timeout(240)
def test_id_node_from_robot_description_equals_the_file_config(start_node, ros_node, configs):
    file_config, topic_config, system = configs
    text = resolve_package_uri(PANDA).read_text()
    _latched_description(ros_node, text)  # before id_node starts
    from_topic = start_node("id_node", parameters={"config": str(topic_config), **PARAMS})
    from_file = start_node(
        "id_node",
        parameters={"config": str(file_config), **PARAMS},
        ros_args=["-r", "__ns:=/file"],
        name="id_node_file",
    )
    assert from_topic.wait_for_output("waiting for the URDF on /robot_description", TIMEOUT), from_topic.describe()
    assert from_topic.wait_for_output("ready:", 90), from_topic.describe()
    assert f"URDF from /robot_description ({len(text)} characters)" in from_topic.stderr(), from_topic.describe()
    teams = [Team(ros_node, system), Team(ros_node, system, "/file")]
    teams[0].wait_connected(from_topic)
    teams[1].wait_connected(from_file)
    q = system.initial_positions
    # both command publishers matched to this process's readers first: sets at rest until answered (answers to
    # those sets can still arrive after the first one, so the moving sets below are told apart by their torques)
    at_rest = []
    for team in teams:
        team.send_until_answered(q, 0.5, TIMEOUT)
        at_rest.append([c[0] for c in team.commands])
    np.testing.assert_array_equal(np.concatenate(at_rest[0]), np.concatenate(at_rest[1]))

    def moving(k: int) -> list[list[np.ndarray]]:  # each arm's commands for the moving sets
        return [[m for m in c if np.max(np.abs(m - r)) > 1e-6] for c, r in zip(teams[k].commands, at_rest[k])]

    rng = np.random.default_rng(11)
    for k in range(4):  # the same joint states to both; velocities make the torques differ per set
        dq = rng.normal(size=system.dof) * 0.05
        for team in teams:
            team.send(q, dq, stamp=1.0 + 0.001 * k)
        assert ros_node.wait_for(lambda: all(len(c) > k for t in (0, 1) for c in moving(t)), TIMEOUT), (
            from_topic.describe() + from_file.describe()
        )
    got, expected = ([np.concatenate([c[k] for c in moving(t)]) for k in range(4)] for t in (0, 1))
    assert all(len(c) == 4 for t in (0, 1) for c in moving(t))
    for a, b in zip(got, expected):
        assert a.shape == (system.dof,) and np.all(np.isfinite(a)) and np.max(np.abs(a)) > 1.0  # holds 3 kg up
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(got[0], got[1])
    from_topic.assert_running()


@pytest.mark.timeout(240)
def test_a_bad_urdf_is_refused_by_name_the_node_keeps_running_and_takes_a_corrected_one(start_node, ros_node, configs):
    file_config, topic_config, system = configs
    good = resolve_package_uri(PANDA).read_text()
    bad = good.replace('link="panda_link3"', 'link="panda_link33"', 1)  # a joint's link the URDF lacks
    pub = _latched_description(ros_node, bad)
    # (input_timeout as PARAMS: its sets are sent one by one, answered or not)
    proc = start_node(
        "id_node", parameters={"config": str(topic_config), "joint_state_qos": "reliable", "input_timeout": 30.0}
    )
    assert proc.wait_for_output("refused the URDF on /robot_description", TIMEOUT), proc.describe()
    err = proc.stderr()
    assert "joint 'panda_joint3': refers to link 'panda_link33', which the URDF does not define" in err, err
    assert "[ERROR]" in err and "waiting for a corrected one" in err, err
    # still running and answering (its parameter services)
    client = ros_node.create_client(ListParameters, "/id_node/list_parameters")
    assert ros_node.wait_for_service(client, timeout=TIMEOUT), proc.describe()
    names = ros_node.call_service(client, ListParameters.Request(), timeout=TIMEOUT).result.names
    assert "config" in names and "distribution" not in names  # the system is not built yet
    proc.assert_running()
    for text, words in (
        ("not a URDF", "is not valid XML"),
        ('<robot name="x"/>', "link 'panda_link0' is not in the URDF"),
    ):
        pub.publish(String(data=text))
        assert proc.wait_for_output(words, TIMEOUT), proc.describe()
    # the corrected URDF: the node starts and computes
    pub.publish(String(data=good))
    assert proc.wait_for_output("ready:", 90), proc.describe()
    assert "3 refused" in proc.stderr(), proc.describe()
    team = Team(ros_node, system)
    team.wait_connected(proc)
    team.send_until_answered(system.initial_positions, 1.0, TIMEOUT)
    assert np.all(np.isfinite(team.sets(1)[0]))
    # a different URDF now is only reported (the node keeps its arms)
    pub.publish(String(data=good + "\n<!-- changed -->"))
    assert proc.wait_for_output("a different URDF arrived on /robot_description", TIMEOUT), proc.describe()
    proc.assert_running()


@pytest.mark.timeout(120)
def test_plant_node_from_robot_description_starts_at_the_configs_initial_state(start_node, ros_node, configs):
    _, topic_config, system = configs
    _latched_description(ros_node, resolve_package_uri(PANDA).read_text())
    states, sub = ros_node.collect(JointState, "/left/joint_states", DEPTH)
    proc = start_node("plant_node", parameters={"config": str(topic_config), "lockstep": True})
    assert ros_node.wait_for(lambda: states, 60), proc.describe()
    assert proc.wait_for_output("URDF from /robot_description", TIMEOUT), proc.describe()
    np.testing.assert_allclose(states[0].position, system.initial_positions[system.arm_slices[0]], atol=1e-9)
    assert list(states[0].name) == list(system.arms[0].joint_names)


@pytest.mark.timeout(120)
def test_sigint_while_waiting_for_the_urdf_is_a_clean_stop(start_node, configs):
    _, topic_config, _ = configs
    proc = start_node("id_node", parameters={"config": str(topic_config)})
    assert proc.wait_for_output("waiting for the URDF on /robot_description", TIMEOUT), proc.describe()
    assert proc.stop() == 0, proc.describe()
    assert "Traceback" not in proc.stderr() + proc.stdout(), proc.describe()
