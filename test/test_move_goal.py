"""The move action's ROS-free logic (coop_dynamics.control.move_goal; issue 24, item 5).

A goal is driven here through the real :class:`ReferenceSchedule` (what the control path samples) as the
id_node's feedback timer would: refusals on arrival by field, the payload it gives the controller, progress
along the trajectory's time axis, the errors and their maxima, success at the end of the time axis, cancel
(then the schedule holds the object at the pose of that moment), preemption by a new goal or by the
reference topic, deactivation. test/ros/test_move_action.py checks the node glues this to rclpy's action server.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from core_fixtures import FakeReference

from coop_dynamics.control.controller import Controller
from coop_dynamics.control.move_goal import (
    ABORTED,
    CANCELED,
    DEACTIVATED,
    HELD,
    MAX_PAYLOAD_KG,
    PREEMPTED_BY_GOAL,
    PREEMPTED_BY_TOPIC,
    SUCCEEDED,
    MoveGoal,
    MoveView,
    goal_payload,
    goal_problem,
    hold_reference,
    pose_errors,
    wrench6,
)
from coop_dynamics.control.reference_schedule import ReferenceSchedule, accepted_reference
from coop_dynamics.dynamics.trajectory import quintic_path
from coop_dynamics.model.config import default_config_path, load_system
from coop_dynamics.model.kinematics import object_pose
from coop_dynamics.model.rotations import matrix_to_quaternion


@pytest.fixture(scope="module")
def paper():
    return load_system(default_config_path())


def _move(system, dp=(0.05, 0.0, 0.0), duration=2.0, points=None):
    """A quintic move of the object from its initial pose, as an accepted reference."""
    p0, r0 = object_pose(system, system.initial_positions)
    path = quintic_path(p0, r0, p0 + np.asarray(dp), r0, duration, 0.01)
    k = slice(None) if points is None else slice(0, points)
    ref = FakeReference(
        t=path.t[k],
        position=path.position[k],
        quaternion=matrix_to_quaternion(path.rotation)[k],
        linear_velocity=path.velocity[k, :3],
        angular_velocity=path.velocity[k, 3:],
        linear_acceleration=path.acceleration[k, :3],
        angular_acceleration=path.acceleration[k, 3:],
        stamp=0.0,
        duration=float(path.t[k][-1] - path.t[0]),
    )
    return accepted_reference(ref, trajectory=None, ik_seconds=0.0)


class _Node:
    """The schedule and the last step as the id_node keeps them; ``view`` is what its feedback timer reads."""

    def __init__(self, system):
        self.system, self.schedule = system, ReferenceSchedule(system)
        self.active, self.cancel = True, False
        self.error = None
        self.internal = np.arange(1.0, 1.0 + system.task_dim)

    def step(self, t_js, error=(0.0,) * 6):
        """One control set at time t_js: the schedule samples the accepted reference; the step's error."""
        self.schedule.setpoint(self.system.initial_positions, t_js)
        self.error = np.asarray(error, dtype=float)

    def view(self):
        s = self.schedule
        return MoveView(
            self.active, self.cancel, s.accepted, s.active, s.t_ref, self.error, self.internal, self.system.task_rows
        )


# ---------------------------------------------------------------------------------- arrival
GOOD = dict(active=True, n_points=51, frame_id="world", world_frame="world", payload_mass=0.0, payload="")


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(active=False), "node: not active"),
        (dict(n_points=0), "trajectory.points: no point"),
        (dict(n_points=20_001), "trajectory.points: 20001 points"),
        (dict(frame_id="map"), "trajectory.header.frame_id: 'map'"),
        (dict(frame_id=""), "trajectory.header.frame_id: ''"),
        (dict(payload_mass=-1.0), "payload_mass_kg: -1.0"),
        (dict(payload_mass=math.nan), "payload_mass_kg: nan"),
        (dict(payload_mass=math.inf), "payload_mass_kg: inf"),
        (dict(payload_mass=2 * MAX_PAYLOAD_KG), "payload_mass_kg: 20000.0"),
        (dict(payload="heavy"), "payload: 'heavy'"),
    ],
)
def test_a_goal_is_refused_on_arrival_by_field(change, words):
    assert goal_problem(**GOOD) is None
    assert goal_problem(**{**GOOD, "payload_mass": 3.0, "payload": "point"}) is None
    problem = goal_problem(**{**GOOD, **change})
    assert problem is not None and problem.startswith(words), problem


def test_the_payload_of_a_goal(paper):
    obj = paper.obj
    assert goal_payload(obj, 0.0, "point", "object") is None  # 0: the config's object
    point = goal_payload(obj, 0.5, "point", "object")
    assert point.mass == pytest.approx(obj.mass + 0.5)
    np.testing.assert_array_equal(point.inertia, obj.inertia)
    whole = goal_payload(obj, 2 * obj.mass, "", "object")  # '': the node's payload parameter
    assert whole.mass == pytest.approx(2 * obj.mass)
    np.testing.assert_allclose(whole.inertia, 2 * obj.inertia)
    assert goal_payload(obj, 0.5, "", "point").mass == pytest.approx(obj.mass + 0.5)


@pytest.mark.parametrize("pure_python", [False, True])
def test_the_controller_computes_for_the_goals_payload_and_back(paper, monkeypatch, pure_python):
    """A heavier payload asks more torque for the same object acceleration (the paper's plane is horizontal: at
    rest nothing changes); None gives the config's object's torques again (the compiled kernel's workspace and the
    numpy path alike)."""
    if pure_python:
        monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    controller = Controller(paper)
    assert not (pure_python and controller.compiled)
    q, dq = paper.initial_positions, np.zeros(paper.dof)
    pos, rot = object_pose(paper, q)

    def tau():
        acc = np.array([0.5, -0.2, 0.0, 0.0, 0.0, 0.3])  # m/s^2, rad/s^2 (kp = kd = 0: the commanded one)
        return np.array(controller.step(q, dq, pos, rot, np.zeros(6), acc).result.tau)

    own = tau()
    controller.set_payload(goal_payload(paper.obj, 1.0, "point", "object"))
    assert controller.payload_object.mass == pytest.approx(paper.obj.mass + 1.0)
    heavier = tau()
    assert np.linalg.norm(heavier - own) > 1e-3 * max(1.0, np.linalg.norm(own))
    # a point mass at C, at rest: the extra torque is linear in the extra mass
    controller.set_payload(goal_payload(paper.obj, 2.0, "point", "object"))
    np.testing.assert_allclose(tau() - own, 2 * (heavier - own), rtol=1e-9, atol=1e-9)
    controller.set_payload(None)
    assert controller.payload_object is paper.obj
    np.testing.assert_allclose(tau(), own, rtol=0, atol=1e-12)


def test_hold_reference_is_a_still_setpoint_of_its_own(paper):
    p, r = object_pose(paper, paper.initial_positions)
    position, rotation = np.array(p), np.array(r)
    hold = hold_reference(position, rotation)
    position[0] += 1.0  # the caller's arrays (views of a step's output) change on
    assert hold.kind == "setpoint" and hold.trajectory is None
    np.testing.assert_array_equal(hold.fixed[0], p)
    np.testing.assert_array_equal(hold.fixed[1], r)
    assert not hold.fixed[2].any() and not hold.fixed[3].any()


def test_pose_errors_and_the_wrench_on_world_axes():
    assert pose_errors([3.0, 4.0, 0.0, 0.0, 0.0, 0.1]) == (5.0, pytest.approx(0.1))
    assert wrench6([1.0, 2.0, 3.0, 9.0], (0, 1, 5)) == (1.0, 2.0, 0.0, 0.0, 0.0, 3.0)  # planar: x, y, rz
    assert wrench6(np.arange(12.0), range(6)) == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)  # the first arm's


# ---------------------------------------------------------------------------- while it runs
def test_progress_rises_along_the_time_axis_and_the_goal_succeeds_at_its_end(paper):
    node, goal = _Node(paper), MoveGoal()
    node.step(10.0)  # holding the initial pose (no reference yet)
    assert goal.update(node.view()).feedback is None and not goal.ended  # its IK still runs
    ref = _move(paper, duration=2.0)
    node.schedule.accepted = ref
    goal.solved(ref)
    assert goal.update(node.view()).feedback is None  # accepted, not yet followed: the next set switches
    progress, errors = [], [0.001, 0.004, 0.003, 0.002, 0.0005]
    for k, t in enumerate((11.0, 11.5, 12.0, 12.5, 13.2)):  # t0 = 11.0 (the first set after acceptance)
        node.step(t, error=(errors[k], 0.0, 0.0, 0.0, 0.0, 0.01 * errors[k]))
        update = goal.update(node.view())
        assert update.feedback is not None
        progress.append(update.feedback.progress)
    assert progress == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert update.status == SUCCEEDED and update.reason == "" and not update.hold
    last = update.feedback
    assert last.time_from_start == 2.0 and last.position_error == pytest.approx(0.0005)
    assert [last.internal_wrench[row] for row in paper.task_rows] == node.internal[: paper.task_dim].tolist()
    result = goal.result()
    assert result["success"] and result["time_from_start_s"] == 2.0
    assert result["final_position_error_m"] == pytest.approx(0.0005)
    assert result["final_orientation_error_rad"] == pytest.approx(0.000005)
    assert result["max_position_error_m"] == pytest.approx(0.004)
    assert result["max_orientation_error_rad"] == pytest.approx(0.00004)
    assert goal.update(node.view()).status == SUCCEEDED  # an ended goal stays ended


def test_a_setpoint_goal_succeeds_once_followed(paper):
    node, goal = _Node(paper), MoveGoal()
    ref = _move(paper, points=1)
    assert ref.kind == "setpoint"
    node.schedule.accepted = ref
    goal.solved(ref)
    node.step(1.0, error=(0.002, 0.0, 0.0, 0.0, 0.0, 0.0))
    update = goal.update(node.view())
    assert update.status == SUCCEEDED and update.feedback.progress == 1.0
    assert goal.result()["final_position_error_m"] == pytest.approx(0.002)


def test_cancel_holds_the_object_where_it_is(paper):
    """Cancel: canceled with the errors of that moment, and ``hold`` set; the node then makes the schedule hold
    the pose of the last set (hold_reference): every later set gets that pose, whatever its time."""
    node, goal = _Node(paper), MoveGoal()
    ref = _move(paper, duration=10.0)
    node.schedule.accepted = ref
    goal.solved(ref)
    node.step(0.0)
    node.step(4.0, error=(0.003, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert goal.update(node.view()).feedback.progress == pytest.approx(0.4)
    node.step(5.0, error=(0.001, 0.0, 0.0, 0.0, 0.0, 0.0))
    node.cancel = True
    update = goal.update(node.view())
    assert update.status == CANCELED and update.reason == HELD and update.hold and update.feedback is None
    result = goal.result()
    assert not result["success"] and result["reason"] == HELD
    assert result["time_from_start_s"] == pytest.approx(5.0) and result["final_position_error_m"] == pytest.approx(
        0.001
    )
    # the node: a setpoint at the object's pose of the last set
    moving, *_ = node.schedule.setpoint(paper.initial_positions, 5.0)
    here = moving - np.array([0.001, 0.0, 0.0])  # the object lags the reference by its error
    node.schedule.accepted = hold_reference(here, np.eye(3))
    for t in (5.001, 6.0, 60.0):
        pos, rot, vel, acc = node.schedule.setpoint(paper.initial_positions, t)
        np.testing.assert_array_equal(pos, here)
        assert not vel.any() and not acc.any()
    assert node.schedule.active.kind == "setpoint"


def test_cancel_before_the_ik_ended_holds_too(paper):
    node, goal = _Node(paper), MoveGoal()
    node.step(1.0)
    node.cancel = True
    update = goal.update(node.view())
    assert update.status == CANCELED and update.hold
    assert math.isnan(goal.result()["final_position_error_m"])  # never followed


def test_a_reference_on_the_topic_preempts_the_goal(paper):
    node, goal = _Node(paper), MoveGoal()
    ref = _move(paper)
    node.schedule.accepted = ref
    goal.solved(ref)
    node.step(0.0)
    node.step(0.5, error=(0.002, 0.0, 0.0, 0.0, 0.0, 0.0))
    goal.update(node.view())
    node.schedule.accepted = _move(paper, dp=(0.0, 0.01, 0.0))  # the reference topic's
    update = goal.update(node.view())
    assert update.status == ABORTED and update.reason == PREEMPTED_BY_TOPIC
    assert goal.result()["time_from_start_s"] == 0.5 and not goal.result()["success"]


def test_a_new_goal_preempts_and_deactivation_aborts_before_anything_else(paper):
    node, first = _Node(paper), MoveGoal()
    update = first.preempt()
    assert update.status == ABORTED and update.reason == PREEMPTED_BY_GOAL and first.ended
    second = MoveGoal()
    ref = _move(paper)
    node.schedule.accepted = ref
    second.solved(ref)
    node.step(0.0)
    node.active, node.cancel = False, True  # deactivated (and a cancel asked meanwhile)
    update = second.update(node.view())
    assert update.status == ABORTED and update.reason == DEACTIVATED and not update.hold


def test_a_trajectory_refused_in_the_worker_aborts_with_its_field():
    goal = MoveGoal()
    update = goal.refused("trajectory.points.position: point 3: |position| = nan beyond 1000")
    assert update.status == ABORTED and goal.result()["reason"].startswith("trajectory.points.position")
    assert not goal.result()["success"]
