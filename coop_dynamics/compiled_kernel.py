"""The compiled per-step path of planar closed chains (the C extension ``_planar_kernel``).

:class:`CompiledPlanar` runs one RK4 step of the closed-chain forward dynamics, or one
forward-dynamics sample, in C: the equations of :mod:`coop_dynamics.planar_sample` (the planar
recursive Gibbs-Appell arm terms, the object merged into arm 1, the grasp constraints solved by
the Schur complement, eqs. 20-27), written out over C arrays. One RK4 step of the paper's team
takes a few microseconds there against ~0.7 ms in Python, which is what lets the plant node run
many times faster than real time.

The extension is optional: it is built by ``setup.py`` (colcon build, pip install,
``scripts/setup.sh``) when a C compiler is present. Without it :meth:`CompiledPlanar.for_system`
returns None and the callers use the Python path, whose results the tests hold equal to the
compiled ones (1e-12). ``COOP_DYNAMICS_PURE_PYTHON=1`` disables it at run time.
"""
from __future__ import annotations

import os

import numpy as np

from .errors import SingularConfigurationError
from .model import System

try:  # built by setup.py; absent on a machine without a C compiler
    from . import _planar_kernel as _kernel
except ImportError:  # pragma: no cover - depends on the build
    _kernel = None


def available() -> bool:
    """True when the extension is importable and not disabled by ``COOP_DYNAMICS_PURE_PYTHON``."""
    return _kernel is not None and os.environ.get("COOP_DYNAMICS_PURE_PYTHON", "") not in ("1", "true", "yes")


def _error(exc: ArithmeticError) -> Exception:
    kind, _, what = str(exc).partition(":")
    if kind == "singular":
        return SingularConfigurationError(what, float("inf"))
    return FloatingPointError(f"non-finite {what}")


class CompiledPlanar:
    """One planar system's constants packed for the C kernel (see the module docstring).

    Build with :meth:`for_system`. The methods take float64 arrays of length N (all joints,
    config order) and return new arrays.
    """

    def __init__(self, system: System) -> None:
        from .planar_sample import PlanarSample

        ps = PlanarSample.for_system(system)
        if ps is None:
            raise ValueError("CompiledPlanar needs a planar system (all joint axes along world z)")
        self.system = system
        self.n, self.r = ps.n, ps.r
        self.dof = ps.n * ps.r
        head = [float(ps.n), float(ps.r), ps.gravity[0], ps.gravity[1], ps.m_obj, ps.izz_obj]
        body: list[float] = []
        for a in ps.arms:
            body += [a.psi, a.bx, a.by, a.tx, a.ty, a.tool_yaw, a.gx, a.gy, a.grasp_yaw]
            for seq in (a.gamma, a.sigma, a.ox, a.oy, a.cx, a.cy, a.mass):
                body += list(seq)
            body += [v for row in a.izz for v in row]
        self.consts = np.array(head + body, dtype=float)

    @classmethod
    def for_system(cls, system: System) -> "CompiledPlanar | None":
        """The compiled evaluator, or None (not planar, extension missing or disabled, too large)."""
        from .planar import planar_constants

        if not available() or planar_constants(system) is None:
            return None
        c = planar_constants(system)
        if c.n > 16 or len(system.arms) > 8:
            return None
        return cls(system)

    def set_object(self, mass: float, izz: float) -> None:
        """Change the object's mass and inertia about z (the payload)."""
        self.consts[4] = float(mass)
        self.consts[5] = float(izz)

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ddq (N,), grasp wrenches (r, 3) as (fx, fy, nz)) of one sample (eqs. 20-27)."""
        ddq = np.empty(self.dof)
        wr = np.empty((self.r, 3))
        try:
            _kernel.forward_dynamics(self.consts, _f64(q), _f64(dq), _f64(tau), ddq, wr)
        except ArithmeticError as exc:
            raise _error(exc) from None
        return ddq, wr

    def rk4_step(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, float]:
        """One classical RK4 step of ``h`` with ``tau`` held: (q, dq, loop violation of the new state).

        The violation is the largest disagreement of the arms on the object's pose and twist
        (m, rad via sin/1-cos, m/s, rad/s), as :func:`coop_dynamics.planar_sample.loop_violation_planar`.

        Raises:
            SingularConfigurationError: a singular merged inertia or constraint matrix.
            FloatingPointError: the step produced non-finite values.
        """
        q_out = np.empty(self.dof)
        dq_out = np.empty(self.dof)
        try:
            viol = _kernel.rk4_step(self.consts, _f64(q), _f64(dq), _f64(tau), float(h), q_out, dq_out)
        except ArithmeticError as exc:
            raise _error(exc) from None
        return q_out, dq_out, viol

    def object_state(self, q: np.ndarray, dq: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``(x, y, yaw, vx, vy, wz)`` of the object's frame C through arm 1, world frame (eq. 13).

        The planar part of :func:`coop_dynamics.kinematics.object_pose` and the object twist
        ``v_C = v_e + w x s_1``; the height of C is constant in a planar system.
        """
        out = np.empty(6) if out is None else out
        _kernel.object_state(self.consts, _f64(q), _f64(dq), out)
        return out

    def control_step(self, q: np.ndarray, dq: np.ndarray, inp: np.ndarray, kp: np.ndarray, kd: np.ndarray,
                     method: str, weights: np.ndarray) -> tuple[int, np.ndarray]:
        """The planar computed-torque step of :class:`coop_dynamics.control.Controller` in C.

        Args:
            inp: ``[ref_x, ref_y, ref_z, ref_yaw, object_z, max_condition, ref_vel (6), ref_acc (6)]``.
            kp, kd: (6,) gains; method: ``zero_internal`` or ``optimal``; weights: (N,) Q's diagonal.

        Returns:
            ``(status, out)``: status 0 = done, 5 = a Jacobian's condition number reached
            ``max_condition`` (``out[layout['cond']]`` is it, the next value the arm index),
            6 = singular ``G^T Q G``, 7 = not supported (arms of other than three joints).
            ``out`` is sliced by :attr:`layout` (tau, forces, internal, y, acc_obj, ddq, acc, err,
            pos, vel, yaw, cond).
        """
        out = np.empty(self.layout["size"])
        code = _kernel.control_step(self.consts, _f64(q), _f64(dq), inp, kp, kd, _METHODS[method], weights, out)
        return code, out

    def inverse_dynamics_parts(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray):
        """The zero-internal inverse dynamics of one sample and what an internal wrench adds.

        Returns:
            ``(tau0 (N,), grasp wrenches (r, 3), G (N, nc), V (3 r, nc), Y (3,), object acceleration (3,))``
            with ``nc = 3 (r - 1)``: ``tau = tau0 + G z`` and grasp wrenches ``+ V z`` for an
            internal wrench z (eqs. 8, 28-31; ``G = J^T V``).

        Raises:
            FloatingPointError: a non-finite input.
        """
        n_dof, r = self.dof, self.r
        nc = 3 * (r - 1)
        out = np.empty(n_dof + 3 * r + n_dof * nc + 3 * r * nc + 6)
        try:
            _kernel.id_parts(self.consts, _f64(q), _f64(dq), _f64(ddq), out)
        except ArithmeticError as exc:
            raise _error(exc) from None
        i = n_dof + 3 * r
        g_end = i + n_dof * nc
        v_end = g_end + 3 * r * nc
        return (out[:n_dof], out[n_dof:i].reshape(r, 3), out[i:g_end].reshape(n_dof, nc),
                out[g_end:v_end].reshape(3 * r, nc), out[v_end:v_end + 3], out[v_end + 3:v_end + 6])

    @property
    def layout(self) -> dict[str, int]:
        """Offsets into :meth:`control_step`'s output."""
        lay = self.__dict__.get("_layout")
        if lay is None:
            lay = self.__dict__["_layout"] = _kernel.control_layout(self.dof, self.r)
        return lay

    def condition_number(self, jacobian: np.ndarray) -> float:
        """2-norm condition number of a 3 x 3 matrix (one-sided Jacobi SVD)."""
        return _kernel.cond3(_f64(jacobian).ravel())

    def loop_violation(self, q: np.ndarray, dq: np.ndarray) -> float:
        return _kernel.loop_violation(self.consts, _f64(q), _f64(dq))


_METHODS = {"zero_internal": 0, "optimal": 1}


def _f64(x) -> np.ndarray:
    a = x if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous else None
    return a if a is not None else np.ascontiguousarray(x, dtype=float)
