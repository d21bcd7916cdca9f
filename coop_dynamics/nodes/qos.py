"""The QoS of the team's topics (plant_node, id_node, the latched reference and robot description, the
benchmarks' helpers): reliable streams and their writers' histories; the standard ``qos_overrides``
parameters (:func:`overridable`)."""

from __future__ import annotations

import copy
from typing import Any

from rclpy.exceptions import ParameterException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import InvalidQosOverridesError, QoSOverridingOptions

from coop_dynamics.errors import CoopDynamicsError


def reliable_qos(depth: int, latched: bool = False) -> QoSProfile:
    """Reliable, keep-last ``depth``; transient local (a late joiner still gets the last ``depth``) if ``latched``."""
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


#: Reliable, volatile, keep-last 10: what the nodes subscribe with (commands, diagnostics, ...).
STREAM_QOS = reliable_qos(10)
#: The same with a writer history of 1000: a reliable KEEP_LAST writer drops its oldest sample
#: when the history is full, acknowledged or not, so with depth 10 a subscriber whose middleware
#: thread fell 10 steps behind (a recorder or test process on a loaded machine; the plant runs
#: ~1 kHz in lockstep) lost states, and a recorder 10 sets behind lost commands. Depth is not part
#: of QoS matching: subscribers are unaffected.
PUBLISH_QOS = reliable_qos(1000)

# id_node's topics and services
#: joint states: a reader history of 100 sets (0.1 s at 1 kHz): a 10-20 ms hiccup of this process
#: (seen under load on two cores) lost 10-16 sets at 1 kHz with 10; now they are answered late
JOINT_STATE_QOS = reliable_qos(100)
#: joint_state_qos sensor_data (the default): best effort (matches reliable and best-effort publishers), same depth
SENSOR_DATA_QOS = QoSProfile(
    depth=100,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    history=HistoryPolicy.KEEP_LAST,
    durability=DurabilityPolicy.VOLATILE,
)
#: id_node's commands and wrench: PUBLISH_QOS (with 10, a recorder 10 sets behind lost commands)
COMMAND_QOS = PUBLISH_QOS
#: like reference_node's publisher (and /robot_description): a late joiner still gets it
LATCHED_QOS = reliable_qos(1, latched=True)
#: the capacity services: a burst of queries waits in the queue instead of being dropped (beyond
#: MAX_PENDING_CAPACITY they are answered "busy"; with 100, 200 callers at once left ~100 unanswered)
SERVICE_QOS = reliable_qos(1000)


#: the standard ``qos_overrides.<topic>.<publisher|subscription>.<policy>`` parameters (rclpy's
#: QoSOverridingOptions, read-only, declared with the entity): history, depth, reliability (rclpy's default
#: policies) and durability (a latched topic's late joiner, or a volatile publisher of it)
OVERRIDABLE_POLICIES = (QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY, QoSPolicyKind.DURABILITY)


class QosOverrideError(CoopDynamicsError):
    """A ``qos_overrides`` parameter that cannot be applied; the message names it (the node does not start)."""


def overridable(node: Any, kind: str, msg_type: Any, topic: str, qos: QoSProfile, *args: Any, **kwargs: Any) -> Any:
    """``node.create_publisher`` (``kind`` ``'publisher'``) or ``create_subscription`` (``'subscription'``) whose QoS
    the standard ``qos_overrides./<resolved topic>.<kind>.<policy>`` parameters may change (``--ros-args -p
    qos_overrides./arm1/joint_states.subscription.reliability:=best_effort``, or a parameter file), on top of ``qos``
    (copied: rclpy writes the overrides into the profile it is given, and these are shared module constants).

    Raises:
        QosOverrideError: an override rclpy refuses (an unknown policy value, a depth that is no integer).
    """
    create = node.create_publisher if kind == "publisher" else node.create_subscription
    try:
        return create(
            msg_type,
            topic,
            *args[:1],
            copy.copy(qos),
            *args[1:],
            qos_overriding_options=QoSOverridingOptions(OVERRIDABLE_POLICIES),
            **kwargs,
        )
    except (RuntimeError, ValueError, TypeError, InvalidQosOverridesError, ParameterException) as exc:
        name = node.resolve_topic_name(topic)
        raise QosOverrideError(
            f"parameter qos_overrides.{name}.{kind}: {exc} (history: keep_last | keep_all; "
            "reliability: reliable | best_effort; durability: volatile | transient_local; "
            "depth: an integer)"
        ) from None
