"""What the id_node may publish: the command guard on computed torques and the policy for refused inputs.

:class:`CommandGuard` decides for a computed torque set: beyond ``max_torque_ratio`` times a motor's
stall torque it is never published (whatever ``envelope_policy`` says; the default 2 is the
envelope's own extreme, ``stall + (stall / no_load_speed) * no_load_speed``: the braking torque of
a motor driven back at its no-load speed); outside the torque-speed envelope (eq. 36,
:func:`coop_dynamics.load.envelope.torque_envelope`) it is reported, saturated or refused.

:class:`RefusalPolicy` decides what a refused input makes the node publish (issue 25: each refusal
used to re-send the last command, 6431 commands per arm for 1407 computed sets under load, and a
lockstep plant ran open loop on one frozen command): never a repeat of a command. ``hold_last``:
nothing (the drivers keep the last command) for at most ``hold_timeout`` after the last computed
command, then one zero set (``on_hold_timeout: zero``) or nothing more (``stop``); ``zero``: one zero
set when the refusals begin (or an arm falls silent); ``stop``: nothing. So commands per arm <= computed sets, plus at most
one zero set per stretch without a computed command.

No ROS: torques are lists of floats (the node's hot path), times ``time.monotonic()`` values.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from coop_dynamics.load.envelope import envelope_slopes, torque_envelope
from coop_dynamics.model.system import System

#: verdicts of :meth:`CommandGuard.check`
PUBLISH, REFUSE = "publish", "refuse"


class CommandGuard:
    """The physical limit and the envelope policy of one system's motors."""

    def __init__(self, system: System, max_torque_ratio: float = 2.0) -> None:
        self.system = system
        stall = system.stall_torques
        self._envelope = (stall.tolist(), envelope_slopes(system).tolist())  # eq. 36 on Python floats
        self.no_saturation = np.zeros(system.dof, dtype=bool)
        self.configure(max_torque_ratio)

    def configure(self, max_torque_ratio: float) -> None:
        self.max_torque_ratio = float(max_torque_ratio)
        self.limits = (self.max_torque_ratio * self.system.stall_torques).tolist()

    def check(
        self, tau: np.ndarray, taul: list[float], dq: np.ndarray, envelope_policy: str
    ) -> tuple[str, list[float] | str, np.ndarray, str]:
        """``(PUBLISH, torques to publish, saturated joints, '')`` or ``(REFUSE, reason, saturated joints,
        one line)``; ``reason`` is ``non_physical_torque`` or ``envelope``. ``taul`` is ``tau.tolist()``."""
        limits = self.limits
        if any(abs(x) > lim for x, lim in zip(taul, limits)):  # never published, whatever the policy
            worst = max(range(len(taul)), key=lambda j: abs(taul[j]) / limits[j])
            return (
                REFUSE,
                "non_physical_torque",
                self.no_saturation,
                f"{self.system.joint_names[worst]}: {taul[worst]:.4g} N m, beyond max_torque_ratio "
                f"{self.max_torque_ratio:g} x its stall torque (near a singularity, or a reference beyond the arms?)",
            )
        # the envelope on Python floats, numpy only when outside it
        if not any(t > ts - k * v or t < -ts - k * v for t, v, ts, k in zip(taul, dq.tolist(), *self._envelope)):
            return PUBLISH, taul, self.no_saturation, ""
        lo, hi = torque_envelope(self.system, dq)
        sat = (tau > hi) | (tau < lo)
        if envelope_policy == "refuse":
            names = [j for j, flag in zip(self.system.joint_names, sat) if flag]
            return (
                REFUSE,
                "envelope",
                sat,
                f"torques outside the motor envelope at {', '.join(names)} "
                f"(envelope_policy refuse): {tau[sat].tolist()} N m",
            )
        if envelope_policy == "saturate":
            return PUBLISH, np.clip(tau, lo, hi).tolist(), sat, ""
        return PUBLISH, taul, sat, ""


class RefusalPolicy:
    """What a refused input (or a stretch without any computed command) makes the node publish."""

    def __init__(self) -> None:
        self.last_command: float | None = None  # time of the last computed command (None: none yet)
        self.refused_since_command = 0  # inputs refused since then
        self.zero_sent = False  # the one zero set of this stretch went out
        self.gave_up = False  # hold_last: held for hold_timeout, given up
        self.give_ups = 0

    def commanded(self, now: float) -> None:
        """A computed command set went out: a new stretch begins."""
        self.last_command = now
        self.refused_since_command = 0
        self.zero_sent = self.gave_up = False

    def refused(self, now: float, policy: str, hold_timeout: float, on_hold_timeout: str) -> bool:
        """An input was refused; True if the node publishes one zero set now."""
        self.refused_since_command += 1
        if policy == "zero":
            return self._zero_once()
        return self.expired(now, policy, hold_timeout, on_hold_timeout)

    def expired(self, now: float, policy: str, hold_timeout: float, on_hold_timeout: str) -> bool:
        """hold_last: True (once) when inputs were refused and no command computed for ``hold_timeout`` since
        the last one, and ``on_hold_timeout`` is ``zero``. Called on refusals and from the node's watchdog
        (the refusals may stop coming: a lockstep plant waits for the command that never comes)."""
        if (
            policy != "hold_last"
            or self.gave_up
            or self.last_command is None
            or not self.refused_since_command
            or now - self.last_command < hold_timeout
        ):
            return False
        self.gave_up = True
        self.give_ups += 1
        return on_hold_timeout == "zero" and self._zero_once()

    def _zero_once(self) -> bool:
        if self.zero_sent:
            return False
        self.zero_sent = True
        return True

    def status(self, now: float, policy: str, hold_timeout: float) -> str:
        """What is held right now, one line ('' while commands flow)."""
        if self.last_command is None or not self.refused_since_command and not self.gave_up:
            return ""
        age = now - self.last_command
        if self.gave_up:
            return f"no computed command for {age:.3f} s: hold_last gave up after hold_timeout {hold_timeout:g} s"
        if policy == "hold_last":
            return (
                f"holding the last command for {age:.3f} s (hold_last; gives up after hold_timeout {hold_timeout:g} s)"
            )
        return f"no computed command for {age:.3f} s (on_invalid_input {policy})"


def refusing_status(refused: int, commands: int, reasons: Sequence[str]) -> str:
    """'' unless every input since the last report was refused: then one line for ``id_node: control``."""
    if refused <= 0 or commands > 0:
        return ""
    return f"every input refused since the last report ({refused}: {', '.join(reasons) or '?'}); no command computed"
