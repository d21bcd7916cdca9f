"""The committed reference bags: readable by independent readers, and the physics in them holds.

``bags/paper_forward``: the paper's forward run as the plant publishes it (regenerate with
``scripts/make_bags.py``). ``bags/closed_loop``: the demo's closed-loop run (see also
``test/ros/test_bag_replay.py``, which replays it into a live id_node).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from coop_dynamics.dynamics.simulation import Integrator
from coop_dynamics.io.bag_reader import bag_info, read_messages
from coop_dynamics.io.recorded_trajectory import load_recording
from coop_dynamics.model.config import load_system
from coop_dynamics.model.kinematics import loop_closure_error

ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / "bags"
FORWARD = BAGS / "paper_forward"
CLOSED = BAGS / "closed_loop"


@pytest.fixture(scope="module")
def system():
    return load_system(ROOT / "config" / "paper.yaml")


def _bags():
    return [b for b in (FORWARD, CLOSED) if b.exists()]


def test_forward_bag_is_committed():
    assert (FORWARD / "metadata.yaml").is_file(), "bags/paper_forward missing: run scripts/make_bags.py"
    assert (FORWARD / "paper_forward_0.mcap").is_file()


@pytest.mark.parametrize("bag", _bags(), ids=lambda p: p.name)
def test_rosbag2_layout_and_counts(bag):
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    assert meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == [f"{bag.name}_0.mcap"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    info = bag_info(bag)
    assert info["complete"]
    assert {t: v["message_count"] for t, v in info["topics"].items()} == counts
    assert sum(counts.values()) == meta["message_count"] == info["message_count"]
    for t, v in info["topics"].items():
        assert v["type_hash"].startswith("RIHS01_"), t
        assert v["offered_qos_profiles"], t


@pytest.mark.parametrize("bag", _bags(), ids=lambda p: p.name)
def test_independent_readers_agree(bag):
    """rosbags' rosbag2 reader and the mcap library (with mcap-ros2-support) read the same messages."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    topic = "/arm1/joint_states"
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        assert conns, f"{topic} not in {bag}"
        via_rosbags = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(connections=conns)]
    with open(bag / f"{bag.name}_0.mcap", "rb") as fh:
        mreader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert mreader.get_header().profile == "ros2"
        via_mcap = [(m.log_time, d) for _, _, m, d in mreader.iter_decoded_messages(topics=[topic])]
    assert len(via_rosbags) == len(via_mcap) > 10
    for (t1, a), (t2, b) in zip(via_rosbags, via_mcap):
        assert t1 == t2
        assert list(a.name) == list(b.name)
        np.testing.assert_array_equal(np.asarray(a.position), np.asarray(b.position))
        np.testing.assert_array_equal(np.asarray(a.velocity), np.asarray(b.velocity))
        assert a.header.stamp.sec == b.header.stamp.sec and a.header.stamp.nanosec == b.header.stamp.nanosec
    ours = [m for m in read_messages(bag, [topic])]
    assert len(ours) == len(via_mcap)
    np.testing.assert_array_equal(np.asarray(ours[-1].data.position), np.asarray(via_mcap[-1][1].position))


def test_forward_bag_physics(system):
    """Offline: the loop stays closed, and the recorded torques reproduce the recorded motion."""
    rec = load_recording(FORWARD, system)
    traj = rec.trajectory
    assert len(traj.t) == 2001
    assert loop_closure_error(system, traj.q) < 1e-9
    np.testing.assert_allclose(np.diff(traj.t), 1e-3, atol=1e-9)
    # the torques are the paper's constant torques
    np.testing.assert_allclose(traj.tau, np.broadcast_to(system.constant_torques, traj.tau.shape), atol=0)
    # one RK4 step from every 100th recorded state with the recorded torque lands on the next state
    for k in range(0, 2000, 100):
        integ = Integrator(system, traj.q[k], traj.dq[k], 1e-3)
        integ.step(traj.tau[k])
        np.testing.assert_allclose(integ.q, traj.q[k + 1], atol=1e-11, err_msg=f"sample {k}")
        np.testing.assert_allclose(integ.dq, traj.dq[k + 1], atol=1e-9, err_msg=f"sample {k}")


def test_forward_bag_object_state_matches_kinematics(system):
    from coop_dynamics.model.kinematics import object_pose

    msgs = list(read_messages(FORWARD, ["/object/state"]))
    rec = load_recording(FORWARD, system)
    assert len(msgs) == len(rec.trajectory.t)
    p_c, _ = object_pose(system, rec.trajectory.q)
    got = np.array(
        [[m.data.pose.pose.position.x, m.data.pose.pose.position.y, m.data.pose.pose.position.z] for m in msgs]
    )
    np.testing.assert_allclose(got, p_c, atol=1e-12)
