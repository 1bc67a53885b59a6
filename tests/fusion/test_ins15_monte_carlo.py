"""The strapdown filter's covariance over the seeded Monte Carlo of ``benchmarks/nees_monte_carlo.py``.

50 simulated drives (seeds 500-549, the ``consumer`` preset, 1 Hz GNSS, a 30 s outage; every
sensor error and the GNSS noise drawn anew per seed), the 21-state filter (scale factors
estimated) with the receiver's velocity sigma, no misalignment noise (the benchmark's default):
the run-average horizontal NEES of each epoch against the 95 % chi-square band of a 50-run
average of 2 dof (docs/results.md, "Seeded Monte Carlo NEES", the subsections "Where the
out-of-band epochs are", "Cross-axis misalignment" and "The Monte Carlo as merged").  The
figures asserted are those measured there (forward 95.1 % of the epochs inside, 2.2 % below and
2.7 % above, as many on each side as a consistent filter's 2.5 %; smoothed 99.5 %).
"""

import sys

import pytest

from conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
from nees_monte_carlo import band_summary, monte_carlo, nees_band  # noqa: E402


@pytest.mark.slow
def test_ins15_21_states_nees_inside_its_band_over_50_seeded_runs():
    per = monte_carlo(50, scale_factors=True)
    lo, hi = nees_band(50)
    forward = band_summary(per["imu-ins15"])
    smoothed = band_summary(per["imu-ins15_smoothed"])
    print("forward", {k: v for k, v in forward.items() if k != "per_run"})
    print("smoothed", {k: v for k, v in smoothed.items() if k != "per_run"})
    for b in (forward, smoothed):
        assert b["epochs"] >= 180
        assert lo <= b["mean"] <= hi
        assert lo <= b["with_gnss"] <= hi and lo <= b["outage"] <= hi
    assert forward["inside"] >= 0.94
    assert smoothed["inside"] >= 0.99
    # the forward filter's misses lie on both sides, as a consistent filter's (2.5 % each)
    assert forward["below"] <= 0.04 and forward["above"] <= 0.04


@pytest.mark.slow
def test_with_the_gyro_coupling_states_the_attitude_is_consistent_too():
    """The same 50 drives with the gyro's x and y coupling to the z rate as states (the preset's 0.01 rad prior):
    the roll and pitch NEES moving straight with GNSS, 20.8 and 8.7 without the states (docs/results.md, "The
    Monte Carlo as merged"), come to 2.00 and 0.94 (1 dof: 1 is consistent; the accelerometer's cross-axis terms
    are still not modelled); the horizontal position stays inside its band on average, the smoother at 99 %."""
    from nees_monte_carlo import GYRO_COUPLING_OVERRIDE, PHASES, phase_average

    per = monte_carlo(50, scale_factors=True, overrides=[GYRO_COUPLING_OVERRIDE], breakdown=True)
    lo, hi = nees_band(50)
    forward = band_summary(per["imu-ins15"])
    smoothed = band_summary(per["imu-ins15_smoothed"])
    straight = PHASES.index("moving straight, GNSS")
    roll = phase_average(per["imu-ins15"], straight, "roll").mean()
    pitch = phase_average(per["imu-ins15"], straight, "pitch").mean()
    print("forward", {k: v for k, v in forward.items() if k != "per_run"}, "roll", roll, "pitch", pitch)
    assert 0.5 <= roll <= 3.0 and 0.5 <= pitch <= 2.0
    assert lo <= forward["mean"] <= hi and lo <= forward["with_gnss"] <= hi
    assert forward["inside"] >= 0.80 and forward["above"] <= 0.05
    assert smoothed["inside"] >= 0.99
