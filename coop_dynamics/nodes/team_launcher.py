"""``coop_team``: reference, id_node, plant and recorder as separate processes, recorder first.

Here (no ``ros2 launch`` on PyPI) this is the one command that starts the whole team the way the
launch file ``launch/coop_team.launch.py`` does on a ROS install, from the same plan
(:mod:`coop_dynamics.nodes.team_plan`: the same arguments, parameter sources and order), and stops
it on Ctrl-C::

    coop_team [--config config/two_pandas.yaml] [--params-file my.yaml] [--use-sim-time auto|true|false]
              [--robot-description robot.urdf] [--namespace /team1] [--plant true|false]
              [--output recordings/run_x] [--duration 2.0] [--no-record] [--distribution optimal] [--markers]
              [-- extra id_node ROS arguments]

Start order and why: the recorder first (it subscribes as publishers appear), then the
reference (latched), id_node, and last the plant in lockstep with ``wait_for_subscribers`` = 2
(controller + recorder), so state 0 goes out only once both listen: nothing is missed at the
start (id_node holds the initial pose until the reference's IK is done, then follows it). Every
node but the plant runs on the plant's /clock (``use_sim_time`` auto). Ctrl-C (SIGINT) or SIGTERM
stops them in the reverse order, the recorder last so it takes everything published; each gets
SIGINT, then SIGTERM after 5 s and SIGKILL after 10 s. With ``--duration`` the plant exits on its
own after that much sim time and the rest follow. The plan's parameter dicts go to the nodes as
parameter files (``/**:`` keys) in a temporary folder, in the plan's order, as launch_ros does.
Exit code: 0 when every node exited 0, else 1 (which one is printed); 2 for a bad argument.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.nodes.team_plan import ARGUMENTS, TeamPlan, team_plan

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
        raise FileNotFoundError(
            f"{name}: not found in AMENT_PREFIX_PATH/lib/coop_dynamics or on PATH "
            "(source the workspace's setup, e.g. scripts/env.sh)"
        )
    return found


def share_folder() -> Path:
    """The folder of the package's ``config/`` (``<prefix>/share/coop_dynamics``, or the source tree)."""
    from coop_dynamics.model.config import default_config_path

    return default_config_path().parent.parent


def team_commands(plan: TeamPlan, folder: Path, id_args: Sequence[str] = ()) -> list[tuple[str, list[str]]]:
    """(name, argv) of each node of ``plan``, in start order; its parameter dicts written to ``folder`` as files."""
    import yaml

    from coop_dynamics.io.params_file import any_node_file

    out: list[tuple[str, list[str]]] = []
    for spec in plan.nodes:
        argv = [executable(spec.executable), "--ros-args"]
        if spec.namespace:
            argv += ["-r", f"__ns:={spec.namespace}"]
        for k, source in enumerate(spec.parameters):
            if isinstance(source, dict):
                path = folder / f"{spec.executable}_{k}.yaml"
                path.write_text(yaml.safe_dump(any_node_file(source), sort_keys=False))
                source = str(path)
            argv += ["--params-file", source]
        out.append((spec.executable, argv + (list(id_args) if spec.executable == "id_node" else [])))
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
    """The URDF text latched on ``robot_description`` (in ``namespace``) from this launcher's own process, as
    robot_state_publisher would publish it, for a config whose arms say ``urdf: {source: robot_description}``: the
    nodes started after it get it when they subscribe (transient local), so this process needs no executor.
    :meth:`close` ends it."""

    def __init__(self, text: str, namespace: str = "") -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from coop_dynamics.nodes.robot_description import publish_robot_description

        self._context = rclpy.Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C stays ours
        self._node = rclpy.create_node(
            "coop_team_robot_description", namespace=namespace or None, context=self._context
        )
        publish_robot_description(self._node, text, relative=True)

    def close(self) -> None:
        import rclpy

        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def run(commands: list[tuple[str, list[str]]], robot_description: str | None = None, namespace: str = "") -> int:
    procs: list[tuple[str, subprocess.Popen]] = []
    interrupted = []
    describer = None if robot_description is None else RobotDescription(robot_description, namespace)

    def on_signal(signum: int, frame: object) -> None:
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for name, argv in commands:
            # each node in its own process group: a Ctrl-C at the terminal reaches this launcher,
            # which stops the nodes in order (instead of all at once)
            procs.append((name, subprocess.Popen(argv, start_new_session=True)))
            print(f"coop_team: started {name} (pid {procs[-1][1].pid})", flush=True)
        while not interrupted and all(p.poll() is None for _, p in procs):
            time.sleep(0.1)  # waiting on processes, not on a ROS event
        dead = [(n, p.returncode) for n, p in procs if p.poll() is not None]
        if dead and not interrupted:
            print("coop_team: " + ", ".join(f"{n} exited {c}" for n, c in dead) + "; stopping the others", flush=True)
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
    parser = argparse.ArgumentParser(prog="coop_team", description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--config", default="", help=ARGUMENTS["config"][1])
    parser.add_argument("--params-file", default="", help=ARGUMENTS["params_file"][1])
    parser.add_argument("--use-sim-time", default="auto", help=ARGUMENTS["use_sim_time"][1])
    parser.add_argument(
        "--robot-description",
        metavar="URDF",
        default="",
        help="URDF file of the arms given as urdf: {source: robot_description} in the config, "
        "published latched on robot_description from this process for the nodes",
    )
    parser.add_argument("--namespace", default="", help=ARGUMENTS["namespace"][1])
    parser.add_argument("--plant", default="true", help=ARGUMENTS["plant"][1])
    parser.add_argument("--output", default="", help="bag folder (default: recordings/run_<stamp>)")
    parser.add_argument("--duration", default="0.0", help="sim s after which the plant stops (0: until Ctrl-C)")
    parser.add_argument("--distribution", default="", help=ARGUMENTS["distribution"][1])
    parser.add_argument("--no-record", action="store_true", help="no recorder")
    parser.add_argument("--markers", action="store_true", help=ARGUMENTS["markers"][1])
    parser.add_argument("id_args", nargs="*", help="more id_node ROS arguments, after --")
    args = parser.parse_args(argv)
    names = {
        "config": args.config,
        "params_file": args.params_file,
        "use_sim_time": args.use_sim_time,
        "robot_description": args.robot_description,
        "namespace": args.namespace,
        "plant": args.plant,
        "record": not args.no_record,
        "output": args.output,
        "duration": args.duration,
        "distribution": args.distribution,
        "markers": args.markers,
    }
    try:
        plan = team_plan(names, share_folder())
    except (FileNotFoundError, CoopDynamicsError) as exc:
        print(f"coop_team: error: {exc}", file=sys.stderr)
        return 2
    for note in plan.notes:
        print(f"coop_team: {note}", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="coop_team_params_") as folder:
        commands = team_commands(plan, Path(folder), args.id_args)
        return run(commands, plan.robot_description, plan.nodes[0].namespace)


if __name__ == "__main__":
    sys.exit(main())
