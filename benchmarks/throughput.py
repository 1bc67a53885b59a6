"""Throughput of the one pipeline: ahrs9 and ins15 filter-only, the real drive end to end, whole processes, memory.

Prints (``--json``: one object):

* ``ahrs9_filter_sps`` / ``ins15_filter_sps``: IMU samples per second through the one
  pipeline (:class:`hybridnav.fusion.pipeline.Pipeline`, whose compiled loops are
  :func:`hybridnav.core.engine_ahrs9.ahrs9_run` and :func:`hybridnav.core.engine_ins15.ins15_run`)
  with a sink that only counts the rows: predict at 100 Hz and a GNSS position + velocity
  update at 1 Hz, on a synthetic straight drive north at 15 m/s (re-anchoring every 2 km on the
  way); the corrected seed model, and ins15 without constraints (15 states, covariance every
  step); best of ``--repeat`` runs over ``--ahrs9-samples`` (500,000) and ``--ins15-samples``
  (200,000) samples pushed in chunks of 4096.  ``ins15_filter_interval_sps``: the same with
  ``covariance_interval_s = 0.05``.
* ``numpy_ins15_sps``: the same 15-state filter written as straightforward numpy code here
  (numpy arrays, full 15x15 ``@`` products, no numba), over ``--numpy-samples``;
  ``numpy_ratio`` = ``ins15_filter_sps / numpy_ins15_sps``.
* ``drive_end_to_end_sps``: ``hybridnav run scenarios/car-drive-15s.toml`` on the real drive
  (``../shared/data/gnss_imu/drive_0708``, 54,860 IMU rows) in this process with a warm numba
  cache (interpreter start, imports and compilation excluded: one untimed warm-up run first),
  through :func:`hybridnav.runner.run_scenario`, the function the command calls: read the raw
  IMU log and the RTKLIB ``.pos``, run ins15 with its constraints and the 11 scheduled outages,
  write the run folder and evaluate; repeated until at least ``--drive-samples`` (500,000) IMU
  rows were processed (all the rows over all the time; ``drive_detail`` also has each run's time
  ``run_s`` and the rates of the median and the best run, ``median_run_sps`` / ``best_run_sps``).
* ``process_*_s``: whole processes as a user waits for them (wall clock from spawn to exit:
  interpreter start, imports, numba's cache or compilation, the run, writing, the table):
  ``python -c pass``, ``python -c "import hybridnav.cli"``, ``hybridnav run
  scenarios/car-drive-15s.toml`` and the demo's ``hybridnav run scenarios/thesis-route.toml``,
  each warm (median of ``--repeat`` after one untimed run, the cache filled) and, for the two
  runs, cold (a fresh empty ``NUMBA_CACHE_DIR``: a newcomer's first run, which runs interpreted
  when that is shorter and starts the background compilation of :mod:`hybridnav.runner.warm`;
  the benchmark stops that compilation once the run has ended).
* ``peak_rss_mb``: peak resident set of this process, and ``stream_rss_10min_mb`` /
  ``stream_rss_2h_mb``: peak RSS (``VmHWM``) of fresh processes running ``run_scenario`` on the
  drive replayed once (9.1 min) and 13 times back to back (1 h 59 min;
  ``benchmarks/replay_drive.py``): the log files on disk, read in chunks.
* ``micropython_ahrs9_predict_sps``: from ``benchmarks/micropython.py --json`` when it runs
  (the WebAssembly port under Node), the slower of the corrected and the faithful model's
  median predict rates; else null.

Run from the repository root::

    .venv/bin/python benchmarks/throughput.py [--json] [--repeat 3] [--quick] [--no-cold]
"""

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DRIVE = ROOT / ".." / "shared" / "data" / "gnss_imu" / "drive_0708"
SCENARIO_15S = ROOT / "scenarios" / "car-drive-15s.toml"
SCENARIO_DEMO = ROOT / "scenarios" / "thesis-route.toml"
RATE_HZ = 100.0
CHUNK = 4096
LAT0_DEG = 45.0
LON0_DEG = 7.6
ALT0_M = 250.0
SPEED_MPS = 15.0
G_MPS2 = 9.806
T0_S = 1.75e9  # POSIX start of the synthetic drive


def _rss_mb():
    """Peak resident set of this process [MiB].

    ``VmHWM`` of ``/proc/self/status`` where it exists: Linux keeps ``getrusage``'s
    ``ru_maxrss`` across fork and exec, so a child would report its parent's peak.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kilobytes


# ---------------------------------------------------------------------------
# synthetic input: straight and level north at SPEED_MPS, noisy IMU, GNSS at 1 Hz
# ---------------------------------------------------------------------------
def synthetic_chunk(k0, n, seed=7):
    """IMU samples ``k0 .. k0+n`` (gyro, acc, dt): noise around the level, north-bound truth."""
    rng = np.random.default_rng(seed + k0)
    gyro = rng.normal(0.0, 1e-3, (n, 3))
    acc = rng.normal(0.0, 0.02, (n, 3))
    acc[:, 2] -= G_MPS2
    dt = np.full(n, 1.0 / RATE_HZ)
    return gyro, acc, dt


def synthetic_fixes(k0, n, every=int(RATE_HZ), seed=11):
    """Fixes at the samples of ``k0 .. k0+n`` that are multiples of ``every``: (idx local, lat/lon/h rad, vel)."""
    from hybridnav.core.constants import deg_to_rad
    from hybridnav.core.frames import geodetic_from_curvilinear_offset

    first = ((k0 + every - 1) // every) * every
    ks = np.arange(max(first, every), k0 + n, every, dtype=np.int64)
    rng = np.random.default_rng(seed + k0)
    lat0, lon0 = deg_to_rad(LAT0_DEG), deg_to_rad(LON0_DEG)
    pos = np.zeros((len(ks), 3))
    for a, kk in enumerate(ks.tolist()):
        north = SPEED_MPS * kk / RATE_HZ
        pos[a] = geodetic_from_curvilinear_offset(north + rng.normal(0.0, 1.0), rng.normal(0.0, 1.0), 0.0,
                                                  lat0, lon0, ALT0_M)
    vel = np.tile([SPEED_MPS, 0.0, 0.0], (len(ks), 1)) + rng.normal(0.0, 0.1, (len(ks), 3))
    return ks - k0, pos, vel


# ---------------------------------------------------------------------------
# the one pipeline on the synthetic drive
# ---------------------------------------------------------------------------
class CountingSink:
    """A sink that only counts the solution rows (the filter-only figures write nothing)."""

    def __init__(self):
        self.rows = 0
        self.last = None

    def write(self, name, rows):
        self.rows += len(rows)
        self.last = rows[-1].copy()


def synthetic_rows(n):
    """IMU rows (``hybridnav.core.stream.IM_*``) of the synthetic drive: AHRS angles level, north."""
    from hybridnav.core.stream import IM_ACC, IM_EULER, IM_GYRO, IM_SIZE, IM_STALE, IM_T

    gyro, acc, _dt = synthetic_chunk(0, n)
    rows = np.zeros((n, IM_SIZE))
    rows[:, IM_T] = T0_S + np.arange(n) / RATE_HZ
    rows[:, IM_ACC:IM_ACC + 3] = acc
    rows[:, IM_GYRO:IM_GYRO + 3] = gyro
    rows[:, IM_EULER:IM_EULER + 3] = 0.0
    rows[:, IM_STALE] = 0.0
    return rows


def synthetic_gnss_fixes(n):
    """:class:`GnssFix` records of the synthetic drive at 1 Hz (1 m and 0.1 m/s noise)."""
    from hybridnav.core.constants import rad_to_deg
    from hybridnav.sensors.records import GnssFix

    ks, pos, vel = synthetic_fixes(0, n)
    return [GnssFix(t_s=T0_S + int(kk) / RATE_HZ, lat_deg=rad_to_deg(p[0]), lon_deg=rad_to_deg(p[1]), alt_hae_m=p[2],
                    vel_north_mps=v[0], vel_east_mps=v[1], vel_down_mps=v[2], sigma_north_m=1.0, sigma_east_m=1.0,
                    sigma_down_m=1.0, sigma_vel_north_mps=0.1, sigma_vel_east_mps=0.1, sigma_vel_down_mps=0.1,
                    fix_quality=1, valid=True)
            for kk, p, v in zip(ks, pos, vel)]


def pipeline_config(model, covariance_interval_s=0.0):
    """One IMU at 100 Hz running ``model`` ("corrected" or "ins15"), built by the scenario's translator."""
    from hybridnav.fusion.config import ImuConfig, PipelineConfig
    from hybridnav.scenario import FilterSettings, Ins15Settings, ahrs9_config, ins15_config

    if model == "ins15":
        st = Ins15Settings(nhc=False, zupt=False, zaru=False, covariance_interval_s=covariance_interval_s,
                           gyro_arw_degps_rthz=math.degrees(1e-3 / math.sqrt(RATE_HZ)),
                           accel_vrw_ug_rthz=0.02 / math.sqrt(RATE_HZ) / G_MPS2 * 1e6)
        filters = (ins15_config(st),)
    else:
        fs = FilterSettings(models=[model], convergence_s=0.0, levelling="off", declination_deg=0.0)
        filters = (ahrs9_config(fs, model, 4.0),)
    imu = ImuConfig(name="imu", euler_convention="ned", rate_hz=RATE_HZ, calibration=None, filters=filters)
    return PipelineConfig(imus=(imu,), gnss_delay_s=0.0, events=(), outages=(), history_s=2.0, t0_s=T0_S)


def bench_pipeline(model, n_samples, repeat, covariance_interval_s=0.0):
    """Best samples/s of ``Pipeline.push_imu_rows`` + ``finish`` over the synthetic drive."""
    from hybridnav.fusion.pipeline import Pipeline

    rows = synthetic_rows(n_samples)
    fixes = synthetic_gnss_fixes(n_samples)
    cfg = pipeline_config(model, covariance_interval_s)
    best = best_cpu = 0.0
    for r in range(repeat + 1):  # run 0 compiles / loads the cache
        sink = CountingSink()
        p = Pipeline(cfg, [sink])
        p.add_fixes(fixes)
        t0 = time.perf_counter()
        c0 = time.process_time()
        for a in range(0, n_samples, CHUNK):
            p.push_imu_rows("imu", rows[a:a + CHUNK])
        p.finish()
        el = time.perf_counter() - t0
        cpu = time.process_time() - c0
        if r > 0:
            best = max(best, n_samples / el)
            best_cpu = max(best_cpu, n_samples / max(cpu, 1e-9))
    name = "imu-" + model
    stats = p.stats()
    detail = {"cpu_time_sps": best_cpu, "rows": sink.rows, "fixes": len(fixes),
              "final_north_m_vs_truth": _north_m(sink.last) - SPEED_MPS * (n_samples - 1) / RATE_HZ}
    if model == "ins15":
        ins = stats["ins15"]["imu"]
        detail.update({"position_updates": ins["position_updates"], "gate_rejections": ins["gate_rejections"],
                       "reanchors": ins["reanchors"]})
    else:
        sol = stats["pipeline"]["imu"]["solutions"][name]
        detail.update({"used_update": sol["used_update"], "reanchors": sol["reanchors"]})
    return best, detail


def _north_m(row):
    """North offset [m] of a solution row from the synthetic drive's start."""
    from hybridnav.core.constants import deg_to_rad
    from hybridnav.core.frames import curvilinear_offset_from_geodetic
    from hybridnav.core.stream import ROW_ALT, ROW_LAT, ROW_LON

    n, _, _ = curvilinear_offset_from_geodetic(deg_to_rad(row[ROW_LAT]), deg_to_rad(row[ROW_LON]), row[ROW_ALT],
                                               deg_to_rad(LAT0_DEG), deg_to_rad(LON0_DEG), ALT0_M)
    return float(n)


# ---------------------------------------------------------------------------
# the straightforward numpy ins15 (the ratio's denominator)
# ---------------------------------------------------------------------------
_A = 6378137.0
_E2 = 6.69437999014e-3
_OMEGA = 7.292115e-5


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _qmul(p, q):
    return np.array([p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3],
                     p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2],
                     p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1],
                     p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]])


def _qrot(r):
    a = np.linalg.norm(r)
    if a < 1e-12:
        return np.array([1.0, 0.5 * r[0], 0.5 * r[1], 0.5 * r[2]])
    return np.concatenate([[math.cos(0.5 * a)], math.sin(0.5 * a) / a * r])


def _qdcm(q):
    w, x, y, z = q
    return np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


def numpy_ins15(gyro, acc, dt, fk, fpos, fvel, prm_arw, prm_vrw, tau, sig_b):
    """15-state error-state INS in plain numpy: full 15x15 products for ``P``, Joseph updates.

    The same model as :mod:`hybridnav.core.ins15` to first order (trapezoidal increments,
    rotation compensation, Coriolis, transport rate, gravity, bias Gauss-Markov; coning and
    sculling and the offset scale factors left out), on NED metres about a fixed origin.
    """
    lat0 = math.radians(LAT0_DEG)
    lon0 = math.radians(LON0_DEG)
    p = np.zeros(3)
    v = np.array([SPEED_MPS, 0.0, 0.0])
    q = np.array([1.0, 0.0, 0.0, 0.0])
    bg = np.zeros(3)
    ba = np.zeros(3)
    P = np.diag([4.0] * 3 + [0.01] * 3 + [1e-4] * 3 + [1e-6] * 3 + [1e-3] * 3)
    I15 = np.eye(15)
    R_pos = np.eye(3)
    R_vel = np.eye(3) * 0.01
    fixes = dict(zip(fk.tolist(), range(len(fk))))
    g_prev = gyro[0]
    a_prev = acc[0]
    for kk in range(len(dt)):
        h = dt[kk]
        dth = 0.5 * (g_prev + gyro[kk]) * h - bg * h
        dvb = 0.5 * (a_prev + acc[kk]) * h - ba * h
        g_prev = gyro[kk]
        a_prev = acc[kk]
        s = math.sin(lat0 + p[0] / 6.37e6)
        lat = lat0 + p[0] / (_A * (1 - _E2) / (1 - _E2 * s * s) ** 1.5 + ALT0_M)
        sl, cl = math.sin(lat), math.cos(lat)
        rn = _A * (1 - _E2) / (1 - _E2 * sl * sl) ** 1.5
        re = _A / math.sqrt(1 - _E2 * sl * sl)
        hgt = ALT0_M - p[2]
        wie = np.array([_OMEGA * cl, 0.0, -_OMEGA * sl])
        wen = np.array([v[1] / (re + hgt), -v[0] / (rn + hgt), -v[1] * sl / cl / (re + hgt)])
        win = wie + wen
        grav = 9.7803253359 * (1 + 0.00193185265241 * sl * sl) / math.sqrt(1 - _E2 * sl * sl) \
            * (1 - 2 * hgt / _A)
        C = _qdcm(q)
        dvn = C @ (dvb + 0.5 * np.cross(dth, dvb))
        v_new = v + dvn - 0.5 * np.cross(win * h, dvn) + (np.array([0.0, 0.0, grav]) - np.cross(2 * wie + wen, v)) * h
        p = p + 0.5 * (v + v_new) * h
        v = v_new
        q = _qmul(_qmul(_qrot(-win * h), q), _qrot(dth))
        q = q / np.linalg.norm(q)
        f_n = C @ (dvb / h)
        F = np.zeros((15, 15))
        F[0:3, 3:6] = np.eye(3)
        F[3:6, 6:9] = _skew(f_n)
        F[3:6, 3:6] = -_skew(2 * wie + wen)
        F[5, 2] = 2 * grav / _A
        F[3:6, 12:15] = -C
        F[6:9, 6:9] = -_skew(win)
        F[6:9, 9:12] = C
        F[9:12, 9:12] = -np.eye(3) / tau
        F[12:15, 12:15] = -np.eye(3) / tau
        Phi = I15 + F * h
        Q = np.diag([0.0] * 3 + [prm_vrw ** 2 * h] * 3 + [prm_arw ** 2 * h] * 3 + [2 * sig_b[0] ** 2 / tau * h] * 3
                    + [2 * sig_b[1] ** 2 / tau * h] * 3)
        P = Phi @ P @ Phi.T + Q
        if kk in fixes:
            a = fixes[kk]
            for z, R, off in ((np.array([(fpos[a, 0] - lat0) * (rn + ALT0_M),
                                         (fpos[a, 1] - lon0) * (re + ALT0_M) * math.cos(lat0),
                                         ALT0_M - fpos[a, 2]]) - p, R_pos, 0),
                              (fvel[a] - v, R_vel, 3)):
                H = np.zeros((3, 15))
                H[:, off:off + 3] = np.eye(3)
                S = H @ P @ H.T + R
                K = P @ H.T @ np.linalg.inv(S)
                dx = K @ z
                IKH = I15 - K @ H
                P = IKH @ P @ IKH.T + K @ R @ K.T
                p = p + dx[0:3]
                v = v + dx[3:6]
                q = _qmul(_qrot(-dx[6:9]), q)
                q = q / np.linalg.norm(q)
                bg = bg + dx[9:12]
                ba = ba + dx[12:15]
    return p, v


def bench_numpy(n_samples, repeat):
    gyro, acc, dt = synthetic_chunk(0, n_samples)
    fk, fpos, fvel = synthetic_fixes(0, n_samples)
    best = 0.0
    p = None
    cpu = 0.0
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        c0 = time.process_time()
        p, v = numpy_ins15(gyro, acc, dt, fk, fpos, fvel, 1e-3 / math.sqrt(RATE_HZ), 0.02 / math.sqrt(RATE_HZ),
                           300.0, (1e-5, 1e-3))
        best = max(best, n_samples / (time.perf_counter() - t0))
        cpu = max(cpu, n_samples / max(time.process_time() - c0, 1e-9))
    # sanity: the pipeline on the same input ends at about the same north offset
    _, detail = bench_pipeline("ins15", n_samples, 0)
    return best, {"cpu_time_sps": cpu, "numpy_final_north_m": float(p[0]),
                  "pipeline_final_north_m": SPEED_MPS * (n_samples - 1) / RATE_HZ + detail["final_north_m_vs_truth"]}


# ---------------------------------------------------------------------------
# the real drive end to end
# ---------------------------------------------------------------------------
def drive_run_once(out_dir):
    """``hybridnav run scenarios/car-drive-15s.toml`` in this process: read, filter, write, evaluate."""
    from hybridnav.runner import load_scenario_for_run, run_scenario

    scenario, text = load_scenario_for_run(SCENARIO_15S)
    res = run_scenario(scenario, out_dir, scenario_text=text, overwrite=True)
    n = res.stats["imu_log"]["imu"]["rows"]
    ins = res.stats["ins15"]["imu"]
    cps = [c["horizontal_m"] for c in res.metrics["checkpoints"] if c["t_into_outage_s"] == 15.0]
    return n, {"position_updates": ins["position_updates"], "nhc_updates": ins["nhc_updates"],
               "zupt_updates": ins["zupt_updates"], "median_15s_error_m": float(np.median(cps)),
               "max_15s_error_m": float(np.max(cps)), "run_elapsed_s": res.elapsed_s}


def bench_drive(fn, min_samples):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run")
        n, info = fn(out)  # warm-up: numba cache loaded / compiled, files in the page cache
        total = 0
        runs_s = []
        t0 = time.perf_counter()
        c0 = time.process_time()
        while total < min_samples:
            t_run = time.perf_counter()
            n, info = fn(out)
            runs_s.append(time.perf_counter() - t_run)
            total += n
        el = time.perf_counter() - t0
        info["cpu_time_sps"] = total / max(time.process_time() - c0, 1e-9)
        # the host's load moves single runs by a factor of two: each run's time, and the rate of the median one
        info["run_s"] = [round(x, 4) for x in runs_s]
        info["median_run_sps"] = n / float(np.median(runs_s))
        info["best_run_sps"] = n / min(runs_s)
        info["solution_csv_bytes"] = os.path.getsize(os.path.join(out, "solution_imu-ins15.csv"))
    info["samples"] = total
    info["seconds"] = el
    return total / el, info


# ---------------------------------------------------------------------------
# subprocess measurements
# ---------------------------------------------------------------------------
def replay_child(scenario_path):
    """``hybridnav run`` on a replay (benchmarks/replay_drive.py) in a fresh process; print peak RSS."""
    from hybridnav.runner import load_scenario_for_run, run_scenario

    scenario, text = load_scenario_for_run(scenario_path)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_scenario(scenario, tmp, scenario_text=text, overwrite=True)
        el = time.perf_counter() - t0
        size = os.path.getsize(os.path.join(tmp, "solution_imu-ins15.csv"))
    n = res.stats["imu_log"]["imu"]["rows"]
    print(json.dumps({"imu_rows": n, "peak_rss_mb": _rss_mb(), "seconds": el, "sps": n / el,
                      "solution_csv_mb": size / 1e6, "resets": res.stats["ins15"]["imu"]["resets"],
                      "n_checkpoints": len(res.metrics["checkpoints"])}))


def bench_replays(passes_short, passes_long):
    from replay_drive import write_replay

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, passes in (("short", passes_short), ("long", passes_long)):
            path, facts = write_replay(os.path.join(tmp, label), passes)
            d = _child(["--_replay", str(path)])
            d.update(facts)
            out[label] = d
    return out


def _hybridnav_command():
    """The ``hybridnav`` console script beside this interpreter (the venv's), else ``-m hybridnav.cli``."""
    script = Path(sys.executable).with_name("hybridnav")
    return [str(script)] if script.exists() else [sys.executable, "-m", "hybridnav.cli"]


def _timed_process(argv, env, cwd):
    t0 = time.perf_counter()
    subprocess.run(argv, env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _stop_warmups(cache):
    """End the background compilation a cold run started (hybridnav.runner.warm) before its cache goes."""
    import signal

    for lock in Path(cache).glob("*/warmup.pid"):
        try:
            os.killpg(int(lock.read_text()), signal.SIGTERM)
        except (OSError, ValueError):
            pass


def bench_processes(repeat, cold):
    """Whole-process wall-clock seconds (module docstring): warm medians, and cold first runs."""
    import statistics

    out = {}
    env = dict(os.environ)
    env.pop("HYBRIDNAV_NO_JIT", None)
    with tempfile.TemporaryDirectory() as tmp:
        cases = {"python": [sys.executable, "-c", "pass"],
                 "import_cli": [sys.executable, "-c", "import hybridnav.cli"]}
        runs = {"car_drive_15s": SCENARIO_15S, "demo": SCENARIO_DEMO}
        for key, scenario in runs.items():
            if key == "car_drive_15s" and not DRIVE.exists():
                continue
            cases[key] = _hybridnav_command() + ["run", str(scenario), "--out", os.path.join(tmp, key), "--overwrite"]
        for key, argv in cases.items():
            _timed_process(argv, env, tmp)  # untimed: the cache filled, the files in the page cache
            times = [_timed_process(argv, env, tmp) for _ in range(max(1, repeat))]
            out["process_%s_warm_s" % key] = statistics.median(times)
        if cold:
            for key in runs:
                if key not in cases:
                    continue
                with tempfile.TemporaryDirectory() as cache:
                    out["process_%s_cold_s" % key] = _timed_process(cases[key], dict(env, NUMBA_CACHE_DIR=cache), tmp)
                    _stop_warmups(cache)
    return out


def _child(args, env=None):
    proc = subprocess.run([sys.executable, __file__] + args, capture_output=True, text=True, env=env, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def micropython_figure():
    script = ROOT / "benchmarks" / "micropython.py"
    if not script.exists():
        return None, "benchmarks/micropython.py not found"
    try:
        proc = subprocess.run([sys.executable, str(script), "--json"], capture_output=True, text=True, timeout=600)
        d = json.loads(proc.stdout[proc.stdout.index("{"):])
    except Exception as exc:  # noqa: BLE001 - report why the figure is missing
        return None, "micropython.py failed: %s" % (str(exc)[:200],)
    # the slower of the two models' median CPU-time predict rates (the target holds for both)
    keys = ("micropython_ahrs9_corrected_predict_sps", "micropython_ahrs9_faithful_predict_sps")
    if all(k in d for k in keys):
        return min(d[k] for k in keys), {k: d[k] for k in keys}
    return None, d


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per figure (best or median is kept)")
    ap.add_argument("--ahrs9-samples", type=int, default=500_000)
    ap.add_argument("--ins15-samples", type=int, default=200_000)
    ap.add_argument("--numpy-samples", type=int, default=20_000)
    ap.add_argument("--drive-samples", type=int, default=500_000)
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run, not the figures)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-cache processes (about a minute)")
    ap.add_argument("--no-micropython", action="store_true")
    ap.add_argument("--_replay", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a._replay is not None:
        return replay_child(a._replay)
    if a.quick:
        a.ahrs9_samples, a.ins15_samples, a.numpy_samples, a.drive_samples, a.repeat = 20000, 20000, 2000, 1, 1
    r = {"load_average_start": os.getloadavg()}
    r["ahrs9_filter_sps"], r["ahrs9_detail"] = bench_pipeline("corrected", a.ahrs9_samples, a.repeat)
    r["ins15_filter_sps"], r["ins15_detail"] = bench_pipeline("ins15", a.ins15_samples, a.repeat)
    r["ins15_filter_interval_sps"], r["ins15_interval_detail"] = bench_pipeline("ins15", a.ins15_samples, a.repeat,
                                                                                0.05)
    r["numpy_ins15_sps"], r["numpy_detail"] = bench_numpy(a.numpy_samples, 1)
    r["numpy_ratio"] = r["ins15_filter_sps"] / r["numpy_ins15_sps"]
    r["drive_end_to_end_sps"] = None
    if DRIVE.exists():
        r["drive_end_to_end_sps"], r["drive_detail"] = bench_drive(drive_run_once, a.drive_samples)
        reps = bench_replays(1, 2 if a.quick else 13)
        r["stream_rss_10min_mb"] = reps["short"]["peak_rss_mb"]
        r["stream_rss_2h_mb"] = reps["long"]["peak_rss_mb"]
        r["stream_rss_ratio"] = r["stream_rss_2h_mb"] / r["stream_rss_10min_mb"]
        r["stream_detail"] = reps
    else:
        r["drive_detail"] = "%s not found" % DRIVE
        r["stream_rss_10min_mb"] = r["stream_rss_2h_mb"] = r["stream_rss_ratio"] = None
    r.update(bench_processes(a.repeat, not a.no_cold))
    r["peak_rss_mb"] = _rss_mb()
    if a.no_micropython:
        r["micropython_ahrs9_predict_sps"], r["micropython_detail"] = None, "not run (--no-micropython)"
    else:
        r["micropython_ahrs9_predict_sps"], r["micropython_detail"] = micropython_figure()
    r["load_average_end"] = os.getloadavg()
    if a.json:
        print(json.dumps(r, indent=1, default=float))
        return None
    for key, v in r.items():
        if key.endswith("_detail") or key.startswith("load_average"):
            continue
        print("%-36s %s" % (key, "null" if v is None else ("%.4g" % v if isinstance(v, float) else v)))
    for key, v in r.items():
        if key.endswith("_detail") or key.startswith("load_average"):
            print("%-36s %s" % (key, v))
    return None


if __name__ == "__main__":
    main()
