"""Studies that search: the fastest move per goal (bisection over uniform time scaling), Sobol goals.

Each is checked against a dense grid of ordinary tasks on the paper's arms (1 cm moves, 40 samples).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from core_fixtures import REPO_ROOT, paper_system

from coop_dynamics.errors import ConfigError
from coop_dynamics.load.study import expand_tasks, parse_spec, run_task

BASE = {
    "config": str(REPO_ROOT / "config" / "paper.yaml"),
    "goals": {"list": [{"displacement": [0.0, 0.01, 0.0]}]},
    "methods": ["zero_internal", "optimal"],
    "dt": 0.05,
}


def test_fastest_matches_a_dense_grid_of_durations(tmp_path):
    from coop_dynamics.cli.study import run_study
    from coop_dynamics.io.study_store import read_rows

    paper = paper_system()
    s = parse_spec(
        {
            **BASE,
            "search": {"fastest": {"payload_kg": [10.0], "durations": {"from": 0.2, "to": 2.0}, "tolerance_s": 0.005}},
        }
    )
    summary = run_study(s, tmp_path, workers=0, progress=False, figures=False)
    rows = read_rows(tmp_path / "results.csv")
    assert summary["tasks"] == 1 and [r["method"] for r in rows] == ["zero_internal", "optimal"]
    fastest = {r["method"]: r for r in rows}
    assert all(r["target_kg"] == 10.0 and r["feasible"] and r["capacity_kg"] >= 10.0 for r in rows)
    # the dense grid: ordinary tasks, each its own IK, at every 0.025 s with the same 41 samples
    grid = np.round(np.arange(0.3, 0.801, 0.025), 3)
    caps = {}
    for T in grid:
        g = parse_spec({**BASE, "durations": [float(T)], "dt": float(T) / 40})
        caps[T] = {r["method"]: r["capacity_kg"] for r in run_task(paper, g, expand_tasks(g, paper)[0])}
    for method in ("zero_internal", "optimal"):
        c = np.array([caps[T][method] for T in grid])
        assert np.all(np.diff(c[np.isfinite(c)]) > 0)  # slower carries more (what the bisection assumes)
        first = grid[np.argmax(np.nan_to_num(c) >= 10.0)]  # the shortest grid duration that carries 10 kg
        assert first - 0.025 - 0.005 <= fastest[method]["duration_s"] <= first + 1e-9, method
    assert fastest["optimal"]["duration_s"] < fastest["zero_internal"]["duration_s"]


def test_fastest_says_when_not_even_the_slowest_move_carries_it():
    paper = paper_system()
    s = parse_spec({**BASE, "search": {"fastest": {"payload_kg": [1e4], "durations": {"from": 0.5, "to": 1.0}}}})
    rows = run_task(paper, s, expand_tasks(s, paper)[0])
    assert all(not r["feasible"] and "10000 kg is not carried even in 1 s" in r["reason"] for r in rows)
    with pytest.raises(ConfigError, match="timing"):
        parse_spec(
            {
                **BASE,
                "search": {
                    "fastest": {"payload_kg": [1.0], "durations": {"from": 0.5, "to": 1.0}, "timing": "bang_bang"}
                },
            }
        )
    with pytest.raises(ConfigError, match="search.fastest.durations.to: must be > from"):
        parse_spec({**BASE, "search": {"fastest": {"payload_kg": [1.0], "durations": {"from": 1.0, "to": 0.5}}}})


def test_time_optimal_fastest_is_no_slower_than_uniform_scaling_and_carries_the_level():
    """timing: time_optimal beside timing: uniform, the same goal and level: the retimed move is shorter (the
    paper's arms: 17-18 % on a rest-to-rest move, timing_notes.md) and its exact DLCC is >= the level."""
    paper = paper_system()
    fast = {"payload_kg": [10.0], "durations": {"from": 0.2, "to": 1.0}, "tolerance_s": 0.002}
    rows = {}
    for timing in ("uniform", "time_optimal"):
        s = parse_spec({**BASE, "search": {"fastest": {**fast, "timing": timing}}})
        rows[timing] = {r["method"]: r for r in run_task(paper, s, expand_tasks(s, paper)[0])}
    for method in ("zero_internal", "optimal"):
        uni, opt = rows["uniform"][method], rows["time_optimal"][method]
        assert uni["feasible"] and opt["feasible"], (uni["reason"], opt["reason"])
        assert opt["capacity_kg"] >= 10.0 * (1 - 1e-6) and opt["reason"].endswith("(time_optimal)")
        assert opt["duration_s"] < 0.95 * uni["duration_s"], (method, opt["duration_s"], uni["duration_s"])


def test_sobol_goals_cover_the_box_and_agree_with_a_dense_grid():
    paper = paper_system()
    box = {"dx": {"from": -0.02, "to": 0.02}, "dy": {"from": 0.0, "to": 0.02}}
    s = parse_spec(
        {**BASE, "goals": {"sobol": {"n": 32, "seed": 3, **box}}, "durations": [1.0], "dt": 0.1, "methods": ["optimal"]}
    )
    assert s.goals == parse_spec({**BASE, "goals": {"sobol": {"n": 32, "seed": 3, **box}}}).goals  # deterministic
    g = np.array(s.goals)
    assert g.shape == (32, 6) and np.all(g[:, 2:] == 0.0)
    assert np.all((-0.02 <= g[:, 0]) & (g[:, 0] <= 0.02) & (0.0 <= g[:, 1]) & (g[:, 1] <= 0.02))
    assert len(set(g[:, 0])) == 32  # 32 distinct values per axis (a 32-point grid: 5 or 6)
    sobol = [run_task(paper, s, t)[0]["capacity_kg"] for t in expand_tasks(s, paper)]
    dense = parse_spec(
        {
            **BASE,
            "goals": {"grid": {"dx": {"from": -0.02, "to": 0.02, "num": 9}, "dy": {"from": 0.0, "to": 0.02, "num": 5}}},
            "durations": [1.0],
            "dt": 0.1,
            "methods": ["optimal"],
        }
    )
    grid = [run_task(paper, dense, t)[0]["capacity_kg"] for t in expand_tasks(dense, paper)]
    grid = [c for c in grid if math.isfinite(c)]
    # the mean capacity over the box: Sobol's 32 points agree with the 45-point grid's trapezoid-free mean
    assert np.mean(sobol) == pytest.approx(np.mean(grid), rel=0.1)
    assert min(grid) * 0.99 <= min(sobol) and max(sobol) <= max(grid) * 1.01
    with pytest.raises(ConfigError, match="goals.sobol.n: must be an integer from 1 to"):
        parse_spec({**BASE, "goals": {"sobol": {"n": 0, **box}}})
