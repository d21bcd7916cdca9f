"""Issue 24's goal: two drivers 0.7 ms apart at 1 kHz on two Pandas, >= 99 % of the sets answered (was 0.5 %).

    .venv/bin/python benchmarks/bench_pairing.py [--offset-ms 0.7] [--seconds 5] [--config two_pandas.yaml]
        [--base-prefix /work/main/install]      # also the id_node of another colcon install (before/after)

Starts the installed id_node (its defaults, wall clock) and two driver PROCESSES, one per arm, as two controller
managers would be: each publishes its arm's JointState on its own schedule at 1 kHz, stamped with the scheduled
time of its loop, the second arm ``--offset-ms`` after the first (both from one shared start time on the wall
clock, given to both once both are matched, so the offset holds over the run). Nothing waits for the answers
(open loop). Counted in this process:
the command sets received per arm (answered = the fewer of the two) against the sets sent; from id_node's
/diagnostics: sets computed and shifted, states dropped unpaired, the largest shift. With ``--base-prefix`` the
same run follows against that install's id_node (its Python path from the prefix), in the same domain.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import _bench_ros as br  # noqa: E402


def _driver(argv: list[str]) -> int:
    """One arm's driver: ``--arm K --go FILE --offset-ns D --sets N --config C``. Once its publisher is matched
    it writes ``FILE.ready<K>`` and waits for FILE, which holds the shared start time (ns, wall clock)."""
    p = argparse.ArgumentParser()
    for name in ("--arm", "--offset-ns", "--sets"):
        p.add_argument(name, type=int, required=True)
    p.add_argument("--go", required=True)
    p.add_argument("--config", required=True)
    a = p.parse_args(argv)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    system, q, dqs = br.system_inputs(Path(a.config), n_velocities=1, scale=0.01)
    arm, sl = system.arms[a.arm], system.arm_slices[a.arm]
    rclpy.init()
    node = rclpy.create_node(f"bench_driver_{a.arm}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    pub = node.create_publisher(JointState, f"/{arm.name}/joint_states", br.qos(1000))
    br.wait_matched(executor, [pub], timeout=30, what="driver publisher")
    msg = JointState(name=list(arm.joint_names), position=q[sl].tolist(), velocity=dqs[0][sl].tolist())
    Path(f"{a.go}.ready{a.arm}").touch()
    while not os.path.exists(a.go):
        time.sleep(0.001)
    t0_ns = int(Path(a.go).read_text())
    late = 0
    for i in range(a.sets):
        due = t0_ns + i * 1_000_000 + a.offset_ns
        wait = (due - time.time_ns()) * 1e-9
        if wait > 0:
            time.sleep(wait)
        elif wait < -0.005:
            late += 1
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(due, 1_000_000_000)
        pub.publish(msg)
    executor.spin_once(timeout_sec=0.5)  # let the last ones go out
    print(json.dumps({"arm": arm.name, "sent": a.sets, "late_5ms": late}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _site_packages(prefix: str) -> str:
    found = sorted(glob.glob(os.path.join(prefix, "*", "lib", "python3*", "site-packages")))
    if not found:
        raise br.BenchError(f"--base-prefix {prefix}: no <pkg>/lib/python3*/site-packages below it")
    return os.pathsep.join(found)


def run_once(
    label: str,
    id_exe: Path,
    env: dict | None,
    config: Path,
    offset_ms: float,
    seconds: float,
    procs: br.Processes,
    node,
    executor,
) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    from coop_dynamics.model.config import load_system

    system = load_system(config)
    names = [a.name for a in system.arms]
    counts = {n: 0 for n in names}
    subs = [
        node.create_subscription(
            Float64MultiArray,
            f"/{n}/effort_commands",
            lambda m, n=n: counts.__setitem__(n, counts[n] + 1),
            br.qos(1000),
        )
        for n in names
    ]
    diag: list = []
    dsub = node.create_subscription(
        DiagnosticArray,
        "/diagnostics",
        lambda m: diag.extend(v for name, v in br.diagnostic_values(m).items() if name.endswith("/id_node: inputs")),
        10,
    )
    idp = procs.start(f"id_node_{label}", [id_exe, "--ros-args", "-p", f"config:={config}"], env=env)
    try:
        br.wait_matched(executor, subs=subs, timeout=30, what=f"{label} id_node commands")
        sets = int(round(seconds * 1000))
        go = procs.log_dir / f"go_{label}"
        drivers = [
            procs.start(
                f"driver{k}_{label}",
                [
                    sys.executable,
                    __file__,
                    "--driver",
                    "--arm",
                    str(k),
                    "--go",
                    str(go),
                    "--offset-ns",
                    str(int(round(k * offset_ms * 1e6))),
                    "--sets",
                    str(sets),
                    "--config",
                    str(config),
                ],
            )
            for k in range(len(names))
        ]
        # the shared start once every driver is matched (a fixed lead, 3 s, was too short on a busy machine: a
        # driver that started late sent its first ~600 sets at once, and id_node's reader dropped what overflowed)
        ready = [Path(f"{go}.ready{k}") for k in range(len(names))]
        br.spin_until(executor, lambda: all(r.exists() for r in ready), timeout=60)
        if not all(r.exists() for r in ready):
            raise br.BenchError(f"{label}: the drivers were not matched within 60 s")
        tmp = go.with_suffix(".tmp")
        tmp.write_text(str(time.time_ns() + 200_000_000))
        tmp.rename(go)
        deadline = time.monotonic() + seconds + 60
        while any(d.running() for d in drivers) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        last, quiet_since = dict(counts), time.monotonic()
        while time.monotonic() - quiet_since < 1.0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if counts != last:
                last, quiet_since = dict(counts), time.monotonic()
        n_diag = len(diag)
        br.spin_until(executor, lambda: len(diag) > n_diag, timeout=3)
        answered = min(counts.values())
        values = diag[-1] if diag else {}
        return {
            "target": label,
            "offset_ms": offset_ms,
            "sets_sent": sets,
            "answered": answered,
            "answered_pct": 100.0 * answered / sets,
            "sets_shifted": values.get("sets_shifted", "–"),
            "max_shift_ms": (float(values["max_shift_s"]) * 1e3 if "max_shift_s" in values else "–"),
            "unpaired": {n: values.get(f"{n}.unpaired") for n in names},
            "silences": {n: values.get(f"{n}.input_timeouts") for n in names},
            "rejected": {k: v for k, v in values.items() if k.startswith("rejected")},
            "drivers": [d.stdout().strip().splitlines()[-1:] for d in drivers],
        }
    finally:
        idp.stop()
        for s in (*subs, dsub):
            node.destroy_subscription(s)


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--driver":
        return _driver(sys.argv[2:])
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--config", default="two_pandas.yaml")
    ap.add_argument("--offset-ms", type=float, default=0.7)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--base-prefix", help="another colcon install prefix (e.g. main's): its id_node too")
    ap.add_argument("--domain", type=int)
    ap.add_argument("--json")
    ap.add_argument("--keep-logs", action="store_true")
    ap.add_argument(
        "--max-load",
        type=float,
        metavar="L",
        help="first wait (up to 10 min) until the 1-minute load average is at most L (a shared machine: "
        "a driver process starved of CPU falls behind its own schedule)",
    )
    a = ap.parse_args()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    if a.max_load is not None:
        deadline = time.monotonic() + 600
        while os.getloadavg()[0] > a.max_load and time.monotonic() < deadline:
            time.sleep(5)
    domain = br.acquire_domain(a.domain)
    log_dir = br.setup_environment(domain)
    config = br.installed_config(a.config)
    rclpy.init()
    node = rclpy.create_node("bench_pairing")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    results = []
    with br.Processes(log_dir) as procs, br.Session("bench_pairing", procs, node) as session:
        targets = [("this", br.executable("id_node"), None)]
        if a.base_prefix:
            env = {
                "PYTHONPATH": _site_packages(a.base_prefix) + os.pathsep + os.environ.get("PYTHONPATH", ""),
                "AMENT_PREFIX_PATH": os.pathsep.join(
                    [p for p in glob.glob(os.path.join(a.base_prefix, "*")) if os.path.isdir(p)]
                    + [os.environ.get("AMENT_PREFIX_PATH", "")]
                ),
            }
            targets.append(("base", Path(a.base_prefix) / "coop_dynamics" / "lib" / "coop_dynamics" / "id_node", env))
        for label, exe, env in targets:
            results.append(run_once(label, exe, env, config, a.offset_ms, a.seconds, procs, node, executor))
        print(
            f"two drivers {a.offset_ms:g} ms apart at 1 kHz, {a.config}, {a.seconds:g} s open loop; {br.uptime_line()}"
        )
        print(
            br.table(
                [
                    "target",
                    "sets sent",
                    "answered",
                    "answered %",
                    "sets shifted",
                    "max shift ms",
                    "unpaired per arm",
                    "silences per arm",
                    "rejected",
                    "drivers",
                ],
                [
                    [
                        r["target"],
                        r["sets_sent"],
                        r["answered"],
                        br.fmt(r["answered_pct"]),
                        r["sets_shifted"],
                        br.fmt(r["max_shift_ms"]),
                        r["unpaired"],
                        r["silences"],
                        r["rejected"],
                        r["drivers"],
                    ]
                    for r in results
                ],
            )
        )
        print(
            f"goal >= 99 % answered: {'met' if results[0]['answered_pct'] >= 99 else 'NOT met'} "
            f"({br.fmt(results[0]['answered_pct'])} %)"
        )
        br.write_json(a.json, results)
    br.cleanup(log_dir, keep=a.keep_logs or session.status != 0)
    if a.keep_logs:
        print(f"logs kept in {log_dir}")
    return session.status


if __name__ == "__main__":
    sys.exit(main())
