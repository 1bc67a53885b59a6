"""core/ins15.py, core/measurements.py: the residual IMU-to-vehicle mount misalignment as error states.

References: scipy's rotation vectors (``Rotation.from_rotvec``, used only here) for the mounted
rotation ``exp([mu x]) C_vb`` and the true vehicle velocity of a perturbed mount, central finite
differences of that independent measurement function for the Jacobian, the closed form of a random
walk (variance ``sigma0^2 + rw^2 t``), and the kernels without the states for everything else (the
mount states are uncoupled in ``Phi``: the INS block must come out bit for bit the same).
"""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hybridnav.core import ins15 as k
from hybridnav.core import measurements as meas
from hybridnav.core.rotation import dcm_from_euler, dcm_from_quat, quat_from_euler
from hybridnav.sim.trajectory import build_trajectory

from kernel_helpers import noise_prm, propagate_run, start_nominal

START = {"lat_deg": 45.0, "lon_deg": 10.0, "alt_hae_m": 100.0, "heading_deg": 30.0}
ROUTE = [{"kind": "accelerate", "speed_mps": 12.0, "accel_mps2": 1.5},
         {"kind": "turn", "angle_deg": 90.0, "radius_m": 30.0},
         {"kind": "climb", "height_m": 5.0, "length_m": 60.0}]
MOUNT_RAD = (0.026, -0.035)  # the nominal pitch, yaw (1.5 deg, -2 deg)
LEVER_M = (-1.2, 0.1, 1.0)
GYRO_RADPS = (0.01, -0.02, 0.3)


def test_the_layout_word_tells_the_two_state_blocks_apart():
    gm, mo = k.LAYOUT_NHC_GM, k.LAYOUT_MOUNT
    assert k.state_count(False, False, True) == 17 and k.state_count(False, True, True) == 19
    assert k.state_count(True, False, True) == 23 and k.state_count(True, True, True) == 25
    # 17 and 23 states: the NHC's or the mount's, by the word only
    assert [k.nhc_gm_offset(17, gm), k.mount_offset(17, gm)] == [15, -1]
    assert [k.nhc_gm_offset(17, mo), k.mount_offset(17, mo)] == [-1, 15]
    assert [k.nhc_gm_offset(19, gm | mo), k.mount_offset(19, gm | mo)] == [15, 17]
    assert [k.nhc_gm_offset(23, mo), k.mount_offset(23, mo)] == [-1, 21]
    assert [k.nhc_gm_offset(25, gm | mo), k.mount_offset(25, gm | mo)] == [21, 23]
    for sf in (False, True):
        for g in (False, True):
            for m in (False, True):
                nom = np.zeros(k.NOM_SIZE)
                k.set_layout(nom, g, m)
                n = k.state_count(sf, g, m)
                assert k.layout_state_count(n, k.layout_blocks(nom)) == n
    assert k.NOM_MOUNT >= k.NOM_NHC_GM + 2 and k.NOM_LAYOUT >= k.NOM_MOUNT + 2 and k.NOM_LAYOUT < k.NOM_SIZE
    assert k.PRM_MOUNT_SIGMA0 >= k.PRM_NHC_GM_TAU + 2 and k.PRM_MOUNT_RW + 2 <= k.PRM_SIZE


def test_a_state_count_that_is_not_the_words_is_refused():
    """A 17-state filter whose word names no 2-state block, or a 15-state one whose word names one."""
    tr = build_trajectory(START, ROUTE[:1], rate_hz=100.0)
    for n, gm, mount in ((17, False, False), (15, False, True), (19, False, True), (21, True, False)):
        nom = _nominal(tr, gm, mount)
        assert k.propagate_increments(nom, np.eye(n).ravel(), n, 0.0, 0.0, 0.0, 0.0, 0.0, -0.098, 0.01, _prm(),
                                      np.zeros(n * n), 0, np.zeros(k.work_size(n))) == k.STATUS_BAD_SIZE


def _prm(rw=0.0):
    prm = noise_prm()
    prm[k.PRM_NHC_GM_SIGMA:k.PRM_NHC_GM_SIGMA + 2] = (0.05, 0.1)
    prm[k.PRM_NHC_GM_TAU:k.PRM_NHC_GM_TAU + 2] = (2.0, 7.0)
    prm[k.PRM_MOUNT_SIGMA0:k.PRM_MOUNT_SIGMA0 + 2] = (0.02, 0.03)
    prm[k.PRM_MOUNT_RW:k.PRM_MOUNT_RW + 2] = (rw, 2.0 * rw)
    return prm


def _nominal(tr, gm, mount):
    nom = start_nominal(tr)
    k.set_layout(nom, gm, mount)
    return nom


@pytest.mark.parametrize("n_ins,gm", [(15, False), (21, False), (15, True), (21, True)])
@pytest.mark.parametrize("interval_s", [0.0, 0.1])
def test_mount_states_are_random_walks_and_leave_the_other_states_alone(n_ins, gm, interval_s):
    tr = build_trajectory(START, ROUTE, rate_hz=100.0)
    t_end = tr.t_s[-1] - tr.t_s[0]
    n_other = n_ins + (2 if gm else 0)
    n = n_other + 2
    rw = 1e-4
    prm = _prm(rw)
    rng = np.random.default_rng(5)
    a = rng.normal(0.0, 1e-2, (n_other, n_other))
    p_other = a @ a.T + np.eye(n_other) * 1e-4
    nom_o, P_o, phi_o = propagate_run(n_other, p_other, _nominal(tr, gm, False), interval_s, tr, prm)
    p0 = np.zeros((n, n))
    p0[:n_other, :n_other] = p_other
    mo = k.mount_offset(n, k.LAYOUT_MOUNT | (k.LAYOUT_NHC_GM if gm else 0))
    assert mo == n_other
    p0[mo, mo], p0[mo + 1, mo + 1] = 0.02 ** 2, 0.03 ** 2
    nom0 = _nominal(tr, gm, True)
    nom0[k.NOM_MOUNT:k.NOM_MOUNT + 2] = MOUNT_RAD
    nom, P, phi = propagate_run(n, p0, nom0, interval_s, tr, prm)
    # a random walk: the variance grows by rw^2 t, the nominal stays, Phi is 1
    assert P[mo, mo] == pytest.approx(0.02 ** 2 + rw ** 2 * t_end, rel=1e-9)
    assert P[mo + 1, mo + 1] == pytest.approx(0.03 ** 2 + 4.0 * rw ** 2 * t_end, rel=1e-9)
    assert tuple(nom[k.NOM_MOUNT:k.NOM_MOUNT + 2]) == MOUNT_RAD
    assert np.array_equal(phi[mo:, mo:], np.eye(2))
    assert np.all(phi[mo:, :mo] == 0.0) and np.all(phi[:mo, mo:] == 0.0) and np.all(P[:mo, mo:] == 0.0)
    # uncoupled: the other states' covariance, transition and nominal are those without the mount states
    assert np.array_equal(P[:mo, :mo], P_o) and np.array_equal(phi[:mo, :mo], phi_o)
    assert np.array_equal(nom[:k.NOM_MOUNT], nom_o[:k.NOM_MOUNT])


@pytest.mark.parametrize("gm", [False, True])
def test_inject_error_feeds_the_mount_states_back(gm):
    n = k.state_count(True, gm, True)
    nom = np.zeros(k.NOM_SIZE)
    k.set_layout(nom, gm, True)
    nom[k.NOM_Q] = 1.0
    nom[k.NOM_MOUNT:k.NOM_MOUNT + 2] = MOUNT_RAD
    dx = np.zeros(n)
    mo = k.mount_offset(n, k.layout_blocks(nom))
    dx[mo:mo + 2] = (0.001, -0.002)
    if gm:
        dx[mo - 2:mo] = (0.3, 0.4)
    k.inject_error(nom, dx, n)
    assert nom[k.NOM_MOUNT:k.NOM_MOUNT + 2] == pytest.approx((0.027, -0.037), abs=1e-15)
    assert list(nom[k.NOM_NHC_GM:k.NOM_NHC_GM + 2]) == ([0.3, 0.4] if gm else [0.0, 0.0])


def _state(n_ins, gm):
    nom = np.zeros(k.NOM_SIZE)
    k.set_layout(nom, gm, True)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (0.8, 0.2, 300.0)
    nom[k.NOM_VEL:k.NOM_VEL + 3] = (8.0, 3.0, -0.4)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(0.05, -0.03, 0.4)
    nom[k.NOM_BG:k.NOM_BG + 3] = (1e-3, -2e-3, 5e-4)
    if n_ins == 21:
        nom[k.NOM_SG:k.NOM_SG + 3] = (0.01, -0.02, 0.005)
    nom[k.NOM_MOUNT:k.NOM_MOUNT + 2] = MOUNT_RAD
    return nom, k.state_count(n_ins == 21, gm, True)


def _vehicle_velocity(nom, n, c_vb, lever_m, dmu):
    """The reference: ``exp([dmu x]) exp([mu x]) C_vb (C_nb^T v + omega x l)`` by scipy (``mu`` the nominal)."""
    c_nb = np.array(dcm_from_quat(tuple(nom[k.NOM_Q:k.NOM_Q + 4]))).reshape(3, 3)
    s = nom[k.NOM_SG:k.NOM_SG + 3] if k.has_scale_factors(n) else np.zeros(3)
    omega = (np.array(GYRO_RADPS) - nom[k.NOM_BG:k.NOM_BG + 3]) / (1.0 + s)
    v_b = c_nb.T @ nom[k.NOM_VEL:k.NOM_VEL + 3] + np.cross(omega, lever_m)
    mounted = Rotation.from_rotvec([0.0, *nom[k.NOM_MOUNT:k.NOM_MOUNT + 2]]).as_matrix() @ c_vb.reshape(3, 3)
    return Rotation.from_rotvec([0.0, *dmu]).as_matrix() @ mounted @ v_b


@pytest.mark.parametrize("n_ins,gm", [(15, False), (21, False), (15, True), (21, True)])
def test_nhc_and_odometer_jacobians_of_the_mount_are_finite_differences(n_ins, gm):
    """``z = -v_v[1:3]`` (NHC) and ``speed - v_v[0]`` (odometer) with the mounted rotation, and the mount
    columns of ``H`` the central differences of the reference ``v_v`` in the error ``dmu``; the other
    columns are those of the kernel without the states given the mounted rotation as ``C_vb``."""
    nom, n = _state(n_ins, gm)
    mo = k.mount_offset(n, k.layout_blocks(nom))
    c_vb = np.array(dcm_from_euler(0.01, 0.02, -0.03))
    mounted = Rotation.from_rotvec([0.0, *MOUNT_RAD]).as_matrix() @ c_vb.reshape(3, 3)
    assert np.allclose(np.array(meas.mounted_c_vb(nom, n, c_vb)).reshape(3, 3), mounted, rtol=0, atol=1e-15)
    z, H, R = np.zeros(2), np.zeros(2 * n), np.zeros(4)
    assert meas.non_holonomic(nom, n, c_vb, 0.1, 0.05, *LEVER_M, *GYRO_RADPS, z, H, R) == 2
    zo, Ho, Ro = np.zeros(1), np.zeros(n), np.zeros(1)
    assert meas.odometer_speed(nom, n, c_vb, 11.0, 0.2, math.nan, zo, Ho, Ro) == 1
    H = H.reshape(2, n)
    v0 = _vehicle_velocity(nom, n, c_vb, LEVER_M, (0.0, 0.0))
    assert z == pytest.approx(-v0[1:3], abs=1e-12)
    assert zo[0] == pytest.approx(11.0 - _vehicle_velocity(nom, n, c_vb, (0.0, 0.0, 0.0), (0.0, 0.0))[0], abs=1e-12)
    eps = 1e-6
    for i in range(2):
        d = np.zeros(2)
        d[i] = eps
        fd = (_vehicle_velocity(nom, n, c_vb, LEVER_M, d) - _vehicle_velocity(nom, n, c_vb, LEVER_M, -d)) / (2 * eps)
        assert H[:, mo + i] == pytest.approx(fd[1:3], abs=1e-8)
        fd0 = (_vehicle_velocity(nom, n, c_vb, (0.0, 0.0, 0.0), d)
               - _vehicle_velocity(nom, n, c_vb, (0.0, 0.0, 0.0), -d)) / (2 * eps)
        assert Ho[mo + i] == pytest.approx(fd0[0], abs=1e-8)
    # the vertical row sees the pitch, the lateral row the yaw, by the forward speed
    assert abs(H[1, mo]) > 8.0 and abs(H[0, mo + 1]) > 8.0 and abs(H[0, mo]) < 1.0 and abs(H[1, mo + 1]) < 1.0
    # the other columns: the kernel without the mount states, given the mounted rotation
    nom_off = nom.copy()
    k.set_layout(nom_off, gm, False)
    n_off = n - 2
    z2, H2, R2 = np.zeros(2), np.zeros(2 * n_off), np.zeros(4)
    meas.non_holonomic(nom_off, n_off, mounted.ravel(), 0.1, 0.05, *LEVER_M, *GYRO_RADPS, z2, H2, R2)
    assert z == pytest.approx(z2, abs=1e-12) and np.array_equal(R, R2)
    assert H[:, :mo] == pytest.approx(H2.reshape(2, n_off)[:, :mo], abs=1e-12)
    # the feedback adds dmu to the nominal: a nominal higher by eps moves z by -H eps, to first order in
    # the nominal angle (additive against the rotation's composition: a relative error ~ |mu|)
    for i in range(2):
        nom_p = nom.copy()
        nom_p[k.NOM_MOUNT + i] += eps
        z_p = np.zeros(2)
        meas.non_holonomic(nom_p, n, c_vb, 0.1, 0.05, *LEVER_M, *GYRO_RADPS, z_p, np.zeros(2 * n), np.zeros(4))
        assert (z - z_p) / eps == pytest.approx(H[:, mo + i], rel=0.05, abs=0.05)
