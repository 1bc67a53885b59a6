"""The strapdown INS/GNSS runtime as one compiled event loop: raw IMU samples and GNSS fixes in, solution rows out.

:func:`ins15_run` takes a block of IMU sample rows and the fix table of one filter
(:mod:`hybridnav.core.stream`) and does, sample by sample, everything between the sensors and
the filter steps of :mod:`hybridnav.core.ins15_filter`; the host
(:class:`hybridnav.fusion.runners.Ins15Runner`) calls it for a whole log or for one sample at
a time (a live source), with the same arithmetic.

Per IMU sample, in this order:

1. **Checks**: a sample with a non-finite time, rate or specific force, a stale one (a repeated
   reading, ``IM_STALE``) or one whose time does not increase is counted and not used; time
   stays continuous (the next kept sample is integrated over the whole interval, the
   trapezoidal rule interpolating the rates across the gap).  A step longer than
   ``jump_factor`` nominal periods (times the rows it spans) is counted as a time jump.
2. **Stationary detector** (Groves section 16.2.2, moving variance): static when, over the last
   ``window`` kept samples, the standard deviation of ``|f|`` is below ``static_acc_std``, its
   mean within ``static_acc_tol`` of gravity, and the standard deviation of ``|omega|`` below
   ``static_gyro_std`` and its mean below ``static_gyro_mean_max`` (and, with
   ``static_yaw_tol`` > 0, the window-mean rate about the vertical within it of the static run's
   mean; with ``static_f_tol`` > 0, the window-mean specific force within it of the run's: the
   run tests of :func:`_run_steady`); held after ``hold``
   consecutive static samples.  While held, the static run's mean specific force and rate (from
   the window of its first sample on) are kept for the alignment, and beside them forgetting means
   of both (``static_level_tau_s``, ``static_gyro_tau_s``) fed each sample as it leaves the
   window, so that the alignment takes the biases as they are now and a move-off's first samples
   never reach it.  With AHRS aiding and its
   gate on (``ahrs_steady_s > 0``), the time of the last sample that was not *steady driving*
   is kept: steady when, over the same window, the mean rate (bias-corrected) about the vertical
   is below ``ahrs_steady_rate`` and the mean horizontal specific force below
   ``ahrs_steady_acc``, both levelled with the filter's attitude (before the filter starts and
   before the window is full, no sample is steady).  A device AHRS levels itself on its
   accelerometer: in a turn or under acceleration it leans towards the apparent vertical, the
   magnetic dip turns the tilt error into a yaw error, and both take seconds to decay after it.
3. **Initialisation** at the first kept sample at or after the first fix allowed to start the
   filter (fixes measured before the first sample are not used): the fix's position, its
   velocity (or zero), roll and pitch levelled from the window-mean specific force, the heading
   unknown.
4. **Propagation** (and its row), then, at an *event* sample (a fix due, the constraint grid,
   the AHRS-aiding grid): re-anchoring when due and the smoother's epoch; each fix due, its
   position carried over the lag from its measurement time to the sample with its own velocity
   (or the filter's, Groves eq. 2.111, first order) and applied through the chi-square gate,
   then its velocity (before the heading is known they reset position and velocity, and, with
   ``heading_alignment = "course"``, a velocity faster than ``heading_speed_mps`` and
   ``heading_sigmas`` of its own sigma gives the heading, with ``"velocity_match"`` the
   mechanisation's velocity changes matched to the fixes'
   (:func:`hybridnav.core.ins15_filter.velocity_match_push`); gate-rejected fixes go to the
   re-acquisition); while the heading is still unknown,
   a position without a velocity joins the course fit (:func:`hybridnav.core.ins15_filter.course_from_positions`:
   the velocity of a line through the latest fixes gives the heading once it is that far above
   their noise); on the constraint grid (every ``constraint_interval_s``) ZUPT and ZARU when
   the detector holds static and the filter's own horizontal speed is below
   ``static_max_speed`` (unaligned, without ZUPT and without any GNSS velocity, the detector
   alone decides), with the static alignment while the heading is unknown (and, ZUPT off, the
   velocity zeroed: nothing else holds an unaligned INS fed positions alone; ZUPT on, its update then
   corrects what a standstill observes, ``IC_ZUPT_BEFORE_HEADING``), else the non-holonomic
   constraint (its sigmas, with ``CF_NHC_RATE_K`` or ``CF_NHC_ACCEL_K`` set, widened by the constraint
   interval's mean yaw and pitch rate and forward acceleration: :func:`nhc_adaptive_sigmas`) and the
   odometer (a delayed one predicted from the filter's history: ``ins15_filter.odometer_rows``; a speed
   older than the history reaches is counted, ``EI_ODOMETER_NO_HISTORY``); on the AHRS grid (every ``ahrs_interval_s``), if the last
   ``ahrs_steady_s`` have been steady driving (or the gate is off), the device's attitude (or
   yaw) as a measurement (it gives the heading when none is known), else it is counted as
   unsteady and not used; then the row again.

The loop returns to the host only for a declination it needs (``EVENT_DECLINATION``, the WMM
at the initialising fix, when AHRS aiding is on) and for a full smoother history
(``EVENT_HISTORY_FULL``); both happen before anything of the sample is changed, so the host
resumes at that sample.  Portable (``math`` and ``hybridnav.core.*``), numba-compatible.
"""

import math

from hybridnav.core import ins15 as k
from hybridnav.core import ins15_filter as f
from hybridnav.core import measurements as meas
from hybridnav.core._jit import jit
from hybridnav.core.constants import DEG_RAD, RAD_DEG
from hybridnav.core.earth import radii_of_curvature
from hybridnav.core.rotation import euler_device_to_ned
from hybridnav.core.status import STATUS_GATE_REJECTED, STATUS_OK
from hybridnav.core.stream import (
    EVENT_DECLINATION,
    EVENT_DONE,
    EVENT_HISTORY_FULL,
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
    IM_SPEED,
    IM_STALE,
    IM_T,
    USE_INIT,
    USE_UPDATE,
)

# integer settings (icfg)
IC_NHC = 0
IC_ZUPT = 1
IC_ZARU = 2
IC_ODOMETER = 3
IC_USE_VEL = 4  # apply GNSS velocities
IC_AHRS = 5  # AHRS_OFF, AHRS_YAW, AHRS_ATTITUDE
IC_EULER = 6  # the device's AHRS Euler convention: rotation.EULER_NED, EULER_NWU or EULER_ENU
IC_DECL_FROM_FIX = 7  # 1: the declination of the initialising fix (WMM); 0: CF_DECL
IC_WINDOW = 8  # stationary-detector window [kept samples] (<= RING_MAX)
IC_HOLD = 9  # consecutive static samples before the detector holds
IC_ZUPT_BEFORE_HEADING = 10  # what a ZUPT before the heading corrects: ZUPT_BH_*
# ... the values: position, velocity and the accelerometer bias along gravity; position and velocity; every state
ZUPT_BH_OBSERVABLE = 0
ZUPT_BH_NAVIGATION = 1
ZUPT_BH_ALL = 2
IC_SIZE = 11
AHRS_OFF = 0
AHRS_YAW = 1
AHRS_ATTITUDE = 2

# float settings (cfg)
CF_CONSTRAINT_S = 0  # constraint grid interval [s]
CF_AHRS_S = 1  # AHRS-aiding grid interval [s]
CF_STEP_LIMIT_S = 2  # jump_factor / rate: a longer step (per row spanned) is a time jump
CF_STATIC_ACC_STD = 3
CF_STATIC_ACC_TOL = 4
CF_GRAVITY = 5  # the detector's gravity [m/s^2]
CF_STATIC_GYRO_STD = 6
CF_STATIC_GYRO_MEAN_MAX = 7
CF_STATIC_MAX_SPEED = 8
CF_NHC_LATERAL = 9  # [m/s]
CF_NHC_VERTICAL = 10
CF_ZUPT = 11  # [m/s]
CF_ZARU = 12  # 3: per body axis x, y, z [rad/s]
CF_ODOMETER = 15  # [m/s]
CF_AHRS_TILT = 16  # [rad]
CF_AHRS_YAW = 17  # [rad]
CF_DECL = 18  # fixed declination [rad]
CF_SIG_H_DEFAULT = 19  # GNSS horizontal sigma when the fix gives none [m]
CF_SIG_D_DEFAULT = 20  # ... vertical [m]
CF_SIGV_DEFAULT = 21  # GNSS velocity sigma when the fix gives none [m/s]
CF_INIT_SIG_POS_MIN = 22  # the initial position sigma is the fix's, at least this [m]
CF_INIT_SIG_VEL = 23  # [m/s]
CF_INIT_SIG_TILT = 24  # [rad]
CF_INIT_SIG_YAW = 25  # [rad]
CF_BG_SIGMA0 = 26  # turn-on bias and scale-factor sigmas
CF_BA_SIGMA0 = 27
CF_SG_SIGMA0 = 28
CF_SA_SIGMA0 = 29
CF_LEVER = 30  # 3: IMU -> antenna in body axes [m]
CF_RATE_HZ = 33  # nominal IMU rate (the static gyro-bias sigma)
CF_AHRS_STEADY_S = 34  # the AHRS is used after this long of steady driving [s] (0: always)
CF_AHRS_STEADY_RATE = 35  # steady: window-mean rate about the vertical below [rad/s]
CF_AHRS_STEADY_ACC = 36  # ... and window-mean horizontal specific force below [m/s^2]
CF_NHC_LEVER = 37  # 3: IMU -> the point where the NHC holds, body axes [m]
CF_STATIC_YAW_TOL = 40  # static: window-mean rate about the vertical within this of the run's [rad/s] (0: off)
CF_STATIC_F_TOL = 41  # static: window-mean specific force within this of the run's [m/s^2] (0: off)
CF_NHC_RATE_K = 42  # 2: the adaptive NHC's lateral sigma per rad/s of yaw rate, vertical per rad/s of pitch rate [m]
CF_NHC_ACCEL_K = 44  # the adaptive NHC's vertical sigma per m/s^2 of forward acceleration [s] (all three 0: off)
CF_NHC_INNOV_ALPHA = 45  # the NHC innovations' mean test: constraint interval / window (0: off)
CF_ODOMETER_DELAY_S = 46  # the odometer speed describes the vehicle this long before its row [s] (0: current;
# predicted from the filter's history, ins15_filter.odometer_history_speed)
CF_LEVEL_DECAY = 47  # per held sample, the weight kept by the levelling's specific-force mean (1: the run's mean)
CF_GYRO_DECAY = 48  # ... and by the static gyro bias's rate mean (1: the run's mean)
CF_SIZE = 49

# runtime floats (st)
ES_T_KEPT = 0  # time of the last kept sample
ES_MAX_STEP = 1
ES_T_FIRST = 2  # first kept sample
ES_T_INIT = 3
ES_T_HEADING = 4  # when the heading became known (NaN: not yet)
ES_T_NEXT_GRID = 5
ES_T_NEXT_AHRS = 6
ES_RUN_SUM = 7  # 6: static run sums of gyro (3) and specific force (3)
ES_WIN_SUM = 13  # 6: sums of gyro (3) and specific force (3) over the detector window
ES_T_DYNAMIC = 19  # the last kept sample that was not steady driving (the AHRS gate)
ES_GNSS_SPEED = 20  # horizontal speed of the last GNSS velocity applied [m/s] (NaN: none yet)
ES_RATE_REF = 21  # 3: mean gyro of the static run a run test ended (EI_RATE_REF)
ES_F_REF = 24  # 3: ... and its mean specific force
ES_NHC_SUM = 27  # 6: raw gyro (3) and specific force (3) summed over the current constraint interval (adaptive NHC)
ES_NHC_N = 33  # samples in those sums
ES_NHC_INNOV = 34  # 2: exponential mean of the NHC's lateral and vertical innovations [m/s] (the mean test)
ES_NHC_S = 36  # 2: ... of their variances S = H P H' + R [m^2/s^2]
ES_NHC_W = 38  # the weight those means have gathered (1 - (1 - alpha)^k)
ES_LEVEL_SUM = 39  # 3: the static run's specific force, weighted by CF_LEVEL_DECAY per sample (the levelling's;
# each forgetting mean is 5 floats: its sums, then W and Q, _forget)
ES_LEVEL_W = 42  # the sum of those weights
ES_LEVEL_Q = 43  # ... and of their squares (the mean's white noise is that of W^2 / Q samples)
ES_GYRO_SUM = 44  # 3: the static run's rate, weighted by CF_GYRO_DECAY per sample (the gyro bias's), the same feed
ES_GYRO_W = 47  # the sum of those weights
ES_GYRO_Q = 48  # ... and of their squares
ES_SIZE = 49

# runtime ints (ist)
EI_RAW = 0  # rows seen
EI_LAST_RAW = 1  # row of the last kept sample
EI_KEPT = 2
EI_STATIC_RUN = 3
EI_HELD = 4  # the last kept sample was held static
EI_RUN_N = 5  # samples in the static run sums
EI_NONFINITE = 6
EI_STALE = 7
EI_BACKWARDS = 8
EI_JUMPS = 9
EI_NEXT_FIX = 10
EI_EVENT_FIX = 11
EI_FIXES_BEFORE_START = 12  # measured before the first sample
EI_FIXES_BEFORE_INIT = 13  # due before the filter could start (not allowed to start it)
EI_POS_UPDATES = 14
EI_VEL_UPDATES = 15
EI_GATE_REJECTIONS = 16  # GNSS fixes the gate refused (and re-acquisition did not take)
EI_RESETS = 17
EI_NHC = 18
EI_ZUPT = 19
EI_ZARU = 20
EI_ODOMETER = 21
EI_ATTITUDE = 22
EI_CONSTRAINT_REJECTIONS = 23
EI_STATIC_ALIGNMENTS = 24
EI_NO_ROOM = 25  # smoother history full events
EI_FAIL = 26  # + status (9): updates that failed for another reason than the gate
EI_PROPAGATE_FAIL = 35  # + status (9): samples whose propagation failed (not used)
EI_AHRS_UNSTEADY = 44  # AHRS grid samples not used: not steady for ahrs_steady_s
EI_RATE_REF = 45  # 1: ES_RATE_REF and ES_F_REF hold the means of a run a run test ended
EI_YAW_BREAKS = 46  # static runs the vertical-rate test ended
EI_ACC_BREAKS = 47  # static runs the specific-force test ended
EI_ODOMETER_NO_HISTORY = 48  # odometer speeds older than the filter's history reaches (odometer_delay_s)
EI_LEVEL_SKIP = 49  # held samples still to come whose leaving sample is in the levelling mean already
EI_SIZE = 50

RING_MAX = 1024
RING_COLS = 8  # gyro (3), specific force (3), |f|, |omega| of the last `window` kept samples
SMOOTHER_MARGIN = 8  # epochs one sample may open (an interval, an update time, and a reset after an update
# at that time for each kind of fix due: ins15_filter's module docstring, "Resets in the smoother model")


@jit
def _window_stats(ring, w, count):
    """Means and population standard deviations of ``|f|`` and ``|omega|`` over the ring (two passes)."""
    sa = 0.0
    sg = 0.0
    for r in range(w):
        sa += ring[r * RING_COLS + 6]
        sg += ring[r * RING_COLS + 7]
    a_mean = sa / w
    g_mean = sg / w
    va = 0.0
    vg = 0.0
    for r in range(w):
        da = ring[r * RING_COLS + 6] - a_mean
        dg = ring[r * RING_COLS + 7] - g_mean
        va += da * da
        vg += dg * dg
    return a_mean, math.sqrt(va / w), g_mean, math.sqrt(vg / w)


@jit
def _forget(st, at, lam, x, y, z):
    """One sample ``(x, y, z)`` into the forgetting mean kept at ``st[at:at + 5]`` (its three weighted sums,
    then the sum of the weights W and of their squares Q), each earlier sample's weight times ``lam``."""
    st[at] = lam * st[at] + x
    st[at + 1] = lam * st[at + 1] + y
    st[at + 2] = lam * st[at + 2] + z
    st[at + 3] = lam * st[at + 3] + 1.0
    st[at + 4] = lam * lam * st[at + 4] + 1.0


@jit
def _static_mean(st, at, lam, run_at, rn):
    """A static alignment mean of three channels and its equivalent count of white samples: the forgetting
    mean at ``st[at:at + 5]`` when ``lam < 1`` (``W^2 / Q``), else the static run's mean from
    ``st[run_at:run_at + 3]`` (its ``rn`` samples)."""
    if lam < 1.0:
        w = st[at + 3]
        return st[at] / w, st[at + 1] / w, st[at + 2] / w, w * w / st[at + 4]
    return st[run_at] / rn, st[run_at + 1] / rn, st[run_at + 2] / rn, rn


@jit
def _ring_mean(ring, w, kept, col):
    """Mean of ring column ``col`` (3 columns from it) over the last ``min(kept, w)`` kept samples,
    summed oldest first."""
    nn = kept if kept < w else w
    first = (kept - nn) % w
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for q in range(nn):
        r = (first + q) % w
        s0 += ring[r * RING_COLS + col]
        s1 += ring[r * RING_COLS + col + 1]
        s2 += ring[r * RING_COLS + col + 2]
    c = float(nn)
    return s0 / c, s1 / c, s2 / c


@jit
def _run_steady(cfg, st, ist, w):
    """The detector's run tests (step 2), against the static run's means (while held) or those of
    the run these tests ended last (``EI_RATE_REF``):

    * **vertical rate** (``CF_STATIC_YAW_TOL`` > 0): the window-mean rate about the vertical (the
      axis of the window-mean specific force) within the tolerance of the run's mean rate.
      |omega| is dominated by vibration; a turn starting under it moves the window mean, which
      the vibration does not, and the bias taken out by the difference is the one the static run
      has measured;
    * **specific force** (``CF_STATIC_F_TOL`` > 0): the window-mean specific force within the
      tolerance of the run's mean (the vector difference).  A gentle move-off in a straight line
      changes |f| by a = 0.6 m/s^2 only by a^2 / 2g = 0.02 m/s^2, within the |f| tests, and the
      filter's speed gate never opens while the ZUPT holds its speed at zero; the window mean
      leans by a, which the idle's vibration does not move.

    Ending a held run keeps its means as the reference until both are back within the tolerances
    or the specific-force tests see motion (a turn in place must not start a run of its own when
    the |omega| tests flicker); returns False when a test fails."""
    if ist[EI_HELD] == 1:
        rn = float(ist[EI_RUN_N])
        r0 = st[ES_RUN_SUM] / rn
        r1 = st[ES_RUN_SUM + 1] / rn
        r2 = st[ES_RUN_SUM + 2] / rn
        p0 = st[ES_RUN_SUM + 3] / rn
        p1 = st[ES_RUN_SUM + 4] / rn
        p2 = st[ES_RUN_SUM + 5] / rn
    else:
        r0 = st[ES_RATE_REF]
        r1 = st[ES_RATE_REF + 1]
        r2 = st[ES_RATE_REF + 2]
        p0 = st[ES_F_REF]
        p1 = st[ES_F_REF + 1]
        p2 = st[ES_F_REF + 2]
    fx = st[ES_WIN_SUM + 3] / w
    fy = st[ES_WIN_SUM + 4] / w
    fz = st[ES_WIN_SUM + 5] / w
    rate_ok = True
    if cfg[CF_STATIC_YAW_TOL] > 0.0:
        f_norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        # at rest the specific force points up: the vertical rate is the rate along -f / |f|
        rate_down = -((st[ES_WIN_SUM] / w - r0) * fx + (st[ES_WIN_SUM + 1] / w - r1) * fy
                      + (st[ES_WIN_SUM + 2] / w - r2) * fz) / f_norm
        rate_ok = abs(rate_down) < cfg[CF_STATIC_YAW_TOL]
    f_ok = True
    if cfg[CF_STATIC_F_TOL] > 0.0:
        d0 = fx - p0
        d1 = fy - p1
        d2 = fz - p2
        f_ok = d0 * d0 + d1 * d1 + d2 * d2 < cfg[CF_STATIC_F_TOL] * cfg[CF_STATIC_F_TOL]
    if rate_ok and f_ok:
        ist[EI_RATE_REF] = 0
        return True
    if ist[EI_HELD] == 1:
        st[ES_RATE_REF] = r0
        st[ES_RATE_REF + 1] = r1
        st[ES_RATE_REF + 2] = r2
        st[ES_F_REF] = p0
        st[ES_F_REF + 1] = p1
        st[ES_F_REF + 2] = p2
        ist[EI_RATE_REF] = 1
        if not rate_ok:
            ist[EI_YAW_BREAKS] += 1
        if not f_ok:
            ist[EI_ACC_BREAKS] += 1
    return False


@jit
def _detect(cfg, icfg, st, ist, ring, gx, gy, gz, ax, ay, az):
    """Step 2 for a kept sample: the ring, the window test, the hold and the static-run sums.
    Returns True when the detector holds static."""
    w = icfg[IC_WINDOW]
    c = ist[EI_KEPT]
    r = c % w
    o = r * RING_COLS
    # the sample leaving the window (the forgetting means of the static alignment take it then)
    g0 = ring[o]
    g1 = ring[o + 1]
    g2 = ring[o + 2]
    l0 = ring[o + 3]
    l1 = ring[o + 4]
    l2 = ring[o + 5]
    if c >= w:
        # the window is full: its oldest sample (this slot) leaves the window sums
        for a in range(6):
            st[ES_WIN_SUM + a] -= ring[o + a]
    ring[o] = gx
    ring[o + 1] = gy
    ring[o + 2] = gz
    ring[o + 3] = ax
    ring[o + 4] = ay
    ring[o + 5] = az
    ring[o + 6] = math.sqrt(ax * ax + ay * ay + az * az)
    ring[o + 7] = math.sqrt(gx * gx + gy * gy + gz * gz)
    for a in range(6):
        st[ES_WIN_SUM + a] += ring[o + a]
    ist[EI_KEPT] = c + 1
    still = False
    if c + 1 >= w:
        a_mean, a_std, g_mean, g_std = _window_stats(ring, w, c + 1)
        acc_still = a_std < cfg[CF_STATIC_ACC_STD] and abs(a_mean - cfg[CF_GRAVITY]) < cfg[CF_STATIC_ACC_TOL]
        still = acc_still and g_std < cfg[CF_STATIC_GYRO_STD] and g_mean < cfg[CF_STATIC_GYRO_MEAN_MAX]
        if not acc_still:
            # moving: a later standstill is a new one (its bias may have changed since)
            ist[EI_RATE_REF] = 0
        elif (still and (cfg[CF_STATIC_YAW_TOL] > 0.0 or cfg[CF_STATIC_F_TOL] > 0.0)
              and (ist[EI_HELD] == 1 or ist[EI_RATE_REF] == 1)):
            still = _run_steady(cfg, st, ist, w)
    if still:
        ist[EI_STATIC_RUN] += 1
    else:
        ist[EI_STATIC_RUN] = 0
    held = ist[EI_STATIC_RUN] >= icfg[IC_HOLD]
    if held:
        if ist[EI_HELD] == 0:
            # a static run starts: its sums start with the window of its first held sample
            for a in range(6):
                s = 0.0
                for q in range(w):
                    s += ring[((r + 1 + q) % w) * RING_COLS + a]
                st[ES_RUN_SUM + a] = s
            ist[EI_RUN_N] = w
            for a in range(3):
                st[ES_LEVEL_SUM + a] = st[ES_RUN_SUM + 3 + a]
                st[ES_GYRO_SUM + a] = st[ES_RUN_SUM + a]
            for at in (ES_LEVEL_W, ES_LEVEL_Q, ES_GYRO_W, ES_GYRO_Q):
                st[at] = float(w)
            ist[EI_LEVEL_SKIP] = w
        else:
            for a in range(6):
                st[ES_RUN_SUM + a] += ring[o + a]
            ist[EI_RUN_N] += 1
            # the levelling's mean forgets at CF_LEVEL_DECAY per sample (< 1): a bias that wanders over a long
            # rest (its in-run instability) is levelled as it is now, not as it was on average.  It takes each
            # sample as it leaves the detector's window, so that the newest window, where a move-off shows
            # first (the detector holds for a few samples into it), never enters it; the run's first window
            # is in it from the start (its samples are skipped as they leave)
            if ist[EI_LEVEL_SKIP] > 0:
                ist[EI_LEVEL_SKIP] -= 1
            else:
                _forget(st, ES_LEVEL_SUM, cfg[CF_LEVEL_DECAY], l0, l1, l2)
                # the gyro bias's mean the same way (static_gyro_tau_s): an in-run bias that wanders over
                # a long rest is taken as it is at the move-off
                _forget(st, ES_GYRO_SUM, cfg[CF_GYRO_DECAY], g0, g1, g2)
    ist[EI_HELD] = 1 if held else 0
    return held


@jit
def _track_steady(cfg, icfg, st, ist, fs, nom, n, t):
    """Step 2, the AHRS gate: ``ES_T_DYNAMIC`` becomes ``t`` unless the kept sample at ``t`` is steady
    driving (module docstring), judged on the detector window's means with the filter's attitude."""
    w = icfg[IC_WINDOW]
    if fs[f.FS_INIT] != 1.0 or ist[EI_KEPT] < w:
        # no attitude to level the specific force with yet, or no full window: not known to be steady
        st[ES_T_DYNAMIC] = t
        return
    gx, gy, gz = k.corrected_gyro(nom, n, st[ES_WIN_SUM] / w, st[ES_WIN_SUM + 1] / w, st[ES_WIN_SUM + 2] / w)
    fx = st[ES_WIN_SUM + 3] / w
    fy = st[ES_WIN_SUM + 4] / w
    fz = st[ES_WIN_SUM + 5] / w
    # the down axis in body axes: the third row of C_nb from q_nb (Groves 2013 section 2.2.3)
    qw = nom[k.NOM_Q]
    qx = nom[k.NOM_Q + 1]
    qy = nom[k.NOM_Q + 2]
    qz = nom[k.NOM_Q + 3]
    xz_m = qx * qz - qw * qy
    yz_p = qy * qz + qw * qx
    dx = xz_m + xz_m
    dy = yz_p + yz_p
    dz = qw * qw - qx * qx - qy * qy + qz * qz
    # omega_D = (C_nb omega_b)_D, f_D = (C_nb f_b)_D, |f_h|^2 = |f|^2 - f_D^2
    rate_down = dx * gx + dy * gy + dz * gz
    f_down = dx * fx + dy * fy + dz * fz
    f_h2 = fx * fx + fy * fy + fz * fz - f_down * f_down
    acc = cfg[CF_AHRS_STEADY_ACC]
    if abs(rate_down) >= cfg[CF_AHRS_STEADY_RATE] or f_h2 >= acc * acc:
        st[ES_T_DYNAMIC] = t


@jit
def _shift_geodetic_deg(lat_deg, lon_deg, alt_hae_m, vn, ve, vd, dt_s):
    """The point reached from ``(lat, lon, h)`` moving at the NED velocity for ``dt_s`` (Groves eq.
    2.111, first order): a fix carried from its measurement time to the sample it is applied at."""
    if dt_s == 0.0:
        return lat_deg, lon_deg, alt_hae_m
    lat = lat_deg * DEG_RAD
    r_n, r_e = radii_of_curvature(lat)
    d_lat = vn * dt_s / (r_n + alt_hae_m)
    d_lon = ve * dt_s / ((r_e + alt_hae_m) * math.cos(lat))
    return lat_deg + d_lat * RAD_DEG, lon_deg + d_lon * RAD_DEG, alt_hae_m - vd * dt_s


@jit
def _count_gnss(ist, out, counter):
    """Count one GNSS outcome (``ins15_filter.OUT_*``) under ``counter`` (position or velocity)."""
    if out == f.OUT_REJECTED:
        ist[EI_GATE_REJECTIONS] += 1
    elif out >= f.OUT_FAILED:
        ist[EI_FAIL + out - f.OUT_FAILED] += 1
    else:
        ist[counter] += 1
        if out == f.OUT_RESET:
            ist[EI_RESETS] += 1


@jit
def _apply_fixes(cfg, icfg, st, ist, fcfg, fs, nom, P, n, phi, scr, gate, rq, hist, fix, j_end, t, gx, gy, gz):
    """The fixes due at sample time ``t`` (from ``EI_NEXT_FIX`` to ``j_end``): position, then
    velocity, then, while the heading is unknown, the course of the positions (module docstring,
    step 4).  Returns True when any changed the state."""
    changed = False
    la0 = cfg[CF_LEVER]
    la1 = cfg[CF_LEVER + 1]
    la2 = cfg[CF_LEVER + 2]
    j = ist[EI_NEXT_FIX]
    while j < j_end:
        o = j * FX_SIZE
        j += 1
        if (int(fix[o + FX_USE]) & USE_UPDATE) == 0:
            continue
        vn = fix[o + FX_VEL]
        ve = fix[o + FX_VEL + 1]
        vd = fix[o + FX_VEL + 2]
        # a velocity needs its north and east components (RMC speed and course have no down one)
        vel_ok = math.isfinite(vn) and math.isfinite(ve)
        sn = fix[o + FX_SIG]
        se = fix[o + FX_SIG + 1]
        sd = fix[o + FX_SIG + 2]
        if not (math.isfinite(sn) and math.isfinite(se)):
            sn = cfg[CF_SIG_H_DEFAULT]
            se = cfg[CF_SIG_H_DEFAULT]
        if not math.isfinite(sd):
            sd = cfg[CF_SIG_D_DEFAULT]
        # the position carried from its measurement time to this sample
        if vel_ok:
            cvn = vn
            cve = ve
            cvd = vd if math.isfinite(vd) else nom[k.NOM_VEL + 2]
        else:
            cvn = nom[k.NOM_VEL]
            cve = nom[k.NOM_VEL + 1]
            cvd = nom[k.NOM_VEL + 2]
        lat, lon, alt = _shift_geodetic_deg(fix[o + FX_LAT], fix[o + FX_LON], fix[o + FX_ALT], cvn, cve, cvd,
                                            t - fix[o + FX_T])
        floor = fcfg[f.FC_SIG_FLOOR_M]
        out, _nis = f.update_gnss_position(fcfg, fs, nom, P, n, phi, scr, gate, rq, t, lat * DEG_RAD, lon * DEG_RAD,
                                           alt, max(sn, floor), max(se, floor), max(sd, floor), la0, la1, la2, hist)
        _count_gnss(ist, out, EI_POS_UPDATES)
        changed = True
        use_vel = icfg[IC_USE_VEL] == 1 and vel_ok
        if use_vel:
            _apply_velocity(cfg, st, ist, fcfg, fs, nom, P, n, phi, scr, gate, rq, hist, fix, o, t, gx, gy, gz)
        if fs[f.FS_HEADING] != 1.0 and not use_vel:
            # no velocity: the fixes' course.  Where there is a velocity its own course is used
            # (the synthetic start of tests/fusion/test_pipeline_ins15.py drifted tens of metres
            # when the course of its first centimetres of positions was taken instead)
            if f.course_from_positions(fcfg, fs, nom, P, n, phi, scr[0], t, lat * DEG_RAD, lon * DEG_RAD,
                                       math.sqrt(0.5 * (sn * sn + se * se)), hist) == f.OUT_HEADING_INIT:
                if not math.isfinite(st[ES_T_HEADING]):
                    st[ES_T_HEADING] = t
    ist[EI_NEXT_FIX] = j_end
    return changed


@jit
def _apply_velocity(cfg, st, ist, fcfg, fs, nom, P, n, phi, scr, gate, rq, hist, fix, o, t, gx, gy, gz):
    """The velocity of the fix at row offset ``o`` (its sigmas defaulted and floored); a velocity
    that gives the heading books its time."""
    vn = fix[o + FX_VEL]
    ve = fix[o + FX_VEL + 1]
    vd = fix[o + FX_VEL + 2]
    vfloor = fcfg[f.FC_SIGV_FLOOR_MPS]
    svn = fix[o + FX_SIGV]
    sve = fix[o + FX_SIGV + 1]
    svd = fix[o + FX_SIGV + 2]
    svn = max(cfg[CF_SIGV_DEFAULT] if math.isnan(svn) else svn, vfloor)
    sve = max(cfg[CF_SIGV_DEFAULT] if math.isnan(sve) else sve, vfloor)
    svd = max(cfg[CF_SIGV_DEFAULT] if math.isnan(svd) else svd, vfloor)
    out, _nis = f.update_gnss_velocity(fcfg, fs, nom, P, n, phi, scr, gate, rq, t, vn, ve, vd, svn, sve, svd,
                                       cfg[CF_LEVER], cfg[CF_LEVER + 1], cfg[CF_LEVER + 2], gx, gy, gz, hist)
    _count_gnss(ist, out, EI_VEL_UPDATES)
    st[ES_GNSS_SPEED] = math.sqrt(vn * vn + ve * ve)
    if out == f.OUT_HEADING_INIT and not math.isfinite(st[ES_T_HEADING]):
        st[ES_T_HEADING] = t


@jit
def _constraint(ist, fcfg, fs, nom, P, n, phi, scr, m, gate, rq, kind, counter, hist, t, project):
    """One constraint update through the gate, counted under ``counter``; with ``project`` 1 correcting
    within the range of the projector ``scr[5]`` only (0: the Kalman update)."""
    stc, _nis = f.update_constraint(fcfg, fs, nom, P, n, phi, scr, m, gate[m], rq, kind, t, hist, project)
    if stc == STATUS_OK:
        ist[counter] += 1
    elif stc == STATUS_GATE_REJECTED:
        ist[EI_CONSTRAINT_REJECTIONS] += 1
    else:
        ist[EI_FAIL + stc] += 1


@jit
def _zupt_sigma(cfg, icfg, st, ist):
    """The ZUPT's sigma [m/s]: ``CF_ZUPT``, and with the specific-force test on (``CF_STATIC_F_TOL`` > 0)
    widened by the velocity that the window mean's departure from the static run's mean would
    build over half the window, ``|df| w / (2 rate)``, in quadrature (an adaptive ZUPT: at rest the
    departure is the vibration's, 0.004-0.013 m/s^2 on the car drive, and a 0.02 m/s sigma
    becomes 0.0201-0.0210 m/s; a move-off leans the window mean by its acceleration before the test ends the run,
    and a ZUPT as tight as at rest would tilt the attitude to explain that acceleration away)."""
    sigma = cfg[CF_ZUPT]
    if cfg[CF_STATIC_F_TOL] <= 0.0 or ist[EI_HELD] != 1:
        return sigma
    w = float(icfg[IC_WINDOW])
    rn = float(ist[EI_RUN_N])
    d0 = st[ES_WIN_SUM + 3] / w - st[ES_RUN_SUM + 3] / rn
    d1 = st[ES_WIN_SUM + 4] / w - st[ES_RUN_SUM + 4] / rn
    d2 = st[ES_WIN_SUM + 5] / w - st[ES_RUN_SUM + 5] / rn
    dv = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) * w / (2.0 * cfg[CF_RATE_HZ])
    return math.sqrt(sigma * sigma + dv * dv)


@jit
def _nhc_adaptive(cfg):
    """Whether the NHC's sigmas adapt to the body's motion (:func:`_nhc_sigmas`)."""
    return cfg[CF_NHC_RATE_K] > 0.0 or cfg[CF_NHC_RATE_K + 1] > 0.0 or cfg[CF_NHC_ACCEL_K] > 0.0


@jit
def _nhc_accumulate(st, gx, gy, gz, ax, ay, az):
    """A kept sample into the constraint interval's sums (``ES_NHC_SUM``)."""
    st[ES_NHC_SUM] += gx
    st[ES_NHC_SUM + 1] += gy
    st[ES_NHC_SUM + 2] += gz
    st[ES_NHC_SUM + 3] += ax
    st[ES_NHC_SUM + 4] += ay
    st[ES_NHC_SUM + 5] += az
    st[ES_NHC_N] += 1.0


@jit
def _nhc_reset(st):
    """A new constraint interval: its sums start empty."""
    for a in range(6):
        st[ES_NHC_SUM + a] = 0.0
    st[ES_NHC_N] = 0.0


@jit
def nhc_adaptive_sigmas(sigma_lat_mps, sigma_vert_mps, k_yaw_m, k_pitch_m, k_accel_s, yaw_rate_radps,
                        pitch_rate_radps, forward_acc_mps2):
    """The adaptive NHC's sigmas [m/s]: the white sigmas widened, in quadrature, by the violation the body's
    motion explains (docs/results.md, "An adaptive NHC sigma from the data")::

        sigma_lat^2  = s_lat^2  + (k_yaw yaw_rate)^2
        sigma_vert^2 = s_vert^2 + (k_pitch pitch_rate)^2 + (k_accel forward_acc)^2

    The rate terms are the velocity ``omega x l`` of a point whose arm ``l`` from the IMU is known only to
    ``k`` (the yaw rate moves it sideways, the pitch rate up and down), the acceleration term the body's
    squat and dive on its suspension; vehicle axes (x forward, y right, z down)."""
    a = k_yaw_m * yaw_rate_radps
    b = k_pitch_m * pitch_rate_radps
    c = k_accel_s * forward_acc_mps2
    return (math.sqrt(sigma_lat_mps * sigma_lat_mps + a * a),
            math.sqrt(sigma_vert_mps * sigma_vert_mps + b * b + c * c))


@jit
def _nhc_sigmas(cfg, st, nom, n, c_vb):
    """The NHC's (lateral, vertical) sigmas [m/s]: ``CF_NHC_LATERAL``, ``CF_NHC_VERTICAL``, and with the
    adaptive NHC on (:func:`_nhc_adaptive`) :func:`nhc_adaptive_sigmas` of the constraint interval's
    mean rate and specific force (the raw samples corrected with the nominal biases, in vehicle axes
    through ``c_vb``) and the forward acceleration ``f_x + g_x`` (gravity through the filter's attitude).
    An interval without a sample (a grid sample that closes none) keeps the white sigmas."""
    if not _nhc_adaptive(cfg) or st[ES_NHC_N] < 1.0:
        return cfg[CF_NHC_LATERAL], cfg[CF_NHC_VERTICAL]
    c = st[ES_NHC_N]
    w0, w1, w2 = k.corrected_gyro(nom, n, st[ES_NHC_SUM] / c, st[ES_NHC_SUM + 1] / c, st[ES_NHC_SUM + 2] / c)
    f0, f1, f2 = k.corrected_accel(nom, n, st[ES_NHC_SUM + 3] / c, st[ES_NHC_SUM + 4] / c, st[ES_NHC_SUM + 5] / c)
    # gravity in body axes: g C_nb[2, :] (the third row of C_nb from q_nb, Groves 2013 section 2.2.3)
    qw = nom[k.NOM_Q]
    qx = nom[k.NOM_Q + 1]
    qy = nom[k.NOM_Q + 2]
    qz = nom[k.NOM_Q + 3]
    g = cfg[CF_GRAVITY]
    a0 = f0 + g * 2.0 * (qx * qz - qw * qy)
    a1 = f1 + g * 2.0 * (qy * qz + qw * qx)
    a2 = f2 + g * (qw * qw - qx * qx - qy * qy + qz * qz)
    pitch_rate = c_vb[3] * w0 + c_vb[4] * w1 + c_vb[5] * w2
    yaw_rate = c_vb[6] * w0 + c_vb[7] * w1 + c_vb[8] * w2
    forward_acc = c_vb[0] * a0 + c_vb[1] * a1 + c_vb[2] * a2
    return nhc_adaptive_sigmas(cfg[CF_NHC_LATERAL], cfg[CF_NHC_VERTICAL], cfg[CF_NHC_RATE_K],
                               cfg[CF_NHC_RATE_K + 1], cfg[CF_NHC_ACCEL_K], yaw_rate, pitch_rate, forward_acc)


@jit
def _row_variance(H, P, n, r):
    """``h P h'`` of row ``r`` of ``H`` (``m x n``, row-major) with the error covariance ``P``."""
    o = r * n
    s = 0.0
    for i in range(n):
        hi = H[o + i]
        if hi == 0.0:
            continue
        acc = 0.0
        for j in range(n):
            if H[o + j] != 0.0:
                acc += P[i * n + j] * H[o + j]
        s += hi * acc
    return s


@jit
def _nhc_mean_test(cfg, st, P, n, z, H, R):
    """The NHC's innovation-based adaptive sigma: a mean test over the recent innovations.

    Per row, the exponential means (weight ``alpha`` = constraint interval / window, about ``N = (2 - alpha)
    / alpha`` updates) of the innovation ``nu`` and of its variance ``S = h P h' + R``.  White innovations
    have a mean of variance ``S / N``; a violation correlated over the window (a bias ``b`` the filter keeps
    taking as information) leaves a mean ``m`` beyond it.  Such a violation is, for the filter, a white
    sigma of ``N b^2`` at this rate (its low-frequency power), so ``R`` gains the excess ``N m^2 - S``
    where it is positive (the mean test: ``|m| > sqrt(S / N)``).  No inflation until the means have
    gathered 95 % of their weight (three windows)."""
    a = cfg[CF_NHC_INNOV_ALPHA]
    st[ES_NHC_W] = (1.0 - a) * st[ES_NHC_W] + a
    n_eff = (2.0 - a) / a
    for r in range(2):
        rr = r * 2 + r
        s = _row_variance(H, P, n, r) + R[rr]
        st[ES_NHC_INNOV + r] = (1.0 - a) * st[ES_NHC_INNOV + r] + a * z[r]
        st[ES_NHC_S + r] = (1.0 - a) * st[ES_NHC_S + r] + a * s
        if st[ES_NHC_W] < 0.95:
            continue
        mean = st[ES_NHC_INNOV + r] / st[ES_NHC_W]
        excess = n_eff * mean * mean - st[ES_NHC_S + r] / st[ES_NHC_W]
        if excess > 0.0:
            R[rr] += excess


@jit
def _grid_constraints(cfg, icfg, st, ist, ring, fcfg, fs, nom, P, n, phi, scr, gate, rq, c_vb, hist, t, held,
                      speed_mps):
    """The constraint of a grid sample (module docstring, step 4)."""
    z = scr[1]
    H = scr[2]
    R = scr[3]
    vn = nom[k.NOM_VEL]
    ve = nom[k.NOM_VEL + 1]
    aligned = fs[f.FS_HEADING] == 1.0
    speed = math.sqrt(vn * vn + ve * ve)
    if not aligned and not math.isfinite(st[ES_GNSS_SPEED]) and (icfg[IC_ZUPT] == 0
                                                                 or ist[EI_STATIC_ALIGNMENTS] == 0):
        # unaligned and fed positions alone: nothing holds the INS velocity without ZUPT, nor with
        # it before the first levelling (it runs away in the detector's first window and hold on
        # a consumer IMU's turn-on biases, and a gate on that speed kept ZUPT and the levelling
        # off at rest for good), so it is no gate; the detector alone decides.  With ZUPT on and
        # levelled once, its updates hold the velocity, and the gate keeps them off a moving vehicle
        speed = 0.0
    if held and speed < cfg[CF_STATIC_MAX_SPEED]:
        if not aligned and icfg[IC_ZUPT] == 1:
            # the detector trusted (ZUPT on): the fixes at rest hold no course, the fit starts at the move-off
            f.course_restart(fs)
        if not aligned:
            rn = float(ist[EI_RUN_N])
            # the forgetting means (static_level_tau_s, static_gyro_tau_s; the newest window left out), or
            # the whole run's means
            fx, fy, fz, n_level = _static_mean(st, ES_LEVEL_SUM, cfg[CF_LEVEL_DECAY], ES_RUN_SUM + 3, rn)
            wx, wy, wz, n_gyro = _static_mean(st, ES_GYRO_SUM, cfg[CF_GYRO_DECAY], ES_RUN_SUM, rn)
            f.align_static(fcfg, fs, nom, P, n, phi, fx, fy, fz, wx, wy, wz, n_gyro, n_level, cfg[CF_RATE_HZ], hist)
            ist[EI_STATIC_ALIGNMENTS] += 1
            if icfg[IC_ZUPT] == 0:
                # without ZUPT the velocity is still zeroed while unaligned and static, or the INS
                # alone runs away before the first heading (its velocity is reset again then)
                f.zero_velocity_unaligned(fcfg, fs, nom, P, n, phi, scr[0], cfg[CF_ZUPT], hist)
        if icfg[IC_ZUPT] == 1:
            m = meas.zero_velocity(nom, n, _zupt_sigma(cfg, icfg, st, ist), z, H, R)
            # before the heading, what a standstill observes (zupt_before_heading): a held filter's full
            # update walks the tilt-bias pair no standstill separates, and linearised about the wrong bias
            # the yaw looks observable (docs/results.md, "A ZUPT before the heading")
            project = 0
            if not aligned and icfg[IC_ZUPT_BEFORE_HEADING] != ZUPT_BH_ALL:
                f.zupt_projector_unaligned(nom, n, scr[5], icfg[IC_ZUPT_BEFORE_HEADING] == ZUPT_BH_OBSERVABLE)
                project = 1
            _constraint(ist, fcfg, fs, nom, P, n, phi, scr, m, gate, rq, f.KIND_ZUPT, EI_ZUPT, hist, t, project)
        if icfg[IC_ZARU] == 1 and aligned:
            g0, g1, g2 = _ring_mean(ring, icfg[IC_WINDOW], ist[EI_KEPT], 0)
            m = meas.zero_angular_rate(nom, n, g0, g1, g2, cfg[CF_ZARU], cfg[CF_ZARU + 1], cfg[CF_ZARU + 2],
                                       z, H, R)
            _constraint(ist, fcfg, fs, nom, P, n, phi, scr, m, gate, rq, f.KIND_ZARU, EI_ZARU, hist, t, 0)
        return True
    if not aligned:
        return False
    changed = False
    if icfg[IC_NHC] == 1:
        sigma_lat, sigma_vert = _nhc_sigmas(cfg, st, nom, n, c_vb)
        m = meas.non_holonomic(nom, n, c_vb, sigma_lat, sigma_vert, cfg[CF_NHC_LEVER],
                               cfg[CF_NHC_LEVER + 1], cfg[CF_NHC_LEVER + 2], fs[f.FS_LAST_GYRO],
                               fs[f.FS_LAST_GYRO + 1], fs[f.FS_LAST_GYRO + 2], z, H, R)
        if cfg[CF_NHC_INNOV_ALPHA] > 0.0:
            _nhc_mean_test(cfg, st, P, n, z, H, R)
        _constraint(ist, fcfg, fs, nom, P, n, phi, scr, m, gate, rq, f.KIND_NHC, EI_NHC, hist, t, 0)
        changed = True
    if icfg[IC_ODOMETER] == 1 and math.isfinite(speed_mps):
        m = f.odometer_rows(fs, nom, n, c_vb, t, speed_mps, cfg[CF_ODOMETER], cfg[CF_ODOMETER_DELAY_S], z, H, R)
        if m == 0:
            # the speed describes a time the filter's history does not reach yet
            ist[EI_ODOMETER_NO_HISTORY] += 1
        else:
            _constraint(ist, fcfg, fs, nom, P, n, phi, scr, m, gate, rq, f.KIND_ODOMETER, EI_ODOMETER, hist, t, 0)
            changed = True
    return changed


@jit
def _ahrs_due(cfg, icfg, st, ist, t):
    """Whether the AHRS is used at sample time ``t``: on its grid (advanced here) and, with the gate
    on (``CF_AHRS_STEADY_S > 0``), after that long of steady driving; a grid sample the gate refuses
    is counted (``EI_AHRS_UNSTEADY``)."""
    if icfg[IC_AHRS] == AHRS_OFF or t < st[ES_T_NEXT_AHRS]:
        return False
    st[ES_T_NEXT_AHRS] = _next_grid(st[ES_T_NEXT_AHRS], cfg[CF_AHRS_S], t)
    hold = cfg[CF_AHRS_STEADY_S]
    if hold > 0.0 and t - st[ES_T_DYNAMIC] < hold:
        ist[EI_AHRS_UNSTEADY] += 1
        return False
    return True


@jit
def _ahrs_aiding(cfg, icfg, ist, fcfg, fs, nom, P, n, phi, scr, gate, rq, hist, t, roll, pitch, yaw):
    """The device's AHRS attitude (``AHRS_ATTITUDE``) or yaw (``AHRS_YAW``) as a measurement (module
    docstring); its yaw is magnetic: the declination turns it to true north.  Before the heading
    is known the yaw sets it.  Returns True when the state changed."""
    if not (math.isfinite(roll) and math.isfinite(pitch) and math.isfinite(yaw)):
        return False
    roll, pitch, yaw = euler_device_to_ned(icfg[IC_EULER], roll, pitch, yaw)
    yaw = yaw + fs[f.FS_DECL]
    if fs[f.FS_HEADING] != 1.0:
        f.set_heading(fcfg, fs, nom, P, n, phi, yaw, cfg[CF_AHRS_YAW], hist)
        return True
    use_tilt = 1 if icfg[IC_AHRS] == AHRS_ATTITUDE else 0
    m = meas.attitude_euler(nom, n, roll, pitch, yaw, cfg[CF_AHRS_TILT], cfg[CF_AHRS_TILT], cfg[CF_AHRS_YAW],
                            use_tilt, use_tilt, 1, scr[1], scr[2], scr[3])
    _constraint(ist, fcfg, fs, nom, P, n, phi, scr, m, gate, rq, f.KIND_ATTITUDE, EI_ATTITUDE, hist, t, 0)
    return True


@jit
def _initialise(cfg, icfg, st, ist, ring, fcfg, fs, nom, P, n, prm, phi, hist,
                fix, j, t, decl):
    """Step 3 at sample time ``t`` from fix ``j``: position, velocity (or zero), levelled roll and
    pitch from the window-mean specific force, heading unknown."""
    o = j * FX_SIZE
    a0, a1, a2 = _ring_mean(ring, icfg[IC_WINDOW], ist[EI_KEPT], 3)
    roll, pitch = k.level_from_accel(a0, a1, a2)
    vn = fix[o + FX_VEL]
    ve = fix[o + FX_VEL + 1]
    vd = fix[o + FX_VEL + 2]
    if not (math.isfinite(vn) and math.isfinite(ve)):
        vn = 0.0
        ve = 0.0
    if not math.isfinite(vd):
        vd = 0.0
    s = cfg[CF_INIT_SIG_POS_MIN]
    for i in range(3):
        sig = fix[o + FX_SIG + i]
        if not math.isfinite(sig):
            sig = cfg[CF_SIG_H_DEFAULT] if i < 2 else cfg[CF_SIG_D_DEFAULT]
        sig = max(sig, fcfg[f.FC_SIG_FLOOR_M])
        if sig > s:
            s = sig
    f.filter_initialise(fcfg, fs, nom, P, n, prm, phi, hist, t, fix[o + FX_LAT],
                        fix[o + FX_LON], fix[o + FX_ALT], vn, ve, vd, roll, pitch, math.nan, s,
                        cfg[CF_INIT_SIG_VEL], cfg[CF_INIT_SIG_TILT], cfg[CF_INIT_SIG_YAW], cfg[CF_BG_SIGMA0],
                        cfg[CF_BA_SIGMA0], cfg[CF_SG_SIGMA0], cfg[CF_SA_SIGMA0])
    fs[f.FS_DECL] = decl
    st[ES_T_INIT] = t
    st[ES_T_NEXT_GRID] = t + cfg[CF_CONSTRAINT_S]
    st[ES_T_NEXT_AHRS] = t


@jit
def _init_candidate(fix, nfix, j, t, first):
    """The fix that would start the filter at a sample at ``t`` (-1: none): the first allowed to
    (``USE_INIT``) among those due, not before ``t`` for the first sample."""
    while j < nfix and fix[j * FX_SIZE + FX_T] <= t:
        o = j * FX_SIZE
        if not (first and fix[o + FX_T] < t) and (int(fix[o + FX_USE]) & USE_INIT) != 0:
            return j
        j += 1
    return -1


@jit
def _next_grid(t_next, interval, t):
    """The first grid time after ``t`` (multiples of ``interval`` from the previous one)."""
    while t_next <= t:
        t_next += interval
    return t_next


@jit
def ins15_run(cfg, icfg, st, ist, ring, fcfg, fs, nom, P, n, prm, work, phi, scr, gate, rq, c_vb, hist, imu, k0, k1,
              fix, nfix, rows):
    """Samples ``k0 <= k < k1`` of ``imu`` through the strapdown runtime and filter (module docstring).

    Parameters
    ----------
    cfg, icfg : settings (``CF_*``, ``IC_*``); st, ist : runtime state (``ES_*``, ``EI_*``);
    ring (``RING_MAX * RING_COLS``) : the detector window.
    fcfg, fs, nom, P, n, prm, work, phi, rq : the filter (:mod:`hybridnav.core.ins15_filter`);
        scr : its scratch ``(dx, z, H, R, uwork)``; gate (7) : NIS thresholds by measurement size;
        c_vb (9) : body-to-vehicle rotation of the vehicle constraints (identity: the sources
        turn the IMU into vehicle axes); hist : the smoother history ``(h_t, h_nom, h_pp, h_pf,
        h_phi, h_u)``.
    imu : IMU sample rows; fix : GNSS fix rows (``nfix`` valid, sorted by time).
    rows : solution rows out, room for ``2 (k1 - k0)``... one per kept sample: ``k1 - k0``.

    Returns
    -------
    (event, k, n_rows) : ``EVENT_DONE`` (``k = k1``), or ``EVENT_DECLINATION`` /
        ``EVENT_HISTORY_FULL`` with the sample ``k`` to resume at (nothing of it done).
    """
    nr = 0
    smooth = fcfg[f.FC_SMOOTH] == 1.0
    for kk in range(k0, k1):
        o = kk * IM_SIZE
        t = imu[o + IM_T]
        # events the host must serve first: nothing of this sample is changed before them
        if smooth and fs[f.FS_HIST_COUNT] + SMOOTHER_MARGIN > fs[f.FS_HIST_CAP]:
            ist[EI_NO_ROOM] += 1
            return EVENT_HISTORY_FULL, kk, nr
        if fs[f.FS_INIT] != 1.0 and icfg[IC_DECL_FROM_FIX] == 1:
            jd = _init_candidate(fix, nfix, ist[EI_NEXT_FIX], t, ist[EI_KEPT] == 0)
            if jd >= 0 and math.isnan(fix[jd * FX_SIZE + FX_DECL]):
                ist[EI_EVENT_FIX] = jd
                return EVENT_DECLINATION, kk, nr
        raw = ist[EI_RAW]
        ist[EI_RAW] = raw + 1
        gx = imu[o + IM_GYRO]
        gy = imu[o + IM_GYRO + 1]
        gz = imu[o + IM_GYRO + 2]
        ax = imu[o + IM_ACC]
        ay = imu[o + IM_ACC + 1]
        az = imu[o + IM_ACC + 2]
        # 1. checks
        if not (math.isfinite(t) and math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)
                and math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)):
            ist[EI_NONFINITE] += 1
            continue
        if imu[o + IM_STALE] == 1.0:
            ist[EI_STALE] += 1
            continue
        first = ist[EI_KEPT] == 0
        if not first:
            if t <= st[ES_T_KEPT]:
                ist[EI_BACKWARDS] += 1
                continue
            dt = t - st[ES_T_KEPT]
            if dt > st[ES_MAX_STEP]:
                st[ES_MAX_STEP] = dt
            # a step over stale rows spans them: a jump only beyond what the rows allow
            if dt > cfg[CF_STEP_LIMIT_S] * (raw - ist[EI_LAST_RAW]):
                ist[EI_JUMPS] += 1
        st[ES_T_KEPT] = t
        ist[EI_LAST_RAW] = raw
        # 2. the stationary detector
        held = _detect(cfg, icfg, st, ist, ring, gx, gy, gz, ax, ay, az)
        if _nhc_adaptive(cfg):
            _nhc_accumulate(st, gx, gy, gz, ax, ay, az)
        if icfg[IC_AHRS] != AHRS_OFF and cfg[CF_AHRS_STEADY_S] > 0.0:
            _track_steady(cfg, icfg, st, ist, fs, nom, n, t)
        if first:
            st[ES_T_FIRST] = t
            # fixes measured before the first sample are not used
            j = ist[EI_NEXT_FIX]
            while j < nfix and fix[j * FX_SIZE + FX_T] < t:
                j += 1
            ist[EI_FIXES_BEFORE_START] += j - ist[EI_NEXT_FIX]
            ist[EI_NEXT_FIX] = j
        # the fixes due at this sample
        j_end = ist[EI_NEXT_FIX]
        while j_end < nfix and fix[j_end * FX_SIZE + FX_T] <= t:
            j_end += 1
        # 3. initialisation
        if fs[f.FS_INIT] != 1.0:
            j = ist[EI_NEXT_FIX]
            while j < j_end and (int(fix[j * FX_SIZE + FX_USE]) & USE_INIT) == 0:
                j += 1
            ist[EI_FIXES_BEFORE_INIT] += j - ist[EI_NEXT_FIX]
            ist[EI_NEXT_FIX] = j
            if j == j_end:
                continue
            decl = fix[j * FX_SIZE + FX_DECL] if icfg[IC_DECL_FROM_FIX] == 1 else cfg[CF_DECL]
            _initialise(cfg, icfg, st, ist, ring, fcfg, fs, nom, P, n, prm, phi, hist, fix, j, t, decl)
            if _nhc_adaptive(cfg):
                # the first constraint interval starts here
                _nhc_reset(st)
            fs[f.FS_LAST_GYRO] = gx
            fs[f.FS_LAST_GYRO + 1] = gy
            fs[f.FS_LAST_GYRO + 2] = gz
            grid = False
            ahrs = _ahrs_due(cfg, icfg, st, ist, t)
        else:
            # 4. propagation and its row
            stp = f.filter_propagate(fcfg, fs, nom, P, n, prm, phi, work, hist, t, gx, gy, gz, ax, ay, az)
            if stp != STATUS_OK:
                ist[EI_PROPAGATE_FAIL + stp] += 1
                continue
            grid = t >= st[ES_T_NEXT_GRID]
            due = j_end > ist[EI_NEXT_FIX]
            ahrs = _ahrs_due(cfg, icfg, st, ist, t)
            if not (grid or due or ahrs):
                f.filter_row(fs, nom, P, n, rows, nr, t)
                nr += 1
                continue
            # an event sample: the covariance brought up to date, re-anchoring and the smoother's epoch
            stc = k.flush_covariance(nom, P, n, prm, phi, 1 if smooth else 0, work)
            if stc != STATUS_OK:
                ist[EI_PROPAGATE_FAIL + stc] += 1
            f.reanchor_if_due(fcfg, fs, nom)
            if smooth and t - fs[f.FS_T_EPOCH] >= fcfg[f.FC_SMOOTHER_INTERVAL_S] - 1e-9:
                f.history_open(fcfg, fs, P, n, nom, phi, hist)
        # the fixes due, then the grid constraints and the AHRS
        _apply_fixes(cfg, icfg, st, ist, fcfg, fs, nom, P, n, phi, scr, gate, rq, hist, fix, j_end, t, gx, gy, gz)
        if grid:
            st[ES_T_NEXT_GRID] = _next_grid(st[ES_T_NEXT_GRID], cfg[CF_CONSTRAINT_S], t)
            _grid_constraints(cfg, icfg, st, ist, ring, fcfg, fs, nom, P, n, phi, scr, gate, rq, c_vb, hist, t, held,
                              imu[o + IM_SPEED])
            if _nhc_adaptive(cfg):
                _nhc_reset(st)
        if ahrs:
            if _ahrs_aiding(cfg, icfg, ist, fcfg, fs, nom, P, n, phi, scr, gate, rq, hist, t, imu[o + IM_EULER],
                            imu[o + IM_EULER + 1], imu[o + IM_EULER + 2]):
                if not math.isfinite(st[ES_T_HEADING]) and fs[f.FS_HEADING] == 1.0:
                    st[ES_T_HEADING] = t
        f.filter_row(fs, nom, P, n, rows, nr, t)
        nr += 1
    return EVENT_DONE, k1, nr
