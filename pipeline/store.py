"""Results layout on disk (docs/model.md, "Outputs and metrics"), atomic writes, per-run records and the manifest.

``results/<study>/``::

    runs.parquet          one row per run of the current design, rebuilt from the batch files' records
    design.parquet        the full design matrix in design order (duplicates kept; SALib order)
    manifest.json         resolved study, file hashes, versions, git commit, seed, timings
    timeseries/batch-*.parquet    the runs' time series and records, many runs a file, one row
                          group a run (:mod:`pipeline.batches`): the source of truth for resume;
                          ``run_id`` column, units and precision in field metadata
    recordings/<run_id>.rrd       optional per-run Rerun recordings; study.rrd the overview
    records/, timeseries/<run_id>.parquet   per-run files of vdop-doe before batch files (listed,
                          archived, verified and cleaned; never resumed: their run ids differ)
    archive/{records,timeseries,recordings}/   runs no longer in the design (moved, never deleted;
                          moved back when they recur); archive/manifests/ earlier variants' manifests

Only files named ``<run_id>.<suffix>`` in the run folders are the tool's; it never touches others.
Removing runs is explicit: :func:`clean` (``vdop-doe clean``).

Every file is written to a dot-prefixed temporary name in its folder and moved into place with
``os.replace``, so a process killed at any moment leaves either the old file, the new file, or a
temporary that readers ignore (pyarrow datasets skip names starting with ``.``) and the next run
deletes.  A run counts as done only when its batch file is there and decodes; its record and
series arrive together in that one file, so nothing half-written is ever trusted.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import re
import uuid
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from model.names import FLAG_NAMES, METRIC_NAMES, OUTPUT_UNITS, STABILITY_FLAG_NAMES, STABILITY_METRIC_NAMES

from . import batches

__all__ = ["discard_unreadable", "PathError", "LockError", "OtherStudyError", "CorruptFileError", "read_table", "StudyLayout", "results_root", "study_layout", "atomic_write",
           "write_batch", "Stored", "read_index", "series_of", "read_series", "read_series_of", "iter_series", "stored_columns", "records_of", "load_timeseries", "prune_superseded",
           "verify", "Verified", "write_record", "read_record", "trusted_records", "runs_table",
           "write_table", "write_manifest", "read_manifest", "clean_temporaries", "archive_runs", "restore_runs",
           "archive_manifest", "foreign_files", "all_runs", "clean", "Cleaned", "format_size", "study_lock",
           "read_runs", "METRIC_COLUMNS", "OPTIONAL_METRIC_COLUMNS", "RESULTS_DIR", "WARNING_COLUMNS",
           "record_warnings", "with_warning_columns", "warning_counts"]

RESULTS_DIR = "results"
_SAFE_COMPONENT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")
_TMP_MARK = ".tmp-"

# per-run metrics (docs/model.md, "Outputs and metrics"), in table order; int and bool columns get nullable dtypes so that a
# failed run's missing value stays missing (never 0 or False)
METRIC_COLUMNS = METRIC_NAMES
# after those, in this order, where some run has them: the stability metrics of steady runs
OPTIONAL_METRIC_COLUMNS = STABILITY_METRIC_NAMES
_BOOL_METRICS = FLAG_NAMES + STABILITY_FLAG_NAMES
_INT_METRICS = ("solver_steps", "solver_nfev")
# between status and message (not after it, where the analysis looks for metrics): how many
# warnings a run has and their codes (model.simulate.WARNINGS), comma-separated, "" when none
WARNING_COLUMNS = ("n_warnings", "warnings")


class PathError(ValueError):
    """An output path would leave the results folder, or is not a folder."""


class LockError(RuntimeError):
    """Another invocation is writing the same study folder."""


class CorruptFileError(RuntimeError):
    """A stored file cannot be read back (truncated, overwritten): an environment problem."""

    def __init__(self, path: Path, detail: str):
        self.path = path
        super().__init__(f"{path}: corrupt or unreadable ({detail.splitlines()[0][:200] if detail else 'no detail'}); "
                         "vdop-doe verify <study folder> checks every file, and the next run redoes broken runs")


class OtherStudyError(LockError):
    """The study folder holds the results of another study file (same ``name``)."""


# ------------------------------------------------------------------------------- layout


def results_root(out: str | Path | None = None, cwd: str | Path | None = None) -> Path:
    """The results root: ``results/`` under ``cwd`` or ``--out``.

    A relative ``--out`` must stay inside ``cwd`` after resolving ``..`` and links; an absolute
    one is an explicit choice and is used as given.  An existing non-folder is refused.
    """
    base = Path(cwd or os.getcwd()).resolve()
    if out is None:
        root = base / RESULTS_DIR
    else:
        given = Path(out).expanduser()
        root = given.resolve() if given.is_absolute() else (base / given).resolve()
        if not given.is_absolute() and not root.is_relative_to(base):
            raise PathError(f"--out: {str(out)!r} resolves to {root}, outside the current folder {base}; "
                            "allowed: a folder inside it, or an absolute path")
    if root.exists() and not root.is_dir():
        raise PathError(f"--out: {root} exists and is not a folder")
    return root


@dataclass(frozen=True)
class StudyLayout:
    """Paths of one study's results folder."""

    root: Path

    @property
    def name(self) -> str:
        return self.root.name

    runs_parquet = property(lambda self: self.root / "runs.parquet")
    design_parquet = property(lambda self: self.root / "design.parquet")
    manifest = property(lambda self: self.root / "manifest.json")
    records_dir = property(lambda self: self.root / "records")
    timeseries_dir = property(lambda self: self.root / "timeseries")
    recordings_dir = property(lambda self: self.root / "recordings")
    study_rrd = property(lambda self: self.root / "study.rrd")
    study_rrd_key = property(lambda self: self.root / ".study.rrd.key")   # what study.rrd was made of
    lock_file = property(lambda self: self.root / ".lock")
    # runs no longer in the design: the same sub-folders under archive/ (see archive_runs)
    archive = property(lambda self: StudyLayout(self.root / "archive"))

    def record_path(self, run_id: str) -> Path:
        return self.records_dir / f"{run_id}.json"

    def timeseries_path(self, run_id: str) -> Path:
        return self.timeseries_dir / f"{run_id}.parquet"

    def run_rrd_path(self, run_id: str) -> Path:
        return self.recordings_dir / f"{run_id}.rrd"

    def batch_path(self, name: str) -> Path:
        return self.timeseries_dir / name

    def make_dirs(self) -> None:
        self.timeseries_dir.mkdir(parents=True, exist_ok=True)


def study_layout(root: Path, name: str) -> StudyLayout:
    """``root/name`` after checking that ``name`` is one safe component and stays inside root."""
    if not _SAFE_COMPONENT.match(name):
        raise PathError(f"study name {name!r}: allowed: one folder name of letters, digits, '_', '-', '.' "
                        "starting with a letter or digit")
    folder = (root / name).resolve()
    if not folder.is_relative_to(root.resolve()) or folder == root.resolve():
        raise PathError(f"study name {name!r}: results folder {folder} is outside {root}")
    return StudyLayout(folder)


def layout_of(folder: str | Path) -> StudyLayout:
    """Layout of an existing study folder given on the command line (``show``, ``view``)."""
    folder = Path(folder).resolve()
    if not (folder / "runs.parquet").is_file():
        raise PathError(f"{folder}: no runs.parquet; allowed: a study results folder such as results/springs")
    return StudyLayout(folder)


# -------------------------------------------------------------------------- atomic writes


def atomic_write(path: Path, write: Callable[[Path], None], *, fsync: bool = False) -> Path:
    """Call ``write(tmp)`` on a dot-prefixed temporary beside ``path``, then os.replace.

    The rename makes the file appear whole or not at all to a process killed at any moment
    (Ctrl-C, kill -9).  Per-run files skip ``fsync`` (it costs more than the run itself): after an
    OS crash a torn file fails the record/time-series validation in :func:`trusted_records` and
    the run is simply redone.  The manifest and runs.parquet are fsynced.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}{_TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        write(tmp)
        if fsync:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _write_text(path: Path, text: str, *, fsync: bool = False) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"), fsync=fsync)


def write_batch(layout: StudyLayout, name: str, data: bytes | memoryview) -> Path:
    """Store one batch file (:func:`pipeline.batches.encode_batch`) atomically: its runs are done."""
    return atomic_write(layout.batch_path(name), lambda tmp: tmp.write_bytes(data))


def _write_bytes(path: Path, data: bytes) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


@dataclass(frozen=True)
class Stored:
    """Where a stored run is: its batch file, row group (None: no series) and record."""

    path: Path
    row_group: int | None
    record: dict[str, Any]
    written_ns: int


def _batch_files(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if batches.is_batch_name(p.name) and p.is_file())


# what reading a batch file's footer raises when the file is torn or not ours
_UNREADABLE = (OSError, pa.ArrowException, ValueError, KeyError, TypeError)
_FOOTERS: dict[Path, tuple[tuple[int, int, int], Any]] = {}


def _footer(path: Path):
    """:func:`pipeline.batches.read_batch_records` of a batch file, remembered while the file is
    unchanged (a batch file is only ever replaced whole, by a rename: a new inode and mtime), so
    the several passes of one invocation over a 20 000-run study parse each footer once."""
    st = path.stat()
    key = (st.st_ino, st.st_mtime_ns, st.st_size)
    hit = _FOOTERS.get(path)
    if hit is not None and hit[0] == key:
        return hit[1]
    decoded = batches.read_batch_records(path)
    if len(_FOOTERS) > 4096:
        _FOOTERS.clear()
    _FOOTERS[path] = (key, decoded)
    return decoded


def _set_aside(path: Path) -> None:
    """A batch file whose footer does not decode (torn by an OS crash, overwritten) holds no run
    that can be trusted: removed, so that readers of the folder do not trip on it; its runs are
    redone."""
    with contextlib.suppress(OSError):
        path.unlink()


def _decoded_batches(folder: Path, *, set_aside: bool = False) -> Iterator[tuple[Path, int, list[dict[str, Any]]]]:
    """(path, written_ns, records) of each readable batch file of a folder, in name order; an
    unreadable one is skipped, and with ``set_aside`` (under the study lock) removed."""
    for path in _batch_files(folder):
        try:
            decoded = _footer(path)
        except _UNREADABLE:
            if set_aside:
                _set_aside(path)
            continue
        if decoded is not None:
            yield path, decoded[0], decoded[1]


def read_index(layout: StudyLayout, *, set_aside: bool = False) -> dict[str, Stored]:
    """Every run stored in the study's batch files (archive not included): run id -> :class:`Stored`.

    A run stored twice (rerun with ``--rerun-all``, and the process killed before the older copy
    was pruned) is the newest copy (:func:`pipeline.batches.newest`).  An unreadable batch file
    is skipped, and with ``set_aside`` (under the study lock) removed (:func:`_set_aside`)."""
    copies = batches.newest(_decoded_batches(layout.timeseries_dir, set_aside=set_aside))
    return {run_id: Stored(path, record.get("row_group"), record, written)
            for run_id, (path, written, record) in copies.items()}


def prune_superseded(layout: StudyLayout) -> int:
    """Take the older copy of every run stored twice out of its batch file (call under the
    lock): every copy but the one :func:`read_index` trusts.  Returns the copies removed."""
    decoded = list(_decoded_batches(layout.timeseries_dir))
    trusted = batches.newest(decoded)
    n = 0
    for path, _, records in decoded:
        stale = {r["run_id"] for r in records if trusted[r["run_id"]][0] != path}
        if stale:
            n += batches.rewrite_without(path, stale, _write_bytes)
    return n


def records_of(index: Mapping[str, Stored]) -> dict[str, dict[str, Any]]:
    """Run id -> its record with ``series_file`` (the batch file's name) added, as trusted records carry it."""
    return {run_id: {**st.record, "series_file": st.path.name} for run_id, st in index.items()}


def series_of(layout: StudyLayout, record: Mapping[str, Any]) -> tuple[Path, int] | None:
    """(batch file, row group) of a trusted record's series, None for a run without one."""
    if record.get("row_group") is None or not record.get("series_file"):
        return None
    return layout.timeseries_dir / record["series_file"], int(record["row_group"])


def read_series(layout: StudyLayout, record: Mapping[str, Any], columns: list[str] | None = None) -> pd.DataFrame:
    """One run's time series (per-unit columns computed, float64), from a trusted record."""
    where = series_of(layout, record)
    if where is None:
        raise FileNotFoundError(f"run {record.get('run_id')} has no stored time series")
    try:
        return batches.read_run(where[0], where[1], record.get("per_unit"), columns)
    except (pa.ArrowException, ValueError) as err:
        raise CorruptFileError(where[0], str(err)) from None


def read_series_of(layout: StudyLayout, run_id: str, columns: list[str] | None = None) -> pd.DataFrame:
    """:func:`read_series` of a run given by its id; FileNotFoundError when it is not stored or
    has no series."""
    record = trusted_records(layout, [run_id]).get(run_id)
    if record is None:
        raise FileNotFoundError(f"run {run_id}: no stored run in {layout.root}")
    return read_series(layout, record, columns)


def discard_unreadable(layout: StudyLayout, record: Mapping[str, Any]) -> list[tuple[str, str]]:
    """After a run's series failed to read: take every unreadable run out of its batch file
    (:func:`pipeline.batches.salvage`; call under the lock) so the next run redoes them."""
    where = series_of(layout, record)
    return batches.salvage(where[0], _write_bytes)[1] if where is not None and where[0].exists() else []


def stored_columns(layout: StudyLayout, run_id: str, index: Mapping[str, Stored] | None = None) -> list[str]:
    """The signals a run's stored series gives (stored ones and the per-unit ones they make);
    ``index``: :func:`read_index` of the study when the caller has it (else it is read)."""
    stored = (read_index(layout) if index is None else index).get(run_id)
    if stored is None or stored.row_group is None:
        raise FileNotFoundError(f"run {run_id} has no stored time series in {layout.root}")
    names = set(pq.read_schema(stored.path).names)
    bases = stored.record.get("per_unit") or {}
    return [c for c in OUTPUT_UNITS if c in names or (c in batches.PER_UNIT and batches.PER_UNIT[c][0] in names
                                                       and batches.PER_UNIT[c][1] in bases)]


def iter_series(layout: StudyLayout, run_ids: Iterable[str], columns: list[str],
                records: Mapping[str, Mapping[str, Any]] | None = None,
                unreadable: list[str] | None = None,
                pick: Callable[[int], np.ndarray] | None = None) -> Iterator[tuple[str, dict[str, np.ndarray] | None]]:
    """(run id, {column: float64 array}) of each run in turn, None for a run without a stored
    series; each batch file is read once for the runs it holds (``records``: trusted records,
    read from the store when not given).  A series that does not read back raises
    :class:`CorruptFileError`, or with ``unreadable`` (a list) is None and its run id appended.
    ``pick(n)``: the rows to keep of a run of n rows (:meth:`pipeline.batches.FileCache.arrays`)."""
    if records is None:
        records = records_of(read_index(layout))
    cache = batches.FileCache()
    for run_id in run_ids:
        record = records.get(run_id)
        where = series_of(layout, record) if record else None
        if where is None:
            yield run_id, None
            continue
        try:
            arrays = cache.arrays(where[0], where[1], record.get("per_unit"), columns, pick)
        except (pa.ArrowException, ValueError, OSError) as err:
            if unreadable is None:
                raise CorruptFileError(where[0], str(err)) from None
            unreadable.append(run_id)
            arrays = None
        yield run_id, arrays


def load_timeseries(folder: str | Path, run_ids: Iterable[str] | None = None,
                    columns: list[str] | None = None) -> pd.DataFrame:
    """The time series of a study's runs as one long table, per-unit columns included.

    Parameters
    ----------
    folder : str or Path
        A study's results folder (``results/<name>``).
    run_ids : iterable of str, optional
        Those runs, in that order (default: every run of runs.parquet with a stored series, in
        its order).
    columns : list of str, optional
        Those signals, stored or per-unit (default: every column of
        :data:`model.system.OUTPUT_UNITS`).

    Returns
    -------
    pandas.DataFrame
        Long format: ``run_id`` first, then one float64 column per signal, SI (``time_s`` [s],
        ``gallery_pressure_pa`` [Pa], ...) or per unit (``*_pu``: over the run's pump's bases);
        units and definitions in docs/outputs.md.  Stored signals are float32 rounded to
        :data:`pipeline.batches.SIGNIFICANT_BITS` significant bits (a relative error <= 2^-17),
        returned as float64; ``time_s`` and ``engine_speed_rpm`` are exact.

    Raises
    ------
    KeyError
        A run given in ``run_ids`` has no stored time series.
    """
    layout = StudyLayout(Path(folder).resolve())
    index = read_index(layout)
    records = records_of(index)
    if run_ids is None:
        order = list(read_table(layout.runs_parquet, columns=["run_id"])["run_id"]) \
            if layout.runs_parquet.is_file() else sorted(index)
        order = [r for r in order if series_of(layout, records.get(r) or {}) is not None]
    else:
        order = list(run_ids)
    wanted = list(columns) if columns is not None else list(OUTPUT_UNITS)
    ids, lengths, parts = [], [], {c: [] for c in wanted}
    for run_id, arrays in iter_series(layout, order, wanted, records):
        if arrays is None:
            raise KeyError(f"run {run_id}: no stored time series in {layout.root}")
        ids.append(run_id)
        lengths.append(len(next(iter(arrays.values()))) if arrays else 0)
        for c in wanted:
            if c in arrays:
                parts[c].append(arrays[c])
    data: dict[str, Any] = {"run_id": pd.array(np.repeat(np.asarray(ids, dtype=object), lengths), dtype="string")}
    for c in wanted:
        if len(parts[c]) == len(ids):     # a column some run lacks (an older layout) is left out
            data[c] = np.concatenate(parts[c]) if parts[c] else np.empty(0)
    return pd.DataFrame(data)


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None    # NaN -> null, read back as NaN
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} in a record")


def write_record(path: Path, record: Mapping[str, Any]) -> Path:
    """The per-run record (JSON); written last, it marks the run as done."""
    return _write_text(path, json.dumps(_jsonable(record), indent=1, allow_nan=False) + "\n")


def read_record(path: Path) -> dict[str, Any] | None:
    """A record, or None when missing or unreadable (then the run is simply run again)."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def trusted_records(layout: StudyLayout, run_ids: Iterable[str], *, set_aside: bool = False) -> dict[str, dict[str, Any]]:
    """Records of ``run_ids`` stored in batch files that decode, with ``series_file`` (the
    batch's name) added; with ``set_aside`` (under the study lock) an unreadable batch file is
    removed (:func:`read_index`)."""
    records = records_of(read_index(layout, set_aside=set_aside))
    return {run_id: records[run_id] for run_id in run_ids if run_id in records}


@dataclass
class Verified:
    """What :func:`verify` found: runs checked, broken runs (id, reason; taken out of the store so
    the next run redoes them) and broken study files (path, reason; rebuilt by the next run)."""

    checked: int = 0
    broken: list[tuple[str, str]] = field(default_factory=list)
    files: list[tuple[Path, str]] = field(default_factory=list)


def verify(layout: StudyLayout, *, repair: bool = True) -> Verified:
    """Check every stored file of a study, the archive included (call under the study lock;
    ``repair`` False: only check and report, writing nothing -- a folder that cannot be written,
    no lock needed).

    A run whose row group does not read back (a page's checksum, a page that does not decode)
    is taken out of its batch file, which keeps its sound runs, and reported broken: it is
    worthless, and without it the next ``run`` redoes it; a batch file whose footer is gone is
    removed (its runs are unknown, and redone).  Per-run files of earlier versions: a record
    that is unreadable or whose series does not decode loses both.  A corrupt runs.parquet,
    design.parquet or manifest is reported (the next run rewrites them).
    """
    out = Verified()
    for base in (layout, layout.archive):
        for path in _batch_files(base.timeseries_dir):
            runs, broken = batches.salvage(path, _write_bytes, repair=repair)   # not ours (no records): (0, [])
            out.checked += runs
            out.broken += broken
        for sub, path in list(_run_files(base)):
            if sub != "records":
                continue
            out.checked += 1
            record = read_record(path)
            series = base.timeseries_path(path.stem)
            reason = None
            if record is None or record.get("run_id") != path.stem:
                reason = "its record is unreadable"
            elif record.get("status") == "ok":
                try:
                    pq.read_table(series, page_checksum_verification=True)
                except (OSError, pa.ArrowException) as err:
                    reason = f"its time series does not decode ({batches._first_line(err)})"
            if reason:
                out.broken.append((path.stem, reason))
                for p in (path, series, base.run_rrd_path(path.stem)) if repair else ():
                    p.unlink(missing_ok=True)
    for table in (layout.runs_parquet, layout.design_parquet):
        if table.is_file():
            try:
                pq.read_table(table, page_checksum_verification=True)
            except (OSError, pa.ArrowException) as err:
                out.files.append((table, f"does not decode ({str(err).splitlines()[0][:120]})"))
    if layout.manifest.is_file() and read_manifest(layout) is None:
        out.files.append((layout.manifest, "is not readable JSON"))
    return out


# ------------------------------------------------------------------------------ run table


def runs_table(run_cases, records: Mapping[str, Mapping[str, Any]], base_values: Mapping[str, float]) -> pd.DataFrame:
    """One row per run with a record, in design order: ids, labels, factor values, status, metrics.

    ``run_cases`` are the study's resolved cases; factor columns are the union of their keys
    (a case that does not set a key runs at the base value).
    """
    keys = list(dict.fromkeys(k for rc in run_cases for k in rc.case.values))
    has_tags = any(rc.case.tags for rc in run_cases)
    present = {m for r in records.values() for m in (r.get("metrics") or {})}
    optional = [m for m in OPTIONAL_METRIC_COLUMNS if m in present]
    extra_metrics = sorted(present - set(METRIC_COLUMNS) - set(optional))
    metric_names = list(METRIC_COLUMNS) + optional + extra_metrics
    rows = []
    for rc in run_cases:
        record = records.get(rc.run_id)
        if record is None:
            continue
        row: dict[str, Any] = {"run_id": rc.run_id, "case_index": rc.case.index, "label": rc.case.label}
        if has_tags:
            row["varied"] = rc.case.tags.get("varied")
            row["level_scale"] = rc.case.tags.get("level_scale")      # multiplier of the base (scale factors)
            row["level_value"] = rc.case.tags.get("level_value")      # absolute value of the varied factor
        for k in keys:
            row[k] = rc.case.values.get(k, base_values.get(k, math.nan))
        row["status"] = record["status"]
        codes = record_warnings(record)
        row["n_warnings"], row["warnings"] = len(codes), ",".join(codes)
        row["message"] = record.get("message", "")
        metrics = record.get("metrics") or {}
        for m in metric_names:
            row[m] = metrics.get(m)
        rows.append(row)
    columns = ["run_id", "case_index", "label"] + (["varied", "level_scale", "level_value"] if has_tags else []) + keys + \
        ["status", *WARNING_COLUMNS, "message"] + metric_names
    table = pd.DataFrame(rows, columns=columns)
    return _typed(table, keys, metric_names, has_tags)


def record_warnings(record: Mapping[str, Any]) -> list[str]:
    """A run's warning codes: its record's ``warnings``; a record written before they were kept
    gets those its message and metrics show (the speed note, a Bernoulli ratio above 1)."""
    if "warnings" in record:
        return [str(c) for c in record.get("warnings") or ()]
    codes = []
    if "above geometry.max_speed_rpm" in str(record.get("message", "")):
        codes.append("speed_above_max")
    ratio = (record.get("metrics") or {}).get("max_window_bernoulli_ratio")
    if isinstance(ratio, (int, float)) and math.isfinite(ratio) and ratio > 1.0 + 1e-9:
        codes.append("window_law_bound")
    return codes


def warning_counts(table: pd.DataFrame) -> dict[str, int]:
    """code -> number of runs of ``table`` with it (its ``warnings`` column), most frequent first."""
    counts: dict[str, int] = {}
    for codes in with_warning_columns(table)["warnings"].dropna():
        for code in filter(None, str(codes).split(",")):
            counts[code] = counts.get(code, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def with_warning_columns(table: pd.DataFrame) -> pd.DataFrame:
    """A run table with ``n_warnings`` and ``warnings`` (0 and "" for a runs.parquet written
    before them), placed before ``message``; the table itself when it has them."""
    if all(c in table.columns for c in WARNING_COLUMNS):
        return table
    out = table.copy()
    at = list(out.columns).index("message") if "message" in out.columns else len(out.columns)
    for offset, (col, value, dtype) in enumerate((("n_warnings", 0, "int64"), ("warnings", "", "string"))):
        if col not in out.columns:
            out.insert(at + offset, col, pd.Series([value] * len(out), index=out.index, dtype=dtype))
    return out


def _typed(table: pd.DataFrame, keys: list[str], metric_names: list[str], has_tags: bool) -> pd.DataFrame:
    out = table.copy()
    for col in ["run_id", "label", "status", "warnings", "message"] + (["varied"] if has_tags else []):
        out[col] = out[col].astype("string")
    out["case_index"] = out["case_index"].astype("int64")
    out["n_warnings"] = out["n_warnings"].astype("int64")
    for col in keys + (["level_scale", "level_value"] if has_tags else []):
        out[col] = out[col].astype("float64")
    for col in metric_names:
        if col in _BOOL_METRICS:
            out[col] = out[col].astype("boolean")
        elif col in _INT_METRICS:
            out[col] = pd.array([None if v is None or (isinstance(v, float) and math.isnan(v)) else int(v)
                                 for v in out[col]], dtype="Int64")
        else:
            out[col] = pd.to_numeric(out[col]).astype("float64")   # None (NaN stored as null) -> NaN
    return out.reset_index(drop=True)


def write_table(path: Path, table: pd.DataFrame) -> Path:
    """runs.parquet, design.parquet: with Parquet page checksums (CRC-32), checked by :func:`verify`."""
    return atomic_write(path, lambda tmp: table.to_parquet(tmp, index=False, write_page_checksum=True), fsync=True)


def read_table(path: Path, columns: list[str] | None = None) -> pd.DataFrame:
    """A stored Parquet file (runs.parquet, design.parquet, a time series); a file that exists but
    cannot be decoded raises :class:`CorruptFileError`, a missing one FileNotFoundError."""
    try:
        return pd.read_parquet(path, columns=columns)
    except (pa.ArrowException, ValueError, OSError) as err:
        if isinstance(err, OSError) and (err.errno is not None or not Path(path).exists()):
            raise                         # a real OS error (missing, permission): not the file's fault
        raise CorruptFileError(Path(path), str(err)) from None    # pyarrow's decoding errors carry no errno


def read_runs(folder: str | Path) -> pd.DataFrame:
    return read_table(layout_of(folder).runs_parquet)


# -------------------------------------------------------------------------------- manifest


def write_manifest(layout: StudyLayout, manifest: Mapping[str, Any]) -> Path:
    return _write_text(layout.manifest, json.dumps(_jsonable(manifest), indent=2, allow_nan=False) + "\n",
                       fsync=True)


def read_manifest(layout: StudyLayout) -> dict[str, Any] | None:
    return read_record(layout.manifest)


# ---------------------------------------------------------------------------- housekeeping


def clean_temporaries(layout: StudyLayout) -> int:
    """Delete temporaries left by a killed process (call while holding the study lock)."""
    n = 0
    for folder in (layout.root, layout.records_dir, layout.timeseries_dir, layout.recordings_dir,
                   layout.archive.timeseries_dir):
        if folder.is_dir():
            for tmp in folder.glob(f".*{_TMP_MARK}*"):
                tmp.unlink(missing_ok=True)
                n += 1
    return n


_RUN_ID = re.compile(r"^[0-9a-f]{16}$")


def _run_files(layout: StudyLayout) -> Iterator[tuple[str, Path]]:
    """(sub-folder name, path) of every per-run file this tool writes: ``<16 hex digits>.<suffix>``
    in records/, timeseries/ and recordings/.  Anything else there is not ours and never touched."""
    for sub, suffix in _RUN_SUBFOLDERS:
        folder = layout.root / sub
        if folder.is_dir():
            for path in folder.iterdir():
                if path.suffix == suffix and _RUN_ID.match(path.stem) and path.is_file():
                    yield sub, path


_RUN_SUBFOLDERS = (("records", ".json"), ("timeseries", ".parquet"), ("recordings", ".rrd"))


def foreign_files(layout: StudyLayout) -> list[Path]:
    """Files in records/, timeseries/, recordings/ and archive/ that this tool did not write
    (temporaries excluded); left alone, but ``pd.read_parquet(timeseries/)`` reads them too."""
    ours = {p for base in (layout, layout.archive) for _, p in _run_files(base)} | \
        {p for base in (layout, layout.archive) for p in _batch_files(base.timeseries_dir)}
    out = []
    for base in (layout, layout.archive):
        for sub, _ in _RUN_SUBFOLDERS:
            folder = base.root / sub
            if folder.is_dir():
                out += [p for p in sorted(folder.iterdir())
                        if p not in ours and not (p.name.startswith(".") and _TMP_MARK in p.name)]
    return out


def _move_file(path: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    os.replace(path, target)


def archive_runs(layout: StudyLayout, current: set[str]) -> int:
    """Move the files of runs not in ``current`` to ``archive/`` (same sub-folders; a batch file
    with runs of both kinds is split, :func:`pipeline.batches.split_batch`); nothing is deleted,
    so going back to an earlier variant of the study costs nothing.  Per-run records and time
    series of vdop-doe before batch files are all archived (they are listed and kept, never
    resumed: their runs are done again); a run's own recording (``recordings/<run_id>.rrd``,
    still written) goes with its run, and stays while the run is in the design.  Returns the
    runs moved, each counted once however many files (a batch row group, a recording, a second
    copy left by a kill) it had."""
    moved: set[str] = set()
    for sub, path in list(_run_files(layout)):
        if sub == "recordings" and path.stem in current:
            continue
        _move_file(path, layout.archive.root / sub / path.name)
        moved.add(path.stem)
    for path, ids in _batch_runs(layout).items():
        leaving = {r for r in ids if r not in current}
        if leaving and batches.split_batch(path, leaving, layout.archive.timeseries_dir, _write_bytes):
            moved |= leaving
    return len(moved)


def restore_runs(layout: StudyLayout, current: set[str]) -> int:
    """Move archived runs in ``current`` back (a variant that recurs), with their recordings; a
    run the study holds already keeps the study's copy.  Returns the runs restored, each once."""
    restored: set[str] = set()
    have = set(read_index(layout))
    for path, ids in _batch_runs(layout.archive).items():
        coming = {r for r in ids if r in current and r not in have}
        if coming and batches.split_batch(path, coming, layout.timeseries_dir, _write_bytes):
            have |= coming
            restored |= coming
    for sub, path in list(_run_files(layout.archive)):
        target = layout.root / sub / path.name
        if sub == "recordings" and path.stem in have and not target.exists():
            _move_file(path, target)
    return len(restored)


def _batch_runs(layout: StudyLayout) -> dict[Path, list[str]]:
    """The run ids of each readable batch file of a folder."""
    return {path: [r["run_id"] for r in records] for path, _, records in _decoded_batches(layout.timeseries_dir)}


def archive_manifest(layout: StudyLayout, manifest: Mapping[str, Any]) -> Path:
    """Keep an earlier invocation's manifest (another variant of the study) under archive/manifests/."""
    text = json.dumps(_jsonable(manifest), indent=2, allow_nan=False) + "\n"
    stamp = re.sub(r"[^0-9A-Za-z]", "", str(manifest.get("finished_at") or manifest.get("started_at") or "unknown"))
    digest = hashlib.sha256(text.encode()).hexdigest()[:8]
    return _write_text(layout.archive.root / "manifests" / f"manifest-{stamp}-{digest}.json", text)


def all_runs(layout: StudyLayout, current: Iterable[str] | None = None) -> pd.DataFrame:
    """Every stored run, in the design and archived: one row per record (``vdop-doe show --all-runs``).

    Columns: run_id, in_design, label, status, message, the factor values each record holds,
    then its metrics.  ``current`` defaults to the run ids of runs.parquet.
    """
    if current is None:
        current = set(read_table(layout.runs_parquet, columns=["run_id"])["run_id"]) \
            if layout.runs_parquet.is_file() else set()
    current = set(current)
    rows = []
    for base in (layout, layout.archive):
        legacy = []
        for sub, path in _run_files(base):
            if sub != "records":
                continue
            record = read_record(path)
            if record is not None and record.get("run_id") == path.stem:
                legacy.append(record)
        for record in [*legacy, *(st.record for st in read_index(base).values())]:
            codes = record_warnings(record)
            rows.append({"run_id": record["run_id"], "in_design": record["run_id"] in current and base is layout,
                         "label": record.get("label"), "status": record.get("status"),
                         "n_warnings": len(codes), "warnings": ",".join(codes),
                         "message": record.get("message", ""), **(record.get("values") or {}),
                         **{m: v for m, v in (record.get("metrics") or {}).items()}})
    first = ["run_id", "in_design", "label", "status", *WARNING_COLUMNS, "message"]
    table = pd.DataFrame(rows, columns=first + list(dict.fromkeys(k for r in rows for k in r if k not in first)))
    table["n_warnings"] = table["n_warnings"].astype("int64")
    return table.sort_values(["in_design", "run_id"], ascending=[False, True], kind="stable").reset_index(drop=True)


@dataclass
class Cleaned:
    """What :func:`clean` removed."""

    runs: int = 0
    files: int = 0
    bytes: int = 0
    kept_foreign: int = 0


def format_size(n: int) -> str:
    """``n`` bytes as a readable size: kB below 100 kB, MB above."""
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.1f} kB"


def clean(layout: StudyLayout, keep_current: bool = False) -> Cleaned:
    """Delete what this tool wrote in a study folder: the archived runs, and unless
    ``keep_current`` the current runs and the study's tables, manifest and recordings too.
    Files it did not write are left alone (counted in ``kept_foreign``).  Call under the lock."""
    out = Cleaned(kept_foreign=len(foreign_files(layout)))
    bases = (layout.archive,) if keep_current else (layout.archive, layout)
    runs = set()
    doomed = [p for base in bases for _, p in _run_files(base)]
    runs |= {p.stem for p in doomed if p.parent.name == "records"}
    for base in bases:
        for path, ids in _batch_runs(base).items():
            doomed.append(path)
            runs |= set(ids)
    manifests = layout.archive.root / "manifests"
    if manifests.is_dir():
        doomed += [p for p in manifests.iterdir() if re.match(r"^manifest-[0-9A-Za-z]+-[0-9a-f]{8}\.json$", p.name)]
    if not keep_current:
        doomed += [p for p in (layout.runs_parquet, layout.design_parquet, layout.manifest, layout.study_rrd,
                               layout.study_rrd_key) if p.is_file()]
    for path in doomed:
        out.bytes += path.stat().st_size
        path.unlink()
        out.files += 1
    out.runs = len(runs)
    for folder in [layout.archive.root / sub for sub, _ in _RUN_SUBFOLDERS] + [manifests, layout.archive.root] + \
            ([] if keep_current else [layout.root / sub for sub, _ in _RUN_SUBFOLDERS]):
        with contextlib.suppress(OSError):
            folder.rmdir()           # only when empty: a folder with foreign files stays
    return out


@contextlib.contextmanager
def study_lock(layout: StudyLayout) -> Iterator[None]:
    """Exclusive lock on a study folder; released by the OS even after kill -9."""
    layout.root.mkdir(parents=True, exist_ok=True)
    with open(layout.lock_file, "a+") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise LockError(f"{layout.root}: another vdop-doe run is writing this study; wait for it "
                            "or stop it") from None
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
