"""The TOML scenario: one file describes a whole run (docs/formats.md, "Scenario TOML").

Sources (a simulated trajectory, or log files), the IMUs with their error models or files and
per-IMU filter settings, the GNSS, outage windows, scheduled control events, the evaluation and
the outputs.  Validated with pydantic v2: unknown keys are refused everywhere (``extra="forbid"``),
names carry their units (``rate_hz``, ``duration_s``), and :func:`load_scenario` turns every
problem into one line of a :class:`ScenarioError` naming the file, the key path
(``imu[1].filter.levelling``), the bad value and what was expected.

Times: ``outage.start_s``/``end_s`` and ``event.t_s`` are seconds from the run start (the first
IMU sample); ``run.t0_utc`` is the simulated start time (POSIX via :attr:`Run.t0_posix_s`).  The
length of a simulated run is known only once the simulator has built the route, so the runner
calls :meth:`Scenario.validate_against_duration` then.

Paths (``imu.file``, ``imu.filter.calibration``, ``gnss.file``, ``evaluation.reference``
when a file) are resolved against the data folder: ``--data-dir`` from the command line when
given, else ``run.data_dir`` taken relative to the scenario file's folder.
"""

import difflib
import math
import tomllib
import typing
from datetime import datetime
from pathlib import Path
from typing import Annotated, Dict, List, Literal, Optional, Tuple, Union

from pydantic import (
    AwareDatetime,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from hybridnav.core.constants import HEADING_SIDESLIP_DEG
from hybridnav.sensors.imu_units import check_imu_mapping
from hybridnav.io.run_folder import solution_name

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
FiniteNonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FinitePositive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Name = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$", max_length=40)]
Vector3 = Tuple[float, float, float]

IMU_PRESETS = ("mti", "inemo", "consumer", "tactical")
FILTER_MODELS = ("faithful", "corrected")
SEGMENT_KINDS = ("accelerate", "straight", "turn", "climb", "wait", "stop")
NMEA_SUFFIXES = (".nmea", ".log", ".txt", ".ubx")
ROSBAG_SUFFIXES = (".bag", ".db3", ".mcap")
DEVICE_SOURCES = ("serial", "tcp")
IMU_PROTOCOLS = ("xsens", "inemo", "vectornav", "line")
GNSS_PROTOCOLS = ("nmea", "ubx")
#: The protocol a simulated IMU speaks on ``hybridnav simulate-devices`` when ``protocol`` is not given.
PRESET_PROTOCOLS = {"mti": "xsens", "inemo": "inemo", "consumer": "vectornav", "tactical": "vectornav"}


class ScenarioError(ValueError):
    """A scenario file is unreadable or invalid; one line per problem.

    ``problems`` is the list of ``(key_path, message)`` pairs; ``path`` the scenario file.
    """

    def __init__(self, path, problems):
        self.path = path
        self.problems = list(problems)
        lines = ["%s: %s: %s" % (path, key or "(top level)", message) for key, message in self.problems]
        super().__init__("\n".join(lines))


def check_host_port(text):
    """``(host, port)`` of a ``"host:port"`` device address (port 1..65535); ValueError naming the
    expected form otherwise."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError("port %r: expected 'host:port' for source = 'tcp' (e.g. 'localhost:5000', a port "
                         "1..65535)" % (text,))
    return host, int(port)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


# --------------------------------------------------------------------------------------------
# [run]
# --------------------------------------------------------------------------------------------


class Run(_Strict):
    """``[run]``: name, random seed, simulated start time, data folder."""

    name: Name = Field(description="run name: lower-case letters, digits, '_' (used in output paths)")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="random seed of the simulated errors")
    t0_utc: AwareDatetime = Field(
        datetime.fromisoformat("2012-06-15T10:00:00+00:00"),
        description="simulated start time, ISO 8601 with a time zone (e.g. 2012-06-15T10:00:00Z)")
    data_dir: str = Field(".", description="folder for relative file paths, relative to the scenario file")

    @field_validator("t0_utc", mode="before")
    @classmethod
    def _datetime_not_number(cls, value):
        # pydantic would read a number as POSIX seconds; a scenario states a date.
        if isinstance(value, (int, float)):
            raise ValueError("expected an ISO 8601 date-time with a time zone, e.g. 2012-06-15T10:00:00Z")
        return value

    @property
    def t0_posix_s(self):
        """The simulated start time in POSIX seconds (UTC)."""
        return self.t0_utc.timestamp()


# --------------------------------------------------------------------------------------------
# [trajectory]
# --------------------------------------------------------------------------------------------


class Start(_Strict):
    """Where and how the simulated vehicle starts."""

    lat_deg: Annotated[float, Field(ge=-90, le=90)]
    lon_deg: Annotated[float, Field(ge=-180, le=180)]
    alt_hae_m: float = 0.0
    heading_deg: Annotated[float, Field(ge=-360, le=360)] = Field(0.0, description="from true north, + towards east")
    speed_mps: NonNegative = Field(0.0, description="initial speed along the heading")


class Wait(_Strict):
    """Stand still for ``duration_s`` (the vehicle must be at rest)."""

    kind: Literal["wait"]
    duration_s: Positive


class Accelerate(_Strict):
    """Change speed to ``speed_mps`` with ``|accel| = accel_mps2`` (slows down if lower)."""

    kind: Literal["accelerate"]
    speed_mps: NonNegative
    accel_mps2: Positive
    transition_s: Optional[NonNegative] = Field(None, description="ramp time (simulator default when absent)")


class Straight(_Strict):
    """Go straight at the current speed for ``length_m`` or ``duration_s`` (exactly one)."""

    kind: Literal["straight"]
    length_m: Optional[Positive] = None
    duration_s: Optional[Positive] = None

    @model_validator(mode="after")
    def _one_of_length_duration(self):
        if (self.length_m is None) == (self.duration_s is None):
            raise ValueError("give exactly one of length_m and duration_s")
        return self


class Turn(_Strict):
    """Turn by ``angle_deg`` (+ right, clockwise seen from above) at the current speed.

    Exactly one of ``radius_m`` and ``rate_degps``.
    """

    kind: Literal["turn"]
    angle_deg: float
    radius_m: Optional[Positive] = None
    rate_degps: Optional[Positive] = None
    transition_s: Optional[NonNegative] = Field(None, description="ramp time (simulator default when absent)")

    @model_validator(mode="after")
    def _one_of_radius_rate(self):
        if (self.radius_m is None) == (self.rate_degps is None):
            raise ValueError("give exactly one of radius_m and rate_degps")
        if self.angle_deg == 0.0:
            raise ValueError("angle_deg must not be 0 (use a straight)")
        return self


class Climb(_Strict):
    """Climb ``height_m`` (negative: descend) over ``length_m`` of horizontal travel."""

    kind: Literal["climb"]
    height_m: float
    length_m: Positive
    transition_s: Optional[NonNegative] = Field(None, description="ramp time (simulator default when absent)")


class Stop(_Strict):
    """Brake to rest with ``decel_mps2``."""

    kind: Literal["stop"]
    decel_mps2: Positive
    transition_s: Optional[NonNegative] = Field(None, description="ramp time (simulator default when absent)")


Segment = Annotated[Union[Wait, Accelerate, Straight, Turn, Climb, Stop], Field(discriminator="kind")]


class Trajectory(_Strict):
    """``[trajectory]``: present means simulated sources.

    :meth:`segment_dicts` gives the segments as the simulator takes them (``laps`` expanded).
    """

    start: Start
    rate_hz: Positive = Field(200.0, description="truth sampling rate")
    segments: Annotated[List[Segment], Field(min_length=1)]
    laps: Annotated[int, Field(ge=1)] = Field(
        1, description="repeat the segment list this many times (a leading wait only once)")

    def segment_dicts(self):
        """The segment list as plain dicts (unset optional keys left out), ``laps`` times.

        A leading ``wait`` is kept once, at the start (the vehicle waits for the AHRS to
        converge before the first lap, not before every lap).
        """
        segments = [seg.model_dump(exclude_none=True) for seg in self.segments]
        lead = segments[:1] if segments[0]["kind"] == "wait" else []
        body = segments[len(lead):]
        return lead + [dict(seg) for _ in range(self.laps) for seg in body]


# --------------------------------------------------------------------------------------------
# [[imu]] and [imu.filter]
# --------------------------------------------------------------------------------------------


class Ins15Settings(_Strict):
    """``[imu.filter.ins15]``: the strapdown INS/GNSS filter (:mod:`hybridnav.core.engine_ins15` says what each does).

    Every setting of the filter is here with its default (the one table of defaults).  Noise
    figures left out: on a simulated IMU those of its preset's error model (the simulator's
    datasheet figures, :mod:`hybridnav.sim.imu_errors`); on a log the car-drive values of
    :func:`hybridnav.fusion.ins.vehicle_noise` (data sheet x40 gyro, x20 accelerometer for
    vibration) with the bias figures of :meth:`hybridnav.fusion.ins.ImuNoise.consumer_mems`.
    """

    nhc: bool = Field(True, description="non-holonomic constraint (no lateral/vertical vehicle velocity) while moving")
    zupt: bool = Field(True, description="zero-velocity updates while the stationary detector says static")
    zaru: bool = Field(True, description="zero-angular-rate updates while static")
    smooth: bool = Field(False, description="also write the RTS-smoothed solution (<imu>-ins15_smoothed)")
    scale_factors: bool = Field(False, description="estimate gyro and accelerometer scale-factor errors (21 states)")
    gyro_scale_sigma0: Optional[FinitePositive] = Field(
        None, description="with scale_factors: each gyro scale-factor error's prior 1-sigma [fraction: 0.01 is 1 %]; "
                          "none: the IMU's (a preset's error model, 0.01 for a log)")
    accel_scale_sigma0: Optional[FinitePositive] = Field(
        None, description="with scale_factors: each accelerometer scale-factor error's prior 1-sigma [fraction]; "
                          "none: the IMU's (a preset's error model, 0.01 for a log)")
    gyro_scale_rw_rths: Optional[FiniteNonNegative] = Field(
        None, description="with scale_factors: the gyro scale factors' random walk [1/sqrt(s)]; none: 0 (constants)")
    accel_scale_rw_rths: Optional[FiniteNonNegative] = Field(
        None, description="with scale_factors: the accelerometer scale factors' random walk [1/sqrt(s)]; none: 0")
    update_qualities: Literal["thesis", "any_valid"] = Field(
        "any_valid", description="which fixes update (as [imu.filter] update_qualities for the seed's filter)")
    gyro_arw_degps_rthz: Optional[Union[Positive, Tuple[FinitePositive, FinitePositive, FinitePositive]]] = Field(
        None, description="gyro white-noise density [deg/s/sqrt(Hz)]: one for every axis, or [x, y, z] in the vehicle's "
                          "axes (a vibration that differs between the axes)")
    accel_vrw_ug_rthz: Optional[Positive] = Field(None, description="accelerometer white-noise density [ug/sqrt(Hz)]")
    gyro_bias_instability_degph: Optional[Positive] = Field(None, description="in-run gyro bias sigma [deg/h]")
    accel_bias_instability_ug: Optional[Positive] = Field(None, description="in-run accelerometer bias sigma [ug]")
    bias_tau_s: Optional[Positive] = Field(None, description="bias Gauss-Markov correlation time [s]")
    gyro_bias_sigma0_degps: Optional[Positive] = Field(None, description="turn-on gyro bias sigma [deg/s] (0.5)")
    accel_bias_sigma0_mg: Optional[Positive] = Field(None, description="turn-on accelerometer bias sigma [mg] (20)")
    gyro_misalignment_rad: NonNegative = Field(
        0.0, description="sigma of each gyro cross-axis (misalignment) term [rad], not a state but a process noise "
                         "on the attitude from the turn rate (0: none, also on a simulated IMU, whose preset's "
                         "misalignment_rad is the figure to set); a data sheet's cross-axis sensitivity of 1 % is 0.01")
    gyro_coupling_sigma_rad: Optional[FinitePositive] = Field(
        None, description="the gyro x and y axes' coupling to the z (turn) rate, m_xz and m_yz, as two more error "
                          "states with this prior 1-sigma [rad] (a data sheet's cross-axis sensitivity: 1 % is 0.01): "
                          "each turn tilts the attitude by them times its chord; none: no such states (the filter and "
                          "its numbers as without the key)")
    gyro_misalignment_correlation_s: Positive = Field(
        5.0, description="that noise equals a constant misalignment's tilt after a constant-rate turn this long "
                         "(about one corner: 90 deg at 8 m/s on a 25 m radius takes 4.9 s) [s]")
    accel_misalignment_rad: NonNegative = Field(
        0.0, description="the same for the accelerometer [rad]: its gravity part (m g on a level vehicle) is a "
                         "bias, added in quadrature to the turn-on bias sigma (0: none)")
    nhc_sigma_mps: Positive = Field(0.3, description="NHC 1-sigma lateral (and, by default, vertical) velocity [m/s]")
    nhc_vertical_sigma_mps: Optional[Positive] = Field(
        None, description="NHC 1-sigma vertical velocity [m/s] (default: nhc_sigma_mps); at speed it is the pitch's "
                          "constraint (a vertical body velocity of v dpitch), where the lateral one carries the turns' "
                          "sideslip")
    nhc_lever_arm_b_m: Vector3 = Field(
        (0.0, 0.0, 0.0), description="from the IMU to the point where the NHC holds (a car: the middle of the rear "
                                     "axle, on the ground), body axes (x forward, y right, z down) [m]: that "
                                     "point's velocity v_b + omega x l is constrained, not the IMU's")
    nhc_correlation_s: Optional[Tuple[Positive, Positive]] = Field(
        None, description="[lateral, vertical] correlation times [s] of the NHC point's lateral and vertical "
                          "vehicle-frame velocity as two first-order Gauss-Markov states (17 or 23 states): the NHC "
                          "then measures v - x = 0 and nhc_sigma_mps / nhc_vertical_sigma_mps are its white part "
                          "(none: no such states, the NHC's violation all white)")
    nhc_gm_sigma_mps: Optional[Tuple[Positive, Positive]] = Field(
        None, description="[lateral, vertical] stationary sigmas [m/s] of those states (required with "
                          "nhc_correlation_s)")
    nhc_rate_sigma_m: Tuple[FiniteNonNegative, FiniteNonNegative] = Field(
        (0.0, 0.0), description="the adaptive NHC: [lateral, vertical] sigma [m/s] per rad/s of yaw rate and of pitch "
                                "rate, added in quadrature to nhc_sigma_mps / nhc_vertical_sigma_mps (the velocity "
                                "omega x l of a point whose arm l is known to this many metres; the rates are the "
                                "constraint interval's mean, bias-corrected, in vehicle axes); [0, 0]: off")
    nhc_accel_sigma_s: FiniteNonNegative = Field(
        0.0, description="the adaptive NHC: vertical sigma [m/s] per m/s^2 of forward acceleration (squat and dive), "
                         "added in quadrature as well; 0: off")
    nhc_innovation_window_s: Optional[Positive] = Field(
        None, description="the NHC's innovation-based adaptive sigma: over about this long [s] (an exponential "
                          "mean), a mean of the innovations beyond sqrt(S / N) adds N mean^2 - S to R (a violation "
                          "correlated over the window as a white sigma at the NHC's rate); none: off")
    mount_misalignment_sigma_deg: Optional[Tuple[Positive, Positive]] = Field(
        None, description="[pitch, yaw] prior 1-sigma [deg] of the residual IMU-to-vehicle mount misalignment as "
                          "two error states (about the vehicle's y and z axes; 2 more states), estimated through "
                          "the NHC (and odometer) while driving: how well the given mounting_deg + "
                          "misalignment_deg is known (none: no such states, the given rotation trusted exactly)")
    mount_misalignment_rw_degprth: NonNegative = Field(
        0.0, description="random walk of those states [deg/sqrt(h)] (0: constants; read with "
                         "mount_misalignment_sigma_deg only)")
    zupt_sigma_mps: Positive = Field(0.02, description="ZUPT 1-sigma [m/s]")
    zupt_before_heading: Literal["observable", "navigation", "all"] = Field(
        "observable", description="what a ZUPT corrects before the heading is known: 'observable' (position, velocity "
                                  "and the accelerometer bias along gravity; the tilt from the static levelling), "
                                  "'navigation' (position and velocity) or 'all' (the Kalman gain on every state: at a "
                                  "long rest the tilt-bias pair walks and the yaw sigma collapses)")
    zaru_sigma_degps: Optional[Union[Positive, Tuple[FinitePositive, FinitePositive, FinitePositive]]] = Field(
        None, description="ZARU 1-sigma [deg/s]: one for every axis, or [x, y, z] (default: the white-noise mean of "
                          "one constraint interval, per axis from gyro_arw_degps_rthz)")
    odometer: bool = Field(False, description="odometer / wheel-speed updates (the IMU source's speed_mps)")
    odometer_sigma_mps: Positive = Field(0.1, description="odometer 1-sigma [m/s]")
    odometer_scale_sigma: Optional[FinitePositive] = Field(
        None, description="the odometer's scale factor (measured = (1 + s) true forward speed: a tyre's "
                          "circumference, 1-3 %) as one more error state, the last, with this prior 1-sigma "
                          "[fraction, 0.02 = 2 %]; needs odometer = true; none: no such state (the filter and its "
                          "numbers as without the key)")
    odometer_scale_rw_rths: FiniteNonNegative = Field(
        0.0, description="that state's random walk [1/sqrt(s)] (0: a constant; needs odometer_scale_sigma)")
    odometer_delay_s: FiniteNonNegative = Field(
        0.0, description="the odometer speed describes the vehicle this long before its row [s] (a speed "
                         "estimated over a window of samples: half the window), predicted from the filter's own "
                         "history of its forward speed (an entry every constraint_interval_s, the corrections "
                         "applied since added); at most 62 constraint intervals (6.2 s at 0.1 s); 0: the current "
                         "speed; not given: 0, or with [imu.odometer] source = 'vibration' read causally "
                         "(vibration_stamp = 'available') the speedometer's own delay, half its window")
    ahrs_aiding: Literal["off", "yaw", "attitude"] = Field(
        "off", description="the IMU's own AHRS as a measurement: its yaw, or roll, pitch and yaw (it also gives "
                           "the first heading)")
    ahrs_interval_s: Positive = Field(1.0, description="time between AHRS measurements [s]")
    ahrs_tilt_sigma_deg: Positive = Field(2.0, description="AHRS roll/pitch 1-sigma [deg]")
    ahrs_yaw_sigma_deg: Positive = Field(3.0, description="AHRS yaw 1-sigma [deg]")
    ahrs_steady_s: NonNegative = Field(
        10.0, description="use the AHRS only after this long of steady driving (no turn, no acceleration), as its "
                          "turn and acceleration artefacts last past them (0: always) [s]")
    ahrs_steady_rate_degps: Positive = Field(
        3.0, description="steady: the rate about the vertical (detector-window mean) below this [deg/s] ...")
    ahrs_steady_acc_mps2: Positive = Field(
        0.5, description="... and the horizontal specific force (detector-window mean, levelled with the filter's "
                         "attitude) below this [m/s^2]")
    heading_speed_mps: NonNegative = Field(
        0.0, description="a GNSS course sets the first heading only above this speed [m/s] (0: any speed above "
                         "the noise, heading_sigmas)")
    heading_sigmas: Positive = Field(
        5.0, description="... and only when its speed is this many times its own sigma (a GNSS velocity's, or "
                         "that of the velocity fitted to the positions): the heading sigma is then at most "
                         "atan(1 / heading_sigmas); a vehicle at rest passes 3 sigmas by chance within 30 s of "
                         "1 Hz fixes in 73 % of runs, 4 in 6 %, 5 in under 0.05 % (with ZUPT on, fixes while the "
                         "stationary detector holds never count)")
    heading_sideslip_deg: Annotated[float, Field(ge=0, le=45, allow_inf_nan=False)] = Field(
        HEADING_SIDESLIP_DEG, description="the first heading from a course (a GNSS velocity's, RMC's or the positions'): "
                                          "the sideslip the course may hold beside the body's heading, added in "
                                          "quadrature to the course's sigma [deg] (a car in a turn; a body not tied to "
                                          "its travel aligns by velocity matching instead)")
    heading_window_s: Positive = Field(
        45.0, description="the course of the positions (fixes without a velocity, or gnss_velocity = false) is "
                          "fitted over at most this long [s] (45: a vehicle at 0.2 m/s with 2 m of noise passes 5 "
                          "sigmas 25 s after moving off when the fit may reach back into the rest before; 30 s of "
                          "motion alone never do)")
    heading_offset_deg: float = Field(0.0, description="yaw of the IMU x axis from the direction of travel [deg] "
                                                      "(the course alignment's)")
    heading_alignment: Optional[Literal["course", "velocity_match"]] = Field(
        None, description="how a GNSS velocity gives the first heading: 'course' (its course minus "
                          "heading_offset_deg: a body tied to its travel) or 'velocity_match' (the "
                          "mechanisation's velocity changes matched to the fixes': any body, its yaw from "
                          "the travel unknown); none: 'course' with nhc, 'velocity_match' without "
                          "(fixes without a velocity always take the course of the positions)")
    fix_sigma_floor_m: Positive = Field(0.05, description="lower bound of the GNSS position sigmas [m]")
    vel_sigma_floor_mps: Positive = Field(0.1, description="lower bound of the GNSS velocity sigmas [m/s]")
    vel_sigma_default_mps: Positive = Field(0.2, description="GNSS velocity 1-sigma when the receiver gives none")
    sigma_horizontal_default_m: Positive = Field(
        4.0, description="GNSS horizontal 1-sigma when neither the receiver nor its quality and HDOP give one [m] "
                         "(the 4 m UERE at HDOP 1)")
    sigma_down_default_m: Positive = Field(3.0, description="GNSS vertical 1-sigma when the receiver gives none [m]")
    gnss_velocity: bool = Field(True, description="use the GNSS velocity (it also gives the initial heading)")
    gate_chi2_prob: Annotated[float, Field(gt=0, lt=1)] = Field(0.999, description="chi-square innovation gate")
    reacquire_after: Annotated[int, Field(ge=0, le=16)] = Field(
        3, description="consistent gate-rejected GNSS fixes after which the filter resets to them (0: never)")
    reacquire_tol_sigma: Positive = Field(4.0, description="their consistency tolerance [combined sigmas]")
    constraint_interval_s: Positive = Field(0.1, description="time between NHC/ZUPT/ZARU/odometer updates [s]")
    static_window: Annotated[int, Field(ge=2, le=1024)] = Field(
        100, description="stationary-detector window [samples]")
    static_acc_std_mps2: Positive = Field(0.2, description="stationary: |f| standard deviation below [m/s^2]")
    static_acc_tol_mps2: Positive = Field(0.3, description="stationary: |f| mean within this of gravity [m/s^2]")
    static_gyro_std_radps: Positive = Field(0.025, description="stationary: |omega| standard deviation below [rad/s]")
    static_gyro_mean_max_radps: Positive = Field(0.05, description="stationary: |omega| mean below [rad/s]")
    static_yaw_rate_tol_degps: Optional[Positive] = Field(
        None, description="stationary: the window-mean rate about the vertical within this of the static run's "
                          "mean [deg/s] (a turn starting under vibration that |omega| does not show); none: no "
                          "such test")
    static_acc_change_tol_mps2: Optional[Positive] = Field(
        None, description="stationary: the window-mean specific force within this of the static run's mean "
                          "[m/s^2] (a move-off in a straight line, which |f| shows only as a^2 / 2g); none: no "
                          "such test")
    static_level_tau_s: Optional[Positive] = Field(
        10.0, description="the levelling before the heading: the static run's specific force, each sample as it "
                          "leaves the detector's window, averaged with this time constant [s] (a bias that wanders "
                          "over a long rest levelled as it is now, a move-off's first samples left out); none or "
                          "inf: the whole run's mean")
    static_gyro_tau_s: Optional[Positive] = Field(
        10.0, description="the static alignment's gyro bias: the static run's rate, each sample as it leaves the "
                          "detector's window, averaged with this time constant [s] (an in-run bias that wanders "
                          "over a long rest taken as it is at the move-off); none or inf: the whole run's mean")
    static_hold_s: Positive = Field(0.5, description="stationary for this long before ZUPT/ZARU [s]")
    static_max_speed_mps: Positive = Field(0.2, description="... and the filter's own speed below this [m/s]")
    jump_factor: Positive = Field(2.0, description="an IMU step longer than this many periods is a time jump")
    smoother_interval_s: Positive = Field(0.25, description="longest time between smoother epochs [s]")
    covariance_interval_s: NonNegative = Field(
        0.0, description="propagate the covariance at the IMU sample nearest this much gathered time (0: every "
                         "sample); it is brought up to date before every update, and the solution rows between "
                         "carry the sigmas of the last propagation [s]")
    reanchor_m: Positive = Field(2000.0, description="move the position offset's origin beyond this [m]")
    init_sigma_pos_min_m: Positive = Field(1.0, description="initial position sigma at least [m] (else the fix's)")
    init_sigma_vel_mps: Positive = Field(1.0, description="initial velocity sigma [m/s]")
    init_sigma_tilt_deg: Positive = Field(5.0, description="initial roll/pitch sigma [deg]")
    init_sigma_yaw_deg: Positive = Field(180.0, description="initial yaw sigma while the heading is unknown [deg]")
    time_offset_sigma_s: Optional[Positive] = Field(
        None, description="the residual IMU time offset (what [imu] time_offset_s still lacks to put the IMU's "
                          "times on the GNSS clock) as one more error state, the last, with this prior 1-sigma [s]: "
                          "the GNSS rows see the INS state at t - tau and the solution is given at the GNSS clock; "
                          "none: no such state (the filter and its numbers as without the key)")
    time_offset_rw_s_rths: NonNegative = Field(
        0.0, description="that state's random walk [s/sqrt(s)] (0: a constant; needs time_offset_sigma_s)")
    time_offset_accel_tau_s: NonNegative = Field(
        0.1, description="the navigation-frame acceleration the GNSS velocity rows carry over the offset is the "
                         "mechanisation's through a first-order low-pass of "
                         "this time constant [s] (a car's vibration is tenths of g per sample, which as a "
                         "regressor shrinks the estimate towards the applied offset; 0: the last step's own)")

    @model_validator(mode="after")
    def _time_offset_state(self):
        if self.time_offset_sigma_s is None and self.time_offset_rw_s_rths != 0.0:
            raise ValueError("time_offset_rw_s_rths is given without time_offset_sigma_s: the time-offset state "
                             "needs its prior sigma (give time_offset_sigma_s, or neither)")
        return self

    @model_validator(mode="after")
    def _scale_factor_figures_need_the_states(self):
        given = [k for k in ("gyro_scale_sigma0", "accel_scale_sigma0", "gyro_scale_rw_rths", "accel_scale_rw_rths")
                 if getattr(self, k) is not None]
        if given and not self.scale_factors:
            raise ValueError("%s: only with scale_factors = true (the figures of the scale-factor states)"
                             % ", ".join(given))
        return self

    @model_validator(mode="after")
    def _odometer_scale_state(self):
        if self.odometer_scale_sigma is None:
            if self.odometer_scale_rw_rths != 0.0:
                raise ValueError("odometer_scale_rw_rths is given without odometer_scale_sigma: the odometer "
                                 "scale-factor state needs its prior sigma (give odometer_scale_sigma, or neither)")
        elif not self.odometer:
            raise ValueError("odometer_scale_sigma needs odometer = true: the odometer scale factor is seen "
                             "through the odometer updates only")
        return self

    @model_validator(mode="after")
    def _small_blocks_need_the_scale_factors(self):
        from hybridnav.core.constants import state_count  # not core.ins15: reading a scenario loads no kernel

        on = {"nhc_correlation_s": self.nhc_correlation_s is not None,
              "mount_misalignment_sigma_deg": self.mount_misalignment_sigma_deg is not None,
              "time_offset_sigma_s": self.time_offset_sigma_s is not None,
              "gyro_coupling_sigma_rad": self.gyro_coupling_sigma_rad is not None,
              "odometer_scale_sigma": self.odometer_scale_sigma is not None}
        try:
            state_count(self.scale_factors, on["nhc_correlation_s"], on["mount_misalignment_sigma_deg"],
                        on["time_offset_sigma_s"], on["odometer_scale_sigma"], on["gyro_coupling_sigma_rad"])
        except ValueError:
            raise ValueError("%s together need scale_factors = true (without the scale factors their states would "
                             "make 21 or more, which the filter reads as the scale factors'): leave one out or set "
                             "scale_factors" % ", ".join(key for key, given in on.items() if given)) from None
        return self

    @model_validator(mode="after")
    def _odometer_delay_within_history(self):
        from hybridnav.core.constants import max_odometer_delay_s

        limit_s = max_odometer_delay_s(self.constraint_interval_s)
        if self.odometer_delay_s > limit_s:
            raise ValueError("odometer_delay_s = %g s reaches further back than the filter's history of its speed: "
                             "at most %g s (%d constraint intervals of constraint_interval_s = %g s; raise that, or "
                             "shorten the delay)" % (self.odometer_delay_s, limit_s,
                                                     round(limit_s / self.constraint_interval_s),
                                                     self.constraint_interval_s))
        return self

    @model_validator(mode="after")
    def _mount_needs_a_vehicle_constraint(self):
        if self.mount_misalignment_sigma_deg is None:
            if self.mount_misalignment_rw_degprth > 0.0:
                raise ValueError("mount_misalignment_rw_degprth is given without mount_misalignment_sigma_deg: the "
                                 "mount states need their prior [pitch, yaw] sigma")
        elif not (self.nhc or self.odometer):
            raise ValueError("mount_misalignment_sigma_deg needs nhc = true or odometer = true: the mount states are "
                             "seen through the vehicle constraints only")
        return self

    @model_validator(mode="after")
    def _nhc_gm_pair(self):
        if (self.nhc_correlation_s is None) != (self.nhc_gm_sigma_mps is None):
            given, missing = (("nhc_correlation_s", "nhc_gm_sigma_mps") if self.nhc_gm_sigma_mps is None
                              else ("nhc_gm_sigma_mps", "nhc_correlation_s"))
            raise ValueError("%s is given without %s: the NHC Gauss-Markov states need both (give [lateral, "
                             "vertical] for each, or neither)" % (given, missing))
        return self

    @model_validator(mode="after")
    def _heading_alignment_default(self):
        # with NHC the body is tied to its travel (the course is its heading); without, it need not be
        if self.heading_alignment is None:
            self.heading_alignment = "course" if self.nhc else "velocity_match"
        return self


class CorrectedSettings(_Strict):
    """``[imu.filter.corrected]``: what the seed's filter's corrected model has and the faithful one
    does not (issue 12): the chi-square gate of the GNSS fixes, the re-acquisition after an outage
    (:func:`hybridnav.core.engine_ahrs9._reacquire`), and its own measurement and process noise
    where it should not be the seed's.  The antenna lever arm is ``[gnss] antenna_lever_arm_b_m``
    minus ``[[imu]] lever_arm_b_m`` (the faithful model takes the IMU at the antenna, as the seed)."""

    gate_chi2_prob: Optional[Annotated[float, Field(gt=0, lt=1)]] = Field(
        0.999, description="chi-square innovation gate of the GNSS fixes (omit or none: no gate)")
    reacquire_after: Annotated[int, Field(ge=0, le=16)] = Field(
        3, description="consistent gate-rejected fixes after which the position resets to them (0: never)")
    reacquire_tol_sigma: Positive = Field(4.0, description="their consistency tolerance [combined sigmas]")
    vcov_m2ps2: Optional[Positive] = Field(
        None, description="R: north/east velocity variance [m^2/s^2] (default: [imu.filter] vcov_m2ps2, the seed's)")
    q_vel_var: Optional[NonNegative] = Field(
        None, description="Q: velocity process variance [m^2/s^2 per 20 ms step] (default: [imu.filter] q_vel_var)")


class FilterSettings(_Strict):
    """``[imu.filter]``: the filters run on one IMU and their settings (THESIS.md section 4).

    ``models`` lists them: ``"faithful"`` and ``"corrected"`` are the seed's 9-state filter on
    the device's AHRS angles (the other keys below), ``"ins15"`` the strapdown INS/GNSS filter on
    the raw rates (``[imu.filter.ins15]``); solutions are ``<imu>-<model>`` (and, smoothing,
    ``<imu>-ins15_smoothed``).  ``kind = "ins15"`` (the older spelling) runs ``ins15`` alone.
    """

    kind: Literal["ahrs9", "ins15"] = Field("ahrs9", description="ins15: the strapdown filter alone (models = "
                                            "['ins15']); ahrs9: the filters of models")
    ins15: Ins15Settings = Field(default_factory=Ins15Settings)
    models: Annotated[List[Literal["faithful", "corrected", "ins15"]], Field(min_length=1)] = Field(
        ["faithful", "corrected"], description="filters on this IMU: faithful, corrected (the seed's), ins15")
    convergence_s: NonNegative = Field(10.0, description="samples discarded while the IMU's AHRS converges")
    levelling: Literal["off", "roll_pitch", "roll"] = "roll_pitch"
    levelling_s: NonNegative = Field(10.0, description="averaging window after convergence (0: no levelling)")
    update_qualities: Literal["thesis", "any_valid"] = Field(
        "any_valid", description="thesis: update only on fix quality 1; any_valid: any valid fix")
    pcov_rad2: Positive = Field((1e-5 * math.pi / 180.0) ** 2, description="R: lat/lon variance [rad^2]")
    vcov_m2ps2: Positive = Field(9.0, description="R: north/east velocity variance [m^2/s^2]")
    vd_var_m2ps2: Positive = Field(0.2, description="R: down velocity variance [m^2/s^2]")
    vd_pseudo_measurement: bool = Field(True, description="measure vD = 0 at fixes without a vertical velocity "
                                                          "(the seed's R)")
    q_vel_var: NonNegative = Field(0.18 ** 2, description="Q: velocity process variance [m^2/s^2 per step]")
    q_bias_var: NonNegative = Field(1e-8, description="Q: bias process variance [m^2/s^4 per step]")
    reanchor_m: Positive = Field(2000.0, description="corrected model: move the offset's origin beyond this [m]")
    corrected: CorrectedSettings = Field(default_factory=CorrectedSettings)
    declination_deg: Union[Literal["wmm"], float, None] = Field(
        "wmm", validate_default=True, description="magnetic declination: 'wmm' (World Magnetic Model) or degrees, east "
        "positive (read as None for 'wmm'); also the ins15 AHRS aiding's")
    calibration: Optional[str] = Field(None, description="six-position accelerometer calibration JSON file")

    @model_validator(mode="before")
    @classmethod
    def _kind_means_models(cls, values):
        # kind = "ins15" without models: the strapdown filter alone (the older spelling)
        if isinstance(values, dict) and values.get("kind") == "ins15":
            if "models" not in values:
                values = dict(values, models=["ins15"])
            elif "ins15" not in values["models"]:
                raise ValueError("kind = 'ins15' but models = %r has no 'ins15' (give models alone: kind is the "
                                 "older spelling of models = ['ins15'])" % (values["models"],))
        return values

    @field_validator("models")
    @classmethod
    def _unique_models(cls, models):
        if len(set(models)) != len(models):
            raise ValueError("each filter model at most once, got %s" % models)
        return models

    @field_validator("declination_deg", mode="before")
    @classmethod
    def _declination(cls, value):
        # "wmm" is stored as None (the pipeline's "from the World Magnetic Model").
        if value == "wmm" or value is None:
            return None
        if (isinstance(value, (int, float)) and not isinstance(value, bool)
                and math.isfinite(value) and -180 <= value <= 180):
            return float(value)
        raise ValueError("expected 'wmm' or a number of degrees in [-180, 180] (east positive)")

    @property
    def ahrs9_models(self):
        return [m for m in self.models if m != "ins15"]


class Odometer(_Strict):
    """``[imu.odometer]``: where the vehicle's forward speed comes from (the ins15 filter uses it with
    ``[imu.filter.ins15] odometer = true``): a generic IMU CSV's ``speed_mps`` column, a file of its
    own (``t_s, speed_mps``, the latest value at or before each IMU sample), or the simulator."""

    source: Optional[Literal["file", "vibration"]] = Field(
        None, description="file: the odometer CSV `file`; vibration: the wheel rotation tracked in the IMU's own "
                          "vibration (sensors/wheel_vibration.py; needs wheel_circumference_m); none: `file` when "
                          "given, else the IMU log's speed column")
    file: Optional[str] = Field(None, description="odometer CSV (t_s, speed_mps); default: the IMU log's speed column")
    max_age_s: Positive = Field(0.2, description="an odometer value older than this at an IMU sample is not used")
    noise_mps: NonNegative = Field(0.05, description="sim: 1-sigma white speed noise [m/s]")
    scale_error: float = Field(0.002, description="sim: scale-factor error of the wheel speed [-]")
    wheel_circumference_m: Optional[Positive] = Field(
        None, description="vibration: the tyre's rolling circumference [m] (speed = wheel rotation rate x it)")
    vibration_window_s: Positive = Field(4.0, description="vibration: the spectrum window [s]")
    vibration_hop_s: Positive = Field(0.5, description="vibration: time between windows (estimates) [s]")
    vibration_min_quality: Annotated[float, Field(ge=0, le=1)] = Field(
        0.95, description="vibration: the least probability of a wheel line (the tracker's) for an estimate")
    vibration_max_sigma_mps: Positive = Field(
        0.5, description="vibration: the largest tracker sigma for an estimate [m/s]")
    vibration_sigma_floor_mps: FiniteNonNegative = Field(
        0.05, description="vibration: added in quadrature to the tracker's posterior deviation [m/s]")
    vibration_min_speed_mps: FinitePositive = Field(3.0, description="vibration: the speed grid's lowest speed [m/s]")
    vibration_max_speed_mps: FinitePositive = Field(40.0, description="vibration: the speed grid's highest speed [m/s]")
    vibration_speed_step_mps: FinitePositive = Field(0.05, description="vibration: the speed grid's step [m/s]")
    vibration_accel_sigma_mps2: FinitePositive = Field(
        1.0, description="vibration: the tracker's random walk, 1-sigma acceleration [m/s^2]")
    vibration_switch_probability: Annotated[float, Field(gt=0, lt=1)] = Field(
        0.02, description="vibration: the probability per window that the line is lost (and that it is found)")
    vibration_temperature: FinitePositive = Field(
        0.5, description="vibration: the emission's temperature, in units of the harmonic sum")
    vibration_null_score: Annotated[float, Field(allow_inf_nan=False)] = Field(
        1.75, description="vibration: the 'no line' level, in units of the harmonic sum")
    vibration_whitening_step: FinitePositive = Field(
        0.04, description="vibration: the background's running-quantile step [ln power per window]")
    vibration_whitening_quantile: Annotated[float, Field(gt=0, lt=1)] = Field(
        0.25, description="vibration: the background's quantile")
    vibration_whitening_warmup: Annotated[int, Field(ge=1)] = Field(
        20, description="vibration: windows of the background's plain-mean start")
    vibration_trend_block_hz: FinitePositive = Field(
        1.0, description="vibration: the blocks of the spectrum's trend over frequency [Hz]")
    vibration_moving_level_gap: Annotated[float, Field(allow_inf_nan=False)] = Field(
        3.0, description="vibration: the road noise's excess over the quietest window for 'moving' [ln power]")
    vibration_band_hz: Tuple[FiniteNonNegative, FiniteNonNegative] = Field(
        (0.5, 45.0), description="vibration: the frequencies of the harmonic sum and the trend (low, high) [Hz]")
    vibration_level_band_hz: Tuple[FiniteNonNegative, FiniteNonNegative] = Field(
        (15.0, 45.0), description="vibration: the road noise's frequencies for the moving gate (low, high) [Hz]")
    vibration_weights: Optional[List[List[FiniteNonNegative]]] = Field(
        None, description="vibration: the harmonic sum's weights, 6 rows (acc_x, acc_y, acc_z, gyro_x, gyro_y, "
                          "gyro_z) of one weight per harmonic 1, 2, ...; none: the drive_0708 order analysis's "
                          "(hybridnav.sensors.wheel_vibration.DEFAULT_WEIGHTS)")
    vibration_max_gap_s: Optional[FinitePositive] = Field(
        None, description="vibration: a longer step between IMU rows starts the windows again [s]; none: 5 periods")
    vibration_nfft: Annotated[int, Field(ge=16)] = Field(
        4096, description="vibration: the FFT length (the window zero-padded to it)")
    vibration_stamp: Literal["available", "centre"] = Field(
        "available", description="vibration: the row an estimate goes on: available (the row that completes its "
                                 "window; causal, the speed half a window old) or centre (the row it describes: "
                                 "the rows held back half a window, the filter reading the IMU that far ahead)")

    @model_validator(mode="after")
    def _one_source(self):
        vibration_keys = sorted(k for k in self.model_fields_set
                                if k.startswith("vibration_") or k == "wheel_circumference_m")
        if self.source == "vibration":
            if self.file is not None:
                raise ValueError("source = 'vibration' and file = %r: exactly one speed source (leave out file, or "
                                 "source = 'file')" % self.file)
            if self.wheel_circumference_m is None:
                raise ValueError("source = 'vibration' needs wheel_circumference_m: the tyre's rolling "
                                 "circumference [m] (e.g. 1.9 for a 205/55 R16)")
            if "max_age_s" in self.model_fields_set:
                raise ValueError("max_age_s is for a file or column odometer: each vibration estimate is used "
                                 "once, at the first constraint update after its window")
            if self.vibration_hop_s > self.vibration_window_s:
                raise ValueError("vibration_hop_s = %g s is longer than vibration_window_s = %g s: expected "
                                 "windows that overlap or touch" % (self.vibration_hop_s, self.vibration_window_s))
        else:
            if vibration_keys:
                raise ValueError("%s: only with source = 'vibration'" % ", ".join(vibration_keys))
            if self.source == "file" and self.file is None:
                raise ValueError("source = 'file' needs file: the odometer CSV (t_s, speed_mps)")
        return self


#: The ``[imu.vibration]`` keys of the wheel lines (:class:`hybridnav.sim.vibration.VibrationModel`'s own names).
WHEEL_LINE_KEYS = ("wheel_circumference_m", "wheel_line_cn0_dbhz", "wheel_line_fluctuation_db", "wheel_line_tau_s",
                   "wheel_line_speed_jitter", "wheel_line_jitter_tau_s", "wheel_line_full_speed_mps",
                   "wheel_line_fall_db_per_decade")


class Vibration(_Strict):
    """``[imu.vibration]``: the shaking a simulated IMU feels on its vehicle (:mod:`hybridnav.sim.vibration`):
    per vehicle axis x, y, z, 1-sigma per sample, at rest (idle) and at ``full_speed_mps`` and above
    (moving), linear between; a ``profile``'s figures, each overridden by the key given."""

    profile: Literal["none", "car_roof", "car_roof_wheels"] = Field(
        "none", description="none: no vibration; car_roof: measured on the real car drive's roof IMU "
                            "(benchmarks/drive_vibration.py); car_roof_wheels: car_roof with the drive's wheel "
                            "lines (benchmarks/drive_wheel_lines.py), which [imu.odometer] source = 'vibration' reads")
    accel_idle_mps2: Optional[Vector3] = Field(None, description="the accelerometer's at rest [m/s^2] (the profile's)")
    accel_moving_mps2: Optional[Vector3] = Field(None, description="... moving [m/s^2] (the profile's)")
    gyro_idle_degps: Optional[Vector3] = Field(None, description="the gyro's at rest [deg/s] (the profile's)")
    gyro_moving_degps: Optional[Vector3] = Field(None, description="... moving [deg/s] (the profile's)")
    full_speed_mps: Optional[FinitePositive] = Field(
        None, description="the speed from which the moving figures hold [m/s] (the profile's)")
    wheel_circumference_m: Optional[FinitePositive] = Field(
        None, description="the wheel lines: the simulated tyre's rolling circumference [m] (the profile's; with "
                          "car_roof, giving it turns them on at the drive's C/N0, without level or frequency "
                          "wander unless given)")
    wheel_line_cn0_dbhz: Optional[List[List[Annotated[float, Field(allow_inf_nan=False)]]]] = Field(
        None, description="the wheel lines' C/N0 against the shaking's density [dB-Hz]: 6 rows (acc_x, acc_y, "
                          "acc_z, gyro_x, gyro_y, gyro_z) of one figure per harmonic 1, 2, ... (the profile's, or "
                          "the drive's: hybridnav.sim.vibration.CAR_ROOF_WHEEL_LINES_CN0_DBHZ)")
    wheel_line_fluctuation_db: Optional[FiniteNonNegative] = Field(
        None, description="the lines' common level wander, 1-sigma [dB] (the profile's; 0 without one)")
    wheel_line_tau_s: Optional[FinitePositive] = Field(
        None, description="... its correlation time [s] (the profile's; 5 without one)")
    wheel_line_speed_jitter: Optional[FiniteNonNegative] = Field(
        None, description="the lines' frequency wander about h v / C, 1-sigma fraction of it (the profile's; 0 "
                          "without one)")
    wheel_line_jitter_tau_s: Optional[FinitePositive] = Field(
        None, description="... its correlation time [s] (the profile's; 1.5 without one)")
    wheel_line_full_speed_mps: Optional[FinitePositive] = Field(
        None, description="the lines are at their C/N0 above this speed [m/s] (the profile's; 5 without one)")
    wheel_line_fall_db_per_decade: Optional[FiniteNonNegative] = Field(
        None, description="... and fall by this much per decade of speed below it [dB] (the profile's; 0 without "
                          "one: the same level at every speed)")

    @model_validator(mode="after")
    def _valid(self):
        self.model()
        return self

    @property
    def has_wheel_lines(self):
        """The simulated IMU's vibration carries the wheel lines (the vibration speedometer's signal)."""
        return self.model().has_wheel_lines

    def model(self):
        """The :class:`hybridnav.sim.vibration.VibrationModel` these keys give (ValueError naming the key)."""
        from hybridnav.core.constants import degps_to_radps
        from hybridnav.sim.vibration import PROFILES, VibrationError, VibrationModel

        base = PROFILES[self.profile]
        values = {key: getattr(base, key) for key in VibrationModel.VECTORS + ("full_speed_mps",) + WHEEL_LINE_KEYS}
        for key in ("accel_idle_mps2", "accel_moving_mps2", "full_speed_mps") + WHEEL_LINE_KEYS:
            if getattr(self, key) is not None:
                values[key] = getattr(self, key)
        for key in ("gyro_idle", "gyro_moving"):
            given = getattr(self, key + "_degps")
            if given is not None:
                if not all(math.isfinite(v) and v >= 0.0 for v in given):
                    raise ValueError("%s_degps: expected three finite numbers >= 0 (x, y, z), got %r" % (key, given))
                values[key + "_radps"] = tuple(degps_to_radps(v) for v in given)
        try:
            return VibrationModel(**values)
        except VibrationError as exc:
            raise ValueError(str(exc)) from None


class DataQuality(_Strict):
    """``[imu.data_quality]``: what a run does with the IMU samples a log should not have
    (:mod:`hybridnav.runner.quality`, applied to every IMU source before the filters).  Each rule's
    action: ``drop`` the sample, ``bridge`` (a gap: keep going, the filters propagate across it;
    counted and warned about), ``split`` (a gap: the IMU's filters start again after it, as at the
    start of a log; counted and warned about), ``flag`` (a stale sample: kept, marked, not used as a measurement),
    ``stop`` (refuse the log, naming the line)."""

    max_gap_periods: Annotated[float, Field(gt=1)] = Field(
        10.0, description="a step longer than this many sample periods (1 / rate_hz) is a gap")
    gap_action: Literal["bridge", "split", "stop"] = Field(
        "bridge", description="a gap: bridge (the filters propagate across it; counted, warned), split (the "
                              "IMU's filters start again after it, as at the start of the log; counted, warned) "
                              "or stop")
    time_backward_action: Literal["drop", "stop"] = Field(
        "drop", description="a sample not later than the previous one kept: drop it or stop")
    time_outlier_action: Literal["drop", "stop"] = Field(
        "drop", description="a lone timestamp ahead of the clock (the samples after it come back): drop it or stop")
    outlier_lookahead: Annotated[int, Field(ge=1, le=64)] = Field(
        8, description="samples looked at after a jump ahead: if most are earlier than it, it is a lone outlier")
    nonfinite_action: Literal["drop", "stop"] = Field(
        "drop", description="a non-finite (or empty) time, rate, specific force or used AHRS angle: drop or stop")
    accel_range_mps2: Positive = Field(
        160.0, description="a specific-force component beyond +/- this is out of range [m/s^2] (16 g: 157)")
    gyro_range_dps: Positive = Field(2000.0, description="a rate component beyond +/- this is out of range [deg/s]")
    out_of_range_action: Literal["drop", "stop"] = Field("drop", description="an out-of-range sample: drop or stop")
    stale_action: Literal["flag", "drop", "stop"] = Field(
        "flag", description="a stale sample (its six values repeat the previous sample's): flag (kept, not a "
                            "measurement: the next fresh sample spans it), drop or stop")
    warn_fraction: Annotated[float, Field(ge=0, le=1)] = Field(
        0.001, description="a run warns (exit 3) when the samples dropped exceed this fraction of an IMU's rows")


class Imu(_Strict):
    """``[[imu]]``: one IMU, simulated (``preset``) or from a log (``file``: a generic IMU CSV, a raw
    CSV with its TIMETAG, or a ROS bag)."""

    name: Name = Field(description="lower-case letters, digits, '_'; solutions are named <name>-<model>")
    preset: Optional[Literal["mti", "inemo", "consumer", "tactical"]] = Field(
        None, description="simulated error model")
    file: Optional[str] = Field(None, description="generic IMU CSV (docs/formats.md), raw CSV + TIMETAG, or ROS bag")
    rate_hz: Optional[Positive] = Field(
        None, description="sampling rate (simulated: 50 by default; a log: its median step when left out)")
    euler_convention: Literal["ned", "nwu", "enu"] = Field(
        "ned", description="the device's AHRS Euler convention: ZYX angles against NED (body FRD), NWU or ENU "
        "(body forward-left-up; ENU is the Xsens MTi default, its yaw counted from east)")
    format: Literal["generic", "raw_timetag", "rosbag"] = Field(
        "generic", description="generic: the generic IMU CSV (docs/formats.md); raw_timetag: a raw 7-column "
                               "CSV (ax, ay, az [g], gx, gy, gz [deg/s], t [ms]) with an RTKLIB TIMETAG file; "
                               "rosbag: a ROS 1 .bag or ROS 2 bag (sensor_msgs/Imu on `topic`)")
    tag_file: Optional[str] = Field(None, description="raw_timetag: the TIMETAG file (default: file + '.tag')")
    topic: Optional[str] = Field(None, description="rosbag: the sensor_msgs/Imu topic")
    columns: Dict[str, str] = Field(
        default_factory=dict, description="generic CSV: the file's header name of each canonical column, e.g. "
        "{t_s = 'time', acc_x_mps2 = 'ax'}")
    units: Dict[str, str] = Field(
        default_factory=dict, description="generic CSV: units of mapped columns: time s|ms|us, acc mps2|g, "
        "gyro radps|degps, mag ut|gauss|nt, angles rad|deg, speed mps|kmph")
    ahrs: Literal["auto", "device", "computed"] = Field(
        "auto", description="where the seed's filter gets its Euler angles: the device's AHRS output, or our AHRS "
                            "(the simulator's Mahony filter) computed from the raw rates; auto: the device's when "
                            "the source has them")
    ahrs_kp_radps: Positive = Field(1.0, description="computed AHRS: proportional gain [rad/s]")
    ahrs_ki_radps2: NonNegative = Field(0.01, description="computed AHRS: integral gain [rad/s^2]")
    mounting_deg: Vector3 = Field(
        (0.0, 0.0, 0.0), description="IMU orientation roll, pitch, yaw [deg], ZYX: the attitude of "
        "the vehicle axes (forward-right-down) relative to the IMU axes (rotate the IMU axes by yaw about z, "
        "then pitch about the new y, then roll about the new x); v_vehicle = C(roll, pitch, yaw)^T v_imu")
    misalignment_deg: Vector3 = Field(
        (0.0, 0.0, 0.0), description="body misalignment [deg], added angle by angle to mounting_deg "
                                     "(the GNSS_IMU convention)")
    time_offset_s: Union[float, Literal["estimate"]] = Field(
        0.0, description="added to the IMU times (log time alignment); 'estimate' (raw_timetag): estimated "
                         "from yaw rate vs GNSS course rate and reported in run.json")
    lever_arm_b_m: Vector3 = Field(
        (0.0, 0.0, 0.0), description="IMU position from the vehicle reference point, body FRD [m]")
    odometer: Odometer = Field(default_factory=Odometer)
    vibration: Vibration = Field(default_factory=Vibration)
    data_quality: DataQuality = Field(default_factory=DataQuality)
    filter: FilterSettings = Field(default_factory=FilterSettings)

    source: Optional[Literal["serial", "tcp"]] = Field(
        None, description="a live device (read by `hybridnav live`): a serial port, or TCP (port = 'host:port'); "
                          "absent: preset or file")
    port: Optional[str] = Field(None, description="device: the serial port (/dev/ttyUSB0, COM3) or host:port for tcp "
                                                  "(not opened by `scenario check`)")
    baud: Optional[Annotated[int, Field(gt=0)]] = Field(
        None, description="serial device: baud rate (115200 when left out); simulated: printed by simulate-devices")
    protocol: Optional[Literal["xsens", "inemo", "vectornav", "line"]] = Field(
        None, description="device: what it sends (xsens MTData2, inemo frames, vectornav VNYMR, line: the "
                          "hobby-IMU line protocol); simulated: what simulate-devices sends (default by preset: "
                          "mti xsens, inemo inemo, others vectornav)")
    enabled: bool = Field(True, description="device: false leaves it out (not opened, no solutions)")
    start_streaming: bool = Field(
        True, description="device: send the protocol's commands to start streaming (inemo: Connect, "
                          "Set_Output_Mode, Start_Acquisition; xsens: GoToMeasurement); false: it streams on "
                          "power-up")

    @field_validator("columns", "units")
    @classmethod
    def _mapping(cls, value, info):
        """The reader's own rules for the column mapping and the units (:mod:`hybridnav.sensors.imu_units`)."""
        try:
            check_imu_mapping(**{info.field_name: value})
        except ValueError as exc:
            text = str(exc)
            raise ValueError(text[len(info.field_name) + 2:] if text.startswith(info.field_name + ": ") else text)
        return value

    @model_validator(mode="after")
    def _preset_or_file(self):
        if sum(v is not None for v in (self.preset, self.file, self.source)) != 1:
            raise ValueError("give exactly one of preset (simulated: %s), file (an IMU log) and source (a live "
                             "device: %s)" % (" | ".join(IMU_PRESETS), " | ".join(DEVICE_SOURCES)))
        self._device_keys()
        if self.format == "raw_timetag" and self.file is None:
            raise ValueError("format = 'raw_timetag' needs file = '<raw IMU CSV>'")
        if self.format == "rosbag" and (self.file is None or self.topic is None):
            raise ValueError("format = 'rosbag' needs file = '<bag>' and topic = '<sensor_msgs/Imu topic>'")
        if self.format != "raw_timetag" and self.tag_file is not None:
            raise ValueError("tag_file is only for format = 'raw_timetag'")
        if self.format != "raw_timetag" and self.time_offset_s == "estimate":
            raise ValueError("time_offset_s = 'estimate' is only for format = 'raw_timetag' (a number here)")
        if self.format != "generic" and (self.columns or self.units):
            raise ValueError("columns and units are for format = 'generic' (a generic IMU CSV)")
        if self.preset is not None and (any(self.mounting_deg) or any(self.misalignment_deg)
                                        or self.time_offset_s != 0.0):
            raise ValueError("a simulated IMU (preset) is aligned with the vehicle and on the GNSS clock: "
                             "mounting_deg, misalignment_deg and time_offset_s are for IMU logs (write the logs with "
                             "`hybridnav sim` and rotate or shift them to try these)")
        if self.preset is None and self.vibration.model_fields_set:
            raise ValueError("vibration: the shaking of a simulated IMU (preset); an IMU log or a device has its own")
        if self.format == "raw_timetag" and self.ahrs == "device":
            raise ValueError("ahrs = 'device': a raw log has no AHRS angles (use 'computed' or 'auto')")
        return self

    def _device_keys(self):
        """The rules of the device keys (source, port, baud, protocol, enabled, start_streaming)."""
        if self.source is None:
            where = "simulated (preset)" if self.preset is not None else "an IMU log (file)"
            extra = [k for k in ("port", "enabled", "start_streaming") if k in self.model_fields_set]
            if self.file is not None:
                extra += [k for k in ("baud", "protocol") if k in self.model_fields_set]
            if extra:
                raise ValueError("%s: for a live device (source = 'serial' | 'tcp'), not %s"
                                 % (", ".join(extra), where))
            return  # a simulated IMU's protocol is checked by simulate-devices (hybridnav.live.device_sim)
        if self.port is None:
            raise ValueError("source = %r needs port = %s" % (
                self.source, "'/dev/ttyUSB0' (the serial port)" if self.source == "serial" else "'host:port'"))
        if self.source == "tcp":
            check_host_port(self.port)
            if self.baud is not None:
                raise ValueError("baud is for source = 'serial' (a TCP device has none)")
        if self.protocol is None:
            raise ValueError("a device (source = %r) needs protocol = %s" % (self.source, " | ".join(IMU_PROTOCOLS)))
        if self.protocol == "inemo" and self.rate_hz is not None:
            # imported here: the protocol modules load the rotation kernels, which must wait for the
            # command line's choice of compiled or interpreted (cli._choose_jit)
            from hybridnav.sensors.protocols.inemo import OUTPUT_RATES_HZ

            if self.rate_hz not in OUTPUT_RATES_HZ:
                raise ValueError("protocol 'inemo': rate_hz %r is not an iNEMO output rate (%s)"
                                 % (self.rate_hz, ", ".join("%g" % r for r in OUTPUT_RATES_HZ)))
        if self.format != "generic":
            raise ValueError("format is for IMU logs (file), not for a device (source = %r)" % self.source)

    @property
    def device_protocol(self):
        """The protocol the IMU speaks as a device or on simulate-devices (``protocol``, else its preset's)."""
        if self.protocol is not None:
            return self.protocol
        return PRESET_PROTOCOLS.get(self.preset)

    @property
    def device_baud(self):
        """The baud rate of a serial device or of simulate-devices' pty (115200 when not given)."""
        return 115200 if self.baud is None else self.baud

    @property
    def nominal_rate_hz(self):
        """The rate the simulator uses (50 Hz when not given)."""
        return 50.0 if self.rate_hz is None else self.rate_hz

    def solution_names(self):
        names = [solution_name(self.name, model) for model in self.filter.models]
        if "ins15" in self.filter.models and self.filter.ins15.smooth:
            names.append(solution_name(self.name, "ins15_smoothed"))
        return names


# --------------------------------------------------------------------------------------------
# [gnss], [[outage]], [[event]], [evaluation], [output]
# --------------------------------------------------------------------------------------------


class Gnss(_Strict):
    """``[gnss]``: simulated receiver or a log (NMEA or generic GNSS CSV, by extension)."""

    source: Literal["sim", "file", "serial", "tcp"] = Field(
        "sim", description="sim (the simulated receiver), file (a log), serial or tcp (a live receiver, read by "
                           "`hybridnav live`)")
    file: Optional[str] = Field(None, description="when source = 'file': .nmea/.log/.txt/.ubx (NMEA), .csv, "
                                              ".pos (RTKLIB solution, GPST converted to UTC) or a ROS bag "
                                              "(.bag, .db3, .mcap, or a ROS 2 bag folder: `topic`)")
    rate_hz: Positive = Field(1.0, description="fix rate")
    latency_s: NonNegative = Field(0.5, description="sim: how late the receiver stamps its fixes")
    gnss_delay_s: NonNegative = Field(
        0.0, description="pipeline: how far this source's stamps lag the measurement (0 for time-tagged logs; "
                         "the seed's receiver: 0.5)")
    hcov_m2: Positive = Field(4.0, description="R: height variance [m^2], shared by all filters (as the seed)")
    noise_h_m: NonNegative = Field(1.0, description="sim: 1-sigma horizontal white position noise per axis")
    noise_v_m: NonNegative = Field(2.0, description="sim: 1-sigma vertical white position noise")
    gm_sigma_horizontal_m: NonNegative = Field(0.0, description="sim: 1-sigma Gauss-Markov horizontal error")
    gm_sigma_vertical_m: NonNegative = Field(0.0, description="sim: 1-sigma Gauss-Markov vertical error")
    gm_tau_s: Positive = Field(60.0, description="sim: Gauss-Markov correlation time")
    random_walk_m_rts: NonNegative = Field(0.0, description="sim: position random walk [m/sqrt(s)]")
    sigma_velocity_mps: NonNegative = Field(0.1, description="sim: 1-sigma velocity noise per axis")
    geoid_sep_m: float = Field(0.0, description="sim: geoid separation written in GGA")
    fix_quality: Annotated[int, Field(ge=1, le=8)] = Field(1, description="sim: GGA quality of the fixes")
    num_sats: Annotated[int, Field(ge=0, le=99)] = Field(8, description="sim: satellites written in GGA")
    hdop: NonNegative = Field(1.0, description="sim: HDOP written in GGA")
    talker: Annotated[str, Field(pattern=r"^[A-Z]{2}$")] = Field("GP", description="sim: NMEA talker id")
    antenna_lever_arm_b_m: Vector3 = Field(
        (0.0, 0.0, 0.0), description="antenna position from the vehicle reference point, body FRD [m]")

    topic: Optional[str] = Field(None, description="ROS bag: the sensor_msgs/NavSatFix topic")
    velocity_topic: Optional[str] = Field(None, description="ROS bag: a geometry_msgs/TwistStamped topic of the "
                                                            "GNSS velocity")
    velocity_frame: Literal["enu", "ned"] = Field("enu", description="ROS bag: the velocity topic's frame")
    late_fix_history_s: NonNegative = Field(
        2.0, description="pipeline: how long each filter keeps its history to apply a fix that arrives after its "
                         "measurement time (live sources)")
    port: Optional[str] = Field(None, description="serial or tcp: the serial port (/dev/ttyACM0) or host:port (not "
                                                  "opened by `scenario check`)")
    baud: Optional[Annotated[int, Field(gt=0)]] = Field(
        None, description="serial: baud rate (9600 when left out); sim: printed by simulate-devices")
    protocol: Literal["nmea", "ubx"] = Field("nmea", description="serial, tcp or sim: NMEA 0183 text or u-blox UBX "
                                                                 "(simulate-devices sends NMEA)")
    enabled: bool = Field(True, description="serial or tcp: false runs without the receiver (dead reckoning)")

    @model_validator(mode="after")
    def _file_for_file_source(self):
        device = self.source in DEVICE_SOURCES
        if device and self.port is None:
            raise ValueError("source = %r needs port = %s" % (
                self.source, "'/dev/ttyACM0' (the serial port)" if self.source == "serial" else "'host:port'"))
        if not device and self.port is not None:
            raise ValueError("port is for source = 'serial' | 'tcp' (source is %r)" % self.source)
        if not device and "enabled" in self.model_fields_set:
            raise ValueError("enabled is for source = 'serial' | 'tcp' (source is %r)" % self.source)
        if self.source == "tcp":
            check_host_port(self.port)
        if self.baud is not None and self.source in ("tcp", "file"):
            raise ValueError("baud is for source = 'serial' (or 'sim': simulate-devices); source is %r" % self.source)
        if self.source == "file" and "protocol" in self.model_fields_set:
            raise ValueError("protocol is for a receiver (source = 'serial' | 'tcp' | 'sim'); a file's format "
                             "comes from its extension")
        if self.source == "file" and self.file is None:
            raise ValueError("source = 'file' needs file = '<NMEA log, GNSS CSV, RTKLIB .pos or ROS bag>'")
        if self.source != "file" and self.file is not None:
            raise ValueError("file is only for source = 'file' (source is %r)" % self.source)
        if self.file is not None and self.file_kind is None:
            raise ValueError("file %r: expected a .csv (GNSS CSV), .pos (RTKLIB solution), %s (NMEA) or %s (ROS "
                             "bag) extension" % (self.file, "/".join(NMEA_SUFFIXES), "/".join(ROSBAG_SUFFIXES)))
        if self.file_kind == "rosbag" and self.topic is None:
            raise ValueError("a ROS bag needs topic = '<sensor_msgs/NavSatFix topic>'")
        return self

    @property
    def device_baud(self):
        """The baud rate of a serial receiver or of simulate-devices' pty (9600 when not given)."""
        return 9600 if self.baud is None else self.baud

    def sim_model_values(self):
        """Keyword values for the simulator's GNSS error model (``hybridnav.sim.gnss.GnssErrorModel``).

        Outages are not among them: scenario outages withhold updates from the filters (the
        receiver keeps producing fixes, which the evaluation may use as its reference).
        """
        return {
            "rate_hz": self.rate_hz, "sigma_horizontal_m": self.noise_h_m, "sigma_vertical_m": self.noise_v_m,
            "gm_sigma_horizontal_m": self.gm_sigma_horizontal_m, "gm_sigma_vertical_m": self.gm_sigma_vertical_m,
            "gm_tau_s": self.gm_tau_s, "random_walk_m_rts": self.random_walk_m_rts,
            "sigma_velocity_mps": self.sigma_velocity_mps, "latency_s": self.latency_s,
            "fix_quality": self.fix_quality, "num_sats": self.num_sats, "hdop": self.hdop,
            "geoid_sep_m": self.geoid_sep_m, "talker": self.talker,
        }

    @property
    def file_kind(self):
        """'nmea', 'csv', 'pos' (RTKLIB), 'rosbag' or None (no file or an unknown extension); a name
        without an extension with a ``topic`` is a ROS 2 bag folder."""
        if self.file is None:
            return None
        suffix = Path(self.file).suffix.lower()
        if suffix == ".pos":
            return "pos"
        if suffix in ROSBAG_SUFFIXES or (suffix == "" and self.topic is not None):
            return "rosbag"
        return "csv" if suffix == ".csv" else "nmea" if suffix in NMEA_SUFFIXES else None


class Outage(_Strict):
    """``[[outage]]``: GNSS updates withheld (dead reckoning) in [start_s, end_s) from the run start."""

    start_s: NonNegative
    end_s: Positive

    @model_validator(mode="after")
    def _ordered(self):
        if self.end_s <= self.start_s:
            raise ValueError("end_s (%r) must be greater than start_s (%r)" % (self.end_s, self.start_s))
        return self


class OutageSchedule(_Strict):
    """``[outage_schedule]``: periodic GNSS outages placed on the GNSS log's own epochs (at run time).

    The first starts ``first_start_after_first_epoch_s`` after the first GNSS epoch, then one
    every ``period_s``, each ``length_s`` long; none ends later than ``end_margin_s`` before the
    last epoch.  Added to the ``[[outage]]`` windows (which must not overlap them).
    """

    first_start_after_first_epoch_s: NonNegative
    period_s: Positive
    length_s: Positive
    end_margin_s: NonNegative = 0.0

    @model_validator(mode="after")
    def _fits(self):
        if self.length_s > self.period_s:
            raise ValueError("length_s (%r) must not exceed period_s (%r): outages would overlap"
                             % (self.length_s, self.period_s))
        return self


class Event(_Strict):
    """``[[event]]``: a scheduled switch at ``t_s`` seconds from the run start."""

    t_s: NonNegative
    action: Literal["updates_off", "updates_on", "force_fix_on", "force_fix_off"]
    imu: Optional[str] = Field(None, description="one IMU's filters only (default: all)")


class Evaluation(_Strict):
    """``[evaluation]``: checkpoints into each outage and the reference."""

    checkpoints_s: List[Positive] = [10.0, 20.0, 30.0]
    reference: str = Field("sim", description="'sim' (the simulator's truth), 'gnss', 'gnss_rtk_fixed' (only "
                                              "the RTK-fixed fixes), or a reference CSV path")
    gnss_gap_s: NonNegative = Field(3.0, description="a span of the GNSS log without a usable fix (a position "
                                    "with fix quality > 0) longer than this [s] is a dead-reckoning window "
                                    "('gnss gap') like a scheduled outage; 0: none")

    @field_validator("checkpoints_s")
    @classmethod
    def _increasing(cls, values):
        if any(b <= a for a, b in zip(values, values[1:])):
            raise ValueError("checkpoints must increase strictly, got %s" % values)
        return values

    @property
    def reference_kind(self):
        """'sim', 'gnss', 'gnss_rtk_fixed' or 'file'."""
        return self.reference if self.reference in ("sim", "gnss", "gnss_rtk_fixed") else "file"


class Output(_Strict):
    """``[output]``: what the run folder receives."""

    solutions: bool = Field(True, description="write solution_<imu>-<model>.csv files")
    metrics: bool = Field(True, description="write metrics.json")
    dir: Optional[str] = Field(None, description="run folder (default: chosen by the command line)")
    exports: List[Literal["gpx", "kml", "geojson", "tsv", "geojson-points"]] = Field(
        [], description="exports `hybridnav run` writes into the run folder after the run "
        "(the same files as `hybridnav export RUN_DIR --format ...`; needs the 'report' extra)")
    report: bool = Field(False, description="also build the report (report/report.html, PNG figures, "
                         "map.html) after the run, as `hybridnav report RUN_DIR`")
    compress: bool = Field(False, description="gzip the full-rate files: solution_<name>.csv.gz, "
                           "imu_<name>.csv.gz, reference.csv.gz (about 2.8x smaller; every hybridnav "
                           "command, pandas and zcat read them)")


class NmeaOut(_Strict):
    """``[nmea_out]``: one solution served as NMEA 0183 (RMC + GGA + VTG) while a run goes
    (:mod:`hybridnav.live.nmea_out`; docs/formats.md, "NMEA out")."""

    solution: str = Field(..., description="the solution served, <imu>-<model> (an existing solution)")
    rate_hz: Positive = Field(5.0, description="epochs per second of solution time (UTC epochs on the rate grid)")
    tcp: Optional[str] = Field(None, description="\"host:port\" of the TCP server (port 0: any free port)")
    serial: Optional[str] = Field(None, description="serial port or pseudo-terminal to write (\"/dev/pts/7\")")
    baud: Annotated[int, Field(gt=0)] = Field(4800, description="serial baud rate (a pty ignores it)")
    vtg: bool = Field(True, description="send VTG after RMC and GGA")
    dead_reckoning_after_s: Positive = Field(
        2.0, description="no GNSS update for longer than this: GGA quality 6, RMC/VTG mode E")
    queue_epochs: Annotated[int, Field(gt=0)] = Field(
        50, description="epochs queued per client / port before new ones are dropped (counted)")

    @field_validator("tcp")
    @classmethod
    def _host_port(cls, value):
        if value is None:
            return value
        host, sep, port = value.rpartition(":")
        if not sep or not host or not port.isdigit() or int(port) > 65535:
            raise ValueError("%r: expected \"host:port\" with a port 0-65535, e.g. \"127.0.0.1:10110\"" % value)
        return value

    @model_validator(mode="after")
    def _somewhere(self):
        if self.tcp is None and self.serial is None:
            raise ValueError("give tcp = \"host:port\" and/or serial = \"/dev/...\": the output needs a transport")
        return self

    @property
    def tcp_address(self):
        """``(host, port)`` of :attr:`tcp` (None when not set)."""
        if self.tcp is None:
            return None
        host, _sep, port = self.tcp.rpartition(":")
        return host.strip("[]"), int(port)


# --------------------------------------------------------------------------------------------
# The whole scenario
# --------------------------------------------------------------------------------------------


class Scenario(_Strict):
    """A whole run.  TOML tables ``[[imu]]``, ``[[outage]]``, ``[[event]]`` are ``imus``, ``outages``,
    ``events`` here."""

    run: Run
    trajectory: Optional[Trajectory] = None
    imus: Annotated[List[Imu], Field(alias="imu", min_length=1)]
    gnss: Gnss = Field(default_factory=Gnss)
    outages: List[Outage] = Field(default_factory=list, alias="outage")
    outage_schedule: Optional[OutageSchedule] = None
    events: List[Event] = Field(default_factory=list, alias="event")
    evaluation: Evaluation = Field(default_factory=Evaluation)
    output: Output = Field(default_factory=Output)
    nmea_out: Optional[NmeaOut] = None

    _path: Optional[Path] = PrivateAttr(None)
    _base_dir: Optional[Path] = PrivateAttr(None)

    @model_validator(mode="after")
    def _consistent(self):
        problems = []
        names = [imu.name for imu in self.imus]
        for i, imu in enumerate(self.imus):
            if names.index(imu.name) != i:
                problems.append("imu[%d].name: %r is already the name of imu[%d]" % (i, imu.name, names.index(imu.name)))
            if imu.preset is not None and self.trajectory is None:
                problems.append("imu[%d].preset: a simulated IMU needs a [trajectory] table" % i)
            if imu.file is not None and self.trajectory is not None:
                problems.append("imu[%d].file: with a [trajectory] every IMU is simulated (use preset)" % i)
            if imu.preset is not None and self.trajectory is not None:
                ratio = self.trajectory.rate_hz / imu.nominal_rate_hz
                if abs(ratio - round(ratio)) > 1e-9 * ratio:
                    problems.append("imu[%d].rate_hz: %r must divide trajectory.rate_hz (%r): the simulator "
                                    "samples the truth" % (i, imu.nominal_rate_hz, self.trajectory.rate_hz))
            if imu.odometer.file is not None and imu.preset is not None:
                problems.append("imu[%d].odometer.file: a simulated IMU's odometer is simulated" % i)
            if imu.odometer.source == "vibration" and imu.preset is not None and not imu.vibration.has_wheel_lines:
                problems.append("imu[%d].odometer.source: 'vibration' reads the wheel lines in the IMU's vibration, "
                                "and this simulated IMU has none: [imu.vibration] profile = 'car_roof_wheels' (or a "
                                "profile with wheel_circumference_m) gives them; without, its odometer is simulated "
                                "(leave out source)" % i)
            if imu.odometer.source == "vibration" and imu.source is not None:
                problems.append("imu[%d].odometer.source: 'vibration' reads an IMU log; a live device's samples "
                                "(source = %r) carry no odometer" % (i, imu.source))
        device_imus = [i for i, imu in enumerate(self.imus) if imu.source is not None]
        gnss_device = self.gnss.source in DEVICE_SOURCES
        if device_imus:
            for i, imu in enumerate(self.imus):
                if imu.source is None:
                    problems.append("imu[%d]: imu[%d] is a live device (source = %r): every IMU of a device "
                                    "scenario is one (source = 'serial' | 'tcp')" % (i, device_imus[0],
                                                                                 self.imus[device_imus[0]].source))
            if not any(self.imus[i].enabled for i in device_imus):
                problems.append("imu: every device has enabled = false: enable at least one")
            if not gnss_device:
                problems.append("gnss.source: %r in a device scenario (its IMUs are live): expected 'serial' | "
                                "'tcp'" % self.gnss.source)
            if self.trajectory is not None:
                problems.append("trajectory: a device scenario reads live devices: no [trajectory] (simulated "
                                "IMUs use preset)")
        elif gnss_device:
            problems.append("gnss.source: %r (a live receiver) needs live IMUs too (source = 'serial' | 'tcp' in "
                            "every [[imu]])" % self.gnss.source)
        if self.gnss.source == "sim" and self.trajectory is None:
            problems.append("gnss.source: 'sim' needs a [trajectory] table (or use source = 'file')")
        if self.evaluation.reference == "sim" and self.trajectory is None and not self.devices:
            problems.append("evaluation.reference: 'sim' needs a [trajectory] table ('gnss' or a reference CSV)")
        for k in range(1, len(self.outages)):
            if self.outages[k].start_s < self.outages[k - 1].end_s:
                problems.append("outage[%d].start_s: %r is before the end of outage[%d] (%r): outages must be "
                                "in time order and not overlap"
                                % (k, self.outages[k].start_s, k - 1, self.outages[k - 1].end_s))
        for k, event in enumerate(self.events):
            if event.imu is not None and event.imu not in names:
                problems.append("event[%d].imu: %r is not an IMU name (%s)" % (k, event.imu, ", ".join(names)))
        if self.nmea_out is not None and self.nmea_out.solution not in self.solution_names():
            problems.append("nmea_out.solution: %r is not a solution of this scenario (%s)"
                            % (self.nmea_out.solution, ", ".join(self.solution_names())))
        if problems:
            raise ValueError("\n".join(problems))
        return self

    # -- derived values ---------------------------------------------------------------------

    def locate(self, path, base_dir):
        """Record the scenario file (None: built in memory) and the folder relative paths resolve against."""
        self._path = None if path is None else Path(path)
        self._base_dir = Path(base_dir)
        return self

    @property
    def simulated(self):
        """True when the IMUs (and a 'sim' GNSS) come from the simulator."""
        return self.trajectory is not None

    @property
    def devices(self):
        """True when the IMUs and the GNSS are live devices (``source = 'serial' | 'tcp'``), read by
        ``hybridnav live``; such a scenario has no [trajectory] and no evaluation reference."""
        return self.gnss.source in DEVICE_SOURCES and all(imu.source is not None for imu in self.imus)

    @property
    def path(self):
        """The scenario file (None when built in memory)."""
        return self._path

    @property
    def base_dir(self):
        """The folder relative paths resolve against."""
        return self._base_dir if self._base_dir is not None else Path(self.run.data_dir)

    def resolve_path(self, raw):
        """An input path as written in the scenario -> absolute Path (see the module docstring)."""
        path = Path(raw).expanduser()
        return path if path.is_absolute() else (self.base_dir / path).resolve()

    def solution_names(self):
        """Every solution name, ``<imu>-<model>``, in scenario order."""
        return [name for imu in self.imus for name in imu.solution_names()]

    @property
    def checkpoint_tolerance_s(self):
        """Half a GNSS interval: how far the reference epoch used at a checkpoint may be from it."""
        return 0.5 / self.gnss.rate_hz

    def input_files(self):
        """``(key_path, raw path)`` of every input file the scenario names."""
        files = []
        for i, imu in enumerate(self.imus):
            if imu.file is not None:
                files.append(("imu[%d].file" % i, imu.file))
            if imu.format == "raw_timetag":
                files.append(("imu[%d].tag_file" % i, imu.tag_file or imu.file + ".tag"))
            if imu.filter.calibration is not None:
                files.append(("imu[%d].filter.calibration" % i, imu.filter.calibration))
            if imu.odometer.file is not None:
                files.append(("imu[%d].odometer.file" % i, imu.odometer.file))
        if self.gnss.file is not None:
            files.append(("gnss.file", self.gnss.file))
        if self.evaluation.reference_kind == "file":
            files.append(("evaluation.reference", self.evaluation.reference))
        return files

    def check_files(self):
        """Raise :class:`ScenarioError` listing every input file that does not exist."""
        problems = []
        for key, raw in self.input_files():
            path = self.resolve_path(raw)
            if path.is_dir() and not (path / "metadata.yaml").is_file():
                problems.append((key, "%s is a folder, expected a file (or a ROS 2 bag folder with its "
                                 "metadata.yaml)" % path))
            elif not (path.is_file() or path.is_dir()):
                problems.append((key, "file not found: %r (looked for %s; relative paths resolve against %s)"
                                 % (raw, path, self.base_dir)))
        if problems:
            raise ScenarioError(self._path or "<scenario>", problems)

    def validate_against_duration(self, duration_s):
        """Check times against the run length, once known (simulated route or IMU log).

        Parameters
        ----------
        duration_s : float
            Seconds from the first to the last IMU sample.

        Raises
        ------
        ScenarioError
            An outage or event lies outside ``[0, duration_s]`` (one line per problem).
        """
        problems = []
        for k, outage in enumerate(self.outages):
            if outage.end_s > duration_s:
                problems.append(("outage[%d].end_s" % k, "%r is after the end of the run (%.3f s): expected "
                                 "an outage inside the run" % (outage.end_s, duration_s)))
        for k, event in enumerate(self.events):
            if event.t_s > duration_s:
                problems.append(("event[%d].t_s" % k, "%r is after the end of the run (%.3f s)" % (event.t_s, duration_s)))
        if problems:
            raise ScenarioError(self._path or "<scenario>", problems)


# --------------------------------------------------------------------------------------------
# Loading and error messages
# --------------------------------------------------------------------------------------------


def _unwrap(annotation):
    """The model classes an annotation can hold (through Optional, List, Annotated, Union)."""
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        return _unwrap(typing.get_args(annotation)[0])
    if origin in (list, List, Union, tuple) or str(origin) == "types.UnionType":
        out = []
        for arg in typing.get_args(annotation):
            out += _unwrap(arg)
        return out
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return []


def _model_at(loc):
    """The model class at a pydantic error location (None when it is not a model)."""
    models = [Scenario]
    for part in loc:
        if isinstance(part, int):
            continue
        nxt = []
        for model in models:
            for name, field in model.model_fields.items():
                if part in (name, field.alias):
                    nxt += _unwrap(field.annotation)
            if model.__name__.lower() == part:  # a discriminated-union tag
                nxt.append(model)
        tagged = [m for m in nxt if m.__name__.lower() == part]
        models = tagged or nxt or [m for m in models if m.__name__.lower() == part]
        if not models:
            return None
    return models[0] if len(models) == 1 else None


def _keys_of(model):
    return [field.alias or name for name, field in model.model_fields.items()]


def _format_loc(loc):
    """``('imu', 1, 'filter', 'levelling')`` -> ``imu[1].filter.levelling``; union tags dropped."""
    out = ""
    previous_int = False
    for part in loc:
        if isinstance(part, int):
            out += "[%d]" % part
            previous_int = True
            continue
        if previous_int and part in SEGMENT_KINDS:
            previous_int = False
            continue  # the discriminator tag pydantic adds after a segment index
        if "[" in part or "function" in part:
            continue  # pydantic's names for union members and validators
        out += ("." if out else "") + part
        previous_int = False
    return out


def _problem(error):
    """(key path, message) for one pydantic error."""
    loc = error["loc"]
    kind = error["type"]
    value = error.get("input")
    if kind == "extra_forbidden":
        key = loc[-1]
        parent = _model_at(loc[:-1])
        allowed = _keys_of(parent) if parent is not None else []
        hint = difflib.get_close_matches(str(key), allowed, n=1)
        message = "unknown key %r" % key
        if hint:
            message += " (did you mean %r?)" % hint[0]
        if allowed:
            message += "; allowed keys: %s" % ", ".join(allowed)
        return _format_loc(loc), message
    if kind == "missing" and loc and isinstance(loc[-1], int):
        return _format_loc(loc[:-1]), "expected 3 numbers [x, y, z], got %d" % loc[-1]
    if kind == "missing":
        return _format_loc(loc), "missing required key"
    if kind == "union_tag_not_found":
        return _format_loc(loc), "missing key 'kind' (one of %s)" % ", ".join(SEGMENT_KINDS)
    if kind == "list_type" and loc and loc[-1] in ("imu", "outage", "event"):
        return _format_loc(loc), "expected a list of tables: write each as [[%s]]" % loc[-1]
    msg = error["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    if msg.startswith("Input should be "):
        msg = "expected " + msg[len("Input should be "):]
    elif msg.startswith("Input should "):
        msg = "expected the value to " + msg[len("Input should "):]
    if not isinstance(value, (dict, list)):
        msg += " (got %r)" % (value,)
    return _format_loc(loc), msg


def _problems(exc):
    out = []
    for error in exc.errors(include_url=False):
        key, message = _problem(error)
        if not error["loc"] and error["type"] == "value_error":
            # Scenario-level cross-field checks name their own key path on each line.
            for line in error["msg"][len("Value error, "):].split("\n"):
                head, _, rest = line.partition(": ")
                out.append((head, rest))
        else:
            out.append((key, message))
    return out


def scenario_from_dict(document, path="<scenario>", data_dir=None, check_files=True):
    """Validate a parsed scenario document; see :func:`load_scenario`."""
    try:
        scenario = Scenario.model_validate(document)
    except ValidationError as exc:
        raise ScenarioError(path, _problems(exc)) from None
    if path != "<scenario>":
        folder = Path(path).resolve().parent
    else:
        folder = Path.cwd()
    if data_dir is not None:
        base = Path(data_dir).expanduser().resolve()  # a command-line path: relative to the cwd
    else:
        base = Path(scenario.run.data_dir).expanduser()
        base = (base if base.is_absolute() else folder / base).resolve()
    scenario.locate(None if path == "<scenario>" else path, base)
    if check_files:
        scenario.check_files()
    return scenario


def load_scenario(path, data_dir=None, check_files=True):
    """Read and validate a scenario TOML file.

    Parameters
    ----------
    path : str or Path
    data_dir : str or Path, optional
        Overrides ``run.data_dir`` (the command line's ``--data-dir``; relative to the current
        folder).
    check_files : bool
        Also check that every input file exists.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Unreadable file, TOML syntax error (with its line and column), or any invalid key, type,
        value or missing file: one line per problem, each naming the file and the key path.
    """
    path = Path(path)
    _text, document = read_scenario_file(path)
    return scenario_from_dict(document, path, data_dir, check_files)


def read_scenario_file(path):
    """The text and the parsed TOML document of a scenario file, not yet validated.

    Returns
    -------
    (str, dict)

    Raises
    ------
    ScenarioError
        No such file, a folder, unreadable, not UTF-8 text, empty, or a TOML syntax error (with
        its line and column); the message says what was expected.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError(path, [(None, "no such scenario file (check the path)")]) from None
    except IsADirectoryError:
        raise ScenarioError(path, [(None, "is a folder, expected a scenario TOML file")]) from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, [(None, "not a text file (not UTF-8 at byte %d): expected a scenario TOML "
                                    "file" % exc.start)]) from None
    except OSError as exc:
        raise ScenarioError(path, [(None, "cannot read: %s" % (exc.strerror or exc))]) from None
    if not text.strip():
        raise ScenarioError(path, [(None, "the file is empty: a scenario needs at least [run] name and one "
                                    "[[imu]] (hybridnav scenario schema lists every key)")])
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, [(None, "TOML syntax error: %s" % exc)]) from None
    return text, document


def scenario_json_schema():
    """The JSON Schema of the scenario file (TOML keys as written, e.g. ``imu`` for ``[[imu]]``)."""
    schema = Scenario.model_json_schema(by_alias=True)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "hybridnav scenario"
    return schema


def simulated_inputs(scenario):
    """The simulated sources of a scenario with a ``[trajectory]``: the
    :class:`hybridnav.sim.simulate.SimResult` (truth, each IMU's samples, the receiver's fixes and
    NMEA text) that a run (:mod:`hybridnav.runner`) and the device simulator
    (:mod:`hybridnav.live.device_sim`) both play; ScenarioError for a route that cannot be built."""
    from hybridnav.sim.gnss import GnssErrorModel
    from hybridnav.sim.simulate import simulate
    from hybridnav.sim.trajectory import TrajectoryError

    traj = scenario.trajectory
    imus = {imu.name: (imu.preset, imu.nominal_rate_hz) for imu in scenario.imus}
    odometers = {imu.name: (imu.odometer.noise_mps, imu.odometer.scale_error) for imu in scenario.imus}
    vibrations = {imu.name: imu.vibration.model() for imu in scenario.imus}
    try:
        gnss_model = GnssErrorModel(**scenario.gnss.sim_model_values())
        return simulate(traj.start.model_dump(), traj.segment_dicts(), imus, gnss_model, seed=scenario.run.seed,
                        t0_s=scenario.run.t0_posix_s, rate_hz=traj.rate_hz, odometers=odometers,
                        vibrations=vibrations)
    except TrajectoryError as exc:
        n_body = len(traj.segments) - (1 if traj.segments[0].kind == "wait" else 0)
        raise ScenarioError(scenario.path or "<scenario>", [("trajectory.segments", "%s (the list expanded for %d "
                            "lap(s) of %d segments)" % (exc, traj.laps, n_body))]) from None


# --------------------------------------------------------------------------------------------
# The one translator: scenario -> pipeline configuration
# --------------------------------------------------------------------------------------------


def _speedometer_delay_s(scenario, i, rate_hz):
    """The odometer delay ins15 takes for ``imu[i]`` when ``odometer_delay_s`` is not given: with the
    wheel-vibration speedometer read causally (``source = "vibration"``, ``vibration_stamp = "available"``)
    and ``odometer = true``, its estimates' age (half its window at the IMU's rate); else None (the key's
    value).  Raises :class:`ScenarioError` when that age is beyond the filter's history of its speed."""
    from hybridnav.core.constants import max_odometer_delay_s
    from hybridnav.sensors.wheel_vibration import estimate_delay_s

    imu = scenario.imus[i]
    st = imu.filter.ins15
    if ("odometer_delay_s" in st.model_fields_set or not st.odometer or imu.odometer.source != "vibration"
            or imu.odometer.vibration_stamp != "available"):
        return None
    delay_s = estimate_delay_s(imu.odometer.vibration_window_s, rate_hz)
    limit_s = max_odometer_delay_s(st.constraint_interval_s)
    if delay_s > limit_s:
        raise ScenarioError(scenario.path or "<scenario>", [(
            "imu[%d].odometer.vibration_window_s" % i,
            "the speedometer's estimates are %.3f s old (half its window), beyond the filter's history of its "
            "speed (%.2f s: 62 constraint_interval_s); shorten the window or set odometer_delay_s" % (delay_s, limit_s))])
    return delay_s


def ins15_config(settings, lever_arm_b_m=(0.0, 0.0, 0.0), declination_deg=None, preset=None, odometer_delay_s=None):
    """The :class:`hybridnav.fusion.config.Ins15Config` of an ``[imu.filter.ins15]`` table (an
    :class:`Ins15Settings`); ``lever_arm_b_m`` is the antenna relative to the IMU in body axes;
    ``odometer_delay_s`` replaces the table's when given (:func:`_speedometer_delay_s`).

    The noise figures not given in the table come from the simulated IMU's ``preset`` (its error
    model: :meth:`hybridnav.fusion.ins.ImuNoise.from_error_model`), else from
    :func:`hybridnav.fusion.ins.vehicle_noise` (the car drive's).  Unit conversions go through the
    named converters of :mod:`hybridnav.core.constants`."""
    from hybridnav.core.constants import deg_to_rad, degprth_to_radprts, degps_to_radps, g_to_mps2
    from hybridnav.fusion.config import Ins15Config
    from hybridnav.fusion.ins import ImuNoise, vehicle_noise

    st = settings
    if preset is None:
        noise = vehicle_noise()
    else:
        from hybridnav.sim.imu_errors import PRESETS

        noise = ImuNoise.from_error_model(PRESETS[preset])
    changes = {}
    if isinstance(st.gyro_arw_degps_rthz, tuple):
        changes["gyro_arw_axes_radps_rthz"] = tuple(degps_to_radps(v) for v in st.gyro_arw_degps_rthz)
        changes["gyro_arw_radps_rthz"] = max(changes["gyro_arw_axes_radps_rthz"])
    elif st.gyro_arw_degps_rthz is not None:
        changes["gyro_arw_radps_rthz"] = degps_to_radps(st.gyro_arw_degps_rthz)
    if st.accel_vrw_ug_rthz is not None:
        changes["accel_vrw_mps2_rthz"] = g_to_mps2(st.accel_vrw_ug_rthz * 1e-6)
    if st.gyro_bias_instability_degph is not None:
        changes["gyro_bias_instability_radps"] = degps_to_radps(st.gyro_bias_instability_degph / 3600.0)
    if st.accel_bias_instability_ug is not None:
        changes["accel_bias_instability_mps2"] = g_to_mps2(st.accel_bias_instability_ug * 1e-6)
    if st.bias_tau_s is not None:
        changes["gyro_bias_tau_s"] = changes["accel_bias_tau_s"] = st.bias_tau_s
    if st.gyro_bias_sigma0_degps is not None:
        changes["gyro_bias_sigma0_radps"] = degps_to_radps(st.gyro_bias_sigma0_degps)
    if st.accel_bias_sigma0_mg is not None:
        changes["accel_bias_sigma0_mps2"] = g_to_mps2(st.accel_bias_sigma0_mg * 1e-3)
    for key in ("gyro_scale_sigma0", "accel_scale_sigma0", "gyro_scale_rw_rths", "accel_scale_rw_rths"):
        if getattr(st, key) is not None:
            changes[key] = float(getattr(st, key))
    changes["gyro_misalignment_rad"] = st.gyro_misalignment_rad
    changes["accel_misalignment_rad"] = st.accel_misalignment_rad
    return Ins15Config(
        noise=noise.replace(**changes), scale_factors=st.scale_factors,
        update_qualities=st.update_qualities, nhc=st.nhc, zupt=st.zupt, zaru=st.zaru, odometer=st.odometer,
        smooth=st.smooth, use_gnss_velocity=st.gnss_velocity, ahrs_aiding=st.ahrs_aiding,
        lever_arm_b_m=tuple(float(v) for v in lever_arm_b_m), fix_sigma_floor_m=st.fix_sigma_floor_m,
        vel_sigma_floor_mps=st.vel_sigma_floor_mps, vel_sigma_default_mps=st.vel_sigma_default_mps,
        sigma_horizontal_default_m=st.sigma_horizontal_default_m, sigma_down_default_m=st.sigma_down_default_m,
        heading_speed_mps=st.heading_speed_mps, heading_sigmas=st.heading_sigmas,
        heading_sideslip_deg=st.heading_sideslip_deg,
        heading_window_s=st.heading_window_s, heading_offset_deg=st.heading_offset_deg,
        heading_alignment=st.heading_alignment, constraint_interval_s=st.constraint_interval_s,
        nhc_sigma_mps=(st.nhc_sigma_mps,
                       st.nhc_sigma_mps if st.nhc_vertical_sigma_mps is None else st.nhc_vertical_sigma_mps),
        nhc_lever_arm_b_m=tuple(float(v) for v in st.nhc_lever_arm_b_m),
        nhc_correlation_s=None if st.nhc_correlation_s is None else tuple(float(v) for v in st.nhc_correlation_s),
        nhc_gm_sigma_mps=None if st.nhc_gm_sigma_mps is None else tuple(float(v) for v in st.nhc_gm_sigma_mps),
        nhc_rate_sigma_m=tuple(float(v) for v in st.nhc_rate_sigma_m), nhc_accel_sigma_s=float(st.nhc_accel_sigma_s),
        nhc_innovation_window_s=st.nhc_innovation_window_s,
        mount_misalignment_sigma_rad=(None if st.mount_misalignment_sigma_deg is None
                                      else tuple(deg_to_rad(float(v)) for v in st.mount_misalignment_sigma_deg)),
        mount_misalignment_rw_rad_rts=degprth_to_radprts(st.mount_misalignment_rw_degprth),
        zupt_sigma_mps=st.zupt_sigma_mps, zupt_before_heading=st.zupt_before_heading,
        zaru_sigma_radps=(None if st.zaru_sigma_degps is None
                          else tuple(degps_to_radps(v) for v in st.zaru_sigma_degps)
                          if isinstance(st.zaru_sigma_degps, tuple) else degps_to_radps(st.zaru_sigma_degps)),
        odometer_sigma_mps=st.odometer_sigma_mps, ahrs_interval_s=st.ahrs_interval_s,
        ahrs_tilt_sigma_deg=st.ahrs_tilt_sigma_deg, ahrs_yaw_sigma_deg=st.ahrs_yaw_sigma_deg,
        ahrs_steady_s=st.ahrs_steady_s, ahrs_steady_rate_radps=degps_to_radps(st.ahrs_steady_rate_degps),
        ahrs_steady_acc_mps2=st.ahrs_steady_acc_mps2,
        declination_deg=declination_deg, gate_chi2_prob=st.gate_chi2_prob, reacquire_after=st.reacquire_after,
        reacquire_tol_sigma=st.reacquire_tol_sigma, static_window=st.static_window,
        static_acc_std_mps2=st.static_acc_std_mps2, static_acc_tol_mps2=st.static_acc_tol_mps2,
        static_gyro_std_radps=st.static_gyro_std_radps, static_gyro_mean_max_radps=st.static_gyro_mean_max_radps,
        static_yaw_rate_tol_radps=(None if st.static_yaw_rate_tol_degps is None
                                   else degps_to_radps(st.static_yaw_rate_tol_degps)),
        static_acc_change_tol_mps2=st.static_acc_change_tol_mps2, static_level_tau_s=st.static_level_tau_s,
        static_gyro_tau_s=st.static_gyro_tau_s,
        static_hold_s=st.static_hold_s, static_max_speed_mps=st.static_max_speed_mps, jump_factor=st.jump_factor,
        smoother_interval_s=st.smoother_interval_s, covariance_interval_s=st.covariance_interval_s,
        gyro_misalignment_correlation_s=st.gyro_misalignment_correlation_s,
        reanchor_m=st.reanchor_m,
        init_sigma_pos_min_m=st.init_sigma_pos_min_m, init_sigma_vel_mps=st.init_sigma_vel_mps,
        init_sigma_tilt_deg=st.init_sigma_tilt_deg, init_sigma_yaw_deg=st.init_sigma_yaw_deg,
        time_offset_sigma_s=st.time_offset_sigma_s, time_offset_rw_s_rths=st.time_offset_rw_s_rths,
        time_offset_accel_tau_s=st.time_offset_accel_tau_s, odometer_scale_sigma=st.odometer_scale_sigma,
        odometer_scale_rw_rths=st.odometer_scale_rw_rths, gyro_coupling_sigma_rad=st.gyro_coupling_sigma_rad,
        odometer_delay_s=st.odometer_delay_s if odometer_delay_s is None else odometer_delay_s)


def ahrs9_config(settings, model, hcov_m2, lever_arm_b_m=(0.0, 0.0, 0.0)):
    """The :class:`hybridnav.fusion.config.Ahrs9Config` of one model of an ``[imu.filter]`` table (a
    :class:`FilterSettings`); ``hcov_m2`` is the seed's height variance of ``[gnss]``,
    ``lever_arm_b_m`` the antenna relative to the IMU in body axes.  The corrected model takes its
    ``[imu.filter.corrected]`` settings and the lever arm; the faithful one is the seed's (no gate,
    no re-acquisition, the IMU at the antenna)."""
    from hybridnav.fusion.config import Ahrs9Config

    st = settings
    vcov, q_vel = st.vcov_m2ps2, st.q_vel_var
    gate, reacquire_after, lever = None, 0, (0.0, 0.0, 0.0)  # the faithful model: the seed's
    if model == "corrected":
        cs = st.corrected
        vcov = vcov if cs.vcov_m2ps2 is None else cs.vcov_m2ps2
        q_vel = q_vel if cs.q_vel_var is None else cs.q_vel_var
        gate, reacquire_after, lever = cs.gate_chi2_prob, cs.reacquire_after, tuple(float(v) for v in lever_arm_b_m)
    return Ahrs9Config(model=model, convergence_s=st.convergence_s, levelling=st.levelling,
                       levelling_s=st.levelling_s, update_qualities=st.update_qualities, pcov_rad2=st.pcov_rad2,
                       vcov_m2ps2=vcov, vd_var_m2ps2=st.vd_var_m2ps2, hcov_m2=hcov_m2,
                       q_vel_var=q_vel, q_bias_var=st.q_bias_var, declination_deg=st.declination_deg,
                       vd_pseudo_measurement=st.vd_pseudo_measurement, reanchor_m=st.reanchor_m,
                       gate_chi2_prob=gate, reacquire_after=reacquire_after,
                       reacquire_tol_sigma=st.corrected.reacquire_tol_sigma, lever_arm_b_m=lever)


def pipeline_config(scenario, t0_s=None, imu_facts=None):
    """The :class:`hybridnav.fusion.config.PipelineConfig` a scenario describes (the one translator).

    Parameters
    ----------
    scenario : Scenario
    t0_s : float, optional
        The run start (POSIX); None: the first IMU sample the pipeline gets.
    imu_facts : dict, optional
        IMU name -> ``{"rate_hz": ..., "euler_convention": ...}`` as its source found them (the
        rate of a log, the convention of a simulated preset); default: the scenario's.

    Raises
    ------
    ScenarioError
        A calibration file that cannot be read (naming the key).
    """
    from hybridnav.fusion.config import ControlEvent, ImuConfig, PipelineConfig
    from hybridnav.sensors.calibration import CalibrationError, load_calibration
    from hybridnav.sensors.imu_log import mounting_angles_deg, mounting_dcm

    facts = imu_facts or {}
    antenna = scenario.gnss.antenna_lever_arm_b_m
    imus = []
    for i, imu in enumerate(scenario.imus):
        fact = facts.get(imu.name, {})
        fs = imu.filter
        lever = tuple(a - b for a, b in zip(antenna, imu.lever_arm_b_m))  # IMU -> antenna, body axes
        filters = [ahrs9_config(fs, model, scenario.gnss.hcov_m2, lever) for model in fs.ahrs9_models]
        if "ins15" in fs.models:
            filters.append(ins15_config(fs.ins15, lever, fs.declination_deg, imu.preset,
                                        _speedometer_delay_s(scenario, i, fact.get("rate_hz", imu.nominal_rate_hz))))
        calibration = None
        if fs.calibration is not None:
            try:
                calibration = load_calibration(scenario.resolve_path(fs.calibration))
            except (CalibrationError, OSError, ValueError) as exc:
                raise ScenarioError(scenario.path or "<scenario>", [("imu[%d].filter.calibration" % i, str(exc))]) from None
        mounting = None
        if calibration is not None:  # the samples come mounted; the calibration is of the sensor's axes
            mounting = tuple(float(v) for v in mounting_dcm(*mounting_angles_deg(imu.mounting_deg,
                                                                                 imu.misalignment_deg)).ravel())
        imus.append(ImuConfig(name=imu.name, euler_convention=fact.get("euler_convention", imu.euler_convention),
                              rate_hz=fact.get("rate_hz", imu.nominal_rate_hz), calibration=calibration,
                              filters=tuple(filters), C_vehicle_imu=mounting))
    events = tuple(ControlEvent(t_s=e.t_s, action=e.action, imu=e.imu) for e in scenario.events)
    outages = tuple((o.start_s, o.end_s) for o in scenario.outages)
    return PipelineConfig(imus=tuple(imus), gnss_delay_s=scenario.gnss.gnss_delay_s, events=events, outages=outages,
                          history_s=scenario.gnss.late_fix_history_s, t0_s=t0_s)


def pipeline_config_from_dict(document, t0_s=None, imu_facts=None):
    """:func:`pipeline_config` of a scenario document (a dict as TOML gives it), files not checked:
    the way to build a pipeline's configuration, with every default of the schema, in code."""
    return pipeline_config(scenario_from_dict(document, check_files=False), t0_s, imu_facts)
