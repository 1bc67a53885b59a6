"""15-state (up to 29-state) error-state strapdown INS: mechanisation, error-state propagation, feedback.

Conventions in :mod:`hybridnav`.  The filter is closed-loop (Groves 2013
section 14.1.1): a *nominal* state is integrated by the strapdown
mechanisation and an *error state* ``dx`` with covariance ``P`` is estimated
by the Kalman filter (:mod:`hybridnav.core.ekf`); after each update the error
is injected into the nominal state (:func:`inject_error`) and reset to zero.

Error state (offsets declared once below): the 15 base states, then the optional blocks in a fixed
order, the scale factors (6), the NHC Gauss-Markov states (2), the mount misalignment (2), the
residual IMU time offset (1), the gyro coupling to the z rate (2), the odometer scale factor (1,
always the last)::

    POS  0..2   curvilinear NED offset error [m] (true - estimated)
    VEL  3..5   NED velocity error [m/s]
    ATT  6..8   attitude error psi_n [rad]:  C_nb_true = (I - [psi_n x]) C_nb_est
                (the package convention; Groves 2013 eq. 5.109 writes the same
                relation as C_est = (I + [dpsi x]) C_true)
    BG   9..11  gyro bias error [rad/s]
    BA  12..14  accelerometer bias error [m/s^2]
    SG  15..17  gyro scale-factor error [-]            (n_state 21 or more only)
    SA  18..20  accelerometer scale-factor error [-]   (n_state 21 or more only)
    GM  2       the lateral and vertical vehicle-frame velocity of the NHC point [m/s]
                (LAYOUT_NHC_GM: offset nhc_gm_offset(n, blocks), 15 or 21)
    MO  2       the residual mount misalignment, pitch about vehicle y and yaw about vehicle z [rad]
                (LAYOUT_MOUNT: offset mount_offset(n, blocks), after GM when both)
    TO  1       the residual IMU time offset [s]
                (LAYOUT_TIME_OFFSET: offset time_offset_offset(n, blocks), after GM and MO)
    ZC  2       the gyro x and y axes' coupling to the z rate, m_xz and m_yz [rad]
                (LAYOUT_GYRO_COUPLING: offset gyro_coupling_offset(n, blocks), after GM, MO and TO)
    OS  1       the odometer scale factor [-]: measured speed = (1 + s_odo) true forward speed
                (LAYOUT_ODOMETER_SCALE: offset odometer_scale_offset(n, blocks), n - 1: after every other block)

The layout: ``n`` tells the scale factors (the small blocks, GM, MO, TO, ZC and OS, together add 8
states; without the scale factors those that add 6 or more, 21 states or more, are refused by the
host (:func:`state_count`), so every filter without them has at most 20 states and one with them
at least 21: ``n >= 21``), not which small blocks a filter has (17 states are GM, MO or ZC,
16 or 18 may hold TO or OS), so the nominal state names its small blocks in a word,
``nom[NOM_LAYOUT]`` (``LAYOUT_*`` bits), which the host writes once (:func:`set_layout`) and every
kernel reads (:func:`layout_blocks`); a propagation with an ``n`` that does not match it is refused
(``STATUS_BAD_SIZE``).

The NHC Gauss-Markov states: a car's NHC point does not move exactly along its x axis; its
lateral and vertical vehicle-frame velocity (sideslip, suspension, a pitch misalignment times the
speed) are correlated over seconds, which a white NHC noise cannot describe (docs/results.md,
"The NHC's violation as Gauss-Markov states").  Each is a first-order Gauss-Markov process of
stationary sigma ``PRM_NHC_GM_SIGMA`` and correlation time ``PRM_NHC_GM_TAU``, uncoupled from
the INS states in ``F``; its nominal value (``nom[NOM_NHC_GM:]``) decays as ``exp(-dt/tau)``
and takes the feedback like the others; its covariance propagates exactly over the gathered
time ``T``: ``Phi = exp(-T/tau)``, ``Q = sigma^2 (1 - exp(-2 T/tau))`` (Groves 2013 eq. 14.72's
discrete form).  The NHC then measures ``v_v(nom) - x_GM = 0`` (:func:`hybridnav.core.measurements.non_holonomic`).

The mount misalignment states: the IMU-to-vehicle rotation ``C_vb`` the NHC and the odometer use
is the given one with the IMU turned further by the nominal angles ``mu = nom[NOM_MOUNT:]`` (pitch
about the vehicle's y axis, yaw about its z axis; roll 0): ``C_vb(mu) = exp([mu x]) C_vb``
(:func:`hybridnav.core.measurements.mounted_c_vb`; for a small given roll and pitch, ``mu`` adds to
``mounting_deg``'s pitch and yaw), and the error state ``dmu`` is the rest, ``C_vb_true = (I + [dmu
x]) C_vb(mu)``, so ``v_v_true = v_v - [v_v x] dmu``: the vertical NHC row sees the pitch times the
forward speed, the lateral row the yaw.  The roll about the vehicle's x axis moves the lateral and
vertical rows only by the small ``v_y``, ``v_z`` the NHC already keeps near 0: nearly unobservable,
it is not a state.  Random constants (``Phi = 1``) with an optional random walk ``PRM_MOUNT_RW``
(``Q = rw^2 T``); initial sigma ``PRM_MOUNT_SIGMA0``.  Automotive INS estimate the mount the same
way (auto-alignment of the IMU to the vehicle from the NHC while driving).

The residual IMU time offset ``tau`` [s]: what is still to be added to the IMU's times (after the
scenario's ``[imu] time_offset_s``) to put them on the GNSS clock, so that a sample the filter
holds at time ``t`` was taken at GNSS time ``t + tau``: the INS state at the filter's time ``t``
is the true state at ``t + tau``, and the one at a fix's time ``t_g`` is the INS state at
``t_g - tau``: position ``p - v_n tau``, velocity ``v_n - a_n tau`` to first order, with ``a_n``
the navigation-frame acceleration (``nom[NOM_ACC_N:]``, written only with the state): the steps'
``(v+ - v) / dt`` through a first-order low-pass of time constant ``PRM_TIME_OFFSET_ACC_TAU``
(0: the last step's own).  Why a low-pass: ``a_n`` is the regressor of ``tau`` in the velocity
rows, and a car's vibration (tenths of g per 100 Hz sample) in it biases the estimate towards the
applied offset (errors in the variables); on the real drive the estimate kept 0.42 of a change of
the applied offset with the step's own ``a_n``, 0.15 with 0.1 s (docs/results.md, "The IMU time
offset as a state"); the low-pass's lag (``0.1 s`` times the jerk times ``tau``) is of second
order.  The GNSS rows (:func:`hybridnav.core.measurements.gnss_position`, ``gnss_velocity``) and
the solution rows (:func:`gnss_clock_offsets`) apply the nominal ``tau`` (``nom[NOM_TIME_OFFSET]``,
which takes the feedback like the others) and the GNSS rows carry the Jacobian ``-v_n``, ``-a_n``.
A random constant, optionally a random walk (``PRM_TIME_OFFSET_RW``); ``Phi = 1``, no coupling in
``F``; its prior sigma ``PRM_TIME_OFFSET_SIGMA``.  The constraints (NHC, ZUPT, ZARU) are in the
IMU's own time and do not see it (nor does the odometer's delay: it reads the filter's own history of
its speed, :func:`hybridnav.core.ins15_filter.odometer_history_speed`).

The gyro coupling states: a MEMS triad's axes are not orthogonal nor aligned with its case (the
cross-axis sensitivity: +-1 % in the Bosch BMI160 data sheet, the `consumer` preset's figure), so each
axis also measures a share of the others' rates, ``(I + M) omega``.  On a land vehicle the one
large rate is the turn's, about the vertical: ``m_xz omega_z`` and ``m_yz omega_z`` in the x
and y gyros tilt the attitude by ``|m|`` times every turn's chord, ``2 sin(theta / 2)`` (0.8 deg
for a 90 deg turn at 1 %), which a 15- or 21-state filter cannot hold (docs/results.md, "The gyro's coupling to the
turn rate as states").  These two states are those terms in the axes the filter integrates: the
mechanisation takes ``w_x - m_xz w_z``, ``w_y - m_yz w_z`` from the bias- and scale-corrected
rates, and the error ``dm`` enters the attitude like a bias error times ``w_z``: ``d(psi)/dt +=
C_nb[:, x] w_z dm_xz + C_nb[:, y] w_z dm_yz``.  The other four terms (x and y rates into the
other axes) multiply a road vehicle's small roll and pitch rates and are left out.  Random
constants (``Phi = 1``, no process noise); prior sigma ``PRM_GYRO_COUPLING_SIGMA``; nominal
``nom[NOM_GYRO_COUPLING:]``, additive feedback.  Observable through the turns: the tilt they
leave shows as ``g`` times it in the velocity the GNSS measures.

The odometer scale factor ``s_odo`` [-]: an odometer (wheel ticks, a CAN speed, a speed from the
IMU's vibration) measures ``(1 + s_odo)`` times the forward speed, ``s_odo`` the tyre's
circumference error (1-3 %).  A random constant, optionally a random walk
(``PRM_ODOMETER_SCALE_RW``, ``Q = rw^2 T``); ``Phi = 1``, no coupling in ``F``; its prior sigma
``PRM_ODOMETER_SCALE_SIGMA``; nominal ``nom[NOM_ODOMETER_SCALE]``, additive feedback.  Only the
odometer row sees it (:func:`hybridnav.core.measurements.odometer_speed`: ``H_s = v_fwd``).

IMU sensor model per axis: ``meas = (1 + s) true + b + w``; the mechanisation
uses ``true = (meas - b) / (1 + s)`` with the nominal ``b`` and ``s``.

Nominal state (``nom`` buffer, ``NOM_SIZE`` floats, offsets ``NOM_*``):
curvilinear position offset about an origin ``(lat0, lon0, h0)`` that the host
writes into ``nom[NOM_ORIGIN:]`` and re-anchors in double precision
(:func:`hybridnav.core.frames.curvilinear_offset_from_geodetic`); NED
velocity; the quaternion ``q_nb`` (w, x, y, z); biases and scale factors; and
the previous corrected increments used by the two-sample coning and sculling
corrections; the NHC point's lateral and vertical velocity (with the NHC Gauss-Markov states); the
mount angles (with the mount states); the residual IMU time offset and the last step's
navigation-frame acceleration (with the time-offset state);
the odometer scale factor (with its state); the layout word.

Process noise parameters (``prm`` buffer, offsets ``PRM_*``), documented units:

* ``PRM_GYRO_ARW``   angle random walk, gyro white-noise density [rad/s/sqrt(Hz)]
  (= [rad/sqrt(s)]; 1 deg/sqrt(h) = pi/180/60 rad/sqrt(s));
* ``PRM_ACC_VRW``    velocity random walk, accelerometer white-noise density
  [m/s^2/sqrt(Hz)] (= [m/s/sqrt(s)]);
* ``PRM_BG_SIGMA``, ``PRM_BG_TAU``  gyro bias instability as a first-order
  Gauss-Markov process: steady-state sigma [rad/s] and correlation time [s];
  driving PSD ``2 sigma^2 / tau`` (Groves eq. 14.72); ``tau <= 0`` means a
  random walk of PSD ``sigma^2`` per second (``sigma`` then in [rad/s/sqrt(s)]);
* ``PRM_BA_SIGMA``, ``PRM_BA_TAU``  the same for the accelerometers [m/s^2], [s];
* ``PRM_SG_RW``, ``PRM_SA_RW``  scale-factor random walk [1/sqrt(s)] (0: constant);
* ``PRM_GYRO_ARW_EXTRA`` (3)  the gyro white noise's PSD beyond ``PRM_GYRO_ARW^2`` on the body's x, y
  and z axes [rad^2/s] (0, 0, 0: the same density on every axis): a vehicle's vibration is seldom alike on
  the three axes (a roof IMU's roll and pitch rates shake far more than its yaw rate); added to the
  attitude's ``Q`` as ``C diag(q) C^T`` summed over the gathered steps, as the misalignment's below;
* ``PRM_GYRO_MISALIGN``  sigma of each cross-axis (misalignment) term of the gyro triad [rad]
  (0: none), not states but a process noise on the attitude (:func:`misalignment_noise_b`),
  taken as correlated over ``PRM_GYRO_MISALIGN_CORR_S`` [s];
* ``PRM_NHC_GM_SIGMA`` (2), ``PRM_NHC_GM_TAU`` (2)  the NHC Gauss-Markov states' stationary sigma
  [m/s] and correlation time [s], lateral then vertical (read with ``LAYOUT_NHC_GM`` only);
* ``PRM_MOUNT_SIGMA0`` (2), ``PRM_MOUNT_RW`` (2)  the mount states' initial sigma [rad] and random
  walk [rad/sqrt(s)], pitch then yaw (read with ``LAYOUT_MOUNT`` only);
* ``PRM_TIME_OFFSET_SIGMA``, ``PRM_TIME_OFFSET_RW``, ``PRM_TIME_OFFSET_ACC_TAU``  the time-offset
  state's prior sigma [s], random walk [s/sqrt(s)] (0: a constant) and the time constant of its
  acceleration's low-pass [s] (read with ``LAYOUT_TIME_OFFSET`` only);
* ``PRM_ODOMETER_SCALE_SIGMA``, ``PRM_ODOMETER_SCALE_RW``  the odometer scale-factor state's prior
  sigma [-] and random walk [1/sqrt(s)] (0: a constant; read with ``LAYOUT_ODOMETER_SCALE`` only);
* ``PRM_GYRO_COUPLING_SIGMA``  the gyro coupling states' prior sigma [rad] (read with
  ``LAYOUT_GYRO_COUPLING`` only).

The nominal bias is held between updates while its error decays as
``-db/tau``: the usual closed-loop treatment, right for the in-run part of the
bias.  Its variance is not let decay below where it is, though, while it is
above the in-run stationary ``sigma^2``: the process noise of a bias is
``2 max(sigma^2, P_bb) / tau`` (:func:`_bias_q`), the Gauss-Markov's own below
``sigma^2``, and above it exactly what holds ``P_bb``.  The in-run part's
variance cannot exceed ``sigma^2``, so the excess is the turn-on bias's, a
constant that stays as uncertain as it is until something measures it (with
the Gauss-Markov's decay alone a consumer IMU's 13 mg turn-on sigma fell to
5 mg in 100 s at rest, unobserved, and a 4-sigma turn-on bias hidden as tilt by
the levelling then diverged the run after the first turn: docs/results.md,
"Heading alignment").  The cross-covariances still decay as ``1 - dt/tau``.
A turn-on bias (a constant) is better served by a long ``tau``: with
scale-factor states a short ``tau`` decorrelates bias and scale-factor errors
over time and makes the filter believe it separates quantities it cannot
(e.g. the vertical accelerometer bias and scale factor on a level drive).

Buffers are flat and row-major: ``P[i*n + j]``; ``work`` holds at least
``work_size(n)`` floats; nothing is allocated per step.  Kernels return an int
status (``STATUS_*``) and leave ``nom`` and ``P`` untouched unless it is
``STATUS_OK``.  Portable (``math`` and ``hybridnav.core.*`` only), numba-compatible.

References: Groves (2013) "Principles of GNSS, Inertial, and Multisensor
Integrated Navigation Systems", 2nd ed., sections 5.4-5.5 (local-navigation
frame mechanisation, eqs. 5.46-5.56), 5.6.1 (levelling, eq. 5.101), 14.2.4
(error-state model, eqs. 14.63-14.64 adapted to the sign convention above);
Savage (1998) "Strapdown inertial navigation integration algorithm design",
J. Guidance, Control, and Dynamics 21(1) pp. 19-28 and 21(2) pp. 208-221
(two-sample coning ``(1/12) dtheta_prev x dtheta`` and sculling
``(1/12)(dtheta_prev x dv + dv_prev x dtheta)`` with the rotation
compensation ``(1/2) dtheta x dv``); Titterton and Weston (2004) section 11.2.
"""

import math

from hybridnav.core._jit import jit
from hybridnav.core.constants import (  # noqa: F401 (the layout's sizes and state_count, read as ins15's)
    N_GYRO_COUPLING,
    N_MOUNT,
    N_NHC_GM,
    N_ODOMETER_SCALE,
    N_STATE_BASE,
    N_STATE_MAX,
    N_STATE_SF,
    N_TIME_OFFSET,
    state_count,
)
from hybridnav.core.earth import earth_rate_n, normal_gravity, radii_of_curvature, transport_rate_n
from hybridnav.core.frames import curvilinear_offset_rate, geodetic_from_curvilinear_offset
from hybridnav.core.linalg import all_finite
from hybridnav.core.rotation import dcm_from_quat, quat_multiply, quat_normalize
from hybridnav.core.status import (
    STATUS_BAD_DT,
    STATUS_BAD_SIZE,
    STATUS_NONFINITE_INPUT,
    STATUS_NONFINITE_RESULT,
    STATUS_OK,
)

# ---------------------------------------------------------------------------
# Error-state layout (declared once; nothing else uses bare indices)
# ---------------------------------------------------------------------------
POS = 0
VEL = 3
ATT = 6
BG = 9
BA = 12
SG = 15
SA = 18
# the state counts of the blocks and state_count: in core/constants.py, so that reading a scenario (which
# checks the blocks it asks for) loads no kernel
N_STATE_GM = N_STATE_BASE + N_NHC_GM  # 17
N_STATE_SF_GM = N_STATE_SF + N_NHC_GM  # 23

# The small blocks present (the bits of the layout word nom[NOM_LAYOUT]): the block order is fixed
# (base, scale factors, NHC Gauss-Markov, mount, time offset, gyro coupling, odometer scale), and n tells the
# scale factors (small blocks of 6 states or more without the scale factors are refused), but not which
# small blocks a filter has
LAYOUT_NHC_GM = 1
LAYOUT_MOUNT = 2
LAYOUT_TIME_OFFSET = 4
LAYOUT_ODOMETER_SCALE = 8
LAYOUT_GYRO_COUPLING = 16


@jit
def has_scale_factors(n):
    """Whether an ``n``-state filter has the scale-factor states ``SG``, ``SA`` (21 states or more: the
    small blocks add at most ``N_NHC_GM + N_MOUNT + N_TIME_OFFSET + N_ODOMETER_SCALE`` = 6 states, and
    all four without the scale factors is refused (:func:`state_count`), so without the scale factors
    ``n`` is at most 20)."""
    return n >= N_STATE_SF


@jit
def layout_blocks(nom):
    """The small blocks of the filter whose nominal state is ``nom`` (``LAYOUT_*`` bits of ``nom[NOM_LAYOUT]``)."""
    return int(nom[NOM_LAYOUT])


#: The small blocks in their fixed order in the state vector, and their sizes
_BLOCK_ORDER = (LAYOUT_NHC_GM, LAYOUT_MOUNT, LAYOUT_TIME_OFFSET, LAYOUT_GYRO_COUPLING, LAYOUT_ODOMETER_SCALE)
_BLOCK_SIZES = (N_NHC_GM, N_MOUNT, N_TIME_OFFSET, N_GYRO_COUPLING, N_ODOMETER_SCALE)


@jit
def _blocks_start(n, blocks, before):
    """The base states (and the scale factors of ``n``) plus the small blocks of ``blocks`` among the first
    ``before`` of :data:`_BLOCK_ORDER`: the offset of the next one, or with all five the state count."""
    o = N_STATE_SF if has_scale_factors(n) else N_STATE_BASE
    for i in range(before):
        if blocks & _BLOCK_ORDER[i]:
            o += _BLOCK_SIZES[i]
    return o


@jit
def layout_state_count(n, blocks):
    """The state count the blocks ``blocks`` and the scale factors of ``n`` make (``n`` is valid when equal)."""
    return _blocks_start(n, blocks, 5)


@jit
def nhc_gm_offset(n, blocks):
    """Offset of the NHC Gauss-Markov states (lateral, vertical) of an ``n``-state filter with ``blocks``; -1
    without them."""
    if not blocks & LAYOUT_NHC_GM:
        return -1
    return _blocks_start(n, blocks, 0)


@jit
def mount_offset(n, blocks):
    """Offset of the mount misalignment states (pitch, yaw) of an ``n``-state filter with ``blocks`` (after the
    NHC Gauss-Markov states); -1 without them."""
    if not blocks & LAYOUT_MOUNT:
        return -1
    return _blocks_start(n, blocks, 1)


@jit
def time_offset_offset(n, blocks):
    """Offset of the residual IMU time-offset state of an ``n``-state filter with ``blocks`` (after the
    NHC Gauss-Markov and mount states); -1 without it."""
    if not blocks & LAYOUT_TIME_OFFSET:
        return -1
    return _blocks_start(n, blocks, 2)


@jit
def gyro_coupling_offset(n, blocks):
    """Offset of the gyro coupling states (x from z, y from z) of an ``n``-state filter with ``blocks``
    (after the NHC Gauss-Markov, mount and time-offset states, before the odometer scale factor); -1
    without them."""
    if not blocks & LAYOUT_GYRO_COUPLING:
        return -1
    return _blocks_start(n, blocks, 3)


@jit
def odometer_scale_offset(n, blocks):
    """Offset of the odometer scale-factor state of an ``n``-state filter with ``blocks`` (the last
    state, ``n - 1``); -1 without it."""
    if not blocks & LAYOUT_ODOMETER_SCALE:
        return -1
    return n - N_ODOMETER_SCALE


@jit
def keeps_acceleration(blocks):
    """Whether the propagation keeps the low-passed navigation-frame acceleration ``nom[NOM_ACC_N:]``
    (with the time-offset state, its one user)."""
    return (blocks & LAYOUT_TIME_OFFSET) != 0


def set_layout(nom, nhc_gm, mount, time_offset=False, odometer_scale=False, gyro_coupling=False):
    """Write the layout word of a nominal state (host side, once, before :func:`hybridnav.core.ins15_filter.
    filter_initialise`, which keeps it)."""
    nom[NOM_LAYOUT] = float((LAYOUT_NHC_GM if nhc_gm else 0) + (LAYOUT_MOUNT if mount else 0)
                            + (LAYOUT_TIME_OFFSET if time_offset else 0)
                            + (LAYOUT_GYRO_COUPLING if gyro_coupling else 0)
                            + (LAYOUT_ODOMETER_SCALE if odometer_scale else 0))

# ---------------------------------------------------------------------------
# Nominal-state layout
# ---------------------------------------------------------------------------
NOM_POS = 0  # curvilinear offset north, east, down [m]
NOM_VEL = 3  # NED velocity [m/s]
NOM_Q = 6  # q_nb (w, x, y, z)
NOM_BG = 10  # gyro bias [rad/s]
NOM_BA = 13  # accelerometer bias [m/s^2]
NOM_SG = 16  # gyro scale-factor error [-]
NOM_SA = 19  # accelerometer scale-factor error [-]
NOM_ORIGIN = 22  # lat0 [rad], lon0 [rad], h0 [m] of the offset (written by the host)
NOM_PREV_DTHETA = 25  # previous corrected angle increment [rad]
NOM_PREV_DV = 28  # previous corrected velocity increment [m/s]
NOM_HAVE_PREV = 31  # 1.0 when the previous increments are valid
NOM_PREV_RATE = 32  # previous raw gyro (3) and accelerometer (3) sample of the "rates" entry
NOM_HAVE_PREV_RATE = 38
NOM_COV_T = 39  # time the covariance has not been propagated over yet [s] (propagate_increments)
NOM_CF_ACC = 40  # CF_SIZE: the F dt coefficients (and the misalignment's Q dt) summed over that time
NOM_NHC_GM = 97  # 2: the NHC point's lateral and vertical vehicle-frame velocity [m/s] (LAYOUT_NHC_GM)
NOM_MOUNT = 99  # 2: the mount correction's pitch (about vehicle y) and yaw (about vehicle z) [rad] (LAYOUT_MOUNT)
NOM_LAYOUT = 101  # the LAYOUT_* bits of the small blocks (set_layout; 0: none)
NOM_TIME_OFFSET = 102  # the residual IMU time offset [s] (LAYOUT_TIME_OFFSET)
NOM_ACC_N = 103  # 3: the navigation-frame acceleration (v+ - v) / dt, low-passed [m/s^2] (keeps_acceleration)
NOM_ODOMETER_SCALE = 106  # the odometer scale factor [-] (LAYOUT_ODOMETER_SCALE)
NOM_GYRO_COUPLING = 107  # 2: the gyro x and y axes' coupling to the z rate, m_xz, m_yz [rad] (LAYOUT_GYRO_COUPLING)
NOM_SIZE = 109

# ---------------------------------------------------------------------------
# Process-noise parameters
# ---------------------------------------------------------------------------
PRM_GYRO_ARW = 0
PRM_ACC_VRW = 1
PRM_BG_SIGMA = 2
PRM_BG_TAU = 3
PRM_BA_SIGMA = 4
PRM_BA_TAU = 5
PRM_SG_RW = 6
PRM_SA_RW = 7
PRM_COV_INTERVAL = 8  # propagate the covariance at the step nearest this much gathered time [s] (0: every step)
PRM_GYRO_MISALIGN = 9  # gyro cross-axis term sigma [rad] (misalignment_noise_b)
PRM_GYRO_MISALIGN_CORR_S = 10  # the span the misalignment's error is taken as correlated over [s]
PRM_NHC_GM_SIGMA = 11  # 2: stationary sigma of the NHC Gauss-Markov states, lateral, vertical [m/s]
PRM_NHC_GM_TAU = 13  # 2: their correlation times [s]
PRM_MOUNT_SIGMA0 = 15  # 2: the mount states' initial sigma, pitch, yaw [rad] (read with LAYOUT_MOUNT only)
PRM_MOUNT_RW = 17  # 2: their random walk [rad/sqrt(s)] (0: constants)
PRM_TIME_OFFSET_SIGMA = 19  # the time-offset state's prior sigma [s] (read with LAYOUT_TIME_OFFSET only)
PRM_TIME_OFFSET_RW = 20  # its random walk [s/sqrt(s)] (0: a constant)
PRM_TIME_OFFSET_ACC_TAU = 21  # the time constant of the low-pass of nom[NOM_ACC_N:], which it carries [s] (0: none)
PRM_ODOMETER_SCALE_SIGMA = 22  # the odometer scale-factor state's prior sigma [-] (read with LAYOUT_ODOMETER_SCALE)
PRM_ODOMETER_SCALE_RW = 23  # its random walk [1/sqrt(s)] (0: a constant)
PRM_GYRO_COUPLING_SIGMA = 24  # the gyro coupling states' prior sigma [rad] (read with LAYOUT_GYRO_COUPLING only)
PRM_GYRO_ARW_EXTRA = 25  # 3: the gyro white noise's PSD beyond PRM_GYRO_ARW^2 per body axis x, y, z [rad^2/s] (0: isotropic)
PRM_SIZE = 28

# Status codes: the one table of hybridnav.core.status


@jit
def work_size(n_state):
    """Floats of ``work`` needed by :func:`propagate_increments` for ``n_state`` states."""
    return 3 * n_state * n_state + 16


# work layout: W_F (n*n; CF_SIZE used) the coefficients of F dt, W_A (n*n) P Phi^T, W_B (n*n) the new P,
# then 16 floats: the new nominal state


@jit
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@jit
def quat_from_rotation_vector(rx, ry, rz):
    """Unit quaternion of the rotation vector ``r`` [rad] (Groves eq. 2.41).

    ``(cos(|r|/2), sin(|r|/2) r/|r|)``; below 1e-4 rad the Taylor series
    ``(1 - |r|^2/8, (1/2 - |r|^2/48) r)`` avoids dividing by a vanishing norm
    (truncation below 1e-18).
    """
    a2 = rx * rx + ry * ry + rz * rz
    if a2 < 1e-8:
        w = 1.0 - a2 / 8.0
        s = 0.5 - a2 / 48.0
    else:
        a = math.sqrt(a2)
        w = math.cos(0.5 * a)
        s = math.sin(0.5 * a) / a
    return w, s * rx, s * ry, s * rz


@jit
def level_from_accel(acc_x_mps2, acc_y_mps2, acc_z_mps2):
    """Roll and pitch [rad] from the mean specific force of a static IMU (Groves eq. 5.101).

    ``roll = atan2(-f_y, -f_z)``, ``pitch = atan(f_x / sqrt(f_y^2 + f_z^2))``.
    An accelerometer bias ``b`` tilts the result by about ``b / g`` [rad].

    Returns
    -------
    (roll_rad, pitch_rad)
    """
    roll = math.atan2(-acc_y_mps2, -acc_z_mps2)
    pitch = math.atan2(acc_x_mps2, math.sqrt(acc_y_mps2 * acc_y_mps2 + acc_z_mps2 * acc_z_mps2))
    return roll, pitch


@jit
def nominal_geodetic(nom):
    """Geodetic ``(lat_rad, lon_rad, alt_hae_m)`` of the nominal position offset."""
    return geodetic_from_curvilinear_offset(
        nom[NOM_POS], nom[NOM_POS + 1], nom[NOM_POS + 2],
        nom[NOM_ORIGIN], nom[NOM_ORIGIN + 1], nom[NOM_ORIGIN + 2],
    )


@jit
def _gravity_gradient_down(lat_rad, alt_hae_m):
    """``d g / d(down)`` [1/s^2] of the normal-gravity model, by a 1 m central difference.

    :func:`hybridnav.core.earth.normal_gravity` is quadratic in height with a
    tiny quadratic term, so the difference is its exact derivative to ~1e-13.
    """
    return 0.5 * (normal_gravity(lat_rad, alt_hae_m - 1.0) - normal_gravity(lat_rad, alt_hae_m + 1.0))


@jit
def misalignment_noise_b(sigma_rad, corr_s, omega_x_radps, omega_y_radps, omega_z_radps):
    """Per-axis PSD [rad^2/s] of the attitude error the gyro's unmodelled cross-axis terms make (body axes).

    The triad measures ``(I + M) omega`` (:mod:`hybridnav.sim.imu_errors`; Groves 2013
    eq. 4.16) with ``M`` off-diagonal, each term a constant of sigma ``sigma_rad``, and the
    mechanisation takes it for ``omega``: axis ``i`` turns by ``sum_j!=i m_ij omega_j`` too
    much, of variance ``sigma^2 sum_j!=i omega_j^2``.  A constant error integrates to a ramp
    (a turn of ``theta`` about one axis tilts the other two by ``m theta``, variance
    ``sigma^2 theta^2``); a white noise grows linearly instead, so it is given the PSD

        ``q_i = sigma^2 corr_s sum_j!=i omega_j^2``

    that equals the ramp's variance after a constant-rate turn lasting ``corr_s`` (more for a
    shorter turn by ``corr_s / t``, less for a longer one).  Why ``corr_s`` is about one
    manoeuvre (a corner) and the ramp is not carried on: the error of a constant misalignment
    does not grow without bound on a road, turning back undoes it (in the navigation frame the
    tilt of a turn of ``theta`` is ``m`` times its chord ``2 sin(theta / 2)``: the tilts of a
    90 deg turn and of the turn back cancel), and between corners the GNSS updates observe the
    tilt it left (``g psi`` in the velocity within seconds).  What this does not do: learn ``M``
    (no state), or know that a turn back undoes the error (pessimistic there).  ``omega`` is
    the corrected rate: the Earth's (7e-5 rad/s) and the vibration's share are small (a
    zero-mean vibration leaves no ramp, so its share is pessimistic).

    Returns
    -------
    (q_x, q_y, q_z)
    """
    k_psd = sigma_rad * sigma_rad * corr_s
    xx = omega_x_radps * omega_x_radps
    yy = omega_y_radps * omega_y_radps
    zz = omega_z_radps * omega_z_radps
    return k_psd * (yy + zz), k_psd * (xx + zz), k_psd * (xx + yy)


@jit
def _rotated_diagonal(c, q_x, q_y, q_z, out, o):
    """The upper triangle (xx xy xz yy yz zz) of ``C diag(q) C^T`` into ``out[o:o+6]`` (``c`` row-major)."""
    out[o] = c[0] * c[0] * q_x + c[1] * c[1] * q_y + c[2] * c[2] * q_z
    out[o + 1] = c[0] * c[3] * q_x + c[1] * c[4] * q_y + c[2] * c[5] * q_z
    out[o + 2] = c[0] * c[6] * q_x + c[1] * c[7] * q_y + c[2] * c[8] * q_z
    out[o + 3] = c[3] * c[3] * q_x + c[4] * c[4] * q_y + c[5] * c[5] * q_z
    out[o + 4] = c[3] * c[6] * q_x + c[4] * c[7] * q_y + c[5] * c[8] * q_z
    out[o + 5] = c[6] * c[6] * q_x + c[7] * c[7] * q_y + c[8] * c[8] * q_z


@jit
def _has_attitude_block_q(prm):
    """Whether the attitude's ``Q`` has a full 3x3 block (``CF_QG``): the gyro misalignment's noise, or a
    white noise that differs between the body axes."""
    return (prm[PRM_GYRO_MISALIGN] > 0.0 or prm[PRM_GYRO_ARW_EXTRA] > 0.0 or prm[PRM_GYRO_ARW_EXTRA + 1] > 0.0
            or prm[PRM_GYRO_ARW_EXTRA + 2] > 0.0)


@jit
def _add_upper_block(b, w_b, n, s0, q, q0):
    """Add the symmetric 3x3 block of upper triangle ``q[q0:q0+6]`` to ``b`` at rows/columns ``s0..s0+2``."""
    m = 0
    for i in range(3):
        for j in range(i, 3):
            b[w_b + (s0 + i) * n + s0 + j] += q[q0 + m]
            if j != i:
                b[w_b + (s0 + j) * n + s0 + i] += q[q0 + m]
            m += 1


# Coefficients of F dt in the first region of ``work`` (offsets from its start), written by
# propagate_increments and read by _phi_apply
CF_KN = 0  # d(dp_N)/d(dv_N) dt (offset-rate factor)
CF_KE = 1  # d(dp_E)/d(dv_E) dt
CF_KD = 2  # d(dp_D)/d(dv_D) dt (= dt)
CF_GG = 3  # d(dv_D)/d(dp_D) dt (gravity gradient)
CF_COR = 4  # (2 w_ie + w_en) dt, 3: d(dv)/d(dv) = -[. x]
CF_F = 7  # f_n dt, 3: d(dv)/d(psi) = [. x]
CF_C = 10  # C_nb dt, 9 (row-major): d(dv)/d(dba) = -C, d(psi)/d(dbg) = +C
CF_WIN = 19  # w_in dt, 3: d(psi)/d(psi) = -[. x]
CF_TE = 22  # d(psi_N)/d(dv_E) dt = dt / (R_E + h)
CF_TN = 23  # d(psi_E)/d(dv_N) dt = -dt / (R_N + h)
CF_TD = 24  # d(psi_D)/d(dv_E) dt = -tan(lat) dt / (R_E + h)
CF_PHI_BG = 25  # dt / tau of the gyro biases: their Phi is 1 - this (a random walk: 0)
CF_PHI_BA = 26  # the same for the accelerometer biases
CF_QG = 27  # the gyro misalignment's attitude noise Q dt in n, 6: the upper triangle xx xy xz yy yz zz
CF_CZ = 33  # C_nb columns x and y times omega_z dt, 6 (row-major, 3 x 2): d(psi)/d(dm) = +(.)  (LAYOUT_GYRO_COUPLING)
CF_CF = 39  # C_nb diag(f_b) dt, 9: d(dv)/d(dsa) = -(.)  (n_state 21 or more)
CF_CG = 48  # C_nb diag(omega_b) dt, 9: d(psi)/d(dsg) = +(.)  (n_state 21 or more)
CF_SIZE = 57  # the coefficients summed over the gathered steps (nom[NOM_CF_ACC:])
CF_PHI_GM = CF_SIZE  # 2: exp(-T / tau) of the NHC Gauss-Markov states over the gathered time T (not summed:
# _covariance_step writes them from T)


@jit
def _phi_apply(cf, c0, n, gm, mo, to, od, zc, src, s0, s_vec, s_el, dst, d0, d_vec, d_el, upper):
    """``y = Phi x`` for ``n`` vectors, with ``Phi = I + F dt`` written out block by block.

    The error-state ``F`` (:func:`propagate_increments`, Groves 2013 eqs. 14.63-14.64 in the
    package sign convention) has a fixed structure: ``F dt`` is read from the coefficients
    ``cf[c0 + CF_*]`` and only its non-zero 3x3 blocks (diagonal, skew-symmetric, full or
    single entries) are multiplied, with every vector component in a local.

    Vector ``v`` (``0 <= v < n``) is ``x[k] = src[s0 + v*s_vec + k*s_el]`` and its image goes
    to ``dst[d0 + v*d_vec + k*d_el]``; each vector is read entirely before it is written, so
    ``dst`` may be ``src`` (in place).  With ``upper`` 1 only the blocks of components
    ``k >= 3 * (v // 3)`` are written (the upper triangle and the diagonal block, for a
    symmetric result whose lower triangle the caller copies).  ``gm``, ``mo``, ``to``, ``od`` and ``zc`` are
    the offsets of the NHC Gauss-Markov, mount, time-offset, odometer scale-factor and gyro coupling states
    (-1: none; :func:`nhc_gm_offset`, :func:`mount_offset`, :func:`time_offset_offset`,
    :func:`odometer_scale_offset`, :func:`gyro_coupling_offset`).
    """
    kn = cf[c0 + CF_KN]
    ke = cf[c0 + CF_KE]
    kd = cf[c0 + CF_KD]
    gg = cf[c0 + CF_GG]
    ox = cf[c0 + CF_COR]
    oy = cf[c0 + CF_COR + 1]
    oz = cf[c0 + CF_COR + 2]
    fx = cf[c0 + CF_F]
    fy = cf[c0 + CF_F + 1]
    fz = cf[c0 + CF_F + 2]
    c00 = cf[c0 + CF_C]
    c01 = cf[c0 + CF_C + 1]
    c02 = cf[c0 + CF_C + 2]
    c10 = cf[c0 + CF_C + 3]
    c11 = cf[c0 + CF_C + 4]
    c12 = cf[c0 + CF_C + 5]
    c20 = cf[c0 + CF_C + 6]
    c21 = cf[c0 + CF_C + 7]
    c22 = cf[c0 + CF_C + 8]
    wx = cf[c0 + CF_WIN]
    wy = cf[c0 + CF_WIN + 1]
    wz = cf[c0 + CF_WIN + 2]
    te = cf[c0 + CF_TE]
    tn = cf[c0 + CF_TN]
    td = cf[c0 + CF_TD]
    pg = 1.0 - cf[c0 + CF_PHI_BG]
    pa = 1.0 - cf[c0 + CF_PHI_BA]
    sf = has_scale_factors(n)
    # the NHC Gauss-Markov states: Phi = exp(-T/tau), no coupling to the INS states
    pml = 0.0
    pmv = 0.0
    xml = xmv = 0.0
    xmp = xmy = 0.0
    if gm >= 0:
        pml = cf[c0 + CF_PHI_GM]
        pmv = cf[c0 + CF_PHI_GM + 1]
    # the residual IMU time offset and the odometer scale factor: Phi = 1, no coupling
    xto = 0.0
    xod = 0.0
    # the gyro coupling states: Phi = 1, into the attitude by C_nb's x and y columns times omega_z dt
    z00 = z01 = z10 = z11 = z20 = z21 = 0.0
    xzx = xzy = 0.0
    if zc >= 0:
        z00 = cf[c0 + CF_CZ]
        z01 = cf[c0 + CF_CZ + 1]
        z10 = cf[c0 + CF_CZ + 2]
        z11 = cf[c0 + CF_CZ + 3]
        z20 = cf[c0 + CF_CZ + 4]
        z21 = cf[c0 + CF_CZ + 5]
    # scale-factor coefficients and components: zero (and unused) with 15 states
    a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
    g00 = g01 = g02 = g10 = g11 = g12 = g20 = g21 = g22 = 0.0
    x15 = x16 = x17 = x18 = x19 = x20 = 0.0
    if sf:
        a00 = cf[c0 + CF_CF]
        a01 = cf[c0 + CF_CF + 1]
        a02 = cf[c0 + CF_CF + 2]
        a10 = cf[c0 + CF_CF + 3]
        a11 = cf[c0 + CF_CF + 4]
        a12 = cf[c0 + CF_CF + 5]
        a20 = cf[c0 + CF_CF + 6]
        a21 = cf[c0 + CF_CF + 7]
        a22 = cf[c0 + CF_CF + 8]
        g00 = cf[c0 + CF_CG]
        g01 = cf[c0 + CF_CG + 1]
        g02 = cf[c0 + CF_CG + 2]
        g10 = cf[c0 + CF_CG + 3]
        g11 = cf[c0 + CF_CG + 4]
        g12 = cf[c0 + CF_CG + 5]
        g20 = cf[c0 + CF_CG + 6]
        g21 = cf[c0 + CF_CG + 7]
        g22 = cf[c0 + CF_CG + 8]
    for v in range(n):
        s = s0 + v * s_vec
        x0 = src[s]
        x1 = src[s + s_el]
        x2 = src[s + 2 * s_el]
        x3 = src[s + 3 * s_el]
        x4 = src[s + 4 * s_el]
        x5 = src[s + 5 * s_el]
        x6 = src[s + 6 * s_el]
        x7 = src[s + 7 * s_el]
        x8 = src[s + 8 * s_el]
        x9 = src[s + 9 * s_el]
        x10 = src[s + 10 * s_el]
        x11 = src[s + 11 * s_el]
        x12 = src[s + 12 * s_el]
        x13 = src[s + 13 * s_el]
        x14 = src[s + 14 * s_el]
        if sf:
            x15 = src[s + 15 * s_el]
            x16 = src[s + 16 * s_el]
            x17 = src[s + 17 * s_el]
            x18 = src[s + 18 * s_el]
            x19 = src[s + 19 * s_el]
            x20 = src[s + 20 * s_el]
        if gm >= 0:
            xml = src[s + gm * s_el]
            xmv = src[s + (gm + 1) * s_el]
        if mo >= 0:
            xmp = src[s + mo * s_el]
            xmy = src[s + (mo + 1) * s_el]
        if to >= 0:
            xto = src[s + to * s_el]
        if od >= 0:
            xod = src[s + od * s_el]
        if zc >= 0:
            xzx = src[s + zc * s_el]
            xzy = src[s + (zc + 1) * s_el]
        d = d0 + v * d_vec
        first = 0
        if upper == 1:
            first = v - v % 3
        if first < 3:
            # position rows: K dv
            dst[d] = x0 + kn * x3
            dst[d + d_el] = x1 + ke * x4
            dst[d + 2 * d_el] = x2 + kd * x5
        if first < 9:
            # velocity rows: -[(2 w_ie + w_en) x] dv + [f_n x] psi - C dba + gravity gradient
            y3 = x3 + (oz * x4 - oy * x5) + (fy * x8 - fz * x7) - (c00 * x12 + c01 * x13 + c02 * x14)
            y4 = x4 + (ox * x5 - oz * x3) + (fz * x6 - fx * x8) - (c10 * x12 + c11 * x13 + c12 * x14)
            y5 = x5 + gg * x2 + (oy * x3 - ox * x4) + (fx * x7 - fy * x6) - (c20 * x12 + c21 * x13 + c22 * x14)
            # attitude rows: -[w_in x] psi + transport-rate error + C dbg
            y6 = x6 + te * x4 + (wz * x7 - wy * x8) + (c00 * x9 + c01 * x10 + c02 * x11)
            y7 = x7 + tn * x3 + (wx * x8 - wz * x6) + (c10 * x9 + c11 * x10 + c12 * x11)
            y8 = x8 + td * x4 + (wy * x6 - wx * x7) + (c20 * x9 + c21 * x10 + c22 * x11)
            if sf:
                y3 -= a00 * x18 + a01 * x19 + a02 * x20
                y4 -= a10 * x18 + a11 * x19 + a12 * x20
                y5 -= a20 * x18 + a21 * x19 + a22 * x20
                y6 += g00 * x15 + g01 * x16 + g02 * x17
                y7 += g10 * x15 + g11 * x16 + g12 * x17
                y8 += g20 * x15 + g21 * x16 + g22 * x17
            if zc >= 0:
                y6 += z00 * xzx + z01 * xzy
                y7 += z10 * xzx + z11 * xzy
                y8 += z20 * xzx + z21 * xzy
            if first < 6:
                dst[d + 3 * d_el] = y3
                dst[d + 4 * d_el] = y4
                dst[d + 5 * d_el] = y5
            dst[d + 6 * d_el] = y6
            dst[d + 7 * d_el] = y7
            dst[d + 8 * d_el] = y8
        # biases: first-order Gauss-Markov (or random walk, Phi = 1)
        if first < 12:
            dst[d + 9 * d_el] = pg * x9
            dst[d + 10 * d_el] = pg * x10
            dst[d + 11 * d_el] = pg * x11
        if first < 15:
            dst[d + 12 * d_el] = pa * x12
            dst[d + 13 * d_el] = pa * x13
            dst[d + 14 * d_el] = pa * x14
        if sf:
            # scale factors: constant or random walk (Phi = I)
            if first < 18:
                dst[d + 15 * d_el] = x15
                dst[d + 16 * d_el] = x16
                dst[d + 17 * d_el] = x17
            dst[d + 18 * d_el] = x18
            dst[d + 19 * d_el] = x19
            dst[d + 20 * d_el] = x20
        if gm >= 0:
            # the NHC point's lateral and vertical velocity: first-order Gauss-Markov
            dst[d + gm * d_el] = pml * xml
            dst[d + (gm + 1) * d_el] = pmv * xmv
        if mo >= 0:
            # the mount misalignment: constants or a random walk (Phi = I)
            dst[d + mo * d_el] = xmp
            dst[d + (mo + 1) * d_el] = xmy
        if to >= 0:
            # the residual IMU time offset: a constant (or random walk)
            dst[d + to * d_el] = xto
        if od >= 0:
            # the odometer scale factor: a constant (or random walk)
            dst[d + od * d_el] = xod
        if zc >= 0:
            # the gyro coupling: constants (Phi = I)
            dst[d + zc * d_el] = xzx
            dst[d + (zc + 1) * d_el] = xzy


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
                     + C_nb[:, x] omega_z dm_xz + C_nb[:, y] omega_z dm_yz
        d(db)/dt   = -db / tau + w ;  d(ds)/dt = w ;  d(dm)/dt = 0

    The process noise ``Q`` is diagonal (white noise, bias and scale-factor drives: module
    docstring) plus, with ``PRM_GYRO_MISALIGN`` set, the gyro's unmodelled cross-axis terms as a
    full 3x3 block ``C_nb diag(q_b) C_nb^T`` on the attitude, from the corrected rate
    (:func:`misalignment_noise_b`).

    Terms dropped as negligible for road vehicles: the position dependence
    of the Earth and transport rates and of the offset-rate factors, and the
    transport-rate error times velocity in the Coriolis term.  Discretised to
    first order, ``Phi = I + F dt``, ``Q_d = Q dt``; ``P+ = Phi P Phi^T + Q_d`` at the step
    nearest ``prm[PRM_COV_INTERVAL]`` seconds of gathered time (due once the gathered time is
    within half this step of it; 0: every step): until then the steps' ``F dt``
    coefficients are summed in ``nom[NOM_CF_ACC:]`` (first order in ``dt``, their sum is the
    interval's ``F dt``: Groves 2013 section 14.2.5, a system-propagation interval longer than the
    IMU's), and :func:`flush_covariance` propagates them before anything reads ``P``;
    computed as ``W = P Phi^T`` then ``Phi W`` by :func:`_phi_apply`, which writes the fixed
    block structure of ``F`` out explicitly (no dense ``F``, only the upper triangle of
    ``P+`` computed, the lower one copied from it: exactly symmetric).  ``P`` must be
    symmetric (as every kernel of the package keeps it).

    Parameters
    ----------
    nom : buffer (NOM_SIZE), nominal state, updated in place.
    P : buffer (n*n), error covariance, updated in place.
    n : int, the state count of the scale factors and of the blocks of ``nom[NOM_LAYOUT]`` (15 to 29).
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
    blocks = layout_blocks(nom)
    if n != layout_state_count(n, blocks):
        return STATUS_BAD_SIZE
    if not (math.isfinite(dtheta_x) and math.isfinite(dtheta_y) and math.isfinite(dtheta_z)
            and math.isfinite(dv_x) and math.isfinite(dv_y) and math.isfinite(dv_z)):
        return STATUS_NONFINITE_INPUT
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        return STATUS_BAD_DT
    nn = n * n
    w_f = 0  # work: F at 0, two n x n blocks (flush_covariance uses them), then the scratch
    w_s = 3 * nn  # 16 scratch floats: the new nominal
    # --- corrected increments
    sgx = 0.0
    sgy = 0.0
    sgz = 0.0
    sax = 0.0
    say = 0.0
    saz = 0.0
    if has_scale_factors(n):
        sgx = nom[NOM_SG]
        sgy = nom[NOM_SG + 1]
        sgz = nom[NOM_SG + 2]
        sax = nom[NOM_SA]
        say = nom[NOM_SA + 1]
        saz = nom[NOM_SA + 2]
    tx = (dtheta_x - nom[NOM_BG] * dt_s) / (1.0 + sgx)
    ty = (dtheta_y - nom[NOM_BG + 1] * dt_s) / (1.0 + sgy)
    tz = (dtheta_z - nom[NOM_BG + 2] * dt_s) / (1.0 + sgz)
    zc = gyro_coupling_offset(n, blocks)
    if zc >= 0:
        # the x and y axes' coupling to the z rate (module docstring, "The gyro coupling states")
        tx -= nom[NOM_GYRO_COUPLING] * tz
        ty -= nom[NOM_GYRO_COUPLING + 1] * tz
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
    work[w_s + 6] = q1[0]
    work[w_s + 7] = q1[1]
    work[w_s + 8] = q1[2]
    work[w_s + 9] = q1[3]
    if not all_finite(work, w_s, 10):
        return STATUS_NONFINITE_RESULT

    # --- the non-zeros of F dt, as coefficients (work[w_f + CF_*]); the blocks of F are
    # fixed (docstring), so _phi_apply writes them out explicitly and nothing dense is built
    r_n, r_e = radii_of_curvature(lat)
    rnh = r_n + h
    reh = r_e + h
    k_n = (r_n0 + nom[NOM_ORIGIN + 2]) / rnh
    k_e = (r_e0 + nom[NOM_ORIGIN + 2]) * math.cos(nom[NOM_ORIGIN]) / (reh * math.cos(lat))
    work[w_f + CF_KN] = k_n * dt_s
    work[w_f + CF_KE] = k_e * dt_s
    work[w_f + CF_KD] = dt_s
    work[w_f + CF_GG] = _gravity_gradient_down(lat, h) * dt_s
    # d(dv)/d(dv) = -[(2 w_ie + w_en) x]
    work[w_f + CF_COR] = (2.0 * wie[0] + wen[0]) * dt_s
    work[w_f + CF_COR + 1] = (2.0 * wie[1] + wen[1]) * dt_s
    work[w_f + CF_COR + 2] = (2.0 * wie[2] + wen[2]) * dt_s
    # d(dv)/d(psi) = [f_n x]: specific force in n and corrected rates in b (per second)
    fbx = ux / dt_s
    fby = uy / dt_s
    fbz = uz / dt_s
    work[w_f + CF_F] = (c[0] * fbx + c[1] * fby + c[2] * fbz) * dt_s
    work[w_f + CF_F + 1] = (c[3] * fbx + c[4] * fby + c[5] * fbz) * dt_s
    work[w_f + CF_F + 2] = (c[6] * fbx + c[7] * fby + c[8] * fbz) * dt_s
    # C_nb dt: d(psi)/d(dbg) = C_nb, d(dv)/d(dba) = -C_nb (constant indices: the tuple may mix
    # float32 and float64 elements, which numba indexes only by constants)
    work[w_f + CF_C + 0] = c[0] * dt_s
    work[w_f + CF_C + 1] = c[1] * dt_s
    work[w_f + CF_C + 2] = c[2] * dt_s
    work[w_f + CF_C + 3] = c[3] * dt_s
    work[w_f + CF_C + 4] = c[4] * dt_s
    work[w_f + CF_C + 5] = c[5] * dt_s
    work[w_f + CF_C + 6] = c[6] * dt_s
    work[w_f + CF_C + 7] = c[7] * dt_s
    work[w_f + CF_C + 8] = c[8] * dt_s
    # d(psi)/d(psi) = -[w_in x]
    work[w_f + CF_WIN] = win_x * dt_s
    work[w_f + CF_WIN + 1] = win_y * dt_s
    work[w_f + CF_WIN + 2] = win_z * dt_s
    # d(psi)/d(dv): transport-rate error (Groves eq. 5.44 differentiated)
    work[w_f + CF_TE] = dt_s / reh
    work[w_f + CF_TN] = -dt_s / rnh
    work[w_f + CF_TD] = -math.tan(lat) / reh * dt_s
    tau_g = prm[PRM_BG_TAU]
    tau_a = prm[PRM_BA_TAU]
    work[w_f + CF_PHI_BG] = 0.0
    work[w_f + CF_PHI_BA] = 0.0
    if tau_g > 0.0:
        work[w_f + CF_PHI_BG] = dt_s / tau_g
    if tau_a > 0.0:
        work[w_f + CF_PHI_BA] = dt_s / tau_a
    if zc >= 0:
        # d(psi)/d(dm) = C_nb's x and y columns times omega_z (the corrected rate)
        work[w_f + CF_CZ + 0] = c[0] * tz
        work[w_f + CF_CZ + 1] = c[1] * tz
        work[w_f + CF_CZ + 2] = c[3] * tz
        work[w_f + CF_CZ + 3] = c[4] * tz
        work[w_f + CF_CZ + 4] = c[6] * tz
        work[w_f + CF_CZ + 5] = c[7] * tz
    else:
        for i in range(CF_CZ, CF_CF):
            work[w_f + i] = 0.0
    if has_scale_factors(n):
        # d(dv)/d(dsa) = -C_nb diag(f_b), d(psi)/d(dsg) = C_nb diag(omega_b)
        gbx = tx / dt_s
        gby = ty / dt_s
        gbz = tz / dt_s
        work[w_f + CF_CF + 0] = c[0] * fbx * dt_s
        work[w_f + CF_CF + 1] = c[1] * fby * dt_s
        work[w_f + CF_CF + 2] = c[2] * fbz * dt_s
        work[w_f + CF_CF + 3] = c[3] * fbx * dt_s
        work[w_f + CF_CF + 4] = c[4] * fby * dt_s
        work[w_f + CF_CF + 5] = c[5] * fbz * dt_s
        work[w_f + CF_CF + 6] = c[6] * fbx * dt_s
        work[w_f + CF_CF + 7] = c[7] * fby * dt_s
        work[w_f + CF_CF + 8] = c[8] * fbz * dt_s
        work[w_f + CF_CG + 0] = c[0] * gbx * dt_s
        work[w_f + CF_CG + 1] = c[1] * gby * dt_s
        work[w_f + CF_CG + 2] = c[2] * gbz * dt_s
        work[w_f + CF_CG + 3] = c[3] * gbx * dt_s
        work[w_f + CF_CG + 4] = c[4] * gby * dt_s
        work[w_f + CF_CG + 5] = c[5] * gbz * dt_s
        work[w_f + CF_CG + 6] = c[6] * gbx * dt_s
        work[w_f + CF_CG + 7] = c[7] * gby * dt_s
        work[w_f + CF_CG + 8] = c[8] * gbz * dt_s

    # --- the gyro's cross-axis (misalignment) process noise of this step, from the corrected rate:
    # Q dt in n = C diag(q_b) C^T dt (misalignment_noise_b)
    # and the gyro white noise's share beyond the isotropic one (PRM_GYRO_ARW_EXTRA), in the same block
    for i in range(CF_QG, CF_CZ):
        work[w_f + i] = 0.0
    if _has_attitude_block_q(prm):
        qx = prm[PRM_GYRO_ARW_EXTRA]
        qy = prm[PRM_GYRO_ARW_EXTRA + 1]
        qz = prm[PRM_GYRO_ARW_EXTRA + 2]
        if prm[PRM_GYRO_MISALIGN] > 0.0:
            mx, my, mz = misalignment_noise_b(prm[PRM_GYRO_MISALIGN], prm[PRM_GYRO_MISALIGN_CORR_S],
                                              tx / dt_s, ty / dt_s, tz / dt_s)
            qx += mx
            qy += my
            qz += mz
        _rotated_diagonal(c, qx * dt_s, qy * dt_s, qz * dt_s, work, w_f + CF_QG)

    # --- this step's F dt with those of the steps whose covariance propagation is still due
    # (PRM_COV_INTERVAL: the coefficients are first order in dt, so their sum is the F dt of the
    # whole interval; with an interval of 0 every step propagates, as the sum is then this step's;
    # the misalignment's Q dt likewise sums to the interval's Q T)
    nc = CF_SIZE if has_scale_factors(n) else CF_CF
    cov_t = nom[NOM_COV_T] + dt_s
    for i in range(nc):
        work[w_f + i] += nom[NOM_CF_ACC + i]
    # due at the step nearest the interval (half a step early: IMU times jitter by their rounding)
    if cov_t >= prm[PRM_COV_INTERVAL] - 0.5 * dt_s:
        st = _covariance_step(P, n, blocks, prm, cov_t, phi_acc, accumulate_phi, work)
        if st != STATUS_OK:
            return st
        cov_t = 0.0
        for i in range(nc):
            nom[NOM_CF_ACC + i] = 0.0
    else:
        for i in range(nc):
            nom[NOM_CF_ACC + i] = work[w_f + i]
    nom[NOM_COV_T] = cov_t
    # --- commit the nominal state
    for i in range(10):
        nom[NOM_POS + i] = work[w_s + i]
    nom[NOM_PREV_DTHETA] = tx
    nom[NOM_PREV_DTHETA + 1] = ty
    nom[NOM_PREV_DTHETA + 2] = tz
    nom[NOM_PREV_DV] = ux
    nom[NOM_PREV_DV + 1] = uy
    nom[NOM_PREV_DV + 2] = uz
    nom[NOM_HAVE_PREV] = 1.0
    if nhc_gm_offset(n, blocks) >= 0:
        # the NHC Gauss-Markov states' nominal (their expected value) decays towards zero
        nom[NOM_NHC_GM] *= math.exp(-dt_s / prm[PRM_NHC_GM_TAU])
        nom[NOM_NHC_GM + 1] *= math.exp(-dt_s / prm[PRM_NHC_GM_TAU + 1])
    if keeps_acceleration(blocks):
        # the acceleration the GNSS rows and the solution carry over the time offset: the steps' (v+ - v) / dt through a first-order low-pass of
        # PRM_TIME_OFFSET_ACC_TAU (module docstring)
        w = dt_s / (prm[PRM_TIME_OFFSET_ACC_TAU] + dt_s)
        nom[NOM_ACC_N] += w * ((vn1 - vn) / dt_s - nom[NOM_ACC_N])
        nom[NOM_ACC_N + 1] += w * ((ve1 - ve) / dt_s - nom[NOM_ACC_N + 1])
        nom[NOM_ACC_N + 2] += w * ((vd1 - vd) / dt_s - nom[NOM_ACC_N + 2])
    return STATUS_OK


@jit
def _bias_q(p_var, sigma, tau_s, dt_s):
    """Process noise of one bias error over ``dt_s`` (module docstring, "Process noise"): for a
    Gauss-Markov bias (``tau_s > 0``) ``2 max(sigma^2, P) / tau dt``, which with its transition
    ``1 - dt / tau`` is the Gauss-Markov's own while its variance ``P`` is below the stationary
    ``sigma^2`` and holds ``P`` where it is above: that excess is the turn-on bias's, a constant
    (the in-run part's variance cannot exceed ``sigma^2``), which does not decay unobserved;
    for a random walk (``tau_s <= 0``) ``sigma^2 dt``."""
    if tau_s > 0.0:
        return 2.0 * max(sigma * sigma, p_var) / tau_s * dt_s
    return sigma * sigma * dt_s


@jit
def _covariance_step(P, n, blocks, prm, dt_s, phi_acc, accumulate_phi, work):
    """``P = Phi P Phi^T + Q dt`` with ``Phi = I + F dt`` from the coefficients in ``work`` (committed
    only when finite; ``phi_acc`` left-multiplied by ``Phi`` with ``accumulate_phi`` 1), ``blocks`` the
    small blocks (:func:`layout_blocks`).  Returns a status."""
    nn = n * n
    w_f = 0
    w_a = nn
    w_b = 2 * nn
    gm = nhc_gm_offset(n, blocks)
    mo = mount_offset(n, blocks)
    to = time_offset_offset(n, blocks)
    od = odometer_scale_offset(n, blocks)
    zc = gyro_coupling_offset(n, blocks)
    if gm >= 0:
        # the NHC Gauss-Markov states' exact transition over the gathered time
        work[w_f + CF_PHI_GM] = math.exp(-dt_s / prm[PRM_NHC_GM_TAU])
        work[w_f + CF_PHI_GM + 1] = math.exp(-dt_s / prm[PRM_NHC_GM_TAU + 1])
    # W = P Phi^T (row j of W = Phi applied to row j of P), then B = Phi W (row i of B = Phi
    # applied to column i of W; B is symmetric): only the blocks on or right of the diagonal
    # block of row i; the commit mirrors the upper triangle
    _phi_apply(work, w_f, n, gm, mo, to, od, zc, P, 0, n, 1, work, w_a, n, 1, 0)
    _phi_apply(work, w_f, n, gm, mo, to, od, zc, work, w_a, 1, n, work, w_b, n, 1, 1)
    # + Q dt
    tau_g = prm[PRM_BG_TAU]
    tau_a = prm[PRM_BA_TAU]
    q_att = prm[PRM_GYRO_ARW] * prm[PRM_GYRO_ARW] * dt_s
    q_vel = prm[PRM_ACC_VRW] * prm[PRM_ACC_VRW] * dt_s
    for i in range(3):
        work[w_b + (ATT + i) * n + ATT + i] += q_att
        work[w_b + (VEL + i) * n + VEL + i] += q_vel
        work[w_b + (BG + i) * n + BG + i] += _bias_q(P[(BG + i) * n + BG + i], prm[PRM_BG_SIGMA], tau_g, dt_s)
        work[w_b + (BA + i) * n + BA + i] += _bias_q(P[(BA + i) * n + BA + i], prm[PRM_BA_SIGMA], tau_a, dt_s)
        if has_scale_factors(n):
            work[w_b + (SG + i) * n + SG + i] += prm[PRM_SG_RW] * prm[PRM_SG_RW] * dt_s
            work[w_b + (SA + i) * n + SA + i] += prm[PRM_SA_RW] * prm[PRM_SA_RW] * dt_s
    if gm >= 0:
        # Q = sigma^2 (1 - exp(-2 T / tau)) = sigma^2 (1 - Phi^2): the stationary variance is kept
        for i in range(N_NHC_GM):
            e = work[w_f + CF_PHI_GM + i]
            sig = prm[PRM_NHC_GM_SIGMA + i]
            work[w_b + (gm + i) * n + gm + i] += sig * sig * (1.0 - e * e)
    if mo >= 0:
        # the mount misalignment's random walk: Q = rw^2 T
        for i in range(N_MOUNT):
            work[w_b + (mo + i) * n + mo + i] += prm[PRM_MOUNT_RW + i] * prm[PRM_MOUNT_RW + i] * dt_s
    if to >= 0:
        # the time offset's random walk: Q = rw^2 T
        work[w_b + to * n + to] += prm[PRM_TIME_OFFSET_RW] * prm[PRM_TIME_OFFSET_RW] * dt_s
    if od >= 0:
        # the odometer scale factor's random walk: Q = rw^2 T
        work[w_b + od * n + od] += prm[PRM_ODOMETER_SCALE_RW] * prm[PRM_ODOMETER_SCALE_RW] * dt_s
    # the gyro misalignment's Q dt summed over the gathered steps (misalignment_noise_b), a full 3x3 block
    if _has_attitude_block_q(prm):
        _add_upper_block(work, w_b, n, ATT, work, w_f + CF_QG)
    # the finiteness check keeps a bad sample (or an overflow) out of the state: the upper
    # triangle is all of the new P
    for i in range(n):
        if not all_finite(work, w_b + i * n + i, n - i):
            return STATUS_NONFINITE_RESULT
    # commit (the upper triangle, mirrored: P stays exactly symmetric)
    for i in range(n):
        for j in range(i, n):
            p_ij = work[w_b + i * n + j]
            P[i * n + j] = p_ij
            P[j * n + i] = p_ij
    if accumulate_phi == 1:
        # Phi_acc <- Phi Phi_acc: Phi applied to each column of Phi_acc, in place
        _phi_apply(work, w_f, n, gm, mo, to, od, zc, phi_acc, 0, 1, n, phi_acc, 0, 1, n, 0)
    return STATUS_OK


@jit
def flush_covariance(nom, P, n, prm, phi_acc, accumulate_phi, work):
    """Propagate the covariance over the steps :func:`propagate_increments` has gathered (before an
    update, a reset or a smoother epoch reads ``P``); nothing when none are pending.  Returns a status
    (``P`` unchanged and the steps still pending unless ``STATUS_OK``)."""
    cov_t = nom[NOM_COV_T]
    if not cov_t > 0.0:
        return STATUS_OK
    nc = CF_SIZE if has_scale_factors(n) else CF_CF
    for i in range(nc):
        work[i] = nom[NOM_CF_ACC + i]
    st = _covariance_step(P, n, layout_blocks(nom), prm, cov_t, phi_acc, accumulate_phi, work)
    if st != STATUS_OK:
        return st
    nom[NOM_COV_T] = 0.0
    for i in range(nc):
        nom[NOM_CF_ACC + i] = 0.0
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


@jit
def inject_error(nom, dx, n):
    """Closed-loop feedback: add the error estimate to the nominal state (Groves section 14.1.1).

    ``p += dp``, ``v += dv``, ``q_nb <- q(-psi) (x) q_nb`` (so that
    ``C_nb <- (I - [psi x]) C_nb`` to first order, the package convention),
    ``b += db``, ``s += ds``, the NHC Gauss-Markov states ``x += dx``, the mount angles ``mu += dmu``
    (additive: the error is defined by ``C_true = (I + [dmu x]) C(mu)``, which an added ``dmu`` matches to
    first order up to a relative ``|mu|``, 3.5 % at 2 deg), the time offset ``tau += dtau``, the odometer
    scale factor ``s_odo += ds_odo``, the gyro coupling ``m += dm``.  ``dx`` is not modified (the caller
    zeroes it).
    """
    for i in range(3):
        nom[NOM_POS + i] += dx[POS + i]
        nom[NOM_VEL + i] += dx[VEL + i]
        nom[NOM_BG + i] += dx[BG + i]
        nom[NOM_BA + i] += dx[BA + i]
    if has_scale_factors(n):
        for i in range(3):
            nom[NOM_SG + i] += dx[SG + i]
            nom[NOM_SA + i] += dx[SA + i]
    blocks = layout_blocks(nom)
    gm = nhc_gm_offset(n, blocks)
    if gm >= 0:
        nom[NOM_NHC_GM] += dx[gm]
        nom[NOM_NHC_GM + 1] += dx[gm + 1]
    mo = mount_offset(n, blocks)
    if mo >= 0:
        nom[NOM_MOUNT] += dx[mo]
        nom[NOM_MOUNT + 1] += dx[mo + 1]
    to = time_offset_offset(n, blocks)
    if to >= 0:
        nom[NOM_TIME_OFFSET] += dx[to]
    od = odometer_scale_offset(n, blocks)
    if od >= 0:
        nom[NOM_ODOMETER_SCALE] += dx[od]
    zc = gyro_coupling_offset(n, blocks)
    if zc >= 0:
        nom[NOM_GYRO_COUPLING] += dx[zc]
        nom[NOM_GYRO_COUPLING + 1] += dx[zc + 1]
    dq = quat_from_rotation_vector(-dx[ATT], -dx[ATT + 1], -dx[ATT + 2])
    q = quat_normalize(quat_multiply(dq, (nom[NOM_Q], nom[NOM_Q + 1], nom[NOM_Q + 2], nom[NOM_Q + 3])))
    # constant indices: numba indexes a tuple mixing float32 and float64 only by constants
    nom[NOM_Q] = q[0]
    nom[NOM_Q + 1] = q[1]
    nom[NOM_Q + 2] = q[2]
    nom[NOM_Q + 3] = q[3]


@jit
def attitude_error(q_true, q_est):
    """The attitude error ``psi`` [rad] with ``C_true = exp(-[psi x]) C_est``: ``q(-psi) = q_true (x) q_est^-1``."""
    d = quat_multiply(q_true, (q_est[0], -q_est[1], -q_est[2], -q_est[3]))
    w = d[0]
    x = d[1]
    y = d[2]
    z = d[3]
    if w < 0.0:
        w = -w
        x = -x
        y = -y
        z = -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        k = 2.0
    else:
        k = 2.0 * math.atan2(s, w) / s
    return -k * x, -k * y, -k * z


@jit
def _corrected(nom, n, bias, scale, x, y, z):
    """A sample corrected with the nominal bias at ``nom[bias:]`` and scale factor at ``nom[scale:]``
    (the scale factor only with the scale-factor states): ``(meas - b) / (1 + s)``."""
    sx = 0.0
    sy = 0.0
    sz = 0.0
    if has_scale_factors(n):
        sx = nom[scale]
        sy = nom[scale + 1]
        sz = nom[scale + 2]
    return (x - nom[bias]) / (1.0 + sx), (y - nom[bias + 1]) / (1.0 + sy), (z - nom[bias + 2]) / (1.0 + sz)


@jit
def corrected_gyro(nom, n, gyro_x_radps, gyro_y_radps, gyro_z_radps):
    """Gyro rate corrected with the nominal bias and scale factor, ``w = (meas - b) / (1 + s)``, and with the
    gyro coupling states the x and y axes' coupling to the z rate, ``w_x - m_xz w_z``, ``w_y - m_yz w_z`` [rad/s]."""
    wx, wy, wz = _corrected(nom, n, NOM_BG, NOM_SG, gyro_x_radps, gyro_y_radps, gyro_z_radps)
    if gyro_coupling_offset(n, layout_blocks(nom)) >= 0:
        wx -= nom[NOM_GYRO_COUPLING] * wz
        wy -= nom[NOM_GYRO_COUPLING + 1] * wz
    return wx, wy, wz


@jit
def corrected_accel(nom, n, acc_x_mps2, acc_y_mps2, acc_z_mps2):
    """Specific force corrected with the nominal bias and scale factor: ``(meas - b) / (1 + s)`` [m/s^2]."""
    return _corrected(nom, n, NOM_BA, NOM_SA, acc_x_mps2, acc_y_mps2, acc_z_mps2)


@jit
def gnss_clock_offsets(nom, n):
    """What carries the nominal position and velocity to the GNSS clock over the residual IMU time
    offset ``tau`` (module docstring): ``(-v_n tau, -a_n tau)`` as ``(dp_n, dp_e, dp_d, dv_n, dv_e,
    dv_d)`` [m, m/s]; zeros without the time-offset state.  The one place the GNSS rows and the
    solution rows take the shift from."""
    if time_offset_offset(n, layout_blocks(nom)) < 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    tau = nom[NOM_TIME_OFFSET]
    return (-nom[NOM_VEL] * tau, -nom[NOM_VEL + 1] * tau, -nom[NOM_VEL + 2] * tau,
            -nom[NOM_ACC_N] * tau, -nom[NOM_ACC_N + 1] * tau, -nom[NOM_ACC_N + 2] * tau)


@jit
def gnss_clock_variance(nom, P, n, i):
    """Variance of component ``i`` (0..5: position north, east, down, then velocity) of the solution at
    the GNSS clock (:func:`gnss_clock_offsets`): ``P_ii - 2 r P_i,tau + r^2 P_tau,tau`` with ``r`` the
    velocity (position rows) or acceleration (velocity rows), to first order (the ``tau dv`` term of
    the position is dropped: ``tau^2 P_vv``); ``P_ii`` without the time-offset state."""
    s = POS + i if i < 3 else VEL + i - 3
    v = P[s * n + s]
    to = time_offset_offset(n, layout_blocks(nom))
    if to >= 0:
        r = nom[NOM_VEL + i] if i < 3 else nom[NOM_ACC_N + i - 3]
        v += -2.0 * r * P[s * n + to] + r * r * P[to * n + to]
    return v
