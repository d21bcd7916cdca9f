"""The executor a node spins on: rclpy's EventsExecutor where it exists, else the SingleThreadedExecutor.

rclpy 7.1.6's ``rclpy.experimental.EventsExecutor`` (C++) dispatches a callback for a fraction
of the SingleThreadedExecutor's Python cost (benchmarks/README.md: a bare echo needs 0.31 ms
of CPU per message pair on it against 1.1 ms), but it is experimental and lacks things (see
id_node's module docstring): its ``spin()`` busy-waits, so nodes spin it in bounded waits
(``spin_once(timeout_sec=...)`` or ``spin_until_future_complete`` with a timeout), and it
neither awaits coroutine callbacks nor honours callback groups. Each node executable reads its
choice from an environment variable (``events`` or ``single``) so a user can fall back.
"""
from __future__ import annotations

import os
from typing import Any

from rclpy.executors import SingleThreadedExecutor

#: the choices of the executor environment variables
EXECUTORS = ("events", "single")


def executor_choice(env_var: str, default: str = "events") -> str:
    """The executor named by ``env_var`` (unset or empty: ``default``).

    Raises:
        ValueError: an unknown name; the message names the variable and the choices.
    """
    choice = os.environ.get(env_var, "") or default
    if choice not in EXECUTORS:
        raise ValueError(f"{env_var}={choice!r}: use one of {', '.join(EXECUTORS)}")
    return choice


def make_executor(node: Any, choice: str = "events") -> tuple[Any, str]:
    """An executor with ``node`` added, and its kind (``events`` or ``single``).

    ``events`` falls back to the SingleThreadedExecutor (with a warning) when this rclpy has no
    EventsExecutor.
    """
    executor: Any = None
    kind = "single"
    if choice == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            node.get_logger().warn("this rclpy has no rclpy.experimental.EventsExecutor: "
                                   "using the SingleThreadedExecutor")
        else:
            executor, kind = EventsExecutor(), "events"
    if executor is None:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    return executor, kind


def shutdown_executor(executor: Any) -> None:
    """Stop ``executor`` (the EventsExecutor unregisters its middleware callbacks); never raises."""
    if executor is None:
        return
    try:
        executor.shutdown()
    except Exception:  # noqa: BLE001 - nothing left to stop
        pass
