"""Writing rosbag2-compatible MCAP bags: :class:`BagWriter` (no ROS import).

A bag is a folder ``<name>/`` holding ``metadata.yaml`` (rosbag2 metadata, version 9) and one
MCAP file ``<name>_0.mcap`` laid out as rosbag2 jazzy's MCAP storage plugin lays it out:

* header profile ``ros2``;
* one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the complete
  message definition (:func:`coop_dynamics.io.bag_schema.message_definition`);
* one channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles`` and
  ``topic_type_hash`` (:mod:`coop_dynamics.io.bag_schema`);
* messages with ``log_time`` = receive time (playback uses it) and ``publish_time`` = send
  time, in zstd-compressed chunks (chunk CRCs on) with message indexes;
* a ``rosbag2`` metadata record holding ``serialized_metadata`` (the bag metadata as YAML),
  and a summary with schemas, channels, statistics, chunk and metadata indexes.

Why ``mcap.writer.Writer`` and not ``rosbags.rosbag2.Writer(..., StoragePlugin.MCAP)``:
rosbags 0.11.9's MCAP writer (``rosbags/rosbag2/storage_mcap.py``) names the file
``<name>.mcap`` instead of ``<name>_0.mcap``, writes no ``topic_type_hash`` channel metadata,
sets ``publish_time`` = ``log_time``, has a fixed 1 MiB chunk size and no chunk CRCs, and
cannot flush a partial chunk (so nothing survives a SIGKILL of a short recording); its schema
text, unless passed in, is generated from its typestore with comments and blank lines stripped,
which is not what rosbag2 writes. The ``mcap`` writer does chunking, compression, CRCs, indexes, statistics, metadata
records and flushing well, so this module only adds the rosbag2 conventions on top of it.
Reading a bag folder back with ``rosbags.rosbag2.Reader`` is part of the tests; this package
reads bags with :mod:`coop_dynamics.io.bag_reader` and rebuilds interrupted ones with
:mod:`coop_dynamics.io.bag_recover`.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as _McapWriter

from coop_dynamics.errors import RecordingError
from coop_dynamics.io.bag_reader import intact_topic_counts
from coop_dynamics.io.bag_schema import message_definition, qos_profiles, qos_yaml, to_yaml
from coop_dynamics.io.bag_schema import type_hash as lookup_type_hash

__all__ = ["BagWriter", "DEFAULT_CHUNK_SIZE", "METADATA_VERSION"]

#: rosbag2 metadata version written to ``metadata.yaml`` and to the ``rosbag2`` metadata record
METADATA_VERSION = 9
#: ``mcap`` chunk size used by default, bytes (uncompressed)
DEFAULT_CHUNK_SIZE = 1024 * 1024
_COMPRESSIONS = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}


@dataclass
class _Topic:
    name: str
    msgtype: str
    channel_id: int
    qos: list[dict[str, Any]]
    type_hash: str
    count: int = 0


class BagWriter:
    """Write a rosbag2 bag folder (``metadata.yaml`` + ``<name>_0.mcap``).

    Thread-safe: :meth:`write`, :meth:`add_topic`, :meth:`flush` and :meth:`close` may be called
    from several threads. Use as a context manager, or call :meth:`close`; the file is complete
    (readable by rosbag2, rosbags and ``mcap``) only after closing. Between :meth:`flush` calls
    and closing, every complete chunk already on disk survives a crash (see
    :func:`~coop_dynamics.io.bag_recover.recover`).

    Args:
        path: the bag folder to create (must not exist; parents are created). The MCAP file is
            ``<path>/<folder name>_0.mcap``.
        compression: chunk compression, ``"zstd"`` (default) or ``"none"``.
        chunk_size: uncompressed chunk size in bytes at which a chunk is closed and written.
        custom_data: ``custom_data`` of the rosbag2 metadata (string to string).

    Raises:
        RecordingError: bad arguments, the folder exists, or it (or the file) cannot be created;
            the message names the path and the OS error.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: str = "zstd",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        if compression not in _COMPRESSIONS:
            raise RecordingError(self.path, f"compression must be one of {sorted(_COMPRESSIONS)}, not {compression!r}")
        if int(chunk_size) <= 0:
            raise RecordingError(self.path, f"chunk_size must be > 0, not {chunk_size!r}")
        if not self.path.name or self.path.name in (".", ".."):
            raise RecordingError(self.path, "a bag path must name a new folder")
        self.compression = compression
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._start: int | None = None
        self._end = 0
        self._count = 0
        self._closed = False
        self._failed: RecordingError | None = None

        if self.path.exists() or self.path.is_symlink():
            raise RecordingError(self.path, "exists already; a bag is never overwritten")
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            raise RecordingError.from_os_error(self.path, "cannot create the bag folder", exc) from None
        try:
            self._stream = open(self.mcap_path, "xb")
        except OSError as exc:
            try:
                self.path.rmdir()  # do not leave an empty bag folder behind
            except OSError:
                pass
            raise RecordingError.from_os_error(self.mcap_path, "cannot create the MCAP file", exc) from None
        try:
            self._mcap = _McapWriter(
                self._stream,
                chunk_size=int(chunk_size),
                compression=_COMPRESSIONS[compression],
                enable_crcs=True,
            )
            self._mcap.start(profile="ros2", library=f"coop_dynamics.io.bag_writer; {LIBRARY_IDENTIFIER}")
            self._stream.flush()
        except OSError as exc:
            self._fail(exc, "cannot write the MCAP header")

    # -- state ----------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran or a write failed."""
        return self._closed or self._failed is not None

    @property
    def failed(self) -> "RecordingError | None":
        """The error of the OS failure that closed the bag (disk full, ...), or None."""
        return self._failed

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return self._count

    @property
    def topic_counts(self) -> dict[str, int]:
        """Messages written so far, per topic (in the order topics were added)."""
        with self._lock:
            return {t.name: t.count for t in self._topics.values()}

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type of every added topic."""
        with self._lock:
            return {t.name: t.msgtype for t in self._topics.values()}

    def _check_open(self) -> None:
        if self._failed is not None:
            raise self._failed
        if self._closed:
            raise RecordingError(self.path, "the bag is closed")

    def _fail(self, exc: OSError, action: str) -> None:
        """Record an OS failure, close the file descriptor, and raise a RecordingError."""
        err = RecordingError.from_os_error(self.mcap_path, action, exc)
        self._failed = err
        try:
            self._stream.close()  # complete chunks already on disk stay recoverable
        except OSError:
            try:
                os.close(self._stream.fileno())
            except (OSError, ValueError):
                pass
        raise err from None

    # -- writing --------------------------------------------------------------------------
    def add_topic(
        self,
        topic: str,
        msgtype: str,
        qos: Any = None,
        *,
        type_hash: str | None = None,
        definition: tuple[str, str | bytes] | None = None,
    ) -> int:
        """Register a topic (an MCAP channel; its type's schema on first use).

        Args:
            topic: topic name, e.g. ``/arm1/joint_states``.
            msgtype: ``pkg/msg/Type``.
            qos: the publishers' offered QoS, see :func:`~coop_dynamics.io.bag_schema.qos_profiles`
                (``None``: ROS default).
            type_hash: ``RIHS01_...``; looked up with :func:`~coop_dynamics.io.bag_schema.type_hash`
                when omitted.
            definition: ``(encoding, text)`` of the schema;
                :func:`~coop_dynamics.io.bag_schema.message_definition` when omitted.

        Returns:
            The channel id. Adding the same topic with the same type again returns it again.

        Raises:
            RecordingError: the topic exists with another type, or the bag is closed.
        """
        with self._lock:
            self._check_open()
            if topic in self._topics:
                existing = self._topics[topic]
                if existing.msgtype != msgtype:
                    raise RecordingError(
                        self.path, f"topic {topic} was added as {existing.msgtype}, cannot add it as {msgtype}"
                    )
                return existing.channel_id
            profiles = qos_profiles(qos)
            thash = type_hash if type_hash is not None else lookup_type_hash(msgtype)
            try:
                if msgtype not in self._schemas:
                    encoding, text = definition if definition is not None else message_definition(msgtype)
                    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
                    self._schemas[msgtype] = self._mcap.register_schema(msgtype, encoding, data)
                channel_id = self._mcap.register_channel(
                    topic,
                    "cdr",
                    self._schemas[msgtype],
                    {"offered_qos_profiles": qos_yaml(profiles), "topic_type_hash": thash},
                )
            except OSError as exc:
                self._fail(exc, f"cannot write the channel of {topic}")
            self._topics[topic] = _Topic(topic, msgtype, channel_id, profiles, thash)
            return channel_id

    def write(
        self,
        topic: str,
        data: bytes | bytearray | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Append one CDR-serialised message.

        Args:
            topic: a topic added with :meth:`add_topic`.
            data: the CDR bytes (e.g. from a ``raw=True`` subscription or ``serialize_message``).
            log_time_ns: receive time, ns (rosbag2 ``recv_timestamp``; playback orders by it).
            publish_time_ns: send time, ns (rosbag2 ``send_timestamp``); ``log_time_ns`` if None.
            sequence: publisher sequence number (stored modulo 2**32).

        Raises:
            RecordingError: unknown topic, closed bag, or the OS refused the write (disk full,
                ...); after an OS failure the writer is closed and complete chunks already on
                disk can be read back with :func:`~coop_dynamics.io.bag_recover.recover`.
        """
        with self._lock:
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise RecordingError(self.path, f"topic {topic} was not added (call add_topic first)")
            log_time_ns = int(log_time_ns)
            try:
                self._mcap.add_message(
                    t.channel_id,
                    log_time=log_time_ns,
                    data=bytes(data),
                    publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
                    sequence=int(sequence) & 0xFFFFFFFF,
                )
            except OSError as exc:
                self._fail(exc, f"cannot write a message of {topic}")
            t.count += 1
            self._count += 1
            self._start = log_time_ns if self._start is None else min(self._start, log_time_ns)
            self._end = max(self._end, log_time_ns)

    def flush(self) -> None:
        """Close the chunk in progress (if it holds messages) and hand everything to the OS.

        After this returns, every message written so far survives a SIGKILL of the process
        (recover it with :func:`~coop_dynamics.io.bag_recover.recover`). Flushing often makes
        smaller chunks.
        """
        with self._lock:
            self._check_open()
            try:
                self._mcap.flush()
            except OSError as exc:
                self._fail(exc, "cannot write a chunk")

    def metadata(self) -> dict[str, Any]:
        """The rosbag2 bag metadata (the ``rosbag2_bagfile_information`` mapping) as of now."""
        with self._lock:
            start = self._start if self._start is not None else 0
            duration = self._end - start if self._start is not None else 0
            return _bag_metadata(
                file_name=self.mcap_path.name,
                start=start,
                duration=duration,
                topics=[(t.name, t.msgtype, t.qos, t.type_hash, t.count) for t in self._topics.values()],
                custom_data=self._custom_data,
            )

    def close(self) -> None:
        """Finish the MCAP file (metadata record, summary, footer) and write ``metadata.yaml``.

        Idempotent. After a failed write it does nothing (the failure was already raised).

        Raises:
            RecordingError: the summary or ``metadata.yaml`` cannot be written.
        """
        with self._lock:
            if self._closed or self._failed is not None:
                return
            meta = self.metadata()
            try:
                self._mcap.flush()
                self._mcap.add_metadata("rosbag2", {"serialized_metadata": to_yaml(meta)})
                self._mcap.finish()
                self._stream.flush()
                os.fsync(self._stream.fileno())
                self._stream.close()
            except OSError as exc:
                self._fail(exc, "cannot finish the MCAP file")
            self._closed = True
            target = self.path / "metadata.yaml"
            tmp = self.path / ".metadata.yaml.tmp"
            try:
                tmp.write_text(to_yaml({"rosbag2_bagfile_information": meta}), encoding="utf-8")
                os.replace(tmp, target)
            except OSError as exc:
                raise RecordingError.from_os_error(target, "cannot write metadata.yaml", exc) from None

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        # Close normally even when the body raised: what was recorded stays a complete bag.
        self.close()

    def __repr__(self) -> str:
        state = "failed" if self._failed else "closed" if self._closed else "open"
        return f"BagWriter({str(self.path)!r}, {state}, {self._count} messages)"


def _bag_metadata(
    *,
    file_name: str,
    start: int,
    duration: int,
    topics: Sequence[tuple[str, str, list[dict[str, Any]], str, int]],
    custom_data: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """rosbag2 ``BagMetadata`` (version 9) in the key order of rosbag2_storage's yaml encoder."""
    count = sum(t[4] for t in topics)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": name,
                    "type": msgtype,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": qos,
                    "type_description_hash": thash,
                },
                "message_count": n,
            }
            for name, msgtype, qos, thash, n in topics
        ],
        # chunk compression is inside the storage; rosbag2 then leaves these empty
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": int(start)},
                "duration": {"nanoseconds": int(duration)},
                "message_count": count,
            }
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": os.environ.get("ROS_DISTRO") or "jazzy",
    }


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
