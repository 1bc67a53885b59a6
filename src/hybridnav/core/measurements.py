"""Measurement kernels of the error-state INS: fill ``z``, ``H`` and ``R`` for :func:`hybridnav.core.ekf.ekf_update`.

Conventions in :mod:`hybridnav` and the state layout of :mod:`hybridnav.core.ins15`.
Every kernel reads the nominal state ``nom`` (never writes it) and fills
caller-provided flat buffers:

* ``z`` (m): the measurement minus its prediction from the nominal state, so
  that ``z = H dx + v`` for the error state ``dx = true - nominal``;
* ``H`` (m*n, row-major, every entry written);
* ``R`` (m*m, row-major, every entry written);

and returns ``m``, the number of rows filled.  Jacobians are first order in
``dx`` with the attitude error ``C_true = (I - [psi x]) C_est``, so
``C_true a = C a + [(C a) x] psi`` and ``C_true^T a = C^T a - C^T [a x] psi``.
Lever arms and mounting rotations are body-frame quantities; the NED lever
arm is added to the curvilinear offset as metres (the offset's scale differs
from NED metres by less than 1e-3 within the re-anchoring distance, i.e. under
a millimetre for a metre-sized arm).

References: Groves (2013) eqs. 14.110-14.111 (GNSS position and velocity with
the lever arm: ``r_a = r_b + C_nb l_b``, ``v_a = v_b + C_nb (omega_ib x l_b)
- omega_ie x C_nb l_b``), section 16.2.2 (zero velocity and angular rate
updates), section 16.2.4 (non-holonomic constraints) and section 16.3
(odometer); Titterton and Weston (2004) eq. 3.52 (Euler-angle rates, used for
the attitude-measurement Jacobian).  Portable, numba-compatible.
"""

import math

from hybridnav.core._jit import jit
from hybridnav.core.earth import earth_rate_n
from hybridnav.core.frames import curvilinear_offset_from_geodetic
from hybridnav.core.ins15 import (
    ATT,
    BG,
    NOM_ACC_N,
    NOM_BG,
    NOM_MOUNT,
    NOM_NHC_GM,
    NOM_ODOMETER_SCALE,
    NOM_ORIGIN,
    NOM_POS,
    NOM_Q,
    NOM_SG,
    NOM_TIME_OFFSET,
    NOM_VEL,
    POS,
    SG,
    VEL,
    corrected_gyro,
    gnss_clock_offsets,
    has_scale_factors,
    layout_blocks,
    mount_offset,
    nhc_gm_offset,
    nominal_geodetic,
    odometer_scale_offset,
    quat_from_rotation_vector,
    time_offset_offset,
)
from hybridnav.core.rotation import dcm_from_quat, euler_from_dcm, wrap_pi


@jit
def _clear(z, H, R, m, n):
    for a in range(m):
        z[a] = 0.0
    for k in range(m * n):
        H[k] = 0.0
    for k in range(m * m):
        R[k] = 0.0


@jit
def _c_nb(nom):
    return dcm_from_quat((nom[NOM_Q], nom[NOM_Q + 1], nom[NOM_Q + 2], nom[NOM_Q + 3]))


@jit
def _put_skew(H, n, row0, col0, ax, ay, az, sign):
    """``H[row0:row0+3, col0:col0+3] = sign [a x]``."""
    H[(row0 + 0) * n + col0 + 1] = -sign * az
    H[(row0 + 0) * n + col0 + 2] = sign * ay
    H[(row0 + 1) * n + col0 + 0] = sign * az
    H[(row0 + 1) * n + col0 + 2] = -sign * ax
    H[(row0 + 2) * n + col0 + 0] = -sign * ay
    H[(row0 + 2) * n + col0 + 1] = sign * ax


@jit
def lever_arm_position_n(c, lever_x_m, lever_y_m, lever_z_m):
    """The antenna's position relative to the IMU in NED (Groves eq. 14.110): ``C_nb l_b``.

    ``c`` is ``C_nb`` (9, row-major), ``l_b`` the IMU-to-antenna lever arm in body axes [m].
    The one lever-arm position model: the strapdown filter (:func:`gnss_position`) and the
    seed's corrected filter (:mod:`hybridnav.core.engine_ahrs9`) both use it.
    """
    lnx = c[0] * lever_x_m + c[1] * lever_y_m + c[2] * lever_z_m
    lny = c[3] * lever_x_m + c[4] * lever_y_m + c[5] * lever_z_m
    lnz = c[6] * lever_x_m + c[7] * lever_y_m + c[8] * lever_z_m
    return lnx, lny, lnz


@jit
def lever_arm_velocity_terms_n(c, wx, wy, wz, lever_x_m, lever_y_m, lever_z_m, lat_rad):
    """The lever-arm terms of the antenna velocity (Groves eq. 14.111), NED [m/s].

    ``v_ant = v + C_nb (omega_ib x l_b) - omega_ie x (C_nb l_b)``: returns
    ``(C_nb (omega x l))`` as ``(onx, ony, onz)`` and ``omega_ie x (C_nb l)`` as ``(ex, ey, ez)``,
    with ``omega = (wx, wy, wz)`` the body angular rate [rad/s] (already corrected by the
    caller) and ``lat_rad`` the latitude of the Earth rate.  The one lever-arm velocity model
    (:func:`gnss_velocity`, :mod:`hybridnav.core.engine_ahrs9`).
    """
    # omega x l
    ox = wy * lever_z_m - wz * lever_y_m
    oy = wz * lever_x_m - wx * lever_z_m
    oz = wx * lever_y_m - wy * lever_x_m
    onx = c[0] * ox + c[1] * oy + c[2] * oz
    ony = c[3] * ox + c[4] * oy + c[5] * oz
    onz = c[6] * ox + c[7] * oy + c[8] * oz
    lnx, lny, lnz = lever_arm_position_n(c, lever_x_m, lever_y_m, lever_z_m)
    wie = earth_rate_n(lat_rad)
    ex = wie[1] * lnz - wie[2] * lny
    ey = wie[2] * lnx - wie[0] * lnz
    ez = wie[0] * lny - wie[1] * lnx
    return onx, ony, onz, ex, ey, ez


@jit
def gnss_position(nom, n, lat_rad, lon_rad, alt_hae_m, sigma_north_m, sigma_east_m, sigma_down_m,
                  lever_x_m, lever_y_m, lever_z_m, z, H, R):
    """GNSS antenna position (Groves eq. 14.110): ``p_ant = p + C_nb l_b`` in the curvilinear offset.

    ``z = offset(fix) - (p + C_nb l_b)``; ``H_pos = I``, ``H_psi = [(C_nb l_b) x]``;
    ``R = diag(sigma_north^2, sigma_east^2, sigma_down^2)``.

    With the residual IMU time-offset state ``tau`` (:mod:`hybridnav.core.ins15`: the fix at ``t``
    sees the INS state at ``t - tau``) the prediction is ``p + C_nb l_b - v_n tau`` with the nominal
    ``tau``, so ``H_tau = -v_n`` and ``H_vel = -tau I`` (the lever arm's own shift, ``omega x l tau``,
    is dropped: under a centimetre for a metre arm at 0.1 rad/s and 0.1 s).
    """
    m = 3
    _clear(z, H, R, m, n)
    c = _c_nb(nom)
    lnx, lny, lnz = lever_arm_position_n(c, lever_x_m, lever_y_m, lever_z_m)
    fn, fe, fd = curvilinear_offset_from_geodetic(
        lat_rad, lon_rad, alt_hae_m, nom[NOM_ORIGIN], nom[NOM_ORIGIN + 1], nom[NOM_ORIGIN + 2])
    sn, se, sd, _vn, _ve, _vd = gnss_clock_offsets(nom, n)
    z[0] = fn - (nom[NOM_POS] + lnx + sn)
    z[1] = fe - (nom[NOM_POS + 1] + lny + se)
    z[2] = fd - (nom[NOM_POS + 2] + lnz + sd)
    for a in range(3):
        H[a * n + POS + a] = 1.0
    _put_skew(H, n, 0, ATT, lnx, lny, lnz, 1.0)
    to = time_offset_offset(n, layout_blocks(nom))
    if to >= 0:
        for a in range(3):
            H[a * n + to] = -nom[NOM_VEL + a]
            H[a * n + VEL + a] = -nom[NOM_TIME_OFFSET]
    R[0] = sigma_north_m * sigma_north_m
    R[4] = sigma_east_m * sigma_east_m
    R[8] = sigma_down_m * sigma_down_m
    return m


@jit
def gnss_velocity(nom, n, vel_north_mps, vel_east_mps, vel_down_mps, sigma_north_mps, sigma_east_mps,
                  sigma_down_mps, lever_x_m, lever_y_m, lever_z_m, gyro_x_radps, gyro_y_radps, gyro_z_radps,
                  z, H, R):
    """GNSS antenna velocity (Groves eq. 14.111): ``v_ant = v + C_nb (omega_ib x l_b) - omega_ie x (C_nb l_b)``.

    ``gyro_*`` is the raw gyro sample at the fix time; it is corrected here with
    the nominal bias (and scale factor), so the Jacobian has the gyro-bias
    column ``H_bg = C_nb [l_b x] / (1 + s)`` (and ``H_sg = C_nb [l_b x] diag(omega) / (1 + s)``).
    ``H_vel = I``, ``H_psi = [(C_nb (omega x l_b)) x]`` (the small Earth-rate
    term's attitude dependence is dropped: below 1e-4 m/s per rad).

    With the residual IMU time-offset state ``tau`` (:func:`gnss_position`) the prediction is
    ``v_ant - a_n tau``, ``a_n`` the mechanisation's navigation-frame acceleration, low-passed
    (``nom[NOM_ACC_N:]``, an input here: its own error, ``[f_n x] psi tau``, is dropped), so
    ``H_tau = -a_n``.
    """
    m = 3
    _clear(z, H, R, m, n)
    c = _c_nb(nom)
    wx, wy, wz = corrected_gyro(nom, n, gyro_x_radps, gyro_y_radps, gyro_z_radps)
    lat, lon, h = nominal_geodetic(nom)
    onx, ony, onz, ex, ey, ez = lever_arm_velocity_terms_n(c, wx, wy, wz, lever_x_m, lever_y_m, lever_z_m, lat)
    _pn, _pe, _pd, sn, se, sd = gnss_clock_offsets(nom, n)
    z[0] = vel_north_mps - (nom[NOM_VEL] + onx - ex + sn)
    z[1] = vel_east_mps - (nom[NOM_VEL + 1] + ony - ey + se)
    z[2] = vel_down_mps - (nom[NOM_VEL + 2] + onz - ez + sd)
    for a in range(3):
        H[a * n + VEL + a] = 1.0
    to = time_offset_offset(n, layout_blocks(nom))
    if to >= 0:
        for a in range(3):
            H[a * n + to] = -nom[NOM_ACC_N + a]
    _put_skew(H, n, 0, ATT, onx, ony, onz, 1.0)
    _gyro_lever_columns(nom, n, c, 0, 3, lever_x_m, lever_y_m, lever_z_m, wx, wy, wz, H)
    R[0] = sigma_north_mps * sigma_north_mps
    R[4] = sigma_east_mps * sigma_east_mps
    R[8] = sigma_down_mps * sigma_down_mps
    return m


@jit
def _vehicle_velocity_rows(nom, n, c_vb, rows0, nrows, z, H):
    """``z[a] = -(C_vb C_nb^T v)[rows0 + a]`` and its Jacobian rows (velocity and attitude)."""
    c = _c_nb(nom)
    vx = nom[NOM_VEL]
    vy = nom[NOM_VEL + 1]
    vz = nom[NOM_VEL + 2]
    for a in range(nrows):
        r = rows0 + a
        # M_r = row r of C_vb C_nb^T: M_r[j] = sum_k C_vb[r, k] C_nb[j, k]
        m0 = c_vb[3 * r] * c[0] + c_vb[3 * r + 1] * c[1] + c_vb[3 * r + 2] * c[2]
        m1 = c_vb[3 * r] * c[3] + c_vb[3 * r + 1] * c[4] + c_vb[3 * r + 2] * c[5]
        m2 = c_vb[3 * r] * c[6] + c_vb[3 * r + 1] * c[7] + c_vb[3 * r + 2] * c[8]
        z[a] -= m0 * vx + m1 * vy + m2 * vz
        H[a * n + VEL + 0] = m0
        H[a * n + VEL + 1] = m1
        H[a * n + VEL + 2] = m2
        # -(M_r [v x]) = -(M_r x v)
        H[a * n + ATT + 0] = -(m1 * vz - m2 * vy)
        H[a * n + ATT + 1] = -(m2 * vx - m0 * vz)
        H[a * n + ATT + 2] = -(m0 * vy - m1 * vx)


@jit
def mounted_c_vb(nom, n, c_vb):
    """The IMU-to-vehicle rotation the vehicle constraints use (9-tuple, row-major): the given ``c_vb``, or
    with the mount states (:mod:`hybridnav.core.ins15`) ``C_vb(mu) = exp([mu x]) C_vb``, the IMU turned
    further by the nominal angles ``mu = (0, pitch, yaw)`` of ``nom[NOM_MOUNT:]`` about the vehicle's y
    and z axes."""
    if mount_offset(n, layout_blocks(nom)) < 0:
        return (c_vb[0], c_vb[1], c_vb[2], c_vb[3], c_vb[4], c_vb[5], c_vb[6], c_vb[7], c_vb[8])
    # exp([mu x]) = C(q(mu)) (inject_error's q(-psi) is I - [psi x])
    m = dcm_from_quat(quat_from_rotation_vector(0.0, nom[NOM_MOUNT], nom[NOM_MOUNT + 1]))
    return (m[0] * c_vb[0] + m[1] * c_vb[3] + m[2] * c_vb[6], m[0] * c_vb[1] + m[1] * c_vb[4] + m[2] * c_vb[7],
            m[0] * c_vb[2] + m[1] * c_vb[5] + m[2] * c_vb[8], m[3] * c_vb[0] + m[4] * c_vb[3] + m[5] * c_vb[6],
            m[3] * c_vb[1] + m[4] * c_vb[4] + m[5] * c_vb[7], m[3] * c_vb[2] + m[4] * c_vb[5] + m[5] * c_vb[8],
            m[6] * c_vb[0] + m[7] * c_vb[3] + m[8] * c_vb[6], m[6] * c_vb[1] + m[7] * c_vb[4] + m[8] * c_vb[7],
            m[6] * c_vb[2] + m[7] * c_vb[5] + m[8] * c_vb[8])


@jit
def _mount_columns(nom, n, c_vb, rows0, nrows, lever_x_m, lever_y_m, lever_z_m, gyro_x_radps, gyro_y_radps,
                   gyro_z_radps, H):
    """Rows ``a < nrows`` of ``H``: the mount states' columns of ``v_v[rows0 + a]`` (nothing without them).

    ``C_vb_true = (I + [dmu x]) C_vb(mu)``, so ``v_v_true = v_v + dmu x v_v = v_v - [v_v x] dmu`` with
    ``v_v = C_vb(mu) (C_nb^T v_n + omega x l_b)`` at the nominal (``c_vb`` the mounted rotation,
    :func:`mounted_c_vb`) and ``dmu = (0, pitch, yaw)``: the pitch and yaw columns of row ``r`` of
    ``-[v_v x]``, forward ``(v_z, -v_y)``, lateral ``(0, v_x)``, vertical ``(-v_x, 0)`` (a nose-up
    IMU sees the forward travel as a downward body velocity).
    """
    mo = mount_offset(n, layout_blocks(nom))
    if mo < 0:
        return
    c = _c_nb(nom)
    vx = nom[NOM_VEL]
    vy = nom[NOM_VEL + 1]
    vz = nom[NOM_VEL + 2]
    wx, wy, wz = corrected_gyro(nom, n, gyro_x_radps, gyro_y_radps, gyro_z_radps)
    # v_b = C_nb^T v_n + omega x l
    bx = c[0] * vx + c[3] * vy + c[6] * vz + (wy * lever_z_m - wz * lever_y_m)
    by = c[1] * vx + c[4] * vy + c[7] * vz + (wz * lever_x_m - wx * lever_z_m)
    bz = c[2] * vx + c[5] * vy + c[8] * vz + (wx * lever_y_m - wy * lever_x_m)
    v0 = c_vb[0] * bx + c_vb[1] * by + c_vb[2] * bz
    v1 = c_vb[3] * bx + c_vb[4] * by + c_vb[5] * bz
    v2 = c_vb[6] * bx + c_vb[7] * by + c_vb[8] * bz
    for a in range(nrows):
        r = rows0 + a
        if r == 0:
            H[a * n + mo] = v2
            H[a * n + mo + 1] = -v1
        elif r == 1:
            H[a * n + mo] = 0.0
            H[a * n + mo + 1] = v0
        else:
            H[a * n + mo] = -v0
            H[a * n + mo + 1] = 0.0


@jit
def _gyro_lever_columns(nom, n, rot, rows0, nrows, lever_x_m, lever_y_m, lever_z_m, wx, wy, wz, H):
    """Rows ``a < nrows`` of ``H``: the gyro-bias (and scale-factor) columns of ``rot (omega x l_b)``,
    ``rot`` (9, row-major; its rows from ``rows0``) a rotation out of the body frame (``C_nb`` for
    the GNSS antenna, ``C_vb`` for the NHC point), ``omega`` the corrected gyro ``wx, wy, wz``:
    ``H_bg = rot [l_b x] / (1 + s)``, ``H_sg = H_bg diag(omega)`` (d(omega)/d(b) = -1/(1+s),
    d(omega)/d(s) = -omega/(1+s) per axis, and ``omega x l = -[l x] omega``)."""
    lx = lever_x_m
    ly = lever_y_m
    lz = lever_z_m
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    if has_scale_factors(n):
        s0 = nom[NOM_SG]
        s1 = nom[NOM_SG + 1]
        s2 = nom[NOM_SG + 2]
    for a in range(nrows):
        r = rows0 + a
        c0 = rot[3 * r]
        c1 = rot[3 * r + 1]
        c2 = rot[3 * r + 2]
        # row r of rot [l x], [l x] = [[0,-lz,ly],[lz,0,-lx],[-ly,lx,0]]
        h0 = c1 * lz - c2 * ly
        h1 = -c0 * lz + c2 * lx
        h2 = c0 * ly - c1 * lx
        H[a * n + BG + 0] = h0 / (1.0 + s0)
        H[a * n + BG + 1] = h1 / (1.0 + s1)
        H[a * n + BG + 2] = h2 / (1.0 + s2)
        if has_scale_factors(n):
            H[a * n + SG + 0] = h0 * wx / (1.0 + s0)
            H[a * n + SG + 1] = h1 * wy / (1.0 + s1)
            H[a * n + SG + 2] = h2 * wz / (1.0 + s2)


@jit
def _lever_arm_rows(nom, n, c_vb, rows0, nrows, lever_x_m, lever_y_m, lever_z_m, gyro_x_radps, gyro_y_radps,
                    gyro_z_radps, z, H):
    """``z[a] -= (C_vb (omega x l_b))[rows0 + a]`` and its gyro-bias (and scale-factor) Jacobian columns
    (:func:`_gyro_lever_columns`), ``omega`` the raw gyro corrected with the nominal bias (and scale
    factor), as :func:`gnss_velocity`'s lever arm."""
    wx, wy, wz = corrected_gyro(nom, n, gyro_x_radps, gyro_y_radps, gyro_z_radps)
    lx = lever_x_m
    ly = lever_y_m
    lz = lever_z_m
    # omega x l
    ox = wy * lz - wz * ly
    oy = wz * lx - wx * lz
    oz = wx * ly - wy * lx
    for a in range(nrows):
        r = rows0 + a
        z[a] -= c_vb[3 * r] * ox + c_vb[3 * r + 1] * oy + c_vb[3 * r + 2] * oz
    _gyro_lever_columns(nom, n, c_vb, rows0, nrows, lever_x_m, lever_y_m, lever_z_m, wx, wy, wz, H)


@jit
def non_holonomic(nom, n, c_vb, sigma_lateral_mps, sigma_vertical_mps, lever_x_m, lever_y_m, lever_z_m,
                  gyro_x_radps, gyro_y_radps, gyro_z_radps, z, H, R):
    """Non-holonomic constraint (Groves section 16.2.4): the lateral and vertical vehicle-frame velocity of
    the point where the constraint holds (a car: the middle of the rear axle, on the ground) are 0.

    ``v_v = C_vb (C_nb^T v_n + omega_ib_b x l_b)`` with ``C_vb`` (9, row-major) the IMU-to-vehicle
    mounting rotation (vehicle x forward, y right, z down) and ``l_b`` from the IMU to that point in
    body axes; ``gyro_*`` the raw gyro sample, corrected here with
    the nominal bias (and scale factor).  The Earth-rate part of the point's velocity
    (``omega_ie x l``, below 1e-4 m/s per metre of arm) is dropped.
    ``z = (0 - v_v[1], 0 - v_v[2])``; ``H_vel = (C_vb C_nb^T)[1:3]``,
    ``H_psi = -(C_vb C_nb^T [v_n x])[1:3]``, ``H_bg = (C_vb [l_b x])[1:3] / (1 + s)`` (and
    ``H_sg = H_bg diag(omega)``).  ``l_b = 0``: the constraint at the IMU.

    With the NHC Gauss-Markov states (``n`` 17, 23: :mod:`hybridnav.core.ins15`) the point's
    lateral and vertical velocity are not 0 but those states ``x``: the measurement is
    ``v_v[1:3] - x = 0``, so ``z = (x - v_v)[1:3]`` with the nominal ``x`` and ``H_x = -I``;
    ``sigma_*`` are then the white part of the violation.

    With the mount states (:mod:`hybridnav.core.ins15`) ``C_vb`` is corrected by their nominal angles
    (:func:`mounted_c_vb`) and ``H`` has their columns (:func:`_mount_columns`): the lateral row
    ``v_x`` for the yaw, the vertical row ``-v_x`` for the pitch.
    """
    m = 2
    _clear(z, H, R, m, n)
    cv = mounted_c_vb(nom, n, c_vb)
    _vehicle_velocity_rows(nom, n, cv, 1, 2, z, H)
    if lever_x_m != 0.0 or lever_y_m != 0.0 or lever_z_m != 0.0:
        _lever_arm_rows(nom, n, cv, 1, 2, lever_x_m, lever_y_m, lever_z_m, gyro_x_radps, gyro_y_radps,
                        gyro_z_radps, z, H)
    _mount_columns(nom, n, cv, 1, 2, lever_x_m, lever_y_m, lever_z_m, gyro_x_radps, gyro_y_radps, gyro_z_radps, H)
    gm = nhc_gm_offset(n, layout_blocks(nom))
    if gm >= 0:
        z[0] += nom[NOM_NHC_GM]
        z[1] += nom[NOM_NHC_GM + 1]
        H[0 * n + gm] = -1.0
        H[1 * n + gm + 1] = -1.0
    R[0] = sigma_lateral_mps * sigma_lateral_mps
    R[3] = sigma_vertical_mps * sigma_vertical_mps
    return m


@jit
def vehicle_forward_speed(c_vb, q0, q1, q2, q3, vel_north_mps, vel_east_mps, vel_down_mps):
    """The forward vehicle-frame speed ``(C_vb C_nb^T v_n)[0]`` [m/s] of an attitude ``q_nb = (q0, q1, q2,
    q3)`` and a NED velocity, ``c_vb`` the IMU-to-vehicle rotation (9, row-major; :func:`mounted_c_vb`)."""
    c = dcm_from_quat((q0, q1, q2, q3))
    # row 0 of C_vb C_nb^T: M_0[j] = sum_k C_vb[0, k] C_nb[j, k]
    m0 = c_vb[0] * c[0] + c_vb[1] * c[1] + c_vb[2] * c[2]
    m1 = c_vb[0] * c[3] + c_vb[1] * c[4] + c_vb[2] * c[5]
    m2 = c_vb[0] * c[6] + c_vb[1] * c[7] + c_vb[2] * c[8]
    return m0 * vel_north_mps + m1 * vel_east_mps + m2 * vel_down_mps


@jit
def odometer_speed(nom, n, c_vb, speed_mps, sigma_mps, v_fwd_then_mps, z, H, R):
    """Odometer (Groves section 16.3): forward vehicle-frame speed ``v_fwd = (C_vb C_nb^T v_n)[0]``,
    with a scale factor and a delay.

    ``v_fwd_then_mps``: NaN for an odometer that reads the current speed; for one whose speed
    describes the vehicle a delay ``d`` before its row (a speed estimated over a window of samples
    describes the window's centre), the filter's prediction of the forward speed at ``t - d`` from its
    own history (:func:`hybridnav.core.ins15_filter.odometer_history_speed`: the nominal speed stored
    then plus the corrections applied since).  With the odometer scale-factor state
    (``LAYOUT_ODOMETER_SCALE``) the measured speed is ``(1 + s) v_pred``, ``s`` the nominal
    ``nom[NOM_ODOMETER_SCALE]``, ``v_pred`` the current ``v_fwd`` or ``v_fwd_then_mps``.  So, with
    ``dx = true - estimated``:

        ``z = speed - (1 + s) v_pred``
        ``H_vel, H_psi, H_mount = (1 + s)`` times those of the current ``v_fwd`` (:func:`non_holonomic`'s
        row 0: the mount columns ``(v_z, -v_y)``); ``H_s = +v_pred`` (a larger true scale factor makes
        the measured speed larger, so ``z`` grows with it)

    The delayed row takes the current columns: the velocity, attitude and mount errors are taken as
    constant over the delay (their growth over 2 s of GNSS-aided driving is below an odometer's
    noise; the corrections applied meanwhile are in ``v_fwd_then_mps`` already).  With
    ``v_fwd_then_mps`` NaN and without the state, exactly ``z = speed - v_fwd``.
    """
    m = 1
    _clear(z, H, R, m, n)
    cv = mounted_c_vb(nom, n, c_vb)
    _vehicle_velocity_rows(nom, n, cv, 0, 1, z, H)
    _mount_columns(nom, n, cv, 0, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, H)
    # _vehicle_velocity_rows wrote z[0] = -v_fwd
    v_fwd = -z[0]
    if not math.isnan(v_fwd_then_mps):
        v_fwd = v_fwd_then_mps
    od = odometer_scale_offset(n, layout_blocks(nom))
    if od >= 0:
        k_scale = 1.0 + nom[NOM_ODOMETER_SCALE]
        # z = speed - (1 + s) v_pred; H = (1 + s) dv_pred/dx, H_s = v_pred
        for j in range(n):
            H[j] *= k_scale
        H[od] = v_fwd
        v_fwd *= k_scale
    z[0] = speed_mps - v_fwd
    R[0] = sigma_mps * sigma_mps
    return m


@jit
def zero_velocity(nom, n, sigma_mps, z, H, R):
    """Zero-velocity update (Groves section 16.2.2): ``v_n = 0``; ``z = -v``, ``H_vel = I``."""
    m = 3
    _clear(z, H, R, m, n)
    for a in range(3):
        z[a] = -nom[NOM_VEL + a]
        H[a * n + VEL + a] = 1.0
        R[a * 3 + a] = sigma_mps * sigma_mps
    return m


@jit
def zero_angular_rate(nom, n, gyro_x_radps, gyro_y_radps, gyro_z_radps, sigma_x_radps, sigma_y_radps,
                      sigma_z_radps, z, H, R):
    """Zero angular-rate update (Groves section 16.2.2): a static IMU turns with the Earth only.

    Each body axis has its own 1-sigma (the gyro's white noise differs between the axes of a
    vibrating vehicle).  The raw gyro (mean over the static window) is predicted as
    ``(1 + s) C_nb^T omega_ie_n + b``; ``z`` = measured - predicted;
    ``H_bg = I``, ``H_psi = -(1 + s) C_nb^T [omega_ie x]``, ``H_sg = diag(C_nb^T omega_ie)``.
    """
    m = 3
    _clear(z, H, R, m, n)
    c = _c_nb(nom)
    lat, lon, h = nominal_geodetic(nom)
    w = earth_rate_n(lat)
    meas = (gyro_x_radps, gyro_y_radps, gyro_z_radps)
    sigmas = (sigma_x_radps, sigma_y_radps, sigma_z_radps)
    for a in range(3):
        # (C^T w)[a] = sum_k C[k, a] w[k]
        wb = c[a] * w[0] + c[3 + a] * w[1] + c[6 + a] * w[2]
        s = 0.0
        if has_scale_factors(n):
            s = nom[NOM_SG + a]
            H[a * n + SG + a] = wb
        z[a] = meas[a] - ((1.0 + s) * wb + nom[NOM_BG + a])
        H[a * n + BG + a] = 1.0
        # row a of C^T [w x]: entry j = (C[:, a] x w)[j]
        ca0 = c[a]
        ca1 = c[3 + a]
        ca2 = c[6 + a]
        H[a * n + ATT + 0] = -(1.0 + s) * (ca1 * w[2] - ca2 * w[1])
        H[a * n + ATT + 1] = -(1.0 + s) * (ca2 * w[0] - ca0 * w[2])
        H[a * n + ATT + 2] = -(1.0 + s) * (ca0 * w[1] - ca1 * w[0])
        R[a * 3 + a] = sigmas[a] * sigmas[a]
    return m


@jit
def attitude_euler(nom, n, roll_rad, pitch_rad, yaw_rad, sigma_roll_rad, sigma_pitch_rad, sigma_yaw_rad,
                   use_roll, use_pitch, use_yaw, z, H, R):
    """Roll, pitch and/or yaw (ZYX, e.g. from the IMU's AHRS or a magnetometer heading) as a measurement.

    ``z`` = measured - nominal Euler angle (yaw and roll wrapped to (-pi, pi]);
    ``H_psi = -E^-1`` with ``E`` the Euler-rate matrix resolved in NED
    (Titterton and Weston eq. 3.52 with ``omega`` in n): the rows are
    roll ``-(cy/cp, sy/cp, 0)``, pitch ``-(-sy, cy, 0)``, yaw ``-(tp cy, tp sy, 1)``
    (``cy = cos yaw``, ``tp = tan pitch``).  Only the components with
    ``use_* == 1`` are included, in the order roll, pitch, yaw.
    """
    m = use_roll + use_pitch + use_yaw
    _clear(z, H, R, m, n)
    c = _c_nb(nom)
    r, p, y = euler_from_dcm(c)
    cy = math.cos(y)
    sy = math.sin(y)
    cp = math.cos(p)
    tp = math.tan(p)
    a = 0
    if use_roll == 1:
        z[a] = wrap_pi(roll_rad - r)
        H[a * n + ATT + 0] = -cy / cp
        H[a * n + ATT + 1] = -sy / cp
        R[a * m + a] = sigma_roll_rad * sigma_roll_rad
        a += 1
    if use_pitch == 1:
        z[a] = pitch_rad - p
        H[a * n + ATT + 0] = sy
        H[a * n + ATT + 1] = -cy
        R[a * m + a] = sigma_pitch_rad * sigma_pitch_rad
        a += 1
    if use_yaw == 1:
        z[a] = wrap_pi(yaw_rad - y)
        H[a * n + ATT + 0] = -tp * cy
        H[a * n + ATT + 1] = -tp * sy
        H[a * n + ATT + 2] = -1.0
        R[a * m + a] = sigma_yaw_rad * sigma_yaw_rad
        a += 1
    return m
