"""Set-up shared by every test process (the pytest controller and each xdist worker).

Runs when pytest imports this file, i.e. before any test module and before any rclpy.init():

- sys.path: the repository root first (in-process tests import the source tree, not a stale
  install), then test/ and test/ros/ so helper modules import by name (``import launch_utils``).
- ROS isolation, exported so that started processes inherit it:
  ``ROS_DOMAIN_ID`` unique to this process (1..101, held with a lock file, see
  launch_utils.allocate_domain_id), ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``,
  ``ROS_LOG_DIR`` a private temporary folder (removed at the end unless COOP_KEEP_ROS_LOGS=1).
- ``FASTRTPS_DEFAULT_PROFILES_FILE``: a Fast DDS profile written into ROS_LOG_DIR that announces
  participants every 0.5 s instead of 3 s, so a late joiner is discovered in about 1.5 s at
  worst instead of 3.8 s (measured). Not set if the variable is already set, or if
  COOP_TEST_FASTDDS_PROFILE=0.
- ``MPLBACKEND=Agg`` (no display), a Hypothesis profile without deadlines (2 shared cores).
- The ``ros`` marker: added to every test under test/ros/; such tests are skipped with the
  reason when rclpy cannot be imported — except in CI (``CI=true``), where they run and fail.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

TEST_DIR = Path(__file__).resolve().parent
REPO_ROOT = TEST_DIR.parent
ROS_TEST_DIR = TEST_DIR / "ros"

for _path in (ROS_TEST_DIR, TEST_DIR, REPO_ROOT):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

import launch_utils  # noqa: E402  (needs the sys.path entry above; imports no ROS)

from testing.processes import isolate_ros  # noqa: E402

# --- ROS isolation, before anything can call rclpy.init() -----------------------------------
# The wheels' interpreter bootstrap guard must not leak into processes of another venv; within
# this venv the inherited value is right, so it is left alone here (scripts/env.sh clears it).
ROS_DOMAIN_ID = launch_utils.allocate_domain_id()
ROS_LOG_DIR = tempfile.mkdtemp(prefix=f"coop_dynamics_ros_log_{os.getpid()}_")
isolate_ros(ROS_DOMAIN_ID, ROS_LOG_DIR)  # (the benchmarks' isolation too: testing.processes)

FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- coop_dynamics tests (test/conftest.py): faster participant announcements -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="coop_dynamics_test" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""
_inherited_profile = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE")
if os.environ.get("COOP_TEST_FASTDDS_PROFILE", "1") != "0" and (
    not _inherited_profile or _inherited_profile == os.environ.get("_COOP_TEST_FASTDDS_PROFILE_FILE")
):
    # (an xdist worker inherits the controller's file: it writes its own into its own log dir)
    _profile = Path(ROS_LOG_DIR) / "fastdds_test_profile.xml"
    _profile.write_text(FASTDDS_PROFILE)
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(_profile)
    os.environ["_COOP_TEST_FASTDDS_PROFILE_FILE"] = str(_profile)
os.environ.setdefault("MPLBACKEND", "Agg")
if not os.environ.get("HOME"):
    os.environ["ROS_HOME"] = os.environ.get("ROS_HOME") or ROS_LOG_DIR

IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes", "on")

try:  # a Hypothesis profile fit for 2 shared cores: no per-example deadline
    from hypothesis import settings as _hypothesis_settings

    _hypothesis_settings.register_profile("coop", deadline=None, print_blob=True)
    _hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "coop"))
except ImportError:  # pragma: no cover - hypothesis is in requirements/test.txt
    pass


_UNKNOWN = object()
_RCLPY_ERROR: object = _UNKNOWN


def rclpy_import_error() -> str | None:
    """None if rclpy imports, else the error text (cached)."""
    global _RCLPY_ERROR
    if _RCLPY_ERROR is _UNKNOWN:
        try:
            import rclpy  # noqa: F401

            _RCLPY_ERROR = None
        except Exception as exc:  # noqa: BLE001 - any failure means "no ROS here"
            _RCLPY_ERROR = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else exc}"
    return _RCLPY_ERROR  # type: ignore[return-value]


def pytest_report_header(config):
    return (
        f"coop_dynamics: ROS_DOMAIN_ID={ROS_DOMAIN_ID} (controller; each xdist worker holds "
        f"its own), install prefix {launch_utils.install_prefix()}"
    )


def pytest_collection_modifyitems(config, items):
    ros_marker = pytest.mark.ros
    for item in items:
        if ROS_TEST_DIR in Path(item.path).resolve().parents:
            item.add_marker(ros_marker)
    error = rclpy_import_error()
    if error is None or IN_CI:
        return
    skip = pytest.mark.skip(
        reason=f"rclpy is not importable ({error}); run scripts/test.sh, or source "
        f"scripts/env.sh and use the venv python"
    )
    for item in items:
        if item.get_closest_marker("ros") is not None:
            item.add_marker(skip)


def pytest_unconfigure(config):
    if os.environ.get("COOP_KEEP_ROS_LOGS") != "1":
        shutil.rmtree(ROS_LOG_DIR, ignore_errors=True)
