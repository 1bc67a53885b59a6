"""Measurement models as objects: a filter asks one for ``(z, H, R)`` and does only the algebra.

A new aiding source is a new model here, never an edit of a filter
(:class:`hybridnav.fusion.ins.Ins15Filter.update`, :class:`hybridnav.fusion.filters.Ahrs9Filter.update`).
Each model holds its measured values in SI units (degrees converted at the edge) and
``fill_ins15(nom, n, z, H, R, gyro_radps)`` fills the buffers of
:func:`hybridnav.core.ekf.ekf_update` from the error-state INS's nominal state through its
kernel in :mod:`hybridnav.core.measurements` (the pipeline's compiled loop calls the same
kernels).  :class:`GnssFix` is the one measurement the seed's 9-state filter takes: position and
velocity in one batch (seed section 4.1.3).  Conventions in :mod:`hybridnav`.
"""

import math

import numpy as np

from hybridnav.core import measurements as meas
from hybridnav.core.constants import deg_to_rad
from hybridnav.core.ins15_filter import FC_ODOMETER_HISTORY_S, drop_last_row, odometer_rows

GNSS_KINDS = ("gnss_position", "gnss_velocity")


class MeasurementError(ValueError):
    """A measurement value or setting out of its domain (the message names it)."""


def finite(name, value, positive=False):
    """``value`` as a float, checked finite (and > 0 with ``positive``); raises :class:`MeasurementError`."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise MeasurementError("%s: expected a number, got %r" % (name, value)) from None
    if not math.isfinite(value) or (positive and not value > 0.0):
        raise MeasurementError("%s: expected a finite number%s, got %r" % (name, " > 0" if positive else "", value))
    return value


def vector3(name, value, positive=False):
    """Three finite floats (each > 0 with ``positive``)."""
    try:
        vals = [float(v) for v in value]
    except (TypeError, ValueError):
        raise MeasurementError("%s: expected 3 numbers, got %r" % (name, value)) from None
    if len(vals) != 3:
        raise MeasurementError("%s: expected 3 numbers, got %r" % (name, value))
    return tuple(finite("%s[%d]" % (name, i), v, positive) for i, v in enumerate(vals))


def rotation3(name, value):
    """A 3x3 rotation matrix (nested or 9 row-major numbers) as a contiguous 9-vector."""
    a = np.asarray(value, dtype=float)
    if a.shape == (9,):
        a = a.reshape(3, 3)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise MeasurementError("%s: expected a finite 3x3 rotation matrix, got %r" % (name, value))
    if np.max(np.abs(a @ a.T - np.eye(3))) > 1e-6:
        raise MeasurementError("%s: not a rotation matrix (C C^T differs from I by > 1e-6)" % name)
    return np.ascontiguousarray(a.ravel())


class UpdateResult:
    """What an update did: ``status`` ("ok"; "rejected" by the gate; "reset" (a re-acquisition);
    "heading_init"; "reset_unaligned" (GNSS before the heading is known); "unaligned" (a
    vehicle-frame constraint before the heading is known, skipped); or a kernel status name),
    the ``nis`` and the rows ``m``."""

    ACCEPTED = ("ok", "reset", "heading_init", "reset_unaligned")

    def __init__(self, status, nis, m):
        self.status = status
        self.nis = nis
        self.m = m

    @property
    def accepted(self):
        return self.status in self.ACCEPTED

    def __repr__(self):
        return "UpdateResult(status=%r, nis=%r, m=%r)" % (self.status, self.nis, self.m)


class Measurement:
    """Base class: ``kind`` names the model; ``reset_block`` is what a re-acquisition resets."""

    kind = "measurement"
    reset_block = None

    def fill_ins15(self, nom, n, z, H, R, gyro_radps):  # pragma: no cover - interface
        raise MeasurementError("%s is not a measurement of the strapdown INS" % type(self).__name__)

    def zhr(self, nom, n, gyro_radps=(0.0, 0.0, 0.0)):
        """``(z, H, R)`` as new arrays (``z`` (m,), ``H`` (m, n), ``R`` (m, m)) for the nominal state ``nom``."""
        z = np.zeros(6)
        H = np.zeros(6 * n)
        R = np.zeros(36)
        m = self.fill_ins15(nom, n, z, H, R, np.asarray(gyro_radps, dtype=float))
        return z[:m].copy(), H[:m * n].reshape(m, n).copy(), R[:m * m].reshape(m, m).copy()


class GnssPosition(Measurement):
    """GNSS antenna position: geodetic fix, NED sigmas [m], body lever arm IMU -> antenna [m]."""

    kind = "gnss_position"
    reset_block = "pos"

    def __init__(self, lat_deg, lon_deg, alt_hae_m, sigma_ned_m, lever_arm_b_m=(0.0, 0.0, 0.0)):
        self.lat_deg = finite("GnssPosition.lat_deg", lat_deg)
        self.lon_deg = finite("GnssPosition.lon_deg", lon_deg)
        self.alt_hae_m = finite("GnssPosition.alt_hae_m", alt_hae_m)
        self.sigma_ned_m = vector3("GnssPosition.sigma_ned_m", sigma_ned_m, positive=True)
        self.lever_arm_b_m = vector3("GnssPosition.lever_arm_b_m", lever_arm_b_m)

    def fill_ins15(self, nom, n, z, H, R, gyro_radps):
        s = self.sigma_ned_m
        la = self.lever_arm_b_m
        return meas.gnss_position(nom, n, deg_to_rad(self.lat_deg), deg_to_rad(self.lon_deg), self.alt_hae_m,
                                  s[0], s[1], s[2], la[0], la[1], la[2], z, H, R)


class GnssVelocity(Measurement):
    """GNSS antenna velocity (NED [m/s]) with sigmas and lever arm; a None down component is not
    measured (RMC speed and course); ``gyro_radps`` None: the last IMU sample."""

    kind = "gnss_velocity"
    reset_block = "vel"

    def __init__(self, vel_n_mps, sigma_ned_mps, lever_arm_b_m=(0.0, 0.0, 0.0), gyro_radps=None):
        vel = tuple(vel_n_mps)
        if len(vel) == 3 and vel[2] is None:
            vel = (vel[0], vel[1], math.nan)
            self.vel_n_mps = vector3("GnssVelocity.vel_n_mps", vel[:2] + (0.0,))[:2] + (math.nan,)
        else:
            self.vel_n_mps = vector3("GnssVelocity.vel_n_mps", vel)
        self.sigma_ned_mps = vector3("GnssVelocity.sigma_ned_mps", sigma_ned_mps, positive=True)
        self.lever_arm_b_m = vector3("GnssVelocity.lever_arm_b_m", lever_arm_b_m)
        self.gyro_radps = None if gyro_radps is None else vector3("GnssVelocity.gyro_radps", gyro_radps)

    def fill_ins15(self, nom, n, z, H, R, gyro_radps):
        g = gyro_radps if self.gyro_radps is None else self.gyro_radps
        v = self.vel_n_mps
        s = self.sigma_ned_mps
        la = self.lever_arm_b_m
        m = meas.gnss_velocity(nom, n, v[0], v[1], 0.0 if math.isnan(v[2]) else v[2], s[0], s[1], s[2],
                               la[0], la[1], la[2], float(g[0]), float(g[1]), float(g[2]), z, H, R)
        if math.isnan(v[2]):
            m = drop_last_row(z, H, R, m, n)
        return m


class GnssFix(Measurement):
    """One GNSS fix, position and (optional) velocity, for the seed's filter's single batch update.

    ``vel_n_mps`` components may be None (not measured; a None down velocity is the seed's
    pseudo-measurement ``vD = 0`` where the filter keeps it); ``sigma_pos_m`` and
    ``sigma_vel_mps`` (north, east, down) None: the filter's own R (the seed's Pcov, Hcov, Vcov).
    The strapdown INS takes it as a :class:`GnssPosition` then a :class:`GnssVelocity`
    (:meth:`parts`).
    """

    kind = "gnss_fix"

    def __init__(self, lat_deg, lon_deg, alt_hae_m, vel_n_mps=(None, None, None), sigma_pos_m=None,
                 sigma_vel_mps=None):
        self.lat_deg = finite("GnssFix.lat_deg", lat_deg)
        self.lon_deg = finite("GnssFix.lon_deg", lon_deg)
        self.alt_hae_m = finite("GnssFix.alt_hae_m", alt_hae_m)
        vel = tuple(vel_n_mps)
        if len(vel) != 3:
            raise MeasurementError("GnssFix.vel_n_mps: expected 3 values (None: not measured), got %r" % (vel_n_mps,))
        self.vel_n_mps = tuple(None if v is None else finite("GnssFix.vel_n_mps", v) for v in vel)
        self.sigma_pos_m = None if sigma_pos_m is None else vector3("GnssFix.sigma_pos_m", sigma_pos_m, True)
        self.sigma_vel_mps = None if sigma_vel_mps is None else vector3("GnssFix.sigma_vel_mps", sigma_vel_mps, True)

    def parts(self, sigma_pos_default_m, sigma_vel_default_mps, lever_arm_b_m=(0.0, 0.0, 0.0), sigma_pos_floor_m=0.0,
              sigma_vel_floor_mps=0.0):
        """``[GnssPosition, GnssVelocity]`` (the velocity when its north and east components are
        given): the receiver's sigmas, or the defaults, raised to the floors (as the pipeline does)."""
        pos = [max(s, sigma_pos_floor_m) for s in (self.sigma_pos_m or sigma_pos_default_m)]
        out = [GnssPosition(self.lat_deg, self.lon_deg, self.alt_hae_m, pos, lever_arm_b_m)]
        if self.vel_n_mps[0] is not None and self.vel_n_mps[1] is not None:
            vel = [max(s, sigma_vel_floor_mps) for s in (self.sigma_vel_mps or sigma_vel_default_mps)]
            out.append(GnssVelocity(self.vel_n_mps, vel, lever_arm_b_m))
        return out


class NonHolonomic(Measurement):
    """Land-vehicle constraint: no lateral or vertical vehicle-frame velocity.

    ``C_vb`` maps body (IMU) vectors to the vehicle frame (x forward, y right, z down); identity
    when the IMU is mounted aligned.  ``sigma_mps`` is one sigma for both components, or a pair
    (lateral, vertical).  ``lever_arm_b_m``: from the IMU to the point where the constraint holds
    (a car: the middle of the rear axle), body axes [m]; that point's velocity ``v_b + omega x l``
    is constrained, with the filter's last gyro sample.
    """

    kind = "nhc"

    def __init__(self, C_vb=None, sigma_mps=0.1, lever_arm_b_m=(0.0, 0.0, 0.0)):
        self.C_vb = np.eye(3).ravel() if C_vb is None else rotation3("NonHolonomic.C_vb", C_vb)
        self.lever_arm_b_m = vector3("NonHolonomic.lever_arm_b_m", lever_arm_b_m)
        if np.ndim(sigma_mps) == 0:
            sigma_mps = (sigma_mps, sigma_mps)
        if len(sigma_mps) != 2:
            raise MeasurementError("NonHolonomic.sigma_mps: expected a number or (lateral, vertical)")
        self.sigma_mps = tuple(finite("NonHolonomic.sigma_mps", s, positive=True) for s in sigma_mps)

    def fill_ins15(self, nom, n, z, H, R, gyro_radps):
        la = self.lever_arm_b_m
        return meas.non_holonomic(nom, n, self.C_vb, self.sigma_mps[0], self.sigma_mps[1], la[0], la[1], la[2],
                                  float(gyro_radps[0]), float(gyro_radps[1]), float(gyro_radps[2]), z, H, R)


class ZeroVelocity(Measurement):
    """Zero-velocity update (standstill from a stationary detector)."""

    kind = "zupt"

    def __init__(self, sigma_mps=0.02):
        self.sigma_mps = finite("ZeroVelocity.sigma_mps", sigma_mps, positive=True)

    def fill_ins15(self, nom, n, z, H, R, gyro_radps):
        return meas.zero_velocity(nom, n, self.sigma_mps, z, H, R)


class ZeroAngularRate(Measurement):
    """Zero angular-rate update: the (window-mean) raw gyro of a static IMU observes the gyro bias.
    ``sigma_radps``: one 1-sigma for every axis, or three (x, y, z)."""

    kind = "zaru"

    def __init__(self, gyro_radps, sigma_radps):
        self.gyro_radps = vector3("ZeroAngularRate.gyro_radps", gyro_radps)
        if np.ndim(sigma_radps) == 0:
            sigma_radps = (sigma_radps,) * 3
        self.sigma_radps = vector3("ZeroAngularRate.sigma_radps", sigma_radps, positive=True)

    def fill_ins15(self, nom, n, z, H, R, gyro_radps):
        g = self.gyro_radps
        s = self.sigma_radps
        return meas.zero_angular_rate(nom, n, g[0], g[1], g[2], s[0], s[1], s[2], z, H, R)


class Odometer(Measurement):
    """Odometer forward speed [m/s] in the vehicle frame (``C_vb`` as :class:`NonHolonomic`), describing the
    vehicle ``delay_s`` before the update's time (0: current; :func:`hybridnav.core.measurements.odometer_speed`,
    which also applies the filter's odometer scale-factor state when it has one).  A delayed speed is
    predicted from the filter's own history of its speed (:func:`hybridnav.core.ins15_filter.odometer_rows`),
    which a filter keeps when configured with ``Ins15Config.odometer_delay_s`` > 0, up to
    :func:`hybridnav.core.constants.max_odometer_delay_s` back."""

    kind = "odometer"

    def __init__(self, speed_mps, sigma_mps, C_vb=None, delay_s=0.0):
        self.speed_mps = finite("Odometer.speed_mps", speed_mps)
        self.sigma_mps = finite("Odometer.sigma_mps", sigma_mps, positive=True)
        self.C_vb = np.eye(3).ravel() if C_vb is None else rotation3("Odometer.C_vb", C_vb)
        self.delay_s = finite("Odometer.delay_s", delay_s)
        if self.delay_s < 0.0:
            raise MeasurementError("Odometer.delay_s: expected >= 0, got %r" % (delay_s,))

    def fill_ins15(self, nom, n, z, H, R, gyro_radps):
        """The current speed's rows (a delayed one needs the filter's history: :meth:`fill_ins15_history`)."""
        if self.delay_s != 0.0:
            raise MeasurementError("Odometer.delay_s = %r: a delayed speed is predicted from the filter's history "
                                   "(Ins15Filter.update)" % (self.delay_s,))
        return meas.odometer_speed(nom, n, self.C_vb, self.speed_mps, self.sigma_mps, math.nan, z, H, R)

    def fill_ins15_history(self, fcfg, fs, t_s, nom, n, z, H, R):
        """The rows at ``t_s`` with the filter's history (``fcfg``, ``fs``: :mod:`hybridnav.core.ins15_filter`);
        0 when the history does not reach ``t_s - delay_s`` yet."""
        if self.delay_s != 0.0 and fcfg[FC_ODOMETER_HISTORY_S] <= 0.0:
            raise MeasurementError("Odometer.delay_s = %r: the filter keeps no history of its speed to predict it "
                                   "from (configure it with odometer_delay_s > 0)" % (self.delay_s,))
        return odometer_rows(fs, nom, n, self.C_vb, t_s, self.speed_mps, self.sigma_mps, self.delay_s, z, H, R)


class AttitudeMeasurement(Measurement):
    """Roll, pitch and/or yaw [rad] (ZYX, NED, true north) from an AHRS or magnetometer; None skips an angle.

    ``sigmas_rad`` is one sigma for all, or a triple (roll, pitch, yaw).
    """

    kind = "attitude"

    def __init__(self, roll_rad=None, pitch_rad=None, yaw_rad=None, sigmas_rad=deg_to_rad(1.0)):
        if np.ndim(sigmas_rad) == 0:
            sigmas_rad = (sigmas_rad,) * 3
        self.sigmas_rad = vector3("AttitudeMeasurement.sigmas_rad", sigmas_rad, positive=True)
        self.angles_rad = tuple(None if a is None else finite("AttitudeMeasurement angle", a)
                                for a in (roll_rad, pitch_rad, yaw_rad))
        if all(a is None for a in self.angles_rad):
            raise MeasurementError("AttitudeMeasurement: give at least one of roll_rad, pitch_rad, yaw_rad")

    def fill_ins15(self, nom, n, z, H, R, gyro_radps):
        a = self.angles_rad
        s = self.sigmas_rad
        use = [0 if v is None else 1 for v in a]
        vals = [0.0 if v is None else v for v in a]
        return meas.attitude_euler(nom, n, vals[0], vals[1], vals[2], s[0], s[1], s[2],
                                   use[0], use[1], use[2], z, H, R)
