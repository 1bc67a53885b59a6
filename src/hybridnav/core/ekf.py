"""Generic Kalman measurement update on flat buffers: Joseph form with a chi-square innovation gate.

Used by the error-state INS (:mod:`hybridnav.core.ins15`) with the
measurement kernels of :mod:`hybridnav.core.measurements`, and usable by any
filter whose measurement is ``z = H x + v``, ``v ~ N(0, R)``.  Buffers are
row-major: ``x`` (n), ``P`` (n*n), ``z`` (m), ``H`` (m*n), ``R`` (m*m) and
``work`` of at least ``update_work_size(n, m)`` floats; nothing is allocated.
Portable (``math`` and ``hybridnav.core.*`` only), numba-compatible.

References: Groves (2013) section 3.2.2 (Kalman gain and the Joseph form,
eqs. 3.18-3.25); Bucy and Joseph (1968) for the stabilised covariance update;
Bar-Shalom, Li and Kirubarajan (2001) section 5.4 (normalised innovation
squared and its chi-square gate).
"""

import math

from hybridnav.core._jit import jit
from hybridnav.core.linalg import (
    LINALG_OK,
    all_finite,
    cholesky_inplace,
    cholesky_solve_inplace,
    symmetrize_inplace,
)
from hybridnav.core.status import (
    STATUS_BAD_SIZE,
    STATUS_BAD_VARIANCE,
    STATUS_GATE_REJECTED,
    STATUS_NONFINITE_INPUT,
    STATUS_NONFINITE_RESULT,
    STATUS_NOT_POSITIVE_DEFINITE,
    STATUS_OK,
)


@jit
def update_work_size(n, m):
    """Floats of ``work`` needed by :func:`ekf_update` for ``n`` states and ``m`` measurements."""
    return 2 * n * n + 2 * m * n + m * m + m + n


@jit
def ekf_update(x, P, n, z, H, R, m, gate_chi2, joseph, work):
    """:func:`ekf_update_states` on every state: the optimal Kalman update."""
    return ekf_update_states(x, P, n, z, H, R, m, gate_chi2, joseph, work, work, 0)


@jit
def ekf_update_states(x, P, n, z, H, R, m, gate_chi2, joseph, work, gain_proj, project):
    """Kalman update ``x += K (z - H x)`` with the Joseph-form covariance, gated on the NIS.

    The one measurement update of the package: the error-state INS and the seed's 9-state
    filter (both models) call it.  With ``project`` 1 the correction is restricted to the range of
    the projector ``Pi = gain_proj``: the gain formed, ``K`` becomes ``Pi K``, so a state (or a
    direction in the state space) outside that range keeps its estimate and its covariance, its
    cross-covariances following from the Joseph form (a "consider" update; the strapdown INS's ZUPT
    before the heading, docs/results.md).  ``project`` 0: the Kalman update, :func:`ekf_update`.

    ``nu = z - H x``; ``S = H P H^T + R``; ``NIS = nu^T S^-1 nu``.  When
    ``gate_chi2 > 0`` and ``NIS > gate_chi2`` the update is rejected and
    nothing changes.  Otherwise ``K = P H^T S^-1`` (through a Cholesky
    factorisation of ``S``), ``x += K nu`` and
    ``P = (I - K H) P (I - K H)^T + K R K^T`` (Joseph form, positive
    semi-definite for any gain), exactly symmetrised; with ``joseph`` 0 the
    standard form ``P = (I - K H) P`` instead, neither ``S`` nor ``P``
    symmetrised (the seed's update, section 4.1.3).  Zero entries of ``H``
    are skipped (most measurements touch a few states).

    Parameters
    ----------
    x : buffer (n), updated in place.
    P : buffer (n*n), updated in place.
    n : int
    z : buffer (m), measurement.
    H : buffer (m*n), row-major.
    R : buffer (m*m), measurement covariance (symmetric positive definite).
    m : int, ``1 <= m <= n``.
    gate_chi2 : float, NIS threshold; <= 0 disables the gate.
    joseph : int, 1 for the Joseph form (exactly symmetric ``P``), 0 for the standard form.
    work : buffer of at least ``update_work_size(n, m)``.
    gain_proj : buffer (n*n), row-major, read when ``project`` is 1: the projector ``Pi`` (any
        matrix: a diagonal of 0 and 1 keeps a set of states, ``u u^T`` on a block keeps the block's
        direction ``u``).
    project : int, 1 to apply ``gain_proj`` (needs ``joseph`` 1: the standard form holds for the
        optimal gain only), 0 for the optimal gain.

    Returns
    -------
    (status, nis) : int status (``STATUS_OK``, ``STATUS_GATE_REJECTED`` or an
        error), and the NIS (``-1.0`` when it could not be computed).
        ``x`` and ``P`` are unchanged unless the status is ``STATUS_OK``.
    """
    if m < 1 or n < 1 or m > n:
        return STATUS_BAD_SIZE, -1.0
    if project != 0 and (project != 1 or joseph != 1):
        return STATUS_BAD_SIZE, -1.0
    if not all_finite(z, 0, m) or not all_finite(H, 0, m * n) or not all_finite(R, 0, m * m):
        return STATUS_NONFINITE_INPUT, -1.0
    for a in range(m):
        if not R[a * m + a] > 0.0:
            return STATUS_BAD_VARIANCE, -1.0
    w_a = 0
    w_b = n * n
    w_hp = 2 * n * n
    w_kt = w_hp + m * n
    w_s = w_kt + m * n
    w_nu = w_s + m * m
    w_x = w_nu + m
    # H P and innovation
    for a in range(m):
        s = z[a]
        for j in range(n):
            work[w_hp + a * n + j] = 0.0
        for k in range(n):
            h = H[a * n + k]
            if h != 0.0:
                s -= h * x[k]
                for j in range(n):
                    work[w_hp + a * n + j] += h * P[k * n + j]
        work[w_nu + a] = s
        for j in range(n):
            work[w_kt + a * n + j] = work[w_hp + a * n + j]
    # S = (H P) H^T + R
    for a in range(m):
        for b in range(m):
            s = R[a * m + b]
            for k in range(n):
                h = H[b * n + k]
                if h != 0.0:
                    s += work[w_hp + a * n + k] * h
            work[w_s + a * m + b] = s
    if joseph == 1:
        symmetrize_inplace(work, w_s, m)
    if cholesky_inplace(work, w_s, m) != LINALG_OK:
        return STATUS_NOT_POSITIVE_DEFINITE, -1.0
    # NIS = |L^-1 nu|^2 (forward substitution only)
    nis = 0.0
    for a in range(m):
        s = work[w_nu + a]
        for b in range(a):
            s -= work[w_s + a * m + b] * work[w_x + b]
        y = s / work[w_s + a * m + a]
        work[w_x + a] = y  # scratch: w_x holds n >= m floats
        nis += y * y
    if gate_chi2 > 0.0 and nis > gate_chi2:
        return STATUS_GATE_REJECTED, nis
    # K^T = S^-1 H P
    cholesky_solve_inplace(work, w_s, m, work, w_kt, n)
    if project == 1:
        # K <- Pi K: the correction within the projector's range (outside it the states are
        # "considered": estimate and covariance kept; the Joseph form below holds for any gain).
        # Column by column of K (a row of K^T), through w_a, which is free until (I - K H) P
        for a in range(m):
            for i in range(n):
                s = 0.0
                for j in range(n):
                    p = gain_proj[i * n + j]
                    if p != 0.0:
                        s += p * work[w_kt + a * n + j]
                work[w_a + i] = s
            for i in range(n):
                work[w_kt + a * n + i] = work[w_a + i]
    for i in range(n):
        s = x[i]
        for a in range(m):
            s += work[w_kt + a * n + i] * work[w_nu + a]
        work[w_x + i] = s
    # A = (I - K H) P = P - K (H P)
    for i in range(n):
        for j in range(n):
            s = P[i * n + j]
            for a in range(m):
                s -= work[w_kt + a * n + i] * work[w_hp + a * n + j]
            work[w_a + i * n + j] = s
    if joseph == 1:
        # B = A (I - K H)^T + K R K^T = A - (A H^T) K^T + K R K^T
        for i in range(n):
            for j in range(n):
                work[w_b + i * n + j] = work[w_a + i * n + j]
        for a in range(m):
            for i in range(n):
                ah = 0.0
                for k in range(n):
                    h = H[a * n + k]
                    if h != 0.0:
                        ah += work[w_a + i * n + k] * h
                if ah != 0.0:
                    for j in range(n):
                        work[w_b + i * n + j] -= ah * work[w_kt + a * n + j]
        for a in range(m):
            for b in range(m):
                r = R[a * m + b]
                if r != 0.0:
                    for i in range(n):
                        kr = work[w_kt + a * n + i] * r
                        for j in range(n):
                            work[w_b + i * n + j] += kr * work[w_kt + b * n + j]
        symmetrize_inplace(work, w_b, n)
    else:
        # standard form: B = A
        for k in range(n * n):
            work[w_b + k] = work[w_a + k]
    if not all_finite(work, w_x, n) or not all_finite(work, w_b, n * n):
        return STATUS_NONFINITE_RESULT, nis
    for i in range(n):
        x[i] = work[w_x + i]
    for k in range(n * n):
        P[k] = work[w_b + k]
    return STATUS_OK, nis


def _chi2_cdf_int(x, dof):
    """Chi-square CDF for an integer ``dof`` in closed form (Abramowitz and Stegun 26.4.4-26.4.5)."""
    if x <= 0.0:
        return 0.0
    if dof % 2 == 0:
        # 1 - exp(-x/2) sum_{j < dof/2} (x/2)^j / j!
        t = 1.0
        s = 1.0
        for j in range(1, dof // 2):
            t *= 0.5 * x / j
            s += t
        return 1.0 - math.exp(-0.5 * x) * s
    # odd: 2 Phi(sqrt x) - 1 - sqrt(2x/pi) exp(-x/2) sum_{j=1}^{(dof-1)/2} x^(j-1)/(1*3*...*(2j-1))
    r = math.sqrt(x)
    p = math.erf(r / math.sqrt(2.0))
    t = 1.0
    s = 0.0
    for j in range(1, (dof - 1) // 2 + 1):
        if j > 1:
            t *= x / (2 * j - 1)
        s += t
    return p - math.sqrt(2.0 * x / math.pi) * math.exp(-0.5 * x) * s


def chi2_quantile_int(prob, dof):
    """Chi-square quantile for an integer ``dof >= 1`` by bisection of the closed-form CDF.

    Exact to ~1e-10 relative (the CDF is evaluated in closed form, not
    approximated); for gates, not for very large ``dof`` (terms grow as
    ``x^(dof/2)``; fine to ``dof`` ~ 100).  Host-side helper (not jitted).
    """
    if not 0.0 < prob < 1.0:
        raise ValueError("chi2_quantile_int: prob must be in (0, 1), got %r" % (prob,))
    if int(dof) != dof or dof < 1:
        raise ValueError("chi2_quantile_int: dof must be an integer >= 1, got %r" % (dof,))
    dof = int(dof)
    lo = 0.0
    hi = float(dof) + 10.0
    while _chi2_cdf_int(hi, dof) < prob:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _chi2_cdf_int(mid, dof) < prob:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)
