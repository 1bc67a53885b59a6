"""The dashboard feed: positions in local Web Mercator metres (against pyproj), the distance from the
fix geodetic (against pymap3d), the map's tiles under the positions (the OSM tile formula), rows thinned and bounded whatever
the input rate, dead reckoning flagged after the last update, distance from the fix."""

import math

import numpy as np
import pymap3d
import pyproj

from hybridnav.core.stream import ROW_LAT, ROW_LON, ROW_ALT, ROW_SIZE, ROW_T, ROW_UPDATE
from hybridnav.live.dashboard.feed import DEAD_RECKONING_AFTER_S, MAX_PENDING, MIN_DT_S, DashboardFeed
from hybridnav.sensors.records import GnssFix

LAT0, LON0, H0 = 37.5245, 15.0710, 122.0
T0 = 1.7e9


def _rows(t_s, north_m, east_m, update=None):
    rows = np.zeros((len(t_s), ROW_SIZE))
    rows[:, ROW_T] = t_s
    for i, (n, e) in enumerate(zip(north_m, east_m)):
        rows[i, ROW_LAT], rows[i, ROW_LON], rows[i, ROW_ALT] = pymap3d.ned2geodetic(n, e, 0.0, LAT0, LON0, H0)
    if update is not None:
        rows[:, ROW_UPDATE] = update
    return rows


def test_positions_are_east_north_metres_about_the_first_fix():
    feed = DashboardFeed()
    feed.fix_arrived(GnssFix(t_s=T0, lat_deg=LAT0, lon_deg=LON0, alt_hae_m=H0, fix_quality=1, num_sats=9, hdop=0.9))
    north = np.array([0.0, 120.0, -300.0, 450.0])
    east = np.array([0.0, -80.0, 250.0, 600.0])
    rows = _rows(T0 + np.arange(4.0), north, east)
    feed.write("a-corrected", rows)
    cols = feed.drain()["solutions"]["a-corrected"]
    # the map: Web Mercator (EPSG:3857) about the first position, scaled by cos(lat0)
    mercator = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
    x0, y0 = mercator.transform(LON0, LAT0)
    x, y = mercator.transform(rows[:, ROW_LON], rows[:, ROW_LAT])
    scale = math.cos(math.radians(LAT0))
    np.testing.assert_allclose(cols["east_m"], (x - x0) * scale, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(cols["north_m"], (y - y0) * scale, rtol=1e-9, atol=1e-6)
    # ... whose metre is a metre on the ground near the origin (within 0.5 % here, 750 m out)
    np.testing.assert_allclose(cols["east_m"], east, rtol=5e-3, atol=0.01)
    np.testing.assert_allclose(cols["north_m"], north, rtol=5e-3, atol=0.01)
    # the distance from the fix is geodetic, not measured on the map
    np.testing.assert_allclose(cols["dist_from_fix_m"], np.hypot(north, east), rtol=1e-4, atol=0.01)
    assert feed.drain() == {}  # drained


def test_the_map_tiles_lie_under_the_positions_they_cover():
    """Each position falls inside the tile image whose slippy-map index the OSM formula gives for it,
    and the tiles asked for cover the extent asked, no more than the bound."""
    feed = DashboardFeed()
    assert feed.map_tiles(-10, 10, -10, 10, "tiles/{z}/{x}/{y}.png", 36) == []  # no position yet
    north = np.array([0.0, 120.0, -300.0, 450.0, 20.0])
    east = np.array([0.0, -80.0, 250.0, 600.0, -400.0])
    rows = _rows(T0 + np.arange(5.0), north, east)
    feed.write("a-corrected", rows)
    cols = feed.drain()["solutions"]["a-corrected"]
    e, n = np.array(cols["east_m"]), np.array(cols["north_m"])
    images = feed.map_tiles(e.min(), e.max(), n.min(), n.max(), "tiles/{z}/{x}/{y}.png", 36)
    assert 1 <= len(images) <= 36
    zooms = {int(img["source"].split("/")[1]) for img in images}
    assert len(zooms) == 1
    z = zooms.pop()
    by_tile = {tuple(int(v) for v in img["source"].rsplit(".", 1)[0].split("/")[2:]): img for img in images}

    def index(lat, lon, zoom):  # https://wiki.openstreetmap.org/wiki/Slippy_map_tilenames
        count = 2 ** zoom
        return (int((lon + 180.0) / 360.0 * count),
                int((1.0 - math.asinh(math.tan(math.radians(lat))) / math.pi) / 2.0 * count))

    for lat, lon, x, y in zip(rows[:, ROW_LAT], rows[:, ROW_LON], e, n):
        img = by_tile[index(lat, lon, z)]
        assert img["x"] <= x <= img["x"] + img["sizex"]
        assert img["y"] - img["sizey"] <= y <= img["y"]
    # the finest zoom within the bound: one level finer, the positions' extent takes more tiles than that
    (x_lo, y_hi), (x_hi, y_lo) = (index(rows[:, ROW_LAT].min(), rows[:, ROW_LON].min(), z + 1),
                                  index(rows[:, ROW_LAT].max(), rows[:, ROW_LON].max(), z + 1))
    assert (x_hi - x_lo + 1) * (y_hi - y_lo + 1) > 36


def test_rows_are_thinned_to_the_data_rate_and_bounded_between_drains():
    feed = DashboardFeed()
    n = 10_000  # 100 s at 100 Hz written before one drain (a --speed max run)
    t = T0 + np.arange(n) / 100.0
    rows = _rows(t[:1], [0.0], [0.0]).repeat(n, axis=0)
    rows[:, ROW_T] = t
    for block in np.array_split(rows, 37):
        feed.write("a-corrected", block)
    cols = feed.drain()["solutions"]["a-corrected"]
    assert len(cols["t_s"]) == MAX_PENDING  # the newest, one per 50 ms slot of data time
    slots = np.floor(np.array(cols["t_s"]) / MIN_DT_S)
    assert np.all(np.diff(slots) == 1.0) and slots[-1] == np.floor(t[-1] / MIN_DT_S)
    small = DashboardFeed()
    small.write("a-corrected", _rows(t[:100], np.zeros(100), np.zeros(100)))  # one second
    assert len(small.drain()["solutions"]["a-corrected"]["t_s"]) == round(1.0 / MIN_DT_S)


def test_dead_reckoning_is_flagged_after_the_last_update():
    feed = DashboardFeed()
    t = T0 + np.arange(0.0, 6.0, 0.1)
    update = np.where(t - T0 < 1.0, 1.0, 0.0)
    feed.write("a-corrected", _rows(t, np.zeros(len(t)), np.zeros(len(t)), update))
    cols = feed.drain()["solutions"]["a-corrected"]
    since = np.array(cols["t_s"]) - (T0 + 0.9)
    np.testing.assert_array_equal(cols["dead_reckoning"], (since > DEAD_RECKONING_AFTER_S).astype(int))
    readout = feed.solution_readout("a-corrected", t[-1])
    assert math.isclose(readout["dead_reckoning_s"], t[-1] - (T0 + 0.9), abs_tol=1e-6)
