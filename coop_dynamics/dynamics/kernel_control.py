"""The buffers of the compiled control step (:meth:`coop_dynamics.dynamics.kernel.Workspace.control_step`):
its settings vector, the caller's warm-start state and the offsets of its output.

They mirror ``control_step`` in ``_chain_kernel.c`` (settings ``[max condition, kp 6, kd 6, bounded's 3,
weights N]``; output: the inverse dynamics' values, then ddq, the commanded acceleration, the pose error,
the object's position, rotation and twist, the largest condition number and the failing arm).
"""
from __future__ import annotations

import numpy as np

from coop_dynamics.dynamics.kernel import ChainModel


#: values per arm of :func:`warm_state` (``WARM_SVD`` in ``_chain_kernel.c``)
WARM_SVD = 37


def warm_state(model: ChainModel) -> np.ndarray:
    """A fresh warm-start buffer of :meth:`Workspace.control_step` (zeros: the first call starts cold)."""
    return np.zeros(WARM_SVD * model.r)


def control_settings(max_condition: float, kp: np.ndarray, kd: np.ndarray, bounds: np.ndarray,
                     weights: np.ndarray) -> np.ndarray:
    """The settings vector of :meth:`Workspace.control_step`: ``[max condition, kp 6, kd 6, bounded's 3, weights N]``."""
    return np.concatenate(([float(max_condition)], kp, kd, bounds, weights)).astype(float)


def control_layout(model: ChainModel, method: str) -> dict[str, int]:
    """Offsets into :meth:`Workspace.control_step`'s output (``size`` = its length)."""
    lay = model.layout(method)
    n = model.n
    base = lay.size
    offsets = {"id": 0, "ddq": base, "acc": base + n, "err": base + n + 6, "pos": base + n + 12,
               "rot": base + n + 15, "vel": base + n + 24, "cond": base + n + 30}
    offsets["size"] = base + n + 32
    return offsets
