"""Real robot arms: two Franka Pandas and two UR5s from ``example-robot-data``, against Pinocchio.

``config/two_pandas.yaml`` and ``config/two_ur5.yaml`` name their URDF by package
(``package://example-robot-data/...``, resolved through the install prefixes by
:func:`coop_dynamics.model.urdf.resolve_package_uri`). Pinocchio builds its own models from the same
files (``pin.buildModelFromUrdf``: its URDF parser, its fixed-joint merging; the Panda's finger
joints locked at 0 by ``pin.buildReducedModel``), each placed at the config's base pose, and
checks our numpy reference:

* each arm: mass matrix (``pin.crba``), bias (``pin.rnea`` at zero acceleration = -Re_m),
  end-effector pose, Jacobian and J-dot q-dot, at states near the initial one;
* the closed chain (both arms welded to the box, ``pin.constraintDynamics``): forward dynamics
  (ddq, grasp wrenches, object acceleration) at loop-closing states, and both inverse dynamics
  (zero_internal, optimal): their torques, put through Pinocchio's constrained forward dynamics,
  give the motion back;
* the configs themselves: the loop closes, each arm's Jacobian is well conditioned, the joints
  are inside their URDF limits, the flanges face each other, the constant torques hold still.

The oracle needs Pinocchio and the example-robot-data package: without them this file fails
(it does not skip). Tolerances are a few times the errors measured (printed with ``-s``).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import oracles  # noqa: E402

from coop_dynamics.dynamics.closed_chain import forward_dynamics  # noqa: E402
from coop_dynamics.dynamics.gibbs_appell import arm_dynamics  # noqa: E402
from coop_dynamics.dynamics.simulation import simulate  # noqa: E402
from coop_dynamics.errors import ConfigError  # noqa: E402
from coop_dynamics.load.inverse import inverse_dynamics  # noqa: E402
from coop_dynamics.model.config import load_system, system_from_dict  # noqa: E402
from coop_dynamics.model.kinematics import arm_frames, end_effector_jacobian, loop_closure_error  # noqa: E402
from coop_dynamics.model.urdf import package_prefixes, read_urdf_chain, resolve_package_uri  # noqa: E402

pytestmark = pytest.mark.oracle

CONFIG = Path(__file__).resolve().parent.parent / "config"
PANDA = "package://example-robot-data/robots/panda_description/urdf/panda.urdf"
UR5 = "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"


@dataclass(frozen=True)
class Spec:
    """What a config must hold, written here independently of it."""

    config: str
    uri: str
    base_link: str
    tip_link: str
    joints: tuple[str, ...]  # the URDF's arm joints, base to tip


SPECS = {
    "two_pandas": Spec(
        "two_pandas.yaml", PANDA, "panda_link0", "panda_hand_tcp", tuple(f"panda_joint{i}" for i in range(1, 8))
    ),
    "two_ur5": Spec(
        "two_ur5.yaml",
        UR5,
        "base_link",
        "tool0",
        ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"),
    ),
}
CASES = list(SPECS)
PREFIXES = ("left_", "right_")

# Tolerances, relative to max(1, |Pinocchio's value|): 5-10 times the largest error measured
# over the states below (printed by the tests with -s; Pandas / UR5s): arms 8e-16 / 1.4e-15,
# closed chain 8.7e-14 / 8.9e-15, inverse dynamics through Pinocchio 1.6e-15 / 5.5e-15.
TOL_ARM = 1e-14
TOL_CHAIN = 5e-13
TOL_ID = 5e-14


def assert_close(actual, expected, tol: float, what: str) -> float:
    """assert |actual - expected| <= tol * max(1, |expected|_inf); return the relative error."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != {expected.shape}"
    err = float(np.max(np.abs(actual - expected)))
    scale = max(1.0, float(np.max(np.abs(expected))))
    assert err <= tol * scale, f"{what}: max error {err:.3g} > {tol:g} * {scale:.3g}"
    return err / scale


@pytest.fixture(scope="module", params=CASES)
def case(request):
    spec = SPECS[request.param]
    return request.param, spec, load_system(CONFIG / spec.config)


# --------------------------------------------------------------------------- Pinocchio from the URDF


def _se3(rotation, position) -> pin.SE3:
    return pin.SE3(np.array(rotation, float), np.array(position, float))


def urdf_arm_model(spec: Spec, prefix: str) -> pin.Model:
    """``pin.buildModelFromUrdf`` of the spec's file, reduced to its arm joints (others locked at 0), names prefixed."""
    full = pin.buildModelFromUrdf(str(resolve_package_uri(spec.uri)))
    lock = [full.getJointId(n) for n in full.names[1:] if n not in spec.joints]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    assert tuple(model.names[1:]) == spec.joints and model.nq == model.nv == len(spec.joints), (
        "every arm joint is a 1-DOF revolute joint in Pinocchio"
    )
    for i in range(1, model.njoints):
        model.names[i] = prefix + model.names[i]
    for i in range(1, model.nframes):  # unique frame names for two arms in one model
        frame = model.frames[i]
        frame.name = prefix + frame.name
        model.frames[i] = frame
    return model


def place(model: pin.Model, arm_model: pin.Model, base_link: str, base: pin.SE3) -> pin.Model:
    """``arm_model`` appended to ``model`` with its ``base_link`` frame at ``base`` in the world."""
    data = arm_model.createData()
    pin.framesForwardKinematics(arm_model, data, pin.neutral(arm_model))
    root_in_base = data.oMf[arm_model.getFrameId(base_link)].inverse()  # the URDF root in base_link's frame
    return pin.appendModel(model, arm_model, 0, base * root_in_base)


def arm_oracle_model(system, spec: Spec, k: int) -> tuple[pin.Model, int]:
    """Pinocchio model of arm k alone, base at the config's pose; its tip frame id."""
    arm, prefix = system.arms[k], PREFIXES[k]
    model = place(
        pin.Model(), urdf_arm_model(spec, prefix), prefix + spec.base_link, _se3(arm.base_rotation, arm.base_position)
    )
    model.gravity.linear = np.asarray(system.gravity, float)
    return model, model.getFrameId(prefix + spec.tip_link)


def urdf_closed_chain(system, spec: Spec) -> oracles.ClosedChainOracle:
    """The closed chain in Pinocchio from the URDF models (what ``oracles.closed_chain_model`` builds from link data).

    The box hangs from arm 1's last joint at its grasp; arm 2's tip frame * grasp is welded to it
    by a 6-D constraint. The grasps (box frame in each tip frame) are the config's, derived from
    the initial configuration by coop_dynamics: Pinocchio's own kinematics must then close the
    loop at the initial angles (``test_configs_close_the_loop_in_pinocchio``).
    """
    model = pin.Model()
    for k, arm in enumerate(system.arms):
        model = place(
            model,
            urdf_arm_model(spec, PREFIXES[k]),
            PREFIXES[k] + spec.base_link,
            _se3(arm.base_rotation, arm.base_position),
        )
    assert tuple(model.names[1:]) == system.joint_names
    ee_frames = [model.getFrameId(p + spec.tip_link) for p in PREFIXES]
    last = [model.frames[f].parentJoint for f in ee_frames]
    grasps = [
        model.frames[f].placement * _se3(arm.grasp_rotation, arm.grasp_position)
        for f, arm in zip(ee_frames, system.arms)
    ]  # box frame in each arm's last joint frame
    model.appendBodyToJoint(
        last[0], pin.Inertia(system.obj.mass, np.zeros(3), np.asarray(system.obj.inertia, float)), grasps[0]
    )
    obj_frame = model.addFrame(pin.Frame("object", last[0], grasps[0], pin.FrameType.OP_FRAME))
    model.gravity.linear = np.asarray(system.gravity, float)
    constraints = pin.StdVec_RigidConstraintModel()
    for k in range(1, len(system.arms)):
        cm = pin.RigidConstraintModel(
            pin.ContactType.CONTACT_6D, model, last[k], grasps[k], last[0], grasps[0], pin.LOCAL
        )
        cm.name = f"weld_{system.arms[k].name}"
        constraints.append(cm)
    datas = pin.StdVec_RigidConstraintData()
    for cm in constraints:
        datas.append(cm.createData())
    data = model.createData()
    pin.initConstraintDynamics(model, data, constraints, datas)
    return oracles.ClosedChainOracle(
        system, model, data, ee_frames, obj_frame, constraints, datas, pin.ProximalSettings(1e-14, 1e-10, 50), last
    )


def closed_states(system, oracle, count: int, seed: int, spread: float = 0.1):
    """Loop-closing (q, dq, tau) near the initial configuration: q0 perturbed and projected by Pinocchio."""
    return oracles.closed_states(
        system, oracle, count, seed, spread, velocity_scale=0.5, tau_offset=system.constant_torques, tau_scale=2.0
    )


@pytest.fixture(scope="module")
def chain_oracle(case):
    name, spec, system = case
    return urdf_closed_chain(system, spec)


# --------------------------------------------------------------------------- package:// URIs


def test_package_uri_resolves_into_the_wheels_share_folder():
    path = resolve_package_uri(PANDA)
    assert path.is_file() and path.parts[-6:] == (
        "share",
        "example-robot-data",
        "robots",
        "panda_description",
        "urdf",
        "panda.urdf",
    )
    assert any(path.is_relative_to(p) for p in package_prefixes())
    # the Python API takes the URI too
    assert read_urdf_chain(UR5, "base_link", "tool0").source == str(resolve_package_uri(UR5))


def test_ament_prefix_path_comes_first(tmp_path, monkeypatch):
    """A prefix on AMENT_PREFIX_PATH (ament index marker + share/<pkg>) wins over sys.prefix and cmeel.prefix."""
    prefix = tmp_path / "install"
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / "example-robot-data").write_text("")
    target = prefix / "share" / "example-robot-data" / "robots" / "x.urdf"
    target.parent.mkdir(parents=True)
    target.write_text("<robot name='x'/>")
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([str(prefix), str(tmp_path / "elsewhere")]))
    assert package_prefixes()[:2] == [prefix, tmp_path / "elsewhere"]
    assert resolve_package_uri("package://example-robot-data/robots/x.urdf") == target
    # the first prefix holding the package is the package: ROS does not look further for the file
    with pytest.raises(
        ConfigError,
        match=r"package 'example-robot-data' \(found in prefix .*install\) has no file "
        r"'robots/panda_description/urdf/panda.urdf'",
    ):
        resolve_package_uri(PANDA)


def _pandas_dict(file: str) -> dict:
    d = yaml.safe_load((CONFIG / "two_pandas.yaml").read_text())
    d["arms"][0]["urdf"]["file"] = file
    return d


def test_an_unknown_package_is_a_config_error_naming_it_and_the_prefixes(monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", "/opt/nowhere")
    with pytest.raises(ConfigError) as info:
        system_from_dict(_pandas_dict("package://nope/x.urdf"), source="sys.yaml")
    text = str(info.value)
    assert text.startswith("sys.yaml: arms[0].urdf.file: ") and "package 'nope' not found" in text
    assert "/opt/nowhere" in text and sys.prefix in text, text
    with pytest.raises(
        ConfigError,
        match=r"arms\[0\]\.urdf\.file: .*package 'example-robot-data' .*has no file "
        r"'robots/panda_description/urdf/nope.urdf'",
    ):
        system_from_dict(_pandas_dict("package://example-robot-data/robots/panda_description/urdf/nope.urdf"))
    for bad in ("package://", "package://nope", "package://nope/"):
        with pytest.raises(ConfigError, match=r"arms\[0\]\.urdf\.file: .*must name a package and a file"):
            system_from_dict(_pandas_dict(bad))
    with pytest.raises(ConfigError, match="must be a package://"):
        resolve_package_uri("/abs/path.urdf")


# --------------------------------------------------------------------------- the configs


def test_configs_load_the_arm_joints_and_urdf_motors(case):
    name, spec, system = case
    chain = read_urdf_chain(spec.uri, spec.base_link, spec.tip_link)
    assert chain.joint_names == spec.joints
    assert system.joint_names == tuple(p + j for p in PREFIXES for j in spec.joints)
    assert [a.dof for a in system.arms] == [len(spec.joints)] * 2
    assert system.workspace == "spatial" and system.gravity.tolist() == [0.0, 0.0, -9.81]
    assert 2.0 <= system.obj.mass <= 5.0
    for arm in system.arms:
        assert [(m.stall_torque, m.no_load_speed) for m in arm.motors] == list(zip(chain.effort, chain.velocity))
    # inside the URDF limits, well clear of them where they are finite
    lo, hi = np.tile(chain.lower, 2), np.tile(chain.upper, 2)
    margin = np.minimum(system.initial_positions - lo, hi - system.initial_positions)
    assert np.all(margin > np.radians(30)), np.degrees(margin)


def test_configs_close_the_loop_with_the_flanges_facing_each_other(case):
    name, spec, system = case
    q0 = system.initial_positions
    assert loop_closure_error(system, q0) < 1e-12
    frames = [arm_frames(arm, q0[sl]) for arm, sl in zip(system.arms, system.arm_slices)]
    conds = [np.linalg.cond(end_effector_jacobian(f)) for f in frames]
    print(f"\n{name}: Jacobian condition numbers at q0 {[round(float(c), 3) for c in conds]}")
    assert all(c < 50 for c in conds)
    (p1, r1), (p2, r2) = [(f.ee_position, f.ee_rotation) for f in frames]
    line = (p2 - p1) / np.linalg.norm(p2 - p1)
    assert_close(r1[:, 2], line, 1e-8, "arm 1's tool z axis points at arm 2's tool")
    assert_close(r2[:, 2], -line, 1e-8, "arm 2's tool z axis points at arm 1's tool")
    assert abs(line[2]) < 1e-8, "the tools face each other horizontally"


def test_configs_close_the_loop_in_pinocchio(case, chain_oracle):
    """The grasps coop_dynamics derived close the loop in Pinocchio's kinematics of the URDF too."""
    name, spec, system = case
    res = oracles.constraint_residual(chain_oracle, system.initial_positions)
    print(f"\n{name}: Pinocchio loop residual at q0 {np.max(np.abs(res)):.2g}")
    assert np.max(np.abs(res)) < 1e-12


def test_constant_torques_hold_the_chain_at_rest(case):
    name, spec, system = case
    zero = np.zeros(system.dof)
    hold = inverse_dynamics(system, system.initial_positions, zero, zero, "zero_internal").tau
    assert_close(system.constant_torques, hold, 1e-8, f"{name}: constant torques = zero-internal ID at rest")
    fd = forward_dynamics(system, system.initial_positions, zero, system.constant_torques)
    assert np.max(np.abs(fd.ddq)) < 1e-6
    run = simulate(system, None, 0.05, 1e-3)
    assert np.max(np.abs(run.q - system.initial_positions)) < 1e-8


# --------------------------------------------------------------------------- each arm


def test_arms_match_pinocchio_from_the_urdf(case):
    """I_m = crba, -Re_m = rnea(q, dq, 0), EE pose, J_m, Jdot dq at 3 states near q0, per arm."""
    name, spec, system = case
    rng = np.random.default_rng(3)
    worst = 0.0
    for k, (arm, sl) in enumerate(zip(system.arms, system.arm_slices)):
        model, ee = arm_oracle_model(system, spec, k)
        what = f"{name} arm {k + 1}"
        for _ in range(3):
            q = system.initial_positions[sl] + rng.normal(0.0, 0.2, arm.dof)
            dq = rng.normal(0.0, 1.0, arm.dof)
            ours = arm_dynamics(arm, q, dq, system.gravity)
            ref = oracles.arm_oracle(model, ee, q, dq)
            worst = max(
                worst,
                assert_close(ours.inertia, ref.inertia, TOL_ARM, f"{what}: mass matrix"),
                assert_close(-ours.remaining, ref.bias, TOL_ARM, f"{what}: bias (rnea, ddq = 0)"),
                assert_close(ours.frames.ee_position, ref.ee_position, TOL_ARM, f"{what}: EE position"),
                assert_close(ours.frames.ee_rotation, ref.ee_rotation, TOL_ARM, f"{what}: EE rotation"),
                assert_close(ours.jacobian, ref.jacobian, TOL_ARM, f"{what}: J_m"),
                assert_close(ours.jdot_qdot, ref.jdot_qdot, TOL_ARM, f"{what}: Jdot dq"),
            )
    print(f"\n{name}: arms vs Pinocchio, largest relative error {worst:.2g}")


# --------------------------------------------------------------------------- the closed chain


def test_closed_chain_matches_pinocchio_constraint_dynamics(case, chain_oracle):
    """ddq, grasp wrenches and the box's acceleration equal pin.constraintDynamics' (KKT) answer."""
    name, spec, system = case
    worst = 0.0
    for q, dq, tau in closed_states(system, chain_oracle, 4, 12):
        ours = forward_dynamics(system, q, dq, tau)
        ref = oracles.closed_chain_dynamics(chain_oracle, q, dq, tau)
        worst = max(
            worst,
            assert_close(ours.ddq, ref.ddq, TOL_CHAIN, f"{name}: ddq"),
            assert_close(ours.grasp_wrenches, ref.grasp_wrenches, TOL_CHAIN, f"{name}: grasp wrenches"),
            assert_close(ours.object_acceleration, ref.object_acceleration, TOL_CHAIN, f"{name}: box acceleration"),
        )
    print(f"\n{name}: closed chain vs Pinocchio, largest relative error {worst:.2g}")


@pytest.mark.parametrize("method", ["zero_internal", "optimal"])
def test_inverse_dynamics_torques_reproduce_the_motion_in_pinocchio(case, chain_oracle, method):
    """Torques for a loop-consistent motion (Pinocchio's ddq under random torques) give that ddq back in Pinocchio."""
    name, spec, system = case
    worst = 0.0
    for q, dq, tau in closed_states(system, chain_oracle, 3, 21):
        ddq = oracles.closed_chain_dynamics(chain_oracle, q, dq, tau).ddq
        ours = inverse_dynamics(system, q, dq, ddq, method).tau
        back = oracles.closed_chain_dynamics(chain_oracle, q, dq, ours)
        worst = max(worst, assert_close(back.ddq, ddq, TOL_ID, f"{name}: {method} torques through Pinocchio"))
    print(f"\n{name}: {method} inverse dynamics through Pinocchio, largest relative error {worst:.2g}")


# --------------------------------------------------------------------------- robot_description text


def _from_robot_description(config: str) -> dict:
    """The config with every arm's ``urdf: {file: ...}`` replaced by ``source: robot_description``."""
    d = yaml.safe_load((CONFIG / config).read_text())
    for arm in d["arms"]:
        arm["urdf"].pop("file")
        arm["urdf"]["source"] = "robot_description"
    return d


@pytest.mark.parametrize("name", sorted(SPECS))
def test_a_config_with_the_urdf_text_equals_the_file_config(name):
    """`urdf: {source: robot_description}` + the URDF's text gives the system of `file:` (same
    links, masses, inertias, motors, grasps; the same inverse dynamics at a random state)."""
    spec = SPECS[name]
    text = resolve_package_uri(spec.uri).read_text()
    from_text = system_from_dict(_from_robot_description(spec.config), "sys.yaml", robot_description=text)
    from_file = load_system(CONFIG / spec.config)
    assert from_text.joint_names == from_file.joint_names
    for a, b in zip(from_text.arms, from_file.arms):
        assert a.motors == b.motors
        np.testing.assert_array_equal(a.grasp_position, b.grasp_position)
        for la, lb in zip(a.links, b.links):
            assert la.mass == lb.mass and la.joint_name == lb.joint_name
            np.testing.assert_array_equal(la.inertia, lb.inertia)
            np.testing.assert_array_equal(la.origin_position, lb.origin_position)
    rng = np.random.default_rng(3)
    q = from_file.initial_positions
    dq, ddq = rng.normal(size=(2, from_file.dof)) * 0.1
    tau_text = inverse_dynamics(from_text, q[None], dq[None], ddq[None], "zero_internal").tau
    tau_file = inverse_dynamics(from_file, q[None], dq[None], ddq[None], "zero_internal").tau
    np.testing.assert_array_equal(tau_text, tau_file)


def test_cli_takes_the_urdf_of_a_robot_description_config_from_a_file(tmp_path, capsys):
    """`coop-dynamics ... --robot-description FILE` gives such a config its URDF: the same capacity as the
    file-based config; without it, or with a file that cannot be read, one named error line and exit 2."""
    from coop_dynamics.cli.main import main

    spec = SPECS["two_pandas"]
    cfg = tmp_path / "from_topic.yaml"
    cfg.write_text(yaml.safe_dump(_from_robot_description(spec.config)))
    urdf = tmp_path / "robot.urdf"
    urdf.write_text(resolve_package_uri(spec.uri).read_text())
    run = tmp_path / "run.csv"
    assert (
        main(
            [
                "simulate",
                "--config",
                str(cfg),
                "--robot-description",
                str(urdf),
                "--duration",
                "0.02",
                "--out",
                str(run),
                "--quiet",
            ]
        )
        == 0
    )
    capsys.readouterr()
    results = []
    for extra in (["--config", str(cfg), "--robot-description", str(urdf)], ["--config", str(CONFIG / spec.config)]):
        assert main(["capacity", "--trajectory", str(run), "--json", "--quiet", *extra]) == 0
        results.append(json.loads(capsys.readouterr().out))
    assert results[0].pop("config") == str(cfg) and results[1].pop("config") == str(CONFIG / spec.config)
    assert results[0] == results[1] and results[0]["feasible"]
    assert main(["simulate", "--config", str(cfg), "--duration", "0.02", "--out", str(run), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "arms[0].urdf.source" in err[0] and "--robot-description FILE" in err[0], err
    missing = tmp_path / "missing.urdf"
    assert (
        main(
            [
                "simulate",
                "--config",
                str(cfg),
                "--robot-description",
                str(missing),
                "--duration",
                "0.02",
                "--out",
                str(run),
                "--quiet",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--robot-description" in err[0] and "missing.urdf" in err[0], err


def test_without_the_text_the_config_says_it_needs_robot_description():
    from coop_dynamics.errors import RobotDescriptionRequired

    with pytest.raises(RobotDescriptionRequired, match=r"sys\.yaml: arms\[0\]\.urdf\.source: .*robot_description"):
        system_from_dict(_from_robot_description("two_pandas.yaml"), "sys.yaml")


def test_a_bad_urdf_text_is_a_config_error_naming_what_is_wrong():
    good = resolve_package_uri(PANDA).read_text()
    d = _from_robot_description("two_pandas.yaml")
    cases = {
        "": "<urdf>: is empty",
        "<robot name='x'>": "<urdf>: is not valid XML",
        "<robt name='x'/>": "a URDF's root element is <robot>",
        good.replace(
            'link="panda_link3"', 'link="panda_link33"', 1
        ): "joint 'panda_joint3'.*panda_link33.*broken chain",
        good.replace(
            'name="panda_hand_tcp"', 'name="tcp"'
        ): "joint 'panda_hand_tcp_joint': refers to link 'panda_hand_tcp', which the URDF does not define",
    }
    for text, words in cases.items():
        with pytest.raises(
            ConfigError, match=rf"^robot_description: .*{words}.*arm entry arms\[0\]\.urdf of sys\.yaml"
        ):
            system_from_dict(d, "sys.yaml", robot_description=text)
    both = _from_robot_description("two_pandas.yaml")
    both["arms"][1]["urdf"]["file"] = PANDA
    with pytest.raises(ConfigError, match=r"arms\[1\]\.urdf: give the URDF either as file"):
        system_from_dict(both, "sys.yaml", robot_description=good)
    other = _from_robot_description("two_pandas.yaml")
    other["arms"][0]["urdf"]["source"] = "param_server"
    with pytest.raises(ConfigError, match=r"arms\[0\]\.urdf\.source: .*robot_description"):
        system_from_dict(other, "sys.yaml", robot_description=good)
