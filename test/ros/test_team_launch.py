"""Start-up (issue 11): ``coop_team`` starts the four nodes as separate processes, recorder first,
and stops them all on Ctrl-C; the bag holds the run from state 0. The launch file for ROS
installs names the same executables and files (it cannot run here: no ros2 launch on PyPI)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import launch_utils
import pytest

from coop_dynamics.io.bag_reader import bag_info  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


@pytest.mark.timeout(120)
def test_coop_team_runs_and_stops_on_ctrl_c(tmp_path, ros_node):
    from std_msgs.msg import Float64MultiArray

    bag = tmp_path / "team_bag"
    commands, _ = ros_node.collect(Float64MultiArray, "/arm1/effort_commands")  # the team's answers, seen here too
    exe = launch_utils.executable_path("coop_team")
    proc = subprocess.Popen(
        [str(exe), "--output", str(bag)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        lines.append(line)
        if "started plant_node" in line:
            break
    children = _children(proc.pid)
    assert len(children) == 4, lines
    assert [line.split()[2] for line in lines if line.startswith("coop_team: started")] == [
        "recorder_node",
        "reference_node",
        "id_node",
        "plant_node",
    ]  # recorder first
    assert launch_utils.wait_for(lambda: (bag / "team_bag_0.mcap").exists(), 30), lines
    # the team runs: its first 200 steps answered (the bag's assertions below are on them)
    assert ros_node.wait_for(lambda: len(commands) >= 200, 60), (len(commands), lines)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    text = "".join(lines) + out
    assert proc.returncode == 0, text
    assert not [p for p in children if os.path.exists(f"/proc/{p}")], "a node outlived coop_team"
    assert "Traceback" not in text and "[FATAL]" not in text, text
    info = bag_info(bag)
    assert info["complete"], info
    counts = {t: v["message_count"] for t, v in info["topics"].items()}
    assert counts.get("/arm1/joint_states", 0) > 100 and counts.get("/arm1/effort_commands", 0) > 100, counts
    from coop_dynamics.io.bag_reader import read_messages

    first = next(m for m in read_messages(bag, ["/arm1/joint_states"]))
    assert first.data.header.stamp.sec == 0 and first.data.header.stamp.nanosec == 0  # state 0 recorded


@pytest.mark.timeout(120)
def test_coop_team_publishes_the_robot_description_for_its_nodes(tmp_path):
    """``--robot-description FILE``: the launcher latches the URDF on /robot_description, the four nodes (own
    processes) build the arms of a ``source: robot_description`` config from it, and a short run records
    commands; a file that cannot be read is one line and exit 2, before any node starts."""
    config, urdf = launch_utils.robot_description_config(tmp_path)
    bag = tmp_path / "team_bag"
    exe = launch_utils.executable_path("coop_team")
    proc = subprocess.run(
        [
            str(exe),
            "--config",
            str(config),
            "--robot-description",
            str(urdf),
            "--output",
            str(bag),
            "--duration",
            "0.3",
        ],
        capture_output=True,
        text=True,
        timeout=100,
    )
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-4000:]
    assert "Traceback" not in text and "[FATAL]" not in text, text[-4000:]
    info = bag_info(bag)
    counts = {t: v["message_count"] for t, v in info["topics"].items()}
    assert counts.get("/left/effort_commands", 0) > 100 and counts.get("/right/joint_states", 0) > 100, counts
    proc = subprocess.run(
        [str(exe), "--config", str(config), "--robot-description", str(tmp_path / "none.urdf")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stderr.startswith("coop_team: error: ") and "none.urdf" in proc.stderr
    assert "started" not in proc.stdout


def test_the_launch_file_is_installed_with_the_plan():
    """The launch file builds its nodes from the team plan (test/test_team_plan.py runs it against stand-ins of
    launch and launch_ros): installed, and every executable the plan names is installed."""
    from coop_dynamics.nodes.team_plan import team_plan

    assert launch_utils.share_path("launch", "coop_team.launch.py").exists()
    source = (ROOT / "launch" / "coop_team.launch.py").read_text()
    assert "team_plan" in source and "ARGUMENTS" in source
    for spec in team_plan({}, launch_utils.share_path()).nodes:
        assert launch_utils.executable_path(spec.executable).exists(), spec.executable
        assert all(Path(p).is_file() for p in spec.parameters if isinstance(p, str)), spec


CONFIGS = (
    "paper.yaml",
    "three_arm_planar.yaml",
    "spatial_box.yaml",
    "urdf_two_arms.yaml",
    "two_pandas.yaml",
    "two_ur5.yaml",
)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("config", CONFIGS)
def test_coop_team_runs_every_shipped_robot_and_records(tmp_path, config):
    """Issue 24 item 2: the launcher with each shipped config starts the team (the parameter files hold nothing
    per-system: the old id_node.yaml's 6 joint_weights made id_node exit 1 for the 5 others) and records commands
    for every arm, every node on the plant's clock."""
    from coop_dynamics.model.config import load_system

    path = launch_utils.share_path("config", config)
    assert path.is_file(), path
    system = load_system(str(path))
    bag = tmp_path / "team_bag"
    exe = launch_utils.executable_path("coop_team")
    proc = subprocess.run(
        [str(exe), "--config", str(path), "--output", str(bag), "--duration", "0.15"],
        capture_output=True,
        text=True,
        timeout=110,
    )
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-4000:]
    assert "Traceback" not in text and "[FATAL]" not in text and "use_sim_time" not in text, text[-4000:]
    counts = {t: v["message_count"] for t, v in bag_info(bag)["topics"].items()}
    for arm in system.arms:
        assert counts.get(f"/{arm.name}/effort_commands", 0) >= 100, (arm.name, counts)
        assert counts.get(f"/{arm.name}/joint_states", 0) >= 100, (arm.name, counts)
    assert counts.get("/object/reference") == 1 and counts.get("/clock", 0) >= 100, counts


@pytest.mark.timeout(120)
def test_coop_team_in_a_namespace_with_a_params_file(tmp_path):
    """namespace moves every topic but /clock and /diagnostics (the recorder follows); params_file reaches every node
    (a /**/id_node key only id_node); a file keyed for another node name is named in a WARN (rcl ignores it)."""
    import yaml

    from coop_dynamics.io.bag_reader import read_messages
    from msg_adapters import status_values

    mine = tmp_path / "mine.yaml"
    mine.write_text(yaml.safe_dump({"/**/id_node": {"ros__parameters": {"distribution": "optimal"}}}))
    old = tmp_path / "old_style.yaml"
    old.write_text(yaml.safe_dump({"id_node": {"ros__parameters": {"kp": 1.0}}}))
    bag = tmp_path / "team_bag"
    exe = launch_utils.executable_path("coop_team")
    proc = subprocess.run(
        [
            str(exe),
            "--namespace",
            "team1",
            "--params-file",
            str(mine),
            "--output",
            str(bag),
            "--duration",
            "0.6",
            "--",
            "--params-file",
            str(old),
        ],
        capture_output=True,
        text=True,
        timeout=110,
    )
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-4000:]
    assert f"--params-file {old}: no key applies to this node /team1/id_node" in text, text[-4000:]
    counts = {t: v["message_count"] for t, v in bag_info(bag)["topics"].items()}
    assert counts.get("/team1/arm1/effort_commands", 0) >= 100 and "/arm1/effort_commands" not in counts, counts
    assert counts.get("/team1/object/reference") == 1 and counts.get("/clock", 0) >= 100, counts
    distributions = {
        status_values(s).get("distribution")
        for m in read_messages(bag, ["/diagnostics"])
        for s in m.data.status
        if s.name.endswith("/id_node: control")
    }
    assert distributions == {"optimal"}, distributions


@pytest.mark.timeout(120)
def test_coop_team_without_the_recorder_runs_to_its_duration(tmp_path):
    """--no-record: the team runs and stops after --duration (it froze in state 0: the plant waited for an
    /object/state subscriber, and only the recorder is one)."""
    exe = launch_utils.executable_path("coop_team")
    proc = subprocess.run([str(exe), "--no-record", "--duration", "0.2"], capture_output=True, text=True, timeout=100)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "reached t = " in text, text[-4000:]
    assert "Traceback" not in text and "[FATAL]" not in text, text[-4000:]
