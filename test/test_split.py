"""The zero-internal split: the paper's eq. 8 right inverse of W (default) and the Moore-Penrose one.

Both are right inverses of W (W F = Y); the Moore-Penrose one is orthogonal to the null space of
W in the plain Euclidean sense (V^T F = 0, least ||F||), eq. 8's in the metric blockdiag(W_m^T W_m)
(each arm carries 1/r of the wrench referred to C). Their capacities differ; both are affine in
the payload, so the closed form must equal the bisection for each.
"""

from __future__ import annotations

import numpy as np
import pytest
from core_fixtures import (
    assert_close,
    assert_small,
    consistent_state,
    paper_run,
    paper_system,
    spatial_pair_system,
    three_arm_system,
)

from coop_dynamics.dynamics.closed_chain import chain_terms
from coop_dynamics.load.capacity import load_capacity, load_capacity_bisection
from coop_dynamics.load.distribution import SPLITS, validate_split
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.kinematics import grasp_matrix, grasp_moore_penrose, grasp_null_space, grasp_pseudo_inverse


@pytest.mark.parametrize(
    "make", [paper_system, three_arm_system, spatial_pair_system], ids=["paper", "three_arm", "spatial"]
)
def test_both_splits_are_right_inverses_orthogonal_each_in_its_metric(make):
    system = make()
    q, dq = consistent_state(system, seed=3)
    s = chain_terms(system, q, dq).s
    w, v = grasp_matrix(system, s), grasp_null_space(system, s)
    mp, eq8 = grasp_moore_penrose(system, s), grasp_pseudo_inverse(system, s)
    d = system.task_dim
    assert_close(w @ mp, np.eye(d), 1e-12, "W W_MP = I")
    assert_close(w @ eq8, np.eye(d), 1e-12, "W W+ = I")
    assert_close(mp, np.linalg.pinv(w), 1e-10, "W_MP = numpy's pinv(W)")
    assert_small(v.T @ mp, 1e-12, "MP split orthogonal to null(W): V^T W_MP = 0")
    metric = np.zeros((len(system.arms) * d,) * 2)
    for k in range(len(system.arms)):
        wk = w[:, k * d : (k + 1) * d]
        metric[k * d : (k + 1) * d, k * d : (k + 1) * d] = wk.T @ wk
    assert_small(v.T @ metric @ eq8, 1e-12, "eq. 8 orthogonal to null(W) in blockdiag(W_m^T W_m)")
    assert np.max(np.abs(v.T @ eq8)) > 1e-3, "eq. 8 is not the Euclidean minimum-norm split"
    y = np.random.default_rng(0).normal(size=d)
    assert np.linalg.norm(mp @ y) < np.linalg.norm(eq8 @ y), "MP: least ||F||"


def test_pseudo_inverse_split_moves_the_object_and_differs_from_eq8():
    system = paper_system()
    traj = paper_run()
    eq8 = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "zero_internal")
    mp = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "zero_internal", split="pseudo_inverse")
    terms = chain_terms(system, traj.q, traj.dq)
    w = grasp_matrix(system, terms.s)
    f = mp.grasp_wrenches.reshape(len(traj.t), -1)
    assert_close(np.einsum("tij,tj->ti", w, f), mp.object_wrench, 1e-10, "W F = Y (MP)")
    assert_close(mp.object_wrench, eq8.object_wrench, 1e-10, "same Y")
    assert_small(np.einsum("tji,tj->ti", grasp_null_space(system, terms.s), f), 1e-10, "V^T F = 0 (MP)")
    assert_small(eq8.internal_wrench, 1e-10, "eq. 8: F_I = 0")
    assert np.max(np.abs(mp.internal_wrench)) > 1e-3, "MP measured in eq. 8's F_I is not zero"
    assert np.max(np.abs(mp.tau - eq8.tau)) > 1e-3
    # the default is eq. 8 (compiled kernel), equal to the explicit 'equal' split
    same = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "zero_internal", split="equal")
    assert np.array_equal(same.tau, eq8.tau)
    # optimal minimises over the whole family: it does not depend on the split
    o1 = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "optimal")
    o2 = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "optimal", split="pseudo_inverse")
    assert np.array_equal(o1.tau, o2.tau)


def test_pseudo_inverse_capacity_closed_form_equals_bisection():
    system = paper_system()
    traj = paper_run()
    res = {sp: load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, "zero_internal", split=sp) for sp in SPLITS}
    for sp in SPLITS:
        bis = load_capacity_bisection(
            system, traj.t, traj.q, traj.dq, traj.ddq, "zero_internal", tolerance=1e-8, split=sp
        )
        assert res[sp].feasible
        assert abs(res[sp].capacity_kg - bis) < 1e-6, (sp, res[sp].capacity_kg, bis)
    # on the paper's example the Moore-Penrose split carries more (arm 2's joint 1 limits both)
    assert res["pseudo_inverse"].capacity_kg > res["equal"].capacity_kg * 1.05
    assert res["pseudo_inverse"].limiting_joint == res["equal"].limiting_joint == "arm2_joint1"


def test_split_is_validated():
    assert validate_split(None) == "equal"
    with pytest.raises(ValueError, match="zero_internal_split"):
        validate_split("moore")
    with pytest.raises(ValueError, match="equal split only"):
        inverse_dynamics(
            paper_system(),
            *consistent_state(paper_system(), 1),
            np.zeros(6),
            "zero_internal",
            shares=[0.5, 0.5],
            split="pseudo_inverse",
        )


def test_cli_capacity_split(tmp_path, capsys):
    import json

    from coop_dynamics.cli.main import main
    from coop_dynamics.io.csvio import write_trajectory

    path = tmp_path / "run.csv"
    write_trajectory(path, paper_run())
    out = {}
    for sp in SPLITS:
        assert main(["capacity", "--trajectory", str(path), "--method", "zero_internal", "--split", sp, "--json"]) == 0
        out[sp] = json.loads(capsys.readouterr().out)
    traj = paper_run()
    want = load_capacity(paper_system(), traj.t, traj.q, traj.dq, traj.ddq, "zero_internal", split="pseudo_inverse")
    assert out["pseudo_inverse"]["capacity_kg"] == pytest.approx(want.capacity_kg, abs=1e-9)
    assert out["pseudo_inverse"]["zero_internal_split"] == "pseudo_inverse"
    assert out["equal"]["capacity_kg"] < out["pseudo_inverse"]["capacity_kg"]
    assert main(["capacity", "--trajectory", str(path), "--method", "optimal", "--split", "pseudo_inverse"]) == 2
    assert "only --method zero_internal" in capsys.readouterr().err
    assert (
        main(["inverse", "--trajectory", str(path), "--split", "pseudo_inverse", "--out", str(tmp_path / "t.csv")]) == 0
    )
    assert "split = pseudo_inverse" in capsys.readouterr().out
