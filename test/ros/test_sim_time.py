"""Every node on the plant's clock (issue 24 item 8): coop_team and the demo.

coop_team (with the plant, ``use_sim_time`` auto, markers on): every node but the plant reports
``use_sim_time`` true over its parameter service, the plant false (it makes /clock; its own timers pace the run);
id_node's /diagnostics and marker_node's markers are stamped in sim time; in the bag every receive time and every
header stamp is sim time (the run starts at 0 s: a wall-clock stamp, ~1.8e9 s, would be far beyond). The demo's
bag the same (its recorder and reference node were on wall time before).
"""

from __future__ import annotations

import json
import signal
import subprocess

import launch_utils
import pytest
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from coop_dynamics.io.bag_reader import read_messages

pytestmark = pytest.mark.ros
TIMEOUT = 60.0
#: s: beyond any sim time of these runs, far below any wall-clock stamp
SIM_BOUND = 1e6


def _stamp_s(s) -> float:
    return s.sec + s.nanosec * 1e-9


def _assert_sim_time_bag(bag) -> int:
    n, topics = 0, set()
    for m in read_messages(bag):
        assert m.log_time_ns < SIM_BOUND * 1e9, (m.topic, m.log_time_ns)
        header = getattr(m.data, "header", None)
        if header is not None:
            assert _stamp_s(header.stamp) < SIM_BOUND, (m.topic, header.stamp)
        if m.topic == "/clock":
            assert _stamp_s(m.data.clock) < SIM_BOUND
        n += 1
        topics.add(m.topic)
    assert (
        n > 300
        and {
            "/arm1/joint_states",
            "/arm1/effort_commands",
            "/object/state",
            "/clock",
            "/diagnostics",
            "/object/reference",
        }
        <= topics
    ), (n, sorted(topics))
    return n


@pytest.mark.timeout(200)
def test_coop_team_puts_every_node_on_the_plants_clock(tmp_path, ros_node):
    bag = tmp_path / "team_bag"
    exe = launch_utils.executable_path("coop_team")
    out = open(tmp_path / "coop_team.txt", "w")
    proc = subprocess.Popen(
        [str(exe), "--output", str(bag), "--markers"],
        stdout=out,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )

    def text() -> str:
        return (tmp_path / "coop_team.txt").read_text()

    try:
        markers, diag = [], []
        ros_node.create_subscription(MarkerArray, "/object/markers", markers.append, 10)
        ros_node.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: diag.extend(_stamp_s(m.header.stamp) for s in m.status if s.name == "/id_node: control"),
            50,
        )
        expected = {
            "recorder_node": True,
            "reference_node": True,
            "id_node": True,
            "marker_node": True,
            "plant_node": False,
        }
        for name, sim in expected.items():
            client = AsyncParameterClient(ros_node.node, name)
            assert ros_node.wait_for(client.services_are_ready, TIMEOUT), (name, text())
            future = client.get_parameters(["use_sim_time"])
            assert ros_node.wait_for(future.done, TIMEOUT), (name, text())
            assert future.result().values[0].bool_value is sim, (name, text())
        assert ros_node.wait_for(lambda: len(markers) >= 3 and len(diag) >= 2, TIMEOUT), (len(markers), diag, text())
        assert all(0.0 <= _stamp_s(m.markers[0].header.stamp) < SIM_BOUND for m in markers), [
            m.markers[0].header.stamp for m in markers
        ]
        assert all(t < SIM_BOUND for t in diag), diag
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
            out.close()
    assert proc.returncode == 0, text()[-4000:]
    assert "Traceback" not in text() and "use_sim_time" not in text(), text()[-4000:]
    _assert_sim_time_bag(bag)


@pytest.mark.timeout(300)
def test_the_demo_records_in_sim_time(tmp_path):
    exe = launch_utils.executable_path("demo")
    proc = subprocess.run(
        [
            str(exe),
            "--out",
            str(tmp_path),
            "--isolated",
            "--duration",
            "0.3",
            "--hold",
            "0.1",
            "--max-torque-ratio",
            "100",
            "--no-figures",
        ],
        capture_output=True,
        text=True,
        timeout=280,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    [run] = sorted(tmp_path.glob("run_*"))
    summary = json.loads((run / "summary.json").read_text())
    assert _assert_sim_time_bag(run / "bag") == sum(summary["bag_messages"].values())
