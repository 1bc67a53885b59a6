"""core/ins15.py, core/measurements.py: the NHC's lateral and vertical velocity as Gauss-Markov states.

References: the closed form of a first-order Gauss-Markov process (variance
``sigma^2 (1 - exp(-2 t / tau))`` from zero, ``sigma^2`` kept from the stationary state, the mean
``x0 exp(-t / tau)``, a cross-covariance with a state that does not move ``c exp(-t / tau)``), the
15- and 21-state kernels themselves for the INS block (the new states are uncoupled in ``Phi``:
the INS block must come out bit for bit the same), and finite differences of the measurement.
"""

import math

import numpy as np
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core import measurements as meas
from hybridnav.core.rotation import dcm_from_euler, quat_from_euler
from hybridnav.sim.trajectory import build_trajectory

from kernel_helpers import noise_prm, propagate_run, random_covariance, start_nominal

START = {"lat_deg": 45.0, "lon_deg": 10.0, "alt_hae_m": 100.0, "heading_deg": 30.0}
ROUTE = [{"kind": "accelerate", "speed_mps": 12.0, "accel_mps2": 1.5},
         {"kind": "turn", "angle_deg": 90.0, "radius_m": 30.0},
         {"kind": "climb", "height_m": 5.0, "length_m": 60.0}]
SIGMA_MPS = (0.05, 0.12)
TAU_S = (2.0, 7.0)


def _prm(with_gm=True):
    prm = noise_prm()
    if with_gm:
        prm[k.PRM_NHC_GM_SIGMA:k.PRM_NHC_GM_SIGMA + 2] = SIGMA_MPS
        prm[k.PRM_NHC_GM_TAU:k.PRM_NHC_GM_TAU + 2] = TAU_S
    return prm


def _nominal(tr, with_gm=True):
    nom = start_nominal(tr)
    k.set_layout(nom, with_gm, False)
    return nom


def _ins_p0(n_ins, rng):
    """A random symmetric positive-definite INS block."""
    return random_covariance(n_ins, rng)


def test_layout_is_declared_once():
    assert k.state_count(False, False) == 15 and k.state_count(True, False) == 21
    assert k.state_count(False, True) == 17 and k.state_count(True, True) == 23
    gm = k.LAYOUT_NHC_GM
    assert [k.nhc_gm_offset(n, b) for n, b in ((15, 0), (17, gm), (21, 0), (23, gm))] == [-1, 15, -1, 21]
    assert [k.has_scale_factors(n) for n in (15, 17, 21, 23)] == [False, False, True, True]
    assert k.N_STATE_MAX == 29  # 21, the NHC's 2, the mount's 2, the time offset, the gyro coupling's 2 and the odometer scale factor
    # the nominal, the parameters and the summed coefficients do not overlap
    assert k.NOM_NHC_GM >= k.NOM_CF_ACC + k.CF_SIZE and k.NOM_NHC_GM + 2 <= k.NOM_SIZE
    assert k.PRM_NHC_GM_TAU + 2 <= k.PRM_SIZE and k.PRM_NHC_GM_SIGMA + 2 <= k.PRM_NHC_GM_TAU
    assert k.CF_PHI_GM + 2 <= k.N_STATE_BASE ** 2  # inside the work's coefficient region


@pytest.mark.parametrize("n_ins", [15, 21])
@pytest.mark.parametrize("interval_s", [0.0, 0.1])
def test_gm_states_follow_the_closed_form_and_leave_the_ins_block_alone(n_ins, interval_s):
    tr = build_trajectory(START, ROUTE, rate_hz=100.0)
    t_end = tr.t_s[-1] - tr.t_s[0]
    assert t_end > 15.0
    n = n_ins + 2
    gm = k.nhc_gm_offset(n, k.LAYOUT_NHC_GM)
    rng = np.random.default_rng(3)
    p_ins = _ins_p0(n_ins, rng)
    nom0 = _nominal(tr)
    nom_ins, P_ins, phi_ins = propagate_run(n_ins, p_ins, _nominal(tr, with_gm=False), interval_s, tr,
                                            _prm(with_gm=False))
    # from zero variance, with a nominal to decay and a cross-covariance with the north position
    p0 = np.zeros((n, n))
    p0[:n_ins, :n_ins] = p_ins
    c_pos = 1e-3
    p0[k.POS, gm] = p0[gm, k.POS] = c_pos
    nom = nom0.copy()
    nom[k.NOM_NHC_GM:k.NOM_NHC_GM + 2] = (0.3, -0.2)
    nom_gm, P, phi = propagate_run(n, p0, nom, interval_s, tr, _prm())
    for i in range(2):
        e = math.exp(-t_end / TAU_S[i])
        assert P[gm + i, gm + i] == pytest.approx(SIGMA_MPS[i] ** 2 * (1.0 - e * e), rel=1e-12)
        assert nom_gm[k.NOM_NHC_GM + i] == pytest.approx((0.3, -0.2)[i] * e, rel=1e-12)
        assert phi[gm + i, gm + i] == pytest.approx(e, rel=1e-12)
    # the north position does not move with the states (Phi_pos,pos = 1, no velocity cross term):
    # the cross-covariance decays with exp(-t / tau) alone
    assert P[k.POS, gm] == pytest.approx(c_pos * math.exp(-t_end / TAU_S[0]), rel=1e-9)
    assert P[gm + 1, :n_ins].tolist() == [0.0] * n_ins
    assert np.all(phi[gm:, :n_ins] == 0.0) and np.all(phi[:n_ins, gm:] == 0.0)
    # uncoupled in Phi: the INS part is the INS-only filter's, bit for bit
    p0[k.POS, gm] = p0[gm, k.POS] = 0.0
    nom_gm, P, phi = propagate_run(n, p0, nom, interval_s, tr, _prm())
    assert np.array_equal(P[:n_ins, :n_ins], P_ins)
    assert np.array_equal(phi[:n_ins, :n_ins], phi_ins)
    assert np.array_equal(nom_gm[:k.NOM_NHC_GM], nom_ins[:k.NOM_NHC_GM])
    assert np.all(P[:n_ins, gm:] == 0.0)


def test_gm_states_keep_their_stationary_variance():
    tr = build_trajectory(START, ROUTE, rate_hz=100.0)
    n = 17
    p0 = np.zeros((n, n))
    p0[:15, :15] = _ins_p0(15, np.random.default_rng(4))
    p0[15, 15] = SIGMA_MPS[0] ** 2
    p0[16, 16] = SIGMA_MPS[1] ** 2
    _nom, P, _phi = propagate_run(n, p0, _nominal(tr), 0.0, tr, _prm())
    assert P[15, 15] == pytest.approx(SIGMA_MPS[0] ** 2, rel=1e-12)
    assert P[16, 16] == pytest.approx(SIGMA_MPS[1] ** 2, rel=1e-12)


@pytest.mark.parametrize("n", [17, 23])
def test_inject_error_feeds_the_gm_states_back(n):
    nom = np.zeros(k.NOM_SIZE)
    k.set_layout(nom, True, False)
    nom[k.NOM_Q] = 1.0
    nom[k.NOM_NHC_GM:k.NOM_NHC_GM + 2] = (0.01, 0.02)
    dx = np.zeros(n)
    gm = k.nhc_gm_offset(n, k.layout_blocks(nom))
    dx[gm:gm + 2] = (0.1, -0.3)
    dx[k.VEL] = 0.5
    k.inject_error(nom, dx, n)
    assert nom[k.NOM_NHC_GM:k.NOM_NHC_GM + 2] == pytest.approx((0.11, -0.28), abs=1e-15)
    assert nom[k.NOM_VEL] == 0.5


@pytest.mark.parametrize("n_ins", [15, 21])
def test_nhc_measures_the_velocity_minus_the_gm_states(n_ins):
    """``z = x - v_v[1:3]`` and ``H_x = -I``; every other column is the white NHC's."""
    n = n_ins + 2
    gm = k.nhc_gm_offset(n, k.LAYOUT_NHC_GM)
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (0.8, 0.2, 300.0)
    nom[k.NOM_VEL:k.NOM_VEL + 3] = (8.0, 3.0, -0.4)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(0.05, -0.03, 0.4)
    nom[k.NOM_BG:k.NOM_BG + 3] = (1e-3, -2e-3, 5e-4)
    c_vb = np.array(dcm_from_euler(0.0, 0.02, 0.01))
    args = (c_vb, 0.1, 0.05, -1.2, 0.1, 1.0, 0.01, -0.02, 0.3)
    z0, H0, R0 = np.zeros(2), np.zeros(2 * n_ins), np.zeros(4)
    assert meas.non_holonomic(nom, n_ins, *args, z0, H0, R0) == 2
    k.set_layout(nom, True, False)
    z, H, R = np.zeros(2), np.zeros(2 * n), np.zeros(4)
    nom[k.NOM_NHC_GM:k.NOM_NHC_GM + 2] = (0.07, -0.04)
    assert meas.non_holonomic(nom, n, *args, z, H, R) == 2
    H = H.reshape(2, n)
    assert z == pytest.approx(z0 + (0.07, -0.04), abs=1e-15)
    assert np.array_equal(H[:, :n_ins], H0.reshape(2, n_ins))
    assert np.array_equal(H[:, gm:], -np.eye(2))
    assert np.array_equal(R, R0)
    # finite difference: z = H dx with dx = true - nominal, so a nominal lower by eps moves z by H eps
    eps = 1e-6
    for i in range(2):
        nom_p = nom.copy()
        nom_p[k.NOM_NHC_GM + i] -= eps
        z_p = np.zeros(2)
        meas.non_holonomic(nom_p, n, *args, z_p, np.zeros(2 * n), np.zeros(4))
        assert (z_p - z) / eps == pytest.approx(H[:, gm + i], abs=1e-9)


def test_a_bad_state_count_is_refused():
    tr = build_trajectory(START, ROUTE[:1], rate_hz=100.0)
    n = 16
    nom = _nominal(tr)
    assert k.propagate_increments(nom, np.zeros(n * n), n, 0.0, 0.0, 0.0, 0.0, 0.0, -0.098, 0.01, _prm(),
                                  np.zeros(n * n), 0, np.zeros(k.work_size(n))) == k.STATUS_BAD_SIZE
