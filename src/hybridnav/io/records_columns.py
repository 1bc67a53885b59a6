"""Conversions between CSV columns (dict of numpy arrays, docs/formats.md) and records.

Records (:mod:`hybridnav.sensors.records`) use ``None`` for a missing value and radians for
attitude; columns use NaN and, in the solution and reference files, degrees (converted here, at
the edge, with :mod:`hybridnav.core.constants`).  Builders of columns from records loop over
records once per column (records are Python objects anyway); readers of columns into records are
for modest sizes (tests, GNSS fixes); the pipeline works on columns directly where speed matters.
A column the record class has no field for is left out of the record, and a field a record
lacks is a missing value of the column (``getattr(record, name, None)``), so the columns and the
records may gain fields one at a time.
"""

import math

import numpy as np

from hybridnav.core.constants import deg_to_rad, rad_to_deg
from hybridnav.io.csv_formats import GNSS_CSV, IMU_CSV, SOLUTION_CSV
from hybridnav.sensors.records import GnssFix, ImuSample, NavSolution


def _value(x):
    """NaN -> None, else a Python float."""
    x = float(x)
    return None if math.isnan(x) else x


def _column(records, field, scale=None):
    """One float64 column from a record field (None or no such field -> NaN), optionally converted."""
    out = np.full(len(records), np.nan)
    for i, rec in enumerate(records):
        v = getattr(rec, field, None)
        if v is not None:
            out[i] = float(v) if scale is None else scale(float(v))
    return out


def imu_samples_from_columns(columns, device=None):
    """IMU CSV columns -> list of :class:`ImuSample` (optional columns absent or NaN -> None).

    An extra ``counter`` column (the device's sample counter) becomes ``ImuSample.counter``;
    ``speed_mps`` becomes ``ImuSample.speed_mps`` (left out if the record has no such field).
    """
    names = [n for n in IMU_CSV.known if n in columns and n in ImuSample.FIELDS]
    n = len(columns["t_s"])
    out = []
    for i in range(n):
        values = {name: _value(columns[name][i]) for name in names}
        if "counter" in columns:
            counter = _value(columns["counter"][i])
            values["counter"] = None if counter is None else int(counter)
        out.append(ImuSample(device=device, **values))
    return out


def imu_columns_from_samples(samples):
    """List of :class:`ImuSample` -> IMU CSV columns (optional ones, and the extra ``counter``,
    only when some sample has them)."""
    columns = {name: _column(samples, name) for name in IMU_CSV.required}
    for name in IMU_CSV.optional + ("counter",):
        col = _column(samples, name)
        if not np.all(np.isnan(col)):
            columns[name] = col
    return columns


def gnss_fixes_from_columns(columns):
    """GNSS CSV columns -> list of :class:`GnssFix`.

    ``valid`` is ``fix_quality > 0`` when the file gives a quality, else True (a row with a
    position is a fix).  ``fix_quality`` and ``num_sats`` are integers; ``hdop`` and the
    velocity sigmas ``sigma_vel_*_mps`` are read as they are.  ``alt_msl_m``, ``tod_s`` and the
    other NMEA-only fields are None.
    """
    names = [n for n in GNSS_CSV.known if n in columns and n in GnssFix.FIELDS]
    out = []
    for i in range(len(columns["t_s"])):
        values = {name: _value(columns[name][i]) for name in names}
        quality = values.get("fix_quality")
        if quality is not None:
            values["fix_quality"] = int(quality)
        if values.get("num_sats") is not None:
            values["num_sats"] = int(values["num_sats"])
        values["valid"] = True if quality is None else quality > 0
        out.append(GnssFix(**values))
    return out


def gnss_columns_from_fixes(fixes):
    """List of :class:`GnssFix` -> (GNSS CSV columns, number of fixes skipped).

    A fix without ``t_s``, ``lat_deg`` or ``lon_deg`` (no date, no position) cannot be a row of
    the file and is skipped; the count is returned so the caller can report it.  An optional
    column is written when some fix has it (``num_sats``, ``hdop``, ``sigma_vel_*_mps`` ...).
    """
    kept = [f for f in fixes if f.t_s is not None and f.lat_deg is not None and f.lon_deg is not None]
    columns = {name: _column(kept, name) for name in GNSS_CSV.required}
    for name in GNSS_CSV.optional:
        col = _column(kept, name)
        if not np.all(np.isnan(col)):
            columns[name] = col
    return columns, len(fixes) - len(kept)


def gnss_columns_from_pos(pos):
    """An RTKLIB ``.pos`` solution (:class:`hybridnav.sensors.rtklib.PosSolution`) -> GNSS CSV columns.

    The same columns as ``gnss_columns_from_fixes(pos_to_fixes(pos))`` (the record path, kept
    for the other GNSS sources), built from the arrays without a record per epoch: the
    ``hybridnav run`` path for ``.pos`` files.  ``vel_down_mps = -vu``, ``sigma_down_m = sdu``,
    ``fix_quality`` by :data:`hybridnav.sensors.rtklib.RTKLIB_Q_TO_GGA`, ``num_sats = ns``, the
    velocity sigmas from ``sdvn``, ``sdve``, ``sdvu`` (``sigma_vel_down_mps = sdvu``; the record
    path has them once :func:`~hybridnav.sensors.rtklib.pos_to_fixes` fills them); no ``hdop``
    (a ``.pos`` has none).
    """
    from hybridnav.sensors.rtklib import RTKLIB_Q_TO_GGA

    c = pos.columns
    n = len(pos)

    def get(name, sign=1.0):
        return sign * np.asarray(c[name], dtype=float) if name in c else np.full(n, np.nan)

    lut = np.zeros(max(RTKLIB_Q_TO_GGA) + 1)
    for q, gga in RTKLIB_Q_TO_GGA.items():
        lut[q] = gga
    all_columns = {
        "t_s": get("t_s"), "lat_deg": get("lat_deg"), "lon_deg": get("lon_deg"), "alt_hae_m": get("alt_hae_m"),
        "vel_north_mps": get("vel_north_mps"), "vel_east_mps": get("vel_east_mps"),
        "vel_down_mps": get("vel_up_mps", -1.0),
        "sigma_north_m": get("sigma_north_m"), "sigma_east_m": get("sigma_east_m"),
        "sigma_down_m": get("sigma_up_m"),
        "fix_quality": lut[np.asarray(c["q"], dtype=np.int64)],
        "num_sats": get("num_sats"), "hdop": np.full(n, np.nan),
        "sigma_vel_north_mps": get("sigma_vel_north_mps"), "sigma_vel_east_mps": get("sigma_vel_east_mps"),
        "sigma_vel_down_mps": get("sigma_vel_up_mps"),
    }
    columns = {name: all_columns[name] for name in GNSS_CSV.required}
    for name in GNSS_CSV.optional:
        if not np.all(np.isnan(all_columns[name])):
            columns[name] = all_columns[name]
    return columns


_ANGLES = (("roll_deg", "roll_rad"), ("pitch_deg", "pitch_rad"), ("yaw_deg", "yaw_rad"))


def solution_columns_from_records(solutions):
    """List of :class:`NavSolution` -> solution CSV columns (attitude converted to degrees)."""
    columns = {}
    for name in SOLUTION_CSV.required:
        if name.endswith("_deg") and name not in ("lat_deg", "lon_deg"):
            columns[name] = _column(solutions, name[:-4] + "_rad", rad_to_deg)
        elif name == "update":
            columns[name] = _column(solutions, "update", lambda v: 1.0 if v else 0.0)
        else:
            columns[name] = _column(solutions, name)
    return columns


def solutions_from_columns(columns, source=None):
    """Solution CSV columns -> list of :class:`NavSolution` (attitude back to radians)."""
    out = []
    for i in range(len(columns["t_s"])):
        values = {}
        for name in SOLUTION_CSV.required:
            v = _value(columns[name][i])
            if name in ("roll_deg", "pitch_deg", "yaw_deg"):
                values[name[:-4] + "_rad"] = None if v is None else deg_to_rad(v)
            elif name == "update":
                values["update"] = None if v is None else v != 0.0
            else:
                values[name] = v
        out.append(NavSolution(source=source, **values))
    return out
