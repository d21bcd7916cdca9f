"""Exception classes of msg_adapters.

Every adapter raises one of these when a message (or the numpy data meant for one)
is malformed. The error names the offending message field as a dotted path without
indices (``"position"``, ``"points.transforms.rotation"``, ``"header.stamp"``) in
``.field``, and where it applies the joint name (``.joint``) or the element / point
index (``.index``). Nodes decide what to do with it (drop, count, warn, stop);
adapters never log or publish.
"""

from __future__ import annotations


class AdapterError(ValueError):
    """Base class: a message or array does not meet an adapter's contract.

    Attributes:
        field: dotted path of the offending message field, e.g. ``"velocity"`` or
            ``"points.time_from_start"``.
        joint: joint name the problem is about, if any.
        index: index of the offending point or element, if any.
        reason: the human-readable part of the message, without the location.
    """

    def __init__(
        self,
        field: str,
        reason: str,
        *,
        joint: str | None = None,
        index: int | None = None,
    ) -> None:
        self.field = field
        self.joint = joint
        self.index = index
        self.reason = reason
        where = field
        if index is not None:
            where += f" (index {index})"
        if joint is not None:
            where += f" (joint {joint!r})"
        super().__init__(f"{where}: {reason}")

    def __reduce__(self):  # keep pickling (multiprocessing, pytest-xdist) working
        return (
            _rebuild,
            (type(self), self.field, self.reason, self.joint, self.index),
        )


def _rebuild(cls, field, reason, joint, index):  # pragma: no cover - pickling helper
    return cls(field, reason, joint=joint, index=index)


class InvalidJointState(AdapterError):
    """A ``sensor_msgs/JointState`` is unusable for the configured joints."""


class InvalidReference(AdapterError):
    """An object reference (``trajectory_msgs/MultiDOFJointTrajectory``) is malformed."""


class InvalidCommand(AdapterError):
    """An effort command (``std_msgs/Float64MultiArray``) is malformed."""


class InvalidWrench(AdapterError):
    """A wrench (``geometry_msgs/WrenchStamped``) is malformed."""


class InvalidOdometry(AdapterError):
    """An object state (``nav_msgs/Odometry``) is malformed."""


class InvalidTime(AdapterError):
    """A time stamp (float seconds or ``builtin_interfaces/Time``) is out of range."""


class InvalidDiagnostic(AdapterError):
    """A diagnostic status cannot be built (e.g. an unknown level)."""


class InvalidJointTrajectory(AdapterError):
    """A joint trajectory (``trajectory_msgs/JointTrajectory``) is unusable for the configured joints."""
