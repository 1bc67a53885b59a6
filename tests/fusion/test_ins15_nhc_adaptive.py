"""core/engine_ins15.py and the scenario keys: the adaptive NHC sigma (``nhc_rate_sigma_m``, ``nhc_accel_sigma_s``).

The sigma function against its formula; the loop's inputs to it (the constraint interval's mean rate and
specific force, bias-corrected, in vehicle axes, the forward acceleration through the attitude) against a
numpy rotation; then a simulated drive whose body slips sideways in proportion to its lateral acceleration
and pitches with its forward acceleration by a known law (the slip angle ``beta = c_lat a_lat``, the dive
``alpha = c_fwd a_x``; the IMU's measurements the simulator's exact truth rotated by those angles, rates
plus their own rates, as ``tests/fusion/test_ins15_nhc_gm_drive.py`` does), run through the loop
(:class:`hybridnav.fusion.runners.Ins15Runner`) with a GNSS outage over the manoeuvres: the white NHC of the
base sigma against the adaptive one whose coefficients follow from the law as the drive's benchmark
(``benchmarks/drive_nhc_regressors.py``) takes them from data; the reference is the truth.  The
off-switch: the keys at zero, or with the NHC off, are the filter without them, bit for bit.
"""

import math

import numpy as np
import pydantic
import pytest

from hybridnav.core import engine_ins15 as ei
from hybridnav.core import ins15 as k
from hybridnav.core.constants import STANDARD_GRAVITY_MPS2, deg_to_rad, rad_to_deg
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.core.rotation import dcm_from_euler, quat_from_dcm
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
    ROW_LAT,
    ROW_LON,
    ROW_SIG,
    ROW_T,
    USE_INIT,
    USE_UPDATE,
)
from hybridnav.fusion.runners import Ins15Runner
from hybridnav.scenario import Ins15Settings, ins15_config
from hybridnav.sim.trajectory import build_trajectory

RATE_HZ = 100.0
NHC_DT_S = 0.1  # the constraint interval
START = {"lat_deg": 45.2, "lon_deg": 7.6, "alt_hae_m": 250.0, "heading_deg": 30.0, "speed_mps": 10.0}
SEGMENTS = [{"kind": "straight", "duration_s": 30.0}]
for _i in range(3):
    _s = 1 if _i % 2 else -1
    SEGMENTS += [{"kind": "turn", "angle_deg": 90.0 * _s, "radius_m": 40.0},
                 {"kind": "accelerate", "speed_mps": 13.0, "accel_mps2": 1.0},
                 {"kind": "straight", "duration_s": 3.0},
                 {"kind": "turn", "angle_deg": -60.0 * _s, "radius_m": 60.0},
                 {"kind": "accelerate", "speed_mps": 10.0, "accel_mps2": 1.0}]
SEGMENTS += [{"kind": "straight", "duration_s": 20.0}]
TRAJ = build_trajectory(START, SEGMENTS, rate_hz=RATE_HZ)
N = len(TRAJ.t_s)
OUTAGE = (30.0, TRAJ.t_s[-1] - 15.0)  # 77 s over every manoeuvre
C_LAT_RAD_PER_MPS2 = 0.01  # slip angle per m/s^2 of lateral acceleration: 0.37 m/s sideways at most
C_FWD_RAD_PER_MPS2 = 0.01  # dive per m/s^2 of forward acceleration: 0.13 m/s vertical at most
WHITE_MPS = 0.05
GYRO_ARW_DEGPS_RTHZ = 0.01
ACC_VRW_UG_RTHZ = 200.0


def test_the_sigma_is_its_formula():
    s_lat, s_vert = ei.nhc_adaptive_sigmas(0.3, 0.2, 2.0, 1.5, 0.25, -0.1, 0.04, 1.2)
    assert s_lat == pytest.approx(math.sqrt(0.3 ** 2 + (2.0 * 0.1) ** 2), rel=1e-15)
    assert s_vert == pytest.approx(math.sqrt(0.2 ** 2 + (1.5 * 0.04) ** 2 + (0.25 * 1.2) ** 2), rel=1e-15)
    # the coefficients at zero: the white sigmas exactly, whatever the motion
    assert ei.nhc_adaptive_sigmas(0.3, 0.2, 0.0, 0.0, 0.0, 0.5, -0.3, 2.0) == (0.3, 0.2)
    # at rest the white sigmas exactly, whatever the coefficients
    assert ei.nhc_adaptive_sigmas(0.3, 0.2, 2.0, 1.5, 0.25, 0.0, 0.0, 0.0) == (0.3, 0.2)


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("n_state", [15, 21])
def test_the_loop_takes_the_interval_means_in_vehicle_axes(n_state):
    """``_nhc_sigmas`` on a body pitched 5 deg up and rolled 3 deg, accelerating at 1.5 m/s^2 along the
    vehicle's x and turning, its IMU mounted 20 deg in yaw from the vehicle (``c_vb``), with nominal
    biases (and scale factors): the rates and the forward acceleration it uses are the vehicle's."""
    g = 9.80665
    c_nb = np.array(dcm_from_euler(deg_to_rad(3.0), deg_to_rad(5.0), deg_to_rad(40.0))).reshape(3, 3)
    c_vb = _rz(deg_to_rad(20.0)).T  # vehicle from body
    w_v = np.array([0.01, -0.03, 0.2])  # roll, pitch, yaw rate in vehicle axes [rad/s]
    a_v = np.array([1.5, 0.4, -0.2])  # acceleration in vehicle axes [m/s^2]
    f_b = c_vb.T @ a_v - c_nb.T @ np.array([0.0, 0.0, g])  # f = a - g
    w_b = c_vb.T @ w_v
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_dcm(tuple(c_nb.ravel()))
    bg, ba = np.array([0.01, -0.02, 0.005]), np.array([0.1, -0.05, 0.2])
    sg = np.array([0.01, -0.02, 0.03]) if n_state == 21 else np.zeros(3)
    sa = np.array([-0.01, 0.02, 0.01]) if n_state == 21 else np.zeros(3)
    nom[k.NOM_BG:k.NOM_BG + 3], nom[k.NOM_BA:k.NOM_BA + 3] = bg, ba
    if n_state == 21:
        nom[k.NOM_SG:k.NOM_SG + 3], nom[k.NOM_SA:k.NOM_SA + 3] = sg, sa
    st = np.zeros(ei.ES_SIZE)
    scatter = np.random.default_rng(3).normal(0.0, 0.01, (10, 6))
    for d in scatter - scatter.mean(axis=0):  # ten raw samples scattered about the interval's mean
        ei._nhc_accumulate(st, *(w_b * (1.0 + sg) + bg + d[:3]), *(f_b * (1.0 + sa) + ba + d[3:]))
    cfg = np.zeros(ei.CF_SIZE)
    cfg[ei.CF_GRAVITY] = g
    cfg[ei.CF_NHC_LATERAL], cfg[ei.CF_NHC_VERTICAL] = 0.3, 0.2
    cfg[ei.CF_NHC_RATE_K:ei.CF_NHC_RATE_K + 2] = (2.0, 1.5)
    cfg[ei.CF_NHC_ACCEL_K] = 0.25
    s_lat, s_vert = ei._nhc_sigmas(cfg, st, nom, n_state, c_vb.ravel())
    assert s_lat == pytest.approx(math.hypot(0.3, 2.0 * w_v[2]), rel=1e-9)
    assert s_vert == pytest.approx(math.sqrt(0.2 ** 2 + (1.5 * w_v[1]) ** 2 + (0.25 * a_v[0]) ** 2), rel=1e-9)
    # a new interval starts empty: the white sigmas until a sample comes in
    ei._nhc_reset(st)
    assert ei._nhc_sigmas(cfg, st, nom, n_state, c_vb.ravel()) == (0.3, 0.2)


def test_the_keys_are_validated_naming_the_field():
    for bad in ([-1.0, 0.0], [0.0, math.inf], [1.0], [1.0, 2.0, 3.0]):
        with pytest.raises(pydantic.ValidationError, match="nhc_rate_sigma_m"):
            Ins15Settings(nhc_rate_sigma_m=bad)
    for bad in (-0.1, math.nan):
        with pytest.raises(pydantic.ValidationError, match="nhc_accel_sigma_s"):
            Ins15Settings(nhc_accel_sigma_s=bad)
    cfg = ins15_config(Ins15Settings(nhc_rate_sigma_m=[2.0, 1.5], nhc_accel_sigma_s=0.25))
    assert cfg.nhc_rate_sigma_m == (2.0, 1.5) and cfg.nhc_accel_sigma_s == 0.25
    assert ins15_config(Ins15Settings()).nhc_rate_sigma_m == (0.0, 0.0)


class SlipDrive:
    """The body rotated by ``R = Rz(beta) Ry(alpha)`` from the route's frame, ``beta = c_lat v omega_z`` and
    ``alpha = c_fwd dv/dt`` (module docstring): its rates ``R^T omega + (R^T dR/dt)``, specific force
    ``R^T f`` and the NHC point's (the IMU's) true velocity ``C_nb'^T v_n``."""

    def __init__(self):
        dt = 1.0 / RATE_HZ
        self.a_lat_mps2 = TRAJ.speed_mps * TRAJ.omega_ib_b[:, 2]
        self.a_fwd_mps2 = np.gradient(TRAJ.speed_mps, dt)
        beta = C_LAT_RAD_PER_MPS2 * self.a_lat_mps2
        alpha = C_FWD_RAD_PER_MPS2 * self.a_fwd_mps2
        d_beta, d_alpha = np.gradient(beta, dt), np.gradient(alpha, dt)
        self.omega_b = np.zeros((N, 3))
        self.f_b = np.zeros((N, 3))
        self.v_b = np.zeros((N, 3))
        for i in range(N):
            r = _rz(beta[i]) @ _ry(alpha[i])
            c_nb = np.array(dcm_from_euler(TRAJ.roll_rad[i], TRAJ.pitch_rad[i], TRAJ.yaw_rad[i])).reshape(3, 3) @ r
            self.omega_b[i] = r.T @ TRAJ.omega_ib_b[i] + (-math.sin(alpha[i]) * d_beta[i], d_alpha[i],
                                                          math.cos(alpha[i]) * d_beta[i])
            self.f_b[i] = r.T @ TRAJ.f_b[i]
            self.v_b[i] = c_nb.T @ TRAJ.vel_n[i]

    def rows(self, seed):
        """IMU rows (biased, noisy) and 1 Hz GNSS fixes outside the outage (0.5 m, 0.05 m/s)."""
        rng = np.random.default_rng(seed)
        imu = np.full((N, IM_SIZE), math.nan)
        imu[:, IM_T] = TRAJ.t_s
        imu[:, IM_GYRO:IM_GYRO + 3] = (self.omega_b + rng.normal(0.0, deg_to_rad(0.05), 3)
                                       + rng.normal(0.0, deg_to_rad(GYRO_ARW_DEGPS_RTHZ) * math.sqrt(RATE_HZ), (N, 3)))
        imu[:, IM_ACC:IM_ACC + 3] = (self.f_b + rng.normal(0.0, 0.01, 3) + rng.normal(
            0.0, ACC_VRW_UG_RTHZ * 1e-6 * STANDARD_GRAVITY_MPS2 * math.sqrt(RATE_HZ), (N, 3)))
        imu[:, IM_EULER:IM_EULER + 3] = math.nan
        imu[:, IM_SPEED] = math.nan
        imu[:, IM_STALE] = 0.0
        fixes = []
        for i in range(0, N, int(RATE_HZ)):
            if OUTAGE[0] <= TRAJ.t_s[i] < OUTAGE[1]:
                continue
            o = np.full(FX_SIZE, math.nan)
            lat, lon, h = geodetic_from_curvilinear_offset(*rng.normal(0.0, 0.5, 3), TRAJ.lat_rad[i], TRAJ.lon_rad[i],
                                                           TRAJ.alt_hae_m[i])
            o[FX_T], o[FX_USE] = TRAJ.t_s[i], USE_INIT | USE_UPDATE
            o[FX_LAT], o[FX_LON], o[FX_ALT] = rad_to_deg(lat), rad_to_deg(lon), h
            o[FX_VEL:FX_VEL + 3] = TRAJ.vel_n[i] + rng.normal(0.0, 0.05, 3)
            o[FX_SIG:FX_SIG + 3] = 0.5
            o[FX_SIGV:FX_SIGV + 3] = 0.05
            fixes.append(o)
        return imu, np.array(fixes)


def _settings(**keys):
    return ins15_config(Ins15Settings(gyro_arw_degps_rthz=GYRO_ARW_DEGPS_RTHZ, accel_vrw_ug_rthz=ACC_VRW_UG_RTHZ,
                                      gyro_bias_sigma0_degps=0.1, accel_bias_sigma0_mg=2.0, zupt=False, zaru=False,
                                      nhc_sigma_mps=WHITE_MPS, **keys))


def _run(config, imu, fix):
    r = Ins15Runner("sim-ins15", "sim", config, "ned", RATE_HZ, 0.0)
    r.add_fixes(fix)
    return r, r.run(imu)


def _outage_errors(rows):
    """North, east error and their sigmas on the NHC grid inside the outage."""
    t = rows[:, ROW_T]
    on = (t >= OUTAGE[0]) & (t < OUTAGE[1]) & (np.abs(t * 10.0 - np.round(t * 10.0)) < 1e-6)
    i = np.searchsorted(TRAJ.t_s, t[on] - 1e-9)
    lat, lon = deg_to_rad(rows[on, ROW_LAT]), deg_to_rad(rows[on, ROW_LON])
    dn = (lat - TRAJ.lat_rad[i]) * 6378137.0
    de = (lon - TRAJ.lon_rad[i]) * 6378137.0 * np.cos(lat)
    return dn, de, rows[on, ROW_SIG], rows[on, ROW_SIG + 1]


def _one_over_e_lag_s(x):
    """The first lag where the autocorrelation of ``x`` (on the NHC grid, mean removed) falls below 1/e."""
    x = x[::int(RATE_HZ * NHC_DT_S)] - x.mean()
    s2 = np.mean(x * x)
    for lag in range(1, len(x)):
        if np.mean(x[:-lag] * x[lag:]) / s2 < math.exp(-1.0):
            return lag * NHC_DT_S
    return math.inf


def test_the_adaptive_nhc_bridges_a_slip_that_follows_the_motion_honestly():
    """The adaptive coefficients from the law as the benchmark takes them from data: the violation's slope on
    the regressor (``c_lat v^2`` per rad/s of yaw rate, ``c_fwd v`` per m/s^2 of forward acceleration, at the
    cruising 10 m/s), as a white sigma at the NHC's rate (times ``sqrt(2 tau / dt)``, ``tau`` the regressor's
    1/e lag: the violation is correlated as its regressor).  The white NHC of the same base sigma is
    over-confident in the turns and drifts; the adaptive one is not (measured on 4 seeds: NEES 42 / 0.62, RMS
    14 m / 1.1 m)."""
    d = SlipDrive()
    v = START["speed_mps"]
    moving = TRAJ.speed_mps > 1.0
    # the law holds: the IMU's lateral and vertical velocity are the slope times the regressor
    assert np.allclose(d.v_b[moving, 1], -C_LAT_RAD_PER_MPS2 * TRAJ.speed_mps[moving] ** 2
                       * TRAJ.omega_ib_b[moving, 2], atol=2e-3)
    assert np.allclose(d.v_b[moving, 2], C_FWD_RAD_PER_MPS2 * TRAJ.speed_mps[moving] * d.a_fwd_mps2[moving],
                       atol=2e-3)
    k_yaw_m = C_LAT_RAD_PER_MPS2 * v * v * math.sqrt(2.0 * _one_over_e_lag_s(TRAJ.omega_ib_b[:, 2]) / NHC_DT_S)
    k_fwd_s = C_FWD_RAD_PER_MPS2 * v * math.sqrt(2.0 * _one_over_e_lag_s(d.a_fwd_mps2) / NHC_DT_S)
    stats = {"white": [], "adaptive": []}
    for seed in range(1, 5):
        imu, fix = d.rows(seed)
        for name, config in (("white", _settings()),
                             ("adaptive", _settings(nhc_rate_sigma_m=[k_yaw_m, 0.0], nhc_accel_sigma_s=k_fwd_s))):
            runner, rows = _run(config, imu, fix)
            dn, de, sn, se = _outage_errors(rows)
            assert len(dn) > 700
            st = runner.stats()
            stats[name].append((np.mean((dn / sn) ** 2 + (de / se) ** 2), np.sqrt(np.mean(dn ** 2 + de ** 2)),
                                st["nhc_updates"], st["constraint_rejections"]))
    white = np.mean(stats["white"], axis=0)
    adaptive = np.mean(stats["adaptive"], axis=0)
    # the chi-square gate refuses a third of the white NHC's updates, in the turns (measured 423 of 1,223 on
    # seed 1); the adaptive one's sigma takes the slip in
    assert white[3] > 0.25 * (white[2] + white[3]) and adaptive[3] < 0.05 * (adaptive[2] + adaptive[3])
    # the white NHC at 0.05 m/s takes a slip of up to 0.37 m/s as information: over-confident, far off
    assert white[0] > 10.0 and white[1] > 8.0
    # the adaptive one: its error inside its own sigma (2 degrees of freedom; not over-confident, somewhat
    # pessimistic: a Gauss-Markov's white equivalent for a violation that changes sign turn by turn), and
    # far smaller than the white NHC's
    assert 0.3 < adaptive[0] < 2.5
    assert adaptive[1] < 0.2 * white[1]


def test_off_is_the_filter_without_the_keys_bit_for_bit():
    d = SlipDrive()
    imu, fix = d.rows(7)
    base, rows = _run(_settings(), imu, fix)
    zero, rows_zero = _run(_settings(nhc_rate_sigma_m=[0.0, 0.0], nhc_accel_sigma_s=0.0), imu, fix)
    assert np.array_equal(rows, rows_zero, equal_nan=True)
    assert np.array_equal(base.filter.nom, zero.filter.nom) and np.array_equal(base.filter.P, zero.filter.P)
    # on, with nothing that uses it (the NHC off): the filter without it
    no_nhc, rows_no_nhc = _run(_settings(nhc=False), imu, fix)
    on_no_nhc, rows_on = _run(_settings(nhc=False, nhc_rate_sigma_m=[2.0, 1.5], nhc_accel_sigma_s=0.3), imu, fix)
    assert np.array_equal(rows_no_nhc, rows_on, equal_nan=True)
    assert np.array_equal(no_nhc.filter.P, on_no_nhc.filter.P)
    # on: another run
    on, _rows = _run(_settings(nhc_rate_sigma_m=[2.0, 1.5], nhc_accel_sigma_s=0.3), imu, fix)
    assert not np.array_equal(on.filter.P, base.filter.P)


def test_the_innovation_mean_test_against_its_formula():
    """``_nhc_mean_test``: the exponential means of the innovations and of ``S = h P h' + R`` (numpy here),
    and ``R`` gaining ``N m^2 - S`` once they have their weight, only where that is positive."""
    n = 15
    rng = np.random.default_rng(11)
    a_mat = rng.normal(0.0, 0.1, (n, n))
    P = (a_mat @ a_mat.T + 0.01 * np.eye(n)).ravel()
    H = np.zeros(2 * n)
    H[3:9] = rng.normal(0.0, 1.0, 6)
    H[n + 3:n + 9] = rng.normal(0.0, 1.0, 6)
    h = H.reshape(2, n)
    p = P.reshape(n, n)
    r_white = np.array([0.04, 0.01])
    alpha = 0.02
    cfg = np.zeros(ei.CF_SIZE)
    cfg[ei.CF_NHC_INNOV_ALPHA] = alpha
    st = np.zeros(ei.ES_SIZE)
    n_eff = (2.0 - alpha) / alpha
    s_true = np.array([h[r] @ p @ h[r] for r in range(2)]) + r_white
    w = 0.0
    m = np.zeros(2)
    s_mean = np.zeros(2)
    bias = np.array([0.3, 0.0])  # lateral: a bias far beyond sqrt(S / N); vertical: white innovations
    for step in range(400):
        z = bias + rng.normal(0.0, 1.0, 2) * np.sqrt(s_true)
        R = np.array([r_white[0], 0.0, 0.0, r_white[1]])
        ei._nhc_mean_test(cfg, st, P, n, z, H, R)
        w = (1.0 - alpha) * w + alpha
        m = (1.0 - alpha) * m + alpha * z
        s_mean = (1.0 - alpha) * s_mean + alpha * s_true
        excess = n_eff * (m / w) ** 2 - s_mean / w
        expect = r_white + np.where((w >= 0.95) & (excess > 0.0), excess, 0.0)
        assert R[0] == pytest.approx(expect[0], rel=1e-9) and R[3] == pytest.approx(expect[1], rel=1e-9)
        assert R[1] == R[2] == 0.0
    # the bias is found: the lateral R is the white sigma of the bias over the window, the vertical one untouched
    # in most steps (white innovations pass the mean test but for chance)
    assert R[0] > r_white[0] + 0.25 * n_eff * bias[0] ** 2
    assert R[3] < r_white[1] + 3.0 * s_true[1]
