"""The simulated device AHRS: the data-sheet error model of a device's own attitude output
(:func:`device_ahrs`), or Mahony's complementary filter over raw gyro, accelerometer and
magnetometer (:func:`mahony_ahrs`); the preset's ``ahrs_model`` chooses
(:mod:`hybridnav.sim.imu_errors`).

Conventions in :mod:`hybridnav`.  The Mahony filter models what the seed's IMUs output as
Euler angles (THESIS.md sections 2 and 4): an on-board filter that trusts the
accelerometer as the gravity direction.  In a sustained turn the specific force
carries the centripetal acceleration, so the filter's vertical leans towards the
apparent vertical, by up to ``atan(v^2 / (r g))`` in roll (and ``atan(a / g)`` in
pitch when braking): the seed's turn artefact (roll/pitch peaks above 20 deg).

Filter: Mahony, Hamel and Pflimlin (2008), "Nonlinear complementary filters on
the special orthogonal group", IEEE TAC 53(5), the explicit complementary filter
(their eq. 32-33): ``omega = gyro + kp e + ki int(e)``, with the error
``e = sum_i (v_meas_i x v_est_i)`` over the up direction (from the accelerometer)
and the magnetic north direction (the measured field's horizontal part, so the
filter only aligns heading to magnetic north).  Integrated with the exact
quaternion increment of a constant rate over each step.  The frame is the
magnetic NED frame: its yaw is the magnetic yaw (true yaw = magnetic yaw +
declination, :func:`hybridnav.core.rotation.dcm_about_down`).  The filter itself
is the portable streaming kernel :mod:`hybridnav.core.mahony` (the one the
pipeline runs over raw IMUs); :func:`mahony_ahrs` runs it over a uniform log.
"""

import math

import numpy as np

from hybridnav.core.mahony import STATE_SIZE, mahony_run
from hybridnav.core.rotation import EULER_CODES, dcm_from_euler, euler_nwu_to_ned, euler_series_to_ned


class AhrsError(ValueError):
    """Bad AHRS input."""


def magnetic_field_n_ut(lat_deg, lon_deg, alt_hae_m, decimal_year):
    """Earth's main field in NED [uT] from the World Magnetic Model (pygeomag).

    Uses the WMM epoch covering ``decimal_year`` (WMM2010 for the seed's 2012
    drive: 2.6 deg east at Catania, the seed hard-codes 2.7 deg); outside every
    bundled epoch, the nearest model extrapolated by its secular variation.
    Returns ``(north, east, down)``; the declination is ``atan2(east, north)``.
    """
    from pygeomag import GeoMag

    kwargs = {"glat": lat_deg, "glon": lon_deg, "alt": alt_hae_m / 1000.0, "time": decimal_year,
              "allow_date_outside_lifespan": True}
    try:
        result = GeoMag(base_year=int(decimal_year)).calculate(**kwargs)
    except ValueError:  # no coefficients for that epoch: the latest model, extrapolated
        result = GeoMag().calculate(**kwargs)
    return result.x / 1000.0, result.y / 1000.0, result.z / 1000.0  # nT -> uT


def field_from_angles_ut(declination_rad, inclination_rad, total_ut):
    """NED field [uT] from declination (east positive), inclination (down positive), intensity."""
    horizontal = total_ut * math.cos(inclination_rad)
    return (horizontal * math.cos(declination_rad), horizontal * math.sin(declination_rad),
            total_ut * math.sin(inclination_rad))


def simulate_mag_b(roll_rad, pitch_rad, yaw_rad, field_n_ut, noise_ut, rng):
    """Body-frame magnetometer samples [uT]: ``C_bn m_n`` plus white noise."""
    m_n = np.asarray(field_n_ut, dtype=float)
    out = np.array([np.array(dcm_from_euler(r, p, y)).reshape(3, 3).T @ m_n
                    for r, p, y in zip(roll_rad.tolist(), pitch_rad.tolist(), yaw_rad.tolist())])
    return out + rng.normal(0.0, noise_ut, out.shape)


def mahony_ahrs(gyro_b, acc_b, mag_b, rate_hz, kp_radps, ki_radps2=0.0):
    """Run the filter over uniformly spaced samples; returns ZYX (roll, pitch, magnetic yaw) [rad] in NED.

    The filter is :func:`hybridnav.core.mahony.mahony_run` (one implementation, compiled)
    over sample numbers with ``tick_s = 1 / rate_hz``, so every step is exactly ``1 / rate_hz``.

    Parameters
    ----------
    gyro_b, acc_b, mag_b : (N, 3) arrays
        Raw angular rate [rad/s], specific force [m/s^2], magnetic field (any unit; zero or
        NaN rows: no magnetometer, the heading integrates the gyro).
    rate_hz : float
    kp_radps, ki_radps2 : float
        Proportional and integral gains of the error (unit vectors' cross product).

    Returns
    -------
    (roll_rad, pitch_rad, yaw_rad) : three (N,) arrays, the output after each sample
    (the first is the accelerometer/compass initialisation; NaN for a sample the kernel
    skips: a non-finite gyro or accelerometer value).
    """
    gyro = np.ascontiguousarray(gyro_b, dtype=np.float64)
    acc = np.ascontiguousarray(acc_b, dtype=np.float64)
    mag = np.ascontiguousarray(mag_b, dtype=np.float64)
    n = gyro.shape[0] if gyro.ndim == 2 else 0
    if not (n > 0 and gyro.shape == (n, 3) and acc.shape == (n, 3) and mag.shape == (n, 3)):
        raise AhrsError("gyro, accelerometer and magnetometer need the same shape (N > 0, 3), got %s, %s, %s"
                        % (gyro.shape, acc.shape, mag.shape))
    if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
        raise AhrsError("rate_hz: expected a positive finite rate, got %r" % (rate_hz,))
    out = np.empty((n, 3))
    mahony_run(np.zeros(STATE_SIZE), np.arange(n, dtype=np.float64), gyro, acc, mag, 0, n,
               float(kp_radps), float(ki_radps2), 1.0 / float(rate_hz), out)
    return out[:, 0], out[:, 1], out[:, 2]


def accelerometer_tilt(f_b):
    """Roll and pitch [rad] of the accelerometer's vertical: the levelling of a body at rest
    (Groves 2013 eq. 5.101), ``roll = atan2(-f_y, -f_z)``, ``pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))``
    for body FRD specific force ``f_b`` (N, 3).  What a gravity-referenced AHRS takes as level."""
    f_b = np.asarray(f_b, dtype=float)
    return (np.arctan2(-f_b[:, 1], -f_b[:, 2]),
            np.arctan2(f_b[:, 0], np.hypot(f_b[:, 1], f_b[:, 2])))


def _first_order_lag(x, alpha):
    """``y[k] = y[k-1] + alpha (x[k] - y[k-1])``, ``y[0] = x[0]``: a first-order low-pass (exact
    for an input held over each step with ``alpha = 1 - exp(-dt / tau)``), along axis 0."""
    y = np.empty_like(x)
    acc = x[0].copy()
    y[0] = acc
    for k in range(1, len(x)):  # sequential by nature
        acc = acc + alpha * (x[k] - acc)
        y[k] = acc
    return y


def gauss_markov(n, sigma, tau_s, dt_s, rng):
    """A stationary first-order Gauss-Markov sequence (Groves eq. 14.72 discretised exactly)."""
    if sigma == 0.0:
        return np.zeros(n)
    phi = math.exp(-dt_s / tau_s)
    drive = rng.normal(0.0, sigma * math.sqrt(1.0 - phi * phi), n)
    drive[0] = rng.normal(0.0, sigma)
    out = np.empty(n)
    state = 0.0
    for k in range(n):
        state = phi * state + drive[k]
        out[k] = state
    return out


def device_ahrs(t_s, roll_rad, pitch_rad, yaw_rad, f_b, model, rng, declination_rad, moving=None):
    """The Euler angles a device's own AHRS outputs, from the true attitude and the specific force.

    The device's errors (figures per preset, cited in :mod:`hybridnav.sim.imu_errors`):

    * **acceleration into tilt**: a gravity-referenced filter takes the accelerometer's vertical
      (:func:`accelerometer_tilt` of the specific force) as level and follows it with its time
      constant ``ahrs_tilt_tau_s`` (a complementary filter's cross-over: the gyro above, the
      accelerometer below), so in a turn the roll leans towards ``atan(v^2 / (r g))`` and in an
      acceleration the pitch towards ``atan(a / g)``: the seed's turn artefact (THESIS.md section 4);
    * **static error**: roll, pitch (``ahrs_static_tilt_rad``) and heading
      (``ahrs_static_heading_rad``) offsets drawn once per run (the data sheets' static accuracy);
    * **dynamic heading error**: a first-order Gauss-Markov error (``ahrs_dynamic_heading_rad``,
      ``ahrs_heading_tau_s``), the dynamic accuracy's part above the static one, while the device
      moves: weighted by ``moving`` lagged with the same time constant (at rest the static
      accuracy holds, the data sheets' distinction);
    * **magnetic heading disturbance**: the vehicle's hard iron seen by the magnetometer, the
      one-cycle compass deviation ``B sin(yaw) + C cos(yaw)`` (Groves 2013 section 6.1.1; ``B``, ``C``
      drawn once per run with ``ahrs_mag_deviation_rad``);
    * white output noise ``ahrs_noise_rad`` on each angle;
    * **output rate and latency**: the angles reported at ``t`` are the filter's at
      ``t - ahrs_latency_s``, and a log faster than ``ahrs_rate_hz`` holds each output.

    Parameters
    ----------
    t_s : (N,) sample times [s], uniformly spaced.
    roll_rad, pitch_rad, yaw_rad : (N,) true ZYX Euler angles (NED, true north).
    f_b : (N, 3) true specific force, body FRD [m/s^2].
    model : ImuErrorModel (its ``ahrs_*`` figures).
    rng : numpy.random.Generator (all randomness).
    declination_rad : float, east positive: the output yaw is magnetic (true yaw - declination).
    moving : (N,) bool, optional: where the vehicle moves (default: everywhere).

    Returns
    -------
    (roll_rad, pitch_rad, yaw_rad) : three (N,) arrays, NED ZYX, the yaw magnetic and wrapped to
    (-pi, pi].
    """
    t = np.asarray(t_s, dtype=float)
    n = len(t)
    if n < 2:
        raise AhrsError("device_ahrs: expected at least 2 samples, got %d" % n)
    dt = float(t[1] - t[0])
    roll = np.asarray(roll_rad, dtype=float)
    pitch = np.asarray(pitch_rad, dtype=float)
    yaw = np.unwrap(np.asarray(yaw_rad, dtype=float))
    # acceleration into tilt: the lagged error of the accelerometer's vertical
    roll_acc, pitch_acc = accelerometer_tilt(f_b)
    err_app = np.column_stack([np.angle(np.exp(1j * (roll_acc - roll))), pitch_acc - pitch])
    tau = float(model.ahrs_tilt_tau_s)
    alpha = 1.0 if tau == 0.0 else 1.0 - math.exp(-dt / tau)
    err_tilt = _first_order_lag(err_app, alpha)
    # static offsets, the vehicle's hard iron, the dynamic heading error, the output noise
    static_roll, static_pitch = rng.normal(0.0, model.ahrs_static_tilt_rad, 2)
    static_yaw = rng.normal(0.0, model.ahrs_static_heading_rad)
    dev_b, dev_c = rng.normal(0.0, model.ahrs_mag_deviation_rad, 2)
    heading_gm = gauss_markov(n, model.ahrs_dynamic_heading_rad, model.ahrs_heading_tau_s, dt, rng)
    if moving is not None:
        weight = _first_order_lag(np.asarray(moving, dtype=float), 1.0 - math.exp(-dt / model.ahrs_heading_tau_s))
        heading_gm = heading_gm * weight
    noise = rng.normal(0.0, model.ahrs_noise_rad, (n, 3))
    out_roll = roll + err_tilt[:, 0] + static_roll + noise[:, 0]
    out_pitch = pitch + err_tilt[:, 1] + static_pitch + noise[:, 1]
    out_yaw = (yaw - declination_rad + static_yaw + dev_b * np.sin(yaw) + dev_c * np.cos(yaw) + heading_gm
               + noise[:, 2])
    # latency and output rate: the value of the filter's output at t - latency, held at its rate
    t_out = t - float(model.ahrs_latency_s)
    rate = float(model.ahrs_rate_hz)
    if rate < 1.0 / dt:
        t_out = np.floor((t_out - t[0]) * rate + 1e-9) / rate + t[0]
    if np.any(t_out != t):
        out_roll = np.interp(t_out, t, out_roll)
        out_pitch = np.interp(t_out, t, out_pitch)
        out_yaw = np.interp(t_out, t, out_yaw)
    return out_roll, out_pitch, np.angle(np.exp(1j * out_yaw))


def to_device_convention(roll_rad, pitch_rad, yaw_rad, convention):
    """NED ZYX Euler angles to the device's reporting convention ("ned", "nwu" or "enu").

    ``euler_nwu_to_ned`` is its own inverse (it negates pitch and yaw), so it also
    maps NED angles to NWU ones (THESIS.md section 1); ENU likewise, through
    :func:`hybridnav.core.rotation.euler_series_to_ned` (element by element: its yaw is wrapped).
    """
    if convention == "ned":
        return roll_rad, pitch_rad, yaw_rad
    if convention == "nwu":
        r, p, y = euler_nwu_to_ned(np.asarray(roll_rad), np.asarray(pitch_rad), np.asarray(yaw_rad))
        return r, p, y
    if convention == "enu":
        return tuple(np.asarray(v) for v in euler_series_to_ned(EULER_CODES["enu"], np.ravel(roll_rad),
                                                                np.ravel(pitch_rad), np.ravel(yaw_rad)))
    raise AhrsError("euler convention: expected 'ned', 'nwu' or 'enu', got %r" % (convention,))
