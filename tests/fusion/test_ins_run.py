"""fusion/ins_pipeline.InsRun: the compiled aligned phase against the host path, and chunked streaming.

The compiled path (:func:`hybridnav.core.ins15_run.ins15_run_aligned`, used once the heading is
aligned) must give the solution of the Python event loop (``engine="host"``, the reference):
same rows, update flags, counters and final filter state, on the real car drive (15 s outage
schedule of ``scenarios/car-drive-15s.toml``, skipped without ../shared/data) and on a generated
drive with a 50 m GNSS jump over 5 fixes (gate rejections, re-acquisition resets), ZUPT/ZARU at
the stops and re-anchorings.  Streaming: the concatenated output of any chunking must equal the
single push bit for bit, also across stale rows, a backwards time and a gap; the working state
does not grow with the pushed samples.  Also: the vectorised GNSS sigmas against the per-row
table of the seed pipeline.
"""

import math
import tracemalloc

import numpy as np
import pytest

from conftest import REPO_ROOT, shared_path
from hybridnav.core.constants import deg_to_rad, rad_to_deg
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.fusion.ins import ImuNoise
from hybridnav.fusion.ins_pipeline import GnssColumns, InsOptions, InsPipelineError, InsRun, outage_schedule, run_ins
from hybridnav.sim.trajectory import build_trajectory

RATE_HZ = 100.0
T0 = 1.76e9
KEYS_STATE = ("vel_north_mps", "vel_east_mps", "vel_down_mps", "roll_deg", "pitch_deg", "yaw_deg",
              "sigma_north_m", "sigma_east_m", "sigma_down_m", "alt_hae_m")


# ---------------------------------------------------------------------------
# a generated drive: standstill, turns, a stop, more driving, a final standstill
# ---------------------------------------------------------------------------
def _route():
    start = {"lat_deg": 47.3, "lon_deg": 8.5, "alt_hae_m": 450.0, "heading_deg": -30.0}
    segs = [{"kind": "wait", "duration_s": 12.0}, {"kind": "accelerate", "speed_mps": 12.0, "accel_mps2": 2.0}]
    for i in range(4):
        segs += [{"kind": "turn", "angle_deg": 80.0 * (1 if i % 2 == 0 else -1), "radius_m": 30.0 + 10 * i},
                 {"kind": "straight", "duration_s": 5.0}]
    segs += [{"kind": "stop", "decel_mps2": 2.0}, {"kind": "wait", "duration_s": 4.0},
             {"kind": "accelerate", "speed_mps": 14.0, "accel_mps2": 2.0}, {"kind": "straight", "duration_s": 8.0},
             {"kind": "stop", "decel_mps2": 2.5}, {"kind": "wait", "duration_s": 5.0}]
    return build_trajectory(start, segs, rate_hz=RATE_HZ, t0_s=T0)


TRAJ = _route()


def _truth_t():
    return TRAJ.t_s + T0 if TRAJ.t_s[0] < 1e6 else TRAJ.t_s.copy()


def _noise():
    return ImuNoise(gyro_arw_radps_rthz=deg_to_rad(0.01), accel_vrw_mps2_rthz=2e-3,
                    gyro_bias_instability_radps=deg_to_rad(5.0) / 3600.0, gyro_bias_tau_s=1000.0,
                    accel_bias_instability_mps2=2e-4, accel_bias_tau_s=1000.0,
                    gyro_bias_sigma0_radps=deg_to_rad(0.5), accel_bias_sigma0_mps2=0.05)


def _imu(seed=11):
    rng = np.random.default_rng(seed)
    n = len(TRAJ.t_s)
    gyro = TRAJ.omega_ib_b + np.array([0.004, -0.003, 0.005]) + rng.normal(0.0, 0.001, (n, 3))
    acc = TRAJ.f_b + np.array([0.02, -0.03, 0.02]) + rng.normal(0.0, 0.02, (n, 3))
    return _truth_t(), gyro, acc


def _gnss(seed=12, jump_at_s=None, jump_m=50.0, jump_fixes=5):
    """4 Hz fixes off the IMU grid (5 cm / 5 cm/s noise); ``jump_at_s`` after the first: ``jump_m`` north on
    ``jump_fixes`` fixes (a multipath jump: gate rejections, then a re-acquisition reset, and back)."""
    rng = np.random.default_rng(seed)
    tt = _truth_t()
    t_meas = np.arange(tt[0] + 0.5 + 0.004, tt[-1] - 0.3, 0.25)
    lat = np.interp(t_meas, tt, TRAJ.lat_rad)
    lon = np.interp(t_meas, tt, TRAJ.lon_rad)
    alt = np.interp(t_meas, tt, TRAJ.alt_hae_m)
    vel = np.column_stack([np.interp(t_meas, tt, TRAJ.vel_n[:, i]) for i in range(3)])
    vel = vel + rng.normal(0, 0.05, vel.shape)
    north = rng.normal(0.0, 0.05, (len(t_meas), 3))
    if jump_at_s is not None:
        j = int(np.searchsorted(t_meas, tt[0] + jump_at_s))
        north[j:j + jump_fixes, 0] += jump_m
    geo = np.array([geodetic_from_curvilinear_offset(d[0], d[1], d[2], lat[i], lon[i], alt[i])
                    for i, d in enumerate(north)])
    return GnssColumns(t_meas, rad_to_deg(geo[:, 0]), rad_to_deg(geo[:, 1]), geo[:, 2], vel,
                       np.full((len(t_meas), 3), 0.05), np.full((len(t_meas), 3), 0.05),
                       quality=np.full(len(t_meas), 4.0))


def _options(**kw):
    base = dict(noise=_noise(), fix_sigma_floor_m=0.02, vel_sigma_floor_mps=0.02, static_window=50,
                static_acc_std_mps2=0.1, static_gyro_std_radps=0.01, static_gyro_mean_max_radps=0.05,
                nhc_sigma_mps=(0.1, 0.1), static_hold_s=0.3)
    base.update(kw)
    return InsOptions(**base)


def _outages():
    return [(_truth_t()[0] + 30.0, _truth_t()[0] + 38.0)]


def _run(imu, gnss, options, outages, chunk=None, engine="auto", rate_hz=None, stale=None, reanchor_m=None,
         n=None):
    """One InsRun over ``imu`` pushed in chunks of ``chunk`` (None: one push); (columns, result)."""
    t, gyro, acc = imu
    if n is not None:
        t, gyro, acc = t[:n], gyro[:n], acc[:n]
        stale = None if stale is None else stale[:n]
    r = InsRun(gnss, options, outages, rate_hz=rate_hz, engine=engine)
    if reanchor_m is not None:
        r.f.reanchor_m = reanchor_m  # re-anchor often on a short route
    size = len(t) if chunk is None else chunk
    parts = []
    for a in range(0, len(t), size):
        parts.append(r.push(t[a:a + size], gyro[a:a + size], acc[a:a + size],
                            None if stale is None else stale[a:a + size]))
    res = r.finish()
    cols = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return cols, res


def _assert_same_solution(a, b, res_a, res_b, exact=False):
    """Rows to 1e-9 m and 1e-12 relative (bit for bit with ``exact``), same flags, stats and final state."""
    ca, cb = a, b
    assert len(ca["t_s"]) == len(cb["t_s"]) > 0
    np.testing.assert_array_equal(ca["t_s"], cb["t_s"])
    np.testing.assert_array_equal(ca["update"], cb["update"])
    if exact:
        for key in ca:
            np.testing.assert_array_equal(ca[key], cb[key], err_msg=key)
    else:
        m_per_deg = 6.4e6 * math.pi / 180.0
        assert np.max(np.abs(ca["lat_deg"] - cb["lat_deg"])) * m_per_deg < 1e-9
        assert np.max(np.abs(ca["lon_deg"] - cb["lon_deg"])) * m_per_deg < 1e-9
        for key in KEYS_STATE:
            np.testing.assert_allclose(ca[key], cb[key], rtol=1e-12, atol=1e-12, err_msg=key)
    assert res_a.stats.as_dict() == res_b.stats.as_dict()
    fa, fb = res_a.filter, res_b.filter
    assert (fa.n_reanchors, fa.n_resets, fa.rejected) == (fb.n_reanchors, fb.n_resets, fb.rejected)
    assert fa._pending.keys() == fb._pending.keys()
    assert fa._t_last_accept == fb._t_last_accept
    np.testing.assert_allclose(fa.nominal(), fb.nominal(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fa._P, fb._P, rtol=1e-9, atol=1e-12 * np.max(np.abs(fb._P)))


@pytest.fixture(scope="module")
def imu():
    return _imu()


@pytest.fixture(scope="module")
def jump_gnss():
    return _gnss(jump_at_s=50.0)


@pytest.fixture(scope="module")
def host_run(imu, jump_gnss):
    return _run(imu, jump_gnss, _options(), _outages(), engine="host", reanchor_m=150.0)


# ---------------------------------------------------------------------------
# compiled aligned phase == host event loop
# ---------------------------------------------------------------------------
def test_compiled_path_equals_host_path_with_gate_rejections_resets_and_stops(imu, jump_gnss, host_run):
    cols, res = _run(imu, jump_gnss, _options(), _outages(), reanchor_m=150.0)
    hcols, hres = host_run
    st = res.stats
    # what the log exercises after the alignment (in the compiled code): the jump's gate rejections
    # and the two re-acquisition resets (onto the jump, then back), ZUPT/ZARU at the later stops,
    # NHC while moving, re-anchoring every 150 m
    t_align = st.heading_init_t_s
    assert t_align is not None and t_align < _truth_t()[0] + 15.0
    assert st.resets == 2 and st.gate_rejections >= 4
    assert st.nhc_updates > 300
    # the stops after the alignment (4 s at ~48 s, 5 s at the end) give ZUPT/ZARU in the compiled code
    _, early = _run(imu, jump_gnss, _options(), _outages(), n=int(40 * RATE_HZ))
    assert st.zupt_updates - early.stats.zupt_updates > 40 and st.zaru_updates - early.stats.zaru_updates > 40
    assert res.filter.n_reanchors >= 3
    assert st.fixes_in_outages == 32
    _assert_same_solution(cols, hcols, res, hres)


def test_compiled_path_without_reacquisition_counts_the_rejections_itself(imu, jump_gnss):
    opts = _options(reacquire_after=0)
    cols, res = _run(imu, jump_gnss, opts, _outages())
    hcols, hres = _run(imu, jump_gnss, opts, _outages(), engine="host")
    assert res.stats.resets == 0 and res.stats.gate_rejections >= 5
    _assert_same_solution(cols, hcols, res, hres)


@pytest.mark.parametrize("engine", ["auto", "host"])
def test_a_propagation_failure_names_the_sample_on_both_paths(imu, engine):
    t, gyro, acc = (x.copy() for x in imu)
    gyro[3000] = 1e200  # 30 s in (aligned): the covariance overflows (kernel status 3, nonfinite result)
    with pytest.raises(InsPipelineError, match="propagation failed at IMU sample t_s %.3f" % t[3000]):
        _run((t, gyro, acc), _gnss(), _options(), (), engine=engine)


def test_engine_is_checked():
    with pytest.raises(InsPipelineError, match="engine"):
        InsRun(_gnss(), _options(), engine="fast")


# ---------------------------------------------------------------------------
# streaming: chunked == whole
# ---------------------------------------------------------------------------
def _bad_rows(imu):
    """Stale repeats, a backwards time (on a chunk edge of 997) and a 0.3 s gap, as a raw log has them."""
    t, gyro, acc = (x.copy() for x in imu)
    stale = np.zeros(len(t), dtype=bool)
    idx = np.arange(1500, len(t) - 100, 53)
    gyro[idx] = gyro[idx - 1]
    acc[idx] = acc[idx - 1]
    stale[idx] = True
    t[997 * 3] = t[997 * 3 - 5]  # the first row of a 997-chunk goes back in time
    t[5003:] += 0.3
    gyro[2500, 1] = np.nan
    return (t, gyro, acc), stale


@pytest.mark.parametrize("chunk", [997, 4096])
def test_chunked_pushes_equal_one_push_on_a_generated_log(imu, jump_gnss, chunk):
    raw, stale = _bad_rows(imu)
    whole, res_w = _run(raw, jump_gnss, _options(), _outages(), rate_hz=RATE_HZ, stale=stale, reanchor_m=150.0)
    parts, res_c = _run(raw, jump_gnss, _options(), _outages(), chunk=chunk, rate_hz=RATE_HZ, stale=stale,
                        reanchor_m=150.0)
    st = res_w.stats
    assert st.stale_skipped == int(stale.sum()) and st.time_not_increasing == 1 and st.time_jumps == 1
    assert st.rejected_by_reason["nonfinite"] == 1 and st.resets >= 2
    _assert_same_solution(parts, whole, res_c, res_w, exact=True)


def test_one_sample_pushes_equal_one_push_through_init_and_alignment(imu, jump_gnss):
    # 15 s: the initialisation, the static alignment and the heading from the GNSS course
    n = 1500
    raw, stale = _bad_rows(imu)
    whole, res_w = _run(raw, jump_gnss, _options(), (), rate_hz=RATE_HZ, stale=stale, n=n)
    parts, res_1 = _run(raw, jump_gnss, _options(), (), chunk=1, rate_hz=RATE_HZ, stale=stale, n=n)
    assert res_w.stats.static_alignments > 20 and res_w.stats.heading_init_t_s is not None
    assert res_w.stats.nhc_updates > 10
    _assert_same_solution(parts, whole, res_1, res_w, exact=True)


def test_run_ins_is_one_push_and_takes_the_median_step_of_the_log(imu, jump_gnss):
    t, gyro, acc = imu
    res = run_ins(t, gyro, acc, jump_gnss, _options(), _outages())
    cols, res_r = _run(imu, jump_gnss, _options(), _outages())
    _assert_same_solution(res.columns, cols, res, res_r, exact=True)
    assert res.stats.median_step_s == pytest.approx(float(np.median(np.diff(t))), rel=0, abs=0)
    # the first push of a stream without rate_hz needs two samples
    r = InsRun(jump_gnss, _options())
    with pytest.raises(InsPipelineError, match="rate_hz"):
        r.push(t[:1], gyro[:1], acc[:1])


def test_pushes_before_the_first_fix_return_no_rows_and_the_state_does_not_grow(imu, jump_gnss):
    t, gyro, acc = imu
    r = InsRun(jump_gnss, _options(), _outages(), rate_hz=RATE_HZ)
    first = r.push(t[:20], gyro[:20], acc[:20])  # 0.2 s: before the first fix (0.5 s in)
    assert len(first["t_s"]) == 0 and set(first) >= {"lat_deg", "update", "sigma_north_m"}
    sizes = []
    tracemalloc.start()
    try:
        for a in range(20, len(t), 500):
            out = r.push(t[a:a + 500], gyro[a:a + 500], acc[a:a + 500])
            if a == 20:  # initialised at the first fix (0.504 s): rows from its sample on
                assert len(out["t_s"]) == 500 - (51 - 20) and out["t_s"][0] == t[51]
            else:
                assert len(out["t_s"]) == len(t[a:a + 500])
            del out
            sizes.append(tracemalloc.get_traced_memory()[0])
    finally:
        tracemalloc.stop()
    # the carried state stays the same size from the 4th push to the last (~20 pushes later)
    assert len(sizes) > 15
    assert max(sizes[3:]) - min(sizes[3:]) < 64 * 1024
    assert len(r._tail_t) == r._det.window - 1
    res = r.finish()
    assert res.columns is None and res.stats.imu_samples == len(t)
    with pytest.raises(InsPipelineError, match="finished"):
        r.push(t[:2], gyro[:2], acc[:2])


# ---------------------------------------------------------------------------
# the real drive
# ---------------------------------------------------------------------------
def _drive_inputs():
    """The car drive as ``hybridnav run scenarios/car-drive-15s.toml`` builds its ``run_ins`` call."""
    from hybridnav.runner import load_scenario_for_run
    from hybridnav.sensors.imu_log import mounting_angles_deg, read_imu_log
    from hybridnav.sensors.rtklib import read_pos

    data = shared_path("gnss_imu", "drive_0708")
    sc, _ = load_scenario_for_run(REPO_ROOT / "scenarios" / "car-drive-15s.toml", data_dir=data)
    imu = sc.imus[0]
    gnss = GnssColumns.from_pos(read_pos(sc.resolve_path(sc.gnss.file)))
    tag = None if imu.tag_file is None else sc.resolve_path(imu.tag_file)
    log = read_imu_log(sc.resolve_path(imu.file), tag, time_offset_s=imu.time_offset_s)
    log = log.mounted(*mounting_angles_deg(imu.mounting_deg, imu.misalignment_deg))
    t0 = float(log.t_s[0])
    o = sc.outage_schedule
    # the runner's windows: relative to the first IMU sample, each closed 1 ms after its end
    windows = [(t0 + (a - t0), t0 + (b + 1e-3 - t0)) for a, b in
               outage_schedule(float(gnss.t_s[0]), float(gnss.t_s[-1]), o.first_start_after_first_epoch_s,
                               o.period_s, o.length_s, o.end_margin_s) if a >= t0]
    lever = np.asarray(sc.gnss.antenna_lever_arm_b_m, dtype=float) - np.asarray(imu.lever_arm_b_m, dtype=float)
    return (log.t_s, log.gyro_radps, log.acc_mps2), log.stale, gnss, imu.filter.ins15.options(lever, 0.0), windows


@pytest.fixture(scope="module")
def drive():
    return _drive_inputs()


def test_drive_compiled_path_equals_host_path(drive):
    imu, stale, gnss, opts, windows = drive
    cols, res = _run(imu, gnss, opts, windows, stale=stale)
    hcols, hres = _run(imu, gnss, opts, windows, stale=stale, engine="host")
    st = res.stats
    # the data README's counts and the schedule: 1,138 stale rows, 11 outages of 15 s at 4 Hz
    assert st.stale_skipped == 1138 and len(windows) == 11 and st.fixes_in_outages == 671
    assert st.nhc_updates > 4000 and st.zupt_updates > 100 and st.gate_rejections + st.resets >= 1
    _assert_same_solution(cols, hcols, res, hres)


@pytest.mark.parametrize("chunk", [997, 4096])
def test_drive_chunked_pushes_equal_one_push(drive, chunk):
    imu, stale, gnss, opts, windows = drive
    whole, res_w = _run(imu, gnss, opts, windows, stale=stale, rate_hz=100.0)
    parts, res_c = _run(imu, gnss, opts, windows, stale=stale, rate_hz=100.0, chunk=chunk)
    _assert_same_solution(parts, whole, res_c, res_w, exact=True)


# ---------------------------------------------------------------------------
# GNSS sigmas: vectorised == the per-row table
# ---------------------------------------------------------------------------
def _position_sigmas_per_row(g, sigma_down_default_m):
    """The per-row reference: :func:`hybridnav.fusion.pipeline.fix_position_sigma_m` on a GnssFix per fix."""
    from hybridnav.fusion.pipeline import fix_position_sigma_m
    from hybridnav.sensors.records import GnssFix

    def num(x):
        return None if not math.isfinite(x) else float(x)

    out = np.full((len(g), 3), np.nan)
    for i in range(len(g)):
        s = g.sigma_ned_m[i]
        q = g.quality[i]
        fix = GnssFix(sigma_north_m=num(s[0]), sigma_east_m=num(s[1]), sigma_down_m=num(s[2]), hdop=num(g.hdop[i]))
        r = fix_position_sigma_m(fix, None if math.isnan(q) else int(q), sigma_down_default_m)
        if r is not None:
            out[i] = r
    return out


def test_position_sigmas_vectorised_equal_the_per_row_table():
    rng = np.random.default_rng(3)
    m = 400
    sig = rng.choice([np.nan, -0.1, 0.0, 0.01, 0.3, 2.0], size=(m, 3))
    quality = rng.choice([np.nan, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0], size=m)
    hdop = rng.choice([np.nan, -1.0, 0.0, 0.8, 1.7], size=m)
    g = GnssColumns(np.arange(m, dtype=float), np.full(m, 47.0), np.full(m, 8.0), np.full(m, 400.0),
                    sigma_ned_m=sig, quality=quality, hdop=hdop)
    ref = _position_sigmas_per_row(g, 3.0)
    got = g.position_sigmas(3.0)
    # every branch of the table occurs: receiver, quality table, HDOP, unusable
    assert np.isnan(ref[:, 0]).sum() > 20 and np.isfinite(ref[:, 0]).sum() > 100
    assert np.any(np.isclose(ref[:, 0], 0.7)) and np.any(np.isclose(ref[:, 0], 1.7 * 4.0))
    np.testing.assert_array_equal(got, ref)


# ---------------------------------------------------------------------------
# smoother history: the bound, in memory and on disk
# ---------------------------------------------------------------------------
def test_smoother_history_bound_and_disk_backed_mode_give_the_same_smoothed_solution(imu, jump_gnss, tmp_path):
    from hybridnav.core import ins15 as ik

    t, gyro, acc = (x[:6000] for x in imu)  # 60 s: a stop, the outage, the jump
    opts = _options(smooth=True)
    mem = run_ins(t, gyro, acc, jump_gnss, opts, _outages())
    disk = run_ins(t, gyro, acc, jump_gnss, opts, _outages(), smoother_dir=tmp_path)
    limited = run_ins(t, gyro, acc, jump_gnss, opts, _outages(), smoother_memory_limit_bytes=1_000_000)
    assert mem.filter._hist.path is None
    assert disk.filter._hist.path == str(tmp_path / opts.name)
    assert (tmp_path / (opts.name + ".Pf.npy")).is_file()
    assert limited.filter._hist.path is not None and limited.filter._hist.path != disk.filter._hist.path
    for res in (disk, limited):
        for key in mem.smoothed:
            np.testing.assert_array_equal(res.smoothed[key], mem.smoothed[key], err_msg=key)
        np.testing.assert_array_equal(res.columns["lat_deg"], mem.columns["lat_deg"])
    # the bound: used fixes + grid samples + 3, sized before the run; every epoch fits in it
    r = InsRun(jump_gnss, opts, _outages(), rate_hz=RATE_HZ, n_samples=len(t))
    n_fixes = int(np.sum(~np.any([(jump_gnss.t_s >= a) & (jump_gnss.t_s < b) for a, b in _outages()], axis=0)))
    assert r.smoother_epochs_bound == n_fixes + (len(t) - 1) // 10 + 3
    n = ik.N_STATE_BASE
    assert r.smoother_bytes_needed == r.smoother_epochs_bound * 8 * (1 + ik.NOM_SIZE + 3 * n * n + n)
    epochs = mem.stats.smoother_epochs
    assert 0.5 * r.smoother_epochs_bound < epochs <= r.smoother_epochs_bound
    assert disk.filter._hist.capacity == r.smoother_epochs_bound
    with pytest.raises(InsPipelineError, match="n_samples"):
        InsRun(jump_gnss, opts, smoother_dir=tmp_path)


def test_smoothed_run_is_chunk_invariant(imu, jump_gnss):
    whole, res_w = _run(imu, jump_gnss, _options(smooth=True), _outages(), rate_hz=RATE_HZ)
    parts, res_c = _run(imu, jump_gnss, _options(smooth=True), _outages(), rate_hz=RATE_HZ, chunk=997)
    _assert_same_solution(parts, whole, res_c, res_w, exact=True)
    for key in res_w.smoothed:
        np.testing.assert_array_equal(res_c.smoothed[key], res_w.smoothed[key], err_msg=key)
