"""Stand-ins the tests put in place of the machine's resources."""

from __future__ import annotations

import errno
import os


class FillingFile:
    """A file object that fails with ENOSPC once ``limit`` bytes were written (a full disk)."""

    def __init__(self, real, limit):
        self._real, self._left = real, limit

    def write(self, data):
        if len(data) > self._left:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._left -= len(data)
        return self._real.write(data)

    def __getattr__(self, name):
        return getattr(self._real, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._real.close()
