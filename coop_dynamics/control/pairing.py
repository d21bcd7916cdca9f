"""Joint-state sets: pairing one state per arm into the set a control step runs on, and the silence watch.

The id_node computes one command per *complete* set: every arm has delivered a fresh state since
the last step, and their stamps agree within the pairing tolerance (states are paired by stamp,
never across it: an older state is dropped and the newer ones wait for their partners). A state
that replaces the same arm's previous one before the others arrived is counted ``unpaired``
(only one command per set). A set whose stamps spread over more than the input timeout is ``stale``. An arm that sends nothing for longer than the timeout (wall clock) is
``silent``, reported once per silence, and may restart its clock when it resumes.

No ROS: stamps are seconds, times ``time.monotonic()`` values; the stamp objects of the messages
are kept opaque (the node stamps its outputs with them).
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

#: what :meth:`JointStateSets.store` says about a state
PENDING, COMPLETE, UNPAIRED = 'pending', 'complete', 'unpaired'
#: what :meth:`JointStateSets.take` says about a complete set
PAIRED, LAGGING, STALE = 'paired', 'lagging', 'stale'


class JointStateSets:
    """The current joint-state set of ``r`` arms, written in place into one ``q``/``dq`` of N joints."""

    def __init__(self, arm_slices: Sequence[slice]) -> None:
        n = max(sl.stop for sl in arm_slices)
        self.r = r = len(arm_slices)
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self._q_views = [self.q[sl] for sl in arm_slices]
        self._dq_views = [self.dq[sl] for sl in arm_slices]
        self.fresh = [False] * r
        self._n_fresh = 0
        self.stamps = [0.0] * r
        self.stamp_objects: list[Any] = [None] * r  # each arm's message stamp (for the outputs)
        self.received = [0] * r  # messages per arm, valid or not
        self.last_arrival = [0.0] * r  # monotonic time of each arm's last message
        self.silent = [False] * r
        self.timeouts = [0] * r  # silences reported per arm
        self.unpaired = [0] * r

    def arrived(self, k: int, now: float, timeout: float) -> bool:
        """Arm ``k`` sent a message at ``now``; True if it had been silent (its clock may restart)."""
        restarted = self.silent[k] or (self.received[k] > 0 and now - self.last_arrival[k] > timeout)
        self.silent[k] = False
        self.received[k] += 1
        self.last_arrival[k] = now
        return restarted

    def discard(self, k: int) -> None:
        """Arm ``k``'s message was invalid: its state no longer counts as fresh. (A refused stamp does not
        discard: :class:`~coop_dynamics.control.clock_policy.StampPolicy` refusals change nothing.)"""
        if self.fresh[k]:
            self.fresh[k] = False
            self._n_fresh -= 1

    def store(self, k: int, q: np.ndarray, dq: np.ndarray, stamp: float, stamp_object: Any = None) -> str:
        """Arm ``k``'s valid state; :data:`COMPLETE` when it completes a set (then call :meth:`take`)."""
        np.copyto(self._q_views[k], q)
        np.copyto(self._dq_views[k], dq)
        self.stamps[k] = stamp
        self.stamp_objects[k] = stamp_object
        if self.fresh[k]:
            self.unpaired[k] += 1
            return UNPAIRED
        self.fresh[k] = True
        self._n_fresh += 1
        return COMPLETE if self._n_fresh == self.r else PENDING

    def take(self, tolerance: float, timeout: float) -> tuple[float, str]:
        """The complete set's time (its newest stamp) and how its stamps pair.

        :data:`PAIRED`: every stamp within ``tolerance`` of the newest; the next set starts.
        :data:`LAGGING`: some states are older than that (but within ``timeout``): they are dropped
        (counted unpaired) and the newest ones wait for partners with matching stamps, so states
        are never combined across the tolerance. :data:`STALE`: the stamps spread over more than
        ``timeout``; the next set starts.
        """
        stamps = self.stamps
        newest = max(stamps)
        spread = newest - min(stamps)
        if spread <= tolerance or spread > timeout:
            self.fresh = [False] * self.r
            self._n_fresh = 0
            return newest, PAIRED if spread <= tolerance else STALE
        keep = [newest - s <= tolerance for s in stamps]
        for k, kept in enumerate(keep):
            if not kept:
                self.unpaired[k] += 1
        self.fresh = keep
        self._n_fresh = sum(keep)
        return newest, LAGGING

    def newest_stamp_object(self) -> Any:
        """The stamp object of the set's newest state."""
        return self.stamp_objects[self.stamps.index(max(self.stamps))]

    def waiting_for(self) -> list[int]:
        """Arms whose state the current set still lacks."""
        return [j for j in range(self.r) if not self.fresh[j]]

    def newly_silent(self, now: float, timeout: float) -> list[int]:
        """Arms silent for longer than ``timeout`` at ``now`` and not reported yet (each reported once)."""
        out = []
        for k in range(self.r):
            if self.silent[k] or not self.received[k] or now - self.last_arrival[k] <= timeout:
                continue
            self.silent[k] = True
            self.timeouts[k] += 1
            out.append(k)
        return out

    def quiet(self, now: float, timeout: float) -> list[bool]:
        """Per arm: nothing received yet, or nothing for longer than ``timeout``."""
        return [not self.received[k] or now - self.last_arrival[k] > timeout for k in range(self.r)]

    def ages(self, now: float) -> list[float]:
        """Seconds since each arm's last message (inf before the first)."""
        return [now - self.last_arrival[k] if self.received[k] else float('inf') for k in range(self.r)]
