"""coop_dynamics.model.system: the paper's config, validation of bad configs, mass properties, grasp derivation."""

from __future__ import annotations

import re

import numpy as np
import pytest
from core_fixtures import assert_close, paper_dict, paper_system, paper_text, three_arm_dict

from coop_dynamics.errors import ConfigError
from coop_dynamics.model.config import load_system, system_from_dict
from coop_dynamics.model.kinematics import end_effector_poses, loop_closure_error, object_poses_from_arms
from coop_dynamics.model.reader import box_inertia

STEEL = 7850.0


# --------------------------------------------------------------------------- the paper's system


def test_paper_config_loads_with_the_papers_numbers():
    s = paper_system()
    assert s.dof == 6 and len(s.arms) == 2 and s.workspace == "planar" and s.task_dim == 3
    assert s.joint_names == tuple(f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3))
    # uniform steel bars 0.04 x 0.04 m of 0.6, 0.6, 0.05 m (paper, section 3)
    for arm in s.arms:
        masses = [link.mass for link in arm.links]
        assert masses == pytest.approx([7.536, 7.536, 0.628], abs=1e-12)
        assert masses == pytest.approx([STEEL * L * 0.04 * 0.04 for L in (0.6, 0.6, 0.05)], rel=1e-14)
        for link, L in zip(arm.links, (0.6, 0.6, 0.05)):
            assert_close(link.com, [L / 2, 0, 0], 1e-15, "COM at mid-length")
        assert [m.stall_torque for m in arm.motors] == [0.55, 0.96, 0.96]
        assert [m.no_load_speed for m in arm.motors] == [5.85, 3.0, 3.0]
    assert s.obj.mass == pytest.approx(18.84, abs=1e-12)
    assert s.obj.mass == pytest.approx(STEEL * 0.4 * 0.06 * 0.1, rel=1e-14)
    assert_close(s.initial_positions, np.radians([90, 303.56, 326.44, 90, 56.44, 33.56]), 1e-15, "q0")
    assert_close(s.constant_torques, [0.5, -0.02, 0, -0.1, 0, 0], 1e-15, "Table 1 torques")
    assert loop_closure_error(s, s.initial_positions) <= 1e-12


def test_paper_tips_and_object_span():
    """Arm 1's tip at about (0.55, 0.9317) m; the 0.4 m object spans the two tips (paper's geometry)."""
    s = paper_system()
    (p1, r1), (p2, r2) = end_effector_poses(s, s.initial_positions)
    assert_close(
        p1[:2], [0.6 * np.cos(np.radians(33.56)) + 0.05, 0.6 + 0.6 * np.sin(np.radians(33.56))], 1e-12, "tip 1"
    )
    assert abs(p1[0] - 0.55) < 1e-3 and abs(p1[1] - 0.9317) < 1e-4
    assert_close(p2 - p1, [0.4, 0, 0], 1e-12, "object spans the tips")
    assert_close(r1[:, 0], [1, 0, 0], 1e-12, "link 3 of arm 1 along +x")
    assert_close(r2[:, 0], [-1, 0, 0], 1e-12, "link 3 of arm 2 along -x")


# --------------------------------------------------------------------------- bad configs


def _expect_config_error(data, *needles: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        system_from_dict(data)
    msg = str(info.value)
    for needle in needles:
        assert needle in msg, f"{needle!r} not named in {msg!r}"
    return info.value


def _missing(key: str):
    def mutate(d):
        path = key.split(".")
        node = d
        for p in path[:-1]:
            m = re.fullmatch(r"(\w+)\[(\d+)\]", p)
            node = node[m.group(1)][int(m.group(2))] if m else node[p]
        del node[path[-1]]

    return mutate


@pytest.mark.parametrize(
    "key", ["arms[0].motors", "arms[1].links", "object", "arms", "arms[0].name", "arms[0].motors[1].no_load_speed"]
)
def test_missing_required_key_is_a_config_error_naming_it(key):
    d = paper_dict()
    if key == "arms[0].motors[1].no_load_speed":
        del d["arms"][0]["motors"][1]["no_load_speed"]
    else:
        _missing(key)(d)
    _expect_config_error(d, key, "missing")


def _replace_box_by_mass(d, mass):
    link = d["arms"][0]["links"][1]
    del link["box"]
    link.update({"mass": mass, "com": [0.3, 0, 0], "inertia": [1e-3, 0.2, 0.2]})


def test_negative_mass():
    d = paper_dict()
    _replace_box_by_mass(d, -7.5)
    _expect_config_error(d, "arms[0].links[1].mass", "> 0")


def test_zero_and_negative_box_and_density():
    d = paper_dict()
    d["arms"][1]["links"][0]["box"] = [0.6, -0.04, 0.04]
    _expect_config_error(d, "arms[1].links[0].box")
    d = paper_dict()
    d["density"] = -1.0
    _expect_config_error(d, "density")


def test_nan_from_yaml_names_the_key(tmp_path):
    text = paper_text()
    assert "stall_torque: 0.55" in text
    bad = tmp_path / "nan.yaml"
    bad.write_text(text.replace("stall_torque: 0.55", "stall_torque: .nan", 1))
    with pytest.raises(ConfigError) as info:
        load_system(bad)
    assert "arms[0].motors[0].stall_torque" in str(info.value) and "finite" in str(info.value)
    assert str(bad) in str(info.value)  # names the file too
    bad.write_text(text.replace("[90.0, 303.56, 326.44]", "[90.0, .inf, 326.44]"))
    with pytest.raises(ConfigError, match=re.escape("arms[0].initial_positions_deg")):
        load_system(bad)


@pytest.mark.parametrize(
    "key,value",
    [
        (("arms", 0, "initial_positions_deg"), [90.0, 303.56]),
        (("arms", 1, "constant_torques"), [0.0, 0.0, 0.0, 0.0]),
        (("gravity",), [0.0, -9.81]),
        (("arms", 0, "base", "xyz"), [0.0, 0.0]),
        (("object", "box"), [0.4, 0.06]),
        (("arms", 0, "joints"), ["a", "b"]),
    ],
)
def test_wrong_list_length(key, value):
    d = paper_dict()
    node = d
    for k in key[:-1]:
        node = node[k]
    node[key[-1]] = value
    dotted = ".".join(f"[{k}]" if isinstance(k, int) else k for k in key).replace(".[", "[")
    _expect_config_error(d, dotted)


def test_motors_count_must_match_joints():
    d = paper_dict()
    d["arms"][1]["motors"].pop()
    _expect_config_error(d, "arms[1].motors", "3 motors")


@pytest.mark.parametrize(
    "where,key",
    [
        ((), "gravty"),
        (("arms", 0), "constant_torque"),  # a typo would silently mean zero torques
        (("arms", 1, "links", 2), "lenght"),
        (("arms", 0, "motors", 0), "stall"),
        (("object",), "mas"),
    ],
)
def test_unknown_key_is_rejected_and_named(where, key):
    d = paper_dict()
    node = d
    for k in where:
        node = node[k]
    node[key] = 1.0
    _expect_config_error(d, key, "unknown")


def test_wrong_types():
    d = paper_dict()
    d["arms"][0]["motors"][0]["stall_torque"] = "big"
    _expect_config_error(d, "arms[0].motors[0].stall_torque", "number")
    d = paper_dict()
    d["arms"][0]["motors"][0]["stall_torque"] = True
    _expect_config_error(d, "arms[0].motors[0].stall_torque")
    d = paper_dict()
    d["arms"][1]["links"] = "three bars"
    _expect_config_error(d, "arms[1].links")
    d = paper_dict()
    d["workspace"] = "curved"
    _expect_config_error(d, "workspace", "planar")
    d = paper_dict()
    d["arms"][0]["name"] = "arm 1!"
    _expect_config_error(d, "arms[0].name")


def test_loop_that_does_not_close():
    d = paper_dict()
    d["arms"][1]["base"]["xyz"][0] += 0.01  # arm 2's base moved by 1 cm
    err = _expect_config_error(d, "initial_positions", "loop")
    assert "0.01" in str(err)  # reports the size of the gap


def test_printed_base_distance_leaves_a_small_gap():
    """paper.yaml's note: with b = 1.5 m exactly the printed angles leave a gap of 3.1e-5 m."""
    d = paper_dict()
    d["arms"][1]["base"]["xyz"][0] = 1.5
    with pytest.raises(ConfigError):
        system_from_dict(d)
    s = system_from_dict(d, loop_tolerance=1e-3)
    gap = loop_closure_error(s, s.initial_positions)
    b_exact = 2 * (0.6 * np.cos(np.radians(33.56)) + 0.05) + 0.4
    assert gap == pytest.approx(1.5 - b_exact, rel=1e-9)
    assert 3.0e-5 < gap < 3.2e-5


def test_non_planar_axis_in_a_planar_workspace():
    d = paper_dict()
    d["arms"][0]["links"][1]["axis"] = [0.0, 1.0, 0.0]
    _expect_config_error(d, "arms[0].links[1].axis", "planar")
    d = paper_dict()
    d["arms"][1]["base"]["rpy"] = [0.3, 0.0, 0.0]  # tilts every axis of arm 2 out of z
    _expect_config_error(d, "arms[1].links[0].axis")
    d = paper_dict()
    d["arms"][0]["links"][0]["axis"] = [0.0, 0.0, 0.0]
    _expect_config_error(d, "arms[0].links[0].axis", "non-zero")


def test_fewer_than_two_arms():
    d = paper_dict()
    d["arms"] = d["arms"][:1]
    _expect_config_error(d, "arms", "at least 2")
    d["arms"] = []
    _expect_config_error(d, "arms")


def test_duplicate_joint_and_arm_names():
    d = paper_dict()
    d["arms"][1]["joints"] = list(d["arms"][0]["joints"])
    _expect_config_error(d, "arm1_joint1", "twice")
    d = paper_dict()
    d["arms"][1]["name"] = "arm1"
    del d["arms"][0]["joints"], d["arms"][1]["joints"]  # generated names would collide too
    _expect_config_error(d, "arm1")


def test_inertia_violating_the_triangle_inequality():
    d = paper_dict()
    link = d["arms"][0]["links"][0]
    del link["box"]
    link.update({"mass": 7.5, "com": [0.3, 0, 0], "inertia": [1.0, 1.0, 3.0]})  # 1 + 1 < 3
    _expect_config_error(d, "arms[0].links[0].inertia", "triangle")
    link["inertia"] = [1.0, 2.0, 3.0, 0.0, 0.0, 5.0]  # not positive semi-definite
    _expect_config_error(d, "arms[0].links[0].inertia", "positive semi-definite")
    link["inertia"] = [1.0, 1.0, 2.0]  # the limit (a flat plate) is allowed
    system_from_dict(d)


def test_mass_and_box_together_is_ambiguous():
    d = paper_dict()
    d["arms"][0]["links"][0]["mass"] = 7.5
    _expect_config_error(d, "arms[0].links[0].mass")


@pytest.mark.parametrize(
    "content,needle",
    [
        (None, "cannot read"),  # missing file
        (b"\xff\xfe\x00 binary \x80\x81", "UTF-8"),  # not text
        (b"arms: [1, 2\nname: x\n", "not valid YAML"),  # not YAML
        (b"- 1\n- 2\n", "mapping"),  # YAML but not a mapping
        (b"just a string\n", "mapping"),
        (b"", "mapping"),  # empty file
    ],
)
def test_load_system_file_errors_are_config_errors(tmp_path, content, needle):
    path = tmp_path / "sys.yaml"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        load_system(path)
    assert needle in str(info.value) and str(path) in str(info.value)


def test_load_system_of_a_directory(tmp_path):
    with pytest.raises(ConfigError):
        load_system(tmp_path)


# --------------------------------------------------------------------------- mass properties


def test_box_inertia_against_the_integral():
    """K = integral of rho (|r|^2 I - r r^T) dV, by 3-point Gauss-Legendre per axis (exact for quadratics)."""
    dims = np.array([0.4, 0.06, 0.1])
    mass = 18.84
    x, w = np.polynomial.legendre.leggauss(3)
    rho = mass / np.prod(dims)
    ref = np.zeros((3, 3))
    for i, wi in enumerate(w):
        for j, wj in enumerate(w):
            for k, wk in enumerate(w):
                r = 0.5 * dims * np.array([x[i], x[j], x[k]])
                dv = wi * wj * wk * np.prod(dims) / 8.0
                ref += rho * dv * (r @ r * np.eye(3) - np.outer(r, r))
    assert_close(box_inertia(mass, dims), ref, 1e-14, "box inertia", scale=np.max(ref))
    # and what the loader stores for the paper's object and links
    s = paper_system()
    assert_close(s.obj.inertia, ref, 1e-14, "object inertia", scale=np.max(ref))
    link = s.arms[0].links[0]
    assert_close(link.inertia, box_inertia(link.mass, [0.6, 0.04, 0.04]), 1e-15, "link inertia")
    assert link.inertia[2, 2] == pytest.approx(link.mass * (0.36 + 0.0016) / 12, rel=1e-14)


def test_with_mass_payloads():
    obj = paper_system().obj
    heavier = obj.with_mass(2 * obj.mass, "object")
    assert heavier.mass == 2 * obj.mass
    assert_close(heavier.inertia, 2 * obj.inertia, 1e-15, "geometry fixed: K scales with m")
    plus = obj.with_mass(5.0, "point")
    assert plus.mass == obj.mass + 5.0
    assert_close(plus.inertia, obj.inertia, 0, "a point mass at C adds no inertia about C")
    with pytest.raises(ValueError, match="payload"):
        obj.with_mass(1.0, "liquid")


# --------------------------------------------------------------------------- grasp derivation


def test_midpoint_grasp_derivation_closes_the_loop_at_the_tips_midpoint():
    d = paper_dict()
    for arm in d["arms"]:
        del arm["grasp"]
    s = system_from_dict(d)
    q0 = s.initial_positions
    assert loop_closure_error(s, q0) <= 1e-12
    tips = np.array([p for p, _ in end_effector_poses(s, q0)])
    p, r = object_poses_from_arms(s, q0)
    for m in range(2):
        assert_close(p[m], tips.mean(axis=0), 1e-12, f"C through arm {m + 1}")
        assert_close(r[m], np.eye(3), 1e-12, "object frame aligned with the world")
    # the paper's hand-written grasps put C at the same point
    ps, _ = object_poses_from_arms(paper_system(), q0)
    assert_close(p, ps, 1e-12, "derived = given grasp")
    # the loop stays closed when the arms move consistently (the grasp is a weld, not a pin)
    from core_fixtures import consistent_state

    q, _ = consistent_state(s, seed=4, q_noise=0.1)
    assert loop_closure_error(s, q) <= 1e-12


def test_midpoint_with_three_arms_and_bad_grasp_mode():
    s = system_from_dict(three_arm_dict())
    q0 = s.initial_positions
    tips = np.array([p for p, _ in end_effector_poses(s, q0)])
    p, _ = object_poses_from_arms(s, q0)
    assert_close(p, np.repeat(tips.mean(axis=0)[None], 3, 0), 1e-12, "C at the centroid of the three tips")
    d = three_arm_dict()
    d["grasps"] = "somewhere"
    _expect_config_error(d, "grasps", "midpoint")
