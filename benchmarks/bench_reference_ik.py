"""A long trajectory reference arriving while id_node controls at 1 kHz (issue 20's node goal).

Run (after ``scripts/setup.sh``): ``.venv/bin/python benchmarks/bench_reference_ik.py [--config two_pandas.yaml]
[--points 10001] [--rounds 3]``

The INSTALLED id_node (``--config``) gets joint states of every arm at 1 kHz from this process (the config's
initial positions at rest, stamped with the wall clock, as a driver does) and answers each set with one
``effort_commands`` per arm. After a second of steady control this process publishes a whole-trajectory
reference on ``/object/reference`` (a quintic move of ``--points`` samples at 1 ms, latched), and measures

* **acceptance**: from the publish to id_node's log line "trajectory reference: ..." (its own wall-clock
  stamp; id_node parses the message and runs the closed-chain IK in its worker process, then follows it),
  goal <= 0.5 s;
* **the command stream while it is prepared**: the largest gap between two commands of arm 1 from the publish
  to 0.5 s after the acceptance, in 1 kHz periods, beside the largest gap of the same length of steady
  control before the publish (the baseline of this machine and driver), goal <= 3 periods beyond it.

Several ``--rounds`` (a new reference each round, id_node kept) give a spread; the first round also pays the
worker process's start if id_node has not started it yet.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bench_ros as br  # noqa: E402


def reference(system, points: int, dt: float, amplitude: float):
    from coop_dynamics.io.reference_build import point_to_point_path
    from coop_dynamics.nodes.reference_node import object_reference
    from msg_adapters import reference_msg

    duration = (points - 1) * dt
    move = (
        [amplitude, -amplitude / 2, amplitude / 2] if system.workspace == "spatial" else [amplitude, -amplitude / 2, 0]
    )
    path = point_to_point_path(system, move, [0.0, 0.0, 0.05], duration, 0.0, dt)
    return reference_msg(object_reference(path))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="two_pandas.yaml")
    ap.add_argument("--points", type=int, default=10001)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--domain", type=int, default=None)
    a = ap.parse_args(argv)
    exe, config = br.executable("id_node"), br.installed_config(a.config)
    domain = br.acquire_domain(a.domain)
    log_dir = br.setup_environment(domain)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    system, q, _ = br.system_inputs(config)
    arms = [(arm.name, list(arm.joint_names), q[sl].tolist()) for arm, sl in zip(system.arms, system.arm_slices)]
    rclpy.init()
    node = rclpy.create_node("bench_reference_ik")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    recv: list[float] = []
    sent: list[float] = []  # this driver's own publish times: its pauses are not id_node's
    pubs = [node.create_publisher(JointState, f"/{name}/joint_states", br.qos(100)) for name, _, _ in arms]
    subs = [
        node.create_subscription(
            Float64MultiArray,
            f"/{arms[0][0]}/effort_commands",
            lambda m: recv.append(time.perf_counter()),
            br.qos(1000),
        )
    ]
    ref_pub = node.create_publisher(MultiDOFJointTrajectory, "/object/reference", br.qos(1, latched=True))
    msgs = [JointState(name=names, position=pos, velocity=[0.0] * len(pos)) for _, names, pos in arms]
    period = 1.0 / a.rate
    results = []
    with br.Processes(log_dir) as procs:
        proc = procs.start("id_node", [exe, "--ros-args", "-p", f"config:={config}"])
        br.wait_matched(executor, pubs + [ref_pub], subs, procs=[proc], what="id_node")

        def drive(seconds: float, until=None) -> None:
            t_start = time.perf_counter()
            j = 0
            t_check = t_start
            while True:
                t_due = t_start + j * period
                while True:
                    now = time.perf_counter()
                    if now >= t_due:
                        break
                    executor.spin_once(timeout_sec=t_due - now)
                # ``until`` reads id_node's whole log: at most every 20 ms, not every period (reading it every
                # period made this driver skip its own sets, which read as id_node's gaps)
                if now - t_start >= seconds and (until is None or (now - t_check >= 0.02 and until())):
                    return
                if until is not None and now - t_check >= 0.02:
                    t_check = now
                sent.append(now)
                ns = time.time_ns()
                for pub, m in zip(pubs, msgs):
                    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                    pub.publish(m)
                j += 1

        drive(2.0)  # control running, the worker process started by the first message's work
        for rnd in range(a.rounds):
            drive(1.0)
            t0 = time.perf_counter()
            base = [t for t in recv if t0 - 1.0 <= t < t0]
            msg = reference(system, a.points, 1e-3, 0.01 * (1 + rnd))
            seen = len(re.findall(r"trajectory reference: (\d+) points", proc.stdout() + proc.stderr()))
            wall0 = time.time()
            ref_pub.publish(msg)
            t_pub = time.perf_counter()

            def accepted() -> bool:
                return len(re.findall(r"trajectory reference: (\d+) points", proc.stdout() + proc.stderr())) > seen

            drive(0.0, until=accepted)
            drive(0.5)
            log = proc.stdout() + proc.stderr()
            stamps = [
                float(s)
                for s, n in re.findall(r"\[(\d+\.\d+)\] \[id_node\]: trajectory reference: (\d+) points", log)
                if int(n) == a.points
            ]
            t_acc = stamps[-1] - wall0
            window = [t for t in recv if t >= t_pub]
            gap = max(np.diff(window)) / period if len(window) > 1 else float("inf")
            gap0 = max(np.diff(base)) / period if len(base) > 1 else float("inf")
            where = ""
            if len(window) > 1:  # when the largest gap began, from the publish and from the acceptance
                g = int(np.argmax(np.diff(window)))
                t_gap = window[g] - t_pub
                where = f", it began {1e3 * t_gap:.0f} ms after the publish ({1e3 * (t_gap - t_acc):+.0f} ms from acceptance)"
            own = [t for t in sent if t >= t_pub]
            own_gap = max(np.diff(own)) / period if len(own) > 1 else float("inf")
            results.append((t_acc, gap, gap0))
            print(
                f"round {rnd + 1}: accepted {t_acc:.3f} s after the publish; largest command gap {gap:.1f} periods "
                f"(steady control before: {gap0:.1f}; this driver's own largest send gap in the window: "
                f"{own_gap:.1f}){where}",
                flush=True,
            )
    node.destroy_node()
    rclpy.shutdown()
    br.cleanup(log_dir, False)
    acc = [r[0] for r in results]
    extra = [r[1] - r[2] for r in results]
    print(
        f"\n{a.config}, {a.points} points: acceptance {min(acc):.3f}-{max(acc):.3f} s (goal <= 0.5 s: "
        f"{'met' if max(acc) <= 0.5 else 'not met'}); gap beyond the baseline {min(extra):.1f}-{max(extra):.1f} "
        f"periods (goal <= 3: {'met' if max(extra) <= 3 else 'not met'}); load {br.uptime_line()}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
