"""Node speed benchmark (issue 3): id_node latency and rate beside a bare rclpy echo node;
plant_node real-time factor.

Run (after ``scripts/setup.sh``; ``source scripts/env.sh`` or call the venv's python):

    .venv/bin/python benchmarks/bench_nodes.py [--domain 87] [--json out.json]
    .venv/bin/python benchmarks/bench_nodes.py --quick          # shorter, for a smoke check

What it does, all in one run (absolute times on a shared 2-core machine are noisy: compare
the ratios, which are measured side by side):

1. Starts the INSTALLED ``id_node`` (paper config) and the other targets of ``--targets``: bare
   echo nodes (``_bench_ros.py echo``, prefix /<target>): ``echo_st`` on rclpy's
   SingleThreadedExecutor (the baseline of the ratios), ``echo_ev`` on
   rclpy.experimental.EventsExecutor (what id_node spins), optionally ``echo_mt`` on
   MultiThreadedExecutor(num_threads=2); optionally ``id_st``, a second installed id_node with
   ``COOP_ID_NODE_EXECUTOR=single``, and ``id_base`` (``--base-id FILE``), id_node from another
   source file (e.g. the previous commit's) on the installed library: before/after in one run.
   Publishes a whole-trajectory reference (the reference_node default: quintic move, 151
   points) latched on /object/reference and waits until every id_node target's /diagnostics
   says the trajectory was accepted.
2. Latency, one in flight (ping-pong): this process publishes arm1's then arm2's
   ``JointState`` (initial positions, loop-consistent random velocities, stamps +1 ms per
   set) and measures from just before publishing arm2's message to the receipt of both
   ``effort_commands``; at most one set per ms; a set unanswered after 1 s is lost. Blocks of ``--block-seconds`` alternate
   between the targets ``--blocks`` times, so drift in the machine load hits all of them alike.
3. Rate, open loop: for every rate of ``--rates`` the driver publishes sets on a fixed
   schedule for ``--rate-seconds`` and counts the answered sets (min over the arms) and the
   answer rate; the echo nodes show what the driver + rclpy + machine can do at all.
4. plant_node: ``lockstep:=true`` answered by a zero-torque controller in this process, and
   ``rate_factor:=0`` free-running with no subscribers on its state topics (wall time from
   its own log stamps: ready line -> "reached t = ..." line), ``--plant-sim`` s at dt 1 ms.
"""
from __future__ import annotations

import argparse
import math
import re
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import _bench_ros as br  # noqa: E402

#: every target this benchmark knows; ``--targets`` picks some (default DEFAULT_TARGETS)
ALL_TARGETS = ("id_node", "id_st", "id_base", "echo_st", "echo_ev", "echo_mt")
DEFAULT_TARGETS = ("id_node", "echo_st", "echo_ev")
TARGETS = DEFAULT_TARGETS  # set from --targets in main()
PREFIX = {"id_node": "", "id_st": "/id_st", "id_base": "/id_base", "echo_st": "/echo_st", "echo_ev": "/echo_ev",
          "echo_mt": "/echo_mt"}
#: the id_node targets (not echoes): each gets the reference and is waited for until it accepted it
ID_TARGETS = ("id_node", "id_st", "id_base")
#: echo targets and their executors: SingleThreadedExecutor, rclpy.experimental.EventsExecutor,
#: MultiThreadedExecutor(num_threads=2)
ALL_EXECUTORS = {"echo_st": "single", "echo_ev": "events", "echo_mt": "multi"}
EXECUTOR = {t: e for t, e in ALL_EXECUTORS.items() if t in TARGETS}
ARMS = ("arm1", "arm2")


def _remapped(name: str) -> list[str]:
    """ROS arguments: node ``name``, its topics under /<name> (the reference topic stays shared)."""
    remaps = [f"/{a}/{t}:=/{name}/{a}/{t}" for a in ARMS for t in ("joint_states", "effort_commands")]
    remaps += [f"/object/internal_wrench:=/{name}/object/internal_wrench", f"/diagnostics:=/{name}/diagnostics",
               f"__node:={name}"]
    return [x for r in remaps for x in ("-r", r)]


def id_st_command(id_exe: Path, config: Path) -> list:
    """A second installed id_node on the SingleThreadedExecutor (``COOP_ID_NODE_EXECUTOR=single``),
    node ``id_st``, its topics remapped under /id_st."""
    return [id_exe, "--ros-args", "-p", f"config:={config}", *_remapped("id_st")]


def base_env(items: list[str] | None) -> dict[str, str]:
    """``--base-env NAME=VALUE`` items as a dict."""
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise br.BenchError(f"--base-env {item!r}: expected NAME=VALUE")
        out[name] = value
    return out


def id_base_command(source: Path, log_dir: Path, config: Path) -> list:
    """id_node from another ``id_node.py`` (``--base-id``; e.g. the last commit's, from ``git show``),
    run against a copy of the installed package with only that file replaced (so the library,
    physics included, is the same as the installed id_node's), node ``id_base`` under /id_base."""
    import shutil
    site = next((br.install_prefix() / "lib").glob("python3*/site-packages"))
    base = log_dir / "id_base_site"
    if not base.exists():
        for pkg in ("coop_dynamics", "msg_adapters"):
            shutil.copytree(site / pkg, base / pkg, ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copyfile(source, base / "coop_dynamics" / "nodes" / "id_node.py")
    code = (f"import sys; sys.path.insert(0, {str(base)!r}); "
            "from coop_dynamics.nodes.id_node import main; sys.exit(main())")
    return [sys.executable, "-c", code, "--ros-args", "-p", f"config:={config}", *_remapped("id_base")]


class Driver:
    """This process's node: joint-state publishers and effort subscriptions for every target."""

    def __init__(self, node, executor, system, q, dqs) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        self.node, self.executor = node, executor
        self.pubs = {t: [node.create_publisher(JointState, f"{PREFIX[t]}/{a}/joint_states", br.qos(100))
                         for a in ARMS] for t in TARGETS}
        self.count = {t: [0, 0] for t in TARGETS}
        self.t_recv = {t: [0.0, 0.0] for t in TARGETS}
        self.t_recv_ns = {t: [0, 0] for t in TARGETS}  # middleware reception stamps, system clock
        self.nonfinite = 0
        self.subs = {t: [br.batched_subscription(node, Float64MultiArray, f"{PREFIX[t]}/{a}/effort_commands",
                                                 self._cb(t, i), br.qos(1000), with_info=True)
                         for i, a in enumerate(ARMS)]
                     for t in TARGETS}
        slices = system.arm_slices
        names = [list(arm.joint_names) for arm in system.arms]
        qs = [q[sl].tolist() for sl in slices]
        self.msgs = []  # per velocity sample: (msg arm1, msg arm2), positions fixed
        for dq in dqs:
            pair = []
            for k in range(2):
                m = JointState(name=names[k], position=qs[k], velocity=dq[slices[k]].tolist())
                pair.append(m)
            self.msgs.append(pair)
        self.k = 0  # sets sent in total (the stamp is k ms)
        self.pids: dict[str, int] = {}  # target -> pid, for CPU time per set

    def _cpu(self, target: str) -> tuple[float, float]:
        import os
        return br.cpu_seconds(self.pids.get(target, -1)), br.cpu_seconds(os.getpid())

    def _cb(self, target: str, i: int):
        count, t_recv, t_recv_ns = self.count[target], self.t_recv[target], self.t_recv_ns[target]
        perf = time.perf_counter

        def cb(msg, info) -> None:
            t_recv[i] = perf()
            t_recv_ns[i] = info.get("received_timestamp") or time.time_ns()
            count[i] += 1
            if not all(math.isfinite(x) for x in msg.data):
                self.nonfinite += 1
        return cb

    def _next_pair(self):
        pair = self.msgs[self.k % len(self.msgs)]
        sec, nsec = divmod(self.k * 1_000_000, 1_000_000_000)
        for m in pair:
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        self.k += 1
        return pair

    # ---------------------------------------------------------------- ping-pong
    def pingpong(self, target: str, seconds: float, period: float = 1e-3, timeout: float = 1.0):
        pubs, count, t_recv = self.pubs[target], self.count[target], self.t_recv[target]
        t_recv_ns = self.t_recv_ns[target]
        spin = self.executor.spin_once
        perf = time.perf_counter
        lat, lat_cb, lost = [], [], 0
        cpu0 = self._cpu(target)
        t_end = perf() + seconds
        t_next = perf()
        while perf() < t_end:
            now = perf()
            if now < t_next:
                time.sleep(t_next - now)
            m1, m2 = self._next_pair()
            c1, c2 = count
            pubs[0].publish(m1)
            t0 = perf()
            t0_ns = time.time_ns()
            pubs[1].publish(m2)
            t_next = t0 + period
            deadline = t0 + timeout
            while (count[0] == c1 or count[1] == c2) and perf() < deadline:
                spin(timeout_sec=max(deadline - perf(), 0.0))
            if count[0] > c1 and count[1] > c2:
                lat.append(1e-9 * (max(t_recv_ns) - t0_ns))
                lat_cb.append(max(t_recv) - t0)
            else:
                lost += 1
                drain_end = perf() + 0.05  # a late answer must not count for the next ping
                while perf() < drain_end:
                    spin(timeout_sec=0.01)
        cpu1 = self._cpu(target)
        return lat, lost, cpu1[0] - cpu0[0], cpu1[1] - cpu0[1], lat_cb

    # ---------------------------------------------------------------- open loop
    def openloop(self, target: str, rate: float, seconds: float, grace: float = 0.3):
        pubs, count, t_recv = self.pubs[target], self.count[target], self.t_recv[target]
        spin = self.executor.spin_once
        perf = time.perf_counter
        c0 = list(count)
        cpu0 = self._cpu(target)
        period = 1.0 / rate
        n = int(round(rate * seconds))
        t_start = perf()
        behind_max = 0.0
        for j in range(n):
            t_due = t_start + j * period
            while True:
                now = perf()
                if now >= t_due:
                    break
                spin(timeout_sec=t_due - now)
            behind_max = max(behind_max, now - t_due)
            m1, m2 = self._next_pair()
            pubs[0].publish(m1)
            pubs[1].publish(m2)
        t_sent = perf()
        grace_end = t_sent + grace
        while perf() < grace_end and min(count[0] - c0[0], count[1] - c0[1]) < n:
            spin(timeout_sec=0.01)
        answered = min(count[0] - c0[0], count[1] - c0[1])
        cpu1 = self._cpu(target)
        t_last = max(t_recv)
        span = max(t_last - t_start, 1e-9) if answered else math.nan
        return {"target": target, "rate_hz": rate, "sent": n, "send_rate_hz": n / (t_sent - t_start),
                "answered": answered, "fraction": answered / n, "answer_rate_hz": answered / span if answered else 0.0,
                "driver_behind_max_ms": 1e3 * behind_max,
                "target_cpu_pct": 100 * (cpu1[0] - cpu0[0]) / (t_sent - t_start + grace),
                "target_cpu_ms_per_answer": 1e3 * (cpu1[0] - cpu0[0]) / answered if answered else math.nan,
                "driver_cpu_pct": 100 * (cpu1[1] - cpu0[1]) / (t_sent - t_start + grace)}

    def drain(self, seconds: float = 0.2) -> None:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            self.executor.spin_once(timeout_sec=0.01)


def wait_reference_accepted(node, executor, proc, timeout: float, topic: str = "/diagnostics") -> dict:
    """Wait for id_node's /diagnostics 'id_node: reference' status with accepted: trajectory."""
    from diagnostic_msgs.msg import DiagnosticArray
    seen: dict = {}

    def cb(msg) -> None:
        vals = br.diagnostic_values(msg)
        if "id_node: reference" in vals:
            seen.update(vals["id_node: reference"])

    sub = node.create_subscription(DiagnosticArray, topic, cb, br.qos(50))
    try:
        def ok() -> bool:
            if not proc.running():
                raise br.BenchError(f"id_node exited: {proc.describe()}")
            return seen.get("accepted") == "trajectory"
        if not br.spin_until(executor, ok, timeout):
            raise br.BenchError(f"id_node did not accept the reference trajectory within {timeout:g} s "
                                f"(last reference status {seen}); {proc.describe()}")
    finally:
        node.destroy_subscription(sub)
    return dict(seen)


# -------------------------------------------------------------------------------- restarts
def restart_rounds(node, executor, procs: br.Processes, id_exe: Path, config: Path, rounds: int,
                   rates: tuple[float, ...] = (100.0, 250.0), seconds: float = 3.0,
                   base_source: Path | None = None, base_vars: list[str] | None = None) -> list[dict]:
    """Each round starts every target afresh, one at a time, and runs the open-loop test at low
    rates: shows whether a slow run is the node's code or its executor's state."""
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    system, q, dqs = br.paper_inputs(config)
    drv = Driver(node, executor, system, q, dqs)
    ref_pub = node.create_publisher(MultiDOFJointTrajectory, "/object/reference", br.qos(1, latched=True))
    ref_pub.publish(br.reference_message(system))
    rows = []
    try:
        for rnd in range(rounds):
            for tgt in TARGETS:
                env = None
                if tgt == "id_node":
                    cmd = [id_exe, "--ros-args", "-p", f"config:={config}"]
                elif tgt == "id_st":
                    cmd, env = id_st_command(id_exe, config), {"COOP_ID_NODE_EXECUTOR": "single"}
                elif tgt == "id_base":
                    cmd, env = id_base_command(base_source, procs.log_dir, config), base_env(base_vars)
                else:
                    cmd = br.helper_cmd("echo", "--prefix", PREFIX[tgt], "--executor", EXECUTOR[tgt])
                proc = procs.start(f"{tgt}_round{rnd}", cmd, env=env)
                is_id = tgt in ID_TARGETS
                try:
                    br.wait_matched(executor, drv.pubs[tgt] + ([ref_pub] if is_id else []), drv.subs[tgt],
                                    procs=[proc], what=tgt)
                    if is_id:
                        wait_reference_accepted(node, executor, proc, 60.0, topic=f"{PREFIX[tgt]}/diagnostics")
                    drv.pids[tgt] = proc.pid
                    for rate in rates:
                        r = drv.openloop(tgt, rate, seconds)
                        r["round"] = rnd
                        rows.append(r)
                        drv.drain(0.2)
                finally:
                    proc.stop()
                    procs.procs.remove(proc)
            print(f"restart round {rnd + 1}/{rounds} done", flush=True)
    finally:
        for x in (*[p for t in TARGETS for p in drv.pubs[t]], ref_pub):
            node.destroy_publisher(x)
        for x in (s for t in TARGETS for s in drv.subs[t]):
            node.destroy_subscription(x)
    return rows


# -------------------------------------------------------------------------------- plant
def parse_log_times(text: str, node: str = "plant_node") -> list[tuple[float, str]]:
    return [(float(m.group(1)), m.group(2)) for m in re.finditer(
        rf"\[(\d+\.\d+)\] \[{node}\]: (.*)", text)]


def plant_lockstep(node, executor, procs: br.Processes, exe: Path, config: Path, sim: float, dt: float,
                   bare: str | None = None) -> dict:
    """plant_node in lockstep answered by a zero-torque controller in this process; with ``bare``
    (an executor name) the same protocol against ``_bench_ros.py stepper`` (no physics) instead."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from diagnostic_msgs.msg import DiagnosticArray
    final_ns = int(round(sim * 1e9))
    stamps = [None, None]
    answered: set[int] = set()
    st = {"first": None, "last": None, "answers": 0, "final_seen": False, "ready": False}
    diag: dict = {}
    pubs = [node.create_publisher(Float64MultiArray, f"/{a}/effort_commands", br.qos(10)) for a in ARMS]
    zero = Float64MultiArray(data=[0.0, 0.0, 0.0])

    def cb(i: int):
        def f(msg) -> None:
            t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            now = time.perf_counter()
            stamps[i] = t
            # answer only once our command publishers are matched (a lost answer to state 0
            # would be harmless, since the plant republishes it, but must not be marked done)
            if st["ready"] and stamps[0] == stamps[1] and t not in answered:
                if st["first"] is None:
                    st["first"] = now
                answered.add(t)
                st["last"] = now
                if t >= final_ns:
                    st["final_seen"] = True
                    return
                for p in pubs:
                    p.publish(zero)
                st["answers"] += 1
        return f

    def dcb(msg) -> None:
        v = br.diagnostic_values(msg).get("plant_node: simulation")
        if v:
            diag.setdefault("all", []).append(v)

    subs = [node.create_subscription(JointState, f"/{a}/joint_states", cb(i), br.qos(10)) for i, a in enumerate(ARMS)]
    dsub = node.create_subscription(DiagnosticArray, "/diagnostics", dcb, br.qos(50))
    if bare is not None:
        proc = procs.start(f"stepper_{bare}", br.helper_cmd("stepper", "--steps", int(round(sim / dt)),
                                                            "--dt-ns", int(round(dt * 1e9)), "--executor", bare))
    else:
        proc = procs.start("plant_lockstep", [exe, "--ros-args", "-p", f"config:={config}", "-p", "lockstep:=true",
                                              "-p", f"dt:={dt}", "-p", f"duration:={sim}"])
    try:
        br.wait_matched(executor, pubs, subs, procs=[proc], what="plant_node lockstep")
        st["ready"] = True
        timeout = 30.0 + 200.0 * sim
        if not br.spin_until(executor, lambda: st["final_seen"] or not proc.running(), timeout, step=0.05):
            raise br.BenchError(f"plant_node lockstep did not reach t = {sim} s within {timeout:g} s "
                                f"({st['answers']} steps answered); {proc.describe()}")
        br.spin_until(executor, lambda: not proc.running(), 10.0, step=0.05)
        rc = proc.wait_exit(5.0)
    finally:
        proc.stop()
        for s in (*subs, dsub):
            node.destroy_subscription(s)
        for p in pubs:
            node.destroy_publisher(p)
    wall = st["last"] - st["first"]
    steps = st["answers"]
    step_ms = [float(v["step_time_mean_ms"]) for v in diag.get("all", []) if float(v.get("steps", 0)) > 0
               and float(v["step_time_mean_ms"]) > 0]
    mode = "lockstep + zero-torque controller" if bare is None else f"bare stepper ({bare}), no physics, same protocol"
    return {"mode": mode, "sim_s": steps * dt, "wall_s": wall,
            "rtf": steps * dt / wall, "steps": steps, "wall_per_step_ms": 1e3 * wall / max(steps, 1),
            "core_step_ms": (sum(step_ms) / len(step_ms)) if step_ms else math.nan, "exit_code": rc}


def plant_free(procs: br.Processes, exe: Path, config: Path, sim: float, dt: float) -> dict:
    proc = procs.start("plant_free", [exe, "--ros-args", "-p", f"config:={config}", "-p", "lockstep:=false",
                                      "-p", "rate_factor:=0.0", "-p", f"dt:={dt}", "-p", f"duration:={sim}"])
    try:
        rc = proc.wait_exit(30.0 + 200.0 * sim)
        if rc is None:
            raise br.BenchError(f"plant_node free-running did not finish: {proc.describe()}")
    finally:
        proc.stop()
    lines = parse_log_times(proc.stderr())
    start = next((t for t, text in lines if "free-running" in text), None)
    end = next((t for t, text in lines if text.startswith("reached t =")), None)
    m = next((re.search(r"after (\d+) steps", text) for t, text in lines if text.startswith("reached t =")), None)
    if start is None or end is None:
        raise br.BenchError(f"plant_node free-running: no start/finish log lines; {proc.describe()}")
    steps = int(m.group(1)) if m else int(round(sim / dt))
    wall = end - start
    return {"mode": "free-running, rate_factor 0, no subscribers", "sim_s": steps * dt, "wall_s": wall,
            "rtf": steps * dt / wall, "steps": steps, "wall_per_step_ms": 1e3 * wall / max(steps, 1),
            "core_step_ms": math.nan, "exit_code": rc}


# -------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--domain", type=int, default=None, help="ROS domain id (default: a free one in 80..101)")
    ap.add_argument("--blocks", type=int, default=4, help="latency blocks per target (interleaved)")
    ap.add_argument("--block-seconds", type=float, default=3.0)
    ap.add_argument("--rates", default="250,500,1000,2000", help="open-loop rates, Hz")
    ap.add_argument("--rate-seconds", type=float, default=3.0)
    ap.add_argument("--plant-sim", type=float, default=1.0, help="sim seconds per plant run")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--restarts", type=int, default=0, metavar="N",
                    help="also N rounds of fresh id_node/echo_mt/echo_st processes at 100 and 250 Hz")
    ap.add_argument("--skip-plant", action="store_true")
    ap.add_argument("--skip-id", action="store_true")
    ap.add_argument("--targets", default=",".join(DEFAULT_TARGETS),
                    help=f"comma-separated targets of the latency/rate tests, from {', '.join(ALL_TARGETS)}; "
                         "id_node and echo_st are always measured (the ratios are against echo_st)")
    ap.add_argument("--base-id", type=Path, metavar="ID_NODE_PY",
                    help="also measure target id_base: id_node from this id_node.py (e.g. "
                         "`git show HEAD~1:coop_dynamics/nodes/id_node.py > /tmp/id_node_base.py`) on the installed library")
    ap.add_argument("--base-env", action="append", default=[], metavar="NAME=VALUE",
                    help="environment of id_base only (repeatable), e.g. COOP_DYNAMICS_PURE_PYTHON=1 for the "
                         "Python physics the base code ran with")
    ap.add_argument("--quick", action="store_true", help="1 block of 1.5 s, 1.5 s per rate, 0.5 s of plant sim")
    ap.add_argument("--keep-logs", action="store_true", help="keep the processes' logs (removed after a clean run)")
    ap.add_argument("--json", help="write the results here")
    a = ap.parse_args(argv)
    if a.quick:
        a.blocks, a.block_seconds, a.rate_seconds, a.plant_sim = 1, 1.5, 1.5, 0.5
    rates = [float(r) for r in a.rates.split(",") if r]
    global TARGETS, EXECUTOR
    wanted = {t.strip() for t in a.targets.split(",") if t.strip()} | {"id_node", "echo_st"}
    unknown = wanted - set(ALL_TARGETS)
    if unknown:
        print(f"bench_nodes: error: unknown --targets {', '.join(sorted(unknown))} (choose from {', '.join(ALL_TARGETS)})",
              file=sys.stderr)
        return 2
    if a.base_id is not None:
        if not a.base_id.is_file():
            print(f"bench_nodes: error: --base-id {a.base_id}: no such file", file=sys.stderr)
            return 2
        wanted.add("id_base")
    elif "id_base" in wanted:
        print("bench_nodes: error: target id_base needs --base-id FILE", file=sys.stderr)
        return 2
    TARGETS = tuple(t for t in ALL_TARGETS if t in wanted)
    EXECUTOR = {t: e for t, e in ALL_EXECUTORS.items() if t in TARGETS}

    try:
        id_exe, plant_exe = br.executable("id_node"), br.executable("plant_node")
        config = br.installed_config()
        domain = br.acquire_domain(a.domain)
    except br.BenchError as exc:
        print(f"bench_nodes: error: {exc}", file=sys.stderr)
        return 2
    log_dir = br.setup_environment(domain)
    br.exit_on_sigterm()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    results: dict = {"domain": domain, "uptime_before": br.uptime_line(), "log_dir": str(log_dir),
                     "fingerprint": br.install_fingerprint()}
    print(f"domain {domain}, logs in {log_dir}\n{results['uptime_before']}\n{br.fingerprint_line(results['fingerprint'])}",
          flush=True)
    rclpy.init()
    node = rclpy.create_node("bench_nodes_driver")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    procs = br.Processes(log_dir)
    status = 0
    try:
        if not a.skip_id:
            system, q, dqs = br.paper_inputs(config)
            idp = procs.start("id_node", [id_exe, "--ros-args", "-p", f"config:={config}"])
            echo = {t: procs.start(t, br.helper_cmd("echo", "--prefix", PREFIX[t], "--executor", EXECUTOR[t]))
                    for t in EXECUTOR}
            # the other id_node targets are not echoes, but started, stopped and timed like them
            if "id_st" in TARGETS:
                echo["id_st"] = procs.start("id_st", id_st_command(id_exe, config), env={"COOP_ID_NODE_EXECUTOR": "single"})
            if "id_base" in TARGETS:
                echo["id_base"] = procs.start("id_base", id_base_command(a.base_id, log_dir, config),
                                              env=base_env(a.base_env))
            ref_pub = node.create_publisher(MultiDOFJointTrajectory, "/object/reference", br.qos(1, latched=True))
            ref_pub.publish(br.reference_message(system))
            drv = Driver(node, executor, system, q, dqs)
            drv.pids = {"id_node": idp.pid, **{t: p.pid for t, p in echo.items()}}
            all_pubs = [p for t in TARGETS for p in drv.pubs[t]] + [ref_pub]
            all_subs = [s for t in TARGETS for s in drv.subs[t]]
            br.wait_matched(executor, all_pubs, all_subs, procs=[idp, *echo.values()], what="id_node/echo")
            t = time.monotonic()
            ref_status = wait_reference_accepted(node, executor, idp, 60.0)
            for other in ("id_st", "id_base"):
                if other in TARGETS:
                    wait_reference_accepted(node, executor, echo[other], 60.0, topic=f"{PREFIX[other]}/diagnostics")
            print(f"reference accepted by id_node ({ref_status.get('points')} points, "
                  f"IK {float(ref_status.get('ik_seconds', 'nan')):.2f} s), waited {time.monotonic() - t:.1f} s", flush=True)
            for tgt in TARGETS:  # warm-up (caches, first-use allocations)
                drv.pingpong(tgt, 0.5)
            drv.drain()

            lat = {tgt: [] for tgt in TARGETS}
            lost = {tgt: 0 for tgt in TARGETS}
            cpu = {tgt: 0.0 for tgt in TARGETS}
            lat_cb = {tgt: [] for tgt in TARGETS}
            for b in range(a.blocks):
                order = TARGETS[b % len(TARGETS):] + TARGETS[:b % len(TARGETS)]
                for tgt in order:
                    l, n_lost, c_target, _, l_cb = drv.pingpong(tgt, a.block_seconds)
                    lat[tgt] += l
                    lat_cb[tgt] += l_cb
                    lost[tgt] += n_lost
                    cpu[tgt] += c_target
                    drv.drain(0.05)
                print(f"latency block {b + 1}/{a.blocks} done", flush=True)
            lat_stats = {tgt: br.stats(lat[tgt], 1e6) for tgt in TARGETS}
            for tgt in TARGETS:
                lat_stats[tgt]["lost"] = lost[tgt]
                lat_stats[tgt]["over_5ms"] = sum(1 for x in lat[tgt] if x > 5e-3)
                lat_stats[tgt]["to_driver_callback_us"] = br.stats(lat_cb[tgt], 1e6)
                lat_stats[tgt]["cpu_ms_per_set"] = 1e3 * cpu[tgt] / max(len(lat[tgt]), 1)
            results["latency_us"] = lat_stats

            rate_rows = []
            for rate in rates:
                for tgt in TARGETS:
                    r = drv.openloop(tgt, rate, a.rate_seconds)
                    rate_rows.append(r)
                    drv.drain(0.1)
                print(f"rate {rate:g} Hz done", flush=True)
            results["rate"] = rate_rows
            results["nonfinite_effort_values"] = drv.nonfinite
            results["id_node_running_at_end"] = idp.running()
            for p in (idp, *echo.values()):
                rc = p.stop()
                if rc not in (0, -2, None) or p.killed:
                    results.setdefault("stop_problems", []).append(f"{p.name}: exit {rc}, killed={p.killed}")
            for p in drv.pubs.values():
                for x in p:
                    node.destroy_publisher(x)
            for s in drv.subs.values():
                for x in s:
                    node.destroy_subscription(x)
            node.destroy_publisher(ref_pub)

        if a.restarts > 0:
            results["restarts"] = restart_rounds(node, executor, procs, id_exe, config, a.restarts,
                                                 base_source=a.base_id, base_vars=a.base_env)
        if not a.skip_plant:
            results["plant"] = [plant_lockstep(node, executor, procs, plant_exe, config, a.plant_sim, a.dt),
                                plant_lockstep(node, executor, procs, plant_exe, config, a.plant_sim, a.dt,
                                               bare="events"),
                                plant_free(procs, plant_exe, config, a.plant_sim, a.dt)]
    except br.BenchError as exc:
        print(f"bench_nodes: error: {exc}", file=sys.stderr)
        status = 1
    except KeyboardInterrupt:
        print("bench_nodes: interrupted", file=sys.stderr)
        status = 130
    finally:
        procs.stop_all()
        node.destroy_node()
        rclpy.try_shutdown()
    results["uptime_after"] = br.uptime_line()
    report(results, a)
    br.write_json(a.json, results)
    br.cleanup(log_dir, a.keep_logs or status != 0)
    return status


def report(res: dict, a) -> None:
    print()
    if "latency_us" in res:
        ls = res["latency_us"]
        echo = ls["echo_st"]
        print(f"id_node latency, one set in flight, publish of arm2's JointState -> both effort_commands received "
              f"(middleware reception stamps; µs; {a.blocks} interleaved blocks of {a.block_seconds:g} s per target)")
        rows = []
        for t in TARGETS:
            s = ls[t]
            rows.append([t, s["n"], s["lost"], s["over_5ms"], s["p50"], s["p99"], s["max"], s["cpu_ms_per_set"],
                         s["p50"] / echo["p50"] if echo["n"] else math.nan,
                         s["p99"] / echo["p99"] if echo["n"] else math.nan])
        print(br.table(["target", "sets", "lost (> 1 s)", "> 5 ms", "p50 µs", "p99 µs", "max µs", "CPU ms/set", "p50 / echo_st", "p99 / echo_st"], rows))
        p99r = ls["id_node"]["p99"] / echo["p99"] if echo["n"] else math.nan
        print(f"goal id_node p99 <= 2x echo p99: {'met' if p99r <= 2 else 'NOT met'} ({p99r:.2f}x); to the driver's "
              "callback instead (adds this process's executor): " + ", ".join(
                  f"{t} p50 {ls[t]['to_driver_callback_us']['p50']:.0f} / p99 {ls[t]['to_driver_callback_us']['p99']:.0f} µs"
                  for t in TARGETS) + "\n")
    if "rate" in res:
        print(f"open-loop rate, {a.rate_seconds:g} s per rate and target (answered = min over arms of effort_commands)")
        rows = [[r["target"], r["rate_hz"], r["sent"], r["send_rate_hz"], r["answered"], 100 * r["fraction"],
                 r["answer_rate_hz"], r["target_cpu_pct"], r["target_cpu_ms_per_answer"], r["driver_cpu_pct"],
                 r["driver_behind_max_ms"]] for r in res["rate"]]
        print(br.table(["target", "rate Hz", "sets sent", "sent/s", "answered", "answered %", "answers/s",
                        "target CPU %", "target CPU ms/answer", "driver CPU %", "driver late max ms"], rows))
        ok = [r["rate_hz"] for r in res["rate"] if r["target"] == "id_node" and r["fraction"] >= 0.99]
        best = max(ok) if ok else 0.0
        print(f"highest id_node rate with >= 99 % answered: {best:g} Hz "
              f"(goal >= 1000 Hz sustained: {'met' if best >= 1000 else 'NOT met'}); "
              f"non-finite effort values seen: {res.get('nonfinite_effort_values')}\n")
    if res.get("restarts"):
        print("fresh processes per round, open loop (answered % / target CPU %)")
        rates = sorted({r["rate_hz"] for r in res["restarts"]})
        rows = []
        for rnd in sorted({r["round"] for r in res["restarts"]}):
            for t in TARGETS:
                cells = [f"{100 * r['fraction']:.0f} % / {r['target_cpu_pct']:.0f} %" for rate in rates
                         for r in res["restarts"] if r["round"] == rnd and r["target"] == t and r["rate_hz"] == rate]
                rows.append([rnd, t, *cells])
        print(br.table(["round", "target", *[f"{x:g} Hz" for x in rates]], rows) + "\n")
    if "plant" in res:
        print(f"plant_node real-time factor, {a.plant_sim:g} s sim at dt {a.dt:g} s")
        rows = [[p["mode"], p["steps"], p["sim_s"], p["wall_s"], p["rtf"], p["wall_per_step_ms"], p["core_step_ms"],
                 p["exit_code"]] for p in res["plant"]]
        print(br.table(["mode", "steps", "sim s", "wall s", "sim/wall", "wall ms/step", "core RK4 ms/step (diag)",
                        "exit"], rows))
        free = [p["rtf"] for p in res["plant"] if p["mode"].startswith("free-running")]
        lock = [p for p in res["plant"] if p["mode"].startswith("lockstep")]
        bare = [p for p in res["plant"] if p["mode"].startswith("bare stepper")]
        if free:
            print(f"goal >= 20x real time (as fast as it can, no subscribers): "
                  f"{'met' if min(free) >= 20 else 'NOT met'} ({min(free):.1f}x)")
        if lock and bare:
            print(f"lockstep: {lock[0]['rtf']:.2f}x real time = {lock[0]['rtf'] / bare[0]['rtf']:.2f} of the bare "
                  f"stepper's {bare[0]['rtf']:.2f}x (the rclpy round trip per step bounds it, not the physics)")
        print()
    if res.get("stop_problems"):
        print("stop problems:", "; ".join(res["stop_problems"]))
    print(br.fingerprint_line(res.get("fingerprint", {})))
    print(f"before: {res.get('uptime_before')}\nafter:  {res.get('uptime_after')}")


if __name__ == "__main__":
    sys.exit(main())
