"""The 15/17/21/23-state error-state strapdown INS as a host object: :class:`Ins15Filter`, its noise figures.

The filter interface of :mod:`hybridnav.fusion.filters` (``initialise``, ``predict(sample)``,
``update(measurement)``, ``state``, ``covariance``, ``solution``) over the filter steps of
:mod:`hybridnav.core.ins15_filter` (the same the pipeline's compiled loop calls); measurement
models are the objects of :mod:`hybridnav.fusion.measurements` (a new one never edits the
filter).  The filter owns every buffer (allocated once), holds the origin of the curvilinear
position offset in double precision and re-anchors it, converts degrees at the edge, keeps the
alignment state (the heading unknown until :meth:`Ins15Filter.set_heading`, a GNSS velocity
above the heading speed or an attitude measurement with a yaw), the re-acquisition after an
outage (module docstring of :mod:`hybridnav.core.ins15_filter`) and, with ``smooth``, the
Rauch-Tung-Striebel history (in memory, or in ``np.memmap`` files).  Conventions in
:mod:`hybridnav`.
"""

import math

import numpy as np

from hybridnav.core import ekf
from hybridnav.core import ins15 as k
from hybridnav.core import ins15_filter as f
from hybridnav.core.constants import STANDARD_GRAVITY_MPS2, deg_to_rad, degps_to_radps, max_odometer_delay_s, rad_to_deg
from hybridnav.core.frames import curvilinear_offset_from_geodetic
from hybridnav.core.rotation import euler_from_quat
from hybridnav.core.smoother import rts_backward_step, rts_work_size
from hybridnav.core.status import STATUS_OK, status_name
from hybridnav.core.stream import ROW_SIZE
from hybridnav.fusion.fixes import finite
from hybridnav.fusion.config import Ins15Config
from hybridnav.fusion.measurements import (
    AttitudeMeasurement,
    GnssFix,
    GnssPosition,
    GnssVelocity,
    Measurement,
    Odometer,
    UpdateResult,
)

MICRO_G_MPS2 = STANDARD_GRAVITY_MPS2 * 1e-6

_OUTCOMES = {f.OUT_OK: "ok", f.OUT_REJECTED: "rejected", f.OUT_RESET: "reset",
             f.OUT_RESET_UNALIGNED: "reset_unaligned", f.OUT_HEADING_INIT: "heading_init"}
#: Measurement kinds and their slot of "last accepted time" in the filter scalars.
KIND_SLOTS = {"gnss_position": f.KIND_POS, "gnss_velocity": f.KIND_VEL, "nhc": f.KIND_NHC, "zupt": f.KIND_ZUPT,
              "zaru": f.KIND_ZARU, "odometer": f.KIND_ODOMETER, "attitude": f.KIND_ATTITUDE}


class InsConfigError(ValueError):
    """A setting of :class:`Ins15Filter` or of its noise figures is out of its domain (named)."""


class InsStateError(RuntimeError):
    """The filter was used before :meth:`Ins15Filter.initialise`, or its smoother history is full."""


def _finite(name, value, positive=False, nonneg=False):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InsConfigError("%s: expected a number, got %r" % (name, value)) from None
    if not math.isfinite(value):
        raise InsConfigError("%s: expected a finite number, got %r" % (name, value))
    if positive and not value > 0.0:
        raise InsConfigError("%s: must be > 0, got %r" % (name, value))
    if nonneg and value < 0.0:
        raise InsConfigError("%s: must be >= 0, got %r" % (name, value))
    return value


def _nis_or_none(nis):
    """A kernel's NIS (-1: none computed) as an :class:`UpdateResult` field."""
    return float(nis) if nis >= 0.0 else None


# ---------------------------------------------------------------------------
# IMU noise figures
# ---------------------------------------------------------------------------
class ImuNoise:
    """IMU noise figures for the process noise, in documented SI units.

    Parameters
    ----------
    gyro_arw_radps_rthz : float
        Angle random walk: gyro white-noise density [rad/s/sqrt(Hz)].
    accel_vrw_mps2_rthz : float
        Velocity random walk: accelerometer white-noise density [m/s^2/sqrt(Hz)].
    gyro_bias_instability_radps, accel_bias_instability_mps2 : float
        In-run bias as a first-order Gauss-Markov process: its steady-state sigma ...
    gyro_bias_tau_s, accel_bias_tau_s : float
        ... and correlation time [s].
    gyro_bias_sigma0_radps, accel_bias_sigma0_mps2 : float
        Initial (turn-on) bias uncertainty, 1 sigma.
    gyro_scale_sigma0, accel_scale_sigma0 : float
        Initial scale-factor uncertainty [-] (21 states).
    gyro_scale_rw_rths, accel_scale_rw_rths : float
        Scale-factor random walk [1/sqrt(s)] (0: constant).
    gyro_arw_axes_radps_rthz : 3 floats or None, optional
        The gyro white-noise density per body axis x, y, z [rad/s/sqrt(Hz)] when the axes differ (a
        vehicle's vibration); default None (``gyro_arw_radps_rthz`` on every axis).  When given,
        ``gyro_arw_radps_rthz`` must be their largest (a bound for what reads one figure);
        the attitude's process noise (:data:`hybridnav.core.ins15.PRM_GYRO_ARW_EXTRA`), each gyro
        bias's sigma after the static alignment and each axis's default ZARU sigma are per axis
        (:meth:`gyro_arw_per_axis`).
    gyro_misalignment_rad, accel_misalignment_rad : float, optional
        Sigma of each cross-axis (misalignment) term of the triad [rad], not estimated; default
        0 (none).  The gyro's: a process noise on the attitude from the turn rate
        (:func:`hybridnav.core.ins15.misalignment_noise_b`); the accelerometer's: its gravity
        part, a bias on a level vehicle (:meth:`accel_turn_on_sigma_mps2`).
    """

    FIELDS = (
        "gyro_arw_radps_rthz", "accel_vrw_mps2_rthz",
        "gyro_bias_instability_radps", "gyro_bias_tau_s",
        "accel_bias_instability_mps2", "accel_bias_tau_s",
        "gyro_bias_sigma0_radps", "accel_bias_sigma0_mps2",
        "gyro_scale_sigma0", "accel_scale_sigma0",
        "gyro_scale_rw_rths", "accel_scale_rw_rths",
        "gyro_misalignment_rad", "accel_misalignment_rad",
    )
    #: fields that may be left out, with their value then
    OPTIONAL = {"gyro_misalignment_rad": 0.0, "accel_misalignment_rad": 0.0}

    def __init__(self, gyro_arw_axes_radps_rthz=None, **values):
        for name in self.FIELDS:
            if name not in values and name not in self.OPTIONAL:
                raise InsConfigError("ImuNoise: missing %s" % name)
            value = values.pop(name) if name in values else self.OPTIONAL[name]
            setattr(self, name, _finite("ImuNoise.%s" % name, value, nonneg=True))
        if gyro_arw_axes_radps_rthz is not None:
            axes = tuple(gyro_arw_axes_radps_rthz)
            if len(axes) != 3:
                raise InsConfigError("ImuNoise.gyro_arw_axes_radps_rthz: expected 3 densities (x, y, z), got %r"
                                     % (gyro_arw_axes_radps_rthz,))
            axes = tuple(_finite("ImuNoise.gyro_arw_axes_radps_rthz", v, positive=True) for v in axes)
            if self.gyro_arw_radps_rthz != max(axes):
                raise InsConfigError("ImuNoise: gyro_arw_radps_rthz (%r) must be the largest of "
                                     "gyro_arw_axes_radps_rthz %r" % (self.gyro_arw_radps_rthz, axes))
            gyro_arw_axes_radps_rthz = axes
        self.gyro_arw_axes_radps_rthz = gyro_arw_axes_radps_rthz
        if values:
            raise InsConfigError("ImuNoise has no field(s) %s" % ", ".join(sorted(values)))
        for name in ("gyro_bias_tau_s", "accel_bias_tau_s"):
            if not getattr(self, name) > 0.0:
                raise InsConfigError("ImuNoise.%s must be > 0" % name)

    def gyro_arw_per_axis(self):
        """The gyro white-noise density of each body axis x, y, z [rad/s/sqrt(Hz)]."""
        if self.gyro_arw_axes_radps_rthz is not None:
            return tuple(self.gyro_arw_axes_radps_rthz)
        return (self.gyro_arw_radps_rthz,) * 3

    @classmethod
    def from_error_model(cls, model):
        """From an object with the fields of :class:`hybridnav.sim.imu_errors.ImuErrorModel` (duck-typed)."""
        return cls(
            gyro_arw_radps_rthz=model.gyro_noise_density_radps_rthz,
            accel_vrw_mps2_rthz=model.accel_noise_density_mps2_rthz,
            gyro_bias_instability_radps=model.gyro_bias_instability_radps,
            gyro_bias_tau_s=model.bias_correlation_time_s,
            accel_bias_instability_mps2=model.accel_bias_instability_mps2,
            accel_bias_tau_s=model.bias_correlation_time_s,
            gyro_bias_sigma0_radps=math.hypot(model.gyro_bias_radps, model.gyro_bias_instability_radps),
            accel_bias_sigma0_mps2=math.hypot(model.accel_bias_mps2, model.accel_bias_instability_mps2),
            gyro_scale_sigma0=max(model.gyro_scale_factor, 1e-6),
            accel_scale_sigma0=max(model.accel_scale_factor, 1e-6),
            gyro_scale_rw_rths=0.0, accel_scale_rw_rths=0.0,
            # no misalignment (the model's misalignment_rad is the figure a scenario sets as
            # gyro_misalignment_rad / accel_misalignment_rad): as a default for every simulated IMU
            # it cost more than it gave outside the Monte Carlo (docs/results.md, "Cross-axis
            # misalignment")
        )

    @classmethod
    def consumer_mems(cls):
        """The project's target consumer MEMS IMU (about 100 Hz): the data-sheet densities.

        Gyro 0.0038 deg/s/sqrt(Hz), accelerometer 70 ug/sqrt(Hz).  Bias figures assumed for that
        class (Groves 2013 tables 4.1-4.2, consumer/automotive end): in-run gyro bias 10 deg/h
        and accelerometer bias 0.5 mg with a 300 s correlation time; turn-on uncertainty 0.5 deg/s
        and 20 mg (removed largely by the static alignment and the filter); scale factors 1 %.
        These are bench figures: in a car, vibration raises the effective white noise well
        above them (:func:`vehicle_noise`).
        """
        return cls(
            gyro_arw_radps_rthz=degps_to_radps(0.0038),
            accel_vrw_mps2_rthz=70.0 * MICRO_G_MPS2,
            gyro_bias_instability_radps=deg_to_rad(10.0) / 3600.0,
            gyro_bias_tau_s=300.0,
            accel_bias_instability_mps2=500.0 * MICRO_G_MPS2,
            accel_bias_tau_s=300.0,
            gyro_bias_sigma0_radps=degps_to_radps(0.5),
            accel_bias_sigma0_mps2=20e-3 * STANDARD_GRAVITY_MPS2,
            gyro_scale_sigma0=0.01, accel_scale_sigma0=0.01,
            gyro_scale_rw_rths=0.0, accel_scale_rw_rths=0.0,
        )

    def accel_turn_on_sigma_mps2(self):
        """The accelerometer bias's initial sigma [m/s^2]: the turn-on bias's and, in quadrature, the
        gravity part of the accelerometer's cross-axis terms.

        On a level vehicle ``(I + M) f`` with ``f = (a_x, a_y, -g)`` is off by ``-m_xz g`` and
        ``-m_yz g`` on the x and y axes: constants in body axes while the road is level, so biases
        (the levelled tilt's share of them included), of sigma ``g sigma_m``; taken for all three
        axes (one sigma per triad; the z axis's is ``m_zx a_x + m_zy a_y``, none at rest).  The
        part that moves with the vehicle's own acceleration (``m a``, 0.026 m/s^2 in a 2.6 m/s^2
        corner at 1 %) is not modelled: as a white noise on the velocity like the gyro's
        (:func:`hybridnav.core.ins15.misalignment_noise_b`) it made the Monte Carlo's forward filter
        pessimistic in its outage (docs/results.md, "Cross-axis misalignment")."""
        return math.hypot(self.accel_bias_sigma0_mps2, STANDARD_GRAVITY_MPS2 * self.accel_misalignment_rad)

    def as_dict(self):
        out = {name: getattr(self, name) for name in self.FIELDS}
        if self.gyro_arw_axes_radps_rthz is not None:
            out["gyro_arw_axes_radps_rthz"] = self.gyro_arw_axes_radps_rthz
        return out

    def replace(self, **changes):
        """A copy with some fields changed (e.g. densities raised for vehicle vibration)."""
        d = self.as_dict()
        d.update(changes)
        return ImuNoise(**d)


def vehicle_noise():
    """The noise figures of the car drive: :meth:`ImuNoise.consumer_mems` with vibration.

    The data sheet densities describe the sensor on a bench; on a car roof the engine and the road
    add vibration that the filter has to see as white noise.  Measured on ``drive_0708`` while the
    car idles (4-36 s after the first GNSS epoch, no reference needed): per-axis gyro sample std
    0.41, 2.37, 0.12 deg/s at 100 Hz (11, 62 and 3 times the data sheet density; RMS over the
    axes 37x) and accelerometer std 0.074, 0.093, 0.137 m/s^2 (11, 13 and 20 times; RMS 15x).
    The densities are raised x40 (gyro, 0.152 deg/s/sqrt(Hz)) and x20 (accelerometer,
    1400 ug/sqrt(Hz)): the idle figures rounded up, confirmed on the 15 s outage schedule against
    x5..x40 / x10..x30 (docs/results.md) and kept unchanged for the 60 s schedule.
    """
    base = ImuNoise.consumer_mems()
    return base.replace(gyro_arw_radps_rthz=40.0 * base.gyro_arw_radps_rthz,
                        accel_vrw_mps2_rthz=20.0 * base.accel_vrw_mps2_rthz)


def gate_thresholds(gate_chi2_prob):
    """NIS thresholds by measurement size 0..6 (0: no gate) for a chi-square gate probability (None: none)."""
    gate = np.zeros(7)
    if gate_chi2_prob is not None:
        p = _finite("gate_chi2_prob", gate_chi2_prob)
        if not 0.0 < p < 1.0:
            raise InsConfigError("gate_chi2_prob: expected a probability in (0, 1), got %r" % (gate_chi2_prob,))
        for m in range(1, 7):
            gate[m] = ekf.chi2_quantile_int(gate_chi2_prob, m)
    return gate


def filter_settings(config):
    """``(fcfg, prm, gate)``: the filter-step settings, process noise and gate of an :class:`Ins15Config`."""
    if not isinstance(config, Ins15Config):
        raise InsConfigError("Ins15Filter: expected an Ins15Config, got %r" % (config,))
    s = config.noise
    if not isinstance(s, ImuNoise):
        raise InsConfigError("Ins15Config.noise: expected an ImuNoise, got %r" % (s,))
    if not 0 <= int(config.reacquire_after) <= f.RQ_MAX:
        raise InsConfigError("reacquire_after: expected 0..%d, got %r" % (f.RQ_MAX, config.reacquire_after))
    fcfg = np.zeros(f.FC_SIZE)
    fcfg[f.FC_REANCHOR_M] = _finite("reanchor_m", config.reanchor_m, positive=True)
    fcfg[f.FC_HEADING_SPEED_MPS] = _finite("heading_speed_mps", config.heading_speed_mps, nonneg=True)
    fcfg[f.FC_HEADING_SIGMAS] = _finite("heading_sigmas", config.heading_sigmas, positive=True)
    fcfg[f.FC_HEADING_SIDESLIP_RAD] = deg_to_rad(_finite("heading_sideslip_deg", config.heading_sideslip_deg, nonneg=True))
    fcfg[f.FC_COURSE_WINDOW_S] = _finite("heading_window_s", config.heading_window_s, positive=True)
    fcfg[f.FC_HEADING_OFFSET_RAD] = deg_to_rad(_finite("heading_offset_deg", config.heading_offset_deg))
    fcfg[f.FC_HEADING_ALIGNMENT] = (f.HEADING_VELOCITY_MATCH if config.heading_alignment == "velocity_match"
                                    else f.HEADING_COURSE)
    fcfg[f.FC_REACQUIRE_AFTER] = int(config.reacquire_after)
    fcfg[f.FC_REACQUIRE_TOL_SIGMA] = _finite("reacquire_tol_sigma", config.reacquire_tol_sigma, positive=True)
    fcfg[f.FC_SMOOTHER_INTERVAL_S] = _finite("smoother_interval_s", config.smoother_interval_s, positive=True)
    fcfg[f.FC_ARW] = s.gyro_arw_radps_rthz
    if s.gyro_arw_axes_radps_rthz is not None:
        fcfg[f.FC_ARW_AXES:f.FC_ARW_AXES + 3] = s.gyro_arw_axes_radps_rthz
    fcfg[f.FC_BG_INSTABILITY] = s.gyro_bias_instability_radps
    fcfg[f.FC_VRW] = s.accel_vrw_mps2_rthz
    fcfg[f.FC_SMOOTH] = 1.0 if config.smooth else 0.0
    fcfg[f.FC_SIG_FLOOR_M] = _finite("fix_sigma_floor_m", config.fix_sigma_floor_m, positive=True)
    fcfg[f.FC_SIGV_FLOOR_MPS] = _finite("vel_sigma_floor_mps", config.vel_sigma_floor_mps, positive=True)
    prm = np.zeros(k.PRM_SIZE)
    prm[k.PRM_GYRO_ARW] = s.gyro_arw_radps_rthz
    if s.gyro_arw_axes_radps_rthz is not None:
        # the least axis as the isotropic part, the other axes' excess as PRM_GYRO_ARW_EXTRA
        low = min(s.gyro_arw_axes_radps_rthz)
        prm[k.PRM_GYRO_ARW] = low
        for i, density in enumerate(s.gyro_arw_axes_radps_rthz):
            prm[k.PRM_GYRO_ARW_EXTRA + i] = density * density - low * low
    prm[k.PRM_ACC_VRW] = s.accel_vrw_mps2_rthz
    prm[k.PRM_BG_SIGMA] = s.gyro_bias_instability_radps
    prm[k.PRM_BG_TAU] = s.gyro_bias_tau_s
    prm[k.PRM_BA_SIGMA] = s.accel_bias_instability_mps2
    prm[k.PRM_BA_TAU] = s.accel_bias_tau_s
    prm[k.PRM_SG_RW] = s.gyro_scale_rw_rths
    prm[k.PRM_SA_RW] = s.accel_scale_rw_rths
    prm[k.PRM_COV_INTERVAL] = _finite("covariance_interval_s", config.covariance_interval_s, nonneg=True)
    prm[k.PRM_GYRO_MISALIGN] = s.gyro_misalignment_rad
    prm[k.PRM_GYRO_MISALIGN_CORR_S] = _finite("gyro_misalignment_correlation_s",
                                              config.gyro_misalignment_correlation_s, positive=True)
    if config.nhc_correlation_s is not None:
        for name, off in (("nhc_correlation_s", k.PRM_NHC_GM_TAU), ("nhc_gm_sigma_mps", k.PRM_NHC_GM_SIGMA)):
            pair = getattr(config, name)
            if pair is None or len(pair) != k.N_NHC_GM:
                raise InsConfigError("%s: expected [lateral, vertical], got %r" % (name, pair))
            for i, axis in enumerate(("lateral", "vertical")):
                prm[off + i] = _finite("%s (%s)" % (name, axis), pair[i], positive=True)
    if config.mount_misalignment_sigma_rad is not None:
        pair = config.mount_misalignment_sigma_rad
        if len(pair) != k.N_MOUNT:
            raise InsConfigError("mount_misalignment_sigma_rad: expected [pitch, yaw], got %r" % (pair,))
        rw = _finite("mount_misalignment_rw_rad_rts", config.mount_misalignment_rw_rad_rts, nonneg=True)
        for i, axis in enumerate(("pitch", "yaw")):
            prm[k.PRM_MOUNT_SIGMA0 + i] = _finite("mount_misalignment_sigma_rad (%s)" % axis, pair[i], positive=True)
            prm[k.PRM_MOUNT_RW + i] = rw
    if config.time_offset_sigma_s is not None:
        prm[k.PRM_TIME_OFFSET_SIGMA] = _finite("time_offset_sigma_s", config.time_offset_sigma_s, positive=True)
        prm[k.PRM_TIME_OFFSET_RW] = _finite("time_offset_rw_s_rths", config.time_offset_rw_s_rths, nonneg=True)
    elif config.time_offset_rw_s_rths != 0.0:
        raise InsConfigError("time_offset_rw_s_rths: given (%r) without time_offset_sigma_s"
                             % (config.time_offset_rw_s_rths,))
    delay_s = _odometer_delay_s(config)
    if delay_s > 0.0:
        # the odometer's history, an entry every constraint interval, reaching back over the delay
        interval_s = _finite("constraint_interval_s", config.constraint_interval_s, positive=True)
        if delay_s > max_odometer_delay_s(interval_s):
            raise InsConfigError("odometer_delay_s: expected at most %d constraint intervals (%g s with "
                                 "constraint_interval_s = %g), got %r" % (f.ODO_MAX - 2, max_odometer_delay_s(interval_s),
                                                                         interval_s, delay_s))
        fcfg[f.FC_ODOMETER_HISTORY_S] = interval_s
    if config.time_offset_sigma_s is not None:
        # the low-pass of the acceleration the time offset carries
        prm[k.PRM_TIME_OFFSET_ACC_TAU] = _finite("time_offset_accel_tau_s", config.time_offset_accel_tau_s,
                                                 nonneg=True)
    if config.odometer_scale_sigma is not None:
        if not config.odometer:
            raise InsConfigError("odometer_scale_sigma: the odometer scale-factor state needs odometer = true")
        prm[k.PRM_ODOMETER_SCALE_SIGMA] = _finite("odometer_scale_sigma", config.odometer_scale_sigma, positive=True)
        prm[k.PRM_ODOMETER_SCALE_RW] = _finite("odometer_scale_rw_rths", config.odometer_scale_rw_rths, nonneg=True)
    elif config.odometer_scale_rw_rths != 0.0:
        raise InsConfigError("odometer_scale_rw_rths: given (%r) without odometer_scale_sigma"
                             % (config.odometer_scale_rw_rths,))
    if config.gyro_coupling_sigma_rad is not None:
        prm[k.PRM_GYRO_COUPLING_SIGMA] = _finite("gyro_coupling_sigma_rad", config.gyro_coupling_sigma_rad,
                                                 positive=True)
    return fcfg, prm, gate_thresholds(config.gate_chi2_prob)


def _odometer_delay_s(config):
    """The odometer's delay [s] of an :class:`Ins15Config`, checked finite and >= 0."""
    return _finite("odometer_delay_s", config.odometer_delay_s, nonneg=True)


def n_state(config):
    """The number of error states of an :class:`Ins15Config`: 15, 21 with the scale factors, 2 more with
    the NHC Gauss-Markov states, 2 more with the mount misalignment states, 1 more with the residual IMU
    time offset, 2 more with the gyro coupling, 1 more with the odometer scale factor (small blocks of 6
    states or more need the scale factors: :func:`hybridnav.core.ins15.state_count`)."""
    try:
        return k.state_count(config.scale_factors, config.nhc_correlation_s is not None,
                             config.mount_misalignment_sigma_rad is not None, config.time_offset_sigma_s is not None,
                             config.odometer_scale_sigma is not None, config.gyro_coupling_sigma_rad is not None)
    except ValueError as exc:
        raise InsConfigError("scale_factors: %s" % exc) from None


# ---------------------------------------------------------------------------
# Smoother history
# ---------------------------------------------------------------------------
class SmootherHistory:
    """Per-epoch storage of the RTS pass (:mod:`hybridnav.core.ins15_filter` says what an epoch holds):
    flat arrays of ``capacity`` epochs, in memory (growing by doubling) or, with ``path``, in
    disk-backed ``np.memmap`` files ``<path>.<array>.npy`` of a fixed capacity."""

    NAMES = ("t", "nom", "pp", "pf", "phi", "u")

    def __init__(self, n, capacity, path=None):
        self.n = n
        self.path = path
        self.capacity = int(capacity)
        if self.capacity < 8:
            raise InsConfigError("smoother capacity must be >= 8 epochs, got %r" % capacity)
        self.arrays = self._alloc(self.capacity)

    def _sizes(self, cap):
        nn = self.n * self.n
        return {"t": cap, "nom": cap * k.NOM_SIZE, "pp": cap * nn, "pf": cap * nn, "phi": cap * nn, "u": cap * self.n}

    def _alloc(self, cap):
        out = {}
        for name, size in self._sizes(cap).items():
            if self.path is None:
                out[name] = np.zeros(size)
            else:
                out[name] = np.lib.format.open_memmap("%s.%s.npy" % (self.path, name), mode="w+", dtype=float,
                                                      shape=(size,))
        return out

    def grow(self, count):
        """Double the capacity keeping the first ``count`` epochs (memory only; the memmap is sized once)."""
        if self.path is not None:
            raise InsStateError("smoother history full (%d epochs in %s): it was sized from a bound that the "
                                "run exceeded" % (self.capacity, self.path))
        old = self.arrays
        per = {name: size // self.capacity for name, size in self._sizes(self.capacity).items()}
        self.capacity *= 2
        self.arrays = self._alloc(self.capacity)
        for name, arr in old.items():
            self.arrays[name][:count * per[name]] = arr[:count * per[name]]

    def buffers(self):
        """``(h_t, h_nom, h_pp, h_pf, h_phi, h_u)`` in the kernels' argument order."""
        a = self.arrays
        return a["t"], a["nom"], a["pp"], a["pf"], a["phi"], a["u"]


_EMPTY_HISTORY = tuple(np.zeros(1) for _ in SmootherHistory.NAMES)


# ---------------------------------------------------------------------------
# The filter
# ---------------------------------------------------------------------------
class Ins15Filter:
    """Closed-loop error-state strapdown INS (15 states, 21 with ``scale_factors``, 2 more with the NHC
    Gauss-Markov states of ``nhc_correlation_s``, 2 more with the mount misalignment states of
    ``mount_misalignment_sigma_rad``, 1 more with the residual IMU time offset of ``time_offset_sigma_s``, 1
    more with the odometer scale factor of ``odometer_scale_sigma``).

    Parameters
    ----------
    config : Ins15Config
        Noise figures, gate, re-acquisition, heading speed and offset, re-anchoring distance,
        smoother (the filter-level settings; the runtime ones are the pipeline's).
    name : str
        ``NavSolution.source``.
    smoother_capacity : int
        Initial number of smoother epochs (in memory it grows; with ``smoother_path`` it is the
        fixed size of the memmap files).
    smoother_path : str or None
        File prefix of a disk-backed history.
    """

    layout = "ins15"

    def __init__(self, config, name="ins15", smoother_capacity=4096, smoother_path=None):
        self.fcfg, self.prm, self.gate = filter_settings(config)
        self.config = config
        self.name = name
        self.n = n = n_state(config)
        self.nom = np.zeros(k.NOM_SIZE)
        k.set_layout(self.nom, config.nhc_correlation_s is not None, config.mount_misalignment_sigma_rad is not None,
                     config.time_offset_sigma_s is not None, config.odometer_scale_sigma is not None,
                     config.gyro_coupling_sigma_rad is not None)
        self.P = np.zeros(n * n)
        self.fs = np.full(f.FS_SIZE, 0.0)
        self.fs[f.FS_T] = math.nan
        self.work = np.zeros(k.work_size(n))
        self.phi = np.eye(n).ravel()
        self.dx = np.zeros(n)
        self.z = np.zeros(6)
        self.H = np.zeros(6 * n)
        self.R = np.zeros(36)
        self.uwork = np.zeros(ekf.update_work_size(n, 6))
        self.proj = np.zeros(n * n)
        self.scr = (self.dx, self.z, self.H, self.R, self.uwork, self.proj)
        self.rq = np.zeros(f.RQ_SIZE)
        self.history = SmootherHistory(n, smoother_capacity, smoother_path) if config.smooth else None
        self._sync_capacity()
        self._row = np.zeros(ROW_SIZE)
        self.rejected = {}

    # ------------------------------------------------------------------ buffers
    def _sync_capacity(self):
        self.fs[f.FS_HIST_CAP] = 0.0 if self.history is None else float(self.history.capacity)

    def history_buffers(self):
        """The smoother history buffers (1-float placeholders without the smoother)."""
        return _EMPTY_HISTORY if self.history is None else self.history.buffers()

    def allocate_smoother(self, capacity, path=None):
        """Replace the (empty) history before :meth:`initialise`: ``capacity`` epochs, in memory or, with
        ``path``, in ``np.memmap`` files (e.g. sized from a known bound)."""
        if self.history is None:
            raise InsConfigError("Ins15Filter.allocate_smoother: the configuration has smooth off")
        if self.initialised:
            raise InsStateError("Ins15Filter.allocate_smoother: call it before initialise()")
        self.history = SmootherHistory(self.n, capacity, path)
        self._sync_capacity()

    def restarted(self):
        """A fresh filter of the same configuration and name (not initialised) that takes over this one's
        smoother storage (its epochs are overwritten: smooth this one first)."""
        fresh = Ins15Filter(self.config, self.name, smoother_capacity=8)
        if self.history is not None:
            fresh.history = self.history
            fresh.fs[f.FS_HIST_CAP] = float(self.history.capacity)
        return fresh

    def grow_history(self):
        """Make room in a full smoother history (in memory: double it)."""
        self.history.grow(int(self.fs[f.FS_HIST_COUNT]))
        self._sync_capacity()

    def engine_buffers(self):
        """The buffers of the pipeline's compiled loop, in its argument order:
        ``(fcfg, fs, nom, P, n, prm, work, phi, scr, gate, rq)`` (``scr = (dx, z, H, R, uwork, proj)``)."""
        return (self.fcfg, self.fs, self.nom, self.P, self.n, self.prm, self.work, self.phi, self.scr, self.gate,
                self.rq)

    # ------------------------------------------------------------------ state of the object
    @property
    def initialised(self):
        return self.fs[f.FS_INIT] == 1.0

    @property
    def heading_aligned(self):
        return self.fs[f.FS_HEADING] == 1.0

    @property
    def t_s(self):
        t = float(self.fs[f.FS_T])
        return None if math.isnan(t) else t

    @property
    def n_reanchors(self):
        return int(self.fs[f.FS_REANCHORS])

    @property
    def n_resets(self):
        return int(self.fs[f.FS_RESETS])

    def mount_misalignment(self):
        """The mount states' estimate: ``{"pitch_deg", "yaw_deg", "pitch_sigma_deg", "yaw_sigma_deg"}`` (the
        correction to the given IMU-to-vehicle rotation, :mod:`hybridnav.core.ins15`), or None without them
        or before :meth:`initialise`.  The sigmas are those of the last covariance propagation (nothing is
        flushed: reading the estimate does not change the run)."""
        mo = k.mount_offset(self.n, k.layout_blocks(self.nom))
        if mo < 0 or not self.initialised:
            return None
        P = self.P.reshape(self.n, self.n)
        out = {}
        for i, axis in enumerate(("pitch", "yaw")):
            out[axis + "_deg"] = float(rad_to_deg(self.nom[k.NOM_MOUNT + i]))
            out[axis + "_sigma_deg"] = float(rad_to_deg(math.sqrt(max(P[mo + i, mo + i], 0.0))))
        return out

    def covariance_view(self):
        """The error covariance as an ``(n, n)`` view (writes go into the filter), brought up to
        the filter's time first (the steps a ``covariance_interval_s`` has gathered)."""
        self._flush()
        return self.P.reshape(self.n, self.n)

    def _require(self, what):
        if not self.initialised:
            raise InsStateError("Ins15Filter(%r).%s called before initialise()" % (self.name, what))

    def _count(self, reason):
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    # ------------------------------------------------------------------ the filter interface
    def initialise(self, t_s, lat_deg, lon_deg, alt_hae_m, vel_n_mps=(0.0, 0.0, 0.0), roll_rad=0.0, pitch_rad=0.0,
                   yaw_rad=None, *, sigma_pos_m=10.0, sigma_vel_mps=None, sigma_tilt_rad=None, sigma_yaw_rad=None):
        """Start at a position (degrees, ellipsoidal height) with a velocity and attitude.

        ``yaw_rad`` None leaves the heading unknown (yaw 0 with ``sigma_yaw_rad``) until
        :meth:`set_heading`, a GNSS velocity above the heading speed or an attitude measurement
        with a yaw.  Biases start at zero with the turn-on sigmas of the noise figures; sigmas
        None take the configuration's initial ones.
        """
        c = self.config
        lat = _finite("initialise.lat_deg", lat_deg)
        lon = _finite("initialise.lon_deg", lon_deg)
        h = _finite("initialise.alt_hae_m", alt_hae_m)
        v = [_finite("initialise.vel_n_mps", x) for x in vel_n_mps]
        yaw = math.nan if yaw_rad is None else _finite("initialise.yaw_rad", yaw_rad)
        s_vel = c.init_sigma_vel_mps if sigma_vel_mps is None else sigma_vel_mps
        s_tilt = deg_to_rad(c.init_sigma_tilt_deg) if sigma_tilt_rad is None else sigma_tilt_rad
        s_yaw = deg_to_rad(c.init_sigma_yaw_deg) if sigma_yaw_rad is None else sigma_yaw_rad
        n = c.noise
        f.filter_initialise(self.fcfg, self.fs, self.nom, self.P, self.n, self.prm, self.phi, self.history_buffers(),
                            _finite("t_s", t_s), lat, lon, h, v[0], v[1], v[2], _finite("roll_rad", roll_rad),
                            _finite("pitch_rad", pitch_rad), yaw, _finite("sigma_pos_m", sigma_pos_m, positive=True),
                            _finite("sigma_vel_mps", s_vel, positive=True), _finite("sigma_tilt", s_tilt, positive=True),
                            _finite("sigma_yaw", s_yaw, positive=True), n.gyro_bias_sigma0_radps,
                            n.accel_turn_on_sigma_mps2(), n.gyro_scale_sigma0, n.accel_scale_sigma0)
        self.rq[:] = 0.0

    def predict(self, sample):
        """Propagate to ``sample.t_s`` with its raw gyro [rad/s] and accelerometer [m/s^2] (trapezoidal
        increments with the previous sample).  Returns False when refused (counted; state unchanged)."""
        self._require("predict")
        self._room()
        values = (sample.t_s, sample.gyro_x_radps, sample.gyro_y_radps, sample.gyro_z_radps, sample.acc_x_mps2,
                  sample.acc_y_mps2, sample.acc_z_mps2)
        if not all(finite(x) for x in values):
            self._count("nonfinite_input")
            return False
        t, gx, gy, gz, ax, ay, az = (float(x) for x in values)
        h = self.history_buffers()
        st = f.filter_propagate(self.fcfg, self.fs, self.nom, self.P, self.n, self.prm, self.phi, self.work, h, t,
                                gx, gy, gz, ax, ay, az)
        if st != STATUS_OK:
            self._count(status_name(st))
            return False
        f.reanchor_if_due(self.fcfg, self.fs, self.nom)
        if self.history is not None and t - self.fs[f.FS_T_EPOCH] >= self.fcfg[f.FC_SMOOTHER_INTERVAL_S] - 1e-9:
            self._flush()
            f.history_open(self.fcfg, self.fs, self.P, self.n, self.nom, self.phi, h)
        return True

    def _flush(self):
        """Bring the covariance up to date over the steps the kernel gathered (before reading ``P``)."""
        st = k.flush_covariance(self.nom, self.P, self.n, self.prm, self.phi, 1 if self.history is not None else 0,
                                self.work)
        if st != STATUS_OK:
            self._count(status_name(st))

    def _room(self):
        if self.history is not None and self.fs[f.FS_HIST_COUNT] + 4 > self.fs[f.FS_HIST_CAP]:
            self.grow_history()

    def update(self, measurement, t_s=None):
        """Apply a measurement model at the current time; returns an :class:`UpdateResult`.

        GNSS position and velocity go through the gate and the re-acquisition (before the heading
        is known they reset their block, and a fast enough velocity gives the heading); a
        :class:`GnssFix` is its position then its velocity (its status is the position's); a
        vehicle-frame constraint before the heading is known is skipped (``"unaligned"``); an
        attitude measurement with a yaw before the heading is known sets it.
        """
        self._require("update")
        if not isinstance(measurement, Measurement):
            raise InsConfigError("Ins15Filter.update: expected a measurement model, got %r" % (measurement,))
        self._room()
        self._flush()
        if isinstance(measurement, GnssFix):
            c = self.config
            parts = measurement.parts((c.sigma_horizontal_default_m,) * 2 + (c.sigma_down_default_m,),
                                      (c.vel_sigma_default_mps,) * 3, c.lever_arm_b_m, c.fix_sigma_floor_m,
                                      c.vel_sigma_floor_mps)
            if not c.use_gnss_velocity:
                parts = parts[:1]  # as the pipeline: the velocity is not used
            results = [self.update(p, t_s) for p in parts]
            if not self.heading_aligned and len(parts) == 1:
                # positions only: the fixes' course (as in the pipeline)
                s = parts[0].sigma_ned_m
                out = f.course_from_positions(self.fcfg, self.fs, self.nom, self.P, self.n, self.phi, self.dx,
                                              self.t_s if t_s is None else float(t_s), deg_to_rad(parts[0].lat_deg),
                                              deg_to_rad(parts[0].lon_deg), math.sqrt(0.5 * (s[0] ** 2 + s[1] ** 2)),
                                              self.history_buffers())
                if out == f.OUT_HEADING_INIT:
                    return UpdateResult("heading_init", None, 3)
            return results[0]
        t = self.t_s if t_s is None else float(t_s)
        h = self.history_buffers()
        args = (self.fcfg, self.fs, self.nom, self.P, self.n, self.phi, self.scr)
        if isinstance(measurement, GnssPosition):
            la = measurement.lever_arm_b_m
            s = measurement.sigma_ned_m
            out, nis = f.update_gnss_position(*args, self.gate, self.rq, t, deg_to_rad(measurement.lat_deg),
                                         deg_to_rad(measurement.lon_deg), measurement.alt_hae_m, s[0], s[1], s[2],
                                         la[0], la[1], la[2], h)
            return self._outcome(out, nis, 3)
        if isinstance(measurement, GnssVelocity):
            la = measurement.lever_arm_b_m
            s = measurement.sigma_ned_mps
            v = measurement.vel_n_mps
            g = self.fs[f.FS_LAST_GYRO:f.FS_LAST_GYRO + 3] if measurement.gyro_radps is None else measurement.gyro_radps
            out, nis = f.update_gnss_velocity(*args, self.gate, self.rq, t, v[0], v[1], v[2], s[0], s[1], s[2], la[0],
                                         la[1], la[2], float(g[0]), float(g[1]), float(g[2]), h)
            return self._outcome(out, nis, 2 if math.isnan(v[2]) else 3)
        if not self.heading_aligned:
            if measurement.kind == "attitude" and measurement.angles_rad[2] is not None:
                f.set_heading(self.fcfg, self.fs, self.nom, self.P, self.n, self.phi, measurement.angles_rad[2],
                              measurement.sigmas_rad[2], self.history_buffers())
                return UpdateResult("heading_init", None, 1)
            if measurement.kind in ("nhc", "odometer"):
                # vehicle-frame constraints are meaningless with an unknown yaw
                self._count("unaligned")
                return UpdateResult("unaligned", None, 0)
        if isinstance(measurement, Odometer):
            # a delayed speed reads the filter's history (fs)
            m = measurement.fill_ins15_history(self.fcfg, self.fs, t, self.nom, self.n, self.z, self.H, self.R)
            if m == 0:
                self._count("odometer_no_history")
                return UpdateResult("no_history", None, 0)
        else:
            m = measurement.fill_ins15(self.nom, self.n, self.z, self.H, self.R,
                                       self.fs[f.FS_LAST_GYRO:f.FS_LAST_GYRO + 3])
        st, nis = f.update_constraint(*args, m, self.gate[m], self.rq, KIND_SLOTS.get(measurement.kind, 0), t, h, 0)
        if st != STATUS_OK:
            self._count(status_name(st))
            return UpdateResult(status_name(st), _nis_or_none(nis), m)
        return UpdateResult("ok", _nis_or_none(nis), m)

    def _outcome(self, out, nis, m):
        if out >= f.OUT_FAILED:
            reason = status_name(out - f.OUT_FAILED)
            self._count(reason)
            return UpdateResult(reason, _nis_or_none(nis), m)
        if out == f.OUT_REJECTED:
            self._count("rejected")
        return UpdateResult(_OUTCOMES[out], _nis_or_none(nis), m)

    def align_static(self, acc_mean_b_mps2, gyro_mean_b_radps, *, n_samples, rate_hz):
        """Static alignment (Groves 5.6.1): levelling from the mean specific force and the gyro bias from
        the mean rate (:func:`hybridnav.core.ins15_filter.align_static`)."""
        self._require("align_static")
        self._room()
        self._flush()
        a = [_finite("acc_mean_b_mps2", x) for x in acc_mean_b_mps2]
        w = [_finite("gyro_mean_b_radps", x) for x in gyro_mean_b_radps]
        count = _finite("n_samples", n_samples, positive=True)
        f.align_static(self.fcfg, self.fs, self.nom, self.P, self.n, self.phi, a[0], a[1], a[2], w[0], w[1], w[2],
                       count, count, _finite("rate_hz", rate_hz, positive=True), self.history_buffers())

    def set_heading(self, yaw_rad, sigma_rad):
        """Set the yaw (true north, ZYX) keeping roll and pitch; its covariance row becomes ``sigma^2`` only."""
        self._require("set_heading")
        self._room()
        self._flush()
        f.set_heading(self.fcfg, self.fs, self.nom, self.P, self.n, self.phi, _finite("yaw_rad", yaw_rad),
                      _finite("sigma_rad", sigma_rad, positive=True), self.history_buffers())

    def state(self):
        """A copy of the nominal-state buffer (layout ``NOM_*`` of :mod:`hybridnav.core.ins15`)."""
        return self.nom.copy()

    def covariance(self):
        """A copy of the error covariance ``(n, n)``, brought up to date."""
        self._flush()
        return self.P.reshape(self.n, self.n).copy()

    def solution(self):
        """The current solution as a :class:`hybridnav.sensors.records.NavSolution` (position at the IMU;
        ``update`` True after a GNSS position update since the last solution)."""
        from hybridnav.fusion.rows import solution_from_row

        self._require("solution")
        self._flush()
        f.filter_row(self.fs, self.nom, self.P, self.n, self._row, 0, self.fs[f.FS_T])
        return solution_from_row(self._row, self.name)

    # ------------------------------------------------------------------ read-outs
    def geodetic_rad_m(self):
        """``(lat_rad, lon_rad, alt_hae_m)`` of the IMU."""
        return k.nominal_geodetic(self.nom)

    def velocity_ned_mps(self):
        return self.nom[k.NOM_VEL:k.NOM_VEL + 3].copy()

    def quaternion(self):
        return self.nom[k.NOM_Q:k.NOM_Q + 4].copy()

    def attitude_rad(self):
        """ZYX ``(roll, pitch, yaw)`` [rad] of ``C_nb``."""
        return euler_from_quat(tuple(self.nom[k.NOM_Q:k.NOM_Q + 4]))

    def gyro_bias_radps(self):
        return self.nom[k.NOM_BG:k.NOM_BG + 3].copy()

    def accel_bias_mps2(self):
        return self.nom[k.NOM_BA:k.NOM_BA + 3].copy()

    def gyro_scale(self):
        return self.nom[k.NOM_SG:k.NOM_SG + 3].copy()

    def accel_scale(self):
        return self.nom[k.NOM_SA:k.NOM_SA + 3].copy()

    def time_offset_estimate(self):
        """``(residual_s, sigma_s)``: the residual IMU time offset the filter estimates (what the IMU's
        times still lack to be on the GNSS clock, :mod:`hybridnav.core.ins15`) and its 1-sigma; None
        without the time-offset state.  Read without bringing ``P`` up to date (which would change the
        filter's arithmetic from here on): the state is uncoupled in ``Phi``, so the steps gathered
        since the last propagation add exactly its random walk's ``q T``."""
        to = k.time_offset_offset(self.n, k.layout_blocks(self.nom))
        if to < 0:
            return None
        rw = self.prm[k.PRM_TIME_OFFSET_RW]
        var = float(self.P[to * self.n + to] + rw * rw * self.nom[k.NOM_COV_T])
        return float(self.nom[k.NOM_TIME_OFFSET]), math.sqrt(var) if var > 0.0 else 0.0

    def odometer_scale_estimate(self):
        """``(scale, sigma)``: the odometer scale factor the filter estimates (measured speed = ``(1 + scale)``
        times the true forward speed, :mod:`hybridnav.core.ins15`) and its 1-sigma; None without the state.
        Read without bringing ``P`` up to date, as :meth:`time_offset_estimate` (uncoupled in ``Phi``: the
        gathered steps add exactly its random walk's ``q T``)."""
        od = k.odometer_scale_offset(self.n, k.layout_blocks(self.nom))
        if od < 0:
            return None
        rw = self.prm[k.PRM_ODOMETER_SCALE_RW]
        var = float(self.P[od * self.n + od] + rw * rw * self.nom[k.NOM_COV_T])
        return float(self.nom[k.NOM_ODOMETER_SCALE]), math.sqrt(var) if var > 0.0 else 0.0

    def scale_factor_estimate(self):
        """``(gyro, accel, gyro_sigma, accel_sigma)``: the gyro and accelerometer scale-factor errors the filter
        estimates per axis (a sensor reads ``(1 + s)`` times the true value on its axis, :mod:`hybridnav.core.ins15`)
        and their 1-sigmas, each a list of three; None without ``scale_factors``.  The sigmas are those of the
        last covariance propagation (nothing is flushed: reading the estimate does not change the run)."""
        if not k.has_scale_factors(self.n):
            return None
        n = self.n
        sigma = [math.sqrt(max(float(self.P[i * n + i]), 0.0)) for i in range(k.SG, k.SA + 3)]
        return self.gyro_scale().tolist(), self.accel_scale().tolist(), sigma[:3], sigma[3:]

    def gyro_coupling_estimate(self):
        """``(m_xz, m_yz, sigma_xz, sigma_yz)`` [rad]: the gyro x and y axes' coupling to the z rate the filter
        estimates (:mod:`hybridnav.core.ins15`, "The gyro coupling states") and their 1-sigmas; None without
        the states.  The sigmas are those of the last covariance propagation (nothing is flushed: reading
        the estimate does not change the run)."""
        zc = k.gyro_coupling_offset(self.n, k.layout_blocks(self.nom))
        if zc < 0:
            return None
        P = self.P
        n = self.n
        return (float(self.nom[k.NOM_GYRO_COUPLING]), float(self.nom[k.NOM_GYRO_COUPLING + 1]),
                math.sqrt(max(float(P[zc * n + zc]), 0.0)), math.sqrt(max(float(P[(zc + 1) * n + zc + 1]), 0.0)))

    def odometer_history_speed(self, t_s, C_vb=None):
        """The forward vehicle-frame speed [m/s] the filter predicts for an earlier time ``t_s`` from its history
        (what a delayed odometer row compares with: :func:`hybridnav.core.ins15_filter.odometer_history_speed`,
        ``C_vb`` as :class:`hybridnav.fusion.measurements.Odometer`'s); None when the history does not reach
        ``t_s`` or the filter keeps none (``odometer_delay_s`` 0)."""
        self._require("odometer_history_speed")
        if self.fcfg[f.FC_ODOMETER_HISTORY_S] <= 0.0:
            return None
        c_vb = Odometer(0.0, 1.0, C_vb).C_vb
        v = f.odometer_history_speed(self.fs, self.nom, self.n, c_vb, float(t_s))
        return None if math.isnan(v) else float(v)

    def error_vs_truth(self, lat_rad, lon_rad, alt_hae_m, vel_n_mps, q_nb_true):
        """Error state ``true - estimated`` (position, velocity, attitude psi) from a truth point."""
        nom = self.nom
        pn = curvilinear_offset_from_geodetic(lat_rad, lon_rad, alt_hae_m, *nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3])
        out = np.zeros(9)
        out[0:3] = np.array(pn) - nom[k.NOM_POS:k.NOM_POS + 3]
        out[3:6] = np.asarray(vel_n_mps, dtype=float) - nom[k.NOM_VEL:k.NOM_VEL + 3]
        out[6:9] = k.attitude_error(tuple(q_nb_true), tuple(nom[k.NOM_Q:k.NOM_Q + 4]))
        return out

    # ------------------------------------------------------------------ snapshots
    def snapshot(self):
        """Copy of everything :meth:`restore` needs to return to this instant (with the smoother, its
        last epoch's correction sum, predicted covariance and transition, which a later update or
        reset at the same time rewrites; later epochs are rewritten by what follows)."""
        rows = None
        if self.history is not None and self.fs[f.FS_HIST_COUNT] > 0:
            r = int(self.fs[f.FS_HIST_COUNT]) - 1
            a = self.history.arrays
            nn = self.n * self.n
            rows = (a["u"][r * self.n:(r + 1) * self.n].copy(), a["pp"][r * nn:(r + 1) * nn].copy(),
                    a["phi"][r * nn:(r + 1) * nn].copy())
        return (self.nom.copy(), self.P.copy(), self.fs.copy(), self.phi.copy(), self.rq.copy(), rows)

    def restore(self, snap):
        """Return to a :meth:`snapshot` (copies in; the snapshot stays reusable)."""
        self.nom[:] = snap[0]
        self.P[:] = snap[1]
        cap = self.fs[f.FS_HIST_CAP]
        self.fs[:] = snap[2]
        self.fs[f.FS_HIST_CAP] = cap
        self.phi[:] = snap[3]
        self.rq[:] = snap[4]
        if snap[5] is not None:
            r = int(self.fs[f.FS_HIST_COUNT]) - 1
            a = self.history.arrays
            nn = self.n * self.n
            a["u"][r * self.n:(r + 1) * self.n] = snap[5][0]
            a["pp"][r * nn:(r + 1) * nn] = snap[5][1]
            a["phi"][r * nn:(r + 1) * nn] = snap[5][2]

    # ------------------------------------------------------------------ smoother
    def smooth(self):
        """RTS backward pass over the stored epochs (needs ``smooth`` in the configuration).

        Returns
        -------
        dict of arrays over the epochs: ``t_s``; forward (filtered) and smoothed ``lat_deg``,
        ``lon_deg``, ``alt_hae_m``, ``vel_n_mps`` (N, 3), ``euler_rad`` (N, 3),
        ``sigma_pos_ned_m`` (N, 3), ``sigma_vel_ned_mps`` (N, 3), ``sigma_att_rad`` (N, 3) under
        ``"forward"`` and ``"smoothed"``; ``"smoothed_dx"`` (N, n).
        """
        if self.history is None:
            raise InsStateError("Ins15Filter.smooth: the configuration has smooth off")
        self._flush()
        f.history_close(self.fs, self.P, self.n, self.nom, self.history.buffers())
        N = int(self.fs[f.FS_HIST_COUNT])
        n = self.n
        nn = n * n
        a = self.history.arrays
        pf = a["pf"][:N * nn].reshape(N, nn)
        pp = a["pp"][:N * nn].reshape(N, nn)
        phi = a["phi"][:N * nn].reshape(N, nn)
        u = a["u"][:N * n].reshape(N, n)
        noms = np.array(a["nom"][:N * k.NOM_SIZE]).reshape(N, k.NOM_SIZE)
        dx_s = np.zeros((N, n))
        P_s_next = np.array(pf[N - 1])
        P_s = np.zeros(nn)
        diag_s = np.zeros((N, n))
        diag_s[N - 1] = _solution_diagonal(noms[N - 1], P_s_next, n)
        work = np.zeros(rts_work_size(n))
        e = np.zeros(n)
        for i in range(N - 2, -1, -1):
            e[:] = dx_s[i + 1] + u[i + 1]
            st = rts_backward_step(pf[i], pp[i + 1], phi[i + 1], P_s_next, e, n, dx_s[i], P_s, work)
            if st != 0:
                raise InsStateError("Ins15Filter.smooth: RTS step failed at epoch %d (status %d)" % (i, st))
            P_s_next[:] = P_s
            diag_s[i] = _solution_diagonal(noms[i], P_s, n)
        diag_f = np.array([_solution_diagonal(noms[i], pf[i], n) for i in range(N)])
        fwd = _solutions(_at_gnss_clock(noms, n), diag_f)
        nom_s = noms.copy()
        for i in range(N):
            k.inject_error(nom_s[i], dx_s[i], n)
        smo = _solutions(_at_gnss_clock(nom_s, n), diag_s)
        return {"t_s": np.array(a["t"][:N]), "forward": fwd, "smoothed": smo, "smoothed_dx": dx_s}


def _solution_diagonal(nom, P, n):
    """The covariance diagonal of a solution: that of ``P``, with the position and velocity entries those
    at the GNSS clock with the time-offset state (:func:`hybridnav.core.ins15.gnss_clock_variance`)."""
    diag = np.diag(np.asarray(P).reshape(n, n)).copy()
    if k.time_offset_offset(n, k.layout_blocks(nom)) >= 0:
        for i in range(3):
            diag[k.POS + i] = k.gnss_clock_variance(nom, P, n, i)
            diag[k.VEL + i] = k.gnss_clock_variance(nom, P, n, 3 + i)
    return diag


def _at_gnss_clock(noms, n):
    """Nominal states with position and velocity carried to the GNSS clock over the estimated time
    offset (:func:`hybridnav.core.ins15.gnss_clock_offsets`); ``noms`` itself without that state."""
    if len(noms) == 0 or k.time_offset_offset(n, k.layout_blocks(noms[0])) < 0:
        return noms
    out = noms.copy()
    for i in range(len(out)):
        shift = k.gnss_clock_offsets(out[i], n)
        out[i, k.NOM_POS:k.NOM_POS + 3] += shift[0:3]
        out[i, k.NOM_VEL:k.NOM_VEL + 3] += shift[3:6]
    return out


def _solutions(noms, diags):
    N = len(noms)
    out = {"lat_deg": np.zeros(N), "lon_deg": np.zeros(N), "alt_hae_m": np.zeros(N),
           "vel_n_mps": np.zeros((N, 3)), "euler_rad": np.zeros((N, 3))}
    for i in range(N):
        lat, lon, h = k.nominal_geodetic(noms[i])
        out["lat_deg"][i] = rad_to_deg(lat)
        out["lon_deg"][i] = rad_to_deg(lon)
        out["alt_hae_m"][i] = h
        out["vel_n_mps"][i] = noms[i][k.NOM_VEL:k.NOM_VEL + 3]
        out["euler_rad"][i] = euler_from_quat(tuple(noms[i][k.NOM_Q:k.NOM_Q + 4]))
    sq = np.sqrt(np.maximum(diags, 0.0))
    out["sigma_pos_ned_m"] = sq[:, k.POS:k.POS + 3]
    out["sigma_vel_ned_mps"] = sq[:, k.VEL:k.VEL + 3]
    out["sigma_att_rad"] = sq[:, k.ATT:k.ATT + 3]
    return out


__all__ = ["AttitudeMeasurement", "ImuNoise", "Ins15Filter", "InsConfigError", "InsStateError", "SmootherHistory",
           "filter_settings", "gate_thresholds", "n_state", "vehicle_noise"]
