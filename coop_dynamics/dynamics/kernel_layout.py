"""The contract between the compiled kernel and Python: where every value of its buffers is.

The kernel names every offset in one header (``csrc/kernel.h``) and tells them at run time:
``_ck.constants()`` (the limits, the packed constants' HEAD_/ARM_/LINK_ offsets, the small buffers'
offsets, the status and method codes), ``_ck.id_layout(consts, method)`` and
``_ck.control_layout(consts, method)`` (each output field's offset and length for one system). This
module packs the inputs and cuts the outputs by those names, so a new field is added in C alone
(model.c's layout and the glue's table) and read here by name; nothing below restates a number.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from coop_dynamics.model.system import RigidObject, System

try:  # built by setup.py; absent on a machine without a C compiler
    from coop_dynamics.dynamics import _chain_kernel as _ck
except ImportError:  # pragma: no cover - depends on the build
    # (mypy types _ck as the module of _chain_kernel.pyi; every use of it is behind model_for(), None without it)
    _ck = None  # type: ignore[assignment]

#: the kernel's own constants (``csrc/kernel.h``, told by ``_ck.constants()``): its limits, every offset of the
#: packed constants and of the small buffers, the status and method codes. Python never restates them.
KERNEL_CONSTANTS: dict[str, int] = _ck.constants() if _ck is not None else {}

#: limits compiled into the kernel (``MAXN``, ``MAXR``); the config loader's limits are the same numbers
MAX_JOINTS_PER_ARM = KERNEL_CONSTANTS.get("MAXN", 16)
MAX_ARMS = KERNEL_CONSTANTS.get("MAXR", 8)

#: the kernel's method codes; ``parts`` = tau_0, f_0, G, V (what a QP over the internal wrench needs)
METHOD_CODES = (
    {
        name: KERNEL_CONSTANTS[name.upper()]
        for name in ("zero_internal", "optimal", "zero_internal_inertial", "parts", "bounded")
    }
    if _ck is not None
    else {}
)

_NO_BOUNDS = np.array([np.inf, np.inf, 1.0])
_NO_BOUNDS.setflags(write=False)


def bounded_settings(force_bound: float | None, moment_bound: float | None, envelope: bool = True) -> np.ndarray:
    """The kernel's ``bounds`` buffer of the ``bounded`` method: [force bound, moment bound, envelope]."""
    return np.array(
        [
            np.inf if force_bound is None else float(force_bound),
            np.inf if moment_bound is None else float(moment_bound),
            1.0 if envelope else 0.0,
        ]
    )


_PAYLOAD = KERNEL_CONSTANTS.get("PAYLOAD", 10)


class ChainModelLike(Protocol):
    """What the layout helpers need of a :class:`~coop_dynamics.dynamics.kernel.ChainModel`."""

    n: int
    r: int
    d: int

    def layout(self, method: str) -> "OutputLayout": ...

    def control_layout(self, method: str) -> "OutputLayout": ...


def pack_constants(system: System) -> np.ndarray:
    """The system's constants in the kernel's layout (``csrc/kernel.h``: HEAD_*, ARM_*, LINK_*), read-only."""
    k = KERNEL_CONSTANTS
    out = np.zeros(k["HEADER"] + sum(k["ARM_HEAD"] + k["LINK"] * arm.dof for arm in system.arms))
    rows = list(system.task_rows) + [0] * (6 - system.task_dim)
    out[k["HEAD_ARMS"]], out[k["HEAD_TASK_DIM"]] = len(system.arms), system.task_dim
    out[k["HEAD_ROWS"] : k["HEAD_ROWS"] + 6] = rows
    out[k["HEAD_GRAVITY"] : k["HEAD_GRAVITY"] + 3] = system.gravity
    at = k["HEADER"]

    def put(offset: int, value) -> None:
        v = np.asarray(value, dtype=float).ravel()
        out[at + offset : at + offset + v.size] = v

    for arm in system.arms:
        put(k["ARM_DOF"], arm.dof)
        for key, value in (
            ("ARM_BASE_P", arm.base_position),
            ("ARM_BASE_R", arm.base_rotation),
            ("ARM_TOOL_P", arm.tool_position),
            ("ARM_TOOL_R", arm.tool_rotation),
            ("ARM_GRASP_P", arm.grasp_position),
            ("ARM_GRASP_R", arm.grasp_rotation),
        ):
            put(k[key], value)
        at += k["ARM_HEAD"]
        for link, motor in zip(arm.links, arm.motors):
            fields: tuple[tuple[str, object], ...] = (
                ("LINK_ORIGIN_P", link.origin_position),
                ("LINK_ORIGIN_R", link.origin_rotation),
                ("LINK_AXIS", link.axis),
                ("LINK_MASS", link.mass),
                ("LINK_COM", link.com),
                ("LINK_INERTIA", link.inertia),
                ("LINK_STALL", motor.stall_torque),
                ("LINK_NO_LOAD", motor.no_load_speed),
            )
            for key, link_value in fields:
                put(k[key], link_value)
            at += k["LINK"]
    out.setflags(write=False)
    return out


def pack_payload(obj: RigidObject, out: np.ndarray | None = None) -> np.ndarray:
    """``[mass, inertia about C in the object frame (9)]``, the kernel's payload buffer."""
    out = np.empty(_PAYLOAD) if out is None else out
    out[KERNEL_CONSTANTS.get("PAYLOAD_MASS", 0)] = obj.mass
    i = KERNEL_CONSTANTS.get("PAYLOAD_INERTIA", 1)
    out[i : i + 9] = np.asarray(obj.inertia, dtype=float).ravel()
    return out


@dataclass(frozen=True)
class OutputLayout:
    """Where each field of a kernel output buffer is, as the kernel tells it (``_ck.id_layout`` /
    ``_ck.control_layout``): ``slices[name]`` of the flat output of one sample, ``size`` its length.

    Inverse dynamics fields: ``tau``, ``wrenches`` (r d), ``internal`` ((r-1) d), ``Y``, ``acc`` (d each),
    ``feasible`` (``bounded``); ``parts``: ``tau0``, ``f0``, ``G`` (N nc), ``V`` (r d nc), ``Y``, ``acc``.
    Control step: ``ddq``, ``acc`` (the commanded one, 6), ``err``, ``pos``, ``rot``, ``vel``, ``cond``
    ([value, arm]), and the inverse dynamics' fields in ``inner``.
    """

    size: int
    slices: dict[str, slice]
    inner: "OutputLayout | None" = None

    @classmethod
    def from_kernel(cls, fields: dict) -> "OutputLayout":
        inner = cls.from_kernel(fields["id"]) if "id" in fields else None
        slices = {name: slice(v[0], v[0] + v[1]) for name, v in fields.items() if name not in ("size", "id")}
        return cls(fields["size"][1], slices, inner)


#: values of :meth:`Workspace.plant_step`'s info
PLANT_INFO = KERNEL_CONSTANTS.get("PLANT_INFO", 21)


#: values per arm of :func:`warm_state` (``WARM_SVD`` in ``csrc/kernel.h``)
WARM_SVD = KERNEL_CONSTANTS.get("WARM_SVD", 37)
#: the status codes :meth:`Workspace.control_step` returns besides 0
SINGULAR_JACOBIAN = KERNEL_CONSTANTS.get("SINGULAR_JACOBIAN", 5)
SINGULAR_GQG = KERNEL_CONSTANTS.get("SINGULAR_GQG", 6)


def warm_state(model: "ChainModelLike") -> np.ndarray:
    """A fresh warm-start buffer of :meth:`Workspace.control_step` (zeros: the first call starts cold)."""
    return np.zeros(WARM_SVD * model.r)


def control_settings(
    max_condition: float, kp: np.ndarray, kd: np.ndarray, bounds: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """The settings vector of :meth:`Workspace.control_step`: ``[max condition, kp 6, kd 6, bounded's 3, weights N]``."""
    k = KERNEL_CONSTANTS
    out = np.empty(k["SET_WEIGHTS"] + len(weights))
    out[k["SET_MAX_COND"]] = max_condition
    out[k["SET_KP"] : k["SET_KP"] + 6] = kp
    out[k["SET_KD"] : k["SET_KD"] + 6] = kd
    out[k["SET_BOUNDS"] : k["SET_BOUNDS"] + 3] = bounds
    out[k["SET_WEIGHTS"] :] = weights
    return out


def control_layout(model: "ChainModelLike", method: str) -> dict[str, int]:
    """Offsets into :meth:`Workspace.control_step`'s output (``size`` = its length), as the kernel tells them."""
    lay = model.control_layout(method)
    offsets = {name: sl.start for name, sl in lay.slices.items()}
    offsets["id"] = 0
    offsets["size"] = lay.size
    return offsets


def split_output(model: "ChainModelLike", out: np.ndarray, method: str) -> tuple[np.ndarray, ...]:
    """(tau, F (T, r, d), F_I, Y, acc[, feasible]) views of ``(T, L)`` inverse-dynamics output."""
    sl = model.layout(method).slices
    parts: tuple[np.ndarray, ...] = (
        out[:, sl["tau"]],
        out[:, sl["wrenches"]].reshape(-1, model.r, model.d),
        out[:, sl["internal"]],
        out[:, sl["Y"]],
        out[:, sl["acc"]],
    )
    if method == "bounded":
        parts = parts + (out[:, sl["feasible"].start] != 0.0,)
    return parts


def split_parts(model: "ChainModelLike", out: np.ndarray) -> tuple[np.ndarray, ...]:
    """(tau_0, f_0, G, V, Y, acc) views of ``(T, L)`` parts output."""
    sl = model.layout("parts").slices
    t, nc = out.shape[0], (model.r - 1) * model.d
    return (
        out[:, sl["tau0"]],
        out[:, sl["f0"]],
        out[:, sl["G"]].reshape(t, model.n, nc),
        out[:, sl["V"]].reshape(t, model.r * model.d, nc),
        out[:, sl["Y"]],
        out[:, sl["acc"]],
    )
