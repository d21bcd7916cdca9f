"""Two Franka Panda arms (config/two_pandas.yaml, 2 x 7 joints from example-robot-data's URDF)
through the INSTALLED nodes: reference_node -> id_node -> lockstep plant_node, and id_node
switching its distribution at 1 kHz.

The closed-loop commands are checked against an independent computation: the numpy reference
path of coop_dynamics (``COOP_DYNAMICS_PURE_PYTHON=1`` in this process; the nodes run the
compiled kernel) fed with the recorded joint states and the reference, and the tracking error
against a bound a few times what the exact model achieves.
"""

from __future__ import annotations

import time

import launch_utils
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from coop_dynamics.dynamics.closed_chain import project_velocity  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.rotations import quaternion_to_matrix, rotation_log  # noqa: E402
from msg_adapters import joint_state_msg, odometry_from_msg, reference_from_msg, status_values  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
DEPTH = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
TIMEOUT = 15.0
MOVE, HOLD = 0.3, 0.1
STEPS = int(round((MOVE + HOLD) / 1e-3))


@pytest.fixture(scope="module")
def pandas():
    path = launch_utils.share_path("config", "two_pandas.yaml")
    assert path.is_file(), f"{path} is not installed (run scripts/setup.sh)"
    return path, load_system(str(path))


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.mark.timeout(240)
def test_two_pandas_closed_loop_tracks_and_matches_the_reference_path(start_node, ros_node, pandas, monkeypatch):
    path, system = pandas
    arms = [a.name for a in system.arms]
    reference = start_node(
        "reference_node",
        parameters={
            "config": str(path),
            "move_duration": MOVE,
            "hold": HOLD,
            "sample_dt": 0.01,
            "displacement": [0.0, 0.02, 0.01],
            "rotation": [0.0, 0.0, 0.05],
        },
    )
    refs, ref_sub = ros_node.collect(MultiDOFJointTrajectory, "/object/reference", LATCHED)
    assert ros_node.wait_for(lambda: refs, timeout=30), reference.describe()
    ref = reference_from_msg(refs[0])
    commands = {a: [] for a in arms}
    states = {a: {} for a in arms}
    objects: dict[int, Odometry] = {}
    accepted = []
    subs = [
        ros_node.create_subscription(
            Float64MultiArray, f"/{a}/effort_commands", lambda m, a=a: commands[a].append(np.array(m.data)), DEPTH
        )
        for a in arms
    ]
    subs += [
        ros_node.create_subscription(
            JointState, f"/{a}/joint_states", lambda m, a=a: states[a].setdefault(stamp_ns(m), m), DEPTH
        )
        for a in arms
    ]
    subs.append(
        ros_node.create_subscription(Odometry, "/object/state", lambda m: objects.setdefault(stamp_ns(m), m), DEPTH)
    )
    subs.append(ros_node.create_subscription(Clock, "/clock", lambda m: None, DEPTH))  # the plant waits for one

    def on_diag(msg):
        for st in msg.status:
            if st.name == "/id_node: reference" and status_values(st).get("accepted") == "trajectory":
                accepted.append(True)

    subs.append(ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50))
    id_node = start_node("id_node", parameters={"config": str(path), "distribution": "optimal"})
    assert ros_node.wait_for(lambda: accepted, timeout=90), id_node.describe()
    for sub in subs[:2]:
        assert ros_node.wait_for_publisher(sub, timeout=TIMEOUT), id_node.describe()
    plant = start_node(
        "plant_node",
        parameters={"config": str(path), "lockstep": True, "duration": MOVE + HOLD, "wait_for_subscribers": 2},
    )
    assert launch_utils.wait_for(lambda: not plant.is_running(), timeout=120), plant.describe() + id_node.describe()
    assert plant.returncode == 0, plant.describe() + id_node.describe()
    final = STEPS * 1_000_000
    assert ros_node.wait_for(lambda: all(final in states[a] for a in arms) and final in objects, TIMEOUT)
    assert ros_node.wait_for(lambda: all(len(commands[a]) >= STEPS for a in arms), TIMEOUT), id_node.describe()
    id_node.stop()
    for sub in subs:
        ros_node.destroy_subscription(sub)
    ros_node.destroy_subscription(ref_sub)

    # tracking: the plant's /object/state against the reference at the same sim time
    stamps = sorted(objects)
    pos_err = max(np.linalg.norm(odometry_from_msg(objects[t]).position - ref.sample(t / 1e9).position) for t in stamps)
    rot_err = max(
        np.linalg.norm(
            rotation_log(
                quaternion_to_matrix(ref.sample(t / 1e9).quaternion).T
                @ quaternion_to_matrix(odometry_from_msg(objects[t]).quaternion)
            )
        )
        for t in stamps
    )
    moved = np.linalg.norm(ref.position[-1] - ref.position[0])
    print(
        f"two Pandas, {STEPS} steps: moved {moved * 1e3:.1f} mm; tracking error max {pos_err:.3e} m, {rot_err:.3e} rad"
    )
    assert moved > 0.02
    # the exact model tracks this fast move (22 mm in 0.3 s) to 4.3e-5 m / 1.1e-4 rad (the
    # zero-order hold of the 1 ms commands): ~5x that; a 10 % mass error leaves ~1 mm
    assert pos_err <= 2e-4 and rot_err <= 5e-4, (pos_err, rot_err)

    # every command equals the numpy reference path's on the recorded state (independent of the C kernel)
    from coop_dynamics.control.controller import Controller

    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    ctl = Controller(system, "optimal", kp=100.0, kd=20.0)
    assert not ctl.compiled
    worst = 0.0
    for k in range(0, STEPS, 40):
        t_ns = k * 1_000_000
        q = np.concatenate([np.array(states[a][t_ns].position) for a in arms])
        dq = np.concatenate([np.array(states[a][t_ns].velocity) for a in arms])
        s = ref.sample(t_ns / 1e9)
        v = s.vector
        out = ctl.step(q, dq, v[0:3], quaternion_to_matrix(v[3:7]), v[7:13], v[13:19])
        got = np.concatenate([commands[a][k] for a in arms])
        worst = max(worst, float(np.max(np.abs(got - out.result.tau))))
    assert worst <= 1e-8, worst


@pytest.mark.timeout(120)
def test_distribution_switch_at_1khz_leaves_no_gap(start_node, ros_node, pandas):
    """Joint-state sets at 1 kHz while ``distribution`` goes through every method: no stall at a switch.

    (On a quiet machine every set is answered, 100 %, stamp gaps 1 ms; printed.)

    Every method runs once when id_node starts (Controller.warm_up); before, the first ``bounded``
    call imported scipy's NNLS and stopped the command stream for 0.5-0.8 s.
    """
    path, system = pandas
    arms = [a.name for a in system.arms]
    id_node = start_node(
        "id_node",
        parameters={
            "config": str(path),
            "distribution": "zero_internal",
            "joint_state_qos": "reliable",
            "input_timeout": 0.5,
        },
    )
    pubs = [ros_node.create_publisher(JointState, f"/{a}/joint_states", DEPTH) for a in arms]
    wrench_stamps: list[int] = []
    arrivals: list[float] = []

    def on_wrench(m):
        wrench_stamps.append(stamp_ns(m))
        arrivals.append(time.perf_counter())

    wsub = ros_node.create_subscription(WrenchStamped, "/object/internal_wrench", on_wrench, DEPTH)
    set_client = ros_node.create_client(SetParameters, "/id_node/set_parameters")
    for pub in pubs:
        assert ros_node.wait_for_subscriber(pub, timeout=TIMEOUT), id_node.describe()
    assert ros_node.wait_for_publisher(wsub, timeout=TIMEOUT), id_node.describe()
    assert ros_node.wait_for_service(set_client, timeout=TIMEOUT), id_node.describe()
    q = system.initial_positions
    rng = np.random.default_rng(1)
    dq = project_velocity(system, q, 0.05 * rng.standard_normal(system.dof))
    names = [a.joint_names for a in system.arms]
    sent = [0]

    def publish_next():
        k = sent[0]
        t = 10.0 + 1e-3 * k
        for pub, nm, sl in zip(pubs, names, system.arm_slices):
            pub.publish(joint_state_msg(list(nm), q[sl], dq[sl], np.zeros(len(nm)), stamp=t))
        sent[0] += 1

    timer = ros_node.create_timer(1e-3, publish_next)
    switches = []
    try:
        assert ros_node.wait_for(lambda: len(wrench_stamps) > 100, timeout=TIMEOUT), id_node.describe()
        for method in ("optimal", "bounded", "zero_internal_inertial", "zero_internal", "bounded", "optimal"):
            req = SetParameters.Request()
            req.parameters = [ParameterMsg(name="distribution", value=launch_utils.parameter_value(method))]
            res = ros_node.call_service(set_client, req, timeout=TIMEOUT)
            assert res.results[0].successful, res.results[0].reason
            switches.append((time.perf_counter(), method))
            n = len(wrench_stamps)
            assert ros_node.wait_for(lambda: len(wrench_stamps) > n + 150, timeout=TIMEOUT), id_node.describe()
    finally:
        ros_node.destroy_timer(timer)
    total = sent[0]
    ros_node.wait_for(
        lambda: len(wrench_stamps) >= total, timeout=3.0
    )  # what is still in flight (lost sets never come)
    stamps = np.array(wrench_stamps)
    t_arr = np.array(arrivals)
    gaps = np.diff(stamps) / 1e6  # ms of stamp between consecutive answers: 1 = no set lost
    wall = np.diff(t_arr) * 1e3
    worst_stamp, worst_wall = [], []
    for t0, _ in switches:  # the 0.2 s after each switch (the new method's first sets)
        window = (t_arr[1:] > t0) & (t_arr[1:] < t0 + 0.2)
        worst_stamp.append(float(np.max(gaps[window], initial=0.0)))
        worst_wall.append(float(np.max(wall[window], initial=0.0)))
    print(
        f"{total} sets at 1 kHz, {len(switches)} switches: {100 * len(stamps) / total:.1f} % answered; after a "
        f"switch: largest stamp gap {max(worst_stamp):.0f} ms, largest wall-clock gap {max(worst_wall):.2f} ms "
        f"(whole run: stamp gap {gaps.max():.0f} ms, wall gap {wall.max():.2f} ms)"
    )
    assert len(stamps) > 0.5 * total, (total, len(stamps), id_node.describe())
    assert np.all(gaps > 0), "answers out of order"
    # no stall: the first bounded call's import stopped the stream for 500-800 ms. Sets lost to a
    # loaded machine (this VM stalls a process for up to ~0.15 s when a parallel test runs; the
    # node's reader keeps 0.1 s) are printed above, not asserted: bench_nodes.py measures the rate.
    assert max(worst_wall) < 300.0, worst_wall
