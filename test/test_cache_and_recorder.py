"""Issue 14, items 6 and 7: reference_node's private forward-run cache; the recorder's type
allow-list and its final count (ROS-free functions of the nodes; rclpy is imported, no node runs)."""

from __future__ import annotations

import errno
import os
import stat
import sys
import warnings

import numpy as np
import pytest
from core_fixtures import PAPER_YAML, paper_system
from fakes import FillingFile  # noqa: E402

from coop_dynamics.errors import RecordingError
from coop_dynamics.io import bag_writer, cache, recorder_topics, reference_build
from coop_dynamics.io.bag_writer import BagWriter
from coop_dynamics.nodes import bag_recorder, reference_node  # noqa: E402  (needs rclpy)

DURATION, SAMPLE_DT = 0.05, 0.01


@pytest.fixture
def truth():
    return _compute(paper_system())


def _compute(system):
    from coop_dynamics.dynamics.simulation import simulate
    from coop_dynamics.dynamics.trajectory import object_path_from_joints

    return object_path_from_joints(system, simulate(system, None, duration=DURATION, dt=SAMPLE_DT, substeps=10))


def _path(folder, used=None):
    return reference_build.paper_forward_path(paper_system(), PAPER_YAML, DURATION, SAMPLE_DT, folder, used_cache=used)


def _same(a, b):
    return all(
        np.allclose(getattr(a, n), getattr(b, n), atol=1e-12, rtol=0)
        for n in ("t", "position", "rotation", "velocity", "acceleration")
    )


# ------------------------------------------------------------------ the folder


def test_default_folder_is_the_users_xdg_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("COOP_DYNAMICS_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert reference_build.default_cache_dir() == tmp_path / "xdg" / "coop_dynamics"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert reference_build.default_cache_dir() == tmp_path / "home" / ".cache" / "coop_dynamics"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # the XDG spec: relative paths are invalid
    assert reference_build.default_cache_dir() == tmp_path / "home" / ".cache" / "coop_dynamics"
    monkeypatch.setenv("COOP_DYNAMICS_CACHE", str(tmp_path / "override"))
    assert reference_build.default_cache_dir() == tmp_path / "override"
    assert "/tmp" not in str(reference_node.DESCRIPTIONS["cache_dir"])


def test_folder_is_created_private_and_entries_are_reused(tmp_path, truth):
    folder = tmp_path / "a" / "cache"
    used: list[bool] = []
    with warnings.catch_warnings():
        warnings.simplefilter("error", cache.CacheWarning)
        assert _same(_path(folder, used), truth)
        assert _same(_path(folder, used), truth)
    assert used == [False, True]
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    (entry,) = folder.iterdir()
    assert stat.S_IMODE(entry.stat().st_mode) == 0o600 and entry.suffix == ".npz"


def test_a_folder_others_may_write_is_refused(tmp_path, truth):
    folder = tmp_path / "shared"
    folder.mkdir()
    folder.chmod(0o777)
    with pytest.warns(cache.CacheWarning, match="writable by group or others"):
        assert _same(_path(folder), truth)
    assert list(folder.iterdir()) == []


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to give a folder to another user")
def test_a_folder_of_another_user_is_refused(tmp_path, truth):
    folder = tmp_path / "theirs"
    folder.mkdir(mode=0o700)
    os.chown(folder, 54321, -1)
    with pytest.warns(cache.CacheWarning, match="owned by uid 54321"):
        assert _same(_path(folder), truth)
    assert list(folder.iterdir()) == []


# ------------------------------------------------------------------ entries


def test_a_planted_entry_is_not_published(tmp_path, truth):
    folder = tmp_path / "c"
    folder.mkdir(mode=0o700)
    file = reference_build.paper_forward_cache_file(PAPER_YAML, DURATION, SAMPLE_DT, folder)
    fake = {n: getattr(truth, n).copy() for n in ("t", "position", "rotation", "velocity", "acceleration")}
    fake["position"] += [0.0, 0.3, 0.0]  # the probe moved the object 0.3 m
    np.savez(file, **fake)  # the old format, no stored inputs
    with pytest.warns(cache.CacheWarning, match="other inputs|unreadable"):
        assert _same(_path(folder), truth)
    # a forged entry with the right stored inputs but another start is refused by the content check
    meta = reference_build._paper_forward_meta(PAPER_YAML, DURATION, SAMPLE_DT)
    assert cache.store(file, fake, meta)
    with pytest.warns(cache.CacheWarning, match="initial pose"):
        assert _same(_path(folder), truth)
    # and it was overwritten with the right path
    with warnings.catch_warnings():
        warnings.simplefilter("error", cache.CacheWarning)
        used: list[bool] = []
        assert _same(_path(folder, used), truth) and used == [True]


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04garbage", b"\x93NUMPY" + b"\x00" * 50])
def test_an_unreadable_entry_is_recomputed(tmp_path, truth, content):
    folder = tmp_path / "c"
    folder.mkdir(mode=0o700)
    file = reference_build.paper_forward_cache_file(PAPER_YAML, DURATION, SAMPLE_DT, folder)
    file.write_bytes(content)
    with pytest.warns(cache.CacheWarning):
        assert _same(_path(folder), truth)


def test_a_symlink_is_never_followed(tmp_path, truth):
    folder = tmp_path / "c"
    folder.mkdir(mode=0o700)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    file = reference_build.paper_forward_cache_file(PAPER_YAML, DURATION, SAMPLE_DT, folder)
    file.symlink_to(victim)
    with pytest.warns(cache.CacheWarning, match="cannot open"):
        assert _same(_path(folder), truth)
    assert victim.read_text() == "precious"
    assert not file.is_symlink() and file.is_file()  # the link itself was replaced by the entry
    # the temporary names are random and opened O_EXCL|O_NOFOLLOW: a planted one is never used
    assert not list(folder.glob(".*.tmp"))


def test_an_entry_writable_by_others_is_refused(tmp_path, truth):
    folder = tmp_path / "c"
    _path(folder)
    (entry,) = folder.iterdir()
    entry.chmod(0o666)
    with pytest.warns(cache.CacheWarning, match="writable by group or others"):
        assert _same(_path(folder), truth)


def test_store_reports_a_full_disk_without_raising(tmp_path, monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(cache.np, "savez", full)
    with pytest.warns(cache.CacheWarning, match="No space left"):
        assert not cache.store(tmp_path / "c" / "x.npz", {"a": np.zeros(2)}, {"k": 1})
    assert list((tmp_path / "c").iterdir()) == []


# ------------------------------------------------------------------ recorder: allowed types


def test_message_class_imports_only_the_ros_wheels_packages(tmp_path, monkeypatch):
    from std_msgs.msg import String

    assert recorder_topics.message_class("std_msgs/msg/String") is String
    evil = tmp_path / "evil_pkg"
    (evil / "msg").mkdir(parents=True)
    (evil / "__init__.py").write_text("import os; os.environ['COOP_EVIL_IMPORTED'] = '1'\n")
    (evil / "msg" / "__init__.py").write_text("class X: pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("COOP_EVIL_IMPORTED", raising=False)
    for bad in (
        "evil_pkg/msg/X",
        "os/msg/X",
        "std_msgs/srv/X",
        "std_msgs/msg/__class__",
        "std_msgs/msg",
        "std_msgs/msg/a.b",
        "../x/msg/Y",
    ):
        with pytest.raises(recorder_topics.UnknownMessageTypeError):
            recorder_topics.message_class(bad)
    assert "COOP_EVIL_IMPORTED" not in os.environ and "evil_pkg" not in sys.modules
    assert {
        "std_msgs",
        "sensor_msgs",
        "geometry_msgs",
        "nav_msgs",
        "trajectory_msgs",
        "diagnostic_msgs",
        "std_srvs",
        "builtin_interfaces",
        "rosgraph_msgs",
        "rcl_interfaces",
    } <= recorder_topics.KNOWN_MESSAGE_PACKAGES


class _Logger:
    def __init__(self):
        self.warnings: list[str] = []

    def warning(self, text):
        self.warnings.append(text)

    def info(self, text):
        pass


class _Offer:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    history, depth = 1, 10


class _Node:
    """What BagRecorder uses of a node, with a graph of two topics."""

    def __init__(self):
        self.logger, self.subscribed = _Logger(), []

    def create_timer(self, *a, **k):
        return object()

    def destroy_timer(self, t):
        pass

    def get_topic_names_and_types(self):
        return [("/evil", ["evil_pkg/msg/X"]), ("/ok", ["std_msgs/msg/String"])]

    def get_publishers_info_by_topic(self, topic):
        return [type("Info", (), {"qos_profile": _Offer()})()]

    def get_logger(self):
        return self.logger

    def get_clock(self):
        return None

    def create_subscription(self, cls, topic, cb, qos, raw=False):
        self.subscribed.append(topic)
        return object()

    def destroy_subscription(self, s):
        pass


def test_the_recorder_skips_topics_of_unknown_packages_with_a_warning(tmp_path):
    node = _Node()
    with BagWriter(tmp_path / "b") as w:
        rec = bag_recorder.BagRecorder(node, w, {}, record_all=True)
        assert node.subscribed == ["/ok"] and "/evil" not in w.topics
        assert any("/evil" in m and "known ROS message package" in m for m in node.logger.warnings)
        rec.close()


# ------------------------------------------------------------------ recorder: the final count


def test_final_count_after_a_failed_write_is_what_is_on_disk(tmp_path, monkeypatch):
    real_open = open
    monkeypatch.setattr(
        bag_writer,
        "open",
        lambda p, mode="r", *a, **k: FillingFile(real_open(p, mode, *a, **k), 40_000)
        if "x" in mode
        else real_open(p, mode, *a, **k),
        raising=False,
    )
    w = BagWriter(tmp_path / "full", chunk_size=4000)
    w.add_topic("/a", "std_msgs/msg/Float64MultiArray")
    handed = {"/a": 0}
    with pytest.raises(RecordingError):
        for i in range(100_000):
            w.write("/a", b"\x00\x01\x00\x00" + bytes(96), i + 1)
            handed["/a"] += 1
    handed["/a"] += 1000  # the callbacks' count also had messages still in the chunk in progress
    monkeypatch.undo()
    final = bag_writer.final_counts(w, handed)
    from coop_dynamics.io.bag_reader import intact_topic_counts

    assert final == intact_topic_counts(w.mcap_path) and 0 < final["/a"] < handed["/a"] - 1000
    w2 = BagWriter(tmp_path / "fine")
    w2.add_topic("/a", "std_msgs/msg/Float64MultiArray")
    w2.close()
    assert bag_writer.final_counts(w2, {"/a": 0}) == {"/a": 0}
