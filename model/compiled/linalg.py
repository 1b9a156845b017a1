"""Small dense linear algebra of the compiled Radau: in-place LU with partial pivoting and its solve."""
from __future__ import annotations

from .kernels_jit import _jit


@_jit
def _lu_factor(a, piv):
    """In-place LU with partial pivoting of a small square matrix (real or complex)."""
    n = a.shape[0]
    for k in range(n):
        p, amax = k, abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > amax:
                p, amax = i, abs(a[i, k])
        piv[k] = p
        if p != k:
            for j in range(n):
                a[k, j], a[p, j] = a[p, j], a[k, j]
        if a[k, k] != 0:
            for i in range(k + 1, n):
                a[i, k] = a[i, k] / a[k, k]
                for j in range(k + 1, n):
                    a[i, j] -= a[i, k] * a[k, j]


@_jit
def _lu_solve(a, piv, b):
    """Solve in place for b with the factors of :func:`_lu_factor`."""
    n = a.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        for j in range(i):
            b[i] -= a[i, j] * b[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            b[i] -= a[i, j] * b[j]
        b[i] = b[i] / a[i, i]
