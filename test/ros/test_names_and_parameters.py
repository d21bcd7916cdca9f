"""Names and parameters over ROS (issue 24 item 6), on the installed executables.

* /diagnostics statuses are named after the node's fully qualified name (two teams in two namespaces never
  clash), ``hardware_id`` the system;
* a GetParameters request for every name ListParameters gives answers every one (rclpy 7.1.6 answered an empty
  list as soon as one was unset: id_node's ``effort_controllers``), the unset ones as PARAMETER_NOT_SET;
* the standard ``qos_overrides./<topic>.<publisher|subscription>.<policy>`` parameters change the QoS of
  id_node's joint-state, command and reference topics and of the plant's joint states and commands (read from
  the graph); a value rclpy refuses is one error line and exit 2;
* id_node's joint-state default is best effort (sensor data): it also matches a best-effort driver.
"""

from __future__ import annotations

import launch_utils
import pytest
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.event_handler import PublisherEventCallbacks  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

pytestmark = pytest.mark.ros
TIMEOUT = 20.0
SYSTEM = "paper_two_planar_arms"  # config/paper.yaml's name


def _paper() -> str:
    return str(launch_utils.share_path("config", "paper.yaml"))


@pytest.mark.timeout(120)
def test_diagnostics_are_named_after_the_nodes_full_names(start_node, ros_node):
    procs = [
        start_node("id_node", parameters={"config": _paper()}, ros_args=["-r", f"__ns:=/{ns}"], name=ns)
        for ns in ("team1", "team2")
    ]
    # lockstep, state 0 held back: its diagnostics run, no loop
    procs.append(
        start_node(
            "plant_node",
            parameters={"config": _paper(), "lockstep": True, "wait_for_subscribers": 5},
            ros_args=["-r", "__ns:=/team1"],
        )
    )
    seen: dict[str, object] = {}
    ros_node.create_subscription(
        DiagnosticArray, "/diagnostics", lambda m: seen.update({s.name: s for s in m.status}), 50
    )
    wanted = {
        "/team1/id_node: inputs",
        "/team1/id_node: control",
        "/team1/id_node: clock",
        "/team1/id_node: reference",
        "/team2/id_node: inputs",
        "/team2/id_node: control",
        "/team1/plant_node: simulation",
    }
    assert ros_node.wait_for(lambda: wanted <= set(seen), TIMEOUT), (sorted(seen), [p.describe() for p in procs])
    assert not [n for n in seen if n.startswith("id_node") or n.startswith("plant_node")], sorted(seen)
    assert {seen[n].hardware_id for n in seen} == {SYSTEM}, {n: seen[n].hardware_id for n in seen}


class Params:
    """rclpy's AsyncParameterClient of one node, its futures awaited by spinning the test node."""

    def __init__(self, ros_node, name: str, proc) -> None:
        self.ros, self.proc = ros_node, proc
        self.client = AsyncParameterClient(ros_node.node, name)
        assert ros_node.wait_for(self.client.services_are_ready, timeout=TIMEOUT), proc.describe()

    def _wait(self, future):
        assert self.ros.wait_for(future.done, timeout=TIMEOUT), self.proc.describe()
        return future.result()

    def everything(self) -> dict:
        """list_parameters, then get_parameters of every name: {name: ParameterValue}."""
        names = list(self._wait(self.client.list_parameters()).result.names)
        values = self._wait(self.client.get_parameters(names)).values
        assert len(values) == len(names) > 5, (len(values), names)
        return dict(zip(names, values))


@pytest.mark.timeout(180)
def test_get_parameters_of_every_name_answers_every_one(start_node, ros_node, tmp_path):
    procs = {
        "id_node": start_node("id_node", parameters={"config": _paper()}),
        "plant_node": start_node(
            "plant_node", parameters={"config": _paper(), "lockstep": True, "wait_for_subscribers": 5}
        ),
        "reference_node": start_node("reference_node", parameters={"config": _paper()}),
        "recorder_node": start_node("recorder_node", parameters={"output": str(tmp_path / "bag")}),
        "marker_node": start_node("marker_node", parameters={"config": _paper()}),
    }
    unset = {
        "id_node": {"effort_controllers"},
        "plant_node": {"initial_positions"},
        "recorder_node": {"topics"},
        "reference_node": set(),
        "marker_node": set(),
    }
    for name, proc in procs.items():
        values = Params(ros_node, name, proc).everything()
        not_set = {n for n, v in values.items() if v.type == ParameterType.PARAMETER_NOT_SET}
        assert not_set == unset[name], (name, not_set)
        assert values["use_sim_time"].type == ParameterType.PARAMETER_BOOL and not values["use_sim_time"].bool_value
        if name == "id_node":
            assert values["distribution"].string_value == "zero_internal"
            assert values["joint_state_qos"].string_value == "sensor_data"
            # the standard QoS parameters are declared (read-only) with the topics
            assert values["qos_overrides./arm1/joint_states.subscription.reliability"].string_value == "best_effort"
            assert values["qos_overrides./arm2/effort_commands.publisher.reliability"].string_value == "reliable"
            assert values["qos_overrides./object/reference.subscription.durability"].string_value == "transient_local"
            assert values["qos_overrides./arm1/joint_states.subscription.depth"].integer_value == 100
        if name == "marker_node":
            assert values["rate"].double_value == 10.0
    for proc in procs.values():
        proc.assert_running()


def _qos_of(ros_node, topic: str, node: str, kind: str) -> QoSProfile | None:
    infos = (
        ros_node.get_subscriptions_info_by_topic if kind == "subscription" else ros_node.get_publishers_info_by_topic
    )(topic)
    return next((i.qos_profile for i in infos if i.node_name == node), None)


@pytest.mark.timeout(150)
def test_qos_overrides_change_the_topics_qos(start_node, ros_node):
    o = "qos_overrides."
    idn = start_node(
        "id_node",
        parameters={
            "config": _paper(),
            f"{o}/arm1/joint_states.subscription.reliability": "reliable",
            f"{o}/arm1/effort_commands.publisher.reliability": "best_effort",
            f"{o}/object/reference.subscription.durability": "volatile",
        },
    )
    # the plant in its own namespace (the override names the resolved topic), waiting in state 0
    plant = start_node(
        "plant_node",
        parameters={
            "config": _paper(),
            "lockstep": True,
            "wait_for_subscribers": 5,
            f"{o}/p/arm2/joint_states.publisher.reliability": "best_effort",
            f"{o}/p/arm1/effort_commands.subscription.reliability": "best_effort",
        },
        ros_args=["-r", "__ns:=/p"],
    )
    R, B = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
    expected = [
        ("/arm1/joint_states", "id_node", "subscription", R),
        ("/arm2/joint_states", "id_node", "subscription", B),
        ("/arm1/effort_commands", "id_node", "publisher", B),
        ("/arm2/effort_commands", "id_node", "publisher", R),
        ("/p/arm1/joint_states", "plant_node", "publisher", R),
        ("/p/arm2/joint_states", "plant_node", "publisher", B),
        ("/p/arm1/effort_commands", "plant_node", "subscription", B),
        ("/p/arm2/effort_commands", "plant_node", "subscription", R),
    ]

    def graph() -> list:
        return [(t, n, k, getattr(_qos_of(ros_node, t, n, k), "reliability", None)) for t, n, k, _ in expected]

    def reference_durability():
        return getattr(_qos_of(ros_node, "/object/reference", "id_node", "subscription"), "durability", None)

    # (each endpoint reaches the graph on its own: wait for all of them)
    assert ros_node.wait_for(
        lambda: graph() == expected and reference_durability() == DurabilityPolicy.VOLATILE, TIMEOUT
    ), (graph(), reference_durability(), idn.describe(), plant.describe())
    # what it means: a best-effort driver meets arm1's reliable subscription with an incompatible-QoS event, and
    # matches arm2's (the best-effort default)
    incompatible = []
    be = QoSProfile(depth=10, reliability=B)
    pub1 = ros_node.create_publisher(
        JointState,
        "/arm1/joint_states",
        be,
        event_callbacks=PublisherEventCallbacks(incompatible_qos=incompatible.append),
    )
    pub2 = ros_node.create_publisher(JointState, "/arm2/joint_states", be)
    assert ros_node.wait_for(lambda: incompatible and pub2.get_subscription_count() == 1, TIMEOUT), idn.describe()
    assert pub1.get_subscription_count() == 0
    idn.assert_running()
    plant.assert_running()


@pytest.mark.timeout(60)
def test_a_qos_override_rclpy_refuses_is_one_line(start_node):
    proc = start_node(
        "id_node", parameters={"config": _paper(), "qos_overrides./arm1/joint_states.subscription.reliability": "maybe"}
    )
    assert launch_utils.wait_for(lambda: proc.returncode is not None, 40), proc.describe()
    err = proc.stderr().strip()
    assert proc.returncode == 2 and err.startswith("id_node: error: ") and len(err.splitlines()) == 1, proc.describe()
    assert "qos_overrides./arm1/joint_states.subscription" in err and "maybe" in err, err
