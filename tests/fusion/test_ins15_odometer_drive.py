"""fusion/ins.py and the scenario keys: the odometer scale factor as a state and the odometer's delay on a
simulated drive.

A simulated car drive (the simulator's exact truth, a biased and noisy IMU, GNSS position and velocity
at 1 Hz with three 30 s outages after a minute of GNSS, the NHC and the odometer at 10 Hz while moving)
through turns, decelerations to 5 m/s and accelerations back to 14 m/s at 1.5 m/s^2.  The odometer
reads ``(1 + scale) v(t - delay)`` plus white noise.  References: the truth (the estimate within 3
sigma of the simulated scale error, the horizontal error at each outage's end against the filter's
without the state or the delay); the off-switch: without the keys the filter is today's, bit for bit.
"""

import dataclasses
import math

import numpy as np
import pydantic
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core.constants import deg_to_rad
from hybridnav.core.ins15_filter import FC_ODOMETER_HISTORY_S
from hybridnav.core.frames import curvilinear_offset_from_geodetic
from hybridnav.fusion.ins import InsConfigError, filter_settings, n_state
from hybridnav.fusion.measurements import NonHolonomic, Odometer
from hybridnav.scenario import Ins15Settings, ins15_config
from hybridnav.sim.trajectory import build_trajectory

from sim_drive_helpers import (RATE_HZ, START, WAIT_S, gnss_update, imu_sample, make_filter, noisy_imu,
                               smoothed_errors_after, start_at_rest)

SEGMENTS = [{"kind": "wait", "duration_s": WAIT_S}, {"kind": "accelerate", "speed_mps": 12.0, "accel_mps2": 1.5}]
for _i in range(8):
    SEGMENTS += [{"kind": "straight", "duration_s": 5.0},
                 {"kind": "turn", "angle_deg": 90.0 * (1 if _i % 2 else -1), "radius_m": 40.0},
                 {"kind": "accelerate", "speed_mps": 5.0, "accel_mps2": 1.5},
                 {"kind": "accelerate", "speed_mps": 14.0, "accel_mps2": 1.5}]
TRAJ = build_trajectory(START, SEGMENTS, rate_hz=RATE_HZ)  # 224 s
OUTAGES_S = ((80.0, 110.0), (130.0, 160.0), (180.0, 210.0))
SIG_POS = 0.3
SIG_VEL = 0.05
ODO_NOISE_MPS = 0.05
ODO_SIGMA_MPS = 0.1
SCALE_TRUE = 0.02
SCALE_PRIOR = 0.03


class Imu:
    """The truth's rates and specific force, biased and noisy (one seed), and the odometer's white noise."""

    def __init__(self, seed):
        rng = np.random.default_rng(seed)
        self.gyro, self.acc = noisy_imu(rng, TRAJ.omega_ib_b, TRAJ.f_b)
        self.odo_noise = rng.normal(0.0, ODO_NOISE_MPS, len(TRAJ.t_s))


def _in_outage(t_s):
    return any(a <= t_s < b for a, b in OUTAGES_S)


class Outcome:
    """What a drive gives: the horizontal error [m] at each outage's end (its last sample before the fix
    that ends it), the RMS horizontal velocity error [m/s] over the outages (every 0.1 s) and the share of
    odometer updates the filter's gate refused."""

    def __init__(self, end_errors_m, speed_rms_mps, odometer_rejected):
        self.end_errors_m = end_errors_m
        self.speed_rms_mps = speed_rms_mps
        self.odometer_rejected = odometer_rejected

    @property
    def end_rms_m(self):
        return float(np.sqrt(np.mean(self.end_errors_m ** 2)))


def drive(f, imu, scale=0.0, delay_s=0.0, filter_delay_s=0.0):
    """Static alignment, then per sample the prediction; every 0.1 s while moving the NHC and the odometer
    (``(1 + scale)`` times the truth's speed ``delay_s`` earlier, plus noise; the filter told
    ``filter_delay_s``); every second the GNSS fix unless in an outage.  Returns an :class:`Outcome`."""
    rng = np.random.default_rng(99)
    start_at_rest(f, imu.gyro, imu.acc, 0.5)
    speed_meas = (1.0 + scale) * np.interp(TRAJ.t_s - delay_s, TRAJ.t_s, TRAJ.speed_mps) + imu.odo_noise
    ends = {int(round(b * RATE_HZ)) - 1 for _a, b in OUTAGES_S}
    err = []
    vel_err = []
    odometer = []
    for i in range(1, len(TRAJ.t_s)):
        assert f.predict(imu_sample(TRAJ.t_s[i], imu.gyro[i], imu.acc[i]))
        if i in ends:
            sol = f.solution()
            n_m, e_m, _d = curvilinear_offset_from_geodetic(deg_to_rad(sol.lat_deg), deg_to_rad(sol.lon_deg),
                                                             sol.alt_hae_m, TRAJ.lat_rad[i], TRAJ.lon_rad[i],
                                                             TRAJ.alt_hae_m[i])
            err.append(math.hypot(n_m, e_m))
        if i % 10:
            continue
        if _in_outage(TRAJ.t_s[i]):
            vel_err.append(np.hypot(*(f.velocity_ned_mps()[:2] - TRAJ.vel_n[i][:2])))
        if TRAJ.speed_mps[i] > 1.0:
            f.update(NonHolonomic(sigma_mps=0.05))
            odometer.append(f.update(Odometer(speed_meas[i], ODO_SIGMA_MPS, delay_s=filter_delay_s)).status)
        if i % 100 == 0 and TRAJ.t_s[i] > WAIT_S * 0.8 and not _in_outage(TRAJ.t_s[i]):
            gnss_update(f, rng, TRAJ, i, SIG_POS, SIG_VEL)
    return Outcome(np.array(err), float(np.sqrt(np.mean(np.square(vel_err)))),
                   sum(s == "rejected" for s in odometer) / len(odometer))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_state_finds_a_two_percent_scale_error_and_shrinks_the_outages(seed):
    imu = Imu(seed)
    on = make_filter(odometer=True, odometer_scale_sigma=SCALE_PRIOR)
    assert on.n == 16
    got_on = drive(on, imu, scale=SCALE_TRUE)
    scale, sigma = on.odometer_scale_estimate()
    # measured (seeds 1-3): 0.02015-0.02024, sigma 0.00022 (0.7-1.1 sigma off; prior 0.03)
    assert abs(scale - SCALE_TRUE) < 3.0 * sigma, (scale, sigma)
    assert sigma < 0.05 * SCALE_PRIOR
    off = make_filter(odometer=True)
    assert off.n == 15 and off.odometer_scale_estimate() is None
    got_off = drive(off, imu, scale=SCALE_TRUE)
    # measured: outage ends 0.26-0.78 m (RMS 0.49-0.58 m) with the state, 5.3-6.2 m (RMS 5.8-5.9 m) without
    # (2 % of 30 s at 5-14 m/s); outage velocity RMS 0.020-0.022 m/s against 0.24 m/s
    assert got_on.end_rms_m < 0.3 * got_off.end_rms_m, (got_on.end_errors_m, got_off.end_errors_m)
    assert np.all(got_on.end_errors_m < got_off.end_errors_m), (got_on.end_errors_m, got_off.end_errors_m)
    assert got_on.speed_rms_mps < 0.2 * got_off.speed_rms_mps


@pytest.mark.parametrize("seed", [4, 5])
def test_a_delayed_odometer_is_predicted_from_the_filters_history(seed):
    """The odometer's speed 1 s late (a speed averaged over a 2 s window): told the delay, the filter's velocity
    in the outages is better and its gate refuses fewer odometer updates than taking the speed as current."""
    imu = Imu(seed)
    told = make_filter(odometer=True, odometer_delay_s=1.0)
    assert told.n == 15 and k.layout_blocks(told.nom) == 0 and told.fcfg[FC_ODOMETER_HISTORY_S] == 0.1
    got_told = drive(told, imu, delay_s=1.0, filter_delay_s=1.0)
    untold = make_filter(odometer=True)
    got_untold = drive(untold, imu, delay_s=1.0)
    # measured (seeds 4, 5): outage velocity RMS 0.023-0.026 m/s told, 0.060 m/s untold; refused none of the
    # odometer updates told (the speed 1 s ago from the filter's history; the first-order prediction v - a delay
    # it replaced refused 13 %, 1 s after each change of acceleration), 55 % untold (all through the
    # accelerations); outage ends RMS 0.6 m told, 0.68-0.72 m untold (the untold filter's gate already keeps
    # most late speeds out); 2 s late: tests/fusion/test_ins15_odometer_late_drive.py
    assert got_told.speed_rms_mps < 0.7 * got_untold.speed_rms_mps, (got_told.speed_rms_mps, got_untold.speed_rms_mps)
    assert got_told.odometer_rejected < 0.02 < 0.5 * got_untold.odometer_rejected
    assert got_told.end_rms_m < got_untold.end_rms_m, (got_told.end_errors_m, got_untold.end_errors_m)
    # and both together, a 2 % scale error on the late speed
    both = make_filter(odometer=True, odometer_delay_s=1.0, odometer_scale_sigma=SCALE_PRIOR)
    got_both = drive(both, imu, scale=SCALE_TRUE, delay_s=1.0, filter_delay_s=1.0)
    scale, sigma = both.odometer_scale_estimate()
    # measured: 0.01960 and 0.01934, sigma 0.00022 (1.8 and 2.9 sigma low: the jerk's term, accepted at the
    # acceleration changes, is larger at the high speeds where the scale factor weighs most)
    assert abs(scale - SCALE_TRUE) < 0.001 and sigma < 0.05 * SCALE_PRIOR, (scale, sigma)
    assert got_both.speed_rms_mps < 0.7 * got_untold.speed_rms_mps


def test_off_by_default_and_todays_filter_bit_for_bit():
    """Without the keys (or with the delay written as 0) nothing is written (the prm, the nominal's new
    slots), and the run is the same to the last bit as with the keys at their defaults."""
    imu = Imu(6)
    plain = make_filter(odometer=True)
    assert plain.n == 15 and k.layout_blocks(plain.nom) == 0
    assert not plain.prm[k.PRM_TIME_OFFSET_SIGMA:k.PRM_SIZE].any()
    drive(plain, imu, scale=SCALE_TRUE)
    assert not plain.nom[k.NOM_TIME_OFFSET:k.NOM_SIZE].any()
    zero = make_filter(odometer=True, odometer_delay_s=0.0, odometer_scale_rw_rths=0.0)
    drive(zero, imu, scale=SCALE_TRUE)
    assert np.array_equal(plain.nom, zero.nom) and np.array_equal(plain.P, zero.P)
    # with the state, the other states see it only through the odometer rows: a scale prior that is tiny
    # leaves the rest of the filter within its rounding of the plain one
    tight = make_filter(odometer=True, odometer_scale_sigma=1e-9)
    drive(tight, imu, scale=SCALE_TRUE)
    assert np.allclose(np.delete(tight.nom[:k.NOM_ODOMETER_SCALE], k.NOM_LAYOUT),
                       np.delete(plain.nom[:k.NOM_ODOMETER_SCALE], k.NOM_LAYOUT), rtol=1e-6, atol=1e-6)


def test_the_rts_smoother_runs_over_the_state():
    imu = Imu(7)
    cfg = ins15_config(Ins15Settings(odometer=True, odometer_scale_sigma=SCALE_PRIOR, odometer_delay_s=0.5,
                                     smooth=True))
    f = make_filter(cfg)
    drive(f, imu, scale=SCALE_TRUE, delay_s=0.5, filter_delay_s=0.5)
    out = f.smooth()
    assert out["smoothed_dx"].shape[1] == 16
    err, sig = smoothed_errors_after(out, TRAJ, WAIT_S + 10.0)
    # measured: RMS 0.22 m, mean NEES 1.4 (2 degrees of freedom), outages included
    assert float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))) < 0.6
    assert 0.5 < float(np.mean(np.sum((err / sig) ** 2, axis=1))) < 4.0


def test_the_keys_are_validated_naming_the_field():
    with pytest.raises(pydantic.ValidationError, match="odometer_scale_sigma"):
        Ins15Settings(odometer=True, odometer_scale_sigma=-0.01)
    with pytest.raises(pydantic.ValidationError, match="odometer_scale_sigma"):
        Ins15Settings(odometer=True, odometer_scale_sigma=math.inf)
    with pytest.raises(pydantic.ValidationError, match="odometer_scale_sigma"):
        Ins15Settings(odometer=True, odometer_scale_rw_rths=1e-5)
    with pytest.raises(pydantic.ValidationError, match="odometer = true"):
        Ins15Settings(odometer_scale_sigma=0.02)
    with pytest.raises(pydantic.ValidationError, match="odometer_delay_s"):
        Ins15Settings(odometer=True, odometer_delay_s=-0.5)
    with pytest.raises(pydantic.ValidationError, match="odometer_delay_s"):
        Ins15Settings(odometer=True, odometer_delay_s=math.nan)
    with pytest.raises(pydantic.ValidationError, match="scale_factors"):
        Ins15Settings(odometer=True, odometer_scale_sigma=0.02, nhc_correlation_s=[2.0, 6.0],
                      nhc_gm_sigma_mps=[0.04, 0.12], mount_misalignment_sigma_deg=[1.0, 1.0], time_offset_sigma_s=0.05)
    every = dict(odometer=True, odometer_scale_sigma=0.02, nhc_correlation_s=[2.0, 6.0], nhc_gm_sigma_mps=[0.04, 0.12],
                 mount_misalignment_sigma_deg=[1.0, 1.0], time_offset_sigma_s=0.05)
    cfg27 = ins15_config(Ins15Settings(scale_factors=True, **every))
    assert n_state(cfg27) == k.N_STATE_MAX - k.N_GYRO_COUPLING == 27
    cfg = ins15_config(Ins15Settings(odometer=True, odometer_scale_sigma=0.02, odometer_scale_rw_rths=1e-5,
                                     odometer_delay_s=0.3))
    fcfg, prm, _gate = filter_settings(cfg)
    assert (prm[k.PRM_ODOMETER_SCALE_SIGMA], prm[k.PRM_ODOMETER_SCALE_RW]) == (0.02, 1e-5)
    # the delay's history: an entry every constraint interval (and no low-pass of the time offset's)
    assert fcfg[FC_ODOMETER_HISTORY_S] == cfg.constraint_interval_s == 0.1 and prm[k.PRM_TIME_OFFSET_ACC_TAU] == 0.0
    assert filter_settings(dataclasses.replace(cfg, odometer_delay_s=0.0))[0][FC_ODOMETER_HISTORY_S] == 0.0
    # the history reaches 62 constraint intervals back: 6.2 s at 0.1 s, 12.4 s at 0.2 s
    Ins15Settings(odometer=True, odometer_delay_s=6.2)
    Ins15Settings(odometer=True, odometer_delay_s=12.0, constraint_interval_s=0.2)
    with pytest.raises(pydantic.ValidationError, match="odometer_delay_s = 6.3 s .* at most 6.2 s"):
        Ins15Settings(odometer=True, odometer_delay_s=6.3)
    with pytest.raises(InsConfigError, match="odometer_delay_s: expected at most 62 constraint intervals"):
        filter_settings(dataclasses.replace(cfg, odometer_delay_s=6.3))
    with pytest.raises(InsConfigError, match="odometer_scale_sigma"):
        filter_settings(dataclasses.replace(cfg, odometer_scale_sigma=math.inf))
    with pytest.raises(InsConfigError, match="odometer = true"):
        filter_settings(dataclasses.replace(cfg, odometer=False))
    with pytest.raises(InsConfigError, match="odometer_delay_s"):
        filter_settings(dataclasses.replace(cfg, odometer_delay_s=-1.0))
    with pytest.raises(InsConfigError, match="scale_factors: .* add 6 states, which need the scale-factor states"):
        n_state(dataclasses.replace(cfg27, scale_factors=False))
