"""core/ins15_filter.py: the first heading from the course of GNSS positions and from a GNSS velocity.

References: a weighted least-squares line fitted here with numpy (``np.linalg.lstsq`` on the
whitened design matrix, its covariance ``(A' W A)^-1``), the fixes made from an analytic straight
track with seeded white noise, and the chi-square distribution of the fitted speed of a vehicle at
rest (``|v|^2 / sigma_v^2`` is chi-square with 2 degrees of freedom).
"""

import math

import numpy as np
import pytest

from hybridnav.core import ekf
from hybridnav.core import ins15 as k
from hybridnav.core import ins15_filter as f
from hybridnav.core.frames import curvilinear_offset_from_geodetic

LAT0_RAD = math.radians(45.0)
LON0_RAD = math.radians(7.6)
H_M = 250.0
R_N_M = 6367500.0  # only to place the fixes; the fit uses the curvilinear offsets of frames.py


def _fcfg(heading_sigmas=3.0, window_s=30.0, speed_mps=0.0):
    fcfg = np.zeros(f.FC_SIZE)
    fcfg[f.FC_HEADING_SIGMAS] = heading_sigmas
    fcfg[f.FC_COURSE_WINDOW_S] = window_s
    fcfg[f.FC_HEADING_SPEED_MPS] = speed_mps
    fcfg[f.FC_HEADING_SIDESLIP_RAD] = f.SIDESLIP_RAD
    return fcfg


def _fixes(n, speed_mps, course_rad, sigma_m, seed, dt_s=1.0):
    """Times and geodetic positions of a straight track at ``speed_mps`` on ``course_rad`` with white noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt_s
    north = speed_mps * t * math.cos(course_rad) + sigma_m * rng.standard_normal(n)
    east = speed_mps * t * math.sin(course_rad) + sigma_m * rng.standard_normal(n)
    lat = LAT0_RAD + north / R_N_M
    lon = LON0_RAD + east / (R_N_M * math.cos(LAT0_RAD))
    return t, lat, lon


def _numpy_fit(t, lat, lon, sigma_m, newest, degree=1):
    """Weighted least squares of p = p0 + v t (+ b t^2) over the newest ``newest`` fixes, t from the
    newest: (v_n, v_e, sigma_v) at the newest fix."""
    t = t[-newest:]
    pts = [curvilinear_offset_from_geodetic(a, b, H_M, lat[-1], lon[-1], H_M) for a, b in zip(lat[-newest:],
                                                                                        lon[-newest:])]
    a = np.column_stack([(t - t[-1]) ** p for p in range(degree + 1)]) / sigma_m
    v = []
    for axis in (0, 1):
        y = np.array([p[axis] for p in pts]) / sigma_m
        v.append(np.linalg.lstsq(a, y, rcond=None)[0][1])
    cov = np.linalg.inv(a.T @ a)
    return v[0], v[1], math.sqrt(cov[1, 1])


def _push_all(fcfg, fs, t, lat, lon, sigma_m):
    for i in range(len(t)):
        f._course_push(fcfg, fs, t[i], lat[i], lon[i], sigma_m)


def test_course_fit_is_the_weighted_least_squares_line_of_the_shortest_span_that_shows_motion():
    fcfg = _fcfg()
    sigma_m = 2.0
    t, lat, lon = _fixes(30, 0.3, math.radians(60.0), sigma_m, seed=4)
    fs = np.zeros(f.FS_SIZE)
    _push_all(fcfg, fs, t, lat, lon, sigma_m)
    course, sig_course, qn, qe, sig_q, used = f.course_fit(fcfg, fs, H_M)
    assert used >= 4
    vn, ve, sig_v = _numpy_fit(t, lat, lon, sigma_m, used)
    assert course == pytest.approx(math.atan2(ve, vn), abs=1e-9)
    assert sig_course == pytest.approx(math.atan2(sig_v, math.hypot(vn, ve)), rel=1e-9)
    # the velocity at the newest fix: the parabola's
    assert (qn, qe, sig_q) == pytest.approx(_numpy_fit(t, lat, lon, sigma_m, used, degree=2), rel=1e-7, abs=1e-10)
    speed = math.hypot(vn, ve)
    assert speed >= 3.0 * sig_v
    # the shortest: one fix fewer does not pass the test
    shorter = _numpy_fit(t, lat, lon, sigma_m, used - 1) if used > 2 else (0.0, 0.0, math.inf)
    assert math.hypot(shorter[0], shorter[1]) < 3.0 * shorter[2]
    # the course it gives is within 3 of its own sigmas of the truth
    course_err = math.remainder(math.atan2(ve, vn) - math.radians(60.0), 2 * math.pi)
    assert abs(course_err) < 3.0 * math.atan2(sig_v, speed)


def test_the_course_ring_keeps_only_the_window_and_a_time_going_back_restarts_it():
    fcfg = _fcfg(window_s=10.0)
    fs = np.zeros(f.FS_SIZE)
    for i in range(100):
        f._course_push(fcfg, fs, float(i), LAT0_RAD, LON0_RAD, 1.0)
    assert fs[f.FS_COURSE_N] == 11  # t = 89 ... 99: within 10 s of the newest
    fcfg = _fcfg(window_s=1000.0)
    for i in range(100, 200):
        f._course_push(fcfg, fs, float(i), LAT0_RAD, LON0_RAD, 1.0)
    assert fs[f.FS_COURSE_N] == f.COURSE_MAX
    f._course_push(fcfg, fs, 50.0, LAT0_RAD, LON0_RAD, 1.0)
    assert fs[f.FS_COURSE_N] == 1


def test_a_vehicle_at_rest_gets_a_course_by_chance_as_the_chi_square_tails_say():
    """At rest each fitted speed is noise (``|v|^2 / sigma_v^2`` chi-square with 2 degrees of
    freedom, ``P(> k^2) = exp(-k^2 / 2)``), tested at every fix over every span: over 300 seeded
    standstills of 30 fixes, 3 sigmas pass by chance in most runs (the many spans tested), 5
    sigmas (the default, ``heading_sigmas``) in almost none."""
    sigma_m = 3.0
    share = {}
    for heading_sigmas in (3.0, 5.0):
        fcfg = _fcfg(heading_sigmas=heading_sigmas)
        aligned = 0
        for seed in range(300):
            t, lat, lon = _fixes(30, 0.0, 0.0, sigma_m, seed=1000 + seed)
            fs = np.zeros(f.FS_SIZE)
            for i in range(len(t)):
                f._course_push(fcfg, fs, t[i], lat[i], lon[i], sigma_m)
                if f.course_fit(fcfg, fs, H_M)[5]:
                    aligned += 1
                    break
        share[heading_sigmas] = aligned / 300
    # one test at 3 sigmas fails 1.1 % of the time; 29 fixes x up to 29 spans make it likely
    assert share[3.0] > 0.3, share
    # at 5 sigmas one test fails 3.7e-6 of the time: even 29 x 29 independent tests stay under 0.4 %
    assert share[5.0] <= 29 * 29 * math.exp(-12.5), share


def _first_course_after_moving_off_s(window_s, speed_mps=0.2, wait_s=20.0, sigma_m=2.0):
    """Noise-free fixes at 1 Hz (their stated sigma ``sigma_m``) of a vehicle at rest for ``wait_s``
    that then moves off at ``speed_mps`` (instantly): seconds from the move-off to the first course
    at the default 5 sigmas (inf: none within 60 s)."""
    fcfg = _fcfg(heading_sigmas=5.0, window_s=window_s)
    fs = np.zeros(f.FS_SIZE)
    for i in range(int(wait_s) + 60):
        along = speed_mps * max(i - wait_s, 0.0)
        f._course_push(fcfg, fs, float(i), LAT0_RAD + along / R_N_M, LON0_RAD, sigma_m)
        if f.course_fit(fcfg, fs, H_M)[5]:
            return i - wait_s
    return math.inf


def test_a_slow_vehicle_needs_the_rest_before_it_in_the_fit_to_pass_five_sigmas_within_30_s():
    """At 0.2 m/s with 2 m of noise the fitted speed of a span of N fixes has sigma
    ``2 / sqrt(N (N^2 - 1) / 12)`` m/s: 31 fixes of motion give 0.040 m/s, so 5 sigmas are 0.20 m/s,
    the speed itself; a 30 s window (at most 31 fixes) never passes without the noise's help
    (noise-free 4.98 sigmas at best: slow_alignment.py's 0.2 m/s robot aligned 21-44 s after moving
    off).  A 45 s window (the default since 2026-12-24) also fits the rest before the move-off:
    the line's mean speed is lower but its sigma much smaller, and it passes 25 s after."""
    assert _first_course_after_moving_off_s(30.0) == math.inf
    assert _first_course_after_moving_off_s(45.0) == 25.0
    # at rest, the longer window makes a chance course no likelier (measured over 2,000 standstills
    # of 90 fixes at 3 m: 12 at 30 s and 12 at 45 s, the 5-sigma test of 30 fixes above: 5)
    aligned = {30.0: 0, 45.0: 0}
    for window_s in aligned:
        fcfg = _fcfg(heading_sigmas=5.0, window_s=window_s)
        for seed in range(300):
            t, lat, lon = _fixes(90, 0.0, 0.0, 3.0, seed=5000 + seed)
            fs = np.zeros(f.FS_SIZE)
            for i in range(len(t)):
                f._course_push(fcfg, fs, t[i], lat[i], lon[i], 3.0)
                if f.course_fit(fcfg, fs, H_M)[5]:
                    aligned[window_s] += 1
                    break
    assert aligned[45.0] <= aligned[30.0] + 3, aligned
    assert aligned[45.0] <= 90 * 45 * math.exp(-12.5) * 300, aligned


def _filter(n=k.N_STATE_BASE):
    """A filter at rest at the origin, heading unknown (the host's buffers, zero process noise)."""
    fcfg = _fcfg(heading_sigmas=3.0, speed_mps=0.0)
    fcfg[f.FC_REANCHOR_M] = 2000.0
    fcfg[f.FC_SMOOTHER_INTERVAL_S] = 1.0
    fs = np.zeros(f.FS_SIZE)
    nom = np.zeros(k.NOM_SIZE)
    P = np.zeros(n * n)
    prm = np.zeros(k.PRM_SIZE)
    phi = np.zeros(n * n)
    hist = (np.zeros(1), np.zeros(k.NOM_SIZE), np.zeros(n * n), np.zeros(n * n), np.zeros(n * n), np.zeros(n))
    f.filter_initialise(fcfg, fs, nom, P, n, prm, phi, hist, 0.0, math.degrees(LAT0_RAD), math.degrees(LON0_RAD),
                        H_M, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, 2.0, 1.0, 0.05, math.pi, 0.01, 0.1, 0.0, 0.0)
    return fcfg, fs, nom, P, n, phi, hist


def test_positions_alone_give_the_heading_with_the_course_sigma_and_reset_the_velocity():
    fcfg, fs, nom, P, n, phi, hist = _filter()
    dx = np.zeros(n)
    sigma_m = 2.0
    course = math.radians(-135.0)
    t, lat, lon = _fixes(40, 0.4, course, sigma_m, seed=11)
    for i in range(len(t)):
        out = f.course_from_positions(fcfg, fs, nom, P, n, phi, dx, t[i], lat[i], lon[i], sigma_m, hist)
        if out == f.OUT_HEADING_INIT:
            break
    assert out == f.OUT_HEADING_INIT and fs[f.FS_HEADING] == 1.0
    course, sig_course, vn, ve, sig_v, used = f.course_fit(fcfg, fs, H_M)
    yaw = math.atan2(2 * (nom[k.NOM_Q] * nom[k.NOM_Q + 3] + nom[k.NOM_Q + 1] * nom[k.NOM_Q + 2]),
                     1 - 2 * (nom[k.NOM_Q + 2] ** 2 + nom[k.NOM_Q + 3] ** 2))
    assert yaw == pytest.approx(course, abs=1e-9)
    expected_sigma = math.hypot(sig_course, f.SIDESLIP_RAD)
    assert math.sqrt(P[(k.ATT + 2) * n + k.ATT + 2]) == pytest.approx(expected_sigma, rel=1e-12)
    assert (nom[k.NOM_VEL], nom[k.NOM_VEL + 1]) == pytest.approx((vn, ve), abs=1e-12)
    assert P[k.VEL * n + k.VEL] == pytest.approx(max(sig_v, f.COURSE_VEL_SIGMA_MPS) ** 2, rel=1e-12)
    # aligned within 30 s at 0.4 m/s with 2 m of noise, and the course within 3 sigma of the truth
    assert t[i] <= 30.0
    assert abs(math.remainder(yaw - course, 2 * math.pi)) < 3.0 * expected_sigma


def test_a_slow_gnss_velocity_gives_the_heading_once_above_its_noise():
    fcfg, fs, nom, P, n, phi, hist = _filter()
    scr = (np.zeros(n), np.zeros(6), np.zeros(6 * n), np.zeros(36), np.zeros(ekf.update_work_size(n, 6)),
           np.zeros(n * n))
    gate = np.zeros(7)
    rq = np.zeros(f.RQ_SIZE)
    # 0.25 m/s with a 0.1 m/s sigma per axis: 1.77 of sqrt(2) x 0.1 -> no heading
    out, _ = f.update_gnss_velocity(fcfg, fs, nom, P, n, phi, scr, gate, rq, 1.0, 0.0, 0.25, 0.0, 0.1, 0.1, 0.1,
                                    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, hist)
    assert out == f.OUT_RESET_UNALIGNED and fs[f.FS_HEADING] == 0.0
    # 0.45 m/s: 3.2 sigmas -> the heading (east), sigma atan(0.141 / 0.45) with the sideslip
    out, _ = f.update_gnss_velocity(fcfg, fs, nom, P, n, phi, scr, gate, rq, 2.0, 0.0, 0.45, 0.0, 0.1, 0.1, 0.1,
                                    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, hist)
    assert out == f.OUT_HEADING_INIT and fs[f.FS_HEADING] == 1.0
    expected = math.hypot(math.atan2(math.sqrt(0.02), 0.45), f.SIDESLIP_RAD)
    assert math.sqrt(P[(k.ATT + 2) * n + k.ATT + 2]) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("sideslip_deg", [0.0, 2.0, 6.0])
def test_the_sideslip_allowance_is_the_scenario_keys(sideslip_deg):
    """``[imu.filter.ins15] heading_sideslip_deg`` (default 2) reaches the filter: the first heading's sigma
    from a GNSS velocity is the course's ``atan(sigma_v / speed)`` with the allowance in quadrature."""
    from hybridnav.fusion.ins import filter_settings
    from hybridnav.scenario import Ins15Settings, ins15_config
    settings = {} if sideslip_deg == 2.0 else {"heading_sideslip_deg": sideslip_deg}
    fcfg_cfg, _prm, _gate = filter_settings(ins15_config(Ins15Settings(**settings)))
    assert fcfg_cfg[f.FC_HEADING_SIDESLIP_RAD] == pytest.approx(math.radians(sideslip_deg), rel=1e-15)
    fcfg, fs, nom, P, n, phi, hist = _filter()
    fcfg[f.FC_HEADING_SIDESLIP_RAD] = fcfg_cfg[f.FC_HEADING_SIDESLIP_RAD]
    scr = (np.zeros(n), np.zeros(6), np.zeros(6 * n), np.zeros(36), np.zeros(ekf.update_work_size(n, 6)),
           np.zeros(n * n))
    out, _ = f.update_gnss_velocity(fcfg, fs, nom, P, n, phi, scr, np.zeros(7), np.zeros(f.RQ_SIZE), 2.0, 0.0, 0.45,
                                    0.0, 0.1, 0.1, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, hist)
    assert out == f.OUT_HEADING_INIT
    expected = math.hypot(math.atan2(math.sqrt(0.02), 0.45), math.radians(sideslip_deg))
    assert math.sqrt(P[(k.ATT + 2) * n + k.ATT + 2]) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("value", [-1.0, 50.0, float("nan")])
def test_a_bad_sideslip_allowance_is_refused_naming_the_key(value):
    from hybridnav.scenario import Ins15Settings
    with pytest.raises(ValueError, match="heading_sideslip_deg"):
        Ins15Settings(heading_sideslip_deg=value)


def test_setting_the_heading_turns_the_tilt_covariance_with_the_attitude():
    """Roll and pitch are kept as Euler angles, so the nav-frame tilt error turns with the new yaw.

    The independent reference: the tilt error of a true attitude (roll and pitch off by small
    angles) against the estimate before the heading (yaw 0, the true yaw unknown: the truth taken
    at yaw 0) and after it (the true yaw), each from ``attitude_error``; a linear map between them
    is what the covariance must follow."""
    from hybridnav.core.rotation import quat_from_euler

    roll, pitch, yaw_new = math.radians(2.0), math.radians(-3.0), math.radians(130.0)
    d_roll, d_pitch = math.radians(0.2), math.radians(-0.1)
    # the map from the old tilt error to the new one, column by column
    cols = []
    for dr, dp in ((d_roll, 0.0), (0.0, d_pitch)):
        old = k.attitude_error(quat_from_euler(roll + dr, pitch + dp, 0.0), quat_from_euler(roll, pitch, 0.0))
        new = k.attitude_error(quat_from_euler(roll + dr, pitch + dp, yaw_new), quat_from_euler(roll, pitch, yaw_new))
        cols.append((np.array(old[:2]), np.array(new[:2])))
    A_old = np.column_stack([c[0] for c in cols])
    A_new = np.column_stack([c[1] for c in cols])
    M = A_new @ np.linalg.inv(A_old)  # psi_new = M psi_old (first order)
    fcfg, fs, nom, P, n, phi, hist = _filter()
    f._set_attitude(nom, roll, pitch, 0.0)
    rng = np.random.default_rng(3)
    L = rng.normal(size=(n, n))
    P[:] = (L @ L.T).ravel()  # a full covariance: tilt correlated with everything
    P_before = P.reshape(n, n).copy()
    f.set_heading(fcfg, fs, nom, P, n, phi, yaw_new, math.radians(2.0), hist)
    P_after = P.reshape(n, n)
    T = np.eye(n)
    T[k.ATT:k.ATT + 2, k.ATT:k.ATT + 2] = M
    expected = T @ P_before @ T.T
    a = k.ATT + 2
    expected[a, :] = expected[:, a] = 0.0
    expected[a, a] = math.radians(2.0) ** 2
    assert np.allclose(P_after, expected, rtol=1e-3, atol=1e-3 * np.abs(P_before).max())
    # and the map is the rotation by the yaw change, not the identity
    assert M == pytest.approx(np.array([[math.cos(yaw_new), -math.sin(yaw_new)],
                                        [math.sin(yaw_new), math.cos(yaw_new)]]), abs=2e-3)
