"""core/ahrs9.py kernels: the seed's equations worked out independently, the shared vectors, the
corrected model's Jacobian, covariance product and noise model, Joseph-form update, rejection of
bad input and of non-finite results, independence from the work buffer's old contents, and
float32 buffers against float64."""

import json
import math

import numpy as np
import pytest

from conftest import shared_path
from hybridnav.core import ahrs9 as k

N = k.N_STATE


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


def test_state_layout_is_the_seed_order():
    assert (k.POS0, k.VEL0, k.BIAS0, k.N_STATE, k.N_MEAS) == (0, 3, 6, 9, 6)
    assert k.STATUS_NAMES[k.STATUS_OK] == "ok"
    assert len(set(k.STATUS_NAMES)) == len(k.STATUS_NAMES)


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
    st = k.faithful_update(x, P, y, np.diag(R).copy(), np.arange(6, dtype=np.int64), 6, work)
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
    n_update = 0
    for i, step in enumerate(vec["steps"]):
        if step["kind"] == "predict":
            st = k.faithful_predict(
                x, P, *step["acc_b_mps2"], *step["euler_rad"], step["dt_s"], vec["declination_rad"],
                vec["R_ew_m"], vec["R_ns_m"], 9.81, q, work,
            )
        else:
            n_update += 1
            st = k.faithful_update(x, P, np.array(step["y"]), r, np.arange(6, dtype=np.int64), 6, work)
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
    rng = np.random.default_rng(5)
    a = rng.normal(size=(9, 9))
    P0 = a @ a.T + np.eye(9)
    x0 = rng.normal(size=9)
    idx = np.array([0, 1, 2, 4], dtype=np.int64)  # position and east velocity only
    y = x0[idx] + rng.normal(size=4)
    r = np.array([4.0, 4.0, 9.0, 0.25])
    H = np.zeros((4, 9))
    H[np.arange(4), idx] = 1.0
    R = np.diag(r)
    K = P0 @ H.T @ np.linalg.inv(H @ P0 @ H.T + R)
    ikh = np.eye(9) - K @ H
    x_ref = x0 + K @ (y - H @ x0)
    P_ref = ikh @ P0 @ ikh.T + K @ R @ K.T

    x = x0.copy()
    P = _flat(P0)
    work = np.zeros(k.WORK_SIZE)
    assert k.corrected_update(x, P, y, r, idx, 4, work) == k.STATUS_OK
    np.testing.assert_allclose(x, x_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P.reshape(9, 9), P_ref, rtol=0, atol=1e-12 * np.abs(P_ref).max())
    Pn = P.reshape(9, 9)
    assert np.array_equal(Pn, Pn.T)
    assert np.linalg.eigvalsh(Pn).min() > 0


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
    runs on numpy float32 scalars): a predict and a six-row update stay within float32 rounding of
    the float64 run, and the buffers really hold float32 values.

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
    r = np.array([4.0, 4.0, 9.0, 0.25, 0.25, 0.2])
    idx = np.arange(6, dtype=np.int64)
    res = {}
    for dt in (np.float64, np.float32):
        x = x0.astype(dt)
        P = P0.astype(dt)
        work = np.zeros(k.WORK_SIZE, dtype=dt)
        assert _run_corrected(x, P, a, 1.62, 5e-7, work=work) == k.STATUS_OK
        xp = x.astype(float)
        Pp = P.astype(float)
        P = _flat(Pu).astype(dt)
        assert k.corrected_update(x, P, y.astype(dt), r.astype(dt), idx, 6, work) == k.STATUS_OK
        assert x.dtype == dt and P.dtype == dt and work.dtype == dt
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
    if hasattr(k.corrected_predict, "signatures"):  # numba: the float32 specialisation was compiled
        assert any("float32" in str(sig[0]) for sig in k.corrected_predict.signatures)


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
    work = np.zeros(k.WORK_SIZE)
    idx = np.arange(6, dtype=np.int64)
    y = np.zeros(6)
    r = np.ones(6)
    y[3] = np.nan
    assert k.corrected_update(x, P, y, r, idx, 6, work) == k.STATUS_NONFINITE_INPUT
    y[3] = 0.0
    r[2] = 0.0
    assert k.corrected_update(x, P, y, r, idx, 6, work) == k.STATUS_BAD_VARIANCE
    r[2] = 1.0
    bad_idx = np.array([0, 0, 1, 2, 3, 4], dtype=np.int64)
    assert k.corrected_update(x, P, y, r, bad_idx, 6, work) == k.STATUS_BAD_MEASUREMENT_INDEX
    assert k.corrected_update(x, P, y, r, np.array([7, 0, 0, 0, 0, 0], dtype=np.int64), 1, work) == (
        k.STATUS_BAD_MEASUREMENT_INDEX
    )
    assert k.corrected_update(x, P, y, r, idx, 0, work) == k.STATUS_BAD_MEASUREMENT_INDEX
    # a broken covariance makes S indefinite: reported, not propagated
    Pbad = _flat(-10.0 * np.eye(9))
    assert k.faithful_update(x, Pbad, y, r, idx, 6, work) == k.STATUS_NOT_POSITIVE_DEFINITE
    assert np.array_equal(x, x0) and np.array_equal(P, _flat(np.eye(9)))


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
assert "numpy" not in sys.modules and "numba" not in sys.modules
args = json.loads(sys.stdin.read())
x = array("d", args["x"])
P = array("d", args["P"])
work = array("d", [0.0] * k.WORK_SIZE)
q = array("d", args["q"])
st1 = k.faithful_predict(x, P, *args["acc"], *args["euler"], 0.02, 0.04, 6378137.0, 6356752.3, 9.81, q, work)
st2 = k.faithful_update(x, P, array("d", args["y"]), array("d", args["r"]), [0, 1, 2, 3, 4, 5], 6, work)
xc = array("d", args["xc"])
Pc = array("d", args["Pc"])
st3 = k.corrected_predict(xc, Pc, *args["acc"], *args["euler"], 0.02, 0.04, 0.7, 0.2, 50.0, 1.0, 1e-6, work)
st4 = k.corrected_update(xc, Pc, array("d", args["yc"]), array("d", [4.0, 4.0, 9.0]), [0, 1, 2], 3, work)
assert "numpy" not in sys.modules
print(json.dumps({"status": [st1, st2, st3, st4], "x": list(x), "P": list(P), "xc": list(xc), "Pc": list(Pc)}))
"""


def test_kernels_run_without_numpy_on_array_buffers():
    """The portable path (MicroPython's): no numba, no numpy, array('d') and list buffers."""
    import os
    import subprocess
    import sys

    x = [0.65, 0.26, 50.0, 8.0, 3.0, 0.1, 0.01, -0.02, 0.005]
    xc = [10.0, -5.0, 1.0, 8.0, 3.0, 0.1, 0.01, -0.02, 0.005]
    args = {
        "x": x, "P": list(np.eye(9).ravel()), "q": [0, 0, 0, 0.03, 0.03, 0.03, 1e-8, 1e-8, 1e-8],
        "acc": [0.2, -0.7, -9.8], "euler": [0.01, -0.03, 0.5],
        "y": [0.6500001, 0.2600001, 51.0, 7.5, 2.5, 0.0], "r": [3e-14, 3e-14, 4.0, 9.0, 9.0, 0.2],
        "xc": xc, "Pc": list(np.eye(9).ravel()), "yc": [12.0, -4.0, 0.0],
    }
    env = dict(os.environ, HYBRIDNAV_NO_JIT="1")
    out = subprocess.run(
        [sys.executable, "-c", _PORTABLE_SCRIPT], input=json.dumps(args), capture_output=True, text=True, env=env,
        check=True,
    )
    res = json.loads(out.stdout)
    assert res["status"] == [0, 0, 0, 0]
    # the same calls here (numba when available, numpy buffers)
    xa = np.array(x)
    Pa = np.eye(9).ravel()
    w = np.zeros(k.WORK_SIZE)
    q = np.array(args["q"], dtype=float)
    k.faithful_predict(xa, Pa, *args["acc"], *args["euler"], 0.02, 0.04, 6378137.0, 6356752.3, 9.81, q, w)
    k.faithful_update(xa, Pa, np.array(args["y"]), np.array(args["r"]), np.arange(6, dtype=np.int64), 6, w)
    xb = np.array(xc)
    Pb = np.eye(9).ravel()
    k.corrected_predict(xb, Pb, *args["acc"], *args["euler"], 0.02, 0.04, 0.7, 0.2, 50.0, 1.0, 1e-6, w)
    k.corrected_update(xb, Pb, np.array(args["yc"]), np.array([4.0, 4.0, 9.0]), np.arange(3, dtype=np.int64), 3, w)
    np.testing.assert_allclose(res["x"], xa, rtol=1e-13)
    np.testing.assert_allclose(res["P"], Pa, rtol=0, atol=1e-13)
    np.testing.assert_allclose(res["xc"], xb, rtol=1e-13)
    np.testing.assert_allclose(res["Pc"], Pb, rtol=0, atol=1e-13)
