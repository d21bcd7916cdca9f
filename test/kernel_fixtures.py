"""The systems and helpers of the compiled kernel's tests (test_kernel.py, test_kernel_runtime.py): every kind of
system the kernel must equal the numpy reference on, states near their initial poses, the tolerance check and the
switch to the reference path."""

from __future__ import annotations

import numpy as np
from core_fixtures import (
    REPO_ROOT,
    gravity_plane_system,
    paper_system,
    spatial_pair_dict,
    spatial_pair_system,
    three_arm_dict,
    three_arm_system,
)

from coop_dynamics.dynamics import kernel
from coop_dynamics.model.config import load_system, system_from_dict


def _planar_pair(lengths):
    d = three_arm_dict()
    d["arms"] = d["arms"][:2]
    n = len(lengths)
    for arm in d["arms"]:
        arm["links"] = [{"length": length, "box": [length, 0.04, 0.04]} for length in lengths]
        arm["motors"] = (arm["motors"] * 2)[:n]
        arm["initial_positions_deg"] = (arm["initial_positions_deg"] + [10.0])[:n]
        arm["constant_torques"] = (arm["constant_torques"] + [0.0])[:n]
    return system_from_dict(d)


def _spatial_7r_pair():
    """Two random spatial 7R arms (redundant: 7 joints for 6 task coordinates)."""
    d = spatial_pair_dict(seed=5)
    rng = np.random.default_rng(3)
    for arm in d["arms"]:
        last = dict(arm["links"][-1])
        axis = rng.normal(size=3)
        last["axis"] = [float(x) for x in axis / np.linalg.norm(axis)]
        arm["links"] = arm["links"] + [last]
        arm["motors"] = arm["motors"] + [arm["motors"][-1]]
        arm["initial_positions"] = arm["initial_positions"] + [0.3]
        arm["constant_torques"] = arm["constant_torques"] + [0.0]
    return system_from_dict(d)


SYSTEMS = {
    "paper": paper_system,
    "gravity_plane": gravity_plane_system,
    "three_arms": three_arm_system,
    "planar_4r": lambda: _planar_pair((0.4, 0.35, 0.3, 0.08)),
    "planar_2r": lambda: _planar_pair((0.5, 0.45)),
    "spatial_pair": spatial_pair_system,
    "spatial_7r": _spatial_7r_pair,
    "spatial_box": lambda: load_system(REPO_ROOT / "config" / "spatial_box.yaml"),
    "urdf_two_arms": lambda: load_system(REPO_ROOT / "config" / "urdf_two_arms.yaml"),
    "two_pandas": lambda: load_system(REPO_ROOT / "config" / "two_pandas.yaml"),
    "two_ur5": lambda: load_system(REPO_ROOT / "config" / "two_ur5.yaml"),
}
_CACHE: dict = {}


def kernel_system(name: str):
    """The system ``name`` of :data:`SYSTEMS`, built once per test process (each module's ``system`` fixture)."""
    if name not in _CACHE:
        _CACHE[name] = SYSTEMS[name]()
    return _CACHE[name]


def _states(system, seed, count=3):
    """States near the initial one (rates consistent with the grasps), random accelerations and torques."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = system.initial_positions + rng.normal(size=system.dof) * 0.05
        dq = rng.normal(size=system.dof)
        yield q, dq, rng.normal(size=system.dof) * 3.0, rng.normal(size=system.dof)


def _close(a, b, tol, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    err = float(np.max(np.abs(a - b))) if b.size else 0.0
    assert a.shape == b.shape, f"{what}: shape {a.shape} vs {b.shape}"
    assert err <= tol * scale, f"{what}: {err:.3g} > {tol:g} x {scale:.3g}"


def _reference(monkeypatch):
    monkeypatch.setenv("COOP_DYNAMICS_PURE_PYTHON", "1")
    assert kernel.model_for(paper_system()) is None
