"""id_node's minimal-duration service ``~/minimal_duration`` (coop_dynamics_interfaces/srv/MinimalDuration).

The INSTALLED id_node (as test/ros/test_id_node_typed.py starts it); the oracle is the offline
library (``time_optimal_timing`` + ``timing_report`` on the same joint trajectory: what
``coop-dynamics retime --json`` prints). Without the generated interface these tests skip with the
reason, except in CI, where they fail.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from test_id_node import IdNodeClient, path_of  # noqa: E402
from test_id_node_typed import accepted_reference  # noqa: E402

from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik  # noqa: E402
from coop_dynamics.load.joint_path import path_from_trajectory  # noqa: E402
from coop_dynamics.load.time_optimal import time_optimal_timing, timing_report  # noqa: E402
from msg_adapters import joint_trajectory_from_msg, joint_trajectory_msg  # noqa: E402

try:
    from coop_dynamics_interfaces.srv import MinimalDuration

    _INTERFACE_ERROR = ""
except ImportError as exc:  # not built (scripts/setup.sh builds it), or install/setup.bash not sourced
    MinimalDuration = None
    _INTERFACE_ERROR = f"{type(exc).__name__}: {exc}"

pytestmark = pytest.mark.ros
IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes", "on")
SERVICE = "/id_node/minimal_duration"


@pytest.fixture
def srv():
    if MinimalDuration is None:
        text = (
            f"coop_dynamics_interfaces.srv.MinimalDuration does not import ({_INTERFACE_ERROR}): run scripts/setup.sh"
        )
        if IN_CI:
            pytest.fail(text, pytrace=False)
        pytest.skip(text)
    return MinimalDuration


@pytest.fixture
def node(start_node, ros_node, system, paths, srv):
    proc = start_node("id_node", ros_args=["--params-file", str(paths["params"]), "-p", f"config:={paths['paper']}"])
    client = IdNodeClient(ros_node, system, proc)
    client.wait_connected()
    cli = ros_node.create_client(srv, SERVICE)
    assert ros_node.wait_for_service(cli, timeout=10.0), proc.describe()
    return client, (lambda **fields: ros_node.call_service(cli, srv.Request(**fields), timeout=90.0))


@pytest.mark.timeout(200)
def test_minimal_duration_of_the_reference_and_of_a_given_trajectory(node, system):
    client, call = node
    early = call(payload_mass_kg=20.0)
    assert not early.success and "no whole-trajectory reference" in early.reason, early
    sent = accepted_reference(client, system)
    traj = closed_chain_ik(system, path_of(sent), system.initial_positions)
    path = path_from_trajectory(traj.t, traj.q, traj.dq, traj.ddq, system.joint_names)
    durations = {}
    for fields, method in (({}, "zero_internal"), ({"method": "optimal"}, "optimal")):
        answer = call(payload_mass_kg=20.0, grid=40, dt=0.005, **fields)
        assert answer.success and answer.feasible, answer
        res = time_optimal_timing(system, path, 20.0, method=method, grid=40, dt=0.005)
        expected = timing_report(system, res)
        got = json.loads(answer.json)
        assert got["duration_s"] == pytest.approx(expected["duration_s"], rel=1e-9)
        assert got["method"] == method and answer.method == method
        assert answer.capacity_kg >= 20.0 * (1 - 1e-9) and answer.duration_s == pytest.approx(res.duration_s, rel=1e-9)
        t, q, dq, ddq = joint_trajectory_from_msg(answer.timed_trajectory, system.joint_names)
        assert t[-1] == pytest.approx(res.duration_s, abs=1e-9)
        np.testing.assert_allclose(q, res.trajectory.q, atol=1e-9)
        durations[method] = answer.duration_s
    # a joint trajectory in the request: the same path gives the same answer
    given = call(
        payload_mass_kg=20.0,
        grid=40,
        dt=0.005,
        joint_trajectory=joint_trajectory_msg(system.joint_names, traj.t, traj.q, traj.dq, traj.ddq),
    )
    assert given.success and given.duration_s == pytest.approx(durations["zero_internal"], rel=1e-9)
    client.proc.assert_running()


@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    "fields,word",
    [
        ({"payload_mass_kg": -1.0}, "payload_mass_kg"),
        ({"payload_mass_kg": 5.0, "grid": 1}, "grid"),
        ({"payload_mass_kg": 5.0, "dt": -1.0}, "dt"),
        ({"payload_mass_kg": 5.0, "method": "fastest"}, "method"),
    ],
)
def test_bad_fields_are_refused_by_name(node, fields, word):
    client, call = node
    answer = call(**fields)
    assert not answer.success and answer.reason.startswith(word), answer
    client.proc.assert_running()
