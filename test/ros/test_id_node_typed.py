"""id_node's typed capacity service ``~/query_capacity_typed`` (coop_dynamics_interfaces/srv/QueryCapacity).

Every test starts the INSTALLED ``id_node`` through the harness (test/ros/conftest.py: own process
group, this process's ROS domain) with the installed ``config/id_node.yaml`` and ``config/paper.yaml``.
The oracles are the Trigger service's JSON (``~/query_capacity``, the node's older path) and the
offline CLI ``coop-dynamics capacity --json`` run as a separate process on a CSV of the same joint
trajectory. The generated interface must import: missing, these tests skip with the reason,
except in CI (``CI=true``), where they fail.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from std_srvs.srv import Trigger  # noqa: E402
from test_id_node import IdNodeClient, cli_capacity, coop_dynamics_cli, path_of, trajectory_reference  # noqa: E402

from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik  # noqa: E402
from coop_dynamics.dynamics.simulation import Trajectory  # noqa: E402
from coop_dynamics.io.csvio import write_trajectory  # noqa: E402
from msg_adapters import from_duration_msg, joint_trajectory_msg, reference_from_msg  # noqa: E402

try:
    from coop_dynamics_interfaces.srv import QueryCapacity

    _INTERFACE_ERROR = ""
except ImportError as exc:  # not built (scripts/setup.sh builds it), or install/setup.bash not sourced
    QueryCapacity = None
    _INTERFACE_ERROR = f"{type(exc).__name__}: {exc}"

IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes", "on")
TYPED = "/id_node/query_capacity_typed"


@pytest.fixture
def srv():
    """The generated QueryCapacity type; skip without it (fail in CI)."""
    if QueryCapacity is None:
        text = (
            f"coop_dynamics_interfaces.srv does not import ({_INTERFACE_ERROR}): run scripts/setup.sh "
            "(it builds coop_dynamics_interfaces) and source scripts/env.sh"
        )
        if IN_CI:
            pytest.fail(text, pytrace=False)
        pytest.skip(text)
    return QueryCapacity


def test_the_generated_interface_imports(srv):
    """In CI this fails when colcon did not build the interfaces package (never a silent skip)."""
    fields = srv.Request.get_fields_and_field_types()
    assert fields == {
        "method": "string",
        "weights": "sequence<double>",
        "payload": "string",
        "joint_trajectory": "trajectory_msgs/JointTrajectory",
    }
    out = srv.Response.get_fields_and_field_types()
    for name in (
        "success",
        "capacity_kg",
        "feasible",
        "limiting_joint",
        "limiting_time_s",
        "limiting_bound",
        "reason",
        "json",
    ):
        assert name in out, out


@pytest.fixture
def id_node(start_node, ros_node, system, paths):
    """A running installed id_node (params file + the installed paper.yaml) and a client (as test_id_node)."""
    proc = start_node("id_node", ros_args=["--params-file", str(paths["params"]), "-p", f"config:={paths['paper']}"])
    client = IdNodeClient(ros_node, system, proc)
    client.wait_connected()
    return client


class TypedClient:
    def __init__(self, client: IdNodeClient, srv) -> None:
        self.base = client
        self.srv = srv
        self.typed = client.ros.create_client(srv, TYPED)
        assert client.ros.wait_for_service(self.typed, timeout=10.0), client.proc.describe()

    def query(self, **fields):
        req = self.srv.Request(**fields)
        return self.base.ros.call_service(self.typed, req, timeout=60.0)


@pytest.fixture
def typed(id_node, srv) -> TypedClient:
    return TypedClient(id_node, srv)


def assert_fields_match(answer, expected: dict) -> None:
    """The typed fields against a JSON report (null: NaN / '')."""

    def num(value):
        return float("nan") if value is None else float(value)

    for name in ("capacity_kg", "limiting_time_s", "minimum_kg"):
        got, want = getattr(answer, name), num(expected[name])
        assert (math.isnan(got) and math.isnan(want)) or got == want, (name, got, want)
    assert answer.feasible is bool(expected["feasible"])
    assert answer.limiting_joint == (expected["limiting_joint"] or "")
    assert answer.limiting_bound == (expected["limiting_bound"] or "")
    assert answer.method == expected["method"] and answer.payload == expected["payload"]
    assert answer.samples == expected["samples"]


def accepted_reference(id_node: IdNodeClient, system):
    ref = trajectory_reference(system)
    sent = reference_from_msg(id_node.publish_reference(ref))
    id_node.status("reference", lambda v: v.get("accepted") == "trajectory", timeout=30.0)
    return sent


@pytest.mark.timeout(150)
def test_typed_answer_equals_trigger_json_and_cli(typed, id_node, system, tmp_path, paths):
    """An empty request = the Trigger service's answer = the CLI; each field overrides the node's setting."""
    early = typed.query()
    assert not early.success and "no whole-trajectory reference" in early.reason, early
    sent = accepted_reference(id_node, system)
    config = id_node.get_parameter("config")
    weights = id_node.get_parameter("joint_weights")
    payload = id_node.get_parameter("payload")

    answer = typed.query()
    trigger = id_node.query_capacity()
    assert answer.success and trigger.success, (answer, trigger.message)
    assert answer.json == trigger.message
    expected = cli_capacity(system, sent, config, "zero_internal", weights, payload, tmp_path)
    assert json.loads(answer.json) == expected
    assert_fields_match(answer, expected)
    assert answer.feasible and answer.capacity_kg > 0 and answer.limiting_joint in system.joint_names

    # the request's method, weights and payload, without touching the node's parameters
    heavy_first = [5.0, 1.0, 1.0, 5.0, 1.0, 1.0]
    other = "point" if payload == "object" else "object"
    answer = typed.query(method="optimal", weights=heavy_first, payload=other)
    assert answer.success, answer
    expected = cli_capacity(system, sent, config, "optimal", heavy_first, other, tmp_path)
    assert json.loads(answer.json) == expected
    assert_fields_match(answer, expected)
    assert id_node.get_parameter("distribution") == "zero_internal"
    assert json.loads(id_node.query_capacity().message)["method"] == "zero_internal"

    # a joint trajectory in the request (arm 2's joints first, an extra joint that is ignored)
    traj = closed_chain_ik(system, path_of(sent), system.initial_positions)
    names = list(system.joint_names)
    order = list(range(system.arms[0].dof, system.dof)) + list(range(system.arms[0].dof))
    extra = np.full((len(traj.t), 1), 0.25)
    msg = joint_trajectory_msg(
        [names[j] for j in order] + ["gripper"],
        traj.t,
        *(np.hstack([a[:, order], extra]) for a in (traj.q, traj.dq, traj.ddq)),
    )
    answer = typed.query(method="optimal", joint_trajectory=msg)
    assert answer.success, answer
    # the CLI gets the same numbers, the times as the message carries them (nanoseconds)
    t = np.array([from_duration_msg(p.time_from_start) for p in msg.points])
    csv = tmp_path / "given.csv"
    write_trajectory(csv, Trajectory(t, traj.q, traj.dq, traj.ddq, tuple(names)))
    cli = cli_json(config, csv, "optimal", weights, payload)
    assert json.loads(answer.json) == cli
    assert_fields_match(answer, cli)

    # best (any distribution) along the reference's trajectory, also the CLI's
    answer = typed.query(method="best")
    assert answer.success, answer
    best = cli_capacity(system, sent, config, "best", weights, payload, tmp_path)
    assert json.loads(answer.json) == best
    assert answer.capacity_kg >= json.loads(id_node.query_capacity().message)["capacity_kg"]


def cli_json(config, csv, method, weights, payload) -> dict:
    import subprocess

    cmd = coop_dynamics_cli() + [
        "capacity",
        "--config",
        str(config),
        "--trajectory",
        str(csv),
        "--method",
        method,
        "--weights",
        ",".join(repr(float(w)) for w in weights),
        "--payload",
        payload,
        "--json",
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert out.returncode == 0, f"{cmd} failed:\n{out.stderr}"
    return json.loads(out.stdout)


@pytest.mark.timeout(150)
def test_bad_requests_are_refused_by_field_and_the_node_keeps_running(typed, id_node, system):
    sent = accepted_reference(id_node, system)
    traj = closed_chain_ik(system, path_of(sent), system.initial_positions)
    names = list(system.joint_names)

    def good():
        return joint_trajectory_msg(names, traj.t, traj.q, traj.dq, traj.ddq)

    ragged = good()
    ragged.points[3].velocities = ragged.points[3].velocities[:-1]
    missing = good()
    missing.joint_names = ["elbow"] + names[1:]
    backwards = good()
    backwards.points[5].time_from_start = backwards.points[4].time_from_start
    opened = good()
    opened.points[2].positions = [x + 0.05 for x in opened.points[2].positions]
    nan = good()
    nan.points[1].accelerations = [float("nan")] + list(nan.points[1].accelerations[1:])
    one_point = good()
    one_point.points = one_point.points[:1]
    cases = [
        (dict(method="fastest"), "method: "),
        (dict(weights=[1.0, 2.0]), "weights: 2 given, the system has 6 joints"),
        (dict(method="optimal", weights=[1.0, 1.0, -1.0, 1.0, 1.0, 1.0]), "weights: "),
        (dict(weights=[1.0, 1.0, float("inf"), 1.0, 1.0, 1.0]), "weights: "),
        (dict(payload="heavy"), "payload: "),
        (dict(joint_trajectory=ragged), "joint_trajectory.points.velocities"),
        (dict(joint_trajectory=missing), "joint_trajectory.joint_names"),
        (dict(joint_trajectory=backwards), "joint_trajectory.points.time_from_start"),
        (dict(joint_trajectory=opened), "joint_trajectory.points.positions"),
        (dict(joint_trajectory=nan), "joint_trajectory.points.accelerations"),
        (dict(joint_trajectory=one_point), "joint_trajectory.points"),
    ]
    for fields, start in cases:
        answer = typed.query(**fields)
        assert not answer.success, (fields, answer)
        assert answer.reason.startswith(start), (start, answer.reason)
        assert math.isnan(answer.capacity_kg) and answer.json == ""
        assert id_node.proc.is_running(), id_node.proc.describe()
    assert "index 3" in typed.query(joint_trajectory=ragged).reason
    # still serving: the typed and the Trigger service, and the control path
    answer = typed.query(joint_trajectory=good())
    assert answer.success and answer.feasible, answer
    assert id_node.query_capacity().success
    control = id_node.status("control", lambda v: int(v.get("capacity_refused", 0)) >= len(cases))
    assert control["capacity_typed_service"] == "true", control


def test_without_the_generated_interface_the_node_serves_trigger_only(start_node, ros_node, system, paths):
    """A ROS install without coop_dynamics_interfaces: id_node runs, Trigger only, one log line why."""
    path = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and "coop_dynamics_interfaces" not in p]
    proc = start_node(
        "id_node",
        ros_args=["--params-file", str(paths["params"]), "-p", f"config:={paths['paper']}"],
        env={"PYTHONPATH": os.pathsep.join(path)},
    )
    client = ros_node.create_client(Trigger, "/id_node/query_capacity")
    assert ros_node.wait_for_service(client, timeout=10.0), proc.describe()
    answer = ros_node.call_service(client, Trigger.Request(), timeout=30.0)
    assert not answer.success and "no whole-trajectory reference" in answer.message
    assert proc.wait_for_output("no typed capacity service", timeout=10.0), proc.describe()
    names = dict(ros_node.node.get_service_names_and_types())
    assert "/id_node/query_capacity" in names and TYPED not in names, names
    log = proc.stdout() + proc.stderr()
    assert log.count("no typed capacity service") == 1, log
    assert "coop_dynamics_interfaces" in log
    assert proc.is_running(), proc.describe()
