"""msg_adapters.reusable: refilled messages equal the validated one-shot builders."""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy  # noqa: E402,F401  (a missing ROS wheel fails here, never skips)

from msg_adapters import joint_state_msg, odometry_from_msg, odometry_msg  # noqa: E402
from msg_adapters.reusable import ClockBuffer, JointStateBuffer, OdometryBuffer  # noqa: E402


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_joint_state_refill_equals_builder():
    buf = JointStateBuffer(["a", "b", "c"])
    rng = np.random.default_rng(0)
    for k in range(3):  # refilled several times: nothing of an earlier fill stays
        q, dq, eff = rng.normal(size=(3, 3))
        t_ns = 1_234_567_891 * (k + 1)
        got = buf.fill(t_ns, q.tolist(), dq.tolist(), eff.tolist())
        ref = joint_state_msg(["a", "b", "c"], q, dq, eff, stamp=t_ns / 1e9)
        assert list(got.name) == list(ref.name)
        assert (got.header.stamp.sec, got.header.stamp.nanosec) == (t_ns // 10**9, t_ns % 10**9)
        assert abs(ref.header.stamp.sec * 10**9 + ref.header.stamp.nanosec - t_ns) <= 1
        for field in ("position", "velocity", "effort"):
            assert list(getattr(got, field)) == list(getattr(ref, field))


def _random_rotation(seed):
    from coop_dynamics.model.rotations import rotation_exp

    return rotation_exp(np.random.default_rng(seed).normal(size=3) * 1.5)


@pytest.mark.parametrize(
    "rot",
    [_rz(y) for y in (0.0, 0.7, -2.9, 3.1, math.pi, 5.5, -7.0)]
    + [_random_rotation(k) for k in range(6)]
    + [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0])],
)
def test_odometry_refill_equals_builder(rot):
    buf = OdometryBuffer("world", "object")
    v, w = np.array([0.3, -1.2, 0.4]), np.array([0.2, -0.1, 0.8])
    got = buf.fill(2_000_000_001, [1.5, -0.5, 0.25], rot.ravel().tolist(), [*v, *w])
    from coop_dynamics.model.rotations import matrix_to_quaternion

    ref = odometry_msg([1.5, -0.5, 0.25], matrix_to_quaternion(rot), v, w, "world", "object", stamp=2.000000001)
    assert got.header.frame_id == ref.header.frame_id and got.child_frame_id == ref.child_frame_id
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (2, 1)
    for a, b in (
        (got.pose.pose.position, ref.pose.pose.position),
        (got.twist.twist.linear, ref.twist.twist.linear),
        (got.twist.twist.angular, ref.twist.twist.angular),
    ):
        np.testing.assert_allclose([a.x, a.y, a.z], [b.x, b.y, b.z], rtol=0, atol=1e-14)
    qg, qr = got.pose.pose.orientation, ref.pose.pose.orientation
    assert qg.w >= 0.0
    # the same rotation (a quaternion with w = 0 may differ in sign only)
    dot = abs(qg.x * qr.x + qg.y * qr.y + qg.z * qr.z + qg.w * qr.w)
    assert dot == pytest.approx(1.0, abs=1e-14)
    # and it reads back as the world-frame twist given
    back = odometry_from_msg(got)
    np.testing.assert_allclose(back.linear_velocity, v, atol=1e-14)
    np.testing.assert_allclose(back.angular_velocity, w, atol=1e-14)


def test_clock_refill():
    buf = ClockBuffer()
    assert (buf.fill(3_000_000_007).clock.sec, buf.msg.clock.nanosec) == (3, 7)
    assert (buf.fill(5).clock.sec, buf.msg.clock.nanosec) == (0, 5)
