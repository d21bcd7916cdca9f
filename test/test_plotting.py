"""Tests of the figures (coop_dynamics.io.figure_arrays, .figures), the recordings they are drawn from
(coop_dynamics.io.recorded_trajectory) and ``coop-dynamics plot`` (coop_dynamics.cli.plot): the PNGs exist,
are real images drawn from the data, and the bag/CSV sources load what was recorded. ROS-free: bags are
written with rosbags' own writer.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib  # noqa: E402,F401  (needed: fails, never skips)
import numpy as np
import pytest
import rosbags.rosbag2 as rosbags_rosbag2  # noqa: E402,F401
from matplotlib.image import imread  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from coop_dynamics.cli import main as cli  # noqa: E402
from coop_dynamics.dynamics.simulation import Trajectory, simulate  # noqa: E402
from coop_dynamics.dynamics.trajectory import object_path_from_joints  # noqa: E402
from coop_dynamics.errors import CoopDynamicsError, TrajectoryError  # noqa: E402
from coop_dynamics.io import figure_arrays, figures, recorded_trajectory
from coop_dynamics.io.csvio import trajectory_header, write_trajectory  # noqa: E402
from coop_dynamics.load.capacity import load_capacity  # noqa: E402
from coop_dynamics.load.distribution import energy_cost  # noqa: E402
from coop_dynamics.load.envelope import torque_envelope
from coop_dynamics.load.inverse import inverse_dynamics
from coop_dynamics.model.config import default_config_path, load_system  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"
T0_NS = 1_700_000_000_000_000_000
STORE = get_typestore(Stores.ROS2_JAZZY)
JointState = STORE.types["sensor_msgs/msg/JointState"]
Header = STORE.types["std_msgs/msg/Header"]
Time = STORE.types["builtin_interfaces/msg/Time"]
Float64MultiArray = STORE.types["std_msgs/msg/Float64MultiArray"]
MultiArrayLayout = STORE.types["std_msgs/msg/MultiArrayLayout"]


# ------------------------------------------------------------------------------------------
# fixtures and helpers
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def system():
    return load_system(CONFIG if CONFIG.is_file() else default_config_path())


@pytest.fixture(scope="module")
def traj(system):
    """The paper's forward run under its constant torques, 0.3 s (31 samples)."""
    return simulate(system, duration=0.3, dt=0.01)


@pytest.fixture(scope="module")
def traj_b(system):
    """Another forward run: other constant torques."""
    return simulate(system, np.array([0.3, 0.05, -0.02, 0.1, -0.05, 0.02]), duration=0.3, dt=0.01)


@pytest.fixture(scope="module")
def csv_path(traj, tmp_path_factory):
    path = tmp_path_factory.mktemp("csv") / "run.csv"
    write_trajectory(path, traj)
    return path


def _stamp(ns: int):
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def joint_state_cdr(stamp_ns: int, names, position, velocity, effort) -> bytes:
    msg = JointState(
        header=Header(stamp=_stamp(stamp_ns), frame_id=""),
        name=list(names),
        position=np.asarray(position, float),
        velocity=np.asarray(velocity, float),
        effort=np.asarray(effort, float),
    )
    return bytes(STORE.serialize_cdr(msg, JointState.__msgtype__))


def command_cdr(values) -> bytes:
    msg = Float64MultiArray(layout=MultiArrayLayout(dim=[], data_offset=0), data=np.asarray(values, float))
    return bytes(STORE.serialize_cdr(msg, Float64MultiArray.__msgtype__))


def write_bag(
    path: Path, system, traj, *, commands=None, arms=None, stamp_offset_ns=None, shuffle_names=False, velocity=True
) -> Path:
    """A rosbag2 MCAP bag of the trajectory's joint states (and effort commands), one topic per arm.

    Joint state k has stamp T0 + t_k and is received 1 ms later; the command computed from it is
    received 0.5 ms after that. ``stamp_offset_ns``: per-arm stamp shift; ``arms``: which arms to record.
    """
    arms = range(len(system.arms)) if arms is None else arms
    offsets = stamp_offset_ns or [0] * len(system.arms)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = {
            k: writer.add_connection(f"/{system.arms[k].name}/joint_states", JointState.__msgtype__, typestore=STORE)
            for k in arms
        }
        cmd = {}
        if commands is not None:
            cmd = {
                k: writer.add_connection(
                    f"/{system.arms[k].name}/effort_commands", Float64MultiArray.__msgtype__, typestore=STORE
                )
                for k in arms
            }
        for i, t in enumerate(traj.t):
            stamp = T0_NS + int(round(t * 1e9))
            for k in arms:
                sl = system.arm_slices[k]
                names = list(system.arms[k].joint_names)
                order = list(range(len(names)))
                if shuffle_names:
                    order = order[::-1]
                pick = lambda a: np.asarray(a[i, sl])[order]  # noqa: E731
                writer.write(
                    js[k],
                    stamp + 1_000_000 + k * 1000,
                    joint_state_cdr(
                        stamp + offsets[k],
                        [names[j] for j in order],
                        pick(traj.q),
                        pick(traj.dq) if velocity else [],
                        pick(traj.tau),
                    ),
                )
                if commands is not None:
                    writer.write(cmd[k], stamp + 1_500_000 + k * 1000, command_cdr(commands[i, sl]))
    return path


def png_stats(path: Path) -> tuple[np.ndarray, float, int]:
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300, img.shape
    rgb = img[..., :3]
    packed = (rgb * 255).astype(np.uint32).reshape(-1, 3) @ np.array([1 << 16, 1 << 8, 1], dtype=np.uint32)
    colours = len(np.unique(packed))
    return rgb, float(rgb.std()), colours


def texts_of(fig) -> str:
    parts = [t.get_text() for ax in fig.axes for t in ax.texts]
    parts += [ax.get_title() for ax in fig.axes]
    parts += [t.get_text() for t in fig.texts]
    return "\n".join(parts)


# ------------------------------------------------------------------------------------------
# the figures
# ------------------------------------------------------------------------------------------


def test_plot_trajectory_figures_writes_valid_non_blank_pngs(system, traj, tmp_path):
    paths = figures.plot_trajectory_figures(system, traj, tmp_path / "figs")
    assert [p.name for p in paths] == [f"{n}.png" for n in figures.FIGURES]
    assert [p.name for p in paths] == [
        "joints.png",
        "object.png",
        "torques.png",
        "torque_norm_cost.png",
        "envelopes.png",
    ]
    for p in paths:
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        _, std, colours = png_stats(p)
        assert std > 0.03, (p.name, std)
        assert colours > 100, (p.name, colours)


def test_images_come_from_the_data(system, traj, traj_b, tmp_path):
    a = figures.plot_trajectory_figures(system, traj, tmp_path / "a", dpi=60)
    b = figures.plot_trajectory_figures(system, traj_b, tmp_path / "b", dpi=60)
    for pa, pb in zip(a, b):
        ia, ib = imread(pa), imread(pb)
        assert ia.shape == ib.shape
        assert np.mean(np.any(ia != ib, axis=-1)) > 0.005, f"{pa.name} ignores the data"
    # and the same data gives the same picture
    again = figures.plot_trajectory_figures(system, traj, tmp_path / "a2", dpi=60)
    assert np.array_equal(imread(a[0]), imread(again[0]))


def test_plotted_lines_equal_the_data(system, traj):
    data = figure_arrays.figure_data(system, traj)
    figs = figures.build_figures(data)
    assert set(figs) == set(figures.FIGURES)
    names = system.joint_names

    lines = figures.figure_lines(figs["joints"])
    for j, name in enumerate(names):
        x, y = lines[f"q:{name}"]
        np.testing.assert_allclose(x, traj.t)
        np.testing.assert_allclose(y, np.degrees(traj.q[:, j]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(lines[f"dq:{name}"][1], traj.dq[:, j], rtol=0, atol=1e-15)

    path = object_path_from_joints(system, traj)
    lines = figures.figure_lines(figs["object"])
    np.testing.assert_allclose(lines["position:x"][1], path.position[:, 0], atol=1e-15)
    np.testing.assert_allclose(lines["position:y"][1], path.position[:, 1], atol=1e-15)
    np.testing.assert_allclose(lines["velocity:y"][1], path.velocity[:, 1], atol=1e-15)
    np.testing.assert_allclose(lines["omega:z"][1], path.velocity[:, 5], atol=1e-15)
    theta = np.degrees(np.unwrap(np.arctan2(path.rotation[:, 1, 0], path.rotation[:, 0, 0])))
    np.testing.assert_allclose(lines["angle:theta_z"][1], theta, atol=1e-12)

    lines = figures.figure_lines(figs["torques"])
    taus = {m: inverse_dynamics(system, traj.q, traj.dq, traj.ddq, m).tau for m in figure_arrays.METHODS}
    for j, name in enumerate(names):
        np.testing.assert_allclose(lines[f"tau:applied:{name}"][1], traj.tau[:, j])
        for m in figure_arrays.METHODS:
            np.testing.assert_allclose(lines[f"tau:{m}:{name}"][1], taus[m][:, j], atol=1e-14)

    lines = figures.figure_lines(figs["torque_norm_cost"])
    for m in figure_arrays.METHODS:
        np.testing.assert_allclose(lines[f"norm:{m}"][1], np.linalg.norm(taus[m], axis=1), atol=1e-14)
        cost = lines[f"cost:{m}"][1]
        assert cost[0] == 0 and np.all(np.diff(cost) >= 0)
        assert cost[-1] == pytest.approx(energy_cost(taus[m], traj.t), rel=1e-12)
    assert lines["cost:applied"][1][-1] == pytest.approx(energy_cost(traj.tau, traj.t), rel=1e-12)

    lines = figures.figure_lines(figs["envelopes"])
    lo, hi = torque_envelope(system, traj.dq)
    for m in figure_arrays.METHODS:
        cap = load_capacity(system, traj.t, traj.q, traj.dq, traj.ddq, m)
        assert cap.feasible and np.isfinite(cap.capacity_kg)
        assert data.methods[m].capacity.capacity_kg == pytest.approx(cap.capacity_kg, rel=1e-12)
        tau_cap = np.column_stack([lines[f"envelope:{m}:tau:{name}"][1] for name in names])
        for j, name in enumerate(names):
            np.testing.assert_allclose(lines[f"envelope:{m}:max:{name}"][1], hi[:, j], atol=1e-15)
            np.testing.assert_allclose(lines[f"envelope:{m}:min:{name}"][1], lo[:, j], atol=1e-15)
        # at the capacity every torque is inside its envelope, and the limiting joint touches it
        assert np.all(tau_cap <= hi + 1e-9) and np.all(tau_cap >= lo - 1e-9)
        j = names.index(cap.limiting_joint)
        k = int(np.argmin(np.abs(traj.t - cap.limiting_time_s)))
        bound = hi if cap.limiting_bound == "max" else lo
        assert tau_cap[k, j] == pytest.approx(bound[k, j], abs=1e-9)
        x, y = lines[f"envelope:{m}:limit"]
        assert x[0] == pytest.approx(cap.limiting_time_s) and y[0] == pytest.approx(bound[k, j], abs=1e-9)
        assert f"{cap.limiting_joint}: saturates first" in texts_of(figs["envelopes"])
    # the paper's shape: the optimal distribution carries more and spends less
    zi, op = data.methods["zero_internal"], data.methods["optimal"]
    assert op.capacity.capacity_kg > zi.capacity.capacity_kg
    assert op.energy < zi.energy


def test_forward_torques_replace_traj_tau(system, traj):
    applied = traj.tau * 2.0
    data = figure_arrays.figure_data(system, traj, forward_torques=applied)
    lines = figures.figure_lines(figures.build_figures(data, ["torques"])["torques"])
    name = system.joint_names[0]
    np.testing.assert_allclose(lines[f"tau:applied:{name}"][1], applied[:, 0])
    np.testing.assert_allclose(lines[f"tau:effort:{name}"][1], traj.tau[:, 0])
    with pytest.raises(TrajectoryError, match="forward_torques"):
        figure_arrays.figure_data(system, traj, forward_torques=applied[:, :3])


def test_weights_enter_the_optimal_method_and_the_costs(system, traj):
    w = np.array([4.0, 1, 1, 1, 1, 1])
    data = figure_arrays.figure_data(system, traj, weights=w)
    tau = inverse_dynamics(system, traj.q, traj.dq, traj.ddq, "optimal", w).tau
    np.testing.assert_allclose(data.methods["optimal"].tau, tau, atol=1e-14)
    assert data.methods["optimal"].energy == pytest.approx(energy_cost(tau, traj.t, w))
    with pytest.raises(ValueError, match="joint_weights"):
        figure_arrays.figure_data(system, traj, weights=[1.0, 2.0])


def test_infeasible_method_is_said_in_the_figure(system, traj, tmp_path):
    weak = dataclasses.replace(
        system,
        arms=tuple(
            dataclasses.replace(arm, motors=tuple(dataclasses.replace(m, stall_torque=1e-4) for m in arm.motors))
            for arm in system.arms
        ),
    )
    data = figure_arrays.figure_data(weak, traj)
    for md in data.methods.values():
        assert md.capacity is not None and not md.capacity.feasible
    fig = figures.build_figures(data, ["envelopes"])["envelopes"]
    text = texts_of(fig)
    assert "INFEASIBLE" in text and "infeasible:" in text and "outside its envelope at 0 kg" in text
    paths = figures.plot_trajectory_figures(weak, traj, tmp_path)
    assert all(p.is_file() for p in paths)


def test_spatial_system(tmp_path):
    from core_fixtures import spatial_pair_system

    sys6 = spatial_pair_system()
    run = simulate(sys6, duration=0.05, dt=0.01)
    data = figure_arrays.figure_data(sys6, run)
    assert data.position.shape == (len(run.t), 3) and data.angle_labels == ("roll", "pitch", "yaw")
    assert data.angular_velocity.shape == (len(run.t), 3)
    figs = figures.build_figures(data, ["object", "envelopes"])
    lines = figures.figure_lines(figs["object"])
    path = object_path_from_joints(sys6, run)
    np.testing.assert_allclose(lines["position:z"][1], path.position[:, 2], atol=1e-15)
    np.testing.assert_allclose(lines["omega:x"][1], path.velocity[:, 3], atol=1e-15)
    lines = figures.figure_lines(figs["envelopes"])
    assert sum(k.startswith("envelope:optimal:max:") for k in lines) == sys6.dof


def test_mismatched_trajectory_is_rejected(system, traj):
    other = Trajectory(traj.t, traj.q[:, :3], traj.dq[:, :3], traj.ddq[:, :3], traj.joint_names[:3])
    with pytest.raises(TrajectoryError, match="do not match"):
        figure_arrays.figure_data(system, other)


def test_output_path_that_is_a_file_is_an_error(system, traj, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(CoopDynamicsError, match="not a folder"):
        figures.plot_trajectory_figures(system, traj, f)


# ------------------------------------------------------------------------------------------
# sources
# ------------------------------------------------------------------------------------------


def test_load_source_csv(system, traj, csv_path):
    got = recorded_trajectory.load_source(csv_path, system)
    np.testing.assert_allclose(got.q, traj.q)
    np.testing.assert_allclose(got.ddq, traj.ddq)
    assert got.tau is None


def test_load_source_csv_with_torque_columns(system, traj, tmp_path):
    path = tmp_path / "with_tau.csv"
    header = trajectory_header(system.joint_names) + [f"tau.{j}" for j in system.joint_names]
    np.savetxt(
        path,
        np.column_stack([traj.t, traj.q, traj.dq, traj.ddq, traj.tau]),
        delimiter=",",
        header=",".join(header),
        comments="",
        fmt="%.17g",
    )
    got = recorded_trajectory.load_source(path, system)
    np.testing.assert_allclose(got.tau, traj.tau)


@pytest.mark.parametrize("bare_mcap", [False, True])
def test_load_bag_folder_and_bare_mcap(system, traj, tmp_path, bare_mcap):
    commands = traj.tau + 0.01
    bag = write_bag(tmp_path / "run", system, traj, commands=commands, shuffle_names=True)
    source = next(bag.glob("*.mcap")) if bare_mcap else bag
    rec = recorded_trajectory.load_recording(source, system)
    got = rec.trajectory
    assert got.joint_names == system.joint_names
    np.testing.assert_allclose(got.t, traj.t - traj.t[0], atol=1e-9)
    np.testing.assert_allclose(got.q, traj.q, atol=1e-15)
    np.testing.assert_allclose(got.dq, traj.dq, atol=1e-15)
    np.testing.assert_allclose(got.ddq, np.gradient(traj.dq, got.t, axis=0), atol=1e-9)
    np.testing.assert_allclose(got.tau, traj.tau)  # the effort field
    np.testing.assert_allclose(rec.commands, commands)  # command k: the one computed from state k
    assert rec.start_stamp_ns == T0_NS


def test_bag_without_velocity_differentiates_positions(system, traj, tmp_path):
    bag = write_bag(tmp_path / "novel", system, traj, velocity=False)
    got = recorded_trajectory.load_source(bag, system)
    np.testing.assert_allclose(got.dq, np.gradient(traj.q, got.t, axis=0), atol=1e-9)


def test_bag_arms_with_different_stamps_are_aligned(system, traj, tmp_path):
    shift = 5_000_000  # arm 2 stamped 5 ms later than arm 1
    bag = write_bag(tmp_path / "shifted", system, traj, stamp_offset_ns=[0, shift])
    got = recorded_trajectory.load_source(bag, system)
    # arm 1's stamps inside the common interval: the first sample lies before arm 2 starts
    np.testing.assert_allclose(got.t, traj.t[1:] - traj.t[1], atol=1e-9)
    sl1, sl2 = system.arm_slices
    np.testing.assert_allclose(got.q[:, sl1], traj.q[1:, sl1], atol=1e-15)
    expect = np.column_stack(
        [np.interp(traj.t[1:], traj.t + shift * 1e-9, traj.q[:, c]) for c in range(sl2.start, sl2.stop)]
    )
    np.testing.assert_allclose(got.q[:, sl2], expect, atol=1e-12)


def test_bag_without_joint_states_of_an_arm(system, traj, tmp_path):
    bag = write_bag(tmp_path / "one_arm", system, traj, arms=[0])
    with pytest.raises(TrajectoryError, match=r"no joint states of arm2.*/arm2/joint_states"):
        recorded_trajectory.load_source(bag, system)


def test_missing_source(system, tmp_path):
    with pytest.raises(TrajectoryError, match="no such file or folder"):
        recorded_trajectory.load_source(tmp_path / "nothing.mcap", system)


def test_plot_from_bag_uses_commands_as_applied(system, traj, tmp_path):
    bag = write_bag(tmp_path / "cmd", system, traj, commands=traj.tau * 0.5)
    rec = recorded_trajectory.load_recording(bag, system)
    data = figure_arrays.figure_data(system, rec.trajectory, forward_torques=rec.commands)
    np.testing.assert_allclose(data.applied, traj.tau * 0.5)
    np.testing.assert_allclose(data.recorded_effort, traj.tau)


# ------------------------------------------------------------------------------------------
# the command line, in process
# ------------------------------------------------------------------------------------------


def test_cli_plot_csv(csv_path, tmp_path, capsys):
    out = tmp_path / "figs"
    assert cli.main(["plot", str(csv_path), "--out", str(out), "--config", str(CONFIG)]) == 0
    printed = capsys.readouterr().out
    for name in figures.FIGURES:
        assert (out / f"{name}.png").is_file()
        assert str(out / f"{name}.png") in printed
    assert "capacity" in printed


def test_cli_plot_bag_default_config(system, traj, tmp_path, capsys):
    bag = write_bag(tmp_path / "bag", system, traj, commands=traj.tau)
    out = tmp_path / "figs"
    assert cli.main(["plot", str(bag), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.glob("*.png")) == sorted(f"{n}.png" for n in figures.FIGURES)


@pytest.mark.parametrize(
    "make_source, message",
    [
        (lambda d, s, t: d / "missing.csv", "no such file or folder"),
        (lambda d, s, t: write_bag(d / "arm1_only", s, t, arms=[0]), "no joint states of arm2"),
        (lambda d, s, t: (d / "bad.csv").write_text("t,q.x\n0,1\n") and d / "bad.csv", "missing column"),
    ],
)
def test_cli_plot_bad_input_exits_2_with_one_line(system, traj, tmp_path, capsys, make_source, message):
    source = make_source(tmp_path, system, traj)
    assert cli.main(["plot", str(source), "--out", str(tmp_path / "figs")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert err.startswith("coop-dynamics plot: error:")
    assert not (tmp_path / "figs").exists()
