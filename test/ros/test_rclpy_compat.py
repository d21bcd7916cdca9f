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
