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
   echo nodes (``_bench_helpers.py echo``, prefix /<target>): ``echo_st`` on rclpy's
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
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import _bench_ros as br  # noqa: E402
from _bench_nodes_driver import ControlDiagnostics, Driver, wait_reference_accepted  # noqa: E402
from _bench_nodes_plant import plant_free, plant_lockstep  # noqa: E402
from _bench_nodes_report import report  # noqa: E402

#: every target this benchmark knows; ``--targets`` picks some (default DEFAULT_TARGETS)
ALL_TARGETS = ("id_node", "id_st", "id_base", "echo_st", "echo_ev", "echo_mt")
DEFAULT_TARGETS = ("id_node", "echo_st", "echo_ev")
#: id_node's distribution methods (parameter ``distribution``); ``--distributions all``
ALL_DISTRIBUTIONS = ("zero_internal", "optimal", "zero_internal_inertial", "bounded")
DEFAULT_DISTRIBUTION = "zero_internal"  # id_node's default
TARGETS = DEFAULT_TARGETS  # set from --targets / --distributions in main()
PREFIX = {
    "id_node": "",
    "id_st": "/id_st",
    "id_base": "/id_base",
    "echo_st": "/echo_st",
    "echo_ev": "/echo_ev",
    "echo_mt": "/echo_mt",
    **{f"id_{m}": f"/id_{m}" for m in ALL_DISTRIBUTIONS},
}
#: the id_node targets (not echoes): each gets the reference and is waited for until it accepted it
ID_TARGETS = ("id_node", "id_st", "id_base", *(f"id_{m}" for m in ALL_DISTRIBUTIONS))
#: id target -> its ``distribution`` parameter (set in main())
DISTRIBUTION: dict[str, str] = {
    "id_node": DEFAULT_DISTRIBUTION,
    "id_st": DEFAULT_DISTRIBUTION,
    "id_base": DEFAULT_DISTRIBUTION,
}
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
    remaps += [
        f"/object/internal_wrench:=/{name}/object/internal_wrench",
        f"/diagnostics:=/{name}/diagnostics",
        f"__node:={name}",
    ]
    return [x for r in remaps for x in ("-r", r)]


def _id_params(config: Path, target: str) -> list:
    return [
        "-p",
        f"config:={config}",
        "-p",
        f"distribution:={DISTRIBUTION.get(target, DEFAULT_DISTRIBUTION)}",
        *br.UNGUARDED,
    ]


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
    code = (
        f"import sys; sys.path.insert(0, {str(base)!r}); from coop_dynamics.nodes.id_node import main; sys.exit(main())"
    )
    return [sys.executable, "-c", code, "--ros-args", *_id_params(config, "id_base"), *_remapped("id_base")]


def echo_command(target: str, config: Path) -> list:
    """The bare echo of ``target`` (its executor), arms and efforts per arm of ``config``."""
    return br.helper_cmd("echo", "--prefix", PREFIX[target], "--executor", EXECUTOR[target], "--config", config)


def target_command(
    target: str,
    id_exe: Path,
    config: Path,
    log_dir: Path,
    base_source: Path | None = None,
    base_vars: list[str] | None = None,
) -> tuple[list, dict[str, str] | None]:
    """(command, extra environment) of any target."""
    if target == "id_st":
        return id_st_command(id_exe, config), {"COOP_ID_NODE_EXECUTOR": "single"}
    if target == "id_base":
        return id_base_command(base_source, log_dir, config), base_env(base_vars)
    if target in ID_TARGETS:
        return id_node_command(id_exe, config, target), None
    return echo_command(target, config), None


# -------------------------------------------------------------------------------- restarts
def restart_rounds(
    node,
    executor,
    procs: br.Processes,
    id_exe: Path,
    config: Path,
    rounds: int,
    rates: tuple[float, ...] = (100.0, 250.0),
    seconds: float = 3.0,
    base_source: Path | None = None,
    base_vars: list[str] | None = None,
) -> list[dict]:
    """Each round starts every target afresh, one at a time, and runs the open-loop test at low
    rates: shows whether a slow run is the node's code or its executor's state."""
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    system, q, dqs = br.system_inputs(config)
    drv = Driver(node, executor, system, q, dqs, TARGETS, PREFIX, DISTRIBUTION)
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
                    br.wait_matched(
                        executor, drv.pubs[tgt] + ([ref_pub] if is_id else []), drv.subs[tgt], procs=[proc], what=tgt
                    )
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
                    procs.processes.remove(proc)
            print(f"restart round {rnd + 1}/{rounds} done", flush=True)
    finally:
        for x in (*[p for t in TARGETS for p in drv.pubs[t]], ref_pub):
            node.destroy_publisher(x)
        for x in (s for t in TARGETS for s in drv.subs[t]):
            node.destroy_subscription(x)
    return rows


# -------------------------------------------------------------------------------- plant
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
    ap.add_argument(
        "--config",
        default="paper.yaml",
        help="installed config file name (install/coop_dynamics/share/coop_dynamics/config/NAME) of "
        "id_node, the driver's inputs, the echo/stepper message shapes and plant_node "
        "(default paper.yaml; e.g. two_pandas.yaml)",
    )
    ap.add_argument(
        "--distributions",
        default=DEFAULT_DISTRIBUTION,
        help=f"id_node distribution methods, comma-separated, or 'all' ({', '.join(ALL_DISTRIBUTIONS)}); "
        f"one id_node per method (default {DEFAULT_DISTRIBUTION}, id_node's default)",
    )
    ap.add_argument("--blocks", type=int, default=4, help="latency blocks per target (interleaved)")
    ap.add_argument("--block-seconds", type=float, default=3.0)
    ap.add_argument("--rates", default="250,500,1000,2000", help="open-loop rates, Hz")
    ap.add_argument("--rate-seconds", type=float, default=3.0)
    ap.add_argument("--plant-sim", type=float, default=1.0, help="sim seconds per plant run")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument(
        "--plant-repeats",
        type=int,
        default=1,
        metavar="N",
        help="lockstep and bare-stepper runs alternated N times (the goal line compares medians)",
    )
    ap.add_argument(
        "--p99-goal",
        type=float,
        default=1.0,
        help="goal: id_node latency p99 <= this x echo_st's p99 of the same run (default 1)",
    )
    ap.add_argument(
        "--free-goal",
        type=float,
        default=None,
        help="goal: free-running plant_node >= this x real time (default 20 for paper.yaml, else 10)",
    )
    ap.add_argument(
        "--restarts",
        type=int,
        default=0,
        metavar="N",
        help="also N rounds of fresh id_node/echo_mt/echo_st processes at 100 and 250 Hz",
    )
    ap.add_argument("--skip-plant", action="store_true")
    ap.add_argument("--skip-id", action="store_true")
    ap.add_argument(
        "--targets",
        default=",".join(DEFAULT_TARGETS),
        help=f"comma-separated targets of the latency/rate tests, from {', '.join(ALL_TARGETS)}; "
        "id_node and echo_st are always measured (the ratios are against echo_st)",
    )
    ap.add_argument(
        "--base-id",
        type=Path,
        metavar="ID_NODE_PY",
        help="also measure target id_base: id_node from this id_node.py (e.g. "
        "`git show HEAD~1:coop_dynamics/nodes/id_node.py > /tmp/id_node_base.py`) on the installed library",
    )
    ap.add_argument(
        "--base-env",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="environment of id_base only (repeatable), e.g. COOP_DYNAMICS_PURE_PYTHON=1 for the "
        "Python physics the base code ran with",
    )
    ap.add_argument(
        "--max-load",
        type=float,
        default=None,
        metavar="L",
        help="first wait (up to --max-load-wait s) until the 1-minute load average is <= L "
        "(a shared machine: other sessions' test suites)",
    )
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
        print(
            f"bench_nodes: error: unknown --targets {', '.join(sorted(unknown))} (choose from {', '.join(ALL_TARGETS)})",
            file=sys.stderr,
        )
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
    results: dict = {
        "domain": domain,
        "config": str(config),
        "system": {
            "name": system.name,
            "workspace": system.workspace,
            "dof": system.dof,
            "arms": {name: joints for name, joints in br.arm_layout(system)},
        },
        "distributions": distributions,
        "targets": list(TARGETS),
        "durations": {
            "blocks": a.blocks,
            "block_seconds": a.block_seconds,
            "rates": rates,
            "rate_seconds": a.rate_seconds,
            "plant_sim": a.plant_sim,
            "dt": a.dt,
        },
        "loadavg_start": loadavg(),
        "waited_for_load_s": waited_for_load,
        "uptime_before": br.uptime_line(),
        "log_dir": str(log_dir),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "fingerprint": br.install_fingerprint(),
    }
    print(
        f"domain {domain}, logs in {log_dir}\n{results['uptime_before']}\n{br.fingerprint_line(results['fingerprint'])}\n"
        f"config {config}: {system.name}, {len(ARMS)} arms ({', '.join(ARMS)}), {system.dof} joints; "
        f"targets {', '.join(f'{t} ({DISTRIBUTION[t]})' if t in ID_TARGETS else t for t in TARGETS)}",
        flush=True,
    )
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
            drv = Driver(node, executor, system, q, dqs, TARGETS, PREFIX, DISTRIBUTION)
            drv.pids = {t: p.pid for t, p in started.items()}
            diags = ControlDiagnostics(node, executor, id_targets, PREFIX)
            all_pubs = [p for t in TARGETS for p in drv.pubs[t]] + [ref_pub]
            all_subs = [s for t in TARGETS for s in drv.subs[t]]
            br.wait_matched(
                executor, all_pubs, all_subs, timeout=60.0, procs=list(started.values()), what="id_node/echo"
            )
            t = time.monotonic()
            ref_status = {}
            for tgt in id_targets:
                ref_status[tgt] = wait_reference_accepted(
                    node, executor, started[tgt], 120.0, topic=f"{PREFIX[tgt]}/diagnostics"
                )
            first = ref_status[id_targets[0]]
            print(
                f"reference accepted by {', '.join(id_targets)} ({first.get('points')} points, "
                f"IK {float(first.get('ik_seconds', 'nan')):.2f} s in {id_targets[0]}), "
                f"waited {time.monotonic() - t:.1f} s",
                flush=True,
            )
            for tgt in TARGETS:  # warm-up (caches, first-use allocations)
                drv.pingpong(tgt, 0.5)
            drv.drain()

            lat = {tgt: [] for tgt in TARGETS}
            lost = {tgt: 0 for tgt in TARGETS}
            cpu = {tgt: 0.0 for tgt in TARGETS}
            lat_cb = {tgt: [] for tgt in TARGETS}
            for b in range(a.blocks):
                order = TARGETS[b % len(TARGETS) :] + TARGETS[: b % len(TARGETS)]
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
            results["restarts"] = restart_rounds(
                node, executor, procs, id_exe, config, a.restarts, base_source=a.base_id, base_vars=a.base_env
            )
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
    report(results, a, TARGETS, DISTRIBUTION, ID_TARGETS)
    br.write_json(a.json, results)
    br.cleanup(log_dir, a.keep_logs or status != 0)
    return status


if __name__ == "__main__":
    sys.exit(main())
