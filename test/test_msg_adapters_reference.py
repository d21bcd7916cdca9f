"""Tests of msg_adapters' object reference: MultiDOFJointTrajectory ⇄ ObjectReference (round trips, every
validation error) and its sampling (linear, slerp, clamping).

Needs the ROS message packages importable (rclpy wheels); starts no node.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Transform, Twist
from msg_fixtures import rot_z, roundtrip_cdr, yaw_of
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

import msg_adapters as ma
from msg_adapters import InvalidReference, ObjectReference


# ============================================================================ trajectory
def make_point(t, pos=(0.0, 0.0, 0.0), quat=(0.0, 0.0, 0.0, 1.0), vel=None, acc=None, n_tf=1):
    p = MultiDOFJointTrajectoryPoint()
    tfs = []
    for _ in range(n_tf):
        tf = Transform()
        tf.translation.x, tf.translation.y, tf.translation.z = map(float, pos)
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = map(float, quat)
        tfs.append(tf)
    p.transforms = tfs
    for attr, v in (("velocities", vel), ("accelerations", acc)):
        if v is not None:
            tw = Twist()
            tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z = map(float, v)
            setattr(p, attr, [tw])
    p.time_from_start = ma.to_duration_msg(t)
    return p


def make_traj(points, names=("object",), frame="world", stamp=(0, 0)) -> MultiDOFJointTrajectory:
    msg = MultiDOFJointTrajectory()
    msg.joint_names = list(names)
    msg.points = list(points)
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    return msg


@pytest.fixture
def ref3() -> ObjectReference:
    rng = np.random.default_rng(0)
    quat = np.array([rot_z(0.0), rot_z(math.pi / 2), [0.5, 0.5, 0.5, 0.5]])
    return ObjectReference(
        t=np.array([0.0, 0.5, 1.25]),
        position=rng.normal(size=(3, 3)),
        quaternion=quat,
        linear_velocity=rng.normal(size=(3, 3)),
        angular_velocity=rng.normal(size=(3, 3)),
        linear_acceleration=rng.normal(size=(3, 3)),
        angular_acceleration=rng.normal(size=(3, 3)),
        stamp=42.5,
        frame_id="table",
        joint_name="box",
    )


ARRAYS = (
    "t",
    "position",
    "quaternion",
    "linear_velocity",
    "angular_velocity",
    "linear_acceleration",
    "angular_acceleration",
)


def test_reference_round_trip_exact(ref3):
    msg = ma.reference_msg(ref3)
    assert msg.joint_names == ["box"] and msg.header.frame_id == "table"
    assert msg.header.stamp == Time(sec=42, nanosec=500_000_000)
    assert len(msg.points) == 3 and all(len(p.transforms) == 1 for p in msg.points)
    for m in (msg, roundtrip_cdr(msg)):
        back = ma.reference_from_msg(m)
        for name in ARRAYS:
            np.testing.assert_array_equal(getattr(back, name), getattr(ref3, name), err_msg=name)
        assert (back.stamp, back.frame_id, back.joint_name) == (42.5, "table", "box")


def test_reference_msg_overrides_and_time_rounding():
    ref = ObjectReference(np.array([0.0, 0.1 * 3]), np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))
    msg = ma.reference_msg(ref, frame_id="map", stamp=Time(sec=7, nanosec=0))
    assert msg.header.frame_id == "map" and msg.header.stamp.sec == 7
    assert msg.points[1].time_from_start == Duration(sec=0, nanosec=300_000_000)
    back = ma.reference_from_msg(msg)
    np.testing.assert_allclose(back.t, ref.t, rtol=0, atol=1e-9)  # nanosecond quantisation


def test_reference_from_msg_fields_and_absent_twists():
    msg = make_traj(
        [make_point(0.0, (1, 2, 3), rot_z(0.3)), make_point(2.0, (4, 5, 6), rot_z(0.6), vel=(1, 2, 3, 4, 5, 6))],
        names=("payload",),
        frame="odom",
        stamp=(10, 250_000_000),
    )
    ref = ma.reference_from_msg(msg)
    assert ref.joint_name == "payload" and ref.frame_id == "odom" and ref.stamp == 10.25
    np.testing.assert_array_equal(ref.t, [0.0, 2.0])
    np.testing.assert_array_equal(ref.position, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(ref.linear_velocity, [[0, 0, 0], [1, 2, 3]])
    np.testing.assert_array_equal(ref.angular_velocity, [[0, 0, 0], [4, 5, 6]])
    np.testing.assert_array_equal(ref.linear_acceleration, np.zeros((2, 3)))
    np.testing.assert_array_equal(ref.angular_acceleration, np.zeros((2, 3)))
    assert len(ref) == 2 and ref.duration == 2.0


def test_reference_near_unit_quaternion_normalised():
    q = np.array([0.0, 0.0, 0.0, 1.0005])
    ref = ma.reference_from_msg(make_traj([make_point(0.0, quat=q)]))
    np.testing.assert_allclose(ref.quaternion[0], [0, 0, 0, 1], rtol=0, atol=1e-15)
    ref = ObjectReference(np.zeros(1), np.zeros((1, 3)), [[0.0, 0.0, 0.9995, 0.0]])
    assert np.linalg.norm(ref.quaternion[0]) == pytest.approx(1.0, abs=1e-15)


def _bad_nanosec_point():
    p = make_point(1.0)
    p.time_from_start.nanosec = 1_000_000_000
    return p


@pytest.mark.parametrize(
    "msg, field, index",
    [
        (make_traj([make_point(0.0)], names=()), "joint_names", None),
        (make_traj([make_point(0.0)], names=("a", "b")), "joint_names", None),
        (make_traj([]), "points", None),
        (make_traj([make_point(0.0), make_point(1.0, n_tf=0)]), "points.transforms", 1),
        (make_traj([make_point(0.0), make_point(1.0, n_tf=2)]), "points.transforms", 1),
        (make_traj([make_point(0.0, pos=(0, math.nan, 0))]), "points.transforms.translation", 0),
        (make_traj([make_point(0.0), make_point(1.0, quat=(0, 0, math.inf, 1))]), "points.transforms.rotation", 1),
        (make_traj([make_point(0.0), make_point(1.0, quat=(0, 0, 0, 0))]), "points.transforms.rotation", 1),
        (make_traj([make_point(0.0, quat=(0, 0, 0, 1.0011))]), "points.transforms.rotation", 0),
        (make_traj([make_point(0.0, quat=(0, 0, 0, 0.998))]), "points.transforms.rotation", 0),
        (make_traj([make_point(0.0, vel=(0, 0, 0, 0, 0, math.nan))]), "points.velocities", 0),
        (make_traj([make_point(0.0), make_point(1, acc=(-math.inf, 0, 0, 0, 0, 0))]), "points.accelerations", 1),
        (make_traj([make_point(0.0), make_point(1.0), make_point(1.0)]), "points.time_from_start", 2),
        (make_traj([make_point(0.0), make_point(2.0), make_point(1.0)]), "points.time_from_start", 2),
        (make_traj([make_point(0.0), _bad_nanosec_point()]), "points.time_from_start", 1),
    ],
    ids=[
        "no-name",
        "two-names",
        "empty",
        "no-transform",
        "two-transforms",
        "nan-translation",
        "inf-rotation",
        "zero-quaternion",
        "norm-high",
        "norm-low",
        "nan-velocity",
        "inf-acceleration",
        "time-equal",
        "time-decreasing",
        "time-nanosec",
    ],
)
def test_reference_errors_name_field_and_point(msg, field, index):
    with pytest.raises(InvalidReference) as e:
        ma.reference_from_msg(msg)
    assert e.value.field == field
    assert e.value.index == index


def test_reference_two_twists_per_point_rejected():
    p = make_point(0.0, vel=(0,) * 6, acc=(0,) * 6)
    p.velocities = [Twist(), Twist()]
    with pytest.raises(InvalidReference) as e:
        ma.reference_from_msg(make_traj([p]))
    assert (e.value.field, e.value.index) == ("points.velocities", 0)
    p = make_point(0.0)
    p.accelerations = [Twist(), Twist()]
    with pytest.raises(InvalidReference) as e:
        ma.reference_from_msg(make_traj([p]))
    assert e.value.field == "points.accelerations"
    msg = make_traj([make_point(0.0)])
    msg.header.stamp.nanosec = 1_000_000_000
    with pytest.raises(InvalidReference) as e:
        ma.reference_from_msg(msg)
    assert e.value.field == "header.stamp"


def test_object_reference_constructor_validation():
    z3, quat = np.zeros((2, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
    with pytest.raises(InvalidReference) as e:
        ObjectReference(np.array([0.0, 1.0]), np.zeros((3, 3)), quat)
    assert e.value.field == "position"
    with pytest.raises(InvalidReference) as e:
        ObjectReference(np.array([1.0, 1.0]), z3, quat)
    assert (e.value.field, e.value.index) == ("t", 1)
    with pytest.raises(InvalidReference) as e:
        ObjectReference(np.array([]), np.zeros((0, 3)), np.zeros((0, 4)))
    assert e.value.field == "t"
    with pytest.raises(InvalidReference) as e:
        ObjectReference(np.array([0.0, 1.0]), z3, [[0, 0, 0, 1], [0, 0, 0, 2]])
    assert (e.value.field, e.value.index) == ("quaternion", 1)
    with pytest.raises(InvalidReference) as e:
        ObjectReference(np.array([0.0, 1.0]), z3, quat, angular_acceleration=[[0, 0, 0], [0, math.nan, 0]])
    assert (e.value.field, e.value.index) == ("angular_acceleration", 1)
    with pytest.raises(InvalidReference) as e:
        ObjectReference(np.array([0.0, math.inf]), z3, quat)
    assert e.value.field == "t"
    # inputs are copied and the stored arrays are read-only
    pos = np.zeros((2, 3))
    ref = ObjectReference(np.array([0.0, 1.0]), pos, quat)
    pos[0, 0] = 5.0
    assert ref.position[0, 0] == 0.0
    with pytest.raises(ValueError):
        ref.position[0, 0] = 1.0


# ---------------------------------------------------------------- sampling
def test_sample_slerp_midpoint_of_90_degree_rotation_is_45_degrees():
    ref = ObjectReference(np.array([0.0, 1.0]), np.zeros((2, 3)), [rot_z(0.0), rot_z(math.pi / 2)])
    mid = ref.sample(0.5)
    np.testing.assert_allclose(mid.quaternion, rot_z(math.pi / 4), rtol=0, atol=1e-15)
    assert math.degrees(yaw_of(mid.quaternion)) == pytest.approx(45.0, abs=1e-12)
    assert math.degrees(yaw_of(ref.sample(0.25).quaternion)) == pytest.approx(22.5, abs=1e-12)
    # constant angular rate (slerp, not nlerp): 10 % of the time is 9 degrees
    assert math.degrees(yaw_of(ref.sample(0.1).quaternion)) == pytest.approx(9.0, abs=1e-12)
    assert np.linalg.norm(ref.sample(0.37).quaternion) == pytest.approx(1.0, abs=1e-15)


def test_sample_slerp_takes_the_short_way_and_general_axis():
    # q1 = -rot_z(90°) is the same rotation; the midpoint must still be 45° (not 135°)
    ref = ObjectReference(np.array([0.0, 2.0]), np.zeros((2, 3)), [rot_z(0.0), -np.array(rot_z(math.pi / 2))])
    mid = ref.sample(1.0).quaternion
    assert abs(yaw_of(mid if mid[3] > 0 else -mid)) == pytest.approx(math.pi / 4, abs=1e-12)
    # 120° about (1, 1, 1)/√3: a third of the way is 40° about the same axis
    axis = np.ones(3) / math.sqrt(3)
    q_end = np.r_[axis * math.sin(math.radians(60)), math.cos(math.radians(60))]
    ref = ObjectReference(np.array([0.0, 3.0]), np.zeros((2, 3)), [[0, 0, 0, 1.0], q_end])
    q = ref.sample(1.0).quaternion
    np.testing.assert_allclose(
        q, np.r_[axis * math.sin(math.radians(20)), math.cos(math.radians(20))], rtol=0, atol=1e-14
    )


def test_sample_linear_interpolation_of_vectors(ref3):
    s = ref3.sample(0.875)  # halfway between t=0.5 and t=1.25
    for name in ("position", "linear_velocity", "angular_velocity", "linear_acceleration", "angular_acceleration"):
        expected = 0.5 * (getattr(ref3, name)[1] + getattr(ref3, name)[2])
        np.testing.assert_allclose(getattr(s, name), expected, rtol=0, atol=1e-15, err_msg=name)
    s = ref3.sample(0.1)  # a fifth of the first segment
    np.testing.assert_allclose(s.position, 0.8 * ref3.position[0] + 0.2 * ref3.position[1], atol=1e-15)
    assert math.degrees(yaw_of(s.quaternion)) == pytest.approx(18.0, abs=1e-12)
    assert s.t == 0.1


def test_sample_hits_knots_and_clamps_to_the_ends(ref3):
    def vec(k):
        return np.concatenate(
            [
                getattr(ref3, n)[k]
                for n in (
                    "position",
                    "quaternion",
                    "linear_velocity",
                    "angular_velocity",
                    "linear_acceleration",
                    "angular_acceleration",
                )
            ]
        )

    for t, k in ((-5.0, 0), (0.0, 0), (1.25, 2), (1e9, 2), (-math.inf, 0), (math.inf, 2)):
        np.testing.assert_array_equal(ref3.sample(t).vector, vec(k), err_msg=str(t))
    np.testing.assert_allclose(ref3.sample(0.5).vector, vec(1), rtol=0, atol=1e-15)
    # the returned arrays are fresh: changing one does not change the reference
    s = ref3.sample(10.0)
    s.position[:] = 99.0
    assert ref3.sample(10.0).position[0] != 99.0


def test_single_point_reference_is_a_constant_setpoint():
    ref = ObjectReference.setpoint([1.0, 2.0, 3.0], rot_z(0.5), linear_velocity=[0.1, 0, 0], frame_id="w")
    assert len(ref) == 1 and ref.duration == 0.0 and ref.frame_id == "w"
    for t in (-1.0, 0.0, 0.3, 1e6):
        s = ref.sample(t)
        np.testing.assert_array_equal(s.position, [1, 2, 3])
        np.testing.assert_array_equal(s.quaternion, rot_z(0.5))
        np.testing.assert_array_equal(s.linear_velocity, [0.1, 0, 0])
        np.testing.assert_array_equal(s.angular_acceleration, [0, 0, 0])
    many = ref.sample(np.array([-1.0, 0.0, 5.0]))
    np.testing.assert_array_equal(many.position, np.tile([1.0, 2.0, 3.0], (3, 1)))
    msg = ma.reference_msg(ref)
    assert len(msg.points) == 1
    np.testing.assert_array_equal(ma.reference_from_msg(msg).position, ref.position)


def test_sample_array_matches_scalar(ref3):
    ts = np.array([-1.0, 0.0, 0.1, 0.5, 0.6, 0.875, 1.25, 3.0])
    many = ref3.sample(ts)
    assert many.vector.shape == (8, 19) and many.position.shape == (8, 3) and many.quaternion.shape == (8, 4)
    for k, t in enumerate(ts):
        np.testing.assert_allclose(many.vector[k], ref3.sample(t).vector, rtol=0, atol=1e-14)
    assert ref3.sample(ts.reshape(2, 4)).vector.shape == (2, 4, 19)


def test_sample_nan_time_rejected(ref3):
    with pytest.raises(InvalidReference) as e:
        ref3.sample(math.nan)
    assert e.value.field == "t"
    with pytest.raises(InvalidReference):
        ref3.sample(np.array([0.0, math.nan]))


def test_sample_identical_consecutive_orientations():
    ref = ObjectReference(np.array([0.0, 1.0]), [[0, 0, 0], [2, 0, 0]], [rot_z(0.2), rot_z(0.2)])
    s = ref.sample(0.5)
    np.testing.assert_allclose(s.quaternion, rot_z(0.2), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(s.position, [1, 0, 0])
