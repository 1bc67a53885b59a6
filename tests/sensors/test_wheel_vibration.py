"""The wheel-vibration speedometer (sensors/wheel_vibration.py): a synthetic drive with a known
wheel-order signal, the real drive against its RTK GNSS speed, streaming, and bad settings."""

import numpy as np
import pytest

from conftest import REPO_ROOT, shared_path
from hybridnav.core.stream import IM_ACC, IM_GYRO, IM_SIZE, IM_STALE, IM_T
from hybridnav.core import _jit
from hybridnav.sensors import wheel_vibration
from hybridnav.sensors.wheel_vibration import WheelVibrationError, WheelVibrationEstimator

CIRCUMFERENCE_M = 1.9
ENGINE_HZ = 24.0
RATE_HZ = 100.0
#: (start [s], speed at start [m/s], acceleration [m/s^2], wheel line present): a standstill with
#: the engine running, a move-off, a cruise, a stretch without the line (accelerating), a cruise,
#: a braking, a slow cruise
PROFILE = [(0.0, 0.0, 0.0, False), (20.0, 0.0, 1.0, True), (32.0, 12.0, 0.0, True), (60.0, 12.0, 0.15, False),
           (80.0, 15.0, 0.0, True), (105.0, 15.0, -0.8, True), (117.5, 5.0, 0.0, True), (150.0, 5.0, 0.0, True)]
#: the line's amplitude of each channel and harmonic 1-3, in units of the road noise times the SNR
AMPLITUDES = {IM_ACC: (0.6, 0.5, 0.5), IM_ACC + 1: (1.0, 0.7, 0.4), IM_ACC + 2: (0.4, 0.4, 0.6),
              IM_GYRO: (1.0, 0.6, 0.3), IM_GYRO + 1: (0.3, 0.3, 0.4), IM_GYRO + 2: (0.8, 0.8, 0.2)}


def synthetic_drive(seed, snr=0.4):
    """IMU rows (vehicle axes, 100 Hz with +-1 ms jitter), the true speed and where the line is: white
    road noise growing with the speed, the wheel's harmonics 1-3 riding on it where the line is
    present (phase the integral of v / C), an engine line at a constant 24 Hz throughout."""
    rng = np.random.default_rng(seed)
    n = int(PROFILE[-1][0] * RATE_HZ)
    t = np.arange(n) / RATE_HZ + rng.uniform(-1e-3, 1e-3, n)
    speed = np.zeros(n)
    line = np.zeros(n, dtype=bool)
    for (a, v0, acc, on), (b, _, _, _) in zip(PROFILE[:-1], PROFILE[1:]):
        m = (t >= a) & (t < b)
        speed[m] = v0 + acc * (t[m] - a)
        line[m] = on
    phase_rad = 2 * np.pi * np.cumsum(speed / CIRCUMFERENCE_M) / RATE_HZ
    road = 0.01 + 0.02 * speed
    rows = np.full((n, IM_SIZE), np.nan)
    rows[:, IM_T] = t
    rows[:, IM_STALE] = 0.0
    for col, amps in AMPLITUDES.items():
        x = rng.normal(0.0, 1.0, n) * road
        for h, a in enumerate(amps, start=1):
            x += line * snr * a * road * np.sin(h * phase_rad + rng.uniform(0, 2 * np.pi))
        x += 0.05 * np.sin(2 * np.pi * ENGINE_HZ * t + rng.uniform(0, 2 * np.pi))
        rows[:, col] = x if col < IM_GYRO else 0.1 * x
    rows[:, IM_ACC + 2] -= 9.81
    return rows, speed, line


def _trace(rows, circumference_m, blocks=None, **kw):
    est = WheelVibrationEstimator(circumference_m, RATE_HZ, keep_trace=True, **kw)
    given = []
    for a, b in blocks or [(0, len(rows))]:
        given.append(est.push(rows[a:b]))
    return est, est.trace(), given


def _stretch(tr, rows, line):
    """Per window: the line present over the whole window, absent over the whole window."""
    half = 2.0
    lo = np.interp(tr.t_centre_s - half, rows[:, IM_T], line.astype(float))
    hi = np.interp(tr.t_centre_s + half, rows[:, IM_T], line.astype(float))
    mid = np.interp(tr.t_centre_s, rows[:, IM_T], line.astype(float))
    return (lo == 1) & (hi == 1) & (mid == 1), (lo == 0) & (hi == 0) & (mid == 0)


def test_synthetic_drive_speed_within_its_sigma_and_none_without_a_line():
    z, n_line, n_given_line, n_given_none, n_none = [], 0, 0, 0, 0
    for seed in range(1, 11):
        rows, speed, line = synthetic_drive(seed)
        _est, tr, _ = _trace(rows, CIRCUMFERENCE_M)
        truth = np.interp(tr.t_centre_s, rows[:, IM_T], speed)
        with_line, without = _stretch(tr, rows, line)
        z += list(((tr.speed_mps - truth) / tr.sigma_mps)[tr.given])
        n_line += with_line.sum()
        n_given_line += (tr.given & with_line).sum()
        n_none += without.sum()
        n_given_none += (tr.given & without).sum()
        # a standstill (the engine's line alone) never gives a speed
        assert not tr.given[tr.t_centre_s < 20.0].any()
    z = np.abs(np.array(z))
    # measured over the 10 seeds: within 1 / 2 / 3 sigma 68 / 96 / 98 % of 1560 estimates, a speed in
    # 74 % of the windows wholly inside the line, 10 of 1010 windows wholly outside it (one seed's
    # track on a noise peak for 5 s)
    assert len(z) > 1000
    assert np.mean(z < 2.0) >= 0.93
    assert np.mean(z < 3.0) >= 0.96
    assert n_given_line / n_line >= 0.6
    assert n_given_none / n_none <= 0.02


def test_synthetic_drive_in_blocks_gives_the_same_estimates_as_one_block():
    rows, _speed, _line = synthetic_drive(3)
    _e1, whole, given1 = _trace(rows, CIRCUMFERENCE_M)
    cuts = [0, 1, 7, 400, 401, 2999, 3000, 3001, 9000, len(rows)]
    _e2, pieces, given2 = _trace(rows, CIRCUMFERENCE_M, blocks=list(zip(cuts[:-1], cuts[1:])))
    for name in ("t_available_s", "t_centre_s", "quality", "given"):
        np.testing.assert_array_equal(getattr(whole, name), getattr(pieces, name))
    np.testing.assert_array_equal(whole.speed_mps[whole.given], pieces.speed_mps[pieces.given])
    assert sum(len(g) for g in given2) == len(given1[0]) == whole.given.sum()
    np.testing.assert_array_equal(np.concatenate([g.speed_mps for g in given2]), given1[0].speed_mps)


@pytest.mark.skipif(not _jit.ENABLED, reason="numba off (HYBRIDNAV_NO_JIT): the kernel's loops would run "
                    "interpreted, about 65 ms a window")
def test_compiled_kernel_and_interpreted_numpy_steps_give_the_same_estimates(monkeypatch):
    """The kernel a numba process runs and the numpy steps an interpreted one runs
    (wheel_vibration._windows_steps): the same windows given, moving and with a line, the same
    speeds to the bit (the same sums in the same order), on a synthetic drive with a gap."""
    rows, _speed, _line = synthetic_drive(4)
    rows = rows[(rows[:, IM_T] < 70.0) | (rows[:, IM_T] > 71.0)]
    _e1, compiled, _ = _trace(rows, CIRCUMFERENCE_M)
    monkeypatch.setattr(wheel_vibration, "_windows_steps", wheel_vibration._windows_interpreted)
    monkeypatch.setattr(wheel_vibration, "_weighted_windows", wheel_vibration._weighted_windows_numpy)
    _e2, interpreted, _ = _trace(rows, CIRCUMFERENCE_M)
    assert compiled.given.sum() > 50 and len(compiled.given) == len(interpreted.given)
    for name in ("t_available_s", "t_centre_s", "speed_mps", "sigma_mps", "quality", "moving", "given"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(interpreted, name))


@pytest.mark.parametrize("window_n", [16, 255, 400, 1000])
def test_the_compiled_windows_are_numpys_to_the_bit(window_n):
    """The demeaned, Hann-weighted windows of step 2: the kernel (the mean summed in the samples'
    order) against numpy's mean over the rows, on channels of very different sizes and offsets."""
    rng = np.random.default_rng(window_n)
    buffer = rng.normal(size=(3 * window_n, 6)) * [1e-3, 0.5, 9.81, 2.0, 1e2, 7.0] + [0.1, -3.0, 9.8, 0.0, 50.0, -1.0]
    first = np.sort(rng.integers(0, 2 * window_n, size=11))
    hann = np.hanning(window_n)
    compiled = np.empty((len(first), 6, window_n))
    numpy_made = np.empty_like(compiled)
    wheel_vibration._weighted_windows_kernel(buffer, first, hann, compiled)
    wheel_vibration._weighted_windows_numpy(buffer, first, hann, numpy_made)
    np.testing.assert_array_equal(compiled, numpy_made)
    expected = (buffer[first[3]:first[3] + window_n, 4] - buffer[first[3]:first[3] + window_n, 4].mean()) * hann
    np.testing.assert_allclose(compiled[3, 4], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 40, 41, 64, 65, 1229, 1230])
def test_the_kernels_median_is_numpys(n):
    """wheel_vibration._median (by rank up to 64 values, a quickselect above) against np.median,
    with ties at the middle and without."""
    rng = np.random.default_rng(n)
    for values in (rng.normal(size=n), np.round(rng.normal(size=n), 1), np.full(n, 2.5)):
        scratch = values.copy()
        assert wheel_vibration._median(scratch, n) == np.median(values)
        assert np.array_equal(np.sort(scratch), np.sort(values))  # reordered, not changed


def test_estimates_describe_the_window_centre_and_arrive_at_its_end():
    rows, _speed, _line = synthetic_drive(1)
    est, tr, _ = _trace(rows, CIRCUMFERENCE_M)
    assert est.delay_s == pytest.approx(0.5 * (4.0 * RATE_HZ - 1) / RATE_HZ)
    lag = tr.t_available_s - tr.t_centre_s
    # the row that completes the window: at or after its last uniform sample, within one row step
    assert np.all(lag >= est.delay_s - 1e-9) and np.all(lag <= est.delay_s + 0.012)
    assert np.all(np.isin(tr.t_available_s, rows[:, IM_T]))
    np.testing.assert_allclose(np.diff(tr.t_centre_s), 0.5, atol=1e-9)


def test_a_gap_in_the_rows_starts_the_windows_again():
    rows, _speed, _line = synthetic_drive(1)
    cut = rows[(rows[:, IM_T] < 50.0) | (rows[:, IM_T] > 53.0)]
    est, tr, _ = _trace(cut, CIRCUMFERENCE_M)
    assert est.n_restarts == 1
    # no window spans the gap
    half = est.delay_s - 1e-6
    assert not np.any((tr.t_centre_s - half < 53.0) & (tr.t_centre_s + half > 50.0))
    assert tr.t_centre_s[tr.t_centre_s > 50.0][0] - half == pytest.approx(cut[cut[:, IM_T] > 53.0][0, IM_T], abs=1e-5)


def _drive_rows():
    from hybridnav.runner import load_scenario_for_run
    from hybridnav.runner.sources import imu_source
    data = shared_path("gnss_imu", "drive_0708")
    scenario, _ = load_scenario_for_run(REPO_ROOT / "scenarios" / "car-drive-15s.toml", data_dir=data)
    source = imu_source(scenario, 0, scenario.imus[0], None)
    return np.concatenate(list(source.blocks())), data


def test_real_drive_speed_against_the_rtk_gnss_speed():
    from hybridnav.sensors.rtklib import read_pos
    rows, data = _drive_rows()
    pos = read_pos(data / "gnss_1934_sf.pos")
    gnss_speed_mps = np.hypot(pos["vel_north_mps"], pos["vel_east_mps"])
    # the circumference fitted by the order analysis (0.5312 Hz per m/s, benchmarks/drive_wheel_vibration.py):
    # the scale is not what is tested
    est, tr, _ = _trace(rows, 1.0 / 0.5312)
    truth = np.interp(tr.t_centre_s, pos["t_s"], gnss_speed_mps)
    err = np.abs(tr.speed_mps - truth)[tr.given]
    z = err / tr.sigma_mps[tr.given]
    # measured: 127 estimates of 1090 windows (14.1 % of those above 3 m/s), |error| median 0.056,
    # p68 0.094, p90 0.24 m/s; 8 (6.3 %) beyond 3 sigma (tracks for a second or two on another line
    # that scales with the speed: 5/3 of it, 0.9, 1.14, 1.3 of it: engine orders in a gear); none
    # below 2 m/s
    assert est.n_windows == len(tr.given) > 1000
    assert 0.10 <= tr.given[truth > 3.0].mean() <= 0.25
    assert not tr.given[truth < 2.0].any()
    assert np.median(err) < 0.07
    assert np.percentile(err, 68) < 0.13
    assert np.percentile(err, 90) < 0.5
    assert np.mean(z > 3.0) < 0.1


@pytest.mark.parametrize("kw, match", [
    (dict(wheel_circumference_m=0.0), "wheel_circumference_m = 0.0: expected a number > 0"),
    (dict(window_s=0.1), "expected at least 16 samples per window"),
    (dict(min_quality=1.5), "min_quality = 1.5: expected a probability"),
    (dict(min_speed_mps=5.0, max_speed_mps=4.0), r"min_speed_mps = 5.0: expected 0 < min_speed_mps < max_speed_mps"),
    (dict(weights=np.ones((3, 5))), r"weights: expected a \(6, harmonics\) array"),
    (dict(weights=[[1.0, 2.0], [1.0]] + [[1.0]] * 4), "got rows of different lengths or not numbers"),
    (dict(weights=np.full((6, 5), np.nan)), "array of finite weights"),
    (dict(nfft=256), r"nfft = 256: expected a whole number of points >= the window's 400 samples \(4 s at 100 Hz\)"),
    (dict(band_hz=(0.5, 60.0)), r"band_hz = \(0.5, 60.0\): expected \(low, high\) with 0 <= low < high <= 50 Hz"),
    (dict(level_band_hz=(40.0, 20.0)), r"level_band_hz = \(40.0, 20.0\): expected"),
    (dict(trend_block_hz=50.0), "trend_block_hz = 50.0: expected at most the width of band_hz"),
    (dict(switch_probability=0.0), r"switch_probability = 0.0: expected a probability in \(0, 1\)"),
    (dict(whitening_quantile=1.0), r"whitening_quantile = 1.0: expected a quantile in \(0, 1\)"),
    (dict(whitening_warmup=2.5), "whitening_warmup = 2.5: expected a whole number of windows >= 1"),
    (dict(temperature=float("nan")), "temperature = nan: expected a number > 0"),
    (dict(null_score=float("inf")), "null_score = inf: expected a finite number"),
    (dict(sigma_floor_mps=-0.1), "sigma_floor_mps = -0.1: expected a number >= 0"),
    (dict(max_gap_s=0.0), "max_gap_s = 0.0: expected a number > 0"),
])
def test_bad_settings_name_themselves(kw, match):
    args = dict(wheel_circumference_m=1.9, rate_hz=RATE_HZ)
    args.update(kw)
    with pytest.raises(WheelVibrationError, match=match) as info:
        WheelVibrationEstimator(**args)
    assert info.value.parameter in args
