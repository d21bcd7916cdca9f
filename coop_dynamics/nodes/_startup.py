"""Start-up helpers shared by the node executables: ROS arguments checked before ``rclpy.init``.

rcl reports a missing or malformed ``--params-file`` (or ``-p`` rule) by raising from
``rclpy.init`` after logging its own error line; :func:`init_ros` checks the parameter files
first (so the usual mistakes give exactly one line) and turns any other rcl failure into one
line as well. The caller prints it and exits non-zero.
"""
from __future__ import annotations

import re
import sys
from typing import Any, Sequence


def rcl_error_text(exc: BaseException) -> str:
    """One line of an rcl error, without rcl's source locations (``, at /path/file.c:123``)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return re.sub(r",? at /\S+:\d+", "", text)


def params_file_problem(args: Sequence[str] | None) -> str | None:
    """The first ``--params-file`` in ``args`` (default ``sys.argv``) that cannot be read as YAML.

    Returns:
        One line naming the file and what is wrong, or None when every file reads.
    """
    import yaml

    argv = list(sys.argv if args is None else args)
    for i, arg in enumerate(argv[:-1]):
        if arg != "--params-file":
            continue
        path = argv[i + 1]
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except (OSError, UnicodeDecodeError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc)
            return f"--params-file {path}: cannot read the file ({reason})"
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            return f"--params-file {path}: is not valid YAML{where}"
        if data is not None and not isinstance(data, dict):  # rcl takes an empty file
            return f"--params-file {path}: must hold a mapping of node names to ros__parameters"
    return None


def init_ros(args: Sequence[str] | None = None, **kwargs: Any) -> str | None:
    """``rclpy.init(args=args, **kwargs)``; on failure the one-line reason (and rclpy stays down)."""
    import rclpy

    problem = params_file_problem(args)
    if problem is not None:
        return problem
    try:
        rclpy.init(args=args, **kwargs)
    except Exception as exc:  # rcl's RCLError: a bad -p rule, an unknown ROS argument, ...
        return rcl_error_text(exc)
    return None
