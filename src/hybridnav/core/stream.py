"""Flat row layouts shared by the pipeline engines (:mod:`~hybridnav.core.engine_ahrs9`,
:mod:`~hybridnav.core.engine_ins15`) and the host that feeds them.

Everything the one pipeline passes into compiled code is a flat buffer of rows, row ``k`` at
``buf[k * SIZE + column]`` (a numpy ``(N, SIZE)`` array raveled on CPython, an ``array('d')``
under MicroPython), in the units of :mod:`hybridnav` (SI, radians, POSIX seconds):

IMU samples (``IM_*``, ``IM_SIZE`` columns)
    time; specific force (body FRD, m/s^2); angular rate (rad/s); the device's AHRS Euler
    angles in the device's convention (NaN when the source has none); odometer speed forward
    [m/s] (NaN: none); stale flag (1.0: a repeated reading, no new measurement).
GNSS fixes (``FX_*``, ``FX_SIZE`` columns), one row per fix, sorted by measurement time
    measurement time (the fix's stamp minus ``gnss_delay_s``); what the pipeline allows the fix
    to do (``USE_INIT``, ``USE_UPDATE`` bits: the switches, outages and quality rules are
    decided by the host when the fix arrives); latitude, longitude [deg], height above the
    ellipsoid [m]; NED velocity (NaN: not measured); 1-sigma position and velocity errors
    (NaN: the filter's own default); the magnetic declination at the fix [rad] (NaN: not yet
    asked for; the engine returns ``EVENT_DECLINATION`` for the fix that initialises a filter
    that needs it, and the host fills it in from the World Magnetic Model).
Solution rows (``ROW_*``, ``ROW_SIZE`` columns), one per IMU sample the filter processed
    time; position of the IMU (lat, lon [deg], height [m]); NED velocity; attitude (ZYX roll,
    pitch, yaw [rad], true north); update flag (1.0: a GNSS position update was applied since
    the previous row); 1-sigma position errors north, east, down [m]; north and east
    navigation-frame acceleration [m/s^2] (NaN when the filter has none); 1-sigma velocity
    errors north, east, down [m/s]; 1-sigma roll, pitch, yaw errors [rad] (NaN when the filter
    has no attitude state: the seed's filter takes its attitude from the AHRS); the segment (0,
    then 1, 2 ... after each restart of the filter at a split of its IMU's log; the host fills it
    in, the engines leave it).

Engine events (what a compiled run returns to the host) are ``EVENT_*``.  Portable (no imports).
"""

# IMU sample rows
IM_T = 0
IM_ACC = 1  # 3: specific force x, y, z (body FRD) [m/s^2]
IM_GYRO = 4  # 3: angular rate x, y, z [rad/s]
IM_EULER = 7  # 3: roll, pitch, yaw [rad] as the device reports them (NaN: none)
IM_SPEED = 10  # odometer / wheel speed, forward [m/s] (NaN: none)
IM_STALE = 11  # 1.0: a repeated reading (kept for time, not a measurement)
IM_SIZE = 12

# GNSS fix rows
FX_T = 0  # measurement time [s]
FX_USE = 1  # USE_INIT | USE_UPDATE bits, as a float
FX_LAT = 2  # [deg]
FX_LON = 3  # [deg]
FX_ALT = 4  # height above the WGS84 ellipsoid [m]
FX_VEL = 5  # 3: NED velocity [m/s] (NaN: not measured)
FX_SIG = 8  # 3: 1-sigma position error north, east, down [m] (NaN: the filter's default)
FX_SIGV = 11  # 3: 1-sigma velocity error north, east, down [m/s] (NaN: the filter's default)
FX_DECL = 14  # magnetic declination at the fix [rad], east positive (NaN: not known yet)
FX_SIZE = 15

USE_INIT = 1  # the fix may initialise a filter (also while updates are switched off)
USE_UPDATE = 2  # the fix may update a filter

# solution rows
ROW_T = 0
ROW_LAT = 1  # [deg]
ROW_LON = 2  # [deg]
ROW_ALT = 3  # [m]
ROW_VEL = 4  # 3: NED [m/s]
ROW_ATT = 7  # 3: roll, pitch, yaw [rad]
ROW_UPDATE = 10  # 1.0 after a GNSS position update
ROW_SIG = 11  # 3: 1-sigma north, east, down [m]
ROW_ACC = 14  # 2: navigation-frame acceleration north, east [m/s^2] (NaN: none)
ROW_SIG_VEL = 16  # 3: 1-sigma velocity north, east, down [m/s]
ROW_SIG_ATT = 19  # 3: 1-sigma roll, pitch, yaw [rad] (NaN: the filter has no attitude state)
ROW_SEGMENT = 22  # the filter's segment: 0, + 1 at each restart (a split of the IMU's log), as a float
ROW_SIZE = 23

# what a compiled run returns
EVENT_DONE = 0  # every sample of the range was processed
EVENT_DECLINATION = 1  # a fix needs its declination before it can initialise (fix index returned)
EVENT_HISTORY_FULL = 2  # the smoother history has no free epoch (the host grows it, then resumes)
EVENT_FAILED = 3  # a kernel failed in a way the run cannot go on from (status returned)
