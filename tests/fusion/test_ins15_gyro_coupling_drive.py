"""fusion/ins.py and the scenario keys: the gyro coupling states on a simulated drive with a known coupling.

The simulated car turns left and right through 90 deg corners; its gyro's x and y axes read a
known share of the z rate, ``m = (0.012, -0.008)`` (a 1 % class cross-axis sensitivity), besides
a turn-on bias and white noise (``sim_drive_helpers.noisy_imu``).  The references are the truth
itself: the estimated coupling against ``m`` with the filter's own sigma, and the tilt error
against the same filter without the states, whose every corner leaves ``|m|`` times its chord
of tilt.  The off-switch: without the key the filter is the 15-state one.
"""

import math

import numpy as np
import pydantic
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core.rotation import quat_from_euler
from hybridnav.fusion.ins import filter_settings, n_state
from hybridnav.scenario import Ins15Settings, ins15_config
from hybridnav.sim.trajectory import build_trajectory

from sim_drive_helpers import RATE_HZ, START, WAIT_S, gnss_update, imu_sample, make_filter, noisy_imu, start_at_rest

SEGMENTS = [{"kind": "wait", "duration_s": WAIT_S}, {"kind": "accelerate", "speed_mps": 10.0, "accel_mps2": 1.0}]
for _i in range(8):
    SEGMENTS += [{"kind": "straight", "duration_s": 8.0},
                 {"kind": "turn", "angle_deg": 90.0 * (1 if _i % 3 else -1), "radius_m": 30.0}]
SEGMENTS += [{"kind": "straight", "duration_s": 20.0}]
TRAJ = build_trajectory(START, SEGMENTS, rate_hz=RATE_HZ)
COUPLING_TRUE = (0.012, -0.008)
PRIOR_RAD = 0.02
SIG_POS = 0.5
SIG_VEL = 0.05


class Drive:
    def __init__(self, seed):
        rng = np.random.default_rng(seed)
        omega = TRAJ.omega_ib_b.copy()
        omega[:, 0] += COUPLING_TRUE[0] * TRAJ.omega_ib_b[:, 2]
        omega[:, 1] += COUPLING_TRUE[1] * TRAJ.omega_ib_b[:, 2]
        self.gyro, self.acc = noisy_imu(rng, omega, TRAJ.f_b)
        self.q_true = np.array([quat_from_euler(r, p, y) for r, p, y in zip(TRAJ.roll_rad, TRAJ.pitch_rad,
                                                                           TRAJ.yaw_rad)])


def drive(f, d):
    """Static alignment, the route's heading, GNSS position and velocity at 1 Hz; returns the tilt error
    [rad] at every 10th sample and the filter's tilt sigma there (roll, pitch about the navigation axes)."""
    rng = np.random.default_rng(77)
    start_at_rest(f, d.gyro, d.acc, 3.0)
    tilt, sigma = [], []
    for i in range(1, len(TRAJ.t_s)):
        assert f.predict(imu_sample(TRAJ.t_s[i], d.gyro[i], d.acc[i]))
        if i % 10:
            continue
        if i % 100 == 0 and TRAJ.t_s[i] > WAIT_S * 0.8:
            gnss_update(f, rng, TRAJ, i, SIG_POS, SIG_VEL)
        e = f.error_vs_truth(TRAJ.lat_rad[i], TRAJ.lon_rad[i], TRAJ.alt_hae_m[i], TRAJ.vel_n[i], d.q_true[i])
        P = f.covariance_view()
        tilt.append(e[6:8])
        sigma.append(np.sqrt(np.diag(P)[k.ATT:k.ATT + 2]))
    return np.array(tilt), np.array(sigma)


def test_the_states_learn_a_known_coupling_and_keep_the_tilt_consistent():
    """Over three seeds: the estimate at the end within 3 sigma of the truth, its sigma well below the prior;
    over the second half of the drive the tilt error smaller than without the states, and its NEES (north and
    east tilt, 2 dof) near 2 with them where it is far above without."""
    for seed in (1, 2, 3):
        d = Drive(seed)
        on = make_filter(gyro_coupling_sigma_rad=PRIOR_RAD)
        assert on.n == 17
        tilt_on, sig_on = drive(on, d)
        est = on.gyro_coupling_estimate()
        for truth, value, sig in zip(COUPLING_TRUE, est[:2], est[2:]):
            assert abs(value - truth) < 3.0 * sig, (seed, est)
            assert sig < 0.25 * PRIOR_RAD, (seed, est)
        off = make_filter()
        assert off.n == 15 and off.gyro_coupling_estimate() is None
        tilt_off, sig_off = drive(off, d)
        half = len(tilt_on) // 2
        rms_on = math.sqrt(np.mean(tilt_on[half:] ** 2))
        rms_off = math.sqrt(np.mean(tilt_off[half:] ** 2))
        nees_on = np.mean(np.sum((tilt_on[half:] / sig_on[half:]) ** 2, axis=1))
        nees_off = np.mean(np.sum((tilt_off[half:] / sig_off[half:]) ** 2, axis=1))
        assert rms_on < 0.5 * rms_off, (seed, rms_on, rms_off)
        assert nees_on < 4.0 and nees_off > 3.0 * nees_on, (seed, nees_on, nees_off)


def test_the_scenario_key_and_its_checks():
    cfg = ins15_config(Ins15Settings(gyro_coupling_sigma_rad=0.01))
    assert n_state(cfg) == 17
    _fcfg, prm, _gate = filter_settings(cfg)
    assert prm[k.PRM_GYRO_COUPLING_SIGMA] == 0.01
    assert n_state(ins15_config(Ins15Settings(scale_factors=True, gyro_coupling_sigma_rad=0.01))) == 23
    assert n_state(ins15_config(Ins15Settings())) == 15
    with pytest.raises(pydantic.ValidationError, match="gyro_coupling_sigma_rad"):
        Ins15Settings(gyro_coupling_sigma_rad=-0.01)
    with pytest.raises(pydantic.ValidationError, match="gyro_coupling_sigma_rad"):
        Ins15Settings(gyro_coupling_sigma_rad=math.inf)
    # 6 small states without the scale factors would read as the scale factors': refused, naming the keys
    with pytest.raises(pydantic.ValidationError, match="nhc_correlation_s, mount_misalignment_sigma_deg, "
                                                       "gyro_coupling_sigma_rad together need scale_factors = true"):
        Ins15Settings(gyro_coupling_sigma_rad=0.01, nhc_correlation_s=[2.0, 6.0], nhc_gm_sigma_mps=[0.04, 0.12],
                      mount_misalignment_sigma_deg=[1.0, 1.0])
    every = Ins15Settings(scale_factors=True, gyro_coupling_sigma_rad=0.01, nhc_correlation_s=[2.0, 6.0],
                          nhc_gm_sigma_mps=[0.04, 0.12], mount_misalignment_sigma_deg=[1.0, 1.0],
                          time_offset_sigma_s=0.05, odometer=True, odometer_scale_sigma=0.02)
    assert n_state(ins15_config(every)) == k.N_STATE_MAX == 29
