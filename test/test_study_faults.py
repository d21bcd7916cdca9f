"""Studies that survive faults: poison tasks, hangs, honest resume, tampered parts, limits, a silent scheduler, Ctrl-C.

The study is test_study.py's small grid (12 quintic moves of 0.5-1 s at 50 ms steps on the
paper's arms, one goal out of reach); the faults are injected through ``run_study(task_fn=...)``.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from core_fixtures import REPO_ROOT

from coop_dynamics.errors import ConfigError, CoopDynamicsError
from coop_dynamics.io.study_store import StudyStore, read_part, read_rows, without_timing, write_rows_atomic
from coop_dynamics.load.study import parse_spec, run_task

SPEC = {
    "name": "faults",
    "config": str(REPO_ROOT / "config" / "paper.yaml"),
    "goals": {"grid": {"dx": [-0.01, 0.0, 5.0], "dy": [0.0, 0.01]}},  # dx = 5 m: out of reach
    "durations": [0.5, 1.0],
    "dt": 0.05,
    "methods": ["zero_internal", "optimal"],
    "weights": {"equal": None},
}
CRASH_ID, HANG_ID = 3, 8


def spec(**changes):
    return parse_spec({**SPEC, **changes}, "test-spec")


def faulty(system, spec_, task):
    """Task 3 ends its worker process (as a segfault or the OOM killer would), task 8 never returns."""
    if task.task_id == CRASH_ID:
        os._exit(13)
    if task.task_id == HANG_ID:
        while True:
            time.sleep(0.005)
    return run_task(system, spec_, task)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    from coop_dynamics.cli.study import run_study

    out = tmp_path_factory.mktemp("serial")
    run_study(spec(), out, workers=0, progress=False, figures=False)
    return out, read_rows(out / "results.csv")


def test_poison_and_hanging_tasks_become_failed_rows_and_the_study_goes_on(serial, tmp_path):
    pytest.importorskip("distributed")
    import cloudpickle

    from coop_dynamics.cli.study import run_study

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers get `faulty` by value
    # (a timeout well above a task's 0.05-0.1 s, even on a loaded machine: only the hang reaches it)
    s = run_study(
        spec(),
        tmp_path,
        workers=2,
        batch_size=4,
        retries=1,
        task_timeout=5.0,
        progress=False,
        figures=False,
        task_fn=faulty,
    )
    rows = read_rows(tmp_path / "results.csv")
    assert s["computed"] == 12 and len(rows) == 24 and s["failed_tasks"] == 1
    failed = {r["task_id"]: r["reason"] for r in rows if r["reason"].startswith(("worker died", "timeout"))}
    assert sorted(failed) == [CRASH_ID, HANG_ID], failed
    assert failed[CRASH_ID].startswith("worker died") and failed[HANG_ID].startswith("timeout")
    assert all(not r["feasible"] for r in rows if r["task_id"] in failed)
    # every other task exactly as serially: none lost with its batch-mates
    keep = [r for r in serial[1] if r["task_id"] not in failed]
    assert without_timing([r for r in rows if r["task_id"] not in failed]) == without_timing(keep)


def test_a_task_stuck_in_compiled_code_ends_its_process():
    # time.sleep is one C call: the TaskTimeout cannot be delivered, the watchdog exits the process
    code = (
        "import time, sys\n"
        "from coop_dynamics.load.study_worker import StudyContext, run_guarded\n"
        "ctx = StudyContext(None, None, '', task_timeout_s=0.3, task_fn=lambda *a: time.sleep(60), hard_exit=True)\n"
        "run_guarded(ctx, None)\n"
    )
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    assert proc.returncode == 70 and time.monotonic() - t0 < 50


def test_resume_refuses_another_config_urdf_code_or_spec_naming_it(tmp_path):
    from coop_dynamics.cli.study import run_study
    from coop_dynamics.load.study_identity import changed_parts, config_sources, study_identity

    config = tmp_path / "paper.yaml"
    text = (REPO_ROOT / "config" / "paper.yaml").read_text()
    config.write_text(text)
    one = {"config": str(config), "goals": {"list": [{"displacement": [0.0, 0.01, 0.0]}]}, "durations": [0.5]}
    run_study(spec(**one), tmp_path / "out", workers=0, progress=False, figures=False)
    config.write_text(text + "\n# a comment changes the bytes\n")
    with pytest.raises(CoopDynamicsError, match="another study: config changed"):
        run_study(spec(**one), tmp_path / "out", workers=0, resume=True, progress=False, figures=False)
    config.write_text(text)  # the same bytes again: accepted, nothing to compute
    assert (
        run_study(spec(**one), tmp_path / "out", workers=0, resume=True, progress=False, figures=False)["computed"] == 0
    )
    store = StudyStore(tmp_path / "out")
    ident = study_identity(spec(**one))
    with pytest.raises(CoopDynamicsError, match="code, kernel changed"):
        store.open(spec(**one), 1, True, {**ident, "code": "0.0.0+other", "kernel": "numpy2"})
    # every URDF file the config reads is part of the identity
    urdf_cfg = tmp_path / "urdf.yaml"
    urdf_cfg.write_text("arms:\n- name: a\n  urdf: {file: arm.urdf, base_link: b, tip_link: t}\n")
    (tmp_path / "arm.urdf").write_text("<robot name='a'/>")
    assert config_sources(urdf_cfg) == [urdf_cfg, tmp_path / "arm.urdf"]
    s = spec(**one)
    s.config = str(urdf_cfg)
    before = study_identity(s)
    (tmp_path / "arm.urdf").write_text("<robot name='b'/>")
    assert changed_parts(before, study_identity(s)) == ["urdf:arm.urdf"]


def test_workers_running_other_code_are_refused(tmp_path):
    distributed = pytest.importorskip("distributed")
    import logging

    from coop_dynamics.cli.study_dask import check_workers, run_dask
    from coop_dynamics.load.study import expand_tasks
    from coop_dynamics.load.study_identity import code_version
    from coop_dynamics.load.study_worker import WorkerMismatch, make_context
    from coop_dynamics.model.config import load_system

    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None, silence_logs=logging.ERROR
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        check_workers(client, code_version())
        with pytest.raises(WorkerMismatch, match="1 of 1 workers run other code than this driver"):
            check_workers(client, "0.0.0+other")
        s = spec(goals={"list": [{"displacement": [0.0, 0.01, 0.0]}]}, durations=[0.5])
        system = load_system(s.config)
        ctx = make_context(system, s, "0.0.0+other")  # a worker that joins later is checked in its batch
        with pytest.raises(WorkerMismatch, match="the driver 0.0.0\\+other"):
            run_dask(client, ctx, expand_tasks(s, system), lambda r: None)


def _raises_on_150(system, spec_, task):
    """Task 150 raises; the others return at once (placeholder rows: what is tested is the scheduling)."""
    from coop_dynamics.load.study import failure_rows

    if task.task_id == 150:
        raise RuntimeError("poison")
    return failure_rows(spec_, task, "placeholder")


def test_a_large_failed_batch_is_split_into_groups_then_single_tasks():
    distributed = pytest.importorskip("distributed")
    import logging

    from coop_dynamics.cli.study_dask import GROUPS_FROM, run_dask, split_failed
    from coop_dynamics.load.study import expand_tasks
    from coop_dynamics.load.study_identity import code_version
    from coop_dynamics.load.study_worker import make_context
    from coop_dynamics.model.config import load_system

    s = spec(goals={"grid": {"dx": {"from": 0.0, "to": 0.01, "num": 300}}}, durations=[0.5])
    tasks = expand_tasks(s)
    assert [len(g) for g in split_failed(tasks)] == [17] * 17 + [11]  # ceil(sqrt(300)) = 18 groups, in order
    assert sum(split_failed(tasks), []) == tasks and split_failed(tasks[: GROUPS_FROM - 1]) == [
        [t] for t in tasks[: GROUPS_FROM - 1]
    ]
    got: list = []
    stats: dict = {}
    ctx = make_context(load_system(s.config), s, code_version(), task_fn=_raises_on_150)
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None, silence_logs=logging.CRITICAL
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        run_dask(client, ctx, tasks, lambda r: got.extend(r["rows"]), attempts=1, batch_size=300, stats=stats)
    # the batch of 300, its 18 groups, the failed group's 17 tasks: 36 batches (one by one: 301), 2 splits
    assert stats["batches"] == 1 + 18 + 17 and stats["split"] == 2 and stats["failed_tasks"] == 1
    by_task = {r["task_id"]: r["reason"] for r in got}
    assert sorted(by_task) == list(range(300)) and len(got) == 300 * len(s.methods)
    assert by_task[150] == "error: RuntimeError: poison" and all(
        v == "placeholder" for k, v in by_task.items() if k != 150
    )


def _rewrite(path: Path, rows, fingerprint: str) -> None:
    write_rows_atomic(path, rows, fingerprint=fingerprint)


def test_resume_checks_every_part_and_recomputes_what_fails(serial, tmp_path):
    import shutil

    from coop_dynamics.cli.study import run_study

    out = tmp_path / "study"
    shutil.copytree(serial[0], out)
    (out / "results.csv").unlink()
    parts = sorted((out / "parts").glob("part-*.csv"))
    fp = parts[0].read_text().split("fingerprint=")[1].split()[0]
    assert len(parts) >= 4
    # 1. a part of another spec (a right hash, another fingerprint)
    _rewrite(parts[0], read_part(parts[0], fp), "0123456789abcdef")
    # 2. a duplicated part
    shutil.copy(parts[1], out / "parts" / "part-9999998-9999999.csv")
    # 3. an out-of-range task id (re-hashed, so only the range check can refuse it)
    rows = read_part(parts[2], fp)
    _rewrite(parts[2], [dict(r, task_id=r["task_id"] + 100) for r in rows], fp)
    # 4. an edited value (the hash no longer matches), 5. a value that does not parse (re-hashed)
    text = parts[3].read_text()
    first = text.splitlines()[2]
    parts[3].write_text(text.replace(first, first.replace(",false,", ",true,").replace(",true,", ",false,", 1), 1))
    if parts[3].read_text() == text:  # no boolean to flip: change a digit of the first float column instead
        parts[3].write_text(text.replace(",0.5,", ",0.6,", 1))
    rows4 = read_part(parts[4], fp) if len(parts) > 4 else None
    if rows4 is not None:
        _rewrite(parts[4], [dict(r, capacity_kg="lots") for r in rows4], fp)
    warnings: list[str] = []
    s = run_study(spec(), out, workers=0, resume=True, progress=False, figures=False, warn=warnings.append)
    text = "\n".join(warnings)
    assert "from another study" in text and "duplicated" in text and "out of range" in text
    assert "edited or truncated" in text and (rows4 is None or "could not convert" in text)
    assert len(s["rejected_parts"]) == len(warnings) == (5 if rows4 is not None else 4)
    assert all(w.startswith("part rejected, its tasks computed again: part-") for w in warnings)
    assert without_timing(read_rows(out / "results.csv")) == without_timing(serial[1])  # nothing tampered merged
    assert len(list((out / "parts" / "rejected").iterdir())) == len(warnings)


def test_a_truncated_part_is_named_not_a_traceback(serial, tmp_path):
    import shutil

    from coop_dynamics.cli.study import run_study

    out = tmp_path / "study"
    shutil.copytree(serial[0], out)
    part = sorted((out / "parts").glob("part-*.csv"))[0]
    part.write_bytes(part.read_bytes()[:-40])
    warnings: list[str] = []
    run_study(spec(), out, workers=0, resume=True, progress=False, figures=False, warn=warnings.append)
    assert warnings == [
        f"part rejected, its tasks computed again: {part.name}: edited or truncated "
        "(its content does not match its hash)"
    ]


def test_spec_limits_are_refused_before_any_work():
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match="goals.grid.dx.num: is 1000000000; at most 1000000"):
        spec(goals={"grid": {"dx": {"from": 0, "to": 1, "num": 10**9}}})
    big = {"from": 0, "to": 1, "num": 1000}
    with pytest.raises(ConfigError, match="expands to 2000000000 tasks; at most 1000000"):
        spec(goals={"grid": {"dx": big, "dy": big, "dz": big}})
    with pytest.raises(ConfigError, match=r"dt: a 1 s task at dt 1e-06 s has 1000001 samples; at most 200000"):
        spec(dt=1e-6)
    with pytest.raises(ConfigError, match=r"GiB in the driver; at most 4 GiB"):
        spec(
            goals={"grid": {"dx": big, "dy": {"from": 0, "to": 1, "num": 500}}},
            methods=["zero_internal", "optimal", "bounded", "best"],
        )
    assert time.monotonic() - t0 < 30  # (generous: nothing was expanded; a built grid would take minutes)


def _cli(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "coop_dynamics", *args], capture_output=True, text=True, cwd=REPO_ROOT, **kw
    )


def test_a_scheduler_that_is_not_dask_is_one_line_exit_2(tmp_path):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    stop = threading.Event()
    conns = []

    def accept():  # accepts TCP and never says a word
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                conns.append(srv.accept()[0])
            except OSError:
                pass

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    try:
        spec_file = REPO_ROOT / "config" / "studies" / "paper_workspace.yaml"
        proc = _cli(
            "study",
            str(spec_file),
            "--out",
            str(tmp_path / "o"),
            "--quiet",
            "--connect-timeout",
            "2",
            "--scheduler",
            f"tcp://127.0.0.1:{srv.getsockname()[1]}",
            timeout=120,
        )
    finally:
        stop.set()
        th.join()
        srv.close()
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no Dask scheduler answered within 2 s" in lines[0], proc.stderr


def test_ctrl_c_of_a_dask_study_prints_one_line(tmp_path):
    pytest.importorskip("distributed")
    import yaml

    spec_file = tmp_path / "spec.yaml"
    spec_file.write_text(
        yaml.safe_dump(
            {
                **SPEC,
                "goals": {
                    "grid": {"dx": {"from": -0.01, "to": 0.01, "num": 6}, "dy": {"from": 0.0, "to": 0.01, "num": 6}}
                },
                "durations": [1.0, 2.0],
                "batch_size": 1,
            }
        )
    )
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "coop_dynamics",
            "study",
            str(spec_file),
            "--out",
            str(out),
            "--workers",
            "2",
            "--quiet",
        ],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list((out / "parts").glob("part-*.csv")):
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole process group
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert proc.returncode == 130 and len(lines) == 1, err
    assert "interrupted" in lines[0] and "--resume continues" in lines[0]
