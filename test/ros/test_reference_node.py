"""reference_node as a process: the latched trajectory, its numbers, republishing on change.

Every test starts the INSTALLED ``reference_node`` through the harness (own process group, this
process's ROS domain, localhost discovery) and subscribes from an rclpy node in this process,
after the node has published (a late joiner: only transient-local durability delivers it).
The oracle is the core: :func:`coop_dynamics.dynamics.trajectory.quintic_path` from the object's
initial pose, and for ``paper_forward`` :func:`simulate` + :func:`object_path_from_joints`.
"""

from __future__ import annotations

import launch_utils
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from coop_dynamics.dynamics.simulation import simulate  # noqa: E402
from coop_dynamics.dynamics.trajectory import object_path_from_joints, quintic_path  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.kinematics import object_pose  # noqa: E402
from coop_dynamics.model.rotations import quaternion_to_matrix, rotation_exp  # noqa: E402
from msg_adapters import reference_from_msg  # noqa: E402

pytestmark = pytest.mark.ros

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
TIMEOUT = 15.0
PUBLISHED = "published /object/reference"


@pytest.fixture(scope="module")
def system(paper):
    return load_system(str(paper))


def start_reference(start_node, paper, **parameters):
    proc = start_node("reference_node", parameters={"config": str(paper), **parameters})
    # wait until it HAS published, so that our subscription below joins late
    assert proc.wait_for_output(PUBLISHED, timeout=60), proc.describe()
    return proc


def receive(ros_node, proc, count: int = 1):
    msgs, sub = ros_node.collect(MultiDOFJointTrajectory, "/object/reference", LATCHED)
    assert ros_node.wait_for_publisher(sub, timeout=TIMEOUT), proc.describe()
    assert ros_node.wait_for(lambda: len(msgs) >= count, timeout=TIMEOUT), proc.describe()
    return msgs, sub


def expected_quintic(system, displacement, rotation, move, hold, dt):
    p0, r0 = object_pose(system, system.initial_positions)
    return quintic_path(
        p0, r0, p0 + np.asarray(displacement), rotation_exp(np.asarray(rotation)) @ r0, move, dt, hold=hold
    )


def assert_matches(ref, path, tol=1e-12):
    assert len(ref) == len(path.t)
    np.testing.assert_allclose(ref.t, path.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ref.position, path.position, rtol=0, atol=tol)
    np.testing.assert_allclose(quaternion_to_matrix(ref.quaternion), path.rotation, rtol=0, atol=tol)
    np.testing.assert_allclose(np.hstack([ref.linear_velocity, ref.angular_velocity]), path.velocity, rtol=0, atol=tol)
    np.testing.assert_allclose(
        np.hstack([ref.linear_acceleration, ref.angular_acceleration]), path.acceleration, rtol=0, atol=tol
    )


def test_late_subscriber_gets_the_default_point_to_point_move(start_node, ros_node, paper, system):
    proc = start_reference(start_node, paper)
    msgs, _ = receive(ros_node, proc)
    msg = msgs[0]
    assert list(msg.joint_names) == ["object"]
    assert msg.header.frame_id == "world"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)
    ref = reference_from_msg(msg)
    # the documented defaults
    path = expected_quintic(system, [0.0, -0.01, 0.0], [0.0, 0.0, 0.05], 1.0, 0.5, 0.01)
    assert_matches(ref, path)
    assert ref.t[-1] == pytest.approx(1.5, abs=1e-9)
    # at rest at both ends (and through the hold)
    for k in (0, -1):
        assert np.max(np.abs(ref.linear_velocity[k])) <= 1e-12
        assert np.max(np.abs(ref.angular_velocity[k])) <= 1e-12
        assert np.max(np.abs(ref.linear_acceleration[k])) <= 1e-12
    hold = ref.t >= 1.0 - 1e-9
    assert np.max(np.abs(ref.linear_velocity[hold])) <= 1e-12
    assert len(msgs) == 1  # published once
    proc.assert_running()


def test_parameters_shape_the_move_and_a_change_republishes(start_node, ros_node, paper, system):
    proc = start_reference(
        start_node,
        paper,
        displacement=[0.01, 0.02, 0.0],
        rotation=[0.0, 0.0, -0.03],
        move_duration=0.4,
        hold=0.1,
        sample_dt=0.005,
        start_time=2.5,
    )
    msgs, _ = receive(ros_node, proc)
    ref = reference_from_msg(msgs[0])
    assert ref.stamp == 2.5
    assert_matches(ref, expected_quintic(system, [0.01, 0.02, 0.0], [0.0, 0.0, -0.03], 0.4, 0.1, 0.005))

    client = ros_node.create_client(SetParameters, "/reference_node/set_parameters")
    assert ros_node.wait_for_service(client, timeout=TIMEOUT), proc.describe()

    def set_params(**values):
        request = SetParameters.Request()
        for name, value in values.items():
            if isinstance(value, list):
                pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
            elif isinstance(value, str):
                pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
            else:
                pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
            request.parameters.append(ParameterMsg(name=name, value=pv))
        return ros_node.call_service(client, request, timeout=TIMEOUT).results

    # a bad value is refused with the reason, and nothing is republished
    results = set_params(displacement=[0.0, 0.0, 0.05])  # z in a planar workspace
    assert not results[0].successful and "plane" in results[0].reason, results[0].reason
    results = set_params(mode="paper_forward")  # read-only (issue 25): files and modes are read at start only
    assert not results[0].successful and "read-only" in results[0].reason, results[0].reason
    # a good one is republished on the latched topic
    results = set_params(displacement=[-0.01, 0.0, 0.0])
    assert results[0].successful, results[0].reason
    assert ros_node.wait_for(lambda: len(msgs) >= 2, timeout=TIMEOUT), proc.describe()
    assert len(msgs) == 2
    ref2 = reference_from_msg(msgs[1])
    assert_matches(ref2, expected_quintic(system, [-0.01, 0.0, 0.0], [0.0, 0.0, -0.03], 0.4, 0.1, 0.005))
    # a subscriber joining now gets only the latest
    late, _ = receive(ros_node, proc)
    assert len(late) == 1
    assert_matches(
        reference_from_msg(late[0]), expected_quintic(system, [-0.01, 0.0, 0.0], [0.0, 0.0, -0.03], 0.4, 0.1, 0.005)
    )


def test_paper_forward_mode_is_the_forward_runs_object_path_and_is_cached(
    start_node, ros_node, paper, system, tmp_path
):
    cache = tmp_path / "cache"
    params = {"mode": "paper_forward", "duration": 0.05, "sample_dt": 0.01, "cache_dir": str(cache)}
    proc = start_reference(start_node, paper, **params)
    msgs, sub = receive(ros_node, proc)
    ref = reference_from_msg(msgs[0])
    path = object_path_from_joints(system, simulate(system, None, duration=0.05, dt=0.01, substeps=10))
    assert_matches(ref, path)
    files = list(cache.glob("paper_forward_*.npz"))
    assert len(files) == 1, files
    proc.stop()
    ros_node.destroy_subscription(sub)
    # a second node with the same parameters reads the cache (same numbers)
    before = files[0].stat().st_mtime_ns
    proc2 = start_reference(start_node, paper, **params)
    msgs2, _ = receive(ros_node, proc2)
    assert_matches(reference_from_msg(msgs2[0]), path)
    assert files[0].stat().st_mtime_ns == before
    assert "from the cache" in proc2.stderr() + proc2.stdout()


def test_bad_parameter_at_start_is_one_clear_line(start_node, paper):
    proc = start_node("reference_node", parameters={"config": str(paper), "move_duration": -1.0})
    assert launch_utils.wait_for(lambda: not proc.is_running(), timeout=30), proc.describe()
    assert proc.returncode == 2, proc.describe()
    err = proc.stderr().strip().splitlines()
    assert err and "move_duration" in err[-1] and "Traceback" not in proc.stderr(), proc.describe()


def test_fastest_payload_publishes_the_time_optimal_timing(start_node, ros_node, paper, system):
    """fastest_payload > 0: the move timed fastest for that payload (the core's fastest_object_path,
    to rounding), at rest at both ends and through the hold; a payload no timing carries is refused."""
    from coop_dynamics.load.time_optimal import fastest_object_path

    proc = start_reference(start_node, paper, fastest_payload=20.0, fastest_method="optimal", hold=0.2)
    msgs, _ = receive(ros_node, proc)
    ref = reference_from_msg(msgs[0])
    p0, r0 = object_pose(system, system.initial_positions)
    path = fastest_object_path(
        system,
        p0,
        r0,
        p0 + np.array([0.0, -0.01, 0.0]),
        rotation_exp(np.array([0.0, 0.0, 0.05])) @ r0,
        20.0,
        "optimal",
        0.01,
        0.2,
    )
    assert_matches(ref, path, tol=1e-9)
    for k in (0, -1):
        assert np.max(np.abs(ref.linear_velocity[k])) <= 1e-9
    assert 0.2 < ref.t[-1] < 1.5  # a fast move plus the hold
    proc.assert_running()


def test_fastest_payload_that_cannot_be_carried_is_named(start_node, paper):
    pandas = str(launch_utils.share_path("config", "two_pandas.yaml"))
    proc = start_node(
        "reference_node",
        parameters={
            "config": pandas,
            "fastest_payload": 500.0,
            "displacement": [0.0, 0.0, 0.02],
            "rotation": [0.0, 0.0, 0.0],
        },
    )
    assert ros_wait(lambda: not proc.is_running(), 60), proc.describe()
    text = proc.stdout() + proc.stderr()
    assert proc.returncode != 0 and "fastest_payload" in text and "cannot be held even at rest" in text, proc.describe()
    assert "Traceback" not in text, proc.describe()


def ros_wait(cond, timeout: float) -> bool:
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()
