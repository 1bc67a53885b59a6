"""report.html and map.html in a real headless browser (Debian's chromium driven by Playwright).

report.html: loads with no console error and no request but the file itself, every figure
decodes, the settings table read from the DOM matches the scenario file.  map.html: offline
(tile requests are aborted, as with no network) the plot has the expected traces with their
points and the tracks are drawn (the solutions' colours appear in a screenshot); the only
requests besides the file are tile requests.

Skipped with a reason only when /usr/bin/chromium is absent outside CI; in CI (``CI`` set) a
missing browser is a failure (.ci/run installs it).
"""

import io
import json
import math
import os
import tomllib
from pathlib import Path

import pytest

from hybridnav.report.html import flatten_settings
from hybridnav.report.run_data import load_run
from hybridnav.io.map_tiles import TILE_HOST
from hybridnav.report.map import MAP_DIV_ID
from synthetic_run import built_report, synthetic_run  # noqa: F401 (fixtures)

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--enable-unsafe-swiftshader"]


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


def _open(browser, url, block_tiles=False):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    requests, console = [], []
    page.on("request", lambda r: requests.append(r.url))
    page.on("console", lambda m: console.append((m.type, m.text)))
    page.on("pageerror", lambda e: console.append(("pageerror", str(e))))
    if block_tiles:
        page.route("https://%s/**" % TILE_HOST, lambda route: route.abort("internetdisconnected"))
    page.goto(url)
    page.wait_for_load_state("load")
    return page, requests, console


def test_report_in_browser(browser, built_report, synthetic_run):
    url = built_report["report"].resolve().as_uri()
    page, requests, console = _open(browser, url)
    try:
        assert [m for m in console if m[0] in ("error", "pageerror")] == []
        network = [u for u in requests if not u.startswith("data:")]
        figures_beside = sorted(p.resolve().as_uri() for p in built_report["figures"])
        assert network[0] == url and sorted(network[1:]) == figures_beside  # the file and its PNGs beside it
        figures = page.eval_on_selector_all("figure img", "els => els.map(e => [e.complete, e.naturalWidth, e.naturalHeight])")
        assert len(figures) == len(built_report["figures"]) == 7
        assert all(ok and w >= 800 and h >= 350 for ok, w, h in figures)
        rows = page.eval_on_selector_all(
            "#settings tbody tr", "trs => trs.map(tr => Array.from(tr.cells).map(td => td.textContent))")
        shown = {key: (json.loads(value), source) for key, value, source in rows}
        scenario = tomllib.loads((synthetic_run["run_dir"] / "scenario.toml").read_text(encoding="utf-8"))
        for key, expected in flatten_settings(scenario):
            value, source = shown[key]
            assert source == "file"
            if hasattr(expected, "isoformat"):
                assert value == expected.isoformat().replace("+00:00", "Z")
            elif isinstance(expected, float):
                assert math.isclose(value, expected)
            else:
                assert value == expected or (isinstance(expected, list) and [float(v) for v in value] == [float(v) for v in expected])
        href = page.get_attribute("a[href='map.html']", "href")
        assert href == "map.html"
    finally:
        page.close()


def _pixels_near(png, rgb, tol=40):
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    count = 0
    for (r, g, b), n in zip(*_colours(img)):
        if abs(r - rgb[0]) + abs(g - rgb[1]) + abs(b - rgb[2]) <= tol:
            count += n
    return count


def _colours(img):
    colours = img.getcolors(maxcolors=1 << 22)
    return [c for _n, c in colours], [n for n, _c in colours]


def test_map_draws_tracks_offline(browser, built_report, synthetic_run):
    url = built_report["map"].resolve().as_uri()
    page, requests, console = _open(browser, url, block_tiles=True)
    try:
        page.wait_for_function("id => { const d = document.getElementById(id); return d && d._fullData && d._fullLayout; }",
                               arg=MAP_DIV_ID, timeout=20000)
        traces = page.evaluate("id => document.getElementById(id)._fullData.map(t => [t.name, t.x.length, t.visible])",
                               MAP_DIV_ID)
        names = [t[0] for t in traces]
        assert names == ["dead reckoning: outage", "reference (truth)", "GNSS fixes", "mti-faithful", "inemo-corrected",
                         "dead-reckoning start"]
        counts = dict((t[0], t[1]) for t in traces)
        run = load_run(synthetic_run["run_dir"])  # the tracks' vertices within 0.5 m are drawn
        for name in ("mti-faithful", "inemo-corrected"):
            assert counts[name] == len(run.tracks_m[name]["t_s"]) < len(synthetic_run["t"])
        assert counts["GNSS fixes"] == 81 and counts["dead-reckoning start"] == 1
        assert all(t[2] is True for t in traces)
        # Drawn: SVG paths of the traces exist and the solutions' colours are on screen.
        n_paths = page.evaluate("id => document.querySelectorAll('#' + id + ' .scatterlayer .trace path.js-line').length", MAP_DIV_ID)
        assert n_paths >= 4
        shot = page.locator("#" + MAP_DIV_ID).screenshot()
        assert _pixels_near(shot, (0x1F, 0x77, 0xB4)) > 300  # mti-faithful
        assert _pixels_near(shot, (0xD6, 0x27, 0x28)) > 300  # inemo-corrected
        others = [u for u in requests if u != url and not u.startswith(("data:", "blob:"))]
        assert others, "the map asks for its tiles"
        assert all(u.startswith("https://%s/" % TILE_HOST) and u.endswith(".png") for u in others), others
        errors = [m for m in console if m[0] in ("error", "pageerror") and "Failed to load resource" not in m[1]]
        assert errors == []  # failed tile loads are the only errors
    finally:
        page.close()
