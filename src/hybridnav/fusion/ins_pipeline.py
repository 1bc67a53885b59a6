"""Raw-IMU strapdown INS/GNSS run: IMU arrays and GNSS fixes in, solution columns and run stats out.

Conventions in :mod:`hybridnav` (SI units, POSIX UTC ``t_s``, NED, body = vehicle
forward-right-down).  This is the strapdown counterpart of :mod:`hybridnav.fusion.pipeline`
(the seed's AHRS-driven filter): it drives one :class:`hybridnav.fusion.ins.Ins15Filter` over a
whole log.

IMU stream
    ``t_s`` (N,), ``gyro_radps`` and ``acc_mps2`` (N, 3) in vehicle axes (mount a raw log first:
    :meth:`hybridnav.sensors.imu_log.ImuLog.mounted`; the mounting rotation includes any body
    misalignment, so the non-holonomic constraint works in the body frame, ``C_vb = I``).
    A ``stale`` row (a repeated reading, :func:`hybridnav.sensors.imu_log.stale_mask`) is not
    used as a measurement; time stays continuous because the next fresh sample is integrated
    over the whole interval since the last fresh one (the trapezoidal rule then interpolates the
    rates linearly across the gap).  A row whose time does not increase is dropped and counted.
    Steps longer than ``jump_factor`` x the median step are counted as time jumps (bridged the
    same way: linearly interpolated rates, with the process noise of the whole step).
GNSS
    :class:`GnssColumns`: antenna positions (and velocities where known) with 1-sigma errors from
    the receiver (RTKLIB ``sdn/sde/sdu``, NMEA GST) or, when it gives none, from the fix quality
    and HDOP by :func:`hybridnav.fusion.pipeline.fix_position_sigma_m` (the seed pipeline's one
    table: RTK fixed 0.05 m, float 0.5 m, DGPS 0.7 m, GPS HDOP x 4 m).  Sigmas are floored at
    ``fix_sigma_floor_m`` / ``vel_sigma_floor_mps``: receiver sigmas of RTK-fixed epochs (1 cm)
    are below what the IMU-GNSS time alignment (a few ms of 10 ms samples) and the antenna lever
    arm support.
Latency (the seed pipeline's one mechanism)
    A fix's measurement time is ``t_s - gnss_delay_s``; it is applied when the IMU stream reaches
    it: the filter propagates with every sample up to and including the first one at or after
    the measurement time, then updates (at most one IMU period late).
Outages
    Fixes whose measurement time lies in a window ``[start, end)`` (POSIX) are withheld.
Alignment
    The filter starts at the first fix after the first IMU sample (position, the fix velocity or
    zero, roll and pitch levelled from the accelerometers).  While the stationary detector says
    static and the heading is unknown, :meth:`Ins15Filter.align_static` re-levels and takes the
    gyro bias from the mean over the whole static run so far.  The heading comes from the GNSS
    velocity at the first fix faster than ``heading_speed_mps`` (about 1 m/s): as early as the
    data allows; before that GNSS position and velocity reset the state.
Constraints (every ``constraint_interval_s``, on the IMU sample grid)
    Moving: the non-holonomic constraint (``nhc``).  Static: zero velocity (``zupt``) and zero
    angular rate (``zaru``, the window-mean gyro) when the stationary detector (moving
    variance, :func:`stationary_mask`, held ``static_hold_s``) says static *and* the filter's
    own horizontal speed is below ``static_max_speed_mps``: a car cruising smoothly at 2-3 m/s
    passes the IMU-only test (measured on ``drive_0708`` against the GNSS speed: 1.2 % of the
    moving samples, up to 2.6 m/s), so the detector alone would stop a moving car.
Smoother (``smooth``)
    The filter keeps its history; :func:`run_ins` then returns the Rauch-Tung-Striebel smoothed
    solution at the stored epochs (every update time and at least every ``smoother_interval_s``)
    beside the forward one.
Output
    Solution columns (the solution CSV of docs/formats.md: position at the IMU) at every fresh
    IMU sample from the initialisation on, and :class:`InsRunStats`.

Streaming (:class:`InsRun`)
    The GNSS columns and options at construction, then :meth:`InsRun.push` chunk by chunk (the
    IMU already mounted; any chunk size), each returning the rows it completed, and
    :meth:`InsRun.finish` the stats.  :func:`run_ins` is one run with one push.  Every per-sample
    quantity comes from state carried across pushes (:func:`_preprocess`: dropped rows, steps,
    the stationary detector on exact window statistics, its hold, the static-run means; the
    last ``static_window - 1`` samples for the window means), and the constraint grid is
    anchored at the initialisation sample, so any chunking gives the same output bit for bit.
    The median step is ``1 / rate_hz`` when given, else that of the first push.
Compiled path
    Until the heading is aligned (and throughout with ``smooth``) a Python loop runs at the
    events (fixes and grid samples) with :class:`Ins15Filter` and the compiled propagation
    between them; once aligned, :func:`hybridnav.core.ins15_run.ins15_run_aligned` runs the
    rest of each chunk in compiled code with the same kernels in the same order, returning to
    Python only for a gate-rejected GNSS fix while re-acquisition is on (the filter's
    ``_reacquire``) or a propagation failure.  ``engine="host"`` keeps the Python loop throughout.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from hybridnav.core import ekf
from hybridnav.core import ins15 as k
from hybridnav.core import ins15_run as ir
from hybridnav.core._jit import jit
from hybridnav.core.constants import rad_to_deg
from hybridnav.fusion.ins import (
    _EKF_STATUS,
    GnssPosition,
    GnssVelocity,
    ImuNoise,
    Ins15Filter,
    NonHolonomic,
    StationaryDetector,
    ZeroAngularRate,
    ZeroVelocity,
)
from hybridnav.fusion.pipeline import GPS_UERE_M, QUALITY_SIGMA_M


class InsPipelineError(ValueError):
    """Inputs of :func:`run_ins` that cannot be used (the message names the array or setting)."""


# ---------------------------------------------------------------------------
# settings
# ---------------------------------------------------------------------------
def vehicle_noise():
    """The noise figures used on the car drive: :meth:`ImuNoise.consumer_mems` with vibration.

    The data sheet densities (gyro 0.0038 deg/s/sqrt(Hz), accelerometer 70 ug/sqrt(Hz)) describe
    the sensor on a bench; on a car roof the engine and the road add vibration that the filter
    has to see as white noise.  Measured on ``drive_0708`` while the car idles (4-36 s after the
    first GNSS epoch, no reference needed): per-axis gyro sample std 0.41, 2.37, 0.12 deg/s at
    100 Hz (11, 62 and 3 times the data sheet density; RMS over the axes 37x) and accelerometer
    std 0.074, 0.093, 0.137 m/s^2 (11, 13 and 20 times; RMS 15x).  The densities are raised x40
    (gyro, 0.152 deg/s/sqrt(Hz)) and x20 (accelerometer, 1400 ug/sqrt(Hz)): the idle figures
    rounded up, confirmed on the 15 s outage schedule against x5..x40 / x10..x30 (docs/results.md)
    and then kept unchanged for the 60 s schedule.
    """
    base = ImuNoise.consumer_mems()
    return base.replace(gyro_arw_radps_rthz=40.0 * base.gyro_arw_radps_rthz,
                        accel_vrw_mps2_rthz=20.0 * base.accel_vrw_mps2_rthz)


@dataclass
class InsOptions:
    """Settings of :func:`run_ins` (module docstring for what each does).

    ``noise``: :class:`ImuNoise` (default :func:`vehicle_noise`).  ``lever_arm_b_m``: antenna
    position relative to the IMU in body axes [m] (forward, right, down).  Sigmas are 1 sigma.
    ``zaru_sigma_radps`` None: the white-noise mean of one constraint interval,
    ``ARW sqrt(rate / samples per interval)``.  The ``static_*`` detector defaults were set on
    ``drive_0708`` from the window statistics against the GNSS speed (car idling: |f| std
    0.12 m/s^2 median); ``static_max_speed_mps`` gates them with the filter's own speed.
    """

    noise: ImuNoise = field(default_factory=vehicle_noise)
    nhc: bool = True
    zupt: bool = True
    zaru: bool = True
    smooth: bool = False
    use_gnss_velocity: bool = True
    lever_arm_b_m: tuple = (0.0, 0.0, 0.0)
    gnss_delay_s: float = 0.0
    fix_sigma_floor_m: float = 0.05
    vel_sigma_floor_mps: float = 0.1
    vel_sigma_default_mps: float = 0.2
    sigma_down_default_m: float = 3.0
    heading_speed_mps: float = 1.0
    constraint_interval_s: float = 0.1
    nhc_sigma_mps: tuple = (0.3, 0.3)
    zupt_sigma_mps: float = 0.02
    zaru_sigma_radps: float = None
    gate_chi2_prob: float = 0.999
    reacquire_after: int = 3
    static_window: int = 100
    static_acc_std_mps2: float = 0.2
    static_gyro_std_radps: float = 0.025
    static_gyro_mean_max_radps: float = 0.05
    static_hold_s: float = 0.5
    static_max_speed_mps: float = 0.2
    jump_factor: float = 2.0
    smoother_interval_s: float = 0.25
    name: str = "ins15"

    def __post_init__(self):
        if isinstance(self.noise, dict):
            self.noise = ImuNoise.from_dict(self.noise)
        for name in ("fix_sigma_floor_m", "vel_sigma_floor_mps", "vel_sigma_default_mps",
                     "sigma_down_default_m", "heading_speed_mps", "constraint_interval_s",
                     "zupt_sigma_mps", "smoother_interval_s", "jump_factor", "static_max_speed_mps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InsPipelineError("InsOptions.%s: expected a number > 0, got %r" % (name, v))
        if self.zaru_sigma_radps is not None and not (math.isfinite(self.zaru_sigma_radps) and self.zaru_sigma_radps > 0):
            raise InsPipelineError("InsOptions.zaru_sigma_radps: expected None or a number > 0, got %r"
                                   % (self.zaru_sigma_radps,))
        if not (math.isfinite(self.gnss_delay_s) and self.gnss_delay_s >= 0):
            raise InsPipelineError("InsOptions.gnss_delay_s: expected a number >= 0, got %r" % self.gnss_delay_s)
        if len(tuple(self.lever_arm_b_m)) != 3:
            raise InsPipelineError("InsOptions.lever_arm_b_m: expected 3 numbers, got %r" % (self.lever_arm_b_m,))
        self.lever_arm_b_m = tuple(float(v) for v in self.lever_arm_b_m)

    def detector(self):
        return StationaryDetector(window=self.static_window, acc_std_mps2=self.static_acc_std_mps2,
                                  gyro_std_radps=self.static_gyro_std_radps,
                                  gyro_mean_max_radps=self.static_gyro_mean_max_radps)


# ---------------------------------------------------------------------------
# GNSS input
# ---------------------------------------------------------------------------
class GnssColumns:
    """GNSS antenna fixes as columns (each (M,), NaN where unknown), times increasing.

    ``t_s``, ``lat_deg``, ``lon_deg``, ``alt_hae_m``; ``vel_ned_mps`` (M, 3); ``sigma_ned_m``
    (M, 3) and ``sigma_vel_ned_mps`` (M, 3) from the receiver (NaN: not given); ``quality``
    (GGA scale: 4 RTK fixed, 5 float, 1 GPS ...), ``hdop``.
    """

    def __init__(self, t_s, lat_deg, lon_deg, alt_hae_m, vel_ned_mps=None, sigma_ned_m=None,
                 sigma_vel_ned_mps=None, quality=None, hdop=None):
        self.t_s = np.asarray(t_s, dtype=float)
        m = len(self.t_s)

        def col(x, shape):
            return np.full(shape, np.nan) if x is None else np.asarray(x, dtype=float).reshape(shape)

        self.lat_deg = col(lat_deg, (m,))
        self.lon_deg = col(lon_deg, (m,))
        self.alt_hae_m = col(alt_hae_m, (m,))
        self.vel_ned_mps = col(vel_ned_mps, (m, 3))
        self.sigma_ned_m = col(sigma_ned_m, (m, 3))
        self.sigma_vel_ned_mps = col(sigma_vel_ned_mps, (m, 3))
        self.quality = col(quality, (m,))
        self.hdop = col(hdop, (m,))
        if m > 1 and not np.all(np.diff(self.t_s) > 0):
            i = int(np.flatnonzero(np.diff(self.t_s) <= 0)[0]) + 1
            raise InsPipelineError("GNSS t_s must increase: fix %d at %r after %r" % (i, self.t_s[i], self.t_s[i - 1]))

    def __len__(self):
        return len(self.t_s)

    @classmethod
    def from_pos(cls, pos):
        """From a :class:`hybridnav.sensors.rtklib.PosSolution` (sigmas ``sdn/sde/sdu``, ``sdvn/...``)."""
        from hybridnav.sensors.rtklib import RTKLIB_Q_TO_GGA

        c = pos.columns
        m = len(pos)

        def get(name, sign=1.0):
            return sign * c[name] if name in c else np.full(m, np.nan)

        vel = np.column_stack([get("vel_north_mps"), get("vel_east_mps"), get("vel_up_mps", -1.0)])
        sig = np.column_stack([get("sigma_north_m"), get("sigma_east_m"), get("sigma_up_m")])
        sigv = np.column_stack([get("sigma_vel_north_mps"), get("sigma_vel_east_mps"), get("sigma_vel_up_mps")])
        q = np.array([RTKLIB_Q_TO_GGA.get(int(v), 0) for v in c["q"]], dtype=float)
        alt = c["alt_hae_m"] if "alt_hae_m" in c else np.full(m, np.nan)
        return cls(c["t_s"], c["lat_deg"], c["lon_deg"], alt, vel, sig, sigv, q)

    @classmethod
    def from_fixes(cls, fixes):
        """From :class:`hybridnav.sensors.records.GnssFix` records (NMEA, GNSS CSV); invalid ones left out."""
        rows = [f for f in fixes if f.t_s is not None and f.valid is not False and f.lat_deg is not None
                and f.lon_deg is not None]

        def val(x):
            return np.nan if x is None else float(x)

        t = [f.t_s for f in rows]
        vel = [(val(f.vel_north_mps), val(f.vel_east_mps), val(f.vel_down_mps)) for f in rows]
        for i, f in enumerate(rows):
            if math.isnan(vel[i][0]) and f.speed_mps is not None and f.track_deg is not None:
                tr = math.radians(f.track_deg)
                vel[i] = (f.speed_mps * math.cos(tr), f.speed_mps * math.sin(tr), np.nan)
        sig = [(val(f.sigma_north_m), val(f.sigma_east_m), val(f.sigma_down_m)) for f in rows]
        return cls(t, [f.lat_deg for f in rows], [f.lon_deg for f in rows], [val(f.alt_hae_m) for f in rows],
                   np.array(vel).reshape(-1, 3), np.array(sig).reshape(-1, 3), None,
                   [val(f.fix_quality) for f in rows], [val(f.hdop) for f in rows])

    def position_sigmas(self, sigma_down_default_m):
        """(M, 3) NED position sigmas: the receiver's, else by quality/HDOP; NaN: unusable.

        The table of :func:`hybridnav.fusion.pipeline.fix_position_sigma_m`, over the columns:
        horizontal from the receiver when both its north and east sigmas are finite and > 0, else
        ``QUALITY_SIGMA_M`` by the (integer) quality, else HDOP x ``GPS_UERE_M`` for quality 1 or 3
        with a finite HDOP > 0, else the row is NaN; down from the receiver when finite and > 0,
        else ``sigma_down_default_m``.
        """
        s = self.sigma_ned_m
        sn, se, sd = s[:, 0], s[:, 1], s[:, 2]
        with np.errstate(invalid="ignore"):
            receiver = np.isfinite(sn) & np.isfinite(se) & (sn > 0.0) & (se > 0.0)
            down = np.where(np.isfinite(sd) & (sd > 0.0), sd, float(sigma_down_default_m))
            q = np.where(np.isfinite(self.quality), np.trunc(self.quality), -1.0)  # int(q) of the table
            hdop = self.hdop
            horizontal = np.full(len(self), np.nan)
            for quality, sigma in QUALITY_SIGMA_M.items():
                horizontal[q == quality] = sigma
            gps = ((q == 1.0) | (q == 3.0)) & np.isfinite(hdop) & (hdop > 0.0)
            horizontal = np.where(gps, hdop * GPS_UERE_M, horizontal)
        out = np.column_stack([np.where(receiver, sn, horizontal), np.where(receiver, se, horizontal), down])
        out[~(receiver | np.isfinite(horizontal))] = np.nan
        return out


def _shift_geodetic(lat_deg, lon_deg, alt_hae_m, vel_ned_mps, dt_s):
    """The point reached from ``(lat, lon, h)`` moving at ``vel_ned_mps`` for ``dt_s`` (Groves eq. 2.111, first order;
    the compiled run's :func:`hybridnav.core.ins15_run.shift_geodetic_deg`)."""
    v = vel_ned_mps
    return ir.shift_geodetic_deg(float(lat_deg), float(lon_deg), float(alt_hae_m), float(v[0]), float(v[1]),
                                 float(v[2]), float(dt_s))


def _num(x):
    return None if (x is None or not math.isfinite(x)) else float(x)


# ---------------------------------------------------------------------------
# outage schedules
# ---------------------------------------------------------------------------
def outage_schedule(first_epoch_s, last_epoch_s, first_start_after_first_epoch_s, period_s, length_s,
                    end_margin_s):
    """Outage windows ``[(start, end), ...]`` (POSIX): the first ``first_start_after`` s after the first
    GNSS epoch, one every ``period_s``, each ``length_s`` long, none ending later than
    ``end_margin_s`` before the last epoch (the GNSS_IMU upstream schedule with 40, 45, 15, 30)."""
    for name, v in (("period_s", period_s), ("length_s", length_s)):
        if not v > 0:
            raise InsPipelineError("outage schedule: %s must be > 0, got %r" % (name, v))
    out = []
    start = first_epoch_s + first_start_after_first_epoch_s
    while start + length_s <= last_epoch_s - end_margin_s + 1e-9:
        out.append((float(start), float(start + length_s)))
        start += period_s
    return out


# ---------------------------------------------------------------------------
# stationary detection over a whole log (same test as StationaryDetector)
# ---------------------------------------------------------------------------
def stationary_mask(gyro_radps, acc_mps2, detector):
    """``static[i]``: :meth:`StationaryDetector.stationary` after pushing samples ``0..i`` (over a whole log).

    The compiled detector of the run (:func:`_preprocess`, exact window statistics: population
    std and mean of ``|f|`` and ``|omega|`` over the last ``detector.window`` samples), unheld.
    """
    gyro = np.ascontiguousarray(gyro_radps, dtype=float).reshape(-1, 3)
    acc = np.ascontiguousarray(acc_mps2, dtype=float).reshape(-1, 3)
    n = len(gyro)
    if acc.shape != (n, 3):
        raise InsPipelineError("stationary_mask: gyro_radps and acc_mps2 must both be (N, 3)")
    w = detector.window
    fst = np.zeros(_F_SIZE)
    fst[_F_STEP_LIMIT] = np.inf
    ist = np.zeros(_I_SIZE, dtype=np.int64)
    static = np.zeros(n, dtype=np.bool_)
    scratch3 = np.zeros((n, 3))
    got = _preprocess(np.arange(n, dtype=float), gyro, acc, np.zeros(n, dtype=np.bool_), False, w, 1,
                      detector.acc_std_mps2, detector.acc_mean_tol_mps2, detector.gravity_mps2,
                      detector.gyro_std_radps, detector.gyro_mean_max_radps, fst, ist, np.zeros((w, _RING_COLS)),
                      np.zeros(6), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), static, scratch3,
                      np.zeros((n, 3)), np.zeros(n, dtype=np.int64), 0)
    if got != n:
        raise InsPipelineError("stationary_mask: %d of %d samples are not finite" % (n - got, n))
    return static


def hold_mask(mask, n_hold):
    """``out[i]``: ``mask`` true at samples ``i - n_hold + 1 .. i`` (a detection that persisted)."""
    mask = np.asarray(mask, dtype=bool)
    c = np.concatenate(([0], np.cumsum(mask.astype(np.int64))))
    out = np.zeros(len(mask), dtype=bool)
    if len(mask) >= n_hold:
        out[n_hold - 1:] = (c[n_hold:] - c[:-n_hold]) == n_hold
    return out


# ---------------------------------------------------------------------------
# compiled per-sample preprocessing (carried state: any chunking gives the same samples)
# ---------------------------------------------------------------------------
# float state (fst)
_F_T_LAST = 0  # time of the last kept sample
_F_STEP_LIMIT = 1  # jump_factor x median step
_F_MAX_STEP = 2
_F_SIZE = 3
# int state (ist)
_I_RAW = 0  # raw rows seen
_I_LAST_RAW = 1  # raw row of the last kept sample
_I_KEPT = 2  # kept samples
_I_STATIC_RUN = 3  # consecutive samples the detector said static
_I_HELD_PREV = 4  # the previous kept sample was (held) static
_I_RUN_N = 5  # samples in the static-run sums
_I_NONFINITE = 6
_I_STALE = 7
_I_BACK = 8  # time not increasing
_I_JUMPS = 9
_I_SIZE = 10
_RING_COLS = 8  # gyro (3), acc (3), |f|, |omega| of the last `window` kept samples


@jit
def _window_mean_std(ring, w):
    """Population means and standard deviations of ``|f|`` and ``|omega|`` (ring columns 6, 7) over the
    window, in two passes (both columns in each pass)."""
    sa = 0.0
    sg = 0.0
    for r in range(w):
        sa += ring[r, 6]
        sg += ring[r, 7]
    a_mean = sa / w
    g_mean = sg / w
    va = 0.0
    vg = 0.0
    for r in range(w):
        da = ring[r, 6] - a_mean
        dg = ring[r, 7] - g_mean
        va += da * da
        vg += dg * dg
    return a_mean, math.sqrt(va / w), g_mean, math.sqrt(vg / w)


@jit
def _preprocess(t, gyro, acc, stale, use_stale, window, n_hold, acc_std, acc_tol, gravity, gyro_std, gyro_mean_max,
                fst, ist, ring, run_sum, out_t, out_gyro, out_acc, out_dt, out_static, out_run_acc, out_run_gyro,
                out_run_n, o0):
    """Keep the usable rows of one chunk and compute their per-sample detector values (module docstring).

    A row is dropped when not finite, ``stale`` (``use_stale``) or not after the last kept time
    (counted in ``ist``).  For each kept sample: ``dt`` since the previous kept one (0 for the
    first), a time jump when ``dt`` exceeds the step limit times the raw rows it spans; the
    stationary test of :class:`hybridnav.fusion.ins.StationaryDetector` on the last ``window``
    kept samples (exact window statistics), held ``n_hold`` samples; while held static, the
    static run's mean acc and gyro (from the window start of the run's first sample) and its
    sample count (``out_run_n``, 0 when not static).  Writes outputs from row ``o0``; returns
    the next free row.
    """
    o = o0
    for i in range(t.shape[0]):
        raw = ist[_I_RAW]
        ist[_I_RAW] = raw + 1
        ti = t[i]
        if not (math.isfinite(ti) and math.isfinite(gyro[i, 0]) and math.isfinite(gyro[i, 1])
                and math.isfinite(gyro[i, 2]) and math.isfinite(acc[i, 0]) and math.isfinite(acc[i, 1])
                and math.isfinite(acc[i, 2])):
            ist[_I_NONFINITE] += 1
            continue
        if use_stale and stale[i]:
            ist[_I_STALE] += 1
            continue
        c = ist[_I_KEPT]
        dt = 0.0
        if c > 0:
            if ti <= fst[_F_T_LAST]:
                ist[_I_BACK] += 1
                continue
            dt = ti - fst[_F_T_LAST]
            if dt > fst[_F_MAX_STEP]:
                fst[_F_MAX_STEP] = dt
            # a step over stale rows spans them: a jump only beyond what the rows allow
            if dt > fst[_F_STEP_LIMIT] * (raw - ist[_I_LAST_RAW]):
                ist[_I_JUMPS] += 1
        fst[_F_T_LAST] = ti
        ist[_I_LAST_RAW] = raw
        ist[_I_KEPT] = c + 1
        r = c % window
        for a in range(3):
            ring[r, a] = gyro[i, a]
            ring[r, 3 + a] = acc[i, a]
        ring[r, 6] = math.sqrt(acc[i, 0] * acc[i, 0] + acc[i, 1] * acc[i, 1] + acc[i, 2] * acc[i, 2])
        ring[r, 7] = math.sqrt(gyro[i, 0] * gyro[i, 0] + gyro[i, 1] * gyro[i, 1] + gyro[i, 2] * gyro[i, 2])
        still = False
        if c + 1 >= window:
            a_mean, a_std, g_mean, g_std = _window_mean_std(ring, window)
            still = (a_std < acc_std and abs(a_mean - gravity) < acc_tol and g_std < gyro_std
                     and g_mean < gyro_mean_max)
        if still:
            ist[_I_STATIC_RUN] += 1
        else:
            ist[_I_STATIC_RUN] = 0
        held = ist[_I_STATIC_RUN] >= n_hold
        if held:
            if ist[_I_HELD_PREV] == 0:
                # a static run starts: its means start at the window of its first sample
                for a in range(6):
                    s = 0.0
                    for q in range(window):
                        s += ring[(r + 1 + q) % window, a]
                    run_sum[a] = s
                ist[_I_RUN_N] = window
            else:
                for a in range(6):
                    run_sum[a] += ring[r, a]
                ist[_I_RUN_N] += 1
        ist[_I_HELD_PREV] = 1 if held else 0
        out_t[o] = ti
        out_dt[o] = dt
        out_static[o] = held
        nrun = ist[_I_RUN_N] if held else 0
        out_run_n[o] = nrun
        for a in range(3):
            out_gyro[o, a] = gyro[i, a]
            out_acc[o, a] = acc[i, a]
            out_run_gyro[o, a] = run_sum[a] / nrun if held else math.nan
            out_run_acc[o, a] = run_sum[3 + a] / nrun if held else math.nan
        o += 1
    return o


# ---------------------------------------------------------------------------
class InsRunStats:
    """Counts of a :func:`run_ins` run (all plain numbers, :meth:`as_dict` for run.json)."""

    FIELDS = ("imu_samples", "stale_skipped", "time_not_increasing", "time_jumps", "max_step_s",
              "median_step_s", "fixes", "fixes_in_outages", "fixes_unusable", "fixes_before_start",
              "position_updates", "velocity_updates", "gate_rejections", "resets", "heading_init_t_s",
              "nhc_updates", "zupt_updates", "zaru_updates", "constraint_rejections", "static_alignments",
              "smoother_epochs", "init_t_s")

    def __init__(self):
        for f in self.FIELDS:
            setattr(self, f, 0)
        self.heading_init_t_s = None
        self.init_t_s = None
        self.max_step_s = 0.0
        self.median_step_s = None
        self.rejected_by_reason = {}

    def as_dict(self):
        d = {f: getattr(self, f) for f in self.FIELDS}
        d["rejected_by_reason"] = dict(self.rejected_by_reason)
        return d


class InsRunResult:
    """``columns`` (solution CSV columns, forward), ``smoothed`` (columns at the smoother epochs, or
    None), ``stats`` (:class:`InsRunStats`), ``filter`` (the :class:`Ins15Filter` at the end)."""

    def __init__(self, columns, smoothed, stats, filt):
        self.columns = columns
        self.smoothed = smoothed
        self.stats = stats
        self.filter = filt

    def nav_solutions(self, smoothed=False):
        """The forward (or smoothed) rows as :class:`hybridnav.sensors.records.NavSolution` records."""
        from hybridnav.core.constants import deg_to_rad
        from hybridnav.sensors.records import NavSolution

        c = self.smoothed if smoothed else self.columns
        if c is None:
            raise InsPipelineError("nav_solutions(smoothed=True): the run was made without smooth=True")
        name = self.filter.name + ("_smoothed" if smoothed else "")
        keys = ("t_s", "lat_deg", "lon_deg", "alt_hae_m", "vel_north_mps", "vel_east_mps", "vel_down_mps",
                "sigma_north_m", "sigma_east_m", "sigma_down_m")
        cols = {k: c[k].tolist() for k in keys}
        ang = {k: deg_to_rad(c[k + "_deg"]).tolist() for k in ("roll", "pitch", "yaw")}
        upd = (c["update"] > 0).tolist()
        return [NavSolution(**{k: cols[k][i] for k in keys}, roll_rad=ang["roll"][i], pitch_rad=ang["pitch"][i],
                            yaw_rad=ang["yaw"][i], update=upd[i], source=name) for i in range(len(upd))]


def _columns_from_rows(t, rows, update):
    return {
        "t_s": t, "lat_deg": rad_to_deg(rows[:, 0]), "lon_deg": rad_to_deg(rows[:, 1]), "alt_hae_m": rows[:, 2],
        "vel_north_mps": rows[:, 3], "vel_east_mps": rows[:, 4], "vel_down_mps": rows[:, 5],
        "roll_deg": rad_to_deg(rows[:, 6]), "pitch_deg": rad_to_deg(rows[:, 7]), "yaw_deg": rad_to_deg(rows[:, 8]),
        "update": update.astype(float),
        "sigma_north_m": rows[:, 9], "sigma_east_m": rows[:, 10], "sigma_down_m": rows[:, 11],
        "acc_north_mps2": np.full(len(t), np.nan), "acc_east_mps2": np.full(len(t), np.nan),
    }


def _smoothed_columns(sm):
    t = sm["t_s"]
    ok = np.isfinite(t)
    # one row per time (updates at one time share an epoch; the last row of a time wins)
    t = t[ok]
    keep = np.ones(len(t), dtype=bool)
    keep[:-1] = np.diff(t) > 0
    s = {key: (v[ok][keep] if hasattr(v, "__len__") else v) for key, v in sm["smoothed"].items()}
    t = t[keep]
    e = s["euler_rad"]
    return {
        "t_s": t, "lat_deg": s["lat_deg"], "lon_deg": s["lon_deg"], "alt_hae_m": s["alt_hae_m"],
        "vel_north_mps": s["vel_n_mps"][:, 0], "vel_east_mps": s["vel_n_mps"][:, 1],
        "vel_down_mps": s["vel_n_mps"][:, 2],
        "roll_deg": rad_to_deg(e[:, 0]), "pitch_deg": rad_to_deg(e[:, 1]), "yaw_deg": rad_to_deg(e[:, 2]),
        "update": np.zeros(len(t)),
        "sigma_north_m": s["sigma_pos_ned_m"][:, 0], "sigma_east_m": s["sigma_pos_ned_m"][:, 1],
        "sigma_down_m": s["sigma_pos_ned_m"][:, 2],
        "acc_north_mps2": np.full(len(t), np.nan), "acc_east_mps2": np.full(len(t), np.nan),
    }


_ENGINES = ("auto", "host")


class InsRun:
    """The strapdown INS/GNSS run of :func:`run_ins` over an IMU stream pushed in chunks (module docstring).

    Parameters
    ----------
    gnss : GnssColumns
        All the fixes (held whole: a few per second).
    options : InsOptions, optional
    outages : sequence of (start_s, end_s)
        POSIX windows in which fixes are withheld.
    rate_hz : float, optional
        IMU rate: the median step ``1 / rate_hz`` sets the time-jump limit, the detector hold, the
        constraint grid and the ZARU sigma.  None: the median step of the first push's finite
        times (:func:`run_ins` pushes the whole log: its median); that push needs 2 samples.
    engine : str
        "auto": once the heading is aligned (and without ``smooth``) the rest runs in compiled code
        (:func:`hybridnav.core.ins15_run.ins15_run_aligned`); "host": the Python event loop
        throughout (the reference the compiled path is tested against).

    n_samples : int, optional
        IMU rows the stream will have (at most): with ``smooth`` it bounds the smoother history
        (:attr:`smoother_epochs_bound`, :attr:`smoother_bytes_needed`).
    smoother_dir : str or Path, optional
        With ``smooth``: keep the history in disk-backed ``np.memmap`` files there
        (``<dir>/<name>.<array>.npy``), sized from the bound (needs ``n_samples``).
    smoother_memory_limit_bytes : int, optional
        With ``smooth`` and ``n_samples``: above this bound the history goes to memmap files
        (in ``smoother_dir``, else in a temporary folder removed by :meth:`finish`).

    :meth:`push` returns the solution columns of the rows it completed (``_columns_from_rows``
    keys; no rows before the filter initialises); :meth:`finish` the :class:`InsRunResult` with
    the stats (and the smoothed columns with ``smooth``; its ``columns`` is None).  Working
    memory is a fixed state plus the current chunk (and the smoother history with ``smooth``).

    Smoother epochs (:class:`hybridnav.fusion.ins.Ins15Filter`) open at the initialisation, at
    an update at a new time and when ``smoother_interval_s`` has passed at the end of a
    propagation; updates and the end-of-propagation bookkeeping happen only at event samples
    (a fix due or a constraint-grid sample), where both share the sample's time, and once more
    after the last sample.  Hence at most ``fixes + (n_samples - 1) // step + 3`` epochs.
    """

    def __init__(self, gnss, options=None, outages=(), rate_hz=None, engine="auto", n_samples=None,
                 smoother_dir=None, smoother_memory_limit_bytes=None):
        if engine not in _ENGINES:
            raise InsPipelineError("InsRun: engine must be one of %s, got %r" % (", ".join(_ENGINES), engine))
        if rate_hz is not None and not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
            raise InsPipelineError("InsRun: rate_hz must be None or a number > 0, got %r" % (rate_hz,))
        opt = InsOptions() if options is None else options
        self.options = opt
        self.engine = engine
        self._rate_given = rate_hz
        st = self.stats = InsRunStats()
        # --- GNSS: usable fixes by measurement time, outages withheld ("before start" at the first sample)
        sig_pos = gnss.position_sigmas(opt.sigma_down_default_m)
        t_meas = gnss.t_s - opt.gnss_delay_s
        usable = (np.isfinite(gnss.lat_deg) & np.isfinite(gnss.lon_deg) & np.isfinite(gnss.alt_hae_m)
                  & np.all(np.isfinite(sig_pos), axis=1))
        st.fixes = len(gnss)
        st.fixes_unusable = int(np.sum(~usable))
        in_out = np.zeros(len(gnss), dtype=bool)
        for a, b in outages:
            in_out |= (t_meas >= a) & (t_meas < b)
        st.fixes_in_outages = int(np.sum(in_out & usable))
        ids = np.flatnonzero(usable & ~in_out)
        sig_vel = np.where(np.isfinite(gnss.sigma_vel_ned_mps), gnss.sigma_vel_ned_mps, opt.vel_sigma_default_mps)
        self._fix_t = np.ascontiguousarray(t_meas[ids])
        self._fix_geo = np.ascontiguousarray(np.column_stack([gnss.lat_deg[ids], gnss.lon_deg[ids],
                                                              gnss.alt_hae_m[ids]]).reshape(-1, 3))
        self._fix_vel = np.ascontiguousarray(gnss.vel_ned_mps[ids].reshape(-1, 3))
        self._fix_sig_pos = np.ascontiguousarray(np.maximum(sig_pos[ids], opt.fix_sigma_floor_m).reshape(-1, 3))
        self._fix_sig_vel = np.ascontiguousarray(np.maximum(sig_vel[ids], opt.vel_sigma_floor_mps).reshape(-1, 3))
        self._fp = None  # next fix (set at the first kept sample: fixes before it are skipped)
        # --- smoother history: bound and storage (planned once the grid step is known)
        if n_samples is not None and (int(n_samples) != n_samples or n_samples < 0):
            raise InsPipelineError("InsRun: n_samples must be an integer >= 0, got %r" % (n_samples,))
        if opt.smooth and smoother_dir is not None and n_samples is None:
            raise InsPipelineError("InsRun: smoother_dir needs n_samples (the history is sized from its bound)")
        self._n_fixes_used = len(ids)
        self._n_samples = None if n_samples is None else int(n_samples)
        self._smoother_dir = smoother_dir
        self._smoother_limit = smoother_memory_limit_bytes
        self.smoother_epochs_bound = None
        self.smoother_bytes_needed = None
        self._tmpdir = None
        # --- filter
        self.f = Ins15Filter(opt.noise, gate_chi2_prob=opt.gate_chi2_prob, reacquire_after=opt.reacquire_after,
                             heading_speed_mps=opt.heading_speed_mps, smoother=opt.smooth,
                             smoother_interval_s=opt.smoother_interval_s, smoother_capacity=8192,
                             smoother_path=None, name=opt.name)
        if opt.smooth and rate_hz is not None:
            self._plan_smoother(max(1, int(round(opt.constraint_interval_s / (1.0 / float(rate_hz))))))
        self._det = opt.detector()
        W = self._det.window
        self._fst = np.zeros(_F_SIZE)
        self._ist = np.zeros(_I_SIZE, dtype=np.int64)
        self._ring = np.zeros((W, _RING_COLS))
        self._run_sum = np.zeros(6)
        # the last W - 1 kept samples (the windows reach back over them)
        self._tail_t = np.zeros(0)
        self._tail_gyro = np.zeros((0, 3))
        self._tail_acc = np.zeros((0, 3))
        self._med = None
        self.initialised = False
        self._i0 = None  # global (kept-sample) index of the initialisation
        self._last_event = -1  # global index of the last event sample
        self._n_last = -1  # global index of the last kept sample
        self._t_first = None
        self._finished = False
        self._gate = np.zeros(7)
        for m in range(1, 7):
            self._gate[m] = self.f._gate_threshold(m)
        self._c_vb = np.eye(3).ravel()
        self._lever = np.array(opt.lever_arm_b_m, dtype=float)
        self._counts = np.zeros(ir.CNT_SIZE, dtype=np.int64)
        self._t_last = np.full(ir.TL_SIZE, np.nan)
        self._pending = np.zeros(2, dtype=np.int64)

    # ------------------------------------------------------------------
    def _plan_smoother(self, step):
        """With ``smooth`` and ``n_samples``: the bound on the epochs (class docstring) and its storage."""
        if not self.options.smooth or self._n_samples is None or self.smoother_epochs_bound is not None:
            return
        self.smoother_epochs_bound = self._n_fixes_used + max(self._n_samples - 1, 0) // step + 3
        n = self.f.n
        # per epoch: t, the nominal state, Pp, Pf and phi (n x n each), u (n)
        self.smoother_bytes_needed = self.smoother_epochs_bound * 8 * (1 + k.NOM_SIZE + 3 * n * n + n)
        directory = self._smoother_dir
        if directory is None and self._smoother_limit is not None and self.smoother_bytes_needed > self._smoother_limit:
            import tempfile

            self._tmpdir = tempfile.TemporaryDirectory(prefix="hybridnav-smoother-")
            directory = self._tmpdir.name
        path = None
        if directory is not None:
            import os

            path = os.path.join(str(directory), self.options.name)
        self.f.allocate_smoother(max(self.smoother_epochs_bound, 2), path)

    def _set_rate(self, t):
        if self._rate_given is not None:
            med = 1.0 / float(self._rate_given)
        else:
            tf = t[np.isfinite(t)]
            if len(tf) < 2:
                raise InsPipelineError("InsRun.push: the first push needs two finite IMU times to take the "
                                       "median step (or give rate_hz)")
            med = float(np.median(np.diff(tf)))
        opt = self.options
        self._med = med
        self.stats.median_step_s = med
        self._fst[_F_STEP_LIMIT] = opt.jump_factor * med
        self._n_hold = max(1, int(round(opt.static_hold_s / med)))
        self._step = max(1, int(round(opt.constraint_interval_s / med)))
        self._rate_hz = 1.0 / med
        # ZARU: the window-mean gyro of successive (overlapping) windows is not independent; one
        # update per constraint interval carries the information of that interval's samples only:
        # sigma = ARW sqrt(rate / step) (the white-noise mean of `step` samples)
        self._zaru_sigma = (opt.zaru_sigma_radps if opt.zaru_sigma_radps is not None
                            else opt.noise.gyro_arw_radps_rthz * math.sqrt(self._rate_hz / self._step))
        self._icfg = np.zeros(ir.IC_SIZE, dtype=np.int64)
        self._icfg[ir.IC_STEP] = self._step
        self._icfg[ir.IC_WINDOW] = self._det.window
        self._icfg[ir.IC_USE_VEL] = 1 if opt.use_gnss_velocity else 0
        self._icfg[ir.IC_NHC] = 1 if opt.nhc else 0
        self._icfg[ir.IC_ZUPT] = 1 if opt.zupt else 0
        self._icfg[ir.IC_ZARU] = 1 if opt.zaru else 0
        self._icfg[ir.IC_REACQUIRE] = 1 if opt.reacquire_after > 0 else 0
        self._fcfg = np.zeros(ir.FC_SIZE)
        self._fcfg[ir.FC_REANCHOR_M] = self.f.reanchor_m
        self._fcfg[ir.FC_STATIC_MAX_MPS] = opt.static_max_speed_mps
        nhc_sig = opt.nhc_sigma_mps if np.ndim(opt.nhc_sigma_mps) else (opt.nhc_sigma_mps, opt.nhc_sigma_mps)
        self._fcfg[ir.FC_NHC_LATERAL_MPS] = float(nhc_sig[0])
        self._fcfg[ir.FC_NHC_VERTICAL_MPS] = float(nhc_sig[1])
        self._fcfg[ir.FC_ZUPT_MPS] = opt.zupt_sigma_mps
        self._fcfg[ir.FC_ZARU_RADPS] = self._zaru_sigma
        self._plan_smoother(self._step)

    def push(self, t_s, gyro_radps, acc_mps2, stale=None):
        """Process the next IMU samples (chunk of any size); returns the solution columns of the rows completed.

        ``t_s`` (n,) POSIX on the GNSS clock, ``gyro_radps`` and ``acc_mps2`` (n, 3) in vehicle
        axes, ``stale`` (n,) bool or None (repeated readings, not used as measurements).
        """
        if self._finished:
            raise InsPipelineError("InsRun.push: the run is finished")
        t_in = np.ascontiguousarray(t_s, dtype=float)
        gyro_in = np.ascontiguousarray(gyro_radps, dtype=float)
        acc_in = np.ascontiguousarray(acc_mps2, dtype=float)
        n_in = len(t_in)
        if t_in.ndim != 1 or gyro_in.shape != (n_in, 3) or acc_in.shape != (n_in, 3):
            raise InsPipelineError("run_ins: imu_t_s must be (N,) and gyro_radps, acc_mps2 (N, 3); got %s, %s, %s"
                                   % (t_in.shape, gyro_in.shape, acc_in.shape))
        if stale is None:
            stale_in = np.zeros(n_in, dtype=np.bool_)
            use_stale = False
        else:
            stale_in = np.ascontiguousarray(stale, dtype=np.bool_)
            if stale_in.shape != (n_in,):
                raise InsPipelineError("run_ins: stale must be (N,) bool like imu_t_s")
            use_stale = True
        if n_in == 0:
            return _columns_from_rows(np.zeros(0), np.zeros((0, 12)), np.zeros(0, dtype=bool))
        if self._med is None:
            self._set_rate(t_in)
        det = self._det
        nt = len(self._tail_t)
        cap = nt + n_in
        t = np.empty(cap)
        gyro = np.empty((cap, 3))
        acc = np.empty((cap, 3))
        t[:nt] = self._tail_t
        gyro[:nt] = self._tail_gyro
        acc[:nt] = self._tail_acc
        dt = np.zeros(cap)
        static = np.zeros(cap, dtype=np.bool_)
        run_acc = np.full((cap, 3), np.nan)
        run_gyro = np.full((cap, 3), np.nan)
        run_n = np.zeros(cap, dtype=np.int64)
        kept_before = int(self._ist[_I_KEPT])
        N = _preprocess(t_in, gyro_in, acc_in, stale_in, use_stale, det.window, self._n_hold, det.acc_std_mps2,
                        det.acc_mean_tol_mps2, det.gravity_mps2, det.gyro_std_radps, det.gyro_mean_max_radps,
                        self._fst, self._ist, self._ring, self._run_sum, t, gyro, acc, dt, static, run_acc,
                        run_gyro, run_n, nt)
        self._base = kept_before - nt  # global index of buffer row 0
        lo = nt
        if N > lo and self._t_first is None:
            self._t_first = float(t[lo])
            # fixes measured before the first IMU sample are not used
            self._fp = int(np.searchsorted(self._fix_t, self._t_first, side="left"))
            self.stats.fixes_before_start = self._fp
        self._buf = (t, gyro, acc, dt, static, run_acc, run_gyro, run_n)
        rows = np.full((N, 12), np.nan)
        update = np.zeros(N, dtype=np.bool_)
        out_lo = N
        if N > lo:
            out_lo = self._filter(lo, N, rows, update)
            self._n_last = self._base + N - 1
        # keep the last W - 1 kept samples for the windows of the next push
        keep = min(det.window - 1, N)
        self._tail_t = t[N - keep:N].copy()
        self._tail_gyro = gyro[N - keep:N].copy()
        self._tail_acc = acc[N - keep:N].copy()
        self._buf = None
        return _columns_from_rows(t[out_lo:N], rows[out_lo:N], update[out_lo:N])

    # ------------------------------------------------------------------
    def _filter(self, lo, N, rows, update):
        """Run the filter over buffer rows ``lo <= e < N``; returns the first row to output."""
        t, gyro, acc = self._buf[0], self._buf[1], self._buf[2]
        f = self.f
        out_lo = lo
        fix_t = self._fix_t
        nf = len(fix_t)
        if not self.initialised:
            if self._fp >= nf or fix_t[self._fp] > t[N - 1]:
                return N  # no fix due yet: no rows
            i0 = lo + int(np.searchsorted(t[lo:N], fix_t[self._fp], side="left"))
            self._initialise(i0, rows)
            out_lo = i0
            self._event(i0, rows, update, propagate=False)
            cur = i0 + 1
        else:
            cur = lo
        step = self._step
        grid_off = (self._base - self._i0) % step
        compiled = self.engine == "auto" and not self.options.smooth
        while cur < N:
            if compiled and f.heading_aligned:
                self._run_compiled(cur, N, grid_off, rows, update)
                return out_lo
            e_grid = cur + (-(cur + grid_off)) % step
            e_fix = N
            if self._fp < nf:
                e_fix = cur + int(np.searchsorted(t[cur:N], fix_t[self._fp], side="left"))
            e = min(e_grid, e_fix)
            if e >= N:
                break
            self._event(e, rows, update, propagate=True, cur=cur)
            cur = e + 1
        if cur < N:
            # the chunk's last samples before the next event (the event's bookkeeping comes with it)
            self._propagate(cur, N, rows)
        return out_lo

    def _propagate(self, k0, k1, rows):
        t, gyro, acc, dt = self._buf[0], self._buf[1], self._buf[2], self._buf[3]
        f = self.f
        f._before_propagate()
        st, bad = ir.propagate_recording(f._nom, f._P, f.n, gyro, acc, dt, k0, k1, f._prm, f._phi,
                                         1 if self.options.smooth else 0, f._work, rows)
        if st != 0:
            raise InsPipelineError("run_ins: propagation failed at IMU sample t_s %.3f (kernel status %d)"
                                   % (t[bad], st))
        f._last_gyro[:] = gyro[k1 - 1]
        f.t_s = float(t[k1 - 1])

    def _initialise(self, i0, rows):
        """Start at the first fix due: position, the fix velocity or zero, levelled from the window-mean acc."""
        t, acc = self._buf[0], self._buf[2]
        opt = self.options
        f = self.f
        j0 = self._fp
        W = self._det.window
        a0, a1, a2 = ir.window_mean3(acc, max(0, i0 - W + 1), i0 + 1)
        roll0, pitch0 = k.level_from_accel(a0, a1, a2)
        v = self._fix_vel[j0]
        v0 = v if np.all(np.isfinite(v)) else (0.0, 0.0, 0.0)
        geo = self._fix_geo[j0]
        f.initialise(t[i0], geo[0], geo[1], geo[2], vel_n_mps=v0, roll_rad=roll0, pitch_rad=pitch0,
                     sigma_pos_m=max(float(np.max(self._fix_sig_pos[j0])), 1.0), sigma_vel_mps=1.0)
        self.stats.init_t_s = float(t[i0])
        self.initialised = True
        self._i0 = self._base + i0
        ir.record_row(f._nom, f._P, f.n, rows, i0)

    def _count(self, res):
        stats = self.stats
        if res.status == "rejected":
            stats.gate_rejections += 1
        elif res.status == "reset":
            stats.resets += 1
        elif res.status == "heading_init" and stats.heading_init_t_s is None:
            stats.heading_init_t_s = float(self.f.t_s)
        elif not res.accepted and res.status != "unaligned":
            stats.rejected_by_reason[res.status] = stats.rejected_by_reason.get(res.status, 0) + 1

    def _event(self, e, rows, update, propagate, cur=None):
        """The host path at an event sample: propagate up to ``e``, the fixes due, the grid constraint."""
        t, gyro, acc, dt, static, run_acc, run_gyro, run_n = self._buf
        f = self.f
        opt = self.options
        stats = self.stats
        if propagate:
            self._propagate(cur, e + 1, rows)
            # the filter's own smoother-epoch and re-anchor bookkeeping (as Ins15Filter.propagate_batch)
            f._after_propagate(float(t[e]))
        self._last_event = self._base + e
        changed = False
        la = opt.lever_arm_b_m
        fix_t = self._fix_t
        while self._fp < len(fix_t) and fix_t[self._fp] <= t[e]:
            j = self._fp
            self._fp += 1
            # the fix is applied at the first sample at or after its measurement time, up to one
            # IMU period later: carry it over that interval with its own velocity (or the filter's)
            vel = self._fix_vel[j]
            vel_ok = bool(np.all(np.isfinite(vel)))
            v_fix = vel if vel_ok else f.velocity_ned_mps()
            geo = self._fix_geo[j]
            lat_f, lon_f, alt_f = _shift_geodetic(geo[0], geo[1], geo[2], v_fix, float(t[e] - fix_t[j]))
            res = f.update(GnssPosition(lat_f, lon_f, alt_f, self._fix_sig_pos[j], la))
            self._count(res)
            if res.accepted:
                stats.position_updates += 1
                update[e] = True
            changed = True
            if opt.use_gnss_velocity and vel_ok:
                res = f.update(GnssVelocity(vel, self._fix_sig_vel[j], la))
                self._count(res)
                if res.accepted:
                    stats.velocity_updates += 1
        # constraints on the grid
        if (self._base + e - self._i0) % self._step == 0 and self._base + e > self._i0:
            v_est = f._nom[k.NOM_VEL:k.NOM_VEL + 2]
            kind = ir.constraint_kind(bool(static[e]), v_est[0], v_est[1], opt.static_max_speed_mps)
            if kind == ir.CONSTRAINT_STATIC:
                if not f.heading_aligned:
                    f.align_static(run_acc[e], run_gyro[e], n_samples=int(run_n[e]), rate_hz=self._rate_hz)
                    stats.static_alignments += 1
                    changed = True
                if opt.zupt:
                    res = f.update(ZeroVelocity(opt.zupt_sigma_mps))
                    stats.zupt_updates += res.status == "ok"
                    stats.constraint_rejections += res.status == "rejected"
                    changed = True
                if opt.zaru and f.heading_aligned:
                    gmean = ir.window_mean3(gyro, max(e + 1 - self._det.window, 0), e + 1)
                    res = f.update(ZeroAngularRate(gmean, self._zaru_sigma))
                    stats.zaru_updates += res.status == "ok"
                    stats.constraint_rejections += res.status == "rejected"
                    changed = True
            elif opt.nhc and f.heading_aligned:
                res = f.update(NonHolonomic(None, opt.nhc_sigma_mps))
                stats.nhc_updates += res.status == "ok"
                stats.constraint_rejections += res.status == "rejected"
                changed = True
        if changed:
            ir.record_row(f._nom, f._P, f.n, rows, e)

    # ------------------------------------------------------------------
    def _run_compiled(self, cur, N, grid_off, rows, update):
        """The aligned rest of the buffer in :func:`hybridnav.core.ins15_run.ins15_run_aligned`."""
        t, gyro, acc, dt, static = self._buf[:5]
        f = self.f
        stats = self.stats
        self._icfg[ir.IC_GRID_OFF] = grid_off
        counts = self._counts
        counts[:] = 0
        counts[ir.CNT_LAST_EVENT] = -1
        kinds = (("gnss_position", ir.TL_POS), ("gnss_velocity", ir.TL_VEL), ("nhc", ir.TL_NHC),
                 ("zupt", ir.TL_ZUPT), ("zaru", ir.TL_ZARU))
        pend_kinds = ("gnss_position", "gnss_velocity")

        def to_kernel():
            for kind, slot in kinds:
                v = f._t_last_accept.get(kind)
                self._t_last[slot] = np.nan if v is None else v
            for i, kind in enumerate(pend_kinds):
                self._pending[i] = 1 if f._pending.get(kind) else 0

        def from_kernel(e_last):
            for kind, slot in kinds:
                if not math.isnan(self._t_last[slot]):
                    f._t_last_accept[kind] = float(self._t_last[slot])
            for i, kind in enumerate(pend_kinds):
                if self._pending[i] == 0:
                    f._pending.pop(kind, None)
            f._last_gyro[:] = gyro[e_last]
            f.t_s = float(t[e_last])

        to_kernel()
        part = 0
        kk = cur
        while True:
            ev, st, kk, j, part = ir.ins15_run_aligned(
                f._nom, f._P, f.n, t, gyro, acc, dt, static, kk, N, part, self._fp,
                self._fix_t, self._fix_geo, self._fix_vel, self._fix_sig_pos, self._fix_sig_vel,
                self._lever, self._c_vb, f._prm, self._gate, self._icfg, self._fcfg,
                f._phi, f._work, f._dx, f._z, f._H, f._R, f._uwork,
                rows, update, counts, self._t_last, self._pending)
            self._fp = j
            if ev == ir.EVENT_DONE:
                from_kernel(N - 1)
                break
            if ev == ir.EVENT_PROPAGATE_REJECTED:
                self._fold_counts(counts)
                raise InsPipelineError("run_ins: propagation failed at IMU sample t_s %.3f (kernel status %d)"
                                       % (t[kk], st))
            # a gate-rejected GNSS fix: the wrapper's re-acquisition reads it from f._z / f._R (m = 3);
            # the model classes carry the kind and reset block it needs
            from_kernel(kk)
            model = GnssPosition if ev == ir.EVENT_GNSS_POS_REJECTED else GnssVelocity
            if f._reacquire(model, 3, f.t_s):
                stats.resets += 1
                f._updated = True
                if model is GnssPosition:
                    stats.position_updates += 1
                    update[kk] = True
                else:
                    stats.velocity_updates += 1
            else:
                stats.gate_rejections += 1
            to_kernel()
        self._fold_counts(counts)

    def _fold_counts(self, counts):
        f = self.f
        stats = self.stats
        stats.position_updates += int(counts[ir.CNT_POS])
        stats.velocity_updates += int(counts[ir.CNT_VEL])
        stats.gate_rejections += int(counts[ir.CNT_GATE])
        stats.nhc_updates += int(counts[ir.CNT_NHC])
        stats.zupt_updates += int(counts[ir.CNT_ZUPT])
        stats.zaru_updates += int(counts[ir.CNT_ZARU])
        stats.constraint_rejections += int(counts[ir.CNT_CONS_REJ])
        f.n_reanchors += int(counts[ir.CNT_REANCHOR])
        if counts[ir.CNT_LAST_EVENT] >= 0:
            self._last_event = self._base + int(counts[ir.CNT_LAST_EVENT])
        for code, reason in _EKF_STATUS.items():
            if code == ekf.STATUS_OK:
                continue
            c = int(counts[ir.CNT_FAIL_ALL + code])
            if c:
                f.rejected[reason] = f.rejected.get(reason, 0) + c
                f._updated = True
            c = int(counts[ir.CNT_FAIL_GNSS + code])
            if c:
                stats.rejected_by_reason[reason] = stats.rejected_by_reason.get(reason, 0) + c
        if counts[ir.CNT_POS] or counts[ir.CNT_VEL] or counts[ir.CNT_NHC] or counts[ir.CNT_ZUPT] or counts[ir.CNT_ZARU]:
            f._updated = True

    # ------------------------------------------------------------------
    def finish(self):
        """End of the stream: the last bookkeeping, the stats, and the smoothed solution with ``smooth``.

        Returns
        -------
        InsRunResult
            ``columns`` None (the pushes returned them), ``smoothed``, ``stats``, ``filter``.

        Raises
        ------
        InsPipelineError
            Fewer than two usable IMU samples, or no usable GNSS fix inside the IMU record.
        """
        if self._finished:
            raise InsPipelineError("InsRun.finish: called twice")
        self._finished = True
        f = self.f
        stats = self.stats
        ist = self._ist
        stats.imu_samples = int(ist[_I_RAW])
        stats.rejected_by_reason["nonfinite"] = stats.rejected_by_reason.get("nonfinite", 0) + int(ist[_I_NONFINITE])
        stats.stale_skipped = int(ist[_I_STALE])
        stats.time_not_increasing = int(ist[_I_BACK])
        stats.time_jumps = int(ist[_I_JUMPS])
        stats.max_step_s = float(self._fst[_F_MAX_STEP])
        if ist[_I_KEPT] < 2:
            raise InsPipelineError("run_ins: fewer than two usable IMU samples")
        if not self.initialised:
            raise InsPipelineError("run_ins: no usable GNSS fix inside the IMU record (%.3f .. %.3f)"
                                   % (self._t_first, self._fst[_F_T_LAST]))
        if self._n_last != self._last_event:
            # the last samples after the last event: the filter's end-of-propagation bookkeeping
            f._after_propagate(float(self._fst[_F_T_LAST]))
        for reason, c in f.rejected.items():
            if reason not in ("rejected", "unaligned"):
                stats.rejected_by_reason[reason] = stats.rejected_by_reason.get(reason, 0) + c
        smoothed = None
        if self.options.smooth:
            sm = f.smooth()
            stats.smoother_epochs = int(len(sm["t_s"]))
            smoothed = _smoothed_columns(sm)
            if self._tmpdir is not None:
                self._tmpdir.cleanup()  # the mapped history stays readable until the filter goes
        return InsRunResult(None, smoothed, stats, f)


def run_ins(imu_t_s, gyro_radps, acc_mps2, gnss, options=None, outages=(), stale=None, rate_hz=None, engine="auto",
            smoother_dir=None, smoother_memory_limit_bytes=None):
    """Run the strapdown INS/GNSS filter over a whole log (module docstring): one :class:`InsRun`, one push.

    Parameters
    ----------
    imu_t_s : array_like (N,)
        IMU sample times, POSIX UTC [s] on the GNSS clock (time offset applied).
    gyro_radps, acc_mps2 : array_like (N, 3)
        Angular rate [rad/s] and specific force [m/s^2] in vehicle axes (forward-right-down).
    gnss : GnssColumns
    options : InsOptions, optional
    outages : sequence of (start_s, end_s)
        POSIX windows in which fixes are withheld.
    stale : array_like of bool (N,), optional
        Repeated readings, not used as measurements (time kept).
    rate_hz : float, optional
        IMU rate (:class:`InsRun`); None: the median step of the log.
    engine : str
        "auto" (compiled once aligned) or "host" (:class:`InsRun`).
    smoother_dir, smoother_memory_limit_bytes : optional
        Disk-backed smoother history (:class:`InsRun`; sized from the log's length).

    Returns
    -------
    InsRunResult

    Raises
    ------
    InsPipelineError
        Shapes, no usable fix, a kernel failure (with the sample time).
    """
    t = np.asarray(imu_t_s, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        g = np.asarray(gyro_radps)
        a = np.asarray(acc_mps2)
        if t.ndim != 1 or g.shape != (len(t), 3) or a.shape != (len(t), 3):
            raise InsPipelineError("run_ins: imu_t_s must be (N,) and gyro_radps, acc_mps2 (N, 3); got %s, %s, %s"
                                   % (t.shape, g.shape, a.shape))
        raise InsPipelineError("run_ins: fewer than two usable IMU samples")
    r = InsRun(gnss, options, outages, rate_hz=rate_hz, engine=engine, n_samples=len(t), smoother_dir=smoother_dir,
               smoother_memory_limit_bytes=smoother_memory_limit_bytes)
    columns = r.push(t, gyro_radps, acc_mps2, stale)
    res = r.finish()
    res.columns = columns
    return res


__all__ = ["GnssColumns", "InsOptions", "InsPipelineError", "InsRun", "InsRunResult", "InsRunStats",
           "outage_schedule", "run_ins", "stationary_mask", "vehicle_noise"]
