"""coop_dynamics.model.urdf: arms read from URDF files, against Pinocchio's own URDF parser.

``pin.buildModelFromUrdf`` reads the same file independently (its parser, its treatment of
fixed joints, inertial frames, continuous joints); the arm built by
:func:`coop_dynamics.model.urdf.arm_from_urdf` must give the same mass matrix, inverse dynamics (RNEA),
end-effector pose and Jacobian to 1e-9. Besides the shipped ``config/urdf/arm6.urdf``, random
URDFs written here exercise what that file does not: unaligned and unnormalised axes, joint
origins with arbitrary rpy, full inertia tensors in rotated inertial frames, fixed joints
inside the chain, links above base_link, and branches off the chain (fixed ones folded in,
moving ones held at 0).

Then the shipped two-arm system (``config/urdf_two_arms.yaml``) goes through the closed-chain
oracle, the command line (simulate, inverse, capacity in-process) and bad files give one
ConfigError naming the joint or link.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin  # noqa: E402  (the oracle fails, never skips)
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import oracles  # noqa: E402

from coop_dynamics.cli import main as cli  # noqa: E402
from coop_dynamics.dynamics.closed_chain import forward_dynamics  # noqa: E402
from coop_dynamics.dynamics.gibbs_appell import arm_dynamics  # noqa: E402
from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik  # noqa: E402
from coop_dynamics.dynamics.trajectory import quintic_path  # noqa: E402
from coop_dynamics.errors import ConfigError  # noqa: E402
from coop_dynamics.io.csvio import read_torques, write_trajectory  # noqa: E402
from coop_dynamics.load.inverse import inverse_dynamics  # noqa: E402
from coop_dynamics.model.config import load_system, system_from_dict
from coop_dynamics.model.kinematics import object_pose  # noqa: E402
from coop_dynamics.model.rotations import rpy_to_matrix  # noqa: E402
from coop_dynamics.model.system import Motor  # noqa: E402
from coop_dynamics.model.urdf import arm_from_urdf, read_urdf_chain  # noqa: E402

CONFIG = Path(__file__).resolve().parent.parent / "config"
ARM6 = CONFIG / "urdf" / "arm6.urdf"
SYSTEM = CONFIG / "urdf_two_arms.yaml"
GRAVITY = np.array([0.3, -0.4, -9.81])
TOL = 1e-9


def assert_close(actual, expected, tol, what):
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != {expected.shape}"
    err = float(np.max(np.abs(actual - expected)))
    scale = max(1.0, float(np.max(np.abs(expected))))
    assert err <= tol * scale, f"{what}: max error {err:.3g} > {tol:g} * {scale:.3g}"


def pin_configuration(model: pin.Model, q: np.ndarray, names) -> np.ndarray:
    """Pinocchio's q for our joint angles (continuous joints are (cos, sin) there)."""
    out = pin.neutral(model)
    for name, angle in zip(names, q):
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 2:
            out[joint.idx_q : joint.idx_q + 2] = np.cos(angle), np.sin(angle)
        else:
            out[joint.idx_q] = angle
    return out


def chain_velocity_indices(model: pin.Model, names) -> list[int]:
    return [model.joints[model.getJointId(n)].idx_v for n in names]


def compare_with_pinocchio(
    path: Path, base_link: str, tip_link: str, states: int, seed: int, base: tuple[np.ndarray, np.ndarray] | None = None
) -> int:
    """Our URDF arm vs buildModelFromUrdf of the same file at random states; returns the chain length."""
    base = (np.eye(3), np.zeros(3)) if base is None else base
    chain = read_urdf_chain(path, base_link, tip_link)
    arm = arm_from_urdf(
        path,
        base_link,
        tip_link,
        "u",
        motors=[Motor(1.0, 1.0)] * len(chain.links),
        base_rotation=base[0],
        base_position=base[1],
    )
    model = pin.buildModelFromUrdf(str(path))
    model.gravity.linear = GRAVITY
    data = model.createData()
    tip = model.getFrameId(tip_link)
    assert tip < model.nframes
    iv = chain_velocity_indices(model, chain.joint_names)
    rng = np.random.default_rng(seed)
    for _ in range(states):
        q = rng.uniform(-np.pi, np.pi, arm.dof)
        dq, ddq = rng.uniform(-2, 2, arm.dof), rng.uniform(-3, 3, arm.dof)
        qp = pin_configuration(model, q, chain.joint_names)
        vp, ap = np.zeros(model.nv), np.zeros(model.nv)
        vp[iv], ap[iv] = dq, ddq
        ours = arm_dynamics(arm, q, dq, GRAVITY)
        ref = oracles.arm_oracle(model, tip, qp, vp)
        assert_close(ours.inertia, ref.inertia[np.ix_(iv, iv)], TOL, f"{path.name}: mass matrix")
        tau_ref = pin.rnea(model, data, qp, vp, ap)[iv]
        assert_close(ours.inertia @ ddq - ours.remaining, tau_ref, TOL, f"{path.name}: rnea")
        assert_close(ours.frames.ee_position, ref.ee_position, 1e-12, f"{path.name}: EE position")
        assert_close(ours.frames.ee_rotation, ref.ee_rotation, 1e-12, f"{path.name}: EE rotation")
        assert_close(ours.jacobian, ref.jacobian[:, iv], TOL, f"{path.name}: EE Jacobian")
    return arm.dof


# --------------------------------------------------------------------------- the shipped arm


def test_shipped_arm_matches_pinocchio():
    assert compare_with_pinocchio(ARM6, "base_link", "tool0", 20, 1) == 6


def test_shipped_arm_limits_axes_and_folded_masses():
    chain = read_urdf_chain(ARM6, "base_link", "tool0")
    assert chain.joint_names == (
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    )
    assert chain.effort.tolist() == [150, 150, 80, 28, 28, 12] and chain.velocity.tolist() == [2.5, 2.5, 3, 3.5, 3.5, 4]
    assert chain.lower[2] == -2.8 and chain.upper[2] == 2.8
    assert chain.lower[5] == -np.inf and chain.upper[5] == np.inf  # continuous
    arm = arm_from_urdf(ARM6, "base_link", "tool0", "a")
    assert [(m.stall_torque, m.no_load_speed) for m in arm.motors] == list(zip(chain.effort, chain.velocity))
    # the flange plate (0.2 kg, fixed) is carried by wrist 3; base_link's 4 kg by the ground
    assert arm.links[5].mass == pytest.approx(0.5) and sum(lk.mass for lk in arm.links) == pytest.approx(11.8)
    assert_close(arm.tool_position, [0.0, 0.0, 0.05], 1e-15, "tool = flange_joint + tool0_joint")
    # the upper arm's cylinder: inertial frame z turned onto the link's x
    assert_close(np.diag(arm.links[1].inertia), [0.0032, 0.0549333333, 0.0549333333], 1e-12, "rotated inertia")


# --------------------------------------------------------------------------- random URDFs


def _fmt(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in v)


def _inertial_xml(rng, mass) -> str:
    a, b, c = rng.uniform(0.03, 0.3, 3)
    principal = mass / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    r = rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3))
    full = r @ np.diag(principal) @ r.T  # a full tensor, and the inertial frame rotated on top
    return (
        f'<inertial><origin xyz="{_fmt(rng.uniform(-0.2, 0.2, 3))}" rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/>'
        f'<mass value="{mass:.17g}"/><inertia ixx="{full[0, 0]:.17g}" ixy="{full[0, 1]:.17g}" ixz="{full[0, 2]:.17g}" '
        f'iyy="{full[1, 1]:.17g}" iyz="{full[1, 2]:.17g}" izz="{full[2, 2]:.17g}"/></inertial>'
    )


def random_urdf(rng: np.random.Generator, n: int) -> tuple[str, tuple[np.ndarray, np.ndarray]]:
    """A URDF: mount -(fixed)-> base_link -> n moving joints (fixed ones between some) -> tip, with side branches.

    Returns the text and base_link's pose in the mount frame.
    """
    mount_rot, mount_pos = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-0.5, 0.5, 3)
    links = ['<link name="mount"/>', f'<link name="base_link">{_inertial_xml(rng, 3.0)}</link>']
    joints = [
        f'<joint name="mount_joint" type="fixed"><parent link="mount"/><child link="base_link"/>'
        f'<origin xyz="{_fmt(mount_pos)}" rpy="{_fmt(mount_rot)}"/></joint>'
    ]
    parent = "base_link"
    for i in range(n):
        if i in (1, 3):  # a fixed joint inside the chain, to a link with mass
            links.append(f'<link name="spacer{i}">{_inertial_xml(rng, 0.7)}</link>')
            joints.append(
                f'<joint name="spacer{i}_joint" type="fixed"><parent link="{parent}"/><child link="spacer{i}"/>'
                f'<origin xyz="{_fmt(rng.uniform(-0.2, 0.2, 3))}" rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/></joint>'
            )
            parent = f"spacer{i}"
        kind = "continuous" if i == 4 else "revolute"
        axis = rng.normal(size=3) * rng.uniform(0.3, 3.0)  # neither aligned nor unit
        limit = (
            '<limit effort="5" velocity="2"/>'
            if kind == "continuous"
            else '<limit lower="-3" upper="3" effort="5" velocity="2"/>'
        )
        links.append(f'<link name="l{i}">{_inertial_xml(rng, float(rng.uniform(0.5, 4.0)))}</link>')
        axis_xml = "" if i == 5 else f'<axis xyz="{_fmt(axis)}"/>'  # no <axis>: URDF's default 1 0 0
        joints.append(
            f'<joint name="j{i}" type="{kind}"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{_fmt(rng.uniform(-0.4, 0.4, 3))}" rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/>'
            f"{axis_xml}{limit}</joint>"
        )
        parent = f"l{i}"
        if i == 2:  # side branches: a fixed sensor box, and a moving joint off the chain (held at 0)
            links.append(f'<link name="sensor">{_inertial_xml(rng, 0.9)}</link>')
            joints.append(
                f'<joint name="sensor_joint" type="fixed"><parent link="l2"/><child link="sensor"/>'
                f'<origin xyz="{_fmt(rng.uniform(-0.2, 0.2, 3))}" rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/></joint>'
            )
            links.append(f'<link name="finger">{_inertial_xml(rng, 0.4)}</link>')
            joints.append(
                f'<joint name="finger_joint" type="revolute"><parent link="sensor"/><child link="finger"/>'
                f'<origin xyz="{_fmt(rng.uniform(-0.2, 0.2, 3))}"/><axis xyz="0 1 0"/>'
                '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
            )
    links += ['<link name="flange"/>', '<link name="tip"/>']
    joints += [
        f'<joint name="flange_joint" type="fixed"><parent link="{parent}"/><child link="flange"/>'
        f'<origin xyz="{_fmt(rng.uniform(-0.2, 0.2, 3))}" rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/></joint>',
        '<joint name="tip_joint" type="fixed"><parent link="flange"/><child link="tip"/>'
        f'<origin xyz="{_fmt(rng.uniform(-0.2, 0.2, 3))}" rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/></joint>',
    ]
    text = '<?xml version="1.0"?>\n<robot name="random">\n' + "\n".join(links + joints) + "\n</robot>\n"
    return text, (rpy_to_matrix(mount_rot), mount_pos)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_random_urdf_matches_pinocchio(tmp_path, seed):
    rng = np.random.default_rng(seed)
    text, base = random_urdf(rng, 6)
    path = tmp_path / f"random{seed}.urdf"
    path.write_text(text)
    # Pinocchio's root is the URDF's root link (mount): our arm's base is base_link's pose in it
    assert compare_with_pinocchio(path, "base_link", "tip", 8, seed, base) == 6


def test_fixed_subtrees_carry_mass_and_the_base_carries_its_own(tmp_path):
    rng = np.random.default_rng(5)
    text, _ = random_urdf(rng, 6)
    path = tmp_path / "r.urdf"
    path.write_text(text)
    arm = arm_from_urdf(path, "base_link", "tip", "a", motors=[Motor(1.0, 1.0)] * 6)
    masses = {
        e.get("name"): float(e.find("inertial/mass").get("value"))
        for e in _links(path)
        if e.find("inertial") is not None
    }
    expected = sum(v for k, v in masses.items() if k != "base_link")
    assert sum(lk.mass for lk in arm.links) == pytest.approx(expected, rel=1e-14)
    assert arm.links[2].mass == pytest.approx(
        masses["l2"] + masses["sensor"] + masses["finger"] + masses["spacer3"], rel=1e-14
    )


def _links(path):
    import xml.etree.ElementTree as ET

    return ET.parse(path).getroot().findall("link")


# --------------------------------------------------------------------------- the two-arm system


@pytest.fixture(scope="module")
def system():
    return load_system(SYSTEM)


@pytest.fixture(scope="module")
def lift(system):
    """The box lifted 5 cm and turned 10 deg about z in 0.3 s, by closed-chain IK."""
    p0, r0 = object_pose(system, system.initial_positions)
    c, s = np.cos(np.radians(10)), np.sin(np.radians(10))
    r1 = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ r0
    return closed_chain_ik(system, quintic_path(p0, r0, p0 + [0.0, 0.0, 0.05], r1, 0.3, 0.01))


def test_system_file_reads_the_urdf_beside_it(system):
    assert [a.name for a in system.arms] == ["left", "right"] and system.dof == 12
    assert system.joint_names[0] == "left_shoulder_pan_joint" and system.joint_names[6] == "right_shoulder_pan_joint"
    assert system.obj.mass == pytest.approx(3.0)
    direct = arm_from_urdf(ARM6, "base_link", "tool0", "left", base_position=[0.0, 0.35, 0.0], joint_prefix="left_")
    for ours, ref in zip(system.arms[0].links, direct.links):
        assert ours.joint_name == ref.joint_name and ours.mass == ref.mass
        assert_close(ours.inertia, ref.inertia, 0.0, "same links as arm_from_urdf")
    # the constant torques hold arms and box at rest (zero-internal inverse dynamics)
    zero = np.zeros(system.dof)
    hold = inverse_dynamics(system, system.initial_positions, zero, zero, "zero_internal").tau
    assert_close(system.constant_torques, hold, 1e-8, "holding torques")
    # the same entry from a dict: the relative path resolves against `source`
    d = yaml.safe_load(SYSTEM.read_text())
    again = system_from_dict(d, source=str(SYSTEM))
    assert again.joint_names == system.joint_names


def test_two_arm_urdf_system_matches_the_closed_chain_oracle(system, lift):
    oracle = oracles.closed_chain_model(system)
    for k in (0, 10, 20):
        q, dq = lift.q[k], lift.dq[k]
        tau = inverse_dynamics(system, q, dq, lift.ddq[k], "optimal").tau
        ref = oracles.closed_chain_dynamics(oracle, q, dq, tau)
        assert_close(ref.ddq, lift.ddq[k], 1e-8, f"Pinocchio's constrained ddq under our optimal torques, sample {k}")


def test_lift_stays_within_the_urdf_joint_limits(system, lift):
    chain = read_urdf_chain(ARM6, "base_link", "tool0")
    lo, hi = np.tile(chain.lower, 2), np.tile(chain.upper, 2)
    assert np.all(lift.q >= lo) and np.all(lift.q <= hi)


def _run_cli(args, capsys):
    code = cli.main([str(a) for a in args])
    out = capsys.readouterr()
    assert code == 0, out.err
    return out.out


def test_two_arm_urdf_system_through_the_command_line(system, lift, tmp_path, capsys):
    run_csv = tmp_path / "hold.csv"
    _run_cli(["simulate", "--config", SYSTEM, "--duration", "0.1", "--dt", "0.01", "--out", run_csv, "--quiet"], capsys)
    from coop_dynamics.io.csvio import read_trajectory

    held = read_trajectory(run_csv, system.joint_names)
    assert len(held.t) == 11 and np.max(np.abs(held.q - system.initial_positions)) < 1e-6, "the holding torques hold"
    lift_csv = tmp_path / "lift.csv"
    write_trajectory(lift_csv, lift)
    caps = {}
    for method in ("zero_internal", "optimal"):
        out_csv = tmp_path / f"tau_{method}.csv"
        _run_cli(
            ["inverse", "--config", SYSTEM, "--trajectory", lift_csv, "--method", method, "--out", out_csv], capsys
        )
        _, tau = read_torques(out_csv, system.joint_names)
        fd = forward_dynamics(system, lift.q, lift.dq, tau)
        assert_close(fd.ddq, lift.ddq, 1e-8, f"{method} torques from the CLI produce the lift")
    for method in ("zero_internal", "optimal", "best"):
        text = _run_cli(
            ["capacity", "--config", SYSTEM, "--trajectory", lift_csv, "--method", method, "--json"], capsys
        )
        report = json.loads(text)
        assert report["method"] == method and report["feasible"]
        caps[method] = report["capacity_kg"]
    assert 0 < caps["zero_internal"] <= caps["best"] + 1e-6 and caps["optimal"] <= caps["best"] + 1e-6
    print(
        f"\nURDF two-arm lift: capacity zero_internal {caps['zero_internal']:.3f} kg, optimal {caps['optimal']:.3f} kg, "
        f"best {caps['best']:.3f} kg"
    )


# --------------------------------------------------------------------------- bad files


def _write_arm(tmp_path, replace: tuple[str, str] | None = None) -> Path:
    text = ARM6.read_text()
    if replace is not None:
        assert text.count(replace[0]) == 1
        text = text.replace(*replace)
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    return path


def _system_dict(urdf_file: str, prefixes=("left_", "right_")) -> dict:
    d = yaml.safe_load(SYSTEM.read_text())
    for arm, prefix in zip(d["arms"], prefixes):
        arm["urdf"]["file"] = urdf_file
        if prefix is None:
            arm["urdf"].pop("joint_prefix")
        else:
            arm["urdf"]["joint_prefix"] = prefix
    return d


def test_a_prismatic_joint_is_a_config_error_naming_it(tmp_path):
    path = _write_arm(
        tmp_path, ('<joint name="elbow_joint" type="revolute">', '<joint name="elbow_joint" type="prismatic">')
    )
    with pytest.raises(ConfigError, match=r"joint 'elbow_joint'.*'prismatic' is not supported"):
        arm_from_urdf(path, "base_link", "tool0", "a")
    with pytest.raises(ConfigError, match=r"elbow_joint.*prismatic.*arms\[0\]\.urdf"):
        system_from_dict(_system_dict(str(path)))


def test_a_broken_chain_is_a_config_error_naming_it(tmp_path):
    # a joint whose parent link the file does not define
    path = _write_arm(tmp_path, ('<parent link="upper_arm_link"/>', '<parent link="upper_arm"/>'))
    with pytest.raises(ConfigError, match=r"joint 'elbow_joint'.*link 'upper_arm'.*broken chain"):
        arm_from_urdf(path, "base_link", "tool0", "a")
    # no path from base to tip: the tip is not below the base
    with pytest.raises(ConfigError, match=r"no chain from 'forearm_link' to 'upper_arm_link'.*broken chain"):
        arm_from_urdf(ARM6, "forearm_link", "upper_arm_link", "a")
    with pytest.raises(ConfigError, match=r"tip_link.*'gripper' is not in the URDF"):
        arm_from_urdf(ARM6, "base_link", "gripper", "a")
    with pytest.raises(ConfigError, match=r"no revolute or continuous joint"):
        arm_from_urdf(ARM6, "wrist_3_link", "tool0", "a")


def test_a_moving_joint_without_a_name_is_a_config_error(tmp_path):
    path = _write_arm(tmp_path, ('<joint name="elbow_joint" type="revolute">', '<joint type="revolute">'))
    with pytest.raises(ConfigError, match=r"joint None.*a revolute or continuous joint needs a name"):
        arm_from_urdf(path, "base_link", "tool0", "a")


def test_other_bad_files_and_entries(tmp_path):
    with pytest.raises(ConfigError, match="cannot read the URDF"):
        arm_from_urdf(tmp_path / "missing.urdf", "base_link", "tool0", "a")
    (tmp_path / "bad.urdf").write_text("<robot><link name='a'></robot>")
    with pytest.raises(ConfigError, match="not valid XML"):
        arm_from_urdf(tmp_path / "bad.urdf", "base_link", "tool0", "a")
    path = _write_arm(tmp_path, ('<limit effort="12" velocity="4.0"/>', ""))
    with pytest.raises(ConfigError, match=r"joint 'wrist_3_joint' <limit>.*effort"):
        arm_from_urdf(path, "base_link", "tool0", "a")
    assert arm_from_urdf(path, "base_link", "tool0", "a", motors=[Motor(1.0, 2.0)] * 6).motors[5] == Motor(1.0, 2.0)
    path = _write_arm(
        tmp_path,
        (
            'ixx="0.0061" ixy="0" ixz="0" iyy="0.0061" iyz="0" izz="0.0072"',
            'ixx="0.0061" ixy="0" ixz="0" iyy="0.0061" iyz="0" izz="0.0272"',
        ),
    )
    with pytest.raises(ConfigError, match=r"link 'shoulder_link' <inertial> <inertia>.*triangle"):
        arm_from_urdf(path, "base_link", "tool0", "a")
    # two arms from one file need different joint prefixes
    with pytest.raises(ConfigError, match=r"joint name 'shoulder_pan_joint' is used twice.*joint_prefix"):
        system_from_dict(_system_dict(str(ARM6), prefixes=(None, None)))
    d = _system_dict(str(ARM6))
    d["arms"][0]["links"] = []
    with pytest.raises(
        ConfigError, match=r"arms\[0\]\.links: unknown key \(a URDF arm takes its links from the file\)"
    ):
        system_from_dict(d)
    d = _system_dict("urdf/arm6.urdf")  # relative, and no source to resolve it against: not found from here
    with pytest.raises(ConfigError, match="cannot read the URDF"):
        system_from_dict(d, source=str(tmp_path / "elsewhere.yaml"))
