"""``coop_team``: reference, id_node, plant and recorder as separate processes, recorder first.

Here (no ``ros2 launch`` on PyPI) this is the one command that starts the whole team the way the
launch file ``launch/coop_team.launch.py`` does on a ROS install, and stops it on Ctrl-C::

    coop_team [--config config/paper.yaml] [--output recordings/run_x] [--duration 2.0] [--no-record]
              [--distribution optimal] [--robot-description robot.urdf] [-- extra id_node ROS arguments]

Start order and why: the recorder first (it subscribes as publishers appear), then the
reference (latched), id_node, and last the plant in lockstep with ``wait_for_subscribers`` = 2
(controller + recorder), so state 0 goes out only once both listen: nothing is missed at the
start (id_node holds the initial pose until the reference's IK is done, then follows it). Ctrl-C (SIGINT) or SIGTERM stops them in the reverse order, the recorder last so it takes
everything published; each gets SIGINT, then SIGTERM after 5 s and SIGKILL after 10 s. With
``--duration`` the plant exits on its own after that much sim time and the rest follow.
Exit code: 0 when every node exited 0, else 1 (which one is printed).
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

#: seconds a node gets after SIGINT, then after SIGTERM, before the next signal
STOP_GRACE = (5.0, 5.0)


def executable(name: str) -> str:
    """The node executable: next to this interpreter's install prefix (lib/coop_dynamics) or on PATH."""
    for prefix in [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]:
        path = Path(prefix) / "lib" / "coop_dynamics" / name
        if path.is_file() and os.access(path, os.X_OK):
            return str(path)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"{name}: not found in AMENT_PREFIX_PATH/lib/coop_dynamics or on PATH "
                                "(source the workspace's setup, e.g. scripts/env.sh)")
    return found


def team_commands(config: str | None, output: str | None, duration: float, record: bool,
                  distribution: str, id_args: Sequence[str] = ()) -> list[tuple[str, list[str]]]:
    """(name, argv) of each node, in start order."""
    cfg = ["-p", f"config:={config}"] if config else []
    out: list[tuple[str, list[str]]] = []
    if record:
        out.append(("recorder_node", [executable("recorder_node"), "--ros-args", *cfg]
                    + (["-p", f"output:={output}"] if output else [])))
    out.append(("reference_node", [executable("reference_node"), "--ros-args", *cfg]))
    # on the plant's clock (/clock): its states are stamped in sim time (a wall-time id_node names the mismatch)
    out.append(("id_node", [executable("id_node"), "--ros-args", *cfg, "-p", f"distribution:={distribution}",
                            "-p", "use_sim_time:=true", *id_args]))
    out.append(("plant_node", [executable("plant_node"), "--ros-args", *cfg, "-p", "lockstep:=true",
                               "-p", f"wait_for_subscribers:={2 if record else 1}",
                               "-p", f"duration:={float(duration)}"]))
    return out


def stop(procs: list[tuple[str, subprocess.Popen]]) -> None:
    """SIGINT each running node in reverse start order (then SIGTERM, SIGKILL), and wait for it."""
    for name, proc in reversed(procs):
        for sig, grace in ((signal.SIGINT, STOP_GRACE[0]), (signal.SIGTERM, STOP_GRACE[1]), (signal.SIGKILL, 5.0)):
            if proc.poll() is not None:
                break
            proc.send_signal(sig)
            try:
                proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                print(f"coop_team: {name} did not stop on {signal.Signals(sig).name}", file=sys.stderr, flush=True)


class RobotDescription:
    """The URDF text latched on ``/robot_description`` from this launcher's own process, as robot_state_publisher
    would publish it, for a config whose arms say ``urdf: {source: robot_description}``: the nodes started after it
    get it when they subscribe (transient local), so this process needs no executor. :meth:`close` ends it."""

    def __init__(self, text: str) -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from coop_dynamics.nodes.robot_description import publish_robot_description

        self._context = rclpy.Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C stays ours
        self._node = rclpy.create_node("coop_team_robot_description", context=self._context)
        publish_robot_description(self._node, text)

    def close(self) -> None:
        import rclpy

        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def run(commands: list[tuple[str, list[str]]], robot_description: str | None = None) -> int:
    procs: list[tuple[str, subprocess.Popen]] = []
    interrupted = []
    describer = None if robot_description is None else RobotDescription(robot_description)

    def on_signal(signum: int, frame: object) -> None:
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for name, argv in commands:
            # each node in its own process group: a Ctrl-C at the terminal reaches this launcher,
            # which stops the nodes in order (instead of all at once)
            procs.append((name, subprocess.Popen(argv, start_new_session=True)))
            print(f"coop_team: started {name} (pid {procs[-1][1].pid})", flush=True)
        plant = procs[-1][1]
        while not interrupted and plant.poll() is None and all(p.poll() is None for _, p in procs):
            time.sleep(0.1)  # waiting on processes, not on a ROS event
        dead = [(n, p.returncode) for n, p in procs if p.poll() is not None]
        if dead and not interrupted:
            print("coop_team: " + ", ".join(f"{n} exited {c}" for n, c in dead) + "; stopping the others",
                  flush=True)
    finally:
        stop(procs)
        if describer is not None:
            describer.close()
        for s, handler in old.items():
            signal.signal(s, handler)
    failed = [(n, p.returncode) for n, p in procs if p.returncode not in (0, -signal.SIGINT)]
    for name, code in failed:
        print(f"coop_team: {name} exited with {code}", file=sys.stderr, flush=True)
    return 1 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="coop_team", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", help="system YAML (default: the installed config/paper.yaml)")
    parser.add_argument("--output", help="bag folder (default: recordings/run_<stamp>)")
    parser.add_argument("--duration", type=float, default=0.0, help="sim s after which the plant stops (0: until Ctrl-C)")
    parser.add_argument("--distribution", default="zero_internal", help="id_node's distribution")
    parser.add_argument("--no-record", action="store_true", help="no recorder")
    parser.add_argument("--robot-description", metavar="URDF",
                        help="URDF file of the arms given as urdf: {source: robot_description} in the config, "
                             "published latched on /robot_description from this process for the nodes")
    parser.add_argument("id_args", nargs="*", help="more id_node ROS arguments, after --")
    args = parser.parse_args(argv)
    from coop_dynamics.errors import ConfigError

    try:
        commands = team_commands(args.config, args.output, args.duration, not args.no_record, args.distribution,
                                 args.id_args)
        text = None
        if args.robot_description is not None:
            from coop_dynamics.model.urdf_entry import robot_description_file

            text = robot_description_file(args.robot_description)
    except (FileNotFoundError, ConfigError) as exc:
        print(f"coop_team: error: {exc}", file=sys.stderr)
        return 2
    return run(commands, text)


if __name__ == "__main__":
    sys.exit(main())
