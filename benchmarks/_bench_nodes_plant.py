"""bench_nodes.py's plant_node measurements: in lockstep against a controller in the benchmark's process (and the
same protocol against the bare stepper, no physics), and free-running as fast as it can (wall time from its own log
stamps, its core step time from /diagnostics). See bench_nodes.py's docstring, item 4.
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import _bench_ros as br


def parse_log_times(text: str, node: str = "plant_node") -> list[tuple[float, str]]:
    return [(float(m.group(1)), m.group(2)) for m in re.finditer(rf"\[(\d+\.\d+)\] \[{node}\]: (.*)", text)]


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


def plant_lockstep(
    node, executor, procs: br.Processes, exe: Path, config: Path, system, sim: float, dt: float, bare: str | None = None
) -> dict:
    """plant_node in lockstep answered by a controller in this process: per arm
    ``constant_torques - HOLD_KP (q - q0) - HOLD_KD dq`` from that state's JointState (q0 = the
    config's initial positions), which holds the team at rest, so the plant steps what a real
    run at rest steps (constant torques alone: the Pandas fall after ~1.5 s and every step then
    projects onto the loop closure, ~10 ms); with ``bare`` (an executor name) the same
    controller and protocol against ``_bench_helpers.py stepper`` (no physics, the config's arms
    and joint names) instead."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    final_ns = int(round(sim * 1e9))
    ARMS = tuple(arm.name for arm in system.arms)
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
        proc = procs.start(
            f"stepper_{bare}",
            br.helper_cmd(
                "stepper",
                "--steps",
                int(round(sim / dt)),
                "--dt-ns",
                int(round(dt * 1e9)),
                "--executor",
                bare,
                "--config",
                config,
            ),
        )
    else:
        proc = procs.start(
            "plant_lockstep",
            [
                exe,
                "--ros-args",
                "-p",
                f"config:={config}",
                "-p",
                "lockstep:=true",
                "-p",
                f"dt:={dt}",
                "-p",
                f"duration:={sim}",
            ],
        )
    try:
        br.wait_matched(executor, pubs, subs, procs=[proc], what="plant_node lockstep")
        st["ready"] = True
        timeout = 30.0 + 200.0 * sim
        if not br.spin_until(executor, lambda: st["final_seen"] or not proc.running(), timeout, step=0.05):
            raise br.BenchError(
                f"plant_node lockstep did not reach t = {sim} s within {timeout:g} s "
                f"({st['answers']} steps answered); {proc.describe()}"
            )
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
    mode = "lockstep + PD-hold controller" if bare is None else f"bare stepper ({bare}), no physics, same protocol"
    return {
        "mode": mode,
        "sim_s": steps * dt,
        "wall_s": wall,
        "rtf": steps * dt / wall,
        "steps": steps,
        "wall_per_step_ms": 1e3 * wall / max(steps, 1),
        "core_step_ms": _diag_step_ms(diag.get("all", []), True)[0],
        "exit_code": rc,
        "diverged": "simulation stopped" in proc.stderr(),
    }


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
    proc = procs.start(
        "plant_free",
        [
            exe,
            "--ros-args",
            "-p",
            f"config:={config}",
            "-p",
            "lockstep:=false",
            "-p",
            "rate_factor:=0.0",
            "-p",
            f"dt:={dt}",
            "-p",
            f"duration:={sim}",
        ],
    )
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
    return {
        "mode": "free-running, rate_factor 0, no subscribers",
        "sim_s": steps * dt,
        "wall_s": wall,
        "rtf": steps * dt / wall,
        "steps": steps,
        "wall_per_step_ms": 1e3 * wall / max(steps, 1),
        "core_step_ms": core_ms,
        "core_step_steps_covered": covered,
        "diag_windows": diag,
        "exit_code": rc,
        "diverged": "simulation stopped" in proc.stderr(),
    }
