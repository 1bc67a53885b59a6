"""The dashboard on live devices: ``hybridnav live --dashboard`` on the device simulator's ptys, in Chromium.

The must-show of issue 14 that needs devices: ``hybridnav simulate-devices`` streams NMEA and
MTData2 frames on pseudo-terminals (``--now``: the GPS's UTC is the wall clock) and closes the GPS's
pty mid-way (``--drop gps:AT:FOR``, a new pty behind the same link afterwards); ``hybridnav live
--dashboard`` (a real process) reads them and serves the page; a real headless Chromium watches
it: the map and plots grow, the GPS badge says "GPS lost" while the pty is gone and receives again
after, GNSS updates switched off on the page show dead reckoning, Vcov set on the page reaches
the session (its recorded controls), a malformed and an out-of-range control are refused.  The
session's controls are recorded in ``raw/controls.hnraw``: its replay gives the same solution
files byte for byte (the page's changes included).
"""

import subprocess
import sys

import pytest
from dashboard_helpers import dashboard_address, wait_js
from test_dashboard_browser import browser  # noqa: F401  (the Chromium fixture: fails in CI when missing)
from device_sim_helpers import hybridnav_env, hybridnav_process, start_device_simulator, stop_device_simulator

from hybridnav.live.session import read_session

DROP_AT_S, DROP_FOR_S = 14.0, 4.0
LIVE_S = 34.0

TOML = """
[run]
name = "live_dashboard"

[[imu]]
name = "mti"
source = "serial"
port = "{links}/mti"
protocol = "xsens"
rate_hz = 50.0
euler_convention = "nwu"
  [imu.filter]
  models = ["corrected"]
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
protocol = "nmea"
gnss_delay_s = 0.5
"""


def _wait_text(page, selector, pattern, timeout_ms=60_000):
    wait_js(page, "([s, p]) => new RegExp(p).test(document.querySelector(s).textContent)",
                           arg=[selector, pattern], timeout=timeout_ms)


@pytest.fixture()
def live_dashboard(tmp_path):
    links = tmp_path / "links"
    sim, _ports = start_device_simulator(links, "--drop", "gps:%g:%g" % (DROP_AT_S, DROP_FOR_S))
    scenario = tmp_path / "live.toml"
    scenario.write_text(TOML.format(links=links))
    out = tmp_path / "session"
    proc = hybridnav_process("live", scenario, "--out", out, "--duration", LIVE_S, "--dashboard", "--port", "0",
                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    url, lines = dashboard_address(proc)
    try:
        assert url is not None, "no dashboard address printed:\n" + "".join(lines)
        yield url, proc, out, lines
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=60)
        stop_device_simulator(sim)


def test_live_dashboard_shows_the_gps_lost_and_back_and_steers_the_session(browser, live_dashboard, tmp_path):  # noqa: F811
    url, proc, out, lines = live_dashboard
    origin = url.split("/?")[0].rstrip("/")
    page = browser.new_page(viewport={"width": 1366, "height": 768})
    page.set_default_timeout(90_000)
    requests, console = [], []
    page.on("request", lambda r: requests.append(r.url))
    page.on("console", lambda m: console.append((m.type, m.text)))
    page.on("pageerror", lambda e: console.append(("pageerror", str(e))))
    page.goto(url)
    page.wait_for_selector("#hybridnav-dashboard")
    wait_js(page, "document.getElementById('connection').textContent === 'connected'")
    assert page.evaluate("window.hybridnavLastStatus.mode") == "live"

    # the filters run on the devices; the GPS is received
    wait_js(page, "() => { const s = window.hybridnavLastStatus.solutions; return s['mti-corrected'] && "
                           "s['mti-corrected'].phase === 'running'; }")
    _wait_text(page, "#status-gps", "GPS q")
    first = page.evaluate("document.getElementById('plot-map').data.reduce((n, d) => n + d.x.length, 0)")

    # Vcov on the page: accepted, in force in the session
    page.select_option("#ctl-imu-param", "mti")
    page.fill("#ctl-vcov", "0.01")
    page.click("#ctl-vcov-set")
    wait_js(page, "document.getElementById('message').textContent.includes('vcov_scale = 0.01')")
    wait_js(page, "window.hybridnavLastStatus.parameters.vcov_scale.mti === 0.01")
    # a malformed and an out-of-range control: refused, nothing changed
    page.evaluate("window.hybridnavSendRaw('{\"type\": \"control\", \"control\": ')")
    wait_js(page, "document.getElementById('message').textContent.includes('refused: not JSON')")
    page.fill("#ctl-vcov", "1e9")
    page.click("#ctl-vcov-set")
    wait_js(page, "document.getElementById('message').textContent.includes('must be within')")
    assert page.evaluate("window.hybridnavLastStatus.parameters.vcov_scale.mti") == 0.01

    # the GPS pty closes: "GPS lost" on the page, the solutions go on; then it is back
    wait_js(page, "window.hybridnavLastStatus.gnss.lost === true", timeout=60_000)
    assert page.evaluate("window.hybridnavLastStatus.devices.gps.state") == "lost"
    _wait_text(page, "#status-gps", "GPS lost")
    rows_lost = page.evaluate("document.getElementById('plot-vel').data.reduce((n, d) => n + d.x.length, 0)")
    wait_js(page, "window.hybridnavLastStatus.gnss.lost === false", timeout=60_000)
    assert page.evaluate("window.hybridnavLastStatus.devices.gps.reconnects") >= 1
    assert page.evaluate("document.getElementById('plot-vel').data.reduce((n, d) => n + d.x.length, 0)") > rows_lost
    assert page.evaluate("document.getElementById('plot-map').data.reduce((n, d) => n + d.x.length, 0)") > first

    # GNSS updates off on the page: dead reckoning in the status
    page.click("#ctl-updates")  # off (one click: the session applies it between two device chunks)
    wait_js(page, "document.getElementById('status-updates').textContent.includes('dead reckoning')")
    wait_js(page, "() => /dead reckoning [2-9]\\.\\d s/.test(document.getElementById('status-dr').textContent)")

    ours = (origin, "blob:" + origin)
    assert all(r.startswith(ours) for r in requests), [r for r in requests if not r.startswith(ours)]
    assert not [c for c in console if c[0] in ("error", "pageerror")], console
    proc.wait(timeout=LIVE_S + 90)
    assert proc.returncode in (0, 3), "".join(lines)

    # the page's changes are the session's recorded controls; the replay gives the same files
    _manifest, _recordings, controls, _infos = read_session(out)
    recorded = [c.json() for c in controls]
    assert any(c.get("parameter") == "vcov_scale" and c["value"] == 0.01 and c["imu"] == "mti" for c in recorded), \
        recorded
    assert any(c.get("switch") == "updates_enabled" and c["value"] is False for c in recorded), recorded
    replay = subprocess.run([sys.executable, "-m", "hybridnav", "replay", str(out), "--out", str(tmp_path / "replay")],
                            env=hybridnav_env(), capture_output=True, timeout=120)
    assert replay.returncode in (0, 3), replay.stderr.decode()
    for name in ("mti-corrected", "inemo-corrected"):
        a = (out / ("solution_%s.csv" % name)).read_bytes()
        b = (tmp_path / "replay" / ("solution_%s.csv" % name)).read_bytes()
        assert a == b, name
