"""Bad configuration and bad parameters (issue 5), for every executable.

* A config file that cannot be read, is not YAML, holds a wrong type or a physically impossible
  system (a negative stall torque, a loop that does not close), or a ROS parameter file that
  cannot be read or parsed: every executable (id_node, plant_node, reference_node,
  recorder_node, demo, coop-dynamics) exits non-zero with exactly one line on stderr naming the
  file, and no traceback.
* Parameters set at runtime to invalid values are refused with a reason; the old value stays.
"""

from __future__ import annotations

import math
import subprocess
import time
from pathlib import Path

import launch_utils
import pytest
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402

TIMEOUT = 15.0
NODES = ("id_node", "plant_node", "reference_node", "recorder_node")


def _bad_configs(folder: Path) -> dict[str, Path]:
    paper = yaml.safe_load(launch_utils.share_path("config", "paper.yaml").read_text())
    files = {
        "missing": folder / "no_such_config.yaml",
        "not_yaml": folder / "broken.yaml",
        "wrong_type": folder / "wrong_type.yaml",
        "impossible": folder / "negative_torque.yaml",
        "open_loop": folder / "open_loop.yaml",
    }
    files["not_yaml"].write_text("name: broken\narms: [\n  {name: arm1\n")
    wrong = dict(paper, gravity="down")
    files["wrong_type"].write_text(yaml.safe_dump(wrong))
    impossible = yaml.safe_load(yaml.safe_dump(paper))
    impossible["arms"][0]["motors"][0]["stall_torque"] = -0.55
    files["impossible"].write_text(yaml.safe_dump(impossible))
    open_loop = yaml.safe_load(yaml.safe_dump(paper))
    open_loop["arms"][1]["base"]["xyz"][0] = 1.7
    files["open_loop"].write_text(yaml.safe_dump(open_loop))
    return files


def _command(exe: str, config: Path, tmp: Path) -> list[str]:
    path = str(launch_utils.executable_path(exe))
    if exe == "demo":
        return [
            path,
            "--config",
            str(config),
            "--out",
            str(tmp / "demo_out"),
            "--no-figures",
            "--no-record",
            "--isolated",
        ]
    if exe == "coop-dynamics":
        return [path, "simulate", "--config", str(config), "--duration", "0.01", "--out", str(tmp / "x.csv")]
    return [path, "--ros-args", "-p", f"config:={config}", "-p", f"output:={tmp / 'bag'}"]


def _run_all(commands: list[tuple[str, list[str]]], tmp: Path, parallel: int = 4) -> dict[str, tuple[int, str, str]]:
    """Run the commands, ``parallel`` at a time; name -> (return code, stdout, stderr)."""
    results: dict[str, tuple[int, str, str]] = {}
    pending = list(commands)
    running: list[tuple[str, subprocess.Popen, float]] = []
    while pending or running:
        while pending and len(running) < parallel:
            name, cmd = pending.pop(0)
            running.append(
                (
                    name,
                    subprocess.Popen(
                        cmd,
                        cwd=tmp,
                        stdin=subprocess.DEVNULL,
                        stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE,
                        text=True,
                        start_new_session=True,
                    ),
                    time.monotonic(),
                )
            )
        name, proc, started = running.pop(0)
        try:
            out, err = proc.communicate(timeout=max(1.0, 60.0 - (time.monotonic() - started)))
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            err += "\n(still running after 60 s: killed)"
        results[name] = (proc.returncode, out, err)
    return results


@pytest.mark.timeout(240)
def test_bad_config_and_parameter_files_one_line_and_non_zero_exit_for_every_executable(tmp_path):
    configs = _bad_configs(tmp_path)
    bad_params = tmp_path / "bad_params.yaml"
    bad_params.write_text("id_node:\n  ros__parameters: {kp: [1.0,\n")
    commands = []
    for exe in NODES + ("demo", "coop-dynamics"):
        for kind, path in configs.items():
            commands.append(((exe, kind, path), _command(exe, path, tmp_path)))
    for exe in NODES:
        for kind, path in (("params_not_yaml", bad_params), ("params_missing", tmp_path / "no_params.yaml")):
            commands.append(
                ((exe, kind, path), [str(launch_utils.executable_path(exe)), "--ros-args", "--params-file", str(path)])
            )
    results = _run_all(commands, tmp_path)
    problems = []
    for (exe, kind, path), (code, out, err) in results.items():
        lines = [line for line in err.splitlines() if line.strip()]
        what = f"{exe} with {kind} ({path.name}): exit {code}, stderr {lines!r}"
        if code == 0:
            problems.append(f"{what}: exit code 0")
        elif "Traceback" in out + err:
            problems.append(f"{what}: a traceback")
        elif len(lines) != 1 or "error" not in lines[0] or str(path) not in lines[0]:
            problems.append(f"{what}: not one error line naming the file")
    assert not problems, "\n".join(problems)
    # the line says what is wrong
    expected = {
        "missing": "cannot read",
        "not_yaml": "YAML",
        "wrong_type": "gravity",
        "impossible": "stall_torque",
        "open_loop": "does not close the loop",
        "params_not_yaml": "not valid YAML",
        "params_missing": "cannot read",
    }
    for (exe, kind, _path), (_code, _out, err) in results.items():
        assert expected[kind] in err, (exe, kind, err)


def test_bad_executor_choice_is_one_line_and_non_zero_exit(tmp_path):
    """COOP_ID_NODE_EXECUTOR / COOP_PLANT_EXECUTOR name the executor; a wrong name is refused."""
    import os

    for exe, var in (("id_node", "COOP_ID_NODE_EXECUTOR"), ("plant_node", "COOP_PLANT_EXECUTOR")):
        proc = subprocess.run(
            [str(launch_utils.executable_path(exe))],
            cwd=tmp_path,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=60,
            env={**os.environ, var: "multi"},
        )
        lines = [line for line in proc.stderr.splitlines() if line.strip()]
        assert proc.returncode != 0 and "Traceback" not in proc.stderr, (exe, proc.returncode, proc.stderr)
        assert len(lines) == 1 and f"{var}='multi'" in lines[0] and "events, single" in lines[0], (exe, lines)


# ------------------------------------------------------------------------------------------
class Params:
    """Get/set parameters of one node through its parameter services."""

    def __init__(self, ros_node, node: str, proc) -> None:
        self.ros, self.proc = ros_node, proc
        self.set_client = ros_node.create_client(SetParameters, f"/{node}/set_parameters")
        self.get_client = ros_node.create_client(GetParameters, f"/{node}/get_parameters")

    def wait(self) -> None:
        for c in (self.set_client, self.get_client):
            assert self.ros.wait_for_service(c, timeout=TIMEOUT), self.proc.describe()

    def set(self, name: str, value):
        req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=launch_utils.parameter_value(value))])
        return self.ros.call_service(self.set_client, req, timeout=TIMEOUT).results[0]

    def get(self, name: str):
        req = GetParameters.Request(names=[name])
        return launch_utils.plain_parameter(self.ros.call_service(self.get_client, req, timeout=TIMEOUT).values[0])


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def test_invalid_runtime_parameters_are_refused_with_a_reason_and_the_old_value_stays(start_node, ros_node, tmp_path):
    paper = launch_utils.share_path("config", "paper.yaml")
    procs = {
        "id_node": start_node("id_node", ros_args=["-p", f"config:={paper}"]),
        "reference_node": start_node("reference_node", parameters={"config": str(paper)}),
        "plant_node": start_node("plant_node", parameters={"config": str(paper), "lockstep": True}),
        "recorder_node": start_node("recorder_node", parameters={"output": str(tmp_path / "bag")}),
    }
    clients = {name: Params(ros_node, name, proc) for name, proc in procs.items()}
    for c in clients.values():
        c.wait()
    refusals = {
        "id_node": [
            ("distribution", "uniform", "distribution"),
            ("joint_weights", [1.0, 1.0], "joint_weights"),
            ("joint_weights", [1.0, -1.0, 1.0, 1.0, 1.0, 1.0], "joint_weights"),
            ("joint_weights", [1.0, math.nan, 1.0, 1.0, 1.0, 1.0], "joint_weights"),
            ("kp", math.nan, "kp"),
            ("kd", [1.0, 2.0], "kd"),
            ("kp", -5.0, "kp"),
            ("loop_tolerance", -1.0, "loop_tolerance"),
            ("loop_tolerance", math.inf, "loop_tolerance"),
            ("envelope_policy", "clip", "envelope_policy"),
            ("max_condition", 0.5, "max_condition"),
            ("on_invalid_input", "explode", "on_invalid_input"),
            ("input_timeout", 0.0, "input_timeout"),
            ("payload", "feather", "payload"),
            ("config", "/etc/hostname", "read-only"),
        ],
        "reference_node": [
            ("move_duration", -1.0, "move_duration"),
            ("displacement", [math.nan, 0.0, 0.0], "displacement"),
            ("sample_dt", 0.0, "sample_dt"),
            ("mode", "circle", "mode"),
        ],
        "plant_node": [("dt", 0.002, "read-only"), ("saturate", "yes", "read-only")],
        "recorder_node": [("output", str(tmp_path / "elsewhere"), "read-only"), ("qos_depth", 5.0, "read-only")],
    }
    for node, cases in refusals.items():
        c = clients[node]
        for name, bad, reason in cases:
            old = c.get(name)
            result = c.set(name, bad)
            assert not result.successful, f"{node}: {name} = {bad!r} was accepted"
            assert reason in result.reason, f"{node}: {name} = {bad!r} refused with {result.reason!r}"
            assert _same(c.get(name), old), f"{node}: {name} changed to {c.get(name)!r} (was {old!r})"
    # and good values still go through
    assert clients["id_node"].set("loop_tolerance", 0.002).successful
    assert clients["id_node"].set("envelope_policy", "saturate").successful
    assert clients["id_node"].get("envelope_policy") == "saturate"
    for proc in procs.values():
        proc.assert_running()
