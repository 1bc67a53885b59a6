"""The walk (../shared/data/gnss_imu/walk_0827) through ``hybridnav run``'s runner, with the smoother.

A handheld consumer IMU, tight turns, RTK GNSS at 4 Hz with fixed and float epochs; ins15 without
NHC (scenarios/walk-10s.toml).  With GNSS on throughout the filter meets float fixes beside fixed
ones, rejects some and re-acquires (resets its position), and before its heading is known it
resets its position and velocity at every fix and re-levels at the stops: the runs the RTS
smoother once failed (1.97 m RMS, 14.2 m max against the forward filter's 0.13 / 1.23 m).  The
reference is the data's own: the RTK-fixed epochs (withheld in the outages).
"""

import numpy as np
import pytest

from conftest import REPO_ROOT, shared_path
from hybridnav.runner import load_scenario_for_run, run_scenario

SCENARIO = REPO_ROOT / "scenarios" / "walk-10s.toml"
GNSS_ON = "outage_schedule.first_start_after_first_epoch_s=10000"


def _run(tmp_path, overrides):
    data = shared_path("gnss_imu", "walk_0827")
    overrides = ["imu.filter.ins15.smooth=true"] + list(overrides)
    scenario, text = load_scenario_for_run(SCENARIO, data_dir=data, overrides=overrides)
    return run_scenario(scenario, tmp_path, scenario_text=text, overrides=overrides)


@pytest.fixture(scope="module")
def walk_gnss_on(tmp_path_factory):
    # the former time offset (the car drive's -0.125 s): its worse fit rejects fixes and re-acquires,
    # the resets the smoother must model (with the bundled 0.0 s the GNSS-on run has none)
    return _run(tmp_path_factory.mktemp("walk_on"), [GNSS_ON, "imu.time_offset_s=-0.125"])


@pytest.fixture(scope="module")
def walk_bundled(tmp_path_factory):
    """The bundled scenario, both schedules: (10 s outages, GNSS on) results."""
    return _run(tmp_path_factory.mktemp("walk_out"), []), _run(tmp_path_factory.mktemp("walk_on0"), [GNSS_ON])


def test_the_walks_covariance_is_consistent_forward_and_smoothed(walk_bundled):
    """The issue's "its covariance honest": the mean horizontal NEES (2 dof) of the forward filter
    and of the smoother, with the 10 s outages and with GNSS on, all inside 1.0-2.5 (measured
    1.13 / 1.43 and 2.04 / 2.30 with the time offset 0.0 s; 2.08 / 4.32 and 3.47 / 7.72 with the
    car drive's -0.125 s, docs/results.md "The walk's time offset")."""
    for res in walk_bundled:
        for name in ("imu-ins15", "imu-ins15_smoothed"):
            nees = res.metrics["summary"][name]["nees_horizontal_mean"]
            assert 1.0 <= nees <= 2.5, (name, nees)
    outages, gnss_on = walk_bundled
    assert len(outages.windows) == 5 and len(gnss_on.windows) == 0
    ends = [c["horizontal_m"] for c in outages.metrics["checkpoints"]
            if c["imu"] == "imu-ins15" and c["t_into_outage_s"] == 10.0]
    assert len(ends) == 3 and max(ends) < 4.5  # 2.46, 3.80, 1.60 m measured


def test_smoothed_walk_with_gnss_on_is_not_worse_than_the_forward_filter(walk_gnss_on):
    res = walk_gnss_on
    st = res.stats["ins15"]["imu"]
    # what the smoother has to model: re-acquisition resets and, before the heading, resets and re-levelling
    assert st["resets"] >= 1 and st["gate_rejections"] >= 1 and st["static_alignments"] >= 1
    fwd = res.metrics["summary"]["imu-ins15"]
    smo = res.metrics["summary"]["imu-ins15_smoothed"]
    assert fwd["horizontal_rms_m"] < 0.2  # the filter follows its RTK fixes
    assert smo["horizontal_rms_m"] <= fwd["horizontal_rms_m"]
    assert smo["horizontal_max_m"] <= fwd["horizontal_max_m"]


def test_smoothed_walk_outages_are_pinned_at_both_ends(walk_bundled):
    res = walk_bundled[0]
    cp = res.metrics["checkpoints"]
    for t_in in (5.0, 10.0):
        fwd = {c["outage_index"]: c["horizontal_m"] for c in cp
               if c["imu"] == "imu-ins15" and c["t_into_outage_s"] == t_in}
        smo = {c["outage_index"]: c["horizontal_m"] for c in cp
               if c["imu"] == "imu-ins15_smoothed" and c["t_into_outage_s"] == t_in}
        assert fwd and set(fwd) == set(smo)
        # at the end of an outage the smoother has the fix after it; inside, both ends
        assert np.median(list(smo.values())) < 0.5 * np.median(list(fwd.values()))
        assert max(smo.values()) < 1.0
    summary = res.metrics["summary"]
    assert summary["imu-ins15_smoothed"]["horizontal_rms_m"] < summary["imu-ins15"]["horizontal_rms_m"]


@pytest.fixture(scope="module")
def walk_floor_03(tmp_path_factory):
    """A GNSS velocity sigma floor of 0.3 m/s, the first heading by velocity matching: (10 s outages,
    GNSS on) results."""
    keys = ["imu.filter.ins15.vel_sigma_floor_mps=0.3", "imu.filter.ins15.heading_alignment=velocity_match"]
    return (_run(tmp_path_factory.mktemp("walk_f03"), keys),
            _run(tmp_path_factory.mktemp("walk_f03_on"), keys + [GNSS_ON]))


def test_with_a_03_mps_velocity_floor_the_velocity_matching_aligns_and_the_walk_holds(tmp_path, walk_floor_03):
    """docs/results.md, "First heading by velocity matching": with the course the walk never learns its
    heading at this floor (5 sigmas of the velocity are 2.1 m/s, above walking); the velocity matching
    learns it 23.0 s after the start, no NEES is over-confident (0.35 / 0.62, 0.30 / 0.82 measured,
    pessimistic: the floor is 6 times the receiver's sigmas) and the outages that start after the
    heading end within 5 m (2.67, 1.11 m at 10 s measured; the first starts at 20 s, unaligned)."""
    course = _run(tmp_path, ["imu.filter.ins15.vel_sigma_floor_mps=0.3", GNSS_ON])
    assert course.stats["ins15"]["imu"]["heading_init_t_s"] is None
    outages, gnss_on = walk_floor_03
    st = gnss_on.stats["ins15"]["imu"]
    assert st["heading_init_t_s"] is not None and st["heading_init_t_s"] - st["init_t_s"] < 25.0
    for res in walk_floor_03:
        for name in ("imu-ins15", "imu-ins15_smoothed"):
            assert res.metrics["summary"][name]["nees_horizontal_mean"] < 2.5, name
    t_heading = outages.stats["ins15"]["imu"]["heading_init_t_s"]
    after = {i for i, window in enumerate(outages.windows) if window[0] > t_heading}
    ends = [c["horizontal_m"] for c in outages.metrics["checkpoints"]
            if c["imu"] == "imu-ins15" and c["t_into_outage_s"] == 10.0 and c["outage_index"] in after]
    assert len(ends) >= 2 and max(ends) < 5.0
