"""Integrators of the closed-chain forward model for offline runs and the plant node.

The state is ``(q, dq)`` of all joints; the accelerations come from
:func:`coop_dynamics.dynamics.closed_chain.forward_dynamics` (the same equations compiled in
:mod:`coop_dynamics.dynamics.kernel` when the extension is built). A classical fixed-step RK4 step is
followed by a projection back onto the constraint manifold (positions by Gauss-Newton on the
loop residual, rates by the I~-weighted projection onto ``Lambda dq = 0``), so the loop stays
closed to ~1e-12 m however long the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence, Union

import numpy as np

from coop_dynamics.dynamics.closed_chain import constraint_violation, project_position, project_velocity
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.model.system import System

if TYPE_CHECKING:  # imported where it is used (the kernel loads the compiled extension)
    from coop_dynamics.dynamics.kernel import Workspace

TorqueInput = Union[np.ndarray, Sequence[float], Callable[[float, np.ndarray, np.ndarray], np.ndarray]]


class SimulationDiverged(CoopDynamicsError):
    """The integration produced non-finite values or an energy blow-up."""


@dataclass
class Trajectory:
    """A joint trajectory of the closed chain sampled at times ``t``.

    Attributes:
        t: ``(T,)`` s.
        q, dq, ddq: ``(T, N)`` rad, rad/s, rad/s^2.
        tau: ``(T, N)`` the torques applied (N m), if known.
        grasp_wrenches: ``(T, r, d)`` from the forward model, if known.
        joint_names: the N joint names, config order.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    joint_names: tuple[str, ...]
    tau: np.ndarray | None = None
    grasp_wrenches: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)


def _torque_function(
    system: System, torques: TorqueInput | None, dt_out: float
) -> Callable[[float, np.ndarray, np.ndarray], np.ndarray]:
    if torques is None:
        const = np.array(system.constant_torques, dtype=float)
        return lambda t, q, dq: const
    if callable(torques):
        return torques
    arr = np.asarray(torques, dtype=float)
    if arr.ndim == 1:
        if arr.shape != (system.dof,):
            raise ValueError(f"torques: expected {system.dof} values, got {arr.shape[0]}")
        return lambda t, q, dq: arr
    if arr.ndim == 2 and arr.shape[1] == system.dof:
        # zero-order hold on the output grid
        def held(t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
            k = min(int(np.floor(t / dt_out + 1e-9)), arr.shape[0] - 1)
            return arr[k]

        return held
    raise ValueError(f"torques: expected shape ({system.dof},) or (T, {system.dof}), got {arr.shape}")


class Integrator:
    """Fixed-step RK4 of the closed chain with projection onto the constraints.

    Keeps its state; ``step(tau)`` advances by ``dt`` with the torques held constant over the
    step (what a motor command does). Used by :func:`simulate` and by the plant node.

    After each step the loop residual and the velocity-constraint violation are read off the
    chain terms of the new state (which the next step's first RK4 stage reuses); only when they
    exceed ``tolerance`` are positions and rates projected back onto the constraint manifold.
    """

    def __init__(
        self, system: System, q0: np.ndarray, dq0: np.ndarray, dt: float, project: bool = True, tolerance: float = 1e-12
    ) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.system = system
        self.dt = float(dt)
        self.project = project
        self.tolerance = float(tolerance)
        self.t = 0.0
        self.q = np.array(q0, dtype=float)
        self.dq = np.array(dq0, dtype=float)
        self.projections = 0
        if project:
            self.q = project_position(system, self.q)
            self.dq = project_velocity(system, self.q, self.dq)
        # the compiled RK4 step when the extension is built (coop_dynamics.dynamics.backend), else the
        # numpy reference; same equations
        from coop_dynamics.dynamics.backend import backend_for

        self._backend = backend_for(system)
        self._info: np.ndarray | None = None  # plant_step's info of the current state (see max_speed)
        self._info_state: tuple[np.ndarray | None, np.ndarray | None] = (None, None)  # the state info is of
        self._terms = self._backend.state_terms(self.q, self.dq)  # the numpy path's, reused by the first stage

    def max_speed(self) -> float:
        """Largest |dq| of the current state, rad/s."""
        info = self._info
        if info is not None and self._info_state[0] is self.q and self._info_state[1] is self.dq:
            return float(info[2])
        return float(np.max(np.abs(self.dq))) if self.dq.size else 0.0

    def object_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(position of C, rotation, twist ``[v_C; w]``) of the current state through arm 1, or None
        without the compiled kernel; computed by the step that made the state when it could."""
        info = self._info
        if info is not None and self._info_state[0] is self.q and self._info_state[1] is self.dq:
            return info[3:6], info[6:15].reshape(3, 3), info[15:21]
        return self._backend.object_state(self.q, self.dq)

    @property
    def compiled(self) -> bool:
        """True when the steps run in the compiled kernel."""
        return self._backend.compiled

    @property
    def kernel(self) -> Workspace | None:
        """The :class:`~coop_dynamics.dynamics.kernel.Workspace` the steps run in, or None."""
        return self._backend.workspace

    def _fd(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, terms=None) -> tuple[np.ndarray, np.ndarray]:
        """(ddq, grasp wrenches) of the closed-chain forward dynamics."""
        try:
            return self._backend.forward_dynamics(q, dq, tau, terms)
        except FloatingPointError as exc:  # the compiled kernel's non-finite input or result
            raise SimulationDiverged(str(exc)) from None

    def accelerations(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return self._fd(q, dq, tau)[0]

    def current(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ddq, grasp wrenches) at the current state (reuses the cached chain terms)."""
        return self._fd(self.q, self.dq, tau, self._terms)

    def _project(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Back onto the constraint manifold (the backend's; the numpy reference if the compiled Gauss-Newton stalls)."""
        done = self._backend.project(q, dq)
        if done is None:
            self._project_reference(q, dq)
            return
        self.q, self.dq = done
        self.projections += 1

    def _project_reference(self, q: np.ndarray, dq: np.ndarray) -> None:
        """The numpy reference projection, for a state the compiled Gauss-Newton did not close."""
        self.q = project_position(self.system, q)  # raises LoopClosureError if it cannot either
        self.dq = project_velocity(self.system, self.q, dq)
        self.projections += 1

    def _violation(self, terms) -> float:
        """Largest loop residual (position, m; rotation matrix entries) and velocity-constraint violation."""
        return constraint_violation(self.system, terms, self.dq)

    def step(self, tau: np.ndarray, torque_fn: Callable | None = None) -> None:
        """Advance one step of ``dt``. ``torque_fn(t, q, dq)``, if given, is evaluated at each stage."""
        h = self.dt
        q, dq, t = self.q, self.dq, self.t
        self._info = None
        backend = self._backend
        if torque_fn is None:
            # compiled: the step, the projection when needed, the new rates' maximum and the object's state in
            # one call; None (the numpy backend): the reference RK4 below
            try:
                done = backend.plant_step(q, dq, tau, h, self.tolerance if self.project else math.inf)
            except FloatingPointError:
                raise SimulationDiverged(f"non-finite state at t = {t + h:.6f} s") from None
            if done is not None:
                q_new, dq_new, info = done
                self.q, self.dq, self.t = q_new, dq_new, t + h
                if info[1] < 0:  # Gauss-Newton did not close the loop in C
                    self._project_reference(q_new, dq_new)
                    return
                self.projections += info[1] > 0
                self._info, self._info_state = info, (self.q, self.dq)
                return
        f = (lambda tt, qq, vv: torque_fn(tt, qq, vv)) if torque_fn is not None else (lambda tt, qq, vv: tau)
        k1v = self._fd(q, dq, f(t, q, dq), self._terms)[0]
        k1q = dq
        q2, v2 = q + 0.5 * h * k1q, dq + 0.5 * h * k1v
        k2v = self.accelerations(q2, v2, f(t + 0.5 * h, q2, v2))
        q3, v3 = q + 0.5 * h * v2, dq + 0.5 * h * k2v
        k3v = self.accelerations(q3, v3, f(t + 0.5 * h, q3, v3))
        q4, v4 = q + h * v3, dq + h * k3v
        k4v = self.accelerations(q4, v4, f(t + h, q4, v4))
        q_new = q + h / 6.0 * (k1q + 2 * v2 + 2 * v3 + v4)
        dq_new = dq + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if not (np.all(np.isfinite(q_new)) and np.all(np.isfinite(dq_new))):
            raise SimulationDiverged(f"non-finite state at t = {t + h:.6f} s")
        self.q, self.dq, self.t = q_new, dq_new, t + h
        terms = backend.state_terms(q_new, dq_new)  # numpy: reused by the next step's first stage
        if self.project and backend.violation(q_new, dq_new, terms) > self.tolerance:
            self._project(q_new, dq_new)
            terms = backend.state_terms(self.q, self.dq)
        self._terms = terms


def simulate(
    system: System,
    torques: TorqueInput | None = None,
    duration: float = 2.0,
    dt: float = 1e-3,
    substeps: int = 1,
    q0: np.ndarray | None = None,
    dq0: np.ndarray | None = None,
    project: bool = True,
    progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Forward simulation of the closed chain (eqs. 26-27) from rest or a given state.

    Args:
        system: the system.
        torques: ``None`` (the config's constant torques), a constant ``(N,)`` vector, a
            ``(T, N)`` array held over each output step, or ``f(t, q, dq) -> (N,)``.
        duration: s. Rows run from t = 0 to ``duration`` inclusive.
        dt: output step, s. The integrator takes ``substeps`` RK4 steps per output step.
        q0, dq0: initial state (default: the config's).
        project: keep the loop closed by projection after every step.
        progress: called with the fraction done (0..1) now and then.

    Returns:
        A :class:`Trajectory` with ``ddq``, ``tau`` and ``grasp_wrenches`` at every row.
    """
    if not duration >= 0 or not dt > 0:
        raise ValueError("duration must be >= 0 and dt > 0")
    n_out = int(round(duration / dt)) + 1
    tau_fn = _torque_function(system, torques, dt)
    q0 = system.initial_positions if q0 is None else q0
    dq0 = system.initial_velocities if dq0 is None else dq0
    integ = Integrator(system, q0, dq0, dt / substeps, project)
    n = system.dof
    t = np.arange(n_out) * dt
    qs, dqs, ddqs, taus = (np.empty((n_out, n)) for _ in range(4))
    wrenches = np.empty((n_out, len(system.arms), system.task_dim))
    callable_torque = callable(torques)
    for k in range(n_out):
        tau_k = np.asarray(tau_fn(integ.t, integ.q, integ.dq), dtype=float)
        ddq_k, wrench_k = integ.current(tau_k)
        qs[k], dqs[k], ddqs[k], taus[k] = integ.q, integ.dq, ddq_k, tau_k
        wrenches[k] = wrench_k
        if k == n_out - 1:
            break
        for _ in range(substeps):
            integ.step(np.asarray(tau_fn(integ.t, integ.q, integ.dq), dtype=float), tau_fn if callable_torque else None)
        integ.t = (k + 1) * dt  # no drift of the output grid
        if progress is not None and (k % 100 == 0):
            progress(k / max(n_out - 1, 1))
    if progress is not None:
        progress(1.0)
    return Trajectory(t, qs, dqs, ddqs, system.joint_names, taus, wrenches)
