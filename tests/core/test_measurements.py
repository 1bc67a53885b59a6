"""core/measurements.py, core/ekf.py and core/smoother.py.

* every measurement Jacobian against central differences of the measurement function on the
  nominal state (perturbed through the filter's own error injection, i.e. the sign convention);
* the gated update (Joseph form, and the standard form of the seed) against numpy's dense Kalman
  algebra;
* the chi-square quantile against tabulated values (Abramowitz and Stegun table 26.8);
* the error-state RTS step against the textbook full-state RTS (numpy) on a linear system.
"""

import math

import numpy as np
import pytest

from hybridnav.core import ekf
from hybridnav.core import ins15 as k
from hybridnav.core import measurements as meas
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.core.rotation import dcm_from_euler, dcm_from_quat, euler_from_quat, quat_from_euler
from hybridnav.core.smoother import rts_backward_step, rts_work_size

LAT0 = math.radians(48.1)
LON0 = math.radians(11.5)
H0 = 520.0


def _nominal(n, rng, pitch=0.3):
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (LAT0, LON0, H0)
    nom[k.NOM_POS:k.NOM_POS + 3] = (120.0, -340.0, 3.0)
    nom[k.NOM_VEL:k.NOM_VEL + 3] = (8.0, -11.0, 0.4)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(0.2, pitch, -2.3)
    nom[k.NOM_BG:k.NOM_BG + 3] = rng.normal(0.0, 1e-3, 3)
    nom[k.NOM_BA:k.NOM_BA + 3] = rng.normal(0.0, 0.05, 3)
    if n == 21:
        nom[k.NOM_SG:k.NOM_SG + 3] = rng.normal(0.0, 0.02, 3)
        nom[k.NOM_SA:k.NOM_SA + 3] = rng.normal(0.0, 0.02, 3)
    return nom


C_VB = np.array(dcm_from_euler(0.02, -0.03, 0.05))


def _models(rng):
    """(name, fill(nom, n, z, H, R) -> m) for every kernel, with non-trivial arms and mountings."""
    lat, lon, h = geodetic_from_curvilinear_offset(125.0, -338.0, 1.0, LAT0, LON0, H0)
    gyro = (0.3, -0.2, 0.5)
    return [
        ("gnss_position", lambda nom, n, z, H, R: meas.gnss_position(
            nom, n, lat, lon, h, 1.0, 1.5, 3.0, 0.8, -0.4, -1.2, z, H, R)),
        ("gnss_velocity", lambda nom, n, z, H, R: meas.gnss_velocity(
            nom, n, 8.1, -10.9, 0.3, 0.1, 0.1, 0.2, 0.8, -0.4, -1.2, *gyro, z, H, R)),
        ("nhc", lambda nom, n, z, H, R: meas.non_holonomic(nom, n, C_VB, 0.1, 0.05, 0, 0, 0, *gyro, z, H, R)),
        ("nhc_lever_arm", lambda nom, n, z, H, R: meas.non_holonomic(nom, n, C_VB, 0.1, 0.05, -1.3, 0.2, 1.4, *gyro,
                                                                     z, H, R)),
        ("odometer", lambda nom, n, z, H, R: meas.odometer_speed(nom, n, C_VB, 13.0, 0.1, math.nan, z, H, R)),
        ("zupt", lambda nom, n, z, H, R: meas.zero_velocity(nom, n, 0.01, z, H, R)),
        ("zaru", lambda nom, n, z, H, R: meas.zero_angular_rate(nom, n, 1e-3, -2e-3, 5e-4, 1e-4, 2e-4, 5e-5, z, H, R)),
        ("attitude", lambda nom, n, z, H, R: meas.attitude_euler(
            nom, n, 0.21, 0.29, -2.31, 0.01, 0.01, 0.02, 1, 1, 1, z, H, R)),
        ("yaw_only", lambda nom, n, z, H, R: meas.attitude_euler(
            nom, n, 0.0, 0.0, 3.1, 0.01, 0.01, 0.02, 0, 0, 1, z, H, R)),
    ]


def _fill(fn, nom, n):
    z = np.full(6, np.nan)
    H = np.full(6 * n, np.nan)
    R = np.full(36, np.nan)
    m = fn(nom, n, z, H, R)
    return z[:m].copy(), H[:m * n].reshape(m, n).copy(), R[:m * m].reshape(m, m).copy()


@pytest.mark.parametrize("n", [15, 21])
@pytest.mark.parametrize("index", range(9))
def test_jacobian_matches_central_differences(n, index):
    rng = np.random.default_rng(10 + index)
    nom = _nominal(n, rng)
    name, fn = _models(rng)[index]
    z0, H, R = _fill(fn, nom, n)
    assert np.all(np.isfinite(H)) and np.all(np.isfinite(R))
    steps = np.array([1e-2] * 3 + [1e-3] * 3 + [1e-6] * 3 + [1e-6] * 3 + [1e-4] * 3 + [1e-5] * (n - 15))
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
    # dropped terms: the Earth-rate lever-arm term's attitude dependence (~1e-4 of the kept one)
    assert np.all(np.abs(num - H) <= 1e-4 * scale + 1e-9), (name, np.abs(num - H).max(), num, H)
    assert np.all(np.diag(R) > 0.0) and np.allclose(R, R.T)


def test_measurement_values_at_truth_are_zero():
    """A measurement built from the nominal state's own prediction gives z = 0."""
    rng = np.random.default_rng(1)
    nom = _nominal(15, rng)
    lat, lon, h = k.nominal_geodetic(nom)
    z, _, _ = _fill(lambda nm, n, z, H, R: meas.gnss_position(nm, n, lat, lon, h, 1, 1, 1, 0, 0, 0, z, H, R), nom, 15)
    assert np.max(np.abs(z)) < 1e-6
    c = np.array(dcm_from_quat(tuple(nom[k.NOM_Q:k.NOM_Q + 4]))).reshape(3, 3)
    v_b = c.T @ nom[k.NOM_VEL:k.NOM_VEL + 3]
    z, _, _ = _fill(lambda nm, n, z, H, R: meas.odometer_speed(nm, n, np.eye(3).ravel(), v_b[0], 0.1, math.nan, z, H, R),
                    nom, 15)
    assert abs(z[0]) < 1e-12
    z, _, _ = _fill(lambda nm, n, z, H, R: meas.non_holonomic(nm, n, np.eye(3).ravel(), 0.1, 0.1, 0, 0, 0, 0.3, 0.1,
                                                               -0.2, z, H, R), nom, 15)
    assert np.allclose(z, -v_b[1:], atol=1e-12)
    # with a lever arm the point's velocity v_b + omega x l, omega the gyro less the nominal bias
    lever = np.array([-1.3, 0.2, 1.4])
    gyro = np.array([0.3, 0.1, -0.2])
    z, _, _ = _fill(lambda nm, n, z, H, R: meas.non_holonomic(nm, n, np.eye(3).ravel(), 0.1, 0.1, *lever, *gyro,
                                                               z, H, R), nom, 15)
    v_point = v_b + np.cross(gyro - nom[k.NOM_BG:k.NOM_BG + 3], lever)
    assert np.allclose(z, -v_point[1:], atol=1e-12)
    r, p, y = euler_from_quat(tuple(nom[k.NOM_Q:k.NOM_Q + 4]))
    z, _, _ = _fill(lambda nm, n, z, H, R: meas.attitude_euler(nm, n, r, p, y + 2 * math.pi, 1, 1, 1, 1, 1, 1,
                                                                z, H, R), nom, 15)
    assert np.max(np.abs(z)) < 1e-12  # yaw innovation wrapped


def _dense_kalman(x, P, z, H, R, joseph=True):
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    nu = z - H @ x
    I_KH = np.eye(len(x)) - K @ H
    P_new = I_KH @ P @ I_KH.T + K @ R @ K.T if joseph else I_KH @ P
    return x + K @ nu, P_new, float(nu @ np.linalg.solve(S, nu))


@pytest.mark.parametrize("joseph", [1, 0])
@pytest.mark.parametrize("n,m", [(15, 3), (21, 2), (15, 1), (9, 6)])
def test_ekf_update_matches_dense_kalman(n, m, joseph):
    """``joseph`` 1: the Joseph form, exactly symmetric; 0: the standard form ``(I - K H) P`` (the
    seed's), each against its dense numpy formula (which differ far above the tolerance for a
    gain that is not the optimal one, and to rounding only for the optimal one used here)."""
    rng = np.random.default_rng(n * 10 + m)
    a = rng.normal(size=(n, n))
    P = a @ a.T + np.eye(n)
    x = rng.normal(size=n) * 0.1
    H = rng.normal(size=(m, n))
    H[:, rng.choice(n, n // 2, replace=False)] = 0.0  # sparse, as the measurement kernels make it
    b = rng.normal(size=(m, m))
    R = b @ b.T + np.eye(m)
    z = rng.normal(size=m)
    x_ref, P_ref, nis_ref = _dense_kalman(x, P, z, H, R, joseph == 1)
    xb, Pb = x.copy(), P.ravel().copy()
    work = np.zeros(ekf.update_work_size(n, m))
    st, nis = ekf.ekf_update(xb, Pb, n, z, H.ravel(), R.ravel(), m, 0.0, joseph, work)
    assert st == ekf.STATUS_OK
    assert nis == pytest.approx(nis_ref, rel=1e-9)
    assert np.allclose(xb, x_ref, rtol=1e-9, atol=1e-12)
    assert np.allclose(Pb.reshape(n, n), P_ref, rtol=1e-8, atol=1e-10)
    if joseph == 1:
        assert np.array_equal(Pb.reshape(n, n), Pb.reshape(n, n).T)


def _kept_block_projector(n, lo, hi, u=None):
    """The projector of the states ``lo .. hi - 1`` (a diagonal of 1), with ``u`` also ``u u^T`` on the
    states 12-14 (a bias block's direction)."""
    proj = np.zeros((n, n))
    proj[np.arange(lo, hi), np.arange(lo, hi)] = 1.0
    if u is not None:
        proj[12:15, 12:15] = np.outer(u, u)
    return proj


@pytest.mark.parametrize("lo, hi, with_direction", [(0, 6, False), (3, 6, False), (6, 15, False), (0, 6, True)])
def test_ekf_update_with_a_projected_gain_is_the_dense_consider_update(lo, hi, with_direction):
    """``ekf_update_states`` with ``project`` 1: the Kalman gain ``K`` made ``Pi K``, and the Joseph form
    with that gain, against the dense numpy formulas.  A diagonal ``Pi`` keeps the states outside its
    range at their estimates and covariance block; ``u u^T`` on a block moves that block's estimate along
    ``u`` alone and keeps its variance across ``u``."""
    rng = np.random.default_rng(lo * 100 + hi + with_direction)
    n, m = 15, 3
    a = rng.normal(size=(n, n))
    P = a @ a.T + np.eye(n)
    x = rng.normal(size=n) * 0.1
    H = np.zeros((m, n))
    H[np.arange(m), 3 + np.arange(m)] = 1.0  # a ZUPT's rows: the velocity
    R = np.diag([0.02 ** 2] * m)
    z = rng.normal(size=m)
    u = None
    if with_direction:
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
    proj = _kept_block_projector(n, lo, hi, u)
    S = H @ P @ H.T + R
    K = proj @ (P @ H.T @ np.linalg.inv(S))
    x_ref = x + K @ (z - H @ x)
    A = np.eye(n) - K @ H
    P_ref = A @ P @ A.T + K @ R @ K.T
    xb, Pb = x.copy(), P.ravel().copy()
    work = np.zeros(ekf.update_work_size(n, m))
    st, _nis = ekf.ekf_update_states(xb, Pb, n, z, H.ravel(), R.ravel(), m, 0.0, 1, work, proj.ravel(), 1)
    assert st == ekf.STATUS_OK
    Pb = Pb.reshape(n, n)
    assert np.allclose(xb, x_ref, rtol=1e-9, atol=1e-12)
    assert np.allclose(Pb, P_ref, rtol=1e-8, atol=1e-10)
    assert np.all(np.linalg.eigvalsh(Pb) > 0.0)
    outside = np.r_[0:lo, hi:12, 15:n] if with_direction else np.r_[0:lo, hi:n]
    assert np.array_equal(xb[outside], x[outside])
    assert np.allclose(Pb[np.ix_(outside, outside)], P[np.ix_(outside, outside)], rtol=1e-12, atol=1e-12)
    if with_direction:
        step = xb[12:15] - x[12:15]
        assert np.linalg.norm(step) > 1e-6 and np.allclose(np.cross(step, u), 0.0, atol=1e-12)
        across = np.linalg.svd(np.outer(u, u))[0][:, 1:]  # two unit vectors across u
        assert np.allclose(across.T @ Pb[12:15, 12:15] @ across, across.T @ P[12:15, 12:15] @ across,
                           rtol=1e-12, atol=1e-12)
    # the identity projects nothing away: the Kalman update to rounding
    xk, Pk = x.copy(), P.ravel().copy()
    ekf.ekf_update(xk, Pk, n, z, H.ravel(), R.ravel(), m, 0.0, 1, work)
    xi, Pi = x.copy(), P.ravel().copy()
    ekf.ekf_update_states(xi, Pi, n, z, H.ravel(), R.ravel(), m, 0.0, 1, work, np.eye(n).ravel(), 1)
    assert np.allclose(xi, xk, rtol=1e-12, atol=1e-14) and np.allclose(Pi, Pk, rtol=1e-10, atol=1e-12)
    # a projected gain is refused with the standard form, and a flag other than 0 or 1
    for joseph, project in ((0, 1), (1, 2), (1, -1)):
        st, _ = ekf.ekf_update_states(x.copy(), P.ravel().copy(), n, z, H.ravel(), R.ravel(), m, 0.0, joseph, work,
                                      proj.ravel(), project)
        assert st == ekf.STATUS_BAD_SIZE, (joseph, project)


def test_ekf_update_standard_form_is_not_symmetrised():
    """With the optimal gain both forms give the same ``x`` and ``P`` up to rounding (the dense
    references above cannot tell them apart), so what tells them apart is the symmetrisation:
    ``joseph`` 1 returns an exactly symmetric ``P``; ``joseph`` 0 returns ``(I - K H) P`` as
    computed, whose rounding leaves it slightly asymmetric (the seed's arithmetic, section 4.1.3)."""
    rng = np.random.default_rng(3)
    n, m = 9, 6
    a = rng.normal(size=(n, n))
    P = a @ a.T + np.eye(n)
    H = np.zeros((m, n))
    H[np.arange(m), np.arange(m)] = 1.0
    R = np.diag(rng.uniform(0.5, 2.0, m))
    z = rng.normal(size=m)
    out = []
    for joseph in (0, 1):
        x = np.zeros(n)
        Pb = P.ravel().copy()
        st, _ = ekf.ekf_update(x, Pb, n, z, H.ravel(), R.ravel(), m, 0.0, joseph, np.zeros(ekf.update_work_size(n, m)))
        assert st == ekf.STATUS_OK
        out.append((x, Pb.reshape(n, n)))
    (x0, P0), (x1, P1) = out
    assert np.array_equal(x0, x1)  # the same gain and innovation: the state update is one computation
    assert np.allclose(P0, P1, rtol=0, atol=1e-12 * np.abs(P).max())
    assert np.array_equal(P1, P1.T)
    assert 0.0 < np.abs(P0 - P0.T).max() < 1e-12 * np.abs(P).max()


def test_ekf_gate_rejects_and_leaves_state_untouched():
    n, m = 15, 3
    P = np.eye(n).ravel()
    x = np.zeros(n)
    H = np.zeros((m, n))
    H[:, :3] = np.eye(3)
    R = np.eye(3)
    z = np.array([10.0, 0.0, 0.0])  # NIS = 100 / 2 = 50
    work = np.zeros(ekf.update_work_size(n, m))
    thr = ekf.chi2_quantile_int(0.999, 3)
    st, nis = ekf.ekf_update(x, P, n, z, H.ravel(), R.ravel(), m, thr, 1, work)
    assert st == ekf.STATUS_GATE_REJECTED and nis == pytest.approx(50.0)
    assert np.all(x == 0.0) and np.array_equal(P, np.eye(n).ravel())
    z[0] = 3.0  # NIS 4.5 < 16.27
    st, nis = ekf.ekf_update(x, P, n, z, H.ravel(), R.ravel(), m, thr, 1, work)
    assert st == ekf.STATUS_OK and x[0] == pytest.approx(1.5)
    # bad inputs
    assert ekf.ekf_update(x, P, n, np.array([np.nan, 0, 0]), H.ravel(), R.ravel(), m, thr, 1, work)[0] == \
        ekf.STATUS_NONFINITE_INPUT
    assert ekf.ekf_update(x, P, n, z, H.ravel(), np.zeros(9), m, thr, 1, work)[0] == ekf.STATUS_BAD_VARIANCE


@pytest.mark.parametrize("prob,dof,table", [
    (0.95, 1, 3.841), (0.95, 2, 5.991), (0.95, 3, 7.815), (0.99, 2, 9.210), (0.99, 6, 16.812),
    (0.999, 1, 10.828), (0.999, 2, 13.816), (0.999, 3, 16.266), (0.999, 6, 22.458), (0.05, 3, 0.352),
    (0.975, 45, 65.410), (0.025, 45, 28.366),
])
def test_chi2_quantile_matches_tables(prob, dof, table):
    assert ekf.chi2_quantile_int(prob, dof) == pytest.approx(table, abs=1.5e-3)


def test_chi2_quantile_rejects_bad_arguments():
    with pytest.raises(ValueError, match="prob"):
        ekf.chi2_quantile_int(1.0, 3)
    with pytest.raises(ValueError, match="dof"):
        ekf.chi2_quantile_int(0.9, 2.5)


def test_error_state_rts_equals_full_state_rts_on_a_linear_system():
    """Linear system: closed-loop error-state storage + rts_backward_step = textbook RTS (numpy)."""
    rng = np.random.default_rng(7)
    n, m, N = 4, 2, 30
    dt = 0.5
    F = np.eye(n)
    F[0, 1] = dt
    F[2, 3] = dt
    F[1, 3] = 0.1 * dt
    Q = np.diag([1e-3, 1e-2, 1e-3, 1e-2])
    H = np.zeros((m, n))
    H[0, 0] = 1.0
    H[1, 2] = 1.0
    R = np.eye(m) * 0.5
    x = rng.normal(size=n)
    truth, zs = [], []
    for _ in range(N):
        x = F @ x + rng.multivariate_normal(np.zeros(n), Q)
        truth.append(x)
        zs.append(H @ x + rng.multivariate_normal(np.zeros(m), R))
    # textbook forward filter + RTS
    xf, Pf, xp, Pp = [], [], [], []
    xe = np.zeros(n)
    Pe = np.eye(n) * 4.0
    for i in range(N):
        if i > 0:
            xe = F @ xe
            Pe = F @ Pe @ F.T + Q
        xp.append(xe.copy())
        Pp.append(Pe.copy())
        xe, Pe, _ = _dense_kalman(xe, Pe, zs[i], H, R)
        xf.append(xe.copy())
        Pf.append(Pe.copy())
    xs = [None] * N
    Ps = [None] * N
    xs[-1], Ps[-1] = xf[-1], Pf[-1]
    for i in range(N - 2, -1, -1):
        A = Pf[i] @ F.T @ np.linalg.inv(Pp[i + 1])
        xs[i] = xf[i] + A @ (xs[i + 1] - xp[i + 1])
        Ps[i] = Pf[i] + A @ (Ps[i + 1] - Pp[i + 1]) @ A.T
    # error-state form: u(k) = xf(k) - xp(k); ds(k) relative to xf(k)
    ds_next = np.zeros(n)
    Ps_next = Pf[-1].ravel().copy()
    work = np.zeros(rts_work_size(n))
    for i in range(N - 2, -1, -1):
        e = ds_next + (xf[i + 1] - xp[i + 1])
        ds = np.zeros(n)
        Ps_i = np.zeros(n * n)
        assert rts_backward_step(Pf[i].ravel(), Pp[i + 1].ravel(), F.ravel(), Ps_next, e, n, ds, Ps_i, work) == 0
        assert np.allclose(xf[i] + ds, xs[i], atol=1e-10)
        assert np.allclose(Ps_i.reshape(n, n), Ps[i], atol=1e-10)
        ds_next, Ps_next = ds, Ps_i
    # and smoothing helps: smaller error than filtering on this run
    ef = np.mean([np.sum((a - b) ** 2) for a, b in zip(xf, truth)])
    es = np.mean([np.sum((a - b) ** 2) for a, b in zip(xs, truth)])
    assert es < ef
