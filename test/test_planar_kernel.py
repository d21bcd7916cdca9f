"""The planar fast kernel equals the general recursive Gibbs-Appell kernel (same ChainTerms)."""
from pathlib import Path

import numpy as np
import pytest

from coop_dynamics.closed_chain import chain_terms, forward_dynamics
from coop_dynamics.distribution import inverse_dynamics
from coop_dynamics.model import load_system
from coop_dynamics.planar import planar_constants

CONFIG = Path(__file__).resolve().parents[1] / "config"

FIELDS = ["s", "grasp", "grasp_inv", "beta", "object_rotation", "omega", "object_velocity", "object_mass",
          "object_bias", "jc", "c1"]
ARM_FIELDS = ["inertia", "remaining", "jacobian", "jdot_qdot", "ee_velocity"]


@pytest.fixture(scope="module")
def paper():
    return load_system(CONFIG / "paper.yaml")


@pytest.mark.parametrize("batch", [(), (5,), (2, 3)])
def test_planar_kernel_equals_general(paper, batch):
    assert planar_constants(paper) is not None
    rng = np.random.default_rng(7)
    q = rng.normal(size=batch + (6,)) * 2
    dq = rng.normal(size=batch + (6,)) * 3
    fast = chain_terms(paper, q, dq)
    ref = chain_terms(paper, q, dq, kernel="general")
    for name in FIELDS:
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), atol=1e-12, rtol=0, err_msg=name)
    for k in range(2):
        for name in ARM_FIELDS:
            np.testing.assert_allclose(getattr(fast.arms[k], name), getattr(ref.arms[k], name), atol=1e-11, rtol=0,
                                       err_msg=f"arm {k} {name}")
        np.testing.assert_allclose(fast.arms[k].frames.ee_position, ref.arms[k].frames.ee_position, atol=1e-12)
        np.testing.assert_allclose(fast.arms[k].frames.ee_rotation, ref.arms[k].frames.ee_rotation, atol=1e-12)
        np.testing.assert_allclose(fast.jacobians[k], ref.jacobians[k], atol=1e-12)
        np.testing.assert_allclose(fast.jdot_qdot[k], ref.jdot_qdot[k], atol=1e-11)


def test_planar_kernel_with_in_plane_gravity_and_offsets():
    """Gravity in the plane, z offsets, a flipped axis and base yaw: still equal to the general kernel."""
    import yaml

    from coop_dynamics.model import system_from_dict

    data = yaml.safe_load((CONFIG / "paper.yaml").read_text())
    data["gravity"] = [0.0, -9.81, 0.0]
    data["arms"][0]["links"][1]["axis"] = [0, 0, -1]
    data["arms"][0]["initial_positions_deg"][1] = -data["arms"][0]["initial_positions_deg"][1]
    data["arms"][1]["base"]["xyz"][2] = 0.1
    for arm in data["arms"]:
        arm.pop("grasp")
    data["grasps"] = "midpoint"
    system = system_from_dict(data)
    assert planar_constants(system) is not None
    rng = np.random.default_rng(3)
    q = system.initial_positions + rng.normal(size=6) * 0.1
    dq = rng.normal(size=6)
    fast, ref = chain_terms(system, q, dq), chain_terms(system, q, dq, kernel="general")
    for k in range(2):
        np.testing.assert_allclose(fast.arms[k].remaining, ref.arms[k].remaining, atol=1e-11)
        np.testing.assert_allclose(fast.arms[k].frames.ee_position, ref.arms[k].frames.ee_position, atol=1e-12)
    np.testing.assert_allclose(fast.s, ref.s, atol=1e-12)
    tau = rng.normal(size=6)
    np.testing.assert_allclose(forward_dynamics(system, q, dq, tau, fast).ddq,
                               forward_dynamics(system, q, dq, tau, ref).ddq, atol=1e-9)
    ddq = rng.normal(size=6)
    for method in ("zero_internal", "optimal"):
        np.testing.assert_allclose(inverse_dynamics(system, q, dq, ddq, method, terms=fast).tau,
                                   inverse_dynamics(system, q, dq, ddq, method, terms=ref).tau, atol=1e-10)
