"""Figures of a study's table: the capacity over the workspace (one panel per method) and vs move duration."""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from coop_dynamics.load.study import GOAL_AXES

_AXIS_LABEL = {"dx": "goal dx (m)", "dy": "goal dy (m)", "dz": "goal dz (m)",
               "rx": "goal rx (rad)", "ry": "goal ry (rad)", "rz": "goal rz (rad)"}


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


def plot_capacity_map(rows: Sequence[dict[str, Any]], out: Path, title: str = "") -> list[Path]:
    """One figure per move duration: the capacity at each goal, one panel per method.

    The two goal axes that vary most are the plot's axes (one varying axis: a line per method;
    none: nothing to map). Other study axes (payloads, weights) take their first value; a goal
    whose task failed (unreachable, no feasible payload) is a grey cross, one whose torques do not
    grow with the payload (no move) an open circle. Returns the files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_vary = varying_goal_axes(rows)
    if not rows or not axes_vary:
        return []
    first_payload, first_weights = rows[0]["payload"], rows[0]["weights"]
    sel = [r for r in rows if r["payload"] == first_payload and r["weights"] == first_weights]
    labels = _labels(sel)
    written = []
    for dur in sorted({r["duration_s"] for r in sel}):
        sub = [r for r in sel if r["duration_s"] == dur]
        fig, axs = plt.subplots(1, len(labels), figsize=(4.2 * len(labels), 3.6), squeeze=False, constrained_layout=True)
        caps = np.array([_capacity(r) for r in sub])
        vmax = float(np.max(caps[np.isfinite(caps)])) if np.any(np.isfinite(caps)) else 1.0
        for ax, label in zip(axs[0], labels):
            rs = [r for r in sub if method_label(r) == label]
            c = np.array([_capacity(r) for r in rs])
            x = np.array([r[axes_vary[0]] for r in rs])
            ok, unbounded = np.isfinite(c), np.isposinf(c)
            failed = ~ok & ~unbounded
            if len(axes_vary) == 1:
                ax.plot(x[ok], c[ok], "o-")
                ax.plot(x[failed], np.zeros(failed.sum()), "x", color="0.5")
                ax.set_ylabel("capacity (kg)")
            else:
                y = np.array([r[axes_vary[1]] for r in rs])
                sc = ax.scatter(x[ok], y[ok], c=c[ok], cmap="viridis", vmin=0.0, vmax=vmax, marker="s", s=60)
                ax.scatter(x[failed], y[failed], marker="x", color="0.5", s=30)  # unreachable / infeasible
                ax.scatter(x[unbounded], y[unbounded], marker="o", facecolors="none", edgecolors="k", s=40)  # no limit
                ax.set_ylabel(_AXIS_LABEL[axes_vary[1]])
                fig.colorbar(sc, ax=ax, label="capacity (kg)")
            ax.set_xlabel(_AXIS_LABEL[axes_vary[0]])
            ax.set_title(label, fontsize=10)
        fig.suptitle(f"{title} capacity map, move {dur:g} s ({first_payload}, weights {first_weights})".strip(), fontsize=10)
        path = out / f"capacity_map_{dur:g}s.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    return written


def plot_capacity_vs_duration(rows: Sequence[dict[str, Any]], out: Path, title: str = "",
                              paper: dict[str, float] | None = None) -> Path | None:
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
        ax.annotate(label, (ax.get_xlim()[1], kg), xytext=(-4, 2), textcoords="offset points", fontsize=8,
                    color="0.3", ha="right")
    ax.set_xlabel("move duration (s)" if rows[0]["motion"] == "quintic" else "run length (s)")
    ax.set_ylabel("capacity (kg)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"{title}: capacity vs {'move duration' if rows[0]['motion'] == 'quintic' else 'run length'}".strip(": "),
                 fontsize=10)
    path = out / "capacity_vs_duration.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def plot_study(rows: Sequence[dict[str, Any]], out: Path, spec: Any) -> list[Path]:
    """Every figure of a study's table into ``out`` (created): the maps and the capacity vs duration."""
    out.mkdir(parents=True, exist_ok=True)
    written = plot_capacity_map(rows, out, spec.name)
    curve = plot_capacity_vs_duration(rows, out, spec.name, spec.references)
    return written + ([curve] if curve is not None else [])
