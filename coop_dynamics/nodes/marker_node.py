"""marker_node: the object, its grasps and the internal wrench as ``visualization_msgs/MarkerArray``, at a low rate.

Off the control path: its own process; it subscribes to the plant's ``object/state`` (nav_msgs/Odometry; or,
``source: joint_states``, arm 1's joint state: the pose by forward kinematics, for a real robot) and id_node's
``object/internal_wrench`` with best-effort, depth-1 readers that no executor waits on
(a second, never-spun node holds them), and takes the newest sample of each once per tick of a
``rate`` Hz steady timer, so a 1 kHz stream costs it nothing between ticks. A tick with no new state
publishes nothing (the markers stay: lifetime 0). The geometry is
:func:`coop_dynamics.control.markers.scene`; the messages :mod:`msg_adapters.markers`. ``/tf``: the
object's frame (the state's ``child_frame_id`` in its ``header.frame_id``) where ``tf2_msgs`` imports
(a ROS install; not on PyPI), else one INFO line says it is skipped. Parameters: ``MARKER_PARAMETERS``;
docs/ros_interface.md.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from coop_dynamics.control.markers import MARKER_PARAMETERS, pose_from_first_arm, scene
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.model.config import default_config_path
from coop_dynamics.model.rotations import matrix_to_quaternion, quaternion_to_matrix
from coop_dynamics.nodes._startup import run_node, set_up_or_destroy
from coop_dynamics.nodes.descriptors import descriptor
from coop_dynamics.nodes.qos import reliable_qos
from coop_dynamics.nodes.rclpy_compat import shutdown_executor, take_queued
from coop_dynamics.nodes.robot_description import load_system_for
from msg_adapters import AdapterError, JointStateMapper, marker_array, odometry_from_msg, transform_msg, wrench_from_msg

NODE_NAME = "marker_node"
#: the inputs: the newest sample only, from any publisher (best effort matches reliable ones too)
NEWEST = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)


class MarkerSetupError(CoopDynamicsError):
    """A parameter or the config is unusable; the message is one line."""


class MarkerNode(Node):
    """Publishes the markers (module docstring). ``published`` counts the MarkerArrays sent."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._inputs: Node | None = None
        set_up_or_destroy(self, self._setup)

    def _setup(self) -> None:
        values = {}
        for name, p in MARKER_PARAMETERS.items():
            try:
                values[name] = self.declare_parameter(
                    name, p.default, descriptor(p.description, read_only=True, range=p.range)
                ).value
            except Exception as exc:  # rclpy's InvalidParameterTypeException, an out-of-range value
                raise MarkerSetupError(f"parameter {name}: {exc}") from None
        config = str(values["config"]) or str(default_config_path())
        try:
            self.system = load_system_for(self, config)
        except CoopDynamicsError as exc:
            raise MarkerSetupError(f"config: {exc}") from None
        self.force_scale, self.torque_scale = float(values["force_scale"]), float(values["torque_scale"])
        self.published = 0
        self._last_state: Any = None
        self._wrench: np.ndarray | None = None
        # the readers live on a node no executor spins: nothing wakes this process per message
        self._inputs = Node(
            f"{self.get_name()}_inputs",
            namespace=self.get_namespace(),
            context=self.context,
            start_parameter_services=False,
        )
        self.source, self.world_frame = str(values["source"]), str(values["world_frame"])
        if self.source == "object_state":
            state_topic = self.resolve_topic_name(str(values["state_topic"]))
            self._state_sub = self._inputs.create_subscription(Odometry, state_topic, lambda m: None, NEWEST)
        elif self.source == "joint_states":
            arm = self.system.arms[0]
            self._mapper = JointStateMapper(arm.joint_names)
            state_topic = self.resolve_topic_name(str(values["joint_states_topic"]) or f"{arm.name}/joint_states")
            self._state_sub = self._inputs.create_subscription(JointState, state_topic, lambda m: None, NEWEST)
        else:
            raise MarkerSetupError(f"parameter source: {self.source!r}: use object_state or joint_states")
        wrench_topic = str(values["wrench_topic"])
        self._wrench_sub = (
            self._inputs.create_subscription(
                WrenchStamped, self.resolve_topic_name(wrench_topic), lambda m: None, NEWEST
            )
            if wrench_topic
            else None
        )
        self.pub = self.create_publisher(MarkerArray, str(values["markers_topic"]), reliable_qos(10))
        self._tf_pub, tf_note = None, "no /tf (publish_tf false)"
        if values["publish_tf"]:
            try:
                from tf2_msgs.msg import TFMessage
            except ImportError:
                tf_note = "no /tf: tf2_msgs is not installed (a ROS install has it; it is not on PyPI)"
            else:
                self._tf_msg = TFMessage
                self._tf_pub, tf_note = self.create_publisher(TFMessage, "/tf", reliable_qos(100)), "the object on /tf"
        steady = Clock(clock_type=ClockType.STEADY_TIME)  # the viewer's rate, whatever the sim clock does
        self.create_timer(1.0 / float(values["rate"]), self.tick, clock=steady)
        self.get_logger().info(
            f"ready: markers of {self.system.name} ({len(self.system.arms)} grasps) on {self.pub.topic_name} at "
            f"{float(values['rate']):g} Hz from {state_topic}"
            + (f" and {self._wrench_sub.topic_name}" if self._wrench_sub else "")
            + f"; {tf_note}"
        )

    @staticmethod
    def _newest(sub: Any) -> Any:
        newest = None
        while True:
            ok, msg = take_queued(sub)
            if not ok or msg is None:
                return newest
            newest = msg

    def tick(self) -> None:
        """Take the newest state (and wrench); if the state is new, publish the markers (and /tf)."""
        if self._wrench_sub is not None:
            w = self._newest(self._wrench_sub)
            if w is not None:
                try:
                    self._wrench = wrench_from_msg(w).wrench
                except AdapterError:
                    self._wrench = None
        msg = self._newest(self._state_sub)
        if msg is None:
            return
        try:
            if self.source == "object_state":
                state = odometry_from_msg(msg)
                position, quaternion, frame, child = (
                    state.position,
                    state.quaternion,
                    state.frame_id,
                    state.child_frame_id,
                )
                rotation = quaternion_to_matrix(np.asarray(quaternion))
            else:
                position, rotation = pose_from_first_arm(self.system, self._mapper.convert(msg)[0])
                quaternion, frame, child = matrix_to_quaternion(rotation), self.world_frame, "object"
        except AdapterError as exc:
            self.get_logger().warn(f"{self._state_sub.topic_name}: {exc}", throttle_duration_sec=5.0)
            return
        shapes = scene(self.system, position, rotation, self._wrench, self.force_scale, self.torque_scale)
        self.pub.publish(marker_array(shapes, frame, msg.header.stamp))
        if self._tf_pub is not None:
            t = transform_msg(position, quaternion, frame, child or "object", msg.header.stamp)
            self._tf_pub.publish(self._tf_msg(transforms=[t]))
        self.published += 1

    def destroy_node(self) -> None:
        if self._inputs is not None:
            self._inputs.destroy_node()
            self._inputs = None
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Publish markers until SIGINT/SIGTERM (exit 0); a bad parameter or config: one line, exit 2."""

    def spin(node: MarkerNode) -> int:
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            executor.spin()
        finally:
            shutdown_executor(executor)
        return 0

    return run_node(
        NODE_NAME, MarkerNode, spin, setup_errors=(CoopDynamicsError, ValueError, FileNotFoundError), args=args
    )


if __name__ == "__main__":
    sys.exit(main())
