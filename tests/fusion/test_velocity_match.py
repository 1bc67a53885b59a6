"""The first heading of a body not tied to its travel: ins15's velocity matching (``heading_alignment``).

References: the 2-D orthogonal Procrustes (Kabsch) rotation computed here with numpy's SVD; the
spread of the fitted angle over a seeded Monte Carlo of the noise model the fit assumes; and a
simulated handheld-like run (:func:`hybridnav.sim.trajectory.build_trajectory`: exact truth)
whose IMU is yawed 100 deg from its travel, where the course alignment is that far off at first.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from pipeline_helpers import config, ins15_imu

from hybridnav.core import ins15_filter as f
from hybridnav.core.constants import STANDARD_GRAVITY_MPS2, deg_to_rad, rad_to_deg
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.core.rotation import wrap_pi
from hybridnav.core.stream import IM_ACC, IM_GYRO, IM_SIZE, IM_STALE, IM_T, ROW_ATT, ROW_SIG_ATT, ROW_T
from hybridnav.fusion.pipeline import Pipeline
from hybridnav.runner.sinks import RecordSink
from hybridnav.scenario import Ins15Settings, ScenarioError, scenario_from_dict
from hybridnav.sensors.records import GnssFix
from hybridnav.sim.trajectory import build_trajectory


def _rot(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _fcfg(window_s=45.0, heading_sigmas=5.0, vrw=0.0):
    fcfg = np.zeros(f.FC_SIZE)
    fcfg[f.FC_COURSE_WINDOW_S] = window_s
    fcfg[f.FC_HEADING_SIGMAS] = heading_sigmas
    fcfg[f.FC_VRW] = vrw
    fcfg[f.FC_HEADING_ALIGNMENT] = f.HEADING_VELOCITY_MATCH
    fcfg[f.FC_HEADING_SIDESLIP_RAD] = f.SIDESLIP_RAD
    return fcfg


def _fs():
    fs = np.zeros(f.FS_SIZE)
    fs[f.FS_VM_T] = math.nan
    return fs


def _push_fixes(fcfg, fs, t, vel_true, dpsi, sigma_v, rng):
    """The fixes' velocities (truth plus white noise) and, between them, the velocity change of a
    mechanisation whose yaw is off by ``-dpsi`` (``m = R(-dpsi) dv``), in the filter's order: the
    nominal velocity before the reset into the ring, then the nominal velocity after it (the fix's)."""
    gnss = vel_true + sigma_v * rng.standard_normal(vel_true.shape)
    mech = _rot(-dpsi) @ np.diff(vel_true, axis=0).T
    for j in range(len(t)):
        before = gnss[j - 1] + mech[:, j - 1] if j > 0 else gnss[0]
        f._vm_push(fcfg, fs, t[j], before[0], before[1], gnss[j, 0], gnss[j, 1], sigma_v * sigma_v)
        fs[f.FS_VM_MECH] = gnss[j, 0]
        fs[f.FS_VM_MECH + 1] = gnss[j, 1]
    return gnss, mech


def _walk_velocities(n, rng, dt_s=1.0):
    """A smooth, turning horizontal velocity at walking speed (north, east) [m/s]."""
    t = np.arange(n) * dt_s
    heading = 0.6 * np.sin(0.4 * t) + 0.05 * t
    speed = 1.2 + 0.3 * np.sin(0.7 * t + rng.uniform(0, 6))
    return t, np.column_stack([speed * np.cos(heading), speed * np.sin(heading)])


def test_the_fit_is_the_least_squares_rotation_between_the_velocity_changes():
    """4 Hz fixes: the intervals span VM_MIN_INTERVAL_S (0.5 s, 2 steps), their velocity changes the sums."""
    rng = np.random.default_rng(11)
    dpsi = deg_to_rad(100.0)
    t, vel = _walk_velocities(241, rng, dt_s=0.25)
    fcfg = _fcfg(window_s=100.0)
    fs = _fs()
    gnss, mech = _push_fixes(fcfg, fs, t, vel, dpsi, 0.05, rng)
    est, sigma, used = f.velocity_match_fit(fcfg, fs, t[-1], 0.0, 0.0, 0.0, 0.0, 0.0)
    assert f.VM_MIN_INTERVAL_S == 0.5 and used == 120
    # the Procrustes rotation of the same pairs by numpy's SVD (Kabsch): R = V U^T of H = sum m g^T
    g = (gnss[2::2] - gnss[:-2:2]).T
    mech = mech.reshape(2, 120, 2).sum(axis=2)
    u, _s, vt = np.linalg.svd(mech @ g.T)
    r = vt.T @ u.T
    assert np.linalg.det(r) > 0.0
    assert est == pytest.approx(math.atan2(r[1, 0], r[0, 0]), abs=1e-12)
    # it is also the minimum of the squared residual over the angle
    grid = est + np.linspace(-0.01, 0.01, 201)
    cost = [np.sum((g - _rot(a) @ mech) ** 2) for a in grid]
    assert np.argmin(cost) == 100
    assert abs(wrap_pi(est - dpsi)) < 4.0 * sigma


def test_the_fits_sigma_is_the_spread_of_its_angle_over_seeded_noise():
    """The velocity noise of a fix enters the two intervals it bounds with opposite signs (on a smooth
    trajectory it mostly cancels), which the sigma accounts for."""
    rng = np.random.default_rng(12)
    dpsi = deg_to_rad(-70.0)
    fcfg = _fcfg()
    errors = []
    sigmas = []
    t, vel = _walk_velocities(40, rng)
    for _ in range(400):
        fs = _fs()
        _push_fixes(fcfg, fs, t, vel, dpsi, 0.1, rng)
        est, sigma, _used = f.velocity_match_fit(fcfg, fs, t[-1], 0.0, 0.0, 0.0, 0.0, 0.0)
        errors.append(wrap_pi(est - dpsi))
        sigmas.append(sigma)
    errors = np.array(errors)
    sigmas = np.array(sigmas)
    spread = np.std(errors)
    assert abs(np.mean(errors)) < 3.0 * spread / math.sqrt(len(errors))
    assert np.median(sigmas) == pytest.approx(spread, rel=0.2)
    assert 0.8 < math.sqrt(np.mean((errors / sigmas) ** 2)) < 1.2


def test_the_window_drops_old_intervals_and_a_broken_interval_is_not_used():
    rng = np.random.default_rng(13)
    t, vel = _walk_velocities(40, rng)
    fcfg = _fcfg(window_s=5.0)
    fs = _fs()
    _push_fixes(fcfg, fs, t, vel, 0.3, 0.05, rng)
    # intervals of 1 s (1 Hz fixes, each step at least VM_MIN_INTERVAL_S) starting within 5 s of the newest fix
    assert f.velocity_match_fit(fcfg, fs, t[-1], 0.0, 0.0, 0.0, 0.0, 0.0)[2] == 5
    # a static levelling or a velocity zeroed in between: the open interval ends unused
    fs[f.FS_VM_T] = math.nan
    f._vm_push(fcfg, fs, t[-1] + 1.0, 0.0, 0.0, 0.0, 0.0, 0.01)
    assert f.velocity_match_fit(fcfg, fs, t[-1] + 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)[2] == 4
    # and a step longer than VM_MAX_INTERVAL_S (a GNSS outage: the unaligned INS ran free) closes none
    f._vm_push(fcfg, fs, t[-1] + 1.0 + f.VM_MAX_INTERVAL_S + 0.5, 0.0, 0.0, 0.0, 0.0, 0.01)
    assert f.velocity_match_fit(fcfg, fs, t[-1] + 4.0, 0.0, 0.0, 0.0, 0.0, 0.0)[2] == 1  # the window: 1 left


def test_the_gyro_bias_about_the_vertical_widens_the_sigma_with_the_age_of_the_excitation():
    rng = np.random.default_rng(14)
    t, vel = _walk_velocities(40, rng)
    fcfg = _fcfg()
    fs = _fs()
    _push_fixes(fcfg, fs, t, vel, 0.3, 0.05, rng)
    _e, s0, _n = f.velocity_match_fit(fcfg, fs, t[-1], 0.0, 0.0, 0.0, 0.0, 0.0)
    _e, s1, _n = f.velocity_match_fit(fcfg, fs, t[-1] + 10.0, 0.0, deg_to_rad(0.1) ** 2, 0.0, 0.0, 0.0)
    # the excitation-weighted mean time lies inside the span: 10 s and more before the later time
    assert s1 ** 2 - s0 ** 2 > (deg_to_rad(0.1) * 10.0) ** 2


def test_the_specific_force_error_covariance_is_j_p_jt_and_vanishes_after_a_levelling():
    from hybridnav.core import ins15 as k
    from hybridnav.core.rotation import dcm_from_euler

    rng = np.random.default_rng(15)
    n = k.N_STATE_BASE
    a = rng.standard_normal((n, n))
    P = a @ a.T * 1e-3
    c = np.array(dcm_from_euler(0.2, -0.1, 1.3))
    g = STANDARD_GRAVITY_MPS2
    # e_N = -g psi_E + C_N . dba, e_E = g psi_N + C_E . dba (C_true = (I - [psi x]) C_est)
    j = np.zeros((2, n))
    j[0, k.ATT + 1] = -g
    j[1, k.ATT] = g
    j[:, k.BA:k.BA + 3] = c.reshape(3, 3)[:2]
    ref = j @ P @ j.T
    got = f._horizontal_force_covariance(c, P.ravel(), n, g)
    assert got == pytest.approx((ref[0, 0], ref[0, 1], ref[1, 1]), rel=1e-12)
    # the static levelling makes the tilt follow the bias: the specific-force error left is the own noise
    fcfg = _fcfg()
    fs = _fs()
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_Q] = 1.0
    nom[k.NOM_ORIGIN] = math.radians(45.0)
    P = np.diag(np.full(n, 1e-2)).ravel()
    phi = np.eye(n).ravel()
    hist = tuple(np.zeros(1) for _ in range(6))
    fcfg[f.FC_VRW] = 1e-4
    f.align_static(fcfg, fs, nom, P, n, phi, 0.3, -0.2, -9.78, 0.0, 0.0, 0.0, 1000.0, 1000.0, 100.0, hist)
    c = np.array(f.dcm_from_quat(tuple(nom[k.NOM_Q:k.NOM_Q + 4])))
    nn, _ne, ee = f._horizontal_force_covariance(c, P, n, math.sqrt(0.3 ** 2 + 0.2 ** 2 + 9.78 ** 2))
    assert nn < 1e-6 * 1e-2 * g * g and ee < 1e-6 * 1e-2 * g * g


# ---------------------------------------------------------------------------
# settings
# ---------------------------------------------------------------------------
def test_the_default_is_the_course_with_nhc_and_the_velocity_matching_without():
    assert Ins15Settings().heading_alignment == "course"
    assert Ins15Settings(nhc=False).heading_alignment == "velocity_match"
    assert Ins15Settings(nhc=False, heading_alignment="course").heading_alignment == "course"
    assert Ins15Settings(nhc=True, heading_alignment="velocity_match").heading_alignment == "velocity_match"


def test_an_unknown_heading_alignment_is_refused_naming_the_key(tmp_path):
    doc = {"run": {"name": "x", "duration_s": 10.0},
           "trajectory": {"start": {"lat_deg": 45.0, "lon_deg": 7.0, "alt_hae_m": 200.0, "heading_deg": 0.0},
                          "segments": [{"kind": "wait", "duration_s": 10.0}]},
           "imu": [{"name": "a", "preset": "consumer", "filter": {"kind": "ins15",
                                                                 "ins15": {"heading_alignment": "magnetometer"}}}],
           "gnss": {"source": "simulated"}}
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(doc, str(tmp_path / "bad.toml"))
    text = str(info.value)
    assert "heading_alignment" in text and "velocity_match" in text and "magnetometer" in text


# ---------------------------------------------------------------------------
# a simulated handheld-like run
# ---------------------------------------------------------------------------
RATE_HZ = 100.0
T0 = 1.75e9
WAIT_S = 20.0
IMU_YAW_FROM_TRAVEL_RAD = deg_to_rad(100.0)
SIGMA_VEL_MPS = 0.05
#: the test IMU's [imu.filter.ins15] keys: a consumer-grade noise (10x the pipeline tests'), NHC off
#: (the stationary detector's defaults: the start's wait levels the IMU and finds its gyro bias)
KEYS = dict(gyro_arw_degps_rthz=0.038, accel_vrw_ug_rthz=700.0, gyro_bias_instability_degph=5.0, bias_tau_s=1000.0,
            fix_sigma_floor_m=0.01, vel_sigma_floor_mps=0.01, static_window=50, nhc=False)


def _walk_route():
    """A walk: a wait, then straights, 90 deg turns on 3-8 m radii and speed changes of 1-2 m/s."""
    start = {"lat_deg": 40.1, "lon_deg": -105.15, "alt_hae_m": 1600.0, "heading_deg": 30.0}
    segs = [{"kind": "wait", "duration_s": WAIT_S}, {"kind": "accelerate", "speed_mps": 1.5, "accel_mps2": 0.5}]
    for i in range(4):
        segs += [{"kind": "straight", "duration_s": 4.0},
                 {"kind": "turn", "angle_deg": 90.0 * (1 if i % 2 == 0 else -1), "radius_m": 3.0 + i},
                 {"kind": "accelerate", "speed_mps": 1.0 + 0.5 * (i % 3), "accel_mps2": 0.5}]
    segs += [{"kind": "stop", "decel_mps2": 0.5}, {"kind": "wait", "duration_s": 3.0}]
    return build_trajectory(start, segs, rate_hz=RATE_HZ, t0_s=T0)


TRAJ = _walk_route()


def _truth_t():
    return TRAJ.t_s + T0 if TRAJ.t_s[0] < 1e6 else TRAJ.t_s


def _handheld_imu_rows(seed):
    """The IMU's rows with its x axis yawed 100 deg from the travel: vectors in its axes are
    ``Rz(100 deg)^T`` times the vehicle's (row vectors: ``v @ Rz``); constant biases, white noise."""
    rng = np.random.default_rng(seed)
    c, s = math.cos(IMU_YAW_FROM_TRAVEL_RAD), math.sin(IMU_YAW_FROM_TRAVEL_RAD)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    n = len(TRAJ.t_s)
    gyro = TRAJ.omega_ib_b @ rz + deg_to_rad(np.array([0.3, -0.2, 0.25]))
    gyro = gyro + rng.normal(0.0, deg_to_rad(0.038) * math.sqrt(RATE_HZ), (n, 3))
    acc = TRAJ.f_b @ rz + np.array([0.02, -0.03, 0.025])
    acc = acc + rng.normal(0.0, 700e-6 * STANDARD_GRAVITY_MPS2 * math.sqrt(RATE_HZ), (n, 3))
    rows = np.full((n, IM_SIZE), np.nan)
    rows[:, IM_T] = _truth_t()
    rows[:, IM_ACC:IM_ACC + 3] = acc
    rows[:, IM_GYRO:IM_GYRO + 3] = gyro
    rows[:, IM_STALE] = 0.0
    return rows


def _fixes(seed):
    """4 Hz RTK-like fixes with a velocity (5 cm, 0.05 m/s of white noise), off the IMU grid."""
    rng = np.random.default_rng(seed)
    t = _truth_t()
    tm = np.arange(t[0] + 0.503, t[-1] - 0.5, 0.25)
    lat, lon, alt = (np.interp(tm, t, a) for a in (TRAJ.lat_rad, TRAJ.lon_rad, TRAJ.alt_hae_m))
    vel = np.column_stack([np.interp(tm, t, TRAJ.vel_n[:, i]) for i in range(3)])
    vel = vel + rng.normal(0.0, SIGMA_VEL_MPS, vel.shape)
    out = []
    for i in range(len(tm)):
        la, lo, h = geodetic_from_curvilinear_offset(*rng.normal(0.0, 0.05, 3), lat[i], lon[i], alt[i])
        out.append(GnssFix(t_s=float(tm[i]), lat_deg=rad_to_deg(la), lon_deg=rad_to_deg(lo), alt_hae_m=h,
                           vel_north_mps=float(vel[i, 0]), vel_east_mps=float(vel[i, 1]),
                           vel_down_mps=float(vel[i, 2]), sigma_north_m=0.05, sigma_east_m=0.05, sigma_down_m=0.05,
                           sigma_vel_north_mps=SIGMA_VEL_MPS, sigma_vel_east_mps=SIGMA_VEL_MPS,
                           sigma_vel_down_mps=SIGMA_VEL_MPS, fix_quality=4, valid=True))
    return out


def _run(alignment, seed):
    """``(rows, stats)`` of the run; the yaw error of every row against the IMU's true yaw [rad]."""
    sink = RecordSink()
    p = Pipeline(config(ins15_imu(rate_hz=RATE_HZ, heading_alignment=alignment, **KEYS), t0_s=T0), [sink])
    p.add_fixes(_fixes(seed + 100))
    p.push_imu_rows("a", _handheld_imu_rows(seed))
    p.finish()
    rows = sink.rows("a-ins15")
    true_yaw = np.interp(rows[:, ROW_T], _truth_t(), np.unwrap(TRAJ.yaw_rad)) + IMU_YAW_FROM_TRAVEL_RAD
    err = np.array([wrap_pi(a) for a in rows[:, ROW_ATT + 2] - true_yaw])
    return rows, p.stats()["ins15"]["a"], err


@pytest.fixture(scope="module")
def handheld_runs():
    return {alignment: _run(alignment, 1) for alignment in ("velocity_match", "course")}


def test_velocity_matching_aligns_a_handheld_imu_where_the_course_is_100_deg_off(handheld_runs):
    move_t = T0 + WAIT_S
    rows, st, err = handheld_runs["velocity_match"]
    th = st["heading_init_t_s"]
    assert th is not None and move_t < th < move_t + 5.0  # 3.76 s measured
    i = np.searchsorted(rows[:, ROW_T], th)
    sigma = rows[i, ROW_SIG_ATT + 2]
    assert 0.0 < sigma <= math.atan(1.0 / 5.0) + 1e-9  # heading_sigmas = 5
    assert abs(err[i]) < deg_to_rad(15.0) and abs(err[i]) < 3.0 * sigma  # 0.5 deg measured, sigma 10.6 deg
    later = rows[:, ROW_T] > th + 10.0
    assert np.max(np.abs(err[later])) < deg_to_rad(3.0)  # 1.9 deg measured
    # the course: the direction of travel, 100 deg from the IMU's x axis
    rows_c, st_c, err_c = handheld_runs["course"]
    j = np.searchsorted(rows_c[:, ROW_T], st_c["heading_init_t_s"])
    assert st_c["heading_init_t_s"] < th
    assert abs(err_c[j]) > deg_to_rad(80.0)  # -99.8 deg measured


def test_the_first_headings_sigma_explains_its_error_over_seeds():
    """pyins' test: the filter's own sigma explains its error (rms(error / sigma) < 1.5), here of the
    first heading of the velocity matching over 6 seeds (0.66 measured)."""
    ratios = []
    for seed in range(2, 8):
        rows, st, err = _run("velocity_match", seed)
        i = np.searchsorted(rows[:, ROW_T], st["heading_init_t_s"])
        ratios.append(err[i] / rows[i, ROW_SIG_ATT + 2])
    assert math.sqrt(np.mean(np.square(ratios))) < 1.5


def test_bundled_scenarios_say_their_alignment():
    """The car drives (NHC) take the course by the default; the walk (no NHC, whose default is the velocity
    matching) says "course" (its comment says why)."""
    from hybridnav.scenario import load_scenario

    root = Path(__file__).resolve().parents[2] / "scenarios"
    walk = load_scenario(root / "walk-10s.toml", check_files=False)
    drive = load_scenario(root / "car-drive-15s.toml", check_files=False)
    assert walk.imus[0].filter.ins15.heading_alignment == "course"
    assert drive.imus[0].filter.ins15.heading_alignment == "course"
