"""Capacity queries under load (issue 14, item 2): id_node's control rate and worst command gap at
1 kHz while 50 (and 200) callers query ``/id_node/query_capacity`` at once.

Run (after ``scripts/setup.sh``; ``source scripts/env.sh``):

    .venv/bin/python benchmarks/bench_capacity_load.py [--rounds 3] [--window 3] [--json out.json]
    .venv/bin/python benchmarks/bench_capacity_load.py --quick          # 1 round of 2 s windows

Goal (issue 14): with 50 callers the command rate stays >= 95 % of the input rate and the worst
gap between consecutive commands is <= 3 control periods; beyond MAX_PENDING_CAPACITY (64)
waiting queries a caller is answered ``busy`` at once.

What it does:

1. Starts the INSTALLED ``id_node`` with the installed ``id_node.yaml`` (every default but
   ``max_torque_ratio:=1000000.0``: the driver's still states under the moving reference ask for
   more than the guard's 2x stall) and ``config:=<installed paper.yaml>`` in its own process, publishes the reference_node's default
   whole trajectory (quintic move, 151 points) latched on ``/object/reference`` and waits until
   id_node's /diagnostics ``id_node: reference`` says ``accepted: trajectory``.
2. Starts a querier process (``bench_capacity_load.py querier``, so this process's driver is not
   disturbed by the callers) with ``--clients`` Trigger clients of ``/id_node/query_capacity``
   and a ``SetParameters`` client of ``/id_node/set_parameters``, and waits until all are
   matched. For every JSON line on its stdin (``{"n": N, "weights": [...]}``) it first sets
   ``joint_weights`` (a new value per burst: id_node caches the capacity per reference and
   settings, so the burst's first query really computes it in the worker process; the default
   ``zero_internal`` distribution does not use the weights, so control is unchanged; ``--cached``
   skips this), then sends N requests at once, round-robin over its clients (N = 50 with 50
   clients: one request per caller), and prints one JSON line: answered, ``busy`` answers,
   other failures, per-request answer time, wall times of the first request and the last answer.
3. This process drives both arms' ``sensor_msgs/JointState`` (reliable, depth 100; initial
   positions, loop-consistent random velocities, stamps +1 ms per set, as bench_nodes.py) at
   ``--rate`` (1 kHz) on a fixed schedule for ``--window`` s per block and records the
   middleware reception stamp of every ``/<arm>/effort_commands``. Blocks: ``--rounds`` x
   (baseline, 50 callers, baseline), then 200 callers and a last baseline; a loaded block sends
   the burst at its start and the next block starts once the querier reported.
4. Per block: sets sent/s, command sets received/s (min over the arms), received / sent; the
   same over the burst only (first request -> last answer, when it ends inside the window:
   the window dilutes a short burst); the worst gap between consecutive commands of an arm
   (reception stamps, ms, and in control periods of 1/rate) over the window, beside the worst
   gap between this driver's own sets (a stall of the driver is a gap in the input); id_node's CPU
   (its process and its worker). The loaded blocks' ratio is also given against the mean of
   the baselines around it. Load average (``os.getloadavg``) before and after.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import _bench_ros as br  # noqa: E402

SERVICE = "/id_node/query_capacity"
QUERIER_TIMEOUT = 20.0  # s a burst may take; requests without an answer by then count as unanswered
SET_PARAMETERS = "/id_node/set_parameters"
MAX_PENDING_CAPACITY = 64  # id_node_tasks.MAX_PENDING_CAPACITY (read from the install when it is there)


# ------------------------------------------------------------------------------ querier process
def _querier_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="bench_capacity_load.py querier")
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--timeout", type=float, default=QUERIER_TIMEOUT, help="s a burst may take (then: unanswered)")
    a = p.parse_args(argv)
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    rclpy.init()
    node = rclpy.create_node("bench_capacity_querier")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    # the replies of one service share one reply topic, which every client's reader subscribes to (a
    # client keeps the replies to its own requests): with a history of 100, 97 of 200 answers that
    # id_node had sent (its capacity_busy count says so) never reached this process; a burst's worth
    service_qos = br.qos(max(1000, 4 * a.clients * 10))
    clients = [node.create_client(Trigger, SERVICE, qos_profile=service_qos) for _ in range(a.clients)]
    params = node.create_client(SetParameters, SET_PARAMETERS)
    try:
        ready = br.spin_until(executor, lambda: all(c.service_is_ready() for c in (*clients, params)), 60.0)
        print(json.dumps({"ready": ready, "clients": a.clients}), flush=True)
        if not ready:
            return 1
        for k, line in enumerate(sys.stdin):
            cmd = json.loads(line)
            out: dict = {"burst": k, "n": cmd["n"]}
            if cmd.get("weights"):
                t = time.perf_counter()
                req = SetParameters.Request(
                    parameters=[
                        Parameter(
                            name="joint_weights",
                            value=ParameterValue(
                                type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=cmd["weights"]
                            ),
                        )
                    ]
                )
                fut = params.call_async(req)  # not spin_until_future_complete (leaks in rclpy 7.1.6)
                br.spin_until(executor, fut.done, 30.0)
                out["weights_set"] = bool(fut.done() and fut.result().results[0].successful)
                out["weights_set_s"] = time.perf_counter() - t
            t_sent = [0] * cmd["n"]
            t_done = [0] * cmd["n"]  # wall time (ns) of each answer, 0 = none
            futures = []
            out["t_first_ns"] = time.time_ns()
            for i in range(cmd["n"]):
                t_sent[i] = time.time_ns()
                fut = clients[i % len(clients)].call_async(Trigger.Request())
                futures.append(fut)
            pending = set(range(cmd["n"]))

            def all_done() -> bool:  # answer times seen here (a done callback would run later, as a task)
                now = time.time_ns()
                for i in [i for i in pending if futures[i].done()]:
                    t_done[i] = now
                    pending.discard(i)
                return not pending

            br.spin_until(executor, all_done, a.timeout, step=0.05)
            out["t_last_ns"] = max(t_done)
            done = [f.result() for f in futures if f.done() and f.result() is not None]
            out["answered"] = len(done)
            out["unanswered"] = cmd["n"] - len(done)
            out["ok"] = sum(1 for r in done if r.success)
            out["busy"] = sum(1 for r in done if not r.success and r.message.startswith("busy"))
            others = [r.message for r in done if not r.success and not r.message.startswith("busy")]
            out["failed_other"] = len(others)
            out["failed_examples"] = others[:3]
            out["distinct_ok_messages"] = len({r.message for r in done if r.success})
            lat = [d - s for s, d in zip(t_sent, t_done) if d]
            ok_lat = [
                d - s
                for s, d, f in zip(t_sent, t_done, futures)
                if d and f.done() and f.result() is not None and f.result().success
            ]
            out["answer_s"] = br.stats(lat, 1e-9)
            out["ok_answer_s"] = br.stats(ok_lat, 1e-9)
            print(json.dumps(out), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


class PipedProc(br.Proc):
    """A :class:`_bench_ros.Proc` whose stdin is a pipe (the querier takes one burst per line; ``stop`` closes it)."""

    def __init__(self, name: str, cmd: list, log_dir: Path) -> None:
        super().__init__(name, cmd, log_dir, stdin=subprocess.PIPE)

    def send(self, obj: dict) -> None:
        self.popen.stdin.write(json.dumps(obj) + "\n")
        self.popen.stdin.flush()


# ------------------------------------------------------------------------------ driver
def make_driver(node, executor, system, q, dqs):
    """bench_nodes' Driver for the one target id_node, also keeping every command's reception stamp."""
    from _bench_nodes_driver import Driver as NodesDriver

    class Driver(NodesDriver):
        def _cb(self, target: str, i: int):
            if not hasattr(self, "stamps"):
                self.stamps = [[] for _ in system.arms]
            stamps, count = self.stamps[i], self.count[target]

            def cb(msg, info) -> None:
                stamps.append(info.get("received_timestamp") or time.time_ns())
                count[i] += 1
                if not all(math.isfinite(x) for x in msg.data):
                    self.nonfinite += 1

            return cb

    return Driver(node, executor, system, q, dqs, ("id_node",), {"id_node": ""})


def id_cpu(pid: int) -> float:
    """CPU s of id_node and its children (the IK/capacity worker)."""
    return sum(br.cpu_seconds(p) for p in (pid, *br.children_of(pid)))


def drive_block(
    drv,
    rate: float,
    seconds: float,
    querier: PipedProc | None,
    burst: dict | None,
    id_pid: int,
    reports: list,
    grace: float = 0.3,
    max_extra: float = 30.0,
) -> dict:
    """One block: sets at ``rate`` for ``seconds`` (a burst sent at its start, and then on until the
    querier reported it, at most ``max_extra`` s more); the numbers."""
    pubs, count = drv.pubs["id_node"], drv.count["id_node"]
    spin, perf = drv.executor.spin_once, time.perf_counter
    for s in drv.stamps:
        s.clear()
    c0 = list(count)
    period = 1.0 / rate
    n = int(round(rate * seconds))
    send_ns = []  # wall time of every set's last publish
    cpu0 = id_cpu(id_pid)
    n_reports = len(reports)
    t_start = perf()
    t_start_ns = time.time_ns()
    if burst is not None:
        querier.send(burst)
    behind_max = 0.0
    j = 0
    out_size = querier.stdout_path.stat().st_size if burst is not None else 0
    while True:
        if j >= n:  # a loaded block goes on until the querier has reported (the whole burst inside it)
            if burst is None or j - n > rate * max_extra:
                break
            if (
                j % 50 == 0
                and querier.stdout_path.stat().st_size > out_size
                and len([x for x in br.read_json_lines(querier.stdout()) if "burst" in x]) > n_reports
            ):
                break
        t_due = t_start + j * period
        j += 1
        while True:
            now = perf()
            if now >= t_due:
                break
            spin(timeout_sec=t_due - now)
        behind_max = max(behind_max, now - t_due)
        for pub, m in zip(pubs, drv._next_pair()):
            pub.publish(m)
        send_ns.append(time.time_ns())
    n = j
    t_sent = perf()
    t_end_ns = time.time_ns()
    grace_end = t_sent + grace
    while perf() < grace_end and min(x - x0 for x, x0 in zip(count, c0)) < n:
        spin(timeout_sec=0.01)
    cpu1 = id_cpu(id_pid)
    received = min(x - x0 for x, x0 in zip(count, c0))
    sent_rate = n / (t_sent - t_start)
    gaps = []
    for stamps in drv.stamps:
        st = sorted(stamps)
        gaps.append(max((b - a for a, b in zip(st, st[1:])), default=math.inf) * 1e-6)
    worst = max(gaps)
    input_gap = max((b - a for a, b in zip(send_ns, send_ns[1:])), default=math.inf) * 1e-6
    out = {
        "seconds": t_sent - t_start,
        "sent": n,
        "sent_per_s": sent_rate,
        "received": received,
        "received_per_s": received / (t_sent - t_start),
        "ratio": received / n,
        "worst_gap_ms": worst,
        "worst_gap_periods": worst / (1e3 * period),
        "gap_ms_per_arm": gaps,
        "input_worst_gap_ms": input_gap,
        "driver_behind_max_ms": 1e3 * behind_max,
        "id_cpu_pct": 100 * (cpu1 - cpu0) / (t_sent - t_start + grace),
    }
    if burst is not None:  # wait for the querier's report (not driving meanwhile)

        def got() -> bool:
            if not querier.running():
                raise br.BenchError(f"querier exited: {querier.describe()}")
            lines = [x for x in br.read_json_lines(querier.stdout()) if "burst" in x]
            if len(lines) > n_reports:
                reports[:] = lines
                return True
            return False

        if not br.spin_until(drv.executor, got, 180.0, step=0.05):
            raise br.BenchError("the querier did not report its burst within 180 s")
        rep = reports[-1]
        out["burst"] = rep
        t0, t1 = rep["t_first_ns"], rep["t_last_ns"]
        out["burst_s"] = 1e-9 * (t1 - t0) if t1 else math.nan
        out["burst_inside_window"] = t1 <= t_end_ns
        if t1 > t0 and t1 <= t_end_ns:  # the rate while the queries were in flight
            sent_in = sum(1 for t in send_ns if t0 <= t <= t1)
            recv_in = min(sum(1 for t in stamps if t0 <= t <= t1) for stamps in drv.stamps)
            out["during_burst"] = {
                "sent": sent_in,
                "received": recv_in,
                "ratio": recv_in / sent_in if sent_in else math.nan,
            }
    out["window_start_ns"], out["window_end_ns"] = t_start_ns, t_end_ns
    drv.drain(0.1)
    return out


def status_values(node, executor, name: str, timeout: float = 2.0) -> dict:
    """The values of the next id_node /diagnostics status ``name``."""
    from diagnostic_msgs.msg import DiagnosticArray

    got: dict = {}

    def cb(msg) -> None:
        v = br.diagnostic_values(msg).get(name)
        if v is not None:
            got.update(v)

    sub = node.create_subscription(DiagnosticArray, "/diagnostics", cb, br.qos(50))
    try:
        br.spin_until(executor, lambda: bool(got), timeout)
    finally:
        node.destroy_subscription(sub)
    return got


def loadavg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--domain", type=int, default=None, help="ROS domain id (default: a free one in 80..101)")
    ap.add_argument("--config", default="paper.yaml", help="installed system config (default paper.yaml)")
    ap.add_argument("--rate", type=float, default=1000.0, help="joint-state sets per second (default 1000)")
    ap.add_argument("--window", type=float, default=3.0, help="s per block (default 3)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of baseline / 50 callers / baseline (default 3)")
    ap.add_argument("--callers", type=int, default=50, help="concurrent queries of the measured blocks (default 50)")
    ap.add_argument(
        "--overload", type=int, default=200, help="queries of the busy block (default 200; 0 = no such block)"
    )
    ap.add_argument("--clients", type=int, default=None, help="service clients in the querier (default --callers)")
    ap.add_argument(
        "--cached",
        action="store_true",
        help="do not change joint_weights before a burst (every query answered from the cache)",
    )
    ap.add_argument("--ratio-goal", type=float, default=0.95)
    ap.add_argument("--gap-goal", type=float, default=3.0, help="goal: worst gap <= this many control periods")
    ap.add_argument("--quick", action="store_true", help="1 round, 2 s windows")
    ap.add_argument("--keep-logs", action="store_true")
    ap.add_argument("--json", help="write the results here")
    a = ap.parse_args(argv)
    if a.quick:
        a.rounds, a.window = 1, 2.0
    clients = a.clients or a.callers
    br.exit_on_sigterm()
    try:
        id_exe = br.executable("id_node")
        config = br.installed_config(a.config)
        params_file = br.installed_config("id_node.yaml")
        domain = br.acquire_domain(a.domain)
    except br.BenchError as exc:
        print(f"bench_capacity_load: error: {exc}", file=sys.stderr)
        return 2
    log_dir = br.setup_environment(domain)
    import rclpy
    from _bench_nodes_driver import wait_reference_accepted
    from rclpy.executors import SingleThreadedExecutor
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    global MAX_PENDING_CAPACITY
    try:
        from coop_dynamics.nodes.id_node_tasks import MAX_PENDING_CAPACITY
    except ImportError:
        pass

    t_run = time.monotonic()
    system, q, dqs = br.system_inputs(config)
    results: dict = {
        "config": str(config),
        "params_file": str(params_file),
        "rate_hz": a.rate,
        "window_s": a.window,
        "rounds": a.rounds,
        "callers": a.callers,
        "overload": a.overload,
        "clients": clients,
        "fresh_capacity_per_burst": not a.cached,
        "max_pending_capacity": MAX_PENDING_CAPACITY,
        "loadavg_start": loadavg(),
        "uptime_before": br.uptime_line(),
        "fingerprint": br.install_fingerprint(),
        "blocks": [],
    }
    cpu_start = br.cpu_times()
    print(
        f"domain {domain}, logs in {log_dir}\n{results['uptime_before']}\n"
        f"{br.fingerprint_line(results['fingerprint'])}",
        flush=True,
    )
    rclpy.init()
    node = rclpy.create_node("bench_capacity_driver")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    procs = br.Processes(log_dir)
    with br.Session("bench_capacity_load", procs, node) as run:
        id_args = ["--params-file", params_file, "-p", f"config:={config}", *br.UNGUARDED]  # (not the guard)
        id_proc = procs.start("id_node", [id_exe, "--ros-args", *id_args])
        ref_pub = node.create_publisher(MultiDOFJointTrajectory, "/object/reference", br.qos(1, latched=True))
        ref_pub.publish(br.reference_message(system))
        drv = make_driver(node, executor, system, q, dqs)
        br.wait_matched(
            executor,
            [*drv.pubs["id_node"], ref_pub],
            drv.subs["id_node"],
            timeout=60.0,
            procs=[id_proc],
            what="id_node",
        )
        ref = wait_reference_accepted(node, executor, id_proc, 120.0)
        print(f"reference accepted ({ref.get('points')} points, IK {ref.get('ik_seconds')} s)", flush=True)
        querier = PipedProc(
            "querier", [sys.executable, str(Path(__file__).resolve()), "querier", "--clients", clients], log_dir
        )
        procs.processes.append(querier)
        ready = br.wait_ready(querier, 90.0)
        if not ready.get("ready"):
            raise br.BenchError(f"the querier's clients did not match {SERVICE}: {querier.describe()}")
        print(f"querier ready ({clients} clients)", flush=True)
        reports: list = []
        weights0 = [1.0] * system.dof  # id_node.yaml's joint_weights
        n_burst = [0]

        def burst(n: int) -> dict:
            n_burst[0] += 1
            w = None if a.cached else [weights0[0] * (1.0 + 1e-3 * n_burst[0]), *weights0[1:]]
            return {"n": n, "weights": w}

        drive_block(drv, a.rate, 0.5, None, None, id_proc.pid, reports)  # warm-up
        plan = [("baseline", 0), ("callers", a.callers), ("baseline", 0)] * a.rounds
        if a.overload:
            plan += [("overload", a.overload), ("baseline", 0)]
        for i, (kind, n) in enumerate(plan):
            row = drive_block(
                drv, a.rate, a.window, querier if n else None, burst(n) if n else None, id_proc.pid, reports
            )
            row.update(kind=kind, queries=n, block=i, round=min(i // 3, a.rounds - 1) if i < 3 * a.rounds else None)
            results["blocks"].append(row)
            extra = ""
            if n:
                b = row["burst"]
                extra = (
                    f" over {row['seconds']:.1f} s; {b['answered']}/{n} answered: {b['ok']} ok, {b['busy']} busy, {b['failed_other']} other, "
                    f"in {row['burst_s']:.2f} s"
                )
            print(
                f"block {i + 1}/{len(plan)} {kind}: {row['received_per_s']:.0f}/{row['sent_per_s']:.0f} per s "
                f"({100 * row['ratio']:.1f} %), worst gap {row['worst_gap_ms']:.1f} ms{extra}",
                flush=True,
            )
            if not id_proc.running():
                raise br.BenchError(f"id_node exited: {id_proc.describe()}")
        results["control_status_end"] = status_values(node, executor, "/id_node: control")
        results["inputs_status_end"] = status_values(node, executor, "/id_node: inputs")
        results["nonfinite_effort_values"] = drv.nonfinite
        results["id_running_at_end"] = id_proc.running()
    status = run.status
    results["loadavg_end"] = loadavg()
    results["uptime_after"] = br.uptime_line()
    results["machine_cpu"] = br.cpu_share(cpu_start, br.cpu_times())
    results["run_seconds"] = time.monotonic() - t_run
    summarize(results, a)
    report(results, a)
    br.write_json(a.json, results)
    br.cleanup(log_dir, a.keep_logs or status != 0)
    return status


def summarize(res: dict, a) -> None:
    """Each loaded block against the mean of the baselines before and after it."""
    blocks = res["blocks"]
    for i, b in enumerate(blocks):
        if b["kind"] == "baseline":
            continue
        around = [blocks[j] for j in (i - 1, i + 1) if 0 <= j < len(blocks) and blocks[j]["kind"] == "baseline"]
        base = sum(x["received_per_s"] for x in around) / len(around) if around else math.nan
        b["baseline_received_per_s"] = base
        b["vs_baseline"] = b["received_per_s"] / base if around and base else math.nan
    loaded = [b for b in blocks if b["kind"] == "callers"]
    res["goal"] = {
        "ratio_min": min((b["ratio"] for b in loaded), default=math.nan),
        "worst_gap_periods_max": max((b["worst_gap_periods"] for b in loaded), default=math.nan),
        "baseline_worst_gap_periods_max": max(
            (b["worst_gap_periods"] for b in blocks if b["kind"] == "baseline"), default=math.nan
        ),
    }
    g = res["goal"]
    g["ratio_met"] = bool(loaded) and g["ratio_min"] >= a.ratio_goal
    g["gap_met"] = bool(loaded) and g["worst_gap_periods_max"] <= a.gap_goal


def report(res: dict, a) -> None:
    print()
    period_ms = 1e3 / a.rate
    print(
        f"id_node (installed id_node.yaml, {Path(res['config']).name}) at {a.rate:g} Hz, {a.window:g} s blocks; "
        f"queries from a separate process ({res['clients']} clients; "
        f"{'a new joint_weights before each burst: its first query computes' if res['fresh_capacity_per_burst'] else 'cached answers'}); "
        f"gap = worst interval between consecutive effort_commands of an arm (reception stamps), "
        f"period {period_ms:g} ms; input gap = the same between this driver's sets (its own stalls)"
    )
    rows = []
    for b in res["blocks"]:
        q = b.get("burst", {})
        d = b.get("during_burst", {})
        rows.append(
            [
                b["block"] + 1,
                b["kind"],
                b["queries"],
                b["sent_per_s"],
                b["received_per_s"],
                100 * b["ratio"],
                100 * b.get("vs_baseline", math.nan),
                b["worst_gap_ms"],
                b["worst_gap_periods"],
                b["input_worst_gap_ms"],
                b["id_cpu_pct"],
                f"{q['ok']}/{q['busy']}/{q['failed_other']}/{q['unanswered']}" if q else "",
                b.get("burst_s", math.nan),
                q.get("answer_s", {}).get("p50", math.nan) if q else math.nan,
                q.get("answer_s", {}).get("max", math.nan) if q else math.nan,
                100 * d.get("ratio", math.nan) if d else math.nan,
            ]
        )
    print(
        br.table(
            [
                "block",
                "kind",
                "queries",
                "sets sent/s",
                "commands/s",
                "received %",
                "/ baselines %",
                "worst gap ms",
                "gap periods",
                "input gap ms",
                "id_node CPU %",
                "ok/busy/other/none",
                "burst s",
                "answer p50 s",
                "answer max s",
                "received % in burst",
            ],
            rows,
        )
    )
    g = res.get("goal", {})
    if g:
        print(
            f"\ngoals with {a.callers} callers: received >= {100 * a.ratio_goal:g} % of sent: "
            f"{'met' if g['ratio_met'] else 'NOT met'} (min {100 * g['ratio_min']:.1f} %); worst gap <= "
            f"{a.gap_goal:g} periods: {'met' if g['gap_met'] else 'NOT met'} (max {g['worst_gap_periods_max']:.1f}; "
            f"baselines' max {g['baseline_worst_gap_periods_max']:.1f})"
        )
    over = [b for b in res["blocks"] if b["kind"] == "overload"]
    a_timeout = QUERIER_TIMEOUT
    for b in over:
        q = b["burst"]
        print(
            f"{b['queries']} callers: {q['answered']} answered ({q['unanswered']} not within {a_timeout:g} s), "
            f"{q['ok']} ok, {q['busy']} busy (queue bound {res['max_pending_capacity']}), {q['failed_other']} other"
        )
    cs = res.get("control_status_end", {})
    ins = res.get("inputs_status_end", {})
    if cs or ins:
        print(
            f"id_node /diagnostics at the end: capacity_busy {cs.get('capacity_busy')}, commands "
            f"{cs.get('commands')}; inputs: " + ", ".join(f"{k} {v}" for k, v in ins.items() if "rejected" in k)
        )
    print(f"non-finite effort values: {res.get('nonfinite_effort_values')}")
    print(br.fingerprint_line(res.get("fingerprint", {})))
    mc = res.get("machine_cpu", {})
    print(
        f"load average (1/5/15 min) at start {res.get('loadavg_start')}, at end {res.get('loadavg_end')}; "
        f"run {res.get('run_seconds', math.nan):.0f} s; machine CPU busy {mc.get('busy_pct', math.nan):.0f} %, "
        f"stolen {mc.get('steal_pct', math.nan):.1f} %"
    )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "querier":
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sys.exit(_querier_main(sys.argv[2:]))
    sys.exit(main())
