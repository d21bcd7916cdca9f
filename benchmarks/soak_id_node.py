"""Soak test of the installed id_node (issue 5): 1 kHz joint states with bad inputs mixed in.

Run:

    .venv/bin/python benchmarks/soak_id_node.py [--duration 600] [--bad-fraction 0.02] [--domain 89] [--json out.json]

Starts the INSTALLED ``id_node`` (paper config, default parameters: ``on_invalid_input``
``hold_last``), publishes the reference_node's default whole trajectory (latched) and waits
until it is accepted, then sends one joint-state set (arm1's then arm2's
``sensor_msgs/JointState``, initial positions, loop-consistent random velocities, stamp +1 ms
per set) every millisecond for ``--duration`` s. About ``--bad-fraction`` of the sets carry
one bad message, drawn evenly from:

    nan_position, inf_position   one position NaN / +Inf          (expected: joint_state.position)
    missing_joint                a configured joint left out       (joint_state.name)
    wrong_length                 one position fewer than names     (joint_state.position)
    duplicate_names              a name listed twice               (joint_state.name)
    empty                        JointState() with nothing in it   (joint_state.name)
    stamp_skew                   one arm stamped 0.5 s behind      (joint_state.header.stamp)
    stamp_backwards              both arms stamped 0.5 s before the previous set
                                                                   (joint_state.header.stamp, x2)

and every ``--ref-period`` s a new reference trajectory whose middle point has a non-unit
quaternion (norm 1.5; expected: reference.points.transforms.rotation) is published.

Measured: answered fraction of the valid sets (an answer = an /object/internal_wrench whose
stamp is the set's, plus the effort commands), missed cycles (valid set without an answer
within ``--deadline-ms`` = 5 ms of its first message), answer latency p50/p99, any non-finite
value on /<arm>/effort_commands or /object/internal_wrench (must be 0), id_node's VmRSS every
10 s (and its IK worker's) -> growth in MB and MB/min (least-squares slope after the first
minute, or after the first sample for runs shorter than 3 min), and id_node's /diagnostics
counters at the end beside what was sent.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import _bench_ros as br  # noqa: E402

ARMS = ("arm1", "arm2")
BAD_KINDS = (
    "nan_position",
    "inf_position",
    "missing_joint",
    "wrong_length",
    "duplicate_names",
    "empty",
    "stamp_skew",
    "stamp_backwards",
)
#: bad kind -> (the id_node /diagnostics counter it should raise, messages rejected per bad set), as
#: id_node's docstring describes it: a stamp earlier than the arm's previous message is refused per
#: message (``header.stamp``), so a skewed arm counts once and a set stamped backwards twice.
EXPECTED_KEY = {
    "nan_position": ("rejected.joint_state.position", 1),
    "inf_position": ("rejected.joint_state.position", 1),
    "wrong_length": ("rejected.joint_state.position", 1),
    "missing_joint": ("rejected.joint_state.name", 1),
    "duplicate_names": ("rejected.joint_state.name", 1),
    "empty": ("rejected.joint_state.name", 1),
    "stamp_skew": ("rejected.joint_state.header.stamp", 1),
    "stamp_backwards": ("rejected.joint_state.header.stamp", 2),
}
REF_KEY = "rejected.reference.points.transforms.rotation"


def ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="seconds of 1 kHz input (default 600)")
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--bad-fraction", type=float, default=0.02)
    ap.add_argument("--ref-period", type=float, default=10.0, help="s between bad-quaternion references")
    ap.add_argument("--deadline-ms", type=float, default=5.0)
    ap.add_argument("--rss-period", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--domain", type=int, default=None)
    ap.add_argument("--keep-logs", action="store_true", help="keep the processes' logs (removed after a clean run)")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    try:
        id_exe = br.executable("id_node")
        config = br.installed_config()
        domain = br.acquire_domain(a.domain)
    except br.BenchError as exc:
        print(f"soak_id_node: error: {exc}", file=sys.stderr)
        return 2
    log_dir = br.setup_environment(domain)
    br.exit_on_sigterm()
    import numpy as np
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    res = br.run_record(domain, log_dir, duration_s=a.duration, rate_hz=a.rate)
    system, q, dqs = br.paper_inputs(config)
    rng = np.random.default_rng(a.seed)
    rclpy.init()
    node = rclpy.create_node("soak_driver")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    procs = br.Processes(log_dir)
    with br.Session("soak_id_node", procs, node, say_interrupted=False) as run:
        id_args = ["--ros-args", "-p", f"config:={config}", *br.UNGUARDED]  # (the control path, not the guard)
        idp = procs.start("id_node", [id_exe, *id_args])
        js_pubs = [node.create_publisher(JointState, f"/{arm}/joint_states", br.qos(100)) for arm in ARMS]
        ref_pub = node.create_publisher(MultiDOFJointTrajectory, "/object/reference", br.qos(1, latched=True))
        ref_pub.publish(br.reference_message(system))
        good_ref_bad_q = br.reference_message(system, bad_quaternion=True)

        n_total = int(round(a.duration * a.rate))
        t_first = np.full(n_total, np.nan)  # perf_counter of the set's first message, valid sets only
        t_answer = np.full(n_total, np.nan)
        kind_of = np.full(n_total, -1, dtype=np.int16)  # -1 valid, else index in BAD_KINDS
        period_ns = int(round(1e9 / a.rate))
        st = {
            "effort": [0, 0],
            "wrench": 0,
            "nonfinite": 0,
            "nonfinite_examples": [],
            "unmatched_wrench": 0,
            "bad_answered": {k: 0 for k in BAD_KINDS},
            "diag": {},
            "diag_time": 0.0,
        }
        backwards_stamps: dict[int, int] = {}  # stamp ns -> set index
        # Set k is stamped epoch_ns + k periods: on id_node's clock (wall time, its default) and never
        # ahead of it, since set k is sent at or after t_start + k periods (stamps from 0 made id_node
        # report a clock mismatch at ERROR through the whole soak).
        epoch_ns = time.time_ns() // period_ns * period_ns
        perf = time.perf_counter

        def effort_cb(i: int):
            def cb(msg) -> None:
                st["effort"][i] += 1
                if not all(math.isfinite(x) for x in msg.data):
                    st["nonfinite"] += 1
                    if len(st["nonfinite_examples"]) < 5:
                        st["nonfinite_examples"].append((ARMS[i], list(msg.data)))

            return cb

        def wrench_cb(msg, info) -> None:
            now = 1e-9 * (info.get("received_timestamp") or time.time_ns())  # middleware reception, system clock
            st["wrench"] += 1
            f, m = msg.wrench.force, msg.wrench.torque
            if not all(math.isfinite(x) for x in (f.x, f.y, f.z, m.x, m.y, m.z)):
                st["nonfinite"] += 1
                if len(st["nonfinite_examples"]) < 5:
                    st["nonfinite_examples"].append(("internal_wrench", [f.x, f.y, f.z, m.x, m.y, m.z]))
            t = ns(msg)
            k = (t - epoch_ns) // period_ns if (t - epoch_ns) % period_ns == 0 else -1
            if t in backwards_stamps:
                k = backwards_stamps[t]
            if 0 <= k < n_total:
                if kind_of[k] >= 0:
                    st["bad_answered"][BAD_KINDS[kind_of[k]]] += 1
                elif math.isnan(t_answer[k]):
                    t_answer[k] = now
            else:
                st["unmatched_wrench"] += 1

        def diag_cb(msg) -> None:
            vals = br.diagnostic_values(msg)
            if "/id_node: inputs" in vals:
                st["diag"] = vals
                st["diag_time"] = perf()

        subs = [
            br.batched_subscription(node, Float64MultiArray, f"/{arm}/effort_commands", effort_cb(i), br.qos(1000))
            for i, arm in enumerate(ARMS)
        ]
        subs.append(
            br.batched_subscription(
                node, WrenchStamped, "/object/internal_wrench", wrench_cb, br.qos(1000), with_info=True
            )
        )
        subs.append(node.create_subscription(DiagnosticArray, "/diagnostics", diag_cb, br.qos(100)))
        br.wait_matched(executor, [*js_pubs, ref_pub], subs, procs=[idp], what="id_node")

        def accepted() -> bool:
            if not idp.running():
                raise br.BenchError(f"id_node exited: {idp.describe()}")
            return st["diag"].get("/id_node: reference", {}).get("accepted") == "trajectory"

        if not br.spin_until(executor, accepted, 60.0):
            raise br.BenchError(f"id_node did not accept the reference within 60 s: {idp.describe()}")
        print("reference accepted; soaking", flush=True)

        names = [list(arm.joint_names) for arm in system.arms]
        slices = system.arm_slices
        qs = [q[sl].tolist() for sl in slices]
        valid_msgs = [
            [JointState(name=names[i], position=qs[i], velocity=dq[slices[i]].tolist()) for i in range(2)] for dq in dqs
        ]

        def bad_message(kind: str, i: int, good: JointState) -> JointState:
            m = JointState(name=list(good.name), position=list(good.position), velocity=list(good.velocity))
            m.header.stamp = good.header.stamp
            j = int(rng.integers(len(m.name)))
            if kind == "nan_position":
                m.position[j] = float("nan")
            elif kind == "inf_position":
                m.position[j] = float("inf")
            elif kind == "missing_joint":
                del m.name[j], m.position[j], m.velocity[j]
            elif kind == "wrong_length":
                m.position = m.position[:-1]
            elif kind == "duplicate_names":
                m.name[(j + 1) % len(m.name)] = m.name[j]
            elif kind == "empty":
                m = JointState()
                m.header.stamp = good.header.stamp
            return m

        sent = {k: 0 for k in BAD_KINDS}
        sent_msgs = [0, 0]
        ref_bad_sent = 0
        rss, rss_worker = [], []
        rss_t = []
        t_start = perf()
        cpu_start = (br.cpu_seconds(idp.pid), br.cpu_seconds(os.getpid()))
        next_rss = t_start
        next_ref = t_start + a.ref_period
        spin = executor.spin_once
        last_stamp = epoch_ns
        for k in range(n_total):
            due = t_start + k / a.rate
            spin(timeout_sec=0.0)  # take answers every cycle, also when behind schedule
            while True:
                now = perf()
                if now >= due:
                    break
                spin(timeout_sec=due - now)
            if now >= next_rss:
                rss_t.append(now - t_start)
                rss.append(br.rss_mb(idp.pid))
                kids = br.children_of(idp.pid)
                rss_worker.append(sum(br.rss_mb(c) for c in kids) if kids else 0.0)
                next_rss += a.rss_period
                if not idp.running():
                    raise br.BenchError(f"id_node exited during the soak: {idp.describe()}")
            if now >= next_ref:
                ref_pub.publish(good_ref_bad_q)
                ref_bad_sent += 1
                next_ref += a.ref_period
            pair = valid_msgs[k % len(valid_msgs)]
            stamp = epoch_ns + k * period_ns
            kind = BAD_KINDS[int(rng.integers(len(BAD_KINDS)))] if rng.random() < a.bad_fraction else None
            msgs = []
            for m in pair:
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            if kind is None:
                msgs = pair
            elif kind == "stamp_backwards":
                back = max(last_stamp - 500_000_000, 0) + 1  # +1 ns: unique, off the ms grid
                backwards_stamps[back] = k
                msgs = [JointState(name=m.name, position=m.position, velocity=m.velocity) for m in pair]
                for m in msgs:
                    m.header.stamp.sec, m.header.stamp.nanosec = divmod(back, 1_000_000_000)
            elif kind == "stamp_skew":
                i = int(rng.integers(2))
                skew = JointState(name=pair[i].name, position=pair[i].position, velocity=pair[i].velocity)
                skew.header.stamp.sec, skew.header.stamp.nanosec = divmod(max(stamp - 500_000_000, 0), 1_000_000_000)
                msgs = list(pair)
                msgs[i] = skew
            else:
                i = int(rng.integers(2))
                msgs = list(pair)
                msgs[i] = bad_message(kind, i, pair[i])
            if kind is None:
                kind_of[k] = -1
                t_first[k] = 1e-9 * time.time_ns()
            else:
                kind_of[k] = BAD_KINDS.index(kind)
                sent[kind] += 1
            js_pubs[0].publish(msgs[0])
            js_pubs[1].publish(msgs[1])
            sent_msgs[0] += 1
            sent_msgs[1] += 1
            last_stamp = stamp
        t_end = perf()
        cpu_end = (br.cpu_seconds(idp.pid), br.cpu_seconds(os.getpid()))

        # answers still in flight, then a diagnostics message that has seen every input
        def settled() -> bool:
            d = st["diag"].get("/id_node: inputs", {})
            return (
                int(d.get("arm1.received", -1)) >= sent_msgs[0]
                and int(d.get("arm2.received", -1)) >= sent_msgs[1]
                and st["diag_time"] > t_end + 0.6
            )

        br.spin_until(executor, settled, 10.0)
        rss_t.append(perf() - t_start)
        rss.append(br.rss_mb(idp.pid))
        kids = br.children_of(idp.pid)
        rss_worker.append(sum(br.rss_mb(c) for c in kids) if kids else 0.0)
        running = idp.running()
        rc = idp.stop()

        valid = kind_of == -1
        lat = (t_answer - t_first)[valid]
        answered = ~np.isnan(lat)
        deadline = a.deadline_ms / 1e3
        missed = int(np.count_nonzero(~answered | (lat > deadline)))
        n_valid = int(np.count_nonzero(valid))
        rss_a, t_a = np.array(rss), np.array(rss_t)
        skip = 60.0 if a.duration >= 180 else 0.0
        sel = t_a >= min(skip, t_a[-1])
        slope = float(np.polyfit(t_a[sel], rss_a[sel], 1)[0] * 60.0) if sel.sum() >= 2 else math.nan
        diag = st["diag"]
        inputs = diag.get("/id_node: inputs", {})
        refst = diag.get("/id_node: reference", {})
        control = diag.get("/id_node: control", {})
        rejected = {k: int(v) for k, v in inputs.items() if k.startswith("rejected.")}
        ref_rejected = {k: int(v) for k, v in refst.items() if k.startswith("rejected.")}
        expected: dict[str, int] = {}
        for kind, n in sent.items():
            key, per_set = EXPECTED_KEY[kind]
            expected[key] = expected.get(key, 0) + n * per_set
        commands = int(inputs.get("commands", control.get("commands", -1)))
        policy = int(inputs.get("policy_publishes", -1))
        window = int(round(a.rss_period * a.rate))
        per_window = [
            int(np.count_nonzero(~np.isnan(t_answer[i : i + window]) & valid[i : i + window]))
            for i in range(0, n_total, window)
        ]
        recv_frac = sum(int(inputs.get(f"{arm}.received", 0)) for arm in ARMS) / max(sum(sent_msgs), 1)
        res.update(
            {
                "answered_per_window": per_window,
                "window_s": a.rss_period,
                "id_node_cpu_pct": 100 * (cpu_end[0] - cpu_start[0]) / (t_end - t_start),
                "driver_cpu_pct": 100 * (cpu_end[1] - cpu_start[1]) / (t_end - t_start),
                "received_fraction": recv_frac,
                "sets_sent": n_total,
                "send_window_s": t_end - t_start,
                "valid_sets": n_valid,
                "answered": int(np.count_nonzero(answered)),
                "answered_fraction": float(np.count_nonzero(answered)) / n_valid,
                "missed_cycles": missed,
                "missed_fraction": missed / n_valid,
                "latency_ms": br.stats(lat[answered], 1e3),
                "nonfinite_published": st["nonfinite"],
                "nonfinite_examples": st["nonfinite_examples"],
                "bad_sent": sent,
                "bad_reference_sent": ref_bad_sent,
                "bad_sets_answered": st["bad_answered"],
                "unmatched_wrench": st["unmatched_wrench"],
                "effort_messages": st["effort"],
                "wrench_messages": st["wrench"],
                "diag_commands": commands,
                "diag_policy_publishes": policy,
                "diag_received": [int(inputs.get("arm1.received", -1)), int(inputs.get("arm2.received", -1))],
                "sent_messages": sent_msgs,
                "diag_rejected": rejected,
                "diag_reference_rejected": ref_rejected,
                "expected_rejected": expected,
                "rss_mb": list(zip(rss_t, rss)),
                "worker_rss_mb": rss_worker,
                "rss_growth_mb": float(rss_a[-1] - rss_a[0]),
                "rss_growth_mb_per_min": slope,
                "rss_growth_after_warmup_mb": float(rss_a[-1] - rss_a[sel][0]) if sel.any() else math.nan,
                "id_node_running_at_end": running,
                "id_node_exit": rc,
                "id_node_killed": idp.killed,
                "compute_us_p50": control.get("compute_us.p50"),
                "compute_us_p99": control.get("compute_us.p99"),
            }
        )
        warn = [line for line in idp.stderr().splitlines() if "ERROR" in line or "Traceback" in line]
        res["id_node_error_lines"] = warn[:10]
    status = run.status
    res["uptime_after"] = br.uptime_line()
    if "valid_sets" in res:
        report(res, a)
        if res["nonfinite_published"]:
            status = status or 3
        if res["answered_fraction"] < 0.5:  # a soak that answered nothing measured nothing
            top = max(res["diag_rejected"].items(), key=lambda kv: kv[1], default=("none", 0))
            print(
                f"soak_id_node: error: only {100 * res['answered_fraction']:.1f} % of the valid sets were "
                f"answered (id_node's largest refusal counter: {top[0]} = {top[1]})",
                file=sys.stderr,
            )
            status = status or 4
    br.write_json(a.json, res)
    br.cleanup(log_dir, a.keep_logs or status != 0)
    return status


def report(r: dict, a) -> None:
    lat = r["latency_ms"]
    print(
        f"\nid_node soak: {r['duration_s']:g} s at {r['rate_hz']:g} Hz, {100 * a.bad_fraction:g} % bad sets "
        f"(send window {r['send_window_s']:.1f} s)"
    )
    print(
        br.table(
            [
                "sets sent",
                "valid sets",
                "answered",
                "answered %",
                f"missed (> {a.deadline_ms:g} ms or none)",
                "missed %",
                "latency p50 ms",
                "p99 ms",
                "max ms",
                "non-finite published",
            ],
            [
                [
                    r["sets_sent"],
                    r["valid_sets"],
                    r["answered"],
                    100 * r["answered_fraction"],
                    r["missed_cycles"],
                    100 * r["missed_fraction"],
                    lat["p50"],
                    lat["p99"],
                    lat["max"],
                    r["nonfinite_published"],
                ]
            ],
        )
    )
    print(f"answered valid sets per {r['window_s']:g} s window: {r['answered_per_window']}")
    print(
        f"id_node took {100 * r['received_fraction']:.1f} % of the joint-state messages sent (the rest were "
        f"overwritten in its depth-10 reader queues); id_node CPU {r['id_node_cpu_pct']:.0f} %, "
        f"driver CPU {r['driver_cpu_pct']:.0f} %"
    )
    rss = r["rss_mb"]
    print(
        br.table(
            ["RSS start MB", "RSS end MB", "growth MB", "growth MB/min (fit)", "worker RSS end MB", "samples"],
            [[rss[0][1], rss[-1][1], r["rss_growth_mb"], r["rss_growth_mb_per_min"], r["worker_rss_mb"][-1], len(rss)]],
        )
    )
    print("RSS every %gs (MB): %s" % (a.rss_period, ", ".join(f"{m:.1f}" for _, m in rss)))
    rows = []
    keys = sorted(set(r["expected_rejected"]) | set(r["diag_rejected"]))
    for key in keys:
        kinds = [(k, v[1]) for k, v in EXPECTED_KEY.items() if v[0] == key]
        exp = r["expected_rejected"].get(key, 0)
        rows.append(
            [
                key,
                ", ".join(f"{k} {r['bad_sent'][k]}{' x' + str(m) if m > 1 else ''}" for k, m in kinds) or "–",
                exp,
                exp * r["received_fraction"],
                r["diag_rejected"].get(key, 0),
            ]
        )
    rows.append(
        [
            REF_KEY.replace("rejected.", "rejected.(ref) "),
            f"bad-quaternion reference {r['bad_reference_sent']}",
            r["bad_reference_sent"],
            r["bad_reference_sent"],
            r["diag_reference_rejected"].get(REF_KEY, 0),
        ]
    )
    print(
        br.table(
            ["/diagnostics counter", "bad inputs sent", "expected", "expected x taken fraction", "id_node counted"],
            rows,
        )
    )
    print(f"bad sets answered anyway (wrench with their stamp): {r['bad_sets_answered']}")
    print(
        f"messages: sent per arm {r['sent_messages']}, id_node received {r['diag_received']}; "
        f"effort_commands received {r['effort_messages']} = commands {r['diag_commands']} + policy (hold_last) "
        f"publishes {r['diag_policy_publishes']} "
        f"({'consistent' if all(e == r['diag_commands'] + r['diag_policy_publishes'] for e in r['effort_messages']) else 'MISMATCH'}); internal_wrench {r['wrench_messages']}; "
        f"id_node compute p50/p99 {r['compute_us_p50']}/{r['compute_us_p99']} µs"
    )
    print(
        f"id_node running at the end: {r['id_node_running_at_end']}, exit {r['id_node_exit']}, "
        f"killed {r['id_node_killed']}; error lines: {r['id_node_error_lines'] or 'none'}"
    )
    print(br.fingerprint_line(r.get("fingerprint", {})))
    print(f"before: {r['uptime_before']}\nafter:  {r['uptime_after']}")


if __name__ == "__main__":
    sys.exit(main())
