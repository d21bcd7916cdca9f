"""Joint-state sets: pairing one state per arm into the set a control step runs on, and the silence watch.

The id_node computes one command per *set*: one state of every arm. Independent drivers (two
controller managers, two FCI connections) stamp their arms apart, e.g. 0.7 ms at 1 kHz, and their
messages arrive in any order, so the states are paired like message_filters' approximate-time
policy (issue 24): every arm keeps a short queue of its states (:data:`QUEUE_DEPTH`), each state is
used at most once and time only goes forward (a set drops every older state of its arms), the set
of the smallest stamp spread within ``tolerance`` is taken, and it is taken as soon as no later
state can make its spread smaller: a later state of arm ``i`` is stamped at least its newest queued
stamp plus the arm's shortest stamp interval seen (message_filters' inter-message lower bound,
measured per arm). Synchronised stamps (a lockstep plant, one driver for all arms) pair at spread
0 at once, exactly as before; states 0.7 ms apart pair at once when the later one arrives; a state
whose partner was lost never pairs across the period while the partner's successor can still come.

The set is then brought to one stamp, its newest ``T``: every older state is moved forward with
its own velocities, ``q_k(T) = q_k + dq_k (T - t_k)``; the velocities are kept. The error is the
arm's acceleration: ``|ddq| (T - t_k)^2 / 2`` in the positions (1 ms at 100 rad/s^2: 5e-5 rad) and
``|ddq| (T - t_k)`` in the velocities (0.1 rad/s); ``docs/pairing.md`` states the torque bound and
its test. A state that can never pair (no state of another arm within ``tolerance`` of it, none
able to come) is dropped (``unpaired``); when that spread exceeds the input timeout, ``stale``. An
arm that sends nothing for longer than the timeout (wall clock) is ``silent``, reported once per
silence, and may restart its clock when it resumes.

No ROS: stamps are seconds, times ``time.monotonic()`` values; the stamp objects of the messages
are kept opaque (the node stamps its outputs with them). The common case (each arm's newest state
makes the set) is a few comparisons and the in-place copies of the set, with no allocation.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

#: what :meth:`JointStateSets.store` says: waiting for states, a set is ready (``q``, ``dq``, ``time``),
#: states were dropped unpaired (no set), states were dropped more than the input timeout apart
PENDING, PAIRED, LAGGING, STALE = "pending", "paired", "lagging", "stale"
#: states queued per arm: at 1 kHz 0.1 s of one arm's stream waiting for the others, as the node's subscription
#: queues (a driver stalled 20 ms under load lost sets with 8)
QUEUE_DEPTH = 100
#: stamp intervals after which an arm's shortest interval is measured afresh (a stream may slow down)
INTERVAL_WINDOW = 256
#: s: a later state must shorten the spread by more than this to be waited for (stamps are whole ns)
_EPS = 1e-9


class JointStateSets:
    """The joint-state queues of ``r`` arms and the set paired from them, written in place into ``q``/``dq``.

    Args:
        arm_slices: each arm's joints in the system's vector (config order).
        depth: states queued per arm.
    """

    def __init__(self, arm_slices: Sequence[slice], depth: int = QUEUE_DEPTH) -> None:
        n = max(sl.stop for sl in arm_slices)
        self.r = r = len(arm_slices)
        self.depth = depth
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self._q_views = [self.q[sl] for sl in arm_slices]
        self._dq_views = [self.dq[sl] for sl in arm_slices]
        dofs = [sl.stop - sl.start for sl in arm_slices]
        self._qbuf = [np.zeros((depth, m)) for m in dofs]  # queued states, a row per slot
        self._dqbuf = [np.zeros((depth, m)) for m in dofs]
        self._qrows = [[b[i] for i in range(depth)] for b in self._qbuf]  # the rows as views, made once
        self._dqrows = [[b[i] for i in range(depth)] for b in self._dqbuf]
        self._tmp = [np.zeros(m) for m in dofs]
        self._st = [[0.0] * depth for _ in range(r)]  # stamp of each slot
        self._obj: list[list[Any]] = [[None] * depth for _ in range(r)]
        self._queue: list[list[int]] = [[] for _ in range(r)]  # slots in stamp order
        self._free = [list(range(depth - 1, -1, -1)) for _ in range(r)]
        self._last = [math.nan] * r  # each arm's previous stamp (interval measure)
        self._pmin = [math.inf] * r  # shortest interval in the current window
        self._pn = [0] * r
        self.interval = [0.0] * r  # per arm: lower bound of its stamp interval (0 until measured)
        self.time = 0.0  # the last set's stamp (its newest state's)
        self.stamps = [0.0] * r  # each arm's own stamp in the last set
        self.stamp_objects: list[Any] = [None] * r
        self.shifts = [0.0] * r  # s each arm was moved forward in the last set
        self.received = [0] * r  # messages per arm, valid or not
        self.last_arrival = [0.0] * r  # monotonic time of each arm's last message
        self.silent = [False] * r
        self._n_silent = 0
        self.timeouts = [0] * r  # silences reported per arm
        self.unpaired = [0] * r  # states dropped without a set
        self.sets = 0
        self.shifted_sets = 0  # sets whose stamps differed (some arm moved forward)
        self.max_shift = 0.0  # s, the largest shift of any set so far

    # ------------------------------------------------------------------ arrivals
    def arrived(self, k: int, now: float, timeout: float) -> bool:
        """Arm ``k`` sent a message at ``now``; True if it had been silent (its clock may restart)."""
        restarted = self.silent[k] or (self.received[k] > 0 and now - self.last_arrival[k] > timeout)
        if self.silent[k]:
            self._n_silent -= 1
        self.silent[k] = False
        self.received[k] += 1
        self.last_arrival[k] = now
        if restarted:
            self._drop(k, len(self._queue[k]), count=False)
            self._last[k] = math.nan
        return restarted

    def discard(self, k: int) -> None:
        """Arm ``k``'s message was invalid: its queued states no longer count. (A refused stamp does not
        discard: :class:`~coop_dynamics.control.clock_policy.StampPolicy` refusals change nothing.)"""
        self._drop(k, len(self._queue[k]), count=False)

    def store(
        self,
        k: int,
        q: np.ndarray,
        dq: np.ndarray,
        stamp: float,
        stamp_object: Any = None,
        tolerance: float = 5e-4,
        timeout: float = math.inf,
    ) -> str:
        """Queue arm ``k``'s valid state and pair: :data:`PAIRED` (the set is in ``q``, ``dq``, ``time``,
        ``stamps``), :data:`PENDING`, :data:`LAGGING` or :data:`STALE` (states dropped, no set)."""
        queue = self._queue[k]
        full = len(queue) == self.depth
        if full:  # the oldest state never found partners
            self._drop(k, 1)
        st = self._st[k]
        last = self._last[k]
        if stamp > last:  # the arm's shortest interval (NaN before the first: no comparison holds)
            iv = stamp - last
            if iv < self._pmin[k]:
                self._pmin[k] = iv
                if iv < self.interval[k] or not self.interval[k]:
                    self.interval[k] = iv
            self._pn[k] += 1
            if self._pn[k] >= INTERVAL_WINDOW:
                self.interval[k], self._pmin[k], self._pn[k] = self._pmin[k], math.inf, 0
        self._last[k] = stamp
        slot = self._free[k].pop()
        self._qrows[k][slot][...] = q  # (x[...] = y: the cheapest copy into place)
        self._dqrows[k][slot][...] = dq
        st[slot] = stamp
        self._obj[k][slot] = stamp_object
        if not queue or st[queue[-1]] <= stamp:
            queue.append(slot)
        else:  # out of order within the arm (allowed down to its floor): keep the queue sorted
            i = len(queue)
            while i and st[queue[i - 1]] > stamp:
                i -= 1
            queue.insert(i, slot)
        old = len(queue) - 1 if self._n_silent else 0  # another arm silent: only the newest waits for it
        while st[queue[old]] < stamp - timeout:  # waited longer than the input timeout (by its stamps) for partners
            old += 1
        if old:
            self._drop(k, old)
        what = self._pair(tolerance, timeout)
        return LAGGING if (full or old) and what == PENDING else what

    # ------------------------------------------------------------------ pairing
    def next_set(self, tolerance: float = 5e-4, timeout: float = math.inf) -> str:
        """Pair again without a new state (after a set was taken, the queues may hold the next one)."""
        return self._pair(tolerance, timeout)

    def _pair(self, tolerance: float, timeout: float) -> str:
        queues, st = self._queue, self._st
        for queue in queues:
            if not queue:
                return PENDING
        for queue in queues:
            if len(queue) != 1:
                return self._search(tolerance, timeout)
        # the common case: one state queued per arm
        if self.r == 2:
            s0, s1 = queues[0][0], queues[1][0]
            a, b = st[0][s0], st[1][s1]
            lo, hi = (a, b) if a <= b else (b, a)
            if hi - lo <= tolerance and (hi - lo <= _EPS or self._final((s0, s1), lo, hi)):
                return self._take((s0, s1), hi)
        else:
            slots = tuple(q[0] for q in queues)
            newest = [st[i][slots[i]] for i in range(self.r)]
            lo, hi = min(newest), max(newest)
            if hi - lo <= tolerance and self._final(slots, lo, hi):
                return self._take(slots, hi)
        return self._search(tolerance, timeout)

    def _final(self, slots: Sequence[int], lo: float, hi: float, pos: Sequence[int] | None = None) -> bool:
        """No other state, queued or to come, makes a set of smaller spread than ``[lo, hi]`` by taking the place
        of one arm's (only an arm at the set's start can: a later state of another only widens it). A later state
        of arm ``i`` is its next queued one, else one at least its shortest stamp interval after its newest.
        ``pos``: the slots' places in their queues (default: each the first)."""
        if hi - lo <= _EPS:
            return True
        st, queues, interval = self._st, self._queue, self.interval
        for i, slot in enumerate(slots):
            c = st[i][slot]
            if c > lo + _EPS:
                continue
            queue = queues[i]
            nxt = (pos[i] if pos is not None else 0) + 1
            if nxt < len(queue):
                f = st[i][queue[nxt]]
            elif interval[i] > 0.0:
                f = c + interval[i]
            else:  # not measured yet: a later state could land anywhere
                return False
            rest_lo = f
            for j, other in enumerate(slots):
                if j != i and st[j][other] < rest_lo:
                    rest_lo = st[j][other]
            if (f if f > hi else hi) - rest_lo < hi - lo - _EPS:
                return False
        return True

    def _search(self, tolerance: float, timeout: float) -> str:
        """The oldest queued set within ``tolerance`` that is final (:meth:`_final`): the queues are merged in
        stamp order, lazily (usually a few states in), and each window ends at a state and holds every arm's
        latest state before it. None: the states that can never pair are dropped."""
        st, queues, r = self._st, self._queue, self.r
        nxt = [0] * r  # per arm: the next state to merge
        seen = [-1] * r  # per arm: the place of its latest merged state
        missing = r
        while True:
            i, best = -1, math.inf
            for j in range(r):
                if nxt[j] < len(queues[j]):
                    t = st[j][queues[j][nxt[j]]]
                    if t < best:
                        i, best = j, t
            if i < 0:
                return self._prune(tolerance, timeout)
            if seen[i] < 0:
                missing -= 1
            seen[i] = nxt[i]
            nxt[i] += 1
            if missing:
                continue
            slots = [queues[j][seen[j]] for j in range(r)]
            lo = min(st[j][slots[j]] for j in range(r))
            if best - lo <= tolerance and self._final(slots, lo, best, seen):
                return self._take(slots, best, seen)

    def _prune(self, tolerance: float, timeout: float) -> str:
        """Drop each arm's states that no other arm can still match within ``tolerance``: none of its queued
        states is that near, and its next state cannot be (its newest plus its shortest interval is later)."""
        st, queues, interval = self._st, self._queue, self.interval
        stale = dropped = False
        for j in range(self.r):
            n = 0
            for s in queues[j]:
                t = st[j][s]
                dead = False
                for i in range(self.r):
                    if i == j or not queues[i]:
                        continue
                    newest = st[i][queues[i][-1]]
                    if newest + interval[i] > t + tolerance and not any(
                        abs(st[i][u] - t) <= tolerance for u in queues[i]
                    ):
                        dead = True
                        stale = stale or newest - t > timeout
                        break
                if not dead:
                    break  # queues are sorted: the dead ones lead
                n += 1
            if n:
                self._drop(j, n)
                dropped = True
        return STALE if stale else LAGGING if dropped else PENDING

    def _take(self, slots: Sequence[int], t_set: float, pos: Sequence[int] | None = None) -> str:
        """Form the set of the queued ``slots`` (one per arm; ``pos``: their places in the queues, default each the
        first) at ``t_set``, each state moved to it; every older state of the arms is dropped (unpaired)."""
        st, queues, free, objs = self._st, self._queue, self._free, self._obj
        qviews, dqviews, qrows, dqrows = self._q_views, self._dq_views, self._qrows, self._dqrows
        stamps, shifts = self.stamps, self.shifts
        shifted = False
        for k in range(self.r):
            slot = slots[k]
            c = st[k][slot]
            qv, dqv = qviews[k], dqviews[k]
            qv[...] = qrows[k][slot]
            dqv[...] = dqrows[k][slot]
            shift = t_set - c
            shifts[k] = shift
            if shift > 0.0:  # q + dq (T - t_k), in place
                tmp = self._tmp[k]
                np.multiply(dqv, shift, out=tmp)
                np.add(qv, tmp, out=qv)
                shifted = True
                if shift > self.max_shift:
                    self.max_shift = shift
            stamps[k] = c
            self.stamp_objects[k] = objs[k][slot]
            if pos is not None and pos[k]:
                self._drop(k, pos[k])
            queues[k].pop(0)
            free[k].append(slot)
        self.time = t_set
        self.sets += 1
        if shifted:
            self.shifted_sets += 1
        return PAIRED

    def _drop(self, k: int, n: int, count: bool = True) -> None:
        """Drop arm ``k``'s ``n`` oldest queued states (counted unpaired)."""
        queue, free = self._queue[k], self._free[k]
        for _ in range(n):
            free.append(queue.pop(0))
        if count:
            self.unpaired[k] += n

    # ------------------------------------------------------------------ the set and the arms
    def newest_stamp_object(self) -> Any:
        """The stamp object of the set's newest state."""
        return self.stamp_objects[self.stamps.index(max(self.stamps))]

    def waiting_for(self) -> list[int]:
        """Arms without a queued state."""
        return [j for j in range(self.r) if not self._queue[j]]

    def queued(self) -> list[int]:
        """States queued per arm."""
        return [len(q) for q in self._queue]

    def newly_silent(self, now: float, timeout: float) -> list[int]:
        """Arms silent for longer than ``timeout`` at ``now`` and not reported yet (each reported once). While an arm
        is silent, the other arms keep only their newest state queued (the older are dropped, unpaired)."""
        out = []
        for k in range(self.r):
            if self.silent[k] or not self.received[k] or now - self.last_arrival[k] <= timeout:
                continue
            self.silent[k] = True
            self._n_silent += 1
            self.timeouts[k] += 1
            out.append(k)
        for k in out:  # what waited for a silent arm: its clock may restart (arrived); the others' newest wait on
            self._drop(k, len(self._queue[k]))
            for j in range(self.r):
                if len(self._queue[j]) > 1:
                    self._drop(j, len(self._queue[j]) - 1)
        return out

    def quiet(self, now: float, timeout: float) -> list[bool]:
        """Per arm: nothing received yet, or nothing for longer than ``timeout``."""
        return [not self.received[k] or now - self.last_arrival[k] > timeout for k in range(self.r)]

    def ages(self, now: float) -> list[float]:
        """Seconds since each arm's last message (inf before the first)."""
        return [now - self.last_arrival[k] if self.received[k] else float("inf") for k in range(self.r)]
