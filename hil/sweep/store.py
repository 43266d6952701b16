"""A sweep's results file: one row per point, written as points finish, read back to resume.

The columns: ``index`` (the point's place in the definition), ``point`` (its overrides: its
identity), ``plant`` (with ``--plants``: the plant's place in its file), one column per swept
key (the value text), ``failed`` (the reason, empty when the run completed), ``feasible`` and
``infeasible_reason`` (``hil.sweep.feasibility``: whether the scenario's statics leave the
point's true plant trackable, and why not), ``ticks`` (reached), the report's metrics
(:func:`metric_columns`), ``command`` (the ``hil simulate`` that re-runs the point) and
``sweep`` (the definition's id).

A CSV file (``-o NAME.csv``) gets whole rows appended, flushed and synced after each chunk of
points, so an interrupted sweep leaves a file any CSV reader reads; a Parquet file
(``-o NAME.parquet``, with pyarrow) is rewritten whole, to a temporary file renamed over it, at
most once a second and at the end. The file's rules are ``hil.outputs``'s: a new file is
created exclusively; an existing one is only ever resumed, and only when it is this sweep's.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hil.errors import RunError, UsageError
from hil.outputs import check_output_path, claim_output

__all__ = ["AXES", "STATS", "metric_columns", "columns", "flatten", "open_results",
           "ResultsFile", "FORMATS", "is_number"]

AXES = ("yaw", "pitch")
STATS = ("rmse_deg", "max_abs_err_deg", "iae_deg_s")
_EFFORT = ("saturation_fraction.tail", "saturation_fraction.main", "control_effort.tail_rms_v",
           "control_effort.main_rms_v", "control_effort.tail_total_variation_v",
           "control_effort.main_total_variation_v")
_INTS = ("index", "ticks", "plant")
_BOOLS = ("feasible",)
FORMATS = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}
"""Results formats by the ``-o`` suffix."""

_PARQUET_KEY = b"hil_sweep"


def _window_name(lo: float, hi: float) -> str:
    from hil.sweep.points import window_text

    return f"window[{window_text(lo, hi)}]"


def metric_columns(windows: Sequence[tuple[float, float]]) -> list[str]:
    """The metric columns: per axis RMSE, max |e| (deg) and IAE (deg s), overall and in each
    window (``window[15:30].pitch.rmse_deg``), the saturated fractions and the control effort
    (V): every number of the ``hil simulate --json`` report but its bookkeeping."""
    cols = [f"overall.{a}.{s}" for a in AXES for s in STATS]
    for lo, hi in windows:
        cols += [f"{_window_name(lo, hi)}.{a}.{s}" for a in AXES for s in STATS]
    return cols + list(_EFFORT)


def columns(keys: Sequence[str], windows: Sequence[tuple[float, float]],
            plants: bool = False) -> list[str]:
    """Every column of a results file, in order (``plant`` with a ``--plants`` file)."""
    return ["index", "point", *(["plant"] if plants else []), *keys, "failed", "feasible",
            "infeasible_reason", "ticks", *metric_columns(windows), "command", "sweep"]


def flatten(report: dict, windows: Sequence[tuple[float, float]]) -> dict[str, Any]:
    """The metric columns, ``failed`` and ``ticks`` of one point's result (a ``hil simulate
    --json`` report with ``failed`` and ``ticks``)."""
    out: dict[str, Any] = {"failed": report.get("failed") or None,
                           "ticks": int(report["ticks"])}
    for a in AXES:
        for s in STATS:
            out[f"overall.{a}.{s}"] = report["overall"][a][s]
    for (lo, hi), w in zip(windows, report["windows"]):
        for a in AXES:
            for s in STATS:
                out[f"{_window_name(lo, hi)}.{a}.{s}"] = w[a][s]
    for col in _EFFORT:
        group, name = col.split(".")
        out[col] = report[group][name]
    return out


class ResultsFile:
    """The rows of a results file: those it held (``rows`` after :func:`open_results`) and
    those :meth:`append` adds."""

    def __init__(self, path: Path, cols: list[str], sweep: str, numeric: set[str]):
        self.path = path
        self.columns = cols
        self.sweep = sweep
        self.numeric = numeric
        self.rows: list[dict] = []
        self.resumed = 0
        """Rows the file held when it was opened."""

    def append(self, rows: Sequence[dict]) -> None:  # pragma: no cover - overridden
        """Add finished points' rows (each a dict of every column)."""
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover - overridden
        """Write what is pending and release the file."""

    def _refuse_other(self, theirs: str) -> None:
        raise UsageError(
            f"-o {self.path} holds the results of another sweep (definition {theirs}; this "
            f"command's is {self.sweep}): its config, --set, points (--grid, --random, --vary, "
            "--n, --seed) or --window differ. Rerun the command that wrote it to finish that "
            "sweep, or give this one another -o (nothing was written)")

    def _check_rows(self, rows: list[dict]) -> None:
        for r in rows:
            if r["sweep"] != self.sweep:
                self._refuse_other(r["sweep"])
        self.rows = rows
        self.resumed = len(rows)


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


class _Csv(ResultsFile):
    def open(self) -> None:
        exists = check_output_path(self.path, "-o", True)
        if not exists:
            claim_output(self.path, "-o", False)
        self._f = open(self.path, "r+", encoding="utf-8", newline="")  # noqa: SIM115
        try:
            self._lock()
            if exists:
                self._read()
            else:
                self._write_lines([self.columns])
        except BaseException:
            self._f.close()
            raise

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        try:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise UsageError(f"-o {self.path}: another hil sweep is writing it") from None

    def _read(self) -> None:
        text = self._f.read()
        header = text.partition("\n")[0].rstrip("\r")
        try:
            names = next(csv.reader([header])) if header else []
        except csv.Error:
            names = []
        if names[:2] != ["index", "point"] or "sweep" not in names:
            raise UsageError(f"-o {self.path} exists and is not a hil sweep results file; "
                             "nothing was written (give another name)")
        if names != self.columns:
            raise UsageError(
                f"-o {self.path} holds the results of another sweep (its columns differ: "
                "another set of swept keys or of --window). Rerun the command that wrote it "
                "to finish that sweep, or give this one another -o (nothing was written)")
        keep = text.rfind("\n") + 1  # a row cut by a crash mid-write goes: the point reruns
        rows = []
        for raw in csv.DictReader(io.StringIO(text[:keep])):
            if None in raw or any(v is None for v in raw.values()):
                raise RunError(f"-o {self.path}: a row with {len(raw)} fields where "
                               f"{len(self.columns)} were written; repair or move the file")
            rows.append(self._typed(raw))
        self._check_rows(rows)
        if keep < len(text):
            self._f.truncate(len(text[:keep].encode("utf-8")))
        self._f.seek(0, os.SEEK_END)

    def _typed(self, raw: dict) -> dict:
        out: dict[str, Any] = {}
        for k, v in raw.items():
            if k in _INTS:
                out[k] = int(v)
            elif k in _BOOLS:
                out[k] = v == "true"
            elif k in self.numeric:
                out[k] = float(v) if v != "" else None
            elif k in ("failed", "infeasible_reason"):
                out[k] = v or None
            else:
                out[k] = v
        return out

    def _write_lines(self, lines: list[list[str]]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(lines)
        try:
            self._f.write(buf.getvalue())
            self._f.flush()
            os.fsync(self._f.fileno())
        except OSError as exc:
            raise RunError(f"-o {self.path}: cannot write: {exc.strerror}; the rows written "
                           "before are intact, rerun to resume") from None

    def append(self, rows: Sequence[dict]) -> None:
        if rows:
            self._write_lines([[_cell(r[c]) for c in self.columns] for r in rows])
            self.rows.extend(rows)

    def close(self) -> None:
        self._f.close()


class _Parquet(ResultsFile):
    WRITE_EVERY_S = 1.0

    def open(self) -> None:
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise UsageError(f"-o {self.path}: Parquet needs pyarrow (pip install "
                             "'trms-hil[parquet]'), or give a .csv name") from None
        self._pa, self._pq = pa, pq
        fields = []
        for c in self.columns:
            kind = (pa.int64() if c in _INTS else pa.bool_() if c in _BOOLS
                    else pa.float64() if c in self.numeric else pa.string())
            fields.append(pa.field(c, kind))
        meta = json.dumps({"sweep": self.sweep, "columns": self.columns}).encode()
        self._schema = pa.schema(fields, metadata={_PARQUET_KEY: meta})
        exists = check_output_path(self.path, "-o", True)
        # Replaced by renaming: the real file, not a link to it, is what gets replaced.
        self.path = Path(os.path.realpath(self.path))
        self._pending = False
        self._last = 0.0
        if not exists:
            claim_output(self.path, "-o", False)
            self._write()
            return
        try:
            table = pq.read_table(self.path)
        except (OSError, pa.ArrowException):
            raise UsageError(f"-o {self.path} exists and is not a hil sweep results file; "
                             "nothing was written (give another name)") from None
        meta = (table.schema.metadata or {}).get(_PARQUET_KEY)
        if meta is None:
            raise UsageError(f"-o {self.path} exists and is not a hil sweep results file; "
                             "nothing was written (give another name)")
        info = json.loads(meta)
        if info.get("columns") != self.columns:
            raise UsageError(
                f"-o {self.path} holds the results of another sweep (its columns differ: "
                "another set of swept keys or of --window). Rerun the command that wrote it "
                "to finish that sweep, or give this one another -o (nothing was written)")
        if info.get("sweep") != self.sweep:
            self._refuse_other(str(info.get("sweep")))
        self._check_rows(table.to_pylist())

    def _write(self) -> None:
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        table = self._pa.Table.from_pylist(self.rows, schema=self._schema)
        try:
            self._pq.write_table(table, tmp)
            os.replace(tmp, self.path)
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.unlink(tmp)  # ours, half written
            raise RunError(f"-o {self.path}: cannot write: {exc.strerror}; the file holds the "
                           "rows of its last complete write, rerun to resume") from None
        self._pending = False
        self._last = time.monotonic()

    def append(self, rows: Sequence[dict]) -> None:
        if rows:
            self.rows.extend(rows)
            self._pending = True
            if time.monotonic() - self._last >= self.WRITE_EVERY_S:
                self._write()

    def close(self) -> None:
        if self._pending:
            self._write()


def open_results(path: str | os.PathLike[str], keys: Sequence[str],
                 windows: Sequence[tuple[float, float]], sweep: str,
                 plants: bool = False) -> ResultsFile:
    """Create ``path`` for a new sweep, or open it to resume the same sweep.

    Parameters
    ----------
    path : str or PathLike
        ``-o``: ``.csv``, or ``.parquet`` / ``.pq`` (needs pyarrow).
    keys : sequence of str
        The swept keys (their columns).
    windows : sequence of (float, float)
        The report windows (s).
    sweep : str
        The definition's id (:func:`hil.sweep.points.sweep_id`).
    plants : bool
        A sweep of a ``--plants`` file: the ``plant`` column.

    Raises
    ------
    UsageError
        Another suffix, a path ``hil.outputs`` refuses, a file that is not a results file, or
        the results of another sweep (nothing is written then).
    """
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise UsageError(f"-o {path}: a results file is NAME.csv or NAME.parquet")
    cols = columns(keys, windows, plants)
    numeric = set(metric_columns(windows))
    store = (_Csv if fmt == "csv" else _Parquet)(path, cols, sweep, numeric)
    store.open()
    return store


def is_number(v: Any) -> bool:
    """Whether a metric cell holds a number (not ``None``, not NaN)."""
    return isinstance(v, int | float) and not (isinstance(v, float) and math.isnan(v))
