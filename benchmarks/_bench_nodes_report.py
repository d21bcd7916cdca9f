"""The tables bench_nodes.py prints (latency beside the echo baseline, rates, per-method control times, plant_node),
Markdown pipe tables that paste into benchmarks/README.md.
"""

from __future__ import annotations

import math

import _bench_ros as br
from _bench_nodes_plant import HOLD_KD, HOLD_KP


def _ratio(x: float, base: float) -> float:
    return x / base if base and math.isfinite(base) and math.isfinite(x) else math.nan


def report(res: dict, a, targets: tuple[str, ...], distribution: dict[str, str], id_targets: tuple[str, ...]) -> None:
    """Print the tables of a run of bench_nodes.py (``targets`` in order; ``distribution`` of each id_node target)."""

    def _label(t: str) -> str:
        return f"{t} ({distribution[t]})" if t in id_targets and not t.endswith(distribution[t]) else t

    print()
    sysinfo = res.get("system", {})
    print(
        f"system {sysinfo.get('name')} ({res.get('config')}): {len(sysinfo.get('arms', {}))} arms "
        f"{', '.join(sysinfo.get('arms', {}))}, {sysinfo.get('dof')} joints; one JointState per arm "
        f"({', '.join(str(len(j)) for j in sysinfo.get('arms', {}).values())} joints), one Float64MultiArray per arm"
    )
    ids = [t for t in targets if t in id_targets]
    if "latency_us" in res:
        ls = res["latency_us"]
        echo = ls["echo_st"]
        print(
            f"latency, one set in flight, publish of the last arm's JointState -> every effort_commands received "
            f"(middleware reception stamps; µs; {a.blocks} interleaved blocks of {a.block_seconds:g} s per target; "
            f"compute/step µs = the id_node's own /diagnostics over its last sets)"
        )
        rows = []
        for t in targets:
            s = ls[t]
            d = s.get("diag", {})
            rows.append(
                [
                    _label(t),
                    s["n"],
                    s["lost"],
                    s["over_5ms"],
                    s["p50"],
                    s["p99"],
                    s["max"],
                    s["cpu_ms_per_set"],
                    d.get("compute_us.p50", math.nan),
                    d.get("compute_us.p99", math.nan),
                    d.get("step_us.p50", math.nan),
                    d.get("step_us.p99", math.nan),
                    echo["p50"],
                    _ratio(s["p50"], echo["p50"]),
                    echo["p99"],
                    _ratio(s["p99"], echo["p99"]),
                ]
            )
        print(
            br.table(
                [
                    "target",
                    "sets",
                    "lost (> 1 s)",
                    "> 5 ms",
                    "p50 µs",
                    "p99 µs",
                    "max µs",
                    "CPU ms/set",
                    "compute p50 µs",
                    "compute p99 µs",
                    "step p50 µs",
                    "step p99 µs",
                    "echo_st p50 µs",
                    "p50 / echo_st",
                    "echo_st p99 µs",
                    "p99 / echo_st",
                ],
                rows,
            )
        )
        print(
            "to the driver's callback instead (adds this process's executor): "
            + ", ".join(
                f"{t} p50 {ls[t]['to_driver_callback_us']['p50']:.0f} / p99 {ls[t]['to_driver_callback_us']['p99']:.0f} µs"
                for t in targets
            )
            + "\n"
        )
    if "rate" in res:
        print(
            f"open-loop rate, {a.rate_seconds:g} s per rate and target (answered = min over arms of effort_commands; "
            "compute µs = the id_node's /diagnostics over its last sets of the run)"
        )
        echo_frac = {r["rate_hz"]: r["fraction"] for r in res["rate"] if r["target"] == "echo_st"}
        rows = [
            [
                _label(r["target"]),
                r["rate_hz"],
                r["sent"],
                r["send_rate_hz"],
                r["answered"],
                100 * r["fraction"],
                100 * echo_frac.get(r["rate_hz"], math.nan),
                r["answer_rate_hz"],
                r["target_cpu_pct"],
                r["target_cpu_ms_per_answer"],
                r.get("diag", {}).get("compute_us.p50", math.nan),
                r.get("diag", {}).get("compute_us.p99", math.nan),
                r["driver_cpu_pct"],
                r["driver_behind_max_ms"],
            ]
            for r in res["rate"]
        ]
        print(
            br.table(
                [
                    "target",
                    "rate Hz",
                    "sets sent",
                    "sent/s",
                    "answered",
                    "answered %",
                    "echo_st answered %",
                    "answers/s",
                    "target CPU %",
                    "target CPU ms/answer",
                    "compute p50 µs",
                    "compute p99 µs",
                    "driver CPU %",
                    "driver late max ms",
                ],
                rows,
            )
        )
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
            rows.append(
                [
                    _label(t),
                    distribution[t],
                    f"{r1k['answered']}/{r1k['sent']} ({100 * r1k['fraction']:.2f} %)" if r1k else "not run",
                    "met" if frac_ok else ("NOT met" if r1k else "–"),
                    p99,
                    echo.get("p99", math.nan),
                    ratio,
                    "met" if ratio <= a.p99_goal else ("NOT met" if math.isfinite(ratio) else "–"),
                ]
            )
        print(f"goals: every set answered at 1000 Hz; latency p99 <= {a.p99_goal:g}x echo_st's p99 (same run)")
        print(
            br.table(
                [
                    "target",
                    "distribution",
                    "answered at 1 kHz",
                    "100 % goal",
                    "p99 µs",
                    "echo_st p99 µs",
                    "p99 / echo_st",
                    f"<= {a.p99_goal:g}x goal",
                ],
                rows,
            )
            + "\n"
        )
    if res.get("restarts"):
        print("fresh processes per round, open loop (answered % / target CPU %)")
        rates = sorted({r["rate_hz"] for r in res["restarts"]})
        rows = []
        for rnd in sorted({r["round"] for r in res["restarts"]}):
            for t in targets:
                cells = [
                    f"{100 * r['fraction']:.0f} % / {r['target_cpu_pct']:.0f} %"
                    for rate in rates
                    for r in res["restarts"]
                    if r["round"] == rnd and r["target"] == t and r["rate_hz"] == rate
                ]
                rows.append([rnd, t, *cells])
        print(br.table(["round", "target", *[f"{x:g} Hz" for x in rates]], rows) + "\n")
    if "plant" in res:
        print(
            f"plant_node real-time factor, {a.plant_sim:g} s sim at dt {a.dt:g} s (the lockstep controller, in this "
            f"process, sends constant_torques - {HOLD_KP:g} (q - q0) - {HOLD_KD:g} dq per arm; free-running gets no "
            "commands: zeros held)"
        )
        rows = [
            [
                p["mode"],
                p["steps"],
                p["sim_s"],
                p["wall_s"],
                p["rtf"],
                p["wall_per_step_ms"],
                p["core_step_ms"],
                p["exit_code"],
            ]
            for p in res["plant"]
        ]
        print(
            br.table(
                [
                    "mode",
                    "steps",
                    "sim s",
                    "wall s",
                    "sim/wall",
                    "wall ms/step",
                    "Integrator.step ms/step (diag)",
                    "exit",
                ],
                rows,
            )
        )
        free = [p for p in res["plant"] if p["mode"].startswith("free-running")]
        lock = [p for p in res["plant"] if p["mode"].startswith("lockstep")]
        bare = [p for p in res["plant"] if p["mode"].startswith("bare stepper")]
        if free:
            f = free[0]
            print(
                f"goal free-running >= {a.free_goal:g}x real time (as fast as it can, no subscribers): "
                f"{'met' if f['rtf'] >= a.free_goal else 'NOT met'} ({f['rtf']:.2f}x: {f['wall_per_step_ms']:.3f} ms "
                f"wall per {1e3 * a.dt:g} ms step"
                + (
                    f", {f['core_step_ms']:.3f} ms in Integrator.step (its /diagnostics, "
                    f"{f.get('core_step_steps_covered', 0)} steps)"
                    if math.isfinite(f["core_step_ms"])
                    else ""
                )
                + f"{'; DIVERGED' if f.get('diverged') else ''})"
            )
        if lock and bare:
            import statistics

            lk = statistics.median(p["rtf"] for p in lock)
            bk = statistics.median(p["rtf"] for p in bare)
            ratio = lk / bk
            pairs = [f"{x['rtf'] / y['rtf']:.2f}" for x, y in zip(lock, bare)]
            many = len(lock) > 1
            print(
                f"goal lockstep = the bare stepper: {'met' if ratio >= 0.9 else 'NOT met'} (>= 0.9): "
                f"{'median ' if many else ''}{lk:.3f}x real time ({1e3 * a.dt / lk:.3f} ms/step) = {ratio:.2f} of the "
                f"bare stepper's {'median ' if many else ''}{bk:.3f}x ({1e3 * a.dt / bk:.3f} ms/step)"
                + (f"; ratio per alternated pair {', '.join(pairs)}" if many else "")
            )
        print()
    if res.get("stop_problems"):
        print("stop problems:", "; ".join(res["stop_problems"]))
    print(br.fingerprint_line(res.get("fingerprint", {})))
    if res.get("install_changed_during_run"):
        print(
            "WARNING: the installed package changed during this run (now: "
            f"{br.fingerprint_line(res.get('fingerprint_end', {}))}): re-run"
        )
    mc = res.get("machine_cpu", {})
    print(
        f"load average (1/5/15 min) at start {res.get('loadavg_start')}, at end {res.get('loadavg_end')}; "
        f"run {res.get('run_seconds', math.nan):.0f} s; machine CPU over the run: busy "
        f"{mc.get('busy_pct', math.nan):.0f} %, stolen by the hypervisor {mc.get('steal_pct', math.nan):.1f} %"
    )
    print(f"before: {res.get('uptime_before')}\nafter:  {res.get('uptime_after')}")
