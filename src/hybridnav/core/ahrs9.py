"""The seed thesis' 9-state EKF with attitude from the IMU's AHRS: faithful and corrected kernels.

THESIS.md section 4 (seed sections 4.1.2-4.1.3).  Attitude is not estimated:
each prediction takes the AHRS Euler angles as an input.  Two models:

``faithful``
    The seed to the letter, in double precision only: state
    ``[lat_rad, lon_rad, h_m, vN, vE, vD, b1, b2, b3]``, the seed's printed
    DCM (:func:`hybridnav.core.rotation.dcm_thesis`), the semi-axes as radii
    (``R_ew = a``, ``R_ns = b``), the linear discrete prediction with
    ``g = 9.81``, a per-step ``Q`` and the standard-form update.
``corrected`` (the default of the host wrapper)
    State ``[n_m, e_m, d_m, vN, vE, vD, b1, b2, b3]`` where ``(n, e, d)`` is
    the curvilinear offset about an origin ``(lat0, lon0, h0)`` held by the
    caller (:func:`hybridnav.core.frames.curvilinear_offset_from_geodetic`);
    standard ZYX ``C_nb``, WGS84 radii of curvature, normal gravity and the
    textbook NED velocity equation with Coriolis and transport-rate terms
    (Groves 2013 section 5.4.3), process noise from spectral densities, and the
    Joseph-form update.

In both the bias is an accelerometer bias in body axes entering as in the
seed, ``f_true = f_meas - b`` (``F[3:6, 6:9] = -C_nb dt``).

The GNSS measurement (:func:`gnss_measurement`) fills ``(z, H, R)`` for the one update of the
package, :func:`hybridnav.core.ekf.ekf_update`: position and velocity in one batch over the
measured rows of ``H = [I6 | 0]`` (a fix without velocity, or without the faithful model's
pseudo ``vD``, has fewer rows), not sequential scalar updates, so the faithful model performs
exactly the seed's single matrix update (``ekf_update`` with ``joseph`` 0, the standard form;
the corrected model with ``joseph`` 1).

Buffers are flat and row-major: ``x`` (9), ``P`` (81, ``P[i*9 + j]``) and a
caller-provided ``work`` buffer of at least ``WORK_SIZE`` floats; nothing is
allocated per step.  Kernels return an int status (``STATUS_*``) and leave
``x`` and ``P`` untouched unless it is ``STATUS_OK``: non-finite input or a
non-finite result is never written into the state.  Portable (``math`` and
``hybridnav.core.*`` only), numba-compatible; conventions in :mod:`hybridnav`.
"""

import math

from hybridnav.core._jit import jit
from hybridnav.core.constants import WGS84_A_M, WGS84_F, WGS84_M, WGS84_OMEGA_IE_RADPS
from hybridnav.core.earth import earth_rate_n, normal_gravity, radii_of_curvature, transport_rate_n
from hybridnav.core.frames import (
    curvilinear_offset_from_geodetic,
    curvilinear_offset_rate,
    geodetic_from_curvilinear_offset,
)
from hybridnav.core.linalg import all_finite
from hybridnav.core.rotation import dcm_about_down, dcm_from_euler, dcm_thesis, mat3_mul
from hybridnav.core.status import (
    STATUS_BAD_DT,
    STATUS_BAD_VARIANCE,
    STATUS_NONFINITE_INPUT,
    STATUS_NONFINITE_RESULT,
    STATUS_OK,
)

# ---------------------------------------------------------------------------
# State layout (declared once; nothing else uses bare indices)
# ---------------------------------------------------------------------------
POS0 = 0  # faithful: lat_rad, lon_rad, h_m; corrected: north_m, east_m, down_m
VEL0 = 3  # vN, vE, vD [m/s]
BIAS0 = 6  # accelerometer bias in body axes [m/s^2]
N_STATE = 9
N_MEAS = 6  # GNSS measurement: the position triple and the NED velocity, H = [I6 | 0]
# _propagate_faithful, _propagate_corrected, _copy_new_state and the F and Q part of corrected_predict
# are written out for exactly this layout (rows of nine, literal offsets such as P[54] =
# P[BIAS0 * N_STATE]): a layout change means rewriting them.

# ---------------------------------------------------------------------------
# Work buffer layout (offsets into ``work``)
# ---------------------------------------------------------------------------
_NN = N_STATE * N_STATE
W_A = 0  # 81: Fd P, or (I - KH) P
W_B = W_A + _NN  # 81: the new P before it is committed
W_F = W_B + _NN  # 81: the discrete F (Fd = I + F)
W_X = W_F + _NN  # 9: the new x before it is committed
W_C = W_X + N_STATE  # 9: dcm (faithful: R_dec DCM dt; corrected: C_nb)
WORK_SIZE = W_C + 9
# the measurement update (core/ekf.py ekf_update) takes its own work buffer:
# ekf.update_work_size(N_STATE, N_MEAS) floats

# The seed's constants (THESIS.md section 4)
THESIS_Q_VEL_VAR_PER_STEP = 0.18 * 0.18  # [(m/s)^2 per step], 50 Hz
THESIS_Q_BIAS_VAR_PER_STEP = 1e-8  # [(m/s^2)^2 per step]
THESIS_DT_S = 0.02  # the IMU period the seed's per-step Q belongs to (50 Hz)


@jit
def _propagate_faithful(P, work):
    """``work[W_B] = Fd P Fd^T`` for the faithful model's ``F`` at ``work[W_F]`` (full product).

    Only the known non-zeros of ``F`` are read: ``F[i, 3+i]`` (position rows)
    and ``F[3:6, 6:9]`` (velocity rows, bias columns); nothing else needs to be
    zero in the work buffer.  Row ``i`` of ``A = Fd P`` is formed in locals
    (``A[i, j] = P[i, j] + sum_k F[i, k] P[k, j]``), then row ``i`` of
    ``B = A Fd^T`` (``B[i, j] = A[i, j] + sum_k A[i, k] F[j, k]``); every sum
    runs over ``k`` ascending.  The fixed-size rows are written out and the
    offsets hoisted because an interpreter (MicroPython on a microcontroller)
    pays per index expression, per loop iteration and per stored float; numba
    compiles this form as well as the loops.
    """
    n = N_STATE
    wb = W_B
    wf = W_F
    fp0 = work[wf + (POS0 + 0) * n + VEL0 + 0]
    fp1 = work[wf + (POS0 + 1) * n + VEL0 + 1]
    fp2 = work[wf + (POS0 + 2) * n + VEL0 + 2]
    r3 = wf + VEL0 * n + BIAS0
    r4 = r3 + n
    r5 = r4 + n
    f36 = work[r3]
    f37 = work[r3 + 1]
    f38 = work[r3 + 2]
    f46 = work[r4]
    f47 = work[r4 + 1]
    f48 = work[r4 + 2]
    f56 = work[r5]
    f57 = work[r5 + 1]
    f58 = work[r5 + 2]
    for i in range(n):
        if i < VEL0:
            # position row: A[i] = P[i] + F[i, 3+i] P[3+i]
            f = work[wf + i * n + VEL0 + i]
            rp = i * n
            rv = (VEL0 + i) * n
            a0 = P[rp] + f * P[rv]
            a1 = P[rp + 1] + f * P[rv + 1]
            a2 = P[rp + 2] + f * P[rv + 2]
            a3 = P[rp + 3] + f * P[rv + 3]
            a4 = P[rp + 4] + f * P[rv + 4]
            a5 = P[rp + 5] + f * P[rv + 5]
            a6 = P[rp + 6] + f * P[rv + 6]
            a7 = P[rp + 7] + f * P[rv + 7]
            a8 = P[rp + 8] + f * P[rv + 8]
        elif i < BIAS0:
            # velocity row: A[i] = P[i] + F[i, 6:9] P[6:9] (P[54 + j] is P[BIAS0 * N_STATE + j] ...)
            ri = i * n
            rf = wf + ri + BIAS0
            g6 = work[rf]
            g7 = work[rf + 1]
            g8 = work[rf + 2]
            a0 = P[ri] + g6 * P[54] + g7 * P[63] + g8 * P[72]
            a1 = P[ri + 1] + g6 * P[55] + g7 * P[64] + g8 * P[73]
            a2 = P[ri + 2] + g6 * P[56] + g7 * P[65] + g8 * P[74]
            a3 = P[ri + 3] + g6 * P[57] + g7 * P[66] + g8 * P[75]
            a4 = P[ri + 4] + g6 * P[58] + g7 * P[67] + g8 * P[76]
            a5 = P[ri + 5] + g6 * P[59] + g7 * P[68] + g8 * P[77]
            a6 = P[ri + 6] + g6 * P[60] + g7 * P[69] + g8 * P[78]
            a7 = P[ri + 7] + g6 * P[61] + g7 * P[70] + g8 * P[79]
            a8 = P[ri + 8] + g6 * P[62] + g7 * P[71] + g8 * P[80]
        else:
            # bias row: A[i] = P[i]
            ri = i * n
            a0 = P[ri]
            a1 = P[ri + 1]
            a2 = P[ri + 2]
            a3 = P[ri + 3]
            a4 = P[ri + 4]
            a5 = P[ri + 5]
            a6 = P[ri + 6]
            a7 = P[ri + 7]
            a8 = P[ri + 8]
        rb = wb + i * n
        work[rb] = a0 + a3 * fp0
        work[rb + 1] = a1 + a4 * fp1
        work[rb + 2] = a2 + a5 * fp2
        work[rb + 3] = a3 + a6 * f36 + a7 * f37 + a8 * f38
        work[rb + 4] = a4 + a6 * f46 + a7 * f47 + a8 * f48
        work[rb + 5] = a5 + a6 * f56 + a7 * f57 + a8 * f58
        work[rb + 6] = a6
        work[rb + 7] = a7
        work[rb + 8] = a8


@jit
def _propagate_corrected(P, work, q_nn, q_ee, q_dd, q_nv, q_ev, q_dv, q_vv, q_bb):
    """``work[W_B] = Fd P Fd^T + Q`` for the corrected model's ``F`` at ``work[W_F]``, exactly symmetric.

    The covariance propagation of the Kalman filter (Groves 2013 section 3.2.2).  ``Q`` is
    given by its non-zeros: ``q_nn, q_ee, q_dd`` the position variances, ``q_nv, q_ev, q_dv``
    the position/velocity covariances (north/vN, east/vE, down/vD), ``q_vv`` each velocity
    variance and ``q_bb`` each bias variance; each is added to its entry of the propagated
    product (``(Fd P Fd^T)[i, j] + Q[i, j]``, the same rounding as adding ``Q`` afterwards).

    Returns ``z``, the sum of ``B[i, j] * 0.0`` over the upper triangle: ``0.0`` when every entry
    of the new covariance is finite and NaN otherwise (``inf * 0`` and ``nan * 0`` are NaN and NaN
    survives the sum); formed from the values in hand, it replaces a second pass over the 81
    stored entries (the lower triangle holds the same values).

    Known non-zeros of ``F``: ``F[i, 3+i]`` (position rows) and, in the
    velocity rows, columns 2..8 (the down-position column holds the gravity
    gradient of the vD row; the structural zeros ``F[3, 2]``, ``F[4, 2]`` and
    ``F[5, 5]`` are read too, so the caller writes them; columns 0 and 1 are
    not read).  As :func:`_propagate_faithful`,
    ``A[i, j] = P[i, j] + sum_k F[i, k] P[k, j]`` and
    ``B[i, j] = A[i, j] + sum_k A[i, k] F[j, k]`` with every sum over ``k``
    ascending, but only the upper triangle of ``B`` (``j >= i``) is formed and
    mirrored into the lower one, so only the ``A`` entries it reads are formed.

    Written out in straight lines, for two reasons.  An interpreter
    (MicroPython) pays per float operation (each result is a new heap object),
    per buffer read and per loop iteration: the velocity rows of ``A`` are
    formed column by column so that each ``P[k, j]`` is read once for the three
    rows, and nothing below the diagonal is computed.  And numba indexes a tuple
    at run time only when its elements share one type: no row tuple is built,
    so the kernel compiles over float32 buffers as over float64 ones.  The
    arithmetic (operands and order) is the loop form's, to the bit.
    """
    n = N_STATE
    wb = W_B
    wf = W_F
    fp0 = work[wf + (POS0 + 0) * n + VEL0 + 0]
    fp1 = work[wf + (POS0 + 1) * n + VEL0 + 1]
    fp2 = work[wf + (POS0 + 2) * n + VEL0 + 2]
    r3 = wf + VEL0 * n
    r4 = r3 + n
    r5 = r4 + n
    f32 = work[r3 + 2]
    f33 = work[r3 + 3]
    f34 = work[r3 + 4]
    f35 = work[r3 + 5]
    f36 = work[r3 + 6]
    f37 = work[r3 + 7]
    f38 = work[r3 + 8]
    f42 = work[r4 + 2]
    f43 = work[r4 + 3]
    f44 = work[r4 + 4]
    f45 = work[r4 + 5]
    f46 = work[r4 + 6]
    f47 = work[r4 + 7]
    f48 = work[r4 + 8]
    f52 = work[r5 + 2]
    f53 = work[r5 + 3]
    f54 = work[r5 + 4]
    f55 = work[r5 + 5]
    f56 = work[r5 + 6]
    f57 = work[r5 + 7]
    f58 = work[r5 + 8]
    z = 0.0
    # row 0 (position): A[0, j] = P[0, j] + F[0, 3] P[3, j] for j >= 0
    f = work[wf + 3]
    a0 = P[0] + f * P[27]
    a1 = P[1] + f * P[28]
    a2 = P[2] + f * P[29]
    a3 = P[3] + f * P[30]
    a4 = P[4] + f * P[31]
    a5 = P[5] + f * P[32]
    a6 = P[6] + f * P[33]
    a7 = P[7] + f * P[34]
    a8 = P[8] + f * P[35]
    s = a0 + a3 * fp0 + q_nn
    work[wb + 0] = s
    z += s * 0.0
    s = a1 + a4 * fp1
    work[wb + 1] = s
    work[wb + 9] = s
    z += s * 0.0
    s = a2 + a5 * fp2
    work[wb + 2] = s
    work[wb + 18] = s
    z += s * 0.0
    s = a3 + a2 * f32 + a3 * f33 + a4 * f34 + a5 * f35 + a6 * f36 + a7 * f37 + a8 * f38 + q_nv
    work[wb + 3] = s
    work[wb + 27] = s
    z += s * 0.0
    s = a4 + a2 * f42 + a3 * f43 + a4 * f44 + a5 * f45 + a6 * f46 + a7 * f47 + a8 * f48
    work[wb + 4] = s
    work[wb + 36] = s
    z += s * 0.0
    s = a5 + a2 * f52 + a3 * f53 + a4 * f54 + a5 * f55 + a6 * f56 + a7 * f57 + a8 * f58
    work[wb + 5] = s
    work[wb + 45] = s
    z += s * 0.0
    work[wb + 6] = a6
    work[wb + 54] = a6
    z += a6 * 0.0
    work[wb + 7] = a7
    work[wb + 63] = a7
    z += a7 * 0.0
    work[wb + 8] = a8
    work[wb + 72] = a8
    z += a8 * 0.0
    # row 1 (position): A[1, j] = P[1, j] + F[1, 4] P[4, j] for j >= 1
    f = work[wf + 13]
    a1 = P[10] + f * P[37]
    a2 = P[11] + f * P[38]
    a3 = P[12] + f * P[39]
    a4 = P[13] + f * P[40]
    a5 = P[14] + f * P[41]
    a6 = P[15] + f * P[42]
    a7 = P[16] + f * P[43]
    a8 = P[17] + f * P[44]
    s = a1 + a4 * fp1 + q_ee
    work[wb + 10] = s
    z += s * 0.0
    s = a2 + a5 * fp2
    work[wb + 11] = s
    work[wb + 19] = s
    z += s * 0.0
    s = a3 + a2 * f32 + a3 * f33 + a4 * f34 + a5 * f35 + a6 * f36 + a7 * f37 + a8 * f38
    work[wb + 12] = s
    work[wb + 28] = s
    z += s * 0.0
    s = a4 + a2 * f42 + a3 * f43 + a4 * f44 + a5 * f45 + a6 * f46 + a7 * f47 + a8 * f48 + q_ev
    work[wb + 13] = s
    work[wb + 37] = s
    z += s * 0.0
    s = a5 + a2 * f52 + a3 * f53 + a4 * f54 + a5 * f55 + a6 * f56 + a7 * f57 + a8 * f58
    work[wb + 14] = s
    work[wb + 46] = s
    z += s * 0.0
    work[wb + 15] = a6
    work[wb + 55] = a6
    z += a6 * 0.0
    work[wb + 16] = a7
    work[wb + 64] = a7
    z += a7 * 0.0
    work[wb + 17] = a8
    work[wb + 73] = a8
    z += a8 * 0.0
    # row 2 (position): A[2, j] = P[2, j] + F[2, 5] P[5, j] for j >= 2
    f = work[wf + 23]
    a2 = P[20] + f * P[47]
    a3 = P[21] + f * P[48]
    a4 = P[22] + f * P[49]
    a5 = P[23] + f * P[50]
    a6 = P[24] + f * P[51]
    a7 = P[25] + f * P[52]
    a8 = P[26] + f * P[53]
    s = a2 + a5 * fp2 + q_dd
    work[wb + 20] = s
    z += s * 0.0
    s = a3 + a2 * f32 + a3 * f33 + a4 * f34 + a5 * f35 + a6 * f36 + a7 * f37 + a8 * f38
    work[wb + 21] = s
    work[wb + 29] = s
    z += s * 0.0
    s = a4 + a2 * f42 + a3 * f43 + a4 * f44 + a5 * f45 + a6 * f46 + a7 * f47 + a8 * f48
    work[wb + 22] = s
    work[wb + 38] = s
    z += s * 0.0
    s = a5 + a2 * f52 + a3 * f53 + a4 * f54 + a5 * f55 + a6 * f56 + a7 * f57 + a8 * f58 + q_dv
    work[wb + 23] = s
    work[wb + 47] = s
    z += s * 0.0
    work[wb + 24] = a6
    work[wb + 56] = a6
    z += a6 * 0.0
    work[wb + 25] = a7
    work[wb + 65] = a7
    z += a7 * 0.0
    work[wb + 26] = a8
    work[wb + 74] = a8
    z += a8 * 0.0
    # rows 3..5 (velocity): A[i, j] = P[i, j] + sum_k F[i, k] P[k, j], k = 2..8 ascending, for
    # j = 2..8 (columns 0 and 1 only feed B[i, 0:2], below the diagonal); column by column so
    # that each P[k, j] is read once for the three rows (A[3, j] is uj, A[4, j] vj, A[5, j] wj)
    p2 = P[20]
    p3 = P[29]
    p4 = P[38]
    p5 = P[47]
    p6 = P[56]
    p7 = P[65]
    p8 = P[74]
    u2 = p3 + f32 * p2 + f33 * p3 + f34 * p4 + f35 * p5 + f36 * p6 + f37 * p7 + f38 * p8
    v2 = p4 + f42 * p2 + f43 * p3 + f44 * p4 + f45 * p5 + f46 * p6 + f47 * p7 + f48 * p8
    w2 = p5 + f52 * p2 + f53 * p3 + f54 * p4 + f55 * p5 + f56 * p6 + f57 * p7 + f58 * p8
    p2 = P[21]
    p3 = P[30]
    p4 = P[39]
    p5 = P[48]
    p6 = P[57]
    p7 = P[66]
    p8 = P[75]
    u3 = p3 + f32 * p2 + f33 * p3 + f34 * p4 + f35 * p5 + f36 * p6 + f37 * p7 + f38 * p8
    v3 = p4 + f42 * p2 + f43 * p3 + f44 * p4 + f45 * p5 + f46 * p6 + f47 * p7 + f48 * p8
    w3 = p5 + f52 * p2 + f53 * p3 + f54 * p4 + f55 * p5 + f56 * p6 + f57 * p7 + f58 * p8
    p2 = P[22]
    p3 = P[31]
    p4 = P[40]
    p5 = P[49]
    p6 = P[58]
    p7 = P[67]
    p8 = P[76]
    u4 = p3 + f32 * p2 + f33 * p3 + f34 * p4 + f35 * p5 + f36 * p6 + f37 * p7 + f38 * p8
    v4 = p4 + f42 * p2 + f43 * p3 + f44 * p4 + f45 * p5 + f46 * p6 + f47 * p7 + f48 * p8
    w4 = p5 + f52 * p2 + f53 * p3 + f54 * p4 + f55 * p5 + f56 * p6 + f57 * p7 + f58 * p8
    p2 = P[23]
    p3 = P[32]
    p4 = P[41]
    p5 = P[50]
    p6 = P[59]
    p7 = P[68]
    p8 = P[77]
    u5 = p3 + f32 * p2 + f33 * p3 + f34 * p4 + f35 * p5 + f36 * p6 + f37 * p7 + f38 * p8
    v5 = p4 + f42 * p2 + f43 * p3 + f44 * p4 + f45 * p5 + f46 * p6 + f47 * p7 + f48 * p8
    w5 = p5 + f52 * p2 + f53 * p3 + f54 * p4 + f55 * p5 + f56 * p6 + f57 * p7 + f58 * p8
    p2 = P[24]
    p3 = P[33]
    p4 = P[42]
    p5 = P[51]
    p6 = P[60]
    p7 = P[69]
    p8 = P[78]
    u6 = p3 + f32 * p2 + f33 * p3 + f34 * p4 + f35 * p5 + f36 * p6 + f37 * p7 + f38 * p8
    v6 = p4 + f42 * p2 + f43 * p3 + f44 * p4 + f45 * p5 + f46 * p6 + f47 * p7 + f48 * p8
    w6 = p5 + f52 * p2 + f53 * p3 + f54 * p4 + f55 * p5 + f56 * p6 + f57 * p7 + f58 * p8
    p2 = P[25]
    p3 = P[34]
    p4 = P[43]
    p5 = P[52]
    p6 = P[61]
    p7 = P[70]
    p8 = P[79]
    u7 = p3 + f32 * p2 + f33 * p3 + f34 * p4 + f35 * p5 + f36 * p6 + f37 * p7 + f38 * p8
    v7 = p4 + f42 * p2 + f43 * p3 + f44 * p4 + f45 * p5 + f46 * p6 + f47 * p7 + f48 * p8
    w7 = p5 + f52 * p2 + f53 * p3 + f54 * p4 + f55 * p5 + f56 * p6 + f57 * p7 + f58 * p8
    p2 = P[26]
    p3 = P[35]
    p4 = P[44]
    p5 = P[53]
    p6 = P[62]
    p7 = P[71]
    p8 = P[80]
    u8 = p3 + f32 * p2 + f33 * p3 + f34 * p4 + f35 * p5 + f36 * p6 + f37 * p7 + f38 * p8
    v8 = p4 + f42 * p2 + f43 * p3 + f44 * p4 + f45 * p5 + f46 * p6 + f47 * p7 + f48 * p8
    w8 = p5 + f52 * p2 + f53 * p3 + f54 * p4 + f55 * p5 + f56 * p6 + f57 * p7 + f58 * p8
    s = u3 + u2 * f32 + u3 * f33 + u4 * f34 + u5 * f35 + u6 * f36 + u7 * f37 + u8 * f38 + q_vv
    work[wb + 30] = s
    z += s * 0.0
    s = u4 + u2 * f42 + u3 * f43 + u4 * f44 + u5 * f45 + u6 * f46 + u7 * f47 + u8 * f48
    work[wb + 31] = s
    work[wb + 39] = s
    z += s * 0.0
    s = u5 + u2 * f52 + u3 * f53 + u4 * f54 + u5 * f55 + u6 * f56 + u7 * f57 + u8 * f58
    work[wb + 32] = s
    work[wb + 48] = s
    z += s * 0.0
    work[wb + 33] = u6
    work[wb + 57] = u6
    z += u6 * 0.0
    work[wb + 34] = u7
    work[wb + 66] = u7
    z += u7 * 0.0
    work[wb + 35] = u8
    work[wb + 75] = u8
    z += u8 * 0.0
    s = v4 + v2 * f42 + v3 * f43 + v4 * f44 + v5 * f45 + v6 * f46 + v7 * f47 + v8 * f48 + q_vv
    work[wb + 40] = s
    z += s * 0.0
    s = v5 + v2 * f52 + v3 * f53 + v4 * f54 + v5 * f55 + v6 * f56 + v7 * f57 + v8 * f58
    work[wb + 41] = s
    work[wb + 49] = s
    z += s * 0.0
    work[wb + 42] = v6
    work[wb + 58] = v6
    z += v6 * 0.0
    work[wb + 43] = v7
    work[wb + 67] = v7
    z += v7 * 0.0
    work[wb + 44] = v8
    work[wb + 76] = v8
    z += v8 * 0.0
    s = w5 + w2 * f52 + w3 * f53 + w4 * f54 + w5 * f55 + w6 * f56 + w7 * f57 + w8 * f58 + q_vv
    work[wb + 50] = s
    z += s * 0.0
    work[wb + 51] = w6
    work[wb + 59] = w6
    z += w6 * 0.0
    work[wb + 52] = w7
    work[wb + 68] = w7
    z += w7 * 0.0
    work[wb + 53] = w8
    work[wb + 77] = w8
    z += w8 * 0.0
    # rows 6..8 (bias): B[i, j] = A[i, j] = P[i, j]
    s = P[60] + q_bb
    work[wb + 60] = s
    z += s * 0.0
    s = P[61]
    work[wb + 61] = s
    work[wb + 69] = s
    z += s * 0.0
    s = P[62]
    work[wb + 62] = s
    work[wb + 78] = s
    z += s * 0.0
    s = P[70] + q_bb
    work[wb + 70] = s
    z += s * 0.0
    s = P[71]
    work[wb + 71] = s
    work[wb + 79] = s
    z += s * 0.0
    s = P[80] + q_bb
    work[wb + 80] = s
    z += s * 0.0
    return z



@jit
def _commit(x, P, work):
    """Copy the new state from the work buffer if it is finite; return the status."""
    if not all_finite(work, W_X, N_STATE) or not all_finite(work, W_B, _NN):
        return STATUS_NONFINITE_RESULT
    _copy_new_state(x, P, work)
    return STATUS_OK


@jit
def _copy_new_state(x, P, work):
    """Copy the new ``x`` and ``P`` from the work buffer (the caller has checked them).

    Element by element, not by slice assignment: numba cannot slice array.array buffers, and
    MicroPython assigns an array slice only from an array of the same typecode (a float32 ``P``
    from a float64 work buffer raises "lhs and rhs should be compatible"; slice assignment is
    optional per port).  Written out rather than looped: under MicroPython the loop costs more
    than the copy (measured in the WebAssembly port: 93 us for the 81-element loop, 54-66 us
    written out).
    """
    wx = W_X
    x[0] = work[wx]
    x[1] = work[wx + 1]
    x[2] = work[wx + 2]
    x[3] = work[wx + 3]
    x[4] = work[wx + 4]
    x[5] = work[wx + 5]
    x[6] = work[wx + 6]
    x[7] = work[wx + 7]
    x[8] = work[wx + 8]
    wb = W_B
    P[0] = work[wb]
    P[1] = work[wb + 1]
    P[2] = work[wb + 2]
    P[3] = work[wb + 3]
    P[4] = work[wb + 4]
    P[5] = work[wb + 5]
    P[6] = work[wb + 6]
    P[7] = work[wb + 7]
    P[8] = work[wb + 8]
    P[9] = work[wb + 9]
    P[10] = work[wb + 10]
    P[11] = work[wb + 11]
    P[12] = work[wb + 12]
    P[13] = work[wb + 13]
    P[14] = work[wb + 14]
    P[15] = work[wb + 15]
    P[16] = work[wb + 16]
    P[17] = work[wb + 17]
    P[18] = work[wb + 18]
    P[19] = work[wb + 19]
    P[20] = work[wb + 20]
    P[21] = work[wb + 21]
    P[22] = work[wb + 22]
    P[23] = work[wb + 23]
    P[24] = work[wb + 24]
    P[25] = work[wb + 25]
    P[26] = work[wb + 26]
    P[27] = work[wb + 27]
    P[28] = work[wb + 28]
    P[29] = work[wb + 29]
    P[30] = work[wb + 30]
    P[31] = work[wb + 31]
    P[32] = work[wb + 32]
    P[33] = work[wb + 33]
    P[34] = work[wb + 34]
    P[35] = work[wb + 35]
    P[36] = work[wb + 36]
    P[37] = work[wb + 37]
    P[38] = work[wb + 38]
    P[39] = work[wb + 39]
    P[40] = work[wb + 40]
    P[41] = work[wb + 41]
    P[42] = work[wb + 42]
    P[43] = work[wb + 43]
    P[44] = work[wb + 44]
    P[45] = work[wb + 45]
    P[46] = work[wb + 46]
    P[47] = work[wb + 47]
    P[48] = work[wb + 48]
    P[49] = work[wb + 49]
    P[50] = work[wb + 50]
    P[51] = work[wb + 51]
    P[52] = work[wb + 52]
    P[53] = work[wb + 53]
    P[54] = work[wb + 54]
    P[55] = work[wb + 55]
    P[56] = work[wb + 56]
    P[57] = work[wb + 57]
    P[58] = work[wb + 58]
    P[59] = work[wb + 59]
    P[60] = work[wb + 60]
    P[61] = work[wb + 61]
    P[62] = work[wb + 62]
    P[63] = work[wb + 63]
    P[64] = work[wb + 64]
    P[65] = work[wb + 65]
    P[66] = work[wb + 66]
    P[67] = work[wb + 67]
    P[68] = work[wb + 68]
    P[69] = work[wb + 69]
    P[70] = work[wb + 70]
    P[71] = work[wb + 71]
    P[72] = work[wb + 72]
    P[73] = work[wb + 73]
    P[74] = work[wb + 74]
    P[75] = work[wb + 75]
    P[76] = work[wb + 76]
    P[77] = work[wb + 77]
    P[78] = work[wb + 78]
    P[79] = work[wb + 79]
    P[80] = work[wb + 80]


@jit
def _finite_inputs(a, b, c, d, e, f, g, h):
    """True when the eight scalars are all finite."""
    isfinite = math.isfinite  # one module lookup, not eight (they dominate under an interpreter)
    return (
        isfinite(a) and isfinite(b) and isfinite(c) and isfinite(d)
        and isfinite(e) and isfinite(f) and isfinite(g) and isfinite(h)
    )


@jit
def _gravity_gradient_down(lat_rad, alt_hae_m):
    """``d g / d(down)`` [1/s^2] of :func:`hybridnav.core.earth.normal_gravity`.

    Derivative of TR8350.2 eq. 4-3 with respect to ``-h``:
    ``g0 [2/a (1 + f + m - 2 f sin^2 lat) - 6 h / a^2]`` (about ``2 g / R``).
    """
    s2 = math.sin(lat_rad) ** 2
    a = WGS84_A_M
    return normal_gravity(lat_rad, 0.0) * (
        2.0 / a * (1.0 + WGS84_F + WGS84_M - 2.0 * WGS84_F * s2) - 6.0 * alt_hae_m / (a * a)
    )


@jit
def faithful_predict(
    x, P, acc_x_mps2, acc_y_mps2, acc_z_mps2, roll_rad, pitch_rad, yaw_rad, dt_s,
    declination_rad, r_ew_m, r_ns_m, gravity_mps2, q_diag, work,
):
    """One prediction of the seed's linear discrete model (seed section 4.1.2, THESIS.md section 4).

    ``dcm = R_dec DCM_thesis(roll, pitch, yaw) dt``; ``F[0,3] = dt/(R_ns+h)``,
    ``F[1,4] = dt/((R_ew+h) cos lat)``, ``F[2,5] = -dt``, ``F[3:6,6:9] = -dcm``;
    ``G[3:6,0:3] = dcm``, ``G[3:6,3:6] = dt I``; ``Fd = I + F``,
    ``Gd = (F/2 + I) G``; ``u = [ax, ay, az, 0, 0, g]``;
    ``x = Fd x + Gd u``; ``P = Fd P Fd^T + Q``.

    Because ``F G`` is non-zero only in rows 0..2, ``Gd u`` is
    ``G u`` on the velocity rows plus ``F[i,3+i] (G u)[3+i] / 2`` on the
    position rows; the loops below use exactly that.

    Parameters
    ----------
    x : buffer (9) [lat_rad, lon_rad, h_m, vN, vE, vD, b1, b2, b3], updated in place.
    P : buffer (81), row-major covariance, updated in place.
    acc_x_mps2, acc_y_mps2, acc_z_mps2 : float, body specific force.
    roll_rad, pitch_rad, yaw_rad : float, angles fed to the seed's printed matrix as given.
    dt_s : float, > 0.
    declination_rad : float, rotation about down applied to the DCM (``R_dec``).
    r_ew_m, r_ns_m : float, the seed's radii (semi-major and semi-minor axes).
    gravity_mps2 : float, the seed's 9.81.
    q_diag : buffer (9), per-step process noise variances (the seed's diagonal Q).
    work : buffer of at least ``WORK_SIZE``.

    Returns
    -------
    int status; ``x`` and ``P`` are unchanged unless ``STATUS_OK``.
    """
    if not _finite_inputs(acc_x_mps2, acc_y_mps2, acc_z_mps2, roll_rad, pitch_rad, yaw_rad, dt_s, declination_rad):
        return STATUS_NONFINITE_INPUT
    if not (math.isfinite(r_ew_m) and math.isfinite(r_ns_m) and math.isfinite(gravity_mps2)):
        return STATUS_NONFINITE_INPUT
    if not all_finite(q_diag, 0, N_STATE):
        return STATUS_NONFINITE_INPUT
    if not dt_s > 0.0:
        return STATUS_BAD_DT
    for i in range(N_STATE):
        if q_diag[i] < 0.0:
            return STATUS_BAD_VARIANCE
    n = N_STATE
    lat_rad = x[POS0]
    h_m = x[POS0 + 2]
    d = mat3_mul(dcm_about_down(declination_rad), dcm_thesis(roll_rad, pitch_rad, yaw_rad))
    # dcm = R_dec DCM dt, in locals (written out for an interpreter: see _propagate_faithful)
    c0 = d[0] * dt_s
    c1 = d[1] * dt_s
    c2 = d[2] * dt_s
    c3 = d[3] * dt_s
    c4 = d[4] * dt_s
    c5 = d[5] * dt_s
    c6 = d[6] * dt_s
    c7 = d[7] * dt_s
    c8 = d[8] * dt_s
    wc = W_C
    work[wc] = c0
    work[wc + 1] = c1
    work[wc + 2] = c2
    work[wc + 3] = c3
    work[wc + 4] = c4
    work[wc + 5] = c5
    work[wc + 6] = c6
    work[wc + 7] = c7
    work[wc + 8] = c8
    # F (only its non-zeros are written: _propagate_faithful reads nothing else)
    f03 = dt_s / (r_ns_m + h_m)
    f14 = dt_s / ((r_ew_m + h_m) * math.cos(lat_rad))
    f25 = -dt_s
    work[W_F + (POS0 + 0) * n + VEL0 + 0] = f03
    work[W_F + (POS0 + 1) * n + VEL0 + 1] = f14
    work[W_F + (POS0 + 2) * n + VEL0 + 2] = f25
    rf = W_F + VEL0 * n + BIAS0
    work[rf] = -c0
    work[rf + 1] = -c1
    work[rf + 2] = -c2
    rf += n
    work[rf] = -c3
    work[rf + 1] = -c4
    work[rf + 2] = -c5
    rf += n
    work[rf] = -c6
    work[rf + 1] = -c7
    work[rf + 2] = -c8
    # x = Fd x + Gd u; (G u)[3+i] = dcm a + dt u[3+i] with u[3:6] = (0, 0, g)
    gu0 = c0 * acc_x_mps2 + c1 * acc_y_mps2 + c2 * acc_z_mps2
    gu1 = c3 * acc_x_mps2 + c4 * acc_y_mps2 + c5 * acc_z_mps2
    gu2 = c6 * acc_x_mps2 + c7 * acc_y_mps2 + c8 * acc_z_mps2
    gu2 += dt_s * gravity_mps2
    v0 = x[VEL0]
    v1 = x[VEL0 + 1]
    v2 = x[VEL0 + 2]
    b0 = x[BIAS0]
    b1 = x[BIAS0 + 1]
    b2 = x[BIAS0 + 2]
    wx = W_X
    work[wx + POS0] = x[POS0] + f03 * v0 + 0.5 * f03 * gu0
    work[wx + POS0 + 1] = x[POS0 + 1] + f14 * v1 + 0.5 * f14 * gu1
    work[wx + POS0 + 2] = x[POS0 + 2] + f25 * v2 + 0.5 * f25 * gu2
    work[wx + VEL0] = v0 + -c0 * b0 + -c1 * b1 + -c2 * b2 + gu0
    work[wx + VEL0 + 1] = v1 + -c3 * b0 + -c4 * b1 + -c5 * b2 + gu1
    work[wx + VEL0 + 2] = v2 + -c6 * b0 + -c7 * b1 + -c8 * b2 + gu2
    work[wx + BIAS0] = b0
    work[wx + BIAS0 + 1] = b1
    work[wx + BIAS0 + 2] = b2
    # P = Fd P Fd^T + Q (full product, no symmetrisation: the seed's arithmetic)
    _propagate_faithful(P, work)
    for i in range(n):
        work[W_B + i * (n + 1)] += q_diag[i]
    return _commit(x, P, work)


@jit
def corrected_predict(
    x, P, acc_x_mps2, acc_y_mps2, acc_z_mps2, roll_rad, pitch_rad, yaw_rad, dt_s,
    declination_rad, lat0_rad, lon0_rad, alt0_hae_m, q_vel_psd_m2ps3, q_bias_psd_m2ps5, work,
):
    """One prediction of the corrected model: NED mechanisation on a curvilinear offset.

    Attitude: ``C_nb = R_dec(declination) C_nb(roll, pitch, yaw_magnetic)``
    (standard ZYX, :func:`hybridnav.core.rotation.dcm_from_euler`).
    Velocity (Groves 2013 section 5.4.3, with the attitude given):
    ``dv/dt = C_nb (f_b - b) + g_n(lat, h) - (2 w_ie^n + w_en^n) x v``,
    normal gravity along down, Earth and transport rates from
    :mod:`hybridnav.core.earth`, evaluated at the start of the interval (their
    change over one IMU period is below 1e-9 m/s^2 at road speeds).
    Position: the curvilinear-offset rates (Groves eq. 5.56 rescaled,
    :func:`hybridnav.core.frames.curvilinear_offset_rate`) applied to the
    mean of the old and new velocity and evaluated at the mid-interval
    position: the midpoint rule, second-order accurate.

    Covariance: ``P = Fd P Fd^T + Q`` with ``Fd = I + F dt`` and the kept
    Jacobian terms:

    * position/velocity: ``d(n,e,d)/d(vN,vE,vD)`` = the offset-rate scale
      factors (about 1);
    * velocity/velocity: the Coriolis and transport-rate Jacobian (Groves
      section 14.2.4, local-navigation-frame ``F_22^n``; re-derived here
      from the velocity equation above and checked against a numerical
      Jacobian in the tests);
    * velocity/down position: the vertical gravity gradient, about
      ``2 g / R`` (Groves section 14.2.4, ``F_23^n``), here the exact derivative
      of the normal-gravity model the velocity equation uses;
    * velocity/bias: ``-C_nb``.

    Dropped as negligible for a road vehicle over an offset re-anchored
    every few km: the position dependence of the offset-rate factors, of the
    Earth and transport rates and the latitude dependence of gravity (all
    below 1e-5 of the kept terms).
    Process noise from white-noise spectral densities, discretised as the
    continuous white-noise acceleration model (Bar-Shalom, Li and
    Kirubarajan 2001, section 6.2.2): velocity ``q_vel dt``, position
    ``q_vel k^2 dt^3/3``, position/velocity ``q_vel k dt^2/2`` (``k`` the
    offset-rate factor), bias random walk ``q_bias dt``.  Units: ``q_vel_psd_m2ps3`` in m^2/s^3 ((m/s^2)^2/Hz),
    ``q_bias_psd_m2ps5`` in m^2/s^5 ((m/s^2)^2/s).

    Parameters
    ----------
    x : buffer (9) [north_m, east_m, down_m, vN, vE, vD, b1, b2, b3], updated in place.
    P : buffer (81), updated in place; kept exactly symmetric.
    acc_x_mps2, acc_y_mps2, acc_z_mps2 : float, body specific force (FRD).
    roll_rad, pitch_rad, yaw_rad : float, standard ZYX NED Euler angles, yaw magnetic.
    dt_s : float, > 0.
    declination_rad : float, positive east (true yaw = magnetic yaw + declination).
    lat0_rad, lon0_rad, alt0_hae_m : float, origin of the offset.
    q_vel_psd_m2ps3, q_bias_psd_m2ps5 : float, >= 0.
    work : buffer of at least ``WORK_SIZE``.

    Returns
    -------
    int status; ``x`` and ``P`` are unchanged unless ``STATUS_OK``.
    """
    if not _finite_inputs(acc_x_mps2, acc_y_mps2, acc_z_mps2, roll_rad, pitch_rad, yaw_rad, dt_s, declination_rad):
        return STATUS_NONFINITE_INPUT
    if not _finite_inputs(lat0_rad, lon0_rad, alt0_hae_m, q_vel_psd_m2ps3, q_bias_psd_m2ps5, 0.0, 0.0, 0.0):
        return STATUS_NONFINITE_INPUT
    if not dt_s > 0.0:
        return STATUS_BAD_DT
    if q_vel_psd_m2ps3 < 0.0 or q_bias_psd_m2ps5 < 0.0:
        return STATUS_BAD_VARIANCE
    # Written out for an interpreter (see _propagate_faithful): the rotation and the F entries
    # in locals, work-buffer offsets as literals from the declared layout, no per-step loops.
    lat_rad, lon_rad, h_m = geodetic_from_curvilinear_offset(
        x[POS0], x[POS0 + 1], x[POS0 + 2], lat0_rad, lon0_rad, alt0_hae_m
    )
    v_n = x[VEL0]
    v_e = x[VEL0 + 1]
    v_d = x[VEL0 + 2]
    b_x = x[BIAS0]
    b_y = x[BIAS0 + 1]
    b_z = x[BIAS0 + 2]
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = mat3_mul(
        dcm_about_down(declination_rad), dcm_from_euler(roll_rad, pitch_rad, yaw_rad)
    )
    wc = W_C
    work[wc] = c0
    work[wc + 1] = c1
    work[wc + 2] = c2
    work[wc + 3] = c3
    work[wc + 4] = c4
    work[wc + 5] = c5
    work[wc + 6] = c6
    work[wc + 7] = c7
    work[wc + 8] = c8
    fx = acc_x_mps2 - b_x
    fy = acc_y_mps2 - b_y
    fz = acc_z_mps2 - b_z
    r_n, r_e = radii_of_curvature(lat_rad)
    g_mps2 = normal_gravity(lat_rad, h_m)
    wie_n, wie_e, wie_d = earth_rate_n(lat_rad)
    wen_n, wen_e, wen_d = transport_rate_n(lat_rad, h_m, v_n, v_e)
    # w = 2 w_ie + w_en; Coriolis + transport term w x v
    wx = 2.0 * wie_n + wen_n
    wy = 2.0 * wie_e + wen_e
    wz = 2.0 * wie_d + wen_d
    a_n = c0 * fx + c1 * fy + c2 * fz - (wy * v_d - wz * v_e)
    a_e = c3 * fx + c4 * fy + c5 * fz - (wz * v_n - wx * v_d)
    a_d = c6 * fx + c7 * fy + c8 * fz + g_mps2 - (wx * v_e - wy * v_n)
    v_n1 = v_n + a_n * dt_s
    v_e1 = v_e + a_e * dt_s
    v_d1 = v_d + a_d * dt_s
    vm_n = 0.5 * (v_n + v_n1)
    vm_e = 0.5 * (v_e + v_e1)
    vm_d = 0.5 * (v_d + v_d1)
    # mid-interval position for the offset-rate factors (midpoint rule)
    lat_mid = lat_rad + 0.5 * dt_s * vm_n / (r_n + h_m)
    h_mid = h_m - 0.5 * dt_s * vm_d
    dn, de, dd = curvilinear_offset_rate(vm_n, vm_e, vm_d, lat_mid, h_mid, lat0_rad, alt0_hae_m)
    wx0 = W_X
    work[wx0 + POS0] = x[POS0] + dn * dt_s
    work[wx0 + POS0 + 1] = x[POS0 + 1] + de * dt_s
    work[wx0 + POS0 + 2] = x[POS0 + 2] + dd * dt_s
    work[wx0 + VEL0] = v_n1
    work[wx0 + VEL0 + 1] = v_e1
    work[wx0 + VEL0 + 2] = v_d1
    work[wx0 + BIAS0] = b_x
    work[wx0 + BIAS0 + 1] = b_y
    work[wx0 + BIAS0 + 2] = b_z
    # offset-rate scale factors at the start of the interval, for F and Q
    k_n, k_e, k_d = curvilinear_offset_rate(1.0, 1.0, 1.0, lat_rad, h_m, lat0_rad, alt0_hae_m)
    # F dt (Groves section 14.2.4 F_22, F_23, with the position in offset metres): only the
    # entries _propagate_corrected reads are written, its structural zeros F[3, 2], F[4, 2],
    # F[5, 5] included; F[i, j] is work[W_F + 9 i + j] (N_STATE = 9, POS0 = 0, VEL0 = 3, BIAS0 = 6)
    wf = W_F
    f03 = k_n * dt_s
    f14 = k_e * dt_s
    f25 = k_d * dt_s
    work[wf + 3] = f03
    work[wf + 13] = f14
    work[wf + 23] = f25
    work[wf + 29] = 0.0
    work[wf + 38] = 0.0
    work[wf + 50] = 0.0  # F[5, 5]: vD does not depend on vD (Groves F_22^n)
    omega = WGS84_OMEGA_IE_RADPS
    sl = math.sin(lat_rad)
    cl = math.cos(lat_rad)
    tl = sl / cl
    rnh = r_n + h_m
    reh = r_e + h_m
    work[wf + 30] = v_d / rnh * dt_s
    work[wf + 31] = (-2.0 * v_e * tl / reh - 2.0 * omega * sl) * dt_s
    work[wf + 32] = v_n / rnh * dt_s
    work[wf + 39] = (v_e * tl / reh + 2.0 * omega * sl) * dt_s
    work[wf + 40] = (v_n * tl + v_d) / reh * dt_s
    work[wf + 41] = (v_e / reh + 2.0 * omega * cl) * dt_s
    work[wf + 48] = -2.0 * v_n / rnh * dt_s
    work[wf + 49] = (-2.0 * v_e / reh - 2.0 * omega * cl) * dt_s
    work[wf + 47] = _gravity_gradient_down(lat_rad, h_m) * dt_s
    # -C_nb dt
    work[wf + 33] = -c0 * dt_s
    work[wf + 34] = -c1 * dt_s
    work[wf + 35] = -c2 * dt_s
    work[wf + 42] = -c3 * dt_s
    work[wf + 43] = -c4 * dt_s
    work[wf + 44] = -c5 * dt_s
    work[wf + 51] = -c6 * dt_s
    work[wf + 52] = -c7 * dt_s
    work[wf + 53] = -c8 * dt_s
    # Q: white acceleration noise integrated over dt and bias random walk, added inside the
    # covariance step; kp is the offset-rate factor k_n, k_e, k_d as F holds it (k dt / dt)
    qv = q_vel_psd_m2ps3 * dt_s
    qpv = q_vel_psd_m2ps3 * dt_s * dt_s * 0.5
    qpp = q_vel_psd_m2ps3 * dt_s * dt_s * dt_s / 3.0
    kp = f03 / dt_s
    q_nn = kp * kp * qpp
    q_nv = kp * qpv
    kp = f14 / dt_s
    q_ee = kp * kp * qpp
    q_ev = kp * qpv
    kp = f25 / dt_s
    q_dd = kp * kp * qpp
    q_dv = kp * qpv
    z = _propagate_corrected(P, work, q_nn, q_ee, q_dd, q_nv, q_ev, q_dv, qv, q_bias_psd_m2ps5 * dt_s)
    # z is 0.0 when the new P is finite (NaN otherwise): only the new x is left to check
    if not (z == 0.0 and all_finite(work, W_X, N_STATE)):
        return STATUS_NONFINITE_RESULT
    _copy_new_state(x, P, work)
    return STATUS_OK


@jit
def gnss_measurement(x, faithful, lat_rad, lon_rad, alt_hae_m, lat0_rad, lon0_rad, alt0_hae_m,
                     var_north, var_east, var_down, vel_north_mps, vel_east_mps, vel_down_mps,
                     var_vel_north, var_vel_east, var_vel_down, z, H, R):
    """Fill ``(z, H, R)`` of one GNSS fix for :func:`hybridnav.core.ekf.ekf_update` (seed section 4.1.3).

    ``H = [I6 | 0]`` restricted to the measured rows: the position triple always (faithful:
    ``lat_rad, lon_rad, h``; corrected: the fix's curvilinear offset about the origin
    ``lat0_rad, lon0_rad, alt0_hae_m``), then each velocity component that is finite (NaN: not
    measured).  ``R`` is diagonal; its position variances are in the model's state units
    (faithful: rad^2 for latitude and longitude, m^2 for height; corrected: m^2).  ``x`` is only
    read for its size (the innovation ``z - H x`` is formed by the update).

    Returns
    -------
    int ``m``, the rows filled (3 to 6).
    """
    if faithful == 1:
        p0 = lat_rad
        p1 = lon_rad
        p2 = alt_hae_m
    else:
        p0, p1, p2 = curvilinear_offset_from_geodetic(lat_rad, lon_rad, alt_hae_m, lat0_rad, lon0_rad, alt0_hae_m)
    use_vn = math.isfinite(vel_north_mps)
    use_ve = math.isfinite(vel_east_mps)
    use_vd = math.isfinite(vel_down_mps)
    m = 3 + (1 if use_vn else 0) + (1 if use_ve else 0) + (1 if use_vd else 0)
    n = N_STATE
    for k in range(m * n):
        H[k] = 0.0
    for k in range(m * m):
        R[k] = 0.0
    z[0] = p0
    z[1] = p1
    z[2] = p2
    R[0] = var_north
    R[m + 1] = var_east
    R[2 * m + 2] = var_down
    H[POS0] = 1.0
    H[n + POS0 + 1] = 1.0
    H[2 * n + POS0 + 2] = 1.0
    a = 3
    if use_vn:
        z[a] = vel_north_mps
        H[a * n + VEL0] = 1.0
        R[a * m + a] = var_vel_north
        a += 1
    if use_ve:
        z[a] = vel_east_mps
        H[a * n + VEL0 + 1] = 1.0
        R[a * m + a] = var_vel_east
        a += 1
    if use_vd:
        z[a] = vel_down_mps
        H[a * n + VEL0 + 2] = 1.0
        R[a * m + a] = var_vel_down
    return m
