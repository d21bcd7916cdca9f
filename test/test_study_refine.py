"""``refine:``: adaptive refinement of a goal map near its feasibility boundary and iso-capacity lines.

Checked against a dense grid on the paper's arms (quintic moves of 2 s at 0.1 s steps, ~1 ms a
task): the refined study's boundary is the dense grid's, from a fraction of its tasks; its table
is the same serially and on 2 workers, and a resumed study gives it again without recomputing.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from core_fixtures import REPO_ROOT

from coop_dynamics.errors import ConfigError, CoopDynamicsError
from coop_dynamics.io.study_store import StudyStore, read_part, read_rows, without_timing, write_rows_atomic
from coop_dynamics.load.study import GOAL_AXES, expand_tasks, parse_spec, run_task
from coop_dynamics.load.study_refine import Refinement

BOX = {"from": -0.08, "to": 0.08}
BASE = {
    "name": "refine",
    "config": str(REPO_ROOT / "config" / "paper.yaml"),
    "durations": [2.0],
    "dt": 0.1,
    "methods": ["zero_internal", "optimal"],
}
#: the refined map: a 5 x 5 grid (4 cm), 4 rounds: the boundaries to 2.5 mm, as a 65 x 65 grid would find them
REFINED = {
    **BASE,
    "goals": {"grid": {"dx": {**BOX, "num": 5}, "dy": {**BOX, "num": 5}}},
    "refine": {"rounds": 4, "levels_kg": [5.0], "methods": ["zero_internal"]},
}
DENSE = {**BASE, "goals": {"grid": {"dx": {**BOX, "num": 65}, "dy": {**BOX, "num": 65}}}}
H = 0.0025  # the dense grid's cell
#: the same with 2 rounds (179 tasks): scheduling and resume
SMALL = {**REFINED, "refine": {**REFINED["refine"], "rounds": 2}}


def spec(base=REFINED, **changes):
    return parse_spec({**base, **changes}, "test-spec")


def _run(s, out, **kw):
    from coop_dynamics.cli.study import run_study

    return run_study(s, out, progress=False, figures=False, **kw)


@pytest.fixture(scope="module")
def refined(tmp_path_factory):
    out = tmp_path_factory.mktemp("refined")
    summary = _run(spec(), out, workers=0)
    return summary, read_rows(out / "results.csv")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("small")
    summary = _run(spec(SMALL), out, workers=0)
    return summary, read_rows(out / "results.csv")


@pytest.fixture(scope="module")
def dense(tmp_path_factory):
    out = tmp_path_factory.mktemp("dense")
    _run(spec(DENSE), out, workers=0)
    return read_rows(out / "results.csv")


def crossings(rows, method, level=None):
    """Where a boundary crosses the lines between neighbouring goals (x then y lines): the midpoint of a pair on
    both sides of the feasibility boundary (``level`` None), or the linear interpolation of the level."""
    cap = {(r["dx"], r["dy"]): (r["capacity_kg"] if r["feasible"] else 0.0) for r in rows if r["method"] == method}
    out = []
    for ax in (0, 1):
        lines: dict[float, list] = {}
        for p in cap:
            lines.setdefault(p[1 - ax], []).append(p)
        for ps in lines.values():
            ps.sort(key=lambda p: p[ax])
            for a, b in zip(ps, ps[1:]):
                ca, cb = cap[a], cap[b]
                if level is None and (ca > 0) != (cb > 0):
                    out.append(((a[0] + b[0]) / 2, (a[1] + b[1]) / 2))
                elif level is not None and (ca >= level) != (cb >= level):
                    f = 0.5 if not (0 < ca < np.inf and 0 < cb < np.inf) else (level - ca) / (cb - ca)
                    out.append((a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])))
    return np.array(out)


def farthest(a, b):
    """The largest distance from a point of ``a`` to the nearest point of ``b``."""
    return float(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2).min(axis=1).max())


def test_refined_boundaries_are_the_dense_grids_from_far_fewer_tasks(refined, dense):
    summary, rows = refined
    n_dense = len(dense) // 2
    # 25 grid tasks, then 4 rounds near zero_internal's feasibility boundary and its 5 kg line: 887 of 4225
    ref = summary["refine"]
    assert ref["rounds"] == 4 and ref["tasks"] == sum(ref["per_round"]) == summary["tasks"] - 25
    assert not ref["truncated"] and ref["per_round"] == sorted(ref["per_round"])  # a longer boundary each round
    assert summary["tasks"] < 0.25 * n_dense, (summary["tasks"], n_dense)
    # every refined goal is a goal of the dense grid, and its rows are that goal's rows there, exactly
    by_goal = {(r["dx"], r["dy"], r["method"]): r for r in dense}
    assert without_timing(
        [dict(by_goal[(r["dx"], r["dy"], r["method"])], task_id=r["task_id"]) for r in rows]
    ) == without_timing(rows)
    for level in (None, 5.0):
        d, r = crossings(dense, "zero_internal", level), crossings(rows, "zero_internal", level)
        assert len(d) > 40 and len(r) == len(d)
        # the boundary within the dense grid's cell (it is in fact the same: the same pairs of goals)
        assert farthest(d, r) <= H and farthest(r, d) <= H
        assert farthest(d, r) == farthest(r, d) == 0.0
    # a boundary the spec does not refine (optimal's 50 kg line) is found only to the grid's 4 cm
    assert farthest(crossings(dense, "optimal", 50.0), crossings(rows, "optimal", 50.0)) > 2 * H


def test_a_level_crossing_along_a_line_within_the_dense_grids_cell(tmp_path):
    # one axis: dy from 0 to 8 cm at dx = 2 cm; 5 points and 4 rounds (2.5 mm) against 65 points
    line = {**BASE, "goals": {"grid": {"dx": 0.02, "dy": {"from": 0.0, "to": 0.08, "num": 5}}}, "methods": ["optimal"]}
    s = spec(line, refine={"rounds": 4, "levels_kg": [60.0], "feasibility": False})
    summary = _run(s, tmp_path / "r", workers=0)
    rows = read_rows(tmp_path / "r" / "results.csv")
    _run(
        spec(line, goals={"grid": {"dx": 0.02, "dy": {"from": 0.0, "to": 0.08, "num": 65}}}), tmp_path / "d", workers=0
    )
    grid = read_rows(tmp_path / "d" / "results.csv")

    def crossing(rs):
        pts = sorted((r["dy"], r["capacity_kg"]) for r in rs)
        (y0, c0), (y1, c1) = next((a, b) for a, b in zip(pts, pts[1:]) if (a[1] >= 60) != (b[1] >= 60))
        return y0 + (60.0 - c0) / (c1 - c0) * (y1 - y0), y1 - y0

    (y_ref, width), (y_dense, cell) = crossing(rows), crossing(grid)
    assert width == pytest.approx(cell) == pytest.approx(0.08 / 64)
    assert abs(y_ref - y_dense) <= cell and y_ref == y_dense
    assert summary["tasks"] == 5 + 4 and summary["refine"]["rounds"] == 4  # one midpoint a round


def test_the_table_is_the_same_serially_and_on_two_workers(small, tmp_path):
    pytest.importorskip("distributed")
    summary = _run(spec(SMALL), tmp_path, workers=2, batch_size=3)
    assert summary["workers"] == 2 and summary["refine"] == small[0]["refine"]
    assert without_timing(read_rows(tmp_path / "results.csv")) == without_timing(small[1])


def test_an_interrupted_refinement_resumes_without_recomputing(small, tmp_path):
    grid, (first, second) = 25, small[0]["refine"]["per_round"]
    calls = []

    def interrupted(system, spec_, task):
        calls.append(task.task_id)
        if len(calls) == grid + first + second // 2:  # Ctrl-C in the middle of the second round
            raise KeyboardInterrupt
        return run_task(system, spec_, task)

    with pytest.raises(KeyboardInterrupt):
        _run(spec(SMALL), tmp_path, workers=0, batch_size=7, task_fn=interrupted)
    done = {r["task_id"] for r in StudyStore(tmp_path).rows()}
    assert set(range(grid + first)) < done < set(range(grid + first + second))  # whole rounds, then some
    with pytest.raises(CoopDynamicsError, match="another study: spec changed"):
        _run(spec(SMALL, refine={**SMALL["refine"], "rounds": 3}), tmp_path, workers=0, resume=True)
    seen = []
    summary = _run(
        spec(SMALL),
        tmp_path,
        workers=0,
        resume=True,
        task_fn=lambda s, sp, t: (seen.append(t.task_id), run_task(s, sp, t))[1],
    )
    assert sorted(seen) == sorted(set(range(small[0]["tasks"])) - done) and summary["skipped"] == len(done)
    assert summary["refine"] == small[0]["refine"]
    assert without_timing(read_rows(tmp_path / "results.csv")) == without_timing(small[1])
    # resumed again: nothing to compute, every round replayed from the parts
    again = _run(spec(SMALL), tmp_path, workers=0, resume=True, task_fn=lambda *a: pytest.fail("recomputed"))
    assert again["computed"] == 0 and again["tasks"] == small[0]["tasks"]


def test_a_part_beyond_every_round_is_rejected_at_the_end(small, tmp_path):
    import shutil

    out = tmp_path / "study"
    first = _run(spec(SMALL), out, workers=0)
    (out / "results.csv").unlink()
    part = sorted((out / "parts").glob("part-*.csv"))[-1]
    fp = part.read_text().split("fingerprint=")[1].split()[0]
    stray = out / "parts" / "part-9000000-9000001.csv"
    write_rows_atomic(stray, [dict(r, task_id=r["task_id"] + 9_000_000) for r in read_part(part, fp)], fingerprint=fp)
    warnings: list[str] = []
    again = _run(spec(SMALL), out, workers=0, resume=True, warn=warnings.append)
    assert again["computed"] == 0 and again["tasks"] == first["tasks"]
    assert len(warnings) == 1 and "part-9000000-9000001.csv" in warnings[0] and "out of range" in warnings[0]
    assert without_timing(read_rows(out / "results.csv")) == without_timing(small[1])
    shutil.rmtree(out)


def _fake_rows(tasks, capacity):
    """The rows of ``tasks`` for one method, with ``capacity(goal)`` or ``capacity(goal, task)`` (nan: infeasible)."""
    import inspect

    two = len(inspect.signature(capacity).parameters) == 2
    out = []
    for t in tasks:
        c = capacity(t.goal, t) if two else capacity(t.goal)
        out.append(
            {"task_id": t.task_id, "method": "optimal", "split": "", "feasible": bool(np.isfinite(c)), "capacity_kg": c}
        )
    return out


def _refine(s, capacity, shuffle=None):
    tasks = expand_tasks(s)
    ref = Refinement(s, tasks, GOAL_AXES)
    rounds = []
    new = tasks
    while new:
        rows = _fake_rows(new, capacity)
        if shuffle is not None:
            shuffle.shuffle(rows)  # results in any order
        ref.record(rows)
        new = ref.next_round()
        rounds.append(new)
    return tasks + [t for r in rounds for t in r], ref


def s_goals():
    return {"grid": {"dx": {"from": 0.0, "to": 0.04, "num": 5}, "dy": {"from": 0.0, "to": 0.04, "num": 5}}}


def test_rounds_split_only_the_cells_a_boundary_crosses_with_canonical_ids():
    s = spec(BASE, goals=s_goals(), methods=["optimal"], refine={"rounds": 2, "levels_kg": [10.0]})

    def capacity(g):  # feasible up to dx = 1.5 cm, 10 kg carried up to dx = 0.83 cm
        return np.nan if g[0] > 0.015 else 20.0 - 1200.0 * g[0]

    tasks, ref = _refine(s, capacity)
    again, _ = _refine(s, capacity, random.Random(7))
    assert tasks == again  # the same tasks and ids whatever the order the results came in
    assert [t.task_id for t in tasks] == list(range(len(tasks)))
    new = tasks[25:]
    xs = sorted({t.goal[0] for t in new})
    # round 1 splits the 2 columns of cells at dx 0-1 cm (10 kg) and 1-2 cm (feasibility); round 2 the halves
    # at 0.5-1 cm and 1.5-2 cm
    assert xs == [0.0, 0.005, 0.0075, 0.01, 0.015, 0.0175, 0.02]
    r1 = [t for t in new if all(round(v / 0.005, 9) % 1 == 0 for v in t.goal[:2])]
    # 2 columns of 4 cells: 5 new points each, those of shared edges counted once (3 in a column, 4 between)
    assert len(r1) == ref.per_round[0] == 2 * (4 * 5 - 3) - 4
    ids = [(t.goal[1], t.goal[0]) for t in new[: len(r1)]]
    assert ids != sorted(ids) and [t.goal[:2] for t in new[: len(r1)]] == sorted(t.goal[:2] for t in r1)
    assert all(t.duration == 2.0 and t.payload == "object" and t.weights_label == "equal" for t in new)
    assert ref.summary() == {"rounds": 2, "tasks": len(new), "per_round": [30, len(new) - 30], "truncated": False}
    # nothing crosses: no round at all
    flat, ref = _refine(s, lambda g: 30.0)
    assert len(flat) == 25 and ref.summary()["rounds"] == 0
    # levels only: the feasibility boundary alone is not refined, the 10 kg line is
    lv = spec(
        BASE, goals=s_goals(), methods=["optimal"], refine={"rounds": 1, "levels_kg": [10.0], "feasibility": False}
    )
    only, _ = _refine(lv, capacity)
    assert sorted({t.goal[0] for t in only[25:]}) == [0.0, 0.005, 0.01]


def test_each_duration_payload_and_weights_set_is_its_own_map():
    s = spec(
        BASE,
        goals=s_goals(),
        methods=["optimal"],
        durations=[1.0, 2.0],
        payloads=["object", "point"],
        refine={"rounds": 2},
    )

    def capacity(g, task):  # only the 2 s moves of the point payload have a boundary (at dx = 1.3 cm)
        return np.nan if task.duration == 2.0 and task.payload == "point" and g[0] > 0.013 else 5.0

    tasks, ref = _refine(s, capacity)
    grid = len(s.goals) * 4
    new = tasks[grid:]
    assert new and all(t.duration == 2.0 and t.payload == "point" for t in new)
    assert sorted({t.goal[0] for t in new}) == [0.01, 0.0125, 0.015, 0.02]
    assert len({t.goal for t in new}) == len(new)  # each new goal once in its map


def test_max_tasks_cuts_a_round_deterministically_and_ends_the_refinement():
    def capacity(g):  # a circular boundary: many cells
        return np.nan if np.hypot(g[0] - 0.02, g[1] - 0.02) > 0.013 else 5.0

    full_spec = spec(BASE, goals=s_goals(), methods=["optimal"], refine={"rounds": 3})
    full, _ = _refine(full_spec, capacity)
    cut_spec = spec(BASE, goals=s_goals(), methods=["optimal"], refine={"rounds": 3, "max_tasks": 60})
    cut, ref = _refine(cut_spec, capacity)
    assert len(full) > 80 and 55 <= len(cut) <= 60 and ref.summary()["truncated"]
    assert cut == _refine(cut_spec, capacity, random.Random(3))[0]
    assert {t.goal for t in cut} < {t.goal for t in full}


def test_refine_spec_errors_name_the_key():
    grid = {"grid": {"dx": {**BOX, "num": 3}, "dy": {**BOX, "num": 3}}}
    bad = [
        ({"goals": {"list": [{"displacement": [0.01, 0, 0]}]}}, "refine: needs goals: {grid: ...}"),
        ({"goals": {"grid": {"dx": [0, 0.01], "dy": [0, 0.01], "dz": [0, 0.01]}}}, "varies along 3 (dx, dy, dz)"),
        ({"goals": {"grid": {"dx": [0, 0.01, 0.01]}}}, "distinct values"),
        ({"refine": {"rounds": 0}}, "refine.rounds: must be an integer from 1 to 12"),
        ({"refine": {"rounds": 2, "levels_kg": [0]}}, "refine.levels_kg: must hold masses > 0"),
        ({"refine": {"rounds": 2, "methods": ["best"]}}, "refine.methods: must be a non-empty list of the spec's"),
        ({"refine": {"rounds": 2, "max_tasks": 5}}, "refine.max_tasks: is 5, fewer than the grid's 9 tasks"),
        ({"refine": {"rounds": 2, "feasibility": False}}, "refine: has nothing to refine"),
        ({"refine": {"rounds": 2, "speed": 1}}, "refine.speed: unknown key"),
        (
            {"search": {"fastest": {"payload_kg": [1.0], "durations": {"from": 0.5, "to": 1.0}}}},
            "refine: cannot be combined with search: fastest",
        ),
        ({"motion": "forward"}, "refine: needs motion: quintic"),
    ]
    for change, message in bad:
        data = {**BASE, "goals": grid, "refine": {"rounds": 2}, **change}
        with pytest.raises(
            ConfigError,
            match=message.replace("(", r"\(")
            .replace(")", r"\)")
            .replace("{", r"\{")
            .replace("}", r"\}")
            .replace(".", r"\."),
        ):
            parse_spec(data, "t")
    # levels default to the spec's levels (the maps' iso-capacity lines)
    assert parse_spec({**BASE, "goals": grid, "levels": [3.0], "refine": {"rounds": 1}}).refine["levels_kg"] == [3.0]


def test_the_spec_limits_count_the_refinements_maximum():
    big = {"grid": {"dx": {**BOX, "num": 100}, "dy": {**BOX, "num": 100}}}
    # 10^4 grid tasks; 6 rounds: a lattice of 6337^2 = 4.0e7 goals
    with pytest.raises(
        ConfigError,
        match=r"goals: the spec may expand to 40157569 tasks when refined \(6 rounds; "
        r"lower refine.rounds or set refine.max_tasks\); at most 1000000",
    ):
        parse_spec({**BASE, "goals": big, "refine": {"rounds": 6}})
    assert (
        parse_spec({**BASE, "goals": big, "refine": {"rounds": 6, "max_tasks": 500_000}}).refine["max_tasks"] == 500_000
    )
    with pytest.raises(ConfigError, match=r"800000 tasks x 5 methods need about .* GiB in the driver; at most 4 GiB"):
        parse_spec(
            {
                **BASE,
                "goals": big,
                "methods": ["zero_internal", "optimal", "bounded", "best"],
                "zero_internal_splits": ["equal", "pseudo_inverse"],
                "refine": {"rounds": 6, "max_tasks": 800_000},
            }
        )


def test_refined_maps_draw_a_mesh_with_the_boundary_and_the_goals(refined, tmp_path, monkeypatch):
    import matplotlib.figure
    from matplotlib.collections import PathCollection, TriMesh
    from matplotlib.contour import ContourSet

    from coop_dynamics.io.study_figures import grid_rows, plot_study

    figs = []
    real = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(
        matplotlib.figure.Figure, "savefig", lambda self, *a, **k: (figs.append(self), real(self, *a, **k))
    )
    s = spec()
    rows = refined[1]
    assert [p.name for p in plot_study(rows, tmp_path, s)] == ["capacity_map_2s.png"]
    panels = [ax for ax in figs[0].axes if ax.get_title()]
    n_goals = len(rows) // 2
    for ax, method in zip(panels, ("zero_internal", "optimal")):
        assert any(isinstance(c, TriMesh) for c in ax.collections), method  # a mesh, not cells or squares
        dots = [c for c in ax.collections if isinstance(c, PathCollection) and len(c.get_offsets()) == n_goals]
        assert dots, method  # every goal computed, refined ones included
        levels = [list(c.levels) for c in ax.collections if isinstance(c, ContourSet)]
        assert ([0.5] in levels) == (method == "zero_internal") and [5.0] in levels, (
            method,
            levels,
        )  # optimal: feasible everywhere
    # the capacity-vs-duration figure's medians are over the grid's own goals only
    assert {(r["dx"], r["dy"]) for r in grid_rows(rows, s)} == {g[:2] for g in s.goals}
    assert grid_rows(rows, spec(DENSE)) == rows


def test_cli_prints_the_refinement(tmp_path, capsys):
    import yaml

    from coop_dynamics.cli.main import main

    f = tmp_path / "spec.yaml"
    f.write_text(yaml.safe_dump({**REFINED, "refine": {**REFINED["refine"], "rounds": 1}}))  # 25 + 24 tasks
    assert main(["study", str(f), "--out", str(tmp_path / "o"), "--workers", "0", "--quiet", "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "refined: 1 round, " in out and "tasks added near the boundaries" in out
    f.write_text(yaml.safe_dump({**REFINED, "refine": {"rounds": "many"}}))
    assert main(["study", str(f), "--out", str(tmp_path / "p"), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refine.rounds: must be an integer from 1 to 12, got 'many'" in err[0]


def test_the_example_spec_reads():
    from coop_dynamics.cli.study import read_spec

    s = read_spec(REPO_ROOT / "config" / "studies" / "paper_refine.yaml")
    assert s.refine["rounds"] == 4 and s.refine["levels_kg"] == [5.0, 50.0] and s.refine["axes"] == ["dx", "dy"]
    assert len(expand_tasks(s)) == 81 and s.refine["max_tasks"] == 8000
