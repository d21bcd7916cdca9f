"""The typed capacity query's field checks (coop_dynamics.control.capacity_query) and the
JointTrajectory conversion (msg_adapters.joint_trajectory), in process; the service itself is
tested on a running id_node in test/ros/test_id_node_typed.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coop_dynamics.control.capacity_query import QUERY_METHODS, CapacityQueryRefused, checked_query, typed_fields
from coop_dynamics.model.config import default_config_path, load_system

trajectory_msgs = pytest.importorskip("trajectory_msgs.msg")  # the ROS wheels (test/ros covers CI)

from msg_adapters import InvalidJointTrajectory, joint_trajectory_from_msg, joint_trajectory_msg  # noqa: E402


@pytest.fixture(scope="module")
def paper():
    return load_system(default_config_path())


def test_empty_fields_take_the_node_settings(paper):
    q = checked_query(paper, "", [], "", "optimal", np.full(paper.dof, 2.0), "point")
    assert (q.method, q.payload) == ("optimal", "point")
    assert q.weights.tolist() == [2.0] * 6
    assert q.key == ("optimal", (2.0,) * 6, "point")
    q = checked_query(paper, "best", [1, 2, 3, 4, 5, 6], "object", "optimal", np.ones(6), "point")
    assert (q.method, q.payload, q.weights.tolist()) == ("best", "object", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert set(QUERY_METHODS) == {"zero_internal", "optimal", "zero_internal_inertial", "bounded", "best"}


@pytest.mark.parametrize(
    "fields, start",
    [
        (("fastest", [], ""), "method: 'fastest' is not one of"),
        (("", [1.0] * 5, ""), "weights: 5 given, the system has 6 joints"),
        (("", [1.0, 1.0, -1.0, 1.0, 1.0, 1.0], ""), "weights: arm1_joint3: -1.0 is outside"),
        (("", [1.0, float("nan"), 1.0, 1.0, 1.0, 1.0], ""), "weights: arm1_joint2: nan"),
        (("", [1e10] + [1.0] * 5, ""), "weights: arm1_joint1: 10000000000.0"),
        (("", [], "heavy"), "payload: 'heavy' is not one of object, point"),
    ],
)
def test_bad_fields_are_named(paper, fields, start):
    with pytest.raises(CapacityQueryRefused) as info:
        checked_query(paper, *fields, "zero_internal", np.ones(6), "object")
    assert str(info.value).startswith(start), str(info.value)
    assert info.value.field == start.split(":")[0]


def test_typed_fields_of_a_report():
    report = {
        "capacity_kg": 21.7,
        "feasible": True,
        "limiting_joint": "arm2_joint1",
        "limiting_time_s": 1.77,
        "limiting_bound": "max",
        "minimum_kg": 0.0,
        "method": "zero_internal",
        "payload": "object",
        "samples": 2001,
        "reason": "",
    }
    assert typed_fields(report) == report
    infeasible = typed_fields(
        {
            "capacity_kg": None,
            "feasible": False,
            "limiting_joint": None,
            "limiting_time_s": None,
            "limiting_bound": None,
            "minimum_kg": 0.0,
            "method": "optimal",
            "payload": "point",
            "samples": 3,
            "reason": "too weak",
        }
    )
    assert math.isnan(infeasible["capacity_kg"]) and math.isnan(infeasible["limiting_time_s"])
    assert (infeasible["limiting_joint"], infeasible["limiting_bound"], infeasible["reason"]) == ("", "", "too weak")


def _arrays(n=4, width=6):
    t = np.arange(n) * 0.01
    rng = np.random.default_rng(3)
    return t, rng.standard_normal((n, width)), rng.standard_normal((n, width)), rng.standard_normal((n, width))


def test_joint_trajectory_by_name_any_order_extra_ignored():
    names = [f"j{k}" for k in range(6)]
    t, q, dq, ddq = _arrays()
    order = [5, 4, 3, 0, 1, 2]
    extra = np.full((4, 1), 9.0)
    msg = joint_trajectory_msg(
        [names[j] for j in order] + ["gripper"], t, *(np.hstack([a[:, order], extra]) for a in (q, dq, ddq))
    )
    t2, q2, dq2, ddq2 = joint_trajectory_from_msg(msg, names)
    np.testing.assert_allclose(t2, t, rtol=0, atol=1e-9)  # time_from_start carries nanoseconds
    for got, want in ((q2, q), (dq2, dq), (ddq2, ddq)):
        assert np.array_equal(got, want)


@pytest.mark.parametrize(
    "spoil, field, index",
    [
        (lambda m: setattr(m.points[2], "velocities", list(m.points[2].velocities)[:-1]), "points.velocities", 2),
        (lambda m: setattr(m.points[1], "accelerations", []), "points.accelerations", 1),
        (
            lambda m: setattr(m.points[0], "positions", [float("inf")] + list(m.points[0].positions)[1:]),
            "points.positions",
            0,
        ),
        (lambda m: setattr(m.points[3], "time_from_start", m.points[1].time_from_start), "points.time_from_start", 3),
        (lambda m: setattr(m, "joint_names", ["j0", "j0", "j2", "j3", "j4", "j5"]), "joint_names", 1),
        (lambda m: setattr(m, "joint_names", ["x", "j1", "j2", "j3", "j4", "j5"]), "joint_names", None),
        (lambda m: setattr(m, "points", m.points[:1]), "points", None),
    ],
)
def test_bad_joint_trajectories_are_named(spoil, field, index):
    names = [f"j{k}" for k in range(6)]
    msg = joint_trajectory_msg(names, *_arrays())
    spoil(msg)
    with pytest.raises(InvalidJointTrajectory) as info:
        joint_trajectory_from_msg(msg, names)
    assert info.value.field == field and info.value.index == index, str(info.value)


def test_too_many_points():
    names = [f"j{k}" for k in range(6)]
    msg = joint_trajectory_msg(names, *_arrays(n=5))
    with pytest.raises(InvalidJointTrajectory, match="5 points: more than 4"):
        joint_trajectory_from_msg(msg, names, max_points=4)
