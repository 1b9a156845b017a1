"""The compiled integrator under its former name: a facade over :mod:`model.compiled`.

The compiled Radau IIA(5) with end stops and profile knots as events now lives in small modules
(:mod:`model.compiled.driver` and the parts its docstring lists); the operating points of many
states in :func:`model.system.operating_points`.  This module only re-exports them for callers of
``model.fast``.
"""
from __future__ import annotations

from .compiled.driver import (_FRACTIONS, _MAX_STEP_S, DEFAULT_OPTIONS, _run, _run_chamber,  # noqa: F401
                              _run_chamber_gallery, _run_gallery, integrate_fast)
from .compiled.equilibria import _equilibria, _jacobian, equilibria, jacobian  # noqa: F401
from .compiled.kernels_jit import KERNELS_DIGEST, _k_static_forces, _stability_cap  # noqa: F401
from .compiled.linalg import _lu_factor, _lu_solve  # noqa: F401
from .compiled.points import _points  # noqa: F401
from .system import operating_points  # noqa: F401

__all__ = ["integrate_fast", "operating_points", "equilibria", "jacobian", "DEFAULT_OPTIONS", "KERNELS_DIGEST"]
