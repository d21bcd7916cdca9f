"""ROS 2 messages ⇄ numpy, with validation: the glue between rclpy nodes and coop_dynamics.

One small function (or, for joint states, one mapper object) per message direction. Every
malformed input raises a subclass of ``AdapterError`` (a ``ValueError``) whose ``.field``
names the offending message field; adapters never log or publish — nodes decide the
policy. No physics here, and no ``coop_dynamics`` import.
"""

from __future__ import annotations

from msg_adapters.commands import effort_command_msg, effort_from_msg
from msg_adapters.diagnostics import (
    LEVELS,
    diagnostic_array,
    diagnostic_status,
    format_value,
    status_values,
)
from msg_adapters.errors import (
    AdapterError,
    InvalidCommand,
    InvalidDiagnostic,
    InvalidJointState,
    InvalidJointTrajectory,
    InvalidOdometry,
    InvalidReference,
    InvalidTime,
    InvalidWrench,
)
from msg_adapters.joint_state import (
    MAX_ABS_POSITION,
    MAX_ABS_VELOCITY,
    MAX_JOINT_STATE_BYTES,
    JointStateMapper,
    joint_state_from_cdr,
    joint_state_msg,
)
from msg_adapters.joint_trajectory import (
    MAX_JOINT_TRAJECTORY_POINTS,
    joint_trajectory_from_msg,
    joint_trajectory_msg,
)
from msg_adapters.markers import marker_array, marker_msg, transform_msg
from msg_adapters.odometry import ObjectState, odometry_from_msg, odometry_msg
from msg_adapters.reference_cdr import reference_from_cdr
from msg_adapters.time import from_duration_msg, from_time_msg, to_duration_msg, to_time_msg
from msg_adapters.trajectory import (
    QUATERNION_NORM_TOLERANCE,
    ObjectReference,
    ReferenceSample,
    reference_from_msg,
    reference_msg,
)
from msg_adapters.wrench import StampedWrench, wrench_from_msg, wrench_stamped_msg

__all__ = [
    "LEVELS",
    "MAX_ABS_POSITION",
    "MAX_ABS_VELOCITY",
    "MAX_JOINT_STATE_BYTES",
    "MAX_JOINT_TRAJECTORY_POINTS",
    "QUATERNION_NORM_TOLERANCE",
    "AdapterError",
    "InvalidCommand",
    "InvalidDiagnostic",
    "InvalidJointState",
    "InvalidJointTrajectory",
    "InvalidOdometry",
    "InvalidReference",
    "InvalidTime",
    "InvalidWrench",
    "JointStateMapper",
    "ObjectReference",
    "ObjectState",
    "ReferenceSample",
    "StampedWrench",
    "diagnostic_array",
    "diagnostic_status",
    "effort_command_msg",
    "effort_from_msg",
    "format_value",
    "from_duration_msg",
    "from_time_msg",
    "joint_state_from_cdr",
    "joint_state_msg",
    "joint_trajectory_from_msg",
    "joint_trajectory_msg",
    "marker_array",
    "marker_msg",
    "odometry_from_msg",
    "odometry_msg",
    "reference_from_cdr",
    "reference_from_msg",
    "reference_msg",
    "status_values",
    "to_duration_msg",
    "to_time_msg",
    "transform_msg",
    "wrench_from_msg",
    "wrench_stamped_msg",
]
