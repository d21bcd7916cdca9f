"""The ``demo``'s command line (:mod:`coop_dynamics.nodes.demo`): its options and their checks, the node
parameters they give (one params file for reference_node, id_node and plant_node), the run's folder and the
process environment. No ROS.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

#: Sim time of the plant's first state, s (the reference starts there).
PLANT_START_TIME = 0.0
IK_TIMEOUT_S = 120.0
RUN_TIMEOUT_S = 900.0
#: s of wall time without a lockstep step after which the run has stopped (id_node refuses to answer)
STUCK_S = 15.0


class DemoError(Exception):
    """Anything that stops the demo; printed as one line."""


def check_args(args: argparse.Namespace) -> None:
    """The numbers of the options; DemoError names a bad one."""
    for name, value in (("--duration", args.duration), ("--dt", args.dt)):
        if not (math.isfinite(value) and value > 0):
            raise DemoError(f"{name} must be > 0, got {value}")
    if not (math.isfinite(args.hold) and args.hold >= 0):
        raise DemoError(f"--hold must be >= 0, got {args.hold}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="demo",
        description="The paper's two-arm example in closed loop (plant + reference + id_node + recorder): "
        "prints the tracking error, both distributions' energy and load capacity.",
    )
    p.add_argument("--out", default="demo_output", help="output folder (default demo_output/)")
    p.add_argument(
        "--distribution",
        choices=("zero_internal", "optimal"),
        default="zero_internal",
        help="id_node's force distribution (default zero_internal)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=1.0,
        help="duration of the point-to-point move, s (default 1.0; then --hold s at rest)",
    )
    p.add_argument("--hold", type=float, default=0.5, help="rest at the goal after the move, s (default 0.5)")
    p.add_argument("--dt", type=float, default=1e-3, help="plant step, s (default 0.001)")
    p.add_argument(
        "--max-torque-ratio",
        type=float,
        default=None,
        metavar="R",
        help="id_node's max_torque_ratio (default: the node's, 2 x stall): a fast move asks more of the "
        "paper's 0.55 N m motors; the simulated plant carries out any torque",
    )
    p.add_argument("--config", help="system YAML (default: the installed config/paper.yaml)")
    p.add_argument(
        "--robot-description",
        metavar="URDF",
        help="URDF file of the arms given as urdf: {source: robot_description} in the config: published "
        "latched on /robot_description, as robot_state_publisher would, for every node",
    )
    p.add_argument("--no-record", action="store_true", help="do not write the bag")
    p.add_argument("--no-figures", action="store_true", help="do not draw the figures")
    p.add_argument(
        "--isolated",
        action="store_true",
        help="no discovery outside this process (ROS_AUTOMATIC_DISCOVERY_RANGE=OFF): safe beside other "
        "ROS 2 processes on the same domain, but nothing outside can watch",
    )
    return p


def prepare_environment(isolated: bool) -> None:
    """Discovery on this machine (``--isolated``: in this process only); a ROS log folder without a HOME."""
    if isolated:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if not os.environ.get("ROS_LOG_DIR") and not os.environ.get("HOME"):
        os.environ["ROS_LOG_DIR"] = tempfile.mkdtemp(prefix="coop_dynamics_demo_log_")


def new_run_dir(out: Path) -> Path:
    """``out/run_<stamp>`` (``_<n>`` added while taken)."""
    stamp = time.strftime("%Y%m%d_%H%M%S")
    for n in range(100):
        candidate = out / (f"run_{stamp}" if n == 0 else f"run_{stamp}_{n}")
        if not candidate.exists():
            return candidate
    raise DemoError(f"{out}: too many runs named run_{stamp}*")


def write_params_file(folder: Path, args: argparse.Namespace, config: str) -> Path:
    """``folder/demo_params.yaml``: the parameters of reference_node, id_node and plant_node the options give."""
    import yaml

    total = args.duration + args.hold
    params = {
        # every node but the plant on the plant's /clock (issue 24 item 8), as coop_team does: its states are stamped
        # in sim time (a wall-time id_node names the mismatch); the plant's own clock paces it (wall time)
        "reference_node": {
            "ros__parameters": {
                "config": config,
                "mode": "point_to_point",
                "move_duration": float(args.duration),
                "hold": float(args.hold),
                "use_sim_time": True,
            }
        },
        "id_node": {
            "ros__parameters": {
                "config": config,
                "distribution": args.distribution,
                "use_sim_time": True,
                "joint_state_qos": "reliable",  # lockstep: a state lost on a best-effort reader would stop the run
                **({} if args.max_torque_ratio is None else {"max_torque_ratio": float(args.max_torque_ratio)}),
            }
        },
        "plant_node": {
            "ros__parameters": {
                "config": config,
                "lockstep": True,
                "dt": float(args.dt),
                "start_time": PLANT_START_TIME,
                "duration": float(round(total / args.dt) * args.dt),
            }
        },
    }
    path = folder / "demo_params.yaml"
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    return path
