"""``coop-dynamics study SPEC.yaml --out DIR``: a capacity study, serially or on Dask.

    coop-dynamics study config/studies/paper_durations.yaml --out study_out/       # local cluster, one worker per core
    coop-dynamics study SPEC.yaml --out DIR --scheduler tcp://HOST:8786           # an existing Dask cluster
    coop-dynamics study SPEC.yaml --out DIR --resume                              # continue an interrupted study
    coop-dynamics study SPEC.yaml --out DIR --workers 0                           # in this process, no Dask

Tasks (:mod:`coop_dynamics.load.study`) are grouped in batches (one Dask task each; sizes that
shrink as the study goes, :func:`~coop_dynamics.load.study.guided_batches`, or ``--batch-size``); each finished batch is written at once as
one CSV part (:mod:`coop_dynamics.io.study_store`), so an interrupted study loses only the
batches in flight and ``--resume`` computes only what is missing. A batch on a worker that dies
is rescheduled by the scheduler; one that raises is retried (``--retries``). The system is
sent to the workers once (``scatter``), so a remote cluster needs coop_dynamics installed but
not the config files. Dask (``dask``, ``distributed``) is the optional extra ``study``:
``pip install 'coop_dynamics[study]'``.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from coop_dynamics.errors import ConfigError, CoopDynamicsError
from coop_dynamics.io.progress import TaskProgress
from coop_dynamics.io.study_store import StudyStore
from coop_dynamics.load.study import StudySpec, StudyTask, expand_tasks, guided_batches, parse_spec, run_batch
from coop_dynamics.model.config import load_system
from coop_dynamics.model.system import System

DASK_MISSING = ("the study command runs on Dask: install the optional extra, pip install 'coop_dynamics[study]' "
                "(dask==2026.8.0, distributed==2026.8.0), or run in this process with --workers 0")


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


def batches_of(tasks: Sequence[StudyTask], size: int) -> list[list[StudyTask]]:
    return [list(tasks[i:i + size]) for i in range(0, len(tasks), size)]


OnBatch = Callable[[list[dict[str, Any]]], None]


def run_serial(system: System, spec: StudySpec, batches: Sequence[list[StudyTask]], on_batch: OnBatch) -> None:
    """Every batch in this process, in order (the reference the Dask runs are compared with)."""
    for batch in batches:
        on_batch(run_batch(system, spec, batch))


def dask_client(scheduler: str | None, workers: int):
    """A ``distributed.Client``: of an existing cluster (``scheduler`` address) or of a new local one.

    Returns ``(client, cluster)``; ``cluster`` is None for an existing one (not ours to close).
    """
    try:
        import logging

        from distributed import Client, LocalCluster
    except ImportError:
        raise CoopDynamicsError(DASK_MISSING) from None
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except OSError as exc:
            raise CoopDynamicsError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    # one single-threaded worker process per core: the tasks are numpy-bound and hold the GIL, and the
    # kernel's batch threads (coop_dynamics.dynamics.kernel_batches.batch_threads) would only oversubscribe the cores
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR, env={"COOP_DYNAMICS_THREADS": "1"})
    return Client(cluster), cluster


def run_dask(client, system: System, spec: StudySpec, batches: Sequence[list[StudyTask]], on_batch: OnBatch,
             retries: int = 3) -> None:
    """Every batch on the cluster of ``client``; ``on_batch`` gets each batch's rows as it finishes."""
    from distributed import as_completed

    if not batches:
        return
    system_future = client.scatter(system, broadcast=True, hash=False)
    fp = spec.fingerprint()
    futures = [client.submit(run_batch, system_future, spec, batch, retries=retries,
                             key=f"coop-study-{fp}-{batch[0].task_id}-{batch[-1].task_id}-{time.time_ns()}")
               for batch in batches]
    try:
        for fut in as_completed(futures):
            on_batch(fut.result())
            fut.release()
    finally:
        client.cancel([f for f in futures if not f.done()])


def run_study(spec: StudySpec, out: str | Path, *, resume: bool = False, scheduler: str | None = None,
              workers: int | None = None, batch_size: int | None = None, retries: int = 3, progress: bool = True,
              figures: bool = True, client=None) -> dict[str, Any]:
    """Run (or continue) a study into ``out``; return its summary (also what the CLI prints).

    ``workers`` 0 runs in this process without Dask; ``client``: an existing ``distributed.Client``
    (tests, benchmarks). Summary keys: ``tasks``, ``skipped``, ``computed``, ``rows``, ``wall_s``
    (from the first batch submitted to the last written), ``compute_s`` (the tasks' own time),
    ``workers``, ``batch_size``, ``tasks_per_s``, ``overhead_pct`` (``workers x wall / compute - 1``),
    ``results``, ``figures``.
    """
    system = load_system(spec.config)
    tasks = expand_tasks(spec, system)
    store = StudyStore(out)
    done = store.open(spec, len(tasks), resume)
    # longest first (a task's cost grows with its samples, duration / dt): the guided batches then
    # end on the shortest tasks and the workers finish together; the table is sorted by task_id
    todo = sorted((t for t in tasks if t.task_id not in done), key=lambda t: -t.duration)
    n_workers = machine_workers() if workers is None else workers
    size = batch_size or spec.batch_size
    batches = batches_of(todo, size) if size else guided_batches(todo, max(1, n_workers))
    bar = TaskProgress(f"study {spec.name}", len(tasks), len(tasks) - len(todo), progress)
    stats = {"compute_s": 0.0}

    def on_batch(rows: list[dict[str, Any]]) -> None:
        store.write_part(rows)
        per_task: dict[int, float] = {}
        for r in rows:
            per_task[r["task_id"]] = per_task.get(r["task_id"], r["ik_time_s"]) + r["compute_time_s"]
        stats["compute_s"] += sum(per_task.values())
        bar.update(len(per_task))

    own_client, cluster = None, None
    if n_workers > 0 and client is None and todo:
        own_client, cluster = dask_client(scheduler, n_workers)
        client = own_client
    try:
        if client is not None:
            n_workers = len(client.scheduler_info(n_workers=-1).get("workers", {})) or n_workers
        start = time.perf_counter()
        if n_workers == 0 or client is None:
            run_serial(system, spec, batches, on_batch)
        else:
            run_dask(client, system, spec, batches, on_batch, retries)
        wall = time.perf_counter() - start
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()
    rows = store.merge()
    written: list[str] = []
    if figures and rows:
        from coop_dynamics.io.study_figures import plot_capacity_map, plot_capacity_vs_duration

        fig_dir = Path(out) / "figures"
        fig_dir.mkdir(exist_ok=True)
        written = [str(p) for p in plot_capacity_map(rows, fig_dir, spec.name)]
        curve = plot_capacity_vs_duration(rows, fig_dir, spec.name, spec.references)
        if curve is not None:
            written.append(str(curve))
    computed = len(todo)
    eff_workers = max(1, n_workers)
    return {"tasks": len(tasks), "skipped": len(tasks) - computed, "computed": computed, "rows": len(rows),
            "wall_s": wall, "compute_s": stats["compute_s"], "workers": n_workers, "batch_size": size or "guided",
            "batches": len(batches), "tasks_per_s": computed / wall if wall > 0 else float("nan"),
            "overhead_pct": (100.0 * (eff_workers * wall / stats["compute_s"] - 1.0)
                             if stats["compute_s"] > 0 else float("nan")),
            "results": str(store.results), "figures": written,
            "infeasible_rows": sum(1 for r in rows if not r["feasible"])}


def cmd_study(args: argparse.Namespace) -> int:
    spec = read_spec(args.spec)
    if args.workers is not None and args.workers < 0:
        raise ValueError("--workers must be >= 0 (0: in this process, without Dask)")
    if args.batch_size is not None and args.batch_size < 1:
        raise ValueError("--batch-size must be >= 1")
    try:
        s = run_study(spec, args.out, resume=args.resume, scheduler=args.scheduler, workers=args.workers,
                      batch_size=args.batch_size, retries=args.retries, progress=not args.quiet,
                      figures=not args.no_figures)
    except KeyboardInterrupt:
        import sys

        print(f"\nstudy {spec.name}: interrupted; the finished batches are in {args.out}/parts, "
              f"--resume continues", file=sys.stderr)
        raise
    where = f"on {args.scheduler}" if args.scheduler else ("in this process" if s["workers"] == 0 else "on a local cluster")
    print(f"study {spec.name}: {s['computed']} tasks computed, {s['skipped']} already done, {s['rows']} rows "
          f"({s['infeasible_rows']} infeasible) -> {s['results']}")
    if s["computed"]:
        print(f"  {where}, {s['workers']} workers, {s['batches']} batches ({s['batch_size']}): {s['wall_s']:.2f} s, "
              f"{s['tasks_per_s']:.2f} tasks/s, overhead {s['overhead_pct']:.1f} % of compute")
    for f in s["figures"]:
        print(f"  wrote {f}")
    return 0


def add_study_subcommands(sub: argparse._SubParsersAction) -> None:
    """Register ``study``."""
    sp = sub.add_parser("study", help="a capacity study (goals x durations x payloads x methods x weights), on Dask")
    sp.add_argument("spec", help="study spec YAML (e.g. config/studies/paper_durations.yaml)")
    sp.add_argument("--out", required=True, help="output folder: results.csv, parts/, figures/")
    sp.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://HOST:8786 "
                    "(default: a local cluster, one worker per core)")
    sp.add_argument("--workers", type=int, default=None,
                    help="local cluster size (default: the machine's cores; 0: in this process, without Dask)")
    sp.add_argument("--batch-size", type=int, default=None, help="tasks per Dask task (default: guided, shrinking sizes)")
    sp.add_argument("--retries", type=int, default=3, help="retries of a batch that raised (default 3)")
    sp.add_argument("--resume", action="store_true", help="continue the study in --out: skip the tasks written")
    sp.add_argument("--no-figures", action="store_true", help="write the table only")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=cmd_study)
