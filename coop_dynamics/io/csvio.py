"""CSV files of joint trajectories and torques (architecture.md contract).

Trajectory files: columns ``t``, ``q.<joint>`` for every joint (config order, arms in order),
then ``dq.<joint>``, then ``ddq.<joint>``. Torque files: ``t``, ``tau.<joint>``.
Radians (relative joint angles), seconds, newton-metres.
"""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from coop_dynamics.errors import TrajectoryError
from coop_dynamics.dynamics.simulation import Trajectory


def trajectory_header(joint_names: Sequence[str]) -> list[str]:
    return ["t"] + [f"{p}.{j}" for p in ("q", "dq", "ddq") for j in joint_names]


def torque_header(joint_names: Sequence[str]) -> list[str]:
    return ["t"] + [f"tau.{j}" for j in joint_names]


def _write(path: str | Path, header: list[str], data: np.ndarray) -> None:
    path = Path(path)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, delimiter=",", header=",".join(header), comments="", fmt="%.17g")


def write_trajectory(path: str | Path, traj: Trajectory) -> None:
    """Write ``t, q.*, dq.*, ddq.*``."""
    _write(path, trajectory_header(traj.joint_names), np.column_stack([traj.t, traj.q, traj.dq, traj.ddq]))


def write_torques(path: str | Path, t: np.ndarray, tau: np.ndarray, joint_names: Sequence[str]) -> None:
    """Write ``t, tau.*``."""
    _write(path, torque_header(joint_names), np.column_stack([t, tau]))


def _read(path: str | Path) -> tuple[list[str], np.ndarray]:
    path = Path(path)
    try:
        with path.open(encoding="utf-8") as fh:
            header = [h.strip() for h in fh.readline().strip().split(",")]
            with warnings.catch_warnings():  # numpy warns on a header-only file; reported below as "no rows"
                warnings.simplefilter("ignore", UserWarning)
                data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except OSError as exc:
        raise TrajectoryError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise TrajectoryError(f"{path}: not a numeric CSV ({exc})") from None
    if data.size == 0:
        raise TrajectoryError(f"{path}: no rows")
    if data.shape[1] != len(header):
        raise TrajectoryError(f"{path}: {len(header)} column names but {data.shape[1]} values per row")
    if not np.all(np.isfinite(data)):
        row = int(np.argwhere(~np.isfinite(data))[0][0])
        raise TrajectoryError(f"{path}: non-finite value in data row {row + 1}")
    return header, data


def read_trajectory(path: str | Path, joint_names: Sequence[str]) -> Trajectory:
    """Read a trajectory CSV, matching columns by name (any column order; extra columns ignored).

    Raises:
        TrajectoryError: missing column (named), non-numeric or non-finite data, time not increasing.
    """
    header, data = _read(path)
    index = {h: i for i, h in enumerate(header)}
    cols = {}
    for key in trajectory_header(joint_names):
        if key not in index:
            raise TrajectoryError(f"{path}: missing column {key!r}")
        cols[key] = data[:, index[key]]
    t = cols["t"]
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        k = int(np.argmin(np.diff(t) > 0)) + 1
        raise TrajectoryError(f"{path}: time must increase (row {k + 1})")
    part = lambda p: np.column_stack([cols[f"{p}.{j}"] for j in joint_names])
    return Trajectory(t, part("q"), part("dq"), part("ddq"), tuple(joint_names))


def read_torques(path: str | Path, joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read ``t, tau.*`` (columns by name) -> ``(t, tau)``."""
    header, data = _read(path)
    index = {h: i for i, h in enumerate(header)}
    for key in torque_header(joint_names):
        if key not in index:
            raise TrajectoryError(f"{path}: missing column {key!r}")
    t = data[:, index["t"]]
    tau = np.column_stack([data[:, index[f"tau.{j}"]] for j in joint_names])
    return t, tau
