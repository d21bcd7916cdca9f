"""Recordings as joint trajectories: a trajectory CSV or a rosbag2 MCAP bag -> :class:`Recording`.

:func:`load_recording` / :func:`load_source` take a trajectory CSV (``t, q.*, dq.*, ddq.*`` and
optionally ``tau.*``, :mod:`coop_dynamics.io.csvio`), or a rosbag2 MCAP bag (a folder with
``metadata.yaml``, a folder of ``.mcap`` files, or a bare ``.mcap``) holding
``/<arm>/joint_states`` (sensor_msgs/JointState) for every arm and optionally
``/<arm>/effort_commands`` (std_msgs/Float64MultiArray) - see :func:`read_bag_recording`. Bags are
read with the package's one bag reader, :mod:`coop_dynamics.io.bag_reader` (no ROS import); this
module only turns the decoded messages into arm-aligned samples.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.errors import TrajectoryError
from coop_dynamics.io.bag_reader import bag_info, is_mcap_file, read_messages
from coop_dynamics.io.csvio import read_torques, read_trajectory, torque_header
from coop_dynamics.model.system import System

__all__ = ["Recording", "load_recording", "load_source", "read_bag_recording", "read_csv_recording"]

JOINT_STATES = "sensor_msgs/msg/JointState"
FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"


@dataclass
class Recording:
    """A trajectory loaded from a file, with the applied torques if the file has them.

    Attributes:
        trajectory: the joint trajectory (``tau`` = the JointState effort, or a CSV's ``tau.*``).
        commands: ``(T, N)`` effort commands in effect at each sample (zero-order hold; NaN
            before the first command of an arm), or None.
        source: the path read.
        start_stamp_ns: stamp of the first sample (bags; 0 for CSVs): ``t = (stamp - start) 1e-9``.
    """

    trajectory: Trajectory
    commands: np.ndarray | None
    source: Path
    start_stamp_ns: int = 0


def load_recording(path: str | os.PathLike[str], system: System) -> Recording:
    """Load a trajectory CSV or a rosbag2 MCAP bag (folder or ``.mcap``) for ``system``.

    Raises:
        TrajectoryError: the path does not exist, is not a CSV/MCAP bag, or lacks the joint states.
        RecordingError: the bag is unreadable or corrupt.
    """
    p = Path(path)
    if not p.exists():
        raise TrajectoryError(f"{p}: no such file or folder (expected a bag folder, an .mcap or a trajectory .csv)")
    if p.is_dir():
        if any(p.glob("*.db3")) and not any(p.glob("*.mcap")):
            raise TrajectoryError(f"{p}: a SQLite (.db3) bag; only MCAP bags are supported")
        return read_bag_recording(p, system)
    if is_mcap_file(p):
        return read_bag_recording(p, system)
    if p.suffix.lower() == ".db3":
        raise TrajectoryError(f"{p}: a SQLite (.db3) bag; only MCAP bags are supported")
    return read_csv_recording(p, system)


def load_source(path: str | os.PathLike[str], system: System) -> Trajectory:
    """The joint trajectory of a CSV or an MCAP bag (see :func:`load_recording`)."""
    return load_recording(path, system).trajectory


def read_csv_recording(path: str | os.PathLike[str], system: System) -> Recording:
    """A trajectory CSV (``t, q.*, dq.*, ddq.*``); ``tau.*`` columns, if all present, become ``tau``."""
    p = Path(path)
    traj = read_trajectory(p, system.joint_names)
    try:
        with p.open(encoding="utf-8") as fh:
            header = {h.strip() for h in fh.readline().strip().split(",")}
    except (OSError, UnicodeDecodeError):
        header = set()
    if set(torque_header(system.joint_names)) <= header:
        _, traj.tau = read_torques(p, system.joint_names)
    return Recording(traj, None, p, 0)


def _stamp_ns(msg: Any) -> int:
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _field(msg: Any, name: str) -> np.ndarray:
    return np.asarray(getattr(msg, name), dtype=float).reshape(-1)


def _find_topic(topics: Mapping[str, str], wanted: str) -> str | None:
    """``wanted`` itself, or the one topic that ends with it (a namespaced recording)."""
    if wanted in topics:
        return wanted
    matches = [t for t in topics if t.endswith(wanted)]
    return matches[0] if len(matches) == 1 else None


@dataclass
class _ArmSeries:
    stamp: np.ndarray  # (K,) int ns
    log: np.ndarray  # (K,) int ns
    q: np.ndarray  # (K, n)
    dq: np.ndarray | None
    effort: np.ndarray | None


def _arm_series(bag: Path, topic: str, arm_name: str, joint_names: Sequence[str], messages: list) -> _ArmSeries:
    n = len(joint_names)
    stamps, logs, qs, dqs, efs = [], [], [], [], []
    has_v, has_e = True, True
    for log, msg in messages:
        names = list(msg.name)
        if names:
            index = {nm: i for i, nm in enumerate(names)}
            missing = [j for j in joint_names if j not in index]
            if missing:
                raise TrajectoryError(
                    f"{bag}: {topic} at log time {log} ns: joint {missing[0]!r} of {arm_name} is not in name {names}"
                )
            order: list[int] | np.ndarray = [index[j] for j in joint_names]
            size = len(names)
        else:
            order = list(range(n))
            size = n
        pos = _field(msg, "position")
        if len(pos) != size:
            raise TrajectoryError(f"{bag}: {topic} at log time {log} ns: {len(pos)} positions for {size} joints")
        vel, eff = _field(msg, "velocity"), _field(msg, "effort")
        has_v = has_v and len(vel) == size
        has_e = has_e and len(eff) == size
        stamps.append(_stamp_ns(msg))
        logs.append(int(log))
        qs.append(pos[order])
        dqs.append(vel[order] if len(vel) == size else np.full(n, np.nan))
        efs.append(eff[order] if len(eff) == size else np.full(n, np.nan))
    stamp = np.array(stamps, dtype=np.int64)
    log_arr = np.array(logs, dtype=np.int64)
    if not np.any(stamp):  # unstamped publisher: fall back to the receive time
        stamp = log_arr.copy()
    by_stamp = np.argsort(stamp, kind="stable")
    stamp, log_arr = stamp[by_stamp], log_arr[by_stamp]
    keep = np.append(stamp[1:] != stamp[:-1], True)  # a repeated stamp: keep the last message
    sel = by_stamp[keep]
    q = np.array(qs)[sel]
    bad = ~np.isfinite(q)
    if bad.any():
        k = int(np.argwhere(bad)[0][0])
        raise TrajectoryError(f"{bag}: {topic}: non-finite position at stamp {stamp[keep][k]} ns")
    return _ArmSeries(
        stamp[keep], log_arr[keep], q, np.array(dqs)[sel] if has_v else None, np.array(efs)[sel] if has_e else None
    )


def _resample(x_src: np.ndarray, y_src: np.ndarray, x_dst: np.ndarray) -> np.ndarray:
    """Linear interpolation of the columns of ``y_src`` (identity where the stamps coincide)."""
    if len(x_src) == len(x_dst) and np.array_equal(x_src, x_dst):
        return y_src.copy()
    xs = (x_src - x_dst[0]).astype(float)
    xd = (x_dst - x_dst[0]).astype(float)
    return np.column_stack([np.interp(xd, xs, y_src[:, c]) for c in range(y_src.shape[1])])


def read_bag_recording(path: str | os.PathLike[str], system: System) -> Recording:
    """Read ``/<arm>/joint_states`` (and ``/<arm>/effort_commands``) of every arm from an MCAP bag.

    * Joints are matched by name (any order; a message without names must list the arm's
      joints in config order). Times are the header stamps (the receive times if a publisher
      leaves them zero); a repeated stamp keeps the last message.
    * The arms are aligned on arm 1's stamps inside the interval every arm covers (the other
      arms are interpolated linearly onto them; equal stamps are taken as they are), and
      ``t`` starts at 0 at the first common stamp.
    * ``dq`` from the velocity field (from ``np.gradient`` of the positions if it is empty);
      ``ddq = np.gradient(dq, t)``; ``tau`` from the effort field (None if empty).
    * Effort commands (Float64MultiArray, the arm's joints in config order) carry no stamp, so
      they are placed by receive time: the command of sample k is the last one received
      before arm 1's next joint state (in a lockstep loop: the command computed from state k,
      applied over ``[t_k, t_k+1)``), held while no newer one arrives, NaN before the first.

    Raises:
        TrajectoryError: a joint-state topic is missing or empty, a joint is missing, fewer than 2 samples.
        RecordingError: unreadable bag.
    """
    bag = Path(path)
    info = bag_info(bag)
    topics = {name: entry.get("type", "") for name, entry in info["topics"].items()}
    js_topics, cmd_topics = [], []
    for arm in system.arms:
        topic = _find_topic(topics, f"/{arm.name}/joint_states")
        if topic is None:
            present = ", ".join(sorted(t for t, ty in topics.items() if ty == JOINT_STATES)) or "none"
            raise TrajectoryError(
                f"{bag}: no joint states of {arm.name}: topic /{arm.name}/joint_states "
                f"({JOINT_STATES}) not in the bag (joint-state topics present: {present})"
            )
        if topics[topic] != JOINT_STATES:
            raise TrajectoryError(f"{bag}: {topic} has type {topics[topic]}, expected {JOINT_STATES}")
        js_topics.append(topic)
        ct = _find_topic(topics, f"/{arm.name}/effort_commands")
        cmd_topics.append(ct if ct is not None and topics[ct] == FLOAT64_ARRAY else None)
    wanted = js_topics + [c for c in cmd_topics if c]
    by_topic: dict[str, list] = {t: [] for t in wanted}
    for m in read_messages(bag, wanted):
        by_topic[m.topic].append((m.log_time_ns, m.data))
    series = []
    for arm, topic in zip(system.arms, js_topics):
        if not by_topic[topic]:
            raise TrajectoryError(f"{bag}: no joint states of {arm.name}: {topic} holds no messages")
        series.append(_arm_series(bag, topic, arm.name, arm.joint_names, by_topic[topic]))
    lo = max(s.stamp[0] for s in series)
    hi = min(s.stamp[-1] for s in series)
    base = series[0].stamp[(series[0].stamp >= lo) & (series[0].stamp <= hi)]
    if len(base) < 2:
        raise TrajectoryError(
            f"{bag}: the arms' joint states share fewer than 2 samples in time "
            f"(common interval {lo}..{hi} ns); cannot differentiate"
        )
    t = (base - base[0]).astype(float) * 1e-9
    n = system.dof
    q, dq, effort = np.empty((len(base), n)), np.empty((len(base), n)), np.empty((len(base), n))
    has_effort = all(s.effort is not None for s in series)
    for s, sl in zip(series, system.arm_slices):
        q[:, sl] = _resample(s.stamp, s.q, base)
        if s.dq is not None:
            dq[:, sl] = _resample(s.stamp, s.dq, base)
        else:
            dq[:, sl] = np.gradient(q[:, sl], t, axis=0)
        if s.effort is not None and has_effort:
            effort[:, sl] = _resample(s.stamp, s.effort, base)
    ddq = np.asarray(np.gradient(dq, t, axis=0))
    traj = Trajectory(t, q, dq, ddq, tuple(system.joint_names), tau=effort if has_effort else None)

    commands = None
    if any(cmd_topics):
        # the command of sample k: the last one received before arm 1's next joint state
        in_base = (series[0].stamp >= lo) & (series[0].stamp <= hi)
        base_log = series[0].log[in_base]
        window_end = np.append(base_log[1:], np.iinfo(np.int64).max)
        commands = np.full((len(base), n), np.nan)
        for arm, sl, topic in zip(system.arms, system.arm_slices, cmd_topics):
            if topic is None or not by_topic[topic]:
                continue
            logs = np.array([lg for lg, _ in by_topic[topic]], dtype=np.int64)
            values = []
            for lg, msg in by_topic[topic]:
                v = _field(msg, "data")
                if len(v) != arm.dof:
                    raise TrajectoryError(
                        f"{bag}: {topic} at log time {lg} ns: {len(v)} values for {arm.dof} joints of {arm.name}"
                    )
                values.append(v)
            order = np.argsort(logs, kind="stable")
            logs, vals = logs[order], np.array(values)[order]
            idx = np.searchsorted(logs, window_end, side="left") - 1
            ok = idx >= 0
            commands[ok, sl] = vals[idx[ok]]
    return Recording(traj, commands, bag, int(base[0]))
