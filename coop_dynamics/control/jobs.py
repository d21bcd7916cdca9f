"""The id_node's slow jobs, off the control path: a reference's closed-chain IK and the capacity report.

They run in one worker process (``concurrent.futures.ProcessPoolExecutor``, started at the first
job, ``spawn`` start method: the node's process has DDS threads, which ``fork`` must not copy),
at nice +10 and with SIGINT ignored (the node ends it), so they never hold the node's GIL while
joint states are served. If the worker process cannot start or dies, the jobs run in a thread of
this process from then on (:attr:`JobRunner.in_process` says so).

Results travel as ``(ok, value)``: an exception travels as its text (some of the library's
exception classes do not survive pickling), raised here as :class:`JobError`.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Sequence

import numpy as np

from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik
from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.dynamics.trajectory import ObjectPath
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.load.report import capacity_report
from coop_dynamics.model.system import System


class JobError(Exception):
    """A reference or capacity job failed; the message is the library's."""


def ik_job(system: System, path: ObjectPath, q_start: np.ndarray, max_condition: float) -> Trajectory:
    """The joint trajectory of an object path (closed-chain IK from ``q_start``)."""
    return closed_chain_ik(system, path, q_start, max_condition=max_condition)


#: what a worker imports before its first job (the node adds its own job modules: :class:`JobRunner`'s ``warm``)
WARM_MODULES = (
    "coop_dynamics.dynamics.inverse_kinematics",
    "coop_dynamics.load.capacity",
    "coop_dynamics.load.report",
    "coop_dynamics.load.time_optimal",
)


def warm_job(*modules: str) -> str:
    """Import ``modules`` (default :data:`WARM_MODULES`): the worker's first real job then pays nothing for them."""
    import importlib

    for name in modules or WARM_MODULES:
        importlib.import_module(name)
    return "warm"


JOBS: dict[str, Callable[..., Any]] = {"ik": ik_job, "capacity": capacity_report, "warm": warm_job}


def run_job(job: str | Callable[..., Any], *args: Any) -> tuple[bool, Any]:
    """``(True, result)`` or ``(False, message)`` of one job: a name of :data:`JOBS` or a
    module-level function (the worker imports it by name)."""
    try:
        return True, (JOBS[job] if isinstance(job, str) else job)(*args)
    except (CoopDynamicsError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return False, str(exc)


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # one kernel thread: a capacity query's trajectory must not take the control loop's core
    os.environ["COOP_DYNAMICS_THREADS"] = "1"
    try:
        os.nice(10)  # below the control path on a machine with few cores
    except OSError:
        pass


def _lower_priority(pool: ProcessPoolExecutor) -> None:
    """nice +10 for the pool's processes from the moment they exist: a spawned interpreter imports numpy,
    scipy, rclpy and the package (1-3 s of CPU) before its initializer runs, and at a node's start that
    would compete with the node's own first sets (_worker_init's os.nice comes too late for that)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            os.setpriority(os.PRIO_PROCESS, proc.pid, max(os.getpriority(os.PRIO_PROCESS, proc.pid), 10))
        except (OSError, AttributeError, TypeError):  # gone already, or not POSIX
            pass


class JobRunner:
    """Runs jobs one at a time, in the worker process (or, if it fails, in a thread here)."""

    def __init__(self, on_fallback: Callable[[str], None] | None = None, warm: bool | Sequence[str] = True) -> None:
        """``warm``: start the worker process now, with the imports of its jobs (a spawned interpreter takes
        1-3 s to import numpy, scipy and the package), so the first reference is not kept waiting for it;
        True imports :data:`WARM_MODULES`, a sequence of module names those too (e.g. the node's job module)."""
        self._pool: ProcessPoolExecutor | None = None
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="coop_jobs")
        self._lock = threading.Lock()
        self._on_fallback = on_fallback
        self.in_process = False
        self.closed = False
        extra = tuple(warm) if not isinstance(warm, bool) else ()
        self.warmed: Future | None = self.submit("warm", *WARM_MODULES, *extra) if warm else None

    def submit(self, name: str | Callable[..., Any], *args: Any) -> Future:
        """Start a job; the future's result is the job's, or :class:`JobError`."""
        out: Future = Future()
        with self._lock:
            if self.closed:
                out.set_exception(JobError("the node is shutting down"))
                return out
        self._thread.submit(self._run, out, name, args)
        return out

    def _run(self, out: Future, name: str | Callable[..., Any], args: tuple[Any, ...]) -> None:
        try:
            ok, value = self._call(name, args)
        except JobError as exc:
            out.set_exception(exc)
            return
        except Exception as exc:  # noqa: BLE001 - a bug must not end the node: the job fails
            out.set_exception(JobError(f"unexpected {type(exc).__name__}: {exc}"))
            return
        if ok:
            out.set_result(value)
        else:
            out.set_exception(JobError(value))

    def _call(self, name: str | Callable[..., Any], args: tuple[Any, ...]) -> tuple[bool, Any]:
        """In the job thread: the worker process's answer (waiting for it), or this thread's."""
        if not self.in_process:
            try:
                with self._lock:
                    if self.closed:
                        raise JobError("the node is shutting down")
                    started = self._pool is None
                    if self._pool is None:
                        self._pool = ProcessPoolExecutor(
                            max_workers=1, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init
                        )
                    pool: ProcessPoolExecutor = self._pool
                future = pool.submit(run_job, name, *args)
                if started:
                    _lower_priority(pool)
                return future.result()
            except (BrokenProcessPool, OSError, RuntimeError) as exc:
                if self.closed:
                    raise JobError("the node is shutting down") from None
                self.in_process = True
                if self._on_fallback is not None:
                    self._on_fallback(
                        f"worker process failed ({exc!r}); IK and capacity now run in a thread of this process"
                    )
        return run_job(name, *args)

    def close(self) -> None:
        """End the worker now (a running job is abandoned) and refuse new jobs."""
        with self._lock:
            self.closed = True
            pool = self._pool
        self._thread.shutdown(wait=False, cancel_futures=True)
        if pool is None:
            return
        # ProcessPoolExecutor.shutdown waits for a running job (an IK can take seconds);
        # Python >= 3.14 has terminate_workers(), before it the processes are ended directly
        terminate = getattr(pool, "terminate_workers", None)
        if terminate is not None:
            terminate()
            return
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(timeout=2.0)
            if p.is_alive():
                p.kill()
