"""``coop-dynamics study SPEC.yaml --out DIR``: a capacity study, serially or on Dask.

    coop-dynamics study config/studies/paper_durations.yaml --out study_out/       # local cluster, one worker per core
    coop-dynamics study SPEC.yaml --out DIR --scheduler tcp://127.0.0.1:8786      # an existing Dask cluster
    coop-dynamics study SPEC.yaml --out DIR --resume                              # continue an interrupted study
    coop-dynamics study SPEC.yaml --out DIR --workers 0                           # in this process, no Dask

Tasks (:mod:`coop_dynamics.load.study`) go to the workers in batches sized by their measured
cost (:mod:`coop_dynamics.cli.study_dask`: the context sent once, poison tasks isolated, the
workers' code checked); each finished batch is written at once as one CSV part
(:mod:`coop_dynamics.io.study_store`), so an interrupted study loses only the batches in flight
and ``--resume`` computes only what is missing, after checking every part. ``--task-timeout``
(or the spec's ``task_timeout_s``) makes a task that runs longer a failed row. Dask (``dask``,
``distributed``, with ``bokeh`` for the dashboard and ``pyarrow`` for ``--format parquet``) is
the optional extra ``study``: ``pip install 'coop_dynamics[study]'``.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable

from coop_dynamics.cli.study_dask import BatchPlanner, check_workers, dask_client, run_dask
from coop_dynamics.errors import ConfigError
from coop_dynamics.io.progress import TaskProgress
from coop_dynamics.io.study_store import FORMATS, StudyStore
from coop_dynamics.load.study import GOAL_AXES, StudySpec, StudyTask, expand_tasks, parse_spec
from coop_dynamics.load.study_identity import study_identity
from coop_dynamics.load.study_refine import Refinement
from coop_dynamics.load.study_worker import make_context, run_context_batch
from coop_dynamics.model.config import load_system


def read_spec(path: str | Path) -> StudySpec:
    """A study spec file (YAML); ``config`` is relative to the spec's folder."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError("<file>", f"cannot read the study spec ({exc.strerror or exc})", str(path)) from None
    except yaml.YAMLError as exc:
        raise ConfigError("<file>", f"not valid YAML ({exc})", str(path)) from None
    return parse_spec(data, str(path), path.resolve().parent)


def machine_workers() -> int:
    """Cores this process may use (the local cluster's default size)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_study(
    spec: StudySpec,
    out: str | Path,
    *,
    resume: bool = False,
    scheduler: str | None = None,
    workers: int | None = None,
    batch_size: int | None = None,
    retries: int = 2,
    progress: bool = True,
    figures: bool = True,
    client=None,
    task_timeout: float | None = None,
    fmt: str = "csv",
    connect_timeout: float = 20.0,
    target_batch_s: float = 2.0,
    task_fn: Callable | None = None,
    warn: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run (or continue) a study into ``out``; return its summary (also what the CLI prints, and study.json's ``run``).

    ``workers`` 0 runs in this process without Dask; ``client``: an existing ``distributed.Client``
    (tests, benchmarks); ``task_fn``: what runs one task (default ``run_task``; tests inject faults);
    ``warn``: gets one line per part that ``resume`` rejects. Summary keys: ``tasks``, ``skipped``,
    ``computed``, ``rows``, ``failed_tasks`` (worker died / error), ``split_batches`` (batches split
    to find a task that failed them), ``rejected_parts``, ``wall_s``
    (first batch submitted to last written), ``compute_s`` / ``cpu_s`` (the tasks' own wall and CPU
    time), ``workers`` (the cluster's size at the end; ``workers_min``, ``workers_max``),
    ``batches``, ``tasks_per_s``, ``efficiency_pct`` (task CPU / (workers x wall)), ``overhead_pct``
    (``workers x wall / task CPU - 1``), ``dashboard``, ``results``, ``figures``; with the spec's
    ``refine``, ``refine`` (:meth:`~coop_dynamics.load.study_refine.Refinement.summary`: its rounds
    run one after the other, each added to the same cluster when the one before has finished).
    """
    system = load_system(spec.config)
    tasks = expand_tasks(spec, system)
    identity = study_identity(spec)
    store = StudyStore(out)
    store.open(spec, len(tasks), resume, identity)
    refinement = Refinement(spec, tasks, GOAL_AXES) if spec.refine else None
    record = refinement.record if refinement is not None else None
    done = store.load_parts(tasks, spec, warn, defer=refinement is not None, on_rows=record) if resume else set()
    # longest first (a task's cost grows with its samples): the batches then end on the shortest tasks
    # and the workers finish together; the table is sorted by task_id
    todo = sorted((t for t in tasks if t.task_id not in done), key=lambda t: -t.duration)
    timeout = task_timeout or spec.task_timeout_s
    n_workers = machine_workers() if workers is None else workers
    size = batch_size or spec.batch_size
    bar = TaskProgress(f"study {spec.name}", len(tasks), len(tasks) - len(todo), progress)
    stats: dict[str, Any] = {"compute_s": 0.0, "cpu_s": 0.0}

    def more() -> list[StudyTask]:
        """A refinement's next round: its tasks not on disk yet (a round all on disk is replayed); [] at the end."""
        while refinement is not None:
            new = refinement.next_round()
            if not new:
                break
            tasks.extend(new)
            bar.total += len(new)
            if store.deferred:
                store.load_parts(tasks, spec, warn, paths=store.deferred, defer=True, on_rows=record)
            left = [t for t in new if t.task_id not in store.done]
            bar.skipped += len(new) - len(left)
            if left:
                return sorted(left, key=lambda t: -t.duration)
        return []

    if not todo:  # a resumed refinement whose grid is done: its next round may not be
        todo = more()

    def on_result(result: dict[str, Any]) -> None:
        rows = result["rows"]
        store.write_part(rows)
        if record is not None:
            record(rows)
        per_task: dict[int, float] = {}
        for r in rows:
            per_task[r["task_id"]] = per_task.get(r["task_id"], r["ik_time_s"]) + r["compute_time_s"]
        stats["compute_s"] += sum(per_task.values())
        stats["cpu_s"] += result["cpu_s"]
        stats["computed"] = stats.get("computed", 0) + len(per_task)
        bar.update(len(per_task))

    own_client, cluster, dashboard = None, None, None
    start = time.perf_counter()
    try:
        if n_workers > 0 and client is None and todo:
            own_client, cluster = dask_client(scheduler, n_workers, connect_timeout)
            client = own_client
        if client is not None and todo:
            check_workers(client, identity["code"])
            dashboard = client.dashboard_link if client.scheduler_info().get("services", {}).get("dashboard") else None
        start = time.perf_counter()
        if n_workers == 0 or client is None:
            ctx = make_context(system, spec, identity["code"], task_timeout_s=timeout, task_fn=task_fn)
            planner = BatchPlanner(todo, spec.dt, target_batch_s, fixed_size=size)
            stats["batches"] = 0
            while planner or planner.extend(more()):
                stats["batches"] += 1
                batch = planner.next_batch(1)
                result = run_context_batch(ctx, batch)
                planner.observe(batch, result["wall_s"])
                on_result(result)
            stats.update(workers_end=0, failed_tasks=0)
        else:
            ctx = make_context(system, spec, identity["code"], task_timeout_s=timeout, task_fn=task_fn, hard_exit=True)
            run_dask(
                client,
                ctx,
                todo,
                on_result,
                attempts=retries + 1,
                target_s=target_batch_s,
                batch_size=size,
                stats=stats,
                more=more if refinement is not None else None,
            )
        wall = time.perf_counter() - start
    except KeyboardInterrupt:
        logging.disable(logging.CRITICAL)  # Dask's shutdown would log one traceback per task in flight
        raise
    finally:
        try:
            if own_client is not None:
                own_client.close()
            if cluster is not None:
                cluster.close()
        finally:
            logging.disable(logging.NOTSET)
    if store.deferred:  # parts of rounds this refinement never reached: not this study's
        store.load_parts(tasks, spec, warn, paths=store.deferred)
    rows = store.merge(fmt)
    written: list[str] = []
    if figures and rows:
        from coop_dynamics.io.study_figures import plot_study

        written = [str(p) for p in plot_study(rows, Path(out) / "figures", spec)]
    computed = stats.get("computed", 0)
    n_end = stats.get("workers_end", 0) or n_workers
    slots = max(1, n_end)
    summary = {
        "tasks": len(tasks),
        "skipped": len(tasks) - computed,
        "computed": computed,
        "rows": len(rows),
        "wall_s": wall,
        "compute_s": stats["compute_s"],
        "cpu_s": stats["cpu_s"],
        "workers": n_end,
        "workers_min": stats.get("workers_min", n_end),
        "workers_max": stats.get("workers_max", n_end),
        "batch_size": size or "measured",
        "batches": stats.get("batches", 0),
        "tasks_per_s": computed / wall if wall > 0 else float("nan"),
        "efficiency_pct": 100.0 * stats["cpu_s"] / (slots * wall) if wall > 0 else float("nan"),
        "overhead_pct": (100.0 * (slots * wall / stats["cpu_s"] - 1.0) if stats["cpu_s"] > 0 else float("nan")),
        "failed_tasks": stats.get("failed_tasks", 0),
        "split_batches": stats.get("split", 0),
        "rejected_parts": list(store.rejected),
        "dashboard": dashboard,
        "code_version": identity["code"],
        "fingerprint": store.fingerprint,
        "results": str(store.results if fmt != "parquet" else store.parquet),
        "figures": written,
        "infeasible_rows": sum(1 for r in rows if not r["feasible"]),
    }
    if refinement is not None:
        summary["refine"] = refinement.summary()
    store.finish(summary)
    return summary


def cmd_study(args: argparse.Namespace) -> int:
    spec = read_spec(args.spec)
    if args.workers is not None and args.workers < 0:
        raise ValueError("--workers must be >= 0 (0: in this process, without Dask)")
    if args.batch_size is not None and args.batch_size < 1:
        raise ValueError("--batch-size must be >= 1")
    if args.task_timeout is not None and not args.task_timeout > 0:
        raise ValueError("--task-timeout must be > 0 s")
    if not args.connect_timeout > 0:
        raise ValueError("--connect-timeout must be > 0 s")
    try:
        s = run_study(
            spec,
            args.out,
            resume=args.resume,
            scheduler=args.scheduler,
            workers=args.workers,
            batch_size=args.batch_size,
            retries=args.retries,
            progress=not args.quiet,
            figures=not args.no_figures,
            task_timeout=args.task_timeout,
            fmt=args.format,
            connect_timeout=args.connect_timeout,
            warn=lambda line: print(f"study {spec.name}: {line}", file=sys.stderr),
        )
    except KeyboardInterrupt:
        print(
            f"\nstudy {spec.name}: interrupted; the finished batches are in {args.out}/parts, --resume continues",
            file=sys.stderr,
        )
        return 130
    where = (
        f"on {args.scheduler}" if args.scheduler else ("in this process" if s["workers"] == 0 else "on a local cluster")
    )
    print(
        f"study {spec.name}: {s['computed']} tasks computed, {s['skipped']} already done, {s['rows']} rows "
        f"({s['infeasible_rows']} infeasible, {s['failed_tasks']} tasks failed) -> {s['results']}"
    )
    if s["computed"]:
        print(
            f"  {where}, {s['workers']} workers now ({s['workers_min']}-{s['workers_max']} during the run), "
            f"{s['batches']} batches: {s['wall_s']:.2f} s, {s['tasks_per_s']:.2f} tasks/s, efficiency "
            f"{s['efficiency_pct']:.1f} % (task CPU / workers x wall)"
        )
    if "refine" in s:
        ref = s["refine"]
        print(
            f"  refined: {ref['rounds']} round{'s' if ref['rounds'] != 1 else ''}, {ref['tasks']} tasks added near "
            f"the boundaries{' (max_tasks cut the last round)' if ref['truncated'] else ''}"
        )
    if s["dashboard"]:
        print(f"  dashboard: {s['dashboard']}")
    for f in s["figures"]:
        print(f"  wrote {f}")
    return 0


def add_study_subcommands(sub: argparse._SubParsersAction) -> None:
    """Register ``study``."""
    sp = sub.add_parser("study", help="a capacity study (goals x durations x payloads x methods x weights), on Dask")
    sp.add_argument("spec", help="study spec YAML (e.g. config/studies/paper_durations.yaml)")
    sp.add_argument("--out", required=True, help="output folder: results.csv, parts/, figures/")
    sp.add_argument(
        "--scheduler",
        help="address of an existing Dask scheduler, e.g. tcp://127.0.0.1:8786 "
        "(default: a local cluster, one worker per core)",
    )
    sp.add_argument(
        "--connect-timeout", type=float, default=20.0, help="s to wait for --scheduler to answer as Dask (default 20)"
    )
    sp.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local cluster size (default: the machine's cores; 0: in this process, without Dask)",
    )
    sp.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="tasks per Dask task (default: about 2 s of measured work each, shrinking at the end)",
    )
    sp.add_argument(
        "--retries",
        type=int,
        default=2,
        help="retries of a single task whose worker died or that raised, after its batch was split "
        "(default 2); then it is a failed row",
    )
    sp.add_argument(
        "--task-timeout",
        type=float,
        default=None,
        help="s: a task running longer is a failed row (default: the spec's task_timeout_s, else none)",
    )
    sp.add_argument(
        "--format",
        choices=FORMATS,
        default="csv",
        help="results.csv, results.parquet (typed columns, pyarrow) or both (default csv)",
    )
    sp.add_argument(
        "--resume", action="store_true", help="continue the study in --out: check every part, skip the tasks written"
    )
    sp.add_argument("--no-figures", action="store_true", help="write the table only")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=cmd_study)
