"""Time-optimal retiming of two Pandas (14 joints and the object) against toppra timing ONE Panda alone.

The goal (issue 21): ``coop-dynamics retime`` on a 100-interval grid of two Pandas, zero_internal
and optimal, takes at most what toppra takes for one Panda arm alone on the same grid. Measured
side by side: the rounds of every variant interleaved in one run (this VM's speed moves 2x
between runs, so only the ratios are reported as results).

Variants (the same rest-to-rest object move of config/two_pandas.yaml, 100 grid intervals):

* ``toppra, one Panda``: toppra 0.6.10 (``TOPPRA`` with seidel, ``JointTorqueConstraint``,
  interpolation scheme) on the left arm's 7 joints of the same joint path, its inverse dynamics
  one ``pin.rnea`` of the Panda (Pinocchio, from the URDF), constant torque limits; timed from
  building the algorithm (toppra evaluates its constraint parameters there: 3 x 101 calls of the
  inverse dynamics) to the parameterisation.
* ``ours, <method>, constant``: :func:`coop_dynamics.load.time_optimal.time_optimal_timing` with
  constant limits (what toppra solves), grid only (``sample=False``).
* ``ours, <method>, envelope``: the full motor envelope (speed term linearised and iterated, no-load
  speeds), grid only.
* ``ours, <method>, envelope + samples``: and the output samples at 1 ms checked (the command's work
  after reading its input).
* ``--numpy-passes``: the envelope variants again with each linearisation pass in numpy
  (``reachability.numpy_pass``, the reference) instead of the compiled kernel's
  (``csrc/reachability.c``), the rest unchanged: before / after in one run.

    .venv/bin/python benchmarks/bench_retime.py [--rounds 30] [--grid 100] [--numpy-passes]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT / "benchmarks"))


def _panda_alone(system):
    """Pinocchio's model of the left Panda alone (its URDF, fingers locked) and its rnea."""
    import pinocchio as pin
    import yaml
    from lean_pinocchio import _append_urdf_arm

    entry = yaml.safe_load(Path(system.source).read_text())["arms"][0]["urdf"]
    model, _, _ = _append_urdf_arm(pin.Model(), system.arms[0], entry, Path(system.source))
    model.gravity.linear = np.asarray(system.gravity, dtype=float)
    data = model.createData()
    return lambda q, dq, ddq: pin.rnea(model, data, q, dq, ddq)


def main(argv=None) -> int:  # pragma: no cover - a measurement, run by hand
    from toppra_oracle import toppra_duration

    from coop_dynamics import load_system
    from coop_dynamics.load.joint_path import path_from_object_path, pose_waypoint_path
    from coop_dynamics.load.time_optimal import time_optimal_timing
    from coop_dynamics.model.kinematics import object_pose
    from coop_dynamics.model.rotations import rotation_exp

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--grid", type=int, default=100)
    ap.add_argument("--numpy-passes", action="store_true", help="also the envelope variants with the passes in numpy")
    args = ap.parse_args(argv)
    system = load_system(ROOT / "config" / "two_pandas.yaml")
    p0, r0 = object_pose(system, np.asarray(system.initial_positions, dtype=float))
    pose = pose_waypoint_path(
        np.array([p0, p0 + [0.1, 0.0, 0.05]]), np.array([r0, rotation_exp(np.array([0.0, 0.0, 0.2])) @ r0])
    )
    path = path_from_object_path(system, pose, 401)
    mass, n = 3.0, system.arms[0].dof
    s = np.linspace(0.0, 1.0, args.grid + 1)
    one = _panda_alone(system)

    def left(ss):
        return tuple(v[:, :n] for v in path(ss))

    variants = {
        "toppra, one Panda (constant limits)": lambda: toppra_duration(one, system.stall_torques[:n], left, n, s)
    }
    for method in ("zero_internal", "optimal"):
        variants[f"ours, two Pandas, {method}, constant"] = lambda m=method: time_optimal_timing(
            system, path, mass, method=m, grid=args.grid, speed_term=False, sample=False
        )
        variants[f"ours, two Pandas, {method}, envelope"] = lambda m=method: time_optimal_timing(
            system, path, mass, method=m, grid=args.grid, sample=False
        )
        variants[f"ours, two Pandas, {method}, envelope + 1 ms samples"] = lambda m=method: time_optimal_timing(
            system, path, mass, method=m, grid=args.grid, dt=1e-3
        )
    if args.numpy_passes:
        from coop_dynamics.load import reachability

        def numpy_passes(fn):
            def run():
                compiled, reachability.compiled_pass = reachability.compiled_pass, reachability.numpy_pass
                try:
                    return fn()
                finally:
                    reachability.compiled_pass = compiled

            return run

        for key in [k for k in variants if "envelope" in k]:
            variants[key + " [numpy passes]"] = numpy_passes(variants[key])
    for fn in variants.values():  # warm up (imports, kernel model)
        fn()
    best = {k: np.inf for k in variants}
    for _ in range(args.rounds):
        for k, fn in variants.items():
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    ref = best["toppra, one Panda (constant limits)"]
    print(f"grid {args.grid} intervals, best of {args.rounds} interleaved rounds")
    print(f"| {'variant':72s} | {'ms':>8s} | {'/ toppra':>9s} |")
    for k, v in best.items():
        print(f"| {k:72s} | {v * 1e3:8.2f} | {v / ref:9.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
