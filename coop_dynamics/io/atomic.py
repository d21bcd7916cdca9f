"""Output files written whole or not at all: a temporary file in the same folder, then a rename.

A full disk (or any other write error) in the middle of :func:`atomic_write` leaves the target
as it was (absent, or the previous version) and no temporary file; the error names the target
(:class:`~coop_dynamics.errors.OutputFileError`). :func:`atomic_files` does the same for a set of
files (``coop-dynamics paper`` on a full disk left 2 of its 4: issue 25): all or none.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import IO, Any, Iterator

from coop_dynamics.errors import OutputFileError

__all__ = ["atomic_files", "atomic_write", "write_text_atomic"]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w", **open_kwargs: Any) -> Iterator[IO[Any]]:
    """``with atomic_write(path) as fh: ...``: ``fh`` is a new temporary file beside ``path``
    (created with O_EXCL, mode 0600 then the umask's default), renamed onto ``path`` when the
    block ends without an exception, deleted otherwise.

    Raises:
        OutputFileError: the folder cannot be created or the file cannot be written or renamed
            (naming ``path``); an exception of the block propagates unchanged (the file is removed).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write: mode must be 'w' or 'wb', got {mode!r}")
    target = Path(path)
    folder = target.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as exc:
        raise OutputFileError(target, exc) from None
    tmp = Path(tmp_name)
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # what open() would have given the file
        except OSError:
            pass
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        _remove(tmp)
        if isinstance(exc, OutputFileError):
            raise
        raise OutputFileError(target, exc) from None
    except BaseException:
        _remove(tmp)
        raise


def _umask() -> int:
    """The process's umask, read without changing it (``os.umask`` would race other threads)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


def _remove(tmp: Path) -> None:
    try:
        tmp.unlink()
    except OSError:
        pass


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` with :func:`atomic_write`."""
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(text)


@contextlib.contextmanager
def atomic_files(folder: str | os.PathLike[str]) -> Iterator[Any]:
    """``with atomic_files(folder) as staged: write(staged("a.csv")); write(staged("b.json"))``: every file
    is written into a staging folder inside ``folder`` and, once the block ends without an exception,
    all are renamed into ``folder`` (renames need no space, so a full disk leaves none of them, not
    some); otherwise none is, and the staging folder is removed either way.

    Raises:
        OutputFileError: ``folder`` or the staging folder cannot be created, or a file cannot be written
            (naming its place in ``folder``), or renamed.
    """
    target = Path(folder)
    try:
        target.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(dir=target, prefix=".staging."))
    except OSError as exc:
        raise OutputFileError(target, exc) from None
    try:
        try:
            yield lambda name: stage / name
        except OutputFileError as exc:  # name the file where it was to go, not its staged place
            name = Path(exc.path).name
            raise OutputFileError(target / name, OSError(exc.errno, exc.strerror or str(exc))) from None
        for staged in sorted(stage.iterdir()):
            try:
                os.replace(staged, target / staged.name)
            except OSError as exc:
                raise OutputFileError(target / staged.name, exc) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
