"""``coop-dynamics retime`` and ``duration-curve``: outputs, the DLCC check, named refusals (exit 2)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from coop_dynamics.cli.main import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PANDAS = os.path.join(ROOT, "config", "two_pandas.yaml")


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("retime") / "run.csv"
    assert main(["simulate", "--duration", "1.0", "--dt", "0.002", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture
def move(tmp_path):
    p = tmp_path / "move.csv"
    p.write_text("dx,dy\n0,0\n0.02,0.02\n")
    return p


def test_retime_trajectory_writes_a_timed_csv_whose_capacity_is_the_payload(paper_run, tmp_path, capsys):
    out = tmp_path / "timed.csv"
    assert (
        main(
            [
                "retime",
                "--trajectory",
                str(paper_run),
                "--payload-mass",
                "20",
                "--method",
                "optimal",
                "--grid",
                "60",
                "--dt",
                "0.002",
                "--out",
                str(out),
                "--json",
            ]
        )
        == 0
    )
    rep = json.loads(capsys.readouterr().out)
    assert rep["feasible"] and rep["capacity_ok"] and rep["capacity_kg"] >= 20 * (1 - 1e-9)
    assert rep["segments"] and all(sg["joint"] for sg in rep["segments"])
    assert main(["capacity", "--trajectory", str(out), "--method", "optimal", "--json"]) == 0
    cap = json.loads(capsys.readouterr().out)
    assert cap["capacity_kg"] == pytest.approx(rep["capacity_kg"], rel=1e-9)
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data[-1, 0] == pytest.approx(rep["duration_s"], rel=1e-12)
    assert np.allclose(np.diff(data[:-1, 0]), 0.002)


def test_retime_path_prints_duration_segments_and_dlcc(move, capsys):
    assert (
        main(
            [
                "retime",
                "--path",
                str(move),
                "--payload-mass",
                "20",
                "--grid",
                "50",
                "--dt",
                "0.005",
                "--ik-samples",
                "201",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "minimal duration (zero_internal, 20 kg object)" in text
    assert "arm2_joint1" in text and "DLCC of the timed trajectory" in text


def test_infeasible_payload_is_a_named_answer(tmp_path, capsys):
    p = tmp_path / "move.csv"
    p.write_text("dx,dz\n0,0\n0.05,0.02\n")
    code = main(
        ["retime", "--config", PANDAS, "--path", str(p), "--payload-mass", "500", "--grid", "20", "--ik-samples", "101"]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "cannot be held even at rest" in err


@pytest.mark.parametrize(
    "args,words",
    [
        (["--payload-mass", "-1"], "payload mass"),
        (["--payload-mass", "5", "--grid", "1"], "grid"),
        (["--payload-mass", "5", "--dt", "0"], "dt"),
        (["--payload-mass", "5", "--ends", "input"], "--ends input"),
        (["--payload-mass", "5", "--weights", "1,2"], "joint_weights"),
    ],
)
def test_bad_arguments_are_one_line_exit_2(move, capsys, args, words):
    assert main(["retime", "--path", str(move), "--ik-samples", "51", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and words in err


def test_bad_path_file_is_one_line(tmp_path, capsys):
    p = tmp_path / "bad.csv"
    p.write_text("a,b\n1,2\n3,4\n")
    assert main(["retime", "--path", str(p), "--payload-mass", "5"]) == 2
    assert "no pose column" in capsys.readouterr().err


def test_duration_curve_json_and_figure(move, tmp_path, capsys):
    png = tmp_path / "curve.png"
    assert (
        main(
            [
                "duration-curve",
                "--path",
                str(move),
                "--masses",
                "5,20",
                "--grid",
                "40",
                "--dt",
                "0.005",
                "--ik-samples",
                "201",
                "--out",
                str(png),
                "--json",
            ]
        )
        == 0
    )
    rep = json.loads(capsys.readouterr().out)
    pts = rep["points"]
    assert len(pts) == 4 and png.stat().st_size > 1000
    for p in pts:
        assert p["feasible"] and p["time_optimal_s"] < p["uniform_s"]
    zi = sorted((p for p in pts if p["method"] == "zero_internal"), key=lambda p: p["mass_kg"])
    assert zi[0]["time_optimal_s"] < zi[1]["time_optimal_s"]


def test_the_ik_commands_pose_path_is_retimed_as_its_waypoints(tmp_path, capsys):
    """``--path`` also takes the ``ik`` command's pose file (t,x,y,z,qx,qy,qz,qw, absolute, here 201 poses of a
    quintic 2 cm move and a hold): its geometry is the same straight move as the two waypoints ``dx``,
    so the minimal duration is the same; a pose file the reader refuses is one line, exit 2."""
    from coop_dynamics import load_system
    from coop_dynamics.dynamics.trajectory import object_move
    from coop_dynamics.io.csvio import POSE_PATH_HEADER
    from coop_dynamics.model.rotations import matrix_to_quaternion

    system = load_system(os.path.join(ROOT, "config", "paper.yaml"))
    path = object_move(system, np.array([0.02, 0.0, 0.0]), np.zeros(3), 1.0, 0.005, 0.2)
    poses = tmp_path / "poses.csv"
    rows = np.column_stack([path.t, path.position, matrix_to_quaternion(path.rotation)])
    np.savetxt(poses, rows, delimiter=",", header=",".join(POSE_PATH_HEADER), comments="")
    waypoints = tmp_path / "waypoints.csv"
    waypoints.write_text("dx\n0\n0.02\n")
    durations = []
    for src in (poses, waypoints):
        args = ["retime", "--path", str(src), "--payload-mass", "20", "--grid", "50", "--ik-samples", "201", "--json"]
        assert main(args) == 0
        durations.append(json.loads(capsys.readouterr().out)["duration_s"])
    assert durations[0] == pytest.approx(durations[1], rel=1e-6)
    assert durations[0] > 0.1

    bad = tmp_path / "bad_poses.csv"
    bad.write_text("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,2\n1,0,0,0,0,0,0,1\n")
    assert main(["retime", "--path", str(bad), "--payload-mass", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "quaternion" in err and "row 1" in err
