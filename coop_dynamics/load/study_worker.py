"""What a study's worker runs: a batch of tasks against one shared context, each under a time limit.

The :class:`StudyContext` (the system, the spec without its goal list, the driver's code version,
the per-task time limit) goes to a cluster once; every batch then carries only its tasks
(:class:`~coop_dynamics.load.study.StudyTask`, a few hundred bytes each). :func:`run_context_batch`
checks that the worker runs the driver's code (:class:`WorkerMismatch` otherwise), runs each
task and returns its rows with the batch's measured wall and CPU times.

Time limit (``task_timeout_s``): a watchdog thread raises :class:`TaskTimeout` in the task's
thread when its time is up (a Python-level hang, e.g. an IK that never converges, stops at the
next bytecode) and the task becomes a ``feasible = false`` row whose reason says so. A task stuck
in compiled code cannot be interrupted: ``hard_exit`` (a Dask worker) then ends the process after
as long again, and the driver treats the task as one that killed its worker (``worker died``).
"""

from __future__ import annotations

import ctypes
import os
import threading
import time
from dataclasses import dataclass, replace
from typing import Any, Callable, Sequence

from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.load.study import StudySpec, StudyTask, failure_rows, run_task
from coop_dynamics.model.system import System

TaskFn = Callable[[System, StudySpec, StudyTask], list]


class TaskTimeout(BaseException):
    """Raised in a task's thread when its time limit is up (a BaseException: no ``except Exception`` eats it)."""


class WorkerMismatch(CoopDynamicsError):
    """A worker runs other code than the driver (another version or an edited source)."""


@dataclass(frozen=True)
class StudyContext:
    """Everything a batch needs besides its tasks (sent to a cluster once)."""

    system: System
    spec: StudySpec
    code_version: str
    task_timeout_s: float | None = None
    task_fn: TaskFn | None = None  # None: run_task (tests inject crashing or hanging tasks here)
    hard_exit: bool = False  # end the process when a task ignores its timeout (Dask workers only)


def make_context(system: System, spec: StudySpec, code_version: str, **kw: Any) -> StudyContext:
    """A context without the spec's goal list (the tasks carry their own goals)."""
    return StudyContext(system, replace(spec, goals=[]), code_version, **kw)


class _Watchdog:
    """Raises TaskTimeout in one thread after ``timeout`` s unless disarmed; optionally exits the process later."""

    def __init__(self, timeout: float, hard_exit: bool) -> None:
        self.tid, self.lock = threading.get_ident(), threading.Lock()
        self.armed, self.fired = True, False
        self.timers = [threading.Timer(timeout, self._fire)]
        if hard_exit:
            self.timers.append(threading.Timer(2.0 * timeout + 1.0, self._exit))
        for t in self.timers:
            t.daemon = True
            t.start()

    def _fire(self) -> None:
        with self.lock:
            if self.armed:
                self.fired = True
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self.tid), ctypes.py_object(TaskTimeout))

    def _exit(self) -> None:
        with self.lock:
            if self.armed:  # stuck in compiled code past twice its time: the driver sees a dead worker
                os._exit(70)

    def disarm(self) -> None:
        with self.lock:
            if self.armed and self.fired:  # raised but not yet delivered: take it back
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self.tid), None)
            self.armed = False
        for t in self.timers:
            t.cancel()


def run_guarded(ctx: StudyContext, task: StudyTask) -> list[dict[str, Any]]:
    """The rows of one task, or its failure rows when it outlives ``ctx.task_timeout_s``."""
    fn = ctx.task_fn or run_task
    if not ctx.task_timeout_s:
        return fn(ctx.system, ctx.spec, task)
    dog = None
    try:
        try:
            dog = _Watchdog(ctx.task_timeout_s, ctx.hard_exit)
            return fn(ctx.system, ctx.spec, task)
        finally:
            if dog is not None:
                dog.disarm()
    except TaskTimeout:
        if dog is not None:
            dog.disarm()
        return failure_rows(ctx.spec, task, f"timeout: the task ran longer than {ctx.task_timeout_s:g} s")


def run_context_batch(ctx: StudyContext, tasks: Sequence[StudyTask]) -> dict[str, Any]:
    """One batch: ``{"rows": [...], "wall_s": ..., "cpu_s": ...}`` (the CPU time of this thread).

    Raises:
        WorkerMismatch: this process runs other code than the driver that made ``ctx``.
    """
    from coop_dynamics.load.study_identity import code_version

    mine = code_version()
    if mine != ctx.code_version:
        raise WorkerMismatch(
            f"a worker runs coop_dynamics {mine}, the driver {ctx.code_version}: install the same code on every worker"
        )
    if ctx.task_timeout_s:  # a fresh worker's imports (scipy, the kernel) are not the first task's time
        import coop_dynamics.dynamics.simulation  # noqa: F401
        import coop_dynamics.dynamics.trajectory  # noqa: F401
        import coop_dynamics.load.capacity  # noqa: F401
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    rows: list[dict[str, Any]] = []
    for task in tasks:
        rows.extend(run_guarded(ctx, task))
    return {"rows": rows, "wall_s": time.perf_counter() - wall0, "cpu_s": time.thread_time() - cpu0}


def worker_identity() -> str:
    """This process's code version (what ``client.run`` asks every worker at start)."""
    from coop_dynamics.load.study_identity import code_version

    return code_version()
