"""The RTS-smoothed solution of a strapdown run as solution rows (:mod:`hybridnav.core.stream`)."""

import numpy as np

from hybridnav.core.stream import (
    ROW_ACC,
    ROW_ALT,
    ROW_ATT,
    ROW_LAT,
    ROW_LON,
    ROW_SEGMENT,
    ROW_SIG,
    ROW_SIG_ATT,
    ROW_SIG_VEL,
    ROW_SIZE,
    ROW_T,
    ROW_UPDATE,
    ROW_VEL,
)


def smoothed_rows(smoothed, segment=0):
    """Rows of :meth:`hybridnav.fusion.ins.Ins15Filter.smooth`'s smoothed solution: one row per epoch
    time (updates at one time share an epoch; the last row of a time wins), ``update`` 0, no
    navigation-frame acceleration, no roll/pitch/yaw sigmas (NaN: they need the attitude
    covariance's off-diagonal terms, which the smoother does not keep), ``segment``
    (``ROW_SEGMENT``) the filter's segment."""
    t = smoothed["t_s"]
    ok = np.isfinite(t)
    t = t[ok]
    keep = np.ones(len(t), dtype=bool)
    keep[:-1] = np.diff(t) > 0
    s = {key: v[ok][keep] for key, v in smoothed["smoothed"].items()}
    rows = np.zeros((int(keep.sum()), ROW_SIZE))
    rows[:, ROW_T] = t[keep]
    rows[:, ROW_LAT] = s["lat_deg"]
    rows[:, ROW_LON] = s["lon_deg"]
    rows[:, ROW_ALT] = s["alt_hae_m"]
    rows[:, ROW_VEL:ROW_VEL + 3] = s["vel_n_mps"]
    rows[:, ROW_ATT:ROW_ATT + 3] = s["euler_rad"]
    rows[:, ROW_UPDATE] = 0.0
    rows[:, ROW_SIG:ROW_SIG + 3] = s["sigma_pos_ned_m"]
    rows[:, ROW_ACC:ROW_ACC + 2] = np.nan
    rows[:, ROW_SIG_VEL:ROW_SIG_VEL + 3] = s["sigma_vel_ned_mps"]
    rows[:, ROW_SIG_ATT:ROW_SIG_ATT + 3] = np.nan  # the smoother keeps only the covariance diagonals
    rows[:, ROW_SEGMENT] = segment
    return rows
