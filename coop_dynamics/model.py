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

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import ConfigError
from .rotations import rpy_to_matrix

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

    @property
    def dof(self) -> int:
        return len(self.links)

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
    def no_load_speeds(self) -> np.ndarray:
        out = np.array([m.no_load_speed for m in self.motors])
        out.setflags(write=False)
        return out

    def with_object(self, obj: RigidObject) -> "System":
        """The same system holding another object (e.g. a different payload)."""
        return System(
            self.name, self.arms, obj, self.gravity, self.workspace, self.initial_positions,
            self.initial_velocities, self.constant_torques, self.payload, self.source, self.notes,
        )


# --------------------------------------------------------------------------- loading


class _Reader:
    """Typed access to a nested mapping, raising :class:`ConfigError` with the key path."""

    def __init__(self, data: Any, path: str, source: str | None) -> None:
        self.data, self.path, self.source = data, path, source

    def error(self, message: str, key: str | None = None) -> ConfigError:
        where = self.path if key is None else (f"{self.path}.{key}" if self.path else key)
        return ConfigError(where or "<root>", message, self.source)

    def child(self, key: str | int) -> "_Reader":
        if isinstance(key, int):
            return _Reader(self.data[key], f"{self.path}[{key}]", self.source)
        return _Reader(self.get(key), f"{self.path}.{key}" if self.path else key, self.source)

    def check_keys(self, allowed: Sequence[str]) -> None:
        """Reject keys not in ``allowed`` (a typo must not be silently ignored)."""
        self.require_mapping()
        for k in self.data:
            if k not in allowed:
                raise self.error(f"unknown key (expected one of {', '.join(sorted(allowed))})", str(k))

    def has(self, key: str) -> bool:
        return isinstance(self.data, Mapping) and key in self.data

    def require_mapping(self) -> None:
        if not isinstance(self.data, Mapping):
            raise self.error(f"must be a mapping, got {type(self.data).__name__}")

    def get(self, key: str, default: Any = ..., ) -> Any:
        self.require_mapping()
        if key not in self.data:
            if default is ...:
                raise self.error("missing required key", key)
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., positive: bool = False, nonneg: bool = False) -> float:
        value = self.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"must be a number, got {value!r}", key)
        value = float(value)
        if not math.isfinite(value):
            raise self.error(f"must be finite, got {value!r}", key)
        if positive and value <= 0:
            raise self.error(f"must be > 0, got {value!r}", key)
        if nonneg and value < 0:
            raise self.error(f"must be >= 0, got {value!r}", key)
        return value

    def vector(self, key: str, length: int | None, default: Any = ...) -> np.ndarray:
        value = self.get(key, default)
        if not isinstance(value, (list, tuple)) or isinstance(value, str):
            raise self.error(f"must be a list of numbers, got {value!r}", key)
        if length is not None and len(value) != length:
            raise self.error(f"must have {length} entries, got {len(value)}", key)
        out = []
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise self.error(f"must hold numbers only, got {item!r}", key)
            if not math.isfinite(float(item)):
                raise self.error(f"must hold finite numbers, got {item!r}", key)
            out.append(float(item))
        return np.array(out)

    def string(self, key: str, default: Any = ..., choices: Sequence[str] | None = None) -> str:
        value = self.get(key, default)
        if not isinstance(value, str):
            raise self.error(f"must be a string, got {value!r}", key)
        if choices is not None and value not in choices:
            raise self.error(f"must be one of {', '.join(choices)}; got {value!r}", key)
        return value


def _pose(r: _Reader, key: str) -> tuple[np.ndarray, np.ndarray]:
    """Read ``{xyz: [...], rpy: [...]}`` (both optional) as (position, rotation)."""
    if not r.has(key):
        return np.zeros(3), np.eye(3)
    p = r.child(key)
    p.require_mapping()
    for k in p.data:
        if k not in ("xyz", "rpy", "rpy_deg"):
            raise p.error("unknown key (expected xyz, rpy or rpy_deg)", str(k))
    xyz = p.vector("xyz", 3, [0.0, 0.0, 0.0])
    if p.has("rpy_deg"):
        rpy = np.radians(p.vector("rpy_deg", 3))
    else:
        rpy = p.vector("rpy", 3, [0.0, 0.0, 0.0])
    return xyz, rpy_to_matrix(rpy)


def box_inertia(mass: float, dims: np.ndarray) -> np.ndarray:
    """Inertia tensor of a uniform box about its centre, axes along its edges, kg m^2."""
    a, b, c = dims
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def _inertia(r: _Reader, key: str) -> np.ndarray:
    vals = r.vector(key, None)
    if len(vals) == 3:
        tensor = np.diag(vals)
    elif len(vals) == 6:
        ixx, iyy, izz, ixy, ixz, iyz = vals
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    else:
        raise r.error("must be [ixx, iyy, izz] or [ixx, iyy, izz, ixy, ixz, iyz]", key)
    eig = np.linalg.eigvalsh(tensor)
    if eig[0] < -1e-12:
        raise r.error("is not positive semi-definite", key)
    if eig[0] + eig[1] < eig[2] - 1e-9 * max(1.0, eig[2]):
        raise r.error("violates the triangle inequality of principal moments (physically impossible)", key)
    return tensor


def _mass_properties(r: _Reader, default_density: float | None, length: float | None) -> tuple[float, np.ndarray, np.ndarray, tuple | None]:
    """mass, com, inertia (about COM) from explicit values or a box shape + density."""
    if r.has("box"):
        dims = r.vector("box", 3)
        if np.any(dims <= 0):
            raise r.error("box dimensions must be > 0", "box")
        if r.has("density"):
            density = r.number("density", positive=True)
        elif default_density is not None:
            density = default_density
        else:
            raise r.error("a box needs a density (here or at the top level)", "density")
        mass = density * float(np.prod(dims))
        if r.has("mass"):
            raise r.error("give either mass or box + density, not both", "mass")
        default_com = [length / 2.0, 0.0, 0.0] if length is not None else [0.0, 0.0, 0.0]
        com = r.vector("com", 3, default_com)
        return mass, com, box_inertia(mass, dims), tuple(float(x) for x in dims)
    mass = r.number("mass", positive=True)
    default_com = [length / 2.0, 0.0, 0.0] if length is not None else ...
    com = r.vector("com", 3, default_com)
    inertia = _inertia(r, "inertia")
    return mass, com, inertia, None


def _angles(r: _Reader, key: str, n: int) -> np.ndarray | None:
    if r.has(key + "_deg"):
        return np.radians(r.vector(key + "_deg", n))
    if r.has(key):
        return r.vector(key, n)
    return None


_ARM_KEYS = ("name", "base", "joints", "links", "tool", "motors", "initial_positions", "initial_positions_deg",
             "initial_velocities", "initial_velocities_deg", "constant_torques", "grasp")
_LINK_KEYS = ("length", "origin", "axis", "box", "density", "mass", "com", "inertia")
_MOTOR_KEYS = ("stall_torque", "no_load_speed")
_OBJECT_KEYS = ("box", "density", "mass", "com", "inertia")


def _arm(r: _Reader, density: float | None, names_seen: set[str]) -> tuple[Arm, np.ndarray, np.ndarray, np.ndarray, bool]:
    if r.has("urdf"):  # links, tool and motors from a URDF file (relative to the YAML's folder)
        from .urdf import arm_entry  # local: urdf imports model

        return arm_entry(r, names_seen)
    r.check_keys(_ARM_KEYS)
    name = r.string("name")
    if not name.replace("_", "").isalnum() or not name[0].isalpha():
        raise r.error(f"must be a valid ROS name (letters, digits, _; starting with a letter), got {name!r}", "name")
    base_p, base_r = _pose(r, "base")
    links_r = r.child("links")
    if not isinstance(links_r.data, list) or not links_r.data:
        raise links_r.error("must be a non-empty list of links")
    n = len(links_r.data)
    joints = r.get("joints", None)
    if joints is not None:
        if not isinstance(joints, list) or len(joints) != n or not all(isinstance(j, str) for j in joints):
            raise r.error(f"must be a list of {n} joint names (one per link)", "joints")
    else:
        joints = [f"{name}_joint{i + 1}" for i in range(n)]
    links = []
    prev_length: float | None = None
    for i in range(n):
        lr = links_r.child(i)
        lr.check_keys(_LINK_KEYS)
        length = lr.number("length", positive=True) if lr.has("length") else None
        if lr.has("origin"):
            op, orot = _pose(lr, "origin")
        elif i == 0:
            op, orot = np.zeros(3), np.eye(3)
        elif prev_length is not None:
            op, orot = np.array([prev_length, 0.0, 0.0]), np.eye(3)
        else:
            raise lr.error("needs an origin (the previous link has no length)", "origin")
        axis = lr.vector("axis", 3, [0.0, 0.0, 1.0])
        norm = np.linalg.norm(axis)
        if norm < 1e-9:
            raise lr.error("joint axis must be non-zero", "axis")
        mass, com, inertia, _ = _mass_properties(lr, density, length)
        jn = joints[i]
        if jn in names_seen:
            raise r.error(f"joint name {jn!r} is used twice", "joints")
        names_seen.add(jn)
        links.append(Link(jn, op, orot, axis / norm, mass, com, inertia))
        prev_length = length
    if r.has("tool"):
        tool_p, tool_r = _pose(r, "tool")
    elif prev_length is not None:
        tool_p, tool_r = np.array([prev_length, 0.0, 0.0]), np.eye(3)
    else:
        raise r.error("needs a tool pose (the last link has no length)", "tool")
    motors_r = r.child("motors")
    if not isinstance(motors_r.data, list) or len(motors_r.data) != n:
        raise motors_r.error(f"must be a list of {n} motors (one per joint)")
    motors = []
    for i in range(n):
        mr = motors_r.child(i)
        mr.check_keys(_MOTOR_KEYS)
        motors.append(Motor(mr.number("stall_torque", positive=True), mr.number("no_load_speed", positive=True)))
    q0 = _angles(r, "initial_positions", n)
    if q0 is None:
        q0 = np.zeros(n)
    dq0 = _angles(r, "initial_velocities", n)
    if dq0 is None:
        dq0 = np.zeros(n)
    tau = r.vector("constant_torques", n, [0.0] * n)
    derive = True
    gp, gr = np.zeros(3), np.eye(3)
    if r.has("grasp"):
        derive = False
        gp, gr = _pose(r, "grasp")
    arm = Arm(name, base_p, base_r, tuple(links), tool_p, tool_r, tuple(motors), gp, gr)
    return arm, q0, dq0, tau, derive


def system_from_dict(data: Mapping[str, Any], source: str | None = None, loop_tolerance: float = 1e-9) -> System:
    """Build and validate a :class:`System` from a parsed YAML mapping.

    Raises:
        ConfigError: naming the key path of the first problem found.
    """
    from .kinematics import end_effector_poses  # local: kinematics imports model

    r = _Reader(data, "", source)
    r.require_mapping()
    known = {"name", "workspace", "gravity", "density", "arms", "object", "grasps", "payload", "notes"}
    for key in data:
        if key not in known:
            raise r.error(f"unknown key (expected one of {', '.join(sorted(known))})", str(key))
    name = r.string("name", "system")
    workspace = r.string("workspace", "spatial", choices=("planar", "spatial"))
    gravity = r.vector("gravity", 3, [0.0, 0.0, -9.81])
    density = r.number("density", positive=True) if r.has("density") else None
    arms_r = r.child("arms")
    if not isinstance(arms_r.data, list) or len(arms_r.data) < 2:
        raise arms_r.error("must be a list of at least 2 arms (a closed chain needs r >= 2)")
    names: set[str] = set()
    arms, q0s, dq0s, taus, derives = [], [], [], [], []
    arm_names: set[str] = set()
    for i in range(len(arms_r.data)):
        arm, q0, dq0, tau, derive = _arm(arms_r.child(i), density, names)
        if arm.name in arm_names:
            raise arms_r.child(i).error(f"arm name {arm.name!r} is used twice", "name")
        arm_names.add(arm.name)
        arms.append(arm)
        q0s.append(q0)
        dq0s.append(dq0)
        taus.append(tau)
        derives.append(derive)
    obj_r = r.child("object")
    obj_r.check_keys(_OBJECT_KEYS)
    mass, com, inertia, box = _mass_properties(obj_r, density, None)
    if np.linalg.norm(com) > 0:
        raise obj_r.error("the object frame is at its centre of mass; com must be [0, 0, 0]", "com")
    obj = RigidObject(mass, inertia, box)
    payload = r.string("payload", "object", choices=("object", "point"))
    notes = r.get("notes", {})
    if not isinstance(notes, Mapping):
        raise r.error("must be a mapping of documented choices", "notes")
    q0 = np.concatenate(q0s)
    dq0 = np.concatenate(dq0s)

    if workspace == "planar":
        for i, arm in enumerate(arms):
            for j, link in enumerate(arm.links):
                axis_world = arm.base_rotation @ link.origin_rotation @ link.axis
                if abs(abs(axis_world[2]) - 1.0) > 1e-9:
                    raise ConfigError(
                        f"arms[{i}].links[{j}].axis", "a planar workspace needs every joint axis along world z", source
                    )

    # grasps: derive from the initial configuration where not given
    grasp_mode = r.get("grasps", "derive" if any(derives) else "given")
    if any(derives):
        if grasp_mode not in ("derive", "midpoint"):
            raise r.error("must be 'midpoint' (object centre at the mean of the end-effector origins) "
                          "when an arm gives no grasp", "grasps")
        tmp = System(name, tuple(arms), obj, gravity, workspace, q0, dq0, np.concatenate(taus), payload, source, dict(notes))
        poses = end_effector_poses(tmp, q0)
        centre = np.mean([p for p, _ in poses], axis=0)
        new_arms = []
        for arm, derive, (p, rot) in zip(arms, derives, poses):
            if derive:
                arm = Arm(arm.name, arm.base_position, arm.base_rotation, arm.links, arm.tool_position,
                          arm.tool_rotation, arm.motors, rot.T @ (centre - p), rot.T)
            new_arms.append(arm)
        arms = new_arms
    system = System(name, tuple(arms), obj, gravity, workspace, q0, dq0, np.concatenate(taus), payload, source,
                    {str(k): str(v) for k, v in dict(notes).items()})
    from .kinematics import loop_closure_error

    err = loop_closure_error(system, q0)
    if err > loop_tolerance:
        raise ConfigError(
            "arms[*].initial_positions",
            f"the initial configuration does not close the loop through the object: "
            f"grasp frames disagree by {err:.3g} (tolerance {loop_tolerance:g}); "
            "check base poses, link lengths, grasp offsets and initial angles",
            source,
        )
    return system


def load_system(path: str | Path, loop_tolerance: float = 1e-9) -> System:
    """Load and validate a system description from a YAML file.

    Raises:
        ConfigError: the file is unreadable, not YAML, or holds a bad value (message names the key).
    """
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError("<file>", f"cannot read the file ({exc.strerror or exc})", str(path)) from None
    except UnicodeDecodeError:
        raise ConfigError("<file>", "is not a UTF-8 text file", str(path)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError("<file>", f"is not valid YAML{where}", str(path)) from None
    if not isinstance(data, Mapping):
        raise ConfigError("<root>", "the file must hold a YAML mapping", str(path))
    return system_from_dict(data, str(path), loop_tolerance)


def default_config_path() -> Path:
    """The paper's example: the installed ``share/coop_dynamics/config/paper.yaml`` or the source tree's."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / "config" / "paper.yaml"]
    import os
    import sys

    for prefix in [os.environ.get("COOP_DYNAMICS_SHARE")] + os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]:
        if prefix:
            candidates.append(Path(prefix) / "share" / "coop_dynamics" / "config" / "paper.yaml")
            candidates.append(Path(prefix) / "config" / "paper.yaml")
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError("config/paper.yaml not found (neither in the source tree nor in share/coop_dynamics)")
