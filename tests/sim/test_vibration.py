"""The vehicle's vibration in the simulator (:mod:`hybridnav.sim.vibration`, ``[imu.vibration]``).

References: the model's own definition (each sample's spread at a speed, linear between idle and
``full_speed_mps``; the shaking's sum bounded where white noise of the same spread random-walks), the
simulator without vibration (bit for bit, and the difference a vibration makes to the raw samples is the
vibration through the IMU's own scale factors), the scenario's error contract, and the stationary detector
of a whole run: a robot rolling at 1 m/s with the car's vibration gets no ZUPT while it moves.
"""

import sys

import numpy as np
import pytest

from conftest import REPO_ROOT
from hybridnav.runner import load_scenario_for_run, run_scenario
from hybridnav.scenario import ScenarioError, scenario_from_dict
from hybridnav.sim.imu_errors import get_model
from hybridnav.sim.simulate import simulate
from hybridnav.sim.vibration import PROFILES, VibrationError, VibrationModel, shaking, simulate_vibration

sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
from slow_alignment import ROBOT  # noqa: E402  (the benchmark's slow robot: one scenario text)

MODEL = VibrationModel(accel_idle_mps2=(0.1, 0.05, 0.2), accel_moving_mps2=(0.5, 0.45, 0.6),
                       gyro_idle_radps=(0.01, 0.04, 0.002), gyro_moving_radps=(0.03, 0.1, 0.01), full_speed_mps=4.0)
N = 40000


@pytest.mark.parametrize("speed_mps, fraction", [(0.0, 0.0), (1.0, 0.25), (2.0, 0.5), (4.0, 1.0), (9.0, 1.0)])
def test_each_sample_has_the_spread_of_its_speed(speed_mps, fraction):
    acc, gyro = simulate_vibration(np.full(N, speed_mps), MODEL, np.random.default_rng(5))
    acc_expected = MODEL.accel_idle_mps2 + fraction * (MODEL.accel_moving_mps2 - MODEL.accel_idle_mps2)
    gyro_expected = MODEL.gyro_idle_radps + fraction * (MODEL.gyro_moving_radps - MODEL.gyro_idle_radps)
    assert acc.std(axis=0) == pytest.approx(acc_expected, rel=0.03)
    assert gyro.std(axis=0) == pytest.approx(gyro_expected, rel=0.03)
    assert np.abs(acc.mean(axis=0)).max() < 1e-3  # zero mean: far below the spread / sqrt(N)


def test_the_shaking_sums_to_no_drift_where_white_noise_walks():
    """Its running sum telescopes to its ends: at most a few spreads, over 40,000 samples; white noise of
    the same spread wanders to about sqrt(N) = 200 spreads."""
    std = np.full((N, 3), 0.5)
    x = shaking(std, np.random.default_rng(9))
    assert x.std(axis=0) == pytest.approx([0.5] * 3, rel=0.03)
    assert np.abs(np.cumsum(x, axis=0)).max() < 6 * 0.5
    white = np.random.default_rng(9).normal(0.0, 0.5, (N, 3))
    assert np.abs(np.cumsum(white, axis=0)).max() > 50 * 0.5


def test_a_speed_change_keeps_the_spread_of_each_side():
    speed = np.concatenate([np.zeros(N // 2), np.full(N // 2, 8.0)])
    acc, _ = simulate_vibration(speed, MODEL, np.random.default_rng(2))
    assert acc[:N // 2].std(axis=0) == pytest.approx(MODEL.accel_idle_mps2, rel=0.03)
    assert acc[N // 2:].std(axis=0) == pytest.approx(MODEL.accel_moving_mps2, rel=0.03)


def test_no_vibration_is_zeros_and_draws_nothing():
    rng = np.random.default_rng(4)
    acc, gyro = simulate_vibration(np.ones(10), PROFILES["none"], rng)
    assert not acc.any() and not gyro.any()
    assert rng.random() == np.random.default_rng(4).random()


@pytest.mark.parametrize("values, key", [
    ({"accel_idle_mps2": (0.1, -0.1, 0.0)}, "accel_idle_mps2"),
    ({"gyro_moving_radps": (0.1, float("nan"), 0.0)}, "gyro_moving_radps"),
    ({"accel_moving_mps2": (0.1, 0.2)}, "accel_moving_mps2"),
    ({"full_speed_mps": 0.0}, "full_speed_mps"),
    ({"full_speed_mps": float("inf")}, "full_speed_mps"),
    ({"full_speed_mps": True}, "full_speed_mps"),
])
def test_bad_figures_are_refused_naming_the_field(values, key):
    with pytest.raises(VibrationError, match=key):
        VibrationModel(**values)


START = {"lat_deg": 45.0, "lon_deg": 7.6, "alt_hae_m": 250.0, "heading_deg": 30.0}
SEGMENTS = [{"kind": "wait", "duration_s": 60.0}, {"kind": "accelerate", "speed_mps": 8.0, "accel_mps2": 2.0},
            {"kind": "straight", "duration_s": 60.0}]


@pytest.mark.parametrize("preset", ["consumer", "mti"])  # a Mahony AHRS and a device AHRS (its own stream)
def test_the_simulated_imu_carries_the_vibration_through_its_own_errors(preset):
    plain = simulate(START, SEGMENTS, {"imu": (preset, 100.0)}, seed=11)
    none = simulate(START, SEGMENTS, {"imu": (preset, 100.0)}, seed=11, vibrations={"imu": PROFILES["none"]})
    car = simulate(START, SEGMENTS, {"imu": (preset, 100.0)}, seed=11, vibrations={"imu": PROFILES["car_roof"]})
    columns = ("acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyro_x_radps", "gyro_y_radps", "gyro_z_radps",
               "roll_rad", "yaw_rad", "speed_mps")
    for col in columns:
        assert np.array_equal(plain.imu["imu"][col], none.imu["imu"][col]), col
    assert plain.nmea == car.nmea  # the receiver's draws are its own
    assert np.array_equal(plain.imu["imu"]["speed_mps"], car.imu["imu"]["speed_mps"])
    t = car.imu["imu"]["t_s"] - car.imu["imu"]["t_s"][0]
    speed = car.truth.speed_mps[::int(round(car.truth.rate_hz / 100.0))][:len(t)]
    idle = (t > 1.0) & (t < 59.0)
    moving = (speed >= 8.0 - 1e-9) & (t > 66.0)
    profile = PROFILES["car_roof"]
    errors = get_model(preset)
    for which, d_of, figures in (
            ("acc", lambda c, a: c.imu["imu"]["acc_%s_mps2" % a], (profile.accel_idle_mps2, profile.accel_moving_mps2)),
            ("gyro", lambda c, a: c.imu["imu"]["gyro_%s_radps" % a], (profile.gyro_idle_radps, profile.gyro_moving_radps))):
        for sel, figure in zip((idle, moving), figures):
            # the same draws but for the vibration: the difference is it, through (I + S + M): each axis's
            # spread within 5 % (3 sigma of a 1 % scale factor, and the sample spread) plus 3 sigma of the
            # cross-axis terms times the other axes' spread
            d = np.column_stack([d_of(car, a) - d_of(plain, a) for a in "xyz"])[sel]
            for i in range(3):
                others = np.hypot(*np.delete(figure, i))
                assert abs(d[:, i].std() - figure[i]) <= 0.05 * figure[i] + 3 * errors.misalignment_rad * others, (
                    which, i)
            if which == "acc":
                assert np.abs(np.sum(d, axis=0) * 0.01).max() < 0.02  # bounded: a few mm/s of velocity


def _imu_document(**vibration):
    return {
        "run": {"name": "vib", "t0_utc": "2024-06-15T10:00:00Z"},
        "trajectory": {"start": START, "segments": SEGMENTS},
        "imu": [{"name": "imu", "preset": "consumer", "rate_hz": 100.0, "vibration": vibration}],
        "gnss": {"source": "sim"},
    }


def test_the_scenario_takes_a_profile_and_overrides_its_figures():
    imu = scenario_from_dict(_imu_document(profile="car_roof", gyro_idle_degps=[0.0, 1.0, 0.0],
                                           full_speed_mps=8.0)).imus[0]
    model = imu.vibration.model()
    assert np.array_equal(model.accel_moving_mps2, PROFILES["car_roof"].accel_moving_mps2)
    assert model.gyro_idle_radps == pytest.approx([0.0, np.radians(1.0), 0.0])
    assert model.full_speed_mps == 8.0
    assert scenario_from_dict(_imu_document()).imus[0].vibration.model().is_none


@pytest.mark.parametrize("vibration, where", [
    ({"profile": "bus"}, r"imu\[0\]\.vibration\.profile: expected 'none', 'car_roof' or 'car_roof_wheels'"),
    ({"gyro_moving_degps": [1.0, -2.0, 0.0]}, r"imu\[0\]\.vibration: gyro_moving_degps: expected three finite"),
    ({"accel_idle_mps2": [0.1, float("nan"), 0.0]}, r"imu\[0\]\.vibration: accel_idle_mps2: expected three finite"),
    ({"full_speed_mps": -1.0}, r"imu\[0\]\.vibration\.full_speed_mps"),
    ({"accel_moving": [1.0, 1.0, 1.0]}, r"unknown key 'accel_moving' \(did you mean 'accel_moving_mps2'\?\)"),
])
def test_a_bad_vibration_key_names_the_field(vibration, where):
    with pytest.raises(ScenarioError, match=where):
        scenario_from_dict(_imu_document(**vibration))


def test_an_imu_log_takes_no_simulated_vibration(tmp_path):
    doc = {"run": {"name": "log"}, "imu": [{"name": "imu", "file": "imu.csv", "vibration": {"profile": "car_roof"}}],
           "gnss": {"source": "file", "file": "gnss.nmea"}}
    with pytest.raises(ScenarioError, match=r"imu\[0\]: vibration: the shaking of a simulated IMU \(preset\)"):
        scenario_from_dict(doc)


def _robot_zupts(tmp_path, profile):
    path = tmp_path / ("robot_%s.toml" % profile)
    path.write_text(ROBOT.format(preset="consumer", speed=1.0, seed=100, heading=0.0, wait=20.0, noise=2.0, hdop=0.5,
                                 period=90.0, length=30.0))
    overrides = ["imu.filter.ins15.zupt=true", "imu.filter.ins15.zaru=true", 'imu.vibration.profile="%s"' % profile]
    scenario, body = load_scenario_for_run(path, overrides=overrides)
    result = run_scenario(scenario, tmp_path / profile, scenario_text=body, overrides=overrides)
    return result.stats["ins15"]["imu"]


def test_with_the_cars_vibration_a_robot_rolling_at_1_mps_gets_no_zupt_while_it_moves(tmp_path):
    """The benchmark's slow robot with ZUPT on, 30 s outages every 90 s: without vibration the detector
    takes the constant-speed rolling for rest (the smooth simulated IMU) and its ZUPTs hold the filter's
    speed at zero after an outage; with the car's vibration (1 m/s: a fifth of the way from idle to moving)
    it gets the 20 s wait's ZUPTs (10 a second after the 0.5 s hold, 195) and the final stop's alone."""
    stats = _robot_zupts(tmp_path, "car_roof")
    assert stats["static_alignments"] >= 190  # the idle's vibration is still rest to the detector
    assert stats["zupt_updates"] <= 230
    smooth = _robot_zupts(tmp_path, "none")
    assert smooth["zupt_updates"] > 1000


# --- the wheel lines (the vibration speedometer's signal) ---------------------------------------------------

RATE_HZ = 100.0
LINE_CN0 = np.full((6, 3), -60.0)
LINE_CN0[1, 0] = 10.0  # specific force y, harmonic 1
LINE_CN0[5, 2] = 3.0  # rate z, harmonic 3


def _line_model(**extra):
    return VibrationModel(accel_idle_mps2=(0.05, 0.05, 0.05), accel_moving_mps2=(0.4, 0.5, 0.3),
                          gyro_idle_radps=(0.01, 0.01, 0.01), gyro_moving_radps=(0.02, 0.05, 0.03), full_speed_mps=5.0,
                          wheel_circumference_m=1.9, wheel_line_cn0_dbhz=LINE_CN0, **extra)


def _demodulated_amplitude(x, f_hz):
    """Twice the mean of ``x exp(-2 pi i f t)``: a steady cosine's amplitude (the noise's part falls as
    1 / sqrt(N))."""
    t = np.arange(len(x)) / RATE_HZ
    return 2.0 * abs(np.mean(x * np.exp(-2j * np.pi * f_hz * t)))


def test_a_wheel_line_has_its_c_n0_against_the_shakings_density_at_its_frequency():
    """At a steady 10 m/s on a 1.9 m tyre the lines sit at h x 5.263 Hz, each with the power
    ``N0 10^(C/N0 / 10)``, ``N0 = 2 s^2 (1 - cos(2 pi f / rate)) / rate`` the shaking's one-sided density
    (the module's definition): the amplitude ``sqrt(2 N0 10^(C/N0 / 10))``, within 3 % over 400 s."""
    n = 40000
    acc, gyro = simulate_vibration(np.full(n, 10.0), _line_model(), np.random.default_rng(3), RATE_HZ)
    for x, s, h, cn0 in ((acc[:, 1], 0.5, 1, 10.0), (gyro[:, 2], 0.03, 3, 3.0)):
        f_hz = h * 10.0 / 1.9
        n0 = 2.0 * s * s * (1.0 - np.cos(2.0 * np.pi * f_hz / RATE_HZ)) / RATE_HZ
        expected = np.sqrt(2.0 * n0 * 10.0 ** (cn0 / 10.0))
        assert _demodulated_amplitude(x, f_hz) == pytest.approx(expected, rel=0.03)
        # the line is at h v / C: half a hertz off it holds only the shaking's share (tens of times less)
        assert _demodulated_amplitude(x, f_hz + 0.5) < 0.1 * expected
    # a line of -60 dB-Hz is nothing beside the shaking's own samples
    assert _demodulated_amplitude(acc[:, 0], 10.0 / 1.9) < 0.01 * 0.4


def test_the_wheel_lines_draw_apart_from_the_shaking():
    """car_roof with the lines is car_roof plus them: with the same generator the difference is the lines
    alone (steady ones here: no level or frequency wander), all their power at the wheel's harmonics (the
    shaking's draws are unchanged)."""
    n = 2 ** 15
    speed = np.full(n, 12.0)
    roof = PROFILES["car_roof"]
    with_lines = VibrationModel(**{k: getattr(roof, k) for k in VibrationModel.VECTORS + ("full_speed_mps",)},
                                wheel_circumference_m=1.8825)
    plain_acc, plain_gyro = simulate_vibration(speed, roof, np.random.default_rng(8), RATE_HZ)
    acc, gyro = simulate_vibration(speed, with_lines, np.random.default_rng(8), RATE_HZ)
    d = np.column_stack([acc - plain_acc, gyro - plain_gyro])
    assert np.abs(d).max() > 0.0
    power = np.abs(np.fft.rfft(d * np.hanning(n)[:, None], axis=0)) ** 2
    f = np.fft.rfftfreq(n, 1.0 / RATE_HZ)
    near = np.zeros(len(f), dtype=bool)
    for h in range(1, 6):
        near |= np.abs(f - h * 12.0 / 1.8825) < 0.05  # the Hann window's main lobe: 2 bins of 0.003 Hz
    assert power[~near].sum() < 1e-6 * power[near].sum()


def test_the_lines_level_and_frequency_wander_as_their_gauss_markov_figures():
    """The common level (dB) and the frequency ratio: their spread, and their correlation at one time
    constant 1 / e, over 20,000 s (the estimators' own scatter: about 3 % and 0.05)."""
    from hybridnav.sim.vibration import _gauss_markov
    n = 2_000_000
    x = _gauss_markov(n, RATE_HZ, 6.0, 10.0, np.random.default_rng(1))
    assert x.std() == pytest.approx(6.0, rel=0.05)
    lag = int(10.0 * RATE_HZ)
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(np.exp(-1.0), abs=0.05)


@pytest.mark.parametrize("values, key", [
    ({"wheel_line_cn0_dbhz": LINE_CN0}, "wheel_line_cn0_dbhz: the wheel lines need wheel_circumference_m"),
    ({"wheel_circumference_m": 1.9, "wheel_line_cn0_dbhz": [[1.0, 2.0]]}, "wheel_line_cn0_dbhz: expected 6 rows"),
    ({"wheel_circumference_m": -1.0}, "wheel_circumference_m: expected a finite number > 0"),
    ({"wheel_circumference_m": 1.9, "wheel_line_speed_jitter": -0.01}, "wheel_line_speed_jitter: expected a finite"),
    ({"wheel_circumference_m": 1.9, "wheel_line_tau_s": 0.0}, "wheel_line_tau_s: expected a finite number > 0"),
    ({"wheel_circumference_m": 1.9, "wheel_line_full_speed_mps": -1.0}, "wheel_line_full_speed_mps: expected a"),
    ({"wheel_circumference_m": 1.9, "wheel_line_fall_db_per_decade": float("nan")}, "wheel_line_fall_db_per_decade"),
])
def test_bad_wheel_line_figures_are_refused_naming_the_field(values, key):
    base = dict(accel_idle_mps2=(0.1, 0.1, 0.1))
    with pytest.raises(VibrationError, match=key):
        VibrationModel(**base, **values)


def test_wheel_lines_need_shaking_to_be_set_against():
    with pytest.raises(VibrationError, match="wheel_circumference_m: the wheel lines' level is set against"):
        VibrationModel(wheel_circumference_m=1.9)
    doc = _imu_document(wheel_circumference_m=1.9)
    with pytest.raises(ScenarioError, match=r"imu\[0\]\.vibration: wheel_circumference_m: the wheel lines' level"):
        scenario_from_dict(doc)


def test_the_scenario_turns_the_lines_on_and_overrides_them():
    model = scenario_from_dict(_imu_document(profile="car_roof_wheels", wheel_line_fluctuation_db=0.0)).imus[0] \
        .vibration.model()
    assert model.has_wheel_lines and model.wheel_line_fluctuation_db == 0.0
    assert model.wheel_circumference_m == PROFILES["car_roof_wheels"].wheel_circumference_m
    assert model.wheel_line_speed_jitter == PROFILES["car_roof_wheels"].wheel_line_speed_jitter
    on_car_roof = scenario_from_dict(_imu_document(profile="car_roof", wheel_circumference_m=2.0)).imus[0] \
        .vibration.model()
    assert on_car_roof.has_wheel_lines and on_car_roof.wheel_circumference_m == 2.0
    assert np.array_equal(on_car_roof.wheel_line_cn0_dbhz, PROFILES["car_roof_wheels"].wheel_line_cn0_dbhz)
    assert on_car_roof.wheel_line_fluctuation_db == 0.0  # car_roof's: no wander unless given
    assert not scenario_from_dict(_imu_document(profile="car_roof")).imus[0].vibration.model().has_wheel_lines


MC_SCENARIO = REPO_ROOT / "benchmarks" / "nees_monte_carlo.py"
WHEEL_ODOMETER = ['imu.vibration.profile="car_roof_wheels"', 'imu.odometer.source="vibration"',
                  "imu.odometer.wheel_circumference_m=1.90", "imu.filter.ins15.odometer=true",
                  "imu.filter.ins15.odometer_sigma_mps=0.2", "imu.filter.ins15.odometer_scale_sigma=0.02"]


def test_the_speedometer_reads_a_simulated_imus_wheel_lines(tmp_path):
    """The Monte Carlo's simulated drive (8 m/s, turns, a 30 s outage) on car_roof_wheels, its odometer the
    vibration speedometer with a nominal 1.90 m against the simulated tyre's 1.8825 m: the speedometer finds
    the line in a tenth or more of the windows (17 % on seed 500; at 8 m/s the lines are a little below their
    full level of 9 m/s), the filter takes its estimates (67), and learns the tyre's scale, +0.93 %, within 3
    of its sigmas (+0.55 +- 0.33 %); the forward speed the estimates gave is within 1 % of the truth at the
    median."""
    from nees_monte_carlo import SCENARIO
    from hybridnav.io.csv_formats import read_reference_csv
    path = tmp_path / "wheels.toml"
    path.write_text(SCENARIO.format(seed=500, scale_factors="true", misalignment_rad=0.0))
    scenario, body = load_scenario_for_run(path, overrides=WHEEL_ODOMETER)
    result = run_scenario(scenario, tmp_path / "run", scenario_text=body, overrides=WHEEL_ODOMETER)
    wheel = result.stats["wheel_vibration"]["imu"]
    st = result.stats["ins15"]["imu"]
    assert wheel["share_with_line"] >= 0.1
    assert st["odometer_updates"] == wheel["estimates"] >= 50
    truth = 1.90 / 1.8825 - 1.0
    assert abs(st["odometer_scale"] - truth) <= 3.0 * st["odometer_scale_sigma"]
    assert st["odometer_scale_sigma"] < 0.005  # learnt: from the 2 % prior to a few tenths of a per cent
    # the estimates against the truth: the run's rows with an odometer speed
    from hybridnav.runner.sources import imu_source
    from hybridnav.scenario import simulated_inputs
    rows = np.concatenate(list(imu_source(scenario, 0, scenario.imus[0], None, simulated_inputs(scenario)).blocks()))
    given = np.isfinite(rows[:, 10])
    ref = dict(read_reference_csv(result.out_dir / "reference.csv").columns)
    true_speed = np.hypot(ref["vel_north_mps"], ref["vel_east_mps"])
    delay_s = wheel["delay_s"]
    at = np.interp(rows[given, 0] - delay_s, ref["t_s"], true_speed)
    relative = np.abs(rows[given, 10] / (1.0 + truth) - at) / at
    assert np.median(relative) < 0.01


def test_the_profiles_wheel_lines_are_the_drives_measured_ones():
    """car_roof_wheels' C/N0 table and level wander are what benchmarks/drive_wheel_lines.py measures on the
    real drive (drive_0708, demodulated at the RTK speed), to their printed tenth of a dB."""
    from drive_wheel_lines import CIRCUMFERENCE_M, FULL_SPEED_MPS, measure
    got = measure()
    profile = PROFILES["car_roof_wheels"]
    assert got["windows"] > 400
    assert got["cn0"] == pytest.approx(profile.wheel_line_cn0_dbhz, abs=0.051)
    assert np.median(got["fluctuations"]) == pytest.approx(profile.wheel_line_fluctuation_db, abs=0.051)
    taus = [x for x in got["taus"] if np.isfinite(x)]  # a line whose correlation does not fall has none
    assert np.median(taus) == pytest.approx(profile.wheel_line_tau_s, abs=0.051)
    assert np.median(got["slopes"]) == pytest.approx(profile.wheel_line_fall_db_per_decade, abs=0.51)
    assert profile.wheel_circumference_m == CIRCUMFERENCE_M
    assert profile.wheel_line_full_speed_mps == FULL_SPEED_MPS


def test_below_the_full_speed_the_lines_fall_by_their_figure_per_decade():
    """20 dB per decade below 8 m/s: at 4 m/s (0.301 decade down) a line's power is 6.02 dB down (its
    amplitude half... times 10^(-0.301)), the shaking's density at its frequency aside; at 8 and 16 m/s
    the full level."""
    model = _line_model(wheel_line_full_speed_mps=8.0, wheel_line_fall_db_per_decade=20.0)
    full = _line_model()
    n = 40000
    for speed in (4.0, 8.0, 16.0):
        f_hz = speed / 1.9
        acc, _ = simulate_vibration(np.full(n, speed), model, np.random.default_rng(3), RATE_HZ)
        ref, _ = simulate_vibration(np.full(n, speed), full, np.random.default_rng(3), RATE_HZ)
        ratio = _demodulated_amplitude(acc[:, 1], f_hz) / _demodulated_amplitude(ref[:, 1], f_hz)
        expected = 10.0 ** (20.0 * np.log10(min(speed / 8.0, 1.0)) / 20.0)
        assert ratio == pytest.approx(expected, rel=0.03), speed
