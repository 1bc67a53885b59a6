"""The dashboard in a real headless Chromium (Debian's chromium driven by Playwright) on
``hybridnav run --realtime --dashboard`` of the short two-IMU scenario.

The run waits for the page's start button (``--start-from-page``); the page loads with no
request outside the server and no console error; the map and the plots
grow; Vcov changed on one IMU moves its filter's sigma away from the other IMU's (the same filter
on the same drive: equal before); GNSS updates switched off show dead reckoning in the status and
on the map; a malformed and an out-of-range control are refused on the page with nothing changed.
The GPS-lost / recovery part needs ``hybridnav live`` (a GPS pty): not here.

Set ``HYBRIDNAV_SCREENSHOTS=DIR`` to keep the 1366x768 screenshots (docs/images/ holds them).
Skipped with a reason only when /usr/bin/chromium is absent outside CI; in CI (``CI`` set) a
missing browser is a failure.
"""

import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from dashboard_helpers import SCENARIO, TileServer, closed_port_tile_url, dashboard_address, wait_js

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
SPEED = 0.4  # slower than real time: the checks end before the data on a loaded 2-core machine


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        if os.environ.get("CI"):
            pytest.fail("CI: %s is missing (.ci/run installs Debian's chromium for these tests)" % CHROMIUM)
        pytest.skip("no %s (install Debian's chromium: apt-get install chromium) and not in CI" % CHROMIUM)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


@pytest.fixture()
def paced_run(tmp_path):
    """``hybridnav run --realtime --dashboard`` as a user starts it; yields the printed address."""
    cmd = [sys.executable, "-m", "hybridnav", "run", str(SCENARIO), "--out", str(tmp_path / "run"), "--realtime",
           "--speed", str(SPEED), "--dashboard", "--port", "0", "--start-from-page",
           "--tiles", closed_port_tile_url()]  # offline, as this machine is for the default tile server
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    url, lines = dashboard_address(proc)
    try:
        assert url is not None, "no dashboard address printed:\n" + "".join(lines)
        yield url, proc, tmp_path / "run"
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=30)


def _shot(page, tmp_path, name, scroll_to="#hybridnav-dashboard"):
    path = tmp_path / ("dashboard-%s.png" % name)
    page.locator(scroll_to).scroll_into_view_if_needed()
    page.evaluate("(sel) => document.querySelector(sel).scrollIntoView({block: 'start'})", scroll_to)
    page.wait_for_timeout(800)  # a draw after the scroll
    page.screenshot(path=str(path))
    keep = os.environ.get("HYBRIDNAV_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(keep) / path.name)


def _points(page, plot, trace_prefix):
    return page.evaluate("""([plot, prefix]) => document.getElementById('plot-' + plot).data
        .filter(t => t.name.startsWith(prefix)).map(t => t.x.filter(v => v !== null).length)""", [plot, trace_prefix])


def _sigma(page, solution, n=40):
    """Mean of the last ``n`` points (2 s of data) of the solution's plotted horizontal 1 sigma: the two
    IMUs' rows are drawn at the same times, so the means compare like with like."""
    return page.evaluate("""([s, n]) => { const t = document.getElementById('plot-sigma').data.find(d => d.name === s);
        const y = t.y.slice(-n); return y.reduce((a, b) => a + b, 0) / y.length; }""", [solution, n])


def _wait_message(page, text, timeout_ms=60_000):
    try:
        wait_js(page, "(t) => document.getElementById('message').textContent.includes(t)", arg=text,
                               timeout=timeout_ms)
    except Exception:
        got = page.locator("#message").inner_text()
        raise AssertionError("waited for %r in the message line, got %r" % (text, got)) from None


def test_dashboard_in_a_browser(browser, paced_run, tmp_path):
    url, proc, _run_dir = paced_run
    origin = url.split("/?")[0].rstrip("/")
    page = browser.new_page(viewport={"width": 1366, "height": 768})
    page.set_default_timeout(120_000)  # a loaded shared machine: waits, not speed, are under test
    requests, console = [], []
    page.on("request", lambda r: requests.append(r.url))
    page.on("console", lambda m: console.append((m.type, m.text)))
    page.on("pageerror", lambda e: console.append(("pageerror", str(e))))
    page.goto(url)
    page.wait_for_selector("#hybridnav-dashboard")
    wait_js(page, "document.getElementById('connection').textContent === 'connected'")
    # the run is set up (the scenario simulated) and waits
    wait_js(page, "document.getElementById('log').textContent.includes('ready: press start')")
    assert page.evaluate("window.hybridnavLastStatus.waiting_for_start") is True
    page.click("#ctl-start")  # the run waits for the page (--start-from-page)
    wait_js(page, "document.getElementById('message').textContent.includes('the paced run starts')")

    # the filters run: the sigmas of the two IMUs agree (the same filter on the same drive)
    wait_js(page, "() => { const s = window.hybridnavLastStatus.solutions; return s['mti-corrected'] && "
                           "s['mti-corrected'].phase === 'running' && s['inemo-corrected'].phase === 'running'; }")
    wait_js(page, "document.getElementById('plot-sigma').data.every(d => d.y.length >= 40)")
    before = (_sigma(page, "mti-corrected"), _sigma(page, "inemo-corrected"))
    assert abs(before[0] - before[1]) < 0.05 * before[1], before

    # Vcov on one IMU
    page.select_option("#ctl-imu-param", "mti")
    page.fill("#ctl-vcov", "0.001")
    page.click("#ctl-vcov-set")
    _wait_message(page, "vcov_scale = 0.001")

    # a malformed and an out-of-range control: refused on the page, nothing changed
    page.evaluate("window.hybridnavSendRaw('{\"type\": \"control\", \"control\": ')")
    _wait_message(page, "refused: not JSON")
    page.fill("#ctl-vcov", "1e9")
    page.click("#ctl-vcov-set")
    _wait_message(page, "must be within")
    assert page.locator("#message").get_attribute("class") == "refused"
    log = page.locator("#log").inner_text()
    assert "refused: not JSON" in log and "must be within" in log

    # the Vcov change shows in the filter's sigma: the mti's leaves the inemo's
    page.wait_for_timeout(4000)
    assert page.evaluate("window.hybridnavLastStatus.parameters.vcov_scale") == {"mti": 0.001, "inemo": 1.0}
    after = (_sigma(page, "mti-corrected", 10), _sigma(page, "inemo-corrected", 10))
    print("horizontal 1 sigma [m] (mti, inemo): before Vcov x0.001 %s, after %s" % (before, after))
    assert after[0] < 0.75 * after[1], (before, after)  # a tighter velocity R: a smaller sigma

    # the map and the plots grow while the run goes
    first = _points(page, "map", "mti-corrected")[0]
    fixes = _points(page, "map", "GPS fixes")[0]
    vel = _points(page, "vel", "inemo-corrected vN")[0]
    page.wait_for_timeout(1500)
    assert _points(page, "map", "mti-corrected")[0] > first
    assert _points(page, "map", "GPS fixes")[0] > fixes
    assert _points(page, "vel", "inemo-corrected vN")[0] > vel
    # no tile server within reach: the map is the metre grid and says so
    wait_js(page, "document.getElementById('plot-map').layout.title.text.includes('no map tiles, offline')")
    assert page.evaluate("(document.getElementById('plot-map').layout.images || []).length") == 0
    _shot(page, tmp_path, "running")

    # GNSS updates off: dead reckoning in the status, the panels and on the map.  A status the server
    # sent before it took the click in (here: the last one, updates on, shown again at once) must not
    # undo the click: the box keeps the user's state until the control's reply.
    assert page.evaluate("""() => { const box = document.getElementById('ctl-updates');
        box.click(); window.hybridnavShowStatus(window.hybridnavLastStatus);
        return [window.hybridnavLastStatus.updates_enabled, box.checked]; }""") == [True, False]
    wait_js(page, "document.getElementById('status-updates').textContent.includes('dead reckoning')")
    wait_js(page, "() => /dead reckoning [3-9]\\.\\d s/"
                           ".test(document.getElementById('status-dr').textContent)")
    assert "updates off" in page.locator(".imu-panel").first.inner_text()
    wait_js(page, "document.getElementById('plot-map').data.find(d => d.name === "
                           "'mti-corrected dead reckoning').x.some(v => v !== null)")
    _shot(page, tmp_path, "dead-reckoning")
    _shot(page, tmp_path, "panels", scroll_to="#panels")

    # the page's own controls: the IMU selector, save figures (PNG downloads), clear graphs
    page.select_option("#ctl-show", "inemo")
    wait_js(page, "document.getElementById('plot-vel').data.filter(d => d.name.startsWith('mti-'))"
                           ".every(d => d.visible === false)")
    assert page.evaluate("document.getElementById('plot-vel').data.filter(d => d.name.startsWith('inemo-'))"
                         ".every(d => d.visible !== false)")
    with page.expect_download() as download:
        page.click("#ctl-save")
    assert download.value.suggested_filename.startswith("hybridnav-") and \
        download.value.suggested_filename.endswith(".png")
    count = "document.getElementById('plot-map').data.reduce((n, d) => n + d.x.length, 0)"
    drawn = page.evaluate(count)
    page.click("#ctl-clear")
    assert page.evaluate(count) < 0.1 * drawn  # emptied (a redraw since may have added the newest points)

    ours = (origin, "blob:" + origin)  # the PNG downloads are blobs of the page's own origin
    assert all(r.startswith(ours) for r in requests), [r for r in requests if not r.startswith(ours)]
    assert not [c for c in console if c[0] in ("error", "pageerror")], console
    proc.wait(timeout=120)  # the run ends at the end of its data
    assert proc.returncode == 0


def _band(page, plot, key):
    """``(lower, line, upper)`` y values of a trace and its ±1σ band edges, at the times all three have."""
    return page.evaluate("""([plot, key]) => {
        const data = document.getElementById('plot-' + plot).data;
        const y = (name) => data.find(d => d.name === name).y;
        return [y(key + ' -1σ'), y(key), y(key + ' +1σ')]; }""", [plot, key])


def test_the_velocity_and_attitude_plots_show_each_solutions_1_sigma(browser, tmp_path):  # noqa: F811
    """A strapdown filter (ins15) beside the seed's on the same IMU: velocity bands for both,
    roll / pitch / yaw bands for ins15, and the page says the seed's filter has none."""
    cmd = [sys.executable, "-m", "hybridnav", "run", str(SCENARIO), "--out", str(tmp_path / "run"), "--realtime",
           "--speed", "2", "--dashboard", "--port", "0", "--start-from-page",
           "--set", 'imu[0].filter.models=["corrected", "ins15"]']
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    url, lines = dashboard_address(proc)
    try:
        assert url is not None, "no dashboard address printed:\n" + "".join(lines)
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        page.set_default_timeout(120_000)
        page.goto(url)
        wait_js(page, "document.getElementById('log').textContent.includes('ready: press start')")
        page.click("#ctl-start")
        checked = (("vel", "mti-ins15 vN", True), ("vel", "mti-ins15 vE", True),
                   ("vel", "mti-corrected vN", True), ("vel", "inemo-corrected vE", True),
                   ("att", "mti-ins15 roll", True), ("att", "mti-ins15 pitch", True),
                   ("yaw", "mti-ins15", True), ("att", "mti-corrected roll", False),
                   ("yaw", "inemo-corrected", False))
        # every checked line has 40 points drawn (the seed's filters start after their convergence wait)
        wait_js(page, """(checked) => checked.every(([plot, key]) => {
            const d = document.getElementById('plot-' + plot).data.find(t => t.name === key);
            return d && d.y.filter(v => v !== null).length >= 40; })""", arg=[[p, k] for p, k, _ in checked])
        page.wait_for_timeout(1000)  # a redraw: the bands and the lines drawn to the same time
        for plot, key, has_sigma in checked:
            lower, mid, upper = _band(page, plot, key)
            assert len(lower) == len(mid) == len(upper) and len(mid) >= 40, (plot, key)
            both = [(lo, m, up) for lo, m, up in zip(lower, mid, upper) if m is not None and lo is not None]
            if not has_sigma:
                assert not both and any(m is not None for m in mid), (plot, key)
                continue
            assert len(both) >= 40, (plot, key)
            for lo, m, up in both:  # finite, around the line, symmetric (±1σ), not zero
                assert math.isfinite(lo) and math.isfinite(up) and lo < m < up, (plot, key, lo, m, up)
                assert abs((up - m) - (m - lo)) < 1e-6 * max(1.0, abs(m)), (plot, key)
        note = page.evaluate("document.getElementById('plot-att').layout.annotations[0].text")
        assert note.startswith("no σ:") and note.endswith("(AHRS)") and "mti-corrected" in note and "inemo-corrected" in note
        assert "mti-ins15" not in note
        panel = page.locator(".imu-panel[data-solution='mti-ins15']").inner_text()
        assert re.search(r"1σ roll pitch yaw \[deg\]\s+\d+\.\d+ \d+\.\d+ \d+\.\d+", panel), panel
        assert "none (AHRS)" in page.locator(".imu-panel[data-solution='mti-corrected']").inner_text()
        _shot(page, tmp_path, "sigma", scroll_to=".grid")
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=60)


def test_the_map_keeps_the_whole_track_thinned_while_the_time_plots_scroll(browser, tmp_path):  # noqa: F811
    """With the bound set low (``?max_points=40``) over a paced run: the map's track still starts at
    its first point (older points thinned, never the start dropped) and stays within the bound;
    a time plot keeps only its newest points."""
    cmd = [sys.executable, "-m", "hybridnav", "run", str(SCENARIO), "--out", str(tmp_path / "run"), "--realtime",
           "--speed", "4", "--dashboard", "--port", "0", "--tiles", "none"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    url, lines = dashboard_address(proc)
    try:
        assert url is not None, "no dashboard address printed:\n" + "".join(lines)
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        page.set_default_timeout(120_000)
        page.goto(url + ("&" if "?" in url else "?") + "max_points=40")
        track = "document.getElementById('plot-map').data.find(d => d.name === 'mti-corrected')"
        wait_js(page, track + ".x.length >= 5")
        first = page.evaluate("[%s.x[0], %s.y[0]]" % (track, track))
        vel_first_t = page.evaluate("document.getElementById('plot-vel').data.find(d => d.name === "
                                    "'mti-corrected vN').x[0]")
        wait_js(page, "document.getElementById('log').textContent.includes('run finished')", timeout=300_000)
        page.wait_for_timeout(1000)  # the last draw
        xs, ys = page.evaluate("[%s.x, %s.y]" % (track, track))
        assert 20 <= len(xs) <= 40  # thinned to the bound, not emptied
        assert [xs[0], ys[0]] == first  # the track still begins where it began
        vel_t = page.evaluate("document.getElementById('plot-vel').data.find(d => d.name === 'mti-corrected vN').x")
        assert len(vel_t) <= 40 and vel_t[0] > vel_first_t  # the time plot scrolled: its oldest points dropped
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=60)


def test_the_map_lays_the_tiles_under_the_track_when_a_tile_server_answers(browser, tmp_path):  # noqa: F811
    """A tile server within reach (a local one: this machine has no internet): the map's title names
    it, its tiles lie under the track (the tile of the solution's position, by the slippy-map
    formula, is among those the page shows and the tile server was asked for), the page loads
    nothing from another origin, and a zoom asks for the tiles of the new view."""
    tile_server = TileServer()
    cmd = [sys.executable, "-m", "hybridnav", "run", str(SCENARIO), "--out", str(tmp_path / "run"), "--realtime",
           "--speed", "2", "--dashboard", "--port", "0", "--tiles", tile_server.url]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    url, lines = dashboard_address(proc)
    try:
        assert url is not None, "no dashboard address printed:\n" + "".join(lines)
        origin = url.split("/?")[0].rstrip("/")
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        page.set_default_timeout(120_000)
        requests, console = [], []
        page.on("request", lambda r: requests.append(r.url))
        page.on("console", lambda m: console.append((m.type, m.text)))
        page.goto(url)
        wait_js(page, "document.getElementById('plot-map').layout.title.text.includes('tiles from 127.0.0.1')")
        wait_js(page, "document.querySelectorAll('#plot-map svg image').length > 0")
        sources = page.evaluate("document.getElementById('plot-map').layout.images.map(i => i.source)")
        assert sources and all(s.startswith("map/tile/") for s in sources)
        wait_js(page, "() => { const s = window.hybridnavLastStatus.solutions['mti-corrected']; "
                      "return s && s.lat_deg !== null; }")
        lat, lon = page.evaluate("[window.hybridnavLastStatus.solutions['mti-corrected'].lat_deg, "
                                 "window.hybridnavLastStatus.solutions['mti-corrected'].lon_deg]")
        z = int(sources[0].split("/")[2])
        n = 2 ** z  # https://wiki.openstreetmap.org/wiki/Slippy_map_tilenames
        tile = (z, int((lon + 180.0) / 360.0 * n),
                int((1.0 - math.asinh(math.tan(math.radians(lat))) / math.pi) / 2.0 * n))
        assert "map/tile/%d/%d/%d.png" % tile in sources
        assert tile in tile_server.requested
        # zoom out to 10 km around the view (the plot's own relayout, as the mouse wheel does): the
        # tiles of the wider view are asked for, coarser ones (the short track's own are at zoom 18)
        page.evaluate("""() => { const d = document.getElementById('plot-map'), x = d.layout.xaxis.range,
                                       y = d.layout.yaxis.range, cx = (x[0] + x[1]) / 2, cy = (y[0] + y[1]) / 2;
                                 return Plotly.relayout(d, {'xaxis.range': [cx - 5000, cx + 5000],
                                                            'yaxis.range': [cy - 5000, cy + 5000]}); }""")
        wait_js(page, "(z) => document.getElementById('plot-map').layout.images.every("
                      "i => Number(i.source.split('/')[2]) < z)", arg=z)
        assert any(t[0] < z for t in tile_server.requested)
        page.wait_for_timeout(1500)  # the images drawn
        _shot(page, tmp_path, "map-tiles", scroll_to="#plot-map")
        assert all(r.startswith(origin) for r in requests), [r for r in requests if not r.startswith(origin)]
        assert not [c for c in console if c[0] in ("error", "pageerror")], console
    finally:
        tile_server.stop()
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=60)
