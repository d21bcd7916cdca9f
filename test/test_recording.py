"""Tests of the bag modules of coop_dynamics.io (bag_schema, bag_writer, bag_reader, bag_recover):
layout, round trips through three readers (recovery and errors: test_recording_faults.py).

ROS-free except for rclpy's ``serialize_message``, which makes the real CDR that a ``raw=True``
subscription would hand over (its buffers carry junk trailing bytes, so messages are compared
decoded, never as bytes).
"""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
import rclpy  # noqa: E402,F401  (a missing ROS wheel fails here, never skips)
import yaml
from bag_fixtures import (  # noqa: E402
    DELIM,
    FMA,
    JS,
    MDJT,
    T0,
    WS,
    canon,
    joint_state,
    rosbags_decode,
    share_text,
    write_sample_bag,
)
from geometry_msgs.msg import Transform  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime  # noqa: E402
from rosbags.rosbag2 import Reader as RosbagsReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint  # noqa: E402

from coop_dynamics.io import bag_reader, bag_schema  # noqa: E402
from coop_dynamics.io.bag_writer import BagWriter  # noqa: E402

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
            assert list(qos[0]) == [
                "history",
                "depth",
                "reliability",
                "durability",
                "deadline",
                "lifespan",
                "liveliness",
                "liveliness_lease_duration",
                "avoid_ros_namespace_conventions",
            ]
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
    assert {
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "trajectory_msgs/MultiDOFJointTrajectoryPoint",
        "geometry_msgs/Transform",
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3",
        "geometry_msgs/Quaternion",
        "builtin_interfaces/Duration",
    } <= set(names)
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
    prefix = _fake_share(
        tmp_path,
        {
            "rosbag2_test_msgdefs/msg/BasicMsg.msg": "float32 c\n",
            "rosbag2_test_msgdefs/msg/ComplexMsg.msg": "rosbag2_test_msgdefs/BasicMsg b\n",
            "rosbag2_test_msgdefs/msg/BasicIdl.idl": "module rosbag2_test_msgdefs {\n  module msg {\n    struct BasicIdl {\n        float x;\n    };\n  };\n};\n",
            "rosbag2_test_msgdefs/msg/ComplexIdl.idl": '#include "rosbag2_test_msgdefs/msg/BasicIdl.idl"\n\nmodule rosbag2_test_msgdefs {\n  module msg {\n'
            "    struct ComplexIdl {\n      rosbag2_test_msgdefs::msg::BasicIdl a;\n    };\n  };\n};\n",
        },
    )
    assert bag_schema._message_definition("rosbag2_test_msgdefs/ComplexMsg", (prefix,)) == (
        "ros2msg",
        "rosbag2_test_msgdefs/BasicMsg b\n"
        "\n"
        "================================================================================\n"
        "MSG: rosbag2_test_msgdefs/BasicMsg\n"
        "float32 c\n",
    )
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
        "module rosbag2_test_msgdefs {\n  module msg {\n    struct BasicIdl {\n        float x;\n    };\n  };\n};\n"
    )
    assert (
        bag_schema._message_definition("rosbag2_test_msgdefs/action/BasicAction_SetGoal_Request", (prefix,))[0]
        == "unknown"
    )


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
    assert (
        q["durability"] == "transient_local"
        and q["depth"] == 1
        and q["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    )
    rq = Qos(
        QosHistory.KEEP_ALL,
        0,
        QosReliability.BEST_EFFORT,
        QosDurability.VOLATILE,
        QosTime(1, 2),
        QosTime(0, 0),
        QosLiveliness.AUTOMATIC,
        QosTime(3, 4),
        False,
    )
    [q] = bag_schema.qos_profiles(rq)
    assert (q["history"], q["reliability"], q["deadline"], q["liveliness_lease_duration"]) == (
        "keep_all",
        "best_effort",
        {"sec": 1, "nsec": 2},
        {"sec": 3, "nsec": 4},
    )
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    [q] = bag_schema.qos_profiles(
        QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    )
    assert (q["history"], q["depth"], q["reliability"], q["durability"]) == (
        "keep_last",
        7,
        "best_effort",
        "transient_local",
    )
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
        got_a = [
            (ch.topic, m.log_time, canon(d))
            for _, ch, m, d in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
        ]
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
        ("/arm1/joint_states", JS, T0),
        ("/arm1/effort_commands", FMA, T0 + 1_000_000),
        ("/object/internal_wrench", WS, T0 + 2_000_000),
    ]
    assert [m.topic for m in bag_reader.read_messages(bag, topics=["/arm1/effort_commands"])] == [
        "/arm1/effort_commands"
    ] * 200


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
        "/arm1/joint_states": 30,
        "/arm1/effort_commands": 30,
        "/object/internal_wrench": 30,
    }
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
            raise ZeroDivisionError("the writer's user fails inside the with block")
    info = bag_reader.bag_info(bag)  # the bag was still closed properly
    assert info["complete"] and info["message_count"] == 1
    assert info["topics"]["/never"]["message_count"] == 0
    with RosbagsReader(bag) as r:
        assert sorted(c.topic for c in r.connections) == ["/never", "/once"]
