"""recorder_node: record the system's topics into one rosbag2 bag (MCAP), like ``ros2 bag record``.

Parameters (all read once at start; read-only: a runtime change is refused):
    output (string): bag folder to create; default ``recordings/run_<YYYYmmdd_HHMMSS>``.
    topics (string[]): topics to record; default: the system's topics (architecture.md) for
        the arms of ``config``: ``/<arm>/joint_states``, ``/<arm>/effort_commands``,
        ``/object/reference``, ``/object/internal_wrench``, ``/object/state``,
        ``/diagnostics``, ``/clock``; all but the last two in the node's namespace (``-r __ns:=/team1``:
        ``/team1/arm1/joint_states``), as the team's nodes name them (relative names given in ``topics``
        too).
    config (string): system YAML whose arm names give the per-arm topics; default
        :func:`coop_dynamics.model.config.default_config_path`.
    record_all (bool, false): also record every other topic that appears (hidden ones excepted).
    compression (string, ``zstd``): chunk compression, ``zstd`` or ``none``.
    qos_depth (int, 1000): history depth of the subscriptions.
    chunk_size (int, 1048576): MCAP chunk size, bytes.
    flush_interval (double, 1.0): seconds between forced chunk flushes (bounds what a SIGKILL
        loses; 0 = only when a chunk is full).
    discovery_period (double, 0.1): seconds between polls of the ROS graph.

Each topic is subscribed once a publisher of it is discovered, with the publisher's type and a
QoS adapted to its offer (reliable, or best-effort if a publisher is; transient-local when every
publisher is, as the latched ``/object/reference``), like ``ros2 bag record``. Messages are taken
as CDR bytes (``raw=True``) and written without decoding; ``log_time`` = receive time on the
node clock, ``publish_time`` = the DDS source timestamp.
SIGINT/SIGTERM stop the spin loop; what has already arrived is taken, then the bag is closed
cleanly (while the ROS context is still up) and the per-topic counts are logged. A bad
``output``, ``config``, parameter or ROS argument gives one error line and exit code 2. When a
write fails while recording (disk full, file-size limit, ...), recording stops: one error line
names the file and the OS error and says how to recover what is on disk (every complete chunk:
``coop-dynamics bag recover <file> <new bag>``), and the node exits 1. The recording logic is
:mod:`coop_dynamics.io.bag_writer`; :class:`~coop_dynamics.nodes.bag_recorder.BagRecorder` /
:func:`~coop_dynamics.nodes.bag_recorder.record_to_bag` attach it to any node (this node and the
one-process demo record that way).
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.io.bag_writer import BagWriter
from coop_dynamics.io.recorder_settings import RECORDER_PARAMETERS
from coop_dynamics.io.recorder_topics import ARM_TOPICS, SYSTEM_TOPICS, in_namespace, system_topics
from coop_dynamics.nodes._startup import init_ros, set_up_or_destroy, warn_unmatched_params_files
from coop_dynamics.nodes.bag_recorder import drain, record_to_bag
from coop_dynamics.nodes.descriptors import declare_entry
from coop_dynamics.nodes.rclpy_compat import Kick, spin_in_bounded_waits

NODE_NAME = "recorder_node"


class RecorderParameterError(CoopDynamicsError):
    """A recorder parameter has the wrong type or value (the message names it)."""


class RecorderNode(Node):
    """``recorder_node``: reads its parameters, opens the bag, records with a :class:`~coop_dynamics.nodes.bag_recorder.BagRecorder`.

    Raises (from the constructor):
        RecordingError: the bag cannot be created, or a parameter is invalid.
        ConfigError: the ``config`` file is unreadable or invalid.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        set_up_or_destroy(self, self._setup)

    def _setup(self) -> None:
        stamp = time.strftime("%Y%m%d_%H%M%S")
        output = str(self._declare("output", f"recordings/run_{stamp}")) or f"recordings/run_{stamp}"  # '' = default
        self._declare("topics", Parameter.Type.STRING_ARRAY)
        config = str(self._declare("config", ""))
        record_all = bool(self._declare("record_all", False))
        compression = str(self._declare("compression", "zstd"))
        qos_depth = int(self._declare("qos_depth", 1000))
        chunk_size = int(self._declare("chunk_size", 1024 * 1024))
        flush_interval = float(self._declare("flush_interval", 1.0))
        discovery_period = float(self._declare("discovery_period", 0.1))

        topics = self._topics_parameter(config)
        self.writer = BagWriter(output, compression=compression, chunk_size=chunk_size)
        self.recorder = record_to_bag(
            self,
            self.writer,
            topics,
            record_all=record_all,
            qos_depth=qos_depth,
            discovery_period=discovery_period,
            flush_interval=flush_interval,
        )
        waiting = self.recorder.waiting
        self.get_logger().info(
            f"recording into {self.writer.path}"
            + (f"; waiting for publishers of {', '.join(waiting)}" if waiting else "")
            + ("; and of any other topic" if record_all else "")
        )

    def _declare(self, name: str, default: Any) -> Any:
        """Declare a read-only parameter of the table; a value of the wrong type or out of range is one clear error."""
        description, value_range = RECORDER_PARAMETERS[name]
        return declare_entry(self, name, default, description, range=value_range, error=RecorderParameterError)

    def _topics_parameter(self, config: str) -> dict[str, str | None]:
        try:
            names = list(self.get_parameter("topics").value or [])
        except Exception:  # declared without a value: the system's topics
            names = []
        if not names:
            return dict(self._system_topics(config, self.get_namespace()))
        return {
            in_namespace(t, self.get_namespace() if not t.startswith("/") else ""):  # relative: in the namespace
            SYSTEM_TOPICS.get(t) or ARM_TOPICS.get(t.rsplit("/", 1)[-1])
            for t in names
        }

    @staticmethod
    def _system_topics(config: str, namespace: str = "") -> dict[str, str]:
        from coop_dynamics.errors import RobotDescriptionRequired
        from coop_dynamics.model.config import config_arm_names, default_config_path, load_system

        path = Path(config) if config else default_config_path()
        try:
            return system_topics((arm.name for arm in load_system(path).arms), namespace)
        except RobotDescriptionRequired:  # the URDF comes from a topic: the arm names are in the YAML
            return system_topics(config_arm_names(path), namespace)

    def close(self) -> dict[str, int]:
        """Close the bag and log the per-topic message counts."""
        counts = self.recorder.close()
        lines = ", ".join(f"{t}: {n}" for t, n in counts.items()) or "no topic had a publisher"
        what = "stopped after the failed write; on disk in" if self.writer.failed is not None else "closed"
        self.get_logger().info(f"{what} {self.writer.path}: {sum(counts.values())} messages ({lines})")
        return counts


def recovery_hint(writer: BagWriter) -> str:
    """How to get back what a failed bag holds on disk."""
    return f"every complete chunk on disk is readable: coop-dynamics bag recover {writer.mcap_path} <new bag folder>"


class _StopSignals:
    """SIGINT/SIGTERM set a flag (the spin loop then closes the bag while ROS is still up);
    a second signal raises KeyboardInterrupt to leave anything stuck."""

    def __init__(self) -> None:
        self.stop = False
        self._previous = {sig: signal.signal(sig, self._handle) for sig in (signal.SIGINT, signal.SIGTERM)}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.stop:
            raise KeyboardInterrupt
        self.stop = True

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def main(args: list[str] | None = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; 0 on a clean close, 2 if it cannot start (bad ROS arguments,
    parameter, config or output: the exit code of every node), 1 on an error while recording (one line)."""
    error = init_ros(args, signal_handler_options=SignalHandlerOptions.NO)
    if error is not None:
        print(f"{NODE_NAME}: error: {error}", file=sys.stderr, flush=True)
        return 2
    signals = _StopSignals()
    node: RecorderNode | None = None
    status = 0
    try:
        node = RecorderNode()
        warn_unmatched_params_files(node, args)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin_in_bounded_waits(executor, "single", Kick(), period=0.1, until=lambda: signals.stop)
        drain(executor, node.recorder.counts)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (CoopDynamicsError, FileNotFoundError) as exc:
        failed = node is not None and node.writer.failed is not None
        print(
            f"{NODE_NAME}: error: {exc}" + (f"; {recovery_hint(node.writer)}" if failed else ""),
            file=sys.stderr,
            flush=True,
        )
        status = 2 if node is None else 1
    finally:
        if node is not None:
            try:
                node.close()
            except CoopDynamicsError as exc:
                print(f"{NODE_NAME}: error: {exc}", file=sys.stderr, flush=True)
                status = 1
            node.destroy_node()
        rclpy.try_shutdown()
        signals.restore()
    return status


if __name__ == "__main__":
    sys.exit(main())
