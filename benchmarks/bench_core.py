"""Core speed benchmark: coop_dynamics beside the leanest Pinocchio-from-Python step we could write.

Run: ``.venv/bin/python benchmarks/bench_core.py [--repeat N] [--quick] [--json out.json]``

Two systems in one run: the paper's planar pair (config/paper.yaml; its 2 s run under the
constant torques, 2001 samples) and two Franka Pandas (config/two_pandas.yaml; the box moved
5 cm along x and turned 0.1 rad about z by a quintic point-to-point path over 2 s, sampled at
1 ms = 2001 samples, turned into joint motion by ``closed_chain_ik``). ``--quick`` shortens the
Pandas' move to 0.2 s (201 samples) and the repeats, for a smoke run.

The anchor is :class:`lean_pinocchio.LeanPinocchio` (benchmarks/lean_pinocchio.py, its
docstring says how it is built and what else was tried): one Pinocchio model of all arms; the
zero-internal inverse dynamics is ONE ``pin.rnea`` (each arm carries 1/r of the object),
``optimal`` adds a joint Jacobian and a small LAPACK solve; the control step adds FK, the
object frames' Jacobians and classical accelerations and one LAPACK solve for the arms. The
script checks that it gives coop_dynamics' torques (and capacities) before timing anything.

Rows (each: ours µs, anchor µs, ratio, goal):

* one-sample ``inverse_dynamics`` per method (ratio ours / anchor, goal <= 0.25);
* ``Controller.step`` per method, what id_node calls per message (ours / anchor, goal <= 0.25;
  paper also <= 15 µs absolute);
* inverse dynamics of the whole trajectory, one vectorised call, against the anchor's
  per-sample loop (speed-up anchor / ours, goal >= 10);
* the exact DLCC (``load_capacity``) against (a) the anchor's per-sample loop computing the same
  affine payload terms and the same closed form (goal >= 10) and (b) our own bisection
  ``load_capacity_bisection`` to 1e-6 kg (goal >= 30; the number of full ID solves it made
  is printed, and the closed form's cost in trajectory-ID units);
* the bounded QP distribution, a single-sample ``inverse_dynamics(..., "bounded")`` call, median
  over every 20th sample (goal <= 200 µs);
* a 2 s forward simulation at 1 ms (``simulate``): wall time, real-time factor (goal >= 2).

Timing: ours and the anchor are measured in interleaved rounds (so both see the same load on
this shared 2-core machine), each row the best round of ``--repeat``-scaled rounds; the load
average is printed at the start and the end.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from lean_pinocchio import _Alternatives, best_of  # noqa: E402  (LeanPinocchio + the routes it did not keep)

import coop_dynamics.load.capacity as capacity_module  # noqa: E402
from coop_dynamics.control.controller import Controller  # noqa: E402
from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik  # noqa: E402
from coop_dynamics.dynamics.simulation import simulate  # noqa: E402
from coop_dynamics.dynamics.trajectory import object_path_from_joints, quintic_path  # noqa: E402
from coop_dynamics.load.capacity import load_capacity, load_capacity_bisection  # noqa: E402
from coop_dynamics.load.inverse import inverse_dynamics  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.kinematics import object_pose  # noqa: E402
from coop_dynamics.model.rotations import rotation_exp  # noqa: E402

METHODS = ("zero_internal", "optimal")


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def workload(name: str, quick: bool):
    """(system, trajectory, object path, how it was made) of one benchmark system."""
    system = load_system(ROOT / "config" / f"{name}.yaml")
    if system.workspace == "planar":
        traj = simulate(system, None, 2.0, 1e-3)
        return system, traj, object_path_from_joints(system, traj), "2 s run under the constant torques"
    # quick: 0.2 s, the move scaled by (0.2 / 2)^2 so the accelerations are the full run's
    duration, scale = (0.2, 0.01) if quick else (2.0, 1.0)
    p0, r0 = object_pose(system, system.initial_positions)
    move, turn = scale * np.array([0.05, 0.0, 0.0]), scale * np.array([0.0, 0.0, 0.1])
    path = quintic_path(p0, r0, p0 + move, rotation_exp(turn) @ r0, duration, 1e-3)
    t0 = time.perf_counter()
    traj = closed_chain_ik(system, path)
    how = (
        f"quintic move {move[0] * 100:g} cm, {turn[2]:g} rad over {duration:g} s "
        f"(closed_chain_ik {time.perf_counter() - t0:.1f} s)"
    )
    return system, traj, path, how


def reference_sample(system, path, k: int):
    """The path's sample k, nudged (2 mm, 0.01 rad, a little twist) so the PD terms are not zero."""
    planar = system.task_dim == 3
    dp = np.array([2e-3, -1e-3, 0.0 if planar else 1e-3])
    dr = np.array([0.0, 0.0, 0.01]) if planar else np.array([0.005, -0.005, 0.01])
    dv = np.array([0.01, 0.01, 0.0, 0.0, 0.0, 0.02]) if planar else np.full(6, 0.01)
    return path.position[k] + dp, rotation_exp(dr) @ path.rotation[k], path.velocity[k] + dv, path.acceleration[k]


def rel_err(a, b) -> float:
    b = np.asarray(b, float)
    return float(np.max(np.abs(np.asarray(a, float) - b))) / max(1.0, float(np.max(np.abs(b))))


def bench_system(name: str, args, rows: list[dict]) -> dict:
    rep = args.repeat
    system, traj, path, how = workload(name, args.quick)
    q, dq, ddq, t = traj.q, traj.dq, traj.ddq, traj.t
    n_t = len(t)
    anchor = _Alternatives(system)  # a LeanPinocchio; its textbook route is quoted beside the one-sample rows
    k = int(0.35 * (n_t - 1))  # mid-move: velocities and accelerations are not zero
    qk, dqk, ddqk = q[k], dq[k], ddq[k]
    ref = reference_sample(system, path, k)
    kp, kd = np.full(6, 100.0), np.full(6, 20.0)
    info = {"system": name, "samples": n_t, "trajectory": how, "sample": k}
    print(f"\n{name}: {system.dof} joints, {n_t} samples ({how}); single-sample rows at sample {k}")

    def row(what, ours, anchor_s=None, ratio=None, goal="", met=None, note=""):
        r = {
            "system": name,
            "what": what,
            "ours_us": ours * 1e6,
            "anchor_us": None if anchor_s is None else anchor_s * 1e6,
            "ratio": ratio,
            "goal": goal,
            "met": met,
            "note": note,
        }
        rows.append(r)
        return r

    # -- the anchor computes our numbers (or every ratio below is meaningless)
    for method in METHODS:
        err = rel_err(
            anchor.inverse_dynamics(qk, dqk, ddqk, method), inverse_dynamics(system, qk, dqk, ddqk, method).tau
        )
        c = Controller(system, method, kp=kp, kd=kd)
        err2 = rel_err(anchor.control_step(qk, dqk, *ref, kp, kd, method), c.step(qk, dqk, *ref).result.tau)
        assert err < 1e-9 and err2 < 1e-9, (name, method, err, err2)

    # -- one sample
    single_rounds, number = (6, 100) if args.quick else (max(4 * rep, 20), 200)
    textbook = {"zero_internal": anchor.zero_internal_textbook, "optimal": anchor.optimal_frame_jacobians}
    for method in METHODS:
        t_ours, t_anchor, t_text = best_of(
            [
                lambda: inverse_dynamics(system, qk, dqk, ddqk, method),
                lambda: anchor.inverse_dynamics(qk, dqk, ddqk, method),
                lambda: textbook[method](qk, dqk, ddqk),
            ],
            single_rounds,
            number,
        )
        ratio = t_ours / t_anchor
        what = (
            "rnea + FK + frame terms + Y, J^T W^+ Y in numpy"
            if method == "zero_internal"
            else "computeFrameJacobian x r instead of data.J"
        )
        row(
            f"inverse_dynamics, one sample, {method}",
            t_ours,
            t_anchor,
            ratio,
            "ours/anchor <= 0.25",
            ratio <= 0.25,
            f"anchor's other route ({what}): {t_text * 1e6:.1f} µs, ours/that {t_ours / t_text:.2f}",
        )
    for method in METHODS:
        c = Controller(system, method, kp=kp, kd=kd)
        t_ours, t_anchor = best_of(
            [lambda: c.step(qk, dqk, *ref), lambda: anchor.control_step(qk, dqk, *ref, kp, kd, method)],
            single_rounds,
            number,
        )
        ratio = t_ours / t_anchor
        goal, met = "ours/anchor <= 0.25", ratio <= 0.25
        if system.workspace == "planar":
            goal, met = goal + " and ours <= 15 µs", met and t_ours <= 15e-6
        row(
            f"Controller.step, {method}",
            t_ours,
            t_anchor,
            ratio,
            goal,
            met,
            ("compiled kernel" if c.compiled else "numpy reference (kernel not built)")
            + "; ours returns the lazy output",
        )

    # -- whole trajectory
    traj_rounds = 2 if args.quick else max(2 * rep, 3)
    for method in METHODS:
        ours_tau = inverse_dynamics(system, q, dq, ddq, method).tau
        assert rel_err(anchor.trajectory_inverse_dynamics(q, dq, ddq, method), ours_tau) < 1e-9
        t_ours, t_anchor = best_of(
            [
                lambda: inverse_dynamics(system, q, dq, ddq, method),
                lambda: anchor.trajectory_inverse_dynamics(q, dq, ddq, method),
            ],
            traj_rounds,
        )
        ratio = t_anchor / t_ours
        row(
            f"inverse dynamics of the {n_t}-sample trajectory, {method}",
            t_ours,
            t_anchor,
            ratio,
            "anchor/ours >= 10",
            ratio >= 10,
            "anchor: per-sample loop",
        )

    # -- closed-chain IK of the whole path (issue 20: <= 10x the batch ID per sample, and absolute per-sample goals)
    from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik_reference

    q_start = q[0]
    back = closed_chain_ik(system, path, q_start)
    assert rel_err(back.q, q) < 1e-9, (name, rel_err(back.q, q))  # the path's own joints, back
    t_ik, t_id = best_of(
        [lambda: closed_chain_ik(system, path, q_start), lambda: inverse_dynamics(system, q, dq, ddq, "zero_internal")],
        traj_rounds,
    )
    ik_goal = 10e-6 if system.workspace == "planar" else 20e-6
    few = type(path)(path.t[:50], path.position[:50], path.rotation[:50], path.velocity[:50], path.acceleration[:50])
    t_ref = min(best_of([lambda: closed_chain_ik_reference(system, few, q_start)], 1)) / 50
    row(
        f"closed-chain IK per sample ({n_t} samples)",
        t_ik / n_t,
        t_id / n_t,
        t_ik / t_id,
        f"IK/ID per sample <= 10 and IK <= {ik_goal * 1e6:.0f} µs",
        t_ik / t_id <= 10 and t_ik / n_t <= ik_goal,
        f"anchor column: our batch inverse dynamics per sample (zero_internal) in the same rounds; the numpy "
        f"reference {t_ref * 1e6:.0f} µs per sample ({t_ref * n_t / t_ik:.0f}x)",
    )

    # -- exact DLCC
    solves = [0]

    def counted_inverse_dynamics(*a, **kw):
        solves[0] += 1
        return inverse_dynamics(*a, **kw)

    for method in METHODS:
        exact = load_capacity(system, t, q, dq, ddq, method).capacity_kg
        mine = anchor.capacity(q, dq, ddq, method)
        assert (np.isnan(mine) and np.isnan(exact)) or abs(mine - exact) <= 1e-9 * max(1.0, abs(exact)), (
            name,
            method,
            exact,
            mine,
        )
        t_exact, t_anchor, t_id = best_of(
            [
                lambda: load_capacity(system, t, q, dq, ddq, method),
                lambda: anchor.capacity(q, dq, ddq, method),
                lambda: inverse_dynamics(system, q, dq, ddq, method),
            ],
            traj_rounds,
        )
        ratio = t_anchor / t_exact
        row(
            f"exact DLCC ({exact:.4f} kg), {method}",
            t_exact,
            t_anchor,
            ratio,
            "anchor/ours >= 10",
            ratio >= 10,
            f"anchor: per-sample payload terms + the same closed form; ours = {t_exact / t_id:.2f} trajectory IDs",
        )
        solves[0] = 0
        capacity_module.inverse_dynamics = counted_inverse_dynamics
        try:
            bis = load_capacity_bisection(system, t, q, dq, ddq, method, tolerance=1e-6)
        finally:
            capacity_module.inverse_dynamics = inverse_dynamics
        assert (np.isnan(bis) and np.isnan(exact)) or abs(bis - exact) < 1e-6, (name, method, exact, bis)  # to 1e-6 kg
        # the bisection (~30 solves) and the closed form in interleaved rounds of their own, so that both
        # see the same moment of this VM, whose speed moves by 2x within minutes
        t_exact2, t_bis = best_of(
            [
                lambda: load_capacity(system, t, q, dq, ddq, method),
                lambda: load_capacity_bisection(system, t, q, dq, ddq, method, tolerance=1e-6),
            ],
            2 if args.quick else max(3, rep),
        )
        ratio = t_bis / t_exact2
        row(
            f"exact DLCC vs bisection to 1e-6 kg, {method}",
            t_exact2,
            None,
            ratio,
            "bisection/ours >= 30",
            ratio >= 30,
            f"bisection {t_bis * 1e3:.1f} ms, {solves[0]} trajectory ID solves",
        )

    # -- bounded QP, single-sample calls
    fb, mb = (0.5, 0.1) if system.workspace == "planar" else (5.0, 1.0)
    per = []
    for i in range(0, n_t, 20):
        per.append(
            min(
                best_of(
                    [
                        lambda: inverse_dynamics(
                            system, q[i], dq[i], ddq[i], "bounded", internal_force_bound=fb, internal_moment_bound=mb
                        )
                    ],
                    3 if args.quick else 5,
                )
            )
        )
    med = float(np.median(per))
    row(
        "bounded QP, single-sample inverse_dynamics call (median)",
        med,
        None,
        None,
        "<= 200 µs",
        med <= 200e-6,
        f"|F_I| <= {fb:g} N, {mb:g} N m; {len(per)} samples, max {max(per) * 1e6:.0f} µs",
    )

    # -- forward simulation (counting the steps whose loop closure needed the numpy projection)
    import coop_dynamics.dynamics.simulation as simulation_module

    projections = [0]
    project_position = simulation_module.project_position

    def counted_projection(*a, **kw):
        projections[0] += 1
        return project_position(*a, **kw)

    simulation_module.project_position = counted_projection
    try:
        t_sim = min(best_of([lambda: simulate(system, None, 2.0, 1e-3)], 1 if args.quick else 3))
    finally:
        simulation_module.project_position = project_position
    runs = 1 if args.quick else 3
    row(
        "2 s forward simulation at 1 ms (simulate)",
        t_sim,
        None,
        2.0 / t_sim,
        "real-time factor >= 2",
        2.0 / t_sim >= 2,
        f"ratio = simulated / wall time; {(projections[0] - runs) // runs} of 2000 steps "
        "re-projected by the numpy project_position/velocity",
    )
    return info


def fmt_us(x) -> str:
    if x is None:
        return "—"
    return f"{x:.1f}" if x < 1000 else f"{x:,.0f}"


def table(rows: list[dict]) -> str:
    lines = [
        "| system | benchmark | ours µs | anchor µs | ratio | goal | met | note |",
        "|---|---|---:|---:|---:|---|---|---|",
    ]
    for r in rows:
        ratio = "—" if r["ratio"] is None else f"{r['ratio']:.3g}"
        met = "—" if r["met"] is None else ("yes" if r["met"] else "**no**")
        lines.append(
            f"| {r['system']} | {r['what']} | {fmt_us(r['ours_us'])} | {fmt_us(r['anchor_us'])} | {ratio} | "
            f"{r['goal']} | {met} | {r['note']} |"
        )
    return "\n".join(lines)


def code_state() -> dict:
    def git(*cmd):
        try:
            return subprocess.run(["git", *cmd], cwd=ROOT, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    import pinocchio as pin

    from coop_dynamics.dynamics import kernel

    return {
        "git_head": git("rev-parse", "--short", "HEAD"),
        "coop_dynamics_modified": bool(git("status", "--porcelain", "coop_dynamics")),
        "compiled_kernel": kernel.available(),
        "pinocchio": pin.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="scales the number of timing rounds (default 5)")
    ap.add_argument("--quick", action="store_true", help="a fast smoke run: 0.2 s Panda move, few rounds")
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--systems", default="paper,two_pandas", help="config names (default paper,two_pandas)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    load_start = load_average()
    state = code_state()
    print(f"load average at start: {load_start}; {state}")
    rows: list[dict] = []
    infos = [bench_system(name, args, rows) for name in args.systems.split(",")]
    load_end = load_average()
    print()
    print(table(rows))
    print(f"\nload average at start {load_start}, at end {load_end}; wall {time.perf_counter() - t_start:.0f} s")
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "rows": rows,
                    "systems": infos,
                    "load_average_start": load_start,
                    "load_average_end": load_end,
                    "code": state,
                    "quick": args.quick,
                    "repeat": args.repeat,
                },
                indent=2,
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
