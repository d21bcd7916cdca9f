"""Recorder benchmark (issue 4, "nothing lost"): the installed recorder_node under 1 kHz on
every control topic.

Run:

    .venv/bin/python benchmarks/bench_recorder.py [--duration 60] [--rate 1000] [--domain 88] [--json out.json]

Starts the INSTALLED ``recorder_node`` (``-p output:=<tmp>/bag -p config:=<installed paper.yaml>``,
its default topic list) and a publisher process (``_bench_helpers.py publish``) that creates
reliable publishers (depth ``--depth``) on the seven control topics (/arm1|2/joint_states,
/arm1|2/effort_commands, /object/internal_wrench, /object/state, /clock), waits until every
one has a matched subscription (the recorder subscribes once it discovers a publisher), sends
``rate`` x ``duration`` messages on each at ``rate`` Hz, waits until all are acknowledged and
reports its counts. Then the recorder gets SIGINT, and the bag is counted with
``coop_dynamics.io.bag_reader.bag_info``. Reports per topic and total loss, the recorder's CPU %
(utime + stime from /proc over the publishing window) and RSS, and the bag size.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import _bench_ros as br  # noqa: E402


def dir_size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of publishing (default 60)")
    ap.add_argument("--rate", type=float, default=1000.0, help="Hz per topic")
    ap.add_argument("--depth", type=int, default=1000, help="publisher history depth")
    ap.add_argument("--domain", type=int, default=None)
    ap.add_argument("--keep-bag", help="move the bag folder here at the end")
    ap.add_argument("--keep-logs", action="store_true", help="keep the processes' logs (removed after a clean run)")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    try:
        rec_exe = br.executable("recorder_node")
        config = br.installed_config()
        domain = br.acquire_domain(a.domain)
    except br.BenchError as exc:
        print(f"bench_recorder: error: {exc}", file=sys.stderr)
        return 2
    log_dir = br.setup_environment(domain)
    br.exit_on_sigterm()
    sys.path.insert(0, str(br.ROOT))
    from coop_dynamics.io.bag_reader import bag_info, read_messages

    bag = log_dir / "bag"
    res = br.run_record(domain, log_dir, duration_s=a.duration, rate_hz=a.rate)
    status = 0
    with br.Processes(log_dir) as procs:
        try:
            rec = procs.start(
                "recorder_node", [rec_exe, "--ros-args", "-p", f"output:={bag}", "-p", f"config:={config}"]
            )
            deadline = time.monotonic() + 30
            while "recording into" not in rec.stderr():
                if not rec.running() or time.monotonic() > deadline:
                    raise br.BenchError(f"recorder_node did not start: {rec.describe()}")
                time.sleep(0.05)
            pub = procs.start(
                "publisher", br.helper_cmd("publish", "--rate", a.rate, "--duration", a.duration, "--depth", a.depth)
            )
            br.wait_ready(pub, timeout=40.0)
            t0 = time.monotonic()
            cpu0 = br.cpu_seconds(rec.pid)
            rss = [br.rss_mb(rec.pid)]
            print(f"publisher matched; publishing {a.duration:g} s at {a.rate:g} Hz on 7 topics", flush=True)
            while pub.running():
                if not rec.running():
                    raise br.BenchError(f"recorder_node exited while recording: {rec.describe()}")
                if pub.wait_exit(1.0) is None:
                    rss.append(br.rss_mb(rec.pid))
                if time.monotonic() - t0 > a.duration * 3 + 60:
                    raise br.BenchError(f"publisher did not finish: {pub.describe()}")
            wall = time.monotonic() - t0
            cpu = br.cpu_seconds(rec.pid) - cpu0
            rss.append(br.rss_mb(rec.pid))
            out = [o for o in br.read_json_lines(pub.stdout()) if "published" in o]
            if not out or "error" in out[-1]:
                raise br.BenchError(f"publisher failed: {out[-1] if out else pub.describe()}")
            pubres = out[-1]
            t_stop = time.monotonic()
            rc = rec.stop(timeout=30.0)
            res["recorder_stop_s"] = time.monotonic() - t_stop
            res["recorder_exit"] = rc
            res["recorder_killed"] = rec.killed
            closed = [line for line in rec.stderr().splitlines() if "closed " in line]
            res["recorder_closing_line"] = closed[-1] if closed else None
            info = bag_info(bag)
            published = pubres["published"]
            rows = []
            for topic, n_pub in published.items():
                n_bag = info["topics"].get(topic, {}).get("message_count", 0)
                rows.append(
                    {
                        "topic": topic,
                        "published": n_pub,
                        "in_bag": n_bag,
                        "lost": n_pub - n_bag,
                        "loss_pct": 100.0 * (n_pub - n_bag) / n_pub if n_pub else math.nan,
                    }
                )
            # content check on two topics: every stamp k ms (k = 0..n-1) exactly once
            n = int(round(a.rate * a.duration))
            verify = {}
            for topic in ("/arm1/joint_states", "/clock"):
                seen = []
                for m in read_messages(bag, [topic]):
                    st = m.data.clock if topic == "/clock" else m.data.header.stamp
                    seen.append(st.sec * 1000 + st.nanosec // 1_000_000)
                verify[topic] = {
                    "decoded": len(seen),
                    "unique": len(set(seen)),
                    "complete": sorted(seen) == list(range(n)),
                }
            res["stamp_check"] = verify
            extra = {t: v["message_count"] for t, v in info["topics"].items() if t not in published}
            total_pub = sum(published.values())
            total_bag = sum(r["in_bag"] for r in rows)
            res.update(
                {
                    "publisher": pubres,
                    "topics": rows,
                    "extra_topics_in_bag": extra,
                    "total": {
                        "published": total_pub,
                        "in_bag": total_bag,
                        "lost": total_pub - total_bag,
                        "loss_pct": 100.0 * (total_pub - total_bag) / total_pub if total_pub else math.nan,
                    },
                    "bag_complete": info["complete"],
                    "bag_bytes": dir_size(bag),
                    "bag_files": info["files"],
                    "chunks": info["chunk_count"],
                    "compression": info["compression"],
                    "recorder_cpu_pct": 100.0 * cpu / wall,
                    "recorder_cpu_s": cpu,
                    "window_s": wall,
                    "recorder_rss_mb": {"start": rss[0], "end": rss[-1], "max": max(rss)},
                }
            )
        except br.BenchError as exc:
            print(f"bench_recorder: error: {exc}", file=sys.stderr)
            status = 1
        except KeyboardInterrupt:
            status = 130
    res["uptime_after"] = br.uptime_line()
    if "topics" in res:
        report(res)
    if a.keep_bag and bag.exists():
        shutil.move(str(bag), a.keep_bag)
        print(f"bag kept in {a.keep_bag}")
    br.write_json(a.json, res)
    if status == 0 and res["total"]["lost"] != 0:
        status = 3
    br.cleanup(log_dir, a.keep_logs or status != 0)
    return status


def report(res: dict) -> None:
    p = res["publisher"]
    print(
        f"\nrecorder_node, {res['duration_s']:g} s at {res['rate_hz']:g} Hz per topic "
        f"(publisher achieved {p['achieved_rate_hz']:.1f} Hz, {p['late_ticks']} ticks > 5 ms late, "
        f"all acked: {p['all_acked']})"
    )
    rows = [[r["topic"], r["published"], r["in_bag"], r["lost"], r["loss_pct"]] for r in res["topics"]]
    t = res["total"]
    rows.append(["total", t["published"], t["in_bag"], t["lost"], t["loss_pct"]])
    print(br.table(["topic", "published", "in bag", "lost", "loss %"], rows))
    print(
        br.table(
            [
                "recorder CPU %",
                "recorder CPU s",
                "RSS MB start/end/max",
                "bag MB",
                "bag complete",
                "chunks",
                "stop (SIGINT→exit) s",
                "exit",
            ],
            [
                [
                    res["recorder_cpu_pct"],
                    res["recorder_cpu_s"],
                    "{start:.0f}/{end:.0f}/{max:.0f}".format(**res["recorder_rss_mb"]),
                    res["bag_bytes"] / 1e6,
                    res["bag_complete"],
                    res["chunks"],
                    res["recorder_stop_s"],
                    res["recorder_exit"],
                ]
            ],
        )
    )
    print(
        "stamp check (decoded from the bag, each k ms stamp once): "
        + "; ".join(
            f"{t}: {v['decoded']} decoded, {v['unique']} unique, complete {v['complete']}"
            for t, v in res["stamp_check"].items()
        )
    )
    if res["extra_topics_in_bag"]:
        print(f"other topics in the bag: {res['extra_topics_in_bag']}")
    print(f"recorder: {res.get('recorder_closing_line')}")
    print(br.fingerprint_line(res.get("fingerprint", {})))
    print(f"before: {res['uptime_before']}\nafter:  {res['uptime_after']}")


if __name__ == "__main__":
    sys.exit(main())
