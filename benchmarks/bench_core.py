"""Core speed benchmark: coop_dynamics beside Pinocchio doing the same computation from Python.

Run: ``.venv/bin/python benchmarks/bench_core.py [--repeat N] [--json out.json]``

Every row is measured in this one run and reported as a ratio, since absolute times on a
shared 2-core machine are noisy. Pinocchio's side computes the same inverse dynamics as
coop_dynamics' ``zero_internal`` / ``optimal`` (crba, rnea, frame Jacobians and classical
accelerations per arm, then the same grasp/object algebra in numpy); the script checks that
both give the same torques before timing them.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

from coop_dynamics.capacity import load_capacity, load_capacity_bisection  # noqa: E402
from coop_dynamics.distribution import inverse_dynamics  # noqa: E402
from coop_dynamics.model import load_system  # noqa: E402
from coop_dynamics.rotations import skew  # noqa: E402
from coop_dynamics.simulation import simulate  # noqa: E402


def best_of(fn, repeat: int, number: int = 1) -> float:
    """Smallest mean time per call over ``repeat`` rounds of ``number`` calls, s."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


class PinocchioID:
    """The closed-chain inverse dynamics with Pinocchio's arm terms (per sample)."""

    def __init__(self, system) -> None:
        import pinocchio as pin
        from oracles import arm_model

        self.pin = pin
        self.system = system
        self.models = [arm_model(arm, system.gravity) for arm in system.arms]
        self.datas = [m.createData() for m, _ in self.models]
        self.rows = list(system.task_rows)

    def __call__(self, q, dq, ddq, method: str):
        pin, s, rows = self.pin, self.system, self.rows
        d, r = s.task_dim, len(s.arms)
        taus, jts, svec = [], [], []
        acc_c = None
        for k, ((model, ee), data, sl, arm) in enumerate(zip(self.models, self.datas, s.arm_slices, s.arms)):
            qk, vk, ak = q[sl], dq[sl], ddq[sl]
            taus.append(pin.rnea(model, data, qk, vk, ak).copy())  # I ddq - Re
            pin.forwardKinematics(model, data, qk, vk, ak)
            pin.updateFramePlacements(model, data)
            pin.computeJointJacobians(model, data, qk)
            jac = pin.getFrameJacobian(model, data, ee, pin.LOCAL_WORLD_ALIGNED)[rows]
            jts.append(jac.T)
            rot = data.oMf[ee].rotation
            sk = rot @ arm.grasp_position
            svec.append(sk)
            if k == 0:
                a = pin.getFrameClassicalAcceleration(model, data, ee, pin.LOCAL_WORLD_ALIGNED).vector
                w = pin.getFrameVelocity(model, data, ee, pin.LOCAL_WORLD_ALIGNED).angular
                alpha = a[3:]
                a_c = a[:3] + np.cross(alpha, sk) + np.cross(w, np.cross(w, sk))
                rot_c = rot @ arm.grasp_rotation
                kc = rot_c @ s.obj.inertia @ rot_c.T
                y6 = np.concatenate([s.obj.mass * (a_c - s.gravity), kc @ alpha + np.cross(w, kc @ w)])
        y = y6[rows]
        w_inv = []
        for sk in svec:
            m = np.eye(6)
            m[3:, :3] = skew(sk)
            w_inv.append(m[rows][:, rows])
        w_plus = np.vstack(w_inv) / r
        f0 = w_plus @ y
        jt = np.zeros((s.dof, r * d))
        for k, sl in enumerate(s.arm_slices):
            jt[sl, k * d:(k + 1) * d] = jts[k]
        tau0 = np.concatenate(taus) + jt @ f0
        if method == "zero_internal":
            return tau0
        v = np.zeros((r * d, (r - 1) * d))
        for k in range(1, r):
            v[:d, (k - 1) * d:k * d] = -w_inv[0]
            v[k * d:(k + 1) * d, (k - 1) * d:k * d] = w_inv[k]
        g = jt @ v
        z = -np.linalg.solve(g.T @ g, g.T @ tau0)
        return tau0 + g @ z


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    system = load_system(ROOT / "config" / "paper.yaml")
    rows_out = []

    t0 = time.perf_counter()
    traj = simulate(system, None, 2.0, 1e-3)
    t_sim = time.perf_counter() - t0
    q, dq, ddq = traj.q, traj.dq, traj.ddq
    k = 700
    pid = PinocchioID(system)
    for method in ("zero_internal", "optimal"):
        ours = inverse_dynamics(system, q[k], dq[k], ddq[k], method).tau
        theirs = pid(q[k], dq[k], ddq[k], method)
        assert np.allclose(ours, theirs, atol=1e-9), (method, ours, theirs)
        t_ours = best_of(lambda: inverse_dynamics(system, q[k], dq[k], ddq[k], method), args.repeat, 200)
        t_pin = best_of(lambda: pid(q[k], dq[k], ddq[k], method), args.repeat, 200)
        rows_out.append({"what": f"one ID step incl. kinematics, {method}", "ours_s": t_ours, "reference_s": t_pin,
                         "reference": "Pinocchio per sample", "ratio": t_ours / t_pin, "goal": "<= 1.0"})
    for method in ("zero_internal", "optimal"):
        t_ours = best_of(lambda: inverse_dynamics(system, q, dq, ddq, method), args.repeat)
        t_pin = best_of(lambda: [pid(q[i], dq[i], ddq[i], method) for i in range(len(q))], max(1, args.repeat // 2))
        rows_out.append({"what": f"ID of {len(q)}-sample trajectory, {method}", "ours_s": t_ours, "reference_s": t_pin,
                         "reference": "Pinocchio per-sample loop", "ratio": t_pin / t_ours, "goal": ">= 10 (speed-up)"})
    import coop_dynamics.capacity as capacity_module

    solves = [0]

    def counted_inverse_dynamics(*a, **kw):
        solves[0] += 1
        return inverse_dynamics(*a, **kw)

    for method in ("zero_internal", "optimal"):
        exact = load_capacity(system, traj.t, q, dq, ddq, method).capacity_kg
        t_exact = best_of(lambda: load_capacity(system, traj.t, q, dq, ddq, method), args.repeat)
        t_id = best_of(lambda: inverse_dynamics(system, q, dq, ddq, method), args.repeat)
        # the ratio is about the bisection's number of full ID solves: the closed form costs
        # about one (the table prints both, and the bisection at its default tolerance too)
        for tol in (1e-6, 1e-7):
            solves[0] = 0
            capacity_module.inverse_dynamics = counted_inverse_dynamics
            try:
                t0 = time.perf_counter()
                bis = load_capacity_bisection(system, traj.t, q, dq, ddq, method, tolerance=tol)
                t_bis = time.perf_counter() - t0
            finally:
                capacity_module.inverse_dynamics = inverse_dynamics
            assert abs(bis - exact) < 1e-6, (exact, bis)  # the same answer to 1e-6 kg
            rows_out.append({"what": f"capacity, {method} ({exact:.4f} kg), bisection to {tol:g} kg",
                             "ours_s": t_exact, "reference_s": t_bis,
                             "reference": f"bisection: {solves[0]} ID solves; closed form = {t_exact / t_id:.2f} ID",
                             "ratio": t_bis / t_exact, "goal": ">= 30 (speed-up)"})
    from coop_dynamics.bounded import bounded_distribution
    from coop_dynamics.capacity import best_capacity
    from coop_dynamics.closed_chain import chain_terms

    sub = slice(0, len(q), 20)
    terms_sub = [chain_terms(system, q[i], dq[i]) for i in range(0, len(q), 20)]
    per = []
    for j, i in enumerate(range(0, len(q), 20)):
        t0 = time.perf_counter()
        bounded_distribution(system, q[i], dq[i], ddq[i], force_bound=0.5, moment_bound=0.1, terms=terms_sub[j])
        per.append(time.perf_counter() - t0)
    t_batch = best_of(lambda: bounded_distribution(system, q[sub], dq[sub], ddq[sub], force_bound=0.5,
                                                   moment_bound=0.1), 1)
    rows_out.append({"what": "bounded QP distribution, median per sample (single-sample call)",
                     "ours_s": float(np.median(per)), "reference_s": 200e-6, "reference": "goal 200 us",
                     "ratio": 200e-6 / float(np.median(per)), "goal": ">= 1 (i.e. <= 200 us)"})
    rows_out.append({"what": "bounded QP distribution, per sample in a batch",
                     "ours_s": t_batch / len(range(0, len(q), 20)), "reference_s": 200e-6, "reference": "goal 200 us",
                     "ratio": 200e-6 / (t_batch / len(range(0, len(q), 20))), "goal": ">= 1"})
    t_best = best_of(lambda: best_capacity(system, traj.t, q, dq, ddq), 1)
    rows_out.append({"what": f"best achievable capacity, {len(q)} samples (LP)", "ours_s": t_best,
                     "reference_s": 2.0, "reference": "goal 2 s", "ratio": 2.0 / t_best, "goal": ">= 1 (i.e. <= 2 s)"})
    rows_out.append({"what": "2 s forward simulation at 1 ms (RK4 + projection)", "ours_s": t_sim, "reference_s": 2.0,
                     "reference": "simulated time", "ratio": 2.0 / t_sim, "goal": ">= 2 (i.e. <= 1 s)"})
    print(f"{'benchmark':58s} {'ours':>10s} {'reference':>10s} {'ratio':>8s}  goal")
    for r in rows_out:
        print(f"{r['what']:58s} {r['ours_s'] * 1e3:8.3f}ms {r['reference_s'] * 1e3:8.3f}ms {r['ratio']:8.2f}  {r['goal']}"
              f"  [{r['reference']}]")
    if args.json:
        Path(args.json).write_text(json.dumps(rows_out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
