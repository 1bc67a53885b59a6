"""The real car drive (../shared/data/gnss_imu/drive_0708) through ``hybridnav run``'s runner.

The whole 9-minute drive, strapdown INS/GNSS on the raw IMU with NHC and ZUPT/ZARU, GNSS
withheld on the upstream project's schedule; evaluated against the withheld RTK-fixed positions
at the antenna.  Expected figures come from the data, not from our code: the data README's
counts (1,138 stale rows, no time jumps, 2,189 RTK-fixed epochs, the car moving off about 39 s
after the first epoch) and the targets of the issue (about twice as good as the upstream
filter's 5.1 m median / 10.3 m max on the 15 s outages; 21 m median on the 60 s ones).
The simulated and file-fixture tests of the same code are in tests/fusion/test_ins_pipeline.py.
"""

import json

import numpy as np
import pytest

from conftest import REPO_ROOT, shared_path
from hybridnav.evaluation import errors_from_columns
from hybridnav.runner import load_scenario_for_run, run_scenario

SCENARIOS = REPO_ROOT / "scenarios"


def _run(name, tmp_path, overrides=()):
    data = shared_path("gnss_imu", "drive_0708")
    scenario, text = load_scenario_for_run(SCENARIOS / name, data_dir=data, overrides=overrides)
    return run_scenario(scenario, tmp_path, scenario_text=text, overrides=overrides)


def _run_without_odometer(name, tmp_path):
    """The bundled scenario ``name`` with its wheel-vibration odometer taken out (the ``[imu.odometer]`` table
    and the three ``odometer*`` keys of ``[imu.filter.ins15]``): the scenario as it was before it."""
    text = (SCENARIOS / name).read_text()
    head, rest = text.split("\n[imu.odometer]\n", 1)
    rest = rest[rest.index("\n[imu.filter]\n"):]
    lines = [ln for ln in (head + rest).splitlines() if not ln.startswith("odometer")]
    assert len((head + rest).splitlines()) - len(lines) == 3
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    scenario, text = load_scenario_for_run(path, data_dir=shared_path("gnss_imu", "drive_0708"))
    return run_scenario(scenario, tmp_path / "run", scenario_text=text)


def _end_errors(result, name, t_end):
    return np.array([c["horizontal_m"] for c in result.metrics["checkpoints"]
                     if c["imu"] == name and c["t_into_outage_s"] == t_end])


@pytest.fixture(scope="module")
def drive_15s(tmp_path_factory):
    return _run("car-drive-15s.toml", tmp_path_factory.mktemp("car15"))


def test_15s_outages_meet_both_targets(drive_15s):
    res = drive_15s
    e = _end_errors(res, "imu-ins15", 15.0)
    assert len(res.windows) == 11 and len(e) == 11  # no outage excluded, the first one included
    # issue 12's targets: median < 2.0 m and max < 5 m, met with the wheel-vibration odometer of the
    # bundled scenario (1.28 / 4.45 m measured; without it 1.56 / 7.53 m, outage #1's pitch error:
    # docs/results.md, "The wheels in the IMU's vibration")
    assert np.median(e) < 2.0
    assert np.max(e) < 5.0
    # the upstream filter (15 states, ZUPT + NHC): median 5.1 m, max 10.3 m
    assert np.median(e) < 5.1 / 2 and np.max(e) < 10.3
    # every checkpoint 5 and 10 s in exists and is smaller on the median than at 15 s
    e5, e10 = _end_errors(res, "imu-ins15", 5.0), _end_errors(res, "imu-ins15", 10.0)
    assert len(e5) == len(e10) == 11 and np.median(e5) < np.median(e10) < np.median(e)
    # the odometer is the speedometer's: its estimates used, the tyre's scale learnt (measured +1.2 %:
    # 1.90 m nominal against 1.877 m; the order analysis's 1 / 0.5312 = 1.8825 m)
    st = res.stats["ins15"]["imu"]
    assert st["odometer_updates"] > 80 and st["odometer_no_history"] == 0
    assert 0.0 < st["odometer_scale"] < 0.025 and st["odometer_scale_sigma"] < 0.005


def test_15s_outage_1_without_the_vibration_odometer(tmp_path):
    """The same drive with the speedometer off: outage #1's pitch error (docs/results.md, "The first 15 s
    outage after the levelling fix") is back, 7.53 m measured, and the max target is missed."""
    res = _run_without_odometer("car-drive-15s.toml", tmp_path)
    e = _end_errors(res, "imu-ins15", 15.0)
    assert res.stats["ins15"]["imu"]["odometer_updates"] == 0
    assert np.median(e) < 2.0 and 5.0 < e[1] < 8.0


def test_15s_run_is_consistent_and_counts_the_bad_data(drive_15s, tmp_path):
    res = drive_15s
    ref = {k: v for k, v in _read_csv(res.out_dir / "reference.csv").items()}
    assert len(ref["t_s"]) == 2189  # the RTK-fixed epochs (Q=1) of the .pos file
    err = errors_from_columns(res.solutions["imu-ins15"], ref, lever_arm_b_m=(0.0, 0.05, 0.0))
    ok = err["valid"]
    assert ok.sum() > 2100
    bound = 3.0 * np.hypot(err["sigma_north_m"], err["sigma_east_m"])
    assert np.mean(err["horizontal_m"][ok] <= bound[ok]) >= 0.95
    log = res.stats["imu_log"]["imu"]
    st = res.stats["ins15"]["imu"]
    assert log["stale_rows"] == 1138 and st["stale_skipped"] == 1138  # data README: 1,138 repeated rows
    assert log["time_jumps"] == 0 and st["time_jumps"] == 0  # "dt 8-11 ms, no jumps"
    assert st["time_not_increasing"] == 0
    # the data-quality policy finds the same stale rows (its own test), flags them, drops nothing, warns of nothing
    dq = res.stats["data_quality"]["imu"]
    assert dq["rules"]["stale"]["count"] == 1138 and dq["rules"]["stale"]["action"] == "flag"
    assert dq["rows_in"] == dq["rows_used"] == log["rows"] and dq["gaps"] == [] and res.warnings == []
    # the heading comes from the GNSS course before the first outage (starting 40 s after the first epoch)
    first_epoch = res.windows[0][0] - 40.0
    assert 37.0 < st["heading_init_t_s"] - first_epoch < 40.0
    info = json.loads((res.out_dir / "run.json").read_text())
    assert info["stats"]["ins15"]["imu"]["stale_skipped"] == 1138
    # the whole drive is processed: solution rows from the first fix to the last IMU sample
    cols = res.solutions["imu-ins15"]
    assert cols["t_s"][-1] - cols["t_s"][0] > 540.0


def test_60s_outages_with_nhc_meet_the_median_target(tmp_path):
    res = _run("car-drive-60s.toml", tmp_path, overrides=["imu.filter.ins15.zupt=false",
                                                          "imu.filter.ins15.zaru=false"])
    e = _end_errors(res, "imu-ins15", 60.0)
    assert len(e) == 3
    # target: median < 10 m (upstream: 21 m); measured 3.41 m.  The first outage, begun as the car
    # moves off with a heading from a single GNSS course, drifts 45.6 m (docs/results.md).
    assert np.median(e) < 10.0


def test_60s_first_outage_keeps_its_heading_after_the_move_off(tmp_path):
    res = _run_without_odometer("car-drive-60s.toml", tmp_path)
    first = [c for c in res.metrics["checkpoints"] if c["imu"] == "imu-ins15" and c["outage_index"] == 0
             and c["t_into_outage_s"] == 60.0][0]
    # the static run ends as the move-off's first turn begins (static_yaw_rate_tol_degps; docs/results.md,
    # "The z-gyro bias at the move-off"): the idle's z-gyro bias, not one that took in 0.6 deg of the
    # turn, so the first 60 s outage keeps its heading: cross-track +0.53 m at 60 s measured (-13.4 m
    # with the turn in the bias, 0.047 deg/s of yaw drift); without the vibration odometer its error is
    # along-track (-22.0 m), made 52-57 s into it by the NHC updates' position corrections on a crest
    assert res.stats["ins15"]["imu"]["static_yaw_breaks"] >= 1
    assert abs(first["cross_track_m"]) < 2.0
    e = _end_errors(res, "imu-ins15", 60.0)
    assert len(e) == 3 and 15.0 < np.max(e) < 23.5


def test_60s_outages_with_the_vibration_odometer_meet_the_max_target(tmp_path):
    res = _run("car-drive-60s.toml", tmp_path)
    e = _end_errors(res, "imu-ins15", 60.0)
    # issue 12's 60 s targets: max < 15 m met (7.33 m measured: 7.33, 2.28, 4.55 m), median < 3 m not
    # (4.55 m); the first outage's error is now +4.6 m along and -5.7 m across (a heading drift the
    # odometer does not see: docs/results.md, "The wheels in the IMU's vibration")
    assert len(e) == 3 and np.max(e) < 15.0 and np.median(e) < 5.0
    assert 1.0 < res.metrics["summary"]["imu-ins15"]["nees_horizontal_mean"] < 2.5


@pytest.mark.parametrize("tol, bound_m", [(None, 15.0), (0.15, 5.0)])
def test_a_move_off_inside_an_outage(tmp_path, tol, bound_m):
    """A 15 s outage from 205 s after the first epoch: the car stands until 209 s and drives off
    in it (docs/results.md, "The move-off in an outage").  Without the specific-force test the
    ZUPT holds the filter at rest through the move-off, it tilts to explain the acceleration
    away, and the error at 15 s is 21.0 m (measured); with the bundled 0.15 m/s^2 and the adaptive
    ZUPT it is 3.93 m."""
    overrides = ["outage_schedule.first_start_after_first_epoch_s=205", "outage_schedule.period_s=1000"]
    text = (SCENARIOS / "car-drive-15s.toml").read_text()
    assert text.count("\nstatic_acc_change_tol_mps2 = 0.15\n") == 1
    if tol is None:  # the bundled scenario without the key (a scenario of before it)
        text = text.replace("\nstatic_acc_change_tol_mps2 = 0.15\n", "\n")
    path = tmp_path / "drive.toml"
    path.write_text(text)
    scenario, text = load_scenario_for_run(path, data_dir=shared_path("gnss_imu", "drive_0708"), overrides=overrides)
    res = run_scenario(scenario, tmp_path / "run", scenario_text=text, overrides=overrides)
    e = _end_errors(res, "imu-ins15", 15.0)
    assert len(e) == 1
    stats = res.stats["ins15"]["imu"]
    if tol is None:
        assert stats["static_acc_breaks"] == 0 and e[0] > bound_m
    else:
        assert stats["static_acc_breaks"] >= 1 and e[0] < bound_m


def test_time_offset_estimate_is_reported(tmp_path):
    res = _run("car-drive-15s.toml", tmp_path, overrides=["imu.time_offset_s=estimate"])
    est = res.stats["imu_log"]["imu"]["time_offset_estimate"]
    # the data README: IMU z-rate and GNSS course rate correlate best 0.075-0.125 s earlier
    assert -0.13 < est["offset_s"] < -0.07 and est["r"] > 0.99


def _read_csv(path):
    from hybridnav.io.csv_formats import read_reference_csv

    return dict(read_reference_csv(path).columns)


def test_mount_states_find_a_given_mount_moved_by_a_degree(tmp_path):
    """The mount misalignment states on the real drive: run.json reports their estimate; moving the given
    mount's pitch by 1 deg (the upstream misalignment -6.79 -> -5.79 deg) moves the estimate by that degree
    (against it: the mounting's roll of 180 deg turns the Euler pitch against the vehicle's y axis), within
    3 of its sigmas, and the yaw stays."""
    on = ["imu.filter.ins15.mount_misalignment_sigma_deg=[1.0, 1.0]"]
    given = _run("car-drive-15s.toml", tmp_path / "given", overrides=on)
    moved = _run("car-drive-15s.toml", tmp_path / "moved", overrides=on + ["imu.misalignment_deg=[0.0, -5.79, 5.35]"])
    a = json.loads((given.out_dir / "run.json").read_text())["stats"]["ins15"]["imu"]["mount_misalignment"]
    b = moved.stats["ins15"]["imu"]["mount_misalignment"]
    assert set(a) == {"pitch_deg", "pitch_sigma_deg", "yaw_deg", "yaw_sigma_deg"}
    # learnt from the driving: well below the prior
    assert a["pitch_sigma_deg"] < 0.1 and a["yaw_sigma_deg"] < 0.3
    assert abs((b["pitch_deg"] - a["pitch_deg"]) - (-1.0)) < 3.0 * b["pitch_sigma_deg"]
    assert abs(b["yaw_deg"] - a["yaw_deg"]) < b["yaw_sigma_deg"]
    assert any("mount misalignment estimated" in note for note in moved.notes)


def test_the_time_offset_state_finds_the_same_offset_whatever_the_run_applies(tmp_path):
    """The residual IMU time-offset state (``time_offset_sigma_s``, measured and not adopted in the bundled
    scenarios: docs/results.md, "The IMU time offset as a state") on the real drive: run.json reports it,
    and the offset it arrives at (applied + residual) hardly depends on the one applied (the upstream
    -0.125 s, or none with a wide prior)."""
    res = _run("car-drive-15s.toml", tmp_path / "a", overrides=["imu.filter.ins15.time_offset_sigma_s=0.05"])
    st = res.stats["ins15"]["imu"]
    assert st["time_offset_applied_s"] == -0.125
    assert st["time_offset_estimate_s"] == pytest.approx(-0.125 + st["time_offset_residual_s"], abs=1e-12)
    # measured 2026-12-24: -0.171 s, sigma 0.0032 s (the data README's rate correlation: 0.075-0.125 s)
    assert -0.19 < st["time_offset_estimate_s"] < -0.15 and st["time_offset_sigma_s"] < 0.005
    assert any(note.startswith("imu-ins15: IMU time offset estimated: %+.4f s" % st["time_offset_estimate_s"])
               for note in res.notes)
    wide = _run("car-drive-15s.toml", tmp_path / "b", overrides=["imu.time_offset_s=0.0",
                                                                 "imu.filter.ins15.time_offset_sigma_s=0.2"])
    st0 = wide.stats["ins15"]["imu"]
    assert st0["time_offset_applied_s"] == 0.0
    # measured: -0.152 s.  Not within the sigmas (0.019 s apart, 4 of their 0.0046 s): the estimate follows
    # 0.15 of a change of the applied offset (0.42 with the acceleration not low-passed,
    # time_offset_accel_tau_s = 0: docs/results.md, "The IMU time offset as a state")
    assert abs(st0["time_offset_estimate_s"] - st["time_offset_estimate_s"]) < 0.2 * 0.125
    assert st0["time_offset_sigma_s"] < 0.005
    assert 1.0 < res.metrics["summary"]["imu-ins15"]["nees_horizontal_mean"] < 2.5


def test_the_scale_factor_figures_reach_the_filter_and_run_json_reports_the_estimates(tmp_path):
    """``[imu.filter.ins15] gyro_scale_sigma0`` / ``accel_scale_sigma0`` set the scale-factor states' priors
    (a log's default 1 %); ``stats.ins15.<imu>.scale_factors`` and a note report the estimates. On this
    drive the x gyro's scale factor (the roll rate) is barely seen, so its sigma stays near its prior;
    the z gyro's (the turns) is learnt well below it."""
    runs = {}
    for name, keys in (("default", []), ("tight", ["imu.filter.ins15.gyro_scale_sigma0=0.003",
                                                   "imu.filter.ins15.accel_scale_sigma0=0.002"])):
        result = _run("car-drive-15s.toml", tmp_path / name, ["imu.filter.ins15.scale_factors=true"] + keys)
        run = json.loads((result.out_dir / "run.json").read_text())
        runs[name] = run["stats"]["ins15"]["imu"]["scale_factors"]
        assert any(n.startswith("imu-ins15: scale factors estimated [%]: gyro x ") for n in run["notes"])
    default, tight = runs["default"], runs["tight"]
    assert 0.008 < default["gyro_sigma"][0] <= 0.01 and 0.0024 < tight["gyro_sigma"][0] <= 0.003
    assert default["gyro_sigma"][2] < 0.3 * 0.01 and tight["gyro_sigma"][2] < tight["gyro_sigma"][0]
    assert all(s <= 0.002 for s in tight["accel_sigma"]) and max(default["accel_sigma"]) > 0.002
    for est in runs.values():
        assert all(abs(v) < 4.0 * s for v, s in zip(est["gyro"] + est["accel"], est["gyro_sigma"] + est["accel_sigma"]))
