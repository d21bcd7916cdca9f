"""The installed ``demo`` executable (the README's first command) runs end to end and leaves its products.

Short runs keep CI fast: the paper's example, and the two URDF 6-joint arms carrying a box
(the spatial case through the nodes).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import launch_utils
import pytest

from coop_dynamics.io.bag_reader import bag_info

pytestmark = [pytest.mark.ros]


def _run_demo(tmp_path: Path, *args: str) -> dict:
    exe = launch_utils.executable_path("demo")
    proc = subprocess.run(
        [str(exe), "--out", str(tmp_path), "--isolated", *args], capture_output=True, text=True, timeout=240
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    runs = sorted(tmp_path.glob("run_*"))
    assert len(runs) == 1, proc.stdout
    summary = json.loads((runs[0] / "summary.json").read_text())
    summary["_stdout"] = proc.stdout
    summary["_run"] = runs[0]
    return summary


@pytest.mark.timeout(300)
def test_demo_paper_example(tmp_path):
    # the 0.3 s move asks up to 2.14 x stall of arm2_joint1: beyond the default guard (the lockstep run would
    # stop there: test_demo_stops_with_a_reason_when_id_node_refuses), so the old 100
    s = _run_demo(tmp_path, "--duration", "0.3", "--hold", "0.1", "--max-torque-ratio", "100")
    out = s["_stdout"]
    for text in ("object tracking error", "dynamic load carrying capacity", "zero_internal", "optimal", "left behind"):
        assert text in out, out
    # the exact model: 2.0e-5 m / 9.8e-5 rad on this run; ~5x that (a wrong mass fails)
    assert s["tracking"]["position_max_m"] < 1e-4 and s["tracking"]["orientation_max_rad"] < 5e-4, s["tracking"]
    cap = s["capacity"]
    assert set(cap) == {"zero_internal", "optimal"}
    # a 0.3 s move is fast for 0.55 N m motors: whatever is feasible, optimal carries at least as much
    if cap["zero_internal"]["feasible"]:
        assert cap["optimal"]["feasible"]
        assert cap["optimal"]["capacity_kg"] >= cap["zero_internal"]["capacity_kg"]
    else:
        assert cap["zero_internal"]["reason"]
    info = bag_info(s["_run"] / "bag")
    assert info["complete"]
    counts = {t: v["message_count"] for t, v in info["topics"].items()}
    # every state (0.4 s at 1 ms) and id_node's answer to each, the last one included
    for topic in (
        "/arm1/joint_states",
        "/arm2/joint_states",
        "/object/state",
        "/clock",
        "/arm1/effort_commands",
        "/arm2/effort_commands",
        "/object/internal_wrench",
    ):
        assert counts[topic] == 401, (topic, counts)
    figures = sorted(p.name for p in (s["_run"] / "figures").glob("*.png"))
    assert figures == ["envelopes.png", "joints.png", "object.png", "torque_norm_cost.png", "torques.png"]


@pytest.mark.timeout(300)
def test_demo_stops_with_a_reason_when_id_node_refuses(tmp_path):
    """Issue 25: a refused state is not answered (nothing repeated), so a lockstep plant waits there; the
    demo says so in one line instead of waiting for its timeout."""
    exe = launch_utils.executable_path("demo")
    proc = subprocess.run(
        [str(exe), "--out", str(tmp_path), "--isolated", "--duration", "0.3", "--hold", "0.1", "--no-figures"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 1, proc.stdout + proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert "the closed loop stopped in state" in last and "non_physical_torque" in last, last


@pytest.mark.timeout(300)
def test_demo_urdf_spatial_arms(tmp_path):
    config = launch_utils.share_path("config", "urdf_two_arms.yaml")
    s = _run_demo(tmp_path, "--config", str(config), "--duration", "0.1", "--hold", "0.02", "--no-figures")
    # a 0.1 s move: the exact model tracks to 2.2e-4 m / 1.1e-3 rad; ~5x that
    assert s["tracking"]["position_max_m"] < 1e-3 and s["tracking"]["orientation_max_rad"] < 5e-3, s["tracking"]
    assert bag_info(s["_run"] / "bag")["complete"]


@pytest.mark.timeout(300)
def test_demo_with_the_urdf_on_robot_description(tmp_path):
    """A config whose arms take their URDF from robot_description: the demo publishes the file given with
    --robot-description latched on /robot_description, and every node builds its arms from it; without the
    file, one line naming the option, before anything starts."""
    config, urdf = launch_utils.robot_description_config(tmp_path)
    s = _run_demo(
        tmp_path / "run",
        "--config",
        str(config),
        "--robot-description",
        str(urdf),
        "--duration",
        "0.1",
        "--hold",
        "0.02",
        "--no-figures",
    )
    # as test_demo_urdf_spatial_arms (the same arms from the file): the exact model tracks to 2.2e-4 m
    assert s["tracking"]["position_max_m"] < 1e-3 and s["tracking"]["orientation_max_rad"] < 5e-3, s["tracking"]
    assert bag_info(s["_run"] / "bag")["complete"]
    exe = launch_utils.executable_path("demo")
    proc = subprocess.run(
        [str(exe), "--config", str(config), "--out", str(tmp_path / "none"), "--isolated"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "--robot-description FILE" in proc.stderr and "arms[0].urdf.source" in proc.stderr, proc.stderr


def test_demo_bad_config_is_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("arms: [1, 2\n")
    exe = launch_utils.executable_path("demo")
    proc = subprocess.run(
        [str(exe), "--config", str(bad), "--out", str(tmp_path), "--isolated"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert "bad.yaml" in proc.stderr
