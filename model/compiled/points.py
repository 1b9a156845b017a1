"""The operating points of many states, compiled: :func:`model.kernels.frame_point` in a loop.

The one way arrays of outputs are computed (:func:`model.system.operating_points`: the output frame
of both solvers, the steady curves, the metrics' dense samples), so they are the integrated
equations themselves.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .kernels_jit import (KERNELS_DIGEST, _borrowed, _k_at_temperature, _k_frame_point, _k_frame_point_chamber,
                          _k_frame_point_gallery, _N_FIELDS)

__all__ = ["frame_points"]


def _build_points(kernels_digest: str):
    """The cached entry point; a closure over the sources' digest, so that the cache follows them."""

    @numba.njit(cache=True, error_model="numpy")
    def points(kc, table, speed_rpm, states, temps):
        """kernels.frame_point of each row (kernels.FRAME_POINT_FIELDS order); NaN rows stay NaN.

        ``temps``: the oil temperature of each row [degC], read when the temperature varies."""
        _ = kernels_digest  # noqa: F841
        n = len(speed_rpm)
        res = np.full((n, _N_FIELDS), np.nan)
        table, speed_rpm, states, out = _borrowed(table), _borrowed(speed_rpm), _borrowed(states), _borrowed(res)
        temps = _borrowed(temps)
        nc = 1 if kc.chamber != 0.0 else 0
        # the pressure states given (P2, P_g): the frame point of those states, else the algebraic one
        full = states.shape[1] > 4 and states.shape[1] == 4 + nc + (1 if kc.gallery != 0.0 else 0)
        gallery = full and kc.gallery != 0.0
        chamber = full and nc == 1 and not gallery
        for i in range(n):
            if math.isfinite(speed_rpm[i]) and math.isfinite(states[i, 0]) and math.isfinite(states[i, 2]):
                k_i = _k_at_temperature(temps[i], kc) if kc.oil_varies != 0.0 else kc
                if gallery:
                    r = _k_frame_point_gallery(speed_rpm[i], states[i, 0], states[i, 2],
                                               states[i, 4] if nc == 1 else 0.0, states[i, 4 + nc], table, k_i)
                elif chamber:
                    r = _k_frame_point_chamber(speed_rpm[i], states[i, 0], states[i, 2], states[i, 4], table, k_i)
                else:
                    r = _k_frame_point(speed_rpm[i], states[i, 0], states[i, 2], table, k_i)
                for j in range(_N_FIELDS):
                    out[i, j] = r[j]
        return res

    return points


_points = _build_points(KERNELS_DIGEST)


def frame_points(kc, table, speed_rpm, states, temps):
    """kernels.frame_point of each row of ``states`` (n x 4, or n x 4 + the pressure states of kc's
    layout), at ``speed_rpm`` and (where kc's oil temperature varies) ``temps`` [degC]: an n x
    len(kernels.FRAME_POINT_FIELDS) array; rows with a NaN speed or position stay NaN."""
    return _points(kc, table, speed_rpm, states, temps)
