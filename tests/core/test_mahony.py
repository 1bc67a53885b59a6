"""The streaming Mahony AHRS kernel (core/mahony.py) against independent references.

References: a direct numpy re-implementation of Mahony, Hamel and Pflimlin (2008)
eq. 32-33 written here on 3x3 rotation matrices (Rodrigues steps, SVD
re-orthonormalisation, its own Euler extraction; no code shared with the kernel), on
the simulator presets' data; and analytic cases (a level still IMU with a gyro bias
converging to the truth, a constant yaw rate without magnetometer integrating to
``rate * t``, an initial roll error decaying as ``tan(phi/2) = tan(phi0/2) exp(-kp t)``).
Streaming: any chunking gives the same bits; skipped samples are counted and equal to
their deletion; the plain-Python kernel (HYBRIDNAV_NO_JIT=1, a child process) gives the
compiled one's bits.
"""

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hybridnav.core import _jit
from hybridnav.core import mahony as mk
from hybridnav.sim.ahrs import field_from_angles_ut, mahony_ahrs, simulate_mag_b
from hybridnav.sim.imu_errors import PRESETS, apply_errors
from hybridnav.sim.trajectory import build_trajectory, sample

START = {"lat_deg": 37.5, "lon_deg": 15.08, "alt_hae_m": 30.0, "heading_deg": 20.0}
DECL_RAD = math.radians(2.7)
FIELD_N = field_from_angles_ut(DECL_RAD, math.radians(52.0), 45.0)
G = 9.80665
ROUTE = [
    {"kind": "wait", "duration_s": 20.0},
    {"kind": "accelerate", "speed_mps": 9.7, "accel_mps2": 1.5},
    {"kind": "straight", "length_m": 150.0},
    {"kind": "turn", "angle_deg": 90.0, "radius_m": 12.0},
    {"kind": "straight", "length_m": 100.0},
    {"kind": "stop", "decel_mps2": 3.0},
]
T0_POSIX_S = 1.7e9  # log times as a real device stamps them: POSIX seconds


def _preset_data(preset, rate_hz, seed=7):
    """A preset's raw gyro, accelerometer and magnetometer over ROUTE (C-contiguous float64)."""
    traj = sample(build_trajectory(START, ROUTE), rate_hz)
    model = PRESETS[preset]
    rng = np.random.default_rng(seed)
    acc, gyro = apply_errors(traj.f_b, traj.omega_ib_b, rate_hz, model, rng)
    mag = simulate_mag_b(traj.roll_rad, traj.pitch_rad, traj.yaw_rad, FIELD_N, model.mag_noise_ut, rng)
    return np.ascontiguousarray(gyro), np.ascontiguousarray(acc), np.ascontiguousarray(mag), model


def _run(t, gyro, acc, mag, kp, ki, tick_s=1.0, state=None):
    n = len(t)
    state = np.zeros(mk.STATE_SIZE) if state is None else state
    out = np.empty((n, 3))
    accepted = mk.mahony_run(state, t, gyro, acc, mag, 0, n, float(kp), float(ki), float(tick_s), out)
    return out, state, accepted


# --- the independent reference ------------------------------------------------------------

def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _expm_so3(phi):
    """exp([phi x]) by Rodrigues' formula."""
    angle = np.linalg.norm(phi)
    if angle == 0.0:
        return np.eye(3)
    k = phi / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * (kx @ kx)


def _reference(t_s, gyro, acc, mag, kp, ki):
    """Mahony et al. (2008) eq. 32-33 on C_nb matrices: levelling + compass, then per step
    ``e = u x C_bn(0,0,-1) + m x C_bn(|h_ne|, 0, h_d)``, ``b += ki e dt``,
    ``C_nb <- C_nb exp([(gyro + kp e + b) dt x])``.  Every sample finite and times increasing."""
    n = len(t_s)
    out = np.empty((n, 3))
    up_n = np.array([0.0, 0.0, -1.0])
    c_nb = None
    b = np.zeros(3)
    for k in range(n):
        f, m = acc[k], mag[k]
        has_mag = bool(np.all(np.isfinite(m)) and np.linalg.norm(m) > 0.0)
        if c_nb is None:
            roll = math.atan2(-f[1], -f[2])
            pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
            c_nb = _rot_y(pitch) @ _rot_x(roll)
            if has_mag:
                h = c_nb @ m
                c_nb = _rot_z(math.atan2(-h[1], h[0])) @ c_nb
        else:
            dt = t_s[k] - t_s[k - 1]
            e = np.cross(f / np.linalg.norm(f), c_nb.T @ up_n)
            if has_mag:
                mu = m / np.linalg.norm(m)
                h = c_nb @ mu
                e = e + np.cross(mu, c_nb.T @ np.array([math.hypot(h[0], h[1]), 0.0, h[2]]))
            b = b + ki * e * dt
            c_nb = c_nb @ _expm_so3((gyro[k] + kp * e + b) * dt)
            u, _, vt = np.linalg.svd(c_nb)
            c_nb = u @ vt
        out[k] = (math.atan2(c_nb[2, 1], c_nb[2, 2]), math.asin(-c_nb[2, 0]), math.atan2(c_nb[1, 0], c_nb[0, 0]))
    return out


def _angle_diff(a, b):
    return np.abs((a - b + np.pi) % (2.0 * np.pi) - np.pi)


# --- against the reference on the simulated presets ---------------------------------------

@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_simulator_ahrs_matches_the_reference_on_every_preset(preset):
    """``sim.ahrs.mahony_ahrs`` (the kernel at ``dt = 1 / rate``) vs the matrix reference.

    Not bit for bit: the reference's matrices, Rodrigues steps and SVD round differently
    from the kernel's quaternions; the difference stays at rounding level (the filter forgets
    it at the rate kp): measured below 2e-14 rad at 50 Hz, 5e-14 at 200 Hz."""
    rate_hz = 50.0
    gyro, acc, mag, model = _preset_data(preset, rate_hz)
    got = np.column_stack(mahony_ahrs(gyro, acc, mag, rate_hz, model.ahrs_kp_radps, model.ahrs_ki_radps2))
    ref = _reference(np.arange(len(acc)) / rate_hz, gyro, acc, mag, model.ahrs_kp_radps, model.ahrs_ki_radps2)
    assert _angle_diff(got, ref).max() < 1e-12


def test_irregular_times_without_magnetometer_match_the_reference():
    """POSIX time stamps with jitter and a 0.5 s gap, no magnetometer (heading from the gyro)."""
    rate_hz = 100.0
    gyro, acc, _, model = _preset_data("consumer", rate_hz)
    n = 3000
    gyro, acc = gyro[:n], acc[:n]
    mag = np.full((n, 3), np.nan)
    rng = np.random.default_rng(3)
    dt = np.full(n, 1.0 / rate_hz) * (1.0 + rng.uniform(-0.2, 0.2, n))
    dt[1500] = 0.5
    t = T0_POSIX_S + np.cumsum(dt)
    got, state, accepted = _run(t, gyro, acc, mag, 2.0, 0.05)
    ref = _reference(t, gyro, acc, mag, 2.0, 0.05)
    assert accepted == n and state[mk.COUNT_NONFINITE] == state[mk.COUNT_TIME] == 0.0
    assert got[0, 2] == 0.0  # no magnetometer: the yaw starts at 0
    assert _angle_diff(got, ref).max() < 1e-12


# --- analytic cases -----------------------------------------------------------------------

def _still_level(n, yaw_rad, gyro_bias_b=(0.0, 0.0, 0.0)):
    """A level still IMU heading ``yaw_rad`` (magnetic): gyro = bias, f = (0, 0, -g), m = C_bn m_n."""
    gyro = np.tile(np.asarray(gyro_bias_b, dtype=float), (n, 1))
    acc = np.tile([0.0, 0.0, -G], (n, 1))
    m_n = np.array([math.hypot(FIELD_N[0], FIELD_N[1]), 0.0, FIELD_N[2]])  # magnetic north
    mag = np.tile(_rot_z(yaw_rad).T @ m_n, (n, 1))
    return gyro, acc, mag


def test_level_still_imu_with_a_gyro_bias_converges_to_level_and_magnetic_heading():
    """The integral term learns the bias (it converges to -bias) and the attitude returns to the truth."""
    rate_hz = 50.0
    yaw = math.radians(120.0)
    bias = np.radians([0.5, -0.4, 0.8])  # deg/s
    gyro, acc, mag = _still_level(int(300 * rate_hz), yaw, bias)
    t = T0_POSIX_S + np.arange(len(acc)) / rate_hz
    out, state, _ = _run(t, gyro, acc, mag, 1.0, 0.1)
    assert out[0, 0] == 0.0 and out[0, 1] == 0.0 and out[0, 2] == pytest.approx(yaw, abs=1e-12)  # compass
    # while the integral learns it, the bias tilts the estimate (by about bias / kp) ...
    assert np.abs(out[:, :2]).max() > math.radians(0.1)
    # ... and after 300 s (kp = 1/s, ki = 0.1/s^2: time constants of a few seconds) it is gone
    assert np.abs(out[-1, :2]).max() < 1e-9 and out[-1, 2] == pytest.approx(yaw, abs=1e-9)
    np.testing.assert_allclose(state[mk.INTEGRAL_X:mk.INTEGRAL_Z + 1], -bias, rtol=0, atol=1e-10)


@pytest.mark.parametrize("no_mag", [np.nan, 0.0])
def test_constant_yaw_rate_without_magnetometer_integrates_rate_times_t(no_mag):
    """Level, turning at 0.3 rad/s about down, times irregular: yaw = wrap(rate (t - t0)) (no error
    term: the estimated up stays the measured one), through several wraps of +-pi."""
    rate_radps = 0.3
    rng = np.random.default_rng(11)
    t = T0_POSIX_S + np.cumsum(rng.uniform(0.005, 0.03, 3000))
    t[2000:] += 2.0  # a 2 s gap
    n = len(t)
    gyro = np.tile([0.0, 0.0, rate_radps], (n, 1))
    acc = np.tile([0.0, 0.0, -G], (n, 1))
    mag = np.full((n, 3), no_mag)
    out, _, _ = _run(t, gyro, acc, mag, 1.0, 0.1)
    expected = rate_radps * (t - t[0])
    assert expected[-1] > 4 * math.pi
    assert np.all(out[:, :2] == 0.0)
    assert _angle_diff(out[:, 2], expected).max() < 1e-9  # 70 s of POSIX-second differences


def test_initial_roll_error_decays_with_time_constant_one_over_kp():
    """The first sample's accelerometer says roll phi0, the rest level: the error obeys
    ``phi' = -kp sin(phi)`` (e = u x v = (-sin phi, 0, 0) about body x), discretely
    ``phi_k+1 = phi_k - kp dt sin(phi_k)`` (the step's rotation is exact, its error term is the
    one at the step's start), continuously ``tan(phi/2) = tan(phi0/2) exp(-kp t)``."""
    kp, rate_hz, phi0 = 0.5, 100.0, math.radians(30.0)
    n = int(12 / kp * rate_hz)
    acc = np.tile([0.0, 0.0, -G], (n, 1))
    acc[0] = [0.0, -G * math.sin(phi0), -G * math.cos(phi0)]
    out, _, _ = _run(np.arange(n, dtype=np.float64), np.zeros((n, 3)), acc, np.full((n, 3), np.nan), kp, 0.0,
                     tick_s=1.0 / rate_hz)
    dt = 1.0 / rate_hz
    phi = np.empty(n)
    phi[0] = phi0
    for k in range(1, n):
        phi[k] = phi[k - 1] - kp * dt * math.sin(phi[k - 1])
    np.testing.assert_allclose(out[:, 0], phi, rtol=0, atol=1e-13)
    assert np.all(out[:, 1:] == 0.0)
    t = np.arange(n) * dt
    continuous = 2.0 * np.arctan(math.tan(phi0 / 2.0) * np.exp(-kp * t))
    assert np.abs(out[:, 0] - continuous).max() < kp * dt * phi0  # first-order in kp dt
    # one time constant 1/kp: tan(phi/2) has dropped by e
    k_tau = int(round(rate_hz / kp))
    assert math.tan(out[k_tau, 0] / 2.0) / math.tan(phi0 / 2.0) == pytest.approx(math.exp(-1.0), rel=kp * dt)


# --- streaming ----------------------------------------------------------------------------

def _messy_inputs(n=4000):
    """Preset data on POSIX times with every kind of bad sample, and the mask of the good ones."""
    gyro, acc, mag, _ = _preset_data("inemo", 100.0)
    gyro, acc, mag = gyro[:n].copy(), acc[:n].copy(), mag[:n].copy()
    t = T0_POSIX_S + np.arange(n) / 100.0
    good = np.ones(n, dtype=bool)
    acc[0] = 0.0  # before the initialisation: nothing to level on
    gyro[5, 1] = np.nan
    acc[17, 2] = np.inf
    t[40] = np.nan
    t[100] = t[99]  # repeated time
    t[300:303] = t[250]  # backwards
    for k in (0, 5, 17, 40, 100, 300, 301, 302):
        good[k] = False
    mag[500:900] = np.nan  # magnetometer dropout: not a skipped sample
    mag[1200, 0] = np.nan
    mag[1300] = 0.0
    return t, gyro, acc, mag, good


def test_bad_samples_are_skipped_counted_and_equal_to_their_deletion():
    t, gyro, acc, mag, good = _messy_inputs()
    out, state, accepted = _run(t, gyro, acc, mag, 2.0, 0.02)
    assert state[mk.COUNT_UNLEVELLED] == 1 and state[mk.COUNT_NONFINITE] == 3 and state[mk.COUNT_TIME] == 4
    assert accepted == good.sum() and state[mk.INITIALISED] == 1.0 and state[mk.T_PREV] == t[-1]
    assert np.all(np.isnan(out[~good])) and np.all(np.isfinite(out[good]))
    clean, clean_state, _ = _run(t[good], gyro[good], acc[good], mag[good], 2.0, 0.02)
    assert np.array_equal(out[good], clean)
    assert np.array_equal(state[:mk.COUNT_NONFINITE], clean_state[:mk.COUNT_NONFINITE])


def test_any_chunking_gives_the_same_bits():
    t, gyro, acc, mag, _ = _messy_inputs()
    whole, whole_state, _ = _run(t, gyro, acc, mag, 2.0, 0.02)
    rng = np.random.default_rng(5)
    for _ in range(3):
        state = np.zeros(mk.STATE_SIZE)
        out = np.full((len(t), 3), 7.0)
        k = 0
        while k < len(t):  # chunks of 1 to 700 samples, indexed in the whole arrays
            k1 = min(len(t), k + int(rng.integers(1, 700)))
            mk.mahony_run(state, t, gyro, acc, mag, k, k1, 2.0, 0.02, 1.0, out)
            k = k1
        assert np.array_equal(out, whole, equal_nan=True) and np.array_equal(state, whole_state)
    # chunks as separate arrays (a log read piece by piece), one state carried across
    state = np.zeros(mk.STATE_SIZE)
    parts = []
    for lo, hi in ((0, 1), (1, 333), (333, 334), (334, 2500), (2500, len(t))):
        part, state, _ = _run(t[lo:hi].copy(), gyro[lo:hi].copy(), acc[lo:hi].copy(), mag[lo:hi].copy(),
                              2.0, 0.02, state=state)
        parts.append(part)
    assert np.array_equal(np.concatenate(parts), whole, equal_nan=True) and np.array_equal(state, whole_state)


def test_reset_and_step_agree_with_the_run():
    t, gyro, acc, mag, _ = _messy_inputs(1500)
    whole, whole_state, _ = _run(t, gyro, acc, mag, 1.0, 0.01)
    state = np.full(mk.STATE_SIZE, 5.0)
    mk.mahony_reset(state)
    assert np.all(state == 0.0)
    statuses = [mk.mahony_step(state, t[k], *gyro[k], *acc[k], *mag[k], 1.0, 0.01, 1.0) for k in range(len(t))]
    assert statuses[:6] == [mk.STEP_UNLEVELLED, mk.STEP_INITIALISED, mk.STEP_UPDATED, mk.STEP_UPDATED,
                            mk.STEP_UPDATED, mk.STEP_NONFINITE]
    assert statuses[100] == mk.STEP_TIME
    assert np.array_equal(state, whole_state)
    assert mk.mahony_euler(state) == tuple(whole[-1])


# --- compiled vs plain Python -------------------------------------------------------------

_CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    from hybridnav.core import _jit
    from hybridnav.core import mahony as mk
    assert not _jit.ENABLED
    d = np.load(sys.argv[1])
    state = np.zeros(mk.STATE_SIZE)
    out = np.empty((len(d["t"]), 3))
    for k0, k1 in ((0, 700), (700, len(d["t"]))):
        mk.mahony_run(state, d["t"], d["gyro"], d["acc"], d["mag"], k0, k1, 2.0, 0.02, 1.0, out)
    np.savez(sys.argv[2], out=out, state=state)
""")


def test_jit_and_no_jit_give_the_same_bits(tmp_path):
    if not _jit.ENABLED:
        pytest.skip("numba is not active in this interpreter (HYBRIDNAV_NO_JIT set or numba missing)")
    t, gyro, acc, mag, _ = _messy_inputs(1500)
    np.savez(tmp_path / "in.npz", t=t, gyro=gyro, acc=acc, mag=mag)
    out, state, _ = _run(t, gyro, acc, mag, 2.0, 0.02)
    env = dict(os.environ, HYBRIDNAV_NO_JIT="1")
    subprocess.run([sys.executable, "-c", _CHILD, str(tmp_path / "in.npz"), str(tmp_path / "out.npz")],
                   check=True, env=env, timeout=300)
    child = np.load(tmp_path / "out.npz")
    assert np.array_equal(child["out"], out, equal_nan=True) and np.array_equal(child["state"], state)


def test_one_compiled_specialisation():
    """float64 C arrays and Python int/float scalars, from the simulator and from direct calls."""
    if not _jit.ENABLED:
        pytest.skip("numba is not active in this interpreter")
    gyro, acc, mag, model = _preset_data("mti", 10.0)
    mahony_ahrs(gyro, acc, mag, 10, 1, 0)  # integer rate and gains: converted by the wrapper
    _run(np.arange(len(acc), dtype=np.float64), gyro, acc, mag, 1, 0, tick_s=0.1)
    assert len(mk.mahony_run.signatures) == 1, mk.mahony_run.signatures
