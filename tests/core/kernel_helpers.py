"""Shared pieces of the ins15 kernel tests: a trajectory's rates through the batch propagation."""

import numpy as np

from hybridnav.core import ins15 as k


def propagate_run(n, p0, nom0, interval_s, tr, prm):
    """``(nom, P, phi)`` after the truth's rates and specific force of ``tr`` through
    :func:`hybridnav.core.ins15.propagate_rates_batch` from ``nom0``, ``p0`` (``n`` states), the
    covariance gathered over ``interval_s`` and flushed at the end; ``phi`` the transition over the run."""
    nom = nom0.copy()
    P = p0.ravel().copy()
    prm = prm.copy()
    prm[k.PRM_COV_INTERVAL] = interval_s
    work = np.zeros(k.work_size(n))
    phi = np.eye(n).ravel()
    dt = np.concatenate([[0.0], np.diff(tr.t_s)])
    st, kk = k.propagate_rates_batch(nom, P, n, tr.omega_ib_b, tr.f_b, dt, 1, len(tr.t_s), prm, phi, 1, work)
    assert st == k.STATUS_OK and kk == len(tr.t_s)
    assert k.flush_covariance(nom, P, n, prm, phi, 1, work) == k.STATUS_OK
    return nom, P.reshape(n, n), phi.reshape(n, n)


def noise_prm():
    """A parameter buffer with the INS's own noise (rates, specific force, biases as Gauss-Markov over 300 s);
    every optional block's slots 0."""
    prm = np.zeros(k.PRM_SIZE)
    prm[k.PRM_GYRO_ARW] = 1e-4
    prm[k.PRM_ACC_VRW] = 1e-3
    prm[k.PRM_BG_SIGMA] = 1e-5
    prm[k.PRM_BG_TAU] = 300.0
    prm[k.PRM_BA_SIGMA] = 1e-3
    prm[k.PRM_BA_TAU] = 300.0
    return prm


def start_nominal(tr):
    """A nominal state at the start of trajectory ``tr`` (position, velocity, attitude; layout word 0)."""
    from hybridnav.core.rotation import quat_from_euler

    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (tr.lat_rad[0], tr.lon_rad[0], tr.alt_hae_m[0])
    nom[k.NOM_VEL:k.NOM_VEL + 3] = tr.vel_n[0]
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(tr.roll_rad[0], tr.pitch_rad[0], tr.yaw_rad[0])
    return nom


def random_covariance(n, rng):
    """A random symmetric positive-definite ``n`` x ``n`` covariance (entries of order 1e-4)."""
    a = rng.normal(0.0, 1e-2, (n, n))
    return a @ a.T + np.eye(n) * 1e-4


def assert_last_state_is_an_uncoupled_walk(run, run_without, nom_slot, value, var0, q_per_s, t_end_s):
    """The last error state of ``run`` (``(nom, P, phi)`` of :func:`propagate_run`) is a random walk from
    ``var0`` by ``q_per_s`` over ``t_end_s``, its nominal ``nom[nom_slot]`` held at ``value``, coupled to no
    other state; the other blocks are ``run_without``'s (the filter without the state) bit for bit."""
    import pytest

    nom_t, P, phi = run
    nom_b, P_b, phi_b = run_without
    n = P.shape[0]
    m = P_b.shape[0]
    assert P[n - 1, n - 1] == pytest.approx(var0 + q_per_s * t_end_s, rel=1e-9)
    assert nom_t[nom_slot] == value and phi[n - 1, n - 1] == 1.0
    assert np.all(phi[n - 1, :n - 1] == 0.0) and np.all(phi[:n - 1, n - 1] == 0.0)
    assert np.all(P[n - 1, :n - 1] == 0.0)
    assert np.array_equal(P[:m, :m], P_b) and np.array_equal(phi[:m, :m], phi_b)
    assert np.array_equal(np.delete(nom_t[:nom_slot], k.NOM_LAYOUT), np.delete(nom_b[:nom_slot], k.NOM_LAYOUT))
