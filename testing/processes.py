"""The process harness of the tests and the benchmarks: installed executables, environment, start, stop.

Used by ``test/ros/launch_utils.py`` (:class:`ProcessLauncher`-style fixtures) and
``benchmarks/_bench_ros.py`` (``Processes``). Every process starts in its own session (process group)
with stdin closed and stdout/stderr in files; :meth:`Process.stop` sends SIGINT to the group, waits,
SIGKILLs what is left (the leader or children that outlived it) and then runs ``fastdds shm clean``,
since a killed Fast DDS participant leaves segments in /dev/shm.

No rclpy import: the pytest conftest uses this before any ``rclpy.init``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

PACKAGE = "coop_dynamics"
REPO_ROOT = Path(__file__).resolve().parents[1]

#: s: how long :meth:`Process.stop` waits for the leader after SIGINT before it SIGKILLs the group
STOP_TIMEOUT = 10.0


# ------------------------------------------------------------------------------------ install
def install_prefix() -> Path:
    """The colcon install prefix of coop_dynamics: ``$COOP_INSTALL_PREFIX`` (exported by scripts/env.sh),
    else ``<repo>/install/coop_dynamics``."""
    env = os.environ.get("COOP_INSTALL_PREFIX")
    return Path(env) if env else REPO_ROOT / "install" / PACKAGE


def executable_path(name: str) -> Path:
    """``<install prefix>/lib/coop_dynamics/<name>``: what ``ros2 run coop_dynamics <name>`` runs."""
    return install_prefix() / "lib" / PACKAGE / name


def share_path(*parts: str) -> Path:
    """``<install prefix>/share/coop_dynamics/<parts...>`` (config/, bags/, package.xml)."""
    return install_prefix().joinpath("share", PACKAGE, *parts)


# ------------------------------------------------------------------------------------ environment
def child_environment(extra: Optional[Mapping[str, Optional[str]]] = None) -> dict[str, str]:
    """This process's environment for a child: unbuffered Python, no colours, then ``extra`` on top
    (a value of None removes the variable)."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    for key, value in (extra or {}).items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = str(value)
    return env


def isolate_ros(domain_id: int, log_dir: str | os.PathLike[str]) -> None:
    """This process's (and its children's) ROS isolation: ``ROS_DOMAIN_ID``, discovery on this machine only,
    no static peers, a private ``ROS_LOG_DIR``."""
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; would conflict with the range
    os.environ.pop("ROS_STATIC_PEERS", None)
    os.environ["ROS_LOG_DIR"] = str(log_dir)
    os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")


# ------------------------------------------------------------------------------------ processes
def fastdds_shm_clean() -> None:
    """Run ``fastdds shm clean``: removes shared-memory segments left by killed processes."""
    candidate = Path(sys.executable).parent / "fastdds"
    exe = str(candidate) if candidate.exists() else shutil.which("fastdds")
    if not exe:
        return
    try:
        subprocess.run(
            [exe, "shm", "clean"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            timeout=30,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        pass


def killpg(pgid: int, sig: int) -> bool:
    """Signal a process group; False if it has no process left."""
    try:
        os.killpg(pgid, sig)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def tail(text: str, lines: int) -> str:
    """The last ``lines`` lines of ``text`` (with how many came before)."""
    parts = text.splitlines()
    if len(parts) > lines:
        parts = [f"... ({len(parts) - lines} lines before)"] + parts[-lines:]
    return "\n".join(parts)


class Process:
    """A process in its own session (process group); stdout and stderr go to ``stdout_path`` / ``stderr_path``.

    Args:
        name: label for messages.
        cmd: the command.
        stdout_path, stderr_path: the output files (created).
        env: variables on top of this process's environment (:func:`child_environment`; None removes one).
        cwd: working directory (default: the current one).
        stdin: ``subprocess.DEVNULL`` (default) or ``subprocess.PIPE`` (a helper fed line by line).
    """

    def __init__(
        self,
        name: str,
        cmd: Sequence[Any],
        stdout_path: Path,
        stderr_path: Path,
        *,
        env: Optional[Mapping[str, Optional[str]]] = None,
        cwd: Optional[os.PathLike[str] | str] = None,
        stdin: Any = subprocess.DEVNULL,
    ) -> None:
        self.name = name
        self.cmd = [str(c) for c in cmd]
        self.stdout_path, self.stderr_path = Path(stdout_path), Path(stderr_path)
        with open(self.stdout_path, "wb") as out, open(self.stderr_path, "wb") as err:
            self.popen = subprocess.Popen(
                self.cmd,
                stdin=stdin,
                stdout=out,
                stderr=err,
                env=child_environment(env),
                cwd=cwd,
                start_new_session=True,
                text=stdin == subprocess.PIPE,
            )
        self.killed = False  # True once stop() had to SIGKILL something
        self.rc: Optional[int] = None  # the exit code stop() saw

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> Optional[int]:
        """Exit code (negative: killed by that signal), None while running."""
        return self.popen.poll()

    def is_running(self) -> bool:
        return self.popen.poll() is None

    running = is_running

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace") if self.stdout_path.exists() else ""

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace") if self.stderr_path.exists() else ""

    def describe(self, lines: int = 40) -> str:
        """Name, command, status and the tails of stdout/stderr, for error messages."""
        rc = self.returncode
        status = "running" if rc is None else f"exited with {rc}"
        if self.killed:
            status += " (SIGKILLed by the harness)"
        return (
            f"process {self.name!r} (pid {self.pid}) {status}\n"
            f"  command: {' '.join(self.cmd)}\n"
            f"--- stdout ({self.stdout_path}) ---\n{tail(self.stdout(), lines)}\n"
            f"--- stderr ({self.stderr_path}) ---\n{tail(self.stderr(), lines)}"
        )

    def assert_running(self) -> None:
        """Raise AssertionError with the process output if it has exited."""
        if not self.is_running():
            raise AssertionError(self.describe())

    def send_signal(self, sig: int) -> None:
        """Send ``sig`` to the whole process group."""
        killpg(self.pid, sig)

    def wait_exit(self, timeout: float) -> Optional[int]:
        """The exit code, or None if still running after ``timeout`` s."""
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout: float = STOP_TIMEOUT, children_grace: float = 2.0) -> Optional[int]:
        """SIGINT to the process group, wait up to ``timeout``, then SIGKILL; children of the leader that
        outlive it get ``children_grace`` s, then SIGKILL. ``fastdds shm clean`` when anything had to be
        killed or died of a signal other than SIGINT. A piped stdin is closed first.

        Returns:
            The exit code (0 for a clean shutdown on SIGINT).
        """
        pgid = self.pid
        if self.popen.stdin is not None:  # a piped helper: end of input first
            try:
                self.popen.stdin.close()
            except OSError:
                pass
        if self.popen.poll() is None:
            killpg(pgid, signal.SIGINT)
            if self.wait_exit(timeout) is None:
                killpg(pgid, signal.SIGKILL)
                self.killed = True
                self.wait_exit(5.0)
        deadline = time.monotonic() + children_grace
        while killpg(pgid, 0) and time.monotonic() < deadline:  # children still exiting
            time.sleep(0.05)
        if killpg(pgid, 0):
            killpg(pgid, signal.SIGKILL)
            self.killed = True
        self.rc = self.popen.poll()
        if self.killed or (self.rc is not None and self.rc < 0 and self.rc != -signal.SIGINT):
            fastdds_shm_clean()
        return self.rc


class ProcessGroup:
    """Processes started for one test or one benchmark, all stopped by :meth:`stop_all` (newest first).

    Args:
        log_dir: where the output files go (created).
        process_class: the class of the started processes (a subclass of :class:`Process`).
    """

    def __init__(self, log_dir: Path, process_class: Callable[..., Process] = Process) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.processes: list[Any] = []  # running or not yet stopped
        self.started = 0  # how many were started (numbers the output files)
        self._process_class = process_class

    def spawn(self, name: str, cmd: Sequence[Any], stdout_name: str, stderr_name: str, **options: Any) -> Any:
        """Start ``cmd`` with its output in ``<log_dir>/<stdout_name>``, ``<log_dir>/<stderr_name>``
        (``options``: those of :class:`Process`)."""
        proc = self._process_class(name, cmd, self.log_dir / stdout_name, self.log_dir / stderr_name, **options)
        self.processes.append(proc)
        self.started += 1
        return proc

    def stop_all(self, timeout: float = STOP_TIMEOUT, report: Optional[Callable[[Any], None]] = None) -> None:
        """Stop every process (newest first); ``report(process)`` after each one's stop, if given."""
        while self.processes:
            proc = self.processes.pop()
            try:
                proc.stop(timeout=timeout)
            finally:
                if report is not None:
                    report(proc)

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop_all()
