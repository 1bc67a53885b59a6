"""The must-show of issue 13, end to end, as a user runs it: real subprocesses on pseudo-terminals.

``hybridnav simulate-devices`` (``--now``: the GPS's UTC is the wall clock; ``--link-dir``: each
device's pty reached through a link, as ``/dev/serial/by-id``) streams NMEA, MTData2 and iNEMO
frames of ``tests/data/scenario_short_run.toml``; ``hybridnav live`` reads them (the iNEMO only
after the start commands live sends) with ``--status-json``.  The simulator closes the GPS's pty
mid-way (``--drop gps:AT:FOR``) and opens a new one behind the link.

Checked against the outside world, not against the code's own idea of it:
- the status the session printed while it ran (GPS lost, then connected again, IMU records and
  solution rows still growing while it was lost);
- the solution files: rows every 1/50 s through the outage (dead reckoning: no update rows while
  the GPS was lost), update rows again after it came back;
- ``hybridnav replay`` of the session folder gives the same solution files byte for byte;
- ``kill -9`` of a second session: its hidden folder's recordings replay, and they hold what the
  simulator says it sent up to at most the last second (its ``sent:`` counts on SIGTERM).
"""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from device_sim_helpers import ROOT, hybridnav_env, hybridnav_process, start_device_simulator, stop_device_simulator

from hybridnav.io.csv_formats import read_solution_csv
from hybridnav.io.run_folder import RunFolderTransaction, check_run_folder
from hybridnav.live.session import read_session

RATE_HZ = 50.0
DROP_AT_S, DROP_FOR_S = 12.0, 3.0
LIVE_S = 20.0

LIVE_TOML = """
[run]
name = "live_e2e"

[[imu]]
name = "mti"
source = "serial"
port = "{links}/mti"
baud = 115200
protocol = "xsens"
rate_hz = 50.0
euler_convention = "nwu"
  [imu.filter]
  models = ["faithful", "corrected"]
  convergence_s = 2.0
  levelling_s = 2.0

[[imu]]
name = "inemo"
source = "serial"
port = "{links}/inemo"
protocol = "inemo"
rate_hz = 50.0
euler_convention = "nwu"
  [imu.filter]
  models = ["corrected"]
  convergence_s = 2.0
  levelling_s = 2.0

[gnss]
source = "serial"
port = "{links}/gps"
baud = 9600
protocol = "nmea"
gnss_delay_s = 0.5
"""


def _scenario(tmp_path, links):
    path = tmp_path / "live.toml"
    path.write_text(LIVE_TOML.format(links=links))
    return path


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A 20 s live session with the GPS dropped for 3 s at 12 s (scenario time), and its replay."""
    tmp = tmp_path_factory.mktemp("live")
    links = tmp / "links"
    sim, _ports = start_device_simulator(links, "--drop", "gps:%g:%g" % (DROP_AT_S, DROP_FOR_S))
    try:
        scenario = _scenario(tmp, links)
        out = tmp / "session"
        live = hybridnav_process("live", scenario, "--out", out, "--duration", LIVE_S, "--status-json", "--status-every",
                          "0.25", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        stdout, stderr = live.communicate(timeout=LIVE_S + 90)
    finally:
        stop_device_simulator(sim)
    assert live.returncode == 0, stderr.decode()
    statuses = [json.loads(line) for line in stdout.decode().splitlines()]
    replay = subprocess.run([sys.executable, "-m", "hybridnav", "replay", str(out), "--out", str(tmp / "replay")],
                            env=hybridnav_env(), cwd=ROOT, capture_output=True, timeout=120)
    assert replay.returncode == 0, replay.stderr.decode()
    return {"out": out, "replay": tmp / "replay", "statuses": statuses, "stderr": stderr.decode()}


def test_status_shows_the_gps_lost_while_the_imus_go_on_then_connected_again(session):
    st = session["statuses"]
    lost = [s for s in st if s["devices"]["gps"]["state"] == "lost"]
    assert lost, "no status line with the GPS lost"
    first_lost, last_lost = st.index(lost[0]), st.index(lost[-1])
    # while it is lost the IMUs keep arriving and the solutions keep growing
    for imu in ("mti", "inemo"):
        assert lost[-1]["devices"][imu]["records"] > lost[0]["devices"][imu]["records"] + 0.5 * RATE_HZ
        assert lost[-1]["devices"][imu]["state"] == "connected"
    assert lost[-1]["solutions"]["mti-corrected"]["rows"] > lost[0]["solutions"]["mti-corrected"]["rows"]
    assert lost[-1]["solutions"]["mti-corrected"]["phase"] == "navigating"
    assert lost[-1]["solutions"]["mti-corrected"]["dead_reckoning_s"] > 1.0
    # it came back, and fixes arrive again
    after = st[last_lost + 1:]
    assert after and after[-1]["devices"]["gps"]["state"] == "connected"
    assert after[-1]["devices"]["gps"]["reconnects"] == 1
    assert after[-1]["gnss"]["fixes"] > st[first_lost]["gnss"]["fixes"] + 1
    assert 0.0 <= after[-1]["solutions"]["mti-corrected"]["dead_reckoning_s"] < 2.0


def test_solutions_dead_reckon_through_the_gps_outage_and_update_after_it(session):
    info = json.loads((session["out"] / "run.json").read_text())
    gps = info["live"]["devices"]["gps"]
    lost_s, back_s = gps["lost_at_s"], gps["connected_at_s"]
    assert back_s - lost_s > DROP_FOR_S - 0.5
    for name in ("mti-faithful", "mti-corrected", "inemo-corrected"):
        cols = read_solution_csv(session["out"] / ("solution_%s.csv" % name)).columns
        t, update = cols["t_s"], cols["update"]
        inside = (t > lost_s) & (t < back_s)
        assert inside.sum() > (back_s - lost_s - 0.5) * RATE_HZ  # a row per sample through the outage
        assert np.max(np.diff(t[inside])) < 3.0 / RATE_HZ
        assert np.all(np.isfinite(cols["lat_deg"][inside]))
        # no GNSS update from a fix measured in the outage (the last one before it may land just after)
        assert not np.any(update[(t > lost_s + 1.0) & (t < back_s)] == 1)
        assert np.any(update[t > back_s] == 1), name
        assert np.any(update[t < lost_s] == 1), name
    # the fixes the session received are its gnss.csv, with the gap
    assert info["outages"] and info["outages"][0]["kind"] == "gnss gap"


def test_replay_gives_the_same_solution_files_byte_for_byte(session):
    names = sorted(p.name for p in session["out"].glob("solution_*.csv"))
    assert len(names) == 3
    for name in names + ["gnss.csv"]:
        assert (session["replay"] / name).read_bytes() == (session["out"] / name).read_bytes(), name


def test_kill_9_loses_at_most_the_last_second(tmp_path):
    links = tmp_path / "links"
    sim, _ports = start_device_simulator(links)
    scenario = _scenario(tmp_path, links)
    out = tmp_path / "session"
    try:
        live = hybridnav_process("live", scenario, "--out", out, "--status-json", "--status-every", "0.25",
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        seen = 0
        for line in live.stdout:
            status = json.loads(line)
            if status["devices"]["mti"]["records"] > 0:
                seen += 1
            if seen and status["elapsed_s"] > 4.0:
                break
        live.send_signal(signal.SIGKILL)
        killed_s = time.time()
        live.wait(timeout=10)
        live.stdout.close()
        time.sleep(0.3)  # the simulator sees the hang-up and stops sending
    finally:
        sent = stop_device_simulator(sim)
    assert not out.exists()  # the session was never finished
    hidden = [p for p in tmp_path.iterdir() if p.name.startswith(".session.hybridnav-tmp-")]
    assert len(hidden) == 1
    _manifest, recordings, _controls, infos = read_session(hidden[0])
    for device, rate_hz in (("mti", RATE_HZ), ("inemo", RATE_HZ), ("gps", 1.0)):
        assert recordings[device][-1].t_rx_s > killed_s - 1.0, device
    replay = subprocess.run([sys.executable, "-m", "hybridnav", "replay", str(hidden[0]), "--out",
                             str(tmp_path / "replay")], env=hybridnav_env(), cwd=ROOT, capture_output=True, timeout=120)
    assert replay.returncode == 0, replay.stderr.decode()
    info = json.loads((tmp_path / "replay" / "run.json").read_text())
    samples = {imu: entry["imu"][imu]["pushed"] for imu, entry in info["stats"]["pipeline"].items()}
    for imu in ("mti", "inemo"):
        assert sent[imu] - RATE_HZ * 1.0 <= samples[imu] <= sent[imu], (imu, samples[imu], sent[imu])
    assert info["stats"]["gnss_csv_written"]["fixes"] >= sent["gps"] - 1
    # the next session into the same folder keeps the killed one's recordings, moved aside
    with RunFolderTransaction(out) as tx:
        tx.commit()
    moved = [p for p in tmp_path.iterdir() if p.name.startswith("session-interrupted-")]
    assert len(moved) == 1 and (moved[0] / "raw" / "mti.hnraw").is_file()


def test_the_session_folder_is_a_run_folder_with_its_recordings(session):
    import jsonschema

    schema_dir = ROOT / "src" / "hybridnav" / "io" / "schemas"
    for folder in (session["out"], session["replay"]):
        info = json.loads((folder / "run.json").read_text())
        jsonschema.validate(info, json.loads((schema_dir / "run.schema.json").read_text()))
        jsonschema.validate(json.loads((folder / "metrics.json").read_text()),
                            json.loads((schema_dir / "metrics.schema.json").read_text()))
        check_run_folder(folder, info)
    listed = json.loads((session["out"] / "run.json").read_text())["files"]
    assert {"raw/session.json", "raw/gps.hnraw", "raw/mti.hnraw", "raw/inemo.hnraw", "raw/controls.hnraw",
            "scenario.toml", "gnss.csv"} <= set(listed)
