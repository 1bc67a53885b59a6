"""hybridnav on a microcontroller: the seed's 9-state EKF fed by a GPS and an IMU on two UARTs.

Copy the package's portable files and this file to the board (see README.md); the
board runs ``main.py`` at boot.  The filter is the seed thesis' 9-state EKF
(THESIS.md section 4; :mod:`hybridnav.core.ahrs9`) on ``array('d')`` buffers,
run as the seed ran it: samples of the first ``CONVERGENCE_S`` seconds are
dropped while the IMU's AHRS converges, the filter starts at the first valid GPS
fix after that (biases zero, ``P = I``), each IMU sample is a prediction and
each valid fix an update (its ``(z, H, R)`` from :func:`hybridnav.core.ahrs9.gnss_measurement`
through the package's one update, :func:`hybridnav.core.ekf.ekf_update`: the seed's standard
form for the faithful model, the Joseph form for the corrected one).  ``MODEL = "corrected"`` runs the textbook model
instead (:mod:`hybridnav.core.ahrs9`, on a curvilinear offset about the first fix).

GPS UART: NMEA 0183 (RMC then GGA, 1 Hz, any talker), decoded by
:mod:`hybridnav.sensors.nmea` and paired as the seed did (a GGA completes the
cycle of the RMC before it), so a fix is used as soon as its GGA arrives.

IMU UART: one text line per sample, NMEA-framed so that line noise is caught by
the checksum::

    $PIMU,<t_ms>,<ax>,<ay>,<az>,<roll_deg>,<pitch_deg>,<yaw_deg>*HH<CR><LF>

``t_ms`` the IMU's millisecond counter (unsigned 32-bit, may wrap); ``ax ay az``
the body specific force [m/s^2], forward-right-down (about -9.81 on z when level
and still); the AHRS attitude [deg].  The faithful model feeds the angles into
the seed's printed matrix as given (as the seed did with its IMU's own angles);
the corrected model expects standard NED ZYX angles with magnetic yaw.  ``HH``
is the NMEA XOR checksum.  Any IMU with a small bridge MCU (or a configurable
output format) can speak it.

Output, one line each (print, i.e. the USB REPL):
``INIT t_ms lat_deg lon_deg alt_m`` and ``SOL t_ms lat_deg lon_deg alt_m vN vE vD P|U``
every ``PRINT_EVERY`` predictions and after every update (``U``).
"""

import math
import time
from array import array

from machine import UART

from hybridnav.core import ahrs9 as k
from hybridnav.core import ekf
from hybridnav.core.constants import THESIS_GRAVITY_MPS2, WGS84_A_M, WGS84_B_M, deg_to_rad, rad_to_deg
from hybridnav.core.earth import radii_of_curvature
from hybridnav.core.frames import geodetic_from_curvilinear_offset
from hybridnav.sensors import nmea

# ---------------------------------------------------------------------------
# settings (the seed's defaults, THESIS.md section 4)
MODEL = "faithful"  # or "corrected"
GPS_UART_ID = 1
GPS_BAUD = 9600
IMU_UART_ID = 2
IMU_BAUD = 115200
UART_PINS = {}  # board-specific pins per UART id, e.g. {1: {"tx": 17, "rx": 16}} on an ESP32
GPS_PAIRING = "thesis"  # RMC then GGA completes a fix at once (the seed's); "time" waits for the next cycle
CONVERGENCE_S = 10.0  # the seed's "convt": IMU samples dropped while the AHRS converges
DECLINATION_DEG = 2.7  # magnetic declination, positive east (the seed's Catania value)
PCOV_RAD2 = (1e-5 * math.pi / 180.0) ** 2  # lat/lon measurement variance [rad^2]
VCOV_M2PS2 = 9.0  # north/east velocity variance [(m/s)^2]
HCOV_M2 = 4.0  # height variance [m^2]
VD_VAR_M2PS2 = 0.2  # variance of the seed's pseudo-measurement vD = 0 [(m/s)^2]
Q_VEL_VAR = 0.18 * 0.18  # per 50 Hz step [(m/s)^2]; the corrected model uses Q_VEL_VAR / 0.02 s per s
Q_BIAS_VAR = 1e-8  # per 50 Hz step [(m/s^2)^2]
MAX_DT_S = 0.5  # a longer IMU gap is not predicted across (the filter restarts its clock)
PRINT_EVERY = 50  # predictions between two printed solutions


def parse_imu_line(line):
    """``(t_ms, ax, ay, az, roll_rad, pitch_rad, yaw_rad)`` from one ``$PIMU`` line, or None if bad."""
    line = line.strip()
    star = line.find(b"*")
    if not line.startswith(b"$PIMU,") or star < 0 or len(line) != star + 3:
        return None
    try:
        if int(line[star + 1:], 16) != nmea.checksum(line[1:star]):
            return None
        f = line[6:star].split(b",")
        if len(f) != 7:
            return None
        vals = [float(v) for v in f[1:]]
        t_ms = int(f[0])
    except ValueError:
        return None
    for v in vals:
        if not math.isfinite(v):
            return None
    return (t_ms, vals[0], vals[1], vals[2], deg_to_rad(vals[3]), deg_to_rad(vals[4]), deg_to_rad(vals[5]))


class Navigator:
    """The seed's start-up logic around the ahrs9 kernels, on preallocated buffers."""

    def __init__(self, model=MODEL, out=print):
        if model not in ("faithful", "corrected"):
            raise ValueError("MODEL must be 'faithful' or 'corrected', got %r" % (model,))
        self.model = model
        self.out = out
        self.x = array("d", [0.0] * k.N_STATE)
        self.P = array("d", [0.0] * (k.N_STATE * k.N_STATE))
        self.work = array("d", [0.0] * k.WORK_SIZE)
        # one GNSS update: its (z, H, R) and the update's own work buffer
        self.z = array("d", [0.0] * k.N_MEAS)
        self.H = array("d", [0.0] * (k.N_MEAS * k.N_STATE))
        self.R = array("d", [0.0] * (k.N_MEAS * k.N_MEAS))
        self.uwork = array("d", [0.0] * ekf.update_work_size(k.N_STATE, k.N_MEAS))
        self.q = array("d", [0.0, 0.0, 0.0, Q_VEL_VAR, Q_VEL_VAR, Q_VEL_VAR, Q_BIAS_VAR, Q_BIAS_VAR, Q_BIAS_VAR])
        self.decl_rad = deg_to_rad(DECLINATION_DEG)
        self.origin = (0.0, 0.0, 0.0)  # corrected model: offset origin (lat0_rad, lon0_rad, h0_m)
        self.t_first_ms = None
        self.t_prev_ms = None
        self.converged = False
        self.initialised = False
        self.n_predict = 0
        self.n_update = 0
        self.n_rejected = 0

    # -- inputs --------------------------------------------------------------
    def on_imu(self, s):
        t_ms = s[0]
        if self.t_first_ms is None:
            self.t_first_ms = t_ms
        if not self.converged:
            if ((t_ms - self.t_first_ms) & 0xFFFFFFFF) < CONVERGENCE_S * 1000.0:
                return
            self.converged = True
        if not self.initialised:
            return  # waiting for the first fix after convergence
        t_prev = self.t_prev_ms
        self.t_prev_ms = t_ms
        if t_prev is None:
            return  # the first sample after initialisation only starts the clock
        dt_s = ((t_ms - t_prev) & 0xFFFFFFFF) / 1000.0
        if not 0.0 < dt_s <= MAX_DT_S:
            return
        if self.model == "faithful":
            st = k.faithful_predict(self.x, self.P, s[1], s[2], s[3], s[4], s[5], s[6], dt_s, self.decl_rad,
                                    WGS84_A_M, WGS84_B_M, THESIS_GRAVITY_MPS2, self.q, self.work)
        else:
            st = k.corrected_predict(self.x, self.P, s[1], s[2], s[3], s[4], s[5], s[6], dt_s, self.decl_rad,
                                     self.origin[0], self.origin[1], self.origin[2],
                                     Q_VEL_VAR / k.THESIS_DT_S, Q_BIAS_VAR / k.THESIS_DT_S, self.work)
        if st != k.STATUS_OK:
            self.n_rejected += 1
            return
        self.n_predict += 1
        if self.n_predict % PRINT_EVERY == 0:
            self.print_solution(t_ms, "P")

    def on_fix(self, fix):
        if not fix.valid or fix.lat_deg is None or fix.lon_deg is None:
            return
        alt = fix.alt_hae_m if fix.alt_hae_m is not None else fix.alt_msl_m
        if alt is None:
            return
        lat = deg_to_rad(fix.lat_deg)
        lon = deg_to_rad(fix.lon_deg)
        if not self.initialised:
            if self.converged:
                self.initialise(lat, lon, alt, fix)
            return
        self.update(lat, lon, alt, fix)

    # -- filter --------------------------------------------------------------
    def initialise(self, lat, lon, alt, fix):
        for i in range(k.N_STATE):
            self.x[i] = 0.0
        for i in range(k.N_STATE * k.N_STATE):
            self.P[i] = 1.0 if i % (k.N_STATE + 1) == 0 else 0.0
        if self.model == "faithful":
            self.x[k.POS0] = lat
            self.x[k.POS0 + 1] = lon
            self.x[k.POS0 + 2] = alt
        else:
            self.origin = (lat, lon, alt)
        if fix.vel_north_mps is not None and fix.vel_east_mps is not None:
            self.x[k.VEL0] = fix.vel_north_mps
            self.x[k.VEL0 + 1] = fix.vel_east_mps
        self.t_prev_ms = None
        self.initialised = True
        self.out("INIT %s %.8f %.8f %.2f" % (self.t_first_ms, rad_to_deg(lat), rad_to_deg(lon), alt))

    def update(self, lat, lon, alt, fix):
        faithful = 1 if self.model == "faithful" else 0
        if faithful:
            var_n, var_e = PCOV_RAD2, PCOV_RAD2  # the state's latitude and longitude [rad]
        else:
            # the seed's Pcov in metres at the fix (the corrected state is a curvilinear offset)
            r_n, r_e = radii_of_curvature(lat)
            var_n = PCOV_RAD2 * (r_n + alt) ** 2
            var_e = PCOV_RAD2 * ((r_e + alt) * math.cos(lat)) ** 2
        # NMEA has no vertical velocity: the seed's pseudo-measurement vD = 0 (both models, as the
        # pipeline's ahrs9 loop), which keeps the height from running away; a missing north or
        # east velocity is not measured (NaN)
        nan = float("nan")
        v_n = fix.vel_north_mps if fix.vel_north_mps is not None else nan
        v_e = fix.vel_east_mps if fix.vel_east_mps is not None else nan
        v_d = fix.vel_down_mps if fix.vel_down_mps is not None else 0.0
        o = self.origin
        m = k.gnss_measurement(self.x, faithful, lat, lon, alt, o[0], o[1], o[2], var_n, var_e, HCOV_M2,
                               v_n, v_e, v_d, VCOV_M2PS2, VCOV_M2PS2, VD_VAR_M2PS2, self.z, self.H, self.R)
        st, _nis = ekf.ekf_update(self.x, self.P, k.N_STATE, self.z, self.H, self.R, m, 0.0, 1 - faithful,
                                  self.uwork)
        if st != k.STATUS_OK:
            self.n_rejected += 1
            return
        self.n_update += 1
        self.print_solution(self.t_prev_ms, "U")

    def geodetic(self):
        if self.model == "faithful":
            return self.x[k.POS0], self.x[k.POS0 + 1], self.x[k.POS0 + 2]
        o = self.origin
        return geodetic_from_curvilinear_offset(self.x[k.POS0], self.x[k.POS0 + 1], self.x[k.POS0 + 2],
                                                o[0], o[1], o[2])

    def print_solution(self, t_ms, flag):
        lat, lon, h = self.geodetic()
        self.out("SOL %s %.8f %.8f %.2f %.3f %.3f %.3f %s" % (
            t_ms, rad_to_deg(lat), rad_to_deg(lon), h, self.x[k.VEL0], self.x[k.VEL0 + 1], self.x[k.VEL0 + 2], flag))


def run(gps, imu, nav, max_idle_polls=None):
    """Poll both UARTs forever (or until ``max_idle_polls`` consecutive empty polls)."""
    reader = nmea.NmeaReader()
    assembler = nmea.FixAssembler(pairing=GPS_PAIRING)
    tail = b""
    idle = 0
    while max_idle_polls is None or idle < max_idle_polls:
        busy = False
        n = gps.any()
        if n:
            busy = True
            for msg in reader.feed(gps.read(n)):
                for fix in assembler.push(msg):
                    nav.on_fix(fix)
        n = imu.any()
        if n:
            busy = True
            tail += imu.read(n)
            start = 0
            while True:
                end = tail.find(b"\n", start)
                if end < 0:
                    break
                s = parse_imu_line(tail[start:end])
                if s is not None:
                    nav.on_imu(s)
                start = end + 1
            tail = tail[start:]
        if busy:
            idle = 0
        else:
            idle += 1
            time.sleep_ms(1)


def _uart(uart_id, baud):
    return UART(uart_id, baudrate=baud, **UART_PINS.get(uart_id, {}))


def main(max_idle_polls=None):
    nav = Navigator(MODEL)
    run(_uart(GPS_UART_ID, GPS_BAUD), _uart(IMU_UART_ID, IMU_BAUD), nav, max_idle_polls)
    return nav


if __name__ == "__main__":
    main()
