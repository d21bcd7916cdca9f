"""coop_dynamics.io.csvio (the CSV contract) and coop_dynamics.cli.main (simulate -> inverse -> capacity)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from core_fixtures import PAPER_YAML, REPO_ROOT, paper_system

from coop_dynamics.cli.main import main
from coop_dynamics.dynamics.simulation import Trajectory, simulate
from coop_dynamics.errors import TrajectoryError
from coop_dynamics.io.csvio import read_torques, read_trajectory, write_torques, write_trajectory
from coop_dynamics.load.capacity import load_capacity
from coop_dynamics.load.inverse import inverse_dynamics

NAMES = paper_system().joint_names


def _random_trajectory(n=7):
    rng = np.random.default_rng(80)
    t = np.cumsum(rng.uniform(1e-4, 0.1, n))
    q, dq, ddq = rng.normal(size=(3, n, 6)) * np.array([1.0, 1e-300, 1e300, 3.14159, -1e-5, 7.0])
    q[0, 0], dq[1, 1], ddq[2, 2] = np.pi, -0.0, 5e-324  # a denormal survives too
    return Trajectory(t, q, dq, ddq, NAMES)


# --------------------------------------------------------------------------- CSV


def test_csv_round_trip_is_exact(tmp_path):
    traj = _random_trajectory()
    path = tmp_path / "sub" / "run.csv"  # the folder is created
    write_trajectory(path, traj)
    back = read_trajectory(path, NAMES)
    for name in ("t", "q", "dq", "ddq"):
        assert np.array_equal(getattr(back, name), getattr(traj, name)), name
    assert back.joint_names == NAMES
    write_torques(tmp_path / "tau.csv", traj.t, traj.q, NAMES)
    t, tau = read_torques(tmp_path / "tau.csv", NAMES)
    assert np.array_equal(t, traj.t) and np.array_equal(tau, traj.q)


def test_header_order(tmp_path):
    path = tmp_path / "run.csv"
    write_trajectory(path, _random_trajectory(3))
    header = path.read_text().splitlines()[0].split(",")
    expected = (
        ["t"]
        + [f"q.arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
        + [f"dq.arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
        + [f"ddq.arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
    )
    assert header == expected
    write_torques(tmp_path / "tau.csv", np.zeros(1), np.zeros((1, 6)), NAMES)
    assert (tmp_path / "tau.csv").read_text().splitlines()[0].split(",") == ["t"] + [
        f"tau.arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)
    ]


def _table(path):
    lines = path.read_text().splitlines()
    return lines[0].split(","), [line.split(",") for line in lines[1:]]


def _write_table(path, header, rows):
    path.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")


def test_columns_are_matched_by_name(tmp_path):
    traj = _random_trajectory()
    path = tmp_path / "run.csv"
    write_trajectory(path, traj)
    header, rows = _table(path)
    order = np.random.default_rng(81).permutation(len(header))
    _write_table(path, [header[i] for i in order] + ["comment"], [[r[i] for i in order] + ["1"] for r in rows])
    back = read_trajectory(path, NAMES)
    assert np.array_equal(back.q, traj.q) and np.array_equal(back.ddq, traj.ddq) and np.array_equal(back.t, traj.t)


def test_missing_column_is_named(tmp_path):
    path = tmp_path / "run.csv"
    write_trajectory(path, _random_trajectory())
    header, rows = _table(path)
    k = header.index("dq.arm2_joint1")
    _write_table(path, header[:k] + header[k + 1 :], [r[:k] + r[k + 1 :] for r in rows])
    with pytest.raises(TrajectoryError, match=r"missing column 'dq\.arm2_joint1'") as info:
        read_trajectory(path, NAMES)
    assert str(path) in str(info.value)
    write_torques(path, np.zeros(2), np.zeros((2, 6)), NAMES)
    header, rows = _table(path)
    _write_table(path, header[:-1], [r[:-1] for r in rows])
    with pytest.raises(TrajectoryError, match=r"tau\.arm2_joint3"):
        read_torques(path, NAMES)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_value_names_the_row(tmp_path, bad):
    path = tmp_path / "run.csv"
    write_trajectory(path, _random_trajectory())
    header, rows = _table(path)
    rows[2][5] = bad
    _write_table(path, header, rows)
    with pytest.raises(TrajectoryError, match=r"non-finite value in data row 3"):
        read_trajectory(path, NAMES)


@pytest.mark.parametrize("t2", ["0.05", "0.2"], ids=["decreasing", "repeated"])
def test_time_must_increase(tmp_path, t2):
    path = tmp_path / "run.csv"
    traj = _random_trajectory()
    traj.t[:] = np.arange(len(traj.t)) * 0.1
    write_trajectory(path, traj)
    header, rows = _table(path)
    rows[3][0] = t2  # t = 0, 0.1, 0.2, <0.05 or 0.2>, 0.4, ...
    _write_table(path, header, rows)
    with pytest.raises(TrajectoryError, match=r"time must increase \(row 4\)"):
        read_trajectory(path, NAMES)


@pytest.mark.parametrize(
    "content,needle",
    [
        (None, "cannot read"),
        ("t,q.a\n", "no rows"),
        ("t,q.arm1_joint1\n0.0,abc\n", "not a numeric CSV"),
        ("t,q.arm1_joint1\n0.0,1.0,2.0\n", "column names"),
    ],
)
def test_other_malformed_files(tmp_path, content, needle):
    path = tmp_path / "run.csv"
    if content is not None:
        path.write_text(content)
    with pytest.raises(TrajectoryError, match=needle):
        read_trajectory(path, NAMES)


# --------------------------------------------------------------------------- CLI


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """simulate -> inverse -> capacity through main(), in process."""
    d = tmp_path_factory.mktemp("cli")
    run = d / "run.csv"
    tau = d / "tau.csv"
    assert (
        main(
            ["simulate", "--config", str(PAPER_YAML), "--duration", "0.1", "--dt", "0.01", "--out", str(run), "--quiet"]
        )
        == 0
    )
    assert (
        main(
            [
                "inverse",
                "--config",
                str(PAPER_YAML),
                "--trajectory",
                str(run),
                "--method",
                "optimal",
                "--weights",
                "1,2,1,1,0.5,1",
                "--out",
                str(tau),
                "--quiet",
            ]
        )
        == 0
    )
    return d, run, tau


def test_cli_simulate_writes_the_simulation(cli_run):
    _, run, _ = cli_run
    system = paper_system()
    traj = read_trajectory(run, system.joint_names)
    ref = simulate(system, None, 0.1, 0.01)
    assert len(traj) == 11
    assert np.array_equal(traj.t, ref.t) and np.array_equal(traj.q, ref.q)
    assert np.array_equal(traj.dq, ref.dq) and np.array_equal(traj.ddq, ref.ddq)


def test_cli_inverse_writes_the_inverse_dynamics(cli_run):
    _, run, tau_path = cli_run
    system = paper_system()
    traj = read_trajectory(run, system.joint_names)
    t, tau = read_torques(tau_path, system.joint_names)
    ref = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "optimal", [1, 2, 1, 1, 0.5, 1])
    assert np.array_equal(t, traj.t)
    np.testing.assert_allclose(tau, ref.tau, rtol=0, atol=1e-15)


@pytest.mark.parametrize("method,payload", [("zero_internal", None), ("optimal", "point")])
def test_cli_capacity_json(cli_run, capsys, method, payload):
    _, run, _ = cli_run
    capsys.readouterr()
    argv = ["capacity", "--config", str(PAPER_YAML), "--trajectory", str(run), "--method", method, "--json", "--quiet"]
    if payload:
        argv += ["--payload", payload]
    assert main(argv) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    doc = json.loads(out[0])
    assert {"capacity_kg", "method", "limiting_joint", "limiting_time_s", "payload"} <= set(doc)
    system = paper_system()
    traj = read_trajectory(run, system.joint_names)
    ref = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, method, None, payload)
    assert doc["capacity_kg"] == pytest.approx(ref.capacity_kg, rel=1e-12)
    assert doc["method"] == method and doc["payload"] == (payload or "object")
    assert doc["limiting_joint"] == ref.limiting_joint and doc["limiting_time_s"] == ref.limiting_time_s
    assert doc["feasible"] is True and doc["samples"] == 11


def test_cli_as_a_module_in_a_subprocess(cli_run, capsys):
    _, run, _ = cli_run
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "coop_dynamics",
            "capacity",
            "--config",
            str(PAPER_YAML),
            "--trajectory",
            str(run),
            "--method",
            "optimal",
            "--json",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=str(REPO_ROOT),
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    capsys.readouterr()
    assert (
        main(["capacity", "--config", str(PAPER_YAML), "--trajectory", str(run), "--method", "optimal", "--json"]) == 0
    )
    assert doc == json.loads(capsys.readouterr().out)


def _bad_inputs(d, run):
    bad_yaml = d / "bad.yaml"
    bad_yaml.write_text("arms: [1, 2\nname: x\n")
    broken = d / "broken.csv"
    header, rows = _table(run)
    _write_table(broken, header[:-1], [r[:-1] for r in rows])
    header_only = d / "header_only.csv"
    header_only.write_text(",".join(header) + "\n")
    cfg = ["--config", str(PAPER_YAML)]
    return {
        "missing config": [
            "simulate",
            "--config",
            str(d / "nope.yaml"),
            "--duration",
            "0.01",
            "--out",
            str(d / "x.csv"),
        ],
        "bad YAML": ["capacity", "--config", str(bad_yaml), "--trajectory", str(run)],
        "wrong weights count": [
            "inverse",
            *cfg,
            "--trajectory",
            str(run),
            "--method",
            "optimal",
            "--weights",
            "1,2",
            "--out",
            str(d / "t.csv"),
        ],
        "non-numeric weights": [
            "capacity",
            *cfg,
            "--trajectory",
            str(run),
            "--method",
            "optimal",
            "--weights",
            "1,a,3",
        ],
        "missing trajectory": ["capacity", *cfg, "--trajectory", str(d / "none.csv")],
        "missing column": ["inverse", *cfg, "--trajectory", str(broken), "--out", str(d / "t.csv")],
        "negative duration": ["simulate", *cfg, "--duration", "-1", "--out", str(d / "x.csv")],
        "output is a folder": ["inverse", *cfg, "--trajectory", str(run), "--out", str(d)],
        "header only": ["capacity", *cfg, "--trajectory", str(header_only)],
    }


@pytest.mark.parametrize(
    "case",
    [
        "missing config",
        "bad YAML",
        "wrong weights count",
        "non-numeric weights",
        "missing trajectory",
        "missing column",
        "negative duration",
        "output is a folder",
        "header only",
    ],
)
def test_cli_bad_input_exits_2_with_one_line(cli_run, capsys, case):
    d, run, _ = cli_run
    argv = _bad_inputs(d, run)[case]
    capsys.readouterr()
    assert main(argv + ["--quiet"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"coop-dynamics {argv[0]}: error: "), err


@pytest.mark.parametrize("case", ["missing config", "header only"])
def test_cli_bad_input_in_a_subprocess_has_no_traceback(cli_run, case):
    """The real process: nothing else (warnings, tracebacks) reaches stderr."""
    d, run, _ = cli_run
    argv = _bad_inputs(d, run)[case]
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    p = subprocess.run(
        [sys.executable, "-m", "coop_dynamics", *argv, "--quiet"], capture_output=True, text=True, env=env, timeout=120
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert p.stderr.startswith(f"coop-dynamics {argv[0]}: error: ")
