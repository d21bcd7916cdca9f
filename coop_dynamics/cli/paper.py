"""Reproduce the paper's example end to end (section 3): forward run, both distributions, DLCC.

``coop-dynamics paper [--out DIR]`` runs it and prints our numbers beside the paper's.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from coop_dynamics.dynamics.closed_chain import kinetic_energy, potential_energy
from coop_dynamics.dynamics.simulation import simulate
from coop_dynamics.errors import NonFiniteError
from coop_dynamics.load.capacity import load_capacity, load_capacity_bisection
from coop_dynamics.load.distribution import energy_cost
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.config import default_config_path, load_system
from coop_dynamics.model.kinematics import loop_closure_error, object_pose

#: the paper's reported results (section 3)
PAPER = {
    "capacity_zero_internal_kg": 24.21,
    "capacity_optimal_kg": 98.81,
    "energy_ratio_zero_internal_over_optimal": 1.4,
}


def reproduce(
    out_dir: Path | None = None,
    progress: bool = True,
    config: str | None = None,
    duration: float = 2.0,
    dt: float = 1e-3,
) -> dict:
    """Run the example; returns (and optionally writes to ``out_dir/paper_summary.json``) the numbers."""
    from coop_dynamics.io.progress import Progress

    system = load_system(config or default_config_path())
    t0 = time.perf_counter()
    traj = simulate(system, None, duration, dt, progress=Progress("forward dynamics", progress))
    t_sim = time.perf_counter() - t0
    energy = kinetic_energy(system, traj.q, traj.dq) + potential_energy(system, traj.q)
    power = np.sum(traj.tau * traj.dq, axis=1)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(traj.t))])
    p_c, _ = object_pose(system, traj.q)
    out: dict = {
        "config": str(system.source),
        "duration_s": duration,
        "dt_s": dt,
        "forward": {
            "final_joint_angles_deg": dict(zip(system.joint_names, np.degrees(traj.q[-1]).round(6).tolist())),
            "object_start_m": p_c[0].tolist(),
            "object_end_m": p_c[-1].tolist(),
            "loop_closure_error_max": loop_closure_error(system, traj.q),
            "energy_balance_error_J": float(np.max(np.abs(energy - energy[0] - work))),
            "work_done_J": float(work[-1]),
            "simulation_time_s": t_sim,
        },
    }
    methods: dict[str, dict[str, Any]] = {}
    for method in ("zero_internal", "optimal"):
        res = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, method)
        t1 = time.perf_counter()
        cap = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, method)
        t_cap = time.perf_counter() - t1
        t1 = time.perf_counter()
        bis = load_capacity_bisection(system, traj.t, traj.q, traj.dq, traj.ddq, method, tolerance=1e-7)
        t_bis = time.perf_counter() - t1
        mech = float(np.trapezoid(np.sum(np.abs(res.tau * traj.dq), axis=1), traj.t))
        methods[method] = {
            "energy_half_tau_sq": energy_cost(res.tau, traj.t),
            "mechanical_energy_abs_J": mech,
            "max_abs_internal_wrench": float(np.max(np.abs(res.internal_wrench))),
            "capacity": cap.to_dict(),
            "capacity_bisection_kg": bis,
            "capacity_time_closed_form_s": t_cap,
            "capacity_time_bisection_s": t_bis,
            "torques": res.tau,
        }
    ez, eo = methods["zero_internal"]["energy_half_tau_sq"], methods["optimal"]["energy_half_tau_sq"]
    out["energy_ratio_zero_internal_over_optimal"] = ez / eo
    out["mechanical_energy_ratio"] = (
        methods["zero_internal"]["mechanical_energy_abs_J"] / methods["optimal"]["mechanical_energy_abs_J"]
    )
    assert traj.tau is not None  # simulate() records the torques it applied
    out["applied_torques_energy"] = energy_cost(traj.tau, traj.t)
    out["methods"] = {m: {k: v for k, v in d.items() if k != "torques"} for m, d in methods.items()}
    out["paper"] = PAPER
    _print(out)
    if out_dir is not None:
        from coop_dynamics.io.atomic import atomic_files, write_text_atomic
        from coop_dynamics.io.csvio import write_torques, write_trajectory

        try:
            summary = json.dumps(out, indent=2, sort_keys=True, allow_nan=False)
        except ValueError:
            raise NonFiniteError(
                f"{out_dir / 'paper_summary.json'}: a number of the summary is not finite; not written"
            ) from None
        with atomic_files(out_dir) as staged:  # the four files, or none of them
            write_trajectory(staged("paper_forward.csv"), traj)
            for m, d in methods.items():
                write_torques(staged(f"paper_torques_{m}.csv"), traj.t, d["torques"], system.joint_names)
            write_text_atomic(staged("paper_summary.json"), summary)
        print(f"wrote {out_dir}/paper_forward.csv, paper_torques_*.csv, paper_summary.json")
    return out


def _print(out: dict) -> None:
    m = out["methods"]
    z, o = m["zero_internal"]["capacity"], m["optimal"]["capacity"]
    f = out["forward"]
    print(
        f"forward dynamics, {out['duration_s']} s under the constant torques of Table 1 "
        f"({f['simulation_time_s']:.2f} s to compute):"
    )
    print("  final joint angles (deg): " + ", ".join(f"{k} {v:.3f}" for k, v in f["final_joint_angles_deg"].items()))
    print(
        f"  loop-closure error {f['loop_closure_error_max']:.1e}, energy balance error {f['energy_balance_error_J']:.1e} J"
    )
    rows = [
        ("quantity", "paper", "coop_dynamics"),
        ("DLCC zero internal force (kg)", f"{PAPER['capacity_zero_internal_kg']:.2f}", f"{z['capacity_kg']:.2f}"),
        ("DLCC optimal, equal weights (kg)", f"{PAPER['capacity_optimal_kg']:.2f}", f"{o['capacity_kg']:.2f}"),
        (
            "DLCC ratio optimal / zero internal",
            f"{PAPER['capacity_optimal_kg'] / PAPER['capacity_zero_internal_kg']:.2f}",
            f"{o['capacity_kg'] / z['capacity_kg']:.2f}",
        ),
        ("first motor to saturate (optimal)", "joint 1", f"{o['limiting_joint']} at {o['limiting_time_s']:.3f} s"),
        ("first motor to saturate (zero internal)", "-", f"{z['limiting_joint']} at {z['limiting_time_s']:.3f} s"),
        (
            "energy zero internal / optimal (int 1/2 tau^2)",
            "~1.4",
            f"{out['energy_ratio_zero_internal_over_optimal']:.2f}",
        ),
        ("energy zero internal / optimal (int |tau dq|)", "~1.4", f"{out['mechanical_energy_ratio']:.2f}"),
    ]
    width = [max(len(r[i]) for r in rows) for i in range(3)]
    for i, r in enumerate(rows):
        print("  " + " | ".join(c.ljust(width[j]) for j, c in enumerate(r)))
        if i == 0:
            print("  " + "-+-".join("-" * w for w in width))
    print(
        f"  capacity cross-check by bisection: zero_internal {m['zero_internal']['capacity_bisection_kg']:.6f} kg, "
        f"optimal {m['optimal']['capacity_bisection_kg']:.6f} kg"
    )
