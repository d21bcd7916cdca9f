"""The recorder's topics: the system's (per arm and team-wide), in the recorder's namespace, and the message
packages whose types it may import for a discovered topic. No ROS import (the classes are imported by name).
"""

from __future__ import annotations

import importlib
from typing import Iterable

#: per-arm topics of the system and their types (architecture.md, "ROS interface")
ARM_TOPICS = {
    "joint_states": "sensor_msgs/msg/JointState",
    "effort_commands": "std_msgs/msg/Float64MultiArray",
}
#: system-wide topics and their types
SYSTEM_TOPICS = {
    "/object/reference": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/object/internal_wrench": "geometry_msgs/msg/WrenchStamped",
    "/object/state": "nav_msgs/msg/Odometry",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}


#: the team-wide topics that stay at the root whatever the namespace (the nodes publish them absolute)
ROOT_TOPICS = ("/diagnostics", "/clock")


def in_namespace(topic: str, namespace: str = "") -> str:
    """``topic`` as the team's nodes in ``namespace`` name it: relative ones (and every system topic but
    :data:`ROOT_TOPICS`) under the namespace, e.g. ``/object/state`` -> ``/team1/object/state``."""
    ns = namespace.rstrip("/")
    if not ns or topic in ROOT_TOPICS:
        return topic if topic.startswith("/") else "/" + topic
    return f"{ns}/{topic.lstrip('/')}"


def system_topics(arm_names: Iterable[str], namespace: str = "") -> dict[str, str]:
    """Topic -> type of every topic of the system, for the given arm names (config order), in ``namespace``
    (every topic but /clock and /diagnostics is relative in the nodes, so a namespace moves it)."""
    topics = {f"/{arm}/{suffix}": msgtype for arm in arm_names for suffix, msgtype in ARM_TOPICS.items()}
    topics.update(SYSTEM_TOPICS)
    return {in_namespace(t, namespace): msgtype for t, msgtype in topics.items()}


#: the message packages the ROS 2 wheels provide (requirements/ros.txt): the only Python modules
#: the recorder imports for a discovered topic's type; a topic of any other type is skipped
KNOWN_MESSAGE_PACKAGES = frozenset(
    {
        "action_msgs",
        "actionlib_msgs",
        "builtin_interfaces",
        "diagnostic_msgs",
        "geometry_msgs",
        "lifecycle_msgs",
        "nav_msgs",
        "rcl_interfaces",
        "rosgraph_msgs",
        "sensor_msgs",
        "service_msgs",
        "shape_msgs",
        "std_msgs",
        "std_srvs",
        "stereo_msgs",
        "trajectory_msgs",
        "type_description_interfaces",
        "unique_identifier_msgs",
        "visualization_msgs",
    }
)


class UnknownMessageTypeError(ValueError):
    """A topic's type is outside :data:`KNOWN_MESSAGE_PACKAGES` (or not ``pkg/msg/Type``): not imported."""


def message_class(msgtype: str) -> type:
    """Import the Python class of ``pkg/msg/Type``, for a package of :data:`KNOWN_MESSAGE_PACKAGES` only.

    Raises:
        UnknownMessageTypeError: another package, or not of the form ``pkg/msg/Type``; nothing is imported.
        ImportError, AttributeError: a known package without that type installed.
    """
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(p.isidentifier() for p in parts) or not parts[2][0].isupper():
        raise UnknownMessageTypeError(f"{msgtype!r} is not a message type name of the form pkg/msg/Type")
    pkg, ns, name = parts
    if pkg not in KNOWN_MESSAGE_PACKAGES:
        raise UnknownMessageTypeError(
            f"{msgtype} is not from a known ROS message package ({', '.join(sorted(KNOWN_MESSAGE_PACKAGES))})"
        )
    cls = getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    if not isinstance(cls, type):
        raise AttributeError(f"{msgtype} is not a message class")
    return cls


def is_hidden(topic: str) -> bool:
    return any(part.startswith("_") for part in topic.split("/"))
