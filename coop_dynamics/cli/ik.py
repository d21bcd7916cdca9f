"""``coop-dynamics ik``: the joint trajectory that carries the object along a move or a pose path.

    coop-dynamics ik --config config/two_pandas.yaml --to 0.05,0,0.02,0,0,0.1 --duration 2 --dt 0.001 \\
                     --out traj.csv [--hold 0.5] [--from-pose x,y,z,qx,qy,qz,qw] [--json]
    coop-dynamics ik --config config/paper.yaml --path poses.csv --out traj.csv

``--to dx,dy,dz,rx,ry,rz``: the object's displacement (m) and rotation vector (rad), world frame, from the
config's initial pose (or ``--from-pose``), a quintic move over ``--duration`` s sampled every ``--dt``, then
``--hold`` s at rest (what studies and reference_node use). ``--path``: a CSV ``t, x, y, z, qx, qy, qz, qw`` of
the object's centre C (twists and accelerations by differences). ``--out`` gets ``t, q.*, dq.*, ddq.*``, the
format ``inverse`` and ``capacity`` read. The joints start from the config's initial positions. An unreachable
pose, a singular Jacobian, a joint past its limit or bad input is one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from coop_dynamics.cli.config_args import config_options, load_config
from coop_dynamics.errors import TrajectoryError


def _numbers(text: str, count: int, option: str) -> np.ndarray:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise TrajectoryError(f"{option}: expected {count} comma-separated numbers, got {text!r}") from None
    if len(values) != count or not all(np.isfinite(values)):
        raise TrajectoryError(f"{option}: expected {count} finite comma-separated numbers, got {text!r}")
    return np.array(values)


def object_path_of(args: argparse.Namespace, system):
    """The object path asked for: ``--path`` poses, or the ``--to`` move (``--duration``, ``--dt``, ``--hold``)."""
    from coop_dynamics.dynamics.trajectory import object_move, pose_path
    from coop_dynamics.io.csvio import MAX_CSV_ROWS, read_pose_path
    from coop_dynamics.model.rotations import quaternion_to_matrix

    if (args.path is None) == (args.to is None):
        raise TrajectoryError("give the object's motion as --to dx,dy,dz,rx,ry,rz or as --path poses.csv (one of them)")
    if args.path is not None:
        if args.from_pose is not None:
            raise TrajectoryError("--from-pose is for --to (a --path file gives every pose)")
        return pose_path(*read_pose_path(args.path))
    move = _numbers(args.to, 6, "--to")
    start = None
    if args.from_pose is not None:
        pose = _numbers(args.from_pose, 7, "--from-pose")
        if abs(np.linalg.norm(pose[3:]) - 1.0) > 1e-6:
            raise TrajectoryError(
                f"--from-pose: the quaternion (qx, qy, qz, qw) must have length 1, got {np.linalg.norm(pose[3:]):.6g}"
            )
        start = (pose[:3], quaternion_to_matrix(pose[3:]))
    for name, value, low in (("--duration", args.duration, 0.0), ("--dt", args.dt, 0.0)):
        if not (np.isfinite(value) and value > low):
            raise TrajectoryError(f"{name} must be a finite number > 0 s, got {value:g}")
    rows = int(round((args.duration + args.hold) / args.dt)) + 1 if np.isfinite(args.hold) else -1
    if not 0 < rows <= MAX_CSV_ROWS:
        raise TrajectoryError(
            f"--duration {args.duration:g} s + --hold {args.hold:g} s at --dt {args.dt:g} s gives "
            f"{rows} rows; at most {MAX_CSV_ROWS} are written"
        )
    return object_move(system, move[:3], move[3:], args.duration, args.dt, args.hold, start)


def cmd_ik(args: argparse.Namespace) -> int:
    from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik
    from coop_dynamics.io.csvio import write_trajectory
    from coop_dynamics.model.kinematics import loop_closure_error

    system = load_config(args)
    path = object_path_of(args, system)
    t0 = time.perf_counter()
    traj = closed_chain_ik(system, path, max_condition=args.max_condition)
    elapsed = time.perf_counter() - t0
    loop = float(loop_closure_error(system, traj.q))
    write_trajectory(args.out, traj)
    report = {
        "out": str(args.out),
        "samples": len(traj),
        "duration_s": float(traj.t[-1] - traj.t[0]),
        "loop_error": loop,
        "ik_time_s": elapsed,
        "ik_us_per_sample": 1e6 * elapsed / len(traj),
        "max_joint_speed_rad_s": float(np.max(np.abs(traj.dq))),
        "compiled": _compiled(system),
    }
    if args.json:
        print(json.dumps(report, sort_keys=True))
    else:
        print(
            f"wrote {args.out}: {len(traj)} rows, t = {traj.t[0]:g}..{traj.t[-1]:g} s, loop-closure error "
            f"{loop:.2e}, IK {elapsed * 1e3:.1f} ms ({report['ik_us_per_sample']:.1f} us per sample)"
        )
    return 0


def _compiled(system) -> bool:
    from coop_dynamics.dynamics.backend import backend_for

    return backend_for(system).compiled


def add_ik_subcommand(sub) -> None:
    sp = sub.add_parser("ik", help="closed-chain inverse kinematics of an object move or pose path -> trajectory CSV")
    config_options(sp)
    sp.add_argument(
        "--to",
        metavar="DX,DY,DZ,RX,RY,RZ",
        help="the object's displacement (m) and rotation vector (rad), world frame: a quintic move",
    )
    sp.add_argument(
        "--from-pose",
        metavar="X,Y,Z,QX,QY,QZ,QW",
        help="--to starts here (default: the object's pose at the config's initial joint positions)",
    )
    sp.add_argument("--duration", type=float, default=2.0, help="--to: the move's duration, s (default 2.0)")
    sp.add_argument("--hold", type=float, default=0.0, help="--to: time at rest after the move, s (default 0)")
    sp.add_argument("--dt", type=float, default=0.001, help="--to: sample step, s (default 0.001)")
    sp.add_argument("--path", help="CSV t,x,y,z,qx,qy,qz,qw of the object's centre (instead of --to)")
    sp.add_argument(
        "--max-condition",
        type=float,
        default=1e8,
        help="a Jacobian at least this ill-conditioned is refused (default 1e8)",
    )
    sp.add_argument("--out", required=True, help="trajectory CSV t,q.*,dq.*,ddq.*")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.add_argument("--quiet", action="store_true", help="(no progress bar: the IK is fast)")
    sp.set_defaults(func=cmd_ik)
