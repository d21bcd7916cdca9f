"""Shared systems, runs and numerical helpers of the core tests (test_model.py ... test_csvio_cli.py).

Not a conftest (that file belongs to packaging): test modules import what they need, e.g.
``from core_fixtures import paper_system, paper_run, assert_close``.

Everything expensive is cached with ``functools.lru_cache`` so a simulation is run once per
pytest process, whichever module asks first; the arrays handed out are read-only so that no
test can change what another one sees.

The systems:

* :func:`paper_system` - config/paper.yaml (two planar 3R arms, horizontal plane).
* :func:`gravity_plane_system` - the same arms with gravity *in* the plane (``[0, -9.81, 0]``),
  so that potential energy changes and gravity does work.
* :func:`three_arm_system` - a planar triangle of three 3R arms holding a plate, grasps derived
  by ``grasps: midpoint`` (r = 3: exercises the general-r formulation beyond the paper's text),
  in a tilted plane (gravity has x, y and z components).
* :func:`spatial_pair_system` - two random spatial 6R arms (random origins, rpy, axes, COMs and
  inertias) holding a box, gravity along -z, grasps derived (d = 6).
* :func:`random_spatial_arm` - a random 6R :class:`~coop_dynamics.model.system.Arm` built from the
  dataclasses directly.
"""

from __future__ import annotations

import copy
import functools
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

TEST_DIR = Path(__file__).resolve().parent
REPO_ROOT = TEST_DIR.parent
if str(REPO_ROOT) not in sys.path:  # conftest.py does this too; harmless when it has
    sys.path.insert(0, str(REPO_ROOT))

from coop_dynamics.dynamics.closed_chain import project_position, project_velocity  # noqa: E402
from coop_dynamics.dynamics.simulation import Trajectory, simulate  # noqa: E402
from coop_dynamics.model.config import load_system, system_from_dict
from coop_dynamics.model.rotations import rotation_log, rpy_to_matrix  # noqa: E402
from coop_dynamics.model.system import Arm, Link, Motor, System  # noqa: E402

PAPER_YAML = REPO_ROOT / "config" / "paper.yaml"


# --------------------------------------------------------------------------- assertions


def max_abs(x: Any) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.max(np.abs(x))) if x.size else 0.0


def assert_close(actual: Any, expected: Any, tol: float, what: str, scale: float | None = None) -> float:
    """``max|actual - expected| <= tol * scale`` (scale: given, else ``max(1, max|expected|)``); returns the error."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != {expected.shape}"
    err = max_abs(actual - expected)
    if scale is None:
        scale = max(1.0, max_abs(expected))
    assert np.isfinite(err) and err <= tol * scale, f"{what}: max error {err:.3g} > {tol:g} * {scale:.3g}"
    return err


def assert_small(x: Any, tol: float, what: str) -> float:
    err = max_abs(x)
    assert np.isfinite(err) and err <= tol, f"{what}: max |.| = {err:.3g} > {tol:g}"
    return err


def frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    a = np.array(a)
    a.setflags(write=False)
    return a


def freeze_trajectory(traj: Trajectory) -> Trajectory:
    return Trajectory(
        frozen(traj.t),
        frozen(traj.q),
        frozen(traj.dq),
        frozen(traj.ddq),
        tuple(traj.joint_names),
        frozen(traj.tau),
        frozen(traj.grasp_wrenches),
    )


# --------------------------------------------------------------------------- finite differences


def angular_velocity_fd(rot_fn, h: float = 1e-6) -> np.ndarray:
    """w with [w]x = dR/dt R^T, from a rotation-valued function of time: log(R(h) R(-h)^T) / 2h."""
    return rotation_log(rot_fn(h) @ np.swapaxes(rot_fn(-h), -1, -2)) / (2 * h)


def derivatives_fd(f, h: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """(f'(0), f''(0)) of a vector function of time by 5-point central differences (error O(h^4))."""
    f0, f1, fm1, f2, fm2 = (np.asarray(f(t), dtype=float) for t in (0.0, h, -h, 2 * h, -2 * h))
    first = (8.0 * (f1 - fm1) - (f2 - fm2)) / (12.0 * h)
    second = (16.0 * (f1 + fm1) - (f2 + fm2) - 30.0 * f0) / (12.0 * h * h)
    return first, second


def rotation_derivatives_fd(rot_fn, h: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """(w, alpha) in world axes of a rotation-valued function of time at t = 0.

    With ``X(s) = log(R(s) R(0)^T)``: ``X(0) = 0``, ``X'(0) = w`` and ``X''(0) = alpha``
    (from ``R'' R^T = [alpha]x + [w]x^2 = [X'']x + [X']x^2``).
    """
    r0t = np.swapaxes(np.asarray(rot_fn(0.0)), -1, -2)
    return derivatives_fd(lambda s: rotation_log(rot_fn(s) @ r0t), h)


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------- systems


@functools.lru_cache(maxsize=None)
def _paper_text() -> str:
    return PAPER_YAML.read_text(encoding="utf-8")


def paper_text() -> str:
    return _paper_text()


def paper_dict() -> dict:
    """config/paper.yaml parsed, a fresh deep copy each call (tests mutate it)."""
    import yaml

    return copy.deepcopy(yaml.safe_load(_paper_text()))


@functools.lru_cache(maxsize=None)
def paper_system() -> System:
    return load_system(PAPER_YAML)


@functools.lru_cache(maxsize=None)
def gravity_plane_system() -> System:
    d = paper_dict()
    d["gravity"] = [0.0, -9.81, 0.0]
    return system_from_dict(d)


def three_arm_dict() -> dict:
    """Three planar 3R arms at the corners of a triangle, reaching in to hold a plate."""
    arms = []
    for k in range(3):
        phi = np.radians(90.0 + 120.0 * k)
        inward = np.degrees(phi) + 180.0
        lengths = (0.5, 0.45, 0.08)
        arms.append(
            {
                "name": f"arm{k + 1}",
                "base": {"xyz": [float(np.cos(phi)), float(np.sin(phi)), 0.0]},
                "links": [{"length": L, "box": [L, 0.04, 0.04]} for L in lengths],
                "motors": [{"stall_torque": 5.0, "no_load_speed": 3.0} for _ in lengths],
                "initial_positions_deg": [inward - 35.0, 60.0 + 5.0 * k, -25.0],
                "constant_torques": [0.3 * (k - 1), 0.05, -0.02],
            }
        )
    return {
        "name": "three_planar_arms",
        "workspace": "planar",
        "gravity": [1.2, -2.5, -9.4],  # a tilted plane: both in-plane components and one borne by the bearings
        "density": 2700.0,
        "arms": arms,
        "object": {"box": [0.25, 0.25, 0.02]},
        "grasps": "midpoint",
    }


@functools.lru_cache(maxsize=None)
def three_arm_system() -> System:
    return system_from_dict(three_arm_dict())


def random_inertia(rng: np.random.Generator, mass: float) -> np.ndarray:
    """A physically valid inertia tensor: a random box of ``mass`` turned randomly."""
    a, b, c = rng.uniform(0.03, 0.3, 3)
    principal = mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    rot = rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3))
    return rot @ np.diag(principal) @ rot.T


def random_spatial_arm(rng: np.random.Generator, n: int = 6, name: str = "rand") -> Arm:
    """A spatial nR arm built from the dataclasses: random origins, rpy, axes, COMs, inertias, tool, grasp."""
    links = []
    for i in range(n):
        axis = rng.normal(size=3)
        mass = float(rng.uniform(0.5, 4.0))
        links.append(
            Link(
                f"{name}_j{i + 1}",
                rng.uniform(-0.3, 0.3, 3),
                rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)),
                axis / np.linalg.norm(axis),
                mass,
                rng.uniform(-0.15, 0.15, 3),
                random_inertia(rng, mass),
            )
        )
    return Arm(
        name,
        rng.uniform(-0.5, 0.5, 3),
        rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)),
        tuple(links),
        rng.uniform(-0.2, 0.2, 3),
        rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)),
        tuple(Motor(2.0, 3.0) for _ in range(n)),
        rng.uniform(-0.2, 0.2, 3),
        rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)),
    )


def _arm_dict(rng: np.random.Generator, name: str, base_xyz: list[float], base_rpy: list[float]) -> dict:
    links = []
    for i in range(6):
        axis = rng.normal(size=3)
        mass = float(rng.uniform(0.5, 3.0))
        ine = random_inertia(rng, mass)
        links.append(
            {
                "origin": {
                    "xyz": [float(x) for x in ([0.0, 0.0, 0.1] if i == 0 else rng.uniform(-0.05, 0.3, 3))],
                    "rpy": [float(x) for x in rng.uniform(-np.pi, np.pi, 3)],
                },
                "axis": [float(x) for x in axis / np.linalg.norm(axis)],
                "mass": mass,
                "com": [float(x) for x in rng.uniform(-0.1, 0.1, 3)],
                "inertia": [
                    float(ine[0, 0]),
                    float(ine[1, 1]),
                    float(ine[2, 2]),
                    float(ine[0, 1]),
                    float(ine[0, 2]),
                    float(ine[1, 2]),
                ],
            }
        )
    return {
        "name": name,
        "base": {"xyz": base_xyz, "rpy": base_rpy},
        "links": links,
        "tool": {"xyz": [0.05, 0.0, 0.1], "rpy": [0.1, -0.2, 0.3]},
        "motors": [{"stall_torque": 10.0, "no_load_speed": 4.0} for _ in range(6)],
        "initial_positions": [float(x) for x in rng.uniform(-1.0, 1.0, 6)],
        "constant_torques": [float(x) for x in rng.uniform(-0.5, 0.5, 6)],
    }


def spatial_pair_dict(seed: int = 11) -> dict:
    """Two random spatial 6R arms 0.8 m apart holding a box; grasps derived by 'midpoint'."""
    rng = np.random.default_rng(seed)
    return {
        "name": "random_spatial_pair",
        "workspace": "spatial",
        "gravity": [0.0, 0.0, -9.81],
        "arms": [
            _arm_dict(rng, "left", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
            _arm_dict(rng, "right", [0.8, 0.1, 0.0], [0.0, 0.0, float(np.pi)]),
        ],
        "object": {"mass": 2.5, "com": [0.0, 0.0, 0.0], "inertia": [0.02, 0.03, 0.04, 0.001, -0.002, 0.003]},
        "grasps": "midpoint",
    }


@functools.lru_cache(maxsize=None)
def spatial_pair_system() -> System:
    return system_from_dict(spatial_pair_dict())


def consistent_state(
    system: System, seed: int, q_noise: float = 0.05, dq_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """A state near the initial configuration that closes the loop (positions and rates) exactly."""
    rng = np.random.default_rng(seed)
    q = project_position(system, system.initial_positions + q_noise * rng.normal(size=system.dof))
    dq = project_velocity(system, q, dq_scale * rng.normal(size=system.dof))
    return q, dq


# --------------------------------------------------------------------------- runs


@functools.lru_cache(maxsize=None)
def paper_run(duration: float = 0.5, dt: float = 0.005) -> Trajectory:
    """The paper's forward run under its constant torques (Table 1), short and coarse, read-only."""
    return freeze_trajectory(simulate(paper_system(), None, duration, dt))


class FakeReference(SimpleNamespace):
    """An ObjectReference-like object without ROS (msg_adapters' type needs it): the fields and the ``sample``
    the reference schedule and the move goal read (the nearest later sample, no interpolation)."""

    def __len__(self):
        return len(self.t)

    def sample(self, t):
        i = int(np.clip(np.searchsorted(self.t, t), 0, len(self.t) - 1))
        return SimpleNamespace(
            vector=np.concatenate(
                [
                    self.position[i],
                    self.quaternion[i],
                    self.linear_velocity[i],
                    self.angular_velocity[i],
                    self.linear_acceleration[i],
                    self.angular_acceleration[i],
                ]
            )
        )
