"""The kernels compiled, and the tools every compiled module shares.

* :data:`_K`: numba versions of every function of :mod:`model.kernels`, calling each other (their
  code objects rebound to a namespace of compiled siblings: the physics is not re-implemented);
* the stop rules of :mod:`model.stops`, compiled (the reference solver runs the same functions);
* ``_jit``: how every compiled function is compiled (numpy's error model: a division by zero gives
  inf or NaN, which the step control and the finiteness checks treat as a failed step);
* ``_borrowed``: an array without its reference count (the stepping loop's views);
* :data:`KERNELS_DIGEST`: a digest of the sources that compiled code is made of (the kernels, the
  stop rules and this package).  numba keys a cache entry on the file that defines the function
  only, so the cached entry points are closures over this digest: editing any of those files
  invalidates them.
"""
from __future__ import annotations

import hashlib
import inspect
import math
import types
from pathlib import Path

import numba
import numpy as np
from numba.core import cgutils
from numba.extending import intrinsic

from .. import kernels, stops

__all__ = ["KERNELS_DIGEST"]


def _compiled_kernels() -> dict:
    """numba versions of every function of :mod:`kernels`, calling each other (not the Python ones)."""
    namespace = {"math": math, "np": np, "Constants": kernels.Constants}
    for name, fn in vars(kernels).items():
        if inspect.isfunction(fn) and fn.__module__ == kernels.__name__:
            clone = types.FunctionType(fn.__code__, namespace, name, fn.__defaults__, fn.__closure__)
            namespace[name] = numba.njit(clone, error_model="numpy")
    return namespace


def _sources_digest() -> str:
    """sha256 over the kernels, the stop rules and every module of this package (sorted by name)."""
    digest = hashlib.sha256()
    for path in [Path(kernels.__file__), Path(stops.__file__), *sorted(Path(__file__).parent.glob("*.py"))]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


_K = _compiled_kernels()
_k_rhs = _K["rhs"]
_k_static_forces = _K["static_forces"]
_k_frame_point = _K["frame_point"]
_k_at_temperature = _K["at_temperature"]
_k_rhs_chamber = _K["rhs_chamber"]
_k_static_forces_chamber = _K["static_forces_chamber"]
_k_frame_point_chamber = _K["frame_point_chamber"]
_k_rhs_gallery = _K["rhs_gallery"]
_k_static_forces_gallery = _K["static_forces_gallery"]
_k_frame_point_gallery = _K["frame_point_gallery"]
_N_FIELDS = len(kernels.FRAME_POINT_FIELDS)
KERNELS_DIGEST = _sources_digest()

_jit = numba.njit(cache=False, error_model="numpy")


@intrinsic
def _borrowed(typingctx, arr):
    """The array ``arr`` without its reference count: a view whose meminfo is NULL.

    numba increments and decrements (atomically) the reference count of every array argument
    of every call; in the stepping loop that was ~30 % of a run.  On a view without a meminfo
    both are a NULL test.  Safe only while the owner of the data outlives the view and the view
    never escapes to Python: run() borrows its inputs (held by the caller) and buffers that it
    keeps until its return.
    """
    def codegen(context, builder, signature, args):
        src = context.make_array(signature.args[0])(context, builder, value=args[0])
        dst = context.make_array(signature.return_type)(context, builder)
        for name in ("nitems", "itemsize", "data", "shape", "strides"):
            setattr(dst, name, getattr(src, name))
        dst.meminfo = cgutils.get_null_value(dst.meminfo.type)
        dst.parent = cgutils.get_null_value(dst.parent.type)
        return dst._getvalue()

    return arr(arr), codegen


if numba.config.DISABLE_JIT:  # plain Python (debugging): views need no borrowing
    def _borrowed(arr):  # noqa: F811
        return arr


# the stop semantics of model/stops.py, compiled (the reference solver runs the same functions)
_stability_cap = _jit(stops.stability_cap)
_settled_mode = _jit(stops.settled_mode)
_transition_kind = _jit(stops.transition_kind)
_release_margin = _jit(stops.release_margin)
_event_code = _jit(stops.event_code)
_stop_event_value = _jit(stops.stop_event_value)
_release_event_value = _jit(stops.release_event_value)
