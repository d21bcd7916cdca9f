"""A private per-user cache of numpy arrays (reference_node's forward runs), safe on a shared machine.

* Folder: ``$COOP_DYNAMICS_CACHE``, else ``$XDG_CACHE_HOME/coop_dynamics``, else
  ``~/.cache/coop_dynamics`` (:func:`cache_dir`); created with mode 0700 when missing, and refused
  (no caching, a :class:`CacheWarning`) when it is not a folder owned by this user or when group or
  others may write to it (:func:`private_dir`).
* Writing (:func:`store`): a temporary file of a random name created with
  ``O_CREAT | O_EXCL | O_NOFOLLOW`` (mode 0600) in that folder, then ``os.replace`` onto the
  entry's name, so a planted symlink is never followed and a reader never sees half a file.
* Reading (:func:`load`): opened with ``O_NOFOLLOW``, must be a regular file of this user that no one
  else may write, an ``.npz`` without pickles, whose stored ``meta`` (e.g. the config's hash and the
  run's parameters) equals the expected one and whose arrays pass the caller's check. Anything else is
  a miss with a :class:`CacheWarning`: the caller computes again (and overwrites the entry).
"""

from __future__ import annotations

import json
import os
import secrets
import stat
import warnings
import zipfile
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

__all__ = ["CacheWarning", "cache_dir", "load", "private_dir", "store"]

_META = "__meta__"


class CacheWarning(UserWarning):
    """A cache folder or entry was refused (the result is computed instead)."""


def cache_dir() -> Path:
    """``$COOP_DYNAMICS_CACHE``, else ``$XDG_CACHE_HOME/coop_dynamics``, else ``~/.cache/coop_dynamics``."""
    env = os.environ.get("COOP_DYNAMICS_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "coop_dynamics"


def _unsafe(st: os.stat_result, what: str) -> str | None:
    """Why a file or folder of these stats is not private to this user (None: it is)."""
    if st.st_uid != os.getuid():
        return f"{what} is owned by uid {st.st_uid}, not by this user ({os.getuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{what} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})"
    return None


def private_dir(folder: str | os.PathLike[str]) -> Path | None:
    """``folder``, created (mode 0700) if missing, when it is safe to cache in; else None with a warning."""
    path = Path(folder)
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = os.stat(path)
    except OSError as exc:
        warnings.warn(
            f"cache folder {path}: cannot create it ({exc.strerror or exc}); not caching", CacheWarning, stacklevel=2
        )
        return None
    if not stat.S_ISDIR(st.st_mode):
        warnings.warn(f"cache folder {path}: is not a folder; not caching", CacheWarning, stacklevel=2)
        return None
    problem = _unsafe(st, f"cache folder {path}")
    if problem is not None:
        warnings.warn(f"{problem}; refusing to use it (not caching)", CacheWarning, stacklevel=2)
        return None
    return path


def store(file: str | os.PathLike[str], arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> bool:
    """Write ``arrays`` and ``meta`` (JSON-able) as the entry ``file`` (atomically); False if not cached."""
    target = Path(file)
    folder = private_dir(target.parent)
    if folder is None:
        return False
    tmp = folder / f".{target.name}.{secrets.token_hex(8)}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o600)
    except OSError as exc:
        warnings.warn(
            f"cache entry {target}: cannot create a temporary file ({exc.strerror or exc}); not caching",
            CacheWarning,
            stacklevel=2,
        )
        return False
    try:
        with os.fdopen(fd, "wb") as fh:
            payload: dict[str, Any] = {_META: np.array(json.dumps(dict(meta), sort_keys=True)), **arrays}
            np.savez(fh, **payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)  # replaces a symlink at `target` itself, never what it points to
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        warnings.warn(
            f"cache entry {target}: cannot write it ({exc.strerror or exc}); not caching", CacheWarning, stacklevel=2
        )
        return False
    return True


def load(
    file: str | os.PathLike[str],
    meta: Mapping[str, Any],
    names: tuple[str, ...],
    check: Callable[[dict[str, np.ndarray]], str | None] | None = None,
) -> dict[str, np.ndarray] | None:
    """The arrays ``names`` of the entry ``file`` if it is present, private and matches; else None.

    Args:
        meta: what the entry must have been stored with (compared as JSON).
        check: returns why the arrays are unusable (None: usable), e.g. a shape or a first sample.

    Warns:
        CacheWarning: the entry exists but is refused (not private, unreadable, another meta, check failed).
    """
    target = Path(file)
    try:
        fd = os.open(target, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        return None
    except OSError as exc:
        return _refuse(target, f"cannot open it ({exc.strerror or exc})")
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            return _refuse(target, "is not a regular file")
        problem = _unsafe(st, "it")
        if problem is not None:
            return _refuse(target, problem)
        try:
            with np.load(fh, allow_pickle=False) as data:
                stored = json.loads(str(data[_META][()]))
                if stored != json.loads(json.dumps(dict(meta), sort_keys=True)):
                    return _refuse(
                        target, "was stored for other inputs (its recorded config hash or parameters differ)"
                    )
                arrays = {n: np.array(data[n]) for n in names}
        except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as exc:
            return _refuse(target, f"is unreadable ({type(exc).__name__})")
    for n, a in arrays.items():
        if a.dtype.kind not in "fiu" or not np.all(np.isfinite(a)):
            return _refuse(target, f"array {n!r} is not finite numbers")
    why = check(arrays) if check is not None else None
    if why:
        return _refuse(target, why)
    return arrays


def _refuse(target: Path, why: str) -> dict[str, np.ndarray] | None:
    """Warn that the entry is refused; None (a miss)."""
    warnings.warn(f"cache entry {target} {why}; computing it again", CacheWarning, stacklevel=3)
    return None
