"""Trajectory-sized kernel calls cut into runs of samples on a few threads (the C code lets the GIL go for batches).

The chunks of one call write disjoint rows of its output, so the result is the one-thread result bit for
bit; the first failing chunk in sample order raises, as the serial loop (which stops at the first failing
sample) would. ``COOP_DYNAMICS_THREADS`` sets the count (default: the CPUs this process may run on, at
most 8); id_node's worker processes and a capacity study's Dask workers set 1.
"""

from __future__ import annotations

import os
import threading
from typing import Any, Callable

import numpy as np

#: samples x payloads of one batch call from which it is cut into chunks for :func:`batch_threads` threads
PARALLEL_FROM = 256
_POOL: list = []  # [ThreadPoolExecutor, its size], made on first use
_POOL_LOCK = threading.Lock()


def batch_threads() -> int:
    """Threads a trajectory-sized kernel call uses: ``COOP_DYNAMICS_THREADS`` (default: the CPUs this
    process may run on, at most 8). id_node's worker processes set 1, so a capacity query never takes
    the control loop's core."""
    raw = os.environ.get("COOP_DYNAMICS_THREADS", "")
    if raw.strip():
        try:
            return max(1, int(raw))
        except ValueError:
            raise ValueError(f"COOP_DYNAMICS_THREADS must be a whole number >= 1, got {raw!r}") from None
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return min(cpus, 8)


def map_chunks(function: Callable[[int, int], Any], t_count: int, threads: int) -> list[Any]:
    """``[function(a, b) for each contiguous run a:b of the t_count samples]`` in sample order, the runs
    in up to ``threads`` threads (at least 64 samples each); the first failing run in sample order raises,
    as the serial loop (which stops at the first failing sample) would."""
    from concurrent.futures import ThreadPoolExecutor

    threads = min(threads, max(1, t_count // 64))
    cuts = np.linspace(0, t_count, threads + 1).astype(int)
    runs = list(zip(cuts[:-1].tolist(), cuts[1:].tolist()))
    if threads == 1:
        return [function(a, b) for a, b in runs]
    with _POOL_LOCK:
        if not _POOL or _POOL[1] < threads:
            if _POOL:
                _POOL[0].shutdown(wait=False)
            _POOL[:] = [ThreadPoolExecutor(threads, thread_name_prefix="coop-kernel"), threads]
        pool = _POOL[0]
    futures = [pool.submit(function, a, b) for a, b in runs]
    errors = [f.exception() for f in futures]
    for err in errors:
        if err is not None:
            raise err
    return [f.result() for f in futures]
