"""A study's results on disk: one CSV part per finished batch, written atomically, merged into one table.

Layout of ``--out DIR``::

    DIR/study.json          the spec (parsed), its fingerprint, the task count
    DIR/parts/part-<first>-<last>.csv   the rows of one batch (tasks first..last), complete or absent
    DIR/results.csv         every row, sorted by task then method (written when the study ends)

A part is written to a temporary file in the same folder and renamed into place
(``os.replace``), so a study killed at any moment leaves only whole parts behind; ``--resume``
reads them, skips their tasks and computes the rest. Floats are written with ``repr`` (shortest
round-trip form), so a table read back is bit-identical to the rows that were computed.
"""
from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any, Iterable, Sequence

from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.load.study import COLUMNS, StudySpec

_INT_COLUMNS = ("task_id", "samples")
_BOOL_COLUMNS = ("feasible",)
_FLOAT_COLUMNS = ("dx", "dy", "dz", "rx", "ry", "rz", "duration_s", "dt_s", "capacity_kg", "limiting_time_s",
                  "minimum_kg", "ik_time_s", "compute_time_s")


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return "" if value is None else str(value)


def _parse(column: str, text: str) -> Any:
    if column in _INT_COLUMNS:
        return int(text)
    if column in _BOOL_COLUMNS:
        return text == "true"
    if column in _FLOAT_COLUMNS:
        return float(text)
    return text


def write_rows_atomic(path: Path, rows: Iterable[dict[str, Any]], columns: Sequence[str] = COLUMNS) -> None:
    """Write a CSV table all at once: a temporary file beside ``path``, fsync, rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(columns)
            for row in rows:
                w.writerow([_cell(row[c]) for c in columns])
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a study CSV (a part or results.csv), typed as they were computed."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or tuple(header) != COLUMNS:
            raise CoopDynamicsError(f"{path}: not a study table of this version (columns differ)")
        return [{c: _parse(c, v) for c, v in zip(header, line)} for line in reader]


class StudyStore:
    """The ``--out`` folder of one study."""

    def __init__(self, out: Path | str) -> None:
        self.out = Path(out)
        self.parts = self.out / "parts"
        self.meta = self.out / "study.json"
        self.results = self.out / "results.csv"

    def open(self, spec: StudySpec, n_tasks: int, resume: bool) -> set[int]:
        """Prepare the folder; return the task ids already done (``resume``).

        Raises:
            CoopDynamicsError: the folder holds another study, or holds results and ``resume`` is
                false (nothing is overwritten silently).
        """
        meta = {"fingerprint": spec.fingerprint(), "tasks": n_tasks, "spec": asdict(spec)}
        existing = sorted(self.parts.glob("part-*.csv")) if self.parts.is_dir() else []
        if self.meta.is_file():
            old = json.loads(self.meta.read_text(encoding="utf-8"))
            if old.get("fingerprint") != meta["fingerprint"] and (existing or self.results.is_file()):
                raise CoopDynamicsError(f"{self.out} holds results of another study spec "
                                        f"(fingerprint {old.get('fingerprint')} != {meta['fingerprint']}); choose another --out")
        if (existing or self.results.is_file()) and not resume:
            raise CoopDynamicsError(f"{self.out} already holds results; pass --resume to continue it, or choose another --out")
        self.parts.mkdir(parents=True, exist_ok=True)
        tmp = self.meta.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(meta, indent=1, sort_keys=True, default=str), encoding="utf-8")
        os.replace(tmp, self.meta)
        for stale in self.parts.glob(".part-*.tmp"):  # a write interrupted before its rename
            stale.unlink()
        return {row["task_id"] for row in self.rows()} if resume else set()

    def write_part(self, rows: Sequence[dict[str, Any]]) -> Path:
        """One finished batch (rows of consecutive or scattered tasks), atomically."""
        ids = [r["task_id"] for r in rows]
        path = self.parts / f"part-{min(ids):07d}-{max(ids):07d}.csv"
        write_rows_atomic(path, rows)
        return path

    def rows(self) -> list[dict[str, Any]]:
        """Every row written so far (parts), sorted by task id (stable: methods keep their order)."""
        out: list[dict[str, Any]] = []
        for part in sorted(self.parts.glob("part-*.csv")):
            out.extend(read_rows(part))
        return sorted(out, key=lambda r: r["task_id"])

    def merge(self) -> list[dict[str, Any]]:
        """Write ``results.csv`` from the parts; return its rows."""
        rows = self.rows()
        write_rows_atomic(self.results, rows)
        return rows


def without_timing(rows: Iterable[dict[str, Any]]) -> list[tuple]:
    """Rows as comparable tuples without the timing columns (NaN made comparable)."""
    from coop_dynamics.load.study import TIMING_COLUMNS

    keep = [c for c in COLUMNS if c not in TIMING_COLUMNS]

    def norm(v: Any) -> Any:
        return "nan" if isinstance(v, float) and math.isnan(v) else v

    return [tuple(norm(r[c]) for c in keep) for r in rows]
