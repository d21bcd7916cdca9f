"""id_node as a process: torques equal to the core, joint-name matching, runtime parameters,
the reference time base, and the capacity service against the CLI.

Every test starts the INSTALLED ``id_node`` (``install/coop_dynamics/lib/coop_dynamics/id_node``)
through the harness (test/ros/conftest.py: own process group, this process's ROS domain) with
the installed ``config/id_node.yaml`` and ``config/paper.yaml``, and talks to it from an rclpy
node in this process. The oracle is the core itself (:class:`coop_dynamics.control.controller.Controller`)
fed with the same numbers: Float64 fields carry them exactly, so the torques must agree to 1e-9.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import launch_utils
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from coop_dynamics.control.controller import Controller  # noqa: E402
from coop_dynamics.dynamics.closed_chain import project_velocity  # noqa: E402
from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik  # noqa: E402
from coop_dynamics.dynamics.trajectory import ObjectPath, quintic_path  # noqa: E402
from coop_dynamics.io.csvio import write_trajectory  # noqa: E402
from coop_dynamics.load.envelope import torque_envelope  # noqa: E402
from coop_dynamics.model.kinematics import object_pose  # noqa: E402
from coop_dynamics.model.rotations import matrix_to_quaternion, quaternion_to_matrix, rotation_exp  # noqa: E402
from msg_adapters import (  # noqa: E402
    ObjectReference,
    joint_state_msg,
    reference_from_msg,
    reference_msg,
    status_values,
)

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TIMEOUT = 10.0
#: the history of IdNodeClient's joint-state writers (reliable, KEEP_LAST), as deep as id_node's reader: tests send
#: bursts of single states without waiting (a streak of 12, 50 far ahead, up to 24 injected before a set), and a
#: reliable KEEP_LAST writer drops its oldest sample when its history is full, acknowledged or not: with 10, such a
#: burst into a reader slowed by a loaded machine arrived as fewer and the exact counts after it were never reached
JS_DEPTH = 100


# ------------------------------------------------------------------------------------------
# fixtures and helpers
# ------------------------------------------------------------------------------------------


class IdNodeClient:
    """Publishers, subscriptions and parameter clients talking to one id_node."""

    def __init__(self, ros_node, system, proc) -> None:
        self.ros = ros_node
        self.system = system
        self.proc = proc
        arms = system.arms
        self.js_pubs = [ros_node.create_publisher(JointState, f"/{a.name}/joint_states", JS_DEPTH) for a in arms]
        self.ref_pub = ros_node.create_publisher(MultiDOFJointTrajectory, "/object/reference", LATCHED)
        self.commands = []
        self.cmd_subs = []
        for a in arms:
            got, sub = ros_node.collect(Float64MultiArray, f"/{a.name}/effort_commands")
            self.commands.append(got)
            self.cmd_subs.append(sub)
        self.wrenches, self.wrench_sub = ros_node.collect(WrenchStamped, "/object/internal_wrench")
        self.diagnostics, self.diag_sub = ros_node.collect(DiagnosticArray, "/diagnostics")
        self.set_client = ros_node.create_client(SetParameters, "/id_node/set_parameters")
        self.get_client = ros_node.create_client(GetParameters, "/id_node/get_parameters")
        self.capacity_client = ros_node.create_client(Trigger, "/id_node/query_capacity")

    def wait_connected(self) -> None:
        r = self.ros
        for pub in self.js_pubs + [self.ref_pub]:
            assert r.wait_for_subscriber(pub, timeout=TIMEOUT), self.proc.describe()
        for sub in self.cmd_subs + [self.wrench_sub, self.diag_sub]:
            assert r.wait_for_publisher(sub, timeout=TIMEOUT), self.proc.describe()
        for client in (self.set_client, self.get_client, self.capacity_client):
            assert r.wait_for_service(client, timeout=TIMEOUT), self.proc.describe()

    # --- inputs ---------------------------------------------------------------------------
    def joint_state(self, k: int, q, dq, stamp: float, names=None, extra: bool = False) -> JointState:
        """Arm k's state; ``names`` reorders (a permutation of its joints), ``extra`` adds joints."""
        arm = self.system.arms[k]
        sl = self.system.arm_slices[k]
        joint_names = list(arm.joint_names)
        pos, vel = list(np.asarray(q)[sl]), list(np.asarray(dq)[sl])
        order = list(range(arm.dof)) if names is None else [joint_names.index(n) for n in names]
        out_names = [joint_names[i] for i in order]
        out_q = [pos[i] for i in order]
        out_dq = [vel[i] for i in order]
        if extra:
            out_names = ["gripper_finger"] + out_names + ["camera_pan"]
            out_q = [0.25] + out_q + [-1.0]
            out_dq = [0.0] + out_dq + [0.5]
        return joint_state_msg(out_names, out_q, out_dq, stamp=stamp)

    def publish_set(self, q, dq, stamp: float, shuffle: bool = False) -> None:
        for k, pub in enumerate(self.js_pubs):
            names = None
            if shuffle:
                names = list(reversed(self.system.arms[k].joint_names))
            pub.publish(self.joint_state(k, q, dq, stamp, names=names, extra=shuffle and k == 1))

    def command_counts(self) -> list[int]:
        return [len(c) for c in self.commands]

    def wait_commands(self, counts: list[int], timeout: float = TIMEOUT) -> np.ndarray:
        """Wait for one more command per arm than ``counts``; the stacked newest torques."""
        ok = self.ros.wait_for(lambda: all(len(c) > n for c, n in zip(self.commands, counts)), timeout)
        assert ok, f"no effort commands (got {self.command_counts()}, had {counts})\n{self.proc.describe()}"
        return np.concatenate([np.asarray(c[-1].data) for c in self.commands])

    def newest_status(self, name: str, predicate=lambda values: True) -> dict | None:
        """Values of the newest /diagnostics status ``id_node: <name>`` received so far if it satisfies
        ``predicate``, else None (no waiting, nothing asserted)."""
        for arr in reversed(self.diagnostics):
            for st in arr.status:
                if st.name == f"/id_node: {name}":
                    values = status_values(st)
                    values["_level"] = st.level[0] if isinstance(st.level, bytes) else st.level
                    values["_message"] = st.message
                    return values if predicate(values) else None
        return None

    def status(self, name: str, predicate=lambda values: True, timeout: float = TIMEOUT) -> dict:
        """Values of the newest /diagnostics status ``id_node: <name>`` satisfying ``predicate``."""
        found = {}

        def check() -> bool:
            values = self.newest_status(name, predicate)
            if values is not None:
                found.update(values)
            return values is not None

        assert self.ros.wait_for(check, timeout), (
            f"no matching id_node: {name} status on /diagnostics in {timeout} s; the newest: "
            f"{self.newest_status(name)} ({len(self.diagnostics)} arrays received)\n{self.proc.describe()}"
        )
        return found

    def publish_reference(self, ref: ObjectReference, stamp: float | None = None) -> MultiDOFJointTrajectory:
        msg = reference_msg(ref, stamp=stamp)
        self.ref_pub.publish(msg)
        return msg

    # --- parameters -----------------------------------------------------------------------
    def set_parameter(self, name: str, value):
        req = SetParameters.Request()
        req.parameters = [ParameterMsg(name=name, value=launch_utils.parameter_value(value))]
        res = self.ros.call_service(self.set_client, req, timeout=TIMEOUT)
        return res.results[0]

    def get_parameter(self, name: str):
        req = GetParameters.Request()
        req.names = [name]
        return launch_utils.plain_parameter(self.ros.call_service(self.get_client, req, timeout=TIMEOUT).values[0])

    def query_capacity(self):
        return self.ros.call_service(self.capacity_client, Trigger.Request(), timeout=30.0)


#: ROS arguments of an id_node whose torque guard lets the oracle comparisons' torques through (see id_node)
UNGUARDED = ("-p", "max_torque_ratio:=100.0")
#: ROS arguments of an id_node taking joint states reliably: these tests publish single sets right after their
#: publisher saw the match and count each answer; a best-effort reader (the sensor-data default) drops what
#: arrives before its own side of the match is made (nothing resends it): 4 of test_id_node's tests lost their
#: first set that way with the default (benchmarks/bench_joint_state_qos.py, docs/ros_interface.md)
RELIABLE_STATES = ("-p", "joint_state_qos:=reliable")


@pytest.fixture
def id_node(start_node, ros_node, system, paths):
    """A running installed id_node (params file + the installed paper.yaml) and a client.

    ``UNGUARDED``: these tests compare torques at arbitrary states with the oracle, and their feedback asks
    2-6 x the paper's stall torques, beyond its motors (the default guard, max_torque_ratio 2, refuses that:
    its own tests are test_hardening_round2 and test_clock_policy)."""
    proc = start_node(
        "id_node",
        ros_args=[
            "--params-file",
            str(paths["params"]),
            "-p",
            f"config:={paths['paper']}",
            *UNGUARDED,
            *RELIABLE_STATES,
        ],
    )
    client = IdNodeClient(ros_node, system, proc)
    client.wait_connected()
    return client


def consistent_rates(system, seed: int, scale: float = 0.02) -> np.ndarray:
    """Joint rates that keep the loop closed (projection of a small random vector)."""
    rng = np.random.default_rng(seed)
    return project_velocity(system, system.initial_positions, scale * rng.standard_normal(system.dof))


def oracle(system, defaults, method="zero_internal", weights=None, kp=None, kd=None) -> Controller:
    return Controller(
        system, method, weights, defaults["kp"] if kp is None else kp, defaults["kd"] if kd is None else kd
    )


def sample_args(ref: ObjectReference, t: float):
    """(position, rotation, twist, acceleration) of a reference at ``t`` as the node uses them."""
    v = ref.sample(t).vector
    return v[0:3], quaternion_to_matrix(v[3:7]), v[7:13], v[13:19]


def path_of(ref: ObjectReference) -> ObjectPath:
    """The object path of a reference's points (the node runs closed_chain_ik on this)."""
    return ObjectPath(
        ref.t,
        ref.position,
        quaternion_to_matrix(ref.quaternion),
        np.hstack([ref.linear_velocity, ref.angular_velocity]),
        np.hstack([ref.linear_acceleration, ref.angular_acceleration]),
    )


def trajectory_reference(system, dp=(0.01, 0.005, 0.0), dtheta=0.02, duration=2.0, dt=0.02) -> ObjectReference:
    """A smooth, reachable point-to-point move of the object from its initial pose."""
    p0, r0 = object_pose(system, system.initial_positions)
    r1 = r0 @ rotation_exp(np.array([0.0, 0.0, dtheta]))
    path = quintic_path(p0, r0, p0 + np.asarray(dp), r1, duration, dt)
    return ObjectReference(
        path.t,
        path.position,
        matrix_to_quaternion(path.rotation),
        path.velocity[:, :3],
        path.velocity[:, 3:],
        path.acceleration[:, :3],
        path.acceleration[:, 3:],
    )


def coop_dynamics_cli() -> list[str]:
    """The installed console script, else the venv's, else ``python -m coop_dynamics``."""
    for exe in (launch_utils.executable_path("coop-dynamics"), Path(sys.prefix) / "bin" / "coop-dynamics"):
        if exe.exists():
            return [str(exe)]
    return [sys.executable, "-m", "coop_dynamics"]


def cli_capacity(system, ref: ObjectReference, config: str, method: str, weights, payload: str, tmp_path) -> dict:
    """``coop-dynamics capacity --json`` on the CSV of the IK joint trajectory of ``ref``."""
    traj = closed_chain_ik(system, path_of(ref), system.initial_positions)
    csv = tmp_path / f"reference_{method}.csv"
    write_trajectory(csv, traj)
    cmd = coop_dynamics_cli() + [
        "capacity",
        "--config",
        config,
        "--trajectory",
        str(csv),
        "--method",
        method,
        "--weights",
        ",".join(repr(float(w)) for w in weights),
        "--payload",
        payload,
        "--json",
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert out.returncode == 0, f"{cmd} failed:\n{out.stderr}"
    return json.loads(out.stdout)


# ------------------------------------------------------------------------------------------
# tests
# ------------------------------------------------------------------------------------------


def test_torques_equal_core_step_for_a_setpoint(id_node, system, defaults):
    """A setpoint + joint-state pairs -> exactly Controller.step's torques; zero squeeze."""
    q = system.initial_positions
    p0, r0 = object_pose(system, q)
    ref = ObjectReference.setpoint(
        p0 + np.array([0.001, -0.0005, 0.0]),
        matrix_to_quaternion(r0 @ rotation_exp(np.array([0.0, 0.0, 0.01]))),
        linear_velocity=(0.002, 0.001, 0.0),
        angular_velocity=(0.0, 0.0, 0.003),
        linear_acceleration=(0.001, 0.0, 0.0),
        angular_acceleration=(0.0, 0.0, -0.002),
    )
    sent = reference_from_msg(id_node.publish_reference(ref))
    id_node.status("reference", lambda v: v.get("accepted") == "setpoint")
    ctrl = oracle(system, defaults)
    for i in range(3):
        dq = consistent_rates(system, seed=i)
        before = id_node.command_counts()
        id_node.publish_set(q, dq, stamp=10.0 + 0.001 * i, shuffle=i == 2)
        tau = id_node.wait_commands(before)
        expected = ctrl.step(q, dq, *sample_args(sent, 0.0))
        np.testing.assert_allclose(tau, expected.result.tau, rtol=0, atol=1e-9)
        assert id_node.command_counts() == [n + 1 for n in before], "exactly one command per arm per set"
    assert id_node.ros.wait_for(lambda: len(id_node.wrenches) >= 3, TIMEOUT)
    w = id_node.wrenches[-1]
    assert w.header.frame_id == "world"
    assert (w.header.stamp.sec, w.header.stamp.nanosec) == (10, 2_000_000)
    assert max(abs(w.wrench.force.x), abs(w.wrench.force.y), abs(w.wrench.torque.z)) <= 1e-9


def test_torques_give_the_commanded_motion_in_pinocchio(id_node, system, defaults):
    """Independent of the code the node runs: the node's torques, put into Pinocchio's closed-chain
    forward dynamics (test/oracles.py), move the object as the control law asks and squeeze it not.

    Setpoint = the object's current pose at rest, so the commanded object acceleration is pure
    damping, ``-kd * twist`` (task rows), the twist taken from Pinocchio; zero_internal: both
    grasps apply the same wrench about C (F_I = 0)."""
    import pinocchio as pin
    from oracles import _transport_to_ee, closed_chain_dynamics, closed_chain_model

    q = system.initial_positions
    p0, r0 = object_pose(system, q)
    stamp = 123.25  # names this reference in the node's status
    id_node.publish_reference(ObjectReference.setpoint(p0, matrix_to_quaternion(r0)), stamp=stamp)
    id_node.status(
        "reference", lambda v: v.get("accepted") == "setpoint" and float(v.get("header_stamp_s", 0)) == stamp
    )
    pin_chain = closed_chain_model(system)
    kd = float(defaults["kd"])
    rows = list(system.task_rows)
    for i in range(3):
        dq = consistent_rates(system, seed=20 + i, scale=0.05)  # torques within max_torque_ratio
        before = id_node.command_counts()
        id_node.publish_set(q, dq, stamp=200.0 + 0.001 * i)
        tau = id_node.wait_commands(before)
        answer = closed_chain_dynamics(pin_chain, q, dq, tau)
        pin.forwardKinematics(pin_chain.model, pin_chain.data, q, dq)
        pin.updateFramePlacements(pin_chain.model, pin_chain.data)
        twist = pin.getFrameVelocity(
            pin_chain.model, pin_chain.data, pin_chain.object_frame, pin.LOCAL_WORLD_ALIGNED
        ).vector
        assert np.linalg.norm(twist[rows]) > 1e-3  # a real motion to damp
        np.testing.assert_allclose(answer.object_acceleration[rows], -kd * twist[rows], rtol=0, atol=1e-7)
        p_c = pin_chain.data.oMf[pin_chain.object_frame].translation
        about_c = []
        for k, w in enumerate(answer.grasp_wrenches):  # at each EE origin -> about C
            s = p_c - pin_chain.data.oMf[pin_chain.ee_frames[k]].translation
            about_c.append(_transport_to_ee(w, -s))
        np.testing.assert_allclose(about_c[0][rows], about_c[1][rows], rtol=0, atol=1e-7)


def test_trajectory_sampled_at_stamp_minus_header_stamp(id_node, system, defaults):
    """A stamped whole-trajectory reference is sampled at t_js - header.stamp."""
    ref = trajectory_reference(system, dp=(0.005, 0.002, 0.0), dtheta=0.01, duration=1.0, dt=0.05)
    t0 = 100.0
    sent = reference_from_msg(id_node.publish_reference(ref, stamp=t0))
    id_node.status("reference", lambda v: v.get("accepted") == "trajectory")
    ctrl = oracle(system, defaults)
    q = system.initial_positions
    for i, t_ref in enumerate((0.0, 0.3125, 0.5, 1.4)):  # last: after the end (holds the end point)
        dq = consistent_rates(system, seed=10 + i)
        before = id_node.command_counts()
        id_node.publish_set(q, dq, stamp=t0 + t_ref)
        tau = id_node.wait_commands(before)
        expected = ctrl.step(q, dq, *sample_args(sent, (t0 + t_ref) - t0))
        np.testing.assert_allclose(tau, expected.result.tau, rtol=0, atol=1e-9, err_msg=f"t_ref = {t_ref}")
    values = id_node.status("reference", lambda v: v.get("active") == "trajectory")
    assert float(values["t0_s"]) == t0


def test_joint_names_any_order_extra_and_missing(id_node, system, defaults):
    """Reordered names and extra joints work; a missing joint gives no command, the node lives."""
    q = system.initial_positions
    dq = consistent_rates(system, seed=3)
    arm1 = system.arms[0]
    # a missing joint before any valid command: nothing to hold, so nothing is published
    missing = joint_state_msg(list(arm1.joint_names[:-1]), list(q[:2]), list(dq[:2]), stamp=5.0)
    id_node.js_pubs[0].publish(missing)
    id_node.js_pubs[1].publish(id_node.joint_state(1, q, dq, 5.0))
    id_node.status("inputs", lambda v: int(v.get("rejected.joint_state.name", 0)) >= 1)
    assert id_node.get_parameter("distribution") == "zero_internal"  # still answering

    # both arms with reversed names, arm 2 with extra joints around its own
    before = id_node.command_counts()
    id_node.publish_set(q, dq, stamp=5.001, shuffle=True)
    tau = id_node.wait_commands(before)
    # the node answers in order: with this set's command in, one for the set with a missing joint
    # would be too (counted, not waited for)
    assert id_node.command_counts() == [1, 1], "a set with a missing joint must give no command"
    p0, r0 = object_pose(system, q)  # no reference yet: the node holds the current pose
    expected = oracle(system, defaults).step(q, dq, p0, r0, np.zeros(6), np.zeros(6)).result.tau
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-9)

    # a missing joint after a valid command: hold_last re-sends nothing (the drivers keep that command)
    before = id_node.command_counts()
    id_node.js_pubs[0].publish(joint_state_msg(list(arm1.joint_names[1:]), list(q[1:3]), list(dq[1:3]), stamp=5.002))
    id_node.publish_set(q, dq, stamp=5.003)
    np.testing.assert_allclose(id_node.wait_commands(before), tau, rtol=0, atol=1e-9)
    id_node.status("inputs", lambda v: int(v.get("rejected.joint_state.name", 0)) >= 2)
    assert id_node.command_counts() == [n + 1 for n in before]  # the valid set's command only
    id_node.proc.assert_running()


def test_distribution_switch_and_invalid_parameters(id_node, system, defaults):
    """zero_internal -> optimal at runtime changes the squeeze; bad values are refused."""
    q = system.initial_positions
    dq = consistent_rates(system, seed=4)
    stamp = [20.0]

    def one_set() -> tuple[np.ndarray, WrenchStamped]:
        n_w = len(id_node.wrenches)
        before = id_node.command_counts()
        stamp[0] += 0.001
        id_node.publish_set(q, dq, stamp=stamp[0])
        tau = id_node.wait_commands(before)
        assert id_node.ros.wait_for(lambda: len(id_node.wrenches) > n_w, TIMEOUT)
        return tau, id_node.wrenches[-1]

    def squeeze(w: WrenchStamped) -> float:
        return max(abs(w.wrench.force.x), abs(w.wrench.force.y), abs(w.wrench.torque.z))

    p0, r0 = object_pose(system, q)
    hold = (p0, r0, np.zeros(6), np.zeros(6))
    tau, w = one_set()
    np.testing.assert_allclose(tau, oracle(system, defaults).step(q, dq, *hold).result.tau, rtol=0, atol=1e-9)
    assert squeeze(w) <= 1e-9

    result = id_node.set_parameter("distribution", "optimal")
    assert result.successful, result.reason
    tau, w = one_set()
    expected = oracle(system, defaults, method="optimal").step(q, dq, *hold).result
    np.testing.assert_allclose(tau, expected.tau, rtol=0, atol=1e-9)
    assert squeeze(w) > 1e-6
    assert w.wrench.force.x == pytest.approx(expected.internal_wrench[0], abs=1e-9)
    assert w.wrench.torque.z == pytest.approx(expected.internal_wrench[2], abs=1e-9)

    weights = [1.0, 2.0, 3.0, 1.0, 2.0, 3.0]
    assert id_node.set_parameter("joint_weights", weights).successful
    tau, _ = one_set()
    expected = oracle(system, defaults, method="optimal", weights=weights).step(q, dq, *hold).result
    np.testing.assert_allclose(tau, expected.tau, rtol=0, atol=1e-9)

    for name, bad in (
        ("distribution", "bogus"),
        ("joint_weights", [1.0, 1.0]),
        ("joint_weights", [1.0, -1.0, 1.0, 1.0, 1.0, 1.0]),
        ("kp", float("nan")),
        ("kd", [1.0, 2.0]),
        ("on_invalid_input", "explode"),
        ("payload", "feather"),
        ("input_timeout", 0.0),
        ("config", "/etc/passwd"),
    ):
        old = id_node.get_parameter(name)
        result = id_node.set_parameter(name, bad)
        assert not result.successful, f"{name} = {bad!r} was accepted"
        assert result.reason, f"{name} = {bad!r} refused without a reason"
        now = id_node.get_parameter(name)
        assert now == old or (isinstance(old, float) and math.isnan(old) and math.isnan(now)), name
    assert id_node.get_parameter("distribution") == "optimal"
    assert id_node.get_parameter("joint_weights") == weights
    assert id_node.get_parameter("kp") == defaults["kp"]

    # the refused values changed nothing in the control path either
    tau2, _ = one_set()
    np.testing.assert_allclose(tau2, tau, rtol=0, atol=1e-12)

    assert id_node.set_parameter("distribution", "zero_internal").successful
    tau, w = one_set()
    assert squeeze(w) <= 1e-9
    # diagnostics: the joints whose torque leaves the motor envelope (the hold pose with
    # moving joints asks for more than these weak motors give)
    n_commands = sum(id_node.command_counts()) // 2
    control = id_node.status(
        "control", lambda v: v.get("distribution") == "zero_internal" and int(v.get("commands", 0)) >= n_commands
    )
    lo, hi = torque_envelope(system, dq)
    outside = [j for j, t, a, b in zip(system.joint_names, tau, lo, hi) if not a <= t <= b]
    assert control["saturated_joints"] == (", ".join(outside) or "none"), control
    assert float(control["jacobian_condition"]) > 1.0


@pytest.mark.timeout(90)
def test_capacity_service_matches_cli(id_node, system, tmp_path, paths):
    """query_capacity == ``coop-dynamics capacity --json`` for the IK trajectory of the reference."""
    before = id_node.query_capacity()
    assert not before.success
    assert "no whole-trajectory reference" in before.message

    ref = trajectory_reference(system)
    sent = reference_from_msg(id_node.publish_reference(ref))  # unstamped: starts at the first set
    id_node.status("reference", lambda v: v.get("accepted") == "trajectory", timeout=30.0)
    config = id_node.get_parameter("config")
    assert config == str(paths["paper"])
    weights = id_node.get_parameter("joint_weights")
    payload = id_node.get_parameter("payload")

    answer = id_node.query_capacity()
    assert answer.success, answer.message
    expected = cli_capacity(system, sent, config, "zero_internal", weights, payload, tmp_path)
    assert json.loads(answer.message) == expected
    assert answer.message == json.dumps(expected, sort_keys=True)
    diag = id_node.status("capacity", lambda v: "json" in v)
    assert diag["json"] == answer.message

    assert id_node.set_parameter("distribution", "optimal").successful
    answer = id_node.query_capacity()
    assert answer.success, answer.message
    assert json.loads(answer.message) == cli_capacity(system, sent, config, "optimal", weights, payload, tmp_path)

    # every setting the answer depends on is part of its cache key: change each, ask again
    heavy_first = [5.0, 1.0, 1.0, 5.0, 1.0, 1.0]
    assert id_node.set_parameter("joint_weights", heavy_first).successful
    reweighted = id_node.query_capacity()
    assert reweighted.success and reweighted.message != answer.message
    assert json.loads(reweighted.message) == cli_capacity(
        system, sent, config, "optimal", heavy_first, payload, tmp_path
    )
    other_payload = "point" if payload == "object" else "object"
    assert id_node.set_parameter("payload", other_payload).successful
    repaid = id_node.query_capacity()
    assert repaid.success and repaid.message != reweighted.message
    assert json.loads(repaid.message) == cli_capacity(
        system, sent, config, "optimal", heavy_first, other_payload, tmp_path
    )
    assert id_node.set_parameter("payload", payload).successful
    assert id_node.set_parameter("joint_weights", weights).successful
    answer = id_node.query_capacity()
    assert json.loads(answer.message) == cli_capacity(system, sent, config, "optimal", weights, payload, tmp_path)

    # an unreachable trajectory is refused (IK names the sample) and the previous one stays
    far = trajectory_reference(system, dp=(3.0, 0.0, 0.0), duration=1.0, dt=0.1)
    id_node.publish_reference(far)
    status = id_node.status("reference", lambda v: "ik_error" in v, timeout=30.0)
    assert "sample" in status["ik_error"], status
    assert status["_level"] == 2  # ERROR
    again = id_node.query_capacity()
    assert again.success and again.message == answer.message

    # the unstamped trajectory is sampled from the first set after it was accepted
    q = system.initial_positions
    dq = consistent_rates(system, seed=5)
    ctrl = Controller(system, "optimal", weights, id_node.get_parameter("kp"), id_node.get_parameter("kd"))
    for t_js in (50.0, 50.4):
        before = id_node.command_counts()
        id_node.publish_set(q, dq, stamp=t_js)
        tau = id_node.wait_commands(before)
        expected_tau = ctrl.step(q, dq, *sample_args(sent, t_js - 50.0)).result.tau
        np.testing.assert_allclose(tau, expected_tau, rtol=0, atol=1e-9)


def test_wait_for_reference_then_unstamped_trajectory_starts_at_first_set(
    start_node, ros_node, system, paths, defaults
):
    """wait_for_reference: silent until a reference is accepted; an unstamped trajectory then
    starts (t_ref = 0) at the first set computed, as a lockstep plant's state 0 would."""
    proc = start_node(
        "id_node",
        ros_args=[
            "--params-file",
            str(paths["params"]),
            "-p",
            f"config:={paths['paper']}",
            "-p",
            "wait_for_reference:=true",
            *UNGUARDED,
            *RELIABLE_STATES,
        ],
    )
    client = IdNodeClient(ros_node, system, proc)
    client.wait_connected()
    q = system.initial_positions
    dq = consistent_rates(system, seed=7)
    client.publish_set(q, dq, stamp=7.0)
    client.status("inputs", lambda v: int(v.get("sets_waiting_for_reference", 0)) >= 1)

    sent = reference_from_msg(client.publish_reference(trajectory_reference(system, duration=1.0, dt=0.05)))
    client.status("reference", lambda v: v.get("accepted") == "trajectory", timeout=30.0)
    ctrl = oracle(system, defaults)
    for k, t_js in enumerate((7.0, 7.0, 7.15, 7.5)):  # state 0 republished once, then steps
        before = client.command_counts()
        client.publish_set(q, dq, stamp=t_js)
        tau = client.wait_commands(before)
        np.testing.assert_allclose(
            tau,
            ctrl.step(q, dq, *sample_args(sent, t_js - 7.0)).result.tau,
            rtol=0,
            atol=1e-9,
            err_msg=f"t_js = {t_js}",
        )
        # the node answers in order: had the set before the reference given a command, it would
        # be counted here (counted, not waited for)
        assert client.command_counts() == [k + 1, k + 1], "nothing before the reference was accepted"


def test_bad_config_exits_with_one_line(start_node, tmp_path):
    """A broken system file: exit code 2 (as every node: issue 25) and a single error line naming the problem."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: broken\nworkspace: planar\narms: [\n")
    proc = start_node("id_node", ros_args=["-p", f"config:={bad}"])
    assert launch_utils.wait_for(lambda: not proc.is_running(), TIMEOUT), proc.describe()
    assert proc.returncode == 2, proc.describe()
    err = [line for line in proc.stderr().splitlines() if line.strip()]
    assert len(err) == 1 and "bad.yaml" in err[0] and "YAML" in err[0], proc.describe()
    assert "Traceback" not in proc.stderr() + proc.stdout()


def test_latency_and_compute_time(id_node, system, record_property):
    """JointState -> effort command round trip (wall clock, this process) and the node's compute time: recorded
    (``record_property``; benchmarks/bench_nodes.py measures them properly), and held to what must be true of
    them: the node's own time per set is inside the round trip, Controller.step inside that, and both within
    bounds a slower control path (the numpy fallback, a lost compiled kernel, a stall) would break."""
    q = system.initial_positions
    dq = consistent_rates(system, seed=6)
    latencies = []
    for i in range(300):
        before = id_node.command_counts()
        t = time.perf_counter()
        id_node.publish_set(q, dq, stamp=30.0 + 0.001 * i)
        id_node.wait_commands(before)
        latencies.append(time.perf_counter() - t)
    lat = np.array(latencies[20:]) * 1e3
    control = id_node.status("control", lambda v: int(v.get("timing_window", 0)) >= 300)
    summary = (
        f"latency JointState->effort (ms): p50 {np.percentile(lat, 50):.2f}, "
        f"p99 {np.percentile(lat, 99):.2f}; node compute (us): p50 {float(control['compute_us.p50']):.0f}, "
        f"p99 {float(control['compute_us.p99']):.0f} (of which Controller.step p50 "
        f"{float(control['step_us.p50']):.0f})"
    )
    print(summary)
    record_property("id_node_timing", summary)
    round_trip_ms = float(np.percentile(lat, 50))
    compute_ms, step_ms = float(control["compute_us.p50"]) * 1e-3, float(control["step_us.p50"]) * 1e-3
    assert 0.0 < step_ms <= compute_ms <= round_trip_ms, summary  # each is part of the next
    # bounds ~5x over the shared 2-core machine's values under load (bench_nodes: compute p50 0.5-1.2 ms,
    # round trip p50 1-4 ms)
    assert compute_ms < 5.0 and round_trip_ms < 20.0, summary
