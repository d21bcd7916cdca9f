"""Adaptive refinement of a goal map near its feasibility boundary and iso-capacity lines (ROS-free).

``refine: {rounds: 3, levels_kg: [5, 50], max_tasks: 2000}`` on a ``goals: {grid: ...}`` whose
values vary along one or two axes: after the grid, each round adds goals only in the cells the
boundary or a level line crosses, so the boundary is found to the precision of a grid 2^rounds
times finer per axis at a small part of its cost. Keys: ``rounds`` (1 to :data:`MAX_ROUNDS`),
``levels_kg`` (payloads whose iso-capacity lines are refined; default: the spec's ``levels``),
``feasibility`` (refine the feasibility boundary too; default true), ``methods`` (whose
boundaries decide; default every method of the spec), ``max_tasks`` (most tasks of the whole
study, the grid included; default none: then the spec limits count the fully refined lattice).

* **Lattice**: with R rounds, the i-th value of a varying axis (sorted) is the lattice coordinate
  i 2^R; a coordinate j lies between the values v[j // 2^R] and v[j // 2^R + 1] at the fraction
  (j mod 2^R) / 2^R (an uneven axis is refined within each of its intervals). A *cell* is a box
  of the lattice: 2 corners (one axis) or 4 (two); the grid's cells have side 2^R.
* **Split**: each (weights, payload, duration) of the spec is its own map. A cell is split when
  its corners disagree on a *side*: for each refining method, feasible or not (``feasibility``)
  and, for each level L, feasible with at least L kg or not (an infeasible or unreachable goal,
  or a failed task, carries nothing). Splitting adds the cell's midpoints (the middle of an
  interval; a square's 4 edge midpoints, shared with its neighbours, and its centre); its halves
  are the next round's cells. A boundary that enters and leaves a cell between two of its
  corners, or an island inside one, is not seen: the grid must be fine enough to meet it.
* **Deterministic**: a round's goals are derived only from the rows of the rounds before it (all
  finished), so they are the same whatever the worker count or the order results arrive in; its
  task ids follow the tasks before, in a canonical order (map, then lattice coordinates). A round
  that would pass ``max_tasks`` is cut: whole cells, taken in a fixed pseudo-random order (a hash
  of the cell, so the cut spreads over the maps), while they fit; the refinement then ends.

:class:`Refinement` is the driver's state; ``coop_dynamics.cli.study`` runs it, one round after
another on the same cluster (its tasks added to the running ``as_completed``).
"""

from __future__ import annotations

import itertools
import math
import zlib
from dataclasses import replace
from typing import Any, Iterable, Sequence

from coop_dynamics.model.reader import Reader

# (a spec is a coop_dynamics.load.study.StudySpec and a task a StudyTask: that module imports this one, so this one
# names them only as Any; a new task is a copy of its map's first task with another id and goal)
StudySpec = Any
StudyTask = Any

#: most refinement rounds (a lattice 2^12 = 4096 times finer than the grid per axis)
MAX_ROUNDS = 12
#: most goal axes a refined grid may vary along
MAX_AXES = 2


def read_refine(r: Reader, spec: StudySpec, grid: Reader | None, goal_axes: Sequence[str]) -> dict[str, Any]:
    """``refine: {...}`` (module docstring) as a flat dict, checked against the spec's goal grid ``grid``.

    Raises:
        ConfigError: naming the key (a non-grid goal set, too many varying axes, a bad value).
    """
    r.check_keys(("rounds", "levels_kg", "feasibility", "methods", "max_tasks"))
    if grid is None:
        raise r.error("needs goals: {grid: ...} (a list or Sobol goals have no cells to split)")
    if spec.motion != "quintic":
        raise r.error("needs motion: quintic (a forward run has no goals)")
    if spec.search:
        raise r.error("cannot be combined with search: fastest")
    rounds = r.get("rounds")
    if isinstance(rounds, bool) or not isinstance(rounds, int) or not 1 <= rounds <= MAX_ROUNDS:
        raise r.error(f"must be an integer from 1 to {MAX_ROUNDS}, got {rounds!r}", "rounds")
    values = {a: sorted({g[k] for g in spec.goals}) for k, a in enumerate(goal_axes)}
    axes = [a for a in goal_axes if len(values[a]) > 1]
    if not 1 <= len(axes) <= MAX_AXES:
        raise r.error(
            f"needs a grid whose values vary along 1 or {MAX_AXES} axes; this one varies along "
            f"{len(axes)}{' (' + ', '.join(axes) + ')' if axes else ''}"
        )
    if math.prod(len(v) for v in values.values()) != len(spec.goals):
        raise r.error("needs a grid of distinct values on every axis (a value given twice has no cell)")
    levels = [float(x) for x in r.vector("levels_kg", None)] if r.has("levels_kg") else list(spec.levels)
    if any(not lv > 0 for lv in levels):
        raise r.error("must hold masses > 0 (kg)", "levels_kg")
    feasibility = r.get("feasibility", True)
    if not isinstance(feasibility, bool):
        raise r.error(f"must be true or false, got {feasibility!r}", "feasibility")
    if not feasibility and not levels:
        raise r.error("has nothing to refine: give levels_kg (or the spec's levels), or feasibility: true")
    names = [m for m, _ in spec.methods]
    chosen = r.get("methods", list(dict.fromkeys(names)))
    chosen = [chosen] if isinstance(chosen, str) else chosen
    if not isinstance(chosen, list) or not chosen or any(m not in names for m in chosen):
        raise r.error(
            f"must be a non-empty list of the spec's methods ({', '.join(dict.fromkeys(names))}); got {chosen!r}",
            "methods",
        )
    max_tasks = r.get("max_tasks", None)
    if max_tasks is not None and (isinstance(max_tasks, bool) or not isinstance(max_tasks, int) or max_tasks < 1):
        raise r.error(f"must be an integer >= 1, got {max_tasks!r}", "max_tasks")
    coarse = len(spec.weights) * len(spec.payloads) * len(spec.durations) * len(spec.goals)
    if max_tasks is not None and max_tasks < coarse:
        raise r.error(f"is {max_tasks}, fewer than the grid's {coarse} tasks", "max_tasks")
    return {
        "rounds": rounds,
        "levels_kg": levels,
        "feasibility": feasibility,
        "methods": [list(m) for m in spec.methods if m[0] in chosen],
        "max_tasks": max_tasks,
        "axes": axes,
        "values": [values[a] for a in axes],
        "base": [values[a][0] for a in goal_axes],
    }  # the constant axes' values (varying ones replaced)


def lattice_size(cfg: dict[str, Any]) -> int:
    """Goals of one fully refined map: every point of the lattice."""
    scale = 1 << cfg["rounds"]
    return math.prod((len(v) - 1) * scale + 1 for v in cfg["values"])


def refine_bound(cfg: dict[str, Any], coarse_tasks: int, n_goals: int) -> int:
    """Most tasks a refined study can reach: ``max_tasks``, or every lattice point of every map."""
    full = coarse_tasks // max(1, n_goals) * lattice_size(cfg)
    return full if cfg["max_tasks"] is None else min(full, cfg["max_tasks"])


Cell = tuple[int, tuple[int, ...], int]  # (map, lower corner on the lattice, side)
Point = tuple[int, tuple[int, ...]]  # (map, lattice coordinates)


class Refinement:
    """The refinement of one study: its maps, lattice and cells; :meth:`next_round` gives each round's tasks."""

    def __init__(self, spec: StudySpec, tasks: Sequence[StudyTask], goal_axes: Sequence[str]) -> None:
        cfg = spec.refine
        self.rounds, self.levels, self.feasibility = cfg["rounds"], cfg["levels_kg"], cfg["feasibility"]
        self.methods = {tuple(m) for m in cfg["methods"]}
        self.max_tasks = cfg["max_tasks"]
        self.scale = 1 << self.rounds
        self.axes = [list(goal_axes).index(a) for a in cfg["axes"]]
        self.values = [list(v) for v in cfg["values"]]
        self.base = list(cfg["base"])
        self.maps: dict[tuple[str, str, float], int] = {}  # (weights, payload, duration) -> its index
        self.templates: list[StudyTask] = []  # each map's first task
        self.ids: dict[Point, int] = {}
        self.sides: dict[int, int] = {}  # task id -> its sides as a bit mask (module docstring)
        index = [{v: k for k, v in enumerate(vals)} for vals in self.values]
        for t in tasks:
            m = self._map(t)
            self.ids[(m, tuple(index[k][t.goal[a]] * self.scale for k, a in enumerate(self.axes)))] = t.task_id
        starts = [range(0, (len(v) - 1) * self.scale, self.scale) for v in self.values]
        self.cells: list[Cell] = [
            (m, lo, self.scale) for m in range(len(self.maps)) for lo in itertools.product(*starts)
        ]
        self.next_id = len(tasks)
        self.per_round: list[int] = []  # tasks added by each round
        self.truncated, self.over = False, False

    def _map(self, t: StudyTask) -> int:
        key = (t.weights_label, t.payload, t.duration)
        if key not in self.maps:
            self.maps[key] = len(self.templates)
            self.templates.append(t)
        return self.maps[key]

    def record(self, rows: Iterable[dict[str, Any]]) -> None:
        """Note the sides of finished tasks from their rows (every method's row of a task together)."""
        masks: dict[int, list[bool]] = {}
        for r in rows:
            if (r["method"], r["split"]) not in self.methods:
                continue
            ok = bool(r["feasible"])
            bits = masks.setdefault(r["task_id"], [])
            if self.feasibility:
                bits.append(ok)
            bits.extend(ok and r["capacity_kg"] >= lv for lv in self.levels)
        for tid, bits in masks.items():
            self.sides[tid] = sum(1 << k for k, b in enumerate(bits) if b)

    def _value(self, k: int, j: int) -> float:
        i, f = divmod(j, self.scale)
        v = self.values[k]
        return v[i] if f == 0 else round(v[i] + (v[i + 1] - v[i]) * f / self.scale, 12)

    def _straddles(self, cell: Cell) -> bool:
        m, lo, side = cell
        seen = set()
        for off in itertools.product((0, side), repeat=len(lo)):
            tid = self.ids[(m, tuple(a + b for a, b in zip(lo, off)))]
            if tid not in self.sides:
                raise RuntimeError(f"refinement: task {tid}, a corner of a cell, has no result yet")
            seen.add(self.sides[tid])
        return len(seen) > 1

    @staticmethod
    def _midpoints(cell: Cell) -> list[Point]:
        m, lo, side = cell
        h = side // 2
        return [
            (m, tuple(a + b for a, b in zip(lo, off)))
            for off in itertools.product((0, h, side), repeat=len(lo))
            if h in off
        ]

    def next_round(self) -> list[StudyTask]:
        """The next round's new tasks (ids after every task so far), from the rows recorded; [] when done.

        Call it only when every task so far has been :meth:`record` ed.
        """
        if self.over or len(self.per_round) >= self.rounds:
            return []
        split = [c for c in self.cells if self._straddles(c)]
        new: dict[Point, None] = {}
        for c in split:
            new.update(dict.fromkeys(self._midpoints(c)))
        room = None if self.max_tasks is None else self.max_tasks - self.next_id
        if room is not None and len(new) > room:  # cut the round: whole cells in a fixed spread order
            self.truncated = True
            kept, new = [], {}
            for c in sorted(split, key=lambda c: (zlib.crc32(repr(c).encode()), c)):
                pts = [p for p in self._midpoints(c) if p not in new]
                if len(new) + len(pts) > room:
                    break
                kept.append(c)
                new.update(dict.fromkeys(pts))
            split = kept
        tasks = []
        for m, lat in sorted(new):
            goal = list(self.base)
            for k, a in enumerate(self.axes):
                goal[a] = self._value(k, lat[k])
            tasks.append(replace(self.templates[m], task_id=self.next_id, goal=tuple(goal)))
            self.ids[(m, lat)] = self.next_id
            self.next_id += 1
        self.cells = [
            (m, tuple(a + b for a, b in zip(lo, off)), side // 2)
            for m, lo, side in split
            for off in itertools.product((0, side // 2), repeat=len(lo))
        ]
        if tasks:
            self.per_round.append(len(tasks))
        self.over = not tasks or self.truncated
        return tasks

    def summary(self) -> dict[str, Any]:
        """``rounds`` run, ``tasks`` added (``per_round``), ``truncated`` (the last round cut by ``max_tasks``)."""
        return {
            "rounds": len(self.per_round),
            "tasks": sum(self.per_round),
            "per_round": list(self.per_round),
            "truncated": self.truncated,
        }
