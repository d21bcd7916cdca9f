"""demo: the paper's example end to end, closed loop, in one process.

Runs four nodes on one executor (rclpy's EventsExecutor; ``COOP_DEMO_EXECUTOR=single`` for the
SingleThreadedExecutor):

* ``reference_node`` (point_to_point move of the object, latched ``/object/reference``),
* ``id_node`` (closed-chain inverse dynamics with the chosen ``--distribution``),
* ``plant_node`` in lockstep (the forward model, stepped once per command set),
* a recorder (``coop_dynamics.nodes.recorder_node.record_to_bag``) writing every system topic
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
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

#: Sim time of the plant's first state, s (the reference starts there).
PLANT_START_TIME = 0.0
IK_TIMEOUT_S = 120.0
RUN_TIMEOUT_S = 900.0
#: s of wall time without a lockstep step after which the run has stopped (id_node refuses to answer)
STUCK_S = 15.0


class DemoError(Exception):
    """Anything that stops the demo; printed as one line."""


def _new_executor(choice: str) -> Any:
    """rclpy's EventsExecutor for ``events`` (if this rclpy has it), else a SingleThreadedExecutor."""
    from rclpy.executors import SingleThreadedExecutor

    if choice == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            return SingleThreadedExecutor()
        return EventsExecutor()
    return SingleThreadedExecutor()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="demo",
        description="The paper's two-arm example in closed loop (plant + reference + id_node + recorder): "
                    "prints the tracking error, both distributions' energy and load capacity.")
    p.add_argument("--out", default="demo_output", help="output folder (default demo_output/)")
    p.add_argument("--distribution", choices=("zero_internal", "optimal"), default="zero_internal",
                   help="id_node's force distribution (default zero_internal)")
    p.add_argument("--duration", type=float, default=1.0,
                   help="duration of the point-to-point move, s (default 1.0; then --hold s at rest)")
    p.add_argument("--hold", type=float, default=0.5, help="rest at the goal after the move, s (default 0.5)")
    p.add_argument("--dt", type=float, default=1e-3, help="plant step, s (default 0.001)")
    p.add_argument("--max-torque-ratio", type=float, default=None, metavar="R",
                   help="id_node's max_torque_ratio (default: the node's, 2 x stall): a fast move asks more of the "
                        "paper's 0.55 N m motors; the simulated plant carries out any torque")
    p.add_argument("--config", help="system YAML (default: the installed config/paper.yaml)")
    p.add_argument("--robot-description", metavar="URDF",
                   help="URDF file of the arms given as urdf: {source: robot_description} in the config: published "
                        "latched on /robot_description, as robot_state_publisher would, for every node")
    p.add_argument("--no-record", action="store_true", help="do not write the bag")
    p.add_argument("--no-figures", action="store_true", help="do not draw the figures")
    p.add_argument("--isolated", action="store_true",
                   help="no discovery outside this process (ROS_AUTOMATIC_DISCOVERY_RANGE=OFF): safe beside other "
                        "ROS 2 processes on the same domain, but nothing outside can watch")
    return p


def _prepare_environment(isolated: bool) -> None:
    if isolated:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if not os.environ.get("ROS_LOG_DIR") and not os.environ.get("HOME"):
        os.environ["ROS_LOG_DIR"] = tempfile.mkdtemp(prefix="coop_dynamics_demo_log_")


def _run_dir(out: Path) -> Path:
    stamp = time.strftime("%Y%m%d_%H%M%S")
    for n in range(100):
        candidate = out / (f"run_{stamp}" if n == 0 else f"run_{stamp}_{n}")
        if not candidate.exists():
            return candidate
    raise DemoError(f"{out}: too many runs named run_{stamp}*")


def _params_file(folder: Path, args: argparse.Namespace, config: str) -> Path:
    import yaml

    total = args.duration + args.hold
    params = {
        # every node but the plant on the plant's /clock (issue 24 item 8), as coop_team does: its states are stamped
        # in sim time (a wall-time id_node names the mismatch); the plant's own clock paces it (wall time)
        "reference_node": {"ros__parameters": {
            "config": config, "mode": "point_to_point", "move_duration": float(args.duration),
            "hold": float(args.hold), "use_sim_time": True}},
        "id_node": {"ros__parameters": {"config": config, "distribution": args.distribution, "use_sim_time": True,
                                        **({} if args.max_torque_ratio is None
                                           else {"max_torque_ratio": float(args.max_torque_ratio)})}},
        "plant_node": {"ros__parameters": {
            "config": config, "lockstep": True, "dt": float(args.dt), "start_time": PLANT_START_TIME,
            "duration": float(round(total / args.dt) * args.dt)}},
    }
    path = folder / "demo_params.yaml"
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    return path


class _Progress:
    def __init__(self, total_s: float) -> None:
        self.total = total_s
        self.last = 0.0
        self.tty = sys.stdout.isatty()

    def update(self, done_s: float) -> None:
        now = time.monotonic()
        if now - self.last < (0.2 if self.tty else 5.0):
            return
        self.last = now
        text = f"  simulating: {done_s:5.2f} / {self.total:.2f} s sim"
        print(("\r" + text) if self.tty else text, end="" if self.tty else "\n", flush=True)

    def done(self) -> None:
        if self.tty:
            print("\r" + " " * 50 + "\r", end="", flush=True)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """The demo; returns the summary (also written to summary.json)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rclpy.task import Future

    from coop_dynamics.errors import RobotDescriptionRequired
    from coop_dynamics.model.config import default_config_path, load_system
    from coop_dynamics.model.urdf_entry import robot_description_file
    from coop_dynamics.nodes.rclpy_compat import executor_choice, shutdown_executor
    from coop_dynamics.nodes.id_node import IdNode
    from coop_dynamics.nodes.plant_node import PlantNode
    from coop_dynamics.nodes.reference_node import ReferenceNode
    from msg_adapters import status_values

    for name, value in (("--duration", args.duration), ("--dt", args.dt)):
        if not (np.isfinite(value) and value > 0):
            raise DemoError(f"{name} must be > 0, got {value}")
    if not (np.isfinite(args.hold) and args.hold >= 0):
        raise DemoError(f"--hold must be >= 0, got {args.hold}")
    config = str(Path(args.config).resolve()) if args.config else str(default_config_path())
    urdf_text = None if args.robot_description is None else robot_description_file(args.robot_description)
    try:
        system = load_system(config, robot_description=urdf_text)
    except RobotDescriptionRequired as exc:
        raise DemoError(f"{exc}; give the URDF file with --robot-description FILE") from None
    out = Path(args.out)
    run_dir = _run_dir(out)
    try:
        run_dir.mkdir(parents=True)
    except OSError as exc:
        raise DemoError(f"{run_dir}: cannot create the output folder ({exc.strerror or exc})") from None
    t_wall = time.monotonic()
    params = _params_file(run_dir, args, config)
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
        executor = _new_executor(choice)
        if urdf_text is not None:  # latched, as robot_state_publisher: every node below (and the plant) gets it
            from coop_dynamics.nodes.robot_description import publish_robot_description

            describer = rclpy.create_node("demo_robot_description", parameter_overrides=sim_time)
            nodes.append(describer)
            publish_robot_description(describer, urdf_text)
        reference = ReferenceNode()
        nodes.append(reference)
        executor.add_node(reference)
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
            from coop_dynamics.nodes.recorder_node import drain, record_to_bag, system_topics
            from coop_dynamics.io.bag_writer import BagWriter

            bag_path = run_dir / "bag"
            recorder = record_to_bag(watcher, BagWriter(bag_path), system_topics(a.name for a in system.arms),
                                     message_info=choice != "events")
        executor.add_node(watcher)

        print(f"demo: {system.name}, point-to-point move of {args.duration:g} s + {args.hold:g} s hold, "
              f"{args.distribution}, plant dt {args.dt:g} s (lockstep)", flush=True)
        # spin in slices (the future is never done): the executor dispatches callbacks without a
        # return to Python between them (one spin_once per callback cost ~30 us each, ~15
        # callbacks per step; the EventsExecutor's spin_once also returns at once when idle)
        slice_end = Future()
        deadline = time.monotonic() + IK_TIMEOUT_S
        while not accepted["ok"]:  # (id_node's diagnostics wait for /clock: its own state says it)
            ref = id_node._schedule.accepted
            accepted["ok"] = accepted["ok"] or (ref is not None and ref.kind == "trajectory")
            accepted["error"] = accepted["error"] or id_node._ik_error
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
        while not (plant.subscribers_ready(subscribers) if not args.no_record else all(
                p.get_subscription_count() >= 1 for p in plant.joint_pubs)) \
                or not all(watcher.count_publishers(t) >= 1 for t in topics):
            if time.monotonic() > deadline:
                raise DemoError("the plant's topics were not matched within 30 s")
            executor.spin_once(timeout_sec=0.01)
        plant.release()
        total = args.duration + args.hold
        progress = _Progress(total)
        deadline = time.monotonic() + RUN_TIMEOUT_S
        t_sim_wall = time.monotonic()
        t_sim_cpu = time.process_time()
        moved = (plant.k, time.monotonic())
        while not plant.finished:
            if time.monotonic() > deadline:
                raise DemoError(f"the closed loop did not finish within {RUN_TIMEOUT_S:g} s "
                                f"(sim time {plant.sim_time - PLANT_START_TIME:.3f} s)")
            if plant.k != moved[0]:
                moved = (plant.k, time.monotonic())
            elif time.monotonic() - moved[1] > STUCK_S:  # lockstep: id_node answers no more (it refuses)
                rejected = ", ".join(f"{k} {n}" for k, n in id_node._counters.rejected.items()) or "none"
                raise DemoError(f"the closed loop stopped in state {plant.k} (sim time "
                                f"{plant.sim_time - PLANT_START_TIME:.3f} s): id_node answers no more (refused: "
                                f"{rejected}; a move too fast for the motors? see --max-torque-ratio)")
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


def closed_loop_trajectory(system: Any, history: Sequence[tuple[float, np.ndarray, np.ndarray, np.ndarray]],
                           t0: float = 0.0) -> Any:
    """The closed-loop joint trajectory from the plant's history (ROS-free).

    ``history[k] = (t_k, q_k, dq_k, tau applied over [t_{k-1}, t_k])``; ``ddq_k`` is the forward
    dynamics at state k under the torque held over ``[t_k, t_{k+1}]`` (the last one: held on).
    ``tau`` of the result is that same torque. Times are shifted by ``-t0``.
    """
    from coop_dynamics.dynamics.closed_chain import forward_dynamics
    from coop_dynamics.dynamics.simulation import Trajectory

    t = np.array([h[0] for h in history]) - t0
    q = np.array([h[1] for h in history])
    dq = np.array([h[2] for h in history])
    applied = np.array([h[3] for h in history])
    tau = np.vstack([applied[1:], applied[-1:]]) if len(history) > 1 else applied
    ddq = forward_dynamics(system, q, dq, tau).ddq
    return Trajectory(t, q, dq, ddq, system.joint_names, tau)


def analyse(system: Any, history: Sequence[tuple[float, np.ndarray, np.ndarray, np.ndarray]], ref: Any,
            args: argparse.Namespace) -> dict[str, Any]:
    """Tracking error, energies and capacities of the closed-loop run (ROS-free)."""
    from coop_dynamics.load.capacity import load_capacity
    from coop_dynamics.load.distribution import energy_cost
    from coop_dynamics.load.inverse import inverse_dynamics
    from coop_dynamics.model.kinematics import object_pose
    from coop_dynamics.model.rotations import quaternion_to_matrix, rotation_log

    if len(history) < 2:
        raise DemoError("the plant produced fewer than two states")
    traj = closed_loop_trajectory(system, history, PLANT_START_TIME)
    p, r = object_pose(system, traj.q)
    sample = ref.sample(traj.t)  # the reference starts at the plant's first state
    pos_err = np.linalg.norm(p - sample.position, axis=-1)
    rot_err = np.linalg.norm(rotation_log(np.swapaxes(quaternion_to_matrix(sample.quaternion), -1, -2) @ r), axis=-1)
    summary: dict[str, Any] = {
        "distribution": args.distribution,
        "samples": int(len(traj.t)),
        "sim_duration_s": float(traj.t[-1] - traj.t[0]),
        "dt_s": args.dt,
        "tracking": {
            "position_max_m": float(pos_err.max()), "position_rms_m": float(np.sqrt(np.mean(pos_err**2))),
            "orientation_max_rad": float(rot_err.max()),
            "orientation_rms_rad": float(np.sqrt(np.mean(rot_err**2))),
        },
        "energy": {"applied": energy_cost(traj.tau, traj.t)},
        "capacity": {},
    }
    for method in ("zero_internal", "optimal"):
        tau = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, method).tau
        summary["energy"][method] = energy_cost(tau, traj.t)
        summary["capacity"][method] = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, method).to_dict()
    return summary


def _figures(system: Any, history: Sequence[Any], dt: float, folder: Path) -> str | None:
    """Paper-style PNGs of the closed-loop run via :mod:`coop_dynamics.io.figures`, if available."""
    try:
        from coop_dynamics.io.figures import plot_trajectory_figures as draw
    except ImportError:
        return None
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


def report(summary: dict[str, Any]) -> str:
    """The printed summary."""
    tr = summary["tracking"]
    en = summary["energy"]
    lines = [
        f"closed loop: {summary['samples'] - 1} steps, {summary['sim_duration_s']:.3f} s sim in "
        f"{summary['sim_wall_s']:.1f} s wall (real-time factor {summary['real_time_factor']:.3f}), "
        f"id_node distribution {summary['distribution']}",
        f"object tracking error: position max {tr['position_max_m'] * 1e3:.4f} mm, "
        f"RMS {tr['position_rms_m'] * 1e3:.4f} mm; orientation max {tr['orientation_max_rad'] * 1e3:.4f} mrad, "
        f"RMS {tr['orientation_rms_rad'] * 1e3:.4f} mrad",
        "energy int 1/2 tau^T tau dt of the closed-loop joint trajectory:",
        f"  zero_internal {en['zero_internal']:.6g}, optimal {en['optimal']:.6g} "
        f"(zero_internal needs {100 * (en['zero_internal'] / en['optimal'] - 1):+.1f} %); "
        f"applied commands {en['applied']:.6g}",
        "dynamic load carrying capacity along it:",
    ]
    for method, cap in summary["capacity"].items():
        if cap.get("feasible"):
            lines.append(f"  {method:13s} {cap['capacity_kg']:.4f} kg (payload = {cap['payload']}; "
                         f"{cap['limiting_joint']} reaches its {cap['limiting_bound']} torque at "
                         f"t = {cap['limiting_time_s']:.3f} s)")
        else:
            lines.append(f"  {method:13s} no feasible payload ({cap.get('reason', '')})")
    lines.append(f"left behind: bag {summary['bag'] or 'none (--no-record)'}; "
                 f"figures {summary['figures'] or 'none'}; summary {summary['summary']}")
    lines.append(f"total {summary['wall_s']:.1f} s")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``demo``: 0 on success, 1 with one error line otherwise."""
    args = build_parser().parse_args(argv)
    _prepare_environment(args.isolated)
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
    print(report(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
