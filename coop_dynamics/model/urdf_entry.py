"""The ``urdf:`` arm entry of a system YAML (ROS-free): an arm's links, tool and motors from a URDF.

::

    arms:
      - name: left
        urdf: {file: urdf/arm6.urdf, base_link: base_link, tip_link: tool0, joint_prefix: left_}
        base: {xyz: [0.0, 0.35, 0.0]}          # pose of base_link in the world
        initial_positions_deg: [...]
        grasp: ...                              # optional, as for any arm

``file`` is a path (relative: beside the YAML) or ``package://<pkg>/<path>``
(:func:`coop_dynamics.model.urdf.resolve_package_uri`). Instead of ``file``, ``source:
robot_description`` takes the URDF text a node receives on its ``robot_description`` topic
(std_msgs/String, latched, as robot_state_publisher publishes it): the YAML then only names each
arm's ``base_link``/``tip_link`` (and ``joint_prefix``), its base pose and the grasp. One text
serves every such arm: a URDF of the whole team (each arm its own links) or of one arm, used
for several with different ``joint_prefix``. :func:`coop_dynamics.model.config.load_system`
takes the text as ``robot_description=``; without it such an entry raises
:class:`~coop_dynamics.errors.RobotDescriptionRequired`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coop_dynamics.errors import ConfigError, RobotDescriptionRequired
from coop_dynamics.model.files import read_regular_file
from coop_dynamics.model.reader import Reader, read_angles, read_limits, read_motors, read_pose
from coop_dynamics.model.system import Arm
from coop_dynamics.model.urdf import (
    MAX_URDF_CHARS,
    PACKAGE_SCHEME,
    ROBOT_DESCRIPTION,
    arm_from_chain,
    read_urdf_chain,
    read_urdf_chain_text,
    resolve_package_uri,
)

_URDF_ARM_KEYS = (
    "name",
    "urdf",
    "base",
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
_URDF_KEYS = ("file", "source", "base_link", "tip_link", "joint_prefix")
#: the one ``urdf: {source: ...}`` there is: the URDF text a node receives on its ``robot_description`` topic
SOURCES = (ROBOT_DESCRIPTION,)


#: largest URDF file read as a robot description: the same bound as a URDF text (one with its meshes
#: referenced, not inlined, is far smaller)
MAX_URDF_BYTES = MAX_URDF_CHARS


def robot_description_file(path: str | Path, what: str = "--robot-description") -> str:
    """The text of a URDF file given where a node would get it from the ``robot_description`` topic
    (the CLI's and the demo's ``--robot-description FILE``; ``what`` names the option in errors).

    Raises:
        ConfigError: unreadable, not a regular file (a FIFO hung), larger than :data:`MAX_URDF_BYTES`, or
            not UTF-8 (a BOM is dropped).
    """
    try:
        data = read_regular_file(path, MAX_URDF_BYTES)
    except ConfigError as exc:
        raise ConfigError(what, f"{path}: {exc.message}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(what, f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def arm_entry(
    r: Reader, names_seen: set[str], robot_description: str | None = None
) -> tuple[Arm, np.ndarray, np.ndarray, np.ndarray, bool]:
    """An arm entry of a system YAML with ``urdf:`` instead of ``links``/``motors`` (called by the model's loader).

    Args:
        robot_description: the URDF text for ``urdf: {source: robot_description}`` (None: not given).

    Returns what ``coop_dynamics.model.config._arm`` returns: (arm, q0, dq0, constant torques, derive grasp).

    Raises:
        RobotDescriptionRequired: the entry takes its URDF from robot_description and none was given.
        ConfigError: anything else, naming the key (and the URDF element).
    """
    r.require_mapping()
    for k in r.data:
        if k not in _URDF_ARM_KEYS:
            hint = " (a URDF arm takes its links from the file)" if k in ("links", "joints", "tool") else ""
            raise r.error(f"unknown key{hint} (expected one of {', '.join(sorted(_URDF_ARM_KEYS))})", str(k))
    name = r.string("name")
    if not name.replace("_", "").isalnum() or not name[0].isalpha():
        raise r.error(f"must be a valid ROS name (letters, digits, _; starting with a letter), got {name!r}", "name")
    u = r.child("urdf")
    u.check_keys(_URDF_KEYS)
    if u.has("file") == u.has("source"):
        raise u.error(
            "give the URDF either as file: (a path or package:// URI) or as source: robot_description "
            "(the text robot_state_publisher publishes), not both or neither"
        )
    file: Path | None = None
    if u.has("source"):
        u.string("source", choices=SOURCES)
        if robot_description is None:
            raise RobotDescriptionRequired(
                f"{u.path}.source",
                "this arm takes its URDF from the robot_description "
                "topic: a node waits for it; in Python pass the text "
                "(load_system(path, robot_description=text))",
                r.source,
            )
    elif (file_text := u.string("file")).startswith(PACKAGE_SCHEME):  # by package, through the install prefixes
        file = resolve_package_uri(file_text, f"{u.path}.file", r.source)
    else:
        file = Path(file_text)
        if not file.is_absolute() and r.source:
            file = Path(r.source).resolve().parent / file
    base_p, base_r = read_pose(r, "base")
    motors = read_motors(r) if r.has("motors") else None
    try:
        base_link, tip_link = u.string("base_link"), u.string("tip_link")
        chain = (
            read_urdf_chain(file, base_link, tip_link)
            if file is not None
            else read_urdf_chain_text(str(robot_description), base_link, tip_link)
        )
        arm = arm_from_chain(chain, name, motors, base_p, base_r, u.string("joint_prefix", ""))
    except ConfigError as exc:  # name the YAML entry too, keep the URDF file and its element
        text = str(exc)
        prefix = (f"{exc.source}: " if exc.source else "") + f"{exc.key}: "
        message = text[len(prefix) :] if text.startswith(prefix) else text
        raise ConfigError(
            exc.key, f"{message} (arm entry {u.path} of {r.source or 'the system description'})", exc.source
        ) from None
    for jn in arm.joint_names:
        if jn in names_seen:
            raise u.error(
                f"joint name {jn!r} is used twice (give each arm from the same file its own joint_prefix)",
                "joint_prefix",
            )
        names_seen.add(jn)
    n = arm.dof
    q0 = read_angles(r, "initial_positions", n)
    dq0 = read_angles(r, "initial_velocities", n)
    tau = r.vector("constant_torques", n, [0.0] * n)
    derive = not r.has("grasp")
    if not derive:
        gp, gr = read_pose(r, "grasp")
        arm = arm.with_grasp(gp, gr)
    if r.has("limits") or r.has("limits_deg"):  # narrower than the URDF's (e.g. a safety margin)
        arm = Arm(
            arm.name,
            arm.base_position,
            arm.base_rotation,
            arm.links,
            arm.tool_position,
            arm.tool_rotation,
            arm.motors,
            arm.grasp_position,
            arm.grasp_rotation,
            read_limits(r, n),
        )
    return arm, np.zeros(n) if q0 is None else q0, np.zeros(n) if dq0 is None else dq0, tau, derive
