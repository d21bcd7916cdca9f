"""The ``coop-dynamics`` command line (also ``python -m coop_dynamics``).

    coop-dynamics simulate --config config/paper.yaml --duration 2.0 --dt 0.001 --out run.csv
    coop-dynamics ik       --config config/two_pandas.yaml --to 0.05,0,0.02,0,0,0.1 --duration 2 --out traj.csv
    coop-dynamics inverse  --config config/paper.yaml --trajectory run.csv --method zero_internal|optimal \
                           [--weights w1,w2,...] --out torques.csv
    coop-dynamics capacity --config config/paper.yaml --trajectory run.csv --method zero_internal|optimal \
                           [--weights ...] [--payload object|point] [--json]
    coop-dynamics paper    [--out DIR]      # the paper's example end to end, our numbers beside the paper's
    coop-dynamics plot     run.mcap|run.csv --out figures/
    coop-dynamics bag info|recover ...

Errors in the input (config, CSV, bag, arguments), a non-finite result (nothing is written) and
a write error (naming the file; no partial file is left) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from coop_dynamics.cli.config_args import (  # noqa: F401 (MAX_WEIGHT_RATIO: re-exported)
    MAX_WEIGHT_RATIO,
    config_options,
    load_config,
)
from coop_dynamics.cli.config_args import parse_weights as _parse_weights
from coop_dynamics.errors import CoopDynamicsError, NonFiniteError
from coop_dynamics.io.progress import Progress
from coop_dynamics.load.distribution import SPLITS
from coop_dynamics.load.report import capacity_report
from coop_dynamics.model.system import System

#: most RK4 steps one ``simulate`` runs (output rows x substeps): about a minute of the compiled kernel
MAX_SIMULATION_STEPS = 2_000_000
#: most RK4 steps per output step
MAX_SUBSTEPS = 1000


def _require_finite(what: str, *values: float | np.ndarray) -> None:
    """Refuse a result that is inf or NaN (nothing is written from it)."""
    for v in values:
        if not np.all(np.isfinite(v)):
            raise NonFiniteError(
                f"{what} is not finite: an input (velocity, acceleration, weight, ...) is beyond "
                "the range the arithmetic carries; nothing was written"
            )


def _simulation_steps(duration: float, dt: float, substeps: int) -> int:
    """Output rows of ``simulate --duration --dt``, after checking every bound (named errors)."""
    from coop_dynamics.io.csvio import MAX_CSV_ROWS

    if not (np.isfinite(duration) and duration >= 0):
        raise ValueError(f"--duration must be a finite number >= 0 s, got {duration:g}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"--dt must be a finite number > 0 s, got {dt:g}")
    if not 1 <= substeps <= MAX_SUBSTEPS:
        raise ValueError(f"--substeps must be an integer from 1 to {MAX_SUBSTEPS}, got {substeps}")
    rows = int(np.floor(duration / dt * (1 + 1e-12))) + 1
    if rows > MAX_CSV_ROWS:
        raise ValueError(
            f"--duration {duration:g} s at --dt {dt:g} s gives {rows} rows; at most {MAX_CSV_ROWS} "
            "are written (a larger --dt, or a shorter run)"
        )
    if rows * substeps > MAX_SIMULATION_STEPS:
        raise ValueError(
            f"{rows} rows x {substeps} substeps = {rows * substeps} RK4 steps; at most {MAX_SIMULATION_STEPS} are run"
        )
    return rows


def _split(args: argparse.Namespace) -> str | None:
    """``--split``: None for the default (eq. 8), else the zero-internal split; only zero_internal has one."""
    if args.split == "equal":
        return None
    if args.method != "zero_internal":
        raise ValueError(f"--split {args.split}: only --method zero_internal depends on the split")
    return args.split


def _trajectory_inputs(args: argparse.Namespace) -> tuple[System, Any, Any, str | None]:
    """What ``inverse`` and ``capacity`` read: the system, the joint trajectory (its loop checked),
    the weights and the zero-internal split."""
    from coop_dynamics.io.csvio import read_trajectory
    from coop_dynamics.model.kinematics import check_loop_closure

    system = load_config(args)
    traj = read_trajectory(args.trajectory, system.joint_names)
    check_loop_closure(system, traj.q, args.loop_tolerance)
    return system, traj, _parse_weights(args.weights, system), _split(args)


def cmd_simulate(args: argparse.Namespace) -> int:
    from coop_dynamics.dynamics.simulation import simulate
    from coop_dynamics.io.csvio import read_torques, write_trajectory

    _simulation_steps(args.duration, args.dt, args.substeps)
    system = load_config(args)
    torques = None
    if args.torques:
        _, torques = read_torques(args.torques, system.joint_names)
    traj = simulate(
        system, torques, args.duration, args.dt, substeps=args.substeps, progress=Progress("simulate", not args.quiet)
    )
    from coop_dynamics.model.kinematics import loop_closure_error

    closure = loop_closure_error(system, traj.q)
    _require_finite("the simulated trajectory", traj.q, traj.dq, traj.ddq, closure)
    write_trajectory(args.out, traj)
    print(f"wrote {args.out}: {len(traj)} rows, t = 0..{traj.t[-1]:g} s, loop-closure error {closure:.2e}")
    return 0


def cmd_inverse(args: argparse.Namespace) -> int:
    from coop_dynamics.io.csvio import write_torques
    from coop_dynamics.load.distribution import energy_cost
    from coop_dynamics.load.inverse import inverse_dynamics

    system, traj, weights, split = _trajectory_inputs(args)
    res = inverse_dynamics(
        system,
        traj.q,
        traj.dq,
        traj.ddq,
        args.method,
        weights,
        internal_force_bound=args.force_bound,
        internal_moment_bound=args.moment_bound,
        split=split,
    )
    with np.errstate(over="ignore", invalid="ignore"):
        energy = energy_cost(res.tau, traj.t, weights)
        wrench = float(np.max(np.abs(res.internal_wrench)))
    _require_finite(
        f"inverse dynamics ({args.method}): the torques, their energy or the internal wrench", res.tau, energy, wrench
    )
    write_torques(args.out, traj.t, res.tau, system.joint_names)
    print(
        f"wrote {args.out}: {args.method}{', split = ' + split if split else ''}, energy (integral of 1/2 tau^T Q tau) = "
        f"{energy:.6g}, max |internal wrench| = {wrench:.3g}"
    )
    return 0


def cmd_capacity(args: argparse.Namespace) -> int:
    system, traj, weights, split = _trajectory_inputs(args)
    report = capacity_report(
        system, traj, args.method, weights, args.payload, args.force_bound, args.moment_bound, split=split
    )
    if args.json:
        print(json.dumps(report, sort_keys=True))
    elif report["feasible"]:
        where = (
            f"; {report['limiting_joint']} reaches its {report['limiting_bound']} torque at "
            f"t = {report['limiting_time_s']:.4f} s"
            if report["limiting_joint"]
            else ""
        )
        how = f"{args.method}, split = {split}" if split else args.method
        print(f"capacity ({how}, payload = {report['payload']}): {report['capacity_kg']:.4f} kg{where}")
    else:
        print(f"capacity ({args.method}): no feasible payload: {report['reason']}")
    return 0


def cmd_weights(args: argparse.Namespace) -> int:
    from coop_dynamics.io.csvio import read_trajectory
    from coop_dynamics.load.weights import optimise_weights
    from coop_dynamics.model.kinematics import check_loop_closure

    system = load_config(args)
    traj = read_trajectory(args.trajectory, system.joint_names)
    check_loop_closure(system, traj.q, args.loop_tolerance)
    res = optimise_weights(system, traj.t, traj.q, traj.dq, traj.ddq, args.payload)
    report: dict[str, Any] = {
        "weights": dict(zip(system.joint_names, res.weights.tolist())),
        "capacity_kg": res.capacity.capacity_kg,
        "baseline_capacity_kg": res.baseline.capacity_kg,
        "gain_kg": res.gain_kg,
        "limiting_joint": res.capacity.limiting_joint,
        "evaluations": res.evaluations,
    }
    if args.json:
        print(json.dumps(report, sort_keys=True))
    else:
        print("weights: " + ", ".join(f"{k} {v:.4g}" for k, v in report["weights"].items()))
        print(
            f"optimal capacity {res.baseline.capacity_kg:.4f} kg with equal weights -> {res.capacity.capacity_kg:.4f} kg "
            f"(+{res.gain_kg:.4f} kg); now {res.capacity.limiting_joint} limits"
        )
        print("--weights " + ",".join(f"{w:.6g}" for w in res.weights))
    return 0


def cmd_capacity_curve(args: argparse.Namespace) -> int:
    from coop_dynamics.io.csvio import read_trajectory
    from coop_dynamics.load.capacity import load_capacity
    from coop_dynamics.load.capacity_curve import capacity_curve, plot_capacity_curve
    from coop_dynamics.model.kinematics import check_loop_closure

    system = load_config(args)
    traj = read_trajectory(args.trajectory, system.joint_names)
    check_loop_closure(system, traj.q, args.loop_tolerance)
    try:
        bounds = [float(x) for x in args.force_bounds.split(",") if x.strip()] + [float("inf")]
    except ValueError:
        raise ValueError(f"--force-bounds: expected comma-separated numbers, got {args.force_bounds!r}") from None
    curve = capacity_curve(system, traj.t, traj.q, traj.dq, traj.ddq, bounds, args.moment_per_force, args.payload)
    named = {}
    for method in ("zero_internal", "optimal"):
        res = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, method, None, args.payload)
        if res.feasible:
            named[method] = res.capacity_kg
    for f, m, cap in curve:
        print(f"internal force <= {f:g} N, moment <= {m:g} N m: best capacity {cap:.4f} kg")
    print("named methods: " + ", ".join(f"{k} {v:.4f} kg" for k, v in named.items()))
    if args.out:
        plot_capacity_curve(curve, named, args.out)
        print(f"wrote {args.out}")
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    from coop_dynamics.cli.paper import reproduce

    reproduce(Path(args.out) if args.out else None, progress=not args.quiet, config=args.config)
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    try:
        from coop_dynamics.cli.plot import plot_main
    except ImportError as exc:  # pragma: no cover - plotting is optional
        raise CoopDynamicsError(f"plotting is unavailable: {exc}") from None
    return plot_main(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coop-dynamics", description="Closed-chain dynamics of cooperating arms.")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        config_options(sp)
        sp.add_argument("--quiet", action="store_true", help="no progress bar")

    sp = sub.add_parser("simulate", help="forward dynamics under given torques -> joint trajectory CSV")
    common(sp)
    sp.add_argument("--duration", type=float, default=2.0, help="s (default 2.0)")
    sp.add_argument("--dt", type=float, default=0.001, help="output step, s (default 0.001)")
    sp.add_argument("--substeps", type=int, default=1, help="RK4 steps per output step (default 1)")
    sp.add_argument(
        "--torques", help="CSV t,tau.<joint>... held over each step (default: the config's constant torques)"
    )
    sp.add_argument("--out", required=True)
    sp.set_defaults(func=cmd_simulate)

    for name, func, helptext in (
        ("inverse", cmd_inverse, "inverse dynamics of a joint trajectory -> torque CSV"),
        ("capacity", cmd_capacity, "dynamic load carrying capacity of a joint trajectory"),
    ):
        sp = sub.add_parser(name, help=helptext)
        common(sp)
        sp.add_argument("--trajectory", required=True, help="CSV t,q.*,dq.*,ddq.*")
        sp.add_argument(
            "--method",
            choices=("zero_internal", "optimal", "zero_internal_inertial", "bounded")
            + (("best",) if name == "capacity" else ()),
            default="zero_internal",
        )
        sp.add_argument(
            "--force-bound",
            type=float,
            default=None,
            help="bounded/best: largest internal force per component, N (default unbounded)",
        )
        sp.add_argument(
            "--moment-bound",
            type=float,
            default=None,
            help="bounded/best: largest internal moment per component, N m (default unbounded)",
        )
        sp.add_argument(
            "--weights",
            help="joint weights for optimal, comma-separated (one per joint), "
            "or the preset motor: Q = diag(1/stall torque^2)",
        )
        sp.add_argument("--loop-tolerance", type=float, default=1e-6, help="accepted loop-closure error (m/rad)")
        sp.add_argument(
            "--split",
            choices=SPLITS,
            default="equal",
            help="zero_internal's right inverse of W: equal (the paper's eq. 8, default) or "
            "pseudo_inverse (Moore-Penrose, least ||F||)",
        )
        if name == "inverse":
            sp.add_argument("--out", required=True)
        else:
            sp.add_argument("--payload", choices=("object", "point"), default=None)
            sp.add_argument("--json", action="store_true", help="print one JSON object")
        sp.set_defaults(func=func)

    sp = sub.add_parser("weights", help="joint weights that maximise the optimal method's capacity")
    common(sp)
    sp.add_argument("--trajectory", required=True, help="CSV t,q.*,dq.*,ddq.*")
    sp.add_argument("--payload", choices=("object", "point"), default=None)
    sp.add_argument("--loop-tolerance", type=float, default=1e-6)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_weights)

    sp = sub.add_parser("capacity-curve", help="best capacity as a function of the allowed internal wrench")
    common(sp)
    sp.add_argument("--trajectory", required=True, help="CSV t,q.*,dq.*,ddq.*")
    sp.add_argument(
        "--force-bounds",
        default="0,0.25,0.5,1,2,4,8,16",
        help="allowed internal force per component, N, comma-separated (unbounded is added)",
    )
    sp.add_argument(
        "--moment-per-force",
        type=float,
        default=0.2,
        help="moment bound = force bound x this length, m (default 0.2: half the paper's bar)",
    )
    sp.add_argument("--payload", choices=("object", "point"), default=None)
    sp.add_argument("--loop-tolerance", type=float, default=1e-6)
    sp.add_argument("--out", help="PNG of the curve")
    sp.set_defaults(func=cmd_capacity_curve)

    sp = sub.add_parser("paper", help="reproduce the paper's example: forward run, both distributions, capacities")
    common(sp)
    sp.add_argument("--out", help="folder for CSVs and a summary JSON")
    sp.set_defaults(func=cmd_paper)

    sp = sub.add_parser("plot", help="figures like the paper's from a bag or CSV")
    sp.add_argument("source", help="bag folder, .mcap or trajectory .csv")
    sp.add_argument("--out", required=True, help="output folder for PNGs")
    config_options(sp)
    sp.set_defaults(func=cmd_plot)

    try:
        from coop_dynamics.cli.bag import add_bag_subcommands
    except ImportError:  # pragma: no cover - mcap missing: no bag subcommands
        pass
    else:
        add_bag_subcommands(sub)
    from coop_dynamics.cli.ik import add_ik_subcommand
    from coop_dynamics.cli.study import add_study_subcommands

    add_ik_subcommand(sub)  # `ik`: an object move or pose path -> joint trajectory
    add_study_subcommands(sub)  # `study` (Dask optional: imported when it runs)
    from coop_dynamics.cli.retime import add_retime_subcommands

    add_retime_subcommands(sub)  # `retime`, `duration-curve`
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():  # overflow in an extreme input is reported as one named error
            warnings.simplefilter("ignore", RuntimeWarning)
            return int(args.func(args) or 0)
    except (CoopDynamicsError, ValueError, OSError) as exc:  # OSError: unreadable input, unwritable --out
        print(f"coop-dynamics {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
