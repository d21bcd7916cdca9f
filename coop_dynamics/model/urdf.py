"""Arms from URDF files or text: a serial chain of revolute joints between two links (ROS-free).

A system YAML may describe an arm by a URDF instead of ``links``/``motors``: ``urdf: {file: ...,
base_link: ..., tip_link: ...}`` or ``urdf: {source: robot_description, ...}`` (the text a node
receives on that topic), read by :mod:`coop_dynamics.model.urdf_entry`. Here:
:func:`read_urdf_chain` (a file), :func:`read_urdf_chain_text` (text), :func:`arm_from_urdf`,
:func:`arm_from_chain`.

``file`` may also name a URDF by package, as ROS does: ``package://<pkg>/<path>`` is
``<prefix>/share/<pkg>/<path>`` in the first install prefix that holds ``<pkg>``
(:func:`resolve_package_uri`), e.g.
``file: package://example-robot-data/robots/panda_description/urdf/panda.urdf`` (the PyPI wheel
``example-robot-data``, on a ROS install too: rosdep has no key for it and there is no ros-jazzy package).

What is read, in the URDF's own convention, which is the model's (``T_child = T_parent *
origin * Rot(axis, q)``, see :mod:`coop_dynamics.model.system`):

* the joints from ``base_link`` down to ``tip_link``: ``revolute`` and ``continuous`` joints
  become :class:`~coop_dynamics.model.system.Link` s with the joint's ``<origin>`` as ``origin`` and its
  ``<axis>`` (default ``1 0 0``, normalised) as ``axis``; ``fixed`` joints are folded into the
  next joint's origin (or into the tool transform after the last moving joint); any other type
  (``prismatic``, ``floating``, ``planar``) is a :class:`~coop_dynamics.errors.ConfigError`
  naming the joint;
* each link's ``<inertial>``: mass, centre of mass (``origin xyz``) and the inertia tensor
  about it, given in the frame ``origin rpy`` and rotated here into the link frame
  (``R I R^T``); links rigidly attached to a chain link (fixed joints, and joints off the chain,
  which are held at 0) add their mass and inertia to it (parallel-axis theorem); what hangs
  from ``base_link`` itself is carried by the ground and ignored;
* ``tip_link``'s frame is the end effector: the fixed joints after the last moving joint give
  the ``tool`` transform;
* each joint's ``<limit effort= velocity=>`` gives its motor (stall torque = effort, no-load
  speed = velocity: at the velocity limit no torque is left, a conservative reading) unless
  motors are given; ``lower``/``upper`` are kept in :class:`UrdfChain` (``+-inf`` for
  ``continuous`` joints).

Parsed with the standard library's ``xml.etree`` (the kinematic and inertial elements are all
that is needed; no mesh, no ROS, no extra dependency). Units: SI, as in URDF.
"""

from __future__ import annotations

import math
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from coop_dynamics.errors import ConfigError
from coop_dynamics.model.files import read_regular_file
from coop_dynamics.model.rotations import rpy_to_matrix
from coop_dynamics.model.system import Arm, Link, Motor

MOVING = ("revolute", "continuous")
PACKAGE_SCHEME = "package://"
#: what a URDF given as text (not a file) is called in errors: the topic robot_state_publisher publishes
ROBOT_DESCRIPTION = "robot_description"
#: longest URDF taken, as text (characters) or as a file (bytes): a Panda's URDF is ~15 000; a 3.4 MB one
#: of 10 000 links parses in ~1 s here (a 60 MB one took 76 s)
MAX_URDF_CHARS = 4 * 1024 * 1024
#: where a wheel built by cmeel (e.g. PyPI's example-robot-data, pin) keeps its install prefix,
#: inside the site-packages folder it was installed into
CMEEL_PREFIX = "cmeel.prefix"


# --------------------------------------------------------------------------- package:// URIs


def package_prefixes() -> list[Path]:
    """The install prefixes searched for ``package://`` URIs, in order, without duplicates.

    1. every entry of ``AMENT_PREFIX_PATH`` (what a sourced ROS setup file, or ``scripts/env.sh``,
       sets: ROS's own ament index lookup);
    2. ``sys.prefix`` (a plain venv without any environment variable: wheels that install to
       ``<venv>/share``, such as the ROS 2 wheels);
    3. ``<site-packages>/cmeel.prefix`` for every ``sys.path`` entry that has one: the prefix of
       the cmeel-built wheels (PyPI's ``example-robot-data`` puts its robots in
       ``.../site-packages/cmeel.prefix/share/example-robot-data/robots``, with an ament index).
    """
    candidates = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    candidates.append(Path(sys.prefix))
    for entry in sys.path:
        if entry and (Path(entry) / CMEEL_PREFIX).is_dir():
            candidates.append(Path(entry) / CMEEL_PREFIX)
    out: list[Path] = []
    for c in candidates:
        if c not in out:
            out.append(c)
    return out


def _holds_package(prefix: Path, package: str) -> bool:
    """ament index marker ``share/ament_index/resource_index/packages/<pkg>``, or a ``share/<pkg>`` folder."""
    share = prefix / "share"
    return (share / "ament_index" / "resource_index" / "packages" / package).is_file() or (share / package).is_dir()


def resolve_package_uri(uri: str, key: str = "file", source: str | None = None) -> Path:
    """The file a ``package://<pkg>/<path>`` URI names: ``<prefix>/share/<pkg>/<path>``.

    The prefix is the first of :func:`package_prefixes` that holds ``<pkg>`` (its ament index
    marker or its ``share/<pkg>`` folder), as ROS's ``ament_index`` finds a package's share
    directory; the file must exist there.

    Args:
        uri: ``package://<pkg>/<path>``.
        key, source: what the :class:`~coop_dynamics.errors.ConfigError` names (the YAML key and file).

    Raises:
        ConfigError: not a ``package://`` URI, no package or path in it, the package in no prefix
            (naming the package and every prefix searched), a path that leaves the package
            (``..``, a symbolic link out of it), or the file not in the package.
    """
    if not isinstance(uri, str) or not uri.startswith(PACKAGE_SCHEME):
        raise ConfigError(key, f"must be a package://<package>/<path> URI, got {uri!r}", source)
    package, _, rest = uri[len(PACKAGE_SCHEME) :].partition("/")
    rest = rest.lstrip("/")
    if not package or not rest:
        raise ConfigError(key, f"{uri!r} must name a package and a file in it: package://<package>/<path>", source)
    prefixes = package_prefixes()
    for prefix in prefixes:
        if _holds_package(prefix, package):
            share = prefix / "share" / package
            path = share / rest
            inside = os.path.realpath(path).startswith(os.path.join(os.path.realpath(share), ""))
            if not inside:  # package://pkg/../ (or a link out of it) named any file (issue 25)
                raise ConfigError(
                    key, f"{uri!r} leaves the package {package!r}: a package:// URI names a file inside {share}", source
                )
            if not path.is_file():
                raise ConfigError(
                    key,
                    f"{uri!r}: package {package!r} (found in prefix {prefix}) has no file {rest!r} (looked for {path})",
                    source,
                )
            return path
    searched = ", ".join(str(p) for p in prefixes) or "none"
    raise ConfigError(
        key,
        f"{uri!r}: package {package!r} not found in any install prefix (searched, in order: "
        f"{searched}; "
        "from AMENT_PREFIX_PATH, sys.prefix and the cmeel.prefix folders on sys.path): source a ROS "
        "setup file, set AMENT_PREFIX_PATH or install the package",
        source,
    )


@dataclass(frozen=True)
class UrdfChain:
    """The serial chain between two links of a URDF, in the model's terms.

    Attributes:
        source: the URDF file.
        base_link, tip_link: the chain's ends.
        joint_names: the moving joints, base to tip (URDF names).
        links: one :class:`~coop_dynamics.model.system.Link` per moving joint (masses folded in).
        tool_position, tool_rotation: ``tip_link``'s frame in the last moving joint's frame.
        lower, upper: position limits, rad (``-inf``/``inf`` for continuous joints).
        effort, velocity: ``<limit>`` values, N m and rad/s (``nan`` where absent).
    """

    source: str
    base_link: str
    tip_link: str
    joint_names: tuple[str, ...]
    links: tuple[Link, ...]
    tool_position: np.ndarray
    tool_rotation: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray


@dataclass
class _Body:
    """Mass, centre of mass and inertia about it, in one frame (accumulated)."""

    mass: float = 0.0
    first_moment: np.ndarray | None = None  # sum m_i c_i
    second: np.ndarray | None = None  # sum (R I R^T + m (|c|^2 E - c c^T)) about the frame origin

    def add(self, mass: float, com: np.ndarray, inertia: np.ndarray) -> None:
        if self.first_moment is None:
            self.first_moment, self.second = np.zeros(3), np.zeros((3, 3))
        self.mass += mass
        self.first_moment = self.first_moment + mass * com
        self.second = self.second + inertia + mass * (float(com @ com) * np.eye(3) - np.outer(com, com))

    def about_com(self) -> tuple[float, np.ndarray, np.ndarray]:
        if self.mass <= 0.0 or self.first_moment is None or self.second is None:  # (add() sets both or neither)
            return 0.0, np.zeros(3), np.zeros((3, 3)) if self.second is None else self.second
        c = self.first_moment / self.mass
        inertia = self.second - self.mass * (float(c @ c) * np.eye(3) - np.outer(c, c))
        return self.mass, c, 0.5 * (inertia + inertia.T)


def _floats(text: str | None, n: int, default: Sequence[float], what: str, source: str) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    parts = text.split()
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ConfigError(what, f"must be {n} numbers, got {text!r}", source) from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ConfigError(what, f"must be {n} finite numbers, got {text!r}", source)
    return np.array(vals)


def _joint_link(joint: ET.Element, end: str) -> str:  # the link of <parent> or <child> (end); "" when none
    return "" if (elem := joint.find(end)) is None else elem.get("link", "")


def _origin(elem: ET.Element | None, what: str, source: str) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, position) of an ``<origin xyz rpy>`` (identity when absent)."""
    if elem is None:
        return np.eye(3), np.zeros(3)
    xyz = _floats(elem.get("xyz"), 3, (0.0, 0.0, 0.0), f"{what} <origin xyz>", source)
    rpy = _floats(elem.get("rpy"), 3, (0.0, 0.0, 0.0), f"{what} <origin rpy>", source)
    return rpy_to_matrix(rpy), xyz


def _number(elem: ET.Element, attr: str, what: str, source: str, default: float | None = None) -> float:
    text = elem.get(attr)
    if text is None:
        if default is None:
            raise ConfigError(what, f"missing attribute {attr!r}", source)
        return default
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(what, f"{attr} must be a number, got {text!r}", source) from None
    if not math.isfinite(value):
        raise ConfigError(what, f"{attr} must be finite, got {text!r}", source)
    return value


def _inertial(link: ET.Element, source: str) -> tuple[float, np.ndarray, np.ndarray] | None:
    """(mass, com, inertia about the com in the link frame) of a ``<link>``, None if it has no ``<inertial>``."""
    name = link.get("name")
    inertial = link.find("inertial")
    if inertial is None:
        return None
    what = f"link {name!r} <inertial>"
    rot, com = _origin(inertial.find("origin"), what, source)
    mass_el = inertial.find("mass")
    mass = 0.0 if mass_el is None else _number(mass_el, "value", f"{what} <mass>", source)
    if mass < 0:
        raise ConfigError(f"{what} <mass>", f"must be >= 0, got {mass}", source)
    i_el = inertial.find("inertia")
    if i_el is None:
        tensor = np.zeros((3, 3))
    else:
        v = {k: _number(i_el, k, f"{what} <inertia>", source, 0.0) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        tensor = np.array(
            [[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]]
        )
    eig = np.linalg.eigvalsh(tensor)
    scale = max(1e-12, float(np.max(np.abs(eig))))
    if eig[0] < -1e-9 * scale:
        raise ConfigError(f"{what} <inertia>", "is not positive semi-definite", source)
    if eig[0] + eig[1] < eig[2] - 1e-6 * scale:
        raise ConfigError(
            f"{what} <inertia>", "violates the triangle inequality of principal moments (physically impossible)", source
        )
    return mass, com, rot @ tensor @ rot.T


def read_urdf_chain(path: str | Path, base_link: str, tip_link: str) -> UrdfChain:
    """Read the serial chain ``base_link -> tip_link`` of a URDF file (a path, or a ``package://`` URI).

    Raises:
        ConfigError: a ``package://`` URI that does not resolve, unreadable or malformed file,
            unknown links, no chain between them (a broken chain), a joint type other than
            revolute/continuous/fixed on it, bad inertia.
    """
    if isinstance(path, str) and path.startswith(PACKAGE_SCHEME):
        path = resolve_package_uri(path)
    path = Path(path)
    source = str(path)
    data = read_regular_file(path, MAX_URDF_CHARS, what="the URDF")  # (a FIFO hung here; a 60 MB file took 76 s)
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise ConfigError("<file>", f"is not valid XML ({exc})", source) from None
    return _chain(root, base_link, tip_link, source)


def read_urdf_chain_text(text: str, base_link: str, tip_link: str, source: str = ROBOT_DESCRIPTION) -> UrdfChain:
    """The chain ``base_link -> tip_link`` of a URDF given as text (e.g. what robot_state_publisher
    publishes on ``robot_description``); ``source`` names it in errors.

    Raises:
        ConfigError: empty or oversized text (more than :data:`MAX_URDF_CHARS`), not XML, and
            everything :func:`read_urdf_chain` refuses.
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError("<urdf>", "is empty: no URDF text", source)
    if len(text) > MAX_URDF_CHARS:
        raise ConfigError("<urdf>", f"holds {len(text)} characters, more than {MAX_URDF_CHARS}", source)
    try:
        root = ET.fromstring(text)  # (expat >= 2.4 bounds entity expansion)
    except ET.ParseError as exc:
        raise ConfigError("<urdf>", f"is not valid XML ({exc})", source) from None
    return _chain(root, base_link, tip_link, source)


def _chain(root: ET.Element, base_link: str, tip_link: str, source: str) -> UrdfChain:
    """The chain of a parsed URDF (see :func:`read_urdf_chain`)."""
    if root.tag != "robot":
        raise ConfigError("<root>", f"a URDF's root element is <robot>, got <{root.tag}>", source)
    links: dict[str, ET.Element] = {}
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise ConfigError("<link>", "a link without a name", source)
        if name in links:
            raise ConfigError(f"link {name!r}", "defined twice", source)
        links[name] = link
    parent_joint: dict[str, ET.Element] = {}
    children: dict[str, list[ET.Element]] = {}
    for joint in root.findall("joint"):
        jn = joint.get("name")
        what = f"joint {jn!r}"
        p, c = _joint_link(joint, "parent"), _joint_link(joint, "child")
        if not p or not c:
            raise ConfigError(what, "needs <parent link=...> and <child link=...>", source)
        for end in (p, c):
            if end not in links:
                raise ConfigError(
                    what, f"refers to link {end!r}, which the URDF does not define (broken chain)", source
                )
        if c in parent_joint:
            raise ConfigError(
                what, f"link {c!r} already has parent joint {parent_joint[c].get('name')!r} (not a tree)", source
            )
        parent_joint[c] = joint
        children.setdefault(p, []).append(joint)
    for name, what in ((base_link, "base_link"), (tip_link, "tip_link")):
        if name not in links:
            raise ConfigError(what, f"link {name!r} is not in the URDF (links: {', '.join(sorted(links))})", source)
    # walk up from the tip to the base
    chain: list[ET.Element] = []
    current, seen = tip_link, {tip_link}
    while current != base_link:
        parent = parent_joint.get(current)
        if parent is None:
            raise ConfigError(
                "base_link",
                f"no chain from {base_link!r} to {tip_link!r}: going up from {tip_link!r} "
                f"ends at the root link {current!r} (broken chain)",
                source,
            )
        chain.append(parent)
        current = _joint_link(parent, "parent")
        if current in seen:
            raise ConfigError(f"joint {parent.get('name')!r}", "closes a cycle (not a tree)", source)
        seen.add(current)
    chain.reverse()
    on_chain = {j.get("name") for j in chain}
    for joint in chain:
        jtype = joint.get("type")
        if jtype not in MOVING + ("fixed",):
            raise ConfigError(
                f"joint {joint.get('name')!r}",
                f"type {jtype!r} is not supported: an arm's chain may hold revolute, continuous and fixed joints only",
                source,
            )

    bodies: list[_Body] = []
    body: _Body | None = None  # None: rigid with the base (carried by the ground)

    def attach(link_name: str, rot: np.ndarray, pos: np.ndarray) -> None:
        """Add a link (placed at (rot, pos) in the current body frame) and its off-chain subtree, depth first
        (a stack, not recursion: a 1000-link subtree exceeded Python's recursion limit)."""
        stack = [(link_name, rot, pos)]
        while stack:
            name, r, p = stack.pop()
            props = _inertial(links[name], source)
            if body is not None and props is not None:
                m, c, inertia = props
                body.add(m, p + r @ c, r @ inertia @ r.T)
            below = []
            for j in children.get(name, []):
                if j.get("name") in on_chain:
                    continue
                r_o, p_o = _origin(j.find("origin"), f"joint {j.get('name')!r}", source)
                below.append((_joint_link(j, "child"), r @ r_o, p + r @ p_o))  # off-chain joints held at 0
            stack.extend(reversed(below))  # the first child's subtree next, as a recursion would

    out_links, names, lower, upper, effort, velocity = [], [], [], [], [], []
    pend_r, pend_p = np.eye(3), np.zeros(3)
    attach(base_link, pend_r, pend_p)
    for joint in chain:
        jn = joint.get("name")
        what = f"joint {jn!r}"
        r_o, p_o = _origin(joint.find("origin"), what, source)
        pend_p, pend_r = pend_p + pend_r @ p_o, pend_r @ r_o
        if joint.get("type") in MOVING:
            if not jn:
                raise ConfigError(what, "a revolute or continuous joint needs a name", source)
            axis_el = joint.find("axis")
            axis = _floats(
                None if axis_el is None else axis_el.get("xyz"), 3, (1.0, 0.0, 0.0), f"{what} <axis xyz>", source
            )
            norm = float(np.linalg.norm(axis))
            if norm < 1e-12:
                raise ConfigError(f"{what} <axis xyz>", "must be non-zero", source)
            lim = joint.find("limit")
            if joint.get("type") == "revolute":
                if lim is None:
                    raise ConfigError(what, "a revolute joint needs a <limit> (URDF)", source)
                lo, hi = (
                    _number(lim, "lower", f"{what} <limit>", source, 0.0),
                    _number(lim, "upper", f"{what} <limit>", source, 0.0),
                )
                if lo > hi:
                    raise ConfigError(f"{what} <limit>", f"lower {lo} > upper {hi}", source)
            else:
                lo, hi = -math.inf, math.inf
            eff = _number(lim, "effort", f"{what} <limit>", source, math.nan) if lim is not None else math.nan
            vel = _number(lim, "velocity", f"{what} <limit>", source, math.nan) if lim is not None else math.nan
            names.append(jn)
            lower.append(lo)
            upper.append(hi)
            effort.append(eff)
            velocity.append(vel)
            out_links.append((jn, pend_p, pend_r, axis / norm))
            body = _Body()
            bodies.append(body)
            pend_r, pend_p = np.eye(3), np.zeros(3)
        attach(_joint_link(joint, "child"), pend_r, pend_p)
    if not out_links:
        raise ConfigError("tip_link", f"no revolute or continuous joint between {base_link!r} and {tip_link!r}", source)
    model_links = []
    for (jn, p, r, axis), b in zip(out_links, bodies):
        mass, com, inertia = b.about_com()
        model_links.append(Link(jn, p, r, axis, mass, com, inertia))
    return UrdfChain(
        source,
        base_link,
        tip_link,
        tuple(names),
        tuple(model_links),
        pend_p,
        pend_r,
        np.array(lower),
        np.array(upper),
        np.array(effort),
        np.array(velocity),
    )


def motors_from_limits(chain: UrdfChain) -> tuple[Motor, ...]:
    """One motor per joint from ``<limit effort velocity>`` (stall torque, no-load speed).

    Raises:
        ConfigError: a joint without a positive effort or velocity limit (naming it).
    """
    out = []
    for name, eff, vel in zip(chain.joint_names, chain.effort, chain.velocity):
        if not (eff > 0 and vel > 0):
            raise ConfigError(
                f"joint {name!r} <limit>",
                f"needs effort > 0 and velocity > 0 for its motor (got effort={eff}, "
                f"velocity={vel}); or give the arm's motors explicitly",
                chain.source,
            )
        out.append(Motor(float(eff), float(vel)))
    return tuple(out)


def arm_from_urdf(
    path: str | Path,
    base_link: str,
    tip_link: str,
    name: str,
    motors: Sequence[Motor] | None = None,
    base_position: np.ndarray | None = None,
    base_rotation: np.ndarray | None = None,
    joint_prefix: str = "",
    grasp_position: np.ndarray | None = None,
    grasp_rotation: np.ndarray | None = None,
) -> Arm:
    """An :class:`~coop_dynamics.model.system.Arm` from the chain ``base_link -> tip_link`` of a URDF file.

    Args:
        path: the URDF file, or a ``package://<pkg>/<path>`` URI (:func:`resolve_package_uri`).
        base_link, tip_link: the chain's first and last links (``tip_link``'s frame is the end effector).
        name: the arm's name.
        motors: one :class:`~coop_dynamics.model.system.Motor` per moving joint (default: from the
            joints' ``<limit effort velocity>``).
        base_position, base_rotation: ``base_link``'s pose in the world (default: identity).
        joint_prefix: prepended to every joint name (two arms from one file need different ones).
        grasp_position, grasp_rotation: the object's frame in the end-effector frame (default identity;
            a system file derives it from the initial configuration when not given).

    Raises:
        ConfigError: see :func:`read_urdf_chain`; wrong number of motors.
    """
    return arm_from_chain(
        read_urdf_chain(path, base_link, tip_link),
        name,
        motors,
        base_position,
        base_rotation,
        joint_prefix,
        grasp_position,
        grasp_rotation,
    )


def arm_from_chain(
    chain: UrdfChain,
    name: str,
    motors: Sequence[Motor] | None = None,
    base_position: np.ndarray | None = None,
    base_rotation: np.ndarray | None = None,
    joint_prefix: str = "",
    grasp_position: np.ndarray | None = None,
    grasp_rotation: np.ndarray | None = None,
) -> Arm:
    """:func:`arm_from_urdf` of a chain already read (from a file or from text)."""
    base_link, tip_link = chain.base_link, chain.tip_link
    if motors is None:
        motors = motors_from_limits(chain)
    motors = tuple(motors)
    if len(motors) != len(chain.links):
        raise ConfigError(
            "motors",
            f"expected {len(chain.links)} motors (one per joint of {base_link} -> {tip_link}), got {len(motors)}",
            chain.source,
        )
    links = tuple(
        Link(joint_prefix + lk.joint_name, lk.origin_position, lk.origin_rotation, lk.axis, lk.mass, lk.com, lk.inertia)
        for lk in chain.links
    )
    return Arm(
        name,
        np.zeros(3) if base_position is None else np.asarray(base_position, float),
        np.eye(3) if base_rotation is None else np.asarray(base_rotation, float),
        links,
        chain.tool_position,
        chain.tool_rotation,
        motors,
        np.zeros(3) if grasp_position is None else np.asarray(grasp_position, float),
        np.eye(3) if grasp_rotation is None else np.asarray(grasp_rotation, float),
        np.stack([chain.lower, chain.upper], axis=1).astype(float),
    )
