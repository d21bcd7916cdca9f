"""The team's start plan: which nodes, with which parameter sources, from the launch arguments.

One plan, two front ends: ``launch/coop_team.launch.py`` (``ros2 launch`` on a ROS install) turns
it into ``launch_ros`` Node actions, ``coop_team`` (coop_dynamics.nodes.team_launcher, here) into
processes. The arguments, the same in both:

``config``             system YAML ('' = the installed config/paper.yaml); every node gets it
``params_file``        a parameter file for every node ('' = none), after the shipped defaults
                       (key it ``/**/id_node:`` for one node, ``/**:`` for all)
``use_sim_time``       ``auto`` (true with the plant, which publishes /clock; false without),
                       ``true`` or ``false``: every node but the plant (which makes the clock)
``robot_description``  a URDF file ('' = none), published latched on ``robot_description`` in the
                       namespace, as robot_state_publisher does, for a config whose arms say
                       ``urdf: {source: robot_description}``
``namespace``          of every node ('' = the root): every topic but /clock and /diagnostics moves
``plant``              true: the simulated plant in lockstep; false on a real robot (the drivers
                       publish the joint states and take the commands)
``markers``            true: marker_node too (the object, grasps and internal wrench on object/markers for
                       RViz/Foxglove; its own process, off the control path); default false
``record``, ``output``, ``duration``, ``distribution`` as before ('' distribution: the files' or the
node's default).

Time: with ``use_sim_time`` (auto and a plant) every node but the plant runs on the plant's /clock, so every stamp
and the bag's receive times are sim time; the plant's own clock stays wall time (its timers pace the run and it
makes /clock; every stamp it publishes is sim time).

Parameter sources of a node, in order (a later one wins, as launch_ros and rcl apply them): the
shipped ``config/<node>.yaml`` (``/**:`` keys, no per-system values: joint_weights and payload
come from the config), the team's wiring (config, use_sim_time, the plant's lockstep, ...), the
user's ``params_file``, then the arguments given explicitly (``distribution``; the plant's
``use_sim_time`` false). No ROS here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from coop_dynamics.errors import CoopDynamicsError

PACKAGE = "coop_dynamics"
USE_SIM_TIME_CHOICES = ("auto", "true", "false")
#: the launch arguments and their defaults (strings, as launch hands them over)
ARGUMENTS: dict[str, tuple[str, str]] = {
    "config": ("", "system YAML ('' = the installed config/paper.yaml)"),
    "params_file": ("", "parameter file for every node, after the shipped ones ('' = none)"),
    "use_sim_time": ("auto", "auto (true with the plant, false without) | true | false: every node but the plant"),
    "robot_description": ("", "URDF file published latched on robot_description for the nodes ('' = none)"),
    "namespace": ("", "namespace of every node ('' = the root)"),
    "plant": ("true", "run the simulated plant (false on a real robot)"),
    "record": ("true", "run the recorder"),
    "output": ("", "bag folder ('' = recordings/run_<stamp>)"),
    "duration": ("0.0", "sim s after which the plant stops (0 = until Ctrl-C)"),
    "distribution": ("", "id_node's distribution ('' = the parameter files' or the node's default)"),
    "markers": ("false", "run marker_node (visualization_msgs/MarkerArray of the object, grasps and internal wrench)"),
}
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class TeamError(CoopDynamicsError):
    """A launch argument is unusable; the message names it."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of the team: ``parameters`` are parameter-file paths and dicts, in order (a later one wins)."""

    executable: str
    namespace: str
    parameters: tuple[str | dict[str, Any], ...]
    package: str = PACKAGE


@dataclass(frozen=True)
class TeamPlan:
    """The nodes in start order, and the URDF text to publish latched (or None)."""

    nodes: tuple[NodeSpec, ...]
    robot_description: str | None = None
    use_sim_time: bool = False
    notes: tuple[str, ...] = field(default_factory=tuple)


def flag(name: str, text: Any) -> bool:
    """A boolean launch argument: true/false (any case), 1/0, or a bool."""
    if isinstance(text, bool):
        return text
    value = str(text).strip().lower()
    if value in ("true", "1", "yes", "on"):
        return True
    if value in ("false", "0", "no", "off"):
        return False
    raise TeamError(f"{name}: {text!r}: use true or false")


def namespace_of(text: str) -> str:
    """A namespace argument as a fully qualified namespace ('' or '/' = the root; 'team1' = '/team1')."""
    text = str(text).strip()
    if text in ("", "/"):
        return ""
    name = text if text.startswith("/") else "/" + text
    tokens = name.strip("/").split("/") if name != "/" else []
    if name.endswith("/") or not all(_TOKEN.fullmatch(t) for t in tokens):
        raise TeamError(
            f"namespace: {text!r}: not a ROS namespace (tokens of letters, digits and underscores, "
            "each starting with a letter or an underscore, separated by /)"
        )
    return name


def _regular_file(name: str, path: str) -> str:
    p = Path(path).expanduser()
    if not p.is_file():
        raise TeamError(f"{name}: {path}: " + ("not a regular file" if p.exists() else "no such file"))
    return str(p.resolve())


def team_plan(args: Mapping[str, Any], share: Path | str) -> TeamPlan:
    """The plan of ``args`` (the names of :data:`ARGUMENTS`; missing ones take their defaults) with the package's
    shared files in ``share`` (``<prefix>/share/coop_dynamics``).

    Raises:
        TeamError: an argument that cannot be used (the message names it and what is wrong).
    """
    unknown = sorted(set(args) - set(ARGUMENTS))
    if unknown:
        raise TeamError(f"unknown argument(s) {', '.join(unknown)}: use {', '.join(ARGUMENTS)}")
    a = {name: args.get(name, default) for name, (default, _) in ARGUMENTS.items()}
    a = {k: ("" if v is None else v) for k, v in a.items()}
    share = Path(share)
    config = _regular_file("config", str(a["config"])) if str(a["config"]) else ""
    params_file = _regular_file("params_file", str(a["params_file"])) if str(a["params_file"]) else ""
    if params_file:
        from coop_dynamics.nodes._startup import params_file_problem

        problem = params_file_problem(["--params-file", params_file])
        if problem:
            raise TeamError(f"params_file: {problem.split(': ', 1)[-1]}")
    urdf = None
    if str(a["robot_description"]):
        from coop_dynamics.model.urdf_entry import robot_description_file

        try:
            urdf = robot_description_file(_regular_file("robot_description", str(a["robot_description"])))
        except CoopDynamicsError as exc:
            raise TeamError(f"robot_description: {exc}") from None
    namespace = namespace_of(a["namespace"])
    plant, record, markers = flag("plant", a["plant"]), flag("record", a["record"]), flag("markers", a["markers"])
    sim = str(a["use_sim_time"]).strip().lower()
    if sim not in USE_SIM_TIME_CHOICES:
        raise TeamError(f"use_sim_time: {a['use_sim_time']!r}: use one of {', '.join(USE_SIM_TIME_CHOICES)}")
    use_sim_time = plant if sim == "auto" else sim == "true"
    try:
        duration = float(a["duration"])
    except (TypeError, ValueError):
        raise TeamError(f"duration: {a['duration']!r}: not a number of seconds") from None
    if not duration >= 0.0 or duration == float("inf"):
        raise TeamError(f"duration: {a['duration']!r}: give 0 (until Ctrl-C) or a finite number of seconds > 0")
    distribution = str(a["distribution"])
    notes = []
    if use_sim_time and not plant:
        notes.append("use_sim_time true without the plant: something else must publish /clock")

    common: dict[str, Any] = {"use_sim_time": use_sim_time, **({"config": config} if config else {})}
    user = (params_file,) if params_file else ()

    def spec(
        name: str, wiring: Mapping[str, Any], last: Mapping[str, Any] | None = None, shipped: bool = True
    ) -> NodeSpec:
        files = (str(share / "config" / f"{name}.yaml"),) if shipped else ()
        return NodeSpec(name, namespace, (*files, dict(wiring), *user, *((dict(last),) if last else ())))

    nodes = []
    if record:
        nodes.append(
            spec(
                "recorder_node", {**common, **({"output": str(a["output"])} if str(a["output"]) else {})}, shipped=False
            )
        )
    nodes.append(spec("reference_node", common))
    # lockstep: the plant's next state waits for id_node's answer, so one joint state lost on a best-effort reader
    # (the node's default) would stop the run (seen under load: "lockstep waits in state 63"): reliable with the plant
    wiring = {**common, "joint_state_qos": "reliable"} if plant else common
    nodes.append(spec("id_node", wiring, {"distribution": distribution} if distribution else None))
    if markers:
        nodes.append(spec("marker_node", common, shipped=False))
    if plant:
        # lockstep: state 0 goes out once id_node and the recorder listen; its own clock is wall time (it makes /clock).
        # No recorder: no wait (the plant also waits for an /object/state subscriber, which only the recorder is: with
        # 1, coop_team --no-record froze in state 0); republish_period brings state 0 to a late id_node
        nodes.append(
            spec(
                "plant_node",
                {
                    **({"config": config} if config else {}),
                    "lockstep": True,
                    "wait_for_subscribers": 2 if record else 0,
                    "duration": duration,
                },
                {"use_sim_time": False},
            )
        )
    return TeamPlan(tuple(nodes), urdf, use_sim_time, tuple(notes))
