"""The compiled solver and the compiled loops over the kernels (numba), one module per part.

Bottom to top: ``kernels_jit`` (the kernels and stop rules compiled, the shared tools), ``linalg``
(LU), ``points`` (operating points of many states) and ``equilibria`` (static equilibria, the
stability Jacobian) -- below :mod:`model.system`, which uses the points -- then ``radau`` (one
step), ``events`` (event functions, roots, stop transitions) and ``driver`` (the whole run:
:func:`model.compiled.driver.integrate_fast`), above :mod:`model.integration`.  This package
imports none of its modules, so that a layer below the driver can import its own part alone.
"""
