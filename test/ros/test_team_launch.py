"""Start-up (issue 11): ``coop_team`` starts the four nodes as separate processes, recorder first,
and stops them all on Ctrl-C; the bag holds the run from state 0. The launch file for ROS
installs names the same executables and files (it cannot run here: no ros2 launch on PyPI)."""
from __future__ import annotations

import ast
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

import launch_utils

from coop_dynamics.io.bag_reader import bag_info  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _children(pid: int) -> list[int]:
    out = subprocess.run(['pgrep', '-P', str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


@pytest.mark.timeout(120)
def test_coop_team_runs_and_stops_on_ctrl_c(tmp_path):
    bag = tmp_path / 'team_bag'
    exe = launch_utils.executable_path('coop_team')
    proc = subprocess.Popen([str(exe), '--output', str(bag)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    lines = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        lines.append(line)
        if 'started plant_node' in line:
            break
    children = _children(proc.pid)
    assert len(children) == 4, lines
    assert [line.split()[2] for line in lines if line.startswith('coop_team: started')] == \
        ['recorder_node', 'reference_node', 'id_node', 'plant_node']  # recorder first
    assert launch_utils.wait_for(lambda: (bag / 'team_bag_0.mcap').exists(), 30), lines
    time.sleep(3.0)  # let the team run (the assertions below are on what was recorded meanwhile)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    text = ''.join(lines) + out
    assert proc.returncode == 0, text
    assert not [p for p in children if os.path.exists(f'/proc/{p}')], 'a node outlived coop_team'
    assert 'Traceback' not in text and '[FATAL]' not in text, text
    info = bag_info(bag)
    assert info['complete'], info
    counts = {t: v['message_count'] for t, v in info['topics'].items()}
    assert counts.get('/arm1/joint_states', 0) > 100 and counts.get('/arm1/effort_commands', 0) > 100, counts
    from coop_dynamics.io.bag_reader import read_messages

    first = next(m for m in read_messages(bag, ['/arm1/joint_states']))
    assert first.data.header.stamp.sec == 0 and first.data.header.stamp.nanosec == 0  # state 0 recorded


@pytest.mark.timeout(120)
def test_coop_team_publishes_the_robot_description_for_its_nodes(tmp_path):
    """``--robot-description FILE``: the launcher latches the URDF on /robot_description, the four nodes (own
    processes) build the arms of a ``source: robot_description`` config from it, and a short run records
    commands; a file that cannot be read is one line and exit 2, before any node starts."""
    config, urdf = launch_utils.robot_description_config(tmp_path)
    bag = tmp_path / 'team_bag'
    exe = launch_utils.executable_path('coop_team')
    proc = subprocess.run([str(exe), '--config', str(config), '--robot-description', str(urdf), '--output', str(bag),
                           '--duration', '0.3'], capture_output=True, text=True, timeout=100)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-4000:]
    assert 'Traceback' not in text and '[FATAL]' not in text, text[-4000:]
    info = bag_info(bag)
    counts = {t: v['message_count'] for t, v in info['topics'].items()}
    assert counts.get('/left/effort_commands', 0) > 100 and counts.get('/right/joint_states', 0) > 100, counts
    proc = subprocess.run([str(exe), '--config', str(config), '--robot-description', str(tmp_path / 'none.urdf')],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.startswith('coop_team: error: ') and 'none.urdf' in proc.stderr
    assert 'started' not in proc.stdout


def test_the_launch_file_names_installed_executables_and_files():
    source = (ROOT / 'launch' / 'coop_team.launch.py').read_text()
    tree = ast.parse(source)
    executables = {kw.value.value for node in ast.walk(tree) if isinstance(node, ast.Call)
                   for kw in node.keywords if kw.arg == 'executable'}
    assert executables == {'recorder_node', 'reference_node', 'id_node', 'plant_node'}
    for name in executables:
        assert launch_utils.executable_path(name).exists(), name
    assert launch_utils.share_path('launch', 'coop_team.launch.py').exists()
    for f in ('paper.yaml', 'id_node.yaml'):
        assert f"'{f}'" in source and (ROOT / 'config' / f).exists()
