"""The motors' torque-speed envelopes (paper eq. 36): the limits every distribution and capacity respect.

tau_max = tau_s - (tau_s / w_s) dq,    tau_min = -tau_s - (tau_s / w_s) dq
"""

from __future__ import annotations

import numpy as np

from coop_dynamics.model.system import System


def envelope_slopes(system: System) -> np.ndarray:
    """``tau_s / w_s`` of every motor ``(N,)``, N m s/rad: how much torque each rad/s of its joint costs (eq. 36's
    slope; the command guard's float check, the timing's envelope on a path and a shorted motor's brake use it)."""
    return system.stall_torques / system.no_load_speeds


def torque_envelope(system: System, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(tau_min, tau_max) of every motor at joint rates ``dq`` ``(..., N)`` (eq. 36), N m."""
    ts = system.stall_torques
    slope = envelope_slopes(system)
    dq = np.asarray(dq, dtype=float)
    return -ts - slope * dq, ts - slope * dq


def envelope_violation(system: System, tau: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """How far each torque lies outside its envelope (<= 0 inside), ``(..., N)``, N m."""
    lo, hi = torque_envelope(system, dq)
    return np.maximum(tau - hi, lo - tau)
