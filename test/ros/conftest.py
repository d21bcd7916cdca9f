"""Fixtures for tests that start coop_dynamics processes and talk to them over ROS 2.

Every test in this folder gets the ``ros`` marker (test/conftest.py) and runs in its process's
own ROS domain. Typical use::

    from std_msgs.msg import Float64MultiArray

    def test_id_node_answers(start_node, ros_node):
        node = start_node('id_node', ros_args=['--params-file', str(params)])
        msgs, sub = ros_node.collect(Float64MultiArray, '/arm1/effort_commands')
        assert ros_node.wait_for_publisher(sub), node.describe()
        assert ros_node.wait_for(lambda: len(msgs) >= 10, timeout=10), node.describe()

Fixtures:
  start_node(executable_name, args=[...], ros_args=[...], parameters={...}, remappings={...},
             env={...}) -> NodeProcess     the INSTALLED executable, own session, output to files
  start_process(cmd, name=..., env=...) -> NodeProcess     any command, same handling
  launcher                                 the ProcessLauncher behind both
  ros_node                                 RosTestNode: rclpy context + node + executor
  install_prefix                           Path of the coop_dynamics install prefix
At teardown every started process gets SIGINT (process group), then SIGKILL after 10 s (then
``fastdds shm clean``); its output is printed, so a failing test shows it.
"""

from __future__ import annotations

import os
from pathlib import Path

import launch_utils
import pytest
from launch_utils import ProcessLauncher, RosTestNode

_IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes", "on")


def _rclpy_error() -> str | None:
    try:
        import rclpy  # noqa: F401

        return None
    except Exception as exc:  # noqa: BLE001
        return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else exc}"


_RCLPY_ERROR = _rclpy_error()

if _RCLPY_ERROR is not None and not _IN_CI:
    # Modules here may import rclpy at the top: skip them whole, with the reason, instead of
    # failing their import. In CI nothing is skipped: there rclpy must import.
    class _SkippedRosModule(pytest.Module):
        def collect(self):
            pytest.skip(
                f"rclpy is not importable ({_RCLPY_ERROR}); run scripts/test.sh, or "
                f"source scripts/env.sh and use the venv python"
            )

    def pytest_pycollect_makemodule(module_path, parent):
        return _SkippedRosModule.from_parent(parent, path=module_path)


@pytest.fixture
def install_prefix() -> Path:
    """The install prefix (``$COOP_INSTALL_PREFIX`` or ``<repo>/install/coop_dynamics``)."""
    return launch_utils.install_prefix()


@pytest.fixture
def launcher(tmp_path):
    """Process launcher of this test; stops (and reports) everything at teardown."""
    procs = ProcessLauncher(tmp_path / "processes")
    yield procs
    procs.stop_all()


@pytest.fixture
def start_node(launcher):
    """``start_node(executable_name, args=(), ros_args=(), *, parameters=None,
    remappings=None, env=None, name=None) -> NodeProcess``"""
    return launcher.start_node


@pytest.fixture
def start_process(launcher):
    """``start_process(cmd, *, name=None, env=None, cwd=None) -> NodeProcess``"""
    return launcher.start_process


@pytest.fixture
def ros_node(request):
    """An rclpy context + node (named after the test) + executor, shut down at teardown."""
    harness = RosTestNode(name="test_" + request.node.name)
    yield harness
    harness.shutdown()


# --- the installed id_node configuration (test_id_node, test_hardening_id_node, test_hardening_fuzz)


@pytest.fixture(scope="module")
def paper():
    """The installed config/paper.yaml (plant, reference, closed-loop and recorder tests)."""
    path = launch_utils.share_path("config", "paper.yaml")
    assert path.is_file(), f"{path} is not installed (run scripts/setup.sh)"
    return path


@pytest.fixture(scope="module")
def paths():
    """Installed config files (what the node reads): ``{'paper': paper.yaml, 'params': id_node.yaml}``."""
    paper = launch_utils.share_path("config", "paper.yaml")
    params = launch_utils.share_path("config", "id_node.yaml")
    assert paper.is_file() and params.is_file(), f"not installed: {paper}, {params} (run scripts/setup.sh)"
    return {"paper": paper, "params": params}


@pytest.fixture(scope="module")
def system(paths):
    """The installed paper system (modules with their own ``system`` fixture override it)."""
    from coop_dynamics.model.config import load_system

    return load_system(str(paths["paper"]))


@pytest.fixture(scope="module")
def defaults(paths):
    """The parameter values of the installed config/id_node.yaml."""
    import yaml

    from coop_dynamics.io.params_file import node_parameters

    return node_parameters(yaml.safe_load(paths["params"].read_text()), "/id_node")
