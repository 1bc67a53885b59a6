"""fusion/ins.py and the scenario keys: the residual IMU time offset as a state on a simulated drive.

A simulated car drive (the simulator's exact truth, a biased and noisy IMU, GNSS position and
velocity at 1 Hz, the NHC at 10 Hz) whose IMU samples carry times ``TAU_TRUE_S`` early: the sample
taken at GNSS time ``t`` is stamped ``t - TAU_TRUE_S``, and the filter is told no offset.  The
reference is the truth: the estimate within 3 sigma of ``TAU_TRUE_S`` with its sigma well below
the prior, and the GNSS-on position error of the solution (at the GNSS clock) smaller than the
filter's without the state.  The off-switch: without the key the filter is the 15-state one;
with the state and no GNSS (the only rows that see it) the other states are the 15-state
filter's bit for bit.
"""

import dataclasses
import math

import numpy as np
import pydantic
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core.constants import deg_to_rad
from hybridnav.core.frames import curvilinear_offset_from_geodetic
from hybridnav.fusion.ins import InsConfigError, filter_settings, n_state
from hybridnav.fusion.measurements import NonHolonomic
from hybridnav.scenario import Ins15Settings, ins15_config
from hybridnav.sim.trajectory import build_trajectory

from sim_drive_helpers import (RATE_HZ, START, WAIT_S, gnss_update, imu_sample, make_filter, noisy_imu,
                               smoothed_errors_after, start_at_rest)

TAU_TRUE_S = 0.05
SHIFT = int(round(TAU_TRUE_S * RATE_HZ))  # the samples the stamps are early by
PRIOR_SIGMA_S = 0.1
SPEED_MPS = 12.0
SEGMENTS = [{"kind": "wait", "duration_s": WAIT_S}, {"kind": "accelerate", "speed_mps": SPEED_MPS, "accel_mps2": 1.5}]
for _i in range(6):
    SEGMENTS += [{"kind": "straight", "duration_s": 8.0},
                 {"kind": "turn", "angle_deg": 90.0 * (1 if _i % 2 else -1), "radius_m": 40.0},
                 {"kind": "accelerate", "speed_mps": 6.0 if _i % 2 else SPEED_MPS, "accel_mps2": 1.5}]
TRAJ = build_trajectory(START, SEGMENTS, rate_hz=RATE_HZ)
SIG_POS = 0.3
SIG_VEL = 0.05


class Imu:
    """The truth's rates and specific force, biased and noisy (one seed)."""

    def __init__(self, seed):
        rng = np.random.default_rng(seed)
        self.gyro, self.acc = noisy_imu(rng, TRAJ.omega_ib_b, TRAJ.f_b)


def _sample(imu, i):
    """Sample ``i`` (taken at ``TRAJ.t_s[i]`` on the GNSS clock) stamped ``TAU_TRUE_S`` early."""
    return imu_sample(TRAJ.t_s[i] - TAU_TRUE_S, imu.gyro[i], imu.acc[i])


def drive(f, imu, gnss=True):
    """Static alignment, then per sample the prediction; at each stamp on a whole second (GNSS time
    ``t_g``) the fix of ``t_g``; the NHC at 10 Hz while moving.  Returns the horizontal error of the
    solution against the truth at its own time, every 0.1 s once moving with GNSS."""
    rng = np.random.default_rng(99)
    start_at_rest(f, imu.gyro, imu.acc, 0.5, t0_s=float(TRAJ.t_s[0] - TAU_TRUE_S))
    err = []
    for i in range(1, len(TRAJ.t_s)):
        assert f.predict(_sample(imu, i))
        j = i - SHIFT  # the truth at the stamp's time (the GNSS clock)
        if j < 0 or j % 10:
            continue
        if TRAJ.speed_mps[i] > 1.0:
            f.update(NonHolonomic(sigma_mps=0.05))
        if gnss and j % 100 == 0 and TRAJ.t_s[j] > WAIT_S * 0.8:
            gnss_update(f, rng, TRAJ, j, SIG_POS, SIG_VEL)
        if TRAJ.t_s[j] > WAIT_S + 10.0:
            sol = f.solution()
            n_m, e_m, _d = curvilinear_offset_from_geodetic(deg_to_rad(sol.lat_deg), deg_to_rad(sol.lon_deg),
                                                             sol.alt_hae_m, TRAJ.lat_rad[j], TRAJ.lon_rad[j],
                                                             TRAJ.alt_hae_m[j])
            err.append(math.hypot(n_m, e_m))
    return np.array(err)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_state_finds_a_known_imu_time_offset(seed):
    imu = Imu(seed)
    on = make_filter(time_offset_sigma_s=PRIOR_SIGMA_S)
    assert on.n == 16
    err_on = drive(on, imu)
    tau_s, sigma_s = on.time_offset_estimate()
    # measured (seeds 1-3): 0.0490-0.0497 s, sigma 0.0026 s (prior 0.1 s)
    assert abs(tau_s - TAU_TRUE_S) < 3.0 * sigma_s, (tau_s, sigma_s)
    assert sigma_s < 0.1 * PRIOR_SIGMA_S
    off = make_filter()
    assert off.n == 15 and off.time_offset_estimate() is None
    err_off = drive(off, imu)
    rms_on = float(np.sqrt(np.mean(err_on ** 2)))
    rms_off = float(np.sqrt(np.mean(err_off ** 2)))
    # measured: RMS 0.14 m with the state, 0.28 m without (0.05 s at 6-12 m/s is 0.3-0.6 m)
    assert rms_on < 0.7 * rms_off, (rms_on, rms_off)


def test_off_by_default_and_the_others_bit_identical_when_nothing_measures_the_state():
    imu = Imu(4)
    off = make_filter()
    assert off.n == 15 and not off.prm[k.PRM_TIME_OFFSET_SIGMA:k.PRM_SIZE].any()
    drive(off, imu, gnss=False)
    assert not off.nom[k.NOM_TIME_OFFSET:k.NOM_SIZE].any()  # nothing written without the state
    on = make_filter(time_offset_sigma_s=0.05)
    drive(on, imu, gnss=False)
    assert on.n == 16
    # the layout words name the blocks (none, the time offset); the rest of the nominal bit for bit
    assert (k.layout_blocks(off.nom), k.layout_blocks(on.nom)) == (0, k.LAYOUT_TIME_OFFSET)
    assert np.array_equal(np.delete(on.nom[:k.NOM_TIME_OFFSET], k.NOM_LAYOUT),
                          np.delete(off.nom[:k.NOM_TIME_OFFSET], k.NOM_LAYOUT))
    assert np.array_equal(on.covariance()[:15, :15], off.covariance())
    assert on.time_offset_estimate() == (0.0, 0.05)
    assert n_state(ins15_config(Ins15Settings(scale_factors=True, nhc_correlation_s=[2.0, 6.0],
                                              nhc_gm_sigma_mps=[0.04, 0.12], time_offset_sigma_s=0.05))) == 24
    assert n_state(ins15_config(Ins15Settings(scale_factors=True, nhc_correlation_s=[2.0, 6.0],
                                              nhc_gm_sigma_mps=[0.04, 0.12], mount_misalignment_sigma_deg=[1.0, 1.0],
                                              time_offset_sigma_s=0.05))) == k.N_STATE_MAX - k.N_ODOMETER_SCALE - k.N_GYRO_COUPLING == 26


def test_the_rts_smoother_runs_over_the_state():
    imu = Imu(5)
    cfg = ins15_config(Ins15Settings(time_offset_sigma_s=PRIOR_SIGMA_S, smooth=True))
    f = make_filter(cfg)
    drive(f, imu)
    out = f.smooth()
    assert out["smoothed_dx"].shape[1] == 16
    # the smoothed solution at the GNSS clock too: its positions within a few sigma of the truth's at
    # their own times (the stamps' times are the GNSS clock's, as the solution's)
    err, sig = smoothed_errors_after(out, TRAJ, WAIT_S + 10.0)
    # measured: RMS 0.079 m, mean NEES 1.75 (2 degrees of freedom)
    assert float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))) < 0.15
    assert 0.8 < float(np.mean(np.sum((err / sig) ** 2, axis=1))) < 3.5


def test_the_keys_are_validated_naming_the_field():
    with pytest.raises(pydantic.ValidationError, match="time_offset_sigma_s"):
        Ins15Settings(time_offset_sigma_s=-0.01)
    with pytest.raises(pydantic.ValidationError, match="time_offset_sigma_s"):
        Ins15Settings(time_offset_rw_s_rths=1e-4)
    with pytest.raises(pydantic.ValidationError, match="time_offset_rw_s_rths"):
        Ins15Settings(time_offset_sigma_s=0.05, time_offset_rw_s_rths=-1.0)
    cfg = ins15_config(Ins15Settings(time_offset_sigma_s=0.05, time_offset_rw_s_rths=1e-4))
    _fcfg, prm, _gate = filter_settings(cfg)
    assert (prm[k.PRM_TIME_OFFSET_SIGMA], prm[k.PRM_TIME_OFFSET_RW]) == (0.05, 1e-4)
    with pytest.raises(InsConfigError, match="time_offset_sigma_s"):
        filter_settings(dataclasses.replace(cfg, time_offset_sigma_s=math.inf))
