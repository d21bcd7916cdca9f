"""Reading rosbag2 MCAP bags: the one bag reader of the package (no ROS import).

:func:`read_bag` yields raw CDR, :func:`read_messages` decoded messages (rosbags' jazzy typestore,
types it lacks parsed from the bag's schema; :func:`decode_cdr` decodes one buffer) and
:func:`bag_info` summarises a bag (``coop-dynamics bag info``). Input is a bag folder (the files
listed in its ``metadata.yaml``, else its ``*.mcap``) or one ``.mcap`` file
(:func:`is_mcap_file`).

A recording killed with SIGKILL leaves an MCAP file without summary or footer (and no
``metadata.yaml``): :func:`read_bag` refuses it (recover it with
:func:`coop_dynamics.io.bag_recover.recover`), :func:`bag_info` counts what an
:class:`~coop_dynamics.io.mcap_scan.IntactScan` finds - the chunks that are complete and pass their
CRC, past any truncated or corrupt record it can resynchronise after.
"""

from __future__ import annotations

import errno as _errno
import os
import struct
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import CRCValidationError

from coop_dynamics.errors import ConfigError, RecordingError
from coop_dynamics.io.bag_schema import QosMetadataError, qos_profiles
from coop_dynamics.io.mcap_scan import MCAP_MAGIC, IntactScan
from coop_dynamics.model.safe_yaml import load_yaml_file

__all__ = [
    "BagMessage",
    "IntactScan",
    "MCAP_MAGIC",
    "bag_info",
    "channel_qos",
    "intact_topic_counts",
    "decode_cdr",
    "is_mcap_file",
    "read_bag",
    "read_messages",
]

#: largest ``metadata.yaml`` read, bytes
MAX_METADATA_BYTES = 8 << 20


def is_mcap_file(path: str | os.PathLike[str]) -> bool:
    """True for a file named ``*.mcap`` or one that starts with :data:`MCAP_MAGIC`."""
    p = Path(path)
    if p.suffix.lower() == ".mcap":
        return True
    try:
        with p.open("rb") as fh:
            return fh.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


class BagMessage(NamedTuple):
    """One message read back from a bag."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: Any  # CDR bytes (read_bag) or a decoded rosbags message object (read_messages)


def _mcap_files(path: str | os.PathLike[str]) -> list[Path]:
    """The MCAP files of a bag folder (from metadata.yaml when present) or the file itself."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise RecordingError(p, "no such bag folder or MCAP file", _errno.ENOENT)
    meta = p / "metadata.yaml"
    if meta.is_file():
        try:
            info = load_yaml_file(meta, max_bytes=MAX_METADATA_BYTES)["rosbag2_bagfile_information"]
            files = [p / Path(str(f)).name for f in info["relative_file_paths"]]
        except ConfigError as exc:
            raise RecordingError(meta, f"is not a rosbag2 metadata file ({str(exc).split(': <file>: ')[-1]})") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise RecordingError(
                meta,
                "is not a rosbag2 metadata file (rosbag2_bagfile_information."
                f"relative_file_paths is missing or malformed: {type(exc).__name__})",
            ) from None
        if not files:
            raise RecordingError(meta, "lists no MCAP file")
        missing = [f for f in files if not f.is_file()]
        if missing:
            raise RecordingError(missing[0], "is listed in metadata.yaml but missing", _errno.ENOENT)
        return files
    files = sorted(p.glob("*.mcap"))
    if not files:
        raise RecordingError(p, "holds neither metadata.yaml nor an .mcap file")
    return files


def _open_summary(f: Any, path: Path) -> Any:
    reader = make_reader(f, validate_crcs=True)
    try:
        summary = reader.get_summary()
    except (McapError, struct.error, ValueError, OSError, EOFError) as exc:
        raise RecordingError(
            path,
            "has no valid footer/summary: the recording was interrupted "
            f"({type(exc).__name__}); recover it with `coop-dynamics bag recover`",
        ) from None
    return reader, summary


def _iter_raw(
    path: str | os.PathLike[str], topics: Iterable[str] | None
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    wanted = set(topics) if topics is not None else None
    for file in _mcap_files(path):
        try:
            with open(file, "rb") as f:
                reader, _ = _open_summary(f, file)
                try:
                    for schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=True):
                        yield schema, channel, message
                except (McapError, CRCValidationError, struct.error, ValueError, EOFError) as exc:
                    raise RecordingError(file, f"is corrupt ({exc})") from None
        except OSError as exc:
            if isinstance(exc, RecordingError):
                raise
            raise RecordingError.from_os_error(file, "cannot read", exc) from None


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Iterate over ``(topic, msgtype, log_time_ns, cdr_bytes)`` in log-time order.

    Args:
        path: a bag folder or an ``.mcap`` file.
        topics: only these topics (all when None).

    Raises:
        RecordingError: missing, unreadable, incomplete (interrupted) or corrupt bag.
    """
    for schema, channel, message in _iter_raw(path, topics):
        yield BagMessage(channel.topic, schema.name if schema else "", message.log_time, message.data)


def _register_schema_types(store: Any, schema: Schema) -> None:
    if schema.name in store.fielddefs or schema.encoding != "ros2msg" or not schema.data:
        return
    from rosbags.typesys import get_types_from_msg

    types = get_types_from_msg(schema.data.decode("utf-8"), schema.name)
    store.register({k: v for k, v in types.items() if k not in store.fielddefs})


def decode_cdr(store: Any, data: bytes | memoryview, msgtype: str) -> Any:
    """Decode CDR bytes with a rosbags typestore, tolerating trailing bytes.

    rosbags' ``deserialize_cdr`` rejects a buffer longer than the message plus alignment;
    rclpy's ``serialize_message`` returns such buffers (uninitialised trailing bytes), while
    bytes received over DDS are exact. The decoded fields are the same either way.
    """
    raw = memoryview(data)
    if len(raw) < 4 or bytes(raw[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise ValueError("invalid or unsupported CDR encapsulation header")
    msgdef = store.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    message, _ = func(raw[4:], 0, msgdef.cls, store)
    return message


def read_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Like :func:`read_bag`, with each message decoded into a rosbags message object.

    Types come from rosbags' jazzy typestore; types it lacks are parsed from the bag's schema.
    Field access mirrors the ROS message (``msg.header.stamp.sec``, ``msg.position`` as a numpy
    array for numeric sequences).
    """
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    registered: set[int] = set()
    for schema, channel, message in _iter_raw(path, topics):
        if schema is None:
            raise RecordingError(path, f"topic {channel.topic} has no schema; cannot decode")
        if schema.id not in registered:
            try:
                _register_schema_types(store, schema)
            except Exception as exc:
                raise RecordingError(path, f"cannot parse the schema of {schema.name} ({exc})") from None
            registered.add(schema.id)
        try:
            decoded = decode_cdr(store, message.data, schema.name)
        except Exception as exc:
            raise RecordingError(
                path, f"cannot decode a {schema.name} message on {channel.topic} at {message.log_time} ({exc})"
            ) from None
        yield BagMessage(channel.topic, schema.name, message.log_time, decoded)


def bag_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Summary of a bag: topics, counts, start/end/duration.

    Returns:
        ``{"path", "files", "complete", "message_count", "start_ns", "end_ns", "duration_ns",
        "chunk_count", "compression", "profile", "library", "topics"}`` with ``topics`` a dict
        ``topic -> {"type", "message_count", "type_hash", "offered_qos_profiles"}`` (order of
        the file). For an interrupted recording (no summary) ``complete`` is False, the counts
        are those of the intact chunks, i.e. what :func:`~coop_dynamics.io.bag_recover.recover`
        would keep, and ``stopped_at``/``stop_reason`` say where and why reading stopped.

    Raises:
        RecordingError: missing, unreadable or not-MCAP input.
    """
    files = _mcap_files(path)
    info: dict[str, Any] = {
        "path": str(path),
        "files": [f.name for f in files],
        "complete": True,
        "message_count": 0,
        "start_ns": None,
        "end_ns": None,
        "duration_ns": 0,
        "chunk_count": 0,
        "compression": [],
        "profile": None,
        "library": None,
        "topics": {},
    }
    for file in files:
        try:
            _file_info(file, info)
        except OSError as exc:
            if isinstance(exc, RecordingError):
                raise
            raise RecordingError.from_os_error(file, "cannot read", exc) from None
    if info["start_ns"] is not None:
        info["duration_ns"] = info["end_ns"] - info["start_ns"]
    return info


def intact_topic_counts(file: str | os.PathLike[str]) -> dict[str, int]:
    """Messages per topic in the complete, CRC-valid chunks of one MCAP file: what is on disk
    and readable (what :func:`~coop_dynamics.io.bag_recover.recover` would keep). Topics whose
    channel record is intact but hold no intact message count 0; an unreadable file counts nothing.
    """
    counts: dict[str, int] = {}
    scan = IntactScan(Path(file))
    try:
        for kind, item in scan.events():
            if kind == "message":
                topic = scan.channels[item.channel_id].topic
                counts[topic] = counts.get(topic, 0) + 1
    except (OSError, RecordingError):
        pass
    for channel in scan.channels.values():
        counts.setdefault(channel.topic, 0)
    return counts


def channel_qos(file: str | os.PathLike[str], channel: Channel) -> list[dict[str, Any]]:
    """The offered QoS profiles of a channel's metadata.

    Raises:
        RecordingError: naming the file and topic, when the metadata is not rosbag2's QoS YAML.
    """
    try:
        return qos_profiles(channel.metadata.get("offered_qos_profiles", ""))
    except QosMetadataError as exc:
        raise RecordingError(file, f"topic {channel.topic}: the offered_qos_profiles metadata {exc}") from None


def _file_info(file: Path, info: dict[str, Any]) -> None:
    """Add one MCAP file's summary (or, without one, a scan of its intact chunks) to ``info``."""
    topics: dict[str, dict[str, Any]] = info["topics"]

    def topic_entry(channel: Channel, schemas: Mapping[int, Schema]) -> dict[str, Any]:
        if channel.topic in topics:
            return topics[channel.topic]
        schema = schemas.get(channel.schema_id)
        return topics.setdefault(
            channel.topic,
            {
                "type": schema.name if schema else "",
                "message_count": 0,
                "type_hash": channel.metadata.get("topic_type_hash", ""),
                "offered_qos_profiles": channel_qos(file, channel),
            },
        )

    def span(start: int, end: int) -> None:
        info["start_ns"] = start if info["start_ns"] is None else min(info["start_ns"], start)
        info["end_ns"] = end if info["end_ns"] is None else max(info["end_ns"], end)

    def compression(name: str) -> None:
        if name not in info["compression"]:
            info["compression"].append(name)

    with open(file, "rb") as f:
        try:
            reader = make_reader(f)
            header = reader.get_header()
        except (McapError, struct.error, ValueError, EOFError) as exc:
            raise RecordingError(file, f"is not an MCAP file ({exc})") from None
        info["profile"], info["library"] = header.profile, header.library
        try:
            summary = reader.get_summary()
        except (McapError, struct.error, ValueError, EOFError):
            summary = None
    if summary is not None and summary.statistics is not None:
        stats = summary.statistics
        for cid, channel in summary.channels.items():
            topic_entry(channel, summary.schemas)["message_count"] += stats.channel_message_counts.get(cid, 0)
        info["message_count"] += stats.message_count
        info["chunk_count"] += stats.chunk_count
        if stats.message_count:
            span(stats.message_start_time, stats.message_end_time)
        for ci in summary.chunk_indexes:
            compression(ci.compression)
        return
    info["complete"] = False
    scan = IntactScan(file)
    for kind, item in scan.events():
        if kind == "chunk":
            info["chunk_count"] += 1
            compression(item.compression)
        elif kind == "message":
            topic_entry(scan.channels[item.channel_id], scan.schemas)["message_count"] += 1
            info["message_count"] += 1
            span(item.log_time, item.log_time)
    for channel in scan.channels.values():
        topic_entry(channel, scan.schemas)
    info["stopped_at"], info["stop_reason"] = scan.stopped_at, scan.reason
