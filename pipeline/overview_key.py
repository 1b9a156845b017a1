"""study.rrd, up to date?  The key of what the overview recording is made of.

A plain ``vdop-doe run`` of a complete study rewrites study.rrd only when something it shows
has changed: writing it means reading every run's series again (docs/performance.md).  The key
digests everything the recording is made of: the code that makes it (the versions of vdop-doe,
the model and the libraries that encode and read it, and the source of this installed package,
found by walking it), and the data it shows (the study's name, properties and overview options,
the run table, and where each run's series is stored).  ``.study.rrd.key`` beside study.rrd
holds the key, the size and modification time study.rrd had when it was written, and its note.
Any difference (a run added or redone, a batch file rewritten, another option, another version
or an edit of this package, a study.rrd replaced or removed by hand) writes study.rrd again.

Kept apart from :mod:`pipeline.recording`, which imports rerun-sdk (a slow import): an overview
that is up to date is recognised without it.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from model import MODEL_VERSION

from . import store
from .store import StudyLayout

__all__ = ["OVERVIEW_KEY_FORMAT", "code_digest", "package_digest", "overview_key", "unchanged_overview",
           "keep_overview_key"]

OVERVIEW_KEY_FORMAT = "vdop-doe study.rrd key 2"   # 2: the code digested is the whole package, walked
PACKAGE_ROOT = Path(__file__).resolve().parent
# besides this package: what study.rrd is encoded with (rerun-sdk) and its series are read with
LIBRARIES = ("rerun-sdk", "pandas", "pyarrow")


def _version(distribution: str) -> str:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "not installed"


def package_digest(root: Path) -> str:
    """sha256 of every ``.py`` file under ``root`` (its path relative to ``root`` and its bytes, in
    path order).  Walking the package rather than naming files: the code that shapes study.rrd
    (the recording, the overview's runner code, the store and batch readers) can move between
    modules without a list to keep in step; an edit anywhere in the package only costs one
    rewrite of an overview, and an installed release never changes its files."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py"), key=lambda p: p.relative_to(root).as_posix()):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


@lru_cache(maxsize=1)
def code_digest() -> str:
    """The code study.rrd is made by: the versions of vdop-doe, the model (MODEL_VERSION) and the
    libraries, and :func:`package_digest` of this installed package (a source checkout, where the
    version stays while the code changes, included)."""
    versions = {"vdop-doe": _version("vdop-doe"), "model": MODEL_VERSION,
                **{name: _version(name) for name in LIBRARIES}}
    return hashlib.sha256(json.dumps([versions, package_digest(PACKAGE_ROOT)], sort_keys=True).encode()).hexdigest()


def overview_key(study_name: str, properties: dict[str, Any], options: Any, thinned: bool,
                 steady: bool, table: pd.DataFrame, run_ids: list[str], colours: list[float],
                 records: dict[str, dict[str, Any]], layout: StudyLayout) -> str:
    """A digest of what study.rrd is made of: the code and versions (:func:`code_digest`), the
    study's name, properties and overview options (a dataclass), the whole run table (every
    value, column names and types), and for each run drawn its colour, batch file and row
    group, and each such file's size and modification time (a file rewritten in place changes
    them)."""
    h = hashlib.sha256()
    where = [(r, colours[i], records.get(r, {}).get("series_file"), records.get(r, {}).get("row_group"))
             for i, r in enumerate(run_ids)]
    files = sorted({w[2] for w in where if w[2]})
    stats = []
    for name in files:
        try:
            st = (layout.timeseries_dir / name).stat()
            stats.append((name, st.st_size, st.st_mtime_ns))
        except OSError:
            stats.append((name, None, None))
    head = [OVERVIEW_KEY_FORMAT, code_digest(), study_name, properties, dataclasses.asdict(options),
            thinned, steady, list(map(str, table.columns)), list(map(str, table.dtypes)), where, stats]
    h.update(json.dumps(head, default=str, separators=(",", ":")).encode())
    if len(table):
        h.update(pd.util.hash_pandas_object(table, index=False).to_numpy().tobytes())
    return h.hexdigest()


def _rrd_stat(layout: StudyLayout) -> list[int] | None:
    try:
        st = layout.study_rrd.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns]


def unchanged_overview(layout: StudyLayout, key: str) -> str | None:
    """The note of study.rrd when it was written with this ``key`` and is the same file still; else None."""
    try:
        kept = json.loads(layout.study_rrd_key.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(kept, dict) or kept.get("key") != key or not isinstance(kept.get("note"), str):
        return None
    stat = _rrd_stat(layout)
    return kept["note"] if stat is not None and kept.get("study_rrd") == stat else None


def keep_overview_key(layout: StudyLayout, key: str, note: str) -> None:
    """Write ``.study.rrd.key`` for the study.rrd just written with ``key``."""
    stat = _rrd_stat(layout)
    if stat is not None:
        store.atomic_write(layout.study_rrd_key, lambda tmp: tmp.write_text(
            json.dumps({"format": OVERVIEW_KEY_FORMAT, "key": key, "study_rrd": stat, "note": note}), encoding="utf-8"))
