"""The compiled pipeline loops (core/engine_ahrs9.py, core/engine_ins15.py) against the host filters.

(a) ahrs9: :class:`hybridnav.fusion.runners.Ahrs9Runner` (the loop over IMU rows and the fix table)
    against :class:`hybridnav.fusion.filters.Ahrs9Filter` driven here sample by sample with the
    same inputs.  The runtime the loop does around the filter is written out here from the
    module docstring of ``engine_ahrs9``: rejected samples (non-finite, repeated or backward
    time, stale), fixes due before the sample, the convergence wait, the device's NWU angles,
    levelling (held circular mean of the window's roll and pitch, computed here with numpy),
    initialisation at the first fix allowed to after the wait, prediction, the due fixes'
    updates, the row.  Both models, several re-anchorings of the corrected one.
(b) ins15: :class:`hybridnav.fusion.runners.Ins15Runner` against
    :class:`hybridnav.fusion.ins.Ins15Filter` on a short simulated drive where the logic
    coincides: initialisation from the window-mean specific force, propagation, the GNSS
    position (carried over the fix's lag, Groves eq. 2.111, written here) and velocity through
    the gate (an outlier rejected), the heading from the first fast velocity, NHC on the
    constraint grid; 15 and 21 states, the covariance propagated every step and every 50 ms
    (the host brings it up to date before each of its updates, the loop at each event sample:
    the same samples here).
(c) JIT vs no JIT: short cases of both engines in a child process with ``HYBRIDNAV_NO_JIT=1``
    (the kernels as plain Python, as under MicroPython) against the compiled run; the inputs
    go to the child as raw float64 bytes (``.npy``).
(d) Chunk invariance: one call over all rows gives, bit for bit, the rows and state of calls over
    random chunk sizes (the state is carried in the buffers), events included (the World
    Magnetic Model declination the ahrs9 loop asks for, the smoother history the ins15 loop
    asks the host to grow).

Tolerances: the same functions run on the same inputs on both sides, so states agree to 1e-12
relative (covariances to 1e-12 of ``sqrt(P_ii P_jj)``), and to the last bit where the test feeds
the host exactly the loop's inputs (for ahrs9 the loop's own levelled angles: the mean computed
here with numpy rounds differently in the last bit).
"""

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hybridnav.core import _jit
from hybridnav.core import ahrs9
from hybridnav.core import engine_ahrs9 as ea
from hybridnav.core import engine_ins15 as ei
from hybridnav.core import ins15 as ik
from hybridnav.core import ins15_filter as f
from hybridnav.core.constants import deg_to_rad, rad_to_deg
from hybridnav.core.earth import radii_of_curvature
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.core.rotation import dcm_from_quat, euler_nwu_to_ned
from hybridnav.core.stream import (
    FX_ALT,
    FX_LAT,
    FX_LON,
    FX_SIG,
    FX_SIGV,
    FX_SIZE,
    FX_T,
    FX_USE,
    FX_VEL,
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
    ROW_SIG_VEL,
    ROW_SIZE,
    ROW_T,
    ROW_UPDATE,
    ROW_VEL,
    USE_INIT,
    USE_UPDATE,
)
from hybridnav.fusion.filters import Ahrs9Filter
from hybridnav.fusion.ins import Ins15Filter
from hybridnav.fusion.measurements import GnssFix, GnssPosition, GnssVelocity, NonHolonomic, Odometer
from hybridnav.fusion.runners import Ahrs9Runner, Ins15Runner
from hybridnav.scenario import FilterSettings, Ins15Settings, ahrs9_config, ins15_config
from hybridnav.sensors.records import ImuSample
from hybridnav.sim.trajectory import build_trajectory

RATE_HZ = 50.0
T0_S = 1.75e9  # 2025-06-15: inside WMM2025
START = {"lat_deg": 45.2, "lon_deg": 7.6, "alt_hae_m": 250.0, "heading_deg": 30.0, "speed_mps": 12.0}
SEGMENTS = [{"kind": "straight", "duration_s": 12.0},
            {"kind": "turn", "angle_deg": 90.0, "radius_m": 60.0},
            {"kind": "accelerate", "speed_mps": 20.0, "accel_mps2": 2.0},
            {"kind": "turn", "angle_deg": -120.0, "radius_m": 80.0},
            {"kind": "climb", "height_m": 8.0, "length_m": 200.0},
            {"kind": "straight", "duration_s": 5.0}]
TRAJ = build_trajectory(START, SEGMENTS, rate_hz=RATE_HZ, t0_s=T0_S)
N = len(TRAJ.t_s)
DECL_DEG = 2.5
LEVER = (0.5, -0.2, -1.0)
NAN = math.nan


# ---------------------------------------------------------------------------
# inputs: IMU rows and fix tables (stream.py layouts)
# ---------------------------------------------------------------------------
def imu_rows(seed=3, defects=True, nwu=False):
    """``(N, IM_SIZE)`` rows of the drive: noisy biased rates and specific force, the AHRS angles
    (NED ZYX, magnetic yaw; NWU with ``nwu``) with noise; with ``defects`` a NaN sample, a
    repeated time, a stale row and a time going backwards."""
    rng = np.random.default_rng(seed)
    rows = np.zeros((N, IM_SIZE))
    rows[:, IM_T] = T0_S + TRAJ.t_s
    rows[:, IM_ACC:IM_ACC + 3] = TRAJ.f_b + np.array([0.05, -0.03, 0.04]) + rng.normal(0.0, 0.02, (N, 3))
    rows[:, IM_GYRO:IM_GYRO + 3] = TRAJ.omega_ib_b + deg_to_rad(0.05) + rng.normal(0.0, 2e-3, (N, 3))
    roll = TRAJ.roll_rad + rng.normal(0.0, 2e-3, N)
    pitch = TRAJ.pitch_rad + rng.normal(0.0, 2e-3, N)
    yaw = TRAJ.yaw_rad - deg_to_rad(DECL_DEG) + rng.normal(0.0, 5e-3, N)
    if nwu:
        roll, pitch, yaw = euler_nwu_to_ned(roll, pitch, yaw)  # its own inverse: NED -> NWU
    rows[:, IM_EULER] = roll
    rows[:, IM_EULER + 1] = pitch
    rows[:, IM_EULER + 2] = yaw
    rows[:, IM_SPEED] = NAN
    if defects:
        rows[400, IM_ACC + 1] = NAN
        rows[601, IM_T] = rows[600, IM_T]  # repeated time
        rows[800, IM_STALE] = 1.0
        rows[1001, IM_T] = rows[1000, IM_T] - 0.005  # backwards
    return rows


def fix_rows(seed=4, lag_s=0.007, every=int(RATE_HZ), outlier=None, first=0):
    """Fixes at 1 Hz measured ``lag_s`` before a sample: positions with 1-2 m noise, NED velocity
    (vD not measured on every other fix, no velocity at all on every seventh), sigmas given on
    most, left to the filter (NaN) on every fifth; all may initialise and update but fix 3 (init
    only) and fix 4 (update only).  ``outlier``: the index of a fix moved 300 m north."""
    rng = np.random.default_rng(seed)
    idx = np.arange(every + first, N, every)
    rows = np.full((len(idx), FX_SIZE), NAN)
    for a, i in enumerate(idx):
        dn, de, dd = rng.normal(0.0, 1.0, 3) * (1.5, 1.5, 2.5)
        if a == outlier:
            dn += 300.0
        lat, lon, h = geodetic_from_curvilinear_offset(dn, de, dd, TRAJ.lat_rad[i], TRAJ.lon_rad[i],
                                                       TRAJ.alt_hae_m[i])
        o = rows[a]
        o[FX_T] = T0_S + TRAJ.t_s[i] - lag_s
        o[FX_USE] = {3: USE_INIT, 4: USE_UPDATE}.get(a, USE_INIT | USE_UPDATE)
        o[FX_LAT], o[FX_LON], o[FX_ALT] = rad_to_deg(lat), rad_to_deg(lon), h
        if a % 7 != 6:
            o[FX_VEL:FX_VEL + 3] = TRAJ.vel_n[i] + rng.normal(0.0, 0.1, 3)
            if a % 2:
                o[FX_VEL + 2] = NAN
            if a % 5 != 2:
                o[FX_SIGV:FX_SIGV + 3] = (0.1, 0.1, 0.15)
        if a % 5 != 2:
            o[FX_SIG:FX_SIG + 3] = (1.5, 1.5, 2.5)
    return rows


def _close(a, b, rel=1e-12, floor=1e-300, what=""):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    ok = ~np.isnan(b)
    err = np.abs(a[ok] - b[ok])
    scale = np.maximum(np.abs(b[ok]), floor)
    assert np.all(err <= rel * scale), "%s: worst %g relative" % (what, np.max(err / scale))


def _cov_close(Pa, Pb, n, rel=1e-12, what="P"):
    Pa = np.asarray(Pa, dtype=float).reshape(n, n)
    Pb = np.asarray(Pb, dtype=float).reshape(n, n)
    d = np.sqrt(np.abs(np.diag(Pb)))
    scale = np.maximum(np.outer(d, d), 1e-300)
    err = np.abs(Pa - Pb) / scale
    assert np.max(err) <= rel, "%s: worst %g of sqrt(P_ii P_jj)" % (what, np.max(err))


def _row_of(sol):
    """A :class:`NavSolution` as a ``ROW_*`` row (None as NaN)."""
    def v(x):
        return NAN if x is None else x

    r = np.full(ROW_SIZE, NAN)
    r[ROW_SEGMENT] = 0.0  # the runner's (the host filter has no restarts)
    r[ROW_T] = sol.t_s
    r[ROW_LAT], r[ROW_LON], r[ROW_ALT] = sol.lat_deg, sol.lon_deg, sol.alt_hae_m
    r[ROW_VEL:ROW_VEL + 3] = v(sol.vel_north_mps), v(sol.vel_east_mps), v(sol.vel_down_mps)
    r[ROW_ATT:ROW_ATT + 3] = v(sol.roll_rad), v(sol.pitch_rad), v(sol.yaw_rad)
    r[ROW_UPDATE] = 1.0 if sol.update else 0.0
    r[ROW_SIG:ROW_SIG + 3] = v(sol.sigma_north_m), v(sol.sigma_east_m), v(sol.sigma_down_m)
    r[ROW_ACC:ROW_ACC + 2] = v(sol.acc_north_mps2), v(sol.acc_east_mps2)
    return r


def _compare_rows(got, ref, cols, what):
    """Solution rows column group by column group (lat/lon relative; the rest relative with a floor)."""
    assert got.shape == ref.shape, (what, got.shape, ref.shape)
    assert np.array_equal(got[:, ROW_T], ref[:, ROW_T]), what
    assert np.array_equal(got[:, ROW_UPDATE], ref[:, ROW_UPDATE]), what
    for name, c, floor in (("lat/lon", slice(ROW_LAT, ROW_LON + 1), 1.0), ("alt", slice(ROW_ALT, ROW_ALT + 1), 1.0),
                           ("vel", slice(ROW_VEL, ROW_VEL + 3), 1.0), ("att", slice(ROW_ATT, ROW_ATT + 3), 1.0),
                           ("sig", slice(ROW_SIG, ROW_SIG + 3), 1e-3), ("acc", slice(ROW_ACC, ROW_ACC + 2), 1.0)):
        if name in cols:
            _close(got[:, c], ref[:, c], floor=floor, what="%s rows %s" % (what, name))


# ---------------------------------------------------------------------------
# (a) ahrs9: the loop against the host filter
# ---------------------------------------------------------------------------
CONV_S = 2.0
LEV_S = 3.0


def ahrs9_settings(model, reanchor_m=150.0, declination_deg=DECL_DEG):
    st = FilterSettings(convergence_s=CONV_S, levelling="roll_pitch", levelling_s=LEV_S, reanchor_m=reanchor_m,
                        declination_deg=declination_deg)
    return ahrs9_config(st, model, 4.0)


def _run_in_chunks(runner, imu, chunks):
    """``runner.run`` over ``imu`` in ``chunks`` of rows (None: one call), the rows concatenated."""
    if chunks is None:
        return runner.run(imu)
    parts = []
    k = 0
    for c in chunks:
        parts.append(runner.run(imu[k:k + c]))
        k += c
    assert k == len(imu)
    return np.concatenate(parts)


def run_ahrs9_runner(config, imu, fix, nwu=False, chunks=None):
    """The loop through :class:`Ahrs9Runner` over ``imu`` (in ``chunks`` of rows, None: one call)."""
    r = Ahrs9Runner("t-" + config.model, "t", config, "nwu" if nwu else "ned", 0.0)
    r.add_fixes(fix)
    return r, _run_in_chunks(r, imu, chunks)


def _held_mean(angles):
    """Circular mean of angles (numpy, independent of the loop's running sums)."""
    return math.atan2(float(np.sum(np.sin(angles))), float(np.sum(np.cos(angles))))


def run_ahrs9_host(config, imu, fix, nwu=False, held=None):
    """:class:`Ahrs9Filter` driven sample by sample with the runtime of ``engine_ahrs9`` written out here
    (``held``: the levelled roll and pitch to use instead of the mean computed here)."""
    held_given = held
    filt = Ahrs9Filter(config, "host")
    t_kept = None
    conv_end = None
    lev = []  # (roll, pitch) NED of the kept samples in the levelling window
    held = None
    j = 0
    counts = {"nonfinite": 0, "duplicate": 0, "backwards": 0, "stale": 0, "convergence": 0, "before_init": 0,
              "processed": 0, "fix_before_init": 0, "init": 0, "update": 0}
    rows = []
    for row in imu:
        t = row[IM_T]
        acc = row[IM_ACC:IM_ACC + 3]
        ang = row[IM_EULER:IM_EULER + 3]
        gyro = row[IM_GYRO:IM_GYRO + 3]  # the rate of the last prediction (the corrected lever arm's)
        if not (np.isfinite(t) and np.all(np.isfinite(acc)) and np.all(np.isfinite(ang))):
            counts["nonfinite"] += 1
            continue
        if t_kept is not None and t <= t_kept:
            counts["duplicate" if t == t_kept else "backwards"] += 1
            continue
        if row[IM_STALE] == 1.0:
            counts["stale"] += 1
            continue
        # fixes due before the sample: before the initialisation, the first allowed to start it
        j_end = j
        while j_end < len(fix) and fix[j_end, FX_T] <= t:
            j_end += 1
        if not filt.initialised:
            while j < j_end:
                fx = fix[j]
                j += 1
                use = int(fx[FX_USE])
                if conv_end is None or fx[FX_T] < conv_end or not use & USE_INIT:
                    counts["fix_before_init"] += 1 if use & USE_INIT else 0
                    continue
                vel = [0.0 if math.isnan(v) else v for v in fx[FX_VEL:FX_VEL + 3]]
                filt.initialise(fx[FX_T], fx[FX_LAT], fx[FX_LON], fx[FX_ALT], vel)
                counts["init"] += 1
                break
        t_kept = t
        if conv_end is None:
            conv_end = t + config.convergence_s
        if t < conv_end:
            counts["convergence"] += 1
            continue
        roll, pitch, yaw = (float(a) for a in ang)
        if nwu:
            roll, pitch, yaw = euler_nwu_to_ned(roll, pitch, yaw)
        if held is None and t < conv_end + config.levelling_s:
            lev.append((roll, pitch))  # the window: the angles as given
        else:
            if held is None:
                a = np.array(lev)
                held = (_held_mean(a[:, 0]), _held_mean(a[:, 1]))
            roll, pitch = held if held_given is None else held_given
        if not filt.initialised:
            counts["before_init"] += 1
            continue
        counts["processed"] += 1
        if t > filt.t_s:
            assert filt.predict(ImuSample(t_s=t, acc_x_mps2=acc[0], acc_y_mps2=acc[1], acc_z_mps2=acc[2],
                                          gyro_x_radps=gyro[0], gyro_y_radps=gyro[1], gyro_z_radps=gyro[2],
                                          roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw))
        while j < j_end:
            fx = fix[j]
            j += 1
            if int(fx[FX_USE]) & USE_UPDATE:
                vel = tuple(None if math.isnan(v) else v for v in fx[FX_VEL:FX_VEL + 3])
                sp = None if math.isnan(fx[FX_SIG]) else tuple(fx[FX_SIG:FX_SIG + 3])
                sv = None if math.isnan(fx[FX_SIGV]) else tuple(fx[FX_SIGV:FX_SIGV + 3])
                res = filt.update(GnssFix(fx[FX_LAT], fx[FX_LON], fx[FX_ALT], vel, sp, sv))
                assert res.status == "ok", res
                counts["update"] += 1
        row = _row_of(filt.solution())
        # the velocity sigmas from the covariance diagonal; the seed's filter has no attitude state
        p_diag = np.diag(np.asarray(filt.P).reshape(ahrs9.N_STATE, ahrs9.N_STATE))
        row[ROW_SIG_VEL:ROW_SIG_VEL + 3] = np.sqrt(p_diag[ahrs9.VEL0:ahrs9.VEL0 + 3])
        rows.append(row)
    return filt, np.array(rows), counts, held


@pytest.mark.parametrize("model,nwu", [("corrected", False), ("corrected", True), ("faithful", False)])
def test_ahrs9_loop_matches_the_host_filter_sample_by_sample(model, nwu):
    imu = imu_rows(nwu=nwu)
    fix = fix_rows()
    config = ahrs9_settings(model)
    runner, rows = run_ahrs9_runner(config, imu, fix, nwu=nwu)
    host, ref, counts, held = run_ahrs9_host(config, imu, fix, nwu=nwu)
    # the runtime: the same samples dropped and processed, the same fixes used
    stats = runner.imu_stats()
    assert stats == {"samples": N, "rejected_nonfinite": counts["nonfinite"],
                     "rejected_time_backwards": counts["backwards"], "rejected_duplicate_time": counts["duplicate"],
                     "stale_skipped": counts["stale"], "dropped_convergence": counts["convergence"],
                     "dropped_before_init": counts["before_init"], "processed": counts["processed"]}, (stats, counts)
    assert (counts["nonfinite"], counts["backwards"], counts["duplicate"], counts["stale"]) == (1, 1, 1, 1)
    assert counts["convergence"] == CONV_S * RATE_HZ and counts["before_init"] > 0
    fstats = runner.stats()
    # fixes 0 and 1 are measured before the end of the convergence wait, 2 starts the filter, 3 may
    # only start one: every later fix updates
    assert (fstats["used_init"], fstats["used_update"], fstats["before_init"]) == (
        counts["init"], counts["update"], counts["fix_before_init"]) == (1, len(fix) - 4, 2)
    assert runner.levelled_angles() is not None
    _close(runner.levelled_angles(), held, rel=1e-12, what="held roll and pitch")
    # the filter: state, covariance, scalars (time, origin, declination, attitude, re-anchorings)
    _close(runner.filter.x, host.x, floor=1e-6 if model == "faithful" else 1e-3, what="x")
    _cov_close(runner.filter.P, host.P, 9)
    _close(runner.filter.fs, host.fs, floor=1e-9, what="fs")
    if model == "corrected":
        assert runner.filter.n_reanchors == host.n_reanchors >= 3
    # the rows: one per processed sample, the update flags of the applied fixes
    assert len(rows) == counts["processed"] and np.count_nonzero(rows[:, ROW_UPDATE]) == counts["update"]
    _compare_rows(rows, ref, ("lat/lon", "alt", "vel", "att", "sig", "acc"), model)
    # given the loop's own levelled angles (its running sums round differently from numpy's in the
    # last bit), the host filter is the loop's to the last bit: the same steps on the same inputs
    host2, ref2, _, _ = run_ahrs9_host(config, imu, fix, nwu=nwu, held=runner.levelled_angles())
    assert np.array_equal(runner.filter.x, host2.x) and np.array_equal(runner.filter.P, host2.P)
    assert np.array_equal(rows, ref2, equal_nan=True)
    # the filter did its job: within a few metres of the truth at the end
    i = int(np.searchsorted(TRAJ.t_s, rows[-1, ROW_T] - T0_S - 1e-6))
    dn = (deg_to_rad(rows[-1, ROW_LAT]) - TRAJ.lat_rad[i]) * 6.37e6
    de = (deg_to_rad(rows[-1, ROW_LON]) - TRAJ.lon_rad[i]) * 6.37e6 * math.cos(TRAJ.lat_rad[i])
    assert math.hypot(dn, de) < 10.0


# ---------------------------------------------------------------------------
# (b) ins15: the loop against the host filter
# ---------------------------------------------------------------------------
def ins15_settings(scale_factors=False, covariance_interval_s=0.0, **changes):
    st = Ins15Settings(scale_factors=scale_factors, covariance_interval_s=covariance_interval_s, **changes)
    return ins15_config(st, lever_arm_b_m=LEVER)


def run_ins15_runner(config, imu, fix, chunks=None, smoother_capacity=8192):
    r = Ins15Runner("t-ins15", "t", config, "ned", RATE_HZ, 0.0, smoother_capacity=smoother_capacity)
    r.add_fixes(fix)
    return r, _run_in_chunks(r, imu, chunks)


def _carry(lat_deg, lon_deg, alt, vn, ve, vd, dt_s):
    """The fix carried over its lag with a NED velocity (Groves eq. 2.111, first order)."""
    if dt_s == 0.0:
        return lat_deg, lon_deg, alt
    lat = deg_to_rad(lat_deg)
    r_n, r_e = radii_of_curvature(lat)
    return (lat_deg + rad_to_deg(vn * dt_s / (r_n + alt)),
            lon_deg + rad_to_deg(ve * dt_s / ((r_e + alt) * math.cos(lat))), alt - vd * dt_s)


def run_ins15_host(config, imu, fix):
    """:class:`Ins15Filter` driven sample by sample with the runtime of ``engine_ins15`` where it
    coincides (module docstring (b)); returns the filter, its rows (``NaN`` sigmas between event
    samples when the covariance is gathered) and the outcome counts."""
    c = config
    filt = Ins15Filter(c, "host")
    window = c.static_window
    t_kept = None
    kept_acc = []
    j = 0
    t_next_grid = None
    counts = {"pos": 0, "vel": 0, "rejected": 0, "nhc": 0, "odometer": 0, "kept": 0, "nonfinite": 0, "stale": 0,
              "backwards": 0}
    rows = []
    gathered = c.covariance_interval_s > 0.0
    adaptive = any(c.nhc_rate_sigma_m) or c.nhc_accel_sigma_s > 0.0
    interval = []  # the adaptive NHC: the kept samples (gyro, specific force) of the constraint interval
    for row in imu:
        t = row[IM_T]
        gyro = row[IM_GYRO:IM_GYRO + 3]
        acc = row[IM_ACC:IM_ACC + 3]
        if not (np.isfinite(t) and np.all(np.isfinite(gyro)) and np.all(np.isfinite(acc))):
            counts["nonfinite"] += 1
            continue
        if row[IM_STALE] == 1.0:
            counts["stale"] += 1
            continue
        if t_kept is not None and t <= t_kept:
            counts["backwards"] += 1
            continue
        first = t_kept is None
        t_kept = t
        kept_acc.append(acc.copy())
        counts["kept"] += 1
        interval.append((gyro.copy(), acc.copy()))
        if first:
            while j < len(fix) and fix[j, FX_T] < t:
                j += 1
        j_end = j
        while j_end < len(fix) and fix[j_end, FX_T] <= t:
            j_end += 1
        grid = False
        if not filt.initialised:
            while j < j_end and not int(fix[j, FX_USE]) & USE_INIT:
                j += 1
            if j == j_end:
                continue
            fx = fix[j]
            last = kept_acc[-window:]
            s = [0.0, 0.0, 0.0]
            for a in last:  # the window mean, oldest first
                s = [s[0] + a[0], s[1] + a[1], s[2] + a[2]]
            roll, pitch = ik.level_from_accel(s[0] / len(last), s[1] / len(last), s[2] / len(last))
            vn, ve, vd = fx[FX_VEL:FX_VEL + 3]
            if not (np.isfinite(vn) and np.isfinite(ve)):
                vn = ve = 0.0
            vd = vd if np.isfinite(vd) else 0.0
            sig = [fx[FX_SIG + i] if np.isfinite(fx[FX_SIG + i]) else
                   (c.sigma_horizontal_default_m if i < 2 else c.sigma_down_default_m) for i in range(3)]
            s_pos = max([c.init_sigma_pos_min_m] + [max(v, c.fix_sigma_floor_m) for v in sig])
            filt.initialise(t, fx[FX_LAT], fx[FX_LON], fx[FX_ALT], (vn, ve, vd), roll, pitch, None,
                            sigma_pos_m=s_pos)
            t_next_grid = t + c.constraint_interval_s
            interval = []
        else:
            sample = ImuSample(t_s=t, gyro_x_radps=gyro[0], gyro_y_radps=gyro[1], gyro_z_radps=gyro[2],
                               acc_x_mps2=acc[0], acc_y_mps2=acc[1], acc_z_mps2=acc[2])
            assert filt.predict(sample)
            grid = t >= t_next_grid
            if not (grid or j_end > j):
                if gathered:
                    # no update: the covariance is not brought up to date here (as in the loop); with the
                    # time-offset state the solution is at the GNSS clock (p - v tau, v - a tau)
                    nom = filt.state()
                    shift = ik.gnss_clock_offsets(nom, filt.n)
                    lat, lon, h = geodetic_from_curvilinear_offset(
                        *(nom[ik.NOM_POS:ik.NOM_POS + 3] + shift[0:3]), *nom[ik.NOM_ORIGIN:ik.NOM_ORIGIN + 3])
                    r = np.full(ROW_SIZE, NAN)
                    r[ROW_SEGMENT] = 0.0
                    r[ROW_T], r[ROW_LAT], r[ROW_LON], r[ROW_ALT] = t, rad_to_deg(lat), rad_to_deg(lon), h
                    r[ROW_VEL:ROW_VEL + 3] = filt.velocity_ned_mps() + shift[3:6]
                    r[ROW_ATT:ROW_ATT + 3] = filt.attitude_rad()
                    r[ROW_UPDATE] = 0.0
                    rows.append(r)
                else:
                    rows.append(_row_of(filt.solution()))
                continue
        while j < j_end:
            fx = fix[j]
            j += 1
            if not int(fx[FX_USE]) & USE_UPDATE:
                continue
            vn, ve, vd = (float(v) for v in fx[FX_VEL:FX_VEL + 3])
            vel_ok = math.isfinite(vn) and math.isfinite(ve)
            sn, se, sd = fx[FX_SIG:FX_SIG + 3]
            if not (np.isfinite(sn) and np.isfinite(se)):
                sn = se = c.sigma_horizontal_default_m
            sd = sd if np.isfinite(sd) else c.sigma_down_default_m
            fl = c.fix_sigma_floor_m
            v_carry = (vn, ve, vd if math.isfinite(vd) else filt.velocity_ned_mps()[2]) if vel_ok else \
                tuple(filt.velocity_ned_mps())
            lat, lon, alt = _carry(fx[FX_LAT], fx[FX_LON], fx[FX_ALT], *v_carry, t - fx[FX_T])
            res = filt.update(GnssPosition(lat, lon, alt, (max(sn, fl), max(se, fl), max(sd, fl)), c.lever_arm_b_m))
            counts["rejected" if res.status == "rejected" else "pos"] += 1
            if not (c.use_gnss_velocity and vel_ok):
                continue
            sv = [c.vel_sigma_default_mps if math.isnan(v) else v for v in fx[FX_SIGV:FX_SIGV + 3]]
            sv = [max(v, c.vel_sigma_floor_mps) for v in sv]
            res = filt.update(GnssVelocity((vn, ve, None if math.isnan(vd) else vd), sv, c.lever_arm_b_m,
                                           gyro_radps=gyro))
            counts["rejected" if res.status == "rejected" else "vel"] += 1
        if grid:
            while t_next_grid <= t:
                t_next_grid += c.constraint_interval_s
            # before the heading: "unaligned"
            sigma = _adaptive_nhc_sigmas(c, filt, interval) if adaptive else c.nhc_sigma_mps
            interval = []
            res = filt.update(NonHolonomic(sigma_mps=sigma, lever_arm_b_m=c.nhc_lever_arm_b_m))
            counts["nhc"] += res.status == "ok"
            if c.odometer and math.isfinite(row[IM_SPEED]):
                res = filt.update(Odometer(row[IM_SPEED], c.odometer_sigma_mps, delay_s=c.odometer_delay_s))
                counts["odometer"] += res.status == "ok"
        rows.append(_row_of(filt.solution()))
    return filt, np.array(rows), counts


def _adaptive_nhc_sigmas(c, filt, interval):
    """The adaptive NHC's sigmas (docs/formats.md, ``nhc_rate_sigma_m``) written out with numpy: the interval's
    mean rate and specific force less the nominal biases (over one plus the scale factors), the forward
    acceleration ``f + C_bn g``, quadrature with the white sigmas."""
    nom = filt.nom
    gyro = np.sum([g for g, _a in interval], axis=0) / len(interval)
    acc = np.sum([a for _g, a in interval], axis=0) / len(interval)
    s_g = nom[ik.NOM_SG:ik.NOM_SG + 3] if filt.n >= 21 else np.zeros(3)
    s_a = nom[ik.NOM_SA:ik.NOM_SA + 3] if filt.n >= 21 else np.zeros(3)
    w = (gyro - nom[ik.NOM_BG:ik.NOM_BG + 3]) / (1.0 + s_g)
    f_b = (acc - nom[ik.NOM_BA:ik.NOM_BA + 3]) / (1.0 + s_a)
    c_nb = np.array(dcm_from_quat(tuple(nom[ik.NOM_Q:ik.NOM_Q + 4]))).reshape(3, 3)
    a_b = f_b + c_nb.T @ np.array([0.0, 0.0, 9.80665])
    k_yaw, k_pitch = c.nhc_rate_sigma_m
    return (math.hypot(c.nhc_sigma_mps[0], k_yaw * w[2]),
            math.sqrt(c.nhc_sigma_mps[1] ** 2 + (k_pitch * w[1]) ** 2 + (c.nhc_accel_sigma_s * a_b[0]) ** 2))


def test_ins15_adaptive_nhc_loop_matches_the_host_filter():
    """The adaptive NHC (``nhc_rate_sigma_m``, ``nhc_accel_sigma_s``): the loop's sigmas from its interval sums
    are those the host computes from the same samples (to rounding: the gravity term is written differently
    here), and they change the run."""
    imu = imu_rows(seed=5)
    fix = fix_rows(seed=6, outlier=9)
    for sf in (False, True):
        config = ins15_settings(sf, nhc_rate_sigma_m=[2.0, 1.5], nhc_accel_sigma_s=0.3)
        runner, rows = run_ins15_runner(config, imu, fix)
        host, ref, counts = run_ins15_host(config, imu, fix)
        st = runner.stats()
        assert (st["nhc_updates"], st["gate_rejections"]) == (counts["nhc"], counts["rejected"])
        _close(runner.filter.nom, host.nom, rel=1e-9, floor=1e-6, what="nominal state")
        _cov_close(runner.filter.P, host.P, host.n, rel=1e-9)
        _compare_rows(rows, ref, ("lat/lon", "alt", "vel", "att", "sig"), "ins15 adaptive NHC")
        white, _rows = run_ins15_runner(ins15_settings(sf), imu, fix)
        assert not np.allclose(white.filter.P, runner.filter.P, rtol=1e-3, atol=0.0)


@pytest.mark.parametrize("scale_factors,interval_s,nhc_lever,nhc_gm,mount,tofs", [
    (False, 0.0, None, False, False, False), (True, 0.0, None, False, False, False),
    (False, 0.05, None, False, False, False), (True, 0.0, (-1.1, 0.1, 1.3), False, False, False),
    (False, 0.05, None, True, False, False), (True, 0.0, (-1.1, 0.1, 1.3), True, False, False),
    (False, 0.05, None, False, True, False), (False, 0.0, (-1.1, 0.1, 1.3), True, True, False),
    (True, 0.05, (-1.1, 0.1, 1.3), True, True, False), (False, 0.05, None, False, False, True),
    (True, 0.0, (-1.1, 0.1, 1.3), True, False, True), (False, 0.0, None, False, True, True),
    (True, 0.05, (-1.1, 0.1, 1.3), True, True, True)])
def test_ins15_loop_matches_the_host_filter_on_a_drive(scale_factors, interval_s, nhc_lever, nhc_gm, mount,
                                                        tofs):
    imu = imu_rows(seed=5)
    fix = fix_rows(seed=6, outlier=9)
    keys = {} if nhc_lever is None else {"nhc_lever_arm_b_m": nhc_lever}
    if nhc_gm:  # the NHC's violation as Gauss-Markov states (17 or 23 states)
        keys.update(nhc_correlation_s=[3.0, 1.0], nhc_gm_sigma_mps=[0.1, 0.05])
    if mount:  # the mount misalignment states (17 alone, 19 with the NHC's, 25 with the scale factors too)
        keys.update(mount_misalignment_sigma_deg=[1.0, 2.0], mount_misalignment_rw_degprth=0.5)
    if tofs:  # the residual IMU time offset as the last state (16; 18 with the mount's; 24; 26 with everything)
        keys.update(time_offset_sigma_s=0.05, time_offset_rw_s_rths=1e-4)
    config = ins15_settings(scale_factors, interval_s, **keys)
    runner, rows = run_ins15_runner(config, imu, fix)
    host, ref, counts = run_ins15_host(config, imu, fix)
    st = runner.stats()
    assert (st["position_updates"], st["velocity_updates"], st["gate_rejections"], st["nhc_updates"]) == (
        counts["pos"], counts["vel"], counts["rejected"], counts["nhc"]), (st, counts)
    duration_s = TRAJ.t_s[-1]
    assert counts["rejected"] == 1 and counts["nhc"] > 9.5 * (duration_s - 1.0)  # the outlier; NHC at 10 Hz
    assert st["resets"] == 0 and st["zupt_updates"] == st["zaru_updates"] == st["static_alignments"] == 0
    assert st["heading_init_t_s"] is not None and st["reanchors"] == host.n_reanchors == 0
    assert runner.imu_stats()["kept"] == counts["kept"] == N - 4
    n = host.n
    assert n == ik.state_count(scale_factors, nhc_gm, mount, tofs)
    assert n == 15 + 6 * scale_factors + 2 * nhc_gm + 2 * mount + tofs
    if mount:  # the states moved (the NHC sees them) and the stats report them
        assert st["mount_misalignment"] == host.mount_misalignment()
        assert 0.0 < st["mount_misalignment"]["yaw_sigma_deg"] < 2.0
    if tofs:  # the time-offset state is the last one, and the stats report it as the host filter has it
        assert ik.time_offset_offset(n, ik.layout_blocks(host.nom)) == n - 1
        assert (st["time_offset_residual_s"], st["time_offset_sigma_s"]) == host.time_offset_estimate()
    _close(runner.filter.nom, host.nom, floor=1e-6, what="nominal state")
    _cov_close(runner.filter.P, host.P, n)
    _close(runner.filter.fs, host.fs, floor=1e-9, what="fs")
    # the same steps on the same inputs (the lag shift written here rounds as the loop's): to the last bit
    assert np.array_equal(runner.filter.nom, host.nom) and np.array_equal(runner.filter.P, host.P)
    assert len(rows) == len(ref)
    _compare_rows(rows, ref, ("lat/lon", "alt", "vel", "att", "acc"), "ins15")
    event = ~np.isnan(ref[:, ROW_SIG])
    if interval_s == 0.0:
        assert np.all(event)
    else:  # the constraint grid's samples (every fifth) and the fixes'
        assert len(ref) // 5 <= np.count_nonzero(event) <= len(ref) // 5 + len(fix)
    _compare_rows(rows[event], ref[event], ("sig",), "ins15 event samples")
    # a working filter: the final position within a few metres of the truth
    i = int(np.searchsorted(TRAJ.t_s, rows[-1, ROW_T] - T0_S - 1e-6))
    dn = (deg_to_rad(rows[-1, ROW_LAT]) - TRAJ.lat_rad[i]) * 6.37e6
    de = (deg_to_rad(rows[-1, ROW_LON]) - TRAJ.lon_rad[i]) * 6.37e6 * math.cos(TRAJ.lat_rad[i])
    assert math.hypot(dn, de) < 5.0


def test_ins15_nhc_vertical_sigma_is_its_own_key():
    """``nhc_vertical_sigma_mps`` sets the NHC's vertical row alone (default: ``nhc_sigma_mps``): the
    loop reads it as the host filter's ``NonHolonomic((lateral, vertical))`` does, and it changes the run."""
    assert ins15_settings(nhc_sigma_mps=0.5).nhc_sigma_mps == (0.5, 0.5)
    config = ins15_settings(nhc_sigma_mps=0.5, nhc_vertical_sigma_mps=0.05)
    assert config.nhc_sigma_mps == (0.5, 0.05)
    imu = imu_rows(seed=5)
    fix = fix_rows(seed=6, outlier=9)
    runner, _rows = run_ins15_runner(config, imu, fix)
    host, _ref, _counts = run_ins15_host(config, imu, fix)
    assert np.array_equal(runner.filter.nom, host.nom) and np.array_equal(runner.filter.P, host.P)
    same_both, _rows = run_ins15_runner(ins15_settings(nhc_sigma_mps=0.5), imu, fix)
    assert not np.array_equal(runner.filter.P, same_both.filter.P)


# ---------------------------------------------------------------------------
# (c) JIT vs no JIT
# ---------------------------------------------------------------------------
N_SHORT = 500  # 10 s: 13 fixes, re-anchorings (10 m, 20 m)


def short_inputs():
    """The short cases' inputs: IMU rows (with their defects) and the fix tables (an outlier for ins15)."""
    imu = imu_rows(seed=7)[:N_SHORT]
    imu[120, IM_ACC] = NAN
    imu[150, IM_GYRO] = NAN  # a bad gyro: only ins15 refuses it
    fix_a = fix_rows(seed=8, every=40, first=-30)  # from 0.2 s: one before the convergence end
    fix_i = fix_rows(seed=9, every=40, first=-30, outlier=2)
    return imu, fix_a[fix_a[:, FX_T] < imu[-1, IM_T]], fix_i[fix_i[:, FX_T] < imu[-1, IM_T]]


def run_short(imu, fix_a, fix_i):
    """Both ahrs9 models and ins15 (15 and 21 states) over the short inputs; one flat float64 array
    per case: the rows, the filter state and scalars, the runtime counters."""
    out = {}
    for model in ("corrected", "faithful"):
        cfg = ahrs9_config(FilterSettings(convergence_s=0.5, levelling_s=0.5, reanchor_m=10.0,
                                          declination_deg=DECL_DEG), model, 4.0)
        r, rows = run_ahrs9_runner(cfg, imu, fix_a)
        out["ahrs9_" + model] = (rows, r.filter.x, r.filter.P, r.filter.fs, r.ist, r.st)
    for sf in (False, True):
        cfg = ins15_settings(sf, 0.03, reanchor_m=20.0, static_window=20)
        r, rows = run_ins15_runner(cfg, imu, fix_i)
        out["ins15_%d" % (21 if sf else 15)] = (rows, r.filter.nom, r.filter.P, r.filter.fs, r.ist, r.st)
    cfg = ins15_settings(False, 0.03, reanchor_m=20.0, static_window=20, nhc_rate_sigma_m=[2.0, 1.5],
                         nhc_accel_sigma_s=0.3, nhc_innovation_window_s=0.5)  # the adaptive NHCs
    r, rows = run_ins15_runner(cfg, imu, fix_i)
    out["ins15_adaptive_nhc"] = (rows, r.filter.nom, r.filter.P, r.filter.fs, r.ist, r.st)
    return out


_CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    from hybridnav.core import _jit
    assert not _jit.ENABLED
    sys.path.insert(0, sys.argv[2])
    import test_engines as t
    path = sys.argv[1]
    res = t.run_short(np.load(path + "imu.npy"), np.load(path + "fix_a.npy"), np.load(path + "fix_i.npy"))
    np.savez(path + "out.npz", **{name + "_%d" % i: np.asarray(a, dtype=float) for name, parts in res.items()
                                  for i, a in enumerate(parts)})
""")


def test_jit_and_no_jit_agree(tmp_path):
    if not _jit.ENABLED:
        pytest.skip("numba is not active in this interpreter (HYBRIDNAV_NO_JIT set or numba missing)")
    imu, fix_a, fix_i = short_inputs()
    res_jit = run_short(imu, fix_a, fix_i)
    path = str(tmp_path) + "/"
    np.save(path + "imu.npy", imu)
    np.save(path + "fix_a.npy", fix_a)
    np.save(path + "fix_i.npy", fix_i)
    env = dict(os.environ, HYBRIDNAV_NO_JIT="1")
    here = os.path.dirname(os.path.abspath(__file__))
    subprocess.run([sys.executable, "-c", _CHILD, path, here], check=True, env=env, timeout=600)
    with np.load(path + "out.npz") as z:
        res_py = {k: z[k] for k in z.files}
    for name, parts in res_jit.items():
        rows, state, P, fs, ist, st = (np.asarray(a, dtype=float) for a in parts)
        py = [res_py["%s_%d" % (name, i)] for i in range(6)]
        n = int(round(math.sqrt(P.size)))
        assert np.array_equal(py[4], ist), name  # every counter, every fix index
        _compare_rows(py[0], rows, ("lat/lon", "alt", "vel", "att", "sig", "acc"), name)
        _close(py[1], state, floor=1e-6, what=name + " state")
        _cov_close(py[2], P, n, what=name + " P")
        _close(py[3], fs, floor=1e-9, what=name + " fs")
        _close(py[5], st, floor=1e-9, what=name + " st")
    # the short cases did what they are for
    a = res_jit["ahrs9_corrected"][4]
    assert hasattr(ea.ahrs9_run, "signatures") and ea.ahrs9_run.signatures  # the parent's run was compiled
    assert hasattr(ei.ins15_run, "signatures") and ei.ins15_run.signatures
    a = res_jit["ahrs9_corrected"][4]
    assert a[ea.AI_USED_INIT] == 1 and a[ea.AI_USED_UPDATE] >= 8 and a[ea.AI_NONFINITE] == 2
    assert res_jit["ahrs9_corrected"][3][ea.FS_REANCHORS] >= 5
    for name in ("ins15_15", "ins15_21"):
        i = res_jit[name][4]
        assert i[ei.EI_GATE_REJECTIONS] == 1 and i[ei.EI_NHC] > 50 and i[ei.EI_NONFINITE] == 3, name
        assert i[ei.EI_POS_UPDATES] >= 10 and i[ei.EI_VEL_UPDATES] >= 8, name
        assert res_jit[name][3][f.FS_REANCHORS] >= 4 and res_jit[name][3][f.FS_HEADING] == 1.0


# ---------------------------------------------------------------------------
# (d) chunk invariance
# ---------------------------------------------------------------------------
def _random_chunks(rng, total, largest):
    out = []
    while sum(out) < total:
        out.append(int(min(rng.integers(1, largest + 1), total - sum(out))))
    return out


@pytest.mark.parametrize("model", ["corrected", "faithful"])
def test_ahrs9_loop_in_random_chunks_equals_one_call(model):
    """The declination from the World Magnetic Model (the loop returns for it mid-chunk): the same
    rows, state and counters bit for bit however the rows are cut."""
    imu = imu_rows(seed=10)
    fix = fix_rows(seed=11)
    config = ahrs9_settings(model, declination_deg="wmm")
    r1, rows1 = run_ahrs9_runner(config, imu, fix)
    assert abs(r1.declination_deg() - 3.2) < 0.5  # the WMM2025 value there, asked for by the loop
    rng = np.random.default_rng(12)
    for largest in (1, 7, 500):
        chunks = _random_chunks(rng, N, largest) if largest > 1 else [1] * 300 + [N - 300]
        r2, rows2 = run_ahrs9_runner(config, imu, fix, chunks=chunks)
        assert np.array_equal(rows1, rows2, equal_nan=True), largest
        for a, b in ((r1.filter.x, r2.filter.x), (r1.filter.P, r2.filter.P), (r1.filter.fs, r2.filter.fs),
                     (r1.st, r2.st), (r1.ist, r2.ist)):
            assert np.array_equal(a, b, equal_nan=True), largest
    assert len(rows1) > 0.9 * N


def test_ins15_loop_in_random_chunks_equals_one_call():
    """Smoother on with a small history (the loop returns for room mid-chunk) and the covariance
    gathered over 50 ms: rows, state, counters and the smoothed solution bit for bit."""
    imu = imu_rows(seed=13)
    fix = fix_rows(seed=14, outlier=5)
    config = ins15_settings(False, 0.05, smooth=True)
    r1, rows1 = run_ins15_runner(config, imu, fix, smoother_capacity=8)
    assert r1.filter.history.capacity > 8  # grown on the loop's request
    rng = np.random.default_rng(15)
    runs = [run_ins15_runner(config, imu, fix, chunks=_random_chunks(rng, N, largest), smoother_capacity=8)
            for largest in (3, 400)]
    for r2, rows2 in runs:
        assert np.array_equal(rows1, rows2, equal_nan=True)
        for a, b in ((r1.filter.nom, r2.filter.nom), (r1.filter.P, r2.filter.P), (r1.filter.fs, r2.filter.fs),
                     (r1.st, r2.st), (r1.ist, r2.ist), (r1.ring, r2.ring)):
            assert np.array_equal(a, b, equal_nan=True)
    stats = r1.stats()
    assert stats["smoother_epochs"] > 100 and stats["gate_rejections"] == 1
    sm1 = r1.finish()  # (the end of the stream: brings the covariance up to date, closes the epoch)
    assert len(sm1) == 1
    for r2, _ in runs:
        sm2 = r2.finish()
        assert sm1.keys() == sm2.keys()
        for key in sm1:
            assert np.array_equal(sm1[key], sm2[key], equal_nan=True)
