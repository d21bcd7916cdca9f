"""What of an MCAP file is intact: every complete, CRC-valid chunk, resynchronising past corrupt records (no ROS).

:class:`IntactScan` reads the file front to back, record by record, each parsed by ``mcap``'s
``StreamReader`` from exactly the bytes its length spans (a field inside that runs past them makes the
record corrupt); a chunk is used only when the whole record is in the file and its records match their
CRC (``breakup_chunk``). At a truncated or corrupt record it does not stop (issue 25: ``bag recover``
kept 3 and 0 of 10,556 messages that ``bag info`` and ``plot`` could still read): it goes on at the next
chunk that is intact. Where to look: the chunk offsets of the file's summary, when its footer and summary
are intact (``mcap``'s seeking reader reads them), else every later offset holding a chunk opcode whose
header is consistent (lengths, compression), each then parsed and CRC-checked like any chunk. The
summary's schemas and channels stand in for records lost with a corrupt chunk. Only chunks carry a
CRC: any other record (or an unknown record type, which is skipped) in which a chunk may begin, or a
DataEnd or Footer after which one may, is taken as corrupt, so that bytes read out of step (after a
zeroed range, in the middle of records) never hide an intact chunk.
"""

from __future__ import annotations

import io
import mmap
import struct
from pathlib import Path
from typing import Any, Generator, Iterator

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from coop_dynamics.errors import RecordingError

__all__ = ["MCAP_MAGIC", "IntactScan"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: the Chunk record's opcode, and the compressions a chunk header may name
CHUNK_OPCODE = 0x06
COMPRESSIONS = (b"", b"zstd", b"lz4")
#: what a record may raise when its bytes are not what its header says
PARSE_ERRORS = (
    McapError,
    struct.error,
    ValueError,
    UnicodeDecodeError,
    KeyError,
    MemoryError,
    EOFError,
    OverflowError,  # a length field near 2**64 (a flipped high byte)
)
#: the record types ``StreamReader`` parses (others it skips)
KNOWN_OPCODES = frozenset(int(op) for op in Opcode)


class IntactScan:
    """Read an MCAP file front to back, yielding only what is complete and intact.

    Attributes:
        schemas, channels: by id, from the intact records (and the summary, if intact).
        stopped_at: byte offset of the first record that was truncated or corrupt (None: none).
        reason: why reading ended, after what it skipped (``"complete file"``, ``"end of file"``,
            ``"truncated record"``, ``"corrupt record (...) at byte N, skipped M bytes; then ..."``).
        skipped: ``(start, end)`` byte ranges skipped to resynchronise.
        chunks: intact chunks read; orphans: intact messages of a channel whose record was lost.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.stopped_at: int | None = None
        self.reason = "end of file"
        self.skipped: list[tuple[int, int]] = []
        self.chunks = 0
        self.orphans = 0
        self._notes: list[str] = []

    def _classify(self, data: Any, pos: int, size: int, what: str) -> str:
        """Why the record at ``pos`` could not be read: truncated (it runs past the end) or corrupt."""
        head = data[pos : pos + 9]
        if len(head) < 9 or pos + 9 + struct.unpack("<Q", head[1:])[0] > size:
            return "truncated record"
        return f"corrupt record ({what})"

    def events(self) -> Iterator[tuple[str, Any]]:
        """Yield ``("chunk", Chunk)`` and ``("message", Message)`` for everything intact."""
        size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise RecordingError(self.path, "is not an MCAP file (bad magic)")
            offsets = self._summary_chunk_offsets(f)
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
                pos: int | None = len(MCAP_MAGIC)
                while pos is not None:
                    bad = yield from self._stream(data, pos, size, offsets)
                    if bad is None:
                        break
                    bad_pos, what = bad
                    if self.stopped_at is None:
                        self.stopped_at = bad_pos
                    self.reason = self._classify(data, bad_pos, size, what)
                    pos = _next_chunk(data, bad_pos + 1, size, offsets)
                    if pos is not None:
                        self.skipped.append((bad_pos, pos))
                        self._notes.append(f"{self.reason} at byte {bad_pos}, skipped {pos - bad_pos} bytes")
        if self._notes:
            self.reason = "; ".join(self._notes) + f"; then {self.reason}"
        if self.orphans:
            self.reason += f"; {self.orphans} intact messages dropped: their channel records lost"

    def _stream(
        self, data: Any, pos: int, size: int, offsets: list[int] | None
    ) -> Generator[tuple[str, Any], None, tuple[int, str] | None]:
        """Records from ``pos`` on; returns None at the end of the file (or its DataEnd/Footer), or
        ``(offset, what)`` of the first record that is not intact.

        Each record is parsed from exactly the bytes its header's length spans: ``StreamReader`` reads a
        record's fields from the file itself, so a corrupt length field inside a record (a chunk's data
        length, a string's) read on into the records after it, and a chunk that swallowed the rest of the
        file still passed its CRC (zstd ignores what follows its frame) and took every later chunk with it.

        Only a chunk is checked (its CRC); any other record may be bytes that merely look like one (after a
        zeroed range the stream reads on out of step, in the middle of records). So a record that is not a
        chunk is taken as corrupt when a chunk may begin inside it, and a DataEnd or Footer when one may
        begin after it: skipped (an unknown record type) or stopped at, it would hide that chunk."""
        while True:
            head = data[pos : pos + 9]
            if len(head) < 9:  # (at the very end of a file without DataEnd too: truncated there)
                return pos, "record header cut short"
            (length,) = struct.unpack_from("<Q", head, 1)
            if length > size - pos - 9:
                return pos, f"record length {length} runs past the end of the file"
            end = pos + 9 + length
            record: Any = None
            if head[0] in KNOWN_OPCODES:  # (StreamReader skips the others)
                record_bytes = _RecordBytes(data[pos:end])
                try:
                    record = next(StreamReader(record_bytes, skip_magic=True, emit_chunks=True).records)
                except PARSE_ERRORS as exc:
                    return pos, f"{type(exc).__name__}: {exc}"
                if record_bytes.overrun:
                    return pos, f"{type(record).__name__}: a field runs past the record's length {length}"
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as exc:  # noqa: BLE001 - decompression, CRC or framing failure: a torn chunk
                    return pos, f"chunk: {type(exc).__name__}: {exc}"
                pos = end
                self.chunks += 1
                yield "chunk", record
                for r in inner:
                    yield from self._record(r)
                continue
            last = isinstance(record, (DataEnd, Footer))
            hidden = _next_chunk(data, pos + 1, size, offsets, stop=size if last else end)
            if hidden is not None:
                name = type(record).__name__ if record is not None else f"opcode {head[0]:#04x}"
                return pos, f"{name} of {length} bytes hides a chunk at byte {hidden}"
            pos = end
            if last:
                self.reason = "complete file"
                return None
            yield from self._record(record)

    def _record(self, record: Any) -> Iterator[tuple[str, Any]]:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Message):
            if record.channel_id in self.channels:
                yield "message", record
            else:
                self.orphans += 1

    def _summary_chunk_offsets(self, f: Any) -> list[int] | None:
        """The chunk offsets of an intact summary (its schemas and channels taken in), or None."""
        try:
            f.seek(0)
            summary = make_reader(f).get_summary()
        except PARSE_ERRORS:
            summary = None
        except Exception:  # noqa: BLE001 - a summary that does not parse is as good as none
            summary = None
        f.seek(len(MCAP_MAGIC))
        if summary is None:
            return None
        self.schemas.update(summary.schemas)
        self.channels.update(summary.channels)
        return sorted(ci.chunk_start_offset for ci in summary.chunk_indexes)


def _next_chunk(data: Any, start: int, size: int, offsets: list[int] | None, stop: int | None = None) -> int | None:
    """The first offset in ``[start, stop)`` (``stop``: the end of the file) where a chunk may begin: a
    plausible one of the summary's, else the first plausible one of a byte scan (the stream then checks its
    CRC)."""
    stop = size if stop is None else min(stop, size)
    if start >= stop:
        return None
    for o in offsets or ():  # (bytes inserted or cut shift them: then the scan)
        if start <= o < stop and _plausible_chunk(data, o, size):
            return o
    i = data.find(bytes([CHUNK_OPCODE]), start, stop)
    while i != -1:
        if _plausible_chunk(data, i, size):
            return i
        i = data.find(bytes([CHUNK_OPCODE]), i + 1, stop)
    return None


class _RecordBytes(io.BytesIO):
    """One record's bytes, remembering whether a field inside it asked for more than the record holds."""

    def __init__(self, data: bytes) -> None:
        super().__init__(data)
        self.size = len(data)
        self.overrun = False

    def read(self, n: int | None = -1, /) -> bytes:
        if n is not None and n >= 0 and self.tell() + n > self.size:
            self.overrun = True
            n = max(self.size - self.tell(), 0)
        return super().read(n)


def _plausible_chunk(data: Any, i: int, size: int) -> bool:
    """Does a Chunk record's header start at ``i``: its lengths add up within the file, its compression known?"""
    head = 9 + 8 + 8 + 8 + 4 + 4  # opcode, length, start/end times, uncompressed size and CRC, compression length
    if i + head > size:
        return False
    (length,) = struct.unpack_from("<Q", data, i + 1)
    if i + 9 + length > size:
        return False
    (clen,) = struct.unpack_from("<I", data, i + head - 4)
    if clen > 8 or i + head + clen + 8 > size or bytes(data[i + head : i + head + clen]) not in COMPRESSIONS:
        return False
    (records_len,) = struct.unpack_from("<Q", data, i + head + clen)
    return head - 9 + clen + 8 + records_len == length
