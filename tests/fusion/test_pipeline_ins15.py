"""The strapdown filter in the one pipeline, on a simulated, turn-rich drive with exact truth.

Truth from :func:`hybridnav.sim.trajectory.build_trajectory` (analytic route, inverse
mechanisation); the IMU errors (constant biases, white noise) and the GNSS noise are drawn here
from fixed seeds.  Also: stale rows / non-increasing times / jumps, chunk invariance, the
record-by-record path against the whole-log one, the outage schedule against hand-counted
windows, and a whole run from files we write (raw IMU CSV with cut first and last lines and
repeated rows, RTKLIB TIMETAG, RTKLIB .pos) through ``hybridnav.runner``.
"""

import math
import struct

import numpy as np
import pytest
from pipeline_helpers import config, ins15_imu

from hybridnav.core.constants import STANDARD_GRAVITY_MPS2, deg_to_rad, rad_to_deg
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.core.rotation import wrap_pi
from hybridnav.core.stream import IM_ACC, IM_EULER, IM_GYRO, IM_SIZE, IM_SPEED, IM_STALE, IM_T
from hybridnav.evaluation import errors_vs_reference
from hybridnav.fusion.pipeline import Pipeline
from hybridnav.fusion.rows import solution_columns
from hybridnav.runner import outage_schedule
from hybridnav.runner.sinks import RecordSink
from hybridnav.sensors.records import GnssFix
from hybridnav.sim.trajectory import build_trajectory

RATE_HZ = 100.0
T0 = 1.75e9  # POSIX start
START = {"lat_deg": 40.1, "lon_deg": -105.15, "alt_hae_m": 1600.0, "heading_deg": 20.0}
WAIT_S = 30.0
G = STANDARD_GRAVITY_MPS2


def _route():
    segs = [{"kind": "wait", "duration_s": WAIT_S}, {"kind": "accelerate", "speed_mps": 10.0, "accel_mps2": 1.5}]
    for i in range(8):
        segs += [
            {"kind": "turn", "angle_deg": 90.0 * (1 if i % 2 == 0 else -1) * (1 + i % 2), "radius_m": 20.0 + 6 * i},
            {"kind": "straight", "duration_s": 6.0},
            {"kind": "accelerate", "speed_mps": 6.0 + 3.0 * (i % 3), "accel_mps2": 1.0},
        ]
    segs += [{"kind": "stop", "decel_mps2": 2.0}, {"kind": "wait", "duration_s": 15.0}]
    return build_trajectory(START, segs, rate_hz=RATE_HZ, t0_s=T0)


TRAJ = _route()
GYRO_ARW = deg_to_rad(0.0038)
ACC_VRW = 70e-6 * G
GYRO_BIAS = np.array([deg_to_rad(0.3), -deg_to_rad(0.2), deg_to_rad(0.25)])
ACC_BIAS = np.array([0.02, -0.03, 0.025])
#: [imu.filter.ins15] keys of the test IMU: its noise figures, tight detector and floors
KEYS = dict(gyro_arw_degps_rthz=0.0038, accel_vrw_ug_rthz=70.0, gyro_bias_instability_degph=5.0, bias_tau_s=1000.0,
            accel_bias_instability_ug=2e-4 / G * 1e6, gyro_bias_sigma0_degps=0.5, accel_bias_sigma0_mg=0.05 / G * 1e3,
            fix_sigma_floor_m=0.01, vel_sigma_floor_mps=0.01, static_window=50, static_acc_std_mps2=0.05,
            static_gyro_std_radps=deg_to_rad(0.5), static_gyro_mean_max_radps=0.05, nhc_sigma_mps=0.05)


def _truth_t():
    return TRAJ.t_s + T0 if TRAJ.t_s[0] < 1e6 else TRAJ.t_s


def _imu(seed=1):
    rng = np.random.default_rng(seed)
    n = len(TRAJ.t_s)
    gyro = TRAJ.omega_ib_b + GYRO_BIAS + rng.normal(0.0, GYRO_ARW * math.sqrt(RATE_HZ), (n, 3))
    acc = TRAJ.f_b + ACC_BIAS + rng.normal(0.0, ACC_VRW * math.sqrt(RATE_HZ), (n, 3))
    return _truth_t().copy(), gyro, acc


SIG_POS = 0.05
SIG_VEL = 0.05


def _gnss(seed=2, rate_hz=4.0, stamp_lag_s=0.0, offset_s=0.003):
    """Fixes every 1/rate_hz s (at times off the IMU grid by ``offset_s``), stamped ``stamp_lag_s`` late."""
    rng = np.random.default_rng(seed)
    t_truth = _truth_t()
    t_meas = np.arange(t_truth[0] + 0.5 + offset_s, t_truth[-1] - 0.5, 1.0 / rate_hz)
    lat = np.interp(t_meas, t_truth, TRAJ.lat_rad)
    lon = np.interp(t_meas, t_truth, TRAJ.lon_rad)
    alt = np.interp(t_meas, t_truth, TRAJ.alt_hae_m)
    vel = np.column_stack([np.interp(t_meas, t_truth, TRAJ.vel_n[:, i]) for i in range(3)])
    pos = [geodetic_from_curvilinear_offset(*rng.normal(0.0, SIG_POS, 3), lat[i], lon[i], alt[i])
           for i in range(len(t_meas))]
    vel = vel + rng.normal(0.0, SIG_VEL, vel.shape)
    fixes = []
    for i, (la, lo, h) in enumerate(pos):
        fixes.append(GnssFix(t_s=float(t_meas[i] + stamp_lag_s), lat_deg=rad_to_deg(la), lon_deg=rad_to_deg(lo),
                             alt_hae_m=h, vel_north_mps=float(vel[i, 0]), vel_east_mps=float(vel[i, 1]),
                             vel_down_mps=float(vel[i, 2]), sigma_north_m=SIG_POS, sigma_east_m=SIG_POS,
                             sigma_down_m=SIG_POS, sigma_vel_north_mps=SIG_VEL, sigma_vel_east_mps=SIG_VEL,
                             sigma_vel_down_mps=SIG_VEL, fix_quality=4, valid=True))
    return fixes


def _rows(t, gyro, acc, stale=None):
    rows = np.full((len(t), IM_SIZE), np.nan)
    rows[:, IM_T] = t
    rows[:, IM_ACC:IM_ACC + 3] = acc
    rows[:, IM_GYRO:IM_GYRO + 3] = gyro
    rows[:, IM_STALE] = 0.0 if stale is None else stale
    return rows


class Run:
    """A strapdown run through the pipeline: ``columns`` (forward), ``smoothed``, ``stats``, ``filter``."""

    def __init__(self, imu, fixes, outages=(), stale=None, delay=0.0, chunks=None, **keys):
        t, gyro, acc = imu
        k = dict(KEYS)
        k.update(keys)
        t0 = float(t[0])
        cfg = config(ins15_imu(rate_hz=RATE_HZ, **k), gnss_delay_s=delay,
                     outages=[(a - t0, b - t0) for a, b in outages], t0_s=t0)
        self.sink = RecordSink()
        self.pipeline = Pipeline(cfg, [self.sink])
        self.pipeline.add_fixes(fixes)
        rows = _rows(t, gyro, acc, stale)
        edges = [0] + list(chunks or []) + [len(rows)]
        for a, b in zip(edges, edges[1:]):
            self.pipeline.push_imu_rows("a", rows[a:b])
        self.pipeline.finish()
        self.rows = self.sink.rows("a-ins15")
        self.columns = solution_columns(self.rows)
        smoothed = self.sink.rows("a-ins15_smoothed")
        self.smoothed = solution_columns(smoothed) if len(smoothed) else None
        self.stats = self.pipeline.stats()["ins15"]["a"]
        self.filter = self.pipeline.runner("a-ins15").filter


def _errors(cols):
    t = _truth_t()
    step = 25  # the truth at 4 Hz
    return errors_vs_reference(cols["t_s"], cols["lat_deg"], cols["lon_deg"], cols["alt_hae_m"], t[::step],
                               rad_to_deg(TRAJ.lat_rad[::step]), rad_to_deg(TRAJ.lon_rad[::step]),
                               TRAJ.alt_hae_m[::step], ref_vel_n=TRAJ.vel_n[::step],
                               sol_sigma_north_m=cols["sigma_north_m"], sol_sigma_east_m=cols["sigma_east_m"])


def _outages():
    t = _truth_t()
    move = t[0] + WAIT_S + 8.0
    return [(move + 20.0 * k, move + 20.0 * k + 12.0) for k in range(4)]


def _end_errors(err, outages):
    out = []
    for a, b in outages:
        m = (err["t_s"] >= a) & (err["t_s"] < b) & err["valid"]
        out.append(err["horizontal_m"][np.flatnonzero(m)[-1]])
    return np.array(out)


@pytest.fixture(scope="module")
def imu():
    return _imu()


@pytest.fixture(scope="module")
def gnss():
    return _gnss()


@pytest.fixture(scope="module")
def nhc_run(imu, gnss):
    return Run(imu, gnss, _outages(), smooth=True)


# ---------------------------------------------------------------------------
# alignment
# ---------------------------------------------------------------------------
def test_static_alignment_levels_and_finds_the_gyro_bias_then_gnss_course_gives_the_heading(nhc_run):
    st = nhc_run.stats
    assert st["static_alignments"] > 50  # re-levelled every 0.1 s of the 30 s standstill
    cols = nhc_run.columns
    t_truth = _truth_t()
    # end of the standstill: the tilt error is the accelerometer bias over g (levelling cannot separate them)
    i = int(np.searchsorted(cols["t_s"], t_truth[0] + WAIT_S - 0.5))
    k = int(np.searchsorted(t_truth, cols["t_s"][i]))
    roll_err = deg_to_rad(cols["roll_deg"][i]) - TRAJ.roll_rad[k]
    pitch_err = deg_to_rad(cols["pitch_deg"][i]) - TRAJ.pitch_rad[k]
    # roll = atan2(-f_y, -f_z) and pitch = atan2(f_x, ...) with a level IMU: the tilt errors are those
    # of the accelerometer bias, -b_y/g and +b_x/g, split by the ZUPTs with the bias estimate
    assert abs(roll_err) < abs(ACC_BIAS[1]) / G + 1e-3
    assert abs(pitch_err) < abs(ACC_BIAS[0]) / G + 1e-3
    # heading set from the GNSS course as soon as the speed passes 1 m/s (the route accelerates at 1.5 m/s^2)
    t_move = t_truth[0] + WAIT_S
    assert st["heading_init_t_s"] is not None and t_move + 0.5 < st["heading_init_t_s"] < t_move + 2.0
    # after 10 s of driving the yaw is within 0.5 deg of the truth
    i = int(np.searchsorted(cols["t_s"], t_move + 10.0))
    k = int(np.searchsorted(t_truth, cols["t_s"][i]))
    assert abs(wrap_pi(deg_to_rad(cols["yaw_deg"][i]) - TRAJ.yaw_rad[k])) < deg_to_rad(0.5)
    # gyro bias: the filter's estimate is the true bias to a small fraction of it
    bg = nhc_run.filter.gyro_bias_radps()
    assert np.all(np.abs(bg - GYRO_BIAS) < 0.1 * np.abs(GYRO_BIAS))


# ---------------------------------------------------------------------------
# NHC, consistency, smoother
# ---------------------------------------------------------------------------
def test_nhc_reduces_outage_drift_and_the_filter_is_consistent(imu, gnss, nhc_run):
    outages = _outages()
    plain = Run(imu, gnss, outages, nhc=False)
    e_nhc = _end_errors(_errors(nhc_run.columns), outages)
    e_plain = _end_errors(_errors(plain.columns), outages)
    assert plain.stats["nhc_updates"] == 0 and nhc_run.stats["nhc_updates"] > 1000
    assert np.median(e_nhc) < 0.5 * np.median(e_plain)
    assert np.max(e_nhc) < np.max(e_plain)
    # consistency over the run: >= 95 % of horizontal errors inside 3 sqrt(sN^2 + sE^2)
    err = _errors(nhc_run.columns)
    ok = err["valid"]
    bound = 3.0 * np.hypot(err["sigma_north_m"], err["sigma_east_m"])
    assert np.mean(err["horizontal_m"][ok] <= bound[ok]) >= 0.95


def test_smoother_reduces_the_error_inside_outages(nhc_run):
    outages = _outages()
    fwd = _errors(nhc_run.columns)
    smo = _errors(nhc_run.smoothed)
    assert nhc_run.stats["smoother_epochs"] > 1000

    def rms_in_outages(err):
        m = np.zeros(len(err["t_s"]), dtype=bool)
        for a, b in outages:
            m |= (err["t_s"] >= a) & (err["t_s"] < b)
        m &= err["valid"]
        return math.sqrt(np.mean(err["horizontal_m"][m] ** 2))

    assert rms_in_outages(smo) < 0.6 * rms_in_outages(fwd)


@pytest.mark.parametrize("interval_s", [0.05, 0.1])
def test_a_covariance_interval_keeps_the_accuracy_and_the_consistency(imu, gnss, nhc_run, interval_s):
    """Propagating the covariance once 50 or 100 ms have gathered (the summed F dt) instead of at every
    10 ms sample: the same outage drift to a few centimetres, still consistent."""
    outages = _outages()
    run = Run(imu, gnss, outages, covariance_interval_s=interval_s)
    e_ref = _end_errors(_errors(nhc_run.columns), outages)
    e = _end_errors(_errors(run.columns), outages)
    assert np.max(np.abs(e - e_ref)) < 0.1 + 0.1 * np.max(e_ref)
    err = _errors(run.columns)
    ok = err["valid"]
    assert np.mean(err["horizontal_m"][ok] <= 3.0 * np.hypot(err["sigma_north_m"], err["sigma_east_m"])[ok]) >= 0.95


# ---------------------------------------------------------------------------
# latency
# ---------------------------------------------------------------------------
def test_latency_fixes_applied_at_their_measurement_time(imu):
    outages = _outages()
    on_time = Run(imu, _gnss(), outages)
    late = _gnss(stamp_lag_s=0.3)  # stamps 0.3 s after the measurement
    handled = Run(imu, late, outages, delay=0.3)
    ignored = Run(imu, late, outages, delay=0.0)

    def moving_error(res):
        err = _errors(res.columns)
        t = err["t_s"]
        m = err["valid"] & (t > _truth_t()[0] + WAIT_S + 3)
        for a, b in outages:
            m &= ~((t >= a - 1.0) & (t < b + 3.0))
        return np.median(err["horizontal_m"][m])

    e_on, e_handled, e_ignored = moving_error(on_time), moving_error(handled), moving_error(ignored)
    assert e_on < 0.05
    assert abs(e_handled - e_on) < 0.01
    # unhandled, the fixes pull the solution ~0.3 s x speed (6-12 m/s) back along the track
    assert e_ignored > 20 * e_on
    assert (ignored.stats["gate_rejections"] + ignored.stats["resets"]
            > handled.stats["gate_rejections"] + handled.stats["resets"])


def test_fixes_off_the_imu_grid_are_carried_to_the_sample(imu):
    # fixes 7 ms before an IMU sample (applied up to one period late) are as good as fixes on it
    a = Run(imu, _gnss(offset_s=0.0))
    b = Run(imu, _gnss(offset_s=0.003))
    ea, eb = _errors(a.columns), _errors(b.columns)
    m = ea["valid"] & eb["valid"]
    assert abs(np.median(ea["horizontal_m"][m]) - np.median(eb["horizontal_m"][m])) < 0.005


def test_record_by_record_in_arrival_order_gives_the_whole_log_run(imu):
    """Fixes stamped 0.12 s late arrive when the IMU reaches their stamp, after their measurement
    time: each is applied there by rewinding, and once it is in, the rows are the whole-log run's
    and the first of them says that an update was applied."""
    lag = 0.12
    t, gyro, acc = imu
    n = int(60 * RATE_HZ)
    part = (t[:n], gyro[:n], acc[:n])
    fixes = [f for f in _gnss(stamp_lag_s=lag) if f.t_s < t[n - 1]]
    whole = Run(part, fixes, delay=lag)
    cfg = config(ins15_imu(rate_hz=RATE_HZ, **KEYS), gnss_delay_s=lag, t0_s=float(t[0]), history_s=2.0)
    sink = RecordSink()
    p = Pipeline(cfg, [sink])
    rows = _rows(*part)
    j = 0
    for i in range(n):
        while j < len(fixes) and fixes[j].t_s <= rows[i, IM_T]:
            p.push_fix(fixes[j])
            j += 1
        p.push_imu_rows("a", rows[i:i + 1], keep_history=True)
    p.finish()
    fed = sink.rows("a-ins15")
    ref = whole.rows
    i0 = int(np.searchsorted(ref[:, 0], fed[0, 0]))
    ref = ref[i0:]
    assert np.array_equal(ref[:, 0], fed[:, 0])
    t_meas = np.array([f.t_s - lag for f in fixes])
    pending = np.zeros(len(fed), dtype=bool)
    for tm in t_meas:
        pending |= (fed[:, 0] >= tm - 1e-9) & (fed[:, 0] < tm + lag)
    assert (~pending).sum() > 0.4 * len(fed)
    cols = solution_columns(fed)
    ref_cols = solution_columns(ref)
    for name in ("lat_deg", "lon_deg", "alt_hae_m", "vel_north_mps", "vel_east_mps", "vel_down_mps", "roll_deg",
                 "pitch_deg", "yaw_deg"):
        np.testing.assert_array_equal(cols[name][~pending], ref_cols[name][~pending], err_msg=name)
    # the first row emitted once a fix is in says so (every fix here is used: no outage)
    first_after = np.searchsorted(fed[:, 0], np.array([f.t_s for f in fixes]) - 1e-9)
    first_after = first_after[first_after < len(fed)]
    assert np.all(cols["update"][first_after] != 0)
    assert p.stats()["ins15"]["a"]["position_updates"] == whole.stats["position_updates"]
    # rows emitted while a fix is pending are predictions: they differ from the whole-log run by at
    # most the correction a fix brings, 0.18 m north here at 10 m/s (docs/results.md quotes it)
    dn = (cols["lat_deg"] - ref_cols["lat_deg"]) * 111_000.0
    assert 0.0 < np.max(np.abs(dn[pending])) < 0.5


@pytest.mark.parametrize("chunks", [[7, 1000, 3001], list(range(2900, 3300, 1)), [5000]])
def test_any_chunking_gives_the_same_rows(imu, gnss, nhc_run, chunks):
    t, gyro, acc = imu
    run = Run(imu, gnss, _outages(), smooth=True, chunks=chunks)
    np.testing.assert_array_equal(run.rows, nhc_run.rows)
    np.testing.assert_array_equal(run.sink.rows("a-ins15_smoothed"), nhc_run.sink.rows("a-ins15_smoothed"))


def test_a_disk_backed_smoother_history_gives_the_same_smoothed_solution(imu, gnss, nhc_run, tmp_path):
    t, gyro, acc = imu
    t0 = float(t[0])
    cfg = config(ins15_imu(rate_hz=RATE_HZ, smooth=True, **KEYS), t0_s=t0,
                 outages=[(a - t0, b - t0) for a, b in _outages()])
    sink = RecordSink()
    epochs = nhc_run.stats["smoother_epochs"] + 8
    p = Pipeline(cfg, [sink], smoother_storage={"a": (epochs, str(tmp_path / "hist"))})
    p.add_fixes(gnss)
    p.push_imu_rows("a", _rows(t, gyro, acc))
    p.finish()
    assert (tmp_path / "hist.pp.npy").is_file()
    np.testing.assert_array_equal(sink.rows("a-ins15_smoothed"), nhc_run.sink.rows("a-ins15_smoothed"))


# ---------------------------------------------------------------------------
# bad IMU data
# ---------------------------------------------------------------------------
def test_stale_rows_are_skipped_with_time_kept_and_bad_times_counted(imu, gnss):
    t, gyro, acc = imu
    sl = slice(0, 9000)
    t, gyro, acc = t[sl], gyro[sl], acc[sl]
    # repeat some rows' values under the next row's time (stale readings)
    idx = np.arange(3100, 8900, 37)
    g2, a2 = gyro.copy(), acc.copy()
    g2[idx] = g2[idx - 1]
    a2[idx] = a2[idx - 1]
    stale = np.zeros(len(t))
    stale[idx] = 1.0
    with_stale = Run((t, g2, a2), gnss, stale=stale)
    keep = stale == 0.0
    dropped = Run((t[keep], gyro[keep], acc[keep]), gnss)
    assert with_stale.stats["stale_skipped"] == len(idx)
    assert with_stale.stats["time_jumps"] == 0  # a step over a stale row spans two rows: not a jump
    np.testing.assert_array_equal(with_stale.columns["lat_deg"], dropped.columns["lat_deg"])
    # a backwards time and a 0.5 s gap
    t3 = t.copy()
    t3[5000] = t3[4990]
    t3[6001:] += 0.5
    res = Run((t3, gyro, acc), gnss)
    assert res.stats["time_not_increasing"] == 1
    assert res.stats["time_jumps"] == 1
    assert res.stats["max_step_s"] == pytest.approx(0.51, abs=1e-6)
    assert len(res.columns["t_s"]) == len(dropped.columns["t_s"]) + len(idx) - 1
    assert np.all(np.diff(res.columns["t_s"]) > 0)


def test_a_run_whose_fixes_are_all_withheld_never_starts(imu, gnss):
    t = imu[0]
    res = Run(imu, gnss, [(t[0] - 10, t[-1] + 10)])
    assert len(res.rows) == 0 and not res.filter.initialised
    assert res.stats["fixes_in_outages"] == len(gnss)


def test_outage_schedule_counts_the_upstream_windows():
    # the drive: first GNSS epoch at 0, last at 549 s
    w15 = outage_schedule(0.0, 549.0, 40.0, 45.0, 15.0, 30.0)
    assert len(w15) == 11
    assert w15[0] == (40.0, 55.0) and w15[-1] == (490.0, 505.0)  # 505 + 30 <= 549; 550 would not fit
    w60 = outage_schedule(0.0, 549.0, 40.0, 180.0, 60.0, 30.0)
    assert w60 == [(40.0, 100.0), (220.0, 280.0), (400.0, 460.0)]
    with pytest.raises(ValueError, match="period_s"):
        outage_schedule(0.0, 10.0, 1.0, 0.0, 1.0, 0.0)


def test_positions_without_sigmas_get_the_documented_defaults(imu):
    """A GNSS log of positions only (no sigmas, no quality table entry, no HDOP): the filter uses
    sigma_horizontal_default_m / sigma_down_default_m and still starts and follows the fixes."""
    fixes = []
    for f in _gnss(rate_hz=1.0):
        fixes.append(GnssFix(t_s=f.t_s, lat_deg=f.lat_deg, lon_deg=f.lon_deg, alt_hae_m=f.alt_hae_m,
                             vel_north_mps=f.vel_north_mps, vel_east_mps=f.vel_east_mps, fix_quality=8, valid=True))
    run = Run(imu, fixes)
    assert run.stats["position_updates"] > 100 and run.filter.initialised
    err = _errors(run.columns)
    moving = err["valid"] & (err["t_s"] > _truth_t()[0] + WAIT_S + 10)
    assert np.median(err["horizontal_m"][moving]) < 4.0  # within the default 4 m sigma


def test_odometer_and_ahrs_columns_are_read_from_the_rows(imu, gnss):
    """The speed and Euler columns reach the filter: with the odometer on, its updates are counted."""
    t, gyro, acc = imu
    rows = _rows(t, gyro, acc)
    speed = np.interp(t, _truth_t(), TRAJ.speed_mps)
    rows[:, IM_SPEED] = speed
    rows[:, IM_EULER:IM_EULER + 3] = np.nan
    t0 = float(t[0])
    cfg = config(ins15_imu(rate_hz=RATE_HZ, odometer=True, **KEYS), t0_s=t0)
    sink = RecordSink()
    p = Pipeline(cfg, [sink])
    p.add_fixes(gnss)
    p.push_imu_rows("a", rows)
    p.finish()
    st = p.stats()["ins15"]["a"]
    assert st["odometer_updates"] > 1000 and st["attitude_updates"] == 0


# ---------------------------------------------------------------------------
# a whole run from files we write: raw IMU CSV (cut lines, stale rows) + TIMETAG + RTKLIB .pos
# ---------------------------------------------------------------------------
GPST_UTC = 18.0


def _write_files(tmp_path, imu):
    import datetime

    t, gyro, acc = imu
    # sensor axes of the drive's IMU: orientation (180, 0, 180) = diag(-1, 1, -1)
    flip = np.array([-1.0, 1.0, -1.0])
    a_g = acc * flip / G
    w_d = np.degrees(gyro * flip)
    ms = np.round((t - t[0]) * 1000.0).astype(np.int64) + 5000
    rows = ["%.6f,%.6f,%.6f,%.5f,%.5f,%.5f,%d" % (*a_g[i], *w_d[i], ms[i]) for i in range(len(t))]
    stale_lines = list(range(4000, 9000, 101))
    for i in stale_lines:
        rows[i] = ",".join(rows[i - 1].split(",")[:6] + [str(ms[i])])
    text = "3,-0.01,0.9\n" + "\n".join(rows) + "\n0.0012,0.03\n"  # cut first and last lines
    (tmp_path / "imu.csv").write_text(text)
    # TIMETAG: IMU ms 5000 at GPST t[0] + 18 s; the last pair's ms gives the end
    start_gpst = t[0] + GPST_UTC
    whole = int(math.floor(start_gpst))
    header = b"TIMETAG RTKLIB test".ljust(60, b"\0")
    body = struct.pack("<IId", 0, whole, start_gpst - whole)
    body += struct.pack("<II", 0, 0) + struct.pack("<II", int(ms[-1] - ms[0]), 123)
    (tmp_path / "imu.csv.tag").write_bytes(header + body)
    lines = ["% test solution", "%  GPST            latitude(deg) longitude(deg) height(m) Q  ns  sdn(m)  sde(m)  sdu(m)"
             "  sdne(m)  sdeu(m)  sdun(m)  age(s)  ratio  vn(m/s)  ve(m/s)  vu(m/s)  sdvn  sdve  sdvu  sdvne  sdveu  sdvun"]
    for f in _gnss():
        tg = f.t_s + GPST_UTC
        d = datetime.datetime.fromtimestamp(tg, tz=datetime.timezone.utc)
        if round((tg % 1) * 1000) == 1000:
            continue
        stamp = d.strftime("%Y/%m/%d %H:%M:%S.") + "%03d" % round((tg % 1) * 1000)
        lines.append("%s %.9f %.9f %.4f 1 20 0.0100 0.0100 0.0100 0 0 0 0 0 %.4f %.4f %.4f 0.05 0.05 0.05 0 0 0"
                     % (stamp, f.lat_deg, f.lon_deg, f.alt_hae_m, f.vel_north_mps, f.vel_east_mps, -f.vel_down_mps))
    (tmp_path / "sol.pos").write_text("\n".join(lines) + "\n")
    (tmp_path / "run.toml").write_text("""
[run]
name = "raw_files"
data_dir = "."
[[imu]]
name = "imu"
file = "imu.csv"
format = "raw_timetag"
mounting_deg = [180.0, 0.0, 180.0]
time_offset_s = 0.0
[imu.filter]
kind = "ins15"
[imu.filter.ins15]
gyro_arw_degps_rthz = 0.0038
accel_vrw_ug_rthz = 70.0
fix_sigma_floor_m = 0.05
[gnss]
source = "file"
file = "sol.pos"
rate_hz = 4.0
[outage_schedule]
first_start_after_first_epoch_s = 40.0
period_s = 20.0
length_s = 10.0
end_margin_s = 10.0
[evaluation]
checkpoints_s = [5.0, 10.0]
reference = "gnss_rtk_fixed"
""")
    return len(stale_lines)


def test_runner_raw_timetag_and_pos_files_end_to_end(tmp_path, imu):
    from hybridnav.runner import load_scenario_for_run, run_scenario

    n_stale = _write_files(tmp_path, imu)
    scenario, text = load_scenario_for_run(tmp_path / "run.toml")
    res = run_scenario(scenario, tmp_path / "out", scenario_text=text, smooth=True)
    log = res.stats["imu_log"]["imu"]
    assert log["bad_lines"] == 2 and [b["line"] for b in log["first_bad_lines"]] == [1, log["lines"]]
    assert log["stale_rows"] == n_stale
    assert res.stats["ins15"]["imu"]["stale_skipped"] == n_stale
    assert res.stats["ins15"]["imu"]["smoother_bytes_bound"] > 0
    assert {"imu-ins15", "imu-ins15_smoothed"} <= set(res.solutions)
    for f in ("solution_imu-ins15.csv", "solution_imu-ins15_smoothed.csv", "gnss.csv", "reference.csv",
              "metrics.json", "run.json"):
        assert (tmp_path / "out" / f).is_file()
    # the schedule: starts 40, 60, ... s after the first epoch, ending <= 10 s before the last
    n_out = len(res.windows)
    assert n_out >= 4
    cps = [c for c in res.metrics["checkpoints"] if c["imu"] == "imu-ins15"]
    assert len(cps) == 2 * n_out
    # against the truth: the reference is the fixes (5 cm noise), the drift is small after 10 s
    e10 = np.array([c["horizontal_m"] for c in cps if c["t_into_outage_s"] == 10.0])
    assert np.median(e10) < 1.5
    # GNSS present: the solution follows the fixes (median error a few cm)
    assert res.metrics["summary"]["imu-ins15"]["horizontal_rms_m"] < 1.0


def test_nav_solution_records_carry_the_rows(nhc_run):
    sols = nhc_run.sink.solutions("a-ins15")
    cols = nhc_run.columns
    assert len(sols) == len(cols["t_s"])
    k = len(sols) // 2
    assert sols[k].t_s == cols["t_s"][k] and sols[k].lat_deg == cols["lat_deg"][k]
    assert sols[k].yaw_rad == pytest.approx(deg_to_rad(cols["yaw_deg"][k]), abs=1e-12)
    assert sum(s.update for s in sols) == int(cols["update"].sum()) > 0
    assert len(nhc_run.sink.solutions("a-ins15_smoothed")) == len(nhc_run.smoothed["t_s"])
