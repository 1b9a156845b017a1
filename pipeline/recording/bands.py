"""Percentile bands of a study: the 5 %, 50 % and 95 % percentiles of every signal over all runs,
at each sample of the study's one time grid, streamed one run at a time.

A study overview overlays at most ``max_runs`` runs; the bands summarise every run, so a
20 000-run study stays readable (three lines per signal) and small (they cost as much as three
runs at the band grid, whatever the number of runs).

How the numbers are made (:class:`BandAccumulator`):

* **one grid**: the first run fixes the grid (its integer-ns ``sim_time``, or for a steady study
  its engine speeds [rpm]); every later run must have the same one to the nanosecond (to the
  rpm), else :class:`GridMismatchError`;
* **band grid**: at most ``max_samples`` evenly spaced samples of that grid, first and last
  included (:func:`~pipeline.recording.layout.decimation_indices`, the overlay's own
  sub-sampling: band values are at real samples, nothing is interpolated in time). The default,
  :data:`BAND_SAMPLES` = 1000, is about a plot's width in pixels and 6x fewer than a 6001-sample
  cycle, which is what keeps 20 000 runs to 800 MB of float32 (below);
* **storage**: each run's display values at the band grid, as float32, in blocks of
  ``block_runs`` runs; past ``memory_bytes`` the blocks go to a temporary file beside the
  recording (named like the store's temporaries, so ``store.clean_temporaries`` removes the
  leftover of a killed writer) and are read back one slab (a signal, some samples, all runs) at
  a time. 20 000 runs x 10 signals x 1000 samples are 800 MB of float32 on disk, never in memory;
* **percentiles**: exact, numpy's default ``linear`` method, per signal over blocks of samples
  cast back to float64. The only error is the float32 rounding of the inputs: rounding is
  monotone, so order statistics are kept and ``|band - exact| <= 2**-24 * max |x|`` over the runs
  at that sample (relative 6e-8). Runs with NaN at a sample are left out there (``nanpercentile``).
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from .layout import BAND_ROOT, SIGNALS, Signal, decimation_indices, display_unit, time_ns

__all__ = [
    "BAND_NAMES",
    "BAND_PERCENTILES",
    "BAND_SAMPLES",
    "BandAccumulator",
    "GridMismatchError",
    "band_entity",
    "nan_percentiles",
]

BAND_PERCENTILES: tuple[float, ...] = (5.0, 50.0, 95.0)
BAND_NAMES: tuple[str, ...] = ("p05", "p50", "p95")
BAND_SAMPLES = 1000            # default band grid: about a plot's width in pixels

_BLOCK_RUNS = 256
_MEMORY_BYTES = 64 * 2**20     # float32 blocks kept in memory before spilling to a file
_CHUNK_BYTES = 16 * 2**20      # float64 working matrix (samples x runs) of one percentile step


def band_entity(signal_entity: str, name: str) -> str:
    """Entity path of band ``name`` (``"p50"``) of a signal: ``/bands/<signal>/<name>``."""
    return f"/{BAND_ROOT}/{signal_entity}/{name}"


def nan_percentiles(matrix: np.ndarray, q, axis: int, overwrite_input: bool = False) -> np.ndarray:
    """``np.nanpercentile(matrix, q, axis=axis)`` of a 2-D matrix, the same numbers, shape (len(q), other axis).

    nanpercentile works slice by slice in Python whenever the matrix holds a NaN anywhere; numpy's vectorised percentile gives the same numbers on a slice
    without NaN (the same selection and interpolation), so only the slices that hold one go the
    slow way: a NaN in a run leaves it out there, all NaN gives NaN.  ``overwrite_input``: the
    matrix may be reordered along ``axis`` (as :func:`numpy.percentile` allows).
    """
    band = np.percentile(matrix, q, axis=axis, overwrite_input=overwrite_input)
    gaps = np.flatnonzero(np.isnan(band).any(axis=0))
    if len(gaps):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            band[:, gaps] = np.nanpercentile(np.take(matrix, gaps, axis=1 - axis), q, axis=axis)
    return band


class GridMismatchError(ValueError):
    """A run's time grid (or steady speeds) differs from the first run's: no percentile per sample."""


class BandAccumulator:
    """Collects the runs of a study, one at a time, and gives their percentiles per sample.

    Parameters
    ----------
    max_samples : int
        Most samples of the band grid (>= 2); the whole grid when it is shorter.
    signals : sequence of Signal
        The signals to summarise, in output order.
    spill_dir : Path or None
        Folder of the temporary file once the blocks exceed ``memory_bytes`` (None: the system's
        temporary folder).
    spill_prefix : str
        Name prefix of that file.
    block_runs, memory_bytes :
        Runs per block (None: 256); bytes of blocks kept in memory before spilling (None: 64 MiB).

    Use as a context manager (or call :meth:`close`) so that the temporary file is removed.
    """

    def __init__(self, max_samples: int = BAND_SAMPLES, signals: Sequence[Signal] = SIGNALS, *,
                 spill_dir: str | Path | None = None, spill_prefix: str = ".bands-",
                 block_runs: int | None = None, memory_bytes: int | None = None) -> None:
        if max_samples < 2:
            raise ValueError(f"band samples must be >= 2, got {max_samples}")
        self.max_samples = int(max_samples)
        self.signals = tuple(signals)
        self._scales = [display_unit(s.column)[2] for s in self.signals]
        self._spill_dir = spill_dir
        self._spill_prefix = spill_prefix
        self._block_runs = max(1, int(_BLOCK_RUNS if block_runs is None else block_runs))
        self._memory_bytes = _MEMORY_BYTES if memory_bytes is None else int(memory_bytes)
        self.n_runs = 0
        self.n_samples = 0                      # of the full grid
        self.rows = np.arange(0)                # band grid: indices into the full grid
        self.timed = True                       # grid is sim_time (else: steady, engine speed)
        self.same_speed = True                  # every run has the first run's speeds at the band grid
        self.speed_rpm = np.arange(0)           # rint(engine speed) at the band grid, first run
        self._first_id = ""
        self._grid = np.arange(0)               # the first run's full grid (int64 ns or rint rpm)
        self._axis = np.arange(0)               # ... as given (float time [s] or speed [rpm])
        self._buffer: np.ndarray | None = None  # (block_runs, signals, samples) float32, being filled
        self._filled = 0
        self._memory_blocks: list[np.ndarray] = []   # (signals, samples, block_runs) float32
        self._file = None
        self._file_blocks = 0

    # ------------------------------------------------------------------------------- adding

    def add(self, run_id: str, timeseries: pd.DataFrame | Mapping[str, np.ndarray]) -> None:
        """Add one run (the columns of :data:`SIGNALS` and ``time_s``, SI units; a frame, or the
        columns as arrays).

        Raises
        ------
        GridMismatchError
            If its grid is not the first run's; nothing of it is added then.
        """
        columns = {c: np.asarray(timeseries[c], dtype=np.float64)     # each column once
                   for c in dict.fromkeys(["time_s", "engine_speed_rpm", *(s.column for s in self.signals)])}
        time_s, speed = columns["time_s"], columns["engine_speed_rpm"]
        if self.n_runs == 0:
            self._start(run_id, time_s, speed)
        else:
            self._check_grid(run_id, time_s, speed)
        rows = self.rows
        if self.same_speed and not np.array_equal(np.rint(speed[rows]).astype(np.int64), self.speed_rpm):
            self.same_speed = False
        if self._buffer is None:
            self._buffer = np.empty((self._block_runs, len(self.signals), len(rows)), dtype=np.float32)
        out = self._buffer[self._filled]
        for s, (signal, scale) in enumerate(zip(self.signals, self._scales)):
            out[s] = columns[signal.column][rows] * scale
        self._filled += 1
        self.n_runs += 1
        if self._filled == self._block_runs:
            self._store_block()

    def _start(self, run_id: str, time_s: np.ndarray, speed: np.ndarray) -> None:
        self._first_id = run_id
        self.n_samples = len(time_s)
        if self.n_samples == 0:
            raise GridMismatchError(f"run {run_id!r} has no samples")
        self.timed = bool(np.isfinite(time_s).all())
        self._grid = self._grid_of(time_s, speed)
        self._axis = (time_s if self.timed else speed).copy()
        self.rows = decimation_indices(self.n_samples, self.max_samples)
        self.speed_rpm = np.rint(speed[self.rows]).astype(np.int64)

    def _grid_of(self, time_s: np.ndarray, speed: np.ndarray) -> np.ndarray:
        if self.timed:
            return time_ns(time_s).astype(np.int64)
        return np.rint(speed).astype(np.int64)

    def _check_grid(self, run_id: str, time_s: np.ndarray, speed: np.ndarray) -> None:
        first = f"run {self._first_id!r}"
        axis = "time grid" if self.timed else "steady speeds"
        if len(time_s) != self.n_samples:
            raise GridMismatchError(f"run {run_id!r} has {len(time_s)} samples, {first} {self.n_samples}: "
                                    f"percentile bands need every run on one {axis}")
        if bool(np.isfinite(time_s).all()) != self.timed:
            raise GridMismatchError(f"run {run_id!r} and {first} differ in having a simulated time: "
                                    "percentile bands need every run on one grid")
        if np.array_equal(time_s if self.timed else speed, self._axis):
            return                              # the usual case: the very same floats
        grid = self._grid_of(time_s, speed)     # else the same to the nanosecond (or rpm) will do
        if not np.array_equal(grid, self._grid):
            i = int(np.flatnonzero(grid != self._grid)[0])
            unit, scale = ("s", 1e-9) if self.timed else ("rpm", 1.0)
            raise GridMismatchError(
                f"run {run_id!r} has sample {i} at {grid[i] * scale:.9g} {unit}, {first} at "
                f"{self._grid[i] * scale:.9g} {unit}: percentile bands need every run on one {axis}")

    def _store_block(self) -> None:
        block = np.ascontiguousarray(self._buffer[: self._filled].transpose(1, 2, 0))
        self._filled = 0
        if self._file is None and (len(self._memory_blocks) + 1) * block.nbytes > self._memory_bytes:
            self._file = tempfile.NamedTemporaryFile(prefix=self._spill_prefix, dir=self._spill_dir)
            for kept in self._memory_blocks:
                kept.tofile(self._file)
            self._file_blocks = len(self._memory_blocks)
            self._memory_blocks = []
        if self._file is None:
            self._memory_blocks.append(block)
        else:
            block.tofile(self._file)
            self._file_blocks += 1

    # ------------------------------------------------------------------------------- results

    @property
    def spilled(self) -> bool:
        """True when the blocks went to a temporary file."""
        return self._file is not None

    @property
    def band_time_ns(self) -> np.ndarray:
        """``sim_time`` of the band grid as ``timedelta64[ns]`` (timed grids only)."""
        return self._grid[self.rows].astype("timedelta64[ns]")

    def _slabs(self, s: int, k0: int, k1: int) -> list[np.ndarray]:
        """Signal ``s``, band samples ``k0:k1`` of every block, (samples, runs) each, in run order.

        Spilled blocks are read with ``os.pread`` (not a memory map), so only this slab is in
        memory and the resident size stays that of the slab, not of the file."""
        slabs: list[np.ndarray] = []
        n_k, width = len(self.rows), self._block_runs
        if self._file is not None:
            self._file.flush()
            fd, item = self._file.fileno(), np.dtype(np.float32).itemsize
            block_bytes = len(self.signals) * n_k * width * item
            for b in range(self._file_blocks):
                offset = b * block_bytes + (s * n_k + k0) * width * item
                raw = os.pread(fd, (k1 - k0) * width * item, offset)
                slabs.append(np.frombuffer(raw, dtype=np.float32).reshape(k1 - k0, width))
        slabs.extend(block[s, k0:k1] for block in self._memory_blocks)
        if self._filled:
            slabs.append(self._buffer[: self._filled, s, k0:k1].T)
        return slabs

    def percentiles(self, q: Sequence[float] = BAND_PERCENTILES) -> np.ndarray:
        """Percentiles ``q`` [%] over the runs at each band sample: shape (len(q), signals, samples).

        Exact (numpy's ``linear`` method) on the float32 values; NaN samples are left out.
        """
        if self.n_runs == 0:
            raise ValueError("no runs added")
        q = np.asarray(q, dtype=np.float64)
        n_k = len(self.rows)
        out = np.empty((len(q), len(self.signals), n_k), dtype=np.float64)
        step = int(max(1, min(n_k, _CHUNK_BYTES // (8 * self.n_runs))))
        for s in range(len(self.signals)):
            for k0 in range(0, n_k, step):
                k1 = min(n_k, k0 + step)
                matrix = np.concatenate(self._slabs(s, k0, k1), axis=1, dtype=np.float64)
                out[:, s, k0:k1] = nan_percentiles(matrix, q, axis=1, overwrite_input=True)
        return out

    def close(self) -> None:
        """Remove the temporary file, if any."""
        if self._file is not None:
            name = self._file.name
            self._file.close()
            if os.path.exists(name):
                os.unlink(name)
            self._file = None

    def __enter__(self) -> "BandAccumulator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
