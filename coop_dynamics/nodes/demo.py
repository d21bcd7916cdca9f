"""demo: the paper's example end to end, closed loop, in one process.

Runs four nodes on one executor (rclpy's EventsExecutor; ``COOP_DEMO_EXECUTOR=single`` for the
SingleThreadedExecutor):

* ``reference_node`` (point_to_point move of the object, latched ``/object/reference``),
* ``id_node`` (closed-chain inverse dynamics with the chosen ``--distribution``),
* ``plant_node`` in lockstep (the forward model, stepped once per command set),
* a recorder (``coop_dynamics.nodes.bag_recorder.record_to_bag``) writing every system topic
  into a rosbag2 MCAP bag,

for the reference's duration (move + hold), then prints the tracking error of the object
(plant's state vs the reference at the same sim time), the energy ``int 1/2 tau^T tau dt`` and
the dynamic load carrying capacity of both distributions along the closed-loop joint trajectory
(ROS-free core calls), and what it left behind (``--out``/run_<stamp>/: ``bag/``,
``figures/`` (from :mod:`coop_dynamics.io.figures`), ``summary.json``).

Discovery: ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set to ``LOCALHOST`` if unset, so ``ros2 topic
echo`` on this machine (same ``ROS_DOMAIN_ID``) can watch; another process publishing the same
topics on the same domain would disturb the lockstep, so two demos at once need different
domains, or ``--isolated`` (range ``OFF``: the nodes of this process still talk to each other).

Order of start, for a deterministic run: reference_node and id_node first; the plant is created
only once id_node reports (on ``/diagnostics``) that it accepted the whole trajectory, so its
very first command already tracks the reference from its first point.

Exit status 0 on success; otherwise one line ``demo: error: ...`` on stderr and status 1.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from coop_dynamics.cli.demo_args import (
    PLANT_START_TIME,
    DemoError,
    build_parser,
    check_args,
    new_run_dir,
    prepare_environment,
    write_params_file,
)

IK_TIMEOUT_S = 120.0
RUN_TIMEOUT_S = 900.0
#: s of wall time without a lockstep step after which the run has stopped (id_node refuses to answer)
STUCK_S = 15.0


def run(args: argparse.Namespace) -> dict[str, Any]:
    """The demo; returns the summary (also written to summary.json)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rclpy.task import Future

    from coop_dynamics.errors import RobotDescriptionRequired
    from coop_dynamics.io.progress import SimProgress
    from coop_dynamics.model.config import default_config_path, load_system
    from coop_dynamics.model.urdf_entry import robot_description_file
    from coop_dynamics.nodes.id_node import IdNode
    from coop_dynamics.nodes.plant_node import PlantNode
    from coop_dynamics.nodes.rclpy_compat import executor_choice, make_executor, shutdown_executor
    from coop_dynamics.nodes.reference_node import ReferenceNode
    from msg_adapters import status_values

    check_args(args)
    config = str(Path(args.config).resolve()) if args.config else str(default_config_path())
    urdf_text = None if args.robot_description is None else robot_description_file(args.robot_description)
    try:
        system = load_system(config, robot_description=urdf_text)
    except RobotDescriptionRequired as exc:
        raise DemoError(f"{exc}; give the URDF file with --robot-description FILE") from None
    out = Path(args.out)
    run_dir = new_run_dir(out)
    try:
        run_dir.mkdir(parents=True)
    except OSError as exc:
        raise DemoError(f"{run_dir}: cannot create the output folder ({exc.strerror or exc})") from None
    t_wall = time.monotonic()
    params = write_params_file(run_dir, args, config)
    rclpy.init(args=["--ros-args", "--params-file", str(params)])
    nodes: list[Any] = []
    recorder = None
    bag_path: Path | None = None
    executor = None
    try:
        # one thread, on rclpy's EventsExecutor as id_node and plant_node run (COOP_DEMO_EXECUTOR=
        # single: the SingleThreadedExecutor, ~4x slower here); the only long callback (id_node's
        # IK of the reference) runs before the plant exists
        choice = executor_choice("COOP_DEMO_EXECUTOR")
        sim_time = [Parameter("use_sim_time", value=True)]
        if urdf_text is not None:  # latched, as robot_state_publisher: every node below (and the plant) gets it
            from coop_dynamics.nodes.robot_description import publish_robot_description

            describer = rclpy.create_node("demo_robot_description", parameter_overrides=sim_time)
            nodes.append(describer)
            publish_robot_description(describer, urdf_text)
        reference = ReferenceNode()
        nodes.append(reference)
        executor, choice = make_executor(reference, choice)  # (events: single if this rclpy lacks it)
        id_node = IdNode()
        nodes.append(id_node)
        executor.add_node(id_node)
        watcher = rclpy.create_node("demo", parameter_overrides=sim_time)  # the recorder's log times: sim time
        nodes.append(watcher)
        accepted = {"ok": False, "error": ""}

        def on_diagnostics(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name == "/id_node: reference":
                    values = status_values(st)
                    if values.get("accepted") == "trajectory":
                        accepted["ok"] = True
                    elif values.get("ik_error"):
                        accepted["error"] = values["ik_error"]

        watcher.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
        if not args.no_record:
            from coop_dynamics.io.bag_writer import BagWriter
            from coop_dynamics.io.recorder_topics import system_topics
            from coop_dynamics.nodes.bag_recorder import drain, record_to_bag

            bag_path = run_dir / "bag"
            recorder = record_to_bag(
                watcher,
                BagWriter(bag_path),
                system_topics(a.name for a in system.arms),
                message_info=choice != "events",
            )
        executor.add_node(watcher)

        print(
            f"demo: {system.name}, point-to-point move of {args.duration:g} s + {args.hold:g} s hold, "
            f"{args.distribution}, plant dt {args.dt:g} s (lockstep)",
            flush=True,
        )
        # spin in slices (the future is never done): the executor dispatches callbacks without a
        # return to Python between them (one spin_once per callback cost ~30 us each, ~15
        # callbacks per step; the EventsExecutor's spin_once also returns at once when idle)
        slice_end = Future()
        deadline = time.monotonic() + IK_TIMEOUT_S
        while not accepted["ok"]:  # (id_node's diagnostics wait for /clock: its own state says it)
            ref = id_node._schedule.accepted
            accepted["ok"] = accepted["ok"] or (ref is not None and ref.kind == "trajectory")
            accepted["error"] = accepted["error"] or id_node._tasks.ik_error
            if accepted["ok"]:
                break
            if accepted["error"]:
                raise DemoError(f"id_node rejected the reference: {accepted['error']}")
            if time.monotonic() > deadline:
                raise DemoError(f"id_node did not accept the reference within {IK_TIMEOUT_S:g} s")
            executor.spin_until_future_complete(slice_end, timeout_sec=0.05)

        plant = PlantNode(keep_history=True, hold_start=True)
        nodes.append(plant)
        executor.add_node(plant)
        # state 0 goes out once id_node (and the recorder) subscribe, seen from both sides
        subscribers = 1 if args.no_record else 2
        topics = [f"/{a.name}/joint_states" for a in system.arms]
        if not args.no_record:
            topics += ["/object/state", "/clock"]
        deadline = time.monotonic() + 30.0
        while not (
            plant.subscribers_ready(subscribers)
            if not args.no_record
            else all(p.get_subscription_count() >= 1 for p in plant.joint_pubs)
        ) or not all(watcher.count_publishers(t) >= 1 for t in topics):
            if time.monotonic() > deadline:
                raise DemoError("the plant's topics were not matched within 30 s")
            executor.spin_once(timeout_sec=0.01)
        plant.release()
        total = args.duration + args.hold
        progress = SimProgress(total)
        deadline = time.monotonic() + RUN_TIMEOUT_S
        t_sim_wall = time.monotonic()
        t_sim_cpu = time.process_time()
        moved = (plant.k, time.monotonic())
        while not plant.finished:
            if time.monotonic() > deadline:
                raise DemoError(
                    f"the closed loop did not finish within {RUN_TIMEOUT_S:g} s "
                    f"(sim time {plant.sim_time - PLANT_START_TIME:.3f} s)"
                )
            if plant.k != moved[0]:
                moved = (plant.k, time.monotonic())
            elif time.monotonic() - moved[1] > STUCK_S:  # lockstep: id_node answers no more (it refuses)
                rejected = ", ".join(f"{k} {n}" for k, n in id_node._counters.rejected.items()) or "none"
                raise DemoError(
                    f"the closed loop stopped in state {plant.k} (sim time "
                    f"{plant.sim_time - PLANT_START_TIME:.3f} s): id_node answers no more (refused: "
                    f"{rejected}; a move too fast for the motors? see --max-torque-ratio)"
                )
            executor.spin_until_future_complete(slice_end, timeout_sec=0.1)
            progress.update(plant.sim_time - PLANT_START_TIME)
        progress.done()
        sim_wall = time.monotonic() - t_sim_wall
        sim_cpu = time.process_time() - t_sim_cpu
        if plant.diverged:
            raise DemoError(f"the simulation diverged: {plant.diverged}")
        plant.flush()
        if recorder is not None:
            # every state the plant published; id_node's answer to the last one; then what is
            # still in flight to the recorder. id_node and the plant leave the executor first:
            # their timers would only report the inputs that stopped with the run.
            n_states = len(plant.history or [])
            drain(executor, recorder.counts, {t: n_states for t in topics}, quiet_s=0.0, limit_s=10.0)
            end = time.monotonic() + 5.0
            while min(id_node.joint_states_received) < n_states and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)
            executor.remove_node(id_node)
            executor.remove_node(plant)
            answers = {f"/{a.name}/effort_commands": id_node.commands_published for a in system.arms}
            drain(executor, recorder.counts, answers, quiet_s=0.25, limit_s=10.0)
            counts = recorder.close()
        else:
            counts = {}
        history = list(plant.history or [])
        ref = reference.reference
    finally:
        if recorder is not None:
            try:
                recorder.close()
            except Exception:  # noqa: BLE001 - closing after an error: best effort
                pass
        if executor is not None:
            shutdown_executor(executor)
        for node in reversed(nodes):
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown()

    summary = analyse(system, history, ref, args)
    summary["sim_wall_s"] = sim_wall
    summary["sim_cpu_s"] = sim_cpu
    summary["real_time_factor"] = (summary["samples"] - 1) * args.dt / sim_wall if sim_wall > 0 else None
    summary["bag"] = str(bag_path) if bag_path is not None else None
    summary["bag_messages"] = counts
    summary["figures"] = None
    if not args.no_figures:
        summary["figures"] = _figures(system, history, args.dt, run_dir / "figures")
    summary["wall_s"] = time.monotonic() - t_wall
    summary["config"] = config
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True, default=_json))
    summary["summary"] = str(run_dir / "summary.json")
    return summary


def analyse(
    system: Any, history: Sequence[tuple[float, np.ndarray, np.ndarray, np.ndarray]], ref: Any, args: argparse.Namespace
) -> dict[str, Any]:
    """Tracking error, energies and capacities of the closed-loop run (:mod:`coop_dynamics.load.closed_loop`),
    against the reference ``ref`` (the msg_adapters ObjectReference reference_node published) sampled at the
    plant's times (it starts at the plant's first state)."""
    from coop_dynamics.load.closed_loop import ClosedLoopError, closed_loop_summary, closed_loop_trajectory
    from coop_dynamics.model.rotations import quaternion_to_matrix

    if len(history) < 2:
        raise DemoError("the plant produced fewer than two states")
    traj = closed_loop_trajectory(system, history, PLANT_START_TIME)
    sample = ref.sample(traj.t)
    try:
        summary = closed_loop_summary(system, traj, sample.position, quaternion_to_matrix(sample.quaternion))
    except ClosedLoopError as exc:
        raise DemoError(str(exc)) from None
    return {**summary, "distribution": args.distribution, "dt_s": args.dt}


def _figures(system: Any, history: Sequence[Any], dt: float, folder: Path) -> str | None:
    """Paper-style PNGs of the closed-loop run via :mod:`coop_dynamics.io.figures`, if available."""
    try:
        from coop_dynamics.io.figures import plot_trajectory_figures as draw
    except ImportError:
        return None
    from coop_dynamics.load.closed_loop import closed_loop_trajectory

    traj = closed_loop_trajectory(system, history, PLANT_START_TIME)
    commands, traj.tau = traj.tau, None  # drawn once, labelled as the commands
    draw(system, traj, folder, forward_torques=commands, title=f"{system.name}: closed loop")
    return str(folder)


def _json(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return str(value)


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``demo``: 0 on success, 1 with one error line otherwise."""
    args = build_parser().parse_args(argv)
    prepare_environment(args.isolated)
    try:
        summary = run(args)
    except KeyboardInterrupt:
        print("demo: interrupted", file=sys.stderr, flush=True)
        return 1
    except Exception as exc:  # noqa: BLE001 - one clear line, not a traceback
        from rclpy.executors import ExternalShutdownException

        if isinstance(exc, ExternalShutdownException):
            print("demo: interrupted", file=sys.stderr, flush=True)
            return 1
        if os.environ.get("COOP_DYNAMICS_DEBUG"):
            raise
        text = str(exc) or type(exc).__name__
        print(f"demo: error: {text.splitlines()[0]}", file=sys.stderr, flush=True)
        return 1
    from coop_dynamics.load.closed_loop import closed_loop_report

    print(closed_loop_report(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
