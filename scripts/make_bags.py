#!/usr/bin/env python3
"""Regenerate the committed reference bags in ``bags/``.

    .venv/bin/python scripts/make_bags.py            # both bags
    .venv/bin/python scripts/make_bags.py --only paper_forward

* ``bags/paper_forward/``: the paper's forward simulation (2 s, 1 ms, the constant torques of
  Table 1), written straight from :func:`coop_dynamics.dynamics.simulation.simulate` as the plant would
  publish it: ``/<arm>/joint_states`` (position, velocity, effort = applied torque),
  ``/<arm>/effort_commands`` (the applied torques), ``/object/state`` and ``/clock``; sim time
  starts at 1.0 s.
* ``bags/closed_loop/``: the demo's closed-loop run (plant in lockstep + reference + id_node,
  zero_internal) recorded by the recorder, copied from the demo's output with its summary.

Both are rosbag2 MCAP bags (zstd chunks) written by :class:`coop_dynamics.io.bag_writer.BagWriter`.
Needs the ROS wheels (rclpy serialisation): run ``scripts/setup.sh`` first.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

START_TIME = 1.0  # s of sim time at the first sample (0 would read as "unstamped")


def write_forward_bag(out: Path, duration: float = 2.0, dt: float = 1e-3) -> dict:
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    from coop_dynamics.control.controller import object_state
    from coop_dynamics.dynamics.closed_chain import chain_terms
    from coop_dynamics.dynamics.simulation import simulate
    from coop_dynamics.io.bag_writer import BagWriter
    from coop_dynamics.model.config import load_system
    from coop_dynamics.model.rotations import matrix_to_quaternion
    from msg_adapters import effort_command_msg, joint_state_msg, odometry_msg, to_time_msg

    system = load_system(ROOT / "config" / "paper.yaml")
    traj = simulate(system, None, duration, dt)
    obj = object_state(system, chain_terms(system, traj.q, traj.dq))
    quat = matrix_to_quaternion(obj.rotation)
    if out.exists():
        shutil.rmtree(out)
    meta = {
        "source": "scripts/make_bags.py write_forward_bag",
        "config": "config/paper.yaml",
        "duration_s": str(duration),
        "dt_s": str(dt),
        "start_time_s": str(START_TIME),
    }
    with BagWriter(out, custom_data=meta) as bag:
        for arm in system.arms:
            bag.add_topic(f"/{arm.name}/joint_states", "sensor_msgs/msg/JointState")
            bag.add_topic(f"/{arm.name}/effort_commands", "std_msgs/msg/Float64MultiArray")
        bag.add_topic("/object/state", "nav_msgs/msg/Odometry")
        bag.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        for k, t in enumerate(traj.t):
            stamp = START_TIME + float(t)
            ns = int(round(stamp * 1e9))
            clock = Clock()
            clock.clock = to_time_msg(stamp)
            bag.write("/clock", serialize_message(clock), ns)
            for arm, sl in zip(system.arms, system.arm_slices):
                js = joint_state_msg(arm.joint_names, traj.q[k, sl], traj.dq[k, sl], traj.tau[k, sl], stamp)
                bag.write(f"/{arm.name}/joint_states", serialize_message(js), ns)
                bag.write(f"/{arm.name}/effort_commands", serialize_message(effort_command_msg(traj.tau[k, sl])), ns)
            odo = odometry_msg(obj.position[k], quat[k], obj.velocity[k, :3], obj.velocity[k, 3:], stamp=stamp)
            bag.write("/object/state", serialize_message(odo), ns)
    return {"bag": str(out), "samples": len(traj.t)}


def copy_closed_loop_bag(out: Path) -> dict:
    from coop_dynamics.nodes import demo

    with tempfile.TemporaryDirectory() as tmp:
        code = demo.main(
            ["--out", tmp, "--no-figures"] if "--no-figures" in demo.build_parser().format_help() else ["--out", tmp]
        )
        if code != 0:
            raise SystemExit(f"demo failed with exit code {code}")
        runs = sorted(Path(tmp).glob("run_*"))
        run = runs[-1] if runs else Path(tmp)
        bag = run / "bag"
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        # rosbag2 names the file after the folder: rename on the way
        for f in bag.iterdir():
            name = f.name.replace("bag_0.mcap", f"{out.name}_0.mcap")
            target = out / name
            if f.name == "metadata.yaml":
                text = f.read_text().replace("bag_0.mcap", f"{out.name}_0.mcap")
                target.write_text(text)
            else:
                shutil.copy2(f, target)
        summary = run / "summary.json"
        if summary.exists():
            shutil.copy2(summary, out / "summary.json")
    return {"bag": str(out)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    ap.add_argument("--only", choices=("paper_forward", "closed_loop"))
    ap.add_argument("--out", default=str(ROOT / "bags"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.only in (None, "paper_forward"):
        print(json.dumps(write_forward_bag(out / "paper_forward")))
    if args.only in (None, "closed_loop"):
        print(json.dumps(copy_closed_loop_bag(out / "closed_loop")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
