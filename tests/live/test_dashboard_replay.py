"""``hybridnav replay SESSION --dashboard`` in a real headless Chromium, on a session recorded here.

The session: the device simulator plays the GPS and an MTi of ``tests/data/scenario_short_run.toml``
on TCP ports in a thread (``clock_now``: the GPS's UTC is the wall clock); a
:class:`~hybridnav.live.session.LiveSession` reads them for 16 s while Vcov (mti) and then GNSS
updates off are set through its controls (what the keys and the live dashboard call), and the
GPS goes away for 2 s (its TCP port closed, then open again): all recorded in ``raw/``.

The replay runs as a user starts it (a real process, ``--speed max``, ``--start-from-page``):
the page has the same controls (a malformed, an out-of-range and a recording control refused),
shows the replay's solutions on the map and the velocity plot, the session's recorded control
changes and the GPS's losses and connections in its log and status, and the replay's solution
files are the session's byte for byte (the page changed nothing).

A control the page makes during a replay acts on it (in-process, a sink making the page's change
through the server's own parse and apply at a chosen data time): the rows before it are the
session's, after it the filter's sigma is the one of the new Vcov, and ``run.json`` lists it with
the session's recorded changes.
"""

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from dashboard_helpers import dashboard_address, wait_js
from test_dashboard_browser import browser  # noqa: F401  (the Chromium fixture: fails in CI when missing)
from device_sim_helpers import ROOT, SIM_SCENARIO, TCP_MTI_GPS_TOML, hybridnav_env

from hybridnav.live.device_sim import device_streams, open_ports, play
from hybridnav.io.csv_formats import read_solution_csv
from hybridnav.live.dashboard.controls import apply_control, parse_control
from hybridnav.live.dashboard.provider import ReplayProvider
from hybridnav.live.recording import KIND_EVENT
from hybridnav.io.run_folder import SCENARIO_FILE
from hybridnav.live.session import LiveSession, read_session, replay_session
from hybridnav.scenario import load_scenario

SESSION_S = 16.0
VCOV_AT_S, UPDATES_OFF_AT_S = 6.0, 10.0  # wall seconds into the session
GPS_DROP_AT_S, GPS_DROP_FOR_S = 12.0, 2.0  # scenario seconds



@pytest.fixture(scope="module")
def recorded_session(tmp_path_factory):
    """A 16 s session on the simulator's TCP ports with two control changes and a GPS loss."""
    tmp = tmp_path_factory.mktemp("replay_dashboard")
    streams = [s for s in device_streams(load_scenario(SIM_SCENARIO)) if s.name in ("gps", "mti")]
    ports = open_ports(streams, tcp=True)
    stop = []
    player = threading.Thread(target=play, args=(streams, ports), daemon=True, kwargs={
        "stop": lambda: bool(stop), "clock_now": True, "drops": [("gps", GPS_DROP_AT_S, GPS_DROP_FOR_S)]})
    player.start()
    path = tmp / "live.toml"
    path.write_text(TCP_MTI_GPS_TOML.format(name="replay_dashboard", **{s.name: p.name for s, p in zip(streams, ports)}))
    session = LiveSession(load_scenario(path), tmp / "session", duration_s=SESSION_S)
    try:
        session.start()
        started = time.monotonic()
        done = set()
        while not session.wait(timeout_s=0.05):
            elapsed = time.monotonic() - started
            if "vcov" not in done and elapsed > VCOV_AT_S:
                session.controls.set_parameter("vcov_scale", 0.01, imu="mti")
                done.add("vcov")
            if "off" not in done and elapsed > UPDATES_OFF_AT_S:
                session.controls.set_updates_enabled(False)
                done.add("off")
        session.close()
    finally:
        stop.append(True)
        player.join(timeout=10)
        for port in ports:
            port.close()
    _manifest, _recordings, controls, _infos = read_session(tmp / "session")
    assert [c.json().get("parameter", c.json().get("switch")) for c in controls] == ["vcov_scale", "updates_enabled"]
    return tmp / "session"


def _replay(session, out, *extra):
    """``hybridnav replay SESSION --dashboard`` as a user starts it; (process, address, stderr lines)."""
    proc = subprocess.Popen([sys.executable, "-m", "hybridnav", "replay", str(session), "--out", str(out),
                             "--dashboard", "--port", "0", *extra], env=hybridnav_env(), cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    url, lines = dashboard_address(proc)
    if url is None:
        proc.kill()
        pytest.fail("no dashboard address printed:\n" + "".join(lines))
    return proc, url, lines


def _count(page, plot):
    return page.evaluate("(p) => document.getElementById('plot-' + p).data.filter(d => d.name.startsWith('mti-'))"
                         ".reduce((n, d) => n + d.x.filter(v => v !== null).length, 0)", plot)


def _open(browser, url):  # noqa: F811
    page = browser.new_page(viewport={"width": 1366, "height": 768})
    page.set_default_timeout(120_000)
    console = []
    page.on("console", lambda m: console.append((m.type, m.text)))
    page.on("pageerror", lambda e: console.append(("pageerror", str(e))))
    page.goto(url)
    page.wait_for_selector("#hybridnav-dashboard")
    wait_js(page, "document.getElementById('connection').textContent === 'connected'")
    wait_js(page, "document.getElementById('log').textContent.includes('ready: press start')")
    assert page.evaluate("window.hybridnavLastStatus.mode") == "replay"
    assert page.evaluate("window.hybridnavLastStatus.waiting_for_start") is True
    return page, console


def test_replay_at_max_speed_shows_the_sessions_solutions_and_recorded_controls(browser, recorded_session,  # noqa: F811
                                                                              tmp_path):
    proc, url, lines = _replay(recorded_session, tmp_path / "replay", "--start-from-page")
    try:
        page, console = _open(browser, url)
        # the same controls: a malformed, an out-of-range and a recording control refused on the page
        page.evaluate("window.hybridnavSendRaw('{\"type\": \"control\", \"control\": ')")
        wait_js(page, "document.getElementById('message').textContent.includes('refused: not JSON')")
        page.fill("#ctl-vcov", "1e9")
        page.click("#ctl-vcov-set")
        wait_js(page, "document.getElementById('message').textContent.includes('must be within')")
        page.click("#ctl-record")
        wait_js(page, "document.getElementById('message').textContent.includes('a replay records nothing')")
        page.click("#ctl-start")
        proc.wait(timeout=120)  # --speed max: over in a moment; the page keeps what it was sent
        assert proc.returncode in (0, 3), "".join(lines)
        # the page may still be working through what it was sent: wait for the last line
        wait_js(page, "document.getElementById('log').textContent.includes('run finished')", timeout=60_000)
        log = page.locator("#log").inner_text()
        # the server said it was closing: the page asked for nothing more (no tile, no reconnect)
        wait_js(page, "document.getElementById('connection').textContent.startsWith('closed')", timeout=30_000)
        page.wait_for_timeout(2500)  # past the page's 2 s reconnect delay
        assert page.locator("#connection").inner_text() == "closed (the server ended)"
        assert not [c for c in console if c[0] in ("error", "pageerror")], console
        assert "replayed from the session: vcov_scale = 0.01 (imu mti)" in log, log
        assert "replayed from the session: updates_enabled = False" in log, log
        # the GPS's connections and losses as the session recorded them (the TCP port went away for 2 s)
        gps_events = [r.json()["event"] for r in read_session(recorded_session)[1]["gps"] if r.kind == KIND_EVENT]
        assert gps_events.count("lost") >= 1
        for event in ("connected", "lost"):
            assert log.count("replayed from the session: gps %s" % event) == gps_events.count(event), log
        assert _count(page, "map") > 50 and _count(page, "vel") > 50
        wait_js(page, "window.hybridnavLastStatus.finished === true")
        status = page.evaluate("window.hybridnavLastStatus")
        assert status["finished"] is True and status["updates_enabled"] is False
        assert status["parameters"]["vcov_scale"] == {"mti": 0.01}
        assert status["devices"]["gps"]["reconnects"] == gps_events.count("lost")
        assert status["devices"]["gps"]["state"] == "idle" and status["gnss"]["lost"] is False
        assert not [c for c in console if c[0] in ("error", "pageerror")], console
    finally:
        if proc.poll() is None:
            proc.kill()
    for name in ("solution_mti-corrected.csv", "gnss.csv"):  # the page changed nothing: the session's files
        assert (tmp_path / "replay" / name).read_bytes() == (recorded_session / name).read_bytes(), name


class _Page:
    """A sink making the page's Vcov change once the replayed data passes ``t_s`` (the server's
    parse_control and apply_control, as a control message from the page goes)."""

    def __init__(self, provider, t_s):
        self.provider = provider
        self.t_s = t_s
        self.line = None

    def write(self, solution_name, rows):
        if self.line is None and rows[-1, 0] > self.t_s:
            control = parse_control({"kind": "parameter", "name": "vcov_scale", "value": 0.001, "imu": "mti"})
            self.line = apply_control(self.provider, control)


def test_a_control_from_the_page_acts_on_the_replay_from_its_data_time(recorded_session, tmp_path):
    manifest = read_session(recorded_session)[0]
    scenario = load_scenario(recorded_session / SCENARIO_FILE)
    session = read_solution_csv(recorded_session / "solution_mti-corrected.csv").columns
    recorded = [c.json() for c in read_session(recorded_session)[2]]
    t_session_vcov = next(c["t_s"] for c in recorded if c.get("parameter") == "vcov_scale")
    t_page = session["t_s"][0] + 1.0  # the filter runs; before the session's own Vcov change
    assert t_page < t_session_vcov - 2.0
    provider = ReplayProvider(scenario, recorded_session, manifest)
    page = _Page(provider, t_page)
    info = replay_session(recorded_session, tmp_path / "replay", sinks=[provider.feed, provider, page],
                          controls=provider.controls)
    assert page.line is not None and page.line.startswith("vcov_scale = 0.001 (imu mti) from data time")
    log = info["replay"]["control_log"]
    t_change = next(t for t, name, value, imu in log if name == "vcov_scale" and value == 0.001)
    assert t_page < t_change < t_page + 0.1 and [row[1:] for row in log] == [
        ["vcov_scale", 0.001, "mti"], ["vcov_scale", 0.01, "mti"], ["updates_enabled", False, None]]
    replay = read_solution_csv(tmp_path / "replay" / "solution_mti-corrected.csv").columns
    assert np.array_equal(replay["t_s"], session["t_s"])
    before = session["t_s"] <= t_change
    for col in ("lat_deg", "lon_deg", "sigma_north_m"):
        assert np.array_equal(replay[col][before], session[col][before]), col
    # between the page's change and the session's own: a tighter velocity R, a smaller position sigma
    span = (session["t_s"] > t_change + 1.0) & (session["t_s"] < t_session_vcov)
    assert span.sum() > 50
    assert np.all(replay["sigma_north_m"][span] < 0.9 * session["sigma_north_m"][span])
    lines = [line["text"] for line in provider.feed.recent_log()]
    assert any(t.startswith("replayed from the session: vcov_scale = 0.01 (imu mti)") for t in lines), lines

