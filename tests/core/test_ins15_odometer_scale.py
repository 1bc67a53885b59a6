"""core/ins15.py, core/measurements.py, core/engine_ins15.py: the odometer scale factor as a state and the
odometer's delayed row.

References: central differences of the odometer measurement function on the nominal state (perturbed
through the filter's own error injection) with the mount and time-offset blocks on too; the kernels without the
state for everything it must not touch (uncoupled in ``Phi``: the other blocks bit for bit); the
closed form of a random constant / random walk (``P = sigma0^2 + q T``); the host filter
(:class:`hybridnav.fusion.ins.Ins15Filter`) for the compiled loop, to the last bit.
"""

import math

import numpy as np
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core import ins15_filter as f
from hybridnav.core import measurements as meas
from hybridnav.core.rotation import dcm_from_euler, dcm_from_quat, quat_from_euler
from hybridnav.core.stream import IM_SPEED, IM_T
from hybridnav.fusion.measurements import MeasurementError, Odometer
from hybridnav.sim.trajectory import build_trajectory

from kernel_helpers import assert_last_state_is_an_uncoupled_walk, noise_prm, propagate_run, random_covariance, start_nominal
from test_engines import (T0_S, TRAJ, _close, _compare_rows, _cov_close, fix_rows, imu_rows, ins15_settings,
                          run_ins15_host, run_ins15_runner)

LAT0 = math.radians(48.1)
LON0 = math.radians(11.5)
H0 = 520.0
SCALE_NOM = 0.018
ACC_N = (0.6, -1.3, 0.2)
START = {"lat_deg": 45.0, "lon_deg": 10.0, "alt_hae_m": 100.0, "heading_deg": 30.0}
ROUTE = [{"kind": "accelerate", "speed_mps": 12.0, "accel_mps2": 1.5},
         {"kind": "turn", "angle_deg": 90.0, "radius_m": 30.0},
         {"kind": "climb", "height_m": 5.0, "length_m": 60.0}]
C_VB = np.array(dcm_from_euler(0.01, 0.02, -0.03))

# the layouts with the odometer scale factor, by state count: (NHC Gauss-Markov, mount, time offset)
BLOCKS = {16: (False, False, False), 18: (False, True, False), 19: (False, True, True),
          22: (False, False, False), 24: (False, True, False), 27: (True, True, True)}


def _nominal(n):
    """A nominal state of an ``n``-state filter with the odometer scale factor (the other blocks: ``BLOCKS``)."""
    rng = np.random.default_rng(n)
    gm, mo, to = BLOCKS[n]
    nom = np.zeros(k.NOM_SIZE)
    k.set_layout(nom, gm, mo, to, True)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (LAT0, LON0, H0)
    nom[k.NOM_POS:k.NOM_POS + 3] = (120.0, -340.0, 3.0)
    nom[k.NOM_VEL:k.NOM_VEL + 3] = (8.0, -11.0, 0.4)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(0.2, 0.3, -2.3)
    nom[k.NOM_BG:k.NOM_BG + 3] = rng.normal(0.0, 1e-3, 3)
    nom[k.NOM_BA:k.NOM_BA + 3] = rng.normal(0.0, 0.05, 3)
    if k.has_scale_factors(n):
        nom[k.NOM_SG:k.NOM_SG + 3] = rng.normal(0.0, 0.02, 3)
        nom[k.NOM_SA:k.NOM_SA + 3] = rng.normal(0.0, 0.02, 3)
    if gm:
        nom[k.NOM_NHC_GM:k.NOM_NHC_GM + 2] = (0.03, -0.02)
    if mo:
        nom[k.NOM_MOUNT:k.NOM_MOUNT + 2] = (0.01, -0.02)
    if to:
        nom[k.NOM_TIME_OFFSET] = 0.04
    nom[k.NOM_ACC_N:k.NOM_ACC_N + 3] = ACC_N
    nom[k.NOM_ODOMETER_SCALE] = SCALE_NOM
    return nom


def _odometer(nom, n, v_then_mps=math.nan, speed_mps=13.0):
    z, H, R = np.full(1, np.nan), np.full(n, np.nan), np.full(1, np.nan)
    assert meas.odometer_speed(nom, n, C_VB, speed_mps, 0.1, v_then_mps, z, H, R) == 1
    return z[0], H.copy(), R[0]


def _numeric_jacobian(nom, n):
    """Central differences of ``z`` in the error state (``z(x (+) dx) = z(x) - H dx``)."""
    steps = np.array([1e-2] * 3 + [1e-3] * 3 + [1e-6] * 3 + [1e-6] * 3 + [1e-4] * 3 + [1e-5] * (n - 15))
    num = np.zeros(n)
    for j in range(n):
        zs = []
        for sgn in (1.0, -1.0):
            pert = nom.copy()
            dx = np.zeros(n)
            dx[j] = sgn * steps[j]
            k.inject_error(pert, dx, n)
            zs.append(_odometer(pert, n)[0])
        num[j] = -(zs[0] - zs[1]) / (2.0 * steps[j])
    return num


def test_the_layout_word_has_the_fourth_bit_and_the_state_is_the_last():
    gm, mo, to, od = k.LAYOUT_NHC_GM, k.LAYOUT_MOUNT, k.LAYOUT_TIME_OFFSET, k.LAYOUT_ODOMETER_SCALE
    assert k.N_STATE_MAX == 29 and k.N_ODOMETER_SCALE == 1
    assert [k.state_count(False, False, False, False, True), k.state_count(True, False, False, False, True),
            k.state_count(False, False, True, True, True), k.state_count(True, True, True, True, True)] == [
        16, 22, 19, 27]
    assert [k.odometer_scale_offset(n, b) for n, b in ((15, 0), (16, to), (16, od), (17, to | od), (19, mo | to | od),
                                                       (22, od), (27, gm | mo | to | od))] == [
        -1, -1, 15, 16, 18, 21, 26]
    # the time offset before it, the others where they were
    assert [k.time_offset_offset(17, to | od), k.time_offset_offset(27, gm | mo | to | od),
            k.mount_offset(27, gm | mo | to | od), k.nhc_gm_offset(27, gm | mo | to | od)] == [15, 25, 23, 21]
    # the word tells the blocks, and n the scale factors, for every layout but the one refused
    for sf in (False, True):
        for flags in np.ndindex(2, 2, 2, 2):
            g, m, t, o = (bool(x) for x in flags)
            if not sf and g and m and t and o:
                with pytest.raises(ValueError, match="scale-factor states"):
                    k.state_count(sf, g, m, t, o)
                continue
            nom = np.zeros(k.NOM_SIZE)
            k.set_layout(nom, g, m, t, o)
            n = k.state_count(sf, g, m, t, o)
            assert k.has_scale_factors(n) == sf
            assert k.layout_state_count(n, k.layout_blocks(nom)) == n
            assert (k.odometer_scale_offset(n, k.layout_blocks(nom)) == n - 1) == o
    # only the time-offset state keeps the acceleration
    assert k.keeps_acceleration(to) and not k.keeps_acceleration(od)
    assert k.NOM_ODOMETER_SCALE >= k.NOM_ACC_N + 3 and k.NOM_ODOMETER_SCALE < k.NOM_SIZE
    assert k.PRM_ODOMETER_SCALE_SIGMA > k.PRM_TIME_OFFSET_ACC_TAU and k.PRM_ODOMETER_SCALE_RW < k.PRM_SIZE


@pytest.mark.parametrize("n", [16, 18, 19, 22, 24, 27])
def test_the_odometer_jacobian_matches_central_differences(n):
    """Without a delay the row is exact to first order in every column, the scale factor's ``+v_fwd`` and the
    velocity, attitude and mount columns ``(1 + s)`` times those without the state."""
    nom = _nominal(n)
    z, H, R = _odometer(nom, n)
    num = _numeric_jacobian(nom, n)
    tol = np.full(n, 1e-5 * np.max(np.abs(H)) + 1e-9)
    mo = k.mount_offset(n, k.layout_blocks(nom))
    if mo >= 0:
        # the feedback adds dmu to the nominal angles, the error composes with them: equal to first order in
        # the nominal |mu| (0.022 rad here; tests/core/test_ins15_mount.py differentiates the composition)
        tol[mo:mo + 2] = 1e-3 * np.abs(H[mo:mo + 2])
    assert np.all(np.abs(num - H) <= tol), (np.abs(num - H), num, H)
    # against the same row without the state: (1 + s) times its columns, z = speed - (1 + s) v_fwd
    od = k.odometer_scale_offset(n, k.layout_blocks(nom))
    assert od == n - 1
    off = nom.copy()
    k.set_layout(off, *BLOCKS[n], False)
    z0, H0, R0 = _odometer(off, n - 1)
    v_fwd = 13.0 - z0
    assert H[od] == pytest.approx(v_fwd, abs=1e-12) and R == R0
    assert np.allclose(H[:od], (1.0 + SCALE_NOM) * H0, rtol=1e-15, atol=0.0)
    assert z == pytest.approx(13.0 - (1.0 + SCALE_NOM) * v_fwd, abs=1e-12)


def test_without_the_state_and_the_delay_the_row_is_todays():
    """``z = speed - v_fwd`` to the last bit, as before the state existed (written out in the kernel's order)."""
    nom = _nominal(16)
    k.set_layout(nom, False, False, False)
    z, H, _R = _odometer(nom, 15)
    c = dcm_from_quat(tuple(nom[k.NOM_Q:k.NOM_Q + 4]))
    m = [C_VB[0] * c[3 * j] + C_VB[1] * c[3 * j + 1] + C_VB[2] * c[3 * j + 2] for j in range(3)]
    v = nom[k.NOM_VEL:k.NOM_VEL + 3]
    assert z == 13.0 - (m[0] * v[0] + m[1] * v[1] + m[2] * v[2])
    assert H[k.VEL:k.VEL + 3].tolist() == m


@pytest.mark.parametrize("n_blocks,gm,mount,tofs", [(15, False, False, False), (21, False, False, False),
                                                    (18, False, True, True), (26, True, True, True)])
@pytest.mark.parametrize("interval_s", [0.0, 0.1])
def test_the_state_is_a_random_walk_uncoupled_from_the_others(n_blocks, gm, mount, tofs, interval_s):
    tr = build_trajectory(START, ROUTE, rate_hz=100.0)
    t_end = tr.t_s[-1] - tr.t_s[0]
    n = n_blocks + 1
    prm = noise_prm()
    prm[k.PRM_NHC_GM_SIGMA:k.PRM_NHC_GM_SIGMA + 2] = (0.05, 0.1)
    prm[k.PRM_NHC_GM_TAU:k.PRM_NHC_GM_TAU + 2] = (2.0, 7.0)
    prm[k.PRM_TIME_OFFSET_RW] = 1e-3
    rng = np.random.default_rng(3)
    p_blocks = random_covariance(n_blocks, rng)
    nom0 = start_nominal(tr)
    k.set_layout(nom0, gm, mount, tofs)
    without = propagate_run(n_blocks, p_blocks, nom0, interval_s, tr, prm)
    p0 = np.zeros((n, n))
    p0[:n_blocks, :n_blocks] = p_blocks
    p0[n - 1, n - 1] = 0.02 ** 2
    nom = nom0.copy()
    k.set_layout(nom, gm, mount, tofs, True)
    nom[k.NOM_ODOMETER_SCALE] = 0.013
    prm[k.PRM_ODOMETER_SCALE_RW] = 1e-4
    run = propagate_run(n, p0, nom, interval_s, tr, prm)
    assert_last_state_is_an_uncoupled_walk(run, without, k.NOM_ODOMETER_SCALE, 0.013, 0.02 ** 2, 1e-8, t_end)


@pytest.mark.parametrize("n", [16, 19, 27])
def test_inject_error_feeds_the_scale_factor_back(n):
    nom = _nominal(n)
    before = nom.copy()
    dx = np.zeros(n)
    dx[n - 1] = -0.005
    k.inject_error(nom, dx, n)
    assert nom[k.NOM_ODOMETER_SCALE] == pytest.approx(SCALE_NOM - 0.005, abs=1e-15)
    assert np.array_equal(np.delete(nom, k.NOM_ODOMETER_SCALE), np.delete(before, k.NOM_ODOMETER_SCALE))


def test_a_delay_without_the_filters_history_is_refused():
    """The host's odometer with a delay, without the filter's history (the generic ``fill_ins15``, or a filter
    configured without ``odometer_delay_s``): an error, not the current speed."""
    nom = _nominal(16)
    k.set_layout(nom, False, False, False, True)
    with pytest.raises(MeasurementError, match="delay_s"):
        Odometer(12.0, 0.1, delay_s=0.5).fill_ins15(nom, 16, np.zeros(6), np.zeros(6 * 16), np.zeros(36), (0, 0, 0))
    with pytest.raises(MeasurementError, match="odometer_delay_s > 0"):
        Odometer(12.0, 0.1, delay_s=0.5).fill_ins15_history(np.zeros(f.FC_SIZE), np.zeros(f.FS_SIZE), 3.0, nom, 16,
                                                            np.zeros(6), np.zeros(6 * 16), np.zeros(36))
    with pytest.raises(MeasurementError, match="delay_s"):
        Odometer(12.0, 0.1, delay_s=-0.5)


@pytest.mark.parametrize("n", [16, 19, 27])
def test_the_delayed_row_predicts_the_given_speed_with_the_current_columns(n):
    """A delayed speed: ``z = speed - (1 + s) v_then``, ``H_s = v_then``, every other column the current row's
    (the errors taken as constant over the delay)."""
    nom = _nominal(n)
    z, H, R = _odometer(nom, n, 9.25)
    z0, H0, R0 = _odometer(nom, n)
    assert z == pytest.approx(13.0 - (1.0 + SCALE_NOM) * 9.25, abs=1e-12) and R == R0
    assert H[n - 1] == 9.25 and np.array_equal(H[:n - 1], H0[:n - 1])


def _odometer_imu(delay_s, scale, first_row=200):
    """The engine tests' IMU rows with an odometer column from ``first_row`` on: the truth's speed ``delay_s``
    earlier, times ``1 + scale``, with white noise."""
    imu = imu_rows(seed=5)
    rng = np.random.default_rng(12)
    t = imu[:, IM_T] - T0_S
    speed = np.interp(t - delay_s, TRAJ.t_s, TRAJ.speed_mps)
    imu[:, IM_SPEED] = (1.0 + scale) * speed + rng.normal(0.0, 0.05, len(t))
    imu[:first_row, IM_SPEED] = np.nan  # a start without the odometer
    return imu


@pytest.mark.parametrize("scale_factors,interval_s,nhc_gm,mount,tofs,scale,delay_s", [
    (False, 0.0, False, False, False, True, 0.0), (False, 0.05, False, False, False, False, 0.4),
    (False, 0.0, False, True, True, True, 0.4), (True, 0.05, False, False, False, True, 0.0),
    (True, 0.0, True, True, True, True, 0.4), (False, 0.05, False, True, False, True, 2.0)])
def test_the_compiled_loop_is_the_host_filter_to_the_last_bit(scale_factors, interval_s, nhc_gm, mount, tofs, scale,
                                                              delay_s):
    """The pipeline's loop (:class:`hybridnav.fusion.runners.Ins15Runner`) against the host filter driven
    sample by sample with the same odometer updates (tests/core/test_engines.py), at 16, 15, 19, 22, 27 and 18
    states, the delayed speeds predicted from the same history (0.4 s and 2 s back); the runner's stats report
    the host filter's estimate and the speeds the history did not reach yet."""
    # the 2 s delay's speeds from 1 s after the start (the initialisation, with the heading): its first second
    # of them describes a time before the history
    imu = _odometer_imu(delay_s, 0.02, 100 if delay_s > 1.0 else 200)
    fix = fix_rows(seed=6, outlier=9)
    keys = {"odometer": True, "odometer_sigma_mps": 0.1, "odometer_delay_s": delay_s}
    if scale:
        keys.update(odometer_scale_sigma=0.03, odometer_scale_rw_rths=1e-5)
    if nhc_gm:
        keys.update(nhc_correlation_s=[3.0, 1.0], nhc_gm_sigma_mps=[0.1, 0.05])
    if mount:
        keys.update(mount_misalignment_sigma_deg=[1.0, 2.0])
    if tofs:
        keys.update(time_offset_sigma_s=0.05)
    config = ins15_settings(scale_factors, interval_s, **keys)
    runner, rows = run_ins15_runner(config, imu, fix)
    host, ref, counts = run_ins15_host(config, imu, fix)
    n = host.n
    assert n == 15 + 6 * scale_factors + 2 * nhc_gm + 2 * mount + tofs + scale
    st = runner.stats()
    # with the 2 s delay the gate refuses the odometer while this IMU drifts in the fixes' gap (32-37 s, its velocity
    # 3 m/s off): the speed of 2 s ago sees the error of then, the row's Jacobian the current one (taken as
    # constant over the delay); the first-order prediction this replaced kept 53 of 463 here
    per_s = 9.0 if delay_s < 1.0 else 6.0
    assert st["odometer_updates"] == counts["odometer"] > per_s * (TRAJ.t_s[-1] - 5.0)
    assert (st["position_updates"], st["nhc_updates"]) == (counts["pos"], counts["nhc"])
    assert st["odometer_no_history"] == host.rejected.get("odometer_no_history", 0)
    assert (st["odometer_no_history"] > 0) == (delay_s > 1.0)
    _close(runner.filter.nom, host.nom, floor=1e-6, what="nominal state")
    _cov_close(runner.filter.P, host.P, n)
    assert np.array_equal(runner.filter.nom, host.nom) and np.array_equal(runner.filter.P, host.P)
    _compare_rows(rows, ref, ("lat/lon", "alt", "vel", "att"), "ins15 odometer")
    if scale:
        est = host.odometer_scale_estimate()
        assert (st["odometer_scale"], st["odometer_scale_sigma"]) == est
        # a 1 min drive at 12-20 m/s with GNSS: the 2 % found within 3 sigma, the sigma well below the prior
        assert abs(est[0] - 0.02) < 3.0 * est[1] and est[1] < 0.2 * 0.03, est
    else:
        assert "odometer_scale" not in st and host.odometer_scale_estimate() is None
