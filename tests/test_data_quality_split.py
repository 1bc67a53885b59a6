"""``[imu.data_quality] gap_action = "split"``: at a hole in an IMU log the IMU's filters start again.

A user's files in ``tmp_path``: the simulated logs of the short scenario (``hybridnav sim``), the
IMU CSV with a 10 s hole cut out of it by hand.  Independent references: the same log cut at the
hole into two files, each run alone as its own log with the same GNSS log (the solution after the
split is the second file's run, the smoothed one of each segment each file's); the run that bridges
the hole (the rows before it); the line numbers and times of the cut; the GNSS log's fix times.
"""

import json
import shutil
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

from hybridnav.cli import app
from hybridnav.io.csv_formats import read_gnss_csv, read_solution_csv
from hybridnav.io.json_formats import load_schema
from hybridnav.runner import run_scenario, simulate_scenario
from hybridnav.scenario import load_scenario

DATA = Path(__file__).resolve().parent / "data"
SHORT = DATA / "scenario_short_run.toml"
FIRST, LAST = 1001, 1500  # the lines cut out: 500 rows, 10 s at 50 Hz
CONVERGENCE_S = 4.0
GNSS_DELAY_S = 0.5
SOLUTIONS = ("mti-faithful", "mti-corrected", "mti-ins15", "mti-ins15_smoothed")


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("split_sim")
    simulate_scenario(load_scenario(SHORT), out)
    return out


def _logs(sim_dir, folder, keep, gap_action="split"):
    """The logs in ``folder``: imu_mti.csv with the header and the lines ``keep(line_no)`` says, gnss.nmea,
    reference.csv, and a scenario running the three models on them."""
    folder = Path(folder)
    folder.mkdir(parents=True)
    for name in ("gnss.nmea", "reference.csv"):
        shutil.copy(sim_dir / name, folder / name)
    lines = (sim_dir / "imu_mti.csv").read_text().splitlines()
    kept = [lines[0]] + [line for k, line in enumerate(lines[1:], start=2) if keep(k)]
    (folder / "imu_mti.csv").write_text("\n".join(kept) + "\n")
    (folder / "logs.toml").write_text(
        '[run]\nname = "split"\n'
        '[[imu]]\nname = "mti"\nfile = "imu_mti.csv"\neuler_convention = "nwu"\nrate_hz = 50.0\n'
        'data_quality = { gap_action = "%s" }\n'
        '  [imu.filter]\n  models = ["faithful", "corrected", "ins15"]\n  convergence_s = %g\n  levelling_s = 3.0\n'
        '  [imu.filter.ins15]\n  smooth = true\n'
        '[gnss]\nsource = "file"\nfile = "gnss.nmea"\ngnss_delay_s = %g\n'
        '[evaluation]\ncheckpoints_s = [4.0]\nreference = "reference.csv"\n' % (gap_action, CONVERGENCE_S,
                                                                              GNSS_DELAY_S))
    return folder / "logs.toml", kept


def _columns(solution):
    return {k: v for k, v in solution.items() if k != "segment"}


def _same(got, want, rows):
    for name, values in _columns(want).items():
        np.testing.assert_array_equal(np.asarray(got[name])[rows], values, err_msg=name)


@pytest.fixture(scope="module")
def runs(sim_dir, tmp_path_factory):
    """The split run through the command line, the two halves run alone, the bridged run."""
    tmp = tmp_path_factory.mktemp("split_runs")
    path, lines = _logs(sim_dir, tmp / "holed", lambda k: not FIRST <= k <= LAST)
    cli = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp / "split")])
    first_half, _ = _logs(sim_dir, tmp / "first", lambda k: k < FIRST)
    second_half, _ = _logs(sim_dir, tmp / "second", lambda k: k > LAST)
    bridged, _ = _logs(sim_dir, tmp / "bridged", lambda k: not FIRST <= k <= LAST, gap_action="bridge")
    return {"cli": cli, "lines": lines, "split": tmp / "split",
            "first": run_scenario(load_scenario(first_half), tmp / "run_first").out_dir,
            "second": run_scenario(load_scenario(second_half), tmp / "run_second").out_dir,
            "bridged": run_scenario(load_scenario(bridged), tmp / "run_bridged").out_dir}


def _t(line):
    return float(line.split(",")[0])


def test_the_split_is_counted_with_its_time_and_line_in_run_json_and_on_the_terminal(runs):
    cli, lines = runs["cli"], runs["lines"]
    t_before, t_after = _t(lines[FIRST - 2]), _t(lines[FIRST - 1])  # the holed file's line FIRST follows the hole
    assert cli.exit_code == 3, cli.output  # a warning: the log was split
    info = json.loads((runs["split"] / "run.json").read_text())
    jsonschema.validate(info, load_schema("run"))
    dq = info["stats"]["data_quality"]["mti"]
    assert dq["rules"]["gap"] == {"action": "split", "count": 1, "first_lines": [FIRST]}
    assert dq["splits"] == 1
    assert dq["gaps"] == [{"start_s": t_before, "end_s": t_after, "duration_s": pytest.approx(10.02, abs=1e-6),
                           "line": FIRST, "action": "split"}]
    assert len(info["warnings"]) == 1 and "split" in info["warnings"][0] and "line %d" % FIRST in info["warnings"][0]
    solutions = info["stats"]["pipeline"]["mti"]["solutions"]
    assert solutions["mti-faithful"]["used_init"] == solutions["mti-corrected"]["used_init"] == 2
    assert [s["first_t_s"] for s in info["stats"]["ins15"]["mti"]["segments"]] == [_t(lines[1]), t_after]
    stderr = " ".join(cli.stderr.split())
    assert "gap: 1 sample(s), action split (first lines %d)" % FIRST in stderr
    assert "imu mti: log split at 1 gap(s): segment 1 from %+.3f s (line %d)" % (t_after - _t(lines[1]), FIRST) in stderr


def test_after_the_split_each_solution_is_the_run_of_the_log_after_the_hole_alone(runs):
    """Every solution file is one file, continuous in time, numbered by segment; its rows after the split
    equal those of the second half run as its own log, bit for bit, and the smoothed rows of each segment
    the smoothed solution of that half alone (the RTS pass does not cross the split)."""
    for name in SOLUTIONS:
        got = read_solution_csv(runs["split"] / ("solution_%s.csv" % name)).columns
        seg = np.asarray(got["segment"])
        assert np.all(np.diff(got["t_s"]) > 0.0) and set(seg) == {0.0, 1.0}
        assert np.all(np.diff(seg) >= 0.0)  # segment 0, then 1
        second = read_solution_csv(runs["second"] / ("solution_%s.csv" % name)).columns
        assert set(second["segment"]) == {0.0}  # split by policy, no gap in it: one segment
        _same(got, second, seg == 1.0)
        first = read_solution_csv(runs["first"] / ("solution_%s.csv" % name)).columns
        _same(got, first, seg == 0.0)


def test_the_rows_before_the_hole_are_the_bridged_run_s_and_the_filters_start_again_at_a_fix(runs):
    lines = runs["lines"]
    t_after = _t(lines[FIRST - 1])
    fixes = read_gnss_csv(runs["split"] / "gnss.csv").columns
    fix_t = np.sort(np.asarray(fixes["t_s"])) - GNSS_DELAY_S  # measurement times
    imu_t = np.array([_t(line) for line in lines[1:]])
    for name in ("mti-faithful", "mti-corrected"):
        got = read_solution_csv(runs["split"] / ("solution_%s.csv" % name)).columns
        bridged = read_solution_csv(runs["bridged"] / ("solution_%s.csv" % name)).columns
        seg = np.asarray(got["segment"])
        before = np.asarray(bridged["t_s"]) < t_after
        _same(got, {k: np.asarray(v)[before] for k, v in _columns(bridged).items()}, seg == 0.0)
        # the seed's runtime again: the convergence wait from the first sample after the hole, then the
        # first fix measured at or after its end; the first row is at the first sample at or after that fix
        t_fix = fix_t[fix_t >= t_after + CONVERGENCE_S][0]
        t_first = imu_t[imu_t >= t_fix][0]
        assert got["t_s"][seg == 1.0][0] == pytest.approx(t_first, abs=1e-6)
        assert bridged["t_s"][np.searchsorted(bridged["t_s"], t_after)] == pytest.approx(t_after, abs=1e-6)


def test_the_evaluation_does_not_count_the_restart_and_the_report_names_the_split(runs):
    """metrics.json: no reference epoch between the segments has an error (the filter had no row there),
    as before the first initialisation; the report's data-quality table names the split."""
    metrics, first, second = (json.loads((runs[k] / "metrics.json").read_text())["summary"]
                              for k in ("split", "first", "second"))
    for name in SOLUTIONS:
        # the epochs of the split run are those of its two halves run alone: none between the segments
        got, a, b = metrics[name], first[name], second[name]
        assert got["n_epochs"] == a["n_epochs"] + b["n_epochs"]
        mean_square = (a["horizontal_rms_m"] ** 2 * a["n_epochs"] + b["horizontal_rms_m"] ** 2 * b["n_epochs"])
        assert got["horizontal_rms_m"] == pytest.approx(np.sqrt(mean_square / got["n_epochs"]), rel=1e-12)
        assert got["horizontal_max_m"] == max(a["horizontal_max_m"], b["horizontal_max_m"])
    report = CliRunner().invoke(app, ["report", str(runs["split"])])
    assert report.exit_code == 0, report.output
    html = (runs["split"] / "report" / "report.html").read_text()
    assert "IMU mti: log split at 1 gap(s)" in html and "segment 1 from" in html


def test_a_segment_too_short_to_start_again_is_a_warning_naming_it(sim_dir, tmp_path):
    """The log ends 3 s after the hole, inside the seed's 4 s convergence wait: its filters have no row
    after the split, and the run says so for each (the strapdown filter, without a wait, starts again)."""
    n_lines = len((sim_dir / "imu_mti.csv").read_text().splitlines())
    path, lines = _logs(sim_dir, tmp_path / "short", lambda k: k < FIRST or k > n_lines - 150)
    result = run_scenario(load_scenario(path), tmp_path / "run")
    t_after = _t(lines[FIRST - 1])
    again = [w for w in result.warnings if "never initialised again" in w]
    assert [w.split(":")[0] for w in again] == ["mti-faithful", "mti-corrected"]
    assert all("segment 1 from %+.3f s" % (t_after - result.t0_s) in w for w in again)
    for name in ("mti-faithful", "mti-corrected"):
        assert set(result.solutions[name]["segment"]) == {0.0}
    assert set(result.solutions["mti-ins15"]["segment"]) == {0.0, 1.0}
