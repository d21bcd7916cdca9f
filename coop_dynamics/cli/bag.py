"""``coop-dynamics bag info|recover``: the bag subcommands, ready to be wired into the CLI.

Wiring (in coop_dynamics/cli.py)::

    from coop_dynamics.cli.bag import add_bag_subcommands
    add_bag_subcommands(subparsers)          # subparsers = parser.add_subparsers(...)
    ...
    args = parser.parse_args(argv)
    return args.func(args)                   # bag_info_command / bag_recover_command -> int

Both commands print one error line (no traceback) and return 2 on bad input (a
:class:`~coop_dynamics.errors.CoopDynamicsError`: missing, unreadable, corrupt or malformed bag), as
every other ``coop-dynamics`` command does.
``python -m coop_dynamics.cli.bag bag info BAG`` works stand-alone too.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime, timezone
from typing import Any, Sequence

from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.io.bag_reader import bag_info
from coop_dynamics.io.bag_recover import recover


def add_bag_subcommands(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``bag info BAG [--json]`` and ``bag recover SRC DST`` to an argparse subparsers object.

    Each leaf parser sets ``func`` to the function to call with the parsed arguments.

    Returns:
        The ``bag`` parser.
    """
    bag = subparsers.add_parser(
        "bag", help="inspect or repair a rosbag2 MCAP bag", description="Inspect or repair a rosbag2 (MCAP) bag."
    )
    sub = bag.add_subparsers(dest="bag_command", metavar="{info,recover}")
    sub.required = True
    info = sub.add_parser(
        "info",
        help="topics, message counts, duration of a bag",
        description="Print the topics, types, message counts and time span of a bag "
        "folder or .mcap file (also of an interrupted recording).",
    )
    info.add_argument("bag", metavar="BAG", help="bag folder or .mcap file")
    info.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    info.set_defaults(func=bag_info_command)
    rec = sub.add_parser(
        "recover",
        help="rebuild a complete bag from an interrupted recording",
        description="Copy every intact chunk of an interrupted recording (e.g. after SIGKILL "
        "or a full disk) into a new, complete bag.",
    )
    rec.add_argument("src", metavar="SRC", help="the damaged .mcap file or its bag folder")
    rec.add_argument("dst", metavar="DST", help="new bag folder to create")
    rec.add_argument("--compression", choices=["zstd", "none"], default="zstd", help="chunk compression (zstd)")
    rec.set_defaults(func=bag_recover_command)
    return bag


def _time(ns: int | None) -> str:
    if ns is None:
        return "-"
    stamp = datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f UTC")
    return f"{stamp} ({ns / 1e9:.9f})"


def format_bag_info(info: dict[str, Any]) -> str:
    """Human-readable text of :func:`coop_dynamics.io.bag_reader.bag_info`, like ``ros2 bag info``."""
    lines = [
        f"Files:        {', '.join(info['files'])}",
        f"Storage:      mcap (profile {info['profile']}, {info['library']})",
        f"Complete:     {'yes' if info['complete'] else 'no - incomplete recording'}"
        + (
            ""
            if info["complete"]
            else f" (stopped at byte {info.get('stopped_at')}: {info.get('stop_reason')}; "
            "counts are what `bag recover` keeps)"
        ),
        f"Duration:     {info['duration_ns'] / 1e9:.9f} s",
        f"Start:        {_time(info['start_ns'])}",
        f"End:          {_time(info['end_ns'])}",
        f"Messages:     {info['message_count']}",
        f"Chunks:       {info['chunk_count']} ({', '.join(c or 'uncompressed' for c in info['compression']) or '-'})",
        "Topics:",
    ]
    width = max((len(t) for t in info["topics"]), default=0)
    for topic, t in info["topics"].items():
        qos = t["offered_qos_profiles"][0] if t["offered_qos_profiles"] else {}
        q = f"{qos.get('reliability', '?')}/{qos.get('durability', '?')}" if qos else "no QoS"
        lines.append(f"  {topic:<{width}}  {t['message_count']:>9}  {t['type']}  [{q}]")
    return "\n".join(lines)


def _error(exc: Exception) -> int:
    print(f"coop-dynamics bag: error: {exc}", file=sys.stderr)
    return 2


def bag_info_command(args: argparse.Namespace) -> int:
    """``bag info``: print the summary (or JSON with ``--json``); 0, or 2 on an error."""
    try:
        info = bag_info(args.bag)
    except CoopDynamicsError as exc:
        return _error(exc)
    print(json.dumps(info, indent=2) if args.json else format_bag_info(info))
    return 0


def bag_recover_command(args: argparse.Namespace) -> int:
    """``bag recover``: write the recovered bag and print what was kept; 0, or 2 on an error."""
    try:
        result = recover(args.src, args.dst, compression=args.compression)
    except CoopDynamicsError as exc:
        return _error(exc)
    where = "" if result.stopped_at is None else f"; stopped at byte {result.stopped_at} ({result.reason})"
    print(f"recovered {result.message_count} messages in {result.chunk_count} chunks into {result.path}{where}")
    for topic, n in result.topic_counts.items():
        print(f"  {topic}: {n}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m coop_dynamics.cli.bag bag ...``."""
    parser = argparse.ArgumentParser(prog="coop-dynamics")
    add_bag_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
