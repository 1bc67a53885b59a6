"""A fixed ins15 sequence (strapdown steps, GNSS position updates, error injection) written as bytes.

Four cases: 15 and 21 states with the covariance propagated every step, and 15 states with it
gathered over 30 ms (``PRM_COV_INTERVAL``) and brought up to date (``flush_covariance``) before
each update, and so 18 (the mount states and the IMU time-offset state after them, named by the
layout word, with a nominal offset and the acceleration's low-pass) and 19 (those and the odometer scale
factor, with odometer updates of a delayed speed between the GNSS ones, predicted from the filter's history
of its speed: ``ins15_filter.odometer_history_push`` after each step, ``odometer_rows``, ``filter_apply``).

Runs under MicroPython (``tools/micropython/run.mjs``) and CPython alike; used by
``test_micropython.py`` to compare MicroPython with the numba-compiled kernels.
The inputs are generated here from closed-form signals, identically on both
(only ``+ - * /``, ``sin`` and ``cos`` of small arguments).  Output per step:
``<i`` status, then the nominal state (``NOM_SIZE`` doubles) and ``P``
(``n * n`` doubles), little-endian.

Usage: ``mp_ins15_replay.py OUTPUT.bin``.
"""

import math
import struct
import sys
from array import array

from hybridnav.core import ekf
from hybridnav.core import ins15 as k
from hybridnav.core import ins15_filter as f
from hybridnav.core import measurements as meas
from hybridnav.core.rotation import quat_from_euler

# (n, steps, covariance interval [s], the small blocks: NHC Gauss-Markov, mount, time offset, odometer scale)
CASES = ((k.N_STATE_BASE, 200, 0.0, (False, False, False)), (k.N_STATE_SF, 120, 0.0, (False, False, False)),
         (k.N_STATE_BASE, 200, 0.03, (False, False, False)),
         (k.N_STATE_BASE + k.N_MOUNT + k.N_TIME_OFFSET, 120, 0.03, (False, True, True)),
         (k.N_STATE_BASE + k.N_MOUNT + k.N_TIME_OFFSET + k.N_ODOMETER_SCALE, 120, 0.03, (False, True, True, True)))
UPDATE_EVERY = 50
ODOMETER_EVERY = 10  # with the odometer scale factor: an odometer update at these steps (but the GNSS ones)
ODOMETER_DELAY_S = 0.3
C_VB = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _new_array(values, dtype):
    return array(dtype, values)


def replay(write, new_buffer=None):
    """Run every case; ``write`` receives the output bytes (``new_buffer`` as in mp_ahrs9_replay)."""
    if new_buffer is None:
        new_buffer = _new_array
    for n, n_steps, interval_s, blocks in CASES:
        nom = new_buffer([0.0] * k.NOM_SIZE, "d")
        k.set_layout(nom, *blocks)
        q = quat_from_euler(0.01, -0.02, 0.7)
        for i in range(4):
            nom[k.NOM_Q + i] = q[i]
        nom[k.NOM_VEL] = 5.0
        nom[k.NOM_VEL + 1] = 1.0
        nom[k.NOM_ORIGIN] = 0.76
        nom[k.NOM_ORIGIN + 1] = 0.18
        nom[k.NOM_ORIGIN + 2] = 50.0
        diag = [4.0, 4.0, 9.0, 0.1, 0.1, 0.1, 1e-4, 1e-4, 1e-3, 1e-8, 1e-8, 1e-8, 1e-4, 1e-4, 1e-4]
        diag += [1e-6] * (n - len(diag))
        P = new_buffer([0.0] * (n * n), "d")
        for i in range(n):
            P[i * n + i] = diag[i]
        prm = new_buffer([0.0] * k.PRM_SIZE, "d")
        for i, v in ((k.PRM_GYRO_ARW, 1e-3), (k.PRM_ACC_VRW, 1e-2), (k.PRM_BG_SIGMA, 1e-4), (k.PRM_BG_TAU, 300.0),
                     (k.PRM_BA_SIGMA, 1e-3), (k.PRM_BA_TAU, 300.0), (k.PRM_SG_RW, 1e-6), (k.PRM_SA_RW, 1e-6),
                     (k.PRM_COV_INTERVAL, interval_s), (k.PRM_TIME_OFFSET_RW, 1e-4),
                     (k.PRM_TIME_OFFSET_ACC_TAU, 0.1)):
            prm[i] = v
        if k.time_offset_offset(n, k.layout_blocks(nom)) >= 0:
            nom[k.NOM_TIME_OFFSET] = 0.02
        odometer = k.odometer_scale_offset(n, k.layout_blocks(nom)) >= 0
        if odometer:
            nom[k.NOM_ODOMETER_SCALE] = 0.01
        phi = new_buffer([0.0] * (n * n), "d")
        work = new_buffer([0.0] * k.work_size(n), "d")
        uwork = new_buffer([0.0] * ekf.update_work_size(n, 6), "d")
        dx = new_buffer([0.0] * n, "d")
        z = new_buffer([0.0] * 6, "d")
        H = new_buffer([0.0] * (6 * n), "d")
        R = new_buffer([0.0] * 36, "d")
        # the odometer's history: an entry every 0.1 s, from the first step (the heading known)
        fcfg = new_buffer([0.0] * f.FC_SIZE, "d")
        fcfg[f.FC_ODOMETER_HISTORY_S] = 0.1 if odometer else 0.0
        fs = new_buffer([0.0] * f.FS_SIZE, "d")
        fs[f.FS_HEADING] = 1.0
        fs[f.FS_T] = 0.0
        f.odometer_history_push(fcfg, fs, nom)
        scr = (dx, z, H, R, uwork, dx)  # no projected update: the projector is never read
        hist = (dx, dx, dx, dx, dx, dx)  # no smoother (FC_SMOOTH 0): never read
        dt = 0.01
        for s in range(n_steps):
            if s % UPDATE_EVERY == UPDATE_EVERY - 1:
                lat, lon, h = k.nominal_geodetic(nom)
                m = meas.gnss_position(nom, n, lat + 2e-7 * math.sin(0.3 * s), lon - 1e-7, h + 0.5,
                                       1.5, 1.5, 3.0, 0.2, 0.0, -0.5, z, H, R)
                for i in range(n):
                    dx[i] = 0.0
                st = k.flush_covariance(nom, P, n, prm, phi, 0, work)
                if st == ekf.STATUS_OK:
                    st, _nis = ekf.ekf_update(dx, P, n, z, H, R, m, 0.0, 1, uwork)
                if st == ekf.STATUS_OK:
                    k.inject_error(nom, dx, n)
            elif odometer and s % ODOMETER_EVERY == ODOMETER_EVERY - 1:
                # the speed a 2 % long tyre reads, a little late (the filter's own speed: the scale factor moves)
                m = f.odometer_rows(fs, nom, n, C_VB, fs[f.FS_T],
                                    1.02 * math.sqrt(nom[k.NOM_VEL] ** 2 + nom[k.NOM_VEL + 1] ** 2), 0.05,
                                    ODOMETER_DELAY_S, z, H, R)
                st = k.flush_covariance(nom, P, n, prm, phi, 0, work)
                if st == ekf.STATUS_OK and m > 0:
                    # the update, and the history's sum of the velocity corrections
                    st, _nis = f.filter_apply(fcfg, fs, nom, P, n, phi, scr, m, 0.0, hist, 0)
            else:
                a = 0.05 * s
                st = k.propagate_rates(
                    nom, P, n, 0.01 * math.sin(a), 0.005 * math.cos(0.6 * a), 0.02 + 0.01 * math.sin(0.4 * a),
                    0.3 * math.sin(0.8 * a), 0.1 * math.cos(a), -9.80 + 0.05 * math.sin(2.0 * a),
                    dt, prm, phi, 0, work)
                fs[f.FS_T] += dt
                f.odometer_history_push(fcfg, fs, nom)
            write(struct.pack("<i", st))
            write(struct.pack("<%dd" % k.NOM_SIZE, *nom))
            write(struct.pack("<%dd" % (n * n), *P))


def main():
    with open(sys.argv[1], "wb") as out:
        replay(out.write)


if __name__ == "__main__":
    main()
