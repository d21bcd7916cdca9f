"""Shared helpers of the ROS benchmarks (bench_nodes.py, bench_recorder.py, soak_id_node.py, ...).

The helper processes the benchmarks start (``echo``, ``stepper``, ``publish``) are ``_bench_helpers.py``
(:func:`helper_cmd`); starting and stopping processes is the harness the tests use too
(:mod:`testing.processes`, :mod:`testing.domain_ids`).

Isolation: a benchmark reserves a ROS domain id in 80..101 (:func:`acquire_domain`, the reservation the
test harness uses, so a benchmark never shares a domain with a running test or another benchmark), sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a private ``ROS_LOG_DIR``, and starts the installed
executables in their own sessions; :class:`Processes` stops them (SIGINT to the group, then SIGKILL and
``fastdds shm clean``) on every way out.
"""

from __future__ import annotations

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
if str(ROOT) not in sys.path:  # the shared harness (testing/) and the source tree
    sys.path.insert(0, str(ROOT))

from testing import domain_ids  # noqa: E402
from testing import processes as harness  # noqa: E402

PACKAGE = "coop_dynamics"
DOMAIN_MIN, DOMAIN_MAX = 80, 101
DISCOVERY_TIMEOUT = 15.0
#: id_node's ROS arguments that put issue 25's torque guard out of the way: the benchmark drivers' states stand
#: still while the reference moves, so the task-space PD soon asks for more than the default 2x stall and every set
#: was refused (bench_nodes: 0 of 1500 answered; soak_id_node: 19548 of 19596 refused; bench_capacity_load:
#: 0 commands/s). The benchmarks time the control path, publish included, not the guard.
UNGUARDED = ("-p", "max_torque_ratio:=1000000.0")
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
    return harness.install_prefix()


def executable(name: str) -> Path:
    """``<install>/lib/coop_dynamics/<name>``; BenchError with the fix if it is not there."""
    path = harness.executable_path(name)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise BenchError(
            f"installed executable {path} not found: build the package first "
            f"(scripts/setup.sh, then source scripts/env.sh)"
        )
    return path


def installed_config(name: str = "paper.yaml") -> Path:
    path = harness.share_path("config", name)
    if not path.is_file():
        raise BenchError(f"installed config {path} not found: run scripts/setup.sh")
    return path


# ------------------------------------------------------------------------------ isolation
def acquire_domain(requested: int | None = None) -> int:
    """Reserve and return a ROS domain id (``requested``, or the first free one in 80..101).

    The reservation is the test harness's (:mod:`testing.domain_ids`), so a benchmark never shares a
    domain with a running test or another benchmark.
    """
    if requested is not None and not 0 <= requested <= 101:
        raise BenchError(f"--domain {requested}: use 0..101 (80..101 for benchmarks)")
    d = (
        domain_ids.reserve_domain([requested])
        if requested is not None
        else domain_ids.reserve_in_range(DOMAIN_MIN, DOMAIN_MAX)
    )
    if d is None:
        raise BenchError(
            f"ROS domain {'id ' + str(requested) if requested is not None else 'ids 80..101'} held by another process"
        )
    return d


def setup_environment(domain: int) -> Path:
    """Environment of this process and its children (:func:`testing.processes.isolate_ros`); returns the
    log folder (ROS_LOG_DIR is its ``ros_log``)."""
    log_dir = Path(tempfile.mkdtemp(prefix="coop_bench_"))
    harness.isolate_ros(domain, log_dir / "ros_log")
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    os.environ["PYTHONUNBUFFERED"] = "1"
    return log_dir


def cleanup(log_dir: Path, keep: bool) -> None:
    """Remove a benchmark's log folder (kept, and named, when asked or after a failure)."""
    if keep:
        print(f"logs kept in {log_dir}")
    else:
        shutil.rmtree(log_dir, ignore_errors=True)


shm_clean = harness.fastdds_shm_clean


# ------------------------------------------------------------------------------ processes
class Proc(harness.Process):
    """One process (:class:`testing.processes.Process`: own session, ``running()``, ``stdout()``,
    ``describe()``, ``stop()``); output in ``<log_dir>/<name>.{out,err}``, working directory the repository
    root; ``options``: ``stdin=subprocess.PIPE`` for a helper fed line by line."""

    def __init__(
        self, name: str, cmd: Sequence[Any], log_dir: Path, env: dict[str, str] | None = None, **options: Any
    ) -> None:
        # the wheels' bootstrap re-executes the child with LD_LIBRARY_PATH set (same pid): not skipped
        super().__init__(
            name,
            cmd,
            Path(log_dir) / f"{name}.out",
            Path(log_dir) / f"{name}.err",
            cwd=str(ROOT),
            env={"_ROS_WHEELS_BOOTSTRAP_COMPLETE": None, **(env or {})},
            **options,
        )


class Processes(harness.ProcessGroup):
    """Context manager: processes started through it are all stopped on exit (any exit, atexit too)."""

    def __init__(self, log_dir: Path) -> None:
        super().__init__(log_dir, Proc)
        atexit.register(self.stop_all)

    def start(self, name: str, cmd: Sequence[Any], env: dict[str, str] | None = None) -> Proc:
        """Start ``cmd`` (this process's environment, updated with ``env``)."""
        proc = Proc(name, cmd, self.log_dir, env)
        self.processes.append(proc)
        self.started += 1
        return proc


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
        out["git_head"] = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            [
                "git",
                "-C",
                str(ROOT),
                "status",
                "--porcelain",
                "--untracked-files=no",
                "--",
                "coop_dynamics",
                "msg_adapters",
            ],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout
        out["work_tree_dirty"] = bool(dirty.strip())
    except (OSError, subprocess.TimeoutExpired):
        pass
    site = list((install_prefix() / "lib").glob("python3*/site-packages"))
    files = [
        ("id_node", ("nodes", "id_node.py")),
        ("plant_node", ("nodes", "plant_node.py")),
        ("recorder_node", ("nodes", "recorder_node.py")),
    ]
    for base in site:  # the compiled kernels the nodes run (one name per extension module)
        files += [
            (f.name.split(".")[0], ("dynamics", f.name))
            for f in sorted((base / PACKAGE / "dynamics").glob("_*kernel*.so"))
        ]
    for name, parts in files:
        for base in site:
            f = base.joinpath(PACKAGE, *parts)
            if f.is_file():
                out[name] = {
                    "sha256": hashlib.sha256(f.read_bytes()).hexdigest()[:12],
                    "mtime": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(f.stat().st_mtime)),
                }
    return out


def fingerprint_line(fp: dict[str, Any]) -> str:
    nodes = ", ".join(f"{k} {v['sha256']} ({v['mtime']})" for k, v in fp.items() if isinstance(v, dict))
    return (
        f"measured: git {fp.get('git_head', '?')}{' + uncommitted changes' if fp.get('work_tree_dirty') else ''}; "
        f"installed {nodes}"
    )


def run_record(domain: int, log_dir: Path, **fields: Any) -> dict[str, Any]:
    """A benchmark's results record: its ``domain``, ``fields``, the machine's load (``uptime_before``) and the
    installed code's fingerprint; the header line every benchmark prints (domain, logs, load, code) is printed here."""
    res: dict[str, Any] = {
        "domain": domain,
        **fields,
        "uptime_before": uptime_line(),
        "fingerprint": install_fingerprint(),
    }
    print(
        f"domain {domain}, logs in {log_dir}\n{res['uptime_before']}\n{fingerprint_line(res['fingerprint'])}",
        flush=True,
    )
    return res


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
    """Reliable, keep-last ``depth`` (transient local if ``latched``): the nodes' own (coop_dynamics.nodes.qos)."""
    from coop_dynamics.nodes.qos import reliable_qos

    return reliable_qos(depth, latched)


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


def batched_subscription(
    node: Any,
    msg_type: Any,
    topic: str,
    callback: Callable[..., None],
    qos_profile: Any,
    batch: int = 64,
    with_info: bool = False,
) -> Any:
    """A subscription whose callback also takes up to ``batch - 1`` more queued messages.

    One rclpy executor wake-up per message (it rebuilds its wait set every time) costs more
    than the callback itself; taking what is already queued keeps the benchmark's own receive
    side cheap (the recorder_node does the same). Falls back to one message per wake-up if
    this rclpy has no ``handle.take_message``. With ``with_info`` the callback gets
    ``(msg, info)``: rclpy's message info dict (``received_timestamp``, ``source_timestamp``:
    ns on the system clock, set by the middleware on reception / by the publisher).
    """
    from coop_dynamics.nodes.rclpy_compat import take_queued_with_info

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
                ok, taken = take_queued_with_info(sub)  # the package's queue drain
            except Exception:  # noqa: BLE001 - destroyed meanwhile
                return
            if not ok or taken is None:
                return
            if with_info:
                callback(taken[0], taken[1])
            else:
                callback(taken[0])

    sub = node.create_subscription(msg_type, topic, cb, qos_profile)
    holder.append(sub)
    return sub


def wait_matched(
    executor: Any,
    pubs: Iterable[Any] = (),
    subs: Iterable[Any] = (),
    timeout: float = DISCOVERY_TIMEOUT,
    procs: Iterable[Proc] = (),
    what: str = "",
) -> None:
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
    return {
        "n": int(a.size),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "mean": float(a.mean()),
    }


def fmt(v: Any, digits: int = 3) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        if v != 0 and (abs(v) >= 1e5 or abs(v) < 10**-digits):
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


def reference_message(
    system: Any, move_duration: float = 1.0, hold: float = 0.5, sample_dt: float = 0.01, bad_quaternion: bool = False
):
    """A whole-trajectory MultiDOFJointTrajectory like reference_node's default (quintic move)."""
    from coop_dynamics.io.reference_build import point_to_point_path
    from coop_dynamics.nodes.reference_node import object_reference
    from msg_adapters import reference_msg

    path = point_to_point_path(system, [0.0, -0.01, 0.0], [0.0, 0.0, 0.05], move_duration, hold, sample_dt)
    msg = reference_msg(object_reference(path))
    if bad_quaternion:
        rot = msg.points[len(msg.points) // 2].transforms[0].rotation
        rot.w *= 1.5  # norm well off 1
    return msg


# ------------------------------------------------------------------------------ helper processes (_bench_helpers.py)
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
    """The command of a helper process of ``_bench_helpers.py`` (``echo``, ``stepper``, ``publish``)."""
    return [sys.executable, str(Path(__file__).resolve().parent / "_bench_helpers.py"), mode, *map(str, args)]
