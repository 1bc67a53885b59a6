"""core/ins15_filter.py: the odometer's history (odometer_history_push, odometer_history_speed) on an
analytic drive.

References: a closed-form drive (a speed with a jerk, ``v = 10 + 1.5 t - 0.4 t^2`` m/s, along a heading that
turns at 0.3 rad/s, level), its forward speed at the asked time; the interpolation's bound over one
spacing (``spacing^2 / 8`` times the velocity's second derivative); a velocity correction injected after
the stored times, whose forward component at the asked time's heading (``cos``, ``sin`` of it) is what the
prediction must gain.
"""

import math

import numpy as np
import pytest

from hybridnav.core import ins15 as k
from hybridnav.core import ins15_filter as f
from hybridnav.core.rotation import quat_from_euler

SPACING_S = 0.1
RATE_HZ = 100.0
N = k.N_STATE_BASE
C_VB = np.eye(3).ravel()
YAW_RATE_RADPS = 0.3


def _speed(t_s):
    return 10.0 + 1.5 * t_s - 0.4 * t_s * t_s


def _state_at(nom, fs, t_s):
    yaw = YAW_RATE_RADPS * t_s
    fs[f.FS_T] = t_s
    nom[k.NOM_VEL:k.NOM_VEL + 3] = (_speed(t_s) * math.cos(yaw), _speed(t_s) * math.sin(yaw), 0.0)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(0.0, 0.0, yaw)


def _drive(t_end_s):
    """The buffers after ``t_end_s`` of the drive at 100 Hz, the history pushed every step (as the propagation
    does)."""
    fcfg = np.zeros(f.FC_SIZE)
    fcfg[f.FC_ODOMETER_HISTORY_S] = SPACING_S
    fs = np.zeros(f.FS_SIZE)
    fs[f.FS_HEADING] = 1.0
    nom = np.zeros(k.NOM_SIZE)
    k.set_layout(nom, False, False)
    f.odometer_history_clear(fs)
    for i in range(int(round(t_end_s * RATE_HZ)) + 1):
        _state_at(nom, fs, i / RATE_HZ)
        f.odometer_history_push(fcfg, fs, nom)
    return fcfg, fs, nom


def test_the_history_gives_the_forward_speed_of_an_earlier_time_within_the_interpolation_bound():
    fcfg, fs, nom = _drive(8.0)
    # 81 entries pushed: the ring holds the newest 64, one every 0.1 s
    assert fs[f.FS_ODO_N] == f.ODO_MAX
    # |d^2 v_n / dt^2| <= |v''| + 2 |v'| w + |v| w^2 over the drive: the linear interpolation's bound
    bound = SPACING_S ** 2 / 8.0 * (0.8 + 2.0 * 5.0 * YAW_RATE_RADPS + 12.0 * YAW_RATE_RADPS ** 2)
    for delay_s in (0.03, 0.1, 0.55, 2.0, 4.37, (f.ODO_MAX - 2) * SPACING_S):
        got = f.odometer_history_speed(fs, nom, N, C_VB, 8.0 - delay_s)
        assert got == pytest.approx(_speed(8.0 - delay_s), abs=bound), delay_s
    # an odometer row of today's time is today's speed; beyond the oldest entry there is none
    assert f.odometer_history_speed(fs, nom, N, C_VB, 8.0) == pytest.approx(_speed(8.0), abs=1e-12)
    assert math.isnan(f.odometer_history_speed(fs, nom, N, C_VB, 8.0 - f.ODO_MAX * SPACING_S))


def test_corrections_applied_after_a_stored_time_reach_its_speed_along_that_times_heading():
    fcfg, fs, nom = _drive(5.0)
    P = np.eye(N).ravel() * 0.01
    phi = np.eye(N).ravel()
    hist = tuple(np.zeros(1) for _ in range(6))
    before = {d: f.odometer_history_speed(fs, nom, N, C_VB, 5.0 - d) for d in (0.5, 2.0, 3.3)}
    dv = (0.3, -0.2, 0.1)
    f.reset_block(fcfg, fs, nom, P, N, phi, np.zeros(N), k.VEL, *dv, 1e-4, 1e-4, 1e-4, hist)
    assert nom[k.NOM_VEL + 1] == pytest.approx(_speed(5.0) * math.sin(1.5) - 0.2, abs=1e-12)
    for d, v0 in before.items():
        yaw = YAW_RATE_RADPS * (5.0 - d)
        got = f.odometer_history_speed(fs, nom, N, C_VB, 5.0 - d)
        # the forward axis then, level: (cos yaw, sin yaw, 0)
        assert got - v0 == pytest.approx(dv[0] * math.cos(yaw) + dv[1] * math.sin(yaw), abs=1e-9), d
    # without the history (FC_ODOMETER_HISTORY_S 0) nothing is stored or summed
    fcfg[f.FC_ODOMETER_HISTORY_S] = 0.0
    fs_before = fs.copy()
    f.reset_block(fcfg, fs, nom, P, N, phi, np.zeros(N), k.VEL, *dv, 1e-4, 1e-4, 1e-4, hist)
    _state_at(nom, fs, 5.5)
    f.odometer_history_push(fcfg, fs, nom)
    assert np.array_equal(np.delete(fs, f.FS_T), np.delete(fs_before, f.FS_T))


def test_the_heading_starts_the_history_again():
    fcfg, fs, nom = _drive(3.0)
    P = np.eye(N).ravel() * 0.01
    f.set_heading(fcfg, fs, nom, P, N, np.eye(N).ravel(), 0.4, 0.01, tuple(np.zeros(1) for _ in range(6)))
    assert fs[f.FS_ODO_N] == 0.0 and not fs[f.FS_ODO_DV:f.FS_ODO_DV + 3].any()
    assert math.isnan(f.odometer_history_speed(fs, nom, N, C_VB, 2.9))
