"""CLI commands beyond the paper: capacity --method best|bounded, weights, capacity-curve."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from coop_dynamics.cli.main import main
from coop_dynamics.dynamics.simulation import simulate
from coop_dynamics.io.csvio import read_trajectory, write_trajectory
from coop_dynamics.load.capacity import best_capacity, load_capacity
from coop_dynamics.model.config import load_system

CONFIG = str(Path(__file__).resolve().parents[1] / "config" / "paper.yaml")


@pytest.fixture(scope="module")
def run_csv(tmp_path_factory):
    system = load_system(CONFIG)
    path = tmp_path_factory.mktemp("cli") / "run.csv"
    write_trajectory(path, simulate(system, duration=0.4, dt=0.01))
    return system, path


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_capacity_best_and_bounded(run_csv, capsys):
    system, path = run_csv
    traj = read_trajectory(path, system.joint_names)
    best = _json(capsys, ["capacity", "--config", CONFIG, "--trajectory", str(path), "--method", "best", "--json"])
    assert best["method"] == "best"
    assert best["capacity_kg"] == pytest.approx(best_capacity(system, traj.t, traj.q, traj.dq, traj.ddq).capacity_kg)
    opt = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, "optimal").capacity_kg
    assert best["capacity_kg"] >= opt - 1e-6
    bounded = _json(
        capsys,
        [
            "capacity",
            "--config",
            CONFIG,
            "--trajectory",
            str(path),
            "--method",
            "bounded",
            "--force-bound",
            "0",
            "--moment-bound",
            "0",
            "--json",
        ],
    )
    zero = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, "zero_internal").capacity_kg
    assert bounded["method"] == "bounded"
    assert bounded["capacity_kg"] == pytest.approx(zero, rel=1e-6)


def test_weights_command(run_csv, capsys):
    system, path = run_csv
    rep = _json(capsys, ["weights", "--config", CONFIG, "--trajectory", str(path), "--json"])
    traj = read_trajectory(path, system.joint_names)
    w = np.array([rep["weights"][j] for j in system.joint_names])
    recheck = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, "optimal", w)
    assert recheck.capacity_kg == pytest.approx(rep["capacity_kg"], rel=1e-9)
    assert rep["capacity_kg"] >= rep["baseline_capacity_kg"] - 1e-9


def test_capacity_curve_command(run_csv, capsys, tmp_path):
    system, path = run_csv
    png = tmp_path / "curve.png"
    assert (
        main(
            [
                "capacity-curve",
                "--config",
                CONFIG,
                "--trajectory",
                str(path),
                "--force-bounds",
                "0,1,4",
                "--out",
                str(png),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    caps = [float(line.split("best capacity ")[1].split()[0]) for line in out.splitlines() if "best capacity" in line]
    assert len(caps) == 4 and caps == sorted(caps)
    traj = read_trajectory(path, system.joint_names)
    zero = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, "zero_internal").capacity_kg
    assert caps[0] == pytest.approx(zero, rel=1e-5)
    assert png.stat().st_size > 10_000
    assert main(["capacity-curve", "--config", CONFIG, "--trajectory", str(path), "--force-bounds", "a,b"]) == 2
