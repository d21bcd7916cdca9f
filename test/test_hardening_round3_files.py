"""Hardening round 3 (issue 25), the low findings on files, each one line and tested: a FIFO given as a
config, URDF or CSV hung the reader; a 60 MB URDF took 76 s (and a deep one overflowed the stack);
``package://pkg/../`` left the package; ``paper`` on a full disk left 2 of its 4 files; a YAML key
given twice was taken silently; reference_node published up to 10**5 points where id_node takes 2*10**4.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest
from core_fixtures import PAPER_YAML

from coop_dynamics.errors import ConfigError, OutputFileError, TrajectoryError
from coop_dynamics.io import csvio
from coop_dynamics.model.config import load_system
from coop_dynamics.model.safe_yaml import load_yaml_file
from coop_dynamics.model.urdf import MAX_URDF_CHARS, read_urdf_chain, read_urdf_chain_text, resolve_package_uri
from coop_dynamics.model.urdf_entry import robot_description_file


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "pipe"
    os.mkfifo(path)
    yield path
    # if a reader did block on it, a writer opened now lets it go (the test has failed by then)
    threading.Thread(target=lambda: open(path, "wb").close(), daemon=True).start()


@pytest.mark.parametrize("reader", ["yaml", "urdf", "robot_description", "csv", "config"])
def test_a_fifo_is_refused_without_blocking(fifo, reader):
    read = {
        "yaml": lambda: load_yaml_file(fifo),
        "urdf": lambda: read_urdf_chain(fifo, "a", "b"),
        "robot_description": lambda: robot_description_file(fifo),
        "csv": lambda: csvio.read_trajectory(fifo, ["j"]),
        "config": lambda: load_system(str(fifo)),
    }[reader]
    with pytest.raises((ConfigError, TrajectoryError), match="FIFO|not a regular file"):
        read()


def _urdf(links: int) -> str:
    parts = ['<robot name="r">'] + [
        f'<link name="l{i}"><inertial><mass value="1"/><origin xyz="0 0 0.1"/><inertia ixx="0.01" iyy="0.01" '
        f'izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        for i in range(links + 1)
    ]
    parts += [
        f'<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/><origin xyz="0 0 0.2"/>'
        f'<axis xyz="0 0 1"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>'
        for i in range(links)
    ]
    return "".join(parts + ["</robot>"])


def test_urdf_size_limit_and_a_deep_subtree(tmp_path):
    big = tmp_path / "big.urdf"
    big.write_bytes(b" " * (MAX_URDF_CHARS + 1))
    with pytest.raises(ConfigError, match="refused unread"):
        read_urdf_chain(big, "a", "b")
    with pytest.raises(ConfigError, match="more than"):
        robot_description_file(big)
    text = _urdf(2000)  # 1995 links hang below the chain l0 -> l5: recursion overflowed here
    chain = read_urdf_chain_text(text, "l0", "l5")
    assert len(chain.joint_names) == 5


def test_package_uri_stays_inside_its_package():
    ok = resolve_package_uri("package://example-robot-data/robots/panda_description/urdf/panda.urdf")
    assert ok.is_file()
    for uri in (
        "package://example-robot-data/../../../../../etc/hostname",
        "package://example-robot-data/robots/../../../example-robot-data/../../../etc/hostname",
    ):
        with pytest.raises(ConfigError, match="leaves the package"):
            resolve_package_uri(uri)


def test_paper_writes_its_four_files_or_none(tmp_path, monkeypatch):
    from coop_dynamics.cli import paper

    calls = []
    write = csvio.write_torques

    def failing(path, *args):
        calls.append(path)
        if len(calls) == 2:  # the second torque file: a full disk
            raise OutputFileError(path, OSError(28, "No space left on device"))
        return write(path, *args)

    monkeypatch.setattr(csvio, "write_torques", failing)
    out = tmp_path / "paper_run"
    (out / "keep.txt").parent.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(OutputFileError, match="paper_torques_optimal.csv|paper_torques_zero_internal.csv") as e:
        paper.reproduce(out, progress=False)
    assert ".staging" not in str(e.value)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]  # none of the four, nothing staged left
    monkeypatch.setattr(csvio, "write_torques", write)
    paper.reproduce(out, progress=False)
    assert {p.name for p in out.iterdir()} == {
        "keep.txt",
        "paper_forward.csv",
        "paper_torques_zero_internal.csv",
        "paper_torques_optimal.csv",
        "paper_summary.json",
    }


def test_a_yaml_key_given_twice_is_refused(tmp_path):
    cfg = tmp_path / "twice.yaml"
    cfg.write_text(Path(PAPER_YAML).read_text() + "\ngravity: [0.0, 0.0, 0.0]\n")
    with pytest.raises(ConfigError, match="repeats the key 'gravity'"):
        load_system(str(cfg))


def test_one_reference_size_limit_on_both_nodes():
    from coop_dynamics.control.reference_schedule import MAX_REFERENCE_POINTS
    from coop_dynamics.io.reference_build import MAX_POINTS, ReferenceParameterError, point_to_point_path

    assert MAX_POINTS == MAX_REFERENCE_POINTS == 20_000
    system = load_system(str(PAPER_YAML))
    point_to_point_path(system, [0, -0.01, 0], [0, 0, 0.05], 1.0, 0.999, 1e-4)  # 20,000 points: taken
    with pytest.raises(ReferenceParameterError, match="more than 20000"):
        point_to_point_path(system, [0, -0.01, 0], [0, 0, 0.05], 1.0, 1.0, 1e-4)
