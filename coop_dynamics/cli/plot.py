"""``coop-dynamics plot``: paper-style figures of a recording (a trajectory CSV or an MCAP bag)."""

from __future__ import annotations

import argparse

from coop_dynamics.cli.config_args import load_config
from coop_dynamics.io.figure_arrays import figure_data
from coop_dynamics.io.figures import save_figures
from coop_dynamics.io.recorded_trajectory import load_recording

__all__ = ["plot_main"]


def plot_main(args: argparse.Namespace) -> int:
    """``coop-dynamics plot SOURCE --out DIR [--config FILE]``: write the figures, print their paths.

    Returns 0. Raises CoopDynamicsError subclasses (TrajectoryError, ConfigError,
    RecordingError) for bad input; the CLI prints them as one line and exits 2.
    """
    system = load_config(args)
    rec = load_recording(args.source, system)
    weights = getattr(args, "weights", None)
    if isinstance(weights, str):
        weights = [float(x) for x in weights.split(",") if x.strip()]
    data = figure_data(
        system,
        rec.trajectory,
        forward_torques=rec.commands,
        weights=weights,
        title=f"{system.name} ({rec.source.name})",
    )
    paths = save_figures(data, args.out)
    for md in data.methods.values():
        cap = md.capacity
        if cap is None:
            print(f"{md.method}: {md.error}")
        elif cap.feasible:
            where = (
                f", {cap.limiting_joint} saturates first at t = {cap.limiting_time_s:.4f} s"
                if cap.limiting_joint
                else ""
            )
            print(f"{md.method}: energy {md.energy:.6g}, capacity {cap.capacity_kg:.4f} kg{where}")
        else:
            print(f"{md.method}: energy {md.energy:.6g}, capacity infeasible: {cap.reason}")
    print(f"wrote {len(paths)} figures from {len(rec.trajectory)} samples:")
    for p in paths:
        print(p)
    return 0
