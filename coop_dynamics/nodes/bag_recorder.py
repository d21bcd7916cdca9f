"""Recording a node's ROS graph into a bag (``ros2 bag record``-like), on any node: the recorder_node's and the
one-process demo's recording. The bag itself is :mod:`coop_dynamics.io.bag_writer`; the topic names and the
message-type allow-list :mod:`coop_dynamics.io.recorder_topics`.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Iterable, Mapping

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from coop_dynamics.io.bag_writer import BagWriter, final_counts
from coop_dynamics.io.recorder_topics import UnknownMessageTypeError, is_hidden, message_class
from coop_dynamics.nodes.rclpy_compat import take_queued_with_info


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
                clock.now().nanoseconds if sim_time else time.time_ns()
            )  # (the node clock is system time then)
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
                    ok, taken = take_queued_with_info(sub)
                except Exception:  # noqa: BLE001 - destroyed meanwhile
                    return
                if not ok or taken is None:  # (an rclpy without this handle API: one message per wake-up)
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


def drain(
    executor: Any,
    counts: Mapping[str, int],
    expected: Mapping[str, int] | None = None,
    quiet_s: float = 0.1,
    limit_s: float = 2.0,
    ok: Callable[[], bool] = rclpy.ok,
) -> None:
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
