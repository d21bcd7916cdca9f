"""``coop-dynamics ik`` (coop_dynamics.cli.ik) and the pose-path CSV: an object move in, the joint trajectory
out, read back by ``capacity``; every bad input one line and exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from core_fixtures import REPO_ROOT, assert_close, paper_system

from coop_dynamics.cli.main import main
from coop_dynamics.dynamics.trajectory import object_path_from_joints, quintic_path
from coop_dynamics.errors import TrajectoryError
from coop_dynamics.io.csvio import POSE_PATH_HEADER, read_pose_path, read_trajectory
from coop_dynamics.model.config import load_system
from coop_dynamics.model.kinematics import loop_closure_error, object_pose
from coop_dynamics.model.rotations import matrix_to_quaternion, rotation_exp

PANDAS = str(REPO_ROOT / "config" / "two_pandas.yaml")


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_a_move_of_two_pandas_gives_the_trajectory_that_carries_the_object(tmp_path, capsys):
    """--to: the written joints carry the object along the quintic move (its closed form, not the IK's own
    path), the loop closed; capacity reads the file."""
    out = tmp_path / "traj.csv"
    code, text, err = _run(
        capsys,
        "ik",
        "--config",
        PANDAS,
        "--to",
        "0.04,-0.02,0.03,0,0,0.1",
        "--duration",
        "1",
        "--dt",
        "0.005",
        "--hold",
        "0.2",
        "--out",
        out,
        "--json",
    )
    assert code == 0, err
    report = json.loads(text)
    assert report["samples"] == 241 and report["duration_s"] == pytest.approx(1.2) and report["compiled"]
    assert report["loop_error"] < 1e-10 and report["ik_time_s"] > 0
    system = load_system(PANDAS)
    traj = read_trajectory(out, system.joint_names)
    assert loop_closure_error(system, traj.q) < 1e-10
    p0, r0 = object_pose(system, system.initial_positions)
    want = quintic_path(
        p0, r0, p0 + np.array([0.04, -0.02, 0.03]), rotation_exp(np.array([0, 0, 0.1])) @ r0, 1.0, 0.005, hold=0.2
    )
    got = object_path_from_joints(system, traj)
    assert_close(got.position, want.position, 1e-10, "object position")
    assert_close(got.rotation, want.rotation, 1e-10, "object rotation")
    assert_close(got.velocity, want.velocity, 1e-9, "object twist")
    assert_close(got.acceleration, want.acceleration, 1e-8, "object acceleration")
    code, text, err = _run(capsys, "capacity", "--config", PANDAS, "--trajectory", out, "--method", "optimal", "--json")
    assert code == 0, err
    assert json.loads(text)["capacity_kg"] > 0


def _write_pose_path(path, t, position, rotation):
    quat = matrix_to_quaternion(rotation)
    np.savetxt(
        path, np.column_stack([t, position, quat]), delimiter=",", header=",".join(POSE_PATH_HEADER), comments=""
    )


def test_a_pose_path_csv_gives_the_same_joints_as_the_move(tmp_path, capsys):
    """--path: poses only (rates by differences) -> the same joints as --to (O(dt^2): the rates enter only the
    predictor and dq, ddq)."""
    system = paper_system()
    p0, r0 = object_pose(system, system.initial_positions)
    path = quintic_path(p0, r0, p0 + np.array([0.02, 0.01, 0.0]), rotation_exp(np.array([0, 0, 0.05])) @ r0, 1.0, 0.002)
    poses = tmp_path / "poses.csv"
    _write_pose_path(poses, path.t, path.position, path.rotation)
    t, pos, rot = read_pose_path(poses)
    assert_close(pos, path.position, 1e-15, "position")
    assert_close(rot, path.rotation, 1e-15, "rotation")
    for name, extra in (
        ("a.csv", ["--path", poses]),
        ("b.csv", ["--to", "0.02,0.01,0,0,0,0.05", "--duration", "1", "--dt", "0.002"]),
    ):
        code, _, err = _run(capsys, "ik", "--out", tmp_path / name, *extra)
        assert code == 0, err
    a = read_trajectory(tmp_path / "a.csv", system.joint_names)
    b = read_trajectory(tmp_path / "b.csv", system.joint_names)
    assert_close(a.q, b.q, 1e-11, "q")
    assert_close(a.dq[2:-2], b.dq[2:-2], 1e-4, "dq (differences)", scale=np.max(np.abs(b.dq)))


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--to", "0.1,0,0,0,0,0", "--path", "x.csv"], "one of them"),
        ([], "one of them"),
        (["--to", "0.1,0,0"], "--to: expected 6"),
        (["--to", "a,0,0,0,0,0"], "--to: expected 6"),
        (["--to", "0,0,0.1,0,0,0"], "moves in a plane"),
        (["--to", "0,0.1,0,0,0,0", "--dt", "0"], "--dt must be"),
        (["--to", "0,0.1,0,0,0,0", "--duration", "200", "--dt", "0.001"], "at most 100000"),
        (["--to", "0,0.1,0,0,0,0", "--from-pose", "0,0,0,0,0,0,2"], "length 1"),
        (["--to", "0,1.5,0,0,0,0", "--duration", "1", "--dt", "0.05"], "out of reach of arm 'arm1'"),
        (["--path", "missing.csv"], "cannot read"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, needle):
    code, out, err = _run(
        capsys, "ik", "--out", tmp_path / "o.csv", *[str(tmp_path / a) if a.endswith(".csv") else a for a in argv]
    )
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert not (tmp_path / "o.csv").exists()


def test_a_panda_move_past_a_joint_stop_is_refused(tmp_path, capsys):
    code, _, err = _run(
        capsys,
        "ik",
        "--config",
        PANDAS,
        "--to",
        "0,0,-0.3,0,0,0",
        "--duration",
        "1",
        "--dt",
        "0.01",
        "--out",
        tmp_path / "o.csv",
    )
    assert code == 2 and "panda_joint6" in err and "upper limit 215.00 deg" in err
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize(
    "content, needle",
    [
        ("t,x,y,z,qx,qy,qz\n0,0,0,0,0,0,0\n", "missing column 'qw'"),
        ("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n", "at least two rows"),
        ("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n0,0,0,0,0,0,0,1\n", "time must increase (row 2)"),
        ("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n1,0,0,0,0,0,0,0.5\n", "row 2: the quaternion"),
    ],
)
def test_bad_pose_paths_are_named(tmp_path, content, needle):
    path = tmp_path / "p.csv"
    path.write_text(content)
    with pytest.raises(TrajectoryError) as info:
        read_pose_path(path)
    assert needle in str(info.value)
