"""``[imu.odometer] source = "vibration"``: the scenario's rules, the rows' IM_SPEED and a run of the
real drive with the vibration odometer (run.json's statistics and note)."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO_ROOT, shared_path
from hybridnav.core.stream import IM_SPEED, IM_T
from hybridnav.scenario import ScenarioError, scenario_from_dict

DRIVE_15S = REPO_ROOT / "scenarios" / "car-drive-15s.toml"
SIM = Path(__file__).resolve().parent / "data" / "scenario_sim.toml"
VIBRATION = ["imu.odometer.source=vibration", "imu.odometer.wheel_circumference_m=1.8832"]


def _drive_doc():
    with open(DRIVE_15S, "rb") as fh:
        doc = tomllib.load(fh)
    doc["run"]["data_dir"] = str(shared_path("gnss_imu", "drive_0708"))
    return doc


def _error_lines(doc, tmp_path):
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(doc, str(tmp_path / "bad.toml"))
    return str(info.value)


@pytest.mark.parametrize("odometer, message", [
    ({"source": "vibration"}, "imu[0].odometer: source = 'vibration' needs wheel_circumference_m"),
    ({"source": "vibration", "wheel_circumference_m": 1.9, "file": "odo.csv"},
     "imu[0].odometer: source = 'vibration' and file = 'odo.csv': exactly one speed source"),
    ({"source": "vibration", "wheel_circumference_m": 1.9, "max_age_s": 0.5},
     "imu[0].odometer: max_age_s is for a file or column odometer"),
    ({"source": "vibration", "wheel_circumference_m": 1.9, "vibration_hop_s": 5.0},
     "vibration_hop_s = 5 s is longer than vibration_window_s = 4 s"),
    ({"wheel_circumference_m": 1.9, "vibration_window_s": 3.0},
     "imu[0].odometer: vibration_window_s, wheel_circumference_m: only with source = 'vibration'"),
    ({"source": "file"}, "source = 'file' needs file"),
    ({"source": "vibration", "wheel_circumference_m": -1.9}, "imu[0].odometer.wheel_circumference_m: expected "
                                                             "greater than 0 (got -1.9)"),
    ({"source": "vibration", "wheel_circumference_m": 1.9, "vibration_min_quality": 1.2},
     "imu[0].odometer.vibration_min_quality: expected less than or equal to 1 (got 1.2)"),
])
def test_bad_vibration_settings_name_the_field(tmp_path, odometer, message):
    doc = _drive_doc()
    doc["imu"][0]["odometer"] = odometer
    assert message in _error_lines(doc, tmp_path)


def test_a_simulated_imu_without_wheel_lines_has_no_wheel_vibration(tmp_path):
    """Refused without the lines (no vibration, or car_roof's shaking alone); car_roof_wheels has them
    (tests/sim/test_vibration.py runs the speedometer on it)."""
    with open(SIM, "rb") as fh:
        doc = tomllib.load(fh)
    doc["imu"][0]["odometer"] = {"source": "vibration", "wheel_circumference_m": 1.9}
    message = ("imu[0].odometer.source: 'vibration' reads the wheel lines in the IMU's vibration, and this simulated "
               "IMU has none: [imu.vibration] profile = 'car_roof_wheels'")
    assert message in _error_lines(doc, tmp_path)
    doc["imu"][0]["vibration"] = {"profile": "car_roof"}
    assert message in _error_lines(doc, tmp_path)
    doc["imu"][0]["vibration"] = {"profile": "car_roof_wheels"}
    scenario_from_dict(doc, str(tmp_path / "good.toml"))


def test_each_estimate_fills_one_constraint_interval_of_rows():
    from hybridnav.runner import load_scenario_for_run
    from hybridnav.runner.sources import imu_source
    scenario, _ = load_scenario_for_run(DRIVE_15S, data_dir=shared_path("gnss_imu", "drive_0708"),
                                        overrides=VIBRATION)
    source = imu_source(scenario, 0, scenario.imus[0], None)
    rows = np.concatenate(list(source.blocks()))
    speed = rows[:, IM_SPEED]
    filled = np.isfinite(speed)
    starts = np.flatnonzero(filled & ~np.r_[False, filled[:-1]])
    ends = np.flatnonzero(filled & ~np.r_[filled[1:], False])
    stats = source.wheel_vibration_stats()
    # hop 0.5 s > the 0.1 s interval: one run of rows per estimate, each within one interval
    assert len(starts) == stats["estimates"] > 50
    assert np.all(rows[ends, IM_T] - rows[starts, IM_T] < 0.1)
    assert np.all(rows[ends, IM_T] - rows[starts, IM_T] >= 0.1 - 0.012)  # the last row before the interval's end
    assert np.all(speed[filled] >= 3.0)
    # and the rows' values are the estimator's, in order, on the rows that complete the windows
    est_rows = rows[starts]
    assert np.all(np.diff(est_rows[:, IM_T]) >= 0.5 - 0.012)


def test_run_of_the_drive_with_the_vibration_odometer(tmp_path):
    from hybridnav.runner import load_scenario_for_run, run_scenario
    overrides = VIBRATION + ["imu.filter.ins15.odometer=true", "imu.filter.ins15.odometer_sigma_mps=0.3"]
    scenario, text = load_scenario_for_run(DRIVE_15S, data_dir=shared_path("gnss_imu", "drive_0708"),
                                           overrides=overrides)
    result = run_scenario(scenario, tmp_path / "run", scenario_text=text, overrides=overrides)
    run = json.loads((result.out_dir / "run.json").read_text())
    wheel = run["stats"]["wheel_vibration"]["imu"]
    assert wheel["windows"] > 1000 and 50 < wheel["estimates"] < wheel["windows_with_line"] <= wheel["windows"]
    assert wheel["delay_s"] == pytest.approx(1.995)
    assert any("odometer from the wheel vibration" in n and "1.995 s" in n for n in run["notes"])
    # every estimate is used at most once (some fall in a standstill's or a gated update)
    updates = run["stats"]["ins15"]["imu"]["odometer_updates"]
    assert 0.5 * wheel["estimates"] <= updates <= wheel["estimates"]


def test_a_live_device_has_no_vibration_odometer():
    doc = {"run": {"name": "bench"},
           "imu": [{"name": "mti", "source": "serial", "port": "/dev/ttyUSB0", "baud": 115200, "protocol": "xsens",
                    "odometer": {"source": "vibration", "wheel_circumference_m": 1.9}}],
           "gnss": {"source": "serial", "port": "/dev/ttyACM0", "baud": 9600, "protocol": "nmea"}}
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(doc, check_files=False)
    assert ("imu[0].odometer.source", "'vibration' reads an IMU log; a live device's samples (source = 'serial') "
            "carry no odometer") in info.value.problems


def test_centre_stamp_puts_each_estimate_on_the_row_it_describes():
    from hybridnav.runner import load_scenario_for_run
    from hybridnav.runner.sources import imu_source
    from hybridnav.sensors.wheel_vibration import WheelVibrationEstimator
    data = shared_path("gnss_imu", "drive_0708")
    out = {}
    for stamp in ("available", "centre"):
        scenario, _ = load_scenario_for_run(DRIVE_15S, data_dir=data,
                                            overrides=VIBRATION + ["imu.odometer.vibration_stamp=" + stamp])
        source = imu_source(scenario, 0, scenario.imus[0], None)
        blocks = list(source.blocks())
        out[stamp] = (np.concatenate(blocks), source.wheel_vibration_stats(), blocks)
    (rows_a, stats_a, _), (rows_c, stats_c, blocks_c) = out["available"], out["centre"]
    # the same rows, in order, held back but none lost; only the speed column moves
    assert len(rows_c) == len(rows_a) and len(blocks_c) >= 2
    others = [c for c in range(rows_a.shape[1]) if c != IM_SPEED]
    np.testing.assert_array_equal(rows_c[:, others], rows_a[:, others])
    assert stats_c["estimates"] == stats_a["estimates"] and stats_c["stamp"] == "centre"
    assert stats_c["odometer_delay_s"] == 0.0 and stats_a["odometer_delay_s"] == pytest.approx(1.995)
    # the estimator's own estimates: on the first row at or after each window's centre
    rows_plain = rows_a.copy()
    est = WheelVibrationEstimator(1.8832, 100.0).push(rows_plain)
    first = np.searchsorted(rows_c[:, IM_T], est.t_centre_s)
    np.testing.assert_array_equal(rows_c[first, IM_SPEED], est.speed_mps)
    filled = np.isfinite(rows_c[:, IM_SPEED])
    starts = np.flatnonzero(filled & ~np.r_[False, filled[:-1]])
    np.testing.assert_array_equal(starts, first)


@pytest.mark.parametrize("odometer, ins15, rate_hz, delay_s", [
    ({}, {}, 100.0, 1.995),  # the bundled drive: the speedometer's own delay, half of 400 samples
    ({}, {"odometer_delay_s": 0.0}, 100.0, 0.0),  # given: the key's value, even 0
    ({}, {"odometer_delay_s": 1.0}, 100.0, 1.0),
    ({"vibration_window_s": 3.0}, {}, 100.0, 1.495),
    ({}, {}, 152.0, 0.5 * 607 / 152.0),  # the walk's rate: round(4 s x 152 Hz) = 608 samples
    ({"vibration_stamp": "centre"}, {}, 100.0, 0.0),  # the estimate on the row it describes
    ({}, {"odometer": False, "odometer_scale_sigma": None}, 100.0, 0.0),  # no odometer, no delay
])
def test_ins15_takes_the_speedometer_delay_unless_told(odometer, ins15, rate_hz, delay_s):
    from hybridnav.scenario import pipeline_config

    doc = _drive_doc()
    doc["imu"][0]["odometer"].update(odometer)
    for key, value in ins15.items():
        if value is None:
            doc["imu"][0]["filter"]["ins15"].pop(key)
        else:
            doc["imu"][0]["filter"]["ins15"][key] = value
    config = pipeline_config(scenario_from_dict(doc, str(DRIVE_15S)), imu_facts={"imu": {"rate_hz": rate_hz}})
    (ins15,) = [f for f in config.imus[0].filters if hasattr(f, "odometer_delay_s")]
    assert ins15.odometer_delay_s == pytest.approx(delay_s, abs=1e-12)


def test_a_speedometer_window_beyond_the_filter_history_names_the_key():
    from hybridnav.scenario import pipeline_config

    doc = _drive_doc()
    doc["imu"][0]["odometer"]["vibration_window_s"] = 14.0  # 7 s old, the history holds 6.2 s
    with pytest.raises(ScenarioError) as info:
        pipeline_config(scenario_from_dict(doc, str(DRIVE_15S)), imu_facts={"imu": {"rate_hz": 100.0}})
    assert "imu[0].odometer.vibration_window_s: the speedometer's estimates are 6.995 s old" in str(info.value)


def test_every_tracker_setting_is_a_scenario_key_with_the_estimators_default():
    """``[imu.odometer] vibration_<name>`` for each of the estimator's settings, its default the
    constructor's (the weights: none, read as DEFAULT_WEIGHTS)."""
    import inspect
    from hybridnav.scenario import Odometer
    from hybridnav.sensors.wheel_vibration import TUNABLE_PARAMETERS, WheelVibrationEstimator
    signature = inspect.signature(WheelVibrationEstimator.__init__).parameters
    tunable = set(signature) - {"self", "wheel_circumference_m", "rate_hz", "keep_trace"}
    assert set(TUNABLE_PARAMETERS) == tunable
    for name in TUNABLE_PARAMETERS:
        default = Odometer.model_fields["vibration_" + name].default
        if name == "weights":
            assert default is None
        else:
            assert default == signature[name].default, name


def _vibration_source(overrides):
    from hybridnav.runner import load_scenario_for_run
    from hybridnav.runner.sources import imu_source
    scenario, _ = load_scenario_for_run(DRIVE_15S, data_dir=shared_path("gnss_imu", "drive_0708"),
                                        overrides=VIBRATION + overrides)
    source = imu_source(scenario, 0, scenario.imus[0], None)
    rows = np.concatenate(list(source.blocks()))
    return rows, source.wheel_vibration_stats()


def test_the_tracker_settings_reach_the_estimator():
    rows, stats = _vibration_source([])
    assert stats["estimates"] > 50
    # a "no line" level no harmonic sum reaches: no estimate at all, and no speed on the rows
    rows_none, stats_none = _vibration_source(["imu.odometer.vibration_null_score=1000"])
    assert stats_none["estimates"] == stats_none["windows_with_line"] == 0
    assert stats_none["windows"] == stats["windows"] and not np.isfinite(rows_none[:, IM_SPEED]).any()
    # a speed grid that ends below the drive's cruise: every estimate inside it
    rows_low, stats_low = _vibration_source(["imu.odometer.vibration_max_speed_mps=8"])
    speed = rows_low[:, IM_SPEED]
    assert stats_low["estimates"] > 0 and np.nanmax(speed) <= 8.0 and np.nanmax(rows[:, IM_SPEED]) > 8.0
    # the weights as the scenario's rows: the first harmonic of the yaw rate alone
    only_yaw = [[0.0] * 5 for _ in range(5)] + [[1.0, 0.0, 0.0, 0.0, 0.0]]
    _rows, stats_yaw = _vibration_source(["imu.odometer.vibration_weights=%s" % only_yaw])
    assert stats_yaw["estimates"] != stats["estimates"]


@pytest.mark.parametrize("override, message", [
    ("vibration_band_hz=[0.5,60]", "imu[0].odometer.vibration_band_hz = (0.5, 60.0): expected (low, high) with "
                                   "0 <= low < high <= 50 Hz (half the rate) (the IMU at 100 Hz)"),
    ("vibration_nfft=100", "imu[0].odometer.vibration_nfft = 100: expected a whole number of points >= the "
                           "window's 400 samples"),
    ("vibration_min_speed_mps=50", "imu[0].odometer.vibration_min_speed_mps = 50.0: expected 0 < min_speed_mps < "
                                   "max_speed_mps (40.0 m/s)"),
    ("vibration_weights=[[1,2],[1]]", "imu[0].odometer.vibration_weights: expected a (6, harmonics) array of finite "
                                      "weights >= 0, not all 0 (rows acc_x, acc_y, acc_z, gyro_x, gyro_y, gyro_z, "
                                      "columns harmonics 1, 2, ...); got rows of different lengths or not numbers"),
    ("vibration_weights=[[0,0],[0,0],[0,0],[0,0],[0,0],[0,0]]", "imu[0].odometer.vibration_weights: expected"),
])
def test_a_tracker_setting_the_estimator_refuses_names_the_key(override, message):
    from hybridnav.runner import RunError
    with pytest.raises(RunError) as info:
        _vibration_source(["imu.odometer." + override])
    assert message in str(info.value)


@pytest.mark.parametrize("odometer, message", [
    ({"vibration_temperature": float("nan")}, "imu[0].odometer.vibration_temperature: expected a finite number"),
    ({"vibration_switch_probability": 1.0}, "imu[0].odometer.vibration_switch_probability: expected less than 1"),
    ({"vibration_whitening_warmup": 0}, "imu[0].odometer.vibration_whitening_warmup: expected greater than or "
                                        "equal to 1"),
    ({"vibration_band_hz": [0.5]}, "imu[0].odometer.vibration_band_hz"),
    ({"vibration_weights": [[1.0, -1.0]] * 6}, "imu[0].odometer.vibration_weights"),
])
def test_a_bad_tracker_setting_is_refused_with_the_scenario(tmp_path, odometer, message):
    doc = _drive_doc()
    doc["imu"][0]["odometer"] = dict({"source": "vibration", "wheel_circumference_m": 1.9}, **odometer)
    assert message in _error_lines(doc, tmp_path)
