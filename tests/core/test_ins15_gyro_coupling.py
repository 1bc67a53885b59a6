"""core/ins15.py: the gyro x and y axes' coupling to the z (turn) rate as two error states.

References: the closed form of a constant coupling's tilt (a turn of ``theta`` about the vertical
with ``m`` in the x and y gyros tilts the attitude by ``|m|`` times the turn's chord, ``2 sin(theta / 2)``), central
differences of the mechanisation itself for the transition matrix (a perturbed coupling's
attitude, velocity and position against ``Phi`` times the perturbation), and the kernels without
the states for everything the states do not touch.
"""

import math

import numpy as np
import pytest

from hybridnav.core import ins15 as k
from hybridnav.sim.trajectory import build_trajectory

from kernel_helpers import noise_prm, propagate_run, start_nominal

START = {"lat_deg": 45.0, "lon_deg": 10.0, "alt_hae_m": 100.0, "heading_deg": 30.0}
ROUTE = [{"kind": "accelerate", "speed_mps": 10.0, "accel_mps2": 2.0},
         {"kind": "turn", "angle_deg": 90.0, "radius_m": 30.0},
         {"kind": "straight", "duration_s": 2.0}]
COUPLING_RAD = (0.01, -0.006)  # m_xz, m_yz: a 1 % class cross-axis sensitivity


def _nominal(tr, coupling, sf=False, others=False):
    nom = start_nominal(tr)
    k.set_layout(nom, others, others, others, others, coupling)
    return nom, k.state_count(sf, others, others, others, others, coupling)


def test_the_layout_puts_the_block_after_the_time_offset_and_before_the_odometer_scale():
    gm, mo, to, zc, od = (k.LAYOUT_NHC_GM, k.LAYOUT_MOUNT, k.LAYOUT_TIME_OFFSET, k.LAYOUT_GYRO_COUPLING,
                          k.LAYOUT_ODOMETER_SCALE)
    assert k.state_count(False, False, gyro_coupling=True) == 17
    assert k.state_count(True, True, True, True, True, True) == k.N_STATE_MAX == 29
    assert [k.gyro_coupling_offset(n, b) for n, b in ((15, 0), (17, zc), (18, zc | od), (23, zc), (21, gm))] == [
        -1, 15, 15, 21, -1]
    every = gm | mo | to | zc | od
    assert [k.nhc_gm_offset(29, every), k.mount_offset(29, every), k.time_offset_offset(29, every),
            k.gyro_coupling_offset(29, every), k.odometer_scale_offset(29, every)] == [21, 23, 25, 26, 28]
    # 6 small states or more without the scale factors would read as the scale factors': refused
    with pytest.raises(ValueError, match="scale-factor states"):
        k.state_count(False, True, True, False, False, True)
    assert k.state_count(False, False, False, True, True, True) == 19
    # the word and n agree for every layout that is not refused
    for sf in (False, True):
        for flags in np.ndindex(2, 2, 2, 2, 2):
            g, m, t, o, c = (bool(x) for x in flags)
            try:
                n = k.state_count(sf, g, m, t, o, c)
            except ValueError:
                assert not sf
                continue
            nom = np.zeros(k.NOM_SIZE)
            k.set_layout(nom, g, m, t, o, c)
            assert k.layout_state_count(n, k.layout_blocks(nom)) == n and k.has_scale_factors(n) == sf
    assert k.NOM_GYRO_COUPLING + 2 <= k.NOM_SIZE and k.NOM_CF_ACC + k.CF_SIZE <= k.NOM_NHC_GM
    assert k.CF_CZ + 6 == k.CF_CF and k.PRM_GYRO_COUPLING_SIGMA < k.PRM_SIZE


def test_corrected_gyro_and_the_feedback_take_the_coupling_out():
    tr = build_trajectory(START, ROUTE[:1], rate_hz=100.0)
    nom, n = _nominal(tr, True)
    nom[k.NOM_GYRO_COUPLING:k.NOM_GYRO_COUPLING + 2] = COUPLING_RAD
    nom[k.NOM_BG:k.NOM_BG + 3] = (0.001, 0.002, 0.003)
    wx, wy, wz = k.corrected_gyro(nom, n, 0.021, -0.018, 0.403)
    assert wz == pytest.approx(0.4, abs=1e-15)
    assert (wx, wy) == pytest.approx((0.02 - 0.01 * 0.4, -0.02 + 0.006 * 0.4), abs=1e-15)
    dx = np.zeros(n)
    dx[15:17] = (0.002, 0.001)
    k.inject_error(nom, dx, n)
    assert tuple(nom[k.NOM_GYRO_COUPLING:k.NOM_GYRO_COUPLING + 2]) == pytest.approx((0.012, -0.005), abs=1e-15)
    # without the states the coupling slots are not read
    nom15, n15 = _nominal(tr, False)
    nom15[k.NOM_GYRO_COUPLING:k.NOM_GYRO_COUPLING + 2] = COUPLING_RAD
    assert k.corrected_gyro(nom15, n15, 0.02, -0.02, 0.4) == (0.02, -0.02, 0.4)


@pytest.mark.parametrize("sf", [False, True])
def test_a_known_coupling_in_the_nominal_state_cancels_the_tilt_of_the_turn(sf):
    """The gyro reads ``(I + M) omega``: through the 90 deg turn the body tilts by ``m_xz`` and ``m_yz`` times
    the turn's angle about its x and y axes without the states; with the coupling in the nominal state the
    attitude is the noise-free one."""
    tr = build_trajectory(START, ROUTE, rate_hz=100.0)
    omega = tr.omega_ib_b.copy()
    meas = omega.copy()
    meas[:, 0] += COUPLING_RAD[0] * omega[:, 2]
    meas[:, 1] += COUPLING_RAD[1] * omega[:, 2]
    prm = noise_prm()
    prm[k.PRM_GYRO_COUPLING_SIGMA] = 0.02

    def attitude_error(nom, n, rates):
        work = np.zeros(k.work_size(n))
        dt = np.concatenate([[0.0], np.diff(tr.t_s)])
        st, _ = k.propagate_rates_batch(nom, np.eye(n).ravel() * 1e-6, n, rates, tr.f_b, dt, 1, len(tr.t_s), prm,
                                        np.eye(n).ravel(), 0, work)
        assert st == k.STATUS_OK
        q_true = quat_from_euler_rad(tr.roll_rad[-1], tr.pitch_rad[-1], tr.yaw_rad[-1])
        return np.array(k.attitude_error(q_true, tuple(nom[k.NOM_Q:k.NOM_Q + 4])))

    nom_on, n_on = _nominal(tr, True, sf)
    nom_on[k.NOM_GYRO_COUPLING:k.NOM_GYRO_COUPLING + 2] = COUPLING_RAD
    nom_off, n_off = _nominal(tr, False, sf)
    nom_ref, _ = _nominal(tr, False, sf)
    err_on = attitude_error(nom_on, n_on, meas)
    err_off = attitude_error(nom_off, n_off, meas)
    err_ref = attitude_error(nom_ref, n_off, omega)
    turned = abs(math.remainder(tr.yaw_rad[-1] - tr.yaw_rad[0], 2.0 * math.pi))
    assert turned == pytest.approx(math.pi / 2, abs=1e-3)
    # the tilt without the states: in the navigation frame the coupling's tilt rate turns with the body, so a
    # turn of theta leaves |m| times its chord, 2 sin(theta / 2) (0.90 of theta at 90 deg)
    assert np.hypot(err_off[0], err_off[1]) == pytest.approx(math.hypot(*COUPLING_RAD) * 2.0 * math.sin(turned / 2),
                                                             rel=0.02)
    assert np.linalg.norm(err_on - err_ref) < 1e-6


def quat_from_euler_rad(roll, pitch, yaw):
    from hybridnav.core.rotation import quat_from_euler

    return quat_from_euler(roll, pitch, yaw)


@pytest.mark.parametrize("sf,others", [(False, False), (True, False), (True, True)])
def test_the_transition_matrix_predicts_a_perturbed_coupling(sf, others):
    """``Phi`` over 2 s inside the turn: the nominal run with the coupling perturbed by ``dm`` (the 'truth') departs
    from the unperturbed one by ``Phi dm`` in attitude, velocity and position, to first order."""
    tr = build_trajectory(START, ROUTE, rate_hz=100.0)
    i0 = int(np.searchsorted(tr.t_s, tr.t_s[0] + 7.5))  # in the turn (6.7-11.0 s: the speed-up and its easing first)
    i1 = i0 + 200
    assert abs(tr.omega_ib_b[i0, 2]) > 0.3
    nom0, n = _nominal(tr, True, sf, others)
    for c in range(3):
        nom0[k.NOM_POS + c] = 0.0
    nom0[k.NOM_VEL:k.NOM_VEL + 3] = tr.vel_n[i0]
    from hybridnav.core.rotation import quat_from_euler
    nom0[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(tr.roll_rad[i0], tr.pitch_rad[i0], tr.yaw_rad[i0])
    nom0[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (tr.lat_rad[i0], tr.lon_rad[i0], tr.alt_hae_m[i0])
    nom0[k.NOM_GYRO_COUPLING:k.NOM_GYRO_COUPLING + 2] = COUPLING_RAD
    prm = noise_prm()
    if others:
        prm[k.PRM_NHC_GM_TAU:k.PRM_NHC_GM_TAU + 2] = (2.0, 7.0)
    work = np.zeros(k.work_size(n))
    dt = np.concatenate([[0.0], np.diff(tr.t_s)])

    def run(nom, accumulate):
        phi = np.eye(n).ravel()
        st, _ = k.propagate_rates_batch(nom, np.eye(n).ravel(), n, tr.omega_ib_b, tr.f_b, dt, i0 + 1, i1, prm, phi,
                                        accumulate, work)
        assert st == k.STATUS_OK
        return phi.reshape(n, n)

    base = nom0.copy()
    phi = run(base, 1)
    zc = k.gyro_coupling_offset(n, k.layout_blocks(nom0))
    assert np.array_equal(phi[zc:zc + 2, :], np.eye(n)[zc:zc + 2, :])
    for dm in ((0.004, 0.0), (0.0, -0.004), (0.003, 0.002)):
        pert = nom0.copy()
        pert[k.NOM_GYRO_COUPLING:k.NOM_GYRO_COUPLING + 2] += dm
        run(pert, 0)
        d1 = np.zeros(9)
        d1[0:3] = pert[k.NOM_POS:k.NOM_POS + 3] - base[k.NOM_POS:k.NOM_POS + 3]
        d1[3:6] = pert[k.NOM_VEL:k.NOM_VEL + 3] - base[k.NOM_VEL:k.NOM_VEL + 3]
        d1[6:9] = k.attitude_error(tuple(pert[k.NOM_Q:k.NOM_Q + 4]), tuple(base[k.NOM_Q:k.NOM_Q + 4]))
        d0 = np.zeros(n)
        d0[zc:zc + 2] = dm
        pred = (phi @ d0)[:9]
        for blk in (0, 3, 6):
            err = np.linalg.norm(d1[blk:blk + 3] - pred[blk:blk + 3])
            assert np.linalg.norm(d1[blk:blk + 3]) > 0.0
            assert err < 0.03 * np.linalg.norm(d1[blk:blk + 3]), (dm, blk, d1[blk:blk + 3], pred[blk:blk + 3])


def test_without_a_turn_the_states_hold_their_prior_and_leave_the_ins_as_it_was():
    """Straight and level: ``omega_z`` is the Earth's share only (3.6e-5 rad/s here), so the block's variance stays
    at its prior (constants, no process noise) and the INS block of ``P`` is that of the filter without the states
    to a part in a million (its cross-covariance with the block, through the Earth rate and then gravity, does not
    feed back into it at second order)."""
    tr = build_trajectory(START, [{"kind": "accelerate", "speed_mps": 10.0, "accel_mps2": 1.0},
                                  {"kind": "straight", "duration_s": 5.0}], rate_hz=100.0)
    prm = noise_prm()
    prm[k.PRM_GYRO_COUPLING_SIGMA] = 0.01
    nom_off, n_off = _nominal(tr, False)
    nom_on, n_on = _nominal(tr, True)
    p0 = np.eye(n_on) * 1e-4
    _nom_o, P_o, _phi_o = propagate_run(n_off, p0[:15, :15], nom_off, 0.1, tr, prm)
    nom, P, phi = propagate_run(n_on, p0, nom_on, 0.1, tr, prm)
    assert P[15, 15] == pytest.approx(1e-4, rel=1e-12) and P[16, 16] == pytest.approx(1e-4, rel=1e-12)
    assert np.array_equal(phi[15:, 15:], np.eye(2)) and np.all(phi[15:, :15] == 0.0)
    assert np.allclose(P[:15, :15], P_o, rtol=1e-6, atol=1e-12)
    assert np.array_equal(nom[:k.NOM_CF_ACC], _nom_o[:k.NOM_CF_ACC])
