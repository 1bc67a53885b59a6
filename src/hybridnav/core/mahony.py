"""A device-style AHRS as a streaming kernel: Mahony's explicit complementary filter.

Conventions in :mod:`hybridnav`.  Filter: Mahony, Hamel and Pflimlin (2008),
"Nonlinear complementary filters on the special orthogonal group", IEEE TAC
53(5), the explicit complementary filter (their eq. 32-33)::

    omega = gyro + kp e + int(ki e dt)       e = sum_i v_meas_i x v_est_i

over two directions in the body frame: up (the measured specific force
``f / |f|`` against the estimate ``C_bn (0, 0, -1)``) and magnetic north (the
measured field against ``C_bn (b_n, 0, h_d)``, the field's north-down part, so
the magnetometer only aligns heading to magnetic north).  The attitude
quaternion ``q_nb`` moves by the exact increment of a constant ``omega`` over
each step.  The frame is the magnetic NED frame: the yaw is magnetic (true yaw
= magnetic yaw + declination, :func:`hybridnav.core.rotation.dcm_about_down`).
This is what :mod:`hybridnav.sim.ahrs` models as the seed's on-board AHRS, and
what the pipeline runs over raw IMUs that have no attitude output of their own.

Streaming: the whole filter memory sits in one flat float buffer (the layout
below), so a log cut into any chunks gives the same angles to the bit.  A
zeroed buffer (or :func:`mahony_reset`) is a fresh filter; the first usable
sample initialises it by levelling and compass (:func:`mahony_init`).

Times are in ticks of ``tick_s`` seconds, ``dt = (t_k - t_prev) tick_s``:
POSIX seconds with ``tick_s = 1.0`` (exact), or sample numbers with
``tick_s = 1 / rate`` for a uniformly sampled log, which makes ``dt`` exactly
``1 / rate`` (a time column ``k / rate`` would not: its differences round).

Samples (:func:`mahony_step`): a non-finite time, gyro or accelerometer value,
or a time that does not increase, skips the sample (counted in the state; the
run writes NaN angles for it); so does a zero specific force before the
initialisation (nothing to level on).  The magnetometer is optional per
sample: a non-finite or zero field leaves out the heading term (the heading
then integrates the gyro; initialised without it, the yaw starts at 0).

Portable: imports ``math`` and ``hybridnav.core.*`` only; no allocation per
sample; numba-compatible (:mod:`hybridnav.core._jit`).
"""

import math

from hybridnav.core._jit import jit
from hybridnav.core.rotation import (
    dcm_from_euler,
    dcm_from_quat,
    euler_from_quat,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
)

try:
    _hypot = math.hypot  # CPython and numba: the levelling the simulator has always used, to the bit
except AttributeError:  # MicroPython's math has no hypot

    def _hypot(x, y):
        return math.sqrt(x * x + y * y)


# State layout (one flat float buffer of STATE_SIZE)
Q_W = 0  # attitude quaternion q_nb (w, x, y, z), magnetic NED
Q_X = 1
Q_Y = 2
Q_Z = 3
INTEGRAL_X = 4  # integral term int(ki e dt) [rad/s], body x, y, z (minus the gyro bias estimate)
INTEGRAL_Y = 5
INTEGRAL_Z = 6
INITIALISED = 7  # 0.0 until the first usable sample, then 1.0
T_PREV = 8  # time of the last accepted sample [ticks]
COUNT_NONFINITE = 9  # samples skipped: non-finite time, gyro or accelerometer value
COUNT_TIME = 10  # samples skipped: time not after the last accepted one
COUNT_UNLEVELLED = 11  # samples skipped before the initialisation: zero specific force
STATE_SIZE = 12

# mahony_step results
STEP_UPDATED = 0
STEP_INITIALISED = 1
STEP_NONFINITE = 2
STEP_TIME = 3
STEP_UNLEVELLED = 4


@jit
def mahony_reset(state):
    """Make ``state`` a fresh filter (every slot 0.0: uninitialised, counts 0)."""
    for i in range(STATE_SIZE):
        state[i] = 0.0


@jit
def mahony_init(state, acc_x_mps2, acc_y_mps2, acc_z_mps2, mag_x, mag_y, mag_z):
    """Attitude from one accelerometer and magnetometer sample (levelling + compass).

    Roll and pitch level the measured specific force (``f = -g`` at rest):
    ``roll = atan2(-f_y, -f_z)``, ``pitch = atan2(f_x, hypot(f_y, f_z))``; the
    yaw turns the levelled field's horizontal part to north,
    ``yaw = atan2(-m_e, m_n)`` with ``(m_n, m_e)`` the first two rows of
    ``C_nb(roll, pitch, 0) m_b``.  Without a field (non-finite or zero) the yaw
    is 0.  Clears the integral term and sets ``INITIALISED``.
    """
    roll = math.atan2(-acc_y_mps2, -acc_z_mps2)
    pitch = math.atan2(acc_x_mps2, _hypot(acc_y_mps2, acc_z_mps2))
    yaw = 0.0
    nm = math.sqrt(mag_x * mag_x + mag_y * mag_y + mag_z * mag_z)
    if 0.0 < nm < math.inf:
        c = dcm_from_euler(roll, pitch, 0.0)
        m_north = c[0] * mag_x + c[1] * mag_y + c[2] * mag_z
        m_east = c[3] * mag_x + c[4] * mag_y + c[5] * mag_z
        yaw = math.atan2(-m_east, m_north)
    q = quat_from_euler(roll, pitch, yaw)
    state[Q_W] = q[0]
    state[Q_X] = q[1]
    state[Q_Y] = q[2]
    state[Q_Z] = q[3]
    state[INTEGRAL_X] = 0.0
    state[INTEGRAL_Y] = 0.0
    state[INTEGRAL_Z] = 0.0
    state[INITIALISED] = 1.0


@jit
def mahony_update(state, dt_s, gyro_x_radps, gyro_y_radps, gyro_z_radps, acc_x_mps2, acc_y_mps2, acc_z_mps2,
                  mag_x, mag_y, mag_z, kp_radps, ki_radps2):
    """One step of the explicit complementary filter (Mahony et al. 2008, eq. 32-33) over ``dt_s``.

    The gyro sample is taken as the constant rate over the step ending at this
    sample; the correction uses this sample's accelerometer and magnetometer
    (each term left out when its vector is zero or, for the field, non-finite).
    """
    q = (state[Q_W], state[Q_X], state[Q_Y], state[Q_Z])
    c = dcm_from_quat(q)
    ex = ey = ez = 0.0
    na = math.sqrt(acc_x_mps2 * acc_x_mps2 + acc_y_mps2 * acc_y_mps2 + acc_z_mps2 * acc_z_mps2)
    if na > 0.0:
        # measured up u = f / |f| (f = -g at rest); estimated up v = C_bn (0, 0, -1); e += u x v
        ux = acc_x_mps2 / na
        uy = acc_y_mps2 / na
        uz = acc_z_mps2 / na
        vx = -c[6]
        vy = -c[7]
        vz = -c[8]
        ex += uy * vz - uz * vy
        ey += uz * vx - ux * vz
        ez += ux * vy - uy * vx
    nm = math.sqrt(mag_x * mag_x + mag_y * mag_y + mag_z * mag_z)
    if 0.0 < nm < math.inf:
        mx = mag_x / nm
        my = mag_y / nm
        mz = mag_z / nm
        # reference: the measured field in n with its east part removed (magnetic north)
        hn = c[0] * mx + c[1] * my + c[2] * mz
        he = c[3] * mx + c[4] * my + c[5] * mz
        hd = c[6] * mx + c[7] * my + c[8] * mz
        bn = math.sqrt(hn * hn + he * he)
        # w = C_bn (bn, 0, hd); e += m x w
        wx = c[0] * bn + c[6] * hd
        wy = c[1] * bn + c[7] * hd
        wz = c[2] * bn + c[8] * hd
        ex += my * wz - mz * wy
        ey += mz * wx - mx * wz
        ez += mx * wy - my * wx
    # integral term (eq. 33, the bias estimate's negative): int(ki e dt)
    ix = state[INTEGRAL_X] + ki_radps2 * ex * dt_s
    iy = state[INTEGRAL_Y] + ki_radps2 * ey * dt_s
    iz = state[INTEGRAL_Z] + ki_radps2 * ez * dt_s
    state[INTEGRAL_X] = ix
    state[INTEGRAL_Y] = iy
    state[INTEGRAL_Z] = iz
    # omega = gyro + kp e + int(ki e dt) (eq. 32)
    wx = gyro_x_radps + kp_radps * ex + ix
    wy = gyro_y_radps + kp_radps * ey + iy
    wz = gyro_z_radps + kp_radps * ez + iz
    # q <- q (x) (cos(|w| dt / 2), w / |w| sin(|w| dt / 2)), renormalised
    angle = math.sqrt(wx * wx + wy * wy + wz * wz) * dt_s
    if angle > 0.0:
        s = math.sin(0.5 * angle) / (angle / dt_s)
        q = quat_normalize(quat_multiply(q, (math.cos(0.5 * angle), wx * s, wy * s, wz * s)))
        state[Q_W] = q[0]
        state[Q_X] = q[1]
        state[Q_Y] = q[2]
        state[Q_Z] = q[3]


@jit
def mahony_step(state, t, gyro_x_radps, gyro_y_radps, gyro_z_radps, acc_x_mps2, acc_y_mps2, acc_z_mps2,
                mag_x, mag_y, mag_z, kp_radps, ki_radps2, tick_s):
    """One sample at time ``t`` [ticks of ``tick_s`` s]: check it, then initialise or update.

    Returns ``STEP_UPDATED`` or ``STEP_INITIALISED`` (the state moved to this
    sample), or why it was skipped (``STEP_NONFINITE``, ``STEP_TIME``,
    ``STEP_UNLEVELLED``; counted in the state, which is otherwise untouched).
    """
    isfinite = math.isfinite
    if not (isfinite(t) and isfinite(gyro_x_radps) and isfinite(gyro_y_radps) and isfinite(gyro_z_radps)
            and isfinite(acc_x_mps2) and isfinite(acc_y_mps2) and isfinite(acc_z_mps2)):
        state[COUNT_NONFINITE] += 1.0
        return STEP_NONFINITE
    if state[INITIALISED] == 0.0:
        if acc_x_mps2 == 0.0 and acc_y_mps2 == 0.0 and acc_z_mps2 == 0.0:
            state[COUNT_UNLEVELLED] += 1.0
            return STEP_UNLEVELLED
        mahony_init(state, acc_x_mps2, acc_y_mps2, acc_z_mps2, mag_x, mag_y, mag_z)
        state[T_PREV] = t
        return STEP_INITIALISED
    if not t > state[T_PREV]:
        state[COUNT_TIME] += 1.0
        return STEP_TIME
    mahony_update(state, (t - state[T_PREV]) * tick_s, gyro_x_radps, gyro_y_radps, gyro_z_radps,
                  acc_x_mps2, acc_y_mps2, acc_z_mps2, mag_x, mag_y, mag_z, kp_radps, ki_radps2)
    state[T_PREV] = t
    return STEP_UPDATED


@jit
def mahony_euler(state):
    """ZYX (roll, pitch, magnetic yaw) [rad] of the state's attitude."""
    return euler_from_quat((state[Q_W], state[Q_X], state[Q_Y], state[Q_Z]))


@jit
def mahony_run(state, t, gyro, acc, mag, k0, k1, kp_radps, ki_radps2, tick_s, out_euler):
    """Run the filter over samples ``k0 <= k < k1``, carrying ``state`` across calls.

    Parameters
    ----------
    state : float buffer (STATE_SIZE), updated in place (module docstring for the layout).
    t : (N,) sample times [ticks of ``tick_s`` seconds].
    gyro, acc, mag : (N, 3) raw angular rate [rad/s], specific force [m/s^2] and magnetic
        field (any unit; NaN or zero where there is no magnetometer) in body axes.
    k0, k1 : int, the sample range.
    kp_radps, ki_radps2 : float, proportional and integral gains (on the unit vectors' cross
        product).
    tick_s : float, seconds per tick of ``t`` (1.0 for POSIX seconds, ``1 / rate`` for sample
        numbers); the same in every call on one state.
    out_euler : (N, 3) output, row ``k`` the ZYX roll, pitch, magnetic yaw [rad] after sample
        ``k`` (NaN for a skipped one; the first accepted is the levelling + compass attitude).

    Returns
    -------
    int : the samples accepted (``k1 - k0`` minus the skipped, which the state counts).

    Call it with float64 C-contiguous arrays and Python int / float scalars: one compiled
    specialisation.
    """
    accepted = 0
    for k in range(k0, k1):
        st = mahony_step(state, t[k], gyro[k, 0], gyro[k, 1], gyro[k, 2], acc[k, 0], acc[k, 1], acc[k, 2],
                         mag[k, 0], mag[k, 1], mag[k, 2], kp_radps, ki_radps2, tick_s)
        if st == STEP_UPDATED or st == STEP_INITIALISED:
            roll, pitch, yaw = mahony_euler(state)
            accepted += 1
        else:
            roll = pitch = yaw = math.nan
        out_euler[k, 0] = roll
        out_euler[k, 1] = pitch
        out_euler[k, 2] = yaw
    return accepted
