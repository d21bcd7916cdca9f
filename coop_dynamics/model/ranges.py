"""Numeric ranges of node parameters, ROS-free: what rcl_interfaces' ``FloatingPointRange`` and
``IntegerRange`` say, and the same check rclpy applies to them.

Every node parameter table (:mod:`coop_dynamics.control.settings`,
:mod:`coop_dynamics.control.plant_settings`, the reference and recorder nodes) gives each
numeric parameter a :class:`Range`; the node builds its descriptor from it (rcl then refuses an
out-of-range value of the declared type before the node's own callback runs) and the node's
validators call :meth:`Range.check` too, so a value of the other type (an integer given for a
double: rcl applies a ``FloatingPointRange`` to doubles only), an element of an array parameter
and a value given at start-up are held to the same bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: rclpy's ``Node.PARAM_REL_TOL``: a double within this relative distance of a bound is on it
REL_TOL = 1e-6


@dataclass(frozen=True)
class Range:
    """Closed interval ``[minimum, maximum]``, optionally on a grid of ``step`` from ``minimum``.

    Attributes:
        minimum, maximum: the bounds (both allowed; finite).
        step: 0 = any value in between; else ``minimum + k * step`` (or ``maximum``).
        integer: an ``IntegerRange`` (whole numbers) instead of a ``FloatingPointRange``.
    """

    minimum: float
    maximum: float
    step: float = 0.0
    integer: bool = False

    def __post_init__(self) -> None:
        if not (
            math.isfinite(self.minimum)
            and math.isfinite(self.maximum)
            and self.minimum <= self.maximum
            and self.step >= 0
        ):
            raise ValueError(f"bad range {self}")

    def contains(self, value: Any) -> bool:
        """True if ``value`` (a number) lies in the range, by rclpy's rule for its descriptor type."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        lo, hi = self.minimum, self.maximum
        if self.integer:
            if not float(value).is_integer():
                return False
            if value in (lo, hi):
                return True
            return lo < value < hi and (self.step == 0 or (value - lo) % self.step == 0)
        if math.isclose(value, lo, rel_tol=REL_TOL) or math.isclose(value, hi, rel_tol=REL_TOL):
            return True
        if not lo < value < hi:
            return False
        if self.step == 0:
            return True
        return math.isclose(lo + round((value - lo) / self.step) * self.step, value, rel_tol=REL_TOL)

    def text(self) -> str:
        """``[a, b]`` (and the step, if any), as the node's messages and descriptors say it."""
        step = f" step {self.step:g}" if self.step else ""
        kind = "whole numbers in " if self.integer else ""
        return f"{kind}[{self.minimum:g}, {self.maximum:g}]{step}"

    def check(self, name: str, value: Any) -> None:
        """Nothing if ``value`` (a number, or every number of a list) is in the range, else a
        ValueError naming ``name``, the range and the value."""
        values = list(value) if isinstance(value, (list, tuple)) else [value]
        if not all(self.contains(v) for v in values):
            raise ValueError(f"{name} must lie within {self.text()}, got {value!r}")
