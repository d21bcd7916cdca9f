"""Newton-Euler dynamics of the shared object (paper eqs. 11-13).

    Y = [m_c I, 0; 0, K_c] [a_C; dw_c] + [-m_c g; w_c x (K_c w_c)] = sum_m W_m F_m = W F

``Y`` is the wrench the arms must apply at the object's centre C (world axes) to give it the
acceleration ``[a_C; dw_c]``; ``K_c`` is the inertia about C in world axes (``R K R^T``).
"""

from __future__ import annotations

import numpy as np

from coop_dynamics.model.rotations import cross
from coop_dynamics.model.system import RigidObject


def object_mass_matrix(obj: RigidObject, rotation: np.ndarray) -> np.ndarray:
    """``diag(m_c I, K_c)`` in world axes, ``(..., 6, 6)``, kg and kg m^2."""
    rotation = np.asarray(rotation, dtype=float)
    m = np.zeros(rotation.shape[:-2] + (6, 6))
    m[..., :3, :3] = obj.mass * np.eye(3)
    m[..., 3:, 3:] = rotation @ obj.inertia @ np.swapaxes(rotation, -1, -2)
    return m


def object_bias_wrench(obj: RigidObject, rotation: np.ndarray, omega: np.ndarray, gravity: np.ndarray) -> np.ndarray:
    """``[-m_c g; w x (K_c w)]``: the part of Y independent of the acceleration, ``(..., 6)``."""
    rotation = np.asarray(rotation, dtype=float)
    omega = np.asarray(omega, dtype=float)
    kw = np.einsum("...ij,...j->...i", rotation @ obj.inertia @ np.swapaxes(rotation, -1, -2), omega)
    lin = np.broadcast_to(-obj.mass * np.asarray(gravity, dtype=float), omega.shape)
    return np.concatenate([lin, cross(omega, kw)], -1)


def object_kinetic_energy(obj: RigidObject, rotation: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """``1/2 v^T diag(m, K_c) v`` of the 6-D twist ``[v_C; w]`` at C, J."""
    m = object_mass_matrix(obj, rotation)
    return 0.5 * np.einsum("...i,...ij,...j->...", velocity, m, velocity)
