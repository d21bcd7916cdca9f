"""rosbag2-compatible MCAP recording: write, read, inspect and recover bags (no ROS import).

A bag is a folder ``<name>/`` holding ``metadata.yaml`` (rosbag2 metadata, version 9) and one
MCAP file ``<name>_0.mcap`` laid out as rosbag2 jazzy's MCAP storage plugin lays it out:

* header profile ``ros2``;
* one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the *complete*
  message definition exactly as ``rosbag2_cpp::LocalMessageDefinitionSource`` builds it: the
  root ``.msg`` file verbatim, then for every nested type (depth first, dependencies of each
  definition in sorted order, each type once) ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"`` and
  that type's ``.msg`` text. The ``.msg`` files come from ``<prefix>/share/<pkg>/msg/`` of the
  prefixes in ``AMENT_PREFIX_PATH`` and of this interpreter's prefix (where the ROS wheels put
  them);
* one channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles`` (a YAML
  string of the publishers' QoS list, version-9 spelling: ``keep_last``, ``reliable``, ...)
  and ``topic_type_hash`` (the ``RIHS01_...`` hash from ``share/<pkg>/msg/<Type>.json``);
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
rosbags is still used where it helps: its typestore decodes CDR in :func:`read_messages` and is
the fallback for definitions and type hashes of types whose ``.msg``/``.json`` files are not
installed; reading a bag folder back with ``rosbags.rosbag2.Reader`` is part of the tests.

Recovery: a recording killed with SIGKILL leaves an MCAP file without summary or footer (and
no ``metadata.yaml``). :func:`recover` reads it record by record with ``mcap``'s
``StreamReader``, keeps every chunk that is complete and passes its CRC, stops at the first
truncated or corrupt record, and writes a new, complete bag.
"""
from __future__ import annotations

import errno as _errno
import json
import os
import re
import struct
import sys
import threading
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, NamedTuple, Sequence

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as _McapWriter

from coop_dynamics.errors import CoopDynamicsError

__all__ = [
    "BagWriter",
    "BagMessage",
    "DEFAULT_QOS",
    "RecordingError",
    "RecoveryResult",
    "bag_info",
    "decode_cdr",
    "message_definition",
    "qos_profiles",
    "read_bag",
    "read_messages",
    "recover",
    "type_hash",
]

#: rosbag2 metadata version written to ``metadata.yaml`` and to the ``rosbag2`` metadata record
METADATA_VERSION = 9
#: delimiter line between the definitions of a complete ``ros2msg`` definition
DEFINITION_DELIMITER = "=" * 80
#: ``mcap`` chunk size used by default, bytes (uncompressed)
DEFAULT_CHUNK_SIZE = 1024 * 1024
_COMPRESSIONS = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE


class RecordingError(CoopDynamicsError, OSError):
    """A bag cannot be created, written, read or recovered.

    Attributes:
        path: the bag folder or file concerned.
        errno: the OS error number when an OS call failed, else ``None``.
    """

    def __init__(self, path: str | os.PathLike[str], message: str, err: int | None = None) -> None:
        self.path = str(path)
        text = f"{self.path}: {message}"
        if err is not None:
            text += f" ({os.strerror(err)})"
        super().__init__(text)
        self.errno = err
        self.strerror = os.strerror(err) if err is not None else None
        self.filename = self.path

    def __str__(self) -> str:  # OSError's __str__ would print "[Errno ...]" forms
        return self.args[0]

    @classmethod
    def from_os_error(cls, path: str | os.PathLike[str], action: str, exc: OSError) -> "RecordingError":
        """Wrap an ``OSError`` of ``action`` (e.g. ``"cannot create the bag folder"``)."""
        if exc.errno is not None:
            return cls(path, action, exc.errno)
        return cls(path, f"{action} ({exc})")


# --------------------------------------------------------------------------------------------
# Message definitions and type hashes, as rosbag2 finds them
# --------------------------------------------------------------------------------------------

# rosbag2_cpp local_message_definition_source.cpp: field types of a .msg, #include of an .idl
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string".split()
)
_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_2 = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})$")
_TYPE_3 = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})/({_ROS_NAME})$")


class _DefinitionNotFound(Exception):
    pass


def share_prefixes() -> list[Path]:
    """Install prefixes searched for ``share/<pkg>/``: ``AMENT_PREFIX_PATH``, then ``sys.prefix``."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for p in (Path(sys.prefix), Path(sys.base_prefix)):
        if p not in prefixes:
            prefixes.append(p)
    return prefixes


def _split_type(msgtype: str) -> tuple[str, str, str]:
    """``pkg/Type`` or ``pkg/ns/Type`` -> (pkg, ns, Type); ValueError otherwise."""
    if m := _TYPE_2.match(msgtype):
        return m[1], "msg", m[2]
    if m := _TYPE_3.match(msgtype):
        return m[1], m[2], m[3]
    raise ValueError(f"invalid message type name {msgtype!r}")


def _interface_file(msgtype: str, ext: str, prefixes: tuple[Path, ...]) -> Path | None:
    pkg, ns, name = _split_type(msgtype)
    for prefix in prefixes:
        candidate = prefix / "share" / pkg / ns / f"{name}{ext}"
        if candidate.is_file():
            return candidate
    return None


def _full_text(root: str, fmt: str, prefixes: tuple[Path, ...]) -> str:
    """rosbag2's ``LocalMessageDefinitionSource::get_full_text`` for one format (msg or idl)."""
    seen: set[str] = set()
    cache: dict[str, tuple[str, list[str]]] = {}

    def load(type_name: str) -> tuple[str, list[str]]:
        if type_name not in cache:
            path = _interface_file(type_name, f".{fmt}", prefixes)
            if path is None:
                raise _DefinitionNotFound(type_name)
            text = path.read_text(encoding="utf-8")
            if fmt == "msg":
                pkg = _split_type(type_name)[0]
                deps = {
                    t if "/" in t else f"{pkg}/{t}"
                    for t in _MSG_FIELD_TYPE.findall(text)
                    if t not in _PRIMITIVES
                }
            else:
                deps = set(_IDL_INCLUDE.findall(text))
            cache[type_name] = (text, sorted(deps))
        return cache[type_name]

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"definition of {root} nests too deeply")
        text, deps = load(type_name)
        out = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                out.append(f"\n{DEFINITION_DELIMITER}\n{fmt.upper()}: {dep}\n")
                out.append(append(dep, depth - 1))
        return "".join(out)

    result = append(root, 50)
    if fmt == "idl":
        result = f"{DEFINITION_DELIMITER}\nIDL: {root}\n" + result
    return result


@lru_cache(maxsize=None)
def _message_definition(msgtype: str, prefixes: tuple[Path, ...]) -> tuple[str, str]:
    for fmt, encoding in (("msg", "ros2msg"), ("idl", "ros2idl")):
        try:
            return encoding, _full_text(msgtype, fmt, prefixes)
        except ValueError:  # type name not understood
            break
        except (_DefinitionNotFound, OSError, UnicodeDecodeError, RecursionError):
            continue
    try:  # not installed here: rosbags' copy of the jazzy interfaces (comments stripped)
        text, _ = _typestore().generate_msgdef(msgtype, ros_version=2)
        return "ros2msg", text
    except Exception:
        return "unknown", ""  # what rosbag2 writes when it finds no definition


def message_definition(msgtype: str) -> tuple[str, str]:
    """Complete message definition of ``msgtype`` as rosbag2 would store it.

    Args:
        msgtype: ``pkg/msg/Type``.

    Returns:
        ``(encoding, text)``: ``("ros2msg", root .msg + "\\n" + "="*80 + "\\nMSG: pkg/Type\\n" +
        nested .msg ...)``; ``("ros2idl", ...)`` when only ``.idl`` files are installed;
        rosbags' generated text when neither is installed but rosbags knows the type;
        ``("unknown", "")`` otherwise.
    """
    return _message_definition(msgtype, tuple(share_prefixes()))


@lru_cache(maxsize=None)
def _type_hash(msgtype: str, prefixes: tuple[Path, ...]) -> str:
    try:
        path = _interface_file(msgtype, ".json", prefixes)
    except ValueError:
        return ""
    if path is not None:
        try:
            pkg, ns, name = _split_type(msgtype)
            full = f"{pkg}/{ns}/{name}"
            for entry in json.loads(path.read_text(encoding="utf-8")).get("type_hashes", []):
                if entry.get("type_name") == full and str(entry.get("hash_string", "")).startswith("RIHS01_"):
                    return str(entry["hash_string"])
        except (OSError, ValueError, AttributeError):
            pass
    try:
        return str(_typestore().hash_rihs01(msgtype))
    except Exception:
        return ""


def type_hash(msgtype: str) -> str:
    """``RIHS01_<sha256>`` type hash of ``msgtype`` (``""`` when it cannot be found).

    Read from ``share/<pkg>/msg/<Type>.json`` (written by rosidl with the interface package);
    falls back to rosbags' computation from its jazzy typestore.
    """
    return _type_hash(msgtype, tuple(share_prefixes()))


@lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


# --------------------------------------------------------------------------------------------
# QoS profiles (rosbag2 metadata version 9 spelling)
# --------------------------------------------------------------------------------------------

_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic", 4: "unknown", 5: "best_available"}

#: what a ROS publisher created with the default profile offers (depth 10, reliable, volatile)
DEFAULT_QOS: dict[str, Any] = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": dict(_INFINITE),
    "lifespan": dict(_INFINITE),
    "liveliness": "automatic",
    "liveliness_lease_duration": dict(_INFINITE),
    "avoid_ros_namespace_conventions": False,
}


def _policy(value: Any, names: Mapping[int, str]) -> str:
    if isinstance(value, str):
        return value.lower()
    name = getattr(value, "name", None)  # rclpy / rosbags enums
    if isinstance(value, int) or hasattr(value, "value"):
        number = int(getattr(value, "value", value))
        if number in names:
            return names[number]
    return str(name).lower() if name else "unknown"


def _duration(value: Any) -> dict[str, int]:
    if isinstance(value, Mapping):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    if hasattr(value, "nanoseconds"):  # rclpy Duration (Infinite = 2**63 - 1 ns)
        ns = int(value.nanoseconds)
    elif hasattr(value, "sec") and hasattr(value, "nsec"):  # rosbags QosTime
        return {"sec": int(value.sec), "nsec": int(value.nsec)}
    else:
        ns = int(value)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _qos_dict(q: Any) -> dict[str, Any]:
    get = (lambda k, d=None: q.get(k, d)) if isinstance(q, Mapping) else (lambda k, d=None: getattr(q, k, d))
    out = dict(DEFAULT_QOS)
    out["history"] = _policy(get("history", out["history"]), _HISTORY)
    out["depth"] = int(get("depth", out["depth"]))
    out["reliability"] = _policy(get("reliability", out["reliability"]), _RELIABILITY)
    out["durability"] = _policy(get("durability", out["durability"]), _DURABILITY)
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        out[key] = _duration(get(key, out[key]))
    out["liveliness"] = _policy(get("liveliness", out["liveliness"]), _LIVELINESS)
    out["avoid_ros_namespace_conventions"] = bool(get("avoid_ros_namespace_conventions", False))
    return out


def qos_profiles(qos: Any) -> list[dict[str, Any]]:
    """Normalise offered QoS to rosbag2's version-9 list of dicts.

    Args:
        qos: ``None`` (one :data:`DEFAULT_QOS` profile), a YAML string as found in a bag, a
            mapping with rosbag2's keys, an object with rclpy ``QoSProfile`` / rosbags ``Qos``
            attributes, or a sequence of these (one entry per publisher).
    """
    if qos is None:
        return [dict(DEFAULT_QOS)]
    if isinstance(qos, str):
        loaded = yaml.safe_load(qos) if qos.strip() else []
        return [_qos_dict(q) for q in (loaded or [])]
    if isinstance(qos, Mapping) or hasattr(qos, "reliability") or not isinstance(qos, Sequence):
        return [_qos_dict(qos)]  # one profile (rosbags' Qos is a NamedTuple, hence the attribute test)
    return [_qos_dict(q) for q in qos]


def _yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True)


def _qos_yaml(profiles: list[dict[str, Any]]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (yaml-cpp's ``Dump`` has no final newline)."""
    return _yaml(profiles).rstrip("\n")


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------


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
    and closing, every complete chunk already on disk survives a crash (see :func:`recover`).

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
            self._mcap.start(profile="ros2", library=f"coop_dynamics.io.recording; {LIBRARY_IDENTIFIER}")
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
            qos: the publishers' offered QoS, see :func:`qos_profiles` (``None``: ROS default).
            type_hash: ``RIHS01_...``; looked up with :func:`type_hash` when omitted.
            definition: ``(encoding, text)`` of the schema; :func:`message_definition` when omitted.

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
            thash = type_hash if type_hash is not None else _type_hash(msgtype, tuple(share_prefixes()))
            try:
                if msgtype not in self._schemas:
                    encoding, text = definition if definition is not None else message_definition(msgtype)
                    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
                    self._schemas[msgtype] = self._mcap.register_schema(msgtype, encoding, data)
                channel_id = self._mcap.register_channel(
                    topic,
                    "cdr",
                    self._schemas[msgtype],
                    {"offered_qos_profiles": _qos_yaml(profiles), "topic_type_hash": thash},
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
                disk can be read back with :func:`recover`.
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
        (recover it with :func:`recover`). Flushing often makes smaller chunks.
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
                self._mcap.add_metadata("rosbag2", {"serialized_metadata": _yaml(meta)})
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
                tmp.write_text(_yaml({"rosbag2_bagfile_information": meta}), encoding="utf-8")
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


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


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
            info = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            files = [p / Path(f).name for f in info["relative_file_paths"]]
        except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
            raise RecordingError(meta, f"is not a rosbag2 metadata file ({exc})") from None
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


def _iter_raw(path: str | os.PathLike[str], topics: Iterable[str] | None) -> Iterator[tuple[Schema | None, Channel, Message]]:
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
        are those of the intact chunks, i.e. what :func:`recover` would keep, and
        ``stopped_at``/``stop_reason`` say where and why reading stopped.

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


def _file_info(file: Path, info: dict[str, Any]) -> None:
    """Add one MCAP file's summary (or, without one, a scan of its intact chunks) to ``info``."""
    topics: dict[str, dict[str, Any]] = info["topics"]

    def topic_entry(channel: Channel, schemas: Mapping[int, Schema]) -> dict[str, Any]:
        schema = schemas.get(channel.schema_id)
        return topics.setdefault(
            channel.topic,
            {
                "type": schema.name if schema else "",
                "message_count": 0,
                "type_hash": channel.metadata.get("topic_type_hash", ""),
                "offered_qos_profiles": qos_profiles(channel.metadata.get("offered_qos_profiles", "")),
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
    scan = _Scan(file)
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


# --------------------------------------------------------------------------------------------
# Recovery of an interrupted recording
# --------------------------------------------------------------------------------------------

_MAGIC = b"\x89MCAP0\r\n"


class _Scan:
    """Read an MCAP file front to back, yielding only what is complete and intact.

    Chunks are all-or-nothing: a chunk is used only when the whole record is in the file and
    its decompressed data matches its CRC. Reading stops at the first truncated or corrupt
    record, or at the DataEnd/Footer of a complete file. ``mcap``'s ``StreamReader`` does the
    parsing; this class only decides where to stop.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.stopped_at: int | None = None
        self.reason = "end of file"
        self.chunks = 0

    def _stop(self, f: Any, pos: int, size: int, what: str) -> None:
        """Classify the record at ``pos`` as truncated (runs past the end) or corrupt."""
        self.stopped_at = pos
        f.seek(pos)
        head = f.read(9)
        if len(head) < 9 or pos + 9 + struct.unpack("<Q", head[1:])[0] > size:
            self.reason = "truncated record"
        else:
            self.reason = f"corrupt record ({what})"

    def events(self) -> Iterator[tuple[str, Any]]:
        """Yield ``("chunk", Chunk)`` and ``("message", Message)`` for everything intact."""
        size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            if f.read(8) != _MAGIC:
                raise RecordingError(self.path, "is not an MCAP file (bad magic)")
            f.seek(0)
            records = StreamReader(f, emit_chunks=True, record_size_limit=max(size, 1)).records
            pos = 8
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    return
                except (McapError, struct.error, ValueError, UnicodeDecodeError, KeyError, MemoryError) as exc:
                    self._stop(f, pos, size, f"{type(exc).__name__}: {exc}")
                    return
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception as exc:  # decompression, CRC or framing failure: a torn chunk
                        self._stop(f, pos, size, f"chunk: {type(exc).__name__}: {exc}")
                        return
                    pos = f.tell()
                    self.chunks += 1
                    yield "chunk", record
                    for r in inner:
                        yield from self._record(r)
                    continue
                pos = f.tell()
                if isinstance(record, (DataEnd, Footer)):
                    self.reason = "complete file"
                    return
                yield from self._record(record)

    def _record(self, record: Any) -> Iterator[tuple[str, Any]]:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Message) and record.channel_id in self.channels:
            yield "message", record


@dataclass
class RecoveryResult:
    """What :func:`recover` kept.

    Attributes:
        path: the new bag folder.
        message_count: messages written to it.
        topic_counts: messages per topic.
        chunk_count: intact chunks read from the source.
        stopped_at: byte offset of the first record that was truncated or corrupt (None: none).
        reason: why reading stopped (``"truncated record"``, ``"complete file"``, ...).
    """

    path: Path
    message_count: int
    topic_counts: dict[str, int] = field(default_factory=dict)
    chunk_count: int = 0
    stopped_at: int | None = None
    reason: str = ""


def recover(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    *,
    compression: str = "zstd",
) -> RecoveryResult:
    """Rebuild a complete bag from an interrupted (e.g. SIGKILLed) recording.

    Every message of every complete, CRC-valid chunk is copied with its times, sequence, topic
    QoS metadata, type hash and schema; reading stops at the first truncated or corrupt record.
    (A topic that had no message at all is lost: ``mcap`` writes its channel record only into
    the first chunk holding a message, or into the summary.)

    Args:
        src: the damaged ``.mcap`` file, or a bag folder (its ``*.mcap`` files are read in order).
        dst: the new bag folder (must not exist).
        compression: chunk compression of the new bag.

    Returns:
        A :class:`RecoveryResult` with the counts.

    Raises:
        RecordingError: ``src`` missing or not MCAP, ``dst`` exists or cannot be created.
    """
    src_path = Path(src)
    if src_path.is_dir():
        files = sorted(src_path.glob("*.mcap"))
        if not files:
            raise RecordingError(src_path, "holds no .mcap file to recover")
    elif src_path.is_file():
        files = [src_path]
    else:
        raise RecordingError(src_path, "no such MCAP file or bag folder", _errno.ENOENT)
    dst_path = Path(dst)
    scans = [_Scan(f) for f in files]
    for scan in scans:  # fail on a non-MCAP source before creating dst
        try:
            with open(scan.path, "rb") as f:
                magic = f.read(8)
        except OSError as exc:
            raise RecordingError.from_os_error(scan.path, "cannot read", exc) from None
        if magic != _MAGIC:
            raise RecordingError(scan.path, "is not an MCAP file (bad magic)")
    result = RecoveryResult(path=dst_path, message_count=0)
    with BagWriter(dst_path, compression=compression) as out:
        for scan in scans:
            for kind, item in scan.events():
                if kind != "message":
                    continue
                channel = scan.channels[item.channel_id]
                _recover_channel(out, scan, channel)
                out.write(channel.topic, item.data, item.log_time, item.publish_time, item.sequence)
            for channel in scan.channels.values():  # topics with no surviving message
                _recover_channel(out, scan, channel)
            result.chunk_count += scan.chunks
            if scan.stopped_at is not None and result.stopped_at is None:
                result.stopped_at = scan.stopped_at
            result.reason = scan.reason
        result.topic_counts = out.topic_counts
        result.message_count = out.message_count
    return result


def _recover_channel(out: BagWriter, scan: _Scan, channel: Channel) -> None:
    if channel.topic in out._topics:  # noqa: SLF001 - same module
        return
    schema = scan.schemas.get(channel.schema_id)
    msgtype = schema.name if schema else ""
    definition = (schema.encoding, schema.data) if schema else ("", b"")
    out.add_topic(
        channel.topic,
        msgtype,
        qos=channel.metadata.get("offered_qos_profiles", ""),
        type_hash=channel.metadata.get("topic_type_hash", type_hash(msgtype) if msgtype else ""),
        definition=definition,
    )
