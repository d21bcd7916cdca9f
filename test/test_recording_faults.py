"""Tests of the bag modules of coop_dynamics.io when things go wrong: recovery of a truncated, corrupt or
SIGKILLed bag (bag_recover), write and read errors (disk full, unwritable paths), the CLI's info and recover.

ROS-free except for rclpy's ``serialize_message``, which makes the real CDR that a ``raw=True``
subscription would hand over (its buffers carry junk trailing bytes, so messages are compared
decoded, never as bytes).
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import rclpy  # noqa: E402,F401  (a missing ROS wheel fails here, never skips)
from bag_fixtures import (  # noqa: E402
    JS,
    T0,
    WS,
    canon,
    chunk_message_counts,
    joint_state,
    rosbags_decode,
    write_sample_bag,
)
from fakes import FillingFile  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.rosbag2 import Reader as RosbagsReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from coop_dynamics.cli.bag import main as cli_main  # noqa: E402
from coop_dynamics.errors import RecordingError  # noqa: E402
from coop_dynamics.io import bag_reader, bag_recover, bag_writer  # noqa: E402
from coop_dynamics.io.bag_writer import BagWriter  # noqa: E402

# ------------------------------------------------------------------------------------------
# recovery
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def chunked_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp("src") / "src"
    written = write_sample_bag(bag, n=900, chunk_size=3000)
    mcap_file = bag / "src_0.mcap"
    return written, mcap_file, chunk_message_counts(mcap_file)


def _cut_points(mcap_file: Path, chunks):
    size = mcap_file.stat().st_size
    ends = [e for e, _ in chunks]
    return sorted(
        {
            8,
            20,
            ends[0] - 1,
            ends[0],
            ends[0] + 1,
            ends[3] - 100,
            ends[3] + 5,
            (ends[5] + ends[6]) // 2,
            ends[-1],
            ends[-1] + 3,
            size - 1,
        }
        | {size * k // 7 for k in range(1, 7)}
    )


def test_recover_truncated_at_many_offsets(tmp_path, chunked_bag):
    written, mcap_file, chunks = chunked_bag
    assert len(chunks) > 10
    data = mcap_file.read_bytes()
    store = get_typestore(Stores.ROS2_JAZZY)
    for cut in _cut_points(mcap_file, chunks):
        broken = tmp_path / f"cut{cut}.mcap"
        broken.write_bytes(data[:cut])
        expected_n = sum(n for end, n in chunks if end <= cut)
        dst = tmp_path / f"rec{cut}"
        result = bag_recover.recover(broken, dst)
        assert result.message_count == expected_n, cut
        assert result.chunk_count == sum(1 for end, _ in chunks if end <= cut)
        if cut < chunks[-1][0]:
            assert result.stopped_at is not None and result.reason == "truncated record"
            assert result.stopped_at <= cut
        # opens with rosbags (folder) and mcap (summary present), identical decoded content
        with RosbagsReader(dst) as r:
            assert r.message_count == expected_n
            got = [(c.topic, t, canon(rosbags_decode(store, raw, c.msgtype))) for c, t, raw in r.messages()]
        assert got == [(t, lt, canon(m)) for t, lt, m in written[:expected_n]]
        with open(dst / f"{dst.name}_0.mcap", "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            assert reader.get_summary().statistics.message_count == expected_n
            assert sum(1 for _ in reader.iter_messages()) == expected_n
        # topics, QoS, type hashes and schemas carried over even where no message survived
        info = bag_reader.bag_info(dst)
        assert set(info["topics"]) == (
            {"/arm1/joint_states", "/arm1/effort_commands", "/object/internal_wrench"} if cut >= chunks[0][0] else set()
        )
        for v in info["topics"].values():
            assert v["type_hash"].startswith("RIHS01_") and v["offered_qos_profiles"]


def test_recover_skips_a_corrupt_chunk_and_goes_on(tmp_path, chunked_bag):
    """(It used to stop there, issue 25; test_bag_resync.py has the other corruptions.)"""
    written, mcap_file, chunks = chunked_bag
    data = bytearray(mcap_file.read_bytes())
    # flip a byte inside the compressed data of chunk 4 (its CRC then fails)
    data[chunks[3][0] + (chunks[4][0] - chunks[3][0]) // 2] ^= 0xFF
    broken = tmp_path / "flip.mcap"
    broken.write_bytes(bytes(data[: chunks[6][0]]))
    result = bag_recover.recover(broken, tmp_path / "flip_rec")
    assert result.message_count == sum(n for _, n in chunks[:7]) - chunks[4][1]
    assert result.reason.startswith("corrupt") and result.reason.endswith("then truncated record")


def test_bag_info_on_interrupted_file(tmp_path, chunked_bag):
    _, mcap_file, chunks = chunked_bag
    broken = tmp_path / "x" / "x_0.mcap"
    broken.parent.mkdir()
    broken.write_bytes(mcap_file.read_bytes()[: chunks[2][0] + 10])
    info = bag_reader.bag_info(broken.parent)
    assert not info["complete"] and info["message_count"] == sum(n for _, n in chunks[:3])
    with pytest.raises(RecordingError, match="recover"):
        list(bag_reader.read_bag(broken.parent))


def test_recover_after_sigkill_of_a_writer(tmp_path):
    """A writer process that flushes and then dies by SIGKILL: what was flushed is recovered."""
    bag = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import os, signal
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import JointState
        from coop_dynamics.io.bag_writer import BagWriter
        w = BagWriter({str(bag)!r})
        w.add_topic('/js', 'sensor_msgs/msg/JointState')
        for i in range(1000):
            m = JointState(); m.position = [float(i)]
            w.write('/js', serialize_message(m), {T0} + i)
            if i == 699:
                w.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")]),
    )
    proc = subprocess.run([sys.executable, "-c", script], env=env, timeout=120)
    assert proc.returncode == -9
    assert not (bag / "metadata.yaml").exists()
    result = bag_recover.recover(bag, tmp_path / "saved")
    assert result.message_count == 700
    assert [canon(m.data)["position"] for m in bag_reader.read_messages(tmp_path / "saved")] == [
        [float(i)] for i in range(700)
    ]


def test_recover_rejects_non_mcap_and_existing_dst(tmp_path, chunked_bag):
    _, mcap_file, _ = chunked_bag
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap at all")
    with pytest.raises(RecordingError, match="not an MCAP"):
        bag_recover.recover(junk, tmp_path / "d1")
    assert not (tmp_path / "d1").exists()
    (tmp_path / "exists").mkdir()
    with pytest.raises(RecordingError, match="exists already"):
        bag_recover.recover(mcap_file, tmp_path / "exists")
    with pytest.raises(RecordingError, match="no such"):
        bag_recover.recover(tmp_path / "missing.mcap", tmp_path / "d2")


# ------------------------------------------------------------------------------------------
# errors
# ------------------------------------------------------------------------------------------


def test_unwritable_path_raises_recording_error(tmp_path):
    a_file = tmp_path / "plain_file"
    a_file.write_text("x")
    target = a_file / "bag"  # a regular file used as a folder: fails even for root
    with pytest.raises(RecordingError) as info:
        BagWriter(target)
    assert info.value.path == str(target)
    assert info.value.errno == errno.ENOTDIR
    assert str(target) in str(info.value) and os.strerror(errno.ENOTDIR) in str(info.value)
    with pytest.raises(RecordingError, match="/proc"):
        BagWriter("/proc/coop_dynamics_no_such_bag")


def test_existing_path_and_bad_arguments(tmp_path):
    (tmp_path / "there").mkdir()
    with pytest.raises(RecordingError, match="exists already"):
        BagWriter(tmp_path / "there")
    with pytest.raises(RecordingError, match="compression"):
        BagWriter(tmp_path / "c", compression="bz2")
    with BagWriter(tmp_path / "ok") as w:
        w.add_topic("/a", JS)
        with pytest.raises(RecordingError, match="was added as"):
            w.add_topic("/a", WS)
        with pytest.raises(RecordingError, match="not added"):
            w.write("/b", b"\x00\x01\x00\x00", T0)
    with pytest.raises(RecordingError, match="closed"):
        w.write("/a", b"\x00\x01\x00\x00", T0)


def _fill_until_error(w):
    payload = serialize_message(joint_state(7))
    with pytest.raises(RecordingError) as info:
        for i in range(10**6):
            w.write("/js", payload, T0 + i)
            if i % 200 == 199:
                w.flush()
    return info.value


def test_disk_full_simulated(tmp_path, monkeypatch):
    real_open = open
    monkeypatch.setattr(
        bag_writer,
        "open",
        lambda p, mode="r", *a, **k: FillingFile(real_open(p, mode, *a, **k), 60_000)
        if "x" in mode
        else real_open(p, mode, *a, **k),
        raising=False,
    )
    w = BagWriter(tmp_path / "full")
    w.add_topic("/js", JS)
    err = _fill_until_error(w)
    monkeypatch.undo()
    assert err.errno == errno.ENOSPC and "full_0.mcap" in str(err) and "No space left" in str(err)
    assert w.closed
    with pytest.raises(RecordingError):
        w.write("/js", b"\x00\x01\x00\x00", T0)
    w.close()  # no second error
    result = bag_recover.recover(tmp_path / "full" / "full_0.mcap", tmp_path / "saved")
    assert result.message_count >= 200  # every flushed chunk survived


def test_disk_full_tmpfs(tmp_path):
    """The same on a real 256 KiB tmpfs (needs mount rights; skipped where there are none)."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if (
        shutil.which("mount") is None
        or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True
        ).returncode
        != 0
    ):
        pytest.skip("cannot mount a tmpfs here")
    try:
        w = BagWriter(mnt / "bag")
        w.add_topic("/js", JS)
        err = _fill_until_error(w)
        assert err.errno == errno.ENOSPC and str(mnt / "bag") in str(err)
        result = bag_recover.recover(mnt / "bag", tmp_path / "saved")
        assert result.message_count >= 200
        with RosbagsReader(tmp_path / "saved") as r:
            assert r.message_count == result.message_count
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_read_errors_name_the_path(tmp_path):
    with pytest.raises(RecordingError, match="no such"):
        bag_reader.bag_info(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match="neither metadata.yaml"):
        list(bag_reader.read_bag(tmp_path / "empty"))
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x00" * 100)
    with pytest.raises(RecordingError, match="bad.mcap"):
        bag_reader.bag_info(bad)


# ------------------------------------------------------------------------------------------
# CLI hook
# ------------------------------------------------------------------------------------------


def test_cli_bag_info_and_recover(tmp_path, capsys, chunked_bag):
    _, mcap_file, chunks = chunked_bag
    broken = tmp_path / "b.mcap"
    broken.write_bytes(mcap_file.read_bytes()[: chunks[4][0] + 1])
    assert cli_main(["bag", "info", str(broken)]) == 0
    out = capsys.readouterr().out
    assert "incomplete" in out and "/arm1/joint_states" in out
    assert cli_main(["bag", "recover", str(broken), str(tmp_path / "fixed")]) == 0
    out = capsys.readouterr().out
    assert f"{sum(n for _, n in chunks[:5])} messages" in out
    assert cli_main(["bag", "info", "--json", str(tmp_path / "fixed")]) == 0
    import json

    assert json.loads(capsys.readouterr().out)["complete"] is True
    assert cli_main(["bag", "info", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing" in err and "Traceback" not in err
