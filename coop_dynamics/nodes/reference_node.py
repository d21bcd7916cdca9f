"""reference_node: publishes the object's reference trajectory on the latched ``/object/reference``.

The whole trajectory goes out once as one ``trajectory_msgs/MultiDOFJointTrajectory``
(:func:`msg_adapters.reference_msg`: one transform + world-frame twist + acceleration of the
object's centre C per point, ``joint_names = ['object']``, ``header.frame_id = 'world'``) on a
reliable, transient-local, keep-last-1 publisher, like ``/robot_description``: a subscriber that
starts later still gets it. Whenever a parameter changes (``ros2 param set``), the trajectory
is rebuilt and published again (a bad value is refused with the reason; nothing changes). The
parameters that name files or a mode (``config``, ``mode``, ``cache_dir``: :data:`READ_ONLY`) are
read-only: read at start only, so no participant makes the node read or create a file (issue 25: it
created any folder tree and wrote a cache file into it, and a refusal quoted a root-only file).

Parameters:
    config (string, read-only, ``""`` = the installed paper.yaml): system YAML.
    mode (string, read-only, ``point_to_point``): ``point_to_point`` or ``paper_forward``.
    (The building is ROS-free: :mod:`coop_dynamics.io.reference_build`, on the core's ObjectPath; this node
    declares the table, publishes the path as a message and answers parameter changes.)
    displacement (double[3], [0.0, -0.01, 0.0]): point_to_point: move of C, m, world axes.
        The defaults keep every motor of the paper's arms inside its torque-speed envelope
        (DLCC about 21 kg zero_internal, 126 kg optimal, object 18.84 kg).
    rotation (double[3], [0.0, 0.0, 0.05]): point_to_point: rotation vector, rad, world axes;
        the final orientation is ``exp([rotation]x) R0``.
    move_duration (double, 1.0): point_to_point: s, quintic in pose (zero velocity and
        acceleration at both ends, :func:`coop_dynamics.dynamics.trajectory.quintic_path`).
    hold (double, 0.5): point_to_point: s at rest at the goal after the move.
    sample_dt (double, 0.01): s between points (both modes).
    duration (double, 2.0): paper_forward: s of the paper's forward run (the config's
        constant torques from rest, RK4 at 1 ms), whose object path
        (:func:`coop_dynamics.dynamics.trajectory.object_path_from_joints`) becomes the reference;
        cached in ``cache_dir`` under a key hashing the config file and these numbers.
    cache_dir (string, read-only, ``""`` = the private per-user cache, ``$XDG_CACHE_HOME/coop_dynamics`` or
        ``~/.cache/coop_dynamics``; ``$COOP_DYNAMICS_CACHE`` overrides): where paper_forward paths are
        kept (folder mode 0700, refused if others may write to it; entries content-checked).
    start_time (double, 0.0): ``header.stamp``, s; 0 = "start when the controller first sees it".
    fastest_payload (double, 0.0): point_to_point: > 0 kg times the move fastest for that payload
        with ``fastest_method`` (:func:`coop_dynamics.load.time_optimal.fastest_object_path`: the
        straight move, at rest at both ends, every motor inside its envelope; move_duration is then
        not used); 0 = the quintic move over move_duration.
    fastest_method (string, ``zero_internal``): zero_internal | optimal | best, for fastest_payload.

Both modes start at the object's pose at the config's initial joint angles
(:func:`coop_dynamics.model.kinematics.object_pose`). In a planar workspace the displacement's z and
the rotation's x, y must be zero.
"""

from __future__ import annotations

import sys
from typing import Any, Mapping

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from trajectory_msgs.msg import MultiDOFJointTrajectory

from coop_dynamics.dynamics.trajectory import ObjectPath
from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.io.reference_build import DEFAULTS, RANGES, BuiltReference, ReferenceParameterError, build_reference
from coop_dynamics.model.config import default_config_path
from coop_dynamics.model.rotations import matrix_to_quaternion
from coop_dynamics.model.system import System
from coop_dynamics.nodes._startup import run_node, set_up_or_destroy
from coop_dynamics.nodes.descriptors import declare_entry
from coop_dynamics.nodes.qos import reliable_qos
from coop_dynamics.nodes.rclpy_compat import Kick, shutdown_executor, spin_in_bounded_waits
from coop_dynamics.nodes.robot_description import load_system_for
from msg_adapters import ObjectReference, reference_msg

NODE_NAME = "reference_node"
TOPIC = "object/reference"  # relative: a namespace moves it
#: parameters naming files or a mode: read at start only
READ_ONLY = ("config", "mode", "cache_dir")
#: Latched: reliable, transient-local, keep the last one.
LATCHED_QOS = reliable_qos(1, latched=True)
DESCRIPTIONS = {
    "config": "system YAML ('' = the installed config/paper.yaml); read at start only",
    "mode": "point_to_point | paper_forward; read at start only",
    "displacement": "point_to_point: move of the object's centre, m, world axes [dx, dy, dz]",
    "rotation": "point_to_point: rotation vector, rad, world axes [rx, ry, rz]",
    "move_duration": "point_to_point: duration of the quintic move, s",
    "hold": "point_to_point: time at rest at the goal, s",
    "sample_dt": "time between trajectory points, s",
    "duration": "paper_forward: length of the forward run, s",
    "cache_dir": "paper_forward cache folder ('' = ~/.cache/coop_dynamics or $XDG_CACHE_HOME/coop_dynamics); read at start only",
    "start_time": "header.stamp, s (0 = start when the controller first sees it)",
    "fastest_payload": "point_to_point: > 0 = the fastest timing of the move for this payload, kg (0 = quintic)",
    "fastest_method": "fastest_payload's distribution: zero_internal | optimal | best",
}


def object_reference(path: ObjectPath, stamp: float = 0.0) -> ObjectReference:
    """The :class:`msg_adapters.ObjectReference` of an object path (world frame, joint 'object')."""
    return ObjectReference(
        np.asarray(path.t, float),
        path.position,
        matrix_to_quaternion(path.rotation),
        path.velocity[:, :3],
        path.velocity[:, 3:],
        path.acceleration[:, :3],
        path.acceleration[:, 3:],
        stamp=float(stamp),
        frame_id="world",
        joint_name="object",
    )


# ---------------------------------------------------------------------- node
class ReferenceNode(Node):
    """``reference_node``: builds the reference from its parameters and publishes it, latched.

    Attributes:
        built: the :class:`BuiltReference` last published (``reference``, ``system`` as properties).
        publish_count: how many times it was published (1 + accepted parameter changes).

    Raises:
        ReferenceParameterError / ConfigError / FileNotFoundError: bad parameters at start.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        set_up_or_destroy(self, self._setup)

    def _setup(self) -> None:
        for name, default in DEFAULTS.items():
            # dynamic typing: 1 and 1.0 (or [0, 0, 0.1]) are both accepted; build_reference checks values
            declare_entry(
                self,
                name,
                default,
                DESCRIPTIONS[name],
                range=RANGES.get(name),
                error=ReferenceParameterError,
                read_only=name in READ_ONLY,
                dynamic_typing=name not in READ_ONLY + ("fastest_method",),
                check_range=False,
            )
        values = self._values()  # the system may take its URDF from robot_description: wait for it
        self.built = build_reference(values, load_system_for(self, str(values["config"] or default_config_path())))
        self._reference = object_reference(self.built.path, self.built.start_time)
        self._pending: BuiltReference | None = None
        self.publish_count = 0
        self.publisher = self.create_publisher(MultiDOFJointTrajectory, TOPIC, LATCHED_QOS)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self._publish()

    def _values(self, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
        values = {name: self.get_parameter(name).value for name in DEFAULTS}
        values.update(overrides or {})
        return values

    def _validate(self, params: list[Any]) -> SetParametersResult:
        overrides = {p.name: p.value for p in params if p.name in DEFAULTS}
        if not overrides:
            return SetParametersResult(successful=True)
        try:
            self._pending = build_reference(self._values(overrides), self.built.system)
        except ReferenceParameterError as exc:  # names a parameter value, never a file's content
            self._pending = None
            return SetParametersResult(successful=False, reason=str(exc))
        except (CoopDynamicsError, ValueError, TypeError, OSError) as exc:  # e.g. the cache: said here only
            self._pending = None
            self.get_logger().error(f"parameters {', '.join(overrides)} refused: {exc}")
            return SetParametersResult(
                successful=False,
                reason="the reference cannot be built from the configured "
                "files with these values (the node's log says why)",
            )
        return SetParametersResult(successful=True)

    def _apply(self, params: list[Any]) -> None:
        if self._pending is None:
            return
        self.built = self._pending
        self._reference = object_reference(self.built.path, self.built.start_time)
        self._pending = None
        self._publish()

    @property
    def reference(self) -> ObjectReference:
        """The reference last published (the message's type, :class:`msg_adapters.ObjectReference`)."""
        return self._reference

    @property
    def system(self) -> System:
        return self.built.system

    def _publish(self) -> None:
        ref = self.reference
        self.publisher.publish(reference_msg(ref))
        self.publish_count += 1
        self.get_logger().info(
            f"published {self.publisher.topic_name}: {self.built.summary}; {len(ref)} points over {ref.duration:g} s, "
            f"header stamp {ref.stamp:g} s"
        )


def main(args: list[str] | None = None) -> int:
    """Publish the reference and keep serving it (and parameter changes) until SIGINT/SIGTERM.

    Exit codes: 0 on SIGINT/SIGTERM, 2 on bad parameters, config or ROS arguments (one line on
    stderr).
    """

    def spin(node: ReferenceNode) -> int:
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            spin_in_bounded_waits(executor, "single", Kick())
        finally:
            shutdown_executor(executor)
        return 0

    return run_node(
        NODE_NAME, ReferenceNode, spin, setup_errors=(CoopDynamicsError, ValueError, FileNotFoundError), args=args
    )


if __name__ == "__main__":
    sys.exit(main())
