"""core/ins15.py: a gyro white noise that differs between the body axes (``PRM_GYRO_ARW_EXTRA``), and the
scenario key that sets it (``[imu.filter.ins15] gyro_arw_degps_rthz = [x, y, z]``), and the ZARU's sigma per
axis that follows from it (or ``zaru_sigma_degps = [x, y, z]``).

References: a dense numpy integral of ``C(t) diag(q_b) C(t)^T dt`` over a tilted body turning about its
z axis (the attitude noise a per-axis white noise makes in the navigation frame), with and without the
covariance interval; the isotropic filter, to the bit, when the three axes are alike; the scenario's
values through ``ins15_config`` and ``filter_settings`` in rad/s/sqrt(Hz).
"""

import math

import numpy as np
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core.earth import earth_rate_n, normal_gravity
from hybridnav.core.rotation import dcm_from_quat, quat_from_euler
from hybridnav.core import engine_ins15 as ei
from hybridnav.fusion.ins import ImuNoise, InsConfigError, filter_settings, vehicle_noise
from hybridnav.fusion.runners import ins15_runtime_settings
from hybridnav.scenario import Ins15Settings, ins15_config

LAT_RAD = 0.7
DT_S = 0.01
ARW_AXES = (0.002, 0.009, 0.0006)  # rad/s/sqrt(Hz): a roof IMU's roll and pitch rates shake more than its yaw


def _resting(n, arw_axes, interval_s):
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (LAT_RAD, 0.1, 0.0)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(0.2, -0.15, 0.4)
    prm = np.zeros(k.PRM_SIZE)
    low = min(arw_axes)
    prm[k.PRM_GYRO_ARW] = low
    prm[k.PRM_GYRO_ARW_EXTRA:k.PRM_GYRO_ARW_EXTRA + 3] = np.square(arw_axes) - low * low
    prm[k.PRM_COV_INTERVAL] = interval_s
    return nom, np.zeros(n * n), prm


def _dcm(nom):
    return np.array(dcm_from_quat(tuple(nom[k.NOM_Q:k.NOM_Q + 4]))).reshape(3, 3)


@pytest.mark.parametrize("n", [15, 21])
@pytest.mark.parametrize("interval_s", [0.0, 0.05])
def test_a_turning_tilted_body_gathers_the_rotated_per_axis_noise(n, interval_s):
    """A body tilted by 0.2 / -0.15 rad turning at 0.4 rad/s about its z axis for 4 s: the attitude block
    of ``P`` (from zero) is the integral of ``C diag(q_b) C^T`` over the turn, within the Schuler and
    Earth-rate coupling over 4 s."""
    nom, P, prm = _resting(n, ARW_AXES, interval_s)
    work = np.zeros(k.work_size(n))
    phi = np.eye(n).ravel()
    g = normal_gravity(LAT_RAD, 0.0)
    w_ie = np.array(earth_rate_n(LAT_RAD))
    q_b = np.square(ARW_AXES)
    expected = np.zeros((3, 3))
    for _ in range(400):
        c = _dcm(nom)
        omega_b = c.T @ w_ie + np.array([0.0, 0.0, 0.4])
        f_b = c.T @ np.array([0.0, 0.0, -g])
        # the kernel's rotation of this step is the one at its start (the step's C in the F dt)
        expected += c @ np.diag(q_b) @ c.T * DT_S
        assert k.propagate_increments(nom, P, n, *(omega_b * DT_S), *(f_b * DT_S), DT_S, prm, phi, 0,
                                      work) == k.STATUS_OK
    assert k.flush_covariance(nom, P, n, prm, phi, 0, work) == k.STATUS_OK
    att = P.reshape(n, n)[k.ATT:k.ATT + 3, k.ATT:k.ATT + 3]
    scale = np.max(np.abs(expected))
    # with the interval the steps' Q is summed first and Phi applied once per 5 steps: first order in it
    tol = 2e-3 if interval_s else 1e-4
    np.testing.assert_allclose(att, expected, atol=tol * scale)
    # the noise is not isotropic: the body z (near the vertical) gets the least
    assert expected[2, 2] < 0.2 * expected[0, 0]


def test_alike_axes_are_the_isotropic_filter_to_the_bit():
    _f0, prm0, _g0 = filter_settings(ins15_config(Ins15Settings(gyro_arw_degps_rthz=0.22)))
    _f1, prm1, _g1 = filter_settings(ins15_config(Ins15Settings(gyro_arw_degps_rthz=[0.22, 0.22, 0.22])))
    np.testing.assert_array_equal(prm0, prm1)
    assert not prm1[k.PRM_GYRO_ARW_EXTRA:k.PRM_GYRO_ARW_EXTRA + 3].any()


def test_the_scenario_key_takes_three_densities_in_the_vehicle_axes():
    st = Ins15Settings(gyro_arw_degps_rthz=[0.16, 0.60, 0.057])
    noise = ins15_config(st).noise
    axes = tuple(math.radians(v) for v in (0.16, 0.60, 0.057))
    assert noise.gyro_arw_axes_radps_rthz == pytest.approx(axes, rel=1e-15)
    assert noise.gyro_arw_radps_rthz == max(noise.gyro_arw_axes_radps_rthz)
    _fcfg, prm, _gate = filter_settings(ins15_config(st))
    low = math.radians(0.057)
    assert prm[k.PRM_GYRO_ARW] == pytest.approx(low, rel=1e-15)
    np.testing.assert_allclose(prm[k.PRM_GYRO_ARW_EXTRA:k.PRM_GYRO_ARW_EXTRA + 3],
                               np.square(axes) - low * low, rtol=1e-12, atol=1e-20)
    # one number: every axis alike, as before
    assert ins15_config(Ins15Settings(gyro_arw_degps_rthz=0.22)).noise.gyro_arw_axes_radps_rthz is None


def test_the_zaru_sigma_is_each_axis_white_noise_mean_of_one_constraint_interval():
    """By default each axis's ZARU sigma is its own density's mean over one constraint interval,
    ``ARW_i sqrt(rate / step)``; ``zaru_sigma_degps`` sets one for every axis or three."""
    rate_hz = 100.0
    step = 10  # constraint_interval_s 0.1 s at 100 Hz
    st = Ins15Settings(gyro_arw_degps_rthz=[0.22, 0.22, 0.057], constraint_interval_s=0.1)
    cfg, _icfg = ins15_runtime_settings(ins15_config(st), "ned", rate_hz)
    want = [math.radians(v) * math.sqrt(rate_hz / step) for v in (0.22, 0.22, 0.057)]
    np.testing.assert_allclose(cfg[ei.CF_ZARU:ei.CF_ZARU + 3], want, rtol=1e-15)
    cfg, _icfg = ins15_runtime_settings(ins15_config(Ins15Settings(gyro_arw_degps_rthz=0.22)), "ned", rate_hz)
    np.testing.assert_allclose(cfg[ei.CF_ZARU:ei.CF_ZARU + 3], [math.radians(0.22) * math.sqrt(10.0)] * 3,
                               rtol=1e-15)
    # the key: one for every axis, or x, y, z [deg/s]
    for key, sigmas in ((0.3, (0.3, 0.3, 0.3)), ([0.3, 0.4, 0.05], (0.3, 0.4, 0.05))):
        st = Ins15Settings(gyro_arw_degps_rthz=[0.22, 0.22, 0.057], zaru_sigma_degps=key)
        cfg, _icfg = ins15_runtime_settings(ins15_config(st), "ned", rate_hz)
        np.testing.assert_allclose(cfg[ei.CF_ZARU:ei.CF_ZARU + 3], [math.radians(v) for v in sigmas], rtol=1e-15)
    for bad in ([0.1, 0.2], [0.1, 0.0, 0.2], -0.1):
        with pytest.raises(ValueError, match="zaru_sigma_degps"):
            Ins15Settings(zaru_sigma_degps=bad)


@pytest.mark.parametrize("value, message", [
    ([0.1, 0.2], "gyro_arw_degps_rthz"),
    ([0.1, -0.2, 0.3], "gyro_arw_degps_rthz"),
    ([0.1, float("nan"), 0.3], "gyro_arw_degps_rthz"),
])
def test_a_bad_per_axis_density_is_refused_naming_the_key(value, message):
    with pytest.raises(ValueError, match=message):
        Ins15Settings(gyro_arw_degps_rthz=value)


def test_imu_noise_refuses_axes_it_cannot_use():
    base = vehicle_noise()
    with pytest.raises(InsConfigError, match="expected 3 densities"):
        base.replace(gyro_arw_axes_radps_rthz=(0.001, 0.002))
    with pytest.raises(InsConfigError, match="must be the largest"):
        base.replace(gyro_arw_axes_radps_rthz=(0.001, 0.002, 0.003))
    with pytest.raises(InsConfigError, match="must be > 0"):
        ImuNoise(**dict(base.as_dict(), gyro_arw_radps_rthz=0.003, gyro_arw_axes_radps_rthz=(0.0, 0.002, 0.003)))
