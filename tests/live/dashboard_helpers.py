"""Shared by the dashboard tests: the short two-IMU scenario, a paced-run provider over a real pipeline,
the address a ``hybridnav ... --dashboard`` process prints, and a wait on the page that lets it
finish building what the wait reads."""

import re
import threading
from pathlib import Path

from hybridnav.fusion.pipeline import Controls, Pipeline
from hybridnav.live.dashboard.provider import PacedRunProvider
from hybridnav.scenario import load_scenario, pipeline_config

SCENARIO = Path(__file__).resolve().parents[1] / "data" / "scenario_dashboard.toml"
T0_S = 1718445600.0  # the scenario's t0_utc


def provider_with_pipeline():
    """A :class:`PacedRunProvider` of the dashboard scenario whose pipeline has started (no samples yet)."""
    scenario = load_scenario(SCENARIO)
    controls = Controls()
    provider = PacedRunProvider(scenario, controls)
    pipe = Pipeline(pipeline_config(scenario, T0_S), [provider.feed, provider], controls=controls)
    provider.started(pipe)
    return provider, pipe


def dashboard_address(proc):
    """The ``http://...`` address ``proc`` (a ``hybridnav ... --dashboard`` process with its stderr a
    text pipe) prints, read from its stderr, and the stderr lines so far, which a thread goes on
    collecting; ``(None, lines)`` when the process ends without printing one."""
    lines = []
    url = None
    for line in proc.stderr:
        lines.append(line)
        found = re.search(r"dashboard: (http://\S+)", line)
        if found:
            url = found.group(1)
            break
    threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
    return url, lines


_ARROW_FUNCTION = re.compile(r"^\s*(\([^()]*\)|[A-Za-z_$][\w$]*)\s*=>")


def wait_js(page, predicate, arg=None, timeout=None):
    """``page.wait_for_function(predicate, arg=arg, timeout=timeout)``, except that a ``TypeError``
    while the page is still building what ``predicate`` reads (a plot whose trace is not drawn yet, no
    status received yet) counts as "not yet" instead of failing the wait at once; any other error in
    the predicate (a typo: ``ReferenceError``, ``SyntaxError``) still fails it.  ``predicate`` is a
    JavaScript expression or an arrow function of ``arg``."""
    call = "(%s)(arg)" % predicate if _ARROW_FUNCTION.match(predicate) else "(%s)" % predicate
    guarded = ("(arg) => { try { return %s; } catch (e) { if (e instanceof TypeError) return false; throw e; } }"
               % call)
    return page.wait_for_function(guarded, arg=arg, timeout=timeout)


class TileServer:
    """A raster tile server on 127.0.0.1 for the tests (the machine has no internet): ``GET
    /{z}/{x}/{y}.png`` answers a 256 x 256 PNG, a pale square with its border and its address
    written in it (so a screenshot shows where each tile went); ``requested`` lists the
    ``(z, x, y)`` asked for.  ``url`` is its template; :meth:`stop` ends it."""

    def __init__(self):
        import http.server
        import io

        from PIL import Image, ImageDraw

        self.requested = []
        server_self = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 (the http.server interface)
                found = re.fullmatch(r"/(\d+)/(\d+)/(\d+)\.png", self.path)
                if not found:
                    self.send_error(404)
                    return
                z, x, y = (int(v) for v in found.groups())
                server_self.requested.append((z, x, y))
                image = Image.new("RGB", (256, 256), (232, 240, 226) if (x + y) % 2 else (222, 232, 242))
                draw = ImageDraw.Draw(image)
                draw.rectangle([0, 0, 255, 255], outline=(150, 150, 150))
                draw.text((8, 8), "test tile %d/%d/%d" % (z, x, y), fill=(90, 90, 90))
                data = io.BytesIO()
                image.save(data, format="PNG")
                body = data.getvalue()
                self.send_response(200)
                self.send_header("Content-Type", "image/png")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):
                pass

        self._server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = "http://127.0.0.1:%d/{z}/{x}/{y}.png" % self._server.server_address[1]
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()

    def stop(self):
        self._server.shutdown()
        self._server.server_close()


def closed_port_tile_url():
    """A tile URL template on a local port nothing listens on (a tile server out of reach)."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    return "http://127.0.0.1:%d/{z}/{x}/{y}.png" % port
