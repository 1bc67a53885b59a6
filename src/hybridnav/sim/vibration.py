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
Nyquist frequency (a real car's lies at its wheel and engine orders, aliased at 100 Hz); the wheel
order itself, which the vibration speedometer reads, is not modelled.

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
    """

    VECTORS = ("accel_idle_mps2", "accel_moving_mps2", "gyro_idle_radps", "gyro_moving_radps")

    def __init__(self, accel_idle_mps2=(0.0, 0.0, 0.0), accel_moving_mps2=(0.0, 0.0, 0.0),
                 gyro_idle_radps=(0.0, 0.0, 0.0), gyro_moving_radps=(0.0, 0.0, 0.0), full_speed_mps=5.0):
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

    @property
    def is_none(self):
        return not any(np.any(getattr(self, name) > 0.0) for name in self.VECTORS)

    def std(self, speed_mps, idle, moving):
        """The per-sample standard deviation (N, 3) at each speed, between ``idle`` and ``moving``."""
        ramp = np.clip(np.abs(np.asarray(speed_mps, dtype=float)) / self.full_speed_mps, 0.0, 1.0)[:, None]
        return idle[None, :] + (moving - idle)[None, :] * ramp

    def __repr__(self):
        return "VibrationModel(%s, full_speed_mps=%r)" % (
            ", ".join("%s=%s" % (n, getattr(self, n).tolist()) for n in self.VECTORS), self.full_speed_mps)


# Measured on the real car drive (../shared/data/gnss_imu/drive_0708, consumer MEMS IMU on the roof) by
# benchmarks/drive_vibration.py: each channel's residual after a 0.21 s moving mean, idle (the engine running
# before the car moves off) and every sample above 5 m/s, where the accelerometer's bands level off (the
# pitch rate's keeps rising: 3.7 deg/s at 5-6 m/s, 7.3 above 10; the figure is their mean).
PROFILES = {
    "none": VibrationModel(),
    "car_roof": VibrationModel(
        accel_idle_mps2=(0.079, 0.081, 0.125), accel_moving_mps2=(0.546, 0.468, 0.499),
        gyro_idle_radps=tuple(degps_to_radps(v) for v in (0.38, 2.26, 0.11)),
        gyro_moving_radps=tuple(degps_to_radps(v) for v in (1.59, 6.28, 0.58)),
        full_speed_mps=5.0),
}


def shaking(std, rng):
    """Bounded shaking with the per-sample standard deviation ``std`` (N, 3): the change of ``std w``
    over one sample, over sqrt(2) (the module's docstring)."""
    n = std.shape[0]
    w = rng.standard_normal((n + 1, 3))
    prev = np.vstack([std[:1], std[:-1]])
    return (std * w[1:] - prev * w[:-1]) / math.sqrt(2.0)


def simulate_vibration(speed_mps, model, rng):
    """The vibration's specific force [m/s^2] and rate [rad/s], (N, 3) each, at the speeds given (one per
    IMU sample); zeros with no draw for a model without vibration."""
    speed_mps = np.asarray(speed_mps, dtype=float)
    if model.is_none:
        zeros = np.zeros((len(speed_mps), 3))
        return zeros, zeros.copy()
    acc = shaking(model.std(speed_mps, model.accel_idle_mps2, model.accel_moving_mps2), rng)
    gyro = shaking(model.std(speed_mps, model.gyro_idle_radps, model.gyro_moving_radps), rng)
    return acc, gyro
