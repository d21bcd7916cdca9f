"""The ROS test harness itself: isolated domains, process start/stop, waiting for matching.

These use small self-contained rclpy scripts (run with this venv's python) rather than the
package's nodes, so they hold whatever state the nodes are in.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import launch_utils
import pytest
from launch_utils import RosTestNode, allocate_domain_id, release_domain_id, sanitize_topic

pytestmark = pytest.mark.ros

# A talker: publishes "<prefix> <n> domain=<ROS_DOMAIN_ID>" every 50 ms on argv[1] until SIGINT.
TALKER = r"""
import os
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String


def main():
    topic, prefix = sys.argv[1], sys.argv[2]
    rclpy.init()
    node = rclpy.create_node('harness_talker')
    pub = node.create_publisher(String, topic, 10)
    count = [0]

    def tick():
        pub.publish(String(data=f'{prefix} {count[0]} domain={os.environ.get("ROS_DOMAIN_ID")}'))
        count[0] += 1

    node.create_timer(0.05, tick)
    print('talker up', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # SIGINT shut the context between two waits: rclpy 7.1.6 then fails to make the next wait set
        # (RCLError "the given context is not valid") instead of raising ExternalShutdownException, as the
        # package's nodes know (nodes._startup); a loaded machine makes that window wide enough to hit
        if rclpy.ok():
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'talker stopped after {count[0]} messages', flush=True)


main()
"""

MESSAGE = re.compile(r"^(?P<prefix>\w+) (?P<n>\d+) domain=(?P<domain>\d+)$")


def _topic(request) -> str:
    return "harness_" + sanitize_topic(request.node.name) + f"_{os.getpid()}"


def test_environment_is_isolated():
    domain = os.environ.get("ROS_DOMAIN_ID")
    assert domain is not None and domain.isdigit(), domain
    assert launch_utils.DOMAIN_ID_MIN <= int(domain) <= launch_utils.DOMAIN_ID_MAX
    assert int(domain) in launch_utils.held_domain_ids()
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert os.path.isdir(os.environ["ROS_LOG_DIR"])


def test_domain_ids_are_unique_across_processes(tmp_path):
    """What keeps two xdist workers (or two pytest runs) apart: a held id is never handed out
    again, neither in this process nor in another one."""
    mine = int(os.environ["ROS_DOMAIN_ID"])
    second = allocate_domain_id(start=mine)  # the search starts at our own, held, id
    try:
        assert second != mine
        code = (
            f"import sys; sys.path.insert(0, {str(launch_utils.REPO_ROOT / 'test' / 'ros')!r}); "
            f"import launch_utils; print(launch_utils.allocate_domain_id(start={mine}))"
        )
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
        ).stdout
        other = int(out.strip().splitlines()[-1])
        assert other not in (mine, second)
        assert launch_utils.DOMAIN_ID_MIN <= other <= launch_utils.DOMAIN_ID_MAX
    finally:
        release_domain_id(second)


def test_talker_process_is_heard(request, start_process, ros_node):
    topic = _topic(request)
    from std_msgs.msg import String

    msgs, sub = ros_node.collect(String, topic)
    talker = start_process([sys.executable, "-c", TALKER, topic, "hello"], name="talker")

    assert ros_node.wait_for_publisher(sub, 1, timeout=15), talker.describe()
    assert ros_node.wait_for(lambda: len(msgs) >= 5, timeout=10), talker.describe()

    parsed = [MESSAGE.match(m.data) for m in msgs]
    assert all(parsed), [m.data for m in msgs]
    assert {p["prefix"] for p in parsed} == {"hello"}
    assert {p["domain"] for p in parsed} == {os.environ["ROS_DOMAIN_ID"]}
    counts = [int(p["n"]) for p in parsed]
    assert counts == sorted(counts) and len(set(counts)) == len(counts)

    assert talker.stop() == 0, talker.describe()
    assert not talker.killed
    assert "talker stopped after" in talker.stdout(), talker.describe()


def test_other_domain_is_not_heard(request, start_process, ros_node):
    """A talker on the same topic in another domain reaches a listener there, not us."""
    topic = _topic(request)
    from std_msgs.msg import String

    other_domain = allocate_domain_id()
    other = None
    try:
        other = RosTestNode(name="other_domain_listener", domain_id=other_domain)
        theirs, their_sub = other.collect(String, topic)
        ours, our_sub = ros_node.collect(String, topic)

        intruder = start_process(
            [sys.executable, "-c", TALKER, topic, "intruder"], name="intruder", env={"ROS_DOMAIN_ID": str(other_domain)}
        )
        talker = start_process([sys.executable, "-c", TALKER, topic, "hello"], name="talker")

        assert other.wait_for(lambda: len(theirs) >= 3, timeout=15), intruder.describe()
        assert ros_node.wait_for(lambda: len(ours) >= 3, timeout=15), talker.describe()
        # more of ours while the intruder keeps talking
        assert ros_node.wait_for(lambda: len(ours) >= 10, timeout=10), talker.describe()

        assert {m.data.split()[0] for m in theirs} == {"intruder"}
        assert {m.data.split()[0] for m in ours} == {"hello"}
        assert our_sub.get_publisher_count() == 1
        assert their_sub.get_publisher_count() == 1
    finally:
        if other is not None:
            other.shutdown()
        release_domain_id(other_domain)


def test_stop_escalates_to_sigkill(start_process):
    stubborn = start_process(
        [
            sys.executable,
            "-c",
            "import signal, time\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            'print("up", flush=True)\n'
            "time.sleep(120)\n",
        ],
        name="stubborn",
    )
    assert stubborn.wait_for_output("up", timeout=30), stubborn.describe()
    rc = stubborn.stop(timeout=1.0)
    assert stubborn.killed
    assert rc == -signal.SIGKILL


def test_start_node_names_the_missing_executable(start_node):
    with pytest.raises(FileNotFoundError, match="scripts/setup.sh"):
        start_node("no_such_executable")


def test_installed_layout(install_prefix):
    """What colcon build installed (scripts/setup.sh): the six executables, the package
    marker, package.xml and the config files."""
    if not install_prefix.exists() and not os.environ.get("COOP_INSTALL_PREFIX"):
        pytest.skip(f"{install_prefix} not built: run scripts/setup.sh")
    lib = install_prefix / "lib" / "coop_dynamics"
    for exe in ("coop-dynamics", "id_node", "plant_node", "reference_node", "recorder_node", "demo"):
        path = lib / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    share = install_prefix / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "coop_dynamics").is_file()
    assert (share / "coop_dynamics" / "package.xml").is_file()
    assert (share / "coop_dynamics" / "config" / "paper.yaml").is_file()
