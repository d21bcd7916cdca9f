"""Shutdown soak (issue 11 item 7): start each node N times under load and stop it with SIGINT or SIGTERM.

    .venv/bin/python benchmarks/soak_shutdown.py [--repeats 20] [--burners 2]

Each round runs the installed closed loop (reference_node, id_node, lockstep plant_node,
recorder_node, each its own process) while ``--burners`` CPU-bound processes load the machine,
waits until commands flow (the recorder's bag grows), then stops the nodes in a shuffled order,
alternating SIGINT and SIGTERM. Counted per node: exits that are not 0, stderr with a
``Traceback`` or ``[FATAL]``, and processes that had to be SIGKILLed. The goal: 0 of each.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_ros import (  # noqa: E402
    Proc,
    acquire_domain,
    cleanup,
    executable,
    installed_config,
    setup_environment,
    table,
    uptime_line,
)

NODES = ("recorder_node", "reference_node", "id_node", "plant_node")
BURNER = "import time\nwhile True:\n    pass\n"


def one_round(k: int, log_dir: Path, rng: random.Random) -> dict[str, dict[str, object]]:
    paper = installed_config()
    bag = log_dir / f"bag_{k}"
    cmds = {
        "recorder_node": [executable("recorder_node"), "--ros-args", "-p", f"output:={bag}", "-p", f"config:={paper}"],
        "reference_node": [executable("reference_node"), "--ros-args", "-p", f"config:={paper}"],
        "id_node": [executable("id_node"), "--ros-args", "-p", f"config:={paper}"],
        "plant_node": [
            executable("plant_node"),
            "--ros-args",
            "-p",
            f"config:={paper}",
            "-p",
            "lockstep:=true",
            "-p",
            "wait_for_subscribers:=2",
        ],
    }
    procs = {name: Proc(f"{name}_{k}", cmds[name], log_dir) for name in NODES}
    mcap = bag / f"bag_{k}_0.mcap"
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and not (mcap.exists() and mcap.stat().st_size > 200_000):
        time.sleep(0.1)  # polling a file the recorder writes (the loop runs meanwhile)
    running = mcap.exists() and mcap.stat().st_size > 200_000
    order = list(NODES)
    rng.shuffle(order)
    out: dict[str, dict[str, object]] = {}
    for i, name in enumerate(order):
        p = procs[name]
        sig = signal.SIGINT if (k + i) % 2 == 0 else signal.SIGTERM
        if p.running():
            os.killpg(p.pid, sig)
        rc = p.wait_exit(15.0)
        killed = rc is None
        if killed:
            p.stop(5.0)
        err = p.stderr()
        out[name] = {
            "rc": rc,
            "killed": killed,
            "traceback": "Traceback" in err or "[FATAL]" in err,
            "signal": signal.Signals(sig).name,
            "loop_ran": running,
        }
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--burners", type=int, default=2, help="CPU-bound processes loading the machine")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--keep-logs", action="store_true")
    args = parser.parse_args()
    domain = acquire_domain()
    log_dir = setup_environment(domain)
    print(f"domain {domain}, logs in {log_dir}; {uptime_line()}", flush=True)
    burners = [subprocess.Popen([sys.executable, "-c", BURNER]) for _ in range(args.burners)]
    rng = random.Random(args.seed)
    results = {name: {"rounds": 0, "nonzero": 0, "traceback": 0, "killed": 0, "loop_ran": 0} for name in NODES}
    try:
        for k in range(args.repeats):
            r = one_round(k, log_dir, rng)
            for name, v in r.items():
                s = results[name]
                s["rounds"] += 1
                s["nonzero"] += int(v["rc"] not in (0, None) and not v["killed"])
                s["traceback"] += int(bool(v["traceback"]))
                s["killed"] += int(bool(v["killed"]))
                s["loop_ran"] += int(bool(v["loop_ran"]))
            bad = {n: v for n, v in r.items() if v["rc"] != 0 or v["traceback"] or v["killed"]}
            print(f"round {k + 1}/{args.repeats}: " + ("clean" if not bad else f"problems {bad}"), flush=True)
    finally:
        for b in burners:
            b.kill()
            b.wait()
        cleanup(log_dir, args.keep_logs or any(s["traceback"] or s["nonzero"] or s["killed"] for s in results.values()))
    print(
        table(
            ["node", "stops", "loop ran", "exit != 0", "traceback/FATAL", "SIGKILLed"],
            [[n, s["rounds"], s["loop_ran"], s["nonzero"], s["traceback"], s["killed"]] for n, s in results.items()],
        )
    )
    print(uptime_line())
    return 0 if not any(s["traceback"] or s["nonzero"] or s["killed"] for s in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
