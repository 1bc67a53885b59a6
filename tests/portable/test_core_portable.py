"""Portable tests of the core and the portable sensor modules: run under CPython (pytest) and MicroPython.

Only ``math``, ``array`` and the package: no pytest, numpy or reference
libraries, so every expected value here is analytic (a closed form written out
in the test from the cited equations), a defining constant, a round trip or a
hand-derived single filter step.  Buffers are ``array('d')`` as on a
microcontroller.  Run under MicroPython with ``run_portable.py`` (through
``tools/micropython/run.mjs``); pytest collects the same functions on CPython
(``check`` raises).
"""

import math
from array import array

from harness import approx, check, check_all_close, check_close

from hybridnav.core import ahrs9 as k
from hybridnav.core import ekf
from hybridnav.core.constants import (
    WGS84_A_M,
    WGS84_B_M,
    WGS84_E2,
    WGS84_GAMMA_E_MPS2,
    WGS84_GAMMA_P_MPS2,
    WGS84_OMEGA_IE_RADPS,
    deg_to_rad,
    knots_to_mps,
)
from hybridnav.core.earth import earth_rate_n, normal_gravity, radii_of_curvature, transport_rate_n
from hybridnav.core.frames import (
    curvilinear_offset_from_geodetic,
    ecef_to_geodetic,
    geodetic_from_curvilinear_offset,
    geodetic_to_ecef,
    geodetic_to_ned,
    ned_to_geodetic,
)
from hybridnav.core.linalg import (
    LINALG_NOT_POSITIVE_DEFINITE,
    LINALG_OK,
    cholesky_inplace,
    cholesky_solve_inplace,
    symmetrize_inplace,
)
from hybridnav.core.rotation import (
    dcm_from_euler,
    dcm_from_quat,
    dcm_thesis,
    euler_from_dcm,
    mat3_mul,
    mat3_transpose,
    mat3_vec,
    quat_from_euler,
)
from hybridnav.sensors import nmea


class _Lcg:
    """Fixed-seed pseudo-random floats (Numerical Recipes LCG) identical on every Python."""

    def __init__(self, seed):
        self.state = seed & 0xFFFFFFFF

    def uniform(self, lo, hi):
        self.state = (1664525 * self.state + 1013904223) & 0xFFFFFFFF
        return lo + (hi - lo) * (self.state / 4294967296.0)


def _zeros(n):
    return array("d", [0.0] * n)


def _eye9():
    p = _zeros(81)
    for i in range(9):
        p[i * 9 + i] = 1.0
    return p


# ---------------------------------------------------------------------------
# rotation


def _rx(a):  # elementary frame rotation about x (Groves eq. 2.17 style)
    c, s = math.cos(a), math.sin(a)
    return (1.0, 0.0, 0.0, 0.0, c, s, 0.0, -s, c)


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return (c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c)


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return (c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)


def test_dcm_from_euler_quarter_turns():
    q = 0.5 * math.pi
    # yaw +90 deg: body forward points east
    check_all_close("yaw90 x_b", mat3_vec(dcm_from_euler(0.0, 0.0, q), 1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.0, 1e-15)
    # pitch +90 deg (nose up): body forward points up, i.e. -down
    check_all_close("pitch90 x_b", mat3_vec(dcm_from_euler(0.0, q, 0.0), 1.0, 0.0, 0.0), (0.0, 0.0, -1.0), 0.0, 1e-15)
    # roll +90 deg (right wing down): body right points down
    check_all_close("roll90 y_b", mat3_vec(dcm_from_euler(q, 0.0, 0.0), 0.0, 1.0, 0.0), (0.0, 0.0, 1.0), 0.0, 1e-15)


def test_dcm_from_euler_is_transpose_of_frame_rotation_product():
    # C_bn = Rx(roll) Ry(pitch) Rz(yaw) with elementary frame rotations (Groves eq. 2.22)
    rng = _Lcg(1)
    for _ in range(20):
        r, p, y = rng.uniform(-3.1, 3.1), rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1)
        c_bn = mat3_mul(_rx(r), mat3_mul(_ry(p), _rz(y)))
        check_all_close("C_nb", dcm_from_euler(r, p, y), mat3_transpose(c_bn), 0.0, 1e-15)


def test_dcm_orthonormal_and_euler_round_trip():
    rng = _Lcg(2)
    for _ in range(50):
        r, p, y = rng.uniform(-3.1, 3.1), rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1)
        c = dcm_from_euler(r, p, y)
        ident = mat3_mul(c, mat3_transpose(c))
        check_all_close("C C^T", ident, (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), 0.0, 1e-15)
        det = (c[0] * (c[4] * c[8] - c[5] * c[7]) - c[1] * (c[3] * c[8] - c[5] * c[6])
               + c[2] * (c[3] * c[7] - c[4] * c[6]))
        check_close("det", det, 1.0, 0.0, 1e-14)
        check_all_close("euler", euler_from_dcm(c), (r, p, y), 0.0, 1e-12)
        # the quaternion path gives the same rotation
        check_all_close("quat dcm", dcm_from_quat(quat_from_euler(r, p, y)), c, 0.0, 1e-15)


def test_dcm_thesis_differs_from_zyx_but_agrees_for_single_axis_yaw():
    # The seed's printed matrix is (Rx Ry Rz)^T of vector rotations: for yaw alone it is the
    # transpose of the ZYX C_nb (THESIS.md section 4 erratum); for zero angles both are I.
    y = 0.7
    check_all_close("yaw only", dcm_thesis(0.0, 0.0, y), mat3_transpose(dcm_from_euler(0.0, 0.0, y)), 0.0, 1e-15)
    check_all_close("zero", dcm_thesis(0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), 0.0, 0.0)
    c = dcm_thesis(0.3, -0.2, 1.1)
    check_all_close("orthonormal", mat3_mul(c, mat3_transpose(c)), (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
                    0.0, 1e-15)


# ---------------------------------------------------------------------------
# earth


def test_radii_at_equator_and_pole():
    r_n, r_e = radii_of_curvature(0.0)
    check_close("R_N equator = a (1 - e2)", r_n, WGS84_A_M * (1.0 - WGS84_E2), 1e-15)
    check_close("R_E equator = a", r_e, WGS84_A_M, 1e-15)
    r_n, r_e = radii_of_curvature(0.5 * math.pi)
    check_close("R_N pole = a^2 / b", r_n, WGS84_A_M * WGS84_A_M / WGS84_B_M, 1e-14)
    check_close("R_E pole = a^2 / b", r_e, WGS84_A_M * WGS84_A_M / WGS84_B_M, 1e-14)


def test_normal_gravity_defining_values():
    # Somigliana reproduces the defining equatorial and polar gravity (TR8350.2 table 3.4)
    check_close("equator", normal_gravity(0.0, 0.0), WGS84_GAMMA_E_MPS2, 1e-12)
    check_close("pole", normal_gravity(0.5 * math.pi, 0.0), WGS84_GAMMA_P_MPS2, 1e-9)
    # free-air gradient about -3.086e-6 /s^2 near the surface
    grad = (normal_gravity(0.8, 100.0) - normal_gravity(0.8, 0.0)) / 100.0
    check("free-air gradient", -3.10e-6 < grad < -3.07e-6, "%r" % grad)


def test_earth_and_transport_rate():
    check_all_close("equator", earth_rate_n(0.0), (WGS84_OMEGA_IE_RADPS, 0.0, 0.0), 1e-15)
    w = earth_rate_n(0.6)
    check_close("norm", math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2), WGS84_OMEGA_IE_RADPS, 1e-15)
    # east at the equator: rotation about north of v_e / (R_E + h), nothing about down (tan 0)
    t = transport_rate_n(0.0, 100.0, 0.0, 20.0)
    check_all_close("transport", t, (20.0 / (WGS84_A_M + 100.0), 0.0, 0.0), 1e-15)


# ---------------------------------------------------------------------------
# frames


def test_geodetic_to_ecef_axes():
    check_all_close("(0,0,0)", geodetic_to_ecef(0.0, 0.0, 0.0), (WGS84_A_M, 0.0, 0.0), 0.0, 1e-9)
    check_all_close("(0,90E,h)", geodetic_to_ecef(0.0, 0.5 * math.pi, 10.0), (0.0, WGS84_A_M + 10.0, 0.0), 0.0, 1e-9)
    check_all_close("north pole", geodetic_to_ecef(0.5 * math.pi, 0.0, 5.0), (0.0, 0.0, WGS84_B_M + 5.0), 0.0, 1e-9)


def test_ecef_geodetic_round_trip():
    rng = _Lcg(3)
    for _ in range(50):
        lat, lon, h = rng.uniform(-1.55, 1.55), rng.uniform(-3.1, 3.1), rng.uniform(-400.0, 20000.0)
        back = ecef_to_geodetic(*geodetic_to_ecef(lat, lon, h))
        check_close("lat", back[0], lat, 0.0, 1e-13)
        check_close("lon", back[1], lon, 0.0, 1e-13)
        check_close("h", back[2], h, 0.0, 1e-7)


def test_ned_of_point_straight_above_and_round_trip():
    lat0, lon0, h0 = deg_to_rad(43.7), deg_to_rad(10.4), 12.0
    check_all_close("above", geodetic_to_ned(lat0, lon0, h0 + 1000.0, lat0, lon0, h0), (0.0, 0.0, -1000.0), 0.0, 1e-8)
    rng = _Lcg(4)
    for _ in range(20):
        n, e, d = rng.uniform(-5e3, 5e3), rng.uniform(-5e3, 5e3), rng.uniform(-200.0, 200.0)
        back = geodetic_to_ned(*(ned_to_geodetic(n, e, d, lat0, lon0, h0) + (lat0, lon0, h0)))
        check_all_close("ned", back, (n, e, d), 0.0, 1e-7)
        lat, lon, h = geodetic_from_curvilinear_offset(n, e, d, lat0, lon0, h0)
        check_all_close("curvilinear", curvilinear_offset_from_geodetic(lat, lon, h, lat0, lon0, h0),
                        (n, e, d), 0.0, 1e-7)


# ---------------------------------------------------------------------------
# linalg


def test_cholesky_recovers_factor_and_solves():
    ell = (2.0, 0.0, 0.0, -1.0, 3.0, 0.0, 0.5, 0.25, 1.5)
    a = _zeros(4 + 9)  # offset 4 inside a larger buffer
    for i in range(3):
        for j in range(3):
            a[4 + i * 3 + j] = sum(ell[i * 3 + m] * ell[j * 3 + m] for m in range(3))
    a_copy = [a[4 + i] for i in range(9)]
    check("status", cholesky_inplace(a, 4, 3) == LINALG_OK)
    check_all_close("L", [a[4 + i] for i in range(9)], ell, 1e-15, 1e-15)
    # A X = B for two right-hand sides, checked through the residual with the original A
    xb = array("d", [1.0, -2.0, 0.5, 4.0, 3.0, -1.0])
    b = array("d", xb)
    cholesky_solve_inplace(a, 4, 3, b, 0, 2)
    for i in range(3):
        for c in range(2):
            r = sum(a_copy[i * 3 + m] * b[m * 2 + c] for m in range(3))
            check_close("residual", r, xb[i * 2 + c], 1e-14, 1e-14)


def test_cholesky_rejects_indefinite_and_nan():
    a = array("d", [1.0, 2.0, 2.0, 1.0])
    check("indefinite", cholesky_inplace(a, 0, 2) == LINALG_NOT_POSITIVE_DEFINITE)
    a = array("d", [float("nan"), 0.0, 0.0, 1.0])
    check("nan", cholesky_inplace(a, 0, 2) == LINALG_NOT_POSITIVE_DEFINITE)


def test_symmetrize_exact():
    a = array("d", [1.0, 0.1 + 0.2, 0.3, 2.0])
    symmetrize_inplace(a, 0, 2)
    check("mirror", a[1] == a[2])
    check_close("mean", a[1], 0.5 * (0.1 + 0.2 + 0.3), 1e-15)


# ---------------------------------------------------------------------------
# ahrs9: faithful model


def test_faithful_predict_level_step_by_hand():
    # Zero angles and declination: the seed's DCM is I, so dcm = dt I and every term of
    # THESIS.md section 4's step can be written out (F[0,3] = dt/(R_ns+h) ...).
    dt = 0.02
    r_ew, r_ns, g = 6378137.0, 6356752.314245, 9.81
    lat, lon, h = 0.7, 0.2, 50.0
    v = (8.0, 3.0, 0.1)
    b = (0.01, -0.02, 0.005)
    acc = (0.3, -0.4, -9.7)
    x = array("d", [lat, lon, h, v[0], v[1], v[2], b[0], b[1], b[2]])
    P = _eye9()
    q = array("d", [0.0, 0.0, 0.0, 0.0324, 0.0324, 0.0324, 1e-8, 1e-8, 1e-8])
    work = _zeros(k.WORK_SIZE)
    st = k.faithful_predict(x, P, acc[0], acc[1], acc[2], 0.0, 0.0, 0.0, dt, 0.0, r_ew, r_ns, g, q, work)
    check("status", st == k.STATUS_OK, "%d" % st)
    f = (dt / (r_ns + h), dt / ((r_ew + h) * math.cos(lat)), -dt)
    gu = (dt * acc[0], dt * acc[1], dt * acc[2] + dt * g)
    pos0 = (lat, lon, h)
    for i in range(3):
        check_close("pos %d" % i, x[i], pos0[i] + f[i] * v[i] + 0.5 * f[i] * gu[i], 1e-15)
        check_close("vel %d" % i, x[3 + i], v[i] - dt * b[i] + gu[i], 1e-15)
        check("bias %d" % i, x[6 + i] == b[i])
        check_close("P pos", P[i * 9 + i], 1.0 + f[i] * f[i], 1e-15)
        check_close("P pos-vel", P[i * 9 + 3 + i], f[i], 1e-15)
        check_close("P vel", P[(3 + i) * 9 + 3 + i], 1.0 + dt * dt + 0.0324, 1e-15)
        check_close("P vel-bias", P[(3 + i) * 9 + 6 + i], -dt, 1e-15)
        check_close("P bias", P[(6 + i) * 9 + 6 + i], 1.0 + 1e-8, 1e-15)
        check("P pos-bias zero", P[i * 9 + 6 + i] == 0.0)


def _meas_buffers():
    """``(z, H, R, uwork)`` of one GNSS update of the 9-state filter."""
    return (_zeros(k.N_MEAS), _zeros(k.N_MEAS * k.N_STATE), _zeros(k.N_MEAS * k.N_MEAS),
            _zeros(ekf.update_work_size(k.N_STATE, k.N_MEAS)))


def test_faithful_update_scalar_by_hand():
    # one measured component (the height: H a unit row) through the one update, standard form:
    # K = P/(P + R), x += K (y - x), P' = P R / (P + R) (seed section 4.1.3)
    x = array("d", [0.7, 0.2, 50.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0])
    P = _eye9()
    P[2 * 9 + 2] = 9.0
    z = array("d", [53.0])
    H = _zeros(9)
    H[2] = 1.0
    R = array("d", [4.0])
    uwork = _zeros(ekf.update_work_size(9, 1))
    st, nis = ekf.ekf_update(x, P, 9, z, H, R, 1, 0.0, 0, uwork)
    check("status", st == k.STATUS_OK)
    check_close("h", x[2], 50.0 + 9.0 / 13.0 * 3.0, 1e-15)
    check_close("P h", P[2 * 9 + 2], 9.0 * 4.0 / 13.0, 1e-15)
    check_close("nis", nis, 9.0 / 13.0, 1e-15)
    check("others untouched", x[0] == 0.7 and x[3] == 1.0 and P[0] == 1.0)


def test_faithful_position_fix_by_hand():
    # a position-only fix (gnss_measurement: the rows of H = [I6 | 0] for lat, lon, h) on a diagonal
    # P: three independent scalar updates, each K = P/(P + R); velocity and bias untouched
    x = array("d", [0.7, 0.2, 50.0, 1.0, 2.0, 0.0, 0.01, 0.0, 0.0])
    P = _eye9()
    p_pos = (2e-12, 3e-12, 9.0)
    for i in range(3):
        P[i * 9 + i] = p_pos[i]
    fix = (0.7 + 1e-6, 0.2 - 2e-6, 53.0)
    r = (1e-12, 1e-12, 4.0)
    nan = float("nan")
    z, H, R, uwork = _meas_buffers()
    m = k.gnss_measurement(x, 1, fix[0], fix[1], fix[2], 0.0, 0.0, 0.0, r[0], r[1], r[2], nan, nan, nan,
                           1.0, 1.0, 1.0, z, H, R)
    check("rows", m == 3, "%d" % m)
    x0 = array("d", x)
    st, _nis = ekf.ekf_update(x, P, 9, z, H, R, m, 0.0, 0, uwork)
    check("status", st == k.STATUS_OK)
    for i in range(3):
        kg = p_pos[i] / (p_pos[i] + r[i])
        check_close("x %d" % i, x[i], x0[i] + kg * (fix[i] - x0[i]), 1e-14)
        check_close("P %d" % i, P[i * 9 + i], p_pos[i] * r[i] / (p_pos[i] + r[i]), 1e-12)
    for i in range(3, 9):
        check("untouched %d" % i, x[i] == x0[i] and P[i * 9 + i] == 1.0)


def test_six_row_update_matches_sequential_scalar_updates():
    # For a diagonal R a batch update equals the scalar updates in sequence (Groves section 3.2.7):
    # an independent route through the same equations; gnss_measurement's six rows (faithful
    # units), both forms of the update
    rng = _Lcg(5)
    x0 = array("d", [0.7, 0.2, 50.0, 8.0, 3.0, 0.1, 0.01, -0.02, 0.005])
    P0 = _zeros(81)
    # a well-conditioned SPD P = M M^T + I
    m = [rng.uniform(-0.5, 0.5) for _ in range(81)]
    for i in range(9):
        for j in range(9):
            P0[i * 9 + j] = sum(m[i * 9 + t] * m[j * 9 + t] for t in range(9)) + (1.0 if i == j else 0.0)
    y = [x0[i] + rng.uniform(-1.0, 1.0) for i in range(6)]
    r = [rng.uniform(0.5, 2.0) for _ in range(6)]
    z, H, R, uwork = _meas_buffers()
    for joseph in (0, 1):
        x = array("d", x0)
        P = array("d", P0)
        rows = k.gnss_measurement(x, 1, y[0], y[1], y[2], 0.0, 0.0, 0.0, r[0], r[1], r[2], y[3], y[4], y[5],
                                  r[3], r[4], r[5], z, H, R)
        check("rows", rows == 6)
        check("batch", ekf.ekf_update(x, P, 9, z, H, R, 6, 0.0, joseph, uwork)[0] == k.STATUS_OK)
        xs = array("d", x0)
        Ps = array("d", P0)
        h1 = _zeros(9)
        w1 = _zeros(ekf.update_work_size(9, 1))
        for a in range(6):
            for j in range(9):
                h1[j] = 1.0 if j == a else 0.0
            st, _nis = ekf.ekf_update(xs, Ps, 9, array("d", [y[a]]), h1, array("d", [r[a]]), 1, 0.0, joseph, w1)
            check("scalar", st == k.STATUS_OK)
        check_all_close("x", xs, x, 1e-12, 1e-12)
        check_all_close("P", Ps, P, 1e-10, 1e-12)


def test_kernels_reject_bad_input_and_leave_state():
    x = array("d", [0.7, 0.2, 50.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0])
    P = _eye9()
    x0 = array("d", x)
    P0 = array("d", P)
    q = _zeros(9)
    work = _zeros(k.WORK_SIZE)
    nan = float("nan")
    check("nan acc", k.faithful_predict(x, P, nan, 0.0, -9.8, 0.0, 0.0, 0.0, 0.02, 0.0, 6378137.0, 6356752.0,
                                        9.81, q, work) == k.STATUS_NONFINITE_INPUT)
    check("dt 0", k.faithful_predict(x, P, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0, 0.0, 0.0, 6378137.0, 6356752.0,
                                     9.81, q, work) == k.STATUS_BAD_DT)
    check("neg q", k.corrected_predict(x, P, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0, 0.02, 0.0, 0.7, 0.2, 50.0, -1.0, 0.0,
                                       work) == k.STATUS_BAD_VARIANCE)
    z, H, R, uwork = _meas_buffers()
    m = k.gnss_measurement(x, 0, nan, 0.2, 50.0, 0.7, 0.2, 50.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0,
                           z, H, R)
    check("nan position", ekf.ekf_update(x, P, 9, z, H, R, m, 0.0, 1, uwork)[0] == ekf.STATUS_NONFINITE_INPUT)
    m = k.gnss_measurement(x, 1, 0.7, 0.2, 50.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0,
                           z, H, R)
    check("zero variance", ekf.ekf_update(x, P, 9, z, H, R, m, 0.0, 0, uwork)[0] == ekf.STATUS_BAD_VARIANCE)
    check("no rows", ekf.ekf_update(x, P, 9, z, H, R, 0, 0.0, 0, uwork)[0] == ekf.STATUS_BAD_SIZE)
    check("x unchanged", list(x) == list(x0))
    check("P unchanged", list(P) == list(P0))


# ---------------------------------------------------------------------------
# ahrs9: corrected model


def test_corrected_predict_at_rest_stays_at_rest():
    # Level, still, f_b = -g(lat, h) on z: the mechanisation must give zero acceleration
    # (Coriolis vanishes at v = 0), so position and velocity stay zero over 1 s.
    lat0, lon0, h0 = deg_to_rad(43.7), deg_to_rad(10.4), 20.0
    g = normal_gravity(lat0, h0)
    x = _zeros(9)
    P = _eye9()
    work = _zeros(k.WORK_SIZE)
    for _ in range(50):
        st = k.corrected_predict(x, P, 0.0, 0.0, -g, 0.0, 0.0, 0.3, 0.02, 0.05, lat0, lon0, h0, 1.62, 5e-7, work)
        check("status", st == k.STATUS_OK)
    for i in range(6):
        check_close("x %d" % i, x[i], 0.0, 0.0, 1e-9)
    for i in range(9):
        for j in range(9):
            check("P symmetric", P[i * 9 + j] == P[j * 9 + i])
    # velocity variance grows by q dt per step plus the bias coupling, position by more
    check("P vel grew", P[3 * 9 + 3] > 1.0 + 50 * 1.62 * 0.02 * 0.999)


def test_corrected_predict_constant_acceleration_north():
    # Level with yaw 0 and 1 m/s^2 of forward specific force beyond gravity: v_N = a t and
    # n = a t^2 / 2 to within the Earth-rate terms (2 Omega v t ~ 1e-4 relative over 10 s).
    lat0, lon0, h0 = deg_to_rad(43.7), deg_to_rad(10.4), 20.0
    g = normal_gravity(lat0, h0)
    x = _zeros(9)
    P = _eye9()
    work = _zeros(k.WORK_SIZE)
    dt = 0.02
    for _ in range(500):
        k.corrected_predict(x, P, 1.0, 0.0, -g, 0.0, 0.0, 0.0, dt, 0.0, lat0, lon0, h0, 0.0, 0.0, work)
    check_close("v_N", x[3], 10.0, 1e-3)
    check_close("n", x[0], 50.0, 1e-3)
    check("e small", abs(x[1]) < 0.05, "%r" % x[1])


# ---------------------------------------------------------------------------
# nmea (the classic NMEA 0183 example cycle)

_GGA = b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"
_RMC = b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n"


def _sentence(body):
    """``$body*HH\\r\\n`` with the XOR checksum computed here, byte by byte (NMEA 0183)."""
    x = 0
    for c in body:
        x ^= c
    return b"$" + body + b"*" + ("%02X" % x).encode() + b"\r\n"


def test_nmea_checksum_of_classic_sentence():
    check("local XOR", _sentence(_GGA[1:-5]) == _GGA)
    check("GGA *47", nmea.checksum("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,") == 0x47)
    check("RMC *6A", nmea.checksum(b"GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W") == 0x6A)


def test_nmea_decode_classic_cycle():
    fixes, stats = nmea.decode_bytes(_RMC + _GGA + _sentence(b"GPGGA,123520,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"))
    check("one complete fix at least", len(fixes) >= 1, "%d" % len(fixes))
    f = fixes[0]
    check_close("lat", f.lat_deg, 48.0 + 7.038 / 60.0, 1e-15)
    check_close("lon", f.lon_deg, 11.0 + 31.0 / 60.0, 1e-15)
    check_close("alt msl", f.alt_msl_m, 545.4, 1e-15)
    check_close("alt hae", f.alt_hae_m, 545.4 + 46.9, 1e-14)
    check_close("speed", f.speed_mps, knots_to_mps(22.4), 1e-15)
    check_close("speed m/s", f.speed_mps, 22.4 * 1852.0 / 3600.0, 1e-14)
    check_close("v_N", f.vel_north_mps, f.speed_mps * math.cos(deg_to_rad(84.4)), 1e-12)
    check("date", tuple(f.date_ymd) == (1994, 3, 23), "%r" % (f.date_ymd,))
    check_close("tod", f.tod_s, 12 * 3600 + 35 * 60 + 19.0, 1e-15)
    # 1994-03-23: 24 years of 365 days + 6 leap days (1972 ... 1992) + 81 days into 1994
    check_close("t_s", f.t_s, (24 * 365 + 6 + 31 + 28 + 22) * 86400.0 + 45319.0, 1e-15)
    check("quality", f.fix_quality == 1 and f.num_sats == 8)
    check("no rejects", stats.total_rejected() == 0, "%r" % (stats.rejected,))


def test_nmea_rejects_bad_checksum_and_resynchronises():
    bad = _GGA.replace(b"*47", b"*48")
    fixes, stats = nmea.decode_bytes(b"junk text\r\n" + bad + _RMC + _GGA)
    check("bad checksum counted", stats.rejected.get("bad_checksum", 0) == 1, "%r" % (stats.rejected,))
    check("still decodes the good cycle", len(fixes) >= 1 and approx(fixes[0].lat_deg, 48.0 + 7.038 / 60.0))
