"""Shared pieces of the simulated-drive tests of the ins15 options (the NHC Gauss-Markov, mount and
time-offset states): one IMU grade and the filter's noise for it, the biased and noisy IMU of a
simulated truth, its samples, the static start and the GNSS updates of the truth."""

import dataclasses
import math

from hybridnav.core.constants import STANDARD_GRAVITY_MPS2, deg_to_rad, rad_to_deg
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.fusion.ins import ImuNoise, Ins15Filter
from hybridnav.fusion.measurements import GnssPosition, GnssVelocity
from hybridnav.scenario import Ins15Settings, ins15_config
from hybridnav.sensors.records import ImuSample

RATE_HZ = 100.0
START = {"lat_deg": 45.2, "lon_deg": 7.6, "alt_hae_m": 250.0, "heading_deg": 30.0}
WAIT_S = 20.0  # at rest first: the static alignment takes its first 80 %
GYRO_ARW = deg_to_rad(0.01)  # [rad/s/rtHz]
ACC_VRW = 2e-4 * STANDARD_GRAVITY_MPS2  # [m/s^2/rtHz]
GYRO_BIAS_RADPS = deg_to_rad(0.05)  # the turn-on biases the IMU is drawn with (1 sigma)
ACC_BIAS_MPS2 = 0.01


def filter_noise():
    """The filter's noise for that IMU (the turn-on sigmas above its biases)."""
    return ImuNoise(gyro_arw_radps_rthz=GYRO_ARW, accel_vrw_mps2_rthz=ACC_VRW,
                    gyro_bias_instability_radps=deg_to_rad(5.0) / 3600.0, gyro_bias_tau_s=1000.0,
                    accel_bias_instability_mps2=2e-4, accel_bias_tau_s=1000.0,
                    gyro_bias_sigma0_radps=deg_to_rad(0.1), accel_bias_sigma0_mps2=0.02,
                    gyro_scale_sigma0=0.01, accel_scale_sigma0=0.01, gyro_scale_rw_rths=0.0, accel_scale_rw_rths=0.0)


def make_filter(config=None, **keys):
    """An ins15 filter of the scenario keys ``keys`` (or of ``config``) with :func:`filter_noise`."""
    cfg = ins15_config(Ins15Settings(**keys)) if config is None else config
    return Ins15Filter(dataclasses.replace(cfg, noise=filter_noise()), "ins15", smoother_capacity=4096)


def noisy_imu(rng, omega_b_radps, f_b_mps2):
    """``(gyro, acc)``: the true rates and specific force (n x 3) plus a turn-on bias and white noise
    at ``RATE_HZ``, drawn from ``rng`` in that order (gyro bias, gyro noise, accelerometer bias, noise)."""
    n = len(omega_b_radps)
    gyro = omega_b_radps + rng.normal(0.0, GYRO_BIAS_RADPS, 3) + rng.normal(0.0, GYRO_ARW * math.sqrt(RATE_HZ), (n, 3))
    acc = f_b_mps2 + rng.normal(0.0, ACC_BIAS_MPS2, 3) + rng.normal(0.0, ACC_VRW * math.sqrt(RATE_HZ), (n, 3))
    return gyro, acc


def imu_sample(t_s, gyro, acc):
    return ImuSample(t_s=float(t_s), gyro_x_radps=float(gyro[0]), gyro_y_radps=float(gyro[1]),
                     gyro_z_radps=float(gyro[2]), acc_x_mps2=float(acc[0]), acc_y_mps2=float(acc[1]),
                     acc_z_mps2=float(acc[2]))


def start_at_rest(f, gyro, acc, heading_sigma_deg, t0_s=0.0):
    """Initialise at ``START``, align on the first 80 % of the wait, give the route's heading."""
    f.initialise(t0_s, START["lat_deg"], START["lon_deg"], START["alt_hae_m"], sigma_pos_m=1.0, sigma_vel_mps=0.1)
    ns = int(WAIT_S * RATE_HZ * 0.8)
    f.align_static(acc[1:ns].mean(axis=0), gyro[1:ns].mean(axis=0), n_samples=ns, rate_hz=RATE_HZ)
    f.set_heading(deg_to_rad(START["heading_deg"]), deg_to_rad(heading_sigma_deg))


def gnss_update(f, rng, traj, i, sigma_pos_m, sigma_vel_mps):
    """A GNSS position and velocity of the truth at sample ``i`` of ``traj``, with white noise from ``rng``."""
    dn, de, dd = rng.normal(0.0, sigma_pos_m, 3)
    lat, lon, h = geodetic_from_curvilinear_offset(dn, de, dd, traj.lat_rad[i], traj.lon_rad[i], traj.alt_hae_m[i])
    f.update(GnssPosition(rad_to_deg(lat), rad_to_deg(lon), h, (sigma_pos_m,) * 3))
    f.update(GnssVelocity(traj.vel_n[i] + rng.normal(0.0, sigma_vel_mps, 3), (sigma_vel_mps,) * 3))


def smoothed_errors_after(out, traj, t_from_s):
    """The RTS smoother's output ``out`` (:meth:`Ins15Filter.smooth`) against trajectory ``traj`` at its epochs
    after ``t_from_s``: ``(err, sigma)``, each ``(N, 2)``: north/east error [m] and the smoother's sigmas."""
    import numpy as np

    from hybridnav.core.frames import curvilinear_offset_from_geodetic

    t = out["t_s"]
    after = t > t_from_s
    j = np.searchsorted(traj.t_s, t[after] - 1e-9)
    s = out["smoothed"]
    err = np.array([curvilinear_offset_from_geodetic(deg_to_rad(la), deg_to_rad(lo), h, traj.lat_rad[i],
                                                     traj.lon_rad[i], traj.alt_hae_m[i])[:2]
                    for la, lo, h, i in zip(s["lat_deg"][after], s["lon_deg"][after], s["alt_hae_m"][after], j)])
    return err, s["sigma_pos_ned_m"][after][:, :2]
