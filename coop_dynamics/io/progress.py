"""A small text progress bar on stderr."""
from __future__ import annotations

import sys
import time


class Progress:
    """A small text progress bar on stderr (no dependency); silent when ``enabled`` is false."""

    def __init__(self, label: str, enabled: bool = True) -> None:
        self.label, self.enabled, self.start, self.last = label, enabled, time.monotonic(), -1.0

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if fraction < 1.0 and now - self.last < 0.2:
            return
        self.last = now
        width = 30
        filled = int(round(width * fraction))
        elapsed = now - self.start
        sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {100 * fraction:5.1f}% {elapsed:6.1f} s")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()
