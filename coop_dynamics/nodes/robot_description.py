"""The arms' URDF from the ``robot_description`` topic, for id_node and plant_node.

A system YAML whose arms say ``urdf: {source: robot_description, base_link: ..., tip_link: ...}``
(:mod:`coop_dynamics.model.urdf_entry`) takes the URDF text that robot_state_publisher publishes:
``std_msgs/String`` on the relative topic ``robot_description`` (so a namespace or a remap moves
it), reliable and transient-local (latched: a node that starts later still gets it).
:func:`load_system_for` subscribes with that QoS, logs one line saying what it waits for, spins
the node on a private executor until a URDF arrives (parameter services and anything else the
node already has keep answering) and builds the system from it. A URDF that cannot be used (not
XML, a link of the config missing, a loop that does not close, ...) is logged as an ERROR naming
what is wrong, and the node waits for the next one: it keeps running. Once the system is built,
a different URDF on the topic is logged (WARN, once per text): the node keeps the one it started
with until it is restarted.
"""

from __future__ import annotations

import time
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String

from coop_dynamics.errors import ConfigError, RobotDescriptionRequired
from coop_dynamics.model.config import load_system
from coop_dynamics.model.system import System
from coop_dynamics.nodes.qos import reliable_qos
from coop_dynamics.nodes.rclpy_compat import executor_on

TOPIC = "robot_description"
#: robot_state_publisher's: reliable, transient local, keep last 1
QOS = reliable_qos(1, latched=True)
#: wall s between "still waiting" lines
REMIND_PERIOD = 10.0


def publish_robot_description(node: Any, text: str, relative: bool = False) -> Any:
    """Publish ``text`` latched on ``/robot_description`` (``relative``: on ``robot_description`` in the node's
    namespace) from ``node``, as robot_state_publisher does (the demo's and coop_team's ``--robot-description
    FILE``); returns the publisher (it lives with the node)."""
    pub = node.create_publisher(String, TOPIC if relative else "/" + TOPIC, QOS)
    pub.publish(String(data=text))
    return pub


class _Description:
    """The subscription and what it has received."""

    def __init__(self, node: Any) -> None:
        self.node = node
        self.pending: list[str] = []
        self.used: str | None = None
        self.warned: set[int] = set()
        self.sub = node.create_subscription(String, TOPIC, self._on_message, QOS)

    def _on_message(self, msg: String) -> None:
        if self.used is None:
            self.pending.append(msg.data)
        elif msg.data != self.used and hash(msg.data) not in self.warned:
            self.warned.add(hash(msg.data))
            self.node.get_logger().warn(
                f"a different URDF arrived on {self.sub.topic_name} ({len(msg.data)} characters): the arms keep "
                "the one this node started with; restart the node to use the new one"
            )


def load_system_for(node: Any, config: str) -> System:
    """``load_system(config)``; if its arms take their URDF from ``robot_description``, wait for it.

    A node already spun by an executor (a configure transition requested over its lifecycle service) does not
    wait: its subscription stays, and the configure fails naming the topic until a URDF has arrived on it.

    Raises:
        ConfigError: the config itself is unusable (not the URDF text: that is logged and waited on), or (spun
            by an executor) no usable URDF has arrived yet.
        ExternalShutdownException: the node was shut down (SIGINT/SIGTERM) while waiting.
    """
    try:
        return load_system(config)
    except RobotDescriptionRequired as exc:
        needs = exc.key
    if getattr(node, "executor", None) is not None:
        return _from_received(node, config, needs)
    desc = _Description(node)
    log = node.get_logger()
    topic = desc.sub.topic_name
    log.info(
        f"waiting for the URDF on {topic} (std_msgs/String, reliable, transient local, as robot_state_publisher "
        f"publishes it): the config {config} takes its arms from it ({needs}, ...)"
    )
    executor = executor_on(node.context)  # the node's context, or ExternalShutdownException if a SIGINT shut it
    started = reminded = time.monotonic()
    rejected = 0
    try:
        while True:
            if not node.context.ok():
                raise ExternalShutdownException()
            rclpy.spin_once(node, executor=executor, timeout_sec=0.1)  # the node's callbacks, bounded waits
            while desc.pending:
                text = desc.pending.pop(0)
                try:
                    system = load_system(config, robot_description=text)
                except ConfigError as error:
                    rejected += 1
                    log.error(
                        f"refused the URDF on {topic} ({len(text)} characters): {error}; waiting for a corrected one"
                    )
                    continue
                desc.used = text
                log.info(
                    f"URDF from {topic} ({len(text)} characters) after {time.monotonic() - started:.2f} s"
                    + (f" and {rejected} refused" if rejected else "")
                )
                return system
            now = time.monotonic()
            if now - reminded >= REMIND_PERIOD:
                reminded = now
                log.info(
                    f"still waiting for the URDF on {topic} ({now - started:.0f} s; publishers: "
                    f"{node.count_publishers(topic)}" + (f"; {rejected} refused" if rejected else "") + ")"
                )
    finally:
        executor.shutdown(timeout_sec=0.1)


def _from_received(node: Any, config: str, needs: str) -> System:
    """The system from a URDF already received on the node's (kept) subscription, or ConfigError."""
    desc = getattr(node, "_robot_description_wait", None)
    if desc is None:
        desc = node._robot_description_wait = _Description(node)
        if hasattr(node, "keep"):  # a managed node: the subscription outlives a failed configure
            node.keep(desc.sub)
    while desc.pending:
        text = desc.pending.pop(0)
        try:
            system = load_system(config, robot_description=text)
        except ConfigError as error:
            node.get_logger().error(f"refused the URDF on {desc.sub.topic_name} ({len(text)} characters): {error}")
            continue
        desc.used = text
        return system
    raise ConfigError(
        needs,
        f"no usable URDF has arrived on {desc.sub.topic_name} yet (the config takes its arms "
        "from it): publish it (robot_state_publisher), then configure again",
        config,
    )
