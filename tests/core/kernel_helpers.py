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
