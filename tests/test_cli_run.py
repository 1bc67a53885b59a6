"""``hybridnav sim`` and ``hybridnav run`` end to end (typer's CliRunner), on a short scenario,
on the bundled thesis route, and on the bad inputs of the seed-filter issue.

The thesis route is run once (module fixture, about 6 s); its checks are physical: small error
while GNSS updates are on, drift growing through dead reckoning, the faithful and corrected
models giving different solutions, and the printed table matching metrics.json.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hybridnav.cli import app
from hybridnav.io.csv_formats import read_reference_csv, read_solution_csv
from hybridnav.io.run_folder import reference_file, solution_file
from hybridnav.scenario import load_scenario

REPO_ROOT = Path(__file__).resolve().parents[1]
SHORT = Path(__file__).resolve().parent / "data" / "scenario_short_run.toml"
BUNDLED = REPO_ROOT / "src" / "hybridnav" / "data" / "scenarios"
THESIS = BUNDLED / "thesis-route.toml"
FOUR = ["mti-faithful", "mti-corrected", "inemo-faithful", "inemo-corrected"]

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


# ------------------------------------------------------------------------------ bundled scenarios

@pytest.mark.parametrize("path", sorted(BUNDLED.glob("*.toml")), ids=lambda p: p.name)
def test_every_bundled_scenario_validates(path):
    result = run("scenario", "check", path)
    assert result.exit_code == 0, result.output
    assert "valid" in result.stdout


def test_the_repository_scenarios_folder_is_the_package_data():
    link = REPO_ROOT / "scenarios"
    assert link.is_symlink() and link.resolve() == BUNDLED.resolve()
    assert (link / "thesis-route.toml").read_bytes() == THESIS.read_bytes()


def test_the_thesis_route_is_the_seeds_test():
    """THESIS.md section 6: ~540 m rectangle, 90-97 s a lap, ~35 km/h cruise; 1 Hz GPS, 0.5 s
    latency; 50 Hz IMUs, MTi and iNemo, faithful and corrected; updates off on a straight."""
    from hybridnav.sim.trajectory import build_trajectory

    scenario = load_scenario(THESIS)
    traj = build_trajectory(scenario.trajectory.start.model_dump(), scenario.trajectory.segment_dicts(),
                            rate_hz=scenario.trajectory.rate_hz)
    assert scenario.solution_names() == FOUR
    assert [imu.preset for imu in scenario.imus] == ["mti", "inemo"]
    assert all(imu.rate_hz == 50.0 for imu in scenario.imus)
    assert scenario.gnss.rate_hz == 1.0 and scenario.gnss.latency_s == 0.5 and scenario.gnss.gnss_delay_s == 0.5
    assert scenario.run.t0_utc.year == 2012
    assert traj.speed_mps.max() == pytest.approx(35.0 / 3.6, abs=0.05)
    t = traj.t_s
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (traj.speed_mps[1:] + traj.speed_mps[:-1]) * np.diff(t))])
    # laps: between the first and second passes of the start point's heading change (corner 4)
    ends = traj.segment_end_s
    lap1 = (ends[16] - ends[0], np.interp(ends[16], t, dist))
    lap2 = (ends[32] - ends[16], np.interp(ends[32], t, dist) - np.interp(ends[16], t, dist))
    for duration, length in (lap1, lap2):
        assert 90.0 <= duration <= 97.0
        assert 530.0 <= length <= 550.0
    # dead reckoning starts on a straight (no turn rate) and ends before the run does
    off = [e.t_s for e in scenario.events if e.action == "updates_off"][0]
    on = [e.t_s for e in scenario.events if e.action == "updates_on"][0]
    k = int(np.searchsorted(t, off))
    assert abs(np.gradient(traj.yaw_unwrapped_rad, t)[k]) < 1e-9
    assert off > traj.duration_s / 2 - 20 and off + 30.0 < on < traj.duration_s


# ------------------------------------------------------------------------------ thesis route

@pytest.fixture(scope="module")
def thesis_run(tmp_path_factory):
    """The one run of the thesis route: ``hybridnav demo`` (= ``hybridnav run`` of the bundled
    scenario, then the report and the exports of its run folder)."""
    out = tmp_path_factory.mktemp("thesis") / "demo"
    result = run("demo", "--out", out)
    return result, out


def test_demo_runs_the_bundled_thesis_route_and_writes_report_and_exports(thesis_run):
    result, out = thesis_run
    assert result.exit_code == 0, result.output
    assert (out / "scenario.toml").read_bytes() == THESIS.read_bytes()
    report = out / "report" / "report.html"
    assert report.is_file() and (out / "report" / "map.html").is_file()
    assert "report: %s" % report in result.stdout
    assert len(list((out / "report").glob("*.png"))) >= 5
    for name in ("tracks.gpx", "tracks.kml", "tracks.geojson"):
        assert (out / name).is_file(), name
    # The demo's exports are the drawn tracks: no TSV copies of its CSVs, no per-sample points
    # (both are `hybridnav export`'s), and one plotly.js in the folder (map.html's).
    assert not list(out.glob("*.tsv")) and not (out / "points.geojson").exists()
    features = json.loads((out / "tracks.geojson").read_text())["features"]
    assert {f["geometry"]["type"] for f in features if f["properties"]["kind"] != "marker"} == {"LineString"}
    marker = b"Plotly.register"  # once per embedded plotly.js bundle
    assert sum(p.read_bytes().count(marker) > 0 for p in out.rglob("*.html")) == 1


def test_thesis_route_writes_the_four_solutions_and_prints_the_table(thesis_run):
    result, out = thesis_run
    assert result.exit_code == 0, result.output
    for name in FOUR:
        assert solution_file(out, name, compressed=True).is_file()  # the thesis route: [output] compress
        assert name in result.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    for cp in metrics["checkpoints"]:
        cell = "%+.2f / %+.2f / %.2f" % (cp["along_track_m"], cp["cross_track_m"], cp["horizontal_m"])
        assert cell in result.stdout
    assert "updates off 1 at 122.0 s for 86.5 s" in result.stdout


def test_thesis_route_errors_are_small_with_updates_and_grow_in_dead_reckoning(thesis_run):
    _result, out = thesis_run
    ref = read_reference_csv(reference_file(out))
    metrics = json.loads((out / "metrics.json").read_text())
    t0 = json.loads((out / "run.json").read_text())["t0_s"]
    for name in FOUR:
        sol = read_solution_csv(solution_file(out, name))
        i = np.searchsorted(ref["t_s"], sol["t_s"] - 1e-4)
        dn = (sol["lat_deg"] - ref["lat_deg"][i]) * 111_000.0
        de = (sol["lon_deg"] - ref["lon_deg"][i]) * 88_000.0
        err = np.hypot(dn, de)
        updates = (sol["t_s"] > t0 + 40.0) & (sol["t_s"] < t0 + 122.0)
        assert np.sqrt(np.mean(err[updates] ** 2)) < 3.0, name  # GNSS error 1 m per axis (0.3 m white)
        cps = sorted((c for c in metrics["checkpoints"] if c["imu"] == name), key=lambda c: c["t_into_outage_s"])
        h = [c["horizontal_m"] for c in cps]
        assert [c["t_into_outage_s"] for c in cps] == [10.0, 20.0, 30.0]
        if name.endswith("faithful"):
            assert h[0] < h[1] < h[2], (name, h)  # the seed's filter: 3.2-3.6, 7.0-7.6, 7.3-13.0 m
        # over the 86.5 s of dead reckoning the error grows well past the GNSS-aided one (the corrected
        # model's 1-9 m at 30 s too, which a corner can take back down between checkpoints)
        dr = (sol["t_s"] > t0 + 122.0) & (sol["t_s"] < t0 + 208.5)
        grown = err[dr].max()
        assert h[0] < grown and grown > 5.0 * np.sqrt(np.mean(err[updates] ** 2)), (name, h, grown)
        # updates back on at 208.5 s: the error comes back down near the end
        late = sol["t_s"] > t0 + 216.0
        assert err[late].max() < 0.5 * grown


def test_thesis_route_faithful_and_corrected_differ(thesis_run):
    _result, out = thesis_run
    for imu in ("mti", "inemo"):
        a = read_solution_csv(solution_file(out, imu + "-faithful"))
        b = read_solution_csv(solution_file(out, imu + "-corrected"))
        assert np.array_equal(a["t_s"], b["t_s"])
        # the vertical channels differ by their gravity (9.81 m/s^2 against normal gravity) and Coriolis
        # terms: found 0.87 m (MTi) and 0.48 m (iNemo) at most, in dead reckoning
        assert np.max(np.abs(a["alt_hae_m"] - b["alt_hae_m"])) > 0.25
        assert np.max(np.abs(a["lat_deg"] - b["lat_deg"])) * 111_000.0 > 0.01


# ------------------------------------------------------------------------------ short scenario

def test_sim_then_run_on_the_short_scenario(tmp_path):
    sim = run("sim", SHORT, "--out", tmp_path / "sim")
    assert sim.exit_code == 0, sim.output
    names = {Path(line).name for line in sim.stdout.split()}
    assert names == {"imu_mti.csv", "imu_inemo.csv", "gnss.nmea", "reference.csv"}
    result = run("run", SHORT, "--out", tmp_path / "run")
    assert result.exit_code == 0, result.output
    for name in ("mti-faithful", "mti-corrected", "inemo-corrected"):
        assert name in result.stdout
    assert "run folder:" in result.stderr


def test_run_with_set_levelling_off(tmp_path):
    result = run("run", SHORT, "--out", tmp_path, "--set", "imu.filter.levelling=off")
    assert result.exit_code == 0, result.output
    copy = load_scenario(tmp_path / "scenario.toml", check_files=False)
    assert [imu.filter.levelling for imu in copy.imus] == ["off", "off"]
    assert json.loads((tmp_path / "run.json").read_text())["settings"]["overrides"] == ["imu.filter.levelling=off"]


# ------------------------------------------------------------------------------ bad input

def _bad(tmp_path, old, new):
    path = tmp_path / "bad.toml"
    text = SHORT.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old, new, message", [
    ("levelling_s = 3.0", "levelling_sec = 3.0",
     "imu[0].filter.levelling_sec: unknown key 'levelling_sec' (did you mean 'levelling_s'?)"),
    ('preset = "mti"\nrate_hz = 50.0', 'preset = "mti"\nrate_hz = -50.0',
     "imu[0].rate_hz: expected greater than 0 (got -50.0)"),
    ("end_s = 42.0", "end_s = 400.0", "outage[0].end_s: 400.0 is after the end of the run (47.260 s)"),
])
def test_bad_scenarios_exit_2_naming_file_and_key(tmp_path, old, new, message):
    path = _bad(tmp_path, old, new)
    for command in ("run", "sim"):
        result = run(command, path, "--out", tmp_path / "out")
        assert result.exit_code == 2, result.output
        assert message in result.stderr
        assert str(path) in result.stderr
        assert "Traceback" not in result.output


def _logs(tmp_path):
    sim = run("sim", SHORT, "--out", tmp_path / "logs")
    assert sim.exit_code == 0, sim.output
    scenario = tmp_path / "logs" / "logs.toml"
    scenario.write_text("""
[run]
name = "from_logs"
[[imu]]
name = "mti"
file = "imu_mti.csv"
euler_convention = "nwu"
  [imu.filter]
  convergence_s = 4.0
  levelling_s = 3.0
[gnss]
source = "file"
file = "gnss.nmea"
gnss_delay_s = 0.5
[evaluation]
reference = "reference.csv"
""")
    return scenario


def test_a_missing_log_file_exits_2_naming_key_and_file(tmp_path):
    scenario = _logs(tmp_path)
    (tmp_path / "logs" / "gnss.nmea").unlink()
    result = run("run", scenario, "--out", tmp_path / "out")
    assert result.exit_code == 2
    assert "gnss.file: file not found: 'gnss.nmea'" in result.stderr and str(scenario) in result.stderr


def test_data_dir_option_points_at_the_logs(tmp_path):
    scenario = _logs(tmp_path)
    moved = tmp_path / "elsewhere"
    shutil.move(str(tmp_path / "logs"), str(moved))
    result = run("run", moved / "logs.toml", "--out", tmp_path / "out", "--data-dir", moved)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "out" / "solution_mti-corrected.csv").is_file()
    assert scenario.name == "logs.toml"


def test_nan_samples_and_time_backwards_are_counted_and_printed(tmp_path):
    scenario = _logs(tmp_path)
    imu = tmp_path / "logs" / "imu_mti.csv"
    lines = imu.read_text().splitlines()
    fields = lines[499].split(",")
    fields[1] = "nan"  # acc_x_mps2 on line 500
    lines[499] = ",".join(fields)
    fields = lines[799].split(",")
    fields[0] = "%.6f" % (float(fields[0]) - 1.0)  # line 800 goes back 1 s
    lines[799] = ",".join(fields)
    imu.write_text("\n".join(lines) + "\n")
    result = run("run", scenario, "--out", tmp_path / "out")
    assert result.exit_code == 0, result.output
    assert "rejected: imu mti:" in result.stderr
    assert "1 non finite (lines 500)" in result.stderr  # the reader's rejection
    # the time rule is the run's data-quality policy (the reader keeps the row)
    assert "data quality: imu mti: nonfinite: 1 sample(s), action drop (first lines 500)" in result.stderr
    assert "data quality: imu mti: time_backward: 1 sample(s), action drop (first lines 800)" in result.stderr
    info = json.loads((tmp_path / "out" / "run.json").read_text())
    assert info["stats"]["imu_csv"]["mti"]["rejected"] == {"non_finite": 1}
    assert info["stats"]["data_quality"]["mti"]["rules"]["time_backward"]["first_lines"] == [800]


def test_a_malformed_set_exits_2(tmp_path):
    result = run("run", SHORT, "--out", tmp_path, "--set", "levelling")
    assert result.exit_code == 2
    assert "expected KEY=VALUE" in result.stderr


def test_run_folder_from_the_scenarios_output_dir(tmp_path):
    path = tmp_path / "with_dir.toml"
    path.write_text(SHORT.read_text() + '\n[output]\ndir = "runs/short"\n')
    result = run("run", path)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "runs" / "short" / "metrics.json").is_file()
    result = run("run", SHORT)
    assert result.exit_code == 2 and "no run folder: give --out DIR" in result.stderr


def test_scenario_outputs_list_writes_the_exports_and_the_report(tmp_path):
    """``[output] exports = [...]`` and ``report = true`` make `hybridnav run` write them."""
    import gpxpy

    src = (Path(__file__).parent / "data" / "scenario_short_run.toml").read_text()
    assert "[output]" not in src
    scenario = tmp_path / "short.toml"
    scenario.write_text(src + '\n[output]\nexports = ["gpx", "geojson"]\nreport = true\n')
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["run", str(scenario), "--out", str(out)])
    assert result.exit_code == 0, result.output
    gpx_files = sorted(out.glob("*.gpx"))
    assert gpx_files, sorted(p.name for p in out.iterdir())
    parsed = gpxpy.parse(gpx_files[0].read_text())
    assert sum(len(seg.points) for trk in parsed.tracks for seg in trk.segments) > 10
    assert sorted(out.glob("*.geojson"))
    assert (out / "report" / "report.html").is_file()
    assert not sorted(out.glob("*.kml"))  # only what was asked for


def test_scenario_outputs_list_rejects_an_unknown_format(tmp_path):
    src = (Path(__file__).parent / "data" / "scenario_short_run.toml").read_text()
    scenario = tmp_path / "short.toml"
    scenario.write_text(src + '\n[output]\nexports = ["shapefile"]\n')
    result = CliRunner().invoke(app, ["run", str(scenario), "--out", str(tmp_path / "run")])
    assert result.exit_code == 2
    assert "output.exports" in result.output and "shapefile" in result.output


def test_scenario_check_names_the_outage_schedule():
    """A scheduled-outage scenario says so (the windows need the GNSS log, so they are not counted)."""
    result = run("scenario", "check", BUNDLED / "car-drive-15s.toml")
    assert result.exit_code == 0, result.output
    assert "0 outage(s) + an outage schedule (15 s every 45 s, from 40 s after the first GNSS epoch)" in result.stdout
    plain = run("scenario", "check", THESIS)
    assert "outage schedule" not in plain.stdout
