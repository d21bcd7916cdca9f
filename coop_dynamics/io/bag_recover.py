"""Recovery of an interrupted rosbag2 MCAP recording (no ROS import).

A recording killed with SIGKILL leaves an MCAP file without summary or footer (and no
``metadata.yaml``). :func:`recover` reads it record by record with an
:class:`~coop_dynamics.io.mcap_scan.IntactScan` (``mcap``'s ``StreamReader``), keeps every chunk
that is complete and passes its CRC, resynchronises past a truncated or corrupt record (at the next
chunk the summary indexes, else the next offset where a chunk parses and passes its CRC), and writes
a new, complete bag with :class:`~coop_dynamics.io.bag_writer.BagWriter`.
"""

from __future__ import annotations

import errno as _errno
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel

from coop_dynamics.errors import RecordingError
from coop_dynamics.io.bag_reader import MCAP_MAGIC, IntactScan, channel_qos
from coop_dynamics.io.bag_schema import type_hash
from coop_dynamics.io.bag_writer import BagWriter

__all__ = ["RecoveryResult", "recover"]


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
    QoS metadata, type hash and schema; a truncated or corrupt record is skipped up to the next
    intact chunk (``stopped_at`` is the first such record, ``reason`` says what was skipped).
    (A topic that had no message at all is lost: ``mcap`` writes its channel record only into
    the first chunk holding a message, or into the summary.)

    Args:
        src: the damaged ``.mcap`` file, or a bag folder (its ``*.mcap`` files are read in order).
        dst: the new bag folder (must not exist).
        compression: chunk compression of the new bag.

    Returns:
        A :class:`RecoveryResult` with the counts.

    Raises:
        RecordingError: ``src`` missing or not MCAP, a channel's metadata malformed, ``dst`` exists
            or cannot be created or written; ``dst`` is then removed again (when it was created).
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
    scans = [IntactScan(f) for f in files]
    for scan in scans:  # fail on a non-MCAP source before creating dst
        try:
            with open(scan.path, "rb") as f:
                magic = f.read(len(MCAP_MAGIC))
        except OSError as exc:
            raise RecordingError.from_os_error(scan.path, "cannot read", exc) from None
        if magic != MCAP_MAGIC:
            raise RecordingError(scan.path, "is not an MCAP file (bad magic)")
    result = RecoveryResult(path=dst_path, message_count=0)
    added: set[str] = set()  # topics given a channel in the new bag
    out = BagWriter(dst_path, compression=compression)
    try:
        for scan in scans:
            for kind, item in scan.events():
                if kind != "message":
                    continue
                channel = scan.channels[item.channel_id]
                _recover_channel(out, scan, channel, added)
                out.write(channel.topic, item.data, item.log_time, item.publish_time, item.sequence)
            for channel in scan.channels.values():  # topics with no surviving message
                _recover_channel(out, scan, channel, added)
            result.chunk_count += scan.chunks
            if scan.stopped_at is not None and result.stopped_at is None:
                result.stopped_at = scan.stopped_at
            result.reason = scan.reason
        out.close()
    except BaseException:
        # never leave a bag that looks complete but holds only part of what could be read
        _discard(out, dst_path)
        raise
    result.topic_counts = out.topic_counts
    result.message_count = out.message_count
    return result


def _discard(out: BagWriter, dst: Path) -> None:
    """Close and delete the bag folder :func:`recover` created (BagWriter never reuses a folder)."""
    try:
        out.close()
    except RecordingError:
        pass
    shutil.rmtree(dst, ignore_errors=True)


def _recover_channel(out: BagWriter, scan: IntactScan, channel: Channel, added: set[str]) -> None:
    if channel.topic in added:
        return
    schema = scan.schemas.get(channel.schema_id)
    msgtype = schema.name if schema else ""
    definition = (schema.encoding, schema.data) if schema else ("", b"")
    out.add_topic(
        channel.topic,
        msgtype,
        qos=channel_qos(scan.path, channel),
        type_hash=channel.metadata.get("topic_type_hash", type_hash(msgtype) if msgtype else ""),
        definition=definition,
    )
    added.add(channel.topic)
