"""Faults of the plant and the recorder (issue 5).

* plant_node: a numerical divergence forced by huge commands (non-finite state; speeds and energy
  beyond any physical run) stops the integration, is logged and reported ERROR on /diagnostics,
  nothing invalid is published, the node stays up and exits 1 when stopped.
* recorder_node: the disk fills up (a tiny tmpfs where ``mount`` works, and everywhere a file-size
  limit, which makes the writes fail as a full disk does): one clear error line naming the file
  and how to recover, exit 1, no traceback, and what was written is readable (every complete
  chunk, the first messages sent, in order).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys

import launch_utils
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402

from coop_dynamics.io import bag_reader, bag_recover  # noqa: E402
from msg_adapters import status_values  # noqa: E402

TIMEOUT = 15.0


class Plant:
    def __init__(self, ros_node, proc, arms=("arm1", "arm2")) -> None:
        self.ros, self.proc = ros_node, proc
        self.states: dict[str, list[JointState]] = {a: [] for a in arms}
        self.subs = [
            ros_node.create_subscription(JointState, f"/{a}/joint_states", self.states[a].append, 100) for a in arms
        ]
        self.diagnostics, sub = ros_node.collect(DiagnosticArray, "/diagnostics", 100)
        self.subs.append(sub)
        self.pubs = [ros_node.create_publisher(Float64MultiArray, f"/{a}/effort_commands", 10) for a in arms]

    def wait_connected(self) -> None:
        for sub in self.subs:
            assert self.ros.wait_for_publisher(sub, timeout=TIMEOUT), self.proc.describe()
        for pub in self.pubs:
            assert self.ros.wait_for_subscriber(pub, timeout=TIMEOUT), self.proc.describe()

    def error(self) -> dict | None:
        for arr in reversed(self.diagnostics):
            for st in arr.status:
                if st.name == "/plant_node: simulation" and st.level == b"\x02":
                    return dict(status_values(st), _message=st.message)
        return None


@pytest.mark.timeout(120)
@pytest.mark.parametrize("what", ["non-finite", "too-fast", "energy"])
def test_plant_divergence_stops_reports_and_publishes_nothing_invalid(start_node, ros_node, paper, what):
    """1e300 N m: the first step leaves the floats; 1e7 N m: the first step makes the joints
    spin at about 1.7e6 rad/s (refused by max_joint_speed, 1000 rad/s); the same with that limit
    lifted: the state is published (it is finite) and the energy balance check, run every
    diagnostics_period, stops the run."""
    magnitude, extra, reason = {
        "non-finite": (1e300, {}, "integration failed"),
        "too-fast": (1e7, {}, "exceeds max_joint_speed"),
        "energy": (1e7, {"max_joint_speed": 1e12}, "energy balance error"),
    }[what]
    proc = start_node(
        "plant_node", parameters={"config": str(paper), "lockstep": True, "diagnostics_period": 0.1, **extra}
    )
    plant = Plant(ros_node, proc)
    plant.wait_connected()
    assert ros_node.wait_for(lambda: all(plant.states.values()), TIMEOUT), proc.describe()
    tau = magnitude * np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    plant.pubs[0].publish(Float64MultiArray(data=tau[:3].tolist()))
    plant.pubs[1].publish(Float64MultiArray(data=tau[3:].tolist()))
    assert ros_node.wait_for(lambda: plant.error() is not None, TIMEOUT), proc.describe()
    error = plant.error()
    assert error["_message"].startswith("diverged: ") and reason in error["_message"], error
    assert "simulation stopped: " in proc.stderr() and reason in proc.stderr(), proc.describe()
    published = {a: len(s) for a, s in plant.states.items()}
    # nothing more after the divergence (a command does not step it again), every state finite
    reports = len(plant.diagnostics)
    plant.pubs[0].publish(Float64MultiArray(data=[0.0, 0.0, 0.0]))
    plant.pubs[1].publish(Float64MultiArray(data=[0.0, 0.0, 0.0]))
    # counted, not waited for: three more reports (one per diagnostics_period) come after the
    # commands were taken, and a step would have published its states before them
    assert ros_node.wait_for(lambda: len(plant.diagnostics) >= reports + 3, TIMEOUT), proc.describe()
    assert {a: len(s) for a, s in plant.states.items()} == published
    stamps = {m.header.stamp.nanosec for msgs in plant.states.values() for m in msgs}
    assert stamps == ({0, 1_000_000} if what == "energy" else {0}), stamps
    speed_limit = float(extra.get("max_joint_speed", 1000.0))
    for msgs in plant.states.values():
        for m in msgs:
            assert all(math.isfinite(v) for v in list(m.position) + list(m.velocity) + list(m.effort)), m
            assert max(abs(v) for v in m.velocity) <= speed_limit
    proc.assert_running()  # duration 0: it stays up, reporting ERROR every period
    assert ros_node.wait_for(
        lambda: sum(1 for arr in plant.diagnostics for st in arr.status if st.level == b"\x02") >= 3, TIMEOUT
    )
    assert proc.stop() == 1, proc.describe()
    assert "Traceback" not in proc.stderr() + proc.stdout()
    print(f"{what}: {error['_message']}")


def _recorder_command(exe: str, limit_bytes: int | None) -> list[str]:
    if limit_bytes is None:
        return [exe]
    # a file-size limit makes write() fail with EFBIG once the file would grow beyond it, as a full
    # disk does with ENOSPC (SIGXFSZ ignored, or it would kill the process instead)
    wrapper = (
        "import os, resource, signal, sys; "
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit_bytes}, {limit_bytes})); "
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN); os.execv(sys.argv[1], sys.argv[1:])"
    )
    return [sys.executable, "-c", wrapper, exe]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("how", ["file_size_limit", "tmpfs"])
def test_recorder_disk_full_one_clear_error_and_what_was_written_is_readable(start_process, ros_node, tmp_path, how):
    limit = 256 * 1024
    if how == "tmpfs":
        folder = tmp_path / "tiny"
        folder.mkdir()
        if (
            shutil.which("mount") is None
            or subprocess.run(
                ["mount", "-t", "tmpfs", "-o", f"size={limit}", "tmpfs", str(folder)], capture_output=True
            ).returncode
        ):
            pytest.skip("cannot mount a tmpfs here (the file-size-limit case covers a full disk)")
    else:
        folder = tmp_path
    try:
        bag = folder / "bag"
        exe = str(launch_utils.executable_path("recorder_node"))
        cmd = _recorder_command(exe, limit if how == "file_size_limit" else None) + [
            "--ros-args",
            "-p",
            f"output:={bag}",
            "-p",
            "topics:=[/big]",
            "-p",
            "chunk_size:=32768",
            "-p",
            "flush_interval:=0.2",
        ]
        proc = start_process(cmd, name=f"recorder_{how}")
        pub = ros_node.create_publisher(String, "/big", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        assert ros_node.wait_for_subscriber(pub, timeout=TIMEOUT), proc.describe()
        rng = np.random.default_rng(0)
        sent = []
        while proc.is_running() and len(sent) < 2000:
            text = f"{len(sent):05d} " + rng.bytes(1500).hex()  # hex: about 3 kB, little for zstd to squeeze
            pub.publish(String(data=text))
            sent.append(text)
            ros_node.wait_for(lambda: not proc.is_running(), 0.002)
        assert launch_utils.wait_for(lambda: not proc.is_running(), TIMEOUT), proc.describe()
        assert proc.returncode == 1, proc.describe()
        err = proc.stderr()
        assert "Traceback" not in err + proc.stdout(), proc.describe()
        errors = [line for line in err.splitlines() if line.startswith("recorder_node: error:")]
        assert len(errors) == 1, proc.describe()
        reason = "No space left on device" if how == "tmpfs" else "File too large"
        mcap = bag / "bag_0.mcap"
        assert str(mcap) in errors[0] and reason in errors[0], errors[0]
        assert f"coop-dynamics bag recover {mcap}" in errors[0], errors[0]
        # what was written before the failure reads back: the first messages sent, in order
        fixed = tmp_path / "recovered"
        result = bag_recover.recover(mcap, fixed)
        got = [m.data.data for m in bag_reader.read_messages(fixed)]
        assert result.message_count == len(got) >= 10, (result, len(sent))
        assert got == sent[: len(got)]
        print(f'{how}: {len(sent)} messages sent, recorder stopped with "{errors[0]}"; {len(got)} recovered')
    finally:
        if how == "tmpfs":
            subprocess.run(["umount", str(folder)], check=False, capture_output=True)


def test_plant_stopped_by_sigterm_while_stepping_exits_cleanly(start_node, ros_node, paper):
    """SIGTERM while the free-running plant publishes at 1 kHz: exit 0, no traceback (the signal
    shuts the context down under a publishing callback)."""
    import signal

    proc = start_node("plant_node", parameters={"config": str(paper)})
    plant = Plant(ros_node, proc)
    plant.wait_connected()
    assert ros_node.wait_for(lambda: min(len(s) for s in plant.states.values()) >= 200, TIMEOUT), proc.describe()
    proc.send_signal(signal.SIGTERM)
    assert launch_utils.wait_for(lambda: not proc.is_running(), TIMEOUT), proc.describe()
    assert proc.returncode == 0, proc.describe()
    assert "Traceback" not in proc.stderr() + proc.stdout(), proc.describe()
