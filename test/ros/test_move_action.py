"""The move action over ROS (issue 24, item 5): rclpy's ActionClient against the installed id_node in a closed
loop with a lockstep plant (the paper's arms, id_node on the plant's /clock), as test_closed_loop runs them.

* A goal (a 2 cm, 20 mrad move in 2 s) is accepted, sends feedback (progress rising to 1 at about 10 Hz,
  finite errors and internal wrench) and succeeds; its final errors are those of a tracked move (below 0.1 mm,
  a fiftieth of what an object left behind would show), and the plant's /object/state ends at the target.
* A 5 cm move over 10 s canceled while the object moves at several mm/s: the result is canceled ("held"),
  and /object/state stops changing (its drift over a second of sim time, after it settled, < 0.1 mm).
* Goals refused on arrival (another frame, a negative or NaN payload, no point, an unknown payload kind)
  are not accepted, each reason in id_node's log; one with a NaN position is accepted and aborted naming
  the field; a new goal preempts the one before, a reference on the topic preempts a goal; id_node runs on.
* id_node not active (configured, not activated: autostart false): a goal is refused; once activated it is
  accepted, and canceled.
"""

from __future__ import annotations

import math
import time

import launch_utils
import numpy as np
import pytest
from action_msgs.msg import GoalStatus  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from test_id_node import trajectory_reference
from test_lifecycle import Lifecycle
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.kinematics import object_pose  # noqa: E402
from msg_adapters import reference_msg  # noqa: E402

pytestmark = pytest.mark.ros
#: s: generous waits (a loaded 2-core machine; a lockstep second of the paper's team takes ~1-3 s of wall time)
TIMEOUT = 60.0
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class ObjectWatch:
    """The newest /object/state of the plant: sim time (s) and position (m)."""

    def __init__(self, ros_node) -> None:
        self.t, self.position = -1.0, None
        self.sub = ros_node.create_subscription(Odometry, "/object/state", self._on_state, 10)

    def _on_state(self, msg) -> None:
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if t >= self.t:
            p = msg.pose.pose.position
            self.t, self.position = t, np.array([p.x, p.y, p.z])

    def after(self, ros_node, t: float):
        """The position of the first state at sim time >= ``t`` (waits for it)."""
        assert ros_node.wait_for(lambda: self.t >= t, timeout=TIMEOUT), (self.t, t)
        return self.t, self.position.copy()


@pytest.fixture
def team(start_node, ros_node):
    """id_node (sim time) and a lockstep plant; (the action client, the id_node process, the object, system, type)."""
    from coop_dynamics_interfaces.action import MoveObject

    config = launch_utils.share_path("config", "paper.yaml")
    system = load_system(str(config))
    watch = ObjectWatch(ros_node)
    idn = start_node(
        "id_node", ros_args=["-p", f"config:={config}", "-p", "use_sim_time:=true", "-p", "max_torque_ratio:=100.0"]
    )
    # lockstep: state 0 is published again until id_node answers it, then one state per command set
    plant = start_node("plant_node", ros_args=["-p", f"config:={config}", "-p", "lockstep:=true"])
    client = ActionClient(ros_node.node, MoveObject, "/id_node/move")
    assert ros_node.wait_for(client.server_is_ready, timeout=TIMEOUT), idn.describe()
    assert ros_node.wait_for_publisher(watch.sub, timeout=TIMEOUT), plant.describe()
    watch.after(ros_node, 0.05)  # the loop runs
    yield client, idn, watch, system, MoveObject
    idn.assert_running()
    assert plant.is_running(), plant.describe()


def _goal(move_object, system, dp=(0.005, 0.0, 0.0), dtheta=0.0, duration=0.5, frame="world", mass=0.0, payload=""):
    ref = trajectory_reference(system, dp=dp, dtheta=dtheta, duration=duration, dt=0.01)
    msg = reference_msg(ref)
    msg.header.frame_id = frame
    return move_object.Goal(trajectory=msg, payload_mass_kg=mass, payload=payload)


def _send(ros_node, client, goal, feedback=None):
    future = client.send_goal_async(
        goal,
        feedback_callback=None if feedback is None else (lambda m: feedback.append((time.monotonic(), m.feedback))),
    )
    assert ros_node.wait_for(future.done, timeout=TIMEOUT)
    return future.result()


def _result(ros_node, handle):
    future = handle.get_result_async()
    assert ros_node.wait_for(future.done, timeout=TIMEOUT)
    return future.result()


@pytest.mark.timeout(240)
def test_a_move_succeeds_with_feedback_and_small_final_errors(team, ros_node):
    client, idn, watch, system, move_object = team
    p0, _ = object_pose(system, system.initial_positions)
    dp = np.array([0.02, 0.01, 0.0])
    feedback: list = []
    t_start, _ = watch.after(ros_node, 0.0)
    handle = _send(ros_node, client, _goal(move_object, system, dp=dp, dtheta=0.02, duration=2.0), feedback)
    assert handle.accepted, idn.describe()
    got = _result(ros_node, handle)
    assert got.status == GoalStatus.STATUS_SUCCEEDED, (got.result, idn.describe())
    r = got.result
    assert r.success and r.reason == "" and r.time_from_start_s == pytest.approx(2.0)
    # tracked: an object left where it was would show |dp| = 22 mm; a lagging one millimetres
    assert 0.0 <= r.final_position_error_m <= r.max_position_error_m < 1e-4, r
    assert 0.0 <= r.final_orientation_error_rad <= r.max_orientation_error_rad < 1e-3, r
    _, p_end = watch.after(ros_node, watch.t)
    assert np.linalg.norm(p_end - (p0 + dp)) < 2e-4, (p_end, p0 + dp)  # the plant's object is at the target
    progress = [f.progress for _, f in feedback]
    assert len(feedback) >= 3 and progress == sorted(progress) and progress[-1] > progress[0], progress
    assert all(0.0 <= p <= 1.0 for p in progress)
    assert all(
        np.isfinite(
            [
                f.position_error_m,
                f.orientation_error_rad,
                f.internal_wrench.force.x,
                f.internal_wrench.force.y,
                f.internal_wrench.torque.z,
            ]
        ).all()
        for _, f in feedback
    )
    times = [t for t, _ in feedback]
    rate = (len(times) - 1) / (times[-1] - times[0])
    assert 3.0 <= rate <= 12.0, rate  # ~10 Hz (the steady clock's timer)
    assert idn.wait_for_output(
        f"move goal accepted: 201 points over 2.000 s; object model {system.obj.mass:g} kg (the config's)",
        timeout=TIMEOUT,
    )
    print(
        f"move: {len(feedback)} feedback at {rate:.1f} Hz, progress {progress[0]:.3f} .. {progress[-1]:.3f}; "
        f"final errors {r.final_position_error_m:.3e} m, {r.final_orientation_error_rad:.3e} rad (max "
        f"{r.max_position_error_m:.3e} m, {r.max_orientation_error_rad:.3e} rad); /object/state at "
        f"{np.linalg.norm(p_end - (p0 + dp)):.3e} m from the target"
    )


@pytest.mark.timeout(240)
def test_cancel_holds_the_object(team, ros_node):
    client, idn, watch, system, move_object = team
    feedback: list = []
    handle = _send(ros_node, client, _goal(move_object, system, dp=(0.05, 0.0, 0.0), duration=10.0), feedback)
    assert handle.accepted, idn.describe()
    # at 30 % of a quintic the object moves at 6.6 mm/s
    assert ros_node.wait_for(lambda: feedback and feedback[-1][1].progress >= 0.3, timeout=3 * TIMEOUT), idn.describe()
    t_a, p_a = watch.after(ros_node, watch.t)
    t_moving, p_moving = watch.after(ros_node, t_a + 0.1)
    speed = np.linalg.norm(p_moving - p_a) / (t_moving - t_a)
    assert speed > 3e-3, speed  # m/s: it moves
    cancel = handle.cancel_goal_async()
    assert ros_node.wait_for(cancel.done, timeout=TIMEOUT)
    assert cancel.result().goals_canceling, cancel.result()
    got = _result(ros_node, handle)
    assert got.status == GoalStatus.STATUS_CANCELED, got.result
    r = got.result
    assert not r.success and r.reason == "canceled: the object is held where it is", r
    assert 3.0 <= r.time_from_start_s < 10.0 and r.final_position_error_m < 1e-3, r
    t_canceled, p_canceled = watch.after(ros_node, watch.t)
    # settled (kp 100, kd 20: critically damped at 10 rad/s) half a second later; then it stays
    t1, p1 = watch.after(ros_node, t_canceled + 0.5)
    t2, p2 = watch.after(ros_node, t1 + 1.0)
    drift = np.linalg.norm(p2 - p1)
    assert drift < 1e-4, (drift, p1, p2)  # still moving it would be ~7 mm
    assert np.linalg.norm(p1 - p_canceled) < 1e-3, (p1, p_canceled)  # held where it was (overshoot ~0.3 mm)
    assert idn.wait_for_output("move goal canceled: holding the object at", timeout=TIMEOUT)
    print(
        f"cancel at {r.time_from_start_s:.3f} s of 10, moving at {speed * 1e3:.2f} mm/s; the result "
        f"{t_canceled - t_moving:.3f} s of sim time after the cancel was sent; 0.5 s later "
        f"{np.linalg.norm(p1 - p_canceled):.3e} m from there, then a drift of {drift:.3e} m over {t2 - t1:.3f} s"
    )


@pytest.mark.timeout(240)
def test_refused_aborted_and_preempted_goals(team, ros_node):
    client, idn, watch, system, move_object = team
    for goal, why in (
        (_goal(move_object, system, frame="map"), "trajectory.header.frame_id: 'map'"),
        (_goal(move_object, system, mass=-1.0), "payload_mass_kg: -1.0"),
        (_goal(move_object, system, mass=math.nan), "payload_mass_kg: nan"),
        (move_object.Goal(), "trajectory.points: no point"),
        (_goal(move_object, system, payload="heavy"), "payload: 'heavy'"),
    ):
        assert not _send(ros_node, client, goal).accepted, why
        assert idn.wait_for_output(f"move goal refused: {why}", timeout=TIMEOUT), idn.describe()
    bad = _goal(move_object, system)
    bad.trajectory.points[3].transforms[0].translation.y = math.nan  # non-finite: refused by the worker
    handle = _send(ros_node, client, bad)
    assert handle.accepted
    got = _result(ros_node, handle)
    assert got.status == GoalStatus.STATUS_ABORTED and not got.result.success, got.result
    reason = got.result.reason
    assert reason.startswith("trajectory.points.transforms.translation") and "index 3" in reason, reason
    assert "non-finite" in reason, reason
    # a new goal preempts the one before
    first = _send(ros_node, client, _goal(move_object, system, duration=30.0))
    second = _send(
        ros_node, client, _goal(move_object, system, dp=(0.0, 0.0, 0.0), duration=0.3, mass=0.2, payload="point")
    )
    assert first.accepted and second.accepted
    got = _result(ros_node, first)
    assert got.status == GoalStatus.STATUS_ABORTED and got.result.reason == "preempted by a new goal", got.result
    assert _result(ros_node, second).status == GoalStatus.STATUS_SUCCEEDED
    assert idn.wait_for_output(
        f"object model {system.obj.mass + 0.2:g} kg (goal payload 0.2 kg, point)", timeout=TIMEOUT
    )
    # a reference on the topic preempts a goal
    feedback: list = []
    third = _send(ros_node, client, _goal(move_object, system, duration=30.0), feedback)
    assert third.accepted and ros_node.wait_for(lambda: feedback, timeout=TIMEOUT)
    pub = ros_node.create_publisher(MultiDOFJointTrajectory, "/object/reference", LATCHED)
    assert ros_node.wait_for_subscriber(pub, timeout=TIMEOUT)
    pub.publish(reference_msg(trajectory_reference(system, dp=(0.0, 0.0, 0.0), dtheta=0.0, duration=0.2)))
    got = _result(ros_node, third)
    assert got.status == GoalStatus.STATUS_ABORTED, got.result
    assert got.result.reason == "preempted by a reference on the reference topic", got.result


@pytest.mark.timeout(180)
def test_a_goal_is_refused_until_the_node_is_active(start_node, ros_node):
    from coop_dynamics_interfaces.action import MoveObject

    config = launch_utils.share_path("config", "paper.yaml")
    system = load_system(str(config))
    idn = start_node("id_node", ros_args=["-p", f"config:={config}", "-p", "autostart:=false"])
    life = Lifecycle(ros_node, "id_node", idn)
    assert life.set(Transition.TRANSITION_CONFIGURE) and life.state() == "inactive"
    client = ActionClient(ros_node.node, MoveObject, "/id_node/move")
    assert ros_node.wait_for(client.server_is_ready, timeout=TIMEOUT), idn.describe()
    assert not _send(ros_node, client, _goal(MoveObject, system)).accepted
    assert idn.wait_for_output("move goal refused: node: not active", timeout=TIMEOUT), idn.describe()
    assert life.set(Transition.TRANSITION_ACTIVATE) and life.state() == "active"
    handle = _send(ros_node, client, _goal(MoveObject, system))
    assert handle.accepted, idn.describe()  # (no joint states: it waits, then is canceled)
    cancel = handle.cancel_goal_async()
    assert ros_node.wait_for(cancel.done, timeout=TIMEOUT)
    got = _result(ros_node, handle)
    assert got.status == GoalStatus.STATUS_CANCELED and math.isnan(got.result.final_position_error_m), got.result
    idn.assert_running()
