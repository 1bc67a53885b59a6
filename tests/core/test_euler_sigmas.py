"""The roll, pitch and yaw sigmas of the strapdown filter's rows (``ins15_filter.euler_variances``)
against a finite-difference Jacobian of the Euler angles of the perturbed attitude
``C_true = (I - [psi x]) C_est`` (the error convention of :mod:`hybridnav.core.ins15`), on hard
attitudes: level at north, rolled and pitched, pitched near 80 deg, yaw across the +-180 deg seam."""

import math

import numpy as np
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core.ins15_filter import euler_variances
from hybridnav.core.rotation import dcm_from_euler, euler_from_dcm


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _euler_jacobian_fd(c_nb, h=1e-7):
    """d(roll, pitch, yaw) / d(psi_n), central differences (angle differences wrapped)."""
    jac = np.zeros((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        plus = np.array(euler_from_dcm(tuple(((np.eye(3) - _skew(e)) @ c_nb).ravel())))
        minus = np.array(euler_from_dcm(tuple(((np.eye(3) + _skew(e)) @ c_nb).ravel())))
        jac[:, j] = (np.angle(np.exp(1j * (plus - minus)))) / (2 * h)
    return jac


@pytest.mark.parametrize("roll_deg, pitch_deg, yaw_deg", [
    (0.0, 0.0, 0.0), (0.0, 0.0, 90.0), (25.0, -15.0, 130.0), (-40.0, 80.0, -60.0), (5.0, 3.0, 179.9)])
def test_euler_sigmas_match_a_finite_difference_jacobian(roll_deg, pitch_deg, yaw_deg):
    rng = np.random.default_rng(7)
    n = k.N_STATE_BASE
    a = rng.normal(size=(n, n))
    P = a @ a.T * 1e-4  # a full covariance: correlated tilt and heading errors
    roll, pitch, yaw = (math.radians(x) for x in (roll_deg, pitch_deg, yaw_deg))
    c_nb = np.array(dcm_from_euler(roll, pitch, yaw)).reshape(3, 3)
    got = euler_variances(P.ravel(), n, roll, pitch, tuple(c_nb.ravel()))
    jac = _euler_jacobian_fd(c_nb)
    block = P[k.ATT:k.ATT + 3, k.ATT:k.ATT + 3]
    want = np.diag(jac @ block @ jac.T)
    np.testing.assert_allclose(got, want, rtol=1e-5)


def test_level_vehicle_heading_north_reads_the_tilts_and_psi_down():
    n = k.N_STATE_BASE
    P = np.zeros((n, n))
    P[k.ATT, k.ATT], P[k.ATT + 1, k.ATT + 1], P[k.ATT + 2, k.ATT + 2] = 1e-6, 4e-6, 9e-6
    got = euler_variances(P.ravel(), n, 0.0, 0.0, tuple(np.eye(3).ravel()))
    np.testing.assert_allclose(got, (1e-6, 4e-6, 9e-6), rtol=1e-12)
