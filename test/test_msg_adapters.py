"""Tests of msg_adapters: ROS messages ⇄ numpy, round trips and every validation error (the object reference
and its sampling: test_msg_adapters_reference.py).

Needs the ROS message packages importable (rclpy wheels); starts no node.
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import WrenchStamped
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from msg_fixtures import make_js, rot_z, roundtrip_cdr
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

import msg_adapters as ma
from msg_adapters import (
    AdapterError,
    InvalidCommand,
    InvalidDiagnostic,
    InvalidJointState,
    InvalidOdometry,
    InvalidReference,
    InvalidTime,
    InvalidWrench,
    JointStateMapper,
)

JOINTS = ["arm1_j1", "arm1_j2", "arm1_j3"]


# ============================================================================ errors
def test_errors_are_value_errors_with_field_joint_index_and_pickle():
    err = InvalidJointState("position", "value nan is not finite", joint="j2")
    assert isinstance(err, AdapterError) and isinstance(err, ValueError)
    assert err.field == "position" and err.joint == "j2" and err.index is None
    assert "position" in str(err) and "j2" in str(err)
    copy = pickle.loads(pickle.dumps(err))
    assert type(copy) is InvalidJointState and copy.field == "position" and copy.joint == "j2"
    for cls in (InvalidReference, InvalidCommand, InvalidWrench, InvalidOdometry, InvalidTime, InvalidDiagnostic):
        assert issubclass(cls, AdapterError)


def test_public_names_importable():
    for name in ma.__all__:
        assert hasattr(ma, name), name


# ============================================================================ time
@pytest.mark.parametrize(
    "seconds, sec, nanosec",
    [
        (0.0, 0, 0),
        (1.25, 1, 250_000_000),
        (-1.7, -2, 300_000_000),
        (0.9999999999, 1, 0),
        (1_700_000_000.5, 1_700_000_000, 500_000_000),
        (3, 3, 0),
    ],
)
def test_to_time_msg(seconds, sec, nanosec):
    t = ma.to_time_msg(seconds)
    assert (t.sec, t.nanosec) == (sec, nanosec)


def test_time_round_trip_and_other_stamp_kinds():
    for s in (0.0, 0.001, 12.345678901, -3.5, 1000.000000001):
        assert ma.from_time_msg(ma.to_time_msg(s)) == pytest.approx(s, abs=1e-9)
    t = Time(sec=5, nanosec=7)
    assert ma.to_time_msg(t) == t and ma.to_time_msg(t) is not t
    assert ma.to_time_msg(None) == Time()
    import rclpy.time

    assert ma.to_time_msg(rclpy.time.Time(seconds=2, nanoseconds=5)) == Time(sec=2, nanosec=5)
    assert ma.from_time_msg(Time(sec=2, nanosec=500_000_000)) == 2.5
    d = ma.to_duration_msg(0.75)
    assert isinstance(d, Duration) and (d.sec, d.nanosec) == (0, 750_000_000)
    assert ma.from_duration_msg(d) == 0.75


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 2.0**31, -(2.0**31) - 1, "1.5"])
def test_to_time_msg_rejects(bad):
    with pytest.raises(InvalidTime) as e:
        ma.to_time_msg(bad)
    assert e.value.field == "stamp"


def test_from_time_msg_rejects_bad_nanosec():
    t = Time()
    t.nanosec = 1_000_000_000  # field checks are off by default, as in a received message
    with pytest.raises(InvalidTime):
        ma.from_time_msg(t)
    with pytest.raises(InvalidTime) as e:
        ma.to_duration_msg(math.nan)
    assert e.value.field == "duration"


# ============================================================================ joint state
def test_joint_state_round_trip_exact():
    q = np.array([0.1, -2.5, 3.14159])
    dq = np.array([1e-3, -4.0, 0.0])
    eff = np.array([10.0, -0.5, 7.25])
    msg = ma.joint_state_msg(JOINTS, q, dq, eff, stamp=12.5)
    assert msg.name == JOINTS and msg.header.stamp == Time(sec=12, nanosec=500_000_000)
    for m in (msg, roundtrip_cdr(msg)):
        q2, dq2, eff2, stamp = JointStateMapper(JOINTS).convert(m)
        np.testing.assert_array_equal(q2, q)
        np.testing.assert_array_equal(dq2, dq)
        np.testing.assert_array_equal(eff2, eff)
        assert stamp == 12.5


def test_joint_state_msg_stamp_from_time_and_optional_fields():
    msg = ma.joint_state_msg(["a"], [1.0], stamp=Time(sec=3, nanosec=4))
    assert msg.header.stamp == Time(sec=3, nanosec=4)
    assert list(msg.velocity) == [] and list(msg.effort) == []
    assert ma.joint_state_msg(["a"], [1.0]).header.stamp == Time()


def test_joint_state_any_order_and_extra_joints():
    msg = make_js(
        ["extra", "arm1_j3", "arm1_j1", "gripper", "arm1_j2"],
        [99.0, 3.0, 1.0, 98.0, 2.0],
        [-99.0, 30.0, 10.0, math.nan, 20.0],  # a NaN in an ignored joint is not our business
        sec=1,
        nanosec=5,
    )
    q, dq, eff, stamp = JointStateMapper(JOINTS).convert(msg)
    np.testing.assert_array_equal(q, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(dq, [10.0, 20.0, 30.0])
    assert eff is None
    assert stamp == pytest.approx(1.000000005, abs=1e-12)


def test_joint_state_mapper_caches_index_per_name_tuple():
    mapper = JointStateMapper(JOINTS)
    order_a = ["arm1_j1", "arm1_j2", "arm1_j3"]
    order_b = ["arm1_j3", "arm1_j2", "arm1_j1"]
    mapper.convert(make_js(order_a, [1, 2, 3], [0, 0, 0]))
    idx_a = mapper._last_entry
    mapper.convert(make_js(list(order_a), [4, 5, 6], [0, 0, 0]))  # equal names, new list
    assert mapper._last_entry is idx_a
    q, _, _, _ = mapper.convert(make_js(order_b, [3, 2, 1], [0, 0, 0]))
    np.testing.assert_array_equal(q, [1, 2, 3])
    idx_b = mapper._last_entry
    mapper.convert(make_js(order_a, [1, 2, 3], [0, 0, 0]))
    assert mapper._last_entry is idx_a  # reused from the cache, not rebuilt
    mapper.convert(make_js(order_b, [1, 2, 3], [0, 0, 0]))
    assert mapper._last_entry is idx_b
    assert len(mapper._cache) == 2


def test_joint_state_buffers_updated_in_place_and_kept_on_failure():
    mapper = JointStateMapper(JOINTS)
    q1, dq1, _, _ = mapper.convert(make_js(JOINTS, [1, 2, 3], [4, 5, 6]))
    assert q1 is mapper.q and dq1 is mapper.dq
    with pytest.raises(InvalidJointState):
        mapper.convert(make_js(JOINTS, [7, math.nan, 9], [0, 0, 0]))
    np.testing.assert_array_equal(mapper.q, [1, 2, 3])  # failing convert left the state alone
    with pytest.raises(InvalidJointState):
        mapper.convert(make_js(JOINTS, [7, 8, 9], [0, 1e9, 0]))
    np.testing.assert_array_equal(mapper.q, [1, 2, 3])
    q2, _, _, _ = mapper.convert(make_js(JOINTS, [7, 8, 9], [0, 0, 0]))
    assert q2 is q1 and q1.tolist() == [7, 8, 9]
    snapshot, _, _, _ = mapper.convert(make_js(JOINTS, [1, 1, 1], [0, 0, 0]), copy=True)
    mapper.convert(make_js(JOINTS, [2, 2, 2], [0, 0, 0]))
    assert snapshot.tolist() == [1, 1, 1] and snapshot is not mapper.q


@pytest.mark.parametrize(
    "msg, field, joint",
    [
        (make_js([], []), "name", None),
        (make_js(["arm1_j1", "arm1_j2"], [0, 0], [0, 0]), "name", "arm1_j3"),
        (make_js(JOINTS + ["arm1_j2"], [0] * 4, [0] * 4), "name", "arm1_j2"),
        (make_js(JOINTS, [0, 0], [0, 0, 0]), "position", None),
        (make_js(JOINTS, [0, 0, 0]), "velocity", None),  # empty velocity: we need it
        (make_js(JOINTS, [0, 0, 0], [0, 0]), "velocity", None),
        (make_js(JOINTS, [0, 0, 0], [0, 0, 0], [1, 2]), "effort", None),
        (make_js(JOINTS, [0, math.nan, 0], [0, 0, 0]), "position", "arm1_j2"),
        (make_js(JOINTS, [0, 0, math.inf], [0, 0, 0]), "position", "arm1_j3"),
        (make_js(JOINTS, [1001.0, 0, 0], [0, 0, 0]), "position", "arm1_j1"),
        (make_js(JOINTS, [0, 0, 0], [0, -math.inf, 0]), "velocity", "arm1_j2"),
        (make_js(JOINTS, [0, 0, 0], [0, 0, -2e4]), "velocity", "arm1_j3"),
        (make_js(JOINTS, [0, 0, 0], [0, 0, 0], [math.nan, 0, 0]), "effort", "arm1_j1"),
    ],
    ids=[
        "empty",
        "missing",
        "duplicate",
        "position-length",
        "velocity-empty",
        "velocity-length",
        "effort-length",
        "position-nan",
        "position-inf",
        "position-huge",
        "velocity-inf",
        "velocity-huge",
        "effort-nan",
    ],
)
def test_joint_state_errors_name_field_and_joint(msg, field, joint):
    with pytest.raises(InvalidJointState) as e:
        JointStateMapper(JOINTS).convert(msg)
    assert e.value.field == field
    assert e.value.joint == joint
    assert field in str(e.value)


def test_joint_state_error_messages_are_specific():
    with pytest.raises(InvalidJointState, match="no velocities"):
        JointStateMapper(JOINTS).convert(make_js(JOINTS, [0, 0, 0]))
    with pytest.raises(InvalidJointState, match="missing"):
        JointStateMapper(JOINTS).convert(make_js(["x"], [0], [0]))
    with pytest.raises(InvalidJointState, match="empty"):
        JointStateMapper(JOINTS).convert(JointState())


def test_joint_state_non_string_names_and_bad_stamp():
    msg = JointState(check_fields=False)  # as a received message: no setter checks
    msg.position, msg.velocity = [0.0] * 3, [0.0] * 3
    msg.name = ["arm1_j1", 5, "arm1_j3"]
    with pytest.raises(InvalidJointState) as e:
        JointStateMapper(JOINTS).convert(msg)
    assert e.value.field == "name"
    msg.name = [["unhashable"], "arm1_j2", "arm1_j3"]
    with pytest.raises(InvalidJointState) as e:
        JointStateMapper(JOINTS).convert(msg)
    assert e.value.field == "name"
    msg = make_js(JOINTS, [0, 0, 0], [0, 0, 0])
    msg.header.stamp.nanosec = 2_000_000_000
    with pytest.raises(InvalidJointState) as e:
        JointStateMapper(JOINTS).convert(msg)
    assert e.value.field == "header.stamp"


def test_joint_state_bounds_are_configurable_and_inclusive():
    mapper = JointStateMapper(["a"], max_abs_position=2.0, max_abs_velocity=3.0)
    q, dq, _, _ = mapper.convert(make_js(["a"], [2.0], [-3.0]))
    assert q.tolist() == [2.0] and dq.tolist() == [-3.0]
    with pytest.raises(InvalidJointState):
        mapper.convert(make_js(["a"], [2.0000001], [0.0]))
    # Values inside the bound whose squares sum beyond it take the exact path and pass.
    mapper = JointStateMapper(["a", "b"], max_abs_position=1.0)
    assert mapper.convert(make_js(["a", "b"], [0.9, -0.9], [0, 0]))[0].tolist() == [0.9, -0.9]
    # An infinite bound still rejects Inf.
    mapper = JointStateMapper(["a"], max_abs_position=math.inf)
    assert mapper.convert(make_js(["a"], [1e300], [0]))[0].tolist() == [1e300]
    with pytest.raises(InvalidJointState):
        mapper.convert(make_js(["a"], [math.inf], [0]))


def test_joint_state_mapper_constructor_rejects_bad_names():
    with pytest.raises(ValueError):
        JointStateMapper([])
    with pytest.raises(ValueError):
        JointStateMapper(["a", "a"])
    with pytest.raises(TypeError):
        JointStateMapper(["a", 3])  # type: ignore[list-item]


def test_joint_state_msg_rejects_bad_arrays():
    with pytest.raises(InvalidJointState) as e:
        ma.joint_state_msg(["a", "b"], [1.0])
    assert e.value.field == "position"
    with pytest.raises(InvalidJointState) as e:
        ma.joint_state_msg(["a", "b"], [1.0, 2.0], [0.0, math.nan])
    assert (e.value.field, e.value.joint) == ("velocity", "b")
    with pytest.raises(InvalidJointState) as e:
        ma.joint_state_msg(["a", "b"], [1.0, 2.0], None, [[1.0, 2.0]])
    assert e.value.field == "effort"


# ---------------------------------------------------------------- property test
_NAME_POOL = JOINTS + ["arm2_j1", "extra", "", "ARM1_J1"]
_SANE_FLOATS = st.floats(min_value=-10.0, max_value=10.0)
_WILD_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e5, max_value=1e5),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e3, -1e3, 1e4, 1.0000001e3, 1e308, 0.0, -0.0]),
)


def _sometimes(draw, percent: int) -> bool:
    return draw(st.integers(0, 99)) < percent


@st.composite
def wild_joint_states(draw):
    """JointState messages that are malformed in one or several ways, or now and then fine."""
    if _sometimes(draw, 70):  # a permutation of the configured names plus extras, maybe one short
        extras = draw(st.lists(st.sampled_from(_NAME_POOL[3:]), max_size=3))
        names = draw(st.permutations(JOINTS + extras))
        if _sometimes(draw, 15):
            names = names[:-1]
    else:  # anything: random pool names, duplicates, random text, empty
        names = draw(st.lists(st.one_of(st.sampled_from(_NAME_POOL), st.text(max_size=4)), max_size=7))
    m = len(names)

    def values(wild_percent: int):
        length = m if _sometimes(draw, 85) else draw(st.integers(0, 9))
        elements = _WILD_FLOATS if _sometimes(draw, wild_percent) else _SANE_FLOATS
        return draw(st.lists(elements, min_size=length, max_size=length))

    msg = JointState()
    msg.name = names
    msg.position = values(25)
    msg.velocity = values(25) if _sometimes(draw, 90) else []
    msg.effort = values(25) if _sometimes(draw, 50) else []
    msg.header.stamp.sec = draw(st.integers(-(2**31), 2**31 - 1))
    msg.header.stamp.nanosec = (
        draw(st.integers(0, 999_999_999)) if _sometimes(draw, 95) else draw(st.integers(0, 2**32 - 1))
    )
    return msg


_PROPERTY_MAPPER = JointStateMapper(JOINTS)  # shared, so the name cache is exercised too


@settings(max_examples=2500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=wild_joint_states(), cdr=st.booleans())
def test_property_mapper_returns_finite_arrays_or_invalid_joint_state(msg, cdr):
    if cdr:
        msg = roundtrip_cdr(msg)
    try:
        q, dq, eff, stamp = _PROPERTY_MAPPER.convert(msg)
    except InvalidJointState as exc:
        assert exc.field in {"name", "position", "velocity", "effort", "header.stamp"}
        event(f"rejected: {exc.field}")
        return
    event("accepted")
    for a in (q, dq):
        assert a.shape == (3,) and a.dtype == np.float64 and np.isfinite(a).all()
    assert np.abs(q).max() <= 1e3 and np.abs(dq).max() <= 1e4
    assert eff is None or (eff.shape == (3,) and np.isfinite(eff).all())
    assert math.isfinite(stamp)
    # and the values are the message's, by name
    where = {name: i for i, name in enumerate(msg.name)}
    assert q.tolist() == [msg.position[where[j]] for j in JOINTS]
    assert dq.tolist() == [msg.velocity[where[j]] for j in JOINTS]


# ============================================================================ commands
def test_effort_command_round_trip_and_layout():
    tau = np.array([1.5, -2.25, 0.0, 1e-9])
    msg = ma.effort_command_msg(tau)
    assert isinstance(msg, Float64MultiArray)
    (dim,) = msg.layout.dim
    assert (dim.label, dim.size, dim.stride, msg.layout.data_offset) == ("joints", 4, 4, 0)
    for m in (msg, roundtrip_cdr(msg)):
        back = ma.effort_from_msg(m, 4)
        np.testing.assert_array_equal(back, tau)
    out = np.empty(4)
    assert ma.effort_from_msg(msg, 4, out=out) is out
    np.testing.assert_array_equal(out, tau)
    back = ma.effort_from_msg(msg, 4)
    back[0] = 100.0
    assert msg.data[0] == 1.5  # not a view of the message


def test_effort_from_msg_accepts_plain_data_without_layout():
    msg = Float64MultiArray()
    msg.data = [1.0, 2.0]
    np.testing.assert_array_equal(ma.effort_from_msg(msg, 2), [1.0, 2.0])


@pytest.mark.parametrize(
    "data, expected_len, index", [([1.0, 2.0], 3, None), ([], 1, None), ([1.0, math.nan], 2, 1), ([math.inf], 1, 0)]
)
def test_effort_from_msg_errors(data, expected_len, index):
    msg = Float64MultiArray()
    msg.data = data
    with pytest.raises(InvalidCommand) as e:
        ma.effort_from_msg(msg, expected_len)
    assert (e.value.field, e.value.index) == ("data", index)


@pytest.mark.parametrize("values", [[], [[1.0, 2.0]], [1.0, math.nan], 5.0])
def test_effort_command_msg_errors(values):
    with pytest.raises(InvalidCommand) as e:
        ma.effort_command_msg(values)
    assert e.value.field == "data"


# ============================================================================ wrench
def test_wrench_round_trip():
    w = np.array([1.0, -2.0, 3.5, 0.1, 0.2, -0.3])
    msg = ma.wrench_stamped_msg(w, "object", 3.25)
    assert isinstance(msg, WrenchStamped) and msg.header.frame_id == "object"
    assert (msg.wrench.force.z, msg.wrench.torque.x) == (3.5, 0.1)
    for m in (msg, roundtrip_cdr(msg)):
        back = ma.wrench_from_msg(m)
        np.testing.assert_array_equal(back.wrench, w)
        assert (back.frame_id, back.stamp) == ("object", 3.25)


def test_wrench_errors():
    with pytest.raises(InvalidWrench) as e:
        ma.wrench_stamped_msg([1.0, 2.0, 3.0])
    assert e.value.field == "wrench"
    with pytest.raises(InvalidWrench) as e:
        ma.wrench_stamped_msg([0, 0, 0, 0, math.nan, 0])
    assert (e.value.field, e.value.index) == ("wrench", 4)
    msg = ma.wrench_stamped_msg(np.zeros(6))
    msg.wrench.torque.y = math.inf
    with pytest.raises(InvalidWrench) as e:
        ma.wrench_from_msg(msg)
    assert (e.value.field, e.value.index) == ("wrench.torque", 1)
    msg.wrench.torque.y = 0.0
    msg.wrench.force.x = math.nan
    with pytest.raises(InvalidWrench) as e:
        ma.wrench_from_msg(msg)
    assert (e.value.field, e.value.index) == ("wrench.force", 0)


# ============================================================================ odometry
def test_odometry_round_trip_and_body_frame_twist():
    q = rot_z(math.pi / 2)
    msg = ma.odometry_msg([1.0, 2.0, 3.0], q, [1.0, 0.0, 0.0], [0.0, 0.0, 0.5], stamp=4.0)
    assert isinstance(msg, Odometry)
    assert (msg.header.frame_id, msg.child_frame_id) == ("world", "object")
    # nav_msgs convention: the twist is in the child frame; world +x is body -y after 90° yaw
    tw = msg.twist.twist
    np.testing.assert_allclose([tw.linear.x, tw.linear.y, tw.linear.z], [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose([tw.angular.x, tw.angular.y, tw.angular.z], [0, 0, 0.5], atol=1e-15)
    for m in (msg, roundtrip_cdr(msg)):
        st_ = ma.odometry_from_msg(m)
        np.testing.assert_array_equal(st_.position, [1, 2, 3])
        np.testing.assert_allclose(st_.quaternion, q, atol=1e-15)
        np.testing.assert_allclose(st_.linear_velocity, [1, 0, 0], atol=1e-15)
        np.testing.assert_allclose(st_.angular_velocity, [0, 0, 0.5], atol=1e-15)
        assert (st_.frame_id, st_.child_frame_id, st_.stamp) == ("world", "object", 4.0)
    rng = np.random.default_rng(3)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    v, w = rng.normal(size=3), rng.normal(size=3)
    back = ma.odometry_from_msg(ma.odometry_msg(np.zeros(3), quat, v, w, "map", "box"))
    np.testing.assert_allclose(back.linear_velocity, v, atol=1e-14)
    np.testing.assert_allclose(back.angular_velocity, w, atol=1e-14)


def test_odometry_errors():
    with pytest.raises(InvalidOdometry) as e:
        ma.odometry_msg([0, 0], [0, 0, 0, 1], [0, 0, 0], [0, 0, 0])
    assert e.value.field == "position"
    with pytest.raises(InvalidOdometry) as e:
        ma.odometry_msg([0, 0, 0], [0, 0, 0, 1.1], [0, 0, 0], [0, 0, 0])
    assert e.value.field == "quaternion"
    with pytest.raises(InvalidOdometry) as e:
        ma.odometry_msg([0, 0, 0], [0, 0, 0, 1], [0, math.nan, 0], [0, 0, 0])
    assert (e.value.field, e.value.index) == ("linear_velocity", 1)
    msg = ma.odometry_msg([0, 0, 0], [0, 0, 0, 1], [0, 0, 0], [0, 0, 0])
    msg.pose.pose.orientation.w = 0.0
    with pytest.raises(InvalidOdometry) as e:
        ma.odometry_from_msg(msg)
    assert e.value.field == "pose.pose.orientation"
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.angular.z = math.inf
    with pytest.raises(InvalidOdometry) as e:
        ma.odometry_from_msg(msg)
    assert (e.value.field, e.value.index) == ("twist.twist.angular", 2)


# ============================================================================ diagnostics
def test_diagnostic_status_levels_and_values():
    from diagnostic_msgs.msg import DiagnosticStatus

    for level, byte in (
        (0, b"\x00"),
        ("WARN", b"\x01"),
        (DiagnosticStatus.ERROR, b"\x02"),
        ("stale", b"\x03"),
        (np.int64(1), b"\x01"),
    ):
        assert ma.diagnostic_status("n", level, "m").level == byte
    status = ma.diagnostic_status(
        "id_node: inputs",
        "OK",
        "all fresh",
        {
            "rate_hz": 999.5,
            "count": np.int32(3),
            "ok": True,
            "arm": "arm1",
            "q": np.array([0.5, -1.0]),
            "nan": math.nan,
            "tuple": (1, 2.5),
        },
        hardware_id="sim",
    )
    assert (status.name, status.message, status.hardware_id) == ("id_node: inputs", "all fresh", "sim")
    assert ma.status_values(status) == {
        "rate_hz": "999.5",
        "count": "3",
        "ok": "true",
        "arm": "arm1",
        "q": "[0.5, -1.0]",
        "nan": "nan",
        "tuple": "[1.0, 2.5]",
    }
    assert [kv.key for kv in status.values][:2] == ["rate_hz", "count"]  # order kept
    arr = ma.diagnostic_array([status, ma.diagnostic_status("b", 1, "w")], stamp=2.5)
    assert arr.header.stamp == Time(sec=2, nanosec=500_000_000) and len(arr.status) == 2
    assert roundtrip_cdr(arr).status[0].values[0].value == "999.5"


@pytest.mark.parametrize("level", [4, -1, "BAD", b"\x07", b"", True, 1.0])
def test_diagnostic_status_bad_level(level):
    with pytest.raises(InvalidDiagnostic) as e:
        ma.diagnostic_status("n", level, "m")
    assert e.value.field == "level"
