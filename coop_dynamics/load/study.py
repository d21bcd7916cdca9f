"""Capacity studies: a grid of moves x durations x payloads x weights, the DLCC of each method (ROS-free).

A *study spec* (a YAML mapping, ``config/studies/*.yaml``) names the system, the object's start,
the goals (a grid or a list of displacements and rotations of the object's centre C), the move
durations, the payload models, the methods (with the zero-internal splits) and the joint weights.
:func:`parse_spec` reads it (every bad value a :class:`~coop_dynamics.errors.ConfigError` naming
its key), :func:`expand_tasks` turns it into :class:`StudyTask` s: one per (goal, duration,
payload, weights), numbered in a fixed order. :func:`run_task` solves one task: the closed-chain
IK of a quintic move from the start to the goal (or, with ``motion: forward``, the config's
constant torques from rest for that long: the paper's run), then the DLCC of every method along
it. It never raises for a bad task: an unreachable goal, a singular pose or an infeasible
payload is a row with ``feasible = False`` and its ``reason``. :func:`run_batch` runs several
tasks (what one Dask task does; the scheduling lives in :mod:`coop_dynamics.cli.study`).

The result rows are plain dicts of the columns :data:`COLUMNS`; everything except the
``*_time_s`` columns is a deterministic function of the spec, so a study gives the same table
serially, on a local cluster or on a remote one.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from coop_dynamics.errors import ConfigError
from coop_dynamics.model.reader import Reader
from coop_dynamics.model.system import System

#: methods a study can ask for (``best``: the largest payload any distribution could carry)
STUDY_METHODS = ("zero_internal", "optimal", "bounded", "best")
#: the goal axes: displacement of C (m) and rotation vector (rad), world frame
GOAL_AXES = ("dx", "dy", "dz", "rx", "ry", "rz")
#: columns of the result table, in order: the inputs, then the outputs
INPUT_COLUMNS = (
    "task_id",
    "motion",
    *GOAL_AXES,
    "duration_s",
    "dt_s",
    "payload",
    "weights",
    "target_kg",
    "method",
    "split",
)
OUTPUT_COLUMNS = (
    "capacity_kg",
    "feasible",
    "limiting_joint",
    "limiting_time_s",
    "limiting_bound",
    "minimum_kg",
    "samples",
    "reason",
    "ik_time_s",
    "compute_time_s",
)
COLUMNS = INPUT_COLUMNS + OUTPUT_COLUMNS
#: columns that measure the run, not the result (left out when two runs are compared)
TIMING_COLUMNS = ("ik_time_s", "compute_time_s")
#: most tasks a spec may expand to, most values of one axis, most samples (duration / dt + 1) of one task
MAX_TASKS = 1_000_000
MAX_AXIS_VALUES = 1_000_000
MAX_SAMPLES = 200_000
#: largest estimated memory of a study's tasks and rows in the driver (bytes), and the estimate's terms
MAX_MEMORY_BYTES = 4 << 30
TASK_BYTES, ROW_BYTES = 700, 2500


@dataclass(frozen=True)
class StudyTask:
    """One trajectory of a study; its DLCC is computed for every method of the spec."""

    task_id: int
    goal: tuple[float, ...]  # GOAL_AXES
    duration: float
    payload: str
    weights_label: str
    weights: tuple[float, ...] | None
    target_kg: float = math.nan  # search: fastest: the payload the duration is searched for


@dataclass
class StudySpec:
    """A parsed study spec (see the module docstring and ``config/studies/paper_durations.yaml``)."""

    config: str
    motion: str = "quintic"
    start_position: tuple[float, ...] | None = None  # None: the config's initial pose
    start_rotation: tuple[float, ...] | None = None  # rotation vector, rad
    goals: list[tuple[float, ...]] = field(default_factory=lambda: [(0.0,) * 6])
    durations: list[float] = field(default_factory=lambda: [1.0])
    dt: float = 0.01
    payloads: list[str] = field(default_factory=lambda: ["object"])
    methods: list[tuple[str, str]] = field(default_factory=lambda: [("zero_internal", "equal"), ("optimal", "")])
    weights: dict[str, tuple[float, ...] | str | None] = field(default_factory=lambda: {"equal": None})
    force_bound: float | None = None
    moment_bound: float | None = None
    batch_size: int | None = None
    name: str = "study"
    references: dict[str, float] = field(default_factory=dict)  # horizontal lines on the figures (label -> kg)
    levels: list[float] = field(default_factory=list)  # iso-capacity lines on the maps (kg)
    map_scale: str = "per_method"  # the maps' colour scales: per_method | shared_log
    task_timeout_s: float | None = None  # a task running longer is a failed row (timeout)
    search: dict[str, Any] = field(default_factory=dict)  # see coop_dynamics.load.study_search
    refine: dict[str, Any] = field(default_factory=dict)  # see coop_dynamics.load.study_refine

    def fingerprint(self) -> str:
        """One hash of everything that decides the results: code, kernel, config and URDF contents, spec."""
        from coop_dynamics.load.study_identity import combined, study_identity

        return combined(study_identity(self))


def _axis_values(r: Reader, key: str) -> list[float]:
    """A grid axis: a number, a list of numbers, or ``{from, to, num}`` (inclusive, like linspace)."""
    value = r.get(key)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [r.number(key)]
    if isinstance(value, list):
        if len(value) > MAX_AXIS_VALUES:
            raise r.error(f"has {len(value)} values; at most {MAX_AXIS_VALUES}", key)
        return [float(x) for x in r.vector(key, None)]
    c = r.child(key)
    c.check_keys(("from", "to", "num"))
    num = c.get("num")
    if isinstance(num, bool) or not isinstance(num, int) or num < 1:
        raise c.error(f"must be an integer >= 1, got {num!r}", "num")
    if num > MAX_AXIS_VALUES:
        raise c.error(f"is {num}; at most {MAX_AXIS_VALUES} values per axis", "num")
    return [round(float(x), 12) for x in np.linspace(c.number("from"), c.number("to"), num)]


def parse_spec(data: Any, source: str | None = None, base_dir: Path | None = None) -> StudySpec:
    """Read a study spec mapping; ``config`` is resolved against ``base_dir`` (the spec's folder).

    Keys: ``config`` (system YAML), ``name``, ``motion`` (``quintic`` | ``forward``), ``start``
    (``{position: [x,y,z], rotation: [rx,ry,rz]}``, world frame, the rotation a rotation vector;
    each defaults to the config's initial pose; the IK starts from the initial joints), ``goals``
    (``{grid: {dx: ..., rz: ...}}`` with axes of :data:`GOAL_AXES`, each a number, a list or
    ``{from, to, num}``; or ``{list: [{displacement: [...], rotation: [...]}, ...]}``),
    ``durations`` (s; an axis like the goals'), ``dt`` (s), ``payloads`` (``object`` | ``point``),
    ``methods`` (of :data:`STUDY_METHODS`), ``zero_internal_splits`` (``equal`` |
    ``pseudo_inverse``), ``weights`` (``{label: null | [w per joint]}``), ``force_bound``,
    ``moment_bound`` (bounded/best), ``batch_size``, ``references`` (``{label: kg}``: lines on
    the capacity-vs-duration figure).
    """
    from coop_dynamics.load.distribution import SPLITS

    r = Reader(data, "", source)
    r.check_keys(
        (
            "config",
            "name",
            "motion",
            "start",
            "goals",
            "durations",
            "dt",
            "payloads",
            "methods",
            "zero_internal_splits",
            "weights",
            "force_bound",
            "moment_bound",
            "batch_size",
            "references",
            "levels",
            "map_scale",
            "task_timeout_s",
            "search",
            "refine",
        )
    )
    config = r.string("config")
    if base_dir is not None and not Path(config).is_absolute():
        config = str((base_dir / config).resolve())
    spec = StudySpec(
        config=config, name=r.string("name", "study"), motion=r.string("motion", "quintic", ("quintic", "forward"))
    )
    if r.has("start"):
        s = r.child("start")
        s.check_keys(("position", "rotation"))
        spec.start_position = tuple(s.vector("position", 3)) if s.has("position") else None
        spec.start_rotation = tuple(s.vector("rotation", 3)) if s.has("rotation") else None
    if r.has("durations"):
        spec.durations = _axis_values(r, "durations")
        if min(spec.durations) <= 0:
            raise r.error("must be > 0", "durations")
    spec.dt = r.number("dt", spec.dt, positive=True)
    spec.payloads = _string_list(r, "payloads", ("object", "point"), spec.payloads)
    methods = _string_list(r, "methods", STUDY_METHODS, ["zero_internal", "optimal"])
    splits = _string_list(r, "zero_internal_splits", SPLITS, ["equal"])
    spec.methods = [(m, sp) for m in methods for sp in (splits if m == "zero_internal" else [""])]
    if r.has("weights"):
        w = r.child("weights")
        w.require_mapping()
        spec.weights = {str(k): _weights_entry(w, str(k)) for k in w.data}
        if not spec.weights:
            raise r.error("must name at least one set of weights (e.g. {equal: null})", "weights")
    for key in ("force_bound", "moment_bound"):
        if r.has(key) and r.get(key) is not None:
            setattr(spec, key, r.number(key, nonneg=True))
    if r.has("batch_size") and r.get("batch_size") is not None:
        b = r.get("batch_size")
        if isinstance(b, bool) or not isinstance(b, int) or b < 1:
            raise r.error(f"must be an integer >= 1, got {b!r}", "batch_size")
        spec.batch_size = b
    if r.has("references"):
        ref = r.child("references")
        ref.require_mapping()
        spec.references = {str(k): ref.number(str(k)) for k in ref.data}
    if r.has("levels"):
        spec.levels = [float(x) for x in r.vector("levels", None)]
    spec.map_scale = r.string("map_scale", "per_method", ("per_method", "shared_log"))
    if r.has("task_timeout_s") and r.get("task_timeout_s") is not None:
        spec.task_timeout_s = r.number("task_timeout_s", positive=True)
    if r.has("search"):
        from coop_dynamics.load.study_search import read_search

        spec.search = read_search(r.child("search"))
    if r.has("goals"):  # last: a grid's size is checked against the limits before it is built
        spec.goals = _read_goals(r.child("goals"), spec)
    if r.has("refine"):  # after the goals: it refines their grid
        from coop_dynamics.load.study_refine import read_refine

        g = r.child("goals") if r.has("goals") else None
        grid = g.child("grid") if g is not None and isinstance(g.data, dict) and "grid" in g.data else None
        spec.refine = read_refine(r.child("refine"), spec, grid, GOAL_AXES)
    check_limits(spec)
    return spec


def _weights_entry(w: Reader, key: str) -> tuple[float, ...] | str | None:
    """``null`` (equal), a list of numbers (one per joint) or a preset's name (``motor``)."""
    from coop_dynamics.load.distribution import WEIGHT_PRESETS

    value = w.data[key]
    if value is None:
        return None
    if isinstance(value, str):
        if value not in WEIGHT_PRESETS:
            raise w.error(
                f"must be null, a list of weights or a preset ({', '.join(WEIGHT_PRESETS)}); got {value!r}", key
            )
        return value
    return tuple(w.vector(key, None))


def task_count(spec: StudySpec, n_goals: int | None = None) -> int:
    """How many tasks the spec expands to (without expanding it), with ``n_goals`` goals if given."""
    goals = (len(spec.goals) if n_goals is None else n_goals) if spec.motion == "quintic" else 1
    if spec.search.get("kind") == "fastest":
        return len(spec.weights) * len(spec.payloads) * len(spec.search["payload_kg"]) * goals
    return len(spec.weights) * len(spec.payloads) * len(spec.durations) * goals


def check_limits(spec: StudySpec, n_goals: int | None = None) -> None:
    """Refuse, before any work, a spec beyond the task, sample or memory limits (module constants).

    Raises:
        ConfigError: naming the limit and the spec's value.
    """
    n = task_count(spec, n_goals)
    what = f"the spec expands to {n} tasks"
    if spec.refine:  # the most its refinement can add
        from coop_dynamics.load.study_refine import refine_bound

        n = refine_bound(spec.refine, n, len(spec.goals) if n_goals is None else n_goals)
        what = (
            f"the spec may expand to {n} tasks when refined ({spec.refine['rounds']} rounds"
            f"{'' if spec.refine['max_tasks'] is None else ', max_tasks ' + str(spec.refine['max_tasks'])}; "
            "lower refine.rounds or set refine.max_tasks)"
        )
    if n > MAX_TASKS:
        raise ConfigError("goals", f"{what}; at most {MAX_TASKS}")
    longest = max(spec.durations + [float(spec.search.get("max_duration_s", 0.0))])
    samples = longest / spec.dt + 1
    if samples > MAX_SAMPLES:
        raise ConfigError(
            "dt", f"a {longest:g} s task at dt {spec.dt:g} s has {samples:.0f} samples; at most {MAX_SAMPLES}"
        )
    estimate = n * (TASK_BYTES + ROW_BYTES * len(spec.methods))
    if estimate > MAX_MEMORY_BYTES:
        raise ConfigError(
            "goals",
            f"{n} tasks x {len(spec.methods)} methods need about {estimate / 2**30:.1f} GiB "
            f"in the driver; at most {MAX_MEMORY_BYTES / 2**30:.0f} GiB",
        )


def _string_list(r: Reader, key: str, choices: Sequence[str], default: list[str]) -> list[str]:
    value = r.get(key, default)
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not items:
        raise r.error(f"must be a non-empty list of {', '.join(choices)}", key)
    for item in items:
        if item not in choices:
            raise r.error(f"must hold {', '.join(choices)} only; got {item!r}", key)
    return list(dict.fromkeys(items))


def _read_goals(g: Reader, spec: StudySpec) -> list[tuple[float, ...]]:
    g.require_mapping()
    if len(g.data) != 1 or next(iter(g.data)) not in ("grid", "list", "sobol"):
        raise g.error(
            "must be {grid: {dx: ..., ...}}, {list: [{displacement: [...], rotation: [...]}, ...]} "
            "or {sobol: {n: ..., dx: {from: ..., to: ...}, ...}}"
        )
    if "sobol" in g.data:
        from coop_dynamics.load.study_search import sobol_goals

        return sobol_goals(g.child("sobol"), GOAL_AXES)
    if "grid" in g.data:
        grid = g.child("grid")
        grid.check_keys(GOAL_AXES)
        axes = [_axis_values(grid, a) if grid.has(a) else [0.0] for a in GOAL_AXES]
        check_limits(spec, math.prod(len(a) for a in axes))
        return [tuple(p) for p in itertools.product(*axes)]
    items = g.get("list")
    if not isinstance(items, list) or not items:
        raise g.error("must be a non-empty list", "list")
    check_limits(spec, len(items))
    lst = g.child("list")
    out = []
    for k in range(len(items)):
        it = lst.child(k)
        it.check_keys(("displacement", "rotation"))
        out.append(tuple(it.vector("displacement", 3, [0.0] * 3)) + tuple(it.vector("rotation", 3, [0.0] * 3)))
    return out


def expand_tasks(spec: StudySpec, system: System | None = None) -> list[StudyTask]:
    """The study's tasks in a fixed order (weights, payloads, durations, goals; task_id = index).

    With ``motion: forward`` the goals are not used (one task per duration, payload and weights).
    Weights are checked against the system when it is given.
    """
    from coop_dynamics.load.distribution import preset_weights, validate_weights

    weights: dict[str, tuple[float, ...] | None] = {}
    for label, w in spec.weights.items():
        if isinstance(w, str):
            if system is None:
                raise ConfigError(f"weights.{label}", f"the preset {w!r} needs the system")
            w = tuple(float(x) for x in preset_weights(system, w))
        if w is not None and system is not None:
            try:
                validate_weights(system, w)
            except ValueError as exc:
                raise ConfigError(f"weights.{label}", str(exc)) from None
        weights[label] = w
    goals = spec.goals if spec.motion == "quintic" else [(0.0,) * 6]
    if spec.search.get("kind") == "fastest":  # one task per payload level; its duration is searched
        combos = itertools.product(weights.items(), spec.payloads, spec.search["payload_kg"], goals)
        return [
            StudyTask(i, tuple(goal), float(spec.search["max_duration_s"]), pay, label, w, float(kg))
            for i, ((label, w), pay, kg, goal) in enumerate(combos)
        ]
    combos = itertools.product(weights.items(), spec.payloads, spec.durations, goals)
    return [
        StudyTask(i, tuple(goal), float(dur), pay, label, w) for i, ((label, w), pay, dur, goal) in enumerate(combos)
    ]


def task_trajectory(system: System, spec: StudySpec, task: StudyTask):
    """The joint trajectory of a task: IK of the quintic move, or the forward run (``motion: forward``)."""
    from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik
    from coop_dynamics.dynamics.simulation import simulate
    from coop_dynamics.dynamics.trajectory import quintic_path
    from coop_dynamics.model.kinematics import object_pose
    from coop_dynamics.model.rotations import rotation_exp

    if spec.motion == "forward":
        return simulate(system, None, task.duration, spec.dt)
    q0 = np.asarray(system.initial_positions, dtype=float)
    p0, r0 = object_pose(system, q0)
    if spec.start_position is not None:
        p0 = np.asarray(spec.start_position, dtype=float)
    if spec.start_rotation is not None:
        r0 = rotation_exp(np.asarray(spec.start_rotation, dtype=float))
    goal = np.asarray(task.goal, dtype=float)
    p1, r1 = p0 + goal[:3], rotation_exp(goal[3:]) @ r0
    path = quintic_path(p0, r0, p1, r1, task.duration, spec.dt)
    return closed_chain_ik(system, path, q0)


def _base_row(spec: StudySpec, task: StudyTask) -> dict[str, Any]:
    row: dict[str, Any] = {"task_id": task.task_id, "motion": spec.motion}
    row.update(zip(GOAL_AXES, (float(x) for x in task.goal)))
    row.update(
        duration_s=task.duration,
        dt_s=spec.dt,
        payload=task.payload,
        weights=task.weights_label,
        target_kg=task.target_kg,
    )
    return row


def _failure(row: dict[str, Any], reason: str) -> dict[str, Any]:
    row.update(
        capacity_kg=float("nan"),
        feasible=False,
        limiting_joint="",
        limiting_time_s=float("nan"),
        limiting_bound="",
        minimum_kg=float("nan"),
        reason=reason,
    )
    return row


def failure_rows(spec: StudySpec, task: StudyTask, reason: str) -> list[dict[str, Any]]:
    """The rows of a task that gave no result (``worker died``, a timeout): ``feasible = False`` and ``reason``."""
    base = _base_row(spec, task)
    out = []
    for method, split in spec.methods:
        row = _failure(dict(base, method=method, split=split, samples=0, ik_time_s=0.0, compute_time_s=0.0), reason)
        out.append({k: row[k] for k in COLUMNS})
    return out


def run_task(system: System, spec: StudySpec, task: StudyTask) -> list[dict[str, Any]]:
    """The rows of one task, one per (method, split) of the spec; never raises for a bad task."""
    from coop_dynamics.load.capacity import best_capacity, load_capacity

    base = _base_row(spec, task)
    start = time.perf_counter()
    traj, ik_error = None, ""
    try:
        traj = task_trajectory(system, spec, task)
    except Exception as exc:  # an unreachable goal or singular pose: a row with its reason, not a crash
        ik_error = f"trajectory: {type(exc).__name__}: {exc}"
    ik_time = time.perf_counter() - start
    rows = []
    for method, split in spec.methods:
        row = dict(base, method=method, split=split, ik_time_s=ik_time, samples=0 if traj is None else len(traj.t))
        t0 = time.perf_counter()
        if traj is None:
            _failure(row, ik_error)
        else:
            try:
                if spec.search.get("kind") == "fastest":
                    from coop_dynamics.load.study_search import run_fastest

                    run_fastest(system, spec, task, traj, method, split, row)
                elif method == "best":
                    res = best_capacity(
                        system, traj.t, traj.q, traj.dq, traj.ddq, task.payload, spec.force_bound, spec.moment_bound
                    )
                else:
                    res = load_capacity(
                        system,
                        traj.t,
                        traj.q,
                        traj.dq,
                        traj.ddq,
                        method,
                        task.weights,
                        task.payload,
                        internal_force_bound=spec.force_bound,
                        internal_moment_bound=spec.moment_bound,
                        split=split or None,
                    )
                if spec.search.get("kind") != "fastest":
                    row.update(
                        capacity_kg=float(res.capacity_kg),
                        feasible=bool(res.feasible),
                        limiting_joint=res.limiting_joint or "",
                        limiting_time_s=math.nan if res.limiting_time_s is None else float(res.limiting_time_s),
                        limiting_bound=res.limiting_bound or "",
                        minimum_kg=float(res.minimum_kg),
                        reason=res.reason,
                    )
            except Exception as exc:  # e.g. a singular G^T Q G: a row with its reason
                _failure(row, f"capacity: {type(exc).__name__}: {exc}")
        row["compute_time_s"] = time.perf_counter() - t0
        rows.append({k: row[k] for k in COLUMNS})
    return rows


def run_batch(system: System, spec: StudySpec, tasks: Sequence[StudyTask]) -> list[dict[str, Any]]:
    """Every row of several tasks, in task order (one Dask task runs one batch)."""
    out: list[dict[str, Any]] = []
    for task in tasks:
        out.extend(run_task(system, spec, task))
    return out
