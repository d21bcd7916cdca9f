"""Issue 24 item 6: is a best-effort (sensor-data) joint-state subscription safe as id_node's default?

    .venv/bin/python benchmarks/bench_joint_state_qos.py [--seconds 20] [--rate 1000] [--arms 2] [--load 0]

Matching facts (one process, the graph's own answers): a best-effort subscription matches a reliable and a
best-effort publisher; a reliable subscription matches the reliable publisher only (the best-effort pair is
incompatible, rclpy's incompatible-QoS event fires). Loss: a publisher PROCESS sends ``--arms`` JointState
topics, reliable, at ``--rate`` Hz for ``--seconds`` (the sequence number in the header's frame_id); a
best-effort and a reliable subscriber PROCESS (one subscription per topic, depth 1000, each callback taking what
its queue holds, as id_node's) count what arrives and what is missing. ``--load N``: N busy
processes beside them (the machine has 2 cores). One JSON line per run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def _qos(reliable: bool, depth: int = 1000):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        durability=DurabilityPolicy.VOLATILE,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
    )


def matching() -> dict:
    """Which subscription matches which publisher (one process, waits for the graph up to 5 s)."""
    import rclpy
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("qos_matching")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    incompatible: list[str] = []
    out = {}
    for pub_rel in (True, False):
        for sub_rel in (True, False):
            topic = f"m_{int(pub_rel)}_{int(sub_rel)}"
            pub = node.create_publisher(JointState, topic, _qos(pub_rel, 10))
            cbs = SubscriptionEventCallbacks(incompatible_qos=lambda e, t=topic: incompatible.append(t))
            sub = node.create_subscription(JointState, topic, lambda m: None, _qos(sub_rel, 10), event_callbacks=cbs)
            end = time.monotonic() + 5.0
            while time.monotonic() < end and pub.get_subscription_count() == 0 and topic not in incompatible:
                ex.spin_once(timeout_sec=0.05)
            key = f"{'reliable' if pub_rel else 'best_effort'} publisher, {'reliable' if sub_rel else 'best_effort'} subscription"
            out[key] = {"matched": pub.get_subscription_count() == 1, "incompatible_event": topic in incompatible}
            node.destroy_subscription(sub)
            node.destroy_publisher(pub)
    node.destroy_node()
    rclpy.shutdown()
    return out


def publisher(args: argparse.Namespace) -> int:
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("qos_pub")
    pubs = [node.create_publisher(JointState, f"arm{k}/joint_states", _qos(True)) for k in range(args.arms)]
    end = time.monotonic() + 20.0
    while time.monotonic() < end and not all(p.get_subscription_count() >= 2 for p in pubs):
        time.sleep(0.01)
    time.sleep(3.0)  # the subscriber's side of the matching can come later (a late joiner: up to ~2.6 s)
    msg = JointState()
    msg.name = [f"j{i}" for i in range(7)]
    msg.position = [0.0] * 7
    msg.velocity = [0.0] * 7
    period = 1.0 / args.rate
    n = int(args.seconds * args.rate)
    t0 = time.monotonic()
    for i in range(n):
        msg.header.frame_id = str(i)
        for p in pubs:
            p.publish(msg)
        delay = t0 + (i + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    time.sleep(2.0)  # let the reliable repairs finish
    print(json.dumps({"sent": n, "send_s": time.monotonic() - t0 - 2.0}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _seq(raw: bytes) -> int:
    """The sequence number in a serialized JointState's header.frame_id (CDR: 4 bytes of encapsulation, the
    stamp's 8, the string's length, its characters and a NUL)."""
    n = int.from_bytes(raw[12:16], "little")
    return int(raw[16 : 16 + n - 1])


def subscriber(args: argparse.Namespace) -> int:
    """One subscription per arm, best effort or reliable (``--reliable``); each callback also takes what its queue
    holds (as id_node's drain does), so the executor's per-callback cost does not decide what is lost."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("qos_sub")
    kind = "reliable" if args.reliable else "best_effort"
    seen: dict[str, set[int]] = {}
    subs: dict[str, object] = {}

    def callback_for(key: str):
        got = seen[key]

        def callback(raw: bytes) -> None:
            got.add(_seq(raw))
            sub = subs[key]
            while True:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    return
                got.add(_seq(taken[0]))

        return callback

    for k in range(args.arms):
        key = f"arm{k}.{kind}"
        seen[key] = set()
        subs[key] = node.create_subscription(
            JointState, f"arm{k}/joint_states", callback_for(key), _qos(args.reliable), raw=True
        )
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    n = int(args.seconds * args.rate)
    end = time.monotonic() + args.seconds + 60.0
    last_change, last_total = time.monotonic(), -1
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
        total = sum(len(s) for s in seen.values())
        if total != last_total:
            last_change, last_total = time.monotonic(), total
        elif total > 0 and time.monotonic() - last_change > 5.0:
            break
    print(
        json.dumps(
            {key: {"received": len(s), "missing": n - len(s), "first": min(s, default=-1)} for key, s in seen.items()}
        ),
        flush=True,
    )
    node.destroy_node()
    rclpy.shutdown()
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--arms", type=int, default=2)
    p.add_argument("--load", type=int, default=0, help="busy processes beside the pair")
    p.add_argument("--role", choices=("publisher", "subscriber"), help=argparse.SUPPRESS)
    p.add_argument("--reliable", type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.role == "publisher":
        return publisher(args)
    if args.role == "subscriber":
        return subscriber(args)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "97")
    result: dict = {"matching": matching()}
    common = [
        sys.executable,
        __file__,
        "--seconds",
        str(args.seconds),
        "--rate",
        str(args.rate),
        "--arms",
        str(args.arms),
    ]
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    try:
        subs = [
            subprocess.Popen(common + ["--role", "subscriber", "--reliable", str(r)], stdout=subprocess.PIPE, text=True)
            for r in (0, 1)
        ]
        pub = subprocess.Popen(common + ["--role", "publisher"], stdout=subprocess.PIPE, text=True)
        pub_out, _ = pub.communicate(timeout=args.seconds + 90)
        sub_out = {}
        for sub in subs:
            sub_out.update(json.loads(sub.communicate(timeout=args.seconds + 90)[0].strip().splitlines()[-1]))
    finally:
        for proc in load:
            proc.kill()
            proc.wait()
    result.update(
        {
            "rate_hz": args.rate,
            "seconds": args.seconds,
            "arms": args.arms,
            "load": args.load,
            "publisher": json.loads(pub_out.strip().splitlines()[-1]),
            "subscribers": sub_out,
        }
    )
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
