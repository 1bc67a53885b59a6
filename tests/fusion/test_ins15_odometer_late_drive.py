"""fusion/ins.py, core/ins15_filter.py: a late odometer speed predicted from the filter's own history, on a
simulated drive with braking and turns (tests/fusion/test_ins15_odometer_drive.py's: decelerations from 12-14
to 5 m/s and back at 1.5 m/s^2, 90 deg turns on a 40 m radius).

References: the simulator's exact truth, its speed ``delay`` before each odometer row (what the late speed
describes) against the filter's prediction of it; the first-order prediction ``v - a delay`` written out
with the truth's own speed and acceleration (the best that model could do); the filter's own velocity error
(the level the prediction cannot beat); the outages' velocity and the gate's refusals, told the delay or not.
"""

import numpy as np

from hybridnav.fusion.measurements import NonHolonomic, Odometer

from sim_drive_helpers import WAIT_S, gnss_update, imu_sample, make_filter, start_at_rest
from test_ins15_odometer_drive import ODO_SIGMA_MPS, SIG_POS, SIG_VEL, TRAJ, Imu, drive

DELAY_S = 2.0  # the wheel-vibration speedometer's: its 4 s window's centre, 1.995 s before the row


def _truth_speed(t_s):
    return np.interp(t_s, TRAJ.t_s, TRAJ.speed_mps)


def test_the_history_predicts_the_late_speed_at_the_level_of_the_filters_velocity_error():
    """GNSS on all through (1 Hz), the odometer 2 s late at 10 Hz while moving: the filter's prediction of the
    speed 2 s ago against the truth's, beside the filter's own speed error at its row and the first-order
    prediction ``v(t) - a(t) delay`` of the truth itself (the old model, with a perfect ``v`` and ``a``)."""
    imu = Imu(7)
    filt = make_filter(odometer=True, odometer_delay_s=DELAY_S)
    rng = np.random.default_rng(98)
    start_at_rest(filt, imu.gyro, imu.acc, 0.5)
    accel = np.gradient(TRAJ.speed_mps, TRAJ.t_s)
    speed_meas = _truth_speed(TRAJ.t_s - DELAY_S) + imu.odo_noise
    history_err, first_order_err, own_err, statuses = [], [], [], []
    for i in range(1, len(TRAJ.t_s)):
        assert filt.predict(imu_sample(TRAJ.t_s[i], imu.gyro[i], imu.acc[i]))
        if i % 10:
            continue
        t = TRAJ.t_s[i]
        if TRAJ.speed_mps[i] > 1.0:
            predicted = filt.odometer_history_speed(t - DELAY_S)
            if t > WAIT_S + 10.0:
                then = _truth_speed(t - DELAY_S)
                history_err.append(predicted - then)
                first_order_err.append(TRAJ.speed_mps[i] - accel[i] * DELAY_S - then)
                own_err.append(np.linalg.norm(filt.velocity_ned_mps() - TRAJ.vel_n[i]))
            filt.update(NonHolonomic(sigma_mps=0.05))
            statuses.append(filt.update(Odometer(speed_meas[i], ODO_SIGMA_MPS, delay_s=DELAY_S)).status)
        if i % 100 == 0 and t > WAIT_S * 0.8:
            gnss_update(filt, rng, TRAJ, i, SIG_POS, SIG_VEL)
    history_err, first_order_err, own_err = (np.array(x) for x in (history_err, first_order_err, own_err))
    # measured (seed 7): the history's prediction RMS 0.011 m/s (max 0.033) against the filter's own velocity
    # error RMS 0.022 m/s (max 0.058); the first-order model with the truth's v and a: RMS 1.00 m/s, max 3.5 m/s
    # (2 s after each change of acceleration, +-1.5 m/s^2: up to 3 m/s, plus the turns' v omega^2 d^2 / 2)
    assert statuses.count("ok") == len(statuses) > 1500
    assert _rms(history_err) < 1.5 * _rms(own_err) and np.abs(history_err).max() < 2.0 * own_err.max()
    assert _rms(first_order_err) > 20.0 * _rms(history_err) and np.abs(first_order_err).max() > 2.5


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_a_two_second_late_odometer_told_its_delay_against_taken_as_current():
    """The odometer's speed 2 s late through three 30 s outages: told the delay, the filter's velocity in the
    outages is better and its gate refuses few odometer updates; taken as current, the late speed is wrong by
    the speed change of 2 s at each braking and acceleration."""
    imu = Imu(4)
    told = make_filter(odometer=True, odometer_delay_s=DELAY_S)
    got_told = drive(told, imu, delay_s=DELAY_S, filter_delay_s=DELAY_S)
    untold = make_filter(odometer=True)
    got_untold = drive(untold, imu, delay_s=DELAY_S)
    # measured (seed 4): told, outage velocity RMS 0.027 m/s and none refused (the first-order prediction this
    # replaced: 0.032 m/s, 27.6 % refused, 2 s after each change of acceleration); taken as current, 0.047 m/s
    # and 60 % refused (all through the accelerations); outage ends 0.18 / 1.08 / 0.28 m against 0.30 / 1.06 /
    # 0.41 m
    assert got_told.odometer_rejected < 0.02 and got_untold.odometer_rejected > 0.4
    assert got_told.speed_rms_mps < 0.7 * got_untold.speed_rms_mps, (got_told.speed_rms_mps, got_untold.speed_rms_mps)
