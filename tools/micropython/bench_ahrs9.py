"""MicroPython side of ``benchmarks/micropython.py``: time the ahrs9 kernels, measure heap use.

Run through ``tools/micropython/run.mjs`` (it provides the ``hostclock`` module:
the Node process's CPU time and a wall clock, in microseconds).  Arguments:
``N_PREDICT N_UPDATE REPEATS``.  Prints one JSON object on the last line.

Each measurement runs ``N_PREDICT`` predictions (or ``N_UPDATE`` six-row GNSS
updates: ``ahrs9.gnss_measurement`` then ``ekf.ekf_update``, the seed's standard form for the
faithful model, the Joseph form for the corrected one) over 64 precomputed, varying input
samples, ``REPEATS`` times; the loop overhead of a real main loop (fetching the sample, checking
the status) is included.  Heap figures are ``gc.mem_alloc()`` differences after
``gc.collect()``.
"""

import gc
import json
import math
import sys
from array import array

import hostclock

gc.collect()
_heap0 = gc.mem_alloc()
from hybridnav.core import ahrs9 as k  # noqa: E402
from hybridnav.core import ekf  # noqa: E402
from hybridnav.core.frames import geodetic_from_curvilinear_offset  # noqa: E402

gc.collect()
_heap_ahrs9 = gc.mem_alloc() - _heap0


def _samples(n):
    out = []
    for i in range(n):
        a = 0.1 * i
        out.append((0.2 * math.sin(a), 0.1 * math.cos(a), -9.81 + 0.05 * math.sin(3 * a),
                    0.02 * math.sin(a), -0.01 * math.cos(a), 0.5 + 0.01 * i, 0.02))
    return out


def _new_state(model):
    x = array("d", [0.0] * k.N_STATE)
    if model == "faithful":
        x[0] = math.radians(43.72)
        x[1] = math.radians(10.40)
        x[2] = 15.0
    x[3] = 8.0
    x[4] = 3.0
    P = array("d", [0.0] * (k.N_STATE * k.N_STATE))
    for i in range(k.N_STATE):
        P[i * k.N_STATE + i] = 1.0
    return x, P


def _rate(n, t_us):
    return n * 1e6 / t_us if t_us > 0 else None


def _median(v):
    v = sorted(v)
    m = len(v) // 2
    return v[m] if len(v) % 2 else 0.5 * (v[m - 1] + v[m])


def bench(model, n_predict, n_update, repeats):
    samples = _samples(64)
    work = array("d", [0.0] * k.WORK_SIZE)
    q_diag = array("d", [0.0, 0.0, 0.0, 0.0324, 0.0324, 0.0324, 1e-8, 1e-8, 1e-8])
    z = array("d", [0.0] * k.N_MEAS)
    H = array("d", [0.0] * (k.N_MEAS * k.N_STATE))
    R = array("d", [0.0] * (k.N_MEAS * k.N_MEAS))
    uwork = array("d", [0.0] * ekf.update_work_size(k.N_STATE, k.N_MEAS))
    r = [0.0] * k.N_MEAS
    y = [0.0] * k.N_MEAS
    lat0 = math.radians(43.72)
    lon0 = math.radians(10.40)
    decl = 0.0355
    res = {"predict_cpu": [], "predict_wall": [], "update_cpu": [], "update_wall": []}
    x, P = _new_state(model)
    bad = 0
    for _ in range(repeats):
        x, P = _new_state(model)
        gc.collect()
        c0 = hostclock.cpu_us()
        w0 = hostclock.wall_us()
        if model == "faithful":
            for i in range(n_predict):
                s = samples[i & 63]
                if k.faithful_predict(x, P, s[0], s[1], s[2], s[3], s[4], s[5], s[6], decl,
                                      6378137.0, 6356752.314245, 9.81, q_diag, work) != 0:
                    bad += 1
        else:
            for i in range(n_predict):
                s = samples[i & 63]
                if k.corrected_predict(x, P, s[0], s[1], s[2], s[3], s[4], s[5], s[6], decl,
                                       lat0, lon0, 15.0, 1.62, 5e-7, work) != 0:
                    bad += 1
        res["predict_cpu"].append(_rate(n_predict, hostclock.cpu_us() - c0))
        res["predict_wall"].append(_rate(n_predict, hostclock.wall_us() - w0))
        # updates: a fix near the current state, all six rows
        if model == "faithful":
            r_vals = (3e-14, 3e-14, 4.0, 9.0, 9.0, 0.2)
        else:
            r_vals = (4.0, 4.0, 9.0, 0.25, 0.25, 0.2)
        for a in range(k.N_MEAS):
            r[a] = r_vals[a]
        # three fixes about the state (period 3 in i), precomputed: their position as the kernel
        # takes it (faithful: the state's lat, lon, h; corrected: geodetic, which gnss_measurement
        # converts to the offset about the origin)
        faithful = 1 if model == "faithful" else 0
        fixes = []
        for i in range(3):
            for a in range(k.N_MEAS):
                y[a] = x[a] + 1e-3 * math.sqrt(r[a]) * ((i + a) % 3 - 1)
            if faithful:
                p = (y[0], y[1], y[2])
            else:
                p = geodetic_from_curvilinear_offset(y[0], y[1], y[2], lat0, lon0, 15.0)
            fixes.append((p[0], p[1], p[2], y[3], y[4], y[5]))
        gc.collect()
        c0 = hostclock.cpu_us()
        w0 = hostclock.wall_us()
        for i in range(n_update):
            f = fixes[i % 3]
            m = k.gnss_measurement(x, faithful, f[0], f[1], f[2], lat0, lon0, 15.0, r[0], r[1], r[2], f[3], f[4],
                                   f[5], r[3], r[4], r[5], z, H, R)
            st, _nis = ekf.ekf_update(x, P, k.N_STATE, z, H, R, m, 0.0, 1 - faithful, uwork)
            if st != 0:
                bad += 1
        res["update_cpu"].append(_rate(n_update, hostclock.cpu_us() - c0))
        res["update_wall"].append(_rate(n_update, hostclock.wall_us() - w0))
    out = {"model": model, "rejected": bad}
    for key in res:
        out[key + "_median_sps"] = _median(res[key])
        out[key + "_best_sps"] = max(res[key])
    return out


def heap_of_filter():
    """Bytes of heap for one filter's buffers (x, P, work, the GNSS update's z, H, R and work, q) as the
    example builds them."""
    gc.collect()
    h0 = gc.mem_alloc()
    x = array("d", [0.0] * k.N_STATE)
    P = array("d", [0.0] * (k.N_STATE * k.N_STATE))
    work = array("d", [0.0] * k.WORK_SIZE)
    z = array("d", [0.0] * k.N_MEAS)
    H = array("d", [0.0] * (k.N_MEAS * k.N_STATE))
    R = array("d", [0.0] * (k.N_MEAS * k.N_MEAS))
    uwork = array("d", [0.0] * ekf.update_work_size(k.N_STATE, k.N_MEAS))
    q = array("d", [0.0] * k.N_STATE)
    gc.collect()
    used = gc.mem_alloc() - h0
    del x, P, work, z, H, R, uwork, q
    return used


def heap_of_nmea():
    gc.collect()
    h0 = gc.mem_alloc()
    from hybridnav.sensors import nmea  # noqa: F401

    gc.collect()
    return gc.mem_alloc() - h0


def main():
    n_predict = int(sys.argv[1])
    n_update = int(sys.argv[2])
    repeats = int(sys.argv[3])
    result = {
        "implementation": "%s %s" % (sys.implementation.name, ".".join(str(v) for v in sys.implementation.version[:3])),
        "machine": getattr(sys.implementation, "_machine", sys.platform),
        "float_bits": 64 if 1.0 + 2.0 ** -52 != 1.0 else 32,
        "n_predict": n_predict,
        "n_update": n_update,
        "repeats": repeats,
        "heap_ahrs9_import_bytes": _heap_ahrs9,
        "heap_filter_buffers_bytes": heap_of_filter(),
        "heap_nmea_import_bytes": heap_of_nmea(),
        "faithful": bench("faithful", n_predict, n_update, repeats),
        "corrected": bench("corrected", n_predict, n_update, repeats),
    }
    print(json.dumps(result))


main()
