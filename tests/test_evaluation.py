"""Evaluation against analytic cases; NEES and chi-square bounds against tables and statistics.

Reference trajectories and offset solutions are built with pymap3d (independent of
hybridnav.core.frames), so along/cross-track values are known exactly.
"""

import math

import numpy as np
import pymap3d
import pytest

from hybridnav.evaluation import (
    checkpoint_errors,
    chi2_bounds,
    chi2_quantile,
    errors_vs_reference,
    metrics_dict,
    ned_offsets,
    nees,
    summary,
)

LAT0, LON0, ALT0 = 37.5, 15.08, 50.0
T0 = 1339754400.0


def _straight(heading_deg, n=121, speed=10.0, dt=1.0):
    """Reference along a straight line at constant speed (tangent plane at the start)."""
    t = T0 + dt * np.arange(n)
    s = speed * (t - T0)
    psi = math.radians(heading_deg)
    lat, lon, alt = pymap3d.ned2geodetic(s * math.cos(psi), s * math.sin(psi), 0.0 * s, LAT0, LON0, ALT0)
    vn = np.full(n, speed * math.cos(psi))
    ve = np.full(n, speed * math.sin(psi))
    return t, np.asarray(lat), np.asarray(lon), np.asarray(alt), vn, ve


def _offset(lat, lon, alt, heading_rad, ahead, right, up):
    """Each point moved `ahead`, `right`, `up` metres in the tangent plane at that point."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    north = np.broadcast_to(ahead * c - right * s, lat.shape)
    east = np.broadcast_to(ahead * s + right * c, lat.shape)
    down = np.broadcast_to(-np.asarray(up, dtype=float), lat.shape)
    return tuple(np.asarray(v) for v in pymap3d.ned2geodetic(north, east, down, lat, lon, alt))


@pytest.mark.parametrize("heading_deg", [0.0, 90.0, 180.0, 270.0, 33.0])
@pytest.mark.parametrize("use_velocity", [True, False])
def test_along_cross_vertical_signs_on_straight_lines(heading_deg, use_velocity):
    t, lat, lon, alt, vn, ve = _straight(heading_deg)
    slat, slon, salt = _offset(lat, lon, alt, math.radians(heading_deg), 3.0, 2.0, 1.5)
    err = errors_vs_reference(t, slat, slon, salt, t, lat, lon, alt,
                              ref_vel_n=np.column_stack([vn, ve]) if use_velocity else None)
    assert err["valid"].all()
    # With the velocity (resolved in the start's tangent plane, as the offsets are) the result is
    # exact.  From position differences the direction is the true local one, which turns by the
    # meridian convergence (up to 1.5e-4 rad over this 1.2 km line off a meridian): 3 m x 1.5e-4.
    tol = 1e-6 if use_velocity else 5e-4
    np.testing.assert_allclose(err["along_track_m"], 3.0, atol=tol)
    np.testing.assert_allclose(err["cross_track_m"], 2.0, atol=tol)  # + right of travel
    np.testing.assert_allclose(err["vertical_m"], 1.5, atol=1e-6)  # + above
    np.testing.assert_allclose(err["horizontal_m"], math.hypot(3.0, 2.0), atol=1e-6)
    psi = math.radians(heading_deg)
    np.testing.assert_allclose(err["north_m"], 3.0 * math.cos(psi) - 2.0 * math.sin(psi), atol=1e-6)
    if heading_deg in (0.0, 180.0):  # along a meridian there is no convergence: exact either way
        np.testing.assert_allclose(err["cross_track_m"], 2.0, atol=1e-6)


def test_behind_and_left_are_negative():
    t, lat, lon, alt, vn, ve = _straight(90.0)
    slat, slon, salt = _offset(lat, lon, alt, math.pi / 2, -4.0, -1.0, -2.0)
    err = errors_vs_reference(t, slat, slon, salt, t, lat, lon, alt, ref_vel_n=np.column_stack([vn, ve, 0 * vn]))
    np.testing.assert_allclose(err["along_track_m"], -4.0, atol=1e-6)
    np.testing.assert_allclose(err["cross_track_m"], -1.0, atol=1e-6)
    np.testing.assert_allclose(err["vertical_m"], -2.0, atol=1e-6)


def test_curved_path_uses_the_local_direction_of_travel():
    # Clockwise circle (turning right) of radius 50 m, 1 deg per epoch.
    r = 50.0
    a = np.radians(np.arange(0.0, 360.0, 1.0))
    t = T0 + np.arange(a.size) * 0.5
    north, east = r * np.sin(a), r * (1 - np.cos(a))  # starts heading north, centre to the east
    lat, lon, alt = (np.asarray(v) for v in pymap3d.ned2geodetic(north, east, 0 * a, LAT0, LON0, ALT0))
    heading = a  # tangent direction of a clockwise circle that starts northwards
    slat, slon, salt = _offset(lat, lon, alt, heading, 1.0, 0.5, 0.0)
    err = errors_vs_reference(t, slat, slon, salt, t, lat, lon, alt)  # heading from differences
    # Central differences on a circle are parallel to the tangent; the one-sided ends are
    # off by half a step (0.5 deg), so drop them.
    np.testing.assert_allclose(err["along_track_m"][1:-1], 1.0, atol=2e-3)
    np.testing.assert_allclose(err["cross_track_m"][1:-1], 0.5, atol=2e-3)
    # A point 0.5 m right of a right-turning path is inside the circle: closer to its centre.
    np.testing.assert_allclose(np.degrees(np.unwrap(err["heading_rad"][1:-1])), np.arange(1.0, 359.0), atol=0.01)


def test_ned_offsets_match_pymap3d():
    rng = np.random.default_rng(2)
    lat0, lon0, h0 = rng.uniform(-80, 80, 50), rng.uniform(-180, 180, 50), rng.uniform(-100, 3000, 50)
    lat, lon, h = lat0 + rng.normal(0, 0.05, 50), lon0 + rng.normal(0, 0.05, 50), h0 + rng.normal(0, 50, 50)
    got = ned_offsets(lat, lon, h, lat0, lon0, h0)
    want = np.column_stack(pymap3d.geodetic2ned(lat, lon, h, lat0, lon0, h0))
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_solution_is_interpolated_to_reference_epochs_and_never_extrapolated():
    t_ref, lat, lon, alt, vn, ve = _straight(0.0, n=21)
    # Solution at 50 Hz, from 2.01 s to 15 s, exactly on the reference line, with a 3 s hole.
    t_sol = T0 + np.arange(2.01, 15.0, 0.02)
    t_sol = t_sol[(t_sol < T0 + 6.5) | (t_sol > T0 + 9.5)]
    s = 10.0 * (t_sol - T0)
    slat, slon, salt = pymap3d.ned2geodetic(s, 0 * s, 0 * s, LAT0, LON0, ALT0)
    err = errors_vs_reference(t_sol, slat, slon, salt, t_ref, lat, lon, alt, ref_vel_n=np.column_stack([vn, ve, 0 * vn]))
    sec = (err["t_s"] - T0).round().astype(int)
    expected_valid = (sec >= 3) & (sec <= 14) & ~((sec >= 7) & (sec <= 9))
    np.testing.assert_array_equal(err["valid"], expected_valid)
    np.testing.assert_allclose(err["horizontal_m"][expected_valid], 0.0, atol=1e-6)
    assert np.isnan(err["horizontal_m"][~expected_valid]).all()


def test_lever_arm_is_removed_with_the_reference_attitude():
    t, lat, lon, alt, vn, ve = _straight(0.0)
    # IMU 1 m forward, 0.5 m right and 0.3 m above (z down) the reference point; heading north.
    slat, slon, salt = _offset(lat, lon, alt, 0.0, 1.0, 0.5, 0.3)
    yaw = np.zeros(t.shape)
    with_arm = errors_vs_reference(t, slat, slon, salt, t, lat, lon, alt, ref_vel_n=np.column_stack([vn, ve, 0 * vn]),
                                   ref_yaw_rad=yaw, lever_arm_b_m=(1.0, 0.5, -0.3))
    np.testing.assert_allclose(with_arm["horizontal_m"], 0.0, atol=1e-6)
    np.testing.assert_allclose(with_arm["vertical_m"], 0.0, atol=1e-6)
    no_attitude = errors_vs_reference(t, slat, slon, salt, t, lat, lon, alt, lever_arm_b_m=(1.0, 0.5, -0.3))
    np.testing.assert_allclose(no_attitude["horizontal_m"], 0.0, atol=1e-6)  # level, yaw = travel
    without = errors_vs_reference(t, slat, slon, salt, t, lat, lon, alt)
    np.testing.assert_allclose(without["along_track_m"], 1.0, atol=1e-6)
    np.testing.assert_allclose(without["cross_track_m"], 0.5, atol=1e-6)
    # Heading east, rolled 90 deg right-side down: body z points north (left of travel).
    t, lat, lon, alt, vn, ve = _straight(90.0)
    slat, slon, salt = _offset(lat, lon, alt, math.pi / 2, 0.0, -0.7, 0.0)  # IMU 0.7 m left
    kwargs = dict(ref_vel_n=np.column_stack([vn, ve, 0 * vn]), ref_yaw_rad=np.full(t.shape, math.pi / 2), lever_arm_b_m=(0.0, 0.0, 0.7))
    rolled = errors_vs_reference(t, slat, slon, salt, t, lat, lon, alt, ref_roll_rad=np.full(t.shape, math.pi / 2), **kwargs)
    np.testing.assert_allclose(rolled["horizontal_m"], 0.0, atol=1e-6)
    np.testing.assert_allclose(rolled["vertical_m"], 0.0, atol=1e-6)
    level = errors_vs_reference(t, slat, slon, salt, t, lat, lon, alt, **kwargs)  # lever arm 0.7 m down
    np.testing.assert_allclose(level["cross_track_m"], -0.7, atol=1e-6)
    np.testing.assert_allclose(level["vertical_m"], 0.7, atol=1e-6)


def test_stationary_reference_holds_the_last_direction():
    t, lat, lon, alt, vn, ve = _straight(90.0, n=30)
    vn[10:20] = 0.0
    ve[10:20] = 0.0  # stopped: hold heading east
    lat[10:20], lon[10:20] = lat[9], lon[9]
    err = errors_vs_reference(t, lat, lon, alt, t, lat, lon, alt, ref_vel_n=np.column_stack([vn, ve, 0 * vn]))
    np.testing.assert_allclose(err["heading_rad"], math.pi / 2, atol=1e-12)
    still = errors_vs_reference(t, lat, lon, alt, t, lat[:1].repeat(30), lon[:1].repeat(30), alt)
    assert np.isnan(still["along_track_m"]).all() and np.isfinite(still["horizontal_m"]).all()


def _drift_case(ref_dt=1.0, ref_phase=0.0):
    """Straight north at 10 m/s; in the outage [60, 100) s the solution drifts ahead by 0.05 t^2."""
    n = int(150 / ref_dt)
    t_ref = T0 + ref_phase + ref_dt * np.arange(n)
    s_ref = 10.0 * (t_ref - T0)
    lat, lon, alt = (np.asarray(v) for v in pymap3d.ned2geodetic(s_ref, 0 * s_ref, 0 * s_ref, LAT0, LON0, ALT0))
    t_sol = T0 + np.arange(0.0, 150.0, 0.02)
    tau = np.clip(t_sol - (T0 + 60.0), 0.0, 40.0)
    s_sol = 10.0 * (t_sol - T0)
    blat, blon, balt = (np.asarray(v) for v in pymap3d.ned2geodetic(s_sol, 0 * s_sol, 0 * s_sol, LAT0, LON0, ALT0))
    # The drift is applied in the local frame of the true point (ahead = local north).
    slat, slon, salt = _offset(blat, blon, balt, 0.0, 0.05 * tau ** 2, 0.0, 0.01 * tau)
    return errors_vs_reference(t_sol, slat, slon, salt, t_ref, lat, lon, alt,
                               ref_vel_n=np.column_stack([np.full(n, 10.0), np.zeros(n)]))


def test_checkpoints_at_the_right_times_with_the_drift_of_that_time():
    err = _drift_case()
    cps, skipped = checkpoint_errors(err, "mti-faithful", [(T0 + 60.0, T0 + 100.0)], [10.0, 20.0, 30.0, 45.0], 0.5)
    assert [c["t_into_outage_s"] for c in cps] == [10.0, 20.0, 30.0]
    for c in cps:
        tau = c["t_into_outage_s"]
        assert c["t_s"] == T0 + 60.0 + tau and c["outage_index"] == 0 and c["outage_start_s"] == T0 + 60.0
        assert math.isclose(c["along_track_m"], 0.05 * tau ** 2, abs_tol=1e-4)
        assert math.isclose(c["vertical_m"], 0.01 * tau, abs_tol=1e-6)
        assert abs(c["cross_track_m"]) < 1e-6 and math.isclose(c["horizontal_m"], 0.05 * tau ** 2, abs_tol=1e-4)
    assert len(skipped) == 1 and skipped[0]["t_into_outage_s"] == 45.0 and "after the outage end" in skipped[0]["reason"]


def test_checkpoint_uses_nearest_epoch_within_half_an_interval():
    # Reference at 1 Hz with epochs at x.3 s: the checkpoint at 70 s uses 70.3 s (|0.3| <= 0.5).
    err = _drift_case(ref_phase=0.3)
    cps, skipped = checkpoint_errors(err, "mti-faithful", [(T0 + 60.0, T0 + 100.0)], [10.0], 0.5)
    assert not skipped and math.isclose(cps[0]["t_s"], T0 + 70.3)
    assert math.isclose(cps[0]["along_track_m"], 0.05 * 10.3 ** 2, abs_tol=1e-4)
    # Reference every 4 s (epochs 60, 64, 68, 72 ...): 70 s is 2 s from the nearest: skipped.
    err = _drift_case(ref_dt=4.0)
    cps, skipped = checkpoint_errors(err, "mti-faithful", [(T0 + 60.0, T0 + 100.0)], [10.0, 20.0], 0.5)
    assert [c["t_into_outage_s"] for c in cps] == [20.0]
    assert skipped[0]["t_into_outage_s"] == 10.0 and "no reference epoch within 0.500 s" in skipped[0]["reason"]


def test_summary_rms_and_max():
    err = _drift_case()
    out = summary(err)
    tau = np.clip(np.arange(150.0) - 60.0, 0.0, 40.0)
    h = 0.05 * tau ** 2
    assert out["n_epochs"] == 150
    assert math.isclose(out["horizontal_rms_m"], math.sqrt(np.mean(h ** 2)), rel_tol=1e-6)
    assert math.isclose(out["horizontal_max_m"], 80.0, rel_tol=1e-6)


def test_metrics_dict_collects_every_solution():
    err = _drift_case()
    doc = metrics_dict({"mti-faithful": err, "inemo-corrected": err}, [(T0 + 60.0, T0 + 100.0)], [10.0, 50.0], 0.5, "sim")
    assert [c["imu"] for c in doc["checkpoints"]] == ["mti-faithful", "inemo-corrected"]
    assert len(doc["skipped_checkpoints"]) == 2 and set(doc["summary"]) == {"mti-faithful", "inemo-corrected"}


# -- consistency --------------------------------------------------------------------------------

# Chi-square quantiles from standard tables (e.g. NIST/SEMATECH e-Handbook, table 1.3.6.7.4).
CHI2_TABLE = [
    (3, 0.05, 0.352), (3, 0.95, 7.815), (3, 0.025, 0.216), (3, 0.975, 9.348),
    (10, 0.025, 3.247), (10, 0.975, 20.483), (10, 0.05, 3.940), (10, 0.95, 18.307),
    (30, 0.05, 18.493), (30, 0.95, 43.773),
    (100, 0.025, 74.222), (100, 0.975, 129.561), (100, 0.05, 77.929), (100, 0.95, 124.342),
]


# Wilson-Hilferty's known accuracy: good in the upper tail, poor in the lower tail at few degrees
# of freedom, improving fast with dof (the NEES bounds use dof x runs, usually hundreds or more).
def _wh_tolerance(dof, p):
    if dof >= 30:
        return 5e-4
    if dof >= 10:
        return 1e-2
    return 1e-2 if p > 0.5 else 0.2


@pytest.mark.parametrize("dof, p, table", CHI2_TABLE)
def test_wilson_hilferty_against_tables(dof, p, table):
    assert math.isclose(chi2_quantile(p, dof), table, rel_tol=_wh_tolerance(dof, p))


def test_chi2_bounds_scale_with_runs():
    lo, hi = chi2_bounds(3, 50, 0.05)
    assert math.isclose(lo, chi2_quantile(0.025, 150) / 50) and math.isclose(hi, chi2_quantile(0.975, 150) / 50)
    assert lo < 3.0 < hi
    with pytest.raises(ValueError):
        chi2_quantile(1.0, 3)


def _random_spd(rng, n, k):
    a = rng.normal(size=(n, k, k))
    return a @ np.transpose(a, (0, 2, 1)) + 0.1 * np.eye(k)


def test_nees_of_a_consistent_gaussian_set_is_within_bounds():
    rng = np.random.default_rng(12345)
    n, k = 2000, 3
    cov = _random_spd(rng, n, k)
    err = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(n, k)))
    q = nees(err, cov)
    i = 17
    assert math.isclose(q[i], err[i] @ np.linalg.inv(cov[i]) @ err[i], rel_tol=1e-10)
    lo, hi = chi2_bounds(k, n, alpha=0.01)
    assert lo < q.mean() < hi
    # The same errors with covariances claimed four times too small: clearly inconsistent.
    assert nees(err, cov / 4.0).mean() > hi


def test_velocity_shape_is_checked():
    t, lat, lon, alt, vn, ve = _straight(0.0, n=5)
    with pytest.raises(ValueError, match=r"ref_vel_n must be \(N, 3\) NED"):
        errors_vs_reference(t, lat, lon, alt, t, lat, lon, alt, ref_vel_n=vn)


def test_nees_errors():
    with pytest.raises(ValueError, match="shape|must be"):
        nees(np.zeros((3, 2)), np.zeros((3, 3, 3)))
    cov = np.stack([np.eye(2), np.zeros((2, 2))])
    with pytest.raises(ValueError, match=r"singular covariance at epoch\(s\) \[1\]"):
        nees(np.ones((2, 2)), cov)


def test_errors_from_csv_files(tmp_path):
    # Through the file formats: a reference CSV with attitude in degrees and a solution CSV.
    from hybridnav.evaluation import errors_from_columns
    from hybridnav.io.csv_formats import read_reference_csv, read_solution_csv, write_reference_csv, write_solution_csv

    t, lat, lon, alt, vn, ve = _straight(90.0)
    slat, slon, salt = _offset(lat, lon, alt, math.pi / 2, 2.0, 1.0, 0.0)  # IMU 2 m ahead, 1 m right
    n = t.size
    write_reference_csv(tmp_path / "reference.csv", {
        "t_s": t, "lat_deg": lat, "lon_deg": lon, "alt_hae_m": alt, "vel_north_mps": vn, "vel_east_mps": ve,
        "vel_down_mps": np.zeros(n), "roll_deg": np.zeros(n), "pitch_deg": np.zeros(n), "yaw_deg": np.full(n, 90.0)})
    zeros = np.zeros(n)
    write_solution_csv(tmp_path / "solution_mti-faithful.csv", {
        "t_s": t, "lat_deg": slat, "lon_deg": slon, "alt_hae_m": salt, "vel_north_mps": vn, "vel_east_mps": ve,
        "vel_down_mps": zeros, "roll_deg": zeros, "pitch_deg": zeros, "yaw_deg": zeros + 90.0, "update": zeros,
        "sigma_north_m": zeros + 2.0, "sigma_east_m": zeros + 2.0, "sigma_down_m": zeros + 3.0,
        "acc_north_mps2": zeros, "acc_east_mps2": zeros})
    ref = read_reference_csv(tmp_path / "reference.csv").columns
    sol = read_solution_csv(tmp_path / "solution_mti-faithful.csv").columns
    err = errors_from_columns(sol, ref)
    # The files keep 10 decimals of a degree (11 um of latitude) for each of the two points.
    np.testing.assert_allclose(err["along_track_m"], 2.0, atol=3e-5)
    np.testing.assert_allclose(err["cross_track_m"], 1.0, atol=3e-5)
    np.testing.assert_allclose(summary(err)["nees_horizontal_mean"], (4.0 + 1.0) / 4.0, rtol=1e-5)
    at_imu = errors_from_columns(sol, ref, lever_arm_b_m=(2.0, 1.0, 0.0))
    np.testing.assert_allclose(at_imu["horizontal_m"], 0.0, atol=3e-5)


# ---------------------------------------------------------------- streaming (SolutionSampler)

def _streaming_case():
    rng = np.random.default_rng(7)
    t = 1000.0 + np.cumsum(np.full(3000, 0.01) + rng.uniform(-1e-3, 1e-3, 3000))
    t = np.delete(t, np.arange(1200, 1400))  # a 2 s gap: longer than max_gap_s
    n = len(t)
    sol = {"t_s": t, "lat_deg": 37.5 + 1e-5 * np.sin(t / 7.0), "lon_deg": 15.07 + 1e-5 * (t - t[0]),
           "alt_hae_m": 50.0 + np.cos(t), "sigma_north_m": 0.1 + 0.01 * np.arange(n) / n,
           "sigma_east_m": np.full(n, 0.2), "sigma_down_m": np.full(n, 0.3)}
    # reference at 4 Hz, with epochs exactly on solution samples, before and after the solution
    ref_t = np.unique(np.concatenate([np.arange(990.0, 1035.0, 0.25), t[[0, 1, 499, 500, 1199, 1200, n - 1]]]))
    ref = {"t_s": ref_t, "lat_deg": 37.5 + 1e-5 * np.sin(ref_t / 7.0) + 1e-6,
           "lon_deg": 15.07 + 1e-5 * (ref_t - t[0]), "alt_hae_m": 50.0 + np.cos(ref_t),
           "vel_north_mps": np.cos(ref_t / 5.0) * 3.0, "vel_east_mps": np.full(len(ref_t), 1.0),
           "yaw_deg": np.full(len(ref_t), 20.0)}
    return sol, ref


@pytest.mark.parametrize("chunk", [1, 7, 500, 10000])
def test_the_streaming_sampler_gives_the_whole_solution_errors_bit_for_bit(chunk):
    """Chunks (boundaries on reference epochs included) -> exactly errors_from_columns of the whole."""
    from hybridnav.evaluation import SolutionSampler

    sol, ref = _streaming_case()
    from hybridnav.evaluation import errors_from_columns

    whole = errors_from_columns(sol, ref, lever_arm_b_m=(0.5, -0.2, 0.1))
    sampler = SolutionSampler(ref, lever_arm_b_m=(0.5, -0.2, 0.1))
    n = len(sol["t_s"])
    sampler.push({k: v[:0] for k, v in sol.items()})  # an empty chunk is allowed
    for a in range(0, n, chunk):
        sampler.push({k: v[a:a + chunk] for k, v in sol.items()})
    got = sampler.errors()
    assert set(got) == set(whole)
    for key in whole:
        np.testing.assert_array_equal(got[key], whole[key], err_msg=key)
    # the case covers what it should: epochs outside, in the gap, and on samples
    assert not whole["valid"][0] and whole["valid"].sum() > 100
    assert (~whole["valid"] & (ref["t_s"] > sol["t_s"][0]) & (ref["t_s"] < sol["t_s"][-1])).any()


def test_the_streaming_sampler_refuses_time_going_back():
    from hybridnav.evaluation import SolutionSampler

    sol, ref = _streaming_case()
    sampler = SolutionSampler(ref)
    sampler.push({k: v[10:20] for k, v in sol.items()})
    with pytest.raises(ValueError, match="increase"):
        sampler.push({k: v[5:30] for k, v in sol.items()})


def _drifting_north(n_ref=21, update_at_s=10.0):
    """A reference going north at 10 m/s (1 Hz epochs) and a 10 Hz solution 0.2 m/s faster than it
    (its velocity column says so) until a fix at ``update_at_s`` puts it back on the reference."""
    t_ref = T0 + np.arange(n_ref, dtype=float)
    ref_lat, ref_lon, ref_alt = pymap3d.ned2geodetic(10.0 * (t_ref - T0), 0.0, 0.0, LAT0, LON0, ALT0)
    t = T0 + 0.1 * np.arange(10 * (n_ref - 1) + 1)
    rel = t - T0
    ahead = np.where(rel < update_at_s, 0.2 * rel, 0.0)
    lat, lon, alt = pymap3d.ned2geodetic(10.0 * rel + ahead, 0.0, 0.0, LAT0, LON0, ALT0)
    sol = {"t_s": t, "lat_deg": np.asarray(lat), "lon_deg": np.asarray(lon), "alt_hae_m": np.asarray(alt),
           "vel_north_mps": np.where(rel < update_at_s, 10.2, 10.0), "vel_east_mps": np.zeros(len(t)),
           "vel_down_mps": np.zeros(len(t))}
    ref = {"t_s": t_ref, "lat_deg": np.asarray(ref_lat), "lon_deg": np.asarray(ref_lon),
           "alt_hae_m": np.asarray(ref_alt), "vel_north_mps": np.full(n_ref, 10.0), "vel_east_mps": np.zeros(n_ref)}
    return sol, ref


def test_the_end_of_a_window_is_measured_before_the_first_fix_after_it_is_used():
    """At the fix ending a window the row has used it (error 0 here); the drift is the a-priori one:
    the last row before the fix carried over 0.1 s with its own velocity, 0.2 m/s x 10 s = 2 m ahead."""
    from hybridnav.evaluation import SolutionSampler

    sol, ref = _drifting_north()
    sampler = SolutionSampler(ref)
    for a in range(0, len(sol["t_s"]), 37):
        sampler.push({k: v[a:a + 37] for k, v in sol.items()})
    errors = sampler.errors()
    k_fix = 10
    assert errors["horizontal_m"][k_fix] == pytest.approx(0.0, abs=1e-6)  # the row after the update
    assert errors["before_update"]["along_track_m"][k_fix] == pytest.approx(2.0, abs=1e-6)
    assert errors["before_update"]["along_track_m"][5] == pytest.approx(1.0, abs=1e-6)  # = the row itself there
    cps, skipped = checkpoint_errors(errors, "a-corrected", [(T0, T0 + 10.0)], [5.0, 10.0], 0.5)
    assert skipped == []
    assert [round(c["along_track_m"], 6) for c in cps] == [1.0, 2.0]
    assert [c.get("before_update", False) for c in cps] == [False, True]


def test_a_reference_epoch_between_two_segments_has_no_error():
    """A filter restarted (``segment`` 0 then 1): an epoch between its segments, 0.6 s apart (less than
    max_gap_s), is not interpolated across the restart; without the column it would be."""
    from hybridnav.evaluation import SolutionSampler, errors_from_columns

    sol, ref = _drifting_north()
    keep = (sol["t_s"] <= T0 + 5.0 + 1e-9) | (sol["t_s"] >= T0 + 5.6 - 1e-9)
    sol = {k: v[keep] for k, v in sol.items()}
    sol["segment"] = np.where(sol["t_s"] > T0 + 5.3, 1.0, 0.0)
    ref = dict(ref)
    ref_t = np.sort(np.append(ref["t_s"], T0 + 5.3))
    lat, lon, alt = pymap3d.ned2geodetic(10.0 * (ref_t - T0), 0.0, 0.0, LAT0, LON0, ALT0)
    ref = {"t_s": ref_t, "lat_deg": np.asarray(lat), "lon_deg": np.asarray(lon), "alt_hae_m": np.asarray(alt)}
    k = int(np.flatnonzero(ref_t == T0 + 5.3)[0])
    whole = errors_from_columns(sol, ref)
    sampler = SolutionSampler(ref)
    for a in range(0, len(sol["t_s"]), 11):
        sampler.push({key: v[a:a + 11] for key, v in sol.items()})
    for errors in (whole, sampler.errors()):
        assert not errors["valid"][k] and errors["valid"][k - 1] and errors["valid"][k + 1]
    assert not sampler.errors()["before_update"]["valid"][k]
    joined = errors_from_columns({key: v for key, v in sol.items() if key != "segment"}, ref)
    assert joined["valid"][k]
