"""The vibration a car's roof IMU feels, by speed: the figures of the simulator's ``car_roof`` profile.

Measured on ``../shared/data/gnss_imu/drive_0708``: the IMU rows as a run makes them
(``scenarios/car-drive-15s.toml``: vehicle axes, stale rows left out), each accelerometer and gyro channel
minus its centred moving mean over ``--smooth-s`` (0.21 s: the car's own manoeuvres, below about 2 Hz,
stay in the mean), and the standard deviation of that residual per band of the RTK GNSS speed. The idle
band is the engine running before the car first moves off; the sensor's own white noise is a few per cent
of these figures (BMI160 class: 0.018 m/s^2 and 0.04 deg/s at 100 Hz), so the residual is the vibration.

Printed: a table per speed band (m/s) of the residual's standard deviation per vehicle axis (x forward,
y right, z down), and the two rows the profile takes (:data:`hybridnav.sim.vibration.PROFILES`): ``idle``
and ``moving`` (every sample above ``--moving-min-mps``, 5 m/s, where the bands level off).

Usage: ``.venv/bin/python benchmarks/drive_vibration.py [--smooth-s 0.21] [--moving-min-mps 5]``
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from hybridnav.core.stream import IM_ACC, IM_GYRO, IM_STALE, IM_T

sys.path.insert(0, str(Path(__file__).resolve().parent))
from drive_gyro_noise import residual_degps as residual  # noqa: E402  (any unit: the channel minus its mean)
from drive_wheel_vibration import drive_rows  # noqa: E402

BANDS_MPS = ((0.05, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 4.0), (4.0, 5.0), (5.0, 6.0), (6.0, 7.0),
             (7.0, 8.0), (8.0, 10.0), (10.0, 20.0))
IDLE_MAX_MPS = 0.05


def band_rows(t_s, res_acc, res_gyro, speed_mps, moving_min_mps):
    """``(label, n, acc std (3,), gyro std (3,))`` per band: idle, each of BANDS_MPS, and moving."""
    moved = np.flatnonzero(speed_mps > 0.5)
    first_move_s = t_s[moved[0]] if len(moved) else t_s[-1]
    sets = [("idle", (speed_mps < IDLE_MAX_MPS) & (t_s < first_move_s))]
    sets += [("%.2g-%.2g" % band, (speed_mps > band[0]) & (speed_mps <= band[1])) for band in BANDS_MPS]
    sets.append(("moving (> %g)" % moving_min_mps, speed_mps > moving_min_mps))
    return [(label, int(sel.sum()), res_acc[sel].std(axis=0), res_gyro[sel].std(axis=0))
            for label, sel in sets if sel.sum() >= 200]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--smooth-s", type=float, default=0.21, help="the moving mean taken out [s]")
    ap.add_argument("--moving-min-mps", type=float, default=5.0, help="the 'moving' row's lowest speed [m/s]")
    a = ap.parse_args(argv)
    rows, t_gnss_s, speed_mps = drive_rows()
    rows = rows[rows[:, IM_STALE] != 1.0]
    t, res_acc, rate_hz = residual(rows[:, IM_T], rows[:, IM_ACC:IM_ACC + 3], a.smooth_s)
    _, res_gyro, _ = residual(rows[:, IM_T], np.degrees(rows[:, IM_GYRO:IM_GYRO + 3]), a.smooth_s)
    speed = np.interp(t, t_gnss_s, speed_mps)
    print("residual after a %.2f s moving mean, IMU at %.1f Hz (vehicle axes x forward, y right, z down)"
          % (a.smooth_s, rate_hz))
    print("| speed [m/s] | samples | accelerometer x / y / z [m/s^2] | gyro x / y / z [deg/s] |")
    print("|---|---|---|---|")
    for label, n, acc, gyro in band_rows(t, res_acc, res_gyro, speed, a.moving_min_mps):
        print("| %s | %d | %s | %s |" % (label, n, " / ".join("%.3f" % v for v in acc),
                                         " / ".join("%.2f" % v for v in gyro)))


if __name__ == "__main__":
    main()
