"""The closed loop: plant_node (lockstep) <-> id_node <-> reference_node, all INSTALLED processes.

A short point-to-point move (0.3 s + 0.1 s hold, so the run fits in well under a minute on two
cores) is tracked to within 1 mm / 1 mrad, judged from the plant's ``/object/state`` against the
reference sampled at the same sim time; and two runs from scratch are bit-identical (every
effort command, every joint state).

Start order, which makes the run deterministic: reference_node, then id_node; once id_node
reports on /diagnostics that it accepted the trajectory, the plant (lockstep, holding state 0
back until both id_node and this test subscribe to every joint-state topic). Sim time starts
at ``START`` (a parameter of the plant); the unstamped reference starts at the first state.
"""

from __future__ import annotations

import launch_utils
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.rotations import quaternion_to_matrix, rotation_log  # noqa: E402
from msg_adapters import odometry_from_msg, reference_from_msg, status_values  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
DEPTH = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
TIMEOUT = 15.0
MOVE, HOLD = 0.3, 0.1
START = 0.0
DT_NS = 1_000_000
STEPS = int(round((MOVE + HOLD) / 1e-3))


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Run:
    """What this test records of one run."""

    def __init__(self, ros_node, system) -> None:
        self.ros = ros_node
        self.arms = [a.name for a in system.arms]
        self.commands = {a: [] for a in self.arms}
        self.states = {a: {} for a in self.arms}
        self.subs = []
        for a in self.arms:
            self.subs.append(
                ros_node.create_subscription(
                    Float64MultiArray,
                    f"/{a}/effort_commands",
                    lambda m, a=a: self.commands[a].append(tuple(m.data)),
                    DEPTH,
                )
            )
            self.subs.append(
                ros_node.create_subscription(
                    JointState, f"/{a}/joint_states", lambda m, a=a: self._on_state(a, m), DEPTH
                )
            )
        self.objects = {}
        self.subs.append(
            ros_node.create_subscription(
                Odometry, "/object/state", lambda m: self.objects.setdefault(stamp_ns(m), m), DEPTH
            )
        )
        self.clocks = []
        self.subs.append(
            ros_node.create_subscription(
                Clock, "/clock", lambda m: self.clocks.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec), DEPTH
            )
        )
        self.accepted = False
        self.subs.append(ros_node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50))

    def _on_state(self, arm, msg) -> None:
        self.states[arm].setdefault(stamp_ns(msg), (tuple(msg.position), tuple(msg.velocity), tuple(msg.effort)))

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name == "/id_node: reference" and status_values(st).get("accepted") == "trajectory":
                self.accepted = True

    def close(self) -> None:
        for sub in self.subs:
            self.ros.destroy_subscription(sub)


def one_run(start_node, ros_node, paper, system, reference_proc):
    run = Run(ros_node, system)
    # the 0.3 s move asks up to 2.14 x stall at arm2_joint1 (outside the envelope: reported, published as
    # computed); the default max_torque_ratio 2 would refuse it and the lockstep plant would wait there
    id_node = start_node(
        "id_node", parameters={"config": str(paper), "distribution": "zero_internal", "max_torque_ratio": 100.0}
    )
    assert ros_node.wait_for(lambda: run.accepted, timeout=60), id_node.describe()
    for sub in run.subs[:4:2]:  # effort command subscriptions matched id_node
        assert ros_node.wait_for_publisher(sub, timeout=TIMEOUT), id_node.describe()
    plant = start_node(
        "plant_node",
        parameters={
            "config": str(paper),
            "lockstep": True,
            "start_time": START,
            "duration": MOVE + HOLD,
            "wait_for_subscribers": 2,
        },
    )
    final = int(START * 1e9) + STEPS * DT_NS
    assert launch_utils.wait_for(lambda: not plant.is_running(), timeout=90), plant.describe() + id_node.describe()
    assert plant.returncode == 0, plant.describe() + id_node.describe()
    assert ros_node.wait_for(
        lambda: all(final in run.states[a] for a in run.arms) and final in run.objects and final in run.clocks,
        timeout=TIMEOUT,
    ), plant.describe()
    # one command per arm per state 0 .. STEPS-1 (plus possibly one for the final state)
    assert ros_node.wait_for(lambda: all(len(run.commands[a]) >= STEPS for a in run.arms), timeout=TIMEOUT)
    id_node.stop()
    reference_proc.assert_running()
    run.close()
    return run


@pytest.mark.timeout(240)
def test_closed_loop_tracks_the_reference_and_is_deterministic(start_node, ros_node, paper):
    system = load_system(str(paper))
    reference_proc = start_node(
        "reference_node", parameters={"config": str(paper), "move_duration": MOVE, "hold": HOLD, "sample_dt": 0.01}
    )
    refs, sub = ros_node.collect(MultiDOFJointTrajectory, "/object/reference", LATCHED)
    assert ros_node.wait_for(lambda: refs, timeout=30), reference_proc.describe()
    ref = reference_from_msg(refs[0])
    ros_node.destroy_subscription(sub)

    first = one_run(start_node, ros_node, paper, system, reference_proc)
    stamps = [int(START * 1e9) + k * DT_NS for k in range(STEPS + 1)]
    for a in first.arms:
        assert sorted(first.states[a]) == stamps  # every state, none extra
    assert sorted(first.objects) == stamps
    assert first.clocks == stamps  # once each, in order: nothing republished in this run

    # tracking: /object/state vs the reference at the same sim time (it starts at the first state)
    pos_err, rot_err = [], []
    for t_ns in stamps:
        obj = odometry_from_msg(first.objects[t_ns])
        s = ref.sample((t_ns - START * 1e9) / 1e9)
        pos_err.append(np.linalg.norm(obj.position - s.position))
        r_err = quaternion_to_matrix(s.quaternion).T @ quaternion_to_matrix(obj.quaternion)
        rot_err.append(np.linalg.norm(rotation_log(r_err)))
    moved = np.linalg.norm(ref.position[-1] - ref.position[0])
    assert moved > 5e-3  # the move is not trivial
    final = odometry_from_msg(first.objects[stamps[-1]])
    assert np.linalg.norm(final.position - ref.position[-1]) < 1e-4
    print(
        f"tracking error over {STEPS} steps: position max {max(pos_err):.3e} m, orientation max {max(rot_err):.3e} rad"
    )
    # the exact model tracks to 2.0e-5 m / 9.8e-5 rad here; ~5x that. The same loop offline with the
    # controller's object mass 25 % off gives 3.1e-4 m / 8.1e-4 rad, with its link masses 10 % off
    # 7.5e-5 m / 6.9e-4 rad: both fail here (both passed the old 1 mm / 1 mrad)
    assert max(pos_err) <= 1e-4, max(pos_err)
    assert max(rot_err) <= 5e-4, max(rot_err)

    # determinism: a second run from scratch gives the very same numbers
    second = one_run(start_node, ros_node, paper, system, reference_proc)
    for a in first.arms:
        assert second.states[a] == first.states[a]
        n = min(len(first.commands[a]), len(second.commands[a]))
        assert n >= STEPS
        assert second.commands[a][:n] == first.commands[a][:n]
