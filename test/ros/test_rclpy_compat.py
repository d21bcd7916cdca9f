"""rclpy 7.1.6 workarounds of ``coop_dynamics.nodes.rclpy_compat`` that need no running node."""

from __future__ import annotations

import gc
import sys

import pytest
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from coop_dynamics.nodes import rclpy_compat


@pytest.fixture
def shut_context():
    """A context that was initialised and then shut down, as a SIGINT leaves it."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ctx.shutdown()
    return ctx


@pytest.fixture
def unraisable(monkeypatch):
    """What ``__del__`` methods raised (Python prints these as 'Exception ignored in ...')."""
    seen: list = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: seen.append(u.exc_value))
    return seen


def test_rclpys_executor_on_a_shut_context_prints_a_traceback_when_dropped(shut_context, unraisable):
    """The reason for executor_on: __init__ fails, then __del__ of the half-built executor raises."""
    with pytest.raises(Exception, match="guard_condition|context"):
        SingleThreadedExecutor(context=shut_context)
    gc.collect()
    assert any(isinstance(e, AttributeError) and "_sigint_gc" in str(e) for e in unraisable), unraisable


def test_executor_on_a_shut_context_is_a_clean_stop(shut_context, unraisable):
    with pytest.raises(ExternalShutdownException):
        rclpy_compat.executor_on(shut_context)
    gc.collect()
    assert unraisable == []


def test_executor_built_while_the_context_shuts_is_a_clean_stop(shut_context, unraisable, monkeypatch):
    """The race of a SIGINT between the check and the build: ok() said yes, the guard condition failed."""
    answers = iter([True, False])
    monkeypatch.setattr(shut_context, "ok", lambda: next(answers))
    with pytest.raises(ExternalShutdownException):
        rclpy_compat.executor_on(shut_context)
    gc.collect()
    assert unraisable == []


def test_executor_on_a_live_context_spins():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        executor = rclpy_compat.executor_on(ctx)
        assert isinstance(executor, SingleThreadedExecutor)
        executor.spin_once(timeout_sec=0.0)  # nothing to do, no error
        executor.shutdown()
    finally:
        ctx.shutdown()


class _Node:
    """What quiet_at_shutdown reads of a node: its context and (a managed node's) ``configured``."""

    def __init__(self, ok: bool, configured: bool | None):
        self.context = type("Ctx", (), {"ok": lambda _self: ok})()
        if configured is not None:
            self.configured = configured


def _raises(exc: Exception):
    def callback():
        raise exc

    return callback


def test_quiet_at_shutdown_drops_a_destroyed_publisher_once_the_node_is_cleaned_up():
    """A lifecycle shutdown's teardown between a timer falling due and its callback (plant_node exited 1)."""
    from rclpy.exceptions import InvalidHandle

    destroyed = InvalidHandle("cannot use Destroyable because destruction was requested")
    assert rclpy_compat.quiet_at_shutdown(_Node(ok=True, configured=False), _raises(destroyed))() is None
    with pytest.raises(InvalidHandle):  # configured: a destroyed entity is a bug, not a shutdown
        rclpy_compat.quiet_at_shutdown(_Node(ok=True, configured=True), _raises(destroyed))()
    with pytest.raises(InvalidHandle):  # not a managed node, context fine
        rclpy_compat.quiet_at_shutdown(_Node(ok=True, configured=None), _raises(destroyed))()
    assert rclpy_compat.quiet_at_shutdown(_Node(ok=False, configured=True), _raises(destroyed))() is None
    with pytest.raises(ValueError):  # other errors of a cleaned-up node still pass
        rclpy_compat.quiet_at_shutdown(_Node(ok=True, configured=False), _raises(ValueError("x")))()
    assert rclpy_compat.quiet_at_shutdown(_Node(ok=True, configured=True), lambda: 7)() == 7


SIGINT_PROBE = r"""
import os, signal, sys
import rclpy
from coop_dynamics.nodes import _startup
from coop_dynamics.nodes.rclpy_compat import executor_on

when = sys.argv[1]
trace = []
if when == "before_init":  # the signal after run_node began, before rclpy's handler is in place
    real_init = _startup.init_ros
    _startup.init_ros = lambda args: (os.kill(os.getpid(), signal.SIGINT), real_init(args))[1]


def make():
    node = rclpy.create_node("sigint_probe")

    def tick():
        trace.append("in")
        os.kill(os.getpid(), signal.SIGINT)  # delivered inside the callback
        total = 0
        for i in range(200_000):  # bytecodes after it: where a KeyboardInterrupt would be raised
            total += i
        trace.append("out")

    node.create_timer(0.01, tick)
    return node


def spin(node):
    executor = executor_on(node.context)
    executor.add_node(node)
    for _ in range(100):  # 10 s at most
        executor.spin_once(timeout_sec=0.1)  # ExternalShutdownException once the signal shut the context
    return 3  # never shut down


code = _startup.run_node("probe", make, spin, setup_errors=(), args=[])
print(",".join(trace), code)
sys.exit(code)
"""


@pytest.mark.parametrize("when", ["in_a_callback", "before_init"])
def test_a_sigint_is_a_clean_stop_and_never_raises_inside_a_callback(tmp_path, when):
    """run_node's SIGINT handler (``_startup.quiet_sigint``): rclpy's handler shuts the context down and
    chains to it, which records the signal instead of raising KeyboardInterrupt, so a callback the signal
    lands in runs to its end (Python's default raised inside it: a [FATAL] 'Exception in timers callback'
    when it hit a guard's first line), the node stops with 0, and a signal before rclpy.init stops it too."""
    import os
    import subprocess

    script = tmp_path / "probe.py"
    script.write_text(SIGINT_PROBE)
    proc = subprocess.run(
        [sys.executable, str(script), when], capture_output=True, text=True, timeout=60, env=dict(os.environ)
    )
    out = proc.stdout.strip().splitlines()
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr and "KeyboardInterrupt" not in proc.stderr, proc.stderr
    assert out[-1] == ("in,out 0" if when == "in_a_callback" else "0"), out  # (before init: no callback ran)
