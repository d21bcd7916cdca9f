"""Loading a :class:`System` from YAML or a mapping, validated once (see :mod:`coop_dynamics.model.system`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from coop_dynamics.errors import ConfigError
from coop_dynamics.model.reader import Reader, read_angles, read_limits, read_mass_properties, read_motors, read_pose
from coop_dynamics.model.system import Arm, Link, RigidObject, System

_ARM_KEYS = (
    "name",
    "base",
    "joints",
    "links",
    "tool",
    "motors",
    "initial_positions",
    "initial_positions_deg",
    "initial_velocities",
    "initial_velocities_deg",
    "constant_torques",
    "grasp",
    "limits",
    "limits_deg",
)
_LINK_KEYS = ("length", "origin", "axis", "box", "density", "mass", "com", "inertia")
_OBJECT_KEYS = ("box", "density", "mass", "com", "inertia")
#: most arms and joints per arm a config may have: the compiled kernel's MAXR and MAXN
#: (``dynamics/csrc/kernel.h``; ``dynamics.kernel.MAX_ARMS``, ``MAX_JOINTS_PER_ARM``)
MAX_ARMS = 8
MAX_JOINTS_PER_ARM = 16


def _arm(
    r: Reader, density: float | None, names_seen: set[str], robot_description: str | None = None
) -> tuple[Arm, np.ndarray, np.ndarray, np.ndarray, bool]:
    if r.has("urdf"):  # links, tool and motors from a URDF file (relative to the YAML's folder) or text
        from coop_dynamics.model.urdf_entry import arm_entry  # local: urdf imports model

        return arm_entry(r, names_seen, robot_description)
    r.check_keys(_ARM_KEYS)
    name = r.string("name")
    if not name.replace("_", "").isalnum() or not name[0].isalpha():
        raise r.error(f"must be a valid ROS name (letters, digits, _; starting with a letter), got {name!r}", "name")
    base_p, base_r = read_pose(r, "base")
    links_r = r.child("links")
    if not isinstance(links_r.data, list) or not links_r.data:
        raise links_r.error("must be a non-empty list of links")
    n = len(links_r.data)
    if n > MAX_JOINTS_PER_ARM:
        raise links_r.error(f"has {n} links; at most {MAX_JOINTS_PER_ARM} per arm are supported")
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
            op, orot = read_pose(lr, "origin")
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
        mass, com, inertia, _ = read_mass_properties(lr, density, length)
        jn = joints[i]
        if jn in names_seen:
            raise r.error(f"joint name {jn!r} is used twice", "joints")
        names_seen.add(jn)
        links.append(Link(jn, op, orot, axis / norm, mass, com, inertia))
        prev_length = length
    if r.has("tool"):
        tool_p, tool_r = read_pose(r, "tool")
    elif prev_length is not None:
        tool_p, tool_r = np.array([prev_length, 0.0, 0.0]), np.eye(3)
    else:
        raise r.error("needs a tool pose (the last link has no length)", "tool")
    motors = read_motors(r, n)
    q0 = read_angles(r, "initial_positions", n)
    if q0 is None:
        q0 = np.zeros(n)
    dq0 = read_angles(r, "initial_velocities", n)
    if dq0 is None:
        dq0 = np.zeros(n)
    tau = r.vector("constant_torques", n, [0.0] * n)
    derive = True
    gp, gr = np.zeros(3), np.eye(3)
    if r.has("grasp"):
        derive = False
        gp, gr = read_pose(r, "grasp")
    arm = Arm(name, base_p, base_r, tuple(links), tool_p, tool_r, tuple(motors), gp, gr, read_limits(r, n))
    return arm, q0, dq0, tau, derive


def system_from_dict(
    data: Mapping[str, Any],
    source: str | None = None,
    loop_tolerance: float = 1e-9,
    robot_description: str | None = None,
) -> System:
    """Build and validate a :class:`System` from a parsed YAML mapping.

    Args:
        robot_description: URDF text for the arms given as ``urdf: {source: robot_description}``
            (:mod:`coop_dynamics.model.urdf_entry`), e.g. what a node received on that topic.

    Raises:
        RobotDescriptionRequired: such an arm, and no ``robot_description`` given.
        ConfigError: naming the key path of the first problem found (in the URDF text: its element).
    """
    from coop_dynamics.model.kinematics import end_effector_poses  # local: kinematics imports model

    r = Reader(data, "", source)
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
    if len(arms_r.data) > MAX_ARMS:
        raise arms_r.error(f"has {len(arms_r.data)} arms; at most {MAX_ARMS} are supported")
    names: set[str] = set()
    arms, q0s, dq0s, taus, derives = [], [], [], [], []
    arm_names: set[str] = set()
    for i in range(len(arms_r.data)):
        arm, q0, dq0, tau, derive = _arm(arms_r.child(i), density, names, robot_description)
        if arm.dof > MAX_JOINTS_PER_ARM:
            raise arms_r.child(i).error(f"has {arm.dof} joints; at most {MAX_JOINTS_PER_ARM} per arm are supported")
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
    mass, com, inertia, box = read_mass_properties(obj_r, density, None)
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
            raise r.error(
                "must be 'midpoint' (object centre at the mean of the end-effector origins) when an arm gives no grasp",
                "grasps",
            )
        tmp = System(
            name, tuple(arms), obj, gravity, workspace, q0, dq0, np.concatenate(taus), payload, source, dict(notes)
        )
        poses = end_effector_poses(tmp, q0)
        centre = np.mean([p for p, _ in poses], axis=0)
        new_arms = []
        for arm, derive, (p, rot) in zip(arms, derives, poses):
            if derive:
                arm = arm.with_grasp(rot.T @ (centre - p), rot.T)
            new_arms.append(arm)
        arms = new_arms
    system = System(
        name,
        tuple(arms),
        obj,
        gravity,
        workspace,
        q0,
        dq0,
        np.concatenate(taus),
        payload,
        source,
        {str(k): str(v) for k, v in dict(notes).items()},
    )
    from coop_dynamics.model.kinematics import loop_closure_error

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


def load_system(path: str | Path, loop_tolerance: float = 1e-9, robot_description: str | None = None) -> System:
    """Load and validate a system description from a YAML file (``robot_description``: see
    :func:`system_from_dict`).

    Raises:
        RobotDescriptionRequired: an arm takes its URDF from robot_description and none was given.
        ConfigError: the file is unreadable, not YAML, or holds a bad value (message names the key).
    """
    from coop_dynamics.model.safe_yaml import load_yaml_file

    path = Path(path)
    data = load_yaml_file(path)
    if not isinstance(data, Mapping):
        raise ConfigError("<root>", "the file must hold a YAML mapping", str(path))
    return system_from_dict(data, str(path), loop_tolerance, robot_description)


def config_arm_names(path: str | Path) -> list[str]:
    """The arm names of a system YAML, read without building the system (no URDF is needed).

    Raises:
        ConfigError: unreadable file, no list of arms, an arm without a string name.
    """
    from coop_dynamics.model.safe_yaml import load_yaml_file

    data = load_yaml_file(Path(path))
    r = Reader(data, "", str(path))
    r.require_mapping()
    out = []
    for a in r.child("arms").items("arms"):
        a.require_mapping()
        out.append(a.string("name"))
    return out


def default_config_path() -> Path:
    """The paper's example: the installed ``share/coop_dynamics/config/paper.yaml`` or the source tree's."""
    import os
    import sys

    candidates = [Path(__file__).resolve().parents[2] / "config" / "paper.yaml"]  # the source tree's
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]:
        if prefix:
            candidates.append(Path(prefix) / "share" / "coop_dynamics" / "config" / "paper.yaml")
            candidates.append(Path(prefix) / "config" / "paper.yaml")
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError("config/paper.yaml not found (neither in the source tree nor in share/coop_dynamics)")
