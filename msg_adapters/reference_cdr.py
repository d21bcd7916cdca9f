"""A serialized ``trajectory_msgs/MultiDOFJointTrajectory`` (CDR bytes) -> ``ObjectReference`` without message objects.

``rclpy.serialization.deserialize_message`` builds a Python object for every point, transform and twist:
0.8 s for a 10 001-point reference on this machine, most of the time id_node needs to accept it.
The object reference's messages have one layout, point after point (one transform, at most one
velocity and one acceleration twist each, :mod:`msg_adapters.trajectory`), so once the first point's
layout is read the whole sequence is a strided array: :func:`reference_from_cdr` reads it with numpy
(~5 ms) and checks every point's counts, then validates like :func:`~msg_adapters.trajectory.reference_from_msg`
(the same errors). A message whose points do not all share the first one's layout gives ``None``: the
caller deserializes it the ordinary way (which names what is wrong with it).

CDR (XCDR1, as rmw_fastrtps writes it): a 4-byte encapsulation header (``00 01``: little endian), then
the fields, each aligned to its size from the start of the data after the header; a sequence or a
string is a uint32 count then its elements (a string's count includes its NUL).
"""

from __future__ import annotations

import struct

import numpy as np

from msg_adapters.errors import InvalidReference
from msg_adapters.trajectory import ObjectReference, _check_rows_finite, _check_times, _normalise_quaternions

_LITTLE = b"\x00\x01"


class _Malformed(Exception):
    """Bytes that are not a well-formed message of the expected layout (the caller falls back)."""


class _Reader:
    """Sequential reads of CDR primitives from ``data`` (the payload after the encapsulation header)."""

    def __init__(self, data: memoryview, at: int = 0) -> None:
        self.data, self.at = data, at

    def align(self, size: int) -> None:
        self.at += -self.at % size

    def u32(self) -> int:
        self.align(4)
        if self.at + 4 > len(self.data):
            raise _Malformed("truncated")
        (v,) = struct.unpack_from("<I", self.data, self.at)
        self.at += 4
        return v

    def i32(self) -> int:
        self.align(4)
        if self.at + 4 > len(self.data):
            raise _Malformed("truncated")
        (v,) = struct.unpack_from("<i", self.data, self.at)
        self.at += 4
        return v

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.at + n > len(self.data):
            raise _Malformed("bad string")
        raw = bytes(self.data[self.at : self.at + n - 1])
        self.at += n
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise _Malformed("not UTF-8") from None

    def doubles(self, count: int) -> int:
        """Skip ``count`` float64 (aligned); returns their offset."""
        self.align(8)
        at = self.at
        self.at += 8 * count
        if self.at > len(self.data):
            raise _Malformed("truncated")
        return at


def _point_layout(r: _Reader, at: int) -> tuple[list[tuple[int, int]], list, int, int]:
    """One point read from offset ``at``: ([(offset, count) of its transforms, velocities, accelerations],
    [offset of the transform's 7 doubles, of each twist's 6 (None: no twist), of time_from_start], at, its size);
    offsets relative to ``at``."""
    r.at = at
    counts, offsets = [], []
    for width in (7, 6, 6):
        c = r.u32()
        counts.append((r.at - 4 - at, c))
        if c > 1:
            raise _Malformed("more than one element")
        offsets.append(r.doubles(width) - at if c else None)
    r.i32(), r.u32()
    offsets.append(r.at - 8 - at)
    return counts, offsets, at, r.at - at


def _stamp(sec: int, nanosec: int, field: str, index: int | None = None) -> float:
    """``sec + nanosec / 1e9`` as :func:`msg_adapters.time.from_time_msg` (the same check and message)."""
    if not 0 <= nanosec < 1_000_000_000:
        raise InvalidReference(field, f"nanosec {nanosec!r} is not in [0, 1e9)", index=index)
    return sec + nanosec / 1e9


def reference_from_cdr(raw: bytes | bytearray | memoryview, max_points: int | None = None) -> ObjectReference | None:
    """The :class:`ObjectReference` of a serialized MultiDOFJointTrajectory whose points share one layout, or None.

    "One layout": every point has one transform and the same numbers of velocity and acceleration twists
    (0 or 1) as the first (their byte offsets still depend on where the point starts modulo 8).

    None: not little-endian CDR, malformed or truncated, more than one joint name, or points of different
    layouts (then ``deserialize_message`` + :func:`~msg_adapters.trajectory.reference_from_msg` decide).

    Raises:
        InvalidReference: what :func:`~msg_adapters.trajectory.reference_from_msg` raises for the same message;
            ``"points"`` when it has more than ``max_points`` points (checked before any array is made).
    """
    view = memoryview(raw).cast("B")
    if len(view) < 8 or bytes(view[:2]) != _LITTLE:
        return None
    data = view[4:]
    try:
        r = _Reader(data)
        sec, nanosec = r.i32(), r.u32()
        frame_id = r.string()
        names = [r.string() for _ in range(min(r.u32(), 2))]
        if len(names) != 1:
            return None
        n = r.u32()
        if n == 0:
            raise InvalidReference("points", "empty trajectory: no points")
        if max_points is not None and n > max_points:
            raise InvalidReference("points", f"{n} points: more than {max_points}")
        # the layout of a point depends on its offset modulo 8 (doubles are 8-aligned, counts 4-aligned): one
        # layout per phase (0 or 4), read at the first point of that phase; the points' offsets follow (bytes
        # after the last point are ignored, as the middleware's deserializer does)
        layouts: dict[int, tuple[list[tuple[int, int]], list, int, int]] = {}
        at_points = np.empty(n, dtype=np.int64)
        at = r.at
        for k in range(n):
            lay = layouts.get(at % 8)
            if lay is None:
                lay = layouts[at % 8] = _point_layout(r, at)
            at_points[k] = at
            at += lay[3]
            if at > len(data):  # a count larger than the bytes hold
                return None
    except _Malformed:
        return None
    first = layouts[int(at_points[0]) % 8]
    if first[0][0][1] != 1 or any([c for _, c in lay[0]] != [c for _, c in first[0]] for lay in layouts.values()):
        return None
    buf = np.frombuffer(data, dtype=np.uint8)
    groups = [(np.flatnonzero(at_points % 8 == ph), lay) for ph, lay in layouts.items()]

    def gather(field: int, width: int, dtype: str) -> np.ndarray:
        """Every point's ``width`` values of ``dtype`` at its layout's offset ``field``, in point order."""
        out = np.empty((n, width), dtype=dtype)
        size = np.dtype(dtype).itemsize * width
        for idx, lay in groups:
            pos = at_points[idx][:, None] + lay[1][field] + np.arange(size)
            out[idx] = buf[pos].view(dtype)
        return out

    for j in range(3):  # every point's counts are its layout's
        for idx, lay in groups:
            pos = at_points[idx][:, None] + lay[0][j][0] + np.arange(4)
            if not np.all(buf[pos].view("<u4")[:, 0] == lay[0][j][1]):
                return None
    offsets = first[1]
    sec_nsec = gather(3, 2, "<i4")
    t_sec, t_nsec = sec_nsec[:, 0].astype(np.int64), sec_nsec[:, 1].view("<u4").astype(np.int64)
    stamp = _stamp(sec, nanosec, "header.stamp")
    bad = np.flatnonzero(t_nsec >= 1_000_000_000)
    if bad.size:
        _stamp(0, int(t_nsec[bad[0]]), "points.time_from_start", int(bad[0]))
    t = t_sec + t_nsec / 1e9

    def doubles(k: int, width: int) -> np.ndarray:
        return np.zeros((n, width)) if offsets[k] is None else gather(k, width, "<f8").astype(np.float64)

    pose = doubles(0, 7)
    vel, acc = doubles(1, 6), doubles(2, 6)
    _check_rows_finite(pose[:, :3], "points.transforms.translation")
    _check_rows_finite(pose[:, 3:], "points.transforms.rotation")
    _check_rows_finite(vel, "points.velocities")
    _check_rows_finite(acc, "points.accelerations")
    quat = _normalise_quaternions(pose[:, 3:], "points.transforms.rotation")
    _check_times(t, "points.time_from_start")
    return ObjectReference(
        t,
        pose[:, :3],
        quat,
        vel[:, :3],
        vel[:, 3:],
        acc[:, :3],
        acc[:, 3:],
        stamp=stamp,
        frame_id=frame_id,
        joint_name=names[0],
        velocities_given=offsets[1] is not None,
        accelerations_given=offsets[2] is not None,
    )


def frame_of_cdr(raw: bytes | bytearray | memoryview) -> str | None:
    """``header.frame_id`` of a serialized message with a Header first, or None when it cannot be read."""
    view = memoryview(raw).cast("B")
    if len(view) < 8 or bytes(view[:2]) != _LITTLE:
        return None
    try:
        r = _Reader(view[4:])
        r.i32(), r.u32()
        return r.string()
    except (ValueError, UnicodeDecodeError):
        return None
