"""The id_node's control path: joint state in, one command set per paired set out (a mixin of IdNode).

The messages are converted (:mod:`msg_adapters`), their stamps checked
(:class:`~coop_dynamics.control.clock_policy.StampPolicy`), paired and brought to one stamp
(:class:`~coop_dynamics.control.pairing.JointStateSets`), stepped
(:class:`~coop_dynamics.control.controller.Controller`), guarded
(:class:`~coop_dynamics.control.command_guard.CommandGuard`) and published. Nothing is computed
while the node is not active (:attr:`ManagedNode.active`: one attribute read per message). Mixed
into :class:`coop_dynamics.nodes.id_node.IdNode`, whose configure creates the state used here.
"""

from __future__ import annotations

import math
import time
from array import array
from typing import Any

import numpy as np
from rclpy.exceptions import InvalidHandle
from sensor_msgs.msg import JointState

from coop_dynamics.control.command_guard import PUBLISH
from coop_dynamics.control.pairing import PAIRED, PENDING, STALE
from coop_dynamics.errors import CoopDynamicsError, SingularConfigurationError
from coop_dynamics.nodes.rclpy_compat import take_queued
from msg_adapters import InvalidJointState, joint_state_from_cdr

#: joint-state messages one callback takes from the arms' queues (besides its own) before it
#: returns to the executor (timers, parameters, the reference)
DRAIN_LIMIT = 40


class IdNodeControl:
    """The joint-state callbacks, the control step, refusals and the silence watchdog."""

    system: Any
    active: bool
    _settings: Any

    def _on_joint_states(self, k: int, msg: bytes) -> None:
        """Arm ``k``'s message, then what the arms' queues already hold, one per arm in turn (at most
        DRAIN_LIMIT): the EventsExecutor hands over a whole burst of one arm's messages before the
        other's, which would leave most of them unpaired (rclpy_compat.take_queued). Inactive: dropped."""
        if not self.active:
            return
        self._on_joint_state(k, msg)
        j, empty, budget = k, 0, DRAIN_LIMIT
        while self._drain and budget > 0 and empty < self._r:
            j = j + 1 if j + 1 < self._r else 0
            try:
                ok, taken = take_queued(self._js_subs[j])
            except InvalidHandle:  # destroyed: shutting down
                return
            if not ok:
                self._drain = False
                self.get_logger().warn(
                    f"joint-state queues cannot be read directly ({taken}); one message per executor callback"
                )
                return
            if taken is None:
                empty += 1
                continue
            empty, budget = 0, budget - 1
            self._on_joint_state(j, taken)

    def _on_all_joint_states(self, raw: bytes) -> None:
        """One message with every arm's joints (joint_states_topic): the set is complete after it."""
        if not self.active:
            return
        try:
            msg = joint_state_from_cdr(raw)
        except InvalidJointState as exc:
            for k in range(self._r):
                self._sets.arrived(k, time.monotonic(), self._settings.input_timeout)
            self._reject("joint_state." + exc.field, f"{self._js_subs[0].topic_name}: {exc}")
            return
        for k in range(self._r):
            self._on_joint_state(k, msg)

    def _on_joint_state(self, k: int, msg: bytes | JointState) -> None:
        """Arm ``k``'s joint state (its CDR bytes, or the message of all arms): converted, its stamp checked
        (:class:`~coop_dynamics.control.clock_policy.StampPolicy`: a refused stamp changes nothing), stored."""
        t_start = time.perf_counter()
        sets = self._sets
        if sets.arrived(k, time.monotonic(), self._settings.input_timeout):
            self._stamps.restart(k)  # after a silence the stream may restart its clock
        try:
            if type(msg) is bytes:
                msg = joint_state_from_cdr(msg)
            q, dq, _, stamp = self._mappers[k].convert(msg)
        except InvalidJointState as exc:
            sets.discard(k)
            self._reject("joint_state." + exc.field, f"{self.system.arms[k].name}: {exc}")
            return
        why = self._stamps.check(k, stamp)
        if why is not None:  # the arm's pending state, its floor and its last stamp stay as they were
            self._reject("joint_state.header.stamp", f"{self.system.arms[k].name}: header.stamp: {why}")
            return
        s = self._settings
        what = sets.store(k, q, dq, stamp, msg.header.stamp, s.pairing_tolerance, s.input_timeout)
        while what == PAIRED:  # (a set taken can leave the next one complete in the queues)
            self._compute(t_start)
            what = sets.next_set(s.pairing_tolerance, s.input_timeout)
        if what != PENDING:
            self._unpaired(what)

    def _unpaired(self, what: str) -> None:
        """States dropped without a set (lagging: no partner within pairing_tolerance can come; stale: more than
        input_timeout apart, refused as such)."""
        sets = self._sets
        if what == STALE:
            self._reject(
                "stale",
                "joint states of the arms are more than input_timeout apart (the last set at "
                f"{sets.time:.9f} s); states dropped, waiting for a consistent set",
            )
        else:
            arms = self.system.arms
            waiting = ", ".join(arms[j].name for j in sets.waiting_for()) or "the other arms"
            self._warn(
                "pairing",
                f"joint states dropped unpaired ({', '.join(f'{a.name}: {n}' for a, n in zip(arms, sets.unpaired))} "
                f"so far) before {waiting} sent one within pairing_tolerance {self._settings.pairing_tolerance:g} s; "
                "one command per set",
            )

    def _compute(self, t_start: float) -> None:
        """One control step on the paired set (brought to its newest stamp: control.pairing)."""
        sets, s, counters = self._sets, self._settings, self._counters
        t_js = sets.time
        self._stamps.paired(sets.stamps)  # the arms' floors (a single message never moves them)
        q, dq = sets.q, sets.dq
        if self._schedule.accepted is None and s.wait_for_reference:
            counters.waiting += 1
            return
        if s.loop_tolerance > 0.0:
            err = self._last_loop_error = self._loop_error(q)
            if not err <= s.loop_tolerance:
                self._reject(
                    "loop_closure",
                    f"the joint states do not close the loop through the object: error "
                    f"{err:.3g} (m, rad) > loop_tolerance {s.loop_tolerance:g} (stamp {t_js:.9f} s)",
                )
                return
        counters.sets += 1
        pos, rot, vel, acc = self._schedule.setpoint(q, t_js)
        t_step = time.perf_counter()
        try:
            out = self._controller.step(q, dq, pos, rot, vel, acc)
        except (CoopDynamicsError, ArithmeticError, np.linalg.LinAlgError) as exc:
            if isinstance(exc, SingularConfigurationError):
                self._last_singular = exc
            self._reject("singular" if isinstance(exc, ArithmeticError) else "core_error", str(exc))
            return
        t_step = time.perf_counter() - t_step
        tau = out.result.tau
        taul = tau.tolist()  # the checks and messages on Python floats (cheaper than numpy for N ~ 6)
        if not all(map(math.isfinite, taul)):
            self._reject("non_finite_torque", f"the step gave non-finite torques {taul}")
            return
        verdict, out_tau, sat, text = self._guard.check(tau, taul, dq, s.envelope_policy)
        if sat is not self._guard.no_saturation:
            counters.saturated_sets += 1
            counters.saturated_window += 1
        if verdict != PUBLISH:
            if out_tau == "envelope":
                self._last_saturated = sat
            self._reject(out_tau, text)
            return
        if out_tau is not taul:  # saturated
            tau = np.array(out_tau)
        taul = out_tau
        for msg, pub, (a, b) in zip(self._cmd_msgs, self._cmd_pubs, self._arm_bounds):
            msg.data = array("d", taul[a:b])  # an array('d') is taken as is (a list is checked per item)
            pub.publish(msg)
        iw = out.result.internal_wrench.tolist() if self._wrench_listeners.current()[0] else None
        if iw and all(map(math.isfinite, iw)):
            w6 = self._wrench6
            for row, value in zip(self._task_rows, iw[: self.system.task_dim]):
                w6[row] = value
            wm = self._wrench_msg
            wm.header.stamp = sets.newest_stamp_object()  # the newest state's own stamp
            f, m = wm.wrench.force, wm.wrench.torque
            f.x, f.y, f.z, m.x, m.y, m.z = w6
            self._wrench_pub.publish(wm)
        counters.commands += 1
        self._have_command = True
        self._refusals.commanded(time.monotonic())
        np.copyto(self._last_tau, tau)
        self._q_last = q.copy()
        self._last_out = out
        self._last_saturated = sat
        self._timing.add(time.perf_counter() - t_start, t_step)

    def _reject(self, reason: str, text: str) -> None:
        """Count, warn (throttled) and apply the on_invalid_input policy: never a repeat of a command
        (command_guard.RefusalPolicy: at most one zero set per stretch without a computed command)."""
        self._counters.reject(reason)
        self._warn(reason, f"rejected input ({reason}): {text}")
        s = self._settings
        if self._refusals.refused(time.monotonic(), s.on_invalid_input, s.hold_timeout, s.on_hold_timeout):
            self._publish_zero("hold_last gave up" if s.on_invalid_input == "hold_last" else "on_invalid_input zero")

    def _publish_zero(self, why: str) -> None:
        for msg, pub in zip(self._zero_msgs, self._cmd_pubs):
            pub.publish(msg)
        self._counters.policy_publishes += 1
        self._warn("zero." + why, f"publishing zero torques ({why})")

    def _watchdog(self) -> None:
        """Refresh the stamp bound's clock reading; give up a held command after hold_timeout; report every
        arm silent for more than input_timeout (once per silence). Inactive: nothing."""
        if not self.active:
            return
        self._stamps.refresh()
        s = self._settings
        now, timeout, arms = time.monotonic(), s.input_timeout, self.system.arms
        if self._refusals.expired(now, s.on_invalid_input, s.hold_timeout, s.on_hold_timeout):
            self._publish_zero("hold_last gave up")
        for k in self._sets.newly_silent(now, timeout):
            quiet = self._sets.quiet(now, timeout)
            alive = [arms[j].name for j in range(self._r) if not quiet[j]]
            zero = s.on_invalid_input == "zero" and self._refusals.refused(
                now, "zero", s.hold_timeout, s.on_hold_timeout
            )
            self._warn(
                f"timeout.{k}",
                f"{arms[k].name}: no joint state for {now - self._sets.last_arrival[k]:.3f} s "
                f"(input_timeout {timeout:g} s)"
                + (f" while {', '.join(alive)} still send" if alive else "")
                + "; no command until it resumes"
                + ("; publishing zero torques (on_invalid_input zero)" if zero else ""),
            )
            if zero:
                self._publish_zero("on_invalid_input zero")
