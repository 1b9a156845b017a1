"""What the zygote (:mod:`pipeline.zygote`) loads before it forks the study's workers.

Imported once, in the zygote, when it starts: the modules a worker runs (pandas, pyarrow, the
pipeline's worker and the model), numba's first-use initialisation, and the compiled code of
the fast solver, the operating points and the metrics, loaded from numba's cache by a 50 ms
constant-speed run of :data:`WARM_PUMP` (never compiled here: :func:`model.precompile.indexed`).  The run's result is thrown away; it only serves to have the code loaded, and
a failure here (of any kind) only means that the workers load it themselves.  A study whose pump
has the compressible spring chamber or the gallery volume has another compiled solver, which its
workers still load on their warm-up (:func:`pipeline.backends._warm_worker`).

Python's garbage collector is off during the preload (there is little garbage to find among the
modules it loads, and each full pass over them delays the zygote's way to being ready), and
what the preload made is then frozen (:func:`gc.freeze`): a worker forked from the
zygote never traverses it (loky collects all generations after a worker's first call, to
measure its memory: otherwise between the worker's warm-up and its first run).

Ctrl-C during the preload must not end the zygote with a traceback on the terminal: the command
itself handles it.  So SIGINT is ignored here, and the workers forked from the zygote inherit
that; the command stops them itself (:func:`pipeline.backends._stop`).
"""
from __future__ import annotations

import gc
import os
import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)
gc.disable()   # the preload makes many lasting objects: Python's collector would traverse them again and again

# a representative 4-state pump (configs/pumps/reference.yaml's values): the warm-up loads the
# compiled code of its layout; its numbers do not matter
from model.precompile import WARM_PUMP, indexed, warm_run  # noqa: E402 - a light module: no numba, no numpy


def warm_up() -> bool:
    """Load what a worker's first run needs; returns whether the warm-up run ran and succeeded
    (False also where the compiled code is not in numba's cache: the workers then compile what
    their study needs, as they would without the zygote)."""
    try:
        import numpy as np

        from model import fast, metrics
        from model.params import pump_from_dict

        from . import backends, batches, worker  # noqa: F401 - a worker's modules

        # never compiled here (minutes after an install or a change of the kernels, which a study
        # of the reference solver, say, should not wait for): the workers then compile it
        if not indexed(fast._run, fast._points):
            return False
        result = warm_run(pump_from_dict(WARM_PUMP, "model.precompile.WARM_PUMP"))
        metrics._swings(np.zeros(3), 1.0)            # compiled on first use
        writer = batches.BatchWriter()               # the Parquet writer's first use
        writer.add(batches.BatchEntry({"run_id": "warm-up"}, result.timeseries))
        writer.finish()
        return bool(result.success)
    except BaseException:   # noqa: BLE001 - see the module docstring
        return False


WARMED = warm_up()
gc.freeze()    # the workers forked from here never traverse what the preload made (nor copy its pages for it)
gc.enable()
