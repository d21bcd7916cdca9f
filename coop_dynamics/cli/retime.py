"""``coop-dynamics retime`` and ``duration-curve``: the fastest timing of a path for a payload.

    coop-dynamics retime --trajectory run.csv --payload-mass 20 --method optimal --grid 100 --dt 0.001 \
                         --out timed.csv [--json]
    coop-dynamics retime --path poses.csv --payload-mass 3 ...          # an object path, through the IK
    coop-dynamics duration-curve --path poses.csv --masses 5,10,20 --methods zero_internal,optimal \
                         [--out curve.png] [--json]

The time-optimal timing is :func:`coop_dynamics.load.time_optimal.time_optimal_timing`; the
written CSV is the timed trajectory (``t, q.*, dq.*, ddq.*`` every ``--dt`` and at the end), whose
DLCC (the closed form of ``capacity``) is computed and checked to be >= the payload. A payload
that cannot be carried along the path however slowly is a named answer, exit 2.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from coop_dynamics.cli.config_args import config_options, load_config, parse_weights
from coop_dynamics.errors import CoopDynamicsError

#: ``--ends``: the path speed at s = 0 and 1
ENDS = {"rest": (0.0, 0.0), "input": ("input", "input"), "free-end": ("input", None)}


class Infeasible(CoopDynamicsError):
    """The payload cannot be carried along the path (a named answer, exit 2)."""


def _path(args: argparse.Namespace, system):
    """(JointPath, the source's own timing or None) of ``--trajectory`` / ``--path``."""
    from coop_dynamics.load.joint_path import path_from_object_path, path_from_trajectory, pose_waypoint_path

    if args.trajectory:
        from coop_dynamics.io.csvio import read_trajectory
        from coop_dynamics.model.kinematics import check_loop_closure

        traj = read_trajectory(args.trajectory, system.joint_names)
        check_loop_closure(system, traj.q, args.loop_tolerance)
        return path_from_trajectory(traj.t, traj.q, traj.dq, traj.ddq, system.joint_names), traj
    from coop_dynamics.io.csvio import read_object_path
    from coop_dynamics.model.kinematics import object_pose
    from coop_dynamics.model.rotations import rotation_exp

    kind, data = read_object_path(args.path)
    if kind == "poses":  # the ik command's t,x,y,z,qx,qy,qz,qw: its geometry (its timing is what is replaced)
        _, positions, rotations = data
        step = np.linalg.norm(np.diff(positions, axis=0), axis=1) + np.linalg.norm(
            np.diff(rotations, axis=0), axis=(1, 2)
        )
        keep = np.concatenate([[True], step > 1e-12])  # a pose held for a while is one waypoint
        pose = pose_waypoint_path(positions[keep], rotations[keep])
    else:
        p0, r0 = object_pose(system, np.asarray(system.initial_positions, dtype=float))
        pose = pose_waypoint_path(p0 + data[:, :3], rotation_exp(data[:, 3:]) @ r0)
    if not 2 <= args.ik_samples <= 100_000:
        raise ValueError(f"--ik-samples must be from 2 to 100000, got {args.ik_samples}")
    return path_from_object_path(system, pose, args.ik_samples), None


def _weights(args: argparse.Namespace, system):
    return parse_weights(args.weights, system)


def _ends(args: argparse.Namespace, source) -> tuple[Any, Any]:
    if args.ends != "rest" and source is None:
        raise ValueError(f"--ends {args.ends}: only a --trajectory has end speeds of its own")
    return ENDS[args.ends]


def cmd_retime(args: argparse.Namespace) -> int:
    """``retime``: the fastest timing, its report, the timed CSV (the module docstring)."""
    from coop_dynamics.io.csvio import write_trajectory
    from coop_dynamics.load.time_optimal import time_optimal_timing, timing_report

    system = load_config(args)
    path, source = _path(args, system)
    weights = _weights(args, system)
    start, end = _ends(args, source)
    split = None if args.split == "equal" else args.split
    res = time_optimal_timing(
        system,
        path,
        args.payload_mass,
        args.payload,
        args.method,
        weights,
        args.grid,
        args.dt,
        not args.constant_limits,
        start,
        end,
        split,
        args.force_bound,
        args.moment_bound,
    )
    report = timing_report(
        system, res, weights, split, args.force_bound, args.moment_bound, check_capacity=not args.constant_limits
    )
    report.update(dt_s=args.dt, out=args.out)
    if not res.feasible:
        if args.json:
            print(json.dumps(report, sort_keys=True))
        raise Infeasible(f"infeasible: {res.reason}")
    traj = res.trajectory
    assert traj is not None
    cap = report.get("capacity_kg")
    if "capacity_ok" in report and not report["capacity_ok"]:
        raise CoopDynamicsError(
            f"the timed trajectory's DLCC {cap} kg is below the payload "
            f"{args.payload_mass:g} kg ({res.reason or 'a finer --grid helps'}); nothing was written"
        )
    if args.out:
        write_trajectory(args.out, traj)
    if args.json:
        print(json.dumps(report, sort_keys=True))
        return 0
    print(
        f"minimal duration ({args.method}, {args.payload_mass:g} kg {res.payload}): {res.duration_s:.6f} s "
        f"on {args.grid} grid intervals"
    )
    for sg in res.segments:
        print(
            f"  s {sg.s_from:.3f}-{sg.s_to:.3f}  t {sg.t_from:.4f}-{sg.t_to:.4f} s  {sg.phase:12s} "
            f"{sg.joint} ({sg.bound})"
        )
    if cap is not None:
        print(f"DLCC of the timed trajectory: {cap:.6g} kg >= {args.payload_mass:g} kg")
    if args.out:
        print(f"wrote {args.out}: {len(traj.t)} rows, t = 0..{traj.t[-1]:.6g} s")
    return 0


def cmd_duration_curve(args: argparse.Namespace) -> int:
    """``duration-curve``: minimal duration per payload and method beside uniform scaling, figure and JSON."""
    from coop_dynamics.load.duration_curve import payload_duration_curve, plot_duration_curve

    system = load_config(args)
    path, source = _path(args, system)
    weights = _weights(args, system)
    start, end = _ends(args, source)
    try:
        masses = [float(x) for x in args.masses.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--masses: expected comma-separated numbers, got {args.masses!r}") from None
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        if m not in ("zero_internal", "optimal", "zero_internal_inertial", "best", "bounded"):
            raise ValueError(f"--methods: unknown method {m!r}")
    if not masses or any(not (np.isfinite(m) and m >= 0) for m in masses):
        raise ValueError(f"--masses: expected finite numbers >= 0, got {args.masses!r}")
    points = payload_duration_curve(
        system,
        path,
        masses,
        methods,
        source,
        args.payload,
        weights,
        args.grid,
        args.dt,
        start,
        end,
        args.force_bound,
        args.moment_bound,
    )
    if args.out:
        plot_duration_curve(points, args.out)
    if args.json:
        print(json.dumps({"points": [p.to_dict() for p in points], "grid": args.grid, "out": args.out}, sort_keys=True))
        return 0
    print(f"{'payload (kg)':>12s} {'method':>14s} {'time-optimal (s)':>17s} {'uniform (s)':>12s} {'ratio':>6s}")
    for p in points:
        print(f"{p.mass_kg:12g} {p.method:>14s} {p.time_optimal_s:17.4f} {p.uniform_s:12.4f} {p.ratio:6.3f}")
    if args.out:
        print(f"wrote {args.out}")
    return 0


def _common(sp: argparse.ArgumentParser) -> None:
    config_options(sp)
    src = sp.add_mutually_exclusive_group(required=True)
    src.add_argument("--trajectory", help="CSV t,q.*,dq.*,ddq.*: its joint path is retimed")
    src.add_argument(
        "--path",
        help="CSV of the object's path through the closed-chain IK: poses t,x,y,z,qx,qy,qz,qw (as the ik command "
        "reads; their timing is replaced) or waypoints dx,dy,dz,rx,ry,rz from the initial pose (m, rad)",
    )
    sp.add_argument("--payload", choices=("object", "point"), default=None)
    sp.add_argument("--weights", help="joint weights for optimal, comma-separated (one per joint)")
    sp.add_argument("--force-bound", type=float, default=None, help="bounded/best: largest internal force, N")
    sp.add_argument("--moment-bound", type=float, default=None, help="bounded/best: largest internal moment, N m")
    sp.add_argument("--grid", type=int, default=100, help="grid intervals along the path (default 100)")
    sp.add_argument("--dt", type=float, default=0.001, help="output step, s (default 0.001)")
    sp.add_argument(
        "--ends",
        choices=tuple(ENDS),
        default="rest",
        help="path speed at the ends: rest (default), input (the trajectory's own), free-end "
        "(start as the input, end free)",
    )
    sp.add_argument("--ik-samples", type=int, default=2001, help="--path: IK samples along the path (default 2001)")
    sp.add_argument("--loop-tolerance", type=float, default=1e-6, help="accepted loop-closure error (m/rad)")
    sp.add_argument("--quiet", action="store_true", help="(accepted for symmetry; nothing is shown)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")


def add_retime_subcommands(sub) -> None:
    """``retime`` and ``duration-curve`` on the ``coop-dynamics`` parser."""
    methods = ("zero_internal", "optimal", "zero_internal_inertial", "best", "bounded")
    sp = sub.add_parser("retime", help="the fastest timing of a path for a payload (time-optimal, every distribution)")
    _common(sp)
    sp.add_argument("--payload-mass", type=float, required=True, help="payload, kg")
    sp.add_argument("--method", choices=methods, default="zero_internal")
    sp.add_argument(
        "--split",
        choices=("equal", "pseudo_inverse"),
        default="equal",
        help="zero_internal's right inverse of W (default equal, eq. 8)",
    )
    sp.add_argument(
        "--constant-limits",
        action="store_true",
        help="torque limits +-tau_s without the envelope's speed term and no speed limits",
    )
    sp.add_argument("--out", help="the timed trajectory CSV")
    sp.set_defaults(func=cmd_retime)
    sp = sub.add_parser("duration-curve", help="minimal duration against payload, time-optimal and uniform scaling")
    _common(sp)
    sp.add_argument("--masses", required=True, help="payloads, kg, comma-separated")
    sp.add_argument(
        "--methods", default="zero_internal,optimal", help="comma-separated (default zero_internal,optimal)"
    )
    sp.add_argument("--out", help="PNG of the curve")
    sp.set_defaults(func=cmd_duration_curve)
