"""marker_node's geometry (coop_dynamics.control.markers) against closed forms, and its messages (msg_adapters.markers).

* the grasp frames drawn from the object's pose are the arms' end-effector frames by forward kinematics at the
  configs' closed start poses (every shipped config);
* a hand-made grasp: the end effector at p_C - R_C R_g^T g;
* the inertia-equivalent box of every shipped object is its box (a_x^2 = 6 (I_y + I_z - I_x) / m);
* the wrench arrows start at C and end at C + scale * (force | torque); a non-finite wrench draws none.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from core_fixtures import REPO_ROOT

from coop_dynamics.control.markers import MARKER_PARAMETERS, box_size, grasp_frames, pose_from_first_arm, scene
from coop_dynamics.model.config import load_system
from coop_dynamics.model.kinematics import arm_frames, object_pose
from coop_dynamics.model.rotations import axis_angle_matrix, quaternion_to_matrix

CONFIG_DIR = REPO_ROOT / "config"

CONFIGS = ("paper", "spatial_box", "three_arm_planar", "urdf_two_arms", "two_pandas", "two_ur5")


def _system(name):
    path = CONFIG_DIR / f"{name}.yaml"
    try:
        return load_system(str(path))
    except Exception as exc:  # noqa: BLE001 - a config whose URDFs are not installed here
        pytest.skip(f"{name}: {exc}")


@pytest.mark.parametrize("name", CONFIGS)
def test_grasp_frames_are_the_end_effectors_by_forward_kinematics(name):
    system = _system(name)
    q = system.initial_positions
    p_c, r_c = object_pose(system, q)
    for arm, sl, (p_e, r_e) in zip(system.arms, system.arm_slices, grasp_frames(system, p_c, r_c)):
        f = arm_frames(arm, q[sl])
        # arm 1 defines the pose (exact); the others close the loop to the config's tolerance
        assert np.allclose(p_e, f.ee_position, atol=1e-6), (name, arm.name, p_e, f.ee_position)
        assert np.allclose(r_e, f.ee_rotation, atol=1e-6), (name, arm.name)


def test_a_hand_made_grasp():
    system = _system("paper")
    g = np.array([0.2, 0.0, 0.0])
    arm = dataclasses.replace(system.arms[0], grasp_position=g, grasp_rotation=np.eye(3))
    system = dataclasses.replace(system, arms=(arm,))
    p_c, r_c = np.array([1.0, 2.0, 0.5]), axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.array(math.pi / 2))
    [(p_e, r_e)] = grasp_frames(system, p_c, r_c)
    assert np.allclose(p_e, [1.0, 1.8, 0.5]) and np.allclose(r_e, r_c)  # R_z(90 deg) (0.2, 0, 0) = (0, 0.2, 0)


@pytest.mark.parametrize("name", CONFIGS)
def test_the_pose_from_arm_1_is_the_object_pose(name):
    """source joint_states: arm 1's joint angles alone give the object's pose (model.kinematics.object_pose)."""
    system = _system(name)
    rng = np.random.default_rng(3)
    q = system.initial_positions + 0.1 * rng.standard_normal(system.dof)
    p, r = pose_from_first_arm(system, q[system.arm_slices[0]])
    p_ref, r_ref = object_pose(system, q)
    assert np.allclose(p, p_ref, atol=1e-12) and np.allclose(r, r_ref, atol=1e-12)


@pytest.mark.parametrize("name", CONFIGS)
def test_the_inertia_equivalent_box_is_the_objects_box(name):
    system = _system(name)
    assert np.allclose(box_size(system), system.obj.box)
    without = dataclasses.replace(system, obj=dataclasses.replace(system.obj, box=None))
    assert np.allclose(box_size(without), system.obj.box, rtol=1e-9), (name, box_size(without), system.obj.box)


def test_the_scene_of_one_frame():
    system = _system("paper")
    p_c = np.array([0.3, 0.9, 0.0])
    r_c = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.array(0.3))
    wrench = np.array([10.0, -20.0, 0.0, 0.0, 0.0, 4.0])
    shapes = {(s.ns, s.id): s for s in scene(system, p_c, r_c, wrench, force_scale=0.01, torque_scale=0.05)}
    assert set(shapes) == {
        ("object", 0),
        ("grasps", 0),
        ("grasps", 1),
        ("grasps", 2),
        ("internal_wrench", 0),
        ("internal_wrench", 1),
    }
    box = shapes["object", 0]
    assert box.kind == "cube" and np.allclose(box.position, p_c) and np.allclose(box.scale, system.obj.box)
    assert np.allclose(quaternion_to_matrix(box.quaternion), r_c)
    for k, (p_e, r_e) in enumerate(grasp_frames(system, p_c, r_c)):
        assert shapes["grasps", k].kind == "sphere" and np.allclose(shapes["grasps", k].position, p_e)
        assert np.allclose(quaternion_to_matrix(shapes["grasps", k].quaternion), r_e)
    levers = shapes["grasps", 2]
    assert levers.kind == "line_list" and len(levers.points) == 4 and np.allclose(levers.points[0], p_c)
    force, torque = shapes["internal_wrench", 0], shapes["internal_wrench", 1]
    assert force.kind == torque.kind == "arrow"
    assert np.allclose(force.points[0], p_c) and np.allclose(force.points[1], p_c + [0.1, -0.2, 0.0])
    assert np.allclose(torque.points[1], p_c + [0.0, 0.0, 0.2])
    assert not [s for s in scene(system, p_c, r_c, np.full(6, np.nan)) if s.ns == "internal_wrench"]
    assert not [s for s in scene(system, p_c, r_c) if s.ns == "internal_wrench"]


def test_marker_messages():
    pytest.importorskip("visualization_msgs")
    from visualization_msgs.msg import Marker

    from msg_adapters import marker_array, transform_msg

    system = _system("paper")
    shapes = scene(system, np.zeros(3), np.eye(3), np.ones(6))
    msg = marker_array(shapes, "world", 2.5)
    assert [m.type for m in msg.markers] == [
        Marker.CUBE,
        Marker.SPHERE,
        Marker.SPHERE,
        Marker.LINE_LIST,
        Marker.ARROW,
        Marker.ARROW,
    ]
    assert all(
        m.header.frame_id == "world"
        and m.header.stamp.sec == 2
        and m.header.stamp.nanosec == 500_000_000
        and m.action == Marker.ADD
        for m in msg.markers
    )
    cube = msg.markers[0]
    assert (cube.scale.x, cube.scale.y, cube.scale.z) == pytest.approx(system.obj.box)
    assert cube.pose.orientation.w == pytest.approx(1.0) and 0 < cube.color.a <= 1
    arrow = msg.markers[4]
    assert [(p.x, p.y, p.z) for p in arrow.points] == [(0.0, 0.0, 0.0), pytest.approx((0.01, 0.01, 0.01))]
    bad = dataclasses.replace(shapes[0], kind="torus")
    with pytest.raises(ValueError, match="torus"):
        marker_array([bad])
    t = transform_msg([1, 2, 3], [0, 0, 0, 1], "world", "object", 1.0)
    assert (t.header.frame_id, t.child_frame_id, t.transform.translation.y, t.transform.rotation.w) == (
        "world",
        "object",
        2.0,
        1.0,
    )


def test_the_parameter_table():
    assert set(MARKER_PARAMETERS) == {
        "config",
        "rate",
        "source",
        "state_topic",
        "joint_states_topic",
        "world_frame",
        "wrench_topic",
        "markers_topic",
        "force_scale",
        "torque_scale",
        "publish_tf",
    }
    assert MARKER_PARAMETERS["rate"].default == 10.0 and MARKER_PARAMETERS["rate"].range.maximum == 100.0
    assert all(p.description for p in MARKER_PARAMETERS.values())
