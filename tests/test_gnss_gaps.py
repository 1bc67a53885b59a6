"""GNSS gaps in the data are dead-reckoning windows (issue 11): a span of no-fix sentences in an
NMEA log (a tunnel) is a window in run.json, the drift table and metrics.json, like a scheduled
outage; a GNSS reference is called what it is; a checkpoint at a window's end, measured before the
update at the first fix after it, is marked in the printed and the report's drift tables."""

import json
import re
import shutil
from functools import reduce
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from conftest import short_log_scenario_toml
from typer.testing import CliRunner

from hybridnav.cli import app
from hybridnav.io.csv_formats import read_reference_csv, read_solution_csv
from hybridnav.report import figures
from hybridnav.report.run_data import load_run
from hybridnav.runner import drift_table, run_scenario
from hybridnav.runner.run import gnss_gap_windows, usable_fix_times
from hybridnav.scenario import load_scenario

DATA = Path(__file__).resolve().parent / "data"
T0 = 1339754400.0  # the short scenario's run.t0_utc, 10:00:00Z


def _checksummed(body):
    return "$%s*%02X" % (body, reduce(lambda a, c: a ^ ord(c), body, 0))


def _no_fix(line):
    """The same epoch as the receiver says it in a tunnel: RMC status V, GGA quality 0, no position."""
    fields = line[1:line.index("*")].split(",")
    if fields[0].endswith("RMC"):
        fields[2] = "V"
        fields[3:7] = ["", "", "", ""]
    else:
        fields[2:6] = ["", "", "", ""]
        fields[6], fields[7] = "0", "00"
    return _checksummed(",".join(fields))


@pytest.fixture(scope="module")
def tunnel_logs(tmp_path_factory):
    """The short scenario simulated, its NMEA log with no fix from 10:00:12 to 10:00:26 (stamps)."""
    folder = tmp_path_factory.mktemp("tunnel")
    assert CliRunner().invoke(app, ["sim", str(DATA / "scenario_short_run.toml"), "--out", str(folder)]).exit_code == 0
    lines = (folder / "gnss.nmea").read_text().splitlines()
    out = [(_no_fix(l) if 100012 <= int(l.split(",")[1][:6]) <= 100026 else l) for l in lines]
    (folder / "gnss.nmea").write_text("\n".join(out) + "\n")
    text = short_log_scenario_toml("tunnel")
    (folder / "tunnel.toml").write_text(text)
    (folder / "tunnel-gnss-ref.toml").write_text(text.replace('reference = "reference.csv"', 'reference = "gnss"'))
    return folder


def test_gap_windows_from_fix_times():
    t = np.array([0.0, 1.0, 2.0, 10.0, 11.0, 12.5])
    assert gnss_gap_windows(t, 20.0, 3.0) == [(2.0, 10.0), (12.5, 20.0)]
    assert gnss_gap_windows(t, 13.0, 3.0) == [(2.0, 10.0)]  # the last fix is 0.5 s before the end
    assert gnss_gap_windows(t, 20.0, 0.0) == [] and gnss_gap_windows([], 20.0, 3.0) == []
    cols = {"t_s": np.array([1.0, 2.0, 3.0, 4.0]), "lat_deg": np.array([1.0, np.nan, 1.0, 1.0]),
            "lon_deg": np.array([1.0, 1.0, 1.0, 1.0]), "fix_quality": np.array([1, 1, 0, np.nan])}
    assert usable_fix_times(cols).tolist() == [1.0, 4.0]


def test_a_tunnel_in_the_nmea_log_is_a_dead_reckoning_window(tunnel_logs, tmp_path):
    result = run_scenario(load_scenario(tunnel_logs / "tunnel.toml"), tmp_path / "run")
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    kinds = [(w["kind"], round(w["start_s"] - T0, 3), round(w["end_s"] - T0, 3)) for w in info["outages"]]
    # last fix stamped 10:00:11, next 10:00:27: measured 0.5 s earlier (gnss_delay_s)
    assert kinds == [("gnss gap", 10.5, 26.5), ("outage", 30.0, 42.0)]
    assert [w[2] for w in result.windows] == ["gnss gap", "outage"]
    # the tunnel has checkpoints like the scheduled outage (the reference is the truth here)
    tunnel = [c for c in result.metrics["checkpoints"] if c["outage_index"] == 0]
    assert sorted(c["t_into_outage_s"] for c in tunnel) == [4.0, 8.0]
    assert all(c["horizontal_m"] > 0 for c in tunnel)
    _header, rows = drift_table(result)
    assert len(rows) == 2 and "gnss gap" in rows[0][1] and "outage" not in rows[0][1]
    assert "outage" in rows[1][1]


def test_the_gap_threshold_is_a_scenario_key(tunnel_logs, tmp_path):
    scenario = load_scenario(tunnel_logs / "tunnel.toml")
    off = scenario.model_copy(update={"evaluation": scenario.evaluation.model_copy(update={"gnss_gap_s": 0.0})})
    result = run_scenario(off, tmp_path / "run")
    assert [w[2] for w in result.windows] == ["outage"]
    wide = scenario.model_copy(update={"evaluation": scenario.evaluation.model_copy(update={"gnss_gap_s": 20.0})})
    assert [w[2] for w in run_scenario(wide, tmp_path / "wide").windows] == ["outage"]


def test_a_gnss_reference_is_named_and_the_self_comparison_is_said(tunnel_logs, tmp_path):
    result = run_scenario(load_scenario(tunnel_logs / "tunnel-gnss-ref.toml"), tmp_path / "run")
    assert result.metrics["reference"] == "gnss"
    note = [n for n in result.notes if "compared with the GNSS fixes they were updated with" in n]
    assert len(note) == 1
    assert note == [n for n in json.loads((tmp_path / "run" / "run.json").read_text())["notes"] if n in note]
    # no fix inside the tunnel: its checkpoints are skipped with the reason, not invented
    skipped = [s for s in result.metrics["skipped_checkpoints"] if s["outage_index"] == 0]
    assert len(skipped) == 2 and all("no reference epoch" in s["reason"] for s in skipped)


def test_a_bad_gap_threshold_is_refused_with_its_key(tunnel_logs, tmp_path):
    path = tmp_path / "bad.toml"
    text = (tunnel_logs / "tunnel.toml").read_text().replace("[evaluation]\n", "[evaluation]\ngnss_gap_s = -1\n")
    path.write_text(text)
    for name in ("imu_mti.csv", "gnss.nmea", "reference.csv"):
        shutil.copyfile(tunnel_logs / name, tmp_path / name)
    result = CliRunner().invoke(app, ["scenario", "check", str(path)])
    assert result.exit_code == 2 and "evaluation.gnss_gap_s" in result.output


def test_the_drift_at_the_end_of_a_tunnel_is_the_one_before_its_first_fix_is_used(tunnel_logs, tmp_path):
    """Against the GNSS, the checkpoint at the tunnel's end (16 s: the first fix after it) is measured on
    the solution before that fix's update: the last row before the fix carried to it with its own
    velocity, here computed with pymap3d from the solution file, against the fix itself."""
    path = tmp_path / "end.toml"
    path.write_text((tunnel_logs / "tunnel-gnss-ref.toml").read_text().replace("checkpoints_s = [4.0, 8.0]",
                                                                             "checkpoints_s = [4.0, 8.0, 16.0]"))
    for name in ("imu_mti.csv", "gnss.nmea"):
        shutil.copyfile(tunnel_logs / name, tmp_path / name)
    result = run_scenario(load_scenario(path), tmp_path / "run")
    (end,) = [c for c in result.metrics["checkpoints"] if c["outage_index"] == 0]
    assert end["t_into_outage_s"] == 16.0 and end["before_update"] is True
    t_fix = T0 + 26.5  # the first fix after the tunnel, at its measurement time
    assert end["t_s"] == t_fix

    sol = read_solution_csv(tmp_path / "run" / "solution_mti-corrected.csv")
    ref = read_reference_csv(tmp_path / "run" / "reference.csv")
    k_ref = int(np.flatnonzero(ref["t_s"] == t_fix)[0])
    fix = (ref["lat_deg"][k_ref], ref["lon_deg"][k_ref], ref["alt_hae_m"][k_ref])
    k = int(np.searchsorted(sol["t_s"], t_fix)) - 1  # the last row before the fix
    dt = t_fix - sol["t_s"][k]
    assert 0.0 < dt <= 0.02
    prior = pymap3d.ned2geodetic(sol["vel_north_mps"][k] * dt, sol["vel_east_mps"][k] * dt,
                                 sol["vel_down_mps"][k] * dt, sol["lat_deg"][k], sol["lon_deg"][k], sol["alt_hae_m"][k])
    north, east, _down = pymap3d.geodetic2ned(*prior, *fix)
    assert end["north_m"] == pytest.approx(north, abs=2e-3) and end["east_m"] == pytest.approx(east, abs=2e-3)
    assert end["horizontal_m"] == pytest.approx(np.hypot(north, east), abs=2e-3)
    # the row at the fix has used it: its error is not the drift
    n_after, e_after, _ = pymap3d.geodetic2ned(sol["lat_deg"][k + 1], sol["lon_deg"][k + 1], sol["alt_hae_m"][k + 1], *fix)
    assert sol["t_s"][k + 1] == pytest.approx(t_fix, abs=1e-6) and sol["update"][k + 1] == 1
    assert np.hypot(north, east) > 0.5 and np.hypot(n_after, e_after) < 0.5 * np.hypot(north, east)


# ------------------------------------------------------------------ the before-update marker in the tables

BOX = re.compile(r"[│┃]")
LEGEND = "* measured on the solution just before the update at the first fix after the gap, carried over one IMU period"


class _DriftTable(HTMLParser):
    """The text of each cell of report.html's ``<table id="drift">`` (``<sup>`` text included), and
    the text of every paragraph."""

    def __init__(self):
        super().__init__()
        self.rows, self.paragraphs, self._in, self._p = [], [], False, None

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self._in = dict(attrs).get("id") == "drift"
        elif tag == "tr" and self._in:
            self.rows.append([])
        elif tag == "td" and self._in:
            self.rows[-1].append("")
        elif tag == "p":
            self._p = ""

    def handle_endtag(self, tag):
        if tag == "table":
            self._in = False
        elif tag == "p" and self._p is not None:
            self.paragraphs.append(self._p)
            self._p = None

    def handle_data(self, data):
        if self._in and self.rows and self.rows[-1]:
            self.rows[-1][-1] += data
        if self._p is not None:
            self._p += data


def _run_and_report(scenario_path, out):
    """``hybridnav run`` then ``hybridnav report`` as a user types them: (stdout, metrics, run.json, page)."""
    runner = CliRunner()
    result = runner.invoke(app, ["run", str(scenario_path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    report = runner.invoke(app, ["report", str(out)])
    assert report.exit_code == 0, report.output
    page = _DriftTable()
    page.feed((out / "report" / "report.html").read_text(encoding="utf-8"))
    return (result.stdout, json.loads((out / "metrics.json").read_text()), json.loads((out / "run.json").read_text()),
            page)


def _terminal_drift(stdout):
    """The body rows of the printed drift table and the lines after it, up to the whole-run table."""
    lines = stdout.splitlines()
    (start,) = [i for i, line in enumerate(lines) if ": drift in dead reckoning" in line]
    (stop,) = [i for i, line in enumerate(lines) if ": over the whole run" in line]
    table = [line for line in lines[start + 1:stop] if BOX.search(line)]
    after = [line for line in lines[start + 1:stop] if not BOX.search(line) and line[:1] not in "┏┡└"]
    return [[c.strip() for c in BOX.split(line)[1:-1]] for line in table][1:], after


def test_the_drift_at_a_windows_end_is_marked_in_the_terminal_and_the_report(tunnel_logs, tmp_path):
    """Checkpoints at 4, 8, 12 and 16 s: the tunnel lasts 16 s and the scheduled outage 12 s, so the
    16 s one of the tunnel and the 12 s one of the outage are at their window's end (the first fix
    after it) and only they carry the marker, in both tables, for both solutions; the legend once."""
    path = tmp_path / "marks.toml"
    text = short_log_scenario_toml("marks", (("mti", ("faithful", "corrected")),))
    path.write_text(text.replace("checkpoints_s = [4.0, 8.0]", "checkpoints_s = [4.0, 8.0, 12.0, 16.0]"))
    for name in ("imu_mti.csv", "gnss.nmea", "reference.csv"):
        shutil.copyfile(tunnel_logs / name, tmp_path / name)
    stdout, metrics, info, page = _run_and_report(path, tmp_path / "run")

    # the checkpoints at a window's end, from the windows' lengths in run.json
    lengths = [w["end_s"] - w["start_s"] for w in info["outages"]]
    assert [w["kind"] for w in info["outages"]] == ["gnss gap", "outage"] and lengths == pytest.approx([16.0, 12.0])
    at_end = {(c["imu"], c["outage_index"], c["t_into_outage_s"]) for c in metrics["checkpoints"]
              if c["t_into_outage_s"] == pytest.approx(lengths[c["outage_index"]])}
    assert at_end == {(n, k, t) for n in ("mti-faithful", "mti-corrected") for k, t in ((0, 16.0), (1, 12.0))}
    assert {(c["imu"], c["outage_index"], c["t_into_outage_s"]) for c in metrics["checkpoints"]
            if c.get("before_update")} == at_end

    # the terminal: the cell of each checkpoint, marked exactly where it is at the end; the legend once
    rows, after = _terminal_drift(stdout)
    assert len(rows) == 4
    for c in metrics["checkpoints"]:
        key = (c["imu"], c["outage_index"], c["t_into_outage_s"])
        row = next(r for r in rows if r[0] == c["imu"] and re.match(r"[a-z ]+ %d at " % (c["outage_index"] + 1), r[1]))
        cell = row[2 + [4.0, 8.0, 12.0, 16.0].index(c["t_into_outage_s"])]
        value = "%+.2f / %+.2f / %.2f" % (c["along_track_m"], c["cross_track_m"], c["horizontal_m"])
        assert cell == value + ("*" if key in at_end else ""), key
    assert sum(cell.count("*") for row in rows for cell in row) == len(at_end) == 4
    assert after == [LEGEND] and stdout.count(LEGEND) == 1

    # the report: the time of each checkpoint measured before the update has the marker; the legend once
    body = page.rows[1:]
    assert len(body) == len(metrics["checkpoints"]) == 14
    kinds = [w["kind"] for w in info["outages"]]
    assert {r[1] for r in body} == {"%s %d" % (kind, k + 1) for k, kind in enumerate(kinds)}  # named by kind
    marked = {(r[0], int(r[1].rsplit(" ", 1)[1]) - 1, float(r[2].rstrip("*"))) for r in body if r[2].endswith("*")}
    assert marked == at_end
    assert all("*" not in cell for r in body for cell in (r[:2] + r[3:]))
    assert [p for p in page.paragraphs if "measured on the solution just before the update" in p] == [LEGEND]

    # the drift figure: the labels of those checkpoints, and its axis label says what the marker means
    fig = figures.drift_bars(load_run(tmp_path / "run"))
    labels = [t.get_text() for t in fig.axes[-1].get_xticklabels()]
    assert [label for label in labels if label.endswith("*")] == ["gnss gap 1\n+16 s*", "outage 2\n+12 s*"]
    assert fig.axes[-1].get_xlabel().splitlines()[-1] == LEGEND


def test_a_run_without_a_checkpoint_at_a_windows_end_shows_no_marker(tmp_path):
    """The short simulated run (no GNSS gap; its 12 s outage checked at 4 and 8 s): no marker, no legend."""
    stdout, metrics, _info, page = _run_and_report(DATA / "scenario_short_run.toml", tmp_path / "run")
    assert metrics["checkpoints"] and not any("before_update" in c for c in metrics["checkpoints"])
    rows, after = _terminal_drift(stdout)
    assert rows and after == [] and "*" not in stdout and "measured on the solution" not in stdout
    assert len(page.rows) - 1 == len(metrics["checkpoints"])
    assert not any("*" in cell for r in page.rows for cell in r)
    assert not [p for p in page.paragraphs if "measured on the solution" in p]
    text = (tmp_path / "run" / "report" / "report.html").read_text(encoding="utf-8")
    assert "<sup>" not in text
    labels = [t.get_text() for t in figures.drift_bars(load_run(tmp_path / "run")).axes[-1].get_xticklabels()]
    assert labels and not any("*" in label for label in labels)
