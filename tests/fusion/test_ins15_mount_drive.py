"""fusion/ins.py and the scenario keys: the mount misalignment states on a simulated drive with a known mount error.

The IMU is bolted into the simulated car turned by a constant, known rotation from the vehicle's
axes, ``R = exp([mu_true x])`` with ``mu_true = (0, 1.5 deg, -2 deg)`` (pitch about the vehicle's y
axis, yaw about its z axis), while the filter is told the IMU is aligned (``C_vb = I``): the IMU
measures the simulator's exact truth turned into its axes (``R^T omega``, ``R^T f``), biased and
noisy, and the NHC holds exactly in the vehicle's axes.  The references are the truth itself: the
estimated angles against ``mu_true`` with the filter's own sigma, and the position error at the
end of a GNSS outage bridged by the NHC, against the same filter without the states.  The
off-switch: without the keys the filter is the 15-state one; with the states and nothing that
measures them (NHC off) the INS part is the 15-state filter's bit for bit.
"""

import math

import numpy as np
import pydantic
import pytest
from scipy.spatial.transform import Rotation

from hybridnav.core import ins15 as k
from hybridnav.core.constants import deg_to_rad, rad_to_deg
from hybridnav.core.rotation import dcm_from_euler, quat_from_dcm
from hybridnav.fusion.ins import filter_settings, n_state
from hybridnav.fusion.measurements import NonHolonomic
from hybridnav.scenario import Ins15Settings, ins15_config
from hybridnav.sim.trajectory import build_trajectory

from sim_drive_helpers import (RATE_HZ, START, WAIT_S, gnss_update, imu_sample, make_filter, noisy_imu,
                               start_at_rest)

SPEED_MPS = 12.0
SEGMENTS = [{"kind": "wait", "duration_s": WAIT_S}, {"kind": "accelerate", "speed_mps": SPEED_MPS, "accel_mps2": 1.0}]
for _i in range(4):
    SEGMENTS += [{"kind": "straight", "duration_s": 15.0},
                 {"kind": "turn", "angle_deg": 60.0 * (1 if _i % 2 else -1), "radius_m": 80.0},
                 {"kind": "climb", "height_m": 4.0 * (1 if _i % 2 else -1), "length_m": 150.0}]
SEGMENTS += [{"kind": "straight", "duration_s": 60.0}]
TRAJ = build_trajectory(START, SEGMENTS, rate_hz=RATE_HZ)
OUTAGE = (TRAJ.t_s[-1] - 60.0, TRAJ.t_s[-1] - 5.0)
MOUNT_TRUE_DEG = (1.5, -2.0)  # pitch, yaw of the IMU in the vehicle, beyond the given (aligned) mount
PRIOR_DEG = 3.0
SIG_POS = 0.5
SIG_VEL = 0.05
NHC_SIGMA_MPS = 0.05


class Drive:
    """The body turned by the constant ``R`` from the route's (vehicle's) frame: ``C_nb' = C_nb R``."""

    def __init__(self, seed, mount_deg=MOUNT_TRUE_DEG):
        rng = np.random.default_rng(seed)
        n = len(TRAJ.t_s)
        r = Rotation.from_rotvec([0.0, deg_to_rad(mount_deg[0]), deg_to_rad(mount_deg[1])]).as_matrix()
        self.q_true = np.zeros((n, 4))
        for i in range(n):
            c_nb = np.array(dcm_from_euler(TRAJ.roll_rad[i], TRAJ.pitch_rad[i], TRAJ.yaw_rad[i])).reshape(3, 3) @ r
            self.q_true[i] = quat_from_dcm(tuple(c_nb.ravel()))
        omega = TRAJ.omega_ib_b @ r  # rows R^T omega
        f_b = TRAJ.f_b @ r
        self.gyro, self.acc = noisy_imu(rng, omega, f_b)


def _sample(d, s):
    return imu_sample(TRAJ.t_s[s], d.gyro[s], d.acc[s])


def drive(f, d, nhc=True):
    """Static alignment, the heading from the route's course (wrong by the mount's yaw: what a filter
    told the IMU is aligned does), GNSS position and velocity at 1 Hz outside the outage, the NHC at
    10 Hz while moving; returns the horizontal error at the outage's end and the mount estimate at
    its start."""
    rng = np.random.default_rng(99)
    start_at_rest(f, d.gyro, d.acc, 3.0)
    err_end, mount_at_outage, err = None, None, []
    for i in range(1, len(TRAJ.t_s)):
        assert f.predict(_sample(d, i))
        if i % 10:
            continue
        t = TRAJ.t_s[i]
        out = OUTAGE[0] <= t < OUTAGE[1]
        if out and mount_at_outage is None:
            mount_at_outage = f.mount_misalignment()
        if nhc and TRAJ.speed_mps[i] > 1.0:
            f.update(NonHolonomic(sigma_mps=NHC_SIGMA_MPS))
        if i % 100 == 0 and not out and t > WAIT_S * 0.8:
            gnss_update(f, rng, TRAJ, i, SIG_POS, SIG_VEL)
        e = f.error_vs_truth(TRAJ.lat_rad[i], TRAJ.lon_rad[i], TRAJ.alt_hae_m[i], TRAJ.vel_n[i], d.q_true[i])
        err.append(e)
        if out:
            err_end = math.hypot(e[0], e[1])
    return err_end, mount_at_outage, np.array(err)


def test_the_states_learn_a_known_mount_error_and_bridge_an_outage_better():
    """Over three seeds: the estimate at the outage's start within 3 sigma of the truth, its sigma well
    below the prior; the horizontal error at the end of the 55 s outage smaller than without them."""
    ends = {"with": [], "without": []}
    for seed in (1, 2, 3):
        d = Drive(seed)
        on = make_filter(mount_misalignment_sigma_deg=[PRIOR_DEG, PRIOR_DEG], nhc_sigma_mps=NHC_SIGMA_MPS)
        assert on.n == 17
        end_on, mount, _err = drive(on, d)
        for axis, truth in zip(("pitch", "yaw"), MOUNT_TRUE_DEG):
            est, sig = mount[axis + "_deg"], mount[axis + "_sigma_deg"]
            assert abs(est - truth) < 3.0 * sig, (seed, axis, mount)
            assert sig < 0.1 * PRIOR_DEG, (seed, axis, mount)
        end_off, none, _err = drive(make_filter(nhc_sigma_mps=NHC_SIGMA_MPS), d)
        assert none is None
        ends["with"].append(end_on)
        ends["without"].append(end_off)
    # the NHC of the wrong mount pushes the filter by v * 2 deg = 0.4 m/s sideways (measured: 34, 196 and 43 m
    # without the states; 15.0, 3.3 and 2.4 m with them, where the same drives without a mount error end
    # 17.1, 1.7 and 0.2 m off without the states: seed 1 is a poor one whatever the mount)
    for with_m, without_m in zip(ends["with"], ends["without"]):
        assert with_m < 0.5 * without_m, ends


def test_the_rts_smoother_runs_over_the_mount_states():
    d = Drive(4)
    f = make_filter(mount_misalignment_sigma_deg=[PRIOR_DEG, PRIOR_DEG], nhc_sigma_mps=NHC_SIGMA_MPS,
                    nhc_correlation_s=[2.0, 6.0], nhc_gm_sigma_mps=[0.02, 0.02], smooth=True)
    assert f.n == 19
    drive(f, d)
    out = f.smooth()
    assert out["smoothed_dx"].shape[1] == 19
    t = out["t_s"]
    nom = f.history.arrays["nom"][:len(t) * k.NOM_SIZE].reshape(len(t), k.NOM_SIZE).copy()
    for r, dx in zip(nom, out["smoothed_dx"]):
        k.inject_error(r, dx, f.n)
    # the smoothed mount (a constant) is the same from the first moving minute on, and the truth's within
    # 3 of the final forward sigmas
    moving = t > WAIT_S + 30.0
    smoothed_deg = rad_to_deg(nom[moving, k.NOM_MOUNT:k.NOM_MOUNT + 2])
    assert np.ptp(smoothed_deg, axis=0).max() < 0.1
    final = f.mount_misalignment()
    for i, axis in enumerate(("pitch", "yaw")):
        assert abs(smoothed_deg[:, i].mean() - MOUNT_TRUE_DEG[i]) < 3.0 * final[axis + "_sigma_deg"], final


def test_off_by_default_and_bit_identical_when_nothing_measures_the_states():
    d = Drive(6)
    off = make_filter()
    assert off.n == 15 and not off.prm[k.PRM_MOUNT_SIGMA0:k.PRM_SIZE].any() and off.mount_misalignment() is None
    _end, _m, e_off = drive(off, d, nhc=False)
    on = make_filter(mount_misalignment_sigma_deg=[1.0, 2.0], mount_misalignment_rw_degprth=0.1)
    assert on.n == 17 and k.mount_offset(on.n, k.layout_blocks(on.nom)) == 15
    _end, m_on, e_on = drive(on, d, nhc=False)
    assert np.array_equal(e_on, e_off)
    assert np.array_equal(on.nom[:k.NOM_MOUNT], off.nom[:k.NOM_MOUNT])
    assert np.array_equal(on.covariance()[:15, :15], off.covariance())
    # unobserved: the prior and its random walk (0.1 deg/sqrt(h) over the run), the given mount
    t_h = on.t_s / 3600.0
    assert on.mount_misalignment() == pytest.approx(
        {"pitch_deg": 0.0, "yaw_deg": 0.0, "pitch_sigma_deg": math.sqrt(1.0 + 0.01 * t_h),
         "yaw_sigma_deg": math.sqrt(4.0 + 0.01 * t_h)}, rel=1e-9)


def test_the_keys_are_validated_naming_the_field():
    cfg = ins15_config(Ins15Settings(mount_misalignment_sigma_deg=[1.0, 0.5], mount_misalignment_rw_degprth=0.6))
    assert n_state(cfg) == 17
    _fcfg, prm, _gate = filter_settings(cfg)
    assert prm[k.PRM_MOUNT_SIGMA0:k.PRM_MOUNT_SIGMA0 + 2] == pytest.approx([deg_to_rad(1.0), deg_to_rad(0.5)])
    assert prm[k.PRM_MOUNT_RW:k.PRM_MOUNT_RW + 2] == pytest.approx([deg_to_rad(0.6) / 60.0] * 2)
    assert n_state(ins15_config(Ins15Settings(mount_misalignment_sigma_deg=[1.0, 0.5], scale_factors=True,
                                              nhc_correlation_s=[2.0, 6.0], nhc_gm_sigma_mps=[0.1, 0.1]))) == 25
    with pytest.raises(pydantic.ValidationError, match="mount_misalignment_sigma_deg"):
        Ins15Settings(mount_misalignment_sigma_deg=[1.0, 0.0])
    with pytest.raises(pydantic.ValidationError, match="mount_misalignment_sigma_deg"):
        Ins15Settings(mount_misalignment_sigma_deg=[1.0])
    with pytest.raises(pydantic.ValidationError, match="mount_misalignment_sigma_deg"):
        Ins15Settings(mount_misalignment_rw_degprth=0.5)
    with pytest.raises(pydantic.ValidationError, match="mount_misalignment_rw_degprth"):
        Ins15Settings(mount_misalignment_sigma_deg=[1.0, 1.0], mount_misalignment_rw_degprth=-1.0)
    with pytest.raises(pydantic.ValidationError, match="nhc = true or odometer = true"):
        Ins15Settings(mount_misalignment_sigma_deg=[1.0, 1.0], nhc=False)
