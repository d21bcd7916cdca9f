"""Helpers for tests that start ROS 2 processes and talk to them.

There is no launch_testing on PyPI, so this is the project's small replacement, on the process
harness the benchmarks share (:mod:`testing.processes`: install paths, start, stop). The fixtures in
``test/ros/conftest.py`` wrap it; tests may also import it directly (``import launch_utils``;
test/conftest.py puts this folder on sys.path).

Isolation (set up by test/conftest.py before any ``rclpy.init``): every test process holds its
own ``ROS_DOMAIN_ID`` in 1..101 (:func:`allocate_domain_id`, a lock file per id, so parallel
pytest workers and parallel pytest runs on one machine never share one; 0 is left to people),
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a private ``ROS_LOG_DIR``. Started processes
inherit them.

Waiting: discovery of a late joiner can take 2.5 s or more, so never sleep a fixed time: wait
for matching (:func:`wait_for_subscriber`, :func:`wait_for_publisher`,
:func:`wait_for_service`) and for data (:func:`wait_for`), which spin an executor with
``spin_once(timeout_sec=0.05)``. ``spin_until_future_complete`` leaks in rclpy 7.1.6: never
use it; :func:`call_service` is the replacement.

Nothing here imports rclpy at module level: the domain allocation runs without ROS.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

from testing import domain_ids
from testing.processes import (  # noqa: F401 (re-exported)
    PACKAGE,
    REPO_ROOT,
    STOP_TIMEOUT,
    Process,
    ProcessGroup,
    executable_path,
    fastdds_shm_clean,
    install_prefix,
    share_path,
)

#: ROS domain ids handed to test processes; 0 (everybody's default) is never used.
DOMAIN_ID_MIN = 1
DOMAIN_ID_MAX = 101

#: Default timeouts, seconds. Discovery of a late joiner takes up to ~2.6 s on these machines.
DISCOVERY_TIMEOUT = 10.0


# --------------------------------------------------------------------------------------------
# Where the installed package is, processes: the shared harness (testing.processes)
# --------------------------------------------------------------------------------------------


def robot_description_config(folder: Path, name: str = "urdf_two_arms.yaml") -> tuple[Path, Path]:
    """The installed config ``name`` with its arms' ``urdf: {file: ...}`` turned into ``source: robot_description``
    (written to ``folder``), and the URDF file it named (one for every arm)."""
    import yaml

    config = share_path("config", name)
    d = yaml.safe_load(config.read_text())
    files = {arm["urdf"].pop("file") for arm in d["arms"]}
    for arm in d["arms"]:
        arm["urdf"]["source"] = "robot_description"
    assert len(files) == 1, files
    out = Path(folder) / f"from_topic_{name}"
    out.write_text(yaml.safe_dump(d))
    return out, config.parent / files.pop()


# --------------------------------------------------------------------------------------------
# ROS domain ids: one per test process, machine-wide
# --------------------------------------------------------------------------------------------


def allocate_domain_id(start: Optional[int] = None) -> int:
    """Reserve a ROS domain id in [DOMAIN_ID_MIN, DOMAIN_ID_MAX] for this process.

    The id is reserved by ROS's domain_coordinator (:mod:`testing.domain_ids`, shared with the
    benchmarks) until :func:`release_domain_id` or the end of the process, so no other process using
    it (another xdist worker, another pytest run, a benchmark) gets it meanwhile.

    Args:
        start: where to begin the search (default: derived from the pid and the xdist worker).

    Raises:
        RuntimeError: every id in the range is held.
    """
    if start is None:
        worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
        worker_index = int(worker[2:]) if worker[2:].isdigit() else 0
        start = os.getpid() + 37 * worker_index
    domain_id = domain_ids.reserve_in_range(DOMAIN_ID_MIN, DOMAIN_ID_MAX, start)
    if domain_id is None:
        raise RuntimeError(
            f"all ROS domain ids {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX} are held by other test processes "
            "(domain_coordinator ports 32768 + id)"
        )
    return domain_id


release_domain_id = domain_ids.release_domain
held_domain_ids = domain_ids.held_domains


# --------------------------------------------------------------------------------------------
# Processes
# --------------------------------------------------------------------------------------------


def format_ros_value(value: Any) -> str:
    """A Python value as a ``-p name:=value`` parameter value (YAML syntax)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(format_ros_value(v) for v in value) + "]"
    if isinstance(value, str):
        return value
    return repr(value)


class NodeProcess(Process):
    """A process started by :class:`ProcessLauncher` (:class:`testing.processes.Process`: own session,
    output in ``stdout_path`` / ``stderr_path``, :meth:`describe` for a failure message, :meth:`stop`)."""

    def wait_for_output(self, text: str, timeout: float = DISCOVERY_TIMEOUT, stream: str = "any") -> bool:
        """Wait until ``text`` appears in stdout/stderr ('stdout', 'stderr' or 'any'), spinning the test's
        executor meanwhile. Returns False on timeout, or as soon as the process has exited without printing it.
        """

        def seen() -> bool:
            out = ""
            if stream in ("stdout", "any"):
                out += self.stdout()
            if stream in ("stderr", "any"):
                out += self.stderr()
            return text in out

        wait_for(lambda: seen() or not self.is_running(), timeout)
        return seen()


class ProcessLauncher(ProcessGroup):
    """Starts processes for one test and stops them all at its end (see conftest's fixtures).

    Args:
        log_dir: where the stdout/stderr files go (the fixture uses the test's tmp_path).
    """

    def __init__(self, log_dir: Path) -> None:
        super().__init__(log_dir, NodeProcess)

    def start_process(
        self,
        cmd: Sequence[str],
        *,
        name: Optional[str] = None,
        env: Optional[Mapping[str, Optional[str]]] = None,
        cwd: Optional[os.PathLike] = None,
    ) -> NodeProcess:
        """Start ``cmd`` in its own session with this test's environment.

        Args:
            cmd: the command (e.g. ``[sys.executable, '-c', SCRIPT]``).
            name: label for logs (default: the basename of cmd[0]).
            env: variables to set on top of os.environ (which already holds the test's
                ROS_DOMAIN_ID etc.); a value of None removes the variable.
            cwd: working directory (default: the current one).
        """
        name = name or Path(cmd[0]).name
        label = f"{self.started:02d}_" + re.sub(r"[^A-Za-z0-9_.-]", "_", name)
        return self.spawn(name, cmd, f"{label}.stdout.txt", f"{label}.stderr.txt", env=env, cwd=cwd)

    def start_node(
        self,
        executable_name: str,
        args: Sequence[str] = (),
        ros_args: Sequence[str] = (),
        *,
        parameters: Optional[Mapping[str, Any]] = None,
        remappings: Optional[Mapping[str, str]] = None,
        env: Optional[Mapping[str, Optional[str]]] = None,
        name: Optional[str] = None,
    ) -> NodeProcess:
        """Start the INSTALLED executable ``<install prefix>/lib/coop_dynamics/<executable_name>``.

        The command is ``<exe> *args [--ros-args *ros_args -p k:=v... -r from:=to...]``.

        Args:
            executable_name: e.g. 'id_node' (as in ``ros2 run coop_dynamics id_node``).
            args: arguments before ``--ros-args``.
            ros_args: raw ROS arguments (e.g. ``['--params-file', path, '-p', 'rate:=100.0']``).
            parameters: convenience: each becomes ``-p name:=value``.
            remappings: convenience: each becomes ``-r from:=to``.
            env: extra environment (see :meth:`start_process`).
            name: label for logs (default: executable_name).

        Raises:
            FileNotFoundError: the executable is not installed (run scripts/setup.sh).
        """
        exe = executable_path(executable_name)
        if not exe.exists():
            raise FileNotFoundError(
                f"{exe} does not exist: build and install the package with scripts/setup.sh "
                f"(install prefix from COOP_INSTALL_PREFIX={os.environ.get('COOP_INSTALL_PREFIX')!r})"
            )
        ros = list(ros_args)
        for key, value in (parameters or {}).items():
            ros += ["-p", f"{key}:={format_ros_value(value)}"]
        for src, dst in (remappings or {}).items():
            ros += ["-r", f"{src}:={dst}"]
        cmd = [str(exe), *args]
        if ros:
            cmd += ["--ros-args", *ros]
        return self.start_process(cmd, name=name or executable_name, env=env)

    def stop_all(self, timeout: float = STOP_TIMEOUT, report: bool = True) -> None:
        """Stop every process (newest first). With ``report``, print each one's output; pytest
        shows it under "Captured stdout teardown" when the test failed."""
        super().stop_all(timeout, (lambda proc: print(proc.describe())) if report else None)


# --------------------------------------------------------------------------------------------
# Waiting (spinning an executor)
# --------------------------------------------------------------------------------------------

#: The executor wait_for spins when none is given; set by :class:`RosTestNode`.
_default_executor: Any = None


def wait_for(
    predicate: Callable[[], bool], timeout: float = DISCOVERY_TIMEOUT, *, executor: Any = None, period: float = 0.05
) -> bool:
    """Spin until ``predicate()`` is true or ``timeout`` seconds pass.

    Spins ``executor`` (default: the one of the current ``ros_node`` fixture) with
    ``spin_once(timeout_sec=period)``, so subscription callbacks run meanwhile; with no
    executor at all it sleeps ``period`` between checks.

    Returns:
        True if the predicate became true, False on timeout (``assert wait_for(...), msg``).
    """
    ex = executor if executor is not None else _default_executor
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        if ex is not None:
            ex.spin_once(timeout_sec=min(period, remaining))
        else:
            time.sleep(min(period, remaining))


def wait_for_subscriber(pub: Any, n: int = 1, timeout: float = DISCOVERY_TIMEOUT, *, executor: Any = None) -> bool:
    """Wait until publisher ``pub`` is matched by at least ``n`` subscriptions."""
    return wait_for(lambda: pub.get_subscription_count() >= n, timeout, executor=executor)


def wait_for_publisher(sub: Any, n: int = 1, timeout: float = DISCOVERY_TIMEOUT, *, executor: Any = None) -> bool:
    """Wait until subscription ``sub`` is matched by at least ``n`` publishers."""
    return wait_for(lambda: sub.get_publisher_count() >= n, timeout, executor=executor)


def wait_for_service(client: Any, timeout: float = DISCOVERY_TIMEOUT, *, executor: Any = None) -> bool:
    """Wait until the service of ``client`` is available."""
    return wait_for(client.service_is_ready, timeout, executor=executor)


def call_service(
    client: Any, request: Any, timeout: float = DISCOVERY_TIMEOUT, *, executor: Any = None, resend_after: float = 5.0
) -> Any:
    """Call a service and spin until the answer (instead of spin_until_future_complete).

    A request unanswered after ``resend_after`` seconds is sent again (every service the tests
    call is idempotent: parameters, capacity queries): right after ``wait_for_service`` the
    client knows the request topic is matched, but the server may not yet have matched the
    client's response reader, and Fast DDS then drops the response ("failed to send response
    (timeout): client will not receive response", seen once on a loaded machine).

    Raises:
        TimeoutError: no answer within ``timeout`` seconds.
    """
    deadline = time.monotonic() + timeout
    while True:
        future = client.call_async(request)
        wait = max(0.0, min(resend_after, deadline - time.monotonic()))
        if wait_for(future.done, wait, executor=executor):
            return future.result()
        try:
            client.remove_pending_request(future)
        except Exception:  # noqa: BLE001 - best effort clean-up
            pass
        if time.monotonic() >= deadline:
            raise TimeoutError(f"no answer from service {client.srv_name!r} within {timeout} s")


def parameter_value(value: Any) -> Any:
    """A Python str, float or list of floats as an ``rcl_interfaces/ParameterValue`` (SetParameters)."""
    from rcl_interfaces.msg import ParameterType, ParameterValue

    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    if isinstance(value, (list, tuple)):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[float(v) for v in value])
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))


def plain_parameter(v: Any) -> Any:
    """The Python value of an ``rcl_interfaces/ParameterValue`` (GetParameters); None if unset or another type."""
    from rcl_interfaces.msg import ParameterType

    return {
        ParameterType.PARAMETER_STRING: lambda: v.string_value,
        ParameterType.PARAMETER_DOUBLE: lambda: v.double_value,
        ParameterType.PARAMETER_INTEGER: lambda: v.integer_value,
        ParameterType.PARAMETER_BOOL: lambda: v.bool_value,
        ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: list(v.double_array_value),
    }.get(v.type, lambda: None)()


# --------------------------------------------------------------------------------------------
# The test's own node
# --------------------------------------------------------------------------------------------


class RosTestNode:
    """An rclpy context + node + SingleThreadedExecutor for a test (the ``ros_node`` fixture).

    Attributes of the rclpy node are available directly (``ros_node.create_subscription``).
    While it exists, :func:`wait_for` and friends spin its executor by default.

    Args:
        name: node name.
        domain_id: ROS domain (default: ``$ROS_DOMAIN_ID``, i.e. the test process's own).
    """

    def __init__(self, name: str = "coop_test", domain_id: Optional[int] = None) -> None:
        global _default_executor
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        # No rclpy signal handlers: Ctrl-C must reach pytest, not shut the context.
        rclpy.init(args=[], context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(_node_name(name), context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._previous_default = _default_executor
        if domain_id is None:
            _default_executor = self.executor

    def __getattr__(self, item: str) -> Any:
        return getattr(self.node, item)

    def wait_for(self, predicate: Callable[[], bool], timeout: float = DISCOVERY_TIMEOUT) -> bool:
        return wait_for(predicate, timeout, executor=self.executor)

    def wait_for_subscriber(self, pub: Any, n: int = 1, timeout: float = DISCOVERY_TIMEOUT) -> bool:
        return wait_for_subscriber(pub, n, timeout, executor=self.executor)

    def wait_for_publisher(self, sub: Any, n: int = 1, timeout: float = DISCOVERY_TIMEOUT) -> bool:
        return wait_for_publisher(sub, n, timeout, executor=self.executor)

    def wait_for_service(self, client: Any, timeout: float = DISCOVERY_TIMEOUT) -> bool:
        return wait_for_service(client, timeout, executor=self.executor)

    def call_service(self, client: Any, request: Any, timeout: float = DISCOVERY_TIMEOUT) -> Any:
        return call_service(client, request, timeout, executor=self.executor)

    def collect(self, msg_type: Any, topic: str, qos: Any = 10) -> tuple[list, Any]:
        """Subscribe to ``topic``; every message received is appended to the returned list.

        Returns:
            ``(messages, subscription)``; e.g. ``msgs, sub = ros_node.collect(String, 'chatter')``
            then ``ros_node.wait_for_publisher(sub)`` and ``ros_node.wait_for(lambda: msgs)``.
        """
        received: list = []
        sub = self.node.create_subscription(msg_type, topic, received.append, qos)
        return received, sub

    def shutdown(self) -> None:
        """Destroy the node and shut the context down (the fixture's teardown)."""
        global _default_executor
        if _default_executor is self.executor:
            _default_executor = self._previous_default
        try:
            self.executor.shutdown(timeout_sec=1.0)
        finally:
            try:
                self.node.destroy_node()
            finally:
                self.context.try_shutdown()


def _node_name(text: str) -> str:
    """A valid ROS node name made from ``text`` (e.g. a test name)."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", text).strip("_") or "coop_test"
    if not re.match(r"[A-Za-z_]", name[0]):
        name = "n_" + name
    return name[:60]


def sanitize_topic(text: str) -> str:
    """A valid topic token from ``text`` (letters, digits, underscores)."""
    return _node_name(text)


__all__ = [
    "DISCOVERY_TIMEOUT",
    "DOMAIN_ID_MAX",
    "DOMAIN_ID_MIN",
    "NodeProcess",
    "ProcessLauncher",
    "REPO_ROOT",
    "RosTestNode",
    "allocate_domain_id",
    "call_service",
    "executable_path",
    "fastdds_shm_clean",
    "format_ros_value",
    "held_domain_ids",
    "install_prefix",
    "release_domain_id",
    "sanitize_topic",
    "share_path",
    "wait_for",
    "wait_for_publisher",
    "wait_for_service",
    "wait_for_subscriber",
]
