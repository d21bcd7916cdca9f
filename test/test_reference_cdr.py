"""msg_adapters.reference_cdr: the serialized reference read as arrays equals rclpy's deserialization followed by
reference_from_msg, bit for bit, errors included; any other layout is left to that path (None)."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import Transform, Twist
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from msg_adapters import InvalidReference, reference_from_cdr, reference_from_msg

FIELDS = (
    "t",
    "position",
    "quaternion",
    "linear_velocity",
    "angular_velocity",
    "linear_acceleration",
    "angular_acceleration",
)


def _message(n, frame="world", name="object", velocities=True, accelerations=True, seed=0, stamp=(12, 345)):
    rng = np.random.default_rng(seed)
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id, msg.joint_names = frame, [name]
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    t_ns = np.cumsum(rng.integers(1, 5_000_000, n))
    for k in range(n):
        p = MultiDOFJointTrajectoryPoint()
        tf = Transform()
        tf.translation.x, tf.translation.y, tf.translation.z = rng.normal(size=3).tolist()
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = quat.tolist()
        p.transforms = [tf]
        for flag, attr in ((velocities, "velocities"), (accelerations, "accelerations")):
            if flag:
                tw = Twist()
                tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z = rng.normal(
                    size=6
                ).tolist()
                setattr(p, attr, [tw])
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(int(t_ns[k]), 1_000_000_000)
        msg.points.append(p)
    return msg


def _both(msg):
    raw = serialize_message(msg)
    return reference_from_cdr(raw), reference_from_msg(deserialize_message(raw, MultiDOFJointTrajectory))


@pytest.mark.parametrize("n", [1, 2, 7, 300])
@pytest.mark.parametrize("frame", ["world", "w", "base_link_x"])  # the header's length moves the points' alignment
@pytest.mark.parametrize("twists", [(True, True), (False, True), (True, False), (False, False)])
def test_equals_the_deserialized_message(n, frame, twists):
    fast, slow = _both(_message(n, frame, "obj" * (n % 3 + 1), *twists, seed=n))
    assert fast is not None
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(fast, f), getattr(slow, f), err_msg=f)
    assert (fast.stamp, fast.frame_id, fast.joint_name, fast.velocities_given, fast.accelerations_given) == (
        slow.stamp,
        slow.frame_id,
        slow.joint_name,
        slow.velocities_given,
        slow.accelerations_given,
    )


def test_other_layouts_are_left_to_the_message_path():
    mixed = _message(5)
    mixed.points[3].velocities = []  # one point without its twist: another layout
    assert reference_from_cdr(serialize_message(mixed)) is None
    two = _message(4)
    two.points[1].transforms = two.points[1].transforms * 2
    assert reference_from_cdr(serialize_message(two)) is None
    names = _message(3)
    names.joint_names = ["a", "b"]
    assert reference_from_cdr(serialize_message(names)) is None
    raw = serialize_message(_message(20))
    assert reference_from_cdr(raw[: len(raw) // 2]) is None  # truncated
    assert reference_from_cdr(b"\x00\x00" + raw[2:]) is None  # big endian
    assert reference_from_cdr(b"") is None


@pytest.mark.parametrize(
    "spoil, field",
    [
        (lambda m: setattr(m.points[5].transforms[0].translation, "y", float("nan")), "points.transforms.translation"),
        (lambda m: setattr(m.points[2].transforms[0].rotation, "w", 3.0), "points.transforms.rotation"),
        (lambda m: setattr(m.points[4].velocities[0].angular, "z", float("inf")), "points.velocities"),
        (lambda m: setattr(m.points[6].accelerations[0].linear, "x", float("nan")), "points.accelerations"),
        (lambda m: setattr(m.points[3], "time_from_start", m.points[2].time_from_start), "points.time_from_start"),
    ],
)
def test_bad_values_give_the_same_named_error(spoil, field):
    msg = _message(10)
    spoil(msg)
    raw = serialize_message(msg)
    with pytest.raises(InvalidReference) as fast:
        reference_from_cdr(raw)
    with pytest.raises(InvalidReference) as slow:
        reference_from_msg(deserialize_message(raw, MultiDOFJointTrajectory))
    assert (fast.value.field, fast.value.index, str(fast.value)) == (
        slow.value.field,
        slow.value.index,
        str(slow.value),
    )
    assert fast.value.field == field


def test_too_many_points_are_refused_before_any_array():
    with pytest.raises(InvalidReference, match="12 points: more than 10") as info:
        reference_from_cdr(serialize_message(_message(12)), max_points=10)
    assert info.value.field == "points"


def test_a_reference_pickles_compactly_and_samples_the_same():
    """What id_node's worker hands back: the sampling tables travel as arrays (not 10 001 Python floats each)
    and come back as lists; every sample equal."""
    import pickle

    ref = reference_from_msg(_message(2000, seed=3))
    raw = pickle.dumps(ref)
    back = pickle.loads(raw)
    assert isinstance(back._tl, list) and isinstance(back._omega, list)
    assert len(raw) < 1.2 * sum(a.nbytes for a in (ref._basis, ref.position, ref.quaternion)) + 20 * 8 * 2000
    ts = np.linspace(ref.t[0] - 0.1, ref.t[-1] + 0.1, 517)
    np.testing.assert_array_equal(back.sample(ts).vector, ref.sample(ts).vector)
    for tq in ts[::37]:
        np.testing.assert_array_equal(back.sample(float(tq)).vector, ref.sample(float(tq)).vector)
