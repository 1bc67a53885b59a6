"""Frozen copy of ``hybridnav.core.ins15`` propagation as of commit 832a285 (before issue 6).

The baseline of ``benchmarks/ins15_kernel.py`` and of the equivalence test in
``tests/core/test_ins15.py``: ``propagate_increments`` (dense ``F dt`` buffer zeroed every
step, ``Phi P Phi^T`` by two passes over the non-zeros of ``F``, a separate symmetrisation),
``propagate_rates`` and ``propagate_rates_batch``, unchanged except that the helpers they call
come from the package.  Not part of the package; do not edit (it is the reference).
"""

import math

from hybridnav.core._jit import jit
from hybridnav.core.earth import earth_rate_n, normal_gravity, radii_of_curvature, transport_rate_n
from hybridnav.core.frames import curvilinear_offset_rate
from hybridnav.core.ins15 import (
    ATT, BA, BG, N_STATE_BASE, N_STATE_SF, NOM_BA, NOM_BG, NOM_HAVE_PREV, NOM_HAVE_PREV_RATE, NOM_ORIGIN,
    NOM_POS, NOM_PREV_DTHETA, NOM_PREV_DV, NOM_PREV_RATE, NOM_Q, NOM_SA, NOM_SG, NOM_VEL, POS, PRM_ACC_VRW,
    PRM_BA_SIGMA, PRM_BA_TAU, PRM_BG_SIGMA, PRM_BG_TAU, PRM_GYRO_ARW, PRM_SA_RW, PRM_SG_RW, SA, SG,
    STATUS_BAD_DT, STATUS_BAD_STATE_SIZE, STATUS_NONFINITE_INPUT, STATUS_NONFINITE_RESULT, STATUS_OK, VEL,
    _cross, _gravity_gradient_down, nominal_geodetic, quat_from_rotation_vector,
)
from hybridnav.core.linalg import all_finite, symmetrize_inplace
from hybridnav.core.rotation import dcm_from_quat, quat_multiply, quat_normalize


@jit
def propagate_increments(nom, P, n, dtheta_x, dtheta_y, dtheta_z, dv_x, dv_y, dv_z, dt_s, prm,
                         phi_acc, accumulate_phi, work):
    """One strapdown step from IMU increments, and the error-state covariance propagation.

    Mechanisation (Groves 2013 section 5.4, local navigation frame), with the
    increments corrected for bias and scale factor (``d = (d_meas - b dt)/(1+s)``):

    * body rotation with the two-sample coning correction (Savage 1998):
      ``alpha = dtheta + (1/12) dtheta_prev x dtheta``;
    * specific-force increment with rotation compensation and two-sample
      sculling (Savage 1998):
      ``dv_b = dv + (1/2) dtheta x dv + (1/12)(dtheta_prev x dv + dv_prev x dtheta)``;
    * attitude (Groves eq. 5.76 in quaternion form):
      ``q_nb+ = q(-omega_in^n dt) (x) q_nb (x) q(alpha)``, ``omega_in = omega_ie + omega_en``;
    * velocity (Groves eq. 5.54, nav-frame rotation over the step to first
      order, Groves eq. 5.84): ``v+ = v + (I - [zeta x]/2) C_nb dv_b
      + (g_n - (2 omega_ie + omega_en) x v) dt`` with ``zeta = omega_in dt``;
    * position: the curvilinear-offset rates (Groves eq. 5.56 rescaled,
      :func:`hybridnav.core.frames.curvilinear_offset_rate`) of the mean of
      the old and new velocity.

    Earth rate, transport rate and normal gravity are evaluated at the start
    of the step (their change over 10 ms is below 1e-9 of their value).

    Error-state model (Groves eqs. 14.63-14.64 re-derived for
    ``C_true = (I - [psi x]) C_est`` and ``dx = true - est``;
    ``f_n = C_nb f_b``, ``omega_b`` the corrected gyro rate)::

        d(dp)/dt   = K dv                          (K: the offset-rate factors, ~1)
        d(dv)/dt   = [f_n x] psi - (2 omega_ie + omega_en) x dv + (dg/dd) dp_D e_D
                     - C_nb dba - C_nb diag(f_b) dsa
        d(psi)/dt  = -omega_in x psi + d(omega_en)/d(v) dv + C_nb dbg + C_nb diag(omega_b) dsg
        d(db)/dt   = -db / tau + w ;  d(ds)/dt = w

    Terms dropped as negligible for road vehicles: the position dependence
    of the Earth and transport rates and of the offset-rate factors, and the
    transport-rate error times velocity in the Coriolis term.  Discretised to
    first order, ``Phi = I + F dt``, ``Q_d = Q dt``; ``P+ = Phi P Phi^T + Q_d``
    computed with loops that visit only the non-zero entries of ``F``.

    Parameters
    ----------
    nom : buffer (NOM_SIZE), nominal state, updated in place.
    P : buffer (n*n), error covariance, updated in place.
    n : int, 15 or 21.
    dtheta_x, dtheta_y, dtheta_z : float, measured angle increment over ``dt_s`` [rad].
    dv_x, dv_y, dv_z : float, measured velocity increment (integrated specific force) [m/s].
    dt_s : float, > 0.
    prm : buffer (PRM_SIZE), process-noise parameters (module docstring).
    phi_acc : buffer (n*n); with ``accumulate_phi`` 1 it is left-multiplied by
        this step's ``Phi`` (the transition matrix between smoother epochs).
    accumulate_phi : int, 0 or 1.
    work : buffer of at least ``work_size(n)``.

    Returns
    -------
    int status.
    """
    if n != N_STATE_BASE and n != N_STATE_SF:
        return STATUS_BAD_STATE_SIZE
    if not (math.isfinite(dtheta_x) and math.isfinite(dtheta_y) and math.isfinite(dtheta_z)
            and math.isfinite(dv_x) and math.isfinite(dv_y) and math.isfinite(dv_z)):
        return STATUS_NONFINITE_INPUT
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        return STATUS_BAD_DT
    nn = n * n
    w_f = 0
    w_a = nn
    w_b = 2 * nn
    w_s = 3 * nn  # 16 scratch floats: the new nominal
    # --- corrected increments
    sgx = 0.0
    sgy = 0.0
    sgz = 0.0
    sax = 0.0
    say = 0.0
    saz = 0.0
    if n == N_STATE_SF:
        sgx = nom[NOM_SG]
        sgy = nom[NOM_SG + 1]
        sgz = nom[NOM_SG + 2]
        sax = nom[NOM_SA]
        say = nom[NOM_SA + 1]
        saz = nom[NOM_SA + 2]
    tx = (dtheta_x - nom[NOM_BG] * dt_s) / (1.0 + sgx)
    ty = (dtheta_y - nom[NOM_BG + 1] * dt_s) / (1.0 + sgy)
    tz = (dtheta_z - nom[NOM_BG + 2] * dt_s) / (1.0 + sgz)
    ux = (dv_x - nom[NOM_BA] * dt_s) / (1.0 + sax)
    uy = (dv_y - nom[NOM_BA + 1] * dt_s) / (1.0 + say)
    uz = (dv_z - nom[NOM_BA + 2] * dt_s) / (1.0 + saz)
    # --- coning and sculling (Savage 1998, two-sample with the previous interval)
    ax = tx
    ay = ty
    az = tz
    rx, ry, rz = _cross(tx, ty, tz, ux, uy, uz)
    bx = ux + 0.5 * rx
    by = uy + 0.5 * ry
    bz = uz + 0.5 * rz
    if nom[NOM_HAVE_PREV] == 1.0:
        ptx = nom[NOM_PREV_DTHETA]
        pty = nom[NOM_PREV_DTHETA + 1]
        ptz = nom[NOM_PREV_DTHETA + 2]
        pux = nom[NOM_PREV_DV]
        puy = nom[NOM_PREV_DV + 1]
        puz = nom[NOM_PREV_DV + 2]
        cx, cy, cz = _cross(ptx, pty, ptz, tx, ty, tz)
        ax += cx / 12.0
        ay += cy / 12.0
        az += cz / 12.0
        s1x, s1y, s1z = _cross(ptx, pty, ptz, ux, uy, uz)
        s2x, s2y, s2z = _cross(pux, puy, puz, tx, ty, tz)
        bx += (s1x + s2x) / 12.0
        by += (s1y + s2y) / 12.0
        bz += (s1z + s2z) / 12.0
    # --- Earth model at the start of the step
    lat, lon, h = nominal_geodetic(nom)
    vn = nom[NOM_VEL]
    ve = nom[NOM_VEL + 1]
    vd = nom[NOM_VEL + 2]
    wie = earth_rate_n(lat)
    wen = transport_rate_n(lat, h, vn, ve)
    g = normal_gravity(lat, h)
    win_x = wie[0] + wen[0]
    win_y = wie[1] + wen[1]
    win_z = wie[2] + wen[2]
    q = (nom[NOM_Q], nom[NOM_Q + 1], nom[NOM_Q + 2], nom[NOM_Q + 3])
    c = dcm_from_quat(q)
    # --- velocity
    fnx = c[0] * bx + c[1] * by + c[2] * bz
    fny = c[3] * bx + c[4] * by + c[5] * bz
    fnz = c[6] * bx + c[7] * by + c[8] * bz
    zx, zy, zz = _cross(win_x, win_y, win_z, fnx, fny, fnz)
    fnx -= 0.5 * zx * dt_s
    fny -= 0.5 * zy * dt_s
    fnz -= 0.5 * zz * dt_s
    cox, coy, coz = _cross(2.0 * wie[0] + wen[0], 2.0 * wie[1] + wen[1], 2.0 * wie[2] + wen[2], vn, ve, vd)
    vn1 = vn + fnx - cox * dt_s
    ve1 = ve + fny - coy * dt_s
    vd1 = vd + fnz + (g - coz) * dt_s
    # --- position (mean velocity)
    r_n0, r_e0 = radii_of_curvature(nom[NOM_ORIGIN])
    dn, de, dd = curvilinear_offset_rate(
        0.5 * (vn + vn1), 0.5 * (ve + ve1), 0.5 * (vd + vd1), lat, h, nom[NOM_ORIGIN], nom[NOM_ORIGIN + 2])
    # --- attitude
    qn = quat_from_rotation_vector(-win_x * dt_s, -win_y * dt_s, -win_z * dt_s)
    qb = quat_from_rotation_vector(ax, ay, az)
    q1 = quat_normalize(quat_multiply(quat_multiply(qn, q), qb))
    work[w_s + 0] = nom[NOM_POS] + dn * dt_s
    work[w_s + 1] = nom[NOM_POS + 1] + de * dt_s
    work[w_s + 2] = nom[NOM_POS + 2] + dd * dt_s
    work[w_s + 3] = vn1
    work[w_s + 4] = ve1
    work[w_s + 5] = vd1
    for i in range(4):
        work[w_s + 6 + i] = q1[i]
    if not all_finite(work, w_s, 10):
        return STATUS_NONFINITE_RESULT

    # --- F dt (dense buffer, only the structural non-zeros written)
    for k in range(nn):
        work[w_f + k] = 0.0
    r_n, r_e = radii_of_curvature(lat)
    rnh = r_n + h
    reh = r_e + h
    k_n = (r_n0 + nom[NOM_ORIGIN + 2]) / rnh
    k_e = (r_e0 + nom[NOM_ORIGIN + 2]) * math.cos(nom[NOM_ORIGIN]) / (reh * math.cos(lat))
    work[w_f + (POS + 0) * n + VEL + 0] = k_n * dt_s
    work[w_f + (POS + 1) * n + VEL + 1] = k_e * dt_s
    work[w_f + (POS + 2) * n + VEL + 2] = dt_s
    # specific force in n and corrected rates in b (per second)
    fbx = ux / dt_s
    fby = uy / dt_s
    fbz = uz / dt_s
    f_x = c[0] * fbx + c[1] * fby + c[2] * fbz
    f_y = c[3] * fbx + c[4] * fby + c[5] * fbz
    f_z = c[6] * fbx + c[7] * fby + c[8] * fbz
    # d(dv)/d(psi) = [f_n x]
    rv = VEL * n
    work[w_f + rv + 0 * n + ATT + 1] = -f_z * dt_s
    work[w_f + rv + 0 * n + ATT + 2] = f_y * dt_s
    work[w_f + rv + 1 * n + ATT + 0] = f_z * dt_s
    work[w_f + rv + 1 * n + ATT + 2] = -f_x * dt_s
    work[w_f + rv + 2 * n + ATT + 0] = -f_y * dt_s
    work[w_f + rv + 2 * n + ATT + 1] = f_x * dt_s
    # d(dv)/d(dv) = -[(2 w_ie + w_en) x]
    ox = 2.0 * wie[0] + wen[0]
    oy = 2.0 * wie[1] + wen[1]
    oz = 2.0 * wie[2] + wen[2]
    work[w_f + rv + 0 * n + VEL + 1] = oz * dt_s
    work[w_f + rv + 0 * n + VEL + 2] = -oy * dt_s
    work[w_f + rv + 1 * n + VEL + 0] = -oz * dt_s
    work[w_f + rv + 1 * n + VEL + 2] = ox * dt_s
    work[w_f + rv + 2 * n + VEL + 0] = oy * dt_s
    work[w_f + rv + 2 * n + VEL + 1] = -ox * dt_s
    work[w_f + rv + 2 * n + POS + 2] = _gravity_gradient_down(lat, h) * dt_s
    ra = ATT * n
    # d(psi)/d(psi) = -[w_in x]
    work[w_f + ra + 0 * n + ATT + 1] = win_z * dt_s
    work[w_f + ra + 0 * n + ATT + 2] = -win_y * dt_s
    work[w_f + ra + 1 * n + ATT + 0] = -win_z * dt_s
    work[w_f + ra + 1 * n + ATT + 2] = win_x * dt_s
    work[w_f + ra + 2 * n + ATT + 0] = win_y * dt_s
    work[w_f + ra + 2 * n + ATT + 1] = -win_x * dt_s
    # d(psi)/d(dv): transport-rate error (Groves eq. 5.44 differentiated)
    work[w_f + ra + 0 * n + VEL + 1] = dt_s / reh
    work[w_f + ra + 1 * n + VEL + 0] = -dt_s / rnh
    work[w_f + ra + 2 * n + VEL + 1] = -math.tan(lat) / reh * dt_s
    gbx = tx / dt_s
    gby = ty / dt_s
    gbz = tz / dt_s
    for i in range(3):
        for j in range(3):
            cij = c[3 * i + j] * dt_s
            work[w_f + (VEL + i) * n + BA + j] = -cij
            work[w_f + (ATT + i) * n + BG + j] = cij
    if n == N_STATE_SF:
        for i in range(3):
            work[w_f + (VEL + i) * n + SA + 0] = -c[3 * i + 0] * fbx * dt_s
            work[w_f + (VEL + i) * n + SA + 1] = -c[3 * i + 1] * fby * dt_s
            work[w_f + (VEL + i) * n + SA + 2] = -c[3 * i + 2] * fbz * dt_s
            work[w_f + (ATT + i) * n + SG + 0] = c[3 * i + 0] * gbx * dt_s
            work[w_f + (ATT + i) * n + SG + 1] = c[3 * i + 1] * gby * dt_s
            work[w_f + (ATT + i) * n + SG + 2] = c[3 * i + 2] * gbz * dt_s
    tau_g = prm[PRM_BG_TAU]
    tau_a = prm[PRM_BA_TAU]
    for i in range(3):
        if tau_g > 0.0:
            work[w_f + (BG + i) * n + BG + i] = -dt_s / tau_g
        if tau_a > 0.0:
            work[w_f + (BA + i) * n + BA + i] = -dt_s / tau_a

    # --- A = Phi P = P + (F dt) P, visiting the non-zeros of F only
    for k in range(nn):
        work[w_a + k] = P[k]
    for i in range(n):
        for kk in range(n):
            f = work[w_f + i * n + kk]
            if f != 0.0:
                for j in range(n):
                    work[w_a + i * n + j] += f * P[kk * n + j]
    # --- B = A Phi^T = A + A (F dt)^T: B[i, j] = A[i, j] + sum_k A[i, k] F[j, k]
    for k in range(nn):
        work[w_b + k] = work[w_a + k]
    for j in range(n):
        for kk in range(n):
            f = work[w_f + j * n + kk]
            if f != 0.0:
                for i in range(n):
                    work[w_b + i * n + j] += work[w_a + i * n + kk] * f
    # --- + Q dt
    q_att = prm[PRM_GYRO_ARW] * prm[PRM_GYRO_ARW] * dt_s
    q_vel = prm[PRM_ACC_VRW] * prm[PRM_ACC_VRW] * dt_s
    if tau_g > 0.0:
        q_bg = 2.0 * prm[PRM_BG_SIGMA] * prm[PRM_BG_SIGMA] / tau_g * dt_s
    else:
        q_bg = prm[PRM_BG_SIGMA] * prm[PRM_BG_SIGMA] * dt_s
    if tau_a > 0.0:
        q_ba = 2.0 * prm[PRM_BA_SIGMA] * prm[PRM_BA_SIGMA] / tau_a * dt_s
    else:
        q_ba = prm[PRM_BA_SIGMA] * prm[PRM_BA_SIGMA] * dt_s
    for i in range(3):
        work[w_b + (ATT + i) * n + ATT + i] += q_att
        work[w_b + (VEL + i) * n + VEL + i] += q_vel
        work[w_b + (BG + i) * n + BG + i] += q_bg
        work[w_b + (BA + i) * n + BA + i] += q_ba
        if n == N_STATE_SF:
            work[w_b + (SG + i) * n + SG + i] += prm[PRM_SG_RW] * prm[PRM_SG_RW] * dt_s
            work[w_b + (SA + i) * n + SA + i] += prm[PRM_SA_RW] * prm[PRM_SA_RW] * dt_s
    symmetrize_inplace(work, w_b, n)
    if not all_finite(work, w_b, nn):
        return STATUS_NONFINITE_RESULT

    # --- commit
    for k in range(nn):
        P[k] = work[w_b + k]
    for i in range(10):
        nom[NOM_POS + i] = work[w_s + i]
    nom[NOM_PREV_DTHETA] = tx
    nom[NOM_PREV_DTHETA + 1] = ty
    nom[NOM_PREV_DTHETA + 2] = tz
    nom[NOM_PREV_DV] = ux
    nom[NOM_PREV_DV + 1] = uy
    nom[NOM_PREV_DV + 2] = uz
    nom[NOM_HAVE_PREV] = 1.0
    if accumulate_phi == 1:
        # Phi_acc <- Phi Phi_acc = Phi_acc + (F dt) Phi_acc, into A then back
        for k in range(nn):
            work[w_a + k] = phi_acc[k]
        for i in range(n):
            for kk in range(n):
                f = work[w_f + i * n + kk]
                if f != 0.0:
                    for j in range(n):
                        work[w_a + i * n + j] += f * phi_acc[kk * n + j]
        for k in range(nn):
            phi_acc[k] = work[w_a + k]
    return STATUS_OK


@jit
def propagate_rates(nom, P, n, gyro_x_radps, gyro_y_radps, gyro_z_radps, acc_x_mps2, acc_y_mps2, acc_z_mps2,
                    dt_s, prm, phi_acc, accumulate_phi, work):
    """One step from sampled rates: increments by the trapezoidal rule, then :func:`propagate_increments`.

    The sample at the end of the interval and the previous one (kept in
    ``nom[NOM_PREV_RATE:]``) give ``dtheta = (omega_prev + omega) dt / 2`` and
    ``dv = (f_prev + f) dt / 2`` (second-order accurate for point samples of a
    smooth motion); the first call uses ``omega dt``.
    """
    if not (math.isfinite(gyro_x_radps) and math.isfinite(gyro_y_radps) and math.isfinite(gyro_z_radps)
            and math.isfinite(acc_x_mps2) and math.isfinite(acc_y_mps2) and math.isfinite(acc_z_mps2)):
        return STATUS_NONFINITE_INPUT
    if nom[NOM_HAVE_PREV_RATE] == 1.0:
        h = 0.5 * dt_s
        st = propagate_increments(
            nom, P, n,
            (nom[NOM_PREV_RATE] + gyro_x_radps) * h, (nom[NOM_PREV_RATE + 1] + gyro_y_radps) * h,
            (nom[NOM_PREV_RATE + 2] + gyro_z_radps) * h,
            (nom[NOM_PREV_RATE + 3] + acc_x_mps2) * h, (nom[NOM_PREV_RATE + 4] + acc_y_mps2) * h,
            (nom[NOM_PREV_RATE + 5] + acc_z_mps2) * h,
            dt_s, prm, phi_acc, accumulate_phi, work)
    else:
        st = propagate_increments(
            nom, P, n, gyro_x_radps * dt_s, gyro_y_radps * dt_s, gyro_z_radps * dt_s,
            acc_x_mps2 * dt_s, acc_y_mps2 * dt_s, acc_z_mps2 * dt_s, dt_s, prm, phi_acc, accumulate_phi, work)
    if st == STATUS_OK:
        nom[NOM_PREV_RATE] = gyro_x_radps
        nom[NOM_PREV_RATE + 1] = gyro_y_radps
        nom[NOM_PREV_RATE + 2] = gyro_z_radps
        nom[NOM_PREV_RATE + 3] = acc_x_mps2
        nom[NOM_PREV_RATE + 4] = acc_y_mps2
        nom[NOM_PREV_RATE + 5] = acc_z_mps2
        nom[NOM_HAVE_PREV_RATE] = 1.0
    return st


@jit
def propagate_rates_batch(nom, P, n, gyro_radps, acc_mps2, dt_s, k0, k1, prm, phi_acc, accumulate_phi, work):
    """:func:`propagate_rates` over samples ``k0 <= k < k1`` of ``(N, 3)`` arrays (the loop stays compiled).

    Returns
    -------
    (status, k) : the first failing status and its sample index, or ``(STATUS_OK, k1)``.
    """
    for k in range(k0, k1):
        st = propagate_rates(nom, P, n, gyro_radps[k, 0], gyro_radps[k, 1], gyro_radps[k, 2],
                             acc_mps2[k, 0], acc_mps2[k, 1], acc_mps2[k, 2], dt_s[k], prm,
                             phi_acc, accumulate_phi, work)
        if st != STATUS_OK:
            return st, k
    return STATUS_OK, k1
