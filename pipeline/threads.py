"""One BLAS/OpenMP thread for every process that runs a study's runs.

OpenBLAS results differ in the last bits with its thread count, the adaptive stepper amplifies
that (~1e-9 relative in the metrics), and results must not depend on ``--jobs`` or the machine:
so every worker runs its BLAS/OpenMP pools with one thread.  A worker started as a fresh
interpreter gets :data:`ONE_THREAD_ENV` in its environment; a worker forked from the study's
process inherits that process's pools, which is why ``vdop-doe`` sets the same variables for
itself before numpy is loaded (:func:`one_thread`; nothing the CLI process computes itself is
large enough to gain from more threads).

This module imports nothing but :mod:`os`: it runs before numpy.
"""
from __future__ import annotations

import os

__all__ = ["ONE_THREAD_ENV", "one_thread"]

ONE_THREAD_ENV = {var: "1" for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                       "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS",
                                       "NUMBA_NUM_THREADS")}


def one_thread() -> None:
    """Ask for one BLAS/OpenMP thread in this process, where the environment does not say otherwise.

    Takes effect only if numpy is not loaded yet.  A variable the user set is kept: then the
    process may run more threads, and its workers are started as fresh interpreters instead of
    forked (:func:`pipeline.backends.fork_safe` sees the threads)."""
    for var, value in ONE_THREAD_ENV.items():
        os.environ.setdefault(var, value)
