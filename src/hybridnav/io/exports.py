"""Exports of a run for other tools (docs/formats.md, "Exports"): GPX 1.1, KML 2.2, GeoJSON, MATLAB TSV.

Every exporter takes plain columns (a dict of equal-length numpy arrays named as in the
project's CSV files, conventions in :mod:`hybridnav`) and writes one file atomically through
:func:`hybridnav.io.csv_formats.write_atomic_text` (temporary file beside the target, then
:func:`os.replace`): an interrupted export leaves the previous file or none, never half a file.

* **GPX 1.1** (https://www.topografix.com/GPX/1/1/): one ``<trk>`` per track (each solution,
  the GNSS fixes, the reference), one ``<trkseg>``; ``<trkpt lat lon>`` with ``<ele>`` (height
  above the WGS84 ellipsoid, omitted when unknown) and ``<time>`` (UTC, milliseconds).
* **KML 2.2** (OGC 07-147r2): a ``<Document>`` with one ``<Style>`` and one ``<Placemark>``
  ``<LineString>`` per track (``lon,lat,alt`` tuples, ``altitudeMode`` clampToGround: the
  tracks are drawn on the terrain, the height is kept for reference) with a ``<TimeSpan>``, and
  one ``<Point>`` placemark per marker (the dead-reckoning starts).
* **GeoJSON** (RFC 7946): a FeatureCollection with one ``LineString`` feature per track, plus
  the markers; opt-in, written in pieces by :class:`GeoJsonWriter`, one ``Point`` feature per
  sample whose ``properties`` carry that sample's values (time, height, velocity, attitude,
  update flag, sigmas ...; NaN as ``null``).  Coordinates are ``[lon, lat, alt]`` (``[lon,
  lat]`` when the height is unknown).
* **TSV logs for MATLAB** (THESIS.md section 5, the seed's records written as tab-separated
  lines): navigation records, GPS records and IMU records, one header line of column names,
  NaN written as ``NaN`` (what MATLAB's ``readmatrix`` reads as a missing number); written a
  chunk at a time by :class:`TsvWriter`.

Layer 3 (io): imports only the standard library, numpy and the io/core modules.
"""

import json
import math
import xml.etree.ElementTree as ET
from datetime import datetime, timezone

import numpy as np

from hybridnav.core.constants import rad_to_deg
from hybridnav.io.csv_formats import AtomicWriter, format_rows, open_atomic, write_atomic_text

GPX_NS = "http://www.topografix.com/GPX/1/1"
KML_NS = "http://www.opengis.net/kml/2.2"

#: Export formats by name (``hybridnav export --format``).  ``geojson-points`` (one Point per
#: sample, full rate: large) is written only when asked for; the others are the default.
FORMATS = ("gpx", "kml", "geojson", "tsv", "geojson-points")
DEFAULT_FORMATS = ("gpx", "kml", "geojson", "tsv")

#: The navigation record of the seed (THESIS.md section 5): lat, lon, alt, vN, vE, vD, Euler
#: angles, IMU time stamp, prediction/update flag.
NAV_TSV_COLUMNS = ("lat_deg", "lon_deg", "alt_hae_m", "vel_north_mps", "vel_east_mps", "vel_down_mps",
                   "roll_deg", "pitch_deg", "yaw_deg", "t_s", "update")
#: The GPS record of the seed: time, date, lat, lon, alt, speed, track, fix, satellites, then
#: the HDOP (added after the seed's columns); the last IMU time stamps used follow, one
#: ``last_imu_t_s_<imu>`` column per IMU.
GPS_TSV_COLUMNS = ("t_s", "date_yyyymmdd", "tod_s", "lat_deg", "lon_deg", "alt_hae_m", "speed_mps",
                   "track_deg", "fix_quality", "num_sats", "hdop")
#: The IMU record of the seed: accelerations, angular rates, magnetic field, Euler angles,
#: source device (its 1-based index in the scenario), sample counter, time stamp.
IMU_TSV_COLUMNS = ("acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyro_x_radps", "gyro_y_radps", "gyro_z_radps",
                   "mag_x_ut", "mag_y_ut", "mag_z_ut", "roll_deg", "pitch_deg", "yaw_deg",
                   "device", "counter", "t_s")

_INTEGER_COLUMNS = ("update", "fix_quality", "num_sats", "device", "counter", "date_yyyymmdd", "segment")


class ExportError(ValueError):
    """Columns cannot be exported (missing position columns, different lengths, unknown format)."""


class Track:
    """One named polyline to export.

    Parameters
    ----------
    name : str
        Shown in the file (``mti-faithful``, ``gnss``, ``reference``).
    kind : str
        ``"solution"``, ``"gnss"`` or ``"reference"`` (a property in GeoJSON, the style in KML).
    columns : dict of str to array_like
        ``t_s``, ``lat_deg``, ``lon_deg`` required, ``alt_hae_m`` optional (NaN: unknown);
        every other column becomes a per-point property in GeoJSON.
    color : str, optional
        ``#rrggbb``, used by KML's line style (the report's colour of this track).
    """

    def __init__(self, name, kind, columns, color=None):
        self.name = str(name)
        self.kind = str(kind)
        cols = {}
        for key in ("t_s", "lat_deg", "lon_deg"):
            if key not in columns:
                raise ExportError("track %r: missing column %r (needs t_s, lat_deg, lon_deg)" % (name, key))
        for key, values in columns.items():
            cols[key] = np.asarray(values, dtype=float).reshape(-1)
        lengths = {len(v) for v in cols.values()}
        if len(lengths) != 1:
            raise ExportError("track %r: columns have different lengths %s" % (name, sorted(lengths)))
        if "alt_hae_m" not in cols:
            cols["alt_hae_m"] = np.full(len(cols["t_s"]), np.nan)
        self.columns = cols
        self.color = color

    def __len__(self):
        return len(self.columns["t_s"])


class Marker:
    """A named point (a dead-reckoning start): ``t_s``, ``lat_deg``, ``lon_deg``, a description."""

    def __init__(self, name, t_s, lat_deg, lon_deg, description=""):
        self.name = str(name)
        self.t_s = float(t_s)
        self.lat_deg = float(lat_deg)
        self.lon_deg = float(lon_deg)
        self.description = str(description)


def time_utc_iso(t_s):
    """POSIX seconds -> ``YYYY-MM-DDTHH:MM:SS.sssZ`` (UTC, rounded to the millisecond)."""
    ms = int(round(float(t_s) * 1000.0))
    dt = datetime.fromtimestamp(ms // 1000, tz=timezone.utc)
    return dt.strftime("%Y-%m-%dT%H:%M:%S") + ".%03dZ" % (ms % 1000)


def _xml_text(root):
    ET.indent(root, space=" ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# --- GPX -----------------------------------------------------------------------------------------


def gpx_document(tracks, creator="hybridnav"):
    """A GPX 1.1 document (text) with one track per :class:`Track`.

    Points with a non-finite latitude or longitude are left out (GPX has no missing position).
    """
    ET.register_namespace("", GPX_NS)
    q = "{%s}" % GPX_NS
    root = ET.Element(q + "gpx", {"version": "1.1", "creator": creator})
    meta = ET.SubElement(root, q + "metadata")
    ET.SubElement(meta, q + "name").text = "hybridnav tracks"
    for track in tracks:
        trk = ET.SubElement(root, q + "trk")
        ET.SubElement(trk, q + "name").text = track.name
        ET.SubElement(trk, q + "type").text = track.kind
        seg = ET.SubElement(trk, q + "trkseg")
        c = track.columns
        for t, lat, lon, alt in zip(c["t_s"], c["lat_deg"], c["lon_deg"], c["alt_hae_m"]):
            if not (math.isfinite(lat) and math.isfinite(lon)):
                continue
            pt = ET.SubElement(seg, q + "trkpt", {"lat": "%.10f" % lat, "lon": "%.10f" % lon})
            if math.isfinite(alt):
                ET.SubElement(pt, q + "ele").text = "%.4f" % alt
            if math.isfinite(t):
                ET.SubElement(pt, q + "time").text = time_utc_iso(t)
    return _xml_text(root)


def write_gpx(path, tracks, creator="hybridnav"):
    """Write :func:`gpx_document` to ``path`` atomically."""
    write_atomic_text(path, gpx_document(tracks, creator))


# --- KML -----------------------------------------------------------------------------------------


def _kml_color(hex_rgb, alpha="ff"):
    """``#rrggbb`` -> KML's ``aabbggrr``."""
    h = (hex_rgb or "#808080").lstrip("#")
    if len(h) != 6:
        raise ExportError("colour %r: expected #rrggbb" % hex_rgb)
    return (alpha + h[4:6] + h[2:4] + h[0:2]).lower()


def kml_document(tracks, markers=(), name="hybridnav run"):
    """A KML 2.2 document (text): one styled LineString placemark per track, one Point per marker."""
    ET.register_namespace("", KML_NS)
    q = "{%s}" % KML_NS
    root = ET.Element(q + "kml")
    doc = ET.SubElement(root, q + "Document")
    ET.SubElement(doc, q + "name").text = name
    for i, track in enumerate(tracks):
        style = ET.SubElement(doc, q + "Style", {"id": "track%d" % i})
        line = ET.SubElement(style, q + "LineStyle")
        ET.SubElement(line, q + "color").text = _kml_color(track.color)
        ET.SubElement(line, q + "width").text = "3" if track.kind == "solution" else "2"
    for i, track in enumerate(tracks):
        c = track.columns
        ok = np.isfinite(c["lat_deg"]) & np.isfinite(c["lon_deg"])
        pm = ET.SubElement(doc, q + "Placemark")
        ET.SubElement(pm, q + "name").text = track.name
        ET.SubElement(pm, q + "description").text = "%s, %d points" % (track.kind, int(ok.sum()))
        t = c["t_s"][ok]
        if len(t):
            span = ET.SubElement(pm, q + "TimeSpan")
            ET.SubElement(span, q + "begin").text = time_utc_iso(t[0])
            ET.SubElement(span, q + "end").text = time_utc_iso(t[-1])
        ET.SubElement(pm, q + "styleUrl").text = "#track%d" % i
        ls = ET.SubElement(pm, q + "LineString")
        ET.SubElement(ls, q + "tessellate").text = "1"
        ET.SubElement(ls, q + "altitudeMode").text = "clampToGround"
        alt = np.where(np.isfinite(c["alt_hae_m"]), c["alt_hae_m"], 0.0)[ok]
        ET.SubElement(ls, q + "coordinates").text = " ".join(
            "%.10f,%.10f,%.4f" % (lon, lat, h) for lon, lat, h in zip(c["lon_deg"][ok], c["lat_deg"][ok], alt))
    for marker in markers:
        pm = ET.SubElement(doc, q + "Placemark")
        ET.SubElement(pm, q + "name").text = marker.name
        ET.SubElement(pm, q + "description").text = marker.description
        stamp = ET.SubElement(pm, q + "TimeStamp")
        ET.SubElement(stamp, q + "when").text = time_utc_iso(marker.t_s)
        point = ET.SubElement(pm, q + "Point")
        ET.SubElement(point, q + "coordinates").text = "%.10f,%.10f" % (marker.lon_deg, marker.lat_deg)
    return _xml_text(root)


def write_kml(path, tracks, markers=(), name="hybridnav run"):
    """Write :func:`kml_document` to ``path`` atomically."""
    write_atomic_text(path, kml_document(tracks, markers, name))


# --- GeoJSON -------------------------------------------------------------------------------------


def _prop(name, value):
    if not math.isfinite(value):
        return None
    if name in _INTEGER_COLUMNS:
        return int(round(value))
    return float(value)


def _position(lon, lat, alt):
    # RFC 7946 section 3.1.1: [longitude, latitude(, altitude)], decimal degrees, WGS84;
    # 1e-9 degree is about 0.1 mm, the height is kept to 0.1 mm.
    return [round(float(lon), 9), round(float(lat), 9)] + ([round(float(alt), 4)] if math.isfinite(alt) else [])


def _line_feature(track):
    c = track.columns
    ok = np.flatnonzero(np.isfinite(c["lat_deg"]) & np.isfinite(c["lon_deg"]))
    lon, lat, alt = c["lon_deg"], c["lat_deg"], c["alt_hae_m"]
    props = {"track": track.name, "kind": track.kind, "n_points": int(len(ok))}
    if len(ok):
        props["time_start_utc"] = time_utc_iso(c["t_s"][ok[0]])
        props["time_end_utc"] = time_utc_iso(c["t_s"][ok[-1]])
    if track.color:
        props["stroke"] = track.color  # the simplestyle key most viewers honour
    return {
        "type": "Feature",
        "geometry": {"type": "LineString", "coordinates": [_position(lon[i], lat[i], alt[i]) for i in ok]},
        "properties": props,
    }


def _marker_feature(marker):
    return {
        "type": "Feature",
        "geometry": {"type": "Point", "coordinates": [marker.lon_deg, marker.lat_deg]},
        "properties": {"kind": "marker", "name": marker.name, "description": marker.description,
                       "t_s": marker.t_s, "time_utc": time_utc_iso(marker.t_s)},
    }


def point_features(track, first_index=0):
    """One Point feature per sample of ``track`` (a chunk of a track: rows numbered from
    ``first_index``), ``properties``: ``track``, ``kind``, ``index`` (row in the track),
    ``time_utc`` and every column but latitude and longitude (NaN as null)."""
    c = track.columns
    lon, lat, alt = c["lon_deg"], c["lat_deg"], c["alt_hae_m"]
    names = [n for n in c if n not in ("lat_deg", "lon_deg")]
    for i in np.flatnonzero(np.isfinite(lat) & np.isfinite(lon)):
        props = {"track": track.name, "kind": track.kind, "index": int(first_index + i),
                 "time_utc": time_utc_iso(c["t_s"][i])}
        for n in names:
            props[n] = _prop(n, c[n][i])
        yield {"type": "Feature", "geometry": {"type": "Point", "coordinates": _position(lon[i], lat[i], alt[i])},
               "properties": props}


def geojson_document(tracks, markers=()):
    """A GeoJSON FeatureCollection (dict): a LineString per track, then the markers (Points with
    ``kind`` ``"marker"``).  The per-sample Points are :class:`GeoJsonWriter`'s (opt-in)."""
    features = [_line_feature(track) for track in tracks]
    features += [_marker_feature(marker) for marker in markers]
    return {"type": "FeatureCollection", "features": features}


def write_geojson(path, tracks, markers=()):
    """Write :func:`geojson_document` to ``path`` atomically (compact JSON, UTF-8)."""
    text = json.dumps(geojson_document(tracks, markers), allow_nan=False, separators=(",", ":"))
    write_atomic_text(path, text + "\n")


class GeoJsonWriter(AtomicWriter):
    """A GeoJSON FeatureCollection written feature by feature (memory: one feature), atomically.

    ``write(features)`` appends features (dicts); ``close()`` ends the collection and moves the
    file into place; ``abort()`` (or an error inside ``with``) leaves any old file as it was.
    """

    def __init__(self, path):
        self._out = open_atomic(path)
        self._out.write(b'{"type":"FeatureCollection","features":[')
        self._first = True

    def write(self, features):
        pieces = []
        for feature in features:
            pieces.append(("" if self._first else ",") + json.dumps(feature, allow_nan=False, separators=(",", ":")))
            self._first = False
        if pieces:
            self._out.write("".join(pieces).encode("utf-8"))

    def close(self):
        self._out.write(b"]}\n")
        self._out.commit()


# --- TSV logs for MATLAB ---------------------------------------------------------------------------


def _tsv_format(name):
    if name in ("t_s",) or name.endswith("_t_s") or name.startswith("last_imu_t_s"):
        return "%.6f"
    if name in ("lat_deg", "lon_deg"):
        return "%.10f"
    if name in _INTEGER_COLUMNS:
        return "%.0f"
    return "%.10g"


def _tsv_body(columns, names):
    """The TSV lines (bytes) of equal-length columns: numbers in their formats, NaN as ``NaN``."""
    missing = [n for n in names if n not in columns]
    if missing:
        raise ExportError("TSV log: missing column(s) %s" % ", ".join(missing))
    arrays = [np.asarray(columns[n], dtype=float).reshape(-1) for n in names]
    if len({len(a) for a in arrays}) > 1:
        raise ExportError("TSV log: columns have different lengths %s" % sorted({len(a) for a in arrays}))
    if not len(arrays[0]):
        return b""
    # The CSV writer's compiled formatter (bytes of Python's "%"), commas turned into tabs (no
    # number contains either) and its empty fields (NaN) into MATLAB's "NaN".
    data = np.column_stack(arrays)
    body, _n_python = format_rows(data, [_tsv_format(n) for n in names])
    body = b"\n" + bytes(body).replace(b",", b"\t")
    if np.isnan(data).any():
        # An empty field sits between two separators (tab or line end); after one pass of
        # non-overlapping replacements any left are isolated, so a second pass finds them all.
        for _ in range(2):
            body = body.replace(b"\t\t", b"\tNaN\t")
        body = body.replace(b"\n\t", b"\nNaN\t").replace(b"\t\n", b"\tNaN\n")
    return body[1:]


def tsv_text(columns, names):
    """Tab-separated text: a header line of ``names``, then one line per row; NaN as ``NaN``.

    Parameters
    ----------
    columns : dict of str to array_like
        Must hold every name (all the same length).
    names : sequence of str
        The columns, in file order.
    """
    return "\t".join(names) + "\n" + _tsv_body(columns, names).decode("ascii")


class TsvWriter(AtomicWriter):
    """A TSV log written chunk by chunk (memory: one chunk), atomically: the header at once,
    ``write(columns)`` per chunk, ``close()`` moves the file into place."""

    def __init__(self, path, names):
        self.names = list(names)
        self._out = open_atomic(path)
        self._out.write(("\t".join(self.names) + "\n").encode("ascii"))

    def write(self, columns):
        self._out.write(_tsv_body(columns, self.names))


def _column_or_nan(columns, name, n):
    values = columns.get(name)
    return np.full(n, np.nan) if values is None else np.asarray(values, dtype=float)


def nav_tsv_columns(solution_columns):
    """Solution CSV columns -> the seed's navigation record columns (:data:`NAV_TSV_COLUMNS`)."""
    n = len(solution_columns["t_s"])
    return {name: _column_or_nan(solution_columns, name, n) for name in NAV_TSV_COLUMNS}


def gps_tsv_columns(gnss_columns, imu_times=None, last_imu_t_s=None):
    """GNSS CSV columns -> the seed's GPS record columns.

    Parameters
    ----------
    gnss_columns : dict of str to array_like
        A generic GNSS CSV's columns; ``fix_quality``, ``num_sats``, ``hdop`` and the velocity
        are optional (NaN when absent).
    imu_times : dict of str to array_like, optional
        Per IMU name, its sample times (increasing): each fix gets ``last_imu_t_s_<imu>``, the
        time of that IMU's last sample at or before the fix (NaN when none), the seed's "last
        IMU time stamps used".
    last_imu_t_s : dict of str to array_like, optional
        Per IMU name, those times already found (one per fix; :func:`last_sample_at_or_before`
        over a log read in chunks).

    Returns
    -------
    (dict, list of str)
        The columns and their order (:data:`GPS_TSV_COLUMNS` then the IMU columns).
    """
    t = np.asarray(gnss_columns["t_s"], dtype=float)
    n = len(t)
    out = {name: _column_or_nan(gnss_columns, name, n) for name in ("t_s", "lat_deg", "lon_deg", "alt_hae_m",
                                                                     "fix_quality", "num_sats", "hdop")}
    vn = _column_or_nan(gnss_columns, "vel_north_mps", n)
    ve = _column_or_nan(gnss_columns, "vel_east_mps", n)
    out["speed_mps"] = np.hypot(vn, ve)
    # Course over ground, degrees clockwise from true north in [0, 360).
    out["track_deg"] = np.mod(rad_to_deg(np.arctan2(ve, vn)), 360.0)
    days = np.floor(t / 86400.0)
    out["tod_s"] = t - days * 86400.0
    out["date_yyyymmdd"] = np.array([
        float(datetime.fromtimestamp(d * 86400.0, tz=timezone.utc).strftime("%Y%m%d")) for d in days])
    names = list(GPS_TSV_COLUMNS)
    last_by_imu = {imu: last_sample_at_or_before(times, t) for imu, times in (imu_times or {}).items()}
    last_by_imu.update(last_imu_t_s or {})
    for imu, last in last_by_imu.items():
        key = "last_imu_t_s_%s" % imu
        out[key] = np.asarray(last, dtype=float)
        names.append(key)
    return out, names


def last_sample_at_or_before(times, t_s, last=None):
    """For each time ``t_s``, the latest of ``times`` (increasing) at or before it; NaN when none.

    ``last`` (an earlier result for the same ``t_s``) is updated in place and returned: feeding
    consecutive chunks of ``times`` gives the whole series' answer in bounded memory.
    """
    times = np.asarray(times, dtype=float)
    t_s = np.asarray(t_s, dtype=float)
    if last is None:
        last = np.full(len(t_s), np.nan)
    if len(times):
        idx = np.searchsorted(times, t_s, side="right") - 1
        hit = idx >= 0
        last[hit] = times[idx[hit]]
    return last


def imu_tsv_columns(imu_columns, device_index):
    """IMU CSV columns -> the seed's IMU record columns (:data:`IMU_TSV_COLUMNS`; angles in degrees).

    ``device`` is ``device_index`` (the IMU's 1-based place in the scenario); ``counter`` is the
    log's ``counter`` column when it has one, else NaN (the seed's device counter is unknown).
    """
    n = len(imu_columns["t_s"])
    out = {name: _column_or_nan(imu_columns, name, n) for name in IMU_TSV_COLUMNS
           if name not in ("roll_deg", "pitch_deg", "yaw_deg", "device")}
    for axis in ("roll", "pitch", "yaw"):
        out[axis + "_deg"] = rad_to_deg(_column_or_nan(imu_columns, axis + "_rad", n))
    out["device"] = np.full(n, float(device_index))
    return out


def write_tsv(path, columns, names):
    """Write :func:`tsv_text` to ``path`` atomically."""
    with TsvWriter(path, names) as out:
        out.write(columns)
