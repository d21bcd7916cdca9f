"""Hardening round 3 (issue 25), item 9: the round's cases as properties, fuzzed with hypothesis.

* no stamp pattern captures the stamp policy: random injections (far ahead, just ahead, behind, bursts
  that agree, on any arm) among a valid stream refuse no valid state, on the node's clock and off it
  (sim-time stamps on a wall-time node);
* a refusal never repeats a command: over any sequence of computed sets, refusals and watchdog ticks,
  the policy's zero sets are at most one per stretch without a computed command;
* ``bag recover`` after random corruptions (flipped, zeroed, inserted or cut bytes) keeps every message
  of every chunk the corruption did not touch, and raises nothing but its named error.
"""

from __future__ import annotations

from datetime import timedelta

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from coop_dynamics.control.clock_policy import StampPolicy
from coop_dynamics.control.command_guard import RefusalPolicy
from coop_dynamics.errors import RecordingError
from coop_dynamics.io import bag_recover

FAST = settings(
    max_examples=300,
    deadline=timedelta(milliseconds=2000),
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

#: what an injected state is stamped, relative to the stream's current stamp (s)
OFFSETS = st.one_of(
    st.sampled_from([1000.0, 1e6, 0.9, 0.3, 0.26, -0.5, -40.0, 3600.0, 2147483647.0]),
    st.floats(-1e4, 1e9, allow_nan=False),
)


@FAST
@given(
    on_clock=st.booleans(),
    injections=st.lists(st.tuples(st.integers(0, 199), st.integers(0, 1), OFFSETS, st.integers(1, 50)), max_size=12),
)
def test_no_stamp_pattern_refuses_a_valid_state(on_clock, injections):
    """200 valid sets of two arms at 1 kHz; before set i, ``n`` states of arm k stamped ``offset`` ahead of it
    (a burst of n that agree, 1 ms apart). Every valid state is accepted."""
    t0 = 1.8e9 if on_clock else 1.0
    clock = [t0]
    policy = StampPolicy(2, lambda: clock[0] if on_clock else 1.8e9, max_jump=1.0)
    at = {}
    for i, k, offset, n in injections:
        at.setdefault(i, []).append((k, offset, n))
    for i in range(200):
        t = round(t0 + 1e-3 * i, 9)
        clock[0] = t  # (on the clock: the node's clock reads the stream's time)
        for k, offset, n in at.get(i, []):
            for j in range(n):
                policy.check(k, t + offset + 1e-3 * j)
        assert policy.check(0, t) is None and policy.check(1, t) is None, (i, t, policy.floor, policy.last)
        policy.paired([t, t])


@FAST
@given(
    events=st.lists(st.tuples(st.sampled_from(["command", "refused", "tick"]), st.floats(0.0, 0.3)), max_size=80),
    policy=st.sampled_from(["hold_last", "zero", "stop"]),
    on_timeout=st.sampled_from(["zero", "stop"]),
)
def test_a_refusal_never_repeats_a_command(events, policy, on_timeout):
    refusals = RefusalPolicy()
    now, stretch_zeros, commanded = 0.0, 0, False
    for what, dt in events:
        now += dt
        if what == "command":
            refusals.commanded(now)
            commanded, stretch_zeros = True, 0
        elif what == "refused":
            stretch_zeros += refusals.refused(now, policy, 0.5, on_timeout)
        else:
            stretch_zeros += refusals.expired(now, policy, 0.5, on_timeout)
        assert stretch_zeros <= 1
        if policy == "stop" or (policy == "hold_last" and on_timeout == "stop"):
            assert stretch_zeros == 0
        if policy == "hold_last" and not commanded:
            assert stretch_zeros == 0  # nothing held, nothing to give up


@pytest.fixture(scope="module")
def bag_file(tmp_path_factory):
    from bag_fixtures import chunk_message_counts, write_sample_bag
    from mcap.reader import make_reader

    path = tmp_path_factory.mktemp("fuzzbag") / "b"
    write_sample_bag(path, n=600, chunk_size=3000, zero_padding=True)  # the same bytes in every run
    f = path / "b_0.mcap"
    with open(f, "rb") as fh:
        starts = [ci.chunk_start_offset for ci in make_reader(fh).get_summary().chunk_indexes]
    return f.read_bytes(), [(s, e, n) for s, (e, n) in zip(starts, chunk_message_counts(f))]


@settings(
    max_examples=60,
    deadline=timedelta(milliseconds=5000),
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    damage=st.lists(
        st.tuples(st.sampled_from(["flip", "zero", "insert"]), st.floats(0.0, 1.0), st.integers(1, 3000)),
        min_size=1,
        max_size=3,
    ),
    cut=st.one_of(st.none(), st.floats(0.2, 1.0)),
)
# On the fixture's bag (its layout the same in every run since zero_padding; 41,990 bytes, 22 chunks with the
# installed mcap/zstd), the cases that failed before (test_bag_resync has them on any layout):
@example(damage=[("flip", 0.498547, 1)], cut=None)  # chunk 15's data length, byte 3: 436 of 570 kept, as in CI
@example(damage=[("flip", 0.00285, 1)], cut=None)  # chunk 0's data length, top byte: OverflowError
@example(damage=[("zero", 0.6425725562357453, 1620)], cut=None)  # read out of step after it: chunk 21 hidden
def test_recover_keeps_every_untouched_chunk(tmp_path_factory, bag_file, damage, cut):
    data, chunks = bag_file
    out = bytearray(data)
    touched: list[tuple[int, int]] = []  # ranges of the ORIGINAL file damaged (insertions shift the rest)
    shift_at = None
    for how, where, size in sorted(damage, key=lambda d: -d[1]):  # back to front: earlier offsets stay valid
        at = 8 + int(where * (len(data) - 9))
        if how == "flip":
            out[at] ^= 0xFF
            touched.append((at, at + 1))
        elif how == "zero":
            end = min(at + size, len(data))
            out[at:end] = bytes(end - at)
            touched.append((at, end))
        else:
            out[at:at] = bytes(range(256)) * (size // 256 + 1)
            touched.append((at, at + 1))
            shift_at = at if shift_at is None else min(shift_at, at)
    limit = len(data) if cut is None else int(cut * len(data))
    if cut is not None:
        out = out[: limit if shift_at is None or limit <= shift_at else limit + (len(out) - len(data))]
    folder = tmp_path_factory.mktemp("rec")
    src = folder / "broken.mcap"
    src.write_bytes(bytes(out))
    try:
        result = bag_recover.recover(src, folder / "fixed")
    except RecordingError:
        return  # e.g. the header itself destroyed: named, nothing left behind
    # chunks 1.. (chunk 0 holds the schemas and channels; the summary has them only in complete files)
    intact = [n for s, e, n in chunks[1:] if e <= limit and not any(a < e and s < b for a, b in touched)]
    if any(a < chunks[0][1] for a, _ in touched):  # the channel records may be gone with chunk 0
        return
    assert result.message_count >= sum(intact), (result.message_count, sum(intact), result.reason)
