"""toppra (PyPI, a test oracle only) on a coop_dynamics joint path, with Pinocchio's inverse dynamics.

toppra times one robot's path under torque limits; the closed chain's ``zero_internal`` inverse
dynamics is one ``pin.rnea`` of a model in which every arm carries 1/r of the object at C
(``benchmarks/lean_pinocchio.py``, tested equal to coop_dynamics), so toppra sees the whole team as
one robot. toppra states its torque constraint with constant limits (no speed term): the envelope
without its speed term.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint
from toppra.interpolator import AbstractGeometricPath

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from lean_pinocchio import LeanPinocchio  # noqa: E402

toppra.setup_logging("CRITICAL")


class ToppraPath(AbstractGeometricPath):
    """A :class:`coop_dynamics.load.joint_path.JointPath` (or any ``s -> (q, q', q'')``) as toppra's path."""

    def __init__(self, path, dof: int) -> None:
        self._path = path
        self._dof = dof

    def __call__(self, path_positions, order: int = 0):
        s = np.atleast_1d(np.asarray(path_positions, dtype=float))
        out = self._path(s)[order]
        return out[0] if np.ndim(path_positions) == 0 else out

    @property
    def dof(self) -> int:
        return self._dof

    @property
    def path_interval(self):
        return np.array([0.0, 1.0])

    @property
    def waypoints(self):  # pragma: no cover - not used by TOPPRA
        return None


def lean_inverse_dynamics(system, mass: float, payload: str | None = None):
    """Pinocchio's zero-internal inverse dynamics ``(q, dq, ddq) -> tau`` of the team carrying ``mass`` kg."""
    sys_m = system.with_object(system.obj.with_mass(mass, payload or system.payload))
    lean = LeanPinocchio(sys_m, system.source)
    return lambda q, dq, ddq: lean.inverse_dynamics(np.asarray(q, float), np.asarray(dq, float), np.asarray(ddq, float))


def toppra_duration(
    inv_dyn, torque_limits: np.ndarray, path, dof: int, s: np.ndarray, sd_start: float = 0.0, sd_end: float = 0.0
) -> tuple[float, np.ndarray]:
    """toppra's minimal duration on the grid ``s`` (interpolation scheme, seidel), and its ds/dt there."""
    lim = np.column_stack([-np.asarray(torque_limits, float), np.asarray(torque_limits, float)])
    pc = toppra.constraint.JointTorqueConstraint(
        inv_dyn, lim, np.zeros(dof), discretization_scheme=toppra.constraint.DiscretizationType.Interpolation
    )
    algo = toppra.algorithm.TOPPRA(
        [pc], ToppraPath(path, dof), gridpoints=np.asarray(s, float), solver_wrapper="seidel"
    )
    _, sd, _ = algo.compute_parameterization(sd_start, sd_end)
    if sd is None:
        return float("nan"), np.full(len(s), np.nan)
    return float(np.sum(2 * np.diff(s) / (sd[:-1] + sd[1:]))), sd
