"""Batch drivers (core/ahrs9_run.py, core/ins15_run.py) against the per-sample host wrappers, and JIT vs no JIT.

The drivers loop over arrays inside compiled code and call the same kernels the wrappers
call per sample (:class:`hybridnav.fusion.filters.Ahrs9Filter`,
:class:`hybridnav.fusion.ins.Ins15Filter`); on a simulated route with GNSS at 1 Hz and
several re-anchorings (a small ``reanchor_m``) both must give the same state (1e-12
relative) and covariance (1e-9 of max|P|), also when the run is split into chunks.  The
raw-IMU run's compiled phase (``ins15_run_aligned``; against the host path in
tests/fusion/test_ins_run.py) is checked here for its update counts and JIT vs no JIT.  The
no-JIT side runs in a subprocess with ``HYBRIDNAV_NO_JIT=1`` (the kernels as plain
Python, as under MicroPython); values are exchanged as raw float64 bytes.
"""

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hybridnav.core import _jit
from hybridnav.core import ahrs9 as ak
from hybridnav.core import ahrs9_run as ar
from hybridnav.core import ins15 as ik
from hybridnav.core import ins15_run as ir
from hybridnav.core.constants import deg_to_rad, rad_to_deg
from hybridnav.core.ekf import chi2_quantile_int, update_work_size
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.fusion.filters import Ahrs9Filter
from hybridnav.fusion.ins import GnssPosition, GnssVelocity, ImuNoise, Ins15Filter
from hybridnav.sim.trajectory import build_trajectory

RATE_HZ = 50.0
START = {"lat_deg": 45.2, "lon_deg": 7.6, "alt_hae_m": 250.0, "heading_deg": 30.0, "speed_mps": 15.0}
REANCHOR_M = 250.0  # small, so the ~1.6 km route re-anchors several times
SIG_POS = (1.0, 1.0, 2.0)
SIG_VEL = (0.1, 0.1, 0.1)


def _route():
    segs = [{"kind": "straight", "duration_s": 20.0},
            {"kind": "turn", "angle_deg": 90.0, "radius_m": 60.0},
            {"kind": "accelerate", "speed_mps": 25.0, "accel_mps2": 2.0},
            {"kind": "turn", "angle_deg": -120.0, "radius_m": 80.0},
            {"kind": "climb", "height_m": 10.0, "length_m": 300.0},
            {"kind": "straight", "duration_s": 10.0}]
    return build_trajectory(START, segs, rate_hz=RATE_HZ)


TRAJ = _route()
N = len(TRAJ.t_s)


def _imu(seed=3):
    rng = np.random.default_rng(seed)
    gyro = TRAJ.omega_ib_b + deg_to_rad(0.2) + rng.normal(0.0, 2e-3, (N, 3))
    acc = TRAJ.f_b + 0.05 + rng.normal(0.0, 0.02, (N, 3))
    return gyro, acc, rng


def _fixes(rng, every=int(RATE_HZ)):
    """GNSS at 1 Hz: indices, noisy geodetic positions [deg, deg, m] and NED velocities."""
    idx = np.arange(every, N, every, dtype=np.int64)
    pos = np.zeros((len(idx), 3))
    for a, i in enumerate(idx):
        dn, de, dd = rng.normal(0.0, 1.0, 3) * np.array(SIG_POS)
        lat, lon, h = geodetic_from_curvilinear_offset(dn, de, dd, TRAJ.lat_rad[i], TRAJ.lon_rad[i], TRAJ.alt_hae_m[i])
        pos[a] = rad_to_deg(lat), rad_to_deg(lon), h
    vel = TRAJ.vel_n[idx] + rng.normal(0.0, SIG_VEL[0], (len(idx), 3))
    return idx, pos, vel


def _rad(pos_deg):
    """Fix positions in radians exactly as the wrappers convert them (deg_to_rad per value)."""
    out = pos_deg.copy()
    out[:, 0:2] = deg_to_rad(pos_deg[:, 0:2])
    return out


def _assert_same(state_a, state_b, P_a, P_b):
    state_a = np.asarray(state_a, dtype=float)
    state_b = np.asarray(state_b, dtype=float)
    scale = np.maximum(np.abs(state_b), 1e-300)
    assert np.all(np.abs(state_a - state_b) <= 1e-12 * scale), np.max(np.abs(state_a - state_b) / scale)
    P_a = np.asarray(P_a, dtype=float).ravel()
    P_b = np.asarray(P_b, dtype=float).ravel()
    assert np.max(np.abs(P_a - P_b)) <= 1e-9 * np.max(np.abs(P_b))


# ---------------------------------------------------------------------------
# ahrs9
# ---------------------------------------------------------------------------
def _ahrs9_inputs(model):
    _, acc, rng = _imu()
    euler = np.column_stack([TRAJ.roll_rad, TRAJ.pitch_rad, TRAJ.yaw_rad])
    dt = np.full(N, 1.0 / RATE_HZ)
    idx, pos, vel = _fixes(rng)
    vel[:, 2] = np.nan  # no measured vD: the seed's pseudo-measurement vD = 0
    return acc, euler, dt, idx, pos, vel


def _ahrs9_wrapper(model, acc, euler, dt, idx, pos, vel, declination_rad):
    f = Ahrs9Filter(model, reanchor_m=REANCHOR_M, declination_rad=declination_rad)
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], vel_n_mps=tuple(TRAJ.vel_n[0]))
    fixes = dict(zip(idx.tolist(), range(len(idx))))
    lat = np.zeros(N)
    flags = np.zeros(N, dtype=np.int64)
    for i in range(1, N):
        assert f.predict(TRAJ.t_s[i], dt[i], acc[i], euler[i, 0], euler[i, 1], euler[i, 2])
        if i in fixes:
            a = fixes[i]
            ok = f.update(pos[a, 0], pos[a, 1], pos[a, 2], vel[a, 0], vel[a, 1], None,
                          sigma_pos_m=SIG_POS if model == "corrected" else None, sigma_vel_mps=SIG_VEL)
            flags[i] = 1 if ok else -1
        lat[i] = f.geodetic_rad_m()[0]
    return f, lat, flags


def _ahrs9_batch(model, f0, acc, euler, dt, idx, pos, vel, declination_rad, chunk):
    """The batch driver from the wrapper's initial buffers (variances as the wrapper forms them)."""
    x = f0.state()
    P = f0.covariance().ravel().copy()
    origin = np.array(f0.origin_rad_m, dtype=float)
    fpos = _rad(pos)
    var = np.zeros((len(idx), 6))
    if model == "corrected":
        var[:, 0:3] = np.array(SIG_POS) ** 2
    else:
        var[:, 0:3] = (f0.pcov_rad2, f0.pcov_rad2, f0.hcov_m2)
    var[:, 3:5] = SIG_VEL[0] ** 2
    var[:, 5] = SIG_VEL[2] ** 2
    fvel = vel.copy()
    fvel[:, 2] = 0.0  # the pseudo-measurement
    out = [np.zeros((N, 3)) for _ in range(5)] + [np.zeros(N, dtype=np.int64)]
    st, k_next, j_next, n_re = ar.ahrs9_run_chunks(
        ar.MODEL_CORRECTED if model == "corrected" else ar.MODEL_FAITHFUL, x, P, origin, acc, euler, dt,
        1, N, chunk, idx, fpos, fvel, var, 0, declination_rad, f0.q_vel_psd_m2ps3, f0.q_bias_psd_m2ps5,
        f0.r_ew_m, f0.r_ns_m, 9.81, f0._q_diag, REANCHOR_M if model == "corrected" else 0.0,
        np.zeros(6), np.zeros(6), np.zeros(6, dtype=np.int64), np.zeros(ak.WORK_SIZE), *out)
    assert (st, k_next, j_next) == (0, N, len(idx))
    return x, P, origin, n_re, out


@pytest.mark.parametrize("model,chunk", [("corrected", 4096), ("corrected", 97), ("faithful", 1000)])
def test_ahrs9_batch_matches_the_per_sample_wrapper(model, chunk):
    acc, euler, dt, idx, pos, vel = _ahrs9_inputs(model)
    decl = deg_to_rad(2.5)
    f0 = Ahrs9Filter(model, reanchor_m=REANCHOR_M, declination_rad=decl)
    f0.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], vel_n_mps=tuple(TRAJ.vel_n[0]))
    x, P, origin, n_re, out = _ahrs9_batch(model, f0, acc, euler, dt, idx, pos, vel, decl, chunk)
    f, lat, flags = _ahrs9_wrapper(model, acc, euler, dt, idx, pos, vel, decl)
    _assert_same(x, f.state(), P, f.covariance())
    if model == "corrected":
        assert n_re == f.n_reanchors >= 3
        _assert_same(origin, f.origin_rad_m, P, f.covariance())
    # outputs at every sample: latitude, the fix flags, the last attitude and sigmas
    geo, att, sig, flag = out[1], out[3], out[4], out[5]
    assert np.max(np.abs(geo[1:, 0] - lat[1:])) <= 1e-12 * abs(lat[-1])
    assert np.array_equal(flag[1:], flags[1:])
    assert np.count_nonzero(flag == 1) == len(idx)
    sol = f.solution(TRAJ.t_s[-1])
    assert np.allclose(att[-1], (sol.roll_rad, sol.pitch_rad, sol.yaw_rad), rtol=1e-12, atol=0.0)
    # sigmas in the model's state units (faithful: radians of latitude)
    assert sig[-1, 0] == pytest.approx(math.sqrt(f.covariance()[0, 0]), rel=1e-12)
    assert sig[-1, 2] == pytest.approx(math.sqrt(f.covariance()[2, 2]), rel=1e-12)


def test_ahrs9_batch_stops_at_a_rejected_prediction_and_leaves_the_state():
    acc, euler, dt, idx, pos, vel = _ahrs9_inputs("corrected")
    acc = acc.copy()
    acc[200, 1] = np.nan
    f0 = Ahrs9Filter("corrected", reanchor_m=REANCHOR_M)
    f0.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], vel_n_mps=tuple(TRAJ.vel_n[0]))
    x = f0.state()
    P = f0.covariance().ravel().copy()
    origin = np.array(f0.origin_rad_m)
    out = [np.zeros((N, 3)) for _ in range(5)] + [np.zeros(N, dtype=np.int64)]
    var = np.ones((len(idx), 6))
    st, k_next, j_next, _ = ar.ahrs9_run_chunks(
        ar.MODEL_CORRECTED, x, P, origin, acc, euler, dt, 1, N, 4096, idx, _rad(pos), np.nan_to_num(vel), var, 0,
        0.0, f0.q_vel_psd_m2ps3, f0.q_bias_psd_m2ps5, 1.0, 1.0, 9.81, f0._q_diag, REANCHOR_M,
        np.zeros(6), np.zeros(6), np.zeros(6, dtype=np.int64), np.zeros(ak.WORK_SIZE), *out)
    assert (st, k_next) == (ak.STATUS_NONFINITE_INPUT, 200)
    assert j_next == int(np.searchsorted(idx, 200))
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(P))
    assert np.array_equal(out[2][199], x[ak.VEL0:ak.VEL0 + 3])  # the state after sample 199 is kept


# ---------------------------------------------------------------------------
# ins15
# ---------------------------------------------------------------------------
NOISE = ImuNoise(gyro_arw_radps_rthz=2e-3 / math.sqrt(RATE_HZ), accel_vrw_mps2_rthz=0.02 / math.sqrt(RATE_HZ),
                 gyro_bias_instability_radps=1e-4, gyro_bias_tau_s=500.0,
                 accel_bias_instability_mps2=1e-3, accel_bias_tau_s=500.0,
                 gyro_bias_sigma0_radps=deg_to_rad(0.5), accel_bias_sigma0_mps2=0.1)
LEVER = (0.5, -0.2, -1.0)


def _ins15_filter(scale_factors):
    f = Ins15Filter(NOISE, reanchor_m=REANCHOR_M, scale_factors=scale_factors)
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], vel_n_mps=tuple(TRAJ.vel_n[0]),
                 roll_rad=TRAJ.roll_rad[0], pitch_rad=TRAJ.pitch_rad[0], yaw_rad=TRAJ.yaw_rad[0] + 0.02,
                 sigma_pos_m=3.0, sigma_vel_mps=0.3, sigma_yaw_rad=0.05)
    return f


def _ins15_inputs():
    gyro, acc, rng = _imu(5)
    dt = np.full(N, 1.0 / RATE_HZ)
    idx, pos, vel = _fixes(rng)
    return gyro, acc, dt, idx, pos, vel


def _ins15_batch(f0, gyro, acc, dt, idx, pos, vel, k0, k1, chunk):
    n = f0.n
    nom = f0.nominal()
    P = f0.P.ravel().copy()
    out = [np.zeros((N, 3)) for _ in range(5)] + [np.zeros(N, dtype=np.int64)]
    m = len(idx)
    gate = chi2_quantile_int(0.999, 3)
    res = ir.ins15_run_chunks(
        nom, P, n, gyro, acc, dt, k0, k1, chunk, idx, _rad(pos), np.tile(SIG_POS, (m, 1)), vel,
        np.tile(SIG_VEL, (m, 1)), 0, np.array(LEVER), f0._prm, gate, gate, REANCHOR_M,
        np.eye(n).ravel(), np.zeros(ik.work_size(n)), np.zeros(n), np.zeros(6), np.zeros(6 * n), np.zeros(36),
        np.zeros(update_work_size(n, 6)), *out)
    return nom, P, res, out


@pytest.mark.parametrize("scale_factors,chunk", [(False, 4096), (False, 33), (True, 1000)])
def test_ins15_batch_matches_the_per_sample_wrapper(scale_factors, chunk):
    gyro, acc, dt, idx, pos, vel = _ins15_inputs()
    nom, P, (st, k_next, j_next, n_re), out = _ins15_batch(
        _ins15_filter(scale_factors), gyro, acc, dt, idx, pos, vel, 1, N, chunk)
    assert (st, k_next, j_next) == (0, N, len(idx))
    f = _ins15_filter(scale_factors)
    fixes = dict(zip(idx.tolist(), range(len(idx))))
    lat = np.zeros(N)
    n_ok = 0
    for i in range(1, N):
        f.propagate(TRAJ.t_s[i], dt[i], gyro[i], acc[i])
        if i in fixes:
            a = fixes[i]
            r1 = f.update(GnssPosition(pos[a, 0], pos[a, 1], pos[a, 2], SIG_POS, LEVER))
            r2 = f.update(GnssVelocity(vel[a], SIG_VEL, LEVER))
            n_ok += r1.status == "ok" and r2.status == "ok"
        lat[i] = f.geodetic_rad_m()[0]
    assert n_ok == len(idx)  # no gate rejection on this route: both paths apply every fix
    assert n_re == f.n_reanchors >= 3
    _assert_same(nom, f.nominal(), P, f.P)
    assert np.max(np.abs(out[1][1:, 0] - lat[1:])) <= 1e-12 * abs(lat[-1])
    assert np.count_nonzero(out[5] == 1) == len(idx)
    sol = f.solution()
    assert np.allclose(out[3][-1], (sol.roll_rad, sol.pitch_rad, sol.yaw_rad), rtol=1e-12, atol=1e-15)
    assert out[4][-1, 2] == pytest.approx(sol.sigma_down_m, rel=1e-12)


def test_ins15_gate_rejection_is_flagged_and_the_fix_not_applied():
    gyro, acc, dt, idx, pos, vel = _ins15_inputs()
    pos = pos.copy()
    bad = 5
    pos[bad, 0] += rad_to_deg(300.0 / 6.37e6)  # a 300 m outlier
    f0 = _ins15_filter(False)
    nom, P, (st, k_next, j_next, _), out = _ins15_batch(f0, gyro, acc, dt, idx, pos, vel, 1, int(idx[bad]) + 1, 4096)
    assert st == 0 and j_next == bad + 1
    assert out[5][idx[bad]] == -8  # ekf.STATUS_GATE_REJECTED on the position (the velocity was applied)
    # against the wrapper: the gated position update leaves the state as the wrapper's (no re-acquisition yet)
    f = _ins15_filter(False)
    for i in range(1, int(idx[bad]) + 1):
        f.propagate(TRAJ.t_s[i], dt[i], gyro[i], acc[i])
        if i in idx:
            a = int(np.searchsorted(idx, i))
            f.update(GnssPosition(pos[a, 0], pos[a, 1], pos[a, 2], SIG_POS, LEVER))
            f.update(GnssVelocity(vel[a], SIG_VEL, LEVER))
    assert f.rejected.get("rejected") == 1
    _assert_same(nom, f.nominal(), P, f.P)


# ---------------------------------------------------------------------------
# JIT vs no JIT (subprocess, raw float64 bytes)
# ---------------------------------------------------------------------------
_CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    from hybridnav.core import _jit
    assert not _jit.ENABLED
    sys.path.insert(0, sys.argv[3])
    import test_batch_runs as t
    which, path = sys.argv[1], sys.argv[2]
    n_short = int(sys.argv[4])
    raw = np.fromfile(path + ".in", dtype=np.float64)
    res = t.run_short(which, n_short, raw)
    res.astype(np.float64).tofile(path + ".out")
""")


def run_short(which, n_short, raw=None):
    """The batch driver over the first ``n_short`` samples; inputs as one flat float64 array.

    With ``raw`` None the inputs are made here and returned with the result (parent side);
    the child reads them back from the bytes so both sides use the very same values.
    """
    if which == "ins15_aligned":
        return run_short_aligned(n_short, raw)
    if which == "ahrs9":
        acc, euler, dt, idx, pos, vel = _ahrs9_inputs("corrected")
        parts = [acc[:n_short], euler[:n_short], pos, vel]
    else:
        gyro, acc, dt, idx, pos, vel = _ins15_inputs()
        parts = [gyro[:n_short], acc[:n_short], pos, vel]
    if raw is not None:
        sizes = [p.size for p in parts]
        off = 0
        for a, s in enumerate(sizes):
            parts[a] = raw[off:off + s].reshape(parts[a].shape)
            off += s
    flat_in = np.concatenate([p.ravel() for p in parts])
    keep = idx < n_short
    if which == "ahrs9":
        acc, euler, pos, vel = parts
        f0 = Ahrs9Filter("corrected", reanchor_m=REANCHOR_M)
        f0.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], vel_n_mps=tuple(TRAJ.vel_n[0]))
        var = np.zeros((len(idx), 6))
        var[:, 0:3] = np.array(SIG_POS) ** 2
        var[:, 3:6] = 0.01
        fvel = np.nan_to_num(vel)
        x = f0.state()
        P = f0.covariance().ravel().copy()
        origin = np.array(f0.origin_rad_m)
        out = [np.zeros((n_short, 3)) for _ in range(5)] + [np.zeros(n_short, dtype=np.int64)]
        st = ar.ahrs9_run_chunks(
            ar.MODEL_CORRECTED, x, P, origin, acc, euler, dt[:n_short], 1, n_short, 64, idx[keep], _rad(pos[keep]),
            fvel[keep], var[keep], 0, 0.01, f0.q_vel_psd_m2ps3, f0.q_bias_psd_m2ps5, 1.0, 1.0, 9.81, f0._q_diag,
            40.0, np.zeros(6), np.zeros(6), np.zeros(6, dtype=np.int64), np.zeros(ak.WORK_SIZE), *out)
        state = np.concatenate([x, origin, [st[3]]])
    else:
        gyro, acc, pos, vel = parts
        f0 = _ins15_filter(False)
        n = f0.n
        nom = f0.nominal()
        P = f0.P.ravel().copy()
        m = int(keep.sum())
        out = [np.zeros((n_short, 3)) for _ in range(5)] + [np.zeros(n_short, dtype=np.int64)]
        gate = chi2_quantile_int(0.999, 3)
        st = ir.ins15_run_chunks(
            nom, P, n, gyro, acc, dt[:n_short], 1, n_short, 64, idx[keep], _rad(pos[keep]), np.tile(SIG_POS, (m, 1)),
            vel[keep], np.tile(SIG_VEL, (m, 1)), 0, np.array(LEVER), f0._prm, gate, gate, 40.0,
            np.eye(n).ravel(), np.zeros(ik.work_size(n)), np.zeros(n), np.zeros(6), np.zeros(6 * n),
            np.zeros(36), np.zeros(update_work_size(n, 6)), *out)
        state = np.concatenate([nom, [st[3]]])
    result = np.concatenate([state, P, out[1].ravel(), out[5].astype(float)])
    return result if raw is not None else (flat_in, result, len(state), len(P))


def run_short_aligned(n_short, raw=None):
    """:func:`ins15_run_aligned` (the raw-IMU run's compiled phase) over the first ``n_short`` samples.

    Fixes at 1 Hz with measurement times off the sample grid (the lag shift) and a 300 m outlier
    (gate-rejected, counted: no re-acquisition), the constraint grid every 5 samples with a
    "static" stretch (ZUPT + ZARU on a window of 20 samples) and NHC elsewhere, re-anchoring at
    40 m.  Layout as :func:`run_short`: state (nominal, counters, re-anchor count), P, the
    rows' lat, lon, h, the update flags.
    """
    gyro, acc, dt, idx, pos, vel = _ins15_inputs()
    parts = [gyro[:n_short], acc[:n_short], pos, vel]
    if raw is not None:
        off = 0
        for a, p in enumerate(parts):
            parts[a] = raw[off:off + p.size].reshape(p.shape)
            off += p.size
    flat_in = np.concatenate([p.ravel() for p in parts])
    gyro, acc, pos, vel = parts
    f0 = _ins15_filter(False)
    n = f0.n
    nom = f0.nominal()
    P = f0.P.ravel().copy()
    keep = idx < n_short
    t = TRAJ.t_s[:n_short].copy()
    fix_t = t[idx[keep]] - 0.007  # measured 7 ms before their sample: carried over the lag
    geo = pos[keep].copy()
    geo[1, 0] += rad_to_deg(300.0 / 6.37e6)
    m = int(keep.sum())
    static = np.zeros(n_short, dtype=bool)
    static[60:100] = True
    icfg = np.zeros(ir.IC_SIZE, dtype=np.int64)
    icfg[ir.IC_STEP] = 5
    icfg[ir.IC_GRID_OFF] = 0
    icfg[ir.IC_WINDOW] = 20
    icfg[ir.IC_USE_VEL] = icfg[ir.IC_NHC] = icfg[ir.IC_ZUPT] = icfg[ir.IC_ZARU] = 1
    fcfg = np.zeros(ir.FC_SIZE)
    fcfg[ir.FC_REANCHOR_M] = 40.0
    fcfg[ir.FC_STATIC_MAX_MPS] = 100.0  # the route's 15 m/s counts as static where flagged
    fcfg[ir.FC_NHC_LATERAL_MPS] = fcfg[ir.FC_NHC_VERTICAL_MPS] = 0.3
    fcfg[ir.FC_ZUPT_MPS] = 5.0
    fcfg[ir.FC_ZARU_RADPS] = 0.01
    gate = np.zeros(7)
    for mm in range(1, 7):
        gate[mm] = chi2_quantile_int(0.999, mm)
    rows = np.full((n_short, 12), np.nan)
    update = np.zeros(n_short, dtype=bool)
    counts = np.zeros(ir.CNT_SIZE, dtype=np.int64)
    t_last = np.full(ir.TL_SIZE, np.nan)
    ev, st, e, j, part = ir.ins15_run_aligned(
        nom, P, n, t, gyro, acc, dt[:n_short], static, 1, n_short, 0, 0,
        fix_t, geo, vel[keep], np.tile(SIG_POS, (m, 1)), np.tile(SIG_VEL, (m, 1)),
        np.array(LEVER), np.eye(3).ravel(), f0._prm, gate, icfg, fcfg,
        np.eye(n).ravel(), np.zeros(ik.work_size(n)), np.zeros(n), np.zeros(6), np.zeros(6 * n), np.zeros(36),
        np.zeros(update_work_size(n, 6)), rows, update, counts, t_last, np.zeros(2, dtype=np.int64))
    assert (ev, e, j) == (ir.EVENT_DONE, n_short, m)
    state = np.concatenate([nom, counts[:ir.CNT_REANCHOR].astype(float), [counts[ir.CNT_REANCHOR]]])
    result = np.concatenate([state, P, rows[1:, 0:3].ravel(), [0.0, 0.0, 0.0], update.astype(float)])
    return result if raw is not None else (flat_in, result, len(state), len(P))


def test_aligned_run_exercises_every_update_kind():
    _, res, n_state, _ = run_short_aligned(160)
    c = res[n_state - 1 - ir.CNT_REANCHOR:n_state - 1]
    assert c[ir.CNT_POS] == 3 - 1 and c[ir.CNT_VEL] == 3 and c[ir.CNT_GATE] == 1  # fixes at 0, 1, 2 s
    assert c[ir.CNT_ZUPT] == 8 and c[ir.CNT_ZARU] == 8  # grid samples 60, 65, ..., 95
    assert c[ir.CNT_NHC] == 159 // 5 - 8


@pytest.mark.parametrize("which", ["ahrs9", "ins15", "ins15_aligned"])
def test_jit_and_no_jit_agree(which, tmp_path):
    if not _jit.ENABLED:
        pytest.skip("numba is not active in this interpreter (HYBRIDNAV_NO_JIT set or numba missing)")
    n_short = 160  # 3.2 s: 3 fixes, several re-anchorings at 40 m (the interpreter is ~1000x slower)
    flat_in, res_jit, n_state, n_p = run_short(which, n_short)
    path = str(tmp_path / which)
    flat_in.tofile(path + ".in")
    env = dict(os.environ, HYBRIDNAV_NO_JIT="1")
    here = os.path.dirname(os.path.abspath(__file__))
    subprocess.run([sys.executable, "-c", _CHILD, which, path, here, str(n_short)], check=True, env=env,
                   timeout=300)
    res_py = np.fromfile(path + ".out", dtype=np.float64)
    assert res_py.shape == res_jit.shape
    assert res_jit[n_state - 1] >= 1  # at least one re-anchoring on both sides (count compared below)
    _assert_same(res_py[:n_state], res_jit[:n_state], res_py[n_state:n_state + n_p], res_jit[n_state:n_state + n_p])
    geo_py = res_py[n_state + n_p:-n_short]
    geo_jit = res_jit[n_state + n_p:-n_short]
    assert np.all(np.abs(geo_py - geo_jit) <= 1e-12 * np.maximum(np.abs(geo_jit), 1e-300))
    assert np.array_equal(res_py[-n_short:], res_jit[-n_short:])


def test_a_late_fix_applies_after_the_first_prediction_of_the_call():
    """A fix indexed before ``k0`` is not skipped (nor does it block the later ones): it applies at ``k0``."""
    acc, euler, dt, idx, pos, vel = _ahrs9_inputs("corrected")
    f0 = Ahrs9Filter("corrected", reanchor_m=REANCHOR_M)
    f0.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], vel_n_mps=tuple(TRAJ.vel_n[0]))
    fk = np.array([0, 3, 3, 7], dtype=np.int64)  # one late fix, two at one sample
    fpos = np.tile(_rad(pos[:1]), (4, 1))
    fvel = np.zeros((4, 3))
    var = np.ones((4, 6))
    out = [np.zeros((10, 3)) for _ in range(5)] + [np.zeros(10, dtype=np.int64)]
    st, k_next, j_next, _ = ar.ahrs9_run_chunks(
        ar.MODEL_CORRECTED, f0.state(), f0.covariance().ravel().copy(), np.array(f0.origin_rad_m), acc, euler, dt,
        1, 10, 4096, fk, fpos, fvel, var, 0, 0.0, f0.q_vel_psd_m2ps3, f0.q_bias_psd_m2ps5, 1.0, 1.0, 9.81,
        f0._q_diag, REANCHOR_M, np.zeros(6), np.zeros(6), np.zeros(6, dtype=np.int64), np.zeros(ak.WORK_SIZE), *out)
    assert (st, k_next, j_next) == (0, 10, 4)
    assert out[5][1:].tolist() == [1, 0, 1, 0, 0, 0, 1, 0, 0]
