"""Two independent drivers into the installed id_node (issue 24, item 3): two Pandas, each arm's states at 1 kHz
stamped 0.7 ms after the other's, the later-stamped one published first (as a second controller manager that
runs ahead): at least 99 % of the sets are answered (the old pairing answered 6 of 1 250), every command stamped
with its set's newest stamp, and the arm moved forward to it (/diagnostics ``sets_shifted``). At most 20 sets are
in flight, so the node's queues never overflow on a slow machine: the count measures the pairing, not the load.
"""

from __future__ import annotations

import time

import launch_utils
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_id_node import consistent_rates

from coop_dynamics.model.config import load_system  # noqa: E402
from msg_adapters import status_values  # noqa: E402

pytestmark = pytest.mark.ros
SETS = 1250
IN_FLIGHT = 20
#: how far a set's stamp may lead the wall clock when it is sent (id_node refuses more than 0.25 s ahead)
AHEAD_NS = 100_000_000
OFFSET_NS = 700_000


@pytest.mark.timeout(120)
def test_two_drivers_0_7_ms_apart_are_answered(start_node, ros_node):
    config = launch_utils.share_path("config", "two_pandas.yaml")
    system = load_system(str(config))
    # reliable: the first sets go out right after the publishers saw the match (test_id_node.RELIABLE_STATES)
    # input_timeout 5 s: the count measures the pairing, so a stall of this process beyond the default 0.1 s (0.13 s
    # seen under load: both arms timed out, 13 sets unanswered) must not make the node restart the streams
    proc = start_node(
        "id_node",
        ros_args=["-p", f"config:={config}", "-p", "joint_state_qos:=reliable", "-p", "input_timeout:=5.0"],
    )
    arms = system.arms
    pubs = [ros_node.create_publisher(JointState, f"/{a.name}/joint_states", 100) for a in arms]
    commands = {a.name: [] for a in arms}
    subs = [
        ros_node.create_subscription(Float64MultiArray, f"/{a.name}/effort_commands", commands[a.name].append, 100)
        for a in arms
    ]
    wrenches: list = []
    ros_node.create_subscription(WrenchStamped, "/object/internal_wrench", wrenches.append, 100)
    inputs: list = []
    ros_node.create_subscription(
        DiagnosticArray,
        "/diagnostics",
        lambda m: inputs.extend(status_values(s) for s in m.status if s.name.endswith("/id_node: inputs")),
        10,
    )
    for pub in pubs:
        assert ros_node.wait_for_subscriber(pub, timeout=30), proc.describe()
    for sub in subs:
        assert ros_node.wait_for_publisher(sub, timeout=30), proc.describe()
    q = system.initial_positions
    dq = consistent_rates(system, seed=4, scale=0.01)
    msgs = [
        JointState(name=list(a.joint_names), position=q[sl].tolist(), velocity=dq[sl].tolist())
        for a, sl in zip(arms, system.arm_slices)
    ]
    t0 = ros_node.get_clock().now().nanoseconds
    answered = lambda: min(len(c) for c in commands.values())  # noqa: E731
    for i in range(SETS):
        # never more than AHEAD_NS ahead of the wall clock: sent as fast as answered, the stamps (1 ms apart) ran
        # ahead of it on a quiet machine and id_node rightly refused them as "in the future" (0.25 s)
        due = t0 + i * 1_000_000 - AHEAD_NS
        ready = lambda: i - answered() < IN_FLIGHT and time.time_ns() >= due  # noqa: E731
        assert ros_node.wait_for(ready, timeout=20), (i, answered(), proc.describe())
        for k in (1, 0):  # the later-stamped arm first
            stamp = t0 + i * 1_000_000 + k * OFFSET_NS
            msgs[k].header.stamp.sec, msgs[k].header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            pubs[k].publish(msgs[k])
    ros_node.wait_for(lambda: answered() >= SETS - 1, timeout=10)
    got = answered()
    assert got >= 0.99 * SETS, f"{got} of {SETS} sets answered; {proc.describe()}"
    assert len(commands[arms[0].name]) == len(commands[arms[1].name]) <= SETS
    # each command set is stamped with its set's newest state (the later arm's); its partner moved forward to it
    stamps = [w.header.stamp.sec * 1_000_000_000 + w.header.stamp.nanosec for w in wrenches]
    assert stamps == sorted(set(stamps)) and all((s - t0) % 1_000_000 in (0, OFFSET_NS) for s in stamps), stamps[:5]
    assert np.all(np.isfinite(np.concatenate([np.array(c.data) for c in commands[arms[0].name]])))
    assert ros_node.wait_for(lambda: inputs and int(inputs[-1]["sets_shifted"]) >= 0.99 * SETS, timeout=10), (
        inputs[-1:],
        proc.describe(),
    )
    assert float(inputs[-1]["max_shift_s"]) == pytest.approx(3e-4, abs=1e-6)  # the nearest: 0.3 ms, not 0.7
