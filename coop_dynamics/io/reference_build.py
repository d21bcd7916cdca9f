"""The object's reference trajectory built from reference_node's parameter table, on the core's
:class:`~coop_dynamics.dynamics.trajectory.ObjectPath`: the point-to-point move (quintic, or the fastest timing
for a payload) and the paper's forward run (cached in the private per-user cache, :mod:`coop_dynamics.io.cache`).

No ROS: :mod:`coop_dynamics.nodes.reference_node` declares the table (:data:`DEFAULTS`, :data:`RANGES`), hands the
values to :func:`build_reference` and publishes the path as a message. Both modes start at the object's pose at
the config's initial joint angles (:func:`coop_dynamics.model.kinematics.object_pose`); in a planar workspace
the displacement's z and the rotation's x, y must be zero.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from coop_dynamics.control.reference_schedule import MAX_REFERENCE_POINTS
from coop_dynamics.dynamics.trajectory import ObjectPath, object_path_from_joints, quintic_path
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.io import cache
from coop_dynamics.model.config import default_config_path, load_system
from coop_dynamics.model.kinematics import object_pose
from coop_dynamics.model.ranges import Range
from coop_dynamics.model.rotations import rotation_exp
from coop_dynamics.model.system import System

MODES = ("point_to_point", "paper_forward")
#: Most points one published trajectory may have: what id_node takes (issue 25: this node published up to
#: 100,000 and id_node refused more than 20,000)
MAX_POINTS = MAX_REFERENCE_POINTS
#: Integration step of the paper_forward run, s.
PAPER_FORWARD_DT = 1e-3
_CACHE_VERSION = "paper_forward-v1"

DEFAULTS: dict[str, Any] = {
    "config": "",
    "mode": "point_to_point",
    "displacement": [0.0, -0.01, 0.0],
    "rotation": [0.0, 0.0, 0.05],
    "move_duration": 1.0,
    "hold": 0.5,
    "sample_dt": 0.01,
    "duration": 2.0,
    "cache_dir": "",
    "start_time": 0.0,
    "fastest_payload": 0.0,
    "fastest_method": "zero_internal",
}


#: the numeric parameters' ranges (descriptors: FloatingPointRange; build_reference checks them too)
RANGES = {
    "move_duration": Range(1e-6, 1e6),
    "hold": Range(0.0, 1e6),
    "sample_dt": Range(1e-6, 1e3),
    "duration": Range(1e-6, 1e6),
    "start_time": Range(0.0, 1e9),
    "fastest_payload": Range(0.0, 1e6),
}
#: fastest_method's values
FASTEST_METHODS = ("zero_internal", "optimal", "best")


class ReferenceParameterError(CoopDynamicsError, ValueError):
    """A reference parameter is unusable (the message names it)."""


# ---------------------------------------------------------------------- ROS-free building
def initial_object_pose(system: System) -> tuple[np.ndarray, np.ndarray]:
    """Pose (C position m, rotation) of the object at the config's initial joint angles."""
    p0, r0 = object_pose(system, system.initial_positions)
    return np.asarray(p0, float), np.asarray(r0, float)


def point_to_point_path(
    system: System,
    displacement: Any,
    rotation: Any,
    move_duration: float,
    hold: float,
    sample_dt: float,
    fastest_payload: float = 0.0,
    fastest_method: str = "zero_internal",
) -> ObjectPath:
    """The point_to_point reference: a quintic move from the initial pose by ``displacement``
    (m, world) and ``rotation`` (rotation vector, rad, world: ``R1 = exp(rotation) R0``).

    Raises:
        ReferenceParameterError: bad numbers, or motion out of a planar workspace.
    """
    d = _vector3("displacement", displacement)
    rot = _vector3("rotation", rotation)
    for name, value in (("move_duration", move_duration), ("sample_dt", sample_dt), ("hold", hold)):
        _in_range(name, value)
    if system.workspace == "planar" and (d[2] != 0.0 or rot[0] != 0.0 or rot[1] != 0.0):
        raise ReferenceParameterError(
            f"{system.name} moves in a plane (x, y, rotation about z): displacement z and rotation x, y "
            f"must be 0, got displacement {d.tolist()}, rotation {rot.tolist()}"
        )
    p0, r0 = initial_object_pose(system)
    if fastest_payload > 0:
        _in_range("fastest_payload", fastest_payload)
        if fastest_method not in FASTEST_METHODS:
            raise ReferenceParameterError(
                f"parameter fastest_method: {fastest_method!r} is not one of {', '.join(FASTEST_METHODS)}"
            )
        from coop_dynamics.load.time_optimal import fastest_object_path

        try:
            return fastest_object_path(
                system,
                p0,
                r0,
                p0 + d,
                rotation_exp(rot) @ r0,
                float(fastest_payload),
                fastest_method,
                float(sample_dt),
                float(hold),
            )
        except CoopDynamicsError as exc:
            raise ReferenceParameterError(f"parameter fastest_payload: {exc}") from None
    _max_points(float(move_duration) + float(hold), float(sample_dt))
    return quintic_path(
        p0, r0, p0 + d, rotation_exp(rot) @ r0, float(move_duration), float(sample_dt), hold=float(hold)
    )


def default_cache_dir() -> Path:
    """The private per-user cache folder: ``$COOP_DYNAMICS_CACHE``, else ``$XDG_CACHE_HOME/coop_dynamics``,
    else ``~/.cache/coop_dynamics`` (created 0700 when used; refused if others may write to it)."""
    return cache.cache_dir()


def paper_forward_cache_key(config_path: str | os.PathLike[str], duration: float, sample_dt: float) -> str:
    """Hex key of a paper_forward path: the config file's bytes and the run's numbers."""
    return _paper_forward_meta(config_path, duration, sample_dt)["key"][:32]


def _paper_forward_meta(config_path: str | os.PathLike[str], duration: float, sample_dt: float) -> dict[str, Any]:
    """What a cache entry must have been stored with: the config's SHA-256 and the run's numbers."""
    config_hash = hashlib.sha256(Path(config_path).read_bytes()).hexdigest()
    h = hashlib.sha256()
    h.update(_CACHE_VERSION.encode())
    h.update(config_hash.encode())
    h.update(repr((float(duration), float(sample_dt), PAPER_FORWARD_DT)).encode())
    return {
        "version": _CACHE_VERSION,
        "config_sha256": config_hash,
        "duration": float(duration),
        "sample_dt": float(sample_dt),
        "dt": PAPER_FORWARD_DT,
        "key": h.hexdigest(),
    }


def paper_forward_cache_file(
    config_path: str | os.PathLike[str],
    duration: float,
    sample_dt: float,
    cache_dir: str | os.PathLike[str] | None = None,
) -> Path:
    """Where :func:`paper_forward_path` keeps (or finds) the path for these inputs."""
    folder = Path(cache_dir) if cache_dir else default_cache_dir()
    return folder / f"paper_forward_{paper_forward_cache_key(config_path, duration, sample_dt)}.npz"


def _path_check(system: System, duration: float, sample_dt: float) -> Any:
    """The content check of a cached path: shapes, times 0..duration, first pose = the config's start."""

    def check(a: dict[str, np.ndarray]) -> str | None:
        n = len(a["t"]) if a["t"].ndim == 1 else 0
        shapes = {"t": (n,), "position": (n, 3), "rotation": (n, 3, 3), "velocity": (n, 6), "acceleration": (n, 6)}
        for name, shape in shapes.items():
            if n < 1 or a[name].shape != shape:
                return f"holds {name} of shape {a[name].shape}, expected {shape}"
        if abs(a["t"][0]) > 1e-12 or abs(a["t"][-1] - duration) > sample_dt or np.any(np.diff(a["t"]) <= 0):
            return "holds times that are not 0..duration"
        p0, r0 = initial_object_pose(system)
        if np.max(np.abs(a["position"][0] - p0)) > 1e-9 or np.max(np.abs(a["rotation"][0] - r0)) > 1e-9:
            return "does not start at the object's initial pose of this config"
        return None

    return check


def paper_forward_path(
    system: System,
    config_path: str | os.PathLike[str],
    duration: float,
    sample_dt: float,
    cache_dir: str | os.PathLike[str] | None = None,
    *,
    used_cache: list[bool] | None = None,
) -> ObjectPath:
    """Object path of the paper's forward run (constant config torques from rest), cached.

    The run is :func:`coop_dynamics.dynamics.simulation.simulate` at ``PAPER_FORWARD_DT`` steps with
    output every ``sample_dt``; the path is :func:`object_path_from_joints` of it. The cache
    (:mod:`coop_dynamics.io.cache`) is private to the user, written atomically, and an entry is used
    only when its stored config hash and parameters match and its content passes a check; otherwise
    the run is computed again (with a :class:`~coop_dynamics.io.cache.CacheWarning`).
    ``used_cache``, if given, gets ``True`` appended when the cached path was used, else ``False``.
    """
    from coop_dynamics.dynamics.simulation import simulate

    _in_range("duration", duration)
    _in_range("sample_dt", sample_dt)
    _max_points(float(duration), float(sample_dt))
    # output every sample_dt; RK4 steps of PAPER_FORWARD_DT inside (or of sample_dt if finer)
    substeps = max(1, int(round(sample_dt / PAPER_FORWARD_DT)))
    if substeps > 1 and abs(substeps * PAPER_FORWARD_DT - sample_dt) > 1e-12:
        raise ReferenceParameterError(
            f"parameter sample_dt: {sample_dt!r} s must be a multiple of {PAPER_FORWARD_DT} s in paper_forward mode"
        )
    file = paper_forward_cache_file(config_path, duration, sample_dt, cache_dir)
    meta = _paper_forward_meta(config_path, duration, sample_dt)
    names = ("t", "position", "rotation", "velocity", "acceleration")
    private = cache.private_dir(file.parent) is not None  # (else a warning: not cached)
    if private:
        arrays = cache.load(file, meta, names, _path_check(system, float(duration), float(sample_dt)))
        if arrays is not None:
            if used_cache is not None:
                used_cache.append(True)
            return ObjectPath(*(arrays[n] for n in names))
    traj = simulate(system, None, duration=float(duration), dt=float(sample_dt), substeps=substeps)
    path = object_path_from_joints(system, traj)
    if private:
        cache.store(file, {n: getattr(path, n) for n in names}, meta)  # False (with a warning): not cached
    if used_cache is not None:
        used_cache.append(False)
    return path


@dataclass(frozen=True)
class BuiltReference:
    """What :func:`build_reference` makes: the object's path, the time it starts at (the header stamp, s; 0 =
    when the controller first sees it), its system and a one-line summary."""

    path: ObjectPath
    start_time: float
    system: System
    summary: str


def build_reference(values: Mapping[str, Any], system: System | None = None) -> BuiltReference:
    """The reference for a set of parameter values (missing ones take ``DEFAULTS``).

    Args:
        values: parameter name -> value.
        system: a system already loaded (reused when it came from the same file).

    Raises:
        ReferenceParameterError, ConfigError, FileNotFoundError: the message names the culprit.
    """
    v = {**DEFAULTS, **{k: val for k, val in values.items() if val is not None}}
    config = str(v["config"] or default_config_path())
    if system is None or system.source != str(Path(config)):  # (a robot_description system is kept)
        system = load_system(config)
    mode = v["mode"]
    if mode == "point_to_point":
        fastest = _number("fastest_payload", v)
        path = point_to_point_path(
            system,
            v["displacement"],
            v["rotation"],
            _number("move_duration", v),
            _number("hold", v),
            _number("sample_dt", v),
            fastest,
            str(v["fastest_method"]),
        )
        summary = (
            f"point_to_point by {np.asarray(v['displacement'], float).tolist()} m, "
            f"{np.asarray(v['rotation'], float).tolist()} rad"
            + (f", the fastest timing for {fastest:g} kg ({v['fastest_method']})" if fastest > 0 else "")
        )
    elif mode == "paper_forward":
        duration, sample_dt = _number("duration", v), _number("sample_dt", v)
        _in_range("duration", duration)
        _in_range("sample_dt", sample_dt)
        file = paper_forward_cache_file(config, duration, sample_dt, v["cache_dir"] or None)
        used: list[bool] = []
        path = paper_forward_path(system, config, duration, sample_dt, v["cache_dir"] or None, used_cache=used)
        summary = (
            f"paper_forward over {duration:g} s ({'from the cache' if any(used) else 'computed, cached in'} {file})"
        )
    else:
        raise ReferenceParameterError(f"parameter mode: {mode!r} is not one of {', '.join(MODES)}")
    start = _number("start_time", v)
    _in_range("start_time", start)
    return BuiltReference(path, start, system, summary)


def _number(name: str, values: Mapping[str, Any]) -> float:
    value = values[name]
    if isinstance(value, bool):
        raise ReferenceParameterError(f"parameter {name}: {value!r} is not a number")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ReferenceParameterError(f"parameter {name}: {value!r} is not a number") from None


def _vector3(name: str, value: Any) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ReferenceParameterError(f"parameter {name}: {value!r} is not 3 numbers") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ReferenceParameterError(f"parameter {name}: expected 3 finite numbers, got {np.ravel(a).tolist()}")
    return a


def _max_points(span: float, sample_dt: float) -> None:
    n = int(round(span / sample_dt)) + 1
    if n > MAX_POINTS:
        raise ReferenceParameterError(
            f"parameter sample_dt: {sample_dt!r} s over {span:g} s gives {n} points, more than {MAX_POINTS}"
        )


def _in_range(name: str, value: float) -> None:
    r = RANGES[name]
    if not r.contains(value):
        raise ReferenceParameterError(f"parameter {name}: {value!r} must lie within {r.text()}")
