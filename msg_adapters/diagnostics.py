"""Diagnostics: ``diagnostic_msgs/DiagnosticStatus`` and ``DiagnosticArray`` builders.

Values become ``KeyValue`` strings: ``str`` as is, ``bool`` as ``"true"``/``"false"``,
integers in decimal, floats with ``repr`` (shortest round-trip form, ``nan``/``inf`` kept),
arrays and sequences of numbers as ``"[a, b, c]"`` (JSON-like), anything else with ``str``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from msg_adapters.errors import InvalidDiagnostic
from msg_adapters.time import StampLike, to_time_msg

#: Level names accepted by ``diagnostic_status`` (also ints 0–3 and the message's bytes constants).
LEVELS = {"OK": 0, "WARN": 1, "ERROR": 2, "STALE": 3}


def _level_byte(level: int | bytes | str) -> bytes:
    if isinstance(level, str):
        value = LEVELS.get(level.upper())
    elif isinstance(level, (bytes, bytearray)):
        value = level[0] if len(level) == 1 else None
    elif isinstance(level, (int, np.integer)) and not isinstance(level, bool):
        value = int(level)
    else:
        value = None
    if value is None or value not in LEVELS.values():
        raise InvalidDiagnostic("level", f"{level!r} is not a diagnostic level (OK=0, WARN=1, ERROR=2, STALE=3)")
    return bytes([value])


def format_value(value: Any) -> str:
    """The ``KeyValue.value`` string of a Python / numpy value (see the module docstring)."""
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.ndarray) or (
        isinstance(value, (list, tuple)) and all(isinstance(v, (int, float, np.number)) for v in value)
    ):
        return "[" + ", ".join(format_value(v) for v in np.asarray(value).reshape(-1).tolist()) + "]"
    return str(value)


def diagnostic_status(
    name: str,
    level: int | bytes | str,
    message: str,
    values: Mapping[str, Any] | None = None,
    hardware_id: str = "",
) -> DiagnosticStatus:
    """A ``DiagnosticStatus``.

    Args:
        name: status name, e.g. ``"id_node: input health"``.
        level: 0–3, ``DiagnosticStatus.OK`` … ``STALE`` (bytes), or ``"OK"``/``"WARN"``/
            ``"ERROR"``/``"STALE"``.
        message: one-line summary.
        values: key → value pairs, formatted by ``format_value`` (insertion order kept).
        hardware_id: optional hardware id.

    Raises:
        InvalidDiagnostic: unknown level (``.field == "level"``).
    """
    status = DiagnosticStatus()
    status.level = _level_byte(level)
    status.name = str(name)
    status.message = str(message)
    status.hardware_id = str(hardware_id)
    if values:
        status.values = [KeyValue(key=str(k), value=format_value(v)) for k, v in values.items()]
    return status


def diagnostic_array(statuses: Iterable[DiagnosticStatus], stamp: StampLike = None) -> DiagnosticArray:
    """A ``DiagnosticArray`` of statuses with ``header.stamp`` (float s, Time, rclpy Time, None → 0)."""
    msg = DiagnosticArray()
    msg.header.stamp = to_time_msg(stamp)
    msg.status = list(statuses)
    return msg


def status_values(status: DiagnosticStatus) -> dict[str, str]:
    """The ``values`` of a status as a dict (for tests and tools)."""
    return {kv.key: kv.value for kv in status.values}
