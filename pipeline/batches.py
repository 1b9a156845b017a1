"""Batch files: the stored time series and records of many runs in one Parquet file.

A worker that has finished some runs writes them as one file ``timeseries/<batch>.parquet``:

* one **row group per run** with a series (a failed run has a record but no rows), columns
  ``run_id`` (dictionary-encoded), the inputs ``time_s`` and ``engine_speed_rpm`` (float64: the
  output grid and the profile's speeds exactly, so rows can be matched by value) and every other
  stored signal (:data:`STORED_COLUMNS`) as **float32 rounded to** :data:`SIGNIFICANT_BITS`
  **significant bits** (relative error <= 2**-17 ~ 7.6e-6 of the value, against the fast solver's
  relative tolerance 1e-4), byte-stream-split and zstd-compressed, with Parquet page checksums;
  each field's metadata names its unit and the precision kept;
* the runs' **records** (status, message, metrics, factor values, row group, per-unit bases) as
  JSON in the file's key-value metadata (:data:`RECORDS_KEY`), so a run's record and series appear
  together, in one ``os.replace``, or not at all.

The per-unit columns (:data:`PER_UNIT`) are not stored: each is an SI column over a base of the
run's pump kept in its record, and the readers (:class:`FileCache`) compute them
(:func:`pipeline.store.load_timeseries`).  ``pd.read_parquet("results/<study>/timeseries")``
reads every stored signal of every run directly.

A 600 s dyno-cycle run at 10 Hz (6001 rows) takes ~0.13 MB (0.75 MB as float64 before).
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from model.names import OUTPUT_UNITS

__all__ = ["PER_UNIT", "STORED_COLUMNS", "SIGNIFICANT_BITS", "RESOLUTION", "RECORDS_KEY", "BatchEntry",
           "BatchWriter", "encode_batch", "decode_records", "read_batch_records", "batch_name", "is_batch_name", "round_float32",
           "per_unit_bases", "read_run", "FileCache", "rewrite_without", "split_batch", "salvage", "newest"]

# per-unit column -> (the SI column it divides, the record's per_unit base it divides by)
PER_UNIT = {
    "gallery_pressure_pu": ("gallery_pressure_pa", "pressure_pa"),
    "outlet_pressure_pu": ("outlet_pressure_pa", "pressure_pa"),
    "pump_flow_pu": ("pump_flow_m3s", "flow_m3s"),
    "engine_flow_pu": ("engine_flow_m3s", "flow_m3s"),
    "eccentricity_pu": ("eccentricity_m", "eccentricity_m"),
    "valve_opening_pu": ("valve_opening_m", "valve_opening_m"),
}
STORED_COLUMNS = tuple(c for c in OUTPUT_UNITS if c not in PER_UNIT)
EXACT = ("time_s", "engine_speed_rpm")  # the inputs, stored as float64
SIGNIFICANT_BITS = 17            # float32 keeps 24; 17 (16 stored mantissa bits) halves the file
RESOLUTION = 2.0 ** -SIGNIFICANT_BITS   # the largest relative rounding error of a stored value
RECORDS_KEY = b"vdop_doe.records"
FORMAT = "vdop-doe batch 1"
_PREFIX = "batch-"
_PRECISION = (f"float32 rounded to {SIGNIFICANT_BITS} significant bits: relative error <= 2^-{SIGNIFICANT_BITS} "
              f"({RESOLUTION:.2g}) of the value")


def per_unit_bases(pump: Any) -> dict[str, float]:
    """The bases of the per-unit columns for a pump (docs/model.md, "Outputs and metrics")."""
    return {"pressure_pa": float(pump.per_unit.pressure), "flow_m3s": float(pump.per_unit.flow),
            "eccentricity_m": float(pump.geometry.max_eccentricity), "valve_opening_m": float(pump.valve.hole_diameter)}


def round_float32(values: np.ndarray) -> np.ndarray:
    """float32 of ``values`` rounded (to nearest, ties away from zero) to :data:`SIGNIFICANT_BITS`
    significant bits, in one rounding from float64: the relative error is at most
    :data:`RESOLUTION`.

    NaN and inf stay what they are; magnitudes outside float32's normal range (> 3.4e38, or
    < 1.2e-38, far from any signal of the model) lose more, as float32 itself does."""
    x = np.asarray(values, dtype=np.float64)
    if not (x.flags.c_contiguous or x.flags.f_contiguous):
        x = np.ascontiguousarray(x)
    bits = x.view(np.uint64)                 # C or Fortran order kept: a view, no transposing copy
    drop = np.uint64(53 - SIGNIFICANT_BITS)
    rounded = bits + (np.uint64(1) << (drop - np.uint64(1)))
    rounded >>= drop
    rounded <<= drop
    out = rounded.view(np.float64)
    special = ~np.isfinite(x)
    if special.any():
        out[special] = x[special]
    return out.astype(np.float32, order="K")


@dataclass(frozen=True)
class BatchEntry:
    """One run of a batch: its record (without ``row_group``) and its series, or None."""

    record: dict[str, Any]
    frame: pd.DataFrame | None


def batch_name(run_ids: Sequence[str], first_index: int) -> str:
    """``batch-<first case index>-<digest of the run ids and the time>.parquet``: names sort in
    design order, and two batches never share a name."""
    digest = hashlib.sha256(("\n".join(run_ids) + f"\n{time.time_ns()}").encode()).hexdigest()[:10]
    return f"{_PREFIX}{max(first_index, 0):07d}-{digest}.parquet"


def is_batch_name(name: str) -> bool:
    return name.startswith(_PREFIX) and name.endswith(".parquet")


# columns with min/max statistics in each row group: what a reader filters a dataset on (a run, a
# time window); the signals' own (a share of every write) nothing here reads
STATISTICS = ("run_id", "time_s", "engine_speed_rpm")


@lru_cache(maxsize=8)
def _schema(names: tuple[str, ...]) -> pa.Schema:
    fields = [pa.field("run_id", pa.string())]
    for n in names:
        meta = {"unit": OUTPUT_UNITS[n]}
        if n in EXACT:
            fields.append(pa.field(n, pa.float64(), metadata={**meta, "precision": "float64"}))
        else:
            fields.append(pa.field(n, pa.float32(), metadata={**meta, "precision": _PRECISION}))
    return pa.schema(fields)


def _run_table(run_id: str, frame: pd.DataFrame, schema: pa.Schema) -> pa.Table:
    names = schema.names[1:]
    if "run_id" in frame.columns:           # a stored run read back
        frame = frame.drop(columns=["run_id"])
    values = frame.to_numpy(dtype=float)     # the model's frame is one float block: no copy
    where = _positions(tuple(frame.columns), tuple(names))
    rounded = round_float32(values[:, where[1]])
    arrays = [pa.repeat(pa.scalar(run_id, pa.string()), len(frame))]
    exact = iter(where[0])
    k = 0
    for name in names:
        if name in EXACT:
            arrays.append(pa.array(np.ascontiguousarray(values[:, next(exact)])))
        else:
            arrays.append(pa.array(np.ascontiguousarray(rounded[:, k])))
            k += 1
    return pa.Table.from_arrays(arrays, schema=schema)


@lru_cache(maxsize=8)
def _positions(columns: tuple[str, ...], names: tuple[str, ...]) -> tuple[list[int], list[int]]:
    """Positions in a frame's columns of the stored names: (exact ones, rounded ones), in order."""
    pos = {c: i for i, c in enumerate(columns)}
    return [pos[n] for n in names if n in EXACT], [pos[n] for n in names if n not in EXACT]


class BatchWriter:
    """One batch file built a run at a time (each run's row group compressed as it comes, so a
    worker holds bytes, not frames); :meth:`finish` adds the records and returns the file."""

    def __init__(self):
        self.schema = _schema(STORED_COLUMNS)
        self.sink = pa.BufferOutputStream()
        self.writer = pq.ParquetWriter(self.sink, self.schema, compression="zstd", compression_level=1,
                                       use_dictionary=["run_id"],
                                       column_encoding={n: "BYTE_STREAM_SPLIT" for n in STORED_COLUMNS},
                                       write_page_checksum=True, write_statistics=list(STATISTICS))
        self.records: list[dict[str, Any]] = []
        self.groups = 0

    def add(self, entry: BatchEntry) -> dict[str, Any]:
        """Store one run; returns its record as stored (``row_group`` None: no series)."""
        rec = dict(entry.record)
        if entry.frame is not None:
            table = _run_table(rec["run_id"], entry.frame, self.schema)
            self.writer.write_table(table, row_group_size=max(len(table), 1))
            rec["row_group"], rec["timeseries_rows"] = self.groups, len(entry.frame)
            self.groups += 1
        else:
            rec["row_group"], rec["timeseries_rows"] = None, None
        self.records.append(rec)
        return rec

    def finish(self, written_ns: int | None = None) -> bytes:
        payload = json.dumps({"format": FORMAT, "written_ns": time.time_ns() if written_ns is None else written_ns,
                              "records": self.records}, allow_nan=False, separators=(",", ":"))
        self.writer.add_key_value_metadata({RECORDS_KEY: payload.encode()})
        self.writer.close()
        return self.sink.getvalue().to_pybytes()


def encode_batch(entries: Sequence[BatchEntry], *, written_ns: int | None = None) -> tuple[bytes, list[dict[str, Any]]]:
    """The bytes of one batch file, and the records as stored (``row_group`` set, None for a
    run without a series).  The same entries give the same bytes whoever encodes them, given
    ``written_ns``."""
    writer = BatchWriter()
    for e in entries:
        writer.add(e)
    return writer.finish(written_ns), writer.records


def decode_records(metadata: pq.FileMetaData) -> tuple[int, list[dict[str, Any]]] | None:
    """(written_ns, records) of a batch file's footer, or None when it holds none (not ours)."""
    kv = metadata.metadata or {}
    blob = kv.get(RECORDS_KEY)
    if blob is None:
        return None
    data = json.loads(blob)
    if data.get("format") != FORMAT:
        return None
    records = data["records"]
    groups = [r["row_group"] for r in records if r.get("row_group") is not None]
    if sorted(groups) != list(range(metadata.num_row_groups)):
        raise ValueError("its records do not match its row groups")
    for r in records:
        if r.get("row_group") is not None and metadata.row_group(r["row_group"]).num_rows != r.get("timeseries_rows"):
            raise ValueError(f"run {r.get('run_id')}: its row group has another row count than its record")
    return int(data["written_ns"]), records


def newest(copies: Iterable[tuple[Any, int, list[dict[str, Any]]]]) -> dict[str, tuple[Any, int, dict[str, Any]]]:
    """run id -> (where, written_ns, record) of each run's newest copy, from batch files given as
    (where, written_ns, records) in name order: the later write wins, and of two written in the
    same nanosecond the first by name.  The one rule of which copy of a run stored twice counts
    (readers trust it, pruning keeps it)."""
    out: dict[str, tuple[Any, int, dict[str, Any]]] = {}
    for where, written, records in copies:
        for record in records:
            old = out.get(record["run_id"])
            if old is None or old[1] < written:
                out[record["run_id"]] = (where, written, record)
    return out


def read_batch_records(path: Path) -> tuple[int, list[dict[str, Any]]] | None:
    """:func:`decode_records` of the file at ``path``; raises OSError/ArrowException/ValueError
    for a file that cannot be read (torn, overwritten)."""
    return decode_records(pq.read_metadata(path))


def _stored(columns: Iterable[str]) -> list[str]:
    """The stored columns a request for ``columns`` (stored or per-unit) needs."""
    return list(dict.fromkeys(PER_UNIT[c][0] if c in PER_UNIT else c for c in columns))


def read_run(path: Path, row_group: int, bases: Mapping[str, float] | None = None,
             columns: Sequence[str] | None = None) -> pd.DataFrame:
    """One run's series from its batch file, per-unit columns included (float64; ``columns``:
    only those, stored or per-unit, in that order; default every column of :data:`OUTPUT_UNITS`
    the file gives)."""
    wanted = list(OUTPUT_UNITS) if columns is None else list(columns)
    pf = pq.ParquetFile(path, page_checksum_verification=True)
    have = set(pf.schema_arrow.names)
    table = pf.read_row_group(row_group, columns=[c for c in _stored(wanted) if c in have])
    stored = {c: table.column(c).to_numpy() for c in table.column_names}
    return pd.DataFrame(_columns(stored, slice(None), bases, wanted))


class FileCache:
    """The columns of the last few batch files read in full, for reading many runs in turn."""

    def __init__(self, size: int = 2):
        self.size, self.files = size, {}

    def arrays(self, path: Path, row_group: int, bases: Mapping[str, float] | None,
               columns: Sequence[str], pick: Callable[[int], np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """One run's ``columns`` (stored or per-unit; float64) from its batch file; ``pick(n)``: the
        rows to keep of a run of n rows (all when None), taken before the conversion."""
        stored = _stored(columns)
        key = (path, tuple(stored))
        entry = self.files.get(key)
        if entry is None:
            pf = pq.ParquetFile(path, page_checksum_verification=True)
            have = set(pf.schema_arrow.names)
            table = pf.read(columns=[c for c in stored if c in have])
            entry = ({c: table.column(c).to_numpy() for c in table.column_names}, _row_group_starts(pf.metadata))
            if len(self.files) >= self.size:
                self.files.pop(next(iter(self.files)))
            self.files[key] = entry
        cols, starts = entry
        first, end = starts[row_group], starts[row_group + 1]
        return _columns(cols, slice(first, end) if pick is None else first + pick(end - first), bases, columns)


def _columns(stored: Mapping[str, np.ndarray], rows: slice | np.ndarray, bases: Mapping[str, float] | None,
             columns: Sequence[str]) -> dict[str, np.ndarray]:
    """``columns`` (stored or per-unit; float64) of the ``rows`` of stored arrays; a per-unit
    column is its SI column over the record's base, a column the file lacks is left out."""
    out = {}
    for c in columns:
        if c in PER_UNIT:
            si, base = PER_UNIT[c]
            if si in stored and bases and base in bases:
                out[c] = stored[si][rows].astype(float) / float(bases[base])
        elif c in stored:
            out[c] = stored[c][rows].astype(float)
    return out


def _read_groups(path: Path, pf: pq.ParquetFile | None = None) -> tuple[int, list[dict[str, Any]], list[pa.Table]]:
    """(written_ns, records, one table per row group): the file read in one call and sliced at the
    row groups' bounds (a read per row group pays a call's overhead each, for a few rows)."""
    pf = pq.ParquetFile(path) if pf is None else pf
    written, records = decode_records(pf.metadata)
    whole, starts = pf.read(), _row_group_starts(pf.metadata)
    return written, records, [whole.slice(a, b - a) for a, b in zip(starts[:-1], starts[1:])]


def _row_group_starts(metadata: pq.FileMetaData) -> list[int]:
    """The first row of each row group of a file, and its row count last."""
    starts = [0]
    for i in range(metadata.num_row_groups):
        starts.append(starts[-1] + metadata.row_group(i).num_rows)
    return starts


def _encode_from(records: list[dict[str, Any]], tables: list[pa.Table], written_ns: int) -> bytes:
    """A batch file of stored records and their row groups as read (rounding a stored value
    again leaves it unchanged)."""
    return _encode_pairs([(r, tables) for r in records], written_ns)


def _encode_pairs(pairs: list[tuple[dict[str, Any], list[pa.Table]]], written_ns: int) -> bytes:
    entries = []
    for r, tables in pairs:
        rec = {k: v for k, v in r.items() if k not in ("row_group", "timeseries_rows", "series_file")}
        frame = tables[r["row_group"]].drop(["run_id"]).to_pandas() if r.get("row_group") is not None else None
        entries.append(BatchEntry(rec, frame))
    data, _ = encode_batch(entries, written_ns=written_ns)
    return data


def salvage(path: Path, write: Any, *, repair: bool = True) -> tuple[int, list[tuple[str, str]]]:
    """Check every row group of a batch file against its page checksums; rewrite the file with
    the runs that read back (a file whose footer is gone is removed).  Returns the number of
    runs its footer names (0 for a file that is not a batch of ours, or whose footer is gone)
    and (run id or file name, reason) of each run lost; the footer is read once.  ``repair``
    False only checks and reports (a folder that cannot be written): nothing is written or removed."""
    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True)
        decoded = decode_records(pf.metadata)
    except (OSError, pa.ArrowException, ValueError, KeyError, TypeError) as err:
        if repair:
            path.unlink(missing_ok=True)
        return 0, [(path.name, f"its batch file does not decode ({_first_line(err)})")]
    if decoded is None:
        return 0, []
    written, records = decoded
    tables: list[pa.Table | None] = [None] * pf.metadata.num_row_groups
    broken = []
    for r in records:
        if r.get("row_group") is None:
            continue
        try:
            tables[r["row_group"]] = pf.read_row_group(r["row_group"])
        except (OSError, pa.ArrowException) as err:
            broken.append((r["run_id"], f"its time series in {path.name} is corrupted ({_first_line(err)})"))
    if broken and repair:
        lost = {b[0] for b in broken}
        keep = [r for r in records if r["run_id"] not in lost]
        if keep:
            write(path, _encode_from(keep, tables, written))
        else:
            path.unlink(missing_ok=True)
    return len(records), broken


def _first_line(err: BaseException) -> str:
    return str(err).splitlines()[0][:120] if str(err) else type(err).__name__


def rewrite_without(path: Path, run_ids: set[str], write: Any) -> int:
    """Rewrite the batch at ``path`` without ``run_ids`` (``write(path, data)`` writes atomically);
    a batch left empty is removed.  Returns the runs taken out."""
    pf = pq.ParquetFile(path)
    records = decode_records(pf.metadata)[1]
    keep = [r for r in records if r["run_id"] not in run_ids]
    if len(keep) == len(records):
        return 0
    if keep:
        written, records, tables = _read_groups(path, pf)
        write(path, _encode_from(keep, tables, written))
    else:
        path.unlink(missing_ok=True)   # every run of it superseded: nothing to read
    return len(records) - len(keep)


def split_batch(path: Path, moving: set[str], target_dir: Path, write: Any) -> int:
    """Move the runs ``moving`` of the batch at ``path`` into a batch of the same name in
    ``target_dir`` (written first: a process killed in between leaves a run in both places,
    never in none), then rewrite ``path`` without them.  Returns the runs moved."""
    pf = pq.ParquetFile(path)
    records = decode_records(pf.metadata)[1]
    moved = [r for r in records if r["run_id"] in moving]
    if not moved:
        return 0
    target = target_dir / path.name
    if len(moved) == len(records) and not target.exists():   # the whole file moves: nothing to read
        target_dir.mkdir(parents=True, exist_ok=True)
        os.replace(path, target)
        return len(moved)
    written, records, tables = _read_groups(path, pf)
    if target.exists():          # runs of this batch moved there before: one file holds them all
        t_written, t_records, t_tables = _read_groups(target)
        ids = {r["run_id"] for r in moved}
        merged = [(r, tables) for r in moved] + [(r, t_tables) for r in t_records if r["run_id"] not in ids]
        write(target, _encode_pairs(merged, max(written, t_written)))
    else:
        write(target, _encode_from(moved, tables, written))
    rest = [r for r in records if r["run_id"] not in moving]
    if rest:
        write(path, _encode_from(rest, tables, written))
    else:
        path.unlink()
    return len(moved)
