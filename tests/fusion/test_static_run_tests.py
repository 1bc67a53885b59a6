"""The stationary detector's run tests on simulated standstills: the vertical-rate test
(``static_yaw_rate_tol_degps``) and the specific-force test (``static_acc_change_tol_mps2``).

The cases of the real car drive's move-offs (docs/results.md, "The z-gyro bias at the move-off"
and "The move-off in an outage"): an IMU at rest whose pitch-axis gyro vibrates with an idling
engine (2 deg/s per sample, the drive's 2.4)

* begins to turn about the vertical at 2 deg/s with its specific force unchanged (a turn in
  place, GNSS still at zero speed).  ``|omega|`` is the vibration's: the |omega| tests keep
  holding static, and without the vertical-rate test the static alignment averages the turn
  into the gyro bias.  With it, the bias is the standstill's, to its standard error.  Both
  mountings: the vertical along the IMU's z axis and, on its side, along its y axis (the test
  takes the vertical from the specific force);
* moves off in a straight line at 0.5 m/s^2 with no GNSS (the move-off inside an outage).  |f|
  changes by a^2 / 2g = 0.013 m/s^2, inside the |f| tests, and ZUPT holds the filter's speed at
  zero, so its speed gate never opens: without the specific-force test the filter stays at rest
  while the IMU drives off.
"""

import numpy as np
import pytest
from pipeline_helpers import G_MPS2, LAT0, LON0, H0, T0, config, ins15_imu

from hybridnav.core.constants import WGS84_OMEGA_IE_RADPS, deg_to_rad
from hybridnav.core.rotation import dcm_from_euler
from hybridnav.core.stream import IM_ACC, IM_EULER, IM_GYRO, IM_SIZE, IM_STALE, IM_T
from hybridnav.fusion.pipeline import Pipeline
from hybridnav.runner.sinks import RecordSink
from hybridnav.sensors.records import GnssFix

RATE_HZ = 100.0
REST_S = 30.0
TURN_S = 5.0
TURN_RATE_RADPS = deg_to_rad(2.0)
GYRO_BIAS_RADPS = deg_to_rad(0.17)  # on each axis
NOISE_DPS, VIBRATION_DPS = 0.1, 2.0  # gyro white noise per sample, and on the vibrating axis [deg/s]
#: the noise of the car drive's idle, as ins15 keys (a log's noise, inflated for vibration)
KEYS = dict(gyro_arw_degps_rthz=0.22, accel_vrw_ug_rthz=1400.0, gyro_bias_instability_degph=10.0,
            accel_bias_instability_ug=500.0, bias_tau_s=300.0, gyro_bias_sigma0_degps=0.5,
            accel_bias_sigma0_mg=20.0)


def standstill_then_turn(roll_rad, vibration_axis, seed=3):
    """IMU rows: level (or rolled by ``roll_rad``) at rest for REST_S, then turning about the vertical
    (a 1 s ramp to TURN_RATE_RADPS) for TURN_S; the gyro vibrates on ``vibration_axis``."""
    rng = np.random.default_rng(seed)
    n = int((REST_S + TURN_S) * RATE_HZ)
    t_rel = np.arange(n) / RATE_HZ
    c_nb = np.array(dcm_from_euler(roll_rad, 0.0, 0.0)).reshape(3, 3)  # heading 0 throughout (the turn is small)
    rate_down = TURN_RATE_RADPS * np.clip(t_rel - REST_S, 0.0, 1.0)
    w_ie_n = WGS84_OMEGA_IE_RADPS * np.array([np.cos(np.radians(LAT0)), 0.0, -np.sin(np.radians(LAT0))])
    omega_n = w_ie_n + rate_down[:, None] * np.array([0.0, 0.0, 1.0])
    gyro = omega_n @ c_nb + GYRO_BIAS_RADPS  # rows: C_bn omega_n
    noise_dps = np.full(3, NOISE_DPS)
    noise_dps[vibration_axis] = VIBRATION_DPS
    gyro += rng.normal(0.0, 1.0, (n, 3)) * np.radians(noise_dps)
    acc = np.array([0.0, 0.0, -G_MPS2]) @ c_nb + rng.normal(0.0, 0.08, (n, 3))
    rows = np.full((n, IM_SIZE), np.nan)
    rows[:, IM_T] = T0 + t_rel
    rows[:, IM_GYRO:IM_GYRO + 3] = gyro
    rows[:, IM_ACC:IM_ACC + 3] = acc
    rows[:, IM_STALE] = 0.0
    return rows


def fixes_at_rest():
    return [GnssFix(t_s=T0 + 0.25 * k, lat_deg=LAT0, lon_deg=LON0, alt_hae_m=H0, fix_quality=4, valid=True,
                    sigma_north_m=0.01, sigma_east_m=0.01, sigma_down_m=0.01, vel_north_mps=0.0,
                    vel_east_mps=0.0, vel_down_mps=0.0, sigma_vel_north_mps=0.05, sigma_vel_east_mps=0.05,
                    sigma_vel_down_mps=0.05)
            for k in range(int((REST_S + TURN_S) * 4))]


def run(rows, **keys):
    """(gyro bias estimate [rad/s] at the end, the filter's stats)."""
    pipeline = Pipeline(config(ins15_imu(rate_hz=RATE_HZ, **KEYS, **keys)), [RecordSink()])
    pipeline.add_fixes(fixes_at_rest())
    pipeline.push_imu_rows("a", rows)
    pipeline.finish()
    return pipeline.runner("a-ins15").filter.gyro_bias_radps(), pipeline.stats()["ins15"]["a"]


@pytest.mark.parametrize("roll_deg, vertical_axis, vibration_axis", [(0.0, 2, 1), (90.0, 1, 0)])
def test_a_turn_under_vibration_stays_out_of_the_static_gyro_bias(roll_deg, vertical_axis, vibration_axis):
    rows = standstill_then_turn(deg_to_rad(roll_deg), vibration_axis)
    bias_without, stats_without = run(rows)
    bias_with, stats_with = run(rows, static_yaw_rate_tol_degps=0.05)
    # without the test the detector holds through the turn: the run's mean takes in its 8 deg
    # (about 8 deg / 35 s = 0.23 deg/s on the vertical axis)
    assert stats_without["static_yaw_breaks"] == 0
    assert np.degrees(bias_without[vertical_axis] - GYRO_BIAS_RADPS) > 0.15
    # with it the turn ends the run; the bias is the standstill's mean: its white noise over the
    # standstill's samples (0.1 deg/s: 0.002 deg/s; the vibrating axis 0.04 deg/s), within 4 of
    # its standard errors, plus the turn's start before the test sees it
    assert stats_with["static_yaw_breaks"] >= 1
    standard_error_dps = np.full(3, NOISE_DPS) / np.sqrt(REST_S * RATE_HZ)
    standard_error_dps[vibration_axis] = VIBRATION_DPS / np.sqrt(REST_S * RATE_HZ)
    assert abs(np.degrees(bias_with[vertical_axis] - GYRO_BIAS_RADPS)) < 0.01
    assert np.all(np.abs(np.degrees(bias_with - GYRO_BIAS_RADPS)) < 4.0 * standard_error_dps + 0.005)


def test_no_breaks_at_rest():
    rows = standstill_then_turn(0.0, 1)[:int(REST_S * RATE_HZ)]
    bias, stats = run(rows, static_yaw_rate_tol_degps=0.05)
    assert stats["static_yaw_breaks"] == 0
    assert stats["static_alignments"] > 250  # every 0.1 s of the 30 s standstill after the first window
    assert abs(np.degrees(bias[2] - GYRO_BIAS_RADPS)) < 0.01


ACCEL_MPS2 = 0.5  # the move-off's
DRIVE_S = 5.0
RAMP_S = 1.5  # the acceleration builds up over this long, as the drive's move-off at 209 s (0 to 0.4 m/s^2 in about 1 s)


def standstill_then_move_off(seed=5):
    """IMU rows: level at rest for REST_S, then accelerating along its x axis (north) at ACCEL_MPS2 for
    DRIVE_S (after a RAMP_S ramp); the pitch-axis gyro vibrates."""
    rng = np.random.default_rng(seed)
    n = int((REST_S + DRIVE_S) * RATE_HZ)
    t_rel = np.arange(n) / RATE_HZ
    accel = ACCEL_MPS2 * np.clip((t_rel - REST_S) / RAMP_S, 0.0, 1.0)
    w_ie_n = WGS84_OMEGA_IE_RADPS * np.array([np.cos(np.radians(LAT0)), 0.0, -np.sin(np.radians(LAT0))])
    gyro = np.tile(w_ie_n, (n, 1)) + GYRO_BIAS_RADPS
    gyro += rng.normal(0.0, 1.0, (n, 3)) * np.radians(np.array([NOISE_DPS, VIBRATION_DPS, NOISE_DPS]))
    acc = np.column_stack([accel, np.zeros(n), np.full(n, -G_MPS2)]) + rng.normal(0.0, 0.08, (n, 3))
    rows = np.full((n, IM_SIZE), np.nan)
    rows[:, IM_T] = T0 + t_rel
    rows[:, IM_GYRO:IM_GYRO + 3] = gyro
    rows[:, IM_ACC:IM_ACC + 3] = acc
    rows[:, IM_STALE] = 0.0
    rows[:, IM_EULER:IM_EULER + 3] = 0.0  # the device's AHRS: level, heading north (the heading at rest)
    return rows, T0 + t_rel, np.cumsum(accel) / RATE_HZ


def run_move_off(rows, **keys):
    """(the filter's horizontal speed [m/s] per solution row and the row times, the filter's stats)
    with GNSS at rest only (the move-off in an outage).  The heading comes from the AHRS yaw at
    rest: an aligned filter, as the drive's at its standstills (an unaligned one re-levels at every
    static update, and the chi-square gate then refuses the ZUPTs of a moving IMU by itself)."""
    sink = RecordSink()
    pipeline = Pipeline(config(ins15_imu(rate_hz=RATE_HZ, ahrs_aiding="yaw", **KEYS, **keys)), [sink])
    pipeline.add_fixes(fixes_at_rest()[:int(REST_S * 4)])
    pipeline.push_imu_rows("a", rows)
    pipeline.finish()
    sol = sink.solutions("a-ins15")
    t = np.array([s.t_s for s in sol])
    speed = np.array([np.hypot(s.vel_north_mps, s.vel_east_mps) for s in sol])
    return t, speed, pipeline.stats()["ins15"]["a"]


def test_a_move_off_in_an_outage_ends_the_static_run():
    rows, t_true, speed_true = standstill_then_move_off()
    t_without, speed_without, stats_without = run_move_off(rows)
    t_with, speed_with, stats_with = run_move_off(rows, static_acc_change_tol_mps2=0.15)
    at_end_true = speed_true[-1]  # 2.1 m/s
    # without the test the ZUPT holds the filter at rest while the IMU drives off (all 5 s of it)
    assert stats_without["static_acc_breaks"] == 0
    assert speed_without[-1] < 0.05 * at_end_true
    # with it the run ends about a second into the ramp (the window mean departs by 0.15 m/s^2);
    # the speed is short by what the ZUPTs before that tilt into the attitude, plus the pitch's
    # random walk in 5 s of vibration (0.2 deg/s/sqrt(Hz): 0.45 deg, 0.08 m/s^2, 0.4 m/s): 0.52 m/s
    # here, 0.05-0.69 m/s over seeds 1-8
    assert stats_with["static_acc_breaks"] == 1
    assert at_end_true - 0.75 < speed_with[-1] < at_end_true + 0.1
    # the 5 s of driving are 50 constraint-grid samples: without the test they are all ZUPTs
    assert stats_without["zupt_updates"] - stats_with["zupt_updates"] >= 35
    # and at rest it changes next to nothing (2 mm/s): the adaptive ZUPT sigma is 0.021 instead of 0.02 m/s
    # (the window mean's noise, 0.08 / sqrt(100) m/s^2 per axis, over half a second)
    before = t_with < T0 + REST_S - 1.0
    assert np.max(np.abs(speed_with[before] - speed_without[before])) < 2e-3
    assert np.max(speed_with[before]) < 0.03  # held at rest by ZUPTs of 0.02 m/s


def test_no_acc_breaks_at_rest():
    rows = standstill_then_turn(0.0, 1)[:int(REST_S * RATE_HZ)]
    _bias, stats = run(rows, static_acc_change_tol_mps2=0.15)
    assert stats["static_acc_breaks"] == 0
    assert stats["static_alignments"] > 250
