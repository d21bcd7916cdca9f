"""Benchmark of ``coop-dynamics study`` on Dask: speed-up 1 -> 2 workers, tasks per second, per-task overhead.

    .venv/bin/python benchmarks/bench_study.py            # ~1 min on a 2-core machine
    .venv/bin/python benchmarks/bench_study.py --quick    # a third of the tasks

One study (the paper's two arms, quintic moves to a grid of goals, two durations, zero_internal
and optimal: IK + DLCC, 0.2-0.6 s a task) is run three times: in this process (the reference,
no Dask), on a local cluster of 1 worker and of 2 workers (processes, one thread each; cluster
start-up not counted, the system's scatter counted). The tables must be equal (timing columns
aside). Then the bare scheduling cost: empty batches submitted and gathered.

Numbers:
* speed-up = wall(1 worker) / wall(2 workers)  (goal >= 1.7 on 2 cores)
* tasks/s = tasks / wall
* overhead = workers x wall / (sum of the tasks' own compute time) - 1: everything that is not
  task compute (scheduling, pickling, result transfer, writing the parts, the end's imbalance,
  other load on the machine)
* per-batch round trip of an empty batch (what Dask itself costs per batch)
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coop_dynamics.cli.study import run_study  # noqa: E402
from coop_dynamics.io.study_store import read_rows, without_timing  # noqa: E402
from coop_dynamics.load.study import parse_spec, run_batch  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402


def bench_spec(quick: bool):
    n = 3 if quick else 4
    return parse_spec({
        "name": "bench", "config": str(ROOT / "config" / "paper.yaml"), "motion": "quintic",
        "goals": {"grid": {"dx": {"from": -0.02, "to": 0.02, "num": n}, "dy": {"from": -0.02, "to": 0.02, "num": n}}},
        "durations": [1.0, 2.0] if not quick else [1.0], "dt": 0.02,
        "methods": ["zero_internal", "optimal"], "weights": {"equal": None},
    }, "bench")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    spec = bench_spec(args.quick)
    load0 = os.getloadavg()
    out: dict[str, dict] = {}
    tables = {}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        out["serial"] = run_study(spec, Path(tmp) / "serial", workers=0, progress=False, figures=False)
        tables["serial"] = without_timing(read_rows(Path(tmp) / "serial" / "results.csv"))
        print(f"serial: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        for n in (1, 2):
            t_start = time.perf_counter()
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                              silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
                startup = time.perf_counter() - t_start
                client.run(lambda: __import__("coop_dynamics.load.capacity"))  # imports are start-up, not tasks
                key = f"{n}w"
                out[key] = run_study(spec, Path(tmp) / key, client=client, progress=False, figures=False)
                out[key]["startup_s"] = startup
                tables[key] = without_timing(read_rows(Path(tmp) / key / "results.csv"))
                if n == 2:  # the bare round trip of a batch: empty batches, submitted and gathered
                    system = load_system(spec.config)
                    sf = client.scatter(system, broadcast=True, hash=False)
                    m = 200
                    t1 = time.perf_counter()
                    client.gather([client.submit(run_batch, sf, spec, [], pure=False) for _ in range(m)])
                    out[key]["empty_batch_ms"] = 1e3 * (time.perf_counter() - t1) / m
            print(f"{n} worker(s): {time.perf_counter() - t_start:.1f} s", file=sys.stderr)
    equal = tables["serial"] == tables["1w"] == tables["2w"]
    load1 = os.getloadavg()
    tasks = out["serial"]["tasks"]
    mean_task = out["serial"]["compute_s"] / tasks
    print(f"\nstudy: {tasks} tasks ({len(spec.methods)} methods each), mean task compute {mean_task * 1e3:.0f} ms "
          f"(serial); load average {load0[0]:.2f} -> {load1[0]:.2f} on {os.cpu_count()} cores")
    print("| run | wall (s) | tasks/s | batches | overhead (% of compute) |")
    print("|---|---:|---:|---:|---:|")
    for key in ("serial", "1w", "2w"):
        s = out[key]
        print(f"| {key} | {s['wall_s']:.2f} | {s['tasks_per_s']:.2f} | {s['batches']} | {s['overhead_pct']:.1f} |")
    print(f"speed-up 1 -> 2 workers: {out['1w']['wall_s'] / out['2w']['wall_s']:.2f}x (goal >= 1.7)")
    # load-robust: the parallelism each run reached, sum of task compute / wall (the tasks' own
    # times stretch with the machine's load, the ratio much less than the walls do)
    par = {k: out[k]["compute_s"] / out[k]["wall_s"] for k in ("1w", "2w")}
    print(f"effective parallelism (sum of task compute / wall): 1 worker {par['1w']:.2f}, 2 workers {par['2w']:.2f} "
          f"(ratio {par['2w'] / par['1w']:.2f})")
    per_task_ms = out["2w"]["empty_batch_ms"] * out["2w"]["batches"] / tasks
    print(f"Dask's own cost: an empty batch's round trip {out['2w']['empty_batch_ms']:.2f} ms, "
          f"{per_task_ms:.2f} ms per task = {100 * per_task_ms / (1e3 * mean_task):.2f} % of a task's compute; "
          f"cluster start-up {out['1w']['startup_s']:.1f} s / {out['2w']['startup_s']:.1f} s")
    print(f"tables equal (serial, 1 worker, 2 workers): {equal}")
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
