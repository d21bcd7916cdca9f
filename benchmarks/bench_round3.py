#!/usr/bin/env python3
"""Issue 25's goals, measured: control pauses at 1 kHz beyond the run's baseline, valid states refused,
commands per arm against computed sets, under each case of the round.

    .venv/bin/python benchmarks/bench_round3.py [--cases baseline,typed_1e6,...] [--json out.json]

Starts the INSTALLED id_node (default parameters; ``COOP_INSTALL_PREFIX`` chooses another install, e.g.
an older build to compare), and a streamer process (this file, ``--stream``) that publishes both arms'
joint states at 1 kHz, stamped with the wall clock, and times every command that comes back. This
process then causes each case in turn and waits for it to be handled:

* ``typed_1e6``: a ~/query_capacity_typed request with 10**6 joint-trajectory points (refused by size);
* ``typed_1e5``: one of 10**5 points (the largest accepted: a 100 s forward run of the paper, computed);
* ``js_1e6``: a JointState of 10**6 names on /arm1/joint_states (its own writer);
* ``burst``: 50 states of arm 1 stamped 1000 s ahead; ``ahead``: one state 0.9 s ahead, every 0.5 s, 6 times;
* ``reference``: a 20,000-point trajectory reference (the largest accepted; its IK in the worker; it holds
  the streamed pose, so no set is refused for its torques);
* ``stall``: id_node stopped (SIGSTOP) for 1.5 s while the arms go on publishing (valid states refused after).

Per case: the longest gap between two command sets in the case's window minus the longest gap of the
baseline window, in 1 kHz periods (what the arms see: transport included; the streamer is Python, so its
own jitter is in the baseline; the ``stall`` case's pause is the one it causes); the counts (valid states refused = stamp refusals minus
the states the case stamped wrong on purpose; commands, computed sets, zero sets) and the commands
each arm received. Not a test: a noisy shared machine moves these numbers; compare runs, not thresholds.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bench_ros as br  # noqa: E402

CASES = ("baseline", "typed_1e6", "typed_1e5", "js_1e6", "burst", "ahead", "reference", "stall")
PERIOD = 1e-3
#: s of commands after a case has been handled that still count as its window
TAIL = 0.5


# ------------------------------------------------------------------------------ streamer process
def stream_main(duration: float, stop_file: str) -> int:
    """1 kHz joint-state sets of the paper's arms (wall stamps), command arrival times recorded; prints JSON."""
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from coop_dynamics.model.config import load_system
    from msg_adapters import joint_state_msg

    rclpy.init()
    node = rclpy.create_node("bench_round3_stream")
    system = load_system(str(br.installed_config()))
    q, dq = system.initial_positions, system.initial_velocities
    pubs = [node.create_publisher(JointState, f"/{a.name}/joint_states", br.qos(100)) for a in system.arms]
    arrivals: list[list[float]] = [[] for _ in system.arms]
    subs = [
        node.create_subscription(
            Float64MultiArray,
            f"/{a.name}/effort_commands",
            lambda m, k=k: arrivals[k].append(time.monotonic()),
            br.qos(1000),
        )
        for k, a in enumerate(system.arms)
    ]
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    try:
        br.wait_matched(executor, pubs, subs, what="streamer")
    except br.BenchError as exc:
        print(json.dumps({"ready": False, "error": str(exc)}), flush=True)
        return 1
    msgs = [joint_state_msg(list(a.joint_names), q[sl], dq[sl]) for a, sl in zip(system.arms, system.arm_slices)]
    print(json.dumps({"ready": True}), flush=True)
    sent, t_next, end = 0, time.monotonic(), time.monotonic() + duration
    stop, checked = Path(stop_file), 0
    while time.monotonic() < end:
        now = time.monotonic()
        if now - checked > 0.1:
            if stop.exists():
                break
            checked = now
        if now >= t_next:
            stamp = time.time()
            sec = int(stamp)
            for m, pub in zip(msgs, pubs):
                m.header.stamp.sec, m.header.stamp.nanosec = sec, int((stamp - sec) * 1e9)
                pub.publish(m)
            sent += 1
            t_next += PERIOD
            if t_next < now - 0.05:  # far behind (this process starved): do not burst to catch up
                t_next = now
        executor.spin_once(timeout_sec=max(0.0, min(t_next - time.monotonic(), PERIOD)))
    last, quiet_since = -1, time.monotonic()  # drain: until nothing arrived for 1 s (at most 10 s)
    t_end = time.monotonic() + 10.0
    while time.monotonic() < t_end and time.monotonic() - quiet_since < 1.0:
        executor.spin_once(timeout_sec=0.05)
        n = sum(map(len, arrivals))
        if n != last:
            last, quiet_since = n, time.monotonic()
    print(json.dumps({"sent": sent, "arrivals": arrivals}), flush=True)
    return 0


# ------------------------------------------------------------------------------ the cases
class Bench:
    def __init__(self, node, executor, system, id_proc) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        self.node, self.executor, self.system, self.id_proc = node, executor, system, id_proc
        self.diag: dict[str, dict[str, str]] = {}
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.big_pub = node.create_publisher(JointState, "/arm1/joint_states", br.qos(1))
        self.arm1_pub = node.create_publisher(JointState, "/arm1/joint_states", br.qos(100))
        self.ref_pub = node.create_publisher(MultiDOFJointTrajectory, "/object/reference", br.qos(1, latched=True))
        self.injected = 0  # states stamped wrong on purpose

    def _on_diag(self, msg) -> None:
        self.diag.update(br.diagnostic_values(msg))

    def inputs(self) -> dict[str, str]:
        return self.diag.get("/id_node: inputs", {})

    def spin(self, seconds: float) -> None:
        br.spin_until(self.executor, lambda: False, seconds)

    def typed(self, points: int) -> str:
        from trajectory_msgs.msg import JointTrajectoryPoint

        from coop_dynamics_interfaces.srv import QueryCapacity

        client = self.node.create_client(QueryCapacity, "/id_node/query_capacity_typed")
        if not br.spin_until(self.executor, client.service_is_ready, br.DISCOVERY_TIMEOUT):
            raise br.BenchError("no typed capacity service")
        req = QueryCapacity.Request(method="zero_internal")
        req.joint_trajectory.joint_names = list(self.system.joint_names)
        if points > 100_000:
            req.joint_trajectory.points = [JointTrajectoryPoint()] * points
        else:
            from coop_dynamics.dynamics.simulation import simulate
            from msg_adapters import joint_trajectory_msg

            run = simulate(self.system, None, duration=(points - 1) * 1e-3, dt=1e-3)
            req.joint_trajectory = joint_trajectory_msg(self.system.joint_names, run.t, run.q, run.dq, run.ddq)
        start = time.monotonic()
        future = client.call_async(req)
        if not br.spin_until(self.executor, future.done, 600.0):
            raise br.BenchError("the typed request was not answered")
        res = future.result()
        return start, f"success {res.success}, {res.reason[:70] or res.capacity_kg}"

    def js_1e6(self):
        from sensor_msgs.msg import JointState

        n = 10**6
        msg = JointState(name=[f"j{i}" for i in range(n)], position=[0.0] * n, velocity=[0.0] * n)
        br.wait_matched(self.executor, [self.big_pub], [])
        start = time.monotonic()
        self.big_pub.publish(msg)
        ok = br.spin_until(
            self.executor,
            lambda: int(self.inputs().get("rejected.joint_state.size", 0))
            + int(self.inputs().get("rejected.joint_state.name", 0))
            >= 1,
            60.0,
        )
        return start, "refused" if ok else "not seen refused"

    def _arm1(self, stamp: float):
        from msg_adapters import joint_state_msg

        a, sl = self.system.arms[0], self.system.arm_slices[0]
        return joint_state_msg(
            list(a.joint_names), self.system.initial_positions[sl], self.system.initial_velocities[sl], stamp=stamp
        )

    def burst(self):
        start = time.monotonic()
        for k in range(50):
            self.arm1_pub.publish(self._arm1(time.time() + 1000.0 + 1e-3 * k))
        self.injected += 50
        self.spin(1.0)
        return start, "50 states 1000 s ahead"

    def ahead(self):
        start = time.monotonic()
        for _ in range(6):
            self.arm1_pub.publish(self._arm1(time.time() + 0.9))
            self.injected += 1
            self.spin(0.5)
        return start, "6 states 0.9 s ahead, 0.5 s apart"

    def reference(self):
        from coop_dynamics.io.reference_build import point_to_point_path
        from coop_dynamics.nodes.reference_node import object_reference
        from msg_adapters import reference_msg

        # the streamed pose held for 2 s in 20,000 points: the same IK work as a move, and no tracking error
        # (the streamed arms do not move: a move would soon ask more than the motors have, and be refused)
        path = point_to_point_path(self.system, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 1.0, 0.999, 1e-4)
        msg = reference_msg(object_reference(path))
        start = time.monotonic()
        self.ref_pub.publish(msg)
        ok = br.spin_until(
            self.executor,
            lambda: self.diag.get("/id_node: reference", {}).get("accepted") in ("trajectory",)
            or bool(self.diag.get("/id_node: reference", {}).get("ik_error")),
            300.0,
        )
        ref = self.diag.get("/id_node: reference", {})
        return start, f"{len(msg.points)} points: {'accepted' if ok and not ref.get('ik_error') else 'not accepted'}"

    def stall(self):
        start = time.monotonic()
        os.killpg(self.id_proc.pid, signal.SIGSTOP)
        try:
            time.sleep(1.5)  # (the node is stopped on purpose; the streamer goes on publishing)
        finally:
            os.killpg(self.id_proc.pid, signal.SIGCONT)
        self.spin(1.0)
        return start, "SIGSTOP 1.5 s"


def window_gaps(arrivals: list[float], start: float, end: float) -> tuple[float, float]:
    """(longest gap, gaps over 3 periods per second) between command arrivals within [start, end]."""
    inside = [t for t in arrivals if start <= t <= end]
    gaps = [b - a for a, b in zip(inside, inside[1:])]
    if not gaps:
        return float("nan"), float("nan")
    return max(gaps), sum(g > 3 * PERIOD for g in gaps) / max(end - start, 1e-9)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", default=",".join(CASES))
    p.add_argument("--json", default=None)
    p.add_argument("--stream", type=float, default=None, help=argparse.SUPPRESS)
    p.add_argument("--stop-file", default="", help=argparse.SUPPRESS)
    p.add_argument("--keep-logs", action="store_true")
    args = p.parse_args()
    if args.stream is not None:
        return stream_main(args.stream, args.stop_file)
    cases = [c for c in args.cases.split(",") if c]
    if cases[0] != "baseline":
        cases.insert(0, "baseline")
    domain = br.acquire_domain()
    log_dir = br.setup_environment(domain)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from coop_dynamics.model.config import load_system

    rclpy.init()
    node = rclpy.create_node("bench_round3")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    procs = br.Processes(log_dir)
    result: dict = {"install": str(br.install_prefix()), "cases": {}}
    with br.Session("bench_round3", procs, node) as session:
        config = br.installed_config()
        system = load_system(str(config))
        id_proc = procs.start("id_node", [br.executable("id_node"), "--ros-args", "-p", f"config:={config}"])
        bench = Bench(node, executor, system, id_proc)
        total = 4.0 + 60.0 * len(cases)
        stop_file = log_dir / "stop_stream"
        stream = procs.start(
            "stream", [sys.executable, __file__, "--stream", str(total), "--stop-file", str(stop_file)]
        )
        if not br.spin_until(executor, lambda: '"ready": true' in stream.stdout(), 60.0):
            raise br.BenchError("the streamer did not match id_node\n" + stream.describe() + id_proc.describe())
        times: list[tuple[str, float, float, str]] = []
        for case in cases:
            if case == "baseline":
                start = time.monotonic()
                bench.spin(3.0)
                times.append((case, start, time.monotonic(), "3 s of the stream"))
            else:
                start, what = getattr(bench, case if not case.startswith("typed") else "typed")(
                    *([10**6] if case == "typed_1e6" else [10**5] if case == "typed_1e5" else [])
                )
                times.append((case, start, time.monotonic() + TAIL, what))
            bench.spin(TAIL + 0.5)
            print(f"{case}: {times[-1][3]}", flush=True)
        counts_before_end = dict(bench.inputs())
        stop_file.touch()
        if stream.wait_exit(total + 60.0) is None:
            raise br.BenchError("the streamer did not finish\n" + stream.describe())
        out = json.loads(stream.stdout().strip().splitlines()[-1])
        arrivals = out["arrivals"]
        first = arrivals[0]  # (one arm's: both arms' commands go out together)
        base, _ = window_gaps(first, times[0][1], times[0][2])
        rows = []
        for case, start, end, what in times:
            gap, over = window_gaps(first, start, end)
            pause = max(0.0, gap - base) / PERIOD
            induced = " (induced)" if case == "stall" else ""
            rows.append((case, what[:60], f"{gap * 1e3:.1f}", f"{pause:.1f}{induced}", f"{over:.1f}"))
            result["cases"][case] = {
                "what": what,
                "max_gap_ms": gap * 1e3,
                "pause_periods_beyond_baseline": pause,
                "gaps_over_3_periods_per_s": over,
            }
        bench.spin(1.0)
        inputs = bench.inputs() or counts_before_end
        stamp_refused = int(inputs.get("rejected.joint_state.header.stamp", 0))
        result["counts"] = {
            "sent_sets": out["sent"],
            "commands_per_arm_received": [len(a) for a in arrivals],
            "commands": int(inputs.get("commands", -1)),
            "sets_computed": int(inputs.get("sets_computed", -1)),
            "policy_publishes": int(inputs.get("policy_publishes", -1)),
            "stamp_refusals": stamp_refused,
            "injected_bad_stamps": bench.injected,
            "valid_states_refused": stamp_refused - bench.injected,
            "rejected": {k: v for k, v in inputs.items() if k.startswith("rejected")},
        }
        print(br.table(("case", "what", "max gap ms", "pause (periods beyond baseline)", "gaps > 3 periods /s"), rows))
        print(json.dumps(result["counts"], indent=1))
        br.write_json(args.json, result)
    br.cleanup(log_dir, args.keep_logs or session.status != 0)
    return session.status


if __name__ == "__main__":
    raise SystemExit(main())
