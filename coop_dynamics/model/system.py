"""The system model: arms, links, motors, grasps and the shared object.

A :class:`System` is built once from a YAML file (:func:`load_system`) or a dict
(:func:`system_from_dict`), validated there, and never changed afterwards: every
algorithm of the package is a free function over it.

Conventions (the paper's, section 2):

* Each arm is a serial chain of revolute joints. Link ``i`` carries the frame of joint
  ``i``: its origin lies on the joint axis; for the planar shorthand its x axis runs
  along the link and its z axis is the joint axis.
* The pose of joint ``i``'s frame is ``T_{i-1} * origin_i * Rot(axis_i, q_i)``, with
  ``T_0`` the arm's base pose (URDF's convention). The end effector frame is the last
  link's frame times the arm's ``tool`` transform.
* The grasp is welded: the object's frame (at its centre of mass C) is fixed in each
  end-effector frame (``grasp_position`` = C in the end-effector frame).
* Units: SI throughout; angles in radians unless a key says ``_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping

import numpy as np

#: rows of a 6-D twist ``[v; w]`` / wrench ``[f; n]`` kept by each workspace
TASK_ROWS = {"planar": (0, 1, 5), "spatial": (0, 1, 2, 3, 4, 5)}


@dataclass(frozen=True)
class Motor:
    """Linear torque-speed envelope of a DC motor (paper eq. 36).

    Attributes:
        stall_torque: tau_s, N m (> 0).
        no_load_speed: omega_s, rad/s (> 0).
    """

    stall_torque: float
    no_load_speed: float


@dataclass(frozen=True)
class Link:
    """One revolute joint and the rigid link it moves.

    Attributes:
        joint_name: name of the joint (unique in the system).
        origin_position: joint origin in the previous link's frame (or the base frame), m.
        origin_rotation: orientation of the joint frame at q = 0 in the previous frame.
        axis: unit joint axis in the joint frame.
        mass: link mass, kg.
        com: centre of mass in the joint frame, m.
        inertia: inertia tensor about the COM in the joint frame, kg m^2.
    """

    joint_name: str
    origin_position: np.ndarray
    origin_rotation: np.ndarray
    axis: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class Arm:
    """A serial arm of revolute joints grasping the object.

    Attributes:
        name: arm name (topic namespace in ROS).
        base_position, base_rotation: base frame in the world.
        links: the links from base to tip.
        tool_position, tool_rotation: end-effector frame in the last link's frame.
        motors: one :class:`Motor` per joint.
        grasp_position: object centre C in the end-effector frame, m.
        grasp_rotation: object frame orientation in the end-effector frame.
        position_limits: ``(n, 2)`` joint position limits [lower, upper], rad (a URDF's ``<limit lower upper>``,
            a YAML arm's ``limits``/``limits_deg``); None: no limits (``-inf``, ``inf``).
    """

    name: str
    base_position: np.ndarray
    base_rotation: np.ndarray
    links: tuple[Link, ...]
    tool_position: np.ndarray
    tool_rotation: np.ndarray
    motors: tuple[Motor, ...]
    grasp_position: np.ndarray
    grasp_rotation: np.ndarray
    position_limits: np.ndarray | None = None

    @property
    def dof(self) -> int:
        return len(self.links)

    @property
    def lower_limits(self) -> np.ndarray:
        """Joint position lower limits, rad (``-inf`` where none)."""
        return np.full(self.dof, -np.inf) if self.position_limits is None else self.position_limits[:, 0]

    @property
    def upper_limits(self) -> np.ndarray:
        """Joint position upper limits, rad (``inf`` where none)."""
        return np.full(self.dof, np.inf) if self.position_limits is None else self.position_limits[:, 1]

    def with_grasp(self, grasp_position: np.ndarray, grasp_rotation: np.ndarray) -> "Arm":
        """The same arm holding the object at another grasp."""
        return Arm(
            self.name,
            self.base_position,
            self.base_rotation,
            self.links,
            self.tool_position,
            self.tool_rotation,
            self.motors,
            grasp_position,
            grasp_rotation,
            self.position_limits,
        )

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(link.joint_name for link in self.links)


@dataclass(frozen=True)
class RigidObject:
    """The shared object (paper eq. 11).

    Attributes:
        mass: m_c, kg.
        inertia: K_c about C in the object frame, kg m^2.
        box: box dimensions (m) if the object was given as a box, for display.
    """

    mass: float
    inertia: np.ndarray
    box: tuple[float, float, float] | None = None

    def with_mass(self, mass: float, payload: str = "object") -> "RigidObject":
        """The object carrying a different payload.

        Args:
            mass: the new payload value, kg.
            payload: ``"object"`` - ``mass`` is the object's whole mass, geometry fixed, so the
                inertia scales with it; ``"point"`` - ``mass`` is a point mass added at C.
        """
        if payload == "object":
            scale = mass / self.mass if self.mass > 0 else 0.0
            return RigidObject(mass, self.inertia * scale, self.box)
        if payload == "point":
            return RigidObject(self.mass + mass, self.inertia, self.box)
        raise ValueError(f"payload must be 'object' or 'point', not {payload!r}")


@dataclass(frozen=True)
class System:
    """r arms rigidly holding one object: the closed kinematic chain.

    Attributes:
        name: a label.
        arms: the arms, in order (arm 1 is the paper's reference arm).
        obj: the shared object.
        gravity: gravity acceleration vector in the world, m/s^2.
        workspace: ``"planar"`` (task space x, y, theta_z) or ``"spatial"`` (6-D).
        initial_positions: joint angles at t = 0, all arms stacked, rad.
        initial_velocities: joint rates at t = 0, rad/s.
        constant_torques: the torques ``coop-dynamics simulate`` applies by default, N m.
        payload: what "payload" means for the capacity: ``"object"`` or ``"point"``.
        source: file the system was loaded from.
        notes: free-text documented choices from the file.
    """

    name: str
    arms: tuple[Arm, ...]
    obj: RigidObject
    gravity: np.ndarray
    workspace: str
    initial_positions: np.ndarray
    initial_velocities: np.ndarray
    constant_torques: np.ndarray
    payload: str = "object"
    source: str | None = None
    notes: Mapping[str, str] = field(default_factory=dict)

    @cached_property
    def dof(self) -> int:
        """Total number of joints N."""
        return sum(arm.dof for arm in self.arms)

    @cached_property
    def task_dim(self) -> int:
        """d: 3 in the plane, 6 in space."""
        return len(TASK_ROWS[self.workspace])

    @cached_property
    def task_rows(self) -> tuple[int, ...]:
        return TASK_ROWS[self.workspace]

    @cached_property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(n for arm in self.arms for n in arm.joint_names)

    @cached_property
    def arm_slices(self) -> tuple[slice, ...]:
        """Slice of each arm's joints in the stacked joint vector."""
        out, start = [], 0
        for arm in self.arms:
            out.append(slice(start, start + arm.dof))
            start += arm.dof
        return tuple(out)

    @cached_property
    def motors(self) -> tuple[Motor, ...]:
        return tuple(m for arm in self.arms for m in arm.motors)

    @cached_property
    def stall_torques(self) -> np.ndarray:
        out = np.array([m.stall_torque for m in self.motors])
        out.setflags(write=False)
        return out

    @cached_property
    def lower_limits(self) -> np.ndarray:
        """Joint position lower limits of all arms, rad (``-inf`` where none)."""
        out = np.concatenate([arm.lower_limits for arm in self.arms])
        out.setflags(write=False)
        return out

    @cached_property
    def upper_limits(self) -> np.ndarray:
        """Joint position upper limits of all arms, rad (``inf`` where none)."""
        out = np.concatenate([arm.upper_limits for arm in self.arms])
        out.setflags(write=False)
        return out

    @cached_property
    def no_load_speeds(self) -> np.ndarray:
        out = np.array([m.no_load_speed for m in self.motors])
        out.setflags(write=False)
        return out

    def with_object(self, obj: RigidObject) -> "System":
        """The same system holding another object (e.g. a different payload)."""
        return System(
            self.name,
            self.arms,
            obj,
            self.gravity,
            self.workspace,
            self.initial_positions,
            self.initial_velocities,
            self.constant_torques,
            self.payload,
            self.source,
            self.notes,
        )
