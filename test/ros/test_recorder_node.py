"""recorder_node as a process: exact recording of a 1 kHz reliable stream, SIGKILL + recover.

The recorder runs as its own process in its own session (so SIGINT/SIGKILL go to its process
group) in this test process's ROS domain. Until the installed executable exists it runs as
``python -m coop_dynamics.nodes.recorder_node``; with ``COOP_INSTALL_PREFIX`` set (and the
executable there) the installed ``lib/coop_dynamics/recorder_node`` is run instead: see
:func:`recorder_command`. Process helpers are local to this file for now.
"""

from __future__ import annotations

import array
import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosbags.rosbag2 import Reader as RosbagsReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from coop_dynamics.errors import RecordingError  # noqa: E402
from coop_dynamics.io import bag_reader, bag_recover  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[2]
TOPIC = "/arm1/joint_states"  # one of the recorder's default (system) topics
N = 2000
RATE_HZ = 1000.0


# ------------------------------------------------------------------------------------------
# process helpers (local for now; the shared harness is test/ros/conftest.py)
# ------------------------------------------------------------------------------------------


def recorder_command(ros_args: list[str]) -> list[str]:
    """The command that starts recorder_node: the installed executable when
    ``COOP_INSTALL_PREFIX`` names an install holding it, else the module from the source tree."""
    prefix = os.environ.get("COOP_INSTALL_PREFIX")
    if prefix:
        exe = Path(prefix) / "lib" / "coop_dynamics" / "recorder_node"
        if exe.is_file():
            return [str(exe), "--ros-args", *ros_args]
    return [sys.executable, "-m", "coop_dynamics.nodes.recorder_node", "--ros-args", *ros_args]


def domain_id() -> int:
    """This test process's ROS domain (test/conftest.py allocates one per process), else 60-90."""
    return int(os.environ.get("ROS_DOMAIN_ID") or 60 + os.getpid() % 31)


class Recorder:
    """A recorder_node process in its own session; output in files under ``log_dir``."""

    def __init__(self, ros_args: list[str], log_dir: Path) -> None:
        log_dir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ)
        # the wheels' bootstrap guard must not cross venvs (the installed executable may use another)
        env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
        env.update(
            ROS_DOMAIN_ID=str(domain_id()),
            ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
            ROS_LOG_DIR=str(log_dir / "ros_log"),
            PYTHONPATH=os.pathsep.join(p for p in (str(REPO_ROOT), env.get("PYTHONPATH", "")) if p),
            PYTHONUNBUFFERED="1",
        )
        self.out_path, self.err_path = log_dir / "stdout.txt", log_dir / "stderr.txt"
        self._out, self._err = open(self.out_path, "wb"), open(self.err_path, "wb")
        self.proc = subprocess.Popen(
            recorder_command(ros_args),
            env=env,
            stdout=self._out,
            stderr=self._err,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            cwd=log_dir,
        )

    def send(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass

    def wait(self, timeout: float = 30.0) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.send(signal.SIGKILL)
            self.proc.wait(10)
            raise AssertionError(f"recorder_node did not stop within {timeout} s\n{self.describe()}") from None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        self.send(sig)
        return self.wait(timeout)

    def describe(self) -> str:
        for f in (self._out, self._err):
            f.flush()
        return (
            f"--- recorder stdout ---\n{self.out_path.read_text(errors='replace')}"
            f"--- recorder stderr ---\n{self.err_path.read_text(errors='replace')}"
        )

    def close(self) -> None:
        if self.proc.poll() is None:
            self.send(signal.SIGKILL)
            self.proc.wait(10)
        self._out.close()
        self._err.close()


def clean_shm() -> None:
    """After a SIGKILL Fast DDS leaves shared-memory segments behind."""
    fastdds = Path(sys.executable).parent / "fastdds"
    if fastdds.exists():
        subprocess.run([str(fastdds), "shm", "clean"], capture_output=True, timeout=30)


@pytest.fixture
def ros():
    """Own rclpy context + node + executor in this process's domain."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id())
    node = rclpy.create_node("test_recorder_publisher", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


@pytest.fixture
def recorders(tmp_path):
    started: list[Recorder] = []

    def start(ros_args, name="recorder"):
        r = Recorder(ros_args, tmp_path / name)
        started.append(r)
        return r

    yield start
    for r in started:
        r.close()


def spin_until(executor, cond, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


def message(i: int) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = i // 1000, (i % 1000) * 1_000_000
    m.header.frame_id = "base"
    m.name = ["arm1_joint1", "arm1_joint2", "arm1_joint3"]
    m.position = [i * 1e-3, -i * 1e-3, float(i)]
    m.velocity = [0.5, 0.25, float(i % 7)]
    m.effort = [float(-i)] * 3
    return m


def canon(obj):
    """Decoded message (rclpy or rosbags object) -> plain nested values."""
    if hasattr(obj, "get_fields_and_field_types"):
        return {k: canon(getattr(obj, k)) for k in obj.get_fields_and_field_types()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: canon(getattr(obj, f.name)) for f in dataclasses.fields(obj) if not f.name.startswith("__")}
    if isinstance(obj, np.ndarray):
        return [canon(x) for x in obj.tolist()]
    if isinstance(obj, (list, tuple, array.array)):
        return [canon(x) for x in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj)
    if isinstance(obj, (np.integer, int)) and not isinstance(obj, bool):
        return int(obj)
    return obj


def publish_stream(node, executor, recorder: Recorder, n: int, *, stop_after: int | None = None):
    """Wait for the recorder's subscription, publish ``n`` messages at ~1 kHz (reliable,
    history deep enough to retransmit everything), and wait until all are acknowledged."""
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=n, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointState, TOPIC, qos)
    matched = spin_until(executor, lambda: pub.get_subscription_count() >= 1 or recorder.proc.poll() is not None, 20.0)
    assert matched and recorder.proc.poll() is None, recorder.describe()
    sent = []
    t0 = time.perf_counter()
    for i in range(n):
        if stop_after is not None and i == stop_after:
            break
        m = message(i)
        pub.publish(m)
        sent.append(m)
        next_t = t0 + (i + 1) / RATE_HZ
        while (dt := next_t - time.perf_counter()) > 0:
            time.sleep(min(dt, 0.001))
    if stop_after is None:
        assert pub.wait_for_all_acked(Duration(seconds=20)), recorder.describe()
    return pub, sent


# ------------------------------------------------------------------------------------------
# tests
# ------------------------------------------------------------------------------------------


@pytest.mark.timeout(180)
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_records_every_message_in_order(ros, recorders, tmp_path, stop_signal):
    node, executor = ros
    bag = tmp_path / "bag_exact"
    n = N if stop_signal == signal.SIGINT else 200
    # a latched reference published before the recorder exists (reference_node's convention)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ref_pub = node.create_publisher(MultiDOFJointTrajectory, "/object/reference", latched)
    reference = MultiDOFJointTrajectory()
    reference.joint_names = ["object"]
    reference.header.frame_id = "world"
    ref_pub.publish(reference)
    rec = recorders(["-p", f"output:={bag}"])
    _, sent = publish_stream(node, executor, rec, n)
    assert spin_until(executor, lambda: ref_pub.get_subscription_count() >= 1, 20.0), rec.describe()
    assert ref_pub.wait_for_all_acked(Duration(seconds=20))
    code = rec.stop(stop_signal)
    assert code == 0, rec.describe()

    got = list(bag_reader.read_messages(bag, topics=[TOPIC]))
    assert len(got) == n, rec.describe()
    assert [canon(m.data) for m in got] == [canon(m) for m in sent]
    times = [m.log_time_ns for m in got]
    assert times == sorted(times)
    # the folder opens with rosbags (strict CDR size check: received bytes are exact)
    store = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(bag) as r:
        assert r.message_count == n + 1  # and the reference
        conns = {c.topic: c for c in r.connections}
        assert conns[TOPIC].digest.startswith("RIHS01_")
        assert conns[TOPIC].ext.offered_qos_profiles[0].reliability.name == "RELIABLE"
        first = next(store.deserialize_cdr(raw, c.msgtype) for c, _, raw in r.messages(connections=[conns[TOPIC]]))
        assert canon(first) == canon(sent[0])
    info = bag_reader.bag_info(bag)
    assert info["topics"][TOPIC]["message_count"] == n
    # the latched message published before the recorder started was recorded too
    [ref] = list(bag_reader.read_messages(bag, topics=["/object/reference"]))
    assert canon(ref.data) == canon(reference)
    assert info["topics"]["/object/reference"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert set(info["topics"]) == {TOPIC, "/object/reference"}  # topics without publishers are not
    out = rec.describe()
    assert f"{TOPIC}: {n}" in out  # per-topic counts logged on close
    assert "Traceback" not in out


@pytest.mark.timeout(180)
def test_sigkill_then_recover(ros, recorders, tmp_path):
    node, executor = ros
    bag = tmp_path / "bag_killed"
    rec = recorders(["-p", f"output:={bag}", "-p", "flush_interval:=0.2"])
    try:
        _, sent = publish_stream(node, executor, rec, N, stop_after=1500)
        spin_until(executor, lambda: False, 0.5)  # let the recorder take and flush some more
        rec.send(signal.SIGKILL)
        assert rec.wait() == -signal.SIGKILL
    finally:
        clean_shm()
    assert not (bag / "metadata.yaml").exists()  # the recorder never got to close the bag
    with pytest.raises(RecordingError, match="recover"):
        list(bag_reader.read_bag(bag))

    fixed = tmp_path / "bag_fixed"
    result = bag_recover.recover(bag, fixed)
    assert result.message_count > 0, rec.describe()
    assert result.message_count <= len(sent)
    got = list(bag_reader.read_messages(fixed))
    assert len(got) == result.message_count
    # what was recovered is exactly the start of what was sent (completed chunks, in order)
    assert [canon(m.data) for m in got] == [canon(m) for m in sent[: len(got)]]
    with RosbagsReader(fixed) as r:
        assert r.message_count == result.message_count
        assert TOPIC in {c.topic for c in r.connections}


def test_bad_output_path_one_error_line(recorders, tmp_path):
    a_file = tmp_path / "not_a_folder"
    a_file.write_text("x")
    rec = recorders(["-p", f"output:={a_file / 'bag'}"], name="bad")
    code = rec.wait(60)
    err = rec.err_path.read_text()
    assert code != 0
    assert "Traceback" not in err and "Traceback" not in rec.out_path.read_text()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, rec.describe()
    assert str(a_file / "bag") in lines[0] and "Not a directory" in lines[0]


def test_topics_parameter_and_record_all(ros, recorders, tmp_path):
    """A topic outside the system's list is recorded with its discovered type; record_all
    picks up any other topic; hidden topics are not."""
    from std_msgs.msg import String, UInt32

    node, executor = ros
    bag = tmp_path / "bag_all"
    rec = recorders(["-p", f"output:={bag}", "-p", "topics:=[/custom/text]", "-p", "record_all:=true"])
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    text = node.create_publisher(String, "/custom/text", qos)
    other = node.create_publisher(UInt32, "/other/count", qos)
    hidden = node.create_publisher(UInt32, "/_hidden/count", qos)
    assert spin_until(
        executor, lambda: text.get_subscription_count() >= 1 and other.get_subscription_count() >= 1, 20.0
    ), rec.describe()
    for i in range(20):
        text.publish(String(data=f"hello {i}"))
        other.publish(UInt32(data=i))
        hidden.publish(UInt32(data=i))
    assert text.wait_for_all_acked(Duration(seconds=20)) and other.wait_for_all_acked(Duration(seconds=20))
    assert rec.stop() == 0, rec.describe()
    got = {}
    for m in bag_reader.read_messages(bag, topics=["/custom/text", "/other/count"]):
        got.setdefault(m.topic, []).append(m.data.data)
    assert got["/custom/text"] == [f"hello {i}" for i in range(20)]
    assert got["/other/count"] == list(range(20))
    topics = bag_reader.bag_info(bag)["topics"]
    assert not any(t.startswith("/_hidden") for t in topics)  # /rosout etc. may be there, as with `ros2 bag record -a`
    assert topics["/custom/text"]["type"] == "std_msgs/msg/String"
