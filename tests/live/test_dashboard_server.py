"""The dashboard server: the page and its assets (no CDN), the token on HTTP and on the WebSocket, the
same-origin check, control validation (refused with nothing changed; accepted ones logged with their
time), the map tiles passed on from a tile server (and the metre grid when it is out of reach), and the
same over a real uvicorn on a socket."""

import json
import socket

import httpx
import numpy as np
import pytest
from dashboard_helpers import SCENARIO, T0_S, TileServer, closed_port_tile_url, provider_with_pipeline
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse
from typer.testing import CliRunner

from hybridnav.cli import app as cli_app
from hybridnav.core.stream import ROW_ALT, ROW_LAT, ROW_LON, ROW_SIZE, ROW_T
from hybridnav.fusion.rows import imu_rows_from_columns
from hybridnav.live.dashboard.server import (TILE_RETRY_S, DashboardError, check_bind, create_app, plotly_js_path,
                                             serve_dashboard)

TOKEN = "s3cret-token"


@pytest.fixture()
def provider():
    p, pipe = provider_with_pipeline()
    # one second of a resting IMU on each channel, so the controls have a data time
    n = 100
    t = T0_S + np.arange(n) / 100.0
    cols = {"t_s": t, "acc_x_mps2": np.zeros(n), "acc_y_mps2": np.zeros(n), "acc_z_mps2": np.full(n, -9.81),
            "gyro_x_radps": np.zeros(n), "gyro_y_radps": np.zeros(n), "gyro_z_radps": np.zeros(n),
            "roll_rad": np.zeros(n), "pitch_rad": np.zeros(n), "yaw_rad": np.zeros(n)}
    for imu in ("mti", "inemo"):
        pipe.push_imu_rows(imu, imu_rows_from_columns(cols))
    return p


def test_the_page_and_its_assets_come_from_the_server_only(provider):
    client = TestClient(create_app(provider))
    page = client.get("/")
    assert page.status_code == 200 and 'id="hybridnav-dashboard"' in page.text
    assert "http://" not in page.text and "https://" not in page.text  # no CDN, nothing from elsewhere
    js = client.get("/static/plotly.min.js")
    assert js.status_code == 200 and js.content == plotly_js_path().read_bytes()
    for asset in ("/static/dashboard.js", "/static/dashboard.css"):
        assert client.get(asset).status_code == 200
    for outside in ("/static/../../../etc/passwd", "/static/scenario_dashboard.toml", "/files/run.json"):
        assert client.get(outside).status_code == 404


def test_a_token_is_needed_on_every_http_request(provider):
    client = TestClient(create_app(provider, token=TOKEN))
    for path in ("/", "/static/dashboard.js", "/static/plotly.min.js"):
        assert client.get(path).status_code == 401
        assert client.get(path, params={"token": "wrong"}).status_code == 403
        assert client.get(path, headers={"Authorization": "Bearer wrong"}).status_code == 403
        assert client.get(path, headers={"Authorization": "Bearer %s" % TOKEN}).status_code == 200
    opened = client.get("/", params={"token": TOKEN})
    assert opened.status_code == 200 and "hybridnav_token" in opened.cookies
    assert client.get("/static/dashboard.js").status_code == 200  # the page's own requests: the cookie


def test_a_token_is_needed_on_the_websocket(provider):
    client = TestClient(create_app(provider, token=TOKEN))
    with pytest.raises(WebSocketDenialResponse) as missing:
        with client.websocket_connect("/ws"):
            pass
    assert missing.value.status_code == 401
    with pytest.raises(WebSocketDenialResponse) as wrong:
        with client.websocket_connect("/ws?token=nope"):
            pass
    assert wrong.value.status_code == 403
    with client.websocket_connect("/ws?token=%s" % TOKEN) as ws:
        hello = json.loads(ws.receive_text())
    assert hello["type"] == "hello" and hello["imus"] == ["mti", "inemo"]


def test_a_websocket_from_another_origin_is_refused(provider):
    client = TestClient(create_app(provider))
    with pytest.raises(WebSocketDenialResponse) as refused:
        with client.websocket_connect("/ws", headers={"Origin": "http://evil.example"}):
            pass
    assert refused.value.status_code == 403
    with client.websocket_connect("/ws", headers={"Origin": "http://testserver"}) as ws:
        assert json.loads(ws.receive_text())["type"] == "hello"


def _reply(ws, message):
    ws.send_text(message if isinstance(message, str) else json.dumps(message))
    while True:
        got = json.loads(ws.receive_text())
        if got["type"] == "reply":
            return got


@pytest.mark.parametrize("message, error", [
    ("{not json", "not JSON"),
    ({"type": "control", "id": 1}, "control: expected a JSON object"),
    ({"type": "control", "id": 2, "control": {"kind": "switch", "name": "updates_enabled", "value": "off"}}, "value"),
    ({"type": "control", "id": 3, "control": {"kind": "parameter", "name": "vcov_scale", "value": 1e9,
                                              "imu": "mti"}}, "within"),
    ({"type": "control", "id": 4, "control": {"kind": "parameter", "name": "vcov_scale", "value": -1.0}}, "within"),
    ({"type": "control", "id": 5, "control": {"kind": "parameter", "name": "hcov_scale", "value": 2.0,
                                              "imu": "mti"}}, "shared"),
    ({"type": "control", "id": 6, "control": {"kind": "parameter", "name": "pcov_scale", "value": 2.0,
                                              "imu": "nosuch"}}, "not an IMU"),
    ({"type": "control", "id": 7, "control": {"kind": "parameter", "name": "qcov", "value": 2.0}}, "name"),
    ({"type": "control", "id": 8, "control": {"kind": "switch", "name": "force_fix", "value": True, "x": 1}},
     "Extra inputs"),
    ({"type": "control", "id": 9, "control": {"kind": "recording", "on": True}}, "no recorder"),
    ({"type": "control", "id": 10, "control": {"kind": "device_settings", "device": "mti", "enabled": True,
                                               "port": "/dev/ttyUSB0", "baud": 115200, "protocol": "xsens",
                                               "rate_hz": 100.0}}, "cannot change while it runs"),
    ({"type": "control", "id": 11, "control": {"kind": "device_settings", "device": "mti", "enabled": True,
                                               "port": "/dev/ttyUSB0", "baud": 12345, "protocol": "xsens",
                                               "rate_hz": 100.0}}, "baud"),
    ({"type": "control", "id": 12, "control": {"kind": "scenario", "file": "../../etc/passwd"}}, "file"),
])
def test_bad_controls_are_refused_with_a_message_and_change_nothing(provider, message, error):
    client = TestClient(create_app(provider))
    before = provider.status()
    with client.websocket_connect("/ws") as ws:
        json.loads(ws.receive_text())
        reply = _reply(ws, message)
    assert reply["ok"] is False and error in reply["error"]
    if isinstance(message, dict):
        assert reply["id"] == message["id"]
    assert provider.controls.log == []
    after = provider.status()
    for key in ("updates_enabled", "force_fix", "parameters", "recording"):
        assert after[key] == before[key]
    assert any(line["text"].startswith("refused") for line in provider.feed.recent_log())


def test_accepted_controls_change_the_pipeline_and_are_logged_with_their_time(provider):
    client = TestClient(create_app(provider))
    now = provider.controls.now_s
    with client.websocket_connect("/ws") as ws:
        json.loads(ws.receive_text())
        off = _reply(ws, {"type": "control", "id": 1, "control": {"kind": "switch", "name": "updates_enabled",
                                                                  "value": False}})
        vcov = _reply(ws, {"type": "control", "id": 2, "control": {"kind": "parameter", "name": "vcov_scale",
                                                                   "value": 4, "imu": "inemo"}})
    assert off["ok"] and vcov["ok"]
    assert vcov["status"]["updates_enabled"] is False
    assert vcov["status"]["parameters"]["vcov_scale"] == {"mti": 1.0, "inemo": 4.0}
    assert provider.controls.log == [(now, "updates_enabled", False, None), (now, "vcov_scale", 4.0, "inemo")]
    texts = [line["text"] for line in provider.feed.recent_log() if line["kind"] == "control"]
    assert texts == [off["message"], vcov["message"]] and "%.3f" % now in texts[0]


def test_a_non_loopback_bind_needs_a_token():
    with pytest.raises(DashboardError, match="--token"):
        check_bind("0.0.0.0", None)
    with pytest.raises(DashboardError, match="--token"):
        check_bind("192.168.1.20", "")
    check_bind("127.0.0.1", None)
    check_bind("::1", None)
    check_bind("0.0.0.0", TOKEN)


def test_the_command_refuses_a_non_loopback_bind_without_a_token_before_running(tmp_path):
    out = tmp_path / "run"
    result = CliRunner().invoke(cli_app, ["run", str(SCENARIO), "--out", str(out), "--realtime", "--dashboard",
                                          "--host", "0.0.0.0"])
    assert result.exit_code == 2
    assert "--token" in result.stderr and "0.0.0.0" in result.stderr
    assert not out.exists()  # refused at once: nothing ran


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_real_uvicorn_checks_the_token_and_streams(provider):
    import asyncio

    import websockets

    server = serve_dashboard(provider, "127.0.0.1", _free_port(), TOKEN)
    try:
        base = "http://127.0.0.1:%d" % server.port
        assert httpx.get(base + "/").status_code == 401
        assert httpx.get(base + "/?token=wrong").status_code == 403
        page = httpx.get(server.url)
        assert page.status_code == 200 and 'id="hybridnav-dashboard"' in page.text

        async def talk():
            ws_base = "ws://127.0.0.1:%d/ws" % server.port
            for query, status in (("", 401), ("?token=wrong", 403)):
                with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
                    async with websockets.connect(ws_base + query):
                        pass
                assert refused.value.response.status_code == status
            async with websockets.connect(ws_base + "?token=" + TOKEN,
                                          origin="http://127.0.0.1:%d" % server.port) as ws:
                hello = json.loads(await ws.recv())
                assert hello["type"] == "hello"
                provider.feed.log("message", "hello from the test")
                while True:
                    update = json.loads(await asyncio.wait_for(ws.recv(), 5.0))
                    if update["type"] == "update" and update.get("log"):
                        return update

        update = asyncio.run(talk())
        assert update["log"][-1]["text"] == "hello from the test"
        assert update["status"]["solutions"].keys() == {"mti-corrected", "inemo-corrected"}
    finally:
        server.stop()
    with pytest.raises(httpx.ConnectError):
        httpx.get(server.url, timeout=1.0)


def test_a_page_that_acknowledges_gets_at_most_two_updates_ahead_and_then_one_merged(provider):
    import time

    from hybridnav.live.dashboard.server import MAX_IN_FLIGHT

    app = create_app(provider)
    with TestClient(app).websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        ws.send_text(json.dumps({"type": "ack", "seq": 0}, separators=(",", ":")))  # this page acknowledges
        hub = app.state.hub
        deadline = time.monotonic() + 10.0
        while not hub.in_flight and time.monotonic() < deadline:
            time.sleep(0.01)
        lines = ["line %d" % k for k in range(12)]
        for text in lines:  # a slow page: nothing acknowledged while these arrive
            provider.feed.log("message", text)
            time.sleep(0.08)
        got = [ws.receive_json() for _ in range(MAX_IN_FLIGHT)]
        while not hub.held and time.monotonic() < deadline:
            time.sleep(0.01)
        assert hub.in_flight and list(hub.in_flight.values()) == [MAX_IN_FLIGHT]
        ws.send_text(json.dumps({"type": "ack", "seq": got[0]["seq"]}, separators=(",", ":")))
        def ours(m):
            return [line["text"] for line in m.get("log", []) if line["text"].startswith("line ")]

        while sum(len(ours(m)) for m in got) < len(lines):
            got.append(ws.receive_json())
            ws.send_text(json.dumps({"type": "ack", "seq": got[-1]["seq"]}, separators=(",", ":")))
        assert all(m["type"] == "update" for m in got)
        assert [t for m in got for t in ours(m)] == lines  # every line once, in order
        assert len(ours(got[MAX_IN_FLIGHT])) >= 3  # the held ones went out merged, at the acknowledgement


def test_the_last_update_before_the_server_stops_says_it_is_closing(provider):
    """``stop`` sends one more update, marked ``closing``, and waits for its acknowledgement: a page
    that has it asks for nothing more (no tiles, no reconnecting), so nothing meets the closed port."""
    import asyncio
    import threading

    import websockets

    server = serve_dashboard(provider, "127.0.0.1", _free_port(), TOKEN)
    stopper = threading.Thread(target=server.stop, kwargs={"flush_timeout_s": 10.0})

    async def talk():
        async with websockets.connect("ws://127.0.0.1:%d/ws?token=%s" % (server.port, TOKEN),
                                      origin="http://127.0.0.1:%d" % server.port) as ws:
            assert json.loads(await ws.recv())["type"] == "hello"
            await ws.send(json.dumps({"type": "ack", "seq": 0}, separators=(",", ":")))
            provider.feed.log("message", "before the stop")
            updates = []
            while not updates or "before the stop" not in [x["text"] for u in updates for x in u.get("log", [])]:
                updates.append(json.loads(await asyncio.wait_for(ws.recv(), 5.0)))
                await ws.send(json.dumps({"type": "ack", "seq": updates[-1]["seq"]}, separators=(",", ":")))
            assert not any(u.get("closing") for u in updates)
            stopper.start()
            try:
                while True:
                    update = json.loads(await asyncio.wait_for(ws.recv(), 5.0))
                    await ws.send(json.dumps({"type": "ack", "seq": update["seq"]}, separators=(",", ":")))
                    if update.get("closing"):
                        return update
            except websockets.exceptions.ConnectionClosed:
                pytest.fail("the server closed without an update saying so")

    try:
        last = asyncio.run(talk())
        assert last["type"] == "update" and last["closing"] is True
        stopper.join(timeout=15.0)
        assert not stopper.is_alive()
    finally:
        if not stopper.is_alive():
            server.stop()
    with pytest.raises(httpx.ConnectError):
        httpx.get(server.url, timeout=1.0)


def _positions(provider, lat_deg=43.7200, lon_deg=10.4000):
    """Two solution rows 300 m apart written to the provider's feed: the map has an origin and an extent."""
    rows = np.zeros((2, ROW_SIZE))
    rows[:, ROW_T] = T0_S + np.array([0.0, 1.0])
    rows[:, ROW_LAT] = [lat_deg, lat_deg + 0.0027]
    rows[:, ROW_LON] = lon_deg
    rows[:, ROW_ALT] = 10.0
    provider.feed.write("mti-corrected", rows)
    return provider.feed.drain()["solutions"]["mti-corrected"]


def test_the_map_tiles_come_through_the_server_from_the_tile_server(provider):
    tile_server = TileServer()
    try:
        client = TestClient(create_app(provider, tile_url=tile_server.url))
        extent = {"east_min_m": -50.0, "east_max_m": 50.0, "north_min_m": -10.0, "north_max_m": 310.0}
        assert client.get("/map/tiles", params=extent).json()["images"] == []  # no position yet
        cols = _positions(provider)
        answer = client.get("/map/tiles", params=extent).json()
        assert answer["attribution"] == "from 127.0.0.1" and answer["offline"] is False
        images = answer["images"]
        assert 1 <= len(images) <= 36 and all(img["source"].startswith("map/tile/") for img in images)
        first = tuple(int(v) for v in images[0]["source"][:-4].split("/")[-3:])
        assert tile_server.requested == [first]  # offered once the tile server answered
        # each position lies in its tile (the slippy-map formula), and that tile is served
        for lat, east, north in zip((43.7200, 43.7227), cols["east_m"], cols["north_m"]):
            z = int(images[0]["source"].split("/")[2])
            n = 2 ** z
            tx, ty = int((10.4 + 180.0) / 360.0 * n), int((1.0 - np.arcsinh(np.tan(np.radians(lat))) / np.pi) / 2.0 * n)
            img = [i for i in images if i["source"] == "map/tile/%d/%d/%d.png" % (z, tx, ty)][0]
            assert img["x"] <= east <= img["x"] + img["sizex"] and img["y"] - img["sizey"] <= north <= img["y"]
        got = client.get("/" + img["source"])
        assert got.status_code == 200 and got.headers["content-type"] == "image/png"
        assert got.content[:8] == b"\x89PNG\r\n\x1a\n"
        assert got.headers["cache-control"].startswith("private")
        assert client.get("/" + img["source"]).content == got.content
        fetched = [first] + ([] if (z, tx, ty) == first else [(z, tx, ty)])
        assert tile_server.requested == fetched  # each tile fetched once: again, from the server's memory
        for bad in ("/map/tile/25/0/0.png", "/map/tile/3/8/0.png", "/map/tile/3/0/-1.png"):
            refused = client.get(bad)
            assert refused.status_code == 400 and "expected" in refused.text
        assert client.get("/map/tiles", params=dict(extent, east_min_m="nan")).status_code == 400
        assert tile_server.requested == fetched
    finally:
        tile_server.stop()


def test_an_unreachable_tile_server_means_no_tiles_offered_and_a_502_naming_it(provider):
    url = closed_port_tile_url()
    client = TestClient(create_app(provider, tile_url=url))
    _positions(provider)
    answer = client.get("/map/tiles", params={"east_min_m": -50, "east_max_m": 50, "north_min_m": -10,
                                              "north_max_m": 310}).json()
    assert answer["images"] == [] and answer["offline"] is True
    assert url.split("/{z}")[0] in answer["reason"]  # names the tile server it could not reach
    failed = client.get("/map/tile/15/17330/11975.png")
    assert failed.status_code == 502 and ("not tried again for %g s" % TILE_RETRY_S) in failed.text


def test_tiles_off_the_map_says_so_and_no_tile_is_served(provider):
    client = TestClient(create_app(provider, tile_url=None))
    _positions(provider)
    answer = client.get("/map/tiles", params={"east_min_m": 0, "east_max_m": 1, "north_min_m": 0, "north_max_m": 1})
    assert answer.json()["images"] == [] and "off" in answer.json()["reason"]
    assert client.get("/map/tile/3/0/0.png").status_code == 404


def test_the_tiles_need_the_token_too(provider):
    client = TestClient(create_app(provider, token=TOKEN, tile_url=closed_port_tile_url()))
    assert client.get("/map/tile/3/0/0.png").status_code == 401
    assert client.get("/map/tiles", params={"east_min_m": 0, "east_max_m": 1, "north_min_m": 0,
                                            "north_max_m": 1, "token": "wrong"}).status_code == 403


@pytest.mark.parametrize("tiles, expected", [("ftp://tiles.example/{z}/{x}/{y}.png", "http:// or https://"),
                                             ("https://tiles.example/{z}/{x}.png", "missing {y}")])
def test_the_command_refuses_a_tile_url_that_is_not_a_template(tmp_path, tiles, expected):
    out = tmp_path / "run"
    result = CliRunner().invoke(cli_app, ["run", str(SCENARIO), "--out", str(out), "--realtime", "--dashboard",
                                          "--port", "0", "--tiles", tiles])
    assert result.exit_code == 2
    assert "--tiles" in result.stderr and expected in result.stderr
    assert not out.exists()


def test_tiles_is_an_option_of_the_dashboard(tmp_path):
    result = CliRunner().invoke(cli_app, ["run", str(SCENARIO), "--out", str(tmp_path / "run"), "--tiles", "none"])
    assert result.exit_code == 2 and "options of --dashboard" in result.stderr
