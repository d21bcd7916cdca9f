"""``bag recover`` resynchronises past corrupt records (issue 25): it stopped at the first one and kept 3 and
0 of 10,556 messages that ``bag info`` and ``plot`` could still read. Every corruption here keeps every
message of every chunk it did not touch: a byte flipped inside a chunk, the first chunk (with the schemas
and channels) destroyed, a zeroed range over two chunks, bytes inserted between chunks (the summary's
offsets then point wrong), each in a complete file and in an interrupted one (no summary)."""

from __future__ import annotations

from pathlib import Path

import pytest
from bag_fixtures import chunk_message_counts, write_sample_bag
from mcap.reader import make_reader

from coop_dynamics.io import bag_reader, bag_recover  # noqa: E402


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """(bytes of a complete file, [(start, end, messages) per chunk], total messages)."""
    path = tmp_path_factory.mktemp("src") / "src"
    written = write_sample_bag(path, n=1200, chunk_size=3000)
    mcap_file = path / "src_0.mcap"
    ends = chunk_message_counts(mcap_file)
    data = mcap_file.read_bytes()
    with open(mcap_file, "rb") as f:
        starts = [ci.chunk_start_offset for ci in make_reader(f).get_summary().chunk_indexes]
    chunks = [(s, e, n) for s, (e, n) in zip(starts, ends)]
    assert len(chunks) > 15 and sum(n for *_, n in chunks) == len(written)
    return data, chunks, len(written)


def _recover(tmp_path: Path, data: bytes, name: str):
    src = tmp_path / f"{name}.mcap"
    src.write_bytes(data)
    result = bag_recover.recover(src, tmp_path / f"{name}_rec")
    info = bag_reader.bag_info(result.path)
    assert info["complete"] and info["message_count"] == result.message_count  # a complete bag again
    return result


def _flip(data: bytes, at: int) -> bytes:
    out = bytearray(data)
    out[at] ^= 0xFF
    return bytes(out)


@pytest.mark.parametrize("complete", [True, False], ids=["complete", "interrupted"])
def test_a_flipped_byte_costs_one_chunk(tmp_path, bag, complete):
    data, chunks, total = bag
    s, e, n = chunks[4]
    broken = _flip(data, (s + e) // 2)  # inside its compressed records: the CRC fails
    cut = len(broken) if complete else chunks[-3][1]
    result = _recover(tmp_path, broken[:cut], "flip")
    kept = sum(k for _, end, k in chunks if end <= cut) - n
    assert result.message_count == kept, (result.message_count, kept, result.reason)
    assert result.stopped_at == s and result.reason.startswith("corrupt record") and "skipped" in result.reason


@pytest.mark.parametrize("complete", [True, False], ids=["complete", "interrupted"])
def test_the_first_chunk_destroyed(tmp_path, bag, complete):
    """Its schemas and channels go with it: a complete file's summary has them; an interrupted one has
    them nowhere else (mcap writes each once), so its messages are counted, not kept."""
    data, chunks, total = bag
    s, e, n = chunks[0]
    broken = data[:s] + bytes(e - s) + data[e:]  # zeroed
    result = _recover(tmp_path, broken if complete else broken[: chunks[-2][1]], "first")
    if complete:
        assert result.message_count == total - n, result.reason
        assert set(result.topic_counts) == {"/arm1/joint_states", "/arm1/effort_commands", "/object/internal_wrench"}
    else:
        assert result.message_count == 0 and "channel records lost" in result.reason, result.reason


def test_a_zeroed_range_over_two_chunks(tmp_path, bag):
    data, chunks, total = bag
    a, b = chunks[6][0] + 40, chunks[7][0] + 40
    broken = data[:a] + bytes(b - a) + data[b:]
    result = _recover(tmp_path, broken, "zeroed")
    assert result.message_count == total - chunks[6][2] - chunks[7][2], result.reason


@pytest.mark.parametrize("complete", [True, False], ids=["complete", "interrupted"])
def test_bytes_inserted_between_chunks(tmp_path, bag, complete):
    """The summary's chunk offsets after the insertion point wrong: the byte scan finds the chunks."""
    data, chunks, total = bag
    at = chunks[5][0]
    broken = data[:at] + b"\x06" + bytes(range(256)) * 3 + data[at:]
    result = _recover(tmp_path, broken if complete else broken[: chunks[-2][1] + 769], "inserted")
    kept = total if complete else sum(n for _, e, n in chunks[:-1])
    assert result.message_count == kept, result.reason
    assert result.stopped_at == at


#: where a Chunk record's data length (u64) sits: opcode, record length, start and end time, uncompressed
#: size, uncompressed CRC, compression string ("zstd", length-prefixed)
CHUNK_DATA_LENGTH = 1 + 8 + 8 + 8 + 8 + 4 + 4 + 4


@pytest.mark.parametrize("complete", [True, False], ids=["complete", "interrupted"])
@pytest.mark.parametrize("byte", [3, 7], ids=["past-the-end", "past-2**63"])
def test_a_chunk_whose_data_length_is_flipped_costs_one_chunk(tmp_path, bag, byte, complete):
    """A flipped byte in a chunk's data length, its record length intact (test_fuzz_round3's "436 of 570
    kept": chunk 15's, so 1 + 15 * 29 messages kept). mcap's StreamReader read that length from the file, past
    the record's end to the end of the file; zstd decompressed the chunk's frame and ignored what followed
    it, the CRC passed, and every later chunk was lost. A flipped top byte raised OverflowError out of
    recover. Now the record's own bytes are parsed, and a field that runs past them makes it corrupt."""
    data, chunks, total = bag
    s, e, n = chunks[8]
    broken = _flip(data, s + CHUNK_DATA_LENGTH + byte)
    cut = len(broken) if complete else chunks[-3][1]
    result = _recover(tmp_path, broken[:cut], "length")
    kept = sum(k for _, end, k in chunks if end <= cut) - n
    assert result.message_count == kept, (result.message_count, kept, result.reason)
    assert result.stopped_at == s and "runs past the record's length" in result.reason, result.reason


@pytest.mark.parametrize("complete", [True, False], ids=["complete", "interrupted"])
@pytest.mark.parametrize("opcode", [0x07, 0x00, 0x80, 0x0F], ids=["MessageIndex", "reserved", "private", "DataEnd"])
def test_a_record_that_hides_the_next_chunk(tmp_path, bag, opcode, complete):
    """After a zeroed range the stream reads on out of step, and what it reads as a record header may span
    an intact chunk (skipped: an unknown opcode, or padding after a known record's fields) or end the file
    early (a DataEnd): test_fuzz_round3's property, run on many layouts, lost one or two untouched chunks so
    (e.g. 571 of 599 kept: 131 bytes zeroed in the message indexes after chunk 7 hid chunk 8). Here the
    header of the first message index after chunk 8 is rewritten: a length reaching into chunk 9 (its own
    opcode, or an unknown one), or a DataEnd record."""
    data, chunks, total = bag
    _, e, _ = chunks[8]
    s9, e9, _ = chunks[9]
    if opcode == 0x0F:
        header = bytes([opcode]) + (4).to_bytes(8, "little") + bytes(4)  # DataEnd: its data section CRC
    else:
        header = bytes([opcode]) + ((s9 + e9) // 2 - (e + 9)).to_bytes(8, "little")
    broken = data[:e] + header + data[e + len(header) :]
    cut = len(broken) if complete else chunks[-3][1]
    result = _recover(tmp_path, broken[:cut], "hidden")
    kept = sum(k for _, end, k in chunks if end <= cut)
    assert result.message_count == kept, (result.message_count, kept, result.reason)
    assert result.stopped_at == e and f"hides a chunk at byte {s9}" in result.reason, result.reason


def test_bag_info_counts_what_recover_keeps(tmp_path, bag):
    data, chunks, total = bag
    broken = _flip(data, (chunks[9][0] + chunks[9][1]) // 2)[: chunks[-2][1]]  # interrupted: no summary
    src = tmp_path / "x" / "x_0.mcap"
    src.parent.mkdir()
    src.write_bytes(broken)
    info = bag_reader.bag_info(src.parent)
    assert not info["complete"] and info["message_count"] == sum(n for _, e, n in chunks[:-1]) - chunks[9][2]
    assert bag_recover.recover(src, tmp_path / "x_rec").message_count == info["message_count"]
