"""fusion/ins.py: the 15/21-state INS on simulated drives with exact truth.

Truth comes from :mod:`hybridnav.sim.trajectory` (analytic route, inverse mechanisation); the
IMU errors (constant biases, scale factors, white noise at the target consumer-MEMS densities)
and the GNSS noise are drawn here from fixed seeds, so every "true" error is known exactly.
Statistical assertions use fixed seeds and chi-square bounds.  The filters are configured the
way the pipeline configures them (the schema's ``[imu.filter.ins15]`` defaults through
:func:`hybridnav.scenario.ins15_config`), with the noise figures of the simulated IMU.
"""

import dataclasses
import math

import numpy as np
import pydantic
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core import measurements as meas
from hybridnav.core.constants import STANDARD_GRAVITY_MPS2, deg_to_rad, rad_to_deg
from hybridnav.core.ekf import chi2_quantile_int
from hybridnav.core.earth import earth_rate_n
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.core.rotation import dcm_from_euler, dcm_from_quat, quat_from_euler, wrap_pi
from hybridnav.fusion.ins import ImuNoise, Ins15Filter, InsConfigError, InsStateError, vehicle_noise
from hybridnav.fusion.measurements import (
    AttitudeMeasurement,
    GnssFix,
    GnssPosition,
    GnssVelocity,
    MeasurementError,
    NonHolonomic,
    Odometer,
    ZeroAngularRate,
    ZeroVelocity,
)
from hybridnav.scenario import Ins15Settings, ins15_config
from hybridnav.sensors.records import ImuSample
from hybridnav.sim.imu_errors import ImuErrorModel
from hybridnav.sim.trajectory import build_trajectory

RATE_HZ = 100.0
START = {"lat_deg": 45.2, "lon_deg": 7.6, "alt_hae_m": 250.0, "heading_deg": 30.0}
WAIT_S = 20.0


def _route():
    segs = [{"kind": "wait", "duration_s": WAIT_S}, {"kind": "accelerate", "speed_mps": 12.0, "accel_mps2": 1.5}]
    for i in range(6):
        segs += [
            {"kind": "turn", "angle_deg": 90.0 * (1 if i % 2 == 0 else -1) * (1 + i % 3), "radius_m": 25.0 + 5 * i},
            {"kind": "straight", "duration_s": 8.0},
            {"kind": "accelerate", "speed_mps": 6.0 + 3.0 * (i % 3), "accel_mps2": 1.0},
        ]
    segs += [{"kind": "stop", "decel_mps2": 2.0}, {"kind": "wait", "duration_s": 40.0}]
    return build_trajectory(START, segs, rate_hz=RATE_HZ)


TRAJ = _route()
Q_TRUE = np.array([quat_from_euler(r, p, y) for r, p, y in zip(TRAJ.roll_rad, TRAJ.pitch_rad, TRAJ.yaw_rad)])
T_MOVE_END = TRAJ.segment_end_s[-2]  # the final stop ends here; the last 40 s are a standstill

GYRO_ARW = deg_to_rad(0.0038)  # rad/s/sqrt(Hz), the target IMU
ACC_VRW = 70e-6 * STANDARD_GRAVITY_MPS2  # m/s^2/sqrt(Hz)


class Imu:
    """Measured IMU data of TRAJ with known errors: meas = (1 + s) true + b + white noise."""

    def __init__(self, seed, gyro_bias=None, acc_bias=None, gyro_scale=(0, 0, 0), acc_scale=(0, 0, 0),
                 vibration=None):
        rng = np.random.default_rng(seed)
        self.gyro_bias = rng.normal(0.0, deg_to_rad(0.3), 3) if gyro_bias is None else np.array(gyro_bias)
        self.acc_bias = rng.normal(0.0, 0.03, 3) if acc_bias is None else np.array(acc_bias)
        self.gyro_scale = np.array(gyro_scale, dtype=float)
        self.acc_scale = np.array(acc_scale, dtype=float)
        n = len(TRAJ.t_s)
        self.gyro = (TRAJ.omega_ib_b * (1.0 + self.gyro_scale) + self.gyro_bias
                     + rng.normal(0.0, GYRO_ARW * math.sqrt(RATE_HZ), (n, 3)))
        self.acc = (TRAJ.f_b * (1.0 + self.acc_scale) + self.acc_bias
                    + rng.normal(0.0, ACC_VRW * math.sqrt(RATE_HZ), (n, 3)))
        if vibration is not None:
            # engine and road vibration while moving (the simulated drive itself is perfectly smooth)
            moving = TRAJ.speed_mps > 0.05
            self.acc[moving] += rng.normal(0.0, vibration[0], (int(moving.sum()), 3))
            self.gyro[moving] += rng.normal(0.0, vibration[1], (int(moving.sum()), 3))
        self.rng = rng


def _noise(**over):
    d = {
        "gyro_arw_radps_rthz": GYRO_ARW, "accel_vrw_mps2_rthz": ACC_VRW,
        # the simulated biases are constants: a slow Gauss-Markov with a small sigma covers them
        "gyro_bias_instability_radps": deg_to_rad(5.0) / 3600.0, "gyro_bias_tau_s": 1000.0,
        "accel_bias_instability_mps2": 2e-4, "accel_bias_tau_s": 1000.0,
        "gyro_bias_sigma0_radps": deg_to_rad(0.5), "accel_bias_sigma0_mps2": 0.05,
        "gyro_scale_sigma0": 0.02, "accel_scale_sigma0": 0.02,
        "gyro_scale_rw_rths": 0.0, "accel_scale_rw_rths": 0.0,  # constant scale factors
    }
    d.update(over)
    return ImuNoise(**d)


def make_config(noise=None, lever_arm_b_m=(0.0, 0.0, 0.0), **keys):
    """The filter configuration the pipeline builds from ``[imu.filter.ins15]`` (the schema's defaults,
    ``keys`` changed), with the noise figures of the simulated IMU (``_noise()`` unless given)."""
    cfg = ins15_config(Ins15Settings(**keys), lever_arm_b_m=lever_arm_b_m)
    return dataclasses.replace(cfg, noise=_noise() if noise is None else noise)


def make_filter(noise=None, smoother_capacity=4096, smoother_path=None, lever_arm_b_m=(0.0, 0.0, 0.0), **keys):
    return Ins15Filter(make_config(noise, lever_arm_b_m, **keys), "ins15", smoother_capacity, smoother_path)


def _sample(imu, s):
    """Sample ``s`` of the measured IMU data as the filter takes it."""
    g = imu.gyro[s]
    a = imu.acc[s]
    return ImuSample(t_s=float(TRAJ.t_s[s]), gyro_x_radps=float(g[0]), gyro_y_radps=float(g[1]),
                     gyro_z_radps=float(g[2]), acc_x_mps2=float(a[0]), acc_y_mps2=float(a[1]), acc_z_mps2=float(a[2]))


def _predict(f, imu, s0, s1):
    for s in range(s0, s1):
        assert f.predict(_sample(imu, s)), (s, f.rejected)


def _stationary(imu, kk, window=50):
    """A moving-variance standstill test over the last ``window`` samples (Groves section 16.2.2), written
    here: |f| steady and near gravity, |omega| steady and small."""
    if kk < window:
        return False
    am = np.linalg.norm(imu.acc[kk - window + 1:kk + 1], axis=1)
    gm = np.linalg.norm(imu.gyro[kk - window + 1:kk + 1], axis=1)
    return bool(am.std() < 0.05 and abs(am.mean() - STANDARD_GRAVITY_MPS2) < 0.3
                and gm.std() < deg_to_rad(0.5) and gm.mean() < deg_to_rad(3.0))


SIG_POS = np.array([1.0, 1.0, 2.0])
SIG_VEL = 0.05


def _c_nb_true(i):
    return np.array(dcm_from_euler(TRAJ.roll_rad[i], TRAJ.pitch_rad[i], TRAJ.yaw_rad[i])).reshape(3, 3)


def _fix(i, rng, outlier_m=0.0, lever=None, model_lever=None):
    """GNSS position at the antenna (IMU + C_nb l_b) with white noise; the model gets ``model_lever``."""
    dn, de, dd = rng.normal(0.0, 1.0, 3) * SIG_POS
    arm = np.zeros(3) if lever is None else _c_nb_true(i) @ np.asarray(lever)
    lat, lon, h = geodetic_from_curvilinear_offset(dn + outlier_m + arm[0], de + arm[1], dd + arm[2],
                                                   TRAJ.lat_rad[i], TRAJ.lon_rad[i], TRAJ.alt_hae_m[i])
    return GnssPosition(rad_to_deg(lat), rad_to_deg(lon), h, SIG_POS,
                        lever_arm_b_m=(0.0, 0.0, 0.0) if model_lever is None else model_lever)


def _vel(i, rng, lever=None, model_lever=None):
    """GNSS antenna velocity v + C_nb (omega_ib x l) - omega_ie x C_nb l (Groves eq. 14.111)."""
    v = TRAJ.vel_n[i].copy()
    if lever is not None:
        c = _c_nb_true(i)
        w_ie = np.array(earth_rate_n(TRAJ.lat_rad[i]))
        v += c @ np.cross(TRAJ.omega_ib_b[i], lever) - np.cross(w_ie, c @ np.asarray(lever))
    return GnssVelocity(v + rng.normal(0.0, SIG_VEL, 3), (SIG_VEL,) * 3,
                        lever_arm_b_m=(0.0, 0.0, 0.0) if model_lever is None else model_lever)


def _error(f, i):
    return f.error_vs_truth(TRAJ.lat_rad[i], TRAJ.lon_rad[i], TRAJ.alt_hae_m[i], TRAJ.vel_n[i], Q_TRUE[i])


def run(imu, filt=None, outages=(), nhc=None, odometer=None, zupt=False, gnss_step_s=1.0, outlier_at=None,
        record_from_s=30.0, t_end=None, callback=None, lever=None, model_lever=None):
    """Drive the filter over TRAJ: static alignment, GNSS at 1 Hz outside the outages, optional aids at 10 Hz.

    Returns (filter, records) with records a dict of arrays at every 0.1 s after record_from_s:
    t, err (9), P (9x9 of pos, vel, att), in_outage; and the GNSS position results and the
    ZUPT results.
    """
    f = filt or make_filter()
    rng = imu.rng
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], sigma_pos_m=3.0, sigma_vel_mps=0.1)
    ns = int(WAIT_S * RATE_HZ * 0.8)
    f.align_static(imu.acc[1:ns].mean(axis=0), imu.gyro[1:ns].mean(axis=0), n_samples=ns, rate_hz=RATE_HZ)
    rec = {"t": [], "err": [], "P": [], "in_outage": [], "result": [], "zupt": []}
    t = TRAJ.t_s
    n_total = len(t) if t_end is None else int(t_end * RATE_HZ) + 1
    step = int(round(0.1 * RATE_HZ))
    gstep = int(round(gnss_step_s * RATE_HZ))
    i = 1
    while i < n_total:
        j = min(i + step, n_total)
        _predict(f, imu, i, j)
        kk = j - 1
        out = any(a <= t[kk] < b for a, b in outages)
        if zupt and _stationary(imu, kk):
            rec["zupt"].append((t[kk], f.update(ZeroVelocity(0.01)).status))
            g_mean = imu.gyro[kk - 49:kk + 1].mean(axis=0)
            f.update(ZeroAngularRate(g_mean, GYRO_ARW * math.sqrt(RATE_HZ / 50.0) * 1.5))
        elif TRAJ.speed_mps[kk] > 0.5:
            if nhc is not None:
                f.update(NonHolonomic(sigma_mps=nhc))
            if odometer is not None:
                f.update(Odometer(TRAJ.speed_mps[kk] + rng.normal(0.0, odometer), odometer))
        if kk % gstep == 0 and not out and t[kk] > WAIT_S * 0.8:
            outlier = 30.0 if (outlier_at is not None and abs(t[kk] - outlier_at) < 1e-6) else 0.0
            res = f.update(_fix(kk, rng, outlier, lever, model_lever))
            rec["result"].append((t[kk], res.status))
            f.update(_vel(kk, rng, lever, model_lever))
        if callback is not None:
            callback(f, kk)
        if t[kk] >= record_from_s:
            rec["t"].append(t[kk])
            rec["err"].append(_error(f, kk))
            rec["P"].append(f.covariance()[:9, :9])
            rec["in_outage"].append(out)
        i = j
    for key in ("t", "err", "P", "in_outage"):
        rec[key] = np.array(rec[key])
    return f, rec


def _dense_nis(f, model, gyro_radps=(0.0, 0.0, 0.0)):
    """NIS ``z^T (H P H^T + R)^-1 z`` of a measurement model on the filter's state, in numpy."""
    z, H, R = model.zhr(f.state(), f.n, gyro_radps)
    return float(z @ np.linalg.solve(H @ f.covariance() @ H.T + R, z))


# ---------------------------------------------------------------------------
# alignment
# ---------------------------------------------------------------------------
def test_static_levelling_matches_accel_bias_over_g_and_gyro_bias():
    imu = Imu(1, acc_bias=(0.03, -0.04, 0.02))
    f = make_filter()
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"])
    ns = 1500
    f.align_static(imu.acc[1:ns].mean(axis=0), imu.gyro[1:ns].mean(axis=0), n_samples=ns, rate_hz=RATE_HZ)
    roll, pitch, _ = f.attitude_rad()
    g = 9.806
    # level vehicle: the y-bias rolls by -b_y/g, the x-bias pitches by b_x/g (levelling cannot see biases)
    assert roll == pytest.approx(-(-0.04) / g, abs=1e-4)
    assert pitch == pytest.approx(0.03 / g, abs=1e-4)
    # the reported tilt sigma covers the bias-induced tilt
    P = f.covariance()
    assert math.sqrt(P[6, 6]) > abs(0.04 / g)
    # accel bias sigma0 / g, and the mean white noise of the hold
    f_mps2 = np.linalg.norm(imu.acc[1:ns].mean(axis=0))  # the levelled specific force
    own = ACC_VRW ** 2 * RATE_HZ / ns / f_mps2 ** 2
    assert P[6, 6] == pytest.approx((0.05 / f_mps2) ** 2 + own, rel=1e-12)
    # the tilt is the bias seen through gravity: fully correlated with it (roll with -b_y, pitch with b_x)
    assert P[6, 13] / math.sqrt(P[6, 6] * P[13, 13]) == pytest.approx(-1.0, abs=1e-4)
    assert P[7, 12] / math.sqrt(P[7, 7] * P[12, 12]) == pytest.approx(1.0, abs=1e-4)
    # gyro bias: true bias + the Earth rate not removed (heading unknown: at most its horizontal part)
    err = f.gyro_bias_radps() - imu.gyro_bias
    assert np.max(np.abs(err)) < 7.3e-5 * math.cos(deg_to_rad(45.2)) + 5 * GYRO_ARW * math.sqrt(RATE_HZ / ns)
    # ... and its sigma says so: white noise of the mean plus the unknown-heading Earth rate
    e_h = 7.292115e-5 * math.cos(deg_to_rad(START["lat_deg"]))
    assert P[9, 9] == pytest.approx(GYRO_ARW ** 2 * RATE_HZ / ns + e_h ** 2, rel=1e-6)
    assert not f.heading_aligned


def test_static_alignment_gives_each_gyro_bias_its_own_axis_sigma():
    """With the white noise per axis (``gyro_arw_axes_radps_rthz``) each gyro bias's sigma after the static
    alignment is its own axis's mean of white noise (plus the unknown-heading Earth rate), not the largest
    axis's: a roof IMU's yaw-rate bias is known far better than its pitch rate's."""
    imu = Imu(1)
    axes = (GYRO_ARW, 4.0 * GYRO_ARW, 0.25 * GYRO_ARW)
    f = make_filter(_noise(gyro_arw_radps_rthz=max(axes), gyro_arw_axes_radps_rthz=axes))
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"])
    ns = 1500
    f.align_static(imu.acc[1:ns].mean(axis=0), imu.gyro[1:ns].mean(axis=0), n_samples=ns, rate_hz=RATE_HZ)
    P = f.covariance()
    e_h = 7.292115e-5 * math.cos(deg_to_rad(START["lat_deg"]))
    for i, arw in enumerate(axes):
        assert P[9 + i, 9 + i] == pytest.approx(arw ** 2 * RATE_HZ / ns + e_h ** 2, rel=1e-6)
    # the same densities on every axis: the isotropic filter's sigma
    g = make_filter(_noise(gyro_arw_axes_radps_rthz=(GYRO_ARW,) * 3))
    g.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"])
    g.align_static(imu.acc[1:ns].mean(axis=0), imu.gyro[1:ns].mean(axis=0), n_samples=ns, rate_hz=RATE_HZ)
    assert g.covariance()[11, 11] == pytest.approx(GYRO_ARW ** 2 * RATE_HZ / ns + e_h ** 2, rel=1e-12)


def test_zaru_takes_each_axis_its_own_sigma():
    """A ZARU with a 1-sigma per axis: its R is diag(sigma^2), and the update is the dense Kalman
    update with that R (each gyro bias's variance falls by its own axis's information); one sigma
    is the same on every axis; anything but one or three positive numbers is refused."""
    imu = Imu(1)
    f = make_filter()
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"])
    ns = 1500
    f.align_static(imu.acc[1:ns].mean(axis=0), imu.gyro[1:ns].mean(axis=0), n_samples=ns, rate_hz=RATE_HZ)
    f.set_heading(math.radians(30.0), math.radians(3.0))
    n = f.n
    sigmas = (4.0 * GYRO_ARW, GYRO_ARW, 0.25 * GYRO_ARW)  # [rad/s], the window mean's
    z, H, R = np.zeros(6), np.zeros(6 * n), np.zeros(36)
    ZeroAngularRate((0.0, 0.0, 0.0), sigmas).fill_ins15(f.state(), n, z, H, R, None)
    # measured = predicted (z = measured - predicted: the gate takes it whatever the sigmas)
    m = ZeroAngularRate(-z[:3], sigmas)
    rows = m.fill_ins15(f.state(), n, z, H, R, None)
    assert np.allclose(z[:3], 0.0, atol=1e-15)
    assert rows == 3
    assert np.allclose(R[:9].reshape(3, 3), np.diag(np.square(sigmas)), rtol=1e-15, atol=0.0)
    P0 = f.covariance()
    Hm = H[:3 * n].reshape(3, n)
    expect = P0 - P0 @ Hm.T @ np.linalg.solve(Hm @ P0 @ Hm.T + np.diag(np.square(sigmas)), Hm @ P0)
    res = f.update(m)
    assert res.status == "ok"
    P1 = f.covariance()
    bg = slice(k.BG, k.BG + 3)
    assert np.allclose(np.diag(P1)[bg], np.diag(expect)[bg], rtol=1e-9, atol=0.0)
    # the least sigma teaches its bias the most
    shrink = np.diag(P1)[bg] / np.diag(P0)[bg]
    assert shrink[2] < shrink[1] < shrink[0] < 1.0
    one = ZeroAngularRate((0.0, 0.0, 0.0), GYRO_ARW)
    assert one.sigma_radps == (GYRO_ARW,) * 3
    for bad in ((GYRO_ARW, GYRO_ARW), (GYRO_ARW, 0.0, GYRO_ARW), (GYRO_ARW, math.nan, GYRO_ARW), -1.0):
        with pytest.raises(MeasurementError, match="ZeroAngularRate.sigma_radps"):
            ZeroAngularRate((0.0, 0.0, 0.0), bad)


def test_levelling_again_gives_the_tilt_the_bias_rows_through_gravity_and_no_new_information():
    """Levelling a tilted, headed IMU with a bias estimate: the tilt error's covariance rows are
    J times the bias rows, J the numerical derivative of the levelled attitude's error
    (``attitude_error``) with respect to the bias error; so a second levelling of the same hold
    changes nothing (no information made up)."""
    f = make_filter()
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"])
    f.set_heading(math.radians(-115.0), math.radians(3.0))
    n = f.n
    rng = np.random.default_rng(8)
    L = rng.normal(scale=0.05, size=(n, n))
    f.P[:] = (L @ L.T + 1e-4 * np.eye(n)).ravel()
    f.nom[k.NOM_BA:k.NOM_BA + 3] = (0.02, -0.03, 0.05)
    roll_true, pitch_true, yaw = math.radians(4.0), math.radians(-7.0), math.radians(-115.0)
    c_true = np.array(dcm_from_quat(quat_from_euler(roll_true, pitch_true, yaw))).reshape(3, 3)
    f_mean = c_true.T @ np.array([0.0, 0.0, -STANDARD_GRAVITY_MPS2])
    before = f.P.reshape(n, n).copy()
    f.align_static(f_mean, np.zeros(3), n_samples=2000, rate_hz=RATE_HZ)
    q_est = f.quaternion()
    b_est = f.accel_bias_mps2()
    J = np.zeros((2, 3))
    eps = 1e-6
    for i in range(3):
        b_true = b_est.copy()
        b_true[i] += eps
        r, p = k.level_from_accel(*(f_mean - b_true))
        psi = k.attitude_error(quat_from_euler(r, p, yaw), q_est)
        J[:, i] = np.array(psi[:2]) / eps
    P = f.P.reshape(n, n)
    ba = slice(12, 15)
    att = slice(6, 8)
    others = [j for j in range(n) if j not in (6, 7, 9, 10, 11)]  # gyro-bias rows are reset to the hold's mean
    assert np.allclose(P[att, others], J @ before[ba, others], rtol=1e-4, atol=1e-10)
    own = ACC_VRW ** 2 * RATE_HZ / 2000 / np.sum((f_mean - b_est) ** 2)
    assert np.allclose(P[att, att], J @ before[ba, ba] @ J.T + own * np.eye(2), rtol=1e-4, atol=1e-12)
    assert np.allclose(P[att, 9:12], 0.0)
    once = P.copy()
    f.align_static(f_mean, np.zeros(3), n_samples=2000, rate_hz=RATE_HZ)
    assert np.allclose(f.P.reshape(n, n), once, rtol=1e-9, atol=1e-15)


def test_heading_from_gnss_velocity_after_the_speed_threshold_then_converges():
    imu = Imu(2)
    seen = {}

    def cb(f, kk):
        if f.heading_aligned and "t" not in seen:
            seen["t"] = TRAJ.t_s[kk]
            seen["speed"] = TRAJ.speed_mps[kk]
            seen["yaw_err"] = wrap_pi(f.attitude_rad()[2] - TRAJ.yaw_rad[kk])

    f, rec = run(imu, t_end=120.0, callback=cb)
    # the heading is set from the first fix whose speed is heading_sigmas (5) times its sigma
    # (sqrt(2) SIG_VEL horizontally), not before
    assert seen["speed"] >= 5.0 * math.sqrt(2.0) * SIG_VEL and seen["t"] > WAIT_S
    assert abs(seen["yaw_err"]) < deg_to_rad(5.0)
    yaw_err = rec["err"][:, 8]
    late = rec["t"] > 60.0
    assert np.max(np.abs(yaw_err[late])) < deg_to_rad(0.5)
    # before the heading the GNSS fixes reset the position block instead of updating
    first = [s for t, s in rec["result"] if t < seen["t"]]
    assert first and all(s == "reset_unaligned" for s in first)


def test_unaligned_horizontal_gnss_velocity_resets_the_velocity_and_gives_the_heading():
    """A GNSS velocity without a down component (RMC speed and course) before the heading is known: the
    velocity block is reset to (vn, ve, 0) with the fix's variances, and the course gives the yaw with
    the course's own uncertainty plus the 2 deg sideslip allowance."""
    f = make_filter()
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], (0.5, -0.2, 0.3), 0.02, -0.01,
                 sigma_vel_mps=2.0)
    assert not f.heading_aligned
    slow = f.update(GnssVelocity((0.6, 0.2, None), (0.1, 0.1, 0.5)))  # below 5 sigmas (0.71 m/s)
    assert slow.status == "reset_unaligned" and slow.m == 2 and not f.heading_aligned
    np.testing.assert_allclose(f.velocity_ned_mps(), (0.6, 0.2, 0.0), rtol=0, atol=1e-12)
    res = f.update(GnssVelocity((3.0, 4.0, None), (0.1, 0.1, 0.5)))
    assert res.status == "heading_init" and res.accepted and f.heading_aligned
    np.testing.assert_allclose(f.velocity_ned_mps(), (3.0, 4.0, 0.0), rtol=0, atol=1e-12)
    roll, pitch, yaw = f.attitude_rad()
    assert yaw == pytest.approx(math.atan2(4.0, 3.0), abs=1e-12)
    assert (roll, pitch) == (pytest.approx(0.02, abs=1e-12), pytest.approx(-0.01, abs=1e-12))
    P = f.covariance()
    np.testing.assert_allclose(np.diag(P)[3:6], (0.01, 0.01, 0.25), rtol=1e-12)
    assert math.sqrt(P[8, 8]) == pytest.approx(math.hypot(math.atan2(math.hypot(0.1, 0.1), 5.0),
                                                          deg_to_rad(2.0)), rel=1e-12)
    # the reset blocks are uncorrelated with the rest
    assert np.all(P[3:6, [0, 1, 2, 6, 7] + list(range(9, 15))] == 0.0)
    assert np.all(P[8, :8] == 0.0) and np.all(P[8, 9:] == 0.0)


# ---------------------------------------------------------------------------
# estimation accuracy and consistency
# ---------------------------------------------------------------------------
def test_bias_and_scale_factor_errors_are_recovered_with_gnss_and_motion():
    imu = Imu(3, gyro_bias=deg_to_rad(np.array([0.2, -0.3, 0.25])), acc_bias=(0.04, -0.03, 0.06),
              gyro_scale=(0.004, -0.006, 0.015), acc_scale=(0.01, -0.008, 0.012))
    # the simulated biases are constants: a very long correlation time (a Gauss-Markov error model on a held
    # nominal bias would otherwise decorrelate bias from scale factor and fake their separability)
    noise = _noise(gyro_bias_tau_s=1e5, accel_bias_tau_s=1e5)
    f = make_filter(noise, scale_factors=True)
    assert f.n == 21
    f, rec = run(imu, filt=f, t_end=T_MOVE_END)
    P = f.covariance()
    est = {
        "bg": (f.gyro_bias_radps(), imu.gyro_bias, np.sqrt(np.diag(P)[9:12])),
        "ba": (f.accel_bias_mps2(), imu.acc_bias, np.sqrt(np.diag(P)[12:15])),
        "sg": (f.gyro_scale(), imu.gyro_scale, np.sqrt(np.diag(P)[15:18])),
        "sa": (f.accel_scale(), imu.acc_scale, np.sqrt(np.diag(P)[18:21])),
    }
    for name, (e, t, s) in est.items():
        assert np.all(np.abs(e - t) < 3.5 * s), (name, e, t, s)
    # what run.json reports (stats.ins15.<imu>.scale_factors): the same estimates and sigmas
    gyro, accel, gyro_sigma, accel_sigma = f.scale_factor_estimate()
    np.testing.assert_array_equal(gyro + accel, np.r_[est["sg"][0], est["sa"][0]])
    np.testing.assert_allclose(gyro_sigma + accel_sigma, np.r_[est["sg"][2], est["sa"][2]], rtol=1e-12)
    assert make_filter(noise).scale_factor_estimate() is None
    # observable ones are really recovered (well below the initial uncertainty):
    # every gyro bias, the horizontal accelerometer biases, the yaw-rate scale factor
    assert np.all(np.abs(est["bg"][0] - est["bg"][1]) < deg_to_rad(0.01))
    assert np.all(np.abs(est["ba"][0][:2] - est["ba"][1][:2]) < 0.005)
    assert abs(est["sg"][0][2] - est["sg"][1][2]) < 0.003  # true 1.5 %, sigma0 2 %
    assert est["sg"][2][2] < 0.25 * 0.02
    # a level route cannot separate the vertical bias from the vertical scale factor (f_z = -g
    # throughout), but their combination b_z - g s_z is recovered
    g = 9.806
    comb_est = est["ba"][0][2] - g * est["sa"][0][2]
    comb_true = imu.acc_bias[2] - g * imu.acc_scale[2]
    assert abs(comb_est - comb_true) < 0.003


def _nees_runs(runs=6, **keys):
    nees = []
    inside = []
    for seed in range(runs):
        f, rec = run(Imu(100 + seed), filt=make_filter(**keys), t_end=T_MOVE_END, outages=[(120.0, 135.0)])
        e = rec["err"]
        P = rec["P"]
        nees.append([e[i] @ np.linalg.solve(P[i], e[i]) for i in range(len(e))])
        hor = np.hypot(e[:, 0], e[:, 1])
        inside.append(hor <= 3.0 * np.sqrt(P[:, 0, 0] + P[:, 1, 1]))
    return np.array(nees), np.concatenate(inside)  # (runs, epochs)


def _assert_nees_consistent(nees, inside):
    runs = nees.shape[0]
    mean_per_epoch = nees.mean(axis=0)
    lo = chi2_quantile_int(0.025, 9 * runs) / runs
    hi = chi2_quantile_int(0.975, 9 * runs) / runs
    frac_in = np.mean((mean_per_epoch >= lo) & (mean_per_epoch <= hi))
    print("NEES: mean %.2f, %.0f%% of epochs inside [%.2f, %.2f], %.1f%% horizontally inside 3 sigma"
          % (nees.mean(), 100 * frac_in, lo, hi, 100 * np.mean(inside)))
    assert frac_in > 0.85, (frac_in, nees.mean())
    # over all epochs and runs the mean NEES is near its 9 degrees of freedom
    assert 9 * 0.7 < nees.mean() < 9 * 1.3
    # not over-confident horizontally (the criterion)
    assert np.mean(inside) >= 0.95


def test_nees_within_chi_square_bounds_and_horizontal_errors_inside_3_sigma():
    _assert_nees_consistent(*_nees_runs())


def test_nees_stays_consistent_with_the_covariance_propagated_every_100_ms():
    """``covariance_interval_s``: the covariance propagated once 0.1 s has gathered (summed F dt)
    explains the errors as well as the every-step one."""
    _assert_nees_consistent(*_nees_runs(covariance_interval_s=0.1))


def _initialise_at_truth(f, i0, **sigmas):
    f.initialise(TRAJ.t_s[i0], math.degrees(TRAJ.lat_rad[i0]), math.degrees(TRAJ.lon_rad[i0]), TRAJ.alt_hae_m[i0],
                 tuple(TRAJ.vel_n[i0]), TRAJ.roll_rad[i0], TRAJ.pitch_rad[i0], TRAJ.yaw_rad[i0], sigma_pos_m=3.0,
                 sigma_vel_mps=0.1, **sigmas)


@pytest.mark.parametrize("i0", [0, 3000])  # standing still; accelerating out of a turn
def test_covariance_interval_keeps_the_state_and_its_error_is_first_order_in_the_interval(i0):
    """``covariance_interval_s`` gathers the steps' ``F dt`` and propagates ``P`` once per interval
    (``Phi = I + sum F dt``).  The nominal state does not depend on it; an interval shorter than
    the IMU period is every step, bit for bit; a longer one integrates the error growth with the
    interval as its step: the position error fed by a growing velocity error is then a left
    Riemann sum, short by ``interval / T`` of its growth over ``T``, so the variances are within
    ``2 interval / T`` of the every-step ones, and the difference is first order in the interval."""
    imu = Imu(21)
    span_s = 3.0
    out = {}
    for interval in (0.0, 0.005, 0.02, 0.05, 0.1, 0.2):
        f = make_filter(covariance_interval_s=interval)
        _initialise_at_truth(f, i0)  # tilt sigma 5 deg: the velocity and position variances grow fast
        for s in range(i0 + 1, i0 + int(span_s * RATE_HZ) + 1):
            assert f.predict(_sample(imu, s))
        out[interval] = (f.state(), f.covariance())  # covariance() brings P up to date
    nom0, p0 = out[0.0]
    rel = {}
    for interval, (nom, p) in out.items():
        assert np.array_equal(nom[:k.NOM_COV_T], nom0[:k.NOM_COV_T]), interval
        assert np.array_equal(p, p.T)
        rel[interval] = np.max(np.abs(np.diag(p) / np.diag(p0) - 1.0))
    print("covariance interval -> max relative diagonal difference after %.0f s:" % span_s, rel)
    assert np.array_equal(out[0.005][1], p0)
    for interval in (0.02, 0.05, 0.1, 0.2):
        assert 0.0 < rel[interval] < 2.0 * interval / span_s, interval
    assert 1.6 < rel[0.2] / rel[0.1] < 2.4 and 1.6 < rel[0.1] / rel[0.05] < 2.4


def test_covariance_interval_with_gnss_updates_in_between():
    """Updates bring the gathered covariance up to date first: with fixes every second the
    variances stay within ``2 interval / 1 s`` of the every-step ones (first order), the state
    within centimetres; shorter than the IMU period it is every step, bit for bit."""
    imu = Imu(21)
    i0 = 3000
    out = {}
    for interval in (0.0, 0.005, 0.05, 0.1):
        f = make_filter(covariance_interval_s=interval)
        _initialise_at_truth(f, i0)
        rng = np.random.default_rng(5)
        for s in range(i0 + 1, i0 + 10 * int(RATE_HZ) + 1):
            assert f.predict(_sample(imu, s))
            if s % 100 == 0:
                assert f.update(_fix(s, rng)).status == "ok"
                assert f.update(_vel(s, rng)).status == "ok"
        out[interval] = (f.state(), f.covariance())
    nom0, p0 = out[0.0]
    assert np.array_equal(out[0.005][0], nom0) and np.array_equal(out[0.005][1], p0)
    rel = {}
    for interval in (0.05, 0.1):
        nom, p = out[interval]
        rel[interval] = np.max(np.abs(np.diag(p)[:9] / np.diag(p0)[:9] - 1.0))
        assert rel[interval] < 2.0 * interval / 1.0
        assert np.max(np.abs(nom[k.NOM_POS:k.NOM_POS + 6] - nom0[k.NOM_POS:k.NOM_POS + 6])) < 0.1
    assert 1.5 < rel[0.1] / rel[0.05] < 2.5


def test_antenna_lever_arm_is_modelled():
    lever = (1.2, 0.4, -1.5)  # antenna ahead, right of and above the IMU [m]
    _, good = run(Imu(20), t_end=T_MOVE_END, lever=lever, model_lever=lever)
    _, bad = run(Imu(20), t_end=T_MOVE_END, lever=lever, model_lever=None)
    h_good = np.hypot(good["err"][:, 0], good["err"][:, 1])
    h_bad = np.hypot(bad["err"][:, 0], bad["err"][:, 1])
    assert np.sqrt(np.mean(h_good ** 2)) < 0.6
    assert np.sqrt(np.mean(h_bad ** 2)) > 2.0 * np.sqrt(np.mean(h_good ** 2))
    # attitude is not corrupted either
    assert np.max(np.abs(good["err"][good["t"] > 60.0, 8])) < deg_to_rad(0.5)


def test_nhc_reduces_drift_in_a_15s_gnss_outage():
    outage = (95.0, 110.0)  # through two turns
    imu_a = Imu(7)
    _, free = run(imu_a, t_end=115.0, outages=[outage])
    imu_b = Imu(7)
    _, nhc = run(imu_b, t_end=115.0, outages=[outage], nhc=0.1)
    in_a = free["in_outage"]
    hor_free = np.hypot(free["err"][in_a, 0], free["err"][in_a, 1])
    hor_nhc = np.hypot(nhc["err"][nhc["in_outage"], 0], nhc["err"][nhc["in_outage"], 1])
    assert hor_nhc.max() < hor_free.max()
    assert hor_nhc.max() < 2.5
    assert np.median(hor_nhc) < 1.5


IMU_AHEAD_OF_AXLE_B_M = np.array([1.2, 0.0, -1.0])  # a roof IMU: 1.2 m ahead of the rear axle, 1 m above it


def _imu_ahead_of_the_axle(seed):
    """TRAJ is the rear axle's (its velocity along the body x axis); the IMU rides at
    ``IMU_AHEAD_OF_AXLE_B_M``: its specific force gains the lever arm's acceleration, the second
    derivative of ``C_nb l`` taken numerically here (the rates are the rigid body's own)."""
    imu = Imu(seed)
    c_nb = np.array([_c_nb_true(i) for i in range(len(TRAJ.t_s))])
    arm_n = c_nb @ IMU_AHEAD_OF_AXLE_B_M
    dt = 1.0 / RATE_HZ
    acc_arm_n = np.gradient(np.gradient(arm_n, dt, axis=0), dt, axis=0)
    imu.acc += np.einsum("nji,nj->ni", c_nb, acc_arm_n)
    return imu


def _nhc_innovations(imu, nhc_lever_b_m, t_end=120.0):
    """Drive with GNSS at the IMU every second and NHC at 10 Hz while moving; returns the yaw rate and the
    NHC innovations ``(lateral, vertical)`` on the filter's state before each NHC update, and the updates'
    statuses."""
    f = make_filter()
    rng = imu.rng
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], sigma_pos_m=3.0, sigma_vel_mps=0.1)
    ns = int(WAIT_S * RATE_HZ * 0.8)
    f.align_static(imu.acc[1:ns].mean(axis=0), imu.gyro[1:ns].mean(axis=0), n_samples=ns, rate_hz=RATE_HZ)
    rate, innov, status = [], [], []
    for i in range(1, int(t_end * RATE_HZ), 10):
        _predict(f, imu, i, i + 10)
        kk = i + 9
        if kk % 100 == 0 and TRAJ.t_s[kk] > WAIT_S * 0.8:
            f.update(_fix(kk, rng, lever=IMU_AHEAD_OF_AXLE_B_M))
            f.update(_vel(kk, rng, lever=IMU_AHEAD_OF_AXLE_B_M))
        if f.heading_aligned and TRAJ.speed_mps[kk] > 2.0 and TRAJ.t_s[kk] > 40.0:
            model = NonHolonomic(sigma_mps=0.1, lever_arm_b_m=nhc_lever_b_m)
            innov.append(model.zhr(f.state(), f.n, imu.gyro[kk])[0])
            rate.append(TRAJ.omega_ib_b[kk, 2])
            status.append(f.update(model).status)
    return np.array(rate), np.array(innov), status


def test_nhc_lever_arm_to_the_rear_axle_makes_its_innovations_zero_mean_in_turns():
    """A vehicle turns with the IMU 1.2 m ahead of (and 1 m above) the rear axle, where the constraint
    holds: the IMU itself slides sideways at yaw rate x 1.2 m in the turns.  The NHC with the lever
    arm from the IMU to the axle has innovations of zero mean there; at the IMU its lateral
    innovation follows the yaw rate (z = 0 - v_lateral: a slope toward -1.2 m)."""
    imu_to_axle = -IMU_AHEAD_OF_AXLE_B_M
    for lever, slope_expected in ((imu_to_axle, 0.0), ((0.0, 0.0, 0.0), -IMU_AHEAD_OF_AXLE_B_M[0])):
        rate, z, status = _nhc_innovations(_imu_ahead_of_the_axle(41), lever)
        turning = np.abs(rate) > 0.1
        assert turning.sum() > 100 and (~turning).sum() > 100
        slope = np.polyfit(rate[turning], z[turning, 0], 1)[0]
        lateral_in_turns = z[turning, 0] * np.sign(rate[turning])
        if slope_expected == 0.0:
            assert all(s == "ok" for s in status)
            assert abs(slope) < 0.1
            assert abs(lateral_in_turns.mean()) < 0.02  # m/s
            assert abs(z[turning, 1].mean()) < 0.02
        else:
            # the filter leans its state toward the wrong constraint and takes up part of it (measured:
            # slope -0.49 m, mean -0.11 m/s; with the lever arm 0.02 m and 0.005 m/s), and its gate
            # refuses it in the tightest turns
            assert slope_expected < slope < -0.3
            assert lateral_in_turns.mean() < -0.06
            assert "rejected" in status


def test_odometer_bounds_the_along_track_drift_nhc_cannot():
    """A 90 s outage in which the forward accelerometer bias jumps by 0.05 m/s^2 (unmodelled)."""
    outage = (60.0, 150.0)

    def imu():
        m = Imu(8)
        m.acc[(TRAJ.t_s >= outage[0]) & (TRAJ.t_s < outage[1]), 0] += 0.05
        return m

    _, free = run(imu(), t_end=150.0, outages=[outage])
    _, nhc = run(imu(), t_end=150.0, outages=[outage], nhc=0.1)
    _, odo = run(imu(), t_end=150.0, outages=[outage], nhc=0.1, odometer=0.05)

    def final(r):  # largest horizontal error inside the outage
        e = r["err"][r["in_outage"]]
        return np.hypot(e[:, 0], e[:, 1]).max()

    assert final(free) > 20.0  # up to 0.05 * 90^2 / 2 = 200 m, less along a winding track (measured 44 m)
    assert final(nhc) > 5.0  # lateral constraint only: still drifts along the track (measured 7 m)
    assert final(odo) < 3.0  # (measured 0.9 m)
    assert final(odo) < final(nhc) / 3.0


def test_zupt_and_zaru_at_standstill_bound_velocity_without_gnss():
    outage = (T_MOVE_END - 5.0, TRAJ.t_s[-1] + 1.0)  # GNSS lost just before the final 40 s standstill
    vib = (0.1, deg_to_rad(0.2))  # per-sample sigmas at 100 Hz, told to the filter as white noise
    noise = _noise(gyro_arw_radps_rthz=math.hypot(GYRO_ARW, vib[1] / math.sqrt(RATE_HZ)),
                   accel_vrw_mps2_rthz=math.hypot(ACC_VRW, vib[0] / math.sqrt(RATE_HZ)))
    _, plain = run(Imu(9, vibration=vib), filt=make_filter(noise), outages=[outage])
    _, zupt = run(Imu(9, vibration=vib), filt=make_filter(noise), outages=[outage], zupt=True)
    # the standstills were found (the first wait and the final one) and the updates applied
    zt = np.array([t for t, _ in zupt["zupt"]])
    assert np.any(zt < WAIT_S) and np.any(zt > T_MOVE_END + 30.0)
    assert np.all((zt < WAIT_S + 1.0) | (zt > T_MOVE_END - 1.0))  # the window lags by 0.5 s
    assert all(s == "ok" for t, s in zupt["zupt"] if t > T_MOVE_END + 2.0)
    still = zupt["t"] > T_MOVE_END + 2.0
    v_zupt = np.linalg.norm(zupt["err"][still, 3:6], axis=1)
    v_plain = np.linalg.norm(plain["err"][still, 3:6], axis=1)
    assert v_zupt.max() < 0.02
    assert v_plain[-1] > 5.0 * v_zupt[-1]
    p_zupt = np.hypot(zupt["err"][still, 0], zupt["err"][still, 1])
    assert p_zupt[-1] - p_zupt[0] < 0.2  # position frozen while stationary


# ---------------------------------------------------------------------------
# gate and re-acquisition
# ---------------------------------------------------------------------------
def test_gate_rejects_an_outlier_fix_and_keeps_the_state():
    imu = Imu(11)
    f, rec = run(imu, t_end=80.0)
    i = int(79.0 * RATE_HZ)
    snap = f.state()
    p_snap = f.covariance()
    outlier = _fix(i, imu.rng, outlier_m=30.0)
    assert _dense_nis(f, outlier) > chi2_quantile_int(0.999, 3)
    res = f.update(outlier)
    assert res.status == "rejected" and not res.accepted and res.m == 3
    assert np.array_equal(f.state(), snap) and np.array_equal(f.covariance(), p_snap)
    assert f.rejected["rejected"] == 1
    good = f.update(_fix(int(f.t_s * RATE_HZ), imu.rng))
    assert good.status == "ok"
    # the outlier in a full run is rejected, the neighbours are not
    _, rec = run(Imu(11), t_end=80.0, outlier_at=60.0)
    status = dict(rec["result"])
    assert status[60.0] == "rejected"
    assert status[59.0] == "ok" and status[61.0] == "ok"
    # it is the gate that refuses it: without one the outlier gets in
    cfg = dataclasses.replace(make_config(), gate_chi2_prob=None)
    _, rec = run(Imu(11), filt=Ins15Filter(cfg), t_end=80.0, outlier_at=60.0)
    assert dict(rec["result"])[60.0] == "ok"


def test_update_result_reports_the_nis():
    """``UpdateResult.nis`` is the innovation's NIS (as its docstring says), for an accepted and a
    gate-rejected fix alike (the old filter reported it; the gate test used it)."""
    imu = Imu(11)
    f, _ = run(imu, t_end=80.0)
    i = int(79.0 * RATE_HZ)
    outlier = _fix(i, imu.rng, outlier_m=30.0)
    nis_out = _dense_nis(f, outlier)
    res = f.update(outlier)
    assert res.status == "rejected"
    assert res.nis == pytest.approx(nis_out, rel=1e-9)
    good = _fix(int(f.t_s * RATE_HZ), imu.rng)
    nis_good = _dense_nis(f, good)
    res = f.update(good)
    assert res.status == "ok"
    assert res.nis == pytest.approx(nis_good, rel=1e-9)


def _tunnel_run(reacquire_after):
    """A 40 s tunnel in which the accelerometer bias jumps by 0.15 m/s^2 (unmodelled): the state drifts."""
    imu = Imu(12)
    tunnel = (70.0, 110.0)
    jump = (TRAJ.t_s >= tunnel[0]) & (TRAJ.t_s < tunnel[1])
    imu.acc[jump, 0] += 0.15
    imu.acc[jump, 1] -= 0.1
    f = make_filter(_noise(accel_bias_instability_mps2=1e-5, accel_bias_sigma0_mps2=0.05),
                    reacquire_after=reacquire_after)
    return run(imu, filt=f, outages=[tunnel], t_end=150.0)


def test_tunnel_exit_reacquires_after_consistent_rejected_fixes():
    f, rec = _tunnel_run(3)
    after = [(t, s) for t, s in rec["result"] if t >= 110.0]
    statuses = [s for _, s in after]
    # the first fixes after the tunnel are gated out, the third consistent one resets
    assert statuses[0] == "rejected" and statuses[1] == "rejected"
    assert statuses[2] == "reset"
    assert all(s == "ok" for s in statuses[4:])
    assert f.n_resets == 1
    e_exit = rec["err"][(rec["t"] > 109.0) & (rec["t"] < 110.0)]
    assert np.hypot(e_exit[:, 0], e_exit[:, 1]).max() > 20.0  # really drifted
    late = rec["t"] > 125.0
    assert np.hypot(rec["err"][late, 0], rec["err"][late, 1]).max() < 3.0


def test_tunnel_exit_without_reacquisition_locks_out_good_fixes():
    f, rec = _tunnel_run(0)
    after = [s for t, s in rec["result"] if t >= 110.0]
    # the gate alone keeps rejecting correct fixes to the end: the failure re-acquisition prevents
    assert len(after) >= 30 and all(s == "rejected" for s in after)
    assert f.n_resets == 0


# ---------------------------------------------------------------------------
# smoother
# ---------------------------------------------------------------------------
def test_rts_smoother_reduces_error_during_an_outage(tmp_path):
    outage = (80.0, 140.0)
    for path in (None, str(tmp_path / "hist")):
        f = make_filter(smooth=True, smoother_interval_s=0.5, smoother_capacity=64 if path is None else 800,
                        smoother_path=path)
        f, rec = run(Imu(13), filt=f, outages=[outage], t_end=160.0)
        out = f.smooth()
        t = out["t_s"]
        sel = (t > outage[0] + 1.0) & (t < outage[1])
        idx = np.round(t[sel] * RATE_HZ).astype(int)

        def hor_err(sol):
            lat = np.radians(sol["lat_deg"][sel])
            lon = np.radians(sol["lon_deg"][sel])
            dn = (lat - TRAJ.lat_rad[idx]) * 6.37e6
            de = (lon - TRAJ.lon_rad[idx]) * 6.37e6 * math.cos(TRAJ.lat_rad[0])
            return np.hypot(dn, de)

        e_f = hor_err(out["forward"])
        e_s = hor_err(out["smoothed"])
        assert np.sqrt(np.mean(e_s ** 2)) < 0.5 * np.sqrt(np.mean(e_f ** 2))
        assert e_f.max() > 1.0
        # the smoothed sigmas are smaller, and still cover the errors
        s_f = np.hypot(out["forward"]["sigma_pos_ned_m"][sel, 0], out["forward"]["sigma_pos_ned_m"][sel, 1])
        s_s = np.hypot(out["smoothed"]["sigma_pos_ned_m"][sel, 0], out["smoothed"]["sigma_pos_ned_m"][sel, 1])
        assert np.all(s_s <= s_f + 1e-9)
        assert np.mean(e_s <= 3.0 * s_s) > 0.95
        # inside the outage the epochs are no further apart than the smoother interval
        assert np.max(np.diff(t[sel])) <= 0.5 + 1e-6
        # the forward solution is the filter's own at the last epoch
        assert out["forward"]["lat_deg"][-1] == pytest.approx(f.solution().lat_deg, abs=1e-12)
    with pytest.raises(InsStateError, match="smooth"):
        make_filter().smooth()


def _smoothed_drive(seed, n_samples, shift_from_s=math.inf, shift_north_m=0.0, **keys):
    """The smoothed solution of TRAJ's first ``n_samples`` samples: static alignment, ZUPT at 10 Hz
    while at rest (to 20 s), a fix and a GNSS velocity every second from 16 s (so the unaligned
    resets at 16-20 s and the heading from the GNSS velocity at 21 s), the fixes from
    ``shift_from_s`` on moved ``shift_north_m`` north.  Returns ``(filter, smooth())``."""
    imu = Imu(seed)
    rng = np.random.default_rng(seed + 1000)
    f = make_filter(smooth=True, smoother_interval_s=0.5, smoother_capacity=64, **keys)
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], sigma_pos_m=3.0, sigma_vel_mps=0.1)
    ns = int(WAIT_S * RATE_HZ * 0.8)
    f.align_static(imu.acc[1:ns].mean(axis=0), imu.gyro[1:ns].mean(axis=0), n_samples=ns, rate_hz=RATE_HZ)
    for s in range(1, n_samples):
        assert f.predict(_sample(imu, s))
        t = TRAJ.t_s[s]
        if s % 10 == 0 and TRAJ.speed_mps[s] == 0.0 and t < WAIT_S:
            assert f.update(ZeroVelocity(0.01)).status == "ok"
        if s % int(RATE_HZ) == 0 and t >= 16.0:
            f.update(_fix(s, rng, shift_north_m if t >= shift_from_s else 0.0))
            f.update(_vel(s, rng))
    return f, f.smooth()


def test_smoother_cuts_at_the_heading_initialisation_the_segments_smooth_alone():
    """The heading's initialisation (a yaw set, not measured) is a new start for the smoother: what it
    made of the unaligned start is exactly the smoothing of the run stopped before the heading (the
    independent reference: the segment smoothed on its own), in the state and its sigmas."""
    n_h = int(21.0 * RATE_HZ)  # the GNSS velocity at 21 s gives the heading (1.5 m/s, 5 sigmas 0.35)
    whole_f, whole = _smoothed_drive(31, int(60.0 * RATE_HZ))
    part_f, part = _smoothed_drive(31, n_h)
    assert not part_f.heading_aligned and whole_f.heading_aligned
    before = whole["t_s"] < TRAJ.t_s[n_h]
    assert np.array_equal(whole["t_s"][before], part["t_s"])
    for key in ("lat_deg", "lon_deg", "alt_hae_m", "vel_n_mps", "euler_rad", "sigma_pos_ned_m", "sigma_att_rad"):
        np.testing.assert_allclose(whole["smoothed"][key][before], part["smoothed"][key], rtol=0, atol=1e-9,
                                   err_msg=key)
    # the segment before did see the unaligned resets and was smoothed inside itself
    assert np.abs(part["smoothed_dx"]).max() > 0.0
    # after the heading the smoother still beats the filter (truth at the epochs, 25-60 s)
    t = whole["t_s"]
    sel = (t > 25.0) & np.isfinite(t)
    idx = np.round(t[sel] * RATE_HZ).astype(int)

    def rms(sol):
        dn = (np.radians(sol["lat_deg"][sel]) - TRAJ.lat_rad[idx]) * 6.37e6
        de = (np.radians(sol["lon_deg"][sel]) - TRAJ.lon_rad[idx]) * 6.37e6 * math.cos(TRAJ.lat_rad[0])
        return np.sqrt(np.mean(dn ** 2 + de ** 2))

    assert rms(whole["smoothed"]) < rms(whole["forward"])


def test_a_reacquisition_reset_is_a_new_prior_for_its_block_in_the_smoother():
    """The fixes jump north at 40 s (a receiver's new solution): the gate rejects them and the
    re-acquisition resets the position to them.  A reset is a new prior for its block, so the
    smoothed solution before it must not depend on where the fixes after it put the position:
    jumps of 25 m and 40 m (after the reset the two runs differ by the 15 m offset alone) give the
    same smoothed solution before the reset.  Carried backwards, the reset's jump would move it
    by up to the 15 m."""
    n = int(60.0 * RATE_HZ)
    runs = {d: _smoothed_drive(32, n, shift_from_s=40.0, shift_north_m=d) for d in (25.0, 40.0)}
    for f, _ in runs.values():
        assert f.n_resets == 1
    a, b = runs[25.0][1], runs[40.0][1]
    t = a["t_s"]
    assert np.array_equal(t, b["t_s"])

    def north_east_m(sol, sel):
        lat = np.radians(sol["lat_deg"][sel])
        lon = np.radians(sol["lon_deg"][sel])
        return (lat - TRAJ.lat_rad[0]) * 6.37e6, (lon - TRAJ.lon_rad[0]) * 6.37e6 * math.cos(TRAJ.lat_rad[0])

    before = t < 40.0
    na, ea = north_east_m(a["smoothed"], before)
    nb, eb = north_east_m(b["smoothed"], before)
    assert np.hypot(na - nb, ea - eb).max() < 1e-3
    np.testing.assert_allclose(a["smoothed"]["sigma_pos_ned_m"][before], b["smoothed"]["sigma_pos_ned_m"][before],
                               rtol=1e-5)  # the 15 m of latitude in the Earth model
    # ... and it was smoothed (by the fixes before 40 s and the velocities after)
    assert np.abs(a["smoothed_dx"][before]).max() > 0.0
    # after the reset the smoothed solutions are on their moved fixes, 15 m apart
    after = t > 45.0
    na, _ = north_east_m(a["smoothed"], after)
    nb, _ = north_east_m(b["smoothed"], after)
    np.testing.assert_allclose(nb - na, 15.0, atol=0.01)
    idx = np.round(t[after] * RATE_HZ).astype(int)
    north_err = (np.radians(a["smoothed"]["lat_deg"][after]) - TRAJ.lat_rad[idx]) * 6.37e6
    assert abs(np.median(north_err) - 25.0) < 1.0


# ---------------------------------------------------------------------------
# host API
# ---------------------------------------------------------------------------
def test_snapshot_restore_reproduces_the_run():
    imu = Imu(14)
    f, _ = run(imu, t_end=50.0)
    snap = f.snapshot()
    i0 = int(round(f.t_s * RATE_HZ)) + 1

    def more():
        _predict(f, imu, i0, i0 + 200)
        assert f.update(NonHolonomic()).status == "ok"
        return f.state(), f.covariance(), f.t_s

    a = more()
    f.restore(snap)
    assert f.t_s == pytest.approx(50.0)
    b = more()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_snapshot_restore_with_the_smoother_replays_the_history():
    """A detour (predictions, constraints, a fix) undone by restore() leaves no trace in the smoothed
    solution: the epochs after the snapshot are rewritten by what follows, and the open epoch's
    correction sum is the snapshot's."""

    def go(detour):
        imu = Imu(24)
        f, _ = run(imu, filt=make_filter(smooth=True, smoother_interval_s=0.5, smoother_capacity=32), t_end=50.0)
        assert f.update(NonHolonomic()).status == "ok"  # a correction into the open epoch
        i0 = int(round(f.t_s * RATE_HZ)) + 1
        if detour:
            snap = f.snapshot()
            assert f.update(NonHolonomic(sigma_mps=0.05)).status == "ok"  # into the same open epoch
            _predict(f, imu, i0, i0 + 150)
            assert f.update(NonHolonomic()).status == "ok"
            assert f.update(_fix(i0 + 149, np.random.default_rng(1))).status == "ok"
            f.restore(snap)
        _predict(f, imu, i0, i0 + 200)
        assert f.update(NonHolonomic()).status == "ok"
        assert f.update(_fix(i0 + 199, np.random.default_rng(2))).status == "ok"
        return f.smooth()

    a, b = go(False), go(True)
    assert np.array_equal(a["t_s"], b["t_s"])
    assert np.array_equal(a["smoothed_dx"], b["smoothed_dx"])
    for part in ("forward", "smoothed"):
        for key, value in a[part].items():
            assert np.array_equal(value, b[part][key]), (part, key)


def test_predict_forms_trapezoidal_increments_from_the_rates():
    """predict(sample) integrates ``(omega_prev + omega) dt / 2`` (the first step after initialise:
    ``omega dt``) over ``dt = t - t_filter``: the increment kernel fed those increments agrees."""
    imu = Imu(19)
    g = make_filter()
    g.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], yaw_rad=TRAJ.yaw_rad[0])
    n = g.n
    nom = g.state()
    P = g.covariance().ravel().copy()
    phi = np.eye(n).ravel()
    work = np.zeros(k.work_size(n))
    for s in range(1, 300):
        assert g.predict(_sample(imu, s))
        dt = TRAJ.t_s[s] - TRAJ.t_s[s - 1]
        if s == 1:
            dth, dv = imu.gyro[s] * dt, imu.acc[s] * dt
        else:
            dth = (imu.gyro[s - 1] + imu.gyro[s]) * 0.5 * dt
            dv = (imu.acc[s - 1] + imu.acc[s]) * 0.5 * dt
        assert k.propagate_increments(nom, P, n, *dth, *dv, dt, g.prm, phi, 0, work) == 0
    a = g.state()
    assert np.allclose(a[:16], nom[:16], rtol=0, atol=1e-9)
    assert np.allclose(g.covariance().ravel(), P, rtol=1e-9, atol=1e-15)
    assert g.t_s == TRAJ.t_s[299]


def test_predict_refuses_bad_samples_and_counts_them():
    imu = Imu(18)
    f = make_filter()
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"])
    _predict(f, imu, 1, 11)
    before = f.snapshot()
    s = _sample(imu, 11)
    for bad in (dict(t_s=TRAJ.t_s[10]), dict(t_s=TRAJ.t_s[5]), dict(gyro_x_radps=math.nan),
                dict(acc_z_mps2=math.inf), dict(acc_y_mps2=None), dict(t_s=math.nan)):
        d = s.as_dict()
        d.update(bad)
        assert not f.predict(ImuSample(**d)), bad
    assert f.rejected == {"bad_dt": 2, "nonfinite_input": 4}
    after = f.snapshot()
    for x, y in zip(before[:5], after[:5]):
        assert np.array_equal(x, y, equal_nan=True)
    assert f.predict(s) and f.t_s == TRAJ.t_s[11]


def test_solution_record():
    imu = Imu(19)
    f, _ = run(imu, t_end=70.0)
    sol = f.solution()
    i = int(round(f.t_s * RATE_HZ))
    assert sol.t_s == pytest.approx(70.0)
    assert sol.lat_deg == pytest.approx(math.degrees(TRAJ.lat_rad[i]), abs=3e-5)  # ~3 m
    assert sol.lon_deg == pytest.approx(math.degrees(TRAJ.lon_rad[i]), abs=4e-5)
    assert sol.vel_north_mps == pytest.approx(TRAJ.vel_n[i, 0], abs=0.1)
    assert abs(wrap_pi(sol.yaw_rad - TRAJ.yaw_rad[i])) < deg_to_rad(0.5)
    assert 0.0 < sol.sigma_north_m < 3.0 and sol.source == "ins15"
    P = f.covariance()
    assert (sol.sigma_north_m, sol.sigma_east_m, sol.sigma_down_m) == pytest.approx(tuple(np.sqrt(np.diag(P)[:3])))
    assert (sol.roll_rad, sol.pitch_rad, sol.yaw_rad) == pytest.approx(f.attitude_rad(), abs=1e-15)
    assert sol.update is True and f.solution().update is False


def test_measurement_models_do_not_edit_the_filter_and_match_the_kernels():
    imu = Imu(15)
    f, _ = run(imu, t_end=60.0)
    before = (f.state(), f.covariance())
    i = int(round(f.t_s * RATE_HZ))
    for model in (_fix(i, imu.rng), _vel(i, imu.rng), NonHolonomic(), ZeroVelocity(), Odometer(5.0, 0.1),
                  ZeroAngularRate((0, 0, 0), 1e-3), AttitudeMeasurement(yaw_rad=0.3),
                  GnssVelocity((3.0, 4.0, None), (0.1, 0.1, 0.2))):
        z, H, R = model.zhr(f.state(), f.n)
        assert H.shape == (len(z), f.n) and R.shape == (len(z), len(z))
        assert np.all(np.isfinite(z)) and np.all(np.diag(R) > 0)
    assert np.array_equal(f.state(), before[0]) and np.array_equal(f.covariance(), before[1])
    # the wrapper passes its fields to the kernel unchanged
    model = GnssPosition(45.2001, 7.6002, 251.0, (1.0, 2.0, 3.0), lever_arm_b_m=(0.5, -0.2, -1.0))
    z, H, R = model.zhr(f.state(), f.n)
    zk, Hk, Rk = np.zeros(3), np.zeros(3 * f.n), np.zeros(9)
    assert meas.gnss_position(f.state(), f.n, math.radians(45.2001), math.radians(7.6002), 251.0, 1.0, 2.0, 3.0,
                              0.5, -0.2, -1.0, zk, Hk, Rk) == 3
    assert np.array_equal(z, zk) and np.array_equal(H.ravel(), Hk) and np.array_equal(R.ravel(), Rk)
    # a velocity without its down component is the full one's north and east rows
    full = GnssVelocity((3.0, 4.0, 0.0), (0.1, 0.1, 0.2), lever_arm_b_m=(0.5, -0.2, -1.0))
    hor = GnssVelocity((3.0, 4.0, None), (0.1, 0.1, 0.2), lever_arm_b_m=(0.5, -0.2, -1.0))
    zf, Hf, Rf = full.zhr(f.state(), f.n, imu.gyro[i])
    zh, Hh, Rh = hor.zhr(f.state(), f.n, imu.gyro[i])
    assert len(zh) == 2
    assert np.array_equal(zh, zf[:2]) and np.array_equal(Hh, Hf[:2]) and np.array_equal(Rh, Rf[:2, :2])


def _joseph(P, z, H, R):
    """The reference update in numpy: ``dx = K z``, ``P = (I - K H) P (I - K H)^T + K R K^T``."""
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    i_kh = np.eye(P.shape[0]) - K @ H
    return K @ z, i_kh @ P @ i_kh.T + K @ R @ K.T


def test_every_measurement_update_is_the_dense_joseph_update_injected():
    """Each measurement model through Ins15Filter.update equals the textbook error-state update in
    numpy (Joseph form) with the correction injected into the nominal state (Groves 14.1.1)."""
    imu = Imu(22)
    f, _ = run(imu, filt=make_filter(scale_factors=True), t_end=65.0)
    i = int(round(f.t_s * RATE_HZ))
    gyro = imu.gyro[i]
    c = _c_nb_true(i)
    lever = (0.5, -0.2, -1.0)
    models = [
        _fix(i, imu.rng, lever=lever, model_lever=lever),
        _vel(i, imu.rng, lever=lever, model_lever=lever),
        GnssVelocity((TRAJ.vel_n[i, 0] + 0.05, TRAJ.vel_n[i, 1] - 0.03, None), (0.1, 0.1, 0.3)),
        NonHolonomic(sigma_mps=(0.1, 0.2)),
        Odometer(TRAJ.speed_mps[i] + 0.02, 0.1),
        ZeroVelocity(50.0),  # moving: a loose one still goes through the gate
        ZeroAngularRate(imu.gyro_bias + c.T @ np.array(earth_rate_n(TRAJ.lat_rad[i])) + 0.5 * imu.gyro[i], 0.05),
        AttitudeMeasurement(TRAJ.roll_rad[i] + 0.002, TRAJ.pitch_rad[i] - 0.001, TRAJ.yaw_rad[i] + 0.003,
                            (0.01, 0.01, 0.02)),
        AttitudeMeasurement(yaw_rad=TRAJ.yaw_rad[i], sigmas_rad=0.02),
    ]
    snap = f.snapshot()
    for model in models:
        f.restore(snap)
        nom = f.state()
        P = f.covariance()
        z, H, R = model.zhr(nom, f.n, gyro)
        dx, P_ref = _joseph(P, z, H, R)
        res = f.update(model)
        assert res.status == "ok" and res.m == len(z), (type(model).__name__, res)
        np.testing.assert_allclose(f.covariance(), P_ref, rtol=0, atol=1e-9 * np.abs(P_ref).max(),
                                   err_msg=type(model).__name__)
        after = f.state()
        for name, off, noff in (("pos", k.POS, k.NOM_POS), ("vel", k.VEL, k.NOM_VEL), ("bg", k.BG, k.NOM_BG),
                                ("ba", k.BA, k.NOM_BA), ("sg", k.SG, k.NOM_SG), ("sa", k.SA, k.NOM_SA)):
            scale = max(np.abs(dx[off:off + 3]).max(), 1e-12)
            np.testing.assert_allclose(after[noff:noff + 3] - nom[noff:noff + 3], dx[off:off + 3], rtol=0,
                                       atol=1e-7 * scale + 1e-15, err_msg="%s %s" % (type(model).__name__, name))
        # C_after = exp(-[psi x]) C_before with psi the attitude correction
        psi = k.attitude_error(tuple(after[k.NOM_Q:k.NOM_Q + 4]), tuple(nom[k.NOM_Q:k.NOM_Q + 4]))
        np.testing.assert_allclose(psi, dx[k.ATT:k.ATT + 3], rtol=1e-6, atol=1e-15,
                                   err_msg=type(model).__name__)
        assert np.any(dx != 0.0)


@pytest.mark.parametrize("lever", [(0.0, 0.0, 0.0), (1.2, 0.4, -1.5)])
def test_a_gnss_fix_is_its_position_then_its_velocity_with_the_configured_defaults(lever):
    """A GnssFix (the record of one receiver cycle) is a GnssPosition then a GnssVelocity at the
    configured antenna lever arm, with the configured sigmas where the fix gives none."""
    imu = Imu(23)
    f, _ = run(imu, filt=make_filter(lever_arm_b_m=lever), t_end=62.0)
    i = int(round(f.t_s * RATE_HZ))
    cfg = f.config
    assert cfg.lever_arm_b_m == lever
    c = _c_nb_true(i)
    arm = c @ np.array(lever)
    lat, lon, h = geodetic_from_curvilinear_offset(arm[0] + 0.3, arm[1] - 0.2, arm[2] + 0.8, TRAJ.lat_rad[i],
                                                   TRAJ.lon_rad[i], TRAJ.alt_hae_m[i])
    fix_args = (math.degrees(lat), math.degrees(lon), h)
    v = _vel(i, np.random.default_rng(3), lever).vel_n_mps
    snap = f.snapshot()
    for vel in ((v[0] + 0.1, v[1] - 0.1, v[2] + 0.05), (v[0], v[1], None), (None, None, None)):
        f.restore(snap)
        res = f.update(GnssFix(*fix_args, vel))
        assert res.status == "ok" and res.m == 3
        one = (f.state(), f.covariance())
        f.restore(snap)
        assert f.update(GnssPosition(*fix_args, (cfg.sigma_horizontal_default_m, cfg.sigma_horizontal_default_m,
                                                 cfg.sigma_down_default_m), lever)).status == "ok"
        if vel[0] is not None:
            r = f.update(GnssVelocity(vel, (cfg.vel_sigma_default_mps,) * 3, lever))
            assert r.status == "ok" and r.m == (2 if vel[2] is None else 3)
        assert np.array_equal(one[0], f.state()) and np.array_equal(one[1], f.covariance()), vel
    # the schema's defaults: 4 m horizontally (the UERE at HDOP 1), 3 m down, 0.2 m/s
    assert (cfg.sigma_horizontal_default_m, cfg.sigma_down_default_m, cfg.vel_sigma_default_mps) == (4.0, 3.0, 0.2)
    # given sigmas are used as they are
    f.restore(snap)
    assert f.update(GnssFix(*fix_args, (None, None, None), sigma_pos_m=(1.0, 1.5, 2.0))).status == "ok"
    g = f.covariance()
    f.restore(snap)
    assert f.update(GnssPosition(*fix_args, (1.0, 1.5, 2.0), lever)).status == "ok"
    assert np.array_equal(g, f.covariance())


def test_attitude_measurement_pulls_the_heading_to_a_magnetometer_yaw():
    imu = Imu(16)
    f = make_filter()
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"])
    f.align_static(imu.acc[1:1500].mean(axis=0), imu.gyro[1:1500].mean(axis=0), n_samples=1500, rate_hz=RATE_HZ)
    yaw_true = TRAJ.yaw_rad[0]
    f.set_heading(yaw_true + deg_to_rad(8.0), deg_to_rad(10.0))
    assert f.heading_aligned
    assert math.sqrt(f.covariance()[8, 8]) == pytest.approx(deg_to_rad(10.0))
    for s in range(10):
        _predict(f, imu, 1 + s * 10, 11 + s * 10)
        res = f.update(AttitudeMeasurement(yaw_rad=yaw_true, sigmas_rad=deg_to_rad(1.0)))
        assert res.accepted
    assert abs(wrap_pi(f.attitude_rad()[2] - yaw_true)) < deg_to_rad(0.5)


def test_before_the_heading_vehicle_constraints_wait_and_a_yaw_measurement_sets_it():
    f = make_filter()
    f.initialise(0.0, START["lat_deg"], START["lon_deg"], START["alt_hae_m"])
    before = f.state()
    p_before = f.covariance()
    assert f.update(NonHolonomic()).status == "unaligned"
    assert f.update(Odometer(3.0, 0.1)).status == "unaligned"
    assert np.array_equal(f.state(), before) and np.array_equal(f.covariance(), p_before)
    assert f.rejected == {"unaligned": 2}
    res = f.update(AttitudeMeasurement(yaw_rad=1.2, sigmas_rad=deg_to_rad(3.0)))
    assert res.status == "heading_init" and f.heading_aligned
    assert f.attitude_rad()[2] == pytest.approx(1.2, abs=1e-12)
    assert math.sqrt(f.covariance()[8, 8]) == pytest.approx(deg_to_rad(3.0))
    assert f.update(NonHolonomic()).status == "ok"


def test_configuration_errors_name_the_setting():
    with pytest.raises(InsConfigError, match="missing accel_vrw_mps2_rthz"):
        ImuNoise(gyro_arw_radps_rthz=1e-4)
    # the schema owns the validation of the settings and names the key ...
    with pytest.raises(pydantic.ValidationError, match="gate_chi2_prob"):
        Ins15Settings(gate_chi2_prob=1.5)
    with pytest.raises(pydantic.ValidationError, match="reacquire_after"):
        Ins15Settings(reacquire_after=17)
    with pytest.raises(pydantic.ValidationError, match="covariance_interval_s"):
        Ins15Settings(covariance_interval_s=-0.1)
    # ... and a configuration record built by hand is still refused by the filter
    cfg = make_config()
    with pytest.raises(ValueError):
        Ins15Filter(dataclasses.replace(cfg, gate_chi2_prob=1.5))
    with pytest.raises(InsConfigError, match="reacquire_after"):
        Ins15Filter(dataclasses.replace(cfg, reacquire_after=17))
    with pytest.raises(InsConfigError, match="covariance_interval_s"):
        Ins15Filter(dataclasses.replace(cfg, covariance_interval_s=-0.1))
    with pytest.raises(InsConfigError, match="reanchor_m"):
        Ins15Filter(dataclasses.replace(cfg, reanchor_m=0.0))
    with pytest.raises(InsConfigError, match="Ins15Config.noise"):
        Ins15Filter(dataclasses.replace(cfg, noise={"gyro_arw_radps_rthz": 1e-4}))
    with pytest.raises(InsConfigError, match="Ins15Config"):
        Ins15Filter(_noise())
    with pytest.raises(MeasurementError, match="GnssPosition.sigma_ned_m"):
        GnssPosition(45.0, 7.0, 100.0, (1.0, -1.0, 1.0))
    with pytest.raises(MeasurementError, match="NonHolonomic.C_vb"):
        NonHolonomic(C_vb=np.ones((3, 3)))
    with pytest.raises(MeasurementError, match="GnssVelocity.vel_n_mps"):
        GnssVelocity((1.0, math.nan, 0.0), (0.1, 0.1, 0.1))
    sample = ImuSample(t_s=0.01, gyro_x_radps=0.0, gyro_y_radps=0.0, gyro_z_radps=0.0, acc_x_mps2=0.0,
                       acc_y_mps2=0.0, acc_z_mps2=-9.8)
    with pytest.raises(InsStateError, match="before initialise"):
        make_filter().predict(sample)
    with pytest.raises(InsStateError, match="before initialise"):
        make_filter().update(ZeroVelocity())
    f = make_filter()
    with pytest.raises(InsConfigError, match="initialise.lat_deg"):
        f.initialise(0.0, math.nan, 7.0, 100.0)
    with pytest.raises(InsConfigError, match="sigma_pos_m"):
        f.initialise(0.0, 45.0, 7.0, 100.0, sigma_pos_m=0.0)
    f.initialise(0.0, 45.0, 7.0, 100.0)
    with pytest.raises(InsConfigError, match="measurement model"):
        f.update((45.0, 7.0, 100.0))
    assert f.rejected == {}


def test_consumer_mems_preset_carries_the_target_densities():
    n = ImuNoise.consumer_mems()
    assert n.gyro_arw_radps_rthz == pytest.approx(0.0038 * math.pi / 180.0)
    assert n.accel_vrw_mps2_rthz == pytest.approx(70e-6 * 9.80665)
    m = n.replace(gyro_arw_radps_rthz=5 * n.gyro_arw_radps_rthz)
    assert m.gyro_arw_radps_rthz == pytest.approx(5 * n.gyro_arw_radps_rthz)
    assert m.accel_vrw_mps2_rthz == n.accel_vrw_mps2_rthz
    with pytest.raises(InsConfigError, match="no field"):
        n.replace(gyro_noise=1.0)


def test_the_schema_noise_keys_and_their_vehicle_defaults():
    """``[imu.filter.ins15]`` without noise keys: the car-drive figures (data sheet x40 gyro, x20
    accelerometer); each key replaces its figure, converted from the key's unit."""
    base = ImuNoise.consumer_mems()
    veh = vehicle_noise()
    assert veh.gyro_arw_radps_rthz == pytest.approx(40 * base.gyro_arw_radps_rthz, rel=1e-12)
    assert veh.accel_vrw_mps2_rthz == pytest.approx(20 * base.accel_vrw_mps2_rthz, rel=1e-12)
    assert {k_: v for k_, v in veh.as_dict().items() if "vrw" not in k_ and "arw" not in k_} == \
        {k_: v for k_, v in base.as_dict().items() if "vrw" not in k_ and "arw" not in k_}
    assert ins15_config(Ins15Settings()).noise.as_dict() == veh.as_dict()
    n = ins15_config(Ins15Settings(gyro_arw_degps_rthz=0.0038, accel_vrw_ug_rthz=70.0,
                                   gyro_bias_instability_degph=5.0, accel_bias_instability_ug=100.0,
                                   bias_tau_s=500.0, gyro_bias_sigma0_degps=0.3, accel_bias_sigma0_mg=10.0)).noise
    assert n.gyro_arw_radps_rthz == pytest.approx(0.0038 * math.pi / 180.0, rel=1e-12)
    assert n.accel_vrw_mps2_rthz == pytest.approx(70e-6 * 9.80665, rel=1e-12)
    assert n.gyro_bias_instability_radps == pytest.approx(5.0 * math.pi / 180.0 / 3600.0, rel=1e-12)
    assert n.accel_bias_instability_mps2 == pytest.approx(100e-6 * 9.80665, rel=1e-12)
    assert n.gyro_bias_tau_s == n.accel_bias_tau_s == 500.0
    assert n.gyro_bias_sigma0_radps == pytest.approx(0.3 * math.pi / 180.0, rel=1e-12)
    assert n.accel_bias_sigma0_mps2 == pytest.approx(10e-3 * 9.80665, rel=1e-12)
    # the filter's process noise is those figures
    f = Ins15Filter(ins15_config(Ins15Settings(gyro_arw_degps_rthz=0.0038)))
    assert f.prm[k.PRM_GYRO_ARW] == n.gyro_arw_radps_rthz
    assert f.prm[k.PRM_ACC_VRW] == veh.accel_vrw_mps2_rthz


def test_noise_from_a_simulator_error_model():
    m = ImuErrorModel(gyro_noise_density_radps_rthz=1e-4, accel_noise_density_mps2_rthz=2e-3,
                      gyro_bias_radps=3e-3, accel_bias_mps2=0.04, gyro_bias_instability_radps=4e-5,
                      accel_bias_instability_mps2=3e-4, bias_correlation_time_s=250.0, gyro_scale_factor=0.01,
                      accel_scale_factor=0.0)
    n = ImuNoise.from_error_model(m)
    assert (n.gyro_arw_radps_rthz, n.accel_vrw_mps2_rthz) == (1e-4, 2e-3)
    assert (n.gyro_bias_instability_radps, n.accel_bias_instability_mps2) == (4e-5, 3e-4)
    assert n.gyro_bias_tau_s == n.accel_bias_tau_s == 250.0
    # the turn-on sigma covers the turn-on bias and the in-run one
    assert n.gyro_bias_sigma0_radps == pytest.approx(math.hypot(3e-3, 4e-5), rel=1e-15)
    assert n.accel_bias_sigma0_mps2 == pytest.approx(math.hypot(0.04, 3e-4), rel=1e-15)
    assert n.gyro_scale_sigma0 == 0.01 and n.accel_scale_sigma0 == 1e-6  # floored: the state stays observable
