"""Errors of navigation solutions against truth or a reference trajectory; filter consistency.

Conventions in :mod:`hybridnav`.  Every error here is **solution minus reference**, the
displacement of the estimate from the truth (the opposite sign of the filters' error states
``dx = x_true - x_est``): ``along_track_m`` > 0 when the solution is ahead of the reference,
``cross_track_m`` > 0 when it is to the right of the direction of travel, ``vertical_m`` > 0 when
it is above.

Method (:func:`errors_vs_reference`):

* The solution is linearly interpolated to each reference epoch (latitude, longitude with the
  longitude unwrapped across the antimeridian, height).  A reference epoch outside the
  solution's time span, between two solution samples more than ``max_gap_s`` apart, or between
  two samples of different segments (a filter restarted at a split of its IMU's log: the
  solution CSV's ``segment``) has no error (NaN, ``valid`` False): nothing is extrapolated.  A
  solution has rows only once its filter has started (no row in a convergence wait or before the
  initialising fix), so the time before a filter starts, at the start of a run or after a
  restart, is never counted as error.
* North/east/down are the exact tangent-plane coordinates of the solution point in the NED
  frame at the reference point (through ECEF, :func:`hybridnav.core.frames.geodetic_to_ned`).
* Lever arm: the solution is at the IMU; the reference is at its own point (the vehicle
  origin of the simulator's truth, or the GNSS antenna).  Given the IMU's position relative to
  the reference point in body axes, ``lever_arm_b_m``, the error is
  ``(p_solution - p_reference) - C_nb l_b`` with ``C_nb`` from the reference attitude (or,
  without one, level with the yaw of the direction of travel).
* Along/cross-track use the reference's direction of travel: the heading of its horizontal
  velocity when given, else of its position differences (central differences, one-sided at the
  ends).  Where the reference moves slower than ``min_speed_mps`` the last direction is held
  (the first one before the vehicle first moves); a reference that never moves has NaN
  along/cross-track errors.
* The solution *before the update* at each epoch (:class:`SolutionSampler`, ``before_update``):
  a solution row is written after the updates at its sample, so at a GNSS reference epoch the
  row at (or just after) the fix has already used that very fix.  The a-priori position at the
  epoch is the last row strictly before it carried to the epoch with that row's own velocity
  (first order, Groves eq. 2.111: ``lat += v_N dt / (R_N + h)``, ``lon += v_E dt / ((R_E + h)
  cos lat)``, ``h -= v_D dt``), over at most ``max_gap_s`` and within one segment.  The end of a
  dead-reckoning window is measured on it (:func:`checkpoint_errors`): the drift when the
  first fix after the window arrives, before the filter has used it.

Layer 3: imports only core, sensors, fusion (docs/architecture.md).
"""

import math
from statistics import NormalDist

import numpy as np

from hybridnav.core._jit import jit
from hybridnav.core.constants import deg_to_rad, rad_to_deg
from hybridnav.core.earth import radii_of_curvature
from hybridnav.core.frames import geodetic_to_ned
from hybridnav.core.rotation import dcm_from_euler


@jit
def _ned_of_points(lat_rad, lon_rad, alt_m, lat0_rad, lon0_rad, alt0_m, out):
    """``out[i] = geodetic_to_ned(point i about origin i)`` for arrays of points (loop kernel)."""
    for i in range(lat_rad.shape[0]):
        n, e, d = geodetic_to_ned(lat_rad[i], lon_rad[i], alt_m[i], lat0_rad[i], lon0_rad[i], alt0_m[i])
        out[i, 0] = n
        out[i, 1] = e
        out[i, 2] = d


def ned_offsets(lat_deg, lon_deg, alt_hae_m, lat0_deg, lon0_deg, alt0_hae_m):
    """Tangent-plane NED coordinates [m] of points about per-point origins (arrays, degrees in).

    Parameters
    ----------
    lat_deg, lon_deg, alt_hae_m : array_like, shape (N,)
        The points.
    lat0_deg, lon0_deg, alt0_hae_m : array_like, shape (N,) or scalar
        The origins (one per point, or one for all).

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        North, east, down [m]; NaN rows where an input is NaN.
    """
    lat = np.asarray(lat_deg, dtype=float).reshape(-1)
    n = lat.shape[0]

    def arr(x):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (n,)))

    out = np.empty((n, 3))
    _ned_of_points(deg_to_rad(arr(lat)), deg_to_rad(arr(lon_deg)), arr(alt_hae_m),
                   deg_to_rad(arr(lat0_deg)), deg_to_rad(arr(lon0_deg)), arr(alt0_hae_m), out)
    return out


def _interpolate_to(t_query, t, values, max_gap_s, segment=None):
    """Linear interpolation of each row of ``values`` at ``t_query``; NaN outside, in gaps and (given
    the samples' ``segment``) between two segments."""
    t = np.asarray(t, dtype=float)
    idx = np.searchsorted(t, t_query, side="right")
    inside = (t_query >= t[0]) & (t_query <= t[-1])
    hi = np.clip(idx, 1, len(t) - 1)
    lo = hi - 1
    gap = t[hi] - t[lo]
    exact = t_query == t[lo]  # on a sample: no gap check needed
    joined = gap <= max_gap_s
    if segment is not None:
        segment = np.asarray(segment, dtype=float)
        joined &= segment[hi] == segment[lo]
    ok = inside & (joined | exact)
    out = []
    for v in values:
        res = np.interp(t_query, t, v)
        res[~ok] = np.nan
        out.append(res)
    return out, ok


def _travel_heading_rad(ref_t, ref_lat, ref_lon, ref_alt, ref_vel_n, min_speed_mps):
    """Direction of travel [rad from north, + towards east] at each reference epoch (see module doc)."""
    n = len(ref_t)
    if ref_vel_n is not None:
        vel = np.asarray(ref_vel_n, dtype=float)
        if vel.ndim != 2 or vel.shape[0] != n or vel.shape[1] not in (2, 3):
            raise ValueError("ref_vel_n must be (N, 3) NED (or (N, 2) north, east) velocity with N = %d, got shape %s"
                             % (n, vel.shape))
        vn = vel[:, 0]
        ve = vel[:, 1]
    else:
        if n < 2:
            return np.full(n, np.nan)
        i_next = np.minimum(np.arange(n) + 1, n - 1)
        i_prev = np.maximum(np.arange(n) - 1, 0)
        # Displacement from the previous to the next epoch, in NED at the previous one (the
        # frames differ by micro-radians over one epoch's travel).
        d = ned_offsets(ref_lat[i_next], ref_lon[i_next], ref_alt[i_next],
                        ref_lat[i_prev], ref_lon[i_prev], ref_alt[i_prev])
        dt = ref_t[i_next] - ref_t[i_prev]
        vn = d[:, 0] / dt
        ve = d[:, 1] / dt
    heading = np.arctan2(ve, vn)
    moving = np.hypot(vn, ve) >= min_speed_mps
    if not moving.any():
        return np.full(n, np.nan)
    # Hold the last heading while stopped; before the first movement use the first heading.
    last = np.where(moving, np.arange(n), -1)
    last = np.maximum.accumulate(last)
    first = int(np.flatnonzero(moving)[0])
    last[last < 0] = first
    return heading[last]


def errors_vs_reference(sol_t, sol_lat_deg, sol_lon_deg, sol_alt_m, ref_t, ref_lat_deg, ref_lon_deg,
                        ref_alt_m, ref_vel_n=None, ref_roll_rad=None, ref_pitch_rad=None,
                        ref_yaw_rad=None, lever_arm_b_m=None, sol_sigma_north_m=None,
                        sol_sigma_east_m=None, sol_sigma_down_m=None, max_gap_s=1.0,
                        min_speed_mps=0.5, sol_segment=None):
    """Position errors of a solution at each reference epoch (method in the module docstring).

    Parameters
    ----------
    sol_t, sol_lat_deg, sol_lon_deg, sol_alt_m : array_like, shape (M,)
        The solution (``t_s`` strictly increasing, position at the IMU).
    ref_t, ref_lat_deg, ref_lon_deg, ref_alt_m : array_like, shape (N,)
        The reference trajectory (``t_s`` strictly increasing).
    ref_vel_n : array_like, shape (N, 3) or (N, 2), optional
        Reference NED velocity [m/s] (down may be left out), for the direction of travel.
    ref_roll_rad, ref_pitch_rad, ref_yaw_rad : array_like, shape (N,), optional
        Reference attitude (ZYX, NED) for the lever arm.
    lever_arm_b_m : sequence of 3 float, optional
        IMU position relative to the reference point, body axes forward-right-down [m].
    sol_sigma_north_m, sol_sigma_east_m, sol_sigma_down_m : array_like, shape (M,), optional
        The solution's 1-sigma position errors, interpolated to the reference epochs.
    max_gap_s : float
        Largest solution sample spacing interpolated across [s].
    min_speed_mps : float
        Below this reference speed the direction of travel is held.
    sol_segment : array_like, shape (M,), optional
        The solution's segment per sample (a filter restarted at a split): never interpolated across.

    Returns
    -------
    dict of numpy.ndarray, each shape (N,)
        ``t_s``, ``north_m``, ``east_m``, ``down_m``, ``vertical_m`` (= -down), ``horizontal_m``,
        ``along_track_m``, ``cross_track_m``, ``heading_rad`` (direction of travel used),
        ``valid`` (bool); ``sigma_north_m``/``sigma_east_m``/``sigma_down_m`` when given.
        Errors are NaN where ``valid`` is False.
    """
    sol_t = np.asarray(sol_t, dtype=float)
    ref_t = np.asarray(ref_t, dtype=float)
    ref_lat = np.asarray(ref_lat_deg, dtype=float)
    ref_lon = np.asarray(ref_lon_deg, dtype=float)
    ref_alt = np.asarray(ref_alt_m, dtype=float)
    for name, t in (("sol_t", sol_t), ("ref_t", ref_t)):
        if len(t) == 0:
            raise ValueError("%s is empty" % name)
        if len(t) > 1 and not np.all(np.diff(t) > 0):
            i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise ValueError("%s must increase strictly: t[%d] = %r after %r" % (name, i, t[i], t[i - 1]))
    sol_lon_unwrapped = np.unwrap(np.asarray(sol_lon_deg, dtype=float), period=360.0)
    series = [np.asarray(sol_lat_deg, dtype=float), sol_lon_unwrapped, np.asarray(sol_alt_m, dtype=float)]
    sigmas = (sol_sigma_north_m, sol_sigma_east_m, sol_sigma_down_m)
    series += [np.asarray(s, dtype=float) for s in sigmas if s is not None]
    interpolated, valid = _interpolate_to(ref_t, sol_t, series, max_gap_s, sol_segment)
    names = [n for n, s_ in zip(("sigma_north_m", "sigma_east_m", "sigma_down_m"), sigmas) if s_ is not None]
    return _errors_at_epochs(ref_t, ref_lat, ref_lon, ref_alt, interpolated, valid, names, ref_vel_n,
                             ref_roll_rad, ref_pitch_rad, ref_yaw_rad, lever_arm_b_m, min_speed_mps)


def _errors_at_epochs(ref_t, ref_lat, ref_lon, ref_alt, interpolated, valid, sigma_names, ref_vel_n,
                      ref_roll_rad, ref_pitch_rad, ref_yaw_rad, lever_arm_b_m, min_speed_mps):
    """The errors of :func:`errors_vs_reference` from the solution already sampled at the reference epochs.

    ``interpolated``: latitude, unwrapped longitude, height, then the sigmas named in
    ``sigma_names``, each (N,) at ``ref_t`` (NaN where ``valid`` is False).
    """
    lat_i, lon_i, alt_i = interpolated[:3]
    lon_i = (lon_i + 180.0) % 360.0 - 180.0
    ned = ned_offsets(lat_i, lon_i, alt_i, ref_lat, ref_lon, ref_alt)
    heading = _travel_heading_rad(ref_t, ref_lat, ref_lon, ref_alt, ref_vel_n, min_speed_mps)
    if lever_arm_b_m is not None and any(v != 0.0 for v in lever_arm_b_m):
        ned -= _lever_arm_n(lever_arm_b_m, ref_roll_rad, ref_pitch_rad, ref_yaw_rad, heading)
    north, east, down = ned[:, 0], ned[:, 1], ned[:, 2]
    c = np.cos(heading)
    s = np.sin(heading)
    out = {
        "t_s": ref_t,
        "north_m": north,
        "east_m": east,
        "down_m": down,
        "vertical_m": -down,
        "horizontal_m": np.hypot(north, east),
        # Along = projection on the travel direction (cos psi, sin psi); cross = on its right
        # (-sin psi, cos psi): heading north, right is east.
        "along_track_m": north * c + east * s,
        "cross_track_m": -north * s + east * c,
        "heading_rad": heading,
        "valid": valid,
    }
    for name, values in zip(sigma_names, interpolated[3:]):
        out[name] = values
    return out


def errors_from_columns(solution, reference, lever_arm_b_m=None, **options):
    """:func:`errors_vs_reference` on the columns of a solution CSV and a reference CSV.

    Parameters
    ----------
    solution, reference : mapping of str to array
        Columns as docs/formats.md names them (``CsvTable.columns`` or the simulator's truth):
        the reference's optional ``vel_*_mps`` give the direction of travel and its optional
        ``roll_deg``/``pitch_deg``/``yaw_deg`` the attitude for the lever arm; the solution's
        ``sigma_*_m`` and ``segment`` are passed on when present.
    lever_arm_b_m : sequence of 3 float, optional
    **options
        ``max_gap_s``, ``min_speed_mps``.
    """
    vel, attitude = _reference_motion(reference)
    sigmas = {"sol_" + k: solution[k] for k in ("sigma_north_m", "sigma_east_m", "sigma_down_m") if k in solution}
    if "segment" in solution:
        sigmas["sol_segment"] = solution["segment"]
    return errors_vs_reference(
        solution["t_s"], solution["lat_deg"], solution["lon_deg"], solution["alt_hae_m"],
        reference["t_s"], reference["lat_deg"], reference["lon_deg"], reference["alt_hae_m"],
        ref_vel_n=vel, lever_arm_b_m=lever_arm_b_m, **{"ref_%s_rad" % a: v for a, v in attitude.items()},
        **sigmas, **options)


def _reference_motion(reference):
    """A reference's optional horizontal velocity (N, 2) and attitude {"roll": rad, ...} columns."""
    vel = None
    if "vel_north_mps" in reference and "vel_east_mps" in reference:
        vel = np.column_stack([reference["vel_north_mps"], reference["vel_east_mps"]])
    attitude = {}
    for axis in ("roll", "pitch", "yaw"):
        if axis + "_deg" in reference:
            attitude[axis] = deg_to_rad(np.asarray(reference[axis + "_deg"], dtype=float))
    return vel, attitude


class SolutionSampler:
    """The streaming form of :func:`errors_from_columns`: a solution pushed in chunks, sampled at the
    reference epochs as it goes, so only reference-rate values are kept.

    ``push(columns)`` takes consecutive chunks of solution CSV columns (``t_s`` increasing across
    chunks; empty chunks allowed); :meth:`errors` then gives what :func:`errors_from_columns`
    gives for the concatenated solution, bit for bit away from the antimeridian (the interpolation
    of each reference epoch uses the same two samples; the last sample of a chunk is carried
    into the next, and an epoch on a chunk's last sample is left to the next chunk or to the
    end, where the whole-solution rules apply).  Memory: the reference epochs and, per
    epoch, the sampled values; nothing at the solution's rate.
    """

    _SIGMAS = ("sigma_north_m", "sigma_east_m", "sigma_down_m")

    def __init__(self, reference, lever_arm_b_m=None, max_gap_s=1.0, min_speed_mps=0.5):
        self.reference = reference
        self.lever_arm_b_m = lever_arm_b_m
        self.max_gap_s = max_gap_s
        self.min_speed_mps = min_speed_mps
        self.ref_t = np.asarray(reference["t_s"], dtype=float)
        if len(self.ref_t) > 1 and not np.all(np.diff(self.ref_t) > 0):
            i = int(np.flatnonzero(np.diff(self.ref_t) <= 0)[0]) + 1
            raise ValueError("ref_t must increase strictly: t[%d] = %r after %r" % (i, self.ref_t[i], self.ref_t[i - 1]))
        self._names = None
        self._values = None
        self._valid = np.zeros(len(self.ref_t), dtype=bool)
        self._carry = None  # (t, [values]) of the last sample pushed
        self._carry_segment = None  # its segment (a solution with a ``segment`` column)
        self._prior = np.full((len(self.ref_t), 3), np.nan)  # lat, lon, alt before the update at each epoch
        self._prior_carry = None  # (t, lat, lon, alt, vn, ve, vd, segment) of the last sample pushed
        self.n_samples = 0

    def _series(self, columns):
        lon = np.asarray(columns["lon_deg"], dtype=float)
        if self._carry is None:
            lon_u = np.unwrap(lon, period=360.0)
        else:
            lon_u = np.unwrap(np.concatenate(([self._carry[1][1]], lon)), period=360.0)[1:]
        out = [np.asarray(columns["lat_deg"], dtype=float), lon_u, np.asarray(columns["alt_hae_m"], dtype=float)]
        return out + [np.asarray(columns[n], dtype=float) for n in self._names[3:]]

    def _fill(self, sel, t, series, segment=None):
        if not sel.size:
            return
        got, ok = _interpolate_to(self.ref_t[sel], t, series, self.max_gap_s, segment)
        for dst, src in zip(self._values, got):
            dst[sel] = src
        self._valid[sel] = ok

    def push(self, columns):
        """Add the next chunk of solution columns (``t_s``, ``lat_deg``, ``lon_deg``, ``alt_hae_m``, sigmas)."""
        t = np.asarray(columns["t_s"], dtype=float)
        if not len(t):
            return
        if self._names is None:
            self._names = ["lat_deg", "lon_deg", "alt_hae_m"] + [n for n in self._SIGMAS if n in columns]
            self._values = [np.full(len(self.ref_t), np.nan) for _ in self._names]
        if len(t) > 1 and not np.all(np.diff(t) > 0) or (self._carry is not None and t[0] <= self._carry[0]):
            raise ValueError("SolutionSampler.push: solution t_s must increase strictly across chunks")
        series = self._series(columns)
        segment = np.asarray(columns["segment"], dtype=float) if "segment" in columns else None
        if self._carry is not None:
            t = np.concatenate(([self._carry[0]], t))
            series = [np.concatenate(([c], s)) for c, s in zip(self._carry[1], series)]
            if segment is not None:
                segment = np.concatenate(([self._carry_segment], segment))
        self.n_samples += len(columns["t_s"])
        # epochs in [t[0], t[-1]): bracketed by two samples of this chunk (or on its first one)
        lo = int(np.searchsorted(self.ref_t, t[0], side="left"))
        hi = int(np.searchsorted(self.ref_t, t[-1], side="left"))
        if len(t) > 1:
            self._fill(np.arange(lo, hi), t, series, segment)
        self._carry = (float(t[-1]), [float(s[-1]) for s in series])
        self._carry_segment = None if segment is None else float(segment[-1])
        self._push_prior(columns)
        self._tail = (t[-2:], [s[-2:] for s in series], None if segment is None else segment[-2:])

    def _push_prior(self, columns):
        """The a-priori position at the epochs after each sample (module docstring, "before the update")."""
        if not all(k in columns for k in ("vel_north_mps", "vel_east_mps", "vel_down_mps")):
            return
        names = ("t_s", "lat_deg", "lon_deg", "alt_hae_m", "vel_north_mps", "vel_east_mps", "vel_down_mps")
        cols = [np.asarray(columns[k], dtype=float) for k in names]
        cols.append(np.asarray(columns["segment"], dtype=float) if "segment" in columns else np.zeros(len(cols[0])))
        if self._prior_carry is not None:
            cols = [np.concatenate(([c], v)) for c, v in zip(self._prior_carry, cols)]
        t, lat, lon, alt, vn, ve, vd, segment = cols
        # epochs in (t[0], t[-1]]: the sample before each is of this chunk (or the carried one)
        lo = int(np.searchsorted(self.ref_t, t[0], side="right"))
        hi = int(np.searchsorted(self.ref_t, t[-1], side="right"))
        self._prior_carry = tuple(float(v[-1]) for v in cols)
        if hi <= lo:
            return
        sel = np.arange(lo, hi)
        before = np.searchsorted(t, self.ref_t[sel], side="left") - 1
        after = np.minimum(before + 1, len(t) - 1)
        dt = self.ref_t[sel] - t[before]
        ok = (dt <= self.max_gap_s) & (segment[before] == segment[after])
        sel, before, dt = sel[ok], before[ok], dt[ok]
        lat_rad = deg_to_rad(lat[before])
        r_meridian, r_prime = np.vectorize(radii_of_curvature, otypes=[float, float])(lat_rad)
        # Groves eq. 2.111, first order over dt
        self._prior[sel, 0] = lat[before] + rad_to_deg(vn[before] * dt / (r_meridian + alt[before]))
        self._prior[sel, 1] = lon[before] + rad_to_deg(ve[before] * dt / ((r_prime + alt[before]) * np.cos(lat_rad)))
        self._prior[sel, 2] = alt[before] - vd[before] * dt

    def errors(self):
        """The :func:`errors_vs_reference` dictionary at every reference epoch, with ``before_update``: the
        same dictionary of the a-priori solution (module docstring) when the solution has velocities."""
        if self._carry is None:
            raise ValueError("SolutionSampler.errors: no solution sample was pushed")
        # epochs on the very last sample: the whole-solution rule (the last interval's gap applies)
        t_tail, s_tail, segment_tail = self._tail
        sel = np.flatnonzero(self.ref_t == self._carry[0])
        self._fill(sel, t_tail, s_tail, segment_tail)
        r = self.reference
        vel, attitude = _reference_motion(r)
        ref = (self.ref_t, np.asarray(r["lat_deg"], dtype=float), np.asarray(r["lon_deg"], dtype=float),
               np.asarray(r["alt_hae_m"], dtype=float))
        motion = (vel, attitude.get("roll"), attitude.get("pitch"), attitude.get("yaw"), self.lever_arm_b_m,
                  self.min_speed_mps)
        out = _errors_at_epochs(*ref, self._values, self._valid, self._names[3:], *motion)
        if self._prior_carry is not None:
            prior = [self._prior[:, 0], self._prior[:, 1], self._prior[:, 2]]
            out["before_update"] = _errors_at_epochs(*ref, prior, np.isfinite(self._prior[:, 0]), [], *motion)
        return out


def _lever_arm_n(lever_arm_b_m, roll_rad, pitch_rad, yaw_rad, heading_rad):
    """``C_nb l_b`` at each epoch (NED, metres), from the reference attitude or level + travel yaw."""
    n = len(heading_rad)
    if yaw_rad is None:
        roll = np.zeros(n)
        pitch = np.zeros(n)
        yaw = np.nan_to_num(heading_rad)
    else:
        yaw = np.asarray(yaw_rad, dtype=float)
        roll = np.zeros(n) if roll_rad is None else np.asarray(roll_rad, dtype=float)
        pitch = np.zeros(n) if pitch_rad is None else np.asarray(pitch_rad, dtype=float)
    lx, ly, lz = (float(v) for v in lever_arm_b_m)
    out = np.empty((n, 3))
    _rotate_lever_arm(np.ascontiguousarray(roll), np.ascontiguousarray(pitch), np.ascontiguousarray(yaw),
                      lx, ly, lz, out)
    return out


@jit
def _rotate_lever_arm(roll_rad, pitch_rad, yaw_rad, lx, ly, lz, out):
    """``out[i] = C_nb(roll_i, pitch_i, yaw_i) @ l_b`` (loop kernel; ZYX as in core.rotation)."""
    for i in range(roll_rad.shape[0]):
        c = dcm_from_euler(roll_rad[i], pitch_rad[i], yaw_rad[i])
        out[i, 0] = c[0] * lx + c[1] * ly + c[2] * lz
        out[i, 1] = c[3] * lx + c[4] * ly + c[5] * lz
        out[i, 2] = c[6] * lx + c[7] * ly + c[8] * lz


#: The footnote marker of a checkpoint measured before the update (``"before_update": true``) in the
#: drift tables (``hybridnav run``'s and the report's) and the drift figure, and its legend line.
BEFORE_UPDATE_MARK = "*"
BEFORE_UPDATE_LEGEND = ("%s measured on the solution just before the update at the first fix after the gap, "
                        "carried over one IMU period" % BEFORE_UPDATE_MARK)


def numbered_window_label(windows, index):
    """A dead-reckoning window as the terminal, the report and its figures name it: its kind and its
    1-based number, ``"gnss gap 2"``, ``"outage 1"`` (``windows``: ``(start, end, kind)`` triples;
    ``"outage"`` for an index outside them)."""
    windows = windows or ()
    kind = windows[index][2] if 0 <= index < len(windows) else "outage"
    return "%s %d" % (kind, index + 1)


def checkpoint_errors(errors, name, outages, checkpoints_s, tolerance_s):
    """Errors at each outage's checkpoints (``t_into_outage_s`` after its start).

    Parameters
    ----------
    errors : dict
        From :func:`errors_vs_reference`.
    name : str
        The solution name (``<imu>-<model>``), copied into each record.
    outages : sequence of (start_t_s, end_t_s)
        Outage windows in POSIX seconds, in the scenario's order (index from 0).
    checkpoints_s : sequence of float
        Times into each outage [s].
    tolerance_s : float
        The reference epoch nearest a checkpoint is used when within this (half a GNSS interval).

    Returns
    -------
    (checkpoints, skipped) : (list of dict, list of dict)
        A checkpoint holds ``imu, outage_index, outage_start_s, t_into_outage_s, t_s,
        horizontal_m, along_track_m, cross_track_m, vertical_m, north_m, east_m`` (the
        metrics.json record).  A skipped one holds ``imu, outage_index, outage_start_s,
        t_into_outage_s, reason``: after the outage end, no reference epoch within the
        tolerance, or no solution at that epoch.  A checkpoint whose reference epoch is at or
        after the window's end (the first fix after it, for a GNSS gap) is measured on the
        solution before the update (``errors["before_update"]``, when given): ``"before_update":
        true`` in its record.
    """
    t_ref = np.asarray(errors["t_s"], dtype=float)
    checkpoints = []
    skipped = []
    for k, (start_s, end_s) in enumerate(outages):
        for t_into in checkpoints_s:
            head = {"imu": name, "outage_index": k, "outage_start_s": float(start_s), "t_into_outage_s": float(t_into)}
            t_cp = start_s + t_into
            if t_cp > end_s:
                skipped.append(dict(head, reason="after the outage end (outage lasts %.3f s)" % (end_s - start_s)))
                continue
            i = int(np.clip(np.searchsorted(t_ref, t_cp), 1, len(t_ref) - 1)) if len(t_ref) > 1 else 0
            if len(t_ref) > 1 and abs(t_ref[i - 1] - t_cp) <= abs(t_ref[i] - t_cp):
                i -= 1
            if abs(t_ref[i] - t_cp) > tolerance_s:
                skipped.append(dict(head, reason="no reference epoch within %.3f s of t_s %.3f (nearest %.3f)"
                                    % (tolerance_s, t_cp, t_ref[i])))
                continue
            at_end = t_ref[i] >= end_s and "before_update" in errors
            err = errors["before_update"] if at_end else errors
            if not err["valid"][i] or not np.isfinite(err["along_track_m"][i]):
                why = "no solution" if not err["valid"][i] else "no direction of travel"
                skipped.append(dict(head, reason="%s%s at the reference epoch t_s %.3f"
                                    % (why, " before the update" if at_end else "", t_ref[i])))
                continue
            rec = dict(head, t_s=float(t_ref[i]))
            for key in ("horizontal_m", "along_track_m", "cross_track_m", "vertical_m", "north_m", "east_m"):
                rec[key] = float(err[key][i])
            if at_end:
                rec["before_update"] = True
            checkpoints.append(rec)
    return checkpoints, skipped


def summary(errors):
    """Errors over the run: horizontal RMS and max, vertical RMS, epoch count, horizontal NEES.

    ``nees_horizontal_mean`` (when the solution's north/east sigmas were given) is the mean of
    ``(n/sigma_n)^2 + (e/sigma_e)^2``: the solution files carry no north-east covariance, so this
    is the diagonal approximation of :func:`nees` with 2 degrees of freedom.  Values are None
    when no epoch is valid.
    """
    ok = np.asarray(errors["valid"], dtype=bool) & np.isfinite(errors["horizontal_m"])
    h = errors["horizontal_m"][ok]
    out = {
        "horizontal_rms_m": float(np.sqrt(np.mean(h * h))) if h.size else None,
        "horizontal_max_m": float(np.max(h)) if h.size else None,
        "vertical_rms_m": float(np.sqrt(np.mean(errors["vertical_m"][ok] ** 2))) if h.size else None,
        "n_epochs": int(h.size),
    }
    if "sigma_north_m" in errors and "sigma_east_m" in errors:
        sn = errors["sigma_north_m"][ok]
        se = errors["sigma_east_m"][ok]
        good = (sn > 0) & (se > 0)
        if good.any():
            q = (errors["north_m"][ok][good] / sn[good]) ** 2 + (errors["east_m"][ok][good] / se[good]) ** 2
            out["nees_horizontal_mean"] = float(np.mean(q))
        else:
            out["nees_horizontal_mean"] = None
    return out


def metrics_dict(errors_by_solution, outages, checkpoints_s, tolerance_s, reference=None):
    """The ``metrics.json`` document (docs/formats.md) for several solutions.

    Parameters
    ----------
    errors_by_solution : dict of str to dict
        Solution name -> :func:`errors_vs_reference` result.
    outages, checkpoints_s, tolerance_s
        As for :func:`checkpoint_errors`.
    reference : str, optional
        What the reference was ("sim", "gnss" or a file name).

    Returns
    -------
    dict
        ``{"format", "version", "reference", "checkpoints", "skipped_checkpoints", "summary"}``.
    """
    checkpoints = []
    skipped = []
    summaries = {}
    for name, errors in errors_by_solution.items():
        cps, skip = checkpoint_errors(errors, name, outages, checkpoints_s, tolerance_s)
        checkpoints += cps
        skipped += skip
        summaries[name] = summary(errors)
    doc = {"format": "hybridnav-metrics", "version": 1}
    if reference is not None:
        doc["reference"] = str(reference)
    doc.update({"checkpoints": checkpoints, "skipped_checkpoints": skipped, "summary": summaries})
    return doc


def nees(err, cov):
    """Normalised estimation error squared ``e_i^T P_i^-1 e_i`` per epoch (Bar-Shalom et al. 2001, 5.4.2).

    Parameters
    ----------
    err : array_like, shape (N, k)
        Estimation errors (either sign convention: the form is quadratic).
    cov : array_like, shape (N, k, k)
        The filter's covariance at each epoch.

    Returns
    -------
    numpy.ndarray, shape (N,)
        For a consistent filter each value is chi-square with k degrees of freedom (mean k).

    Raises
    ------
    ValueError
        Shapes disagree, or a covariance is singular (its epoch index is named).
    """
    err = np.asarray(err, dtype=float)
    cov = np.asarray(cov, dtype=float)
    if err.ndim != 2 or cov.shape != (err.shape[0], err.shape[1], err.shape[1]):
        raise ValueError("nees: err must be (N, k) and cov (N, k, k); got %s and %s" % (err.shape, cov.shape))
    try:
        x = np.linalg.solve(cov, err[..., None])[..., 0]
    except np.linalg.LinAlgError:
        bad = [i for i in range(len(cov)) if np.linalg.matrix_rank(cov[i]) < cov.shape[1]]
        raise ValueError("nees: singular covariance at epoch(s) %s" % bad[:10]) from None
    return np.einsum("ij,ij->i", err, x)


def chi2_quantile(p, dof):
    """Chi-square quantile by the Wilson-Hilferty approximation (Wilson and Hilferty 1931).

    ``x_p = k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3`` with ``z_p`` the standard normal quantile.
    Measured against tabulated quantiles (tests/test_evaluation.py): k = 3, -16 % at p = 0.025
    and -7 % at 0.05 but within 0.6 % in the upper tail; k = 10 within 0.8 %; k >= 30 within
    0.02 %.  :func:`chi2_bounds` uses ``k = dof * n_runs``, usually hundreds or more.
    """
    if not 0.0 < p < 1.0:
        raise ValueError("chi2_quantile: p must be in (0, 1), got %r" % (p,))
    if not dof > 0:
        raise ValueError("chi2_quantile: dof must be > 0, got %r" % (dof,))
    z = NormalDist().inv_cdf(p)
    a = 2.0 / (9.0 * dof)
    return dof * max(1.0 - a + z * math.sqrt(a), 0.0) ** 3


def chi2_bounds(dof, n_runs, alpha=0.05):
    """Two-sided ``1 - alpha`` acceptance interval for the mean of ``n_runs`` NEES values.

    With ``n_runs`` independent NEES of ``dof`` degrees of freedom, ``n_runs * mean`` is
    chi-square with ``n_runs * dof`` degrees of freedom (Bar-Shalom et al. 2001, 5.4.2), so the
    interval is ``[x_{alpha/2}, x_{1-alpha/2}] / n_runs`` (quantiles from :func:`chi2_quantile`).

    Returns
    -------
    (lower, upper) : tuple of float
    """
    if n_runs < 1:
        raise ValueError("chi2_bounds: n_runs must be >= 1, got %r" % (n_runs,))
    k = dof * n_runs
    return chi2_quantile(alpha / 2.0, k) / n_runs, chi2_quantile(1.0 - alpha / 2.0, k) / n_runs
