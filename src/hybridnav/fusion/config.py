"""What the one pipeline runs: per IMU its filters and their settings, the GNSS latency, the schedule.

Plain records with every field given: they have no defaults of their own.  The one table of
defaults, and the validation of every value, is the scenario schema
(:mod:`hybridnav.scenario`), whose translator builds these (``Scenario.pipeline_config``);
library users build them the same way (``hybridnav.scenario.pipeline_config_from_dict`` takes a
scenario document of any size).  Units are in the names; conventions in :mod:`hybridnav`.
"""

import math
import re
from dataclasses import dataclass, field

from hybridnav.core.constants import HEADING_SIDESLIP_DEG

_NAME_PART = re.compile(r"^[a-z0-9_]+$")


class PipelineError(ValueError):
    """A pipeline setting or input that cannot be used (the message names it)."""


def solution_name(imu_name, model):
    """The solution of one IMU's filter: ``"<imu>-<model>"`` in lower case.

    Also the name in metrics.json and in ``solution_<name>.csv`` (docs/formats.md).  Raises
    :class:`PipelineError` (a ValueError) when a part is empty or holds characters other than
    ``a-z0-9_`` after lower-casing (a dash inside a part would make the name ambiguous).
    """
    parts = (str(imu_name).lower(), str(model).lower())
    for part in parts:
        if not _NAME_PART.match(part):
            raise PipelineError("solution name part %r: expected letters, digits or '_' only" % part)
    return "%s-%s" % parts


AHRS9_MODELS = ("faithful", "corrected")
FILTER_MODELS = AHRS9_MODELS + ("ins15",)
LEVELLING_MODES = ("off", "roll_pitch", "roll")
UPDATE_QUALITIES = ("any_valid", "thesis")
EULER_CONVENTIONS = ("ned", "nwu", "enu")  # hybridnav.core.rotation.EULER_CODES
AHRS_AIDING = ("off", "yaw", "attitude")
#: how a GNSS velocity gives ins15 its first heading (Ins15Config.heading_alignment)
HEADING_ALIGNMENTS = ("course", "velocity_match")
CONTROL_ACTIONS = ("updates_off", "updates_on", "force_fix_on", "force_fix_off")


class ConfigError(ValueError):
    """A pipeline setting that cannot be used (the message names the field)."""


@dataclass(frozen=True, kw_only=True)
class Ahrs9Config:
    """The seed's 9-state filter on the device's AHRS angles (THESIS.md section 4), one model.

    ``declination_deg`` None: from the World Magnetic Model at the initialising fix.
    ``p0_diag`` None: the seed's identity.  The corrected model only (the faithful one is the
    seed's: ungated, the IMU at the antenna): ``gate_chi2_prob`` the chi-square innovation gate of
    the GNSS fixes (None: no gate), ``reacquire_after`` and ``reacquire_tol_sigma`` the
    re-acquisition after an outage (:func:`hybridnav.core.engine_ahrs9._reacquire`; 0: never),
    ``lever_arm_b_m`` the IMU-to-antenna lever arm in body axes [m].
    """

    model: str
    convergence_s: float
    levelling: str
    levelling_s: float
    update_qualities: str
    pcov_rad2: float
    vcov_m2ps2: float
    vd_var_m2ps2: float
    hcov_m2: float
    q_vel_var: float
    q_bias_var: float
    declination_deg: object
    vd_pseudo_measurement: bool
    reanchor_m: float
    gate_chi2_prob: object
    reacquire_after: int
    reacquire_tol_sigma: float
    lever_arm_b_m: tuple
    p0_diag: object = None

    kind = "ahrs9"

    def __post_init__(self):
        if self.model not in AHRS9_MODELS:
            raise ConfigError("ahrs9 model must be one of %r, got %r" % (AHRS9_MODELS, self.model))
        if self.levelling not in LEVELLING_MODES:
            raise ConfigError("levelling must be one of %r, got %r" % (LEVELLING_MODES, self.levelling))
        if self.update_qualities not in UPDATE_QUALITIES:
            raise ConfigError("update_qualities must be one of %r, got %r" % (UPDATE_QUALITIES, self.update_qualities))


@dataclass(frozen=True, kw_only=True)
class Ins15Config:
    """The strapdown INS/GNSS filter on raw rates (:mod:`hybridnav.core.engine_ins15` says what each does).

    ``noise`` is a :class:`hybridnav.fusion.ins.ImuNoise`; ``lever_arm_b_m`` the antenna
    position relative to the IMU in body (vehicle) axes; ``zaru_sigma_radps`` (one for every
    axis, or x, y, z) None: the white noise mean of one constraint interval, per axis; ``declination_deg`` None: WMM at the initialising
    fix (used by the AHRS aiding only); ``gate_chi2_prob`` None: no gate; ``ahrs_steady_s`` 0:
    the AHRS aiding on every AHRS grid sample (no steady-driving gate); ``nhc_correlation_s`` None:
    no NHC Gauss-Markov states (else they are 2 more states, :mod:`hybridnav.core.ins15`);
    ``mount_misalignment_sigma_rad`` None: no mount misalignment states (else 2 more, pitch and yaw);
    ``time_offset_sigma_s`` None: no residual IMU time-offset state (else one more);
    ``odometer_scale_sigma`` None: no odometer scale-factor state (else one more, the last);
    ``gyro_coupling_sigma_rad`` None: no gyro coupling states (else 2 more, the x and y axes' coupling to
    the z rate);
    ``odometer_delay_s`` 0: the odometer speed is the current one (else it describes the vehicle that
    long before its row, compared with the filter's speed then from its history of it:
    :func:`hybridnav.core.ins15_filter.odometer_history_speed`).
    """

    noise: object
    scale_factors: bool
    update_qualities: str
    nhc: bool
    zupt: bool
    zaru: bool
    odometer: bool
    smooth: bool
    use_gnss_velocity: bool
    ahrs_aiding: str
    lever_arm_b_m: tuple
    fix_sigma_floor_m: float
    vel_sigma_floor_mps: float
    vel_sigma_default_mps: float
    sigma_horizontal_default_m: float
    sigma_down_default_m: float
    heading_speed_mps: float
    heading_sigmas: float
    heading_window_s: float
    heading_offset_deg: float
    heading_alignment: str
    constraint_interval_s: float
    nhc_sigma_mps: tuple
    nhc_lever_arm_b_m: tuple
    nhc_correlation_s: object  # (lateral, vertical) [s] of the NHC Gauss-Markov states; None: none
    nhc_gm_sigma_mps: object  # (lateral, vertical) their stationary sigma [m/s] (with nhc_correlation_s)
    nhc_rate_sigma_m: tuple = (0.0, 0.0)  # the adaptive NHC: lateral per yaw rate, vertical per pitch rate [m]
    nhc_accel_sigma_s: float = 0.0  # ... vertical per forward acceleration [s] (all 0: the white sigmas alone)
    nhc_innovation_window_s: object = None  # the NHC innovations' mean test over this long [s]; None: off
    mount_misalignment_sigma_rad: object = None  # (pitch, yaw) prior sigma of the mount states [rad]; None: none
    mount_misalignment_rw_rad_rts: float = 0.0  # their random walk [rad/sqrt(s)] (0: constants)
    zupt_sigma_mps: float
    zaru_sigma_radps: object
    odometer_sigma_mps: float
    ahrs_interval_s: float
    ahrs_tilt_sigma_deg: float
    ahrs_yaw_sigma_deg: float
    ahrs_steady_s: float
    ahrs_steady_rate_radps: float
    ahrs_steady_acc_mps2: float
    declination_deg: object
    gate_chi2_prob: object
    reacquire_after: int
    reacquire_tol_sigma: float
    static_window: int
    static_acc_std_mps2: float
    static_acc_tol_mps2: float
    static_gyro_std_radps: float
    static_gyro_mean_max_radps: float
    static_yaw_rate_tol_radps: object = None  # None: no vertical-rate test
    static_acc_change_tol_mps2: object = None  # None: no specific-force test
    static_level_tau_s: object = 10.0  # the levelling's specific-force mean forgets with this time constant [s]; None: the run's mean
    static_gyro_tau_s: object = 10.0  # the static gyro bias's rate mean, the same way [s]; None: the run's mean
    static_hold_s: float
    static_max_speed_mps: float
    jump_factor: float
    smoother_interval_s: float
    covariance_interval_s: float
    gyro_misalignment_correlation_s: float
    reanchor_m: float
    init_sigma_pos_min_m: float
    init_sigma_vel_mps: float
    init_sigma_tilt_deg: float
    init_sigma_yaw_deg: float
    time_offset_sigma_s: object = None  # prior sigma [s] of the residual IMU time-offset state; None: no such state
    time_offset_rw_s_rths: float = 0.0  # its random walk [s/sqrt(s)]
    time_offset_accel_tau_s: float = 0.1  # low-pass time constant of the acceleration it carries [s]
    odometer_scale_sigma: object = None  # prior sigma [-] of the odometer scale-factor state; None: no such state
    odometer_scale_rw_rths: float = 0.0  # its random walk [1/sqrt(s)]
    gyro_coupling_sigma_rad: object = None  # prior sigma [rad] of the gyro coupling states; None: no such states
    odometer_delay_s: float = 0.0  # the odometer speed describes the vehicle this long before its row [s]
    heading_sideslip_deg: float = HEADING_SIDESLIP_DEG  # a course's sideslip allowance for the first heading [deg]
    zupt_before_heading: str = "observable"  # what a ZUPT corrects before the heading: "observable", "navigation", "all"

    kind = "ins15"
    model = "ins15"

    def __post_init__(self):
        if self.ahrs_aiding not in AHRS_AIDING:
            raise ConfigError("ahrs_aiding must be one of %r, got %r" % (AHRS_AIDING, self.ahrs_aiding))
        if self.heading_alignment not in HEADING_ALIGNMENTS:
            raise ConfigError("heading_alignment must be one of %r, got %r"
                              % (HEADING_ALIGNMENTS, self.heading_alignment))
        if self.update_qualities not in UPDATE_QUALITIES:
            raise ConfigError("update_qualities must be one of %r, got %r" % (UPDATE_QUALITIES, self.update_qualities))


@dataclass(frozen=True, kw_only=True)
class ImuConfig:
    """One IMU: its name (the solution prefix), the convention of its AHRS angles, its nominal rate,
    the accelerometer calibration applied to its samples (a
    :class:`hybridnav.sensors.calibration.Calibration` or None), and its filters.

    ``C_vehicle_imu`` is the mounting rotation the source applied to the samples (9 numbers, row
    major, ``v_vehicle = C_vehicle_imu v_imu``; None: identity): the calibration is of the sensor's
    own axes, so the pipeline applies it there (``C^T`` back, corrected, ``C`` again)."""

    name: str
    euler_convention: str
    rate_hz: float
    calibration: object
    filters: tuple
    C_vehicle_imu: tuple = None

    def __post_init__(self):
        if self.euler_convention not in EULER_CONVENTIONS:
            raise ConfigError("imu %s: euler_convention must be one of %r, got %r"
                              % (self.name, EULER_CONVENTIONS, self.euler_convention))
        if not self.filters:
            raise ConfigError("imu %s: no filter to run" % self.name)
        models = [cfg.model for cfg in self.filters]
        if len(set(models)) != len(models):
            raise ConfigError("imu %s: a filter model twice: %r" % (self.name, models))
        if self.C_vehicle_imu is not None and (len(self.C_vehicle_imu) != 9
                                               or not all(math.isfinite(v) for v in self.C_vehicle_imu)):
            raise ConfigError("imu %s: C_vehicle_imu must be 9 finite numbers (row major), got %r"
                              % (self.name, self.C_vehicle_imu))


@dataclass(frozen=True, kw_only=True)
class ControlEvent:
    """A scheduled switch at ``t_s`` seconds after the run start; ``imu`` None: every IMU."""

    t_s: float
    action: str
    imu: object = None

    def __post_init__(self):
        if self.action not in CONTROL_ACTIONS:
            raise ConfigError("control action must be one of %r, got %r" % (CONTROL_ACTIONS, self.action))


@dataclass(frozen=True, kw_only=True)
class PipelineConfig:
    """Everything of a run: the IMUs, the GNSS stamps' lag behind the measurement [s], the
    scheduled switches and outage windows (seconds from the run start), how long a filter keeps
    its history for fixes that arrive after their measurement time (``history_s``), and the run
    start ``t0_s`` (POSIX; None: the first IMU sample pushed)."""

    imus: tuple
    gnss_delay_s: float
    events: tuple = field(default_factory=tuple)
    outages: tuple = field(default_factory=tuple)
    history_s: float
    t0_s: object = None

    def __post_init__(self):
        names = [imu.name for imu in self.imus]
        if not names:
            raise ConfigError("at least one IMU is needed")
        if len(set(n.lower() for n in names)) != len(names):
            raise ConfigError("IMU names must be unique (case-insensitive), got %r" % (names,))
