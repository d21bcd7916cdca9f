"""The move action over ROS (issue 24, item 5): rclpy's ActionClient against the installed id_node in a closed
loop with a lockstep plant (the paper's arms, every node on the plant's /clock).

A goal (a 0.5 s move of 5 mm) is accepted, sends feedback (progress rising to 1, errors, the internal wrench)
and succeeds with its final errors; a longer one is canceled: the object is held where it was (the reference
becomes a setpoint), the result says so; a goal in another frame, with a negative payload or no point is
refused at once (accepted false, the reason logged); one whose trajectory the worker refuses (a quaternion of
zero length) is accepted and aborted naming the field; a new goal preempts the one before.
"""
from __future__ import annotations

import numpy as np
import pytest

import launch_utils
from test_id_node import trajectory_reference

from action_msgs.msg import GoalStatus  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402

from coop_dynamics.model.config import load_system  # noqa: E402
from msg_adapters import reference_msg, status_values  # noqa: E402

pytestmark = pytest.mark.ros
TIMEOUT = 30.0


@pytest.fixture
def team(start_node, ros_node):
    """id_node (sim time) and a lockstep plant; (the action client, the id_node process, diagnostics, system)."""
    from coop_dynamics_interfaces.action import MoveObject

    config = launch_utils.share_path('config', 'paper.yaml')
    system = load_system(str(config))
    idn = start_node('id_node', ros_args=['-p', f'config:={config}', '-p', 'use_sim_time:=true',
                                          '-p', 'max_torque_ratio:=100.0'])
    plant = start_node('plant_node', ros_args=['-p', f'config:={config}', '-p', 'lockstep:=true'])  # (state 0 again
    # until id_node answers it)
    client = ActionClient(ros_node.node, MoveObject, '/id_node/move')
    assert ros_node.wait_for(client.server_is_ready, timeout=TIMEOUT), idn.describe()
    reference: list = []
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: reference.extend(
        status_values(s) for s in m.status if s.name.endswith('id_node: reference')), 10)
    assert ros_node.wait_for(lambda: idn.wait_for_output('active', timeout=0.1), timeout=TIMEOUT)
    yield client, idn, reference, system, MoveObject
    assert plant.is_running(), plant.describe()


def _goal(move_object, system, duration=0.5, frame='world', mass=0.0, payload='', **kwargs):
    ref = trajectory_reference(system, dp=(0.005, 0.0, 0.0), dtheta=0.0, duration=duration, dt=0.01, **kwargs)
    msg = reference_msg(ref)
    msg.header.frame_id = frame
    return move_object.Goal(trajectory=msg, payload_mass_kg=mass, payload=payload)


def _send(ros_node, client, goal, feedback=None):
    future = client.send_goal_async(goal, feedback_callback=(lambda m: feedback.append(m.feedback))
                                    if feedback is not None else None)
    assert ros_node.wait_for(future.done, timeout=TIMEOUT)
    return future.result()


def _result(ros_node, handle):
    future = handle.get_result_async()
    assert ros_node.wait_for(future.done, timeout=TIMEOUT)
    return future.result()


@pytest.mark.timeout(120)
def test_a_move_succeeds_with_feedback(team, ros_node):
    client, idn, reference, system, move_object = team
    feedback: list = []
    handle = _send(ros_node, client, _goal(move_object, system, mass=0.2, payload='point'), feedback)
    assert handle.accepted, idn.describe()
    got = _result(ros_node, handle)
    assert got.status == GoalStatus.STATUS_SUCCEEDED, (got.result, idn.describe())
    r = got.result
    assert r.success and r.time_from_start_s == pytest.approx(0.5)
    assert 0.0 <= r.final_position_error_m <= r.max_position_error_m < 0.005  # it tracked the 5 mm move
    progress = [f.progress for f in feedback]
    assert len(feedback) >= 2 and progress == sorted(progress) and progress[-1] <= 1.0, progress
    assert all(np.isfinite([f.position_error_m, f.internal_wrench.force.x]).all() for f in feedback)
    assert 'move goal accepted: 51 points over 0.500 s, payload' in idn.stderr()


@pytest.mark.timeout(120)
def test_cancel_holds_the_object(team, ros_node):
    client, idn, reference, system, move_object = team
    feedback: list = []
    handle = _send(ros_node, client, _goal(move_object, system, duration=30.0), feedback)
    assert handle.accepted
    assert ros_node.wait_for(lambda: len(feedback) >= 3, timeout=TIMEOUT), idn.describe()
    cancel = handle.cancel_goal_async()
    assert ros_node.wait_for(cancel.done, timeout=TIMEOUT)
    got = _result(ros_node, handle)
    assert got.status == GoalStatus.STATUS_CANCELED, got.result
    assert not got.result.success and 'held where it is' in got.result.reason
    assert 0.0 < got.result.time_from_start_s < 30.0
    n = len(reference)
    assert ros_node.wait_for(lambda: len(reference) > n + 1 and reference[-1].get('active') == 'setpoint',
                             timeout=TIMEOUT), reference[-1:]


@pytest.mark.timeout(120)
def test_refused_aborted_and_preempted_goals(team, ros_node):
    client, idn, reference, system, move_object = team
    for goal, why in ((_goal(move_object, system, frame='map'), "trajectory.header.frame_id: 'map'"),
                      (_goal(move_object, system, mass=-1.0), 'payload_mass_kg: -1.0'),
                      (move_object.Goal(), 'trajectory.points: no point'),
                      (_goal(move_object, system, payload='heavy'), "payload: 'heavy'")):
        assert not _send(ros_node, client, goal).accepted, why
        assert idn.wait_for_output(f'move goal refused: {why}', timeout=TIMEOUT), idn.describe()
    bad = _goal(move_object, system)
    bad.trajectory.points[3].transforms[0].rotation.w = 0.0  # a zero quaternion: refused in the worker
    handle = _send(ros_node, client, bad)
    assert handle.accepted
    got = _result(ros_node, handle)
    assert got.status == GoalStatus.STATUS_ABORTED and got.result.reason.startswith('trajectory.'), got.result
    first = _send(ros_node, client, _goal(move_object, system, duration=30.0))
    second = _send(ros_node, client, _goal(move_object, system, duration=0.3))
    assert first.accepted and second.accepted
    got = _result(ros_node, first)
    assert got.status == GoalStatus.STATUS_ABORTED and got.result.reason == 'preempted by a new goal'
    assert _result(ros_node, second).status == GoalStatus.STATUS_SUCCEEDED
    idn.assert_running()
