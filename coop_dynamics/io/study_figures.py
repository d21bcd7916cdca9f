"""Figures of a study's table: the capacity over the workspace (one panel per method) and vs move duration."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from coop_dynamics.load.study import GOAL_AXES

_AXIS_LABEL = {
    "dx": "goal dx (m)",
    "dy": "goal dy (m)",
    "dz": "goal dz (m)",
    "rx": "goal rx (rad)",
    "ry": "goal ry (rad)",
    "rz": "goal rz (rad)",
}


def method_label(row: dict[str, Any]) -> str:
    """``zero_internal (equal)``, ``zero_internal (pseudo_inverse)``, ``optimal``, ..."""
    return f"{row['method']} ({row['split']})" if row["split"] else row["method"]


def _labels(rows: Sequence[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(method_label(r) for r in rows))


def _capacity(row: dict[str, Any]) -> float:
    """The capacity to draw: nan for a failed task, inf when the torques do not grow with the payload."""
    return row["capacity_kg"] if row["feasible"] else float("nan")


def varying_goal_axes(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The goal axes that take more than one value, in GOAL_AXES order."""
    return [a for a in GOAL_AXES if len({r[a] for r in rows}) > 1]


def _grid(x: np.ndarray, y: np.ndarray, c: np.ndarray):
    """``(xs, ys, C)`` when the points are a full grid over their unique x and y values, else None."""
    xs, ys = np.unique(x), np.unique(y)
    if xs.size * ys.size != x.size or xs.size < 2 or ys.size < 2:
        return None
    grid = np.full((ys.size, xs.size), np.nan)
    grid[np.searchsorted(ys, y), np.searchsorted(xs, x)] = c
    return xs, ys, grid


def _edges(v: np.ndarray) -> np.ndarray:
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _legend(ax, boundary: bool, iso: bool) -> None:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="k", lw=1.2, label="feasibility boundary")] if boundary else []
    if iso:
        handles.append(Line2D([], [], color="w", lw=1.0, ls="--", label="iso-capacity"))
    if handles:
        leg = ax.legend(handles=handles, fontsize=7, loc="lower right", framealpha=0.6)
        leg.get_frame().set_facecolor("0.6")


def _refined_panel(ax, x, y, c, norm, levels: Sequence[float], cmap):
    """A refined map (a grid with goals added near its boundaries): a triangulated mesh of the goals, drawn as dots,
    with the feasibility boundary and iso-capacity lines as contours on it; None when the goals span no area."""
    import matplotlib.tri as mtri

    finite = np.isfinite(c)
    try:
        tri = mtri.Triangulation(x, y)
    except (RuntimeError, ValueError):  # collinear goals: no mesh
        return None
    feasible = (finite | np.isposinf(c)).astype(float)
    boundary = bool(0 < feasible.sum() < feasible.size)
    if boundary:
        ax.tricontour(tri, feasible, levels=[0.5], colors="k", linewidths=1.2)
    cap = np.where(finite, c, 0.0)
    shown = mtri.Triangulation(x, y, tri.triangles, mask=~np.all(finite[tri.triangles], axis=1))
    ax.set_facecolor(cmap.get_bad())  # a triangle with an infeasible (or motionless) corner: not coloured
    mesh = ax.tripcolor(shown, cap, cmap=cmap, norm=norm, shading="gouraud", rasterized=True)
    vals = c[finite]
    inside = sorted(lv for lv in levels if vals.size and vals.min() < lv < vals.max())
    if inside:
        cs = ax.tricontour(shown, cap, levels=inside, colors="w", linewidths=1.0, linestyles="--")
        ax.clabel(cs, fmt=lambda v: f"{v:g} kg", fontsize=7)
    ax.scatter(
        x,
        y,
        s=float(np.clip(1000.0 / max(1, x.size), 0.3, 6.0)),
        marker="o",
        facecolors="k",
        edgecolors="w",
        linewidths=0.25,
    )  # each goal computed
    _legend(ax, boundary, bool(inside))
    return mesh


def _panel(ax, fig, x, y, c, norm, levels: Sequence[float], cmap, refined: bool = False) -> None:
    """One method's map: cells (a grid), a mesh (a refined grid) or points, the feasibility boundary and
    iso-capacity lines."""
    finite = np.isfinite(c)
    g = _grid(x, y, np.where(np.isposinf(c), np.nan, c))
    mesh = _refined_panel(ax, x, y, c, norm, levels, cmap) if g is None and refined else None
    if mesh is None and g is not None:
        xs, ys, grid = g
        mesh = ax.pcolormesh(
            _edges(xs), _edges(ys), np.ma.masked_invalid(grid), cmap=cmap, norm=norm, shading="flat", rasterized=True
        )
        feasible = _grid(x, y, (finite | np.isposinf(c)).astype(float))[2]
        boundary = bool(0 < feasible.sum() < feasible.size)
        if boundary:  # the feasibility boundary (a contour of the 0/1 mask)
            ax.contour(xs, ys, feasible, levels=[0.5], colors="k", linewidths=1.2)
        inside = [lv for lv in levels if np.nanmin(grid) < lv < np.nanmax(grid)] if np.any(np.isfinite(grid)) else []
        if inside and min(grid.shape) >= 2:
            cs = ax.contour(
                xs,
                ys,
                np.where(np.isfinite(grid), grid, np.nan),
                levels=sorted(inside),
                colors="w",
                linewidths=1.0,
                linestyles="--",
            )
            ax.clabel(cs, fmt=lambda v: f"{v:g} kg", fontsize=7)
        _legend(ax, boundary, bool(inside and min(grid.shape) >= 2))
    elif mesh is None:  # scattered goals (a list, Sobol points): markers sized to the point density
        size = float(np.clip(4000.0 / max(1, x.size), 4.0, 60.0))
        mesh = ax.scatter(x[finite], y[finite], c=c[finite], cmap=cmap, norm=norm, s=size, marker="s", lw=0)
        failed = ~finite & ~np.isposinf(c)
        ax.scatter(x[failed], y[failed], marker="x", color="0.55", s=size * 0.6, lw=0.8)
    unbounded = np.isposinf(c)
    if unbounded.any() and unbounded.sum() <= 50:  # no move: the bearings carry everything
        ax.scatter(x[unbounded], y[unbounded], marker="o", facecolors="none", edgecolors="k", s=30, lw=0.8)
    fig.colorbar(mesh, ax=ax, label="capacity (kg)")


def plot_capacity_map(
    rows: Sequence[dict[str, Any]],
    out: Path,
    title: str = "",
    levels: Sequence[float] = (),
    scale: str = "per_method",
    refined: bool = False,
) -> list[Path]:
    """One figure per move duration, payload model and weights set: the capacity at each goal, a panel per method.

    The two goal axes that vary most are the plot's axes (one varying axis: a line per method;
    none: nothing to map). A full grid of goals is drawn as cells (``pcolormesh``) with the
    feasibility boundary (black) and iso-capacity lines at ``levels`` kg (white, dashed); other
    goals as points. ``scale``: ``per_method`` (each panel its own colour scale, so every method's
    map is readable) or ``shared_log`` (one logarithmic scale for all panels, to compare them).
    A failed goal (unreachable, no feasible payload) is light grey (cells) or a grey cross
    (points), a goal without motion (capacity inf) an open circle. ``refined`` (a study's
    ``refine``): goals that are not a full grid are a triangulated mesh (``tripcolor``), each goal a
    dot, with the boundary and the iso-capacity lines as contours on it (light grey: a triangle with
    an infeasible corner). Returns the files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, Normalize

    axes_vary = varying_goal_axes(rows)
    if not rows or not axes_vary:
        return []
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.85")
    combos = list(dict.fromkeys((r["payload"], r["weights"]) for r in rows))
    written = []
    for payload, weights in combos:
        sel = [r for r in rows if r["payload"] == payload and r["weights"] == weights]
        labels = _labels(sel)
        for dur in sorted({r["duration_s"] for r in sel}):
            sub = [r for r in sel if r["duration_s"] == dur]
            fig, axs = plt.subplots(
                1, len(labels), figsize=(4.6 * len(labels), 3.9), squeeze=False, constrained_layout=True
            )
            allc = np.array([_capacity(r) for r in sub])
            pos = allc[np.isfinite(allc) & (allc > 0)]
            shared = (
                LogNorm(vmin=pos.min(), vmax=max(pos.max(), pos.min() * 1.01))
                if scale == "shared_log" and pos.size
                else None
            )
            for ax, label in zip(axs[0], labels):
                rs = [r for r in sub if method_label(r) == label]
                c = np.array([_capacity(r) for r in rs])
                x = np.array([r[axes_vary[0]] for r in rs])
                ok, unbounded = np.isfinite(c), np.isposinf(c)
                if len(axes_vary) == 1:
                    order = np.argsort(x)
                    ax.plot(x[order][ok[order]], c[order][ok[order]], "o-", ms=3)
                    failed = ~ok & ~unbounded
                    ax.plot(x[failed], np.zeros(failed.sum()), "x", color="0.5")
                    ax.set_ylabel("capacity (kg)")
                    for lv in levels:
                        ax.axhline(lv, color="0.4", ls=":", lw=1)
                else:
                    y = np.array([r[axes_vary[1]] for r in rs])
                    vals = c[ok]
                    norm = shared or Normalize(
                        vmin=0.0, vmax=float(vals.max()) if vals.size and vals.max() > 0 else 1.0
                    )
                    _panel(ax, fig, x, y, c, norm, levels, cmap, refined)
                    ax.set_ylabel(_AXIS_LABEL[axes_vary[1]])
                ax.set_xlabel(_AXIS_LABEL[axes_vary[0]])
                ax.set_title(label, fontsize=10)
            fig.suptitle(f"{title} capacity map, move {dur:g} s ({payload}, weights {weights})".strip(), fontsize=10)
            suffix = "" if len(combos) == 1 else f"_{payload}_{weights}"
            path = out / f"capacity_map_{dur:g}s{suffix}.png"
            fig.savefig(path, dpi=150)
            plt.close(fig)
            written.append(path)
    return written


def plot_capacity_vs_duration(
    rows: Sequence[dict[str, Any]], out: Path, title: str = "", paper: dict[str, float] | None = None
) -> Path | None:
    """Capacity vs move duration, one line per method (and payload/weights when several).

    With one goal the line is that goal's capacity; with several, the median over the goals with
    their min-max band, a goal that no payload allows (or out of reach) counted as 0 kg, so every
    method's median is over the same goals (a goal without motion, capacity inf, is left out).
    ``paper``: horizontal reference lines (label -> kg).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if len({r["duration_s"] for r in rows}) < 2:
        return None
    groups: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    many = len({(r["payload"], r["weights"]) for r in rows}) > 1
    for r in rows:
        key = method_label(r) + (f", {r['payload']}, weights {r['weights']}" if many else "")
        groups[key][r["duration_s"]].append(r["capacity_kg"] if r["feasible"] else 0.0)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), constrained_layout=True)
    for key, by_dur in groups.items():
        d = np.array(sorted(by_dur))
        vals = [np.where(np.isfinite(v), v, np.nan) for v in (np.array(by_dur[x]) for x in d)]
        med = np.array([np.nanmedian(v) if np.any(np.isfinite(v)) else np.nan for v in vals])
        (line,) = ax.plot(d, med, "-", marker="." if len(d) < 40 else None, label=key)
        if max(len(v) for v in vals) > 1:
            lo = np.array([np.nanmin(v) if np.any(np.isfinite(v)) else np.nan for v in vals])
            hi = np.array([np.nanmax(v) if np.any(np.isfinite(v)) else np.nan for v in vals])
            ax.fill_between(d, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    values = np.array([x for by_dur in groups.values() for v in by_dur.values() for x in v], dtype=float)
    if values.size and np.all(values[np.isfinite(values)] > 0):
        ax.set_yscale("log")  # every method's curve readable when they differ by a factor
    else:
        ax.set_ylim(bottom=0.0)  # zeros (goals no payload allows): linear
    for label, kg in (paper or {}).items():
        ax.axhline(kg, color="0.4", ls=":", lw=1)
        ax.annotate(
            label,
            (ax.get_xlim()[1], kg),
            xytext=(-4, 2),
            textcoords="offset points",
            fontsize=8,
            color="0.3",
            ha="right",
        )
    ax.set_xlabel("move duration (s)" if rows[0]["motion"] == "quintic" else "run length (s)")
    ax.set_ylabel("capacity (kg)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(
        f"{title}: capacity vs {'move duration' if rows[0]['motion'] == 'quintic' else 'run length'}".strip(": "),
        fontsize=10,
    )
    path = out / "capacity_vs_duration.png"
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def grid_rows(rows: Sequence[dict[str, Any]], spec: Any) -> list[dict[str, Any]]:
    """The rows of the spec's own goals: a refined study's added goals (near its boundaries) left out, so a
    median over the goals is the grid's, not weighted towards the boundaries."""
    if not getattr(spec, "refine", None):
        return list(rows)
    goals = {tuple(g) for g in spec.goals}
    return [r for r in rows if tuple(r[a] for a in GOAL_AXES) in goals]


def plot_study(rows: Sequence[dict[str, Any]], out: Path, spec: Any) -> list[Path]:
    """Every figure of a study's table into ``out`` (created): the maps and the capacity vs duration."""
    out.mkdir(parents=True, exist_ok=True)
    refine = getattr(spec, "refine", None) or {}
    levels = sorted(set(spec.levels) | set(refine.get("levels_kg", [])))
    written = plot_capacity_map(rows, out, spec.name, levels, spec.map_scale, refined=bool(refine))
    curve = plot_capacity_vs_duration(grid_rows(rows, spec), out, spec.name, spec.references)
    return written + ([curve] if curve is not None else [])
