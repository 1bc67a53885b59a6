"""core/ahrs9.py kernels: the seed's equations worked out independently, the shared vectors, the
corrected model's Jacobian, covariance product and noise model, the GNSS measurement
(``gnss_measurement``'s ``(z, H, R)``) through the one update (``ekf.ekf_update``: the seed's
standard form for the faithful model, the Joseph form for the corrected one), rejection of bad
input and of non-finite results, independence from the work buffer's old contents, and float32
buffers against float64."""

import json
import math

import numpy as np
import pytest

from conftest import shared_path
from hybridnav.core import ahrs9 as k
from hybridnav.core import ekf, status
from hybridnav.core.frames import curvilinear_offset_from_geodetic, geodetic_from_curvilinear_offset

N = k.N_STATE
NAN = math.nan


# ---------------------------------------------------------------------------
# independent references written from THESIS.md section 4 with plain numpy
# ---------------------------------------------------------------------------
def thesis_printed_dcm(phi, theta, psi):
    """THESIS.md section 1: the matrix the seed prints (and uses in 4.1.2)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [ct * cp, cf * sp + sf * st * cp, sf * sp - cf * st * cp],
            [-ct * sp, cf * cp - sf * st * sp, sf * cp + cf * st * sp],
            [st, -sf * ct, cf * ct],
        ]
    )


def seed_predict_numpy(x, P, acc, euler, dt, decl, r_ew, r_ns, Q):
    """x = Fd x + Gd u, P = Fd P Fd' + Q with the matrices of THESIS.md section 4, built whole."""
    c, s = math.cos(decl), math.sin(decl)
    r_dec = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    dcm = r_dec @ thesis_printed_dcm(*euler) * dt
    lat, h = x[0], x[2]
    F = np.zeros((9, 9))
    F[0, 3] = dt / (r_ns + h)
    F[1, 4] = dt / ((r_ew + h) * math.cos(lat))
    F[2, 5] = -dt
    F[3:6, 6:9] = -dcm
    G = np.zeros((9, 6))
    G[3:6, 0:3] = dcm
    G[3:6, 3:6] = dt * np.eye(3)
    Fd = np.eye(9) + F
    Gd = (F / 2 + np.eye(9)) @ G
    u = np.array([acc[0], acc[1], acc[2], 0.0, 0.0, 9.81])
    return Fd @ x + Gd @ u, Fd @ P @ Fd.T + Q


def seed_update_numpy(x, P, y, R):
    H = np.hstack([np.eye(6), np.zeros((6, 3))])
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    return x + K @ (y - H @ x), (np.eye(9) - K @ H) @ P


def _flat(P):
    return np.ascontiguousarray(P, dtype=float).ravel().copy()


class _Meas:
    """The buffers of one GNSS update: ``(z, H, R)`` for ``gnss_measurement`` and the update's work."""

    def __init__(self, dtype=np.float64):
        self.z = np.zeros(k.N_MEAS, dtype=dtype)
        self.H = np.zeros(k.N_MEAS * N, dtype=dtype)
        self.R = np.zeros(k.N_MEAS * k.N_MEAS, dtype=dtype)
        self.uwork = np.zeros(ekf.update_work_size(N, k.N_MEAS), dtype=dtype)

    def fill(self, x, faithful, pos, var_pos, vel=(NAN, NAN, NAN), var_vel=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0)):
        """``gnss_measurement`` of a fix; returns ``m``."""
        return k.gnss_measurement(x, faithful, *pos, *origin, *var_pos, *vel, *var_vel, self.z, self.H, self.R)

    def update(self, x, P, m, joseph):
        """``ekf.ekf_update`` of the filled rows, no gate; returns the status."""
        st, _nis = ekf.ekf_update(x, P, N, self.z, self.H, self.R, m, 0.0, joseph, self.uwork)
        return st

    def zhr(self, m):
        return self.z[:m].copy(), self.H[:m * N].reshape(m, N).copy(), self.R[:m * m].reshape(m, m).copy()


def _faithful_update(x, P, y, r, bufs=None):
    """The seed's six-row update (its state units: lat, lon [rad], h [m], v [m/s]), standard form."""
    b = _Meas() if bufs is None else bufs
    m = b.fill(x, 1, y[0:3], r[0:3], y[3:6], r[3:6])
    assert m == 6
    return b.update(x, P, m, 0)


def test_state_layout_is_the_seed_order():
    assert (k.POS0, k.VEL0, k.BIAS0, k.N_STATE, k.N_MEAS) == (0, 3, 6, 9, 6)


def test_status_codes_are_the_one_table():
    """Every kernel module returns the codes of core/status.py (ahrs9, ekf, ins15, linalg, smoother)."""
    from hybridnav.core import ins15, linalg, smoother

    table = {"STATUS_OK": 0, "STATUS_NONFINITE_INPUT": 1, "STATUS_NOT_POSITIVE_DEFINITE": 2,
             "STATUS_NONFINITE_RESULT": 3, "STATUS_BAD_DT": 4, "STATUS_BAD_VARIANCE": 5, "STATUS_BAD_SIZE": 6,
             "STATUS_BAD_MEASUREMENT_INDEX": 7, "STATUS_GATE_REJECTED": 8}
    for name, code in table.items():
        assert getattr(status, name) == code, name
        assert status.STATUS_NAMES[code] == status.status_name(code)
        for mod in (k, ekf, ins15, smoother):
            if hasattr(mod, name):
                assert getattr(mod, name) == code, (mod.__name__, name)
    assert len(status.STATUS_NAMES) == len(table) == len(set(status.STATUS_NAMES))
    assert status.STATUS_NAMES[status.STATUS_OK] == "ok"
    assert status.STATUS_NAMES[status.STATUS_GATE_REJECTED] == "rejected"
    assert status.status_name(42) == "status_42" and status.status_name(-1) == "status_-1"
    assert (linalg.LINALG_OK, linalg.LINALG_NOT_POSITIVE_DEFINITE) == (0, 2)
    # the old per-module tables are gone: one table only
    assert not hasattr(k, "STATUS_NAMES") and not hasattr(ins15, "STATUS_BAD_STATE_SIZE")


@pytest.mark.parametrize("faithful", [1, 0])
def test_gnss_measurement_fills_the_measured_rows_of_h_i6_0(faithful):
    """``H`` is ``[I6 | 0]`` restricted to the position and the finite velocity components, in that
    order; ``R`` diagonal with the given variances; ``z`` the position in the model's state units
    (faithful: lat, lon, h as given; corrected: the curvilinear offset about the origin) and the
    measured velocities.  Stale values in the buffers do not matter (every entry is written)."""
    origin = (math.radians(44.99), math.radians(7.0), 80.0)
    pos = (math.radians(45.0), math.radians(7.01), 95.0)
    var_pos = (2.0, 3.0, 5.0)
    vel = (4.0, -3.0, 0.5)
    var_vel = (0.25, 0.36, 0.49)
    if faithful:
        p_ref = pos
    else:
        p_ref = curvilinear_offset_from_geodetic(*pos, *origin)
        assert 700.0 < abs(p_ref[1]) < 900.0 and abs(p_ref[0]) > 1000.0  # a real offset, not the geodetic values
    x = np.zeros(N)
    for measured in [(0, 1, 2), (0,), (1,), (2,), (0, 1), (1, 2), ()]:
        b = _Meas()
        for buf in (b.z, b.H, b.R):
            buf[:] = 7.0
        v = tuple(vel[i] if i in measured else NAN for i in range(3))
        m = b.fill(x, faithful, pos, var_pos, v, var_vel, origin=origin)
        assert m == 3 + len(measured)
        z, H, R = b.zhr(m)
        rows = [0, 1, 2] + [3 + i for i in measured]
        H_ref = np.zeros((m, N))
        H_ref[np.arange(m), rows] = 1.0
        assert np.array_equal(H, H_ref)
        assert np.array_equal(R, np.diag(list(var_pos) + [var_vel[i] for i in measured]))
        assert np.array_equal(z[3:], [vel[i] for i in measured])
        np.testing.assert_allclose(z[:3], p_ref, rtol=1e-15, atol=1e-9)


def test_faithful_one_predict_and_one_update_hand_computed():
    rng = np.random.default_rng(2012)
    x0 = np.array([math.radians(37.5), math.radians(15.08), 30.0, 5.0, -2.0, 0.3, 0.02, -0.01, 0.03])
    a = rng.normal(size=(9, 9))
    P0 = a @ a.T / 9 + np.eye(9)
    acc = (0.4, -0.3, -9.7)
    euler = (0.05, -0.1, 2.0)
    dt, decl = 0.02, math.radians(2.7)
    r_ew, r_ns = 6378137.0, 6356752.314245
    q = np.array([0, 0, 0, 0.18**2, 0.18**2, 0.18**2, 1e-8, 1e-8, 1e-8])
    x_ref, P_ref = seed_predict_numpy(x0, P0, acc, euler, dt, decl, r_ew, r_ns, np.diag(q))

    x = x0.copy()
    P = _flat(P0)
    work = np.zeros(k.WORK_SIZE)
    st = k.faithful_predict(x, P, *acc, *euler, dt, decl, r_ew, r_ns, 9.81, q, work)
    assert st == k.STATUS_OK
    np.testing.assert_allclose(x, x_ref, rtol=1e-13, atol=0)
    assert np.abs(P.reshape(9, 9) - P_ref).max() <= 1e-13 * np.abs(P_ref).max()

    # the update, with a GNSS fix a few metres off and the seed's R
    pcov = (1e-5 * math.pi / 180) ** 2
    R = np.diag([pcov, pcov, 4.0, 9.0, 9.0, 0.2])
    y = x_ref[:6] + np.array([2e-7, -1e-7, 1.5, 0.4, -0.3, -0.3])
    y[5] = 0.0  # the seed's vD pseudo-measurement
    x_ref2, P_ref2 = seed_update_numpy(x_ref, P_ref, y, R)
    st = _faithful_update(x, P, y, np.diag(R).copy())
    assert st == k.STATUS_OK
    np.testing.assert_allclose(x, x_ref2, rtol=1e-12, atol=0)
    assert np.abs(P.reshape(9, 9) - P_ref2).max() <= 1e-10 * np.abs(P_ref2).max()
    # the measurement pulled the state: the update did something
    assert abs(x[2] - x_ref[2]) > 0.1


def test_faithful_matches_shared_vectors():
    path = shared_path("vectors", "seed_ahrs9_faithful.json")
    vec = json.loads(path.read_text())
    x = np.array(vec["x0"], dtype=float)
    P = _flat(vec["P0"])
    q = np.diag(np.array(vec["Q"])).copy()
    assert np.array_equal(np.diag(q), np.array(vec["Q"]))  # the file's Q is diagonal
    r = np.diag(np.array(vec["R"])).copy()
    work = np.zeros(k.WORK_SIZE)
    bufs = _Meas()
    n_update = 0
    for i, step in enumerate(vec["steps"]):
        if step["kind"] == "predict":
            st = k.faithful_predict(
                x, P, *step["acc_b_mps2"], *step["euler_rad"], step["dt_s"], vec["declination_rad"],
                vec["R_ew_m"], vec["R_ns_m"], 9.81, q, work,
            )
        else:
            n_update += 1
            st = _faithful_update(x, P, np.array(step["y"]), r, bufs)
        assert st == k.STATUS_OK, (i, st)
        x_ref = np.array(step["x"])
        P_ref = np.array(step["P"])
        np.testing.assert_allclose(x, x_ref, rtol=1e-12, atol=0, err_msg="step %d x" % i)
        assert np.abs(P.reshape(9, 9) - P_ref).max() <= 1e-9 * np.abs(P_ref).max(), "step %d P" % i
    assert n_update == 1 and len(vec["steps"]) == 51


# ---------------------------------------------------------------------------
# corrected model
# ---------------------------------------------------------------------------
def _corrected_args(x, dt=0.02):
    return dict(
        acc=(0.3, -0.2, -9.6),
        euler=(0.04, -0.06, 1.1),
        dt=dt,
        decl=0.03,
        origin=(math.radians(44.99), math.radians(7.0), 80.0),
    )


def _run_corrected(x, P, a, q_vel=0.0, q_bias=0.0, work=None):
    if work is None:
        work = np.zeros(k.WORK_SIZE)
    return k.corrected_predict(
        x, P, *a["acc"], *a["euler"], a["dt"], a["decl"], *a["origin"], q_vel, q_bias, work
    )


def _x_corrected():
    return np.array([900.0, -400.0, -20.0, 14.0, -9.0, 0.4, 0.02, -0.03, 0.05])


def _numeric_jacobian(x0, a):
    steps = np.array([1.0, 1.0, 1.0, 0.01, 0.01, 0.01, 1e-3, 1e-3, 1e-3])
    J = np.zeros((9, 9))
    P = np.zeros(81)
    for j in range(9):
        xp = x0.copy()
        xm = x0.copy()
        xp[j] += steps[j]
        xm[j] -= steps[j]
        assert _run_corrected(xp, P.copy(), a) == 0
        assert _run_corrected(xm, P.copy(), a) == 0
        J[:, j] = (xp - xm) / (2 * steps[j])
    return J


def _fd_columns_from_kernel(x0, a):
    """Recover Fd from the kernel: with P = e_j e_j^T and Q = 0, P' = Fd[:, j] Fd[:, j]^T."""
    Fd = np.zeros((9, 9))
    for j in range(9):
        P = np.zeros(81)
        P[j * 9 + j] = 1.0
        x = x0.copy()
        assert _run_corrected(x, P, a) == 0
        Pn = P.reshape(9, 9)
        Fd[:, j] = Pn[:, j] / math.sqrt(Pn[j, j])
    return Fd


def test_corrected_covariance_uses_the_jacobian_of_its_own_mechanisation():
    x0 = _x_corrected()
    a = _corrected_args(x0)
    J = _numeric_jacobian(x0, a)
    Fd = _fd_columns_from_kernel(x0, a)
    kept = np.zeros((9, 9), dtype=bool)
    kept[np.arange(9), np.arange(9)] = True
    kept[[0, 1, 2], [3, 4, 5]] = True  # position / velocity
    kept[3:6, 3:6] = True  # Coriolis and transport rate
    kept[5, 2] = True  # gravity gradient
    kept[3:6, 6:9] = True  # velocity / bias
    # every kept element agrees with the numerical Jacobian of the state propagation
    for i, j in zip(*np.nonzero(kept)):
        if J[i, j] != 0.0:
            assert Fd[i, j] == pytest.approx(J[i, j], rel=2e-3, abs=1e-13), (i, j, Fd[i, j], J[i, j])
    assert abs(Fd[5, 2]) > 5e-8  # the gravity gradient 2 g / R dt is really there
    assert abs(Fd[3, 4]) > 1e-6  # and the Coriolis term
    # what is left out is small: second order in dt (position / bias through the mid-velocity,
    # dt^2/2 = 2e-4) or the position dependence of the Earth terms
    dropped = ~kept
    pos_bias = np.zeros((9, 9), dtype=bool)
    pos_bias[0:3, 6:9] = True
    assert np.abs(J[dropped & ~pos_bias]).max() < 1e-6
    assert np.abs(J[pos_bias]).max() <= 0.5 * a["dt"] ** 2 * 1.01
    assert np.all(Fd[dropped] == 0.0)


def test_corrected_process_noise_is_white_acceleration_and_bias_random_walk():
    x0 = _x_corrected()
    a = _corrected_args(x0, dt=0.1)
    q_vel, q_bias = 1.62, 5e-7
    P = np.zeros(81)
    x = x0.copy()
    assert _run_corrected(x, P, a, q_vel, q_bias) == 0
    Q = P.reshape(9, 9)
    dt = a["dt"]
    # Van Loan discretisation of white acceleration noise (position rate factors are ~1 here)
    for i in range(3):
        assert Q[3 + i, 3 + i] == pytest.approx(q_vel * dt, rel=1e-12)
        assert Q[i, 3 + i] == pytest.approx(q_vel * dt**2 / 2, rel=1e-3)
        assert Q[i, i] == pytest.approx(q_vel * dt**3 / 3, rel=1e-3)
        assert Q[6 + i, 6 + i] == pytest.approx(q_bias * dt, rel=1e-12)
    assert np.array_equal(Q, Q.T)
    # the seed's per-step Q at 50 Hz from its density: 0.18^2 per 0.02 s step
    P = np.zeros(81)
    a50 = _corrected_args(x0, dt=0.02)
    assert _run_corrected(x0.copy(), P, a50, 0.18**2 / 0.02, 0.0) == 0
    assert P[4 * 9 + 4] == pytest.approx(0.18**2, rel=1e-12)


def test_corrected_update_is_the_joseph_form_with_a_measurement_subset():
    """A fix with position and east velocity only (four rows), corrected model: ``ekf_update`` with
    ``joseph`` 1 against numpy's dense Joseph form; and the same rows with ``joseph`` 0 give the
    standard form ``(I - K H) P`` (the seed's), a different covariance."""
    rng = np.random.default_rng(5)
    a = rng.normal(size=(9, 9))
    P0 = a @ a.T + np.eye(9)
    x0 = rng.normal(size=9)
    origin = (math.radians(44.99), math.radians(7.0), 80.0)
    idx = np.array([0, 1, 2, 4])  # position and east velocity only
    y = x0[idx] + rng.normal(size=4)
    fix = geodetic_from_curvilinear_offset(y[0], y[1], y[2], *origin)
    r = np.array([4.0, 4.0, 9.0, 0.25])
    b = _Meas()
    m = b.fill(x0, 0, fix, r[:3], (NAN, y[3], NAN), (1.0, r[3], 1.0), origin=origin)
    assert m == 4
    z, H, R = b.zhr(m)
    H_ref = np.zeros((4, 9))
    H_ref[np.arange(4), idx] = 1.0
    assert np.array_equal(H, H_ref) and np.array_equal(R, np.diag(r))
    np.testing.assert_allclose(z, y, rtol=0, atol=1e-9)  # the offset of the fix, back from geodetic
    K = P0 @ H.T @ np.linalg.inv(H @ P0 @ H.T + R)
    ikh = np.eye(9) - K @ H
    x_ref = x0 + K @ (z - H @ x0)
    P_ref = ikh @ P0 @ ikh.T + K @ R @ K.T

    x = x0.copy()
    P = _flat(P0)
    assert b.update(x, P, m, 1) == k.STATUS_OK
    np.testing.assert_allclose(x, x_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P.reshape(9, 9), P_ref, rtol=0, atol=1e-12 * np.abs(P_ref).max())
    Pn = P.reshape(9, 9)
    assert np.array_equal(Pn, Pn.T)
    assert np.linalg.eigvalsh(Pn).min() > 0
    # the standard form with the same rows: the same x, P = (I - K H) P0
    xs = x0.copy()
    Ps = _flat(P0)
    assert b.update(xs, Ps, m, 0) == k.STATUS_OK
    np.testing.assert_allclose(xs, x_ref, rtol=1e-12, atol=1e-12)
    P_std = ikh @ P0
    np.testing.assert_allclose(Ps.reshape(9, 9), P_std, rtol=0, atol=1e-12 * np.abs(P_std).max())
    # with the optimal gain both forms agree to rounding: each is the other's reference here, but
    # the Joseph form's added terms are really computed (not the standard form relabelled)
    assert 0.0 < np.abs(Ps - P).max() < 1e-10 * np.abs(P_ref).max()


def _spd(seed, scale=1.0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(9, 9))
    return scale * (a @ a.T + 0.1 * np.eye(9))


def test_corrected_covariance_step_is_fd_p_fd_transpose_for_a_full_covariance():
    """With ``Q = 0`` the covariance step is the congruence ``Fd P Fd^T`` for any full ``P``: the
    written-out product (position rows, velocity rows column by column, bias rows, mirrored upper
    triangle) against numpy's with the ``Fd`` the kernel applies to unit covariances (itself checked
    against the numerical Jacobian above)."""
    x0 = _x_corrected()
    a = _corrected_args(x0)
    Fd = _fd_columns_from_kernel(x0, a)
    for seed in (1, 2, 3):
        P0 = _spd(seed, scale=10.0 ** (seed - 2))
        P = _flat(P0)
        x = x0.copy()
        assert _run_corrected(x, P, a) == k.STATUS_OK
        ref = Fd @ P0 @ Fd.T
        Pn = P.reshape(9, 9)
        assert np.array_equal(Pn, Pn.T)
        np.testing.assert_allclose(Pn, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        # a wrong product would differ in the order of its largest term, not in the 13th digit
        assert np.abs(Pn - P0).max() > 1e-6 * np.abs(P0).max()


@pytest.mark.parametrize("model", ["corrected", "faithful"])
def test_predict_does_not_depend_on_what_the_work_buffer_held(model):
    """Every ``F`` entry the covariance step reads is written by the prediction itself: a work
    buffer full of leftovers (here large random values) gives exactly the zeroed buffer's result."""
    rng = np.random.default_rng(11)
    P0 = _flat(_spd(4))
    out = []
    for work in (np.zeros(k.WORK_SIZE), rng.uniform(-1e3, 1e3, size=k.WORK_SIZE)):
        if model == "corrected":
            x = _x_corrected()
            P = P0.copy()
            assert _run_corrected(x, P, _corrected_args(x), 1.62, 5e-7, work=work) == k.STATUS_OK
        else:
            x = np.array([0.65, 0.26, 50.0, 8.0, 3.0, 0.1, 0.01, -0.02, 0.005])
            P = P0.copy()
            st = k.faithful_predict(x, P, 0.2, -0.7, -9.8, 0.01, -0.03, 0.5, 0.02, 0.04, 6378137.0, 6356752.3,
                                    9.81, np.array([0, 0, 0, 0.03, 0.03, 0.03, 1e-8, 1e-8, 1e-8]), work)
            assert st == k.STATUS_OK
        out.append((x, P))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


def test_corrected_kernels_run_over_float32_buffers_within_float32_rounding():
    """Every buffer float32 (numba compiles a float32 specialisation; without numba the same code
    runs on numpy float32 scalars): a predict and a six-row update (``gnss_measurement`` then
    ``ekf.ekf_update`` in the Joseph form) stay within float32 rounding of the float64 run, and the
    buffers really hold float32 values.

    Bounds, from the float32 unit roundoff u = 2**-24 (6e-8): the predict rounds the inputs and
    every stored value (``Fd`` is near the identity, so a few u of each state's scale and of
    max|P|: 1e-6 leaves a margin above 10); the update solves with ``S = H P H^T + R``, whose
    rounding errors grow with its condition number: 10 cond(S) u times the state's size plus its
    change.  A float16 path (u = 5e-4) would fail both."""
    u32 = 2.0**-24
    x0 = _x_corrected()
    a = _corrected_args(x0)
    P0 = _flat(_spd(6))
    # a filter-like covariance for the update: metres, m/s and bias with some correlation
    Pu = np.diag([4.0, 4.0, 9.0, 0.25, 0.25, 0.2, 1e-2, 1e-2, 1e-2])
    Pu[0, 3] = Pu[3, 0] = 0.4
    Pu[4, 7] = Pu[7, 4] = 0.01
    y = np.array([905.0, -398.0, -19.0, 13.8, -9.1, 0.35])
    fix = geodetic_from_curvilinear_offset(y[0], y[1], y[2], *a["origin"])  # geodetic values stay float64
    r = np.array([4.0, 4.0, 9.0, 0.25, 0.25, 0.2])
    res = {}
    for dt in (np.float64, np.float32):
        x = x0.astype(dt)
        P = P0.astype(dt)
        work = np.zeros(k.WORK_SIZE, dtype=dt)
        assert _run_corrected(x, P, a, 1.62, 5e-7, work=work) == k.STATUS_OK
        xp = x.astype(float)
        Pp = P.astype(float)
        P = _flat(Pu).astype(dt)
        b = _Meas(dt)
        m = b.fill(x, 0, fix, r[:3], y[3:6], r[3:6], origin=a["origin"])
        assert m == 6 and b.update(x, P, m, 1) == k.STATUS_OK
        assert x.dtype == dt and P.dtype == dt and work.dtype == dt and b.uwork.dtype == dt and b.z.dtype == dt
        res[dt] = (xp, Pp, x.astype(float), P.astype(float).reshape(9, 9))
    x64p, P64p, x64, P64 = res[np.float64]
    x32p, P32p, x32, P32 = res[np.float32]
    scale = np.array([1000.0, 1000.0, 100.0, 10.0, 10.0, 1.0, 0.1, 0.1, 0.1])
    assert np.all(np.abs(x32p - x64p) <= 1e-6 * scale), np.abs(x32p - x64p) / scale
    assert np.abs(P32p - P64p).max() <= 1e-6 * np.abs(P64p).max()
    cond = np.linalg.cond(Pu[:6, :6] + np.diag(r))
    bound = 10.0 * cond * u32 * (np.abs(x64) + np.abs(x64 - x64p))
    assert np.all(np.abs(x32 - x64) <= bound), (np.abs(x32 - x64), bound)
    assert np.abs(P32 - P64).max() <= 10.0 * cond * u32 * np.abs(Pu).max()
    assert np.array_equal(P32, P32.T)
    # rounded to float32 indeed (a silent float64 path would agree exactly)
    assert np.abs(P32p - P64p).max() > 0.0 and np.abs(x32 - x64).max() > 0.0
    assert np.array_equal(P32, P32.astype(np.float32).astype(float))
    if hasattr(k.corrected_predict, "signatures"):  # numba: the float32 specialisations were compiled
        assert any("float32" in str(sig[0]) for sig in k.corrected_predict.signatures)
        assert any("float32" in str(sig[0]) for sig in ekf.ekf_update.signatures)


@pytest.mark.parametrize("which", ["acc", "angle", "dt", "origin"])
def test_predict_rejects_nonfinite_input_and_leaves_state(which):
    x0 = _x_corrected()
    a = _corrected_args(x0)
    if which == "acc":
        a["acc"] = (np.nan, 0.0, -9.8)
    elif which == "angle":
        a["euler"] = (0.0, np.inf, 0.0)
    elif which == "dt":
        a["dt"] = np.nan
    else:
        a["origin"] = (np.nan, 0.1, 0.0)
    x = x0.copy()
    P = _flat(np.eye(9))
    assert _run_corrected(x, P, a, 1.0, 1e-6) == k.STATUS_NONFINITE_INPUT
    assert np.array_equal(x, x0) and np.array_equal(P, _flat(np.eye(9)))
    xf = np.array([0.6, 0.2, 10.0, 1, 2, 3, 0, 0, 0], dtype=float)
    xf0 = xf.copy()
    st = k.faithful_predict(
        xf, P, *a["acc"], *a["euler"], a["dt"], 0.0, 6378137.0, 6356752.3, 9.81, np.ones(9), np.zeros(k.WORK_SIZE)
    )
    expected = k.STATUS_OK if which == "origin" else k.STATUS_NONFINITE_INPUT  # faithful has no origin
    assert st == expected
    if st != k.STATUS_OK:
        assert np.array_equal(xf, xf0)


def test_predict_rejects_bad_dt_and_update_rejects_bad_measurements():
    x0 = _x_corrected()
    a = _corrected_args(x0, dt=0.0)
    x = x0.copy()
    P = _flat(np.eye(9))
    assert _run_corrected(x, P, a) == k.STATUS_BAD_DT
    origin = a["origin"]
    fix = geodetic_from_curvilinear_offset(905.0, -398.0, -19.0, *origin)
    b = _Meas()
    r = (1.0, 1.0, 1.0)
    # a NaN velocity component is simply not measured (five rows) ...
    assert b.fill(x, 0, fix, r, (1.0, NAN, 0.0), r, origin=origin) == 5
    # ... but a NaN position is refused by the update
    m = b.fill(x, 0, (NAN, fix[1], fix[2]), r, (0.0, 0.0, 0.0), r, origin=origin)
    assert b.update(x, P, m, 1) == k.STATUS_NONFINITE_INPUT
    m = b.fill(x, 1, (0.78, NAN, 10.0), r, (0.0, 0.0, 0.0), r)
    assert b.update(x, P, m, 0) == k.STATUS_NONFINITE_INPUT
    # a variance that is not > 0 (a position's, a velocity's), or not finite
    for var_pos, var_vel, expected in [((1.0, 1.0, 0.0), r, k.STATUS_BAD_VARIANCE),
                                       ((1.0, 1.0, 1.0), (1.0, -1.0, 1.0), k.STATUS_BAD_VARIANCE),
                                       ((NAN, 1.0, 1.0), r, k.STATUS_NONFINITE_INPUT)]:
        m = b.fill(x, 0, fix, var_pos, (0.0, 0.0, 0.0), var_vel, origin=origin)
        assert b.update(x, P, m, 1) == expected, (var_pos, var_vel)
    # measurement sizes out of range
    m = b.fill(x, 0, fix, r, (0.0, 0.0, 0.0), r, origin=origin)
    for bad_m in (0, -1, 10):
        assert ekf.ekf_update(x, P, N, b.z, b.H, b.R, bad_m, 0.0, 1, b.uwork) == (status.STATUS_BAD_SIZE, -1.0)
    # a broken covariance makes S indefinite: reported, not propagated (either form)
    Pbad = _flat(-10.0 * np.eye(9))
    Pbad0 = Pbad.copy()
    for joseph in (0, 1):
        assert b.update(x, Pbad, m, joseph) == status.STATUS_NOT_POSITIVE_DEFINITE
    assert np.array_equal(Pbad, Pbad0)
    assert np.array_equal(x, x0) and np.array_equal(P, _flat(np.eye(9)))
    # and the same buffers then update (the refusals left nothing behind)
    assert b.update(x, P, m, 1) == k.STATUS_OK and np.abs(x - x0).max() > 1.0


def test_nonfinite_result_is_not_committed():
    # a finite but absurd covariance overflows in the propagation
    x0 = _x_corrected()
    a = _corrected_args(x0)
    P0 = _flat(np.diag(np.full(9, 1.797e308)))
    x = x0.copy()
    P = P0.copy()
    with np.errstate(over="ignore", invalid="ignore"):  # pure-Python run on numpy scalars warns
        status = _run_corrected(x, P, a)
    assert status == k.STATUS_NONFINITE_RESULT
    assert np.array_equal(x, x0) and np.array_equal(P, P0)


@pytest.mark.parametrize("where", ["one_entry", "bias_entry", "process_noise", "state"])
def test_corrected_predict_rejects_a_single_nonfinite_entry(where):
    """Each way an entry of the new state can stop being finite is caught: covariance entries
    off the diagonal overflowing in the product, a bias-block entry (copied, not multiplied), the
    process noise overflowing (finite densities, huge step), and the state itself."""
    x0 = _x_corrected()
    a = _corrected_args(x0)
    P0 = _flat(np.eye(9))
    q_vel = 1.0
    if where == "one_entry":
        # B[0, 6] = P[0, 6] + F[0, 3] P[3, 6] overflows (and the entries it feeds); the diagonal stays finite
        P0[0 * 9 + 6] = P0[6 * 9 + 0] = 1.79e308
        P0[3 * 9 + 6] = P0[6 * 9 + 3] = 1.79e308
    elif where == "bias_entry":
        P0[6 * 9 + 8] = P0[8 * 9 + 6] = np.inf
    elif where == "process_noise":
        q_vel = 1e308  # finite density; q dt^3 / 3 overflows at dt = 50 s
        a["dt"] = 50.0
    else:
        x0[2] = -1.79e308  # 1.79e308 m up: the normal-gravity height terms overflow, then vD and the down offset
    x = x0.copy()
    P = P0.copy()
    with np.errstate(over="ignore", invalid="ignore"):
        status = _run_corrected(x, P, a, q_vel, 1e-6)
    assert status == k.STATUS_NONFINITE_RESULT
    assert np.array_equal(x, x0, equal_nan=True) and np.array_equal(P, P0)


_PORTABLE_SCRIPT = r"""
import json, sys
from array import array
from hybridnav.core import ahrs9 as k
from hybridnav.core import ekf
assert "numpy" not in sys.modules and "numba" not in sys.modules
args = json.loads(sys.stdin.read())
nan = float("nan")
x = array("d", args["x"])
P = array("d", args["P"])
work = array("d", [0.0] * k.WORK_SIZE)
uwork = array("d", [0.0] * ekf.update_work_size(k.N_STATE, k.N_MEAS))
z = array("d", [0.0] * k.N_MEAS)
H = [0.0] * (k.N_MEAS * k.N_STATE)  # a list works as well as an array
R = array("d", [0.0] * (k.N_MEAS * k.N_MEAS))
q = array("d", args["q"])
y, r = args["y"], args["r"]
st1 = k.faithful_predict(x, P, *args["acc"], *args["euler"], 0.02, 0.04, 6378137.0, 6356752.3, 9.81, q, work)
m = k.gnss_measurement(x, 1, y[0], y[1], y[2], 0.0, 0.0, 0.0, r[0], r[1], r[2], y[3], y[4], y[5], r[3], r[4], r[5],
                       z, H, R)
st2, _ = ekf.ekf_update(x, P, k.N_STATE, z, H, R, m, 0.0, 0, uwork)
xc = array("d", args["xc"])
Pc = array("d", args["Pc"])
st3 = k.corrected_predict(xc, Pc, *args["acc"], *args["euler"], 0.02, 0.04, 0.7, 0.2, 50.0, 1.0, 1e-6, work)
f = args["fixc"]
mc = k.gnss_measurement(xc, 0, f[0], f[1], f[2], 0.7, 0.2, 50.0, 4.0, 4.0, 9.0, nan, nan, nan, 1.0, 1.0, 1.0,
                        z, H, R)
st4, _ = ekf.ekf_update(xc, Pc, k.N_STATE, z, H, R, mc, 0.0, 1, uwork)
assert "numpy" not in sys.modules
print(json.dumps({"status": [st1, st2, st3, st4], "m": [m, mc], "x": list(x), "P": list(P), "xc": list(xc),
                  "Pc": list(Pc)}))
"""


def test_kernels_run_without_numpy_on_array_buffers():
    """The portable path (MicroPython's): no numba, no numpy, array('d') and list buffers."""
    import os
    import subprocess
    import sys

    x = [0.65, 0.26, 50.0, 8.0, 3.0, 0.1, 0.01, -0.02, 0.005]
    xc = [10.0, -5.0, 1.0, 8.0, 3.0, 0.1, 0.01, -0.02, 0.005]
    fixc = geodetic_from_curvilinear_offset(12.0, -4.0, 0.0, 0.7, 0.2, 50.0)
    args = {
        "x": x, "P": list(np.eye(9).ravel()), "q": [0, 0, 0, 0.03, 0.03, 0.03, 1e-8, 1e-8, 1e-8],
        "acc": [0.2, -0.7, -9.8], "euler": [0.01, -0.03, 0.5],
        "y": [0.6500001, 0.2600001, 51.0, 7.5, 2.5, 0.0], "r": [3e-14, 3e-14, 4.0, 9.0, 9.0, 0.2],
        "xc": xc, "Pc": list(np.eye(9).ravel()), "fixc": list(fixc),
    }
    env = dict(os.environ, HYBRIDNAV_NO_JIT="1")
    out = subprocess.run(
        [sys.executable, "-c", _PORTABLE_SCRIPT], input=json.dumps(args), capture_output=True, text=True, env=env,
        check=True,
    )
    res = json.loads(out.stdout)
    assert res["status"] == [0, 0, 0, 0] and res["m"] == [6, 3]
    # the same calls here (numba when available, numpy buffers)
    xa = np.array(x)
    Pa = np.eye(9).ravel()
    w = np.zeros(k.WORK_SIZE)
    q = np.array(args["q"], dtype=float)
    b = _Meas()
    k.faithful_predict(xa, Pa, *args["acc"], *args["euler"], 0.02, 0.04, 6378137.0, 6356752.3, 9.81, q, w)
    assert _faithful_update(xa, Pa, np.array(args["y"]), np.array(args["r"]), b) == k.STATUS_OK
    xb = np.array(xc)
    Pb = np.eye(9).ravel()
    k.corrected_predict(xb, Pb, *args["acc"], *args["euler"], 0.02, 0.04, 0.7, 0.2, 50.0, 1.0, 1e-6, w)
    m = b.fill(xb, 0, fixc, (4.0, 4.0, 9.0), origin=(0.7, 0.2, 50.0))
    assert m == 3 and b.update(xb, Pb, m, 1) == k.STATUS_OK
    np.testing.assert_allclose(res["x"], xa, rtol=1e-13)
    np.testing.assert_allclose(res["P"], Pa, rtol=0, atol=1e-13)
    np.testing.assert_allclose(res["xc"], xb, rtol=1e-13)
    np.testing.assert_allclose(res["Pc"], Pb, rtol=0, atol=1e-13)
    # the updates moved both states (the comparison is not between two untouched buffers)
    assert abs(xb[0] - 10.0) > 0.1 and abs(xa[2] - 50.0) > 0.1
