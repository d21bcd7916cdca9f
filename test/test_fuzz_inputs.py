"""Issue 14, item 8: fuzzing the package's file inputs with hypothesis.

Configs (random mutations of config/paper.yaml's mapping, and random YAML text), CSVs
(``read_trajectory``/``read_torques``) and bag metadata (``metadata.yaml``, a channel's
``offered_qos_profiles``): whatever the input, the result is a valid value or one of the package's
named errors (a :class:`~coop_dynamics.errors.CoopDynamicsError`), never another exception, and
each example is fast (a deadline per example). The examples are few and small so the suite stays
quick; ``HYPOTHESIS_PROFILE``-independent settings are given per test.
"""

from __future__ import annotations

import copy
import shutil
import tempfile
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from core_fixtures import paper_dict, paper_system
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.io import bag_reader, csvio
from coop_dynamics.io.bag_schema import QosMetadataError, qos_profiles
from coop_dynamics.model.config import load_system, system_from_dict
from coop_dynamics.model.safe_yaml import load_yaml
from coop_dynamics.model.system import System

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

FAST = settings(
    max_examples=60,
    deadline=timedelta(milliseconds=1500),
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

PAPER = paper_dict()
NAMES = paper_system().joint_names


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path of a nested mapping/list (the root excluded)."""
    out = []
    if isinstance(node, dict):
        items = list(node.items())
    elif isinstance(node, list):
        items = list(enumerate(node))
    else:
        return out
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(_paths(v, prefix + (k,)))
    return out


PATHS = _paths(PAPER)

nasty_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**5), 10**5),
    st.just(10**400),
    st.just(-(10**400)),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 0.0, -1, 1e308, -1e-308, 1e-300]),
    st.text(max_size=8),
    st.sampled_from(["", "planar", "spatial", "midpoint", "object", "point", "arm1"]),
)
nasty_values = st.recursive(
    nasty_scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=6,
)


def _mutate(data: dict, path: tuple, op: str, value: Any) -> None:
    parent = data
    for k in path[:-1]:
        parent = parent[k]
    key = path[-1]
    if op == "delete":
        del parent[key]
    elif op == "duplicate" and isinstance(parent, list):
        parent.append(copy.deepcopy(parent[key]))
    elif op == "rename" and isinstance(parent, dict):
        parent[f"{key}_x"] = parent.pop(key)
    else:
        parent[key] = value


mutation = st.tuples(
    st.sampled_from(PATHS), st.sampled_from(["set", "set", "delete", "duplicate", "rename"]), nasty_values
)


def _still_valid_path(data: dict, path: tuple) -> bool:
    node: Any = data
    for k in path:
        if isinstance(node, dict) and k in node:
            node = node[k]
        elif isinstance(node, list) and isinstance(k, int) and 0 <= k < len(node):
            node = node[k]
        else:
            return False
    return True


def _mutated(mutations) -> dict:
    """The paper's config with each mutation applied where its path still exists."""
    data = copy.deepcopy(PAPER)
    for path, op, value in mutations:
        if _still_valid_path(data, path):
            _mutate(data, path, op, value)
    return data


@FAST
@given(st.lists(mutation, min_size=1, max_size=3))
def test_config_mutations_give_a_system_or_a_named_error(mutations):
    data = _mutated(mutations)
    try:
        system = system_from_dict(data, "fuzz.yaml")
    except CoopDynamicsError:
        return
    assert isinstance(system, System)
    assert np.all(np.isfinite(system.initial_positions)) and np.isfinite(system.obj.mass)


yaml_text = st.one_of(
    st.text(max_size=200),
    st.lists(
        st.sampled_from(
            [
                "a:",
                " &x",
                " *x",
                "[",
                "]",
                "{",
                "}",
                "- ",
                "\n",
                "  ",
                "1",
                "1e400",
                "!!str",
                "!!python/name:os.system",
                "<<: *x",
                "'",
                '"',
                "---",
                "...",
                ":",
                ",",
                "?",
            ]
        ),
        max_size=40,
    ).map("".join),
)


@FAST
@given(yaml_text)
def test_yaml_text_gives_a_value_or_a_config_error(text):
    try:
        load_yaml(text, "fuzz.yaml")
    except CoopDynamicsError:
        pass


@settings(
    max_examples=25,
    deadline=timedelta(milliseconds=3000),
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(st.lists(mutation, min_size=1, max_size=2))
def test_config_files_load_or_give_a_named_error(mutations):
    data = _mutated(mutations)
    folder = Path(tempfile.mkdtemp())
    try:
        path = folder / "c.yaml"
        try:
            path.write_text(yaml.safe_dump(data, allow_unicode=True))
        except (yaml.YAMLError, UnicodeEncodeError):
            return  # not representable as YAML text
        try:
            assert isinstance(load_system(path), System)
        except CoopDynamicsError:
            pass
    finally:
        shutil.rmtree(folder)


# ------------------------------------------------------------------ CSVs

cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.sampled_from(["", "nan", "inf", "-inf", "abc", "1e400", " 1 ", "0x10", "1,2", "\ufeff1", "1e-400", "--1"]),
)


@st.composite
def csv_text(draw, header):
    cols = list(header)
    if draw(st.booleans()):
        cols = draw(st.permutations(cols))
    if draw(st.integers(0, 4)) == 0 and cols:
        cols.pop(draw(st.integers(0, len(cols) - 1)))
    head = ",".join(cols)
    if draw(st.booleans()):
        head = "\ufeff" + head
    rows = draw(st.lists(st.lists(cells, min_size=max(0, len(cols) - 1), max_size=len(cols) + 1), max_size=5))
    if draw(st.booleans()):  # well-formed numeric rows with increasing time
        n = draw(st.integers(1, 4))
        rows = [[repr(float(i))] + ["0.1"] * (len(cols) - 1) for i in range(n)]
    return head + "\n" + "\n".join(",".join(r) for r in rows) + ("\n" if draw(st.booleans()) else "")


def _read_csv(text: str, reader):
    folder = Path(tempfile.mkdtemp())
    try:
        path = folder / "f.csv"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            return reader(path)
        except CoopDynamicsError:
            return None
    finally:
        shutil.rmtree(folder)


@FAST
@given(csv_text(csvio.trajectory_header(NAMES)))
def test_trajectory_csvs_read_or_give_a_named_error(text):
    traj = _read_csv(text, lambda p: csvio.read_trajectory(p, NAMES))
    if traj is not None:
        assert traj.q.shape == (len(traj.t), 6) and np.all(np.isfinite(traj.q)) and np.all(np.diff(traj.t) > 0)


@FAST
@given(st.one_of(csv_text(csvio.torque_header(NAMES)), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_torque_csvs_read_or_give_a_named_error(text):
    out = _read_csv(text, lambda p: csvio.read_torques(p, NAMES))
    if out is not None:
        t, tau = out
        assert tau.shape == (len(t), 6) and np.all(np.isfinite(tau))


# ------------------------------------------------------------------ bag metadata

meta_text = st.one_of(
    yaml_text,
    st.builds(
        lambda files, extra: yaml.safe_dump({"rosbag2_bagfile_information": {"relative_file_paths": files, **extra}}),
        st.one_of(st.lists(st.text(max_size=10), max_size=3), nasty_scalars),
        st.dictionaries(
            st.sampled_from(["version", "storage_identifier", "topics_with_message_count"]), nasty_scalars, max_size=2
        ),
    ),
)


@FAST
@given(meta_text, st.booleans())
def test_bag_metadata_reads_or_gives_a_named_error(text, with_file):
    folder = Path(tempfile.mkdtemp())
    try:
        bag = folder / "b"
        bag.mkdir()
        (bag / "metadata.yaml").write_text(text, encoding="utf-8", errors="surrogatepass")
        if with_file:
            (bag / "b_0.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 20)
        try:
            info = bag_reader.bag_info(bag)
        except CoopDynamicsError:
            return
        assert isinstance(info, dict) and info["message_count"] >= 0
    finally:
        shutil.rmtree(folder)


qos_text = st.one_of(
    yaml_text,
    st.lists(
        st.dictionaries(
            st.sampled_from(
                [
                    "history",
                    "depth",
                    "reliability",
                    "durability",
                    "deadline",
                    "lifespan",
                    "liveliness",
                    "liveliness_lease_duration",
                ]
            ),
            nasty_values,
            max_size=4,
        ),
        max_size=2,
    ).map(lambda v: yaml.safe_dump(v)),
)


@FAST
@given(qos_text)
def test_qos_metadata_parses_or_gives_a_named_error(text):
    try:
        profiles = qos_profiles(text)
    except QosMetadataError:
        return
    assert isinstance(profiles, list) and all(isinstance(p, dict) for p in profiles)
    yaml.safe_dump(profiles)  # what the writer will store again
