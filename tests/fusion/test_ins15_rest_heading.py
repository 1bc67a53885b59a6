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

import pytest

from hybridnav.runner import load_scenario_for_run, run_scenario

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


def _outage_ends(tmp_path, seed, mode):
    path = tmp_path / ("outages_%d_%s.toml" % (seed, mode))
    path.write_text(SCENARIO.format(seed=seed, rest=600.0, ins15='  zupt_before_heading = "%s"' % mode, more=OUTAGES,
                                    evaluation="checkpoints_s = [30.0]"))
    scenario, _ = load_scenario_for_run(path)
    result = run_scenario(scenario, tmp_path / ("outages_%d_%s" % (seed, mode)))
    return [c["horizontal_m"] for c in result.metrics["checkpoints"]], result.stats["ins15"]["imu"]


@pytest.mark.parametrize("seed", [2, 3])
def test_a_parked_body_stays_put_through_outages_at_rest(tmp_path, seed):
    """A body parked 10 min with GNSS outages of 30 s every 90 s, positions only, ZUPT on: before the
    heading the ZUPT corrects position and velocity only (``zupt_before_heading = "navigation"``, the
    default), so the detector holds it through the rest and each outage ends within the fixes' noise
    (2 m per axis) of where it is. Seed 2 with the full update (``"all"``) is the failure it fixes: the
    held filter's accelerometer bias walks with its tilt, the detector loses the rest, and the
    unaligned INS runs away in the outages (27, 411, 977 m at the last three ends)."""
    ends, st = _outage_ends(tmp_path, seed, "navigation")
    assert len(ends) == 6 and max(ends) < 8.0, ends
    assert st["static_alignments"] >= 5900  # held through the rest: one levelling per 0.1 s grid sample
    after_s = st["heading_init_t_s"] - st["init_t_s"]
    assert 600.0 < after_s < 615.0, after_s  # the heading once moving
    if seed == 2:
        ends_all, st_all = _outage_ends(tmp_path, seed, "all")
        assert max(ends_all) > 100.0 and st_all["static_alignments"] < 4000, (ends_all, st_all["static_alignments"])
