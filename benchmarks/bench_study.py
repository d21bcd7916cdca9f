"""Benchmark of ``coop-dynamics study`` on Dask: speed-up 1 -> 2 workers, overhead vs task CPU, poison tasks.

    .venv/bin/python benchmarks/bench_study.py            # two Pandas, 2 s moves, 48 tasks (~2 min on 2 cores)
    .venv/bin/python benchmarks/bench_study.py --quick    # 16 tasks
    .venv/bin/python benchmarks/bench_study.py --paper    # the paper's arms (cheaper tasks)
    .venv/bin/python benchmarks/bench_study.py --poison-scale 10000   # 1 poisoned task in 10^4 tiny ones

The issue's study (two Pandas, quintic moves of 2 s, zero_internal + optimal) on a grid of goals,
run three times: in this process (the reference), on a local cluster of 1 worker and of 2
(processes, one thread each; cluster start-up not counted). The tables must be equal (timing
columns aside). Then: what Dask and the driver cost per batch (empty batches against the same
context), the bytes one batch carries, and one poisoned task among the others.

Numbers:
* speed-up = wall(1 worker) / wall(2 workers)  (goal >= 1.7 on 2 cores)
* efficiency = sum of task CPU / (workers x wall); overhead = 1 / efficiency - 1 (everything
  that is not task CPU: scheduling, transfer, the driver writing parts, the end's imbalance,
  and on a shared machine the other processes' load: reported with the load average)
* Dask + driver cost = batches x (empty batch round trip) / sum of task CPU (goal <= 3 %)
* a 10^5-task study, extrapolated: 10^5 x mean task CPU / (2 x efficiency)

``--poison-scale N`` (the issue's "1 poisoned task in 10^4"): N tiny tasks (the paper's arms,
1 s moves at 0.1 s steps, ~1-2 ms each) in this process, on a 2-worker local cluster, and on
one again with task N/2 + 17 ending its worker process every time it runs: the study must
finish with exactly that task's rows failed and every other row equal to the serial table;
the poison's cost is the poisoned wall minus the clean one (its batch split into single
tasks, the worker restarted by its nanny, the task tried 3 times).
"""

from __future__ import annotations

import argparse
import logging
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coop_dynamics.cli.study import run_study  # noqa: E402
from coop_dynamics.io.study_store import read_rows, without_timing  # noqa: E402
from coop_dynamics.load.study import COLUMNS, TIMING_COLUMNS, expand_tasks, parse_spec, run_task  # noqa: E402
from coop_dynamics.load.study_identity import code_version  # noqa: E402
from coop_dynamics.load.study_worker import make_context, run_context_batch  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402

POISON_ID = 5


def poisoned(system, spec, task):
    """Task POISON_ID ends its worker process (as a segfault would; the global's value travels with the function)."""
    if task.task_id == POISON_ID:
        os._exit(13)
    return run_task(system, spec, task)


def bench_spec(quick: bool, paper: bool, tasks: int = 0):
    """The issue's study: ``tasks`` goals (a dx x 10 x 10 grid when given, else 8 or 16 goals)."""
    n, side = (4 if quick else 8), 2
    if tasks:
        n, side = max(1, tasks // 100), 10
    config = ROOT / "config" / ("paper.yaml" if paper else "two_pandas.yaml")
    return parse_spec(
        {
            "name": "bench",
            "config": str(config),
            "motion": "quintic",
            "goals": {
                "grid": {
                    "dx": {"from": -0.02, "to": 0.02, "num": n},
                    "dy": {"from": -0.02, "to": 0.02, "num": side},
                    "dz": {"from": 0.0, "to": 0.01, "num": side},
                }
            },
            "durations": [2.0],
            "dt": 0.02,
            "methods": ["zero_internal", "optimal"],
            "weights": {"equal": None},
        },
        "bench",
    )


def poison_scale(n: int, repeat: int = 1, singles: bool = False) -> int:
    """1 poisoned task among ``n`` tiny ones (module docstring), clean and poisoned runs interleaved ``repeat``
    times (a shared machine's load comes and goes); 0 when only that task failed and no other row was lost.
    ``singles``: also a poisoned run whose failed batch is split into single tasks at once (as before groups)."""
    global POISON_ID
    import statistics

    from coop_dynamics.cli import study_dask

    side = max(2, int(round(n**0.5)))
    spec = parse_spec(
        {
            "name": "poison",
            "config": str(ROOT / "config" / "paper.yaml"),
            "motion": "quintic",
            "goals": {
                "grid": {
                    "dx": {"from": -0.02, "to": 0.02, "num": side},
                    "dy": {"from": -0.02, "to": 0.02, "num": max(1, n // side)},
                }
            },
            "durations": [1.0],
            "dt": 0.1,
            "methods": ["zero_internal", "optimal"],
            "weights": {"equal": None},
        },
        "bench",
    )
    POISON_ID = len(spec.goals) // 2 + 17
    reason = [c for c in COLUMNS if c not in TIMING_COLUMNS].index("reason")
    load0 = os.getloadavg()
    runs: list[tuple[str, dict]] = []
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        order = [("serial", 0, None)] + (
            [("2 workers", 2, None), ("2 workers, poisoned", 2, poisoned)]
            + ([("2 workers, poisoned, split one by one", 2, poisoned)] if singles else [])
        ) * repeat
        groups_from = study_dask.GROUPS_FROM
        for k, (key, workers, fn) in enumerate(order):
            out = Path(tmp) / str(k)
            study_dask.GROUPS_FROM = 1 << 60 if key.endswith("one by one") else groups_from  # (the driver splits)
            s = run_study(spec, out, workers=workers, progress=False, figures=False, task_fn=fn)
            table = without_timing(read_rows(out / "results.csv"))
            if key == "serial":
                ref = table
            s["lost"] = sum(1 for a, b in zip(table, ref) if a != b and a[0] != POISON_ID) + abs(len(ref) - len(table))
            s["failed"] = sorted({row[0] for row in table if str(row[reason]).startswith("worker died")})
            ok = ok and s["lost"] == 0 and s["failed"] == ([POISON_ID] if fn else [])
            runs.append((key, s))
            print(f"{key}: {s['wall_s']:.1f} s", file=sys.stderr)
    print(
        f"\n{len(spec.goals)} tasks of paper.yaml (1 s moves at 0.1 s, 2 methods), task {POISON_ID} poisoned; "
        f"load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    print("| run | wall (s) | tasks/s | batches | split batches | failed tasks | rows lost | efficiency |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for key, s in runs:
        print(
            f"| {key} | {s['wall_s']:.2f} | {s['tasks_per_s']:.0f} | {s['batches']} | {s['split_batches']} | "
            f"{len(s['failed'])} | {s['lost']} | {s['efficiency_pct']:.1f} % |"
        )
    clean = [s["wall_s"] for key, s in runs if key == "2 workers"]
    for what in ("poisoned", "poisoned, split one by one"):
        bad = [s["wall_s"] for key, s in runs if key.endswith(what)]
        costs = [b - c for c, b in zip(clean, bad)]
        if costs:
            print(
                f"{what}: the poison's cost (poisoned - clean wall, pairwise): median {statistics.median(costs):.1f} s "
                f"({', '.join(f'{c:.1f}' for c in costs)} s)"
            )
    print(f"clean 2-worker wall: median {statistics.median(clean):.1f} s")
    print(f"only task {POISON_ID} failed, every other row as serial, in every run: {ok}")
    return 0 if ok else 1


def report_large(spec, out: dict, tables: dict, load0) -> int:
    """``--tasks N``: the study end to end on 1 and 2 workers; 0 when both tables are equal."""
    load1 = os.getloadavg()
    one, two = out["1w"], out["2w"]
    cpu = one["cpu_s"] / one["tasks"]
    print(
        f"\nstudy: {one['tasks']} tasks of {Path(spec.config).name} (2 s moves at {spec.dt} s, "
        f"{len(spec.methods)} methods), mean task CPU {cpu * 1e3:.2f} ms (1 worker); load average "
        f"{load0[0]:.2f} -> {load1[0]:.2f} on {os.cpu_count()} cores"
    )
    print("| run | wall (s) | tasks/s | batches | efficiency (task CPU / workers x wall) |")
    print("|---|---:|---:|---:|---:|")
    for key in ("1w", "2w"):
        s = out[key]
        print(f"| {key} | {s['wall_s']:.2f} | {s['tasks_per_s']:.2f} | {s['batches']} | {s['efficiency_pct']:.1f} % |")
    print(f"speed-up 1 -> 2 workers: {one['wall_s'] / two['wall_s']:.2f}x (goal >= 1.7)")
    dask_pct = 100 * two["empty_batch_ms"] * 1e-3 * two["batches"] / max(two["cpu_s"], 1e-9)
    print(
        f"Dask + driver per batch: {two['empty_batch_ms']:.2f} ms round trip x {two['batches']} batches = "
        f"{dask_pct:.2f} % of the task CPU (goal <= 3 %)"
    )
    equal = tables["1w"] == tables["2w"]
    print(f"tables equal (1 worker, 2 workers): {equal}; rows {len(tables['2w'])}")
    return 0 if equal else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--paper", action="store_true", help="the paper's arms instead of two Pandas")
    ap.add_argument("--poison-scale", type=int, metavar="N", help="1 poisoned task among N tiny ones, then exit")
    ap.add_argument("--repeat", type=int, default=1, help="--poison-scale: clean and poisoned runs interleaved R times")
    ap.add_argument("--singles", action="store_true", help="--poison-scale: also split the failed batch one by one")
    ap.add_argument(
        "--tasks",
        type=int,
        default=0,
        metavar="N",
        help="N tasks (a multiple of 100; e.g. 100000: the issue's 10^5-task study end to end): "
        "no in-process run (1 worker is the reference table) and no poison run",
    )
    args = ap.parse_args()
    import cloudpickle
    from distributed import Client, LocalCluster

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    if args.poison_scale:
        if args.poison_scale < 100:
            print(f"bench_study: --poison-scale must be >= 100, got {args.poison_scale}", file=sys.stderr)
            return 2
        return poison_scale(args.poison_scale, max(1, args.repeat), args.singles)
    spec = bench_spec(args.quick, args.paper, args.tasks)
    load0 = os.getloadavg()
    out: dict[str, dict] = {}
    tables = {}
    with tempfile.TemporaryDirectory() as tmp:
        if not args.tasks:
            out["serial"] = run_study(spec, Path(tmp) / "serial", workers=0, progress=False, figures=False)
            tables["serial"] = without_timing(read_rows(Path(tmp) / "serial" / "results.csv"))
            print(f"serial: {out['serial']['wall_s']:.1f} s", file=sys.stderr)
        for n in (1, 2):
            with (
                LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    host="127.0.0.1",
                    silence_logs=logging.ERROR,
                ) as cluster,
                Client(cluster) as client,
            ):
                client.run(lambda: __import__("coop_dynamics.load.capacity"))  # imports are start-up, not tasks
                key = f"{n}w"
                out[key] = run_study(spec, Path(tmp) / key, client=client, progress=False, figures=False)
                tables[key] = without_timing(read_rows(Path(tmp) / key / "results.csv"))
                if n == 2:  # the bare round trip of a batch: empty batches against the same context
                    system = load_system(spec.config)
                    ctx = client.submit(lambda c: c, make_context(system, spec, code_version()), pure=False)
                    m = 200
                    t1 = time.perf_counter()
                    client.gather([client.submit(run_context_batch, ctx, [], pure=False) for _ in range(m)])
                    out[key]["empty_batch_ms"] = 1e3 * (time.perf_counter() - t1) / m
                    tasks = expand_tasks(spec, system)
                    out[key]["batch_bytes"] = len(pickle.dumps(tasks[:1]))
                    out[key]["spec_bytes_old"] = len(pickle.dumps((spec, tasks[:1])))
            print(f"{n} worker(s): {out[key]['wall_s']:.1f} s", file=sys.stderr)
        if args.tasks:
            return report_large(spec, out, tables, load0)
        # one poisoned task among the others, on a local cluster as the command makes it
        poison = run_study(spec, Path(tmp) / "poison", workers=2, progress=False, figures=False, task_fn=poisoned)
        prow = read_rows(Path(tmp) / "poison" / "results.csv")
        lost = [r for r, s in zip(without_timing(prow), tables["serial"]) if r != s and r[0] != POISON_ID]
        poisoned_rows = [r for r in prow if r["task_id"] == POISON_ID]
    equal = tables["serial"] == tables["1w"] == tables["2w"]
    load1 = os.getloadavg()
    tasks_n = out["serial"]["tasks"]
    cpu = out["serial"]["cpu_s"] / tasks_n
    print(
        f"\nstudy: {tasks_n} tasks of {Path(spec.config).name} (2 s moves, {len(spec.methods)} methods), mean task "
        f"CPU {cpu * 1e3:.0f} ms (serial); load average {load0[0]:.2f} -> {load1[0]:.2f} on {os.cpu_count()} cores "
        "(a shared machine: other sessions' load stretches the walls)"
    )
    print("| run | wall (s) | tasks/s | batches | efficiency (task CPU / workers x wall) |")
    print("|---|---:|---:|---:|---:|")
    for key in ("serial", "1w", "2w"):
        s = out[key]
        print(f"| {key} | {s['wall_s']:.2f} | {s['tasks_per_s']:.2f} | {s['batches']} | {s['efficiency_pct']:.1f} % |")
    print(f"speed-up 1 -> 2 workers: {out['1w']['wall_s'] / out['2w']['wall_s']:.2f}x (goal >= 1.7)")
    two = out["2w"]
    dask_pct = 100 * two["empty_batch_ms"] * 1e-3 * two["batches"] / max(two["cpu_s"], 1e-9)
    print(
        f"Dask + driver per batch: {two['empty_batch_ms']:.2f} ms round trip x {two['batches']} batches = "
        f"{dask_pct:.2f} % of the task CPU (goal <= 3 %); a batch of one task carries {two['batch_bytes']} B "
        f"(with the spec, as before: {two['spec_bytes_old']} B)"
    )
    eff = two["efficiency_pct"] / 100
    print(
        f"10^5 tasks on these 2 workers, extrapolated: {1e5 * cpu / (2 * eff) / 3600:.1f} h at the measured "
        f"efficiency {100 * eff:.0f} % ({1e5 * cpu / 2 / 3600:.1f} h at 100 %)"
    )
    print(
        f"poison: 1 task of {tasks_n} ends its worker: {poison['failed_tasks']} failed task "
        f"({poisoned_rows[0]['reason'][:40]}...), {len(lost)} other rows differ from serial"
    )
    print(f"tables equal (serial, 1 worker, 2 workers): {equal}")
    return 0 if equal and not lost and poison["failed_tasks"] == 1 else 1


if __name__ == "__main__":
    sys.exit(main())
