"""The TOML scenario schema: valid files load, every kind of bad input gives a clear error."""

import calendar
import copy
import json
import tomllib
from pathlib import Path

import jsonschema
import pytest
from typer.testing import CliRunner

from hybridnav.cli import app
from hybridnav.scenario import ScenarioError, load_scenario, scenario_from_dict, scenario_json_schema

DATA = Path(__file__).resolve().parent / "data"
EXAMPLE = DATA / "scenario_sim.toml"
BUNDLED = sorted((Path(__file__).resolve().parents[1] / "scenarios").glob("*.toml"))


def _doc():
    with open(EXAMPLE, "rb") as fh:
        return tomllib.load(fh)


def _errors(doc, tmp_path, name="bad.toml"):
    """Write doc back as TOML-free JSON-like dict -> validate; returns the error lines."""
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(doc, str(tmp_path / name))
    lines = str(info.value).splitlines()
    assert all(line.startswith(str(tmp_path / name) + ": ") for line in lines)
    return [line[len(str(tmp_path / name)) + 2:] for line in lines]


def _log_doc(tmp_path):
    """A log-file scenario (no trajectory) with its files in tmp_path/logs."""
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "imu.csv").write_text("t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps\n")
    (logs / "gnss.nmea").write_text("")
    return {
        "run": {"name": "drive", "data_dir": "logs"},
        "imu": [{"name": "cheap", "file": "imu.csv", "rate_hz": 100.0}],
        "gnss": {"source": "file", "file": "gnss.nmea"},
        "evaluation": {"reference": "gnss"},
    }


def test_example_loads_with_its_values():
    scn = load_scenario(EXAMPLE)
    assert scn.simulated and scn.path == EXAMPLE
    assert scn.run.t0_posix_s == calendar.timegm((2012, 6, 15, 10, 0, 0))
    assert scn.solution_names() == ["mti-faithful", "mti-corrected", "inemo-corrected"]
    assert [s.kind for s in scn.trajectory.segments] == ["wait", "accelerate", "straight", "turn", "climb", "turn", "stop"]
    assert scn.trajectory.segments[5].rate_degps == 20.0 and scn.trajectory.laps == 3
    mti, inemo = scn.imus
    assert mti.euler_convention == "nwu" and mti.lever_arm_b_m == (0.5, 0.0, -0.2)
    assert mti.filter.declination_deg == 2.7 and inemo.filter.declination_deg is None
    assert mti.filter.levelling == "roll" and inemo.filter.levelling == "roll_pitch"  # default
    assert inemo.filter.pcov_rad2 == pytest.approx(3.046e-14, rel=1e-3)  # the seed's (1e-5 deg)^2
    assert [(o.start_s, o.end_s) for o in scn.outages] == [(60.0, 120.0), (150.0, 170.0)]
    assert scn.events[0].action == "force_fix_on" and scn.events[0].imu == "inemo"
    assert scn.checkpoint_tolerance_s == 0.5
    assert scn.base_dir == DATA


@pytest.mark.parametrize("path", BUNDLED, ids=[p.name for p in BUNDLED])
def test_every_bundled_scenario_validates(path):
    load_scenario(path)


def test_json_schema_accepts_the_example_and_refuses_unknown_keys():
    schema = scenario_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    doc = _doc()
    doc["run"]["t0_utc"] = doc["run"]["t0_utc"].isoformat()  # TOML datetime -> JSON string
    jsonschema.validate(doc, schema)
    bad = copy.deepcopy(doc)
    bad["imu"][0]["filter"]["levelling_seconds"] = 3
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)
    bad = copy.deepcopy(doc)
    bad["trajectory"]["segments"][0] = {"kind": "hover", "duration_s": 3}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_unknown_key_names_its_path_and_suggests_the_right_one(tmp_path):
    doc = _doc()
    doc["imu"][1]["filter"]["levelling_sec"] = 10
    doc["gnss"]["rate_khz"] = 1
    lines = _errors(doc, tmp_path)
    assert lines[0].startswith("imu[1].filter.levelling_sec: unknown key 'levelling_sec' (did you mean 'levelling_s'?)")
    assert lines[1].startswith("gnss.rate_khz: unknown key 'rate_khz' (did you mean 'rate_hz'?); allowed keys: source, file, rate_hz")


def test_negative_rate_wrong_type_and_wrong_choice(tmp_path):
    doc = _doc()
    doc["imu"][0]["rate_hz"] = -50.0
    doc["trajectory"]["rate_hz"] = "fast"
    doc["imu"][1]["filter"]["levelling"] = "yes"
    doc["trajectory"]["segments"][2]["length_m"] = 0
    lines = _errors(doc, tmp_path)
    assert "trajectory.rate_hz: expected a valid number, unable to parse string as a number (got 'fast')" in lines
    assert "trajectory.segments[2].length_m: expected greater than 0 (got 0)" in lines
    assert "imu[0].rate_hz: expected greater than 0 (got -50.0)" in lines
    assert "imu[1].filter.levelling: expected 'off', 'roll_pitch' or 'roll' (got 'yes')" in lines
    assert len(lines) == 4  # one line per problem


def test_euler_convention_takes_enu_and_names_the_choices(tmp_path):
    doc = _log_doc(tmp_path)
    doc["imu"][0]["euler_convention"] = "enu"  # the Xsens MTi default
    assert scenario_from_dict(copy.deepcopy(doc), str(tmp_path / "s.toml")).imus[0].euler_convention == "enu"
    doc["imu"][0]["euler_convention"] = "nue"
    assert _errors(doc, tmp_path) == ["imu[0].euler_convention: expected 'ned', 'nwu' or 'enu' (got 'nue')"]


def test_cross_field_rules(tmp_path):
    doc = _doc()
    doc["outage"][1]["end_s"] = 140.0  # before its start
    doc["imu"][1]["file"] = "imu.csv"  # and a preset
    doc["trajectory"]["segments"][3]["rate_degps"] = 30.0  # and a radius
    doc["imu"][0]["filter"]["models"] = ["faithful", "faithful"]
    doc["imu"][0]["filter"]["declination_deg"] = "east"
    lines = _errors(doc, tmp_path)
    assert "outage[1]: end_s (140.0) must be greater than start_s (150.0)" in lines
    assert "trajectory.segments[3]: give exactly one of radius_m and rate_degps" in lines
    assert any(line.startswith("imu[1]: give exactly one of preset") for line in lines)
    assert any(line.startswith("imu[0].filter.models: each filter model at most once") for line in lines)
    assert "imu[0].filter.declination_deg: expected 'wmm' or a number of degrees in [-180, 180] (east positive) (got 'east')" in lines


def test_scenario_level_rules(tmp_path):
    doc = _doc()
    doc["imu"][1]["name"] = "mti"
    doc["outage"][1]["start_s"] = 100.0  # overlaps outage[0]
    doc["event"][0]["imu"] = "xsens"
    lines = _errors(doc, tmp_path)
    assert "imu[1].name: 'mti' is already the name of imu[0]" in lines
    assert any(line.startswith("outage[1].start_s: 100.0 is before the end of outage[0]") for line in lines)
    assert any(line.startswith("event[0].imu: 'xsens' is not an IMU name") for line in lines)
    doc = _doc()
    del doc["trajectory"]
    lines = _errors(doc, tmp_path)
    assert "imu[0].preset: a simulated IMU needs a [trajectory] table" in lines
    assert any(line.startswith("gnss.source: 'sim' needs a [trajectory]") for line in lines)
    assert any(line.startswith("evaluation.reference: 'sim' needs a [trajectory]") for line in lines)


def test_names_must_be_lower_case_without_dashes(tmp_path):
    doc = _doc()
    doc["imu"][0]["name"] = "MTi-1"
    lines = _errors(doc, tmp_path)
    assert lines[0].startswith("imu[0].name: String should match pattern") and "'MTi-1'" in lines[0]


def test_missing_required_keys(tmp_path):
    lines = _errors({"run": {}}, tmp_path)
    assert lines == ["run.name: missing required key", "imu: missing required key"]


def test_log_scenario_resolves_files_against_data_dir(tmp_path):
    doc = _log_doc(tmp_path)
    scn = scenario_from_dict(doc, str(tmp_path / "run.toml"))
    assert not scn.simulated
    assert scn.resolve_path(scn.imus[0].file) == tmp_path / "logs" / "imu.csv"
    assert scn.gnss.file_kind == "nmea" and scn.evaluation.reference_kind == "gnss"


def test_missing_file_names_key_and_resolved_path(tmp_path):
    doc = _log_doc(tmp_path)
    doc["imu"][0]["filter"] = {"calibration": "cal/absent.json"}
    lines = _errors(doc, tmp_path, "run.toml")
    assert len(lines) == 1
    assert lines[0].startswith("imu[0].filter.calibration: file not found: 'cal/absent.json'")
    assert str(tmp_path / "logs" / "cal" / "absent.json") in lines[0]


def test_data_dir_override(tmp_path):
    doc = _log_doc(tmp_path)
    other = tmp_path / "elsewhere"
    (tmp_path / "logs").rename(other)
    with pytest.raises(ScenarioError, match=r"imu\[0\]\.file: file not found"):
        scenario_from_dict(doc, str(tmp_path / "run.toml"))
    scn = scenario_from_dict(doc, str(tmp_path / "run.toml"), data_dir=other)
    assert scn.resolve_path("gnss.nmea") == other / "gnss.nmea"


def test_gnss_file_rules(tmp_path):
    doc = _log_doc(tmp_path)
    doc["gnss"] = {"source": "file"}
    assert any("source = 'file' needs file" in line for line in _errors(doc, tmp_path))
    doc["gnss"] = {"source": "file", "file": "gnss.sbf"}
    assert any("expected a .csv (GNSS CSV)" in line for line in _errors(doc, tmp_path))


def test_toml_syntax_error_gives_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('[run]\nname = "x"\nseed = = 3\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).startswith(str(path) + ": (top level): TOML syntax error:") and "line 3" in str(info.value)
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "absent.toml")


def test_validate_against_duration():
    scn = load_scenario(EXAMPLE)
    scn.validate_against_duration(200.0)  # both outages and the event are inside
    with pytest.raises(ScenarioError) as info:
        scn.validate_against_duration(160.0)
    lines = str(info.value).splitlines()
    assert lines == ["%s: outage[1].end_s: 170.0 is after the end of the run (160.000 s): expected an outage "
                     "inside the run" % EXAMPLE]
    with pytest.raises(ScenarioError, match=r"event\[0\]\.t_s: 95.0 is after the end"):
        scn.validate_against_duration(90.0)


def test_cli_schema_and_check(tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["scenario", "schema"])
    assert result.exit_code == 0 and json.loads(result.stdout) == scenario_json_schema()
    result = runner.invoke(app, ["scenario", "check", str(EXAMPLE)])
    assert result.exit_code == 0 and "valid" in result.stdout and "inemo-corrected" in result.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(EXAMPLE.read_text().replace('rate_hz = 50.0', 'rate_hz = -50.0', 1))
    result = runner.invoke(app, ["scenario", "check", str(bad)])
    assert result.exit_code == 2
    assert "imu[0].rate_hz: expected greater than 0 (got -50.0)" in result.output


def test_segment_dicts_expand_laps_keeping_one_leading_wait():
    scn = load_scenario(EXAMPLE)
    dicts = scn.trajectory.segment_dicts()
    kinds = [d["kind"] for d in dicts]
    assert kinds == ["wait"] + ["accelerate", "straight", "turn", "climb", "turn", "stop"] * 3
    assert dicts[3] == {"kind": "turn", "angle_deg": 90.0, "radius_m": 12.0}  # unset keys left out
    dicts[1]["speed_mps"] = 0.0
    assert dicts[7]["speed_mps"] == 9.7  # laps are copies


def test_straight_needs_exactly_one_of_length_and_duration(tmp_path):
    doc = _doc()
    doc["trajectory"]["segments"][2] = {"kind": "straight"}
    doc["trajectory"]["segments"][4] = {"kind": "straight", "length_m": 3.0, "duration_s": 1.0}
    lines = _errors(doc, tmp_path)
    assert lines == ["trajectory.segments[2]: give exactly one of length_m and duration_s",
                     "trajectory.segments[4]: give exactly one of length_m and duration_s"]


def test_scenario_plugs_into_the_simulator():
    # The contract with hybridnav.sim: the start, the segment dicts and the GNSS model values are
    # accepted as they are, and the route length feeds validate_against_duration.
    from hybridnav.sim.gnss import GnssErrorModel
    from hybridnav.sim.trajectory import build_trajectory

    scn = load_scenario(EXAMPLE)
    traj = build_trajectory(scn.trajectory.start, scn.trajectory.segment_dicts(), rate_hz=scn.trajectory.rate_hz,
                            t0_s=scn.run.t0_posix_s)
    model = GnssErrorModel(**scn.gnss.sim_model_values())
    assert model.sigma_horizontal_m == 1.0 and model.latency_s == 0.5
    duration_s = float(traj.duration_s)
    assert duration_s > 170.0  # 3 laps of this route outlast the last outage
    scn.validate_against_duration(duration_s)


def test_shape_errors_get_plain_messages(tmp_path):
    doc = _doc()
    doc["imu"][0]["lever_arm_b_m"] = [0.5, 0.0]
    doc["trajectory"]["segments"][1] = {"speed_mps": 3.0, "accel_mps2": 1.0}
    doc["run"]["t0_utc"] = 1339754400
    doc["imu"][1]["rate_hz"] = 30.0  # 100 Hz truth cannot be sampled at 30 Hz
    lines = _errors(doc, tmp_path)
    assert "imu[0].lever_arm_b_m: expected 3 numbers [x, y, z], got 2" in lines
    assert "trajectory.segments[1]: missing key 'kind' (one of accelerate, straight, turn, climb, wait, stop)" in lines
    assert any(line.startswith("run.t0_utc: expected an ISO 8601 date-time with a time zone") for line in lines)
    doc = _doc()
    doc["imu"][1]["rate_hz"] = 30.0
    assert _errors(doc, tmp_path) == [
        "imu[1].rate_hz: 30.0 must divide trajectory.rate_hz (100.0): the simulator samples the truth"]
    doc = _doc()
    doc["outage"] = doc["outage"][0]  # [outage] instead of [[outage]]
    assert _errors(doc, tmp_path) == ["outage: expected a list of tables: write each as [[outage]]"]


@pytest.mark.parametrize("keys, message", [
    ({"gyro_scale_sigma0": 0.01}, "imu[0].filter.ins15: gyro_scale_sigma0: only with scale_factors = true"),
    ({"accel_scale_rw_rths": 1e-5, "gyro_scale_sigma0": 0.01},
     "imu[0].filter.ins15: gyro_scale_sigma0, accel_scale_rw_rths: only with scale_factors = true"),
    ({"scale_factors": True, "gyro_scale_sigma0": 0.0}, "imu[0].filter.ins15.gyro_scale_sigma0: expected greater than 0"),
    ({"scale_factors": True, "accel_scale_sigma0": float("inf")}, "imu[0].filter.ins15.accel_scale_sigma0: expected a "
                                                                  "finite number"),
])
def test_the_scale_factor_figures_need_the_states_and_sane_values(tmp_path, keys, message):
    doc = _log_doc(tmp_path)
    doc["imu"][0]["filter"] = {"kind": "ins15", "ins15": keys}
    assert message in "\n".join(_errors(doc, tmp_path))


def test_the_scale_factor_figures_go_into_the_filters_noise(tmp_path):
    from hybridnav.scenario import ins15_config
    doc = _log_doc(tmp_path)
    doc["imu"][0]["filter"] = {"kind": "ins15", "ins15": dict(scale_factors=True, gyro_scale_sigma0=0.004,
                                                             accel_scale_rw_rths=2e-6)}
    noise = ins15_config(scenario_from_dict(doc, str(tmp_path / "s.toml")).imus[0].filter.ins15).noise
    assert (noise.gyro_scale_sigma0, noise.accel_scale_sigma0) == (0.004, 0.01)  # the log's default accel 1 %
    assert (noise.gyro_scale_rw_rths, noise.accel_scale_rw_rths) == (0.0, 2e-6)
