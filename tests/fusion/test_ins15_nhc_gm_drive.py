"""fusion/ins.py and the scenario keys: the NHC's violation as Gauss-Markov states on simulated drives.

A simulated drive whose NHC is violated by a known correlated process: the body (the IMU) pitches
and yaws against the direction of travel by angles that are first-order Gauss-Markov processes
(seeded here, smoothed over 0.3 s to be differentiable, none at rest), as a car on its suspension
and its tyres' slip angle, so the NHC point's true vertical and lateral body-frame velocity are
``v sin(alpha)`` and ``-v cos(alpha) sin(beta)``, correlated over seconds.  The IMU's
measurements are the simulator's exact truth rotated by those angles (rates plus their own
rates).  The reference is the truth itself: the position error in a GNSS outage bridged by the
NHC and its NEES against the filter's own covariance.  The off-switch: without the keys the
filter is the 15-state one; with the states and nothing that measures them (NHC off) the INS
part is the 15-state filter's bit for bit.
"""

import dataclasses
import math

import numpy as np
import pydantic
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core.rotation import dcm_from_euler, quat_from_dcm
from hybridnav.fusion.ins import InsConfigError, filter_settings, n_state
from hybridnav.fusion.measurements import NonHolonomic
from hybridnav.scenario import Ins15Settings, ins15_config
from hybridnav.sim.trajectory import build_trajectory

from sim_drive_helpers import (RATE_HZ, START, WAIT_S, gnss_update, imu_sample, make_filter, noisy_imu,
                               start_at_rest)

SPEED_MPS = 10.0
SEGMENTS = [{"kind": "wait", "duration_s": WAIT_S}, {"kind": "accelerate", "speed_mps": SPEED_MPS, "accel_mps2": 1.0}]
for _i in range(4):
    SEGMENTS += [{"kind": "straight", "duration_s": 15.0},
                 {"kind": "turn", "angle_deg": 60.0 * (1 if _i % 2 else -1), "radius_m": 80.0},
                 {"kind": "climb", "height_m": 4.0 * (1 if _i % 2 else -1), "length_m": 150.0}]
TRAJ = build_trajectory(START, SEGMENTS, rate_hz=RATE_HZ)
OUTAGE = (TRAJ.t_s[-1] - 60.0, TRAJ.t_s[-1] - 5.0)
SIG_POS = 0.5
SIG_VEL = 0.05
#: the violation: the body's slip (yaw) and pitch against the direction of travel (Gauss-Markov) [rad], [s]
SLIP_SIGMA_RAD = (0.004, 0.012)  # lateral 0.04 m/s, vertical 0.12 m/s at 10 m/s
SLIP_TAU_S = (2.0, 6.0)
SMOOTH_S = 0.3
VIOLATION_SIGMA_MPS = tuple(SPEED_MPS * s for s in SLIP_SIGMA_RAD)
WHITE_MPS = 0.02


def _gauss_markov(rng, sigma, tau_s, n, dt_s):
    """A first-order Gauss-Markov series, then a first-order low-pass of ``SMOOTH_S`` (forward and
    backward: no lag) so that it has a rate."""
    e = math.exp(-dt_s / tau_s)
    x = np.zeros(n)
    x[0] = rng.normal(0.0, sigma)
    w = rng.normal(0.0, sigma * math.sqrt(1.0 - e * e), n)
    for i in range(1, n):
        x[i] = e * x[i - 1] + w[i]
    a = math.exp(-dt_s / SMOOTH_S)
    for _pass in range(2):
        for i in range(1, n):
            x[i] = a * x[i - 1] + (1.0 - a) * x[i]
        x = x[::-1].copy()
    return x


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Drive:
    """The body rotated by ``R = Rz(beta) Ry(alpha)`` from the route's frame (``C_nb' = C_nb R``): its
    true attitude, rates ``R^T omega + (R^T dR/dt)``, specific force ``R^T f`` and the NHC point's
    velocity ``R^T (v, 0, 0)``; the measurements biased and noisy; one seed."""

    def __init__(self, seed):
        rng = np.random.default_rng(seed)
        n = len(TRAJ.t_s)
        dt = 1.0 / RATE_HZ
        # none at rest (the static alignment levels a body at rest), full from the cruising speed on
        ramp = np.clip(TRAJ.speed_mps / SPEED_MPS, 0.0, 1.0)
        self.beta_rad = ramp * _gauss_markov(rng, SLIP_SIGMA_RAD[0], SLIP_TAU_S[0], n, dt)
        self.alpha_rad = ramp * _gauss_markov(rng, SLIP_SIGMA_RAD[1], SLIP_TAU_S[1], n, dt)
        d_alpha = np.gradient(self.alpha_rad, dt)
        d_beta = np.gradient(self.beta_rad, dt)
        self.q_true = np.zeros((n, 4))
        omega = np.zeros((n, 3))
        f_b = np.zeros((n, 3))
        self.v_b = np.zeros((n, 3))
        for i in range(n):
            ca, sa = math.cos(self.alpha_rad[i]), math.sin(self.alpha_rad[i])
            r = _rz(self.beta_rad[i]) @ _ry(self.alpha_rad[i])
            c_nb = np.array(dcm_from_euler(TRAJ.roll_rad[i], TRAJ.pitch_rad[i], TRAJ.yaw_rad[i])).reshape(3, 3) @ r
            self.q_true[i] = quat_from_dcm(tuple(c_nb.ravel()))
            # the body rate of R: Ry^T (0, 0, dbeta) + (0, dalpha, 0)
            omega[i] = r.T @ TRAJ.omega_ib_b[i] + (-sa * d_beta[i], d_alpha[i], ca * d_beta[i])
            f_b[i] = r.T @ TRAJ.f_b[i]
            self.v_b[i] = c_nb.T @ TRAJ.vel_n[i]
        self.gyro, self.acc = noisy_imu(rng, omega, f_b)


def _sample(d, s):
    return imu_sample(TRAJ.t_s[s], d.gyro[s], d.acc[s])


def drive(f, d, nhc_sigma_mps, nhc=True):
    """Static alignment, GNSS position and velocity at 1 Hz outside the outage, the NHC at 10 Hz while
    moving; returns per 0.1 s in the outage the NED position error and its
    covariance, and the time of each record."""
    rng = np.random.default_rng(99)
    start_at_rest(f, d.gyro, d.acc, 0.5)
    err, cov, t_rec = [], [], []
    for i in range(1, len(TRAJ.t_s)):
        assert f.predict(_sample(d, i))
        if i % 10:
            continue
        t = TRAJ.t_s[i]
        out = OUTAGE[0] <= t < OUTAGE[1]
        if nhc and TRAJ.speed_mps[i] > 1.0:
            f.update(NonHolonomic(sigma_mps=nhc_sigma_mps))
        if i % 100 == 0 and not out and t > WAIT_S * 0.8:
            gnss_update(f, rng, TRAJ, i, SIG_POS, SIG_VEL)
        if out:
            e = f.error_vs_truth(TRAJ.lat_rad[i], TRAJ.lon_rad[i], TRAJ.alt_hae_m[i], TRAJ.vel_n[i], d.q_true[i])
            err.append(e[:3])
            cov.append(f.covariance()[:3, :3])
            t_rec.append(t)
    return np.array(err), np.array(cov), np.array(t_rec)


def _nees(err, cov, axes):
    return np.array([e[axes] @ np.linalg.solve(c[np.ix_(axes, axes)], e[axes]) for e, c in zip(err, cov)])


def test_gm_states_bridge_a_correlated_nhc_violation_honestly():
    """Over seeded drives, the outage's position error and its NEES: the white NHC (its sigma the
    violation's whole standard deviation, in quadrature with the white part) against the
    Gauss-Markov states of the violation's sigma and correlation time (the white part 0.02 m/s)."""
    white_sigma = tuple(math.hypot(s, WHITE_MPS) for s in VIOLATION_SIGMA_MPS)
    res = {"white": [], "gm": []}
    for seed in range(1, 9):
        d = Drive(seed)
        res["white"].append(drive(make_filter(), d, white_sigma))
        res["gm"].append(drive(make_filter(nhc_correlation_s=list(SLIP_TAU_S), nhc_gm_sigma_mps=list(
            VIOLATION_SIGMA_MPS)), d, WHITE_MPS))
    stats = {}
    for name, runs in res.items():
        err = np.concatenate([r[0] for r in runs])
        cov = np.concatenate([r[1] for r in runs])
        stats[name] = {"rms_h": np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2)),
                       "rms_d": np.sqrt(np.mean(err[:, 2] ** 2)),
                       "nees_h": _nees(err, cov, [0, 1]).mean(), "nees_d": _nees(err, cov, [2]).mean()}
    white, gm = stats["white"], stats["gm"]
    # the white NHC averages a correlated violation as if independent: over-confident, in height most
    # (measured: NEES 52 vertical, 13 horizontal; RMS 2.1 m and 6.5 m)
    assert white["nees_d"] > 10.0 and white["nees_h"] > 5.0
    # the Gauss-Markov states know what the violation does: their NEES is honest (1 and 2 degrees of
    # freedom; the mean of 8 outages of 55 s, each correlated in time; measured 0.64 and 2.3) and the
    # errors smaller (measured RMS 0.50 m and 3.3 m)
    assert 0.3 < gm["nees_d"] < 2.0
    assert 1.0 < gm["nees_h"] < 3.5
    assert gm["rms_d"] < 0.5 * white["rms_d"]
    assert gm["rms_h"] < 0.75 * white["rms_h"]


def test_the_rts_smoother_runs_over_the_gm_states():
    d = Drive(5)
    f = make_filter(nhc_correlation_s=list(SLIP_TAU_S), nhc_gm_sigma_mps=list(VIOLATION_SIGMA_MPS), smooth=True)
    assert f.n == 17
    drive(f, d, WHITE_MPS)
    out = f.smooth()
    assert out["smoothed_dx"].shape[1] == 17
    t = out["t_s"]
    moving = (t > WAIT_S + 15.0) & ((t < OUTAGE[0]) | (t > OUTAGE[1]))
    # with GNSS on both sides the smoothed vertical state follows the true vertical velocity of the NHC
    # point (v sin(alpha))
    i_truth = np.searchsorted(TRAJ.t_s, t[moving] - 1e-9)
    nom = f.history.arrays["nom"][:len(t) * k.NOM_SIZE].reshape(len(t), k.NOM_SIZE)[moving].copy()
    for r, dx in zip(nom, out["smoothed_dx"][moving]):
        k.inject_error(r, dx, f.n)
    vertical = nom[:, k.NOM_NHC_GM + 1]
    truth = d.v_b[i_truth, 2]
    assert np.corrcoef(vertical, truth)[0, 1] > 0.8


def test_off_by_default_and_bit_identical_when_nothing_measures_the_states():
    d = Drive(6)
    off = make_filter()
    assert off.n == 15 and not off.prm[k.PRM_NHC_GM_SIGMA:k.PRM_SIZE].any()
    e_off, c_off, _ = drive(off, d, 0.1, nhc=False)
    on = make_filter(nhc_correlation_s=[2.0, 6.0], nhc_gm_sigma_mps=[0.04, 0.12])
    assert on.n == 17
    e_on, c_on, _ = drive(on, d, 0.1, nhc=False)
    assert np.array_equal(e_on, e_off) and np.array_equal(c_on, c_off)
    assert np.array_equal(on.nom[:k.NOM_NHC_GM], off.nom[:k.NOM_NHC_GM])
    assert np.array_equal(on.covariance()[:15, :15], off.covariance())
    sf = make_filter(scale_factors=True, nhc_correlation_s=[2.0, 6.0], nhc_gm_sigma_mps=[0.04, 0.12])
    assert sf.n == 23


def test_the_keys_are_validated_naming_the_field():
    with pytest.raises(pydantic.ValidationError, match="nhc_gm_sigma_mps"):
        Ins15Settings(nhc_correlation_s=[2.0, 6.0])
    with pytest.raises(pydantic.ValidationError, match="nhc_correlation_s"):
        Ins15Settings(nhc_gm_sigma_mps=[0.1, 0.1])
    with pytest.raises(pydantic.ValidationError, match="nhc_correlation_s"):
        Ins15Settings(nhc_correlation_s=[2.0, -1.0], nhc_gm_sigma_mps=[0.1, 0.1])
    with pytest.raises(pydantic.ValidationError, match="nhc_gm_sigma_mps"):
        Ins15Settings(nhc_correlation_s=[2.0, 1.0], nhc_gm_sigma_mps=[0.1])
    cfg = ins15_config(Ins15Settings(nhc_correlation_s=[2.0, 6.0], nhc_gm_sigma_mps=[0.04, 0.12]))
    assert n_state(cfg) == 17
    _fcfg, prm, _gate = filter_settings(cfg)
    assert prm[k.PRM_NHC_GM_TAU:k.PRM_NHC_GM_TAU + 2].tolist() == [2.0, 6.0]
    assert prm[k.PRM_NHC_GM_SIGMA:k.PRM_NHC_GM_SIGMA + 2].tolist() == [0.04, 0.12]
    with pytest.raises(InsConfigError, match="nhc_gm_sigma_mps"):
        filter_settings(dataclasses.replace(cfg, nhc_gm_sigma_mps=None))
