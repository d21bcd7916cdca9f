"""ROS domain ids held with a lock file: how tests and benchmarks keep their processes apart.

Every process that starts ROS 2 nodes for a test or a benchmark first takes an id with
:func:`lock_domain` and sets ``ROS_DOMAIN_ID`` to it: an exclusive ``flock`` on
``<lock dir>/<id>.lock`` (``$COOP_ROS_DOMAIN_LOCK_DIR``, default
``<tmp>/coop_dynamics_ros_domains``) held until :func:`unlock_domain` or the end of the
process, so two runs on one machine never share a domain. No ROS import (pytest's conftest
uses it before rclpy is initialised).
"""
from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from typing import Iterable

_held: dict[int, int] = {}


def domain_lock_dir() -> Path:
    """Folder of the per-domain lock files (``$COOP_ROS_DOMAIN_LOCK_DIR`` overrides)."""
    env = os.environ.get("COOP_ROS_DOMAIN_LOCK_DIR")
    return Path(env) if env else Path(tempfile.gettempdir()) / "coop_dynamics_ros_domains"


def lock_domain(candidates: Iterable[int], owner: str = "") -> int | None:
    """Take the first id of ``candidates`` that no process holds; None if all are held.

    The lock file then holds ``<pid> <owner>``. Ids this process holds already are skipped.
    """
    lock_dir = domain_lock_dir()
    lock_dir.mkdir(parents=True, exist_ok=True)
    for domain_id in candidates:
        if domain_id in _held:
            continue
        fd = os.open(lock_dir / f"{domain_id}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {owner}".rstrip().encode() + b"\n")
        _held[domain_id] = fd
        return domain_id
    return None


def unlock_domain(domain_id: int) -> None:
    """Give back an id from :func:`lock_domain` (no-op if this process does not hold it)."""
    fd = _held.pop(domain_id, None)
    if fd is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


def held_domains() -> list[int]:
    """The ids this process holds."""
    return sorted(_held)
