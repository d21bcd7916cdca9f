"""Every rclpy 7.1.6 workaround of the nodes, each with its reason (and the upstream issue where one exists).

The executor: rclpy's ``rclpy.experimental.EventsExecutor`` (C++) where it exists, else the
SingleThreadedExecutor. The EventsExecutor dispatches a callback for a fraction of the
SingleThreadedExecutor's Python cost (benchmarks/README.md: a bare echo needs 0.31 ms of CPU per
message pair on it against 1.1 ms; the SingleThreadedExecutor rebuilds its wait set in Python for
every message; the MultiThreadedExecutor adds tens of milliseconds of latency to a 1 kHz stream),
but in rclpy 7.1.6 it is experimental and lacks things:

* its ``spin()`` busy-waits (a wait without deadline) and starves the middleware threads (nothing
  is answered, SIGINT neither; measured here, no upstream issue found): :func:`spin_in_bounded_waits`
  spins it in bounded waits that a :class:`Kick` ends early;
* it calls coroutine callbacks of subscriptions and services without awaiting them (a service even
  sends the coroutine as its response and fails: ros2/rclpy#1473, fixed by #1478, in Jazzy after
  7.1.6 by #1613), ignores callback groups, and resumes a task blocked on a future only after some
  later event: :func:`defer_responses` lets a plain service callback answer later from a task;
* a subscription callback that takes ``MessageInfo`` fails with ``SystemError: null argument to
  internal routine`` (measured here; the recorder asks for no MessageInfo under it);
* it hands over a whole burst of one subscription's messages before the next's:
  :func:`take_queued` reads a subscription's queue directly, so the id_node pairs the arms' queues
  in turn.

Parameters: rclpy 7.1.6's GetParameters service answers an empty list as soon as one name is declared but unset
(a statically typed parameter without a default: id_node's ``effort_controllers``, the plant's
``initial_positions``, the recorder's ``topics``), so a tool asking for every name
(``list_parameters`` then ``get_parameters``, as ``ros2 param dump`` does) got nothing:
:func:`complete_get_parameters` answers every name, the unset ones as ``PARAMETER_NOT_SET`` (what
GetParameters.srv says: "If a parameter was not yet set, the value will have PARAMETER_NOT_SET").

Shutdown: rclpy 7.1.6's ``Executor.__init__`` fails on a context a SIGINT has just shut (its guard
condition), and the half-built executor's ``__del__`` then prints a Traceback: :func:`executor_on`
answers ``ExternalShutdownException`` instead, as every other wait of a stopping node does.

Each node executable reads its executor choice from an environment variable (``events`` or
``single``) so a user can fall back.
"""

from __future__ import annotations

import os
from typing import Any, Callable

from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.task import Future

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
            node.get_logger().warn(
                "this rclpy has no rclpy.experimental.EventsExecutor: using the SingleThreadedExecutor"
            )
        else:
            executor, kind = EventsExecutor(), "events"
    if executor is None:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    return executor, kind


class _ExecutorSafeToDrop(SingleThreadedExecutor):
    #: rclpy 7.1.6's ``Executor.__del__`` reads ``_sigint_gc``, which ``__init__`` sets last: an executor
    #: whose ``__init__`` failed (its guard condition on a context a SIGINT had just shut) printed a
    #: Traceback (``no attribute '_sigint_gc'``) when collected. Its own value replaces this one.
    _sigint_gc = None


def executor_on(context: Any) -> SingleThreadedExecutor:
    """A SingleThreadedExecutor on ``context``; ``ExternalShutdownException`` if the context is (or, while
    the executor is built, becomes) shut down: a SIGINT/SIGTERM, a clean stop, not an error."""
    if not context.ok():
        raise ExternalShutdownException()
    try:
        return _ExecutorSafeToDrop(context=context)
    except Exception as exc:  # noqa: BLE001 - rcl's RCLError: "failed to create guard_condition"
        if not context.ok():
            raise ExternalShutdownException() from exc
        raise


def shutdown_executor(executor: Any) -> None:
    """Stop ``executor`` (the EventsExecutor unregisters its middleware callbacks); never raises."""
    if executor is None:
        return
    try:
        executor.shutdown()
    except Exception:  # noqa: BLE001 - nothing left to stop
        pass


class Kick:
    """Ends the EventsExecutor's current bounded wait from any thread (a job finished, a task may go on)."""

    def __init__(self) -> None:
        self.future: Future | None = None

    def __call__(self, executor: Any = None) -> None:
        try:
            future = self.future
            if future is not None:
                if not future.done():
                    future.set_result(None)
            elif executor is not None:  # the SingleThreadedExecutor: its wake guard condition
                executor.wake()
        except Exception:  # noqa: BLE001 - the executor is gone (shutdown)
            pass


def spin_in_bounded_waits(
    executor: Any,
    kind: str,
    kick: Kick,
    period: float = 1.0,
    context: Any = None,
    until: Callable[[], bool] | None = None,
) -> None:
    """Spin until ``context`` (or the default context) shuts down (or ExternalShutdownException, KeyboardInterrupt),
    or ``until()`` holds (checked after every callback of the SingleThreadedExecutor, every wait of the other).

    The SingleThreadedExecutor spins as usual; the EventsExecutor in waits of at most ``period``
    (``spin_until_future_complete`` of the kick's future), each ended early by ``kick()``.
    """
    import rclpy

    done = until or (lambda: False)
    if kind != "events":
        while rclpy.ok(context=context) and not done():
            executor.spin_once(timeout_sec=period)
        return
    try:
        while rclpy.ok(context=context) and not done():
            kick.future = Future()
            executor.spin_until_future_complete(kick.future, timeout_sec=period)
    finally:
        kick.future = None


class Deferred:
    """What a deferred service callback returns: the response is sent later (see :func:`defer_responses`)."""

    __slots__ = ("request",)

    def __init__(self, request: Any) -> None:
        self.request = request

    @classmethod
    def marker(cls, request: Any, response: Any) -> "Deferred":
        """The service callback (plain: rclpy 7.1.6's EventsExecutor cannot await one)."""
        return cls(request)


def defer_responses(service: Any, start: Callable[[Any, Callable[[Any], None]], Any]) -> None:
    """Let ``service`` (created with :meth:`Deferred.marker` as callback) answer later.

    When its callback returns a :class:`Deferred`, the executor's ``send_response(response,
    header)`` (both executors call the service's attribute) calls ``start(request, reply)``
    instead, and ``reply(response)`` sends the answer. This replaces rclpy's async service
    callbacks, which the 7.1.6 EventsExecutor cannot run (ros2/rclpy#1473).
    """
    send = service.send_response

    def send_response(response: Any, header: Any) -> None:
        if isinstance(response, Deferred):
            start(response.request, lambda reply: send(reply, header))
        else:
            send(response, header)

    service.send_response = send_response


def take_queued_with_info(subscription: Any) -> tuple[bool, Any]:
    """One message from ``subscription``'s queue without the executor, with its message info (the middleware's
    stamps): ``(True, (msg, info) or None)``; ``(False, reason)`` when this rclpy's subscriptions cannot be read
    that way; raises InvalidHandle when the subscription is destroyed. The one queue drain of the package (id_node's
    pairing, the bag recorder's batches, the benchmarks' receivers)."""
    try:
        with subscription.handle:
            taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    except InvalidHandle:
        raise
    except (AttributeError, TypeError) as exc:
        return False, repr(exc)
    return True, taken


def take_queued(subscription: Any) -> tuple[bool, Any]:
    """One message from ``subscription``'s queue without the executor: ``(True, msg or None)``.

    ``(False, reason)`` when this rclpy's subscriptions cannot be read that way (then the caller
    goes back to one message per callback); raises InvalidHandle when the subscription is destroyed.
    """
    ok, taken = take_queued_with_info(subscription)
    return (True, None if taken is None else taken[0]) if ok else (False, taken)


def complete_get_parameters(node: Any) -> bool:
    """Make ``node``'s ``~/get_parameters`` answer one value per requested name, in order (GetParameters.srv),
    a declared-but-unset or undeclared name as a ``PARAMETER_NOT_SET`` value, instead of rclpy 7.1.6's empty
    answer for the whole request (``rclpy/parameter_service.py``: ``ParameterUninitializedException`` ->
    ``response.values = []``). False if the node has no such service (``start_parameter_services=False``)."""
    from rcl_interfaces.msg import ParameterValue
    from rcl_interfaces.srv import GetParameters

    names = (node.get_name() + "/get_parameters", node.get_fully_qualified_name() + "/get_parameters")
    for service in node.services:  # (rclpy's ParameterService names it "<node name>/get_parameters")
        if service.srv_type is GetParameters and service.srv_name in names:

            def get_parameters(request: Any, response: Any) -> Any:
                values = []
                for name in request.names:
                    try:
                        values.append(node.get_parameter(name).get_parameter_value())
                    except Exception:  # noqa: BLE001 - ParameterUninitializedException, ParameterNotDeclaredException
                        values.append(ParameterValue())  # type PARAMETER_NOT_SET
                response.values = values
                return response

            service.callback = get_parameters
            return True
    return False


def quiet_at_shutdown(node: Any, callback: Callable[..., Any]) -> Callable[..., Any]:
    """``callback`` for a subscription or timer: an exception raised once the node's context is
    shutting down is dropped. rclpy 7.1.6 (both executors) still runs callbacks after SIGINT has
    shut the context down; a publish then raises "publisher's context is invalid" and the executor
    logs it as [FATAL] with a traceback (seen in 4 of 14 shutdowns of id_node). Likewise an entity
    destroyed (``InvalidHandle``) once a managed node is no longer configured: a lifecycle shutdown's
    teardown ran between a timer falling due and its callback (seen once: plant_node exited 1).
    While the context is fine and the node configured, exceptions pass as usual."""

    def wrapped(*args: Any) -> Any:
        try:
            return callback(*args)
        except KeyboardInterrupt:
            # SIGINT: rclpy's handler chains to Python's, which raises it inside the callback; the
            # EventsExecutor would log it as [FATAL] with a traceback. Shut the context down
            # instead: the spin loops end on it and the node exits 0. (rclpy's own handler may shut it
            # down between try_shutdown's check and its shutdown: "rcl_shutdown already called",
            # seen once in a coop_team Ctrl-C under load; the context is down either way.)
            try:
                node.context.try_shutdown()
            except RuntimeError:
                if node.context.ok():
                    raise
            return None
        except InvalidHandle:
            # a publisher destroyed by a lifecycle cleanup or shutdown under a callback that was already due
            # (the EventsExecutor runs it after the teardown): its output belongs to a configuration gone
            if node.context.ok() and getattr(node, "configured", True):
                raise
            return None
        except Exception:
            if node.context.ok():
                raise
            return None

    return wrapped
