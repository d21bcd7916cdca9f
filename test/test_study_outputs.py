"""A study's outputs and presets: Parquet beside the CSV, files as the umask says, study.json, ``motor`` weights."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from core_fixtures import REPO_ROOT, paper_system

from coop_dynamics.io.study_store import read_rows
from coop_dynamics.load.study import expand_tasks, parse_spec, run_task

SPEC = {
    "name": "outputs",
    "config": str(REPO_ROOT / "config" / "paper.yaml"),
    "goals": {"grid": {"dx": [-0.01, 0.0], "dy": [0.0, 0.01]}},
    "durations": [0.5],
    "dt": 0.05,
    "methods": ["zero_internal", "optimal"],
    "weights": {"equal": None},
}


def spec(**changes):
    return parse_spec({**SPEC, **changes}, "test-spec")


def test_parquet_beside_csv_typed_files_as_the_umask_says_and_study_json(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    from coop_dynamics.cli.study import run_study

    old = os.umask(0o002)
    try:
        s = run_study(spec(), tmp_path, workers=0, progress=False, figures=False, fmt="both")
    finally:
        os.umask(old)
    rows = read_rows(tmp_path / "results.csv")
    table = pq.read_table(tmp_path / "results.parquet")
    types = {f.name: str(f.type) for f in table.schema}
    assert types["task_id"] == "int64" and types["feasible"] == "bool" and types["capacity_kg"] == "double"
    assert types["method"] == "string" and table.num_rows == len(rows) == 8
    cols = table.to_pydict()
    for k, r in enumerate(rows):
        for c, v in r.items():
            assert cols[c][k] == v or (isinstance(v, float) and np.isnan(v) and np.isnan(cols[c][k])), (c, k)
    for f in [
        tmp_path / "results.csv",
        tmp_path / "results.parquet",
        tmp_path / "study.json",
        *sorted((tmp_path / "parts").glob("part-*.csv")),
    ]:
        assert f.stat().st_mode & 0o777 == 0o664, f  # umask 002: group-writable, not 0600
    meta = json.loads((tmp_path / "study.json").read_text())
    assert meta["code_version"] == s["code_version"] and meta["code_version"].startswith("0.1.0+")
    assert len(meta["config_hash"]) == 16 and meta["identity"]["config"] == meta["config_hash"]
    run = meta["run"]
    assert run["computed"] == 4 and run["workers"] == 0 and run["wall_s"] > 0 and run["cpu_s"] > 0
    assert 0 < run["efficiency_pct"] and "tasks_per_s" in run


def test_readme_one_liner_loads_a_grid_study_as_a_cube(tmp_path):
    pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    import re

    from coop_dynamics.cli.study import run_study

    run_study(spec(), tmp_path, workers=0, progress=False, figures=False, fmt="parquet")
    text = (REPO_ROOT / "docs" / "studies.md").read_text()
    line = next(ln for ln in re.findall(r"```py\n(.*?)```", text, re.S) if "read_parquet" in ln)
    scope: dict = {}
    exec(line.replace("DIR/", f"{tmp_path}/"), scope)
    cube = scope["cube"]
    assert cube.shape == (2, 2) and list(cube.columns.names) == ["dy"]  # dx rows, dy columns
    rows = read_rows_parquet(tmp_path)
    r = next(x for x in rows if x["dx"] == 0.0 and x["dy"] == 0.01 and x["method"] == "optimal")
    assert cube.loc[0.0, 0.01] == r["capacity_kg"] > 0


def read_rows_parquet(path):
    import pyarrow.parquet as pq

    return pq.read_table(path / "results.parquet").to_pylist()


def test_motor_weights_preset_in_the_cli_the_study_and_the_node_parameters(tmp_path, capsys):
    from coop_dynamics.cli.main import main
    from coop_dynamics.control.controller import Controller
    from coop_dynamics.control.settings import PARAMETERS, validate_settings
    from coop_dynamics.load.distribution import preset_weights

    paper = paper_system()
    w = preset_weights(paper, "motor")
    np.testing.assert_allclose(w, 1.0 / paper.stall_torques**2)
    # the study: {motor: motor} is the same as the explicit weights, and differs from equal weights
    s = spec(
        weights={"motor": "motor", "explicit": [float(x) for x in w], "equal": None},
        goals={"list": [{"displacement": [0.0, 0.01, 0.0]}]},
        methods=["optimal"],
    )
    caps = {t.weights_label: run_task(paper, s, t)[0]["capacity_kg"] for t in expand_tasks(s, paper)}
    assert caps["motor"] == caps["explicit"]
    assert expand_tasks(s, paper)[0].weights == tuple(w)
    with pytest.raises(Exception, match="weights.heavy: must be null, a list of weights or a preset"):
        spec(weights={"heavy": "strong"})
    # the CLI: --weights motor
    traj = tmp_path / "run.csv"
    assert main(["simulate", "--duration", "0.5", "--dt", "0.01", "--out", str(traj)]) == 0
    capsys.readouterr()
    out = []
    for weights in ("motor", ",".join(repr(float(x)) for x in w), None):
        args = ["capacity", "--trajectory", str(traj), "--method", "optimal", "--json"]
        assert main(args + (["--weights", weights] if weights else [])) == 0
        out.append(json.loads(capsys.readouterr().out)["capacity_kg"])
    assert out[0] == pytest.approx(out[1], rel=1e-12) and out[0] != out[2]
    # id_node's joint_weights parameter
    controller = Controller(paper)
    values = {p.name: p.default(paper) for p in PARAMETERS if not p.read_only}
    validate_settings(controller, {**values, "distribution": "optimal", "joint_weights": "motor"})
    np.testing.assert_allclose(controller.weights, w)
    with pytest.raises(ValueError, match="preset 'strong' is unknown"):
        validate_settings(controller, {**values, "joint_weights": "strong"})


def _synthetic_rows(nx, ny, payloads=("object",)):
    """A capacity bowl: 8, 40 kg at the centre for the two methods, infeasible beyond 5 cm, no move at the centre."""
    out, k = [], 0
    for payload in payloads:
        for dx in np.linspace(-0.04, 0.04, nx):
            for dy in np.linspace(-0.04, 0.04, ny):
                d = float(np.hypot(dx, dy))
                for method, top in (("zero_internal", 8.0), ("optimal", 40.0)):
                    cap = np.inf if d == 0 else (top * (1 - (d / 0.05) ** 2) if d < 0.05 else np.nan)
                    out.append(
                        dict(
                            task_id=k,
                            motion="quintic",
                            dx=float(dx),
                            dy=float(dy),
                            dz=0.0,
                            rx=0.0,
                            ry=0.0,
                            rz=0.0,
                            duration_s=2.0,
                            payload=payload,
                            weights="equal",
                            method=method,
                            split="equal" if method == "zero_internal" else "",
                            capacity_kg=cap,
                            feasible=bool(not np.isnan(cap)),
                        )
                    )
                k += 1
    return out


@pytest.mark.parametrize("nx, ny", [(5, 5), (15, 15), (100, 50)])
def test_maps_have_per_method_scales_cells_boundary_and_iso_capacity_lines(tmp_path, monkeypatch, nx, ny):
    import matplotlib.figure
    from matplotlib.collections import QuadMesh

    from coop_dynamics.io.study_figures import plot_capacity_map

    figs = []
    real = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(
        matplotlib.figure.Figure, "savefig", lambda self, *a, **k: (figs.append(self), real(self, *a, **k))
    )
    rows = _synthetic_rows(nx, ny)
    assert [p.name for p in plot_capacity_map(rows, tmp_path, "t", levels=[5.0])] == ["capacity_map_2s.png"]
    (fig,) = figs
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == ["zero_internal (equal)", "optimal"]
    meshes = [next(c for c in ax.collections if isinstance(c, QuadMesh)) for ax in panels]
    assert all(m.get_array().shape == (ny, nx) for m in meshes)  # cells, not a block of markers
    tops = [
        max(r["capacity_kg"] for r in rows if r["method"] == m and np.isfinite(r["capacity_kg"]))
        for m in ("zero_internal", "optimal")
    ]
    assert [m.norm.vmax for m in meshes] == pytest.approx(tops)  # each method its own colour scale
    from matplotlib.contour import ContourSet

    for k, ax in enumerate(panels):
        contours = [list(c.levels) for c in ax.collections if isinstance(c, ContourSet)]
        assert contours[0] == [0.5]  # the feasibility mask's boundary
        if k == 0:  # 5 kg lies within zero_internal's 1.6-7.9 kg: its iso-capacity line
            assert contours == [[0.5], [5.0]]
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        assert legend[0] == "feasibility boundary"
    # a shared log scale, as an option: the same norm in every panel
    figs.clear()
    plot_capacity_map(rows, tmp_path, "t", scale="shared_log")
    norms = {
        (m.norm.vmin, m.norm.vmax, type(m.norm).__name__)
        for ax in figs[0].axes
        for m in ax.collections
        if isinstance(m, QuadMesh)
    }
    assert len(norms) == 1 and next(iter(norms))[2] == "LogNorm"


def test_every_payload_and_weights_set_gets_its_maps(tmp_path):
    from coop_dynamics.io.study_figures import plot_capacity_map

    names = [p.name for p in plot_capacity_map(_synthetic_rows(5, 5, ("object", "point")), tmp_path)]
    assert names == ["capacity_map_2s_object_equal.png", "capacity_map_2s_point_equal.png"]
