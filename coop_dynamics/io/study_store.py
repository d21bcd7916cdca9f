"""A study's results on disk: one CSV part per finished batch, written atomically, checked, merged into one table.

Layout of ``--out DIR``::

    DIR/study.json          the spec (parsed), its identity (code, kernel, config, URDFs, spec hashes),
                            the task count; at the end the summary (timings, workers)
    DIR/parts/part-<first>-<last>.csv   the rows of one batch, complete or absent
    DIR/parts/rejected/     parts that failed the resume check (set aside, their tasks computed again)
    DIR/results.csv         every row, sorted by task then method (written when the study ends)
    DIR/results.parquet     the same table with typed columns (``--format parquet|both``; pyarrow)

A part is written to a temporary file in the same folder and renamed into place
(``os.replace``), so a study killed at any moment leaves only whole parts behind. Its first
line, ``# coop-study part fingerprint=<study> rows=<n> sha256=<body hash>``, ties it to the study
and to its own content: ``--resume`` (:meth:`StudyStore.load_parts`) accepts a part only when its
fingerprint is this study's, its hash matches, every value parses, every task id is in range and
appears in no other part, and its rows are exactly the rows of those tasks; any other part is
moved to ``parts/rejected/``, named in one line, and its tasks are computed again. Floats are
written with ``repr`` (shortest round-trip form), so a table read back is bit-identical to the
rows that were computed. Files are created as the user's umask says (not 0600).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from coop_dynamics.errors import CoopDynamicsError
from coop_dynamics.load.study import COLUMNS, StudySpec, StudyTask

_INT_COLUMNS = ("task_id", "samples")
_BOOL_COLUMNS = ("feasible",)
_FLOAT_COLUMNS = (
    "dx",
    "dy",
    "dz",
    "rx",
    "ry",
    "rz",
    "duration_s",
    "dt_s",
    "target_kg",
    "capacity_kg",
    "limiting_time_s",
    "minimum_kg",
    "ik_time_s",
    "compute_time_s",
)
_PART_TAG = "# coop-study part"
#: formats of the merged table (``--format``)
FORMATS = ("csv", "parquet", "both")


def _umask() -> int:
    """The process's umask (read without changing it where /proc says it)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:  # pragma: no cover - not Linux
        pass
    mask = os.umask(0o022)  # pragma: no cover
    os.umask(mask)  # pragma: no cover
    return mask  # pragma: no cover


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
        if text not in ("true", "false"):
            raise ValueError(f"not true or false: {text!r}")
        return text == "true"
    if column in _FLOAT_COLUMNS:
        return float(text)
    return text


def write_atomic(path: Path, data: bytes) -> None:
    """Write a file all at once: a temporary file beside ``path`` (mode as the umask says), fsync, rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _csv_text(rows: Iterable[dict[str, Any]], columns: Sequence[str] = COLUMNS) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(row[c]) for c in columns])
    return buf.getvalue()


def write_rows_atomic(
    path: Path, rows: Iterable[dict[str, Any]], columns: Sequence[str] = COLUMNS, fingerprint: str | None = None
) -> None:
    """Write a CSV table all at once; with ``fingerprint``, as a part (its first line, module docstring)."""
    body = _csv_text(rows, columns)
    if fingerprint is not None:
        n = body.count("\n") - 1
        body = f"{_PART_TAG} fingerprint={fingerprint} rows={n} sha256={_body_hash(body)}\n" + body
    write_atomic(path, body.encode("utf-8"))


def _body_hash(body: str) -> str:
    return hashlib.sha256(body.encode("utf-8")).hexdigest()[:32]


def _table(path: Path, text: str) -> list[dict[str, Any]]:
    lines = list(csv.reader(io.StringIO(text)))
    if not lines or tuple(lines[0]) != COLUMNS:
        raise CoopDynamicsError(f"{path}: not a study table of this version (columns differ)")
    out = []
    for k, line in enumerate(lines[1:], start=2):
        if len(line) != len(COLUMNS):
            raise CoopDynamicsError(f"{path}: line {k} has {len(line)} values, not {len(COLUMNS)}")
        try:
            out.append({c: _parse(c, v) for c, v in zip(COLUMNS, line)})
        except ValueError as exc:
            raise CoopDynamicsError(f"{path}: line {k}: {exc}") from None
    return out


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a study CSV (a part or results.csv), typed as they were computed."""
    text = Path(path).read_text(encoding="utf-8")
    if text.startswith(_PART_TAG):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    return _table(Path(path), text)


def read_part(path: Path, fingerprint: str) -> list[dict[str, Any]]:
    """The rows of one part, checked against its own first line and the study's fingerprint.

    Raises:
        CoopDynamicsError: naming what is wrong (another study, edited or truncated, a bad value).
    """
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CoopDynamicsError(f"{path.name}: unreadable ({exc})") from None
    head, _, body = text.partition("\n")
    fields = dict(f.split("=", 1) for f in head[len(_PART_TAG) :].split() if "=" in f)
    if not head.startswith(_PART_TAG) or not {"fingerprint", "rows", "sha256"} <= set(fields):
        raise CoopDynamicsError(f"{path.name}: no part header (not written by this version)")
    if fields["fingerprint"] != fingerprint:
        raise CoopDynamicsError(
            f"{path.name}: from another study (fingerprint {fields['fingerprint']} != {fingerprint})"
        )
    if _body_hash(body) != fields["sha256"]:
        raise CoopDynamicsError(f"{path.name}: edited or truncated (its content does not match its hash)")
    rows = _table(path, body)
    if str(len(rows)) != fields["rows"]:
        raise CoopDynamicsError(f"{path.name}: {len(rows)} rows, its header says {fields['rows']}")
    return rows


def _check_rows(rows: list[dict[str, Any]], tasks: Sequence[StudyTask], spec: StudySpec) -> set[int]:
    """The task ids of a part's rows, after checking that they are exactly those tasks' rows."""
    by_task: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        by_task.setdefault(r["task_id"], []).append(r)
    fastest = spec.search.get("kind") == "fastest"
    for tid, rs in by_task.items():
        if not 0 <= tid < len(tasks):
            raise CoopDynamicsError(f"task id {tid} out of range (the study has {len(tasks)} tasks)")
        if [(r["method"], r["split"]) for r in rs] != [tuple(m) for m in spec.methods]:
            raise CoopDynamicsError(f"task {tid}: its rows are not one per method of the spec")
        t = tasks[tid]
        want = (spec.motion, *map(float, t.goal), spec.dt, t.payload, t.weights_label)
        for r in rs:
            got = (
                r["motion"],
                r["dx"],
                r["dy"],
                r["dz"],
                r["rx"],
                r["ry"],
                r["rz"],
                r["dt_s"],
                r["payload"],
                r["weights"],
            )
            if got != want or (not fastest and r["duration_s"] != t.duration):
                raise CoopDynamicsError(f"task {tid}: its inputs are not the spec's")
    return set(by_task)


class StudyStore:
    """The ``--out`` folder of one study."""

    def __init__(self, out: Path | str) -> None:
        self.out = Path(out)
        self.parts = self.out / "parts"
        self.meta = self.out / "study.json"
        self.results = self.out / "results.csv"
        self.parquet = self.out / "results.parquet"
        self.fingerprint = ""
        self.rejected: list[str] = []
        self.meta_data: dict[str, Any] = {}
        self.done: set[int] = set()  # task ids of the parts accepted so far
        self.deferred: list[Path] = []  # parts of tasks not known yet (a refined study's later rounds)

    def open(self, spec: StudySpec, n_tasks: int, resume: bool, identity: Mapping[str, str] | None = None) -> None:
        """Prepare the folder (nothing is overwritten silently).

        Raises:
            CoopDynamicsError: the folder holds another study (naming what changed: code, kernel,
                config, a URDF, the spec), or holds results and ``resume`` is false.
        """
        from coop_dynamics.load.study_identity import changed_parts, combined, study_identity

        ident = dict(identity or study_identity(spec))
        self.fingerprint = combined(ident)
        existing = sorted(self.parts.glob("part-*.csv")) if self.parts.is_dir() else []
        if (existing or self.results.is_file()) and not resume:
            raise CoopDynamicsError(
                f"{self.out} already holds results; pass --resume to continue it, or choose another --out"
            )
        if self.meta.is_file() and (existing or self.results.is_file()):
            try:
                old = json.loads(self.meta.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise CoopDynamicsError(f"{self.meta}: unreadable ({exc}); choose another --out") from None
            if old.get("fingerprint") != self.fingerprint:
                changed = changed_parts(old.get("identity") or {}, ident) or ["fingerprint"]
                raise CoopDynamicsError(
                    f"{self.out} holds results of another study: {', '.join(changed)} changed "
                    f"since; choose another --out"
                )
        self.parts.mkdir(parents=True, exist_ok=True)
        self.meta_data = {
            "fingerprint": self.fingerprint,
            "identity": ident,
            "code_version": ident["code"],
            "config_hash": ident.get("config"),
            "tasks": n_tasks,
            "spec": asdict(spec),
        }
        self._write_meta()
        for stale in self.parts.glob(".part-*.tmp"):  # a write interrupted before its rename
            stale.unlink()

    def _write_meta(self) -> None:
        write_atomic(self.meta, json.dumps(self.meta_data, indent=1, sort_keys=True, default=str).encode("utf-8"))

    def finish(self, summary: Mapping[str, Any]) -> None:
        """Add the run's summary (timings, workers, ...) to study.json."""
        self.meta_data["run"] = {k: v for k, v in summary.items() if k != "figures"}
        self.meta_data["tasks"] = summary.get("tasks", self.meta_data.get("tasks"))  # a refined study's grew
        self._write_meta()

    def load_parts(
        self,
        tasks: Sequence[StudyTask],
        spec: StudySpec,
        warn=None,
        *,
        paths: Sequence[Path] | None = None,
        defer: bool = False,
        on_rows: Callable[[list[dict[str, Any]]], None] | None = None,
    ) -> set[int]:
        """The task ids done (:meth:`open` first): every part checked, a bad one set aside and named.

        ``paths``: the parts to check (default: every part in the folder). With ``defer`` (a
        refined study, whose later rounds' tasks are not known yet), a part whose task ids all lie
        beyond ``tasks`` is kept in :attr:`deferred` for a later call instead of being rejected.
        ``on_rows`` gets the rows of each part accepted; ``warn`` one line per rejected part (also
        kept in :attr:`rejected`). Returns every id accepted so far (:attr:`done`, over the calls).
        """
        candidates = sorted(self.parts.glob("part-*.csv")) if paths is None else list(paths)
        self.deferred = []
        for part in candidates:
            try:
                rows = read_part(part, self.fingerprint)
                if defer and rows and min(r["task_id"] for r in rows) >= len(tasks):
                    self.deferred.append(part)
                    continue
                ids = _check_rows(rows, tasks, spec)
                dup = sorted(ids & self.done)
                if dup:
                    raise CoopDynamicsError(f"task {dup[0]} is also in an earlier part (duplicated)")
            except CoopDynamicsError as exc:
                reason = str(exc) if str(exc).startswith(part.name) else f"{part.name}: {exc}"
                self.rejected.append(reason)
                (self.parts / "rejected").mkdir(exist_ok=True)
                os.replace(part, self.parts / "rejected" / part.name)
                if warn is not None:
                    warn(f"part rejected, its tasks computed again: {reason}")
                continue
            self.done |= ids
            if on_rows is not None:
                on_rows(rows)
        return set(self.done)

    def write_part(self, rows: Sequence[dict[str, Any]]) -> Path:
        """One finished batch (rows of consecutive or scattered tasks), atomically, with its header."""
        ids = [r["task_id"] for r in rows]
        path = self.parts / f"part-{min(ids):07d}-{max(ids):07d}.csv"
        k = 1
        while path.exists():  # a retried task of an id range already written
            path = self.parts / f"part-{min(ids):07d}-{max(ids):07d}-{k}.csv"
            k += 1
        write_rows_atomic(path, rows, fingerprint=self.fingerprint)
        return path

    def rows(self) -> list[dict[str, Any]]:
        """Every row written so far (parts), sorted by task id (stable: methods keep their order)."""
        out: list[dict[str, Any]] = []
        for part in sorted(self.parts.glob("part-*.csv")):
            out.extend(read_rows(part))
        return sorted(out, key=lambda r: r["task_id"])

    def merge(self, fmt: str = "csv") -> list[dict[str, Any]]:
        """Write ``results.csv`` and/or ``results.parquet`` (``fmt``: :data:`FORMATS`) from the parts."""
        rows = self.rows()
        if fmt in ("csv", "both"):
            write_rows_atomic(self.results, rows)
        if fmt in ("parquet", "both"):
            write_parquet(self.parquet, rows)
        return rows


def write_parquet(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """The table as Parquet with typed columns (int64, bool, float64, string), atomically.

    Raises:
        CoopDynamicsError: pyarrow is not installed (the ``study`` extra has it).
    """
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise CoopDynamicsError(
            "--format parquet needs pyarrow: pip install 'coop_dynamics[study]' (pyarrow==26.0.1)"
        ) from None

    def kind(c: str):
        return (
            pa.int64()
            if c in _INT_COLUMNS
            else pa.bool_()
            if c in _BOOL_COLUMNS
            else pa.float64()
            if c in _FLOAT_COLUMNS
            else pa.string()
        )

    schema = pa.schema([(c, kind(c)) for c in COLUMNS])
    table = pa.table({c: pa.array([r[c] for r in rows], type=kind(c)) for c in COLUMNS}, schema=schema)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    write_atomic(path, sink.getvalue().to_pybytes())


def without_timing(rows: Iterable[dict[str, Any]]) -> list[tuple]:
    """Rows as comparable tuples without the timing columns (NaN made comparable)."""
    from coop_dynamics.load.study import TIMING_COLUMNS

    keep = [c for c in COLUMNS if c not in TIMING_COLUMNS]

    def norm(v: Any) -> Any:
        return "nan" if isinstance(v, float) and math.isnan(v) else v

    return [tuple(norm(r[c]) for c in keep) for r in rows]
