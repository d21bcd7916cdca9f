"""package.xml is rosdep-clean (issue 24): every import is declared, with a key rosdep resolves.

The imports of the installed code (coop_dynamics/, msg_adapters/, launch/) map to exec_depend keys, those
of the tests and benchmarks to test_depend keys (:data:`IMPORT_KEYS`); every key package.xml names must be
in ``test/rosdep_keys.yaml``, the snapshot of rosdistro's key lists (``scripts/rosdep_snapshot.py``), as a
rosdep key that resolves on Ubuntu or a package released in Jazzy. No network, no ROS.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAPSHOT = yaml.safe_load((Path(__file__).with_name("rosdep_keys.yaml")).read_text())
#: packages of this workspace (rosdep install --from-paths src --ignore-src takes them from the source tree)
WORKSPACE = ("coop_dynamics", "coop_dynamics_interfaces")

#: the rosdep key (or Jazzy package) of every third-party module imported anywhere
IMPORT_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "mcap": "mcap-ros2-support",  # no key of its own: the pip package mcap-ros2-support requires mcap
    "mcap_ros2": "mcap-ros2-support",
    "rosbags": "python3-rosbags-pip",
    "pytest": "python3-pytest",
    "hypothesis": "python3-hypothesis",
    "pinocchio": "pinocchio",
    "mujoco": "python3-mujoco-pip",
    "toppra": "python3-toppra-pip",
    "domain_coordinator": "domain_coordinator",
    # ROS packages: the module is the package
    **{
        name: name
        for name in (
            "rclpy",
            "rcl_interfaces",
            "builtin_interfaces",
            "rosgraph_msgs",
            "std_msgs",
            "sensor_msgs",
            "geometry_msgs",
            "trajectory_msgs",
            "nav_msgs",
            "diagnostic_msgs",
            "std_srvs",
            "lifecycle_msgs",
            "action_msgs",
            "unique_identifier_msgs",
            "visualization_msgs",
            "tf2_msgs",
            "launch",
            "launch_ros",
            "coop_dynamics_interfaces",
        )
    },
}
#: imported, deliberately not declared: optional extras without a rosdep key (dask, distributed, pyarrow: the
#: snapshot's not_found; bokeh has python3-bokeh-pip, useless without Dask), said in package.xml
UNDECLARED = {
    "dask": '`coop-dynamics study` (setup.py extras_require["study"])',
    "distributed": "the same",
    "pyarrow": "the same (--format parquet)",
    "bokeh": "the same (Dask's dashboard)",
    "cloudpickle": "Dask's serializer, in the study fault tests",
}
#: modules of the installed code that only the tests and benchmarks use (their imports are test_depends); the
#: test support outside the package is testing/ (scanned with the tests)
TEST_ONLY_MODULES: tuple[str, ...] = ()
#: local modules of test/ and benchmarks/ (imported by name from their folders)
LOCAL = re.compile(
    r"^(test_\w+|launch_utils|core_fixtures|msg_fixtures|bag_fixtures|kernel_fixtures|fakes|oracles|toppra_oracle|lean_pinocchio|_bench_\w+|testing|"
    r"bench_\w+|conftest)$"
)


def _depends() -> dict[str, set[str]]:
    root = ET.parse(ROOT / "package.xml").getroot()
    out: dict[str, set[str]] = {}
    for tag in ("depend", "build_depend", "buildtool_depend", "exec_depend", "test_depend", "build_export_depend"):
        out[tag] = {e.text.strip() for e in root.iter(tag) if e.text}
    return out


def _imports(places: tuple[str, ...], skip: tuple[str, ...] = ()) -> dict[str, set[str]]:
    """Third-party top-level modules imported by the .py files ``places`` (files or folders) -> the files."""
    found: dict[str, set[str]] = {}
    for place in places:
        for path in sorted((ROOT / place).rglob("*.py") if (ROOT / place).is_dir() else [ROOT / place]):
            rel = str(path.relative_to(ROOT))
            if rel in skip or "/build/" in rel:
                continue
            for node in ast.walk(ast.parse(path.read_text(), rel)):
                names = (
                    [a.name for a in node.names]
                    if isinstance(node, ast.Import)
                    else [node.module]
                    if isinstance(node, ast.ImportFrom) and not node.level and node.module
                    else []
                )
                for name in names:
                    top = name.split(".")[0]
                    if top in sys.stdlib_module_names or top in ("coop_dynamics", "msg_adapters") or LOCAL.match(top):
                        continue
                    found.setdefault(top, set()).add(rel)
    return found


RUNTIME = _imports(("coop_dynamics", "msg_adapters", "launch"), skip=TEST_ONLY_MODULES)
TESTS = _imports(("test", "testing", "benchmarks", "scripts", *TEST_ONLY_MODULES))


def _key_resolves(key: str) -> bool:
    return "ubuntu" in SNAPSHOT["rosdep_keys"].get(key, ()) or key in SNAPSHOT["jazzy_packages"]


def test_every_import_has_a_known_key():
    unknown = sorted((set(RUNTIME) | set(TESTS)) - set(IMPORT_KEYS) - set(UNDECLARED))
    where = {m: sorted(RUNTIME.get(m, set()) | TESTS.get(m, set()))[:3] for m in unknown}
    assert not unknown, f"imports with no rosdep key in IMPORT_KEYS (add the key, declare it in package.xml): {where}"


@pytest.mark.parametrize("module", sorted(set(RUNTIME) - set(UNDECLARED)))
def test_runtime_imports_are_exec_depends(module):
    deps = _depends()
    key = IMPORT_KEYS[module]
    assert key in deps["exec_depend"] | deps["depend"], (
        f"{module} (imported by {sorted(RUNTIME[module])[:3]}) needs <exec_depend>{key}</exec_depend> in package.xml"
    )


@pytest.mark.parametrize("module", sorted(set(TESTS) - set(UNDECLARED)))
def test_test_imports_are_declared(module):
    deps = _depends()
    key = IMPORT_KEYS[module]
    assert key in deps["test_depend"] | deps["exec_depend"] | deps["depend"], (
        f"{module} (imported by {sorted(TESTS[module])[:3]}) needs <test_depend>{key}</test_depend> in package.xml"
    )


@pytest.mark.parametrize("package_xml", ["package.xml", "coop_dynamics_interfaces/package.xml"])
def test_every_declared_key_exists(package_xml):
    root = ET.parse(ROOT / package_xml).getroot()
    keys = {
        e.text.strip()
        for tag in ("depend", "build_depend", "buildtool_depend", "exec_depend", "test_depend")
        for e in root.iter(tag)
        if e.text
    }
    bad = sorted(k for k in keys if k not in WORKSPACE and not _key_resolves(k))
    assert not bad, (
        f"{package_xml}: no rosdep key or Jazzy package (snapshot of ros/rosdistro "
        f"{SNAPSHOT['source']['commit'][:7]}, test/rosdep_keys.yaml): {bad}"
    )


def test_the_undeclared_have_no_key_indeed():
    """What package.xml leaves out for want of a key has none in the snapshot (else declare it)."""
    for name in ("example-robot-data", "python3-dask", "python3-distributed", "python3-pyarrow", "python3-mcap"):
        assert name in SNAPSHOT["not_found"], name
    assert "example-robot-data" not in {k for ks in _depends().values() for k in ks}


def test_the_check_can_fail():
    """A key that does not exist (the old example-robot-data) and an undeclared import are both caught."""
    assert not _key_resolves("example-robot-data") and not _key_resolves("ros-jazzy-example-robot-data")
    assert _key_resolves("python3-numpy") and _key_resolves("rclpy")
    assert "launch_ros" in RUNTIME and "launch/coop_team.launch.py" in RUNTIME["launch_ros"]


def test_install_doc_rosdep_lines_are_true():
    """The install guide's rosdep line (docs/installation.md, where the README links for a ROS install) names keys
    of package.xml only; its pip line only what has no key."""
    text = (ROOT / "docs" / "installation.md").read_text()
    rosdep = next(line for line in text.splitlines() if "rosdep install" in line)
    pip = next(line for line in text.splitlines() if line.startswith("pip install") and "rosdep" in line)
    deps = {k for ks in _depends().values() for k in ks}
    named = re.findall(r"[\w.-]+", rosdep.split("#", 1)[1]) if "#" in rosdep else []
    said = [w for w in named if w in IMPORT_KEYS.values() or w.startswith("python3-")]
    assert said and all(w in deps for w in said), (rosdep, said)
    wheels = pip.split("#", 1)[0].split()[2:]
    assert wheels and all(w.split("==")[0] in ("example-robot-data",) for w in wheels), pip
