"""Start-up shared by the node executables: ROS arguments checked before ``rclpy.init``, and
:func:`run_node`, the body of every node's ``main()``.

rcl reports a missing or malformed ``--params-file`` (or ``-p`` rule) by raising from
``rclpy.init`` after logging its own error line; :func:`init_ros` checks the parameter files
first (so the usual mistakes give exactly one line) and turns any other rcl failure into one
line as well. The caller prints it and exits non-zero.
"""

from __future__ import annotations

import re
import sys
from typing import Any, Callable, Sequence


def rcl_error_text(exc: BaseException) -> str:
    """One line of an rcl error, without rcl's source locations (``, at /path/file.c:123``)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return re.sub(r",? at /\S+:\d+", "", text)


def params_files(args: Sequence[str] | None) -> tuple[list[tuple[str, Any]], str | None]:
    """Every ``--params-file`` in ``args`` (default ``sys.argv``) read as YAML: ``([(path, data), ...], None)``,
    or ``(files read so far, one line naming the first file that cannot be read and what is wrong)``."""
    from coop_dynamics.errors import ConfigError
    from coop_dynamics.model.safe_yaml import MAX_YAML_BYTES, load_yaml

    argv = list(sys.argv if args is None else args)
    out: list[tuple[str, Any]] = []
    for i, arg in enumerate(argv[:-1]):
        if arg != "--params-file":
            continue
        path = argv[i + 1]
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read(MAX_YAML_BYTES + 1)  # load_yaml refuses a longer one
        except (OSError, UnicodeDecodeError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc)
            return out, f"--params-file {path}: cannot read the file ({reason})"
        try:
            data = load_yaml(text, path)  # the limits of every YAML the package reads (aliases, size, ...)
        except ConfigError as exc:
            return out, f"--params-file {path}: {str(exc).split(': <file>: ', 1)[-1]}"
        if data is not None and not isinstance(data, dict):  # rcl takes an empty file
            return out, f"--params-file {path}: must hold a mapping of node names to ros__parameters"
        out.append((path, data))
    return out, None


def params_file_problem(args: Sequence[str] | None) -> str | None:
    """The first ``--params-file`` in ``args`` (default ``sys.argv``) that cannot be read as YAML.

    Returns:
        One line naming the file and what is wrong, or None when every file reads.
    """
    return params_files(args)[1]


def warn_unmatched_params_files(node: Any, args: Sequence[str] | None) -> list[str]:
    """Log a WARN for every ``--params-file`` of which no key applies to ``node`` (e.g. ``id_node:`` while the node
    runs as ``/team1/id_node``: rcl ignores the file silently); returns the lines."""
    from coop_dynamics.io.params_file import unmatched_files

    files, _ = params_files(args)
    lines = unmatched_files(files, node.get_fully_qualified_name())
    for line in lines:
        node.get_logger().warn(line)
    return lines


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


def run_node(
    name: str,
    make_node: Callable[[], Any],
    spin: Callable[[Any], int],
    *,
    setup_errors: tuple[type[BaseException], ...],
    error_exit: int = 2,
    args: Sequence[str] | None = None,
) -> int:
    """The ``main()`` of a node executable: start ROS, build the node, spin it, always clean up.

    Args:
        name: the executable's name, first word of every error line.
        make_node: builds the node (after ``rclpy.init``); ``setup_errors`` it raises are a bad
            config or parameter: one line on stderr, exit ``error_exit``.
        spin: runs the node until it is done; returns the exit code. It owns its executor (and
            shuts it down in a ``finally``).
        args: ROS arguments (default ``sys.argv``).

    Returns:
        The exit code: ``spin``'s; the node's ``exit_code`` attribute (0 if none) after
        SIGINT/SIGTERM, or when the context was shut while a callback published (a normal
        stop); ``error_exit`` if it could not start.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    signalled = quiet_sigint()
    error = init_ros(args)
    if signalled and error is None:
        rclpy.try_shutdown()  # a Ctrl-C before rclpy's handler was in place: stop as after one
    if error is not None:
        print(f"{name}: error: {error}", file=sys.stderr, flush=True)
        return error_exit
    node = None
    try:
        try:
            node = make_node()
        except setup_errors as exc:
            print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
            return error_exit
        warn_unmatched_params_files(node, args)
        return spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        return int(getattr(node, "exit_code", 0) or 0)
    except Exception:
        # SIGINT/SIGTERM shut the context while a callback was publishing: a normal stop. The signal can also
        # surface a moment before the context is shut: its KeyboardInterrupt, pending while rclpy 7.1.6's
        # EventsExecutor (pybind11) converts a callback's argument, becomes "RuntimeError: Unable to convert
        # call argument '0' to Python object" (seen once in a coop_team Ctrl-C: the plant exited 1), so wait
        # a moment for the shutdown before calling it a failure
        if rclpy.ok() and not _shut_down_within(1.0):
            raise
        return int(getattr(node, "exit_code", 0) or 0)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def quiet_sigint() -> list[int]:
    """Make SIGINT's Python-level handler record the signal instead of raising KeyboardInterrupt; the
    list it appends to is returned. Called before ``rclpy.init``: rclpy's own handler (installed
    there) shuts the contexts down and then chains to this one, so the spin loops end on the shutdown
    (``ExternalShutdownException``) and no KeyboardInterrupt is ever raised inside a callback. Raised
    there, it could land on any bytecode, even the first line of a callback's guard before its
    ``try`` (a coop_team stop under load: id_node logged "[FATAL] Exception in 'timers' callback").
    A signal before ``rclpy.init`` is in the list; the caller then stops. A second SIGINT raises
    KeyboardInterrupt as Python's default does, to leave anything stuck."""
    import signal

    seen: list[int] = []

    def record(signum: int, frame: Any) -> None:
        seen.append(signum)
        if len(seen) > 1:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, record)
    return seen


def _shut_down_within(seconds: float) -> bool:
    """True once the default context is shut down (a signal's doing), polled for up to ``seconds``."""
    import time

    import rclpy

    end = time.monotonic() + seconds
    while rclpy.ok():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


def set_up_or_destroy(node: Any, setup: Callable[..., None], *args: Any) -> None:
    """Run a node's ``setup(*args)`` after ``Node.__init__``; if it raises, destroy the node first.

    A node that failed to start then leaves nothing behind in rcl (once a recorder_node whose
    constructor raised printed its error line and then did not exit). Its GetParameters service answers every
    name (:func:`~coop_dynamics.nodes.rclpy_compat.complete_get_parameters`).
    """
    from coop_dynamics.nodes.rclpy_compat import complete_get_parameters

    complete_get_parameters(node)
    try:
        setup(*args)
    except BaseException:
        node.destroy_node()
        raise
