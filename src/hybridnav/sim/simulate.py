"""Whole scenarios: truth, IMU logs with device AHRS output, GNSS fixes and their NMEA text.

Conventions in :mod:`hybridnav`.  Everything random comes from ``seed``: the GNSS
receiver and each IMU draw from their own child streams of
``SeedSequence(seed).spawn`` (the receiver first, then the IMUs in the order
given), so the same seed gives identical output and adding an IMU does not
change the GNSS errors.
"""

import datetime
import math

import numpy as np

from hybridnav.sensors.records import ImuSample
from hybridnav.sim.ahrs import device_ahrs, magnetic_field_n_ut, mahony_ahrs, simulate_mag_b, to_device_convention
from hybridnav.sim.gnss import GnssErrorModel, nmea_text, simulate_gnss
from hybridnav.sim.imu_errors import apply_errors, get_model
from hybridnav.sim.trajectory import DEFAULT_RATE_HZ, build_trajectory, sample
from hybridnav.sim.vibration import PROFILES as VIBRATION_PROFILES, simulate_vibration

IMU_COLUMNS = (
    "t_s", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyro_x_radps", "gyro_y_radps", "gyro_z_radps",
    "mag_x_ut", "mag_y_ut", "mag_z_ut", "roll_rad", "pitch_rad", "yaw_rad", "counter", "speed_mps",
)


class SimResult:
    """Output of :func:`simulate`.

    Attributes
    ----------
    truth : Trajectory at the simulation rate.
    imu : dict name -> dict of columns (``IMU_COLUMNS``, numpy arrays; ``t_s`` POSIX,
        attitude in the device's convention, magnetic yaw) plus ``"device"`` (name),
        ``"euler_convention"`` and ``"model"`` (the ImuErrorModel used).
    gnss_fixes : list of GnssFix; nmea : their RMC+GGA text.
    mag_field_n_ut : the NED field used; seed : the seed.
    """

    def __init__(self, truth, imu, gnss_fixes, nmea, mag_field_n_ut, seed):
        self.truth = truth
        self.imu = imu
        self.gnss_fixes = gnss_fixes
        self.nmea = nmea
        self.mag_field_n_ut = mag_field_n_ut
        self.seed = seed


def simulate_imu(traj, rate_hz, model, rng, device_name, mag_field_n_ut, odometer=(0.05, 0.002), vibration=None):
    """One IMU's log at ``rate_hz`` (a divisor of the trajectory rate) as columns.

    Raw accelerometer and gyro from :func:`~hybridnav.sim.imu_errors.apply_errors`,
    magnetometer ``C_bn m_n`` plus noise, and the device's AHRS output (the preset's data-sheet
    model :func:`~hybridnav.sim.ahrs.device_ahrs`, or :func:`~hybridnav.sim.ahrs.mahony_ahrs` on the
    simulated sensors) in its Euler convention.  The raw
    triads stay in the records' forward-right-down body axes whatever the
    device's Euler convention (as the generic IMU CSV, docs/formats.md).  The vehicle's
    odometer (a wheel speed) rides with the IMU: ``speed_mps`` is the along-track speed times
    ``1 + scale_error`` plus white noise, ``odometer = (noise_mps, scale_error)`` (drawn after
    every other error, so the IMU's own errors do not depend on it).  ``vibration`` (a
    :class:`~hybridnav.sim.vibration.VibrationModel`, None: none) shakes the ideal specific force and rate
    before the errors, from a child stream of its own (no vibration: every draw as without the argument);
    the device AHRS model sees the shaken specific force.
    """
    model = get_model(model)
    sub = sample(traj, rate_hz)
    # child streams: [0] the device AHRS's errors, [1] the vibration (spawning draws nothing from rng)
    children = rng.spawn(2)
    vibration = VIBRATION_PROFILES["none"] if vibration is None else vibration
    acc_vib, gyro_vib = simulate_vibration(sub.speed_mps, vibration, children[1], rate_hz)
    f_b, omega_b = sub.f_b + acc_vib, sub.omega_ib_b + gyro_vib
    acc, gyro = apply_errors(f_b, omega_b, rate_hz, model, rng)
    mag = simulate_mag_b(sub.roll_rad, sub.pitch_rad, sub.yaw_rad, mag_field_n_ut, model.mag_noise_ut, rng)
    if model.ahrs_model == "device":
        # its own child stream: the AHRS errors change no other draw (the raw samples, the odometer)
        declination_rad = math.atan2(mag_field_n_ut[1], mag_field_n_ut[0])
        roll, pitch, yaw = device_ahrs(sub.t_s, sub.roll_rad, sub.pitch_rad, sub.yaw_rad, f_b, model,
                                       children[0], declination_rad, moving=sub.speed_mps > 0.1)
    else:
        roll, pitch, yaw = mahony_ahrs(gyro, acc, mag, rate_hz, model.ahrs_kp_radps, model.ahrs_ki_radps2)
    roll, pitch, yaw = to_device_convention(roll, pitch, yaw, model.euler_convention)
    noise_mps, scale_error = odometer
    speed = sub.speed_mps * (1.0 + scale_error) + rng.normal(0.0, noise_mps, len(sub.t_s))
    cols = {
        "t_s": traj.t0_s + sub.t_s,
        "acc_x_mps2": acc[:, 0], "acc_y_mps2": acc[:, 1], "acc_z_mps2": acc[:, 2],
        "gyro_x_radps": gyro[:, 0], "gyro_y_radps": gyro[:, 1], "gyro_z_radps": gyro[:, 2],
        "mag_x_ut": mag[:, 0], "mag_y_ut": mag[:, 1], "mag_z_ut": mag[:, 2],
        "roll_rad": np.asarray(roll), "pitch_rad": np.asarray(pitch), "yaw_rad": np.asarray(yaw),
        "counter": np.arange(len(sub.t_s)),
        "speed_mps": speed,
    }
    cols["device"] = device_name
    cols["euler_convention"] = model.euler_convention
    cols["model"] = model
    return cols


def imu_samples(cols):
    """The columns of :func:`simulate_imu` as a list of :class:`ImuSample` records."""
    names = IMU_COLUMNS
    rows = zip(*[cols[name].tolist() for name in names])
    return [ImuSample(device=cols["device"], **dict(zip(names, row))) for row in rows]


def _decimal_year(t_s):
    day = datetime.datetime.fromtimestamp(t_s, datetime.timezone.utc)
    start = datetime.datetime(day.year, 1, 1, tzinfo=datetime.timezone.utc)
    end = datetime.datetime(day.year + 1, 1, 1, tzinfo=datetime.timezone.utc)
    return day.year + (day - start).total_seconds() / (end - start).total_seconds()


def simulate(start, segments, imus, gnss_model=None, seed=0, t0_s=0.0, rate_hz=DEFAULT_RATE_HZ,
             mag_field_n_ut=None, odometers=None, vibrations=None):
    """Simulate a drive: truth, IMUs and GNSS.

    Parameters
    ----------
    start, segments : see :func:`~hybridnav.sim.trajectory.build_trajectory`.
    imus : dict name -> (preset name or ImuErrorModel, rate_hz)
    gnss_model : GnssErrorModel or None (defaults: 1 Hz, see the class)
    seed : int
    t0_s : float
        POSIX time of the start.
    rate_hz : float
        Truth rate; every IMU rate must divide it.
    mag_field_n_ut : (3,) or None
        NED field [uT]; None takes the World Magnetic Model at the start point and date.
    odometers : dict name -> (noise_mps, scale_error), optional
        Each IMU's odometer errors (:func:`simulate_imu`; default 0.05 m/s and 0.2 %).
    vibrations : dict name -> VibrationModel, optional
        Each IMU's vibration (:mod:`hybridnav.sim.vibration`; default none).

    Returns
    -------
    SimResult
    """
    traj = build_trajectory(start, segments, rate_hz=rate_hz, t0_s=t0_s)
    if mag_field_n_ut is None:
        mag_field_n_ut = magnetic_field_n_ut(float(start["lat_deg"]), float(start["lon_deg"]),
                                             float(start["alt_hae_m"]), _decimal_year(t0_s))
    mag_field_n_ut = tuple(float(x) for x in mag_field_n_ut)
    if gnss_model is None:
        gnss_model = GnssErrorModel()
    streams = np.random.SeedSequence(seed).spawn(len(imus) + 1)
    fixes = simulate_gnss(traj, gnss_model, np.random.default_rng(streams[0]))
    imu = {}
    for (name, (model, imu_rate_hz)), stream in zip(imus.items(), streams[1:]):
        odo = (odometers or {}).get(name, (0.05, 0.002))
        imu[name] = simulate_imu(traj, imu_rate_hz, model, np.random.default_rng(stream), name, mag_field_n_ut, odo,
                                 (vibrations or {}).get(name))
    return SimResult(traj, imu, fixes, nmea_text(fixes), mag_field_n_ut, seed)
