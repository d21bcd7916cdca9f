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
:mod:`coop_dynamics.io.bag_writer`; :class:`BagRecorder` / :func:`record_to_bag` attach it to any
node (the one-process demo records that way).
"""
from __future__ import annotations

import signal
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.io.bag_reader import intact_topic_counts
from coop_dynamics.io.bag_writer import BagWriter
from coop_dynamics.io.recorder_settings import RECORDER_PARAMETERS
from coop_dynamics.io.recorder_topics import (ARM_TOPICS, KNOWN_MESSAGE_PACKAGES, SYSTEM_TOPICS,  # noqa: F401
                                              UnknownMessageTypeError, in_namespace, is_hidden, message_class,
                                              system_topics)
from coop_dynamics.nodes._startup import init_ros, warn_unmatched_params_files, set_up_or_destroy
from coop_dynamics.nodes.descriptors import descriptor

NODE_NAME = "recorder_node"

class RecorderParameterError(CoopDynamicsError):
    """A recorder parameter has the wrong type or value (the message names it)."""



class BagRecorder:
    """Record topics of a node's ROS graph into a :class:`BagWriter` (``ros2 bag record``-like).

    A topic is subscribed as soon as a publisher of it is discovered (a timer polls the graph
    every ``discovery_period`` seconds on the steady clock): its type is taken from the graph,
    the request QoS is adapted to the publishers' offers as rosbag2 does (reliable unless some
    publisher is best-effort; transient-local when every publisher is, so latched topics such
    as ``/object/reference`` deliver what they published before), and its MCAP channel is
    registered then with the publishers' offered QoS. Subscribing only once the publisher is
    known also means the new reader matches it at once, so nothing a reliable publisher sends
    after its ``get_subscription_count()`` reaches 1 is missed. Messages are received as CDR
    bytes (``raw=True``) and written undecoded: ``log_time`` = the node clock on receipt,
    ``publish_time`` = the DDS source timestamp. A second timer flushes the bag every
    ``flush_interval`` seconds, so a SIGKILL loses at most that much (see ``bag_recover.recover``).

    Args:
        node: the node that owns subscriptions and timers (spin it as usual).
        writer: an open bag.
        topics: ``{topic: expected type or None}`` to record.
        record_all: also record every other (non-hidden) topic that appears.
        qos_depth: history depth of the subscriptions.
        discovery_period: seconds between graph polls (> 0).
        flush_interval: seconds between forced flushes (0: only full chunks are written).
        batch: at most this many queued messages of one topic are taken per executor wake-up.
    """

    def __init__(
        self,
        node: Node,
        writer: BagWriter,
        topics: Mapping[str, str | None] | None = None,
        *,
        record_all: bool = False,
        qos_depth: int = 1000,
        discovery_period: float = 0.1,
        flush_interval: float = 1.0,
        batch: int = 256,
        message_info: bool = True,
    ) -> None:
        self.node = node
        self.batch = max(1, int(batch))
        # the middleware's reception and source stamps come with a callback's MessageInfo;
        # message_info=False takes one-argument callbacks instead (log and publish time = the
        # node clock on taking): rclpy 7.1.6's EventsExecutor fails on MessageInfo callbacks
        # (SystemError "null argument to internal routine")
        self.message_info = bool(message_info)
        self.writer = writer
        self.record_all = bool(record_all)
        self.qos_depth = int(qos_depth)
        self.counts: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self._wanted: dict[str, str | None] = dict(topics or {})
        self._subs: dict[str, Any] = {}
        self._skipped: set[str] = set()
        steady = Clock(clock_type=ClockType.STEADY_TIME)  # timers run even under sim time
        self._timers = [node.create_timer(max(float(discovery_period), 0.01), self.discover, clock=steady)]
        if flush_interval > 0:
            self._timers.append(node.create_timer(float(flush_interval), self.flush, clock=steady))
        self.discover()

    @property
    def waiting(self) -> list[str]:
        """Wanted topics that have no publisher yet."""
        return [t for t in self._wanted if t not in self._subs and t not in self._skipped]

    def _request_qos(self, offers: list[Any]) -> QoSProfile:
        """rosbag2's ``adapt_request_to_offers``: every offer must allow what is requested."""
        reliable = all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
        transient = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.qos_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
        )

    def discover(self) -> list[str]:
        """Subscribe to every wanted (or, with ``record_all``, any new) topic that now has a
        publisher. Returns the topics subscribed in this pass."""
        if self.writer.closed or (not self.record_all and not self.waiting):
            return []
        added = []
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped or not types:
                continue
            if topic not in self._wanted and not (self.record_all and not is_hidden(topic)):
                continue
            expected = self._wanted.get(topic)
            offers = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
            if not offers:
                continue  # only subscribers so far
            msgtype = expected if expected in types else types[0]
            if expected and msgtype != expected:
                self.node.get_logger().warning(f"{topic} has type {msgtype}, not {expected}; recording it as {msgtype}")
            try:
                cls = message_class(msgtype)
            except UnknownMessageTypeError as exc:
                self.node.get_logger().warning(f"not recording {topic}: {exc}")
                self._skipped.add(topic)
                continue
            except (ImportError, AttributeError, ValueError):
                self.node.get_logger().warning(f"not recording {topic}: message type {msgtype} is not installed")
                self._skipped.add(topic)
                continue
            self.writer.add_topic(topic, msgtype, qos=offers)
            self.types[topic] = msgtype
            self.counts[topic] = 0
            qos = self._request_qos(offers)
            self._subs[topic] = self.node.create_subscription(cls, topic, self._callback_for(topic), qos, raw=True)
            added.append(topic)
            self.node.get_logger().info(
                f"recording {topic} ({msgtype}, {qos.reliability.name.lower()}, {qos.durability.name.lower()})"
            )
        return added

    def _callback_for(self, topic: str) -> Callable[[bytes, Mapping[str, Any]], None]:
        write = self.writer.write
        clock = self.node.get_clock()
        counts = self.counts
        batch = self.batch

        def record(data: bytes, info: Mapping[str, Any], sim_time: bool) -> None:
            # receive time on the node clock: the middleware's reception stamp is that reading
            # (system time) unless sim time is active, where the clock is read on taking
            now = (None if sim_time else info.get("received_timestamp")) or (
                clock.now().nanoseconds if sim_time else time.time_ns())  # (the node clock is system time then)
            write(topic, data, now, info.get("source_timestamp") or now, info.get("publication_sequence_number") or 0)
            counts[topic] += 1

        def callback(data: bytes, info: Mapping[str, Any]) -> None:
            sim_time = clock.ros_time_is_active
            record(data, info, sim_time)
            # One executor wake-up per message costs far more than the write (rclpy 7.1.6
            # rebuilds its wait set each time): take what else is queued on this subscription,
            # up to `batch` messages so that the other topics and the timers keep their turn.
            sub = self._subs.get(topic)
            if sub is None or batch <= 1:
                return
            for _ in range(batch - 1):
                try:
                    with sub.handle:
                        taken = sub.handle.take_message(sub.msg_type, True)
                except Exception:  # destroyed meanwhile, or an rclpy without this handle API
                    return
                if taken is None:
                    return
                record(taken[0], taken[1], sim_time)

        if not self.message_info:
            return lambda data: callback(data, _NO_INFO)
        return callback

    def flush(self) -> None:
        """Write the chunk in progress (timer callback)."""
        if not self.writer.closed:
            self.writer.flush()

    def close(self) -> dict[str, int]:
        """Stop the timers and subscriptions, close the bag, return the per-topic counts."""
        for timer in self._timers:
            self.node.destroy_timer(timer)
        self._timers.clear()
        for sub in self._subs.values():
            self.node.destroy_subscription(sub)
        self._subs.clear()
        self.writer.close()
        return final_counts(self.writer, self.counts)


_NO_INFO: Mapping[str, Any] = {}


def final_counts(writer: BagWriter, counts: Mapping[str, int]) -> dict[str, int]:
    """The per-topic counts to report when the bag is closed: what is on disk.

    ``counts`` are the messages handed to the writer; after a failed write (disk full, ...) the
    ones still in the chunk in progress never reached the disk, so the counts are then read back
    from the file's intact chunks (:func:`~coop_dynamics.io.bag_reader.intact_topic_counts`).
    """
    if writer.failed is None:
        return dict(counts)
    on_disk = intact_topic_counts(writer.mcap_path)
    return {topic: on_disk.get(topic, 0) for topic in counts}


def record_to_bag(
    node: Node,
    writer: BagWriter,
    topics: Mapping[str, str | None] | Iterable[str],
    **options: Any,
) -> BagRecorder:
    """Record ``topics`` into ``writer`` from ``node``: subscriptions and timers live on that node.

    Args:
        node: any node; spin it (or its executor) as usual.
        writer: an open :class:`BagWriter`.
        topics: ``{topic: "pkg/msg/Type"}`` (or type None), or just topic names; each is
            subscribed once a publisher of it is discovered, with the publisher's type.
        **options: ``record_all``, ``qos_depth``, ``discovery_period``, ``flush_interval``,
            ``batch``, ``message_info`` of :class:`BagRecorder`.

    Returns:
        The :class:`BagRecorder`; call its ``close()`` at the end (it closes the bag and
        returns the per-topic counts).
    """
    if not isinstance(topics, Mapping):
        topics = {t: None for t in topics}
    return BagRecorder(node, writer, topics, **options)


class RecorderNode(Node):
    """``recorder_node``: reads its parameters, opens the bag, records with a :class:`BagRecorder`.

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
            self, self.writer, topics, record_all=record_all, qos_depth=qos_depth,
            discovery_period=discovery_period, flush_interval=flush_interval,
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
        try:
            value = self.declare_parameter(name, default, descriptor(description, read_only=True,
                                                                     range=value_range)).value
        except Exception as exc:  # rclpy's InvalidParameterTypeException and friends
            raise RecorderParameterError(f"parameter {name}: {exc}") from None
        if value_range is not None and not value_range.contains(value):
            raise RecorderParameterError(f"parameter {name}: {value!r} is out of range ({value_range.text()})")
        return value

    def _topics_parameter(self, config: str) -> dict[str, str | None]:
        try:
            names = list(self.get_parameter("topics").value or [])
        except Exception:  # declared without a value: the system's topics
            names = []
        if not names:
            return dict(self._system_topics(config, self.get_namespace()))
        return {in_namespace(t, self.get_namespace() if not t.startswith("/") else ""):  # relative: in the namespace
                SYSTEM_TOPICS.get(t) or ARM_TOPICS.get(t.rsplit("/", 1)[-1]) for t in names}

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
        what = ("stopped after the failed write; on disk in" if self.writer.failed is not None else "closed")
        self.get_logger().info(f"{what} {self.writer.path}: {sum(counts.values())} messages ({lines})")
        return counts


def recovery_hint(writer: BagWriter) -> str:
    """How to get back what a failed bag holds on disk."""
    return (f"every complete chunk on disk is readable: coop-dynamics bag recover {writer.mcap_path} "
            f"<new bag folder>")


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


def drain(executor: Any, counts: Mapping[str, int], expected: Mapping[str, int] | None = None,
          quiet_s: float = 0.1, limit_s: float = 2.0, ok: Callable[[], bool] = rclpy.ok) -> None:
    """Take what is still in flight before a bag is closed.

    Spins ``executor`` until ``counts`` (the recorder's per-topic message counts, updated by its
    callbacks) holds ``expected`` (topic -> at least that many; e.g. every state a plant
    published), then until no message arrived for ``quiet_s`` s. Both waits are in wall time,
    not in executor turns: one ``spin_once`` runs one ready callback, and other callbacks (a
    timer, another node's subscriptions in the same executor) can take many turns before the
    recorder's (the demo's bag once lost the final state that way). Bounded by ``limit_s`` and
    by ``ok()`` (the ROS context): then the bag is closed with what arrived.
    """
    end = time.monotonic() + limit_s
    wanted = dict(expected or {})
    while ok() and time.monotonic() < end and any(counts.get(t, 0) < n for t, n in wanted.items()):
        executor.spin_once(timeout_sec=0.02)
    total, last_change = sum(counts.values()), time.monotonic()
    while ok() and time.monotonic() < end and time.monotonic() - last_change < quiet_s:
        executor.spin_once(timeout_sec=0.02)
        now_total = sum(counts.values())
        if now_total != total:
            total, last_change = now_total, time.monotonic()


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
        while not signals.stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        drain(executor, node.recorder.counts)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (CoopDynamicsError, FileNotFoundError) as exc:
        failed = node is not None and node.writer.failed is not None
        print(f"{NODE_NAME}: error: {exc}" + (f"; {recovery_hint(node.writer)}" if failed else ""),
              file=sys.stderr, flush=True)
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
