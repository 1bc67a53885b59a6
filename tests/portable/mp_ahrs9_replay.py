"""Replay struct-packed ahrs9 input sequences through the kernels; write x, P and status after each step.

A prediction is ``faithful_predict`` or ``corrected_predict``; an update is a GNSS fix through
``ahrs9.gnss_measurement`` and the one update ``ekf.ekf_update`` (the faithful model in the seed's
standard form, the corrected one in the Joseph form).

Runs under MicroPython (``tools/micropython/run.mjs``) and CPython alike; used by
``test_micropython.py`` to compare MicroPython's arithmetic with CPython's
(numba) bit patterns, exchanged as little-endian doubles, never as text.

Usage: ``mp_ahrs9_replay.py INPUT.bin OUTPUT.bin``.  The file layouts are
written once, in :mod:`ahrs9_replay_format`.
"""

import struct
import sys
from array import array

import ahrs9_replay_format as fmt

from hybridnav.core import ahrs9 as k
from hybridnav.core import ekf


def _new_array(values, dtype):
    return array(dtype, values)


def replay(data, write, new_buffer=None):
    """Run every case of ``data`` (bytes in the input layout); ``write`` receives the output bytes.

    ``new_buffer(values, dtype)`` makes a buffer ("d" float64 or "i" int); default ``array``
    (CPython callers may pass ``numpy.array`` to use the host wrapper's buffers).
    """
    if new_buffer is None:
        new_buffer = _new_array
    off = 0
    (n_cases,) = struct.unpack_from("<i", data, off)
    off += 4
    work = new_buffer([0.0] * k.WORK_SIZE, "d")
    uwork = new_buffer([0.0] * ekf.update_work_size(k.N_STATE, k.N_MEAS), "d")
    z = new_buffer([0.0] * k.N_MEAS, "d")
    H = new_buffer([0.0] * (k.N_MEAS * k.N_STATE), "d")
    R = new_buffer([0.0] * (k.N_MEAS * k.N_MEAS), "d")
    nan = float("nan")
    for _ in range(n_cases):
        head = struct.unpack_from(fmt.CASE_HEAD, data, off)
        off += struct.calcsize(fmt.CASE_HEAD)
        model = head[0]
        n_steps = head[1]
        prm = head[2:]
        x = new_buffer(list(struct.unpack_from("<9d", data, off)), "d")
        off += 72
        P = new_buffer(list(struct.unpack_from("<81d", data, off)), "d")
        off += 648
        q_diag = new_buffer(list(prm[4:13]), "d")
        for _s in range(n_steps):
            st = struct.unpack_from(fmt.STEP, data, off)
            off += struct.calcsize(fmt.STEP)
            if st[0] == fmt.KIND_PREDICT:
                ax, ay, az, roll, pitch, yaw, dt = st[1:8]
                if model == fmt.MODEL_FAITHFUL:
                    status = k.faithful_predict(
                        x, P, ax, ay, az, roll, pitch, yaw, dt, prm[0], prm[1], prm[2], prm[3], q_diag, work
                    )
                else:
                    status = k.corrected_predict(
                        x, P, ax, ay, az, roll, pitch, yaw, dt, prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], work
                    )
            else:
                # the measured velocity components (the others NaN: not measured) and their variances
                m = int(st[1])
                if int(st[2]) != 0 or int(st[3]) != 1 or int(st[4]) != 2:
                    raise ValueError("a GNSS fix measures the position rows 0, 1, 2 first")
                vel = [nan, nan, nan]
                var_vel = [1.0, 1.0, 1.0]
                for a in range(3, m):
                    c = int(st[2 + a]) - k.VEL0
                    vel[c] = st[8 + a]
                    var_vel[c] = st[14 + a]
                faithful = 1 if model == fmt.MODEL_FAITHFUL else 0
                rows = k.gnss_measurement(x, faithful, st[8], st[9], st[10], prm[1], prm[2], prm[3], st[14], st[15],
                                          st[16], vel[0], vel[1], vel[2], var_vel[0], var_vel[1], var_vel[2], z, H, R)
                if rows != m:
                    raise ValueError("gnss_measurement filled %d rows, the step has %d" % (rows, m))
                status, _nis = ekf.ekf_update(x, P, k.N_STATE, z, H, R, m, 0.0, 1 - faithful, uwork)
            write(struct.pack("<i", status))
            write(struct.pack("<9d", *x))
            write(struct.pack("<81d", *P))


def main():
    with open(sys.argv[1], "rb") as f:
        data = f.read()
    with open(sys.argv[2], "wb") as out:
        replay(data, out.write)


if __name__ == "__main__":
    main()
