"""``coop-dynamics study``: spec, tasks, the result table, Dask (a 2-worker LocalCluster), faults, resume.

The grid is small (a dozen 0.5-1 s quintic moves at 50 ms steps, one goal out of reach); the
cluster is started once for the module and used through its scheduler address, as
``--scheduler`` does.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from core_fixtures import REPO_ROOT, paper_system

from coop_dynamics.errors import ConfigError, CoopDynamicsError
from coop_dynamics.io.study_store import StudyStore, read_rows, without_timing
from coop_dynamics.load.study import COLUMNS, expand_tasks, parse_spec, run_task

SPEC = {
    "name": "test",
    "config": str(REPO_ROOT / "config" / "paper.yaml"),
    "goals": {"grid": {"dx": [-0.01, 0.0, 5.0], "dy": [0.0, 0.01]}},  # dx = 5 m: out of reach
    "durations": [0.5, 1.0],
    "dt": 0.05,
    "methods": ["zero_internal", "optimal"],
    "zero_internal_splits": ["equal", "pseudo_inverse"],
    "weights": {"equal": None},
}


def spec(**changes):
    return parse_spec({**SPEC, **changes}, "test-spec")


@pytest.fixture(scope="module")
def serial_rows(tmp_path_factory):
    from coop_dynamics.cli.study import run_study

    out = tmp_path_factory.mktemp("serial")
    summary = run_study(spec(), out, workers=0, progress=False, figures=False)
    assert summary["computed"] == summary["tasks"] == 12
    return read_rows(out / "results.csv")


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    import logging

    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR
    ) as c:
        yield c


def test_spec_errors_name_the_key():
    with pytest.raises(ConfigError, match="methods"):
        spec(methods=["fast"])
    with pytest.raises(ConfigError, match="goals.grid.dq"):
        spec(goals={"grid": {"dq": [0.0]}})
    with pytest.raises(ConfigError, match="durations"):
        spec(durations=[0.0])
    with pytest.raises(ConfigError, match="weights.heavy"):
        expand_tasks(spec(weights={"heavy": [1.0, 2.0]}), paper_system())
    s = spec(durations={"from": 0.5, "to": 1.0, "num": 3})
    assert s.durations == [0.5, 0.75, 1.0]
    assert spec(goals={"list": [{"displacement": [0, -0.01, 0]}]}).goals == [(0.0, -0.01, 0.0, 0.0, 0.0, 0.0)]


def _planner(tasks, s_per_sample, target_s, per_worker=2):
    from coop_dynamics.cli.study_dask import BatchPlanner

    p = BatchPlanner(tasks, dt=0.05, target_s=target_s, per_worker=per_worker)
    p.observe(tasks[:1], s_per_sample * (tasks[0].duration / 0.05 + 1))
    return p


def test_tasks_and_batches():
    from coop_dynamics.cli.study_dask import BatchPlanner

    tasks = expand_tasks(spec(), paper_system())
    assert [t.task_id for t in tasks] == list(range(12))
    assert tasks[0].duration == 0.5 and tasks[6].duration == 1.0
    many = sorted(tasks * 50, key=lambda t: -t.duration)  # 300 moves of 1 s (21 samples), 300 of 0.5 s (11)
    assert len(BatchPlanner(many, 0.05).next_batch(2)) == 1  # nothing measured yet: one task
    p = _planner(many, 1e-3, target_s=1.0)  # 1 ms per sample: 21 ms a 1 s move, 9.6 s of work in all
    sizes = []
    while p:
        sizes.append(len(p.next_batch(2)))
    assert sizes[0] == 47  # 1 s of measured work (47 x 21 ms), the target
    assert sizes[-1] == 1 and sum(sizes) == 600 and max(sizes[len(sizes) // 2 :]) < 47  # shrinking at the end
    # planned from the worker count given: the work left over 2 batches per worker, when below the target
    assert len(_planner(many, 1e-3, target_s=1.0).next_batch(40)) == 5  # 9.6 s / 80 = 0.12 s: 5 x 21 ms
    assert len(_planner(many, 1e-3, target_s=1.0).next_batch(1000)) == 1


def test_unreachable_goal_is_a_row_with_its_reason(serial_rows):
    assert len(serial_rows) == 12 * 3
    assert list(serial_rows[0]) == list(COLUMNS)
    far = [r for r in serial_rows if r["dx"] == 5.0]
    assert far and all(not r["feasible"] and np.isnan(r["capacity_kg"]) for r in far)
    assert all(
        r["reason"].startswith("trajectory: InverseKinematicsError") and "out of reach" in r["reason"] for r in far
    )
    near = [r for r in serial_rows if r["dx"] != 5.0]
    # within reach: a capacity, or the envelope's reason (a fast move no payload allows)
    assert all(r["feasible"] or "envelope" in r["reason"] for r in near)
    finite = [r for r in near if r["feasible"] and np.isfinite(r["capacity_kg"])]
    assert len(finite) >= 12 and all(r["capacity_kg"] > 0 and r["limiting_joint"] for r in finite)
    still = [r for r in near if r["dx"] == r["dy"] == 0.0]  # no move: the bearings carry everything
    assert still and all(r["capacity_kg"] == np.inf and "do not grow" in r["reason"] for r in still)
    # optimal carries at least what either zero-internal split carries
    by = {(r["task_id"], r["method"], r["split"]): r["capacity_kg"] for r in finite}
    for (tid, m, _sp), cap in by.items():
        if m == "optimal":
            assert cap >= by[(tid, "zero_internal", "equal")] and cap >= by[(tid, "zero_internal", "pseudo_inverse")]


def test_infeasible_payload_is_a_row(tmp_path):
    # a fast move that no payload allows: the capacity's own reason, not an exception
    s = spec(goals={"list": [{"displacement": [0.1, 0.1, 0.0]}]}, durations=[0.3])
    rows = run_task(paper_system(), s, expand_tasks(s)[0])
    assert all(not r["feasible"] and "envelope" in r["reason"] for r in rows), [r["reason"] for r in rows]


def test_dask_equals_serial_exactly(cluster, serial_rows, tmp_path):
    from coop_dynamics.cli.study import run_study

    summary = run_study(spec(), tmp_path, scheduler=cluster.scheduler_address, progress=False, figures=False)
    assert summary["workers"] == 2 and summary["computed"] == 12
    rows = read_rows(tmp_path / "results.csv")
    assert without_timing(rows) == without_timing(serial_rows)
    assert all(r["compute_time_s"] > 0 for r in rows)


def test_worker_killed_mid_study_loses_only_in_flight_tasks(cluster, serial_rows, tmp_path):
    from distributed import Client

    from coop_dynamics.cli.study import run_study

    with Client(cluster.scheduler_address) as client:
        pids = list(client.run(os.getpid).values())
        parts = tmp_path / "parts"
        killed = []

        def kill_when_first_part_is_written():
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and not (parts.is_dir() and any(parts.glob("part-*.csv"))):
                time.sleep(0.01)
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

        th = threading.Thread(target=kill_when_first_part_is_written, daemon=True)
        th.start()
        summary = run_study(spec(), tmp_path, client=client, batch_size=1, progress=False, figures=False)
        th.join()
    assert killed and summary["computed"] == 12
    assert without_timing(read_rows(tmp_path / "results.csv")) == without_timing(serial_rows)


def test_interrupted_study_resumes_without_recomputing(serial_rows, tmp_path):
    from coop_dynamics.cli.study import run_study

    calls = []

    def interrupted(system, spec_, task):
        calls.append(task.task_id)
        if len(calls) == 5:
            raise KeyboardInterrupt  # Ctrl-C in the middle of the third batch
        return run_task(system, spec_, task)

    with pytest.raises(KeyboardInterrupt):
        run_study(spec(), tmp_path, workers=0, batch_size=2, progress=False, figures=False, task_fn=interrupted)
    done = {r["task_id"] for r in StudyStore(tmp_path).rows()}
    assert done == {6, 7, 8, 9}  # the two finished batches: longest tasks (1 s moves) first
    assert not (tmp_path / "results.csv").exists()
    with pytest.raises(CoopDynamicsError, match="--resume"):
        run_study(spec(), tmp_path, workers=0, progress=False, figures=False)
    with pytest.raises(CoopDynamicsError, match="another study: spec changed"):
        run_study(spec(durations=[0.5]), tmp_path, workers=0, resume=True, progress=False, figures=False)
    seen = []
    summary = run_study(
        spec(),
        tmp_path,
        workers=0,
        resume=True,
        progress=False,
        figures=False,
        task_fn=lambda s, sp, t: (seen.append(t.task_id), run_task(s, sp, t))[1],
    )
    assert summary["skipped"] == 4 and summary["computed"] == 8
    assert sorted(seen) == [0, 1, 2, 3, 4, 5, 10, 11]
    assert without_timing(read_rows(tmp_path / "results.csv")) == without_timing(serial_rows)


def test_cli_study_writes_table_and_figures(tmp_path, capsys):
    import yaml

    from coop_dynamics.cli.main import main

    spec_file = tmp_path / "spec.yaml"
    spec_file.write_text(
        yaml.safe_dump(
            {
                **SPEC,
                "config": str(REPO_ROOT / "config" / "paper.yaml"),
                "goals": {"grid": {"dx": [-0.01, 0.0], "dy": [0.0, 0.01]}},
            }
        )
    )
    out = tmp_path / "out"
    assert main(["study", str(spec_file), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "8 tasks computed" in text and "results.csv" in text
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs == ["capacity_map_0.5s.png", "capacity_map_1s.png", "capacity_vs_duration.png"]
    assert main(["study", str(spec_file), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["study", str(tmp_path / "missing.yaml"), "--out", str(out)]) == 2
    assert "cannot read the study spec" in capsys.readouterr().err


def test_missing_dask_is_a_clear_error(monkeypatch):
    import sys

    from coop_dynamics.cli.study import dask_client

    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(CoopDynamicsError, match=r"coop_dynamics\[study\]"):
        dask_client(None, 2)


def test_paper_study_spec_reads(tmp_path):
    from coop_dynamics.cli.study import read_spec

    s = read_spec(REPO_ROOT / "config" / "studies" / "paper_durations.yaml")
    assert s.motion == "forward" and Path(s.config).name == "paper.yaml" and 2.0 in s.durations
    tasks = expand_tasks(s, paper_system())
    two = next(t for t in tasks if t.duration == 2.0)
    rows = run_task(paper_system(), s, two)
    caps = {(r["method"], r["split"]): r["capacity_kg"] for r in rows}
    assert caps[("zero_internal", "equal")] == pytest.approx(21.71, abs=0.01)  # README's paper table
    assert caps[("optimal", "")] == pytest.approx(106.79, abs=0.01)
    assert read_spec(REPO_ROOT / "config" / "studies" / "paper_workspace.yaml").motion == "quintic"


def test_readme_spec_example_reads():
    import re

    import yaml

    text = (REPO_ROOT / "docs" / "studies.md").read_text()
    block = next(b for b in re.findall(r"```yaml\n(.*?)```", text, re.S) if "goals:" in b)
    s = parse_spec(yaml.safe_load(block), "README", REPO_ROOT / "config" / "studies")
    tasks = expand_tasks(s, paper_system())
    assert len(tasks) == 2 * 2 * 3 * (5 * 3) and len(s.methods) == 5
    row = run_task(paper_system(), s, next(t for t in tasks if t.goal[:2] == (0.0, 0.0) and t.duration == 3.0))
    assert [r["method"] for r in row] == ["zero_internal", "zero_internal", "optimal", "bounded", "best"]
