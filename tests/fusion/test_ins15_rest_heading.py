"""A body at rest with positions-only GNSS and ZUPT on: the fixes' scatter never gives it a heading, and
the stationary detector levels it at rest (``hybridnav.core.engine_ins15``, the grid constraints;
``hybridnav.core.ins15_filter.course_restart``).

Simulated (``hybridnav.runner.run_scenario`` as ``hybridnav run``): 1 Hz fixes with 2 m of white
noise per axis, no velocity, the ``consumer`` IMU preset (BMI160 data sheet: 1 deg/s and 13 mg
turn-on biases), ZUPT and ZARU on, 300 s at rest and then away at 1 m/s.  The course test is set to
3 sigmas (``heading_sigmas = 3``), at which a body at rest passes by chance within 30 s of such fixes
in 73 % of runs (docs/formats.md, ``heading_sigmas``): before the fix, the headings of these seeds came
8-50 s after the start, at rest; the detector, trusted with ZUPT on, now empties the course fit while
it holds, so the heading comes only once the body moves.  And the levelling at rest happens: before,
on a consumer IMU the unaligned INS ran away in the detector's first window, and the speed gate on it
kept ZUPT and the levelling off for good (12 of 20 seeds of a 30 min rest never levelled).
"""

import json
import math

import numpy as np
import pytest

from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.core.rotation import dcm_from_euler
from hybridnav.core.stream import FX_ALT, FX_LAT, FX_LON, FX_SIG, FX_SIZE, FX_T, FX_USE, IM_ACC, IM_GYRO, IM_SIZE, \
    IM_SPEED, IM_T, ROW_T, ROW_VEL, USE_INIT, USE_UPDATE
from hybridnav.fusion.runners import Ins15Runner
from hybridnav.runner import load_scenario_for_run, run_scenario
from hybridnav.scenario import Ins15Settings, ins15_config

REST_S = 300.0

SCENARIO = """
[run]
name = "parked_robot"
seed = {seed}
t0_utc = 2024-06-15T10:00:00Z

[trajectory]
start = {{ lat_deg = 45.0, lon_deg = 7.6, alt_hae_m = 250.0, heading_deg = 30.0 }}
rate_hz = 100.0
segments = [
  {{ kind = "wait", duration_s = {rest} }},
  {{ kind = "accelerate", speed_mps = 1.0, accel_mps2 = 0.2 }},
  {{ kind = "straight", duration_s = 40.0 }},
]

[[imu]]
name = "imu"
preset = "consumer"
rate_hz = 100.0
  [imu.filter]
  models = ["ins15"]
  [imu.filter.ins15]
  gnss_velocity = false
{ins15}
  static_gyro_mean_max_radps = 0.1
  static_acc_tol_mps2 = 0.6

[gnss]
source = "sim"
rate_hz = 1.0
latency_s = 0.0
noise_h_m = 2.0
hdop = 0.5
{more}
[evaluation]
reference = "sim"
{evaluation}"""


def _stats(tmp_path, seed, zupt):
    path = tmp_path / ("rest_%d_%s.toml" % (seed, zupt))
    ins15 = "  zupt = %s\n  zaru = %s\n  heading_sigmas = 3.0" % (zupt, zupt)
    path.write_text(SCENARIO.format(seed=seed, rest=REST_S, ins15=ins15, more="", evaluation=""))
    scenario, _ = load_scenario_for_run(path)
    out = tmp_path / ("run_%d_%s" % (seed, zupt))
    run_scenario(scenario, out)
    return json.loads((out / "run.json").read_text())["stats"]["ins15"]["imu"]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_no_heading_at_rest_and_levelled_there(tmp_path, seed):
    st = _stats(tmp_path, seed, "true")
    after_start_s = st["heading_init_t_s"] - st["init_t_s"]
    # the heading once the body moves (moved off at the rest's end; the fit needs a few fixes)
    assert REST_S - 1.0 < after_start_s < REST_S + 15.0, after_start_s
    # levelled at rest: the detector held through most of it (a static alignment per 0.1 s grid sample)
    assert st["static_alignments"] > 0.8 * REST_S / 0.1


#: 30 s GNSS outages every 90 s from a minute after the first fix (``SCENARIO``'s [outage_schedule])
OUTAGES = """
[outage_schedule]
first_start_after_first_epoch_s = 60.0
period_s = 90.0
length_s = 30.0
end_margin_s = 60.0
"""


def _outage_ends(tmp_path, seed, mode, more_ins15=""):
    path = tmp_path / ("outages_%d_%s.toml" % (seed, mode))
    ins15 = '  zupt_before_heading = "%s"\n%s' % (mode, more_ins15)
    path.write_text(SCENARIO.format(seed=seed, rest=600.0, ins15=ins15, more=OUTAGES, evaluation="checkpoints_s = [30.0]"))
    scenario, _ = load_scenario_for_run(path)
    result = run_scenario(scenario, tmp_path / ("outages_%d_%s" % (seed, mode)))
    return [c["horizontal_m"] for c in result.metrics["checkpoints"]], result.stats["ins15"]["imu"]


@pytest.mark.parametrize("seed", [2, 3])
def test_a_parked_body_stays_put_through_outages_at_rest(tmp_path, seed):
    """A body parked 10 min with GNSS outages of 30 s every 90 s, positions only, ZUPT on: before the
    heading the ZUPT corrects what a standstill observes (``zupt_before_heading = "observable"``, the
    default: position, velocity, the accelerometer bias along gravity), so the detector holds it through
    the rest and each outage ends within the fixes' noise (2 m per axis) of where it is. Seed 2 with the
    full update and the whole run's mean for the levelling (``"all"``, ``static_level_tau_s = inf``: the
    code before 2026-12-25) is the failure it fixes: the held filter's accelerometer bias walks with its
    tilt, the detector loses the rest, and the unaligned INS runs away in the outages (27, 411, 977 m at
    the last three ends; with the default 10 s mean the full update holds there too, 0.5-4.0 m)."""
    ends, st = _outage_ends(tmp_path, seed, "observable")
    assert len(ends) == 6 and max(ends) < 8.0, ends
    assert st["static_alignments"] >= 5900  # held through the rest: one levelling per 0.1 s grid sample
    after_s = st["heading_init_t_s"] - st["init_t_s"]
    assert 600.0 < after_s < 615.0, after_s  # the heading once moving
    if seed == 2:
        ends_all, st_all = _outage_ends(tmp_path, seed, "all", "  static_level_tau_s = inf")
        assert max(ends_all) > 100.0 and st_all["static_alignments"] < 4000, (ends_all, st_all["static_alignments"])


def _somigliana_mps2(lat_rad, alt_m):
    """WGS84 normal gravity (Somigliana's formula, NIMA TR8350.2 eq. 4-1) with the free-air
    gradient's first term (-3.086e-6 s^-2 per metre)."""
    s2 = math.sin(lat_rad) ** 2
    g0 = 9.7803253359 * (1.0 + 0.00193185265241 * s2) / math.sqrt(1.0 - 0.00669437999013 * s2)
    return g0 - 3.086e-6 * alt_m


def _parked_runner(mode, bias_b, seed=7, rest_s=120.0, rate_hz=100.0, bias_drift_b_mps3=(0.0, 0.0, 0.0),
                   gyro_drift_b_radps2=(0.0, 0.0, 0.0), **settings):
    """A tilted IMU at rest for ``rest_s`` (roll 3 deg, pitch -2 deg, yaw 40 deg), its accelerometer biased
    by ``bias_b`` (body frame, m/s^2) plus ``bias_drift_b_mps3`` times the time, its gyro by 0.2 deg/s per
    axis plus ``gyro_drift_b_radps2`` times the time, white noise on both triads;
    1 Hz fixes of 2 m noise, positions only; ZUPT and ZARU on, ``zupt_before_heading = mode``, and
    ``settings`` (more ``Ins15Settings``).  Returns the runner after the run, its solution rows and the
    body frame's down (the unit vector of gravity in the body frame)."""
    rng = np.random.default_rng(seed)
    lat, lon, alt = math.radians(45.0), math.radians(7.6), 250.0
    c_nb = np.array(dcm_from_euler(math.radians(3.0), math.radians(-2.0), math.radians(40.0))).reshape(3, 3)
    down_b = c_nb.T @ np.array([0.0, 0.0, 1.0])
    earth_rate = 7.292115e-5
    omega_n = np.array([earth_rate * math.cos(lat), 0.0, -earth_rate * math.sin(lat)])
    n = int(rest_s * rate_hz)
    t0 = 1.75e9
    imu = np.zeros((n, IM_SIZE))
    imu[:, IM_T] = t0 + np.arange(n) / rate_hz
    drift = np.arange(n)[:, None] / rate_hz * np.asarray(bias_drift_b_mps3)
    imu[:, IM_ACC:IM_ACC + 3] = (-_somigliana_mps2(lat, alt) * down_b + np.asarray(bias_b) + drift
                                 + rng.normal(0.0, 0.02, (n, 3)))
    gyro_drift = np.arange(n)[:, None] / rate_hz * np.asarray(gyro_drift_b_radps2)
    imu[:, IM_GYRO:IM_GYRO + 3] = (c_nb.T @ omega_n + math.radians(0.2) + gyro_drift
                                   + rng.normal(0.0, 2e-3, (n, 3)))
    imu[:, IM_SPEED] = math.nan
    fixes = np.full((int(rest_s) - 1, FX_SIZE), math.nan)
    for a, row in enumerate(fixes):
        dn, de, dd = rng.normal(0.0, 2.0, 3)
        la, lo, h = geodetic_from_curvilinear_offset(dn, de, dd, lat, lon, alt)
        row[FX_T] = t0 + 1.0 + a
        row[FX_USE] = USE_INIT | USE_UPDATE
        row[FX_LAT], row[FX_LON], row[FX_ALT] = math.degrees(la), math.degrees(lo), h
        row[FX_SIG:FX_SIG + 3] = (2.0, 2.0, 2.0)
    config = ins15_config(Ins15Settings(zupt=True, zaru=True, zupt_before_heading=mode, **settings),
                          lever_arm_b_m=(0.0, 0.0, 0.0))
    runner = Ins15Runner("parked-ins15", "parked", config, "ned", rate_hz, 0.0)
    runner.add_fixes(fixes)
    rows = runner.run(imu)
    return runner, rows, down_b


def test_before_the_heading_a_zupt_learns_the_accelerometer_bias_along_gravity_alone():
    """At rest a ZUPT sees the accelerometer's error along gravity (the vertical velocity's drift
    between its updates), whatever the yaw; the error across gravity trades with the tilt, which no
    standstill separates.  So before the heading ``"observable"`` learns the bias along the body
    frame's down and leaves the bias across it at its prior mean (0), while ``"navigation"`` learns no
    bias at all: its ZUPTs then take the vertical error as velocity noise, and the filter's vertical
    speed hides a 0.2 m/s^2 error until the ZUPT stops (a parked consumer IMU that ran away in an
    outage after 13 min, docs/results.md)."""
    bias_b = np.array([0.08, -0.05, 0.20])
    runner, _rows, down_b = _parked_runner("observable", bias_b)
    est = runner.filter.accel_bias_mps2()
    assert not runner.filter.heading_aligned
    assert abs(est @ down_b - bias_b @ down_b) < 0.01, (est @ down_b, bias_b @ down_b)
    across = est - (est @ down_b) * down_b
    assert np.linalg.norm(across) < 0.01, across
    assert abs(runner.filter.velocity_ned_mps()[2]) < 0.01
    runner_nav, _rows, _ = _parked_runner("navigation", bias_b)
    assert np.array_equal(runner_nav.filter.accel_bias_mps2(), np.zeros(3))


@pytest.mark.parametrize("tau_s, holds", [(10.0, True), (math.inf, False), (None, False)])
def test_a_wandering_accelerometer_bias_is_levelled_as_it_is_now(tau_s, holds):
    """Before the heading the levelling sets the tilt from the static run's mean specific force; over a
    long rest an in-run bias wanders (the consumer preset's 1 mg Gauss-Markov), and the run's whole mean
    levels the bias as it was on average: the INS then accelerates across gravity by the difference
    between the updates, and the position-and-velocity ZUPT (the tilt-bias pair is not its to correct)
    balances it only at a speed offset that grows with the rest.  Here the bias across gravity drifts by
    0.1 m/s^2 over 300 s at rest.  With the levelling's mean forgetting at 10 s (``static_level_tau_s``,
    the default) the speed stays within 0.01 m/s and every grid sample is held; with the whole run's mean
    (none or ``inf``, the code before 2026-12-25) it creeps past 0.02 m/s (0.028 m/s here; a simulated seed
    of a 30 min rest lost its detector that way, docs/results.md, "The levelling at a long rest")."""
    rest_s = 300.0
    runner, rows, _down = _parked_runner("observable", (0.05, 0.02, 0.1), rest_s=rest_s,
                                         bias_drift_b_mps3=(0.1 / rest_s, -0.04 / rest_s, 0.0),
                                         static_level_tau_s=tau_s)
    late = rows[:, ROW_T] > rows[0, ROW_T] + 0.8 * rest_s
    speed = np.hypot(rows[late, ROW_VEL], rows[late, ROW_VEL + 1])
    stats = runner.stats()
    if holds:
        assert speed.max() < 0.01, speed.max()
        assert stats["static_alignments"] > 0.95 * rest_s / 0.1, stats["static_alignments"]
    else:
        assert speed.max() > 0.02, speed.max()


@pytest.mark.parametrize("tau_s, current", [(10.0, True), (math.inf, False), (None, False)])
def test_a_wandering_gyro_bias_is_taken_as_it_is_at_the_end_of_the_rest(tau_s, current):
    """The static alignment's gyro bias is the static run's mean rate; over a long rest an in-run bias
    wanders (the consumer preset's 100 deg/h Gauss-Markov), and the whole run's mean gives the move-off the
    bias as it was on average.  Here each axis's bias drifts by 0.1 deg/s over 300 s at rest.  With the
    rate's mean forgetting at 10 s (``static_gyro_tau_s``, the default) the bias at the end is within
    0.01 deg/s of the truth then (the mean's lag of about 11 s, 0.004 deg/s, and the horizontal Earth rate
    an unknown yaw leaves in it, 0.003 deg/s); with the whole run's mean (none or ``inf``, the code before
    2026-12-25) it is half the drift behind, 0.05 deg/s."""
    rest_s = 300.0
    drift_radps2 = np.radians([0.1, -0.1, 0.1]) / rest_s
    runner, _rows, _down = _parked_runner("observable", (0.05, 0.02, 0.1), rest_s=rest_s,
                                          gyro_drift_b_radps2=tuple(drift_radps2), static_gyro_tau_s=tau_s)
    assert not runner.filter.heading_aligned
    truth_end = math.radians(0.2) + drift_radps2 * (rest_s - 1.0 / 100.0)
    # the filter takes the Earth rate out with its levelled attitude and its yaw, unknown before the heading
    # (the horizontal Earth rate's error, up to 0.003 deg/s here, stays in the bias)
    error_degps = np.degrees(runner.filter.gyro_bias_radps() - truth_end)
    if current:
        assert np.abs(error_degps).max() < 0.01, error_degps
    else:
        assert np.abs(np.abs(error_degps) - 0.05).max() < 0.01, error_degps

