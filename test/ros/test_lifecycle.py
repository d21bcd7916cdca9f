"""Managed nodes over ROS (issue 24, item 4): id_node and plant_node as lifecycle nodes, driven through their
``~/change_state`` and ``~/get_state`` services as a lifecycle manager (or ``ros2 lifecycle set``) would.

id_node with ``autostart:=false``: unconfigured (no joint-state subscription, an activate refused), configure
(inputs taken, no command), activate (commands), deactivate (one zero set: ``on_deactivate`` zero), activate
again, cleanup (its subscriptions gone), configure again, shutdown (the process exits 0). A configure that fails
(a missing config file) leaves it unconfigured and running, the reason logged. plant_node: activate starts the
simulation, deactivate pauses it (no /clock while its /diagnostics go on), activate resumes it where it stopped.
"""

from __future__ import annotations

import launch_utils
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_id_node import RELIABLE_STATES, UNGUARDED, consistent_rates

from coop_dynamics.model.config import load_system  # noqa: E402

pytestmark = pytest.mark.ros
TIMEOUT = 20.0


class Lifecycle:
    """The lifecycle services of one node."""

    def __init__(self, ros_node, name: str, proc) -> None:
        self.ros, self.proc = ros_node, proc
        self.change = ros_node.create_client(ChangeState, f"/{name}/change_state")
        self.get = ros_node.create_client(GetState, f"/{name}/get_state")
        for client in (self.change, self.get):
            assert ros_node.wait_for_service(client, timeout=TIMEOUT), proc.describe()

    def state(self) -> str:
        return self.ros.call_service(self.get, GetState.Request(), timeout=TIMEOUT).current_state.label

    def set(self, transition: int) -> bool:
        request = ChangeState.Request(transition=Transition(id=transition))
        return bool(self.ros.call_service(self.change, request, timeout=TIMEOUT).success)


def _stamp(msg, t_ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)


@pytest.mark.timeout(120)
def test_id_node_transitions_over_ros(start_node, ros_node):
    config = launch_utils.share_path("config", "paper.yaml")
    system = load_system(str(config))
    proc = start_node(
        "id_node", ros_args=["-p", f"config:={config}", "-p", "autostart:=false", *UNGUARDED, *RELIABLE_STATES]
    )
    life = Lifecycle(ros_node, "id_node", proc)
    assert life.state() == "unconfigured"
    arms = system.arms
    pubs = [ros_node.create_publisher(JointState, f"/{a.name}/joint_states", 100) for a in arms]
    commands: list = []
    wrenches: list = []
    subs = [
        ros_node.create_subscription(Float64MultiArray, f"/{arms[0].name}/effort_commands", commands.append, 100),
        ros_node.create_subscription(WrenchStamped, "/object/internal_wrench", wrenches.append, 100),
    ]
    assert ros_node.count_subscribers(f"/{arms[0].name}/joint_states") == 0  # (its services are up: it is known)
    assert not life.set(Transition.TRANSITION_ACTIVATE)  # not from unconfigured
    assert life.state() == "unconfigured"

    assert life.set(Transition.TRANSITION_CONFIGURE) and life.state() == "inactive"
    for pub in pubs:
        assert ros_node.wait_for_subscriber(pub, timeout=TIMEOUT), proc.describe()
    for sub in subs:
        assert ros_node.wait_for_publisher(sub, timeout=TIMEOUT), proc.describe()
    q = system.initial_positions
    dq = consistent_rates(system, seed=2)
    msgs = [
        JointState(name=list(a.joint_names), position=q[sl].tolist(), velocity=dq[sl].tolist())
        for a, sl in zip(arms, system.arm_slices)
    ]
    t = [ros_node.get_clock().now().nanoseconds]

    def send_set() -> int:
        t[0] += 1_000_000
        for msg, pub in zip(msgs, pubs):
            _stamp(msg, t[0])
            pub.publish(msg)
        return t[0]

    for _ in range(20):  # inactive: taken, never answered
        send_set()
    assert life.set(Transition.TRANSITION_ACTIVATE) and life.state() == "active"
    first_active = send_set()
    assert ros_node.wait_for(lambda: wrenches, timeout=TIMEOUT), proc.describe()
    stamps = lambda: [w.header.stamp.sec * 1_000_000_000 + w.header.stamp.nanosec for w in wrenches]  # noqa: E731
    assert min(stamps()) == first_active  # the 20 sets sent while inactive were not answered
    assert ros_node.wait_for(lambda: commands, timeout=TIMEOUT) and any(commands[-1].data)

    n = len(commands)
    assert life.set(Transition.TRANSITION_DEACTIVATE) and life.state() == "inactive"
    assert ros_node.wait_for(lambda: len(commands) > n, timeout=TIMEOUT), proc.describe()
    assert not any(commands[-1].data)  # on_deactivate zero: one zero set
    for _ in range(20):
        send_set()
    assert life.set(Transition.TRANSITION_ACTIVATE)
    resumed = send_set()
    assert ros_node.wait_for(lambda: max(stamps()) == resumed, timeout=TIMEOUT), proc.describe()
    assert sorted(s for s in stamps() if s > first_active) == [resumed]  # nothing answered while inactive

    assert life.set(Transition.TRANSITION_DEACTIVATE) and life.set(Transition.TRANSITION_CLEANUP)
    assert life.state() == "unconfigured"
    assert ros_node.wait_for(lambda: pubs[0].get_subscription_count() == 0, timeout=TIMEOUT)  # its subscriptions gone
    assert life.set(Transition.TRANSITION_CONFIGURE) and life.state() == "inactive"  # configured afresh
    assert life.set(Transition.TRANSITION_INACTIVE_SHUTDOWN)
    assert launch_utils.wait_for(lambda: not proc.is_running(), timeout=TIMEOUT), proc.describe()
    assert proc.returncode == 0 and "Traceback" not in proc.stderr(), proc.describe()


@pytest.mark.timeout(60)
def test_a_failed_configure_leaves_the_node_unconfigured_and_running(start_node, ros_node, tmp_path):
    proc = start_node("id_node", ros_args=["-p", f"config:={tmp_path / 'missing.yaml'}", "-p", "autostart:=false"])
    life = Lifecycle(ros_node, "id_node", proc)
    assert not life.set(Transition.TRANSITION_CONFIGURE)
    assert life.state() == "unconfigured"
    assert proc.wait_for_output("configure failed: config: ", timeout=TIMEOUT), proc.describe()
    assert "missing.yaml" in proc.stderr() and proc.is_running()
    assert not life.set(Transition.TRANSITION_CONFIGURE) and proc.is_running()  # again, the same


def test_autostart_false_is_refused_at_once_with_bad_type(start_node):
    proc = start_node("id_node", ros_args=["-p", "autostart:=maybe"])
    assert launch_utils.wait_for(lambda: not proc.is_running(), timeout=TIMEOUT), proc.describe()
    assert proc.returncode == 2 and "autostart" in proc.stderr(), proc.describe()


@pytest.mark.timeout(120)
def test_plant_node_pauses_and_resumes(start_node, ros_node):
    proc = start_node("plant_node", ros_args=["-p", "autostart:=false", "-p", "diagnostics_period:=0.2"])
    life = Lifecycle(ros_node, "plant_node", proc)
    assert life.state() == "unconfigured"
    clocks: list = []
    diags: list = []
    clock_sub = ros_node.create_subscription(Clock, "/clock", clocks.append, 100)
    ros_node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    assert life.set(Transition.TRANSITION_CONFIGURE) and life.state() == "inactive"
    assert ros_node.wait_for_publisher(clock_sub, timeout=TIMEOUT), proc.describe()
    assert life.set(Transition.TRANSITION_ACTIVATE)
    assert ros_node.wait_for(lambda: len(clocks) > 50, timeout=TIMEOUT), proc.describe()
    assert life.set(Transition.TRANSITION_DEACTIVATE) and life.state() == "inactive"
    ns = lambda c: c.clock.sec * 1_000_000_000 + c.clock.nanosec  # noqa: E731
    n_diag = len(diags)
    assert ros_node.wait_for(lambda: len(diags) >= n_diag + 3, timeout=TIMEOUT)  # it runs: its diagnostics go on
    paused_at, n = ns(clocks[-1]), len(clocks)
    assert ros_node.wait_for(lambda: len(diags) >= n_diag + 5, timeout=TIMEOUT)
    assert len(clocks) == n  # and no /clock meanwhile
    assert life.set(Transition.TRANSITION_ACTIVATE)
    assert ros_node.wait_for(lambda: len(clocks) > n + 5, timeout=TIMEOUT)
    resumed = [ns(c) for c in clocks[n:]]
    assert resumed[0] == paused_at + 1_000_000 and resumed == sorted(resumed)  # on from where it stopped
    assert life.set(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert launch_utils.wait_for(lambda: not proc.is_running(), timeout=TIMEOUT), proc.describe()
    assert proc.returncode == 0, proc.describe()
    assert np.all(np.diff(np.array([ns(c) for c in clocks])) > 0)
