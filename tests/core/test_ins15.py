"""core/ins15.py: strapdown mechanisation against exact truth, and the error-state transition.

References: the simulator's truth (sim/trajectory.py, inverse mechanisation of an analytic
route), an analytic coning motion integrated here by Gauss-Legendre quadrature,
finite differences of the mechanisation itself for the error-state Jacobian, one dense numpy
reference of the covariance step written here from the documented error model (the full ``F``
as a matrix, ``Phi = I + F dt``, ``P = Phi P Phi^T + Q dt``: each step, over 10,000 steps, and
over the covariance interval's gathered steps, ``Phi = I + sum F dt``, ``Q T``), the per-step
propagation for the interval 0 (bit for bit), and the float64 run for the float32
specialisation (bounds from float32's unit roundoff).
"""

import math

import numpy as np
import pytest

from hybridnav.core import _jit
from hybridnav.core import ins15 as k
from hybridnav.core.constants import (
    WGS84_A_M,
    WGS84_E2,
    WGS84_F,
    WGS84_GAMMA_E_MPS2,
    WGS84_K_SOMIGLIANA,
    WGS84_M,
    WGS84_OMEGA_IE_RADPS,
)
from hybridnav.core.earth import earth_rate_n, normal_gravity
from hybridnav.core.frames import curvilinear_offset_from_geodetic
from hybridnav.core.rotation import dcm_from_euler, dcm_from_quat, quat_from_dcm, quat_from_euler, quat_multiply
from hybridnav.sim.trajectory import build_trajectory

START = {"lat_deg": 45.0, "lon_deg": 10.0, "alt_hae_m": 100.0, "heading_deg": 30.0}
TURNY = [
    {"kind": "accelerate", "speed_mps": 15.0, "accel_mps2": 1.5},
    {"kind": "turn", "angle_deg": 90.0, "radius_m": 30.0},
    {"kind": "straight", "length_m": 100.0},
    {"kind": "turn", "angle_deg": -180.0, "radius_m": 20.0},
    {"kind": "climb", "height_m": 5.0, "length_m": 100.0},
    {"kind": "turn", "angle_deg": 270.0, "radius_m": 40.0},
    {"kind": "accelerate", "speed_mps": 8.0, "accel_mps2": 1.0},
    {"kind": "turn", "angle_deg": -360.0, "radius_m": 15.0},
    {"kind": "straight", "duration_s": 10.0},
    {"kind": "stop", "decel_mps2": 2.0},
]


def _nominal_at(tr, i):
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (tr.lat_rad[i], tr.lon_rad[i], tr.alt_hae_m[i])
    nom[k.NOM_VEL:k.NOM_VEL + 3] = tr.vel_n[i]
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(tr.roll_rad[i], tr.pitch_rad[i], tr.yaw_rad[i])
    nom[k.NOM_PREV_RATE:k.NOM_PREV_RATE + 3] = tr.omega_ib_b[i]
    nom[k.NOM_PREV_RATE + 3:k.NOM_PREV_RATE + 6] = tr.f_b[i]
    nom[k.NOM_HAVE_PREV_RATE] = 1.0
    return nom


def _free_inertial(tr, n=15):
    """Run the mechanisation from the truth's first sample over all samples; return nom and errors."""
    nom = _nominal_at(tr, 0)
    P = np.eye(n).ravel() * 1e-4
    prm = np.zeros(k.PRM_SIZE)
    work = np.zeros(k.work_size(n))
    phi = np.eye(n).ravel()
    dt = np.concatenate([[0.0], np.diff(tr.t_s)])
    st, kk = k.propagate_rates_batch(nom, P, n, tr.omega_ib_b, tr.f_b, dt, 1, len(tr.t_s), prm, phi, 0, work)
    assert st == k.STATUS_OK and kk == len(tr.t_s)
    pos_true = curvilinear_offset_from_geodetic(tr.lat_rad[-1], tr.lon_rad[-1], tr.alt_hae_m[-1],
                                                *nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3])
    q_true = quat_from_euler(tr.roll_rad[-1], tr.pitch_rad[-1], tr.yaw_rad[-1])
    return (nom, np.array(pos_true) - nom[0:3], tr.vel_n[-1] - nom[3:6],
            np.array(k.attitude_error(q_true, tuple(nom[k.NOM_Q:k.NOM_Q + 4]))))


def test_stationary_100s_at_45deg_stays_within_a_millimetre():
    tr = build_trajectory(START, [{"kind": "wait", "duration_s": 100.0}], rate_hz=100.0)
    nom, dp, dv, dpsi = _free_inertial(tr)
    # the requirement is millimetres; the exact-data result is nanometres (Earth rate and gravity
    # cancel exactly in the mechanisation), so the bound is kept tight to catch regressions
    assert np.max(np.abs(dp)) < 1e-5
    assert np.max(np.abs(dv)) < 1e-7
    assert np.max(np.abs(dpsi)) < 1e-9


def test_turn_rich_route_noise_free_small_errors_and_second_order():
    tr100 = build_trajectory(START, TURNY, rate_hz=100.0)
    assert tr100.t_s[-1] > 80.0
    _, dp100, dv100, dpsi100 = _free_inertial(tr100)
    # over ~80 s of turns up to 57 deg/s (15 m radius at 8 m/s, 1.5 turns), free inertial on exact data
    assert np.linalg.norm(dp100) < 0.1
    assert np.linalg.norm(dv100) < 2e-3
    assert np.max(np.abs(dpsi100)) < 1e-7
    tr200 = build_trajectory(START, TURNY, rate_hz=200.0)
    _, dp200, _, _ = _free_inertial(tr200)
    # halving dt divides the error by ~4 (second-order increments and integration)
    assert np.linalg.norm(dp200) < np.linalg.norm(dp100) / 3.0


def _coning_truth(t, cone_rate, beta):
    """C_nb(t) = Rz(W t) Rx(beta) Rz(-W t) (a classic coning motion)."""
    def rz(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    cb, sb = math.cos(beta), math.sin(beta)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cb, -sb], [0.0, sb, cb]])
    return rz(cone_rate * t) @ rx @ rz(-cone_rate * t)


def test_coning_motion_against_the_analytic_attitude():
    """Analytic coning: omega_nb_b = W (C^T e_z - e_z); increments by 8-point Gauss-Legendre quadrature."""
    deg = math.pi / 180.0
    lat = 45.0 * deg
    h = 0.0
    cone_rate = 2.0 * math.pi * 2.0  # 2 Hz coning
    beta = 2.0 * deg
    rate = 100.0
    dt = 1.0 / rate
    steps = 1000
    w_ie = np.array(earth_rate_n(lat))
    g_n = np.array([0.0, 0.0, normal_gravity(lat, h)])
    xg, wg = np.polynomial.legendre.leggauss(8)
    ez = np.array([0.0, 0.0, 1.0])

    def rates(t):
        c = _coning_truth(t, cone_rate, beta)
        omega_nb_b = cone_rate * (c.T @ ez - ez)
        return omega_nb_b + c.T @ w_ie, c.T @ (-g_n)  # stationary: f_n = -g_n

    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (lat, 0.3, h)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_dcm(tuple(_coning_truth(0.0, cone_rate, beta).ravel()))
    q_plain = np.array(nom[k.NOM_Q:k.NOM_Q + 4])  # uncorrected reference integration (test-local)
    n = 15
    P = np.eye(n).ravel()
    prm = np.zeros(k.PRM_SIZE)
    work = np.zeros(k.work_size(n))
    phi = np.eye(n).ravel()
    for s in range(steps):
        t0 = s * dt
        dth = np.zeros(3)
        dv = np.zeros(3)
        for x, w in zip(xg, wg):
            om, f = rates(t0 + 0.5 * dt * (x + 1.0))
            dth += 0.5 * dt * w * om
            dv += 0.5 * dt * w * f
        assert k.propagate_increments(nom, P, n, *dth, *dv, dt, prm, phi, 0, work) == k.STATUS_OK
        # the same increments without coning correction: q <- q(-w_ie dt) q q(dtheta)
        qn = k.quat_from_rotation_vector(*(-w_ie * dt))
        q_plain = np.array(quat_multiply(quat_multiply(qn, tuple(q_plain)), k.quat_from_rotation_vector(*dth)))
    q_true = quat_from_dcm(tuple(_coning_truth(steps * dt, cone_rate, beta).ravel()))
    err = np.linalg.norm(k.attitude_error(q_true, tuple(nom[k.NOM_Q:k.NOM_Q + 4])))
    err_plain = np.linalg.norm(k.attitude_error(q_true, tuple(q_plain)))
    assert err < 2e-6
    assert err < err_plain / 20.0  # the coning correction removes the pseudo-coning drift
    # sculling: the vehicle stays put (velocity within 1 mm/s after 10 s of coning)
    assert np.max(np.abs(nom[k.NOM_VEL:k.NOM_VEL + 3])) < 1e-3


def _state_diff(nom_a, nom_b, n):
    """Error state a - b (a = 'true', b = 'estimated') in the package convention."""
    d = np.zeros(n)
    d[k.POS:k.POS + 3] = nom_a[k.NOM_POS:k.NOM_POS + 3] - nom_b[k.NOM_POS:k.NOM_POS + 3]
    d[k.VEL:k.VEL + 3] = nom_a[k.NOM_VEL:k.NOM_VEL + 3] - nom_b[k.NOM_VEL:k.NOM_VEL + 3]
    d[k.ATT:k.ATT + 3] = k.attitude_error(tuple(nom_a[k.NOM_Q:k.NOM_Q + 4]), tuple(nom_b[k.NOM_Q:k.NOM_Q + 4]))
    d[k.BG:k.BG + 3] = nom_a[k.NOM_BG:k.NOM_BG + 3] - nom_b[k.NOM_BG:k.NOM_BG + 3]
    d[k.BA:k.BA + 3] = nom_a[k.NOM_BA:k.NOM_BA + 3] - nom_b[k.NOM_BA:k.NOM_BA + 3]
    if n == 21:
        d[k.SG:k.SG + 3] = nom_a[k.NOM_SG:k.NOM_SG + 3] - nom_b[k.NOM_SG:k.NOM_SG + 3]
        d[k.SA:k.SA + 3] = nom_a[k.NOM_SA:k.NOM_SA + 3] - nom_b[k.NOM_SA:k.NOM_SA + 3]
    return d


@pytest.mark.parametrize("n", [15, 21])
def test_transition_matrix_matches_finite_differences_of_the_mechanisation(n):
    """Phi accumulated over 2 s of a turn predicts how a perturbed nominal state diverges."""
    tr = build_trajectory(START, TURNY, rate_hz=100.0)
    i0 = int(np.searchsorted(tr.t_s, 14.0))  # inside the first turn, at speed
    i1 = i0 + 200
    nom0 = _nominal_at(tr, i0)
    nom0[k.NOM_BG:k.NOM_BG + 3] = (1e-3, -2e-3, 5e-4)
    nom0[k.NOM_BA:k.NOM_BA + 3] = (0.05, -0.02, 0.03)
    if n == 21:
        nom0[k.NOM_SG:k.NOM_SG + 3] = (0.01, -0.005, 0.02)
        nom0[k.NOM_SA:k.NOM_SA + 3] = (-0.01, 0.004, 0.006)
    prm = np.zeros(k.PRM_SIZE)
    # random-walk biases (tau = 0): the nominal bias is held, and so is the error
    prm[k.PRM_BG_SIGMA] = 1e-5
    prm[k.PRM_BA_SIGMA] = 1e-4
    work = np.zeros(k.work_size(n))
    dt = np.concatenate([[0.0], np.diff(tr.t_s)])

    def run(nom, acc_phi):
        P = np.eye(n).ravel()
        phi = np.eye(n).ravel()
        st, _ = k.propagate_rates_batch(nom, P, n, tr.omega_ib_b, tr.f_b, dt, i0 + 1, i1, prm, phi, acc_phi, work)
        assert st == k.STATUS_OK
        return phi.reshape(n, n)

    base = nom0.copy()
    phi = run(base, 1)
    scales = np.array([1.0] * 3 + [0.1] * 3 + [1e-3] * 3 + [1e-4] * 3 + [1e-2] * 3 + [1e-3] * (n - 15))
    rng = np.random.default_rng(3)
    for trial in range(3):
        delta = rng.normal(size=n) * scales
        pert = nom0.copy()
        k.inject_error(pert, delta, n)  # 'true' state = estimate + delta
        d0 = _state_diff(pert, nom0, n)
        run(pert, 0)
        d1 = _state_diff(pert, base, n)
        pred = phi @ d0
        # first-order model: the residual is small compared with the propagated error
        for blk in (k.POS, k.VEL, k.ATT):
            err = np.linalg.norm(d1[blk:blk + 3] - pred[blk:blk + 3])
            assert err < 0.02 * np.linalg.norm(d1[blk:blk + 3]) + 1e-9, (trial, blk, d1[blk:blk + 3], pred[blk:blk + 3])
        assert np.allclose(d1[k.BG:], pred[k.BG:], rtol=1e-9, atol=1e-15)


def test_level_from_accel_recovers_roll_pitch_and_tilts_by_bias_over_g():
    g = 9.80665
    for roll, pitch, yaw in [(0.1, -0.2, 1.0), (-0.5, 0.3, -2.0), (0.0, 0.0, 0.0)]:
        c = np.array(dcm_from_euler(roll, pitch, yaw)).reshape(3, 3)
        f_b = c.T @ np.array([0.0, 0.0, -g])
        r, p = k.level_from_accel(*f_b)
        assert abs(r - roll) < 1e-12 and abs(p - pitch) < 1e-12
    # level IMU with a y-bias b: roll error ~ -b/g; x-bias: pitch error ~ b/g
    b = 0.02
    r, p = k.level_from_accel(0.0, b, -g)
    assert abs(r - (-b / g)) < 1e-6 and abs(p) < 1e-15
    r, p = k.level_from_accel(b, 0.0, -g)
    assert abs(p - b / g) < 1e-6


def test_inject_error_and_attitude_error_are_inverse_and_follow_the_sign_convention():
    q = quat_from_euler(0.2, -0.1, 2.5)
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_Q:k.NOM_Q + 4] = q
    psi = np.array([1e-3, -2e-3, 3e-3])
    dx = np.zeros(15)
    dx[k.ATT:k.ATT + 3] = psi
    dx[k.POS] = 1.5
    dx[k.BA + 2] = 0.01
    k.inject_error(nom, dx, 15)
    c_est = np.array(dcm_from_quat(q)).reshape(3, 3)
    c_new = np.array(dcm_from_quat(tuple(nom[k.NOM_Q:k.NOM_Q + 4]))).reshape(3, 3)
    skew = np.array([[0, -psi[2], psi[1]], [psi[2], 0, -psi[0]], [-psi[1], psi[0], 0]])
    # C_true = (I - [psi x]) C_est to first order
    assert np.max(np.abs(c_new - (np.eye(3) - skew) @ c_est)) < 1e-5
    back = k.attitude_error(tuple(nom[k.NOM_Q:k.NOM_Q + 4]), q)
    assert np.allclose(back, psi, atol=1e-12)
    assert nom[k.NOM_POS] == 1.5 and nom[k.NOM_BA + 2] == 0.01


def test_bad_input_leaves_the_state_untouched():
    n = 15
    tr = build_trajectory(START, [{"kind": "wait", "duration_s": 1.0}], rate_hz=100.0)
    nom = _nominal_at(tr, 0)
    P = np.eye(n).ravel()
    prm = np.zeros(k.PRM_SIZE)
    work = np.zeros(k.work_size(n))
    phi = np.eye(n).ravel()
    nom0, P0 = nom.copy(), P.copy()
    assert k.propagate_rates(nom, P, n, math.nan, 0, 0, 0, 0, -9.8, 0.01, prm, phi, 0, work) == k.STATUS_NONFINITE_INPUT
    assert k.propagate_rates(nom, P, n, 0, 0, 0, 0, 0, -9.8, 0.0, prm, phi, 0, work) == k.STATUS_BAD_DT
    assert k.propagate_rates(nom, P, 19, 0, 0, 0, 0, 0, -9.8, 0.01, prm, phi, 0, work) == k.STATUS_BAD_SIZE
    assert np.array_equal(nom, nom0) and np.array_equal(P, P0)


def test_process_noise_grows_the_covariance_as_documented():
    """Static, level: attitude variance grows by ARW^2 t, velocity by VRW^2 t (+ the tilt coupling)."""
    n = 15
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (0.7, 0.1, 0.0)
    nom[k.NOM_Q] = 1.0
    g = normal_gravity(0.7, 0.0)
    prm = np.zeros(k.PRM_SIZE)
    arw = 1e-3
    vrw = 1e-2
    prm[k.PRM_GYRO_ARW] = arw
    prm[k.PRM_ACC_VRW] = vrw
    work = np.zeros(k.work_size(n))
    phi = np.eye(n).ravel()
    w = np.array(earth_rate_n(0.7))
    dt = 0.01
    T = 10.0

    def run(prm):
        P = np.zeros(n * n)
        nn = nom.copy()
        for _ in range(int(T / dt)):
            assert k.propagate_rates(nn, P, n, *w, 0.0, 0.0, -g, dt, prm, phi, 0, work) == k.STATUS_OK
        return P.reshape(n, n)

    Pm = run(prm)
    assert Pm[k.ATT + 2, k.ATT + 2] == pytest.approx(arw ** 2 * T, rel=1e-3)
    # north velocity: VRW^2 T + g^2 ARW^2 T^3 / 3 (tilt random walk through gravity)
    assert Pm[k.VEL, k.VEL] == pytest.approx(vrw ** 2 * T + g ** 2 * arw ** 2 * T ** 3 / 3.0, rel=0.02)
    # Gauss-Markov bias: sigma^2 (1 - exp(-2T/tau)) (first-order discretisation: within 1 %)
    prm[:] = 0.0
    prm[k.PRM_BG_SIGMA] = 1e-4
    prm[k.PRM_BG_TAU] = 50.0
    Pm = run(prm)
    assert Pm[k.BG, k.BG] == pytest.approx(1e-8 * (1.0 - math.exp(-2.0 * T / 50.0)), rel=0.01)
    prm[k.PRM_BG_TAU] = 5000.0
    Pm = run(prm)
    # and it integrates into the attitude: sigma^2 q T^3 / 3 for T << tau, q = 2 sigma^2 / tau
    assert Pm[k.ATT + 2, k.ATT + 2] == pytest.approx(2e-8 / 5000.0 * T ** 3 / 3.0, rel=0.01)


def test_bias_variance_above_the_in_run_one_holds_unobserved_below_it_relaxes_as_gauss_markov():
    """A Gauss-Markov bias error's variance (module docstring, "Process noise"), static and level
    with nothing measured: from the turn-on sigma (above the in-run stationary sigma) it holds, as a
    turn-on bias is a constant (it decayed with the in-run tau before 2026-12-24: a consumer IMU's
    13 mg turn-on sigma fell to 5 mg in 100 s unobserved, docs/results.md "Heading alignment");
    from below the stationary sigma it relaxes to it as the Gauss-Markov's
    ``sigma^2 + (P0 - sigma^2) exp(-2T/tau)`` (first order: within 1 %)."""
    n = 15
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (0.7, 0.1, 0.0)
    nom[k.NOM_Q] = 1.0
    g = normal_gravity(0.7, 0.0)
    w = np.array(earth_rate_n(0.7))
    prm = np.zeros(k.PRM_SIZE)
    sigma, tau, T, dt = 1e-2, 100.0, 100.0, 0.01
    prm[k.PRM_BA_SIGMA] = sigma
    prm[k.PRM_BA_TAU] = tau
    prm[k.PRM_BG_SIGMA] = 1e-4
    prm[k.PRM_BG_TAU] = tau
    work = np.zeros(k.work_size(n))
    phi = np.eye(n).ravel()
    for p0_ba, p0_bg in ((0.13 ** 2, 0.017 ** 2), (0.003 ** 2, 3e-5 ** 2)):
        P = np.zeros(n * n)
        for i in range(3):
            P[(k.BA + i) * n + k.BA + i] = p0_ba
            P[(k.BG + i) * n + k.BG + i] = p0_bg
        for _ in range(int(T / dt)):
            assert k.propagate_rates(nom, P, n, *w, 0.0, 0.0, -g, dt, prm, phi, 0, work) == k.STATUS_OK
        Pm = P.reshape(n, n)
        for b, p0, s in ((k.BA, p0_ba, sigma), (k.BG, p0_bg, 1e-4)):
            expected = p0 if p0 > s * s else s * s + (p0 - s * s) * math.exp(-2.0 * T / tau)
            for i in range(3):
                assert Pm[b + i, b + i] == pytest.approx(expected, rel=0.01)


# ---------------------------------------------------------------------------
# covariance propagation: the block-structured Phi P Phi^T against one dense numpy reference,
# the covariance interval (gathered steps, flush_covariance), float32 buffers
# ---------------------------------------------------------------------------
def _weaving_drive(n_samples, seed=5, dtype=np.float64):
    """Noisy IMU rates of a weaving, speeding-up car at 100 Hz: every entry of F is non-zero."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_samples) * 0.01
    gyro = rng.normal(0.0, 1e-3, (n_samples, 3))
    gyro[:, 2] += 0.15 * np.sin(2.0 * np.pi * t / 20.0)
    acc = rng.normal(0.0, 0.03, (n_samples, 3))
    acc[:, 0] += 0.3 * np.sin(2.0 * np.pi * t / 60.0)
    acc[:, 1] += 1.5 * np.sin(2.0 * np.pi * t / 20.0)
    acc[:, 2] -= 9.806
    return gyro.astype(dtype), acc.astype(dtype), np.full(n_samples, 0.01, dtype=dtype)


def _moving_filter(n, tau_s, seed=1, interval_s=0.0):
    """Nominal state with biases (and scale factors), a dense random covariance and noise parameters
    (the covariance propagated every ``interval_s``; 0: every step)."""
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (0.785, 0.133, 250.0)
    nom[k.NOM_VEL:k.NOM_VEL + 3] = (12.0, 2.0, -0.1)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(0.05, -0.03, 0.7)
    nom[k.NOM_BG:k.NOM_BG + 3] = (1e-4, -2e-4, 5e-5)
    nom[k.NOM_BA:k.NOM_BA + 3] = (0.01, -0.02, 0.03)
    if n == 21:
        nom[k.NOM_SG:k.NOM_SG + 3] = (1e-3, -2e-3, 5e-4)
        nom[k.NOM_SA:k.NOM_SA + 3] = (-1e-3, 4e-4, 6e-4)
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n)) * 0.1
    P = (a @ a.T + 1e-3 * np.eye(n)).ravel()  # dense: every block of P Phi^T is exercised
    prm = np.zeros(k.PRM_SIZE)
    prm[k.PRM_GYRO_ARW] = 1e-3
    prm[k.PRM_ACC_VRW] = 1e-2
    prm[k.PRM_BG_SIGMA] = 1e-5
    prm[k.PRM_BG_TAU] = tau_s
    prm[k.PRM_BA_SIGMA] = 1e-3
    prm[k.PRM_BA_TAU] = tau_s
    prm[k.PRM_SG_RW] = 1e-6
    prm[k.PRM_SA_RW] = 2e-6
    prm[k.PRM_COV_INTERVAL] = interval_s
    return nom, P, prm


def _dcm_textbook(q):
    """C_nb of q = (w, x, y, z), Groves 2013 section 2.2.3, written with 2.0 * (...)."""
    w, x, y, z = q
    return np.array([
        [w * w + x * x - y * y - z * z, 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), w * w - x * x + y * y - z * z, 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ])


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _dense_f_and_q(nom, n, dtheta, dv, dt, prm, p_diag):
    """The full ``F`` (n x n) and the diagonal of the white-noise PSD ``Q`` of one step, written out
    densely from the documented error model (the one dense reference of the covariance step);
    ``p_diag`` is the diagonal of the covariance the step propagates (a Gauss-Markov bias's PSD is
    ``2 max(sigma^2, P_bb) / tau``: the variance above the stationary one, the turn-on bias's, holds).

    ``propagate_increments``' docstring (Groves 2013 eqs. 14.63-14.64 in the package sign
    convention), with the Earth model written here: WGS84 radii (Groves eqs. 2.105-2.106),
    Earth rate (eq. 2.123), transport rate (eq. 5.44), the derivative of the TR8350.2 normal
    gravity with height (analytic), all at the start of the step.
    """
    a = WGS84_A_M
    e2 = WGS84_E2

    def radii(lat):
        w2 = 1.0 - e2 * math.sin(lat) ** 2
        return a * (1.0 - e2) / w2 ** 1.5, a / math.sqrt(w2)

    lat0, _, h0 = nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3]
    rn0, re0 = radii(lat0)
    lat = lat0 + nom[k.NOM_POS] / (rn0 + h0)
    h = h0 - nom[k.NOM_POS + 2]
    rn, re = radii(lat)
    vn, ve, _ = nom[k.NOM_VEL:k.NOM_VEL + 3]
    w_ie = WGS84_OMEGA_IE_RADPS * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    w_en = np.array([ve / (re + h), -vn / (rn + h), -ve * math.tan(lat) / (re + h)])
    s2 = math.sin(lat) ** 2
    g0 = WGS84_GAMMA_E_MPS2 * (1.0 + WGS84_K_SOMIGLIANA * s2) / math.sqrt(1.0 - e2 * s2)
    dg_ddown = g0 * (2.0 / a * (1.0 + WGS84_F + WGS84_M - 2.0 * WGS84_F * s2) - 6.0 * h / a ** 2)
    sg = nom[k.NOM_SG:k.NOM_SG + 3] if n == 21 else np.zeros(3)
    sa = nom[k.NOM_SA:k.NOM_SA + 3] if n == 21 else np.zeros(3)
    omega_b = (np.asarray(dtheta) - nom[k.NOM_BG:k.NOM_BG + 3] * dt) / (1.0 + sg) / dt
    f_b = (np.asarray(dv) - nom[k.NOM_BA:k.NOM_BA + 3] * dt) / (1.0 + sa) / dt
    c = _dcm_textbook(nom[k.NOM_Q:k.NOM_Q + 4])
    F = np.zeros((n, n))
    p, v, t, bg, ba = (slice(s, s + 3) for s in (k.POS, k.VEL, k.ATT, k.BG, k.BA))
    F[p, v] = np.diag([(rn0 + h0) / (rn + h), (re0 + h0) * math.cos(lat0) / ((re + h) * math.cos(lat)), 1.0])
    F[v, t] = _skew(c @ f_b)
    F[v, v] = -_skew(2.0 * w_ie + w_en)
    F[k.VEL + 2, k.POS + 2] = dg_ddown
    F[v, ba] = -c
    F[t, t] = -_skew(w_ie + w_en)
    F[k.ATT, k.VEL + 1] = 1.0 / (re + h)
    F[k.ATT + 1, k.VEL] = -1.0 / (rn + h)
    F[k.ATT + 2, k.VEL + 1] = -math.tan(lat) / (re + h)
    F[t, bg] = c
    if n == 21:
        F[v, k.SA:k.SA + 3] = -c @ np.diag(f_b)
        F[t, k.SG:k.SG + 3] = c @ np.diag(omega_b)
    gyro_arw, acc_vrw, bg_sigma, bg_tau, ba_sigma, ba_tau, sg_rw, sa_rw = (
        prm[i] for i in (k.PRM_GYRO_ARW, k.PRM_ACC_VRW, k.PRM_BG_SIGMA, k.PRM_BG_TAU, k.PRM_BA_SIGMA, k.PRM_BA_TAU,
                         k.PRM_SG_RW, k.PRM_SA_RW))
    q = np.zeros(n)
    q[t] = gyro_arw ** 2
    q[v] = acc_vrw ** 2
    if bg_tau > 0.0:
        F[bg, bg] = -np.eye(3) / bg_tau
        q[bg] = 2.0 * np.maximum(bg_sigma ** 2, p_diag[bg]) / bg_tau
    else:
        q[bg] = bg_sigma ** 2
    if ba_tau > 0.0:
        F[ba, ba] = -np.eye(3) / ba_tau
        q[ba] = 2.0 * np.maximum(ba_sigma ** 2, p_diag[ba]) / ba_tau
    else:
        q[ba] = ba_sigma ** 2
    if n == 21:
        q[k.SG:k.SG + 3] = sg_rw ** 2
        q[k.SA:k.SA + 3] = sa_rw ** 2
    return F, q


def _dense_phi_and_q(nom, n, dtheta, dv, dt, prm, p_diag):
    """``Phi = I + F dt`` and ``Q dt`` of one step (:func:`_dense_f_and_q`)."""
    F, q = _dense_f_and_q(nom, n, dtheta, dv, dt, prm, p_diag)
    return np.eye(n) + F * dt, np.diag(q * dt)


class _DenseCovariance:
    """The dense reference of the covariance propagation with a covariance interval (0: every step).

    Each step adds its ``F dt`` to the sum and ``dt`` to ``T`` (the documented rule: the interval's
    ``F dt`` is the sum of its steps', first order in ``dt``); at the step nearest the interval
    (``T >= interval - dt / 2``: IMU times jitter by their rounding) or at :meth:`flush`,
    ``Phi = I + sum F dt``, ``P = Phi P Phi^T + Q T`` and ``Phi_acc = Phi Phi_acc``.
    ``step`` takes the nominal state *before* the step (that of the kernel's run: the nominal state
    does not depend on the covariance, only the covariance on it).
    """

    def __init__(self, P, n, prm, phi=None):
        self.n = n
        self.prm = prm
        self.P = np.array(P, dtype=float).reshape(n, n)
        self.phi = np.eye(n) if phi is None else np.array(phi, dtype=float).reshape(n, n)
        self.f_dt = np.zeros((n, n))
        self.nom_last = None
        self.step_last = None
        self.T = 0.0
        self.n_propagations = 0

    def step(self, nom_before, dtheta, dv, dt):
        F, _q = _dense_f_and_q(nom_before, self.n, dtheta, dv, dt, self.prm, np.diag(self.P))
        self.f_dt = self.f_dt + F * dt
        self.nom_last = nom_before
        self.step_last = (dtheta, dv, dt)
        self.T = self.T + dt
        if self.T >= self.prm[k.PRM_COV_INTERVAL] - 0.5 * dt:
            self.flush()

    def flush(self):
        if not self.T > 0.0:
            return
        phi = np.eye(self.n) + self.f_dt
        # the PSD: constant but for the biases', which read P at the propagation
        _F, q = _dense_f_and_q(self.nom_last, self.n, *self.step_last, self.prm, np.diag(self.P))
        self.P = phi @ self.P @ phi.T + np.diag(q * self.T)
        self.phi = phi @ self.phi
        self.f_dt = np.zeros((self.n, self.n))
        self.T = 0.0
        self.n_propagations += 1


@pytest.mark.parametrize("n", [15, 21])
@pytest.mark.parametrize("tau_s", [0.0, 300.0])
def test_covariance_step_equals_dense_phi_p_phi_t_plus_q(n, tau_s):
    """Each step's P+ and Phi_acc+ against numpy products of the dense Phi and Q written from the model."""
    gyro, acc, dt = _weaving_drive(60)
    nom, P, prm = _moving_filter(n, tau_s)
    phi = np.eye(n).ravel()
    work = np.zeros(k.work_size(n))
    for s in range(len(dt)):
        dtheta = gyro[s] * dt[s]
        dv = acc[s] * dt[s]
        phi_d, q_d = _dense_phi_and_q(nom, n, dtheta, dv, dt[s], prm, P.reshape(n, n).diagonal())
        P_ref = phi_d @ P.reshape(n, n) @ phi_d.T + q_d
        acc_ref = phi_d @ phi.reshape(n, n)
        assert k.propagate_increments(nom, P, n, *dtheta, *dv, dt[s], prm, phi, 1, work) == k.STATUS_OK
        Pm = P.reshape(n, n)
        # rounding only (summation order): 1e-13 of the largest entry; the dropped-term size
        # of a wrong block would be dt * |F_ij| * |P| ~ 1e-9 or more
        assert np.max(np.abs(Pm - P_ref)) < 1e-13 * np.max(np.abs(P_ref)), s
        assert np.max(np.abs(phi.reshape(n, n) - acc_ref)) < 1e-13 * np.max(np.abs(acc_ref)), s
        assert np.array_equal(Pm, Pm.T)  # exactly symmetric (the upper triangle is mirrored)


def _run_steps(n, tau_s, n_steps, interval_s=0.0, accumulate_phi=1, flush_every=0, reference=False, seed=5):
    """The kernel over ``n_steps`` of the weaving drive, one ``propagate_increments`` call per step
    (``flush_covariance`` after every ``flush_every`` steps, 0: never); with ``reference`` the dense
    reference (:class:`_DenseCovariance`) alongside, fed the nominal state before each step.
    Returns ``(nom, P, phi, ref)``."""
    gyro, acc, dt = _weaving_drive(n_steps, seed=seed)
    nom, P, prm = _moving_filter(n, tau_s, interval_s=interval_s)
    phi = np.eye(n).ravel()
    work = np.zeros(k.work_size(n))
    ref = _DenseCovariance(P, n, prm) if reference else None
    for s in range(n_steps):
        dtheta = gyro[s] * dt[s]
        dv = acc[s] * dt[s]
        if ref is not None:
            ref.step(nom.copy(), dtheta, dv, dt[s])
        assert k.propagate_increments(nom, P, n, *dtheta, *dv, dt[s], prm, phi, accumulate_phi, work) == k.STATUS_OK
        if flush_every and (s + 1) % flush_every == 0:
            assert k.flush_covariance(nom, P, n, prm, phi, accumulate_phi, work) == k.STATUS_OK
            if ref is not None:
                ref.flush()
    return nom, P, phi, ref


@pytest.mark.parametrize("n", [15, 21])
@pytest.mark.parametrize("tau_s", [0.0, 300.0])
def test_propagation_over_10000_steps_equals_the_dense_reference(n, tau_s):
    """The block-structured kernel against the dense numpy reference over 10,000 steps (100 s of the
    weaving drive; 200 steps without numba: the plain-Python kernels are ~1000x slower).

    Acceptance (as issue 6's against the frozen dense kernel it replaces): P and Phi_acc within
    1e-12 of their largest entry; the two are independent chains (each propagates its own P), so
    this bounds the rounding that accumulates, not one step's.  Without the option Phi_acc is not
    touched and P is bit for bit the same."""
    n_steps = 10_000 if _jit.ENABLED else 200
    nom, P, phi, ref = _run_steps(n, tau_s, n_steps, reference=True)
    assert ref.n_propagations == n_steps
    assert np.max(np.abs(P - ref.P.ravel())) <= 1e-12 * np.max(np.abs(ref.P))
    assert np.max(np.abs(phi - ref.phi.ravel())) <= 1e-12 * np.max(np.abs(ref.phi))
    Pm = P.reshape(n, n)
    assert np.array_equal(Pm, Pm.T)
    # the run moved the filter: the comparison is not between two unchanged buffers
    P0 = _moving_filter(n, tau_s)[1]
    assert np.max(np.abs(P - P0)) > 1e-3 * np.max(np.abs(P))
    assert np.max(np.abs(phi - np.eye(n).ravel())) > 1.0
    nom0, P_no, phi_no, _ = _run_steps(n, tau_s, n_steps, accumulate_phi=0)
    assert np.array_equal(phi_no, np.eye(n).ravel())  # untouched without the option
    assert np.array_equal(P_no, P) and np.array_equal(nom0, nom)


def test_non_finite_covariance_result_is_rejected_and_leaves_the_state_untouched():
    """The finiteness check of P+ stays: a NaN or an overflow in P never reaches the state."""
    n = 15
    gyro, acc, dt = _weaving_drive(2)
    for bad in ("nan", "overflow"):
        nom, P, prm = _moving_filter(n, 300.0)
        if bad == "nan":
            P[k.ATT * n + k.BA + 1] = math.nan  # one off-diagonal entry, and its mirror image
            P[(k.BA + 1) * n + k.ATT] = math.nan
        else:
            # north position and velocity fully correlated at 1.79e308: P_NN+ = P_NN + 2 K dt P_NV
            # + ... = 1.79e308 (1 + 2 K dt) overflows
            for i in (k.POS, k.VEL):
                for j in (k.POS, k.VEL):
                    P[i * n + j] = 1.79e308
        phi = np.eye(n).ravel()
        work = np.zeros(k.work_size(n))
        nom0, P0, phi0 = nom.copy(), P.copy(), phi.copy()
        with np.errstate(over="ignore", invalid="ignore"):  # plain-Python kernels (no numba) on numpy scalars
            st = k.propagate_increments(nom, P, n, *(gyro[0] * dt[0]), *(acc[0] * dt[0]), dt[0], prm, phi, 1, work)
        assert st == k.STATUS_NONFINITE_RESULT, bad
        assert np.array_equal(nom, nom0) and np.array_equal(P, P0, equal_nan=True) and np.array_equal(phi, phi0)


@pytest.mark.parametrize("n", [15, 21])
def test_covariance_interval_zero_is_the_per_step_propagation_bit_for_bit(n):
    """``PRM_COV_INTERVAL`` 0 propagates every step, bit for bit as each step's own propagation:
    the same steps gathered one at a time (an interval no step reaches) and flushed after every
    step give the very same P, Phi_acc and nominal state; so does an interval of exactly one step
    (its time reaches the interval at once).  Nothing is ever left pending."""
    n_steps = 500 if _jit.ENABLED else 60
    nom0, P0, phi0, _ = _run_steps(n, 300.0, n_steps, interval_s=0.0)
    assert nom0[k.NOM_COV_T] == 0.0 and np.all(nom0[k.NOM_CF_ACC:k.NOM_CF_ACC + k.CF_SIZE] == 0.0)
    nom1, P1, phi1, _ = _run_steps(n, 300.0, n_steps, interval_s=1e9, flush_every=1)
    nom2, P2, phi2, _ = _run_steps(n, 300.0, n_steps, interval_s=0.01)
    for nom, P, phi in ((nom1, P1, phi1), (nom2, P2, phi2)):
        assert np.array_equal(P, P0) and np.array_equal(phi, phi0)
        assert np.array_equal(nom[:k.NOM_COV_T], nom0[:k.NOM_COV_T])
        assert nom[k.NOM_COV_T] == 0.0
    # and a longer interval does change the covariance (the comparison above can fail)
    nom3, P3, _, _ = _run_steps(n, 300.0, n_steps, interval_s=0.05)
    assert np.max(np.abs(P3 - P0)) > 1e-9 * np.max(np.abs(P0))


@pytest.mark.parametrize("n", [15, 21])
@pytest.mark.parametrize("tau_s", [0.0, 300.0])
@pytest.mark.parametrize("interval_s", [0.05, 0.037, 0.032, 0.25])
def test_covariance_interval_equals_the_dense_phi_of_the_summed_f_dt(n, tau_s, interval_s):
    """An interval of several steps: at the step whose ``T`` (the sum of the steps' ``dt``) is nearest
    to it, ``Phi = I + sum_k F_k dt_k`` and ``P = Phi P Phi^T + Q T`` (the dense reference, each
    ``F_k`` at the nominal state before its step), ``Phi_acc = Phi Phi_acc``; 1e-12 of the largest
    entry.  0.037 s and 0.032 s are not multiples of the 10 ms step (the nearest: groups of 4 steps
    and of 3); 0.25 s gathers 25.  The grouped covariance is a different one from the per-step
    product (first order in the interval): the reference tells them apart by far more than the
    tolerance."""
    n_steps = 2000 if _jit.ENABLED else 100
    nom, P, phi, ref = _run_steps(n, tau_s, n_steps, interval_s=interval_s, reference=True)
    group = round(interval_s / 0.01)  # the number of 10 ms steps nearest the interval
    assert ref.n_propagations == n_steps // group
    pending = n_steps % group
    assert nom[k.NOM_COV_T] == pytest.approx(pending * 0.01, abs=1e-15) and ref.T == nom[k.NOM_COV_T]
    assert np.max(np.abs(P - ref.P.ravel())) <= 1e-12 * np.max(np.abs(ref.P))
    assert np.max(np.abs(phi - ref.phi.ravel())) <= 1e-12 * np.max(np.abs(ref.phi))
    assert np.array_equal(P.reshape(n, n), P.reshape(n, n).T)
    # the pending steps' F dt are held in the nominal buffer: the reference's sum of them
    if pending:
        cf = nom[k.NOM_CF_ACC:k.NOM_CF_ACC + k.CF_SIZE]
        assert cf[k.CF_KD] == pytest.approx(ref.f_dt[k.POS + 2, k.VEL + 2], rel=1e-12)
        assert cf[k.CF_TE] == pytest.approx(ref.f_dt[k.ATT, k.VEL + 1], rel=1e-12)
    _, P_step, _, _ = _run_steps(n, tau_s, n_steps, interval_s=0.0)
    assert np.max(np.abs(P - P_step)) > 1e-4 * np.max(np.abs(ref.P))  # measured: 0.9 % to 8 %


@pytest.mark.parametrize("n", [15, 21])
def test_flush_covariance_propagates_the_pending_steps(n):
    """Steps short of the interval leave P and Phi_acc untouched (bit for bit) and are held in
    ``nom[NOM_COV_T]`` / ``nom[NOM_CF_ACC:]``; ``flush_covariance`` propagates them as the dense
    reference (``Phi = I + sum F dt``, ``Q T``), clears them, and a second flush changes nothing.
    Flushing at random points in a run gives the reference flushed at the same points."""
    gyro, acc, dt = _weaving_drive(7)
    nom, P, prm = _moving_filter(n, 300.0, interval_s=1.0)
    phi = np.eye(n).ravel()
    work = np.zeros(k.work_size(n))
    ref = _DenseCovariance(P, n, prm)
    P_start = P.copy()
    for s in range(7):
        dtheta, dv = gyro[s] * dt[s], acc[s] * dt[s]
        ref.step(nom.copy(), dtheta, dv, dt[s])
        assert k.propagate_increments(nom, P, n, *dtheta, *dv, dt[s], prm, phi, 1, work) == k.STATUS_OK
        assert np.array_equal(P, P_start) and np.array_equal(phi, np.eye(n).ravel())
    assert nom[k.NOM_COV_T] == pytest.approx(0.07, abs=1e-15) and ref.n_propagations == 0
    assert k.flush_covariance(nom, P, n, prm, phi, 1, work) == k.STATUS_OK
    ref.flush()
    assert np.max(np.abs(P - ref.P.ravel())) <= 1e-13 * np.max(np.abs(ref.P))
    assert np.max(np.abs(phi - ref.phi.ravel())) <= 1e-13 * np.max(np.abs(ref.phi))
    assert np.max(np.abs(P - P_start)) > 1e-6 * np.max(np.abs(P_start))
    assert nom[k.NOM_COV_T] == 0.0 and np.all(nom[k.NOM_CF_ACC:] == 0.0)
    P1, phi1, nom1 = P.copy(), phi.copy(), nom.copy()
    assert k.flush_covariance(nom, P, n, prm, phi, 1, work) == k.STATUS_OK  # nothing pending: nothing done
    assert np.array_equal(P, P1) and np.array_equal(phi, phi1) and np.array_equal(nom, nom1)
    # flushes at random points of a longer run, with a 0.13 s interval between them
    rng = np.random.default_rng(4)
    n_steps = 600 if _jit.ENABLED else 60
    every = rng.integers(1, 20, size=n_steps)
    gyro, acc, dt = _weaving_drive(n_steps, seed=9)
    nom, P, prm = _moving_filter(n, 0.0, interval_s=0.13)
    phi = np.eye(n).ravel()
    ref = _DenseCovariance(P, n, prm)
    since = 0
    for s in range(n_steps):
        dtheta, dv = gyro[s] * dt[s], acc[s] * dt[s]
        ref.step(nom.copy(), dtheta, dv, dt[s])
        assert k.propagate_increments(nom, P, n, *dtheta, *dv, dt[s], prm, phi, 1, work) == k.STATUS_OK
        since += 1
        if since >= every[s]:
            assert k.flush_covariance(nom, P, n, prm, phi, 1, work) == k.STATUS_OK
            ref.flush()
            since = 0
    assert ref.n_propagations > n_steps // 13
    assert np.max(np.abs(P - ref.P.ravel())) <= 1e-12 * np.max(np.abs(ref.P))
    assert np.max(np.abs(phi - ref.phi.ravel())) <= 1e-12 * np.max(np.abs(ref.phi))


def test_a_failing_gathered_propagation_leaves_the_state_and_the_pending_steps():
    """With an interval the covariance is only read when the steps are propagated: a step that only
    gathers succeeds whatever P holds; the step (or flush) that propagates a NaN into P+ is refused
    with nothing changed (nominal state, P, Phi_acc and the pending steps all as before)."""
    n = 15
    gyro, acc, dt = _weaving_drive(3)
    nom, P, prm = _moving_filter(n, 300.0, interval_s=0.02)  # every second step propagates
    P[k.ATT * n + k.BA + 1] = P[(k.BA + 1) * n + k.ATT] = math.nan
    phi = np.eye(n).ravel()
    work = np.zeros(k.work_size(n))
    with np.errstate(over="ignore", invalid="ignore"):
        assert k.propagate_increments(nom, P, n, *(gyro[0] * dt[0]), *(acc[0] * dt[0]), dt[0], prm, phi, 1,
                                      work) == k.STATUS_OK
        nom1, P1, phi1 = nom.copy(), P.copy(), phi.copy()
        assert nom1[k.NOM_COV_T] == 0.01
        st = k.propagate_increments(nom, P, n, *(gyro[1] * dt[1]), *(acc[1] * dt[1]), dt[1], prm, phi, 1, work)
        assert st == k.STATUS_NONFINITE_RESULT
        assert np.array_equal(nom, nom1) and np.array_equal(P, P1, equal_nan=True) and np.array_equal(phi, phi1)
        st = k.flush_covariance(nom, P, n, prm, phi, 1, work)
        assert st == k.STATUS_NONFINITE_RESULT
        assert np.array_equal(nom, nom1) and np.array_equal(P, P1, equal_nan=True) and np.array_equal(phi, phi1)
    # the same pending step flushes once P is mended
    P[k.ATT * n + k.BA + 1] = P[(k.BA + 1) * n + k.ATT] = 0.0
    assert k.flush_covariance(nom, P, n, prm, phi, 1, work) == k.STATUS_OK and nom[k.NOM_COV_T] == 0.0


@pytest.mark.parametrize("n", [15, 21])
def test_nominal_state_does_not_depend_on_the_covariance_interval(n):
    """The mechanisation never reads P: with any interval (and flushes anywhere) the nominal state is
    bit for bit that of the per-step run, while the covariance differs."""
    n_steps = 1500 if _jit.ENABLED else 80
    nom0, P0, _, _ = _run_steps(n, 300.0, n_steps, interval_s=0.0)
    for interval_s, flush_every in ((0.03, 0), (0.05, 7), (0.25, 0), (1e9, 0), (1e9, 13)):
        nom, P, _, _ = _run_steps(n, 300.0, n_steps, interval_s=interval_s, flush_every=flush_every)
        assert np.array_equal(nom[:k.NOM_COV_T], nom0[:k.NOM_COV_T]), (interval_s, flush_every)
        if interval_s < 1e9 or flush_every:
            assert np.max(np.abs(P - P0)) > 1e-9 * np.max(np.abs(P0)), (interval_s, flush_every)
        else:
            assert np.array_equal(P, _moving_filter(n, 300.0)[1])  # never propagated


def test_dcm_from_quat_is_the_textbook_matrix_to_the_bit_and_type_homogeneous():
    """Doubling written t + t: the float64 matrix is bit-identical to 2.0 * t, and float32 stays float32."""
    rng = np.random.default_rng(8)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        got = np.array(dcm_from_quat(tuple(float(x) for x in q))).reshape(3, 3)
        assert np.array_equal(got, _dcm_textbook(q))
    q32 = tuple(np.float32(x) for x in (0.9, 0.1, -0.2, 0.3))
    c32 = dcm_from_quat(q32)
    if _jit.ENABLED:
        # numba's type of the returned tuple: nine float32, indexable at run time
        sig = dcm_from_quat.overloads[dcm_from_quat.nopython_signatures[-1].args].signature
        assert str(sig.return_type) == "UniTuple(float32 x 9)", sig
    else:
        assert all(type(x) is np.float32 for x in c32)  # NumPy >= 2: float32 op float32 stays float32


@pytest.mark.parametrize("n", [15, 21])
def test_float32_buffers_compile_and_track_the_float64_run(n):
    """Every buffer float32 (nom, P, work, prm, phi_acc, inputs): 300 steps against float64 from the same values.

    Bounds from float32's unit roundoff u = 2**-24 (5.96e-8), assuming every step rounds every
    stored value once and nothing cancels (worst case, linear in the N = 300 steps):

    * attitude: the quaternion's 4 components are rounded each step, an error of up to
      2 u rad per step (the rotation angle is twice the vector part): 2 N u = 3.6e-5 rad;
    * velocity (|v| < 16 m/s): its own rounding 16 u m/s per step, plus the tilt error
      times gravity integrated over T = 3 s: 16 N u + 9.81 * 2 N u * T = 1.34e-3 m/s;
    * position offset (< 64 m): 64 u m per step plus the velocity error integrated:
      64 N u + 1.34e-3 * T = 5.2e-3 m;
    * P and Phi_acc relative to their largest entry: each step rounds P Phi^T, the new P
      and the F dt coefficients, each an error of u times the largest entry, and adds up to
      ~12 float32 products per entry (12 u): (3 + 12) N u = 2.7e-4.

    Measured when this test was written (15 / 21 states): attitude 4.4e-7 / 1.0e-6 rad,
    velocity 5.4e-6 / 5.2e-6 m/s, position 1.3e-5 / 1.2e-5 m, P 2.0e-6 / 3.9e-6, Phi_acc
    1.9e-6 / 2.2e-6 (rounding errors do not add up linearly: the bounds are worst cases).
    """
    u = 2.0 ** -24
    n_steps = 300
    T = n_steps * 0.01
    gyro, acc, dt = _weaving_drive(n_steps, dtype=np.float32)
    nom, P, prm = _moving_filter(n, 300.0)
    runs = {}
    for dtype in (np.float32, np.float64):
        # the float64 run starts from the float32 values: only the arithmetic differs
        b = [x.astype(np.float32).astype(dtype) for x in (nom, P, prm, np.eye(n).ravel())]
        work = np.zeros(k.work_size(n), dtype=dtype)
        st, kk = k.propagate_rates_batch(b[0], b[1], n, gyro.astype(dtype), acc.astype(dtype), dt.astype(dtype),
                                         0, n_steps, b[2], b[3], 1, work)
        assert (st, kk) == (k.STATUS_OK, n_steps)
        assert all(x.dtype == dtype for x in b)
        runs[dtype] = [x.astype(np.float64) for x in (b[0], b[1], b[3])]
    if _jit.ENABLED:
        assert any("array(float32" in str(sig.args[0]) for sig in k.propagate_rates_batch.nopython_signatures)
    (nom32, P32, phi32), (nom64, P64, phi64) = runs[np.float32], runs[np.float64]
    att = np.linalg.norm(k.attitude_error(tuple(nom64[k.NOM_Q:k.NOM_Q + 4]), tuple(nom32[k.NOM_Q:k.NOM_Q + 4])))
    assert att < 2 * n_steps * u
    assert np.max(np.abs(nom32[k.NOM_VEL:k.NOM_VEL + 3] - nom64[k.NOM_VEL:k.NOM_VEL + 3])) < \
        16 * n_steps * u + 9.81 * 2 * n_steps * u * T
    assert np.max(np.abs(nom64[k.NOM_POS:k.NOM_POS + 3])) < 64.0
    assert np.max(np.abs(nom32[k.NOM_POS:k.NOM_POS + 3] - nom64[k.NOM_POS:k.NOM_POS + 3])) < \
        64 * n_steps * u + (16 * n_steps * u + 9.81 * 2 * n_steps * u * T) * T
    assert np.max(np.abs(P32 - P64)) < 15 * n_steps * u * np.max(np.abs(P64))
    assert np.max(np.abs(phi32 - phi64)) < 15 * n_steps * u * np.max(np.abs(phi64))
    # the float64 run really is float64 (else the comparison would be vacuous)
    assert np.max(np.abs(P32 - P64)) > 0.0
