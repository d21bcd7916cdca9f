"""plant_node as a process: lockstep states bit-identical to the core Integrator, the clock,
the object state, command validation, saturation, divergence and the ``duration`` exit.

Every test starts the INSTALLED ``plant_node`` through the harness (own process group, this
process's ROS domain, localhost discovery) and plays the controller from an rclpy node in this
process. The oracle is :class:`coop_dynamics.dynamics.simulation.Integrator` stepped in this process with
the same torques: Float64 fields carry the numbers exactly and the code path is the same, so the
joint states must be bit-identical.
"""

from __future__ import annotations

import launch_utils
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from coop_dynamics.control.controller import object_state  # noqa: E402
from coop_dynamics.dynamics.closed_chain import chain_terms  # noqa: E402
from coop_dynamics.dynamics.simulation import Integrator  # noqa: E402
from coop_dynamics.load.envelope import torque_envelope  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.kinematics import object_pose  # noqa: E402
from coop_dynamics.model.rotations import quaternion_to_matrix  # noqa: E402
from msg_adapters import odometry_from_msg, status_values  # noqa: E402

pytestmark = pytest.mark.ros

TIMEOUT = 15.0
DT = 1e-3
DT_NS = 1_000_000


@pytest.fixture(scope="module")
def system(paper):
    return load_system(str(paper))


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class PlantClient:
    """Subscriptions to everything the plant publishes and a publisher per arm's commands."""

    def __init__(self, ros_node, system, proc) -> None:
        self.ros, self.system, self.proc = ros_node, system, proc
        self.arms = [a.name for a in system.arms]
        self.joint_states = {a: {} for a in self.arms}  # arm -> {stamp_ns: [msgs]}
        self.subs = []
        for a in self.arms:
            self.subs.append(
                ros_node.create_subscription(JointState, f"/{a}/joint_states", lambda m, a=a: self._on_js(a, m), 10)
            )
        self.objects, sub = ros_node.collect(Odometry, "/object/state")
        self.subs.append(sub)
        self.clocks, sub = ros_node.collect(Clock, "/clock")
        self.subs.append(sub)
        self.diagnostics, sub = ros_node.collect(DiagnosticArray, "/diagnostics")
        self.subs.append(sub)
        self.pubs = [ros_node.create_publisher(Float64MultiArray, f"/{a}/effort_commands", 10) for a in self.arms]

    def _on_js(self, arm, msg) -> None:
        self.joint_states[arm].setdefault(stamp_ns(msg), []).append(msg)

    def wait_connected(self) -> None:
        for sub in self.subs:
            assert self.ros.wait_for_publisher(sub, timeout=TIMEOUT), self.proc.describe()
        for pub in self.pubs:
            assert self.ros.wait_for_subscriber(pub, timeout=TIMEOUT), self.proc.describe()

    def complete(self, t_ns: int) -> bool:
        return all(t_ns in self.joint_states[a] for a in self.arms)

    def wait_state(self, t_ns: int, timeout: float = TIMEOUT) -> None:
        assert self.ros.wait_for(lambda: self.complete(t_ns), timeout=timeout), (
            f"no complete state at {t_ns} ns\n" + self.proc.describe()
        )

    def command(self, tau: np.ndarray) -> None:
        for pub, sl in zip(self.pubs, self.system.arm_slices):
            pub.publish(Float64MultiArray(data=[float(x) for x in tau[sl]]))

    def state(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, effort) of the first message of each arm stamped ``t_ns``, config order."""
        q, dq, eff = [], [], []
        for arm, a in zip(self.arms, self.system.arms):
            msg = self.joint_states[arm][t_ns][0]
            assert list(msg.name) == list(a.joint_names)
            q.append(np.array(msg.position))
            dq.append(np.array(msg.velocity))
            eff.append(np.array(msg.effort))
        return np.concatenate(q), np.concatenate(dq), np.concatenate(eff)

    def run_lockstep(self, torques: np.ndarray, steps: int) -> None:
        """Answer states 0..steps-1 once each with ``torques``, wait for state ``steps``."""
        for k in range(steps):
            self.wait_state(k * DT_NS)
            self.command(torques)
        self.wait_state(steps * DT_NS)

    def last_diagnostic(self) -> dict[str, str] | None:
        for arr in reversed(self.diagnostics):
            for st in arr.status:
                if st.name == "/plant_node: simulation":
                    return status_values(st)
        return None


def start_plant(start_node, paper, **parameters):
    params = {"config": str(paper), "lockstep": True, "diagnostics_period": 0.1, **parameters}
    return start_node("plant_node", parameters=params)


def test_lockstep_states_are_bit_identical_to_the_integrator(start_node, ros_node, paper, system):
    proc = start_plant(start_node, paper)
    plant = PlantClient(ros_node, system, proc)
    plant.wait_connected()
    tau = np.array([0.3, -0.05, 0.01, -0.12, 0.02, 0.0])
    steps = 25
    plant.run_lockstep(tau, steps)
    proc.assert_running()

    integ = Integrator(system, system.initial_positions, system.initial_velocities, DT)
    for k in range(steps + 1):
        q, dq, eff = plant.state(k * DT_NS)
        assert np.array_equal(q, integ.q), (k, q - integ.q)
        assert np.array_equal(dq, integ.dq), (k, dq - integ.dq)
        assert np.array_equal(eff, tau if k else np.zeros(system.dof)), (k, eff)
        integ.step(tau)
    # lockstep: nothing beyond the last answered state, each later state published once
    assert max(plant.joint_states["arm1"]) == steps * DT_NS
    assert all(len(plant.joint_states["arm1"][k * DT_NS]) == 1 for k in range(1, steps + 1))

    # /clock: dt per step, exactly (state 0 may have been published more than once)
    assert ros_node.wait_for(lambda: any(stamp_ns_clock(c) == steps * DT_NS for c in plant.clocks), TIMEOUT)
    clocks = sorted({stamp_ns_clock(c) for c in plant.clocks})
    assert clocks == [k * DT_NS for k in range(steps + 1)]
    assert [stamp_ns_clock(c) for c in plant.clocks if stamp_ns_clock(c)] == clocks[1:]

    # /object/state: the pose is object_pose of the published joint angles, twist at C
    assert ros_node.wait_for(lambda: any(stamp_ns(o) == steps * DT_NS for o in plant.objects), TIMEOUT)
    by_stamp = {stamp_ns(o): o for o in plant.objects}
    assert sorted(by_stamp) == clocks
    for k in (0, 1, steps // 2, steps):
        msg = by_stamp[k * DT_NS]
        assert msg.header.frame_id == "world" and msg.child_frame_id == "object"
        q, dq, _ = plant.state(k * DT_NS)
        p_ref, r_ref = object_pose(system, q)
        obj = odometry_from_msg(msg)
        # (the planar plant computes it in the compiled kernel: equal to rounding, not bitwise)
        np.testing.assert_allclose(obj.position, p_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(quaternion_to_matrix(obj.quaternion), r_ref, rtol=0, atol=1e-12)
        expected = object_state(system, chain_terms(system, q, dq))
        np.testing.assert_allclose(
            np.concatenate([obj.linear_velocity, obj.angular_velocity]), expected.velocity, rtol=0, atol=1e-12
        )

    # /diagnostics: the loop stays closed, the energy balance holds, rates are reported
    assert ros_node.wait_for(lambda: (plant.last_diagnostic() or {}).get("steps") == str(steps), TIMEOUT)
    diag = plant.last_diagnostic()
    assert float(diag["loop_closure_error"]) < 1e-9
    assert abs(float(diag["energy_balance_error_J"])) < 1e-6
    assert diag["mode"] == "lockstep"
    for key in ("kinetic_energy_J", "step_time_mean_ms", "real_time_factor"):
        assert key in diag
    proc.assert_running()


def test_a_lost_answer_to_state_0_is_recovered(start_node, ros_node, paper, system):
    """wait_for_subscribers: state 0 goes out once the controller subscribes, but its first answer can still be
    lost (its command publisher not yet matched to the plant: seen once in CI, the team froze in state 0). With no
    answer within command_timeout the plant sends state 0 again (counted, WARN logged), the answer to that one
    steps it, and the run goes on in lockstep, bit-identical to the Integrator."""
    proc = start_plant(start_node, paper, wait_for_subscribers=1, command_timeout=0.3, diagnostics_period=0.1)
    plant = PlantClient.__new__(PlantClient)  # subscriptions first, the command publishers only after state 0
    plant.ros, plant.system, plant.proc = ros_node, system, proc
    plant.arms = [a.name for a in system.arms]
    plant.joint_states = {a: {} for a in plant.arms}
    plant.subs = [
        ros_node.create_subscription(JointState, f"/{a}/joint_states", lambda m, a=a: plant._on_js(a, m), 10)
        for a in plant.arms
    ]
    plant.diagnostics, sub = ros_node.collect(DiagnosticArray, "/diagnostics")
    plant.objects, _ = ros_node.collect(Odometry, "/object/state")  # (what the plant waits for: every topic)
    plant.clocks, _ = ros_node.collect(Clock, "/clock")
    plant.wait_state(0)
    # no answer to state 0 reaches the plant (as when the controller's publisher was not matched yet)
    plant.pubs = [ros_node.create_publisher(Float64MultiArray, f"/{a}/effort_commands", 10) for a in plant.arms]
    for pub in plant.pubs:
        assert ros_node.wait_for_subscriber(pub, timeout=TIMEOUT), proc.describe()
    assert ros_node.wait_for(lambda: len(plant.joint_states["arm1"][0]) >= 2, TIMEOUT), proc.describe()
    assert DT_NS not in plant.joint_states["arm1"]  # nothing moved meanwhile
    tau = np.array([0.3, -0.05, 0.01, -0.12, 0.02, 0.0])
    plant.command(tau)  # the answer to state 0, sent again
    plant.wait_state(DT_NS)
    plant.run_lockstep(tau, 5)
    integ = Integrator(system, system.initial_positions, system.initial_velocities, DT)
    for k in range(6):
        assert np.array_equal(plant.state(k * DT_NS)[0], integ.q), k
        integ.step(tau)
    assert ros_node.wait_for(lambda: int((plant.last_diagnostic() or {}).get("state0_republished", 0)) >= 1, TIMEOUT), (
        plant.last_diagnostic()
    )
    assert "publishing state 0 again" in proc.stderr() + proc.stdout()
    proc.assert_running()


def stamp_ns_clock(msg) -> int:
    return msg.clock.sec * 1_000_000_000 + msg.clock.nanosec


def test_bad_commands_are_rejected_counted_and_the_plant_keeps_running(start_node, ros_node, paper, system):
    proc = start_plant(start_node, paper)
    plant = PlantClient(ros_node, system, proc)
    plant.wait_connected()
    plant.wait_state(0)
    plant.pubs[0].publish(Float64MultiArray(data=[0.1, 0.2]))  # wrong length
    plant.pubs[1].publish(Float64MultiArray(data=[0.1, float("nan"), 0.0]))  # NaN

    def counted():
        d = plant.last_diagnostic() or {}
        return d.get("rejected_commands.arm1") == "1" and d.get("rejected_commands.arm2") == "1"

    assert ros_node.wait_for(counted, TIMEOUT), proc.describe()
    proc.assert_running()
    assert max(plant.joint_states["arm1"]) == 0  # a rejected command is no command: no step
    assert "rejected effort command for arm1" in proc.stderr()

    tau = np.array([0.2, 0.0, -0.01, 0.05, 0.0, 0.0])
    plant.command(tau)
    plant.wait_state(DT_NS)
    integ = Integrator(system, system.initial_positions, system.initial_velocities, DT)
    integ.step(tau)
    q, dq, eff = plant.state(DT_NS)
    assert np.array_equal(q, integ.q) and np.array_equal(dq, integ.dq) and np.array_equal(eff, tau)
    # a bad command for one arm after a good one: the good one is held, no step until arm 2 speaks
    plant.pubs[0].publish(Float64MultiArray(data=[0.2, 0.0, -0.01]))
    plant.pubs[1].publish(Float64MultiArray(data=[float("inf"), 0.0, 0.0]))
    assert ros_node.wait_for(lambda: (plant.last_diagnostic() or {}).get("rejected_commands.arm2") == "2", TIMEOUT), (
        proc.describe()
    )
    assert max(plant.joint_states["arm1"]) == DT_NS
    plant.pubs[1].publish(Float64MultiArray(data=[0.05, 0.0, 0.0]))
    plant.wait_state(2 * DT_NS)
    integ.step(tau)
    q, dq, _ = plant.state(2 * DT_NS)
    assert np.array_equal(q, integ.q) and np.array_equal(dq, integ.dq)
    proc.assert_running()


def test_saturation_clips_to_the_motor_envelope(start_node, ros_node, paper, system):
    proc = start_plant(start_node, paper, saturate=True)
    plant = PlantClient(ros_node, system, proc)
    plant.wait_connected()
    tau = np.array([5.0, -5.0, 0.5, -5.0, 5.0, -0.5])  # beyond the 0.55 / 0.96 N m stall torques
    steps = 4
    plant.run_lockstep(tau, steps)
    integ = Integrator(system, system.initial_positions, system.initial_velocities, DT)
    for k in range(1, steps + 1):
        lo, hi = torque_envelope(system, integ.dq)
        applied = np.clip(tau, lo, hi)
        integ.step(applied)
        q, dq, eff = plant.state(k * DT_NS)
        assert np.array_equal(eff, applied), (k, eff, applied)
        assert np.array_equal(q, integ.q) and np.array_equal(dq, integ.dq)
    assert ros_node.wait_for(
        lambda: int((plant.last_diagnostic() or {}).get("saturated_steps", 0)) == steps, TIMEOUT
    ), proc.describe()


def test_divergence_stops_the_run_and_publishes_nothing_invalid(start_node, ros_node, paper, system):
    # a tiny max_joint_speed makes an ordinary command "diverge" after a few steps
    proc = start_plant(start_node, paper, max_joint_speed=0.002, duration=1.0)
    plant = PlantClient(ros_node, system, proc)
    plant.wait_connected()
    tau = np.array([0.5, -0.02, 0.0, -0.1, 0.0, 0.0])
    k = 0
    while proc.is_running() and k < 200:
        if not ros_node.wait_for(lambda: plant.complete(k * DT_NS) or not proc.is_running(), TIMEOUT):
            break
        if not plant.complete(k * DT_NS):
            break
        plant.command(tau)
        k += 1
    assert launch_utils.wait_for(lambda: not proc.is_running(), TIMEOUT), proc.describe()
    assert proc.returncode == 1, proc.describe()
    assert "simulation stopped" in proc.stderr(), proc.describe()
    assert 3 <= k < 200
    for t_ns in plant.joint_states["arm1"]:
        _, dq, _ = plant.state(t_ns)
        assert np.max(np.abs(dq)) <= 0.002
    errors = [st for arr in plant.diagnostics for st in arr.status if st.level == b"\x02"]
    assert errors and "diverged" in errors[-1].message


def test_duration_makes_it_exit_0(start_node, ros_node, paper, system):
    proc = start_plant(start_node, paper, lockstep=False, rate_factor=0.0, duration=0.01)
    assert launch_utils.wait_for(lambda: not proc.is_running(), 60), proc.describe()
    assert proc.returncode == 0, proc.describe()
    assert "reached t = 0.01 s after 10 steps" in proc.stderr(), proc.describe()


def test_bad_parameter_is_one_clear_line(start_node, paper):
    proc = start_node("plant_node", parameters={"config": str(paper), "initial_positions": [0.1, 0.2]})
    assert launch_utils.wait_for(lambda: not proc.is_running(), 30), proc.describe()
    assert proc.returncode == 2, proc.describe()
    last = proc.stderr().strip().splitlines()[-1]
    assert "initial_positions" in last and "Traceback" not in proc.stderr(), proc.describe()
