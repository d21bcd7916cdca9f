"""CSV files of joint trajectories and torques (architecture.md contract).

Trajectory files: columns ``t``, ``q.<joint>`` for every joint (config order, arms in order),
then ``dq.<joint>``, then ``ddq.<joint>``. Torque files: ``t``, ``tau.<joint>``. Object pose paths
(``coop-dynamics ik --path``): ``t, x, y, z, qx, qy, qz, qw`` of the object's centre C, world frame.
Radians (relative joint angles), seconds, newton-metres. A UTF-8 byte-order mark is ignored;
files over :data:`MAX_CSV_ROWS` rows or :data:`MAX_CSV_BYTES` bytes are refused. Files are
written whole or not at all (:mod:`coop_dynamics.io.atomic`), and never with a non-finite value.
"""

from __future__ import annotations

import itertools
import stat
import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.errors import NonFiniteError, TrajectoryError
from coop_dynamics.io.atomic import atomic_write

#: most data rows a CSV may have (100 s at 1 ms); longer files are refused before they fill memory
MAX_CSV_ROWS = 100_000
#: largest CSV file read, bytes
MAX_CSV_BYTES = 256 << 20
#: most columns (3 x the joints of 8 arms of 16 joints, + t, + room for extra columns)
MAX_CSV_COLUMNS = 1024
#: longest header line read, characters
MAX_HEADER_CHARS = 1 << 16


def trajectory_header(joint_names: Sequence[str]) -> list[str]:
    return ["t"] + [f"{p}.{j}" for p in ("q", "dq", "ddq") for j in joint_names]


def torque_header(joint_names: Sequence[str]) -> list[str]:
    return ["t"] + [f"tau.{j}" for j in joint_names]


def _write(path: str | Path, header: list[str], data: np.ndarray) -> None:
    """Write the CSV whole or not at all (temporary file + rename); refuse non-finite data first."""
    bad = ~np.isfinite(data)
    if np.any(bad):
        row, col = (int(x) for x in np.argwhere(bad)[0])
        raise NonFiniteError(
            f"{path}: refusing to write a non-finite value ({data[row, col]}) in column "
            f"{header[col]!r}, row {row + 1}: an input is beyond the range the arithmetic carries; "
            "nothing was written"
        )
    with atomic_write(path, "w", encoding="utf-8", newline="") as fh:
        np.savetxt(fh, data, delimiter=",", header=",".join(header), comments="", fmt="%.17g")


def write_trajectory(path: str | Path, traj: Trajectory) -> None:
    """Write ``t, q.*, dq.*, ddq.*``."""
    _write(path, trajectory_header(traj.joint_names), np.column_stack([traj.t, traj.q, traj.dq, traj.ddq]))


def write_torques(path: str | Path, t: np.ndarray, tau: np.ndarray, joint_names: Sequence[str]) -> None:
    """Write ``t, tau.*``."""
    _write(path, torque_header(joint_names), np.column_stack([t, tau]))


def _read(path: str | Path) -> tuple[list[str], np.ndarray]:
    path = Path(path)
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):  # (a FIFO would block the open)
            raise TrajectoryError(f"{path}: is not a regular file (a FIFO, a device or a folder)")
        size = st.st_size
        if size > MAX_CSV_BYTES:
            raise TrajectoryError(f"{path}: is {size} bytes; CSV files over {MAX_CSV_BYTES} bytes are refused")
        with path.open(encoding="utf-8-sig") as fh:  # -sig: a UTF-8 byte-order mark is dropped
            header = [h.strip() for h in fh.readline(MAX_HEADER_CHARS).strip().split(",")]
            if len(header) > MAX_CSV_COLUMNS:
                raise TrajectoryError(f"{path}: {len(header)} columns; at most {MAX_CSV_COLUMNS} are read")
            with warnings.catch_warnings():  # numpy warns on a header-only file; reported below as "no rows"
                warnings.simplefilter("ignore", UserWarning)
                data = np.loadtxt(itertools.islice(fh, MAX_CSV_ROWS + 1), delimiter=",", ndmin=2)
    except TrajectoryError:
        raise
    except OSError as exc:
        raise TrajectoryError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise TrajectoryError(f"{path}: is not a UTF-8 text file") from None
    except ValueError as exc:
        raise TrajectoryError(f"{path}: not a numeric CSV ({str(exc)[:200]})") from None
    if data.shape[0] > MAX_CSV_ROWS:
        raise TrajectoryError(
            f"{path}: more than {MAX_CSV_ROWS} data rows; longer files are refused "
            "(split the run, or sample it more coarsely)"
        )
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


#: the columns of an object pose path: time, position of C (m), orientation quaternion (x, y, z, w), world frame
POSE_PATH_HEADER = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")


def read_pose_path(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read an object pose path ``t, x, y, z, qx, qy, qz, qw`` (columns by name) -> ``(t, position, rotation)``.

    Raises:
        TrajectoryError: a missing column (named), fewer than two rows, time not increasing, or a quaternion
            that is not of unit length (to 1e-6; the row named).
    """
    return _pose_path(path, *_read(path))


def _pose_path(path: str | Path, header: list[str], data: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from coop_dynamics.model.rotations import quaternion_to_matrix

    index = {h: i for i, h in enumerate(header)}
    for key in POSE_PATH_HEADER:
        if key not in index:
            raise TrajectoryError(f"{path}: missing column {key!r} (a pose path has {', '.join(POSE_PATH_HEADER)})")
    cols = {key: data[:, index[key]] for key in POSE_PATH_HEADER}
    t = cols["t"]
    if len(t) < 2:
        raise TrajectoryError(f"{path}: a pose path needs at least two rows")
    if not np.all(np.diff(t) > 0):
        k = int(np.argmin(np.diff(t) > 0)) + 1
        raise TrajectoryError(f"{path}: time must increase (row {k + 1})")
    quat = np.column_stack([cols[k] for k in ("qx", "qy", "qz", "qw")])
    norm = np.linalg.norm(quat, axis=1)
    if not np.all(np.abs(norm - 1.0) <= 1e-6):
        row = int(np.argmax(np.abs(norm - 1.0) > 1e-6))
        raise TrajectoryError(
            f"{path}: row {row + 1}: the quaternion (qx, qy, qz, qw) has length {norm[row]:.6g}, not 1"
        )
    return t, np.column_stack([cols["x"], cols["y"], cols["z"]]), quaternion_to_matrix(quat)


#: columns of an object path file (``--path``): displacement of C and rotation vector from the start pose
POSE_COLUMNS = ("dx", "dy", "dz", "rx", "ry", "rz")


def read_pose_waypoints(path: str | Path) -> np.ndarray:
    """Read an object path CSV: one waypoint per row, columns of :data:`POSE_COLUMNS` (any order; a
    missing one is 0): the displacement of the object's centre C (m) and the rotation vector (rad),
    world frame, from the object's initial pose (the study goals' axes). Returns ``(K, 6)``.

    Raises:
        TrajectoryError: no known column, fewer than two rows, non-numeric or non-finite data.
    """
    return _pose_waypoints(path, *_read(path))


def _pose_waypoints(path: str | Path, header: list[str], data: np.ndarray) -> np.ndarray:
    index = {h: i for i, h in enumerate(header)}
    if not any(c in index for c in POSE_COLUMNS):
        raise TrajectoryError(f"{path}: no pose column; expected some of {', '.join(POSE_COLUMNS)}")
    if data.shape[0] < 2:
        raise TrajectoryError(f"{path}: an object path needs at least two waypoints (rows)")
    out = np.column_stack([data[:, index[c]] if c in index else np.zeros(len(data)) for c in POSE_COLUMNS])
    if not np.all(np.isfinite(out)):
        row = int(np.argwhere(~np.isfinite(out))[0][0])
        raise TrajectoryError(f"{path}: a non-finite value in row {row + 1}")
    return out


def read_object_path(path: str | Path) -> tuple[str, Any]:
    """Read an object path file of either form, told apart by its header (the file is read once):

    - ``("poses", (t, position, rotation))``: the ``ik`` command's pose path, :data:`POSE_PATH_HEADER`
      (:func:`read_pose_path`), e.g. what a planner wrote;
    - ``("waypoints", (K, 6))``: displacements and rotation vectors from the initial pose,
      :data:`POSE_COLUMNS` (:func:`read_pose_waypoints`).

    Raises:
        TrajectoryError: as the two readers (a header with ``qw`` is read as a pose path).
    """
    header, data = _read(path)
    if "qw" in header:
        return "poses", _pose_path(path, header, data)
    return "waypoints", _pose_waypoints(path, header, data)
