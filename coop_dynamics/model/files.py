"""Reading an input file whole, within a size limit, and only if it is a regular file (no ROS).

A FIFO given as a URDF or a config hung the reader (``open`` waits for a writer), a device or a
folder read forever or failed obscurely, and a 60 MB URDF took 76 s: :func:`read_regular_file` opens
without blocking, refuses anything but a regular file and anything over the limit before reading
it, and the error names the file and what is wrong (:class:`~coop_dynamics.errors.ConfigError`).
"""

from __future__ import annotations

import os
import stat

from coop_dynamics.errors import ConfigError

__all__ = ["read_regular_file"]


def read_regular_file(
    path: str | os.PathLike[str], max_bytes: int, key: str = "<file>", what: str = "the file"
) -> bytes:
    """The bytes of ``path``, at most ``max_bytes`` of them (``what`` names it in the "cannot read" error).

    Raises:
        ConfigError: (``key``, naming the file) unreadable, not a regular file, or larger than ``max_bytes``.
    """
    source = os.fspath(path)
    try:
        fd = os.open(source, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise ConfigError(key, f"cannot read {what} ({exc.strerror or exc})", source) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = (
                "a FIFO"
                if stat.S_ISFIFO(st.st_mode)
                else "a folder"
                if stat.S_ISDIR(st.st_mode)
                else "a device or socket"
            )
            raise ConfigError(key, f"is {kind}, not a regular file", source)
        if st.st_size > max_bytes:
            raise ConfigError(key, f"is {st.st_size} bytes, more than {max_bytes}: refused unread", source)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise ConfigError(key, f"cannot read {what} ({exc.strerror or exc})", source) from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:  # (it grew while read)
        raise ConfigError(key, f"is more than {max_bytes} bytes: refused", source)
    return data
