"""The team plan (issue 24, item 2): one plan behind ``coop_team`` and ``launch/coop_team.launch.py`` that starts
any shipped robot: the arguments, the parameter sources and their order, the ``/**:`` parameter files. The launch
file itself runs here against stand-ins of ``launch``/``launch_ros`` that record the actions it returns."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import pytest
import yaml

from coop_dynamics.control.settings import PARAMETERS
from coop_dynamics.io.params_file import key_matches, node_parameters, unmatched_files
from coop_dynamics.model.config import load_system
from coop_dynamics.nodes.team_plan import ARGUMENTS, TeamError, namespace_of, team_plan

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted(
    p.name for p in (ROOT / "config").glob("*.yaml") if p.stem not in ("id_node", "plant_node", "reference_node")
)


def _merged(spec, fqn):
    """The parameters a node gets from its plan's sources, later ones winning (rcl's and launch_ros' order)."""
    out = {}
    for source in spec.parameters:
        data = (
            yaml.safe_load(Path(source).read_text())
            if isinstance(source, str)
            else {"/**": {"ros__parameters": source}}
        )
        out.update(node_parameters(data, fqn))
    return out


def test_the_shipped_configs_are_the_systems():
    assert {
        "paper.yaml",
        "two_pandas.yaml",
        "two_ur5.yaml",
        "three_arm_planar.yaml",
        "spatial_box.yaml",
        "urdf_two_arms.yaml",
    } <= set(CONFIGS)


@pytest.mark.parametrize("config", CONFIGS)
def test_every_shipped_config_gets_its_own_defaults(config):
    """Under the plan id_node's parameters hold nothing of another system: joint_weights and payload are the
    config's (the 6 joint_weights of the old id_node.yaml made id_node exit for the 5 other systems)."""
    path = ROOT / "config" / config
    plan = team_plan({"config": str(path), "namespace": "/team1"}, ROOT)
    assert [n.executable for n in plan.nodes] == ["recorder_node", "reference_node", "id_node", "plant_node"]
    id_node = plan.nodes[2]
    values = _merged(id_node, "/team1/id_node")
    assert values["config"] == str(path) and values["use_sim_time"] is True
    assert "joint_weights" not in values and "payload" not in values
    system = load_system(str(path))
    defaults = {p.name: p.default(system) for p in PARAMETERS}
    assert len(defaults["joint_weights"]) == system.dof
    plant = _merged(plan.nodes[3], "/team1/plant_node")
    assert plant["lockstep"] is True and plant["use_sim_time"] is False and plant["wait_for_subscribers"] == 2


def test_parameter_sources_run_shipped_wiring_user_explicit(tmp_path):
    user = tmp_path / "mine.yaml"
    user.write_text(
        yaml.safe_dump(
            {
                "/**/id_node": {"ros__parameters": {"kp": 25.0, "distribution": "bounded"}},
                "/**": {"ros__parameters": {"use_sim_time": True}},
            }
        )
    )
    plan = team_plan({"params_file": str(user), "distribution": "optimal", "plant": "false", "record": "false"}, ROOT)
    assert [n.executable for n in plan.nodes] == ["reference_node", "id_node"]
    idn = plan.nodes[1]
    assert idn.parameters[0] == str(ROOT / "config" / "id_node.yaml") and idn.parameters[2] == str(user)
    values = _merged(idn, "/id_node")
    assert values["kp"] == 25.0  # the user's file over the shipped one
    assert values["distribution"] == "optimal"  # the argument given over the user's file
    assert values["use_sim_time"] is True  # the user's file over the plan (auto: no plant, wall time)
    assert plan.use_sim_time is False and not plan.notes
    ref = _merged(plan.nodes[0], "/reference_node")
    assert "kp" not in ref and ref["use_sim_time"] is True


def test_use_sim_time_follows_the_plant():
    assert team_plan({}, ROOT).use_sim_time is True
    assert team_plan({"plant": "false"}, ROOT).use_sim_time is False
    plan = team_plan({"plant": "false", "use_sim_time": "true"}, ROOT)
    assert plan.use_sim_time and "publish /clock" in plan.notes[0]
    assert all(
        _merged(n, f"/{n.executable}")["use_sim_time"] is (n.executable != "plant_node")
        for n in team_plan({}, ROOT).nodes
    )


def test_without_the_recorder_the_plant_does_not_wait():
    """coop_team --no-record froze in state 0: the plant waited for an /object/state subscriber only the recorder is."""
    plant = team_plan({"record": "false"}, ROOT).nodes[-1]
    assert plant.executable == "plant_node" and _merged(plant, "/plant_node")["wait_for_subscribers"] == 0


def test_id_node_takes_joint_states_reliably_beside_the_lockstep_plant():
    """One state lost on a best-effort reader stops a lockstep run (the plant waits for its answer): with the plant,
    id_node's joint_state_qos is reliable; on a real robot the node's default."""

    def idn(args):
        return _merged(next(n for n in team_plan(args, ROOT).nodes if n.executable == "id_node"), "/id_node")

    assert idn({})["joint_state_qos"] == "reliable"
    assert idn({"plant": "false"})["joint_state_qos"] == "sensor_data"  # the shipped id_node.yaml's


def test_markers_are_optional_and_on_the_plants_clock():
    """Issue 24 items 7, 8: markers:=true adds marker_node (after id_node, before the plant), with the team's config
    and sim time; off by default."""
    assert "marker_node" not in [n.executable for n in team_plan({}, ROOT).nodes]
    plan = team_plan(
        {"markers": "true", "namespace": "team1", "config": str(ROOT / "config" / "two_pandas.yaml")}, ROOT
    )
    assert [n.executable for n in plan.nodes] == [
        "recorder_node",
        "reference_node",
        "id_node",
        "marker_node",
        "plant_node",
    ]
    marker = _merged(plan.nodes[3], "/team1/marker_node")
    assert marker["use_sim_time"] is True and marker["config"].endswith("two_pandas.yaml")
    assert plan.nodes[3].namespace == "/team1"
    assert (
        _merged(team_plan({"markers": "true", "plant": "false"}, ROOT).nodes[3], "/marker_node")["use_sim_time"]
        is False
    )


@pytest.mark.parametrize(
    "args, named",
    [
        ({"config": "/no/such.yaml"}, "config: /no/such.yaml: no such file"),
        ({"params_file": "/"}, "params_file: /: not a regular file"),
        ({"robot_description": "/no/robot.urdf"}, "robot_description: /no/robot.urdf: no such file"),
        ({"namespace": "team 1"}, "namespace: 'team 1': not a ROS namespace"),
        ({"namespace": "/1team"}, "namespace"),
        ({"plant": "maybe"}, "plant: 'maybe': use true or false"),
        ({"use_sim_time": "yes please"}, "use_sim_time"),
        ({"duration": "long"}, "duration: 'long': not a number"),
        ({"duration": "-1"}, "duration"),
        ({"frobnicate": "1"}, "unknown argument(s) frobnicate"),
    ],
)
def test_bad_arguments_are_named(args, named):
    with pytest.raises(TeamError) as info:
        team_plan(args, ROOT)
    assert named in str(info.value)


def test_a_bad_params_file_is_named(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("- a list\n")
    with pytest.raises(TeamError, match="params_file: .*must hold a mapping"):
        team_plan({"params_file": str(bad)}, ROOT)


def test_namespaces():
    assert namespace_of("") == "" and namespace_of("/") == "" and namespace_of("team1") == "/team1"
    assert namespace_of("/a/b_2") == "/a/b_2"
    for bad in ("/a/", "/a//b", "a-b", "/a/2b"):
        with pytest.raises(TeamError):
            namespace_of(bad)


def test_parameter_file_keys_match_as_rcl_matches():
    assert key_matches("/**", "/team1/id_node") and key_matches("/**", "/id_node")
    assert key_matches("id_node", "/id_node") and not key_matches("id_node", "/team1/id_node")
    assert key_matches("/**/id_node", "/team1/id_node") and key_matches("/**/id_node", "/id_node")
    assert key_matches("/team1/*", "/team1/id_node") and not key_matches("/team1/*", "/team1/a/id_node")
    assert not key_matches("/**/id_node", "/team1/id_node2")
    lines = unmatched_files(
        [("old.yaml", {"id_node": {"ros__parameters": {}}}), ("new.yaml", {"/**": {}})], "/team1/id_node"
    )
    assert len(lines) == 1 and lines[0].startswith("--params-file old.yaml: no key applies to this node /team1/id_node")


def test_shipped_parameter_files_use_any_node_keys():
    for name in ("id_node", "plant_node", "reference_node"):
        data = yaml.safe_load((ROOT / "config" / f"{name}.yaml").read_text())
        assert list(data) == ["/**"], name
        assert node_parameters(data, f"/team1/{name}") == data["/**"]["ros__parameters"]


class _Recorded:
    """A stand-in for a launch action or substitution: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stub_launch(monkeypatch, values):
    """``launch`` and ``launch_ros`` stand-ins: LaunchConfiguration(name).perform(ctx) is ``values`` or the
    declared default; FindPackageShare is the source tree (its config/ is what share/coop_dynamics/config holds)."""
    declared = {}

    class DeclareLaunchArgument(_Recorded):
        def __init__(self, name, default_value="", description=""):
            super().__init__(name, default_value=default_value, description=description)
            declared[name] = default_value

    class LaunchConfiguration(_Recorded):
        def perform(self, context):
            return values.get(self.args[0], declared[self.args[0]])

    class FindPackageShare(_Recorded):
        def perform(self, context):
            return str(ROOT)

    modules = {
        "launch": {"LaunchDescription": lambda entities: list(entities)},
        "launch.actions": {
            "DeclareLaunchArgument": DeclareLaunchArgument,
            "LogInfo": _Recorded,
            "OpaqueFunction": _Recorded,
        },
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
        "launch_ros.actions": {"Node": _Recorded},
        "launch_ros.substitutions": {"FindPackageShare": FindPackageShare},
    }
    for name, attrs in modules.items():
        monkeypatch.setitem(sys.modules, name, types.SimpleNamespace(**attrs))
    return declared


def _launch(monkeypatch, values):
    declared = _stub_launch(monkeypatch, values)
    scope: dict = {}
    exec(compile((ROOT / "launch" / "coop_team.launch.py").read_text(), "coop_team.launch.py", "exec"), scope)
    entities = scope["generate_launch_description"]()
    assert set(declared) == set(ARGUMENTS)
    opaque = [e for e in entities if "function" in e.kwargs]
    assert len(opaque) == 1
    return opaque[0].kwargs["function"](object())


def test_the_launch_file_starts_the_plans_nodes(monkeypatch, tmp_path):
    urdf = ROOT / "config" / "urdf" / "arm6.urdf"
    values = {
        "config": str(ROOT / "config" / "two_pandas.yaml"),
        "namespace": "team1",
        "plant": "false",
        "robot_description": str(urdf),
    }
    actions = _launch(monkeypatch, values)
    nodes = [a.kwargs for a in actions if "executable" in a.kwargs]
    assert [n["executable"] for n in nodes] == ["robot_state_publisher", "recorder_node", "reference_node", "id_node"]
    assert all(n["namespace"] == "/team1" for n in nodes)
    assert nodes[0]["parameters"][0]["robot_description"] == urdf.read_text()
    plan = team_plan(values, ROOT)
    for node, spec in zip(nodes[1:], plan.nodes):
        assert node["package"] == "coop_dynamics" and node["parameters"] == list(spec.parameters)
    assert nodes[3]["parameters"][0] == str(ROOT / "config" / "id_node.yaml")
    assert _merged(plan.nodes[2], "/team1/id_node")["use_sim_time"] is False  # no plant: wall time


def test_the_launch_file_refuses_a_bad_argument_by_name(monkeypatch):
    with pytest.raises(TeamError, match="namespace"):
        _launch(monkeypatch, {"namespace": "a b"})
