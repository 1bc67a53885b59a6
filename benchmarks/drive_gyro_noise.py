"""The gyro's white noise per axis on the real car drive: at idle and while driving (vehicle axes).

The filter takes the vibration a car's IMU feels as white noise on each gyro axis. This script measures
how large it is, axis by axis, on ``../shared/data/gnss_imu/drive_0708``: the IMU rows as a run makes them
(``scenarios/car-drive-15s.toml``: vehicle axes, stale rows left out), each gyro channel minus its centred
moving mean over ``--smooth-s`` (0.21 s: the car's own turning and pitching, below about 2 Hz, stays in the
mean), and the standard deviation of that residual over

* **idle**: the RTK GNSS speed below 0.05 m/s before the car first moves off (the engine running);
* **driving**: the GNSS speed above 3 m/s.

Printed per axis: the residual's standard deviation [deg/s], the white-noise density it is at the IMU's
rate (``std / sqrt(rate)`` [deg/s/sqrt(Hz)]: what ``[imu.filter.ins15] gyro_arw_degps_rthz`` takes, one
number per axis with ``[x, y, z]``) and its ratio to the data sheet's 0.0038 deg/s/sqrt(Hz)
(:meth:`hybridnav.fusion.ins.ImuNoise.consumer_mems`); and per 60 s stretch of driving, so the spread
over the drive shows.

Usage: ``.venv/bin/python benchmarks/drive_gyro_noise.py [--smooth-s 0.21]``
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from hybridnav.core.stream import IM_GYRO, IM_STALE, IM_T

sys.path.insert(0, str(Path(__file__).resolve().parent))
from drive_wheel_vibration import drive_rows  # noqa: E402

DATA_SHEET_DEGPS_RTHZ = 0.0038
IDLE_MAX_MPS, DRIVING_MIN_MPS = 0.05, 3.0


def residual_degps(t_s, gyro_degps, smooth_s):
    """Each gyro channel minus its centred moving mean over ``smooth_s`` (the first and last half-windows left
    out): ``(t, residual)``."""
    rate_hz = 1.0 / np.median(np.diff(t_s))
    w = max(int(round(smooth_s * rate_hz)) | 1, 3)
    kernel = np.ones(w) / w
    mean = np.column_stack([np.convolve(gyro_degps[:, i], kernel, mode="same") for i in range(3)])
    h = w // 2
    return t_s[h:-h], (gyro_degps - mean)[h:-h], rate_hz


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--smooth-s", type=float, default=0.21, help="the moving mean taken out [s]")
    a = ap.parse_args(argv)
    rows, t_gnss_s, speed_mps = drive_rows()
    rows = rows[rows[:, IM_STALE] != 1.0]
    t, res, rate_hz = residual_degps(rows[:, IM_T], np.degrees(rows[:, IM_GYRO:IM_GYRO + 3]), a.smooth_s)
    speed = np.interp(t, t_gnss_s, speed_mps)
    moved = np.flatnonzero(speed > 0.5)
    first_move_s = t[moved[0]] if len(moved) else t[-1]
    sets = {"idle": (speed < IDLE_MAX_MPS) & (t < first_move_s), "driving": speed > DRIVING_MIN_MPS}
    print("gyro residual after a %.2f s moving mean, IMU at %.1f Hz (vehicle axes x forward, y right, z down)"
          % (a.smooth_s, rate_hz))
    print("| samples | n | std x / y / z [deg/s] | density x / y / z [deg/s/sqrt(Hz)] | x data sheet |")
    print("|---|---|---|---|---|")
    for name, sel in sets.items():
        std = res[sel].std(axis=0)
        density = std / np.sqrt(rate_hz)
        print("| %s | %d | %s | %s | %s |" % (name, sel.sum(), " / ".join("%.3f" % v for v in std),
                                             " / ".join("%.4f" % v for v in density),
                                             " / ".join("%.0f" % v for v in density / DATA_SHEET_DEGPS_RTHZ)))
    print("\ndriving, per 60 s of the drive: density x / y / z [deg/s/sqrt(Hz)] (samples above %.0f m/s)"
          % DRIVING_MIN_MPS)
    for t0 in np.arange(t[0], t[-1], 60.0):
        sel = sets["driving"] & (t >= t0) & (t < t0 + 60.0)
        if sel.sum() > 1000:
            density = res[sel].std(axis=0) / np.sqrt(rate_hz)
            print("  %5.0f-%5.0f s: %s (%d samples)" % (t0 - t[0], t0 - t[0] + 60.0,
                                                        " / ".join("%.4f" % v for v in density), sel.sum()))


if __name__ == "__main__":
    main()
