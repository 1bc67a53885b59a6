"""The dashboard's sink: the pipeline's rows, the fixes and the IMU read-outs, thinned for a browser.

:class:`DashboardFeed` is a pipeline sink (``write(solution_name, rows)``, rows of
:mod:`hybridnav.core.stream`) and takes the GNSS fixes as they arrive (``fix_arrived(fix)``), the
raw IMU rows before the pipeline (``imu_arrived(imu_name, rows)``) and the output log's lines
(:meth:`DashboardFeed.log`).  It is written from the pipeline's thread and read from the
server's (:meth:`DashboardFeed.drain`), under one lock.

Bounded whatever the input rate (a ``--speed max`` run): of each solution and each IMU it keeps
the first row of each :data:`MIN_DT_S` slot of data time (20 Hz of data), and between two drains
at most :data:`MAX_PENDING` rows (the oldest are dropped and counted); the log keeps its last
:data:`LOG_LINES` lines.  Positions go out as east/north metres on the map: local Web Mercator
metres about the first position seen (:class:`hybridnav.io.map_tiles.LocalMercator`, the report
map's coordinates), so the page needs no geodesy and the map tiles lie in the same coordinates
(:meth:`DashboardFeed.map_tiles`).  The distance from the GPS fix is geodetic (the curvilinear
offset on WGS84 about the fix, :func:`hybridnav.core.frames.curvilinear_offset_from_geodetic`), not
measured on the map.  Columns and units: docs/formats.md, "Dashboard".
"""

import math
import threading
import time
from collections import deque

import numpy as np

from hybridnav.core.constants import deg_to_rad, rad_to_deg
from hybridnav.core.frames import curvilinear_offset_from_geodetic
from hybridnav.core.stream import (
    IM_ACC,
    IM_EULER,
    IM_GYRO,
    IM_T,
    ROW_ACC,
    ROW_ALT,
    ROW_ATT,
    ROW_LAT,
    ROW_LON,
    ROW_SIG,
    ROW_SIG_ATT,
    ROW_SIG_VEL,
    ROW_T,
    ROW_UPDATE,
    ROW_VEL,
)
from hybridnav.io.map_tiles import LocalMercator, tile_images

MIN_DT_S = 0.05  # data time between two kept rows of one solution or IMU (20 Hz of data)
MAX_PENDING = 400  # rows of one solution or IMU held between two drains
LOG_LINES = 500
#: A solution counts as dead reckoning once this long [s] has passed since its last GNSS update.
DEAD_RECKONING_AFTER_S = 2.0


def _num(x):
    """A JSON number or None (NaN, inf and None are None)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


class _Series:
    """Thinned columns of one solution or IMU, pending the next drain."""

    def __init__(self):
        self.columns = {}
        self.slot = -math.inf  # the MIN_DT_S slot of the last row kept
        self.dropped = 0

    def kept(self, t_s):
        """Indices of the rows at times ``t_s`` to keep: the first of each new slot."""
        with np.errstate(invalid="ignore"):
            slots = np.floor(np.asarray(t_s) / MIN_DT_S)
        finite = np.isfinite(slots)
        slots = slots[finite]
        index = np.flatnonzero(finite)
        if not len(slots):
            return index
        new = np.diff(slots, prepend=self.slot) > 0
        self.slot = max(self.slot, float(slots.max()))
        return index[new]

    def add(self, values):
        for key, value in values.items():
            self.columns.setdefault(key, []).append(value)
        n = len(self.columns["t_s"])
        if n > MAX_PENDING:
            for key in self.columns:
                del self.columns[key][:n - MAX_PENDING]
            self.dropped += n - MAX_PENDING

    def take(self):
        out, self.columns = self.columns, {}
        return out


class DashboardFeed:
    """The rows, fixes, read-outs and log lines a dashboard shows (module docstring)."""

    def __init__(self, clock=time.time):
        self._lock = threading.Lock()
        self._clock = clock
        self._solutions = {}
        self._imus = {}
        self._fixes = _Series()
        self._log = deque(maxlen=LOG_LINES)
        self._log_pending = []
        self.map_projection = None  # LocalMercator about the first position seen: the map's coordinates
        self.latest_row = {}  # solution -> its last row (ROW_*)
        self.latest_update_t_s = {}  # solution -> data time of its last GNSS update
        self.latest_fix = None
        self.latest_fix_wall_s = None
        self.fixes_seen = 0
        self.imu_rows_seen = {}
        self.imu_latest_t_s = {}
        self._timing_logged = {}  # imu -> wall time of its last timing line
        self.listeners = []  # callables told (from the writing thread) that something new is pending
        self.wall_of_arrival = None  # optional: called with (imu_name, rows) for the latency benchmark

    # ------------------------------------------------------------------ the map's coordinates
    def _map_xy(self, lat_deg, lon_deg):
        """East, north [m] on the map (local Web Mercator metres about the first position seen)."""
        if self.map_projection is None:
            self.map_projection = LocalMercator(lat_deg, lon_deg)
        east, north = self.map_projection.east_north(lat_deg, lon_deg)
        return float(east), float(north)

    def _from_fix_m(self, lat_deg, lon_deg):
        """Horizontal distance [m] of a position from the latest fix (None without one)."""
        f = self.latest_fix
        if f is None or f.lat_deg is None or f.lon_deg is None:
            return None
        north, east, _down = curvilinear_offset_from_geodetic(deg_to_rad(lat_deg), deg_to_rad(lon_deg), 0.0,
                                                              deg_to_rad(f.lat_deg), deg_to_rad(f.lon_deg), 0.0)
        return math.hypot(north, east)

    def map_tiles(self, east_min_m, east_max_m, north_min_m, north_max_m, url_template, max_tiles):
        """Layout images of the tiles covering that extent of the map (local metres), their sources
        ``url_template`` with ``{z}``, ``{x}``, ``{y}``; ``[]`` before the first position."""
        with self._lock:
            proj = self.map_projection
        if proj is None:
            return []
        return tile_images(proj, [east_min_m, east_max_m], [north_min_m, north_max_m], url_template=url_template,
                           max_tiles=max_tiles, margin=0.0)

    def _tell(self):
        for listener in list(self.listeners):
            listener()

    # ------------------------------------------------------------------ the sink side
    def write(self, solution_name, rows):
        """Solution rows ``(N, ROW_SIZE)`` of ``solution_name`` (the pipeline's sink interface)."""
        rows = np.asarray(rows)
        if not len(rows):
            return
        with self._lock:
            series = self._solutions.setdefault(solution_name, _Series())
            updated = np.flatnonzero(rows[:, ROW_UPDATE] == 1.0)
            if len(updated):
                self.latest_update_t_s[solution_name] = float(rows[updated[-1], ROW_T])
            self.latest_row[solution_name] = rows[-1].copy()
            for i in series.kept(rows[:, ROW_T]):
                r = rows[i]
                t = float(r[ROW_T])
                if not (math.isfinite(r[ROW_LAT]) and math.isfinite(r[ROW_LON])):
                    continue
                east, north = self._map_xy(float(r[ROW_LAT]), float(r[ROW_LON]))
                t_update = self.latest_update_t_s.get(solution_name, -math.inf)
                series.add({
                    "t_s": t, "east_m": east, "north_m": north, "alt_hae_m": _num(r[ROW_ALT]),
                    "vel_north_mps": _num(r[ROW_VEL]), "vel_east_mps": _num(r[ROW_VEL + 1]),
                    "vel_down_mps": _num(r[ROW_VEL + 2]),
                    "acc_north_mps2": _num(r[ROW_ACC]), "acc_east_mps2": _num(r[ROW_ACC + 1]),
                    "roll_deg": _num(rad_to_deg(r[ROW_ATT])), "pitch_deg": _num(rad_to_deg(r[ROW_ATT + 1])),
                    "yaw_deg": _num(rad_to_deg(r[ROW_ATT + 2])),
                    "sigma_north_m": _num(r[ROW_SIG]), "sigma_east_m": _num(r[ROW_SIG + 1]),
                    "sigma_down_m": _num(r[ROW_SIG + 2]),
                    "sigma_vel_north_mps": _num(r[ROW_SIG_VEL]), "sigma_vel_east_mps": _num(r[ROW_SIG_VEL + 1]),
                    "sigma_roll_deg": _num(rad_to_deg(r[ROW_SIG_ATT])),
                    "sigma_pitch_deg": _num(rad_to_deg(r[ROW_SIG_ATT + 1])),
                    "sigma_yaw_deg": _num(rad_to_deg(r[ROW_SIG_ATT + 2])),
                    "dist_from_fix_m": self._from_fix_m(float(r[ROW_LAT]), float(r[ROW_LON])),
                    "dead_reckoning": 1 if t - t_update > DEAD_RECKONING_AFTER_S else 0,
                })
        self._tell()

    def fix_arrived(self, fix):
        """One GNSS fix as it arrives (a :class:`hybridnav.sensors.records.GnssFix`)."""
        with self._lock:
            self.fixes_seen += 1
            self.latest_fix = fix
            self.latest_fix_wall_s = self._clock()
            if fix.lat_deg is not None and fix.lon_deg is not None and fix.t_s is not None:
                east, north = self._map_xy(fix.lat_deg, fix.lon_deg)
                self._fixes.add({"t_s": float(fix.t_s), "east_m": east, "north_m": north,
                                 "quality": fix.fix_quality, "satellites": fix.num_sats, "hdop": _num(fix.hdop)})
            self._add_log("gps", "fix t=%.2f lat=%.7f lon=%.7f alt=%s q=%s sats=%s hdop=%s%s" % (
                fix.t_s if fix.t_s is not None else math.nan, fix.lat_deg or math.nan, fix.lon_deg or math.nan,
                "-" if fix.alt_hae_m is None else "%.1f" % fix.alt_hae_m, fix.fix_quality, fix.num_sats,
                "-" if fix.hdop is None else "%.1f" % fix.hdop,
                "" if not fix.sentences else " (%s)" % fix.sentences))
        self._tell()

    def imu_arrived(self, imu_name, rows):
        """Raw IMU rows ``(N, IM_SIZE)`` of ``imu_name`` before the pipeline runs them (the read-outs)."""
        rows = np.asarray(rows)
        if not len(rows):
            return
        if self.wall_of_arrival is not None:
            self.wall_of_arrival(imu_name, rows)
        with self._lock:
            series = self._imus.setdefault(imu_name, _Series())
            n_before = self.imu_rows_seen.get(imu_name, 0)
            self.imu_rows_seen[imu_name] = n_before + len(rows)
            t = rows[:, IM_T]
            wall = self._clock()
            if len(t) > 1 and np.all(np.isfinite(t)) and wall - self._timing_logged.get(imu_name, -math.inf) >= 1.0:
                self._timing_logged[imu_name] = wall  # per-IMU sample timing: one line a second
                self._add_log("imu", "%s: %d samples %.3f..%.3f s, mean step %.1f ms" % (
                    imu_name, len(rows), t[0], t[-1], 1e3 * (t[-1] - t[0]) / (len(t) - 1)))
            self.imu_latest_t_s[imu_name] = float(t[-1])
            for i in series.kept(t):
                r = rows[i]
                ti = float(r[IM_T])
                series.add({
                    "t_s": ti, "acc_x_mps2": _num(r[IM_ACC]), "acc_y_mps2": _num(r[IM_ACC + 1]),
                    "acc_z_mps2": _num(r[IM_ACC + 2]), "gyro_x_degps": _num(rad_to_deg(r[IM_GYRO])),
                    "gyro_y_degps": _num(rad_to_deg(r[IM_GYRO + 1])), "gyro_z_degps": _num(rad_to_deg(r[IM_GYRO + 2])),
                    "roll_deg": _num(rad_to_deg(r[IM_EULER])), "pitch_deg": _num(rad_to_deg(r[IM_EULER + 1])),
                    "yaw_deg": _num(rad_to_deg(r[IM_EULER + 2])),
                })
        self._tell()

    def log(self, kind, text):
        """A line of the output log (``kind``: ``"gps"``, ``"imu"``, ``"control"``, ``"message"``)."""
        with self._lock:
            self._add_log(kind, text)
        self._tell()

    def _add_log(self, kind, text):
        line = {"wall_time_s": self._clock(), "kind": kind, "text": str(text)}
        self._log.append(line)
        self._log_pending.append(line)
        if len(self._log_pending) > LOG_LINES:
            del self._log_pending[:-LOG_LINES]

    # ------------------------------------------------------------------ the server side
    def drain(self):
        """What arrived since the last drain: ``{"solutions": {name: columns}, "fixes": columns,
        "imu": {name: columns}, "log": [lines], "dropped": n}`` (empty parts left out)."""
        with self._lock:
            out = {}
            sol = {name: s.take() for name, s in self._solutions.items() if s.columns}
            if sol:
                out["solutions"] = sol
            if self._fixes.columns:
                out["fixes"] = self._fixes.take()
            imu = {name: s.take() for name, s in self._imus.items() if s.columns}
            if imu:
                out["imu"] = imu
            if self._log_pending:
                out["log"], self._log_pending = self._log_pending, []
            dropped = sum(s.dropped for s in self._solutions.values()) + sum(s.dropped for s in self._imus.values())
            if dropped:
                out["dropped_rows"] = dropped
            return out

    def recent_log(self, include_pending=True):
        """The kept log lines; without ``include_pending`` only those already drained (a new page's
        history: the pending ones come in the next update, and would show twice)."""
        with self._lock:
            kept = list(self._log)
            return kept if include_pending else kept[:max(0, len(kept) - len(self._log_pending))]

    def solution_readout(self, name, t_now_s):
        """``{lat_deg, lon_deg, alt_hae_m, vel_ned_mps, speed_mps, roll_deg, pitch_deg, yaw_deg,
        sigma_ned_m, sigma_vel_ned_mps, sigma_att_deg, dist_from_fix_m, dead_reckoning_s}`` of the latest row of ``name`` (None before one)."""
        with self._lock:
            r = self.latest_row.get(name)
            if r is None:
                return None
            dist = None
            if math.isfinite(r[ROW_LAT]) and math.isfinite(r[ROW_LON]):
                dist = self._from_fix_m(float(r[ROW_LAT]), float(r[ROW_LON]))
            t_update = self.latest_update_t_s.get(name)
            t_row = float(r[ROW_T])
            return {
                "t_s": _num(t_row), "lat_deg": _num(r[ROW_LAT]), "lon_deg": _num(r[ROW_LON]),
                "alt_hae_m": _num(r[ROW_ALT]), "vel_ned_mps": [_num(v) for v in r[ROW_VEL:ROW_VEL + 3]],
                "speed_mps": _num(math.hypot(r[ROW_VEL], r[ROW_VEL + 1])),
                "roll_deg": _num(rad_to_deg(r[ROW_ATT])), "pitch_deg": _num(rad_to_deg(r[ROW_ATT + 1])),
                "yaw_deg": _num(rad_to_deg(r[ROW_ATT + 2])),
                "sigma_ned_m": [_num(v) for v in r[ROW_SIG:ROW_SIG + 3]],
                "sigma_vel_ned_mps": [_num(v) for v in r[ROW_SIG_VEL:ROW_SIG_VEL + 3]],
                "sigma_att_deg": [_num(rad_to_deg(v)) for v in r[ROW_SIG_ATT:ROW_SIG_ATT + 3]],
                "dist_from_fix_m": _num(dist),
                "dead_reckoning_s": _num(max(t_row, t_now_s) - t_update) if t_update is not None else None,
            }

    def gnss_readout(self, t_now_s):
        """``{quality, satellites, hdop, age_s, fixes}`` of the latest fix (age in data time)."""
        with self._lock:
            f = self.latest_fix
            if f is None:
                return {"quality": None, "satellites": None, "hdop": None, "age_s": None, "fixes": 0}
            age = None if (f.t_s is None or t_now_s is None) else max(0.0, t_now_s - f.t_s)
            return {"quality": f.fix_quality, "satellites": f.num_sats, "hdop": _num(f.hdop), "age_s": _num(age),
                    "fixes": self.fixes_seen}
