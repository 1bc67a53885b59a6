"""Host-side 15/21-state error-state INS: :class:`Ins15Filter`, its measurement models and the RTS smoother.

Thin numpy wrappers over the portable kernels (conventions in :mod:`hybridnav`):

* :mod:`hybridnav.core.ins15` - strapdown mechanisation and error-state propagation;
* :mod:`hybridnav.core.measurements` - the ``(z, H, R)`` kernels;
* :mod:`hybridnav.core.ekf` - the gated Joseph-form update;
* :mod:`hybridnav.core.smoother` - the Rauch-Tung-Striebel backward step.

The filter owns every buffer (allocated once), holds the origin of the
curvilinear position offset in double precision and re-anchors it, converts
degrees at the edge, and keeps the alignment state machine: levelling and
gyro bias while static (:meth:`Ins15Filter.align_static`), then heading from
the GNSS velocity once the speed passes ``heading_speed_mps`` (or from
:meth:`Ins15Filter.set_heading` with a magnetometer or the IMU's AHRS yaw).
Measurement models never edit the filter: they fill ``(z, H, R)`` from the
nominal state, and :meth:`Ins15Filter.update` applies them.

Re-acquisition after an outage: GNSS position and velocity fixes rejected by
the chi-square gate are remembered; when ``reacquire_after`` consecutive
rejected fixes agree with one another (their innovations differ by less than
``reacquire_tol_sigma`` combined measurement sigmas, plus the drift the
velocity uncertainty allows between them), the filter trusts them over its
drifted state: the position (or velocity) is reset to the fix, its covariance
set to the fix's, its cross-covariances cleared, and the velocity covariance
inflated to the drift rate the reset revealed.
"""

import math

import numpy as np

from hybridnav.core import ekf
from hybridnav.core import ins15 as k
from hybridnav.core import ins15_run
from hybridnav.core import measurements as meas
from hybridnav.core.constants import (
    STANDARD_GRAVITY_MPS2,
    WGS84_OMEGA_IE_RADPS,
    deg_to_rad,
    degps_to_radps,
    rad_to_deg,
)
from hybridnav.core.earth import earth_rate_n
from hybridnav.core.frames import curvilinear_offset_from_geodetic
from hybridnav.core.rotation import dcm_from_quat, euler_from_quat, quat_from_euler
from hybridnav.core.smoother import rts_backward_step, rts_work_size
from hybridnav.sensors.records import NavSolution

MICRO_G_MPS2 = STANDARD_GRAVITY_MPS2 * 1e-6


class InsConfigError(ValueError):
    """A setting of :class:`Ins15Filter` or of a measurement model is out of its domain (named)."""


class InsStateError(RuntimeError):
    """The filter was used before :meth:`Ins15Filter.initialise`, or a kernel failed."""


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


def _vec3(name, value, positive=False):
    try:
        vals = [float(v) for v in value]
    except (TypeError, ValueError):
        raise InsConfigError("%s: expected 3 numbers, got %r" % (name, value)) from None
    if len(vals) != 3:
        raise InsConfigError("%s: expected 3 numbers, got %r" % (name, value))
    return tuple(_finite("%s[%d]" % (name, i), v, positive=positive) for i, v in enumerate(vals))


def _mat3(name, value):
    a = np.asarray(value, dtype=float)
    if a.shape == (9,):
        a = a.reshape(3, 3)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise InsConfigError("%s: expected a finite 3x3 rotation matrix, got %r" % (name, value))
    if np.max(np.abs(a @ a.T - np.eye(3))) > 1e-6:
        raise InsConfigError("%s: not a rotation matrix (C C^T differs from I by > 1e-6)" % name)
    return np.ascontiguousarray(a.ravel())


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
        In-run bias as a first-order Gauss-Markov process: its steady-state
        sigma [rad/s], [m/s^2] ...
    gyro_bias_tau_s, accel_bias_tau_s : float
        ... and correlation time [s].
    gyro_bias_sigma0_radps, accel_bias_sigma0_mps2 : float
        Initial (turn-on) bias uncertainty, 1 sigma.
    gyro_scale_sigma0, accel_scale_sigma0 : float
        Initial scale-factor uncertainty [-] (used with ``scale_factors=True``).
    gyro_scale_rw_rths, accel_scale_rw_rths : float
        Scale-factor random walk [1/sqrt(s)] (0: constant).
    """

    FIELDS = (
        "gyro_arw_radps_rthz", "accel_vrw_mps2_rthz",
        "gyro_bias_instability_radps", "gyro_bias_tau_s",
        "accel_bias_instability_mps2", "accel_bias_tau_s",
        "gyro_bias_sigma0_radps", "accel_bias_sigma0_mps2",
        "gyro_scale_sigma0", "accel_scale_sigma0",
        "gyro_scale_rw_rths", "accel_scale_rw_rths",
    )
    DEFAULTS = {"gyro_bias_tau_s": 100.0, "accel_bias_tau_s": 100.0,
                "gyro_scale_sigma0": 0.01, "accel_scale_sigma0": 0.01,
                "gyro_scale_rw_rths": 0.0, "accel_scale_rw_rths": 0.0}

    def __init__(self, **values):
        for name in self.FIELDS:
            if name not in values and name not in self.DEFAULTS:
                raise InsConfigError("ImuNoise: missing %s" % name)
            v = values.pop(name, self.DEFAULTS.get(name))
            setattr(self, name, _finite("ImuNoise.%s" % name, v, nonneg=True))
        if values:
            raise InsConfigError("ImuNoise has no field(s) %s" % ", ".join(sorted(values)))
        for name in ("gyro_bias_tau_s", "accel_bias_tau_s"):
            if not getattr(self, name) > 0.0:
                raise InsConfigError("ImuNoise.%s must be > 0" % name)

    @classmethod
    def from_dict(cls, d):
        return cls(**dict(d))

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
        )

    @classmethod
    def consumer_mems(cls):
        """The project's target consumer MEMS IMU (about 100 Hz).

        Noise densities as specified for it: gyro 0.0038 deg/s/sqrt(Hz),
        accelerometer 70 ug/sqrt(Hz).  Bias figures assumed for that class
        (Groves 2013 tables 4.1-4.2, consumer/automotive end): in-run gyro
        bias 10 deg/h and accelerometer bias 0.5 mg with a 300 s correlation
        time; turn-on uncertainty 0.5 deg/s and 20 mg (removed largely by
        the static alignment and the filter).

        These are bench figures: in a car, vibration raises the effective
        white noise well above them (on the real drive ``drive_0708`` the
        datasheet densities left the filter over-confident; about 5x the gyro
        and 10x the accelerometer density were needed, see :meth:`replace`).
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
        )

    def as_dict(self):
        return {f: getattr(self, f) for f in self.FIELDS}

    def replace(self, **changes):
        """A copy with some fields changed (e.g. densities raised for vehicle vibration)."""
        d = self.as_dict()
        d.update(changes)
        return ImuNoise(**d)


# ---------------------------------------------------------------------------
# Measurement models: fill (z, H, R) from the nominal state, never edit the filter
# ---------------------------------------------------------------------------
class _Model:
    kind = "model"
    reset_block = None  # "pos" / "vel": what a re-acquisition resets

    def fill(self, nom, n, z, H, R, gyro_radps):  # pragma: no cover - interface
        raise NotImplementedError

    def zhr(self, nom, n, gyro_radps=(0.0, 0.0, 0.0)):
        """``(z, H, R)`` as new arrays (``z`` (m,), ``H`` (m, n), ``R`` (m, m)) for the nominal state ``nom``."""
        z = np.zeros(6)
        H = np.zeros(6 * n)
        R = np.zeros(36)
        m = self.fill(nom, n, z, H, R, np.asarray(gyro_radps, dtype=float))
        return z[:m].copy(), H[:m * n].reshape(m, n).copy(), R[:m * m].reshape(m, m).copy()


class GnssPosition(_Model):
    """GNSS antenna position: geodetic fix, NED sigmas [m], body lever arm IMU -> antenna [m]."""

    kind = "gnss_position"
    reset_block = "pos"

    def __init__(self, lat_deg, lon_deg, alt_hae_m, sigma_ned_m, lever_arm_b_m=(0.0, 0.0, 0.0)):
        self.lat_rad = deg_to_rad(_finite("GnssPosition.lat_deg", lat_deg))
        self.lon_rad = deg_to_rad(_finite("GnssPosition.lon_deg", lon_deg))
        self.alt_hae_m = _finite("GnssPosition.alt_hae_m", alt_hae_m)
        self.sigma_ned_m = _vec3("GnssPosition.sigma_ned_m", sigma_ned_m, positive=True)
        self.lever_arm_b_m = _vec3("GnssPosition.lever_arm_b_m", lever_arm_b_m)

    def fill(self, nom, n, z, H, R, gyro_radps):
        s = self.sigma_ned_m
        la = self.lever_arm_b_m
        return meas.gnss_position(nom, n, self.lat_rad, self.lon_rad, self.alt_hae_m, s[0], s[1], s[2],
                                  la[0], la[1], la[2], z, H, R)


class GnssVelocity(_Model):
    """GNSS antenna velocity (NED [m/s]) with sigmas and lever arm; ``gyro_radps`` None: the last IMU sample."""

    kind = "gnss_velocity"
    reset_block = "vel"

    def __init__(self, vel_n_mps, sigma_ned_mps, lever_arm_b_m=(0.0, 0.0, 0.0), gyro_radps=None):
        self.vel_n_mps = _vec3("GnssVelocity.vel_n_mps", vel_n_mps)
        self.sigma_ned_mps = _vec3("GnssVelocity.sigma_ned_mps", sigma_ned_mps, positive=True)
        self.lever_arm_b_m = _vec3("GnssVelocity.lever_arm_b_m", lever_arm_b_m)
        self.gyro_radps = None if gyro_radps is None else _vec3("GnssVelocity.gyro_radps", gyro_radps)

    def fill(self, nom, n, z, H, R, gyro_radps):
        g = gyro_radps if self.gyro_radps is None else self.gyro_radps
        v = self.vel_n_mps
        s = self.sigma_ned_mps
        la = self.lever_arm_b_m
        return meas.gnss_velocity(nom, n, v[0], v[1], v[2], s[0], s[1], s[2], la[0], la[1], la[2],
                                  float(g[0]), float(g[1]), float(g[2]), z, H, R)


class NonHolonomic(_Model):
    """Land-vehicle constraint: no lateral or vertical vehicle-frame velocity.

    ``C_vb`` maps body (IMU) vectors to the vehicle frame (x forward, y
    right, z down); identity when the IMU is mounted aligned.  ``sigma_mps``
    is one sigma for both components, or a pair (lateral, vertical).
    """

    kind = "nhc"

    def __init__(self, C_vb=None, sigma_mps=0.1):
        self.C_vb = np.eye(3).ravel() if C_vb is None else _mat3("NonHolonomic.C_vb", C_vb)
        if np.ndim(sigma_mps) == 0:
            sigma_mps = (sigma_mps, sigma_mps)
        if len(sigma_mps) != 2:
            raise InsConfigError("NonHolonomic.sigma_mps: expected a number or (lateral, vertical)")
        self.sigma_mps = tuple(_finite("NonHolonomic.sigma_mps", s, positive=True) for s in sigma_mps)

    def fill(self, nom, n, z, H, R, gyro_radps):
        return meas.non_holonomic(nom, n, self.C_vb, self.sigma_mps[0], self.sigma_mps[1], z, H, R)


class ZeroVelocity(_Model):
    """Zero-velocity update (standstill from a stationary detector)."""

    kind = "zupt"

    def __init__(self, sigma_mps=0.02):
        self.sigma_mps = _finite("ZeroVelocity.sigma_mps", sigma_mps, positive=True)

    def fill(self, nom, n, z, H, R, gyro_radps):
        return meas.zero_velocity(nom, n, self.sigma_mps, z, H, R)


class ZeroAngularRate(_Model):
    """Zero angular-rate update: the (window-mean) raw gyro of a static IMU observes the gyro bias."""

    kind = "zaru"

    def __init__(self, gyro_radps, sigma_radps):
        self.gyro_radps = _vec3("ZeroAngularRate.gyro_radps", gyro_radps)
        self.sigma_radps = _finite("ZeroAngularRate.sigma_radps", sigma_radps, positive=True)

    def fill(self, nom, n, z, H, R, gyro_radps):
        g = self.gyro_radps
        return meas.zero_angular_rate(nom, n, g[0], g[1], g[2], self.sigma_radps, z, H, R)


class Odometer(_Model):
    """Odometer forward speed [m/s] in the vehicle frame (``C_vb`` as :class:`NonHolonomic`)."""

    kind = "odometer"

    def __init__(self, speed_mps, sigma_mps, C_vb=None):
        self.speed_mps = _finite("Odometer.speed_mps", speed_mps)
        self.sigma_mps = _finite("Odometer.sigma_mps", sigma_mps, positive=True)
        self.C_vb = np.eye(3).ravel() if C_vb is None else _mat3("Odometer.C_vb", C_vb)

    def fill(self, nom, n, z, H, R, gyro_radps):
        return meas.odometer_speed(nom, n, self.C_vb, self.speed_mps, self.sigma_mps, z, H, R)


class AttitudeMeasurement(_Model):
    """Roll, pitch and/or yaw [rad] (ZYX, NED, true north) from an AHRS or magnetometer; None skips an angle.

    ``sigmas_rad`` is one sigma for all, or a triple (roll, pitch, yaw).
    """

    kind = "attitude"

    def __init__(self, roll_rad=None, pitch_rad=None, yaw_rad=None, sigmas_rad=deg_to_rad(1.0)):
        if np.ndim(sigmas_rad) == 0:
            sigmas_rad = (sigmas_rad,) * 3
        self.sigmas_rad = _vec3("AttitudeMeasurement.sigmas_rad", sigmas_rad, positive=True)
        self.angles_rad = tuple(None if a is None else _finite("AttitudeMeasurement angle", a)
                                for a in (roll_rad, pitch_rad, yaw_rad))
        if all(a is None for a in self.angles_rad):
            raise InsConfigError("AttitudeMeasurement: give at least one of roll_rad, pitch_rad, yaw_rad")

    def fill(self, nom, n, z, H, R, gyro_radps):
        a = self.angles_rad
        s = self.sigmas_rad
        use = [0 if v is None else 1 for v in a]
        vals = [0.0 if v is None else v for v in a]
        return meas.attitude_euler(nom, n, vals[0], vals[1], vals[2], s[0], s[1], s[2],
                                   use[0], use[1], use[2], z, H, R)


class UpdateResult:
    """What :meth:`Ins15Filter.update` did: ``status`` ("ok", "rejected" by the gate, "reset" (re-acquired),
    "heading_init", "reset_unaligned" (GNSS before the heading is known), "unaligned" (a vehicle-frame
    constraint before the heading is known, skipped) or a kernel error name), ``nis``, ``m``."""

    def __init__(self, status, nis, m):
        self.status = status
        self.nis = nis
        self.m = m

    @property
    def accepted(self):
        return self.status in ("ok", "reset", "heading_init", "reset_unaligned")

    def __repr__(self):
        return "UpdateResult(status=%r, nis=%r, m=%r)" % (self.status, self.nis, self.m)


_EKF_STATUS = {ekf.STATUS_OK: "ok", ekf.STATUS_NONFINITE_INPUT: "nonfinite_input",
               ekf.STATUS_NOT_POSITIVE_DEFINITE: "not_positive_definite",
               ekf.STATUS_NONFINITE_RESULT: "nonfinite_result", ekf.STATUS_BAD_VARIANCE: "bad_variance",
               ekf.STATUS_BAD_SIZE: "bad_size", ekf.STATUS_GATE_REJECTED: "rejected"}
_INS_STATUS = {k.STATUS_NONFINITE_INPUT: "nonfinite_input", k.STATUS_NONFINITE_RESULT: "nonfinite_result",
               k.STATUS_BAD_DT: "bad_dt", k.STATUS_BAD_STATE_SIZE: "bad_state_size"}


# ---------------------------------------------------------------------------
# Smoother history
# ---------------------------------------------------------------------------
class _History:
    """Per-epoch storage for the RTS pass (module :mod:`hybridnav.core.smoother` for the quantities).

    In memory (growing by doubling) or, with ``path``, in disk-backed
    ``np.memmap`` arrays of a fixed ``capacity``.
    """

    def __init__(self, n, capacity, path=None):
        self.n = n
        self.path = path
        self.count = 0
        self.capacity = int(capacity)
        if self.capacity < 2:
            raise InsConfigError("smoother_capacity must be >= 2, got %r" % capacity)
        self._alloc(self.capacity)

    def _arrays(self):
        n = self.n
        return (("t", ()), ("nom", (k.NOM_SIZE,)), ("Pp", (n * n,)), ("Pf", (n * n,)),
                ("phi", (n * n,)), ("u", (n,)))

    def _alloc(self, cap):
        for name, shape in self._arrays():
            if self.path is None:
                arr = np.zeros((cap,) + shape)
            else:
                arr = np.lib.format.open_memmap(
                    "%s.%s.npy" % (self.path, name), mode="w+", dtype=float, shape=(cap,) + shape)
            setattr(self, name, arr)

    def new_row(self):
        if self.count == self.capacity:
            if self.path is not None:
                raise InsStateError("smoother history full (%d epochs in %s); give a larger smoother_capacity"
                                    % (self.capacity, self.path))
            old = {name: getattr(self, name) for name, _ in self._arrays()}
            self.capacity *= 2
            self._alloc(self.capacity)
            for name, arr in old.items():
                getattr(self, name)[:self.count] = arr[:self.count]
        self.count += 1
        return self.count - 1


# ---------------------------------------------------------------------------
# The filter
# ---------------------------------------------------------------------------
class Ins15Filter:
    """Closed-loop error-state strapdown INS (15 states, or 21 with scale factors).

    Parameters
    ----------
    imu_noise : ImuNoise or dict
        Noise figures (:class:`ImuNoise` fields).
    scale_factors : bool
        Estimate gyro and accelerometer scale-factor errors (21 states).
    gate_chi2_prob : float or None
        Chi-square gate probability for the NIS of every update (0.999:
        one good measurement in 1000 is rejected); None disables the gate.
    reacquire_after : int
        Consecutive gate-rejected, mutually consistent GNSS position (or
        velocity) fixes after which the filter resets to them; 0 disables.
    reacquire_tol_sigma : float
        Consistency tolerance of those fixes, in combined sigmas.
    heading_speed_mps : float
        Speed above which a GNSS velocity gives the initial heading (when no
        heading was set).
    heading_offset_rad : float
        Yaw of the IMU x axis relative to the direction of travel (the
        mounting yaw; 0 for an IMU aligned with the vehicle).
    reanchor_m : float
        Horizontal (or vertical) offset after which the origin is moved to the
        current position.
    smoother : bool
        Store the history for :meth:`smooth`.
    smoother_interval_s : float
        Longest time between stored epochs without updates (epochs are also
        stored at every update time).
    smoother_capacity : int
        Initial number of epochs (in memory it grows; with ``smoother_path``
        it is the fixed size of the memmap files).
    smoother_path : str or None
        File prefix for disk-backed history (``<prefix>.<name>.npy``).
    name : str
        ``NavSolution.source``.
    """

    def __init__(self, imu_noise, *, scale_factors=False, gate_chi2_prob=0.999, reacquire_after=3,
                 reacquire_tol_sigma=4.0, heading_speed_mps=1.0, heading_offset_rad=0.0, reanchor_m=2000.0,
                 smoother=False, smoother_interval_s=1.0, smoother_capacity=4096, smoother_path=None,
                 name="ins15"):
        if isinstance(imu_noise, dict):
            imu_noise = ImuNoise.from_dict(imu_noise)
        if not isinstance(imu_noise, ImuNoise):
            raise InsConfigError("Ins15Filter: imu_noise must be an ImuNoise or a dict, got %r" % (imu_noise,))
        self.noise = imu_noise
        self.n = k.N_STATE_SF if scale_factors else k.N_STATE_BASE
        self.scale_factors = bool(scale_factors)
        if gate_chi2_prob is not None:
            gate_chi2_prob = _finite("gate_chi2_prob", gate_chi2_prob)
            if not 0.0 < gate_chi2_prob < 1.0:
                raise InsConfigError("gate_chi2_prob must be in (0, 1) or None, got %r" % gate_chi2_prob)
        self.gate_chi2_prob = gate_chi2_prob
        self._gate = {}
        if int(reacquire_after) != reacquire_after or reacquire_after < 0:
            raise InsConfigError("reacquire_after must be an integer >= 0, got %r" % (reacquire_after,))
        self.reacquire_after = int(reacquire_after)
        self.reacquire_tol_sigma = _finite("reacquire_tol_sigma", reacquire_tol_sigma, positive=True)
        self.heading_speed_mps = _finite("heading_speed_mps", heading_speed_mps, positive=True)
        self.heading_offset_rad = _finite("heading_offset_rad", heading_offset_rad)
        self.reanchor_m = _finite("reanchor_m", reanchor_m, positive=True)
        self.smoother_interval_s = _finite("smoother_interval_s", smoother_interval_s, positive=True)
        self.name = name
        n = self.n
        self._nom = np.zeros(k.NOM_SIZE)
        self._P = np.zeros(n * n)
        self._prm = np.zeros(k.PRM_SIZE)
        self._work = np.zeros(k.work_size(n))
        self._phi = np.eye(n).ravel()
        self._dx = np.zeros(n)
        self._z = np.zeros(6)
        self._H = np.zeros(6 * n)
        self._R = np.zeros(36)
        self._uwork = np.zeros(ekf.update_work_size(n, 6))
        self._last_gyro = np.zeros(3)
        self._set_prm()
        self._hist = _History(n, smoother_capacity, smoother_path) if smoother else None
        self._epoch_open = False
        self._t_epoch = None
        self.initialised = False
        self.heading_aligned = False
        self.t_s = None
        self.n_reanchors = 0
        self.n_resets = 0
        self.rejected = {}
        self._pending = {}
        self._t_last_accept = {}
        self._updated = False

    # ------------------------------------------------------------------
    def allocate_smoother(self, capacity, path=None):
        """Replace the (empty) smoother history before :meth:`initialise`: ``capacity`` epochs, in memory
        or, with ``path``, in ``np.memmap`` files ``<path>.<array>.npy`` (e.g. sized from a known bound)."""
        if self._hist is None:
            raise InsConfigError("Ins15Filter.allocate_smoother: construct the filter with smoother=True")
        if self.initialised:
            raise InsStateError("Ins15Filter.allocate_smoother: call it before initialise()")
        self._hist = _History(self.n, capacity, path)

    def _set_prm(self):
        s = self.noise
        p = self._prm
        p[k.PRM_GYRO_ARW] = s.gyro_arw_radps_rthz
        p[k.PRM_ACC_VRW] = s.accel_vrw_mps2_rthz
        p[k.PRM_BG_SIGMA] = s.gyro_bias_instability_radps
        p[k.PRM_BG_TAU] = s.gyro_bias_tau_s
        p[k.PRM_BA_SIGMA] = s.accel_bias_instability_mps2
        p[k.PRM_BA_TAU] = s.accel_bias_tau_s
        p[k.PRM_SG_RW] = s.gyro_scale_rw_rths
        p[k.PRM_SA_RW] = s.accel_scale_rw_rths

    def _require(self, what):
        if not self.initialised:
            raise InsStateError("Ins15Filter(%r).%s called before initialise()" % (self.name, what))

    @property
    def P(self):
        """The error covariance as an ``(n, n)`` view."""
        return self._P.reshape(self.n, self.n)

    def _gate_threshold(self, m):
        if self.gate_chi2_prob is None:
            return 0.0
        if m not in self._gate:
            self._gate[m] = ekf.chi2_quantile_int(self.gate_chi2_prob, m)
        return self._gate[m]

    # ------------------------------------------------------------------
    # initialisation and alignment
    # ------------------------------------------------------------------
    def initialise(self, t_s, lat_deg, lon_deg, alt_hae_m, vel_n_mps=(0.0, 0.0, 0.0), roll_rad=0.0,
                   pitch_rad=0.0, yaw_rad=None, *, sigma_pos_m=10.0, sigma_vel_mps=1.0,
                   sigma_tilt_rad=deg_to_rad(5.0), sigma_yaw_rad=math.pi, gyro_bias_radps=(0.0, 0.0, 0.0),
                   accel_bias_mps2=(0.0, 0.0, 0.0)):
        """Start at a position (degrees, ellipsoidal height) with a velocity and attitude.

        ``yaw_rad`` None leaves the heading unaligned (yaw 0 with
        ``sigma_yaw_rad``) until :meth:`set_heading` or a GNSS velocity above
        ``heading_speed_mps``.  Biases start at the given values with the
        turn-on sigmas of the noise figures.
        """
        lat = deg_to_rad(_finite("initialise.lat_deg", lat_deg))
        lon = deg_to_rad(_finite("initialise.lon_deg", lon_deg))
        h = _finite("initialise.alt_hae_m", alt_hae_m)
        v = _vec3("initialise.vel_n_mps", vel_n_mps)
        roll = _finite("initialise.roll_rad", roll_rad)
        pitch = _finite("initialise.pitch_rad", pitch_rad)
        self.heading_aligned = yaw_rad is not None
        yaw = 0.0 if yaw_rad is None else _finite("initialise.yaw_rad", yaw_rad)
        nom = self._nom
        nom[:] = 0.0
        nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (lat, lon, h)
        nom[k.NOM_VEL:k.NOM_VEL + 3] = v
        nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(roll, pitch, yaw)
        nom[k.NOM_BG:k.NOM_BG + 3] = _vec3("initialise.gyro_bias_radps", gyro_bias_radps)
        nom[k.NOM_BA:k.NOM_BA + 3] = _vec3("initialise.accel_bias_mps2", accel_bias_mps2)
        s = self.noise
        d = np.zeros(self.n)
        d[k.POS:k.POS + 3] = _finite("sigma_pos_m", sigma_pos_m, positive=True) ** 2
        d[k.VEL:k.VEL + 3] = _finite("sigma_vel_mps", sigma_vel_mps, positive=True) ** 2
        d[k.ATT:k.ATT + 2] = _finite("sigma_tilt_rad", sigma_tilt_rad, positive=True) ** 2
        d[k.ATT + 2] = _finite("sigma_yaw_rad", sigma_yaw_rad, positive=True) ** 2
        d[k.BG:k.BG + 3] = max(s.gyro_bias_sigma0_radps, 1e-9) ** 2
        d[k.BA:k.BA + 3] = max(s.accel_bias_sigma0_mps2, 1e-9) ** 2
        if self.scale_factors:
            d[k.SG:k.SG + 3] = max(s.gyro_scale_sigma0, 1e-9) ** 2
            d[k.SA:k.SA + 3] = max(s.accel_scale_sigma0, 1e-9) ** 2
        self._P[:] = np.diag(d).ravel()
        self.t_s = None if t_s is None else float(t_s)
        self.initialised = True
        self._pending = {}
        self._t_last_accept = {}
        if self._hist is not None:
            self._hist.count = 0
            self._epoch_open = False
            self._begin_epoch()

    def align_static(self, acc_mean_b_mps2, gyro_mean_b_radps, *, n_samples=None, rate_hz=None):
        """Static alignment: roll and pitch by levelling, gyro bias from the mean rate (Groves 5.6.1).

        ``roll, pitch`` from :func:`hybridnav.core.ins15.level_from_accel`;
        the gyro bias is the mean rate minus the Earth rate resolved in the
        levelled body frame with the current yaw (exact when the heading is
        known; otherwise the horizontal Earth rate, at most 7.3e-5 rad/s, is
        left in the bias uncertainty).  The tilt sigma becomes the
        accelerometer bias sigma over g; with ``n_samples`` and ``rate_hz`` the
        gyro-bias sigma becomes that of the mean of white noise,
        ``ARW sqrt(rate / n)`` (plus the unknown-heading Earth-rate term).
        """
        self._require("align_static")
        f = _vec3("align_static.acc_mean_b_mps2", acc_mean_b_mps2)
        w = _vec3("align_static.gyro_mean_b_radps", gyro_mean_b_radps)
        roll, pitch = k.level_from_accel(f[0] - self._nom[k.NOM_BA], f[1] - self._nom[k.NOM_BA + 1],
                                         f[2] - self._nom[k.NOM_BA + 2])
        _, _, yaw = self.attitude_rad()
        q = quat_from_euler(roll, pitch, yaw)
        self._nom[k.NOM_Q:k.NOM_Q + 4] = q
        lat, _, _ = self.geodetic_rad_m()
        c = np.array(dcm_from_quat(q)).reshape(3, 3)
        w_ie_b = c.T @ np.array(earth_rate_n(lat))
        self._nom[k.NOM_BG:k.NOM_BG + 3] = np.array(w) - w_ie_b
        P = self.P
        s = self.noise
        g = STANDARD_GRAVITY_MPS2
        tilt_var = (max(s.accel_bias_sigma0_mps2, 1e-9) / g) ** 2
        bg_var = 0.0
        if n_samples is not None and rate_hz is not None:
            bg_var = s.gyro_arw_radps_rthz ** 2 * float(rate_hz) / float(n_samples)
        if not self.heading_aligned:
            bg_var += (WGS84_OMEGA_IE_RADPS * math.cos(lat)) ** 2
        if n_samples is None:
            bg_var = max(bg_var, s.gyro_bias_instability_radps ** 2)
        for i in range(2):
            a = k.ATT + i
            P[a, :] = 0.0
            P[:, a] = 0.0
            P[a, a] = tilt_var
        for i in range(3):
            b = k.BG + i
            P[b, :] = 0.0
            P[:, b] = 0.0
            P[b, b] = max(bg_var, 1e-14)
        # the tilt error is the accelerometer bias seen through gravity; they are left
        # uncorrelated (conservative), the tilt variance being the bias variance over g^2
        self._updated = True

    def set_heading(self, yaw_rad, sigma_rad):
        """Set the yaw (true north, ZYX) keeping roll and pitch; its covariance row becomes ``sigma^2`` only.

        For a magnetometer heading, the IMU's AHRS yaw, or the GNSS course
        (done automatically, :class:`GnssVelocity` above ``heading_speed_mps``).
        """
        self._require("set_heading")
        yaw = _finite("set_heading.yaw_rad", yaw_rad)
        sigma = _finite("set_heading.sigma_rad", sigma_rad, positive=True)
        roll, pitch, _ = self.attitude_rad()
        self._nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(roll, pitch, yaw)
        P = self.P
        a = k.ATT + 2
        P[a, :] = 0.0
        P[:, a] = 0.0
        P[a, a] = sigma * sigma
        self.heading_aligned = True
        self._updated = True

    # ------------------------------------------------------------------
    # propagation
    # ------------------------------------------------------------------
    def _check_status(self, st, what):
        if st != k.STATUS_OK:
            reason = _INS_STATUS.get(st, "status_%d" % st)
            self.rejected[reason] = self.rejected.get(reason, 0) + 1
            raise InsStateError("Ins15Filter(%r).%s: kernel status %s" % (self.name, what, reason))

    def _before_propagate(self):
        if self._hist is not None and self._epoch_open:
            self._finalise_epoch()

    def _after_propagate(self, t_s):
        self.t_s = t_s
        self._maybe_reanchor()
        if self._hist is not None and self._t_epoch is not None and t_s is not None:
            if t_s - self._t_epoch >= self.smoother_interval_s - 1e-9:
                self._begin_epoch()

    def propagate(self, t_s, dt_s, gyro_radps, acc_mps2):
        """Propagate by ``dt_s`` with the raw gyro [rad/s] and accelerometer [m/s^2] sample at ``t_s``.

        Increments are formed by the trapezoidal rule with the previous sample
        (:func:`hybridnav.core.ins15.propagate_rates`).  Raises
        :class:`InsStateError` on bad input (nothing is changed then).
        """
        self._require("propagate")
        self._before_propagate()
        g0, g1, g2 = (float(v) for v in gyro_radps)
        a0, a1, a2 = (float(v) for v in acc_mps2)
        st = k.propagate_rates(self._nom, self._P, self.n, g0, g1, g2, a0, a1, a2, float(dt_s), self._prm,
                               self._phi, 1 if self._hist is not None else 0, self._work)
        self._check_status(st, "propagate")
        self._last_gyro[:] = (g0, g1, g2)
        self._after_propagate(t_s)

    def propagate_increments(self, t_s, dt_s, dtheta_rad, dv_mps):
        """Propagate with angle [rad] and velocity [m/s] increments over ``dt_s`` ending at ``t_s``.

        Do not mix with :meth:`propagate` in one run (the rate entry keeps its previous sample).
        """
        self._require("propagate_increments")
        self._before_propagate()
        t0, t1, t2 = (float(v) for v in dtheta_rad)
        v0, v1, v2 = (float(v) for v in dv_mps)
        dt = float(dt_s)
        st = k.propagate_increments(self._nom, self._P, self.n, t0, t1, t2, v0, v1, v2, dt, self._prm,
                                    self._phi, 1 if self._hist is not None else 0, self._work)
        self._check_status(st, "propagate_increments")
        if dt > 0.0:
            self._last_gyro[:] = (t0 / dt, t1 / dt, t2 / dt)
        self._after_propagate(t_s)

    def propagate_batch(self, t_s, gyro_radps, acc_mps2):
        """:meth:`propagate` over arrays (``t_s`` (N,), ``gyro_radps``/``acc_mps2`` (N, 3)) in compiled loops.

        ``dt`` of the first sample is ``t_s[0] - self.t_s``.  Smoother epochs
        and re-anchoring happen between chunks of at most
        ``smoother_interval_s`` / ``reanchor_m`` reach.
        """
        self._require("propagate_batch")
        t = np.ascontiguousarray(t_s, dtype=float)
        gyro = np.ascontiguousarray(gyro_radps, dtype=float)
        acc = np.ascontiguousarray(acc_mps2, dtype=float)
        if gyro.shape != (len(t), 3) or acc.shape != (len(t), 3):
            raise InsConfigError("propagate_batch: gyro_radps and acc_mps2 must be (N, 3) with N = len(t_s)")
        if len(t) == 0:
            return
        if self.t_s is None:
            raise InsStateError("propagate_batch: the filter has no time yet (initialise with t_s)")
        dt = np.diff(np.concatenate([[self.t_s], t]))
        # chunks: 1 s of data at most, so re-anchoring and smoother epochs stay timely
        i = 0
        N = len(t)
        while i < N:
            j = int(np.searchsorted(t, t[i] + min(self.smoother_interval_s, 1.0) - 1e-9, side="left")) + 1
            j = min(max(j, i + 1), N)
            self._before_propagate()
            st, kk = k.propagate_rates_batch(self._nom, self._P, self.n, gyro, acc, dt, i, j, self._prm,
                                             self._phi, 1 if self._hist is not None else 0, self._work)
            if kk > i:
                self._last_gyro[:] = gyro[kk - 1]
                self.t_s = float(t[kk - 1])
            self._check_status(st, "propagate_batch (sample %d)" % kk)
            self._after_propagate(float(t[j - 1]))
            i = j

    def _maybe_reanchor(self):
        """Move the offset origin to the current position (double precision, host side); P is kept."""
        # the compiled run (core/ins15_run.py) decides and moves with the same two kernels
        if not ins15_run.reanchor_due(self._nom, self.reanchor_m):
            return
        ins15_run.reanchor(self._nom)
        self.n_reanchors += 1

    # ------------------------------------------------------------------
    # updates
    # ------------------------------------------------------------------
    def update(self, model, t_s=None):
        """Apply a measurement model at the current time; returns an :class:`UpdateResult`.

        The error state is zero before the update (closed loop); after an
        accepted update it is injected into the nominal state and reset.
        """
        self._require("update")
        if not isinstance(model, _Model):
            raise InsConfigError("Ins15Filter.update: expected a measurement model, got %r" % (model,))
        t = self.t_s if t_s is None else float(t_s)
        if not self.heading_aligned:
            if model.kind in ("gnss_position", "gnss_velocity"):
                return self._update_unaligned(model, t)
            if model.kind == "attitude" and model.angles_rad[2] is not None:
                # a magnetometer / AHRS yaw before any heading: take it as the initial heading
                self.set_heading(model.angles_rad[2], model.sigmas_rad[2])
                return UpdateResult("heading_init", None, 1)
            if model.kind in ("nhc", "odometer"):
                # vehicle-frame constraints are meaningless with an unknown yaw
                self.rejected["unaligned"] = self.rejected.get("unaligned", 0) + 1
                return UpdateResult("unaligned", None, 0)
        n = self.n
        m = model.fill(self._nom, n, self._z, self._H, self._R, self._last_gyro)
        self._dx[:] = 0.0
        self._begin_epoch_for_update()
        st, nis = ekf.ekf_update(self._dx, self._P, n, self._z, self._H, self._R, m,
                                 self._gate_threshold(m), self._uwork)
        if st == ekf.STATUS_OK:
            self._apply_dx()
            self._pending.pop(model.kind, None)
            self._t_last_accept[model.kind] = t
            return UpdateResult("ok", nis, m)
        reason = _EKF_STATUS.get(st, "status_%d" % st)
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        if st == ekf.STATUS_GATE_REJECTED and model.reset_block is not None and self.reacquire_after > 0:
            if self._reacquire(model, m, t):
                return UpdateResult("reset", nis, m)
        return UpdateResult(reason, nis, m)

    def _apply_dx(self):
        k.inject_error(self._nom, self._dx, self.n)
        if self._hist is not None:
            self._hist.u[self._hist.count - 1] += self._dx
        self._dx[:] = 0.0
        self._updated = True

    def _reset_block(self, off, z, R_diag):
        """Add ``z`` to the nominal block at ``off`` (through the injection) and set its covariance."""
        self._dx[:] = 0.0
        self._dx[off:off + 3] = z
        self._apply_dx()
        P = self.P
        P[off:off + 3, :] = 0.0
        P[:, off:off + 3] = 0.0
        for i in range(3):
            P[off + i, off + i] = R_diag[i]

    def _update_unaligned(self, model, t):
        """Before the heading is known: GNSS resets position / velocity; fast enough velocity sets the heading."""
        n = self.n
        m = model.fill(self._nom, n, self._z, self._H, self._R, self._last_gyro)
        self._begin_epoch_for_update()
        r_diag = [self._R[i * m + i] for i in range(3)]
        if model.kind == "gnss_position":
            self._reset_block(k.POS, self._z[:3].copy(), r_diag)
            return UpdateResult("reset_unaligned", None, m)
        v = model.vel_n_mps
        speed = math.hypot(v[0], v[1])
        self._reset_block(k.VEL, self._z[:3].copy(), r_diag)
        if speed >= self.heading_speed_mps:
            sig_v = math.hypot(model.sigma_ned_mps[0], model.sigma_ned_mps[1])
            sigma_yaw = math.hypot(math.atan2(sig_v, speed), deg_to_rad(2.0))  # + sideslip allowance
            self.set_heading(math.atan2(v[1], v[0]) - self.heading_offset_rad, sigma_yaw)
            return UpdateResult("heading_init", None, m)
        return UpdateResult("reset_unaligned", None, m)

    def _reacquire(self, model, m, t):
        """Remember a gate-rejected fix; reset to it after ``reacquire_after`` consistent ones (module docstring)."""
        z = self._z[:3].copy()
        r_diag = np.array([self._R[i * m + i] for i in range(3)])
        pend = self._pending.setdefault(model.kind, [])
        pend.append((t, z, r_diag))
        if len(pend) < self.reacquire_after:
            return False
        pend[:] = pend[-self.reacquire_after:]
        t_last, z_last, r_last = pend[-1]
        vel_sig = np.sqrt(np.maximum(np.diag(self.P)[k.VEL:k.VEL + 3], 0.0))
        for (ti, zi, ri) in pend[:-1]:
            tol = self.reacquire_tol_sigma * np.sqrt(ri + r_last)
            if model.reset_block == "pos" and ti is not None and t_last is not None:
                tol = tol + 3.0 * vel_sig * abs(t_last - ti)
            if np.any(np.abs(zi - z_last) > tol):
                pend[:] = pend[-1:]  # start over from the newest
                return False
        off = k.POS if model.reset_block == "pos" else k.VEL
        self._reset_block(off, z_last, r_last)
        if model.reset_block == "pos":
            t_acc = self._t_last_accept.get(model.kind)
            span = max(t_last - t_acc, 1.0) if (t_acc is not None and t_last is not None) else 10.0
            drift = float(np.linalg.norm(z_last)) / span
            P = self.P
            for i in range(3):
                a = k.VEL + i
                P[a, a] = max(P[a, a], drift * drift)
        self._pending.pop(model.kind, None)
        self._t_last_accept[model.kind] = t
        self.n_resets += 1
        return True

    # ------------------------------------------------------------------
    # smoother epochs
    # ------------------------------------------------------------------
    def _begin_epoch(self):
        h = self._hist
        if h is None:
            return
        if self._epoch_open:
            self._finalise_epoch()
        r = h.new_row()
        h.t[r] = -math.inf if self.t_s is None else self.t_s
        h.Pp[r] = self._P
        h.phi[r] = self._phi
        h.u[r] = 0.0
        h.Pf[r] = self._P
        h.nom[r] = self._nom
        self._phi[:] = np.eye(self.n).ravel()
        self._epoch_open = True
        self._t_epoch = self.t_s

    def _begin_epoch_for_update(self):
        """Updates at one time share an epoch; an update at a new time opens one (smoother model)."""
        h = self._hist
        if h is None:
            return
        t = -math.inf if self.t_s is None else self.t_s
        if self._epoch_open and h.t[h.count - 1] == t:
            return
        self._begin_epoch()

    def _finalise_epoch(self):
        h = self._hist
        r = h.count - 1
        h.Pf[r] = self._P
        h.nom[r] = self._nom
        self._epoch_open = False

    def smooth(self):
        """RTS backward pass over the stored epochs (needs ``smoother=True``).

        Returns
        -------
        dict of arrays over the epochs: ``t_s``; forward (filtered) and
        smoothed ``lat_deg``, ``lon_deg``, ``alt_hae_m``, ``vel_n_mps`` (N, 3),
        ``euler_rad`` (N, 3: roll, pitch, yaw), ``sigma_pos_ned_m`` (N, 3),
        ``sigma_vel_ned_mps`` (N, 3), ``sigma_att_rad`` (N, 3), under the keys
        ``"forward"`` and ``"smoothed"``; and ``"smoothed_dx"`` (N, n), the
        smoothed error relative to the forward solution.
        """
        h = self._hist
        if h is None:
            raise InsStateError("Ins15Filter.smooth: construct the filter with smoother=True")
        if self._epoch_open:
            self._finalise_epoch()
        N = h.count
        n = self.n
        dx_s = np.zeros((N, n))
        P_s_next = np.array(h.Pf[N - 1])
        P_s = np.zeros(n * n)
        diag_s = np.zeros((N, n))
        diag_s[N - 1] = np.diag(P_s_next.reshape(n, n))
        work = np.zeros(rts_work_size(n))
        e = np.zeros(n)
        for i in range(N - 2, -1, -1):
            e[:] = dx_s[i + 1] + h.u[i + 1]
            st = rts_backward_step(h.Pf[i], h.Pp[i + 1], h.phi[i + 1], P_s_next, e, n, dx_s[i], P_s, work)
            if st != 0:
                raise InsStateError("Ins15Filter.smooth: RTS step failed at epoch %d (status %d)" % (i, st))
            P_s_next[:] = P_s
            diag_s[i] = np.diag(P_s.reshape(n, n))
        diag_f = np.array([np.diag(h.Pf[i].reshape(n, n)) for i in range(N)])
        fwd = self._solutions(h.nom[:N], diag_f)
        nom_s = np.array(h.nom[:N])
        for i in range(N):
            k.inject_error(nom_s[i], dx_s[i], n)
        smo = self._solutions(nom_s, diag_s)
        return {"t_s": np.array(h.t[:N]), "forward": fwd, "smoothed": smo, "smoothed_dx": dx_s}

    @staticmethod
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

    # ------------------------------------------------------------------
    # read-out
    # ------------------------------------------------------------------
    def geodetic_rad_m(self):
        """``(lat_rad, lon_rad, alt_hae_m)`` of the IMU."""
        return k.nominal_geodetic(self._nom)

    def velocity_ned_mps(self):
        return self._nom[k.NOM_VEL:k.NOM_VEL + 3].copy()

    def quaternion(self):
        return self._nom[k.NOM_Q:k.NOM_Q + 4].copy()

    def attitude_rad(self):
        """ZYX ``(roll, pitch, yaw)`` [rad] of ``C_nb``."""
        return euler_from_quat(tuple(self._nom[k.NOM_Q:k.NOM_Q + 4]))

    def gyro_bias_radps(self):
        return self._nom[k.NOM_BG:k.NOM_BG + 3].copy()

    def accel_bias_mps2(self):
        return self._nom[k.NOM_BA:k.NOM_BA + 3].copy()

    def gyro_scale(self):
        return self._nom[k.NOM_SG:k.NOM_SG + 3].copy()

    def accel_scale(self):
        return self._nom[k.NOM_SA:k.NOM_SA + 3].copy()

    def nominal(self):
        """A copy of the nominal-state buffer (layout ``NOM_*`` of :mod:`hybridnav.core.ins15`)."""
        return self._nom.copy()

    def error_vs_truth(self, lat_rad, lon_rad, alt_hae_m, vel_n_mps, q_nb_true):
        """Error state ``true - estimated`` (position, velocity, attitude psi) from a truth point."""
        nom = self._nom
        pn = curvilinear_offset_from_geodetic(lat_rad, lon_rad, alt_hae_m, *nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3])
        e = np.zeros(9)
        e[0:3] = np.array(pn) - nom[k.NOM_POS:k.NOM_POS + 3]
        e[3:6] = np.asarray(vel_n_mps, dtype=float) - nom[k.NOM_VEL:k.NOM_VEL + 3]
        e[6:9] = k.attitude_error(tuple(q_nb_true), tuple(nom[k.NOM_Q:k.NOM_Q + 4]))
        return e

    def solution(self, t_s=None):
        """The current solution as a :class:`hybridnav.sensors.records.NavSolution` (position at the IMU).

        ``update`` is True when an update (or alignment step) happened since the last solution.
        """
        self._require("solution")
        lat, lon, h = self.geodetic_rad_m()
        v = self._nom[k.NOM_VEL:k.NOM_VEL + 3]
        roll, pitch, yaw = self.attitude_rad()
        p = np.diag(self.P)
        sol = NavSolution(
            t_s=self.t_s if t_s is None else t_s,
            lat_deg=rad_to_deg(lat), lon_deg=rad_to_deg(lon), alt_hae_m=h,
            vel_north_mps=float(v[0]), vel_east_mps=float(v[1]), vel_down_mps=float(v[2]),
            roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
            update=self._updated,
            sigma_north_m=math.sqrt(max(p[k.POS], 0.0)),
            sigma_east_m=math.sqrt(max(p[k.POS + 1], 0.0)),
            sigma_down_m=math.sqrt(max(p[k.POS + 2], 0.0)),
            source=self.name,
        )
        self._updated = False
        return sol

    def snapshot(self):
        """Copy of everything :meth:`restore` needs to return to this instant (smoother history: its length)."""
        return {
            "nom": self._nom.copy(), "P": self._P.copy(), "phi": self._phi.copy(),
            "t_s": self.t_s, "initialised": self.initialised, "heading_aligned": self.heading_aligned,
            "last_gyro": self._last_gyro.copy(), "updated": self._updated,
            "pending": {kk: list(v) for kk, v in self._pending.items()},
            "t_last_accept": dict(self._t_last_accept),
            "hist_count": None if self._hist is None else self._hist.count,
            "epoch_open": self._epoch_open, "t_epoch": self._t_epoch,
        }

    def restore(self, snap):
        """Return to a :meth:`snapshot` (copies in; the snapshot stays reusable)."""
        self._nom[:] = snap["nom"]
        self._P[:] = snap["P"]
        self._phi[:] = snap["phi"]
        self.t_s = snap["t_s"]
        self.initialised = snap["initialised"]
        self.heading_aligned = snap["heading_aligned"]
        self._last_gyro[:] = snap["last_gyro"]
        self._updated = snap["updated"]
        self._pending = {kk: list(v) for kk, v in snap["pending"].items()}
        self._t_last_accept = dict(snap["t_last_accept"])
        if self._hist is not None and snap["hist_count"] is not None:
            self._hist.count = snap["hist_count"]
        self._epoch_open = snap["epoch_open"]
        self._t_epoch = snap["t_epoch"]


# ---------------------------------------------------------------------------
# Stationary detector
# ---------------------------------------------------------------------------
class StationaryDetector:
    """Standstill from a sliding window of raw IMU samples (Groves section 16.2.2, "moving variance").

    Stationary when, over the last ``window`` samples, the standard deviation
    of the specific-force magnitude is below ``acc_std_mps2``, its mean is
    within ``acc_mean_tol_mps2`` of ``gravity_mps2``, and the standard
    deviation of the gyro norm is below ``gyro_std_radps`` and its mean below
    ``gyro_mean_max_radps`` (a gyro bias sits in the mean: set it above the
    turn-on bias).
    """

    def __init__(self, window=50, acc_std_mps2=0.05, gyro_std_radps=deg_to_rad(0.5),
                 acc_mean_tol_mps2=0.3, gyro_mean_max_radps=deg_to_rad(3.0), gravity_mps2=STANDARD_GRAVITY_MPS2):
        if int(window) != window or window < 2:
            raise InsConfigError("StationaryDetector.window must be an integer >= 2, got %r" % (window,))
        self.window = int(window)
        self.acc_std_mps2 = _finite("acc_std_mps2", acc_std_mps2, positive=True)
        self.gyro_std_radps = _finite("gyro_std_radps", gyro_std_radps, positive=True)
        self.acc_mean_tol_mps2 = _finite("acc_mean_tol_mps2", acc_mean_tol_mps2, positive=True)
        self.gyro_mean_max_radps = _finite("gyro_mean_max_radps", gyro_mean_max_radps, positive=True)
        self.gravity_mps2 = _finite("gravity_mps2", gravity_mps2, positive=True)
        self._acc = np.zeros((self.window, 3))
        self._gyro = np.zeros((self.window, 3))
        self._count = 0

    def push(self, gyro_radps, acc_mps2):
        """Add one sample; returns True when the window is full and stationary."""
        i = self._count % self.window
        self._acc[i] = acc_mps2
        self._gyro[i] = gyro_radps
        self._count += 1
        return self.stationary()

    def stationary(self):
        if self._count < self.window:
            return False
        am = np.linalg.norm(self._acc, axis=1)
        gm = np.linalg.norm(self._gyro, axis=1)
        return bool(am.std() < self.acc_std_mps2 and abs(am.mean() - self.gravity_mps2) < self.acc_mean_tol_mps2
                    and gm.std() < self.gyro_std_radps and gm.mean() < self.gyro_mean_max_radps)

    def means(self):
        """Window means ``(gyro_radps (3,), acc_mps2 (3,))`` (for :meth:`Ins15Filter.align_static` and ZARU)."""
        return self._gyro.mean(axis=0), self._acc.mean(axis=0)
