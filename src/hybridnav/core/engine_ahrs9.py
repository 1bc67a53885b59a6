"""The seed's runtime around its 9-state filter, as one compiled event loop (THESIS.md sections 4-5).

:func:`ahrs9_run` takes a block of IMU samples (rows of :mod:`hybridnav.core.stream`) and the
GNSS fix table of one filter and does, sample by sample, everything the seed's program did
between the devices and the filter; the host (:class:`hybridnav.fusion.runners.Ahrs9Runner`)
calls it for a whole log at once or for one sample at a time (a live source), with the same
arithmetic.  The filter steps it calls (:func:`filter_initialise`, :func:`filter_predict`,
:func:`filter_update_fix`, :func:`filter_row`) are also what
:class:`hybridnav.fusion.filters.Ahrs9Filter` calls: one implementation.

Per sample, in this order:

1. **Checks.**  A sample with a non-finite time, specific force or angle, or a time not after
   the previous accepted one, is counted and skipped (the next accepted sample's step spans
   it); a stale row (``IM_STALE``) likewise.
2. **Fixes due** (``FX_T <= t``, in table order), before the sample, as the seed queued them:
   a filter not yet initialised is initialised from the first fix allowed to (``USE_INIT``)
   whose measurement time is at or after the end of the convergence wait (fixes before it are
   counted ``before_init``); the filter starts at the fix's measurement time.  A fix due
   after that waits for this sample's prediction.
3. **Convergence wait**: samples before ``t_first + convergence_s`` are dropped.
4. **Angles**: the device's convention to NED ZYX (``AC_EULER``), then **levelling**: during
   ``[end of convergence, + levelling_s)`` the angles are used as given while their circular
   mean is taken; afterwards the mean roll (or roll and pitch) replaces the AHRS value.  The
   faithful model gets the NWU angles of that (its printed matrix is the seed's).
5. Samples before the initialisation are dropped (``dropped_before_init``).
6. **Prediction** over ``t - t_filter`` (none for a sample at the initialising instant), then
   the fixes due (``USE_UPDATE``) as one batch update each (the corrected model's moved from the
   antenna to the IMU, gated, and re-acquiring after an outage: :func:`filter_update_fix`), then
   the solution row.

The accelerometer calibration is applied by the host to the samples before they get here
(:func:`hybridnav.sensors.calibration.apply`, for every filter of the IMU).

State: ``st`` (floats, ``AS_*``) and ``ist`` (ints, ``AI_*``: flags, the next fix, counters)
hold the runtime; ``fs`` (``FS_*``) the filter's own scalars (time, offset origin,
declination, last attitude and acceleration).  Settings: ``cfg`` (``AF_*``) and ``icfg``
(``AC_*``).  Portable (``math`` and ``hybridnav.core.*``), numba-compatible, no allocation.
"""

import math

from hybridnav.core import ahrs9 as k
from hybridnav.core._jit import jit
from hybridnav.core.constants import RAD_DEG
from hybridnav.core.ekf import ekf_update
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.core.measurements import lever_arm_position_n, lever_arm_velocity_terms_n
from hybridnav.core.rotation import (
    dcm_about_down,
    dcm_from_euler,
    dcm_thesis,
    euler_from_dcm,
    euler_device_to_ned,
    euler_nwu_to_ned,
    mat3_mul,
)
from hybridnav.core.status import STATUS_GATE_REJECTED, STATUS_OK
from hybridnav.core.stream import (
    EVENT_DECLINATION,
    EVENT_DONE,
    FX_ALT,
    FX_DECL,
    FX_LAT,
    FX_LON,
    FX_SIG,
    FX_SIGV,
    FX_SIZE,
    FX_T,
    FX_USE,
    FX_VEL,
    IM_ACC,
    IM_EULER,
    IM_GYRO,
    IM_SIZE,
    IM_STALE,
    IM_T,
    ROW_ACC,
    ROW_ALT,
    ROW_ATT,
    ROW_LAT,
    ROW_LON,
    ROW_SIG,
    ROW_SIG_ATT,
    ROW_SIG_VEL,
    ROW_SIZE,
    ROW_T,
    ROW_UPDATE,
    ROW_VEL,
    USE_INIT,
    USE_UPDATE,
)

# integer settings (icfg)
AC_FAITHFUL = 0  # 1: the faithful model, 0: the corrected one
AC_EULER = 1  # the device's Euler convention: rotation.EULER_NED, EULER_NWU or EULER_ENU
AC_LEVELLING = 2  # LEVEL_OFF, LEVEL_ROLL_PITCH, LEVEL_ROLL
AC_VD_PSEUDO = 3  # 1: measure vD = 0 at fixes without a vertical velocity (the seed's R)
AC_DECL_FROM_FIX = 4  # 1: the declination of the initialising fix (FX_DECL); 0: AF_DECL
AC_REACQUIRE_AFTER = 5  # corrected model: consistent gate-rejected fixes before a reset (0: never)
AC_SIZE = 6
LEVEL_OFF = 0
LEVEL_ROLL_PITCH = 1
LEVEL_ROLL = 2

# float settings (cfg)
AF_CONV_S = 0  # convergence wait [s]
AF_LEV_S = 1  # levelling window [s]
AF_PCOV = 2  # the seed's Pcov: latitude/longitude variance [rad^2]
AF_VCOV = 3  # the seed's Vcov: north/east velocity variance [(m/s)^2]
AF_HCOV = 4  # the seed's Hcov: height variance [m^2]
AF_VD_VAR = 5  # down-velocity variance [(m/s)^2]
AF_Q_VEL_PSD = 6  # corrected model: velocity noise density [m^2/s^3]
AF_Q_BIAS_PSD = 7  # corrected model: bias random-walk density [m^2/s^5]
AF_R_EW = 8  # faithful model: east-west radius [m]
AF_R_NS = 9  # faithful model: north-south radius [m]
AF_GRAVITY = 10  # faithful model: gravity [m/s^2]
AF_REANCHOR_M = 11  # corrected model: re-anchoring distance [m]
AF_DECL = 12  # fixed declination [rad] (AC_DECL_FROM_FIX 0)
AF_P0 = 13  # 9: initial covariance diagonal (model units)
AF_GATE = 22  # 7: corrected model: the NIS gate for a fix of m rows at AF_GATE + m (0: no gate)
AF_REACQ_TOL = 29  # corrected model: re-acquisition consistency tolerance [combined sigmas]
AF_LEVER = 30  # 3: corrected model: IMU-to-antenna lever arm, body axes [m]
AF_SIZE = 33

# filter scalars (fs)
FS_T = 0  # time of the state [s]
FS_ORIGIN = 1  # 3: corrected model's offset origin lat0, lon0 [rad], h0 [m]
FS_DECL = 4  # declination in use [rad]
FS_INIT = 5  # 1.0 once initialised
FS_ATT = 6  # 3: the attitude of the last prediction (ZYX NED, after declination) [rad]
FS_ACC_N = 9  # 3: the navigation-frame acceleration of the last prediction [m/s^2]
FS_UPDATED = 12  # 1.0 when a GNSS update was applied since the last row
FS_REANCHORS = 13  # re-anchorings so far
FS_GYRO = 14  # 3: the body rate of the last prediction [rad/s] (NaN: none), for the lever arm
FS_T_ACCEPT = 17  # time of the last accepted GNSS update [s] (the initialisation's at first)
FS_RQ_N = 18  # consecutive, mutually consistent gate-rejected fixes (re-acquisition)
FS_RQ_T = 19  # time of the last of them [s]
FS_RQ_D = 20  # 3: its position innovation north, east, down [m]
FS_RQ_R = 23  # 3: its position variances [m^2]
FS_RESETS = 26  # re-acquisitions (position resets to the fixes) so far
FS_RQ_V = 27  # 3: the last rejected fix's velocity innovation north, east, down [m/s] (NaN: not measured)
FS_SIZE = 30

# runtime floats (st)
AS_T_KEPT = 0  # time of the last accepted sample
AS_CONV_END = 1  # end of the convergence wait
AS_LEV = 2  # 4: sums of sin/cos roll and sin/cos pitch over the levelling window
AS_HELD = 6  # 2: the held roll and pitch [rad, NED]
AS_SIZE = 8

# runtime ints (ist): flags, the next fix, and the counters the host reports
AI_HAVE_FIRST = 0
AI_HELD = 1  # 1 once the levelling window has closed with samples
AI_LEV_N = 2  # samples in the levelling sums
AI_NEXT_FIX = 3  # index of the next fix of the table
AI_EVENT_FIX = 4  # the fix of an EVENT_DECLINATION
AI_SAMPLES = 5
AI_NONFINITE = 6
AI_BACKWARDS = 7
AI_DUPLICATE = 8
AI_STALE = 9
AI_CONVERGENCE = 10
AI_BEFORE_INIT = 11  # samples dropped before the initialisation
AI_PROCESSED = 12
AI_FIX_BEFORE_INIT = 13  # fixes due before the filter could start
AI_USED_INIT = 14
AI_USED_UPDATE = 15
AI_UPDATE_REJECTED = 16  # + status code (9 slots)
AI_PREDICT_REJECTED = 25  # + status code (9 slots)
AI_SIZE = 34


@jit
def _finite3(buf, i):
    return math.isfinite(buf[i]) and math.isfinite(buf[i + 1]) and math.isfinite(buf[i + 2])


@jit
def filter_initialise(cfg, icfg, x, P, fs, t_s, lat_deg, lon_deg, alt_hae_m, vn, ve, vd, declination_rad):
    """Start the filter at a fix (seed section 4.4.1.8): biases zero, ``P = diag(AF_P0)``.

    ``alt_hae_m`` is the ellipsoidal height (the seed put the MSL altitude here, a defect not
    reproduced); a non-finite velocity component starts at 0.
    """
    lat = lat_deg / RAD_DEG
    lon = lon_deg / RAD_DEG
    n = k.N_STATE
    for i in range(n):
        x[i] = 0.0
    for i in range(n * n):
        P[i] = 0.0
    for i in range(n):
        P[i * n + i] = cfg[AF_P0 + i]
    if icfg[AC_FAITHFUL] == 1:
        x[k.POS0] = lat
        x[k.POS0 + 1] = lon
        x[k.POS0 + 2] = alt_hae_m
    fs[FS_ORIGIN] = lat
    fs[FS_ORIGIN + 1] = lon
    fs[FS_ORIGIN + 2] = alt_hae_m
    x[k.VEL0] = vn if math.isfinite(vn) else 0.0
    x[k.VEL0 + 1] = ve if math.isfinite(ve) else 0.0
    x[k.VEL0 + 2] = vd if math.isfinite(vd) else 0.0
    fs[FS_T] = t_s
    fs[FS_DECL] = declination_rad
    fs[FS_INIT] = 1.0
    fs[FS_UPDATED] = 0.0
    fs[FS_T_ACCEPT] = t_s
    fs[FS_RQ_N] = 0.0
    for i in range(3):
        fs[FS_ATT + i] = math.nan
        fs[FS_ACC_N + i] = math.nan
        fs[FS_GYRO + i] = math.nan


@jit
def filter_predict(cfg, icfg, x, P, fs, work, q_diag, t_s, ax, ay, az, roll, pitch, yaw, gx, gy, gz):
    """Propagate to ``t_s`` with one sample (angles as the model takes them, module docstring).

    The attitude used (``R_dec`` times the model's matrix, as ZYX NED angles), the
    navigation-frame acceleration and the body rate ``gx, gy, gz`` [rad/s] (NaN: none; only the
    corrected model's lever arm reads it) go to ``fs``; the corrected model re-anchors its offset
    origin when the offset passes ``AF_REANCHOR_M`` (the covariance is kept: metres along the
    same local axes).  Returns the kernel status (``STATUS_OK``: committed).
    """
    dt = t_s - fs[FS_T]
    v0 = x[k.VEL0]
    v1 = x[k.VEL0 + 1]
    v2 = x[k.VEL0 + 2]
    decl = fs[FS_DECL]
    if icfg[AC_FAITHFUL] == 1:
        st = k.faithful_predict(x, P, ax, ay, az, roll, pitch, yaw, dt, decl, cfg[AF_R_EW], cfg[AF_R_NS],
                                cfg[AF_GRAVITY], q_diag, work)
    else:
        st = k.corrected_predict(x, P, ax, ay, az, roll, pitch, yaw, dt, decl, fs[FS_ORIGIN], fs[FS_ORIGIN + 1],
                                 fs[FS_ORIGIN + 2], cfg[AF_Q_VEL_PSD], cfg[AF_Q_BIAS_PSD], work)
    if st != STATUS_OK:
        return st
    fs[FS_T] = t_s
    fs[FS_GYRO] = gx
    fs[FS_GYRO + 1] = gy
    fs[FS_GYRO + 2] = gz
    fs[FS_ACC_N] = (x[k.VEL0] - v0) / dt
    fs[FS_ACC_N + 1] = (x[k.VEL0 + 1] - v1) / dt
    fs[FS_ACC_N + 2] = (x[k.VEL0 + 2] - v2) / dt
    if icfg[AC_FAITHFUL] == 1:
        c = mat3_mul(dcm_about_down(decl), dcm_thesis(roll, pitch, yaw))
    else:
        # corrected_predict leaves R_dec C_nb in the work buffer
        w = k.W_C
        c = (work[w], work[w + 1], work[w + 2], work[w + 3], work[w + 4], work[w + 5], work[w + 6],
             work[w + 7], work[w + 8])
    r, p, y = euler_from_dcm(c)
    fs[FS_ATT] = r
    fs[FS_ATT + 1] = p
    fs[FS_ATT + 2] = y
    if icfg[AC_FAITHFUL] == 0:
        pn = x[k.POS0]
        pe = x[k.POS0 + 1]
        pd = x[k.POS0 + 2]
        lim = cfg[AF_REANCHOR_M]
        if math.sqrt(pn * pn + pe * pe) > lim or abs(pd) > lim:
            lat, lon, h = geodetic_from_curvilinear_offset(pn, pe, pd, fs[FS_ORIGIN], fs[FS_ORIGIN + 1],
                                                           fs[FS_ORIGIN + 2])
            fs[FS_ORIGIN] = lat
            fs[FS_ORIGIN + 1] = lon
            fs[FS_ORIGIN + 2] = h
            x[k.POS0] = 0.0
            x[k.POS0 + 1] = 0.0
            x[k.POS0 + 2] = 0.0
            fs[FS_REANCHORS] += 1.0
    return STATUS_OK


@jit
def filter_geodetic(icfg, x, fs):
    """The filter's position ``(lat_rad, lon_rad, alt_hae_m)`` in double precision."""
    if icfg[AC_FAITHFUL] == 1:
        return x[k.POS0], x[k.POS0 + 1], x[k.POS0 + 2]
    return geodetic_from_curvilinear_offset(x[k.POS0], x[k.POS0 + 1], x[k.POS0 + 2], fs[FS_ORIGIN],
                                            fs[FS_ORIGIN + 1], fs[FS_ORIGIN + 2])


@jit
def filter_update_fix(cfg, icfg, x, P, fs, uwork, z, H, R, lat_deg, lon_deg, alt_hae_m, vn, ve, vd,
                      sig_n, sig_e, sig_d, sig_vn, sig_ve, sig_vd):
    """One GNSS fix as one batch update (seed section 4.1.3, ``H = [I6 | 0]`` on the measured rows).

    Position sigmas [m] that are NaN take the seed's R (``AF_PCOV`` for latitude and longitude,
    converted to metres at the fix for the corrected model; ``AF_HCOV`` for height); the faithful
    model converts metres to radians with its own radii.  A NaN north or east velocity is not
    measured; a NaN down velocity is the seed's pseudo-measurement ``vD = 0`` (``AC_VD_PSEUDO``)
    with ``AF_VD_VAR``.  Velocity sigmas that are NaN take ``AF_VCOV`` / ``AF_VD_VAR``.  The
    faithful model updates in the standard form, ungated, the IMU taken at the antenna: the seed.
    The corrected one: the antenna lever arm (:func:`_antenna_lever_arm`), the Joseph form, the
    chi-square gate ``AF_GATE + m`` and, when the gate rejects, the re-acquisition
    (:func:`_reacquire`).
    Returns ``(status, nis, m, reset)``: the status and NIS of :func:`hybridnav.core.ekf.ekf_update`
    (NIS -1 when not computed), the rows measured, and 1 when a rejected fix re-acquired (the
    position reset to it; the status is then ``STATUS_GATE_REJECTED``).
    """
    lat = lat_deg / RAD_DEG
    lon = lon_deg / RAD_DEG
    h = alt_hae_m
    faithful = icfg[AC_FAITHFUL]
    if math.isnan(vd) and icfg[AC_VD_PSEUDO] == 1:
        vd = 0.0
    var_vn = cfg[AF_VCOV] if math.isnan(sig_vn) else sig_vn * sig_vn
    var_ve = cfg[AF_VCOV] if math.isnan(sig_ve) else sig_ve * sig_ve
    var_vd = cfg[AF_VD_VAR] if math.isnan(sig_vd) else sig_vd * sig_vd
    if faithful == 1:
        if math.isnan(sig_n) or math.isnan(sig_e):
            var_n = cfg[AF_PCOV]
            var_e = cfg[AF_PCOV]
        else:
            a = sig_n / (cfg[AF_R_NS] + h)
            b = sig_e / ((cfg[AF_R_EW] + h) * math.cos(lat))
            var_n = a * a
            var_e = b * b
    else:
        if math.isnan(sig_n) or math.isnan(sig_e):
            r_n, r_e = k.radii_of_curvature(lat)
            var_n = cfg[AF_PCOV] * (r_n + h) * (r_n + h)
            var_e = cfg[AF_PCOV] * ((r_e + h) * math.cos(lat)) * ((r_e + h) * math.cos(lat))
        else:
            var_n = sig_n * sig_n
            var_e = sig_e * sig_e
    var_d = cfg[AF_HCOV] if math.isnan(sig_d) else sig_d * sig_d
    m = k.gnss_measurement(x, faithful, lat, lon, h, fs[FS_ORIGIN], fs[FS_ORIGIN + 1], fs[FS_ORIGIN + 2],
                           var_n, var_e, var_d, vn, ve, vd, var_vn, var_ve, var_vd, z, H, R)
    gate = 0.0
    if faithful == 0:
        _antenna_lever_arm(cfg, fs, z, lat, vn, ve, vd)
        gate = cfg[AF_GATE + m]
    st, nis = ekf_update(x, P, k.N_STATE, z, H, R, m, gate, 1 - faithful, uwork)
    reset = 0
    if st == STATUS_OK:
        fs[FS_UPDATED] = 1.0
        fs[FS_T_ACCEPT] = fs[FS_T]
        fs[FS_RQ_N] = 0.0
    elif st == STATUS_GATE_REJECTED and icfg[AC_REACQUIRE_AFTER] > 0:
        if _reacquire(cfg, icfg, x, P, fs, z, R, m, vn, ve, vd):
            fs[FS_UPDATED] = 1.0
            reset = 1
    return st, nis, m, reset


@jit
def _antenna_lever_arm(cfg, fs, z, lat_rad, vn, ve, vd):
    """The corrected model's GNSS measurement moved from the antenna to the IMU (Groves eqs.
    14.110-14.111, the strapdown filter's kernels of :mod:`hybridnav.core.measurements`):
    ``z_pos -= C_nb l_b``, each measured velocity row ``-= C_nb (omega x l_b) - omega_ie x C_nb l_b``.

    The attitude is not a state of this filter: ``C_nb`` is the last prediction's (``FS_ATT``,
    the AHRS angles after declination), so ``H`` has no attitude columns; ``omega`` is the last
    sample's rate (0 where none).  Before the first prediction (no attitude yet) nothing is moved.
    """
    lx = cfg[AF_LEVER]
    ly = cfg[AF_LEVER + 1]
    lz = cfg[AF_LEVER + 2]
    if lx == 0.0 and ly == 0.0 and lz == 0.0:
        return
    if not _finite3(fs, FS_ATT):
        return
    c = dcm_from_euler(fs[FS_ATT], fs[FS_ATT + 1], fs[FS_ATT + 2])
    wx = fs[FS_GYRO] if math.isfinite(fs[FS_GYRO]) else 0.0
    wy = fs[FS_GYRO + 1] if math.isfinite(fs[FS_GYRO + 1]) else 0.0
    wz = fs[FS_GYRO + 2] if math.isfinite(fs[FS_GYRO + 2]) else 0.0
    lnx, lny, lnz = lever_arm_position_n(c, lx, ly, lz)
    # r_ant = r + C_nb l  ->  the IMU's position is the fix minus C_nb l (Groves eq. 14.110)
    z[0] -= lnx
    z[1] -= lny
    z[2] -= lnz
    # v_ant = v + C_nb (omega x l) - omega_ie x C_nb l (Groves eq. 14.111)
    onx, ony, onz, ex, ey, ez = lever_arm_velocity_terms_n(c, wx, wy, wz, lx, ly, lz, lat_rad)
    a = 3
    if math.isfinite(vn):
        z[a] -= onx - ex
        a += 1
    if math.isfinite(ve):
        z[a] -= ony - ey
        a += 1
    if math.isfinite(vd):
        z[a] -= onz - ez


@jit
def _reacquire(cfg, icfg, x, P, fs, z, R, m, vn, ve, vd):
    """Re-acquisition after an outage (the corrected model): a fix the gate rejected is kept; when
    ``AC_REACQUIRE_AFTER`` consecutive rejected fixes agree with one another, the filter trusts
    them over its drifted state.  Returns True on a reset.  ``vn, ve, vd``: the fix's velocity
    components as measured (NaN: not), to find its velocity rows in ``z``.

    Two successive rejected fixes agree when the change of their position innovations (north,
    east, down) is what their velocity innovations say it should be: a filter that drifted has
    a velocity error too, and its position innovation grows by that error times the time apart
    (the mean of the two fixes' velocity innovations, where both measured the component; 0
    otherwise), within ``AF_REACQ_TOL`` combined position sigmas plus as many velocity sigmas
    times the time apart (the filter's own 3 sigma where no velocity was measured).  A fix that
    does not agree starts the count again from itself.  So a lone outlier (or a burst that jumps
    about) never resets the filter, and a filter made over-confident by a long outage (every fix
    rejected) is locked out for at most ``AC_REACQUIRE_AFTER`` fixes.  The reset: the position
    to the last fix, its covariance to the fix's variances, its cross-covariances cleared, and
    the velocity variances raised to at least the square of the drift rate the reset revealed
    (the innovation over the time since the last accepted update), so that the next fixes
    correct the velocity.  The rule of the strapdown filter
    (:func:`hybridnav.core.ins15_filter.reacquire`) on this filter's state, with the velocity
    innovations added to the consistency test.
    """
    n = k.N_STATE
    t = fs[FS_T]
    d0 = z[0] - x[k.POS0]
    d1 = z[1] - x[k.POS0 + 1]
    d2 = z[2] - x[k.POS0 + 2]
    r0 = R[0]
    r1 = R[m + 1]
    r2 = R[2 * m + 2]
    # the velocity innovations and variances of the measured components (rows 3.. in order)
    nu0 = math.nan
    nu1 = math.nan
    nu2 = math.nan
    rv0 = 0.0
    rv1 = 0.0
    rv2 = 0.0
    a = 3
    if math.isfinite(vn):
        nu0 = z[a] - x[k.VEL0]
        rv0 = R[a * m + a]
        a += 1
    if math.isfinite(ve):
        nu1 = z[a] - x[k.VEL0 + 1]
        rv1 = R[a * m + a]
        a += 1
    if math.isfinite(vd):
        nu2 = z[a] - x[k.VEL0 + 2]
        rv2 = R[a * m + a]
    cnt = int(fs[FS_RQ_N])
    if cnt > 0:
        span = abs(t - fs[FS_RQ_T])
        tol_sigma = cfg[AF_REACQ_TOL]
        agree = True
        for c in range(3):
            dc = d0 if c == 0 else (d1 if c == 1 else d2)
            rc = r0 if c == 0 else (r1 if c == 1 else r2)
            nu = nu0 if c == 0 else (nu1 if c == 1 else nu2)
            rv = rv0 if c == 0 else (rv1 if c == 1 else rv2)
            nu_prev = fs[FS_RQ_V + c]
            tol = tol_sigma * math.sqrt(rc + fs[FS_RQ_R + c])
            if math.isfinite(nu) and math.isfinite(nu_prev):
                # the innovation grows by the velocity error times the time apart
                expected = 0.5 * (nu + nu_prev) * span
                tol += tol_sigma * math.sqrt(rv) * span
            else:
                expected = 0.0
                pv = P[(k.VEL0 + c) * n + k.VEL0 + c]
                tol += 3.0 * math.sqrt(max(pv, 0.0)) * span
            if abs(dc - fs[FS_RQ_D + c] - expected) > tol:
                agree = False
        cnt = cnt + 1 if agree else 1
    else:
        cnt = 1
    fs[FS_RQ_N] = cnt
    fs[FS_RQ_V] = nu0
    fs[FS_RQ_V + 1] = nu1
    fs[FS_RQ_V + 2] = nu2
    fs[FS_RQ_T] = t
    fs[FS_RQ_D] = d0
    fs[FS_RQ_D + 1] = d1
    fs[FS_RQ_D + 2] = d2
    fs[FS_RQ_R] = r0
    fs[FS_RQ_R + 1] = r1
    fs[FS_RQ_R + 2] = r2
    if cnt < icfg[AC_REACQUIRE_AFTER]:
        return False
    # reset the position block to the fix: x_pos = z_pos, P_pos = R_pos, no cross-covariances
    for a in range(3):
        x[k.POS0 + a] = z[a]
        for j in range(n):
            P[(k.POS0 + a) * n + j] = 0.0
            P[j * n + k.POS0 + a] = 0.0
    P[k.POS0 * n + k.POS0] = r0
    P[(k.POS0 + 1) * n + k.POS0 + 1] = r1
    P[(k.POS0 + 2) * n + k.POS0 + 2] = r2
    span = max(t - fs[FS_T_ACCEPT], 1.0)
    drift = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / span
    for a in range(3):
        i = (k.VEL0 + a) * n + k.VEL0 + a
        if P[i] < drift * drift:
            P[i] = drift * drift
    fs[FS_RQ_N] = 0.0
    fs[FS_T_ACCEPT] = t
    fs[FS_RESETS] += 1.0
    return True


@jit
def filter_row(cfg, icfg, x, P, fs, rows, r, t_s):
    """Solution row ``r`` (``ROW_*``) at ``t_s``: position of the IMU, velocity, attitude, sigmas
    north/east/down from the covariance (the faithful model's latitude and longitude variances
    through its own radii, as ``J P J^T`` with ``J = diag(R_ns + h, (R_ew + h) cos lat, -1)``),
    the velocity sigmas (m/s in both models), no attitude sigmas (NaN: the attitude is the
    AHRS's), and the update flag since the previous row (then cleared)."""
    lat, lon, h = filter_geodetic(icfg, x, fs)
    o = r * ROW_SIZE
    rows[o + ROW_T] = t_s
    rows[o + ROW_LAT] = lat * RAD_DEG
    rows[o + ROW_LON] = lon * RAD_DEG
    rows[o + ROW_ALT] = h
    n = k.N_STATE
    for i in range(3):
        rows[o + ROW_VEL + i] = x[k.VEL0 + i]
        rows[o + ROW_ATT + i] = fs[FS_ATT + i]
    rows[o + ROW_UPDATE] = fs[FS_UPDATED]
    fs[FS_UPDATED] = 0.0
    p_n = P[k.POS0 * n + k.POS0]
    p_e = P[(k.POS0 + 1) * n + k.POS0 + 1]
    p_d = P[(k.POS0 + 2) * n + k.POS0 + 2]
    s_n = math.sqrt(p_n) if p_n > 0.0 else 0.0
    s_e = math.sqrt(p_e) if p_e > 0.0 else 0.0
    s_d = math.sqrt(p_d) if p_d > 0.0 else 0.0
    if icfg[AC_FAITHFUL] == 1:
        s_n = s_n * (cfg[AF_R_NS] + h)
        s_e = s_e * (cfg[AF_R_EW] + h) * math.cos(lat)
    rows[o + ROW_SIG] = s_n
    rows[o + ROW_SIG + 1] = s_e
    rows[o + ROW_SIG + 2] = s_d
    rows[o + ROW_ACC] = fs[FS_ACC_N]
    rows[o + ROW_ACC + 1] = fs[FS_ACC_N + 1]
    for i in range(3):
        p_v = P[(k.VEL0 + i) * n + k.VEL0 + i]
        rows[o + ROW_SIG_VEL + i] = math.sqrt(p_v) if p_v > 0.0 else 0.0
        rows[o + ROW_SIG_ATT + i] = math.nan  # the attitude is the AHRS's, not a state of this filter


@jit
def _level(cfg, icfg, st, ist, t, roll, pitch):
    """Levelling (THESIS.md section 4): the angles as given while their circular mean is taken over
    ``[end of convergence, + levelling_s)``, then the held mean roll (and pitch)."""
    mode = icfg[AC_LEVELLING]
    if mode == LEVEL_OFF:
        return roll, pitch
    if ist[AI_HELD] == 0:
        if t < st[AS_CONV_END] + cfg[AF_LEV_S]:
            st[AS_LEV] += math.sin(roll)
            st[AS_LEV + 1] += math.cos(roll)
            st[AS_LEV + 2] += math.sin(pitch)
            st[AS_LEV + 3] += math.cos(pitch)
            ist[AI_LEV_N] += 1
            return roll, pitch
        if ist[AI_LEV_N] == 0:
            return roll, pitch  # levelling_s = 0: an empty window, nothing to hold
        # circular means (wrap-safe for a roll near +-180 deg, an upside-down mount)
        st[AS_HELD] = math.atan2(st[AS_LEV], st[AS_LEV + 1])
        st[AS_HELD + 1] = math.atan2(st[AS_LEV + 2], st[AS_LEV + 3])
        ist[AI_HELD] = 1
    if mode == LEVEL_ROLL_PITCH:
        return st[AS_HELD], st[AS_HELD + 1]
    return st[AS_HELD], pitch


@jit
def _fixes_due(cfg, icfg, st, ist, x, P, fs, fix, nfix, t):
    """Step 2 of the module docstring for the fixes with ``FX_T <= t``: before the initialisation,
    count them or initialise from the first one allowed to.  Returns ``(j_end, event_fix)``: the
    end of the due fixes and -1, or the fix whose declination the host must give first."""
    j = ist[AI_NEXT_FIX]
    while j < nfix and fix[j * FX_SIZE + FX_T] <= t:
        if fs[FS_INIT] == 1.0:
            j += 1
            continue
        o = j * FX_SIZE
        t_meas = fix[o + FX_T]
        use = int(fix[o + FX_USE])
        if ist[AI_HAVE_FIRST] == 0 or t_meas < st[AS_CONV_END] or (use & USE_INIT) == 0:
            if (use & USE_INIT) != 0:
                ist[AI_FIX_BEFORE_INIT] += 1
            j += 1
            ist[AI_NEXT_FIX] = j
            continue
        if icfg[AC_DECL_FROM_FIX] == 1:
            decl = fix[o + FX_DECL]
            if math.isnan(decl):
                return j, j
        else:
            decl = cfg[AF_DECL]
        filter_initialise(cfg, icfg, x, P, fs, t_meas, fix[o + FX_LAT], fix[o + FX_LON], fix[o + FX_ALT],
                          fix[o + FX_VEL], fix[o + FX_VEL + 1], fix[o + FX_VEL + 2], decl)
        ist[AI_USED_INIT] += 1
        j += 1
        ist[AI_NEXT_FIX] = j  # the initialising fix is consumed; the later due ones wait
    return j, -1


@jit
def ahrs9_run(cfg, icfg, st, ist, x, P, fs, work, uwork, z, H, R, q_diag, imu, k0, k1, fix, nfix, rows):
    """Samples ``k0 <= k < k1`` of ``imu`` through the seed's runtime and filter (module docstring).

    Parameters
    ----------
    cfg, icfg : settings (``AF_*``, ``AC_*``).
    st, ist : runtime state (``AS_*``, ``AI_*``), updated.
    x (9), P (81), fs (``FS_SIZE``) : the filter, updated.
    work (``ahrs9.WORK_SIZE``), uwork (``ekf.update_work_size(9, 6)``), z (6), H (54), R (36) : scratch.
    q_diag (9) : the faithful model's per-step process noise.
    imu : IMU sample rows (``IM_*``).
    fix : GNSS fix rows (``FX_*``), sorted by time; ``nfix`` rows are valid.
    rows : solution rows out (``ROW_*``), room for ``k1 - k0``.

    Returns
    -------
    (event, k, n_rows) : ``EVENT_DONE`` with ``k = k1``, or ``EVENT_DECLINATION`` with the sample
        ``k`` to resume at (nothing of it processed) and the fix in ``ist[AI_EVENT_FIX]``;
        ``n_rows`` solution rows were written.
    """
    nr = 0
    faithful = icfg[AC_FAITHFUL]
    for kk in range(k0, k1):
        o = kk * IM_SIZE
        t = imu[o + IM_T]
        roll = imu[o + IM_EULER]
        pitch = imu[o + IM_EULER + 1]
        yaw = imu[o + IM_EULER + 2]
        # 1. checks (nothing is changed before the fixes due have been looked at)
        if not (math.isfinite(t) and _finite3(imu, o + IM_ACC) and math.isfinite(roll) and math.isfinite(pitch)
                and math.isfinite(yaw)):
            ist[AI_SAMPLES] += 1
            ist[AI_NONFINITE] += 1
            continue
        if ist[AI_HAVE_FIRST] == 1 and t <= st[AS_T_KEPT]:
            ist[AI_SAMPLES] += 1
            if t == st[AS_T_KEPT]:
                ist[AI_DUPLICATE] += 1
            else:
                ist[AI_BACKWARDS] += 1
            continue
        if imu[o + IM_STALE] == 1.0:
            ist[AI_SAMPLES] += 1
            ist[AI_STALE] += 1
            continue
        # 2. the fixes due before this sample
        j_end, need = _fixes_due(cfg, icfg, st, ist, x, P, fs, fix, nfix, t)
        if need >= 0:
            ist[AI_EVENT_FIX] = need
            return EVENT_DECLINATION, kk, nr
        ist[AI_SAMPLES] += 1
        st[AS_T_KEPT] = t
        # 3. convergence wait
        if ist[AI_HAVE_FIRST] == 0:
            ist[AI_HAVE_FIRST] = 1
            st[AS_CONV_END] = t + cfg[AF_CONV_S]
        if t < st[AS_CONV_END]:
            ist[AI_CONVERGENCE] += 1  # (the filter cannot have started: its fixes are not due yet)
            continue
        ax = imu[o + IM_ACC]
        ay = imu[o + IM_ACC + 1]
        az = imu[o + IM_ACC + 2]
        # 4. angles: NED, levelled, then the model's
        roll, pitch, yaw = euler_device_to_ned(icfg[AC_EULER], roll, pitch, yaw)
        roll, pitch = _level(cfg, icfg, st, ist, t, roll, pitch)
        if faithful == 1:
            roll, pitch, yaw = euler_nwu_to_ned(roll, pitch, yaw)
        # 5. before the initialisation
        if fs[FS_INIT] != 1.0:
            ist[AI_BEFORE_INIT] += 1
            continue
        # 6. prediction, the fixes due, the row
        ist[AI_PROCESSED] += 1
        if t - fs[FS_T] > 0.0:
            stp = filter_predict(cfg, icfg, x, P, fs, work, q_diag, t, ax, ay, az, roll, pitch, yaw, imu[o + IM_GYRO],
                                 imu[o + IM_GYRO + 1], imu[o + IM_GYRO + 2])
            if stp != STATUS_OK:
                ist[AI_PREDICT_REJECTED + stp] += 1
        j = ist[AI_NEXT_FIX]
        while j < j_end:
            f = j * FX_SIZE
            if (int(fix[f + FX_USE]) & USE_UPDATE) != 0:
                stu, _nis, _m, _reset = filter_update_fix(
                    cfg, icfg, x, P, fs, uwork, z, H, R, fix[f + FX_LAT], fix[f + FX_LON], fix[f + FX_ALT],
                    fix[f + FX_VEL], fix[f + FX_VEL + 1], fix[f + FX_VEL + 2], fix[f + FX_SIG], fix[f + FX_SIG + 1],
                    fix[f + FX_SIG + 2], fix[f + FX_SIGV], fix[f + FX_SIGV + 1], fix[f + FX_SIGV + 2])
                if stu == STATUS_OK:
                    ist[AI_USED_UPDATE] += 1
                else:
                    ist[AI_UPDATE_REJECTED + stu] += 1  # a re-acquisition is counted in FS_RESETS
            j += 1
        ist[AI_NEXT_FIX] = j_end
        filter_row(cfg, icfg, x, P, fs, rows, nr, t)
        nr += 1
    return EVENT_DONE, k1, nr
