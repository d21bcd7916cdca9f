"""Tests of the bag modules of coop_dynamics.io (bag_schema, bag_writer, bag_reader, bag_recover):
layout, round trips through three readers, recovery, errors.

ROS-free except for rclpy's ``serialize_message``, which makes the real CDR that a ``raw=True``
subscription would hand over (its buffers carry junk trailing bytes, so messages are compared
decoded, never as bytes).
"""
from __future__ import annotations

import array
import dataclasses
import errno
import os
import shutil
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml

import rclpy  # noqa: E402,F401  (a missing ROS wheel fails here, never skips)
from rclpy.serialization import serialize_message  # noqa: E402

from mcap.reader import make_reader  # noqa: E402
from mcap.records import Chunk  # noqa: E402
from mcap.data_stream import ReadDataStream  # noqa: E402
from mcap.stream_reader import breakup_chunk  # noqa: E402
from mcap.records import Message as McapMessage  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime  # noqa: E402
from rosbags.rosbag2 import Reader as RosbagsReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint  # noqa: E402
from geometry_msgs.msg import Transform  # noqa: E402

from coop_dynamics.io import bag_reader, bag_recover, bag_schema, bag_writer  # noqa: E402
from coop_dynamics.errors import RecordingError  # noqa: E402
from coop_dynamics.io.bag_writer import BagWriter  # noqa: E402
from coop_dynamics.cli.bag import main as cli_main  # noqa: E402
from fakes import FillingFile  # noqa: E402

JS = "sensor_msgs/msg/JointState"
FMA = "std_msgs/msg/Float64MultiArray"
WS = "geometry_msgs/msg/WrenchStamped"
MDJT = "trajectory_msgs/msg/MultiDOFJointTrajectory"
DELIM = "\n" + "=" * 80 + "\n"
T0 = 1_700_000_000_000_000_000


# ------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------

def canon(obj):
    """Decoded message (rclpy, rosbags or mcap_ros2 object) -> plain nested Python values."""
    if hasattr(obj, "get_fields_and_field_types"):  # rclpy message
        return {k: canon(getattr(obj, k)) for k in obj.get_fields_and_field_types()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):  # rosbags message
        return {f.name: canon(getattr(obj, f.name)) for f in dataclasses.fields(obj) if not f.name.startswith("__")}
    if hasattr(obj, "__slots__") and not isinstance(obj, (str, bytes)):  # mcap_ros2 message
        return {k: canon(getattr(obj, k)) for k in obj.__slots__}
    if isinstance(obj, np.ndarray):
        return [canon(x) for x in obj.tolist()]
    if isinstance(obj, (list, tuple, array.array)):
        return [canon(x) for x in obj]
    if isinstance(obj, (bytes, bytearray)):
        return list(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj)
    if isinstance(obj, (np.integer, int)) and not isinstance(obj, bool):
        return int(obj)
    return obj


def joint_state(i: int) -> JointState:
    m = JointState()
    m.header.stamp.sec = 1000 + i // 1000
    m.header.stamp.nanosec = (i % 1000) * 1_000_000
    m.header.frame_id = f"base_{i % 3}"
    m.name = ["arm1_joint1", "arm1_joint2", "arm1_joint3"][: 1 + i % 3]
    m.position = [0.001 * i + k for k in range(len(m.name))]
    m.velocity = [-0.5 * i] * len(m.name)
    m.effort = [] if i % 2 else [1e-3 * i] * len(m.name)
    return m


def effort(i: int) -> Float64MultiArray:
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label="joints", size=3, stride=3)]
    m.data = [0.1 * i, -0.2 * i, 3.0]
    return m


def wrench(i: int) -> WrenchStamped:
    m = WrenchStamped()
    m.header.stamp.sec = i
    m.header.frame_id = "object"
    m.wrench.force.x, m.wrench.torque.z = float(i), -float(i)
    return m


def write_sample_bag(path: Path, n: int = 300, **kwargs):
    """Three topics, interleaved; returns the list of (topic, log_time, rclpy message)."""
    written = []
    makers = [("/arm1/joint_states", JS, joint_state), ("/arm1/effort_commands", FMA, effort),
              ("/object/internal_wrench", WS, wrench)]
    with BagWriter(path, **kwargs) as w:
        for topic, msgtype, _ in makers:
            w.add_topic(topic, msgtype)
        for i in range(n):
            topic, _, make = makers[i % 3]
            msg = make(i)
            t = T0 + i * 1_000_000
            w.write(topic, serialize_message(msg), t, publish_time_ns=t - 500)
            written.append((topic, t, msg))
    return written


def rosbags_decode(store, raw, msgtype):
    """rosbags' own CDR deserialiser, minus the trailing-size check that rclpy's junk fails."""
    msgdef = store.get_msgdef(msgtype)
    return msgdef.deserialize_cdr_le(memoryview(raw)[4:], 0, msgdef.cls, store)[0]


def share_text(msgtype: str) -> str:
    pkg, ns, name = msgtype.split("/")
    for prefix in bag_schema.share_prefixes():
        f = prefix / "share" / pkg / ns / f"{name}.msg"
        if f.is_file():
            return f.read_text()
    raise AssertionError(f"{msgtype}.msg not installed")


def chunk_message_counts(mcap_file: Path):
    """(end offset, message count) of every chunk of a complete file, from its chunk index."""
    with open(mcap_file, "rb") as f:
        summary = make_reader(f).get_summary()
        out = []
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(f))
            n = sum(isinstance(r, McapMessage) for r in breakup_chunk(chunk, validate_crc=True))
            out.append((ci.chunk_start_offset + ci.chunk_length, n))
    return out


# ------------------------------------------------------------------------------------------
# layout
# ------------------------------------------------------------------------------------------

def test_folder_layout_and_metadata_yaml(tmp_path):
    bag = tmp_path / "run1"
    written = write_sample_bag(bag, n=300)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    assert meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["run1_0.mcap"]
    assert meta["message_count"] == 300
    assert meta["starting_time"]["nanoseconds_since_epoch"] == T0
    assert meta["duration"]["nanoseconds"] == written[-1][1] - T0
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == {"/arm1/joint_states": 100, "/arm1/effort_commands": 100, "/object/internal_wrench": 100}
    for t in meta["topics_with_message_count"]:
        tm = t["topic_metadata"]
        assert tm["serialization_format"] == "cdr"
        assert tm["type_description_hash"].startswith("RIHS01_")
        assert isinstance(tm["offered_qos_profiles"], list)  # version 9: a list, not a string
        assert tm["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert meta["files"][0]["path"] == "run1_0.mcap" and meta["files"][0]["message_count"] == 300
    assert meta["compression_mode"] == "" and meta["compression_format"] == ""


def test_mcap_header_schema_channel_metadata_record(tmp_path):
    bag = tmp_path / "b"
    write_sample_bag(bag, n=30)
    with open(bag / "b_0.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {JS, FMA, WS}
        store = get_typestore(Stores.ROS2_JAZZY)
        for name, schema in schemas.items():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == bag_schema.message_definition(name)[1]
            assert schema.data.decode().startswith(share_text(name))
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            msgtype = summary.schemas[ch.schema_id].name
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
            assert ch.metadata["topic_type_hash"] == store.hash_rihs01(msgtype)  # independent computation
            qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
            assert isinstance(ch.metadata["offered_qos_profiles"], str) and isinstance(qos, list)
            assert list(qos[0]) == ["history", "depth", "reliability", "durability", "deadline", "lifespan",
                                    "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
        assert summary.statistics.message_count == 30
        metadata = list(reader.iter_metadata())
    assert [m.name for m in metadata] == ["rosbag2"]
    serialized = yaml.safe_load(metadata[0].metadata["serialized_metadata"])
    assert serialized == yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def test_schema_text_concatenates_nested_definitions():
    encoding, text = bag_schema.message_definition(JS)
    assert encoding == "ros2msg"
    sections = text.split(DELIM)
    assert sections[0] == share_text(JS)
    assert sections[1] == "MSG: std_msgs/Header\n" + share_text("std_msgs/msg/Header")
    assert sections[2] == "MSG: builtin_interfaces/Time\n" + share_text("builtin_interfaces/msg/Time")
    assert len(sections) == 3

    # deeper nesting: every dependency exactly once, each section the installed .msg verbatim
    _, text = bag_schema.message_definition(MDJT)
    sections = text.split(DELIM)
    assert sections[0] == share_text(MDJT)
    names = [s.split("\n", 1)[0].removeprefix("MSG: ") for s in sections[1:]]
    assert len(names) == len(set(names))
    assert {"std_msgs/Header", "builtin_interfaces/Time", "trajectory_msgs/MultiDOFJointTrajectoryPoint",
            "geometry_msgs/Transform", "geometry_msgs/Twist", "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion", "builtin_interfaces/Duration"} <= set(names)
    for name, section in zip(names, sections[1:]):
        pkg, typ = name.split("/")
        assert section == f"MSG: {name}\n" + share_text(f"{pkg}/msg/{typ}")


def _fake_share(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        f = root / "share" / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return root


def test_definition_matches_rosbag2s_own_expectations(tmp_path):
    """The cases of rosbag2_cpp's test_local_message_definition_source.cpp, byte for byte."""
    prefix = _fake_share(tmp_path, {
        "rosbag2_test_msgdefs/msg/BasicMsg.msg": "float32 c\n",
        "rosbag2_test_msgdefs/msg/ComplexMsg.msg": "rosbag2_test_msgdefs/BasicMsg b\n",
        "rosbag2_test_msgdefs/msg/BasicIdl.idl":
            "module rosbag2_test_msgdefs {\n  module msg {\n    struct BasicIdl {\n        float x;\n    };\n  };\n};\n",
        "rosbag2_test_msgdefs/msg/ComplexIdl.idl":
            '#include "rosbag2_test_msgdefs/msg/BasicIdl.idl"\n\nmodule rosbag2_test_msgdefs {\n  module msg {\n'
            "    struct ComplexIdl {\n      rosbag2_test_msgdefs::msg::BasicIdl a;\n    };\n  };\n};\n",
    })
    assert bag_schema._message_definition("rosbag2_test_msgdefs/ComplexMsg", (prefix,)) == (
        "ros2msg",
        "rosbag2_test_msgdefs/BasicMsg b\n"
        "\n"
        "================================================================================\n"
        "MSG: rosbag2_test_msgdefs/BasicMsg\n"
        "float32 c\n")
    encoding, text = bag_schema._message_definition("rosbag2_test_msgdefs/msg/ComplexIdl", (prefix,))
    assert encoding == "ros2idl"
    assert text == (
        "================================================================================\n"
        "IDL: rosbag2_test_msgdefs/msg/ComplexIdl\n"
        '#include "rosbag2_test_msgdefs/msg/BasicIdl.idl"\n'
        "\n"
        "module rosbag2_test_msgdefs {\n  module msg {\n    struct ComplexIdl {\n"
        "      rosbag2_test_msgdefs::msg::BasicIdl a;\n    };\n  };\n};\n"
        "\n"
        "================================================================================\n"
        "IDL: rosbag2_test_msgdefs/msg/BasicIdl\n"
        "module rosbag2_test_msgdefs {\n  module msg {\n    struct BasicIdl {\n        float x;\n    };\n  };\n};\n")
    assert bag_schema._message_definition("rosbag2_test_msgdefs/action/BasicAction_SetGoal_Request", (prefix,))[0] == "unknown"


def test_definition_and_hash_fallbacks(monkeypatch, tmp_path):
    # no installed share/ at all: rosbags' jazzy definitions and hashes stand in
    monkeypatch.setattr(bag_schema, "share_prefixes", lambda: [tmp_path])
    encoding, text = bag_schema._message_definition(JS, (tmp_path,))
    assert encoding == "ros2msg" and "MSG: std_msgs/Header" in text
    assert bag_schema._type_hash(JS, (tmp_path,)) == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(JS)
    assert bag_schema._message_definition("nopkg/msg/Nothing", (tmp_path,)) == ("unknown", "")
    assert bag_schema._type_hash("nopkg/msg/Nothing", (tmp_path,)) == ""


def test_qos_profiles_forms():
    custom = {"history": "keep_last", "depth": 1, "reliability": "reliable", "durability": "transient_local"}
    [q] = bag_schema.qos_profiles(custom)
    assert q["durability"] == "transient_local" and q["depth"] == 1 and q["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    rq = Qos(QosHistory.KEEP_ALL, 0, QosReliability.BEST_EFFORT, QosDurability.VOLATILE, QosTime(1, 2),
             QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(3, 4), False)
    [q] = bag_schema.qos_profiles(rq)
    assert (q["history"], q["reliability"], q["deadline"], q["liveliness_lease_duration"]) == (
        "keep_all", "best_effort", {"sec": 1, "nsec": 2}, {"sec": 3, "nsec": 4})
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    [q] = bag_schema.qos_profiles(QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert (q["history"], q["depth"], q["reliability"], q["durability"]) == ("keep_last", 7, "best_effort", "transient_local")
    assert bag_schema.qos_profiles(bag_schema.qos_yaml([q, q])) == [q, q]


def test_offered_qos_reaches_rosbags(tmp_path):
    bag = tmp_path / "q"
    with BagWriter(bag) as w:
        w.add_topic("/object/reference", MDJT, qos={"depth": 1, "durability": "transient_local"})
        m = MultiDOFJointTrajectory()
        m.joint_names = ["object"]
        p = MultiDOFJointTrajectoryPoint()
        p.transforms = [Transform()]
        m.points = [p]
        w.write("/object/reference", serialize_message(m), T0)
    with RosbagsReader(bag) as r:
        [conn] = r.connections
        [qos] = conn.ext.offered_qos_profiles
        assert qos.durability == QosDurability.TRANSIENT_LOCAL and qos.depth == 1
        assert conn.digest == bag_schema.type_hash(MDJT)


# ------------------------------------------------------------------------------------------
# round trips
# ------------------------------------------------------------------------------------------

def test_round_trip_mcap_rosbags_and_read_messages_agree(tmp_path):
    bag = tmp_path / "rt"
    written = write_sample_bag(bag, n=600, chunk_size=4096)
    expected = [(t, lt, canon(m)) for t, lt, m in written]

    # (a) mcap reader + mcap-ros2-support decoder (parses our schema text)
    with open(bag / "rt_0.mcap", "rb") as f:
        got_a = [(ch.topic, m.log_time, canon(d))
                 for _, ch, m, d in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    # (b) rosbags: rosbag2 Reader on the folder, typestore deserialisation
    store = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(bag) as r:
        assert r.message_count == 600
        got_b = [(c.topic, t, canon(rosbags_decode(store, raw, c.msgtype))) for c, t, raw in r.messages()]
    # (c) ours
    got_c = [(m.topic, m.log_time_ns, canon(m.data)) for m in bag_reader.read_messages(bag)]
    assert got_a == expected
    assert got_b == expected
    assert got_c == expected
    assert [(m.topic, m.msgtype, m.log_time_ns) for m in bag_reader.read_bag(bag)][:3] == [
        ("/arm1/joint_states", JS, T0), ("/arm1/effort_commands", FMA, T0 + 1_000_000),
        ("/object/internal_wrench", WS, T0 + 2_000_000)]
    assert [m.topic for m in bag_reader.read_messages(bag, topics=["/arm1/effort_commands"])] == ["/arm1/effort_commands"] * 200


def test_publish_time_and_sequence_kept(tmp_path):
    bag = tmp_path / "pt"
    with BagWriter(bag) as w:
        w.add_topic("/a", JS)
        w.write("/a", serialize_message(joint_state(1)), T0 + 10, publish_time_ns=T0, sequence=7)
        w.write("/a", serialize_message(joint_state(2)), T0 + 20)
    with open(bag / "pt_0.mcap", "rb") as f:
        msgs = [m for _, _, m in make_reader(f).iter_messages()]
    assert [(m.log_time, m.publish_time, m.sequence) for m in msgs] == [(T0 + 10, T0, 7), (T0 + 20, T0 + 20, 0)]


def test_chunks_are_zstd_with_crcs_or_uncompressed(tmp_path):
    write_sample_bag(tmp_path / "z", n=500, chunk_size=2048)
    write_sample_bag(tmp_path / "n", n=500, chunk_size=2048, compression="none")
    for name, comp in (("z", "zstd"), ("n", "")):
        with open(tmp_path / name / f"{name}_0.mcap", "rb") as f:
            summary = make_reader(f).get_summary()
        assert len(summary.chunk_indexes) > 5
        assert {ci.compression for ci in summary.chunk_indexes} == {comp}
        assert all(ci.message_index_length > 0 for ci in summary.chunk_indexes)
    zsize = (tmp_path / "z" / "z_0.mcap").stat().st_size
    assert zsize < (tmp_path / "n" / "n_0.mcap").stat().st_size
    info = bag_reader.bag_info(tmp_path / "z")
    assert info["compression"] == ["zstd"] and info["complete"]
    assert info["message_count"] == 500 and info["topics"]["/arm1/joint_states"]["message_count"] == 167


def test_bag_info(tmp_path):
    bag = tmp_path / "info"
    written = write_sample_bag(bag, n=90)
    info = bag_reader.bag_info(bag)
    assert info["files"] == ["info_0.mcap"]
    assert (info["start_ns"], info["end_ns"]) == (T0, written[-1][1])
    assert info["duration_ns"] == written[-1][1] - T0
    assert {t: v["message_count"] for t, v in info["topics"].items()} == {
        "/arm1/joint_states": 30, "/arm1/effort_commands": 30, "/object/internal_wrench": 30}
    assert info["topics"]["/arm1/joint_states"]["type"] == JS
    assert bag_reader.bag_info(bag / "info_0.mcap")["message_count"] == 90


def test_threaded_writes(tmp_path):
    bag = tmp_path / "thr"
    data = serialize_message(joint_state(5))
    with BagWriter(bag, chunk_size=8192) as w:
        for k in range(4):
            w.add_topic(f"/t{k}", JS)

        def worker(k):
            for i in range(2000):
                w.write(f"/t{k}", data, T0 + i * 4 + k)

        threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    info = bag_reader.bag_info(bag)
    assert info["message_count"] == 8000
    assert all(v["message_count"] == 2000 for v in info["topics"].values())
    assert sum(1 for _ in bag_reader.read_messages(bag)) == 8000


def test_empty_topic_and_context_manager_on_error(tmp_path):
    bag = tmp_path / "e"
    with pytest.raises(ZeroDivisionError):
        with BagWriter(bag) as w:
            w.add_topic("/never", WS)
            w.add_topic("/once", JS)
            w.write("/once", serialize_message(joint_state(0)), T0)
            1 / 0
    info = bag_reader.bag_info(bag)  # the bag was still closed properly
    assert info["complete"] and info["message_count"] == 1
    assert info["topics"]["/never"]["message_count"] == 0
    with RosbagsReader(bag) as r:
        assert sorted(c.topic for c in r.connections) == ["/never", "/once"]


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
    return sorted({8, 20, ends[0] - 1, ends[0], ends[0] + 1, ends[3] - 100, ends[3] + 5,
                   (ends[5] + ends[6]) // 2, ends[-1], ends[-1] + 3, size - 1} | {size * k // 7 for k in range(1, 7)})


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
        assert set(info["topics"]) == ({"/arm1/joint_states", "/arm1/effort_commands", "/object/internal_wrench"}
                                       if cut >= chunks[0][0] else set())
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
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-c", script], env=env, timeout=120)
    assert proc.returncode == -9
    assert not (bag / "metadata.yaml").exists()
    result = bag_recover.recover(bag, tmp_path / "saved")
    assert result.message_count == 700
    assert [canon(m.data)["position"] for m in bag_reader.read_messages(tmp_path / "saved")] == [[float(i)] for i in range(700)]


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
    monkeypatch.setattr(bag_writer, "open", lambda p, mode="r", *a, **k: FillingFile(real_open(p, mode, *a, **k), 60_000)
                        if "x" in mode else real_open(p, mode, *a, **k), raising=False)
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
    if shutil.which("mount") is None or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True).returncode != 0:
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
