"""One BLAS/OpenMP thread for every process that runs a study's runs.

OpenBLAS results differ in the last bits with its thread count, the adaptive stepper amplifies
that (~1e-9 relative in the metrics), and results must not depend on ``--jobs`` or the machine:
so every worker runs its BLAS/OpenMP pools with one thread.  A worker gets :data:`ONE_THREAD_ENV`
in its environment when its pool starts it (loky's ``env=``, a Dask cluster's ``env=``), before
numpy loads; the study's own process is left as the user's environment says.
"""
from __future__ import annotations

__all__ = ["ONE_THREAD_ENV"]

ONE_THREAD_ENV = {var: "1" for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                       "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS",
                                       "NUMBA_NUM_THREADS")}
