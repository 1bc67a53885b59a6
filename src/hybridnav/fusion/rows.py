"""The pipeline's flat rows (:mod:`hybridnav.core.stream`) to and from records and columns.

IMU samples become ``IM_*`` rows on the way in (:func:`imu_rows_from_samples`,
:func:`imu_rows_from_columns`); solution rows come out as the columns of the solution CSV
(:func:`solution_columns`, docs/formats.md) or as :class:`hybridnav.sensors.records.NavSolution`
records (:func:`solutions_from_rows`).  Conventions in :mod:`hybridnav`.
"""

import math

import numpy as np

from hybridnav.core.constants import rad_to_deg
from hybridnav.core.stream import (
    IM_ACC,
    IM_EULER,
    IM_GYRO,
    IM_SIZE,
    IM_SPEED,
    IM_STALE,
    IM_T,
    ROW_ACC,
    ROW_ALT,
    ROW_ATT,
    ROW_LAT,
    ROW_LON,
    ROW_SEGMENT,
    ROW_SIG,
    ROW_SIZE,
    ROW_T,
    ROW_UPDATE,
    ROW_VEL,
)
from hybridnav.sensors.records import NavSolution

#: IMU record fields and their row columns.
IMU_FIELDS = (
    ("t_s", IM_T),
    ("acc_x_mps2", IM_ACC), ("acc_y_mps2", IM_ACC + 1), ("acc_z_mps2", IM_ACC + 2),
    ("gyro_x_radps", IM_GYRO), ("gyro_y_radps", IM_GYRO + 1), ("gyro_z_radps", IM_GYRO + 2),
    ("roll_rad", IM_EULER), ("pitch_rad", IM_EULER + 1), ("yaw_rad", IM_EULER + 2),
    ("speed_mps", IM_SPEED),
)


def _num(value):
    return math.nan if value is None else float(value)


def imu_rows_from_samples(samples):
    """``(N, IM_SIZE)`` rows of :class:`~hybridnav.sensors.records.ImuSample` records (None is NaN)."""
    rows = np.full((len(samples), IM_SIZE), np.nan)
    for i, s in enumerate(samples):
        for name, col in IMU_FIELDS:
            rows[i, col] = _num(getattr(s, name))
        rows[i, IM_STALE] = 1.0 if s.stale else 0.0
    return rows


def imu_rows_from_columns(columns, n=None):
    """``(N, IM_SIZE)`` rows from IMU columns (a dict of arrays named as the records; absent
    columns are NaN, ``stale`` (bool) absent is False)."""
    if n is None:
        n = len(columns["t_s"])
    rows = np.full((n, IM_SIZE), np.nan)
    for name, col in IMU_FIELDS:
        if name in columns:
            rows[:, col] = columns[name]
    rows[:, IM_STALE] = columns["stale"] if "stale" in columns else 0.0
    return rows


def solution_columns(rows, segment=False):
    """The solution CSV columns (docs/formats.md) of ``(N, ROW_SIZE)`` solution rows (degrees for
    the attitude; ``update`` 0/1); with ``segment`` also the filter's segment (0, 1, ...)."""
    r = np.asarray(rows).reshape(-1, ROW_SIZE)
    columns = {
        "t_s": r[:, ROW_T], "lat_deg": r[:, ROW_LAT], "lon_deg": r[:, ROW_LON], "alt_hae_m": r[:, ROW_ALT],
        "vel_north_mps": r[:, ROW_VEL], "vel_east_mps": r[:, ROW_VEL + 1], "vel_down_mps": r[:, ROW_VEL + 2],
        "roll_deg": rad_to_deg(r[:, ROW_ATT]), "pitch_deg": rad_to_deg(r[:, ROW_ATT + 1]),
        "yaw_deg": rad_to_deg(r[:, ROW_ATT + 2]), "update": r[:, ROW_UPDATE],
        "sigma_north_m": r[:, ROW_SIG], "sigma_east_m": r[:, ROW_SIG + 1], "sigma_down_m": r[:, ROW_SIG + 2],
        "acc_north_mps2": r[:, ROW_ACC], "acc_east_mps2": r[:, ROW_ACC + 1],
    }
    if segment:
        columns["segment"] = r[:, ROW_SEGMENT]
    return columns


def solution_from_row(row, source):
    """One solution row as a :class:`NavSolution` (NaN as None)."""
    def v(i):
        x = float(row[i])
        return None if math.isnan(x) else x

    return NavSolution(
        t_s=v(ROW_T), lat_deg=v(ROW_LAT), lon_deg=v(ROW_LON), alt_hae_m=v(ROW_ALT),
        vel_north_mps=v(ROW_VEL), vel_east_mps=v(ROW_VEL + 1), vel_down_mps=v(ROW_VEL + 2),
        roll_rad=v(ROW_ATT), pitch_rad=v(ROW_ATT + 1), yaw_rad=v(ROW_ATT + 2),
        update=bool(row[ROW_UPDATE] == 1.0),
        sigma_north_m=v(ROW_SIG), sigma_east_m=v(ROW_SIG + 1), sigma_down_m=v(ROW_SIG + 2),
        acc_north_mps2=v(ROW_ACC), acc_east_mps2=v(ROW_ACC + 1), source=source,
    )


def solutions_from_rows(rows, source):
    """Solution rows as a list of :class:`NavSolution` records."""
    r = np.asarray(rows).reshape(-1, ROW_SIZE)
    return [solution_from_row(r[i], source) for i in range(len(r))]
