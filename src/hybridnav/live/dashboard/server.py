"""The dashboard's web server: FastAPI on uvicorn, the page, and the WebSocket ``/ws``.

:func:`serve_dashboard` starts a server for a provider (:mod:`hybridnav.live.dashboard.provider`)
on a thread of its own and returns a :class:`DashboardServer` (``url``, ``stop()``); the command
line prints the address.  :func:`create_app` is the ASGI app (tests drive it with FastAPI's
TestClient).

Endpoints: ``/`` the page, ``/static/dashboard.js``, ``/static/dashboard.css`` (package data),
``/static/plotly.min.js`` (read from the installed plotly package), ``/ws`` the push stream and
the controls, and the map's tiles: ``/map/tiles?east_min_m=&east_max_m=&north_min_m=&north_max_m=``
(the layout images of the tiles covering that extent of the map, :meth:`DashboardFeed.map_tiles`,
offered only once the first of them could be fetched: otherwise none, ``offline`` and the reason)
and ``/map/tile/{z}/{x}/{y}.png``, each tile fetched by this server from the tile server of
``tile_url`` (default :data:`hybridnav.io.map_tiles.TILE_URL`) and kept in memory
(:data:`TILE_CACHE`), so that the page loads nothing from another origin and works behind the
token; offline the fetch fails (502, the reason in the body; after a failure the server does not
try again for :data:`TILE_RETRY_S`) and the page keeps its east/north metre grid.  Nothing else is
served: no endpoint takes a path, reads or writes a file of the session (figures are saved by
the browser itself).

Security: the default bind is 127.0.0.1; a non-loopback host needs a token
(:func:`check_bind`).  With a token every request carries it (``?token=``, the ``hybridnav_token``
cookie the page sets, or ``Authorization: Bearer``): none is 401, a wrong one 403, on HTTP and on
the WebSocket handshake.  The WebSocket also refuses (403) an ``Origin`` that is not the page's
own (``http://<Host header>``), so another site open in the browser cannot drive the filter.

The stream: one task sends every connected page the same ``update`` message when the feed has
something new (:data:`COALESCE_S` after it, so that a burst goes in one message), at most
:data:`MAX_MESSAGES_PER_S` a second (and a status refresh every :data:`STATUS_EVERY_S` when
nothing arrives).  Message schema: docs/formats.md, "Dashboard".
"""

import asyncio
import hmac
import ipaddress
import json
import math
import threading
import time
from collections import OrderedDict
from importlib.resources import files
from pathlib import Path
from urllib.parse import urlsplit

from hybridnav.io.map_tiles import TILE_ATTRIBUTION, TILE_URL, TileError, check_tile_url, fetch_tile, tile_address

MAX_MESSAGES_PER_S = 25.0  # above the paced slices' 20 a second, so a message never waits for the next slot
COALESCE_S = 0.003  # after the feed wakes the sender: what arrives this soon after goes in the same message
BURST_MESSAGES = 5  # the rate limit is a token bucket: this many may go back to back
STATUS_EVERY_S = 0.5
#: Updates a page that acknowledges them (``{"type": "ack", "seq": n}``) may have unacknowledged;
#: beyond it the next ones are merged into one, sent at its next acknowledgement (a slow page
#: draws less rather than queueing seconds of messages ahead of a control's reply).
MAX_IN_FLIGHT = 2
TOKEN_COOKIE = "hybridnav_token"
ROOT_ID = "hybridnav-dashboard"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
TILE_CACHE = 512  # tiles kept in memory (a raster tile is 5-40 kB)
TILE_RETRY_S = 10.0  # after a failed tile fetch, tiles are refused this long without trying
MAP_MAX_TILES = 36  # most tiles under the map's view


class DashboardError(ValueError):
    """The dashboard cannot be served as asked (the message says why)."""


def is_loopback(host):
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(host, token):
    """Raise :class:`DashboardError` for a non-loopback ``host`` without a ``token``."""
    if not is_loopback(host) and not token:
        raise DashboardError("--host %s is reachable from other machines: give --token TOKEN (every request and the "
                             "WebSocket must carry it), or bind 127.0.0.1" % host)


def plotly_js_path():
    """plotly.js of the installed plotly package (``plotly/package_data/plotly.min.js``)."""
    import plotly

    path = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    if not path.is_file():
        raise DashboardError("plotly.js not found at %s (reinstall plotly: pip install 'hybridnav[all]')" % path)
    return path


def _static(name):
    return files("hybridnav.live.dashboard").joinpath("static", name).read_text(encoding="utf-8")


def _json_default(obj):
    if hasattr(obj, "item"):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError("not JSON-able: %r" % (obj,))


def _clean(obj):
    """NaN and inf as None (JSON has neither)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def dumps(message):
    """A message as JSON text (NaN as null)."""
    return json.dumps(_clean(message), default=_json_default, separators=(",", ":"), allow_nan=False)


class _TileRelay:
    """The tiles of one tile server, fetched on demand and kept (the newest :data:`TILE_CACHE`)."""

    def __init__(self, url_template):
        from hybridnav import __version__

        self.url_template = url_template
        self.user_agent = "hybridnav/%s (dashboard)" % __version__
        self._cache = OrderedDict()
        self._lock = threading.Lock()
        self._failed_at = None
        self._failure = None

    def tile(self, z, x, y):
        """``(bytes, content type)`` of tile ``z/x/y``; raises :class:`TileError` when it cannot be had."""
        key = tile_address(z, x, y)
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
            if self._failed_at is not None and time.monotonic() - self._failed_at < TILE_RETRY_S:
                raise TileError("%s (not tried again for %g s)" % (self._failure, TILE_RETRY_S))
        try:
            got = fetch_tile(self.url_template, *key, user_agent=self.user_agent)
        except TileError as exc:
            with self._lock:
                self._failed_at, self._failure = time.monotonic(), str(exc)
            raise
        with self._lock:
            self._failed_at = None
            self._cache[key] = got
            while len(self._cache) > TILE_CACHE:
                self._cache.popitem(last=False)
        return got


def create_app(provider, token=None, tile_url=TILE_URL):
    """The FastAPI app of the dashboard of ``provider`` (module docstring); ``tile_url`` the map
    tiles' URL template (``{z}``, ``{x}``, ``{y}``), None for no tiles."""
    from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
    from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, PlainTextResponse, Response

    from hybridnav.live.dashboard.controls import ControlRefused, apply_control, parse_control

    app = FastAPI(title="hybridnav dashboard", docs_url=None, redoc_url=None, openapi_url=None)
    hub = _Hub(provider)
    app.state.hub = hub
    plotly_path = plotly_js_path()
    relay = None if tile_url is None else _TileRelay(check_tile_url(tile_url))
    hub.map_tiles = relay is not None

    def token_problem(query, cookies, headers):
        """None when the token is right (or none is needed), else (status, reason)."""
        if not token:
            return None
        given = query.get("token") or cookies.get(TOKEN_COOKIE)
        auth = headers.get("authorization", "")
        if given is None and auth.lower().startswith("bearer "):
            given = auth[7:].strip()
        if not given:
            return 401, "a token is needed: open the address with ?token=TOKEN"
        if not hmac.compare_digest(str(given).encode(), str(token).encode()):
            return 403, "wrong token"
        return None

    @app.middleware("http")
    async def require_token(request: Request, call_next):
        problem = token_problem(request.query_params, request.cookies, request.headers)
        if problem is not None:
            return PlainTextResponse(problem[1], status_code=problem[0])
        response = await call_next(request)
        if token and request.query_params.get("token"):
            response.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
        # a tile stays the same: the browser may keep it (private: it came through the token)
        tile = request.url.path.startswith("/map/tile/") and response.status_code == 200
        response.headers["Cache-Control"] = "private, max-age=86400" if tile else "no-store"
        response.headers["X-Content-Type-Options"] = "nosniff"
        return response

    @app.get("/", response_class=HTMLResponse)
    def page():
        return HTMLResponse(_static("index.html"))

    @app.get("/static/dashboard.js")
    def script():
        return Response(_static("dashboard.js"), media_type="text/javascript")

    @app.get("/static/dashboard.css")
    def style():
        return Response(_static("dashboard.css"), media_type="text/css")

    @app.get("/static/plotly.min.js")
    def plotly_js():
        return FileResponse(plotly_path, media_type="text/javascript")

    @app.get("/map/tiles")
    def map_tiles(east_min_m: float, east_max_m: float, north_min_m: float, north_max_m: float):
        if relay is None:
            return JSONResponse({"images": [], "attribution": None, "offline": False,
                                 "reason": "map tiles are off (--tiles none)"})
        extent = (east_min_m, east_max_m, north_min_m, north_max_m)
        if not all(math.isfinite(v) for v in extent) or east_min_m > east_max_m or north_min_m > north_max_m:
            return PlainTextResponse("map extent %r: expected finite east_min_m <= east_max_m and north_min_m <= "
                                     "north_max_m [m]" % (extent,), status_code=400)
        images = provider.feed.map_tiles(*extent, url_template="map/tile/{z}/{x}/{y}.png", max_tiles=MAP_MAX_TILES)
        attribution = (TILE_ATTRIBUTION if relay.url_template == TILE_URL
                       else "from %s" % urlsplit(relay.url_template).hostname)
        if images:  # offered only when the tile server answers (its first tile, kept for the page)
            z, x, y = (int(v) for v in images[0]["source"][:-len(".png")].split("/")[-3:])
            try:
                relay.tile(z, x, y)
            except TileError as exc:
                return JSONResponse({"images": [], "attribution": attribution, "offline": True,
                                     "reason": "no map tiles, offline (%s)" % exc})
        return JSONResponse({"images": images, "attribution": attribution, "offline": False, "reason": None})

    @app.get("/map/tile/{z}/{x}/{y}.png")
    def map_tile(z: int, x: int, y: int):
        if relay is None:
            return PlainTextResponse("map tiles are off (--tiles none)", status_code=404)
        try:
            tile_address(z, x, y)
        except TileError as exc:
            return PlainTextResponse(str(exc), status_code=400)
        try:
            data, content_type = relay.tile(z, x, y)
        except TileError as exc:  # offline, or the tile server refused
            return PlainTextResponse(str(exc), status_code=502)
        return Response(data, media_type=content_type)

    @app.websocket("/ws")
    async def stream(ws: WebSocket):
        problem = token_problem(ws.query_params, ws.cookies, ws.headers)
        origin = ws.headers.get("origin")
        host = ws.headers.get("host")
        if problem is None and origin is not None and origin not in ("http://%s" % host, "https://%s" % host):
            problem = (403, "cross-origin WebSocket refused (Origin %s, page http://%s)" % (origin, host))
        if problem is not None:
            await ws.send_denial_response(PlainTextResponse(problem[1], status_code=problem[0]))
            return
        await ws.accept()
        hub.ensure_started()
        lock = asyncio.Lock()  # one send at a time on this socket: the replies here, the updates in the hub's task
        async with lock:
            await ws.send_text(dumps(hub.hello()))
        hub.clients[ws] = lock
        try:
            while True:
                text = await ws.receive_text()
                if hub.acknowledged(ws, text):
                    continue
                reply = dumps(hub.handle(text, parse_control, apply_control, ControlRefused))
                async with lock:
                    await ws.send_text(reply)
        except WebSocketDisconnect:
            pass
        finally:
            hub.forget(ws)

    return app


def _joined(old, new, limit):
    """Two column dicts of one series, one after the other, the newest ``limit`` rows."""
    if not old:
        return new
    if not new:
        return old
    return {k: (old.get(k, []) + new.get(k, []))[-limit:] for k in new}


def merged_update(old, new):
    """One ``update`` message holding what ``old`` and then ``new`` carry (the newer status and seq;
    at most the feed's bound of rows of each series and its log length)."""
    from hybridnav.live.dashboard.feed import LOG_LINES, MAX_PENDING

    if old is None:
        return new
    out = dict(new)
    for part in ("solutions", "imu"):
        a, b = old.get(part, {}), new.get(part, {})
        if a or b:
            out[part] = {name: _joined(a.get(name), b.get(name), MAX_PENDING) for name in {**a, **b}}
    if old.get("fixes") or new.get("fixes"):
        out["fixes"] = _joined(old.get("fixes"), new.get("fixes"), MAX_PENDING)
    if old.get("log") or new.get("log"):
        out["log"] = (old.get("log", []) + new.get("log", []))[-LOG_LINES:]
    return out


class _Hub:
    """The connected pages, the one sending task, the control replies."""

    def __init__(self, provider):
        self.provider = provider
        self.clients = {}  # WebSocket -> the lock of its sends
        self.in_flight = {}  # WebSocket of a page that acknowledges -> its updates not yet acknowledged
        self.held = {}  # WebSocket -> the update merged for it while MAX_IN_FLIGHT were unacknowledged
        self.seq = 0
        self.map_tiles = False  # the page may ask for map tiles (create_app: a tile server is set)
        self.closing = False  # DashboardServer.stop: the updates say so, the pages ask for nothing more
        self._task = None
        self._wake = None
        self._loop = None

    def hello(self):
        p = self.provider
        return {"type": "hello", "root_id": ROOT_ID, "imus": p.imu_names(), "settings": p.settings(),
                "status": p.status(), "log": p.feed.recent_log(include_pending=False),
                "limits": {"max_messages_per_s": MAX_MESSAGES_PER_S}, "map_tiles": self.map_tiles}

    def ensure_started(self):
        if self._task is None:
            self._loop = asyncio.get_running_loop()
            self._wake = asyncio.Event()
            self.provider.feed.listeners.append(self.poke)
            self._task = self._loop.create_task(self._send_loop())

    def acknowledged(self, ws, text):
        """True when ``text`` is a page's ``{"type": "ack", "seq": n}`` (then counted; a held update
        goes out at the sender's next turn)."""
        if not text.startswith('{"type":"ack"'):
            return False
        try:
            msg = json.loads(text)
        except ValueError:
            return False
        if not isinstance(msg, dict) or msg.get("type") != "ack":
            return False
        self.in_flight[ws] = max(0, self.in_flight.get(ws, 1) - 1)
        if ws in self.held:
            self.poke()
        return True

    def forget(self, ws):
        self.clients.pop(ws, None)
        self.in_flight.pop(ws, None)
        self.held.pop(ws, None)

    def poke(self):
        """Wake the sender (from any thread: the feed's writers, an acknowledgement, the server's stop)."""
        loop, wake = self._loop, self._wake
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(wake.set)
            except RuntimeError:
                pass  # the loop is closing

    async def _send_loop(self):
        # a token bucket: on average at most MAX_MESSAGES_PER_S, a message at once while under it
        # (a fixed minimum interval at the data's own 20 Hz would drift against it and delay every row)
        tokens = float(BURST_MESSAGES)
        refilled = time.monotonic()
        while True:
            try:
                await asyncio.wait_for(self._wake.wait(), timeout=STATUS_EVERY_S)
            except asyncio.TimeoutError:
                pass
            now = time.monotonic()
            tokens = min(float(BURST_MESSAGES), tokens + (now - refilled) * MAX_MESSAGES_PER_S)
            refilled = now
            # one message for a burst (the slices of every IMU pushed back to back)
            await asyncio.sleep(max((1.0 - tokens) / MAX_MESSAGES_PER_S, COALESCE_S))
            now = time.monotonic()
            tokens = min(float(BURST_MESSAGES), tokens + (now - refilled) * MAX_MESSAGES_PER_S) - 1.0
            refilled = now
            self._wake.clear()
            message = self.provider.feed.drain()
            if not self.clients:
                continue
            self.seq += 1
            message.update({"type": "update", "seq": self.seq, "status": self.provider.status()})
            if self.closing:
                message["closing"] = True
            text = dumps(message)
            for ws, lock in list(self.clients.items()):
                out = text
                if ws in self.in_flight:  # a page that acknowledges: at most MAX_IN_FLIGHT unacknowledged
                    if self.in_flight[ws] >= MAX_IN_FLIGHT:
                        self.held[ws] = merged_update(self.held.get(ws), message)
                        continue
                    if ws in self.held:
                        out = dumps(merged_update(self.held.pop(ws), message))
                    self.in_flight[ws] += 1
                try:
                    async with lock:
                        await ws.send_text(out)
                except Exception:  # a page that went away: dropped, the others go on
                    self.forget(ws)

    def handle(self, text, parse_control, apply_control, ControlRefused):
        """The reply to one text message of a page."""
        feed = self.provider.feed
        try:
            msg = json.loads(text)
        except ValueError as exc:
            feed.log("control", "refused: not JSON (%s)" % exc)
            return {"type": "reply", "id": None, "ok": False, "error": "not JSON: %s" % exc}
        ident = msg.get("id") if isinstance(msg, dict) else None
        if not isinstance(msg, dict) or msg.get("type") != "control":
            error = "expected {\"type\": \"control\", \"id\": n, \"control\": {...}}"
            feed.log("control", "refused: %s" % error)
            return {"type": "reply", "id": ident, "ok": False, "error": error}
        try:
            control = parse_control(msg.get("control"))
            line = apply_control(self.provider, control)
        except ControlRefused as exc:
            feed.log("control", "refused: %s" % exc)
            return {"type": "reply", "id": ident, "ok": False, "error": str(exc)}
        feed.log("control", line)
        return {"type": "reply", "id": ident, "ok": True, "message": line, "status": self.provider.status()}


class DashboardServer:
    """A running dashboard: ``url``, ``host``, ``port``; :meth:`stop` ends it."""

    def __init__(self, provider, host=DEFAULT_HOST, port=DEFAULT_PORT, token=None, tile_url=TILE_URL):
        import uvicorn

        check_bind(host, token)
        self.provider = provider
        self.token = token
        try:
            self.app = create_app(provider, token, tile_url)
        except TileError as exc:
            raise DashboardError("--tiles: %s" % exc) from None
        self.config = uvicorn.Config(self.app, host=host, port=int(port), log_level="warning", access_log=False,
                                     ws="websockets-sansio", lifespan="off")
        self.server = uvicorn.Server(self.config)
        self.host = host
        self.port = int(port)
        self._thread = None

    @property
    def url(self):
        host = "[%s]" % self.host if ":" in self.host else self.host
        return "http://%s:%d/%s" % (host, self.port, "" if not self.token else "?token=%s" % self.token)

    def start(self, timeout_s=10.0):
        """Serve on a thread; returns once the socket listens (raises :class:`DashboardError` if it cannot)."""
        self._thread = threading.Thread(target=self.server.run, name="hybridnav-dashboard", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self.server.started:
            if not self._thread.is_alive():
                raise DashboardError("cannot serve the dashboard on %s:%d (is the port in use?)" % (self.host,
                                                                                                     self.port))
            if time.monotonic() > deadline:
                raise DashboardError("the dashboard server did not start within %g s" % timeout_s)
            time.sleep(0.02)
        if self.port == 0:  # an ephemeral port: the one the socket got
            self.port = self.server.servers[0].sockets[0].getsockname()[1]
        return self

    def stop(self, flush_timeout_s=5.0):
        """Stop serving (closes the pages' WebSockets), once the connected pages have had one more
        ``update`` (what the feed holds now: the run's last rows and log lines) and those that
        acknowledge have taken in everything (nothing held back for them), or after ``flush_timeout_s``.

        That update says ``"closing": true``: a page that has it asks for no more map tiles and does
        not reconnect, so that nothing it asks for meets a closed port."""
        hub = self.app.state.hub
        hub.closing = True  # before ``sent``: every update the wait below counts carries it
        if hub.clients and self._thread is not None and self._thread.is_alive():
            sent = hub.seq
            hub.poke()
            deadline = time.monotonic() + flush_timeout_s
            # one more update, and nothing held for or unacknowledged by a page that acknowledges
            while hub.clients and time.monotonic() < deadline and (
                    hub.seq <= sent or hub.held or any(hub.in_flight.values())):
                time.sleep(0.02)
            # and written to the sockets: what stays in a transport's buffer is lost when the loop ends
            while time.monotonic() < deadline and any(
                    getattr(c, "transport", None) is not None and c.transport.get_write_buffer_size()
                    for c in list(self.server.server_state.connections)):
                time.sleep(0.02)
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10.0)


def serve_dashboard(provider, host=DEFAULT_HOST, port=DEFAULT_PORT, token=None, tile_url=TILE_URL):
    """Start the dashboard of ``provider`` on ``host:port`` (a thread); returns the :class:`DashboardServer`.
    ``tile_url``: the map tiles' URL template, None for none (module docstring).

    Raises :class:`DashboardError` for a non-loopback host without a token, a port in use, or a
    tile URL that is not an http(s) template with ``{z}``, ``{x}``, ``{y}``."""
    return DashboardServer(provider, host, port, token, tile_url).start()
