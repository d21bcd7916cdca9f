"""Which object reference the control step follows, and its setpoint at a joint-state set's time.

A reference is a setpoint (one point) or a trajectory (two or more points, sampled by time). It is
*accepted* once its closed-chain IK succeeded (off the control path); the control path switches to
the accepted one at the next set. Before any reference, the object pose of the first set is held
(zero twist and acceleration).

Time base of a trajectory: it is sampled at ``t_ref = t_js - t0`` on its ``time_from_start``
axis, ``t_js`` being the newest stamp of the joint-state set and ``t0`` the reference's header
stamp if non-zero, else ``t_js`` of the first set after it was accepted (an unstamped trajectory
starts at its first point).

No ROS: a reference is any object with the fields of :class:`msg_adapters.ObjectReference`
(``t``, ``position``, ``quaternion``, twists and accelerations, ``stamp``, ``duration``,
``sample(t).vector``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.dynamics.trajectory import ObjectPath, path_rates
from coop_dynamics.model.kinematics import object_pose
from coop_dynamics.model.rotations import quaternion_matrix_of, quaternion_to_matrix, rotation_log
from coop_dynamics.model.system import System

#: the largest reference the node takes (points); a larger one is refused before it is parsed
MAX_REFERENCE_POINTS = 20_000
#: bounds of a reference's values, far beyond any arm, so that no arithmetic can overflow:
#: |position| m, |linear velocity| m/s, |angular velocity| rad/s, |linear acc.| m/s^2, |angular acc.| rad/s^2
LIMITS = {
    "position": 1e3,
    "linear_velocity": 1e2,
    "angular_velocity": 1e3,
    "linear_acceleration": 1e4,
    "angular_acceleration": 1e5,
}
#: how far (m, rad, m/s, ...) a planar system's reference may leave its plane
PLANE_TOLERANCE = 1e-6


class ReferenceRefused(ValueError):
    """A reference the control path cannot take; ``field`` names what is wrong."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def checked_reference(ref: Any, system: System) -> Any:
    """``ref`` ready for the control path, or :class:`ReferenceRefused`.

    Refuses more than :data:`MAX_REFERENCE_POINTS` points, values beyond :data:`LIMITS`, and for a
    planar system any point off the plane of the object's initial pose (z, rotation about x or y,
    or a twist with those components). A trajectory whose message carried no twists (or no
    accelerations) gets them from its poses (:func:`coop_dynamics.dynamics.trajectory.path_rates`):
    zeros would make a moving reference look like one at rest (and its capacity unbounded).
    """
    if len(ref) > MAX_REFERENCE_POINTS:
        raise ReferenceRefused("points", f"{len(ref)} points: more than {MAX_REFERENCE_POINTS}")
    if len(ref) >= 2 and not (ref.velocities_given and ref.accelerations_given):
        vel, acc = path_rates(ref.t, ref.position, quaternion_to_matrix(ref.quaternion))
        if ref.velocities_given:  # accelerations from the given velocities
            given = np.hstack([ref.linear_velocity, ref.angular_velocity])
            acc = np.gradient(given, ref.t, axis=0, edge_order=1)
            vel = given
        ref = dataclasses.replace(
            ref,
            linear_velocity=vel[:, :3],
            angular_velocity=vel[:, 3:],
            linear_acceleration=acc[:, :3],
            angular_acceleration=acc[:, 3:],
            velocities_given=True,
            accelerations_given=True,
        )
    for name, limit in LIMITS.items():
        values = getattr(ref, name)
        norms = np.linalg.norm(values, axis=1)
        if not np.all(norms <= limit):
            k = int(np.argmax(~(norms <= limit)))
            raise ReferenceRefused(f"points.{name}", f"point {k}: |{name}| = {norms[k]:.3g} beyond {limit:g}")
    if system.workspace == "planar":
        p0, r0 = object_pose(system, system.initial_positions)
        off = {
            "position z": np.abs(ref.position[:, 2] - p0[2]),
            "rotation about x, y": np.linalg.norm(
                rotation_log(quaternion_to_matrix(ref.quaternion) @ r0.T)[:, :2], axis=1
            ),
            "linear velocity z": np.abs(ref.linear_velocity[:, 2]),
            "angular velocity x, y": np.linalg.norm(ref.angular_velocity[:, :2], axis=1),
            "linear acceleration z": np.abs(ref.linear_acceleration[:, 2]),
            "angular acceleration x, y": np.linalg.norm(ref.angular_acceleration[:, :2], axis=1),
        }
        for what, dev in off.items():
            if np.any(dev > PLANE_TOLERANCE):
                k = int(np.argmax(dev > PLANE_TOLERANCE))
                raise ReferenceRefused(
                    "out_of_plane",
                    f"{system.name} moves in a plane (x, y, rotation about z): "
                    f"point {k} has {what} {dev[k]:.3g} (beyond {PLANE_TOLERANCE:g})",
                )
    return ref


Setpoint = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # position, rotation, twist, acceleration


@dataclass
class ActiveReference:
    """A reference as the control path uses it.

    ``fixed`` holds (position, rotation, twist, acceleration) for a setpoint or the initial
    hold; a trajectory is sampled from ``ref``; ``trajectory`` is its IK joint trajectory.
    """

    kind: str  # 'hold' | 'setpoint' | 'trajectory'
    ref: Any = None
    stamp: float = 0.0
    fixed: Setpoint | None = None
    trajectory: Trajectory | None = None
    ik_seconds: float = 0.0


def object_path_of(ref: Any) -> ObjectPath:
    """The :class:`ObjectPath` (what :func:`closed_chain_ik` follows) of a reference's points."""
    return ObjectPath(
        np.array(ref.t),
        np.array(ref.position),
        quaternion_to_matrix(ref.quaternion),
        np.hstack([ref.linear_velocity, ref.angular_velocity]),
        np.hstack([ref.linear_acceleration, ref.angular_acceleration]),
    )


def accepted_reference(ref: Any, trajectory: Trajectory, ik_seconds: float) -> ActiveReference:
    """The reference ``ref`` once its IK gave ``trajectory``: a setpoint if it has one point."""
    if len(ref) == 1:
        fixed = (
            ref.position[0].copy(),
            quaternion_to_matrix(ref.quaternion[0]),
            np.concatenate([ref.linear_velocity[0], ref.angular_velocity[0]]),
            np.concatenate([ref.linear_acceleration[0], ref.angular_acceleration[0]]),
        )
        return ActiveReference("setpoint", ref, ref.stamp, fixed, None, ik_seconds)
    return ActiveReference("trajectory", ref, ref.stamp, None, trajectory, ik_seconds)


#: one quaternion's matrix on Python floats, once per joint-state set (the library's conversion)
unit_quaternion_matrix = quaternion_matrix_of


class ReferenceSchedule:
    """The accepted reference (written off the control path) and the active one (the control path's)."""

    def __init__(self, system: System) -> None:
        self.system = system
        self.accepted: ActiveReference | None = None
        self.active: ActiveReference | None = None
        self._source: ActiveReference | None = None
        self.t0 = 0.0
        self.t_ref = float("nan")

    def setpoint(self, q: np.ndarray, t_js: float) -> Setpoint:
        """The object setpoint for the set at joint angles ``q``, time ``t_js`` (switching first if
        a new reference was accepted since the last set)."""
        accepted = self.accepted
        ref = self.active
        if accepted is not self._source or ref is None:
            ref = self._switch(accepted, q, t_js)
        if ref.fixed is not None:
            return ref.fixed
        self.t_ref = t_ref = t_js - self.t0
        v = ref.ref.sample(t_ref).vector
        return v[0:3], unit_quaternion_matrix(*v[3:7].tolist()), v[7:13], v[13:19]

    def _switch(self, accepted: ActiveReference | None, q: np.ndarray, t_js: float) -> ActiveReference:
        self._source = accepted
        if accepted is None:
            pos, rot = object_pose(self.system, q)
            self.active = ActiveReference("hold", fixed=(np.array(pos), np.array(rot), np.zeros(6), np.zeros(6)))
            return self.active
        self.active = accepted
        self.t0 = accepted.stamp if accepted.stamp != 0.0 else t_js
        return accepted

    def status_values(self) -> dict[str, Any]:
        """What /diagnostics reports about the references."""
        acc, active = self.accepted, self.active
        values: dict[str, Any] = {
            "active": active.kind if active is not None else "none (no joint states yet)",
            "accepted": acc.kind if acc is not None else "none",
        }
        if acc is not None and acc.ref is not None:
            values["points"] = len(acc.ref)
            values["duration_s"] = acc.ref.duration
            values["header_stamp_s"] = acc.stamp
        if active is not None and active.kind == "trajectory":
            values["t0_s"] = self.t0
            values["t_ref_s"] = self.t_ref
        if acc is not None and acc.kind == "trajectory":
            values["ik_seconds"] = acc.ik_seconds
        return values
