"""Hardening of msg_adapters (issue 5): stamps that go backwards, and a property test of the
reference adapter over malformed trajectories.

Needs the ROS message packages importable (rclpy wheels); starts no node.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

import msg_adapters as ma
from msg_adapters import InvalidJointState, InvalidReference, JointStateMapper, ObjectReference

JOINTS = ["j1", "j2", "j3"]


def js(stamp_ns: int, q=(0.1, 0.2, 0.3), dq=(0.0, 0.0, 0.0), names=JOINTS) -> JointState:
    msg = JointState()
    msg.name = list(names)
    msg.position = [float(v) for v in q]
    msg.velocity = [float(v) for v in dq]
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


# ------------------------------------------------------------------------------- stamps
def test_monotonic_mapper_rejects_a_stamp_that_goes_backwards():
    mapper = JointStateMapper(JOINTS, monotonic=True)
    assert mapper.last_stamp is None
    mapper.convert(js(2_000_000_000))
    assert mapper.last_stamp == 2.0
    mapper.convert(js(2_000_000_000, q=(0.4, 0.5, 0.6)))  # equal: a republished state is fine
    with pytest.raises(InvalidJointState) as e:
        mapper.convert(js(1_999_999_999, q=(9.0, 9.0, 9.0)))
    assert e.value.field == "header.stamp" and "backwards" in str(e.value)
    assert "1.999999999" in str(e.value) and "2.000000000" in str(e.value)
    assert mapper.q.tolist() == [0.4, 0.5, 0.6]  # the rejected state left the buffers alone
    assert mapper.last_stamp == 2.0
    mapper.convert(js(3_000_000_001))
    assert mapper.last_stamp == 3.000000001


def test_monotonic_mapper_reset_and_failures_keep_the_last_stamp():
    mapper = JointStateMapper(JOINTS, monotonic=True)
    mapper.convert(js(5_000_000_000))
    with pytest.raises(InvalidJointState) as e:  # a later stamp, but a NaN: not accepted
        mapper.convert(js(6_000_000_000, q=(math.nan, 0.0, 0.0)))
    assert e.value.field == "position"
    assert mapper.last_stamp == 5.0
    with pytest.raises(InvalidJointState) as e:  # NaN and backwards: the value error comes first
        mapper.convert(js(1_000_000_000, q=(math.nan, 0.0, 0.0)))
    assert e.value.field == "position"
    mapper.reset_stamp()  # e.g. the simulator restarted: its clock starts again
    assert mapper.last_stamp is None
    mapper.convert(js(1_000_000_000))
    assert mapper.last_stamp == 1.0


def test_default_mapper_tracks_but_accepts_any_stamp_order():
    mapper = JointStateMapper(JOINTS)
    mapper.convert(js(5_000_000_000))
    mapper.convert(js(1_000_000_000))
    assert mapper.last_stamp == 1.0


@settings(max_examples=300, deadline=None)
@given(stamps=st.lists(st.integers(0, 10**12), min_size=1, max_size=30))
def test_property_monotonic_mapper_accepts_exactly_the_running_maxima(stamps):
    mapper = JointStateMapper(JOINTS, monotonic=True)
    accepted = []
    for ns in stamps:
        try:
            mapper.convert(js(ns))
        except InvalidJointState as exc:
            assert exc.field == "header.stamp"
            continue
        accepted.append(ns)
    expected, top = [], -1
    for ns in stamps:
        if ns / 1e9 >= top:
            expected.append(ns)
            top = ns / 1e9
    assert accepted == expected


def test_a_future_stamp_is_refused_by_itself_and_never_becomes_the_floor():
    """Issue 14: one message stamped at 2038 (or an hour ahead) froze control: every valid message
    after it "went backwards". Now it is refused and the valid stream goes on."""
    mapper = JointStateMapper(JOINTS, monotonic=True, max_jump=0.1)
    mapper.convert(js(10_000_000_000))
    for far in (2147483647 * 1_000_000_000, 10_000_000_000 + 3600 * 1_000_000_000):
        with pytest.raises(InvalidJointState, match="jumped ahead") as e:
            mapper.convert(js(far))
        assert e.value.field == "header.stamp"
        assert mapper.last_stamp == 10.0
    for k in range(1, 20):  # the valid stream: every message accepted
        mapper.convert(js(10_000_000_000 + k * 1_000_000))
    assert mapper.last_stamp == pytest.approx(10.019)


def test_not_after_refuses_a_stamp_beyond_now():
    mapper = JointStateMapper(JOINTS, monotonic=True)
    with pytest.raises(InvalidJointState, match="in the future"):
        mapper.convert(js(5_000_000_000), not_after=4.0)
    assert mapper.last_stamp is None  # not even the first stamp is taken from it
    mapper.convert(js(3_000_000_000), not_after=4.0)
    assert mapper.last_stamp == 3.0


def test_jumped_stamps_are_never_followed_however_many_agree():
    """Issue 25: 5-50 agreeing stamps 1000 s ahead used to be followed as a clock that really jumped,
    after which every valid state went "backwards". Now each is refused and the valid stream goes on;
    a stream that restarts its clock is forgotten by reset_stamp (the id_node: after a silence)."""
    mapper = JointStateMapper(JOINTS, monotonic=True, max_jump=0.1)
    mapper.convert(js(1_000_000_000))
    base = 1_001_000_000_000
    for k in range(50):
        with pytest.raises(InvalidJointState, match="jumped ahead"):
            mapper.convert(js(base + k * 1_000_000))
    for k in range(1, 20):
        mapper.convert(js(1_000_000_000 + k * 1_000_000))
    assert mapper.last_stamp == pytest.approx(1.019)
    mapper.reset_stamp()
    mapper.convert(js(base))


@settings(max_examples=200, deadline=None)
@given(
    stamps=st.lists(st.sampled_from([0, 1, 2, 3, 5, 8, 1000, 10**6, 2**31 - 1]), min_size=1, max_size=30),
    jumps=st.lists(st.integers(1, 29), max_size=3),
)
def test_property_with_max_jump_a_lone_outlier_never_blocks_the_stream(stamps, jumps):
    """A steady 1 kHz stream with up to three far-future, zero or far-past messages mixed in
    after its first: every steady message is accepted."""
    mapper = JointStateMapper(JOINTS, monotonic=True, max_jump=0.1)
    steady = [10_000_000_000 + k * 1_000_000 for k in range(30)]
    outliers = {j: (10**18 if s % 2 else s * 1_000_000) for j, s in zip(jumps, stamps)}
    for k, ns in enumerate(steady):
        if k in outliers:
            try:
                mapper.convert(js(outliers[k]))
            except InvalidJointState as exc:
                assert exc.field == "header.stamp"
        mapper.convert(js(ns))  # never raises
    assert mapper.last_stamp == pytest.approx(10.029)


# ---------------------------------------------------------------- reference property test
_COMPONENT = st.one_of(
    st.floats(min_value=-2.0, max_value=2.0),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 1.0, 1e300]),
)


def _sometimes(draw, percent: int) -> bool:
    return draw(st.integers(0, 99)) < percent


@st.composite
def wild_references(draw):
    """MultiDOFJointTrajectory messages, mostly malformed: quaternions of any norm (0, NaN, 1.5),
    NaN/Inf vectors, no points, repeated or decreasing times, several or no transforms."""
    from geometry_msgs.msg import Transform, Twist

    msg = MultiDOFJointTrajectory()
    msg.joint_names = (
        ["object"] if _sometimes(draw, 95) else draw(st.lists(st.sampled_from(["object", "x"]), max_size=3))
    )
    n = draw(st.integers(0, 6))
    t_ns = 0
    points = []
    for _ in range(n):
        p = MultiDOFJointTrajectoryPoint()
        tfs = []
        for _ in range(1 if _sometimes(draw, 96) else draw(st.integers(0, 2))):
            tf = Transform()
            wild = _sometimes(draw, 8)
            tf.translation.x, tf.translation.y, tf.translation.z = (
                draw(_COMPONENT) if wild else draw(st.floats(-2.0, 2.0)) for _ in range(3)
            )
            if _sometimes(draw, 60):  # a unit quaternion about a random axis, maybe scaled
                angle = draw(st.floats(-math.pi, math.pi))
                axis = np.array([draw(st.floats(-1, 1)) for _ in range(3)]) + [0.0, 0.0, 1e-3]
                axis /= np.linalg.norm(axis)
                scale = 1.0 if _sometimes(draw, 70) else draw(st.sampled_from([0.0, 0.9985, 1.0015, 1.5, math.nan]))
                quat = [*(math.sin(angle / 2) * axis), math.cos(angle / 2)]
                tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = (float(c * scale) for c in quat)
            else:
                tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = (draw(_COMPONENT) for _ in range(4))
            tfs.append(tf)
        p.transforms = tfs
        for attr in ("velocities", "accelerations"):
            twists = []
            for _ in range(draw(st.integers(0, 1)) if _sometimes(draw, 98) else 2):
                tw = Twist()
                tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z = (
                    draw(_COMPONENT) if _sometimes(draw, 3) else 0.0 for _ in range(6)
                )
                twists.append(tw)
            setattr(p, attr, twists)
        t_ns += draw(st.integers(1, 10**8)) if _sometimes(draw, 92) else -draw(st.integers(0, 10**8))
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(max(t_ns, 0), 1_000_000_000)
        if _sometimes(draw, 3):
            p.time_from_start.nanosec = draw(st.integers(1_000_000_000, 2**32 - 1))
        points.append(p)
    msg.points = points
    return msg


@settings(max_examples=800, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=wild_references(), cdr=st.booleans())
def test_property_reference_adapter_returns_a_valid_reference_or_invalid_reference(msg, cdr):
    if cdr:
        msg = deserialize_message(serialize_message(msg), MultiDOFJointTrajectory)
    try:
        ref = ma.reference_from_msg(msg)
    except InvalidReference as exc:
        assert exc.field in {
            "joint_names",
            "points",
            "points.transforms",
            "points.velocities",
            "points.accelerations",
            "points.transforms.translation",
            "points.transforms.rotation",
            "points.time_from_start",
            "header.stamp",
        }
        event(f"rejected: {exc.field}")
        return
    event("accepted")
    assert isinstance(ref, ObjectReference) and len(ref) == len(msg.points) >= 1
    for name in (
        "t",
        "position",
        "quaternion",
        "linear_velocity",
        "angular_velocity",
        "linear_acceleration",
        "angular_acceleration",
    ):
        assert np.isfinite(getattr(ref, name)).all(), name
    np.testing.assert_allclose(np.linalg.norm(ref.quaternion, axis=1), 1.0, atol=1e-12)
    assert np.all(np.diff(ref.t) > 0)
    # sampling anywhere (before, inside, after) gives finite unit-quaternion samples
    sample = ref.sample(np.linspace(ref.t[0] - 1.0, ref.t[-1] + 1.0, 7))
    assert np.isfinite(sample.vector).all()
    np.testing.assert_allclose(np.linalg.norm(sample.quaternion, axis=1), 1.0, atol=1e-9)
