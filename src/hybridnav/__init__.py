"""hybridnav: hybrid inertial/GNSS navigation.

Conventions (stated once here; every module follows them and points back here)
------------------------------------------------------------------------------
Frames
    ``i``  inertial; ``e``  Earth-centred Earth-fixed (ECEF, WGS84);
    ``n``  local navigation frame, north-east-down (NED) unless a name says
           ``enu`` or ``nwu``;
    ``b``  body frame of an IMU: x forward, y right, z down.
Names
    A vector carries its frame as a suffix: ``vel_n`` is the NED velocity,
    ``f_b`` the body specific force, ``omega_ie_e`` the Earth rate in ECEF.
    A rotation matrix ``C_nb`` maps body vectors into the n frame
    (``v_n = C_nb @ v_b``); ``C_bn`` is its transpose.  A scalar component
    spells out its axis and unit: ``vel_north_mps``, ``acc_x_mps2``,
    ``gyro_z_radps``, ``alt_hae_m`` (height above the WGS84 ellipsoid),
    ``alt_msl_m`` (above mean sea level).
Units
    SI and radians inside the library.  Degrees, knots, g, deg/s and deg/h
    appear only at the edges (decoders, readers, writers, the CLI) and are
    converted with the named converters in :mod:`hybridnav.core.constants`.
    Records carry latitude and longitude in degrees (``lat_deg``), exactly as
    decoded, and attitude in radians (``roll_rad``).
Euler angles
    The standard aerospace ZYX sequence: yaw (psi) about down, pitch (theta)
    about the new y, roll (phi) about the new x, giving
    ``C_nb = Rz(psi) Ry(theta) Rx(phi)`` with elementary frame rotations.
    The seed thesis' printed matrix (``(Rx Ry Rz)^T``) is available separately
    as the "thesis" convention (:mod:`hybridnav.core.rotation`).
Accelerometers
    Measure specific force ``f_b = a_b - g_b``: about -9.81 m/s^2 on z when
    level and still.
Time
    Every record carries its measurement time ``t_s`` in POSIX seconds (UTC,
    no leap seconds).  GPS-time sources are converted with the leap-second
    count at the edge.  Live sources also keep their receive time ``t_rx_s``.
Error states
    ``dx = x_true - x_estimated`` for position, velocity and biases; the
    attitude error ``psi_n`` is defined by ``C_nb_true = (I - [psi_n x]) C_nb_est``
    (small-angle, Groves 2013 eq. 5.109 sign convention is noted where used); the
    IMU-to-vehicle mount error ``dmu`` (pitch, yaw) by ``C_vb_true = (I + [dmu x]) C_vb_est``
    (the IMU turned further in the vehicle's axes: :mod:`hybridnav.core.ins15`).
Missing values
    ``None`` in records, empty in CSV, ``null`` in JSON.  Never ``""`` or 0.

Layers (imports only go down): ``core`` <- ``sensors`` <- ``fusion`` <-
(``sim``, ``evaluation``, ``io``) <- ``scenario`` <- (``report``, ``live``,
``runner``, ``cli``); only ``cli`` imports its neighbours ``report``, ``live``, ``runner``.  ``core``, ``sensors.nmea`` and ``sensors.records`` are portable
(MicroPython-safe: only ``math`` and ``core.*``).
"""

__version__ = "0.1.0"
