"""Private helpers shared by the adapters: numpy ⇄ ``array.array('d')`` and checks."""

from __future__ import annotations

import array
from typing import Any

import numpy as np


def as_f64(seq: Any) -> np.ndarray:
    """A float64 view (no copy) of a message's ``float64[]`` field, or a converted copy.

    Messages hold ``float64[]`` fields as ``array.array('d')``; those are viewed in place.
    """
    if type(seq) is array.array and seq.typecode == "d":
        return np.frombuffer(seq, dtype=np.float64)
    return np.asarray(seq, dtype=np.float64)


def to_f64_array(values: Any) -> array.array:
    """``array.array('d')`` of a 1-D float sequence, the fast form a message field accepts."""
    a = np.ascontiguousarray(values, dtype=np.float64)
    return array.array("d", a.tobytes())


def first_nonfinite(values: np.ndarray) -> int | None:
    """Index of the first NaN/Inf in a 1-D array, or None."""
    bad = np.flatnonzero(~np.isfinite(values))
    return int(bad[0]) if bad.size else None
