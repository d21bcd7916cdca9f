"""Two builds of the compiled kernel side by side: is a change to the C code neutral for speed?

Run: ``.venv/bin/python benchmarks/bench_kernel_ab.py OLD.so [NEW.so] [--rounds N] [--systems paper,two_pandas]``

Loads both extension files into one process (the module name is the same, the files differ), hands
them the same packed constants and inputs, checks that their outputs agree, and times the kernel's
raw entry points in interleaved rounds (old, new, old, new, ...), so both see the same load on this
shared machine; each row is the median over rounds of the per-call time, with the ratio new / old.
NEW defaults to the build in the source tree. Make OLD by copying the ``.so`` before the change, e.g.
``cp coop_dynamics/dynamics/_chain_kernel*.so /tmp/old.so``.

Rows per system: ``inverse_dynamics`` of one sample (zero_internal, optimal), the same over a
2001-sample trajectory (per sample), ``control_step`` (optimal, warm), ``plant_step`` (RK4 at 1 ms),
and the closed-form ``capacity`` of the trajectory (per sample).
"""

from __future__ import annotations

import argparse
import importlib.machinery
import importlib.util
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coop_dynamics.dynamics import kernel as kernel_module  # noqa: E402
from coop_dynamics.dynamics.kernel import METHOD_CODES, model_for, pack_payload  # noqa: E402
from coop_dynamics.dynamics.kernel_layout import control_settings, warm_state  # noqa: E402
from coop_dynamics.dynamics.simulation import simulate  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.kinematics import object_pose  # noqa: E402


def load_build(path: str):
    """The extension module in ``path``, under its own name, not registered in sys.modules."""
    loader = importlib.machinery.ExtensionFileLoader("coop_dynamics.dynamics._chain_kernel", path)
    spec = importlib.util.spec_from_file_location("coop_dynamics.dynamics._chain_kernel", path, loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def workload(name: str):
    """(system, q, dq, ddq) of a 2 s trajectory: the paper's constant-torque run, or a short move of the arms."""
    system = load_system(ROOT / "config" / f"{name}.yaml")
    traj = simulate(system, None, 2.0, 1e-3)
    return system, traj.q, traj.dq, traj.ddq


def calls(ck, system, q, dq, ddq):
    """name -> (callable, samples per call) for one kernel build."""
    model = model_for(system)
    assert model is not None, "the kernel is not built"
    consts, n = model.consts, model.n
    payload = pack_payload(system.obj)
    payloads = np.stack([pack_payload(system.obj.with_mass(0.0)), pack_payload(system.obj.with_mass(1.0))])
    w = np.ones(n)
    bounds = np.array([np.inf, np.inf, 1.0])
    T = len(q)
    out1 = {m: np.empty(model.layout(m).size) for m in METHOD_CODES if m != "parts"}
    outT = np.empty((T, 1, model.layout("zero_internal").size))
    q0, dq0, ddq0 = q[T // 2].copy(), dq[T // 2].copy(), ddq[T // 2].copy()
    from coop_dynamics.dynamics.kernel_layout import control_layout

    lay = control_layout(model, "optimal")
    cout = np.empty(lay["size"])
    settings = control_settings(1e8, np.full(6, 100.0), np.full(6, 20.0), bounds, w)
    warm = warm_state(model)
    p, r = object_pose(system, q0)
    ref = (np.ascontiguousarray(p, float), np.ascontiguousarray(r, float).ravel(), np.zeros(6), np.zeros(6))
    qo, dqo, info = np.empty(n), np.empty(n), np.empty(kernel_module.PLANT_INFO)
    tau = np.zeros(n)
    cap = np.empty(8)
    return {
        "id zero_internal 1": (
            lambda: ck.inverse_dynamics(consts, payload, q0, dq0, ddq0, 0, w, bounds, out1["zero_internal"]),
            1,
            out1["zero_internal"],
        ),
        "id optimal 1": (
            lambda: ck.inverse_dynamics(consts, payload, q0, dq0, ddq0, 1, w, bounds, out1["optimal"]),
            1,
            out1["optimal"],
        ),
        "id zero_internal T": (lambda: ck.inverse_dynamics(consts, payload, q, dq, ddq, 0, w, bounds, outT), T, outT),
        "control_step optimal": (
            lambda: ck.control_step(consts, payload, q0, dq0, *ref, settings, 1, cout, warm),
            1,
            cout,
        ),
        "plant_step": (lambda: ck.plant_step(consts, payload, q0, dq0, tau, 1e-3, np.inf, 1e-12, qo, dqo, info), 1, qo),
        "capacity optimal T": (
            lambda: ck.capacity(consts, payloads, q, dq, ddq, 1, w, bounds, 0.0, 1.0, 1e-12, cap),
            T,
            cap,
        ),
    }


def per_call(fn, budget: float = 0.05) -> float:
    """Seconds per call, from as many calls as fit in ``budget``."""
    fn()
    k, t0 = 0, time.perf_counter()
    while True:
        fn()
        k += 1
        el = time.perf_counter() - t0
        if el >= budget:
            return el / k


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("old")
    ap.add_argument("new", nargs="?", default=None)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--systems", default="paper,two_pandas")
    args = ap.parse_args(argv)
    new_path = args.new or next(str(p) for p in (ROOT / "coop_dynamics" / "dynamics").glob("_chain_kernel*.so"))
    old, new = load_build(args.old), load_build(new_path)
    print(f"old {args.old}\nnew {new_path}\nload {os.getloadavg()[0]:.2f}")
    print(f"{'system':<12} {'call':<22} {'old us':>9} {'new us':>9} {'new/old':>8}")
    for name in args.systems.split(","):
        system, q, dq, ddq = workload(name)
        a, b = calls(old, system, q, dq, ddq), calls(new, system, q, dq, ddq)
        for key in a:  # the same results first
            (fa, _, oa), (fb, _, ob) = a[key], b[key]
            fa(), fb()
            scale = max(1.0, float(np.max(np.abs(oa))))
            if not np.max(np.abs(oa - ob)) <= 1e-12 * scale:
                print(f"{name} {key}: the builds disagree by {np.max(np.abs(oa - ob)):.3g}")
                return 1
        times = {key: ([], []) for key in a}
        for _ in range(args.rounds):
            for key in a:
                times[key][0].append(per_call(a[key][0]) / a[key][1])
                times[key][1].append(per_call(b[key][0]) / b[key][1])
        for key, (to, tn) in times.items():
            mo, mn = float(np.median(to)) * 1e6, float(np.median(tn)) * 1e6
            print(f"{name:<12} {key:<22} {mo:9.3f} {mn:9.3f} {mn / mo:8.3f}")
    print(f"load {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
