"""A study on Dask: the connection, the workers' code check, batches sized by measured cost, poison tasks.

* **Context once**: the system and the spec (without its goals) go to the cluster as one task
  (:func:`~coop_dynamics.load.study_worker.make_context`); every batch carries only its tasks. The
  context is a task, not scattered data, so the scheduler recomputes it if every worker holding
  it dies.
* **Batches** (:class:`BatchPlanner`): the first ones are single tasks (to measure); then each
  batch holds about ``target_s`` seconds of work at the measured seconds per sample, shrinking
  to single tasks at the end (guided: at most the work left over ``per_worker`` x the workers),
  planned from the cluster's current worker count, read again as the study goes; about two
  batches per worker are in flight.
* **Poison tasks**: a batch that fails (its worker died, or it raised) is split and its tasks are
  retried one by one (:func:`split_failed`: a batch of :data:`GROUPS_FROM` tasks or more first
  into about sqrt(n) groups, and the group that fails again into single tasks: a worker's death
  costs as much as ~100 batch round trips, so 2 sqrt(n) batches and one more death beat n
  batches); a single task that still fails after ``attempts`` tries becomes a
  ``feasible = false`` row (``worker died`` or the error) and the study goes on. On our local
  cluster the scheduler gives up on a task after one worker death (``allowed-failures: 0``) and
  gives each worker thread one task at a time (``worker-saturation: 1``, so a death fails no
  task queued behind the one running): a poison batch costs one worker restart, a poison task
  ``attempts`` more.
* **Same code**: every worker's :func:`~coop_dynamics.load.study_identity.code_version` is
  checked at start, and again inside every batch (a worker that joins later).
"""

from __future__ import annotations

import logging
import math
import signal
import time
from collections import deque
from typing import Any, Callable, Sequence

from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.load.study import StudyTask, failure_rows
from coop_dynamics.load.study_worker import StudyContext, WorkerMismatch, run_context_batch, worker_identity

DASK_MISSING = (
    "the study command runs on Dask: install the optional extra, pip install 'coop_dynamics[study]' "
    "(dask==2026.8.0, distributed==2026.8.0), or run in this process with --workers 0"
)
OnResult = Callable[[dict[str, Any]], None]


def _samples(task: StudyTask, dt: float) -> float:
    return task.duration / dt + 1.0


class BatchPlanner:
    """The next batch of tasks from the measured seconds per sample (module docstring); no Dask in it."""

    def __init__(
        self,
        tasks: Sequence[StudyTask],
        dt: float,
        target_s: float = 2.0,
        per_worker: int = 4,
        fixed_size: int | None = None,
    ) -> None:
        self.queue, self.dt, self.target_s, self.per_worker = deque(tasks), dt, target_s, per_worker
        self.fixed_size = fixed_size
        self.left = sum(_samples(t, dt) for t in tasks)  # samples not yet planned
        self.seen_samples = self.seen_s = 0.0

    def __bool__(self) -> bool:
        return bool(self.queue)

    def extend(self, tasks: Sequence[StudyTask]) -> bool:
        """Queue more tasks (a refinement's next round), keeping what was measured; True when any are queued."""
        self.queue.extend(tasks)
        self.left += sum(_samples(t, self.dt) for t in tasks)
        return bool(self.queue)

    def observe(self, tasks: Sequence[StudyTask], wall_s: float) -> None:
        """A batch's measured time (its tasks' own wall time on the worker)."""
        self.seen_samples += sum(_samples(t, self.dt) for t in tasks)
        self.seen_s += wall_s

    @property
    def s_per_sample(self) -> float | None:
        return self.seen_s / self.seen_samples if self.seen_samples and self.seen_s > 0 else None

    def next_batch(self, workers: int) -> list[StudyTask]:
        rate = self.s_per_sample
        if self.fixed_size:
            n = self.fixed_size
        elif rate is None:
            n = 1  # nothing measured yet
        else:
            budget = min(self.target_s, rate * self.left / max(1, workers * self.per_worker))
            n, cost = 0, 0.0
            for t in self.queue:
                if n and cost + rate * _samples(t, self.dt) > budget:
                    break
                n, cost = n + 1, cost + rate * _samples(t, self.dt)
        batch = [self.queue.popleft() for _ in range(min(n, len(self.queue)))]
        self.left -= sum(_samples(t, self.dt) for t in batch)
        return batch


#: a failed batch of at least this many tasks is split into about sqrt(n) groups first (see the module docstring)
GROUPS_FROM = 256


def split_failed(batch: Sequence[StudyTask]) -> list[list[StudyTask]]:
    """A failed batch's retries: single tasks, or (``GROUPS_FROM`` tasks or more) ceil(sqrt(n)) groups in order."""
    n = len(batch)
    if n < GROUPS_FROM:
        return [[t] for t in batch]
    size = -(-n // (math.isqrt(n - 1) + 1))
    return [list(batch[i : i + size]) for i in range(0, n, size)]


def dask_client(scheduler: str | None, workers: int, timeout_s: float = 20.0):
    """A ``distributed.Client``: of an existing cluster (``scheduler`` address) or of a new local one.

    The local cluster: one single-threaded worker process per core on 127.0.0.1, its dashboard on
    a free loopback port when bokeh is installed; its processes ignore Ctrl-C (the driver stops
    them). Returns ``(client, cluster)``; ``cluster`` is None for an existing one.

    Raises:
        CoopDynamicsError: Dask missing, or ``scheduler`` not answering as Dask within ``timeout_s``.
    """
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise CoopDynamicsError(DASK_MISSING) from None
    if scheduler:
        with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout_s}s"}):
            try:
                return _connect(Client, scheduler, timeout_s), None
            except (OSError, TimeoutError) as exc:
                raise CoopDynamicsError(
                    f"--scheduler {scheduler}: no Dask scheduler answered within {timeout_s:g} s "
                    f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
                ) from None
    try:
        import bokeh  # noqa: F401  (the dashboard)

        dashboard: str | None = "127.0.0.1:0"
    except ImportError:
        dashboard = None
    # one single-threaded worker process per core: the tasks are numpy-bound and hold the GIL, and the
    # kernel's batch threads (coop_dynamics.dynamics.kernel_batches.batch_threads) would only oversubscribe the cores
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # inherited by the worker processes: Ctrl-C is the driver's
    try:
        # a worker's death fails (allowed-failures 0) only the one task it was running (worker-saturation 1:
        # no other task waits on it), which the driver then isolates or retries
        with dask.config.set(
            {"distributed.scheduler.allowed-failures": 0, "distributed.scheduler.worker-saturation": 1.0}
        ):
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=dashboard,
                silence_logs=logging.ERROR,
                env={"COOP_DYNAMICS_THREADS": "1"},
            )
    finally:
        signal.signal(signal.SIGINT, old)
    return Client(cluster), cluster


def _connect(Client, scheduler: str, timeout_s: float):
    """``Client(scheduler)`` with a deadline on the whole handshake (a port that accepts TCP but is not Dask)."""
    import threading

    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["client"] = Client(scheduler, timeout=f"{timeout_s}s")
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc

    th = threading.Thread(target=run, daemon=True, name="coop-study-connect")
    th.start()
    th.join(timeout_s + 1.0)
    if th.is_alive():
        raise TimeoutError("the handshake did not finish")
    if "error" in box:
        raise box["error"]
    return box["client"]


def check_workers(client, version: str) -> None:
    """Refuse a cluster whose workers run other code than ``version`` (one line naming them)."""
    try:
        seen = client.run(worker_identity)
    except Exception as exc:
        raise WorkerMismatch(
            f"the workers cannot run coop_dynamics ({type(exc).__name__}: {exc}); install it on every worker"
        ) from None
    bad = {addr: v for addr, v in seen.items() if v != version}
    if bad:
        addr, v = next(iter(bad.items()))
        raise WorkerMismatch(
            f"{len(bad)} of {len(seen)} workers run other code than this driver: {addr} runs "
            f"coop_dynamics {v}, the driver {version}; install the same code on every worker"
        )


def worker_threads(client) -> dict[str, int]:
    """The cluster's workers now: address -> threads."""
    info = client.scheduler_info(n_workers=-1).get("workers", {})
    return {addr: int(w.get("nthreads", 1)) for addr, w in info.items()}


def run_dask(
    client,
    ctx: StudyContext,
    tasks: Sequence[StudyTask],
    on_result: OnResult,
    *,
    attempts: int = 3,
    target_s: float = 2.0,
    batch_size: int | None = None,
    stats: dict[str, Any] | None = None,
    no_worker_timeout_s: float = 120.0,
    more: Callable[[], Sequence[StudyTask]] | None = None,
) -> None:
    """Every task on the cluster of ``client``; ``on_result`` gets each batch's result as it finishes.

    ``more`` (a refined study): called when every task so far has finished and its result was
    handed to ``on_result``; the tasks it returns are added to the same ``as_completed`` (same
    context, same measured batch sizes), until it returns none.

    One batch per worker thread at a time, placed by the driver (``workers=[address]``): a worker's
    death then fails only the batch it was running. ``stats`` (optional) is filled with
    ``batches``, ``workers_min``/``workers_max``/``workers_end`` (threads), ``split`` (batches split
    after a failure), ``failed_tasks`` and ``s_per_sample``.

    Raises:
        WorkerMismatch: a worker runs other code. CoopDynamicsError: the cluster cancelled the
        tasks, or had no worker for ``no_worker_timeout_s``.
    """
    from distributed import KilledWorker, as_completed

    stats = {} if stats is None else stats
    stats.update(batches=0, split=0, failed_tasks=0)
    if not tasks and more is None:
        return
    planner = BatchPlanner(tasks, ctx.spec.dt, target_s, fixed_size=batch_size)
    tag = f"coop-study-{time.time_ns()}"
    ctx_future = client.submit(lambda c: c, ctx, key=f"{tag}-context", pure=False)
    retry: deque[tuple[list[StudyTask], int]] = deque()
    inflight: dict[str, tuple[list[StudyTask], int, str]] = {}
    futures: dict[str, Any] = {}
    ac = as_completed()
    seen: dict[str, Any] = {"workers": worker_threads(client), "t": time.monotonic(), "last_worker": time.monotonic()}
    n0 = sum(seen["workers"].values())
    stats.update(workers_min=n0, workers_max=n0)

    def workers() -> dict[str, int]:
        if time.monotonic() - seen["t"] > 0.5:  # re-read the cluster at most twice a second
            seen.update(workers=worker_threads(client), t=time.monotonic())
            n = sum(seen["workers"].values())
            stats["workers_min"], stats["workers_max"] = min(stats["workers_min"], n), max(stats["workers_max"], n)
        return seen["workers"]

    def submit(batch: list[StudyTask], attempt: int, addr: str) -> None:
        key = f"{tag}-{batch[0].task_id}-{len(batch)}-{attempt}-{stats['batches']}"
        fut = client.submit(
            run_context_batch,
            ctx_future,
            batch,
            key=key,
            retries=0,
            pure=False,
            workers=[addr],
            allow_other_workers=True,
        )
        inflight[fut.key], futures[fut.key] = (batch, attempt, addr), fut
        stats["batches"] += 1
        ac.add(fut)

    def top_up() -> None:
        ws = workers()
        busy: dict[str, int] = {}
        for _, _, addr in inflight.values():
            busy[addr] = busy.get(addr, 0) + 1
        for addr, threads in ws.items():
            while busy.get(addr, 0) < threads and (retry or planner):
                if retry:
                    submit(*retry.popleft(), addr)
                else:
                    submit(planner.next_batch(max(1, sum(ws.values()))), 0, addr)
                busy[addr] = busy.get(addr, 0) + 1

    try:
        while planner or retry or inflight or (more is not None and planner.extend(more())):
            top_up()
            if not inflight:  # no worker at all (all dead and restarting, or a cluster scaled to 0)
                if time.monotonic() - seen["last_worker"] > no_worker_timeout_s:
                    raise CoopDynamicsError(f"the cluster had no worker for {no_worker_timeout_s:g} s")
                time.sleep(0.2)
                seen["t"] = 0.0
                continue
            seen["last_worker"] = time.monotonic()
            fut = next(ac)
            batch, attempt, _ = inflight.pop(fut.key)
            futures.pop(fut.key)
            if fut.status == "finished":
                result = fut.result()
                planner.observe(batch, result["wall_s"])
                on_result(result)
            else:
                exc = fut.exception()
                if isinstance(exc, WorkerMismatch):
                    raise WorkerMismatch(str(exc))
                if fut.status == "cancelled":
                    raise CoopDynamicsError("the cluster cancelled the study's tasks (the scheduler went away?)")
                if len(batch) > 1:  # isolate the poison task: groups, then every task on its own
                    stats["split"] += 1
                    retry.extend((group, 0) for group in split_failed(batch))
                elif attempt + 1 < attempts:
                    retry.append((batch, attempt + 1))
                else:
                    reason = (
                        "worker died (the task ended its worker process every time it ran)"
                        if isinstance(exc, KilledWorker)
                        else f"error: {type(exc).__name__}: {exc}"
                    )
                    stats["failed_tasks"] += 1
                    on_result({"rows": failure_rows(ctx.spec, batch[0], reason), "wall_s": 0.0, "cpu_s": 0.0})
            fut.release()
    finally:
        stats["workers_end"] = sum(worker_threads(client).values())
        stats["s_per_sample"] = planner.s_per_sample
        if futures:
            client.cancel(list(futures.values()))
