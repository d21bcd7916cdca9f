"""ROS domain ids reserved for one process: how tests and benchmarks keep their nodes apart.

Every process that starts ROS 2 nodes for a test or a benchmark first reserves an id with
:func:`reserve_domain` and sets ``ROS_DOMAIN_ID`` to it. The reservation is ROS's own
``domain_coordinator`` (ros-jazzy-domain-coordinator, what launch_testing uses): a bound TCP
port ``32768 + id`` held until :func:`release_domain` or the end of the process, so two runs on
one machine never share a domain. No rclpy import (pytest's conftest uses it before rclpy starts).
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Iterable

import domain_coordinator

_held: dict[int, AbstractContextManager[int]] = {}


def reserve_domain(candidates: Iterable[int]) -> int | None:
    """Reserve the first id of ``candidates`` that no process holds; None if all are held.

    Ids this process holds already are skipped.
    """
    free = [d for d in candidates if d not in _held]
    if not free:
        return None
    order = iter(free)

    def selector() -> int:
        try:
            return next(order)
        except StopIteration:
            raise LookupError from None  # every candidate is taken: ends domain_id()'s search

    reservation = domain_coordinator.domain_id(selector)
    try:
        domain_id = reservation.__enter__()
    except (LookupError, RuntimeError):
        return None
    _held[domain_id] = reservation
    return domain_id


def reserve_in_range(lowest: int, highest: int, start: int = 0) -> int | None:
    """Reserve an id in ``lowest..highest``, trying ``lowest + start`` first and going round; None if all are held."""
    span = highest - lowest + 1
    return reserve_domain(lowest + (start + k) % span for k in range(span))


def release_domain(domain_id: int) -> None:
    """Give back an id from :func:`reserve_domain` (no-op if this process does not hold it)."""
    reservation = _held.pop(domain_id, None)
    if reservation is not None:
        reservation.__exit__(None, None, None)


def held_domains() -> list[int]:
    """The ids this process holds."""
    return sorted(_held)
