"""core/ins15.py, core/measurements.py, core/ins15_filter.py: the residual IMU time offset as a state.

References: central differences of the GNSS measurement functions on the nominal state (perturbed
through the filter's own error injection), the kernels without the state for everything it must
not touch (uncoupled in ``Phi``: the other blocks bit for bit), the closed form of a random
constant / random walk (``P = sigma0^2 + q T``), and the first-order shift ``p - v tau`` of the
solution row against numpy's ``H P H^T``.
"""

import math

import numpy as np
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core import ins15_filter as f
from hybridnav.core import measurements as meas
from hybridnav.core.earth import normal_gravity
from hybridnav.core.frames import curvilinear_offset_from_geodetic, geodetic_from_curvilinear_offset
from hybridnav.core.rotation import quat_from_euler
from hybridnav.core.stream import ROW_ALT, ROW_LAT, ROW_LON, ROW_SIG, ROW_SIG_VEL, ROW_SIZE, ROW_VEL
from hybridnav.sim.trajectory import build_trajectory

from kernel_helpers import assert_last_state_is_an_uncoupled_walk, noise_prm, propagate_run, random_covariance, start_nominal

LAT0 = math.radians(48.1)
LON0 = math.radians(11.5)
H0 = 520.0
TAU_NOM_S = 0.04
ACC_N = (0.6, -1.3, 0.2)
START = {"lat_deg": 45.0, "lon_deg": 10.0, "alt_hae_m": 100.0, "heading_deg": 30.0}
ROUTE = [{"kind": "accelerate", "speed_mps": 12.0, "accel_mps2": 1.5},
         {"kind": "turn", "angle_deg": 90.0, "radius_m": 30.0},
         {"kind": "climb", "height_m": 5.0, "length_m": 60.0}]


# the layouts with the time-offset state, by state count: (NHC Gauss-Markov, mount)
BLOCKS = {16: (False, False), 18: (True, False), 22: (False, False), 24: (True, False), 26: (True, True)}


def _nominal(n, rng):
    """A nominal state of an ``n``-state filter with the time-offset state (the other blocks: ``BLOCKS``)."""
    nom = np.zeros(k.NOM_SIZE)
    k.set_layout(nom, *BLOCKS[n], True)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (LAT0, LON0, H0)
    nom[k.NOM_POS:k.NOM_POS + 3] = (120.0, -340.0, 3.0)
    nom[k.NOM_VEL:k.NOM_VEL + 3] = (8.0, -11.0, 0.4)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(0.2, 0.3, -2.3)
    nom[k.NOM_BG:k.NOM_BG + 3] = rng.normal(0.0, 1e-3, 3)
    nom[k.NOM_BA:k.NOM_BA + 3] = rng.normal(0.0, 0.05, 3)
    if k.has_scale_factors(n):
        nom[k.NOM_SG:k.NOM_SG + 3] = rng.normal(0.0, 0.02, 3)
        nom[k.NOM_SA:k.NOM_SA + 3] = rng.normal(0.0, 0.02, 3)
    if k.nhc_gm_offset(n, k.layout_blocks(nom)) >= 0:
        nom[k.NOM_NHC_GM:k.NOM_NHC_GM + 2] = (0.03, -0.02)
    if k.mount_offset(n, k.layout_blocks(nom)) >= 0:
        nom[k.NOM_MOUNT:k.NOM_MOUNT + 2] = (0.01, -0.02)
    nom[k.NOM_TIME_OFFSET] = TAU_NOM_S
    nom[k.NOM_ACC_N:k.NOM_ACC_N + 3] = ACC_N
    return nom


def _gnss_models():
    lat, lon, h = geodetic_from_curvilinear_offset(125.0, -338.0, 1.0, LAT0, LON0, H0)
    gyro = (0.3, -0.2, 0.5)
    return [
        lambda nom, n, z, H, R: meas.gnss_position(nom, n, lat, lon, h, 1.0, 1.5, 3.0, 0.8, -0.4, -1.2, z, H, R),
        lambda nom, n, z, H, R: meas.gnss_velocity(nom, n, 8.1, -10.9, 0.3, 0.1, 0.1, 0.2, 0.8, -0.4, -1.2, *gyro,
                                                   z, H, R),
    ]


def _fill(fn, nom, n):
    z = np.full(6, np.nan)
    H = np.full(6 * n, np.nan)
    R = np.full(36, np.nan)
    m = fn(nom, n, z, H, R)
    return z[:m].copy(), H[:m * n].reshape(m, n).copy(), R[:m * m].reshape(m, m).copy()


def test_layout_is_the_words_third_bit_and_the_state_the_last():
    gm, mo, to = k.LAYOUT_NHC_GM, k.LAYOUT_MOUNT, k.LAYOUT_TIME_OFFSET
    assert [k.state_count(sf, g, m, True) for sf in (False, True) for g in (False, True) for m in (False, True)] == [
        16, 18, 18, 20, 22, 24, 24, 26]
    assert k.N_STATE_MAX - k.N_ODOMETER_SCALE - k.N_GYRO_COUPLING == 26  # the gyro coupling and the odometer scale factor after it
    # the word tells the blocks; the time offset is the last state whatever comes before it (but the odometer's)
    assert [k.time_offset_offset(n, b) for n, b in ((15, 0), (17, gm), (16, to), (18, gm | to), (18, mo | to),
                                                    (20, gm | mo | to), (22, to), (24, mo | to),
                                                    (26, gm | mo | to))] == [-1, -1, 15, 17, 17, 19, 21, 23, 25]
    assert [k.nhc_gm_offset(18, gm | to), k.mount_offset(18, gm | to)] == [15, -1]
    assert [k.nhc_gm_offset(18, mo | to), k.mount_offset(18, mo | to)] == [-1, 15]
    assert [k.nhc_gm_offset(26, gm | mo | to), k.mount_offset(26, gm | mo | to)] == [21, 23]
    # the small blocks add at most 5 states (20 without the scale factors), so n >= 21 tells the scale factors
    for sf in (False, True):
        for g in (False, True):
            for m in (False, True):
                for t in (False, True):
                    nom = np.zeros(k.NOM_SIZE)
                    k.set_layout(nom, g, m, t)
                    n = k.state_count(sf, g, m, t)
                    assert k.has_scale_factors(n) == sf
                    assert k.layout_state_count(n, k.layout_blocks(nom)) == n
                    assert (k.time_offset_offset(n, k.layout_blocks(nom)) == n - 1) == t
    assert k.NOM_TIME_OFFSET > k.NOM_LAYOUT and k.NOM_ACC_N >= k.NOM_TIME_OFFSET + 1
    assert k.NOM_ACC_N + 3 <= k.NOM_SIZE
    assert k.PRM_TIME_OFFSET_SIGMA >= k.PRM_MOUNT_RW + 2 and k.PRM_TIME_OFFSET_ACC_TAU + 1 <= k.PRM_SIZE
    assert k.PRM_TIME_OFFSET_SIGMA < k.PRM_TIME_OFFSET_RW < k.PRM_TIME_OFFSET_ACC_TAU


def test_a_state_count_that_is_not_the_words_is_refused():
    """A 16-state filter whose word has no time offset, a 15-state one whose word has it."""
    prm = np.zeros(k.PRM_SIZE)
    for n, with_to in ((16, False), (15, True), (17, True)):
        nom = np.zeros(k.NOM_SIZE)
        nom[k.NOM_Q] = 1.0
        k.set_layout(nom, False, False, with_to)
        assert k.propagate_increments(nom, np.eye(n).ravel(), n, 0.0, 0.0, 0.0, 0.0, 0.0, -0.098, 0.01, prm,
                                      np.eye(n).ravel(), 0, np.zeros(k.work_size(n))) == k.STATUS_BAD_SIZE


@pytest.mark.parametrize("n", [16, 18, 22, 24, 26])
@pytest.mark.parametrize("model", [0, 1])
def test_gnss_jacobian_matches_central_differences(n, model):
    rng = np.random.default_rng(20 + n + model)
    nom = _nominal(n, rng)
    fn = _gnss_models()[model]
    z0, H, _R = _fill(fn, nom, n)
    to = k.time_offset_offset(n, k.layout_blocks(nom))
    assert to == n - 1
    steps = np.array([1e-2] * 3 + [1e-3] * 3 + [1e-6] * 3 + [1e-6] * 3 + [1e-4] * 3 + [1e-5] * (n - 15))
    steps[to] = 1e-4
    num = np.zeros_like(H)
    for j in range(n):
        zs = []
        for sgn in (1.0, -1.0):
            pert = nom.copy()
            dx = np.zeros(n)
            dx[j] = sgn * steps[j]
            k.inject_error(pert, dx, n)
            zs.append(_fill(fn, pert, n)[0])
        # z = meas - h(x): z(x (+) dx) = z(x) - H dx
        num[:, j] = -(zs[0] - zs[1]) / (2.0 * steps[j])
    scale = np.max(np.abs(H), axis=1, keepdims=True) + 1e-12
    assert np.all(np.abs(num - H) <= 1e-4 * scale + 1e-9), (np.abs(num - H).max(), num, H)
    # the time-offset column: minus the velocity (position rows), minus the acceleration (velocity rows)
    expected = -nom[k.NOM_VEL:k.NOM_VEL + 3] if model == 0 else -np.array(ACC_N)
    assert H[:, to] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("model", [0, 1])
def test_the_nominal_offset_shifts_the_prediction_and_nothing_else(model):
    """Against the same measurement without the state: ``z`` moves by ``v tau`` (``a tau``); the other
    columns are those without the state but for the position's ``-tau`` velocity column."""
    rng = np.random.default_rng(7)
    nom = _nominal(16, rng)
    nom15 = nom.copy()
    k.set_layout(nom15, False, False, False)
    fn = _gnss_models()[model]
    z15, H15, R15 = _fill(fn, nom15, 15)
    z16, H16, R16 = _fill(fn, nom, 16)
    rate = nom[k.NOM_VEL:k.NOM_VEL + 3] if model == 0 else np.array(ACC_N)
    assert z16 == pytest.approx(z15 + rate * TAU_NOM_S, abs=1e-9)
    expected = H15.copy()
    if model == 0:
        expected[:, k.VEL:k.VEL + 3] -= TAU_NOM_S * np.eye(3)
    assert np.array_equal(H16[:, :15], expected) and np.array_equal(R16, R15)
    # the constraints do not see the offset
    z, H, _ = _fill(lambda nm, n, z, H, R: meas.zero_velocity(nm, n, 0.01, z, H, R), nom, 16)
    assert np.all(H[:, 15] == 0.0)


@pytest.mark.parametrize("n_blocks,gm,mount", [(15, False, False), (21, False, False), (23, True, False),
                                               (25, True, True)])
@pytest.mark.parametrize("interval_s", [0.0, 0.1])
def test_the_state_is_a_random_walk_uncoupled_from_the_others(n_blocks, gm, mount, interval_s):
    tr = build_trajectory(START, ROUTE, rate_hz=100.0)
    t_end = tr.t_s[-1] - tr.t_s[0]
    n = n_blocks + 1
    prm = noise_prm()
    prm[k.PRM_NHC_GM_SIGMA:k.PRM_NHC_GM_SIGMA + 2] = (0.05, 0.1)
    prm[k.PRM_NHC_GM_TAU:k.PRM_NHC_GM_TAU + 2] = (2.0, 7.0)
    rng = np.random.default_rng(3)
    p_blocks = random_covariance(n_blocks, rng)
    nom0 = start_nominal(tr)
    k.set_layout(nom0, gm, mount)
    without = propagate_run(n_blocks, p_blocks, nom0, interval_s, tr, prm)
    p0 = np.zeros((n, n))
    p0[:n_blocks, :n_blocks] = p_blocks
    p0[n - 1, n - 1] = 0.03 ** 2
    nom = nom0.copy()
    k.set_layout(nom, gm, mount, True)
    nom[k.NOM_TIME_OFFSET] = 0.02
    prm[k.PRM_TIME_OFFSET_RW] = 1e-3
    run = propagate_run(n, p0, nom, interval_s, tr, prm)
    assert_last_state_is_an_uncoupled_walk(run, without, k.NOM_TIME_OFFSET, 0.02, 0.03 ** 2, 1e-6, t_end)
    nom_t = run[0]
    # the last step's navigation-frame acceleration (no low-pass): the trajectory's at its end (a climb)
    assert nom_t[k.NOM_ACC_N:k.NOM_ACC_N + 3] == pytest.approx(np.gradient(tr.vel_n, tr.t_s, axis=0)[-1],
                                                               abs=2e-3)


def test_the_acceleration_is_low_passed():
    """A step of acceleration (a level IMU at rest facing north, then 1.5 m/s^2 of specific force along
    its x axis) through the first-order low-pass: after ``k`` steps ``a (1 - (1 - w)^k)`` north,
    ``w = dt / (tau + dt)``."""
    n = 16
    prm = np.zeros(k.PRM_SIZE)
    prm[k.PRM_TIME_OFFSET_ACC_TAU] = 0.1
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (LAT0, LON0, H0)
    nom[k.NOM_Q] = 1.0
    k.set_layout(nom, False, False, True)
    work = np.zeros(k.work_size(n))
    dt = 0.01
    g = normal_gravity(LAT0, H0)
    for steps in range(1, 31):
        assert k.propagate_increments(nom, np.eye(n).ravel() * 1e-6, n, 0.0, 0.0, 0.0, 1.5 * dt, 0.0, -g * dt, dt,
                                      prm, np.eye(n).ravel(), 0, work) == k.STATUS_OK
        w = dt / (0.1 + dt)
        # the Earth's rotation and the transport rate add under 1e-3 m/s^2 at these speeds
        assert nom[k.NOM_ACC_N:k.NOM_ACC_N + 3] == pytest.approx((1.5 * (1.0 - (1.0 - w) ** steps), 0.0, 0.0),
                                                                 abs=1e-3)


@pytest.mark.parametrize("n", [16, 24, 26])
def test_inject_error_feeds_the_offset_back(n):
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_Q] = 1.0
    k.set_layout(nom, *BLOCKS[n], True)
    nom[k.NOM_TIME_OFFSET] = 0.01
    dx = np.zeros(n)
    dx[n - 1] = -0.035
    dx[k.VEL] = 0.5
    k.inject_error(nom, dx, n)
    assert nom[k.NOM_TIME_OFFSET] == pytest.approx(-0.025, abs=1e-15)
    assert nom[k.NOM_VEL] == 0.5


def test_the_solution_row_is_at_the_gnss_clock():
    """Position ``p - v tau``, velocity ``v - a tau``, their variances ``H P H^T`` with ``H = [I, -r]``."""
    n = 16
    rng = np.random.default_rng(11)
    nom = _nominal(n, rng)
    a = rng.normal(0.0, 0.1, (n, n))
    P = a @ a.T + np.eye(n) * 1e-3
    fs = np.zeros(f.FS_SIZE)
    rows = np.zeros(ROW_SIZE)
    f.filter_row(fs, nom, P.ravel(), n, rows, 0, 5.0)
    v = nom[k.NOM_VEL:k.NOM_VEL + 3]
    pos = curvilinear_offset_from_geodetic(math.radians(rows[ROW_LAT]), math.radians(rows[ROW_LON]), rows[ROW_ALT],
                                           LAT0, LON0, H0)
    assert np.array(pos) == pytest.approx(nom[k.NOM_POS:k.NOM_POS + 3] - v * TAU_NOM_S, abs=1e-6)
    assert rows[ROW_VEL:ROW_VEL + 3] == pytest.approx(v - np.array(ACC_N) * TAU_NOM_S, abs=1e-12)
    for i in range(3):
        h_pos = np.zeros(n)
        h_pos[k.POS + i] = 1.0
        h_pos[n - 1] = -v[i]
        h_vel = np.zeros(n)
        h_vel[k.VEL + i] = 1.0
        h_vel[n - 1] = -ACC_N[i]
        assert rows[ROW_SIG + i] == pytest.approx(math.sqrt(h_pos @ P @ h_pos), rel=1e-12)
        assert rows[ROW_SIG_VEL + i] == pytest.approx(math.sqrt(h_vel @ P @ h_vel), rel=1e-12)
    # without the state: the nominal itself
    rows15 = np.zeros(ROW_SIZE)
    nom15 = nom.copy()
    k.set_layout(nom15, False, False, False)
    f.filter_row(fs, nom15, P[:15, :15].ravel().copy(), 15, rows15, 0, 5.0)
    assert rows15[ROW_VEL:ROW_VEL + 3].tolist() == v.tolist()
    assert rows15[ROW_SIG:ROW_SIG + 3] == pytest.approx(np.sqrt(np.diag(P)[:3]), rel=1e-15)
