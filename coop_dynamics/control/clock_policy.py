"""The id_node's one stamp policy: which joint-state stamps are accepted, and what no stamp can do.

Hardening round 3 (issue 25): 5-50 joint states stamped 1000 s ahead used to be "followed" as a
clock that really jumped (after which every valid state went "backwards"), one +0.9 s stamp froze
a second of control, and the bound on future stamps came from a clock read by a timer that
starved under load (after a stall, hundreds of valid states were "in the future"). The rules now:

* **Backwards**: a stamp earlier than the arm's *floor* is refused. The floor moves only when a
  set is paired (every arm's state within the pairing tolerance: :meth:`StampPolicy.paired`), to
  the arm's stamp in it, so a single message, however stamped, never moves it: the valid states
  after it are answered. A silence of the arm (input_timeout) forgets its floor (a simulator that
  restarted its clock).
* **Ahead of the clock**: a stamp later than the node's clock + :data:`FUTURE_TOLERANCE` is refused.
  The bound is a clock reading; a cached one (refreshed by the caller's timer) only ever lets a
  stamp through: before anything is refused the clock is read again, at the check.
* **Jumps**: a stamp more than ``max_jump`` ahead of the arm's floor (its stamp in the last paired set)
  is refused unless the clock vouches for it (it lies within :data:`MISMATCH_S` of the clock). Never
  followed: however many agree. (Not from the arm's last accepted stamp: a single stamp far in the
  past before the first set became that anchor and froze the stream.)
* **Mismatch**: accepted stamps more than :data:`MISMATCH_S` behind the node's clock (sim-time
  stamps while the node runs on wall time), or :data:`MISMATCH_STREAK` refusals in a row of stamps
  that far ahead of it (wall-time stamps while the node uses sim time), are named
  (:attr:`StampPolicy.mismatch`; the node reports it at ERROR). Behind the clock the stream is still
  served, bounded by the jump rule; ahead of it every state is refused (the future rule).

A refusal changes nothing but the refusal counts: no floor, no last stamp, no pairing state. No ROS:
stamps and clock readings are float seconds; ``clock()`` returns the node's clock (0 while it does
not run, e.g. sim time before the first /clock message).
"""

from __future__ import annotations

from typing import Callable

#: s a joint-state stamp may lie ahead of the node's clock (transport, a /clock a step behind the
#: states it stamps, a few ms of clock skew between machines)
FUTURE_TOLERANCE = 0.25
#: s between a stamp and the node's clock beyond which their time bases differ (sim vs wall time)
MISMATCH_S = 3600.0
#: states of one arm refused in a row, far ahead of the clock, that name a mismatch
MISMATCH_STREAK = 10


class StampPolicy:
    """The stamp checks of ``r`` arms against one clock (see the module docstring).

    Args:
        r: number of arms (streams).
        clock: the node's clock, s (0: not running yet).
        max_jump: s a stamp may lie ahead of its arm's last accepted one when the clock does not
            vouch for it (None or 0: no limit).
        tolerance: s a stamp may lie ahead of the clock.
    """

    def __init__(
        self, r: int, clock: Callable[[], float], max_jump: float | None = 1.0, tolerance: float = FUTURE_TOLERANCE
    ) -> None:
        self.r = r
        self._clock = clock
        self.max_jump = max_jump or None
        self.tolerance = float(tolerance)
        self.floor: list[float | None] = [None] * r  # per arm: stamp in the last paired set
        self.last: list[float | None] = [None] * r  # per arm: last accepted stamp
        self.refused = {"backwards": 0, "future": 0, "jump": 0}
        self.streak = [0] * r  # per arm: stamps refused in a row
        self.mismatch = ""  # '' or one line naming how the stamps and the clock differ
        self.clock_reads = 0  # clock readings taken at a check (the slow path)
        self._now = 0.0
        self._bound = float("-inf")  # a stamp up to this is within the clock bound (cached reading)
        self.refresh()

    def refresh(self) -> float:
        """Read the clock now (the caller's timer keeps the cached bound current); returns it."""
        now = float(self._clock())
        self._now = now
        self._bound = now + self.tolerance if now > 0.0 else float("inf")
        return now

    def restart(self, k: int) -> None:
        """Arm ``k`` resumed after a silence: its clock may have restarted (floor and last forgotten)."""
        self.floor[k] = None
        self.last[k] = None

    def paired(self, stamps: list[float]) -> None:
        """A set was paired from these stamps (one per arm): each arm's floor moves to its stamp."""
        for k, s in enumerate(stamps):
            f = self.floor[k]
            if f is None or s > f:
                self.floor[k] = s

    def check(self, k: int, stamp: float) -> str | None:
        """None if arm ``k``'s ``stamp`` is accepted (then it is the arm's last), else why not (one
        line). A refusal changes nothing but the refusal counts."""
        why = self._check(k, stamp)
        if why is None:
            self.streak[k] = 0
            self.last[k] = stamp
        else:
            self.streak[k] += 1
        return why

    def _check(self, k: int, stamp: float) -> str | None:
        floor = self.floor[k]
        if floor is not None and stamp < floor:
            self.refused["backwards"] += 1
            return (
                f"went backwards: {stamp:.9f} s, before {floor:.9f} s of the last set computed from this "
                "arm; refused, nothing changes"
            )
        if stamp > self._bound:
            now = self.refresh()  # never refuse on a cached reading: read the clock at the check
            self.clock_reads += 1
            if stamp > self._bound:
                self.refused["future"] += 1
                if stamp - now > MISMATCH_S and self.streak[k] + 1 >= MISMATCH_STREAK:
                    self.mismatch = (
                        f"joint-state stamps ({stamp:.3f} s) lie {stamp - now:.6g} s ahead of the "
                        f"node's clock ({now:.3f} s): wall-time stamps while the node uses sim time? "
                        "(use_sim_time); every such state is refused"
                    )
                return (
                    f"in the future: {stamp:.9f} s, more than {self.tolerance:g} s after the node's clock "
                    f"{now:.9f} s (read at this check); refused, nothing changes"
                )
        now = self._now
        on_clock = now > 0.0 and stamp >= now - MISMATCH_S
        # the jump is measured from the arm's floor (its stamp in the last paired set, which every arm's state
        # confirmed), not from its last accepted stamp: one message stamped far back before the first set (no
        # floor yet) became the anchor and every valid state after it was a "jump", forever (the fuzz test)
        last = floor
        if not on_clock and self.max_jump is not None and last is not None and stamp - last > self.max_jump:
            self.refused["jump"] += 1
            return (
                f"jumped ahead: {stamp:.9f} s, {stamp - last:.6g} s after the last set's stamp {last:.9f} s "
                f"(more than max_stamp_jump {self.max_jump:g} s, and the node's clock does not vouch for it); "
                "refused, never followed"
            )
        if on_clock:
            if self.mismatch:
                self.mismatch = ""
        elif now > 0.0 and not self.mismatch:
            self.mismatch = (
                f"joint-state stamps ({stamp:.3f} s) lie {now - stamp:.6g} s behind the node's clock "
                f"({now:.3f} s): sim-time stamps while the node runs on wall time? (set use_sim_time "
                "true); stamps are bounded by their own stream only"
            )
        return None
