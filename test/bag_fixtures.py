"""The sample messages and bags of the bag tests (test_recording.py, test_recording_faults.py), and the readers' views
of a bag they compare."""

from __future__ import annotations

import array
import dataclasses
import functools
from pathlib import Path

import numpy as np
import rclpy  # noqa: E402,F401  (a missing ROS wheel fails here, never skips)
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from mcap.data_stream import ReadDataStream  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap.records import Chunk  # noqa: E402
from mcap.records import Message as McapMessage  # noqa: E402
from mcap.stream_reader import breakup_chunk  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

from coop_dynamics.io import bag_schema  # noqa: E402
from coop_dynamics.io.bag_writer import BagWriter  # noqa: E402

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


def write_sample_bag(path: Path, n: int = 300, *, zero_padding: bool = False, **kwargs):
    """Three topics, interleaved; returns the list of (topic, log_time, rclpy message).

    ``zero_padding``: write :func:`zeroed_padding` of rclpy's bytes, so that the file is the same, byte for
    byte, in every run (rclpy's bytes are not: see there)."""
    written = []
    makers = [
        ("/arm1/joint_states", JS, joint_state),
        ("/arm1/effort_commands", FMA, effort),
        ("/object/internal_wrench", WS, wrench),
    ]
    with BagWriter(path, **kwargs) as w:
        for topic, msgtype, _ in makers:
            w.add_topic(topic, msgtype)
        for i in range(n):
            topic, msgtype, make = makers[i % 3]
            msg = make(i)
            t = T0 + i * 1_000_000
            raw = serialize_message(msg)
            w.write(topic, zeroed_padding(raw, msgtype) if zero_padding else raw, t, publish_time_ns=t - 500)
            written.append((topic, t, msg))
    return written


def zeroed_padding(raw: bytes, msgtype: str) -> bytes:
    """rclpy's CDR bytes of a message with the bytes it leaves uninitialised set to zero: the alignment
    padding between fields and the 4 bytes it may append. They hold whatever the buffer held, so the same
    message serialises differently from run to run; in a bag that changes the compressed chunks' sizes and
    every byte offset after the first chunk (test_fuzz_round3 damages the sample bag at fixed fractions of
    its length: another layout, other records hit). rosbags' serialiser writes the same fields with zero
    padding; rclpy's length is kept."""
    store = _typestore()
    out = bytes(store.serialize_cdr(rosbags_decode(store, raw, msgtype), msgtype))
    assert len(out) <= len(raw) and len(raw) - len(out) < 8, (msgtype, len(raw), len(out))
    return out + bytes(len(raw) - len(out))


@functools.lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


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
