"""bench_nodes.py's driver (also bench_capacity_load.py's): this process's node publishing the joint-state sets
to every target and timing their answers (ping-pong latency, open-loop rate), the targets' own control timing
(their /diagnostics), and the wait for an id_node to accept the reference.
"""

from __future__ import annotations

import math
import time

import _bench_ros as br


class Driver:
    """This process's node: joint-state publishers and effort subscriptions for every target."""

    def __init__(
        self,
        node,
        executor,
        system,
        q,
        dqs,
        targets: tuple[str, ...],
        prefix: dict[str, str],
        distribution: dict[str, str] | None = None,
    ) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.node, self.executor = node, executor
        self.arms = ARMS = tuple(arm.name for arm in system.arms)
        self.distribution = distribution or {}
        TARGETS, PREFIX = targets, prefix
        r = len(ARMS)
        self.pubs = {
            t: [node.create_publisher(JointState, f"{PREFIX[t]}/{a}/joint_states", br.qos(100)) for a in ARMS]
            for t in TARGETS
        }
        self.count = {t: [0] * r for t in TARGETS}
        self.t_recv = {t: [0.0] * r for t in TARGETS}
        self.t_recv_ns = {t: [0] * r for t in TARGETS}  # middleware reception stamps, system clock
        self.nonfinite = 0
        self.subs = {
            t: [
                br.batched_subscription(
                    node,
                    Float64MultiArray,
                    f"{PREFIX[t]}/{a}/effort_commands",
                    self._cb(t, i),
                    br.qos(1000),
                    with_info=True,
                )
                for i, a in enumerate(ARMS)
            ]
            for t in TARGETS
        }
        slices = system.arm_slices
        names = [list(arm.joint_names) for arm in system.arms]
        qs = [q[sl].tolist() for sl in slices]
        self.msgs = []  # per velocity sample: one JointState per arm (its joints), positions fixed
        for dq in dqs:
            self.msgs.append(
                [JointState(name=names[k], position=qs[k], velocity=dq[slices[k]].tolist()) for k in range(len(names))]
            )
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
        return {
            "target": target,
            "distribution": self.distribution.get(target, ""),
            "rate_hz": rate,
            "sent": n,
            "send_rate_hz": n / (t_sent - t_start),
            "answered": answered,
            "fraction": answered / n,
            "answer_rate_hz": answered / span if answered else 0.0,
            "driver_behind_max_ms": 1e3 * behind_max,
            "target_cpu_pct": 100 * (cpu1[0] - cpu0[0]) / (t_sent - t_start + grace),
            "target_cpu_ms_per_answer": 1e3 * (cpu1[0] - cpu0[0]) / answered if answered else math.nan,
            "driver_cpu_pct": 100 * (cpu1[1] - cpu0[1]) / (t_sent - t_start + grace),
        }

    def drain(self, seconds: float = 0.2) -> None:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            self.executor.spin_once(timeout_sec=0.01)


class ControlDiagnostics:
    """The latest ``id_node: control`` status of every id target (its /diagnostics), with the
    time it was received; :meth:`after` waits for one published after a given moment."""

    KEYS = (
        "compute_us.p50",
        "compute_us.p99",
        "compute_us.max",
        "step_us.p50",
        "step_us.p99",
        "timing_window",
        "commands",
        "distribution",
        "executor",
    )

    def __init__(self, node, executor, targets, prefix: dict[str, str]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        PREFIX = prefix
        self.node, self.executor = node, executor
        self.latest: dict[str, tuple[float, dict]] = {}
        self.subs = [
            node.create_subscription(DiagnosticArray, f"{PREFIX[t]}/diagnostics", self._cb(t), br.qos(50))
            for t in targets
        ]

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
            raise br.BenchError(
                f"id_node did not accept the reference trajectory within {timeout:g} s "
                f"(last reference status {seen}); {proc.describe()}"
            )
    finally:
        node.destroy_subscription(sub)
    return dict(seen)
