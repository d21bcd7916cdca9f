"""Progress lines: a small text progress bar on stderr, tasks done of a study, a simulation's sim time."""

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
        sys.stderr.write(
            f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {100 * fraction:5.1f}% {elapsed:6.1f} s"
        )
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()


class TaskProgress:
    """Tasks done / left, elapsed and ETA on stderr (one line, redrawn); silent when not ``enabled``.

    ``done`` counts the tasks finished in this run, ``skipped`` those a resumed study found done;
    the ETA extrapolates this run's rate to the tasks left.
    """

    def __init__(self, label: str, total: int, skipped: int = 0, enabled: bool = True) -> None:
        self.label, self.total, self.skipped, self.enabled = label, total, skipped, enabled
        self.done, self.start, self.last = 0, time.monotonic(), -1.0

    def line(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        finished = self.skipped + self.done
        left = self.total - finished
        elapsed = now - self.start
        rate = self.done / elapsed if elapsed > 0 and self.done else 0.0
        eta = f"ETA {left / rate:6.1f} s" if rate > 0 else "ETA    ? s"
        frac = finished / self.total if self.total else 1.0
        width = 30
        filled = int(round(width * frac))
        return (
            f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {finished}/{self.total} tasks, "
            f"{left} left, {elapsed:6.1f} s, {eta}"
        )

    def update(self, done_now: int) -> None:
        """``done_now`` more tasks finished."""
        self.done += done_now
        if not self.enabled:
            return
        now = time.monotonic()
        finished = self.skipped + self.done >= self.total
        if not finished and now - self.last < 0.2:
            return
        self.last = now
        sys.stderr.write("\r" + self.line(now))
        if finished:
            sys.stderr.write("\n")
        sys.stderr.flush()


class SimProgress:
    """``simulating: t / total s sim`` on stdout: redrawn in place every 0.2 s on a terminal, one line every 5 s
    otherwise (a log); :meth:`done` clears the terminal line."""

    def __init__(self, total_s: float) -> None:
        self.total = total_s
        self.last = 0.0
        self.tty = sys.stdout.isatty()

    def update(self, done_s: float) -> None:
        now = time.monotonic()
        if now - self.last < (0.2 if self.tty else 5.0):
            return
        self.last = now
        text = f"  simulating: {done_s:5.2f} / {self.total:.2f} s sim"
        print(("\r" + text) if self.tty else text, end="" if self.tty else "\n", flush=True)

    def done(self) -> None:
        if self.tty:
            print("\r" + " " * 50 + "\r", end="", flush=True)
