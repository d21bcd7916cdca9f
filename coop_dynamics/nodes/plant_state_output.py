"""What a plant publishes for each state: one JointState per arm, the object's Odometry, the Clock.

The messages are built once and refilled per state (:mod:`msg_adapters.reusable`); a topic nobody subscribes to
is skipped (volatile: the middleware would drop it), the subscription counts read every 10 ms
(:class:`~coop_dynamics.nodes.listeners.Listeners`), so a plant with no listeners only integrates. The object's
state comes from the compiled step when it ran (:meth:`Integrator.object_state`), else from
:func:`~coop_dynamics.model.kinematics.object_pose_and_twist`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from coop_dynamics.dynamics.simulation import Integrator
from coop_dynamics.model.kinematics import object_pose_and_twist
from coop_dynamics.model.rotations import matrix_to_quaternion
from coop_dynamics.model.system import System
from coop_dynamics.nodes.listeners import Listeners
from coop_dynamics.nodes.plant_node_health import sim_time_msg
from msg_adapters import odometry_msg
from msg_adapters.reusable import ClockBuffer, JointStateBuffer, OdometryBuffer


class PlantStateOutput:
    """Publish the state of a plant's integrator on its publishers (``joint_pubs`` in arm order, the object's, the
    clock's)."""

    def __init__(
        self, system: System, integ: Integrator, joint_pubs: Sequence[Any], object_pub: Any, clock_pub: Any
    ) -> None:
        self.system, self.integ = system, integ
        self.joint_pubs, self.object_pub, self.clock_pub = list(joint_pubs), object_pub, clock_pub
        self.listeners = Listeners((*self.joint_pubs, object_pub, clock_pub), refresh=0.01)
        self._joint_out = [JointStateBuffer(list(arm.joint_names)) for arm in system.arms]
        self._clock_out = ClockBuffer()
        self._odometry_out = OdometryBuffer("world", "object") if integ.compiled else None

    def publish(self, t_ns: int, applied: np.ndarray) -> None:
        """The integrator's state at sim time ``t_ns`` with the torques ``applied`` over the step that ended there,
        on every topic someone listens to (joint states first, then object, clock)."""
        integ = self.integ
        q, dq = integ.q, integ.dq
        counts = self.listeners.current()
        for i, sl in enumerate(self.system.arm_slices):
            if counts[i]:
                self.joint_pubs[i].publish(
                    self._joint_out[i].fill(t_ns, q[sl].tolist(), dq[sl].tolist(), applied[sl].tolist())
                )
        if counts[-2]:
            if self._odometry_out is not None:
                pos, rot, twist = integ.object_state()  # the compiled kernel's, as object_pose_and_twist
                msg = self._odometry_out.fill(t_ns, pos.tolist(), rot.ravel().tolist(), twist.tolist())
            else:
                p, r, v, w = object_pose_and_twist(self.system, q, dq)
                msg = odometry_msg(p, matrix_to_quaternion(r), v, w, "world", "object", stamp=sim_time_msg(t_ns))
            self.object_pub.publish(msg)
        if counts[-1]:
            self.clock_pub.publish(self._clock_out.fill(t_ns))
