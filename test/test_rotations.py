"""coop_dynamics.model.rotations: skew, rpy, quaternions, exp/log (incl. near 0 and near pi), cross."""

from __future__ import annotations

import numpy as np
import pytest
from core_fixtures import assert_close
from hypothesis import given, settings
from hypothesis import strategies as st

from coop_dynamics.model.rotations import (
    axis_angle_matrix,
    cross,
    matrix_to_quaternion,
    quaternion_to_matrix,
    rotation_exp,
    rotation_log,
    rpy_to_matrix,
    skew,
)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _random_rotations(rng, n):
    return np.array([rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)) for _ in range(n)])


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 10, 3))
    assert_close(np.einsum("...ij,...j->...i", skew(a), b), np.cross(a, b), 1e-15, "[a]x b")
    assert_close(skew(a), -np.swapaxes(skew(a), -1, -2), 0, "antisymmetric")


def test_cross_equals_numpy_with_broadcasting():
    rng = np.random.default_rng(1)
    for sa, sb in [((3,), (3,)), ((7, 3), (7, 3)), ((5, 1, 3), (4, 3)), ((3,), (2, 6, 3))]:
        a, b = rng.normal(size=sa), rng.normal(size=sb)
        assert_close(cross(a, b), np.cross(a, b), 1e-15, f"cross {sa} x {sb}")


def test_rpy_is_rz_ry_rx():
    rng = np.random.default_rng(2)
    for r, p, y in rng.uniform(-np.pi, np.pi, (20, 3)):
        m = rpy_to_matrix([r, p, y])
        assert_close(m, _rz(y) @ _ry(p) @ _rx(r), 1e-15, "URDF rpy")
        assert_close(m @ m.T, np.eye(3), 1e-15, "orthonormal")
        assert np.linalg.det(m) == pytest.approx(1.0, abs=1e-14)
    # single-axis cases
    assert_close(rpy_to_matrix([0.3, 0, 0]), _rx(0.3), 1e-16, "roll")
    assert_close(rpy_to_matrix([0, 0.3, 0]), _ry(0.3), 1e-16, "pitch")
    assert_close(rpy_to_matrix([0, 0, 0.3]), _rz(0.3), 1e-16, "yaw")


def test_rpy_round_trip_through_the_matrix():
    """rpy -> R -> rpy (recovered by the standard ZYX formulas) away from gimbal lock."""
    rng = np.random.default_rng(3)
    for r, p, y in np.column_stack([rng.uniform(-3, 3, 30), rng.uniform(-1.5, 1.5, 30), rng.uniform(-3, 3, 30)]):
        m = rpy_to_matrix([r, p, y])
        back = [np.arctan2(m[2, 1], m[2, 2]), -np.arcsin(m[2, 0]), np.arctan2(m[1, 0], m[0, 0])]
        assert_close(back, [r, p, y], 1e-12, "rpy round trip")


def test_axis_angle_matrix_matches_exp_and_rotates_about_the_axis():
    rng = np.random.default_rng(4)
    for _ in range(20):
        k = _unit(rng.normal(size=3))
        a = rng.uniform(-4, 4)
        m = axis_angle_matrix(k, a)
        assert_close(m, rotation_exp(k * a), 1e-14, "Rodrigues = exp")
        assert_close(m @ k, k, 1e-14, "axis fixed")
        u = _unit(np.cross(k, rng.normal(size=3)))
        assert np.dot(m @ u, u) == pytest.approx(np.cos(a), abs=1e-14)
        assert np.dot(np.cross(u, m @ u), k) == pytest.approx(np.sin(a), abs=1e-14)  # right-handed
    batch = axis_angle_matrix(np.array([0, 0, 1.0]), np.array([0.1, 0.2]))
    assert_close(batch, np.array([_rz(0.1), _rz(0.2)]), 1e-15, "batched angles")


def test_quaternion_convention_and_round_trips():
    rng = np.random.default_rng(5)
    # (x, y, z, w) of a rotation by a about k is (sin(a/2) k, cos(a/2))
    for _ in range(20):
        k = _unit(rng.normal(size=3))
        a = rng.uniform(0, np.pi)
        q = np.r_[np.sin(a / 2) * k, np.cos(a / 2)]
        assert_close(quaternion_to_matrix(q), axis_angle_matrix(k, a), 1e-14, "q -> R")
        assert_close(matrix_to_quaternion(axis_angle_matrix(k, a)), q, 1e-13, "R -> q")
    # every branch of the matrix -> quaternion conversion: small angles, and near pi about x, y, z
    mats = list(_random_rotations(rng, 50))
    mats += [
        axis_angle_matrix(_unit(v), np.pi - 1e-3) for v in ([1, 0.1, 0.1], [0.1, 1, 0.1], [0.1, 0.1, 1], [-1, 0.2, 0.3])
    ]
    mats += [axis_angle_matrix(e, np.pi) for e in np.eye(3)] + [np.eye(3), _rx(1e-9)]
    mats = np.array(mats)
    quats = matrix_to_quaternion(mats)
    assert quats.shape == (len(mats), 4)
    assert_close(np.linalg.norm(quats, axis=-1), np.ones(len(mats)), 1e-15, "unit")
    assert np.all(quats[:, 3] >= 0)
    assert_close(quaternion_to_matrix(quats), mats, 1e-14, "R -> q -> R")
    # q and -q are the same rotation; unnormalised quaternions are normalised
    q = quats[0]
    assert_close(quaternion_to_matrix(-q), quaternion_to_matrix(q), 1e-15, "-q")
    assert_close(quaternion_to_matrix(3.7 * q), quaternion_to_matrix(q), 1e-15, "scaled q")
    assert_close(matrix_to_quaternion(quaternion_to_matrix(-q)), q, 1e-14, "canonical w >= 0")
    with pytest.raises(ValueError):
        quaternion_to_matrix([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        quaternion_to_matrix([np.nan, 0.0, 0.0, 1.0])


@pytest.mark.parametrize(
    "angle",
    [
        0.0,
        1e-12,
        1e-9,
        1e-7,
        1e-5,
        1e-3,
        0.5,
        2.0,
        3.0,
        np.pi - 1e-3,
        np.pi - 1e-4,
        np.pi - 1e-5,
        np.pi - 1e-6,
        np.pi - 5e-7,
        np.pi - 1e-7,
        np.pi - 1e-9,
    ],
)
@pytest.mark.parametrize("axis", [[1, 0, 0], [0, -1, 0], [-1, 0.3, 0.2], [0.2, -0.5, -0.9], [0.3, 0.4, 0.5]])
def test_log_and_exp_are_inverse(angle, axis):
    v = _unit(axis) * angle
    r = rotation_exp(v)
    assert_close(r, axis_angle_matrix(_unit(axis), angle), 1e-15, "exp = Rodrigues")
    back = rotation_log(r)
    # the rotation vector back, to what the matrix determines (R has round-off 1e-16)
    assert_close(back, v, 1e-9, f"log(exp(v)), |v| = pi - {np.pi - angle:.1e}")
    assert_close(rotation_exp(back), r, 1e-14, "exp(log(R))")


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 0, -1], [-1, 0.3, 0.2], [0.2, -0.5, -0.9]])
def test_log_at_exactly_pi(axis):
    k = _unit(axis)
    r = axis_angle_matrix(k, np.pi)
    back = rotation_log(r)
    assert np.linalg.norm(back) == pytest.approx(np.pi, abs=1e-12)
    assert min(np.max(np.abs(back - np.pi * k)), np.max(np.abs(back + np.pi * k))) < 1e-12  # +-k: same rotation
    assert_close(rotation_exp(back), r, 1e-14, "exp(log(R)) at pi")


def test_log_batched_and_mixed():
    rng = np.random.default_rng(6)
    vs = rng.normal(size=(4, 5, 3))
    vs *= (rng.uniform(0, np.pi, (4, 5)) / np.linalg.norm(vs, axis=-1))[..., None]
    vs[0, 0] = 0.0
    vs[1, 1] = _unit([-1, 0.2, 0.1]) * (np.pi - 1e-7)
    back = rotation_log(rotation_exp(vs))
    assert back.shape == vs.shape
    assert_close(back, vs, 1e-9, "batched log(exp(v))")


@settings(max_examples=200)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3),
    st.floats(0.0, np.pi),
)
def test_log_exp_property(axis, angle):
    v = _unit(axis) * angle
    r = rotation_exp(v)
    back = rotation_log(r)
    assert_close(rotation_exp(back), r, 1e-13, "exp(log(R))")
    if angle < np.pi - 1e-9:
        assert_close(back, v, 1e-9, "log(exp(v))")


def test_single_quaternion_path_equals_batch_path():
    """quaternion_to_matrix has a float path for one quaternion (per message); same matrices, same errors."""
    import numpy as np
    import pytest

    from coop_dynamics.model.rotations import quaternion_to_matrix

    rng = np.random.default_rng(12)
    quats = rng.normal(size=(50, 4)) * rng.uniform(0.01, 10.0, size=(50, 1))
    batch = quaternion_to_matrix(quats)
    for q, ref in zip(quats, batch):
        got = quaternion_to_matrix(q)
        assert got.shape == (3, 3)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got @ got.T, np.eye(3), atol=1e-14)
    for bad in ([0.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0], [np.inf, 0.0, 0.0, 1.0]):
        with pytest.raises(ValueError, match="zero or not finite"):
            quaternion_to_matrix(np.array(bad))
