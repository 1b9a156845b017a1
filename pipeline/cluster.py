"""Studies on a Dask cluster: a local one, or an existing one by its scheduler's address.

Two ways of getting the results into the study folder:

* **The study's process writes** (default).  A worker needs nothing but the installed package: it
  simulates a batch of runs (:func:`pipeline.worker.compute_batch`) and sends back the bytes of
  their batch files (and recordings); the study's process stores them with the same atomic
  writes as a loky worker (:func:`pipeline.worker.store_computed`), as they arrive.  Only a
  bounded number of runs is in flight (twice the workers' threads, at least 4), so the memory of
  the study's process stays flat however large the study.
* **The workers write** into a store they all reach (``--out`` given as a URL).  ``file:///path``:
  a shared POSIX folder, written exactly as loky writes it (temporary name, then rename; the
  study's process holds the lock, archives, rebuilds runs.parquet).  ``s3://bucket/prefix`` (or
  another fsspec protocol): an object store, each batch file one PUT of a finished object
  (:class:`ObjectStore`); the study's process only collects the outcomes and writes
  design.parquet, runs.parquet and manifest.json there.

A worker that dies (kill -9, a lost machine) loses the runs it held; the scheduler gives them to
another worker and nothing of them was written, so every run is stored once.  A worker that
joins late gets runs from then on.  Before anything runs, the study's process compares every
worker's vdop-doe and model versions with its own (and each run checks them again on the worker
that executes it, for a worker that joins later): a mismatch stops the study with one line.
"""
from __future__ import annotations

import contextlib
import io
import json
import logging
import time
import uuid
from itertools import islice
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator
from urllib.parse import urlparse

import pandas as pd

from . import batches, store
from .planning import batched
from .store import StudyLayout
from .threads import ONE_THREAD_ENV
from .worker import (Computed, RunOutcome, RunTask, VersionMismatch, compute_batch, execute_batch, installed_versions,
                     store_computed, version_mismatch_text)

__all__ = ["ClusterError", "StoreURLError", "VersionMismatch", "outcomes", "connect", "split_out", "ObjectStore",
           "archive_and_restore", "trusted_objects", "put_table", "put_manifest", "WORKER_WAIT_S"]

WORKER_WAIT_S = 60.0        # how long a study waits for the first worker of an existing cluster
CONNECT_TIMEOUT_S = 30.0
_MIN_IN_FLIGHT = 4


class ClusterError(RuntimeError):
    """The cluster cannot be reached, has no workers, or lost a run on too many workers."""


class StoreURLError(ValueError):
    """``--out`` is a URL that names no usable store."""


def split_out(out: str | None) -> tuple[str | None, str | None]:
    """``--out`` as (local or shared path, object-store URL): a plain path is the study process's
    folder; ``file:///shared/folder`` a shared POSIX folder the workers write; any other URL
    (``s3://bucket/prefix``) an object store the workers write."""
    if out is None or "://" not in out:
        return out, None
    parsed = urlparse(out)
    if parsed.scheme == "file":
        if parsed.netloc not in ("", "localhost") or not parsed.path.startswith("/"):
            raise StoreURLError(f"--out: {out!r}: allowed: file:///absolute/path (a folder every worker sees at that path)")
        return parsed.path, None
    if not parsed.netloc:
        raise StoreURLError(f"--out: {out!r} names no bucket; allowed: s3://bucket/prefix, file:///shared/path or a folder")
    return None, out.rstrip("/")


# ------------------------------------------------------------------------------- the cluster


@contextlib.contextmanager
def connect(scheduler: str | None, jobs: int) -> Iterator[Any]:
    """A Dask client: on the cluster of ``scheduler`` (an address such as tcp://host:8786), or on
    a local cluster of ``jobs`` one-thread worker processes bound to 127.0.0.1.  Waits for the
    first worker of an existing cluster (:data:`WORKER_WAIT_S`) and checks every worker's versions."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ClusterError("--backend dask needs dask[distributed]; allowed: pip install 'vdop-doe[dask]'") from None
    with contextlib.ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(LocalCluster(
                n_workers=max(1, jobs), threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR, env=ONE_THREAD_ENV))
            client = stack.enter_context(Client(cluster, set_as_default=False))
        else:
            try:
                client = stack.enter_context(Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False))
            except (OSError, TimeoutError) as err:
                raise ClusterError(f"--scheduler {scheduler}: cannot connect ({str(err).splitlines()[0][:160]}); "
                                   "allowed: the address a running `dask scheduler` prints, e.g. tcp://HOST:8786") from None
            try:
                client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except (TimeoutError, OSError):
                raise ClusterError(f"--scheduler {scheduler}: no worker joined in {WORKER_WAIT_S:.0f} s; start "
                                   f"`dask worker {scheduler}` on the machines that should run the study") from None
        check_cluster_versions(client)
        yield client


def check_cluster_versions(client: Any) -> None:
    """Raise :class:`VersionMismatch` naming the first worker whose vdop-doe or model differs.

    The probe is sent by value (a local function), so that a worker with another vdop-doe, or
    none, still answers it."""

    def probe() -> list[list[str]]:
        from importlib import metadata

        try:
            package = metadata.version("vdop-doe")
        except metadata.PackageNotFoundError:
            package = "not installed"
        try:
            import model

            model_version = model.MODEL_VERSION
        except ImportError:
            model_version = "not installed"
        return [["vdop-doe", package], ["model", model_version]]

    mine = installed_versions()
    for address, theirs in sorted(client.run(probe, on_error="return").items()):
        have = dict(map(tuple, theirs)) if isinstance(theirs, list) else {"vdop-doe": f"unknown ({theirs!r})"[:120]}
        if tuple(have.items()) != mine:
            raise VersionMismatch(version_mismatch_text(dict(mine), have, address))


def _stream(client: Any, fn: Callable, tasks: Iterable[tuple[RunTask, ...]]) -> Iterator[Any]:
    """Results of ``fn(batch)`` as they arrive, with at most twice the cluster's threads (at least
    :data:`_MIN_IN_FLIGHT`) in flight; the count follows workers that join or leave."""
    from dask.distributed import as_completed
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker

    token = uuid.uuid4().hex[:8]
    pending = iter(tasks)
    running = as_completed(loop=client.loop)
    checked = [0.0, _MIN_IN_FLIGHT]

    def limit() -> int:
        now = time.monotonic()
        if now - checked[0] > 1.0:
            checked[:] = [now, max(_MIN_IN_FLIGHT, 2 * sum(client.nthreads().values()))]
        return int(checked[1])

    def top_up() -> None:
        for task in islice(pending, max(0, limit() - running.count())):
            running.add(client.submit(fn, task, key=f"vdop-doe-{task[0].run_case.run_id}-{token}", pure=False))

    top_up()
    for future in running:
        try:
            result = future.result()
        except KilledWorker:
            raise ClusterError(f"task {future.key}: every worker that ran it died (more often than the scheduler's "
                               "distributed.scheduler.allowed-failures); see the workers' logs") from None
        except FutureCancelledError:
            raise ClusterError(f"run {future.key} was cancelled by the scheduler (it restarted, or the client "
                               "was disconnected); run the same command again to resume") from None
        future.release()
        top_up()
        yield result


def outcomes(tasks: list[RunTask], jobs: int, scheduler: str | None, *, layout: StudyLayout | None = None,
             workers_write: bool = False, records: dict[str, dict[str, Any]] | None = None) -> Iterator[RunOutcome]:
    """Run ``tasks`` on a Dask cluster; each outcome once its run is stored.  ``workers_write``:
    the workers store the runs themselves -- into the object store of the tasks' ``store_url``
    (each run's record also put into ``records``), else with :func:`pipeline.worker.execute_batch`
    into a folder they share; otherwise this process stores what they send back into ``layout``."""
    with connect(scheduler, jobs) as client:
        groups = batched(tasks, max(1, sum(client.nthreads().values())))
        if workers_write and tasks[0].store_url is not None:
            for computed in _stream(client, _compute_and_put, groups):
                for record, done in zip(computed.records, computed.outcomes):
                    if records is not None:
                        records[record["run_id"]] = record
                    yield done
            return
        if workers_write:
            for done in _stream(client, execute_batch, groups):
                yield from done
            return
        assert layout is not None
        for computed in _stream(client, compute_batch, groups):
            yield from store_computed(layout, computed)


# ------------------------------------------------------------------------------ object stores


class ObjectStore:
    """A study folder in an object store (fsspec, e.g. s3fs): ``url`` is the folder itself.

    Every file is one PUT of a finished object, so a reader sees it whole or not at all; a run's
    record and series are in one batch object, so a run counts as done only when both are there.  Endpoint and
    credentials come from the environment of each process (for S3: ``AWS_ENDPOINT_URL``,
    ``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``, ``AWS_DEFAULT_REGION``)."""

    def __init__(self, url: str):
        import fsspec

        self.url = url.rstrip("/")
        try:
            self.fs, self.root = fsspec.core.url_to_fs(self.url)
        except (ImportError, ValueError) as err:
            raise StoreURLError(f"--out {url}: {str(err).splitlines()[0][:200]}; allowed: s3://bucket/prefix "
                             "with s3fs installed (pip install 'vdop-doe[dask]'), file:///shared/path or a folder") from None

    def path(self, *parts: str) -> str:
        return "/".join([self.root, *parts])

    def put(self, rel: str, data: bytes | memoryview) -> None:
        self.fs.pipe_file(self.path(rel), bytes(data))

    def get(self, rel: str) -> bytes | None:
        try:
            return self.fs.cat_file(self.path(rel))
        except FileNotFoundError:
            return None

    def sizes(self, sub: str) -> dict[str, int]:
        """name -> size of the objects directly under ``sub``."""
        try:
            found = self.fs.find(self.path(sub), maxdepth=1, detail=True)
        except FileNotFoundError:
            return {}
        return {name.rsplit("/", 1)[-1]: int(info.get("size") or 0) for name, info in found.items()
                if info.get("type") == "file"}

    def remove(self, rel: str) -> None:
        try:
            self.fs.rm_file(self.path(rel))
        except FileNotFoundError:
            pass

    def move(self, src: str, dst: str) -> None:
        self.fs.mv(self.path(src), self.path(dst))

    def invalidate(self) -> None:
        self.fs.invalidate_cache()


_stores: dict[str, ObjectStore] = {}


def _compute_and_put(tasks: tuple[RunTask, ...]) -> Computed:
    """On a worker: :func:`pipeline.worker.compute_batch`, then its batch files put into the
    object store; returns the records only (the study's process keeps no bytes)."""
    computed = compute_batch(tasks)
    url = tasks[0].store_url
    target = _stores.get(url) or _stores.setdefault(url, ObjectStore(url))
    for name, data in computed.files:
        target.put(f"timeseries/{name}", data)
    return Computed((), computed.records)


def put_table(target: ObjectStore, name: str, table: pd.DataFrame) -> None:
    """``table`` as the Parquet object ``name`` of ``target`` (design.parquet, runs.parquet)."""
    target.put(name, _table_bytes(table))


def _table_bytes(table: pd.DataFrame) -> bytes:
    buffer = io.BytesIO()
    table.to_parquet(buffer, index=False, write_page_checksum=True)
    return buffer.getvalue()


def _batch_index(target: ObjectStore, sub: str) -> dict[str, tuple[int, list[dict[str, Any]]]]:
    """name -> (written_ns, records) of the readable batch objects under ``sub``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = {}
    for name in sorted(target.sizes(sub)):
        if not batches.is_batch_name(name):
            continue
        try:
            with target.fs.open(target.path(sub, name), "rb") as fh:
                decoded = batches.decode_records(pq.read_metadata(fh))
        except (OSError, pa.ArrowException, ValueError, KeyError, TypeError):
            continue
        if decoded is not None:
            out[name] = decoded
    return out


def trusted_objects(target: ObjectStore, run_ids: list[str]) -> dict[str, dict[str, Any]]:
    """Records of ``run_ids`` in readable batch objects (the newest copy of a run stored twice)."""
    copies = batches.newest((name, written, records)
                            for name, (written, records) in _batch_index(target, "timeseries").items())
    return {run_id: {**copies[run_id][2], "series_file": copies[run_id][0]} for run_id in run_ids if run_id in copies}


def _split_object(target: ObjectStore, src: str, dst: str, name: str, moving: set[str]) -> int:
    """:func:`pipeline.batches.split_batch` of the object ``src/name`` into ``dst/name``."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="vdop-doe-split-") as tmp:
        here, there = Path(tmp) / "src", Path(tmp) / "dst"
        here.mkdir()
        there.mkdir()
        (here / name).write_bytes(target.get(f"{src}/{name}") or b"")
        existing = target.get(f"{dst}/{name}")
        if existing is not None:
            (there / name).write_bytes(existing)
        n = batches.split_batch(here / name, moving, there, lambda path, data: Path(path).write_bytes(data))
        target.put(f"{dst}/{name}", (there / name).read_bytes())     # the moved runs first
        if (here / name).exists():
            target.put(f"{src}/{name}", (here / name).read_bytes())
        else:
            target.remove(f"{src}/{name}")
    return n


def archive_and_restore(target: ObjectStore, current: set[str]) -> tuple[int, int]:
    """Runs no longer in the design move to archive/, archived runs of the design move back
    (batch objects with runs of both kinds are split); nothing is deleted.  Per-run objects of
    earlier versions are moved to archive/ by name.  Counts are of runs, each once (a run stored
    twice -- rerun, its older copy kept in another object -- moves in two objects)."""
    archived: set[str] = set()
    restored: set[str] = set()
    for sub, suffix in (("records", ".json"), ("timeseries", ".parquet")):
        for name in target.sizes(sub):
            run_id = name.removesuffix(suffix)
            if name.endswith(suffix) and store._RUN_ID.match(run_id):      # earlier versions': never resumed
                target.move(f"{sub}/{name}", f"archive/{sub}/{name}")
                archived.add(run_id)
    for name, (_, records) in _batch_index(target, "timeseries").items():
        leaving = {r["run_id"] for r in records} - current
        if leaving and _split_object(target, "timeseries", "archive/timeseries", name, leaving):
            archived |= leaving
    target.invalidate()
    have = set(trusted_objects(target, sorted(current)))
    for name, (_, records) in _batch_index(target, "archive/timeseries").items():
        coming = {r["run_id"] for r in records} & current - have
        if coming and _split_object(target, "archive/timeseries", "timeseries", name, coming):
            restored |= coming
            have |= coming
    target.invalidate()
    return len(archived), len(restored)


def put_manifest(target: ObjectStore, manifest: dict[str, Any]) -> None:
    """manifest.json of the study folder ``target``."""
    target.put("manifest.json", (json.dumps(store._jsonable(manifest), indent=2, allow_nan=False) + "\n").encode())
