"""Node speed benchmark (issue 3): id_node latency and rate beside a bare rclpy echo node;
plant_node real-time factor.

Run (after ``scripts/setup.sh``; ``source scripts/env.sh`` or call the venv's python):

    .venv/bin/python benchmarks/bench_nodes.py [--domain 87] [--json out.json]
    .venv/bin/python benchmarks/bench_nodes.py --quick          # shorter, for a smoke check
    .venv/bin/python benchmarks/bench_nodes.py --config two_pandas.yaml --distributions all \
        --rates 500,1000 --targets id_node,echo_st              # every method on two Pandas

``--config NAME`` (an installed config file, default paper.yaml) is the system of every id_node,
of the driver's joint states (initial positions, loop-consistent random rates; arm and joint
names from the loaded System), of the echo nodes' and the bare stepper's messages (one
JointState per arm with that arm's joints, one Float64MultiArray per arm with its efforts: the
shapes id_node and plant_node use) and of the plant runs. ``--distributions LIST`` (or ``all``:
zero_internal, optimal, zero_internal_inertial, bounded) starts one id_node per method
(``-p distribution:=<m>``); with more than one they are the targets ``id_<m>`` (topics under
/id_<m>), measured in the same interleaved blocks as the other targets.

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
4. plant_node: ``lockstep:=true`` answered by a controller in this process that holds the team
   at rest (the config's ``constant_torques`` plus a joint PD around the start pose; with zeros,
   or the constant torques alone, two Pandas fall and the falling chain's loop-closure
   projections, not the protocol, would be timed), the same controller against the bare stepper
   (same protocol and message sizes, no physics), and ``rate_factor:=0`` free-running with no subscribers on its state
   topics and no commands (wall time from its own log stamps: ready line -> "reached t = ..."
   line; plant_node's /diagnostics ``step_time_mean_ms`` = the time in Integrator.step),
   ``--plant-sim`` s at dt 1 ms.

Besides the latency and CPU measured from outside, every id_node target's own /diagnostics
(``id_node: control``: ``compute_us`` = first message of a set -> last publish, ``step_us`` =
Controller.step, over its last 2000 sets) is read after the latency blocks and after every
open-loop run. The load average (``os.getloadavg``) is recorded at start and end.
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
#: id_node's distribution methods (parameter ``distribution``); ``--distributions all``
ALL_DISTRIBUTIONS = ("zero_internal", "optimal", "zero_internal_inertial", "bounded")
DEFAULT_DISTRIBUTION = "zero_internal"  # id_node's default
TARGETS = DEFAULT_TARGETS  # set from --targets / --distributions in main()
PREFIX = {"id_node": "", "id_st": "/id_st", "id_base": "/id_base", "echo_st": "/echo_st", "echo_ev": "/echo_ev",
          "echo_mt": "/echo_mt", **{f"id_{m}": f"/id_{m}" for m in ALL_DISTRIBUTIONS}}
#: the id_node targets (not echoes): each gets the reference and is waited for until it accepted it
ID_TARGETS = ("id_node", "id_st", "id_base", *(f"id_{m}" for m in ALL_DISTRIBUTIONS))
#: id target -> its ``distribution`` parameter (set in main())
DISTRIBUTION: dict[str, str] = {"id_node": DEFAULT_DISTRIBUTION, "id_st": DEFAULT_DISTRIBUTION,
                                "id_base": DEFAULT_DISTRIBUTION}
#: echo targets and their executors: SingleThreadedExecutor, rclpy.experimental.EventsExecutor,
#: MultiThreadedExecutor(num_threads=2)
ALL_EXECUTORS = {"echo_st": "single", "echo_ev": "events", "echo_mt": "multi"}
EXECUTOR = {t: e for t, e in ALL_EXECUTORS.items() if t in TARGETS}
ARMS: tuple[str, ...] = ("arm1", "arm2")  # the config's arm names (set in main())


def expand_targets(wanted: set[str], distributions: list[str]) -> tuple[str, ...]:
    """The measured targets in order: the id_node target(s), then the others of ``wanted``.

    One distribution: target ``id_node`` (default topics) runs it; several: one target
    ``id_<m>`` per method (topics under /id_<m>). id_st and id_base run the first method.
    """
    if len(distributions) == 1:
        ids = ["id_node"]
        DISTRIBUTION["id_node"] = distributions[0]
    else:
        ids = [f"id_{m}" for m in distributions]
        DISTRIBUTION.update({f"id_{m}": m for m in distributions})
    DISTRIBUTION["id_st"] = DISTRIBUTION["id_base"] = distributions[0]
    others = [t for t in ALL_TARGETS if t != "id_node" and t in wanted]
    return tuple(ids + others)


def _remapped(name: str) -> list[str]:
    """ROS arguments: node ``name``, its topics under /<name> (the reference topic stays shared)."""
    remaps = [f"/{a}/{t}:=/{name}/{a}/{t}" for a in ARMS for t in ("joint_states", "effort_commands")]
    remaps += [f"/object/internal_wrench:=/{name}/object/internal_wrench", f"/diagnostics:=/{name}/diagnostics",
               f"__node:={name}"]
    return [x for r in remaps for x in ("-r", r)]


def _id_params(config: Path, target: str) -> list:
    # max_torque_ratio: the driver's states stand still while the reference moves, so the task-space PD soon asks
    # for more than 2x stall (issue 25's torque guard, its default since harden3) and every set was refused (0 of
    # 1500 answered at 1 kHz): the benchmark times the whole control path, publish included, not the guard
    return ["-p", f"config:={config}", "-p", f"distribution:={DISTRIBUTION.get(target, DEFAULT_DISTRIBUTION)}",
            "-p", "max_torque_ratio:=1000000.0"]


def id_node_command(id_exe: Path, config: Path, target: str = "id_node") -> list:
    """The installed id_node with the target's distribution; ``id_<m>`` targets remapped under /id_<m>."""
    return [id_exe, "--ros-args", *_id_params(config, target), *([] if target == "id_node" else _remapped(target))]


def id_st_command(id_exe: Path, config: Path) -> list:
    """A second installed id_node on the SingleThreadedExecutor (``COOP_ID_NODE_EXECUTOR=single``),
    node ``id_st``, its topics remapped under /id_st."""
    return [id_exe, "--ros-args", *_id_params(config, "id_st"), *_remapped("id_st")]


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
    return [sys.executable, "-c", code, "--ros-args", *_id_params(config, "id_base"), *_remapped("id_base")]


def echo_command(target: str, config: Path) -> list:
    """The bare echo of ``target`` (its executor), arms and efforts per arm of ``config``."""
    return br.helper_cmd("echo", "--prefix", PREFIX[target], "--executor", EXECUTOR[target], "--config", config)


def target_command(target: str, id_exe: Path, config: Path, log_dir: Path, base_source: Path | None = None,
                   base_vars: list[str] | None = None) -> tuple[list, dict[str, str] | None]:
    """(command, extra environment) of any target."""
    if target == "id_st":
        return id_st_command(id_exe, config), {"COOP_ID_NODE_EXECUTOR": "single"}
    if target == "id_base":
        return id_base_command(base_source, log_dir, config), base_env(base_vars)
    if target in ID_TARGETS:
        return id_node_command(id_exe, config, target), None
    return echo_command(target, config), None


class Driver:
    """This process's node: joint-state publishers and effort subscriptions for every target."""

    def __init__(self, node, executor, system, q, dqs) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        self.node, self.executor = node, executor
        r = len(ARMS)
        self.pubs = {t: [node.create_publisher(JointState, f"{PREFIX[t]}/{a}/joint_states", br.qos(100))
                         for a in ARMS] for t in TARGETS}
        self.count = {t: [0] * r for t in TARGETS}
        self.t_recv = {t: [0.0] * r for t in TARGETS}
        self.t_recv_ns = {t: [0] * r for t in TARGETS}  # middleware reception stamps, system clock
        self.nonfinite = 0
        self.subs = {t: [br.batched_subscription(node, Float64MultiArray, f"{PREFIX[t]}/{a}/effort_commands",
                                                 self._cb(t, i), br.qos(1000), with_info=True)
                         for i, a in enumerate(ARMS)]
                     for t in TARGETS}
        slices = system.arm_slices
        names = [list(arm.joint_names) for arm in system.arms]
        qs = [q[sl].tolist() for sl in slices]
        self.msgs = []  # per velocity sample: one JointState per arm (its joints), positions fixed
        for dq in dqs:
            self.msgs.append([JointState(name=names[k], position=qs[k], velocity=dq[slices[k]].tolist())
                              for k in range(len(names))])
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
        r = len(pubs)
        first, last = pubs[:-1], pubs[-1]
        while perf() < t_end:
            now = perf()
            if now < t_next:
                time.sleep(t_next - now)
            msgs = self._next_pair()
            c = list(count)
            for pub, m in zip(first, msgs):
                pub.publish(m)
            t0 = perf()
            t0_ns = time.time_ns()
            last.publish(msgs[-1])
            t_next = t0 + period
            deadline = t0 + timeout
            while any(count[i] == c[i] for i in range(r)) and perf() < deadline:
                spin(timeout_sec=max(deadline - perf(), 0.0))
            if all(count[i] > c[i] for i in range(r)):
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
            for pub, m in zip(pubs, self._next_pair()):
                pub.publish(m)
        t_sent = perf()
        grace_end = t_sent + grace
        answers = lambda: min(x - x0 for x, x0 in zip(count, c0))  # noqa: E731
        while perf() < grace_end and answers() < n:
            spin(timeout_sec=0.01)
        answered = answers()
        cpu1 = self._cpu(target)
        t_last = max(t_recv)
        span = max(t_last - t_start, 1e-9) if answered else math.nan
        return {"target": target, "distribution": DISTRIBUTION.get(target, ""), "rate_hz": rate, "sent": n,
                "send_rate_hz": n / (t_sent - t_start),
                "answered": answered, "fraction": answered / n, "answer_rate_hz": answered / span if answered else 0.0,
                "driver_behind_max_ms": 1e3 * behind_max,
                "target_cpu_pct": 100 * (cpu1[0] - cpu0[0]) / (t_sent - t_start + grace),
                "target_cpu_ms_per_answer": 1e3 * (cpu1[0] - cpu0[0]) / answered if answered else math.nan,
                "driver_cpu_pct": 100 * (cpu1[1] - cpu0[1]) / (t_sent - t_start + grace)}

    def drain(self, seconds: float = 0.2) -> None:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            self.executor.spin_once(timeout_sec=0.01)


class ControlDiagnostics:
    """The latest ``id_node: control`` status of every id target (its /diagnostics), with the
    time it was received; :meth:`after` waits for one published after a given moment."""

    KEYS = ("compute_us.p50", "compute_us.p99", "compute_us.max", "step_us.p50", "step_us.p99", "timing_window",
            "commands", "distribution", "executor")

    def __init__(self, node, executor, targets) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        self.node, self.executor = node, executor
        self.latest: dict[str, tuple[float, dict]] = {}
        self.subs = [node.create_subscription(DiagnosticArray, f"{PREFIX[t]}/diagnostics", self._cb(t), br.qos(50))
                     for t in targets]

    def _cb(self, target: str):
        def cb(msg) -> None:
            v = br.task_values(msg, "control")  # (a target's own /diagnostics topic; its node renamed)
            if v is not None:
                self.latest[target] = (time.perf_counter(), v)
        return cb

    def after(self, target: str, t: float, timeout: float = 1.5) -> dict:
        """The first control status of ``target`` received after ``t`` (perf_counter), as numbers
        where they are numbers; {} if none came within ``timeout``."""
        br.spin_until(self.executor, lambda: self.latest.get(target, (-math.inf,))[0] > t, timeout, step=0.01)
        got = self.latest.get(target)
        if got is None or got[0] <= t:
            return {}
        out: dict = {}
        for k in self.KEYS:
            if k in got[1]:
                try:
                    out[k] = float(got[1][k])
                except ValueError:
                    out[k] = got[1][k]
        return out

    def destroy(self) -> None:
        for sub in self.subs:
            self.node.destroy_subscription(sub)
        self.subs = []


def wait_reference_accepted(node, executor, proc, timeout: float, topic: str = "/diagnostics") -> dict:
    """Wait for id_node's /diagnostics '/id_node: reference' status with accepted: trajectory."""
    from diagnostic_msgs.msg import DiagnosticArray
    seen: dict = {}

    def cb(msg) -> None:
        vals = br.diagnostic_values(msg)
        if "/id_node: reference" in vals:
            seen.update(vals["/id_node: reference"])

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
    system, q, dqs = br.system_inputs(config)
    drv = Driver(node, executor, system, q, dqs)
    ref_pub = node.create_publisher(MultiDOFJointTrajectory, "/object/reference", br.qos(1, latched=True))
    ref_pub.publish(br.reference_message(system))
    rows = []
    try:
        for rnd in range(rounds):
            for tgt in TARGETS:
                cmd, env = target_command(tgt, id_exe, config, procs.log_dir, base_source, base_vars)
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


def _diag_step_ms(windows: list[dict], first_is_whole: bool) -> tuple[float, int]:
    """(mean of plant_node's ``step_time_mean_ms`` over its diagnostics windows, weighted by the
    steps of each window; steps covered). ``steps`` is cumulative, so a window's size is known
    once the previous window was seen; the first window seen counts (as all steps up to it)
    only with ``first_is_whole`` (no earlier window can have been missed)."""
    total_ms, total_steps, prev = 0.0, 0, None
    for v in windows:
        try:
            steps, mean_ms = int(float(v.get("steps", 0))), float(v.get("step_time_mean_ms", 0.0))
        except ValueError:
            continue
        if prev is None and not first_is_whole:
            prev = steps
            continue
        n = steps - (prev or 0)
        prev = max(prev or 0, steps)
        if n > 0 and mean_ms > 0:
            total_ms += n * mean_ms
            total_steps += n
    return (total_ms / total_steps if total_steps else math.nan), total_steps


#: joint-space PD of the lockstep controller around the start pose, on top of the config's
#: constant_torques: N m/rad, N m s/rad (keeps both configs at rest for 5 s without a single
#: loop-closure projection; the open-loop equilibrium of two Pandas is unstable)
HOLD_KP, HOLD_KD = 100.0, 2.0


def plant_lockstep(node, executor, procs: br.Processes, exe: Path, config: Path, system, sim: float, dt: float,
                   bare: str | None = None) -> dict:
    """plant_node in lockstep answered by a controller in this process: per arm
    ``constant_torques - HOLD_KP (q - q0) - HOLD_KD dq`` from that state's JointState (q0 = the
    config's initial positions), which holds the team at rest, so the plant steps what a real
    run at rest steps (constant torques alone: the Pandas fall after ~1.5 s and every step then
    projects onto the loop closure, ~10 ms); with ``bare`` (an executor name) the same
    controller and protocol against ``_bench_ros.py stepper`` (no physics, the config's arms
    and joint names) instead."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from diagnostic_msgs.msg import DiagnosticArray
    final_ns = int(round(sim * 1e9))
    r = len(ARMS)
    stamps: list = [None] * r
    latest: list = [None] * r
    answered: set[int] = set()
    st = {"first": None, "last": None, "answers": 0, "final_seen": False, "ready": False}
    diag: dict = {}
    pubs = [node.create_publisher(Float64MultiArray, f"/{a}/effort_commands", br.qos(10)) for a in ARMS]
    hold = [system.constant_torques[sl].tolist() for sl in system.arm_slices]
    q0 = [system.initial_positions[sl].tolist() for sl in system.arm_slices]
    out = [Float64MultiArray() for _ in ARMS]
    kp, kd = HOLD_KP, HOLD_KD

    def command() -> None:
        for k in range(r):
            js = latest[k]
            out[k].data = [h - kp * (x - x0) - kd * v for h, x, x0, v in zip(hold[k], js.position, q0[k], js.velocity)]
            pubs[k].publish(out[k])

    def cb(i: int):
        def f(msg) -> None:
            t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            now = time.perf_counter()
            stamps[i] = t
            latest[i] = msg
            # answer only once our command publishers are matched (a lost answer to state 0
            # would be harmless, since the plant republishes it, but must not be marked done)
            if st["ready"] and all(x == t for x in stamps) and t not in answered:
                if st["first"] is None:
                    st["first"] = now
                answered.add(t)
                st["last"] = now
                if t >= final_ns:
                    st["final_seen"] = True
                    return
                command()
                st["answers"] += 1
        return f

    def dcb(msg) -> None:
        v = br.diagnostic_values(msg).get("/plant_node: simulation")
        if v:
            diag.setdefault("all", []).append(v)

    subs = [node.create_subscription(JointState, f"/{a}/joint_states", cb(i), br.qos(10)) for i, a in enumerate(ARMS)]
    dsub = node.create_subscription(DiagnosticArray, "/diagnostics", dcb, br.qos(50))
    if bare is not None:
        proc = procs.start(f"stepper_{bare}", br.helper_cmd("stepper", "--steps", int(round(sim / dt)),
                                                            "--dt-ns", int(round(dt * 1e9)), "--executor", bare,
                                                            "--config", config))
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
    if st["first"] is None:
        raise br.BenchError(f"{proc.name}: no state answered; {proc.describe()}")
    wall = st["last"] - st["first"]
    steps = st["answers"]
    mode = ("lockstep + PD-hold controller" if bare is None
            else f"bare stepper ({bare}), no physics, same protocol")
    return {"mode": mode, "sim_s": steps * dt, "wall_s": wall,
            "rtf": steps * dt / wall, "steps": steps, "wall_per_step_ms": 1e3 * wall / max(steps, 1),
            "core_step_ms": _diag_step_ms(diag.get("all", []), True)[0], "exit_code": rc,
            "diverged": "simulation stopped" in proc.stderr()}


def plant_free(node, executor, procs: br.Processes, exe: Path, config: Path, sim: float, dt: float) -> dict:
    """plant_node free-running as fast as it can (``rate_factor:=0``), no subscribers on its state
    topics, no commands (zeros held); wall from its own log stamps; this process listens to
    /diagnostics only (for ``step_time_mean_ms``)."""
    from diagnostic_msgs.msg import DiagnosticArray
    diag: list[dict] = []

    def dcb(msg) -> None:
        v = br.diagnostic_values(msg).get("/plant_node: simulation")
        if v:
            diag.append(v)

    dsub = node.create_subscription(DiagnosticArray, "/diagnostics", dcb, br.qos(50))
    proc = procs.start("plant_free", [exe, "--ros-args", "-p", f"config:={config}", "-p", "lockstep:=false",
                                      "-p", "rate_factor:=0.0", "-p", f"dt:={dt}", "-p", f"duration:={sim}"])
    try:
        timeout = 30.0 + 200.0 * sim
        if not br.spin_until(executor, lambda: not proc.running(), timeout, step=0.05):
            raise br.BenchError(f"plant_node free-running did not finish: {proc.describe()}")
        br.spin_until(executor, lambda: False, 0.2, step=0.05)  # its last diagnostics
        rc = proc.wait_exit(5.0)
    finally:
        proc.stop()
        node.destroy_subscription(dsub)
    lines = parse_log_times(proc.stderr())
    start = next((t for t, text in lines if "free-running" in text), None)
    end = next((t for t, text in lines if text.startswith("reached t =")), None)
    m = next((re.search(r"after (\d+) steps", text) for t, text in lines if text.startswith("reached t =")), None)
    if start is None or end is None:
        raise br.BenchError(f"plant_node free-running: no start/finish log lines; {proc.describe()}")
    steps = int(m.group(1)) if m else int(round(sim / dt))
    wall = end - start
    # the subscription matches while the plant already steps: its first window may be missed,
    # unless the run was shorter than one diagnostics period (0.5 s: then only the final one)
    core_ms, covered = _diag_step_ms(diag, first_is_whole=wall < 0.45)
    return {"mode": "free-running, rate_factor 0, no subscribers", "sim_s": steps * dt, "wall_s": wall,
            "rtf": steps * dt / wall, "steps": steps, "wall_per_step_ms": 1e3 * wall / max(steps, 1),
            "core_step_ms": core_ms, "core_step_steps_covered": covered, "diag_windows": diag, "exit_code": rc,
            "diverged": "simulation stopped" in proc.stderr()}


# -------------------------------------------------------------------------------- main
def parse_distributions(text: str) -> list[str]:
    """``--distributions``: comma-separated methods, or ``all``; BenchError names a bad one."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    if items == ["all"]:
        return list(ALL_DISTRIBUTIONS)
    bad = [x for x in items if x not in ALL_DISTRIBUTIONS]
    if bad or not items:
        raise br.BenchError(f"--distributions {text!r}: choose from {', '.join(ALL_DISTRIBUTIONS)}, or all")
    return list(dict.fromkeys(items))


def loadavg() -> list[float]:
    import os
    return [round(x, 2) for x in os.getloadavg()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--domain", type=int, default=None, help="ROS domain id (default: a free one in 80..101)")
    ap.add_argument("--config", default="paper.yaml",
                    help="installed config file name (install/coop_dynamics/share/coop_dynamics/config/NAME) of "
                         "id_node, the driver's inputs, the echo/stepper message shapes and plant_node "
                         "(default paper.yaml; e.g. two_pandas.yaml)")
    ap.add_argument("--distributions", default=DEFAULT_DISTRIBUTION,
                    help=f"id_node distribution methods, comma-separated, or 'all' ({', '.join(ALL_DISTRIBUTIONS)}); "
                         f"one id_node per method (default {DEFAULT_DISTRIBUTION}, id_node's default)")
    ap.add_argument("--blocks", type=int, default=4, help="latency blocks per target (interleaved)")
    ap.add_argument("--block-seconds", type=float, default=3.0)
    ap.add_argument("--rates", default="250,500,1000,2000", help="open-loop rates, Hz")
    ap.add_argument("--rate-seconds", type=float, default=3.0)
    ap.add_argument("--plant-sim", type=float, default=1.0, help="sim seconds per plant run")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--plant-repeats", type=int, default=1, metavar="N",
                    help="lockstep and bare-stepper runs alternated N times (the goal line compares medians)")
    ap.add_argument("--p99-goal", type=float, default=1.0,
                    help="goal: id_node latency p99 <= this x echo_st's p99 of the same run (default 1)")
    ap.add_argument("--free-goal", type=float, default=None,
                    help="goal: free-running plant_node >= this x real time (default 20 for paper.yaml, else 10)")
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
    ap.add_argument("--max-load", type=float, default=None, metavar="L",
                    help="first wait (up to --max-load-wait s) until the 1-minute load average is <= L "
                         "(a shared machine: other sessions' test suites)")
    ap.add_argument("--max-load-wait", type=float, default=300.0)
    ap.add_argument("--quick", action="store_true", help="1 block of 1.5 s, 1.5 s per rate, 0.5 s of plant sim")
    ap.add_argument("--keep-logs", action="store_true", help="keep the processes' logs (removed after a clean run)")
    ap.add_argument("--json", help="write the results here")
    a = ap.parse_args(argv)
    if a.quick:
        a.blocks, a.block_seconds, a.rate_seconds, a.plant_sim = 1, 1.5, 1.5, 0.5
    rates = [float(r) for r in a.rates.split(",") if r]
    global TARGETS, EXECUTOR, ARMS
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
    try:
        distributions = parse_distributions(a.distributions)
    except br.BenchError as exc:
        print(f"bench_nodes: error: {exc}", file=sys.stderr)
        return 2
    TARGETS = expand_targets(wanted, distributions)
    EXECUTOR = {t: e for t, e in ALL_EXECUTORS.items() if t in TARGETS}
    id_targets = [t for t in TARGETS if t in ID_TARGETS]
    if a.free_goal is None:
        a.free_goal = 20.0 if a.config == "paper.yaml" else 10.0

    try:
        id_exe, plant_exe = br.executable("id_node"), br.executable("plant_node")
        config = br.installed_config(a.config)
        domain = br.acquire_domain(a.domain)
    except br.BenchError as exc:
        print(f"bench_nodes: error: {exc}", file=sys.stderr)
        return 2
    log_dir = br.setup_environment(domain)
    br.exit_on_sigterm()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    system, q, dqs = br.system_inputs(config)
    ARMS = tuple(arm.name for arm in system.arms)
    waited_for_load = 0.0
    if a.max_load is not None:
        t_wait = time.monotonic()
        while loadavg()[0] > a.max_load and time.monotonic() - t_wait < a.max_load_wait:
            time.sleep(5.0)
        waited_for_load = time.monotonic() - t_wait
        print(f"waited {waited_for_load:.0f} s for load average <= {a.max_load:g}: now {loadavg()}", flush=True)
    t_run = time.monotonic()
    cpu_start = br.cpu_times()
    results: dict = {"domain": domain, "config": str(config), "system": {
                         "name": system.name, "workspace": system.workspace, "dof": system.dof,
                         "arms": {name: joints for name, joints in br.arm_layout(system)}},
                     "distributions": distributions, "targets": list(TARGETS),
                     "durations": {"blocks": a.blocks, "block_seconds": a.block_seconds, "rates": rates,
                                   "rate_seconds": a.rate_seconds, "plant_sim": a.plant_sim, "dt": a.dt},
                     "loadavg_start": loadavg(), "waited_for_load_s": waited_for_load,
                     "uptime_before": br.uptime_line(), "log_dir": str(log_dir),
                     "started": time.strftime("%Y-%m-%d %H:%M:%S"), "fingerprint": br.install_fingerprint()}
    print(f"domain {domain}, logs in {log_dir}\n{results['uptime_before']}\n{br.fingerprint_line(results['fingerprint'])}\n"
          f"config {config}: {system.name}, {len(ARMS)} arms ({', '.join(ARMS)}), {system.dof} joints; "
          f"targets {', '.join(f'{t} ({DISTRIBUTION[t]})' if t in ID_TARGETS else t for t in TARGETS)}",
          flush=True)
    rclpy.init()
    node = rclpy.create_node("bench_nodes_driver")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    procs = br.Processes(log_dir)
    with br.Session("bench_nodes", procs, node) as run:
        if not a.skip_id:
            started = {}
            for tgt in TARGETS:
                cmd, env = target_command(tgt, id_exe, config, log_dir, a.base_id, a.base_env)
                started[tgt] = procs.start(tgt, cmd, env=env)
            ref_pub = node.create_publisher(MultiDOFJointTrajectory, "/object/reference", br.qos(1, latched=True))
            ref_pub.publish(br.reference_message(system))
            drv = Driver(node, executor, system, q, dqs)
            drv.pids = {t: p.pid for t, p in started.items()}
            diags = ControlDiagnostics(node, executor, id_targets)
            all_pubs = [p for t in TARGETS for p in drv.pubs[t]] + [ref_pub]
            all_subs = [s for t in TARGETS for s in drv.subs[t]]
            br.wait_matched(executor, all_pubs, all_subs, timeout=60.0, procs=list(started.values()),
                            what="id_node/echo")
            t = time.monotonic()
            ref_status = {}
            for tgt in id_targets:
                ref_status[tgt] = wait_reference_accepted(node, executor, started[tgt], 120.0,
                                                          topic=f"{PREFIX[tgt]}/diagnostics")
            first = ref_status[id_targets[0]]
            print(f"reference accepted by {', '.join(id_targets)} ({first.get('points')} points, "
                  f"IK {float(first.get('ik_seconds', 'nan')):.2f} s in {id_targets[0]}), "
                  f"waited {time.monotonic() - t:.1f} s", flush=True)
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
            t_lat_end = time.perf_counter()
            lat_stats = {tgt: br.stats(lat[tgt], 1e6) for tgt in TARGETS}
            for tgt in TARGETS:
                lat_stats[tgt]["lost"] = lost[tgt]
                lat_stats[tgt]["over_5ms"] = sum(1 for x in lat[tgt] if x > 5e-3)
                lat_stats[tgt]["to_driver_callback_us"] = br.stats(lat_cb[tgt], 1e6)
                lat_stats[tgt]["cpu_ms_per_set"] = 1e3 * cpu[tgt] / max(len(lat[tgt]), 1)
                lat_stats[tgt]["distribution"] = DISTRIBUTION.get(tgt, "") if tgt in ID_TARGETS else ""
            for tgt in id_targets:  # its own timing over its last sets (the last latency block)
                lat_stats[tgt]["diag"] = diags.after(tgt, t_lat_end)
            results["latency_us"] = lat_stats

            rate_rows = []
            for rate in rates:
                for tgt in TARGETS:
                    r = drv.openloop(tgt, rate, a.rate_seconds)
                    t_end = time.perf_counter()
                    drv.drain(0.1)
                    if tgt in ID_TARGETS:
                        r["diag"] = diags.after(tgt, t_end)
                    rate_rows.append(r)
                print(f"rate {rate:g} Hz done", flush=True)
            results["rate"] = rate_rows
            results["nonfinite_effort_values"] = drv.nonfinite
            results["id_running_at_end"] = {t: started[t].running() for t in id_targets}
            diags.destroy()
            for p in started.values():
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
            results["plant"] = []
            for rep in range(max(a.plant_repeats, 1)):  # alternated: drift in the load hits both alike
                for bare in (None, "events"):
                    row = plant_lockstep(node, executor, procs, plant_exe, config, system, a.plant_sim, a.dt, bare=bare)
                    row["repeat"] = rep
                    results["plant"].append(row)
                print(f"plant lockstep / bare stepper {rep + 1}/{max(a.plant_repeats, 1)} done", flush=True)
            results["plant"].append(plant_free(node, executor, procs, plant_exe, config, a.plant_sim, a.dt))
    status = run.status
    results["uptime_after"] = br.uptime_line()
    results["loadavg_end"] = loadavg()
    results["fingerprint_end"] = br.install_fingerprint()
    installed = lambda fp: {k: v for k, v in fp.items() if isinstance(v, dict)}  # noqa: E731 (not git HEAD)
    results["install_changed_during_run"] = installed(results["fingerprint_end"]) != installed(results["fingerprint"])
    results["run_seconds"] = time.monotonic() - t_run
    results["machine_cpu"] = br.cpu_share(cpu_start, br.cpu_times())
    report(results, a)
    br.write_json(a.json, results)
    br.cleanup(log_dir, a.keep_logs or status != 0)
    return status


def _ratio(x: float, base: float) -> float:
    return x / base if base and math.isfinite(base) and math.isfinite(x) else math.nan


def _label(t: str) -> str:
    return f"{t} ({DISTRIBUTION[t]})" if t in ID_TARGETS and not t.endswith(DISTRIBUTION[t]) else t


def report(res: dict, a) -> None:
    print()
    sysinfo = res.get("system", {})
    print(f"system {sysinfo.get('name')} ({res.get('config')}): {len(sysinfo.get('arms', {}))} arms "
          f"{', '.join(sysinfo.get('arms', {}))}, {sysinfo.get('dof')} joints; one JointState per arm "
          f"({', '.join(str(len(j)) for j in sysinfo.get('arms', {}).values())} joints), one Float64MultiArray per arm")
    ids = [t for t in TARGETS if t in ID_TARGETS]
    if "latency_us" in res:
        ls = res["latency_us"]
        echo = ls["echo_st"]
        print(f"latency, one set in flight, publish of the last arm's JointState -> every effort_commands received "
              f"(middleware reception stamps; µs; {a.blocks} interleaved blocks of {a.block_seconds:g} s per target; "
              f"compute/step µs = the id_node's own /diagnostics over its last sets)")
        rows = []
        for t in TARGETS:
            s = ls[t]
            d = s.get("diag", {})
            rows.append([_label(t), s["n"], s["lost"], s["over_5ms"], s["p50"], s["p99"], s["max"], s["cpu_ms_per_set"],
                         d.get("compute_us.p50", math.nan), d.get("compute_us.p99", math.nan),
                         d.get("step_us.p50", math.nan), d.get("step_us.p99", math.nan),
                         echo["p50"], _ratio(s["p50"], echo["p50"]), echo["p99"], _ratio(s["p99"], echo["p99"])])
        print(br.table(["target", "sets", "lost (> 1 s)", "> 5 ms", "p50 µs", "p99 µs", "max µs", "CPU ms/set",
                        "compute p50 µs", "compute p99 µs", "step p50 µs", "step p99 µs",
                        "echo_st p50 µs", "p50 / echo_st", "echo_st p99 µs", "p99 / echo_st"], rows))
        print("to the driver's callback instead (adds this process's executor): " + ", ".join(
            f"{t} p50 {ls[t]['to_driver_callback_us']['p50']:.0f} / p99 {ls[t]['to_driver_callback_us']['p99']:.0f} µs"
            for t in TARGETS) + "\n")
    if "rate" in res:
        print(f"open-loop rate, {a.rate_seconds:g} s per rate and target (answered = min over arms of effort_commands; "
              "compute µs = the id_node's /diagnostics over its last sets of the run)")
        echo_frac = {r["rate_hz"]: r["fraction"] for r in res["rate"] if r["target"] == "echo_st"}
        rows = [[_label(r["target"]), r["rate_hz"], r["sent"], r["send_rate_hz"], r["answered"], 100 * r["fraction"],
                 100 * echo_frac.get(r["rate_hz"], math.nan), r["answer_rate_hz"], r["target_cpu_pct"],
                 r["target_cpu_ms_per_answer"], r.get("diag", {}).get("compute_us.p50", math.nan),
                 r.get("diag", {}).get("compute_us.p99", math.nan), r["driver_cpu_pct"], r["driver_behind_max_ms"]]
                for r in res["rate"]]
        print(br.table(["target", "rate Hz", "sets sent", "sent/s", "answered", "answered %", "echo_st answered %",
                        "answers/s", "target CPU %", "target CPU ms/answer", "compute p50 µs", "compute p99 µs",
                        "driver CPU %", "driver late max ms"], rows))
        print(f"non-finite effort values seen: {res.get('nonfinite_effort_values')}\n")
    if ids and ("latency_us" in res or "rate" in res):
        ls = res.get("latency_us", {})
        echo = ls.get("echo_st", {})
        rows = []
        for t in ids:
            at = {r["rate_hz"]: r for r in res.get("rate", []) if r["target"] == t}
            r1k = at.get(1000.0)
            p99 = ls.get(t, {}).get("p99", math.nan)
            ratio = _ratio(p99, echo.get("p99", math.nan))
            frac_ok = r1k is not None and r1k["answered"] == r1k["sent"]
            rows.append([_label(t), DISTRIBUTION[t],
                         f"{r1k['answered']}/{r1k['sent']} ({100 * r1k['fraction']:.2f} %)" if r1k else "not run",
                         "met" if frac_ok else ("NOT met" if r1k else "–"),
                         p99, echo.get("p99", math.nan), ratio,
                         "met" if ratio <= a.p99_goal else ("NOT met" if math.isfinite(ratio) else "–")])
        print(f"goals: every set answered at 1000 Hz; latency p99 <= {a.p99_goal:g}x echo_st's p99 (same run)")
        print(br.table(["target", "distribution", "answered at 1 kHz", "100 % goal", "p99 µs", "echo_st p99 µs",
                        "p99 / echo_st", f"<= {a.p99_goal:g}x goal"], rows) + "\n")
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
        print(f"plant_node real-time factor, {a.plant_sim:g} s sim at dt {a.dt:g} s (the lockstep controller, in this "
              f"process, sends constant_torques - {HOLD_KP:g} (q - q0) - {HOLD_KD:g} dq per arm; free-running gets no "
              "commands: zeros held)")
        rows = [[p["mode"], p["steps"], p["sim_s"], p["wall_s"], p["rtf"], p["wall_per_step_ms"], p["core_step_ms"],
                 p["exit_code"]] for p in res["plant"]]
        print(br.table(["mode", "steps", "sim s", "wall s", "sim/wall", "wall ms/step",
                        "Integrator.step ms/step (diag)", "exit"], rows))
        free = [p for p in res["plant"] if p["mode"].startswith("free-running")]
        lock = [p for p in res["plant"] if p["mode"].startswith("lockstep")]
        bare = [p for p in res["plant"] if p["mode"].startswith("bare stepper")]
        if free:
            f = free[0]
            print(f"goal free-running >= {a.free_goal:g}x real time (as fast as it can, no subscribers): "
                  f"{'met' if f['rtf'] >= a.free_goal else 'NOT met'} ({f['rtf']:.2f}x: {f['wall_per_step_ms']:.3f} ms "
                  f"wall per {1e3 * a.dt:g} ms step"
                  + (f", {f['core_step_ms']:.3f} ms in Integrator.step (its /diagnostics, "
                     f"{f.get('core_step_steps_covered', 0)} steps)" if math.isfinite(f["core_step_ms"]) else "")
                  + f"{'; DIVERGED' if f.get('diverged') else ''})")
        if lock and bare:
            import statistics
            lk = statistics.median(p["rtf"] for p in lock)
            bk = statistics.median(p["rtf"] for p in bare)
            ratio = lk / bk
            pairs = [f"{x['rtf'] / y['rtf']:.2f}" for x, y in zip(lock, bare)]
            many = len(lock) > 1
            print(f"goal lockstep = the bare stepper: {'met' if ratio >= 0.9 else 'NOT met'} (>= 0.9): "
                  f"{'median ' if many else ''}{lk:.3f}x real time ({1e3 * a.dt / lk:.3f} ms/step) = {ratio:.2f} of the "
                  f"bare stepper's {'median ' if many else ''}{bk:.3f}x ({1e3 * a.dt / bk:.3f} ms/step)"
                  + (f"; ratio per alternated pair {', '.join(pairs)}" if many else ""))
        print()
    if res.get("stop_problems"):
        print("stop problems:", "; ".join(res["stop_problems"]))
    print(br.fingerprint_line(res.get("fingerprint", {})))
    if res.get("install_changed_during_run"):
        print("WARNING: the installed package changed during this run (now: "
              f"{br.fingerprint_line(res.get('fingerprint_end', {}))}): re-run")
    mc = res.get("machine_cpu", {})
    print(f"load average (1/5/15 min) at start {res.get('loadavg_start')}, at end {res.get('loadavg_end')}; "
          f"run {res.get('run_seconds', math.nan):.0f} s; machine CPU over the run: busy "
          f"{mc.get('busy_pct', math.nan):.0f} %, stolen by the hypervisor {mc.get('steal_pct', math.nan):.1f} %")
    print(f"before: {res.get('uptime_before')}\nafter:  {res.get('uptime_after')}")


if __name__ == "__main__":
    sys.exit(main())
