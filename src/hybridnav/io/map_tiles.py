"""Raster map tiles under a track drawn in local metres: Web Mercator, the slippy-map tile grid, fetching.

The report's ``map.html`` and the live dashboard's map both draw their tracks as ordinary scatter
traces in *local Web Mercator metres*: Web Mercator (EPSG:3857) x, y about an origin, multiplied
by cos(origin latitude), so that near the origin a unit is a metre on the ground (the scale is
exact at the origin's latitude; 1 km north or south of it the map's metre is off by 0.016 % at
45 degrees, tan(lat) per radian of latitude).  Tiles are placed under the tracks as layout images
in the same coordinates (:func:`tile_images`), each tile of the ``{z}/{x}/{y}`` scheme of
OpenStreetMap's slippy maps: at zoom ``z`` the world's Mercator square is cut into ``2^z`` by
``2^z`` tiles, ``x`` counted east from 180 degrees west, ``y`` south from the top
(https://wiki.openstreetmap.org/wiki/Slippy_map_tilenames).

:func:`fetch_tile` reads one tile from a tile server (the dashboard's server passes tiles on to
its page, so that the page loads nothing from another origin).

Layer 3 (io): imports only the standard library and numpy.
"""

import math
import urllib.error
import urllib.request

import numpy as np

#: Raster tiles shown under the tracks when online (CARTO's light basemap of OpenStreetMap data).
TILE_URL = "https://basemaps.cartocdn.com/light_all/{z}/{x}/{y}.png"
TILE_HOST = "basemaps.cartocdn.com"
TILE_ATTRIBUTION = "© OpenStreetMap contributors © CARTO"
#: Most tiles laid under the tracks (the zoom level is the finest that fits within this).
MAX_TILES = 64
#: Finest zoom level asked of a tile server (raster basemaps go to 18 at least).
MAX_ZOOM = 18
#: Web Mercator sphere radius [m] (EPSG:3857 uses the WGS84 semi-major axis).
MERCATOR_RADIUS_M = 6378137.0


class TileError(ValueError):
    """A tile URL template or tile address that cannot be used, or a tile that could not be fetched."""


def mercator_xy(lat_deg, lon_deg):
    """Web Mercator x, y [m] (EPSG:3857) of WGS84 latitude/longitude in degrees."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    return MERCATOR_RADIUS_M * lon, MERCATOR_RADIUS_M * np.log(np.tan(math.pi / 4 + lat / 2))


class LocalMercator:
    """Local map coordinates: Web Mercator about an origin, scaled by cos(lat0) so units are metres."""

    def __init__(self, lat0_deg, lon0_deg):
        self.lat0_deg = float(lat0_deg)
        self.lon0_deg = float(lon0_deg)
        self.scale = math.cos(math.radians(self.lat0_deg))
        self.x0, self.y0 = (float(v) for v in mercator_xy(self.lat0_deg, self.lon0_deg))

    def east_north(self, lat_deg, lon_deg):
        """Local east, north [m] of latitude/longitude [deg] (arrays or scalars)."""
        x, y = mercator_xy(lat_deg, lon_deg)
        return (x - self.x0) * self.scale, (y - self.y0) * self.scale

    def from_mercator(self, x, y):
        """Local east, north [m] of Web Mercator x, y [m]."""
        return (x - self.x0) * self.scale, (y - self.y0) * self.scale

    def to_mercator(self, east_m, north_m):
        """Web Mercator x, y [m] of local east, north [m]."""
        return np.asarray(east_m, dtype=float) / self.scale + self.x0, np.asarray(north_m, dtype=float) / self.scale + self.y0


def check_tile_url(template):
    """``template`` if it is an ``http(s)://`` URL with ``{z}``, ``{x}`` and ``{y}`` in it, else :class:`TileError`."""
    text = str(template)
    if not (text.startswith("http://") or text.startswith("https://")):
        raise TileError("tile URL %r: expected an http:// or https:// address" % text)
    missing = [key for key in ("{z}", "{x}", "{y}") if key not in text]
    if missing:
        raise TileError("tile URL %r: expected the placeholders {z}, {x} and {y} (missing %s)"
                        % (text, ", ".join(missing)))
    return text


def tile_address(z, x, y):
    """``(z, x, y)`` as integers if they name a tile of the grid (0 <= z <= MAX_ZOOM, 0 <= x, y < 2^z)."""
    z, x, y = int(z), int(x), int(y)
    if not 0 <= z <= MAX_ZOOM:
        raise TileError("tile zoom %d: expected 0 to %d" % (z, MAX_ZOOM))
    if not (0 <= x < 2 ** z and 0 <= y < 2 ** z):
        raise TileError("tile %d/%d/%d: expected x and y from 0 to %d at zoom %d" % (z, x, y, 2 ** z - 1, z))
    return z, x, y


def tile_images(proj, east_m, north_m, url_template=TILE_URL, max_tiles=MAX_TILES, margin=0.15):
    """Layout images for the raster tiles covering the extent of ``east_m``/``north_m`` (local metres
    of ``proj``, a :class:`LocalMercator`) widened by ``margin`` of its span on each side, at the
    finest zoom whose tiles number at most ``max_tiles``.  Each image's ``source`` is
    ``url_template`` with the tile's ``{z}``, ``{x}``, ``{y}``.

    Tile (z, x, y) spans Web Mercator x from ``-πR + x·w`` to ``-πR + (x+1)·w`` and y from
    ``πR - y·w`` down to ``πR - (y+1)·w``, ``w = 2πR / 2^z``.
    """
    east = np.asarray(east_m, dtype=float)
    north = np.asarray(north_m, dtype=float)
    east, north = east[np.isfinite(east)], north[np.isfinite(north)]
    if not len(east) or not len(north):
        return []
    span = max(east.max() - east.min(), north.max() - north.min(), 50.0)
    lo_e, hi_e = east.min() - margin * span, east.max() + margin * span
    lo_n, hi_n = north.min() - margin * span, north.max() + margin * span
    mx, my = proj.to_mercator([lo_e, hi_e], [lo_n, hi_n])
    half = math.pi * MERCATOR_RADIUS_M
    last = None
    for z in range(MAX_ZOOM, -1, -1):
        w = 2 * half / 2 ** z
        top = 2 ** z - 1
        x_tiles = range(max(0, int((mx[0] + half) // w)), min(top, int((mx[1] + half) // w)) + 1)
        y_tiles = range(max(0, int((half - my[1]) // w)), min(top, int((half - my[0]) // w)) + 1)
        last = (z, w, x_tiles, y_tiles)
        if len(x_tiles) * len(y_tiles) <= max_tiles:
            break
    z, w, x_tiles, y_tiles = last
    images = []
    for tx in x_tiles:
        for ty in y_tiles:
            left, top_n = proj.from_mercator(-half + tx * w, half - ty * w)
            images.append(dict(source=url_template.format(z=z, x=tx, y=ty), xref="x", yref="y", x=float(left),
                               y=float(top_n), sizex=w * proj.scale, sizey=w * proj.scale, sizing="stretch",
                               layer="below", xanchor="left", yanchor="top", opacity=1.0))
    return images


def fetch_tile(url_template, z, x, y, timeout_s=5.0, user_agent="hybridnav"):
    """The bytes and content type of tile ``z/x/y`` from the server of ``url_template``.

    Raises :class:`TileError` naming the URL and the reason when it cannot be had (no network, an
    HTTP error, a timeout, a response that is not an image)."""
    z, x, y = tile_address(z, x, y)
    url = check_tile_url(url_template).format(z=z, x=x, y=y)
    request = urllib.request.Request(url, headers={"User-Agent": user_agent})
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            content_type = response.headers.get("Content-Type", "")
            data = response.read()
    except urllib.error.HTTPError as exc:
        raise TileError("tile %s: HTTP %d %s" % (url, exc.code, exc.reason)) from None
    except (urllib.error.URLError, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        raise TileError("tile %s: %s" % (url, reason)) from None
    if not content_type.startswith("image/"):
        raise TileError("tile %s: expected an image, got Content-Type %r" % (url, content_type))
    return data, content_type
