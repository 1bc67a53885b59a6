"""hybridnav.runner: a scenario end to end into a run folder (docs/formats.md, "Run folder").

Independent references: the run folder is read back with the io readers (strict) and
``metrics.json`` is checked against its JSON Schema with jsonschema; the GNSS fixes the run used
are compared with pynmeagps' decoding of the simulator's NMEA text; the checkpoint errors are
recomputed here from the solution and reference files with pymap3d; the log-file run is compared
with the in-process simulated run of the same scenario.
"""

import json
import math
import shutil
import tomllib
from pathlib import Path

import jsonschema
import numpy as np
import pymap3d
import pytest
from conftest import REPO_ROOT, short_log_scenario_toml
from pynmeagps import NMEAReader

from hybridnav.io.csv_formats import read_gnss_csv, read_reference_csv, read_solution_csv
from hybridnav.io.json_formats import load_schema, read_metrics
from hybridnav.runner import (
    RunError,
    apply_overrides,
    drift_table,
    load_scenario_for_run,
    run_scenario,
    simulate_scenario,
)
from hybridnav.scenario import ScenarioError, load_scenario
from hybridnav.sim.ahrs import mahony_ahrs, to_device_convention

DATA = Path(__file__).resolve().parent / "data"
SHORT = DATA / "scenario_short_run.toml"
T0 = 1339754400.0  # 2012-06-15T10:00:00Z, the short scenario's run.t0_utc
SOLUTIONS = ["mti-faithful", "mti-corrected", "inemo-corrected"]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("short_run")
    scenario, text = load_scenario_for_run(SHORT)
    result = run_scenario(scenario, out, scenario_text=text)
    return result, out


@pytest.fixture(scope="module")
def short_sim(tmp_path_factory):
    out = tmp_path_factory.mktemp("short_sim")
    files = simulate_scenario(load_scenario(SHORT), out)
    return files, out


# ------------------------------------------------------------------------------ run folder

def test_run_folder_holds_every_file_of_the_format(short_run):
    result, out = short_run
    expected = {"scenario.toml", "gnss.csv", "reference.csv", "metrics.json", "run.json",
                "imu_mti.csv", "imu_inemo.csv"} | {"solution_%s.csv" % n for n in SOLUTIONS}
    assert {p.name for p in out.iterdir()} == expected
    assert list(result.solutions) == SOLUTIONS
    # The copy is the scenario file byte for byte.
    assert (out / "scenario.toml").read_bytes() == SHORT.read_bytes()


def test_solution_files_have_one_row_per_imu_sample_after_initialisation(short_run):
    result, out = short_run
    for name in SOLUTIONS:
        table = read_solution_csv(out / ("solution_%s.csv" % name), strict=True)
        imu = name.split("-")[0]
        counts = result.stats["pipeline"][imu]["imu"][imu]
        assert len(table) == counts["processed"]
        # 50 Hz samples from the first one after convergence and initialisation to the end.
        assert np.allclose(np.diff(table["t_s"]), 0.02, atol=1e-5)
        assert table["t_s"][-1] == pytest.approx(result.t_end_s, abs=1e-5)
        # The seed's update flag: one 1 per applied update, none in the outage.
        sol_counts = result.stats["pipeline"][imu]["solutions"][name]
        assert int(table["update"].sum()) == sol_counts["used_update"]
        in_outage = (table["t_s"] >= T0 + 30.0) & (table["t_s"] < T0 + 42.0)
        assert table["update"][in_outage].sum() == 0
        assert table["update"][~in_outage].sum() > 0


def test_gnss_csv_holds_the_fixes_decoded_from_the_simulated_nmea(short_run, short_sim):
    """gnss.csv against pynmeagps' reading of the NMEA text the simulator writes (same seed)."""
    _result, out = short_run
    _files, sim_dir = short_sim
    gnss = read_gnss_csv(out / "gnss.csv", strict=True)
    gga = []
    with open(sim_dir / "gnss.nmea", "rb") as fh:
        for _raw, msg in NMEAReader(fh):
            if msg is not None and msg.msgID == "GGA":
                gga.append((float(msg.lat), float(msg.lon), float(msg.alt) + float(msg.sep)))
    assert len(gga) == len(gnss) == 47  # one fix a second, stamped 0.5 s late, over 47.26 s
    lat, lon, alt = np.array(gga).T
    assert np.allclose(gnss["lat_deg"], lat, rtol=0, atol=1e-9)
    assert np.allclose(gnss["lon_deg"], lon, rtol=0, atol=1e-9)
    assert np.allclose(gnss["alt_hae_m"], alt, rtol=0, atol=1e-6)
    # Stamped on the receiver's whole seconds.
    assert np.allclose(gnss["t_s"] - T0, np.arange(1, 48), atol=1e-6)


def test_reference_is_the_truth_at_the_imu_rate(short_run, short_sim):
    _result, out = short_run
    ref = read_reference_csv(out / "reference.csv", strict=True)
    start = load_scenario(SHORT).trajectory.start
    assert ref["lat_deg"][0] == pytest.approx(start.lat_deg, abs=1e-10)
    assert ref["lon_deg"][0] == pytest.approx(start.lon_deg, abs=1e-10)
    assert np.allclose(np.diff(ref["t_s"]), 0.02, atol=1e-5)
    # hybridnav sim writes the same reference file.
    _files, sim_dir = short_sim
    assert (sim_dir / "reference.csv").read_bytes() == (out / "reference.csv").read_bytes()


def test_metrics_json_validates_against_its_schema(short_run):
    result, out = short_run
    document = json.loads((out / "metrics.json").read_text())
    jsonschema.validate(document, load_schema("metrics"))
    assert read_metrics(out / "metrics.json")["checkpoints"] == result.metrics["checkpoints"]
    assert set(document["summary"]) == set(SOLUTIONS)
    got = {(c["imu"], c["t_into_outage_s"]) for c in document["checkpoints"]}
    assert got == {(n, t) for n in SOLUTIONS for t in (4.0, 8.0)}
    assert all(c["outage_start_s"] == T0 + 30.0 and c["outage_index"] == 0 for c in document["checkpoints"])


def test_checkpoint_errors_agree_with_pymap3d_on_the_written_files(short_run):
    """Recompute each checkpoint from solution_*.csv and reference.csv with pymap3d."""
    result, out = short_run
    ref = read_reference_csv(out / "reference.csv")
    for cp in result.metrics["checkpoints"]:
        sol = read_solution_csv(out / ("solution_%s.csv" % cp["imu"]))
        t = cp["outage_start_s"] + cp["t_into_outage_s"]
        i = int(np.argmin(np.abs(ref["t_s"] - t)))
        j = int(np.argmin(np.abs(sol["t_s"] - ref["t_s"][i])))
        assert sol["t_s"][j] == pytest.approx(ref["t_s"][i], abs=1e-4)  # same 50 Hz grid
        n, e, d = pymap3d.geodetic2ned(sol["lat_deg"][j], sol["lon_deg"][j], sol["alt_hae_m"][j],
                                       ref["lat_deg"][i], ref["lon_deg"][i], ref["alt_hae_m"][i])
        psi = math.atan2(ref["vel_east_mps"][i], ref["vel_north_mps"][i])
        assert cp["horizontal_m"] == pytest.approx(math.hypot(n, e), abs=1e-4)
        assert cp["along_track_m"] == pytest.approx(n * math.cos(psi) + e * math.sin(psi), abs=1e-4)
        assert cp["cross_track_m"] == pytest.approx(-n * math.sin(psi) + e * math.cos(psi), abs=1e-4)
        assert cp["vertical_m"] == pytest.approx(-d, abs=1e-4)


def test_run_json_records_the_time_base_windows_and_counts(short_run):
    result, out = short_run
    info = json.loads((out / "run.json").read_text())
    assert info["format"] == "hybridnav-run" and info["version"] == 2
    assert info["t0_s"] == T0
    assert info["outages"] == [{"start_s": T0 + 30.0, "end_s": T0 + 42.0, "kind": "outage"}]
    assert info["solutions"] == SOLUTIONS
    assert info["imu_files"] == {"mti": "imu_mti.csv", "inemo": "imu_inemo.csv"}
    # 47 fixes, 12 of them measured inside the outage [30, 42) s (measurement = stamp - 0.5 s).
    fixes = info["stats"]["pipeline"]["mti"]["fixes"]
    assert fixes["received"] == 47 and fixes["outage"] == 12
    assert info["stats"]["nmea"]["rejected"] == {}
    assert info["stats"]["nmea"]["decoded"] == {"RMC": 47, "GGA": 47}
    jsonschema.validate(info, load_schema("run"))
    # The report side reads it back.
    from hybridnav.report.run_data import read_run_info

    assert read_run_info(out / "run.json")["t0_s"] == T0


def test_drift_table_rows_match_metrics(short_run):
    result, _out = short_run
    header, rows = drift_table(result)
    assert header[2:4] == ["+4 s along/cross/horiz [m]", "+8 s along/cross/horiz [m]"]
    assert [r[0] for r in rows] == SOLUTIONS
    cp = [c for c in result.metrics["checkpoints"] if c["imu"] == "mti-corrected" and c["t_into_outage_s"] == 8.0][0]
    row = rows[1]
    assert row[3] == "%+.2f / %+.2f / %.2f" % (cp["along_track_m"], cp["cross_track_m"], cp["horizontal_m"])
    assert row[1] == "outage 1 at 30.0 s for 12.0 s"


# ------------------------------------------------------------------------------ logs = simulation

def _log_scenario(folder, data_dir="."):
    text = short_log_scenario_toml("from_logs", (("mti", ("faithful", "corrected")), ("inemo", ("corrected",))),
                                   data_dir=data_dir)
    path = Path(folder) / "logs.toml"
    path.write_text(text)
    return path


def test_a_run_on_the_simulated_logs_gives_the_in_process_solutions(short_run, short_sim, tmp_path):
    """hybridnav sim's files through the log readers: the same solutions within CSV rounding."""
    result, out = short_run
    _files, sim_dir = short_sim
    path = _log_scenario(sim_dir)
    logs = run_scenario(load_scenario(path), tmp_path / "run")
    assert list(logs.solutions) == SOLUTIONS
    assert not logs.scenario.simulated and logs.t0_s == pytest.approx(T0, abs=1e-6)
    for name in SOLUTIONS:
        a = read_solution_csv(out / ("solution_%s.csv" % name))
        b = read_solution_csv(tmp_path / "run" / ("solution_%s.csv" % name))
        assert len(a) == len(b)
        assert np.allclose(a["t_s"], b["t_s"], rtol=0, atol=2e-6)
        assert np.array_equal(a["update"], b["update"])
        # 1e-9 deg is 0.1 mm (the IMU CSV keeps 1 um/s^2 and 1e-9 rad/s); altitude is written to
        # 0.1 mm in each solution file, so two roundings apart.
        assert np.allclose(a["lat_deg"], b["lat_deg"], rtol=0, atol=1e-9)
        assert np.allclose(a["lon_deg"], b["lon_deg"], rtol=0, atol=1e-9)
        assert np.allclose(a["alt_hae_m"], b["alt_hae_m"], rtol=0, atol=2e-4)
    for ca, cb in zip(result.metrics["checkpoints"], logs.metrics["checkpoints"]):
        assert ca["imu"] == cb["imu"] and ca["horizontal_m"] == pytest.approx(cb["horizontal_m"], abs=1e-3)
    assert logs.stats["nmea"]["decoded"] == {"RMC": 47, "GGA": 47}
    assert logs.stats["imu_csv"]["mti"]["rows"] == 2364 and logs.stats["imu_csv"]["mti"]["rejected"] == {}


def test_relative_paths_resolve_against_the_scenario_folder_and_data_dir_overrides(short_sim, tmp_path):
    _files, sim_dir = short_sim
    logs = tmp_path / "logs"
    shutil.copytree(sim_dir, logs)
    elsewhere = tmp_path / "scenarios"
    elsewhere.mkdir()
    # data_dir relative to the scenario file's folder
    path = _log_scenario(elsewhere, data_dir="../logs")
    assert load_scenario(path).resolve_path("gnss.nmea") == (logs / "gnss.nmea").resolve()
    # a wrong data_dir fails, naming the key and the file; --data-dir repairs it
    bad = _log_scenario(elsewhere, data_dir="nowhere")
    with pytest.raises(ScenarioError, match=r"imu\[0\]\.file: file not found: 'imu_mti.csv'"):
        load_scenario(bad)
    scenario = load_scenario(bad, data_dir=logs)
    assert run_scenario(scenario, tmp_path / "run").solutions


# ------------------------------------------------------------------------------ --set, events

def test_overrides_set_every_imu_or_one_and_the_copy_is_the_effective_scenario(tmp_path):
    scenario, text = load_scenario_for_run(SHORT, overrides=["imu.filter.levelling=off",
                                                             "imu[1].filter.levelling_s=5"])
    assert [imu.filter.levelling for imu in scenario.imus] == ["off", "off"]
    assert [imu.filter.levelling_s for imu in scenario.imus] == [3.0, 5.0]
    copy = tomllib.loads(text)
    assert [imu["filter"]["levelling"] for imu in copy["imu"]] == ["off", "off"]
    assert text.startswith("# Effective scenario: scenario_short_run.toml with --set imu.filter.levelling=off")
    # the copy loads back as the same scenario
    (tmp_path / "copy.toml").write_text(text)
    assert load_scenario(tmp_path / "copy.toml").model_dump() == scenario.model_dump()


@pytest.mark.parametrize("item, message", [
    ("imu.filter.levelling", "expected KEY=VALUE"),
    ("imu[5].filter.levelling=off", "imu has 2 entries, no index 5"),
    ("imu.filter.levelling_sec=3", "unknown key 'levelling_sec' (did you mean 'levelling_s'?)"),
    ("imu.rate_hz=-50", "imu[0].rate_hz: expected greater than 0 (got -50)"),
    ("~imu.filter.levelling_sec", "--set ~imu.filter.levelling_sec: the scenario has no 'levelling_sec' to remove"),
    ("~imu[5].filter", "--set ~imu[5].filter: imu has 2 entries, no index 5"),
    ("~imu.filter.levelling_s=3", "expected ~KEY with a dotted key"),
    ("~", "expected ~KEY with a dotted key"),
])
def test_bad_overrides_are_scenario_errors(item, message):
    with pytest.raises(ScenarioError) as info:
        load_scenario_for_run(SHORT, overrides=[item])
    assert message in str(info.value)
    assert str(SHORT) in str(info.value)


def test_apply_overrides_reads_toml_values():
    doc = {"imu": [{"filter": {}}, {"filter": {}}], "gnss": {}}
    apply_overrides(doc, ["gnss.gnss_delay_s=0.25", "imu.filter.models=[\"corrected\"]", "run.name=x"])
    assert doc["gnss"]["gnss_delay_s"] == 0.25 and doc["run"] == {"name": "x"}
    assert doc["imu"][1]["filter"]["models"] == ["corrected"]


def test_a_tilde_item_removes_a_key_from_every_entry_or_one():
    doc = {"imu": [{"filter": {"levelling_s": 3.0, "models": ["faithful"]}, "odometer": {"source": "vibration"}},
                   {"filter": {"levelling_s": 5.0}, "odometer": {}}], "gnss": {"gnss_delay_s": 0.5}}
    apply_overrides(doc, ["~imu.filter.levelling_s", "~imu[0].odometer", "~gnss.gnss_delay_s"])
    assert doc == {"imu": [{"filter": {"models": ["faithful"]}}, {"filter": {}, "odometer": {}}], "gnss": {}}


def test_removing_the_odometer_keys_gives_the_scenario_without_them(tmp_path):
    """scenarios/sim-wheel-speedometer.toml's own comment: three removals are the copy without the odometer."""
    path = REPO_ROOT / "scenarios" / "sim-wheel-speedometer.toml"
    removed, text = load_scenario_for_run(path, overrides=["~imu.odometer", "~imu.filter.ins15.odometer",
                                                           "~imu.filter.ins15.odometer_scale_sigma"])
    lines = [line for line in path.read_text().splitlines()
             if not line.startswith(("[imu.odometer]", 'source = "vibration"', "wheel_circumference_m",
                                     "odometer = true", "odometer_scale_sigma"))]
    (tmp_path / "copy.toml").write_text("\n".join(lines) + "\n")
    assert removed.model_dump() == load_scenario(tmp_path / "copy.toml").model_dump()
    assert removed.imus[0].odometer.source is None and not removed.imus[0].filter.ins15.odometer
    assert "--set ~imu.odometer" in text.splitlines()[0]


def test_levelling_off_changes_the_solutions(short_run, tmp_path):
    result, _out = short_run
    overrides = ["imu.filter.levelling=off"]
    scenario, text = load_scenario_for_run(SHORT, overrides=overrides)
    off = run_scenario(scenario, tmp_path, scenario_text=text, overrides=overrides)
    a = result.solutions["mti-corrected"]
    b = off.solutions["mti-corrected"]
    # levelled: roll and pitch held constant after the window; off: the AHRS angles pass through
    held = a["t_s"] > T0 + 4.0 + 3.0 + 0.1
    assert np.ptp(a["roll_deg"][held]) < 1e-9
    assert np.ptp(b["roll_deg"][held]) > 0.1
    assert json.loads((tmp_path / "run.json").read_text())["settings"]["overrides"] == ["imu.filter.levelling=off"]


def test_an_event_for_one_imu_switches_only_its_filters(tmp_path):
    text = SHORT.read_text() + '\n[[event]]\nt_s = 20.0\naction = "updates_off"\nimu = "inemo"\n'
    path = tmp_path / "event.toml"
    path.write_text(text)
    result = run_scenario(load_scenario(path), tmp_path / "run")
    inemo = result.stats["pipeline"]["inemo"]["solutions"]["inemo-corrected"]
    mti = result.stats["pipeline"]["mti"]["solutions"]["mti-corrected"]
    # inemo: fixes measured in [20, 30) s are refused as updates_off (10), then the outage;
    # fixes after the outage too, since the switch stays off.
    assert inemo["updates_off"] == 10 + 5 and inemo["used_update"] == 30 - 15
    assert "updates_off" not in mti and mti["used_update"] == 30
    table = read_solution_csv(tmp_path / "run" / "solution_inemo-corrected.csv")
    assert table["update"][table["t_s"] > T0 + 20.1].sum() == 0


# ------------------------------------------------------------------------------ bad input

def test_an_outage_outside_the_run_is_an_error_naming_the_key(tmp_path):
    path = tmp_path / "late.toml"
    path.write_text(SHORT.read_text().replace("end_s = 42.0", "end_s = 400.0"))
    with pytest.raises(ScenarioError) as info:
        run_scenario(load_scenario(path), tmp_path / "run")
    assert "outage[0].end_s: 400.0 is after the end of the run (47.260 s)" in str(info.value)
    assert str(path) in str(info.value)


def _write_imu_csv_with(sim_dir, folder, edit):
    """Copy the simulated logs into ``folder``, editing the mti IMU CSV's lines with ``edit``."""
    shutil.copytree(sim_dir, folder)
    lines = (folder / "imu_mti.csv").read_text().splitlines()
    edit(lines)
    (folder / "imu_mti.csv").write_text("\n".join(lines) + "\n")
    return _log_scenario(folder)


def test_nan_and_backwards_samples_in_an_imu_log_are_counted_and_reported(short_sim, tmp_path):
    """The reader names its non-finite lines; the data-quality policy names those, the NaN AHRS angle
    the seed's filter would use and the sample going back in time, each dropped (one sample each)."""
    _files, sim_dir = short_sim

    def edit(lines):
        header = lines[0].split(",")
        for line_no in (600, 601):  # NaN specific force: rejected by the reader
            fields = lines[line_no - 1].split(",")
            fields[header.index("acc_x_mps2")] = "nan"
            lines[line_no - 1] = ",".join(fields)
        fields = lines[700 - 1].split(",")  # NaN roll (optional column): dropped by the policy
        fields[header.index("roll_rad")] = "nan"
        lines[700 - 1] = ",".join(fields)
        fields = lines[900 - 1].split(",")  # time going backwards
        fields[0] = "%.6f" % (float(fields[0]) - 5.0)
        lines[900 - 1] = ",".join(fields)

    path = _write_imu_csv_with(sim_dir, tmp_path / "logs", edit)
    n_rows = len((tmp_path / "logs" / "imu_mti.csv").read_text().splitlines()) - 1
    result = run_scenario(load_scenario(path), tmp_path / "run")
    rep = result.stats["imu_csv"]["mti"]
    assert rep["rejected"] == {"non_finite": 2}
    assert [(r["line"], r["reason"]) for r in rep["first_rejected"]] == [(600, "non_finite"), (601, "non_finite")]
    dq = result.stats["data_quality"]["mti"]
    assert dq["rules"]["nonfinite"] == {"action": "drop", "count": 3, "first_lines": [600, 601, 700]}
    assert dq["rules"]["time_backward"] == {"action": "drop", "count": 1, "first_lines": [900]}
    assert dq["rows_in"] == n_rows and dq["rows_used"] == n_rows - 4
    assert result.stats["pipeline"]["mti"]["imu"]["mti"]["rejected_nonfinite"] == 0  # none reached the filters
    lines = result.rejection_lines()
    assert any("imu mti:" in l and "2 non finite (lines 600, 601)" in l for l in lines), lines
    lines = result.data_quality_lines()
    assert "imu mti: nonfinite: 3 sample(s), action drop (first lines 600, 601, 700)" in lines, lines
    assert "imu mti: time_backward: 1 sample(s), action drop (first lines 900)" in lines, lines
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["stats"]["data_quality"]["mti"]["rules"]["nonfinite"]["first_lines"] == [600, 601, 700]
    # 4 of 2,364 rows (0.17 %) dropped: above the default warn_fraction of 0.1 %
    assert len(info["warnings"]) == 1 and "4 of %d samples dropped" % n_rows in info["warnings"][0]
    # the run went on: the solutions cover the log
    assert len(result.solutions["mti-corrected"]["t_s"]) > 2000


def test_an_imu_log_without_ahrs_angles_gets_ours_or_is_an_error_when_the_device_is_asked(short_sim, tmp_path):
    """Without roll/pitch/yaw columns the seed's filter runs on the angles of our AHRS (Mahony on the
    log's rates, specific force and magnetometer), marked in run.json; ``ahrs = "device"`` refuses
    the file instead, naming it."""
    _files, sim_dir = short_sim

    def edit(lines):
        header = lines[0].split(",")
        keep = [i for i, n in enumerate(header) if n not in ("roll_rad", "pitch_rad", "yaw_rad")]
        lines[:] = [",".join(line.split(",")[i] for i in keep) for line in lines]

    path = _write_imu_csv_with(sim_dir, tmp_path / "logs", edit)
    device = path.with_name("device.toml")
    device.write_text(path.read_text().replace('file = "imu_mti.csv"\n', 'file = "imu_mti.csv"\nahrs = "device"\n'))
    with pytest.raises(RunError, match=r"imu\[0\]\.file: .*imu_mti\.csv: ahrs = 'device' but the file has no "
                                       r"roll_rad, pitch_rad, yaw_rad"):
        run_scenario(load_scenario(device), tmp_path / "refused")
    assert not (tmp_path / "refused" / "solution_mti-corrected.csv").exists()
    computed = run_scenario(load_scenario(path), tmp_path / "run")

    def our_angles(lines):
        # the reference log: the mti's angle columns replaced by a Mahony AHRS (sim.ahrs.mahony_ahrs, the
        # batch form of the filter) on the log's own rates, specific force and field with the computed
        # AHRS's default gains (kp 1 rad/s, ki 0.01 rad/s^2), in the log's NWU convention
        header = lines[0].split(",")
        rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
        cols = {n: i for i, n in enumerate(header)}
        gyro, acc, mag = (rows[:, [cols[prefix + axis + unit] for axis in ("x", "y", "z")]]
                          for prefix, unit in (("gyro_", "_radps"), ("acc_", "_mps2"), ("mag_", "_ut")))
        rate_hz = 1.0 / float(np.median(np.diff(rows[:, cols["t_s"]])))
        angles = to_device_convention(*mahony_ahrs(gyro, acc, mag, rate_hz, 1.0, 0.01), "nwu")
        for k in range(1, len(lines)):  # only the three angle fields change
            fields = lines[k].split(",")
            for name, values in zip(("roll_rad", "pitch_rad", "yaw_rad"), angles):
                fields[cols[name]] = "%.10g" % values[k - 1]
            lines[k] = ",".join(fields)

    reference = run_scenario(load_scenario(_write_imu_csv_with(sim_dir, tmp_path / "mahony_logs", our_angles)),
                             tmp_path / "device_run")
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["settings"]["ahrs_computed"] == {"mti": True, "inemo": False}
    assert any("imu mti: AHRS angles computed by our AHRS" in n for n in info["notes"])
    # our AHRS on the log is the Mahony filter of the reference log: the same solutions
    for name in ("mti-faithful", "mti-corrected"):
        for key in ("horizontal_rms_m", "horizontal_max_m"):
            ours = computed.metrics["summary"][name][key]
            theirs = reference.metrics["summary"][name][key]
            assert ours == pytest.approx(theirs, abs=1e-4), (name, key)
    # the inemo log kept its angles: its solution is the device run's, byte for byte
    assert (tmp_path / "run" / "solution_inemo-corrected.csv").read_bytes() == (
        tmp_path / "device_run" / "solution_inemo-corrected.csv").read_bytes()


def test_a_malformed_imu_log_header_is_an_error_naming_file_and_line(short_sim, tmp_path):
    _files, sim_dir = short_sim

    def edit(lines):
        lines[0] = lines[0].replace("acc_x_mps2", "acc_x")

    path = _write_imu_csv_with(sim_dir, tmp_path / "logs", edit)
    with pytest.raises(RunError) as info:
        run_scenario(load_scenario(path), tmp_path / "run")
    assert "imu[0].file:" in str(info.value) and "imu_mti.csv:1" in str(info.value)


def test_simulate_needs_a_trajectory(short_sim, tmp_path):
    _files, sim_dir = short_sim
    with pytest.raises(ScenarioError, match="nothing to simulate"):
        simulate_scenario(load_scenario(_log_scenario(sim_dir)), tmp_path)


def test_run_json_schema_is_valid_and_accepts_the_documented_example():
    import re

    jsonschema.Draft202012Validator.check_schema(load_schema("run"))
    text = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text(encoding="utf-8")
    blocks = [json.loads(b) for b in re.findall(r"```json\n(.*?)```", text, flags=re.S)]
    example = [b for b in blocks if b.get("format") == "hybridnav-run"]
    assert len(example) == 1
    jsonschema.validate(example[0], load_schema("run"))
    bad = dict(example[0], outages=[{"start_s": "noon"}])
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, load_schema("run"))


def test_a_latency_the_pipeline_does_not_undo_is_noted(tmp_path):
    path = tmp_path / "delay.toml"
    path.write_text(SHORT.read_text().replace("gnss_delay_s = 0.5\n", ""))
    result = run_scenario(load_scenario(path), tmp_path / "run")
    assert load_scenario(path).gnss.gnss_delay_s == 0.0  # the default: time-tagged logs
    assert any("gnss.latency_s = 0.5 s but gnss.gnss_delay_s = 0 s" in n for n in result.notes), result.notes
    assert json.loads((tmp_path / "run" / "run.json").read_text())["notes"] == result.notes


def test_a_generic_imu_log_gives_the_same_run_folder_in_any_chunking(short_sim, tmp_path, monkeypatch):
    """The seed's pipeline reads its IMU CSVs in chunks: the run folder does not depend on their size."""
    from hybridnav.runner import sources

    _files, sim_dir = short_sim
    path = _log_scenario(sim_dir)
    folders = {}
    for rows in (10 ** 7, 97):
        monkeypatch.setattr(sources, "CHUNK_ROWS", rows)
        res = run_scenario(load_scenario(path), tmp_path / str(rows))
        folders[rows] = res
    a, b = tmp_path / str(10 ** 7), tmp_path / "97"
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir()) and "metrics.json" in names
    for name in names:
        if name == "run.json":
            ra, rb = (json.loads((d / name).read_text()) for d in (a, b))
            ra.pop("elapsed_s"), rb.pop("elapsed_s")
            assert ra == rb
        else:
            assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # the whole log was read: every accepted row of each IMU CSV became a sample
    for imu, rep in folders[97].stats["imu_csv"].items():
        assert rep["accepted"] > 1000 and rep == folders[10 ** 7].stats["imu_csv"][imu]
