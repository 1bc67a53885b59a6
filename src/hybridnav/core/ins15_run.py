"""Batch driver of the error-state INS: the per-sample loop of :mod:`hybridnav.core.ins15` in compiled code.

One jitted loop over flat IMU arrays calls the existing kernels: the strapdown
step :func:`hybridnav.core.ins15.propagate_rates`, the GNSS measurement models
:func:`hybridnav.core.measurements.gnss_position` / ``gnss_velocity``, the
gated Joseph update :func:`hybridnav.core.ekf.ekf_update` and the closed-loop
feedback :func:`hybridnav.core.ins15.inject_error`, in the order
:class:`hybridnav.fusion.ins.Ins15Filter` uses them (propagate with sample
``k``, then the fixes due at ``k``: position, then velocity).

Host-only steps happen between calls: the driver returns ``EVENT_REANCHOR``
right after the propagation whose offset passes ``reanchor_m`` (the wrapper's
moment), the host moves the origin (:func:`reanchor`) and calls again with
``resume_update`` 1.  A fix rejected by the chi-square gate is not applied and
is flagged in ``out_flag``; this path has no re-acquisition (the wrapper's
host-side reset after consistent rejections), nor smoother history, nor the
alignment state machine: it starts from an aligned filter.

Inputs (``N`` samples, ``F`` fixes)::

    gyro_b   (N, 3) raw gyro [rad/s];  acc_b (N, 3) raw specific force [m/s^2]
    dt_s     (N,)   step before each sample [s]
    fix_k    (F,)   int64, sorted; a fix applies after the propagation of the first sample k >= fix_k
    fix_pos  (F, 3) antenna lat_rad, lon_rad, alt_hae_m; NaN latitude: no position
    fix_pos_sig (F, 3) NED sigmas [m]
    fix_vel  (F, 3) antenna NED velocity [m/s]; NaN north: no velocity
    fix_vel_sig (F, 3) NED sigmas [m/s]

Outputs (row ``k`` after sample ``k``'s propagation and fixes; at least ``k1`` rows)::

    out_geo (N, 3) lat_rad, lon_rad, alt_hae_m of the IMU;  out_pos (N, 3) offset [m]
    out_vel (N, 3) NED [m/s];  out_att (N, 3) ZYX roll, pitch, yaw [rad]
    out_sig (N, 3) position sigmas N, E, D [m]
    out_flag (N,) int64: 0 no fix, 1 all applied, -status of the last rejected one

Aligned phase of the raw-IMU run (:func:`ins15_run_aligned`, used by
:mod:`hybridnav.fusion.ins_pipeline` once the heading is known and the smoother
is off): per sample the propagation and its output row (:func:`record_row`),
then the GNSS fixes due (lag-shifted by :func:`shift_geodetic_deg`, position
then velocity through the gate), then the constraint of the grid sample
(:func:`constraint_kind`: ZUPT + ZARU when static, else NHC), re-anchoring at
those event samples; the host gets the rare events back (a gate-rejected GNSS
fix while re-acquisition is on, a propagation failure).  The host path of
``ins_pipeline`` calls the same helpers, so both paths do the same arithmetic.

References: Groves (2013) section 14.1.1 (closed-loop error-state filter),
eqs. 14.110-14.111 (GNSS position and velocity), eq. 2.111 (the lag shift),
section 16.2.2 and 16.2.4 (ZUPT, ZARU, NHC).  Portable: ``math`` and
``hybridnav.core.*`` only; numba-compatible.
"""

import math

from hybridnav.core import ekf
from hybridnav.core import ins15 as k
from hybridnav.core import measurements as meas
from hybridnav.core._jit import jit
from hybridnav.core.batch_output import write_row
from hybridnav.core.constants import DEG_RAD, RAD_DEG
from hybridnav.core.earth import radii_of_curvature
from hybridnav.core.rotation import euler_from_quat

EVENT_DONE = 0
EVENT_REANCHOR = 1
EVENT_PROPAGATE_REJECTED = 2
EVENT_GNSS_POS_REJECTED = 3  # ins15_run_aligned: a gate-rejected position fix for the host's re-acquisition
EVENT_GNSS_VEL_REJECTED = 4  # ... and a velocity fix

# constraint_kind results
CONSTRAINT_STATIC = 1
CONSTRAINT_MOVING = 2

# ins15_run_aligned integer settings (icfg)
IC_STEP = 0  # samples between constraint updates
IC_GRID_OFF = 1  # sample e is on the constraint grid when (e + grid_off) % step == 0
IC_WINDOW = 2  # samples of the ZARU window mean
IC_USE_VEL = 3  # 1: apply GNSS velocities
IC_NHC = 4
IC_ZUPT = 5
IC_ZARU = 6
IC_REACQUIRE = 7  # 1: return gate-rejected GNSS fixes to the host
IC_SIZE = 8
# float settings (fcfg)
FC_REANCHOR_M = 0
FC_STATIC_MAX_MPS = 1
FC_NHC_LATERAL_MPS = 2
FC_NHC_VERTICAL_MPS = 3
FC_ZUPT_MPS = 4
FC_ZARU_RADPS = 5
FC_SIZE = 6
# counters (counts, int64): updates by kind, rejections, re-anchorings; failures by EKF status
CNT_POS = 0
CNT_VEL = 1
CNT_GATE = 2  # GNSS gate rejections not returned to the host
CNT_NHC = 3
CNT_ZUPT = 4
CNT_ZARU = 5
CNT_CONS_REJ = 6  # constraint gate rejections
CNT_REANCHOR = 7
CNT_LAST_EVENT = 8  # index of the last event sample (fix due or grid), -1 before any
CNT_FAIL_ALL = 10  # + EKF status: every failed update (the wrapper's ``rejected`` counts)
CNT_FAIL_GNSS = 20  # + EKF status: failed GNSS updates other than gate rejections
CNT_SIZE = 30
# last accept times (t_last, float; NaN: none) and pending re-acquisition flags (pending, int64)
TL_POS = 0
TL_VEL = 1
TL_NHC = 2
TL_ZUPT = 3
TL_ZARU = 4
TL_SIZE = 5


@jit
def record_row(nom, P, n, out, i):
    """Row ``i`` of ``out`` (12 columns): lat, lon [rad], h [m], v NED (3) [m/s], roll, pitch, yaw [rad],
    position sigmas N, E, D [m] (square roots of the covariance diagonal, 0 where not positive)."""
    lat, lon, h = k.nominal_geodetic(nom)
    out[i, 0] = lat
    out[i, 1] = lon
    out[i, 2] = h
    out[i, 3] = nom[k.NOM_VEL]
    out[i, 4] = nom[k.NOM_VEL + 1]
    out[i, 5] = nom[k.NOM_VEL + 2]
    r, p, y = euler_from_quat((nom[k.NOM_Q], nom[k.NOM_Q + 1], nom[k.NOM_Q + 2], nom[k.NOM_Q + 3]))
    out[i, 6] = r
    out[i, 7] = p
    out[i, 8] = y
    for j in range(3):
        v = P[(k.POS + j) * n + k.POS + j]
        out[i, 9 + j] = math.sqrt(v) if v > 0.0 else 0.0


@jit
def propagate_recording(nom, P, n, gyro, acc, dt, k0, k1, prm, phi, accumulate_phi, work, out):
    """:func:`hybridnav.core.ins15.propagate_rates` for samples ``k0 <= i < k1``, recording each row.

    Returns ``(status, i)``: the first failing status and sample, or ``(0, k1)``.
    """
    for i in range(k0, k1):
        st = k.propagate_rates(nom, P, n, gyro[i, 0], gyro[i, 1], gyro[i, 2], acc[i, 0], acc[i, 1], acc[i, 2],
                               dt[i], prm, phi, accumulate_phi, work)
        if st != 0:
            return st, i
        record_row(nom, P, n, out, i)
    return 0, k1


@jit
def shift_geodetic_deg(lat_deg, lon_deg, alt_hae_m, vel_north_mps, vel_east_mps, vel_down_mps, dt_s):
    """The point reached from ``(lat, lon, h)`` moving at the NED velocity for ``dt_s`` (Groves eq. 2.111, first order).

    Carries a GNSS fix from its measurement time to the IMU sample it is applied at.
    Returns ``(lat_deg, lon_deg, alt_hae_m)``.
    """
    if dt_s == 0.0:
        return lat_deg, lon_deg, alt_hae_m
    lat = lat_deg * DEG_RAD
    r_n, r_e = radii_of_curvature(lat)
    d_lat = vel_north_mps * dt_s / (r_n + alt_hae_m)
    d_lon = vel_east_mps * dt_s / ((r_e + alt_hae_m) * math.cos(lat))
    return lat_deg + d_lat * RAD_DEG, lon_deg + d_lon * RAD_DEG, alt_hae_m - vel_down_mps * dt_s


@jit
def constraint_kind(static, vel_north_mps, vel_east_mps, static_max_speed_mps):
    """The constraint of a grid sample: ``CONSTRAINT_STATIC`` (ZUPT, ZARU) when the stationary detector says
    static and the filter's own horizontal speed is below ``static_max_speed_mps``, else ``CONSTRAINT_MOVING``
    (NHC, Groves section 16.2.4): a smoothly cruising car passes the IMU-only test."""
    if static and math.sqrt(vel_north_mps * vel_north_mps + vel_east_mps * vel_east_mps) < static_max_speed_mps:
        return CONSTRAINT_STATIC
    return CONSTRAINT_MOVING


@jit
def window_mean3(x, i0, i1):
    """Mean of rows ``i0 <= i < i1`` of the (N, 3) array ``x`` (summed in order; the ZARU window mean)."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for i in range(i0, i1):
        s0 += x[i, 0]
        s1 += x[i, 1]
        s2 += x[i, 2]
    c = float(i1 - i0)
    return s0 / c, s1 / c, s2 / c


@jit
def reanchor_due(nom, reanchor_m):
    """True when the horizontal (or vertical) offset passes ``reanchor_m`` (the moment to :func:`reanchor`)."""
    pn = nom[k.NOM_POS]
    pe = nom[k.NOM_POS + 1]
    return math.sqrt(pn * pn + pe * pe) > reanchor_m or abs(nom[k.NOM_POS + 2]) > reanchor_m


@jit
def _apply(nom, P, n, dx, z, H, R, m, gate_chi2, uwork):
    """``ekf_update`` on a zero error state, then the feedback (the wrapper's ``update``)."""
    for i in range(n):
        dx[i] = 0.0
    st, nis = ekf.ekf_update(dx, P, n, z, H, R, m, gate_chi2, uwork)
    if st == ekf.STATUS_OK:
        k.inject_error(nom, dx, n)
        for i in range(n):
            dx[i] = 0.0
    return st


@jit
def ins15_run(nom, P, n, gyro_b, acc_b, dt_s, k0, k1, resume_update,
              fix_k, fix_pos, fix_pos_sig, fix_vel, fix_vel_sig, j0,
              lever_b_m, prm, gate_pos_chi2, gate_vel_chi2, reanchor_m,
              phi, work, dx, z, H, R, uwork,
              out_pos, out_geo, out_vel, out_att, out_sig, out_flag):
    """Propagate samples ``k0 <= k < k1`` and apply the GNSS fixes due.

    Parameters
    ----------
    nom : buffer (``NOM_SIZE``), P : buffer (n*n); updated in place.
    n : int, 15 or 21.
    gyro_b, acc_b, dt_s, fix_* : inputs (module docstring).
    k0, k1 : int; resume_update : int, 1 to skip the propagation of ``k0`` (done before an
        ``EVENT_REANCHOR`` return).
    j0 : int, first fix not yet applied.
    lever_b_m : buffer (3), IMU-to-antenna lever arm in body axes [m].
    prm : buffer (``PRM_SIZE``).
    gate_pos_chi2, gate_vel_chi2 : float, NIS gates (<= 0: none), as the wrapper's
        ``chi2_quantile_int(prob, 3)``.
    reanchor_m : float (<= 0: never).
    phi : buffer (n*n), unused transition accumulator (``accumulate_phi`` 0).
    work : ``work_size(n)`` floats; dx (n); z (6); H (6n); R (36);
    uwork : ``ekf.update_work_size(n, 6)`` floats.
    out_* : outputs (module docstring).

    Returns
    -------
    (event, status, k_next, j_next)
    """
    j = j0
    n_fix = fix_k.shape[0]
    for kk in range(k0, k1):
        if not (resume_update == 1 and kk == k0):
            st = k.propagate_rates(nom, P, n, gyro_b[kk, 0], gyro_b[kk, 1], gyro_b[kk, 2],
                                   acc_b[kk, 0], acc_b[kk, 1], acc_b[kk, 2], dt_s[kk], prm, phi, 0, work)
            if st != k.STATUS_OK:
                return EVENT_PROPAGATE_REJECTED, st, kk, j
            if reanchor_m > 0.0 and reanchor_due(nom, reanchor_m):
                return EVENT_REANCHOR, 0, kk, j
        flag = 0
        while j < n_fix and fix_k[j] <= kk:  # a late fix (index < k0) applies at the first sample
            if not math.isnan(fix_pos[j, 0]):
                m = meas.gnss_position(nom, n, fix_pos[j, 0], fix_pos[j, 1], fix_pos[j, 2],
                                       fix_pos_sig[j, 0], fix_pos_sig[j, 1], fix_pos_sig[j, 2],
                                       lever_b_m[0], lever_b_m[1], lever_b_m[2], z, H, R)
                st = _apply(nom, P, n, dx, z, H, R, m, gate_pos_chi2, uwork)
                if st == ekf.STATUS_OK:
                    if flag == 0:
                        flag = 1
                else:
                    flag = -st
            if not math.isnan(fix_vel[j, 0]):
                m = meas.gnss_velocity(nom, n, fix_vel[j, 0], fix_vel[j, 1], fix_vel[j, 2],
                                       fix_vel_sig[j, 0], fix_vel_sig[j, 1], fix_vel_sig[j, 2],
                                       lever_b_m[0], lever_b_m[1], lever_b_m[2],
                                       gyro_b[kk, 0], gyro_b[kk, 1], gyro_b[kk, 2], z, H, R)
                st = _apply(nom, P, n, dx, z, H, R, m, gate_vel_chi2, uwork)
                if st == ekf.STATUS_OK:
                    if flag == 0:
                        flag = 1
                else:
                    flag = -st
            j += 1
        lat, lon, h = k.nominal_geodetic(nom)
        r, p, y = euler_from_quat((nom[k.NOM_Q], nom[k.NOM_Q + 1], nom[k.NOM_Q + 2], nom[k.NOM_Q + 3]))
        write_row(kk, lat, lon, h, r, p, y, nom, k.NOM_POS, k.NOM_VEL, P, n, k.POS, flag,
                  out_pos, out_geo, out_vel, out_att, out_sig, out_flag)
    return EVENT_DONE, 0, k1, j


@jit
def reanchor(nom):
    """Move the offset origin to the current position; ``P`` is kept (the wrapper's ``_maybe_reanchor``)."""
    lat, lon, h = k.nominal_geodetic(nom)
    nom[k.NOM_ORIGIN] = lat
    nom[k.NOM_ORIGIN + 1] = lon
    nom[k.NOM_ORIGIN + 2] = h
    for i in range(3):
        nom[k.NOM_POS + i] = 0.0


@jit
def _count_update(st, ok_slot, reject_slot, counts):
    """Counters of one constraint update's status (``reject_slot`` for gate rejections)."""
    if st == ekf.STATUS_OK:
        counts[ok_slot] += 1
    else:
        counts[CNT_FAIL_ALL + st] += 1
        if st == ekf.STATUS_GATE_REJECTED:
            counts[reject_slot] += 1


@jit
def ins15_run_aligned(nom, P, n, t_s, gyro_b, acc_b, dt_s, static, k0, k1, part0, j0,
                      fix_t_s, fix_geo_deg, fix_vel, fix_sig_pos, fix_sig_vel,
                      lever_b_m, c_vb, prm, gate, icfg, fcfg,
                      phi, work, dx, z, H, R, uwork,
                      rows, update, counts, t_last, pending):
    """The aligned raw-IMU run of :func:`hybridnav.fusion.ins_pipeline.run_ins` for samples ``k0 <= e < k1``.

    Per sample ``e``: propagate (row ``e`` of ``rows``, :func:`record_row`); at an event sample
    (a fix due, ``fix_t_s[j] <= t_s[e]``, or the constraint grid, ``(e + grid_off) % step == 0``)
    re-anchor when due, then each fix due: the position carried from its measurement time to
    ``t_s[e]`` (:func:`shift_geodetic_deg` with the fix velocity, else the filter's) and updated
    through the gate ``gate[m]``, then the velocity; then on the grid the constraint
    (:func:`constraint_kind`): ZUPT and ZARU (the mean raw gyro of the last ``window`` samples,
    from row 0 on) when static, else NHC; row ``e`` again after any update.

    Parameters
    ----------
    nom, P, n : filter state (``NOM_SIZE``, n*n), updated in place.
    t_s (N,), gyro_b, acc_b (N, 3), dt_s (N,) : kept IMU samples (raw rates, vehicle axes) and steps.
    static : (N,) bool, held stationary-detector flag.
    k0, k1 : sample range.  part0 : 0 to start by propagating ``k0``; 2 or 3 to resume at ``k0``
        (already propagated) after a host event, at the velocity part of fix ``j0`` (2) or
        after it (3).
    j0 : first fix not yet applied.
    fix_t_s (F,) : measurement times (sorted); fix_geo_deg (F, 3) lat, lon [deg], h [m];
        fix_vel (F, 3) NED [m/s] (NaN: none); fix_sig_pos, fix_sig_vel (F, 3) floored sigmas.
    lever_b_m (3) : IMU -> antenna [m];  c_vb (9) : NHC mounting rotation;  prm : noise buffer.
    gate (7) : NIS threshold by measurement size ``m`` (``Ins15Filter._gate_threshold``).
    icfg (``IC_SIZE``), fcfg (``FC_SIZE``) : settings (module constants).
    phi, work, dx, z, H, R, uwork : buffers as :func:`ins15_run` (z, H, R: the wrapper's own, so
        that the host re-acquisition reads the rejected fix from them).
    rows (N, 12), update (N,) bool : outputs.
    counts (``CNT_SIZE``) int64 : counters, incremented.
    t_last (``TL_SIZE``) : last accept time per kind, written.
    pending (2) int64 : 1 while the host holds rejected position / velocity fixes; cleared at
        the next accepted fix of that kind.

    Returns
    -------
    (event, status, e, j, part) : ``EVENT_DONE`` (``e = k1``), ``EVENT_PROPAGATE_REJECTED``
        (kernel status, sample), or ``EVENT_GNSS_POS_REJECTED`` / ``EVENT_GNSS_VEL_REJECTED``
        (sample ``e``, fix ``j``, and the ``part`` to resume with).
    """
    j = j0
    nf = fix_t_s.shape[0]
    step = icfg[IC_STEP]
    grid_off = icfg[IC_GRID_OFF]
    window = icfg[IC_WINDOW]
    reanchor_m = fcfg[FC_REANCHOR_M]
    part = part0
    for e in range(k0, k1):
        te = t_s[e]
        grid = (e + grid_off) % step == 0
        changed = part != 0
        if part == 0:
            st = k.propagate_rates(nom, P, n, gyro_b[e, 0], gyro_b[e, 1], gyro_b[e, 2],
                                   acc_b[e, 0], acc_b[e, 1], acc_b[e, 2], dt_s[e], prm, phi, 0, work)
            if st != k.STATUS_OK:
                return EVENT_PROPAGATE_REJECTED, st, e, j, 0
            record_row(nom, P, n, rows, e)
            if grid or (j < nf and fix_t_s[j] <= te):
                counts[CNT_LAST_EVENT] = e
                if reanchor_due(nom, reanchor_m):
                    reanchor(nom)
                    counts[CNT_REANCHOR] += 1
            part = 1
        while j < nf and fix_t_s[j] <= te:
            vel_ok = not (math.isnan(fix_vel[j, 0]) or math.isnan(fix_vel[j, 1]) or math.isnan(fix_vel[j, 2]))
            if part == 1:
                # carried over the lag with its own velocity (or the filter's)
                if vel_ok:
                    vn = fix_vel[j, 0]
                    ve = fix_vel[j, 1]
                    vd = fix_vel[j, 2]
                else:
                    vn = nom[k.NOM_VEL]
                    ve = nom[k.NOM_VEL + 1]
                    vd = nom[k.NOM_VEL + 2]
                lat, lon, alt = shift_geodetic_deg(fix_geo_deg[j, 0], fix_geo_deg[j, 1], fix_geo_deg[j, 2],
                                                   vn, ve, vd, te - fix_t_s[j])
                m = meas.gnss_position(nom, n, lat * DEG_RAD, lon * DEG_RAD, alt,
                                       fix_sig_pos[j, 0], fix_sig_pos[j, 1], fix_sig_pos[j, 2],
                                       lever_b_m[0], lever_b_m[1], lever_b_m[2], z, H, R)
                st = _apply(nom, P, n, dx, z, H, R, m, gate[m], uwork)
                changed = True
                part = 2
                if st == ekf.STATUS_OK:
                    counts[CNT_POS] += 1
                    update[e] = True
                    t_last[TL_POS] = te
                    pending[0] = 0
                else:
                    counts[CNT_FAIL_ALL + st] += 1
                    if st == ekf.STATUS_GATE_REJECTED:
                        if icfg[IC_REACQUIRE] != 0:
                            return EVENT_GNSS_POS_REJECTED, st, e, j, 2
                        counts[CNT_GATE] += 1
                    else:
                        counts[CNT_FAIL_GNSS + st] += 1
            if part == 2:
                part = 3
                if icfg[IC_USE_VEL] != 0 and vel_ok:
                    m = meas.gnss_velocity(nom, n, fix_vel[j, 0], fix_vel[j, 1], fix_vel[j, 2],
                                           fix_sig_vel[j, 0], fix_sig_vel[j, 1], fix_sig_vel[j, 2],
                                           lever_b_m[0], lever_b_m[1], lever_b_m[2],
                                           gyro_b[e, 0], gyro_b[e, 1], gyro_b[e, 2], z, H, R)
                    st = _apply(nom, P, n, dx, z, H, R, m, gate[m], uwork)
                    if st == ekf.STATUS_OK:
                        counts[CNT_VEL] += 1
                        t_last[TL_VEL] = te
                        pending[1] = 0
                    else:
                        counts[CNT_FAIL_ALL + st] += 1
                        if st == ekf.STATUS_GATE_REJECTED:
                            if icfg[IC_REACQUIRE] != 0:
                                return EVENT_GNSS_VEL_REJECTED, st, e, j, 3
                            counts[CNT_GATE] += 1
                        else:
                            counts[CNT_FAIL_GNSS + st] += 1
            j += 1
            part = 1
        if grid:
            kind = constraint_kind(static[e], nom[k.NOM_VEL], nom[k.NOM_VEL + 1], fcfg[FC_STATIC_MAX_MPS])
            if kind == CONSTRAINT_STATIC:
                if icfg[IC_ZUPT] != 0:
                    m = meas.zero_velocity(nom, n, fcfg[FC_ZUPT_MPS], z, H, R)
                    st = _apply(nom, P, n, dx, z, H, R, m, gate[m], uwork)
                    _count_update(st, CNT_ZUPT, CNT_CONS_REJ, counts)
                    if st == ekf.STATUS_OK:
                        t_last[TL_ZUPT] = te
                    changed = True
                if icfg[IC_ZARU] != 0:
                    g0, g1, g2 = window_mean3(gyro_b, max(e + 1 - window, 0), e + 1)
                    m = meas.zero_angular_rate(nom, n, g0, g1, g2, fcfg[FC_ZARU_RADPS], z, H, R)
                    st = _apply(nom, P, n, dx, z, H, R, m, gate[m], uwork)
                    _count_update(st, CNT_ZARU, CNT_CONS_REJ, counts)
                    if st == ekf.STATUS_OK:
                        t_last[TL_ZARU] = te
                    changed = True
            elif icfg[IC_NHC] != 0:
                m = meas.non_holonomic(nom, n, c_vb, fcfg[FC_NHC_LATERAL_MPS], fcfg[FC_NHC_VERTICAL_MPS], z, H, R)
                st = _apply(nom, P, n, dx, z, H, R, m, gate[m], uwork)
                _count_update(st, CNT_NHC, CNT_CONS_REJ, counts)
                if st == ekf.STATUS_OK:
                    t_last[TL_NHC] = te
                changed = True
        if changed:
            record_row(nom, P, n, rows, e)
        part = 0
    return EVENT_DONE, 0, k1, j, 0


def ins15_run_chunks(nom, P, n, gyro_b, acc_b, dt_s, k0, k1, chunk,
                     fix_k, fix_pos, fix_pos_sig, fix_vel, fix_vel_sig, j0,
                     lever_b_m, prm, gate_pos_chi2, gate_vel_chi2, reanchor_m,
                     phi, work, dx, z, H, R, uwork,
                     out_pos, out_geo, out_vel, out_att, out_sig, out_flag):
    """Host loop: :func:`ins15_run` in calls of at most ``chunk`` samples, re-anchoring at its events.

    Returns
    -------
    (status, k_next, j_next, n_reanchors) : ``status`` 0, or the kernel status of the rejected
        propagation at ``k_next`` (the run stops there).
    """
    kk = k0
    j = j0
    resume = 0
    n_re = 0
    while kk < k1:
        kend = min(kk + chunk, k1)
        ev, st, kk, j = ins15_run(nom, P, n, gyro_b, acc_b, dt_s, kk, kend, resume,
                                  fix_k, fix_pos, fix_pos_sig, fix_vel, fix_vel_sig, j,
                                  lever_b_m, prm, gate_pos_chi2, gate_vel_chi2, reanchor_m,
                                  phi, work, dx, z, H, R, uwork,
                                  out_pos, out_geo, out_vel, out_att, out_sig, out_flag)
        resume = 0
        if ev == EVENT_REANCHOR:
            reanchor(nom)
            n_re += 1
            resume = 1
        elif ev == EVENT_PROPAGATE_REJECTED:
            return st, kk, j, n_re
    return 0, kk, j, n_re
