"""The vehicle's vibration as a simulated IMU feels it (conventions in :mod:`hybridnav`).

A real IMU on a vehicle shakes: the engine at idle, the road and the wheels while moving. Its samples
carry that shaking on top of the vehicle's own motion, and a filter's stationary detector tells rest
from motion by it (the spread of the samples in its window). A simulator without it hands the filter an
IMU that rolls at constant speed as smoothly as it rests, which no IMU-only detector can tell apart.

The model: on each axis of the accelerometer and the gyro, the shaking is the change of a bounded
displacement-like sequence, ``x[k] = (s[k] w[k + 1] - s[k - 1] w[k]) / sqrt(2)``, with ``w``
standard normal and ``s[k]`` the sample's standard deviation at the vehicle's speed then. So each
sample has the standard deviation ``s`` (exactly, at a constant speed) and the shaking sums to no
drift: its sum over any stretch telescopes to its two ends, a velocity (or an angle) of spread
``s / rate``, where white noise of the same spread would random-walk. That is what a roof IMU's
shaking is: bounded, the mount swinging about where it sits (docs/results.md, "The gyro's white noise
per axis": the drive's roll and pitch rates scatter without walking). The spectrum rises to the
Nyquist frequency (a real car's lies at its wheel and engine orders, aliased at 100 Hz).

**The wheel lines** (optional: ``wheel_circumference_m``): a rolling wheel shakes the car at its rotation
frequency ``v / C`` and its harmonics, the line the vibration speedometer reads
(:mod:`hybridnav.sensors.wheel_vibration`). Each channel ``c`` and harmonic ``h`` adds
``A_ch(t) cos(2 pi h (integral of v / C) + phi_ch)``, ``phi_ch`` drawn uniform. Its level is a
carrier-to-noise density ratio ``wheel_line_cn0_dbhz[c, h]``: the line's power ``A^2 / 2`` over the
shaking's own one-sided density at the line's frequency, ``N0 = 2 (s^2 / rate) (1 - cos(2 pi f / rate))``
(the differenced sequence above). So the speedometer meets the drive's detection problem (the C/N0 of
``benchmarks/drive_wheel_lines.py``), not its amplitudes, which would stand out far more against this
shaking's spectrum than against the road's; at rest the line's frequency and its level are zero. All the
lines share one level fluctuation, ``wheel_line_fluctuation_db`` (1-sigma, a first-order Gauss-Markov
process of correlation time ``wheel_line_tau_s``): the line clear in stretches and buried in others, as on
the drive. Below ``wheel_line_full_speed_mps`` every line falls by ``wheel_line_fall_db_per_decade`` per decade
of speed (the drive's lines are flat from 9 to 16 m/s and gone at 5: a wheel's imbalance grows as the square of
its rate and the road's noise less fast). And the lines' frequency wanders about ``h v / C``: the rotation they follow is ``v (1 + e(t))``,
``e`` a first-order Gauss-Markov process of ``wheel_line_speed_jitter`` (1-sigma, a fraction) and
``wheel_line_jitter_tau_s`` (the four wheels' mix in a turn, slip, the tyres' flex; the drive's speedometer
estimates are 0.5 % off at the median, 0.85 % 1-sigma without its false tracks, correlated over 1.5 s). A line
at or above half the rate is left out (the IMU's own filter).

``s`` goes linearly from the ``idle`` figure at rest to the ``moving`` figure at ``full_speed_mps``
and stays there above it. The vibration enters the ideal specific force and rate before the IMU's error
model, so the scale factors and the range apply to it. Left out: its coupling through gravity (g times
the shaking's angle, whose spread is ``s / rate``: at the car's 6.3 deg/s of pitch shaking at 100 Hz,
0.063 deg, about 1 mg) and any correlation between two IMUs on one vehicle (each draws its own).
"""

import math

import numpy as np

from hybridnav.core.constants import degps_to_radps


class VibrationError(ValueError):
    """A bad vibration model."""


class VibrationModel:
    """The shaking per vehicle axis (x forward, y right, z down), 1-sigma per sample.

    ``accel_idle_mps2``, ``accel_moving_mps2`` [m/s^2] and ``gyro_idle_radps``, ``gyro_moving_radps``
    [rad/s]: three numbers each, at rest and at ``full_speed_mps`` [m/s] and above (linear between).
    All zeros: no vibration (:attr:`is_none`).

    The wheel lines (the module's docstring): ``wheel_circumference_m`` [m] (None: no lines),
    ``wheel_line_cn0_dbhz`` (6, H): per channel (specific force x, y, z, rate x, y, z) and harmonic 1..H the
    C/N0 [dB-Hz] (None with a circumference: :data:`CAR_ROOF_WHEEL_LINES_CN0_DBHZ`),
    ``wheel_line_fluctuation_db`` [dB] and ``wheel_line_tau_s`` [s], ``wheel_line_speed_jitter`` [-] and
    ``wheel_line_jitter_tau_s`` [s], ``wheel_line_full_speed_mps`` [m/s] and ``wheel_line_fall_db_per_decade``
    [dB] (0: the same level at every speed).
    """

    VECTORS = ("accel_idle_mps2", "accel_moving_mps2", "gyro_idle_radps", "gyro_moving_radps")

    def __init__(self, accel_idle_mps2=(0.0, 0.0, 0.0), accel_moving_mps2=(0.0, 0.0, 0.0),
                 gyro_idle_radps=(0.0, 0.0, 0.0), gyro_moving_radps=(0.0, 0.0, 0.0), full_speed_mps=5.0,
                 wheel_circumference_m=None, wheel_line_cn0_dbhz=None, wheel_line_fluctuation_db=0.0,
                 wheel_line_tau_s=5.0, wheel_line_speed_jitter=0.0, wheel_line_jitter_tau_s=1.5,
                 wheel_line_full_speed_mps=5.0, wheel_line_fall_db_per_decade=0.0):
        values = dict(accel_idle_mps2=accel_idle_mps2, accel_moving_mps2=accel_moving_mps2,
                      gyro_idle_radps=gyro_idle_radps, gyro_moving_radps=gyro_moving_radps)
        for name, value in values.items():
            v = np.asarray(value, dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)) or np.any(v < 0.0):
                raise VibrationError("%s: expected three finite numbers >= 0 (x, y, z), got %r" % (name, value))
            setattr(self, name, v)
        if not (isinstance(full_speed_mps, (int, float)) and not isinstance(full_speed_mps, bool)
                and math.isfinite(full_speed_mps) and full_speed_mps > 0.0):
            raise VibrationError("full_speed_mps: expected a finite number > 0 [m/s], got %r" % (full_speed_mps,))
        self.full_speed_mps = float(full_speed_mps)
        self.wheel_circumference_m = None
        self.wheel_line_cn0_dbhz = None
        if wheel_circumference_m is not None:
            if not _positive_number(wheel_circumference_m):
                raise VibrationError("wheel_circumference_m: expected a finite number > 0 [m] (the tyre's rolling "
                                     "circumference), got %r" % (wheel_circumference_m,))
            if self.is_none:
                raise VibrationError("wheel_circumference_m: the wheel lines' level is set against the shaking's "
                                     "density, and this model has no shaking (give its idle and moving figures, or "
                                     "a profile such as car_roof)")
            self.wheel_circumference_m = float(wheel_circumference_m)
            cn0 = CAR_ROOF_WHEEL_LINES_CN0_DBHZ if wheel_line_cn0_dbhz is None else wheel_line_cn0_dbhz
            try:
                cn0 = np.asarray(cn0, dtype=float)
            except (TypeError, ValueError):
                cn0 = np.zeros(0)
            if cn0.ndim != 2 or cn0.shape[0] != 6 or cn0.shape[1] < 1 or not np.all(np.isfinite(cn0)):
                raise VibrationError("wheel_line_cn0_dbhz: expected 6 rows (specific force x, y, z, rate x, y, z) of "
                                     "one finite C/N0 [dB-Hz] per harmonic 1, 2, ..., got %r" % (wheel_line_cn0_dbhz,))
            self.wheel_line_cn0_dbhz = cn0
        elif wheel_line_cn0_dbhz is not None:
            raise VibrationError("wheel_line_cn0_dbhz: the wheel lines need wheel_circumference_m (their frequency "
                                 "is the speed over it)")
        for name, value, unit in (("wheel_line_fluctuation_db", wheel_line_fluctuation_db, "dB"),
                                  ("wheel_line_speed_jitter", wheel_line_speed_jitter, "a fraction"),
                                  ("wheel_line_fall_db_per_decade", wheel_line_fall_db_per_decade, "dB")):
            if not (_positive_number(value) or (_is_number(value) and value == 0.0)):
                raise VibrationError("%s: expected a finite number >= 0 [%s], got %r" % (name, unit, value))
        for name, value, unit in (("wheel_line_tau_s", wheel_line_tau_s, "s"),
                                  ("wheel_line_jitter_tau_s", wheel_line_jitter_tau_s, "s"),
                                  ("wheel_line_full_speed_mps", wheel_line_full_speed_mps, "m/s")):
            if not _positive_number(value):
                raise VibrationError("%s: expected a finite number > 0 [%s], got %r" % (name, unit, value))
        self.wheel_line_fluctuation_db = float(wheel_line_fluctuation_db)
        self.wheel_line_tau_s = float(wheel_line_tau_s)
        self.wheel_line_speed_jitter = float(wheel_line_speed_jitter)
        self.wheel_line_jitter_tau_s = float(wheel_line_jitter_tau_s)
        self.wheel_line_full_speed_mps = float(wheel_line_full_speed_mps)
        self.wheel_line_fall_db_per_decade = float(wheel_line_fall_db_per_decade)

    @property
    def is_none(self):
        return not any(np.any(getattr(self, name) > 0.0) for name in self.VECTORS)

    @property
    def has_wheel_lines(self):
        """The wheel lines are on (a circumference, and shaking for their level to be set against)."""
        return self.wheel_circumference_m is not None and not self.is_none

    def std(self, speed_mps, idle, moving):
        """The per-sample standard deviation (N, 3) at each speed, between ``idle`` and ``moving``."""
        ramp = np.clip(np.abs(np.asarray(speed_mps, dtype=float)) / self.full_speed_mps, 0.0, 1.0)[:, None]
        return idle[None, :] + (moving - idle)[None, :] * ramp

    def __repr__(self):
        lines = "" if self.wheel_circumference_m is None else (
            ", wheel_circumference_m=%r, wheel_line_cn0_dbhz=%s, wheel_line_fluctuation_db=%r, wheel_line_tau_s=%r, "
            "wheel_line_speed_jitter=%r, wheel_line_jitter_tau_s=%r, wheel_line_full_speed_mps=%r, "
            "wheel_line_fall_db_per_decade=%r"
            % (self.wheel_circumference_m, self.wheel_line_cn0_dbhz.tolist(), self.wheel_line_fluctuation_db,
               self.wheel_line_tau_s, self.wheel_line_speed_jitter, self.wheel_line_jitter_tau_s,
               self.wheel_line_full_speed_mps, self.wheel_line_fall_db_per_decade))
        return "VibrationModel(%s, full_speed_mps=%r%s)" % (
            ", ".join("%s=%s" % (n, getattr(self, n).tolist()) for n in self.VECTORS), self.full_speed_mps, lines)


def _is_number(value):
    return isinstance(value, (int, float, np.floating)) and not isinstance(value, bool) and math.isfinite(value)


def _positive_number(value):
    return _is_number(value) and value > 0.0


# Measured on the real car drive (../shared/data/gnss_imu/drive_0708, consumer MEMS IMU on the roof) by
# benchmarks/drive_vibration.py: each channel's residual after a 0.21 s moving mean, idle (the engine running
# before the car moves off) and every sample above 5 m/s, where the accelerometer's bands level off (the
# pitch rate's keeps rising: 3.7 deg/s at 5-6 m/s, 7.3 above 10; the figure is their mean).
_CAR_ROOF = dict(
    accel_idle_mps2=(0.079, 0.081, 0.125), accel_moving_mps2=(0.546, 0.468, 0.499),
    gyro_idle_radps=tuple(degps_to_radps(v) for v in (0.38, 2.26, 0.11)),
    gyro_moving_radps=tuple(degps_to_radps(v) for v in (1.59, 6.28, 0.58)),
    full_speed_mps=5.0)

#: The wheel lines' C/N0 [dB-Hz] on the real drive at their full level (rows specific force x, y, z, rate x, y, z;
#: harmonics 1-5), measured by benchmarks/drive_wheel_lines.py: each channel demodulated at h times the RTK speed
#: over the tyre's 1.8825 m, the 447 windows of 4 s above 9 m/s, the line's power over the noise's density at two
#: off-line orders. The same script gives the level's wander, 5.1 dB (the median over the nine lines of 0 dB-Hz and
#: more), its correlation time, 4.4 s (a rough median: 2.6-40 s), and the lines' fall below 9 m/s, 92 dB per decade
#: of speed (the median of 11 line-bands at 5-7 and 7-9 m/s: 11-225).
CAR_ROOF_WHEEL_LINES_CN0_DBHZ = np.array([
    [-3.1, 2.7, -5.2, -3.3, -11.8],  # specific force x
    [-0.6, 2.4, -0.7, -7.8, -1.8],  # y
    [-4.9, -5.7, -3.9, -2.3, 3.0],  # z
    [1.5, 0.9, -4.2, -1.9, 1.1],  # rate x
    [-11.3, -3.1, -2.6, -0.5, 7.9],  # y
    [4.3, 6.2, -2.9, -1.7, -4.1],  # z
])

PROFILES = {
    "none": VibrationModel(),
    "car_roof": VibrationModel(**_CAR_ROOF),
    # car_roof with the drive's wheel lines (its tyre's circumference; the lines' C/N0, level fluctuation and
    # its time, from benchmarks/drive_wheel_lines.py; the frequency's jitter)
    "car_roof_wheels": VibrationModel(**_CAR_ROOF, wheel_circumference_m=1.8825,
                                      wheel_line_cn0_dbhz=CAR_ROOF_WHEEL_LINES_CN0_DBHZ,
                                      wheel_line_fluctuation_db=5.1, wheel_line_tau_s=4.4,
                                      wheel_line_full_speed_mps=9.0, wheel_line_fall_db_per_decade=92.0,
                                      # the drive's estimates, 0.50 % off at the median: 0.8 % gives 0.49-0.50 %
                                      # on a simulated drive (docs/results.md, "The wheel lines in the simulator")
                                      wheel_line_speed_jitter=0.008, wheel_line_jitter_tau_s=1.5),
}


def shaking(std, rng):
    """Bounded shaking with the per-sample standard deviation ``std`` (N, 3): the change of ``std w``
    over one sample, over sqrt(2) (the module's docstring)."""
    n = std.shape[0]
    w = rng.standard_normal((n + 1, 3))
    prev = np.vstack([std[:1], std[:-1]])
    return (std * w[1:] - prev * w[:-1]) / math.sqrt(2.0)


def simulate_vibration(speed_mps, model, rng, rate_hz=None):
    """The vibration's specific force [m/s^2] and rate [rad/s], (N, 3) each, at the speeds given (one per
    IMU sample at ``rate_hz``, needed for the wheel lines); zeros with no draw for a model without vibration.
    The wheel lines draw from a child stream of ``rng`` (the shaking's draws are those without them)."""
    speed_mps = np.asarray(speed_mps, dtype=float)
    if model.is_none:
        zeros = np.zeros((len(speed_mps), 3))
        return zeros, zeros.copy()
    acc_std = model.std(speed_mps, model.accel_idle_mps2, model.accel_moving_mps2)
    gyro_std = model.std(speed_mps, model.gyro_idle_radps, model.gyro_moving_radps)
    acc = shaking(acc_std, rng)
    gyro = shaking(gyro_std, rng)
    if model.has_wheel_lines:
        if rate_hz is None:
            raise VibrationError("the wheel lines need the IMU's rate_hz (their phase is the speed integrated)")
        lines = wheel_lines(speed_mps, np.hstack([acc_std, gyro_std]), model, float(rate_hz), rng.spawn(1)[0])
        acc += lines[:, :3]
        gyro += lines[:, 3:]
    return acc, gyro


def wheel_lines(speed_mps, std, model, rate_hz, rng):
    """The wheel lines (the module's docstring) on the six channels, (N, 6), for the samples' speeds [m/s]
    and the shaking's per-sample spread ``std`` (N, 6) at ``rate_hz``."""
    n = len(speed_mps)
    cn0 = model.wheel_line_cn0_dbhz
    phi0 = rng.uniform(0.0, 2.0 * math.pi, cn0.shape)
    level_db = np.zeros(n)
    if model.wheel_line_fluctuation_db > 0.0 and n:
        level_db = _gauss_markov(n, rate_hz, model.wheel_line_fluctuation_db, model.wheel_line_tau_s, rng)
    if model.wheel_line_fall_db_per_decade > 0.0:
        # below the full speed the lines fall; at rest they are gone (their frequency is 0 there anyway)
        slow = np.maximum(np.abs(speed_mps), 1e-3) / model.wheel_line_full_speed_mps
        level_db = level_db + model.wheel_line_fall_db_per_decade * np.log10(np.minimum(slow, 1.0))
    ratio = np.ones(n)
    if model.wheel_line_speed_jitter > 0.0 and n:
        ratio += _gauss_markov(n, rate_hz, model.wheel_line_speed_jitter, model.wheel_line_jitter_tau_s, rng)
    f_wheel_hz = np.abs(speed_mps) * ratio / model.wheel_circumference_m
    turns = np.cumsum(f_wheel_hz) / rate_hz  # wheel revolutions
    turns -= turns[0] if n else 0.0
    out = np.zeros((n, 6))
    for h in range(cn0.shape[1]):
        f_hz = (h + 1) * f_wheel_hz
        below = f_hz < 0.5 * rate_hz
        # the shaking's one-sided density at f per unit variance, 2 (1 - cos(2 pi f / rate)) / rate
        density = np.where(below, 2.0 * (1.0 - np.cos(2.0 * math.pi * f_hz / rate_hz)) / rate_hz, 0.0)
        phase = 2.0 * math.pi * (h + 1) * turns
        for c in range(6):
            power = density * std[:, c] ** 2 * 10.0 ** ((cn0[c, h] + level_db) / 10.0)
            out[:, c] += np.sqrt(2.0 * power) * np.cos(phase + phi0[c, h])
    return out


#: The lines' level and frequency fluctuations are drawn at this rate and interpolated to the samples.
LEVEL_RATE_HZ = 10.0


def _gauss_markov(n, rate_hz, sigma, tau_s, rng):
    """A stationary first-order Gauss-Markov process of ``sigma`` and ``tau_s``
    (:func:`hybridnav.sim.ahrs.gauss_markov`) drawn every 1 / :data:`LEVEL_RATE_HZ` and interpolated linearly to
    ``n`` samples at ``rate_hz``."""
    # imported here: a scenario's validation imports this module before a run decides whether its kernels
    # compile (runner/warm.py), and sim.ahrs imports the Mahony kernels
    from hybridnav.sim.ahrs import gauss_markov

    step_s = 1.0 / LEVEL_RATE_HZ
    m = int(math.ceil((n - 1) / rate_hz / step_s)) + 2
    x = gauss_markov(m, sigma, tau_s, step_s, rng)
    return np.interp(np.arange(n) / rate_hz, np.arange(m) * step_s, x)
