"""coop_dynamics.dynamics.gibbs_appell: I_m and Re_m of eq. (10) against the Gibbs function and against energy.

* I_m is the Hessian and -Re_m the gradient (at ddq = 0) of the Gibbs function S(ddq), which is
  exactly quadratic in ddq: differences with a step of 1 are exact up to round-off.
* Independently of the acceleration recursion: the kinetic energy 1/2 dq^T I dq equals the sum of
  1/2 m v_c^2 + 1/2 w^T I w with v_c and w from finite differences of the link placements; the
  gravity part of Re is -dV/dq; the velocity part is Lagrange's -(dI/dt dq - 1/2 d(dq^T I dq)/dq).
"""

from __future__ import annotations

import numpy as np
import pytest
from core_fixtures import angular_velocity_fd, assert_close, assert_small, paper_system, random_spatial_arm

from coop_dynamics.dynamics.gibbs_appell import arm_dynamics, gibbs_function
from coop_dynamics.model.kinematics import arm_frames

G_SPACE = np.array([0.3, -1.2, -9.81])


def _cases():
    rng = np.random.default_rng(30)
    out = []
    arm = paper_system().arms[0]
    out.append(
        (
            "paper arm 1, in-plane gravity",
            arm,
            rng.uniform(-np.pi, np.pi, 3),
            rng.normal(size=3),
            np.array([0.0, -9.81, 0.0]),
        )
    )
    for seed in (3, 4):
        arm = random_spatial_arm(np.random.default_rng(seed), 6, f"r{seed}")
        out.append((f"random 6R #{seed}", arm, rng.uniform(-np.pi, np.pi, 6), rng.normal(size=6) * 2, G_SPACE))
    return out


CASES = _cases()
IDS = [c[0] for c in CASES]


@pytest.mark.parametrize("name,arm,q,dq,g", CASES, ids=IDS)
def test_inertia_is_the_hessian_and_re_the_gradient_of_the_gibbs_function(name, arm, q, dq, g):
    n = arm.dof
    dyn = arm_dynamics(arm, q, dq, g)
    s = lambda a: float(gibbs_function(arm, q, dq, a, g))  # noqa: E731
    e = np.eye(n)
    s0 = s(np.zeros(n))
    hess = np.array([[s(e[j] + e[k]) - s(e[j]) - s(e[k]) + s0 for k in range(n)] for j in range(n)])
    grad = np.array([(s(e[j]) - s(-e[j])) / 2 for j in range(n)])
    assert_close(dyn.inertia, hess, 1e-10, f"{name}: I = d2S/dddq2")
    assert_close(-dyn.remaining, grad, 1e-10, f"{name}: -Re = dS/dddq at ddq = 0")
    # S really is quadratic: the second-order model predicts S anywhere
    a = np.random.default_rng(1).normal(size=n) * 3
    assert s(a) == pytest.approx(s0 - dyn.remaining @ a + 0.5 * a @ dyn.inertia @ a, rel=1e-11, abs=1e-9)


@pytest.mark.parametrize("name,arm,q,dq,g", CASES, ids=IDS)
def test_inertia_is_symmetric_positive_definite(name, arm, q, dq, g):
    inertia = arm_dynamics(arm, q, dq, g).inertia
    assert_close(inertia, inertia.T, 1e-14, "symmetric")
    assert np.linalg.eigvalsh(inertia)[0] > 1e-6


def _kinetic_energy_from_placements(arm, q, dq, h=1e-6):
    """sum_i 1/2 m_i |v_ci|^2 + 1/2 w_i^T (R_i I_i R_i^T) w_i, velocities by central differences."""
    fp, fm, f0 = arm_frames(arm, q + h * dq), arm_frames(arm, q - h * dq), arm_frames(arm, q)
    e = 0.0
    for i, link in enumerate(arm.links):
        v = (fp.com[i] - fm.com[i]) / (2 * h)
        w = angular_velocity_fd(lambda s: fp.rotation[i] if s > 0 else fm.rotation[i], h)
        r = f0.rotation[i]
        e += 0.5 * link.mass * v @ v + 0.5 * w @ (r @ link.inertia @ r.T) @ w
    return e


@pytest.mark.parametrize("name,arm,q,dq,g", CASES, ids=IDS)
def test_kinetic_energy_from_finite_differences_of_the_links(name, arm, q, dq, g):
    inertia = arm_dynamics(arm, q, dq, g).inertia
    ke = 0.5 * dq @ inertia @ dq
    assert ke == pytest.approx(_kinetic_energy_from_placements(arm, q, dq), rel=1e-8)
    # and for every unit rate, i.e. every diagonal entry, and a pair (off-diagonal entries)
    for j in range(arm.dof):
        e = np.eye(arm.dof)[j]
        assert 0.5 * inertia[j, j] == pytest.approx(_kinetic_energy_from_placements(arm, q, e), rel=1e-8)
    e = np.eye(arm.dof)
    pair = 0.5 * (e[0] + e[-1]) @ inertia @ (e[0] + e[-1])
    assert pair == pytest.approx(_kinetic_energy_from_placements(arm, q, e[0] + e[-1]), rel=1e-8)


@pytest.mark.parametrize("name,arm,q,dq,g", CASES, ids=IDS)
def test_at_rest_without_gravity_nothing_remains(name, arm, q, dq, g):
    assert_small(arm_dynamics(arm, q, np.zeros(arm.dof), np.zeros(3)).remaining, 1e-15, "Re(q, 0) with g = 0")


def _potential(arm, q, g):
    f = arm_frames(arm, q)
    return -sum(link.mass * f.com[i] @ g for i, link in enumerate(arm.links))


@pytest.mark.parametrize("name,arm,q,dq,g", CASES, ids=IDS)
def test_gravity_term_is_minus_the_gradient_of_the_potential(name, arm, q, dq, g):
    re = arm_dynamics(arm, q, np.zeros(arm.dof), g).remaining
    h = 1e-6
    grad = np.array(
        [(_potential(arm, q + h * e, g) - _potential(arm, q - h * e, g)) / (2 * h) for e in np.eye(arm.dof)]
    )
    assert_close(re, -grad, 1e-7, f"{name}: Re(q, 0) = -dV/dq")
    # gravity enters linearly and separately from the velocity terms
    both = arm_dynamics(arm, q, dq, g).remaining
    vel = arm_dynamics(arm, q, dq, np.zeros(3)).remaining
    assert_close(both, re + vel, 1e-12, "Re(q, dq; g) = Re(q, 0; g) + Re(q, dq; 0)")


@pytest.mark.parametrize("name,arm,q,dq,g", CASES, ids=IDS)
def test_velocity_terms_are_lagranges(name, arm, q, dq, g):
    """With g = 0: Re = -(dI/dt dq - 1/2 d(dq^T I dq)/dq), dI/dq_k by central differences of I(q)."""
    n = arm.dof
    h = 1e-6
    inertia_at = lambda qq: arm_dynamics(arm, qq, np.zeros(n), np.zeros(3)).inertia  # noqa: E731
    d_inertia = [(inertia_at(q + h * e) - inertia_at(q - h * e)) / (2 * h) for e in np.eye(n)]
    i_dot = sum(dk * dq[k] for k, dk in enumerate(d_inertia))
    dt_dq = np.array([0.5 * dq @ dk @ dq for dk in d_inertia])
    expected = -(i_dot @ dq - dt_dq)
    re = arm_dynamics(arm, q, dq, np.zeros(3)).remaining
    assert_close(re, expected, 1e-7, f"{name}: Coriolis and centripetal terms")
    # they are quadratic in dq and do no work: dq^T (Re + 1/2 dI/dt dq) = 0 (skew-symmetry of I-dot - 2C)
    assert_close(arm_dynamics(arm, q, 2 * dq, np.zeros(3)).remaining, 4 * re, 1e-12, "quadratic in dq")
    assert dq @ re == pytest.approx(-0.5 * dq @ i_dot @ dq, rel=1e-7, abs=1e-9)


def test_batched_equals_single():
    arm = CASES[1][1]
    rng = np.random.default_rng(31)
    q, dq = rng.normal(size=(2, 3, 2, 6))
    dyn = arm_dynamics(arm, q, dq, G_SPACE)
    assert dyn.inertia.shape == (3, 2, 6, 6) and dyn.remaining.shape == (3, 2, 6)
    one = arm_dynamics(arm, q[1, 0], dq[1, 0], G_SPACE)
    assert_close(dyn.inertia[1, 0], one.inertia, 1e-14, "I batched")
    assert_close(dyn.remaining[1, 0], one.remaining, 1e-13, "Re batched")
    assert_close(
        gibbs_function(arm, q, dq, dq, G_SPACE)[1, 0],
        gibbs_function(arm, q[1, 0], dq[1, 0], dq[1, 0], G_SPACE),
        1e-13,
        "S batched",
    )


def test_paper_arm_inertia_by_hand():
    """Planar 3R, q = 0 (straight along x): I_11 = sum_i (m_i x_ci^2 + Izz_i) about joint 1."""
    arm = paper_system().arms[0]
    inertia = arm_dynamics(arm, np.zeros(3), np.zeros(3), np.zeros(3)).inertia
    lengths = np.array([0.6, 0.6, 0.05])
    starts = np.r_[0.0, np.cumsum(lengths)[:-1]]
    m = np.array([link.mass for link in arm.links])
    izz = np.array([link.inertia[2, 2] for link in arm.links])
    for j in range(3):
        xc = starts + lengths / 2 - starts[j]
        expected = sum(m[i] * xc[i] ** 2 + izz[i] for i in range(j, 3))
        assert inertia[j, j] == pytest.approx(expected, rel=1e-13)
