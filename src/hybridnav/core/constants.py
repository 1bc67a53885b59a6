"""WGS84 and physical constants, and the named unit converters used at the edges.

Sources: NIMA TR8350.2 (WGS84, 3rd ed., 2000) for the ellipsoid, Earth rate
and the Somigliana normal-gravity constants.
"""

import math

# WGS84 defining parameters (TR8350.2 table 3.1)
WGS84_A_M = 6378137.0  # semi-major axis [m]
WGS84_F = 1.0 / 298.257223563  # flattening [-]
WGS84_OMEGA_IE_RADPS = 7.292115e-5  # Earth rotation rate [rad/s]
WGS84_GM_M3PS2 = 3.986004418e14  # geocentric gravitational constant [m^3/s^2]

# Derived (TR8350.2 table 3.3)
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)  # semi-minor axis, 6356752.3142 m
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)  # second eccentricity squared

# Normal gravity (Somigliana, TR8350.2 eq. 4-1 and table 3.4)
WGS84_GAMMA_E_MPS2 = 9.7803253359  # at the equator
WGS84_GAMMA_P_MPS2 = 9.8321849378  # at the poles
WGS84_K_SOMIGLIANA = 0.00193185265241  # (b*gamma_p)/(a*gamma_e) - 1
WGS84_M = 0.00344978650684  # omega^2 a^2 b / GM

# The seed thesis' fixed gravity (section 4.1.2, u = [.., 9.81])
THESIS_GRAVITY_MPS2 = 9.81
STANDARD_GRAVITY_MPS2 = 9.80665  # for converting accelerometer readings in g

KNOT_MPS = 1852.0 / 3600.0  # one nautical mile per hour, 0.514444 m/s
DEG_RAD = math.pi / 180.0
RAD_DEG = 180.0 / math.pi


def deg_to_rad(x_deg):
    return x_deg * DEG_RAD


def rad_to_deg(x_rad):
    return x_rad * RAD_DEG


def knots_to_mps(x_kn):
    return x_kn * KNOT_MPS


def g_to_mps2(x_g):
    return x_g * STANDARD_GRAVITY_MPS2


def degps_to_radps(x_degps):
    return x_degps * DEG_RAD


def degph_to_radps(x_degph):
    return x_degph * DEG_RAD / 3600.0


def degprth_to_radprts(x_degprth):
    """An angle random walk in deg/sqrt(h) to rad/sqrt(s) (1 deg/sqrt(h) = pi/180/60 rad/sqrt(s))."""
    return x_degprth * DEG_RAD / 60.0


def kmph_to_mps(x_kmph):
    return x_kmph / 3.6


def mps_to_kmph(x_mps):
    return x_mps * 3.6


def mps_to_knots(x_mps):
    return x_mps / KNOT_MPS


def ms_to_s(x_ms):
    return x_ms / 1000.0  # a division: the exact quotient rounded once (1e-3 is not a float64)


def us_to_s(x_us):
    return x_us / 1e6


def gauss_to_ut(x_gauss):
    return x_gauss * 100.0  # 1 G = 1e-4 T = 100 uT


def nt_to_ut(x_nt):
    return x_nt / 1000.0


#: Entries of the ins15 filter's history of its own speed (the late odometer: ``ODO_MAX`` of
#: :mod:`hybridnav.core.ins15_filter`, one every constraint interval); here so that reading a scenario,
#: which checks ``odometer_delay_s`` against it, loads no kernel.
ODOMETER_HISTORY_ENTRIES = 64

#: the first heading from a course: the sideslip a course may hold beside the body's heading, added in
#: quadrature to the course's sigma (ins15 ``heading_sideslip_deg``) [deg]
HEADING_SIDESLIP_DEG = 2.0


def max_odometer_delay_s(constraint_interval_s):
    """The longest odometer delay [s] the filter's history reaches with ``constraint_interval_s`` [s]:
    ``ODOMETER_HISTORY_ENTRIES - 2`` of its entries (one of margin for the steps' jitter)."""
    return (ODOMETER_HISTORY_ENTRIES - 2) * constraint_interval_s


# The ins15 error-state layout's block sizes (the offsets and the layout word are hybridnav.core.ins15's, which
# re-exports these): here so that reading a scenario, which checks the blocks it asks for, loads no kernel.
N_STATE_BASE = 15
N_STATE_SF = 21
N_NHC_GM = 2  # the NHC Gauss-Markov states (lateral, vertical), appended after the others
N_MOUNT = 2  # the residual mount misalignment (pitch about vehicle y, yaw about vehicle z), after the NHC's
N_TIME_OFFSET = 1  # the residual IMU time offset, after the NHC's and the mount's
N_ODOMETER_SCALE = 1  # the odometer scale factor, after every other block (the last state)
N_GYRO_COUPLING = 2  # the gyro's x and y axes' coupling to the z rate, after the time offset, before the odometer's
N_STATE_MAX = N_STATE_SF + N_NHC_GM + N_MOUNT + N_TIME_OFFSET + N_GYRO_COUPLING + N_ODOMETER_SCALE  # 29


def state_count(scale_factors, nhc_gm, mount=False, time_offset=False, odometer_scale=False, gyro_coupling=False):
    """The number of error states with the optional scale-factor, NHC Gauss-Markov, mount, time-offset,
    gyro coupling and odometer scale-factor states.  Raises ValueError for small blocks of 6 states or
    more without the scale factors (21 states or more, which ``n`` alone could not tell from the scale
    factors: :mod:`hybridnav.core.ins15`'s docstring, "The layout")."""
    small = ((N_NHC_GM if nhc_gm else 0) + (N_MOUNT if mount else 0) + (N_TIME_OFFSET if time_offset else 0)
             + (N_GYRO_COUPLING if gyro_coupling else 0) + (N_ODOMETER_SCALE if odometer_scale else 0))
    if not scale_factors and N_STATE_BASE + small >= N_STATE_SF:
        raise ValueError("the NHC Gauss-Markov, mount, time-offset, gyro coupling and odometer scale-factor states "
                         "asked for add %d states, which need the scale-factor states too (%d states without them "
                         "would read as the scale factors'): leave a block out or add the scale factors"
                         % (small, N_STATE_BASE + small))
    return (N_STATE_SF if scale_factors else N_STATE_BASE) + small
