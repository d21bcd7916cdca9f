"""Parameter descriptors over ROS (issue 11, item 8), for every node executable.

Each running node's descriptors, read with rclpy's ``AsyncParameterClient.describe_parameters``,
are compared with its parameter table (description, read-only, dynamic typing, the
FloatingPointRange / IntegerRange), plus a few ranges written out here by hand. An out-of-range
value is refused with a reason naming the parameter, whether rcl refuses it (a double against
its FloatingPointRange) or the node's own validator (an integer given for a double, an element
of an array), the old value stays and the node keeps answering; at start-up an out-of-range
value is one error line and a non-zero exit.
"""

from __future__ import annotations

import subprocess
import time

import launch_utils
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from coop_dynamics.control.plant_settings import PLANT_PARAMETERS  # noqa: E402
from coop_dynamics.control.settings import PARAMETERS  # noqa: E402
from coop_dynamics.io.params_file import node_parameters  # noqa: E402
from coop_dynamics.io.recorder_settings import RECORDER_PARAMETERS  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.ranges import Range  # noqa: E402
from coop_dynamics.nodes.descriptors import range_of  # noqa: E402
from coop_dynamics.nodes.reference_node import DESCRIPTIONS, RANGES  # noqa: E402
from coop_dynamics.nodes.reference_node import READ_ONLY as REFERENCE_READ_ONLY  # noqa: E402
from msg_adapters import joint_state_msg  # noqa: E402

pytestmark = pytest.mark.ros
TIMEOUT = 15.0


def _table(node: str) -> dict[str, tuple[str, bool, Range | None]]:
    """name -> (description, read_only, range), from the node's parameter table."""
    if node == "id_node":
        return {p.name: (p.description, p.read_only, p.range) for p in PARAMETERS}
    if node == "plant_node":
        return {p.name: (p.description, True, p.range) for p in PLANT_PARAMETERS}
    if node == "reference_node":
        return {name: (text, name in REFERENCE_READ_ONLY, RANGES.get(name)) for name, text in DESCRIPTIONS.items()}
    return {name: (text, True, r) for name, (text, r) in RECORDER_PARAMETERS.items()}


#: ranges written out by hand (not read from the tables): (from, to, step, integer)
HAND = {
    ("id_node", "kp"): (0.0, 1e8, 0.0, False),
    ("id_node", "joint_weights"): (1e-9, 1e9, 0.0, False),
    ("id_node", "input_timeout"): (1e-6, 1e6, 0.0, False),
    ("id_node", "max_condition"): (1.0, 1e16, 0.0, False),
    ("plant_node", "wait_for_subscribers"): (0, 1000, 1, True),
    ("plant_node", "dt"): (1e-9, 1.0, 0.0, False),
    ("reference_node", "sample_dt"): (1e-6, 1e3, 0.0, False),
    ("recorder_node", "qos_depth"): (1, 10**6, 1, True),
}


class Client:
    """rclpy's AsyncParameterClient of one node, its futures awaited by spinning the test node."""

    def __init__(self, ros_node, name: str, proc) -> None:
        self.ros, self.proc = ros_node, proc
        self.client = AsyncParameterClient(ros_node.node, name)
        assert ros_node.wait_for(self.client.services_are_ready, timeout=TIMEOUT), proc.describe()

    def _wait(self, future):
        assert self.ros.wait_for(future.done, timeout=TIMEOUT), self.proc.describe()
        return future.result()

    def describe(self, names):
        return {d.name: d for d in self._wait(self.client.describe_parameters(list(names))).descriptors}

    def set(self, name, value):
        return self._wait(self.client.set_parameters([Parameter(name, value=value)])).results[0]

    def get(self, name):
        values = self._wait(self.client.get_parameters([name])).values
        return launch_utils.plain_parameter(values[0]) if values else None


@pytest.fixture
def nodes(start_node, ros_node, tmp_path):
    paper = str(launch_utils.share_path("config", "paper.yaml"))
    procs = {
        "id_node": start_node("id_node", parameters={"config": paper}),
        # lockstep, state 0 held back (wait_for_subscribers): no closed loop with id_node runs
        "plant_node": start_node(
            "plant_node", parameters={"config": paper, "lockstep": True, "wait_for_subscribers": 5}
        ),
        "reference_node": start_node("reference_node", parameters={"config": paper}),
        "recorder_node": start_node("recorder_node", parameters={"output": str(tmp_path / "bag")}),
    }
    return {name: Client(ros_node, name, proc) for name, proc in procs.items()}, procs


@pytest.mark.timeout(180)
def test_every_node_serves_the_descriptors_of_its_table(nodes):
    clients, procs = nodes
    for node, client in clients.items():
        table = _table(node)
        got = client.describe(table)
        assert set(got) == set(table), node
        for name, (description, read_only, value_range) in table.items():
            d = got[name]
            what = f"{node} {name}"
            assert d.description == description and description, what
            assert d.read_only == read_only, what
            assert range_of(d) == value_range, (what, d.floating_point_range, d.integer_range)
            if value_range is not None:
                assert value_range.text() in d.additional_constraints, (what, d.additional_constraints)
                assert not (d.floating_point_range and d.integer_range), what
        for (hand_node, name), (lo, hi, step, integer) in HAND.items():
            if hand_node == node:
                r = got[name].integer_range if integer else got[name].floating_point_range
                assert len(r) == 1 and (r[0].from_value, r[0].to_value, r[0].step) == (lo, hi, step), (node, name, r)
        # every numeric parameter has a range (strings, booleans, string arrays have none; nor
        # reference_node's displacement and rotation vectors: any 3 finite numbers)
        numeric = (
            ParameterType.PARAMETER_INTEGER,
            ParameterType.PARAMETER_DOUBLE,
            ParameterType.PARAMETER_DOUBLE_ARRAY,
        )
        for name, d in got.items():
            if d.type in numeric and name not in ("displacement", "rotation"):
                assert table[name][2] is not None, f"{node} {name} (type {d.type}) has no range"
    for proc in procs.values():
        proc.assert_running()


@pytest.mark.timeout(180)
def test_an_out_of_range_set_is_refused_with_a_reason_and_the_node_keeps_answering(nodes, ros_node):
    clients, procs = nodes
    idn = clients["id_node"]
    cases = [
        ("input_timeout", -1.0, "out of range"),  # a double: rcl's FloatingPointRange
        ("input_timeout", 2e6, "out of range"),
        ("max_torque_ratio", 0, "must lie within [1, 1e+06]"),  # an integer: the node's validator
        ("kp", [1.0, 1.0, 1.0, 1.0, 1.0, 2e8], "must lie within [0, 1e+08]"),  # an element of a list
        ("max_condition", 0.5, "out of range"),
    ]
    for name, bad, reason in cases:
        old = idn.get(name)
        result = idn.set(name, bad)
        assert not result.successful and name in result.reason and reason in result.reason, (name, bad, result.reason)
        assert idn.get(name) == old, name
    assert idn.set("input_timeout", 1e6).successful  # the bound itself is in the range
    assert idn.set("input_timeout", 0.1).successful
    ref = clients["reference_node"]
    for name, bad in (("sample_dt", 0.0), ("hold", -1)):  # a double (rcl), an integer (the node's check)
        result = ref.set(name, bad)
        assert not result.successful and name in result.reason, (name, result.reason)
    # read-only nodes: a set is refused as read-only (their ranges act at start-up, below)
    assert "read-only" in clients["plant_node"].set("dt", -1.0).reason
    # id_node still computes: one joint-state set at the paper's initial pose gets its commands
    system = load_system(str(launch_utils.share_path("config", "paper.yaml")))
    commands, sub = ros_node.collect(Float64MultiArray, "/arm1/effort_commands", 10)
    pubs = [
        ros_node.create_publisher(type(joint_state_msg(["a"], [0.0])), f"/{arm.name}/joint_states", 10)
        for arm in system.arms
    ]
    for pub in pubs:
        assert ros_node.wait_for_subscriber(pub, timeout=TIMEOUT), procs["id_node"].describe()
    assert ros_node.wait_for_publisher(sub, timeout=TIMEOUT), procs["id_node"].describe()
    q = system.initial_positions
    end, k = time.monotonic() + TIMEOUT, 0  # a stream of sets, as drivers send: a single set can be lost on
    while not commands and time.monotonic() < end:  # the way to id_node's best-effort reader (its default)
        for arm, sl, pub in zip(system.arms, system.arm_slices, pubs):
            pub.publish(joint_state_msg(list(arm.joint_names), q[sl].tolist(), [0.0] * arm.dof, stamp=1.0 + 1e-3 * k))
        ros_node.wait_for(lambda: bool(commands), 0.01)
        k += 1
    assert commands, procs["id_node"].describe()
    assert len(commands[0].data) == system.arms[0].dof and np.all(np.isfinite(commands[0].data))
    for proc in procs.values():
        proc.assert_running()


@pytest.mark.timeout(180)
def test_an_out_of_range_value_at_start_up_is_one_error_line_and_a_non_zero_exit(tmp_path):
    cases = {
        ("id_node", "kp", "-1.0"),
        ("id_node", "max_stamp_jump", "-0.5"),
        ("plant_node", "dt", "2.0"),
        ("plant_node", "wait_for_subscribers", "-1"),
        ("reference_node", "move_duration", "0.0"),
        ("recorder_node", "qos_depth", "0"),
        ("recorder_node", "discovery_period", "100.0"),
    }
    running = []
    for exe, name, value in sorted(cases):
        cmd = [
            str(launch_utils.executable_path(exe)),
            "--ros-args",
            "-p",
            f"{name}:={value}",
            "-p",
            f"output:={tmp_path / (exe + name)}",
        ]
        running.append(
            (
                (exe, name),
                subprocess.Popen(
                    cmd,
                    cwd=tmp_path,
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                    start_new_session=True,
                ),
            )
        )
    problems = []
    for (exe, name), proc in running:
        try:
            _, err = proc.communicate(timeout=90)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        lines = [line for line in err.splitlines() if line.strip()]
        if proc.returncode == 0 or len(lines) != 1 or name not in lines[0] or "Traceback" in err:
            problems.append(f"{exe} {name}: exit {proc.returncode}, stderr {lines!r}")
    assert not problems, "\n".join(problems)


def test_config_files_and_readme_rows_name_every_parameter_at_its_default():
    """config/plant_node.yaml and config/reference_node.yaml hold every table entry at its default
    (id_node's file: test/test_control_logic.py); every parameter is in its node's row of docs/ros_interface.md."""
    import re

    import yaml

    from coop_dynamics.nodes.reference_node import DEFAULTS

    root = launch_utils.REPO_ROOT
    for node, defaults in (
        ("plant_node", {p.name: p.default for p in PLANT_PARAMETERS} | {"autostart": True}),
        ("reference_node", DEFAULTS),
    ):
        values = node_parameters(yaml.safe_load((root / "config" / f"{node}.yaml").read_text()), f"/{node}")
        assert values == defaults, node
    readme = (root / "docs" / "ros_interface.md").read_text().splitlines()
    for node in ("id_node", "plant_node", "reference_node", "recorder_node"):
        row = next(line for line in readme if line.startswith(f"| `{node}` |"))
        names = list(_table(node)) + (["config"] if node == "id_node" else [])
        missing = [name for name in names if not re.search(rf"`{name}`", row)]
        assert not missing, f"docs/ros_interface.md's {node} row lacks {missing}"


def test_the_ranges_check_what_rclpy_checks(ros_node):
    """Range.contains (the nodes' own validators) agrees with rclpy's descriptor check on every
    table range, at and around the bounds, for doubles and integers."""
    import math

    from coop_dynamics.nodes.descriptors import descriptor

    ranges = {
        r
        for node in ("id_node", "plant_node", "reference_node", "recorder_node")
        for _, _, r in _table(node).values()
        if r is not None
    }
    ranges |= {Range(0.0, 1.0, 0.25), Range(-5, 5, 2, integer=True)}  # with steps
    node = ros_node.node
    checked = 0
    for r in sorted(ranges, key=repr):
        d = descriptor("x", range=r)
        if r.integer:
            values = [int(r.minimum) + k for k in (-2, -1, 0, 1, 2, 3)] + [int(r.maximum) + k for k in (-1, 0, 1)]
            for v in values:
                ok = node._apply_integer_range(Parameter("x", value=v), d.integer_range[0]).successful
                assert r.contains(v) == ok, (r, v, ok)
                checked += 1
            continue
        lo, hi = r.minimum, r.maximum
        values = [lo, hi, (lo + hi) / 2, lo - 1.0, hi + 1.0, math.nan, math.inf, -math.inf, 0.3, 0.6]
        for x in (lo, hi):
            values += [x * (1 + f) + f for f in (1e-7, -1e-7, 1e-5, -1e-5)] + [
                math.nextafter(x, math.inf),
                math.nextafter(x, -math.inf),
            ]
        for v in values:
            ok = node._apply_floating_point_range(Parameter("x", value=float(v)), d.floating_point_range[0]).successful
            assert r.contains(float(v)) == ok, (r, v, ok)
            checked += 1
    assert checked > 300
