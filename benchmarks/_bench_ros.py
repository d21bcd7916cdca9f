"""Shared helpers of the ROS benchmarks (bench_nodes.py, bench_recorder.py, soak_id_node.py).

Also a small command line for the helper processes the benchmarks start (run with the venv's
python; every mode prints one JSON line ``{"ready": ...}`` when its graph is matched):

    _bench_ros.py echo --prefix /echo_st --executor single|multi|events [--config FILE]
        bare rclpy echo node (SingleThreadedExecutor, MultiThreadedExecutor(num_threads=2), or
        rclpy.experimental.EventsExecutor spun by :func:`spin_events`, as id_node does): subscribes ``<prefix>/<arm>/joint_states`` of every arm and,
        each time every arm has delivered a fresh message, publishes one
        ``std_msgs/Float64MultiArray`` on every ``<prefix>/<arm>/effort_commands`` (the
        message pattern of id_node, no computation). Arms and efforts per arm from the system
        ``--config`` (as id_node), else ``--arms`` / ``--dof`` (default arm1,arm2 x 3).
    _bench_ros.py stepper --steps 1000 --dt-ns 1000000 [--config FILE]
        bare lockstep "plant" (no physics, plant_node's protocol and message sizes; see
        :func:`_stepper_main`).
    _bench_ros.py publish --rate 1000 --duration 10
        publishes every control topic of the paper's system at ``rate`` Hz (reliable, depth
        ``--depth``) once every topic has a matched subscription, then waits until everything
        is acknowledged and prints ``{"published": {topic: n}, ...}``.

Isolation: a benchmark takes a ROS domain id in 80..101 with an exclusive ``flock`` on
``<tmp>/coop_dynamics_ros_domains/<id>.lock`` (the lock files the test harness uses, so a
benchmark never shares a domain with a running test or another benchmark), sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a private ``ROS_LOG_DIR``, and starts the
installed executables in their own sessions; :class:`Processes` stops them (SIGINT to the
group, then SIGKILL and ``fastdds shm clean``) on every way out.
"""
from __future__ import annotations

import argparse
import atexit
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "coop_dynamics"
DOMAIN_MIN, DOMAIN_MAX = 80, 101
DISCOVERY_TIMEOUT = 15.0
_CLK_TCK = os.sysconf("SC_CLK_TCK")


class Session:
    """``with Session("bench_x", procs, node) as run: ...`` then ``run.status``: 0, 1 after a
    :class:`BenchError` (printed as ``bench_x: error: ...``) or 130 after Ctrl-C; either way the
    started processes are stopped, the node destroyed and rclpy shut down."""

    def __init__(self, name: str, procs: Any, node: Any, say_interrupted: bool = True) -> None:
        self.name, self.procs, self.node, self.say_interrupted = name, procs, node, say_interrupted
        self.status = 0

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, kind: Any, exc: Any, tb: Any) -> bool:
        import rclpy

        try:
            if isinstance(exc, BenchError):
                print(f"{self.name}: error: {exc}", file=sys.stderr)
                self.status = 1
            elif isinstance(exc, KeyboardInterrupt):
                if self.say_interrupted:
                    print(f"{self.name}: interrupted", file=sys.stderr)
                self.status = 130
        finally:
            self.procs.stop_all()
            self.node.destroy_node()
            rclpy.try_shutdown()
        return isinstance(exc, (BenchError, KeyboardInterrupt))


class BenchError(RuntimeError):
    """A benchmark cannot run (missing install, a node that does not start, ...)."""


# ------------------------------------------------------------------------------ install
def install_prefix() -> Path:
    env = os.environ.get("COOP_INSTALL_PREFIX")
    return Path(env) if env else ROOT / "install" / PACKAGE


def executable(name: str) -> Path:
    """``<install>/lib/coop_dynamics/<name>``; BenchError with the fix if it is not there."""
    path = install_prefix() / "lib" / PACKAGE / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise BenchError(
            f"installed executable {path} not found: build the package first "
            f"(scripts/setup.sh, then source scripts/env.sh)")
    return path


def installed_config(name: str = "paper.yaml") -> Path:
    path = install_prefix() / "share" / PACKAGE / "config" / name
    if not path.is_file():
        raise BenchError(f"installed config {path} not found: run scripts/setup.sh")
    return path


# ------------------------------------------------------------------------------ isolation
def acquire_domain(requested: int | None = None) -> int:
    """Lock and return a ROS domain id (``requested``, or the first free one in 80..101).

    The reservation is the test harness's (:mod:`coop_dynamics.nodes.domain_ids`), so a benchmark
    never shares a domain with a running test or another benchmark.
    """
    from coop_dynamics.nodes import domain_ids

    if requested is not None and not 0 <= requested <= 101:
        raise BenchError(f"--domain {requested}: use 0..101 (80..101 for benchmarks)")
    candidates = [requested] if requested is not None else list(range(DOMAIN_MIN, DOMAIN_MAX + 1))
    d = domain_ids.reserve_domain(candidates)
    if d is None:
        raise BenchError(f"ROS domain {'id ' + str(requested) if requested is not None else 'ids 80..101'} "
                         f"held by another process")
    return d


def setup_environment(domain: int) -> Path:
    """Environment of this process and its children; returns the log folder (ROS_LOG_DIR)."""
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    os.environ["PYTHONUNBUFFERED"] = "1"
    log_dir = Path(tempfile.mkdtemp(prefix="coop_bench_"))
    os.environ["ROS_LOG_DIR"] = str(log_dir / "ros_log")
    return log_dir


def cleanup(log_dir: Path, keep: bool) -> None:
    """Remove a benchmark's log folder (kept, and named, when asked or after a failure)."""
    if keep:
        print(f"logs kept in {log_dir}")
    else:
        shutil.rmtree(log_dir, ignore_errors=True)


def shm_clean() -> None:
    exe = Path(sys.executable).parent / "fastdds"
    exe_s = str(exe) if exe.exists() else shutil.which("fastdds")
    if exe_s:
        subprocess.run([exe_s, "shm", "clean"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, timeout=30, check=False)


# ------------------------------------------------------------------------------ processes
def _killpg(pgid: int, sig: int) -> bool:
    try:
        os.killpg(pgid, sig)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


class Proc:
    """One process in its own session (process group); output in ``<log_dir>/<name>.{out,err}``."""

    def __init__(self, name: str, cmd: Sequence[Any], log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.name = name
        self.cmd = [str(c) for c in cmd]
        self.out_path = log_dir / f"{name}.out"
        self.err_path = log_dir / f"{name}.err"
        env = {**os.environ, **(env or {})}
        # the wheels' bootstrap re-executes the child with LD_LIBRARY_PATH set (same pid)
        env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
        with open(self.out_path, "wb") as out, open(self.err_path, "wb") as err:
            self.popen = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                          env=env, start_new_session=True, cwd=str(ROOT))
        self.killed = False
        self.rc: int | None = None

    @property
    def pid(self) -> int:
        return self.popen.pid

    def running(self) -> bool:
        return self.popen.poll() is None

    def stdout(self) -> str:
        return self.out_path.read_text(errors="replace") if self.out_path.exists() else ""

    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace") if self.err_path.exists() else ""

    def describe(self, lines: int = 15) -> str:
        rc = self.popen.poll()
        tail = "\n".join(self.stderr().splitlines()[-lines:])
        return f"{self.name} (pid {self.pid}, {'running' if rc is None else f'exit {rc}'}): stderr tail:\n{tail}"

    def wait_exit(self, timeout: float) -> int | None:
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGINT to the group, wait, SIGKILL what is left (leader or its children)."""
        pgid = self.pid
        if self.popen.poll() is None:
            _killpg(pgid, signal.SIGINT)
            if self.wait_exit(timeout) is None:
                _killpg(pgid, signal.SIGKILL)
                self.killed = True
                self.wait_exit(5.0)
        deadline = time.monotonic() + 2.0
        while _killpg(pgid, 0) and time.monotonic() < deadline:  # children still exiting
            time.sleep(0.05)
        if _killpg(pgid, 0):
            _killpg(pgid, signal.SIGKILL)
            self.killed = True
        self.rc = self.popen.poll()
        if self.killed or (self.rc is not None and self.rc < 0 and self.rc != -signal.SIGINT):
            shm_clean()
        return self.rc


class Processes:
    """Context manager: processes started through it are all stopped on exit (any exit)."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: list[Proc] = []
        atexit.register(self.stop_all)

    def start(self, name: str, cmd: Sequence[Any], env: dict[str, str] | None = None) -> Proc:
        """Start ``cmd`` (this process's environment, updated with ``env``)."""
        proc = Proc(name, cmd, self.log_dir, env)
        self.procs.append(proc)
        return proc

    def stop_all(self) -> None:
        while self.procs:
            self.procs.pop().stop()

    def __enter__(self) -> "Processes":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop_all()


def exit_on_sigterm() -> None:
    """SIGTERM/SIGHUP raise SystemExit, so ``finally`` blocks stop the started processes."""
    def handler(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGHUP, handler)


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process, s (NaN if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


def rss_mb(pid: int) -> float:
    """VmRSS of a process, MB (NaN if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def children_of(pid: int) -> list[int]:
    """Child processes of ``pid``, started from any of its threads."""
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(p) for p in (task / "children").read_text().split()]
        except OSError:
            pass
    return sorted(set(kids))


def install_fingerprint() -> dict[str, Any]:
    """What was measured: git HEAD (+ dirty flag) and the installed nodes' sources (sha256, mtime)."""
    import hashlib
    out: dict[str, Any] = {}
    try:
        out["git_head"] = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                                         text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no", "--",
                                "coop_dynamics", "msg_adapters"], capture_output=True, text=True, timeout=10).stdout
        out["work_tree_dirty"] = bool(dirty.strip())
    except (OSError, subprocess.TimeoutExpired):
        pass
    site = list((install_prefix() / "lib").glob("python3*/site-packages"))
    files = [("id_node", ("nodes", "id_node.py")), ("plant_node", ("nodes", "plant_node.py")),
             ("recorder_node", ("nodes", "recorder_node.py"))]
    for base in site:  # the compiled kernels the nodes run (one name per extension module)
        files += [(f.name.split(".")[0], ("dynamics", f.name))
                  for f in sorted((base / PACKAGE / "dynamics").glob("_*kernel*.so"))]
    for name, parts in files:
        for base in site:
            f = base.joinpath(PACKAGE, *parts)
            if f.is_file():
                out[name] = {"sha256": hashlib.sha256(f.read_bytes()).hexdigest()[:12],
                             "mtime": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(f.stat().st_mtime))}
    return out


def fingerprint_line(fp: dict[str, Any]) -> str:
    nodes = ", ".join(f"{k} {v['sha256']} ({v['mtime']})" for k, v in fp.items() if isinstance(v, dict))
    return (f"measured: git {fp.get('git_head', '?')}{' + uncommitted changes' if fp.get('work_tree_dirty') else ''}; "
            f"installed {nodes}")


def cpu_times() -> list[int]:
    """The machine's CPU time counters (``/proc/stat`` line ``cpu``: user nice system idle iowait
    irq softirq steal ...), in clock ticks; [] if unreadable."""
    try:
        return [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError, IndexError):
        return []


def cpu_share(before: list[int], after: list[int]) -> dict[str, float]:
    """Between two :func:`cpu_times`: % of all CPU time busy (not idle/iowait) and stolen by the
    hypervisor (``steal``: this VM's vCPUs were ready but another guest ran)."""
    if len(before) < 8 or len(after) < 8:
        return {}
    d = [b - a for a, b in zip(before[:8], after[:8])]
    total = sum(d) or 1
    return {"busy_pct": 100.0 * (total - d[3] - d[4] - d[7]) / total, "steal_pct": 100.0 * d[7] / total}


def uptime_line() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        load = os.getloadavg()
        return f"load average: {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}"


# ------------------------------------------------------------------------------ ROS helpers
def qos(depth: int = 10, latched: bool = False):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def spin_until(executor: Any, predicate: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
    """Spin ``executor`` until ``predicate()`` (True) or ``timeout`` s (False). No futures."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        left = deadline - time.monotonic()
        if left <= 0:
            return predicate()
        executor.spin_once(timeout_sec=min(step, left))


def batched_subscription(node: Any, msg_type: Any, topic: str, callback: Callable[..., None], qos_profile: Any,
                         batch: int = 64, with_info: bool = False) -> Any:
    """A subscription whose callback also takes up to ``batch - 1`` more queued messages.

    One rclpy executor wake-up per message (it rebuilds its wait set every time) costs more
    than the callback itself; taking what is already queued keeps the benchmark's own receive
    side cheap (the recorder_node does the same). Falls back to one message per wake-up if
    this rclpy has no ``handle.take_message``. With ``with_info`` the callback gets
    ``(msg, info)``: rclpy's message info dict (``received_timestamp``, ``source_timestamp``:
    ns on the system clock, set by the middleware on reception / by the publisher).
    """
    holder: list[Any] = []

    def cb(msg: Any, info: Any) -> None:
        if with_info:
            callback(msg, info)
        else:
            callback(msg)
        sub = holder[0] if holder else None
        if sub is None:
            return
        for _ in range(batch - 1):
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
            except Exception:
                return
            if taken is None:
                return
            if with_info:
                callback(taken[0], taken[1])
            else:
                callback(taken[0])

    sub = node.create_subscription(msg_type, topic, cb, qos_profile)
    holder.append(sub)
    return sub


def wait_matched(executor: Any, pubs: Iterable[Any] = (), subs: Iterable[Any] = (), timeout: float = DISCOVERY_TIMEOUT,
                 procs: Iterable[Proc] = (), what: str = "") -> None:
    """Wait until every publisher has a matched subscription and every subscription a publisher."""
    pubs, subs, procs = list(pubs), list(subs), list(procs)

    def ok() -> bool:
        for p in procs:
            if not p.running():
                raise BenchError(f"{what}: process exited before matching: {p.describe()}")
        return all(p.get_subscription_count() > 0 for p in pubs) and all(s.get_publisher_count() > 0 for s in subs)

    if not spin_until(executor, ok, timeout):
        missing = [p.topic_name for p in pubs if p.get_subscription_count() == 0]
        missing += [s.topic_name for s in subs if s.get_publisher_count() == 0]
        raise BenchError(f"{what}: not matched within {timeout:g} s: {', '.join(missing)}")


# ------------------------------------------------------------------------------ statistics / output
def stats(values: Sequence[float], scale: float = 1.0) -> dict[str, float]:
    import numpy as np
    if len(values) == 0:
        return {"n": 0, "p50": math.nan, "p99": math.nan, "max": math.nan, "mean": math.nan}
    a = np.asarray(values, float) * scale
    return {"n": int(a.size), "p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "mean": float(a.mean())}


def fmt(v: Any, digits: int = 3) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        if v != 0 and (abs(v) >= 1e5 or abs(v) < 10 ** -digits):
            return f"{v:.{digits}g}"
        return f"{v:.{digits}g}" if abs(v) < 1 else f"{v:,.{max(digits - len(str(int(abs(v)))), 0)}f}".replace(",", "")
    return str(v)


def table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A Markdown pipe table (prints well in a terminal and pastes into README.md)."""
    rows = [[fmt(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"  # noqa: E731
    return "\n".join([line(headers), "|" + "|".join("-" * (w + 2) for w in widths) + "|", *map(line, rows)])


def write_json(path: str | None, data: Any) -> None:
    if path:
        Path(path).write_text(json.dumps(data, indent=2, sort_keys=True, default=str) + "\n")
        print(f"wrote {path}")


def diagnostic_values(msg: Any) -> dict[str, dict[str, str]]:
    """``{status name: {key: value}}`` of a DiagnosticArray."""
    return {s.name: {kv.key: kv.value for kv in s.values} for s in msg.status}


def task_values(msg: Any, task: str) -> dict[str, str] | None:
    """The values of the first status named ``<node>: <task>`` of a DiagnosticArray, whatever the node's name
    (the nodes name their statuses after their fully qualified names: a renamed id_node's is ``/id_st: control``)."""
    return next((v for name, v in diagnostic_values(msg).items() if name.endswith(f": {task}")), None)


# ------------------------------------------------------------------------------ inputs
def system_inputs(config: Path, n_velocities: int = 256, seed: int = 1, scale: float = 0.05):
    """(system, q (dof,), list of loop-consistent dq (dof,)) for the driver's joint states, any system.

    ``q`` = the config's initial positions (the loop closed, as every config's start pose is);
    each ``dq`` = ``project_velocity(system, q, scale * randn)``: joint rates that satisfy the
    grasp (velocity) constraints. Arm and joint names: ``system.arms[k].name`` /
    ``.joint_names`` (:func:`arm_layout`).
    """
    import numpy as np
    from coop_dynamics.dynamics.closed_chain import project_velocity
    from coop_dynamics.model.config import load_system
    system = load_system(config)
    q = np.array(system.initial_positions, float)
    rng = np.random.default_rng(seed)
    dqs = [project_velocity(system, q, scale * rng.standard_normal(system.dof)) for _ in range(n_velocities)]
    return system, q, dqs


#: the paper system's inputs (the name the benchmarks used first; any config works)
paper_inputs = system_inputs


def arm_layout(system: Any) -> list[tuple[str, list[str]]]:
    """``[(arm name, [joint names in config order]), ...]`` of a loaded System."""
    return [(arm.name, list(arm.joint_names)) for arm in system.arms]


def _layout_from_args(config: str | None, arms: str, dof: str) -> list[tuple[str, list[str]]]:
    """The helpers' arm layout: from ``--config`` (the System), else ``--arms``/``--dof``
    (one number for every arm, or one per arm), joints named ``<arm>_joint<i>``."""
    if config:
        from coop_dynamics.model.config import load_system
        return arm_layout(load_system(config))
    names = [x for x in arms.split(",") if x]
    dofs = [int(x) for x in str(dof).split(",") if x]
    if len(dofs) == 1:
        dofs *= len(names)
    if len(dofs) != len(names):
        raise SystemExit(f"--dof {dof!r}: one number, or one per arm of --arms {arms!r}")
    return [(a, [f"{a}_joint{i}" for i in range(1, n + 1)]) for a, n in zip(names, dofs)]


def reference_message(system: Any, move_duration: float = 1.0, hold: float = 0.5, sample_dt: float = 0.01,
                      bad_quaternion: bool = False):
    """A whole-trajectory MultiDOFJointTrajectory like reference_node's default (quintic move)."""
    from coop_dynamics.nodes.reference_node import object_reference, point_to_point_path
    from msg_adapters import reference_msg
    path = point_to_point_path(system, [0.0, -0.01, 0.0], [0.0, 0.0, 0.05], move_duration, hold, sample_dt)
    msg = reference_msg(object_reference(path))
    if bad_quaternion:
        rot = msg.points[len(msg.points) // 2].transforms[0].rotation
        rot.w *= 1.5  # norm well off 1
    return msg


# ------------------------------------------------------------------------------ helper processes
def spin_events(executor: Any, period: float = 1.0) -> None:
    """Spin an rclpy 7.1.6 ``rclpy.experimental.EventsExecutor`` until the context shuts down.

    Not ``executor.spin()``: its wait without a deadline (``RunUntil(time_point::max())``)
    busy-loops in this build, at 100 % CPU, starving the middleware threads that queue the
    events (nothing is answered, SIGINT included). A wait with a deadline works, and
    ``spin_until_future_complete`` with a timeout runs every callback until then (``spin_once``
    returns after each one). Raises ExternalShutdownException when the context is shut down.
    """
    from rclpy.task import Future
    never = Future()
    while True:
        executor.spin_until_future_complete(never, timeout_sec=period)


def _echo_main(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="_bench_ros.py echo")
    p.add_argument("--prefix", default="/echo")
    p.add_argument("--config", default=None, help="system YAML: arms and efforts per arm as id_node has them")
    p.add_argument("--arms", default="arm1,arm2")
    p.add_argument("--dof", default="3", help="efforts per arm: one number, or one per arm")
    p.add_argument("--executor", choices=("single", "multi", "events"), default="single")
    a = p.parse_args(argv)
    layout = _layout_from_args(a.config, a.arms, a.dof)
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node(f"bench_echo_{a.executor}")
    arms = [arm for arm, _ in layout]
    pubs = [node.create_publisher(Float64MultiArray, f"{a.prefix}/{arm}/effort_commands", qos(10)) for arm in arms]
    out = [Float64MultiArray(data=[0.0] * len(joints)) for _, joints in layout]
    fresh = [False] * len(arms)

    def callback(k: int):
        def cb(msg: JointState) -> None:
            fresh[k] = True
            if all(fresh):
                for i, (pub, m) in enumerate(zip(pubs, out)):
                    fresh[i] = False
                    pub.publish(m)
        return cb

    for k, arm in enumerate(arms):
        node.create_subscription(JointState, f"{a.prefix}/{arm}/joint_states", callback(k), qos(10))
    if a.executor == "events":  # rclpy's experimental C++ events executor (rclpy >= 7.1)
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = MultiThreadedExecutor(num_threads=2) if a.executor == "multi" else SingleThreadedExecutor()
    executor.add_node(node)
    print(json.dumps({"ready": node.get_name()}), flush=True)
    try:
        if a.executor == "events":
            spin_events(executor)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _stepper_main(argv: Sequence[str]) -> int:
    """A bare lockstep "plant": what plant_node's lockstep protocol costs in rclpy, without physics.

    Publishes state k (one JointState per arm with position, velocity and effort of every joint
    of the arm, an Odometry, a Clock, stamped k * dt, messages built once) and publishes state
    k + 1 as soon as every arm's effort command arrived; stops after state ``--steps``. State 0
    is published again every 0.2 s until the first command. Arms and joint names from the
    system ``--config`` (plant_node's message sizes), else ``--arms``/``--dof``. Like
    plant_node, a topic without subscribers is not published (``--publish-all`` publishes it
    anyway, as this helper did before), and the state publishers have its QoS (reliable,
    keep-last ``--depth`` 1000; the command subscriptions reliable, keep-last 10).
    """
    p = argparse.ArgumentParser(prog="_bench_ros.py stepper")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--dt-ns", type=int, default=1_000_000)
    p.add_argument("--executor", choices=("single", "events"), default="events")
    p.add_argument("--config", default=None, help="system YAML: arms and joint names as plant_node has them")
    p.add_argument("--arms", default="arm1,arm2")
    p.add_argument("--dof", default="3", help="joints per arm: one number, or one per arm")
    p.add_argument("--publish-all", action="store_true", help="also publish topics nobody subscribes to")
    p.add_argument("--depth", type=int, default=1000,
                   help="history depth of the state publishers (plant_node's PUBLISH_QOS: reliable, keep-last 1000)")
    a = p.parse_args(argv)
    layout = _layout_from_args(a.config, a.arms, a.dof)
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("bench_stepper")
    arms = [arm for arm, _ in layout]
    js_pubs = [node.create_publisher(JointState, f"/{arm}/joint_states", qos(a.depth)) for arm in arms]
    odom_pub = node.create_publisher(Odometry, "/object/state", qos(a.depth))
    clock_pub = node.create_publisher(Clock, "/clock", qos(a.depth))
    js = [JointState(name=list(joints)) for _, joints in layout]
    odom, clock = Odometry(), Clock()
    odom.header.frame_id, odom.child_frame_id = "world", "object"
    tails = [[0.2] * (len(joints) - 1) for _, joints in layout]
    # subscription counts read from the rcl handles, as plant_node does
    counts = [pub.handle.get_subscription_count for pub in (*js_pubs, odom_pub, clock_pub)]
    if a.publish_all:
        counts = [lambda: 1] * len(counts)
    state = {"k": 0, "fresh": [False] * len(arms), "started": False, "done": False}

    def publish() -> None:
        sec, nsec = divmod(state["k"] * a.dt_ns, 1_000_000_000)
        for i, (pub, m) in enumerate(zip(js_pubs, js)):
            if counts[i]():
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                m.position = m.velocity = m.effort = [0.1 * state["k"], *tails[i]]
                pub.publish(m)
        if counts[-2]():
            odom.header.stamp.sec, odom.header.stamp.nanosec = sec, nsec
            odom_pub.publish(odom)
        if counts[-1]():
            clock.clock.sec, clock.clock.nanosec = sec, nsec
            clock_pub.publish(clock)

    def command(i: int):
        def cb(msg: Float64MultiArray) -> None:
            state["started"] = True
            state["fresh"][i] = True
            if all(state["fresh"]) and not state["done"]:
                state["fresh"] = [False] * len(arms)
                state["k"] += 1
                publish()
                if state["k"] >= a.steps:
                    state["done"] = True
        return cb

    for i, arm in enumerate(arms):
        node.create_subscription(Float64MultiArray, f"/{arm}/effort_commands", command(i), qos(10))
    node.create_timer(0.2, lambda: None if state["started"] else publish())
    if a.executor == "events":
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    print(json.dumps({"ready": node.get_name()}), flush=True)
    try:
        publish()
        while not state["done"]:
            executor.spin_once(timeout_sec=0.1)
        for pub in (*js_pubs, odom_pub, clock_pub):  # the last state reaches the controller
            from rclpy.duration import Duration
            pub.wait_for_all_acked(Duration(seconds=2.0))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            executor.shutdown()
        except Exception:  # noqa: BLE001
            pass
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


CONTROL_TOPICS = ("/arm1/joint_states", "/arm2/joint_states", "/arm1/effort_commands", "/arm2/effort_commands",
                  "/object/internal_wrench", "/object/state", "/clock")


def _publish_main(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="_bench_ros.py publish")
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--depth", type=int, default=1000)
    p.add_argument("--match-timeout", type=float, default=30.0)
    a = p.parse_args(argv)
    import numpy as np
    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    types = {"/arm1/joint_states": JointState, "/arm2/joint_states": JointState,
             "/arm1/effort_commands": Float64MultiArray, "/arm2/effort_commands": Float64MultiArray,
             "/object/internal_wrench": WrenchStamped, "/object/state": Odometry, "/clock": Clock}
    pubs = {t: node.create_publisher(types[t], t, qos(a.depth)) for t in CONTROL_TOPICS}
    counts = {t: 0 for t in CONTROL_TOPICS}
    try:
        wait_matched(executor, pubs.values(), timeout=a.match_timeout, what="publisher")
        print(json.dumps({"ready": sorted(pubs)}), flush=True)
        rng = np.random.default_rng(0)
        js = {arm: JointState(name=[f"{arm}_joint{i}" for i in (1, 2, 3)]) for arm in ("arm1", "arm2")}
        n = int(round(a.rate * a.duration))
        period = 1.0 / a.rate
        t0 = time.perf_counter()
        late = 0
        for k in range(n):
            target = t0 + k * period
            now = time.perf_counter()
            if target > now:
                time.sleep(target - now)
            elif now - target > 0.005:
                late += 1
            sec, nsec = divmod(k * 1_000_000, 1_000_000_000)  # stamp = k ms
            v = rng.standard_normal(6).tolist()
            for arm, m in js.items():
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                m.position, m.velocity, m.effort = v[:3], v[3:], v[:3]
                pubs[f"/{arm}/joint_states"].publish(m)
                counts[f"/{arm}/joint_states"] += 1
            for arm in ("arm1", "arm2"):
                pubs[f"/{arm}/effort_commands"].publish(Float64MultiArray(data=v[:3]))
                counts[f"/{arm}/effort_commands"] += 1
            w = WrenchStamped()
            w.header.stamp.sec, w.header.stamp.nanosec = sec, nsec
            w.header.frame_id = "world"
            w.wrench.force.x, w.wrench.force.y, w.wrench.torque.z = v[:3]
            pubs["/object/internal_wrench"].publish(w)
            counts["/object/internal_wrench"] += 1
            o = Odometry()
            o.header.stamp.sec, o.header.stamp.nanosec = sec, nsec
            o.header.frame_id, o.child_frame_id = "world", "object"
            o.pose.pose.position.x, o.pose.pose.orientation.w = v[0], 1.0
            pubs["/object/state"].publish(o)
            counts["/object/state"] += 1
            c = Clock()
            c.clock.sec, c.clock.nanosec = sec, nsec
            pubs["/clock"].publish(c)
            counts["/clock"] += 1
        wall = time.perf_counter() - t0
        acked = all(pub.wait_for_all_acked(Duration(seconds=10.0)) for pub in pubs.values())
        print(json.dumps({"published": counts, "wall_s": wall, "late_ticks": late, "all_acked": acked,
                          "achieved_rate_hz": n / wall if wall > 0 else 0.0}), flush=True)
        return 0
    except BenchError as exc:
        print(json.dumps({"error": str(exc), "published": counts}), flush=True)
        return 1
    except KeyboardInterrupt:
        print(json.dumps({"error": "interrupted", "published": counts}), flush=True)
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def read_json_lines(text: str) -> list[dict[str, Any]]:
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                pass
    return out


def wait_ready(proc: Proc, timeout: float = DISCOVERY_TIMEOUT) -> dict[str, Any]:
    """Wait for a helper process's ``{"ready": ...}`` line."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for obj in read_json_lines(proc.stdout()):
            if "ready" in obj:
                return obj
            if "error" in obj:
                raise BenchError(f"{proc.name}: {obj['error']}")
        if not proc.running():
            break
        time.sleep(0.05)
    raise BenchError(f"{proc.name} did not get ready within {timeout:g} s: {proc.describe()}")


def helper_cmd(mode: str, *args: Any) -> list[str]:
    return [sys.executable, str(Path(__file__).resolve()), mode, *map(str, args)]


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    modes = {"echo": _echo_main, "publish": _publish_main, "stepper": _stepper_main}
    if len(sys.argv) < 2 or sys.argv[1] not in modes:
        print(f"usage: {sys.argv[0]} {{{','.join(modes)}}} [options]", file=sys.stderr)
        sys.exit(2)
    sys.exit(modes[sys.argv[1]](sys.argv[2:]))
