"""Small dense linear algebra on flat row-major buffers (no allocation).

Only what the filter kernels need: an in-place Cholesky factorisation of a
symmetric positive-definite ``n x n`` matrix (``n <= 6`` in practice, any size
works), the matching multi-right-hand-side solve, and an exact symmetrisation.
Buffers are indexed ``a[a0 + i*n + j]``: every function takes the offset
``a0`` of its matrix inside a larger work buffer, because slicing an
``array('d')`` copies under MicroPython.  Buffers may be numpy arrays,
``array('d')`` or lists.  Portable (math only); kernels are numba-compatible and return an
int status instead of raising.

References: Golub and Van Loan (2013) "Matrix Computations", 4th ed.,
algorithm 4.2.1 (Cholesky, gaxpy form) and section 3.1 (triangular solves).
"""

import math

from hybridnav.core._jit import jit
from hybridnav.core.status import STATUS_NOT_POSITIVE_DEFINITE, STATUS_OK

# the status codes of this module: those of the one table (hybridnav.core.status)
LINALG_OK = STATUS_OK
LINALG_NOT_POSITIVE_DEFINITE = STATUS_NOT_POSITIVE_DEFINITE


@jit
def cholesky_inplace(a, a0, n):
    """Overwrite the lower triangle of ``a`` with ``L`` where ``A = L L^T``.

    Golub and Van Loan algorithm 4.2.1.  Only the lower triangle of ``a`` is
    read; the strict upper triangle is set to zero so that ``a`` holds ``L``
    exactly afterwards.

    Parameters
    ----------
    a : flat buffer holding the ``n*n`` row-major symmetric positive-definite
        matrix from index ``a0``.
    a0 : int, offset of the matrix in ``a``.
    n : int, matrix size.

    Returns
    -------
    int
        ``LINALG_OK`` (0), or ``LINALG_NOT_POSITIVE_DEFINITE`` (2) when a pivot
        is not strictly positive or not finite (``a`` is then partly
        overwritten and must not be used).
    """
    for j in range(n):
        d = a[a0 + j * n + j]
        for k in range(j):
            d -= a[a0 + j * n + k] * a[a0 + j * n + k]
        # "not d > 0" also catches NaN
        if not d > 0.0 or math.isinf(d):
            return LINALG_NOT_POSITIVE_DEFINITE
        ljj = math.sqrt(d)
        a[a0 + j * n + j] = ljj
        for i in range(j + 1, n):
            s = a[a0 + i * n + j]
            for k in range(j):
                s -= a[a0 + i * n + k] * a[a0 + j * n + k]
            a[a0 + i * n + j] = s / ljj
        for k in range(j + 1, n):
            a[a0 + j * n + k] = 0.0
    return LINALG_OK


@jit
def cholesky_solve_inplace(l_factor, l0, n, b, b0, ncols):
    """Solve ``(L L^T) X = B`` in place: ``b`` (``n x ncols``, row-major) becomes ``X``.

    Forward substitution with ``L`` then back substitution with ``L^T``
    (Golub and Van Loan section 3.1), one column of ``B`` at a time.

    Parameters
    ----------
    l_factor : buffer holding ``L`` from :func:`cholesky_inplace` at offset ``l0``.
    l0 : int
    n : int
    b : buffer holding ``B`` (``n x ncols``) at offset ``b0``; overwritten with ``X``.
    b0 : int
    ncols : int
    """
    for c in range(ncols):
        # L z = b
        for i in range(n):
            s = b[b0 + i * ncols + c]
            for k in range(i):
                s -= l_factor[l0 + i * n + k] * b[b0 + k * ncols + c]
            b[b0 + i * ncols + c] = s / l_factor[l0 + i * n + i]
        # L^T x = z
        for i in range(n - 1, -1, -1):
            s = b[b0 + i * ncols + c]
            for k in range(i + 1, n):
                s -= l_factor[l0 + k * n + i] * b[b0 + k * ncols + c]
            b[b0 + i * ncols + c] = s / l_factor[l0 + i * n + i]


@jit
def symmetrize_inplace(a, a0, n):
    """Replace ``a`` by ``(A + A^T)/2``; the result is exactly symmetric.

    Both mirrored entries receive the same rounded value because floating
    addition is commutative.
    """
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.5 * (a[a0 + i * n + j] + a[a0 + j * n + i])
            a[a0 + i * n + j] = s
            a[a0 + j * n + i] = s


@jit
def all_finite(a, a0, n):
    """True when the ``n`` entries of ``a`` from index ``a0`` are all finite."""
    isfinite = math.isfinite  # a local: under MicroPython the module lookup per element costs as much as the test
    for i in range(a0, a0 + n):
        if not isfinite(a[i]):
            return False
    return True
