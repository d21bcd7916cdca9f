"""Issue 14, item 7: the command line and the files refuse what they cannot do right, by name.

Each test is one scenario of the adversarial probe: non-finite results (nothing written, exit 2),
write errors (named file, no partial file), YAML alias bombs and huge integers, size limits
(duration, substeps, rows, arms, the best-capacity LP), a CSV byte-order mark, ``bag`` exit codes,
malformed bag QoS metadata (``bag info|recover|plot``) and ``recover`` never leaving a bag that
claims more than it holds.
"""

from __future__ import annotations

import copy
import os
import time

import numpy as np
import pytest
import yaml
from core_fixtures import PAPER_YAML, paper_dict, paper_system
from fakes import FillingFile  # noqa: E402

from coop_dynamics.cli.main import main
from coop_dynamics.dynamics.simulation import simulate
from coop_dynamics.errors import ConfigError, NonFiniteError, OutputFileError, RecordingError, TrajectoryError
from coop_dynamics.io import atomic, bag_reader, bag_recover, csvio
from coop_dynamics.io.bag_writer import BagWriter
from coop_dynamics.load.capacity import MAX_BEST_SAMPLES, best_capacity, load_capacity
from coop_dynamics.model.config import MAX_ARMS, system_from_dict
from coop_dynamics.model.safe_yaml import MAX_YAML_ALIASES, load_yaml, load_yaml_file

NAMES = paper_system().joint_names
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")  # overflow on the way to a refusal


@pytest.fixture(scope="module")
def run_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "run.csv"
    csvio.write_trajectory(path, simulate(paper_system(), None, 0.2, 0.01))
    return path


def _edited_csv(src, dst, column, value, rows=(5, 6)):
    lines = src.read_text().splitlines()
    col = lines[0].split(",").index(column)
    for r in rows:
        cells = lines[r + 1].split(",")
        cells[col] = value
        lines[r + 1] = ",".join(cells)
    dst.write_text("\n".join(lines) + "\n")
    return dst


def _run(capsys, *argv):
    code = main([*argv])
    out = capsys.readouterr()
    return code, out.out, out.err


# ------------------------------------------------------------------ non-finite results


def test_inverse_refuses_non_finite_torques_and_writes_nothing(tmp_path, capsys, run_csv):
    big = _edited_csv(run_csv, tmp_path / "big.csv", "dq.arm1_joint1", "1e200")
    out = tmp_path / "tau.csv"
    code, _, err = _run(capsys, "inverse", "--trajectory", str(big), "--out", str(out))
    assert code == 2 and "not finite" in err and err.count("\n") == 1 and "Warning" not in err
    assert not out.exists() and list(tmp_path.glob(".tau.csv*")) == []


def test_capacity_refuses_non_finite_torques_instead_of_a_wrong_capacity(tmp_path, capsys, run_csv):
    big = _edited_csv(run_csv, tmp_path / "big.csv", "dq.arm1_joint1", "1e200")
    code, out, err = _run(capsys, "capacity", "--trajectory", str(big), "--json")
    assert code == 2 and out == "" and "not finite" in err and "arm1_joint1" in err
    traj = csvio.read_trajectory(big, NAMES)
    with pytest.raises(NonFiniteError):
        load_capacity(paper_system(), traj.t, traj.q, traj.dq, traj.ddq, "optimal")
    with pytest.raises(NonFiniteError):
        best_capacity(paper_system(), traj.t, traj.q, traj.dq, traj.ddq)


@pytest.mark.parametrize("command", ["inverse", "capacity"])
def test_extreme_weights_are_a_named_refusal(tmp_path, capsys, run_csv, command):
    extra = ["--out", str(tmp_path / "tau.csv")] if command == "inverse" else []
    code, out, err = _run(
        capsys, command, "--trajectory", str(run_csv), "--method", "optimal", "--weights", "1e308,1,1,1,1,1", *extra
    )
    assert code == 2 and "--weights" in err and out == ""
    assert not (tmp_path / "tau.csv").exists()


def test_plot_refuses_a_recording_with_non_finite_dynamics(tmp_path, capsys, run_csv):
    pytest.importorskip("matplotlib")
    big = _edited_csv(run_csv, tmp_path / "big.csv", "dq.arm1_joint1", "1e200")
    code, _, err = _run(capsys, "plot", str(big), "--out", str(tmp_path / "figs"))
    assert code == 2 and "not finite" in err
    assert not list((tmp_path / "figs").glob("*.png")) if (tmp_path / "figs").exists() else True


def test_csv_writer_never_writes_a_non_finite_value(tmp_path):
    traj = simulate(paper_system(), None, 0.02, 0.01)
    traj.dq[1, 2] = np.nan
    with pytest.raises(NonFiniteError, match=r"dq\.arm1_joint3.*row 2"):
        csvio.write_trajectory(tmp_path / "x.csv", traj)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ write errors


@pytest.mark.parametrize("command", ["simulate", "paper"])
def test_full_disk_names_the_file_and_leaves_no_truncated_file(tmp_path, capsys, monkeypatch, command):
    real = os.fdopen
    monkeypatch.setattr(atomic.os, "fdopen", lambda fd, *a, **k: FillingFile(real(fd, *a, **k), 5000))
    if command == "simulate":
        target = tmp_path / "run.csv"
        code, _, err = _run(capsys, "simulate", "--quiet", "--duration", "0.2", "--out", str(target))
    else:
        target = tmp_path / "paper" / "paper_forward.csv"
        code, _, err = _run(capsys, "paper", "--quiet", "--out", str(tmp_path / "paper"))
    assert code == 2 and str(target) in err and "No space left" in err, err
    left = [p.name for p in target.parent.iterdir()]
    assert left == [], left  # neither the target nor a temporary file


def test_atomic_write_keeps_the_old_file_on_error(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic.atomic_write(target) as fh:
            fh.write("new, half")
            raise RuntimeError("boom")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    with pytest.raises(OutputFileError, match="nothing was written"):
        atomic.write_text_atomic(tmp_path / "a.txt" / "under_a_file", "x")
    atomic.write_text_atomic(target, "new")
    assert target.read_text() == "new" and oct(target.stat().st_mode & 0o777) != "0o600"


# ------------------------------------------------------------------ YAML limits and huge integers


BOMB = (
    "\n".join(
        ["a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
        + [f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]" for p, c in zip("abcdefg", "bcdefgh")]
        + ["notes: {x: [*h, *h, *h, *h, *h, *h, *h, *h, *h]}"]
    )
    + "\n"
)


def test_alias_bomb_is_refused_fast(tmp_path, capsys):
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB)
    assert len(BOMB) < 2000
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="aliases"):
        load_yaml_file(path)
    assert time.perf_counter() - t0 < 1.0
    code, _, err = _run(capsys, "simulate", "--config", str(path), "--out", str(tmp_path / "x.csv"))
    assert code == 2 and "bomb.yaml" in err and "aliases" in err


def test_few_aliases_that_expand_exponentially_are_refused():
    text = "\n".join(f"x{i}: &a{i} [{'*a%d, *a%d' % (i - 1, i - 1) if i else '1'}]" for i in range(30))
    assert text.count("*") <= MAX_YAML_ALIASES
    with pytest.raises(ConfigError, match="expands"):
        load_yaml(text, "chain.yaml")


@pytest.mark.parametrize(
    "text, match",
    [
        ("[" * 200 + "]" * 200, "nests deeper"),
        ("x: " + "1" * 5000, "cannot represent"),
        ("a: [1, 2", "not valid YAML"),
        ("x: !!python/object:os.system ls", "not valid YAML"),
        ("x: 1\n" * 300_000, "bytes"),
    ],
)
def test_yaml_limits_are_named_errors(text, match):
    with pytest.raises(ConfigError, match=match):
        load_yaml(text, "f.yaml")


def test_yaml_anchors_below_the_limit_still_work():
    assert load_yaml("a: &x [1, 2]\nb: *x\n") == {"a": [1, 2], "b": [1, 2]}


def test_huge_integer_in_a_config_is_a_named_error(tmp_path, capsys):
    d = paper_dict()
    d["object"]["density"] = 10**400
    path = tmp_path / "huge.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError, match=r"object\.density.*integer of 401 digits"):
        system_from_dict(d)
    code, _, err = _run(capsys, "simulate", "--config", str(path), "--out", str(tmp_path / "x.csv"))
    assert code == 2 and "density" in err and "Traceback" not in err and len(err) < 300
    d["arms"][0]["base"] = {"xyz": [10**400, 0, 0]}
    with pytest.raises(ConfigError, match=r"arms\[0\]\.base\.xyz"):
        system_from_dict(d)


def test_params_file_goes_through_the_yaml_limits(tmp_path):
    from coop_dynamics.nodes._startup import params_file_problem

    bomb = tmp_path / "p.yaml"
    bomb.write_text(BOMB)
    problem = params_file_problem(["x", "--params-file", str(bomb)])
    assert problem is not None and "aliases" in problem and str(bomb) in problem


# ------------------------------------------------------------------ size limits


@pytest.mark.parametrize(
    "args, match",
    [
        (["--duration", "inf"], "--duration"),
        (["--duration", "1e9"], "rows"),
        (["--duration", "nan"], "--duration"),
        (["--substeps", "0"], "--substeps"),
        (["--substeps", "100000"], "--substeps"),
        (["--dt", "0"], "--dt"),
        (["--duration", "99", "--substeps", "1000"], "RK4 steps"),
    ],
)
def test_simulate_bounds_are_named(tmp_path, capsys, args, match):
    t0 = time.perf_counter()
    code, _, err = _run(capsys, "simulate", *args, "--out", str(tmp_path / "x.csv"))
    assert code == 2 and match in err and time.perf_counter() - t0 < 5
    assert not (tmp_path / "x.csv").exists()


def test_too_many_rows_are_refused_before_filling_memory(tmp_path, monkeypatch, run_csv):
    monkeypatch.setattr(csvio, "MAX_CSV_ROWS", 10)
    with pytest.raises(TrajectoryError, match="more than 10 data rows"):
        csvio.read_trajectory(run_csv, NAMES)
    monkeypatch.setattr(csvio, "MAX_CSV_BYTES", 100)
    with pytest.raises(TrajectoryError, match="bytes"):
        csvio.read_trajectory(run_csv, NAMES)


def test_a_million_row_csv_is_refused_quickly(tmp_path):
    path = tmp_path / "long.csv"
    row = ",".join(["0.5"] * 19) + "\n"
    with path.open("w") as fh:
        fh.write(",".join(csvio.trajectory_header(NAMES)) + "\n")
        fh.write(row * 1_000_000)
    t0 = time.perf_counter()
    with pytest.raises(TrajectoryError, match="more than"):
        csvio.read_trajectory(path, NAMES)
    assert time.perf_counter() - t0 < 10


def test_best_capacity_refuses_more_samples_than_its_lp_takes():
    n = MAX_BEST_SAMPLES + 1
    z = np.zeros((n, 6))
    with pytest.raises(TrajectoryError, match="linear programme"):
        best_capacity(paper_system(), np.arange(n) * 1e-3, z, z, z)


def test_more_arms_than_the_kernel_takes_are_refused():
    from coop_dynamics.dynamics import kernel

    assert MAX_ARMS == kernel.MAX_ARMS
    d = paper_dict()
    d["arms"] = [copy.deepcopy(d["arms"][0]) for _ in range(1000)]
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=f"1000 arms; at most {MAX_ARMS}"):
        system_from_dict(d)
    assert time.perf_counter() - t0 < 1
    d = paper_dict()
    d["arms"][0]["links"] = d["arms"][0]["links"] * 20
    with pytest.raises(ConfigError, match="at most 16"):
        system_from_dict(d)


# ------------------------------------------------------------------ BOM


def test_csv_with_a_byte_order_mark_reads(tmp_path, run_csv):
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + run_csv.read_bytes())
    a, b = csvio.read_trajectory(bom, NAMES), csvio.read_trajectory(run_csv, NAMES)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.t, b.t)


# ------------------------------------------------------------------ bags


def _bag_with_qos(path, qos_text):
    """A complete bag whose one channel carries ``qos_text`` as its offered_qos_profiles metadata."""
    from mcap.writer import Writer

    path.mkdir()
    with open(path / f"{path.name}_0.mcap", "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("std_msgs/msg/Float64MultiArray", "ros2msg", b"float64[] data")
        cid = w.register_channel("/x", "cdr", sid, {"offered_qos_profiles": qos_text, "topic_type_hash": ""})
        w.add_message(cid, log_time=1, data=b"\x00\x01\x00\x00" + b"\x00" * 12, publish_time=1)
        w.finish()
    return path


@pytest.mark.parametrize("qos", ["{[: not yaml", "just a string", "- 5\n- 6", "- {depth: inf}"])
def test_malformed_qos_metadata_is_a_named_error_everywhere(tmp_path, capsys, qos):
    bag = _bag_with_qos(tmp_path / "b", qos)
    with pytest.raises(RecordingError, match="offered_qos_profiles"):
        bag_reader.bag_info(bag)
    code, _, err = _run(capsys, "bag", "info", str(bag))
    assert code == 2 and "offered_qos_profiles" in err and "/x" in err
    code, _, err = _run(capsys, "bag", "recover", str(bag / "b_0.mcap"), str(tmp_path / "fixed"))
    assert code == 2 and "offered_qos_profiles" in err
    assert not (tmp_path / "fixed").exists()  # no "complete, 0 messages" bag is left behind
    code, _, err = _run(capsys, "plot", str(bag), "--out", str(tmp_path / "figs"))
    assert code == 2 and "offered_qos_profiles" in err


def test_recover_removes_its_bag_when_it_fails_midway(tmp_path, monkeypatch):
    src = tmp_path / "src"
    with BagWriter(src) as w:
        w.add_topic("/a", "std_msgs/msg/Float64MultiArray")
        for i in range(50):
            w.write("/a", b"\x00\x01\x00\x00" + b"\x00" * 4, i + 1)
    calls = {"n": 0}
    real = BagWriter.write

    def failing(self, *a, **k):
        calls["n"] += 1
        if calls["n"] > 10:
            raise RecordingError(self.path, "cannot write (simulated)")
        return real(self, *a, **k)

    monkeypatch.setattr(BagWriter, "write", failing)
    with pytest.raises(RecordingError, match="simulated"):
        bag_recover.recover(src, tmp_path / "dst")
    assert not (tmp_path / "dst").exists()


def test_bag_errors_exit_2(tmp_path, capsys):
    assert _run(capsys, "bag", "info", str(tmp_path / "missing"))[0] == 2
    (tmp_path / "junk.mcap").write_bytes(b"junk" * 10)
    assert _run(capsys, "bag", "info", str(tmp_path / "junk.mcap"))[0] == 2
    assert _run(capsys, "bag", "recover", str(tmp_path / "junk.mcap"), str(tmp_path / "o"))[0] == 2


@pytest.mark.parametrize(
    "meta",
    [
        "{[: no",
        "rosbag2_bagfile_information: 5",
        "x: 1",
        "rosbag2_bagfile_information: {relative_file_paths: []}",
        BOMB,
    ],
)
def test_malformed_bag_metadata_is_a_named_error(tmp_path, meta):
    bag = tmp_path / "b"
    bag.mkdir()
    (bag / "metadata.yaml").write_text(meta)
    with pytest.raises(RecordingError, match="metadata.yaml"):
        bag_reader.bag_info(bag)


def test_intact_topic_counts_are_what_is_on_disk(tmp_path):
    with BagWriter(tmp_path / "b", chunk_size=200) as w:
        w.add_topic("/a", "std_msgs/msg/Float64MultiArray")
        for i in range(30):
            w.write("/a", b"\x00\x01\x00\x00" + b"\x00" * 40, i + 1)
    file = tmp_path / "b" / "b_0.mcap"
    assert bag_reader.intact_topic_counts(file) == {"/a": 30}
    torn = tmp_path / "torn.mcap"
    seen = []
    for k in range(1, 10):
        torn.write_bytes(file.read_bytes()[: file.stat().st_size * k // 10])
        n = bag_reader.intact_topic_counts(torn).get("/a", 0)
        assert bag_reader.bag_info(torn)["message_count"] == n  # what `bag info` and `recover` see
        seen.append(n)
    assert seen == sorted(seen) and any(0 < n < 30 for n in seen), seen
    assert PAPER_YAML.is_file()
