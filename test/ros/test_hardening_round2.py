"""Hardening round 2 (issue 14), each node its own installed process: no input freezes control,
every out-of-envelope or stale command is said, the plant stops safely.

* one joint state stamped far in the future (2038, or an hour ahead) is refused by itself and the
  valid stream after it is answered; a streak of stamp refusals puts ``inputs`` at ERROR;
* a torque beyond max_torque_ratio x stall is never published;
* a reference beyond 20,000 points is refused while control keeps answering; an out-of-plane
  setpoint on the planar system is refused; a trajectory without twists gets them from its poses
  (its capacity is that of the same trajectory with twists, not "unbounded");
* plant_node: commands that stop are braked (free-running) or reported by arm (lockstep).
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_hardening_id_node import Stamps, count, raw_js, start_id_node  # noqa: F401 (a fixture)
from test_hardening_plant_recorder import Plant
from test_id_node import consistent_rates, oracle, trajectory_reference

from coop_dynamics.model.kinematics import object_pose  # noqa: E402
from coop_dynamics.model.rotations import matrix_to_quaternion  # noqa: E402
from msg_adapters import ObjectReference, reference_msg  # noqa: E402

TIMEOUT = 15.0


def test_a_future_stamp_is_refused_and_control_goes_on(start_id_node, system, defaults):  # noqa: F811
    node = start_id_node(on_invalid_input="stop", input_timeout=5.0)  # no arm goes stale meanwhile
    q = system.initial_positions
    dq = consistent_rates(system, seed=2)
    p0, r0 = object_pose(system, q)
    expected = oracle(system, defaults).step(q, dq, p0, r0, np.zeros(6), np.zeros(6)).result.tau
    stamp = Stamps(1.0)
    arm1 = list(system.arms[0].joint_names)
    before = node.command_counts()
    node.publish_set(q, dq, stamp())
    np.testing.assert_allclose(node.wait_commands(before), expected, rtol=0, atol=1e-9)
    node.js_pubs[0].publish(raw_js(arm1, q[:3], dq[:3], 2147483647.0))  # 2038: beyond the node's clock
    node.js_pubs[0].publish(raw_js(arm1, q[:3], dq[:3], stamp.t + 3600.0))  # an hour ahead of the stream
    for _ in range(20):  # the valid stream: every set answered, exactly as before
        before = node.command_counts()
        node.publish_set(q, dq, stamp())
        np.testing.assert_allclose(node.wait_commands(before), expected, rtol=0, atol=1e-9)
        assert node.command_counts() == [n + 1 for n in before]
    inputs = node.status("inputs", lambda v: count(v, "rejected.joint_state.header.stamp") == 2)
    assert inputs["_level"] == 0, inputs  # OK: two refusals are not a streak, and no arm is stale
    err = node.proc.stderr()
    assert "in the future" in err or "jumped ahead" in err, node.proc.describe()


def test_a_streak_of_stamp_refusals_is_an_error_until_the_stream_is_valid_again(start_id_node, system):  # noqa: F811
    node = start_id_node(on_invalid_input="stop", input_timeout=5.0)
    q = system.initial_positions
    dq = consistent_rates(system, seed=3)
    arm1 = list(system.arms[0].joint_names)
    before = node.command_counts()
    node.publish_set(q, dq, 100.0)
    node.wait_commands(before)
    for k in range(12):  # a clock that went back 50 s
        node.js_pubs[0].publish(raw_js(arm1, q[:3], dq[:3], 50.0 + 0.001 * k))
    inputs = node.status("inputs", lambda v: count(v, "arm1.stamp_refusals_in_a_row") >= 12)
    assert inputs["_level"] == 2 and "refused in a row" in inputs["_message"], inputs
    before = node.command_counts()
    node.publish_set(q, dq, 100.001)  # valid again
    node.wait_commands(before)
    inputs = node.status("inputs", lambda v: count(v, "arm1.stamp_refusals_in_a_row") == 0)
    assert inputs["_level"] != 2, inputs


def test_a_non_physical_torque_is_never_published(start_id_node, system):  # noqa: F811
    """kp 1e7 on a 1 cm error asks ~1e5 m/s^2 of the object: thousands of times the stall torques.
    envelope_policy report would publish it as computed; max_torque_ratio refuses it."""
    node = start_id_node(on_invalid_input="stop", kp=1e7, kd=0.0)
    q = system.initial_positions
    p0, r0 = object_pose(system, q)
    node.publish_reference(ObjectReference.setpoint(p0 + np.array([0.01, 0.0, 0.0]), matrix_to_quaternion(r0)))
    node.status("reference", lambda v: v.get("accepted") == "setpoint", timeout=30.0)
    dq = np.zeros(system.dof)
    node.publish_set(q, dq, 1.0)
    node.status("inputs", lambda v: count(v, "rejected.non_physical_torque") == 1)
    assert node.set_parameter("kp", 1.0).successful
    before = node.command_counts()
    node.publish_set(q, dq, 1.001)
    tau = node.wait_commands(before)
    assert node.command_counts() == [1, 1], "the refused set published nothing (counted, not waited for)"
    assert np.all(np.abs(tau) <= 100.0 * system.stall_torques)


def test_large_and_out_of_plane_references_are_refused_while_control_answers(start_id_node, system):  # noqa: F811
    node = start_id_node(input_timeout=5.0)
    q = system.initial_positions
    dq = consistent_rates(system, seed=4)
    long_ref = trajectory_reference(system, duration=25.0, dt=0.001)  # 25,001 points
    node.publish_reference(long_ref)
    stamp = Stamps(1.0)
    for _ in range(200):  # control answers every set meanwhile
        before = node.command_counts()
        node.publish_set(q, dq, stamp())
        node.wait_commands(before)
        assert node.command_counts() == [n + 1 for n in before]
    node.status("reference", lambda v: count(v, "rejected.reference.points") == 1, timeout=30.0)
    p0, r0 = object_pose(system, q)
    node.publish_reference(ObjectReference.setpoint(p0 + np.array([0.0, 0.0, 0.5]), matrix_to_quaternion(r0)))
    status = node.status("reference", lambda v: count(v, "rejected.reference.out_of_plane") == 1, timeout=30.0)
    assert status.get("accepted") == "none", status
    assert "moves in a plane" in node.proc.stderr(), node.proc.describe()


def test_a_trajectory_without_twists_gets_them_from_its_poses(start_id_node, system):  # noqa: F811
    """The same poses with and without twists and accelerations: the same capacity within the
    differencing error, never "feasible, unbounded" (what zeros gave)."""
    node = start_id_node()
    ref = trajectory_reference(system, duration=2.0, dt=0.01)
    node.publish_reference(ref, stamp=7.5)
    node.status("reference", lambda v: float(v.get("header_stamp_s", 0)) == 7.5, timeout=60.0)
    with_twists = json.loads(node.query_capacity().message)
    msg = reference_msg(ref, stamp=8.5)
    for point in msg.points:
        point.velocities, point.accelerations = [], []
    node.ref_pub.publish(msg)
    node.status("reference", lambda v: float(v.get("header_stamp_s", 0)) == 8.5, timeout=60.0)
    poses_only = json.loads(node.query_capacity().message)
    assert with_twists["feasible"] and poses_only["feasible"], (with_twists, poses_only)
    assert with_twists["capacity_kg"] is not None and poses_only["capacity_kg"] is not None, poses_only
    assert poses_only["capacity_kg"] == pytest.approx(with_twists["capacity_kg"], rel=0.03)


def test_free_running_plant_brakes_an_arm_whose_commands_stop(start_node, ros_node, paper):
    """Torques for 0.3 s, then nothing: after command_timeout the silent arms' motors are shorted
    (they brake), reported WARN by arm; holding the last torque (the old behaviour) kept speeding up."""
    proc = start_node(
        "plant_node", parameters={"config": str(paper), "command_timeout": 0.3, "diagnostics_period": 0.1}
    )
    plant = Plant(ros_node, proc)
    plant.wait_connected()
    tau = np.array([0.3, -0.2, 0.1, -0.3, 0.2, -0.1])
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        plant.pubs[0].publish(Float64MultiArray(data=tau[:3].tolist()))
        plant.pubs[1].publish(Float64MultiArray(data=tau[3:].tolist()))
        ros_node.wait_for(lambda: False, 0.02)  # pacing the publisher (nothing is asserted on it)

    def speed() -> float:
        return max(abs(v) for m in (plant.states["arm1"][-1], plant.states["arm2"][-1]) for v in m.velocity)

    def warned() -> dict | None:
        for arr in reversed(plant.diagnostics):
            for st in arr.status:
                if st.name == "/plant_node: simulation" and st.level == b"\x01" and "no command from" in st.message:
                    return {"message": st.message}
        return None

    assert ros_node.wait_for(lambda: warned() is not None, TIMEOUT), proc.describe()
    assert "arm1" in warned()["message"] and "brake" in warned()["message"]
    v_stop = speed()
    n = len(plant.states["arm1"])
    assert ros_node.wait_for(lambda: len(plant.states["arm1"]) > n + 1000, TIMEOUT)  # a further second
    assert v_stop > 0.05 and speed() < 0.9 * v_stop, (v_stop, speed())  # braking: ~3 s time constant
    assert "no command from" in proc.stderr()


def test_lockstep_plant_names_the_arm_it_waits_for(start_node, ros_node, paper):
    proc = start_node(
        "plant_node",
        parameters={"config": str(paper), "lockstep": True, "command_timeout": 0.3, "diagnostics_period": 0.1},
    )
    plant = Plant(ros_node, proc)
    plant.wait_connected()
    assert ros_node.wait_for(lambda: all(plant.states.values()), TIMEOUT), proc.describe()
    for _ in range(3):  # arm 1 only
        plant.pubs[0].publish(Float64MultiArray(data=[0.0, 0.0, 0.0]))

    def waiting() -> str | None:
        for arr in reversed(plant.diagnostics):
            for st in arr.status:
                if st.name == "/plant_node: simulation" and st.level == b"\x01" and "lockstep waits" in st.message:
                    return st.message
        return None

    assert ros_node.wait_for(lambda: waiting() is not None, TIMEOUT), proc.describe()
    missing = waiting().split("no command from ")[1].split(":")[0]
    assert "arm2" in missing and "arm1" not in missing, waiting()
