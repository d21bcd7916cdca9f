"""The compiled closed-chain kernel (the C extension ``_chain_kernel``) and the one place that chooses it.

The kernel computes, one sample at a time in C, what the numpy reference modules compute over
whole trajectories: each arm's FK, Jacobian, J-dot q-dot and the recursive Gibbs-Appell terms
I_m, Re_m (:mod:`~coop_dynamics.dynamics.gibbs_appell`), the object's Newton-Euler terms, the
closed-chain forward dynamics and RK4 step (:mod:`~coop_dynamics.dynamics.closed_chain`,
:mod:`~coop_dynamics.dynamics.simulation`), the inverse dynamics of every distribution
(:mod:`~coop_dynamics.load.distribution`; the parts tau_0, G, V of :mod:`~coop_dynamics.load.bounded`)
and id_node's control step (:mod:`~coop_dynamics.control.controller`), for every system the config
language describes: planar systems are the special case of task rows (x, y, theta_z).
``test/test_kernel.py`` holds it equal to the numpy reference (1e-12) on planar, spatial,
three-arm and URDF systems. It also runs one linearisation pass of the time-optimal timing of a
path (TOPP-RA, :func:`coop_dynamics.load.reachability.compiled_pass`; no system model: plain arrays),
equal to its numpy twin (``test/test_reachability_kernel.py``).

Model and data are split as in Pinocchio:

* :class:`ChainModel` - the system's constants packed once into a read-only buffer; one per
  :class:`~coop_dynamics.model.system.System` (kept on the system object itself, so it lives and dies
  with it), shared by every caller and thread;
* :class:`Workspace` - what one caller owns: the payload (object mass and inertia) and the
  output buffers. Give each thread its own; the C code keeps all scratch on its own stack and
  releases the GIL for batch calls (from 16 samples x payloads; a one-sample call keeps it).

:func:`model_for` tells whether the kernel can run a system: the extension is optional (built by
``setup.py`` when a C compiler is there) and ``COOP_DYNAMICS_PURE_PYTHON=1`` turns it off at run
time. Callers do not ask it: they ask the system's backend
(:func:`coop_dynamics.dynamics.backend.backend_for`), the one place that chooses compiled or numpy.
"""

from __future__ import annotations

import os
from typing import Literal

import numpy as np

from coop_dynamics.dynamics.kernel_batches import PARALLEL_FROM, batch_threads, map_chunks
from coop_dynamics.dynamics.kernel_layout import (  # noqa: F401  (re-exported: the kernel's constants and buffers)
    _NO_BOUNDS,
    _PAYLOAD,
    KERNEL_CONSTANTS,
    MAX_ARMS,
    MAX_JOINTS_PER_ARM,
    METHOD_CODES,
    PLANT_INFO,
    OutputLayout,
    _ck,
    bounded_settings,
    pack_constants,
    pack_payload,
    split_output,
    split_parts,
)
from coop_dynamics.errors import SingularConfigurationError
from coop_dynamics.model.system import RigidObject, System

# os.environ's own dict (bytes on POSIX): reading it costs 0.05 us, os.environ.get 0.5-1 us (it encodes the
# key and decodes the value), and available() runs on every single-sample call. Read at every call, so a
# test or a user that sets the variable at run time is still obeyed.
_ENV_DATA = getattr(os.environ, "_data", None)
_ENV_KEY = os.environ.encodekey("COOP_DYNAMICS_PURE_PYTHON") if hasattr(os.environ, "encodekey") else None
_OFF = {v.encode() for v in ("1", "true", "yes")} | {"1", "true", "yes"}


def available() -> bool:
    """True when the extension is importable and not disabled by ``COOP_DYNAMICS_PURE_PYTHON``."""
    if _ck is None:
        return False
    if type(_ENV_DATA) is dict and _ENV_KEY is not None:
        return _ENV_DATA.get(_ENV_KEY) not in _OFF
    return os.environ.get("COOP_DYNAMICS_PURE_PYTHON", "") not in _OFF  # pragma: no cover - not CPython on POSIX


def model_for(system: System) -> "ChainModel | None":
    """The compiled model of ``system``, or None when the numpy reference path must run.

    None when the extension is missing or disabled, or the system exceeds the kernel's limits
    (more than :data:`MAX_ARMS` arms or :data:`MAX_JOINTS_PER_ARM` joints in an arm). The
    packed model is kept on the (immutable) system, so it is built once per system.
    """
    model = system.__dict__.get("_chain_model")
    if model is None:
        model = _pack_once(system)
    return model if model is not False and available() else None


def compiled_model(system: System) -> "ChainModel | None":
    """:func:`model_for` whatever ``COOP_DYNAMICS_PURE_PYTHON`` says (the backend reads it per call)."""
    model = system.__dict__.get("_chain_model")
    if model is None:
        model = _pack_once(system)
    return model if model is not False else None


def _pack_once(system: System) -> "ChainModel | Literal[False]":
    """The system's packed model, built once and kept on it (False: the system exceeds the kernel's limits)."""
    fits = _ck is not None and len(system.arms) <= MAX_ARMS and all(a.dof <= MAX_JOINTS_PER_ARM for a in system.arms)
    return system.__dict__.setdefault("_chain_model", ChainModel(system) if fits else False)


def workspace_for(system: System, obj: RigidObject | None = None) -> "Workspace | None":
    """A :class:`Workspace` of ``system`` carrying ``obj``, or None (see :func:`model_for`).

    Without ``obj`` this is the model's shared workspace carrying the system's own object: its
    payload is read-only, so every thread may use it; pass ``obj`` (or call
    :meth:`ChainModel.workspace`) for a workspace of one's own whose payload can change.
    """
    model = model_for(system)
    if model is None:
        return None
    return model.shared if obj is None else Workspace(model, obj)


def _error(exc: ArithmeticError) -> Exception:
    kind, _, what = str(exc).partition(":")
    if kind == "singular":
        return SingularConfigurationError(what, float("inf"))
    return FloatingPointError(f"non-finite {what}")


class ChainModel:
    """One system's constants packed for the kernel (Pinocchio's ``Model``): immutable, shared.

    Build with :func:`model_for`. Attributes: ``system``, ``consts`` (read-only float64 buffer),
    ``n`` (all joints), ``r`` (arms), ``d`` (task dimension).
    """

    def __init__(self, system: System) -> None:
        self.system = system
        self.consts = pack_constants(system)
        self.n, self.r, self.d = system.dof, len(system.arms), system.task_dim
        self.arm_dofs = tuple(a.dof for a in system.arms)
        #: per method: where each value of one sample's inverse-dynamics output is (the kernel's own layout)
        self.id_layouts = {
            meth: OutputLayout.from_kernel(_ck.id_layout(self.consts, code)) for meth, code in METHOD_CODES.items()
        }
        #: per method: (output size of one sample, slices of tau, F, F_I, Y, acc): the single-sample hot path's
        self.layouts = {
            meth: (lay.size, tuple(lay.slices[f] for f in ("tau", "wrenches", "internal", "Y", "acc")))
            for meth, lay in self.id_layouts.items()
            if meth != "parts"
        }
        self.shared = Workspace(self)
        self.shared.payload.setflags(write=False)  # the system's own object, for every caller

    def layout(self, method: str) -> OutputLayout:
        """The inverse dynamics' output layout of one sample under ``method``."""
        return self.id_layouts[method]

    def control_layout(self, method: str) -> OutputLayout:
        """:meth:`Workspace.control_step`'s output layout under ``method`` (the kernel's ``control_layout``)."""
        return OutputLayout.from_kernel(_ck.control_layout(self.consts, METHOD_CODES[method]))

    def workspace(self, obj: RigidObject | None = None) -> "Workspace":
        return Workspace(self, obj)


def _f64(x) -> np.ndarray:
    a = x if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous else None
    return a if a is not None else np.ascontiguousarray(x, dtype=float)


class Workspace:
    """One caller's data for a :class:`ChainModel` (Pinocchio's ``Data``): the payload and buffers.

    Not to be shared between threads that change the payload; every method returns new arrays
    (or views of arrays it allocates per call), so results stay valid after the next call.
    """

    def __init__(self, model: ChainModel, obj: RigidObject | None = None) -> None:
        self.model = model
        self.payload = pack_payload(model.system.obj if obj is None else obj)

    def set_payload(self, obj: RigidObject) -> None:
        """Carry another object (mass and inertia about C): :meth:`~coop_dynamics.model.system.RigidObject.with_mass`.

        Raises:
            ValueError: on a model's shared workspace (its payload is read-only).
        """
        pack_payload(obj, self.payload)

    # ------------------------------------------------------------------ per arm
    def arm_terms(self, arm: int, q: np.ndarray, dq: np.ndarray) -> dict[str, np.ndarray]:
        """I_m, Re_m, J (6 x n), J-dot q-dot, end-effector position, rotation and twist of one arm."""
        n = self.model.arm_dofs[arm]
        out = np.empty(n * n + n + 6 * n + 24)
        _ck.arm_terms(self.model.consts, arm, _f64(q), _f64(dq), out)
        i = n * n + n
        return {
            "inertia": out[: n * n].reshape(n, n),
            "remaining": out[n * n : i],
            "jacobian": out[i : i + 6 * n].reshape(6, n),
            "jdot_qdot": out[i + 6 * n : i + 6 * n + 6],
            "ee_position": out[i + 6 * n + 6 : i + 6 * n + 9],
            "ee_rotation": out[i + 6 * n + 9 : i + 6 * n + 18].reshape(3, 3),
            "ee_velocity": out[i + 6 * n + 18 :],
        }

    # ------------------------------------------------------------------ forward dynamics
    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ddq (N,), grasp wrenches (r, d)) of one sample (eqs. 20-27).

        Raises:
            SingularConfigurationError: a singular merged inertia or constraint matrix.
            FloatingPointError: non-finite input or result.
        """
        m = self.model
        ddq = np.empty(m.n)
        wr = np.empty((m.r, m.d))
        try:
            _ck.forward_dynamics(m.consts, self.payload, _f64(q), _f64(dq), _f64(tau), ddq, wr)
        except ArithmeticError as exc:
            raise _error(exc) from None
        return ddq, wr

    def rk4_step(
        self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, h: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """One classical RK4 step of ``h`` with ``tau`` held: (q, dq, violation of the new state).

        The violation is the largest disagreement of the arms on the object's position (m) and
        rotation matrix, and of the velocity constraint ``Lambda dq`` (as
        :meth:`coop_dynamics.dynamics.simulation.Integrator.violation`).
        """
        m = self.model
        q_out = np.empty(m.n)
        dq_out = np.empty(m.n)
        try:
            viol = _ck.rk4_step(m.consts, self.payload, _f64(q), _f64(dq), _f64(tau), float(h), q_out, dq_out)
        except ArithmeticError as exc:
            raise _error(exc) from None
        return q_out, dq_out, viol

    def plant_step(
        self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, h: float, trigger: float, tolerance: float = 1e-12
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`rk4_step`, then :meth:`project` when the violation exceeds ``trigger`` (inf: never), in one call.

        Returns ``(q, dq, info)``, info = ``[violation after the RK4 step, 1 projected / 0 not
        needed / -1 Gauss-Newton did not close (q, dq are then the RK4 step's), largest |dq|,
        object position 3, rotation 9, twist 6]`` (the last three as :meth:`object_state`).

        Raises:
            SingularConfigurationError, FloatingPointError: as :meth:`rk4_step` and :meth:`project`.
        """
        m = self.model
        q_out, dq_out, info = np.empty(m.n), np.empty(m.n), np.empty(PLANT_INFO)
        try:
            _ck.plant_step(
                m.consts,
                self.payload,
                _f64(q),
                _f64(dq),
                _f64(tau),
                float(h),
                float(trigger),
                float(tolerance),
                q_out,
                dq_out,
                info,
            )
        except ArithmeticError as exc:
            raise _error(exc) from None
        return q_out, dq_out, info

    def project(self, q: np.ndarray, dq: np.ndarray, tolerance: float = 1e-12) -> tuple[np.ndarray, np.ndarray] | None:
        """(q, dq) moved onto the constraint manifold, or None when Gauss-Newton does not close the loop.

        The positions as :func:`coop_dynamics.dynamics.closed_chain.project_position` (minimum-norm
        corrections until the loop residual is within ``tolerance``), then the rates as
        :func:`~coop_dynamics.dynamics.closed_chain.project_velocity` (closest in the metric of I~).

        Raises:
            SingularConfigurationError: a singular merged inertia or constraint matrix.
        """
        m = self.model
        q_out, dq_out = np.empty(m.n), np.empty(m.n)
        try:
            closed = _ck.project(m.consts, self.payload, _f64(q), _f64(dq), float(tolerance), q_out, dq_out)
        except ArithmeticError as exc:
            raise _error(exc) from None
        return (q_out, dq_out) if closed else None

    def violation(self, q: np.ndarray, dq: np.ndarray) -> float:
        return _ck.violation(self.model.consts, _f64(q), _f64(dq))

    def loop_error(self, q: np.ndarray) -> float:
        """:func:`coop_dynamics.model.kinematics.loop_closure_error` of one sample."""
        return _ck.loop_error(self.model.consts, _f64(q))

    def object_state(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position of C (3,), rotation (3, 3), twist ``[v_C; w]`` (6,)) through arm 1, world frame (eq. 13)."""
        out = np.empty(18)
        _ck.object_state(self.model.consts, _f64(q), _f64(dq), out)
        return out[:3], out[3:12].reshape(3, 3), out[12:]

    # ------------------------------------------------------------------ inverse dynamics
    def inverse_dynamics_raw(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        ddq: np.ndarray,
        method: str,
        weights: np.ndarray,
        payloads: np.ndarray | None = None,
        bounds: np.ndarray = _NO_BOUNDS,
    ) -> np.ndarray:
        """The kernel's output ``(T, P, L)`` for T samples ``(T, N)`` and P payload buffers ``(P, 10)``.

        ``bounds``: :func:`bounded_settings`, for the ``bounded`` method.
        """
        m = self.model
        q = _f64(q)
        t_count = q.size // m.n if m.n else 0
        objs = self.payload if payloads is None else _f64(payloads)
        p_count = objs.size // _PAYLOAD
        out = np.empty((t_count, p_count, m.layout(method).size))
        dq, ddq, code, weights, bounds = _f64(dq), _f64(ddq), METHOD_CODES[method], _f64(weights), _f64(bounds)
        try:
            if t_count * p_count < PARALLEL_FROM:
                _ck.inverse_dynamics(m.consts, objs, q, dq, ddq, code, weights, bounds, out)
            else:  # runs of samples on the batch threads, each writing its own rows
                q2, dq2, ddq2 = q.reshape(t_count, m.n), dq.reshape(t_count, m.n), ddq.reshape(t_count, m.n)
                map_chunks(
                    lambda a, b: _ck.inverse_dynamics(
                        m.consts, objs, q2[a:b], dq2[a:b], ddq2[a:b], code, weights, bounds, out[a:b]
                    ),
                    t_count,
                    batch_threads(),
                )
        except ArithmeticError as exc:
            raise _error(exc) from None
        return out

    def capacity(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        ddq: np.ndarray,
        method: str,
        weights: np.ndarray,
        payloads: np.ndarray,
        masses: tuple[float, float],
        eps: float,
    ) -> np.ndarray:
        """The closed-form DLCC's bounds (eq. 36) of the trajectory ``(T, N)``: the torques at the two
        ``payloads`` ``(2, 10)`` of ``masses`` and :meth:`capacity_scan` of them, sample by sample in C,
        without the ``(T, 2, L)`` output (runs of samples on :func:`batch_threads` threads).

        Raises:
            SingularConfigurationError, FloatingPointError: as :meth:`inverse_dynamics_raw`.
        """
        m = self.model
        q, dq, ddq, objs, w = _f64(q), _f64(dq), _f64(ddq), _f64(payloads), _f64(weights)
        t_count = q.size // m.n if m.n else 0
        q2, dq2, ddq2 = q.reshape(t_count, m.n), dq.reshape(t_count, m.n), ddq.reshape(t_count, m.n)
        code, (m_a, m_b) = METHOD_CODES[method], (float(masses[0]), float(masses[1]))

        def run(a: int, b: int) -> np.ndarray:
            out = np.empty(8)
            _ck.capacity(m.consts, objs, q2[a:b], dq2[a:b], ddq2[a:b], code, w, _NO_BOUNDS, m_a, m_b, float(eps), out)
            out[1] += a  # the run's sample numbers, as the trajectory's
            if out[5] >= 0:
                out[5] += a
            if out[7] >= 0:
                out[7] += a
            return out

        try:
            parts = map_chunks(run, t_count, batch_threads() if 2 * t_count >= PARALLEL_FROM else 1)
        except ArithmeticError as exc:
            raise _error(exc) from None
        out = parts[0]
        for part in parts[1:]:  # in sample order: the first smallest bound, the first flat violation
            if out[7] >= 0:
                break
            if part[0] < out[0]:
                out[:4] = part[:4]
            out[4] = max(out[4], part[4])
            if out[5] < 0 <= part[5]:
                out[5:7] = part[5:7]
            out[7] = part[7]
        return out

    def capacity_scan(
        self, taus: np.ndarray, method: str, dq: np.ndarray, masses: tuple[float, float], eps: float
    ) -> np.ndarray:
        """The closed-form DLCC's bounds of torques at two payload masses (eq. 36), in one pass.

        ``taus``: :meth:`inverse_dynamics_raw`'s ``(T, 2, L)`` at the payloads of ``masses``
        ``(m_a, m_b)``; ``dq``: ``(T, N)``. Returns ``[capacity, its sample, joint, 1 if the max
        side binds, minimum, first sample and joint of a flat torque outside the envelope (-1:
        none), first sample of a non-finite term (-1: none)]``, the same arithmetic as
        :func:`coop_dynamics.load.capacity.affine_bounds` (the reference).
        """
        out = np.empty(8)
        _ck.capacity_scan(
            self.model.consts,
            _f64(taus),
            METHOD_CODES[method],
            _f64(dq),
            float(masses[0]),
            float(masses[1]),
            float(eps),
            out,
        )
        return out

    def inverse_dynamics(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        ddq: np.ndarray,
        method: str,
        weights: np.ndarray,
        bounds: np.ndarray = _NO_BOUNDS,
    ) -> tuple[np.ndarray, ...]:
        """(tau, grasp wrenches, internal wrench, Y, object acceleration), shaped like the reference's.

        ``q``, ``dq``, ``ddq``: ``(N,)`` or ``(T, N)``. ``bounded`` adds a sixth item: per sample,
        whether the motor envelope could be kept.
        """
        m = self.model
        if (q.ndim if type(q) is np.ndarray else np.ndim(q)) != 1:
            return split_output(
                m, self.inverse_dynamics_raw(q, dq, ddq, method, weights, None, bounds)[:, 0, :], method
            )
        size, (s_tau, s_f, s_fi, s_y, s_acc) = m.layouts[method]
        out = np.empty(size)
        code = METHOD_CODES[method]
        try:
            try:
                _ck.inverse_dynamics(m.consts, self.payload, q, dq, ddq, code, weights, bounds, out)
            except (TypeError, BufferError):  # not C-contiguous float64 buffers: convert and retry
                _ck.inverse_dynamics(
                    m.consts, self.payload, _f64(q), _f64(dq), _f64(ddq), code, _f64(weights), _f64(bounds), out
                )
        except ArithmeticError as exc:
            raise _error(exc) from None
        f = out[s_f]
        f.shape = (m.r, m.d)
        parts = (out[s_tau], f, out[s_fi], out[s_y], out[s_acc])
        return parts + (out[-1:] != 0.0,) if method == "bounded" else parts

    def id_parts(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> tuple[np.ndarray, ...]:
        """(tau_0, f_0, G, V, Y, object acceleration) with ``tau = tau_0 + G z``, ``F = f_0 + V z``.

        Shapes for one sample: ``(N,)``, ``(r d,)``, ``(N, nc)``, ``(r d, nc)``, ``(d,)``, ``(d,)``
        (a leading ``T`` for ``(T, N)`` inputs); nc = (r - 1) d, eqs. 8 and 28-31.
        """
        m = self.model
        single = np.ndim(q) == 1
        out = self.inverse_dynamics_raw(q, dq, ddq, "parts", np.ones(m.n))[:, 0, :]
        parts = split_parts(m, out)
        return tuple(p[0] for p in parts) if single else parts

    # ------------------------------------------------------------------ control
    def control_step(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        ref_position,
        ref_rotation,
        ref_twist,
        ref_acceleration,
        settings: np.ndarray,
        method: str,
        out: np.ndarray,
        warm: np.ndarray | None = None,
    ) -> int:
        """id_node's computed-torque step (:func:`coop_dynamics.control.controller.control_step`) into ``out``.

        Args:
            ref_position, ref_rotation, ref_twist, ref_acceleration: the object's reference sample
                (m, rotation matrix, [v; w] m/s and rad/s, [a; dw]), world frame, at C.
            settings: ``kernel_layout.control_settings`` ``[max condition, kp 6, kd 6, bounded's 3, weights N]``.
            out: ``kernel_layout.control_layout`` ``size`` values.
            warm: ``kernel_layout.warm_state`` of this caller alone (never shared between threads): the
                Jacobians' singular vectors of the last call, from which the condition numbers'
                Jacobi SVD starts (the same values, 2-3 sweeps instead of 5-8). None: a cold start.

        Returns:
            0 done, 5 a Jacobian's condition number reached the maximum (``out[cond]`` is it,
            ``out[cond + 1]`` the arm), 6 singular ``G^T Q G``.
        """
        consts, payload, code = self.model.consts, self.payload, METHOD_CODES[method]
        extra = () if warm is None else (warm,)
        try:
            try:
                return _ck.control_step(
                    consts,
                    payload,
                    q,
                    dq,
                    ref_position,
                    ref_rotation,
                    ref_twist,
                    ref_acceleration,
                    settings,
                    code,
                    out,
                    *extra,
                )
            except (TypeError, BufferError):  # not C-contiguous float64 buffers: convert and retry
                return _ck.control_step(
                    consts,
                    payload,
                    _f64(q),
                    _f64(dq),
                    _f64(ref_position),
                    _f64(ref_rotation),
                    _f64(ref_twist),
                    _f64(ref_acceleration),
                    _f64(settings),
                    code,
                    out,
                    *extra,
                )
        except ArithmeticError as exc:
            raise _error(exc) from None
