"""What ``hybridnav run`` prints: the drift table at every checkpoint of every dead-reckoning window
and the whole-run table (horizontal RMS and max once per solution), in full when stdout is a pipe
or a file (CliRunner captures it as one); and the progress total, known before the first sample."""

import io
import json
import re
import shutil

import pytest
from rich.console import Console
from typer.testing import CliRunner

from conftest import REPO_ROOT, shared_path
from hybridnav.cli import app, print_drift_table
from hybridnav.runner import load_scenario_for_run, run_scenario
from hybridnav.runner.sources import count_lines

SCENARIOS = REPO_ROOT / "scenarios"
BOX = re.compile(r"[│┃]")


def table_rows(lines):
    """The cells of a rich table's body and header lines (those between vertical bars)."""
    return [[c.strip() for c in BOX.split(line)[1:-1]] for line in lines if BOX.search(line)]


@pytest.fixture(scope="module")
def drive_60s(tmp_path_factory):
    """``hybridnav run`` of the real drive with three 60 s outages, stdout captured (not a terminal)."""
    out = tmp_path_factory.mktemp("car60") / "run"
    data = shared_path("gnss_imu", "drive_0708")
    result = CliRunner().invoke(app, ["run", str(SCENARIOS / "car-drive-60s.toml"), "--out", str(out),
                                      "--data-dir", str(data)])
    assert result.exit_code == 0, result.output
    return result.stdout, json.loads((out / "metrics.json").read_text())


def split_tables(stdout):
    lines = stdout.splitlines()
    (drift_at,) = [i for i, line in enumerate(lines) if ": drift in dead reckoning" in line]
    (whole_at,) = [i for i, line in enumerate(lines) if ": over the whole run" in line]
    assert drift_at < whole_at
    return lines[drift_at:whole_at], lines[whole_at:]


def test_the_60s_drift_table_is_whole_in_a_pipe(drive_60s):
    stdout, metrics = drive_60s
    assert "…" not in stdout
    drift, _whole = split_tables(stdout)
    header, *rows = table_rows(drift)
    assert header == ["solution", "dead reckoning"] + ["+%g s along/cross/horiz [m]" % c
                                                       for c in (5, 10, 15, 30, 45, 60)]
    assert [r[1] for r in rows] == ["outage 1 at 36.8 s for 60.0 s", "outage 2 at 216.8 s for 60.0 s", "outage 3 at 396.8 s for 60.0 s"]
    assert {r[0] for r in rows} == {"imu-ins15"}
    for cp in metrics["checkpoints"]:
        row = rows[cp["outage_index"]]
        cell = row[2 + [5.0, 10.0, 15.0, 30.0, 45.0, 60.0].index(cp["t_into_outage_s"])]
        assert cell == "%+.2f / %+.2f / %.2f" % (cp["along_track_m"], cp["cross_track_m"], cp["horizontal_m"])
    assert len(metrics["checkpoints"]) == 18
    assert max(len(line) for line in drift) > 160  # wider than the old fixed width: nothing cut to fit


def test_rms_and_max_are_whole_run_figures_printed_once(drive_60s):
    stdout, metrics = drive_60s
    drift, whole = split_tables(stdout)
    assert "RMS" not in "\n".join(drift) and "max" not in "\n".join(drift)
    assert "GNSS updates and dead reckoning" in whole[0]
    header, *rows = table_rows(whole)
    assert header == ["solution", "horizontal RMS [m]", "horizontal max [m]"]
    summary = metrics["summary"]["imu-ins15"]
    assert rows == [["imu-ins15", "%.2f" % summary["horizontal_rms_m"], "%.2f" % summary["horizontal_max_m"]]]
    # the whole run's worst error is at least the worst checkpoint's (it was the 60 s one of outage #0)
    assert summary["horizontal_max_m"] >= max(c["horizontal_m"] for c in metrics["checkpoints"])


def test_a_narrow_terminal_wraps_cells_instead_of_cutting_them(tmp_path):
    """On a terminal the table keeps its width but folds its cells: no ellipsis, every digit kept."""
    scenario, text = load_scenario_for_run(REPO_ROOT / "tests" / "data" / "scenario_short_run.toml")
    result = run_scenario(scenario, tmp_path, scenario_text=text)
    buffer = io.StringIO()
    print_drift_table(result, Console(file=buffer, force_terminal=True, width=60, color_system=None))
    out = buffer.getvalue()
    assert "…" not in out
    assert max(len(line) for line in out.splitlines()) <= 60
    for name, summary in result.metrics["summary"].items():  # the narrow whole-run table fits whole
        assert re.search(r"│ %s +│ +%.2f │ +%.2f │" % (name, summary["horizontal_rms_m"], summary["horizontal_max_m"]),
                         out), (name, out)
    lines = out.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("│ mti-faithful"))
    window = [BOX.split(line)[2].strip() for line in lines[first:first + 3]]  # the cell, folded
    assert " ".join(part for part in window if part) == "outage 1 at 30.0 s for 12.0 s"


# ------------------------------------------------------------------------------ progress totals

def progress_calls(scenario_path, tmp_path, data_dir=None):
    scenario, text = load_scenario_for_run(scenario_path, data_dir=data_dir)
    calls = []
    run_scenario(scenario, tmp_path, progress=lambda done, total: calls.append((done, total)), scenario_text=text)
    return calls


def test_a_generic_csv_run_knows_its_total_before_the_first_sample(tmp_path):
    csv_path = REPO_ROOT / "src" / "hybridnav" / "data" / "sample_logs" / "vendor_imu.csv"
    calls = progress_calls(SCENARIOS / "vendor-csv-ins15.toml", tmp_path)
    rows = len(csv_path.read_text().splitlines()) - 1  # the header
    assert calls[0] == (0, rows)
    assert calls[-1] == (rows, rows)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


def test_a_raw_timetag_run_knows_its_total_before_the_first_sample(tmp_path):
    data = shared_path("gnss_imu", "drive_0708")
    calls = progress_calls(SCENARIOS / "car-drive-15s.toml", tmp_path, data_dir=data)
    lines = len((data / "imu_1934.csv").read_bytes().splitlines())
    assert calls[0] == (0, lines)  # the counters' span (ms) was ten times the rows of a 100 Hz log
    assert calls[-1][0] == calls[-1][1] == lines == 54860


def test_rejected_lines_keep_the_total_a_bound(tmp_path):
    logs = tmp_path / "logs"
    shutil.copytree(REPO_ROOT / "src" / "hybridnav" / "data" / "sample_logs", logs)
    scenario = logs / "s.toml"
    scenario.write_text((SCENARIOS / "vendor-csv-ins15.toml").read_text().replace(
        'data_dir = "../sample_logs"', 'data_dir = "."'))
    lines = (logs / "vendor_imu.csv").read_text().splitlines()
    fields = lines[100].split(",")
    fields[1] = "nan"  # ax_g of line 101
    lines[100] = ",".join(fields)
    (logs / "vendor_imu.csv").write_text("\n".join(lines) + "\n")
    calls = progress_calls(scenario, tmp_path / "run")
    assert calls[0] == (0, len(lines) - 1)
    assert calls[-1][0] == len(lines) - 2  # the NaN row is rejected, the total still counts its line


@pytest.mark.parametrize("data, lines", [
    (b"", 0), (b"a", 1), (b"a\n", 1), (b"a\nb", 2), (b"a\r\nb\r\n", 2), (b"\n\n\n", 3), (b"x,y\n" * 1000, 1000),
])
@pytest.mark.parametrize("block_bytes", [1, 3, 1 << 20])
def test_count_lines_counts_every_line_whatever_the_blocks(tmp_path, data, lines, block_bytes):
    path = tmp_path / "f.csv"
    path.write_bytes(data)
    assert count_lines(path, block_bytes=block_bytes) == lines == len(data.splitlines())
