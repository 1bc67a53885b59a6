"""Rauch-Tung-Striebel backward pass on flat buffers, for the closed-loop error-state INS.

For a closed-loop error-state filter (:mod:`hybridnav.core.ins15`) the
filtered error after feedback is zero at every stored epoch, and so is the
predicted error.  Stored per epoch ``k``: the nominal state after feedback
``x_f(k)``, the covariances ``P_p(k)`` (before the updates of epoch ``k``) and
``P_f(k)`` (after), the transition ``Phi(k, k-1)`` accumulated since the
previous epoch, and ``u(k)``, the error injected by the updates at ``k``
(so ``x_f(k) = x_p(k) + u(k)``).  With ``ds(k)`` the smoothed error relative to
``x_f(k)`` the RTS recursion (Rauch, Tung and Striebel 1965; Groves 2013
eqs. 3.74-3.75) becomes

    ``e = ds(k+1) + u(k+1)``            (smoothed minus predicted at k+1)
    ``A = P_f(k) Phi(k+1)^T P_p(k+1)^-1``
    ``ds(k) = A e``
    ``P_s(k) = P_f(k) + A (P_s(k+1) - P_p(k+1)) A^T``

starting from ``ds(N) = 0``, ``P_s(N) = P_f(N)``.  The smoothed state is
``x_f(k)`` with ``ds(k)`` injected (:func:`hybridnav.core.ins15.inject_error`).
Portable (``math`` and ``hybridnav.core.*`` only), numba-compatible, no allocation.
"""

from hybridnav.core._jit import jit
from hybridnav.core.linalg import LINALG_OK, all_finite, cholesky_inplace, cholesky_solve_inplace, symmetrize_inplace

from hybridnav.core.status import STATUS_NONFINITE_RESULT, STATUS_NOT_POSITIVE_DEFINITE, STATUS_OK


@jit
def rts_work_size(n):
    """Floats of ``work`` needed by :func:`rts_backward_step`."""
    return 3 * n * n


@jit
def rts_backward_step(P_f, P_p_next, phi_next, P_s_next, e_next, n, dx_s, P_s, work):
    """One RTS backward step (module docstring): fills ``dx_s`` (n) and ``P_s`` (n*n).

    Parameters
    ----------
    P_f : buffer (n*n), filtered covariance at ``k``.
    P_p_next : buffer (n*n), predicted covariance at ``k+1``.
    phi_next : buffer (n*n), transition from ``k`` to ``k+1``.
    P_s_next : buffer (n*n), smoothed covariance at ``k+1``.
    e_next : buffer (n), ``ds(k+1) + u(k+1)``.
    n : int
    dx_s, P_s : output buffers (n) and (n*n).
    work : buffer of at least ``rts_work_size(n)``.

    Returns
    -------
    int status (``STATUS_OK``, or ``STATUS_NOT_POSITIVE_DEFINITE`` when
    ``P_p_next`` cannot be factorised); outputs are only written on success.
    """
    nn = n * n
    w_l = 0
    w_ct = nn
    w_e = 2 * nn
    for k in range(nn):
        work[w_l + k] = P_p_next[k]
    symmetrize_inplace(work, w_l, n)
    if cholesky_inplace(work, w_l, n) != LINALG_OK:
        return STATUS_NOT_POSITIVE_DEFINITE
    # A^T = P_p^-1 Phi P_f  (P_p, P_f symmetric)
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                f = phi_next[i * n + k]
                if f != 0.0:
                    s += f * P_f[k * n + j]
            work[w_ct + i * n + j] = s
    cholesky_solve_inplace(work, w_l, n, work, w_ct, n)
    # E = (P_s_next - P_p_next) A^T
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += (P_s_next[i * n + k] - P_p_next[i * n + k]) * work[w_ct + k * n + j]
            work[w_e + i * n + j] = s
    # P_s = P_f + A E, with A[i, k] = A^T[k, i]; reuse the L block for the result
    for i in range(n):
        for j in range(n):
            s = P_f[i * n + j]
            for k in range(n):
                s += work[w_ct + k * n + i] * work[w_e + k * n + j]
            work[w_l + i * n + j] = s
    symmetrize_inplace(work, w_l, n)
    if not all_finite(work, w_l, nn):
        return STATUS_NONFINITE_RESULT
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += work[w_ct + k * n + i] * e_next[k]
        dx_s[i] = s
    for k in range(nn):
        P_s[k] = work[w_l + k]
    return STATUS_OK
