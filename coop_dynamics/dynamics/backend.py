"""The one choice per system of compiled kernel or numpy reference: :func:`backend_for`.

Every caller that could run in the compiled kernel (:mod:`coop_dynamics.dynamics.kernel`) asks the
system's backend, once, and calls it; no caller tests for a kernel workspace. Two backends:

* :class:`CompiledBackend` - the kernel's :class:`~coop_dynamics.dynamics.kernel.Workspace`;
* :class:`NumpyBackend` - the numpy reference: without the extension, with
  ``COOP_DYNAMICS_PURE_PYTHON=1`` (read at every call, as :func:`~coop_dynamics.dynamics.kernel.available`),
  or for a system beyond the kernel's limits (:func:`~coop_dynamics.dynamics.kernel.model_for`).

The operations of this layer (forward dynamics, the constraint violation and projection, the loop
error) both backends run: the numpy one through :mod:`coop_dynamics.dynamics.closed_chain` and
:mod:`coop_dynamics.model.kinematics`. The operations whose numpy reference sits in a layer above
(the distributions in ``load/``, the control step in ``control/``: imports run one way, so this
module cannot call them) return ``None`` when the backend does not run the request; the caller
then runs its reference, which stays where it is, readable, and the tests' oracle. The numpy
backend returns ``None`` for all of them; the compiled one for the request features only the
reference has (:meth:`Backend.supports`: ``zero_internal``'s shares or pseudo-inverse split, a
caller's precomputed chain terms) and, for the linear distributions, for non-finite input, which
the reference carries through as numpy does (``bounded`` raises ``FloatingPointError`` on it, as
the kernel does). :meth:`Backend.plant_step` and :meth:`Backend.object_state` are the compiled
plant's one-call step and its object state: ``None`` from the numpy backend (the integrator's own
RK4 runs instead).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from coop_dynamics.dynamics import kernel
from coop_dynamics.dynamics.closed_chain import (
    ChainTerms,
    chain_terms,
    constraint_violation,
    forward_dynamics,
    project_position,
    project_velocity,
)
from coop_dynamics.model.kinematics import loop_closure_error
from coop_dynamics.model.system import RigidObject, System

#: the distributions the compiled kernel runs (every method of :mod:`coop_dynamics.load.distribution`)
KERNEL_METHODS = frozenset(("zero_internal", "optimal", "zero_internal_inertial", "bounded"))
_ndarray = np.ndarray


def backend_for(system: System) -> "Backend":
    """The backend of ``system``: compiled when the kernel is there, on and fits the system, else numpy.

    Both are built once per system and kept on the (immutable) system object, as the kernel's
    model is; the environment variable is read at every call. The returned backend is shared:
    for one whose payload can change, call :meth:`Backend.own`.
    """
    pair = system.__dict__.get("_backends")
    if pair is None:
        pair = system.__dict__.setdefault("_backends", _build(system))
    return pair[0] if kernel.available() else pair[1]


def _build(system: System) -> tuple["Backend", "Backend"]:
    """(the backend while the kernel is on, the numpy one)."""
    numpy_backend = NumpyBackend(system)
    model = kernel.compiled_model(system)
    return (numpy_backend if model is None else CompiledBackend(model.shared)), numpy_backend


class Backend:
    """What every backend answers; see the module docstring for the ``None`` rule."""

    #: True when the operations run in the compiled kernel
    compiled: bool = False
    #: the system the operations are of (a numpy backend of one's own carries its payload in it)
    system: System
    #: the kernel workspace the operations run in (None for the numpy backend)
    workspace: "kernel.Workspace | None" = None

    def own(self) -> "Backend":
        """A backend of one's own: its payload can change (:meth:`set_payload`) and its state is no one else's."""
        raise NotImplementedError

    def set_payload(self, obj: RigidObject) -> None:
        """Carry ``obj`` instead (a backend of one's own only: the shared one raises ValueError)."""
        raise NotImplementedError

    def supports(self, method: str, split: str = "equal", shares=None, terms: ChainTerms | None = None) -> bool:
        """True when this backend itself computes an inverse-dynamics request of ``method`` with these features."""
        return False

    # ------------------------------------------------------------ this layer's operations (both run them)
    def state_terms(self, q: np.ndarray, dq: np.ndarray) -> ChainTerms | None:
        """The chain terms of a state that the next operations reuse (None: the backend needs none)."""
        return None

    def forward_dynamics(self, q, dq, tau, terms: ChainTerms | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(ddq (N,), grasp wrenches (r, d)) of one sample (eqs. 20-27)."""
        raise NotImplementedError

    def violation(self, q: np.ndarray, dq: np.ndarray, terms: ChainTerms | None = None) -> float:
        """Largest loop residual (m; rotation entries) and ``Lambda dq`` of the state."""
        raise NotImplementedError

    def project(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(q, dq) onto the constraint manifold; None when the compiled Gauss-Newton does not close the loop."""
        raise NotImplementedError

    def loop_error(self, q: np.ndarray) -> float:
        """:func:`coop_dynamics.model.kinematics.loop_closure_error` of one sample."""
        raise NotImplementedError

    # ------------------------------------------------------------ None: not run here (see the module docstring)
    def plant_step(self, q, dq, tau, h: float, trigger: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """:meth:`kernel.Workspace.plant_step`, or None (the integrator's reference RK4 runs instead)."""
        return None

    def object_state(self, q, dq) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """:meth:`kernel.Workspace.object_state`, or None."""
        return None

    def inverse_dynamics(
        self,
        q,
        dq,
        ddq,
        method: str,
        weights: np.ndarray,
        split: str = "equal",
        shares=None,
        terms: ChainTerms | None = None,
        bounds: np.ndarray = kernel._NO_BOUNDS,
    ) -> tuple | None:
        """(tau, grasp wrenches, internal wrench, Y, object acceleration[, feasible for ``bounded``]) of one
        sample ``(N,)`` or a trajectory ``(T, N)``, shaped as the reference's; or None.

        ``bounds``: :func:`kernel.bounded_settings`, for ``bounded``.
        """
        return None

    def payload_torques(
        self,
        q,
        dq,
        ddq,
        method: str,
        weights: np.ndarray,
        objects: tuple[RigidObject, ...],
        split: str = "equal",
        shares=None,
    ) -> np.ndarray | None:
        """The kernel's inverse-dynamics output ``(T, P, L)`` of the trajectory at each of the P ``objects``, or None."""
        return None

    def capacity(
        self,
        q,
        dq,
        ddq,
        method: str,
        weights: np.ndarray,
        objects: tuple[RigidObject, RigidObject],
        masses: tuple[float, float],
        eps: float,
        split: str = "equal",
        shares=None,
    ) -> np.ndarray | None:
        """:meth:`kernel.Workspace.capacity` of the trajectory at the two ``objects`` of ``masses``, or None."""
        return None

    def internal_map(self, q: np.ndarray) -> np.ndarray | None:
        """G ``(P, N, nz)`` (``tau = tau_0 + G z``, eq. 8) at the configurations ``(P, N)``, or None."""
        return None


def _same_shape(q, dq, ddq, ndims: tuple[int, ...]) -> bool:
    """Inputs of one shape and of one of ``ndims`` (attribute checks for arrays: np.shape costs ~1 us each)."""
    if type(q) is np.ndarray and type(dq) is np.ndarray and type(ddq) is np.ndarray:
        return q.ndim in ndims and q.shape == dq.shape == ddq.shape
    return np.ndim(q) in ndims and np.shape(q) == np.shape(dq) == np.shape(ddq)


class CompiledBackend(Backend):
    """The compiled kernel, through one :class:`~coop_dynamics.dynamics.kernel.Workspace`."""

    compiled = True
    workspace: "kernel.Workspace"

    def __init__(self, workspace: "kernel.Workspace") -> None:
        self.workspace = workspace
        self.model = workspace.model
        self.system = workspace.model.system

    def own(self) -> "CompiledBackend":
        return CompiledBackend(self.model.workspace())

    def set_payload(self, obj: RigidObject) -> None:
        self.workspace.set_payload(obj)

    def supports(self, method: str, split: str = "equal", shares=None, terms: ChainTerms | None = None) -> bool:
        return method in KERNEL_METHODS and split == "equal" and shares is None and terms is None

    def forward_dynamics(self, q, dq, tau, terms=None):
        return self.workspace.forward_dynamics(q, dq, tau)

    def violation(self, q, dq, terms=None) -> float:
        return self.workspace.violation(q, dq)

    def project(self, q, dq):
        return self.workspace.project(q, dq)

    def loop_error(self, q) -> float:
        return self.workspace.loop_error(q)

    def plant_step(self, q, dq, tau, h, trigger):
        return self.workspace.plant_step(q, dq, tau, h, trigger)

    def object_state(self, q, dq):
        return self.workspace.object_state(q, dq)

    def inverse_dynamics(
        self, q, dq, ddq, method, weights, split="equal", shares=None, terms=None, bounds=kernel._NO_BOUNDS
    ):
        if terms is not None or shares is not None or split != "equal" or method not in KERNEL_METHODS:
            return None
        if type(q) is _ndarray and type(dq) is _ndarray and type(ddq) is _ndarray:  # the hot path, inline (0.3 us)
            shape = q.shape
            if shape != dq.shape or shape != ddq.shape or len(shape) not in (1, 2):
                return None
        elif not _same_shape(q, dq, ddq, (1, 2)):
            return None
        if method == "bounded":  # non-finite input raises, as the kernel does
            return self.workspace.inverse_dynamics(q, dq, ddq, method, weights, bounds)
        try:
            return self.workspace.inverse_dynamics(q, dq, ddq, method, weights, bounds)
        except FloatingPointError:  # non-finite input: the reference carries it through
            return None

    def _payloads(self, q, dq, ddq, method, split, shares, objects) -> np.ndarray | None:
        # an unknown method reaches the kernel, which refuses it (KeyError)
        if shares is not None or split != "equal" or not _same_shape(q, dq, ddq, (2,)):
            return None
        return np.stack([kernel.pack_payload(obj) for obj in objects])

    def payload_torques(self, q, dq, ddq, method, weights, objects, split="equal", shares=None):
        payloads = self._payloads(q, dq, ddq, method, split, shares, objects)
        if payloads is None:
            return None
        try:  # the arm and kinematic terms once per sample, every payload distributed
            return self.workspace.inverse_dynamics_raw(q, dq, ddq, method, weights, payloads)
        except FloatingPointError:  # non-finite input: the reference carries it through
            return None

    def capacity(self, q, dq, ddq, method, weights, objects, masses, eps, split="equal", shares=None):
        payloads = self._payloads(q, dq, ddq, method, split, shares, objects)
        if payloads is None:
            return None
        try:
            return self.workspace.capacity(q, dq, ddq, method, weights, payloads, masses, eps)
        except FloatingPointError:  # non-finite input or torques: the reference names them
            return None

    def internal_map(self, q):
        zero = np.zeros_like(q)
        return self.workspace.id_parts(q, zero, zero)[2]


class NumpyBackend(Backend):
    """The numpy reference (:mod:`coop_dynamics.dynamics.closed_chain`, :mod:`coop_dynamics.model.kinematics`)."""

    def __init__(self, system: System, shared: bool = True) -> None:
        self.base = system
        self.system = system
        self._shared = shared

    def own(self) -> "NumpyBackend":
        return NumpyBackend(self.base, shared=False)

    def set_payload(self, obj: RigidObject) -> None:
        """The numpy reference computes for a copy of the system carrying ``obj``.

        Raises:
            ValueError: on a system's shared backend (as the compiled one's read-only payload).
        """
        if self._shared:
            raise ValueError("the system's shared backend carries the system's own object: use own()")
        self.system = self.base if obj is self.base.obj else dataclasses.replace(self.base, obj=obj)

    def state_terms(self, q, dq):
        return chain_terms(self.system, q, dq)

    def forward_dynamics(self, q, dq, tau, terms=None):
        fd = forward_dynamics(self.system, q, dq, tau, terms)
        return fd.ddq, fd.grasp_wrenches

    def violation(self, q, dq, terms=None) -> float:
        return constraint_violation(self.system, chain_terms(self.system, q, dq) if terms is None else terms, dq)

    def project(self, q, dq):
        q_new = project_position(self.system, q)  # raises LoopClosureError if it cannot close the loop
        return q_new, project_velocity(self.system, q_new, dq)

    def loop_error(self, q) -> float:
        return loop_closure_error(self.system, q)
