"""The error-state INS as a filter: initialise, propagate, update, reset, align, smoother history.

The filter-level steps of the strapdown INS/GNSS filter over the kernels of
:mod:`hybridnav.core.ins15` (mechanisation, covariance), :mod:`hybridnav.core.measurements`
(``(z, H, R)``) and :mod:`hybridnav.core.ekf` (the one update), on flat buffers.  Both the host
filter (:class:`hybridnav.fusion.ins.Ins15Filter`) and the pipeline's compiled loop
(:mod:`hybridnav.core.engine_ins15`) call these functions: one implementation.

Buffers (allocated by the host, sizes below):

* ``nom`` (``ins15.NOM_SIZE``), ``P`` (n*n), ``prm`` (``ins15.PRM_SIZE``): nominal state,
  error covariance, process noise (layouts in :mod:`hybridnav.core.ins15`);
* ``fs`` (``FS_SIZE``): the filter's scalars (time, flags, last gyro sample, counts, the last
  accepted time of each measurement kind, the smoother-epoch bookkeeping) and its rings (the course
  fit's fixes, the velocity matching's intervals, the odometer's history);
* ``fcfg`` (``FC_SIZE``): settings the steps read (re-anchoring distance, heading speed and
  offset, re-acquisition, noise figures for the alignment);
* ``rq`` (``RQ_SIZE``): gate-rejected GNSS position and velocity fixes kept for re-acquisition;
* scratch: ``dx`` (n), ``z`` (6), ``H`` (6n), ``R`` (36), ``uwork`` (``ekf.update_work_size(n, 6)``),
  ``work`` (``ins15.work_size(n)``), ``phi`` (n*n, the transition accumulated between smoother
  epochs);
* smoother history (``smooth`` 1): ``h_t`` (cap), ``h_nom`` (cap * NOM_SIZE), ``h_pp``, ``h_pf``,
  ``h_phi`` (cap * n * n each) and ``h_u`` (cap * n), ``fs[FS_HIST_CAP]`` rows, passed as the
  tuple ``hist``; the RTS pass over it is host work (:meth:`hybridnav.fusion.ins.Ins15Filter.smooth`).
  The scratch buffers go as the tuple ``scr = (dx, z, H, R, uwork, proj)`` (``proj``: n*n, a gain's
  projector).  (Grouped, so that no step takes 30 arguments or more: Python then passes them as ``*args``,
  which numba cannot inline.)

The covariance: :func:`hybridnav.core.ins15.propagate_increments` may gather steps before it
propagates ``P`` (``PRM_COV_INTERVAL``); every step here that reads or writes ``P`` expects it
brought up to date first (:func:`hybridnav.core.ins15.flush_covariance`: the pipeline's loop does
it at every event sample, the host filter before each of its calls).

Smoother epochs (the RTS model): an epoch opens at the initialisation, at an update at a new
time (updates at one time share an epoch) and, at an event sample, when ``smoother_interval_s``
has passed since the last one; the next propagation closes it (filtered covariance and nominal
state stored).  Epoch ``r`` holds the predicted covariance, the transition from epoch ``r-1``,
the filtered covariance and nominal state, and ``u``, the sum of the injected corrections.

Resets in the smoother model: a step that sets a block of the state to a new value with a new
covariance and clears its cross-covariances (the re-acquisition, the unaligned GNSS and
zero-velocity resets, the static alignment's tilt and gyro bias, the heading's initialisation)
is not a measurement update: the block's new error is independent of everything before.  It
is a transition ``dx+ = T dx- + S w`` with ``T = I - S`` (``S`` selects the block) and ``w`` of
the new covariance, so the reset's covariance is ``T P T^T + S R S^T``, exactly what the filter
writes.  The epoch records it as part of its prediction (:func:`history_reset_begin`,
:func:`history_reset_rows`, :func:`history_reset_end`): the block's rows of its transition are
zeroed and its predicted covariance is the one after the reset, so the RTS gain of the block is
zero and nothing of what follows the reset reaches back into the block before it; the other
states smooth across it.  The heading's initialisation is a cut of every row (the whole segment
before it is smoothed on its own): its yaw jump is far outside the error state's small angles,
and the filter keeps the tilt covariance of the old yaw.  A reset after an update at the same
time opens an epoch of its own (at that time, transition identity), so that the epoch's
prediction, update and reset keep their order.

Re-acquisition after an outage: GNSS position and velocity fixes rejected by the chi-square
gate are remembered; when ``reacquire_after`` consecutive rejected fixes agree with one another,
the filter trusts them over its drifted state: the position (or velocity) is reset to the fix,
its covariance set to the fix's, its cross-covariances cleared.  "Agree" is, as a rule, that each
older fix differs from the newest by less than ``reacquire_tol_sigma`` combined measurement
sigmas plus, for positions, three filter velocity sigmas of drift between them; a position reset
then raises the velocity variance to the drift rate it revealed.  But when three or more position
fixes (at two times or more) have innovations whose straight-line slope in time, the velocity
error they show, lies beyond ``reacquire_tol_sigma`` combined sigmas of the slope and the
filter's own velocity, the filter's drift allowance is what is wrong: they then agree by
themselves, when their innovations lie on that line (the older within ``reacquire_tol_sigma`` of
their sigmas of the line through them, the newest within that many combined sigmas of its value
at its time, so that a lone outlier never resets), and the slope resets the velocity too (its
variance the slope's).  Until 2026-12-24 the first rule was the only one, and a filter whose
velocity was wrong beyond its sigma (over-confident after an outage) could never re-acquire: it
ran kilometres off with its good fixes rejected (docs/results.md, "The divergences traced").

The first heading by velocity matching (``FC_HEADING_ALIGNMENT`` ``HEADING_VELOCITY_MATCH``, for a
body whose yaw from its travel is unknown: a handheld device): before the heading is known the
mechanisation runs with its levelled tilt and an arbitrary yaw and its velocity is reset to each
GNSS velocity, so between two fixes its horizontal velocity change is the true one turned by its
yaw error.  The changes over intervals of at least ``VM_MIN_INTERVAL_S`` within
``FC_COURSE_WINDOW_S`` are matched to the fixes' by the least-squares rotation (2-D Wahba /
Procrustes, :func:`velocity_match_fit`), and the heading is set once that rotation's sigma (the
fixes' noise, the accelerometer's, the filter's own tilt and bias uncertainty, the gyro bias over
the intervals' age, scaled up by a residual larger than expected) is within ``atan(1 /
FC_HEADING_SIGMAS)``, the course rule's largest heading sigma (:func:`velocity_match_push`).
Fixes without a velocity still take the course of the positions.

The odometer's history (``FC_ODOMETER_HISTORY_S`` > 0: a filter told ``odometer_delay_s``): a speed
estimated over a window of samples describes the window's centre, ``d`` before the row it arrives on
(the wheel-vibration speedometer's 1.995 s).  The propagation stores the nominal ``q_nb`` and ``v_n``
every ``FC_ODOMETER_HISTORY_S`` (the constraint interval) in a ring of ``ODO_MAX`` entries
(:func:`odometer_history_push`), each less the sum of the velocity corrections injected so far
(:func:`_inject` adds every ``dv`` to ``fs[FS_ODO_DV:]``), so that an entry plus the sum at a later time
is the speed then with every correction applied since: the row at ``t`` compares the speed with
``(1 + s) (C_vb C_nb(t - d)^T (v_n(t - d) + dv since))[0]``, interpolated between the entries (the
current state the newest; :func:`odometer_history_speed`, :func:`odometer_rows`), and its Jacobian is
the current row's (the errors taken as constant over the delay).  Why not the first-order
``v_fwd - a_fwd d`` it replaced: that misses ``jerk d^2 / 2`` whenever the acceleration changes within
the delay (braking, entering a turn), metres per second at 2 s.  The heading's initialisation starts the
history again (a cut).

References: Groves (2013) sections 14.1.1 (closed-loop error-state filter), 5.6.1 (levelling,
gyro bias from a static mean), 14.2.x (covariance), 16.2 (constraints); Rauch, Tung and
Striebel (1965); Wahba (1965), in 2-D the orthogonal Procrustes problem; Groves (2013) section
5.6.3 (in-motion alignment from the velocity).  Portable (``math`` and ``hybridnav.core.*``),
numba-compatible: math only, no allocation (the rings and the open interval live in ``fs``).
"""

import math

from hybridnav.core import ins15 as k
from hybridnav.core import measurements as meas
from hybridnav.core._jit import jit
from hybridnav.core.constants import (HEADING_SIDESLIP_DEG, ODOMETER_HISTORY_ENTRIES, RAD_DEG, STANDARD_GRAVITY_MPS2,
                                      WGS84_OMEGA_IE_RADPS)
from hybridnav.core.earth import earth_rate_n
from hybridnav.core.ekf import ekf_update_states
from hybridnav.core.frames import curvilinear_offset_from_geodetic, geodetic_from_curvilinear_offset
from hybridnav.core.rotation import dcm_from_quat, euler_from_quat, quat_from_euler
from hybridnav.core.status import STATUS_GATE_REJECTED, STATUS_OK
from hybridnav.core.stream import (ROW_ACC, ROW_ALT, ROW_ATT, ROW_LAT, ROW_LON, ROW_SIG, ROW_SIG_ATT, ROW_SIG_VEL,
                                   ROW_SIZE, ROW_T, ROW_UPDATE, ROW_VEL)

# measurement kinds (last accepted time per kind in fs)
KIND_POS = 0
KIND_VEL = 1
KIND_NHC = 2
KIND_ZUPT = 3
KIND_ZARU = 4
KIND_ODOMETER = 5
KIND_ATTITUDE = 6
KIND_COUNT = 7

# filter scalars (fs)
FS_T = 0  # time of the state [s] (NaN: none)
FS_INIT = 1  # 1.0 once initialised
FS_HEADING = 2  # 1.0 once the heading is known
FS_UPDATED = 3  # 1.0 after a GNSS position update since the last row
FS_LAST_GYRO = 4  # 3: the last raw gyro sample [rad/s] (the GNSS velocity lever arm)
FS_REANCHORS = 7
FS_RESETS = 8  # re-acquisitions
FS_T_ACCEPT = 9  # KIND_COUNT: last accepted time per kind (NaN: none)
FS_EPOCH_OPEN = FS_T_ACCEPT + KIND_COUNT  # 1.0 while a smoother epoch is open
FS_T_EPOCH = FS_EPOCH_OPEN + 1  # time of the last epoch opened
FS_HIST_COUNT = FS_EPOCH_OPEN + 2  # epochs stored
FS_HIST_CAP = FS_EPOCH_OPEN + 3  # epochs the history buffers hold
FS_DECL = FS_EPOCH_OPEN + 4  # magnetic declination for the AHRS yaw [rad], east positive
FS_COURSE_N = FS_EPOCH_OPEN + 5  # fixes held for the course fit (course_from_positions)
FS_COURSE_HEAD = FS_EPOCH_OPEN + 6  # the ring slot the next fix goes to
FS_COURSE = FS_EPOCH_OPEN + 7  # COURSE_MAX * COURSE_ITEM: the course ring
#: fixes the course fit holds (the newest; older than FC_COURSE_WINDOW_S are dropped first)
COURSE_MAX = 64
COURSE_ITEM = 4  # time [s], latitude, longitude [rad], horizontal sigma [m]
# the velocity matching (velocity_match_push): the open interval, from a GNSS velocity while unaligned on
FS_VM_T = FS_COURSE + COURSE_MAX * COURSE_ITEM  # time of its first fix [s] (NaN: no interval open)
FS_VM_T_LAST = FS_VM_T + 1  # time of its last fix [s]
FS_VM_MECH = FS_VM_T + 2  # 2: the nominal north, east velocity just after the last fix's reset [m/s]
FS_VM_SUM = FS_VM_T + 4  # 2: the nominal velocity's change since its first fix, the resets left out [m/s]
FS_VM_GNSS = FS_VM_T + 6  # 2: its first fix's north, east velocity [m/s]
FS_VM_VAR = FS_VM_T + 8  # that fix's velocity variance per horizontal axis [m^2/s^2]
FS_VM_N = FS_VM_T + 9  # intervals held in the ring
FS_VM_HEAD = FS_VM_T + 10  # the ring slot the next interval goes to
FS_VM = FS_VM_T + 11  # VM_MAX * VM_ITEM: the ring of closed intervals
#: intervals the velocity matching holds (the newest; older than FC_COURSE_WINDOW_S are dropped first)
VM_MAX = 128
#: start and end time [s], dv_mech north, east, dv_gnss north, east [m/s], velocity variance per axis of
#: the start and end fixes [m^2/s^2]
VM_ITEM = 8
#: an interval between GNSS velocities longer than this is not used [s] (a fix or two missed at 1 Hz; over
#: an outage the unaligned INS runs free and its velocity change is its own error)
VM_MAX_INTERVAL_S = 2.0
#: the velocity matching's intervals span at least this long [s] (the fixes between are reset to but not
#: matched): the hand's swing within a stride, which the mechanisation sees and a receiver's velocity
#: only partly, averages out of both, and the fixes' noise enters only at each interval's two ends (on the
#: real walk 0.5 s did better than 0.25 s, every 4 Hz fix, and than 1 s: docs/results.md, "The walk")
VM_MIN_INTERVAL_S = 0.5
#: the velocity matching sets the heading from this many intervals on (its residual then has 2 N - 1 >= 7
#: degrees of freedom)
VM_MIN_INTERVALS = 4
# the odometer's history (odometer_history_push, odometer_history_speed; FC_ODOMETER_HISTORY_S > 0 only)
FS_ODO_DV = FS_VM + VM_MAX * VM_ITEM  # 3: the NED velocity corrections injected since the ring started [m/s]
FS_ODO_N = FS_ODO_DV + 3  # entries held in the ring
FS_ODO_HEAD = FS_ODO_DV + 4  # the ring slot the next entry goes to
FS_ODO = FS_ODO_DV + 5  # ODO_MAX * ODO_ITEM: the ring, oldest overwritten first
#: entries the odometer's history holds: it reaches (ODO_MAX - 1) FC_ODOMETER_HISTORY_S back at least, and
#: the schema allows a delay of (ODO_MAX - 2) of them (one spacing of margin: 6.2 s at 0.1 s)
ODO_MAX = ODOMETER_HISTORY_ENTRIES
#: time [s], q_nb (4), the nominal NED velocity less FS_ODO_DV then [m/s] (3)
ODO_ITEM = 8
FS_SIZE = FS_ODO + ODO_MAX * ODO_ITEM

#: the mean velocity of a course fit is set with at least this sigma [m/s] (the speed changes
#: within the fitted span)
COURSE_VEL_SIGMA_MPS = 2.0
#: the default sideslip allowance of a course taken for the heading [rad] (``FC_HEADING_SIDESLIP_RAD``)
SIDESLIP_RAD = HEADING_SIDESLIP_DEG / RAD_DEG

# filter settings (fcfg)
FC_REANCHOR_M = 0  # re-anchor the offset origin beyond this [m]
FC_HEADING_SPEED_MPS = 1  # a GNSS velocity this fast gives the first heading
FC_HEADING_OFFSET_RAD = 2  # yaw of the IMU x axis from the direction of travel
FC_REACQUIRE_AFTER = 3  # consistent gate-rejected fixes before a reset (0: never)
FC_REACQUIRE_TOL_SIGMA = 4
FC_SMOOTHER_INTERVAL_S = 5  # longest time between smoother epochs
FC_ARW = 6  # gyro white-noise density [rad/s/sqrt(Hz)] (the static gyro-bias sigma)
FC_BG_INSTABILITY = 7  # [rad/s]
FC_VRW = 8  # accelerometer white-noise density [m/s^2/sqrt(Hz)] (the levelled tilt's own noise)
FC_SMOOTH = 9  # 1.0: keep the smoother history
FC_SIG_FLOOR_M = 10  # lower bound of a receiver's position sigmas [m] (a GnssFix's; not of a GnssPosition)
FC_SIGV_FLOOR_MPS = 11  # lower bound of a receiver's velocity sigmas [m/s]
FC_HEADING_SIGMAS = 12  # a course gives the heading when its speed exceeds this many of its sigmas
FC_COURSE_WINDOW_S = 13  # the course fit of positions, and the velocity matching, span at most this long [s]
FC_HEADING_ALIGNMENT = 14  # HEADING_COURSE or HEADING_VELOCITY_MATCH: how a GNSS velocity gives the first heading
FC_ODOMETER_HISTORY_S = 15  # the odometer's history: an entry this often [s] (the constraint interval; 0: none)
FC_ARW_AXES = 16  # 3: the gyro white-noise density per body axis [rad/s/sqrt(Hz)] (the static gyro-bias sigma per
#                  axis; all 0: FC_ARW on each)
FC_HEADING_SIDESLIP_RAD = 19  # the sideslip allowance of a course taken for the heading [rad]
FC_SIZE = 20
HEADING_COURSE = 0  # the velocity's course minus FC_HEADING_OFFSET_RAD (a body tied to its travel)
HEADING_VELOCITY_MATCH = 1  # the mechanisation's velocity changes matched to the fixes' (velocity_match_fit)

# re-acquisition buffer (rq): per kind (position, velocity) a count and up to RQ_MAX fixes
RQ_MAX = 16
RQ_ITEM = 7  # t, innovation (3), measurement variances (3)
RQ_STRIDE = 1 + RQ_MAX * RQ_ITEM
RQ_SIZE = 2 * RQ_STRIDE

SIGMA_FLOOR_1E9 = 1e-9

# what a GNSS update did (update_gnss_position, update_gnss_velocity)
OUT_OK = 0
OUT_REJECTED = 1  # refused by the gate (and kept for re-acquisition)
OUT_RESET = 2  # the re-acquisition reset the state to the fixes
OUT_RESET_UNALIGNED = 3  # before the heading is known: the block reset to the fix
OUT_HEADING_INIT = 4  # ... and the velocity gave the heading
OUT_FAILED = 10  # + the kernel status of another failure


@jit
def _history_row(fs, P, n, nom, phi, hist):
    """Open smoother epoch ``count``: predicted = filtered covariance = ``P`` now, the transition
    accumulated since the previous epoch, ``u = 0``; the transition restarts at identity."""
    h_t, h_nom, h_pp, h_pf, h_phi, h_u = hist
    r = int(fs[FS_HIST_COUNT])
    nn = n * n
    t = fs[FS_T]
    h_t[r] = t if math.isfinite(t) else -math.inf
    for i in range(nn):
        h_pp[r * nn + i] = P[i]
        h_pf[r * nn + i] = P[i]
        h_phi[r * nn + i] = phi[i]
        phi[i] = 0.0
    for i in range(n):
        phi[i * n + i] = 1.0
        h_u[r * n + i] = 0.0
    for i in range(k.NOM_SIZE):
        h_nom[r * k.NOM_SIZE + i] = nom[i]
    fs[FS_HIST_COUNT] = r + 1
    fs[FS_EPOCH_OPEN] = 1.0
    fs[FS_T_EPOCH] = t


@jit
def history_close(fs, P, n, nom, hist):
    """Close the open epoch: its filtered covariance and nominal state are those of now."""
    if fs[FS_EPOCH_OPEN] != 1.0:
        return
    h_nom = hist[1]
    h_pf = hist[3]
    r = int(fs[FS_HIST_COUNT]) - 1
    nn = n * n
    for i in range(nn):
        h_pf[r * nn + i] = P[i]
    for i in range(k.NOM_SIZE):
        h_nom[r * k.NOM_SIZE + i] = nom[i]
    fs[FS_EPOCH_OPEN] = 0.0


@jit
def history_open(fcfg, fs, P, n, nom, phi, hist):
    """Open a new epoch (closing the open one); nothing without the smoother.  The caller made sure
    there is room (``FS_HIST_COUNT < FS_HIST_CAP``)."""
    if fcfg[FC_SMOOTH] != 1.0:
        return
    history_close(fs, P, n, nom, hist)
    _history_row(fs, P, n, nom, phi, hist)


@jit
def history_open_for_update(fcfg, fs, P, n, nom, phi, hist):
    """Updates at one time share an epoch; an update at a new time opens one."""
    if fcfg[FC_SMOOTH] != 1.0:
        return
    r = int(fs[FS_HIST_COUNT]) - 1
    t = fs[FS_T]
    tt = t if math.isfinite(t) else -math.inf
    if fs[FS_EPOCH_OPEN] == 1.0 and r >= 0 and hist[0][r] == tt:
        return
    history_open(fcfg, fs, P, n, nom, phi, hist)


@jit
def history_reset_begin(fcfg, fs, P, n, nom, phi, hist):
    """Before a reset (module docstring, "Resets in the smoother model"): an epoch open at this time
    with nothing applied since its predicted covariance; after an update in it, a new epoch at the
    same time (transition identity).  Nothing without the smoother."""
    if fcfg[FC_SMOOTH] != 1.0:
        return
    history_open_for_update(fcfg, fs, P, n, nom, phi, hist)
    r = int(fs[FS_HIST_COUNT]) - 1
    nn = n * n
    h_pp = hist[2]
    for i in range(nn):
        if P[i] != h_pp[r * nn + i]:
            if fs[FS_HIST_COUNT] < fs[FS_HIST_CAP]:
                history_open(fcfg, fs, P, n, nom, phi, hist)
            return


@jit
def history_reset_rows(fcfg, fs, n, hist, first, count):
    """The open epoch's transition ``T Phi`` with ``T = I - S``: rows ``first .. first + count - 1``
    (the reset block) zeroed."""
    if fcfg[FC_SMOOTH] != 1.0:
        return
    h_phi = hist[4]
    o = (int(fs[FS_HIST_COUNT]) - 1) * n * n
    for i in range(first, first + count):
        for j in range(n):
            h_phi[o + i * n + j] = 0.0


@jit
def history_reset_end(fcfg, fs, P, n, hist):
    """After a reset: the open epoch's predicted covariance is the reset one, ``T P_p T^T + S R S^T``."""
    if fcfg[FC_SMOOTH] != 1.0:
        return
    h_pp = hist[2]
    nn = n * n
    o = (int(fs[FS_HIST_COUNT]) - 1) * nn
    for i in range(nn):
        h_pp[o + i] = P[i]


@jit
def filter_initialise(fcfg, fs, nom, P, n, prm, phi, hist, t_s, lat_deg, lon_deg,
                      alt_hae_m, vn, ve, vd, roll, pitch, yaw, sigma_pos_m, sigma_vel_mps, sigma_tilt_rad,
                      sigma_yaw_rad, bg_sigma0, ba_sigma0, sg_sigma0, sa_sigma0):
    """Start at a position (degrees, ellipsoidal height) with a velocity and attitude.

    A NaN ``yaw`` leaves the heading unknown (yaw 0 with ``sigma_yaw_rad``) until
    :func:`set_heading` or a GNSS velocity above the heading speed.  Biases start at zero with
    the turn-on sigmas (floored at 1e-9), the NHC Gauss-Markov states at zero with their stationary
    sigma, the mount states at zero with ``prm[PRM_MOUNT_SIGMA0:]``, the residual IMU time offset at
    zero with ``prm[PRM_TIME_OFFSET_SIGMA]``, the odometer scale factor at zero with
    ``prm[PRM_ODOMETER_SCALE_SIGMA]``, the gyro coupling at zero with ``prm[PRM_GYRO_COUPLING_SIGMA]``;
    the smoother history restarts with its first epoch.  The layout word ``nom[NOM_LAYOUT]``
    (:func:`hybridnav.core.ins15.set_layout`) is kept.
    """
    blocks = k.layout_blocks(nom)
    for i in range(k.NOM_SIZE):
        nom[i] = 0.0
    nom[k.NOM_LAYOUT] = float(blocks)
    nom[k.NOM_ORIGIN] = lat_deg / RAD_DEG
    nom[k.NOM_ORIGIN + 1] = lon_deg / RAD_DEG
    nom[k.NOM_ORIGIN + 2] = alt_hae_m
    nom[k.NOM_VEL] = vn
    nom[k.NOM_VEL + 1] = ve
    nom[k.NOM_VEL + 2] = vd
    aligned = math.isfinite(yaw)
    _set_attitude(nom, roll, pitch, yaw if aligned else 0.0)
    nn = n * n
    for i in range(nn):
        P[i] = 0.0
        phi[i] = 0.0
    for i in range(n):
        phi[i * n + i] = 1.0
    for i in range(3):
        P[(k.POS + i) * n + k.POS + i] = sigma_pos_m * sigma_pos_m
        P[(k.VEL + i) * n + k.VEL + i] = sigma_vel_mps * sigma_vel_mps
        P[(k.BG + i) * n + k.BG + i] = max(bg_sigma0, SIGMA_FLOOR_1E9) ** 2
        P[(k.BA + i) * n + k.BA + i] = max(ba_sigma0, SIGMA_FLOOR_1E9) ** 2
        if k.has_scale_factors(n):
            P[(k.SG + i) * n + k.SG + i] = max(sg_sigma0, SIGMA_FLOOR_1E9) ** 2
            P[(k.SA + i) * n + k.SA + i] = max(sa_sigma0, SIGMA_FLOOR_1E9) ** 2
    gm = k.nhc_gm_offset(n, blocks)
    if gm >= 0:
        # the NHC Gauss-Markov states start at zero with their stationary variance
        for i in range(k.N_NHC_GM):
            P[(gm + i) * n + gm + i] = max(prm[k.PRM_NHC_GM_SIGMA + i], SIGMA_FLOOR_1E9) ** 2
    mo = k.mount_offset(n, blocks)
    if mo >= 0:
        # the mount misalignment starts at zero (the given C_vb) with its prior
        for i in range(k.N_MOUNT):
            P[(mo + i) * n + mo + i] = max(prm[k.PRM_MOUNT_SIGMA0 + i], SIGMA_FLOOR_1E9) ** 2
    to = k.time_offset_offset(n, blocks)
    if to >= 0:
        # the residual IMU time offset starts at zero with its prior sigma
        P[to * n + to] = max(prm[k.PRM_TIME_OFFSET_SIGMA], SIGMA_FLOOR_1E9) ** 2
    od = k.odometer_scale_offset(n, blocks)
    if od >= 0:
        # the odometer scale factor starts at zero (the speed as given) with its prior sigma
        P[od * n + od] = max(prm[k.PRM_ODOMETER_SCALE_SIGMA], SIGMA_FLOOR_1E9) ** 2
    zc = k.gyro_coupling_offset(n, blocks)
    if zc >= 0:
        # the gyro coupling starts at zero (the axes as given) with its prior sigma
        for i in range(k.N_GYRO_COUPLING):
            P[(zc + i) * n + zc + i] = max(prm[k.PRM_GYRO_COUPLING_SIGMA], SIGMA_FLOOR_1E9) ** 2
    P[k.ATT * n + k.ATT] = sigma_tilt_rad * sigma_tilt_rad
    P[(k.ATT + 1) * n + k.ATT + 1] = sigma_tilt_rad * sigma_tilt_rad
    P[(k.ATT + 2) * n + k.ATT + 2] = sigma_yaw_rad * sigma_yaw_rad
    fs[FS_T] = t_s
    fs[FS_INIT] = 1.0
    fs[FS_HEADING] = 1.0 if aligned else 0.0
    fs[FS_UPDATED] = 0.0
    for i in range(3):
        fs[FS_LAST_GYRO + i] = 0.0
    for i in range(KIND_COUNT):
        fs[FS_T_ACCEPT + i] = math.nan
    fs[FS_HIST_COUNT] = 0.0
    fs[FS_EPOCH_OPEN] = 0.0
    fs[FS_T_EPOCH] = math.nan
    fs[FS_COURSE_N] = 0.0
    fs[FS_COURSE_HEAD] = 0.0
    fs[FS_VM_T] = math.nan
    fs[FS_VM_N] = 0.0
    fs[FS_VM_HEAD] = 0.0
    odometer_history_clear(fs)
    history_open(fcfg, fs, P, n, nom, phi, hist)


@jit
def filter_propagate(fcfg, fs, nom, P, n, prm, phi, work, hist, t_s, gx, gy, gz, ax, ay, az):
    """Propagate to ``t_s`` with the raw gyro [rad/s] and accelerometer [m/s^2] sample there
    (:func:`hybridnav.core.ins15.propagate_rates`: trapezoidal increments with the previous sample);
    the open smoother epoch is closed first and the transition accumulated with the smoother.
    Returns the kernel status (nothing changed unless ``STATUS_OK``)."""
    history_close(fs, P, n, nom, hist)
    acc_phi = 1 if fcfg[FC_SMOOTH] == 1.0 else 0
    st = k.propagate_rates(nom, P, n, gx, gy, gz, ax, ay, az, t_s - fs[FS_T], prm, phi, acc_phi, work)
    if st == STATUS_OK:
        fs[FS_T] = t_s
        fs[FS_LAST_GYRO] = gx
        fs[FS_LAST_GYRO + 1] = gy
        fs[FS_LAST_GYRO + 2] = gz
        odometer_history_push(fcfg, fs, nom)
    return st


@jit
def reanchor_if_due(fcfg, fs, nom):
    """Move the offset origin to the current position when the offset passes ``FC_REANCHOR_M``
    (horizontally or vertically); ``P`` is kept (metres along the same local axes)."""
    pn = nom[k.NOM_POS]
    pe = nom[k.NOM_POS + 1]
    lim = fcfg[FC_REANCHOR_M]
    if math.sqrt(pn * pn + pe * pe) > lim or abs(nom[k.NOM_POS + 2]) > lim:
        lat, lon, h = k.nominal_geodetic(nom)
        nom[k.NOM_ORIGIN] = lat
        nom[k.NOM_ORIGIN + 1] = lon
        nom[k.NOM_ORIGIN + 2] = h
        for i in range(3):
            nom[k.NOM_POS + i] = 0.0
        fs[FS_REANCHORS] += 1.0


@jit
def _inject(fcfg, fs, nom, n, dx, hist):
    """Closed-loop feedback of ``dx`` (and into the open epoch's ``u``); ``dx`` back to zero."""
    k.inject_error(nom, dx, n)
    if fcfg[FC_ODOMETER_HISTORY_S] > 0.0:
        # the corrections the odometer's history adds to the speeds it stored before them
        for i in range(3):
            fs[FS_ODO_DV + i] += dx[k.VEL + i]
    if fcfg[FC_SMOOTH] == 1.0:
        h_u = hist[5]
        r = int(fs[FS_HIST_COUNT]) - 1
        for i in range(n):
            h_u[r * n + i] += dx[i]
    for i in range(n):
        dx[i] = 0.0


@jit
def filter_apply(fcfg, fs, nom, P, n, phi, scr, m, gate_chi2, hist, project):
    """The update of a filled ``(z, H, R)`` (``m`` rows) on the zero error state, gated
    (``gate_chi2 <= 0``: no gate), injected when accepted; with ``project`` 1 the correction within the
    range of the projector ``scr[5]`` only (0: the Kalman update; :func:`ekf_update_states`).
    Returns ``(status, nis)``."""
    dx, z, H, R, uwork, proj = scr
    for i in range(n):
        dx[i] = 0.0
    history_open_for_update(fcfg, fs, P, n, nom, phi, hist)
    st, nis = ekf_update_states(dx, P, n, z, H, R, m, gate_chi2, 1, uwork, proj, project)
    if st == STATUS_OK:
        _inject(fcfg, fs, nom, n, dx, hist)
    return st, nis


@jit
def reset_block(fcfg, fs, nom, P, n, phi, dx, off, z0, z1, z2, r0, r1, r2, hist):
    """Add ``(z0, z1, z2)`` to the nominal block at error-state offset ``off`` (through the
    injection) and set its covariance to ``diag(r0, r1, r2)``, cross-covariances cleared; the
    smoother epoch records it as a reset (module docstring)."""
    history_reset_begin(fcfg, fs, P, n, nom, phi, hist)
    for i in range(n):
        dx[i] = 0.0
    dx[off] = z0
    dx[off + 1] = z1
    dx[off + 2] = z2
    _inject(fcfg, fs, nom, n, dx, hist)
    for i in range(3):
        a = off + i
        for j in range(n):
            P[a * n + j] = 0.0
            P[j * n + a] = 0.0
    P[off * n + off] = r0
    P[(off + 1) * n + off + 1] = r1
    P[(off + 2) * n + off + 2] = r2
    history_reset_rows(fcfg, fs, n, hist, off, 3)
    history_reset_end(fcfg, fs, P, n, hist)


@jit
def _set_attitude(nom, roll, pitch, yaw):
    """The nominal attitude from ZYX angles [rad]; returns its quaternion."""
    q = quat_from_euler(roll, pitch, yaw)
    nom[k.NOM_Q] = q[0]
    nom[k.NOM_Q + 1] = q[1]
    nom[k.NOM_Q + 2] = q[2]
    nom[k.NOM_Q + 3] = q[3]
    return q


@jit
def set_heading(fcfg, fs, nom, P, n, phi, yaw_rad, sigma_rad, hist):
    """Set the yaw (true north, ZYX) keeping roll and pitch; its covariance row becomes ``sigma^2``
    only.  For a magnetometer heading, the IMU's AHRS yaw, or the GNSS course.  For the smoother
    a cut of every row (module docstring): the segment before is smoothed on its own."""
    history_reset_begin(fcfg, fs, P, n, nom, phi, hist)
    roll, pitch, yaw_old = euler_from_quat((nom[k.NOM_Q], nom[k.NOM_Q + 1], nom[k.NOM_Q + 2], nom[k.NOM_Q + 3]))
    _set_attitude(nom, roll, pitch, yaw_rad)
    # With C_nb = Rz(yaw) Ry(pitch) Rx(roll) the new attitude is Rz(yaw - yaw_old) C_nb_old, so the
    # nav-frame tilt error psi_n turns with it (C_true = (I - [psi x]) C_est: psi_new = Rz psi_old);
    # its covariance rows and columns (and their correlation with the body-frame biases, which
    # the static alignment and ZUPT built) turn by the same angle
    d = yaw_rad - yaw_old
    c = math.cos(d)
    s = math.sin(d)
    a0 = k.ATT
    a1 = k.ATT + 1
    for j in range(n):
        x = P[a0 * n + j]
        y = P[a1 * n + j]
        P[a0 * n + j] = c * x - s * y
        P[a1 * n + j] = s * x + c * y
    for j in range(n):
        x = P[j * n + a0]
        y = P[j * n + a1]
        P[j * n + a0] = c * x - s * y
        P[j * n + a1] = s * x + c * y
    a = k.ATT + 2
    for j in range(n):
        P[a * n + j] = 0.0
        P[j * n + a] = 0.0
    P[a * n + a] = sigma_rad * sigma_rad
    fs[FS_HEADING] = 1.0
    # the heading's initialisation is a cut: the speeds stored with the old yaw start again
    odometer_history_clear(fs)
    history_reset_rows(fcfg, fs, n, hist, 0, n)
    history_reset_end(fcfg, fs, P, n, hist)


@jit
def align_static(fcfg, fs, nom, P, n, phi, fx, fy, fz, wx, wy, wz, n_samples, n_level_samples, rate_hz, hist):
    """Static alignment (Groves 5.6.1): roll and pitch by levelling the mean specific force, the gyro
    bias from the mean rate minus the Earth rate resolved in the levelled body frame with the
    current yaw (exact when the heading is known; otherwise the horizontal Earth rate, at most
    7.3e-5 rad/s, is left in the bias uncertainty).  The tilt error becomes the accelerometer-bias
    error seen through gravity (below), the gyro-bias sigma that of the mean of ``n_samples`` of
    white noise, ``ARW sqrt(rate / n)`` (plus the unknown-heading Earth-rate term), the tilt's own that of
    a mean of ``n_level_samples`` (a weighted mean's equivalent count, ``W^2 / sum w^2``).  For the
    smoother a reset of the tilt and gyro-bias rows (module docstring) whose tilt rows follow the
    accelerometer bias's."""
    history_reset_begin(fcfg, fs, P, n, nom, phi, hist)
    fs[FS_VM_T] = math.nan  # the tilt changes: the velocity matching's open interval ends unused
    ux = fx - nom[k.NOM_BA]
    uy = fy - nom[k.NOM_BA + 1]
    uz = fz - nom[k.NOM_BA + 2]
    roll, pitch = k.level_from_accel(ux, uy, uz)
    _r, _p, yaw = euler_from_quat((nom[k.NOM_Q], nom[k.NOM_Q + 1], nom[k.NOM_Q + 2], nom[k.NOM_Q + 3]))
    q = _set_attitude(nom, roll, pitch, yaw)
    lat, _lon, _h = k.nominal_geodetic(nom)
    c = dcm_from_quat(q)
    w = earth_rate_n(lat)
    # w_ie_b = C_nb^T w_ie_n
    nom[k.NOM_BG] = wx - (c[0] * w[0] + c[3] * w[1] + c[6] * w[2])
    nom[k.NOM_BG + 1] = wy - (c[1] * w[0] + c[4] * w[1] + c[7] * w[2])
    nom[k.NOM_BG + 2] = wz - (c[2] * w[0] + c[5] * w[1] + c[8] * w[2])
    g = max(math.sqrt(ux * ux + uy * uy + uz * uz), 1.0)  # the levelled specific force [m/s^2]
    # each axis's bias is the mean of its n samples: the variance of their white noise's mean, per axis
    # when the densities differ (FC_ARW_AXES), and, before the heading, the Earth rate's horizontal part
    # that the unknown yaw puts on any axis
    earth_var = 0.0
    if fs[FS_HEADING] != 1.0:
        e = WGS84_OMEGA_IE_RADPS * math.cos(lat)
        earth_var = e * e
    per_axis = fcfg[FC_ARW_AXES] > 0.0 or fcfg[FC_ARW_AXES + 1] > 0.0 or fcfg[FC_ARW_AXES + 2] > 0.0
    # The levelled tilt error is the accelerometer-bias error seen through gravity: with
    # C_true = (I - [psi x]) C_est and dba = true - est, levelling f - ba gives
    #   psi_x = -(C_E . dba) / g,   psi_y = (C_N . dba) / g   (C_N, C_E the rows of C_nb, g the
    #   magnitude of the levelled specific force),
    # so the tilt rows become J times the bias rows (Cov(psi, x) = J Cov(ba, x), Var(psi) =
    # J P_ba J^T plus the mean of the hold's white noise, VRW^2 rate / n / g^2, its own): levelling
    # again adds no information the bias does not have.  Left uncorrelated (as before 2026-12-24)
    # the levelling told the filter the tilt anew at every static sample while ZUPT saw only the
    # sum of tilt and bias, so the bias sigma shrank to what nothing had measured: over-confident
    # after the first turn, gate-rejected fixes, a diverged run (docs/results.md, Monte Carlo NEES).
    j00 = -c[3] / g
    j01 = -c[4] / g
    j02 = -c[5] / g
    j10 = c[0] / g
    j11 = c[1] / g
    j12 = c[2] / g
    a0 = k.ATT
    a1 = k.ATT + 1
    b0 = k.BA
    for j in range(n):
        if j == a0 or j == a1:
            continue
        p0 = P[b0 * n + j]
        p1 = P[(b0 + 1) * n + j]
        p2 = P[(b0 + 2) * n + j]
        v0 = j00 * p0 + j01 * p1 + j02 * p2
        v1 = j10 * p0 + j11 * p1 + j12 * p2
        P[a0 * n + j] = v0
        P[j * n + a0] = v0
        P[a1 * n + j] = v1
        P[j * n + a1] = v1
    # J P_ba J^T from the bias block
    q00 = 0.0
    q01 = 0.0
    q11 = 0.0
    for m in range(3):
        u0 = j00 * P[(b0 + m) * n + b0] + j01 * P[(b0 + m) * n + b0 + 1] + j02 * P[(b0 + m) * n + b0 + 2]
        u1 = j10 * P[(b0 + m) * n + b0] + j11 * P[(b0 + m) * n + b0 + 1] + j12 * P[(b0 + m) * n + b0 + 2]
        jm0 = j00 if m == 0 else (j01 if m == 1 else j02)
        jm1 = j10 if m == 0 else (j11 if m == 1 else j12)
        q00 += jm0 * u0
        q01 += jm0 * u1
        q11 += jm1 * u1
    own = max(fcfg[FC_VRW] * fcfg[FC_VRW] * rate_hz / n_level_samples, SIGMA_FLOOR_1E9 * SIGMA_FLOOR_1E9) / (g * g)
    P[a0 * n + a0] = q00 + own
    P[a1 * n + a1] = q11 + own
    P[a0 * n + a1] = q01
    P[a1 * n + a0] = q01
    for i in range(3):
        b = k.BG + i
        for j in range(n):
            P[b * n + j] = 0.0
            P[j * n + b] = 0.0
        arw = fcfg[FC_ARW_AXES + i] if per_axis else fcfg[FC_ARW]
        P[b * n + b] = max(arw * arw * rate_hz / n_samples + earth_var, 1e-14)
    history_reset_rows(fcfg, fs, n, hist, k.ATT, 2)
    history_reset_rows(fcfg, fs, n, hist, k.BG, 3)
    if fcfg[FC_SMOOTH] == 1.0:
        # the reset's transition: the tilt rows are J times the bias rows (dpsi+ = J dba- + w)
        h_phi = hist[4]
        o = (int(fs[FS_HIST_COUNT]) - 1) * n * n
        for j in range(n):
            p0 = h_phi[o + b0 * n + j]
            p1 = h_phi[o + (b0 + 1) * n + j]
            p2 = h_phi[o + (b0 + 2) * n + j]
            h_phi[o + a0 * n + j] = j00 * p0 + j01 * p1 + j02 * p2
            h_phi[o + a1 * n + j] = j10 * p0 + j11 * p1 + j12 * p2
    history_reset_end(fcfg, fs, P, n, hist)


@jit
def zero_velocity_unaligned(fcfg, fs, nom, P, n, phi, dx, sigma_mps, hist):
    """Before the heading is known, a vehicle held static: the velocity block reset to zero with
    ``sigma_mps`` (cross-covariances cleared), as the unaligned GNSS fixes reset their blocks."""
    s2 = sigma_mps * sigma_mps
    fs[FS_VM_T] = math.nan  # the velocity changes: the velocity matching's open interval ends unused
    reset_block(fcfg, fs, nom, P, n, phi, dx, k.VEL, -nom[k.NOM_VEL], -nom[k.NOM_VEL + 1], -nom[k.NOM_VEL + 2], s2, s2,
                s2, hist)


@jit
def zupt_projector_unaligned(nom, n, proj, vertical_bias):
    """The gain's projector (``filter_apply``'s ``project`` 1, into ``proj``, n*n) of a ZUPT before the
    heading: the position and velocity error states, and with ``vertical_bias`` the accelerometer bias
    along gravity too (``u u^T`` on the bias block, ``u = C_nb^T e_down`` the body frame's down).

    At rest the vertical channel sees that bias alone (the vertical velocity's drift between the
    updates, whatever the yaw and the mount); the bias across gravity trades with the tilt, which no
    standstill separates (each levelling gives the tilt back to gravity and a full update walks the
    bias), and the tilt, the yaw and the gyro biases are the levelling's and the heading's to set
    (docs/results.md, "A ZUPT before the heading")."""
    for i in range(n * n):
        proj[i] = 0.0
    for i in range(k.POS, k.VEL + 3):
        proj[i * n + i] = 1.0
    if vertical_bias:
        c = dcm_from_quat((nom[k.NOM_Q], nom[k.NOM_Q + 1], nom[k.NOM_Q + 2], nom[k.NOM_Q + 3]))
        for a in range(3):
            for b in range(3):
                proj[(k.BA + a) * n + k.BA + b] = c[6 + a] * c[6 + b]


@jit
def _innovation_line(rq, base, count, c, skip_newest):
    """Weighted least-squares line ``nu = a + b tau`` through component ``c`` of the innovations of
    the first ``count - skip_newest`` held fixes of a re-acquisition list (weights the inverse
    measurement variances, ``tau`` the time from the newest fix held).  Returns
    ``(a, b, var_a, var_b, cov_ab)``; a single fix gives ``b = 0`` with an infinite ``var_b``."""
    t_new = rq[base + 1 + (count - 1) * RQ_ITEM]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    sy = 0.0
    sty = 0.0
    for i in range(count - skip_newest):
        e = base + 1 + i * RQ_ITEM
        w = 1.0 / max(rq[e + 4 + c], SIGMA_FLOOR_1E9 * SIGMA_FLOOR_1E9)
        tau = rq[e] - t_new
        s0 += w
        s1 += w * tau
        s2 += w * tau * tau
        sy += w * rq[e + 1 + c]
        sty += w * tau * rq[e + 1 + c]
    d = s0 * s2 - s1 * s1  # the normal equations' determinant
    if not d > 1e-12 * s0 * s2:
        return sy / s0, 0.0, 1.0 / s0, math.inf, 0.0
    return (s2 * sy - s1 * sty) / d, (s0 * sty - s1 * sy) / d, s2 / d, s0 / d, -s1 / d


@jit
def _has_line(rq, base, count):
    """Whether the held fixes give innovation lines of their own (module docstring,
    "Re-acquisition"): at least three, the older ones at two times or more (fixes applied at one
    filter time, as after a bridged hole in the IMU log, do not)."""
    if count < 3:
        return False
    t0 = rq[base + 1]
    for i in range(1, count - 1):
        if rq[base + 1 + i * RQ_ITEM] != t0:
            return True
    return False


@jit
def _slope_beyond_filter(P, n, rq, base, count, kind, tol_sigma):
    """Whether the held fixes' innovations have lines of their own (:func:`_has_line`) whose slope
    shows the filter's drift to be wrong beyond its own variance: for positions a slope (the
    velocity error) beyond ``tol_sigma`` combined sigmas of the slope and the filter's velocity on
    some axis (velocity fixes: never, they keep the pairwise rule)."""
    if kind != KIND_POS or not _has_line(rq, base, count):
        return False
    for c in range(3):
        _a, b, _va, var_b, _cov = _innovation_line(rq, base, count, c, 0)
        if abs(b) > tol_sigma * math.sqrt(var_b + max(P[(k.VEL + c) * n + k.VEL + c], 0.0)):
            return True
    return False


@jit
def _rejected_agree(P, n, rq, base, count, kind, tol_sigma, line):
    """Whether the ``count`` held gate-rejected fixes agree with one another (module docstring,
    "Re-acquisition").  With ``line`` (:func:`_slope_beyond_filter`: they have lines of their own
    that show the filter drifting beyond its variance), by themselves: their innovations (fix minus
    filter) lie on a line in time, as a filter drifting at a constant velocity (position fixes) or
    acceleration (velocity fixes) error makes them, whatever that error is: the older fixes within
    ``tol_sigma`` of their measurement sigma of the line through them, the newest within
    ``tol_sigma`` combined sigmas (its own and the line's extrapolation) of that line's value at its
    time (so a lone outlier, the newest included, breaks the line).  Otherwise each older fix must
    differ from the newest by less than ``tol_sigma`` combined sigmas plus, for positions, three
    velocity sigmas of the filter's drift between them."""
    last = base + 1 + (count - 1) * RQ_ITEM
    for c in range(3):
        if line:
            a, b, var_a, _var_b, _cov = _innovation_line(rq, base, count, c, 1)
            for i in range(count - 1):
                e = base + 1 + i * RQ_ITEM
                if abs(rq[e + 1 + c] - (a + b * (rq[e] - rq[last]))) > tol_sigma * math.sqrt(rq[e + 4 + c]):
                    return False
            if abs(rq[last + 1 + c] - a) > tol_sigma * math.sqrt(rq[last + 4 + c] + var_a):
                return False
        else:
            vs = math.sqrt(max(P[(k.VEL + c) * n + k.VEL + c], 0.0))
            for i in range(count - 1):
                e = base + 1 + i * RQ_ITEM
                tol = tol_sigma * math.sqrt(rq[e + 4 + c] + rq[last + 4 + c])
                if kind == KIND_POS:
                    tol += 3.0 * vs * abs(rq[last] - rq[e])
                if abs(rq[e + 1 + c] - rq[last + 1 + c]) > tol:
                    return False
    return True


@jit
def reacquire(fcfg, fs, nom, P, n, phi, dx, rq, kind, t, z0, z1, z2, r0, r1, r2, hist):
    """Keep a gate-rejected GNSS position (``kind`` KIND_POS) or velocity (KIND_VEL) fix; reset to
    it after ``FC_REACQUIRE_AFTER`` consistent ones (module docstring).  Returns True on a reset."""
    need = int(fcfg[FC_REACQUIRE_AFTER])
    base = kind * RQ_STRIDE
    cnt = int(rq[base])
    if cnt == RQ_MAX or cnt >= need:
        # keep the newest need - 1, in order
        drop = cnt - (need - 1)
        for i in range(need - 1):
            src = base + 1 + (drop + i) * RQ_ITEM
            dst = base + 1 + i * RQ_ITEM
            for c in range(RQ_ITEM):
                rq[dst + c] = rq[src + c]
        cnt = need - 1
    o = base + 1 + cnt * RQ_ITEM
    rq[o] = t
    rq[o + 1] = z0
    rq[o + 2] = z1
    rq[o + 3] = z2
    rq[o + 4] = r0
    rq[o + 5] = r1
    rq[o + 6] = r2
    cnt += 1
    rq[base] = cnt
    if cnt < need:
        return False
    last = base + 1 + (cnt - 1) * RQ_ITEM
    line = _slope_beyond_filter(P, n, rq, base, cnt, kind, fcfg[FC_REACQUIRE_TOL_SIGMA])
    if not _rejected_agree(P, n, rq, base, cnt, kind, fcfg[FC_REACQUIRE_TOL_SIGMA], line):
        # start over from the newest
        for q in range(RQ_ITEM):
            rq[base + 1 + q] = rq[last + q]
        rq[base] = 1
        return False
    off = k.POS if kind == KIND_POS else k.VEL
    if kind == KIND_POS and line:
        # the slope of the position innovations is the velocity error the fixes reveal (the filter
        # drifted at its own velocity): the velocity block is reset by it, with the fit's variance
        _a, sn, _va, vn, _c = _innovation_line(rq, base, cnt, 0, 0)
        _a, se, _va, ve, _c = _innovation_line(rq, base, cnt, 1, 0)
        _a, sd, _va, vd, _c = _innovation_line(rq, base, cnt, 2, 0)
        reset_block(fcfg, fs, nom, P, n, phi, dx, k.VEL, sn, se, sd, vn, ve, vd, hist)
    reset_block(fcfg, fs, nom, P, n, phi, dx, off, rq[last + 1], rq[last + 2], rq[last + 3], rq[last + 4],
                rq[last + 5], rq[last + 6], hist)
    if kind == KIND_POS and not line:
        # the velocity kept (no line of their own, or one within the filter's velocity variance): its
        # variance is raised to the drift rate the reset revealed
        t_acc = fs[FS_T_ACCEPT + KIND_POS]
        span = max(t - t_acc, 1.0) if math.isfinite(t_acc) else 10.0
        dn = rq[last + 1]
        de = rq[last + 2]
        dd = rq[last + 3]
        drift = math.sqrt(dn * dn + de * de + dd * dd) / span
        for i in range(3):
            a = k.VEL + i
            if P[a * n + a] < drift * drift:
                P[a * n + a] = drift * drift
        history_reset_end(fcfg, fs, P, n, hist)  # the raise is process noise of the reset's transition
    rq[base] = 0
    fs[FS_T_ACCEPT + kind] = t
    fs[FS_RESETS] += 1.0
    return True


@jit
def accepted(fs, rq, kind, t):
    """Book an accepted update of ``kind`` at ``t`` (a GNSS kind clears its re-acquisition list)."""
    fs[FS_T_ACCEPT + kind] = t
    if kind == KIND_POS or kind == KIND_VEL:
        rq[kind * RQ_STRIDE] = 0


@jit
def euler_variances(P, n, roll, pitch, c_nb):
    """Variances of the ZYX roll, pitch, yaw errors from the attitude-error covariance ``P_psi``
    (the ``ATT`` block of ``P``, ``n`` states; ``psi`` in the navigation frame, module
    :mod:`hybridnav.core.ins15`): ``J P_psi J^T`` with ``J = E^-1 C_bn``, ``E`` the Euler-rate
    matrix (body rate = ``E`` times the Euler-angle rates; Groves 2013 section 2.2.1) and
    ``c_nb`` the attitude's DCM (nine elements, row-major).  For a level vehicle ``J`` is the
    heading rotation: roll takes the along-track tilt, pitch the cross-track tilt, yaw ``psi_D``."""
    sr = math.sin(roll)
    cr = math.cos(roll)
    tp = math.tan(pitch)
    cp = math.cos(pitch)
    # E^-1 = [[1, sr tp, cr tp], [0, cr, -sr], [0, sr / cp, cr / cp]]
    e0 = (1.0, sr * tp, cr * tp)
    e1 = (0.0, cr, -sr)
    e2 = (0.0, sr / cp, cr / cp)
    a = k.ATT
    out = [0.0, 0.0, 0.0]
    for row in range(3):
        e = e0 if row == 0 else (e1 if row == 1 else e2)
        # J[row, j] = sum_b E^-1[row, b] C_bn[b, j] = sum_b E^-1[row, b] C_nb[j, b]
        j0 = e[0] * c_nb[0] + e[1] * c_nb[1] + e[2] * c_nb[2]
        j1 = e[0] * c_nb[3] + e[1] * c_nb[4] + e[2] * c_nb[5]
        j2 = e[0] * c_nb[6] + e[1] * c_nb[7] + e[2] * c_nb[8]
        jr = (j0, j1, j2)
        v = 0.0
        for i in range(3):  # J P_psi J^T, diagonal element
            for j in range(3):
                v += jr[i] * P[(a + i) * n + a + j] * jr[j]
        out[row] = v
    return out[0], out[1], out[2]


@jit
def filter_row(fs, nom, P, n, rows, r, t_s):
    """Solution row ``r`` (``ROW_*`` of :mod:`hybridnav.core.stream`): position of the IMU, NED
    velocity, ZYX attitude, the position-update flag since the previous row (then cleared), the
    position and velocity sigmas (square roots of the covariance diagonal, 0 where not positive),
    the roll, pitch and yaw sigmas (:func:`euler_variances`); no navigation-frame acceleration (NaN).
    With the residual IMU time-offset state, position and velocity are those at the GNSS clock
    (:func:`hybridnav.core.ins15.gnss_clock_offsets`) and their sigmas include the offset's
    (:func:`hybridnav.core.ins15.gnss_clock_variance`)."""
    sn, se, sd, svn, sve, svd = k.gnss_clock_offsets(nom, n)
    lat, lon, h = geodetic_from_curvilinear_offset(
        nom[k.NOM_POS] + sn, nom[k.NOM_POS + 1] + se, nom[k.NOM_POS + 2] + sd,
        nom[k.NOM_ORIGIN], nom[k.NOM_ORIGIN + 1], nom[k.NOM_ORIGIN + 2])
    o = r * ROW_SIZE
    rows[o + ROW_T] = t_s
    rows[o + ROW_LAT] = lat * RAD_DEG
    rows[o + ROW_LON] = lon * RAD_DEG
    rows[o + ROW_ALT] = h
    ro, pi, ya = euler_from_quat((nom[k.NOM_Q], nom[k.NOM_Q + 1], nom[k.NOM_Q + 2], nom[k.NOM_Q + 3]))
    rows[o + ROW_ATT] = ro
    rows[o + ROW_ATT + 1] = pi
    rows[o + ROW_ATT + 2] = ya
    rows[o + ROW_VEL] = nom[k.NOM_VEL] + svn
    rows[o + ROW_VEL + 1] = nom[k.NOM_VEL + 1] + sve
    rows[o + ROW_VEL + 2] = nom[k.NOM_VEL + 2] + svd
    for i in range(3):
        v = k.gnss_clock_variance(nom, P, n, i)
        rows[o + ROW_SIG + i] = math.sqrt(v) if v > 0.0 else 0.0
    rows[o + ROW_UPDATE] = fs[FS_UPDATED]
    fs[FS_UPDATED] = 0.0
    rows[o + ROW_ACC] = math.nan
    rows[o + ROW_ACC + 1] = math.nan
    for i in range(3):
        v = k.gnss_clock_variance(nom, P, n, 3 + i)
        rows[o + ROW_SIG_VEL + i] = math.sqrt(v) if v > 0.0 else 0.0
    q = (nom[k.NOM_Q], nom[k.NOM_Q + 1], nom[k.NOM_Q + 2], nom[k.NOM_Q + 3])
    v_roll, v_pitch, v_yaw = euler_variances(P, n, ro, pi, dcm_from_quat(q))
    rows[o + ROW_SIG_ATT] = math.sqrt(v_roll) if v_roll > 0.0 else 0.0
    rows[o + ROW_SIG_ATT + 1] = math.sqrt(v_pitch) if v_pitch > 0.0 else 0.0
    rows[o + ROW_SIG_ATT + 2] = math.sqrt(v_yaw) if v_yaw > 0.0 else 0.0


@jit
def _gnss_update(fcfg, fs, nom, P, n, phi, scr, m, gate_chi2, rq, kind, t, hist):
    """A filled GNSS position or velocity measurement once the heading is known: the gated
    update, or on a gate rejection the re-acquisition (module docstring).  Returns
    ``(OUT_*, nis)`` (NIS -1 when not computed)."""
    dx, z, H, R, uwork, proj = scr
    st, nis = filter_apply(fcfg, fs, nom, P, n, phi, scr, m, gate_chi2, hist, 0)
    if st == STATUS_OK:
        accepted(fs, rq, kind, t)
        return OUT_OK, nis
    if st == STATUS_GATE_REJECTED:
        if fcfg[FC_REACQUIRE_AFTER] > 0.0 and reacquire(fcfg, fs, nom, P, n, phi, dx, rq, kind, t, z[0], z[1], z[2],
                                                       R[0], R[4], R[8], hist):
            return OUT_RESET, nis
        return OUT_REJECTED, nis
    return OUT_FAILED + st, nis


@jit
def update_gnss_position(fcfg, fs, nom, P, n, phi, scr, gate, rq, t, lat_rad, lon_rad, alt_hae_m, sigma_n,
                         sigma_e, sigma_d, lever_x, lever_y, lever_z, hist):
    """A GNSS antenna position at the filter's time (Groves eq. 14.110): before the heading is known
    it resets the position block to the fix; then through the gate (and the re-acquisition).
    Returns ``(OUT_*, nis)``; a position update accepted sets the row's update flag."""
    dx, z, H, R, uwork, proj = scr
    m = meas.gnss_position(nom, n, lat_rad, lon_rad, alt_hae_m, sigma_n, sigma_e, sigma_d, lever_x, lever_y,
                           lever_z, z, H, R)
    if fs[FS_HEADING] != 1.0:
        reset_block(fcfg, fs, nom, P, n, phi, dx, k.POS, z[0], z[1], z[2], R[0], R[4], R[8], hist)
        fs[FS_UPDATED] = 1.0
        return OUT_RESET_UNALIGNED, -1.0
    out, nis = _gnss_update(fcfg, fs, nom, P, n, phi, scr, m, gate[m], rq, KIND_POS, t, hist)
    if out == OUT_OK or out == OUT_RESET:
        fs[FS_UPDATED] = 1.0
    return out, nis


@jit
def course_restart(fs):
    """Empty the course ring: fixes of a body at rest hold no course, only their scatter (the
    engine calls it while the stationary detector holds with ZUPT on, so that minutes of rest do
    not give the noise's course a chance at every fix; the fit starts at the move-off)."""
    fs[FS_COURSE_N] = 0.0


@jit
def _course_push(fcfg, fs, t, lat_rad, lon_rad, sigma_h):
    """Add a fix to the course ring, dropping first those older than ``FC_COURSE_WINDOW_S`` before it
    (or not before the newest: a time that went back restarts the ring)."""
    cnt = int(fs[FS_COURSE_N])
    head = int(fs[FS_COURSE_HEAD])
    if cnt > 0:
        newest = FS_COURSE + ((head - 1) % COURSE_MAX) * COURSE_ITEM
        if not t > fs[newest]:
            cnt = 0
    # the oldest held is at head - cnt; drop while it is too old
    while cnt > 0 and t - fs[FS_COURSE + ((head - cnt) % COURSE_MAX) * COURSE_ITEM] > fcfg[FC_COURSE_WINDOW_S]:
        cnt -= 1
    o = FS_COURSE + head * COURSE_ITEM
    fs[o] = t
    fs[o + 1] = lat_rad
    fs[o + 2] = lon_rad
    fs[o + 3] = sigma_h
    fs[FS_COURSE_HEAD] = (head + 1) % COURSE_MAX
    fs[FS_COURSE_N] = min(cnt + 1, COURSE_MAX)


@jit
def _det3(a, b, c, d, e, f_, g, h, i):
    """Determinant of the 3x3 matrix [[a, b, c], [d, e, f], [g, h, i]]."""
    return a * (e * i - f_ * h) - b * (d * i - f_ * g) + c * (d * h - e * g)


@jit
def _velocity_now(s0, s1, s2, s3, s4, p0, p1, p2):
    """Velocity at ``t = 0`` (the newest fix) of the weighted least-squares parabola
    ``p = c + v t + b t^2`` from the sums ``s_k = sum w t^k`` and ``p_k = sum w t^k p``, and its
    variance ``[(A' W A)^-1]_vv`` (Cramer's rule on the 3x3 normal equations); ``(nan, nan)``
    when they are singular."""
    d = _det3(s0, s1, s2, s1, s2, s3, s2, s3, s4)
    if not abs(d) > 0.0:
        return math.nan, math.nan
    v = _det3(s0, p0, s2, s1, p1, s3, s2, p2, s4) / d
    var = (s0 * s4 - s2 * s2) / d
    return v, var


@jit
def course_fit(fcfg, fs, h_m):
    """The course of the fixes in the ring: the weighted least-squares velocity of a straight line
    through the newest ``N`` of them (weights ``1 / sigma_h^2``), for the smallest ``N >= 2`` whose
    speed passes both ``FC_HEADING_SPEED_MPS`` and ``FC_HEADING_SIGMAS`` times its own sigma (the
    shortest span that shows motion: the least bent by turns and by the standstill before).

    The line's velocity is the mean over its span; a vehicle accelerating off is faster at the
    newest fix.  So the velocity returned is, from 4 fixes on, that of a parabola through the same
    fixes at the newest one (its sigma the parabola's), else the line's.
    Returns ``(course_rad, sigma_course_rad, v_north, v_east, sigma_v, n_fixes)`` (``n_fixes`` 0: no
    course yet)."""
    cnt = int(fs[FS_COURSE_N])
    head = int(fs[FS_COURSE_HEAD])
    newest = FS_COURSE + ((head - 1) % COURSE_MAX) * COURSE_ITEM
    t_new = fs[newest]
    lat_new = fs[newest + 1]
    lon_new = fs[newest + 2]
    sw = 0.0
    swt = 0.0
    swtt = 0.0
    swt3 = 0.0
    swt4 = 0.0
    swn = 0.0
    swe = 0.0
    swtn = 0.0
    swte = 0.0
    swttn = 0.0
    swtte = 0.0
    for q in range(cnt):
        o = FS_COURSE + ((head - 1 - q) % COURSE_MAX) * COURSE_ITEM
        dn, de, _dd = curvilinear_offset_from_geodetic(fs[o + 1], fs[o + 2], h_m, lat_new, lon_new, h_m)
        w = 1.0 / max(fs[o + 3] * fs[o + 3], SIGMA_FLOOR_1E9)
        tt = fs[o] - t_new
        sw += w
        swt += w * tt
        swtt += w * tt * tt
        swt3 += w * tt * tt * tt
        swt4 += w * tt * tt * tt * tt
        swn += w * dn
        swe += w * de
        swtn += w * tt * dn
        swte += w * tt * de
        swttn += w * tt * tt * dn
        swtte += w * tt * tt * de
        if q == 0:
            continue
        # v = (S_w S_wtp - S_wt S_wp) / D, var(v) = S_w / D, D = S_w S_wtt - S_wt^2 (per axis)
        d = sw * swtt - swt * swt
        if not d > 0.0:
            continue
        vn = (sw * swtn - swt * swn) / d
        ve = (sw * swte - swt * swe) / d
        sig_v = math.sqrt(sw / d)
        speed = math.sqrt(vn * vn + ve * ve)
        if speed >= fcfg[FC_HEADING_SPEED_MPS] and speed >= fcfg[FC_HEADING_SIGMAS] * sig_v:
            course = math.atan2(ve, vn)
            sig_course = math.atan2(sig_v, speed)
            if q + 1 >= 4:
                qn, var_n = _velocity_now(sw, swt, swtt, swt3, swt4, swn, swtn, swttn)
                qe, _var_e = _velocity_now(sw, swt, swtt, swt3, swt4, swe, swte, swtte)
                if math.isfinite(qn) and math.isfinite(qe) and var_n > 0.0:
                    return course, sig_course, qn, qe, math.sqrt(var_n), q + 1
            return course, sig_course, vn, ve, sig_v, q + 1
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0


@jit
def course_from_positions(fcfg, fs, nom, P, n, phi, dx, t, lat_rad, lon_rad, sigma_h, hist):
    """Before the heading is known, for a GNSS position without a velocity: the fix joins the course ring (:func:`_course_push`) and, once :func:`course_fit` finds a course above
    the fixes' noise, the heading is the course minus the mounting yaw, its sigma that of the
    course (``atan(sigma_v / speed)``) with the sideslip allowance, and the horizontal velocity is
    reset to the fitted one at the newest fix (its sigma, at least :data:`COURSE_VEL_SIGMA_MPS`).  Returns
    ``OUT_HEADING_INIT`` when the heading was set, else ``OUT_RESET_UNALIGNED`` (also when the
    heading is known: nothing done)."""
    if fs[FS_HEADING] == 1.0:
        return OUT_RESET_UNALIGNED
    _course_push(fcfg, fs, t, lat_rad, lon_rad, sigma_h)
    course, sig_course, vn, ve, sig_fit, used = course_fit(fcfg, fs, nom[k.NOM_ORIGIN + 2])
    if used == 0:
        return OUT_RESET_UNALIGNED
    sig_v = max(sig_fit, COURSE_VEL_SIGMA_MPS)
    reset_block(fcfg, fs, nom, P, n, phi, dx, k.VEL, vn - nom[k.NOM_VEL], ve - nom[k.NOM_VEL + 1], 0.0,
                sig_v * sig_v, sig_v * sig_v, P[(k.VEL + 2) * n + k.VEL + 2], hist)
    set_heading(fcfg, fs, nom, P, n, phi, course - fcfg[FC_HEADING_OFFSET_RAD],
                math.sqrt(sig_course * sig_course + fcfg[FC_HEADING_SIDESLIP_RAD] * fcfg[FC_HEADING_SIDESLIP_RAD]), hist)
    return OUT_HEADING_INIT


@jit
def _vm_push(fcfg, fs, t, mech_n, mech_e, gnss_n, gnss_e, var):
    """A GNSS velocity fix at ``t`` for the velocity matching (``mech`` the nominal horizontal velocity
    just before its reset, ``gnss`` the fix's, ``var`` its variance per axis): the nominal velocity's
    change since the previous fix joins the open interval, which is closed into the ring once it
    spans ``VM_MIN_INTERVAL_S`` (a new one opens at this fix).  Intervals that start more than
    ``FC_COURSE_WINDOW_S`` before ``t`` are dropped first (all of them when the time went back); a
    step longer than ``VM_MAX_INTERVAL_S`` since the previous fix drops the open interval (a new one
    opens here).  The caller then sets ``FS_VM_MECH``, the nominal velocity after the reset."""
    cnt = int(fs[FS_VM_N])
    head = int(fs[FS_VM_HEAD])
    if cnt > 0 and not t > fs[FS_VM + ((head - 1) % VM_MAX) * VM_ITEM + 1]:
        cnt = 0
    while cnt > 0 and t - fs[FS_VM + ((head - cnt) % VM_MAX) * VM_ITEM] > fcfg[FC_COURSE_WINDOW_S]:
        cnt -= 1
    t0 = fs[FS_VM_T]
    t_last = fs[FS_VM_T_LAST]
    open_new = True
    if math.isfinite(t0) and t > t_last and t - t_last <= VM_MAX_INTERVAL_S:
        fs[FS_VM_SUM] += mech_n - fs[FS_VM_MECH]
        fs[FS_VM_SUM + 1] += mech_e - fs[FS_VM_MECH + 1]
        fs[FS_VM_T_LAST] = t
        if t - t0 >= VM_MIN_INTERVAL_S:
            o = FS_VM + head * VM_ITEM
            fs[o] = t0
            fs[o + 1] = t
            fs[o + 2] = fs[FS_VM_SUM]
            fs[o + 3] = fs[FS_VM_SUM + 1]
            fs[o + 4] = gnss_n - fs[FS_VM_GNSS]
            fs[o + 5] = gnss_e - fs[FS_VM_GNSS + 1]
            fs[o + 6] = fs[FS_VM_VAR]
            fs[o + 7] = var
            head = (head + 1) % VM_MAX
            cnt = min(cnt + 1, VM_MAX)
        else:
            open_new = False
    fs[FS_VM_N] = cnt
    fs[FS_VM_HEAD] = head
    if open_new:
        fs[FS_VM_T] = t
        fs[FS_VM_T_LAST] = t
        fs[FS_VM_SUM] = 0.0
        fs[FS_VM_SUM + 1] = 0.0
        fs[FS_VM_GNSS] = gnss_n
        fs[FS_VM_GNSS + 1] = gnss_e
        fs[FS_VM_VAR] = var


@jit
def velocity_match_fit(fcfg, fs, t_now, vrw, var_rate_down, cov_b_nn, cov_b_ne, cov_b_ee):
    """The yaw error of the nominal attitude from the intervals in the ring (2-D Wahba / Procrustes).

    Between two GNSS velocity fixes the mechanisation's horizontal velocity change ``m_i`` (levelled
    tilt, a yaw wrong by ``dpsi``, good gyros) and the fixes' change ``g_i`` satisfy
    ``g_i = R(dpsi) m_i + e_i``, ``R`` the rotation by ``dpsi`` from north towards east.  The least
    squares ``dpsi`` is ``atan2(S_cross, S_dot)`` with ``S_dot = sum m_i . g_i`` and ``S_cross = sum
    (m_i x g_i)_down = sum m_N g_E - m_E g_N``.  Linearised, ``dpsi``'s error is the noise of
    ``S = (S_dot, S_cross)`` across it over its length: ``sum u_i . e_i / |S|`` (``u_i`` the
    ``R m_i`` turned by 90 deg; ``|S| = sqrt(S_dot^2 + S_cross^2)`` is the excitation ``S_mm =
    sum |m_i|^2`` when the fixes show all of the mechanisation's velocity changes, and less when
    some of them are its own errors, as a drifting tilt's: with the fixes at rest ``|S|`` is
    noise and so is the angle, which the sigma then says).  The fixes' white noise (variance
    ``s_j^2`` per axis) enters the two intervals that share the fix ``j`` with opposite signs, so
    its variance is ``sum_j s_j^2 |m_(j-1) - m_j|^2 / |S|^2`` (a fix that bounds one interval only:
    ``s_j^2 |m|^2``), and the accelerometer's white noise (``vrw``, independent per interval of
    length ``dt_i``) adds ``vrw^2 sum dt_i |m_i|^2 / |S|^2``.  A constant error ``b`` of the
    mechanisation's horizontal specific force (tilt and accelerometer bias; its covariance
    ``cov_b`` the filter's) adds ``b dt_i`` to each ``m_i`` and ``w^T cov_b w / |S|^2`` to the
    variance, ``w = sum m_i' dt_i`` (``m'`` turned by 90 deg): it cancels over turns and is the
    whole angle when every change points one way (speeding up along a line, where a rotation and
    an added error cannot be told apart).
    What the model leaves out (the lever arm of a hand, vibration the receiver does not see, tilt
    errors beyond the filter's covariance) shows in the residual ``sum |g_i - R m_i|^2 = S_gg + S_mm
    - 2 |S|``, whose expectation under the model is ``(2 N - 1) / (2 N) sum_i 2 (s_a^2 + s_b^2 +
    vrw^2 dt_i)`` (``s_a``, ``s_b`` the interval's fixes): a larger residual scales the variance by
    their ratio (the a-posteriori variance factor of least squares; never below 1).  The gyro bias
    about the vertical (variance ``var_rate_down``) turns the nominal yaw between the intervals'
    excitation-weighted mean time and ``t_now``: ``var_rate_down (t_now - t_mean)^2`` is added.

    Returns ``(dpsi_rad, sigma_rad, n_intervals)`` (``n_intervals`` 0: none held; ``sigma`` inf when
    there is no excitation)."""
    cnt = int(fs[FS_VM_N])
    head = int(fs[FS_VM_HEAD])
    s_dot = 0.0
    s_cross = 0.0
    s_mm = 0.0
    s_gg = 0.0
    s_tm = 0.0
    s_dtm = 0.0
    w_n = 0.0  # w = sum m_i' dt_i, m' = (-m_E, m_N)
    w_e = 0.0
    s_expected = 0.0  # sum_i 2 (s_a^2 + s_b^2 + vrw^2 dt_i): the residual's expectation for 2 N degrees of freedom
    noise = 0.0  # sum_j s_j^2 |m_(j-1) - m_j|^2 over the fixes
    pn = 0.0
    pe = 0.0
    p_end = math.nan
    p_var = 0.0
    for q in range(cnt):
        o = FS_VM + ((head - cnt + q) % VM_MAX) * VM_ITEM
        mn = fs[o + 2]
        me = fs[o + 3]
        gn = fs[o + 4]
        ge = fs[o + 5]
        mm = mn * mn + me * me
        s_dot += mn * gn + me * ge
        s_cross += mn * ge - me * gn
        s_mm += mm
        s_gg += gn * gn + ge * ge
        s_tm += mm * 0.5 * (fs[o] + fs[o + 1])
        s_dtm += mm * (fs[o + 1] - fs[o])
        w_n -= me * (fs[o + 1] - fs[o])
        w_e += mn * (fs[o + 1] - fs[o])
        s_expected += 2.0 * (fs[o + 6] + fs[o + 7] + vrw * vrw * (fs[o + 1] - fs[o]))
        if q > 0 and fs[o] == p_end:
            # the start fix is the previous interval's end fix
            noise += fs[o + 6] * ((mn - pn) * (mn - pn) + (me - pe) * (me - pe))
        else:
            if q > 0:
                noise += p_var * (pn * pn + pe * pe)
            noise += fs[o + 6] * mm
        pn = mn
        pe = me
        p_end = fs[o + 1]
        p_var = fs[o + 7]
    if cnt == 0:
        return 0.0, math.inf, 0
    noise += p_var * (pn * pn + pe * pe)
    s_abs = math.sqrt(s_dot * s_dot + s_cross * s_cross)
    if not (s_mm > 0.0 and s_abs > 0.0):
        return 0.0, math.inf, cnt
    dpsi = math.atan2(s_cross, s_dot)
    # var = (sum_j s_j^2 |m_(j-1) - m_j|^2 + vrw^2 sum dt |m|^2) / |S|^2
    var = (noise + vrw * vrw * s_dtm) / (s_abs * s_abs)
    # ... + w^T cov_b w / |S|^2
    var += (w_n * w_n * cov_b_nn + 2.0 * w_n * w_e * cov_b_ne + w_e * w_e * cov_b_ee) / (s_abs * s_abs)
    resid = max(s_gg + s_mm - 2.0 * s_abs, 0.0)
    expected = s_expected * (2.0 * cnt - 1.0) / (2.0 * cnt)
    if expected > 0.0 and resid > expected:
        var *= resid / expected
    dt_mean = t_now - s_tm / s_mm
    var += var_rate_down * dt_mean * dt_mean
    return dpsi, math.sqrt(var), cnt


@jit
def _rate_down_variance(c, P, n):
    """Variance of the gyro-bias error about the vertical, ``d^T P_bg d`` (``d`` the down axis in
    body axes: the third row of ``c``, ``C_nb`` row-major)."""
    v = 0.0
    for i in range(3):
        for j in range(3):
            v += c[6 + i] * P[(k.BG + i) * n + k.BG + j] * c[6 + j]
    return max(v, 0.0)


@jit
def _force_error_row(c, g, row, i):
    """Column index and coefficient ``i`` (0: the tilt, 1-3: the accelerometer-bias states) of row
    ``row`` (0: north, 1: east) of the specific-force error's ``J`` (:func:`_horizontal_force_covariance`)."""
    if i == 0:
        return (k.ATT + 1, -g) if row == 0 else (k.ATT, g)
    return k.BA + i - 1, c[3 * row + i - 1]


@jit
def _horizontal_force_covariance(c, P, n, g):
    """Covariance ``J P J^T`` of the nominal horizontal specific-force error at rest (level, ``|f| =
    g``): with ``C_true = (I - [psi x]) C_est`` and ``dba`` the accelerometer-bias error,
    ``e_N = -g psi_E + C_N . dba`` and ``e_E = g psi_N + C_E . dba`` (``C_N``, ``C_E`` the first rows
    of ``c``, ``C_nb`` row-major), so that a levelled tilt, correlated with the bias
    (:func:`align_static`), leaves none.  Returns ``(cov_nn, cov_ne, cov_ee)``."""
    nn = 0.0
    ne = 0.0
    ee = 0.0
    for i in range(4):
        a_n, j_n = _force_error_row(c, g, 0, i)
        a_e, j_e = _force_error_row(c, g, 1, i)
        for j in range(4):
            b_n, l_n = _force_error_row(c, g, 0, j)
            b_e, l_e = _force_error_row(c, g, 1, j)
            nn += j_n * P[a_n * n + b_n] * l_n
            ne += j_n * P[a_n * n + b_e] * l_e
            ee += j_e * P[a_e * n + b_e] * l_e
    return max(nn, 0.0), ne, max(ee, 0.0)


@jit
def velocity_match_push(fcfg, fs, nom, P, n, phi, t, mech_n, mech_e, gnss_n, gnss_e, var, hist):
    """Before the heading is known, at a GNSS velocity fix whose reset has just been applied
    (``mech`` the nominal horizontal velocity before it, ``nom`` after it, ``gnss`` the fix's, ``var``
    its variance per axis): the interval since the previous fix joins the ring (:func:`_vm_push`)
    and, once :func:`velocity_match_fit` has ``VM_MIN_INTERVALS`` and a sigma within
    ``atan(1 / FC_HEADING_SIGMAS)`` (the course rule's largest heading sigma), the heading is the
    nominal yaw plus the fitted ``dpsi``, with that sigma.  Returns ``OUT_HEADING_INIT`` when the
    heading was set, else ``OUT_RESET_UNALIGNED``."""
    _vm_push(fcfg, fs, t, mech_n, mech_e, gnss_n, gnss_e, var)
    fs[FS_VM_MECH] = nom[k.NOM_VEL]
    fs[FS_VM_MECH + 1] = nom[k.NOM_VEL + 1]
    c = dcm_from_quat((nom[k.NOM_Q], nom[k.NOM_Q + 1], nom[k.NOM_Q + 2], nom[k.NOM_Q + 3]))
    b_nn, b_ne, b_ee = _horizontal_force_covariance(c, P, n, STANDARD_GRAVITY_MPS2)
    dpsi, sigma, used = velocity_match_fit(fcfg, fs, t, fcfg[FC_VRW], _rate_down_variance(c, P, n), b_nn, b_ne,
                                           b_ee)
    if used < VM_MIN_INTERVALS or not sigma <= math.atan(1.0 / fcfg[FC_HEADING_SIGMAS]):
        return OUT_RESET_UNALIGNED
    _roll, _pitch, yaw = euler_from_quat((nom[k.NOM_Q], nom[k.NOM_Q + 1], nom[k.NOM_Q + 2], nom[k.NOM_Q + 3]))
    set_heading(fcfg, fs, nom, P, n, phi, yaw + dpsi, sigma, hist)
    return OUT_HEADING_INIT


@jit
def drop_last_row(z, H, R, m, n):
    """Remove the last row of a filled ``(z, H, R)`` of ``m`` rows (``R`` diagonal): ``m - 1`` rows."""
    mm = m - 1
    for a in range(mm):
        d = R[a * m + a]
        for b in range(m):
            R[a * m + b] = 0.0
        R[a * mm + a] = d
    for i in range(mm * mm, m * m):
        R[i] = 0.0
    for j in range(n):
        H[mm * n + j] = 0.0
    z[mm] = 0.0
    return mm


@jit
def update_gnss_velocity(fcfg, fs, nom, P, n, phi, scr, gate, rq, t, vn, ve, vd, sigma_n, sigma_e, sigma_d,
                         lever_x, lever_y, lever_z, gx, gy, gz, hist):
    """A GNSS antenna velocity (Groves eq. 14.111, raw gyro ``g*`` for the lever arm); a NaN down
    component (RMC speed and course: no vertical velocity) is not measured.  Before the heading is
    known it resets the velocity block (the down component to 0 with ``sigma_d`` when unknown),
    and, with ``FC_HEADING_ALIGNMENT`` ``HEADING_COURSE``, a speed above ``FC_HEADING_SPEED_MPS``
    gives the heading (the course minus the mounting yaw, with the course's own uncertainty plus a
    2 deg sideslip allowance), with ``HEADING_VELOCITY_MATCH`` the velocity matching
    (:func:`velocity_match_push`: the yaw of a body not tied to its travel); then through the gate
    ``gate[m]`` (and the re-acquisition).  Returns ``(OUT_*, nis)``."""
    dx, z, H, R, uwork, proj = scr
    horizontal_only = not math.isfinite(vd)
    m = meas.gnss_velocity(nom, n, vn, ve, 0.0 if horizontal_only else vd, sigma_n, sigma_e, sigma_d, lever_x,
                           lever_y, lever_z, gx, gy, gz, z, H, R)
    if fs[FS_HEADING] != 1.0:
        mech_n = nom[k.NOM_VEL]
        mech_e = nom[k.NOM_VEL + 1]
        reset_block(fcfg, fs, nom, P, n, phi, dx, k.VEL, z[0], z[1], z[2], R[0], R[4], R[8], hist)
        if fcfg[FC_HEADING_ALIGNMENT] == HEADING_VELOCITY_MATCH:
            return velocity_match_push(fcfg, fs, nom, P, n, phi, t, mech_n, mech_e, vn, ve,
                                       0.5 * (sigma_n * sigma_n + sigma_e * sigma_e), hist), -1.0
        speed = math.sqrt(vn * vn + ve * ve)
        sig_v = math.sqrt(sigma_n * sigma_n + sigma_e * sigma_e)
        if speed >= fcfg[FC_HEADING_SPEED_MPS] and speed >= fcfg[FC_HEADING_SIGMAS] * sig_v:
            a = math.atan2(sig_v, speed)
            set_heading(fcfg, fs, nom, P, n, phi, math.atan2(ve, vn) - fcfg[FC_HEADING_OFFSET_RAD],
                        math.sqrt(a * a + fcfg[FC_HEADING_SIDESLIP_RAD] * fcfg[FC_HEADING_SIDESLIP_RAD]), hist)
            return OUT_HEADING_INIT, -1.0
        return OUT_RESET_UNALIGNED, -1.0
    if horizontal_only:
        m = drop_last_row(z, H, R, m, n)
    return _gnss_update(fcfg, fs, nom, P, n, phi, scr, m, gate[m], rq, KIND_VEL, t, hist)


@jit
def update_constraint(fcfg, fs, nom, P, n, phi, scr, m, gate_chi2, rq, kind, t, hist, project):
    """A filled constraint or aiding measurement (NHC, ZUPT, ZARU, odometer, attitude) through the
    gate, with ``project`` 1 correcting within the range of the projector ``scr[5]`` only
    (:func:`filter_apply`); returns its kernel status (``STATUS_OK``: applied and booked) and NIS (-1:
    not computed)."""
    st, nis = filter_apply(fcfg, fs, nom, P, n, phi, scr, m, gate_chi2, hist, project)
    if st == STATUS_OK:
        accepted(fs, rq, kind, t)
    return st, nis


# ---------------------------------------------------------------------------
# The odometer's history: its speed at t - delay from the filter's own past
# ---------------------------------------------------------------------------
@jit
def odometer_history_clear(fs):
    """Empty the odometer's history (at the initialisation and the heading's)."""
    fs[FS_ODO_N] = 0.0
    fs[FS_ODO_HEAD] = 0.0
    for i in range(3):
        fs[FS_ODO_DV + i] = 0.0


@jit
def odometer_history_push(fcfg, fs, nom):
    """Store the nominal attitude and velocity of ``fs[FS_T]`` in the odometer's history when
    ``FC_ODOMETER_HISTORY_S`` has passed since its newest entry (every propagation step calls it; once the
    heading is known: a vehicle-frame speed needs it).

    An entry holds ``q_nb`` and ``v_n - dv_sum``, ``dv_sum`` the velocity corrections injected so far
    (``fs[FS_ODO_DV:]``, :func:`_inject`), so that ``entry + dv_sum(now)`` is the speed then with every
    correction applied since (:func:`odometer_history_speed`).  Why on the constraint grid's spacing and not
    every step: the odometer reads it only there, a 2 s delay then takes 20 entries instead of 200 (8
    doubles each: a microcontroller's RAM), and linear interpolation over 0.1 s misses the speed by
    ``0.1^2 / 8`` times its second derivative, 2.5 mm/s at 2 m/s^3 of jerk."""
    spacing = fcfg[FC_ODOMETER_HISTORY_S]
    if spacing <= 0.0 or fs[FS_HEADING] != 1.0:
        return
    t = fs[FS_T]
    count = int(fs[FS_ODO_N])
    head = int(fs[FS_ODO_HEAD])
    if count > 0:
        newest = FS_ODO + ((head - 1) % ODO_MAX) * ODO_ITEM
        if t - fs[newest] < spacing - 1e-9:
            return
    o = FS_ODO + head * ODO_ITEM
    fs[o] = t
    for i in range(4):
        fs[o + 1 + i] = nom[k.NOM_Q + i]
    for i in range(3):
        fs[o + 5 + i] = nom[k.NOM_VEL + i] - fs[FS_ODO_DV + i]
    fs[FS_ODO_HEAD] = float((head + 1) % ODO_MAX)
    if count < ODO_MAX:
        fs[FS_ODO_N] = float(count + 1)


@jit
def odometer_history_speed(fs, nom, n, c_vb, t_then_s):
    """The filter's forward vehicle-frame speed at ``t_then_s`` [m/s] (in the past) with every correction
    applied since: the nominal velocity and attitude of the history (:func:`odometer_history_push`, the
    current state as its newest point) interpolated linearly in time (the quaternion normalised), the
    velocity corrections injected after it added, resolved with that time's attitude and today's
    ``C_vb`` (:func:`hybridnav.core.measurements.mounted_c_vb`: the mount states' newest estimate).  NaN
    when the history does not reach back to ``t_then_s`` (the first seconds after the heading).

    Why not ``v_fwd - a_fwd delay``: the first-order prediction misses ``jerk delay^2 / 2`` whenever the
    acceleration changes within the delay (braking, entering a turn: metres per second at 2 s)."""
    dv0 = fs[FS_ODO_DV]
    dv1 = fs[FS_ODO_DV + 1]
    dv2 = fs[FS_ODO_DV + 2]
    # the newer point of the bracket: first the current state
    tb = fs[FS_T]
    qb0 = nom[k.NOM_Q]
    qb1 = nom[k.NOM_Q + 1]
    qb2 = nom[k.NOM_Q + 2]
    qb3 = nom[k.NOM_Q + 3]
    wb0 = nom[k.NOM_VEL] - dv0
    wb1 = nom[k.NOM_VEL + 1] - dv1
    wb2 = nom[k.NOM_VEL + 2] - dv2
    count = int(fs[FS_ODO_N])
    head = int(fs[FS_ODO_HEAD])
    for i in range(count):
        o = FS_ODO + ((head - 1 - i) % ODO_MAX) * ODO_ITEM
        ta = fs[o]
        if ta <= t_then_s:
            span = tb - ta
            a = (t_then_s - ta) / span if span > 0.0 else 0.0
            qa0 = fs[o + 1]
            qa1 = fs[o + 2]
            qa2 = fs[o + 3]
            qa3 = fs[o + 4]
            if qa0 * qb0 + qa1 * qb1 + qa2 * qb2 + qa3 * qb3 < 0.0:
                # q and -q are one attitude: interpolate along the short way
                qb0 = -qb0
                qb1 = -qb1
                qb2 = -qb2
                qb3 = -qb3
            q0 = qa0 + a * (qb0 - qa0)
            q1 = qa1 + a * (qb1 - qa1)
            q2 = qa2 + a * (qb2 - qa2)
            q3 = qa3 + a * (qb3 - qa3)
            qn = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
            # v_n(then) = (v_n - dv_sum)(then) + dv_sum(now)
            v0 = fs[o + 5] + a * (wb0 - fs[o + 5]) + dv0
            v1 = fs[o + 6] + a * (wb1 - fs[o + 6]) + dv1
            v2 = fs[o + 7] + a * (wb2 - fs[o + 7]) + dv2
            return meas.vehicle_forward_speed(meas.mounted_c_vb(nom, n, c_vb), q0 / qn, q1 / qn, q2 / qn, q3 / qn,
                                              v0, v1, v2)
        tb = ta
        qb0 = fs[o + 1]
        qb1 = fs[o + 2]
        qb2 = fs[o + 3]
        qb3 = fs[o + 4]
        wb0 = fs[o + 5]
        wb1 = fs[o + 6]
        wb2 = fs[o + 7]
    return math.nan


@jit
def odometer_rows(fs, nom, n, c_vb, t_s, speed_mps, sigma_mps, delay_s, z, H, R):
    """The odometer's ``(z, H, R)`` at ``t_s`` for a speed that describes the vehicle ``delay_s`` earlier
    (:func:`hybridnav.core.measurements.odometer_speed`; 0: the current speed, the prediction from
    :func:`odometer_history_speed` otherwise).  Returns the row count, 0 when the history does not reach
    ``t_s - delay_s`` (nothing filled: the caller counts it)."""
    if delay_s == 0.0:
        return meas.odometer_speed(nom, n, c_vb, speed_mps, sigma_mps, math.nan, z, H, R)
    v_then = odometer_history_speed(fs, nom, n, c_vb, t_s - delay_s)
    if math.isnan(v_then):
        return 0
    return meas.odometer_speed(nom, n, c_vb, speed_mps, sigma_mps, v_then, z, H, R)
