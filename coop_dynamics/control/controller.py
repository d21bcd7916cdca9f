"""Object-level computed-torque control: reference tracking through the closed-chain kinematics.

The id_node's per-message computation, free of ROS:

1. the object's pose and twist from arm 1's kinematics (eq. 13),
2. the commanded object acceleration: feed-forward from the reference plus task-space PD,
   ``a_cmd = a_ref + K_d (v_ref - v) + K_p e`` with ``e = [p_ref - p; log(R_ref R^T)]``,
3. the joint accelerations that give every arm that object acceleration (eq. 16, 24):
   ``J_m ddq_m = W_m^T a_cmd - beta_m - Jdot_m dq_m``,
4. the torques by the chosen distribution (:mod:`coop_dynamics.load.distribution`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from coop_dynamics.dynamics.backend import CompiledBackend, backend_for
from coop_dynamics.dynamics.closed_chain import ChainTerms, chain_terms
from coop_dynamics.dynamics.kernel import KERNEL_CONSTANTS, bounded_settings
from coop_dynamics.dynamics.kernel_layout import SINGULAR_GQG, SINGULAR_JACOBIAN, control_settings, warm_state
from coop_dynamics.errors import SingularConfigurationError
from coop_dynamics.load.distribution import METHODS, InverseDynamicsResult
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.rotations import rotation_log
from coop_dynamics.model.system import RigidObject, System


@dataclass
class ObjectState:
    """Pose and twist of the object's centre C (world frame)."""

    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray  # (6,) [v_C; w]


def object_state(system: System, terms: ChainTerms) -> ObjectState:
    """The object's pose and 6-D twist through arm 1, from precomputed :func:`chain_terms`."""
    a1 = terms.arms[0]
    s1 = terms.s[..., 0, :]
    pos = a1.frames.ee_position + s1
    v_e = a1.ee_velocity
    w = v_e[..., 3:]
    v = np.concatenate([v_e[..., :3] + np.cross(w, s1), w], -1)
    return ObjectState(pos, terms.object_rotation, v)


def pose_error(p_ref: np.ndarray, r_ref: np.ndarray, p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """6-D pose error ``[p_ref - p; log(R_ref R^T)]`` (world axes), m and rad."""
    return np.concatenate([np.asarray(p_ref) - p, rotation_log(np.asarray(r_ref) @ np.swapaxes(r, -1, -2))], -1)


def commanded_acceleration(
    ref_acc: np.ndarray, ref_vel: np.ndarray, vel: np.ndarray, error: np.ndarray, kp: np.ndarray, kd: np.ndarray
) -> np.ndarray:
    """``a_ref + K_d (v_ref - v) + K_p e`` (6-D; gains per axis, 1/s^2 and 1/s)."""
    return np.asarray(ref_acc) + np.asarray(kd) * (np.asarray(ref_vel) - vel) + np.asarray(kp) * error


def joint_accelerations(
    system: System, terms: ChainTerms, dq: np.ndarray, object_acceleration: np.ndarray, max_condition: float = 1e8
) -> np.ndarray:
    """Joint accelerations giving the object the 6-D acceleration ``[a_C; dw]`` (eqs. 16, 24).

    Each arm solves ``J_m ddq_m = W_m^T a - beta_m - Jdot_m dq_m`` in the task space (least
    squares, minimum norm, for redundant arms).

    Raises:
        SingularConfigurationError: a Jacobian's condition number exceeds ``max_condition``.
    """
    rows = list(system.task_rows)
    a = np.asarray(object_acceleration, dtype=float)[..., rows]
    ddq = np.empty(np.shape(dq))
    for k, sl in enumerate(system.arm_slices):
        jac = terms.jacobians[k]
        wt = np.swapaxes(terms.grasp[..., k, :, :], -1, -2)
        rhs = np.einsum("...ij,...j->...i", wt, a) - terms.beta[..., k, :] - terms.jdot_qdot[k]
        cond = np.linalg.cond(jac)
        if not np.all(cond < max_condition):
            raise SingularConfigurationError(f"J[{system.arms[k].name}]", float(np.max(cond)))
        if jac.shape[-1] == jac.shape[-2]:
            ddq[..., sl] = np.linalg.solve(jac, rhs[..., None])[..., 0]
        else:
            ddq[..., sl] = np.einsum("...ij,...j->...i", np.linalg.pinv(jac), rhs)
    return ddq


@dataclass
class ControlOutput:
    """What one control step produces."""

    result: InverseDynamicsResult
    ddq: np.ndarray
    object_acceleration: np.ndarray
    error: np.ndarray
    object: ObjectState
    jacobian_condition: float


def control_step(
    system: System,
    q: np.ndarray,
    dq: np.ndarray,
    ref_position: np.ndarray,
    ref_rotation: np.ndarray,
    ref_velocity: np.ndarray,
    ref_acceleration: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    method: str = "zero_internal",
    weights: np.ndarray | None = None,
    max_condition: float = 1e8,
    **method_options,
) -> ControlOutput:
    """One computed-torque step: joint state + object reference in, torques out (all 6-D world-frame refs)."""
    terms = chain_terms(system, q, dq)
    obj = object_state(system, terms)
    err = pose_error(ref_position, ref_rotation, obj.position, obj.rotation)
    acc = commanded_acceleration(ref_acceleration, ref_velocity, obj.velocity, err, kp, kd)
    ddq = joint_accelerations(system, terms, dq, acc, max_condition)
    res = inverse_dynamics(system, q, dq, ddq, method, weights, terms=terms, **method_options)
    cond = max(float(np.linalg.cond(j)) for j in terms.jacobians)
    return ControlOutput(res, ddq, acc, err, obj, cond)


_SET_MAX_COND = KERNEL_CONSTANTS.get("SET_MAX_COND", 0)


def _output_slices(model, method: str) -> tuple[int, tuple[slice, ...]]:
    """The control step's output size and slices, from the kernel's own layout: tau, F, F_I, Y, acc_obj, ddq,
    a_cmd, error, position, rotation, twist, condition (value, arm), and for ``bounded`` the feasibility flag."""
    lay = model.control_layout(method)
    inner = lay.inner.slices
    cuts = [inner[f] for f in ("tau", "wrenches", "internal", "Y", "acc")]
    cuts += [lay.slices[f] for f in ("ddq", "acc", "err", "pos", "rot", "vel", "cond")]
    if method == "bounded":
        cuts.append(inner["feasible"])
    return lay.size, tuple(cuts)


class Controller:
    """Per-message computed-torque controller for one system (what id_node calls at each state).

    Holds the system and the settings; :meth:`step` is the hot path. Settings are plain
    attributes validated by :meth:`configure`, so a node can refuse a bad parameter and keep
    the old value.
    """

    def __init__(
        self,
        system: System,
        method: str = "zero_internal",
        weights: np.ndarray | None = None,
        kp: np.ndarray | float = 0.0,
        kd: np.ndarray | float = 0.0,
        max_condition: float = 1e8,
    ) -> None:
        self.system = system
        self.method = "zero_internal"
        self.weights = np.ones(system.dof)
        self.kp = np.zeros(6)
        self.kd = np.zeros(6)
        self.max_condition = float(max_condition)
        self.internal_force_bound: float | None = None
        self.internal_moment_bound: float | None = None
        self.payload_object = system.obj  # the object the torques are computed for (set_payload)
        # the system's backend (coop_dynamics.dynamics.backend), asked once: the compiled kernel's step, or the
        # numpy reference's (control_step). Its own: the payload and the warm start of the Jacobians' SVD are
        # state of this controller alone.
        self._backend = backend_for(system).own()
        self._settings = control_settings(
            max_condition, self.kp, self.kd, bounded_settings(None, None), self.weights
        )  # the kernel's settings, rewritten by configure
        self._run: Callable[..., ControlOutput | CompiledControlOutput]
        if isinstance(self._backend, CompiledBackend):  # the one choice: the step, its layouts and warm start
            model = self._model = self._backend.model
            self._kernel = self._backend.workspace  # (a bound method kept instead costs ~50 ns a call)
            self._warm = warm_state(model)
            self._layouts = {m: _output_slices(model, m) for m in METHODS}
            self._run = self._step_compiled
        else:
            self._run = self._step_reference
        self.configure(method=method, weights=weights, kp=kp, kd=kd)

    def warm_up(self) -> None:
        """Run every distribution method once at the initial state (settings unchanged).

        The first call of a method pays for what it loads (the numpy reference path's first
        ``bounded`` call imports scipy's NNLS, ~0.5 s); a node calls this at start so that
        switching ``distribution`` at run time never stalls the command stream.
        """
        from coop_dynamics.model.kinematics import object_pose

        q = self.system.initial_positions
        dq = np.zeros(self.system.dof)
        pos, rot = object_pose(self.system, q)
        method = self.method
        try:
            for m in METHODS:
                self.method = m
                try:
                    self.step(q, dq, pos, rot, np.zeros(6), np.zeros(6))
                except (ArithmeticError, np.linalg.LinAlgError):  # a singular start pose: nothing to warm
                    pass
        finally:
            self.method = method

    def set_payload(self, obj: RigidObject | None) -> None:
        """Compute the torques for the object ``obj`` (a payload: :meth:`RigidObject.with_mass`; None: the
        system's own), from the next :meth:`step` on: the kernel workspace's payload, or a copy of the system
        carrying it for the numpy path."""
        obj = self.system.obj if obj is None else obj
        self._backend.set_payload(obj)
        self.payload_object = obj

    @property
    def compiled(self) -> bool:
        """True when :meth:`step` runs in the compiled kernel."""
        return self._backend.compiled

    def configure(
        self,
        method: str | None = None,
        weights=None,
        kp=None,
        kd=None,
        internal_force_bound=...,
        internal_moment_bound=...,
    ) -> None:
        """Validate and apply new settings atomically; on error nothing changes (ValueError names it).

        ``internal_force_bound`` / ``internal_moment_bound`` (N, N m; None = unbounded) are used by
        the ``bounded`` method.
        """
        bounds: list[float | None] = []
        for name, val, old in (
            ("internal_force_bound", internal_force_bound, self.internal_force_bound),
            ("internal_moment_bound", internal_moment_bound, self.internal_moment_bound),
        ):
            if val is ...:
                bounds.append(old)
            elif val is None:
                bounds.append(None)
            else:
                v = float(val)
                if not v >= 0:
                    raise ValueError(f"{name} must be >= 0 (or unset), got {val!r}")
                bounds.append(v)
        from coop_dynamics.load.distribution import METHODS, validate_weights

        new_method = self.method if method is None else method
        if new_method not in METHODS:
            raise ValueError(f"distribution must be one of {', '.join(METHODS)}, got {new_method!r}")
        new_w = self.weights if weights is None else validate_weights(self.system, weights)
        gains: list[np.ndarray] = []
        for name, val, current in (("kp", kp, self.kp), ("kd", kd, self.kd)):
            if val is None:
                gains.append(current)
                continue
            g = (
                np.broadcast_to(np.asarray(val, dtype=float), (6,)).copy()
                if np.ndim(val) == 0
                else np.asarray(val, dtype=float)
            )
            if g.shape != (6,):
                raise ValueError(f"{name} must be a number or 6 numbers (x, y, z, rx, ry, rz), got {np.size(g)}")
            if not np.all(np.isfinite(g)) or np.any(g < 0):
                raise ValueError(f"{name} must be finite and >= 0, got {list(g)}")
            gains.append(g)
        self.method, self.weights, self.kp, self.kd = new_method, new_w, gains[0], gains[1]
        self.internal_force_bound, self.internal_moment_bound = bounds
        self._settings[:] = control_settings(
            self.max_condition, self.kp, self.kd, bounded_settings(bounds[0], bounds[1]), self.weights
        )

    def step(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        ref_position: np.ndarray,
        ref_rotation: np.ndarray,
        ref_velocity: np.ndarray,
        ref_acceleration: np.ndarray,
    ) -> ControlOutput | CompiledControlOutput:
        """Torques for joint state ``(q, dq)`` tracking the given object reference sample."""
        return self._run(q, dq, ref_position, ref_rotation, ref_velocity, ref_acceleration)

    def _step_reference(self, q, dq, ref_position, ref_rotation, ref_velocity, ref_acceleration) -> ControlOutput:
        """:func:`control_step`, the numpy reference, for the system carrying the payload."""
        options = {}
        if self.method == "bounded":
            options = {
                "internal_force_bound": self.internal_force_bound,
                "internal_moment_bound": self.internal_moment_bound,
            }
        return control_step(
            self._backend.system,
            q,
            dq,
            ref_position,
            ref_rotation,
            ref_velocity,
            ref_acceleration,
            self.kp,
            self.kd,
            self.method,
            self.weights,
            self.max_condition,
            **options,
        )

    def _step_compiled(
        self, q, dq, ref_position, ref_rotation, ref_velocity, ref_acceleration
    ) -> CompiledControlOutput:
        """:func:`control_step` in the compiled kernel (:mod:`coop_dynamics.dynamics.kernel`; tested equal).

        ``bounded``: the kernel also solves the small QP of :mod:`coop_dynamics.load.bounded`.
        """
        settings = self._settings
        settings[_SET_MAX_COND] = self.max_condition
        method = self.method
        size, sl = self._layouts[method]
        out = np.empty(size)
        code = self._kernel.control_step(
            q, dq, ref_position, ref_rotation, ref_velocity, ref_acceleration, settings, method, out, self._warm
        )
        if code == SINGULAR_JACOBIAN:
            raise SingularConfigurationError(f"J[{self.system.arms[int(out[sl[11]][1])].name}]", float(out[sl[11]][0]))
        if code == SINGULAR_GQG:
            raise SingularConfigurationError("G^T Q G (optimal distribution)", float("inf"))
        return CompiledControlOutput(out, sl, method, self._model.r, self._model.d)


class _CompiledResult:
    """:class:`~coop_dynamics.load.distribution.InverseDynamicsResult` (or ``BoundedResult``) over the kernel's output.

    The fields are views of one output buffer, cut when read: the node reads two of them per message.
    """

    __slots__ = ("_out", "_sl", "_shape", "method")

    def __init__(self, out: np.ndarray, sl: tuple[slice, ...], method: str, r: int, d: int) -> None:
        self._out, self._sl, self.method, self._shape = out, sl, method, (r, d)

    tau = property(lambda self: self._out[self._sl[0]])
    grasp_wrenches = property(lambda self: self._out[self._sl[1]].reshape(self._shape))
    internal_wrench = property(lambda self: self._out[self._sl[2]])
    object_wrench = property(lambda self: self._out[self._sl[3]])
    object_acceleration = property(lambda self: self._out[self._sl[4]])
    feasible = property(lambda self: self._out[self._sl[12]] != 0.0 if len(self._sl) > 12 else None)


class CompiledControlOutput(_CompiledResult):
    """:class:`ControlOutput` of the compiled step: the same attributes, read from the kernel's output."""

    __slots__ = ()

    result = property(lambda self: _CompiledResult(self._out, self._sl, self.method, *self._shape))
    ddq = property(lambda self: self._out[self._sl[5]])
    object_acceleration = property(lambda self: self._out[self._sl[6]])  # the commanded one (6-D)
    error = property(lambda self: self._out[self._sl[7]])
    object = property(
        lambda self: ObjectState(self._out[self._sl[8]], self._out[self._sl[9]].reshape(3, 3), self._out[self._sl[10]])
    )
    jacobian_condition = property(lambda self: float(self._out[self._sl[11]][0]))
