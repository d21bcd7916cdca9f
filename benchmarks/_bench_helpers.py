"""The helper processes the ROS benchmarks start (``_bench_ros.helper_cmd``); run with the venv's python,
every mode prints one JSON line ``{"ready": ...}`` when its graph is matched:

    _bench_helpers.py echo --prefix /echo_st --executor single|multi|events [--config FILE]
        bare rclpy echo node (SingleThreadedExecutor, MultiThreadedExecutor(num_threads=2), or
        rclpy.experimental.EventsExecutor spun in bounded waits as id_node does,
        :func:`coop_dynamics.nodes.rclpy_compat.spin_in_bounded_waits`): subscribes
        ``<prefix>/<arm>/joint_states`` of every arm and, each time every arm has delivered a fresh
        message, publishes one ``std_msgs/Float64MultiArray`` on every ``<prefix>/<arm>/effort_commands``
        (the message pattern of id_node, no computation). Arms and efforts per arm from the system
        ``--config`` (as id_node), else ``--arms`` / ``--dof`` (default arm1,arm2 x 3).
    _bench_helpers.py stepper --steps 1000 --dt-ns 1000000 [--config FILE]
        bare lockstep "plant" (no physics, plant_node's protocol and message sizes; see
        :func:`_stepper_main`).
    _bench_helpers.py publish --rate 1000 --duration 10
        publishes every control topic of the paper's system at ``rate`` Hz (reliable, depth
        ``--depth``) once every topic has a matched subscription, then waits until everything
        is acknowledged and prints ``{"published": {topic: n}, ...}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Sequence

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _bench_ros import BenchError, arm_layout, qos, wait_matched  # noqa: E402


def _layout_from_args(config: str | None, arms: str, dof: str) -> list[tuple[str, list[str]]]:
    """The helpers' arm layout: from ``--config`` (the System), else ``--arms``/``--dof``
    (one number for every arm, or one per arm), joints named ``<arm>_joint<i>``."""
    if config:
        from coop_dynamics.model.config import load_system

        return arm_layout(load_system(config))
    names = [x for x in arms.split(",") if x]
    dofs = [int(x) for x in str(dof).split(",") if x]
    if len(dofs) == 1:
        dofs *= len(names)
    if len(dofs) != len(names):
        raise SystemExit(f"--dof {dof!r}: one number, or one per arm of --arms {arms!r}")
    return [(a, [f"{a}_joint{i}" for i in range(1, n + 1)]) for a, n in zip(names, dofs)]


def _echo_main(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="_bench_helpers.py echo")
    p.add_argument("--prefix", default="/echo")
    p.add_argument("--config", default=None, help="system YAML: arms and efforts per arm as id_node has them")
    p.add_argument("--arms", default="arm1,arm2")
    p.add_argument("--dof", default="3", help="efforts per arm: one number, or one per arm")
    p.add_argument("--executor", choices=("single", "multi", "events"), default="single")
    a = p.parse_args(argv)
    layout = _layout_from_args(a.config, a.arms, a.dof)
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node(f"bench_echo_{a.executor}")
    arms = [arm for arm, _ in layout]
    pubs = [node.create_publisher(Float64MultiArray, f"{a.prefix}/{arm}/effort_commands", qos(10)) for arm in arms]
    out = [Float64MultiArray(data=[0.0] * len(joints)) for _, joints in layout]
    fresh = [False] * len(arms)

    def callback(k: int):
        def cb(msg: JointState) -> None:
            fresh[k] = True
            if all(fresh):
                for i, (pub, m) in enumerate(zip(pubs, out)):
                    fresh[i] = False
                    pub.publish(m)

        return cb

    for k, arm in enumerate(arms):
        node.create_subscription(JointState, f"{a.prefix}/{arm}/joint_states", callback(k), qos(10))
    if a.executor == "events":  # rclpy's experimental C++ events executor (rclpy >= 7.1)
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
    else:
        executor = MultiThreadedExecutor(num_threads=2) if a.executor == "multi" else SingleThreadedExecutor()
    executor.add_node(node)
    print(json.dumps({"ready": node.get_name()}), flush=True)
    try:
        if a.executor == "events":  # bounded waits: its spin() busy-loops in rclpy 7.1.6
            from coop_dynamics.nodes.rclpy_compat import Kick, spin_in_bounded_waits

            spin_in_bounded_waits(executor, "events", Kick())
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _stepper_main(argv: Sequence[str]) -> int:
    """A bare lockstep "plant": what plant_node's lockstep protocol costs in rclpy, without physics.

    Publishes state k (one JointState per arm with position, velocity and effort of every joint
    of the arm, an Odometry, a Clock, stamped k * dt, messages built once) and publishes state
    k + 1 as soon as every arm's effort command arrived; stops after state ``--steps``. State 0
    is published again every 0.2 s until the first command. Arms and joint names from the
    system ``--config`` (plant_node's message sizes), else ``--arms``/``--dof``. Like
    plant_node, a topic without subscribers is not published (``--publish-all`` publishes it
    anyway, as this helper did before), and the state publishers have its QoS (reliable,
    keep-last ``--depth`` 1000; the command subscriptions reliable, keep-last 10).
    """
    p = argparse.ArgumentParser(prog="_bench_helpers.py stepper")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--dt-ns", type=int, default=1_000_000)
    p.add_argument("--executor", choices=("single", "events"), default="events")
    p.add_argument("--config", default=None, help="system YAML: arms and joint names as plant_node has them")
    p.add_argument("--arms", default="arm1,arm2")
    p.add_argument("--dof", default="3", help="joints per arm: one number, or one per arm")
    p.add_argument("--publish-all", action="store_true", help="also publish topics nobody subscribes to")
    p.add_argument(
        "--depth",
        type=int,
        default=1000,
        help="history depth of the state publishers (plant_node's PUBLISH_QOS: reliable, keep-last 1000)",
    )
    a = p.parse_args(argv)
    layout = _layout_from_args(a.config, a.arms, a.dof)
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("bench_stepper")
    arms = [arm for arm, _ in layout]
    js_pubs = [node.create_publisher(JointState, f"/{arm}/joint_states", qos(a.depth)) for arm in arms]
    odom_pub = node.create_publisher(Odometry, "/object/state", qos(a.depth))
    clock_pub = node.create_publisher(Clock, "/clock", qos(a.depth))
    js = [JointState(name=list(joints)) for _, joints in layout]
    odom, clock = Odometry(), Clock()
    odom.header.frame_id, odom.child_frame_id = "world", "object"
    tails = [[0.2] * (len(joints) - 1) for _, joints in layout]
    # subscription counts read from the rcl handles, as plant_node does
    counts = [pub.handle.get_subscription_count for pub in (*js_pubs, odom_pub, clock_pub)]
    if a.publish_all:
        counts = [lambda: 1] * len(counts)
    state = {"k": 0, "fresh": [False] * len(arms), "started": False, "done": False}

    def publish() -> None:
        sec, nsec = divmod(state["k"] * a.dt_ns, 1_000_000_000)
        for i, (pub, m) in enumerate(zip(js_pubs, js)):
            if counts[i]():
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                m.position = m.velocity = m.effort = [0.1 * state["k"], *tails[i]]
                pub.publish(m)
        if counts[-2]():
            odom.header.stamp.sec, odom.header.stamp.nanosec = sec, nsec
            odom_pub.publish(odom)
        if counts[-1]():
            clock.clock.sec, clock.clock.nanosec = sec, nsec
            clock_pub.publish(clock)

    def command(i: int):
        def cb(msg: Float64MultiArray) -> None:
            state["started"] = True
            state["fresh"][i] = True
            if all(state["fresh"]) and not state["done"]:
                state["fresh"] = [False] * len(arms)
                state["k"] += 1
                publish()
                if state["k"] >= a.steps:
                    state["done"] = True

        return cb

    for i, arm in enumerate(arms):
        node.create_subscription(Float64MultiArray, f"/{arm}/effort_commands", command(i), qos(10))
    node.create_timer(0.2, lambda: None if state["started"] else publish())
    if a.executor == "events":
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    print(json.dumps({"ready": node.get_name()}), flush=True)
    try:
        publish()
        while not state["done"]:
            executor.spin_once(timeout_sec=0.1)
        for pub in (*js_pubs, odom_pub, clock_pub):  # the last state reaches the controller
            from rclpy.duration import Duration

            pub.wait_for_all_acked(Duration(seconds=2.0))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            executor.shutdown()
        except Exception:  # noqa: BLE001
            pass
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


CONTROL_TOPICS = (
    "/arm1/joint_states",
    "/arm2/joint_states",
    "/arm1/effort_commands",
    "/arm2/effort_commands",
    "/object/internal_wrench",
    "/object/state",
    "/clock",
)


def _publish_main(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="_bench_helpers.py publish")
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--depth", type=int, default=1000)
    p.add_argument("--match-timeout", type=float, default=30.0)
    a = p.parse_args(argv)
    import numpy as np
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    types = {
        "/arm1/joint_states": JointState,
        "/arm2/joint_states": JointState,
        "/arm1/effort_commands": Float64MultiArray,
        "/arm2/effort_commands": Float64MultiArray,
        "/object/internal_wrench": WrenchStamped,
        "/object/state": Odometry,
        "/clock": Clock,
    }
    pubs = {t: node.create_publisher(types[t], t, qos(a.depth)) for t in CONTROL_TOPICS}
    counts = {t: 0 for t in CONTROL_TOPICS}
    try:
        wait_matched(executor, pubs.values(), timeout=a.match_timeout, what="publisher")
        print(json.dumps({"ready": sorted(pubs)}), flush=True)
        rng = np.random.default_rng(0)
        js = {arm: JointState(name=[f"{arm}_joint{i}" for i in (1, 2, 3)]) for arm in ("arm1", "arm2")}
        n = int(round(a.rate * a.duration))
        period = 1.0 / a.rate
        t0 = time.perf_counter()
        late = 0
        for k in range(n):
            target = t0 + k * period
            now = time.perf_counter()
            if target > now:
                time.sleep(target - now)
            elif now - target > 0.005:
                late += 1
            sec, nsec = divmod(k * 1_000_000, 1_000_000_000)  # stamp = k ms
            v = rng.standard_normal(6).tolist()
            for arm, m in js.items():
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                m.position, m.velocity, m.effort = v[:3], v[3:], v[:3]
                pubs[f"/{arm}/joint_states"].publish(m)
                counts[f"/{arm}/joint_states"] += 1
            for arm in ("arm1", "arm2"):
                pubs[f"/{arm}/effort_commands"].publish(Float64MultiArray(data=v[:3]))
                counts[f"/{arm}/effort_commands"] += 1
            w = WrenchStamped()
            w.header.stamp.sec, w.header.stamp.nanosec = sec, nsec
            w.header.frame_id = "world"
            w.wrench.force.x, w.wrench.force.y, w.wrench.torque.z = v[:3]
            pubs["/object/internal_wrench"].publish(w)
            counts["/object/internal_wrench"] += 1
            o = Odometry()
            o.header.stamp.sec, o.header.stamp.nanosec = sec, nsec
            o.header.frame_id, o.child_frame_id = "world", "object"
            o.pose.pose.position.x, o.pose.pose.orientation.w = v[0], 1.0
            pubs["/object/state"].publish(o)
            counts["/object/state"] += 1
            c = Clock()
            c.clock.sec, c.clock.nanosec = sec, nsec
            pubs["/clock"].publish(c)
            counts["/clock"] += 1
        wall = time.perf_counter() - t0
        acked = all(pub.wait_for_all_acked(Duration(seconds=10.0)) for pub in pubs.values())
        print(
            json.dumps(
                {
                    "published": counts,
                    "wall_s": wall,
                    "late_ticks": late,
                    "all_acked": acked,
                    "achieved_rate_hz": n / wall if wall > 0 else 0.0,
                }
            ),
            flush=True,
        )
        return 0
    except BenchError as exc:
        print(json.dumps({"error": str(exc), "published": counts}), flush=True)
        return 1
    except KeyboardInterrupt:
        print(json.dumps({"error": "interrupted", "published": counts}), flush=True)
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    modes = {"echo": _echo_main, "publish": _publish_main, "stepper": _stepper_main}
    if len(sys.argv) < 2 or sys.argv[1] not in modes:
        print(f"usage: {sys.argv[0]} {{{','.join(modes)}}} [options]", file=sys.stderr)
        sys.exit(2)
    sys.exit(modes[sys.argv[1]](sys.argv[2:]))
