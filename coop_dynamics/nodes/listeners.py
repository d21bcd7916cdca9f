"""Which of a node's publishers have subscribers, read every few milliseconds instead of per message.

A publish to a volatile topic nobody reads is wasted work (the middleware drops it), but asking
rcl for a topic's subscription count costs ~2 us: at a 1 kHz step with four topics that is
as much as the step's own bookkeeping. :class:`Listeners` keeps the answer for ``refresh``
seconds of wall time, so a new subscriber gets messages from at most that much later.
"""

from __future__ import annotations

import time
from typing import Any, Sequence


class Listeners:
    """``listeners.current()``: per publisher, whether it had a subscriber at the last reading."""

    def __init__(self, publishers: Sequence[Any], refresh: float = 0.01) -> None:
        self._counts = [pub.handle.get_subscription_count for pub in publishers]
        self._refresh = float(refresh)
        self._flags: list[bool] = []
        self._due = 0.0  # read at the first call

    def current(self) -> list[bool]:
        now = time.monotonic()
        if now >= self._due:
            self._flags = [count() > 0 for count in self._counts]
            self._due = now + self._refresh
        return self._flags

    def expire(self) -> None:
        """Read the counts again at the next :meth:`current` (e.g. right after subscribers were awaited)."""
        self._due = 0.0
