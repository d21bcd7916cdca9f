"""Managed (lifecycle) nodes: the transition glue id_node and plant_node share (issue 24, item 4).

A :class:`ManagedNode` is an rclpy ``LifecycleNode`` (the ``~/change_state``, ``~/get_state``, ...
services and ``~/transition_event``, as ros2_control's controllers and drivers) whose subclass
implements four hooks, in the manner of ros2/demos' lifecycle_py talker:

``_configure()``   read the parameters, build the system, the kernel and the IK, create the
                   publishers, subscriptions, timers and services (inputs are taken, nothing is sent);
``_activate()``    outputs flow (:attr:`active` is True: the nodes' own gate, checked once per message);
``_deactivate()``  outputs stop (id_node: ``on_deactivate`` says whether one zero command set goes out);
``_cleanup()``     release what ``_configure`` made besides ROS entities (worker processes, threads).

A hook that raises one of ``errors`` (a bad config file or parameter) fails the transition: the reason
is logged as one ERROR line, kept in :attr:`transition_error`, and the node stays where it was (a failed
configure leaves it unconfigured, every entity it made destroyed): it keeps running and can be
configured again. Every ROS entity created during ``_configure`` (publishers, subscriptions, timers,
services, clients, parameter callbacks registered with :meth:`managed_parameter_callback`) is destroyed
on cleanup, so cleanup then configure starts afresh; the parameters stay declared (a read-only
parameter cannot be undeclared in rclpy), with their values. Shutdown from any state deactivates and
cleans up first; :attr:`finalized` then tells ``main()`` to exit.

``autostart`` (bool, read-only, default true): the constructor configures and activates the node, so
``ros2 run`` (and every existing caller) gets a working node as before; a failure then raises
:class:`ManagedStartupError` with the reason (the executable prints it and exits 2). ``autostart:=false``
leaves it unconfigured for a lifecycle manager (``ros2 lifecycle set /id_node configure``).
"""

from __future__ import annotations

from typing import Any, Callable

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from coop_dynamics.control.lifecycle import LIFECYCLE_PARAMETERS
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.nodes.descriptors import descriptor
from coop_dynamics.nodes.rclpy_compat import complete_get_parameters, quiet_at_shutdown

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
_KINDS = ("publishers", "subscriptions", "timers", "services", "clients", "guards")
_DESTROY = {
    "publishers": "destroy_publisher",
    "subscriptions": "destroy_subscription",
    "timers": "destroy_timer",
    "services": "destroy_service",
    "clients": "destroy_client",
    "guards": "destroy_guard_condition",
}


class ManagedStartupError(CoopDynamicsError):
    """``autostart``: the node could not configure or activate; the message is one line."""


class ManagedNode(LifecycleNode):
    """The lifecycle glue (module docstring). Subclasses set :attr:`transition_errors` and implement the hooks.

    Args:
        node_name: the node's name.
        **kwargs: passed to :class:`rclpy.lifecycle.LifecycleNode` (``parameter_overrides``, ``context``, ...).
    """

    #: exceptions of a hook that fail the transition (logged; anything else is a bug: ERROR, then unconfigured)
    transition_errors: tuple[type[BaseException], ...] = (CoopDynamicsError, ValueError, FileNotFoundError)

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        complete_get_parameters(self)  # (rclpy 7.1.6 answers nothing when one name is unset: effort_controllers)
        self.active = False
        self.configured = False
        self.finalized = False
        self.transition_error = ""
        self._baseline: dict[str, set[Any]] | None = None
        self._param_callbacks: list[Callable[..., Any]] = []
        self._kept: set[Any] = set()
        self._starting = False
        self._guard_change_state()
        spec = LIFECYCLE_PARAMETERS["autostart"]
        try:
            self.autostart = bool(
                self.declare_parameter("autostart", spec.default, descriptor(spec.description, read_only=True)).value
            )
        except Exception as exc:  # rclpy's InvalidParameterTypeException (autostart:=maybe)
            self.destroy_node()
            raise ManagedStartupError(f"parameter autostart: {exc}") from None

    def _guard_change_state(self) -> None:
        """rclpy 7.1.6 raises from the ``~/change_state`` callback for a transition the current state lacks (e.g.
        activate while unconfigured: "Transition is not registered"), which ends the executor and the node; refuse
        it instead (``success: false``), with a WARN naming the transition and the state."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        service = getattr(self, "_service_change_state", None)
        if service is None:
            return
        inner = service.callback

        def change_state(request: Any, response: Any) -> Any:
            try:
                return inner(request, response)
            except _rclpy.RCLError:
                t = request.transition
                self.get_logger().warn(
                    f"transition {t.label or t.id} refused: not one of state "
                    f"{self.lifecycle_state} (ros2 lifecycle list {self.get_name()})"
                )
                response.success = False
                return response

        service.callback = change_state

    # ------------------------------------------------------------------ for subclasses
    def start(self) -> None:
        """End of the subclass's constructor: with ``autostart``, configure and activate (or raise)."""
        if not self.autostart:
            self.get_logger().info("unconfigured (autostart false): waiting for the configure transition")
            return
        self._starting = True  # (a failure is the executable's one error line, not logged as well)
        try:
            for trigger in (self.trigger_configure, self.trigger_activate):
                if trigger() != SUCCESS:
                    self.destroy_node()
                    raise ManagedStartupError(self.transition_error or "the node could not start")
        finally:
            self._starting = False

    def keep(self, entity: Any) -> None:
        """An entity made during configure that cleanup leaves (robot_description's subscription)."""
        self._kept.add(entity)

    def mode_timer(self, period: float, callback: Callable[[], Any], **kwargs: Any) -> Any:
        """A timer of the active state (made by ``_activate``, destroyed by ``_deactivate``) whose callback
        does nothing once the node is inactive: the executor may still run a tick that was due when
        deactivate or shutdown destroyed the timer (for the plant: one step and state too many, and a
        publish on a publisher the shutdown had destroyed: exit 1). Quiet at shutdown, as every callback."""

        def tick() -> None:
            if self.active:
                callback()

        return self.create_timer(period, quiet_at_shutdown(self, tick), **kwargs)

    def managed_parameter_callback(self, callback: Callable[..., Any]) -> None:
        """``add_on_set_parameters_callback`` that cleanup removes again."""
        self.add_on_set_parameters_callback(callback)
        self._param_callbacks.append(callback)

    def _configure(self) -> None:
        raise NotImplementedError

    def _activate(self) -> None:
        pass

    def _deactivate(self) -> None:
        pass

    def _cleanup(self) -> None:
        pass

    # ------------------------------------------------------------------ transitions
    def _entities(self) -> dict[str, set[Any]]:
        return {kind: set(getattr(self, kind)) for kind in _KINDS}

    def _teardown(self) -> None:
        """Destroy every entity made since configure began, and its parameter callbacks."""
        baseline, self._baseline = self._baseline, None
        if baseline is not None:
            for kind in _KINDS:
                for entity in set(getattr(self, kind)) - baseline[kind] - self._kept:
                    getattr(self, _DESTROY[kind])(entity)
        for callback in self._param_callbacks:
            self.remove_on_set_parameters_callback(callback)
        self._param_callbacks.clear()

    def _run(self, name: str, hook: Callable[[], None]) -> TransitionCallbackReturn:
        try:
            hook()
        except self.transition_errors as exc:
            self.transition_error = str(exc)
            if not self._starting:
                self.get_logger().error(f"{name} failed: {exc}; the node stays as it was and keeps running")
            return FAILURE
        except Exception as exc:  # noqa: BLE001 - a bug: named, then on_error cleans up (rclpy would say nothing)
            self.transition_error = f"{name} failed unexpectedly: {type(exc).__name__}: {exc}"
            self.get_logger().error(self.transition_error)
            return TransitionCallbackReturn.ERROR
        self.transition_error = ""
        return SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Build everything (``_configure``); FAILURE with the reason logged: nothing is left behind."""
        self._baseline = self._entities()
        result = self._run("configure", self._configure)
        if result != SUCCESS:
            self._safe_cleanup()
        else:
            self.configured = True
            self.get_logger().info("configured (inactive: inputs taken, no output)")
        return result

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Outputs flow."""
        result = self._run("activate", self._activate)
        if result == SUCCESS:
            self.active = True
            self.get_logger().info("active")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Outputs stop (the subclass's ``_deactivate`` says what goes out last)."""
        self.active = False
        result = self._run("deactivate", self._deactivate)
        self.get_logger().info("inactive")
        return result

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Back to unconfigured: every entity of configure destroyed."""
        self._safe_cleanup()
        self.get_logger().info("unconfigured (cleaned up)")
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any state: deactivate and clean up first; then ``main()`` exits."""
        if self.active:
            self.on_deactivate(state)
        if self.configured:
            self._safe_cleanup()
        self.finalized = True
        self.get_logger().info("finalized (shut down)")
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A hook raised something unexpected: log it, clean up, back to unconfigured."""
        self.get_logger().error(f"transition from {state.label} raised an unexpected error; cleaning up")
        self.active = False
        self._safe_cleanup()
        return SUCCESS

    def _safe_cleanup(self) -> None:
        try:
            self._cleanup()
        finally:
            self._teardown()
            self.configured = False

    @property
    def lifecycle_state(self) -> str:
        """The current state's label (``unconfigured``, ``inactive``, ``active``, ``finalized``)."""
        return str(self._state_machine.current_state[1])
